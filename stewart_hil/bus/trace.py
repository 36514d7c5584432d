"""Recording every CAN frame of a run in a standard python-can log format, and replaying it.

The recorder sits on the master's single send path and its single receive dispatch. In the hot
path it only appends a tuple ``(timestamp, can_id, data, is_rx)`` to a deque (about 0.2 us).

With ``flush_s > 0`` (runs) a background thread spools the frames every ``flush_s`` to
``<log>.spool``, a flat binary file of fixed 22-byte records (:data:`SPOOL`), in batches of
:data:`_BATCH` frames between GIL yields: about 1 us of Python per frame, so the control thread
never waits long for the GIL (formatting an ASC line costs 7.5 us per frame and, done during the
run, held the GIL in bursts that made real-time cycles late). :meth:`Recorder.close` spools the
rest and converts the spool into the python-can writer's format (``can.ASCWriter`` for ``.asc``,
``can.CanutilsLogWriter`` for candump ``.log``, ``can.BLFWriter`` for ``.blf``, chosen by
``can.log_format``), then removes the spool. A process killed before its close leaves the spool,
complete up to the last flush: ``python -m stewart_hil.bus.trace SPOOL [asc|log|blf]`` converts it.

With ``flush_s = 0`` (lockstep benchmarks, tests) the frames stay in memory and are written at
close. :meth:`Recorder.close` is idempotent, runs from ``DriveInterface.close`` on every exit
path, and is also registered with :mod:`atexit` as a backstop.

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
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterator

import can
import numpy as np
from numpy.typing import NDArray

from stewart_hil import cia402
from stewart_hil.bus.pdo import SYNC_COB_ID, PdoLayout
from stewart_hil.units import Scaling

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config

logger = logging.getLogger(__name__)

SUFFIX = {"asc": ".asc", "log": ".log", "blf": ".blf"}
_BATCH = 64  # frames spooled between two GIL yields of the writer thread (about 60 us)
#: one spooled frame: timestamp (s), arbitration id, dlc, flags (SPOOL_*), 8 data bytes
SPOOL = struct.Struct("<dIBB8s")
SPOOL_RX, SPOOL_EXTENDED, SPOOL_REMOTE, SPOOL_ERROR = 1, 2, 4, 8
SPOOL_SUFFIX = ".spool"


def log_path_for(path: str | Path, fmt: str) -> Path:
    """``path`` with the suffix of ``fmt`` (asc | log | blf) unless it already has it."""
    p = Path(path)
    suffix = SUFFIX[fmt]
    return p if p.suffix == suffix else p.with_name(p.name + suffix)


def _pack(item: "tuple[float, int, bytes, bool] | can.Message") -> bytes:
    if isinstance(item, can.Message):
        flags = ((SPOOL_RX if item.is_rx else 0) | (SPOOL_EXTENDED if item.is_extended_id else 0)
                 | (SPOOL_REMOTE if item.is_remote_frame else 0)
                 | (SPOOL_ERROR if item.is_error_frame else 0))
        return SPOOL.pack(item.timestamp, item.arbitration_id, item.dlc, flags,
                          bytes(item.data))
    ts, can_id, data, is_rx = item
    return SPOOL.pack(ts, can_id, len(data), SPOOL_RX if is_rx else 0, data)


def _message(item: "tuple[float, int, bytes, bool] | can.Message") -> can.Message:
    if isinstance(item, can.Message):
        return item
    ts, can_id, data, is_rx = item
    return can.Message(timestamp=ts, arbitration_id=can_id, data=data, is_extended_id=False,
                       is_rx=is_rx)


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
    """Appends frames in the hot path; spools them on a background thread (converted at close)
    or keeps them for close."""

    def __init__(self, path: str | Path, fmt: str = "asc", channel: str = "can0",
                 flush_s: float = 0.5) -> None:
        if fmt not in SUFFIX:
            raise ValueError(f"unknown log format {fmt!r} (asc, log, blf)")
        self.path = log_path_for(path, fmt)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = _open_writer(self.path, fmt, channel)
        self._queue: collections.deque[tuple[float, int, bytes, bool] | can.Message] = \
            collections.deque()
        #: hot path: ``record(timestamp, can_id, data, is_rx)``
        self.record = self._append
        #: frames written (spooled or, without a spool, written to the log)
        self.frames = 0
        self._lock = threading.Lock()  # one drainer at a time
        self._closed = False
        self._error: BaseException | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.spool_path: Path | None = None
        self._spool: Any = None
        if flush_s > 0:
            self.spool_path = self.path.with_name(self.path.name + SPOOL_SUFFIX)
            self._spool = open(self.spool_path, "wb")
            self._thread = threading.Thread(target=self._run, args=(flush_s,),
                                            name="can-log-writer", daemon=True)
            self._thread.start()
        atexit.register(self.close)

    def _append(self, timestamp: float, can_id: int, data: bytes, is_rx: bool) -> None:
        self._queue.append((timestamp, can_id, data, is_rx))

    def record_msg(self, msg: can.Message) -> None:
        """Record a frame as it is (remote, extended-id frames; not the hot path)."""
        self._queue.append(msg)

    def _run(self, flush_s: float) -> None:
        while not self._stop.wait(flush_s):
            self._drain(yield_gil=True)

    def _drain(self, yield_gil: bool) -> None:
        q = self._queue
        with self._lock:
            if self._error is not None:
                q.clear()
                return
            spool = self._spool
            n = 0
            try:
                if spool is not None:
                    pack = _pack
                    while q:
                        batch = []
                        while q and len(batch) < _BATCH:
                            batch.append(pack(q.popleft()))
                        spool.write(b"".join(batch))
                        n += len(batch)
                        if yield_gil:
                            time.sleep(0)
                    spool.flush()
                else:
                    write = self._writer.on_message_received
                    while q:
                        write(_message(q.popleft()))
                        n += 1
            except Exception as exc:  # disk full, ...: keep the run going, report at close
                self._error = exc
                logger.error("CAN log %s: writing failed: %s", self.path, exc)
            self.frames += n

    def flush(self) -> None:
        """Write everything recorded so far (blocking)."""
        if not self._closed:
            self._drain(yield_gil=False)

    def close(self) -> None:
        """Write the rest, convert the spool into the log, close the file. Idempotent. Raises
        the writer's error, if any (the spool is then kept)."""
        if self._closed:
            return
        self._closed = True
        atexit.unregister(self.close)
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        self._drain(yield_gil=False)
        if self._spool is not None:
            try:
                self._spool.close()
                if self._error is None:
                    write = self._writer.on_message_received
                    for msg in read_spool(self.spool_path):  # type: ignore[arg-type]
                        write(msg)
            except Exception as exc:
                self._error = self._error or exc
        try:
            self._writer.stop()
        except Exception as exc:
            self._error = self._error or exc
        if self._error is not None:
            keep = f" (frames kept in {self.spool_path})" if self.spool_path is not None and \
                self.spool_path.exists() else ""
            raise OSError(f"CAN log {self.path}: {self._error}{keep}") from self._error
        if self.spool_path is not None:
            self.spool_path.unlink(missing_ok=True)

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
