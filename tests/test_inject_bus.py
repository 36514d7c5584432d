"""FaultyBus: every fault kind over two `virtual` buses (one wrapped), deterministic and fast.

The `virtual` interface delivers a sent frame into the peer's queue before `send` returns, so
draining with `recv(0)` after each step is exact; time-based faults run on a fake clock.
"""

from __future__ import annotations

import itertools
import json
import signal
import subprocess
import sys
from pathlib import Path

import can
import pytest
from can.interfaces import virtual
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stewart_hil.errors import ConfigError
from stewart_hil.inject import (
    FaultEvent,
    FaultyBus,
    emcy_frame,
    kill_process_hook,
    parse_spec,
    register_interface,
    wrap,
)

ROOT = Path(__file__).resolve().parents[1]
_names = itertools.count()


@pytest.fixture(autouse=True)
def no_leaked_buses():
    before = set(virtual.channels)
    yield
    leaked = set(virtual.channels) - before
    assert not leaked, f"virtual buses left open on {sorted(leaked)}"


class FakeClock:
    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def chan() -> str:
    return f"inject-{next(_names)}"


def pair(faults, **kw):
    """(peer, wrapped) on one fresh virtual channel."""
    c = chan()
    peer = can.Bus(interface="virtual", channel=c)
    w = wrap(can.Bus(interface="virtual", channel=c), faults, **kw)
    return peer, w


def msg(arb: int, data: bytes | list[int] = b"") -> can.Message:
    return can.Message(arbitration_id=arb, data=bytes(data), is_extended_id=False)


SYNC = 0x080


def sync() -> can.Message:
    return msg(SYNC)


def drain(bus) -> list[can.Message]:
    out = []
    while (m := bus.recv(0)) is not None:
        out.append(m)
    return out


def ids(frames) -> list[int]:
    return [m.arbitration_id for m in frames]


def lockstep_rx(peer, w, cycles: int, nodes=range(1, 7)) -> list[list[can.Message]]:
    """The rig (peer) sends SYNC then one TPDO1 per node each cycle; the wrapped master reads."""
    got = []
    for c in range(cycles):
        peer.send(sync())
        for n in nodes:
            peer.send(msg(0x180 + n, (c & 0xFFFF).to_bytes(2, "little") + bytes([n, 0])))
        got.append(drain(w))
    return got


# -----------------------------------------------------------------------------------------------
# Transparency


def test_no_faults_is_passthrough_and_counts_cycles():
    peer, w = pair(None)
    with peer, w:
        assert w._passthrough and not w.plan
        got = lockstep_rx(peer, w, 5)
        assert [ids(g) for g in got] == [[SYNC] + [0x180 + n for n in range(1, 7)]] * 5
        assert w.cycle == 5 and w.events == []
        for i in range(3):
            w.send(sync())
            w.send(msg(0x201, [i, 0]))
        assert [(m.arbitration_id, bytes(m.data)) for m in drain(peer)] == [
            (SYNC, b""), (0x201, b"\0\0"), (SYNC, b""), (0x201, b"\1\0"), (SYNC, b""),
            (0x201, b"\2\0")]
        assert w.cycle == 8


frames_st = st.lists(
    st.builds(lambda a, d, ext: can.Message(arbitration_id=a if not ext else a | 0x10000,
                                            data=d, is_extended_id=ext),
              st.integers(0, 0x7FF), st.binary(max_size=8), st.booleans()),
    max_size=40)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(frames=frames_st, spec=st.sampled_from(
    [None, "drop:rate=0", "dup:rate=0;corrupt:rate=0;delay:ms=5,rate=0", "drop:at=1000000",
     "silent:node=5,at=1000000;busoff:at=1000000"]))
def test_property_no_firing_faults_frames_pass_unchanged_in_order(frames, spec):
    peer, w = pair(spec, seed=3)
    with peer, w:
        for m in frames:
            peer.send(m)
        got = drain(w)
        for m in frames:
            w.send(m)
        sent = drain(peer)
        key = [(m.arbitration_id, m.is_extended_id, bytes(m.data), m.dlc) for m in frames]
        assert [(m.arbitration_id, m.is_extended_id, bytes(m.data), m.dlc) for m in got] == key
        assert [(m.arbitration_id, m.is_extended_id, bytes(m.data), m.dlc) for m in sent] == key
        assert w.events == []
        nsync = sum(1 for m in frames if m.arbitration_id == SYNC and not m.is_extended_id)
        assert w.cycle == 2 * nsync


def test_delegation_shutdown_filters_state_fileno(tmp_path):
    c = chan()
    inner = can.Bus(interface="virtual", channel=c)
    peer = can.Bus(interface="virtual", channel=c)
    w = FaultyBus(inner=inner, faults="drop:rate=0")
    assert w.inner is inner and w.channel_id == c       # backend attributes delegate
    assert "Virtual bus channel" in w.channel_info
    assert w.state == can.BusState.ACTIVE and w.protocol == inner.protocol
    with pytest.raises(NotImplementedError):
        w.fileno()
    # filters: only 0x181 is returned, but SYNC still counts
    w.set_filters([{"can_id": 0x181, "can_mask": 0x7FF}])
    lockstep_rx(peer, w, 1)
    peer.send(sync())
    peer.send(msg(0x181, b"\1"))
    peer.send(msg(0x182, b"\2"))
    assert ids(drain(w)) == [0x181] and w.cycle == 2
    with w:
        pass
    w.shutdown()  # idempotent
    with pytest.raises(can.CanOperationError):
        inner.send(msg(1))          # the inner bus was shut down with the wrapper
    peer.shutdown()


def test_close_inner_false_leaves_the_bus_open():
    c = chan()
    inner = can.Bus(interface="virtual", channel=c)
    w = wrap(inner, "drop:rate=0", close_inner=False)
    w.shutdown()
    inner.send(msg(1))  # still open
    inner.shutdown()


def test_own_echo_counts_sync_once():
    c = chan()
    with wrap(can.Bus(interface="virtual", channel=c, receive_own_messages=True),
              "drop:rate=0") as w:
        w.send(sync())
        assert ids(drain(w)) == [SYNC]
        assert w.cycle == 1


def test_can_bus_interface_and_entry_point():
    register_interface()
    c = chan()
    with can.Bus(interface="faulty", inner_interface="virtual", channel=c,
                 faults="drop:ids=0x181", seed=1) as w, \
            can.Bus(interface="virtual", channel=c) as peer:
        assert isinstance(w, FaultyBus)
        assert ids(lockstep_rx(peer, w, 1)[0]) == [SYNC] + [0x180 + n for n in range(2, 7)]
    with pytest.raises(can.CanInitializationError):
        can.Bus(interface="faulty", channel=c)   # no inner interface
    with pytest.raises(ConfigError):
        can.Bus(interface="faulty", inner_interface="virtual", channel=c, faults="drop:rat=1")
    tomllib = pytest.importorskip("tomllib")
    table = tomllib.loads((ROOT / "pyproject.toml").read_text())
    target = table["project"]["entry-points"]["can.interface"]["faulty"]
    assert target == "stewart_hil.inject.bus:FaultyBus"


# -----------------------------------------------------------------------------------------------
# Drop


def test_drop_rate_binomial_and_deterministic():
    def run(seed):
        peer, w = pair("drop:rate=0.1,ids=0x181", seed=seed)
        with peer, w:
            for i in range(4000):
                peer.send(msg(0x181, i.to_bytes(2, "little")))
                peer.send(msg(0x182, i.to_bytes(2, "little")))
            got = drain(w)
        kept = {int.from_bytes(m.data, "little") for m in got if m.arbitration_id == 0x181}
        assert sum(m.arbitration_id == 0x182 for m in got) == 4000   # other ids untouched
        assert len(w.events) == 4000 - len(kept)
        return sorted(set(range(4000)) - kept)

    dropped = run(7)
    # binomial(4000, 0.1): mean 400, sd 19; 5 sd
    assert abs(len(dropped) - 400) < 95
    assert run(7) == dropped and run(8) != dropped


def test_drop_id_ranges_direction_and_window():
    peer, w = pair("drop:ids=0x181-0x183|0x186,dir=rx,at=2,until=4", seed=0)
    with peer, w:
        got = lockstep_rx(peer, w, 5)
        want_all = [SYNC] + [0x180 + n for n in range(1, 7)]
        # cycle counted on the SYNC itself: the window covers the 2nd and 3rd SYNC's frames
        assert ids(got[0]) == want_all and ids(got[3]) == want_all and ids(got[4]) == want_all
        assert ids(got[1]) == ids(got[2]) == [SYNC, 0x184, 0x185]
        # dir=rx: what the wrapper sends is untouched
        w.send(msg(0x181))
        assert ids(drain(peer)) == [0x181]
        assert [(e.cycle, e.kind, e.cob_id, e.detail) for e in w.events[:4]] == [
            (2, "drop", 0x181, "rx"), (2, "drop", 0x182, "rx"), (2, "drop", 0x183, "rx"),
            (2, "drop", 0x186, "rx")]


def test_drop_tx_only():
    peer, w = pair("drop:dir=tx,ids=0x201")
    with peer, w:
        w.send(msg(0x201))
        w.send(msg(0x202))
        peer.send(msg(0x201))
        assert ids(drain(peer)) == [0x202]
        assert ids(drain(w)) == [0x201]
        assert w.events[0].detail == "tx"


def test_drop_bursts():
    peer, w = pair("drop:rate=0.02,burst=5,count=3,ids=0x181", seed=11)
    with peer, w:
        for i in range(2000):
            peer.send(msg(0x181, i.to_bytes(2, "little")))
        kept = {int.from_bytes(m.data, "little") for m in drain(w)}
    dropped = sorted(set(range(2000)) - kept)
    assert len(dropped) == 15                      # count=3 bursts of exactly 5
    runs = [list(g) for _, g in itertools.groupby(enumerate(dropped), lambda p: p[1] - p[0])]
    assert [len(r) for r in runs] == [5, 5, 5]
    assert [e.detail for e in w.events[:5]] == [f"rx burst {k}/5" for k in range(1, 6)]


# -----------------------------------------------------------------------------------------------
# Delay


def test_delay_in_syncs_rx_is_delivered_after_the_releasing_sync():
    peer, w = pair("delay:syncs=1,ids=0x183")
    with peer, w:
        got = lockstep_rx(peer, w, 3)
        assert ids(got[0]) == [SYNC, 0x181, 0x182, 0x184, 0x185, 0x186]
        # cycle 2: its own SYNC, the released 0x183 of cycle 1, then cycle 2's TPDOs minus 0x183
        assert ids(got[1]) == [SYNC, 0x183, 0x181, 0x182, 0x184, 0x185, 0x186]
        assert got[1][1].data[:2] == b"\0\0"      # the frame of cycle 0 (counter 0)
        assert w.pending == 1


def test_delay_in_syncs_rx_on_the_master_side_released_by_a_sent_sync():
    peer, w = pair("delay:syncs=1,ids=0x181")       # w is the master: it sends SYNC
    with peer, w:
        got = []
        for c in range(3):
            w.send(sync())
            peer.send(msg(0x181, [c]))
            peer.send(msg(0x182, [c]))
            got.append([(m.arbitration_id, m.data[0]) for m in drain(w)])
        assert got == [[(0x182, 0)], [(0x181, 0), (0x182, 1)], [(0x181, 1), (0x182, 2)]]
        assert ids(drain(peer)) == [SYNC] * 3


def test_delay_in_syncs_tx():
    peer, w = pair("delay:syncs=2,ids=0x201,dir=tx")
    with peer, w:
        out = []
        for c in range(4):
            w.send(sync())
            w.send(msg(0x201, [c]))
            w.send(msg(0x202, [c]))
            out.append([(m.arbitration_id, m.data[0] if m.data else None) for m in drain(peer)])
        assert out[0] == [(SYNC, None), (0x202, 0)]
        assert out[1] == [(SYNC, None), (0x202, 1)]
        assert out[2] == [(SYNC, None), (0x201, 0), (0x202, 2)]
        assert out[3] == [(SYNC, None), (0x201, 1), (0x202, 3)]


def test_delay_ms_rx_in_order_of_due_time():
    clock = FakeClock()
    peer, w = pair("delay:ms=1-9,ids=0x181-0x186", seed=5, clock=clock)
    with peer, w:
        for n in range(1, 7):
            peer.send(msg(0x180 + n))
        peer.send(msg(0x701))
        assert ids(drain(w)) == [0x701]            # everything else is held
        delays = {e.cob_id: float(e.detail.split()[1]) for e in w.events}
        assert len(set(delays.values())) == 6 and all(1 <= d <= 9 for d in delays.values())
        got = []
        for step in range(100):
            clock.t += 0.0001
            for m in drain(w):
                got.append((m.arbitration_id, clock.t))
        assert [a for a, _ in got] == sorted(delays, key=delays.get)
        for a, t in got:
            assert 0 <= t - 100.0 - delays[a] / 1000 < 0.00011


def test_delay_ms_tx_sent_on_a_later_call():
    clock = FakeClock()
    peer, w = pair("delay:ms=3,ids=0x201,dir=tx", clock=clock)
    with peer, w:
        w.send(msg(0x201, [1]))
        w.send(msg(0x202, [2]))
        assert ids(drain(peer)) == [0x202]
        clock.t += 0.002
        w.send(msg(0x203))
        assert ids(drain(peer)) == [0x203]
        clock.t += 0.0011
        assert w.recv(0) is None                  # a recv call flushes what fell due
        assert ids(drain(peer)) == [0x201]


def test_blocking_recv_wakes_for_a_delayed_frame():
    import time as _time

    peer, w = pair("delay:ms=20,ids=0x181")
    with peer, w:
        peer.send(msg(0x181))
        t0 = _time.monotonic()
        m = w.recv(timeout=1.0)
        assert m is not None and m.arbitration_id == 0x181
        assert _time.monotonic() - t0 < 0.9       # woke for the due time, not the timeout


# -----------------------------------------------------------------------------------------------
# Duplicate, corrupt


def test_duplicates_rx_and_tx():
    peer, w = pair("dup:copies=2,ids=0x181")
    with peer, w:
        peer.send(msg(0x181, [1, 2]))
        peer.send(msg(0x182, [3]))
        got = drain(w)
        assert ids(got) == [0x181, 0x181, 0x181, 0x182]
        assert len({id(m) for m in got}) == 4 and all(m.data == b"\1\2" for m in got[:3])
        w.send(msg(0x181, [9]))
        assert [(m.arbitration_id, bytes(m.data)) for m in drain(peer)] == [(0x181, b"\x09")] * 3
        assert [e.detail for e in w.events] == ["rx +2", "tx +2"]


def test_corrupt_dlc_fixed_and_random():
    peer, w = pair("corrupt:mode=dlc,dlc=3,ids=0x181;corrupt:mode=dlc,ids=0x182", seed=2)
    with peer, w:
        peer.send(msg(0x181, range(8)))
        for _ in range(50):
            peer.send(msg(0x182, [1, 2, 3, 4]))
        got = drain(w)
        assert bytes(got[0].data) == b"\0\1\2" and got[0].dlc == 3
        lens = {len(m.data) for m in got[1:]}
        assert 4 not in lens and len(lens) > 3 and lens <= set(range(9))
        assert all(m.dlc == len(m.data) for m in got)
        for m in got[1:]:
            k = min(len(m.data), 4)
            assert bytes(m.data[:k]) == b"\1\2\3\4"[:k] and not any(m.data[4:])
        assert w.events[0].detail == "rx dlc 8->3"


def test_corrupt_bits_and_bytes_and_tx_does_not_mutate():
    peer, w = pair("corrupt:mode=bit,n=3,dir=tx;corrupt:mode=byte,n=2,dir=rx", seed=4)
    with peer, w:
        original = msg(0x201, range(8))
        w.send(original)
        assert bytes(original.data) == bytes(range(8))
        sent = drain(peer)[0]
        diff = int.from_bytes(bytes(a ^ b for a, b in zip(sent.data, range(8))), "big")
        assert bin(diff).count("1") == 3
        peer.send(msg(0x181, range(8)))
        got = drain(w)[0]
        assert sum(a != b for a, b in zip(got.data, range(8))) == 2
        peer.send(msg(0x182))                   # nothing to corrupt in an empty frame
        assert drain(w)[0].data == b"" and len(w.events) == 2


# -----------------------------------------------------------------------------------------------
# Bus-off, silent node, EMCY, kill


def test_busoff_window():
    calls = []
    peer, w = pair("busoff:at=3,cycles=2",
                   hooks=[lambda *a: calls.append(a)])
    with peer, w:
        refused, received, states = [], [], []
        for c in range(1, 7):
            try:
                w.send(sync())
            except can.CanOperationError:
                refused.append(c)
            states.append(w.state)
            peer.send(msg(0x181, [c]))
            received += [m.data[0] for m in drain(w)]
        assert refused == [3, 4] and w.cycle == 6          # refused SYNCs still count
        assert received == [1, 2, 5, 6]
        assert states[2] == states[3] == can.BusState.ERROR
        assert states[1] == states[4] == can.BusState.ACTIVE
        assert calls == [("busoff", None, 3, None), ("busoff_end", None, 5, None)]
        kinds = [(e.cycle, e.cob_id, e.detail) for e in w.events]
        assert kinds == [(3, None, "start"), (3, SYNC, "tx refused"), (3, 0x181, "rx lost"),
                         (4, SYNC, "tx refused"), (4, 0x181, "rx lost"), (5, None, "end")]


def test_busoff_time_window():
    clock = FakeClock()
    peer, w = pair("busoff:t=1,dur=0.5", clock=clock)
    with peer, w:
        w.send(msg(0x201))
        clock.t += 1.0
        assert w.bus_off
        with pytest.raises(can.CanOperationError):
            w.send(msg(0x201))
        clock.t += 0.5
        w.send(msg(0x201))
        assert len(drain(peer)) == 2 and not w.bus_off


def test_silent_node():
    calls = []
    peer, w = pair("silent:node=3,at=2", hooks=[lambda *a: calls.append(a)])
    with peer, w:
        node3 = [0x183, 0x283, 0x383, 0x483, 0x583, 0x703, 0x083]
        got = []
        for c in range(3):
            peer.send(sync())
            for a in node3 + [0x184, 0x203, 0x603]:
                peer.send(msg(a, [c]))
            got.append(ids(drain(w)))
        assert got[0] == [SYNC] + node3 + [0x184, 0x203, 0x603]
        assert got[1] == got[2] == [SYNC, 0x184, 0x203, 0x603]
        w.send(msg(0x183))         # as the rig side would send it: dropped too
        w.send(msg(0x203))
        assert ids(drain(peer)) == [0x203]
        assert calls == [("silent", 3, 2, None)]
        assert w.events[0][2:] == ("silent", None, "start node 3")


def test_emcy_injection_frame_content_and_hook():
    calls = []
    peer, w = pair("emcy:node=2,at=3,code=0x2310;emcy:node=4,at=3,code=0xFF00,dir=tx,hook=0",
                   hooks=[lambda *a: calls.append(a)])
    with peer, w:
        got = lockstep_rx(peer, w, 3, nodes=[1])
        assert ids(got[2]) == [SYNC, 0x082, 0x181]      # right after the SYNC that fired it
        e = got[2][1]
        assert bytes(e.data) == bytes([0x10, 0x23, 0x03, 0, 0, 0, 0, 0]) and e.dlc == 8
        assert not e.is_extended_id
        tx = drain(peer)                                 # dir=tx: on the bus, to the peer
        assert ids(tx) == [0x084]
        assert bytes(tx[0].data) == bytes([0x00, 0xFF, 0x81, 0, 0, 0, 0, 0])
        assert calls == [("emcy", 2, 3, 0x2310)]
        assert [(ev.cycle, ev.kind, ev.cob_id) for ev in w.events] == [
            (3, "emcy", 0x082), (3, "emcy", 0x084)]
        assert emcy_frame(6, 0x7300).data == bytearray([0x00, 0x73, 0x01, 0, 0, 0, 0, 0])


def test_emcy_hook_only_and_time_trigger():
    clock = FakeClock()
    calls = []
    peer, w = pair("emcy:node=1,t=2,code=0x7300,frame=0", clock=clock,
                   hooks=[lambda *a: calls.append(a)])
    with peer, w:
        assert w.recv(0) is None and calls == []
        clock.t += 2.0
        assert w.recv(0) is None
        assert calls == [("emcy", 1, 0, 0x7300)] and w.events[0].detail.endswith("hooks 1")


def test_kill_rig_hook_kills_a_process():
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        peer, w = pair("kill_rig:at=2", hooks=[kill_process_hook(proc.pid)])
        with peer, w:
            w.send(sync())
            assert proc.poll() is None
            w.send(sync())
            assert proc.wait(timeout=10) == -signal.SIGKILL
            assert [(e.cycle, e.kind, e.detail) for e in w.events] == [(2, "kill_rig",
                                                                         "hooks 1")]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_hook_error_propagates_and_keeps_the_frame():
    def bad(kind, node, cycle, code):
        raise RuntimeError("hook failed")

    peer, w = pair("kill_rig:at=1", hooks=[bad])
    with peer, w:
        peer.send(sync())
        with pytest.raises(RuntimeError):
            w.recv(0)
        assert ids(drain(w)) == [SYNC]


# -----------------------------------------------------------------------------------------------
# Event log


def test_event_log_and_jsonl(tmp_path):
    log = tmp_path / "faults.jsonl"
    peer, w = pair("drop:ids=0x182,at=2;dup:ids=0x181,at=2,count=1", log_jsonl=log)
    with peer, w:
        lockstep_rx(peer, w, 3, nodes=[1, 2])
        evs = list(w.events)
    assert all(isinstance(e, FaultEvent) for e in evs)
    assert [(e.cycle, e.kind, e.cob_id, e.detail) for e in evs] == [
        (2, "dup", 0x181, "rx +1"), (2, "drop", 0x182, "rx"), (3, "drop", 0x182, "rx")]
    assert all(isinstance(e.t, float) for e in evs)
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    assert lines == [e._asdict() for e in evs]


def test_same_seed_same_events_across_directions():
    def run():
        peer, w = pair("drop:rate=0.3;dup:rate=0.2;corrupt:rate=0.2,mode=byte", seed=9)
        with peer, w:
            for c in range(100):
                w.send(sync())
                w.send(msg(0x201, [c, 1, 2, 3]))
                peer.send(msg(0x181, [c, 4, 5, 6]))
            drain(peer)
            rx = [(m.arbitration_id, bytes(m.data)) for m in drain(w)]
            return [(e.cycle, e.kind, e.cob_id, e.detail) for e in w.events], rx

    a, b = run(), run()
    assert a == b and len(a[0]) > 50


def test_spec_object_passed_directly():
    plan = parse_spec("drop:ids=0x181", seed=1)
    peer, w = pair(plan)
    with peer, w:
        assert ids(lockstep_rx(peer, w, 1, nodes=[1, 2])[0]) == [SYNC, 0x182]


def test_a_receiving_thread_and_a_sending_thread_stay_deterministic():
    """canopen's Notifier receives in a thread while the master sends: each direction draws
    from its own stream, so what is dropped does not depend on the interleaving."""
    import threading

    def run(threaded: bool):
        peer, w = pair("drop:rate=0.2;dup:rate=0.1", seed=5)
        with peer, w:
            rx: list[int] = []
            stop = threading.Event()

            def reader():
                while not stop.is_set() or w.pending:
                    m = w.recv(0.01)
                    if m is not None:
                        rx.append(m.data[0] | m.data[1] << 8)

            t = threading.Thread(target=reader) if threaded else None
            if t:
                t.start()
            for i in range(600):
                peer.send(msg(0x181, i.to_bytes(2, "little")))
                w.send(msg(0x201, i.to_bytes(2, "little")))
            if t:
                stop.set()
                t.join(10)
                rx += [m.data[0] | m.data[1] << 8 for m in drain(w)]
            else:
                rx = [m.data[0] | m.data[1] << 8 for m in drain(w)]
            tx = [m.data[0] | m.data[1] << 8 for m in drain(peer)]
            by_dir = sorted((e.detail, e.kind, e.cob_id) for e in w.events)
        return rx, tx, by_dir

    single = run(False)
    assert run(True) == single
    assert 0 < len(single[0]) < 700 and 0 < len(single[1]) < 700
