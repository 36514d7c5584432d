"""Commissioning of the CiA 402 drives through canopen, step by step, with our own timeouts.

canopen 2.4 quirks this module steers around (design notes, section 3): its timeouts are class
constants (``SdoClient.RESPONSE_TIMEOUT`` 0.3 s), ``BaseNode402.op_mode``'s setter logs and swallows
its own timeout, and ``BaseNode402`` never sends a controlword that is mapped into a SYNC RPDO.
So ``BaseNode402`` is not used at all: every step is a plain ``node.sdo.upload/download`` with the
timeout set from ``can.sdo_timeout_s`` right before the call, a check of the answer, and one
:class:`CommsTimeout` / :class:`CommsError` line naming the node and the object when it fails.

Sequence per node (docs/can.md): boot-up (or already up: heartbeat, or an SDO answer for 0x1000)
-> device type 0x1000 and identity 0x1018 against ``can.identity`` -> NMT pre-operational ->
PDO maps (disable by COB-ID bit 31, sub0 = 0, entries, sub0 = n, transmission type, enable; the
other pre-defined PDOs 1..4 disabled) -> heartbeat producer 0x1017 and consumer 0x1016 (the master's
heartbeat, produced from before this step on) -> interpolation period 0x60C2 -> mode 0x6060 = 10,
confirmed on 0x6061 -> NMT operational (confirmed by heartbeat) -> the CiA 402 state machine to
operation enabled with SDO writes of 0x6040, each transition confirmed on 0x6041.

With ``can.commissioning: verify`` (the hardware profiles) the PDO / heartbeat / period / mode
steps are replaced by a read-back of the same objects (:meth:`Commissioner.verify_all`, the list in
stewart_hil/bus/expected.py): any difference refuses the start with one line. The same steps and
the same read-back serve ``stewart-hil drives configure`` and ``drives check`` (bus/tools.py).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

import can
import canopen
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from stewart_hil import cia402
from stewart_hil.bus.expected import Difference, DriveConfigMismatch, expected_objects
from stewart_hil.bus.pdo import PdoLayout, PdoSpec
from stewart_hil.errors import CommsError, CommsTimeout

if TYPE_CHECKING:
    from stewart_hil.bus.link import CanLink
    from stewart_hil.config.loader import Config

logger = logging.getLogger(__name__)

_FMT = {"u8": (1, False), "i8": (1, True), "u16": (2, False), "i16": (2, True),
        "u32": (4, False), "i32": (4, True)}
PROBE_S = 0.25  # interval of the SDO pings that find nodes that are up already

_NMT_NAMES = {cia402.HB_BOOTUP: "boot-up", cia402.HB_STOPPED: "stopped",
              cia402.HB_OPERATIONAL: "operational", cia402.HB_PRE_OPERATIONAL: "pre-operational"}


def interpolation_period(period_s: float) -> tuple[int, int]:
    """0x60C2 as (sub1 value UNSIGNED8, sub2 index INTEGER8): period = value * 10^index s, with the
    coarsest index that represents ``period_s`` exactly (1 ms -> (1, -3); 1.57 ms -> (157, -5))."""
    for exp in range(-3, -7, -1):
        value = period_s / 10.0 ** exp
        if abs(value - round(value)) < 1e-6 * max(1.0, value) and 1 <= round(value) <= 255:
            return int(round(value)), exp
    raise ValueError(f"period {period_s} s is not value x 10^index s with value 1..255, "
                     f"index -3..-6")


class HeartbeatMonitor:
    """The NMT state of each node from its heartbeats and boot-up messages (fed by the link)."""

    def __init__(self, node_ids: tuple[int, ...],
                 on_bootup: Callable[[int, float], None] | None = None) -> None:
        self.state: dict[int, int | None] = {n: None for n in node_ids}
        self.last: dict[int, float] = {n: 0.0 for n in node_ids}
        self.count: dict[int, int] = {n: 0 for n in node_ids}
        self.bootups: dict[int, int] = {n: 0 for n in node_ids}
        self.on_bootup = on_bootup
        self.cond = threading.Condition()

    def on_frame(self, can_id: int, data: bytearray, timestamp: float) -> None:
        node = can_id - cia402.COB_HEARTBEAT
        if node not in self.state or len(data) != 1:
            return
        st = data[0] & 0x7F
        with self.cond:
            self.state[node] = st
            self.last[node] = time.monotonic()
            self.count[node] += 1
            if st == cia402.HB_BOOTUP:
                self.bootups[node] += 1
            self.cond.notify_all()
        if st == cia402.HB_BOOTUP and self.on_bootup is not None:
            self.on_bootup(node, timestamp)

    def wait_state(self, node: int, state: int, after_count: int, timeout: float) -> bool:
        """True once a heartbeat newer than ``after_count`` shows ``state``."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while not (self.count[node] > after_count and self.state[node] == state):
                rest = deadline - time.monotonic()
                if rest <= 0:
                    return False
                self.cond.wait(rest)
        return True


@dataclass
class NodeReport:
    node_id: int
    detected_by: str = ""
    device_type: int = 0
    identity: tuple[int, int, int, int] = (0, 0, 0, 0)
    statusword: int = 0
    steps: list[str] = field(default_factory=list)

    def line(self) -> str:
        v, p, r, s = self.identity
        return (f"node {self.node_id}: up ({self.detected_by}), device type "
                f"0x{self.device_type:08X}, vendor 0x{v:08X} product 0x{p:08X} rev 0x{r:08X} "
                f"serial {s}; " + ", ".join(self.steps))


class Commissioner:
    """Runs the commissioning steps over a :class:`CanLink` (its reader thread must run)."""

    def __init__(self, link: "CanLink", cfg: "Config", layout: PdoLayout,
                 monitor: HeartbeatMonitor) -> None:
        self.link = link
        self.cfg = cfg
        self.layout = layout
        self.monitor = monitor
        c = cfg["can"]
        self.sdo_timeout = float(c["sdo_timeout_s"])
        self.boot_timeout = float(c["boot_timeout_s"])
        self.state_timeout = float(c["state_timeout_s"])
        self.master_id = int(c["master_node_id"])
        self.nodes: dict[int, canopen.RemoteNode] = {}
        #: per node the (index, subindex) of the SDO request in flight (None: none)
        self._expect: dict[int, tuple[int, int] | None] = {}
        self._probing: dict[int, bool] = {}
        self._probe_answered: dict[int, bool] = {}
        #: SDO answers dropped because they did not belong to the request in flight
        self.stale_sdo_answers = 0
        for n in layout.node_ids:
            node = canopen.RemoteNode(n, None)
            node.sdo.MAX_RETRIES = 1
            link.network.add_node(node)
            # canopen takes any frame on 0x580 + n as the answer to its pending request (and does
            # not even compare the index of a download acknowledgement): filter in front of it
            link.network.unsubscribe(cia402.COB_SDO_TX + n, node.sdo.on_response)
            link.network.subscribe(cia402.COB_SDO_TX + n, self._sdo_filter(n, node))
            link.watch(cia402.COB_HEARTBEAT + n, monitor.on_frame)
            self.nodes[n] = node
            self._expect[n] = None
            self._probing[n] = False
            self._probe_answered[n] = False
        self.reports = {n: NodeReport(n) for n in layout.node_ids}

    def _sdo_filter(self, n: int, node: canopen.RemoteNode) -> Callable[[int, bytearray, float],
                                                                          None]:
        forward = node.sdo.on_response

        def on_sdo_answer(can_id: int, data: bytearray, timestamp: float) -> None:
            if self._probing[n]:
                self._probe_answered[n] = True   # a ping answer: never canopen's business
                return
            exp = self._expect[n]
            # initiate-upload (0x4x), initiate-download (0x60) and abort (0x80) answers carry
            # the index and sub-index; segment answers do not
            if exp is not None and len(data) >= 4 and data[0] & 0xE0 in (0x40, 0x60, 0x80):
                if (data[1] | data[2] << 8, data[3]) != exp:
                    self.stale_sdo_answers += 1
                    return
            forward(can_id, data, timestamp)

        return on_sdo_answer

    # -- SDO with our own timeout and one-line errors ------------------------------------------

    def read(self, n: int, index: int, sub: int, fmt: str, what: str,
             timeout: float | None = None) -> int:
        size, signed = _FMT[fmt]
        data = self.read_bytes(n, index, sub, what, timeout)
        if len(data) < size:
            raise CommsError(f"node {n}: {what} (0x{index:04X}:{sub:02X}) answered {len(data)} "
                             f"bytes, expected {size}")
        return int.from_bytes(data[:size], "little", signed=signed)

    def read_bytes(self, n: int, index: int, sub: int, what: str,
                   timeout: float | None = None) -> bytes:
        """The raw bytes of one upload (expedited or segmented, e.g. 0x1008 device name)."""
        sdo = self.nodes[n].sdo
        t = self.sdo_timeout if timeout is None else timeout
        sdo.RESPONSE_TIMEOUT = t
        self._expect[n] = (index, sub)
        try:
            return bytes(sdo.upload(index, sub))
        except SdoAbortedError as exc:
            raise CommsError(f"node {n}: reading {what} (0x{index:04X}:{sub:02X}) refused: SDO "
                             f"abort 0x{exc.code:08X} ({cia402.sdo_abort_name(exc.code)})"
                             ) from exc
        except SdoCommunicationError as exc:
            raise self._comm_error(n, "read", index, sub, what, t, exc) from exc
        except can.CanError as exc:
            raise CommsError(f"node {n}: reading {what} (0x{index:04X}:{sub:02X}): CAN send "
                             f"failed: {exc}") from exc
        finally:
            self._expect[n] = None

    def write(self, n: int, index: int, sub: int, fmt: str, value: int, what: str,
              timeout: float | None = None) -> None:
        size, signed = _FMT[fmt]
        sdo = self.nodes[n].sdo
        t = self.sdo_timeout if timeout is None else timeout
        sdo.RESPONSE_TIMEOUT = t
        self._expect[n] = (index, sub)
        try:
            sdo.download(index, sub, int(value).to_bytes(size, "little", signed=signed))
        except SdoAbortedError as exc:
            raise CommsError(self.abort_line(n, index, sub, what, value, exc.code)) from exc
        except SdoCommunicationError as exc:
            raise self._comm_error(n, "write", index, sub, what, t, exc) from exc
        except can.CanError as exc:
            raise CommsError(f"node {n}: writing {what} (0x{index:04X}:{sub:02X}): CAN send "
                             f"failed: {exc}") from exc
        finally:
            self._expect[n] = None

    def abort_line(self, n: int, index: int, sub: int, what: str, value: int, code: int) -> str:
        line = (f"node {n}: {what} (0x{index:04X}:{sub:02X} = {value}) refused: SDO abort "
                f"0x{code:08X} ({cia402.sdo_abort_name(code)})")
        if index == cia402.OD_INTERPOLATION_PERIOD:
            d = self.cfg["drive"]
            rule = d["profiles"][d["profile"]]["period_rule"]
            hint = "accepts whole milliseconds only" if rule == "whole_ms" else "refuses it"
            line += (f"; drive.profile {d['profile']} {hint}, run.period_s is "
                     f"{self.cfg['run']['period_s'] * 1e3:g} ms")
        return line

    @staticmethod
    def _comm_error(n: int, op: str, index: int, sub: int, what: str, t: float,
                    exc: Exception) -> CommsError:
        if "No SDO response" in str(exc):
            return CommsTimeout(f"node {n}: no SDO answer to the {op} of {what} "
                                f"(0x{index:04X}:{sub:02X}) within {t:g} s")
        return CommsError(f"node {n}: SDO {op} of {what} (0x{index:04X}:{sub:02X}) failed: {exc}")

    # -- steps ----------------------------------------------------------------------------------

    def wait_up(self) -> None:
        """Every node booted, or is up already: a heartbeat, or an answer to an SDO ping (an
        initiate-upload of 0x1000 sent as a raw frame every ``PROBE_S``, so an unanswered ping
        leaves no canopen transfer, no client abort and no late answer behind)."""
        deadline = time.monotonic() + self.boot_timeout
        pending = list(self.layout.node_ids)
        last_probe = {n: -math.inf for n in pending}
        ping = bytes([0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0])
        m = self.monitor
        for n in pending:
            self._probe_answered[n] = False
            self._probing[n] = True
        try:
            while pending:
                for n in list(pending):
                    rep = self.reports[n]
                    if m.bootups[n]:
                        rep.detected_by = "boot-up"
                    elif m.count[n]:
                        rep.detected_by = f"heartbeat, {_NMT_NAMES.get(m.state[n] or 0)}"
                    elif self._probe_answered[n]:
                        rep.detected_by = "SDO answer"
                    else:
                        now = time.monotonic()
                        if now - last_probe[n] >= PROBE_S:
                            last_probe[n] = now
                            try:
                                self.link.send_checked(cia402.COB_SDO_RX + n, ping)
                            except can.CanError as exc:
                                raise CommsError(f"node {n}: SDO ping could not be sent: "
                                                 f"{exc}") from exc
                        continue
                    self._probing[n] = False
                    pending.remove(n)
                if not pending:
                    break
                if time.monotonic() >= deadline:
                    n = pending[0]
                    raise CommsTimeout(f"node {n}: no boot-up, heartbeat or SDO answer (device "
                                       f"type 0x1000) within can.boot_timeout_s "
                                       f"{self.boot_timeout:g} s")
                with m.cond:
                    m.cond.wait(min(0.02, max(0.0, deadline - time.monotonic())))
        finally:
            for n in self.layout.node_ids:
                self._probing[n] = False

    def check_identity(self, n: int) -> None:
        exp = self.cfg["can"]["identity"]
        rep = self.reports[n]
        rep.device_type = self.read(n, 0x1000, 0, "u32", "device type")
        if exp["device_type"] and rep.device_type != exp["device_type"]:
            raise CommsError(f"node {n}: device type 0x1000 is 0x{rep.device_type:08X}, "
                             f"can.identity.device_type expects 0x{exp['device_type']:08X}")
        ident = [self.read(n, cia402.OD_IDENTITY, s, "u32", name)
                 for s, name in ((1, "vendor id"), (2, "product code"), (3, "revision number"),
                                 (4, "serial number"))]
        rep.identity = (ident[0], ident[1], ident[2], ident[3])
        for s, key in ((1, "vendor_id"), (2, "product_code")):
            if exp[key] and ident[s - 1] != exp[key]:
                raise CommsError(f"node {n}: identity 0x1018:{s:02X} ({key.replace('_', ' ')}) "
                                 f"is 0x{ident[s - 1]:08X}, can.identity.{key} expects "
                                 f"0x{exp[key]:08X}")

    def nmt(self, n: int, command: int) -> int:
        """Send an NMT command to node ``n``; returns the heartbeat count before it."""
        before = self.monitor.count[n]
        try:
            self.nodes[n].nmt.send_command(command)
        except can.CanError as exc:
            raise CommsError(f"node {n}: NMT command 0x{command:02X} could not be sent: {exc}"
                             ) from exc
        return before

    def confirm_nmt(self, n: int, state: int, before: int) -> None:
        if self.cfg["drive"]["heartbeat_producer_ms"] <= 0:
            return  # no heartbeat to confirm with
        t = self.state_timeout + 2.0 * self.cfg["drive"]["heartbeat_producer_ms"] * 1e-3
        if not self.monitor.wait_state(n, state, before, t):
            seen = self.monitor.state[n]
            raise CommsTimeout(f"node {n}: heartbeat (0x{0x700 + n:03X}) does not show NMT "
                               f"{_NMT_NAMES[state]} within {t:g} s (last: "
                               f"{_NMT_NAMES.get(seen, seen) if seen is not None else 'none'})")

    def configure_pdo(self, n: int, spec: PdoSpec) -> None:
        name = f"{spec.direction.upper()}{spec.number}"
        comm, mp = spec.comm_index, spec.map_index
        cob = spec.cob_id(n)
        self.write(n, comm, 1, "u32", cob | cia402.PDO_COB_INVALID, f"{name} COB-ID (disable)")
        self.write(n, mp, 0, "u8", 0, f"{name} mapping count (clear)")
        for k, e in enumerate(spec.entries, start=1):
            self.write(n, mp, k, "u32", e.word, f"{name} mapping entry {k} (0x{e.index:04X})")
        self.write(n, mp, 0, "u8", len(spec.entries), f"{name} mapping count")
        self.write(n, comm, 2, "u8", spec.transmission, f"{name} transmission type")
        self.write(n, comm, 1, "u32", cob, f"{name} COB-ID (enable)")

    def disable_other_pdos(self, n: int) -> None:
        used = {("rpdo", s.number) for s in self.layout.rpdos} | \
               {("tpdo", s.number) for s in self.layout.tpdos}
        for direction, base in (("rpdo", cia402.OD_RPDO_COMM), ("tpdo", cia402.OD_TPDO_COMM)):
            for number in range(1, 5):
                if (direction, number) in used:
                    continue
                what = f"{direction.upper()}{number} COB-ID"
                try:
                    cob = self.read(n, base + number - 1, 1, "u32", what)
                except CommsError as exc:
                    if isinstance(exc, CommsTimeout):
                        raise
                    continue  # the drive has no such PDO
                if not cob & cia402.PDO_COB_INVALID:
                    self.write(n, base + number - 1, 1, "u32", cob | cia402.PDO_COB_INVALID,
                               what + " (disable)")

    def configure_heartbeat(self, n: int) -> None:
        d = self.cfg["drive"]
        self.write(n, cia402.OD_PRODUCER_HEARTBEAT, 0, "u16", d["heartbeat_producer_ms"],
                   "producer heartbeat time")
        value = (self.master_id << 16) | int(d["heartbeat_consumer_ms"])
        self.write(n, cia402.OD_CONSUMER_HEARTBEAT, 1, "u32", value,
                   f"consumer heartbeat time (master node {self.master_id})")

    def set_interpolation_period(self, n: int) -> None:
        period = float(self.cfg["run"]["period_s"])
        try:
            value, exp = interpolation_period(period)
        except ValueError as exc:
            raise self.cfg.error("run.period_s", str(exc)) from exc
        # index first, then the value: a drive checks the period when the value is written
        self.write(n, cia402.OD_INTERPOLATION_PERIOD, 2, "i8", exp,
                   f"interpolation period index (10^{exp} s)")
        self.write(n, cia402.OD_INTERPOLATION_PERIOD, 1, "u8", value,
                   f"interpolation period {period * 1e3:g} ms")

    def set_mode(self, n: int, mode: int = cia402.MODE_CST) -> None:
        self.write(n, cia402.OD_MODES_OF_OPERATION, 0, "i8", mode, "modes of operation")
        deadline = time.monotonic() + self.state_timeout
        while True:
            shown = self.read(n, cia402.OD_MODES_DISPLAY, 0, "i8", "modes of operation display")
            if shown == mode:
                return
            if time.monotonic() >= deadline:
                raise CommsError(f"node {n}: modes of operation display (0x6061) shows {shown}, "
                                 f"not {mode} ({cia402.Mode(mode).name.lower()}), "
                                 f"{self.state_timeout:g} s after writing 0x6060")
            time.sleep(0.001)

    def statusword(self, n: int) -> int:
        return self.read(n, cia402.OD_STATUSWORD, 0, "u16", "statusword")

    def drive_to(self, n: int, target: cia402.State) -> int:
        """Walk the CiA 402 machine of node ``n`` to ``target`` with SDO writes of 0x6040, each
        transition confirmed on 0x6041; returns the final statusword."""
        sw = self.statusword(n)
        for _ in range(8):
            state = cia402.decode_state(sw)
            if state is target:
                return sw
            cw = cia402.controlword_towards(state, target)
            if cw == cia402.CW_FAULT_RESET:
                # the reset acts on the 0 -> 1 edge of bit 7: a controlword without it first
                self.write(n, cia402.OD_CONTROLWORD, 0, "u16", cia402.CW_DISABLE_VOLTAGE,
                           "controlword")
            self.write(n, cia402.OD_CONTROLWORD, 0, "u16", cw, "controlword")
            deadline = time.monotonic() + self.state_timeout
            while True:
                new = self.statusword(n)
                if cia402.decode_state(new) is not state:
                    sw = new
                    break
                if time.monotonic() >= deadline:
                    raise CommsError(f"node {n}: statusword (0x6041) stays "
                                     f"{cia402.state_name(new)} {self.state_timeout:g} s after "
                                     f"controlword 0x{cw:04X}")
                time.sleep(0.001)
        raise CommsError(f"node {n}: statusword (0x6041) {cia402.state_name(sw)} did not reach "
                         f"{target.name} within 8 controlword steps")

    # -- whole sequences ------------------------------------------------------------------------

    def write_config(self, n: int) -> list[str]:
        """Write everything the configuration sets into node ``n`` (NMT pre-operational, identity
        checked): unused PDOs off, the PDO maps, heartbeat, 0x60C2, mode 10 (confirmed on 0x6061).
        Returns the steps done, for the report."""
        steps = []
        self.disable_other_pdos(n)
        for spec in self.layout.rpdos + self.layout.tpdos:
            self.configure_pdo(n, spec)
        steps.append("PDOs " + " ".join(
            f"{s.direction.upper()}{s.number}" for s in self.layout.rpdos + self.layout.tpdos))
        self.configure_heartbeat(n)
        d = self.cfg["drive"]
        steps.append(f"heartbeat {d['heartbeat_producer_ms']} ms, consumer "
                     f"{d['heartbeat_consumer_ms']} ms of master {self.master_id}")
        self.set_interpolation_period(n)
        steps.append(f"0x60C2 {self.cfg['run']['period_s'] * 1e3:g} ms")
        self.set_mode(n)
        steps.append("mode 10 (CST)")
        return steps

    def differences(self, n: int) -> list[Difference]:
        """Read back every object the configuration sets in node ``n`` (expected.py) and return
        the differences. A node that stops answering raises CommsTimeout; an object the drive
        refuses to read is a difference (unless optional and absent)."""
        out: list[Difference] = []
        for e in expected_objects(self.cfg, self.layout, n):
            try:
                value = self.read(n, e.index, e.sub, e.fmt, e.what)
            except CommsTimeout:
                raise
            except CommsError as exc:
                code = getattr(exc.__cause__, "code", None)
                if e.optional and code in (cia402.SDO_NO_OBJECT, cia402.SDO_NO_SUBINDEX):
                    continue
                problem = (f"SDO abort 0x{code:08X}, {cia402.sdo_abort_name(code)}"
                           if code is not None else str(exc).partition(": ")[2] or str(exc))
                out.append(Difference(n, e, None, problem))
                continue
            if not e.matches(value):
                out.append(Difference(n, e, value))
        return out

    def prepare_nodes(self) -> None:
        """Every node up, its identity checked, NMT pre-operational."""
        self.wait_up()
        for n in self.layout.node_ids:
            # pre-operational first: a node left NMT-stopped (by an earlier run) answers its
            # heartbeat but no SDO until then; the NMT command moves nothing
            self.nmt(n, cia402.NMT_PRE_OPERATIONAL)
            self.check_identity(n)

    def configure_all(self) -> None:
        """Everything up to NMT operational (the drives' power stages stay off)."""
        self.prepare_nodes()
        for n in self.layout.node_ids:
            self.reports[n].steps += self.write_config(n)
        self.start_all()

    def verify_all(self) -> None:
        """``can.commissioning: verify``: the same nodes and identities, but every object is
        read back instead of written; any difference refuses (:class:`DriveConfigMismatch`,
        one line: the first difference and a count). Leaves the nodes pre-operational."""
        self.prepare_nodes()
        diffs: list[Difference] = []
        for n in self.layout.node_ids:
            found = self.differences(n)
            diffs += found
            self.reports[n].steps.append(
                f"{len(expected_objects(self.cfg, self.layout, n))} objects verified"
                if not found else f"{len(found)} difference(s)")
        if diffs:
            raise DriveConfigMismatch(diffs)

    def start_all(self) -> None:
        """NMT operational, each node confirmed by its heartbeat."""
        # every command first, then every confirmation: the nodes' next heartbeats come in
        # parallel (one heartbeat period in all, not one per node)
        before = {n: self.nmt(n, cia402.NMT_START) for n in self.layout.node_ids}
        for n in self.layout.node_ids:
            self.confirm_nmt(n, cia402.HB_OPERATIONAL, before[n])
            self.reports[n].steps.append("NMT operational")

    def enable_all(self) -> dict[int, int]:
        """All drives to operation enabled; returns each node's statusword."""
        out = {}
        for n in self.layout.node_ids:
            out[n] = self.drive_to(n, cia402.State.OPERATION_ENABLED)
            self.reports[n].statusword = out[n]
        return out

    def disable_all(self, quick_stop: bool = False) -> list[str]:
        """Best effort on every node (errors collected, not raised): quick stop or disable
        operation, then shutdown (power stage off)."""
        problems = []
        for n in self.layout.node_ids:
            try:
                sw = self.statusword(n)
                state = cia402.decode_state(sw)
                if state is cia402.State.OPERATION_ENABLED:
                    cw = cia402.CW_QUICK_STOP if quick_stop else cia402.CW_DISABLE_OPERATION
                    self.write(n, cia402.OD_CONTROLWORD, 0, "u16", cw, "controlword")
                if state not in (cia402.State.FAULT, cia402.State.FAULT_REACTION_ACTIVE):
                    self.write(n, cia402.OD_CONTROLWORD, 0, "u16",
                               cia402.CW_DISABLE_VOLTAGE if quick_stop else cia402.CW_SHUTDOWN,
                               "controlword")
            except CommsError as exc:
                problems.append(str(exc))
        return problems

    def stop_all(self) -> list[str]:
        problems = []
        for n in self.layout.node_ids:
            try:
                self.nmt(n, cia402.NMT_STOP)
            except CommsError as exc:
                problems.append(str(exc))
        return problems
