"""The config loader: defaults, user file, --set, and a one-line error for each kind of fault."""

import math

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stewart_hil.config import load_config
from stewart_hil.errors import ConfigError


def _write(tmp_path, text, name="user.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _err(**kw):
    with pytest.raises(ConfigError) as ei:
        load_config(**kw)
    msg = str(ei.value)
    assert "\n" not in msg
    return msg


def test_defaults_load(cfg):
    assert cfg.get("platform.mass_kg") == 25.0
    assert cfg.source_of("platform.mass_kg") == "config/platform.yaml"


def test_user_file_and_set_override(tmp_path):
    p = _write(tmp_path, "rig:\n  mass_kg: 30\n")
    cfg = load_config(p, sets=["platform.mass_kg=26.5", "rig.friction.spread=[1,1,1,1,1,1]"])
    assert cfg.get("rig.mass_kg") == 30.0 and isinstance(cfg.get("rig.mass_kg"), float)
    assert cfg.get("platform.mass_kg") == 26.5
    assert cfg.source_of("rig.mass_kg") == str(p)
    assert cfg.source_of("platform.mass_kg") == "--set platform.mass_kg"


def test_unknown_key(tmp_path):
    p = _write(tmp_path, "rig:\n  mas_kg: 30\n")
    msg = _err(user_file=p)
    assert msg.startswith(f"{p}: rig.mas_kg: unknown key") and "rig.mass_kg" in msg


def test_unknown_section(tmp_path):
    msg = _err(user_file=_write(tmp_path, "rigg: {}\n"))
    assert "rigg: unknown section" in msg


def test_wrong_type(tmp_path):
    msg = _err(user_file=_write(tmp_path, "platform:\n  mass_kg: heavy\n"))
    assert "platform.mass_kg: expected a number" in msg


def test_out_of_range():
    msg = _err(sets=["platform.mass_kg=-3"])
    assert msg.startswith("--set platform.mass_kg: platform.mass_kg: out of range")


def test_missing_key(tmp_path):
    msg = _err(user_file=_write(tmp_path, "cylinder:\n  screw_lead_m: null\n"))
    assert "cylinder.screw_lead_m: missing key" in msg


def test_wrong_list_length():
    msg = _err(sets=["platform.inertia_kgm2=[1, 2]"])
    assert "platform.inertia_kgm2: expected 3 elements" in msg


def test_nan_and_inf_refused(tmp_path):
    assert "finite" in _err(user_file=_write(tmp_path, "platform:\n  mass_kg: .nan\n"))
    assert "finite" in _err(user_file=_write(tmp_path, "platform:\n  mass_kg: 1e999\n"))


def test_inconsistent_geometry():
    msg = _err(sets=["platform.geometry.home_leg_m=0.99"])
    assert "platform.geometry.home_leg_m: inconsistent geometry" in msg


def test_bad_yaml_and_hostile_yaml(tmp_path):
    assert "invalid YAML" in _err(user_file=_write(tmp_path, "rig: [1, 2\n"))
    deep = "a: " + "[" * 200 + "]" * 200 + "\n"
    assert "deep" in _err(user_file=_write(tmp_path, deep))
    aliases = "x: &a [1, 2]\ny: *a\n"
    assert "aliases" in _err(user_file=_write(tmp_path, aliases))
    assert "duplicate key" in _err(user_file=_write(tmp_path, "rig: {}\nrig: {}\n"))
    assert "mapping" in _err(user_file=_write(tmp_path, "- 1\n- 2\n"))
    assert "cannot read" in _err(user_file=tmp_path / "nope.yaml")


def test_include(tmp_path):
    inc = _write(tmp_path, "coulomb_offset_n: 90.0\ncoulomb_load_slope: 0.2\n"
                           "viscous_ns_per_m: 150.0\n", "friction.yaml")
    p = _write(tmp_path, f"cylinder:\n  friction:\n    include: {inc.name}\n")
    cfg = load_config(p)
    assert cfg.get("cylinder.friction.coulomb_offset_n") == 90.0
    assert cfg.source_of("cylinder.friction.coulomb_offset_n") == str(inc)
    bad = _write(tmp_path, "coulomb_offset_n: lots\n", "bad.yaml")
    p2 = _write(tmp_path, f"cylinder:\n  friction:\n    include: {bad.name}\n", "u2.yaml")
    assert _err(user_file=p2).startswith(f"{bad}: cylinder.friction.coulomb_offset_n")


def test_set_syntax():
    assert "expected dotted.key=value" in _err(sets=["platform.mass_kg"])
    assert "unknown key" in _err(sets=["platform.nothing.here=1"])


_scalar = st.one_of(st.none(), st.booleans(), st.integers(-10**20, 10**20),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
_tree = st.recursive(_scalar, lambda c: st.one_of(st.lists(c, max_size=4),
                                                   st.dictionaries(st.text(max_size=6), c,
                                                                   max_size=4)), max_leaves=20)
_KEYS = ["platform.mass_kg", "platform.geometry.base_angles_deg", "rig.friction", "can.node_ids",
         "cylinder.motor.peak_torque_nm", "rig.integrator", "run.period_s", "platform"]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(key=st.sampled_from(_KEYS), value=_tree)
def test_any_value_gives_config_or_one_line_error(tmp_path, key, value):
    """Hostile values never crash the loader: either a valid config or one ConfigError line."""
    node = value
    for part in reversed(key.split(".")):
        node = {part: node}
    p = tmp_path / "h.yaml"
    p.write_text(yaml.safe_dump(node))
    try:
        cfg = load_config(p)
    except ConfigError as exc:
        assert "\n" not in str(exc) and str(exc).startswith(str(p))
        return
    # Accepted: then every float is finite and the keys are the defaults' keys.
    v = cfg.get(key)
    if isinstance(v, float):
        assert math.isfinite(v)


def test_config_dir_lookup_order(tmp_path):
    """$STEWART_HIL_CONFIG_DIR, then the package's _config/ (a wheel), then the checkout's config/
    (an editable install): docs/install.md."""
    from stewart_hil.config.loader import _config_dir

    checkout = tmp_path / "checkout"
    package = checkout / "stewart_hil"
    package.mkdir(parents=True)
    (checkout / "config").mkdir()
    assert _config_dir(None, package) == package / "_config"      # not a checkout yet
    (checkout / "pyproject.toml").write_text("")
    assert _config_dir(None, package) == checkout / "config"
    assert _config_dir("", package) == checkout / "config"        # empty: not set
    (package / "_config").mkdir()
    assert _config_dir(None, package) == checkout / "config"      # an empty _config/ is no copy
    (package / "_config" / "can.yaml").write_text("can: {}\n")
    assert _config_dir(None, package) == package / "_config"
    assert _config_dir(str(tmp_path / "mine"), package) == tmp_path / "mine"


def test_a_config_dir_without_defaults_is_one_line_naming_it(tmp_path, monkeypatch):
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setenv("STEWART_HIL_CONFIG_DIR", str(empty))
    assert _err() == (f"{empty}: no default configuration files (*.yaml) found "
                      f"(from STEWART_HIL_CONFIG_DIR)")
    monkeypatch.delenv("STEWART_HIL_CONFIG_DIR")
    assert _err(root=empty) == f"{empty}: no default configuration files (*.yaml) found"
