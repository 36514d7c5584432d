"""Helpers of the campaign tests: a short motion, listening sockets by process, process groups."""

from __future__ import annotations

import ipaddress
import os
import signal
import socket
import time
from pathlib import Path

#: one 2 Hz roll period with short ramps: a run of about 1,350 cycles (a few seconds)
SHORT_STUDY_MOTION = """\
trajectory:
  description: "a short roll for the campaign tests"
  sines:
    - {dof: roll, amplitude: 1.0, frequency_hz: 2.0}
  periods: 1
  ramp_in_s: 0.2
  ramp_out_s: 0.1
  hold_start_s: 0.05
  hold_end_s: 0.05
"""
#: the rig starts 5 cm low (rig.initial_pose): a 0.6 s move to the start stays inside the
#: cylinders' speed limit
SHORT_SETS = ("run.move_to_start_s=0.6",)


def write_motion(directory: Path) -> Path:
    p = Path(directory) / "shortroll.yaml"
    p.write_text(SHORT_STUDY_MOTION)
    return p


def _ppids() -> dict[int, int]:
    out = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = Path(f"/proc/{d}/stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        out[int(d)] = int(fields[1])
    return out


def descendants(root: int) -> set[int]:
    """``root`` and every process below it."""
    children: dict[int, list[int]] = {}
    for pid, ppid in _ppids().items():
        children.setdefault(ppid, []).append(pid)
    out, todo = set(), [root]
    while todo:
        p = todo.pop()
        if p in out:
            continue
        out.add(p)
        todo.extend(children.get(p, []))
    return out


def group_members(pgid: int) -> set[int]:
    """The live processes of process group ``pgid``."""
    out = set()
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            fields = Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            out.add(int(d))
    return out


def _addr(hexaddr: str, v6: bool) -> ipaddress._BaseAddress:
    raw = bytes.fromhex(hexaddr)
    if not v6:
        return ipaddress.IPv4Address(raw[::-1])
    # four 32-bit words, each in host (little-endian) order
    return ipaddress.IPv6Address(b"".join(raw[i:i + 4][::-1] for i in range(0, 16, 4)))


def listening_sockets(pids: set[int]) -> list[tuple[str, int, int]]:
    """(address, port, pid) of every listening TCP socket the processes ``pids`` hold (what
    ``ss -ltnp`` shows for them), read from /proc."""
    inodes: dict[int, int] = {}
    for pid in pids:
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
        except OSError:
            continue
        for fd in fds:
            try:
                link = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if link.startswith("socket:["):
                inodes[int(link[8:-1])] = pid
    out = []
    for name, v6 in (("tcp", False), ("tcp6", True)):
        try:
            lines = Path(f"/proc/net/{name}").read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            parts = line.split()
            if parts[3] != "0A":            # TCP_LISTEN
                continue
            inode = int(parts[9])
            if inode in inodes:
                host, port = parts[1].split(":")
                out.append((str(_addr(host, v6)), int(port, 16), inodes[inode]))
    return out


def is_loopback(address: str) -> bool:
    ip = ipaddress.ip_address(address)
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return ip.is_loopback


def stop_group(pgid: int, grace_s: float = 15.0) -> None:
    """End process group ``pgid`` (one this test started): SIGTERM, then SIGKILL after
    ``grace_s``."""
    for sig, wait in ((signal.SIGTERM, grace_s), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(pgid, sig)
        except ProcessLookupError:
            return
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline:
            if not group_members(pgid):
                return
            time.sleep(0.2)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
