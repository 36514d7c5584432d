"""One configuration loader for every command.

The defaults in ``config/*.yaml`` define the schema: every key they hold is known, its type is the
type of its default, and a numeric list has the length of its default. A user file
(``--config FILE``) is merged over the defaults and ``--set dotted.key=value`` overrides are
applied last. Everything is validated before anything runs; every error is one line that names the
file (or the ``--set`` option) and the dotted key at fault.

Any mapping may hold ``include: FILE`` (a path relative to the file that names it): the included
file's mapping is merged under that mapping first, so an identified ``friction.yaml`` can be
plugged in as it is: ``cylinder: {friction: {include: out/friction.yaml}}``.
"""

from __future__ import annotations

import copy
import difflib
import fnmatch
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import yaml

from stewart_hil.errors import ConfigError

MAX_DEPTH = 32
MAX_FILE_BYTES = 4 * 1024 * 1024


CONFIG_DIR_ENV = "STEWART_HIL_CONFIG_DIR"


def config_dir() -> Path:
    """The directory of the default configuration: the first of

    1. ``$STEWART_HIL_CONFIG_DIR``, when set and not empty (used as it is, even if it is wrong:
       loading it then names it);
    2. ``stewart_hil/_config/`` inside the installed package, when it holds ``*.yaml``: a wheel
       ships the repository's ``config/`` there (``pyproject.toml``, package data);
    3. ``config/`` of the source checkout the package is imported from (an editable install, or
       the checkout on ``sys.path``), so that edits there take effect at once.

    When neither 2 nor 3 exists, 2 is returned and loading names it. docs/install.md,
    "Where the configuration comes from".
    """
    return _config_dir(os.environ.get(CONFIG_DIR_ENV), Path(__file__).resolve().parents[1])


def _config_dir(env: str | None, package: Path) -> Path:
    """:func:`config_dir` for the environment value ``env`` and the package directory."""
    if env:
        return Path(env)
    packaged = package / "_config"
    if any(packaged.glob("*.yaml")):
        return packaged
    checkout = package.parent
    if (checkout / "pyproject.toml").is_file() and (checkout / "config").is_dir():
        return checkout / "config"
    return packaged


# --------------------------------------------------------------------------------------------
# YAML reading: safe, no aliases (no exponential blow-up), bounded depth and size.


class _NoAliasLoader(yaml.SafeLoader):
    def compose_node(self, parent: Any, index: Any) -> Any:  # type: ignore[override]
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.constructor.ConstructorError(
                None, None, "YAML aliases are not allowed in configuration", event.start_mark
            )
        return super().compose_node(parent, index)

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:  # type: ignore[override]
        seen: set[Any] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            try:
                dup = key in seen
            except TypeError:
                dup = False
            if dup:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r}", key_node.start_mark
                )
            try:
                seen.add(key)
            except TypeError:
                pass
        return super().construct_mapping(node, deep=deep)


# YAML 1.1 (PyYAML) reads 1e-5 or 1e999 as strings; accept YAML 1.2 floats as numbers.
import re as _re  # noqa: E402

_NoAliasLoader.yaml_implicit_resolvers = {
    k: list(v) for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()}
_NoAliasLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    _re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


def _depth(obj: Any, limit: int = MAX_DEPTH) -> int:
    stack = [(obj, 1)]
    deepest = 0
    while stack:
        node, d = stack.pop()
        deepest = max(deepest, d)
        if d > limit:
            return d
        if isinstance(node, dict):
            stack.extend((v, d + 1) for v in node.values())
        elif isinstance(node, list):
            stack.extend((v, d + 1) for v in node)
    return deepest


def load_yaml_file(path: str | Path, label: str | None = None) -> Any:
    """Read one YAML file safely; any problem is a one-line :class:`ConfigError`."""
    p = Path(path)
    src = label or str(path)
    try:
        size = p.stat().st_size
    except OSError as exc:
        raise ConfigError(src, "", f"cannot read: {exc.strerror or exc}") from exc
    if size > MAX_FILE_BYTES:
        raise ConfigError(src, "", f"file too large ({size} bytes, limit {MAX_FILE_BYTES})")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(src, "", f"cannot read: {exc}") from exc
    return parse_yaml_text(text, src)


def parse_yaml_text(text: str, src: str) -> Any:
    try:
        data = yaml.load(text, Loader=_NoAliasLoader)  # noqa: S506 - SafeLoader subclass
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        raise ConfigError(src, "", f"invalid YAML: {where}{exc.problem or exc.context}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(src, "", f"invalid YAML: {exc}") from exc
    except RecursionError as exc:
        raise ConfigError(src, "", "invalid YAML: nested too deeply") from exc
    if _depth(data) > MAX_DEPTH:
        raise ConfigError(src, "", f"nested deeper than {MAX_DEPTH} levels")
    return data


# --------------------------------------------------------------------------------------------
# Merging with provenance.


def _dotted(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key


def _resolve_includes(tree: Any, src: str, base: Path, prefix: str, sources: dict[str, str],
                      depth: int = 0) -> Any:
    """Expand ``include:`` keys, recording for every leaf the file it came from."""
    if depth > 8:
        raise ConfigError(src, prefix, "includes nested more than 8 deep")
    if isinstance(tree, dict):
        out: dict[str, Any] = {}
        if "include" in tree:
            inc = tree["include"]
            if not isinstance(inc, str):
                raise ConfigError(src, _dotted(prefix, "include"), "expected a file path string")
            inc_path = (base / inc) if not Path(inc).is_absolute() else Path(inc)
            inc_data = load_yaml_file(inc_path, str(inc_path))
            if not isinstance(inc_data, dict):
                raise ConfigError(str(inc_path), prefix, "an included file must hold a mapping")
            out = _resolve_includes(inc_data, str(inc_path), inc_path.parent, prefix, sources,
                                    depth + 1)
        for k, v in tree.items():
            if k == "include":
                continue
            if not isinstance(k, str):
                raise ConfigError(src, _dotted(prefix, str(k)), "keys must be strings")
            key = _dotted(prefix, k)
            val = _resolve_includes(v, src, base, key, sources, depth)
            if isinstance(val, dict) and isinstance(out.get(k), dict):
                out[k] = _merge(out[k], val)
            else:
                out[k] = val
            sources.setdefault(key, src)
            if not isinstance(v, dict):
                sources[key] = src
        return out
    if isinstance(tree, list):
        return [_resolve_includes(v, src, base, f"{prefix}.{i}", sources, depth)
                for i, v in enumerate(tree)]
    return tree


def _merge(base: Any, over: Any) -> Any:
    if isinstance(base, dict) and isinstance(over, dict):
        out = dict(base)
        for k, v in over.items():
            out[k] = _merge(base[k], v) if k in base else v
        return out
    return over


def _leaf_sources(tree: Any, src: str, prefix: str, sources: dict[str, str]) -> None:
    if isinstance(tree, dict):
        for k, v in tree.items():
            key = _dotted(prefix, str(k))
            sources[key] = src
            _leaf_sources(v, src, key, sources)
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            _leaf_sources(v, src, f"{prefix}.{i}", sources)


def parse_set(expr: str) -> tuple[str, Any]:
    """``a.b.c=value`` -> ("a.b.c", value); the value is read as a YAML scalar or flow list."""
    if "=" not in expr:
        raise ConfigError(f"--set {expr}", "", "expected dotted.key=value")
    key, _, raw = expr.partition("=")
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ConfigError(f"--set {expr}", key, "expected dotted.key=value")
    value = parse_yaml_text(raw, f"--set {key}") if raw.strip() else ""
    return key, value


def _set_dotted(tree: dict[str, Any], key: str, value: Any, src: str) -> None:
    parts = key.split(".")
    node: Any = tree
    for i, part in enumerate(parts[:-1]):
        nxt = node.get(part) if isinstance(node, dict) else None
        if isinstance(node, list) and part.isdigit() and int(part) < len(node):
            nxt = node[int(part)]
            if not isinstance(nxt, (dict, list)):
                raise ConfigError(src, key, f"{'.'.join(parts[:i + 1])} is not a mapping")
            node = nxt
            continue
        if not isinstance(nxt, (dict, list)):
            if isinstance(node, dict) and part not in node:
                raise ConfigError(src, key, f"unknown key{_suggest(key, None)}")
            raise ConfigError(src, key, f"{'.'.join(parts[:i + 1])} is not a mapping")
        node = nxt
    last = parts[-1]
    if isinstance(node, list):
        if not last.isdigit() or int(last) >= len(node):
            raise ConfigError(src, key, "no such list element")
        node[int(last)] = value
    else:
        node[last] = value


# --------------------------------------------------------------------------------------------
# Validation: schema from the defaults plus range rules and cross-checks.


@dataclass(frozen=True)
class Rule:
    """Constraints on one (glob-matched) dotted key. List elements match ``*``."""

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple[Any, ...] | None = None
    any_length: bool = False   # a list whose length may differ from its default
    any_type: bool = False     # skip type inference (free-form, e.g. fit statistics)
    nullable: bool = False     # null is allowed whatever the default (it means "not set")
    length: int | None = None  # with nullable and a null default: set, a list of this many numbers


_KNOWN_KEYS_CACHE: list[str] = []


def _suggest(key: str, known: Iterable[str] | None) -> str:
    pool = list(known) if known is not None else _KNOWN_KEYS_CACHE
    close = difflib.get_close_matches(key, pool, n=1, cutoff=0.75)
    return f" (did you mean {close[0]}?)" if close else ""


def _norm(key: str) -> str:
    return ".".join("*" if p.isdigit() else p for p in key.split("."))


_RULE_CACHE: dict[tuple[int, str], tuple[dict[str, Rule], Rule | None]] = {}


def _rule_for(key: str, rules: dict[str, Rule]) -> Rule | None:
    """The first rule whose pattern matches ``key`` (digits as ``*``); memoised per rules table
    (a configuration is validated several times per run: each override re-validates)."""
    nk = _norm(key)
    ck = (id(rules), nk)
    hit = _RULE_CACHE.get(ck)
    if hit is not None and hit[0] is rules:
        return hit[1]
    found = None
    for pattern, rule in rules.items():
        if fnmatch.fnmatchcase(nk, pattern):
            found = rule
            break
    if len(_RULE_CACHE) < 100_000:
        _RULE_CACHE[ck] = (rules, found)
    return found


def _type_name(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, int):
        return "an integer"
    if isinstance(v, float):
        return "a number"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, (list, tuple)):
        return "a list"
    if isinstance(v, dict):
        return "a mapping"
    return type(v).__name__


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _check_range(v: Any, rule: Rule | None, src: str, key: str) -> None:
    if isinstance(v, float) and not math.isfinite(v):
        raise ConfigError(src, key, f"must be a finite number, got {v!r}")
    if rule is None:
        return
    if rule.choices is not None and v not in rule.choices:
        raise ConfigError(src, key, f"must be one of {', '.join(map(str, rule.choices))}; got {v!r}")
    if _is_num(v):
        if rule.gt is not None and not v > rule.gt:
            raise ConfigError(src, key, f"out of range: {v!r} must be > {rule.gt:g}")
        if rule.ge is not None and not v >= rule.ge:
            raise ConfigError(src, key, f"out of range: {v!r} must be >= {rule.ge:g}")
        if rule.lt is not None and not v < rule.lt:
            raise ConfigError(src, key, f"out of range: {v!r} must be < {rule.lt:g}")
        if rule.le is not None and not v <= rule.le:
            raise ConfigError(src, key, f"out of range: {v!r} must be <= {rule.le:g}")


def validate_tree(value: Any, default: Any, key: str, sources: dict[str, str], fallback_src: str,
                  rules: dict[str, Rule]) -> Any:
    """Check ``value`` against the shape of ``default``; return it with ints widened to floats
    where the default is a float. Raises a one-line :class:`ConfigError`."""
    src = sources.get(key, fallback_src)
    rule = _rule_for(key, rules) if key else None
    if rule is not None and rule.any_type:
        _check_finite_tree(value, src, key)
        return value
    if value is None and default is not None:
        if rule is not None and rule.nullable:
            return None
        raise ConfigError(src, key, "missing key (no value given)")
    if isinstance(default, dict):
        if not isinstance(value, dict):
            raise ConfigError(src, key, f"expected a mapping, got {_type_name(value)}")
        out = {}
        for k, v in value.items():
            sub = _dotted(key, str(k))
            if k not in default:
                raise ConfigError(sources.get(sub, src), sub,
                                  f"unknown key{_suggest(sub, _flatten_keys(default, key))}")
            out[k] = validate_tree(v, default[k], sub, sources, src, rules)
        for k in default:
            if k not in value:
                raise ConfigError(src, _dotted(key, k), "missing key")
        return out
    if isinstance(default, list):
        if not isinstance(value, list):
            raise ConfigError(src, key, f"expected a list, got {_type_name(value)}")
        if rule is None or not rule.any_length:
            if len(value) != len(default):
                raise ConfigError(src, key, f"expected {len(default)} elements, got {len(value)}")
        if not default:
            return value
        return [validate_tree(v, default[min(i, len(default) - 1)], f"{key}.{i}", sources, src,
                              rules) for i, v in enumerate(value)]
    if default is None:
        _check_finite_tree(value, src, key)
        if rule is not None and rule.nullable and rule.length is not None and value is not None:
            if not isinstance(value, list) or len(value) != rule.length:   # a list or null
                raise ConfigError(src, key, f"expected a list of {rule.length} numbers or null, "
                                            f"got {_type_name(value)} {value!r}")
            out_list = []
            for i, v in enumerate(value):
                if not _is_num(v):
                    raise ConfigError(src, f"{key}.{i}", f"expected a number, got "
                                                         f"{_type_name(v)} {v!r}")
                _check_range(float(v), rule, src, f"{key}.{i}")
                out_list.append(float(v))
            return out_list
        if rule is not None and rule.nullable and value is not None:
            if not _is_num(value):     # a number that may be null (not set)
                raise ConfigError(src, key, f"expected a number or null, got "
                                            f"{_type_name(value)} {value!r}")
            value = float(value)
        _check_range(value, rule, src, key)
        return value
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(src, key, f"expected a boolean, got {_type_name(value)} {value!r}")
    elif isinstance(default, int):
        if not (isinstance(value, int) and not isinstance(value, bool)):
            raise ConfigError(src, key, f"expected an integer, got {_type_name(value)} {value!r}")
    elif isinstance(default, float):
        if not _is_num(value):
            raise ConfigError(src, key, f"expected a number, got {_type_name(value)} {value!r}")
        value = float(value)
    elif isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(src, key, f"expected a string, got {_type_name(value)} {value!r}")
    _check_range(value, rule, src, key)
    return value


def _check_finite_tree(value: Any, src: str, key: str) -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(src, key, f"must be a finite number, got {value!r}")
    if isinstance(value, dict):
        for k, v in value.items():
            _check_finite_tree(v, src, _dotted(key, str(k)))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _check_finite_tree(v, src, f"{key}.{i}")


def _flatten_keys(tree: Any, prefix: str = "") -> list[str]:
    out: list[str] = []
    if isinstance(tree, dict):
        for k, v in tree.items():
            key = _dotted(prefix, str(k))
            out.append(key)
            out.extend(_flatten_keys(v, key))
    return out


# --------------------------------------------------------------------------------------------


@dataclass
class Config:
    """A validated configuration tree with the file each value came from."""

    data: dict[str, Any]
    sources: dict[str, str] = field(default_factory=dict)
    root: Path = field(default_factory=config_dir)

    def get(self, key: str) -> Any:
        node: Any = self.data
        for part in key.split("."):
            node = node[int(part)] if isinstance(node, list) else node[part]
        return node

    def __getitem__(self, section: str) -> Any:
        return self.data[section]

    def source_of(self, key: str) -> str:
        while key:
            if key in self.sources:
                return self.sources[key]
            key = key.rpartition(".")[0]
        return "<defaults>"

    def set_beyond_defaults(self, key: str) -> bool:
        """Whether ``key`` (or a key under it) was set beyond the default files: by a user file,
        a file it includes, or ``--set``. A configuration made without its sources (a tree
        read back from a run's summary) holds defaults only."""
        labels = _default_labels(self.root)
        if self.source_of(key) not in labels:
            return True
        prefix = key + "."
        return any(k.startswith(prefix) and v not in labels for k, v in self.sources.items())

    def error(self, key: str, message: str) -> ConfigError:
        """A :class:`ConfigError` for ``key``, naming the file the value came from."""
        return ConfigError(self.source_of(key), key, message)

    def path(self, key: str) -> Path:
        """A path-valued key, resolved against the directory of the file that set it."""
        value = Path(self.get(key))
        if value.is_absolute():
            return value
        src = self.source_of(key)
        if src.startswith("--set") or src.startswith("<"):
            base = Path.cwd() if src.startswith("--set") else self.root
        else:
            base = Path(src).parent
        cand = base / value
        if not cand.exists() and (self.root / value).exists():
            return self.root / value
        return cand

    def with_overrides(self, sets: Iterable[str]) -> "Config":
        return load_config(user_file=None, sets=list(sets), base=self)

    def to_dict(self) -> dict[str, Any]:
        return copy.deepcopy(self.data)


def _load_defaults(root: Path) -> tuple[dict[str, Any], dict[str, str]]:
    data: dict[str, Any] = {}
    sources: dict[str, str] = {}
    files = sorted(root.glob("*.yaml"))
    if not files:
        env = os.environ.get(CONFIG_DIR_ENV)
        how = f" (from {CONFIG_DIR_ENV})" if env and Path(env) == root else ""
        raise ConfigError(str(root), "", f"no default configuration files (*.yaml) found{how}")
    for f in files:
        label = _label(f, root)
        tree = load_yaml_file(f, label)
        if not isinstance(tree, dict):
            raise ConfigError(label, "", "a configuration file must hold a mapping")
        tree = _resolve_includes(tree, label, f.parent, "", sources)
        for section in tree:
            if section in data:
                raise ConfigError(label, section, "section defined by two default files")
        data.update(tree)
        _leaf_sources(tree, label, "", sources)
    return data, sources


def _label(path: Path, root: Path) -> str:
    try:
        return str(Path("config") / path.relative_to(root))
    except ValueError:
        return str(path)


_DEFAULTS_CACHE: dict[str, tuple[dict[str, Any], dict[str, str]]] = {}


def defaults(root: Path | None = None) -> tuple[dict[str, Any], dict[str, str]]:
    root = root or config_dir()
    key = str(root.resolve())
    if key not in _DEFAULTS_CACHE:
        _DEFAULTS_CACHE[key] = _load_defaults(root)
    d, s = _DEFAULTS_CACHE[key]
    return copy.deepcopy(d), dict(s)


def _default_labels(root: Path) -> frozenset[str]:
    """The source labels of the default files (and the files they include)."""
    key = str(root.resolve())
    if key not in _DEFAULTS_CACHE:
        defaults(root)
    return frozenset(_DEFAULTS_CACHE[key][1].values()) | {"<defaults>"}


def load_config(user_file: str | Path | None = None, sets: Iterable[str] = (),
                base: Config | None = None, root: Path | None = None) -> Config:
    """Defaults, then ``user_file`` merged over them, then ``--set`` overrides; validated."""
    from stewart_hil.config.schema import CHECKS, RULES

    root = root or config_dir()
    schema, def_sources = defaults(root)
    _KNOWN_KEYS_CACHE[:] = _flatten_keys(schema)
    if base is not None:
        data, sources = copy.deepcopy(base.data), dict(base.sources)
    else:
        data, sources = copy.deepcopy(schema), dict(def_sources)
    if user_file is not None:
        label = str(user_file)
        user = load_yaml_file(user_file, label)
        if user is None:
            user = {}
        if not isinstance(user, dict):
            raise ConfigError(label, "", "a configuration file must hold a mapping")
        user_sources: dict[str, str] = {}
        user = _resolve_includes(user, label, Path(user_file).parent, "", user_sources)
        for k in user:
            if k not in schema:
                raise ConfigError(label, k, f"unknown section{_suggest(k, schema.keys())}")
        data = _merge(data, user)
        sources.update(user_sources)
    for expr in sets:
        key, value = parse_set(expr)
        src = f"--set {key}"
        _set_dotted(data, key, value, src)
        sources[key] = src
        _leaf_sources(value, src, key, sources)
    validated = validate_tree(data, schema, "", sources, "<defaults>", RULES)
    cfg = Config(validated, sources, root)
    for check in CHECKS:
        check(cfg)
    return cfg


CheckFn = Callable[[Config], None]
