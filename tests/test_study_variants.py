"""Campaign variants: a law with overrides of its own (tuned gains, an ablation, a load change),
defined on the command line or in a file, validated before anything runs, run on the same rigs
and reported under its name; and the store's fingerprint, which leaves out how campaigns run."""

from __future__ import annotations

import json

import pytest

from stewart_hil.cli import main
from stewart_hil.config import load_config
from stewart_hil.errors import ConfigError
from stewart_hil.study.campaign import (campaign_specs, config_differences, prepare_rigs,
                                        ray_session, run_campaign, runs_hash)
from stewart_hil.study.store import Store
from stewart_hil.study.variants import (file_overrides, load_variants, parse_variant, plain,
                                        select, validate)
from study_support import SHORT_SETS, write_motion

GAINS = """\
# tuned gains (a test file)
control:
  pid:
    kp: [700.0, 700.0, 700.0, 700.0, 700.0, 700.0]
    integral_limit_n: 250.0
  friction:
    gamma1: [1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9]
"""


def test_a_file_becomes_exact_overrides_and_loads_as_the_file_does(tmp_path):
    f = tmp_path / "gains.yaml"
    f.write_text(GAINS)
    sets = file_overrides(f)
    assert sets[0].startswith("control.pid.kp=") and len(sets) == 3
    a = load_config(f).to_dict()
    b = load_config(sets=sets).to_dict()
    assert a == b and b["control"]["friction"]["gamma1"][0] == 1e-9
    # an include inside the file is expanded
    (tmp_path / "outer.yaml").write_text("include: gains.yaml\ncontrol:\n  pid:\n"
                                         "    integral_limit_n: 200.0\n")
    outer = file_overrides(tmp_path / "outer.yaml")
    assert load_config(sets=outer)["control"]["pid"]["integral_limit_n"] == 200.0
    assert load_config(sets=outer)["control"]["pid"]["kp"][0] == 700.0


def test_command_line_and_file_variants(tmp_path):
    (tmp_path / "gains.yaml").write_text(GAINS)
    v = parse_variant("PID-tuned=PIDJSC+gains.yaml+control.pid.ki=[1,1,1,1,1,1]", base=tmp_path)
    assert v.controller == "PIDJSC" and v.overrides[-1] == "control.pid.ki=[1,1,1,1,1,1]"
    assert len(v.overrides) == 4 and v.parts == ("gains.yaml", "control.pid.ki=[1,1,1,1,1,1]")
    vf = tmp_path / "variants.yaml"
    vf.write_text("RJTSC-cons:\n  controller: RJTSC\n  set: [control.rjtsc.estimator=conservative]"
                  "\nPID-tuned:\n  controller: PIDJSC\n  include: gains.yaml\n"
                  "  note: the tuned PID\n")
    vs = load_variants(vf)
    assert [x.name for x in vs] == ["RJTSC-cons", "PID-tuned"]
    assert list(vs[1].overrides) == file_overrides(tmp_path / "gains.yaml")
    # every defined variant by default; names pick plain laws and variants in the given order
    assert [x.name for x in select(vs, None)] == ["RJTSC-cons", "PID-tuned"]
    assert [x.name for x in select([], None)] == ["RJTSC", "RJSC", "PIDJSC"]
    assert [x.name for x in select(vs, ["PID-tuned", "RJTSC"])] == ["PID-tuned", "RJTSC"]
    validate(vs, load_config())


@pytest.mark.parametrize("text, where", [
    ("RJTSC=RJTSC+control.rjtsc.robust_term=false", "RJTSC: RJTSC is the plain law"),
    ("a/b=RJTSC", "a/b: a variant's name"),
    ("x=LQR", "x: unknown controller 'LQR'"),
    ("x", "x: expected NAME=LAW"),
    ("x=RJTSC+missing.yaml", "missing.yaml: no such file"),
    ("x=RJTSC++a.b=1", "x: an empty '+' part"),
    ("x=RJTSC+control.rjtsc.kp", "control.rjtsc.kp: no such file"),
])
def test_bad_variants_are_one_line_errors(tmp_path, text, where):
    with pytest.raises(ConfigError) as e:
        parse_variant(text, base=tmp_path)
    assert where in str(e.value) and "\n" not in str(e.value)


def test_bad_variant_settings_and_duplicates_are_refused_before_anything_runs(tmp_path):
    bad = parse_variant("x=RJTSC+control.rjtsc.kpp=[1,1,1,1,1,1]")
    with pytest.raises(ConfigError, match="x: .*control.rjtsc.kpp: unknown key"):
        validate([bad], load_config())
    out_of_range = parse_variant("x=RJTSC+control.rjtsc.eps1=-1")
    with pytest.raises(ConfigError, match="x: .*control.rjtsc.eps1"):
        validate([out_of_range], load_config())
    same = [parse_variant("a=RJTSC+control.rjtsc.eps1=3"),
            parse_variant("b=RJTSC+control.rjtsc.eps1=3")]
    with pytest.raises(ConfigError, match="b: runs exactly what a runs"):
        select(same, None)
    with pytest.raises(ConfigError, match="defined twice"):
        select([same[0], parse_variant("a=RJSC")], None)
    with pytest.raises(ConfigError, match="unknown controller .*defined variant: a"):
        select([same[0]], ["c"])
    vf = tmp_path / "v.yaml"
    vf.write_text("a:\n  controller: RJTSC\n  sett: [x=1]\n")
    with pytest.raises(ConfigError, match=r"v.yaml: a.sett: unknown key"):
        load_variants(vf)


def test_specs_carry_the_variant_and_its_overrides_after_the_campaign_s(tmp_path):
    cfg = load_config(sets=list(SHORT_SETS))
    rigs = prepare_rigs(cfg, tmp_path, 3, 2)
    v = parse_variant("RJTSC-noadapt=RJTSC+control.friction.gamma1=[1e-9,1e-9,1e-9,1e-9,1e-9,"
                      "1e-9]")
    specs = campaign_specs(rigs, ["RJTSC", v], [("roll", "roll", None)], overrides=("a.b=1",))
    assert [(s.rig_index, s.variant or s.controller) for s in specs] == [
        (0, "RJTSC"), (0, "RJTSC-noadapt"), (1, "RJTSC"), (1, "RJTSC-noadapt")]
    assert specs[1].overrides == ("a.b=1",) + v.overrides and specs[0].overrides == ("a.b=1",)
    assert specs[1].identity()["variant"] == "RJTSC-noadapt"
    assert specs[0].identity()["variant"] == "RJTSC" and specs[0].key != specs[1].key
    # the name is a label, not part of what runs
    renamed = campaign_specs(rigs, [parse_variant("other=" + "RJTSC+" + v.overrides[0])],
                             [("roll", "roll", None)], overrides=("a.b=1",))
    assert renamed[0].key == specs[1].key
    assert plain("RJSC").overrides == ()


def test_the_fingerprint_leaves_out_how_campaigns_run_and_names_what_differs(tmp_path):
    a = load_config()
    assert runs_hash(a) == runs_hash(load_config(sets=["study.max_retries=5"]))
    assert runs_hash(a) != runs_hash(load_config(sets=["control.pid.kd=[9,9,9,9,9,9]"]))
    # a study setting is not written into the rig files either (their text keys the runs)
    r1 = prepare_rigs(load_config(sets=["study.max_retries=5"]), tmp_path / "a", 1, 1)
    r2 = prepare_rigs(a, tmp_path / "b", 1, 1)
    assert r1[0][0] == r2[0][0]
    assert config_differences({"a": {"b": 1, "c": 2}}, {"a": {"b": 1, "c": 3, "d": 0}}) == \
        ["a.c", "a.d"]


@pytest.mark.ray
def test_variants_run_on_the_same_rigs_and_the_report_groups_by_them(tmp_path):
    # one local Ray for the four campaigns below (each would otherwise start and stop its own:
    # ray_session joins a session that is up), the command line's included
    with ray_session(cpus=2):
        _variants_on_the_same_rigs(tmp_path)


def _variants_on_the_same_rigs(tmp_path):
    motion = write_motion(tmp_path)
    cfg = load_config(sets=list(SHORT_SETS))
    out = tmp_path / "c"
    cons = parse_variant("RJTSC-cons=RJTSC+control.rjtsc.estimator=conservative")
    noadapt = parse_variant("RJTSC-noadapt=RJTSC+control.friction.gamma1=[1e-9,1e-9,1e-9,"
                            "1e-9,1e-9,1e-9]+control.friction.gamma2=[1e-9,1e-9,1e-9,1e-9,"
                            "1e-9,1e-9]")
    ev, rep = run_campaign(cfg, out, rigs=2, seed=4, controllers=["RJTSC", cons, noadapt],
                           motions=(str(motion),), cpus=2)
    assert ev.ran == 6
    with Store(out) as st:
        rows = st.rows()
        meta = st.meta()
    by = {(r["variant"], r["rig_index"]): r for r in rows}
    assert {r["variant"] for r in rows} == {"RJTSC", "RJTSC-cons", "RJTSC-noadapt"}
    assert {r["controller"] for r in rows} == {"RJTSC"}
    for i in (0, 1):
        # the overrides reached the runs: each variant tracks differently on the same rig
        errs = {by[(v, i)]["max_abs_error"] for v in ("RJTSC", "RJTSC-cons", "RJTSC-noadapt")}
        assert len(errs) == 3
        assert by[("RJTSC-cons", i)]["config_hash"] != by[("RJTSC", i)]["config_hash"]
    assert set(rep["cells"]["shortroll"]) == {"RJTSC", "RJTSC-cons", "RJTSC-noadapt"}
    assert rep["controllers"] == ["RJTSC", "RJTSC-cons", "RJTSC-noadapt"]
    assert rep["paired"]["shortroll"]["max_abs_error"]["RJTSC-cons/RJTSC"]["rigs"] == 2
    assert meta["variants"]["RJTSC-cons"]["overrides"] == ["control.rjtsc.estimator=conservative"]
    md = (out / "report.md").read_text()
    assert "**RJTSC-cons**: RJTSC with `control.rjtsc.estimator=conservative`" in md
    # the same campaign again with one more plain law runs only that law's runs
    ev2, _ = run_campaign(cfg, out, rigs=2, seed=4, controllers=["RJTSC", cons, "PIDJSC"],
                          motions=(str(motion),), cpus=2)
    assert (ev2.ran, ev2.skipped) == (2, 4)
    # a variant name reused with other settings is refused (the store's rows keep their label)
    other = parse_variant("RJTSC-cons=RJTSC+control.rjtsc.eps1=3")
    with pytest.raises(ConfigError, match="RJTSC-cons: .*holds a variant of this name"):
        run_campaign(cfg, out, rigs=2, seed=4, controllers=[other], motions=(str(motion),))
    # and from the command line, a variants file
    vf = tmp_path / "v.yaml"
    vf.write_text("RJTSC-cons:\n  controller: RJTSC\n  set: [control.rjtsc.estimator="
                  "conservative]\n")
    assert main(["campaign", "--rigs", "2", "--seed", "4", "--motions", str(motion), "--out",
                 str(out), "--variants", str(vf), "--controllers", "RJTSC-cons,RJTSC",
                 "--cpus", "2"] + [x for s in SHORT_SETS for x in ("--set", s)]) == 0
    data = json.loads((out / "report.json").read_text())
    assert data["runs"] == 8


def test_the_verdicts_variants_file_loads_and_each_variant_is_a_valid_configuration():
    # docs/results/variants.yaml is the held-out study's record (docs/results.md): every include
    # (config/tuned/<law>.yaml) exists and every variant loads over the defaults
    from pathlib import Path

    from stewart_hil.study.variants import validate

    path = Path(__file__).resolve().parents[1] / "docs" / "results" / "variants.yaml"
    vs = load_variants(path)
    names = {v.name for v in vs}
    assert {"RJTSC-tuned", "RJSC-tuned", "PIDJSC-tuned", "RJTSC-tuned-no-adaptation",
            "RJTSC-tuned-conservative", "RJTSC-tuned-no-nominal", "RJTSC-tuned-no-robust",
            "RJTSC-tuned-load"} <= names
    validate(vs, load_config())
    # each tuned variant carries its own law's tuned gains
    by = {v.name: v for v in vs}
    assert any(o.startswith("control.pid.kp=") for o in by["PIDJSC-tuned"].overrides)
    assert any(o.startswith("control.rjsc.kp=") for o in by["RJSC-tuned"].overrides)
    assert "rig.load_step.at_s=6.0" in by["RJTSC-tuned-load"].overrides


def test_a_late_key_leaves_a_committed_store_keyed_as_it_was(monkeypatch):
    """A key added after stores were committed (campaign.LATE_KEYS) is left out of the
    fingerprint at its leave-out value: the store committed with the verdict keeps its hash;
    a key with a specific leave-out value re-keys a run that sets it otherwise."""
    import json
    from pathlib import Path

    from stewart_hil.study import campaign
    from stewart_hil.study.store import Store

    root = Path(__file__).resolve().parents[1]
    with Store(root / "docs" / "results") as store:
        meta = store.meta()
    # the store was made with the PIDJSC and RJTSC gains shipped before the tuned ones: with
    # every other default as it was, it is the same configuration for every law but those two
    old_pid = ["control.pid.kp=[800, 800, 800, 800, 800, 800]",
               "control.pid.ki=[10, 10, 10, 10, 10, 10]", "control.pid.kd=[10, 10, 10, 10, 10, 10]",
               "control.pid.integral_limit_n=300", "control.pid.velocity_bandwidth_hz=null"]
    a = load_config(root / "config" / "paper" / "rjtsc.yaml", old_pid)   # and RJTSC's of then
    assert "spin_adaptive" in a["run"]
    assert runs_hash(a) == meta["config_hash"]
    assert runs_hash(load_config(root / "config" / "paper" / "rjtsc.yaml",
                                 [*old_pid, "run.spin_adaptive=false"])) == meta["config_hash"]
    assert "spin_adaptive" not in campaign.runs_config(a)["run"]
    # today's defaults (PIDJSC's and RJTSC's tuned gains): nothing stale for RJSC, each law's
    # own keys for RJTSC and PIDJSC
    now = campaign.runs_config(load_config())
    assert campaign.stale_keys(meta["config"], now, [plain("RJSC")]) == []
    assert campaign.stale_keys(meta["config"], now, [plain("PIDJSC")]) == [
        "control.pid.integral_limit_n", "control.pid.kd", "control.pid.ki", "control.pid.kp",
        "control.pid.velocity_bandwidth_hz"]
    assert campaign.stale_keys(meta["config"], now, [plain("RJTSC")]) == [
        f"control.rjtsc.{k}" for k in ("eps1", "gamma1", "gamma2", "kp", "kv",
                                        "layer_gain_fraction", "rho0_n", "rho_e_n_per_m", "s1",
                                        "velocity_bandwidth_hz")]
    # the store's "RJTSC" rows are the paper's gains, config/paper/rjtsc.yaml: that file gives
    # RJTSC exactly the configuration they were made with, and its variant is not stale
    paper = campaign.runs_config(load_config(root / "config" / "paper" / "rjtsc.yaml"))
    assert paper["control"]["rjtsc"] == meta["config"]["control"]["rjtsc"]
    by = {v.name: v for v in load_variants(root / "docs" / "results" / "variants.yaml")}
    assert campaign.stale_keys(meta["config"], now, [by["RJTSC-paper"], by["RJSC-tuned"]]) == []
    assert campaign.stale_keys(meta["config"], now, [by["RJTSC-load"]])    # the default now
    # a variant that sets a changed key itself does not read its default
    v = parse_variant("P=PIDJSC+control.pid.kp=[1, 1, 1, 1, 1, 1]+control.pid.ki=[1, 1, 1, 1, "
                      "1, 1]+control.pid.kd=[1, 1, 1, 1, 1, 1]+control.pid.integral_limit_n=1")
    assert campaign.stale_keys(meta["config"], now, [v]) == ["control.pid.velocity_bandwidth_hz"]
    # ... nor one that sets the shared key a law's own key replaces (set beyond the defaults,
    # it wins over the own key's default: settings.law_value)
    w = parse_variant(v.name + "=PIDJSC+" + "+".join(v.overrides)
                      + "+control.velocity_filter.bandwidth_hz=150")
    assert campaign.stale_keys(meta["config"], now, [w]) == []
    assert campaign.stale_keys(meta["config"], now, [v, w]) == [
        "control.pid.velocity_bandwidth_hz"]
    # a shared key is stale for every law
    shared = campaign.runs_config(load_config(sets=["control.friction.sign_band_mps=0.001"]))
    assert "control.friction.sign_band_mps" in campaign.stale_keys(meta["config"], shared,
                                                                   [plain("RJTSC")])
    # a feature key left out only at its "as before" value
    tree = json.loads(json.dumps(a.to_dict()))
    shipped = tree["control"]["pid"]["kd"]
    monkeypatch.setitem(campaign.LATE_KEYS, "control.pid.kd", shipped)
    assert "kd" not in campaign.without_late_keys(tree)["control"]["pid"]
    assert "ki" in campaign.without_late_keys(tree)["control"]["pid"]
    tree["control"]["pid"]["kd"] = [9.0] * 6
    assert campaign.without_late_keys(tree)["control"]["pid"]["kd"] == [9.0] * 6
    assert tree["control"]["pid"]["kd"] == [9.0] * 6           # the input is not changed
