"""Recording every CAN frame of a run in a standard python-can log format, and replaying it.

The recorder sits on the master's single send path and its single receive dispatch. In the hot
path it only appends a tuple ``(timestamp, can_id, data, is_rx)`` to a deque (about 0.2 us);
:meth:`Recorder.commit` (the control loop calls it once per cycle, after the cycle's critical
path; service-mode traffic commits itself every few hundred frames) packs them into fixed 22-byte
records (:data:`SPOOL`) in a shared-memory ring that a writer process appends to ``<log>.spool``
(:class:`stewart_hil.spool.Spool`): no thread of the master formats or writes the log, and the
log does not grow in memory.

:meth:`Recorder.close` (idempotent; from ``DriveInterface.close`` on every exit path, and
:mod:`atexit` as a backstop) finishes the spool and, with ``text`` (short runs: the caller
decides, ``run.record.text_max_s``), converts it into the python-can writer's format
(``can.ASCWriter`` for ``.asc``, ``can.CanutilsLogWriter`` for candump ``.log``,
``can.BLFWriter`` for ``.blf``, chosen by ``can.log_format``; about 7.5 us a frame for ASC) and
removes it; otherwise the spool is the run's CAN log and ``python -m stewart_hil.bus.trace SPOOL
[asc|log|blf]`` (or ``stewart-hil export``) converts it on request. A killed process leaves the
spool complete up to its last commit.

:func:`replay` reads such a log back (``can.LogReader``, so any log a CAN tool wrote works too) and
recovers per cycle (one row per SYNC) the leg lengths from the position TPDOs and the commanded
torques from the torque RPDOs.
"""

from __future__ import annotations

import atexit
import collections
import logging
import struct
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterator

import can
import numpy as np
from numpy.typing import NDArray

from stewart_hil import cia402
from stewart_hil.bus.pdo import SYNC_COB_ID, PdoLayout
from stewart_hil.spool import HEADER_BYTES
from stewart_hil.units import Scaling

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config

logger = logging.getLogger(__name__)

SUFFIX = {"asc": ".asc", "log": ".log", "blf": ".blf"}
#: one spooled frame: timestamp (s), arbitration id, dlc, flags (SPOOL_*), 8 data bytes
SPOOL = struct.Struct("<dIBB8s")
SPOOL_RX, SPOOL_EXTENDED, SPOOL_REMOTE, SPOOL_ERROR = 1, 2, 4, 8
SPOOL_SUFFIX = ".spool"


def log_path_for(path: str | Path, fmt: str) -> Path:
    """``path`` with the suffix of ``fmt`` (asc | log | blf) unless it already has it."""
    p = Path(path)
    suffix = SUFFIX[fmt]
    return p if p.suffix == suffix else p.with_name(p.name + suffix)


def _pack_args(msg: can.Message) -> tuple[float, int, int, int, bytes]:
    """The :data:`SPOOL` fields of a frame recorded as a Message."""
    flags = ((SPOOL_RX if msg.is_rx else 0) | (SPOOL_EXTENDED if msg.is_extended_id else 0)
             | (SPOOL_REMOTE if msg.is_remote_frame else 0)
             | (SPOOL_ERROR if msg.is_error_frame else 0))
    return msg.timestamp, msg.arbitration_id, msg.dlc, flags, bytes(msg.data)


def read_spool(path: str | Path) -> Iterator[can.Message]:
    """The frames of a spool file, in order (a truncated last record is ignored)."""
    size = SPOOL.size
    with open(path, "rb") as fh:
        while True:
            chunk = fh.read(size * 4096)
            if not chunk:
                return
            whole = len(chunk) - len(chunk) % size
            for ts, cid, dlc, flags, data in SPOOL.iter_unpack(chunk[:whole]):
                remote = bool(flags & SPOOL_REMOTE)
                yield can.Message(timestamp=ts, arbitration_id=cid,
                                  is_extended_id=bool(flags & SPOOL_EXTENDED),
                                  is_remote_frame=remote,
                                  is_error_frame=bool(flags & SPOOL_ERROR),
                                  is_rx=bool(flags & SPOOL_RX), dlc=dlc,
                                  data=None if remote else data[:dlc])
            if whole < len(chunk):
                return


def convert_spool(spool: str | Path, fmt: str = "asc", channel: str = "can0",
                  out: str | Path | None = None) -> Path:
    """Write the frames of ``spool`` as a python-can log of ``fmt``; returns its path."""
    spool = Path(spool)
    if out is None:
        name = spool.name[:-len(SPOOL_SUFFIX)] if spool.name.endswith(SPOOL_SUFFIX) \
            else spool.name + ".converted"
        out = spool.with_name(name)
    path = log_path_for(out, fmt)
    writer = _open_writer(path, fmt, channel)
    try:
        for msg in read_spool(spool):
            writer.on_message_received(msg)
    finally:
        writer.stop()
    return path


def _open_writer(path: Path, fmt: str, channel: str) -> Any:
    kwargs: dict[str, Any] = {}
    if fmt == "log":
        # candump interface name: the configured channel if it looks like one
        kwargs["channel"] = channel if channel.replace("-", "").replace("_", "").isalnum() \
            else "can0"
    return can.Logger(str(path), **kwargs)


class Recorder:
    """Appends frames in the hot path; :meth:`commit` puts them into the spool's ring, a writer
    process writes them to ``<log>.spool``; at close the spool becomes the log (``text``)."""

    #: service-mode traffic (nobody calls commit) is committed every this many frames
    AUTO_COMMIT = 1024

    def __init__(self, path: str | Path, fmt: str = "asc", channel: str = "can0",
                 flush_s: float = 0.5, ring_frames: int = 1 << 19) -> None:
        if fmt not in SUFFIX:
            raise ValueError(f"unknown log format {fmt!r} (asc, log, blf)")
        from stewart_hil.spool import Spool

        self.path = log_path_for(path, fmt)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fmt = fmt
        self.channel = channel
        self._queue: collections.deque[tuple[float, int, bytes, bool] | can.Message] = \
            collections.deque()
        #: hot path: ``record(timestamp, can_id, data, is_rx)``
        self.record = self._append
        self.spool_path: Path = self.path.with_name(self.path.name + SPOOL_SUFFIX)
        self._spool = Spool(self.spool_path, SPOOL.size, ring_frames,
                            poll_s=flush_s if flush_s > 0 else 0.05, name="can")
        self._lock = threading.Lock()  # one committer at a time (service-mode threads)
        self._closed = False
        self._error: BaseException | None = None
        atexit.register(self.close)

    @property
    def ring_fd(self) -> int | None:
        """The file descriptor of the spool's shared ring (another process may map it to read:
        the live monitor), None once closed."""
        return None if self._closed else self._spool.fd

    @property
    def frames(self) -> int:
        """Frames written to the spool file so far."""
        return self._spool.written

    def _append(self, timestamp: float, can_id: int, data: bytes, is_rx: bool) -> None:
        q = self._queue
        q.append((timestamp, can_id, data, is_rx))
        if len(q) >= self.AUTO_COMMIT:
            self.commit()

    def retract(self, timestamp: float, can_id: int) -> None:
        """Take back a transmitted frame recorded just before a send that failed (cold path;
        best effort: a frame already committed stays in the log)."""
        with self._lock:
            q = self._queue
            for k in range(len(q) - 1, max(-1, len(q) - 64), -1):
                item = q[k]
                if type(item) is tuple:
                    if item[0] == timestamp and item[1] == can_id and not item[3]:
                        del q[k]
                        return
                elif item.timestamp == timestamp and item.arbitration_id == can_id:
                    del q[k]
                    return

    def record_msg(self, msg: can.Message) -> None:
        """Record a frame as it is (remote, extended-id frames; not the hot path)."""
        self._queue.append(msg)

    def commit(self) -> None:
        """Pack the frames recorded so far into the ring (about 0.6 us a frame) and publish
        them to the writer process."""
        q = self._queue
        if not q or self._closed:
            return
        with self._lock:
            sp = self._spool
            buf, pack_into, pack, size = sp.buf, SPOOL.pack_into, _pack_args, SPOOL.size
            try:
                while q:
                    # the ring's free room once, then plain arithmetic per frame
                    n = min(len(q), sp.room())
                    if n == 0:
                        sp.reserve()            # full: waits for the writer (or writes itself)
                        sp.count -= 1
                        continue
                    i = sp.count
                    cap, base = sp.capacity, HEADER_BYTES
                    try:
                        for _ in range(n):
                            item = q.popleft()
                            o = base + (i % cap) * size
                            if type(item) is tuple:
                                ts, cid, data, rx = item
                                pack_into(buf, o, ts, cid, len(data), SPOOL_RX if rx else 0,
                                          data)
                            else:
                                pack_into(buf, o, *pack(item))
                            i += 1
                    finally:
                        sp.count = i
            except (struct.error, TypeError, ValueError) as exc:   # a frame that cannot be
                self._error = self._error or exc                    # packed: report at close
                logger.error("CAN log %s: %s", self.path, exc)
            sp.publish()

    def flush(self) -> None:
        """Commit and wait until the writer has written everything so far (blocking)."""
        import time

        self.commit()
        target = self._spool.count
        while self._spool.written < target and not self._closed:
            time.sleep(0.005)

    def close(self, text: bool = True) -> None:
        """Write the rest; with ``text`` convert the spool into the log and remove it (else the
        spool is the log). Idempotent. Raises the writer's error, if any (the spool is kept)."""
        if self._closed:
            return
        self.commit()
        self._closed = True
        atexit.unregister(self.close)
        try:
            self._spool.close()
        except OSError as exc:
            self._error = self._error or exc
        if self._error is None and text:
            try:
                convert_spool(self.spool_path, self.fmt, self.channel, out=self.path)
            except Exception as exc:
                self._error = exc
            else:
                self.spool_path.unlink(missing_ok=True)
        if not text and self._error is None:
            self.path = self.spool_path
        if self._error is not None:
            raise OSError(f"CAN log {self.path}: {self._error} (frames kept in "
                          f"{self.spool_path})") from self._error

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ------------------------------------------------------------------------------------------------
# Replay


@dataclass(frozen=True)
class Replay:
    """Per cycle (one row per SYNC in the log, in order) what the log says.

    ``lengths_m`` (n_cycles, n_legs): leg lengths from the position TPDO that followed the SYNC
    (NaN where none did); ``torque_permille`` (n_cycles, n_legs): the torque RPDOs sent after that
    cycle's TPDOs and before the next SYNC (the command computed from that cycle's measurement;
    NaN where none); ``counts``: the raw positions (0 where missing)."""

    lengths_m: NDArray[np.float64]
    counts: NDArray[np.int64]
    torque_permille: NDArray[np.float64]
    frames: int
    ignored: int

    @property
    def cycles(self) -> int:
        return int(self.lengths_m.shape[0])


def replay(path: str | Path, cfg: "Config", layout: PdoLayout | None = None) -> Replay:
    """Read a CAN log (any format ``can.LogReader`` opens) and recover the per-cycle leg
    positions (0x6064 from the TPDOs) and commanded torques (0x6071 from the RPDOs)."""
    layout = layout or PdoLayout.from_config(cfg)
    scaling = Scaling.from_config(cfg)
    n = len(layout.node_ids)
    # COB-ID -> (leg, Struct, field position of the object, length)
    pos: dict[int, tuple[int, Any, int, int]] = {}
    trq: dict[int, tuple[int, Any, int, int]] = {}
    for table, specs, obj in ((pos, layout.tpdos, cia402.OD_POSITION_ACTUAL),
                              (trq, layout.rpdos, cia402.OD_TARGET_TORQUE)):
        for spec in specs:
            for k, e in enumerate(spec.entries):
                if e.index == obj:
                    for leg, node in enumerate(layout.node_ids):
                        table[spec.cob_id(node)] = (leg, spec.struct, k, spec.length)
    counts: list[list[int]] = []
    have: list[list[bool]] = []
    torque: list[list[float]] = []
    frames = ignored = 0
    with can.LogReader(str(path)) as reader:
        for msg in reader:
            frames += 1
            if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
                ignored += 1
                continue
            cid = msg.arbitration_id
            if cid == SYNC_COB_ID and len(msg.data) == 0:
                counts.append([0] * n)
                have.append([False] * n)
                torque.append([float("nan")] * n)
                continue
            if not counts:
                continue  # commissioning traffic before the first SYNC
            if cid in pos:
                leg, st, k, length = pos[cid]
                if len(msg.data) != length:
                    ignored += 1
                    continue
                counts[-1][leg] = st.unpack(bytes(msg.data))[k]
                have[-1][leg] = True
            elif cid in trq:
                leg, st, k, length = trq[cid]
                if len(msg.data) != length:
                    ignored += 1
                    continue
                torque[-1][leg] = float(st.unpack(bytes(msg.data))[k])
    c = np.asarray(counts, dtype=np.int64).reshape(-1, n)
    lengths = np.where(np.asarray(have, dtype=bool).reshape(-1, n),
                       scaling.counts_to_length(c), np.nan)
    return Replay(lengths, c, np.asarray(torque, dtype=float).reshape(-1, n), frames, ignored)


def main(argv: list[str] | None = None) -> int:
    """``python -m stewart_hil.bus.trace SPOOL [asc|log|blf]``: convert a spool left behind."""
    args = sys.argv[1:] if argv is None else argv
    if not args or len(args) > 2 or (len(args) == 2 and args[1] not in SUFFIX):
        print("usage: python -m stewart_hil.bus.trace SPOOL [asc|log|blf]", file=sys.stderr)
        return 2
    try:
        out = convert_spool(args[0], args[1] if len(args) == 2 else "asc")
    except OSError as exc:
        print(f"stewart_hil.bus.trace: {args[0]}: {exc}", file=sys.stderr)
        return 1
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
