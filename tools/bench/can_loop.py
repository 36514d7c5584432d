#!/usr/bin/env python3
"""Lockstep throughput and CPU cost of master + six emulated drives + plant in one process.

    .venv/bin/python tools/bench/can_loop.py [--cycles N] [--repeats R] [--vm]

Prints one JSON object. The master (stewart_hil.bus.DriveInterface, commissioning included but not
timed) and the rig (drives.rig.Rig: six CiA 402 drives on the MuJoCo platform plant) run on python-
can's ``virtual`` interface; the master runs a leg-space PD (gravity feed-forward) that holds the
platform at home, exactly as tests/test_bus_rig.py, for ``--cycles`` SYNC cycles after a warm-up,
``--repeats`` times; figures are medians over the repeats (all runs are listed too).

- ``lockstep_cycles_per_s``: SYNC cycles per wall second (goal >= 1900 = 3x real time at 1.57 ms).
- ``realtime_factor``: lockstep_cycles_per_s * run.period_s.
- ``master_cpu_us_per_cycle``: CPU of the control thread (``time.thread_time``: hot path + PD) plus
  the master's helper threads (heartbeat, log writer), per cycle (goal <= 300 us).
- ``master_control_thread_us_per_cycle``: the control thread alone.
- ``rig_cpu_us_per_cycle``: CPU of the rig's receive thread (drives + plant) per cycle, read with
  ``pthread_getcpuclockid`` (``Rig.cpu_time_s``).
- ``bus_load_default``: the default mapping's worst-case bus time per cycle / period.
- ``vcan_lockstep_cycles_per_s``: the same run over SocketCAN ``vcan0`` (two socketcan buses in this
  process), or null with ``vcan_reason`` when this kernel has no AF_CAN / no vcan0. ``--vm`` runs
  that part inside ``tools/vcan-vm`` (a qemu guest; Python there is ~16x slower, so this figure only
  shows that the real kernel path works).

The process is pinned to ``run.realtime.cpu_affinity`` as the runtime pins itself (``--no-pin``: not
pinned): with the GIL only one thread runs at a time anyway, and on one CPU a wake-up of the other
side needs no cross-CPU interrupt, which is expensive on this virtualised 2-core machine (measured:
pinned 2170 vs unpinned 1330 cycles/s back to back). The figures vary 2x with the load others put
on the machine; look at ``runs_cycles_per_s``.

Every frame is recorded to the CAN log as in every run (``can.log_flush_s: 0``: appended in the hot
path, written at close; the write time is reported as ``log_write_s``, outside the timed loop).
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
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import can  # noqa: E402
import numpy as np  # noqa: E402

from stewart_hil.bus import DriveInterface, compute_budget  # noqa: E402
from stewart_hil.config import load_config  # noqa: E402
from stewart_hil.model import Model, inverse_kinematics, joint_space_terms  # noqa: E402

MASTER_THREADS = ("can-master-heartbeat", "can-log-writer", "can-reader")


def thread_cpu(t: threading.Thread) -> float:
    try:
        return time.clock_gettime(time.pthread_getcpuclockid(t.ident))  # type: ignore[arg-type]
    except (OSError, AttributeError, TypeError):
        return 0.0


def one_run(interface: str, channel: str, cycles: int, warmup: int, tmp: Path) -> dict:
    from drives.rig import Rig

    cfg = load_config(sets=[f"can.interface={interface}", f"can.channel={channel}",
                            "run.lockstep=true", "can.log_flush_s=0"])
    model = Model.from_config(cfg)
    home = inverse_kinematics(model, np.zeros(6)).lengths
    gravity = joint_space_terms(model, np.zeros(6), np.zeros(6)).G1
    T = cfg["run"]["period_s"]
    kp, kd, f_max = 1.0e5, 3.0e3, 1500.0
    rig_bus = can.Bus(interface=interface, channel=channel)
    rig = Rig(cfg, rig_bus, lockstep=True)
    rig.start()
    hw = DriveInterface(cfg, log_path=tmp / f"can-{interface}", echo=None)
    try:
        hw.configure()
        hw.activate()
        prev = None
        res: dict = {}
        with hw.cyclic():
            for phase, n in (("warmup", warmup), ("timed", cycles)):
                helpers = [t for t in threading.enumerate() if t.name in MASTER_THREADS]
                h0 = sum(thread_cpu(t) for t in helpers)
                r0 = rig.cpu_time_s()
                c0 = time.thread_time()
                w0 = time.perf_counter()
                for _ in range(n):
                    hw.sync()
                    if not hw.wait_tpdos(5.0):
                        raise RuntimeError(f"cycle {hw.cycle}: TPDOs missing")
                    m = hw.read()
                    L = m.lengths_m
                    vel = np.zeros(6) if prev is None else (L - prev) / T
                    prev = L
                    f = gravity + kp * (home - L) - kd * vel
                    hw.write(np.clip(f, -f_max, f_max))
                wall = time.perf_counter() - w0
                ctl = time.thread_time() - c0
                rig_cpu = rig.cpu_time_s() - r0
                helper = sum(thread_cpu(t) for t in helpers) - h0
                if phase == "timed":
                    res = {
                        "cycles_per_s": n / wall,
                        "master_cpu_us_per_cycle": (ctl + helper) / n * 1e6,
                        "master_control_thread_us_per_cycle": ctl / n * 1e6,
                        "rig_cpu_us_per_cycle": rig_cpu / n * 1e6,
                        "max_leg_error_mm": float(np.abs(L - home).max() * 1e3),
                    }
        counters = hw.counters
        t0 = time.perf_counter()
        problems = hw.close()
        res["log_write_s"] = time.perf_counter() - t0
        res["log_frames"] = hw.recorder.frames if hw.recorder else 0
        res["problems"] = problems
        res["bad_frames"] = counters["unknown_id"] + counters["bad_length"]
        return res
    finally:
        hw.close()
        rig.stop()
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


def runs(interface: str, channel: str, cycles: int, warmup: int, repeats: int) -> dict:
    with tempfile.TemporaryDirectory() as d:
        out = [one_run(interface, channel, cycles, warmup, Path(d)) for _ in range(repeats)]
    med = {k: statistics.median(r[k] for r in out) for k in
           ("cycles_per_s", "master_cpu_us_per_cycle", "master_control_thread_us_per_cycle",
            "rig_cpu_us_per_cycle", "log_write_s")}
    return {"median": med, "runs": out}


def via_vm(cycles: int, warmup: int) -> dict:
    vm = ROOT / "tools" / "vcan-vm"
    cmd = [str(vm), sys.executable, str(Path(__file__).resolve()), "--only-vcan",
           "--cycles", str(cycles), "--warmup", str(warmup), "--repeats", "1"]
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    for line in reversed(p.stdout.splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    return {"vcan_lockstep_cycles_per_s": None,
            "vcan_reason": f"tools/vcan-vm exited {p.returncode}: "
                           f"{(p.stderr.strip().splitlines() or [''])[-1]}"}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=3000)
    ap.add_argument("--warmup", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--vcan-cycles", type=int, default=600)
    ap.add_argument("--vm", action="store_true",
                    help="without AF_CAN here, run the vcan0 part inside tools/vcan-vm")
    ap.add_argument("--no-pin", action="store_true",
                    help="do not pin the process to run.realtime.cpu_affinity")
    ap.add_argument("--only-vcan", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    affinity = None
    if not args.no_pin and hasattr(os, "sched_setaffinity"):
        want = set(load_config()["run"]["realtime"]["cpu_affinity"]) & os.sched_getaffinity(0)
        if want:
            os.sched_setaffinity(0, want)
            affinity = sorted(want)

    if args.only_vcan:
        problem = vcan_problem()
        out: dict = {"vcan_lockstep_cycles_per_s": None}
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
    r = runs("virtual", f"bench-can-loop-{os.getpid()}", args.cycles, args.warmup, args.repeats)
    med = r["median"]
    result = {
        "lockstep_cycles_per_s": round(med["cycles_per_s"], 1),
        "realtime_factor": round(med["cycles_per_s"] * period, 3),
        "master_cpu_us_per_cycle": round(med["master_cpu_us_per_cycle"], 1),
        "master_control_thread_us_per_cycle": round(med["master_control_thread_us_per_cycle"], 1),
        "rig_cpu_us_per_cycle": round(med["rig_cpu_us_per_cycle"], 1),
        "bus_load_default": round(compute_budget(cfg).fraction, 4),
        "period_s": period,
        "cycles": args.cycles,
        "repeats": args.repeats,
        "runs_cycles_per_s": [round(x["cycles_per_s"], 1) for x in r["runs"]],
        "runs_master_cpu_us_per_cycle": [round(x["master_cpu_us_per_cycle"], 1)
                                         for x in r["runs"]],
        "max_leg_error_mm": round(max(x["max_leg_error_mm"] for x in r["runs"]), 3),
        "log_frames_per_run": r["runs"][0]["log_frames"],
        "log_write_s": round(med["log_write_s"], 3),
        "goals": {"lockstep_cycles_per_s": 1900, "master_cpu_us_per_cycle": 300},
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
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
