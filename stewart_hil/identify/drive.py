"""The protocol's drive over CAN: one CiA 402 node in cyclic synchronous velocity (mode 9).

Built from the master's own pieces (``stewart_hil.bus``): the :class:`CanLink` (one send path,
one reader, canopen fed by hand), the :class:`Commissioner` steps (boot-up, identity, NMT, the
PDO map of ``identify.pdo``, heartbeat, interpolation period ``identify.period_s``, mode 9, the
402 machine to operation enabled, each with its timeout and one-line error), the precompiled PDO
codecs, the bus budget and the CAN log. The hot path per SYNC: target velocity (0x60FF, counts/s
via :class:`Scaling`) into RPDO1, SYNC, wait for the TPDOs (position 0x6064 + velocity 0x606C,
torque actual 0x6077 + statusword 0x6041), convert once to SI.

The protocol's view of the configuration (:func:`protocol_config`) is the validated
configuration with ``can.node_ids`` narrowed to the drive under test, ``can.pdo`` replaced by
``identify.pdo`` and ``run.period_s`` by ``identify.period_s``: the rig and the commissioning then
see exactly one node, its map and its period.
"""

from __future__ import annotations

import copy
import logging
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import can
import numpy as np

from stewart_hil import cia402
from stewart_hil.bus.budget import check_budget, compute_budget
from stewart_hil.bus.commission import Commissioner, HeartbeatMonitor
from stewart_hil.bus.link import CanLink, open_bus
from stewart_hil.bus.pdo import (
    SYNC_COB_ID,
    PdoLayout,
    RpdoPacker,
    RxTable,
    TpdoDecoder,
    clamp_raw,
    command_table,
)
from stewart_hil.bus.trace import Recorder
from stewart_hil.config.loader import Config
from stewart_hil.errors import CommsError, CommsTimeout
from stewart_hil.identify.runner import Sample
from stewart_hil.units import Scaling

if TYPE_CHECKING:
    from stewart_hil.runtime.pacing import Pacer

logger = logging.getLogger(__name__)

#: (direction, object) pairs the protocol's PDO map must carry synchronously
REQUIRED = (("rpdo", cia402.OD_TARGET_VELOCITY), ("tpdo", cia402.OD_POSITION_ACTUAL),
            ("tpdo", cia402.OD_VELOCITY_ACTUAL), ("tpdo", cia402.OD_TORQUE_ACTUAL),
            ("tpdo", cia402.OD_STATUSWORD))


def protocol_config(cfg: Config) -> Config:
    """The configuration as the protocol's drive and rig see it (one node, ``identify.pdo``,
    ``identify.period_s``). Every value comes from the validated ``cfg``."""
    data = copy.deepcopy(cfg.data)
    ident = data["identify"]
    node = data["can"]["node_ids"][ident["node_index"]]
    data["can"]["node_ids"] = [node]
    data["can"]["pdo"] = copy.deepcopy(ident["pdo"])
    data["run"]["period_s"] = ident["period_s"]
    sources = dict(cfg.sources)
    for key in ("can.node_ids", "can.pdo", "run.period_s"):
        sources[key] = cfg.source_of("identify")
    return Config(data, sources, cfg.root)


def layout_for(pcfg: Config) -> PdoLayout:
    return PdoLayout.from_config(pcfg, key="identify.pdo", require=REQUIRED)


def _stderr(line: str) -> None:
    print(line, file=sys.stderr)


class VelocityDrive:
    """One drive in mode 9 behind a python-can bus; implements the runner's ``CylinderIO``.

    ``bus``: an open bus (kept open), or None to open ``can.interface``/``can.channel``.
    ``pacer``: None for lockstep (each cycle waits for the TPDOs, as fast as the drive answers),
    or a :class:`~stewart_hil.runtime.pacing.Pacer` to send SYNC at the protocol period (a real
    drive's SYNC watchdog runs on its own clock)."""

    #: SYNC cycles sent before the drive is enabled
    PRE_SYNCS = 3

    def __init__(self, cfg: Config, bus: can.BusABC | None = None,
                 log_path: str | Path | None = None, pacer: "Pacer | None" = None,
                 echo: Callable[[str], None] | None = _stderr) -> None:
        self.cfg = protocol_config(cfg)
        pcfg = self.cfg
        self.layout = layout_for(pcfg)
        self.node = self.layout.node_ids[0]
        self.budget = compute_budget(pcfg, self.layout)
        self.scaling = Scaling.from_config(pcfg)
        self.timeout = float(pcfg["identify"]["tpdo_timeout_s"])
        self.pacer = pacer
        self._echo = echo or (lambda line: None)
        self._bus_given = bus
        self._bus: can.BusABC | None = None
        self._log_path = log_path
        self.recorder: Recorder | None = None
        self.link: CanLink | None = None
        self.commissioner: Commissioner | None = None
        self.monitor = HeartbeatMonitor(self.layout.node_ids)
        self._rx = RxTable(self.layout)
        self._cmd = command_table(self.layout)
        self._expected = len(self.layout.sync_tpdos)
        self._fresh = 0
        self._cycle = 0
        self._sync_packers: list[RpdoPacker] = []
        self._event_packers: list[RpdoPacker] = []
        self._fault: str | None = None
        self._enabled = False
        self._closed = False
        self.late_cycles = 0
        vel_code = next(e.code for s in self.layout.rpdos for e in s.entries
                        if e.index == cia402.OD_TARGET_VELOCITY)
        self._vel_code = vel_code

    # -- CylinderIO ---------------------------------------------------------------------------
    def start(self) -> Sample:
        for line in self.budget.lines():
            self._echo(line)
        warning = check_budget(self.cfg, self.budget)
        if warning:
            self._echo(warning)
        c = self.cfg["can"]
        n = self.node
        try:
            self._bus = self._bus_given if self._bus_given is not None else open_bus(self.cfg)
            path = self._log_path or Path(self.cfg["run"]["out_dir"]) / \
                f"identify-can-{time.strftime('%Y%m%d-%H%M%S')}"
            self.recorder = Recorder(path, c["log_format"], str(c["channel"]),
                                     float(c["log_flush_s"]))
            self.link = CanLink(self._bus, self.recorder)
            self._install()
            self.link.start_reader()
            com = self.commissioner = Commissioner(self.link, self.cfg, self.layout, self.monitor)
            self.link.start_heartbeat(int(c["master_node_id"]),
                                      self.cfg["drive"]["master_heartbeat_ms"] * 1e-3)
            com.wait_up()
            com.check_identity(n)
            com.nmt(n, cia402.NMT_PRE_OPERATIONAL)
            com.disable_other_pdos(n)
            for spec in self.layout.rpdos + self.layout.tpdos:
                com.configure_pdo(n, spec)
            com.configure_heartbeat(n)
            com.set_interpolation_period(n)
            com.set_mode(n, cia402.MODE_CSV)
            before = com.nmt(n, cia402.NMT_START)
            com.confirm_nmt(n, cia402.HB_OPERATIONAL, before)
            rep = com.reports[n]
            pdos = " ".join(s.describe() for s in self.layout.rpdos + self.layout.tpdos)
            period_ms = self.cfg["run"]["period_s"] * 1e3
            rep.steps += [f"PDOs {pdos}", f"0x60C2 {period_ms:g} ms", "mode 9 (CSV)",
                          "NMT operational"]
            self._echo(rep.line())
            # A few SYNCs with the power stage off: the drive samples its encoder (an emulated
            # drive knows its position only from a SYNC on), and velocity 0 is latched before
            # the power stage comes on.
            self.link.enter_cyclic()
            for _ in range(self.PRE_SYNCS):
                self.cycle(0.0)
            self.link.leave_cyclic()
            com.drive_to(n, cia402.State.OPERATION_ENABLED)
            self._enabled = True
            tab = self._cmd.get(cia402.OD_CONTROLWORD)
            if tab is not None:
                tab[0] = cia402.CW_ENABLE_OPERATION_CMD
            self.link.enter_cyclic()
        except BaseException:
            self._teardown()
            raise
        if self.pacer is not None:
            self.pacer.start()
        return self.cycle(0.0)

    def cycle(self, velocity_mps: float) -> Sample:
        link = self.link
        if link is None:
            raise CommsError("the protocol's drive is not started")
        if self.pacer is not None:
            _, late = self.pacer.wait()
            if late > 0.5 * self.pacer.period:
                self.late_cycles += 1
        self._set_velocity(velocity_mps)
        send = link.send
        for p in self._sync_packers:
            send(p.cob_id, p.data())
        self._cycle += 1
        self._fresh = 0
        send(SYNC_COB_ID, b"")
        if not self._wait(self.timeout):
            raise CommsTimeout(f"node {self.node}: {self._expected - self._fresh} of "
                               f"{self._expected} synchronous TPDOs missing "
                               f"{self.timeout:g} s after SYNC {self._cycle} "
                               f"(identify.tpdo_timeout_s)")
        link.pump(0.0)
        v = self._rx.values
        sc = self.scaling
        pos = v[cia402.OD_POSITION_ACTUAL][0]
        vel = v[cia402.OD_VELOCITY_ACTUAL][0]
        trq = v[cia402.OD_TORQUE_ACTUAL][0]
        sw = v[cia402.OD_STATUSWORD][0]
        fault = self._fault
        if fault is None and sw & cia402.SW_FAULT:
            fault = self._fault = f"node {self.node}: statusword {cia402.state_name(sw)}"
        return Sample(length_m=float(sc.counts_to_length(pos)),
                      velocity_mps=float(sc.counts_per_s_to_velocity(vel)),
                      force_n=float(sc.permille_to_force(trq)), torque_permille=int(trq),
                      statusword=int(sw), fault=fault)

    def stop(self) -> list[str]:
        if self._closed:
            return []
        self._closed = True
        return self._teardown()

    def __enter__(self) -> "VelocityDrive":
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- internals ----------------------------------------------------------------------------
    def _set_velocity(self, velocity_mps: float) -> None:
        if not np.isfinite(velocity_mps):
            velocity_mps = 0.0
        raw = int(self.scaling.velocity_to_counts_per_s(velocity_mps))
        self._cmd[cia402.OD_TARGET_VELOCITY][0] = clamp_raw(self._vel_code, raw)

    def _wait(self, timeout: float) -> bool:
        assert self.link is not None
        recv = self.link.bus.recv
        dispatch = self.link.dispatch
        deadline = time.perf_counter() + timeout
        while self._fresh < self._expected:
            rest = deadline - time.perf_counter()
            if rest <= 0:
                return False
            msg = recv(rest)
            if msg is None:
                return False
            dispatch(msg)
        return True

    def _install(self) -> None:
        link = self.link
        assert link is not None
        n = self.node
        for spec in self.layout.tpdos:
            dec = TpdoDecoder(spec, n, 0, self._rx)
            link.set_fast(dec.cob_id, dec.length,
                          self._sync_handler(dec) if spec.synchronous else dec.decode)
        for spec in self.layout.rpdos:
            p = RpdoPacker(spec, n, 0, self._cmd)
            (self._sync_packers if spec.synchronous else self._event_packers).append(p)
        link.watch(cia402.COB_EMCY + n, self._on_emcy)
        link.watch(cia402.COB_HEARTBEAT + n, self._on_heartbeat)

    def _on_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        self.monitor.on_frame(can_id, data, timestamp)
        if self._enabled and len(data) == 1 and data[0] & 0x7F == cia402.HB_BOOTUP \
                and self._fault is None:
            self._fault = f"node {self.node}: unexpected boot-up (the drive reset)"

    def _sync_handler(self, dec: TpdoDecoder) -> Callable[[bytearray], None]:
        decode = dec.decode
        cob = dec.cob_id
        stamp = self._rx.stamp

        def on_tpdo(data: bytearray) -> None:
            decode(data)
            if stamp[cob] != self._cycle:
                stamp[cob] = self._cycle
                self._fresh += 1

        return on_tpdo

    def _on_emcy(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) < 3:
            return
        code = data[0] | data[1] << 8
        if code != cia402.EMCY_NO_ERROR and self._fault is None:
            self._fault = (f"node {self.node}: EMCY 0x{code:04X} ({cia402.emcy_name(code)}), "
                           f"error register 0x{data[2]:02X}")

    def _teardown(self) -> list[str]:
        problems: list[str] = []
        link, com = self.link, self.commissioner
        try:
            if link is not None and link.cyclic:
                link.leave_cyclic()
            if com is not None and self._enabled:
                problems += com.disable_all(quick_stop=False)
                self._enabled = False
            if com is not None:
                problems += com.stop_all()
        except Exception as exc:  # never let shutdown mask the log and bus closing
            problems.append(f"shutdown: {exc}")
        finally:
            if link is not None:
                link.close()
            if self.recorder is not None:
                try:
                    self.recorder.close()
                except OSError as exc:
                    problems.append(str(exc))
            if self._bus is not None and self._bus_given is None:
                self._bus.shutdown()
            self._bus = None
        for p in problems:
            logger.warning("%s", p)
        return problems

    @property
    def cycles(self) -> int:
        """SYNCs sent so far."""
        return self._cycle

    @property
    def log_path(self) -> Path | None:
        return self.recorder.path if self.recorder is not None else None

    def info(self) -> dict[str, Any]:
        return {"node": self.node, "bus_load": round(self.budget.fraction, 4),
                "cycles": self._cycle, "late_cycles": self.late_cycles,
                "counters": self.link.counters.as_dict() if self.link is not None else {}}
