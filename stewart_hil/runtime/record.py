"""Run records: one row per cycle, streamed to ``run.bin`` as the run goes, with bounded memory.

The rows live in a shared-memory ring (:class:`stewart_hil.spool.Spool`) that a writer process
appends to ``run.bin`` (float64 rows, the column names in ``run.columns.json``); the control
thread fills a row in place and never writes a file. Summary statistics are kept incrementally,
block by block (:meth:`RunRecord.row` hands each completed block of rows to ``on_block``), so the
memory of a run does not grow with its length and closing it does not read it back. What remains
at close is a file, not a computation: ``run.json`` always; ``run.csv`` when asked (short runs,
``run.record.text_max_s``), else on request (:func:`export_csv`, ``stewart-hil export``).

A process killed without closing leaves ``run.bin`` complete up to the last row it began (the
writer drains what was published once its parent is gone); :func:`recover_csv` turns it into
``run.csv``.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from stewart_hil.spool import HEADER_BYTES, Spool
from stewart_hil.units import LEG_REPORT_UNIT, POSE_REPORT_UNITS, legs_to_report, pose_to_report

DOF = ("surge", "sway", "heave", "roll", "pitch", "yaw")
BLOCK_ROWS = 256           # rows per statistics block (and the ring is a multiple of it)
RING_ROWS = 1 << 15        # rows the ring holds: 51 s of real time at 1.57 ms


class RunRecord:
    """The rows of one run (``columns``), streamed to ``out_dir/run.bin``.

    :meth:`row` returns the next row (NaN-filled) to fill in place; the rows before it are then
    complete and go to the writer. Every ``block`` rows, ``on_block(rows)`` is called with the
    completed block (a read-only view, shape (block, ncols)) and at :meth:`close` with the rest:
    incremental statistics."""

    def __init__(self, out_dir: str | Path, columns: Sequence[str],
                 on_block: Callable[[np.ndarray], None] | None = None, *,
                 block: int = BLOCK_ROWS, ring_rows: int = RING_ROWS, poll_s: float = 0.05
                 ) -> None:
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.columns = list(columns)
        self.index = {c: i for i, c in enumerate(self.columns)}
        self.block = max(1, int(block))
        cap = max(self.block, int(ring_rows) // self.block * self.block)
        self.on_block = on_block
        (self.dir / "run.columns.json").write_text(json.dumps(self.columns))
        nc = len(self.columns)
        self.spool = Spool(self.dir / "run.bin", nc * 8, cap, poll_s=poll_s, name="rows")
        self._ring = np.frombuffer(self.spool.buf, dtype=np.float64, count=cap * nc,
                                   offset=HEADER_BYTES).reshape(cap, nc)
        self._cap = cap
        self.n = 0
        self._done = 0          # rows handed to on_block
        self.closed = False

    def row(self) -> np.ndarray:
        """The next row to fill in place (NaN where nothing is written)."""
        i = self.spool.reserve()
        self.spool.publish(i)                       # the rows before this one are complete
        if i - self._done >= self.block:
            self._hand_over(i)
        r = self._ring[i % self._cap]
        r.fill(np.nan)
        self.n = i + 1
        return r

    def _hand_over(self, end: int) -> None:
        start = self._done
        self._done = end
        if self.on_block is None or end <= start:
            return
        a, b = start % self._cap, end % self._cap or self._cap
        if b > a:
            self.on_block(self._ring[a:b])
        else:                                       # wraps (only when block does not divide)
            self.on_block(self._ring[a:])
            self.on_block(self._ring[:b])

    def hand_over(self) -> None:
        """Hand every row so far (all complete) to ``on_block`` now (before a summary)."""
        self._hand_over(self.n)

    def recent(self, k: int) -> np.ndarray:
        """A copy of the last ``k`` complete rows (for a live view)."""
        n = self.n - 1 if self.n else 0
        k = min(k, n, self._cap)
        idx = np.arange(n - k, n) % self._cap
        return self._ring[idx].copy()

    def close(self, summary: dict[str, Any], text: bool = True,
              on_rows_final: Callable[[], dict[str, Any]] | None = None) -> None:
        """Finish ``run.bin`` and write ``run.json`` (plus ``run.csv`` when ``text``);
        idempotent, safe to call from any exit path. ``on_rows_final()`` is called once run.bin
        is complete (run.mcap's writer finishes then); what it returns goes into run.json's
        ``record``."""
        if self.closed:
            return
        self.closed = True
        self._hand_over(self.n)
        self.spool.publish()
        del self._ring
        self.spool.close()
        summary = dict(summary)
        summary["rows"] = int(self.n)
        summary["record"] = {"rows_file": "run.bin", "columns_file": "run.columns.json",
                             "csv": bool(text), "ring_stalls": self.spool.stalls}
        if on_rows_final is not None:
            summary["record"].update(on_rows_final())
        if text:
            export_csv(self.dir)
        (self.dir / "run.json").write_text(json.dumps(_clean(summary), indent=2) + "\n")


def read_rows(run_dir: str | Path, mmap: bool = False) -> tuple[list[str], np.ndarray]:
    """(columns, rows (n, ncols)) of a run directory's ``run.bin``; a truncated last row is left
    out. ``mmap``: a read-only memory map instead of a copy (long runs)."""
    d = Path(run_dir)
    cols = json.loads((d / "run.columns.json").read_text())
    nc = len(cols)
    path = d / "run.bin"
    n = os.path.getsize(path) // (8 * nc)
    if mmap:
        if n == 0:
            return cols, np.zeros((0, nc))
        return cols, np.memmap(path, dtype=np.float64, mode="r", shape=(n, nc))
    raw = np.fromfile(path, dtype=np.float64, count=n * nc)
    return cols, raw.reshape(n, nc)


def export_csv(run_dir: str | Path, chunk: int = 1 << 16) -> Path:
    """Write ``run.csv`` from ``run.bin`` (in chunks: bounded memory); returns its path."""
    d = Path(run_dir)
    cols, rows = read_rows(d, mmap=True)
    tmp = d / "run.csv.tmp"
    with open(tmp, "w") as fh:
        fh.write(",".join(cols) + "\n")
        for a in range(0, rows.shape[0], chunk):
            np.savetxt(fh, rows[a:a + chunk], delimiter=",", fmt="%.9g")
    del rows
    out = d / "run.csv"
    os.replace(tmp, out)
    return out


def recover_csv(run_dir: str | Path) -> Path:
    """Rebuild ``run.csv`` from the ``run.bin`` a killed process left behind."""
    return export_csv(run_dir)


def _clean(obj: Any) -> Any:
    """JSON without NaN/inf (as null) and with numpy scalars/arrays converted."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    return obj


def percentiles(x: np.ndarray, scale: float = 1.0) -> dict[str, float | None]:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"p50": None, "p99": None, "max": None, "mean": None}
    return {"p50": float(np.percentile(x, 50)) * scale, "p99": float(np.percentile(x, 99)) * scale,
            "max": float(np.max(x)) * scale, "mean": float(np.mean(x)) * scale}


def tracking_errors(q_d: np.ndarray, q: np.ndarray, mask: np.ndarray | None = None
                    ) -> dict[str, dict[str, Any]]:
    """Per DOF max |error| and rms, rotation in degrees and translation in mm (as the paper)."""
    acc = PoseErrors()
    e = q - q_d
    acc.update(e if mask is None else e[mask])
    return acc.result()


def leg_tracking_errors(y_d: np.ndarray, y: np.ndarray, mask: np.ndarray | None = None
                        ) -> dict[str, Any]:
    """Joint-space tracking: per leg max |y - y_d| and rms (mm), and over all legs the largest
    max and the rms of all six (sqrt of the mean of the six legs' mean squares). What a
    friction compensation acts on directly: each leg's own force balance."""
    acc = LegErrors()
    e = y - y_d
    acc.update(e if mask is None else e[mask])
    return acc.result()


# ------------------------------------------------------------------------------------------------
# Incremental statistics (block by block; memory independent of the run's length)


class PoseErrors:
    """Per DOF max |e| and sum of e^2 over the finite values of pose errors (SI, shape (k, 6)),
    reported in mm and degrees (:func:`stewart_hil.units.pose_to_report`)."""

    def __init__(self) -> None:
        self.max = np.zeros(6)
        self.sumsq = np.zeros(6)
        self.count = np.zeros(6, dtype=np.int64)

    def update(self, e_si: np.ndarray) -> None:
        if e_si.shape[0] == 0:
            return
        e = pose_to_report(e_si)
        ok = np.isfinite(e)
        a = np.where(ok, np.abs(e), 0.0)
        np.maximum(self.max, a.max(axis=0), out=self.max)
        self.sumsq += (a * a).sum(axis=0)
        self.count += ok.sum(axis=0)

    def result(self) -> dict[str, dict[str, Any]]:
        out: dict[str, dict[str, Any]] = {}
        for i, name in enumerate(DOF):
            n = int(self.count[i])
            out[name] = {"max_abs_error": float(self.max[i]) if n else None,
                         "rms_error": math.sqrt(self.sumsq[i] / n) if n else None,
                         "unit": POSE_REPORT_UNITS[i]}
        return out


class LegErrors:
    """Per leg max |y - y_d| and sum of squares over the rows where all six are finite (m in,
    mm out)."""

    def __init__(self) -> None:
        self.max = np.zeros(6)
        self.sumsq = np.zeros(6)
        self.count = 0

    def update(self, e_si: np.ndarray) -> None:
        e = legs_to_report(e_si)
        e = e[np.all(np.isfinite(e), axis=1)]
        if e.shape[0] == 0:
            return
        np.maximum(self.max, np.abs(e).max(axis=0), out=self.max)
        self.sumsq += (e * e).sum(axis=0)
        self.count += e.shape[0]

    def result(self) -> dict[str, Any]:
        if not self.count:
            return {"max_abs_error": None, "rms_error": None, "max_abs_error_legs": None,
                    "rms_error_legs": None, "unit": LEG_REPORT_UNIT}
        ms = self.sumsq / self.count
        return {"max_abs_error": float(self.max.max()), "rms_error": float(math.sqrt(ms.mean())),
                "max_abs_error_legs": self.max.tolist(), "rms_error_legs": np.sqrt(ms).tolist(),
                "unit": LEG_REPORT_UNIT}


class Distribution:
    """Percentiles of a non-negative quantity from a fixed histogram: ``resolution`` wide bins up
    to ``limit`` (values above fall into the last bin); the maximum and the mean are exact.
    Bounded memory for any run length; p50/p99 to within one bin of numpy's (linear)
    percentiles."""

    def __init__(self, resolution: float = 1e-6, limit: float = 0.05) -> None:
        self.resolution = float(resolution)
        self.bins = int(math.ceil(limit / resolution)) + 1
        self.hist = np.zeros(self.bins, dtype=np.int64)
        self.n = 0
        self.total = 0.0
        self.max = -math.inf

    def update(self, x: np.ndarray) -> None:
        x = x[np.isfinite(x)]
        if x.size == 0:
            return
        idx = np.clip((np.maximum(x, 0.0) / self.resolution).astype(np.int64), 0, self.bins - 1)
        self.hist += np.bincount(idx, minlength=self.bins)
        self.n += x.size
        self.total += float(x.sum())
        self.max = max(self.max, float(x.max()))

    def quantile(self, q: float) -> float:
        """The ``q`` quantile (0..1): the centre of the bin that holds it (the maximum if that
        is lower)."""
        c = np.cumsum(self.hist)
        k = int(np.searchsorted(c, math.floor(q * (self.n - 1)) + 1))
        return min((k + 0.5) * self.resolution, self.max)

    def percentiles(self, scale: float = 1.0) -> dict[str, float | None]:
        if self.n == 0:
            return {"p50": None, "p99": None, "max": None, "mean": None}
        return {"p50": self.quantile(0.5) * scale, "p99": self.quantile(0.99) * scale,
                "max": self.max * scale, "mean": self.total / self.n * scale}
