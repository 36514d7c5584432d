#!/usr/bin/env python3
"""Lockstep throughput and CPU cost of master + six emulated drives + plant in one process.

    .venv/bin/python tools/bench/can_loop.py [--cycles N] [--repeats R] [--vm] [--smoke]

Prints one JSON object (tools/bench/README.md). The master (stewart_hil.bus.DriveInterface,
commissioning included but not timed) and the rig (drives.rig.Rig: six CiA 402 drives on the
MuJoCo platform plant) share one ``inprocess`` bus (stewart_hil.transport.inproc), as
``stewart-hil sim`` does: the rig installs a handler, so every frame the master sends is handled
by the rig *inside the master's send()*, in the master's thread; the rig's own thread only runs
the drives' timers while the bus is silent. The master runs a leg-space PD (gravity
feed-forward) that holds the platform at home, as tests/test_bus_rig.py does, and commits the CAN
log each cycle as the run loop does (``hw.commit_log()``), for ``--cycles`` SYNC cycles after
``--warmup`` cycles, ``--repeats`` times; figures are medians over the repeats (every run is
listed too).

- ``lockstep_cycles_per_s``: SYNC cycles per wall second (goal >= 1900 = 3x real time at 1.57
  ms, issue 3).
- ``realtime_factor``: lockstep_cycles_per_s * run.period_s.
- ``master_cpu_us_per_cycle``: the master's CPU per cycle (goal <= 300 us, issue 3): the control
  thread's CPU (``time.thread_time``: the drive interface, the bench's PD and bookkeeping) less
  the rig's handler CPU measured inside it, plus every other thread of this process except the
  rig's timer thread (``time.process_time`` less those two; in cyclic mode the master has no
  helper thread, so this share shows whether one runs).
- ``master_control_thread_us_per_cycle``: the control thread's share alone;
  ``master_other_threads_us_per_cycle``: the rest.
- ``rig_cpu_us_per_cycle``: the rig's CPU per cycle: its bus handler's CPU (``thread_time``
  around each handler call, wherever it runs: a wrapper on the rig's bus times the handler the
  rig installs) plus its timer thread's CPU (``pthread_getcpuclockid``, ``Rig.cpu_time_s``). Of
  it, ``rig_plant_us_per_cycle`` is the plant's advance (wall time, the rig's own account,
  ``Rig.accounts``). On a bus without handlers (socketcan) the rig's receive thread's CPU.
- ``rig_in_master_thread``: the rig handled its frames inside the master's send() (it
  installed a handler) and none of the timed cycles' handler calls ran in another thread.
- ``log_writer_cpu_us_per_cycle``: CPU of this process's child processes (the CAN log's spool
  writer, stewart_hil.spool) per cycle, from /proc (10 ms ticks: coarse on short runs); not
  part of the master's figure.
- ``max_leg_error_mm``: the largest |leg length - home| of any leg over every timed cycle of
  every repeat (after the warm-up; goal <= 2 mm, the bound of tests/test_bus_rig.py: Coulomb
  friction / kp); ``start_leg_error_mm``: the same at the first cycle (the rig starts at
  ``rig.initial_pose``, off home).
- ``log_complete``: the CAN log (its spool, read back after close) holds every SYNC the master
  sent and every synchronous TPDO of every cycle; ``log_frames_per_run``: frames in it.
- ``anomalies``: over all runs, timed cycles with a stale leg or a bus event, frames either
  side could not use during the timed cycles (unknown COB-ID, wrong length, handler or send
  errors; the boot-ups before commissioning are not counted) and shutdown problems (goal 0).
- ``close_s``: DriveInterface.close() (drives disabled, NMT stop, the CAN log's spool closed
  without text conversion), outside the timed loop.
- ``bus_load_default``: the default mapping's worst-case bus time per cycle / period.
- ``vcan_lockstep_cycles_per_s``: the same run over SocketCAN ``vcan0`` (two socketcan buses in
  this process; the rig then has its receive thread), or null with ``vcan_reason`` when this
  kernel has no AF_CAN / no vcan0. ``--vm`` runs that part inside ``tools/vcan-vm`` (a qemu
  guest; Python there is ~16x slower, so this figure only shows that the real kernel path works).

``--smoke``: the same runs, 300 warm-up + 300 timed cycles, one repeat (about 2 s). The process
is pinned to ``run.realtime.cpu_affinity`` as the runtime pins itself (``--no-pin``: not
pinned). The figures vary with the load others put on the machine; look at
``runs_cycles_per_s``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import can
import numpy as np
from _verdict import Verdict

from stewart_hil.bus import DriveInterface, compute_budget
from stewart_hil.bus.pdo import SYNC_COB_ID, PdoLayout
from stewart_hil.bus.trace import SPOOL, SPOOL_RX
from stewart_hil.config import load_config
from stewart_hil.model import Model, inverse_kinematics, joint_space_terms

MAX_LEG_ERROR_MM = 2.0       # tests/test_bus_rig.py: holds home within 2 mm per leg


class HandlerMeter:
    """A bus wrapper for the rig: the handler the rig installs (``set_handler``) is timed with
    ``time.thread_time_ns`` on every call, split by the thread it runs in. Everything else is
    the wrapped bus's."""

    def __init__(self, bus: can.BusABC, main_thread: int) -> None:
        self._bus = bus
        self._main = main_thread
        #: CPU ns of handler calls in the master's (main) thread / in any other thread
        self.in_main_ns = 0
        self.elsewhere_ns = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._bus, name)

    def set_handler(self, handler: Callable[[], None] | None) -> bool:
        if handler is None:
            return bool(self._bus.set_handler(None))
        clock, ident, main = time.thread_time_ns, threading.get_ident, self._main

        def metered() -> None:
            c0 = clock()
            try:
                handler()
            finally:
                dt = clock() - c0
                if ident() == main:
                    self.in_main_ns += dt
                else:
                    self.elsewhere_ns += dt
        return bool(self._bus.set_handler(metered))


def handler_ns(meter: HandlerMeter | None) -> tuple[int, int]:
    """The rig handler's CPU so far (ns): in the master's thread, elsewhere."""
    return (0, 0) if meter is None else (meter.in_main_ns, meter.elsewhere_ns)


def bad_frames(hw: DriveInterface, rig: Any) -> int:
    """Frames either side could not use so far (unknown COB-ID, wrong length, handler or send
    errors)."""
    c, r = hw.counters, rig.counters()
    return (c["unknown_id"] + c["bad_length"] + c["handler_errors"] + c["tx_errors"]
            + r["unknown_frames"] + r["bad_frames"] + r["errors"] + r["send_errors"])


def children_cpu_s() -> float | None:
    """CPU seconds (user + system) used so far by this process's live child processes (the CAN
    log's spool writer), from /proc; None where /proc does not tell."""
    pids: set[int] = set()
    try:
        for task in os.listdir("/proc/self/task"):
            with open(f"/proc/self/task/{task}/children") as fh:
                pids.update(int(p) for p in fh.read().split())
    except OSError:
        return None
    ticks = 0
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
            ticks += int(fields[11]) + int(fields[12])      # utime, stime
        except (OSError, IndexError, ValueError):
            continue                                       # ended meanwhile
    return ticks / os.sysconf("SC_CLK_TCK")


def log_check(spool: Path, layout: PdoLayout, syncs_sent: int) -> dict[str, Any]:
    """Read the CAN log's spool back: every SYNC the master sent and, after each, every
    synchronous TPDO of every node (received) must be in it."""
    tpdo_cobs = {spec.cob_id(n) for spec in layout.sync_tpdos for n in layout.node_ids}
    raw = spool.read_bytes()
    whole = len(raw) - len(raw) % SPOOL.size
    syncs = tpdos = frames = 0
    for _ts, cid, dlc, flags, _data in SPOOL.iter_unpack(raw[:whole]):
        frames += 1
        if cid == SYNC_COB_ID and dlc == 0 and not flags & SPOOL_RX:
            syncs += 1
        elif syncs and cid in tpdo_cobs and flags & SPOOL_RX:
            tpdos += 1
    want = syncs_sent * len(tpdo_cobs)
    return {"frames": frames, "syncs": syncs, "syncs_sent": syncs_sent, "sync_tpdos": tpdos,
            "sync_tpdos_expected": want, "complete": syncs == syncs_sent and tpdos == want}


def one_run(interface: str, channel: str, cycles: int, warmup: int, tmp: Path) -> dict[str, Any]:
    from drives.rig import Rig

    cfg = load_config(sets=[f"can.interface={interface}", f"can.channel={channel}",
                            "run.lockstep=true"])
    model = Model.from_config(cfg)
    home = inverse_kinematics(model, np.zeros(6)).lengths
    gravity = joint_space_terms(model, np.zeros(6), np.zeros(6)).G1
    T = cfg["run"]["period_s"]
    kp, kd, f_max = 1.0e5, 3.0e3, 1500.0
    rig_bus = can.Bus(interface=interface, channel=channel)
    master_bus = can.Bus(interface=interface, channel=channel)
    # the rig's handler is timed where the bus takes one (inprocess); on others the rig has
    # its own receive thread, whose CPU clock is read instead
    meter = HandlerMeter(rig_bus, threading.get_ident()) \
        if callable(getattr(rig_bus, "set_handler", None)) else None
    rig = Rig(cfg, meter or rig_bus, lockstep=True)  # type: ignore[arg-type]
    rig.start()
    hw = DriveInterface(cfg, bus=master_bus, log_path=tmp / f"can-{interface}", echo=None)
    try:
        hw.configure()
        hw.activate()
        prev = None
        res: dict[str, Any] = {"synchronous": rig.synchronous}
        anomalies = 0
        start_err = max_err = 0.0
        with hw.cyclic():
            hw.take_heartbeat()         # as the run loop: no thread of the master from here on
            for phase, n in (("warmup", warmup), ("timed", cycles)):
                bad0 = bad_frames(hw, rig)
                r0, (h0, e0) = rig.cpu_time_s(), handler_ns(meter)
                p0 = rig.accounts()["plant"]
                k0 = children_cpu_s()
                a0 = time.process_time()
                c0 = time.thread_time()
                w0 = time.perf_counter()
                for i in range(n):
                    hw.sync()
                    if not hw.wait_tpdos(5.0):
                        raise RuntimeError(f"cycle {hw.cycle}: TPDOs missing")
                    m = hw.read()
                    L = m.lengths_m
                    err = float(np.abs(L - home).max())
                    if prev is None:
                        start_err = err
                    vel = np.zeros(6) if prev is None else (L - prev) / T
                    prev = L
                    f = gravity + kp * (home - L) - kd * vel
                    hw.write(np.clip(f, -f_max, f_max))
                    hw.commit_log()
                    if phase == "timed":
                        max_err = max(max_err, err)
                        anomalies += int(bool(m.any_stale or m.events))
                wall = time.perf_counter() - w0
                ctl = time.thread_time() - c0
                proc = time.process_time() - a0
                k1 = children_cpu_s()
                h1, e1 = handler_ns(meter)
                rig_in_main = (h1 - h0) * 1e-9
                rig_elsewhere = (e1 - e0) * 1e-9
                rig_thread = rig.cpu_time_s() - r0      # includes handler calls it ran itself
                plant = rig.accounts()["plant"] - p0
                if phase == "timed":
                    anomalies += bad_frames(hw, rig) - bad0
                    master_ctl = ctl - rig_in_main
                    others = proc - ctl - rig_thread
                    res.update({
                        "cycles_per_s": n / wall,
                        "master_cpu_us_per_cycle": (master_ctl + others) / n * 1e6,
                        "master_control_thread_us_per_cycle": master_ctl / n * 1e6,
                        "master_other_threads_us_per_cycle": others / n * 1e6,
                        "rig_cpu_us_per_cycle": (rig_in_main + rig_thread) / n * 1e6,
                        "rig_handler_elsewhere_us_per_cycle": rig_elsewhere / n * 1e6,
                        "rig_thread_us_per_cycle": rig_thread / n * 1e6,
                        "rig_plant_us_per_cycle": plant / n * 1e6,
                        "log_writer_cpu_us_per_cycle": None if k0 is None or k1 is None
                        else (k1 - k0) / n * 1e6,
                        "max_leg_error_mm": max_err * 1e3,
                    })
        res["start_leg_error_mm"] = start_err * 1e3
        syncs_sent = hw.cycle
        t0 = time.perf_counter()
        problems = hw.close(text_log=False)
        res["close_s"] = time.perf_counter() - t0
        assert hw.recorder is not None
        log = log_check(hw.recorder.path, hw.layout, syncs_sent)
        res["log"] = log
        res["problems"] = problems
        res["anomalies"] = anomalies + len(problems)
        return res
    finally:
        hw.close(text_log=False)
        rig.stop()
        master_bus.shutdown()
        rig_bus.shutdown()


def vcan_problem() -> str | None:
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no socket.AF_CAN"
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        return f"AF_CAN socket failed ({exc}): this kernel has no SocketCAN"
    with s:
        try:
            s.bind(("vcan0",))
        except OSError as exc:
            return f"cannot bind to vcan0 ({exc})"
    return None


MEDIAN_KEYS = ("cycles_per_s", "master_cpu_us_per_cycle", "master_control_thread_us_per_cycle",
               "master_other_threads_us_per_cycle", "rig_cpu_us_per_cycle",
               "rig_thread_us_per_cycle", "rig_plant_us_per_cycle", "close_s")


def runs(interface: str, channel: str, cycles: int, warmup: int, repeats: int) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as d:
        out = [one_run(interface, f"{channel}-{i}" if interface == "inprocess" else channel,
                       cycles, warmup, Path(d)) for i in range(repeats)]
    med = {k: statistics.median(r[k] for r in out) for k in MEDIAN_KEYS}
    lw = [r["log_writer_cpu_us_per_cycle"] for r in out]
    med["log_writer_cpu_us_per_cycle"] = None if None in lw else statistics.median(lw)
    return {"median": med, "runs": out}


def via_vm(cycles: int, warmup: int) -> dict[str, Any]:
    vm = ROOT / "tools" / "vcan-vm"
    cmd = [str(vm), sys.executable, str(Path(__file__).resolve()), "--only-vcan",
           "--cycles", str(cycles), "--warmup", str(warmup), "--repeats", "1"]
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=False)
    for line in reversed(p.stdout.splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    return {"vcan_lockstep_cycles_per_s": None,
            "vcan_reason": f"tools/vcan-vm exited {p.returncode}: "
                           f"{(p.stderr.strip().splitlines() or [''])[-1]}"}


def _r(x: float | None, nd: int = 1) -> float | None:
    return None if x is None else round(x, nd)


def verdict(result: dict[str, Any], smoke: bool) -> dict[str, Any]:
    v = Verdict(smoke)
    v.check("lockstep_cycles_per_s", result["lockstep_cycles_per_s"], ">=", 1900,
            source="issue 3: >= 3x real time at 1.57 ms")
    v.check("master_cpu_us_per_cycle", result["master_cpu_us_per_cycle"], "<=", 300,
            source="issue 3")
    v.check("max_leg_error_mm", result["max_leg_error_mm"], "<=", MAX_LEG_ERROR_MM,
            kind="correctness", source="tests/test_bus_rig.py: holds home within 2 mm")
    v.check("log_complete", result["log_complete"], "==", True, kind="correctness",
            source="issue 3/13: every frame of a run in its CAN log")
    v.check("anomalies", result["anomalies"], "==", 0, kind="correctness",
            source="lockstep: no stale leg, bus event, bad frame or shutdown problem")
    v.check("rig_in_master_thread", result["rig_in_master_thread"], "==", True,
            kind="correctness", source="issue 13: no hand-overs in lockstep (inprocess bus)")
    return v.as_dict()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=3000)
    ap.add_argument("--warmup", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--vcan-cycles", type=int, default=600)
    ap.add_argument("--smoke", action="store_true",
                    help="the same runs, short: 300 + 300 cycles, one repeat")
    ap.add_argument("--vm", action="store_true",
                    help="without AF_CAN here, run the vcan0 part inside tools/vcan-vm")
    ap.add_argument("--no-pin", action="store_true",
                    help="do not pin the process to run.realtime.cpu_affinity")
    ap.add_argument("--only-vcan", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.smoke:
        args.cycles, args.warmup, args.repeats = 300, 300, 1
        args.vcan_cycles = 100
    affinity = None
    if not args.no_pin and hasattr(os, "sched_setaffinity"):
        want = set(load_config()["run"]["realtime"]["cpu_affinity"]) & os.sched_getaffinity(0)
        if want:
            os.sched_setaffinity(0, want)
            affinity = sorted(want)

    if args.only_vcan:
        problem = vcan_problem()
        out: dict[str, Any] = {"vcan_lockstep_cycles_per_s": None}
        if problem:
            out["vcan_reason"] = problem
        else:
            r = runs("socketcan", "vcan0", args.cycles, args.warmup, args.repeats)
            out = {"vcan_lockstep_cycles_per_s": r["median"]["cycles_per_s"],
                   "vcan_master_cpu_us_per_cycle": r["median"]["master_cpu_us_per_cycle"],
                   "vcan_rig_cpu_us_per_cycle": r["median"]["rig_cpu_us_per_cycle"],
                   "vcan_cycles": args.cycles, "vcan_where": platform.node()}
        print(json.dumps(out))
        return 0

    cfg = load_config()
    period = cfg["run"]["period_s"]
    t_all = time.perf_counter()
    r = runs("inprocess", f"bench-can-loop-{os.getpid()}", args.cycles, args.warmup,
             args.repeats)
    med = r["median"]
    rs = r["runs"]
    result: dict[str, Any] = {
        "bench": "can_loop",
        "smoke": args.smoke,
        "interface": "inprocess",
        "lockstep_cycles_per_s": round(med["cycles_per_s"], 1),
        "realtime_factor": round(med["cycles_per_s"] * period, 3),
        "master_cpu_us_per_cycle": round(med["master_cpu_us_per_cycle"], 1),
        "master_control_thread_us_per_cycle": round(med["master_control_thread_us_per_cycle"], 1),
        "master_other_threads_us_per_cycle": round(med["master_other_threads_us_per_cycle"], 1),
        "rig_cpu_us_per_cycle": round(med["rig_cpu_us_per_cycle"], 1),
        "rig_thread_us_per_cycle": round(med["rig_thread_us_per_cycle"], 1),
        "rig_plant_us_per_cycle": round(med["rig_plant_us_per_cycle"], 1),
        "rig_in_master_thread": all(x["synchronous"] and x["rig_handler_elsewhere_us_per_cycle"]
                                    == 0.0 for x in rs),
        "log_writer_cpu_us_per_cycle": _r(med["log_writer_cpu_us_per_cycle"]),
        "bus_load_default": round(compute_budget(cfg).fraction, 4),
        "period_s": period,
        "cycles": args.cycles,
        "warmup": args.warmup,
        "repeats": args.repeats,
        "runs_cycles_per_s": [round(x["cycles_per_s"], 1) for x in rs],
        "runs_master_cpu_us_per_cycle": [round(x["master_cpu_us_per_cycle"], 1) for x in rs],
        "max_leg_error_mm": round(max(x["max_leg_error_mm"] for x in rs), 4),
        "start_leg_error_mm": round(max(x["start_leg_error_mm"] for x in rs), 3),
        "log_complete": all(x["log"]["complete"] for x in rs),
        "log_frames_per_run": [x["log"]["frames"] for x in rs],
        "anomalies": sum(x["anomalies"] for x in rs),
        "problems": [p for x in rs for p in x["problems"]][:5],
        "close_s": round(med["close_s"], 3),
        "python": platform.python_version(),
        "switch_interval_s": sys.getswitchinterval(),
        "cpus": os.cpu_count(),
        "cpu_affinity": affinity,
    }
    problem = vcan_problem()
    if problem is None:
        v = runs("socketcan", "vcan0", args.vcan_cycles, args.warmup, 1)["median"]
        result["vcan_lockstep_cycles_per_s"] = round(v["cycles_per_s"], 1)
    elif args.vm and (ROOT / "tools" / "vcan-vm").exists():
        result.update(via_vm(args.vcan_cycles, min(args.warmup, 100)))
    else:
        result["vcan_lockstep_cycles_per_s"] = None
        result["vcan_reason"] = (f"{problem}; run with --vm to measure it inside tools/vcan-vm "
                                 f"(qemu guest with vcan0)")
    result["wall_s"] = round(time.perf_counter() - t_all, 2)
    result["verdict"] = verdict(result, args.smoke)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
