"""The campaign store: one SQLite database, one row per finished run (docs/study.md, "The store").

Plain SQLite (stdlib), write-ahead log, one transaction per run: a campaign killed at any moment
leaves every run it had recorded and nothing half-written. Other tools read it directly::

    import sqlite3, pandas as pd
    df = pd.read_sql("SELECT * FROM runs", sqlite3.connect("study/campaign.sqlite"))

Tables:

- ``runs``: one row per run, keyed by ``run_key`` (a hash of what defines the run: the rig's
  configuration text, the controller, the motion and any overrides; ``variant`` is the name the
  report groups by). Fixed columns
  (:data:`RUN_COLUMNS`) plus one column per drawn parameter (``p_*``, added as they appear);
- ``rigs``: per rig index the drawn parameters as JSON and the configuration file's text;
- ``meta``: what the campaign was started with (seed, configuration hash); a resume must match.
"""

from __future__ import annotations

import json
import re
import sqlite3
import time
from pathlib import Path
from typing import Any, Iterable, Sequence

from stewart_hil.errors import ConfigError

STORE_NAME = "campaign.sqlite"

#: the fixed columns of ``runs`` and their SQL types (REAL numbers are SI or the report units
#: named in the column: deg/mm for pose errors, mm for legs, N, Hz, um)
RUN_COLUMNS: dict[str, str] = {
    "run_key": "TEXT PRIMARY KEY",
    "rig_index": "INTEGER",
    "controller": "TEXT",
    "variant": "TEXT",              # the label the report groups by: the law, or a variant's name
    "motion": "TEXT",
    "motion_source": "TEXT",
    "overrides": "TEXT",            # JSON list of --set expressions applied on top of the rig
    "status": "TEXT",               # ok | fault | error
    "reason": "TEXT",               # the stop reason, or what raised / why the task was lost
    "stop_reason": "TEXT",
    "fault": "INTEGER",
    "exit_code": "INTEGER",
    "dof": "TEXT",                  # the commanded DOF
    "unit": "TEXT",                 # its unit: deg or mm
    "max_abs_error": "REAL",        # max |error| of the commanded DOF over the evaluated window
    "rms_error": "REAL",
    **{f"e_{d}_{s}": "REAL" for d in ("surge", "sway", "heave", "roll", "pitch", "yaw")
       for s in ("max", "rms")},      # every DOF: mm (surge, sway, heave), deg (rotations)
    "leg_max_mm": "REAL",
    "leg_rms_mm": "REAL",
    **{f"leg{i}_{s}_mm": "REAL" for i in range(6) for s in ("max", "rms")},
    "fq_force_hf_rms_n": "REAL",
    "fq_force_hf_peak_hz": "REAL",
    "fq_motion_hf_rms_um": "REAL",
    "fq_force_rms_n": "REAL",
    "fq_force_ac_rms_n": "REAL",
    "fq_force_peak_n": "REAL",
    "fq_force_peak_ratio": "REAL",
    "fq_saturated_cycles": "INTEGER",
    "fq_samples": "INTEGER",
    "cycles": "INTEGER",
    "evaluated_cycles": "INTEGER",
    "wall_s": "REAL",               # the run in its worker, s
    "node": "TEXT",                 # host name and process id of the worker
    "ray_node": "TEXT",             # the Ray node it ran on (the first 16 hex digits of its id)
    "code_version": "TEXT",         # git describe of the worker's code, else the package version
    "config_hash": "TEXT",          # sha256 of the resolved configuration (canonical JSON)
    "finished_at": "TEXT",          # UTC, ISO 8601
}

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def _sql_type(value: Any) -> str:
    if isinstance(value, bool) or isinstance(value, int):
        return "INTEGER"
    if isinstance(value, float):
        return "REAL"
    return "TEXT"


class Store:
    """The SQLite store of one campaign directory. Use as a context manager or call close()."""

    def __init__(self, directory: str | Path) -> None:
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.path = self.dir / STORE_NAME
        try:
            self.db = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=FULL")
            cols = ", ".join(f"{k} {v}" for k, v in RUN_COLUMNS.items())
            with self._tx():
                self.db.execute(f"CREATE TABLE IF NOT EXISTS runs ({cols})")
                self.db.execute("CREATE TABLE IF NOT EXISTS rigs (rig_index INTEGER PRIMARY KEY, "
                                "params TEXT, config_text TEXT)")
                self.db.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, "
                                "value TEXT)")
        except sqlite3.DatabaseError as exc:
            raise ConfigError(str(self.path), "", f"not a campaign store: {exc}") from exc
        self._columns = self._read_columns()

    # --- plumbing ----------------------------------------------------------------------------
    def _tx(self) -> "_Transaction":
        return _Transaction(self.db)

    def _read_columns(self) -> set[str]:
        return {r[1] for r in self.db.execute("PRAGMA table_info(runs)")}

    def close(self) -> None:
        self.db.close()

    def __enter__(self) -> "Store":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # --- meta --------------------------------------------------------------------------------
    def meta(self) -> dict[str, Any]:
        return {k: json.loads(v) for k, v in self.db.execute("SELECT key, value FROM meta")}

    def set_meta(self, values: dict[str, Any]) -> None:
        with self._tx():
            for k, v in values.items():
                self.db.execute("INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)",
                                (k, json.dumps(v)))

    # --- rigs --------------------------------------------------------------------------------
    def put_rig(self, index: int, params: dict[str, Any], config_text: str) -> None:
        with self._tx():
            self.db.execute("INSERT OR REPLACE INTO rigs (rig_index, params, config_text) "
                            "VALUES (?, ?, ?)", (int(index), json.dumps(params), config_text))

    # --- runs --------------------------------------------------------------------------------
    def keys(self) -> set[str]:
        return {r[0] for r in self.db.execute("SELECT run_key FROM runs")}

    def error_keys(self) -> set[str]:
        return {r[0] for r in self.db.execute("SELECT run_key FROM runs WHERE status = 'error'")}

    def delete(self, keys: Iterable[str]) -> None:
        with self._tx():
            self.db.executemany("DELETE FROM runs WHERE run_key = ?", [(k,) for k in keys])

    def put(self, row: dict[str, Any]) -> bool:
        """Record one finished run in its own transaction (new parameter columns are added in
        the same transaction). False if a row with its key was there already (kept as it was)."""
        bad = [k for k in row if not _NAME.match(k)]
        if bad:
            raise ValueError(f"not a column name: {bad}")
        row = {k: (json.dumps(v) if isinstance(v, (list, dict)) else v) for k, v in row.items()}
        row.setdefault("finished_at", time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
        with self._tx():
            for k, v in row.items():
                if k not in self._columns:
                    self.db.execute(f"ALTER TABLE runs ADD COLUMN {k} {_sql_type(v)}")
                    self._columns.add(k)
            names = list(row)
            cur = self.db.execute(
                f"INSERT OR IGNORE INTO runs ({', '.join(names)}) "
                f"VALUES ({', '.join('?' for _ in names)})", [row[k] for k in names])
            return cur.rowcount == 1

    def rows(self, keys: Sequence[str] | None = None) -> list[dict[str, Any]]:
        """Every run (or those of ``keys``) as dicts, ordered by rig, controller, motion."""
        cur = self.db.execute("SELECT * FROM runs ORDER BY rig_index, controller, motion")
        names = [d[0] for d in cur.description]
        out = [dict(zip(names, r)) for r in cur]
        if keys is not None:
            want = set(keys)
            out = [r for r in out if r["run_key"] in want]
        return out

    def count(self) -> int:
        return int(self.db.execute("SELECT COUNT(*) FROM runs").fetchone()[0])


class _Transaction:
    """BEGIN IMMEDIATE ... COMMIT, ROLLBACK on any exception (autocommit connection)."""

    def __init__(self, db: sqlite3.Connection) -> None:
        self.db = db

    def __enter__(self) -> None:
        self.db.execute("BEGIN IMMEDIATE")

    def __exit__(self, exc_type: Any, *rest: Any) -> None:
        if exc_type is None:
            self.db.execute("COMMIT")
        else:
            self.db.execute("ROLLBACK")
