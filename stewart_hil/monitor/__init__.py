"""The monitor: the run's channels in Foxglove, live (``--monitor``) and in ``run.mcap``.

One set of channels (:mod:`.channels`: topics, JSON schemas, the messages of a record row, the
3-D scene of the platform, events as ``foxglove.Log``) feeds two sinks, each in a process of its
own, so that the control thread never encodes or publishes anything:

- :mod:`.live`: ``--monitor [HOST:]PORT`` starts a child process that maps the rows' ring (and
  the CAN log's ring) read-only, as the ``--live`` view does, and serves the channels with the
  Foxglove SDK's WebSocket server (``foxglove-sdk``, the ``[monitor]`` extra), decimated to
  ``run.monitor.rate_hz``;
- :mod:`.mcap`: ``run.mcap`` (the ``mcap`` library), written by another child process from
  ``run.bin`` and the CAN spool (from the loop's end by default, ``run.record.mcap``): every row,
  every frame, nothing dropped; ``stewart-hil export DIR`` writes it after the run.

docs/monitor.md describes the channels, what is decimated or dropped and how it is counted.
"""

from __future__ import annotations

import ipaddress
import socket
from dataclasses import dataclass

from stewart_hil.errors import ConfigError

#: the host the monitor binds to unless the user names another
DEFAULT_HOST = "127.0.0.1"


@dataclass(frozen=True)
class MonitorAddress:
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.host}:{self.port}" if ":" not in self.host else f"[{self.host}]:{self.port}"


def parse_address(value: str, option: str = "--monitor") -> MonitorAddress:
    """``PORT``, ``HOST:PORT`` or ``[IPv6]:PORT``; the host defaults to 127.0.0.1 (loopback:
    another host only when the user names one). Raises ConfigError naming ``option``."""
    text = str(value).strip()
    host, port_s = DEFAULT_HOST, text
    if text.startswith("["):
        end = text.find("]")
        if end < 0 or text[end + 1:end + 2] != ":":
            raise ConfigError(option, text, "expected [IPv6]:PORT, HOST:PORT or PORT")
        host, port_s = text[1:end], text[end + 2:]
    elif ":" in text:
        host, _, port_s = text.rpartition(":")
        if not host or ":" in host:
            raise ConfigError(option, text, "expected PORT, HOST:PORT or [IPv6]:PORT")
    try:
        port = int(port_s)
    except ValueError:
        raise ConfigError(option, text, f"port {port_s!r} is not a number "
                                        f"(expected PORT, HOST:PORT or [IPv6]:PORT)") from None
    if not 1 <= port <= 65535:
        raise ConfigError(option, text, f"port {port} outside 1..65535")
    if not host.strip():
        raise ConfigError(option, text, "empty host")
    return MonitorAddress(host, port)


def check_address(addr: MonitorAddress, option: str = "--monitor") -> None:
    """Refuse, before anything moves, an address that cannot be listened on: a host that does not
    resolve, an address not on this machine, a port in use (a trial bind, released at once)."""
    try:
        infos = socket.getaddrinfo(addr.host, addr.port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise ConfigError(option, str(addr), f"host {addr.host!r} does not resolve "
                                             f"({exc.strerror})") from None
    family, _, _, _, sockaddr = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as s:
        try:
            s.bind(sockaddr)
        except OSError as exc:
            what = "port in use" if exc.errno == 98 else (exc.strerror or str(exc))
            raise ConfigError(option, str(addr), f"cannot listen on {addr}: {what}") from None


def free_tcp_port(host: str = DEFAULT_HOST) -> int:
    """A TCP port free on ``host`` right now (bound once and released: tests, benchmarks)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def is_loopback(host: str) -> bool:
    """Whether ``host`` names a loopback address (127.0.0.0/8, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def require_sdk(option: str = "--monitor") -> None:
    """One line when the Foxglove SDK (the ``[monitor]`` extra) is not installed."""
    import importlib.util

    if importlib.util.find_spec("foxglove") is None:
        raise ConfigError(option, "", "the live view needs the Foxglove SDK: pip install "
                                      "'stewart-hil[monitor]' (or foxglove-sdk)")


__all__ = ["DEFAULT_HOST", "MonitorAddress", "check_address", "free_tcp_port", "is_loopback",
           "parse_address", "require_sdk"]
