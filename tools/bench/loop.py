#!/usr/bin/env python3
"""Real-time runs of the controller process against the virtual rig: SYNC lateness, late cycles,
controller CPU; the rig in the master's process and the rig as a second process.

    .venv/bin/python tools/bench/loop.py [--seconds 60]
        [--only platform|inprocess|two_process|two_process_monitor]
        [--keep DIR] [--rig-cpu auto|none|N] [--rig-fifo PRIO] [--master-fifo PRIO] [--set K=V]

Prints one JSON object. ``platform`` comes first: the run's own pacing (``Pacer``, the same
SCHED_FIFO / affinity / locked memory / GC settings) with no work at all, for the same time, as
cyclictest does: the lateness this machine imposes on any loop, the floor under the two real
cases (measured on this shared VM: a bare SCHED_FIFO sleep is sometimes 7-20 ms late, which no
software in the process can avoid). The two real cases run the paper's roll motion (7 deg,
0.3 Hz, as config/trajectories/roll.yaml, with enough periods) with RJTSC in real time at
``run.period_s`` (1.57 ms) for ``--seconds`` of loop time (``--cycles``), one after the other,
each as subprocesses exactly as a user starts them:

- ``platform_round_trip`` (with ``platform``, ``two_process`` and ``two_process_monitor``, at
  most 20 s): the floor under the TPDO latency as ``platform`` is the floor under the lateness:
  a SYNC frame at the same deadlines (the same Pacer and real-time settings) over udp_loopback to
  an echo process scheduled as the rig (same CPU, same SCHED_FIFO) that answers with six frames
  in one burst, as the rig's TPDOs; ``round_trip_p50/p99/max_us`` from the wake-up to the last
  answer, ``lost_cycles`` those whose six answers were not in within the run's TPDO wait
  (``run.tpdo_wait_fraction`` of T). Paced, not back to back as ``interface_ping_pong_us``: both
  CPUs go idle between cycles, and on a VM waking an idle virtual CPU is most of a round trip.
  ``two_process.tpdo_latency_p99_over_round_trip_us``: what the drives' emulation and the
  master's own work add to it at p99.
- ``inprocess``: ``stewart-hil sim --realtime``: the rig in the master's process on python-can's
  ``virtual`` interface (one GIL for master, drives and plant).
- ``two_process``: ``stewart-hil rig --interface udp_loopback --channel B>A`` and
  ``stewart-hil run --realtime --interface udp_loopback --channel A>B``: the rig as a second
  process over the project's loopback UDP interface (stewart_hil/transport/udp.py; why that
  interface: ``two_process.interface_why`` and docs/runtime.md; its ping-pong between two
  processes: ``interface_ping_pong_us``). The rig process is pinned to a CPU other than the
  master's control thread (``--rig-cpu auto``) and runs under SCHED_FIFO 70 (``--rig-fifo``;
  0: normal scheduling), below the master's control thread: the emulated drives stand in for
  hardware that answers a SYNC in microseconds, and under normal scheduling on a loaded machine
  they answer too late (measured: the run safe-stops within a few cycles). Both are reported.
  ``--master-fifo PRIO`` starts the master under SCHED_FIFO so that all its threads (CAN log
  writer, heartbeat) inherit it; by default the master runs as the CLI sets itself up.
- ``two_process_monitor`` (issue 16): two_process again with ``--monitor 127.0.0.1:PORT`` and a
  Foxglove WebSocket client (``MonitorClient``: subprotocol foxglove.sdk.v1) subscribed to every
  channel for the whole run; judged against two_process of the same bench run
  (``--only two_process_monitor`` runs both). ``monitor_process_cpu_us_per_cycle`` and
  ``mcap_writer_process_cpu_us_per_cycle``: the master's two helper processes (the live view,
  run.mcap's writer), which every real run has; ``monitor_client``: what the client received.
  The live view's goals are judged on ``--pairs`` (3) interleaved pairs (without, with; then with,
  without; ...): ``monitor_pairs`` has each pair's lateness p99 ratio and CPU deltas and their
  medians, which the verdict judges (a single pair's ratio moved by more than 10 % with the load
  of this shared machine alone); ``two_process`` and ``two_process_monitor`` are the first pair.
- ``two_process_fixed_spin``: two_process with the pacer's fixed spin (``--set
  run.spin_adaptive=false``: ``run.spin_s`` before every deadline); ``adaptive_spin`` compares
  the two round by round (time spun and master CPU per cycle, lateness p99). Informational,
  not judged: a full run has it, ``--only two_process --fixed-spin`` too. ``pacing`` in each
  case is the pacer's last spin, its tolerance and its mean time spun per cycle (``run.json``
  ``timing.pacing``).
- ``two_process_per_frame``: two_process with one datagram per frame on both sides (``--set
  can.burst=false`` for the master and the rig); ``burst`` compares the two round by round
  (master and rig process CPU per cycle, TPDO latency, lateness). Informational, not judged:
  a full run has it, ``--only two_process --per-frame`` too.
- ``two_process_numpy``: two_process with the compiled parts off in both processes
  (``STEWART_HIL_NATIVE=0``: the control laws' cycle, stewart_hil/control/_lawc.c, and the
  forward kinematics steps, stewart_hil/model/_fkc.c, in their numpy forms, the same numbers);
  ``compiled`` compares the two round by round. Informational, not judged: a full run has it,
  ``--only two_process --numpy`` too.
- Every variant of two_process runs once per round, ``--pairs`` rounds, the order rotated
  each round; the comparisons give each round's difference and the median.
  ``two_process_rounds``: two_process's own figures in every round and their medians; its
  master CPU and TPDO latency goals are judged on those medians (``two_process`` itself is the
  first round). Every case has
  ``reference_us`` (:func:`reference_us`: the host's speed just before it, as the time of one
  RJTSC update in its numpy form in this process), and the comparisons
  ``master_cpu_per_reference``: this VM's speed moves by 2x within an hour at a load average
  below 1, which no load figure shows.

A run ends early when the loop safe-stops (``stop_reason``, ``safe_stop``); the figures then
cover the cycles it ran (``cycles``). The figures come from each run's own ``run.json``
(``timing``): ``late_fraction`` is the share of cycles whose SYNC went out later than
``run.late_fraction`` of the period after its deadline, ``lateness_*_us`` that lateness's
p50/p99/max, ``controller_cpu_us`` the mean time of the control law's ``update`` per cycle
(``compute_us``; wall time around the call under SCHED_FIFO, so CPU time unless the thread was
preempted; p50/p99/max next to it). ``master_process_cpu_us_per_cycle`` is the whole master
process's CPU (every thread: the loop with its pacing spin, FK, safety, record, CAN log writer,
heartbeat; and in ``inprocess`` also the rig's drives and plant) per cycle, from
``/proc/PID/stat`` sampled over the steady part of the run (from 1 s after the drives are enabled
to 1 s before the end or a safe stop), divided by the cycles of that window (window / period);
null when that window is shorter than 2 s. ``rig_process_cpu_us_per_cycle`` likewise for the
rig process. ``realtime`` is what the run applied (run.json ``realtime``). Deadlines the pacer
skipped after an overrun of more than a period have no SYNC and no row: ``skipped_deadlines``.

The machine is shared: ``load_before`` is the 1-minute load average before each case. The goal on
an idle 2-core machine: no SYNC later than half a period in 60 s, p99 lateness <= 200 us,
controller CPU <= 300 us per cycle.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from stewart_hil.config import load_config  # noqa: E402
from stewart_hil.runtime.record import percentiles  # noqa: E402
from stewart_hil.transport import free_ports  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _host import reference_us  # noqa: E402
from _verdict import Verdict  # noqa: E402

EXE = Path(sys.executable).with_name("stewart-hil")
INTERFACE = "udp_loopback"
INTERFACE_WHY = (
    "the project's own python-can interface (stewart_hil.transport.udp): unicast UDP between "
    "two endpoints bound to 127.0.0.1, one CAN frame per datagram or a burst of a cycle's "
    "frames in one (can.burst), blocking select (no busy wait), refuses non-loopback "
    "addresses, counts lost frames by sequence number. The "
    "alternatives weighed (design notes 2, docs/runtime.md): python-can-remote (a TCP server "
    "that listens on 0.0.0.0 unless -H), udp_multicast (cannot bind to lo, only in a private "
    "netns), can-cannelloni (a young plugin, an extra dependency for the same datagram idea). "
    "Not a CAN bus: no arbitration, no ACK, no error frames. Its measured round trip in this "
    "run: interface_ping_pong_us.")
ENABLED_LINE = "operation enabled"
TICK = os.sysconf("SC_CLK_TCK")


def proc_cpu_s(pid: int) -> float | None:
    """utime + stime of every thread of ``pid`` (seconds), None once it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / TICK


def write_trajectory(path: Path, seconds: float, cfg: Any) -> None:
    """roll.yaml's motion with enough periods to outlast the run."""
    freq = 0.3
    periods = int(math.ceil((seconds + float(cfg["run"]["move_to_start_s"])) * freq)) + 2
    path.write_text(
        "# tools/bench/loop.py: config/trajectories/roll.yaml with enough periods\n"
        "trajectory:\n"
        f"  description: \"roll 7.0 deg / {freq} Hz, {periods} periods (bench)\"\n"
        f"  periods: {periods}\n"
        "  sines:\n"
        f"    - {{dof: roll, amplitude: 7.0, frequency_hz: {freq}}}\n")


class Sampler:
    """CPU of processes sampled while the master runs; the window starts 1 s after the master
    printed that the drives are enabled."""

    def __init__(self, log: Path, pids: dict[str, int]) -> None:
        self.log = log
        self.pids = pids
        self.samples: list[tuple[float, dict[str, float | None]]] = []
        self.t_enabled: float | None = None
        self.t_stopped: float | None = None      # a safe stop ended the loop early

    #: the master's helper processes whose CPU is reported too (found by their command line)
    HELPERS = {"stewart_hil.monitor.live": "monitor", "stewart_hil.monitor.mcap": "mcap_writer"}

    def _find_helpers(self) -> None:
        master = self.pids.get("master")
        if master is None:
            return
        try:
            kids = Path(f"/proc/{master}/task/{master}/children").read_text().split()
        except OSError:
            return
        for k in kids:
            try:
                cmd = Path(f"/proc/{k}/cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            for mod, name in self.HELPERS.items():
                if mod.encode() in cmd and name not in self.pids:
                    self.pids[name] = int(k)

    def poll(self) -> None:
        now = time.monotonic()
        self._find_helpers()
        self.samples.append((now, {k: proc_cpu_s(p) for k, p in self.pids.items()}))
        if self.t_enabled is None or self.t_stopped is None:
            try:
                text = self.log.read_text(errors="replace")
            except OSError:
                return
            if self.t_enabled is None and ENABLED_LINE in text:
                self.t_enabled = now
            if self.t_stopped is None and "SAFE STOP" in text:
                self.t_stopped = now

    def per_cycle_us(self, name: str, seconds: float, period: float) -> float | None:
        if self.t_enabled is None:
            return None
        t0, t1 = self.t_enabled + 1.0, self.t_enabled + seconds - 1.0
        if self.t_stopped is not None:
            t1 = min(t1, self.t_stopped - 0.2)
        inside = [(t, c[name]) for t, c in self.samples
                  if t0 <= t <= t1 and c.get(name) is not None]
        if len(inside) < 2 or inside[-1][0] - inside[0][0] < 2.0:
            return None
        (ta, ca), (tb, cb) = inside[0], inside[-1]
        return (cb - ca) / ((tb - ta) / period) * 1e6  # type: ignore[operator]


def run_case(name: str, master_cmd: list[str], out: Path, seconds: float, period: float,
             rig_cmd: list[str] | None, rig_pre: Any, timeout: float,
             master_pre: Any = None, client: "MonitorClient | None" = None,
             env_extra: dict[str, str] | None = None) -> dict[str, Any]:
    env = dict(os.environ, PYTHONUNBUFFERED="1", MPLBACKEND="Agg", **(env_extra or {}))
    res: dict[str, Any] = {"load_before": round(os.getloadavg()[0], 2),
                           "reference_us": reference_us()}
    rig = None
    rig_log = out / f"{name}-rig.log"
    if rig_cmd is not None:
        with open(rig_log, "w") as fh:
            rig = subprocess.Popen(rig_cmd, stdout=fh, stderr=subprocess.STDOUT, env=env,
                                   cwd=ROOT, preexec_fn=rig_pre)
        deadline = time.monotonic() + 60
        while "drive(s)" not in rig_log.read_text(errors="replace"):
            if rig.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"{name}: the rig did not start: {rig_log.read_text()[-500:]}")
            time.sleep(0.1)
    log = out / f"{name}-master.log"
    with open(log, "w") as fh:
        master = subprocess.Popen(master_cmd, stdout=fh, stderr=subprocess.STDOUT, env=env,
                                  cwd=ROOT, preexec_fn=master_pre)
    pids = {"master": master.pid}
    if rig is not None:
        pids["rig"] = rig.pid
    sampler = Sampler(log, pids)
    if client is not None:
        client.start()
    t_end = time.monotonic() + timeout
    try:
        while master.poll() is None:
            if time.monotonic() > t_end:
                master.send_signal(signal.SIGTERM)
                res["timed_out"] = True
                master.wait(60)
                break
            sampler.poll()
            time.sleep(0.2)
    finally:
        if client is not None:
            res["monitor_client"] = client.stop()
        if master.poll() is None:
            master.kill()
            master.wait()
        if rig is not None:
            rig.send_signal(signal.SIGTERM)
            try:
                res["rig_exit_code"] = rig.wait(30)
            except subprocess.TimeoutExpired:
                rig.kill()
                res["rig_exit_code"] = rig.wait()
    res["exit_code"] = master.returncode
    run_dir = out / name
    try:
        summary = json.loads((run_dir / "run.json").read_text())
    except (OSError, ValueError) as exc:
        res["error"] = f"no run.json: {exc}; log tail: {log.read_text()[-800:]}"
        return res
    tm = summary["timing"]
    n = int(tm["cycles"])
    lat, comp = tm["lateness_us"], tm["compute_us"]
    res.update({
        "late_fraction": (tm["late_cycles"] / n) if n else None,
        "late_cycles": tm["late_cycles"],
        "late_limit_us": tm["late_limit_us"],
        "lateness_p50_us": lat["p50"],
        "lateness_p99_us": lat["p99"],
        "lateness_max_us": lat["max"],
        "controller_cpu_us": comp["mean"],
        "controller_cpu_p50_us": comp["p50"],
        "controller_cpu_p99_us": comp["p99"],
        "controller_cpu_max_us": comp["max"],
        "master_process_cpu_us_per_cycle": sampler.per_cycle_us("master", seconds, period),
        "cycles": n,
        "overruns": tm["overruns"],
        "skipped_deadlines": tm.get("skipped_deadlines"),
        "pacing": tm.get("pacing"),
        "tpdo_latency_p50_us": tm["tpdo_latency_us"]["p50"],
        "tpdo_latency_p99_us": tm["tpdo_latency_us"]["p99"],
        "cycle_p99_us": tm["cycle_us"]["p99"],
        "stop_reason": summary.get("stop_reason"),
        "safe_stop": summary.get("safe_stop"),
        "cycles_with_stale_tpdo": summary.get("safety", {}).get("cycles_with_stale_tpdo"),
        "drives_disabled": summary.get("safety", {}).get("drives_disabled"),
        "realtime": {k: v.get("applied") for k, v in summary.get("realtime", {}).items()},
        "realtime_detail": {k: v.get("detail") for k, v in summary.get("realtime", {}).items()},
    })
    if rig is not None:
        res["rig_process_cpu_us_per_cycle"] = sampler.per_cycle_us("rig", seconds, period)
    for helper in Sampler.HELPERS.values():
        if helper in sampler.pids:
            res[f"{helper}_process_cpu_us_per_cycle"] = sampler.per_cycle_us(helper, seconds,
                                                                              period)
    res["mcap_writer"] = summary.get("record", {}).get("mcap_writer")
    res = {k: (round(v, 3) if isinstance(v, float) else v) for k, v in res.items()}
    return res


class MonitorClient:
    """A Foxglove WebSocket client (subprotocol foxglove.sdk.v1, the ``websockets`` package) in a
    thread of the bench: it connects as soon as the master's monitor listens, subscribes to every
    advertised channel and counts the messages it receives per topic until stopped."""

    def __init__(self, port: int, timeout: float) -> None:
        import threading

        self.port = port
        self.timeout = timeout
        self.counts: dict[str, int] = {}
        self.connected_after_s: float | None = None
        self.error: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bench-monitor-client",
                                        daemon=True)

    def start(self) -> None:
        self._t0 = time.monotonic()
        self._thread.start()

    def stop(self) -> dict[str, Any]:
        self._stop.set()
        self._thread.join(10)
        return {"connected_after_s": self.connected_after_s, "messages": self.counts,
                "total": sum(self.counts.values()), "error": self.error}

    def _run(self) -> None:
        import asyncio

        try:
            asyncio.run(self._main())
        except Exception as exc:  # noqa: BLE001 - reported in the JSON
            self.error = f"{type(exc).__name__}: {exc}"

    async def _main(self) -> None:
        import asyncio
        import struct

        import websockets

        deadline = time.monotonic() + self.timeout
        while True:
            if self._stop.is_set():
                return
            try:
                ws = await websockets.connect(f"ws://127.0.0.1:{self.port}",
                                              subprotocols=["foxglove.sdk.v1"], max_size=None,
                                              open_timeout=5)
                break
            except (OSError, websockets.InvalidHandshake, asyncio.TimeoutError):
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.1)
        self.connected_after_s = round(time.monotonic() - self._t0, 2)
        subs: dict[int, str] = {}
        async with ws:
            while not self._stop.is_set():
                try:
                    m = await asyncio.wait_for(ws.recv(), 0.2)
                except asyncio.TimeoutError:
                    continue
                except websockets.ConnectionClosed:
                    return
                if isinstance(m, str):
                    d = json.loads(m)
                    if d.get("op") == "advertise":
                        req = []
                        for c in d["channels"]:
                            subs[len(subs) + 1] = c["topic"]
                            req.append({"id": len(subs), "channelId": c["id"]})
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": req}))
                elif m[0] == 1:
                    topic = subs.get(struct.unpack_from("<I", m, 1)[0], "?")
                    self.counts[topic] = self.counts.get(topic, 0) + 1


ECHO = """
import sys, can
with can.Bus(interface="udp_loopback", channel=sys.argv[1]) as bus:
    print("READY", flush=True)
    while (m := bus.recv(10.0)) is not None and m.arbitration_id != 0x7FF:
        bus.send(m)
"""


def ping_pong_us(n: int = 2000) -> dict[str, float]:
    """Round trip of one 8-byte frame to an echo process and back over udp_loopback (us)."""
    import can
    import numpy as np

    a, b = free_ports(2)
    echo = subprocess.Popen([sys.executable, "-c", ECHO, f"127.0.0.1:{b}>127.0.0.1:{a}"],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert echo.stdout is not None and echo.stdout.readline().strip() == "READY"
        rtt = np.empty(n)
        msg = can.Message(arbitration_id=0x181, data=bytes(8), is_extended_id=False)
        with can.Bus(interface=INTERFACE, channel=f"127.0.0.1:{a}>127.0.0.1:{b}") as bus:
            for i in range(n + 100):
                t0 = time.perf_counter()
                bus.send(msg)
                if bus.recv(1.0) is None:
                    raise RuntimeError("ping-pong: no echo within 1 s")
                if i >= 100:
                    rtt[i - 100] = time.perf_counter() - t0
            bus.send(can.Message(arbitration_id=0x7FF, is_extended_id=False))
        echo.wait(10)
    finally:
        if echo.poll() is None:
            echo.kill()
            echo.wait()
    return {"p50": round(float(np.percentile(rtt, 50)) * 1e6, 1),
            "p99": round(float(np.percentile(rtt, 99)) * 1e6, 1), "n": n}


ECHO_BURST = """
import sys, can
frames = [can.Message(arbitration_id=0x181 + i, data=bytes(8), is_extended_id=False)
          for i in range(int(sys.argv[2]))]
with can.Bus(interface="udp_loopback", channel=sys.argv[1]) as bus:
    print("READY", flush=True)
    while (m := bus.recv(10.0)) is not None and m.arbitration_id != 0x7FF:
        with bus.burst():
            for f in frames:
                bus.send(f)
"""

PACED_PING = r"""
import json, sys, time
sys.path.insert(0, sys.argv[4])
import can
from stewart_hil.runtime.pacing import Pacer, apply_realtime
from stewart_hil.config import load_config
cfg = load_config(sets=json.loads(sys.argv[-1]))   # the bench's --set overrides
rt = apply_realtime(cfg["run"]["realtime"])
period, seconds, spin = float(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
adaptive, tolerance, channel = sys.argv[5] == "1", float(sys.argv[6]), sys.argv[7]
answers, wait = int(sys.argv[8]), float(sys.argv[9])
n = int(round(seconds / period))
rtt = []
lost = 0
sync = can.Message(arbitration_id=0x080, is_extended_id=False)
perf = time.perf_counter
with can.Bus(interface="udp_loopback", channel=channel) as bus:
    p = Pacer(period, spin, adaptive, tolerance)
    p.start()
    for k in range(n):
        p.wait()
        t0 = perf()
        while bus.recv(0.0) is not None:
            pass                                   # a late answer of the cycle before
        bus.send(sync)
        got = 0
        while got < answers:
            left = wait - (perf() - t0)
            if left <= 0.0 or bus.recv(left) is None:
                break
            got += 1
        if got < answers:
            lost += 1
        else:
            rtt.append(perf() - t0)
    bus.send(can.Message(arbitration_id=0x7FF, is_extended_id=False))
print(json.dumps({"rtt_s": rtt, "lost": lost, "cycles": n,
                  "realtime": {k: v["applied"] for k, v in rt.items.items()}}))
"""


def round_trip_case(seconds: float, period: float, spin: float, adaptive: bool,
                    tolerance: float, answers: int, wait: float,
                    echo_pre: Any, sets: list[str]) -> dict[str, Any]:
    """The floor under two_process's TPDO latency, as ``platform`` is the floor under its
    lateness: a SYNC frame at the run's deadlines (the same Pacer and real-time settings) over
    udp_loopback to an echo process scheduled as the rig (same CPU, same SCHED_FIFO) that answers
    with ``answers`` frames in one burst, as the rig's TPDOs; the time from the deadline's wake-up
    to the last answer received, in Python through python-can on both sides, and no other work.
    Paced, not back to back (``interface_ping_pong_us``): between two cycles both CPUs go idle,
    and on a VM the wake-up of an idle virtual CPU is most of a round trip."""
    a, b = free_ports(2)
    load = round(os.getloadavg()[0], 2)
    echo = subprocess.Popen([sys.executable, "-c", ECHO_BURST, f"127.0.0.1:{b}>127.0.0.1:{a}",
                             str(answers)], stdout=subprocess.PIPE, text=True,
                            preexec_fn=echo_pre)
    try:
        assert echo.stdout is not None and echo.stdout.readline().strip() == "READY"
        out = subprocess.run([sys.executable, "-c", PACED_PING, str(period), str(seconds),
                              str(spin), str(ROOT), "1" if adaptive else "0",
                              repr(float(tolerance)), f"127.0.0.1:{a}>127.0.0.1:{b}",
                              str(answers), repr(float(wait)), json.dumps(sets)],
                             capture_output=True, text=True, timeout=seconds * 3 + 60)
        echo.wait(10)
    finally:
        if echo.poll() is None:
            echo.kill()
            echo.wait()
    if out.returncode != 0:
        return {"error": out.stderr.strip().splitlines()[-1:] or ["failed"]}
    d = json.loads(out.stdout)
    rtt = np.asarray(d["rtt_s"])
    pc = percentiles(rtt, 1e6) if rtt.size else {"p50": None, "p99": None, "max": None}
    r = lambda x: None if x is None else round(x, 1)  # noqa: E731
    return {"load_before": load, "cycles": d["cycles"], "answers_per_cycle": answers,
            "lost_cycles": d["lost"], "round_trip_p50_us": r(pc["p50"]),
            "round_trip_p99_us": r(pc["p99"]), "round_trip_max_us": r(pc["max"]),
            "realtime": d["realtime"]}


def _may_fifo() -> bool:
    """Whether this process may use SCHED_FIFO (root, CAP_SYS_NICE or an rtprio limit)."""
    import resource

    if os.geteuid() == 0:
        return True
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    return soft > 0


PLATFORM = r"""
import json, os, sys, time
sys.path.insert(0, sys.argv[4])
from stewart_hil.runtime.pacing import Pacer, apply_realtime
from stewart_hil.config import load_config
cfg = load_config(sets=json.loads(sys.argv[-1]))   # the bench's --set overrides
rt = apply_realtime(cfg["run"]["realtime"])
period, seconds, spin = float(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
adaptive, tolerance = sys.argv[5] == "1", float(sys.argv[6])
n = int(round(seconds / period))
late = [0.0] * n
p = Pacer(period, spin, adaptive, tolerance)
p.start()
for k in range(n):
    late[k] = p.wait()[1]
print(json.dumps({"lateness_s": late, "skipped": p.skipped, "spin_us": p.spin * 1e6,
                  "spun_us_per_cycle": p.spun / max(1, p.k) * 1e6,
                  "realtime": {k: v["applied"] for k, v in rt.items.items()}}))
"""


def platform_case(seconds: float, period: float, spin: float, late_limit: float,
                  adaptive: bool = True, tolerance: float = 0.0,
                  sets: list[str] | None = None) -> dict[str, Any]:
    """The machine's own limit: the run's pacing (Pacer, the same real-time settings) with no
    work at all, cyclictest-style: what any loop in this process could hold on this machine."""
    load = round(os.getloadavg()[0], 2)
    out = subprocess.run([sys.executable, "-c", PLATFORM, str(period), str(seconds), str(spin),
                          str(ROOT), "1" if adaptive else "0", repr(float(tolerance)),
                          json.dumps(sets or [])],
                         capture_output=True, text=True, timeout=seconds * 3 + 60)
    if out.returncode != 0:
        return {"error": out.stderr.strip().splitlines()[-1:] or ["failed"]}
    d = json.loads(out.stdout)
    lat = np.asarray(d["lateness_s"])
    pc = percentiles(lat, 1e6)
    n_late = int(np.sum(lat > late_limit))
    return {"load_before": load, "cycles": int(lat.size), "late_cycles": n_late,
            "late_fraction": round(n_late / lat.size, 6), "lateness_p50_us": round(pc["p50"], 3),
            "lateness_p99_us": round(pc["p99"], 3), "lateness_max_us": round(pc["max"], 3),
            "skipped_deadlines": d["skipped"], "realtime": d["realtime"],
            "pacing": {"spin_us": round(d["spin_us"], 3),
                       "spun_us_per_cycle": round(d["spun_us_per_cycle"], 3)}}


def preexec(cpu: int | None, fifo: int | None):  # -> callable for Popen, or None
    if cpu is None and fifo is None:
        return None

    def pre() -> None:
        if cpu is not None:
            os.sched_setaffinity(0, {cpu})
        if fifo is not None:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo))
    return pre


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="loop time per case (60)")
    ap.add_argument("--only", choices=("platform", "inprocess", "two_process",
                                       "two_process_monitor"),
                    help="one case (two_process_monitor: with two_process, its reference)")
    ap.add_argument("--keep", metavar="DIR", help="keep the run directories and logs here")
    ap.add_argument("--rig-cpu", default="auto",
                    help="pin the rig process to this CPU; auto: one not in "
                         "run.realtime.cpu_affinity; none: not pinned")
    ap.add_argument("--rig-fifo", type=int, default=70, metavar="PRIO",
                    help="run the rig process under SCHED_FIFO at PRIO (default 70, below the "
                         "master's control thread; 0: normal scheduling); the emulated drives "
                         "stand in for hardware that answers a SYNC within microseconds")
    ap.add_argument("--master-fifo", type=int, metavar="PRIO",
                    help="start the master process under SCHED_FIFO at PRIO, so that every "
                         "thread it starts inherits it (the control thread then sets "
                         "run.realtime.sched_fifo_priority itself); default: normal")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="extra configuration override for both processes")
    ap.add_argument("--pairs", type=int, default=3,
                    help="interleaved pairs of two_process without and with the monitor whose "
                         "median ratio the live view's goals judge (default 3)")
    ap.add_argument("--fixed-spin", action="store_true",
                    help="with --only two_process: also the case with the fixed spin "
                         "(run.spin_adaptive=false) for reference (always in a full run)")
    ap.add_argument("--per-frame", action="store_true",
                    help="with --only two_process: also the case with one datagram per frame "
                         "(can.burst=false) for reference (always in a full run)")
    ap.add_argument("--numpy", action="store_true",
                    help="with --only two_process: also the case with the compiled parts off "
                         "(STEWART_HIL_NATIVE=0) for reference (always in a full run)")
    ap.add_argument("--smoke", action="store_true",
                    help="2 s per case: the code paths, not judged")
    args = ap.parse_args()
    if args.smoke:
        args.seconds = 2.0
        args.pairs = 1
    if args.pairs < 1:
        ap.error("--pairs must be >= 1")
    cfg = load_config(sets=args.set)
    period = float(cfg["run"]["period_s"])
    cycles = int(round(args.seconds / period))
    master_cpus = set(cfg["run"]["realtime"]["cpu_affinity"])
    avail = sorted(os.sched_getaffinity(0))
    if args.rig_cpu == "auto":
        others = [c for c in avail if c not in master_cpus]
        rig_cpu = others[0] if others else None
    elif args.rig_cpu == "none":
        rig_cpu = None
    else:
        rig_cpu = int(args.rig_cpu)
    rig_fifo = args.rig_fifo or None
    if rig_fifo is not None and not _may_fifo():
        result_note = f"SCHED_FIFO {rig_fifo} for the rig not permitted here: normal scheduling"
        rig_fifo = None
    else:
        result_note = None
    timeout = args.seconds * 3 + 120
    sets: list[str] = []
    for s in args.set:
        sets += ["--set", s]
    result: dict[str, Any] = {
        "seconds": args.seconds, "period_s": period, "cycles_requested": cycles,
        "trajectory": "roll 7 deg / 0.3 Hz (config/trajectories/roll.yaml, more periods)",
        "controller": "RJTSC", "cpus": os.cpu_count(), "python": sys.version.split()[0],
        "smoke": args.smoke,
    }
    with tempfile.TemporaryDirectory(prefix="bench-loop-") as tmp:
        out = Path(args.keep) if args.keep else Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        traj = out / "roll-long.yaml"
        write_trajectory(traj, args.seconds, cfg)
        common = ["--trajectory", str(traj), "--controller", "RJTSC", "--realtime",
                  "--cycles", str(cycles), "--no-live", *sets]
        if args.only in (None, "platform"):
            run_c = cfg["run"]
            result["platform"] = platform_case(args.seconds, period, float(run_c["spin_s"]),
                                               float(run_c["late_fraction"]) * period,
                                               bool(run_c["spin_adaptive"]),
                                               float(run_c["spin_tolerance_s"]), args.set)
        if args.only in (None, "platform", "two_process", "two_process_monitor"):
            # the floor under the TPDO latency: a paced round trip with no work (6 answers:
            # the rig's six synchronous TPDOs of the default mapping)
            run_c = cfg["run"]
            result["platform_round_trip"] = round_trip_case(
                min(args.seconds, 20.0), period, float(run_c["spin_s"]),
                bool(run_c["spin_adaptive"]), float(run_c["spin_tolerance_s"]), 6,
                float(run_c["tpdo_wait_fraction"]) * period, preexec(rig_cpu, rig_fifo),
                args.set)
        if args.only in (None, "inprocess"):
            result["inprocess"] = run_case(
                "inprocess", [str(EXE), "sim", *common, "--out", str(out / "inprocess")],
                out, args.seconds, period, None, None, timeout,
                preexec(None, args.master_fifo))
            result["inprocess"]["interface"] = "inprocess (stewart_hil.transport.inproc)"
            result["inprocess"]["master_process"] = {"sched_fifo": args.master_fifo}
        def two_case(k: int, name: str | None = None, extra: tuple[str, ...] = (),
                     rig_extra: tuple[str, ...] = (),
                     env_extra: dict[str, str] | None = None) -> dict[str, Any]:
            a, b = free_ports(2)
            rig_cmd = [str(EXE), "rig", "--interface", INTERFACE,
                       "--channel", f"127.0.0.1:{b}>127.0.0.1:{a}", *sets, *rig_extra]
            name = name or ("two_process" if k == 0 else f"two_process-{k}")
            master_cmd = [str(EXE), "run", *common, "--interface", INTERFACE,
                          "--channel", f"127.0.0.1:{a}>127.0.0.1:{b}",
                          "--out", str(out / name), *extra]
            r = run_case(name, master_cmd, out, args.seconds, period, rig_cmd,
                         preexec(rig_cpu, rig_fifo), timeout,
                         preexec(None, args.master_fifo), env_extra=env_extra)
            r["interface"] = INTERFACE
            if k == 0:
                r["interface_ping_pong_us"] = ping_pong_us(200 if args.smoke else 2000)
                r["interface_why"] = INTERFACE_WHY
            r["rig_process"] = {"cpu_affinity": rig_cpu, "sched_fifo": rig_fifo,
                                "note": result_note}
            r["master_process"] = {"sched_fifo": args.master_fifo}
            return r

        with_monitor = args.only in (None, "two_process_monitor")
        if args.only in (None, "two_process", "two_process_monitor"):
            # every variant of two_process (the monitor, the fixed spin, one datagram per frame)
            # is judged against two_process on --pairs interleaved rounds, the order rotated
            # each round: drift of a shared machine's speed then falls on all sides alike
            sides = ["off"] + (["on"] if with_monitor else []) + \
                (["fixed"] if args.only is None or args.fixed_spin else []) + \
                (["per_frame"] if args.only is None or args.per_frame else []) + \
                (["numpy"] if args.only is None or args.numpy else [])
            got: dict[str, list[dict[str, Any]]] = {s: [] for s in sides}
            unb = ("--set", "can.burst=false")
            rounds = args.pairs if len(sides) > 1 else 1
            for k in range(rounds):
                for side in sides[k % len(sides):] + sides[:k % len(sides)]:
                    sfx = "" if k == 0 else f"-{k}"
                    if side == "off":
                        got[side].append(two_case(k))
                    elif side == "on":
                        got[side].append(monitor_case(out, args.seconds, period, sets, common,
                                                      rig_cpu, rig_fifo, timeout,
                                                      args.master_fifo, k))
                    elif side == "fixed":
                        # the pacer's fixed spin (run.spin_adaptive=false)
                        got[side].append(two_case(k, "two_process_fixed_spin" + sfx,
                                                  ("--set", "run.spin_adaptive=false")))
                    elif side == "numpy":
                        # the compiled parts off in both processes (the numpy forms)
                        got[side].append(two_case(k, "two_process_numpy" + sfx,
                                                  env_extra={"STEWART_HIL_NATIVE": "0"}))
                    else:
                        # one datagram per frame on both sides (can.burst=false)
                        got[side].append(two_case(k, "two_process_per_frame" + sfx, unb, unb))
            offs = got["off"]
            result["two_process"] = offs[0]
            result["two_process_rounds"] = rounds_summary(offs)
            if got.get("fixed"):
                result["two_process_fixed_spin"] = got["fixed"][0]
                result["adaptive_spin"] = adaptive_spin(offs, got["fixed"])
            if got.get("per_frame"):
                result["two_process_per_frame"] = got["per_frame"][0]
                result["burst"] = burst_effect(offs, got["per_frame"])
            if got.get("numpy"):
                result["two_process_numpy"] = got["numpy"][0]
                result["compiled"] = compiled_effect(offs, got["numpy"])
            if got.get("on"):
                result["two_process_monitor"] = got["on"][0]
                result["monitor_pairs"] = monitor_pairs(offs, got["on"])
    two, floor = result.get("two_process") or {}, result.get("platform_round_trip") or {}
    if two.get("tpdo_latency_p99_us") is not None and floor.get("round_trip_p99_us") is not None:
        # what the drives' emulation and the master's own work add to the bare round trip
        two["tpdo_latency_p99_over_round_trip_us"] = round(
            two["tpdo_latency_p99_us"] - floor["round_trip_p99_us"], 1)
    result["verdict"] = verdict(result, args.smoke)
    print(json.dumps(result))
    return 0


def _get(r: dict[str, Any], *path: str) -> Any:
    for k in path:
        r = r.get(k) if isinstance(r, dict) else None
    return r


def _med(xs: list[Any]) -> float | None:
    ok = [x for x in xs if x is not None]
    return round(float(statistics.median(ok)), 3) if ok else None


def _delta(x: Any, y: Any) -> float | None:
    return round(x - y, 3) if x is not None and y is not None else None


def _paired(a: list[dict[str, Any]], b: list[dict[str, Any]], names: tuple[str, str],
            keys: tuple[tuple[str, tuple[str, ...]], ...]) -> dict[str, Any]:
    """Two variants of two_process over the bench's interleaved rounds: per key, each round's
    value in both, their difference, and the median difference (what compares: the host's
    speed moves between rounds, less within one). ``per_reference``: the master's CPU over the
    host reference of its own case (``reference_us``), a speed-free ratio."""
    out: dict[str, Any] = {"rounds": min(len(a), len(b))}
    for key, path in keys:
        xs = [_get(r, *path) for r in a]
        ys = [_get(r, *path) for r in b]
        ds = [_delta(x, y) for x, y in zip(xs, ys)]
        out[key] = {names[0]: xs, names[1]: ys, "delta": ds, "delta_median": _med(ds)}

    def per_ref(r: dict[str, Any]) -> float | None:
        m, ref = r.get("master_process_cpu_us_per_cycle"), r.get("reference_us")
        return round(m / ref, 3) if m is not None and ref else None

    xs, ys = [per_ref(r) for r in a], [per_ref(r) for r in b]
    out["master_cpu_per_reference"] = {
        names[0]: xs, names[1]: ys, names[0] + "_median": _med(xs),
        names[1] + "_median": _med(ys)}
    return out


def adaptive_spin(adaptive: list[dict[str, Any]], fixed: list[dict[str, Any]]) -> dict[str, Any]:
    """two_process with the adaptive spin against the fixed one (run.spin_adaptive=false), round
    by round: CPU per cycle spun and of the master process, lateness p99."""
    return _paired(adaptive, fixed, ("adaptive", "fixed"), (
        ("spun_us_per_cycle", ("pacing", "spun_us_per_cycle")),
        ("spin_us", ("pacing", "spin_us")),
        ("master_process_cpu_us_per_cycle", ("master_process_cpu_us_per_cycle",)),
        ("lateness_p99_us", ("lateness_p99_us",)),
        ("late_cycles", ("late_cycles",))))


def burst_effect(burst: list[dict[str, Any]], per_frame: list[dict[str, Any]]
                 ) -> dict[str, Any]:
    """two_process (can.burst: a cycle's RPDOs in one datagram, a SYNC's TPDOs in one) against
    one datagram per frame (can.burst=false), round by round: master and rig process CPU per
    cycle, the time spun, TPDO latency, lateness."""
    return _paired(burst, per_frame, ("burst", "per_frame"), (
        ("master_process_cpu_us_per_cycle", ("master_process_cpu_us_per_cycle",)),
        ("rig_process_cpu_us_per_cycle", ("rig_process_cpu_us_per_cycle",)),
        ("spun_us_per_cycle", ("pacing", "spun_us_per_cycle")),
        ("controller_cpu_us", ("controller_cpu_us",)),
        ("tpdo_latency_p99_us", ("tpdo_latency_p99_us",)),
        ("lateness_p99_us", ("lateness_p99_us",)),
        ("late_cycles", ("late_cycles",))))


def compiled_effect(compiled: list[dict[str, Any]], numpy_: list[dict[str, Any]]
                    ) -> dict[str, Any]:
    """two_process (the compiled control laws and forward kinematics) against their numpy
    forms (STEWART_HIL_NATIVE=0), round by round: the law's time, master and rig process CPU
    per cycle, TPDO latency, lateness."""
    return _paired(compiled, numpy_, ("compiled", "numpy"), (
        ("controller_cpu_us", ("controller_cpu_us",)),
        ("master_process_cpu_us_per_cycle", ("master_process_cpu_us_per_cycle",)),
        ("rig_process_cpu_us_per_cycle", ("rig_process_cpu_us_per_cycle",)),
        ("tpdo_latency_p99_us", ("tpdo_latency_p99_us",)),
        ("lateness_p99_us", ("lateness_p99_us",)),
        ("late_cycles", ("late_cycles",))))


ROUND_KEYS = ("master_process_cpu_us_per_cycle", "tpdo_latency_p99_us", "lateness_p99_us",
              "late_cycles", "reference_us")


def rounds_summary(offs: list[dict[str, Any]]) -> dict[str, Any]:
    """two_process in each of the bench's interleaved rounds (``--pairs``): the figures its
    absolute goals judge, per round and their median (what the verdict judges: one 60 s case
    on this shared VM moved by 20-40 % from round to round, at a load average below 1)."""
    out: dict[str, Any] = {"rounds": len(offs)}
    for key in ROUND_KEYS:
        xs = [r.get(key) for r in offs]
        out[key] = xs
        out[f"{key}_median"] = _med(xs)
    return out


def monitor_pairs(offs: list[dict[str, Any]], ons: list[dict[str, Any]]) -> dict[str, Any]:
    """Per interleaved pair (two_process without and with the monitor): the lateness p99 ratio
    and the CPU deltas, and their medians (what the verdict judges)."""
    def ratio(on: dict[str, Any], off: dict[str, Any]) -> float | None:
        a, b = on.get("lateness_p99_us"), off.get("lateness_p99_us")
        return round(a / b, 3) if a is not None and b else None

    out: dict[str, Any] = {"pairs": len(ons), "order": "off/on, on/off, ... (interleaved)"}
    out["lateness_p99_ratio"] = [ratio(b, a) for a, b in zip(offs, ons)]
    out["lateness_p99_ratio_median"] = _med(out["lateness_p99_ratio"])
    for key in ("controller_cpu_us", "master_process_cpu_us_per_cycle"):
        out[f"{key}_delta"] = [_delta(b.get(key), a.get(key)) for a, b in zip(offs, ons)]
        out[f"{key}_delta_median"] = _med(out[f"{key}_delta"])
    out["lateness_p99_us_off"] = [a.get("lateness_p99_us") for a in offs]
    out["lateness_p99_us_on"] = [b.get("lateness_p99_us") for b in ons]
    return out


def monitor_case(out: Path, seconds: float, period: float, sets: list[str], common: list[str],
                 rig_cpu: int | None, rig_fifo: int | None, timeout: float,
                 master_fifo: int | None, k: int = 0) -> dict[str, Any]:
    """two_process with ``--monitor 127.0.0.1:PORT`` and a Foxglove client connected and
    subscribed to every channel for the whole run (issue 16): what the live view costs the
    control process, against two_process of the same bench run."""
    from stewart_hil.monitor import free_tcp_port

    a, b = free_ports(2)
    port = free_tcp_port()
    name = "two_process_monitor" if k == 0 else f"two_process_monitor-{k}"
    rig_cmd = [str(EXE), "rig", "--interface", INTERFACE,
               "--channel", f"127.0.0.1:{b}>127.0.0.1:{a}", *sets]
    master_cmd = [str(EXE), "run", *common, "--interface", INTERFACE,
                  "--channel", f"127.0.0.1:{a}>127.0.0.1:{b}",
                  "--out", str(out / name), "--monitor", f"127.0.0.1:{port}"]
    r = run_case(name, master_cmd, out, seconds, period, rig_cmd,
                 preexec(rig_cpu, rig_fifo), timeout, preexec(None, master_fifo),
                 client=MonitorClient(port, timeout))
    r["interface"] = INTERFACE
    r["monitor"] = {"address": f"127.0.0.1:{port}", "client": "websockets, foxglove.sdk.v1, "
                    "subscribed to every channel"}
    r["rig_process"] = {"cpu_affinity": rig_cpu, "sched_fifo": rig_fifo}
    r["master_process"] = {"sched_fifo": master_fifo}
    return r


def verdict(result: dict[str, Any], smoke: bool) -> dict[str, Any]:
    """Issue 13's goals for this bench, judged on what was measured in this run: two_process
    against the platform case of the same run (no cycle later than T/2 where the platform has
    none, lateness p99 within the platform's + 150 us), its master process <= 300 us of CPU per
    cycle and TPDO latency p99 <= 400 us (both the median over the ``--pairs`` interleaved
    rounds: ``two_process_rounds``), and the inprocess case running its whole time. Issue 16's:
    two_process_monitor (the live view on, a client subscribed to every channel) against
    two_process of the same run: controller CPU (the law's mean compute time per cycle) and the
    master process's CPU per cycle at most 20 us more, lateness p99 within 10 %; the client
    served (correctness)."""
    v = Verdict(smoke=smoke)
    plat = result.get("platform") or {}
    two = result.get("two_process") or {}
    inp = result.get("inprocess") or {}
    src = "issue 13"

    def goal(name: str, measured: Any, op: str, target: Any, why: str | None = None,
             kind: str = "performance", source: str = src) -> None:
        if smoke or why is not None:
            v.not_judged(name, op, target, why or "smoke: 2 s per case", measured=measured,
                         kind=kind, source=source)
        else:
            v.check(name, measured, op, target, kind=kind, source=source)

    if two and plat:
        pl = plat.get("late_cycles")
        goal("two_process.late_cycles", two.get("late_cycles"), "==", 0,
             None if pl == 0 else f"the platform itself had {pl} late cycles")
        pp99 = plat.get("lateness_p99_us")
        goal("two_process.lateness_p99_us", two.get("lateness_p99_us"), "<=",
             None if pp99 is None else pp99 + 150.0,
             None if pp99 is not None else "no platform figure")
    if two:
        # the median over the interleaved rounds (one round: that round's figure), as the live
        # view's goals: two_process_rounds has every round's figure
        rounds = result.get("two_process_rounds") or {}
        for key, target in (("master_process_cpu_us_per_cycle", 300.0),
                            ("tpdo_latency_p99_us", 400.0)):
            med = rounds.get(f"{key}_median")
            goal(f"two_process.{key}", med if med is not None else two.get(key), "<=", target)
    mon = result.get("two_process_monitor") or {}
    pairs = result.get("monitor_pairs") or {}
    if mon and two and pairs:
        # the medians over the interleaved pairs (one pair: that pair's figures)
        for key in ("controller_cpu_us", "master_process_cpu_us_per_cycle"):
            delta = pairs.get(f"{key}_delta_median")
            goal(f"two_process_monitor.{key}_delta_us", delta, "<=", 20.0,
                 None if delta is not None else "not measured in both cases", source="issue 16")
        ratio = pairs.get("lateness_p99_ratio_median")
        goal("two_process_monitor.lateness_p99_ratio", ratio, "<=", 1.10,
             None if ratio is not None else "not measured in both cases", source="issue 16")
        got = (mon.get("monitor_client") or {}).get("total") or 0
        v.check("two_process_monitor.client_served", got > 0, "==", True, kind="correctness",
                source="issue 16")
    if inp:
        req = result.get("cycles_requested")
        ran = inp.get("stop_reason") in (f"cycle limit ({req} cycles)", "end of motion")
        goal("inprocess.whole_run", ran, "==", True)
    for name, case in (("inprocess", inp), ("two_process", two), ("two_process_monitor", mon)):
        if case:
            v.check(f"{name}.drives_disabled_at_the_end", case.get("drives_disabled"), "==",
                    True, kind="correctness", source=src)
    return v.as_dict()


if __name__ == "__main__":
    sys.exit(main())
