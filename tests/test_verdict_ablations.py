"""The verdict's guard (issue 15, docs/results.md "Which term does the work"): on a small
population (two drawn rigs that are neither training nor held-out rigs, two shortened motions),
each term of the tuned RJTSC (config/tuned/rjtsc.yaml) that the verdict credits must show its
effect when it is switched off, so that a change that silently removes one (a term that no longer
reaches the force, an adaptation law that stops adapting, a nominal model that is not evaluated)
fails here. Lockstep runs in this process: the same numbers on a loaded machine.

The thresholds are far inside the effects measured on the held-out rigs (docs/results.md, 100
rigs x the six full motions, paired median ratios per motion): without the nominal dynamics the
error grows 51-118x, without the robust term 9.6-18x, without the adaptation 4.9-9.1x, on 99-100 %
of the rigs. The fast estimator in place of the conservative one is not credited (0.71-1.19).

RJTSC's shipped law (its defaults since 25 Dec 2026: the re-tuned gains) is guarded the same way
for the terms its own held-out ablations credit (docs/results.md, "Which term of the re-tuned
RJTSC does the work", 20 rigs x six motions): the robust term (2.7-4.3x without it, every rig
and motion) and the nominal dynamics on heave (2.26x); its adaptation is credited on yaw, surge
and sway only, motions this small population does not run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stewart_hil.config import load_config
from stewart_hil.study import tune
from stewart_hil.study.campaign import RunSpec, execute
from stewart_hil.study.uncertainty import rig_config_text
from stewart_hil.study.variants import file_overrides

pytestmark = pytest.mark.slow

TUNED = Path(__file__).resolve().parents[1] / "config" / "tuned" / "rjtsc.yaml"
#: a test seed: neither the tuning's training seed 1 (draw indices 2^30 + i) nor the held-out
#: study's 2026
SEED, RIGS, MOTIONS = 11, (0, 1), ("roll", "heave")
_TINY = ["1e-9"] * 6
ABLATIONS = {
    "tuned": (),
    "no-adaptation": (f"control.friction.gamma1=[{', '.join(_TINY)}]",
                      f"control.friction.gamma2=[{', '.join(_TINY)}]"),
    "no-nominal": ("control.rjtsc.nominal_dynamics=false",),
    "no-robust": ("control.rjtsc.robust_term=false",),
}


@pytest.fixture(scope="module")
def errors() -> dict[str, np.ndarray]:
    """max |error| of every (rig, motion), per ablation, in one order."""
    cfg = load_config()
    tuned = tuple(file_overrides(TUNED))
    motions = tune.tuning_motions(cfg, list(MOTIONS))
    out: dict[str, list[float]] = {k: [] for k in ABLATIONS}
    for i in RIGS:
        text = rig_config_text(cfg, SEED, i, f"guard rig {i} of seed {SEED}")
        for m in motions:
            for name, sets in ABLATIONS.items():
                row = execute(RunSpec(rig_index=i, config_text=text, controller="RJTSC",
                                      motion=m.label, motion_source=f"{m.label}.yaml",
                                      motion_text=m.text,
                                      overrides=tune.TUNE_SETS + tuned + sets))
                assert row["status"] == "ok", (name, i, m.label, row.get("reason"))
                out[name].append(float(row["max_abs_error"]))
    return {k: np.asarray(v) for k, v in out.items()}


def test_the_tuned_law_is_within_the_papers_bound_here(errors):
    # roll in deg (0.1), heave in mm (0.7): the shortened motions, every rig
    bound = np.array([0.1, 0.7] * len(RIGS))
    assert np.all(errors["tuned"] < bound)


def test_without_the_nominal_dynamics_the_error_grows_at_least_fivefold(errors):
    assert np.all(errors["no-nominal"] > 5.0 * errors["tuned"])


def test_without_the_adaptation_the_error_grows_at_least_half_again(errors):
    assert np.all(errors["no-adaptation"] > 1.5 * errors["tuned"])


def test_without_the_robust_term_the_error_grows(errors):
    assert np.all(errors["no-robust"] > 1.1 * errors["tuned"])
    assert np.median(errors["no-robust"] / errors["tuned"]) > 1.5


#: the shipped law's guard: its defaults (no tuned file), the terms its ablations credit
SHIPPED_ABLATIONS = {
    "shipped": ((), MOTIONS),
    "no-robust": (("control.rjtsc.robust_term=false",), MOTIONS),
    "no-nominal": (("control.rjtsc.nominal_dynamics=false",), ("heave",)),
}


@pytest.fixture(scope="module")
def shipped_errors() -> dict[str, dict[str, np.ndarray]]:
    """max |error| of the shipped law per ablation and motion, rig by rig."""
    cfg = load_config()
    motions = {m.label: m for m in tune.tuning_motions(cfg, list(MOTIONS))}
    out: dict[str, dict[str, list[float]]] = {k: {} for k in SHIPPED_ABLATIONS}
    for i in RIGS:
        text = rig_config_text(cfg, SEED, i, f"guard rig {i} of seed {SEED}")
        for name, (sets, names) in SHIPPED_ABLATIONS.items():
            for label in names:
                m = motions[label]
                row = execute(RunSpec(rig_index=i, config_text=text, controller="RJTSC",
                                      motion=m.label, motion_source=f"{m.label}.yaml",
                                      motion_text=m.text, overrides=tune.TUNE_SETS + sets))
                assert row["status"] == "ok", (name, i, label, row.get("reason"))
                out[name].setdefault(label, []).append(float(row["max_abs_error"]))
    return {k: {m: np.asarray(v) for m, v in d.items()} for k, d in out.items()}


def test_the_shipped_law_is_within_the_papers_bound_here(shipped_errors):
    assert np.all(shipped_errors["shipped"]["roll"] < 0.1)
    assert np.all(shipped_errors["shipped"]["heave"] < 0.7)


def test_without_the_robust_term_the_shipped_law_errs_at_least_half_again(shipped_errors):
    for m in MOTIONS:
        assert np.all(shipped_errors["no-robust"][m] > 1.5 * shipped_errors["shipped"][m]), m


def test_without_the_nominal_dynamics_the_shipped_law_errs_more_on_heave(shipped_errors):
    assert np.all(shipped_errors["no-nominal"]["heave"] > 1.3 * shipped_errors["shipped"]["heave"])
