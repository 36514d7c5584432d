"""The control laws' compiled cycle (stewart_hil/control/_lawc.c) against their numpy form: the
same numbers to the last bit, every cycle, every law and variant, saturation and faults included,
in open loop and in a closed-loop lockstep run."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import assert_same_rows

from stewart_hil.config import load_config
from stewart_hil.control import STATUS_FAULT, STATUS_SATURATED, make_controller
from stewart_hil.control import laws
from stewart_hil.model import Model
from stewart_hil.runtime.loop import RunOptions
from stewart_hil.runtime.sim import simulate
from stewart_hil.trajectory import prepare

pytest.importorskip("stewart_hil.control._lawc", reason="the C extension is not built")

VARIANTS = [
    ("RJTSC", []),
    ("RJTSC", ["control.rjtsc.load_estimate=applied"]),
    ("RJTSC", ["control.rjtsc.nominal_dynamics=false"]),
    ("RJTSC", ["control.rjtsc.robust_term=false"]),
    ("RJTSC", ["control.rjtsc.estimator=conservative"]),
    ("RJTSC", ["control.friction.velocity=measured", "control.friction.sign_band_mps=0"]),
    ("RJTSC", ["control.velocity_filter.kind=difference"]),
    ("RJSC", []),
    ("RJSC", ["control.rjsc.actuator_inertia=false", "control.friction.velocity=measured"]),
    ("PIDJSC", []),
    ("PIDJSC", ["control.velocity_filter.kind=difference", "control.friction.sign_band_mps=0"]),
]


@pytest.fixture(scope="module")
def setup():
    cfg = load_config()
    model = Model.from_config(cfg)
    return model, prepare("roll", cfg, model)


def _trace(name, sets, native, model, tab, n=1500, faults=()):
    """Every recorded array, the command and the status of n cycles; the measured legs follow
    the desired ones with a disturbance that grows past saturation after cycle 800."""
    cfg = load_config(sets=sets)
    c = make_controller(name, cfg, model)
    c.use_native(native)
    assert c.native is native
    c.reset(tab)
    rng = np.random.default_rng(3)
    rows = []
    for k in range(n):
        amp = 6e-2 if k > 800 else 2e-4
        y = tab.y_d[k] + amp * np.sin(0.01 * k + np.arange(6)) + 1e-5 * rng.standard_normal(6)
        if k in faults:
            y[2] = np.nan
        u = c.update(k, y)
        rows.append(np.concatenate([np.ravel(v) for v in c.record().values()]
                                   + [u, [c.status]]))
    return np.array(rows)


@pytest.mark.parametrize("name,sets", VARIANTS, ids=[f"{n}-{'-'.join(s) or 'default'}"
                                                      for n, s in VARIANTS])
def test_compiled_and_numpy_forms_agree_to_the_bit(setup, name, sets):
    model, tab = setup
    a = _trace(name, sets, False, model, tab)
    b = _trace(name, sets, True, model, tab)
    status = a[:, -1].astype(int)
    assert (status & STATUS_SATURATED).any() and not (status & STATUS_FAULT).any()
    assert np.array_equal(a.view(np.int64), b.view(np.int64))


def test_a_non_finite_measurement_latches_the_same_fault(setup):
    model, tab = setup
    a = _trace("RJTSC", [], False, model, tab, n=300, faults=(200,))
    b = _trace("RJTSC", [], True, model, tab, n=300, faults=(200,))
    assert np.array_equal(a.view(np.int64), b.view(np.int64))
    status = a[:, -1].astype(int)
    assert not (status[:200] & STATUS_FAULT).any() and (status[200:] & STATUS_FAULT).all()
    assert not a[200:, -7:-1].any()                     # zero force from the fault on


def test_a_non_finite_result_faults_in_both_forms(setup):
    model, tab = setup
    out = []
    for native in (False, True):
        c = make_controller("RJTSC", load_config(), model)
        c.use_native(native)
        c.reset(tab)
        c.update(0, tab.y_d[0])
        c.est.fv[3] = np.inf                      # an estimate gone bad: u is not finite
        with np.errstate(invalid="ignore"):
            u = c.update(1, tab.y_d[1] + 1e-4)
        out.append((u.copy(), c.status, c.u.copy()))
    for u, status, cu in out:
        assert status & STATUS_FAULT and not u.any() and not cu.any()


def test_a_non_contiguous_measurement_and_table_give_the_same_numbers(setup):
    model, tab = setup
    cfg = load_config()
    ref = make_controller("RJTSC", cfg, model)
    ref.use_native(False)
    ref.reset(tab)
    c = make_controller("RJTSC", cfg, model)
    c.reset(tab)
    assert c.native and c._tab_native
    y2 = np.zeros((6, 2))
    for k in range(50):
        y2[:, 0] = tab.y_d[k] + 1e-4
        assert np.array_equal(ref.update(k, y2[:, 0].copy()), c.update(k, y2[:, 0]))
    # a table whose rows the C code cannot read in place: the numpy form runs it
    import dataclasses
    ftab = dataclasses.replace(tab, M0=np.asfortranarray(tab.M0))
    c.bind(ftab)
    assert not c._tab_native
    ref.bind(ftab)
    for k in range(50, 100):
        y = tab.y_d[k] + 1e-4
        assert np.array_equal(ref.update(k, y), c.update(k, y))


def test_a_closed_loop_lockstep_run_records_the_same_rows(tmp_path, monkeypatch):
    def run(out):
        opts = RunOptions(trajectory="roll", controller="RJTSC", lockstep=True, max_cycles=600,
                          out_dir=out, plots=False, handle_signals=False, text=False)
        res = simulate(load_config(), opts, echo=lambda line: None)
        assert res.exit_code == 0, res.summary.get("stop_reason")
        return res

    compiled = run(tmp_path / "compiled")
    monkeypatch.setattr(laws, "_native_kernel", lambda: None)    # the laws in numpy, FK as is
    numpy_ = run(tmp_path / "numpy")
    assert_same_rows(tmp_path / "compiled", tmp_path / "numpy")
    assert compiled.summary["tracking_errors"] == numpy_.summary["tracking_errors"]
    assert compiled.summary["timing"]["compiled"]["control"] is True      # run.json says which
    assert numpy_.summary["timing"]["compiled"]["control"] is False


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_copied_law_goes_on_as_the_original(setup, how):
    import copy
    import pickle

    model, tab = setup
    c = make_controller("RJTSC", load_config(sets=["control.rjtsc.load_estimate=applied"]),
                        model)
    c.reset(tab)
    for k in range(100):
        c.update(k, tab.y_d[k] + 1e-4 * np.sin(k + np.arange(6)))
    d = copy.deepcopy(c) if how == "deepcopy" else pickle.loads(pickle.dumps(c))
    assert d.native and d.est.fc.base is d._W and d.rho.base is not None
    for k in range(100, 300):
        y = tab.y_d[k] + 1e-4 * np.sin(k + np.arange(6))
        assert np.array_equal(c.update(k, y), d.update(k, y))
        assert np.array_equal(c.est.fc, d.est.fc) and float(c.rho) == float(d.rho)
    assert c.est.fc is not d.est.fc


def test_without_the_build_the_numpy_form_runs(setup, monkeypatch):
    model, tab = setup
    monkeypatch.setenv("STEWART_HIL_NATIVE", "0")
    c = make_controller("PIDJSC", load_config(), model)
    assert not c.native
    with pytest.raises(ImportError, match="STEWART_HIL_NATIVE=0"):
        c.use_native(True)
    c.reset(tab)
    assert np.isfinite(c.update(0, tab.y_d[0])).all()
