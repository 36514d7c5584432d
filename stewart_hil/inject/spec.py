"""Fault specifications: the compact command-line grammar and the ``faults:`` config section.

A :class:`FaultPlan` is what a :class:`~stewart_hil.inject.bus.FaultyBus` executes: a tuple of
:class:`FaultSpec` (one per fault), the seed of every random choice, the COB-ID counted as one
cycle, and an optional JSONL event file. It comes from either of two sources, validated the same
way and with the same one-line errors (:class:`~stewart_hil.errors.ConfigError`, naming the file
or option and the key):

- the compact string form (``--faults``), see :func:`parse_spec` and ``docs/faults.md``::

      drop:rate=0.01,ids=0x181-0x186;delay:ms=3,rate=0.1;busoff:at=1000,cycles=50

- the ``faults:`` section of the configuration (:func:`plan_from_config`), whose ``inject:`` list
  holds compact strings or mappings (``{kind: drop, rate: 0.01, ids: "0x181-0x186"}``).

``str(plan)`` / ``str(spec)`` give the canonical compact form back: ``parse_spec(str(p)) == p``.
Pure Python; no CAN, no clock.
"""

from __future__ import annotations

import difflib
import math
import re
from dataclasses import dataclass, replace
from decimal import Decimal
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

from stewart_hil.errors import ConfigError

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config

#: The fault kinds, in the order they act on one frame (busoff, silent and drop first).
KINDS = ("busoff", "silent", "drop", "corrupt", "dup", "delay", "emcy", "kill_rig")
DIRECTIONS = ("tx", "rx", "both")
CORRUPT_MODES = ("bit", "byte", "dlc")

#: The COB-IDs a CANopen node produces (pre-defined connection set): EMCY, TPDO1..4, SDO server
#: -> client, heartbeat. A silent node loses all of them.
NODE_COB_BASES = (0x080, 0x180, 0x280, 0x380, 0x480, 0x580, 0x700)

MAX_CYCLE = 10**12
MAX_SECONDS = 1e7
MAX_ID = 0x1FFFFFFF
SECTION_KEYS = ("seed", "sync_id", "log_jsonl", "inject")


def node_cob_ids(node: int) -> tuple[int, ...]:
    """Every COB-ID node ``node`` transmits (EMCY, TPDO1..4, SDO response, heartbeat)."""
    return tuple(base + node for base in NODE_COB_BASES)


@dataclass(frozen=True)
class FaultSpec:
    """One fault. Fields a kind does not use keep their defaults.

    Window (every kind): cycles ``at <= cycle < until`` or seconds ``t <= s < t_until`` since the
    wrapper was created; ``None`` = unbounded. For ``emcy`` and ``kill_rig`` only the start
    (``at`` or ``t``) counts: it is the moment the fault fires.
    """

    kind: str
    at: int | None = None
    until: int | None = None
    t: float | None = None
    t_until: float | None = None
    # which frames (drop, delay, dup, corrupt; dir also silent and emcy)
    ids: tuple[tuple[int, int], ...] | None = None   # inclusive ranges, sorted and merged
    dir: str = "both"
    rate: float = 1.0
    count: int | None = None     # at most this many triggers (a drop burst is one trigger)
    seed: int | None = None      # overrides the plan seed for this fault's random stream
    # kind-specific
    burst: int = 1               # drop: frames dropped per trigger
    ms: tuple[float, float] | None = None   # delay: uniform in [lo, hi] ms (lo == hi: fixed)
    syncs: int | None = None     # delay: until this many more SYNCs have passed
    copies: int = 1              # dup: extra copies per trigger
    mode: str = "bit"            # corrupt: bit | byte | dlc
    n: int = 1                   # corrupt: bits or bytes changed per frame
    dlc: int | None = None       # corrupt mode dlc: this wrong length (None = random wrong one)
    nodes: tuple[int, ...] = ()  # silent: the nodes; emcy: one node
    code: int = 0x1000           # emcy: error code (0x1000 generic)
    reg: int | None = None       # emcy: error register (None = derived from the code)
    frame: bool = True           # emcy: put the EMCY frame on the bus
    hook: bool = True            # emcy: call the registered on_fault hooks

    # ---------------------------------------------------------------------------------------
    @property
    def uses_time(self) -> bool:
        return self.t is not None or self.t_until is not None

    @property
    def node(self) -> int | None:
        return self.nodes[0] if self.nodes else None

    def __str__(self) -> str:
        return format_fault(self)


@dataclass(frozen=True)
class FaultPlan:
    """Everything a fault wrapper executes. Empty (no faults) is the default."""

    faults: tuple[FaultSpec, ...] = ()
    seed: int = 0
    sync_id: int = 0x080
    log_jsonl: str | None = None

    def __bool__(self) -> bool:
        return bool(self.faults)

    def __str__(self) -> str:
        return ";".join(format_fault(f) for f in self.faults) if self.faults else "none"

    def with_seed(self, seed: int) -> FaultPlan:
        return replace(self, seed=seed)


# ---------------------------------------------------------------------------------------------
# Parameters: name -> value parser. Each parser accepts the compact string form and the native
# YAML value, and raises _Bad(message) on a wrong value.


class _Bad(Exception):
    pass


from stewart_hil.config.loader import _type_name  # noqa: E402  (one wording everywhere)


_INT_RE = re.compile(r"^[+-]?(?:0[xX][0-9a-fA-F]+|[0-9]+)$")
_FLOAT_RE = re.compile(r"^[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?$")
_MS_RE = re.compile(r"^([0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:-([0-9]+(?:\.[0-9]*)?|\.[0-9]+))?$")


def _to_int(v: Any) -> int:
    if isinstance(v, bool):
        raise _Bad(f"expected an integer, got {_type_name(v)} {v!r}")
    if isinstance(v, int):
        return v
    if isinstance(v, str):
        s = v.strip()
        if _INT_RE.match(s):
            return int(s, 16) if s.lstrip("+-")[:2].lower() == "0x" else int(s, 10)
    raise _Bad(f"expected an integer, got {_type_name(v)} {v!r}")


def _to_float(v: Any) -> float:
    if isinstance(v, bool):
        raise _Bad(f"expected a number, got {_type_name(v)} {v!r}")
    if isinstance(v, (int, float)):
        x = float(v)
    elif isinstance(v, str) and _FLOAT_RE.match(v.strip()):
        x = float(v.strip())
    else:
        raise _Bad(f"expected a number, got {_type_name(v)} {v!r}")
    if not math.isfinite(x):
        raise _Bad(f"must be a finite number, got {v!r}")
    return x


def _range_check(x: float, lo: float | None, hi: float | None, lo_open: bool = False) -> None:
    if lo is not None and (x <= lo if lo_open else x < lo):
        raise _Bad(f"out of range: {x!r} must be {'>' if lo_open else '>='} {lo:g}")
    if hi is not None and x > hi:
        raise _Bad(f"out of range: {x!r} must be <= {hi:g}")


def _int(lo: int, hi: int) -> Callable[[Any], int]:
    def parse(v: Any) -> int:
        x = _to_int(v)
        _range_check(x, lo, hi)
        return x
    return parse


def _float(lo: float, hi: float, lo_open: bool = False) -> Callable[[Any], float]:
    def parse(v: Any) -> float:
        x = _to_float(v)
        _range_check(x, lo, hi, lo_open)
        return x
    return parse


def _choice(*choices: str) -> Callable[[Any], str]:
    def parse(v: Any) -> str:
        if not isinstance(v, str) or v.strip() not in choices:
            raise _Bad(f"must be one of {', '.join(choices)}; got {v!r}")
        return v.strip()
    return parse


def _bool(v: Any) -> bool:
    if isinstance(v, bool):
        return v
    if isinstance(v, int) and v in (0, 1):
        return bool(v)
    if isinstance(v, str):
        s = v.strip().lower()
        if s in ("1", "true", "yes", "on"):
            return True
        if s in ("0", "false", "no", "off"):
            return False
    raise _Bad(f"expected a boolean (1/0, true/false), got {v!r}")


def _items(v: Any) -> list[Any]:
    """A list value: a YAML list, a single scalar, or ``a|b|c``."""
    if isinstance(v, (list, tuple)):
        if not v:
            raise _Bad("expected at least one element, got an empty list")
        out: list[Any] = []
        for item in v:
            out.extend(_items(item) if isinstance(item, str) else [item])
        return out
    if isinstance(v, str):
        parts = [p.strip() for p in v.split("|")]
        if not all(parts):
            raise _Bad(f"empty element in {v!r} (elements are separated by |)")
        return parts
    return [v]


def _ids(v: Any) -> tuple[tuple[int, int], ...]:
    ranges: list[tuple[int, int]] = []
    for item in _items(v):
        if isinstance(item, str) and "-" in item.strip().lstrip("+"):
            a, _, b = item.strip().partition("-")
            lo, hi = _to_int(a), _to_int(b)
        elif isinstance(item, (list, tuple)) and len(item) == 2:
            lo, hi = _to_int(item[0]), _to_int(item[1])
        else:
            lo = hi = _to_int(item)
        for x in (lo, hi):
            if not 0 <= x <= MAX_ID:
                raise _Bad(f"out of range: COB-ID {x!r} must be in 0..0x{MAX_ID:X}")
        if lo > hi:
            raise _Bad(f"empty id range 0x{lo:X}-0x{hi:X} (the first must not exceed the last)")
        ranges.append((lo, hi))
    return _merge_ranges(ranges)


def _merge_ranges(ranges: Sequence[tuple[int, int]]) -> tuple[tuple[int, int], ...]:
    out: list[tuple[int, int]] = []
    for lo, hi in sorted(ranges):
        if out and lo <= out[-1][1] + 1:
            out[-1] = (out[-1][0], max(out[-1][1], hi))
        else:
            out.append((lo, hi))
    return tuple(out)


def _nodes(v: Any) -> tuple[int, ...]:
    out = []
    for item in _items(v):
        n = _to_int(item)
        _range_check(n, 1, 127)
        out.append(n)
    return tuple(sorted(set(out)))


def _ms(v: Any) -> tuple[float, float]:
    if isinstance(v, (list, tuple)):
        if len(v) != 2:
            raise _Bad(f"expected [lo, hi] ms, got a list of {len(v)}")
        lo, hi = _to_float(v[0]), _to_float(v[1])
    elif isinstance(v, str):
        m = _MS_RE.match(v.strip())
        if not m:
            raise _Bad(f"expected milliseconds N or a range LO-HI, got {v!r}")
        lo = float(m.group(1))
        hi = float(m.group(2)) if m.group(2) is not None else lo
    else:
        lo = hi = _to_float(v)
    for x in (lo, hi):
        _range_check(x, 0.0, 60000.0)
    if lo > hi:
        raise _Bad(f"empty range {lo:g}-{hi:g} ms (lo must not exceed hi)")
    return (lo, hi)


_PARSERS: dict[str, Callable[[Any], Any]] = {
    "at": _int(0, MAX_CYCLE),
    "until": _int(0, MAX_CYCLE),
    "cycles": _int(1, MAX_CYCLE),
    "t": _float(0.0, MAX_SECONDS),
    "t_until": _float(0.0, MAX_SECONDS),
    "dur": _float(0.0, MAX_SECONDS, lo_open=True),
    "ids": _ids,
    "dir": _choice(*DIRECTIONS),
    "rate": _float(0.0, 1.0),
    "count": _int(1, 10**9),
    "seed": _int(0, 2**64 - 1),
    "burst": _int(1, 10**6),
    "ms": _ms,
    "syncs": _int(1, 10**6),
    "copies": _int(1, 100),
    "mode": _choice(*CORRUPT_MODES),
    "n": _int(1, 512),
    "dlc": _int(0, 8),
    "node": _nodes,
    "code": _int(0, 0xFFFF),
    "reg": _int(0, 0xFF),
    "frame": _bool,
    "hook": _bool,
}

_WINDOW = ("at", "until", "cycles", "t", "t_until", "dur")
_FRAMES = ("ids", "dir", "rate", "count", "seed")
#: The parameters each kind accepts (the "known keys").
KIND_PARAMS: dict[str, tuple[str, ...]] = {
    "drop": _WINDOW + _FRAMES + ("burst",),
    "delay": _WINDOW + _FRAMES + ("ms", "syncs"),
    "dup": _WINDOW + _FRAMES + ("copies",),
    "corrupt": _WINDOW + _FRAMES + ("mode", "n", "dlc"),
    "busoff": _WINDOW,
    "silent": _WINDOW + ("node", "dir"),
    "emcy": ("at", "t", "node", "code", "reg", "dir", "frame", "hook"),
    "kill_rig": ("at", "t"),
}


def _suggest(word: str, pool: Sequence[str]) -> str:
    close = difflib.get_close_matches(word, list(pool), n=1, cutoff=0.6)
    return f" (did you mean {close[0]}?)" if close else ""


# ---------------------------------------------------------------------------------------------
# Building a FaultSpec from named raw values (from either source).

ErrFn = Callable[[str, str], ConfigError]   # (param or "" , message) -> error to raise


def _build(kind: Any, raw: Mapping[str, Any], err: ErrFn) -> FaultSpec:
    if not isinstance(kind, str):
        raise err("kind", f"expected a string, got {_type_name(kind)} {kind!r}")
    kind = kind.strip()
    if kind not in KIND_PARAMS:
        raise err("kind", f"unknown fault kind {kind!r}{_suggest(kind, KINDS)}; "
                          f"known: {', '.join(KINDS)}")
    known = KIND_PARAMS[kind]
    vals: dict[str, Any] = {}
    for name, value in raw.items():
        if not isinstance(name, str):
            raise err(str(name), "keys must be strings")
        if name not in known:
            raise err(name, f"unknown key for {kind}{_suggest(name, known)}; "
                            f"known: {', '.join(known)}")
        try:
            vals[name] = _PARSERS[name](value)
        except _Bad as exc:
            raise err(name, str(exc)) from None

    def need(cond: bool, name: str, msg: str) -> None:
        if not cond:
            raise err(name, msg)

    cyc = [k for k in ("at", "until", "cycles") if k in vals]
    sec = [k for k in ("t", "t_until", "dur") if k in vals]
    need(not (cyc and sec), sec[0] if sec else "",
         f"{'/'.join(cyc)} (cycles) and {'/'.join(sec)} (seconds) cannot be mixed in one fault")
    need(not ("until" in vals and "cycles" in vals), "cycles", "give until or cycles, not both")
    need(not ("t_until" in vals and "dur" in vals), "dur", "give t_until or dur, not both")
    at, t = vals.get("at"), vals.get("t")
    until = vals.get("until")
    if "cycles" in vals:
        until = (at or 0) + vals["cycles"]
    t_until = vals.get("t_until")
    if "dur" in vals:
        t_until = (t or 0.0) + vals["dur"]
    if until is not None:
        need(until > (at or 0), "until", f"out of range: {until} must be > at ({at or 0})")
    if t_until is not None:
        need(t_until > (t or 0.0), "t_until",
             f"out of range: {t_until:g} must be > t ({t or 0.0:g})")

    spec: dict[str, Any] = {"kind": kind, "at": at, "until": until, "t": t, "t_until": t_until}
    for name in ("ids", "rate", "count", "seed", "burst", "ms", "syncs", "copies", "mode", "n",
                 "dlc", "code", "reg", "frame", "hook"):
        if name in vals:
            spec[name] = vals[name]
    if "node" in vals:
        spec["nodes"] = vals["node"]
    spec["dir"] = vals.get("dir", "rx" if kind == "emcy" else "both")

    if kind == "delay":
        need(("ms" in vals) != ("syncs" in vals), "ms",
             "delay needs exactly one of ms (milliseconds) or syncs (SYNC cycles)")
    if kind == "corrupt":
        mode = vals.get("mode", "bit")
        need(mode == "dlc" or "dlc" not in vals, "dlc", "dlc is only for mode=dlc")
        need(mode != "dlc" or "n" not in vals, "n", "n is only for mode=bit or mode=byte")
    if kind in ("silent", "emcy"):
        need("node" in vals, "node", f"{kind} needs node=N")
    if kind == "emcy":
        need(len(vals["node"]) == 1, "node", "emcy takes one node")
        need(spec["dir"] != "both", "dir", "emcy is injected on rx (as received) or tx "
                                           "(sent on the bus), not both")
        need(vals.get("frame", True) or vals.get("hook", True), "frame",
             "frame=0 and hook=0 together inject nothing")
    if kind in ("emcy", "kill_rig"):
        need("at" in vals or "t" in vals, "at", f"{kind} needs at=CYCLE or t=SECONDS")
    return FaultSpec(**spec)


# ---------------------------------------------------------------------------------------------
# The compact string form.


def parse_spec(text: str, source: str = "--faults", *, seed: int = 0, sync_id: int = 0x080,
               log_jsonl: str | None = None, key_prefix: str = "") -> FaultPlan:
    """Parse the compact form (grammar in ``docs/faults.md``) into a :class:`FaultPlan`.

    ``""`` and ``"none"`` mean no faults. Any error is one :class:`ConfigError` line naming
    ``source`` (and ``key_prefix``, the config key when the string sits in a YAML file), the
    fault and the parameter.
    """
    return FaultPlan(_parse_faults(text, source, key_prefix), seed, sync_id, log_jsonl)


def _parse_faults(text: Any, source: str, key_prefix: str = "") -> tuple[FaultSpec, ...]:
    pre = f"{key_prefix}." if key_prefix else ""
    if not isinstance(text, str):
        raise ConfigError(source, key_prefix, f"expected a fault string, got {_type_name(text)}")
    if "\n" in text or "\r" in text:
        raise ConfigError(source, key_prefix, "a fault string must be one line")
    if text.strip() in ("", "none"):
        return ()
    parts = text.split(";")
    if parts and not parts[-1].strip():
        parts = parts[:-1]     # a trailing ';' is allowed
    out: list[FaultSpec] = []
    for i, part in enumerate(parts, 1):
        part = part.strip()
        where = f"fault {i}" if len(parts) > 1 else "fault"
        if not part:
            raise ConfigError(source, key_prefix, f"{where}: empty (two ';' in a row?)")
        kind, colon, rest = part.partition(":")
        kind = kind.strip()
        raw: dict[str, str] = {}
        if colon and not rest.strip():
            raise ConfigError(source, f"{pre}{kind}", f"{where}: no parameters after ':'")
        if rest.strip():
            for item in rest.split(","):
                name, eq, value = item.partition("=")
                name, value = name.strip(), value.strip()
                if not eq or not name or not value:
                    raise ConfigError(source, f"{pre}{kind}",
                                      f"{where}: expected name=value, got {item.strip()!r}")
                if name in raw:
                    raise ConfigError(source, f"{pre}{kind}:{name}",
                                      f"{where}: given twice")
                raw[name] = value

        def err(param: str, msg: str, _kind: str = kind, _where: str = where) -> ConfigError:
            key = f"{pre}{_kind}:{param}" if param and param != "kind" else f"{pre}{_kind}"
            return ConfigError(source, key, f"{msg} ({_where}: {part!r})")

        out.append(_build(kind, raw, err))
    return tuple(out)


def _fmt_ms(x: float) -> str:
    """Positional (the ms grammar has no exponent), shortest form that reads back exactly."""
    s = format(Decimal(repr(float(x))), "f")
    return s[:-2] if s.endswith(".0") else s


def format_fault(f: FaultSpec) -> str:
    """The canonical compact form of one fault (``parse_spec`` reads it back unchanged)."""
    p: list[str] = []
    if f.at is not None:
        p.append(f"at={f.at}")
    if f.until is not None:
        p.append(f"until={f.until}")
    if f.t is not None:
        p.append(f"t={f.t!r}")
    if f.t_until is not None:
        p.append(f"t_until={f.t_until!r}")
    if f.nodes:
        p.append("node=" + "|".join(str(n) for n in f.nodes))
    if f.ids is not None:
        p.append("ids=" + "|".join(f"0x{lo:X}" if lo == hi else f"0x{lo:X}-0x{hi:X}"
                                   for lo, hi in f.ids))
    if f.dir != ("rx" if f.kind == "emcy" else "both"):
        p.append(f"dir={f.dir}")
    default = FaultSpec(f.kind)
    for name in ("rate", "count", "seed", "burst", "syncs", "copies", "mode", "n", "dlc", "code",
                 "reg", "frame", "hook"):
        v = getattr(f, name)
        if v == getattr(default, name):
            continue
        if isinstance(v, bool):
            p.append(f"{name}={int(v)}")
        elif name == "code":
            p.append(f"code=0x{v:04X}")
        elif name == "reg":
            p.append(f"reg=0x{v:02X}")
        else:
            p.append(f"{name}={v!r}" if isinstance(v, float) else f"{name}={v}")
    if f.ms is not None:
        lo, hi = f.ms
        p.append(f"ms={_fmt_ms(lo)}" if lo == hi else f"ms={_fmt_ms(lo)}-{_fmt_ms(hi)}")
    return f"{f.kind}:{','.join(p)}" if p else f.kind


# ---------------------------------------------------------------------------------------------
# The faults: config section.


def plan_from_section(section: Any, source: str, key: str = "faults",
                      error: Callable[[str, str], ConfigError] | None = None) -> FaultPlan:
    """A :class:`FaultPlan` from a ``faults:`` mapping (``seed``, ``sync_id``, ``log_jsonl``,
    ``inject``). ``error(key, msg)`` builds the error (default: ``ConfigError(source, key,
    msg)``; :func:`plan_from_config` passes ``cfg.error`` so each key names its own file)."""
    def mk(k: str, msg: str) -> ConfigError:
        return error(k, msg) if error else ConfigError(source, k, msg)

    if section is None:
        return FaultPlan()
    if not isinstance(section, Mapping):
        raise mk(key, f"expected a mapping, got {_type_name(section)}")
    for k in section:
        if k not in SECTION_KEYS:
            raise mk(f"{key}.{k}", f"unknown key{_suggest(str(k), SECTION_KEYS)}")
    try:
        seed = _int(0, 2**64 - 1)(section.get("seed", 0))
    except _Bad as exc:
        raise mk(f"{key}.seed", str(exc)) from None
    try:
        sync_id = _int(0, 0x7FF)(section.get("sync_id", 0x080))
    except _Bad as exc:
        raise mk(f"{key}.sync_id", str(exc)) from None
    log = section.get("log_jsonl", "")
    if log is not None and not isinstance(log, str):
        raise mk(f"{key}.log_jsonl", f"expected a file path string, got {_type_name(log)}")
    inject = section.get("inject")
    faults: list[FaultSpec] = []
    ikey = f"{key}.inject"
    if inject is None:
        pass
    elif isinstance(inject, str):
        faults.extend(_parse_in_config(inject, ikey, mk))
    elif isinstance(inject, list):
        for i, item in enumerate(inject):
            k = f"{ikey}.{i}"
            if isinstance(item, str):
                faults.extend(_parse_in_config(item, k, mk))
            elif isinstance(item, Mapping):
                if "kind" not in item:
                    raise mk(k, f"missing key kind (one of {', '.join(KINDS)})")
                raw = {n: v for n, v in item.items() if n != "kind"}

                def err(param: str, msg: str, _k: str = k) -> ConfigError:
                    return mk(f"{_k}.{param}" if param else _k, msg)

                faults.append(_build(item["kind"], raw, err))
            else:
                raise mk(k, f"expected a fault string or mapping, got {_type_name(item)}")
    else:
        raise mk(ikey, f"expected a list of faults (strings or mappings), "
                       f"got {_type_name(inject)}")
    return FaultPlan(tuple(faults), seed, sync_id, log or None)


def _parse_in_config(text: str, key: str, mk: Callable[[str, str], ConfigError]
                     ) -> tuple[FaultSpec, ...]:
    try:
        return _parse_faults(text, "", key)
    except ConfigError as exc:
        raise mk(exc.key or key, exc.detail) from None


def plan_from_config(cfg: Config, key: str = "faults") -> FaultPlan:
    """The :class:`FaultPlan` of a loaded configuration's ``faults:`` section; errors name the
    file each bad key came from (``cfg.error``)."""
    try:
        section = cfg.get(key)
    except (KeyError, IndexError, TypeError):
        return FaultPlan()
    return plan_from_section(section, cfg.source_of(key), key, cfg.error)


def check_config(cfg: Config) -> None:
    """A config cross-check (for ``stewart_hil.config.schema.CHECKS``): the faults section
    parses. Raises the one-line :class:`ConfigError`."""
    plan_from_config(cfg)


def as_plan(faults: Any, *, source: str = "faults", seed: int | None = None) -> FaultPlan:
    """Anything a wrapper accepts as its faults: ``None``, a compact string, a
    :class:`FaultPlan`, a :class:`FaultSpec` or a sequence of them, a ``faults:`` mapping, or a
    loaded :class:`~stewart_hil.config.loader.Config`. ``seed`` (if given) overrides the plan's."""
    from stewart_hil.config.loader import Config

    if faults is None:
        plan = FaultPlan()
    elif isinstance(faults, FaultPlan):
        plan = faults
    elif isinstance(faults, str):
        plan = parse_spec(faults, source)
    elif isinstance(faults, FaultSpec):
        plan = FaultPlan((faults,))
    elif isinstance(faults, Config):
        plan = plan_from_config(faults)
    elif isinstance(faults, Mapping):
        plan = plan_from_section(faults, source)
    elif isinstance(faults, (list, tuple)) and all(isinstance(f, FaultSpec) for f in faults):
        plan = FaultPlan(tuple(faults))
    else:
        raise ConfigError(source, "", f"cannot make faults from {_type_name(faults)}")
    return plan if seed is None else plan.with_seed(seed)


__all__ = [
    "CORRUPT_MODES", "DIRECTIONS", "FaultPlan", "FaultSpec", "KINDS", "KIND_PARAMS",
    "NODE_COB_BASES", "as_plan", "check_config", "format_fault", "node_cob_ids", "parse_spec",
    "plan_from_config", "plan_from_section",
]
