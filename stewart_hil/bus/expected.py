"""What the configuration expects to read back from each drive, and how a difference is worded.

Commissioning in ``write`` mode writes these objects; ``stewart-hil drives check`` and the run's
commissioning in ``verify`` mode (``can.commissioning``) read them back and compare. One list, in
one order, so that ``check`` after ``configure`` shows nothing and a difference names the node, the
object, the drive's value and the configuration's value in one line:

    node 3: TPDO1 mapping entry 1 (0x1A00:01) is 0x606C0020, config expects 0x60640020

The list per node (docs/hardware.md, "What check reads back"):

- identity: device type 0x1000, vendor id 0x1018:01, product code 0x1018:02 (each only when
  ``can.identity`` gives a non-zero value; never written);
- scaling: motor rated torque 0x6076 in mN m against ``cylinder.motor.rated_torque_nm``
  (never written: the drive derives it from its motor data; skipped when the drive has none);
- the pre-defined PDOs 1..4 the layout does not use: COB-ID bit 31 set (disabled), skipped where the
  drive has no such PDO;
- each configured PDO: COB-ID (valid, the layout's id), transmission type, mapping count and
  entries;
- heartbeat producer 0x1017 and consumer 0x1016:01 (the master's node id and time);
- interpolation period 0x60C2:02 (index) and 0x60C2:01 (value);
- modes of operation 0x6060 = 10 (cyclic synchronous torque).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from stewart_hil import cia402
from stewart_hil.errors import CommsError

if TYPE_CHECKING:
    from stewart_hil.bus.pdo import PdoLayout
    from stewart_hil.config.loader import Config

#: Only COB-ID bits that mean something to the comparison: bit 31 (invalid), bit 29 (29-bit
#: frame) and the 11-bit identifier. Bit 30 (no RTR) is left to the drive (an AKD may set it).
_COB_MASK = cia402.PDO_COB_INVALID | 0x20000000 | 0x7FF


@dataclass(frozen=True)
class Expected:
    """One object and the value the configuration expects in it.

    ``kind``: ``equal`` (the value as is), ``cob_valid`` (a PDO COB-ID: valid, 11-bit, this id;
    bit 30 ignored) or ``cob_disabled`` (bit 31 set). ``optional``: a drive that answers "no such
    object / sub-index" is fine (the object is skipped). ``hint``: where the value comes from
    when ``drives configure`` does not write it (the configuration must be fixed instead)."""

    index: int
    sub: int
    fmt: str
    value: int
    what: str
    kind: str = "equal"
    hex: bool = False
    optional: bool = False
    hint: str = ""

    @property
    def where(self) -> str:
        return f"0x{self.index:04X}:{self.sub:02X}"

    def matches(self, value: int) -> bool:
        if self.kind == "cob_valid":
            return value & _COB_MASK == self.value
        if self.kind == "cob_disabled":
            return bool(value & cia402.PDO_COB_INVALID)
        return value == self.value

    def show(self, value: int) -> str:
        if self.hex:
            return f"0x{value & 0xFFFFFFFF:08X}"
        return str(value)

    def show_expected(self) -> str:
        if self.kind == "cob_valid":
            return f"0x{self.value:08X} (valid)"
        if self.kind == "cob_disabled":
            return "bit 31 set (PDO disabled)"
        return self.show(self.value)


@dataclass(frozen=True)
class Difference:
    """One object whose drive value is not the configured one (``actual`` None: it could not be
    read; ``problem`` says why)."""

    node: int
    expected: Expected
    actual: int | None
    problem: str = ""

    def line(self) -> str:
        e = self.expected
        head = f"node {self.node}: {e.what} ({e.where})"
        if self.actual is None:
            text = f"{head} cannot be read ({self.problem}), config expects {e.show_expected()}"
        else:
            text = f"{head} is {e.show(self.actual)}, config expects {e.show_expected()}"
        return text + (f" ({e.hint})" if e.hint else "")


class DriveConfigMismatch(CommsError):
    """The drives do not hold the configuration (``can.commissioning: verify``): one line, the
    first difference and how many more."""

    def __init__(self, differences: list[Difference]) -> None:
        self.differences = list(differences)
        more = len(self.differences) - 1
        text = self.differences[0].line()
        if more:
            text += f" (and {more} more difference{'s' if more > 1 else ''})"
        text += "; run `stewart-hil drives check` for the list, `drives configure` to write them"
        super().__init__(text)


def pdo_label(direction: str, number: int) -> str:
    return f"{direction.upper()}{number}"


def expected_objects(cfg: "Config", layout: "PdoLayout", node: int) -> list[Expected]:
    """Everything the configuration sets (or expects) in drive ``node``, in read-back order."""
    from stewart_hil.bus.commission import interpolation_period

    out: list[Expected] = []
    ident = cfg["can"]["identity"]
    if ident["device_type"]:
        out.append(Expected(0x1000, 0, "u32", int(ident["device_type"]), "device type",
                            hex=True, hint="can.identity.device_type"))
    for sub, key, name in ((1, "vendor_id", "vendor id"), (2, "product_code", "product code")):
        if ident[key]:
            out.append(Expected(cia402.OD_IDENTITY, sub, "u32", int(ident[key]),
                                f"identity {name}", hex=True, hint=f"can.identity.{key}"))
    rated_mnm = int(round(float(cfg["cylinder"]["motor"]["rated_torque_nm"]) * 1000.0))
    out.append(Expected(cia402.OD_MOTOR_RATED_TORQUE, 0, "u32", rated_mnm,
                        "motor rated torque [mN m]", optional=True,
                        hint="cylinder.motor.rated_torque_nm x 1000; fix the configuration, "
                             "`drives configure` does not write it"))
    used = {("rpdo", s.number) for s in layout.rpdos} | {("tpdo", s.number) for s in layout.tpdos}
    for direction, base in (("rpdo", cia402.OD_RPDO_COMM), ("tpdo", cia402.OD_TPDO_COMM)):
        for number in range(1, 5):
            if (direction, number) not in used:
                out.append(Expected(base + number - 1, 1, "u32", cia402.PDO_COB_INVALID,
                                    f"{pdo_label(direction, number)} COB-ID (unused)",
                                    kind="cob_disabled", hex=True, optional=True))
    for spec in layout.rpdos + layout.tpdos:
        name = pdo_label(spec.direction, spec.number)
        out.append(Expected(spec.comm_index, 1, "u32", spec.cob_id(node), f"{name} COB-ID",
                            kind="cob_valid", hex=True))
        out.append(Expected(spec.comm_index, 2, "u8", spec.transmission,
                            f"{name} transmission type"))
        out.append(Expected(spec.map_index, 0, "u8", len(spec.entries), f"{name} mapping count"))
        for k, e in enumerate(spec.entries, start=1):
            out.append(Expected(spec.map_index, k, "u32", e.word, f"{name} mapping entry {k}",
                                hex=True))
    d = cfg["drive"]
    master = int(cfg["can"]["master_node_id"])
    out.append(Expected(cia402.OD_PRODUCER_HEARTBEAT, 0, "u16", int(d["heartbeat_producer_ms"]),
                        "producer heartbeat time [ms]"))
    out.append(Expected(cia402.OD_CONSUMER_HEARTBEAT, 1, "u32",
                        (master << 16) | int(d["heartbeat_consumer_ms"]),
                        f"consumer heartbeat (master node {master}, "
                        f"{d['heartbeat_consumer_ms']} ms)", hex=True))
    try:
        value, exp = interpolation_period(float(cfg["run"]["period_s"]))
    except ValueError as exc:
        raise cfg.error("run.period_s", str(exc)) from exc
    out.append(Expected(cia402.OD_INTERPOLATION_PERIOD, 2, "i8", exp,
                        "interpolation period index"))
    out.append(Expected(cia402.OD_INTERPOLATION_PERIOD, 1, "u8", value,
                        f"interpolation period value (x 10^{exp} s)"))
    out.append(Expected(cia402.OD_MODES_OF_OPERATION, 0, "i8", int(cia402.MODE_CST),
                        "modes of operation"))
    return out
