"""Worst-case CAN bus time per control cycle, from the active PDO maps, bit rate and period.

Classical CAN, 11-bit identifiers: a frame with n data bytes takes at most
``47 + 8 n + floor((34 + 8 n - 1) / 4)`` bit times, bit stuffing and interframe space included
(design notes, section 5). At 1 Mbit/s one bit is 1 us: SYNC 55 us, a 2-byte PDO 75 us, 4 bytes
95 us, 8 bytes 135 us. The cycle budget counts what a worst-case cycle carries: the SYNC, every
synchronous RPDO and every synchronous TPDO of every node (a PDO with transmission type n > 1 is
sent every n-th SYNC, but some cycle carries it; so it counts fully). Event-driven PDOs and
heartbeats are not tied to the cycle; they are listed separately as a note.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from stewart_hil.bus.pdo import PdoLayout

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config


def frame_bits(n_bytes: int) -> int:
    """Worst-case bit times of a classical CAN frame with an 11-bit id and ``n_bytes`` data."""
    if not 0 <= n_bytes <= 8:
        raise ValueError(f"a classical CAN frame carries 0..8 data bytes, not {n_bytes}")
    return 47 + 8 * n_bytes + (34 + 8 * n_bytes - 1) // 4


@dataclass(frozen=True)
class BudgetLine:
    what: str
    count: int          # frames per cycle (or per note period)
    bytes: int          # data bytes of each
    bits: int           # total bit times of the line

    def time_s(self, bitrate: int) -> float:
        return self.bits / bitrate


@dataclass(frozen=True)
class Budget:
    bitrate: int
    period_s: float
    cycle: tuple[BudgetLine, ...]
    notes: tuple[str, ...] = field(default=())

    @property
    def bits_per_cycle(self) -> int:
        return sum(line.bits for line in self.cycle)

    @property
    def time_per_cycle_s(self) -> float:
        return self.bits_per_cycle / self.bitrate

    @property
    def fraction(self) -> float:
        """Worst-case bus time per cycle as a fraction of the period."""
        return self.time_per_cycle_s / self.period_s

    def lines(self) -> list[str]:
        """The budget as printed at start (one table, then the notes)."""
        out = [f"CAN bus budget at {self.bitrate / 1e3:g} kbit/s, period "
               f"{self.period_s * 1e3:.3g} ms (worst case, stuffing included):"]
        for line in self.cycle:
            out.append(f"  {line.what:<34} {line.count:>2} x {line.bytes} B "
                       f"{line.time_s(self.bitrate) * 1e6:8.1f} us")
        out.append(f"  {'total per cycle':<34}        "
                   f"{self.time_per_cycle_s * 1e6:8.1f} us = {self.fraction * 100:.1f} % "
                   f"of the period")
        out.extend(f"  note: {n}" for n in self.notes)
        return out


def compute_budget(cfg: "Config", layout: PdoLayout | None = None) -> Budget:
    """The bus budget of the configured layout (``can.pdo``), ``can.bitrate`` and
    ``run.period_s``."""
    layout = layout or PdoLayout.from_config(cfg)
    bitrate = int(cfg["can"]["bitrate"])
    period = float(cfg["run"]["period_s"])
    n_nodes = len(layout.node_ids)
    cycle = [BudgetLine("SYNC (0x080)", 1, 0, frame_bits(0))]
    notes: list[str] = []
    for spec in layout.rpdos + layout.tpdos:
        if spec.synchronous:
            every = "" if spec.transmission <= 1 else f", every {spec.transmission}th SYNC"
            cycle.append(BudgetLine(f"{spec.direction.upper()}{spec.number} sync{every}",
                                    n_nodes, spec.length, n_nodes * frame_bits(spec.length)))
        else:
            us = frame_bits(spec.length) / bitrate * 1e6
            notes.append(f"{spec.direction.upper()}{spec.number} is event driven "
                         f"({spec.length} B, {us:.0f} us per frame, on change only)")
    d = cfg["drive"]
    hb_bits = frame_bits(1)
    load = 0.0
    if d["heartbeat_producer_ms"] > 0:
        load += n_nodes * hb_bits / bitrate / (d["heartbeat_producer_ms"] * 1e-3)
    if d["master_heartbeat_ms"] > 0:
        load += hb_bits / bitrate / (d["master_heartbeat_ms"] * 1e-3)
    notes.append(f"heartbeats ({n_nodes} drives every {d['heartbeat_producer_ms']} ms, master "
                 f"every {d['master_heartbeat_ms']} ms): {load * 100:.2f} % of the bus on average")
    return Budget(bitrate, period, tuple(cycle), tuple(notes))


def check_budget(cfg: "Config", budget: Budget) -> str | None:
    """Refuse (one-line ConfigError) above ``can.budget_refuse``; return a warning line above
    ``can.budget_warn``, else None."""
    c = cfg["can"]
    f = budget.fraction
    summary = (f"{budget.time_per_cycle_s * 1e6:.0f} us per cycle = {f * 100:.1f} % of the "
               f"{budget.period_s * 1e3:.3g} ms period at {budget.bitrate / 1e3:g} kbit/s")
    if f > c["budget_refuse"]:
        raise cfg.error("can.pdo", f"bus load {summary} exceeds can.budget_refuse "
                                   f"{c['budget_refuse'] * 100:.0f} %: refusing to start "
                                   f"(slim the PDO maps, raise can.bitrate or run.period_s)")
    if f > c["budget_warn"]:
        return f"warning: bus load {summary} exceeds can.budget_warn {c['budget_warn'] * 100:.0f} %"
    return None
