"""The uncertainty model (``config/uncertainty.yaml``): random rigs, reproducible and valid.

Every entry of the ``uncertainty`` section draws the ``rig.*`` key of the same path. A draw is a
function of (study seed, rig index, key) alone: each key has its own random stream,
``numpy.random.default_rng([seed, index, crc32(key)])``, so rig 7 of seed 3 is the same rig
whoever draws it and however many rigs the study has, and changing one entry leaves every other
key's draws alone. ``rig.seed`` (noise streams, joint displacements) is drawn from its own
stream too.

The principal moments of inertia are redrawn (from the same stream) until they form a rigid
body (A + B >= C for every pair): the draws are the configured distribution conditioned on
validity. Every drawn rig is validated as a whole configuration before it is used.

A drawn rig is a complete configuration file (:func:`rig_config_text`): the campaign's resolved
settings that differ from the defaults plus the whole drawn ``rig:`` section, which ``stewart-hil
sim --config FILE`` and ``stewart-hil compare --config FILE`` take as it is.
"""

from __future__ import annotations

import copy
import math
import zlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config

F64 = NDArray[np.float64]

DISTS = ("uniform", "normal", "loguniform", "fixed")
#: redraws of a rigid body's moments before the ranges are declared to hold none (a draw from
#: sensible ranges needs one or two)
MAX_REDRAWS = 1000
#: rig.seed is drawn in [0, SEED_LIMIT)
SEED_LIMIT = 2**31 - 1
#: keys whose value must be a rigid body's principal moments
INERTIA_KEYS = ("rig.inertia_kgm2",)


@dataclass(frozen=True)
class Distribution:
    """One drawn rig key. ``low``/``high`` have shape (n,) for a list-valued key (``size`` n),
    shape () for a scalar one (``size`` None); SI units of the key."""

    key: str
    dist: str
    low: F64
    high: F64
    size: int | None

    def sample(self, rng: np.random.Generator) -> float | list[float]:
        shape = () if self.size is None else (self.size,)
        lo = np.broadcast_to(self.low, shape)
        hi = np.broadcast_to(self.high, shape)
        if self.dist == "uniform":
            x = rng.uniform(lo, hi)
        elif self.dist == "loguniform":
            x = np.exp(rng.uniform(np.log(lo), np.log(hi)))
        elif self.dist == "normal":
            x = _truncated_normal(rng, lo, hi)
        else:
            raise ValueError(f"{self.key}: {self.dist} is not a drawn distribution")
        x = np.clip(np.asarray(x, dtype=float), lo, hi)      # log/exp rounding at the ends
        return [float(v) for v in x] if self.size is not None else float(x)


def _truncated_normal(rng: np.random.Generator, lo: F64, hi: F64) -> F64:
    """Normal with mean (lo + hi) / 2 and sigma (hi - lo) / 4, redrawn outside [lo, hi]."""
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    mean, sd = 0.5 * (lo + hi), 0.25 * (hi - lo)
    x = rng.normal(mean, np.maximum(sd, 0.0))
    for _ in range(MAX_REDRAWS):
        bad = (x < lo) | (x > hi)
        if not np.any(bad):
            break
        x = np.where(bad, rng.normal(mean, np.maximum(sd, 0.0)), x)
    return np.asarray(x)


def _leaves(tree: dict[str, Any], prefix: str = "") -> list[tuple[str, dict[str, Any]]]:
    """(relative path, entry) of every entry (a mapping with ``dist``) of the section, in order."""
    out: list[tuple[str, dict[str, Any]]] = []
    for k, v in tree.items():
        path = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict) and "dist" in v:
            out.append((path, v))
        elif isinstance(v, dict):
            out.extend(_leaves(v, path))
    return out


def _rig_value(cfg: "Config", key: str) -> Any:
    node: Any = cfg.data
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def _bounds(cfg: "Config", ukey: str, name: str, value: Any, size: int | None) -> F64:
    """``low``/``high`` of one entry as an array of the key's shape; a one-line error else."""
    key = f"{ukey}.{name}"
    if isinstance(value, bool) or not isinstance(value, (int, float, list)):
        raise cfg.error(key, f"expected a number or a list of numbers, got {value!r}")
    if isinstance(value, list):
        if size is None:
            raise cfg.error(key, "expected a number (the rig key is a number), got a list")
        if len(value) != size:
            raise cfg.error(key, f"expected {size} elements (one per element of the rig key) "
                                 f"or one number, got {len(value)}")
        for i, v in enumerate(value):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise cfg.error(f"{key}.{i}", f"expected a finite number, got {v!r}")
        return np.asarray(value, dtype=float)
    if not math.isfinite(float(value)):
        raise cfg.error(key, f"must be a finite number, got {value!r}")
    arr = np.asarray(float(value))
    return arr if size is None else np.full(size, float(value))


def distributions(cfg: "Config") -> list[Distribution]:
    """The drawn keys of ``cfg``'s uncertainty section, validated (one-line :class:`ConfigError`
    naming the file and key: a range the rig key's own limits refuse, low > high, a loguniform
    range reaching 0, inertia ranges that hold no rigid body). ``fixed`` entries are left out."""
    from stewart_hil.config.loader import _rule_for
    from stewart_hil.config.schema import RULES

    out: list[Distribution] = []
    for rel, entry in _leaves(cfg["uncertainty"]):
        ukey = f"uncertainty.{rel}"
        key = f"rig.{rel}"
        target = _rig_value(cfg, key)
        if target is None or isinstance(target, (dict, str, bool)):
            raise cfg.error(ukey, f"draws {key}, which is not a numeric rig key")
        dist = entry["dist"]
        if dist not in DISTS:
            raise cfg.error(f"{ukey}.dist", f"must be one of {', '.join(DISTS)}; got {dist!r}")
        if dist == "fixed":
            continue
        size = len(target) if isinstance(target, list) else None
        lo = _bounds(cfg, ukey, "low", entry.get("low"), size)
        hi = _bounds(cfg, ukey, "high", entry.get("high"), size)
        if np.any(lo > hi):
            raise cfg.error(f"{ukey}.low", f"low {lo.tolist()} exceeds high {hi.tolist()}")
        if dist == "loguniform" and np.any(lo <= 0.0):
            raise cfg.error(f"{ukey}.low", f"a loguniform range needs low > 0, got {lo.tolist()}")
        elem = f"{key}.0" if size is not None else key
        rule = _rule_for(elem, RULES)
        if rule is not None:
            for name, arr in (("low", lo), ("high", hi)):
                for v in np.atleast_1d(arr):
                    bad = ((rule.gt is not None and not v > rule.gt)
                           or (rule.ge is not None and not v >= rule.ge)
                           or (rule.lt is not None and not v < rule.lt)
                           or (rule.le is not None and not v <= rule.le))
                    if bad:
                        lim = ", ".join(f"{op} {x:g}" for op, x in (
                            (">", rule.gt), (">=", rule.ge), ("<", rule.lt), ("<=", rule.le))
                            if x is not None)
                        raise cfg.error(f"{ukey}.{name}", f"{v:g} lies outside what {key} "
                                                          f"accepts ({lim})")
        if key in INERTIA_KEYS:
            _check_inertia_box(cfg, ukey, lo, hi)
        out.append(Distribution(key, dist, lo, hi, size))
    return out


def _check_inertia_box(cfg: "Config", ukey: str, lo: F64, hi: F64) -> None:
    """Some rigid body lies in the box [lo, hi]^3: the body whose largest moment is smallest
    against the others (each axis at its low end for the candidate largest, high for the rest)."""
    from stewart_hil.config.schema import triangle_violation

    for i in range(3):
        m = [float(hi[j]) if j != i else float(lo[i]) for j in range(3)]
        if triangle_violation(m) is None:
            return
    raise cfg.error(f"{ukey}.low", f"no rigid body has principal moments in the ranges "
                                   f"{lo.tolist()} .. {hi.tolist()} (A + B >= C for every pair)")


def check_config(cfg: "Config") -> None:
    """The uncertainty section is drawable (the loader's cross-check; see :func:`distributions`)."""
    distributions(cfg)


def _stream(seed: int, index: int, key: str) -> np.random.Generator:
    return np.random.default_rng([int(seed), int(index), zlib.crc32(key.encode())])


def draw(cfg: "Config", seed: int, index: int) -> dict[str, Any]:
    """The drawn rig ``index`` of study ``seed``: {rig key: value}, ``rig.seed`` included."""
    from stewart_hil.config.schema import triangle_violation

    if seed < 0 or index < 0:
        raise ValueError("seed and index must be >= 0")
    out: dict[str, Any] = {}
    for d in distributions(cfg):
        rng = _stream(seed, index, d.key)
        value = d.sample(rng)
        if d.key in INERTIA_KEYS:
            for _ in range(MAX_REDRAWS):
                if triangle_violation(value) is None:   # type: ignore[arg-type]
                    break
                value = d.sample(rng)
            else:
                raise cfg.error(f"uncertainty.{d.key[4:]}", f"{MAX_REDRAWS} draws gave no rigid "
                                                            f"body: the ranges hold too few")
        out[d.key] = value
    out["rig.seed"] = int(_stream(seed, index, "rig.seed").integers(0, SEED_LIMIT))
    return out


def parameter_columns(values: dict[str, Any]) -> dict[str, float]:
    """A draw flattened to named numbers: ``rig.friction.spread`` -> ``p_friction_spread_0`` ..
    ``_5``, ``rig.mass_kg`` -> ``p_mass_kg`` (SQL-safe names, the keys' SI units)."""
    out: dict[str, float] = {}
    for key, v in values.items():
        name = "p_" + key.removeprefix("rig.").replace(".", "_")
        if isinstance(v, list):
            for i, x in enumerate(v):
                out[f"{name}_{i}"] = float(x)
        else:
            out[name] = float(v)
    return out


def apply(data: dict[str, Any], values: dict[str, Any]) -> dict[str, Any]:
    """A copy of the configuration tree ``data`` with the drawn ``values`` set."""
    out = copy.deepcopy(data)
    for key, v in values.items():
        node = out
        parts = key.split(".")
        for p in parts[:-1]:
            node = node[p]
        node[parts[-1]] = copy.deepcopy(v)
    return out


def difference(data: Any, base: Any) -> Any:
    """The parts of ``data`` that differ from ``base`` (mappings recursively; any other value,
    lists included, whole). None when nothing differs."""
    if isinstance(data, dict) and isinstance(base, dict):
        out = {}
        for k, v in data.items():
            if k not in base:
                out[k] = copy.deepcopy(v)
                continue
            d = difference(v, base[k])
            if d is not None:
                out[k] = d
        return out or None
    return None if data == base else copy.deepcopy(data)


def rig_config(cfg: "Config", seed: int, index: int) -> dict[str, Any]:
    """The configuration tree of drawn rig ``index``: what ``cfg`` sets beyond the defaults
    (not the sections of how campaigns run, ``NOT_IN_RUNS``), and the whole drawn ``rig``
    section (paths absolute: the file may live anywhere)."""
    from stewart_hil.config.loader import defaults
    from stewart_hil.study.campaign import NOT_IN_RUNS

    base, _ = defaults(cfg.root)
    values = draw(cfg, seed, index)
    data = apply(cfg.to_dict(), values)
    out = difference(data, base) or {}
    for section in NOT_IN_RUNS:
        out.pop(section, None)
    out["rig"] = data["rig"]
    if "drive" in out and "eds" in out["drive"]:
        out["drive"]["eds"] = str(cfg.path("drive.eds").resolve())
    return out


def rig_config_text(cfg: "Config", seed: int, index: int, header: str = "") -> str:
    """:func:`rig_config` as the text of a YAML configuration file."""
    import yaml

    head = "".join(f"# {line}\n" for line in header.splitlines())
    return head + yaml.safe_dump(rig_config(cfg, seed, index), sort_keys=False,
                                 default_flow_style=None, width=100)
