"""The PDO layout from ``config/can.yaml`` and the precompiled byte codecs of the hot path.

Commissioning writes exactly this layout into each drive (0x1400/0x1600 RPDO, 0x1800/0x1A00 TPDO);
the cyclic path then packs and unpacks the frame bytes with one precompiled :class:`struct.Struct`
per PDO, never through canopen's per-variable API (4-5 us per value there, 0.1 us here).

Layout terms: a *PDO spec* is one entry of ``can.pdo.rpdo`` / ``can.pdo.tpdo`` (number, COB-ID
base, transmission type, mapped entries); it is instantiated once per node with COB-ID
``cob_base + node_id``. Transmission types 0-240 are synchronous (sent on / applied at SYNC), 254 and
255 are event driven (sent on change).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from stewart_hil import cia402

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config

# Data types of the CiA 301/402 objects a PDO may carry: struct code per object. These are fixed by
# the profile (CiA 402 defines 0x6064 as INTEGER32, 0x6071 as INTEGER16, ...), so the master does
# not need the drive's EDS to decode its own mapping.
_TYPES: dict[int, str] = {
    cia402.OD_ERROR_REGISTER: "B",
    cia402.OD_ERROR_CODE: "H",
    cia402.OD_CONTROLWORD: "H",
    cia402.OD_STATUSWORD: "H",
    cia402.OD_MODES_OF_OPERATION: "b",
    cia402.OD_MODES_DISPLAY: "b",
    0x6062: "i",                          # position demand value
    0x6063: "i",                          # position actual internal value
    cia402.OD_POSITION_ACTUAL: "i",
    cia402.OD_VELOCITY_ACTUAL: "i",
    cia402.OD_TARGET_TORQUE: "h",
    cia402.OD_TORQUE_DEMAND: "h",
    cia402.OD_TORQUE_ACTUAL: "h",
    0x6078: "h",                          # current actual value
    0x607A: "i",                          # target position
    cia402.OD_FOLLOWING_ERROR_ACTUAL: "i",
    cia402.OD_TARGET_VELOCITY: "i",
}
_BITS = {"b": 8, "B": 8, "h": 16, "H": 16, "i": 32, "I": 32}

SYNC_COB_ID = cia402.COB_SYNC


def is_synchronous(transmission: int) -> bool:
    """Transmission types 0-240 are SYNC driven (CiA 301)."""
    return 0 <= transmission <= cia402.PDO_TYPE_SYNC_MAX


@dataclass(frozen=True)
class Entry:
    index: int
    subindex: int
    bits: int
    code: str  # struct code

    @property
    def word(self) -> int:
        """The mapping-parameter value (0x16xx/0x1Axx sub 1..8)."""
        return cia402.pdo_mapping_entry(self.index, self.subindex, self.bits)


@dataclass(frozen=True)
class PdoSpec:
    """One PDO of the layout (direction ``"rpdo"`` master -> drive, ``"tpdo"`` drive -> master)."""

    direction: str
    number: int
    cob_base: int
    transmission: int
    entries: tuple[Entry, ...]

    @property
    def synchronous(self) -> bool:
        return is_synchronous(self.transmission)

    @property
    def length(self) -> int:
        """Data bytes of the frame."""
        return sum(e.bits for e in self.entries) // 8

    @property
    def struct(self) -> struct.Struct:
        return struct.Struct("<" + "".join(e.code for e in self.entries))

    @property
    def comm_index(self) -> int:
        base = cia402.OD_RPDO_COMM if self.direction == "rpdo" else cia402.OD_TPDO_COMM
        return base + self.number - 1

    @property
    def map_index(self) -> int:
        base = cia402.OD_RPDO_MAP if self.direction == "rpdo" else cia402.OD_TPDO_MAP
        return base + self.number - 1

    def cob_id(self, node_id: int) -> int:
        return self.cob_base + node_id

    def maps(self, index: int) -> bool:
        return any(e.index == index for e in self.entries)

    def describe(self) -> str:
        objs = "+".join(f"0x{e.index:04X}" for e in self.entries)
        kind = "sync" if self.synchronous else "event"
        return (f"{self.direction.upper()}{self.number} 0x{self.cob_base:03X}+id {objs} "
                f"{self.length} B {kind} (type {self.transmission})")


@dataclass(frozen=True)
class PdoLayout:
    """The active PDO maps: the same for every node."""

    rpdos: tuple[PdoSpec, ...]
    tpdos: tuple[PdoSpec, ...]
    node_ids: tuple[int, ...]

    @staticmethod
    def from_config(cfg: "Config", key: str = "can.pdo",
                    require: tuple[tuple[str, int], ...] = (
                        ("rpdo", cia402.OD_TARGET_TORQUE), ("tpdo", cia402.OD_POSITION_ACTUAL))
                    ) -> "PdoLayout":
        """Read and check the layout under ``key`` (default ``can.pdo``; another tool may keep its
        own, e.g. a velocity-mode layout). ``require``: (direction, object) pairs that some
        synchronous PDO must map. Any inconsistency is a one-line ConfigError."""
        c = cfg["can"]
        pdo_cfg = cfg.get(key)
        node_ids = tuple(int(n) for n in c["node_ids"])
        master = int(c["master_node_id"])
        if master in node_ids:
            raise cfg.error("can.master_node_id", f"the master's node id {master} is also a "
                                                  f"drive's (can.node_ids)")
        specs: dict[str, list[PdoSpec]] = {"rpdo": [], "tpdo": []}
        cob_ids: dict[int, str] = {SYNC_COB_ID: "SYNC"}
        for direction in ("rpdo", "tpdo"):
            numbers: set[int] = set()
            for i, raw in enumerate(pdo_cfg[direction]):
                k = f"{key}.{direction}.{i}"
                spec = _spec(cfg, k, direction, raw)
                if spec.number in numbers:
                    raise cfg.error(k + ".number", f"{direction.upper()}{spec.number} is "
                                                   f"given twice")
                numbers.add(spec.number)
                for n in node_ids:
                    cob = spec.cob_id(n)
                    if cob > 0x7FF:
                        raise cfg.error(k + ".cob_base", f"COB-ID 0x{cob:X} of node {n} is "
                                                         f"not an 11-bit id")
                    if cob in cob_ids:
                        raise cfg.error(k + ".cob_base", f"COB-ID 0x{cob:03X} of node {n} "
                                                         f"collides with {cob_ids[cob]}")
                    cob_ids[cob] = f"{direction.upper()}{spec.number} of node {n}"
                specs[direction].append(spec)
        for n in node_ids + (master,):  # the pre-defined service ids must stay free
            for base, name in ((cia402.COB_EMCY, "EMCY"), (cia402.COB_SDO_TX, "SDO"),
                               (cia402.COB_SDO_RX, "SDO"), (cia402.COB_HEARTBEAT, "heartbeat")):
                if base + n in cob_ids:
                    raise cfg.error(key, f"{cob_ids[base + n]} uses COB-ID 0x{base + n:03X}, "
                                         f"the {name} id of node {n}")
        layout = PdoLayout(tuple(specs["rpdo"]), tuple(specs["tpdo"]), node_ids)
        for direction, obj in require:
            pool = layout.rpdos if direction == "rpdo" else layout.tpdos
            if not any(s.maps(obj) and s.synchronous for s in pool):
                raise cfg.error(f"{key}.{direction}", f"no synchronous {direction.upper()} maps "
                                                      f"0x{obj:04X}")
        for obj in (cia402.OD_TARGET_TORQUE, cia402.OD_TARGET_VELOCITY, cia402.OD_CONTROLWORD):
            if sum(s.maps(obj) for s in layout.rpdos) > 1:
                raise cfg.error(f"{key}.rpdo", f"0x{obj:04X} is mapped into more than one RPDO")
        return layout

    @property
    def sync_rpdos(self) -> tuple[PdoSpec, ...]:
        return tuple(s for s in self.rpdos if s.synchronous)

    @property
    def sync_tpdos(self) -> tuple[PdoSpec, ...]:
        return tuple(s for s in self.tpdos if s.synchronous)

    def tpdo_maps(self, index: int) -> bool:
        return any(s.maps(index) for s in self.tpdos)

    def describe(self) -> list[str]:
        return [s.describe() for s in self.rpdos + self.tpdos]


def _spec(cfg: "Config", key: str, direction: str, raw: dict[str, Any]) -> PdoSpec:
    for k in ("number", "cob_base", "transmission", "entries"):
        if k not in raw:
            raise cfg.error(key, f"missing key {k}")
    number = int(raw["number"])
    if not 1 <= number <= 512:
        raise cfg.error(key + ".number", f"PDO number {number} outside 1..512")
    tt = int(raw["transmission"])
    if 241 <= tt <= 253:
        raise cfg.error(key + ".transmission", f"transmission type {tt} is reserved (CiA 301)")
    entries = []
    for j, e in enumerate(raw["entries"]):
        ekey = f"{key}.entries.{j}"
        if not (isinstance(e, list) and len(e) == 3 and all(isinstance(v, int) for v in e)):
            raise cfg.error(ekey, "expected [index, subindex, bits]")
        index, sub, bits = e
        code = _TYPES.get(index)
        if code is None:
            raise cfg.error(ekey, f"object 0x{index:04X} cannot be mapped (known: "
                                  f"{', '.join(f'0x{i:04X}' for i in sorted(_TYPES))})")
        if bits != _BITS[code]:
            raise cfg.error(ekey, f"object 0x{index:04X} has {_BITS[code]} bits, not {bits}")
        if sub != 0:
            raise cfg.error(ekey, f"object 0x{index:04X} has no sub-index {sub}")
        entries.append(Entry(index, sub, bits, code))
    if not entries:
        raise cfg.error(key + ".entries", "a PDO must map at least one object")
    if len(entries) > 8 or sum(e.bits for e in entries) > 64:
        raise cfg.error(key + ".entries", "more than 8 bytes (classical CAN frame)")
    return PdoSpec(direction, number, int(raw["cob_base"]), tt, tuple(entries))


# ------------------------------------------------------------------------------------------------
# Codecs: per node and PDO, a Struct plus the object slots its fields come from / go to.


class RxTable:
    """Raw received object values per leg: ``values[index][leg]`` (ints), plus per-leg cycle
    stamps of the synchronous TPDOs. Written by the receive dispatch, read by ``read()``."""

    def __init__(self, layout: PdoLayout) -> None:
        n = len(layout.node_ids)
        self.values: dict[int, list[int]] = {}
        for spec in layout.tpdos:
            for e in spec.entries:
                self.values.setdefault(e.index, [0] * n)
        #: per sync TPDO (by COB-ID) the cycle it last arrived in (-1: never)
        self.stamp: dict[int, int] = {}
        #: per leg the COB-IDs of its sync TPDOs
        self.leg_sync_cobs: list[list[int]] = [[] for _ in range(n)]
        for i, node in enumerate(layout.node_ids):
            for spec in layout.sync_tpdos:
                self.stamp[spec.cob_id(node)] = -1
                self.leg_sync_cobs[i].append(spec.cob_id(node))


class TpdoDecoder:
    """Unpacks one node's TPDO into an :class:`RxTable` (one ``unpack`` and a few list writes)."""

    __slots__ = ("cob_id", "length", "unpack", "targets", "leg", "synchronous", "node_id",
                 "single")

    def __init__(self, spec: PdoSpec, node_id: int, leg: int, table: RxTable) -> None:
        self.cob_id = spec.cob_id(node_id)
        self.node_id = node_id
        self.leg = leg
        self.length = spec.length
        self.unpack = spec.struct.unpack
        self.synchronous = spec.synchronous
        self.targets = tuple(table.values[e.index] for e in spec.entries)
        self.single = self.targets[0] if len(self.targets) == 1 else None

    def decode(self, data: bytes | bytearray) -> None:
        vals = self.unpack(data)
        leg = self.leg
        if self.single is not None:
            self.single[leg] = vals[0]
        else:
            for target, v in zip(self.targets, vals):
                target[leg] = v


class RpdoPacker:
    """Packs one node's RPDO from the command table ``commands[index][leg]``."""

    __slots__ = ("cob_id", "pack", "sources", "leg", "synchronous", "node_id", "spec")

    def __init__(self, spec: PdoSpec, node_id: int, leg: int,
                 commands: dict[int, list[int]]) -> None:
        self.spec = spec
        self.cob_id = spec.cob_id(node_id)
        self.node_id = node_id
        self.leg = leg
        self.pack = spec.struct.pack
        self.synchronous = spec.synchronous
        self.sources = tuple(commands[e.index] for e in spec.entries)

    def data(self) -> bytes:
        leg = self.leg
        return self.pack(*[src[leg] for src in self.sources])


def command_table(layout: PdoLayout) -> dict[int, list[int]]:
    """The master's raw command values per mapped RPDO object and leg (all zero)."""
    n = len(layout.node_ids)
    table: dict[int, list[int]] = {}
    for spec in layout.rpdos:
        for e in spec.entries:
            table.setdefault(e.index, [0] * n)
    return table


def clamp_raw(code: str, value: int) -> int:
    """Clip an integer into the range of a struct code (the wire type)."""
    bits = _BITS[code]
    if code.islower():
        lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    else:
        lo, hi = 0, (1 << bits) - 1
    return min(max(int(value), lo), hi)
