"""The drive's object dictionary: entries from the EDS, values per drive, encode/decode with checks.

The EDS is parsed by ``canopen.objectdictionary.import_od`` (the same parser the master uses), then
flattened into :class:`Entry` records keyed by ``(index, subindex)``. Values live in a plain dict
per drive; the drive overlays "live" objects (statusword, position actual, ...) on top. Every
check an SDO download needs (existence, access, length, range) is here and raises
:class:`SdoAbort` with the CiA 301 abort code.
"""

from __future__ import annotations

import functools
import struct
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from stewart_hil import cia402

# CiA 301 basic data types -> struct code (little endian on the wire).
_FMT: dict[int, str] = {
    0x01: "?",   # BOOLEAN
    0x02: "b",   # INTEGER8
    0x03: "h",   # INTEGER16
    0x04: "i",   # INTEGER32
    0x05: "B",   # UNSIGNED8
    0x06: "H",   # UNSIGNED16
    0x07: "I",   # UNSIGNED32
    0x08: "f",   # REAL32
    0x11: "d",   # REAL64
    0x15: "q",   # INTEGER64
    0x1B: "Q",   # UNSIGNED64
}
VISIBLE_STRING = 0x09
OCTET_STRING = 0x0A
DOMAIN = 0x0F

_READABLE = frozenset({"ro", "rw", "rwr", "rww", "const"})
_WRITABLE = frozenset({"wo", "rw", "rwr", "rww"})


class SdoAbort(Exception):
    """An SDO request the drive refuses; ``code`` is the CiA 301 abort code."""

    def __init__(self, code: int, detail: str = "") -> None:
        self.code = code
        super().__init__(f"SDO abort 0x{code:08X} ({cia402.sdo_abort_name(code)})"
                         + (f": {detail}" if detail else ""))


@dataclass(frozen=True)
class Entry:
    """One object dictionary variable (a VAR, or one sub-index of an ARRAY/RECORD)."""

    index: int
    subindex: int
    name: str
    data_type: int
    access: str
    default: Any
    low: int | float | None
    high: int | float | None
    mappable: bool

    @property
    def fmt(self) -> str | None:
        """struct code of a numeric type, None for strings and domains."""
        return _FMT.get(self.data_type)

    @property
    def size(self) -> int | None:
        """Bytes on the wire of a numeric type, None for variable-length types."""
        f = _FMT.get(self.data_type)
        return struct.calcsize("<" + f) if f else None

    @property
    def bits(self) -> int:
        s = self.size
        return 8 * s if s is not None else 0

    @property
    def readable(self) -> bool:
        return self.access in _READABLE

    @property
    def writable(self) -> bool:
        return self.access in _WRITABLE

    def encode(self, value: Any) -> bytes:
        f = _FMT.get(self.data_type)
        if f is not None:
            return struct.pack("<" + f, value)
        if self.data_type == VISIBLE_STRING:
            return str(value).encode("latin-1")
        return bytes(value)

    def decode(self, data: bytes) -> Any:
        """The value of a download, checked for length and range (raises :class:`SdoAbort`)."""
        f = _FMT.get(self.data_type)
        if f is None:
            return data.decode("latin-1") if self.data_type == VISIBLE_STRING else bytes(data)
        if len(data) != struct.calcsize("<" + f):
            raise SdoAbort(cia402.SDO_WRONG_LENGTH,
                           f"0x{self.index:04X}:{self.subindex:02X} takes "
                           f"{struct.calcsize('<' + f)} bytes, got {len(data)}")
        (value,) = struct.unpack("<" + f, data)
        self.check_range(value)
        return value

    def check_range(self, value: Any) -> None:
        if (self.low is not None and value < self.low) or (
                self.high is not None and value > self.high):
            raise SdoAbort(cia402.SDO_VALUE_RANGE,
                           f"0x{self.index:04X}:{self.subindex:02X} = {value} outside "
                           f"[{self.low}, {self.high}]")


class Dictionary:
    """The entries of one node's object dictionary (shared, read-only after start-up)."""

    def __init__(self, entries: dict[tuple[int, int], Entry], structured: set[int]) -> None:
        self.entries = entries
        #: indices that are ARRAY/RECORD objects (a missing sub-index there is 0x06090011)
        self.structured = structured
        self.indices = {i for i, _ in entries}

    def entry(self, index: int, subindex: int) -> Entry:
        """The entry, or :class:`SdoAbort` 0x06020000 (no object) / 0x06090011 (no sub-index)."""
        e = self.entries.get((index, subindex))
        if e is not None:
            return e
        if index in self.indices:
            if index in self.structured or subindex != 0:
                raise SdoAbort(cia402.SDO_NO_SUBINDEX, f"0x{index:04X}:{subindex:02X}")
        raise SdoAbort(cia402.SDO_NO_OBJECT, f"0x{index:04X}")

    def defaults(self) -> dict[tuple[int, int], Any]:
        return {k: e.default for k, e in self.entries.items()}

    def with_entry(self, index: int, subindex: int, **changes: Any) -> None:
        """Replace fields of one entry (defaults and limits derived from the configuration)."""
        self.entries[(index, subindex)] = replace(self.entries[(index, subindex)], **changes)

    def copy(self) -> "Dictionary":
        return Dictionary(dict(self.entries), set(self.structured))


@functools.lru_cache(maxsize=16)
def _parse(path: str, mtime_ns: int, node_id: int) -> Dictionary:
    import canopen.objectdictionary as cod

    od = cod.import_od(path, node_id)
    entries: dict[tuple[int, int], Entry] = {}
    structured: set[int] = set()

    def add(var: Any) -> None:
        default = var.default if var.default is not None else (
            "" if var.data_type == VISIBLE_STRING else
            b"" if var.data_type in (OCTET_STRING, DOMAIN) else 0)
        entries[(var.index, var.subindex)] = Entry(
            var.index, var.subindex, var.name, var.data_type, var.access_type, default,
            var.min, var.max, bool(var.pdo_mappable))

    for obj in od.values():
        if isinstance(obj, cod.ODVariable):
            add(obj)
        else:
            structured.add(obj.index)
            for sub in obj.values():
                add(sub)
    return Dictionary(entries, structured)


def load_dictionary(path: str | Path, node_id: int) -> Dictionary:
    """Parse ``path`` (EDS/DCF) for ``node_id``; each call returns a private copy."""
    p = Path(path)
    return _parse(str(p), p.stat().st_mtime_ns, node_id).copy()
