"""Absolute-deadline pacing on a monotonic clock, and the real-time settings of the process."""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import math
import os
import struct
import sys
import time
from dataclasses import dataclass, field
from typing import Any


class Pacer:
    """Deadlines t0 + k T on ``time.perf_counter`` (monotonic): sleep until a little before the
    deadline, then spin. Never accumulates drift; a deadline already missed by more than one
    period is skipped (counted), so an overrun never causes a burst of back-to-back SYNCs.

    How long it spins adapts to this machine: it measures every wake-up's oversleep (how much
    later than asked the sleep returned) and spins for the ``QUANTILE`` of the last ``WINDOW``
    oversleeps plus ``GUARD``, less ``tolerance`` (``run.spin_tolerance_s``: the lateness a
    deadline may have at that quantile, so the spin covers only the part of a late wake-up
    beyond it), never more than ``spin`` (``run.spin_s``), from ``spin`` until the first
    ``EVERY`` wake-ups are measured. A fixed spin must be sized for the slowest machine and
    burns that much CPU per cycle everywhere (200 us of 1,570 here); the oversleep this spin
    covers is the machine's, measured where it runs. ``adaptive=False`` (``run.spin_adaptive``)
    spins ``spin`` always."""

    WINDOW = 1024           # oversleeps kept
    EVERY = 128             # re-estimated every this many wake-ups
    QUANTILE = 99.0         # percent of the wake-ups the spin covers
    GUARD = 10e-6           # s, added to the quantile

    def __init__(self, period: float, spin: float, adaptive: bool = True,
                 tolerance: float = 0.0) -> None:
        self.period = period
        self.spin_max = float(spin)
        self.spin = float(spin)
        self.adaptive = adaptive
        self.tolerance = float(tolerance)
        self.t0 = 0.0
        self.k = 0
        self.skipped = 0
        self.spun = 0.0         # s spent spinning, over the run
        self._over = [0.0] * self.WINDOW
        self._n = 0
        self._due = False       # a new estimate is due (made before the next sleep)

    def start(self, delay: float | None = None) -> None:
        self.t0 = time.perf_counter() + (self.period if delay is None else delay)
        self.k = 0

    def wait(self) -> tuple[float, float]:
        """Block until the next deadline; returns (deadline, lateness in s) of this wake-up."""
        if self._due:
            self._estimate()    # here, with the period's slack ahead, not inside the spin
        deadline = self.t0 + self.k * self.period
        now = time.perf_counter()
        if now - deadline > self.period:
            missed = int((now - deadline) // self.period)
            self.k += missed
            self.skipped += missed
            deadline = self.t0 + self.k * self.period
        wake = deadline - self.spin
        if wake > now:
            time.sleep(wake - now)
            woke = time.perf_counter()
            if self.adaptive:
                self._oversleep(woke - wake)
        else:
            woke = now
        while True:
            now = time.perf_counter()
            if now >= deadline:
                break
        self.spun += now - woke
        self.k += 1
        return deadline, now - deadline

    def _oversleep(self, over: float) -> None:
        self._over[self._n % self.WINDOW] = over
        self._n += 1
        if self._n % self.EVERY == 0:
            self._due = True

    def _estimate(self) -> None:
        """The spin from the oversleeps kept (a sort of at most WINDOW values: ~20 us)."""
        self._due = False
        window = sorted(self._over[:min(self._n, self.WINDOW)])
        q = window[min(len(window) - 1, int(len(window) * self.QUANTILE / 100.0))]
        self.spin = min(self.spin_max, max(0.0, max(0.0, q) + self.GUARD - self.tolerance))


class RealtimePacing:
    """How a real-time run meets time: SYNC at absolute deadlines (:class:`Pacer`), TPDOs waited
    for at most ``tpdo_wait_s`` after the SYNC, a cycle's FK, checks and record row finished
    inside the next cycle's TPDO wait (``defer_rows``: the critical path is SYNC -> TPDOs -> law
    -> RPDOs)."""

    realtime = True
    defer_rows = True

    def __init__(self, period: float, spin: float, tpdo_wait_s: float,
                 adaptive: bool = True, tolerance: float = 0.0) -> None:
        self.pacer = Pacer(period, spin, adaptive, tolerance)
        self.tpdo_wait_s = float(tpdo_wait_s)

    @property
    def skipped(self) -> int:
        return self.pacer.skipped

    def report(self) -> dict[str, Any]:
        """The spin: the last adapted length and the mean time spun per cycle (us)."""
        p = self.pacer
        return {"spin_us": round(p.spin * 1e6, 3), "spin_max_us": round(p.spin_max * 1e6, 3),
                "tolerance_us": round(p.tolerance * 1e6, 3),
                "spun_us_per_cycle": round(p.spun / max(1, p.k) * 1e6, 3)}

    def start(self) -> None:
        self.pacer.start()

    def wait(self) -> float:
        """Until this cycle's deadline; returns the lateness of the wake-up (s)."""
        return self.pacer.wait()[1]

    def wait_tpdos(self, hw: Any, t_sync: float, expect: int | None) -> bool:
        """This SYNC's TPDOs, until the wait's limit (counted from the SYNC)."""
        return bool(hw.wait_tpdos(max(0.0, self.tpdo_wait_s - (time.perf_counter() - t_sync))))


class LockstepPacing:
    """How a lockstep run meets time: the next SYNC as soon as a cycle is done, every TPDO of a
    SYNC before the law runs, the record row in the same cycle. On an in-process bus whose rig
    answers inside ``send()`` (``hw.synchronous``) nothing waits at all: a TPDO that is not in
    after the SYNC is missing. Otherwise (another process, a fault injector that delays frames
    in wall time) wait ``first_s`` for the first TPDO of the cycle, then as long as TPDOs keep
    coming at most ``gap_s`` apart (a missing TPDO costs one gap, not a timeout); with
    ``expect`` (legs known silent) return once that many are in."""

    realtime = False
    defer_rows = False
    skipped = 0

    def __init__(self, first_s: float, gap_s: float) -> None:
        self.first_s = float(first_s)
        self.gap_s = float(gap_s)

    def start(self) -> None:
        pass

    def wait(self) -> float:
        return math.nan

    def wait_tpdos(self, hw: Any, t_sync: float, expect: int | None) -> bool:
        """True when every synchronous TPDO of this cycle is in."""
        if hw.synchronous:
            return bool(hw.wait_tpdos(0.0))
        slice_s = min(self.gap_s, 0.002)
        if hw.wait_tpdos(slice_s):          # the usual case: all in within the first slice
            return True
        perf = time.perf_counter
        seen = hw.fresh_tpdos
        last = perf()
        while True:
            if expect is not None and seen >= expect:
                return False                # every leg that still answers is in
            if hw.wait_tpdos(slice_s):
                return True
            now = perf()
            n = hw.fresh_tpdos
            if n != seen:
                seen, last = n, now
            elif (seen > 0 and now - last >= self.gap_s) or now - t_sync >= self.first_s:
                return False


@dataclass
class RealtimeReport:
    """What was applied to the control thread, and why not where it was not."""

    items: dict[str, dict[str, Any]] = field(default_factory=dict)

    def add(self, name: str, applied: bool, detail: str) -> None:
        self.items[name] = {"applied": applied, "detail": detail}

    def lines(self) -> list[str]:
        return [f"{name:14s} {'applied' if v['applied'] else 'not applied'}: {v['detail']}"
                for name, v in self.items.items()]


#: the CPU latency request (PM QoS) this process holds while its loop runs: the open file
#: /dev/cpu_dma_latency (the kernel drops the request when it is closed, at the latest at exit)
_CPU_LATENCY: dict[str, int] = {}
CPU_LATENCY_PATH = "/dev/cpu_dma_latency"


def apply_realtime(settings: dict[str, Any], enable: bool = True) -> RealtimeReport:
    """SCHED_FIFO, CPU affinity, locked memory, the CPU latency request, GC frozen, GIL switch
    interval: each applied where the process is allowed, reported either way; none is
    required."""
    rep = RealtimeReport()
    if not enable:
        for name in ("sched_fifo", "cpu_affinity", "lock_memory", "cpu_latency"):
            rep.add(name, False, "lockstep run: no real-time pacing")
    else:
        prio = int(settings.get("sched_fifo_priority", 80))
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
            rep.add("sched_fifo", True, f"priority {prio} on the control thread")
        except (PermissionError, OSError, AttributeError) as exc:
            rep.add("sched_fifo", False, f"{exc} (needs root, CAP_SYS_NICE or an rtprio limit)")
        cpus = [c for c in settings.get("cpu_affinity", []) if c < (os.cpu_count() or 1)]
        if not settings.get("cpu_affinity"):
            rep.add("cpu_affinity", False, "none configured")
        elif not cpus:
            rep.add("cpu_affinity", False, f"CPUs {settings['cpu_affinity']} do not exist here")
        else:
            try:
                os.sched_setaffinity(0, cpus)
                rep.add("cpu_affinity", True, f"control thread on CPU {cpus}")
            except (OSError, AttributeError) as exc:
                rep.add("cpu_affinity", False, str(exc))
        if settings.get("lock_memory", True):
            rep.add("lock_memory", *_mlockall())
        else:
            rep.add("lock_memory", False, "disabled in config")
        lat = settings.get("cpu_latency_us", 0)
        if lat is None:
            rep.add("cpu_latency", False, "not requested (run.realtime.cpu_latency_us: null)")
        else:
            rep.add("cpu_latency", *_request_cpu_latency(int(lat)))
    # the young generations only: a full collection of this heap (MuJoCo, numpy, the table)
    # took 0.3-0.9 s per run; frozen and disabled, nothing older is scanned inside the loop
    gc.collect(1)
    gc.freeze()
    gc.disable()
    rep.add("gc", True, "young generations collected, heap frozen, GC disabled inside the loop")
    si = float(settings.get("switch_interval_s", 0.0005))
    sys.setswitchinterval(si)
    rep.add("switch_interval", True, f"GIL switch interval {si * 1e6:g} us")
    return rep


def release_realtime() -> None:
    gc.enable()
    gc.unfreeze()
    _release_cpu_latency()
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass


def _request_cpu_latency(us: int) -> tuple[bool, str]:
    """Ask the kernel's PM QoS to keep every CPU's wake-up latency at most ``us`` microseconds
    while the loop runs (what cyclictest does, and real-time guides advise): an idle CPU then
    waits in a shallow state (with 0: it polls) instead of a sleep state that takes long to
    leave. On a VM the deep state is HLT, an exit to the hypervisor: measured on this 2-vCPU VM,
    a paced UDP round trip to a process on the other CPU 160-170 us p50 and 625-846 us p99
    without the request, 52-58 us and 143-186 us with 0. The idle CPUs' time is spent polling
    (the host's CPU, not this process's). Replaces a request this process already holds."""
    _release_cpu_latency()
    try:
        fd = os.open(CPU_LATENCY_PATH, os.O_WRONLY)
    except OSError as exc:
        return False, f"{CPU_LATENCY_PATH}: {exc.strerror} (needs root or write access to it)"
    try:
        os.write(fd, struct.pack("=i", us))
    except OSError as exc:
        os.close(fd)
        return False, f"{CPU_LATENCY_PATH}: {exc.strerror}"
    _CPU_LATENCY["fd"] = fd
    return True, f"{CPU_LATENCY_PATH} = {us} us while the loop runs (idle CPUs stay awake)"


def _release_cpu_latency() -> None:
    fd = _CPU_LATENCY.pop("fd", None)
    if fd is not None:
        try:
            os.close(fd)
        except OSError:
            pass


def _mlockall() -> tuple[bool, str]:
    libc_name = ctypes.util.find_library("c")
    if not libc_name:
        return False, "libc not found"
    libc = ctypes.CDLL(libc_name, use_errno=True)
    MCL_CURRENT, MCL_FUTURE = 1, 2
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        return False, f"mlockall failed: {os.strerror(err)} (RLIMIT_MEMLOCK or CAP_IPC_LOCK)"
    return True, "mlockall(MCL_CURRENT | MCL_FUTURE)"
