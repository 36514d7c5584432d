"""The drive emulator, cycle by cycle, from the YAML case files in tests/cases (hw_device_mgr
style): one pytest id per scenario, the step's ``desc`` in every assertion message.

No bus, no threads, no wall clock: a tiny harness plays the master by feeding frames straight to
``Drive.on_frame`` and advancing a fake clock, so every run is identical.

Case file format (``tests/cases/*.cases.yaml``)::

    sets: [drive.profile=akd]        # optional config overrides for every scenario of the file
    scenarios:
      - name: enable_and_disable     # the pytest id
        sets: [...]                  # optional, added to the file's
        pdo: true                    # default true: harness PDO layout + NMT operational
        steps:
          - desc: what this cycle does and shows
            # inputs, sparse, carried over to later steps:
            controlword: 0x0006      # sent in the event RPDO when it changes (acts at once)
            mode: 10                 # sent with the controlword (event RPDO)
            target_torque: 100       # sent in the sync RPDO every cycle (acts at the SYNC)
            target_velocity: 0       # counts/s, same RPDO
            leg_m: 0.80              # the encoder sample the next SYNC brings (or position:)
            leg_mps: 0.0             # (or velocity: counts/s)
            # one-shot actions of this step (before its SYNC):
            sdo_write: {obj: 0x60C2, sub: 1, value: 157, abort: 0x06090030}
                                     # or data: "9d" (raw bytes), size: 1 (default: the type's)
            sdo_read: {obj: 0x1018, sub: 1, value: 0x5348494C}
            nmt: start | stop | pre_operational | reset_node | reset_communication
            heartbeat: true          # a heartbeat of the master (node 127) arrives
            inject_fault: 0x5555
            frame: {id: 0x605, data: "a000100000000000",   # any raw frame, and the SDO
                    answer: "8000100001000405"}       # answer it gets (default: none)
            sync: true               # default true with PDOs, false without
            rpdo: true               # false: no sync RPDO this cycle
            dt: 0.001                # clock advance of this step (s), default run.period_s
            # expectations, sparse, carried over (drive objects by LIVE name, plus state):
            expect:
              statusword: 0x1237     # OPERATION ENABLED
              state: OPERATION_ENABLED
              emcy: [0x8700]         # EMCY codes sent in this step (not carried, default [])
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Any

import pytest
import yaml

from drives.cia402 import Drive
from drives.cia402.drive import LIVE
from stewart_hil import cia402
from stewart_hil.config import load_config
from stewart_hil.units import Scaling

CASES = Path(__file__).parent / "cases"
NODE = 5
MASTER = 127

# The harness's PDO layout (written over SDO at set-up, as a master would).
LAYOUT = [
    # (comm, map, cob, transmission, entries)
    (0x1400, 0x1600, 0x200 + NODE, 1, [0x60710010, 0x60FF0020]),
    (0x1401, 0x1601, 0x300 + NODE, 255, [0x60400010, 0x60600008]),
    (0x1800, 0x1A00, 0x180 + NODE, 1, [0x60640020, 0x60770010]),
    (0x1801, 0x1A01, 0x280 + NODE, 255, [0x60410010, 0x60610008]),
]
NMT = {"start": cia402.NMT_START, "stop": cia402.NMT_STOP,
       "pre_operational": cia402.NMT_PRE_OPERATIONAL, "reset_node": cia402.NMT_RESET_NODE,
       "reset_communication": cia402.NMT_RESET_COMMUNICATION}
INPUTS = ("controlword", "mode", "target_torque", "target_velocity", "position", "velocity",
          "leg_m", "leg_mps")
ACTIONS = ("sdo_write", "sdo_read", "nmt", "heartbeat", "inject_fault", "frame", "sync", "rpdo",
           "dt", "poll")


def _scenarios() -> list[Any]:
    out = []
    for path in sorted(CASES.glob("*.cases.yaml")):
        doc = yaml.safe_load(path.read_text())
        for sc in doc["scenarios"]:
            sc = dict(sc)
            sc["sets"] = list(doc.get("sets", [])) + list(sc.get("sets", []))
            out.append(pytest.param(sc, id=f"{path.name.split('.')[0]}:{sc['name']}"))
    return out


class Harness:
    """A scripted master for one drive: SDO client, RPDO sender, SYNC source, fake clock."""

    def __init__(self, sets: list[str]) -> None:
        self.cfg = load_config(sets=sets)
        self.sc = Scaling.from_config(self.cfg)
        self.t = 100.0
        self.sent: list[tuple[int, bytes]] = []
        self.drive = Drive(NODE, self.cfg, self._send, clock=lambda: self.t)
        self.period = float(self.cfg["run"]["period_s"])

    def _send(self, cob: int, data: bytes) -> None:
        self.sent.append((cob, bytes(data)))

    def frame(self, cob: int, data: bytes) -> None:
        self.drive.on_frame(cob, data)

    def sdo_download(self, index: int, sub: int, data: bytes) -> int | None:
        """Expedited download; returns the abort code or None."""
        assert len(data) <= 4
        cmd = 0x23 | (4 - len(data)) << 2
        self.frame(0x600 + NODE, struct.pack("<BHB", cmd, index, sub) + data.ljust(4, b"\0"))
        return self._answer(0x60)

    def sdo_upload(self, index: int, sub: int) -> tuple[int | None, bytes]:
        self.frame(0x600 + NODE, struct.pack("<BHB", 0x40, index, sub) + b"\0" * 4)
        cob, resp = self._pop_sdo()
        if resp[0] == 0x80:
            return struct.unpack_from("<I", resp, 4)[0], b""
        assert resp[0] & 0xE3 == 0x43, f"not an expedited upload answer: {resp.hex()}"
        n = 4 - ((resp[0] >> 2) & 3)
        return None, resp[4:4 + n]

    def _pop_sdo(self) -> tuple[int, bytes]:
        answers = [f for f in self.sent if f[0] == 0x580 + NODE]
        assert len(answers) == 1, f"expected one SDO answer, got {answers}"
        self.sent.remove(answers[0])
        return answers[0]

    def _answer(self, ok: int) -> int | None:
        _, resp = self._pop_sdo()
        if resp[0] == 0x80:
            return struct.unpack_from("<I", resp, 4)[0]
        assert resp[0] == ok, f"unexpected SDO answer {resp.hex()}"
        return None

    def write(self, index: int, sub: int, value: int, size: int) -> None:
        code = self.sdo_download(index, sub, int(value).to_bytes(size, "little", signed=value < 0))
        assert code is None, f"set-up write 0x{index:04X}:{sub} refused: 0x{code:08X}"

    def configure(self) -> None:
        for comm, mp, cob, trans, entries in LAYOUT:
            self.write(comm, 1, cob | cia402.PDO_COB_INVALID, 4)
            self.write(mp, 0, 0, 1)
            for k, e in enumerate(entries, start=1):
                self.write(mp, k, e, 4)
            self.write(mp, 0, len(entries), 1)
            self.write(comm, 2, trans, 1)
            self.write(comm, 1, cob, 4)
        self.write(0x1016, 1, MASTER << 16 | int(self.cfg["drive"]["heartbeat_consumer_ms"]), 4)
        # the interpolation period as the master writes it: index first, then the value
        value, index = _period_value_index(self.period)
        self.write(0x60C2, 2, index, 1)
        self.write(0x60C2, 1, value, 1)


def _period_value_index(period: float) -> tuple[int, int]:
    for index in (-3, -4, -5, -6):
        value = period / 10.0 ** index
        if abs(value - round(value)) < 1e-6 and 1 <= round(value) <= 255:
            return int(round(value)), index
    raise ValueError(period)


@pytest.mark.parametrize("scenario", _scenarios())
def test_case(scenario: dict[str, Any]) -> None:
    h = Harness(scenario["sets"])
    d = h.drive
    use_pdo = scenario.get("pdo", True)
    d.boot(h.t)
    if use_pdo:
        h.configure()
        h.frame(0x000, bytes((cia402.NMT_START, NODE)))
    h.sent.clear()
    inputs: dict[str, Any] = {"controlword": 0, "mode": 10, "target_torque": 0,
                              "target_velocity": 0,
                              "leg_m": float(h.cfg["platform"]["geometry"]["home_leg_m"]),
                              "leg_mps": 0.0}
    sent_rpdo2: tuple[int, int] | None = None
    expect: dict[str, Any] = {}
    for i, step in enumerate(scenario["steps"]):
        desc = f"{scenario['name']} step {i}: {step['desc']}"
        unknown = set(step) - set(INPUTS) - set(ACTIONS) - {"desc", "expect"}
        assert not unknown, f"{desc}: unknown keys {unknown}"
        for key in INPUTS:
            if key in step:
                inputs[key] = step[key]
                if key == "position":
                    inputs.pop("leg_m", None)
                if key == "leg_m":
                    inputs.pop("position", None)
                if key == "velocity":
                    inputs.pop("leg_mps", None)
                if key == "leg_mps":
                    inputs.pop("velocity", None)
        h.sent.clear()
        h.t += float(step.get("dt", h.period))

        # one-shot actions
        if "nmt" in step:
            h.frame(0x000, bytes((NMT[step["nmt"]], NODE)))
        if step.get("heartbeat"):
            h.frame(0x700 + MASTER, bytes((cia402.HB_OPERATIONAL,)))
        if "inject_fault" in step:
            d.inject_fault(step["inject_fault"])
        if "frame" in step:
            f = step["frame"]
            h.frame(f["id"], bytes.fromhex(f["data"]))
            answers = [data.hex() for cob, data in h.sent if cob == 0x580 + NODE]
            h.sent = [x for x in h.sent if x[0] != 0x580 + NODE]
            want = [f["answer"].replace(" ", "")] if "answer" in f else []
            assert answers == want, f"{desc}: SDO answers {answers} to the frame, expected {want}"
        if "sdo_write" in step:
            w = step["sdo_write"]
            if "data" in w:
                raw = bytes.fromhex(w["data"])
            else:
                size = w.get("size") or d.od.entry(w["obj"], w.get("sub", 0)).size
                raw = int(w["value"]).to_bytes(size, "little", signed=w["value"] < 0)
            code = h.sdo_download(w["obj"], w.get("sub", 0), raw)
            assert code == w.get("abort"), (
                f"{desc}: SDO write 0x{w['obj']:04X}:{w.get('sub', 0)} answered "
                f"{'ok' if code is None else hex(code)}, expected "
                f"{'ok' if w.get('abort') is None else hex(w['abort'])}")
        if "sdo_read" in step:
            r = step["sdo_read"]
            code, data = h.sdo_upload(r["obj"], r.get("sub", 0))
            assert code == r.get("abort"), (
                f"{desc}: SDO read 0x{r['obj']:04X}:{r.get('sub', 0)} answered "
                f"{'ok' if code is None else hex(code)}, expected "
                f"{'ok' if r.get('abort') is None else hex(r['abort'])}")
            if "value" in r:
                e = d.od.entry(r["obj"], r.get("sub", 0))
                got = struct.unpack("<" + e.fmt, data)[0] if e.fmt else data.decode()
                assert got == r["value"], f"{desc}: read {got!r}, expected {r['value']!r}"
        h.sent = [f for f in h.sent if f[0] != 0x580 + NODE]

        # cyclic part: event RPDO on change, sync RPDO, SYNC with the encoder sample
        if use_pdo:
            rp2 = (inputs["controlword"], inputs["mode"])
            if rp2 != sent_rpdo2:
                h.frame(0x300 + NODE, struct.pack("<Hb", *rp2))
                sent_rpdo2 = rp2
            if step.get("rpdo", True):
                h.frame(0x200 + NODE, struct.pack("<hi", inputs["target_torque"],
                                                  inputs["target_velocity"]))
        if step.get("sync", use_pdo):
            pos = (inputs["position"] if "position" in inputs
                   else int(h.sc.length_to_counts(inputs["leg_m"])))
            vel = (inputs["velocity"] if "velocity" in inputs
                   else int(h.sc.velocity_to_counts_per_s(inputs["leg_mps"])))
            d.on_sync(h.t, pos, vel)
        if step.get("poll", True):
            d.poll(h.t)

        # expectations
        expect.update({k: v for k, v in step.get("expect", {}).items() if k != "emcy"})
        emcy = [struct.unpack_from("<H", data)[0] for cob, data in h.sent if cob == 0x80 + NODE]
        want_emcy = step.get("expect", {}).get("emcy", [])
        assert emcy == want_emcy, (f"{desc}: EMCY codes sent {[hex(c) for c in emcy]}, "
                                   f"expected {[hex(c) for c in want_emcy]}")
        for key, want in expect.items():
            if key == "state":
                got: Any = d.state.name
            elif key == "nmt":
                got = {v: k for k, v in {"pre_operational": cia402.HB_PRE_OPERATIONAL,
                                         "operational": cia402.HB_OPERATIONAL,
                                         "stopped": cia402.HB_STOPPED}.items()}.get(d.nmt, d.nmt)
            elif key == "torque_nm":
                got = round(d.torque_nm, 6)
            elif key in LIVE.values():
                got = getattr(d, key)
            else:
                raise AssertionError(f"{desc}: unknown expectation {key!r}")
            if key == "statusword":
                assert got == want, (f"{desc}: statusword 0x{got:04X} "
                                     f"({cia402.state_name(got)}), expected 0x{want:04X} "
                                     f"({cia402.state_name(want)})")
            else:
                assert got == want, f"{desc}: {key} = {got!r}, expected {want!r}"
