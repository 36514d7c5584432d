"""Run records: one row per cycle kept in a preallocated array, checkpointed to disk in raw
binary blocks as the run goes (cheap: no text formatting in the loop), and written out as
``run.csv`` + ``run.json`` on every exit path (normal end, safe stop, Ctrl-C, SIGTERM, an
exception in the loop)."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from stewart_hil.units import LEG_REPORT_UNIT, POSE_REPORT_UNITS, legs_to_report, pose_to_report

DOF = ("surge", "sway", "heave", "roll", "pitch", "yaw")


class RunRecord:
    def __init__(self, out_dir: str | Path, columns: Sequence[str], capacity: int,
                 checkpoint_every: int = 512) -> None:
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.columns = list(columns)
        self.index = {c: i for i, c in enumerate(self.columns)}
        self.capacity = max(int(capacity), 1)
        self.data = np.full((self.capacity, len(self.columns)), np.nan)
        self.n = 0
        self._flushed = 0
        self._every = checkpoint_every
        self._bin = open(self.dir / "run.bin", "wb")  # noqa: SIM115 - closed in close()
        (self.dir / "run.columns.json").write_text(json.dumps(self.columns))
        self.closed = False

    def row(self) -> np.ndarray:
        """The next row to fill in place (grows the buffer if a run outlives its estimate)."""
        if self.n - self._flushed >= self._every:
            self.checkpoint()  # rows before this one are complete
        if self.n >= self.capacity:
            self.data = np.concatenate([self.data, np.full_like(self.data, np.nan)])
            self.capacity = self.data.shape[0]
        r = self.data[self.n]
        self.n += 1
        return r

    def checkpoint(self) -> None:
        if self.closed or self.n == self._flushed:
            return
        self._bin.write(self.data[self._flushed:self.n].tobytes())
        self._bin.flush()
        self._flushed = self.n

    def rows(self) -> np.ndarray:
        return self.data[: self.n]

    def col(self, name: str) -> np.ndarray:
        return self.data[: self.n, self.index[name]]

    def cols(self, prefix: str, n: int = 6) -> np.ndarray:
        return np.stack([self.col(f"{prefix}{i}") for i in range(n)], axis=1)

    def close(self, summary: dict[str, Any]) -> None:
        """Write run.csv and run.json; idempotent, safe to call from any exit path."""
        if self.closed:
            return
        self.checkpoint()
        self._bin.close()
        self.closed = True
        rows = self.rows()
        tmp = self.dir / "run.csv.tmp"
        with open(tmp, "w") as fh:
            fh.write(",".join(self.columns) + "\n")
            if len(rows):
                np.savetxt(fh, rows, delimiter=",", fmt="%.9g")
        os.replace(tmp, self.dir / "run.csv")
        summary = dict(summary)
        summary["rows"] = int(self.n)
        (self.dir / "run.json").write_text(json.dumps(_clean(summary), indent=2) + "\n")
        (self.dir / "run.bin").unlink(missing_ok=True)
        (self.dir / "run.columns.json").unlink(missing_ok=True)


def recover_csv(run_dir: str | Path) -> Path:
    """Rebuild run.csv from the binary checkpoint a killed process left behind."""
    d = Path(run_dir)
    cols = json.loads((d / "run.columns.json").read_text())
    raw = np.fromfile(d / "run.bin", dtype=np.float64)
    rows = raw[: (raw.size // len(cols)) * len(cols)].reshape(-1, len(cols))
    out = d / "run.csv"
    with open(out, "w") as fh:
        fh.write(",".join(cols) + "\n")
        np.savetxt(fh, rows, delimiter=",", fmt="%.9g")
    return out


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
    e = pose_to_report(q - q_d)
    if mask is not None:
        e = e[mask]
    out: dict[str, dict[str, Any]] = {}
    for i, name in enumerate(DOF):
        unit = POSE_REPORT_UNITS[i]
        ei = e[:, i][np.isfinite(e[:, i])]
        out[name] = {"max_abs_error": float(np.max(np.abs(ei))) if ei.size else None,
                     "rms_error": float(np.sqrt(np.mean(ei**2))) if ei.size else None,
                     "unit": unit}
    return out


def leg_tracking_errors(y_d: np.ndarray, y: np.ndarray, mask: np.ndarray | None = None
                        ) -> dict[str, Any]:
    """Joint-space tracking: per leg max |y - y_d| and rms (mm), and over all legs the largest
    max and the rms of all six (sqrt of the mean of the six legs' mean squares). What a
    friction compensation acts on directly: each leg's own force balance."""
    e = legs_to_report(y - y_d)
    if mask is not None:
        e = e[mask]
    e = e[np.all(np.isfinite(e), axis=1)]
    if e.shape[0] == 0:
        return {"max_abs_error": None, "rms_error": None, "max_abs_error_legs": None,
                "rms_error_legs": None, "unit": LEG_REPORT_UNIT}
    mx = np.max(np.abs(e), axis=0)
    ms = np.mean(e**2, axis=0)
    return {"max_abs_error": float(mx.max()), "rms_error": float(math.sqrt(ms.mean())),
            "max_abs_error_legs": mx.tolist(), "rms_error_legs": np.sqrt(ms).tolist(),
            "unit": LEG_REPORT_UNIT}
