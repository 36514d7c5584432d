"""The campaign engine: many lockstep runs as Ray tasks, resumable, every outcome a row.

The engine is :func:`evaluate`: it takes a list of :class:`RunSpec` (a rig configuration, a
controller, a motion, overrides) and returns one row per spec, running only those the store does
not hold yet. ``stewart-hil campaign`` (:func:`run_campaign`) builds the specs from the rig
population of ``config/uncertainty.yaml``; a tuner builds them from its trials.

- Each run is :func:`execute`: a full ``stewart-hil sim`` run (lockstep, in-process virtual rig,
  over CAN) in a temporary directory that is deleted once its summary is read (``keep_runs`` keeps
  it); it never raises: a run that faults or raises is a row with its reason.
- Each run is a Ray task. Ray resubmits a task whose worker process died (``max_retries``); a
  task lost beyond that is a row too (status ``error``), never a gap.
- The driver records each row in the store in its own transaction the moment its task finishes:
  a campaign killed at any moment (SIGKILL included) keeps every row it had, and the same
  command again runs only what is missing. Ctrl-C (or SIGTERM) stops at once: the tasks in
  flight are cancelled, the store stays as it was after its last row; a second Ctrl-C raises.

Without an address the engine starts a local Ray bound to 127.0.0.1 (no dashboard, one worker
per core) and stops it at the end; with one it joins that cluster (``auto``: the one
``ray start`` left on this machine). docs/study.md has the details.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import hashlib
import json
import os
import re
import shutil
import signal
import socket
import tempfile
import threading
import time
from collections import deque
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterator, Sequence

from stewart_hil.errors import ConfigError

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config
    from stewart_hil.study.store import Store
    from stewart_hil.study.variants import Variant

DOF = ("surge", "sway", "heave", "roll", "pitch", "yaw")
CONTROLLERS = ("RJTSC", "RJSC", "PIDJSC")
MOTIONS = ("roll", "pitch", "yaw", "surge", "sway", "heave")
#: the longest reason text a row keeps (characters)
REASON_CHARS = 500


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign.

    ``config_text``: a complete configuration file (YAML text, merged over the defaults as
    ``--config`` would be); ``overrides``: ``--set`` expressions applied after it;
    ``motion``: the label rows carry (a name in config/trajectories/, or a file's stem);
    ``motion_source``: what was asked for (a name or a path); ``motion_text``: a file motion's
    text, shipped to the worker (None for a name); ``params``: columns copied into the row (the
    drawn parameters), not part of the key; ``max_cycles``: stop after this many cycles (tests);
    ``variant``: the label its rows carry and the report groups by (a :class:`Variant`'s name;
    empty: the controller's name). It is not part of the key: the runs are what they run.
    """

    rig_index: int
    config_text: str
    controller: str
    motion: str
    motion_source: str
    motion_text: str | None = None
    overrides: tuple[str, ...] = ()
    params: dict[str, float] = field(default_factory=dict, compare=False, hash=False)
    max_cycles: int | None = None
    variant: str = field(default="", compare=False)

    @property
    def key(self) -> str:
        """A hash of everything that defines the run (not of ``params``, which follow from it)."""
        ident = [self.config_text, self.controller, self.motion,
                 self.motion_text if self.motion_text is not None else self.motion_source,
                 list(self.overrides), self.max_cycles]
        return hashlib.sha256(json.dumps(ident).encode()).hexdigest()[:24]

    def identity(self) -> dict[str, Any]:
        """The columns every row of this spec carries, whatever became of the run."""
        return {"run_key": self.key, "rig_index": self.rig_index, "controller": self.controller,
                "variant": self.variant or self.controller, "motion": self.motion,
                "motion_source": self.motion_source,
                "overrides": json.dumps(list(self.overrides)), **self.params}


# ------------------------------------------------------------------------------------------------
# One run (in a worker process; no Ray here).


_VERSION: list[str] = []


def code_version() -> str:
    """``git describe --always --dirty`` of the checkout the code runs from, else the installed
    package's version (cached per process)."""
    if _VERSION:
        return _VERSION[0]
    import subprocess

    root = Path(__file__).resolve().parents[2]
    version = ""
    if (root / ".git").exists():
        try:
            version = subprocess.run(["git", "-C", str(root), "describe", "--always", "--dirty",
                                      "--tags"], capture_output=True, text=True, timeout=10,
                                     check=False).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            version = ""
    if not version:
        from importlib.metadata import PackageNotFoundError, version as pkg_version

        try:
            version = pkg_version("stewart-hil")
        except PackageNotFoundError:
            version = "unknown"
    _VERSION.append(version)
    return version


#: a :data:`LATE_KEYS` value: the key is always left out
ANY = object()
#: keys added to the configuration after stores were committed, each with the value at which a
#: store's fingerprint leaves it out (:data:`ANY`: always, a key that cannot change a lockstep
#: run). So a committed store keeps its fingerprint when the configuration gains a key, and a
#: run that sets the key away from that value is another configuration. Campaigns and tunings
#: run lockstep: the real-time pacer's settings never change their rows.
LATE_KEYS: dict[str, Any] = {
    "run.spin_adaptive": ANY,           # the real-time pacer's spin (docs/runtime.md)
    "run.spin_tolerance_s": ANY,        # the real-time pacer's spin (docs/runtime.md)
    "can.burst": ANY,                   # frames grouped into datagrams, not changed (runtime.md)
    "run.realtime.cpu_latency_us": ANY,  # real time's CPU latency request (lockstep makes none)
    # a law's own velocity filter (null: the shared control.velocity_filter.bandwidth_hz)
    "control.rjtsc.velocity_bandwidth_hz": None,
    "control.rjsc.velocity_bandwidth_hz": None,
    "control.pid.velocity_bandwidth_hz": None,
    # a law's own adaptation rates (null: the shared control.friction.gamma1/gamma2)
    "control.rjtsc.gamma1": None, "control.rjtsc.gamma2": None,
    "control.rjsc.gamma1": None, "control.rjsc.gamma2": None,
    "control.pid.gamma1": None, "control.pid.gamma2": None,
}


def without_late_keys(data: Any) -> Any:
    """A configuration tree without the :data:`LATE_KEYS` at their leave-out value (a copy)."""
    if not isinstance(data, dict):
        return data
    out = json.loads(json.dumps(data, sort_keys=True, default=str))
    for key, value in LATE_KEYS.items():
        *path, leaf = key.split(".")
        node = out
        for part in path:
            node = node.get(part) if isinstance(node, dict) else None
        if isinstance(node, dict) and leaf in node and (value is ANY or node[leaf] == value):
            del node[leaf]
    return out


def config_hash(data: Any) -> str:
    """sha256 of a configuration tree as canonical JSON (sorted keys), without the
    :data:`LATE_KEYS` at their leave-out value."""
    return hashlib.sha256(json.dumps(without_late_keys(data), sort_keys=True,
                                     default=str).encode()).hexdigest()


#: sections that say how campaigns and tunings are run and reported, not what a run does: a
#: store's fingerprint leaves them out (a new report bound or tuning setting keeps its rows)
NOT_IN_RUNS = ("study", "tune")


#: each law's own settings, ``control.<section>``, read by that law alone (every other key is
#: shared): a store's check on resume leaves out the own sections of laws the call does not run
#: (:func:`stale_keys`), and a tuning's fingerprint those of the other laws (:func:`law_config`)
LAW_SECTIONS: dict[str, str] = {"RJTSC": "rjtsc", "RJSC": "rjsc", "PIDJSC": "pid"}


def law_of_key(key: str) -> str | None:
    """The law whose own section holds a dotted configuration key, or None (a shared key)."""
    parts = key.split(".")
    if len(parts) >= 2 and parts[0] == "control":
        for law, section in LAW_SECTIONS.items():
            if parts[1] == section:
                return law
    return None


def law_config(data: dict[str, Any], law: str) -> dict[str, Any]:
    """A configuration tree without the other laws' own sections (a copy): what one law's runs
    read."""
    out = json.loads(json.dumps(data, sort_keys=True, default=str))
    control = out.get("control")
    if isinstance(control, dict):
        for other, section in LAW_SECTIONS.items():
            if other != law:
                control.pop(section, None)
    return out


def _sets_key(overrides: Sequence[str], key: str) -> bool:
    """Whether one of the ``--set`` expressions sets ``key`` (or a section holding it)."""
    for expr in overrides:
        k = expr.partition("=")[0].strip()
        if key == k or key.startswith(k + "."):
            return True
    return False


def stale_keys(stored: Any, current: Any, variants: Sequence["Variant"]) -> list[str]:
    """The dotted keys at which a store's runs were made with other settings than the runs of
    ``variants`` would be now: every key where the two configurations differ, except one in the
    own section of a law (:data:`LAW_SECTIONS`) that no variant of the call runs or that every
    variant of that law sets itself. So a store stays valid for RJTSC when PIDJSC's default gains
    change, and refuses PIDJSC's runs then. A law's own key that replaces a shared one
    (``settings.LAW_OWN_KEYS``) is also set by a variant that sets the shared key: a variant's
    ``--set`` is beyond the defaults, so it wins over the own key's default (``law_value``; the
    store's configuration is a campaign's defaults and ``--set``, never a user's own key)."""
    from stewart_hil.control.settings import LAW_OWN_KEYS

    out: list[str] = []
    for key in config_differences(stored, current):
        law = law_of_key(key)
        if law is not None:
            own = key.split(".")
            shared = LAW_OWN_KEYS.get(own[2]) if len(own) >= 3 else None
            mine = [v for v in variants if v.controller == law]
            if all(_sets_key(v.overrides, key) or (shared is not None and _sets_key(
                    v.overrides, shared)) for v in mine):   # none run it: True too
                continue
        out.append(key)
    return out


def runs_config(cfg: "Config") -> dict[str, Any]:
    """The configuration without :data:`NOT_IN_RUNS` (and the :data:`LATE_KEYS` at their
    leave-out value), as plain JSON data."""
    return without_late_keys({k: v for k, v in cfg.to_dict().items() if k not in NOT_IN_RUNS})


def runs_hash(cfg: "Config") -> str:
    """The hash a store's fingerprint holds: :func:`runs_config`'s."""
    return config_hash(runs_config(cfg))


def config_differences(old: Any, new: Any, prefix: str = "") -> list[str]:
    """The dotted keys where two configuration trees differ (added, removed or changed)."""
    if isinstance(old, dict) and isinstance(new, dict):
        out: list[str] = []
        for k in sorted(set(old) | set(new)):
            key = f"{prefix}.{k}" if prefix else str(k)
            if k not in old or k not in new:
                out.append(key)
            else:
                out += config_differences(old[k], new[k], key)
        return out
    return [] if old == new else [prefix]


_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def _one_line(text: str) -> str:
    line = " ".join(_ANSI.sub("", str(text)).split())
    return line[:REASON_CHARS]


def summary_row(summary: dict[str, Any], dof: str) -> dict[str, Any]:
    """The store's figures of one run's summary (run.json): every DOF's max and rms error, the
    commanded DOF's, the legs', the force quality, the stop."""
    te = summary.get("tracking_errors") or {}
    row: dict[str, Any] = {"dof": dof, "stop_reason": summary.get("stop_reason"),
                           "fault": int(bool(summary.get("fault"))),
                           "evaluated_cycles": summary.get("evaluated_cycles"),
                           "cycles": (summary.get("timing") or {}).get("cycles")}
    for d in DOF:
        e = te.get(d) or {}
        row[f"e_{d}_max"] = e.get("max_abs_error")
        row[f"e_{d}_rms"] = e.get("rms_error")
    own = te.get(dof) or {}
    row["max_abs_error"] = own.get("max_abs_error")
    row["rms_error"] = own.get("rms_error")
    row["unit"] = own.get("unit")
    legs = summary.get("leg_tracking_errors") or {}
    row["leg_max_mm"] = legs.get("max_abs_error")
    row["leg_rms_mm"] = legs.get("rms_error")
    for i in range(6):
        mx = legs.get("max_abs_error_legs") or [None] * 6
        rms = legs.get("rms_error_legs") or [None] * 6
        row[f"leg{i}_max_mm"] = mx[i]
        row[f"leg{i}_rms_mm"] = rms[i]
    fq = summary.get("force_quality") or {}
    for k in ("force_hf_rms_n", "force_hf_peak_hz", "motion_hf_rms_um", "force_rms_n",
              "force_ac_rms_n", "force_peak_n", "force_peak_ratio", "saturated_cycles",
              "samples"):
        row[f"fq_{k}"] = fq.get(k)
    return row


RUN_DIR_PREFIX = "stewart-hil-run-"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def sweep_run_dirs(parent: Path | None = None) -> int:
    """Delete the temporary run directories of worker processes that are gone (killed mid-run:
    a cancelled task, a dead worker, a killed node); return how many. Each is named
    ``stewart-hil-run-PID-...`` after the process that made it."""
    parent = Path(parent or tempfile.gettempdir())
    n = 0
    for d in parent.glob(f"{RUN_DIR_PREFIX}*-*"):
        pid = d.name[len(RUN_DIR_PREFIX):].split("-", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid)):
            shutil.rmtree(d, ignore_errors=True)
            n += 1
    return n


_LIBC: list[Any] = []


def release_memory() -> None:
    """Give a finished run's memory back: collect its reference cycles (a run's objects hold
    their arrays in cycles that the generational collector reaches late) and return the freed
    heap to the system (glibc's ``malloc_trim``; nothing elsewhere). Without it a long-lived
    worker grew by 3-8 MB a run (heap fragmentation, docs/study.md "Memory of a long-lived
    worker"); with it the worker's size is flat once the motion tables' cache is full."""
    gc.collect()
    if not _LIBC:
        name = ctypes.util.find_library("c")
        try:
            lib = ctypes.CDLL(name) if name else None
            _LIBC.append(lib if lib is not None and hasattr(lib, "malloc_trim") else None)
        except OSError:
            _LIBC.append(None)
    if _LIBC[0] is not None:
        _LIBC[0].malloc_trim(0)


def execute(spec: RunSpec, keep_dir: str | None = None) -> dict[str, Any]:
    """Run ``spec`` (a lockstep ``stewart-hil sim`` run) and return its row; never raises for
    what the run does (a fault or an exception is a row with status ``fault``/``error`` and its
    reason). The run directory is deleted unless ``keep_dir`` is given (then it is moved there)."""
    t0 = time.perf_counter()
    row: dict[str, Any] = spec.identity()
    row.update({"node": f"{socket.gethostname()}:{os.getpid()}", "code_version": code_version()})
    sweep_run_dirs()
    tmp = Path(tempfile.mkdtemp(prefix=f"{RUN_DIR_PREFIX}{os.getpid()}-"))
    try:
        from stewart_hil.config import load_config
        from stewart_hil.runtime.loop import RunOptions
        from stewart_hil.runtime.sim import simulate
        from stewart_hil.trajectory import load_trajectory

        cfg_file = tmp / "rig.yaml"
        cfg_file.write_text(spec.config_text)
        motion = spec.motion_source
        if spec.motion_text is not None:
            motion = str(tmp / f"{spec.motion}.yaml")
            Path(motion).write_text(spec.motion_text)
        cfg = load_config(cfg_file, list(spec.overrides) + ["can.commissioning=write"])
        row["config_hash"] = config_hash(cfg.to_dict())
        dof = DOF[load_trajectory(motion, cfg).commanded_dofs[0]]
        # a run whose directory is deleted writes no text files and no run.mcap (a third of
        # its time); a kept one gets them as stewart-hil sim would write them
        files = None if keep_dir is not None else False
        opts = RunOptions(trajectory=motion, controller=spec.controller, lockstep=True,
                          out_dir=tmp / "run", plots=False, live=False, handle_signals=False,
                          max_cycles=spec.max_cycles, text=files, mcap=files)
        res = simulate(cfg, opts, echo=lambda line: None)
        row.update(summary_row(res.summary, dof))
        row["exit_code"] = int(res.exit_code)
        if res.summary.get("fault") or res.exit_code == 1:
            row["status"] = "fault"
        elif res.exit_code == 0:
            row["status"] = "ok"
        else:
            row["status"] = "error"
        row["reason"] = _one_line(res.summary.get("stop_reason") or f"exit {res.exit_code}")
        if keep_dir is not None:
            dest = Path(keep_dir) / f"rig{spec.rig_index:04d}-{spec.controller}-{spec.motion}-" \
                                    f"{spec.key[:8]}"
            if dest.exists():
                shutil.rmtree(dest)
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.move(str(tmp / "run"), str(dest))
    except Exception as exc:  # noqa: BLE001 - every outcome is a row
        row["status"] = "error"
        row["reason"] = _one_line(f"{type(exc).__name__}: {exc}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        release_memory()
    row["wall_s"] = time.perf_counter() - t0
    return row


def lost_row(spec: RunSpec, exc: BaseException, attempts: int,
             raised: bool = False) -> dict[str, Any]:
    """The row of a task that returned no row: Ray gave up on it (its worker or node died
    ``attempts`` times), or a custom runner raised."""
    row = spec.identity()
    cause = getattr(exc, "cause", None) if raised else None
    if isinstance(cause, BaseException):      # RayTaskError: what the runner raised
        exc = cause
    first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    what = "the task raised" if raised else f"task lost after {attempts} attempts"
    row.update({"status": "error", "reason": _one_line(f"{what}: {type(exc).__name__}: {first}")})
    return row


# ------------------------------------------------------------------------------------------------
# Ray.


@contextmanager
def ray_session(address: str | None = None, cpus: int | None = None) -> Iterator[Any]:
    """The ``ray`` module, initialised: the caller's session if one is up; else a local Ray on
    127.0.0.1 with ``cpus`` CPUs (default: one per core), no dashboard; else (``address``) the
    cluster there. Shut down at the end if this function started or joined it."""
    from stewart_hil.study.ray_node import keep_loopback, quiet_env

    quiet_env()
    import logging

    import ray

    if ray.is_initialized():
        yield ray
        return
    try:
        if address is None:
            with keep_loopback():
                ray.init(address="local", num_cpus=int(cpus or os.cpu_count() or 1),
                         include_dashboard=False, _node_ip_address="127.0.0.1",
                         logging_level=logging.WARNING, log_to_driver=False)
        else:
            with keep_loopback():      # a driver on a loopback cluster's machine stays there
                ray.init(address=address, logging_level=logging.WARNING, log_to_driver=False)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise ConfigError("--address", address or "local",
                          f"cannot start or reach Ray: {_one_line(str(exc))}") from exc
    try:
        yield ray
    finally:
        ray.shutdown()


class _StopFlag:
    """The first SIGINT/SIGTERM sets the flag (the loop stops cleanly); a second SIGINT raises
    KeyboardInterrupt. Installed only in the main thread, restored on exit."""

    def __init__(self) -> None:
        self.set = False
        self.signal: int | None = None
        self._old: dict[int, Any] = {}

    def __enter__(self) -> "_StopFlag":
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if self.set and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.set = True
        self.signal = signum

    def __exit__(self, *exc: Any) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


@dataclass
class Evaluation:
    """What :func:`evaluate` did: ``rows`` per spec key (the store's and the new ones), how many
    ran now, how many were in the store already, whether a signal stopped it (and which)."""

    rows: dict[str, dict[str, Any]]
    ran: int
    skipped: int
    interrupted: bool = False
    signal: int | None = None
    wall_s: float = 0.0

    def ordered(self, specs: Sequence[RunSpec]) -> list[dict[str, Any]]:
        return [self.rows[s.key] for s in specs if s.key in self.rows]


Runner = Callable[[RunSpec, "str | None"], dict[str, Any]]


def _ray_task(runner: Runner, spec: RunSpec, keep_dir: str | None) -> dict[str, Any]:
    """The body of every Ray task: the runner's row plus the Ray node it ran on."""
    row = runner(spec, keep_dir)
    try:
        import ray

        row["ray_node"] = ray.get_runtime_context().get_node_id()[:16]
    except Exception:  # noqa: BLE001 - outside Ray (tests call this directly)
        row.setdefault("ray_node", None)
    return row


def evaluate(specs: Sequence[RunSpec], store: "Store | None" = None, *,
             address: str | None = None, cpus: int | None = None, max_retries: int = 2,
             task_cpus: float = 1.0, window_per_cpu: int = 2, keep_runs: Path | None = None,
             progress: bool = False, retry_errors: bool = False, runner: Runner | None = None,
             max_in_flight: int | None = None, label: str = "runs") -> Evaluation:
    """Run every spec the store does not hold yet as a Ray task; return a row for every spec.

    ``store``: rows are read from it and each new row is written to it as its task finishes
    (None: nothing is kept beyond the return value). ``retry_errors``: rows of status ``error``
    are run again. ``runner(spec, keep_dir)`` replaces :func:`execute` (it must return a row and
    not raise). ``max_in_flight`` caps the tasks submitted at once (default ``window_per_cpu``
    per cluster CPU). ``address``/``cpus``: see :func:`ray_session`. Other options:
    docs/study.md.
    """
    t0 = time.perf_counter()
    uniq: dict[str, RunSpec] = {}
    for s in specs:
        uniq.setdefault(s.key, s)
    rows: dict[str, dict[str, Any]] = {}
    if store is not None:
        if retry_errors:
            store.delete([k for k in store.error_keys() if k in uniq])
        rows = {r["run_key"]: r for r in store.rows() if r["run_key"] in uniq}
    todo = deque(s for k, s in uniq.items() if k not in rows)
    skipped = len(uniq) - len(todo)
    ran = 0
    if not todo:
        return Evaluation(rows, 0, skipped, wall_s=time.perf_counter() - t0)
    keep = str(keep_runs.resolve()) if keep_runs is not None else None
    fn = runner or execute
    with ray_session(address, cpus) as ray, _StopFlag() as stop, \
            _progress(progress, len(uniq), skipped, label) as bar:
        task = ray.remote(num_cpus=task_cpus, max_retries=max_retries)(_ray_task)
        pending: dict[Any, RunSpec] = {}
        last_cpus, cpus_at = 1.0, 0.0
        while (todo or pending) and not stop.set:
            now = time.monotonic()
            if now - cpus_at > 2.0:
                last_cpus = float(ray.cluster_resources().get("CPU", 1.0))
                cpus_at = now
            limit = max(1, int(window_per_cpu * max(last_cpus / task_cpus, 1.0)))
            if max_in_flight is not None:
                limit = max(1, min(limit, int(max_in_flight)))
            while todo and len(pending) < limit:
                s = todo.popleft()
                pending[task.remote(fn, s, keep)] = s
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            if ready:
                rest = [r for r in pending if r not in ready]
                more, _ = ray.wait(rest, num_returns=len(rest), timeout=0) if rest else ([], [])
                ready = list(ready) + list(more)
            for ref in ready:
                s = pending.pop(ref)
                try:
                    row = ray.get(ref)
                except Exception as exc:  # noqa: BLE001 - a lost task is a row
                    row = lost_row(s, exc, max_retries + 1,
                                   raised=isinstance(exc, ray.exceptions.RayTaskError))
                row = {**s.identity(), **row}
                if store is not None:
                    store.put(row)
                rows[s.key] = row
                ran += 1
                bar.advance(row)
        if stop.set and pending:
            for ref in pending:
                try:
                    ray.cancel(ref, force=True)
                except Exception:  # noqa: BLE001 - cancelling is best effort
                    pass
    return Evaluation(rows, ran, skipped, interrupted=stop.set, signal=stop.signal,
                      wall_s=time.perf_counter() - t0)


class _Bar:
    def __init__(self, prog: Any, task: Any) -> None:
        self.prog, self.task = prog, task
        self.faults = 0
        self.errors = 0

    def advance(self, row: dict[str, Any]) -> None:
        if row.get("status") == "fault":
            self.faults += 1
        elif row.get("status") == "error":
            self.errors += 1
        if self.prog is not None:
            self.prog.update(self.task, advance=1,
                             description=f"runs ({self.faults} faults, {self.errors} errors)")


@contextmanager
def _progress(enabled: bool, total: int, done: int, label: str) -> Iterator[_Bar]:
    """A rich progress bar over the runs with ETA (nothing when disabled)."""
    if not enabled:
        yield _Bar(None, None)
        return
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                               TimeElapsedColumn, TimeRemainingColumn)

    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn()) as prog:
        task = prog.add_task(label, total=total, completed=done)
        prog.start_task(task)
        yield _Bar(prog, task)


# ------------------------------------------------------------------------------------------------
# stewart-hil campaign.


def motion_spec(motion: str, cfg: "Config") -> tuple[str, str, str | None]:
    """(label, source, text) of a motion: a name in config/trajectories/ travels as its name,
    a file as its text (so a worker on another machine runs the same motion). Validated."""
    from stewart_hil.trajectory import load_trajectory
    from stewart_hil.trajectory.loader import resolve

    load_trajectory(motion, cfg)           # every motion checked before anything runs
    path, _ = resolve(motion, cfg)
    from stewart_hil.trajectory.loader import trajectory_dir

    if path.resolve().parent == trajectory_dir(cfg).resolve():
        return path.stem, path.stem, None
    return path.stem, str(motion), path.read_text()


def rig_file(out_dir: Path, index: int) -> Path:
    return out_dir / "rigs" / f"rig-{index:04d}.yaml"


def prepare_rigs(cfg: "Config", out_dir: Path, seed: int, rigs: int,
                 store: "Store | None" = None) -> list[tuple[str, dict[str, float]]]:
    """Draw rigs 0..rigs-1 of ``seed``, write each as ``DIR/rigs/rig-NNNN.yaml`` (a complete
    configuration file), validate each as ``stewart-hil sim --config`` would (a one-line error
    naming the file) and return (config text, parameter columns) per rig."""
    from stewart_hil.config import load_config
    from stewart_hil.study.uncertainty import draw, parameter_columns, rig_config_text

    out: list[tuple[str, dict[str, float]]] = []
    (out_dir / "rigs").mkdir(parents=True, exist_ok=True)
    for i in range(rigs):
        values = draw(cfg, seed, i)
        header = (f"rig {i} of study seed {seed} (stewart-hil campaign; config/uncertainty.yaml)"
                  f"\nre-run by hand: stewart-hil sim --config {rig_file(out_dir, i).name} "
                  f"--controller RJTSC --trajectory roll")
        text = rig_config_text(cfg, seed, i, header)
        path = rig_file(out_dir, i)
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
        load_config(path)
        params = parameter_columns(values)
        if store is not None:
            store.put_rig(i, params, text)
        out.append((text, params))
    return out


def campaign_specs(rigs: Sequence[tuple[str, dict[str, float]]],
                   controllers: Sequence["str | Variant"],
                   motions: Sequence[tuple[str, str, str | None]],
                   overrides: Sequence[str] = (), max_cycles: int | None = None) -> list[RunSpec]:
    """Every (rig, motion, variant) of a campaign, rig-major (the first rigs finish first). A
    name in ``controllers`` is the plain law; a :class:`Variant` adds its overrides after
    ``overrides``."""
    from stewart_hil.study.variants import Variant, plain

    vs = [c if isinstance(c, Variant) else plain(c) for c in controllers]
    return [RunSpec(i, text, v.controller, label, source, mtext,
                    tuple(overrides) + v.overrides, params, max_cycles,
                    variant=v.name if v.name != v.controller else "")
            for i, (text, params) in enumerate(rigs)
            for (label, source, mtext) in motions for v in vs]


def run_campaign(cfg: "Config", out_dir: Path, *, rigs: int, seed: int,
                 controllers: Sequence["str | Variant"] = CONTROLLERS,
                 motions: Sequence[str] = MOTIONS,
                 address: str | None = None, cpus: int | None = None, keep_runs: bool = False,
                 progress: bool = False, retry_errors: bool = False,
                 max_cycles: int | None = None) -> tuple[Evaluation, dict[str, Any]]:
    """``stewart-hil campaign``: draw the rigs, run what the store lacks, write the report.
    Returns the evaluation and the report (``report.json``/``report.md``/box plots in DIR)."""
    from stewart_hil.study.report import write_report
    from stewart_hil.study.store import Store
    from stewart_hil.study.variants import Variant, select, validate

    for c in controllers:
        if not isinstance(c, Variant) and c not in CONTROLLERS:
            raise ConfigError("--controllers", c, f"unknown controller (one of "
                                                  f"{', '.join(CONTROLLERS)})")
    variants = select([c for c in controllers if isinstance(c, Variant)],
                      [c.name if isinstance(c, Variant) else c for c in controllers])
    validate(variants, cfg)
    mspecs = [motion_spec(m, cfg) for m in motions]
    labels = [m[0] for m in mspecs]
    if len(set(labels)) != len(labels):
        raise ConfigError("--motions", ",".join(motions), "two motions share a name")
    fingerprint = {"seed": int(seed), "config_hash": runs_hash(cfg)}
    with Store(out_dir) as store:
        meta = store.meta()
        if meta:
            # the runs this call asks for must read what the store's runs read: the configuration
            # it was made with, less the own sections of laws this call does not run
            # (stale_keys); a store without its configuration (none made so) compares hashes
            if meta.get("seed") != seed:
                what = f"seed {meta.get('seed')}"
            elif isinstance(meta.get("config"), dict):
                stale = stale_keys(meta["config"], runs_config(cfg), variants)
                what = "" if not stale else \
                    f"another configuration (it differs at {', '.join(stale[:3])}" + \
                    (f" and {len(stale) - 3} more keys)" if len(stale) > 3 else ")")
            else:
                what = "" if meta.get("config_hash") == fingerprint["config_hash"] else \
                    "another configuration"
            if what:
                raise ConfigError(str(store.path), "",
                                  f"holds a campaign of {what}; use another --out, the same "
                                  f"--seed/--config/--set, or a variant with the store's values")
        if not meta:
            store.set_meta({**fingerprint, "config": runs_config(cfg),
                            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                            "code_version": code_version()})
        drawn = prepare_rigs(cfg, out_dir, seed, rigs, store)
        known = dict(meta.get("variants") or {})
        for v in variants:
            if v.name != v.controller:
                if v.name in known and known[v.name] != v.describe():
                    raise ConfigError(v.origin or "--variant", v.name,
                                      f"{store.path} holds a variant of this name with other "
                                      f"settings; name this one otherwise")
                known[v.name] = v.describe()
        store.set_meta({"variants": known})
        specs = campaign_specs(drawn, variants, mspecs, max_cycles=max_cycles)
        s = cfg["study"]
        ev = evaluate(specs, store, address=address, cpus=cpus, max_retries=int(s["max_retries"]),
                      task_cpus=float(s["task_cpus"]), window_per_cpu=int(s["window_per_cpu"]),
                      keep_runs=(out_dir / "runs") if keep_runs else None, progress=progress,
                      retry_errors=retry_errors)
        store.set_meta({"rigs": max(int(meta.get("rigs", 0) or 0), int(rigs))})
    report = write_report(out_dir, cfg)
    return ev, report


def spec_dict(spec: RunSpec) -> dict[str, Any]:
    """A spec as plain data (JSON)."""
    return asdict(spec)
