"""The identification protocol over CAN, in lockstep against the emulated single-cylinder rig
in this process (python-can ``virtual``): commissioning in mode 9 with the protocol's PDO map,
the weight changes on the rig, the CAN log, the outputs. A short protocol (a few seconds); the
accuracy claims on the full protocol are in test_identify_accuracy.py.
"""

from __future__ import annotations

import math

import can
import numpy as np
import pytest
import yaml

from stewart_hil import cia402
from stewart_hil.config import load_config
from stewart_hil.identify.session import identify, rig_truth
from stewart_hil.units import Scaling

pytest.importorskip("mujoco")

SHORT = ["identify.weights_kg=[10, 60]", "identify.velocities_mps=[0.005, 0.02, 0.1, 0.24]",
         "identify.repeats=[1, 1, 1, 2]", "identify.measure_s=1.0", "can.log_format=log",
         "can.log_flush_s=0"]


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("identify-short")
    cfg = load_config(sets=SHORT)
    seen = {}

    def on_finish(rig, drive):
        d = rig.drives[0]
        seen["mode"] = d.mode_display
        seen["period"] = d.period_s
        seen["weight"] = rig.plant.weight_kg
        seen["maps"] = {("tpdo" if p.is_tpdo else "rpdo", p.number):
                        [list(e) for e in p.entries] for p in d.tpdos + d.rpdos if p.valid}
        seen["sw"] = d.statusword
        seen["drive_cycles"] = drive.cycles

    outcome = identify(cfg, out, on_finish=on_finish)
    return cfg, outcome, seen


def test_commissioned_in_csv_with_the_protocol_period(short_run):
    cfg, outcome, seen = short_run
    assert seen["mode"] == cia402.Mode.CYCLIC_SYNC_VELOCITY
    assert seen["period"] == pytest.approx(cfg["identify"]["period_s"])
    assert cia402.decode_state(seen["sw"]) is cia402.State.OPERATION_ENABLED
    assert seen["weight"] == 60.0          # the rig's weight was changed for the second series
    # the drive runs exactly the map of identify.pdo
    want = {(d, spec["number"]): [list(e) for e in spec["entries"]]
            for d in ("rpdo", "tpdo") for spec in cfg["identify"]["pdo"][d]}
    assert seen["maps"] == want


def test_every_stroke_ran_and_its_window_is_the_constant_velocity_part(short_run):
    _, outcome, _ = short_run
    plan = outcome.plan
    pts = outcome.points
    assert [q.stroke for q in pts] == list(range(len(plan.strokes)))
    p = plan.protocol
    for q in pts:
        s = plan.strokes[q.stroke]
        if abs(s.speed_mps) >= p.fit.min_velocity_mps:
            assert q.valid, (s.label(), q.note)
            assert q.velocity_mps == pytest.approx(s.velocity_mps, rel=0.01)
            rows = outcome.recording.stroke_rows(q.stroke)
            t = rows[:, 0]
            v_cmd = rows[:, 3]
            win = (t >= q.t0) & (t <= q.t1)
            assert np.all(v_cmd[win] == s.velocity_mps)      # no ramp, no reversal inside
    # the weight column follows the series
    w = outcome.recording.col("weight")
    stroke = outcome.recording.col("stroke")
    for s in plan.strokes:
        assert np.all(w[stroke == s.index] == s.weight_kg)


def test_the_can_log_holds_the_protocol(short_run):
    """Every velocity command went over CAN: the log's RPDO1 frames before each SYNC are the
    recorded commands, in counts/s (0x60FF); TPDO2 carries the torque actual recorded."""
    cfg, outcome, seen = short_run
    log = next(outcome.out_dir.glob("identify*.log"))
    node = cfg["can"]["node_ids"][cfg["identify"]["node_index"]]
    sc = Scaling.from_config(cfg)
    syncs, cmds, torques = 0, [], []
    last_cmd = None
    for msg in can.LogReader(str(log)):
        cid = msg.arbitration_id
        if cid == 0x080:
            syncs += 1
            cmds.append(last_cmd)
        elif cid == 0x200 + node:
            last_cmd = int.from_bytes(bytes(msg.data[:4]), "little", signed=True)
        elif cid == 0x280 + node:
            torques.append(int.from_bytes(bytes(msg.data[:2]), "little", signed=True))
    rec = outcome.recording
    assert syncs == seen["drive_cycles"] == len(rec) + 3     # 3 SYNCs before the drive is on
    sent = np.array(cmds[3:], dtype=float)
    expect = sc.velocity_to_counts_per_s(rec.col("v_cmd"))
    assert np.array_equal(sent, expect)
    assert np.array_equal(np.array(torques[3:]), rec.col("torque_pm").astype(int))


def test_outputs_and_coarse_accuracy_of_the_short_run(short_run):
    cfg, outcome, _ = short_run
    for name in ("friction.yaml", "summary.md", "points.csv", "samples.csv", "friction.png",
                 "windows.png", "identify.json"):
        assert outcome.files[name].stat().st_size > 0
    data = yaml.safe_load(outcome.files["friction.yaml"].read_text())
    assert set(data) == {"coulomb_offset_n", "coulomb_load_slope", "viscous_ns_per_m", "bounds",
                         "fit"}
    assert set(data["bounds"]) == set(cfg["cylinder"]["friction"]["bounds"])
    truth = rig_truth(cfg)
    # 30 s of protocol: a functional check (the 3 % claims need the full protocol)
    for k, v in truth.items():
        assert data[k] == pytest.approx(v, rel=0.10), k
    assert outcome.timing["cycles"] == len(outcome.recording)
    assert math.isfinite(outcome.timing["realtime_factor"])
