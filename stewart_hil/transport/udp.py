"""``udp_loopback``: a python-can bus between exactly two processes over loopback UDP.

    can.Bus(interface="udp_loopback", channel="127.0.0.1:47001>127.0.0.1:47002")
    can.Bus(interface="udp_loopback", local="127.0.0.1:47002", peer="127.0.0.1:47001")

The channel is ``LOCAL>PEER``: this end binds ``LOCAL`` and sends every frame to ``PEER``; the
other end uses the mirrored channel (``PEER>LOCAL``). Quote it in a shell (``>`` redirects).
Each address is ``HOST:PORT`` with ``HOST`` a loopback IP literal (127.0.0.0/8, ``[::1]``) or
``localhost``; anything else is refused with :class:`can.CanInitializationError`: this transport
never binds or sends to a network interface. ``LOCAL`` may use port 0 (the kernel picks one:
:attr:`UdpLoopbackBus.local_address`); ``PEER`` may not.

**It is not a CAN bus.** There is no arbitration (frames arrive in the order they were sent,
not by priority), no acknowledgement (a frame sent while the peer is not bound, or that finds the
peer's receive buffer full, is lost without an error on the sender), no error frames, no bus-off,
no bit timing (``bitrate`` is accepted and ignored), exactly two nodes. It exists to measure and
test the two-process path (master process + rig process) on a machine without SocketCAN.

Wire format: a datagram carries one or more CAN frames, back to back, in send order; each
frame, in network byte order::

    magic u8 (0x53) | flags u8 | seq u16 | arbitration id u32 | dlc u8 | data (dlc bytes)

``flags``: 0x01 extended id, 0x02 remote, 0x04 error frame, 0x08 CAN FD, 0x10 bit-rate switch,
0x20 error state indicator. A remote frame carries its dlc but no data. ``seq`` counts the
sender's frames modulo 2**16; the receiver uses it to count lost and out-of-order frames
(:attr:`UdpLoopbackBus.stats`). Datagrams from any address but the peer are dropped and
counted; a malformed frame is counted and drops itself and the rest of its datagram.

Sending is one ``sendto`` per frame, except inside :meth:`UdpLoopbackBus.burst`: the frames sent
in that block leave together in one datagram when it ends (a cycle's six RPDOs, or a rig's six
TPDOs: one system call and one wake-up of the peer instead of six). The frames and their order
are the same; only their grouping into datagrams changes (a datagram lost loses all its frames,
each counted as lost by the sequence numbers).

Receiving blocks in ``select`` with the caller's timeout (microsecond resolution; never a busy
wait); :meth:`shutdown` wakes a receiver blocked in another thread. The frames of one datagram
are returned by consecutive ``recv`` calls (the later ones without a system call): a caller
that waits on :meth:`UdpLoopbackBus.fileno` itself must first read with ``recv(0)`` until it
returns None.
"""

from __future__ import annotations

import collections
import ipaddress
import itertools
import select
import socket
import struct
import threading
import time
from typing import Any

from can import BusABC, CanInitializationError, CanOperationError, Message
from can.typechecking import CanFilters

INTERFACE = "udp_loopback"
MAGIC = 0x53
HEADER = struct.Struct("!BBHIB")
F_EXTENDED, F_REMOTE, F_ERROR, F_FD, F_BRS, F_ESI = 0x01, 0x02, 0x04, 0x08, 0x10, 0x20
_FD_LENGTHS = frozenset((0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64))
#: a burst's datagram is sent once it holds this many bytes (the block goes on in the next one)
BURST_BYTES = 1024
_MAX_DATAGRAM = BURST_BYTES + HEADER.size + 64
#: default receive buffer request (bytes; the kernel caps it at net.core.rmem_max)
RECEIVE_BUFFER = 1 << 20

Address = tuple[str, int]


def _parse_address(text: str, what: str, allow_port0: bool) -> tuple[int, Address]:
    """``HOST:PORT`` / ``[V6]:PORT`` -> (family, (host, port)); loopback hosts only."""
    s = str(text).strip()
    if s.startswith("["):
        host, sep, port_s = s[1:].partition("]:")
        if not sep:
            raise CanInitializationError(f"{INTERFACE}: {what} address {text!r}: expected "
                                         f"[IPV6]:PORT")
    else:
        host, sep, port_s = s.rpartition(":")
        if not sep or not host:
            raise CanInitializationError(f"{INTERFACE}: {what} address {text!r}: expected "
                                         f"HOST:PORT (e.g. 127.0.0.1:47001)")
    if host == "localhost":
        host = "127.0.0.1"
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        raise CanInitializationError(
            f"{INTERFACE}: {what} host {host!r} is not an IP address; use a loopback literal "
            f"(127.0.0.1, [::1]) or localhost, no other name is resolved") from None
    if not ip.is_loopback:
        raise CanInitializationError(
            f"{INTERFACE}: {what} address {ip} is not a loopback address; this interface binds "
            f"and sends only on loopback (127.0.0.0/8, ::1): it is a two-process test "
            f"transport, not a CAN-over-network tunnel")
    try:
        port = int(port_s)
    except ValueError:
        raise CanInitializationError(f"{INTERFACE}: {what} port {port_s!r} is not a number"
                                     ) from None
    if not (0 if allow_port0 else 1) <= port <= 65535:
        raise CanInitializationError(f"{INTERFACE}: {what} port {port} out of range "
                                     f"({'0' if allow_port0 else '1'}..65535)")
    family = socket.AF_INET6 if ip.version == 6 else socket.AF_INET
    return family, (str(ip), port)


def parse_channel(channel: str | None = None, local: str | None = None,
                  peer: str | None = None) -> tuple[int, Address, Address]:
    """(family, local, peer) from ``"LOCAL>PEER"`` and/or the ``local``/``peer`` keywords."""
    if channel is not None and str(channel).strip():
        a, sep, b = str(channel).partition(">")
        if not sep:
            raise CanInitializationError(
                f"{INTERFACE}: channel {channel!r}: expected LOCAL>PEER, e.g. "
                f"127.0.0.1:47001>127.0.0.1:47002 (the other end uses PEER>LOCAL)")
        if local is not None or peer is not None:
            raise CanInitializationError(f"{INTERFACE}: give either channel or local/peer, "
                                         f"not both")
        local, peer = a, b
    if local is None or peer is None:
        raise CanInitializationError(f"{INTERFACE}: needs channel='LOCAL>PEER' or both "
                                     f"local= and peer=")
    f1, la = _parse_address(local, "local", allow_port0=True)
    f2, pa = _parse_address(peer, "peer", allow_port0=False)
    if f1 != f2:
        raise CanInitializationError(f"{INTERFACE}: local {local} and peer {peer} are of "
                                     f"different address families")
    if la == pa:
        raise CanInitializationError(f"{INTERFACE}: local and peer are the same endpoint "
                                     f"{la[0]}:{la[1]}")
    return f1, la, pa


def free_ports(n: int = 2, host: str = "127.0.0.1") -> list[int]:
    """``n`` UDP ports free on ``host`` right now (bound once and released): a ``LOCAL>PEER``
    channel pair for two processes (tests, benchmarks)."""
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    try:
        for s in socks:
            s.bind((host, 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def _fmt(addr: Address) -> str:
    host, port = addr[0], addr[1]
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


class UdpLoopbackBus(BusABC):
    """One end of a two-endpoint loopback UDP link that carries CAN frames (see the module)."""

    def __init__(self, channel: Any = None, can_filters: CanFilters | None = None, *,
                 local: str | None = None, peer: str | None = None,
                 receive_buffer: int = RECEIVE_BUFFER, receive_own_messages: bool = False,
                 **kwargs: object) -> None:
        if receive_own_messages:
            raise CanInitializationError(f"{INTERFACE}: receive_own_messages is not supported")
        family, la, pa = parse_channel(channel, local, peer)
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            if receive_buffer:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, int(receive_buffer))
            sock.bind(la)
            sock.setblocking(False)
        except OSError as exc:
            sock.close()
            raise CanInitializationError(f"{INTERFACE}: cannot bind {_fmt(la)}: {exc}") from exc
        self._sock: socket.socket | None = sock
        self._fd = sock.fileno()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._rlist = [sock, self._wake_r]
        self.local_address: Address = sock.getsockname()[:2]
        self.peer_address: Address = pa
        self.receive_buffer = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        self.channel = f"{_fmt(self.local_address)}>{_fmt(pa)}"
        self.channel_info = f"{INTERFACE} {self.channel}"
        self._seq = itertools.count()
        self._rx_seq: int | None = None
        self._rxq: collections.deque[Message] = collections.deque()   # the rest of a datagram
        self._lock = threading.Lock()       # shutdown vs. send/recv bookkeeping; a burst's frames
        self._burst = _Burst(self)
        self._pending: list[bytes] = []     # a burst's frames, not sent yet
        self._pending_bytes = 0
        #: sent / received frames; lost (gaps in the peer's sequence), out_of_order (late or
        #: duplicated), foreign (datagrams not from the peer), malformed frames; peer_restarts
        #: (the peer's sequence began again at 0); datagrams sent and received
        self.stats = {"sent": 0, "received": 0, "lost": 0, "out_of_order": 0, "foreign": 0,
                      "malformed": 0, "peer_restarts": 0, "datagrams_sent": 0,
                      "datagrams_received": 0}
        super().__init__(channel=self.channel, can_filters=can_filters, **kwargs)

    # -- send -------------------------------------------------------------------------------

    def send(self, msg: Message, timeout: float | None = None) -> None:
        sock = self._sock
        if sock is None:
            raise CanOperationError(f"{INTERFACE}: send on a bus that is shut down")
        n = msg.dlc
        data = b"" if msg.is_remote_frame else bytes(msg.data)
        if msg.is_remote_frame:
            if n > 8:
                raise CanOperationError(f"{INTERFACE}: remote frame dlc {n} > 8")
        elif msg.is_fd:
            if len(data) not in _FD_LENGTHS:
                raise CanOperationError(f"{INTERFACE}: CAN FD data length {len(data)} invalid")
            n = len(data)
        else:
            if len(data) > 8:
                raise CanOperationError(f"{INTERFACE}: classical CAN frame with {len(data)} "
                                        f"data bytes")
            n = len(data)
        flags = ((F_EXTENDED if msg.is_extended_id else 0) | (F_REMOTE if msg.is_remote_frame
                 else 0) | (F_ERROR if msg.is_error_frame else 0) | (F_FD if msg.is_fd else 0)
                 | (F_BRS if msg.bitrate_switch else 0)
                 | (F_ESI if msg.error_state_indicator else 0))
        packet = HEADER.pack(MAGIC, flags, next(self._seq) & 0xFFFF,
                             msg.arbitration_id & 0x1FFFFFFF, n) + data
        if self._burst.depth:
            with self._lock:
                if self._burst.depth:
                    self._pending.append(packet)
                    self._pending_bytes += len(packet)
                    if self._pending_bytes >= BURST_BYTES:
                        self._flush(timeout)
                    return
        self._sendto(sock, packet, timeout)
        self.stats["sent"] += 1

    def burst(self) -> "_Burst":
        """A context manager: the frames sent inside the block (from any thread) leave in one
        datagram when it ends, in send order (a datagram is sent early once it holds
        ``BURST_BYTES``). A send error of that datagram is raised by the block's end as
        :class:`can.CanOperationError`, with ``frames`` set to how many frames it held."""
        return self._burst

    def _flush(self, timeout: float | None = None) -> None:
        """Send the burst's pending frames as one datagram (called with ``_lock``)."""
        frames = self._pending
        if not frames:
            return
        n = len(frames)
        packet = frames[0] if n == 1 else b"".join(frames)
        self._pending = []
        self._pending_bytes = 0
        sock = self._sock
        try:
            if sock is None:
                raise CanOperationError(f"{INTERFACE}: send on a bus that is shut down")
            self._sendto(sock, packet, timeout)
        except CanOperationError as exc:
            exc.frames = n  # type: ignore[attr-defined]
            raise
        self.stats["sent"] += n

    def _sendto(self, sock: socket.socket, packet: bytes, timeout: float | None) -> None:
        try:
            sock.sendto(packet, self.peer_address)
        except BlockingIOError:
            # the socket's own send buffer is full (not the peer's: that drops silently)
            _, w, _ = select.select([], [sock], [], timeout)
            if not w:
                raise CanOperationError(f"{INTERFACE}: send buffer full (timeout)") from None
            try:
                sock.sendto(packet, self.peer_address)
            except OSError as exc:
                raise CanOperationError(f"{INTERFACE}: send failed: {exc}") from exc
        except OSError as exc:
            raise CanOperationError(f"{INTERFACE}: send failed: {exc}") from exc
        self.stats["datagrams_sent"] += 1

    # -- receive ----------------------------------------------------------------------------

    def _recv_internal(self, timeout: float | None) -> tuple[Message | None, bool]:
        if self._rxq:
            return self._rxq.popleft(), False
        sock = self._sock
        if sock is None:
            raise CanOperationError(f"{INTERFACE}: recv on a bus that is shut down")
        deadline = None
        peer = self.peer_address
        while True:
            try:
                packet, addr = sock.recvfrom(_MAX_DATAGRAM + 1)
            except BlockingIOError:
                if timeout is None:
                    wait = None
                else:
                    now = time.perf_counter()
                    if deadline is None:
                        deadline = now + timeout
                    wait = deadline - now
                    if wait <= 0.0:
                        return None, False
                try:
                    ready, _, _ = select.select(self._rlist, [], [], wait)
                except ValueError:       # fd beyond FD_SETSIZE (or closed meanwhile)
                    if self._sock is None:
                        raise CanOperationError(f"{INTERFACE}: bus shut down while receiving"
                                                ) from None
                    ready = self._poll(wait)
                if self._sock is None:
                    raise CanOperationError(f"{INTERFACE}: bus shut down while receiving")
                if not ready:
                    return None, False
                continue
            except OSError as exc:
                if self._sock is None:
                    raise CanOperationError(f"{INTERFACE}: bus shut down while receiving"
                                            ) from exc
                raise CanOperationError(f"{INTERFACE}: receive failed: {exc}") from exc
            if addr[0] != peer[0] or addr[1] != peer[1]:
                self.stats["foreign"] += 1
                continue
            if self._decode(packet):
                return self._rxq.popleft(), False

    def _poll(self, wait: float | None) -> list[Any]:
        p = select.poll()
        p.register(self._fd, select.POLLIN)
        p.register(self._wake_r.fileno(), select.POLLIN)
        ms = None if wait is None else max(1, int(wait * 1000.0 + 0.999))
        return p.poll(ms)

    def _decode(self, packet: bytes) -> int:
        """Queue the frames of one datagram (``_rxq``); returns how many."""
        st = self.stats
        st["datagrams_received"] += 1
        size, total = HEADER.size, len(packet)
        now = time.time()
        channel = self.channel
        rxq = self._rxq
        pos = n = 0
        if not total:
            st["malformed"] += 1
        while pos < total:
            if total - pos < size:
                st["malformed"] += 1
                break
            magic, flags, seq, arb, dlc = HEADER.unpack_from(packet, pos)
            remote = bool(flags & F_REMOTE)
            fd = bool(flags & F_FD)
            end = pos + size + (0 if remote else dlc)
            if magic != MAGIC or end > total or (dlc not in _FD_LENGTHS if fd else dlc > 8) \
                    or (remote and fd):
                st["malformed"] += 1
                break
            data = packet[pos + size:end]
            pos = end
            last = self._rx_seq
            if last is not None:
                gap = (seq - last - 1) & 0xFFFF
                if gap:
                    if seq == 0:
                        st["peer_restarts"] += 1
                    elif gap < 0x8000:
                        st["lost"] += gap
                    else:
                        st["out_of_order"] += 1
                        seq = last            # keep the newest seen as the reference
            self._rx_seq = seq
            st["received"] += 1
            rxq.append(Message(timestamp=now, arbitration_id=arb,
                               is_extended_id=bool(flags & F_EXTENDED), is_remote_frame=remote,
                               is_error_frame=bool(flags & F_ERROR), is_fd=fd,
                               bitrate_switch=bool(flags & F_BRS),
                               error_state_indicator=bool(flags & F_ESI), dlc=dlc, data=data,
                               channel=channel, is_rx=True, check=False))
            n += 1
        return n

    # -- life cycle ---------------------------------------------------------------------------

    def fileno(self) -> int:
        if self._sock is None:
            raise CanOperationError(f"{INTERFACE}: bus is shut down")
        return self._fd

    def shutdown(self) -> None:
        """Close the socket (idempotent); a receiver blocked in another thread wakes up and
        gets :class:`can.CanOperationError`."""
        with self._lock:
            if self._is_shutdown:
                return
            super().shutdown()
            self._pending = []
            self._rxq.clear()
            sock, self._sock = self._sock, None
            try:
                self._wake_w.send(b"x")
            except OSError:
                pass
            if sock is not None:
                sock.close()
            self._wake_w.close()
            self._wake_r.close()

    @staticmethod
    def _detect_available_configs() -> list[dict[str, Any]]:
        return []


class _Burst:
    """:meth:`UdpLoopbackBus.burst` (a plain class: reused every cycle, no generator); blocks
    nest, the outermost one's end sends."""

    __slots__ = ("bus", "depth")

    def __init__(self, bus: UdpLoopbackBus) -> None:
        self.bus = bus
        self.depth = 0

    def __enter__(self) -> None:
        with self.bus._lock:
            self.depth += 1

    def __exit__(self, *exc: object) -> None:
        bus = self.bus
        with bus._lock:
            self.depth -= 1
            if not self.depth:
                bus._flush()
