"""The fault campaign: every fault kind, at several rates, moments and seeds, in lockstep against
the in-process virtual rig; prints ONE JSON object (docs/safety.md explains every key).

Each run is a real ``simulate()`` run: commissioning, the move to the start and a short motion
over the ``inprocess`` bus (the rig handles each frame inside the master's send), with a
``FaultyBus`` (stewart_hil.inject) on both sides (the side without faults passes frames through
and only counts SYNCs). A rig hook (runtime.safety.rig_fault_hook) makes ``emcy`` put the
emulated drive really into its fault and ``kill_rig`` kill the rig (no frame handled or sent any
more, the plant stops). The plant is observed directly (rig.sync wrapped): the true leg lengths,
the pose and every drive's CiA 402 state per period; after the run the plant goes on for
``SETTLE_S`` (0.5 s) with whatever torque each drive still produces (its own watchdogs acting),
so the platform's settling after the stop is measured too. The record is read from the run's
``run.bin`` (no run.csv or ASC log is written: ``RunOptions.text=False``).

    .venv/bin/python tools/bench/faults.py                 # the full campaign (>= 200 runs)
    .venv/bin/python tools/bench/faults.py --quick         # one run per variant
    .venv/bin/python tools/bench/faults.py --smoke         # one run per kind and outcome
    .venv/bin/python tools/bench/faults.py --kinds drop,emcy --jobs 2

Per kind: ``runs``, ``injected`` (fault events the injector logged up to the stop), ``detected``
(events the master flagged: the leg's TPDO age >= 1 in the record at that SYNC, or a safe stop of
the expected kind), ``tolerated`` (detected without a safe stop, by design), ``undetectable``
(events the master cannot see and that cannot harm: identical duplicates, corruptions smaller than
the plausibility threshold; their largest error is reported), ``safe_stops``,
``cycles_to_detect_*`` (injection -> the master's safe-stop decision), ``cycles_to_safe_*``
(injection -> the first period in which every drive no longer applies the master's torque: quick
stop active, disabled or fault), ``safe_after_detect_max`` (goal <= 10), ``max_overtravel_m``
(true legs beyond rig.hard_stop_*), ``max_beyond_soft_m`` (beyond platform.geometry leg limits),
``max_deviation_mm/deg`` (pose vs. the fault-free baseline from injection to detection, or to the
end for tolerated faults), ``max_excursion_mm/deg`` (pose vs. the pose at detection, through the
stop and the settling), ``rows_lost`` (loop SYNCs minus the rows in the run's record,
``run.bin``, plus any mismatch with run.json's row count; must be 0).

The JSON's ``verdict`` (tools/bench/README.md) judges the campaign's goals (issue 7): every run
started, every fault detected (or undetectable and harmless), every expected safe stop and no
unexpected one, the safe state within 10 cycles of the detection, no leg beyond its hard
limits, nothing lost, the two fault-free baselines identical (lockstep is deterministic), and
at least 200 runs within a few minutes (read as 5). The 10-cycle goal is judged over every
kind, bus-off included, which the master cannot make safe (nothing it sends arrives): it fails
there with the default drive watchdog (12 periods, docs/safety.md); bus-off is judged on its own
against the drives' watchdog (``busoff_safe_by_drive_watchdog``). ``--smoke``: one run of each
kind and expected outcome (13 runs and the two baselines, about 15 s); the campaign's size and
wall time are then not judged, every other goal is, on those runs.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import multiprocessing
import os
import shutil
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _verdict import Verdict

# The campaign's configuration (on top of the defaults), and why:
BASE_SETS = [
    "run.lockstep=true",            # lockstep (simulate() gives the rig its lockstep watchdogs)
    "rig.initial_pose=[0.0, 0.0, -0.01, 0.0, 0.0, 0.0]",   # short runs: rest 10 mm below home,
    "run.move_to_start_s=0.2",      # the move from there in 0.2 s,
    "run.stop_ramp_s=0.2",          # a 0.2 s stop ramp
    # the drives' lockstep watchdogs (SYNC, and the heartbeat consumer with it) are wall-clock
    # ones: widened so that a starved rig thread on a loaded machine cannot fire them; no fault
    # of the campaign relies on them (the settling after a run counts the drives' RPDO watchdog)
    "drive.lockstep_timeout_s=10",
]
TRAJECTORY = """\
trajectory:
  description: "fault campaign: short roll 3 deg / 1.5 Hz"
  periods: 1
  ramp_in_s: 0.1
  ramp_out_s: 0.1
  hold_start_s: 0.02
  hold_end_s: 0.02
  sines:
    - {dof: roll, amplitude: 3.0, frequency_hz: 1.5}
"""
MAX_CYCLES = 340                    # table rows: 128 move-to-start, then 0.33 s of the motion
MOMENTS = (60, 200, 280, 370)       # SYNCs: move-to-start, motion (x2), stop ramp
HOLD_S = 0.02
SETTLE_S = 0.5
TPDO1 = "0x181-0x186"
RPDO1 = "0x201-0x206"

DETECTION = {
    "drop": "a dropped TPDO or SYNC: the leg's TPDO age >= 1 in the record at that SYNC "
            "(tolerated up to can.stale_cycles); longer losses: safe stop (stale)",
    "delay": "a TPDO held for 1-2 SYNCs: age >= 1 at that SYNC (tolerated); a node's TPDOs "
             "all delayed by more than can.stale_cycles SYNCs: safe stop (stale). Delays in "
             "milliseconds are no fault in lockstep (the loop waits for the TPDOs); a steady "
             "delay of <= can.stale_cycles SYNCs is flagged only where it starts (a PDO carries "
             "no sequence number)",
    "dup": "not detectable by design: a copy carries the same cycle's value and does not count "
           "twice; harmless (deviation from the baseline is reported)",
    "corrupt": "wrong length: counted, ignored, age >= 1 (tolerated); a value changed by more "
               "than the plausibility threshold (1.5 x the cylinder's speed limit x T): safe stop "
               "(leg_rate / soft_limit / fk) in that cycle; smaller changes are undetectable and "
               "within what the leg could have moved (their largest error is reported)",
    "busoff": "no frame in or out: TPDO ages grow (flagged, age >= 1); beyond can.stale_cycles "
              "a safe stop (stale); the drives' own watchdogs disable them",
    "silent": "a node's frames stop: its TPDO age grows (flagged, age >= 1); safe stop (stale) "
              "after can.stale_cycles",
    "emcy": "the drive faults (torque off, its EMCY, FAULT statusword): safe stop (drive_emcy) "
            "in the cycle the EMCY arrives",
    "kill_rig": "the rig's thread ends: every TPDO stops; safe stop (stale); safe = the loop has "
                "stopped (the emulated drives are gone with the rig)",
}


#: The safe-stop kinds each fault kind may legitimately end in.
EXPECTED_STOP: dict[str, tuple[str, ...]] = {
    "drop": ("stale",), "delay": ("stale",), "busoff": ("stale", "can_send"),
    "silent": ("stale",), "emcy": ("drive_emcy",), "kill_rig": ("stale",),
    "corrupt": ("leg_rate", "soft_limit", "fk"), "dup": (),
}


@dataclass
class Job:
    kind: str
    variant: str
    spec: str
    side: str          # "master" or "rig": which side's wrapper injects
    seed: int
    at: int
    expect: str        # "tolerated" or "safe_stop"


def build_jobs(seeds: int, kinds: set[str] | None = None, quick: bool = False) -> list[Job]:
    jobs: list[Job] = []
    sd = range(1, seeds + 1) if not quick else range(1, 2)
    moments = MOMENTS if not quick else MOMENTS[1:2]

    def add(kind: str, variant: str, spec: str, side: str, seed: int, at: int,
            expect: str) -> None:
        if kinds is None or kind in kinds:
            jobs.append(Job(kind, variant, spec, side, seed, at, expect))

    win = 150
    for at in moments[:2] if not quick else moments:
        for s0 in sd:
            s = 1000 * s0 + at
            for rate in (0.01, 0.05):
                add("drop", f"tpdo rate {rate}", f"drop:ids={TPDO1},dir=rx,rate={rate},at={at},"
                    f"cycles={win}", "master", s, at, "tolerated")
            add("drop", "sync rate 0.02", f"drop:ids=0x080,dir=tx,rate=0.02,at={at},cycles={win}",
                "master", s, at, "tolerated")
            add("delay", "tpdo 1 sync rate 0.02", f"delay:ids={TPDO1},dir=rx,syncs=1,rate=0.02,"
                f"at={at},cycles={win}", "master", s, at, "tolerated")
            add("delay", "tpdo 2 syncs rate 0.01", f"delay:ids={TPDO1},dir=rx,syncs=2,"
                f"rate=0.01,at={at},cycles={win}", "master", s, at, "tolerated")
            add("dup", "tpdo rate 0.05", f"dup:ids={TPDO1},dir=rx,rate=0.05,at={at},cycles={win}",
                "master", s, at, "tolerated")
            add("dup", "rpdo at rig rate 0.05", f"dup:ids={RPDO1},dir=rx,rate=0.05,at={at},"
                f"cycles={win}", "rig", s, at, "tolerated")
            add("corrupt", "tpdo dlc rate 0.01", f"corrupt:ids={TPDO1},dir=rx,mode=dlc,rate=0.01,"
                f"at={at},cycles={win}", "master", s, at, "tolerated")
    for at in moments:
        for s in sd:
            node = 1 + (s + at) % 6
            add("drop", "burst of 6 (beyond stale_cycles)",
                f"drop:ids=0x{0x180 + node:03X},dir=rx,count=1,burst=6,at={at}", "master", s, at,
                "safe_stop")
            add("delay", "node delayed 5 syncs", f"delay:ids=0x{0x180 + node:03X},dir=rx,"
                f"syncs=5,at={at}", "master", s, at, "safe_stop")
            # which bit / byte is the seed's choice: one seed per run, so that the runs sample
            # the whole word (a low bit is an undetectable, harmless change)
            add("corrupt", "one bit flip", f"corrupt:ids=0x{0x180 + node:03X},dir=rx,mode=bit,"
                f"n=1,count=1,at={at}", "master", 1000 * s + at, at, "either")
            add("corrupt", "one byte", f"corrupt:ids=0x{0x180 + node:03X},dir=rx,mode=byte,n=1,"
                f"count=1,at={at}", "master", 2000 * s + at, at, "either")
            add("silent", "node silent (rig tx)", f"silent:node={node},dir=tx,at={at}", "rig", s,
                at, "safe_stop")
            add("emcy", "drive fault", f"emcy:node={node},at={at},code="
                f"{(0x2310, 0x4310, 0x7300, 0xFF00)[s % 4]:#06x},frame=0", "rig", s, at,
                "safe_stop")
        add("busoff", "master 2 cycles (within stale_cycles)", f"busoff:at={at},cycles=2",
            "master", 1, at, "tolerated")
        add("busoff", "master 50 cycles", f"busoff:at={at},cycles=50", "master", 1, at,
            "safe_stop")
        add("busoff", "rig 50 cycles", f"busoff:at={at},cycles=50", "rig", 1, at, "safe_stop")
        add("silent", "node silent (master rx)", f"silent:node={1 + at % 6},dir=rx,at={at}",
            "master", 1, at, "safe_stop")
        add("silent", "node silent 2 cycles (within stale_cycles)",
            f"silent:node={1 + (at + 3) % 6},dir=tx,at={at},cycles=2", "rig", 1, at,
            "tolerated")
        add("busoff", "rig 2 cycles (within stale_cycles)", f"busoff:at={at},cycles=2", "rig", 1,
            at, "tolerated")
        add("emcy", "EMCY frame only (drive did not fault)",
            f"emcy:node={1 + at % 6},at={at},code=0x5000,hook=0,dir=rx", "master", 1, at,
            "safe_stop")
        for dt in (0, 37, 91):
            add("kill_rig", "rig thread ends", f"kill_rig:at={at + dt}", "rig", 1, at + dt,
                "safe_stop")
    return jobs


# ------------------------------------------------------------------------------------------------
# one run


class _NullBus:
    def send(self, msg: Any, timeout: float | None = None) -> None:
        return None


def _cfg():
    from stewart_hil.config import load_config

    return load_config(None, BASE_SETS)


def run_job(job: Job | None, traj: str, work: str, max_cycles: int = MAX_CYCLES,
            settle_s: float = SETTLE_S, attempts: int = 3) -> dict[str, Any]:
    """One run (``job`` None: the fault-free baseline); returns its raw observations. A run
    refused at start-up (before any fault acts: commissioning SDO timeouts on an overloaded
    machine) is repeated, at most ``attempts`` times; the refusals are reported."""
    from stewart_hil.errors import StewartError

    refusals: list[str] = []
    for _ in range(attempts):
        try:
            obs = _run_once(job, traj, work, max_cycles, settle_s)
        except StewartError as exc:
            refusals.append(str(exc))
            continue
        obs["startup_refusals"] = refusals
        return obs
    return {"job": asdict(job) if job is not None else None, "startup_refusals": refusals,
            "failed": True}


def _run_once(job: Job | None, traj: str, work: str, max_cycles: int,
              settle_s: float) -> dict[str, Any]:
    from stewart_hil.inject import parse_spec, wrap
    from stewart_hil.runtime.loop import RunOptions
    from stewart_hil.runtime.record import read_rows
    from stewart_hil.runtime.safety import rig_fault_hook
    from stewart_hil.runtime.sim import simulate

    logging.disable(logging.CRITICAL)
    cfg = _cfg()
    period = float(cfg["run"]["period_s"])
    plan = parse_spec(job.spec, seed=job.seed) if job is not None else parse_spec("")
    out = Path(tempfile.mkdtemp(prefix="run-", dir=work))
    wrappers: dict[str, Any] = {}
    holder: dict[str, Any] = {}
    plant: dict[str, list[Any]] = {"cycle": [], "legs": [], "pose": [], "states": [],
                                   "wall": []}

    def bus_wrap(bus: Any, side: str) -> Any:
        w = wrap(bus, plan if (job is not None and side == job.side) else None,
                 close_inner=False)
        wrappers[side] = w
        return w

    def rig_hook(rig: Any) -> None:
        holder["rig"] = rig
        for w in wrappers.values():
            w.add_hook(rig_fault_hook(rig))
        orig = rig.sync
        p = rig.plant

        def sync(cob: int | None = None) -> None:
            states = tuple(int(d.state) for d in rig.drives)   # what acts during this period
            plant["wall"].append(time.perf_counter())
            orig(cob)
            plant["cycle"].append(rig.cycles)
            plant["legs"].append(np.array(p.leg_lengths(), dtype=float))
            plant["pose"].append(np.array(p.pose(), dtype=float))
            plant["states"].append(states)

        rig.sync = sync

    opts = RunOptions(trajectory=traj, lockstep=True, out_dir=out, max_cycles=max_cycles,
                      plots=False, handle_signals=False, live=False, hold_s=HOLD_S, text=False,
                      mcap=False)
    t0 = time.perf_counter()
    try:
        res = simulate(cfg, opts, echo=lambda line: None, rig_hook=rig_hook, bus_wrap=bus_wrap)
    finally:
        for w in wrappers.values():
            w.shutdown()
    wall = time.perf_counter() - t0
    rig = holder["rig"]
    run_cycles = len(plant["cycle"])
    wall_t = np.array(plant["wall"][:run_cycles])
    max_rig_gap = float(np.diff(wall_t).max()) if len(wall_t) > 1 else None
    killed = job is not None and job.kind == "kill_rig"
    if not killed:                       # the platform after the run: gravity, friction, drives
        rig.bus = _NullBus()
        for _ in range(int(round(settle_s / period))):
            rig.sync()
    summary = res.summary
    cols, rows = read_rows(out)                  # the record as the run wrote it (run.bin)
    data = {c: rows[:, i] for i, c in enumerate(cols)}
    run_json = json.loads((out / "run.json").read_text())
    rec_rows = int(rows.shape[0])
    obs = {
        "job": asdict(job) if job is not None else None,
        "exit_code": res.exit_code,
        "wall_s": wall,
        "summary_safe_stop": summary.get("safe_stop"),
        "stop_reason": summary.get("stop_reason"),
        "rows_rec": rec_rows,
        "rows_json": run_json.get("rows"),
        "syncs_in_loop": summary.get("safety", {}).get("syncs_in_loop"),
        "final_states": summary.get("safety", {}).get("final_drive_states"),
        "shutdown_problems": len(summary.get("shutdown_problems", [])),
        "events": {side: [list(e) for e in w.events] for side, w in wrappers.items()},
        "rec_sync": data["sync"].astype(int).tolist() if rec_rows else [],
        "rec_phase": data["phase"].astype(int).tolist() if rec_rows else [],
        "rec_ages": np.stack([data[f"age{i}"] for i in range(6)], 1).tolist() if rec_rows else [],
        "rec_y": np.stack([data[f"y{i}"] for i in range(6)], 1).tolist() if rec_rows else [],
        "plant_cycle": plant["cycle"],
        "plant_legs": np.array(plant["legs"]).tolist(),
        "plant_pose": np.array(plant["pose"]).tolist(),
        "plant_states": [list(s) for s in plant["states"]],
        "run_plant_cycles": run_cycles,
        "max_rig_gap_s": max_rig_gap,
        "hard": [float(cfg["rig"]["hard_stop_min_m"]), float(cfg["rig"]["hard_stop_max_m"])],
        "soft": [float(cfg["platform"]["geometry"]["leg_min_m"]),
                 float(cfg["platform"]["geometry"]["leg_max_m"])],
        "max_step_m": 1.5 * float(cfg["cylinder"]["motor"]["max_speed_rpm"]) / 60.0
        * float(cfg["cylinder"]["screw_lead_m"]) * period,
        "node_ids": list(cfg["can"]["node_ids"]),
    }
    shutil.rmtree(out, ignore_errors=True)
    return obs


# ------------------------------------------------------------------------------------------------
# evaluation of one run


def _pose_err(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    d = np.abs(a - b)
    return float(d[:, :3].max()) * 1e3, float(np.degrees(d[:, 3:].max()))


def _table_start(obs: dict[str, Any]) -> int:
    """The SYNC of the first cycle after the in-loop enabling (phase 5)."""
    for s, p in zip(obs["rec_sync"], obs["rec_phase"]):
        if p != 5:
            return int(s)
    return 0


def evaluate(obs: dict[str, Any], base: dict[str, Any]) -> dict[str, Any]:
    """What one run shows (see the module docstring for each quantity)."""
    from stewart_hil.runtime.safety import SAFE_STATES, TORQUE_OFF_STATES

    job = Job(**obs["job"])
    if obs.get("failed"):
        return {"kind": job.kind, "variant": job.variant, "expect": job.expect, "failed": True,
                "startup_refusals": obs["startup_refusals"]}
    side = job.side
    events = [e for e in obs["events"].get(side, [])]
    ss = obs["summary_safe_stop"]
    stop_sync = ss["sync"] if ss else None
    rec_sync = obs["rec_sync"]
    row_of = {s: i for i, s in enumerate(rec_sync)}
    ages = np.array(obs["rec_ages"]) if rec_sync else np.zeros((0, 6))
    y_rec = np.array(obs["rec_y"]) if rec_sync else np.zeros((0, 6))
    node_ids = obs["node_ids"]
    legs = np.array(obs["plant_legs"])
    pose = np.array(obs["plant_pose"])
    states = obs["plant_states"]
    pcyc = obs["plant_cycle"]              # rig cycle numbers, 1..
    idx_of = {c: i for i, c in enumerate(pcyc)}

    kind = job.kind
    mine = [e for e in events if e[2] == kind]
    if kind in ("busoff", "silent"):
        mine = [e for e in mine if e[3] is None and str(e[4]).startswith("start")]
    inj_sync = int(mine[0][0]) if mine else None
    last_sync = rec_sync[-1] if rec_sync else None
    injected = detected = undetectable = after_stop = late_frame = 0
    max_undetected_err = 0.0
    missed_detail: list[Any] = []
    for e in mine:
        cyc, cob = int(e[0]), e[3]
        if stop_sync is not None and cyc > stop_sync:
            after_stop += 1
            continue
        if last_sync is None or cyc > last_sync or cyc not in row_of:
            after_stop += 1        # after the loop (nothing left to detect)
            continue
        injected += 1
        r = row_of[cyc]
        if kind == "dup":
            undetectable += 1
            continue
        if kind in ("drop", "delay") or (kind == "corrupt" and "dlc" in str(e[4])):
            if cob == 0x080:
                hit = bool((ages[r] >= 1).all())
            else:
                leg = node_ids.index(cob & 0x7F) if (cob & 0x7F) in node_ids else None
                hit = leg is not None and ages[r][leg] >= 1
                if not hit and leg is not None and r > 0 and ages[r - 1][leg] >= 1:
                    # the frame the fault took was the previous cycle's, arriving late: the
                    # master had flagged that cycle, and this cycle's own frame came in time
                    hit = True
                    late_frame += 1
                if not hit:
                    missed_detail.append([cyc, cob, ages[max(0, r - 1): r + 2, leg].tolist()
                                          if leg is not None else None, str(e[4])])
            detected += int(hit or (stop_sync == cyc))
            continue
        if kind == "corrupt":
            leg = node_ids.index(cob & 0x7F)
            if stop_sync == cyc and ss["kind"] in ("leg_rate", "soft_limit", "fk"):
                detected += 1
            else:
                i = idx_of.get(cyc)
                err = abs(y_rec[r][leg] - legs[i][leg]) if i is not None else math.nan
                if err <= obs["max_step_m"]:
                    undetectable += 1
                    max_undetected_err = max(max_undetected_err, float(err))
            continue
        if kind == "busoff":
            hit = bool((ages[r] >= 1).any()) or stop_sync is not None
            if not hit and r + 1 < len(ages):
                hit = bool((ages[r + 1] >= 1).any())
            detected += int(hit)
            continue
        if kind == "silent":
            nodes = [int(x) for x in str(e[4]).split("node", 1)[1].split("|")]
            legs_ = [node_ids.index(n) for n in nodes if n in node_ids]
            hit = any(ages[r][i] >= 1 for i in legs_) or (ss is not None and stop_sync >= cyc)
            detected += int(hit)
            continue
        # emcy, kill_rig: the safe stop is the detection
        detected += int(ss is not None and stop_sync >= cyc)

    # timing in plant periods (rig cycles): SYNCs the rig never processed do not count
    lost_syncs = sorted(int(e[0]) for sd in obs["events"].values() for e in sd
                        if e[3] == 0x080 and (e[2] == "drop" or (e[2] == "busoff"
                                                                  and "lost" in str(e[4]))
                                              or (e[2] == "busoff" and "refused" in str(e[4]))))

    def to_plant(sync: int) -> int:
        return sync - sum(1 for s in lost_syncs if s <= sync)

    out: dict[str, Any] = {
        "kind": kind, "variant": job.variant, "expect": job.expect, "injected": injected,
        "detected": detected, "undetectable": undetectable, "after_stop": after_stop,
        "max_undetected_error_m": max_undetected_err,
        "safe_stop": ss["kind"] if ss else None, "exit_code": obs["exit_code"],
        "safe_stop_message": ss["message"] if ss else None, "late_frame": late_frame,
        "missed_detail": missed_detail,
        "rows_lost": (obs["syncs_in_loop"] or 0) - obs["rows_rec"] +
        abs((obs["rows_json"] or 0) - obs["rows_rec"]),
        "wall_s": obs["wall_s"], "max_rig_gap_s": obs.get("max_rig_gap_s"),
    }
    # the true legs over the whole run and the settling
    lo_h, hi_h = obs["hard"]
    lo_s, hi_s = obs["soft"]
    out["max_overtravel_m"] = float(max(0.0, lo_h - legs.min(), legs.max() - hi_h))
    out["max_beyond_soft_m"] = float(max(0.0, lo_s - legs.min(), legs.max() - hi_s))
    inj_p = to_plant(inj_sync) if inj_sync is not None else None
    det_p = to_plant(stop_sync) if stop_sync is not None else None
    # a stop before the fault acted, of a kind this fault cannot cause, or in a run whose fault
    # must be tolerated: not the fault's doing (machine load: a starved rig thread)
    out["unexpected_stop"] = ss is not None and (
        inj_sync is None or stop_sync < inj_sync or job.expect == "tolerated"
        or ss["kind"] not in EXPECTED_STOP[kind])
    if inj_p is not None and det_p is not None and not out["unexpected_stop"]:
        out["cycles_to_detect"] = stop_sync - inj_sync
        safe_states = {int(s) for s in SAFE_STATES}
        off_states = {int(s) for s in TORQUE_OFF_STATES}
        if kind == "kill_rig":
            out["cycles_to_safe"] = last_sync - inj_sync         # the loop has stopped
            out["cycles_to_torque_off"] = None
            out["safe_after_detect"] = last_sync - stop_sync
        else:
            first_safe = next((pcyc[i] for i in range(len(pcyc))
                               if pcyc[i] >= det_p and set(states[i]) <= safe_states), None)
            first_off = next((pcyc[i] for i in range(len(pcyc))
                              if pcyc[i] >= det_p and set(states[i]) <= off_states), None)
            out["cycles_to_safe"] = first_safe - inj_p if first_safe is not None else None
            out["cycles_to_torque_off"] = first_off - inj_p if first_off is not None else None
            out["safe_after_detect"] = first_safe - det_p if first_safe is not None else None
        d = idx_of.get(det_p)
        if d is not None:
            out["max_excursion_mm"], out["max_excursion_deg"] = _pose_err(
                pose[d:], np.broadcast_to(pose[d], pose[d:].shape))
    # deviation from the fault-free baseline, from the injection to the detection (or the end),
    # aligned on the SYNC the table started (the in-loop enabling may take a cycle more or less)
    bpose = np.array(base["plant_pose"])[: base["run_plant_cycles"]]
    shift = _table_start(obs) - _table_start(base)
    if inj_p is not None:
        end = det_p if det_p is not None else obs["run_plant_cycles"]
        lo_i = idx_of.get(inj_p)
        if lo_i is not None and end > inj_p:
            seg = pose[lo_i: lo_i + (end - inj_p)]
            b0 = inj_p - 1 - shift
            bseg = bpose[max(0, b0): max(0, b0) + len(seg)]
            m = min(len(seg), len(bseg))
            if m and b0 >= 0:
                out["max_deviation_mm"], out["max_deviation_deg"] = _pose_err(seg[:m], bseg[:m])
    final = obs["final_states"] or {}
    plant_final = states[-1] if states else []
    out["drives_off_at_end"] = bool(plant_final) and all(
        s in {int(x) for x in TORQUE_OFF_STATES} for s in plant_final) if kind != "kill_rig" \
        else None
    out["master_confirmed_disabled"] = bool(final) and all(v is not None for v in final.values())
    out["startup_refusals"] = obs.get("startup_refusals", [])
    return out


# ------------------------------------------------------------------------------------------------
# aggregation


def _pct(xs: list[float], q: float) -> float | None:
    xs = [x for x in xs if x is not None]
    if not xs:
        return None
    return float(np.percentile(np.array(xs, dtype=float), q))


def aggregate(results: list[dict[str, Any]]) -> dict[str, Any]:
    kinds: dict[str, Any] = {}
    for kind in DETECTION:
        failed = [r for r in results if r["kind"] == kind and r.get("failed")]
        rs = [r for r in results if r["kind"] == kind and not r.get("failed")]
        if not rs and not failed:
            continue
        stops = [r for r in rs if r["safe_stop"] and not r["unexpected_stop"]]
        cts = [r.get("cycles_to_safe") for r in stops]
        ctd = [r.get("cycles_to_detect") for r in stops]
        sad = [r.get("safe_after_detect") for r in stops]
        inj = sum(r["injected"] for r in rs)
        und = sum(r["undetectable"] for r in rs)
        det = sum(r["detected"] for r in rs)

        def mx(key: str) -> float | None:
            v = [r[key] for r in rs if r.get(key) is not None]
            return float(max(v)) if v else None

        kinds[kind] = {
            "runs": len(rs),
            "runs_not_started": len(failed),
            "startup_retries": sum(len(r["startup_refusals"]) for r in rs),
            "variants": sorted({r["variant"] for r in rs}),
            "injected": inj,
            "detected": det,
            "undetectable": und,
            "missed": inj - det - und,
            "detected_as_late_frame": sum(r["late_frame"] for r in rs),
            "tolerated": sum(r["detected"] for r in rs if not r["safe_stop"]),
            "safe_stops": len(stops),
            "safe_stops_expected": sum(1 for r in rs if r["expect"] == "safe_stop"),
            "unexpected_stops": sum(1 for r in rs if r["unexpected_stop"]),
            "missing_stops": sum(1 for r in rs if r["expect"] == "safe_stop"
                                 and not r["safe_stop"]),
            "cycles_to_detect_p50": _pct(ctd, 50),
            "cycles_to_detect_max": mx("cycles_to_detect") if stops else None,
            "cycles_to_safe_p50": _pct(cts, 50),
            "cycles_to_safe_max": max([c for c in cts if c is not None], default=None),
            "safe_after_detect_max": max([c for c in sad if c is not None], default=None),
            "safe_never_reached": sum(1 for r in stops if r.get("cycles_to_safe") is None),
            "max_overtravel_m": mx("max_overtravel_m"),
            "max_beyond_soft_m": mx("max_beyond_soft_m"),
            "max_deviation_mm": mx("max_deviation_mm"),
            "max_deviation_deg": mx("max_deviation_deg"),
            "max_excursion_mm": mx("max_excursion_mm"),
            "max_excursion_deg": mx("max_excursion_deg"),
            "max_undetected_error_m": mx("max_undetected_error_m"),
            "rows_lost": sum(r["rows_lost"] for r in rs),
            "drives_off_at_end": sum(1 for r in rs if r.get("drives_off_at_end")),
            "master_confirmed_disabled": sum(1 for r in rs if r["master_confirmed_disabled"]),
            "detection": DETECTION[kind],
            "unexpected_detail": [f"{r['variant']}: {r['safe_stop_message']}" for r in rs
                                  if r["unexpected_stop"]][:5],
            "missed_detail": [d for r in rs for d in r["missed_detail"]][:5],
        }
    return kinds


def smoke_jobs(kinds: set[str] | None = None) -> list[Job]:
    """The smoke campaign: of --quick's runs (one seed, the motion moment), the first of each
    fault kind and expected outcome."""
    seen: set[tuple[str, str]] = set()
    out: list[Job] = []
    for j in build_jobs(1, kinds, quick=True):
        if (j.kind, j.expect) not in seen:
            seen.add((j.kind, j.expect))
            out.append(j)
    return out


def judge(kinds: dict[str, Any], runs: int, wall_s: float, repeat_mm: float | None,
          smoke: bool) -> dict[str, Any]:
    """The campaign's verdict (issue 7's goals) from what the runs showed."""
    v = Verdict(smoke)
    ks = kinds.values()
    src = "issue 7"
    v.check("every_run_started", sum(k["runs_not_started"] for k in ks), "==", 0,
            kind="correctness", source="runs refused at start-up 3 times")
    v.check("every_fault_detected", sum(k["missed"] for k in ks), "==", 0, kind="correctness",
            source=f"{src}: missed = injected - detected - undetectable")
    v.check("every_expected_safe_stop", sum(k["missing_stops"] for k in ks), "==", 0,
            kind="correctness", source=src)
    v.check("no_unexpected_stop", sum(k["unexpected_stops"] for k in ks), "==", 0,
            kind="correctness", source=src)
    sad = [k["safe_after_detect_max"] for k in ks if k["safe_after_detect_max"] is not None]
    never = sum(k["safe_never_reached"] for k in ks)
    v.check("safe_within_10_cycles_of_detection", None if never else max(sad, default=0),
            "<=", 10, kind="correctness",
            source=f"{src} (safe_after_detect_max over every kind; null: a stop never safe)")
    bo = kinds.get("busoff")
    if bo is not None and bo["safe_stops"]:
        limit = int(_cfg()["drive"]["sync_timeout_periods"]) + 2
        v.check("busoff_safe_by_drive_watchdog",
                None if bo["safe_never_reached"] else bo["safe_after_detect_max"], "<=", limit,
                kind="correctness",
                source="docs/safety.md: nothing reaches the drives; their own watchdog "
                       "(drive.sync_timeout_periods, + 2 periods in the emulator) makes it safe")
    v.check("no_leg_beyond_hard_limits",
            max((k["max_overtravel_m"] or 0.0) for k in ks) if kinds else None, "==", 0.0,
            kind="correctness", source=f"{src}: max_overtravel_m")
    v.check("nothing_lost", sum(k["rows_lost"] for k in ks), "==", 0, kind="correctness",
            source=f"{src}: rows_lost")
    v.check("baseline_repeatable_mm", repeat_mm, "==", 0.0, kind="correctness",
            source="lockstep is deterministic: two fault-free runs, the same pose")
    if smoke:
        why = "a smoke campaign is one run of each kind and outcome"
        v.not_judged("campaign_runs", ">=", 200, why, measured=runs, kind="correctness",
                     source=src)
        v.not_judged("campaign_wall_s", "<=", 300.0, why, measured=round(wall_s, 1),
                     source=f"{src}: within a few minutes (read as 5)")
    else:
        v.check("campaign_runs", runs, ">=", 200, kind="correctness", source=src)
        v.check("campaign_wall_s", round(wall_s, 1), "<=", 300.0,
                source=f"{src}: within a few minutes (read as 5)")
    return v.as_dict()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--kinds", help="comma-separated subset of " + ",".join(DETECTION))
    ap.add_argument("--quick", action="store_true", help="one seed, one moment")
    ap.add_argument("--smoke", action="store_true",
                    help="one run of each kind and expected outcome (of --quick's runs)")
    ap.add_argument("--out", help="also write the JSON (and per-run results) here")
    args = ap.parse_args(argv)
    kinds = set(args.kinds.split(",")) if args.kinds else None
    jobs = build_jobs(args.seeds, kinds, args.quick)
    if args.smoke:
        jobs = smoke_jobs(kinds)
    work = tempfile.mkdtemp(prefix="stewart-faults-")
    traj = os.path.join(work, "campaign.yaml")
    Path(traj).write_text(TRAJECTORY)
    t0 = time.perf_counter()
    try:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=max(1, args.jobs), mp_context=ctx) as pool:
            bases = list(pool.map(run_job, [None, None], [traj] * 2, [work] * 2))
            obs = list(pool.map(run_job, jobs, [traj] * len(jobs), [work] * len(jobs)))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    wall = time.perf_counter() - t0
    started = [b for b in bases if not b.get("failed")]
    if not started:
        raise SystemExit("the fault-free baseline did not start: "
                         + "; ".join(r for b in bases for r in b["startup_refusals"]))
    bases = started
    base = bases[0]
    repeat_mm: float | None = None            # not shown unless both baselines ran
    if len(bases) == 2:
        p0, p1 = (np.array(b["plant_pose"])[: b["run_plant_cycles"]] for b in bases)
        k = _table_start(bases[1]) - _table_start(bases[0])
        a, b = (p0, p1[k:]) if k >= 0 else (p0[-k:], p1)
        m = min(len(a), len(b))
        repeat_mm = float(np.abs(a[:m, :3] - b[:m, :3]).max() * 1e3) if m else None
    results = [evaluate(o, base) for o in obs]
    kinds_out = aggregate(results)
    all_runs = results
    verdict = judge(kinds_out, len(all_runs), wall, repeat_mm, args.smoke)
    report = {
        "bench": "faults",
        "smoke": args.smoke,
        "runs": len(all_runs),
        "wall_s": round(wall, 1),
        "jobs": args.jobs,
        "cpu_count": os.cpu_count(),
        "config_overrides": BASE_SETS,
        "trajectory": TRAJECTORY,           # cut after max_cycles table rows (move included)
        "max_cycles": MAX_CYCLES,
        "moments_sync": list(MOMENTS),
        "settle_s": SETTLE_S,
        "baseline": {"exit_code": base["exit_code"], "plant_cycles": base["run_plant_cycles"],
                     "max_rig_gap_s": max(b["max_rig_gap_s"] for b in bases),
                     "repeat_max_diff_mm": repeat_mm,
                     "max_beyond_soft_m": float(max(0.0, base["soft"][0]
                                                    - np.min(base["plant_legs"]),
                                                    np.max(base["plant_legs"])
                                                    - base["soft"][1]))},
        "kinds": kinds_out,
        "run_wall_s_p50": _pct([r["wall_s"] for r in results if "wall_s" in r], 50),
        # the longest wall-clock pause between two SYNCs the rig handled during a run, over all
        # runs (faults that stop SYNC add their own pauses; the baseline's is the machine's)
        "max_rig_gap_s": max((r["max_rig_gap_s"] for r in results
                              if r.get("max_rig_gap_s") is not None), default=None),
    }
    report["verdict"] = verdict
    text = json.dumps(report, indent=2)
    print(text)
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        (Path(args.out) / "faults.json").write_text(text + "\n")
        (Path(args.out) / "runs.json").write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
