"""tools/friction_study.py without the rig: the arrangements move each cylinder's spread and its
identified law together onto the same leg, the nominal runs keep the configured law, the summary
is the mean / worst over the arrangements, and a bad identified file is one line, exit 2."""

import importlib.util
import json
from pathlib import Path

import pytest
import yaml

import stewart_hil.compare

_path = Path(__file__).resolve().parents[1] / "tools" / "friction_study.py"
_spec = importlib.util.spec_from_file_location("friction_study", _path)
fs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fs)

IDENT = yaml.safe_load(fs.DEFAULT_IDENTIFIED.read_text())


def test_arrangements_start_with_the_configured_one_and_are_distinct_permutations():
    a = fs.arrangements(4, seed=3)
    assert a[0] == list(range(6)) and len(a) == 5
    assert all(sorted(p) == list(range(6)) for p in a)
    assert len({tuple(p) for p in a}) == 5
    assert fs.arrangements(4, seed=3) == a and fs.arrangements(4, seed=4) != a


def test_each_cylinders_law_follows_its_spread_and_the_summary(monkeypatch, tmp_path, capsys):
    seen = []

    def fake_compare(cfg, user_file, sets, out, controllers, motions, jobs, progress):
        doc = yaml.safe_load(Path(user_file).read_text())
        spread = cfg["rig"]["friction"]["spread"]
        legs = cfg["cylinder"]["friction"]["legs"]
        seen.append((doc, spread, legs))
        # a fake score: 1 for the identified runs, leg 0's spread for the nominal ones
        err = 1.0 if legs else spread[0]
        return {"results": {"RJTSC": {m: {"max_abs_error": err, "rms_error": err / 2,
                                          "unit": "deg", "fault": False,
                                          "legs": {"rms_error": 2 * err, "max_abs_error": 3 * err}}
                                      for m in motions}}}

    monkeypatch.setattr(stewart_hil.compare, "compare", fake_compare)
    assert fs.main(["--arrangements", "2", "--motions", "roll", "--out", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    spread0 = [1.06, 0.95, 1.03, 0.92, 1.08, 0.97]
    assert len(seen) == 6
    for k, p in enumerate(fs.arrangements(2, 3)):
        (_, s_nom, legs_nom), (_, s_id, legs_id) = seen[2 * k], seen[2 * k + 1]
        assert s_nom == s_id == [spread0[j] for j in p]
        assert legs_nom == []                                   # the configured (nominal) law
        assert [g["coulomb_offset_n"] for g in legs_id] == [
            IDENT["legs"][j]["coulomb_offset_n"] for j in p]
    firsts = [spread0[p[0]] for p in fs.arrangements(2, 3)]
    s = out["summary"]["roll"]
    assert s["nominal"]["max_worst"] == max(firsts)
    assert s["nominal"]["max_mean"] == pytest.approx(sum(firsts) / 3)
    assert s["identified_over_nominal"]["max_worst"] == pytest.approx(1.0 / max(firsts))
    assert s["identified_over_nominal"]["legs_rms_each"] == pytest.approx([1 / f for f in firsts])
    assert (tmp_path / "study.json").exists()


def test_a_file_without_six_legs_is_one_line_exit_2(tmp_path, capsys):
    f = tmp_path / "friction.yaml"
    f.write_text("coulomb_offset_n: 94.0\n")
    assert fs.main(["--identified", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(f) in err and "legs" in err


def test_a_faulted_run_leaves_its_laws_summary_empty_not_wrong():
    def sc(err):
        return {"roll": {"max_abs_error": err, "rms_error": err, "unit": "deg",
                         "fault": err is None, "legs_rms_mm": err, "legs_max_mm": err}}

    rows = [{"arrangement": 0, "nominal": sc(2.0), "identified": sc(1.0)},
            {"arrangement": 1, "nominal": sc(3.0), "identified": sc(None)}]
    s = fs._summary(rows, "roll")
    assert s["nominal"]["max_worst"] == 3.0 and s["nominal"]["max_mean"] == 2.5
    assert s["identified"]["max_mean"] is None
    assert s["identified"]["faulted_arrangements"] == [1]
    assert s["identified_over_nominal"] is None


def test_a_bad_leg_law_is_refused_before_any_run(monkeypatch, tmp_path, capsys):
    bad = dict(IDENT, legs=[dict(g) for g in IDENT["legs"]])
    bad["legs"][3]["viscous_ns_per_m"] = "fast"
    f = tmp_path / "friction.yaml"
    f.write_text(yaml.safe_dump(bad))
    ran = []
    monkeypatch.setattr(stewart_hil.compare, "compare", lambda *a, **k: ran.append(a))
    assert fs.main(["--identified", str(f), "--arrangements", "1", "--out",
                    str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert ran == [] and len(err) == 1
    assert str(f) in err[0] and "viscous_ns_per_m" in err[0]
