"""Variants: a law with settings of its own, run and reported next to the plain laws.

A campaign compares *variants*. A plain law (``RJTSC``, ``RJSC``, ``PIDJSC``) is the variant of
that name with the configuration as it is; any other variant is a law with ``--set`` overrides
applied on top of each rig's configuration: tuned gains (``config/tuned/<law>.yaml``), an
ablation (``control.rjtsc.estimator=conservative``), a load change (``rig.load_step=...``).
Rows carry the variant's name in ``variant`` and the report groups by it (docs/study.md,
"Variants").

Two ways to name them:

- on the command line, ``--variant NAME=LAW[+FILE.yaml][+dotted.key=value]...``: each ``+``
  part is a configuration file whose settings become overrides (every leaf of its mapping, its
  ``include:`` keys expanded) or one ``--set`` expression;
- in a file, ``--variants FILE.yaml``, a mapping of names to ``{controller: LAW, include: FILE or
  [FILES], set: [EXPRESSIONS]}`` (paths relative to that file); a value holding ``+`` needs this
  form.

A variant's runs are keyed by their law and overrides (not by the name): two variants that
would run the same thing are refused, and renaming a variant re-labels nothing already stored.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Sequence

from stewart_hil.errors import ConfigError

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config

#: the plain laws (each is a variant of its own name)
LAWS = ("RJTSC", "RJSC", "PIDJSC")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]{0,63}$")


@dataclass(frozen=True)
class Variant:
    """A law and the ``--set`` overrides it runs with; ``origin`` says where it was defined and
    ``parts`` what it was built from (files and expressions, for the report)."""

    name: str
    controller: str
    overrides: tuple[str, ...] = ()
    origin: str = ""
    parts: tuple[str, ...] = ()

    def describe(self) -> dict[str, Any]:
        return {"controller": self.controller, "from": list(self.parts),
                "overrides": list(self.overrides)}


def plain(law: str) -> Variant:
    return Variant(law, law, (), "", ())


def _value_text(v: Any) -> str:
    """A leaf as ``--set`` reads it back exactly (JSON is YAML flow; floats keep every digit)."""
    return json.dumps(v)


def _leaves(tree: Any, prefix: str = "") -> list[tuple[str, Any]]:
    if isinstance(tree, dict) and tree:
        out: list[tuple[str, Any]] = []
        for k, v in tree.items():
            out += _leaves(v, f"{prefix}.{k}" if prefix else str(k))
        return out
    return [(prefix, tree)]


def file_overrides(path: str | Path, label: str | None = None) -> list[str]:
    """Every leaf of a configuration file (``include:`` expanded) as a ``--set`` expression,
    in file order. A list is one leaf (it replaces the default list as a file would)."""
    from stewart_hil.config.loader import _resolve_includes, load_yaml_file

    path = Path(path)
    label = label or str(path)
    data = load_yaml_file(path, label)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(label, "", "a configuration file must hold a mapping")
    tree = _resolve_includes(data, label, path.parent, "", {})
    return [f"{k}={_value_text(v)}" for k, v in _leaves(tree) if k]


def _check_name(name: str, origin: str) -> None:
    if not _NAME.match(name):
        raise ConfigError(origin, name, "a variant's name is 1-64 letters, digits and _ . + - "
                                        "(no / or =), starting with a letter or digit")
    if name in LAWS:
        raise ConfigError(origin, name, f"{name} is the plain law; name the variant otherwise "
                                        f"(e.g. {name}-tuned)")


def _check_law(law: str, origin: str, name: str) -> None:
    if law not in LAWS:
        raise ConfigError(origin, name, f"unknown controller {law!r} (one of {', '.join(LAWS)})")


def parse_variant(text: str, base: Path | None = None) -> Variant:
    """``NAME=LAW[+FILE][+dotted.key=value]...`` (``--variant``). Files relative to ``base``
    (default: the working directory)."""
    origin = f"--variant {text}"
    name, sep, rest = text.partition("=")
    name = name.strip()
    if not sep or not rest.strip():
        raise ConfigError(origin, name, "expected NAME=LAW[+FILE.yaml][+dotted.key=value]...")
    _check_name(name, origin)
    law, *parts = [p.strip() for p in rest.split("+")]
    _check_law(law, origin, name)
    overrides: list[str] = []
    for part in parts:
        if not part:
            raise ConfigError(origin, name, "an empty '+' part")
        if "=" in part:
            from stewart_hil.config.loader import parse_set

            parse_set(part)
            overrides.append(part)
        else:
            f = Path(part) if base is None or Path(part).is_absolute() else base / part
            if not f.is_file():
                raise ConfigError(origin, part, "no such file (a '+' part is a YAML file or a "
                                                "dotted.key=value expression)")
            overrides += file_overrides(f)
    return Variant(name, law, tuple(overrides), origin, tuple(parts))


def load_variants(path: str | Path) -> list[Variant]:
    """The variants of a ``--variants`` file: ``NAME: {controller, include, set}``."""
    from stewart_hil.config.loader import load_yaml_file, parse_set

    path = Path(path)
    label = str(path)
    data = load_yaml_file(path, label)
    if not isinstance(data, dict) or not data:
        raise ConfigError(label, "", "a variants file holds a mapping of names to "
                                     "{controller: LAW, include: FILE, set: [dotted.key=value]}")
    out = []
    for name, body in data.items():
        name = str(name)
        _check_name(name, label)
        if not isinstance(body, dict):
            raise ConfigError(label, name, "expected {controller: LAW, include: ..., set: [...]}")
        unknown = sorted(set(body) - {"controller", "include", "set", "note"})
        if unknown:
            raise ConfigError(label, f"{name}.{unknown[0]}", "unknown key (controller, include, "
                                                             "set, note)")
        law = body.get("controller")
        _check_law(str(law), label, f"{name}.controller")
        inc = body.get("include") or []
        inc = [inc] if isinstance(inc, str) else inc
        sets = body.get("set") or []
        if not isinstance(inc, list) or not all(isinstance(i, str) for i in inc):
            raise ConfigError(label, f"{name}.include", "expected a file path or a list of them")
        if not isinstance(sets, list) or not all(isinstance(x, str) for x in sets):
            raise ConfigError(label, f"{name}.set", "expected a list of dotted.key=value strings")
        overrides: list[str] = []
        for f in inc:
            fp = Path(f) if Path(f).is_absolute() else path.parent / f
            if not fp.is_file():
                raise ConfigError(label, f"{name}.include", f"no such file: {f}")
            overrides += file_overrides(fp, f)
        for x in sets:
            try:
                parse_set(x)
            except ConfigError as exc:
                raise ConfigError(label, f"{name}.set", str(exc)) from exc
            overrides.append(x)
        out.append(Variant(name, str(law), tuple(overrides), label, tuple(inc) + tuple(sets)))
    return out


def select(defined: Sequence[Variant], wanted: Iterable[str] | None) -> list[Variant]:
    """The variants a campaign runs: ``wanted`` names (plain laws or defined variants, in that
    order), else every defined variant, else the three plain laws. Refuses two variants with
    the same law and overrides (they would be the same runs under two names)."""
    by_name: dict[str, Variant] = {}
    for v in defined:
        if v.name in by_name:
            raise ConfigError(v.origin, v.name, f"variant {v.name} is defined twice")
        by_name[v.name] = v
    if wanted is None:
        chosen = list(defined) if defined else [plain(law) for law in LAWS]
    else:
        chosen = []
        for w in wanted:
            if w in LAWS:
                chosen.append(plain(w))
            elif w in by_name:
                chosen.append(by_name[w])
            else:
                raise ConfigError("--controllers", w, "unknown controller (a law: "
                                  + ", ".join(LAWS) + ("; or a defined variant: "
                                                       + ", ".join(by_name) if by_name else "")
                                  + ")")
    seen: dict[tuple[str, tuple[str, ...]], str] = {}
    names: set[str] = set()
    for v in chosen:
        if v.name in names:
            raise ConfigError("--controllers", v.name, "named twice")
        names.add(v.name)
        k = (v.controller, v.overrides)
        if k in seen:
            raise ConfigError(v.origin or "--controllers", v.name,
                              f"runs exactly what {seen[k]} runs (same law and overrides)")
        seen[k] = v.name
    return chosen


def validate(variants: Sequence[Variant], cfg: "Config") -> None:
    """Each variant's overrides load over ``cfg`` (a one-line error naming the variant
    otherwise), before anything runs."""
    from stewart_hil.config import load_config

    for v in variants:
        if not v.overrides:
            continue
        try:
            load_config(sets=list(v.overrides), base=cfg)
        except ConfigError as exc:
            raise ConfigError(v.origin or "--variant", v.name, str(exc)) from exc
