"""``stewart-hil tune`` end to end on one local Ray (started once for this module), on a tiny
problem: two rigs, three trials of PIDJSC on a very short motion (a cycle limit as a guard),
the margins, the tuned file; the same call again runs nothing; more trials continue the study,
a trial a kill left running first; and the margin check rejects a gain set known to be unstable
at x2 (the PIDJSC shipped before the tuned gains: kd at about 80 % of its sampled-loop limit,
its later margins then not run) and accepts a safe one."""

from __future__ import annotations

import json
from contextlib import ExitStack

import pytest
import yaml

from stewart_hil.config import load_config
from stewart_hil.errors import ConfigError
from stewart_hil.study import tune
from stewart_hil.study.campaign import ray_session
from stewart_hil.study.store import Store

pytest.importorskip("optuna")
pytestmark = pytest.mark.ray

#: one 4 Hz roll period with short ramps: about 500 cycles with the moves and the stop
TINY_MOTION = """\
trajectory:
  description: "a tiny roll for the tuning tests"
  sines:
    - {dof: roll, amplitude: 0.5, frequency_hz: 4.0}
  periods: 1
  ramp_in_s: 0.1
  ramp_out_s: 0.1
  hold_start_s: 0.02
  hold_end_s: 0.02
"""
#: the rig starts at home (no 5 cm move to the start), so a 0.1 s move is enough
CFG_SETS = ["rig.initial_pose=[0, 0, 0, 0, 0, 0]"]
RUN_SETS = ("run.move_to_start_s=0.1", "run.stop_ramp_s=0.1")
MAX_CYCLES = 2000
#: the PIDJSC gains shipped before the tuned ones (tools/tune_pid.py on one rig): kd 10 is at
#: 80 % of the sampled loop's limit, so x2 is beyond it
OLD_PID = {"kp": 800.0, "ki": 10.0, "kd": 10.0, "integral_limit_n": 300.0,
           "bandwidth_hz": 150.0}
PAPER_PID = {"kp": 100.0, "ki": 10.0, "kd": 5.0, "integral_limit_n": 300.0,
             "bandwidth_hz": 150.0}


@pytest.fixture(scope="module")
def local_ray():
    with ray_session(cpus=2) as ray:
        yield ray


@pytest.fixture(scope="module")
def motion(tmp_path_factory):
    p = tmp_path_factory.mktemp("motion") / "tiny.yaml"
    p.write_text(TINY_MOTION)
    return str(p)


@pytest.fixture(scope="module")
def cfg():
    # the study starts from the paper's PID gains (trial 0 is the configured gains), with the
    # shared filter's bandwidth and the integral limit of before the tuned defaults
    return load_config(sets=CFG_SETS + [f"control.pid.{k}=[{v}, {v}, {v}, {v}, {v}, {v}]"
                                        for k, v in (("kp", 100.0), ("ki", 10.0), ("kd", 5.0))]
                       + ["control.pid.integral_limit_n=300",
                          "control.pid.velocity_bandwidth_hz=150"])


def _tune(cfg, out, motion, trials, candidates=3, command="pytest"):
    return tune.run_tune(cfg, out, controller="PIDJSC", rigs=2, trials=trials, seed=4,
                         hw_cfg=tune.hardware_config(None, CFG_SETS), motions=[motion],
                         max_cycles=MAX_CYCLES, sets=RUN_SETS,
                         margins=tune.MarginSettings(candidates=candidates),
                         command=command, echo=lambda line: None)


def test_the_procedure_end_to_end_then_resume_and_continue(local_ray, cfg, motion, tmp_path):
    out = tmp_path / "tune"
    res = _tune(cfg, out, motion, 3)
    assert (res.trials, res.ran_trials, res.interrupted) == (3, 3, False)
    study = tune.open_study(out, "PIDJSC", create=False)
    trials = tune.completed(study)
    assert [t.number for t in trials] == [0, 1, 2]
    assert trials[0].params == PAPER_PID                   # trial 0: the configured gains
    rep = json.loads((out / "report.json").read_text())
    assert [p["trial"] for p in rep["curve"]] == [0, 1, 2]
    assert [p["value"] for p in rep["curve"]] == [t.value for t in trials]
    assert all(b >= a for a, b in zip([p["best"] for p in rep["curve"]][1:],
                                      [p["best"] for p in rep["curve"]]))
    with Store(out) as st:
        rows = st.rows()
    trial_rows = [r for r in rows if r["tune_margin"] == "none"]
    # each trial ran on both training rigs, with its own gains
    assert {r["rig_index"] for r in trial_rows} == {0, 1}
    assert len({r["overrides"] for r in trial_rows}) == len(trial_rows) // 2 >= 3
    for t in trials:
        mine = list(tune.gain_sets("PIDJSC", t.params))
        costs = [tune.run_cost(r, max_cycles=MAX_CYCLES) for r in trial_rows
                 if json.loads(r["overrides"])[len(RUN_SETS):] == mine]
        assert len(costs) == 2 and t.value == pytest.approx(tune.trial_value(costs))
    # the margins: checked best first until one passed, each on both rigs
    checked = rep["margins"]
    assert [m["trial"] for m in checked] == [t.number for t in tune.ranking(study)][:len(checked)]
    assert res.accepted is not None and checked[-1]["accepted"]
    assert all(not m["accepted"] for m in checked[:-1])
    for name in tune.MARGINS:
        assert checked[-1]["margins"][name]["passed"] is True
        assert checked[-1]["margins"][name]["runs"] == 2
        assert {r["tune_margin"] for r in rows} >= {name}
    assert any(r["tune_margin"] == "delay_1_period" and "delay:syncs=1" in r["overrides"]
               for r in rows)
    # the tuned file: the law's keys only, the accepted gains exactly, its provenance
    text = (out / "pidjsc.yaml").read_text()
    tree = yaml.safe_load(text)
    assert set(tree) == {"control"} and set(tree["control"]) == {"pid"}      # its filter too
    loaded = load_config(out / "pidjsc.yaml")
    for p in tune.SPACES["PIDJSC"]:
        v = tune._get(loaded, p.key)
        assert v == ([res.accepted["gains"][p.name]] * 6 if p.legs
                     else res.accepted["gains"][p.name])
    for what in ("seed: 4", "rigs: 2 training rigs", "trials: 3", "motions: tiny (a file)",
                 "cost: ",
                 "margins met: gains_x2, delay_1_period, rotor_inertia_x1.3, "
                 "rotor_inertia_x0.7, hardware_2ms", "command: pytest", "date: ",
                 "code version: "):
        assert f"#   {what}" in text, what
    assert "## The margins" in (out / "report.md").read_text() and (out / "curve.png").stat()

    # the same call again: nothing new runs
    again = _tune(cfg, out, motion, 3)
    assert (again.trials, again.ran_trials, again.runs_ran) == (3, 0, 0)
    assert again.accepted == res.accepted

    # --check of the accepted trial: every margin from the store (the walk ran them all), the
    # walk's verdict, no trial run, and its JSON written; a trial that does not exist: one line
    n = checked[-1]["trial"]
    chk = tune.run_tune(cfg, out, controller="PIDJSC", rigs=2, trials=1, seed=4,
                        hw_cfg=tune.hardware_config(None, CFG_SETS), motions=[motion],
                        max_cycles=MAX_CYCLES, sets=RUN_SETS, margins=tune.MarginSettings(),
                        echo=lambda line: None, check=str(n))
    assert (chk.trials, chk.ran_trials, chk.runs_ran) == (3, 0, 0)
    assert chk.check["accepted"] is True and chk.check["gains"] == checked[-1]["gains"]
    assert chk.check["margins"] == checked[-1]["margins"]
    assert json.loads((out / f"check-trial-{n}.json").read_text())["accepted"] is True
    assert f"## Margins of trial {n}" in tune.check_markdown(chk.check)
    with pytest.raises(ConfigError, match="--check: 9: no completed trial 9"):
        tune.run_tune(cfg, out, controller="PIDJSC", rigs=2, trials=1, seed=4,
                      hw_cfg=tune.hardware_config(None, CFG_SETS), motions=[motion],
                      max_cycles=MAX_CYCLES, sets=RUN_SETS, echo=lambda line: None, check="9")

    # a kill left trial 3 RUNNING (asked, its runs not all done): one more trial is that one,
    # with its parameters; the first three trials stay as they were
    stale_number, stale = tune.next_trial(study, 4, tune.distributions("PIDJSC"))
    more = _tune(cfg, out, motion, 4, command="pytest --trials 4")
    assert (more.trials, more.ran_trials) == (4, 1) and more.runs_ran >= 2
    # the provenance names the call that continued the study, and the one that started it
    text = (out / "pidjsc.yaml").read_text()
    assert "#   trials: 4 " in text and "#   command: pytest --trials 4\n" in text
    assert "#   first command: pytest (code " in text
    assert [c["command"] for c in json.loads((out / "report.json").read_text())["calls"]] == [
        "pytest", "pytest --trials 4"]
    after = tune.completed(tune.open_study(out, "PIDJSC", create=False))
    assert [t.number for t in after] == [0, 1, 2, 3] and stale_number == 3
    assert after[3].params == stale
    assert [(t.params, t.value) for t in after[:3]] == [(t.params, t.value) for t in trials]


def test_the_margin_check_rejects_a_gain_set_unstable_at_x2_and_accepts_a_safe_one(
        local_ray, cfg, motion, tmp_path):
    out = tmp_path / "margins"
    hw = tune.hardware_config(None, CFG_SETS)
    st = tune.TuneSettings("PIDJSC", 4, 1, tune.tuning_motions(cfg, [motion]), sets=RUN_SETS,
                           max_cycles=MAX_CYCLES)
    with Store(out) as store, ExitStack() as stack:
        train = tune.training_rigs(cfg, hw, 4, 1, out, store)
        engine = tune._Engine(store, stack, None, None, dict(cfg["study"]))
        old = tune.candidate_margins(st, train, OLD_PID, cfg, engine, lambda line: None)
        paper = tune.candidate_margins(st, train, PAPER_PID, cfg, engine, lambda line: None)
    assert "skipped" not in old                         # it runs, unperturbed, to the end
    x2 = old["margins"]["gains_x2"]
    assert x2["passed"] is False and x2["runs"] == 1
    assert "safe stop" in x2["failed"][0]               # kd 20: beyond the sampled-loop limit
    assert old["accepted"] is False
    # the gains x2 stage rejects the candidate: the other margins are not run
    assert tune.MARGIN_STAGES[0] == ("gains_x2",)
    assert all(old["margins"][n]["passed"] is None for n in tune.MARGINS[1:])
    assert paper["accepted"] is True
    assert all(paper["margins"][n]["passed"] is True for n in tune.MARGINS)
    # --check's every_margin: the same gain set, every margin judged although x2 fails
    with Store(out) as store, ExitStack() as stack:
        engine = tune._Engine(store, stack, None, None, dict(cfg["study"]))
        every = tune.candidate_margins(st, train, OLD_PID, cfg, engine, lambda line: None,
                                       every_margin=True)
    assert every["margins"]["gains_x2"] == x2 and every["accepted"] is False
    assert all(every["margins"][n]["passed"] is not None and every["margins"][n]["runs"] == 1
               for n in tune.MARGINS)


def test_the_load_in_the_search_adds_its_hinge_and_the_margin_reuses_its_runs(
        local_ray, cfg, motion, tmp_path):
    """--load-in-search: every trial also runs the load margin's runs; its value is its own
    trial value plus max(0, the worst load cost - the floor) (the same rows give the same
    value again), the margin finds those runs in the store, and a study made without it
    refuses to be continued with it (another fingerprint)."""
    out = tmp_path / "load-search"
    margins = tune.MarginSettings(candidates=1, load_kg=300.0, load_floor=0.5)
    res = tune.run_tune(cfg, out, controller="PIDJSC", rigs=1, trials=2, seed=4,
                        hw_cfg=tune.hardware_config(None, CFG_SETS), motions=[motion],
                        max_cycles=MAX_CYCLES, sets=RUN_SETS, margins=margins,
                        command="pytest", load_search=True, echo=lambda line: None)
    assert (res.trials, res.ran_trials) == (2, 2)
    study = tune.open_study(out, "PIDJSC", create=False)
    assert study.user_attrs["settings"]["load_search"] == {"kg": 300.0, "floor": 0.5}
    assert "+300 kg mid-window - 0.5) (the load change in the search)" in \
        (out / "report.md").read_text()
    with Store(out) as st:
        rows = st.rows()
    st_ = tune.TuneSettings("PIDJSC", 4, 1, tune.tuning_motions(cfg, [motion]),
                            sets=RUN_SETS, max_cycles=MAX_CYCLES, margins=margins,
                            load_search=True)
    hinged = 0
    for t in tune.completed(study):
        g = tune.gain_sets("PIDJSC", dict(t.params))
        own = [r for r in rows if r["tune_margin"] == "none" and
               all(x in r["overrides"] for x in g)]
        load = [r for r in rows if r["tune_margin"] == tune.LOAD_MARGIN and
                all(x in r["overrides"] for x in g)]
        assert len(own) == 1 and len(load) == 1
        plain = tune.trial_value([tune.run_cost(own[0], max_cycles=MAX_CYCLES)])
        worst = tune.pose_cost(load[0], max_cycles=MAX_CYCLES)
        assert t.value == pytest.approx(plain + max(0.0, worst - 0.5), rel=1e-12)
        assert t.value == tune.search_value(own, load, st_)
        hinged += worst > 0.5
    assert hinged >= 1                 # +300 kg on the tiny motion costs more than 0.5
    # the margin check ran no second copy of the load runs: one per trial in the store
    assert len([r for r in rows if r["tune_margin"] == tune.LOAD_MARGIN]) == 2
    with pytest.raises(ConfigError, match="holds a tuning with other settings"):
        tune.run_tune(cfg, out, controller="PIDJSC", rigs=1, trials=3, seed=4,
                      hw_cfg=tune.hardware_config(None, CFG_SETS), motions=[motion],
                      max_cycles=MAX_CYCLES, sets=RUN_SETS, margins=margins,
                      command="pytest", echo=lambda line: None)
    with pytest.raises(ConfigError, match="--load-in-search.*needs --load-margin"):
        tune.run_tune(cfg, tmp_path / "x", controller="PIDJSC", rigs=1, trials=1, seed=4,
                      motions=[motion], load_search=True, echo=lambda line: None)


def test_the_x2_in_the_search_is_each_trials_constraint_and_the_margin_reuses_its_runs(
        local_ray, cfg, motion, tmp_path):
    """--x2-in-search: every trial also runs its gains x2 runs; the trial holds their
    constraint (:func:`tune.x2_constraint` of its rows, <= 0 when the margin passes), which
    Optuna stores as the trial's constraint for TPE; its value is the plain one; the walk finds
    the x2 runs in the store and judges them as the constraint did."""
    out = tmp_path / "x2-search"
    res = tune.run_tune(cfg, out, controller="PIDJSC", rigs=1, trials=2, seed=4,
                        hw_cfg=tune.hardware_config(None, CFG_SETS), motions=[motion],
                        max_cycles=MAX_CYCLES, sets=RUN_SETS,
                        margins=tune.MarginSettings(candidates=1), command="pytest",
                        x2_search=True, echo=lambda line: None)
    assert (res.trials, res.ran_trials) == (2, 2)
    study = tune.open_study(out, "PIDJSC", create=False)
    assert study.user_attrs["settings"]["x2_search"] == {"ratio": 3.0, "floor": 1.0}
    assert "The gains x2 in the search" in (out / "report.md").read_text()
    with Store(out) as st:
        rows = st.rows()
    st_ = tune.TuneSettings("PIDJSC", 4, 1, tune.tuning_motions(cfg, [motion]),
                            sets=RUN_SETS, max_cycles=MAX_CYCLES, x2_search=True)
    signs = {}
    for t in tune.completed(study):
        g = tune.gain_sets("PIDJSC", dict(t.params))
        g2 = tune.gain_sets("PIDJSC", tune.doubled_gains("PIDJSC", dict(t.params)))
        own = [r for r in rows if r["tune_margin"] == "none" and
               all(x in r["overrides"] for x in g)]
        x2 = [r for r in rows if r["tune_margin"] == "gains_x2" and
              all(x in r["overrides"] for x in g2)]
        assert len(own) == 1 and len(x2) == 1
        c = t.user_attrs[tune.X2_ATTR]
        assert c == tune.x2_constraint(own, x2, st_)
        assert tuple(t.system_attrs["constraints"]) == (c,)
        assert t.value == tune.search_value(own, [], st_)
        signs[t.number] = c <= 0
    # the walk's candidate: its x2 verdict is the constraint's sign, from the same rows (one x2
    # run per trial in the store, none run again)
    cand = study.user_attrs["margins"][0]
    assert cand["margins"]["gains_x2"]["passed"] is signs[cand["trial"]]
    assert len([r for r in rows if r["tune_margin"] == "gains_x2"]) == 2


def test_the_load_margin_steps_the_payload_mid_window_and_judges_the_cost_alone(
        local_ray, cfg, motion, tmp_path):
    """--load-margin KG: a sixth margin, +KG mid-window on every training run, judged on the
    run's own cost against ``load_floor``; off by default (the five margins only)."""
    from dataclasses import replace

    out = tmp_path / "load"
    hw = tune.hardware_config(None, CFG_SETS)
    base = tune.TuneSettings("PIDJSC", 4, 1, tune.tuning_motions(cfg, [motion]), sets=RUN_SETS,
                             max_cycles=MAX_CYCLES)
    assert tune.margin_names(base.margins) == tune.MARGINS          # off unless asked
    lax = replace(base, margins=tune.MarginSettings(load_kg=300.0, load_floor=1e3))
    strict = replace(base, margins=tune.MarginSettings(load_kg=300.0, load_floor=1e-6))
    with Store(out) as store, ExitStack() as stack:
        train = tune.training_rigs(cfg, hw, 4, 1, out, store)
        engine = tune._Engine(store, stack, None, None, dict(cfg["study"]))
        ok = tune.candidate_margins(lax, train, PAPER_PID, cfg, engine, lambda line: None)
        bad = tune.candidate_margins(strict, train, PAPER_PID, cfg, engine, lambda line: None)
        rows = store.rows()
        # with the load in the search its runs are the trials' own: judged in the first stage
        # with the gains x2, a candidate that loses the payload is rejected before the other
        # four margins are judged (their runs, here in the store already, would be new runs)
        early = tune.candidate_margins(replace(strict, load_search=True), train, PAPER_PID,
                                       cfg, engine, lambda line: None)
    assert early["accepted"] is False and early["margins"][tune.LOAD_MARGIN]["passed"] is False
    assert early["margins"]["gains_x2"]["passed"] is True
    assert all(early["margins"][n]["passed"] is None for n in tune.MARGINS[1:])
    assert tune.margin_names(lax.margins) == tune.MARGINS + (tune.LOAD_MARGIN,)
    assert ok["accepted"] is True and ok["margins"][tune.LOAD_MARGIN]["passed"] is True
    load = bad["margins"][tune.LOAD_MARGIN]
    assert bad["accepted"] is False and load["passed"] is False and load["runs"] == 1
    assert "> 1e-06 with +300 kg (heave " in load["failed"][0], load["failed"]
    dof, err, ratio = tune.worst_dof(
        [r for r in rows if r["tune_margin"] == tune.LOAD_MARGIN][0])
    assert dof == "heave" and ratio == pytest.approx(err / 0.7)
    assert all(bad["margins"][n]["passed"] is True for n in tune.MARGINS)
    # the step came inside the evaluated window: the loaded run tracks worse than its own
    # unperturbed run; it was given at the window's middle (0.1 s move, 0.12 s to the window,
    # half of the 0.25 s period)
    own = [r for r in rows if r["tune_margin"] == "none"]
    stepped = [r for r in rows if r["tune_margin"] == tune.LOAD_MARGIN]
    assert len(own) == 1 and len(stepped) == 1
    assert stepped[0]["e_heave_max"] > 3.0 * own[0]["e_heave_max"]
    assert tune.pose_cost(stepped[0], max_cycles=MAX_CYCLES) > \
        tune.pose_cost(own[0], max_cycles=MAX_CYCLES) >= \
        tune.run_cost(own[0], max_cycles=MAX_CYCLES) - 1e-12
    at = tune.load_step_at_s(base.motions[0], cfg, RUN_SETS)
    assert at == pytest.approx(0.1 + 0.12 + 0.125, abs=0.002)
    assert f"rig.load_step.at_s={at!r}" in stepped[0]["overrides"]
