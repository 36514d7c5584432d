"""``stewart-hil tune`` without Ray: the training rigs never are held-out rigs, the search spaces
hold the configured gains and make valid configurations, the margins' perturbations, the cost,
the margin verdict, the sampler's determinism across a resume (Optuna alone, a synthetic
objective), the report's figures, the tuned file, and every bad input as one line, exit 2."""

from __future__ import annotations

import json
import math
import sqlite3

import pytest

from stewart_hil.cli import main
from stewart_hil.config import load_config
from stewart_hil.errors import ConfigError
from stewart_hil.study import tune
from stewart_hil.study.uncertainty import draw

pytest.importorskip("optuna")


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def _key(values: dict) -> str:
    return json.dumps(values, sort_keys=True)


def test_training_and_heldout_draws_never_share_a_rig(cfg):
    """Training rigs of tuning seed A and held-out rigs of campaign seed B (rig indices 0..N-1
    of B, as stewart-hil campaign draws them) share no rig: for different seeds, and for the
    same seed too (the training rigs are draw indices 2^30 + i)."""
    train_seeds, heldout_seeds = (0, 1, 2026), (0, 1, 2, 2026, 2027)
    train = {(a, i): _key(draw(cfg, a, tune.training_index(i)))
             for a in train_seeds for i in range(6)}
    held = {(b, j): _key(draw(cfg, b, j)) for b in heldout_seeds for j in range(25)}
    assert len(set(train.values())) == len(train)          # distinct among themselves too
    assert not set(train.values()) & set(held.values())
    # not even one drawn quantity in common (the noise seed, the payload mass)
    for name in ("rig.seed", "rig.mass_kg"):
        t = {json.loads(v)[name] for v in train.values()}
        h = {json.loads(v)[name] for v in held.values()}
        assert not t & h, name
    # the training rigs are the tuning seed's own draws
    hw = tune.hardware_config(None, [])
    rigs = tune.training_rigs(cfg, hw, 2026, 2)
    for r in rigs:
        values = draw(cfg, 2026, tune.training_index(r.index))
        assert r.rotor_inertia_factor == values["rig.rotor_inertia_factor"]
        assert f"mass_kg: {values['rig.mass_kg']!r}" in r.text
        assert "period_s: 0.002" in r.hw_text and "period_s" not in r.text


@pytest.mark.parametrize("law", tune.CONTROLLERS)
def test_each_space_holds_the_configured_gains_and_makes_valid_configurations(cfg, law):
    space = tune.SPACES[law]
    names = [p.name for p in space]
    assert len(set(names)) == len(names)
    start = tune.configured_gains(cfg, law)
    for p in space:
        v = tune.configured(cfg, p.key, tune.SECTIONS[law])
        v = v[0] if isinstance(v, list) else v
        assert p.low < v < p.high, f"{law} {p.name}: the configured {v} is outside the range"
        assert start[p.name] == v
    # every corner of the space, and its gains x2, is a configuration the loader accepts
    for corner in ("low", "high"):
        g = {p.name: getattr(p, corner) for p in space}
        for gains in (g, tune.doubled_gains(law, g)):
            c = load_config(sets=list(tune.gain_sets(law, gains)))
            for p in space:
                v = tune._get(c, p.key)
                assert (v == [gains[p.name]] * 6) if p.legs else (v == gains[p.name])


def test_the_gains_x2_margin_per_law():
    pid = {"kp": 800.0, "ki": 10.0, "kd": 10.0, "integral_limit_n": 300.0, "bandwidth_hz": 150.0}
    assert tune.doubled_gains("PIDJSC", pid) == {**pid, "kp": 1600.0, "ki": 20.0, "kd": 20.0}
    rob = tune.configured_gains(load_config(), "RJTSC")
    d = tune.doubled_gains("RJTSC", rob)
    assert d == {**rob, "kp": 2 * rob["kp"], "kv": 2 * rob["kv"], "eps1": rob["eps1"] / 2,
                 "layer_gain_fraction": 2 * rob["layer_gain_fraction"]}


def test_the_delay_margin_delays_the_torque_rpdos(cfg):
    assert tune.delay_fault(cfg) == "delay:syncs=1,ids=0x201-0x206,dir=tx"
    hw = tune.hardware_config(None, [])
    assert tune.delay_fault(hw) == "delay:syncs=1,ids=0x201-0x206,dir=tx"
    assert load_config(sets=[f"faults.inject={tune.delay_fault(cfg)}"])


def test_the_tuning_motions_are_the_papers_six_shortened(cfg):
    import yaml

    motions = tune.tuning_motions(cfg)
    assert [m.label for m in motions] == list(tune.MOTIONS)
    for m in motions:
        t = yaml.safe_load(m.text)["trajectory"]
        paper = yaml.safe_load((cfg.root / "trajectories" / f"{m.label}.yaml").read_text())
        assert t["sines"] == paper["trajectory"]["sines"]
        assert {k: t[k] for k in tune.TUNE_TIMING} == tune.TUNE_TIMING


def _row(err=0.05, unit="deg", hf=10.0, status="ok", stop="end of motion", fault=0):
    return {"status": status, "stop_reason": stop, "fault": fault, "max_abs_error": err,
            "unit": unit, "fq_force_hf_rms_n": hf, "rig_index": 0, "motion": "roll",
            "reason": stop}


def test_the_cost_of_a_run_and_of_a_trial():
    c = tune.CostSettings()
    assert tune.run_cost(_row(0.05, "deg", 10.0)) == pytest.approx(0.05 / 0.1 + 10.0 / 50.0)
    assert tune.run_cost(_row(0.7, "mm", 50.0)) == pytest.approx(2.0)
    assert tune.run_cost(_row(0.7, "mm", None)) == pytest.approx(1.0)
    # a run that finished, however badly, costs no more than a fault
    assert tune.run_cost(_row(0.7, "mm", 1000.0)) == c.fail_cost
    for bad in (_row(status="fault", fault=1), _row(status="error"), _row(err=None),
                _row(stop="cycle limit (500 cycles)"), _row(err=math.nan)):
        assert tune.run_cost(bad) == c.fail_cost
    # a test's cycle limit counts as complete only when it set one
    assert tune.run_cost(_row(stop="cycle limit (500 cycles)"), c, 500) < 1.0
    costs = [float(i) for i in range(11)]
    assert tune.trial_value(costs) == pytest.approx(9.0)


def test_the_margin_verdict():
    st = tune.TuneSettings("PIDJSC", 0, 1, ())
    base = [_row(0.05, "deg", 10.0), _row(0.3, "mm", 5.0)]          # costs 0.7 and 0.529
    ok = tune.judge_margin(base, [_row(0.1, "deg", 20.0), _row(0.5, "mm", 30.0)], st)
    assert ok.passed is True and ok.failed == [] and ok.runs == 2
    assert ok.worst_ratio == pytest.approx((0.5 / 0.7 + 0.6) / (0.3 / 0.7 + 0.1))
    # more than 3 x its own cost and above the floor: a failure
    worse = tune.judge_margin(base, [_row(0.05, "deg", 10.0), _row(1.0, "mm", 60.0)], st)
    assert worse.passed is False and "cost" in worse.failed[0]
    # a fault is a failure whatever the cost
    faulted = tune.judge_margin(base, [_row(status="fault", fault=1, stop="safe stop: x"),
                                       base[1]], st)
    assert faulted.passed is False and "safe stop" in faulted.failed[0]
    # 3 x a tiny cost is allowed up to the floor (the paper's bound)
    tiny = [_row(0.005, "deg", 0.5)]
    assert tune.judge_margin(tiny, [_row(0.08, "deg", 0.5)], st).passed is True
    assert tune.judge_margin(base, [None, base[1]], st).passed is None


def test_the_x2_constraint_is_the_margin_verdict_as_a_number():
    """--x2-in-search: the constraint is <= 0 exactly when the gains x2 margin passes (the
    same rows as test_the_margin_verdict), fail_cost when a run did not complete, and the
    fingerprint of a study without it is what it was."""
    st = tune.TuneSettings("PIDJSC", 0, 1, ())
    base = [_row(0.05, "deg", 10.0), _row(0.3, "mm", 5.0)]          # costs 0.7 and 0.529
    cases = [[_row(0.1, "deg", 20.0), _row(0.5, "mm", 30.0)],        # passes
             [_row(0.05, "deg", 10.0), _row(1.0, "mm", 60.0)],       # 2.63 > 3 x 0.529
             [_row(status="fault", fault=1, stop="safe stop: x"), base[1]]]
    for rows in cases:
        c = tune.x2_constraint(base, rows, st)
        assert (c <= 0) is tune.judge_margin(base, rows, st).passed, rows
    # the largest excess over max(3 x its own cost, 1): 1.4 - 2.1 on roll, 1.314 - 1.586 here
    assert tune.x2_constraint(base, cases[0], st) == pytest.approx(
        max(1.4 - 2.1, 0.5 / 0.7 + 0.6 - 3 * (0.3 / 0.7 + 0.1)))
    assert tune.x2_constraint(base, cases[1], st) == pytest.approx(1.0 / 0.7 + 1.2 - 3 * (
        0.3 / 0.7 + 0.1))
    assert tune.x2_constraint(base, cases[2], st) == st.cost.fail_cost
    # the trial's own run did not complete: infeasible (the walk would skip the candidate)
    assert tune.x2_constraint([base[0], _row(stop="safe stop: y")], cases[0], st) == \
        st.cost.fail_cost
    tiny = [_row(0.005, "deg", 0.5)]                    # 3 x a tiny cost: up to the floor
    assert tune.x2_constraint(tiny, [_row(0.08, "deg", 0.5)], st) == pytest.approx(
        0.8 + 0.01 - 1.0)
    off = tune.TuneSettings("PIDJSC", 0, 1, ()).fingerprint("h")
    on = tune.TuneSettings("PIDJSC", 0, 1, (), x2_search=True).fingerprint("h")
    assert "x2_search" not in off and on == {**off, "x2_search": {"ratio": 3.0, "floor": 1.0}}


def test_the_constrained_search_learns_the_feasible_region():
    """TPE with the x2 constraint (Optuna alone, a synthetic problem whose cheapest trials are
    infeasible: value x + y / 10, feasible for x >= 0.6): after the random startup trials it
    proposes mostly feasible trials; without the constraint almost none."""
    optuna = tune._optuna()

    def feasible_after_startup(constrained: bool, seed: int) -> int:
        study = optuna.create_study(direction="minimize")
        dists = {k: optuna.distributions.FloatDistribution(0.0, 1.0) for k in ("x", "y")}
        n = 0
        for i in range(tune.STARTUP_TRIALS + 14):
            number, p = tune.next_trial(study, seed, dists, constrained)
            tune._set_trial_attr(study, number, tune.X2_ATTR, 0.6 - p["x"])
            study.tell(number, p["x"] + 0.1 * p["y"])
            n += i >= tune.STARTUP_TRIALS and p["x"] >= 0.6
        return n

    for seed in (0, 1):
        assert feasible_after_startup(True, seed) >= 8
        assert feasible_after_startup(False, seed) <= 3
    # a trial a kill left running, told by a new process (its default sampler in place): its
    # constraint is stored all the same
    study = optuna.create_study(direction="minimize")
    dists = {"x": optuna.distributions.FloatDistribution(0.0, 1.0)}
    number, p = tune.next_trial(study, 0, dists, True)
    study.sampler = optuna.samplers.RandomSampler()
    assert tune.next_trial(study, 0, dists, True) == (number, p)
    tune._set_trial_attr(study, number, tune.X2_ATTR, 0.25)
    study.tell(number, 1.0)
    assert tuple(study.trials[0].system_attrs["constraints"]) == (0.25,)


def _objective(p: dict) -> float:
    return sum((math.log(v) - math.log(3.0)) ** 2 for v in p.values())


def test_the_sampler_asks_the_same_after_a_resume_and_a_kill(tmp_path):
    """A study run in one go and the same study stopped, reopened (a new process's view) and
    continued, with a trial left RUNNING by a kill in between, ask the very same trials."""
    dists = tune.distributions("PIDJSC")

    def run(d, n, study=None):
        study = study or tune.open_study(d, "PIDJSC", create=True)
        while len(tune.completed(study)) < n:
            number, p = tune.next_trial(study, 7, dists)
            study.tell(number, _objective(p))
        return study

    a = run(tmp_path / "a", 14)
    b = run(tmp_path / "b", 6)
    killed, params = tune.next_trial(b, 7, dists)              # asked, never told
    b = tune.open_study(tmp_path / "b", "PIDJSC", create=False)
    assert tune.next_trial(b, 7, dists) == (killed, params)    # the stale trial again
    b = run(tmp_path / "b", 14, b)
    pa = [t.params for t in tune.completed(a)]
    pb = [t.params for t in tune.completed(b)]
    assert len(pa) == 14 and pa == pb
    assert len({json.dumps(p, sort_keys=True) for p in pa}) == 14


def test_the_curve_figures():
    assert tune.running_best([3, 2, 4, 1, 1, 1]) == [3, 2, 2, 1, 1, 1]
    assert tune.flattening([3, 2, 4, 1, 1, 1]) == 0.0        # nothing gained in the last third
    assert tune.flattening([4, 4, 4, 4, 4, 1]) == 1.0        # everything gained at the end
    assert tune.flattening([5, 3, 3, 2, 2, 1]) == pytest.approx(0.25)
    assert tune.flattening([1, 1]) is None
    hits = tune.edge_hits("PIDJSC", {"kp": 10.0, "ki": 1.0, "kd": 99.0})
    assert len(hits) == 2 and hits[0].startswith("kp") and "low" in hits[0] \
        and hits[1].startswith("kd") and "high" in hits[1]


def test_the_tuned_file_holds_the_laws_keys_only_and_loads(tmp_path, cfg):
    gains = {p.name: (p.low * p.high) ** 0.5 for p in tune.SPACES["RJTSC"]}
    text = tune.tuned_yaml("RJTSC", gains, {"seed": 3, "rigs": 2})
    assert text.startswith("# Tuned RJTSC gains") and "#   seed: 3\n" in text
    f = tmp_path / "rjtsc.yaml"
    f.write_text(text)
    c = load_config(f)
    for p in tune.SPACES["RJTSC"]:
        v = tune._get(c, p.key)
        assert v == ([gains[p.name]] * 6 if p.legs else gains[p.name])
    import yaml

    tree = yaml.safe_load(text)
    assert set(tree) == {"control"}
    assert set(tree["control"]) == {"rjtsc", "friction", "velocity_filter"}
    assert set(tree["control"]["friction"]) == {"gamma1", "gamma2"}
    # everything else stays the default
    assert c["control"]["rjsc"] == cfg["control"]["rjsc"]


BAD = [
    (["tune", "--controller", "LQR", "--rigs", "1", "--trials", "1", "--out", "{d}"],
     "--controller: LQR"),
    (["tune", "--rigs", "1", "--trials", "1", "--out", "{d}"], "--controller"),
    (["tune", "--controller", "RJTSC", "--trials", "1", "--out", "{d}"], "--rigs"),
    (["tune", "--controller", "RJTSC", "--rigs", "1", "--trials", "0", "--out", "{d}"],
     "--trials: 0"),
    (["tune", "--controller", "RJTSC", "--rigs", "1", "--trials", "1"], "--out"),
    (["tune", "--controller", "RJTSC", "--rigs", "1", "--trials", "1", "--seed", "-1",
      "--out", "{d}"], "--seed: -1"),
    (["tune", "--controller", "RJTSC", "--rigs", "1", "--trials", "1", "--cpus", "0",
      "--out", "{d}"], "--cpus: 0"),
    (["tune", "--controller", "RJTSC", "--rigs", "1", "--trials", "1", "--cpus", "2",
      "--address", "auto", "--out", "{d}"], "--cpus: 2"),
    (["tune", "--controller", "RJTSC", "--rigs", "1", "--trials", "1", "--candidates", "0",
      "--out", "{d}"], "--candidates: 0"),
    (["tune", "--controller", "RJTSC", "--rigs", "1", "--trials", "1", "--motions",
      "rol", "--out", "{d}"], "--motions: rol"),
    (["tune", "--controller", "RJTSC", "--rigs", "1", "--trials", "1", "--set",
      "control.rjtsc.kq=1", "--out", "{d}"], "control.rjtsc.kq"),
    (["tune", "--controller", "RJTSC", "--rigs", "1", "--trials", "1", "--set",
      "control.rjtsc.velocity_bandwidth_hz=100", "--out", "{d}"],
     "control.rjtsc.velocity_bandwidth_hz: is set, so the shared"),
    (["tune", "--controller", "RJSC", "--rigs", "1", "--trials", "1", "--set",
      "control.rjsc.gamma1=[1, 1, 1, 1, 1, 1]", "--out", "{d}"],
     "control.rjsc.gamma1: is set, so the shared control.friction.gamma1"),
    (["tune", "--controller", "RJTSC", "--rigs", "1", "--check", "0", "--out", "{d}"],
     "no tuning store: --check"),
    (["tune", "--controller", "RJTSC", "--rigs", "1", "--check", "best", "--out", "{d}"],
     "--check: best: expected a trial's number or 'configured'"),
    (["tune", "report"], "DIR"),
    (["tune", "report", "{d}"], "no tuning store"),
]


@pytest.mark.parametrize("argv,names", BAD, ids=[" ".join(b[0][1:4]) for b in BAD])
def test_a_bad_input_is_one_line_and_exit_2_before_anything_runs(tmp_path, capsys, argv,
                                                                 names):
    d = tmp_path / "out"
    code = main([a.replace("{d}", str(d)) for a in argv])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and err.startswith("stewart-hil tune: "), err
    assert names.replace("{d}", str(d)) in err
    assert not d.exists()                      # nothing was created


def test_a_tunings_fingerprint_reads_its_own_law_and_an_older_one_is_migrated(tmp_path):
    """A tuning's fingerprint leaves out the other laws' own sections (a change of PIDJSC's
    defaults leaves an RJTSC study valid); a study made when it held the whole
    configuration's hash continues when that hash matches, and is refused otherwise."""
    from stewart_hil.study.campaign import config_hash, law_config

    a = load_config().to_dict()
    b = load_config(sets=["control.pid.kp=[5, 5, 5, 5, 5, 5]"]).to_dict()
    assert config_hash(law_config(a, "RJTSC")) == config_hash(law_config(b, "RJTSC"))
    assert config_hash(law_config(a, "PIDJSC")) != config_hash(law_config(b, "PIDJSC"))
    assert "pid" not in law_config(a, "RJSC")["control"] and "rjsc" in law_config(a, "RJSC")[
        "control"] and "pid" in a["control"]                   # the input is not changed

    class Study:
        user_attrs: dict = {}

    fp = {"controller": "RJTSC", "config_hash": "new"}
    path = tmp_path / "tune.sqlite"
    Study.user_attrs = {"settings": {**fp, "config_hash": "whole"}}
    assert tune._check_resume(Study, fp, path, "whole") is True
    with pytest.raises(ConfigError, match="holds a tuning with other settings \\(config_hash"):
        tune._check_resume(Study, fp, path, "changed")
    Study.user_attrs = {"settings": fp}
    assert tune._check_resume(Study, fp, path, "whole") is False
    Study.user_attrs = {"settings": {**fp, "seed": 2, "config_hash": "whole"}}
    with pytest.raises(ConfigError, match="other settings"):
        tune._check_resume(Study, fp, path, "whole")


def test_a_store_that_is_not_a_tuning_store_is_one_line(tmp_path, capsys):
    cases = {"garbage": b"not a database at all, not SQLite either",
             "campaign": None}
    for name, content in cases.items():
        d = tmp_path / name
        d.mkdir()
        if content is None:
            with sqlite3.connect(d / "tune.sqlite") as db:
                db.execute("CREATE TABLE runs (run_key TEXT)")
        else:
            (d / "tune.sqlite").write_bytes(content)
        for argv in (["tune", "report", str(d)],
                     ["tune", "--controller", "PIDJSC", "--rigs", "1", "--trials", "1",
                      "--out", str(d)]):
            code = main(argv)
            err = capsys.readouterr().err.strip()
            assert code == 2 and len(err.splitlines()) == 1, err
            assert f"{d / 'tune.sqlite'}: not a tuning store" in err
        assert not (d / "campaign.sqlite").exists()


def test_a_tuning_directory_of_another_law_or_other_settings_is_refused(tmp_path, capsys):
    d = tmp_path / "t"
    study = tune.open_study(d, "RJSC", create=True)
    study.set_user_attr("settings", {"controller": "RJSC"})
    code = main(["tune", "--controller", "PIDJSC", "--rigs", "1", "--trials", "1",
                 "--out", str(d)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "holds a tuning of RJSC, not PIDJSC" in err
    code = main(["tune", "--controller", "RJSC", "--rigs", "1", "--trials", "1",
                 "--out", str(d)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "holds a tuning with other settings" in err
    assert not (d / "campaign.sqlite").exists()
