"""Smoke tests of the real SocketCAN path on vcan0: raw sockets, python-can, two processes.

Run them with ``tools/vcan-vm .venv/bin/python -m pytest -m vcan --color=no tests/vcan``
(see tests/vcan/conftest.py for the skip/fail rules and the per-test timeout). Each test uses its
own CAN ids with kernel receive filters, so stray frames from another test cannot confuse it.
"""

from __future__ import annotations

import select
import socket
import struct
import subprocess
import sys
import textwrap
import time

import pytest

pytestmark = pytest.mark.vcan

CHANNEL = "vcan0"
RECV_TIMEOUT = 10.0  # seconds for one frame; generous, the guest's CPU is emulated

# struct can_frame: u32 can_id, u8 len, 3 pad bytes, 8 data bytes.
CAN_FRAME = struct.Struct("=IB3x8s")


def raw_socket(can_id: int) -> socket.socket:
    """A raw CAN socket on vcan0 that only receives standard frames with id ``can_id``."""
    sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    sock.setsockopt(
        socket.SOL_CAN_RAW,
        socket.CAN_RAW_FILTER,
        struct.pack("=II", can_id, socket.CAN_EFF_FLAG | socket.CAN_RTR_FLAG | socket.CAN_SFF_MASK),
    )
    sock.settimeout(RECV_TIMEOUT)
    sock.bind((CHANNEL,))
    return sock


def send_raw(sock: socket.socket, can_id: int, data: bytes) -> None:
    sock.send(CAN_FRAME.pack(can_id, len(data), data.ljust(8, b"\0")))


def recv_raw(sock: socket.socket) -> tuple[int, bytes]:
    can_id, length, data = CAN_FRAME.unpack(sock.recv(CAN_FRAME.size))
    return can_id, data[:length]


def test_raw_af_can_frame_between_two_sockets():
    with raw_socket(0x124) as a, raw_socket(0x123) as b:
        send_raw(a, 0x123, b"\x01\x02\x03")
        assert recv_raw(b) == (0x123, b"\x01\x02\x03")
        # ...and back: b answers on its own id, a (filtering 0x124) receives it.
        send_raw(b, 0x124, b"\xde\xad\xbe\xef\x00\x11\x22\x33")
        assert recv_raw(a) == (0x124, b"\xde\xad\xbe\xef\x00\x11\x22\x33")


def _bus(*ids: tuple[int, bool]):
    import can

    filters = [
        {"can_id": i, "can_mask": 0x1FFFFFFF if ext else 0x7FF, "extended": ext} for i, ext in ids
    ]
    return can.Bus(interface="socketcan", channel=CHANNEL, can_filters=filters)


def test_python_can_two_buses_send_and_receive():
    import can

    with _bus((0x200, False), (0x18FF0201, True)) as tx, _bus(
        (0x200, False), (0x18FF0201, True)
    ) as rx:
        frames = [
            can.Message(arbitration_id=0x200, data=b"\x10\x20", is_extended_id=False),
            can.Message(arbitration_id=0x18FF0201, data=bytes(range(8)), is_extended_id=True),
        ]
        for sent in frames:
            tx.send(sent)
            got = rx.recv(timeout=RECV_TIMEOUT)
            assert got is not None, f"no frame on {CHANNEL} within {RECV_TIMEOUT} s"
            assert got.arbitration_id == sent.arbitration_id
            assert got.is_extended_id == sent.is_extended_id
            assert bytes(got.data) == bytes(sent.data)
            assert got.channel == CHANNEL
        # The sender does not receive its own frames (receive_own_messages defaults to False).
        assert tx.recv(timeout=0.2) is None


# The echo peer: answers each frame with id 0x300 by id 0x301 with the data reversed, stops on
# id 0x3FF or after 60 s without traffic.
ECHO_PEER = textwrap.dedent(
    """
    import sys, can
    filters = [{"can_id": 0x300, "can_mask": 0x7FF}, {"can_id": 0x3FF, "can_mask": 0x7FF}]
    with can.Bus(interface="socketcan", channel=sys.argv[1], can_filters=filters) as bus:
        print("READY", flush=True)
        while (msg := bus.recv(timeout=60.0)) is not None and msg.arbitration_id == 0x300:
            bus.send(can.Message(arbitration_id=0x301, data=bytes(msg.data)[::-1],
                                 is_extended_id=False))
        print("DONE", flush=True)
    """
)


def _wait_for_line(proc: subprocess.Popen, expected: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        ready, _, _ = select.select([proc.stdout], [], [], left)
        if not ready:
            break
        line = proc.stdout.readline()
        if not line:  # EOF: the peer died
            pytest.fail(f"echo peer exited ({proc.wait(5)}) before printing {expected}")
        if line.strip() == expected:
            return
    pytest.fail(f"echo peer did not print {expected} within {timeout} s")


def test_round_trip_with_echo_process():
    import can

    proc = subprocess.Popen(
        [sys.executable, "-c", ECHO_PEER, CHANNEL], stdout=subprocess.PIPE, text=True
    )
    try:
        _wait_for_line(proc, "READY", timeout=90)  # `import can` alone is ~3 s in the guest
        with _bus((0x301, False)) as bus:
            for i in range(20):
                payload = bytes([i, i + 1, i + 2, 0xA5])
                bus.send(can.Message(arbitration_id=0x300, data=payload, is_extended_id=False))
                reply = bus.recv(timeout=RECV_TIMEOUT)
                assert reply is not None, f"no echo for frame {i} within {RECV_TIMEOUT} s"
                assert reply.arbitration_id == 0x301
                assert bytes(reply.data) == payload[::-1]
            bus.send(can.Message(arbitration_id=0x3FF, data=b"", is_extended_id=False))
        _wait_for_line(proc, "DONE", timeout=30)
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        proc.stdout.close()
