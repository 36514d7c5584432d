"""PDO channels of the emulated drive: configuration rules (CiA 301) and the compiled hot path.

A :class:`Pdo` is compiled from its communication (0x14xx/0x18xx) and mapping (0x16xx/0x1Axx)
parameters into one precompiled :class:`struct.Struct` plus, for a TPDO, an ``attrgetter`` over the
drive's live attributes, for an RPDO one setter per entry. Nothing is allocated per frame beyond
the packed bytes.
"""

from __future__ import annotations

import operator
import struct
from typing import Any, Callable

from drives.cia402.od import Dictionary, SdoAbort
from stewart_hil import cia402

#: CAN identifiers a PDO may not use (CiA 301 table "restricted CAN-IDs").
_RESTRICTED = ((0x000, 0x000), (0x001, 0x07F), (0x101, 0x180), (0x581, 0x5FF), (0x601, 0x67F),
               (0x6E0, 0x6FF), (0x701, 0x77F), (0x780, 0x7FF))

RPDO_TYPES = frozenset(range(0, 241)) | {254, 255}
TPDO_TYPES = frozenset(range(0, 241)) | {254, 255}   # 252/253 (RTR only) not supported


def restricted_cob(cob: int) -> bool:
    return any(lo <= cob <= hi for lo, hi in _RESTRICTED)


class Pdo:
    """One RPDO or TPDO channel (number 1..4)."""

    __slots__ = ("number", "is_tpdo", "comm_index", "map_index", "cob_id", "valid", "trans",
                 "entries", "st", "size", "getter", "single", "setters", "pending", "counter",
                 "last", "sync", "event")

    def __init__(self, number: int, is_tpdo: bool) -> None:
        self.number = number
        self.is_tpdo = is_tpdo
        self.comm_index = (cia402.OD_TPDO_COMM if is_tpdo else cia402.OD_RPDO_COMM) + number - 1
        self.map_index = (cia402.OD_TPDO_MAP if is_tpdo else cia402.OD_RPDO_MAP) + number - 1
        self.cob_id = 0
        self.valid = False
        self.trans = 255
        self.entries: list[tuple[int, int, int]] = []
        self.st = struct.Struct("<")
        self.size = 0
        self.getter: Callable[[Any], Any] | None = None
        self.single = False
        self.setters: list[Callable[[int], None]] = []
        self.pending: bytes | None = None     # RPDO: data latched until the next SYNC
        self.counter = 0                      # TPDO: SYNCs since the last transmission
        self.last: bytes | None = None        # TPDO: the data last sent (change detection)
        self.sync = False                     # transmission type 0..240
        self.event = False                    # transmission type 254/255

    def compile(self, values: dict[tuple[int, int], Any], od: Dictionary,
                live: dict[tuple[int, int], str],
                setters: dict[tuple[int, int], Callable[[int], None]]) -> None:
        """Rebuild the hot-path data from the parameter values (already validated)."""
        cob = values[(self.comm_index, 1)]
        self.valid = not cob & cia402.PDO_COB_INVALID
        self.cob_id = cob & 0x7FF
        self.trans = values[(self.comm_index, 2)]
        self.sync = self.trans <= cia402.PDO_TYPE_SYNC_MAX
        self.event = self.trans >= cia402.PDO_TYPE_EVENT_MANUFACTURER
        n = values[(self.map_index, 0)]
        self.entries = [cia402.split_mapping_entry(values[(self.map_index, k)])
                        for k in range(1, n + 1)]
        keys = [(i, s) for i, s, _ in self.entries]
        self.st = struct.Struct("<" + "".join(od.entries[k].fmt or "" for k in keys))
        self.size = self.st.size
        names = [live[k] for k in keys]
        self.single = len(names) == 1
        self.getter = operator.attrgetter(*names) if names and self.is_tpdo else None
        self.setters = [setters[k] for k in keys] if not self.is_tpdo else []
        self.pending = None
        self.counter = 0
        self.last = None

    def pack(self, owner: Any) -> bytes:
        g = self.getter
        if g is None:
            return b""
        if self.single:
            return self.st.pack(g(owner))
        return self.st.pack(*g(owner))

    # -- CiA 301 configuration rules ----------------------------------------------------------

    def check_entry(self, entry: int, od: Dictionary, live: dict[tuple[int, int], str],
                    rx_setters: dict[tuple[int, int], Any]) -> None:
        """A mapping entry may name only a mappable object of the right direction and size."""
        if entry == 0:
            return
        index, sub, bits = cia402.split_mapping_entry(entry)
        e = od.entries.get((index, sub))
        if e is None or not e.mappable or (index, sub) not in live:
            raise SdoAbort(cia402.SDO_NOT_MAPPABLE, f"0x{index:04X}:{sub:02X}")
        if self.is_tpdo and not e.readable:
            raise SdoAbort(cia402.SDO_NOT_MAPPABLE, f"0x{index:04X}:{sub:02X} not readable")
        if not self.is_tpdo and (not e.writable or (index, sub) not in rx_setters):
            raise SdoAbort(cia402.SDO_NOT_MAPPABLE, f"0x{index:04X}:{sub:02X} not writable")
        if bits != e.bits:
            raise SdoAbort(cia402.SDO_PARAM_INCOMPATIBLE,
                           f"0x{index:04X}:{sub:02X} has {e.bits} bits, mapping says {bits}")

    def check_count(self, n: int, values: dict[tuple[int, int], Any], od: Dictionary,
                    live: dict[tuple[int, int], str], rx_setters: dict[tuple[int, int], Any]
                    ) -> None:
        """Enabling n entries (sub 0 = n): each of entries 1..n valid, at most 64 bits in all."""
        if self.valid:
            raise SdoAbort(cia402.SDO_DEVICE_STATE, "PDO is valid: clear COB-ID bit 31 first")
        total = 0
        for k in range(1, n + 1):
            entry = values[(self.map_index, k)]
            if entry == 0:
                raise SdoAbort(cia402.SDO_NOT_MAPPABLE, f"mapping entry {k} is empty")
            self.check_entry(entry, od, live, rx_setters)
            total += entry & 0xFF
        if total > 64:
            raise SdoAbort(cia402.SDO_PDO_LENGTH, f"{total} bits mapped")

    def check_cob(self, value: int) -> None:
        if value & 0x20000000:
            raise SdoAbort(cia402.SDO_VALUE_RANGE, "29-bit identifiers are not supported")
        new_valid = not value & cia402.PDO_COB_INVALID
        cob = value & 0x7FF
        if self.valid and new_valid and cob != self.cob_id:
            raise SdoAbort(cia402.SDO_VALUE_RANGE,
                           "COB-ID of a valid PDO cannot change: set bit 31 first")
        if new_valid and restricted_cob(cob):
            raise SdoAbort(cia402.SDO_VALUE_RANGE, f"COB-ID 0x{cob:03X} is restricted")

    def check_trans(self, value: int) -> None:
        if value not in (TPDO_TYPES if self.is_tpdo else RPDO_TYPES):
            raise SdoAbort(cia402.SDO_VALUE_RANGE, f"transmission type {value} not supported")

    def check_entry_write(self, values: dict[tuple[int, int], Any]) -> None:
        if self.valid or values[(self.map_index, 0)] != 0:
            raise SdoAbort(cia402.SDO_DEVICE_STATE,
                           "mapping can change only while the PDO is invalid and sub 0 is 0")
