"""The identification protocol without CAN: loading and checks, windows, the fit and its bounds,
the weight changers, and the runner against a pure-python cylinder (fast, deterministic).

The same protocol over CAN against the emulated rig is in test_identify_rig.py.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from stewart_hil.config import load_config
from stewart_hil.identify import (
    InteractiveWeightChanger,
    ProtocolAborted,
    ProtocolRefused,
    Runner,
    Sample,
    WeightChangeAborted,
    extract_points,
    fit_friction,
    load_plan,
    select_window,
    true_curve_inside,
)
from stewart_hil.identify.analysis import (
    COLUMNS,
    PHASE_ACCEL,
    PHASE_CRUISE,
    PHASE_DECEL,
    IdentificationError,
    Point,
)
from stewart_hil.identify.protocol import Protocol, plan, required_force_n
from stewart_hil.identify.weights import WeightChanger
from stewart_hil.units import Scaling

G = 9.81

# A short protocol for the pure-python runner tests.
SHORT = ["identify.weights_kg=[10, 40]", "identify.velocities_mps=[0.004, 0.02, 0.1]",
         "identify.repeats=[1]", "identify.measure_s=0.8", "identify.min_measure_s=0.4"]


def cfg_with(*sets):
    return load_config(sets=list(sets))


# ---------------------------------------------------------------------------------------------
# protocol loading, planning, checks


def test_default_protocol_plans_and_passes_its_checks():
    pl = load_plan(cfg_with())
    p = pl.protocol
    assert len(p.weights_kg) >= 3 and max(p.weights_kg) - min(p.weights_kg) >= 40.0
    assert p.speeds_mps == tuple(sorted(p.speeds_mps))
    n = len(pl.strokes)
    # every stroke inside the travel, pairs out and back from the low end
    for s in pl.strokes:
        assert p.travel_min_m - 1e-12 <= min(s.start_m, s.end_m)
        assert max(s.start_m, s.end_m) <= p.travel_max_m + 1e-12
        assert s.measure_s >= p.min_measure_s - 1e-9, s.label(n)
    for a, b in zip(pl.strokes[::2], pl.strokes[1::2]):
        assert a.start_m == b.end_m == p.travel_min_m and a.end_m == b.start_m
        assert a.sign == 1 and b.sign == -1 and a.lifting and not b.lifting
        assert a.speed_mps == b.speed_mps and a.weight_kg == b.weight_kg
    # repeats at the lightest weight only (repeats_series: lightest)
    light = [s for s in pl.strokes if s.weight_kg == min(p.weights_kg)]
    heavy = [s for s in pl.strokes if s.weight_kg == max(p.weights_kg)]
    assert len(light) == 2 * sum(p.repeats) and len(heavy) == 2 * len(p.speeds_mps)
    assert pl.duration_s > 0 and pl.cycles == math.ceil(pl.duration_s / p.period_s)


def test_repeats_per_speed_or_single_and_everywhere():
    pl = load_plan(cfg_with("identify.repeats=[2]", "identify.repeats_series=all"))
    per = {}
    for s in pl.strokes:
        per[(s.weight_kg, s.speed_mps)] = per.get((s.weight_kg, s.speed_mps), 0) + 1
    assert set(per.values()) == {4}
    with pytest.raises(Exception, match="identify.repeats: give one repeat count per speed"):
        load_plan(cfg_with("identify.repeats=[1, 2]"))


@pytest.mark.parametrize("sets,pattern", [
    (["identify.travel.max_m=0.96"],
     r"^identify.travel \[0.660, 0.960\] m leaves the cylinder's stroke \[0.650, 0.950\] m"),
    (["identify.velocities_mps=[0.01, 0.3]", "identify.repeats=[1]"],
     r"^stroke 3/\d+ \(10 kg, lift at 0.300 m/s\): exceeds the motor's speed limit 0.250 m/s"),
    (["identify.velocities_mps=[0.01, 0.24]", "identify.repeats=[1]",
      "identify.min_measure_s=1.2"],
     r"^stroke 3/\d+ \(10 kg, lift at 0.240 m/s\): needs 0.\d+ m of travel .* the travel gives "
     r"0.280 m$"),
    (["identify.weights_kg=[10, 200]"],
     r"^stroke \d+/\d+ \(200 kg, lift at 0.005 m/s\): needs up to \d+ N \(\d+ % of the peak "
     r"3468 N; limit 90 %, identify.limits.torque_fraction\)$"),
])
def test_bad_protocols_are_refused_in_one_line_naming_the_stroke(sets, pattern):
    with pytest.raises(ProtocolRefused, match=pattern) as ei:
        load_plan(cfg_with(*sets))
    assert "\n" not in str(ei.value)


def test_torque_check_counts_weight_friction_and_acceleration():
    p = Protocol.from_config(cfg_with())
    pl = plan(p)
    s = next(x for x in pl.strokes if x.lifting and x.weight_kg == 60.0)
    fl = 60.0 * G
    prior = p.prior
    friction = p.friction_margin * (prior["coulomb_offset_n"] + prior["coulomb_slope"] * fl
                                    + prior["viscous_ns_per_m"] * s.speed_mps)
    inertia = (60.0 + p.reflected_mass_kg) * p.accel_mps2
    assert required_force_n(p, s) == pytest.approx(fl + friction + inertia)
    assert p.reflected_mass_kg == pytest.approx(1.6e-5 * (2 * math.pi / 0.005) ** 2)


def test_refused_protocol_moves_nothing(tmp_path, monkeypatch):
    """identify() checks the plan before it opens a bus or starts a rig."""
    import can

    from stewart_hil.identify.session import identify

    opened = []
    monkeypatch.setattr(can, "Bus", lambda *a, **k: opened.append(k))
    with pytest.raises(ProtocolRefused):
        identify(cfg_with("identify.weights_kg=[10, 300]"), tmp_path / "out")
    assert opened == []
    assert not (tmp_path / "out").exists()


def test_cli_refusal_is_one_line_exit_2(tmp_path, capsys):
    from stewart_hil.identify.cli import main

    rc = main(["--out", str(tmp_path / "o"), "--set", "identify.velocities_mps=[0.01, 0.5]",
               "--set", "identify.repeats=[1]"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1
    assert "stroke 3/" in err and "0.500 m/s" in err and "speed limit" in err


def test_plan_only_prints_the_plan(capsys):
    from stewart_hil.identify.cli import main

    assert main(["--plan-only", *sum((["--set", s] for s in SHORT), [])]) == 0
    out = capsys.readouterr().out
    assert "12 strokes" in out and "stroke 12/12 (40 kg, lower at 0.100 m/s)" in out


# ---------------------------------------------------------------------------------------------
# windows


def _rows(t, phase, v_cmd, v, x=None, force=None):
    n = len(t)
    data = np.zeros((n, len(COLUMNS)))
    data[:, COLUMNS.index("t")] = t
    data[:, COLUMNS.index("phase")] = phase
    data[:, COLUMNS.index("v_cmd")] = v_cmd
    data[:, COLUMNS.index("v")] = v
    data[:, COLUMNS.index("x")] = np.cumsum(v) * (t[1] - t[0]) if x is None else x
    data[:, COLUMNS.index("force")] = 0.0 if force is None else force
    return data


def test_window_cuts_ramps_settle_and_a_velocity_dip():
    p = Protocol.from_config(cfg_with())
    dt = p.period_s
    t = np.arange(0, 3.0, dt)
    phase = np.full(t.size, PHASE_CRUISE)
    phase[t < 0.2] = PHASE_ACCEL
    phase[t > 2.8] = PHASE_DECEL
    v_cmd = np.where(phase == PHASE_CRUISE, 0.1, 0.05)
    v = v_cmd.copy()
    v[(t > 1.0) & (t < 1.1)] = 0.05            # a dip (a stick or a reversal)
    i0, i1, why = select_window(_rows(t, phase, v_cmd, v), p)
    assert why == ""
    # the longest run: after the dip (1.1 .. 2.8 s) rather than settle .. dip (0.35 .. 1.0 s)
    smooth = p.window.smooth_s
    assert t[i0] == pytest.approx(1.1 + smooth / 2, abs=smooth)
    assert t[i1 - 1] == pytest.approx(2.8 - smooth / 2, abs=smooth / 2)
    # without the dip: from cruise start + settle to the end of the cruise
    i0, i1, _ = select_window(_rows(t, phase, v_cmd, v_cmd), p)
    assert t[i0] == pytest.approx(0.2 + p.settle_s, abs=2 * dt)
    assert np.all(phase[i0:i1] == PHASE_CRUISE)


def test_window_rejects_a_stroke_that_never_settles():
    p = Protocol.from_config(cfg_with())
    t = np.arange(0, 2.0, p.period_s)
    v = 0.05 + 0.02 * np.sign(np.sin(2 * np.pi * 3 * t))   # stick-slip-like oscillation
    _, _, why = select_window(_rows(t, np.full(t.size, PHASE_CRUISE), np.full(t.size, 0.05), v), p)
    assert "never settled" in why


# ---------------------------------------------------------------------------------------------
# the fit


def _points(p, a, b, fv, speeds, weights, noise=0.0, seed=0, bump=(0.0, 0.004), T=2.0):
    rng = np.random.default_rng(seed)
    pts = []
    k = 0
    for w in weights:
        fl = w * G
        for v0 in speeds:
            for v in (v0, -v0):
                fc = (a + b * fl) * (1 + noise * rng.standard_normal())
                fc *= 1 + bump[0] * math.exp(-(v / bump[1]) ** 2)
                f = math.copysign(fc, v) + fv * v
                pts.append(Point(k, 0, w, fl, v, v, f, f + fl, 0.0, 0.0, 0.0, T, 100, True))
                k += 1
    return pts


SPEEDS = (0.005, 0.01, 0.02, 0.05, 0.1, 0.2)
WEIGHTS = (10, 20, 40, 60)


@pytest.mark.parametrize("truth", [(94.0, 0.204, 142.8), (60.0, 0.35, 90.0), (150.0, 0.05, 300.0)])
def test_fit_recovers_an_exact_law(truth):
    p = Protocol.from_config(cfg_with())
    fit = fit_friction(_points(p, *truth, SPEEDS, WEIGHTS), p)
    got = (fit.coulomb_offset_n, fit.coulomb_load_slope, fit.viscous_ns_per_m)
    assert got == pytest.approx(truth, rel=1e-9)
    assert fit.residual_rms_n < 1e-9


def test_fit_intervals_and_bounds_cover_the_truth_under_noise():
    """200 noisy synthetic identifications: the 95 % intervals hold the truth about 95 % of
    the time, and the moving bounds hold the true curve over the identified loads."""
    p = Protocol.from_config(cfg_with())
    a, b, fv = 99.64, 0.21624, 151.37
    hits = np.zeros(3)
    inside = 0
    runs = 200
    for seed in range(runs):
        fit = fit_friction(_points(p, a, b, fv, SPEEDS, WEIGHTS, noise=0.01, seed=seed), p)
        for i, (k, t) in enumerate((("coulomb_offset_n", a), ("coulomb_load_slope", b),
                                    ("viscous_ns_per_m", fv))):
            lo, hi = fit.ci[k]
            hits[i] += lo <= t <= hi
        inside += true_curve_inside(fit, a, b, np.linspace(*fit.load_range_n, 50))
        lo_b, hi_b = fit.bounds["coulomb_slope_lo"], fit.bounds["coulomb_slope_hi"]
        assert lo_b < fit.coulomb_load_slope < hi_b
        assert fit.bounds["viscous_lo_ns_per_m"] < fit.viscous_ns_per_m < \
            fit.bounds["viscous_hi_ns_per_m"]
    assert np.all(hits / runs > 0.90) and np.all(hits / runs < 0.99), hits / runs
    assert inside / runs >= 0.99


def test_low_speed_points_are_left_out_and_would_bias_the_fit():
    """A Stribeck-like bump (+15 % at v -> 0, 4 mm/s): with the slow points fitted the law is
    biased; with fit.min_velocity_mps the paper's model (2) comes back, and the deviation is
    reported per speed."""
    p = Protocol.from_config(cfg_with())
    truth = (99.64, 0.21624, 151.37)
    pts = _points(p, *truth, SPEEDS, WEIGHTS, bump=(0.15, 0.004))
    fit = fit_friction(pts, p)
    assert (fit.coulomb_offset_n, fit.coulomb_load_slope, fit.viscous_ns_per_m) == \
        pytest.approx(truth, rel=2e-3)
    slow = [d for d in fit.low_speed if d["speed_mps"] == 0.005]
    assert all(not d["fitted"] for d in slow)
    assert slow[0]["excess_over_model"] == pytest.approx(0.15 * math.exp(-(0.005 / 0.004) ** 2),
                                                         rel=0.05)
    p_all = Protocol.from_config(cfg_with("identify.fit.min_velocity_mps=0.0"))
    biased = fit_friction(pts, p_all)
    assert abs(biased.viscous_ns_per_m / truth[2] - 1) > 0.05
    assert any("low-speed rise may bias" in w for w in biased.warnings)


def test_fit_needs_two_loads_and_two_speeds():
    p = Protocol.from_config(cfg_with())
    with pytest.raises(IdentificationError, match="same load"):
        fit_friction(_points(p, 94, 0.2, 140, SPEEDS, (20,)), p)
    with pytest.raises(IdentificationError, match="one speed"):
        fit_friction(_points(p, 94, 0.2, 140, (0.1,), WEIGHTS), p)


def test_friction_yaml_is_includable_as_it_is(tmp_path):
    """friction.yaml carries exactly cylinder.friction's keys (plus fit statistics under fit):
    `cylinder: {friction: {include: friction.yaml}}` in a user config works unchanged."""
    from stewart_hil.identify.report import write_friction_yaml

    p = Protocol.from_config(cfg_with())
    fit = fit_friction(_points(p, 60.0, 0.35, 90.0, SPEEDS, WEIGHTS, noise=0.005), p)
    write_friction_yaml(tmp_path / "friction.yaml", fit)
    user = tmp_path / "user.yaml"
    user.write_text("cylinder: {friction: {include: friction.yaml}}\n")
    cfg = load_config(user)
    f = cfg["cylinder"]["friction"]
    assert f["coulomb_offset_n"] == pytest.approx(fit.coulomb_offset_n, rel=1e-5)
    assert f["coulomb_load_slope"] == pytest.approx(fit.coulomb_load_slope, rel=1e-5)
    assert f["viscous_ns_per_m"] == pytest.approx(fit.viscous_ns_per_m, rel=1e-5)
    assert set(f["bounds"]) == set(load_config()["cylinder"]["friction"]["bounds"])
    assert f["fit"]["points"] == fit.n_points


# ---------------------------------------------------------------------------------------------
# weight changers


def test_interactive_weight_changer_confirms_corrects_and_aborts():
    answers = iter(["", "23.4", "heavy", "-3", "27", "q"])
    told = []
    ch = InteractiveWeightChanger(ask=lambda prompt: next(answers), tell=told.append)

    def wait():
        for _ in range(10000):
            got = ch.poll()
            if got is not None:
                return got
            import time

            time.sleep(0.001)
        raise AssertionError("no answer")

    ch.begin(20.0, 0, 3)
    assert wait() == 20.0                  # Enter: the planned weight
    ch.begin(25.0, 1, 3)
    assert wait() == 23.4                  # the mass actually mounted
    ch.begin(30.0, 2, 3)
    assert wait() == 27.0                  # after two answers that are no mass
    assert any("not a mass" in t for t in told) and any("between 0 and" in t for t in told)
    ch.begin(40.0, 2, 3)
    with pytest.raises(WeightChangeAborted, match="stopped by the operator"):
        wait()


# ---------------------------------------------------------------------------------------------
# the runner against a pure-python cylinder


class FakeCylinder:
    """A CylinderIO without CAN: a weight on a screw with friction sgn(v)(a + b F_L) + Fv v,
    the rotor's reflected mass, a PI velocity loop whose torque acts one period late, torque
    actual quantised to per-mille of the rated torque."""

    def __init__(self, cfg, a=94.0, b=0.204, fv=142.8, x0=0.70, runaway_after=None,
                 fault_at=None):
        self.p = Protocol.from_config(cfg)
        self.sc = Scaling.from_config(cfg)
        self.a, self.b, self.fv = a, b, fv
        self.x, self.v = x0, 0.0
        self.weight = 10.0
        self.u = self.u_next = 0.0
        self.integral = 0.0
        self.cycles = 0
        self.runaway_after = runaway_after
        self.fault_at = fault_at
        self.started = self.stopped = False

    def set_weight(self, kg):
        self.weight = kg

    def _advance(self, dt, n=8):
        h = dt / n
        m = self.weight + self.p.reflected_mass_kg
        fl = self.weight * G
        fc = self.a + self.b * fl
        for _ in range(n):
            net = self.u - fl - self.fv * self.v
            if self.v == 0.0 and abs(net) <= fc:
                continue
            s = math.copysign(1.0, self.v if self.v != 0.0 else net)
            v_new = self.v + (net - s * fc) / m * h
            self.v = 0.0 if v_new * s < 0 else v_new
            self.x += self.v * h

    def sample(self):
        pm = int(self.sc.force_to_permille(self.u))
        fault = "node 1: EMCY 0x8611 (following error)" if (
            self.fault_at is not None and self.cycles >= self.fault_at) else None
        return Sample(self.x, self.v, float(self.sc.permille_to_force(pm)), pm, 0x1237, fault)

    def start(self):
        self.started = True
        return self.sample()

    def cycle(self, v_cmd):
        dt = self.p.period_s
        self.u = self.u_next
        self._advance(dt)
        self.cycles += 1
        if self.runaway_after is not None and self.cycles > self.runaway_after:
            v_cmd = 0.05          # a drive that no longer follows its command
        err = v_cmd - self.v
        self.integral += err * dt
        kp = 4000.0
        self.u_next = kp * (err + 20.0 * self.integral)
        return self.sample()

    def stop(self):
        self.stopped = True
        return []


class FakeChanger(WeightChanger):
    def __init__(self, cyl, delay_cycles=3):
        self.cyl, self.delay = cyl, delay_cycles
        self.log = []

    def begin(self, weight_kg, series, total):
        self.log.append((weight_kg, series, total))
        self.pending, self.left = weight_kg, self.delay

    def poll(self):
        if self.left > 0:
            self.left -= 1
            return None
        self.cyl.set_weight(self.pending)
        return self.pending


@pytest.mark.parametrize("truth", [(94.0, 0.204, 142.8), (60.0, 0.35, 90.0)])
def test_runner_records_strokes_and_the_fit_recovers_the_fake_law(truth):
    cfg = cfg_with(*SHORT)
    pl = load_plan(cfg)
    cyl = FakeCylinder(cfg, *truth)
    ch = FakeChanger(cyl)
    events = []
    rec = Runner(pl, cyl, ch, on_stroke=lambda s, w: events.append((s and s.index, w))).run()
    assert cyl.started and not cyl.stopped     # stopping is the caller's (the session's) job
    assert ch.log == [(10.0, 0, 2), (40.0, 1, 2)]
    assert [e for e in events if e[1] == "done"] == [(i, "done") for i in range(len(pl.strokes))]
    x = rec.col("x")
    p = pl.protocol
    inside = rec.col("stroke") >= 0
    assert x[inside].min() >= p.travel_min_m - p.travel_guard_m
    assert x[inside].max() <= p.travel_max_m + p.travel_guard_m
    pts = extract_points(rec, pl)
    assert len(pts) == len(pl.strokes)
    fast = [q for q in pts if abs(q.v_cmd_mps) >= 0.02]
    assert all(q.valid for q in fast), [q.note for q in fast]
    for q in fast:
        assert q.velocity_mps == pytest.approx(q.v_cmd_mps, rel=0.01)
    fit = fit_friction(pts, p)
    got = (fit.coulomb_offset_n, fit.coulomb_load_slope, fit.viscous_ns_per_m)
    # noise free apart from torque quantisation (1 N steps): tight
    assert got == pytest.approx(truth, rel=0.02)


def test_runner_stops_a_runaway_at_the_travel_guard():
    cfg = cfg_with(*SHORT)
    pl = load_plan(cfg)
    cyl = FakeCylinder(cfg, runaway_after=3000)
    with pytest.raises(ProtocolAborted, match=r"^stroke \d+/12 \(.*\): (leg at 0.9\d+ m left the "
                                              r"travel|velocity .* does not follow)"):
        Runner(pl, cyl, FakeChanger(cyl)).run()


def test_runner_stops_on_a_drive_fault_naming_the_stroke():
    cfg = cfg_with(*SHORT)
    pl = load_plan(cfg)
    cyl = FakeCylinder(cfg, fault_at=1200)
    with pytest.raises(ProtocolAborted, match=r"^stroke \d+/12 .*the drive faulted: node 1: "
                                              r"EMCY 0x8611"):
        Runner(pl, cyl, FakeChanger(cyl)).run()


def test_outputs_from_a_recording(tmp_path):
    """analyse(): friction.yaml, summary.md, points/samples CSV, identify.json and the plots;
    samples.csv re-reads to the same fit."""
    from stewart_hil.identify.report import read_samples_csv
    from stewart_hil.identify.session import analyse

    cfg = cfg_with(*SHORT)
    pl = load_plan(cfg)
    cyl = FakeCylinder(cfg)
    rec = Runner(pl, cyl, FakeChanger(cyl)).run()
    out = analyse(pl, rec, tmp_path, truth={"coulomb_offset_n": 94.0, "coulomb_load_slope": 0.204,
                                             "viscous_ns_per_m": 142.8})
    for name in ("friction.yaml", "summary.md", "points.csv", "samples.csv", "friction.png",
                 "windows.png", "window_detail.png", "identify.json"):
        assert Path(out.files[name]).stat().st_size > 0, name
    md = (tmp_path / "summary.md").read_text()
    assert "| Coulomb load slope b |" in md and "rig truth" in md
    again = analyse(pl, read_samples_csv(tmp_path / "samples.csv"), tmp_path / "again",
                    plots=False) if (tmp_path / "again").mkdir() is None else None
    assert again.fit.coulomb_load_slope == pytest.approx(out.fit.coulomb_load_slope, rel=1e-6)
