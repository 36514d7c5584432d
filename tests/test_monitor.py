"""The monitor (stewart_hil.monitor): --monitor's checks, the channels' messages, run.mcap, and a
real Foxglove WebSocket client against a running lockstep sim."""

from __future__ import annotations

import asyncio
import json
import math
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from stewart_hil.errors import ConfigError
from stewart_hil.monitor import check_address, free_tcp_port, parse_address

EXE = Path(sys.executable).with_name("stewart-hil")
SUBPROTOCOL = "foxglove.sdk.v1"


# ------------------------------------------------------------------------------------------------
# --monitor's value


@pytest.mark.parametrize("value, host, port", [
    ("8765", "127.0.0.1", 8765), ("localhost:9000", "localhost", 9000),
    ("0.0.0.0:8765", "0.0.0.0", 8765), ("[::1]:8765", "::1", 8765)])
def test_parse_address(value, host, port):
    a = parse_address(value)
    assert (a.host, a.port) == (host, port)


@pytest.mark.parametrize("value", ["", "abc", "127.0.0.1:", ":8765", "70000", "0", "-1",
                                   "host:port", "[::1]8765", "1:2:3"])
def test_parse_address_refuses(value):
    with pytest.raises(ConfigError) as e:
        parse_address(value)
    assert str(e.value).startswith("--monitor: ") and "\n" not in str(e.value)


def test_check_address_port_in_use():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(ConfigError, match="port in use"):
            check_address(parse_address(str(port)))
    with pytest.raises(ConfigError, match="does not resolve"):
        check_address(parse_address("no-such-host.invalid:8765"))


@pytest.mark.parametrize("value, expect", [("99999", "outside 1..65535"),
                                           ("nope", "not a number"), ("in-use", "port in use")])
def test_cli_refuses_before_anything_moves(tmp_path, value, expect):
    """A bad --monitor is one line naming the option, exit 2, and no run directory."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        if value == "in-use":
            value = str(s.getsockname()[1])
        out = tmp_path / "run"
        r = subprocess.run([str(EXE), "sim", "--no-live", "--out", str(out), "--monitor", value],
                           capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("stewart-hil sim: --monitor: "), r.stderr
    assert expect in lines[0]
    assert not out.exists()


# ------------------------------------------------------------------------------------------------
# Agreement with the modules the monitor does not import


def test_constants_agree():
    from stewart_hil.bus.trace import SPOOL, SPOOL_RX
    from stewart_hil.control import laws
    from stewart_hil.monitor import channels, mcap
    from stewart_hil.runtime import safety

    assert mcap.SPOOL.format == SPOOL.format and mcap.SPOOL_RX == SPOOL_RX
    for name in ("FLAG_STALE", "FLAG_BAD_FRAME", "FLAG_TX_ERROR", "FLAG_EVENT",
                 "FLAG_SAFE_STOP"):
        assert getattr(channels, name) == getattr(safety, name), name
    assert channels.STATUS_FAULT == laws.STATUS_FAULT


def test_coulomb_bounds_are_the_estimators(cfg):
    """The bounds the monitor shows are the set the fast estimator projects on (the same load)."""
    from stewart_hil.control.friction import FrictionEstimator, coulomb_bounds
    from stewart_hil.control.settings import context_from_config
    from stewart_hil.monitor.channels import Messages, MonitorSettings
    from stewart_hil.runtime.loop import record_columns

    ctx = context_from_config(cfg)
    est = FrictionEstimator(ctx.friction, ctx.gamma1, ctx.gamma2, ctx.load_range_n,
                            ctx.period_s, moving=True)
    est.reset(ctx.initial_fc_n, ctx.initial_fv_nspm)
    m = Messages(MonitorSettings.from_config(cfg, "RJTSC"), record_columns())
    fixed = Messages(MonitorSettings.from_config(cfg, "RJSC"), record_columns())
    rng = np.random.default_rng(1)
    for load in ([0.0] * 6, rng.uniform(-400, 400, 6), rng.uniform(-5000, 5000, 6)):
        load = np.asarray(load, float)
        est.step(np.zeros(6), np.ones(6), np.zeros(6), load)
        lo, hi = coulomb_bounds(ctx.friction, ctx.load_range_n, load)
        np.testing.assert_array_equal(lo, est.fc_lo_t)
        np.testing.assert_array_equal(hi, est.fc_hi_t)
        mlo, mhi = m.bounds(load)
        np.testing.assert_allclose(mlo, lo, rtol=1e-15)
        np.testing.assert_allclose(mhi, hi, rtol=1e-15)
        flo, fhi = fixed.bounds(load)
        np.testing.assert_array_equal(flo, est.fc_lo_max)
        np.testing.assert_array_equal(fhi, est.fc_hi_max)
    assert not np.array_equal(est.fc_lo_t, est.fc_lo_max)     # the set did move


def _quat_matrix(q):
    x, y, z, w = q["x"], q["y"], q["z"], q["w"]
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_transforms_put_each_rod_end_on_its_top_joint(cfg, model):
    """The 3-D frames: base -> top is the pose (R = Rx Ry Rz, z from the base plate), and each
    leg's frame chain base -> leg<i> -> rod<i> ends on top joint i (IK of that pose)."""
    from stewart_hil.model import inverse_kinematics
    from stewart_hil.model.kinematics import rotation
    from stewart_hil.monitor.channels import Messages, MonitorSettings
    from stewart_hil.runtime.loop import record_columns

    cols = record_columns()
    m = Messages(MonitorSettings.from_config(cfg), cols)
    ix = {c: i for i, c in enumerate(cols)}
    q = np.array([0.01, -0.02, 0.03, math.radians(4), math.radians(-3), math.radians(6)])
    ik = inverse_kinematics(model, q)
    row = np.full(len(cols), np.nan)
    for i in range(6):
        row[ix[f"q{i}"]] = q[i]
        row[ix[f"q_d{i}"]] = 0.0
        row[ix[f"y{i}"]] = ik.lengths[i]
    row[ix["t"]], row[ix["cycle"]] = 0.0, 0
    tf = {t["child_frame_id"]: t for t in json.loads(m.transforms(row, 123))["transforms"]}
    top = tf["top"]
    np.testing.assert_allclose(_quat_matrix(top["rotation"]), rotation(q[3:]), atol=1e-12)
    origin = np.array([top["translation"][k] for k in "xyz"])
    np.testing.assert_allclose(origin, q[:3] + [0, 0, model.home_height], atol=1e-12)
    for i in range(6):
        leg, rod = tf[f"leg{i}"], tf[f"rod{i}"]
        assert rod["parent_frame_id"] == f"leg{i}" and leg["parent_frame_id"] == "base"
        end = np.array([leg["translation"][k] for k in "xyz"]) + _quat_matrix(
            leg["rotation"]) @ np.array([0, 0, rod["translation"]["z"]])
        joint = origin + rotation(q[3:]) @ model.top[i]
        np.testing.assert_allclose(end, joint, atol=1e-9)
    assert tf["top_desired"]["translation"]["z"] == pytest.approx(model.home_height)


# ------------------------------------------------------------------------------------------------
# A real client against a running sim


def _listening(port: int) -> list[str]:
    """Local addresses of the TCP sockets listening on ``port`` (/proc/net/tcp, tcp6)."""
    out = []
    for name in ("tcp", "tcp6"):
        try:
            lines = Path(f"/proc/net/{name}").read_text().splitlines()[1:]
        except OSError:
            continue
        for ln in lines:
            f = ln.split()
            addr, p = f[1].rsplit(":", 1)
            if int(p, 16) == port and f[3] == "0A":     # 0A: LISTEN
                if name == "tcp":
                    out.append(socket.inet_ntoa(struct.pack("<I", int(addr, 16))))
                else:
                    out.append(socket.inet_ntop(socket.AF_INET6, struct.pack(
                        "<IIII", *(int(addr[i:i + 8], 16) for i in range(0, 32, 8)))))
    return out


def _other_address() -> str | None:
    """An IPv4 address of this machine that is not loopback (None if it has none)."""
    try:
        r = subprocess.run(["ip", "-4", "-o", "addr"], capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.TimeoutExpired):
        return None
    for ln in r.stdout.splitlines():
        parts = ln.split()
        if "inet" in parts:
            a = parts[parts.index("inet") + 1].split("/")[0]
            if not a.startswith("127."):
                return a
    return None


async def _client(port: int, seconds: float, proc: subprocess.Popen, done=None) -> dict:
    """Connect with the Foxglove protocol, subscribe to every advertised channel, collect the
    decoded messages per topic (and the bound address while connected)."""
    import websockets

    deadline = time.monotonic() + 90
    while True:
        try:
            ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL],
                                          max_size=None, open_timeout=5)
            break
        except (OSError, websockets.InvalidHandshake, asyncio.TimeoutError):
            if time.monotonic() > deadline or proc.poll() is not None:
                raise
            await asyncio.sleep(0.05)
    res: dict = {"ops": [], "channels": {}, "messages": {}, "subprotocol": ws.subprotocol,
                 "listening": _listening(port)}
    subs: dict[int, str] = {}
    t_end = time.monotonic() + seconds
    async with ws:
        while time.monotonic() < t_end:
            try:
                m = await asyncio.wait_for(ws.recv(), 0.5)
            except asyncio.TimeoutError:
                continue
            except websockets.ConnectionClosed:
                break
            if isinstance(m, str):
                d = json.loads(m)
                res["ops"].append(d["op"])
                if d["op"] == "advertise":
                    req = []
                    for c in d["channels"]:
                        sid = len(subs) + 1
                        subs[sid] = c["topic"]
                        res["channels"][c["topic"]] = c
                        req.append({"id": sid, "channelId": c["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": req}))
            elif m[0] == 1:                        # message data: op, subscription, log time
                sid, log_time = struct.unpack_from("<IQ", m, 1)
                topic = subs[sid]
                res["messages"].setdefault(topic, []).append((log_time, json.loads(m[13:])))
            if done is not None:
                if done(res):
                    break
                continue
            stats = res["messages"].get("/monitor", [])
            if res["messages"] and len(res["messages"]) == len(res["channels"]) and \
                    len(res["messages"].get("/pose", [])) > 50 and stats and \
                    stats[-1][1]["rows_read"] > 0:
                break
    return res


@pytest.fixture(scope="module")
def monitored_sim(tmp_path_factory):
    """A lockstep sim (4,000 cycles: 6.3 s of run time) with --monitor on a free port, a client
    connected while it runs, run.mcap written during the run; the run directory and what the
    client received."""
    out = tmp_path_factory.mktemp("monitor") / "run"
    port = free_tcp_port()
    proc = subprocess.Popen([str(EXE), "sim", "--no-live", "--out", str(out), "--cycles", "4000",
                             "--monitor", str(port), "--set", "run.record.mcap=during"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        res = asyncio.run(_client(port, 120.0, proc))
        other = _other_address()
        refused = None
        if other is not None:
            with socket.socket() as s:
                s.settimeout(2.0)
                refused = s.connect_ex((other, port)) != 0
        log, _ = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, log
    return {"dir": out, "client": res, "log": log, "other": other, "refused": refused,
            "port": port}


def test_monitor_serves_every_channel(monitored_sim):
    """The Foxglove protocol (foxglove.sdk.v1): serverInfo, advertise with every channel; a
    message decoded from each, each valid against its channel's JSON schema."""
    import jsonschema

    from stewart_hil.monitor.channels import LIVE_CHANNELS

    c = monitored_sim["client"]
    assert c["subprotocol"] == SUBPROTOCOL
    assert c["ops"][:2] == ["serverInfo", "advertise"]
    assert set(c["channels"]) == {ch.topic for ch in LIVE_CHANNELS}
    assert set(c["messages"]) == set(c["channels"]), set(c["channels"]) - set(c["messages"])
    for topic, ch in c["channels"].items():
        assert ch["encoding"] == "json" and ch["schemaEncoding"] == "jsonschema"
        schema = json.loads(ch["schema"])
        for _, msg in c["messages"][topic][:20]:
            jsonschema.validate(msg, schema)
    poses = [m for _, m in c["messages"]["/pose"]]
    assert all(p["phase"] in ("enable", "start", "motion", "stop", "hold") for p in poses)
    # decimated to run.monitor.rate_hz (50) of run time: consecutive samples 20 ms apart
    ts = np.array([p["t"] for p in poses])
    steps = np.diff(ts)
    assert np.median(steps) == pytest.approx(0.02, abs=0.0016), steps[:20]
    tfs = c["messages"]["/tf"][0][1]["transforms"]
    assert {t["child_frame_id"] for t in tfs} >= {"top", "top_desired", "leg0", "rod5"}
    scene = c["messages"]["/scene"][0][1]
    assert {e["id"] for e in scene["entities"]} >= {"base", "top", "housing0", "rod5"}
    events = [m["message"] for _, m in c["messages"]["/events"]]
    # a phase change the client saw (which one depends on when it subscribed: a live view
    # shows what happens from then on)
    assert any(" -> " in e and "phase" in e for e in events), events[:10]
    stats = c["messages"]["/monitor"][-1][1]
    assert stats["rows_read"] > 0 and stats["rows_missed"] == 0


def test_monitor_listens_on_loopback_only(monitored_sim):
    """127.0.0.1 by default: the listening socket's address, and a connection to this machine's
    other address is refused."""
    assert monitored_sim["client"]["listening"] == ["127.0.0.1"]
    if monitored_sim["other"] is not None:
        assert monitored_sim["refused"] is True
    assert f"ws://127.0.0.1:{monitored_sim['port']}" in monitored_sim["log"]


def _read_mcap(path: Path) -> dict:
    from mcap.reader import make_reader

    out: dict = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((msg.log_time, msg.data, schema, channel))
    return out


def test_run_mcap_matches_run_csv(monitored_sim):
    """run.mcap, read back with the mcap library: every channel; /pose row for row equal to
    run.bin and, printed as run.csv prints (%.9g), to run.csv's text; /can every frame of the
    CAN log."""
    import can
    import jsonschema

    from stewart_hil.monitor.channels import MCAP_CHANNELS
    from stewart_hil.runtime.record import read_rows

    d = monitored_sim["dir"]
    run = json.loads((d / "run.json").read_text())
    assert run["record"]["mcap"] == "run.mcap" and run["record"]["mcap_mode"] == "during"
    got = _read_mcap(d / "run.mcap")
    assert set(got) == {c.topic for c in MCAP_CHANNELS}
    for topic, msgs in got.items():
        _, data, schema, channel = msgs[0]
        assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
        jsonschema.validate(json.loads(data), json.loads(schema.data))
    cols, rows = read_rows(d)
    poses = sorted(got["/pose"], key=lambda m: json.loads(m[1])["cycle"])
    assert len(poses) == rows.shape[0] == run["rows"]
    csv_lines = (d / "run.csv").read_text().splitlines()
    header = csv_lines[0].split(",")
    assert header == cols
    qd = [header.index(f"q_d{i}") for i in range(6)]
    qm = [header.index(f"q{i}") for i in range(6)]
    dof = ("x", "y", "z", "roll", "pitch", "yaw")
    t0 = None
    for k, (log_time, data, _, _) in enumerate(poses):
        msg = json.loads(data)
        assert msg["cycle"] == k
        text = csv_lines[k + 1].split(",")
        for name, idx in (("desired", qd), ("measured", qm)):
            vals = [msg[name][dd] for dd in dof]
            exact = rows[k, idx]
            assert [math.nan if v is None else v for v in vals] == pytest.approx(
                exact.tolist(), nan_ok=True, rel=0, abs=0)
            assert ["nan" if v is None else f"{v:.9g}" for v in vals] == [text[i] for i in idx]
        t0 = log_time - round(msg["t"] * 1e9) if t0 is None else t0
        assert log_time == t0 + round(msg["t"] * 1e9)
    assert sum(1 for _ in poses if _) == rows.shape[0]
    with can.LogReader(str(d / "can.asc")) as reader:
        frames = sum(1 for m in reader if not m.is_error_frame)
    assert len(got["/can"]) == frames > 0
    syncs = [json.loads(m[1]) for m in got["/can"] if json.loads(m[1])["kind"] == "SYNC"]
    assert len(syncs) == run["safety"]["startup_syncs"] + run["safety"]["syncs_in_loop"]


def test_mcap_off_then_export(tmp_path, cfg):
    """RunOptions(mcap=False) (campaigns) writes no run.mcap; `stewart-hil export` writes it
    from run.bin and the CAN spool, with every row."""
    from stewart_hil.cli import main
    from stewart_hil.runtime.loop import RunOptions
    from stewart_hil.runtime.sim import simulate

    out = tmp_path / "r"
    res = simulate(cfg, RunOptions(trajectory="roll", lockstep=True, out_dir=out, max_cycles=300,
                                   plots=False, handle_signals=False, text=False, mcap=False),
                   echo=lambda line: None)
    assert res.exit_code == 0 and not (out / "run.mcap").exists()
    run = json.loads((out / "run.json").read_text())
    assert run["record"]["mcap"] is None
    assert main(["export", str(out), "--can", "none", "--no-csv"]) == 0
    got = _read_mcap(out / "run.mcap")
    assert len(got["/pose"]) == run["rows"] > 300
    assert len(got["/can"]) > 10 * run["rows"]


# ------------------------------------------------------------------------------------------------
# The layout file


def _paths(node, out):
    if isinstance(node, dict):
        for k, v in node.items():
            if k in ("value", "topicPath", "topicToRender") and isinstance(v, str):
                out.append(v)
            else:
                _paths(v, out)
    elif isinstance(node, list):
        for v in node:
            _paths(v, out)
    return out


def test_layout_file_is_generated_and_names_real_fields(tmp_path):
    """docs/foxglove-layout.json is what tools/foxglove_layout.py writes, and every message path in
    it names a channel and a field of that channel's schema."""
    import re

    from stewart_hil.monitor.channels import LIVE_CHANNELS

    root = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, str(root / "tools" / "foxglove_layout.py"),
                        str(tmp_path / "layout.json")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    committed = (root / "docs" / "foxglove-layout.json").read_text()
    assert (tmp_path / "layout.json").read_text() == committed, \
        "docs/foxglove-layout.json is stale: run tools/foxglove_layout.py"
    schemas = {c.topic: c.schema() for c in LIVE_CHANNELS}
    paths = _paths(json.loads(committed), [])
    assert len(paths) > 40
    for p in paths:
        m = re.fullmatch(r"(/[a-z_]+)((?:\.[a-z_]+|\[\d\])*)", p)
        assert m, p
        topic, rest = m.groups()
        assert topic in schemas, p
        node = schemas[topic]
        for part in re.findall(r"\.([a-z_]+)|\[(\d)\]", rest):
            name, index = part
            if name:
                assert name in node.get("properties", {}), (p, name)
                node = node["properties"][name]
            else:
                assert node.get("type") == "array", (p, index)
                node = node["items"]


def test_mcap_at_close_in_real_time(tmp_path):
    """run.record.mcap auto (close): a real-time run writes run.mcap from the loop's end (from
    run.bin and the CAN spool, which the CAN log's conversion removes: the writer gets the spool's
    descriptor from the run), every row and every frame."""
    from stewart_hil.config import load_config
    from stewart_hil.runtime.loop import RunOptions
    from stewart_hil.runtime.sim import simulate

    cfg = load_config(sets=["run.period_s=0.005", "can.commissioning=write"])
    out = tmp_path / "rt"
    res = simulate(cfg, RunOptions(trajectory="roll", lockstep=False, out_dir=out, max_cycles=150,
                                   plots=False, handle_signals=False, hold_s=0.05),
                   echo=lambda line: None)
    run = json.loads((out / "run.json").read_text())
    assert res.exit_code == 0, run.get("stop_reason")
    assert run["record"]["mcap_mode"] == "close" and run["record"]["mcap"] == "run.mcap"
    assert not list(out.glob("*.spool")) and (out / "can.asc").exists()
    got = _read_mcap(out / "run.mcap")
    assert len(got["/pose"]) == run["rows"]
    with __import__("can").LogReader(str(out / "can.asc")) as reader:
        assert len(got["/can"]) == sum(1 for m in reader if not m.is_error_frame)


async def _identify_client(port: int, proc: subprocess.Popen) -> dict:
    return await _client(port, 120.0, proc, done=lambda r: len(r["messages"]) == len(
        r["channels"]) > 0 and len(r["messages"].get("/cylinder", [])) > 20)


def test_identify_friction_monitor(tmp_path):
    """identify-friction --monitor: its own channels (the cylinder's samples, the drive, the 3-D
    stand, events), served while the protocol runs; a bad value refused in one line."""
    import jsonschema

    from stewart_hil.monitor.identify import IDENTIFY_CHANNELS

    short = ["identify.weights_kg=[10, 40]", "identify.velocities_mps=[0.004, 0.02, 0.1]",
             "identify.repeats=[1]"]
    sets = sum((["--set", s] for s in short), [])
    r = subprocess.run([str(EXE), "identify-friction", "--monitor", "1:2:3", "--out",
                        str(tmp_path / "bad"), *sets], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--monitor" in r.stderr, r.stderr
    port = free_tcp_port()
    proc = subprocess.Popen([str(EXE), "identify-friction", "--no-plots", "--out",
                             str(tmp_path / "id"), "--monitor", str(port), *sets],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        res = asyncio.run(_identify_client(port, proc))
        log, _ = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, log
    assert set(res["channels"]) == {c.topic for c in IDENTIFY_CHANNELS}
    assert set(res["messages"]) == set(res["channels"])
    for topic, ch in res["channels"].items():
        for _, msg in res["messages"][topic][:10]:
            jsonschema.validate(msg, json.loads(ch["schema"]))
    events = [m["message"] for _, m in res["messages"]["/events"]]
    assert any("identification started" in e for e in events), events
    assert res["listening"] == ["127.0.0.1"]


def _has_all(texts: list[str], parts: tuple[str, ...]) -> bool:
    return all(any(p in t for t in texts) for p in parts)


def test_fault_events_live_and_in_mcap(tmp_path):
    """An injected EMCY (node 2, code 0x2310) ends the run in a safe stop: the live view's /events
    and run.mcap's /events carry the EMCY (from the CAN frames, the master's wording), the drive
    fault, the safe stop phase and the stop's reason (the event ring: the one thing the rows do
    not hold)."""
    port = free_tcp_port()
    out = tmp_path / "fault"
    proc = subprocess.Popen([str(EXE), "sim", "--no-live", "--out", str(out), "--cycles", "3000",
                             "--faults", "emcy:node=2,at=900,code=0x2310", "--monitor",
                             str(port)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    try:
        # the client leaves once it has all three (the stop reason comes from the event ring and
        # the phase change from the rows: two rings, read one after the other, so either may
        # arrive first), or when the run ends and closes the connection
        res = asyncio.run(_client(port, 120.0, proc, done=lambda r: _has_all(
            [m["message"] for _, m in r["messages"].get("/events", [])],
            ("node 2: EMCY 0x2310", "SAFE STOP", "-> safe_stop"))))
        log, _ = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1, log
    assert json.loads((out / "run.json").read_text())["record"]["mcap_mode"] == "close"
    live = [m for _, m in res["messages"].get("/events", [])]
    got = _read_mcap(out / "run.mcap")
    stored = [json.loads(d) for _, d, _, _ in got["/events"]]
    for events in (live, stored):
        text = [e["message"] for e in events]
        assert any("node 2: EMCY 0x2310" in t and e["level"] == 4
                   for t, e in zip(text, events)), text
        assert any("SAFE STOP" in t and e["level"] == 4 for t, e in zip(text, events)), text
        assert any("-> safe_stop" in t for t in text), text
