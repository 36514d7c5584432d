"""Commissioning tools for real (or emulated) drives: `stewart-hil drives scan|check|configure`.

- :func:`scan`: who is on the bus. A passive listen for boot-ups and heartbeats (0x700 + id), then
  an SDO ping (an initiate-upload of 0x1000, sent as one raw frame per node, all at once) to the
  configured node ids, or to 1..127 with ``probe_all``; every node that answers is read: device
  type 0x1000, error register 0x1001, identity 0x1018:01..04, device name 0x1008 (a segmented
  upload). No NMT command is sent: a node in NMT stopped is listed from its heartbeat only.
- :func:`check`: every object the configuration sets (stewart_hil/bus/expected.py) read back from
  every configured node; the differences, one line each.
- :func:`configure`: the commissioning steps of a run (:meth:`Commissioner.write_config`: unused
  PDOs off, PDO maps, heartbeat, 0x60C2, mode 10), optionally ``store`` (0x1010:01 = "save"), then
  the same read-back as :func:`check`.

``check`` and ``configure`` send NMT "enter pre-operational" to the configured nodes first: a
drive answers SDO only in pre-operational or operational, and a run ends with NMT stop. They leave
the nodes pre-operational with their power stages off. Never run them while a run is in progress.
The master's heartbeat is not produced by these tools, so the drives' heartbeat consumers (0x1016,
armed by the first heartbeat they see) stay unarmed and no drive faults when a tool exits.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Iterator

import can

from stewart_hil import cia402
from stewart_hil.bus.commission import _NMT_NAMES, Commissioner, HeartbeatMonitor
from stewart_hil.bus.expected import Difference, expected_objects
from stewart_hil.bus.link import CanLink, open_bus
from stewart_hil.bus.pdo import PdoLayout
from stewart_hil.errors import CommsError, CommsTimeout

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config

Echo = Callable[[str], None]

#: CiA 301 0x1010 store parameters: the signature "save" (0x65, 0x76, 0x61, 0x73 = 'e','v','a','s').
STORE_SIGNATURE = 0x65766173
OD_STORE_PARAMETERS = 0x1010
#: Abort codes that mean "this drive has no (writable) 0x1010:01", i.e. it cannot store on command.
_NO_STORE = (cia402.SDO_NO_OBJECT, cia402.SDO_NO_SUBINDEX, cia402.SDO_UNSUPPORTED_ACCESS,
             cia402.SDO_READ_ONLY)
_ALL_IDS = tuple(range(1, 128))
_PING = bytes([0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0])   # initiate upload 0x1000:00


@contextlib.contextmanager
def session(cfg: "Config", bus: can.BusABC | None = None) -> Iterator[CanLink]:
    """A :class:`CanLink` on ``bus`` (or on the bus of ``can.interface``/``can.channel``, closed
    at the end); its reader thread is started by the caller once the watchers are in place."""
    own = bus is None
    b = open_bus(cfg) if bus is None else bus
    link = CanLink(b)
    try:
        yield link
    finally:
        link.close()
        if own:
            b.shutdown()


def _abort_code(exc: BaseException) -> int | None:
    return getattr(exc.__cause__, "code", None)


# -- scan -----------------------------------------------------------------------------------------


@dataclass
class NodeScan:
    node: int
    leg: int | None                       # index in can.node_ids, None: not configured
    seen: list[str] = field(default_factory=list)   # "boot-up", "heartbeat", "SDO answer"
    nmt: str = "-"
    device_type: int | None = None
    error_register: int | None = None
    identity: list[int | None] = field(default_factory=lambda: [None, None, None, None])
    name: str | None = None
    problems: list[str] = field(default_factory=list)


@dataclass
class ScanResult:
    nodes: list[NodeScan]
    missing: list[int]                    # configured node ids not seen at all
    probed: int                           # node ids pinged


def scan(cfg: "Config", *, bus: can.BusABC | None = None, listen_s: float = 1.0,
         probe_all: bool = False, probe_timeout_s: float | None = None) -> ScanResult:
    """The nodes on the bus (see the module docstring). ``probe_timeout_s``: how long the pings
    are waited for (default ``can.sdo_timeout_s``)."""
    configured = tuple(int(n) for n in cfg["can"]["node_ids"])
    wait = float(cfg["can"]["sdo_timeout_s"]) if probe_timeout_s is None else probe_timeout_s
    monitor = HeartbeatMonitor(_ALL_IDS)
    answered: set[int] = set()
    lock = threading.Lock()

    def on_sdo(can_id: int, data: bytearray, timestamp: float) -> None:
        with lock:
            answered.add(can_id - cia402.COB_SDO_TX)

    with session(cfg, bus) as link:
        for n in _ALL_IDS:
            link.watch(cia402.COB_HEARTBEAT + n, monitor.on_frame)
            link.watch(cia402.COB_SDO_TX + n, on_sdo)
        link.start_reader()
        time.sleep(max(0.0, listen_s))
        candidates = _ALL_IDS if probe_all else configured
        pinged = [n for n in candidates if monitor.state[n] != cia402.HB_STOPPED]
        for n in pinged:
            try:
                link.send_checked(cia402.COB_SDO_RX + n, _PING)
            except can.CanError as exc:
                raise CommsError(f"node {n}: SDO ping could not be sent: {exc}") from exc
        deadline = time.monotonic() + wait
        want = set(configured) & set(pinged)
        while time.monotonic() < deadline:
            with lock:
                if not probe_all and want <= answered:
                    break
            time.sleep(0.005)
        with lock:
            got = set(answered)
        found = sorted(got | {n for n in _ALL_IDS if monitor.count[n]})
        nodes = []
        for n in found:
            ns = NodeScan(n, configured.index(n) if n in configured else None)
            if monitor.bootups[n]:
                ns.seen.append("boot-up")
            if monitor.count[n] > monitor.bootups[n]:
                ns.seen.append("heartbeat")
            if n in got:
                ns.seen.append("SDO answer")
            st = monitor.state[n]
            if st is None:
                ns.nmt = "pre-op or operational"      # answers SDO, sends no heartbeat
            elif st == cia402.HB_BOOTUP:
                ns.nmt = "pre-operational"            # where a node goes after its boot-up
            else:
                ns.nmt = _NMT_NAMES.get(st, f"0x{st:02X}")
            nodes.append(ns)
        readable = [ns for ns in nodes
                    if "SDO answer" in ns.seen or monitor.state[ns.node] in (
                        cia402.HB_BOOTUP, cia402.HB_PRE_OPERATIONAL, cia402.HB_OPERATIONAL)]
        for ns in nodes:
            if ns not in readable:
                ns.problems.append("NMT stopped: answers no SDO (`drives check` wakes it up)"
                                   if monitor.state[ns.node] == cia402.HB_STOPPED
                                   else "no SDO answer")
        if readable:
            com = Commissioner(link, cfg, PdoLayout((), (), tuple(ns.node for ns in readable)),
                               monitor)
            for ns in readable:
                _read_node(com, ns)
    return ScanResult(nodes, [n for n in configured if n not in found], len(pinged))


def _read_node(com: Commissioner, ns: NodeScan) -> None:
    n = ns.node
    reads: list[tuple[str, Callable[[], object]]] = [
        ("device_type", lambda: com.read(n, 0x1000, 0, "u32", "device type")),
        ("error_register", lambda: com.read(n, cia402.OD_ERROR_REGISTER, 0, "u8",
                                            "error register")),
    ]
    for sub, what in ((1, "vendor id"), (2, "product code"), (3, "revision number"),
                      (4, "serial number")):
        reads.append((f"identity{sub}", lambda s=sub, w=what: com.read(n, cia402.OD_IDENTITY, s,
                                                                       "u32", w)))
    reads.append(("name", lambda: com.read_bytes(n, cia402.OD_DEVICE_NAME, 0, "device name")))
    for key, fn in reads:
        try:
            value = fn()
        except CommsTimeout as exc:
            ns.problems.append(str(exc))
            return                         # the node went quiet: do not wait for every object
        except CommsError as exc:
            code = _abort_code(exc)
            if code is None:
                ns.problems.append(str(exc))
            continue                       # the object is absent or refused: shown as "-"
        if key.startswith("identity"):
            ns.identity[int(key[-1]) - 1] = int(value)  # type: ignore[call-overload]
        elif key == "name":
            ns.name = bytes(value).rstrip(b"\x00").decode("latin-1")  # type: ignore[arg-type]
        else:
            setattr(ns, key, value)


def print_scan(cfg: "Config", result: ScanResult, console: object | None = None) -> None:
    from rich.console import Console
    from rich.table import Table

    con = console if console is not None else Console(
        width=None if sys.stdout.isatty() else 200)
    ident = cfg["can"]["identity"]
    c = cfg["can"]

    def hx(v: int | None, expect: int = 0) -> str:
        if v is None:
            return "-"
        text = f"0x{v:08X}"
        return f"[red]{text} (!)[/red]" if expect and v != expect else text

    table = Table(title=f"CAN nodes on {c['interface']} {c['channel']}")
    for col in ("node", "leg", "seen", "NMT", "device type", "error reg", "vendor", "product",
                "revision", "serial", "device name"):
        table.add_column(col, no_wrap=col not in ("seen", "device name"))
    for ns in result.nodes:
        v, p, r, s = ns.identity
        table.add_row(
            str(ns.node), str(ns.leg + 1) if ns.leg is not None else "-", ", ".join(ns.seen),
            ns.nmt, hx(ns.device_type, ident["device_type"]),
            "-" if ns.error_register is None else f"0x{ns.error_register:02X}",
            hx(v, ident["vendor_id"]), hx(p, ident["product_code"]), hx(r),
            hx(s), ns.name if ns.name is not None else "-")
    con.print(table)  # type: ignore[attr-defined]
    for ns in result.nodes:
        for problem in ns.problems:
            print(f"node {ns.node}: {problem}")
    for n in result.missing:
        print(f"node {n} (leg {c['node_ids'].index(n) + 1}, can.node_ids) not found: no "
              f"boot-up, heartbeat or SDO answer")
    flagged = any(hx(v, e) != hx(v) for ns in result.nodes for v, e in (
        (ns.device_type, ident["device_type"]), (ns.identity[0], ident["vendor_id"]),
        (ns.identity[1], ident["product_code"])))
    print(f"{len(result.nodes)} node(s) found ({result.probed} pinged)"
          + ("; (!) = not the can.identity the configuration expects" if flagged else ""))


# -- check and configure --------------------------------------------------------------------------


@dataclass
class CheckResult:
    differences: list[Difference]
    objects: dict[int, int]               # objects compared per node


def _commissioner(cfg: "Config", link: CanLink) -> Commissioner:
    layout = PdoLayout.from_config(cfg)
    com = Commissioner(link, cfg, layout, HeartbeatMonitor(layout.node_ids))
    link.start_reader()
    for n in layout.node_ids:             # wake nodes a run left in NMT stopped (SDO needs it)
        com.nmt(n, cia402.NMT_PRE_OPERATIONAL)
    return com


def _read_back(cfg: "Config", com: Commissioner) -> CheckResult:
    diffs: list[Difference] = []
    objects: dict[int, int] = {}
    for n in com.layout.node_ids:
        diffs += com.differences(n)
        objects[n] = len(expected_objects(cfg, com.layout, n))
    return CheckResult(diffs, objects)


def check(cfg: "Config", *, bus: can.BusABC | None = None) -> CheckResult:
    """Read back every object the configuration sets, from every configured node."""
    with session(cfg, bus) as link:
        com = _commissioner(cfg, link)
        com.wait_up()
        return _read_back(cfg, com)


@dataclass
class ConfigureResult:
    steps: dict[int, list[str]]
    store_lines: list[str]                # one per node that did not store
    store_failed: bool                    # a drive that supports storing refused or timed out
    readback: CheckResult


def configure(cfg: "Config", *, bus: can.BusABC | None = None, store: bool = False,
              echo: Echo | None = None) -> ConfigureResult:
    """Write the configuration into every configured node (the run's commissioning steps;
    identity checked first: a wrong device is refused before anything is written), store it
    where the drive supports it, read it back."""
    say = echo or (lambda line: None)
    steps: dict[int, list[str]] = {}
    store_lines: list[str] = []
    failed = False
    with session(cfg, bus) as link:
        com = _commissioner(cfg, link)
        com.prepare_nodes()               # up, identity, NMT pre-operational
        for n in com.layout.node_ids:
            steps[n] = com.write_config(n)
            say(f"node {n}: " + ", ".join(steps[n]))
        if store:
            t = float(cfg["can"]["store_timeout_s"])
            for n in com.layout.node_ids:
                try:
                    com.write(n, OD_STORE_PARAMETERS, 1, "u32", STORE_SIGNATURE,
                              "store parameters ('save')", timeout=t)
                except CommsTimeout as exc:
                    store_lines.append(str(exc))
                    failed = True
                except CommsError as exc:
                    if _abort_code(exc) in _NO_STORE:
                        store_lines.append(f"node {n} does not support storing parameters "
                                           f"(0x1010:01: SDO abort 0x{_abort_code(exc):08X}, "
                                           f"{cia402.sdo_abort_name(_abort_code(exc))}); the "
                                           f"configuration is lost at its next power-on or reset")
                    else:
                        store_lines.append(str(exc))
                        failed = True
                else:
                    say(f"node {n}: stored (0x1010:01 'save')")
        readback = _read_back(cfg, com)
    return ConfigureResult(steps, store_lines, failed, readback)


# -- the CLI actions (stewart_hil/cli.py: `stewart-hil drives ...`) --------------------------------


def run_scan(cfg: "Config", listen_s: float, probe_all: bool,
             probe_timeout_s: float | None) -> int:
    """Exit 0 when every configured node was found, 1 otherwise."""
    result = scan(cfg, listen_s=listen_s, probe_all=probe_all, probe_timeout_s=probe_timeout_s)
    print_scan(cfg, result)
    return 1 if result.missing else 0


def run_check(cfg: "Config") -> int:
    """Exit 0 when every drive holds the configuration, 1 when something differs."""
    result = check(cfg)
    for d in result.differences:
        print(d.line())
    total = sum(result.objects.values())
    if result.differences:
        nodes = sorted({d.node for d in result.differences})
        print(f"{len(result.differences)} difference(s) on node(s) "
              f"{', '.join(map(str, nodes))} ({total} objects read on {len(result.objects)} "
              f"nodes); `stewart-hil drives configure` writes the configuration")
        return 1
    print(f"no differences: {total} objects read on {len(result.objects)} nodes "
          f"({', '.join(map(str, result.objects))})")
    return 0


def run_configure(cfg: "Config", store: bool) -> int:
    """Exit 0 when written (and stored, or storing is not supported) and read back equal."""
    result = configure(cfg, store=store, echo=print)
    for line in result.store_lines:
        print(line)
    for d in result.readback.differences:
        print(d.line())
    n = len(result.steps)
    if result.readback.differences:
        print(f"configured {n} nodes, but {len(result.readback.differences)} object(s) read "
              f"back differently")
        return 1
    stored = "" if not store else (
        "; storing failed" if result.store_failed else
        "; not stored on every node" if result.store_lines else "; stored")
    print(f"configured {n} nodes, read back equal{stored}")
    return 1 if result.store_failed else 0
