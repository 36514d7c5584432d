"""The ``inprocess`` python-can interface: frames between parties of one process, handled in the
sender's thread (stewart_hil.transport.inproc), and what a fault injector makes of it."""

from __future__ import annotations

import threading
import time

import can
import pytest

from stewart_hil.inject import wrap
from stewart_hil.transport import inproc

_n = [0]


def _channel() -> str:
    _n[0] += 1
    return f"test-inproc-{_n[0]}"


@pytest.fixture
def pair():
    ch = _channel()
    a = can.Bus(interface="inprocess", channel=ch)
    b = can.Bus(interface="inprocess", channel=ch)
    yield a, b
    a.shutdown()
    b.shutdown()
    assert ch not in inproc._hubs, "a channel outlives its last bus"


def _msg(cob: int, data: bytes = b"") -> can.Message:
    return can.Message(arbitration_id=cob, data=data, is_extended_id=False)


def test_frames_reach_the_other_party_in_order_not_the_sender(pair):
    a, b = pair
    for i in range(5):
        a.send(_msg(0x181 + i, bytes([i])))
    got = [b.recv(0.0) for _ in range(5)]
    assert [m.arbitration_id for m in got] == [0x181 + i for i in range(5)]
    assert all(m.timestamp > 0 and m.channel == a.channel for m in got)
    assert a.recv(0.0) is None and b.recv(0.0) is None
    assert isinstance(a, inproc.InProcessBus) and not a.synchronous


def test_receive_own_messages_echoes_a_copy_marked_transmitted():
    ch = _channel()
    with can.Bus(interface="inprocess", channel=ch, receive_own_messages=True) as a, \
            can.Bus(interface="inprocess", channel=ch) as b:
        a.send(_msg(0x80))
        echo = a.recv(0.0)
        assert echo is not None and echo.arbitration_id == 0x80 and echo.is_rx is False
        assert b.recv(0.0).is_rx is True


def test_a_handler_runs_in_the_senders_thread_before_send_returns(pair):
    """The rig's shape: a SYNC's send returns with every answer queued, answers sent from
    inside the handler are handled after it (never re-entered), and `synchronous` says so."""
    a, b = pair
    seen: list[tuple[int, int]] = []
    depth = [0]

    def handler() -> None:
        depth[0] += 1
        assert depth[0] == 1, "re-entered"
        while (m := b.recv(0.0)) is not None:
            seen.append((m.arbitration_id, threading.get_ident()))
            if m.arbitration_id == 0x80:
                for n in range(1, 7):
                    b.send(_msg(0x180 + n, b"\x00\x01\x02\x03"))
        depth[0] -= 1

    assert b.set_handler(handler) is True
    assert a.synchronous and not b.synchronous
    a.send(_msg(0x80))
    assert seen == [(0x80, threading.get_ident())]
    answers = [a.recv(0.0) for _ in range(6)]
    assert [m.arbitration_id for m in answers] == [0x181 + i for i in range(6)]
    assert a.recv(0.0) is None
    b.set_handler(None)
    assert not a.synchronous
    a.send(_msg(0x80))
    assert len(seen) == 1 and b.recv(0.0).arbitration_id == 0x80


def test_the_receiver_gets_the_senders_message_object_without_a_copy(pair):
    a, b = pair
    m = _msg(0x201, b"\x10\x20")
    a.send(m)
    assert b.recv(0.0) is m


def test_a_burst_is_one_handler_call(pair):
    a, b = pair
    calls = []

    def handler() -> None:
        got = []
        while (m := b.recv(0.0)) is not None:
            got.append(m.arbitration_id)
        calls.append(got)

    b.set_handler(handler)
    with a.burst():
        for n in range(1, 7):
            a.send(_msg(0x200 + n, b"\x00\x00"))
        assert calls == []                      # held until the block ends
    assert calls == [[0x201 + i for i in range(6)]]


def test_a_plain_sender_waits_for_another_threads_dispatch():
    """`synchronous` across threads: while another thread's loop runs the rig's handler, the
    master's send returns only after its own frame was handled too."""
    ch = _channel()
    with can.Bus(interface="inprocess", channel=ch) as master, \
            can.Bus(interface="inprocess", channel=ch) as rig, \
            can.Bus(interface="inprocess", channel=ch) as other:
        handled = []
        slow = threading.Event()

        def handler() -> None:
            while (m := rig.recv(0.0)) is not None:
                if m.arbitration_id == 0x700:
                    slow.set()
                    time.sleep(0.2)             # a slow frame from the other thread
                handled.append(m.arbitration_id)

        rig.set_handler(handler)
        t = threading.Thread(target=lambda: other.send(_msg(0x700, b"\x05")))
        t.start()
        assert slow.wait(2.0)
        master.send(_msg(0x080))                # the other thread is dispatching now
        assert handled == [0x700, 0x080]
        t.join()


def test_blocking_recv_wakes_on_a_frame_and_on_shutdown(pair):
    a, b = pair
    threading.Timer(0.05, lambda: a.send(_msg(0x123))).start()
    t0 = time.monotonic()
    m = b.recv(2.0)
    assert m is not None and m.arbitration_id == 0x123 and time.monotonic() - t0 < 1.5
    assert b.recv(0.05) is None
    errors = []

    def blocked() -> None:
        try:
            b.recv(5.0)
        except can.CanOperationError as exc:
            errors.append(exc)

    t = threading.Thread(target=blocked)
    t.start()
    time.sleep(0.05)
    b.shutdown()
    t.join(2.0)
    assert not t.is_alive() and errors
    with pytest.raises(can.CanOperationError):
        b.send(_msg(0x1))


def test_a_fault_injector_passes_the_handler_on_only_when_it_does_not_use_wall_time(pair):
    a, b = pair
    calls = []
    sync_safe = wrap(b, "drop:ids=0x181,count=1", close_inner=False)
    assert sync_safe.set_handler(lambda: calls.append(sync_safe.recv(0.0))) is True
    assert a.synchronous
    a.send(_msg(0x181))                         # dropped by the wrapper, handled (nothing)
    a.send(_msg(0x182))
    assert calls[0] is None and calls[1].arbitration_id == 0x182
    sync_safe.set_handler(None)
    timed = wrap(b, "delay:ms=5,ids=0x181", close_inner=False)
    assert timed.set_handler(lambda: None) is False and not timed.synchronous
    assert not a.synchronous
    sync_safe.shutdown()
    timed.shutdown()


def test_bad_channel_is_refused():
    with pytest.raises(can.CanInitializationError, match="channel"):
        can.Bus(interface="inprocess", channel=" ")
