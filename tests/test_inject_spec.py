"""Fault specs: the compact grammar, the faults: config section, one-line errors, properties."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from stewart_hil.config import load_config
from stewart_hil.errors import ConfigError
from stewart_hil.inject import FaultPlan, FaultSpec, parse_spec, plan_from_config
from stewart_hil.inject.spec import KIND_PARAMS, KINDS, plan_from_section


def test_the_example_from_the_issue():
    p = parse_spec("drop:rate=0.01,ids=0x181-0x186;delay:ms=3,rate=0.1;busoff:at=1000,cycles=50;"
                   "silent:node=3,at=2000;emcy:node=2,at=1500,code=0x2310")
    drop, delay, busoff, silent, emcy = p.faults
    assert drop == FaultSpec("drop", rate=0.01, ids=((0x181, 0x186),))
    assert delay == FaultSpec("delay", ms=(3.0, 3.0), rate=0.1)
    assert (busoff.at, busoff.until) == (1000, 1050)
    assert silent.nodes == (3,) and silent.at == 2000 and silent.dir == "both"
    assert (emcy.node, emcy.at, emcy.code, emcy.dir) == (2, 1500, 0x2310, "rx")
    assert parse_spec(str(p)) == p


def test_empty_and_none_and_details():
    assert parse_spec("") == parse_spec("none") == parse_spec("  ") == FaultPlan()
    assert not parse_spec("none") and str(FaultPlan()) == "none"
    p = parse_spec(" drop : ids = 0x183|0x181-0x182|0x200 , dir=rx ; ")
    assert p.faults[0].ids == ((0x181, 0x183), (0x200, 0x200)) and p.faults[0].dir == "rx"
    assert parse_spec("delay:ms=1.5-2.5").faults[0].ms == (1.5, 2.5)
    assert parse_spec("delay:syncs=2").faults[0].syncs == 2
    assert parse_spec("drop:t=1.5,dur=0.5").faults[0].t_until == 2.0
    assert parse_spec("silent:node=4|2").faults[0].nodes == (2, 4)
    assert parse_spec("kill_rig:at=7").faults[0].at == 7
    assert parse_spec("emcy:node=1,at=0,frame=0").faults[0].frame is False


BAD_SPECS = [
    ("drpo:rate=0.1", "drpo: unknown fault kind 'drpo' (did you mean drop?)"),
    ("drop:rat=0.1", "drop:rat: unknown key for drop (did you mean rate?)"),
    ("drop:rate=1.5", "drop:rate: out of range: 1.5 must be <= 1"),
    ("drop:rate=high", "drop:rate: expected a number, got a string 'high'"),
    ("drop:rate=nan", "drop:rate: expected a number"),
    ("drop:rate", "drop: fault: expected name=value, got 'rate'"),
    ("drop:", "drop: fault: no parameters after ':'"),
    ("drop:rate=0.1,rate=0.2", "drop:rate: fault: given twice"),
    ("drop:rate=0.1;;dup", "fault 2: empty"),
    ("drop:ids=0x186-0x181", "drop:ids: empty id range 0x186-0x181"),
    ("drop:ids=0x181||0x182", "drop:ids: empty element"),
    ("drop:ids=0x20000000", "drop:ids: out of range: COB-ID"),
    ("drop:at=5,until=5", "drop:until: out of range: 5 must be > at (5)"),
    ("drop:at=5,t=1", "drop:t: at (cycles) and t (seconds) cannot be mixed"),
    ("drop:until=9,cycles=3", "drop:cycles: give until or cycles, not both"),
    ("drop:burst=0", "drop:burst: out of range: 0 must be >= 1"),
    ("drop:at=-1", "drop:at: out of range: -1 must be >= 0"),
    ("drop:at=1.5", "drop:at: expected an integer, got a string '1.5'"),
    ("drop:dir=up", "drop:dir: must be one of tx, rx, both; got 'up'"),
    ("delay:rate=0.1", "delay:ms: delay needs exactly one of ms"),
    ("delay:ms=3,syncs=1", "delay:ms: delay needs exactly one of ms"),
    ("delay:ms=5-1", "delay:ms: empty range 5-1 ms"),
    ("delay:ms=1e-3", "delay:ms: expected milliseconds N or a range LO-HI"),
    ("corrupt:mode=bit,dlc=3", "corrupt:dlc: dlc is only for mode=dlc"),
    ("corrupt:mode=dlc,dlc=9", "corrupt:dlc: out of range: 9 must be <= 8"),
    ("silent:at=3", "silent:node: silent needs node=N"),
    ("silent:node=128", "silent:node: out of range: 128 must be <= 127"),
    ("silent:node=3,ids=0x183", "silent:ids: unknown key for silent"),
    ("busoff:rate=0.5", "busoff:rate: unknown key for busoff"),
    ("emcy:node=2,code=0x2310", "emcy:at: emcy needs at=CYCLE or t=SECONDS"),
    ("emcy:node=2|3,at=1", "emcy:node: emcy takes one node"),
    ("emcy:node=2,at=1,code=0x10000", "emcy:code: out of range"),
    ("emcy:node=2,at=1,dir=both", "emcy:dir: emcy is injected on rx"),
    ("emcy:node=2,at=1,frame=0,hook=0", "emcy:frame: frame=0 and hook=0 together inject nothing"),
    ("emcy:node=2,at=1,frame=maybe", "emcy:frame: expected a boolean"),
    ("kill_rig", "kill_rig:at: kill_rig needs at=CYCLE or t=SECONDS"),
    ("drop:rate=0.1\nx", "a fault string must be one line"),
]


@pytest.mark.parametrize("text,expected", BAD_SPECS, ids=[b[0] for b in BAD_SPECS])
def test_spec_errors_are_one_line(text, expected):
    with pytest.raises(ConfigError) as ei:
        parse_spec(text)
    msg = str(ei.value)
    assert "\n" not in msg and msg.startswith("--faults: ")
    assert expected in msg, msg


def test_error_names_the_fault_in_a_list():
    with pytest.raises(ConfigError) as ei:
        parse_spec("drop:rate=0.1;dup:copies=0")
    assert str(ei.value) == ("--faults: dup:copies: out of range: 0 must be >= 1 "
                             "(fault 2: 'dup:copies=0')")


# -----------------------------------------------------------------------------------------------
# The faults: config section


def _write(tmp_path, text):
    p = tmp_path / "user.yaml"
    p.write_text(text)
    return p


def test_default_config_has_no_faults(cfg):
    plan = plan_from_config(cfg)
    assert plan == FaultPlan() and cfg.source_of("faults.seed") == "config/faults.yaml"


def test_config_section_mixed_strings_and_mappings(tmp_path):
    p = _write(tmp_path, """
faults:
  seed: 42
  inject:
    - "drop:rate=0.01,ids=0x181-0x186;dup:ids=0x281"
    - {kind: delay, ms: [1, 3], rate: 0.1, ids: [0x181, "0x190-0x191"]}
    - {kind: corrupt, mode: dlc, dlc: 3, ids: 0x182, count: 1, at: 800}
    - {kind: emcy, node: 2, at: 1500, code: 0x2310, frame: false}
""")
    plan = plan_from_config(load_config(p))
    assert plan.seed == 42 and [f.kind for f in plan.faults] == ["drop", "dup", "delay",
                                                                  "corrupt", "emcy"]
    assert plan.faults[2].ms == (1.0, 3.0)
    assert plan.faults[2].ids == ((0x181, 0x181), (0x190, 0x191))
    assert plan.faults[4].frame is False
    assert parse_spec(str(plan), seed=42) == plan


def test_config_string_inject_and_set_override():
    cfg = load_config(sets=["faults.inject=busoff:at=10,cycles=5", "faults.seed=3"])
    plan = plan_from_config(cfg)
    assert plan.faults == (FaultSpec("busoff", at=10, until=15),) and plan.seed == 3


BAD_CONFIGS = [
    ("faults:\n  inject:\n    - {kind: drop, rat: 0.1}\n",
     "faults.inject.0.rat: unknown key for drop (did you mean rate?)"),
    ("faults:\n  inject:\n    - {kind: drop, rate: [1]}\n",
     "faults.inject.0.rate: expected a number, got a list"),
    ("faults:\n  inject:\n    - {kind: drop, rate: 2}\n",
     "faults.inject.0.rate: out of range: 2.0 must be <= 1"),
    ("faults:\n  inject:\n    - {kind: drop, burst: true}\n",
     "faults.inject.0.burst: expected an integer, got a boolean True"),
    ("faults:\n  inject:\n    - {rate: 0.1}\n", "faults.inject.0: missing key kind"),
    ("faults:\n  inject:\n    - {kind: 3}\n", "faults.inject.0.kind: expected a string"),
    ("faults:\n  inject:\n    - {kind: dorp}\n",
     "faults.inject.0.kind: unknown fault kind 'dorp' (did you mean drop?)"),
    ("faults:\n  inject:\n    - 17\n",
     "faults.inject.0: expected a fault string or mapping, got an integer"),
    ("faults:\n  inject: {kind: drop}\n", "faults.inject: expected a list of faults"),
    ("faults:\n  inject:\n    - ok\n    - 'drop:rate=3'\n",
     "faults.inject.0.ok: unknown fault kind 'ok'"),
    ("faults:\n  inject:\n    - 'drop:rate=3'\n",
     "faults.inject.0.drop:rate: out of range: 3.0 must be <= 1"),
    ("faults:\n  seed: -1\n", "faults.seed: out of range: -1 must be >= 0"),
    ("faults:\n  sync_id: 0x800\n", "faults.sync_id: out of range: 2048 must be <= 2047"),
    ("faults:\n  seed: one\n", "faults.seed: expected an integer"),      # the loader's check
    ("faults:\n  seeed: 1\n", "faults.seeed: unknown key"),              # the loader's check
    ("faults:\n  log_jsonl: 5\n", "faults.log_jsonl: expected a string"),
]


@pytest.mark.parametrize("text,expected", BAD_CONFIGS, ids=[b[1][:40] for b in BAD_CONFIGS])
def test_config_errors_name_file_and_key(tmp_path, text, expected):
    p = _write(tmp_path, text)
    with pytest.raises(ConfigError) as ei:
        plan_from_config(load_config(p))
    msg = str(ei.value)
    assert "\n" not in msg and msg.startswith(f"{p}: "), msg
    assert expected in msg, msg


def test_section_from_a_plain_mapping():
    with pytest.raises(ConfigError) as ei:
        plan_from_section({"inject": [{"kind": "drop", "n": 1}]}, "campaign.yaml")
    assert str(ei.value).startswith("campaign.yaml: faults.inject.0.n: unknown key for drop")
    with pytest.raises(ConfigError):
        plan_from_section({"extra": 1}, "x")


# -----------------------------------------------------------------------------------------------
# Properties


_VALUE = {
    "at": st.integers(0, 10**6), "until": st.integers(1, 2 * 10**6), "cycles": st.integers(1, 999),
    "t": st.floats(0, 1e4), "t_until": st.floats(0.001, 2e4), "dur": st.floats(0.001, 100),
    "ids": st.lists(st.tuples(st.integers(0, 0x7FF), st.integers(0, 40)).map(
        lambda p: f"0x{p[0]:X}-0x{p[0] + p[1]:X}" if p[1] else p[0]), min_size=1, max_size=4),
    "dir": st.sampled_from(["tx", "rx", "both"]), "rate": st.floats(0, 1),
    "count": st.integers(1, 1000), "seed": st.integers(0, 2**64 - 1),
    "burst": st.integers(1, 100), "syncs": st.integers(1, 50), "copies": st.integers(1, 100),
    "ms": st.one_of(st.floats(0, 60000), st.tuples(st.floats(0, 100), st.floats(100, 60000))
                    .map(list)),
    "mode": st.sampled_from(["bit", "byte", "dlc"]), "n": st.integers(1, 512),
    "dlc": st.integers(0, 8), "node": st.lists(st.integers(1, 127), min_size=1, max_size=3),
    "code": st.integers(0, 0xFFFF), "reg": st.integers(0, 255), "frame": st.booleans(),
    "hook": st.booleans(),
}


@st.composite
def fault_mappings(draw):
    """Mostly valid fault mappings (the generator knows the cross-field rules, so few are
    rejected); the occasional invalid one must still fail in one line."""
    kind = draw(st.sampled_from(KINDS))
    known = KIND_PARAMS[kind]
    window = draw(st.sampled_from(["none", "cycles", "seconds"]))
    if kind in ("emcy", "kill_rig") and window == "none":
        window = "cycles"
    if window == "cycles":
        pool = [n for n in ("at", "until", "cycles") if n in known]
        wnames = ["at"] + draw(st.lists(st.sampled_from(pool[1:] or ["at"]), max_size=1))
    elif window == "seconds":
        pool = [n for n in ("t", "t_until", "dur") if n in known]
        wnames = ["t"] + draw(st.lists(st.sampled_from(pool[1:] or ["t"]), max_size=1))
    else:
        wnames = []
    rest = [n for n in known if n not in ("at", "until", "cycles", "t", "t_until", "dur",
                                          "node", "ms", "syncs", "dlc", "n")]
    names = wnames + (draw(st.lists(st.sampled_from(rest), unique=True, max_size=5)) if rest
                      else [])
    if kind in ("silent", "emcy"):
        names.append("node")
    if kind == "delay":
        names.append(draw(st.sampled_from(["ms", "syncs"])))
    out = {"kind": kind, **{n: draw(_VALUE[n]) for n in dict.fromkeys(names)}}
    if kind == "emcy":
        out["node"] = out["node"][:1]
        out.pop("dir", None)
        if not out.get("frame", True):
            out["hook"] = True
    if "until" in out:
        out["until"] = out["at"] + 1 + out["until"]
    if "t_until" in out:
        out["t_until"] = out["t"] + 0.001 + out["t_until"]
    if kind == "corrupt":
        if out.get("mode") == "dlc":
            out["dlc"] = draw(_VALUE["dlc"])
        elif draw(st.booleans()):
            out["n"] = draw(_VALUE["n"])
    return out


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(st.lists(fault_mappings(), min_size=1, max_size=4))
def test_property_canonical_string_round_trips(items):
    try:
        plan = plan_from_section({"inject": items}, "gen.yaml")
    except ConfigError as exc:
        assert "\n" not in str(exc)
        assume(False)
        return
    text = str(plan)
    assert ";" not in text or len(plan.faults) > 1
    assert parse_spec(text) == plan
    assert parse_spec(";".join(str(f) for f in plan.faults)) == plan


_ALPHABET = st.sampled_from(list("drop:delay,dup;corrupt=busoff|silent-emcy0x123456789.at_"
                                 "rate ids node ms syncs kill_rig\t#\"'"))


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.text(max_size=60), st.text(_ALPHABET, max_size=60)))
def test_property_any_text_parses_or_fails_in_one_line(text):
    try:
        plan = parse_spec(text)
    except ConfigError as exc:
        msg = str(exc)
        assert msg.startswith("--faults: ") and "\n" not in msg and "\r" not in msg
    else:
        assert parse_spec(str(plan)) == plan
