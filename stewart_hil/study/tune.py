"""``stewart-hil tune``: one tuning procedure for every law, with stability margins.

The procedure, the same for RJTSC, RJSC and PIDJSC:

- **Training rigs**: ``--rigs N`` rigs drawn from ``config/uncertainty.yaml`` with the tuning
  seed, as draw indices ``TRAIN_INDEX_BASE + i`` (:func:`training_index`): a campaign draws
  indices 0, 1, ... of its seed, so no held-out rig of ``stewart-hil campaign --seed B`` is a
  training rig, for any B (the same seed included) short of a campaign of 2^30 rigs.
- **Tuning motions**: the paper's six (``config/trajectories/``), shortened (:data:`TUNE_TIMING`:
  one period each, 0.5 s ramp in, 0.3 s ramp out, 0.05 s holds) with a 0.5 s move to the start
  (:data:`TUNE_SETS`): about 2 s a run here.
- **The cost** of a run (:func:`run_cost`): max |error| of the commanded DOF / the paper's bound
  (0.1 deg, 0.7 mm) + lambda x (leg force rms above 30 Hz) / F_ref (lambda 1, F_ref 50 N), at
  most 10; a run that faults or ends early costs 10. A trial's value is the 90th percentile over
  its runs (rigs x motions).
- **The search** (:data:`SPACES`): Optuna's TPE sampler (multivariate, seeded per trial from the
  tuning seed and the trial number, so a resumed study asks what an uninterrupted one would),
  one value per gain for all six legs, log-uniform ranges. The first trial is the law's
  configured gains (clipped into the ranges). Each trial's runs go through the campaign engine
  (:func:`stewart_hil.study.campaign.evaluate`): Ray tasks, rows in ``DIR/campaign.sqlite``.
- **The margins** (:data:`MARGINS`, :func:`margin_specs`), checked on the training rigs for the
  trials in order of value (every trial, or at most ``MarginSettings.candidates``) until one
  passes, a candidate's margins in two stages (:data:`MARGIN_STAGES`, the gains x2 first): the
  feedback gains x2, one extra period of actuation delay (the master's torque RPDOs one SYNC
  late), the rotor inertia x1.3 and x0.7, and the 2 ms hardware profile. A run passes a margin
  when it completes without a fault and its cost stays within ``ratio`` x the unperturbed
  run's cost (or below ``floor``, the cost of reaching the paper's bound). Opt-in, a sixth:
  ``--load-margin KG`` (:data:`LOAD_MARGIN`), +KG of payload in the middle of each training run's
  window, judged on that run's cost over the whole pose alone (at most ``load_floor``, 5).
- The accepted gains go to ``DIR/<law>.yaml`` (an includable configuration file with its
  provenance), the report to ``DIR/report.md``/``report.json``/``curve.png``.

**Store and resume.** ``DIR/tune.sqlite`` is Optuna's RDB storage (one SQLite file, committable,
resumable on another machine), ``DIR/campaign.sqlite`` the campaign store of every run. The same
command again continues the study (``--trials`` is the total); a killed process loses at most the
runs in flight (the trial in progress is left ``RUNNING`` and is evaluated again, with the same
parameters, from its finished runs); Ctrl-C stops cleanly. Details and reasons: docs/tuning.md.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import math
import time
import warnings
from contextlib import ExitStack
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np

from stewart_hil.errors import ConfigError
from stewart_hil.study.campaign import (CONTROLLERS, LAW_SECTIONS, MOTIONS, RunSpec,
                                        code_version, config_hash, evaluate, law_config)

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config
    from stewart_hil.study.store import Store

#: training rig i of tuning seed S is draw index TRAIN_INDEX_BASE + i of seed S (a campaign
#: draws 0, 1, ...: never the same rig)
TRAIN_INDEX_BASE = 1 << 30
TUNE_STORE = "tune.sqlite"
#: the tuning motions: the paper's six with this timing (one period, short ramps and holds)
TUNE_TIMING: dict[str, Any] = {"periods": 1, "ramp_in_s": 0.5, "ramp_out_s": 0.3,
                               "hold_start_s": 0.05, "hold_end_s": 0.05}
#: overrides of every tuning run: a short move to the start (5 cm in 0.5 s: a peak leg speed of
#: about 0.19 m/s, inside the cylinders' 0.25 m/s)
TUNE_SETS: tuple[str, ...] = ("run.move_to_start_s=0.5",)
#: the shipped hardware profile whose period the gains must also hold at (docs/hardware.md)
HARDWARE_PROFILE = "hardware/akd-emulator.yaml"
#: the law's file name (DIR/<law>.yaml, config/tuned/<law>.yaml) and configuration section
LAW_FILES = {"RJTSC": "rjtsc", "RJSC": "rjsc", "PIDJSC": "pidjsc"}
SECTIONS = LAW_SECTIONS
#: the margins, in the order they are checked and reported
MARGINS = ("gains_x2", "delay_1_period", "rotor_inertia_x1.3", "rotor_inertia_x0.7",
           "hardware_2ms")
#: the margins' stages: the gains x2 alone first (it rejects most candidates, at the cost of one
#: trial's runs), then the other four in one batch (their runs spread over the cluster together)
MARGIN_STAGES = (MARGINS[:1], MARGINS[1:])
#: the load-change margin (opt-in: ``MarginSettings.load_kg`` > 0, ``--load-margin KG``): checked
#: with the second stage (with ``--load-in-search`` in the first: its runs are the search's),
#: judged on an absolute cost (:func:`judge_load_margin`)
LOAD_MARGIN = "load_step"
#: trials sampled at random before TPE models the history (Optuna's default)
STARTUP_TRIALS = 10


# ------------------------------------------------------------------------------------------------
# The search spaces.


@dataclass(frozen=True)
class Param:
    """One tuned gain: the Optuna parameter ``name``, the configuration ``key`` it sets (a list
    of six equal values when ``legs``), its range [low, high] in the key's unit, log-uniform
    when ``log``."""

    name: str
    key: str
    low: float
    high: float
    log: bool = True
    legs: bool = True
    unit: str = ""


def _robust_space(section: str) -> tuple[Param, ...]:
    c = f"control.{section}"
    return (
        Param("kp", f"{c}.kp", 0.01, 1000.0, unit="N/mm"),
        Param("kv", f"{c}.kv", 0.001, 30.0, unit="N s/mm"),
        Param("s1", f"{c}.s1", 1.0, 300.0, unit="1/s"),
        Param("eps1", f"{c}.eps1", 0.05, 200.0, legs=False, unit="N m/s"),
        Param("rho0_n", f"{c}.rho0_n", 10.0, 1000.0, legs=False, unit="N"),
        Param("rho_e_n_per_m", f"{c}.rho_e_n_per_m", 1e3, 1e7, legs=False, unit="N/m"),
        Param("gamma1", "control.friction.gamma1", 5e-4, 5e3, unit="N/mm"),
        Param("gamma2", "control.friction.gamma2", 1e-2, 1e5, unit="(N s/m)/(m/s mm)"),
        Param("layer_gain_fraction", f"{c}.layer_gain_fraction", 0.1, 4.0, legs=False),
        Param("bandwidth_hz", "control.velocity_filter.bandwidth_hz", 20.0, 600.0, legs=False,
              unit="Hz"),
    )


#: per law, every tuned gain (docs/tuning.md, "The search spaces", says why each range is wide
#: enough)
SPACES: dict[str, tuple[Param, ...]] = {
    "RJTSC": _robust_space("rjtsc"),
    "RJSC": _robust_space("rjsc"),
    "PIDJSC": (
        Param("kp", "control.pid.kp", 10.0, 1e4, unit="N/mm"),
        Param("ki", "control.pid.ki", 0.01, 1e4, unit="N/(mm s)"),
        Param("kd", "control.pid.kd", 0.1, 100.0, unit="N s/mm"),
        Param("integral_limit_n", "control.pid.integral_limit_n", 10.0, 3000.0, legs=False,
              unit="N"),
        # its own filter since the tuned gains became its defaults (the robust laws' studies
        # searched the shared key and keep it: their own key is null, so the shared one acts)
        Param("bandwidth_hz", "control.pid.velocity_bandwidth_hz", 20.0, 600.0, legs=False,
              unit="Hz"),
    ),
}


def _get(cfg: "Config", key: str) -> Any:
    node: Any = cfg.data
    for part in key.split("."):
        node = node[part]
    return node


def configured(cfg: "Config", key: str, section: str | None = None) -> Any:
    """The value a key of a search space has for a law in a configuration: a setting a law may
    hold itself (``settings.LAW_OWN_KEYS``: the filter bandwidth, the adaptation rates) is the
    one the law reads (``settings.law_value``), whether ``key`` is the law's own key or the
    shared one (then ``section`` names the law's section)."""
    from stewart_hil.control.settings import LAW_OWN_KEYS, law_value

    parts = key.split(".")
    if len(parts) == 3 and parts[0] == "control" and parts[2] in LAW_OWN_KEYS and \
            parts[1] in SECTIONS.values():
        return law_value(cfg, parts[1], parts[2])
    for name, shared in LAW_OWN_KEYS.items():
        if key == shared:
            return law_value(cfg, section, name)
    return _get(cfg, key)


def configured_gains(cfg: "Config", controller: str, clip: bool = True) -> dict[str, float]:
    """The law's configured gains as a point of its space: a six-leg list gives its first
    value, clipped into the parameter's range (the first trial of every study; ``clip``
    False: as given, for ``--check configured``)."""
    out = {}
    for p in SPACES[controller]:
        v = configured(cfg, p.key, SECTIONS[controller])
        v = float(v[0] if isinstance(v, list) else v)
        out[p.name] = float(min(max(v, p.low), p.high)) if clip else v
    return out


def _num(v: float) -> str:
    return repr(float(v))


def gain_sets(controller: str, gains: dict[str, float]) -> tuple[str, ...]:
    """``--set`` expressions of a point of the law's space (all six legs alike)."""
    out = []
    for p in SPACES[controller]:
        v = _num(gains[p.name])
        out.append(f"{p.key}=[{', '.join([v] * 6)}]" if p.legs else f"{p.key}={v}")
    return tuple(out)


def doubled_gains(controller: str, gains: dict[str, float]) -> dict[str, float]:
    """The feedback gains x2 (6 dB): PIDJSC kp, ki, kd x2; RJTSC/RJSC Kp, Kv x2 and the robust
    term's linear gain rho^2 / eps doubled (eps_1 halved, ``layer_gain_fraction`` doubled: the
    widened layer eps_eff = max(eps_1, rho^2 / (fraction x limit)) halves too)."""
    g = dict(gains)
    if controller == "PIDJSC":
        for k in ("kp", "ki", "kd"):
            g[k] *= 2.0
    else:
        g["kp"] *= 2.0
        g["kv"] *= 2.0
        g["eps1"] /= 2.0
        g["layer_gain_fraction"] *= 2.0
    return g


# ------------------------------------------------------------------------------------------------
# Settings: what defines a tuning (a resume must match).


@dataclass(frozen=True)
class CostSettings:
    """The cost (docs/tuning.md, "The cost"): units deg, mm, N."""

    rotation_deg: float = 0.1           # paper section 4.3: RJTSC's rotation bound
    translation_mm: float = 0.7         # paper section 4.3: RJTSC's translation bound
    force_weight: float = 1.0           # lambda
    force_ref_n: float = 50.0           # F_ref: 50 N rms above 30 Hz costs as much as the bound
    fail_cost: float = 10.0             # a run that faults, raises or ends early
    percentile: float = 90.0            # a trial's value over its runs


@dataclass(frozen=True)
class MarginSettings:
    """The stability margins (docs/tuning.md, "The margins")."""

    candidates: int | None = None       # the best trials checked, best first, until one
    #                                     passes (None: every trial; 0: none)
    ratio: float = 3.0                  # a perturbed run's cost <= ratio x the unperturbed one's
    floor: float = 1.0                  # ... or below this (the cost of reaching the bound)
    gain_factor: float = 2.0            # (a): 6 dB
    delay_syncs: int = 1                # (b): one extra period of actuation delay
    inertia_factors: tuple[float, ...] = (1.3, 0.7)     # (c): x the rig's drawn value
    hardware: str = HARDWARE_PROFILE    # (d): relative to the configuration directory
    load_kg: float = 0.0                # (e): a payload step of this mass mid-window (0: off)
    load_floor: float = 5.0             # (e): its run's cost at most this (x the paper's bound)


def margin_names(ms: "MarginSettings | dict[str, Any]") -> tuple[str, ...]:
    """The margins these settings check, in order: :data:`MARGINS`, and :data:`LOAD_MARGIN`
    when ``load_kg`` > 0 (the settings, or as stored: a report's ``margin_settings``)."""
    kg = ms.get("load_kg") if isinstance(ms, dict) else ms.load_kg
    return MARGINS + ((LOAD_MARGIN,) if float(kg or 0.0) > 0 else ())


@dataclass(frozen=True)
class Motion:
    """A tuning motion: its label, the trajectory file's text, and whether it is a motion of
    config/trajectories/ shortened with :data:`TUNE_TIMING` (else a file used as it is)."""

    label: str
    text: str
    shortened: bool = False


@dataclass(frozen=True)
class TuneSettings:
    """Everything that defines a tuning study."""

    controller: str
    seed: int
    rigs: int
    motions: tuple[Motion, ...]
    sets: tuple[str, ...] = TUNE_SETS
    max_cycles: int | None = None
    cost: CostSettings = field(default_factory=CostSettings)
    margins: MarginSettings = field(default_factory=MarginSettings)
    #: the load change inside the search (``--load-in-search``): every trial also runs the load
    #: margin's runs (``margins.load_kg``), and its value gains the hinge max(0, the worst of
    #: their costs - ``margins.load_floor``), so TPE is steered away from gains that lose the
    #: payload, not only told at the end (docs/tuning.md, "(e)")
    load_search: bool = False
    #: the gains x2 inside the search (``--x2-in-search``): every trial also runs the 6 dB
    #: margin's runs, and a trial that fails that margin (:func:`x2_constraint` > 0) is
    #: infeasible to TPE (Optuna's ``constraints_func``), so the search learns where the margin
    #: ends instead of the walk discarding its best trials afterwards; the value is unchanged
    x2_search: bool = False

    def fingerprint(self, cfg_hash: str) -> dict[str, Any]:
        """What defines the trials, which a resume must match (JSON). The margins are not in
        it: they are checked after the trials, again on every call, with the settings given
        then (recorded with their verdicts)."""
        return {"controller": self.controller, "seed": self.seed, "rigs": self.rigs,
                "motions": [[m.label, hashlib.sha256(m.text.encode()).hexdigest()[:16],
                             m.shortened] for m in self.motions],
                "sets": list(self.sets), "max_cycles": self.max_cycles,
                "cost": asdict(self.cost),
                "space": [_jsonable(asdict(p)) for p in SPACES[self.controller]],
                "train_index_base": TRAIN_INDEX_BASE, "config_hash": cfg_hash,
                # only when on: the studies made before it keep their fingerprint
                **({"load_search": {"kg": self.margins.load_kg,
                                    "floor": self.margins.load_floor}}
                   if self.load_search else {}),
                **({"x2_search": {"ratio": self.margins.ratio, "floor": self.margins.floor}}
                   if self.x2_search else {})}


def _jsonable(o: Any) -> Any:
    return json.loads(json.dumps(o))


def tuning_motion_text(name: str, cfg: "Config") -> str:
    """The trajectory file of a paper motion with :data:`TUNE_TIMING` (YAML text)."""
    import yaml

    from stewart_hil.trajectory.loader import trajectory_dir

    data = yaml.safe_load((trajectory_dir(cfg) / f"{name}.yaml").read_text())
    data["trajectory"].update(TUNE_TIMING)
    data["trajectory"]["description"] = (f"{data['trajectory'].get('description', name)}, "
                                         f"shortened for tuning (stewart_hil.study.tune)")
    return yaml.safe_dump(data, sort_keys=False)


def tuning_motions(cfg: "Config", motions: Sequence[str] | None = None) -> tuple[Motion, ...]:
    """The tuning motions: the paper's six shortened (default), or ``motions`` as given (names
    in config/trajectories/ shortened the same way, YAML files as they are). Each is checked
    (file, keys, workspace) before anything runs: a one-line ConfigError naming it."""
    import tempfile

    from stewart_hil.model import Model
    from stewart_hil.trajectory import load_trajectory, prepare
    from stewart_hil.trajectory.loader import trajectory_dir

    names = list(motions) if motions else list(MOTIONS)
    out: list[Motion] = []
    model = Model.from_config(cfg)
    for m in names:
        path = Path(m)
        if path.suffix in (".yaml", ".yml") or "/" in m:
            if not path.is_file():
                raise ConfigError("--motions", m, "no such trajectory file")
            label, text, short = path.stem, path.read_text(), False
        elif (trajectory_dir(cfg) / f"{m}.yaml").is_file():
            label, text, short = m, tuning_motion_text(m, cfg), True
        else:
            raise ConfigError("--motions", m, "not a name in config/trajectories/ nor a file")
        with tempfile.TemporaryDirectory() as td:
            f = Path(td) / f"{label}.yaml"
            f.write_text(text)
            prepare(load_trajectory(str(f), cfg), cfg, model)
        out.append(Motion(label, text, short))
    labels = [m.label for m in out]
    if len(set(labels)) != len(labels):
        raise ConfigError("--motions", ",".join(names), "two motions share a name")
    return tuple(out)


def hardware_config(user_file: str | Path | None, sets: Sequence[str],
                    profile: str = HARDWARE_PROFILE) -> "Config":
    """The tuning configuration on the hardware profile: ``config/<profile>`` as ``stewart-hil
    sim --config`` reads it (defaults, then the profile), then the user's file and ``--set``s."""
    from stewart_hil.config import load_config
    from stewart_hil.config.loader import config_dir

    base = load_config(config_dir() / profile)
    return load_config(user_file, list(sets), base=base) if (user_file or sets) else base


# ------------------------------------------------------------------------------------------------
# Rigs, specs, costs.


def training_index(i: int) -> int:
    """The draw index of training rig ``i`` (:data:`TRAIN_INDEX_BASE` + i)."""
    return TRAIN_INDEX_BASE + int(i)


@dataclass(frozen=True)
class TrainingRig:
    """Training rig ``index``: its configuration text (nominal period and on the hardware
    profile), its drawn parameters and rotor inertia factor."""

    index: int
    text: str
    hw_text: str
    params: dict[str, float]
    rotor_inertia_factor: float


def training_rigs(cfg: "Config", hw_cfg: "Config", seed: int, rigs: int,
                  out_dir: Path | None = None, store: "Store | None" = None) -> list[TrainingRig]:
    """Draw the training rigs; write ``DIR/rigs/train-NN.yaml`` (and ``-2ms.yaml``, the same rig
    on the hardware profile), each a complete configuration ``stewart-hil sim --config`` takes;
    each validated (a one-line error naming the file)."""
    from stewart_hil.config import load_config
    from stewart_hil.study.uncertainty import draw, parameter_columns, rig_config_text

    out: list[TrainingRig] = []
    if out_dir is not None:
        (out_dir / "rigs").mkdir(parents=True, exist_ok=True)
    for i in range(rigs):
        k = training_index(i)
        values = draw(cfg, seed, k)
        head = (f"training rig {i} of tuning seed {seed}: draw index {k} (2^30 + {i}) of "
                f"config/uncertainty.yaml (stewart-hil tune)")
        text = rig_config_text(cfg, seed, k, head)
        hw_text = rig_config_text(hw_cfg, seed, k, head + f"\non the hardware profile "
                                                          f"config/{HARDWARE_PROFILE}")
        if out_dir is not None:
            for name, t in ((f"train-{i:02d}.yaml", text), (f"train-{i:02d}-2ms.yaml", hw_text)):
                path = out_dir / "rigs" / name
                if not path.exists() or path.read_text() != t:
                    path.write_text(t)
                load_config(path)
        params = parameter_columns(values)
        if store is not None:
            store.put_rig(i, params, text)
        out.append(TrainingRig(i, text, hw_text, params,
                               float(values.get("rig.rotor_inertia_factor",
                                                _get(cfg, "rig.rotor_inertia_factor")))))
    return out


def delay_fault(cfg: "Config", syncs: int = 1) -> str:
    """The fault that delays the master's torque RPDOs (RPDO1 of every node) by ``syncs``."""
    pdo = cfg["can"]["pdo"]["rpdo"]
    first = next(r for r in pdo if int(r["number"]) == 1)
    ids = sorted(int(first["cob_base"]) + int(n) for n in cfg["can"]["node_ids"])
    if ids != list(range(ids[0], ids[-1] + 1)):
        raise ConfigError("can.node_ids", str(cfg["can"]["node_ids"]),
                          "the delay margin needs consecutive node ids")
    return f"delay:syncs={int(syncs)},ids={ids[0]:#05x}-{ids[-1]:#05x},dir=tx"


def _spec(st: TuneSettings, rig: TrainingRig, motion: Motion, sets: Sequence[str],
          text: str | None = None, margin: str = "none") -> RunSpec:
    """One run: the rig (its text, or ``text``), the law, the motion (shipped as text), the
    tuning's overrides and then ``sets``; the row carries the drawn parameters and
    ``tune_margin`` (the margin's name, ``none`` for a trial's own run)."""
    return RunSpec(rig_index=rig.index, config_text=text if text is not None else rig.text,
                   controller=st.controller, motion=motion.label,
                   motion_source=f"{motion.label}.yaml", motion_text=motion.text,
                   overrides=tuple(st.sets) + tuple(sets),
                   params={**rig.params, "tune_margin": margin}, max_cycles=st.max_cycles)


def trial_specs(st: TuneSettings, rigs: Sequence[TrainingRig],
                gains: dict[str, float]) -> list[RunSpec]:
    """The runs of one trial: every training rig x every tuning motion, the gains as --set."""
    g = gain_sets(st.controller, gains)
    return [_spec(st, r, m, g) for r in rigs for m in st.motions]


def load_step_at_s(motion: Motion, cfg: "Config", sets: Sequence[str] = ()) -> float:
    """The rig time (s) of the middle of a tuning motion's evaluated window: the move to the
    start (``run.move_to_start_s`` with the tuning's ``sets``), then the motion's window middle.
    The rig's clock also counts the few SYNCs before the table starts (pre-cycles, enabling:
    about 10 here), so the step comes about 15 ms before the exact middle. Rounded to 1 ms."""
    import yaml

    from stewart_hil.trajectory.loader import parse_trajectory

    run_cfg = cfg.with_overrides(sets) if sets else cfg   # the tuning's own (TUNE_SETS) win
    m = parse_trajectory(yaml.safe_load(motion.text), motion.label, run_cfg)
    period = float(run_cfg["run"]["period_s"])
    t = np.arange(0.0, float(m.duration) + period, period)
    w = t[m.window(t)]
    mid = 0.5 * (float(w[0]) + float(w[-1])) if w.size else 0.5 * float(m.duration)
    return round(float(run_cfg["run"]["move_to_start_s"]) + mid, 3)


def margin_specs(st: TuneSettings, rigs: Sequence[TrainingRig], gains: dict[str, float],
                 cfg: "Config") -> dict[str, list[RunSpec]]:
    """The runs of each margin (:func:`margin_names`), in the order of :func:`trial_specs`."""
    ms = st.margins
    g = gain_sets(st.controller, gains)
    out: dict[str, list[RunSpec]] = {"gains_x2": x2_specs(st, rigs, gains)}
    fault = f"faults.inject={delay_fault(cfg, ms.delay_syncs)}"
    out["delay_1_period"] = [_spec(st, r, m, g + (fault,), margin="delay_1_period")
                             for r in rigs for m in st.motions]
    for f, name in zip(ms.inertia_factors, MARGINS[2:4]):
        out[name] = [_spec(st, r, m, g + (f"rig.rotor_inertia_factor="
                                          f"{_num(r.rotor_inertia_factor * f)}",), margin=name)
                     for r in rigs for m in st.motions]
    out["hardware_2ms"] = [_spec(st, r, m, g, text=r.hw_text, margin="hardware_2ms")
                           for r in rigs for m in st.motions]
    if ms.load_kg > 0:
        out[LOAD_MARGIN] = load_specs(st, rigs, gains, cfg)
    return out


def x2_specs(st: TuneSettings, rigs: Sequence[TrainingRig], gains: dict[str, float]
             ) -> list[RunSpec]:
    """The gains x2 margin's runs, in the order of :func:`trial_specs`; the search's x2 runs
    (``x2_search``) are the same runs, so the margin finds them in the store."""
    if st.margins.gain_factor != 2.0:
        raise ValueError("only the 6 dB gain margin is implemented")
    g2 = gain_sets(st.controller, doubled_gains(st.controller, gains))
    return [_spec(st, r, m, g2, margin="gains_x2") for r in rigs for m in st.motions]


def load_specs(st: TuneSettings, rigs: Sequence[TrainingRig], gains: dict[str, float],
               cfg: "Config") -> list[RunSpec]:
    """The load margin's runs (every rig x motion with +``load_kg`` at the middle of its
    window), in the order of :func:`trial_specs`; the search's load runs are the same runs
    (``load_search``), so the margin finds them in the store."""
    ms = st.margins
    g = gain_sets(st.controller, gains)
    at = {m.label: load_step_at_s(m, cfg, st.sets) for m in st.motions}
    return [_spec(st, r, m, g + (f"rig.load_step.at_s={_num(at[m.label])}",
                                 f"rig.load_step.mass_kg={_num(ms.load_kg)}"),
                  margin=LOAD_MARGIN)
            for r in rigs for m in st.motions]


def search_value(rows: Sequence[dict[str, Any]], load_rows: Sequence[dict[str, Any]],
                 st: TuneSettings) -> float:
    """A trial's value in the search: :func:`trial_value` of its runs, plus (``load_search``)
    the hinge max(0, the worst :func:`pose_cost` of its load runs - ``load_floor``): zero for
    gains that hold the payload within the floor, so it reorders only the ones that do not."""
    value = trial_value([run_cost(r, st.cost, st.max_cycles) for r in rows], st.cost)
    if load_rows:
        worst = max(pose_cost(r, st.cost, st.max_cycles) for r in load_rows)
        value += max(0.0, worst - st.margins.load_floor)
    return value


def run_complete(row: dict[str, Any], max_cycles: int | None = None) -> bool:
    """The run ended normally: no fault, no error, the end of its motion (or of the cycle
    limit a test set), a score."""
    stop = str(row.get("stop_reason") or "")
    ended = stop == "end of motion" or (max_cycles is not None and stop.startswith("cycle limit"))
    return (row.get("status") == "ok" and not row.get("fault") and ended
            and row.get("max_abs_error") is not None)


def run_cost(row: dict[str, Any], cost: CostSettings = CostSettings(),
             max_cycles: int | None = None) -> float:
    """One run's cost: max |error| of the commanded DOF / the paper's bound + lambda x force rms
    above the cutoff / F_ref, at most ``fail_cost``; ``fail_cost`` for a run that did not
    complete (so no run scores worse than a fault: a search never prefers gains that fault
    early to gains that finish badly)."""
    if not run_complete(row, max_cycles):
        return cost.fail_cost
    bound = cost.rotation_deg if row.get("unit") == "deg" else cost.translation_mm
    return _with_force(float(row["max_abs_error"]) / bound, row, cost)


def _with_force(error_ratio: float, row: dict[str, Any], cost: CostSettings) -> float:
    """An error over its bound + lambda x force rms above the cutoff / F_ref, at most
    ``fail_cost`` (a non-finite sum is ``fail_cost``)."""
    hf = row.get("fq_force_hf_rms_n")
    c = error_ratio + cost.force_weight * (float(hf) if hf is not None else 0.0) / \
        cost.force_ref_n
    return min(c, cost.fail_cost) if math.isfinite(c) else cost.fail_cost


def trial_value(costs: Sequence[float], cost: CostSettings = CostSettings()) -> float:
    """A trial's value: the ``percentile`` of its runs' costs (numpy's linear interpolation)."""
    return float(np.percentile(np.asarray(costs, dtype=float), cost.percentile))


def x2_constraint(base_rows: Sequence[dict[str, Any]], rows: Sequence[dict[str, Any]],
                  st: TuneSettings) -> float:
    """The gains x2 margin as a constraint for the search: the largest excess of a x2 run's cost
    over its allowance max(ratio x the trial's own run's cost, floor); ``fail_cost`` for a run
    (either) that did not complete. <= 0 exactly when :func:`judge_margin` passes the trial's
    x2 runs (and its own runs completed, which the walk requires of a candidate)."""
    worst = -math.inf
    for b, r in zip(base_rows, rows, strict=True):
        if not (run_complete(b, st.max_cycles) and run_complete(r, st.max_cycles)):
            return float(st.cost.fail_cost)
        cb = run_cost(b, st.cost, st.max_cycles)
        cr = run_cost(r, st.cost, st.max_cycles)
        worst = max(worst, cr - max(st.margins.ratio * cb, st.margins.floor))
    return float(worst) if math.isfinite(worst) else float(st.cost.fail_cost)


#: the trial's user attribute that holds :func:`x2_constraint` (``x2_search``)
X2_ATTR = "x2_constraint"


def _x2_constraints(trial: Any) -> tuple[float]:
    """Optuna's ``constraints_func``: a trial without the attribute counts as infeasible."""
    c = trial.user_attrs.get(X2_ATTR)
    return (float(c) if c is not None else CostSettings().fail_cost,)


@dataclass
class MarginResult:
    """One margin of one candidate: passed, the runs that failed, the largest cost ratio."""

    passed: bool | None                 # None: not checked
    runs: int = 0
    failed: list[str] = field(default_factory=list)
    worst_ratio: float | None = None
    worst_cost: float | None = None


def judge_margin(base_rows: Sequence[dict[str, Any] | None],
                 rows: Sequence[dict[str, Any] | None], st: TuneSettings) -> MarginResult:
    """Every perturbed run completes and costs at most max(ratio x its unperturbed run's cost,
    floor). Rows in the same order; a missing row is 'not checked'."""
    if any(r is None for r in rows) or any(r is None for r in base_rows):
        return MarginResult(None)
    res = MarginResult(True, runs=len(rows))
    ratios, costs = [], []
    for b, r in zip(base_rows, rows, strict=True):
        assert b is not None and r is not None
        cb = run_cost(b, st.cost, st.max_cycles)
        cr = run_cost(r, st.cost, st.max_cycles)
        costs.append(cr)
        ratios.append(cr / cb if cb > 0 else math.inf)
        where = f"rig {r['rig_index']} {r['motion']}"
        if not run_complete(r, st.max_cycles):
            res.failed.append(f"{where}: {r.get('reason') or r.get('status')}")
        elif cr > max(st.margins.ratio * cb, st.margins.floor):
            res.failed.append(f"{where}: cost {cr:.3g} > {st.margins.ratio:g} x {cb:.3g}")
    res.passed = not res.failed
    res.worst_ratio = float(max(ratios)) if ratios else None
    res.worst_cost = float(max(costs)) if costs else None
    return res


#: the pose's DOFs as a row holds their max |error| (``e_<dof>_max``: mm, deg)
POSE_DOFS = (("surge", "mm"), ("sway", "mm"), ("heave", "mm"), ("roll", "deg"), ("pitch", "deg"),
             ("yaw", "deg"))


def worst_dof(row: dict[str, Any], cost: CostSettings = CostSettings()
              ) -> tuple[str, float, float]:
    """The DOF whose max |error| is the largest over its paper bound: (name, error in mm or deg,
    error / bound); ("", 0, 0) for a row without pose errors."""
    best = ("", 0.0, 0.0)
    for dof, unit in POSE_DOFS:
        v = row.get(f"e_{dof}_max")
        if v is None:
            continue
        r = float(v) / (cost.rotation_deg if unit == "deg" else cost.translation_mm)
        if r > best[2] or not math.isfinite(r):
            best = (dof, float(v), r)
    return best


def pose_cost(row: dict[str, Any], cost: CostSettings = CostSettings(),
              max_cycles: int | None = None) -> float:
    """:func:`run_cost` over the whole pose: the largest max |error| of the six DOFs, each over
    its paper bound (:func:`worst_dof`), + lambda x force rms above the cutoff / F_ref (a payload
    step makes the platform sag in heave and tilt whatever DOF the motion commands); at most
    ``fail_cost``, as a run's cost."""
    if not run_complete(row, max_cycles):
        return cost.fail_cost
    return _with_force(worst_dof(row, cost)[2], row, cost)


def judge_load_margin(rows: Sequence[dict[str, Any] | None], st: TuneSettings) -> MarginResult:
    """The load change: every run with the payload step completes and its cost over the whole
    pose (:func:`pose_cost`) is at most ``load_floor``: an absolute criterion against the paper's
    bounds, not against the run without the step (no law stays within a few times its own error
    there: +100 kg is about 164 N of unmodelled gravity per leg). ``worst_ratio`` is the worst
    cost over the floor: the report shows at which floor the candidate would pass."""
    if any(r is None for r in rows):
        return MarginResult(None)
    res = MarginResult(True, runs=len(rows))
    costs = []
    floor = st.margins.load_floor
    for r in rows:
        assert r is not None
        c = pose_cost(r, st.cost, st.max_cycles)
        costs.append(c)
        where = f"rig {r['rig_index']} {r['motion']}"
        if not run_complete(r, st.max_cycles):
            res.failed.append(f"{where}: {r.get('reason') or r.get('status')}")
        elif c > floor:
            dof, err, ratio = worst_dof(r, st.cost)
            unit = dict(POSE_DOFS).get(dof, "")
            res.failed.append(f"{where}: cost {c:.3g} > {floor:g} with +{st.margins.load_kg:g} "
                              f"kg ({dof} {err:.3g} {unit}, {ratio:.3g}x its bound)")
    res.passed = not res.failed
    res.worst_cost = float(max(costs)) if costs else None
    res.worst_ratio = res.worst_cost / floor if costs and floor > 0 else None
    return res


# ------------------------------------------------------------------------------------------------
# The study (Optuna, RDB storage in DIR/tune.sqlite).


def _optuna() -> Any:
    try:
        import optuna
    except ImportError as exc:
        raise ConfigError("stewart-hil tune", "", "needs Optuna: pip install -e '.[study]'"
                          ) from exc
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    # TPE's constraints_func (``--x2-in-search``): deprecated in Optuna 5 for
    # Trial.set_constraint, which Optuna 4 (also supported here) lacks; both read it alike
    warnings.filterwarnings("ignore", message=".*constraints_func.*", category=FutureWarning)
    return optuna


def study_name(controller: str) -> str:
    return f"tune-{controller}"


def open_study(out_dir: Path, controller: str | None, create: bool) -> Any:
    """The Optuna study of DIR (``tune.sqlite``); one-line errors for a file that is not a
    tuning store, a store of another law, or (``create`` False) no store."""
    optuna = _optuna()
    path = Path(out_dir) / TUNE_STORE
    if not path.exists() and not create:
        raise ConfigError(str(out_dir), "", f"no tuning store ({TUNE_STORE}) in this directory")
    if path.exists():
        with open(path, "rb") as f:
            if f.read(16) not in (b"SQLite format 3\x00", b""):
                raise ConfigError(str(path), "", "not a tuning store: not an SQLite file")
    if path.exists() and path.stat().st_size:
        import sqlite3

        try:
            with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as db:
                tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master "
                                                   "WHERE type = 'table'")}
        except sqlite3.DatabaseError as exc:
            raise ConfigError(str(path), "", f"not a tuning store: {exc}") from exc
        if tables and "studies" not in tables:
            raise ConfigError(str(path), "", f"not a tuning store (an SQLite file with the "
                                             f"tables {', '.join(sorted(tables)[:5])})")
    if create:
        path.parent.mkdir(parents=True, exist_ok=True)
    url = f"sqlite:///{path.resolve()}"
    try:
        storage = optuna.storages.RDBStorage(url)
        names = optuna.study.get_all_study_names(storage)
    except Exception as exc:  # noqa: BLE001 - any failure to read it is one line
        text = " ".join(str(exc).split())[:200]
        raise ConfigError(str(path), "", f"not a tuning store: {type(exc).__name__}: {text}"
                          ) from exc
    tuned = [n for n in names if n.startswith("tune-")]
    if len(tuned) > 1 or (names and not tuned):
        raise ConfigError(str(path), "", f"not a tuning store of stewart-hil tune (studies "
                                         f"{', '.join(names)})")
    if tuned:
        have = tuned[0][len("tune-"):]
        if controller is not None and have != controller:
            raise ConfigError(str(path), "", f"holds a tuning of {have}, not {controller}: use "
                                             f"another --out")
        return optuna.load_study(study_name=tuned[0], storage=storage)
    if not create or controller is None:
        raise ConfigError(str(path), "", "holds no tuning study")
    return optuna.create_study(study_name=study_name(controller), storage=storage,
                               direction="minimize")


def _sampler(seed: int, n: int, x2_search: bool = False) -> Any:
    """TPE for trial ``n`` of a study of ``seed``: seeded from both (a resume asks the same);
    with ``x2_search`` it reads each trial's :data:`X2_ATTR` as its constraint."""
    optuna = _optuna()
    return optuna.samplers.TPESampler(seed=(int(seed) * 1_000_003 + int(n)) % (2**32),
                                      multivariate=True, n_startup_trials=STARTUP_TRIALS,
                                      constraints_func=_x2_constraints if x2_search else None)


def distributions(controller: str) -> dict[str, Any]:
    optuna = _optuna()
    return {p.name: optuna.distributions.FloatDistribution(p.low, p.high, log=p.log)
            for p in SPACES[controller]}


def completed(study: Any) -> list[Any]:
    optuna = _optuna()
    return sorted(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)),
                  key=lambda t: t.number)


def ranking(study: Any) -> list[Any]:
    """Completed trials, the lowest value first (ties: the earlier trial)."""
    return sorted(completed(study), key=lambda t: (t.value, t.number))


# ------------------------------------------------------------------------------------------------
# Running it.


@dataclass
class TuneResult:
    """What :func:`run_tune` did and found."""

    out_dir: Path
    trials: int                          # completed trials in the study
    ran_trials: int                      # trials evaluated by this call
    runs_ran: int
    interrupted: bool = False
    signal: int | None = None
    accepted: dict[str, Any] | None = None
    yaml_path: Path | None = None
    report: dict[str, Any] = field(default_factory=dict)
    wall_s: float = 0.0
    check: dict[str, Any] | None = None   # ``check``: the gain set's margins (candidate_margins)


class _Engine:
    """evaluate() with the tuning's store and Ray options; Ray started once, on first need."""

    def __init__(self, store: "Store", stack: ExitStack, address: str | None,
                 cpus: int | None, study_cfg: dict[str, Any]) -> None:
        self.store, self.stack, self.address, self.cpus = store, stack, address, cpus
        self.s = study_cfg
        self.ray_up = False
        self.ran = 0

    def __call__(self, specs: Sequence[RunSpec]) -> Any:
        from stewart_hil.study.campaign import ray_session

        have = self.store.keys()
        if not self.ray_up and any(s.key not in have for s in specs):
            self.stack.enter_context(ray_session(self.address, self.cpus))
            self.ray_up = True
        ev = evaluate(specs, self.store, address=self.address, cpus=self.cpus,
                      max_retries=int(self.s["max_retries"]), task_cpus=float(self.s["task_cpus"]),
                      window_per_cpu=int(self.s["window_per_cpu"]), label="tuning runs")
        self.ran += ev.ran
        return ev


def _fp_hash(fp: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(fp, sort_keys=True).encode()).hexdigest()


def _check_resume(study: Any, fp: dict[str, Any], path: Path,
                  legacy_hash: str | None = None) -> bool:
    """A resumed study must be the same tuning: every setting of its fingerprint alike. A study
    made before the fingerprint left out the other laws' sections holds the hash of the whole
    configuration (``legacy_hash``): if that matches, the configuration is the one it was made
    with, and the study is to be given the current fingerprint (returns True)."""
    have = study.user_attrs.get("settings")
    if have is not None and legacy_hash is not None and have != fp \
            and have == {**fp, "config_hash": legacy_hash}:
        return True
    if have is not None and have != fp:
        diff = sorted(k for k in set(have) | set(fp) if have.get(k) != fp.get(k))
        raise ConfigError(str(path), "",
                          f"holds a tuning with other settings ({', '.join(diff)}); use another "
                          f"--out, or the same --rigs/--seed/--motions/--config/--set")
    return False


def run_tune(cfg: "Config", out_dir: Path, *, controller: str, rigs: int, trials: int,
             seed: int, hw_cfg: "Config | None" = None, motions: Sequence[str] | None = None,
             address: str | None = None, cpus: int | None = None, progress: bool = False,
             max_cycles: int | None = None, margins: MarginSettings | None = None,
             sets: Sequence[str] = TUNE_SETS, command: str = "", load_search: bool = False,
             echo: Callable[[str], None] = print, check: str | None = None,
             x2_search: bool = False) -> TuneResult:
    """``stewart-hil tune``: run the study up to ``trials`` completed trials, then check the
    margins of the best trials and write the accepted gains and the report (module docstring).
    ``check`` (``--check``): run no trial and no walk; check every margin of one gain set of an
    existing study instead, a trial's number or ``configured`` (the gains of ``cfg``, as given),
    and write ``DIR/check-<trial N|configured>.json`` (:attr:`TuneResult.check`).
    ``sets``: overrides of every run (default :data:`TUNE_SETS`); ``max_cycles``: every run
    stops there (tests; a run stopped there counts as complete); ``margins.candidates`` 0: no
    margins are checked. Every input is checked before Ray starts (one-line
    :class:`ConfigError`)."""
    from stewart_hil.study.campaign import _StopFlag
    from stewart_hil.study.store import Store

    t0 = time.perf_counter()
    if controller not in CONTROLLERS:
        raise ConfigError("--controller", controller,
                          f"unknown controller (one of {', '.join(CONTROLLERS)})")
    for opt, v in (("--rigs", rigs), ("--trials", trials)):
        if v < 1:
            raise ConfigError(opt, str(v), "must be >= 1")
    if seed < 0:
        raise ConfigError("--seed", str(seed), "must be >= 0")
    from stewart_hil.control.settings import LAW_OWN_KEYS

    for name, shared in LAW_OWN_KEYS.items():   # the search sets the shared key (a --set): an
        own = f"control.{SECTIONS[controller]}.{name}"    # own key set beyond the defaults wins
        if shared in {p.key for p in SPACES[controller]} and _get(cfg, own) is not None \
                and cfg.set_beyond_defaults(own):
            raise cfg.error(own, f"is set, so the shared {shared} the {controller} search tunes "
                                 f"would not act: leave it out (or null)")
    out_dir = Path(out_dir)
    margins = margins or MarginSettings()
    if load_search and not margins.load_kg > 0:
        raise ConfigError("--load-in-search", "", "needs --load-margin KG (the payload step the "
                                                  "search and the margin use)")
    hw_cfg = hw_cfg if hw_cfg is not None else hardware_config(None, [], margins.hardware)
    st = TuneSettings(controller, int(seed), int(rigs), tuning_motions(cfg, motions),
                      sets=tuple(sets), max_cycles=max_cycles, margins=margins,
                      load_search=bool(load_search), x2_search=bool(x2_search))
    # what the law's runs read: the configuration without the other laws' own sections, so a
    # change of PIDJSC's defaults leaves an RJTSC tuning valid (campaign.law_config)
    fp = st.fingerprint(config_hash(law_config(cfg.to_dict(), controller)))
    fp_hash = _fp_hash(fp)
    legacy = config_hash(cfg.to_dict())          # the fingerprint of studies made before that
    _optuna()                                   # installed, or one line
    res = TuneResult(out_dir, 0, 0, 0)
    migrated = False
    if check is not None:
        if check != "configured" and not check.isdigit():
            raise ConfigError("--check", check, "expected a trial's number or 'configured'")
        if not (out_dir / TUNE_STORE).exists():
            raise ConfigError(str(out_dir), "", "no tuning store: --check checks a gain set "
                                                "on a study's training rigs (run it first)")
    if (out_dir / TUNE_STORE).exists():           # a resume: the same tuning, or one line
        migrated = _check_resume(open_study(out_dir, controller, create=False), fp,
                                 out_dir / TUNE_STORE, legacy)
    with Store(out_dir) as store, ExitStack() as stack:
        meta = store.meta()
        if meta and meta.get("tune") != fp_hash and not (
                migrated and meta.get("tune") == _fp_hash({**fp, "config_hash": legacy})):
            raise ConfigError(str(store.path), "", "holds another campaign or tuning: use "
                                                   "another --out")
        study = open_study(out_dir, controller, create=True)
        if migrated:                              # the same configuration: the new fingerprint
            study.set_user_attr("settings", fp)
            store.set_meta({"tune": fp_hash, "config_hash": fp["config_hash"]})
        if not meta:
            store.set_meta({"tune": fp_hash, "seed": int(seed), "controller": controller,
                            "config_hash": fp["config_hash"], "created": time.strftime(
                                "%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                            "code_version": code_version()})
        if "settings" not in study.user_attrs:
            if not study.get_trials(deepcopy=False):
                study.enqueue_trial(configured_gains(cfg, controller))
            study.set_user_attr("created", dt.datetime.now(dt.timezone.utc).isoformat(
                timespec="seconds"))
            study.set_user_attr("command", command)
            study.set_user_attr("code_version", code_version())
            study.set_user_attr("settings", fp)            # last: the study is set up
        # every call that ran or continued the study: the provenance names the last one
        calls = list(study.user_attrs.get("calls") or [])
        call = {"command": command, "code_version": code_version(), "trials": int(trials)}
        if check is None and (not calls or calls[-1] != call):
            study.set_user_attr("calls", calls + [call])
        train = training_rigs(cfg, hw_cfg, seed, rigs, out_dir, store)
        engine = _Engine(store, stack, address, cpus, dict(cfg["study"]))
        if check is not None:
            res.check = _check_gain_set(study, st, train, cfg, engine, echo, check, out_dir)
            res.trials = len(completed(study))
            res.runs_ran = engine.ran
            res.interrupted = bool(res.check.get("interrupted"))
            res.signal = res.check.get("signal")
            res.wall_s = time.perf_counter() - t0
            return res
        dists = distributions(controller)
        stop = stack.enter_context(_StopFlag())
        bar = stack.enter_context(_trial_bar(progress, trials, len(completed(study))))
        while not stop.set:
            done = completed(study)
            if len(done) >= trials:
                break
            number, gains = next_trial(study, seed, dists, st.x2_search)
            specs = trial_specs(st, train, gains)
            lspecs = load_specs(st, train, gains, cfg) if st.load_search else []
            xspecs = x2_specs(st, train, gains) if st.x2_search else []
            ev = engine(specs + lspecs + xspecs)
            if ev.interrupted:
                stop.set, stop.signal = True, ev.signal
                break
            value = search_value(ev.ordered(specs), ev.ordered(lspecs), st)
            if st.x2_search:            # before tell: the sampler reads it from the trial
                _set_trial_attr(study, number, X2_ATTR,
                                x2_constraint(ev.ordered(specs), ev.ordered(xspecs), st))
            study.tell(number, value)
            res.ran_trials += 1
            best = min(t.value for t in completed(study))
            _advance(bar, number, value, best)
        res.interrupted, res.signal = stop.set, stop.signal
        res.trials = len(completed(study))
        if not res.interrupted:
            verdicts = check_margins(study, st, train, cfg, engine, echo, stop)
            res.interrupted, res.signal = stop.set, stop.signal
            if not stop.set:            # an interrupted check keeps the verdicts it had
                study.set_user_attr("margins", verdicts)
                study.set_user_attr("margin_settings", {
                    **_jsonable(asdict(st.margins)),
                    "hardware_config_hash": config_hash(hw_cfg.to_dict())})
        res.runs_ran = engine.ran
    rep = write_report(out_dir, command=command)
    res.report = rep
    res.accepted = rep.get("accepted")
    if res.accepted is not None:
        res.yaml_path = out_dir / f"{LAW_FILES[controller]}.yaml"
    res.wall_s = time.perf_counter() - t0
    return res


def _check_gain_set(study: Any, st: TuneSettings, train: Sequence[TrainingRig], cfg: "Config",
                    engine: "_Engine", echo: Callable[[str], None], check: str,
                    out_dir: Path) -> dict[str, Any]:
    """``--check``: every margin of one gain set (a trial's, or the configured one unclipped),
    written to ``DIR/check-<label>.json``."""
    from stewart_hil.study.campaign import _StopFlag

    if check == "configured":
        label, value = "configured", None
        gains = configured_gains(cfg, st.controller, clip=False)
    else:
        hit = [t for t in completed(study) if t.number == int(check)]
        if not hit:
            raise ConfigError("--check", check, f"no completed trial {check} in the study "
                                                f"({len(completed(study))} completed)")
        label, value, gains = f"trial-{check}", hit[0].value, dict(hit[0].params)
    with _StopFlag() as stop:
        entry = candidate_margins(st, train, gains, cfg, engine, echo, stop,
                                  label.replace("-", " "), every_margin=True)
        out = {"check": label, "value": value, **entry,
               "margin_settings": _jsonable(asdict(st.margins))}
        if stop.set:
            out.update(interrupted=True, signal=stop.signal)
    if not stop.set:
        (out_dir / f"check-{label}.json").write_text(json.dumps(out, indent=1, default=str))
    return out


def check_markdown(entry: dict[str, Any]) -> str:
    """The table of a ``--check``: every margin, passed or failed, its worst ratio/cost and its
    first failures."""
    head = entry["check"].replace("-", " ")
    value = "" if entry.get("value") is None else f" (value {entry['value']:.4g})"
    lines = [f"## Margins of {head}{value}", "",
             "| margin | verdict | runs | worst | first failures |", "|---|---|---|---|---|"]
    for name, m in entry["margins"].items():
        verdict = {True: "pass", False: "FAIL", None: "not checked"}[m.get("passed")]
        worst = m.get("worst_cost") if name == LOAD_MARGIN else m.get("worst_ratio")
        worst_s = "" if worst is None else (f"cost {worst:.3g}" if name == LOAD_MARGIN
                                            else f"{worst:.3g}x")
        fails = "; ".join(m.get("failed", [])[:2])
        lines.append(f"| {name} | {verdict} | {m.get('runs', 0)} | {worst_s} | {fails} |")
    if entry.get("skipped"):
        lines += ["", f"Not checked: {entry['skipped']}."]
    lines += ["", f"**{'Accepted' if entry.get('accepted') else 'Not accepted'}**: "
                  f"{'every margin met' if entry.get('accepted') else 'a margin failed'}."]
    return "\n".join(lines) + "\n"


def check_margins(study: Any, st: TuneSettings, train: Sequence[TrainingRig], cfg: "Config",
                  engine: "_Engine", echo: Callable[[str], None] = print,
                  stop: Any = None) -> list[dict[str, Any]]:
    """The margins of the best trials, best first, until one passes (at most ``candidates``,
    every trial when None); runs what the store lacks. One entry per candidate
    (:func:`candidate_margins`) with its trial number and value."""
    out: list[dict[str, Any]] = []
    ranked = ranking(study)
    for t in ranked if st.margins.candidates is None else ranked[:st.margins.candidates]:
        entry = {"trial": t.number, "value": t.value,
                 **candidate_margins(st, train, dict(t.params), cfg, engine, echo, stop,
                                     f"trial {t.number}")}
        out.append(entry)
        if entry["accepted"] or (stop is not None and stop.set):
            break
    return out


def candidate_margins(st: TuneSettings, train: Sequence[TrainingRig], gains: dict[str, float],
                      cfg: "Config", engine: Callable[[Sequence[RunSpec]], Any],
                      echo: Callable[[str], None] = print, stop: Any = None,
                      label: str = "candidate", every_margin: bool = False) -> dict[str, Any]:
    """Every margin of one gain set on the training rigs: ``{"gains", "margins": {name:
    MarginResult as a dict}, "accepted"}`` (+ ``skipped`` when one of its own training runs did
    not complete: then nothing more is run and it is rejected). ``engine(specs)`` runs specs
    (an :class:`Evaluation` back). A stage that fails ends the check, unless ``every_margin``
    (``stewart-hil tune --check``: all margins, in one go)."""
    names = margin_names(st.margins)
    entry: dict[str, Any] = {"gains": dict(gains),
                             "margins": {n: asdict(MarginResult(None)) for n in names},
                             "accepted": False}
    base = trial_specs(st, train, gains)
    ev = engine(base)
    base_rows = ev.ordered(base)
    if ev.interrupted:
        if stop is not None:
            stop.set, stop.signal = True, ev.signal
        return entry
    if len(base_rows) != len(base) or any(not run_complete(r, st.max_cycles)
                                          for r in base_rows):
        entry["skipped"] = "a training run of the gain set itself did not complete"
        return entry
    mspecs = margin_specs(st, train, gains, cfg)
    echo(f"margins of {label}: up to {sum(len(v) for v in mspecs.values())} runs")
    ok = True
    stages = (MARGIN_STAGES[0], MARGIN_STAGES[1] + names[len(MARGINS):])
    if st.load_search and LOAD_MARGIN in names:
        # the load margin's runs are the search's own (in the store): judged in the first
        # stage, before the four margins that cost new runs, a candidate that lost the payload
        # costs nothing more
        stages = (MARGIN_STAGES[0] + (LOAD_MARGIN,), MARGIN_STAGES[1])
    if every_margin:
        stages = (stages[0] + stages[1],)
    for group in stages:            # a stage that fails rejects: the later stages are not run
        ev = engine([s for name in group for s in mspecs[name]])   # a stage's runs at once
        if ev.interrupted:
            if stop is not None:
                stop.set, stop.signal = True, ev.signal
            return entry
        for name in group:
            got = [ev.rows.get(s.key) for s in mspecs[name]]
            m = judge_load_margin(got, st) if name == LOAD_MARGIN else \
                judge_margin(base_rows, got, st)
            entry["margins"][name] = _jsonable(asdict(m))
            ok = ok and m.passed is True
        if not ok:
            break
    entry["accepted"] = ok
    echo(f"  {label}: " + ", ".join(
        f"{n} {'pass' if entry['margins'][n]['passed'] else 'FAIL'}" for n in names
        if entry["margins"][n]["passed"] is not None))
    return entry


def _set_trial_attr(study: Any, number: int, key: str, value: Any) -> None:
    """A user attribute of trial ``number`` (a running trial of this study)."""
    optuna = _optuna()
    frozen = next(t for t in study.get_trials(deepcopy=False) if t.number == number)
    optuna.trial.Trial(study, frozen._trial_id).set_user_attr(key, value)


def next_trial(study: Any, seed: int, dists: dict[str, Any], x2_search: bool = False
               ) -> tuple[int, dict[str, float]]:
    """The trial to evaluate next: a stale ``RUNNING`` one (a killed or interrupted call left
    it; its parameters again), else a new one asked of TPE seeded from (seed, the number of
    trials so far): a resumed study asks what an uninterrupted one would have."""
    optuna = _optuna()
    stale = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,))
    # the sampler in place when the trial is told stores its constraint (x2_search): set it for
    # a stale trial too, which asks nothing of it
    study.sampler = _sampler(seed, len(study.get_trials(deepcopy=False)), x2_search)
    if stale:
        return stale[0].number, dict(stale[0].params)
    trial = study.ask(dists)
    return trial.number, dict(trial.params)


def _trial_bar(enabled: bool, total: int, done: int) -> Any:
    """The campaign's progress bar (rich, with ETA; nothing when disabled) over the trials."""
    from stewart_hil.study.campaign import _progress

    return _progress(enabled, total, min(done, total), "trials")


def _advance(bar: Any, number: int, value: float, best: float) -> None:
    if bar.prog is not None:
        bar.prog.update(bar.task, advance=1,
                        description=f"trials (last #{number} {value:.3g}, best {best:.3g})")


# ------------------------------------------------------------------------------------------------
# The report and the tuned file.


def edge_hits(controller: str, gains: dict[str, float], tol: float = 0.02) -> list[str]:
    """The parameters of ``gains`` within ``tol`` (a fraction of the range, in log space where
    the range is log-uniform) of an edge of their range: a finding (the range may hold the law
    back)."""
    out = []
    for p in SPACES[controller]:
        v = gains.get(p.name)
        if v is None:
            continue
        lo, hi, x = (math.log(p.low), math.log(p.high), math.log(v)) if p.log else \
            (p.low, p.high, v)
        f = (x - lo) / (hi - lo)
        if f <= tol or f >= 1.0 - tol:
            out.append(f"{p.name} = {v:.4g} {p.unit} at the {'low' if f <= tol else 'high'} "
                       f"edge of [{p.low:g}, {p.high:g}]")
    return out


def running_best(values: Sequence[float]) -> list[float]:
    out, b = [], math.inf
    for v in values:
        b = min(b, v)
        out.append(b)
    return out


def flattening(values: Sequence[float]) -> float | None:
    """The improvement of the running minimum over the last third of the trials over its total
    improvement (0: nothing gained late; None: fewer than 3 trials or no improvement at all)."""
    b = running_best(values)
    if len(b) < 3 or not b[0] > b[-1]:
        return None if len(b) < 3 else 0.0
    k = int(math.ceil(2 * len(b) / 3)) - 1
    return float((b[k] - b[-1]) / (b[0] - b[-1]))


def tuned_yaml(controller: str, gains: dict[str, float], provenance: dict[str, Any]) -> str:
    """The includable configuration file of the accepted gains: the law's keys only, with a
    header of provenance."""
    import yaml

    tree: dict[str, Any] = {}
    for p in SPACES[controller]:
        node = tree
        parts = p.key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        v = float(gains[p.name])
        node[parts[-1]] = [v] * 6 if p.legs else v
    head = [f"Tuned {controller} gains (stewart-hil tune, docs/tuning.md). Include with",
            f"  stewart-hil sim --config config/tuned/{LAW_FILES[controller]}.yaml, or",
            f"  include: tuned/{LAW_FILES[controller]}.yaml in a configuration file.",
            "Provenance:"]
    for k, v in provenance.items():
        head.append(f"  {k}: {v}")
    text = "".join(f"# {line}\n" for line in head)
    return text + yaml.safe_dump(tree, sort_keys=False, default_flow_style=None, width=1000)


def write_report(out_dir: Path, command: str = "") -> dict[str, Any]:
    """Read DIR's tuning, write report.json, report.md, curve.png and (if a candidate met every
    margin) ``<law>.yaml``; return the report. Runs nothing."""
    from stewart_hil.runtime.record import _clean

    study = open_study(out_dir, None, create=False)
    fp = study.user_attrs.get("settings")
    if fp is None:
        raise ConfigError(str(Path(out_dir) / TUNE_STORE), "", "holds no tuning settings")
    controller = fp["controller"]
    trials = completed(study)
    values = [float(t.value) for t in trials]
    best = running_best(values)
    margins = study.user_attrs.get("margins") or []
    ms = study.user_attrs.get("margin_settings") or _jsonable(asdict(MarginSettings()))
    accepted = next((m for m in margins if m.get("accepted")), None)
    ranked = ranking(study)
    rep: dict[str, Any] = {
        "controller": controller, "settings": fp,
        "created": study.user_attrs.get("created"), "command": study.user_attrs.get("command"),
        "code_version": study.user_attrs.get("code_version"),
        "calls": study.user_attrs.get("calls") or [],
        "trials": len(trials),
        "curve": [{"trial": t.number, "value": v, "best": b,
                   **({"x2_constraint": t.user_attrs[X2_ATTR]} if X2_ATTR in t.user_attrs
                      else {})}
                  for t, v, b in zip(trials, values, best)],
        "first_value": values[0] if values else None,
        "best": None if not ranked else {"trial": ranked[0].number, "value": ranked[0].value,
                                         "gains": dict(ranked[0].params),
                                         "edge_hits": edge_hits(controller,
                                                                dict(ranked[0].params))},
        "flattening": flattening(values),
        "margins": margins, "margin_settings": ms,
        "accepted": None,
    }
    law = LAW_FILES[controller]
    yaml_path = Path(out_dir) / f"{law}.yaml"
    calls = _calls(rep)
    first, last = calls[0], calls[-1]
    if accepted is not None:
        met = ", ".join(margin_names(ms))
        short = "config/trajectories/, one period, 0.5/0.3 s ramps"
        prov = {
            "controller": controller, "seed": fp["seed"],
            "rigs": f"{fp['rigs']} training rig{'s' if fp['rigs'] != 1 else ''} (draw "
                    f"indices 2^30 + 0..{fp['rigs'] - 1} of seed {fp['seed']}, "
                    f"config/uncertainty.yaml)",
            "trials": f"{len(trials)} (Optuna TPE, multivariate; trial {accepted['trial']} "
                      f"accepted)",
            "motions": "; ".join(f"{m[0]} ({short if m[2] else 'a file'})"
                                 for m in fp["motions"]),
            "cost": f"{accepted['value']:.4g} (p{fp['cost']['percentile']:g} over "
                    f"{fp['rigs'] * len(fp['motions'])} runs of max|e|/bound + "
                    f"{fp['cost']['force_weight']:g} x hf rms / {fp['cost']['force_ref_n']:g} N)",
            "margins met": met,
            "command": last.get("command") or command or "-",
            "date": dt.date.today().isoformat(),
            "code version": last.get("code_version"),
        }
        if first.get("command") and first.get("command") != prov["command"]:
            prov["first command"] = f"{first['command']} (code {first.get('code_version')})"
        text = tuned_yaml(controller, accepted["gains"], prov)
        yaml_path.write_text(text)
        rep["accepted"] = {"trial": accepted["trial"], "value": accepted["value"],
                           "gains": accepted["gains"], "file": yaml_path.name,
                           "edge_hits": edge_hits(controller, accepted["gains"])}
    elif yaml_path.exists():
        yaml_path.unlink()          # a stale file of an earlier state of this study
    (Path(out_dir) / "report.json").write_text(json.dumps(_clean(rep), indent=2) + "\n")
    (Path(out_dir) / "report.md").write_text(markdown(rep))
    if values:
        _curve_png(Path(out_dir) / "curve.png", rep)
    return rep


def _calls(rep: dict[str, Any]) -> list[dict[str, Any]]:
    """Every call that ran or continued the study, first to last (a store written before calls
    were recorded has only its first command, which then leads the list)."""
    calls = list(rep.get("calls") or [])
    first = {"command": rep.get("command"), "code_version": rep.get("code_version")}
    if not calls or calls[0].get("command") != first["command"]:
        calls.insert(0, first)
    return calls


def _candidates_text(n: int | None) -> str:
    return "every trial" if n is None else f"at most {n}"


def markdown(rep: dict[str, Any]) -> str:
    """The tuning report as Markdown."""
    fp = rep["settings"]
    ms = rep["margin_settings"]
    names = margin_names(ms)
    load_text = "" if LOAD_MARGIN not in names else (
        f", and +{float(ms['load_kg']):g} kg of payload in the middle of the window (judged on "
        f"its cost alone: at most {float(ms['load_floor']):g}; the ratio shown is over that)")
    c = rep["controller"]
    lines = [f"# Tuning report: {c}", "",
             f"Seed {fp['seed']}, {fp['rigs']} training rigs x {len(fp['motions'])} motions "
             f"({', '.join(m[0] for m in fp['motions'])}), {rep['trials']} trials; started "
             f"{rep.get('created')}, code {rep.get('code_version')}.",
             *(f"Command: `{k.get('command') or '-'}` (code {k.get('code_version')}"
               + (f", up to {k['trials']} trials)" if k.get("trials") else ")")
               for k in _calls(rep)), "",
             f"Cost of a run: max|error| / bound ({fp['cost']['rotation_deg']:g} deg, "
             f"{fp['cost']['translation_mm']:g} mm) + {fp['cost']['force_weight']:g} x force rms "
             f"above 30 Hz / {fp['cost']['force_ref_n']:g} N; {fp['cost']['fail_cost']:g} for a "
             f"run that did not complete; a trial's value: the p{fp['cost']['percentile']:g} over "
             f"its runs" + (
                 f", + max(0, the worst cost over the whole pose of its runs with "
                 f"+{fp['load_search']['kg']:g} kg mid-window - {fp['load_search']['floor']:g}) "
                 f"(the load change in the search)." if fp.get("load_search") else ".")
             + (f" The gains x2 in the search: every trial also ran its 6 dB runs, and one "
                f"whose x2 run cost more than max({fp['x2_search']['ratio']:g} x its own, "
                f"{fp['x2_search']['floor']:g}) was infeasible to TPE "
                f"({sum(1 for k in rep['curve'] if k.get('x2_constraint', 1.0) <= 0)} of "
                f"{len(rep['curve'])} trials feasible)." if fp.get("x2_search") else ""), ""]
    best = rep.get("best")
    if best:
        first = rep.get("first_value")
        fl = rep.get("flattening")
        lines += ["## The curve", "",
                  f"First trial (the configured gains): {first:.4g}; best: {best['value']:.4g} "
                  f"(trial {best['trial']}). Improvement over the last third of the trials / the "
                  f"total: {'-' if fl is None else f'{fl:.3f}'}.", "",
                  "| trial | value | best so far |", "|---|---|---|"]
        lines += [f"| {p['trial']} | {p['value']:.4g} | {p['best']:.4g} |" for p in rep["curve"]]
        lines += ["", "## The best gains", "", "| gain | value | unit | range |",
                  "|---|---|---|---|"]
        for p in SPACES[c]:
            v = best["gains"].get(p.name)
            lines.append(f"| {p.name} (`{p.key}`) | {v:.5g} | {p.unit} | "
                         f"{p.low:g} .. {p.high:g}{' log' if p.log else ''} |")
        if best["edge_hits"]:
            lines += ["", "**At a range edge** (a finding: the range may hold the law back): "
                      + "; ".join(best["edge_hits"]) + "."]
    lines += ["", "## The margins", "",
              f"Each candidate (best first, {_candidates_text(ms.get('candidates'))}, until "
              f"one passes; a candidate's gains x2 first, the other margins only if it passes) "
              f"on every training run: "
              f"no fault, the end of the motion, and a cost at most {ms['ratio']:g} x the "
              f"unperturbed run's (or below {ms['floor']:g}). The gains x2 (6 dB), one extra "
              f"period of actuation delay, the rotor inertia x1.3 and x0.7, the hardware "
              f"profile (config/{ms['hardware']}){load_text}. Worst cost ratio per margin.", "",
              "| trial | value | " + " | ".join(names) + " | accepted |",
              "|---|---|" + "---|" * len(names) + "---|"]
    for m in rep["margins"]:
        cells = []
        for name in names:
            r = m["margins"].get(name) or {}
            p = r.get("passed")
            mark = "not checked" if p is None else ("pass" if p else "FAIL")
            if r.get("worst_ratio") is not None:
                mark += f" ({r['worst_ratio']:.2g}x)"
            cells.append(mark)
        lines.append(f"| {m['trial']} | {m['value']:.4g} | " + " | ".join(cells)
                     + f" | {'yes' if m.get('accepted') else 'no'} |")
    fails = [(m["trial"], n, f) for m in rep["margins"] for n in names
             for f in (m["margins"].get(n) or {}).get("failed", [])[:3]]
    skipped = [(m["trial"], m["skipped"]) for m in rep["margins"] if m.get("skipped")]
    if fails or skipped:
        lines += ["", "Failures (the first three per margin):", ""]
        lines += [f"- trial {t} {n}: {f}" for t, n, f in fails]
        lines += [f"- trial {t}: {s}" for t, s in skipped]
    acc = rep.get("accepted")
    lines += [""]
    if acc:
        lines += [f"**Accepted**: trial {acc['trial']} (value {acc['value']:.4g}), written to "
                  f"`{acc['file']}`."]
    elif rep["margins"]:
        lines += ["**No candidate met every margin**: no gains file is written."]
    else:
        lines += ["The margins have not been checked yet (the study is not complete)."]
    return "\n".join(lines) + "\n"


def _curve_png(path: Path, rep: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    xs = [p["trial"] for p in rep["curve"]]
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.semilogy(xs, [p["value"] for p in rep["curve"]], ".", color="0.6", label="trial")
    ax.semilogy(xs, [p["best"] for p in rep["curve"]], "-", color="C0", label="best so far")
    ax.set_xlabel("trial")
    ax.set_ylabel("cost (p90 over the training runs)")
    ax.set_title(f"{rep['controller']}: {rep['trials']} trials")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
