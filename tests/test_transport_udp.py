"""udp_loopback (stewart_hil.transport.udp): frames across two processes, order, timeouts,
refusal of non-loopback addresses, shutdown.

Every test gets its own pair of free loopback ports; after the test both must be bindable again,
so a bus a test leaves open fails it.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import textwrap
import threading
import time

import can
import pytest

from stewart_hil.transport import UdpLoopbackBus, free_ports, parse_channel
from stewart_hil.transport.udp import HEADER, MAGIC

pytestmark = pytest.mark.filterwarnings("error::ResourceWarning")


@pytest.fixture
def ports():
    a, b = free_ports()
    yield a, b
    for p in (a, b):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", p))       # fails if a bus of the test is still open


def ends(ports):
    a, b = ports
    return (can.Bus(interface="udp_loopback", channel=f"127.0.0.1:{a}>127.0.0.1:{b}"),
            can.Bus(interface="udp_loopback", channel=f"127.0.0.1:{b}>127.0.0.1:{a}"))


# -- addresses ---------------------------------------------------------------------------------

@pytest.mark.parametrize("channel, kw, local, peer", [
    ("127.0.0.1:47001>127.0.0.1:47002", {}, ("127.0.0.1", 47001), ("127.0.0.1", 47002)),
    ("localhost:1>127.0.0.2:2", {}, ("127.0.0.1", 1), ("127.0.0.2", 2)),
    (" 127.0.0.1:0>127.0.0.1:9 ", {}, ("127.0.0.1", 0), ("127.0.0.1", 9)),
    ("[::1]:5000>[::1]:5001", {}, ("::1", 5000), ("::1", 5001)),
    (None, {"local": "127.0.0.1:7", "peer": "127.0.0.1:8"}, ("127.0.0.1", 7), ("127.0.0.1", 8)),
])
def test_parse_channel(channel, kw, local, peer):
    _, la, pa = parse_channel(channel, **kw)
    assert (la, pa) == (local, peer)


@pytest.mark.parametrize("channel, kw, says", [
    ("0.0.0.0:47001>127.0.0.1:47002", {}, "0.0.0.0 is not a loopback address"),
    ("127.0.0.1:47001>192.168.1.5:47002", {}, "192.168.1.5 is not a loopback address"),
    ("10.0.0.1:1>10.0.0.1:2", {}, "10.0.0.1 is not a loopback address"),
    ("[::]:1>[::1]:2", {}, ":: is not a loopback address"),
    ("[::1]:1>[2001:db8::1]:2", {}, "2001:db8::1 is not a loopback address"),
    ("example.com:1>127.0.0.1:2", {}, "'example.com' is not an IP address"),
    ("127.0.0.1:1>127.0.0.1", {}, "expected HOST:PORT"),
    ("127.0.0.1:1", {}, "expected LOCAL>PEER"),
    ("127.0.0.1:1>127.0.0.1:0", {}, "peer port 0 out of range"),
    ("127.0.0.1:70000>127.0.0.1:2", {}, "local port 70000 out of range"),
    ("127.0.0.1:x>127.0.0.1:2", {}, "local port 'x' is not a number"),
    ("127.0.0.1:5>127.0.0.1:5", {}, "same endpoint"),
    ("127.0.0.1:5>[::1]:6", {}, "different address families"),
    ("127.0.0.1:5>127.0.0.1:6", {"local": "127.0.0.1:5"}, "not both"),
    (None, {"local": "127.0.0.1:5"}, "needs channel"),
])
def test_refused_through_the_entry_point(channel, kw, says):
    with pytest.raises(can.CanInitializationError, match="udp_loopback") as ei:
        can.Bus(interface="udp_loopback", channel=channel, **kw)
    assert says in str(ei.value)


def test_port_in_use_is_refused(ports):
    a, b = ports
    with UdpLoopbackBus(f"127.0.0.1:{a}>127.0.0.1:{b}"):
        with pytest.raises(can.CanInitializationError, match=f"cannot bind 127.0.0.1:{a}"):
            UdpLoopbackBus(f"127.0.0.1:{a}>127.0.0.1:{b}")


def test_local_port_zero_and_ipv6():
    with UdpLoopbackBus("[::1]:0>[::1]:9") as bus:
        host, port = bus.local_address
        assert host == "::1" and port > 0
        assert bus.channel == f"[::1]:{port}>[::1]:9"
        assert bus.channel_info == f"udp_loopback {bus.channel}"


# -- frames ------------------------------------------------------------------------------------

def sample_frames() -> list[can.Message]:
    out = [can.Message(arbitration_id=0x080, data=b"", is_extended_id=False)]
    out += [can.Message(arbitration_id=0x181 + i, data=bytes(range(i, i + n)),
                        is_extended_id=False) for i, n in enumerate(range(9))]
    out += [
        can.Message(arbitration_id=0x1FFFFFFF, data=b"\xff" * 8, is_extended_id=True),
        can.Message(arbitration_id=0x601, is_remote_frame=True, dlc=5, is_extended_id=False),
        can.Message(arbitration_id=0x123, data=bytes(range(64)), is_fd=True, bitrate_switch=True,
                    error_state_indicator=True, is_extended_id=False),
        can.Message(arbitration_id=0x12, data=bytes(12), is_fd=True, is_extended_id=True),
        can.Message(arbitration_id=0x0, is_error_frame=True, data=b"\x04\x00", is_extended_id=False),
    ]
    return out


def same(a: can.Message, b: can.Message) -> bool:
    return (a.arbitration_id, a.is_extended_id, a.is_remote_frame, a.is_error_frame, a.is_fd,
            a.bitrate_switch, a.error_state_indicator, a.dlc, bytes(a.data)) == \
        (b.arbitration_id, b.is_extended_id, b.is_remote_frame, b.is_error_frame, b.is_fd,
         b.bitrate_switch, b.error_state_indicator, b.dlc, bytes(b.data))


def test_every_frame_kind_round_trips(ports):
    a, b = ends(ports)
    with a, b:
        for sent in sample_frames():
            a.send(sent)
            got = b.recv(2.0)
            assert got is not None and same(got, sent), (sent, got)
            assert got.is_rx and got.channel == b.channel
        assert b.recv(0) is None
        assert b.stats["received"] == len(sample_frames()) and b.stats["lost"] == 0


def test_invalid_frames_are_not_sent(ports):
    a, b = ends(ports)
    with a, b:
        for bad in (can.Message(arbitration_id=1, data=bytes(9), is_fd=True, check=False),
                    can.Message(arbitration_id=1, data=bytes(9), check=False),
                    can.Message(arbitration_id=1, is_remote_frame=True, dlc=9, check=False)):
            with pytest.raises(can.CanOperationError):
                a.send(bad)
        assert a.stats["sent"] == 0 and b.recv(0.05) is None


ECHO = textwrap.dedent("""
    import sys, can
    with can.Bus(interface="udp_loopback", channel=sys.argv[1]) as bus:
        print("READY", flush=True)
        while True:
            m = bus.recv(20.0)
            if m is None or m.arbitration_id == 0x7FF:
                break
            m.arbitration_id = (m.arbitration_id + 1) & 0x7FF if not m.is_extended_id \\
                else m.arbitration_id
            bus.send(m)
        print("DONE", bus.stats["received"], bus.stats["lost"], bus.stats["out_of_order"],
              flush=True)
""")


def test_two_processes_round_trip_in_order(ports):
    """A second process echoes every frame (id + 1); a burst of 1000 frames comes back complete
    and in order, then each sample frame kind one by one."""
    a, b = ports
    proc = subprocess.Popen([sys.executable, "-c", ECHO, f"127.0.0.1:{b}>127.0.0.1:{a}"],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "READY"
        with UdpLoopbackBus(f"127.0.0.1:{a}>127.0.0.1:{b}") as bus:
            n = 1000
            for i in range(n):
                bus.send(can.Message(arbitration_id=0x100 + (i % 0x600), is_extended_id=False,
                                     data=i.to_bytes(4, "little")))
            got = []
            while len(got) < n and (m := bus.recv(10.0)) is not None:
                got.append(m)
            assert [int.from_bytes(m.data, "little") for m in got] == list(range(n))
            assert [m.arbitration_id for m in got] == [0x101 + (i % 0x600) for i in range(n)]
            for sent in sample_frames():
                bus.send(sent)
                echo = bus.recv(10.0)
                assert echo is not None
                if not sent.is_extended_id:
                    assert echo.arbitration_id == (sent.arbitration_id + 1) & 0x7FF
                    echo.arbitration_id = sent.arbitration_id
                assert same(echo, sent), (sent, echo)
            bus.send(can.Message(arbitration_id=0x7FF, is_extended_id=False))
            assert bus.stats["lost"] == 0 and bus.stats["out_of_order"] == 0
        line = proc.stdout.readline().split()
        assert line == ["DONE", str(n + len(sample_frames()) + 1), "0", "0"], line
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        proc.stdout.close()


def test_foreign_malformed_and_lost_datagrams_are_counted(ports):
    """The peer is a plain UDP socket on the peer port: it can send malformed datagrams and skip
    sequence numbers; a third socket on another port is foreign."""
    a, b = ports
    with UdpLoopbackBus(f"127.0.0.1:{a}>127.0.0.1:{b}") as bus, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as peer, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger:
        peer.bind(("127.0.0.1", b))
        stranger.bind(("127.0.0.1", 0))

        def frame(seq: int, arb: int = 0x181, data: bytes = b"\x01\x02") -> bytes:
            return HEADER.pack(MAGIC, 0, seq, arb, len(data)) + data

        stranger.sendto(frame(0), ("127.0.0.1", a))
        for bad in (b"", b"\x53\x00", HEADER.pack(0x00, 0, 1, 0x181, 2) + b"\x01\x02",
                    HEADER.pack(MAGIC, 0, 1, 0x181, 3) + b"\x01\x02",       # dlc != data
                    HEADER.pack(MAGIC, 0, 1, 0x181, 9) + bytes(9),          # classical > 8
                    HEADER.pack(MAGIC, 0x08, 1, 0x181, 9) + bytes(9)):      # FD length 9
            peer.sendto(bad, ("127.0.0.1", a))
        peer.sendto(frame(10), ("127.0.0.1", a))
        peer.sendto(frame(13), ("127.0.0.1", a))       # 11, 12 lost
        peer.sendto(frame(12), ("127.0.0.1", a))       # late
        peer.sendto(frame(0), ("127.0.0.1", a))        # the peer started again
        got = [bus.recv(2.0) for _ in range(4)]
        assert all(m is not None and bytes(m.data) == b"\x01\x02" for m in got)
        assert bus.recv(0.05) is None
        assert bus.stats == {"sent": 0, "received": 4, "lost": 2, "out_of_order": 1,
                             "foreign": 1, "malformed": 6, "peer_restarts": 1,
                             "datagrams_sent": 0, "datagrams_received": 10}


def test_send_to_an_absent_peer_is_lost_silently(ports):
    a, b = ports
    with UdpLoopbackBus(f"127.0.0.1:{a}>127.0.0.1:{b}") as bus:
        for _ in range(3):
            bus.send(can.Message(arbitration_id=0x80, data=b"", is_extended_id=False))
        assert bus.stats["sent"] == 3
        assert bus.recv(0.02) is None      # no ICMP error surfaces on the next call either


def test_filters_apply(ports):
    a, b = ends(ports)
    with a, b:
        b.set_filters([{"can_id": 0x181, "can_mask": 0x7FF, "extended": False}])
        for arb in (0x182, 0x181):
            a.send(can.Message(arbitration_id=arb, data=b"\x00", is_extended_id=False))
        got = b.recv(2.0)
        assert got is not None and got.arbitration_id == 0x181
        assert b.recv(0.02) is None


# -- timeouts ----------------------------------------------------------------------------------

def test_recv_timeouts(ports):
    a, b = ends(ports)
    with a, b:
        assert b.recv(0) is None
        t0 = time.perf_counter()
        assert b.recv(0.05) is None
        assert time.perf_counter() - t0 >= 0.049
        a.send(can.Message(arbitration_id=0x1, data=b"", is_extended_id=False))
        assert b.recv(2.0) is not None


def test_blocking_recv_does_not_spin(ports):
    """A 0.3 s wait uses (almost) no CPU: the receiver blocks in select, no busy wait."""
    a, b = ends(ports)
    with a, b:
        out = {}

        def wait():
            c0 = time.thread_time()
            out["msg"] = b.recv(0.3)
            out["cpu"] = time.thread_time() - c0

        t = threading.Thread(target=wait)
        t.start()
        t.join(5)
        assert out["msg"] is None
        assert out["cpu"] < 0.05, out


def test_a_frame_wakes_a_blocked_receiver(ports):
    a, b = ends(ports)
    with a, b:
        out = {}
        t = threading.Thread(target=lambda: out.setdefault("msg", b.recv(None)))
        t.start()
        time.sleep(0.05)
        a.send(can.Message(arbitration_id=0x42, data=b"\x07", is_extended_id=False))
        t.join(5)
        assert not t.is_alive() and out["msg"].arbitration_id == 0x42


# -- shutdown ----------------------------------------------------------------------------------

def test_shutdown_is_idempotent_and_final(ports):
    a, b = ends(ports)
    b.shutdown()
    a.shutdown()
    a.shutdown()
    with b:                                  # the context manager exit calls shutdown again
        pass
    with pytest.raises(can.CanOperationError, match="shut down"):
        a.send(can.Message(arbitration_id=1, data=b"", is_extended_id=False))
    with pytest.raises(can.CanOperationError, match="shut down"):
        a.recv(0)
    with pytest.raises(can.CanOperationError, match="shut down"):
        a.fileno()


def test_shutdown_wakes_a_receiver_in_another_thread(ports):
    a, b = ends(ports)
    with a:
        out = {}

        def wait():
            try:
                b.recv(None)
            except can.CanOperationError as exc:
                out["err"] = str(exc)

        t = threading.Thread(target=wait)
        t.start()
        time.sleep(0.05)
        b.shutdown()
        t.join(5)
        assert not t.is_alive() and "shut down" in out["err"]


# -- bursts: several frames in one datagram ----------------------------------------------------

def _msg(arb: int, data: bytes = b"\x01") -> can.Message:
    return can.Message(arbitration_id=arb, data=data, is_extended_id=False)


def test_a_burst_sends_its_frames_in_one_datagram_in_order(ports):
    a, b = ends(ports)
    with a, b:
        with a.burst():
            for k in range(6):
                a.send(_msg(0x201 + k, bytes([k] * (k + 1))))
            with a.burst():                          # nested: the outer block's end sends
                a.send(_msg(0x080, b""))
            assert a.stats["datagrams_sent"] == 0 and b.recv(0.02) is None
        a.send(_msg(0x700 + 1, b"\x05"))             # outside: a datagram of its own
        got = [b.recv(2.0) for _ in range(8)]
        assert [m.arbitration_id for m in got] == [0x201, 0x202, 0x203, 0x204, 0x205, 0x206,
                                                   0x080, 0x701]
        assert [bytes(m.data) for m in got[:6]] == [bytes([k] * (k + 1)) for k in range(6)]
        assert b.recv(0.02) is None
        assert a.stats["sent"] == 8 and a.stats["datagrams_sent"] == 2
        assert b.stats["received"] == 8 and b.stats["datagrams_received"] == 2
        assert b.stats["lost"] == 0 and b.stats["malformed"] == 0


def test_a_long_burst_is_split_at_burst_bytes(ports):
    from stewart_hil.transport.udp import BURST_BYTES
    a, b = ends(ports)
    n = 2 * BURST_BYTES // (HEADER.size + 8) + 3
    with a, b:
        with a.burst():
            for k in range(n):
                a.send(_msg(0x181, k.to_bytes(8, "big")))
        got = [b.recv(2.0) for _ in range(n)]
        assert [int.from_bytes(m.data, "big") for m in got] == list(range(n))
        assert a.stats["datagrams_sent"] == 3 and b.stats["lost"] == 0


def test_a_lost_burst_counts_each_frame_and_a_bad_frame_keeps_the_ones_before(ports):
    """A plain socket as the peer sends datagrams of several frames: a gap of one whole
    datagram (six frames) is six lost frames; a malformed frame in the middle of a datagram
    drops itself and what follows, not the frames before it."""
    a, b = ports
    with UdpLoopbackBus(f"127.0.0.1:{a}>127.0.0.1:{b}") as bus, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as peer:
        peer.bind(("127.0.0.1", b))

        def frame(seq: int, arb: int = 0x181) -> bytes:
            return HEADER.pack(MAGIC, 0, seq, arb, 2) + b"\x01\x02"

        peer.sendto(b"".join(frame(s) for s in range(6)), ("127.0.0.1", a))
        peer.sendto(b"".join(frame(s) for s in range(12, 18)), ("127.0.0.1", a))  # 6-11 lost
        peer.sendto(frame(18) + frame(19) + HEADER.pack(0x00, 0, 20, 0x181, 2) + b"\x01\x02"
                    + frame(21), ("127.0.0.1", a))
        got = [bus.recv(2.0) for _ in range(14)]
        assert all(m is not None for m in got)
        assert bus.recv(0.05) is None
        st = bus.stats
        assert (st["received"], st["lost"], st["malformed"], st["datagrams_received"]) == \
            (14, 6, 1, 3)
