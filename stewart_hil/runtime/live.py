"""The live view of a running loop (rich), refreshed from a snapshot in its own thread so the
control thread never formats text."""

from __future__ import annotations

import threading
from typing import Any

from stewart_hil.units import POSE_REPORT_UNITS

DOF = ("surge", "sway", "heave", "roll", "pitch", "yaw")


class LiveView:
    def __init__(self, enabled: bool, title: str, refresh_hz: float = 4.0) -> None:
        self.enabled = enabled
        self.title = title
        self.refresh = 1.0 / refresh_hz
        self.snapshot: dict[str, Any] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self) -> "LiveView":
        if self.enabled:
            self._thread = threading.Thread(target=self._run, name="live-view", daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def _table(self):  # -> rich.table.Table
        from rich.table import Table

        s = dict(self.snapshot)
        t = Table(title=self.title, show_header=False, expand=False)
        t.add_column("item")
        t.add_column("value")
        t.add_row("time", f"{s.get('t', 0.0):8.3f} s   cycle {s.get('cycle', 0)}   "
                          f"phase {s.get('phase', '-')}")
        err = s.get("max_err")
        if err is not None:
            t.add_row("max |error|", "  ".join(f"{DOF[i]} {err[i]:.3f} {POSE_REPORT_UNITS[i]}"
                                              for i in range(6)))
        t.add_row("timing", f"late {s.get('late', 0)}  overruns {s.get('overruns', 0)}  "
                            f"stale {s.get('stale', 0)}")
        if "bus_load" in s:
            t.add_row("bus load", f"{s['bus_load'] * 100:.1f} % of the period")
        if "drives" in s:
            t.add_row("drives", "  ".join(s["drives"]))
        return t

    def _run(self) -> None:
        from rich.live import Live

        with Live(self._table(), refresh_per_second=1.0 / self.refresh, transient=False) as live:
            while not self._stop.wait(self.refresh):
                live.update(self._table())
            live.update(self._table())
