"""The live view of a running loop (rich), drawn by another process from the record's ring.

The control thread never formats text and shares its GIL with nothing: the view is a child
process (``python -m stewart_hil.runtime.live``) that maps the shared-memory ring the run's rows
stream through (:class:`stewart_hil.runtime.record.RunRecord`) and reads the newest rows a few
times a second. It only reads: a slow or stopped view costs the loop nothing. Rows it misses
(when the ring wrapped between two looks, in a fast lockstep run) are left out of its running
counts, which are a view, not the record.
"""

from __future__ import annotations

import json
import math
import mmap
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from stewart_hil.units import POSE_REPORT_UNITS

DOF = ("surge", "sway", "heave", "roll", "pitch", "yaw")
_PHASE_NAMES = {0: "start", 1: "motion", 2: "stop", 3: "hold", 4: "safe_stop", 5: "enable"}


class LiveView:
    """Context manager: with ``enabled``, a child process draws the view of ``record``'s rows
    until the block ends."""

    def __init__(self, enabled: bool, title: str, record: Any = None, bus_load: float = 0.0,
                 period_s: float = 0.00157, late_fraction: float = 0.5,
                 refresh_hz: float = 4.0) -> None:
        self.enabled = bool(enabled) and record is not None
        self.title = title
        self.record = record
        self.args = {"title": title, "bus_load": float(bus_load), "period_s": float(period_s),
                     "late_fraction": float(late_fraction), "refresh_s": 1.0 / refresh_hz}
        self._proc: subprocess.Popen[bytes] | None = None

    def __enter__(self) -> "LiveView":
        if self.enabled:
            sp = self.record.spool
            spec = dict(self.args, fd=sp.fd, columns=str(self.record.dir / "run.columns.json"))
            try:
                self._proc = subprocess.Popen(
                    [sys.executable, "-m", "stewart_hil.runtime.live", json.dumps(spec)],
                    pass_fds=(sp.fd,), stdin=subprocess.PIPE, close_fds=True)
            except OSError:
                self._proc = None       # no view: the run goes on without it
        return self

    def __exit__(self, *exc: Any) -> None:
        p = self._proc
        if p is None:
            return
        try:
            if p.stdin is not None:
                p.stdin.close()         # the view draws its last table and ends
            p.wait(timeout=3.0)
        except (OSError, subprocess.TimeoutExpired):
            p.kill()
            p.wait()


class _State:
    """What the view shows, updated from the rows it reads."""

    def __init__(self, cols: list[str], period: float, late_limit: float) -> None:
        ix = {c: i for i, c in enumerate(cols)}
        self.ix = ix
        self.q = [ix[f"q{i}"] for i in range(6)]
        self.q_d = [ix[f"q_d{i}"] for i in range(6)]
        self.sw = [ix[f"sw{i}"] for i in range(6)] if "sw0" in ix else []
        self.period = period
        self.late_limit = late_limit
        self.max_err = [0.0] * 6
        self.late = self.overruns = self.stale = 0
        self.last: Any = None

    def update(self, row: Any) -> None:
        ix = self.ix
        for i in range(6):
            e = float(row[self.q[i]] - row[self.q_d[i]])
            if e == e:
                e = abs(e) * (1e3 if i < 3 else 180.0 / math.pi)
                if e > self.max_err[i]:
                    self.max_err[i] = e
        if row[ix["max_age"]] > 0:
            self.stale += 1
        lat = float(row[ix["lateness_s"]])
        if lat == lat:
            self.late += lat > self.late_limit
            self.overruns += float(row[ix["cycle_s"]]) > self.period
        self.last = row


def _table(s: _State, title: str, bus_load: float) -> Any:
    from rich.table import Table

    from stewart_hil import cia402

    t = Table(title=title, show_header=False, expand=False)
    t.add_column("item")
    t.add_column("value")
    r = s.last
    if r is None:
        t.add_row("time", "waiting for the first cycle")
        return t
    ix = s.ix
    t.add_row("time", f"{float(r[ix['t']]):8.3f} s   cycle {int(r[ix['cycle']])}   "
                      f"phase {_PHASE_NAMES.get(int(r[ix['phase']]), '-')}")
    t.add_row("max |error|", "  ".join(f"{DOF[i]} {s.max_err[i]:.3f} {POSE_REPORT_UNITS[i]}"
                                      for i in range(6)))
    t.add_row("timing", f"late {s.late}  overruns {s.overruns}  stale {s.stale}")
    t.add_row("bus load", f"{bus_load * 100:.1f} % of the period")
    if s.sw:
        words = [r[i] for i in s.sw]
        t.add_row("drives", "  ".join(cia402.state_name(int(w)).split()[-1].lower()
                                      if w == w else "-" for w in words))
    return t


def main(spec_json: str) -> int:
    import select

    import numpy as np
    from rich.live import Live

    from stewart_hil.spool import HEADER_BYTES

    spec = json.loads(spec_json)
    cols = json.loads(Path(spec["columns"]).read_text())
    fd = int(spec["fd"])
    size = os.fstat(fd).st_size
    buf = mmap.mmap(fd, size, prot=mmap.PROT_READ)
    hdr = np.frombuffer(buf, dtype=np.uint64, count=8)
    cap = int(hdr[3])
    ring = np.frombuffer(buf, dtype=np.float64, count=cap * len(cols),
                         offset=HEADER_BYTES).reshape(cap, len(cols))
    period = float(spec["period_s"])
    state = _State(cols, period, float(spec["late_fraction"]) * period)
    seen = 0
    refresh = float(spec["refresh_s"])

    def take() -> None:
        nonlocal seen
        w = int(hdr[0])
        start = max(seen, w - cap + 1)          # rows the ring still holds
        for i in range(start, w):
            state.update(ring[i % cap].copy())
        seen = w

    with Live(_table(state, spec["title"], spec["bus_load"]), refresh_per_second=1.0 / refresh,
              transient=False) as live:
        while True:
            r, _, _ = select.select([sys.stdin], [], [], refresh)
            take()
            live.update(_table(state, spec["title"], spec["bus_load"]))
            if r and not sys.stdin.buffer.read1(64):
                break                       # the run closed our stdin: its end
            if os.getppid() == 1:
                break
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
