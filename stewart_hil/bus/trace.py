"""Recording every CAN frame of a run in a standard python-can log format, and replaying it.

The recorder sits on the master's single send path and its single receive dispatch. In the hot
path it only appends a tuple ``(timestamp, can_id, data, is_rx)`` to a deque (about 0.2 us); a
background thread turns the tuples into :class:`can.Message` objects and hands them to the
python-can writer (``can.ASCWriter`` for ``.asc``, ``can.CanutilsLogWriter`` for candump ``.log``,
``can.BLFWriter`` for ``.blf``, chosen by ``can.log_format``) in small batches, yielding the GIL
between batches. With ``flush_s = 0`` everything is written at :meth:`Recorder.close` instead
(lockstep benchmarks). :meth:`Recorder.close` is idempotent, runs from ``DriveInterface.close`` on
every exit path, and is also registered with :mod:`atexit` as a backstop.

:func:`replay` reads such a log back (``can.LogReader``, so any log a CAN tool wrote works too) and
recovers per cycle (one row per SYNC) the leg lengths from the position TPDOs and the commanded
torques from the torque RPDOs.
"""

from __future__ import annotations

import atexit
import collections
import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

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
_BATCH = 256  # frames written between two GIL yields of the writer thread


def log_path_for(path: str | Path, fmt: str) -> Path:
    """``path`` with the suffix of ``fmt`` (asc | log | blf) unless it already has it."""
    p = Path(path)
    suffix = SUFFIX[fmt]
    return p if p.suffix == suffix else p.with_name(p.name + suffix)


class Recorder:
    """Appends frames in the hot path; writes them on a background thread or at close."""

    def __init__(self, path: str | Path, fmt: str = "asc", channel: str = "can0",
                 flush_s: float = 0.5) -> None:
        if fmt not in SUFFIX:
            raise ValueError(f"unknown log format {fmt!r} (asc, log, blf)")
        self.path = log_path_for(path, fmt)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        kwargs: dict[str, Any] = {}
        if fmt == "log":
            # candump interface name: the configured channel if it looks like one
            kwargs["channel"] = channel if channel.replace("-", "").replace("_", "").isalnum() \
                else "can0"
        self._writer = can.Logger(str(self.path), **kwargs)
        self._queue: collections.deque[tuple[float, int, bytes, bool] | can.Message] = \
            collections.deque()
        #: hot path: ``record(timestamp, can_id, data, is_rx)``
        self.record = self._append
        self.frames = 0
        self._lock = threading.Lock()  # one drainer at a time
        self._closed = False
        self._error: BaseException | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if flush_s > 0:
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
            write = self._writer.on_message_received
            n = 0
            try:
                while q:
                    item = q.popleft()
                    if isinstance(item, can.Message):
                        write(item)
                    else:
                        ts, can_id, data, is_rx = item
                        write(can.Message(timestamp=ts, arbitration_id=can_id, data=data,
                                          is_extended_id=False, is_rx=is_rx))
                    n += 1
                    if yield_gil and n % _BATCH == 0:
                        time.sleep(0)
            except Exception as exc:  # disk full, ...: keep the run going, report at close
                self._error = exc
                logger.error("CAN log %s: writing failed: %s", self.path, exc)
            self.frames += n

    def flush(self) -> None:
        """Write everything recorded so far (blocking)."""
        if not self._closed:
            self._drain(yield_gil=False)

    def close(self) -> None:
        """Write the rest, close the file. Idempotent. Raises the writer's error, if any."""
        if self._closed:
            return
        self._closed = True
        atexit.unregister(self.close)
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        self._drain(yield_gil=False)
        try:
            self._writer.stop()
        except Exception as exc:
            self._error = self._error or exc
        if self._error is not None:
            raise OSError(f"CAN log {self.path}: {self._error}") from self._error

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
