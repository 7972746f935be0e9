"""Typed, validated dataclass configs.

Every numeric field declares its allowed range with `bounded(...)`. `validate()` walks a config
tree and raises `ConfigError` naming the dotted key and the allowed range; it runs before any
simulator is built. `from_dict()` builds a config from plain data (a saved run) and rejects
unknown and missing keys; `apply_overrides()` takes `key.sub=value` strings from the CLI.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import types
import typing
from typing import Any

_RANGE = "astrostab_range"


class ConfigError(ValueError):
    """A config value is missing, unknown, of the wrong type or out of range."""


def bounded(default: Any, lo: float | None = None, hi: float | None = None, *, open_lo: bool = False) -> Any:
    """A dataclass field with an allowed range `[lo, hi]` (or `(lo, hi]` with `open_lo`)."""
    meta = {_RANGE: (lo, hi, open_lo)}
    if isinstance(default, list | tuple | dict):
        value = default
        return dataclasses.field(default_factory=lambda: type(value)(value), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def check_ordered(cfg: Any, prefix: str, keys: tuple[str, ...]) -> None:
    """Each of `keys` of `cfg` is a [low, high] pair with low <= high, or a one-line ConfigError naming it."""
    for key in keys:
        lo, hi = getattr(cfg, key)
        if lo > hi:
            raise ConfigError(f"config key '{prefix}.{key}' must be [low, high] with low <= high, got {[lo, hi]}")


def _range_text(lo: float | None, hi: float | None, open_lo: bool) -> str:
    left = "(" if open_lo or lo is None else "["
    return f"{left}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]"


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _check_number(key: str, value: Any, kind: type, rng: tuple | None) -> None:
    allowed = f"; allowed range {_range_text(*rng)}" if rng else ""
    article = "an" if kind is int else "a"
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"config key '{key}' must be {article} {kind.__name__}, got {value!r}{allowed}")
    if kind is int and not isinstance(value, int):
        raise ConfigError(f"config key '{key}' must be an int, got {value!r}{allowed}")
    if not math.isfinite(value):
        text = _range_text(*rng) if rng else "a finite number"
        raise ConfigError(f"config key '{key}' = {value!r} is not finite; allowed range {text}")
    if rng is None:
        return
    lo, hi, open_lo = rng
    bad_lo = lo is not None and (value <= lo if open_lo else value < lo)
    bad_hi = hi is not None and value > hi
    if bad_lo or bad_hi:
        raise ConfigError(f"config key '{key}' = {value!r} is out of range; allowed range {_range_text(*rng)}")


def _check_value(key: str, value: Any, hint: Any, rng: tuple | None) -> None:
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, hint):
            raise ConfigError(f"config key '{key}' must be a {hint.__name__} section, got {value!r}")
        validate(value, key)
    elif hint in (int, float):
        _check_number(key, value, hint, rng)
    elif hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"config key '{key}' must be true or false, got {value!r}")
    elif hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"config key '{key}' must be a string, got {value!r}")
    elif origin is typing.Literal:
        if value not in typing.get_args(hint):
            raise ConfigError(f"config key '{key}' = {value!r}; allowed values {list(typing.get_args(hint))}")
    elif origin in (tuple, list):
        args = typing.get_args(hint)
        if not isinstance(value, tuple | list):
            raise ConfigError(f"config key '{key}' must be a list, got {value!r}")
        if origin is tuple and args and args[-1] is not Ellipsis and len(value) != len(args):
            raise ConfigError(f"config key '{key}' must have {len(args)} entries, got {len(value)}")
        item = args[0] if args else Any
        for i, v in enumerate(value):
            _check_value(f"{key}[{i}]", v, item, rng)
    elif origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is None and len(args) < len(typing.get_args(hint)):
            return
        errors = []
        for a in args:
            try:
                _check_value(key, value, a, rng)
                return
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0])


def validate(cfg: Any, prefix: str = "") -> Any:
    """Check every field of a dataclass config tree; return it unchanged or raise ConfigError."""
    hints = _hints(type(cfg))
    for f in dataclasses.fields(cfg):
        key = f"{prefix}.{f.name}" if prefix else f.name
        _check_value(key, getattr(cfg, f.name), hints[f.name], f.metadata.get(_RANGE))
    check = getattr(cfg, "check", None)
    if callable(check):
        check(prefix)
    return cfg


def to_dict(cfg: Any) -> dict[str, Any]:
    """Plain-data view of a config (for JSON and for rsl_rl)."""
    return dataclasses.asdict(cfg)


def _coerce(key: str, value: Any, hint: Any, filled: list[str] | None = None, fillable=()) -> Any:
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise ConfigError(f"config key '{key}' must be a section (mapping), got {value!r}")
        return from_dict(hint, value, key, filled, fillable)
    origin = typing.get_origin(hint)
    if origin is tuple and isinstance(value, list):
        return tuple(value)
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def from_dict(
    cls: type, data: dict[str, Any], prefix: str = "", filled: list[str] | None = None, fillable=()
) -> Any:
    """Build and validate a config of type `cls` from plain data; unknown or missing keys fail.

    Keys listed in `fillable` (dotted) may be missing: they take their defaults and are appended
    to `filled`. That is how a config saved before those fields existed still loads.
    """
    hints = _hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for k in data:
        if k not in names:
            key = f"{prefix}.{k}" if prefix else k
            raise ConfigError(f"unknown config key '{key}'; known keys: {sorted(names)}")
    kwargs = {}
    for f in dataclasses.fields(cls):
        key = f"{prefix}.{f.name}" if prefix else f.name
        if f.name not in data:
            if key not in fillable:
                raise ConfigError(f"missing config key '{key}'")
            if filled is not None:
                filled.append(key)
            continue
        kwargs[f.name] = _coerce(key, data[f.name], hints[f.name], filled, fillable)
    cfg = cls(**kwargs)
    return validate(cfg, prefix) if not prefix else cfg


def _parse_scalar(text: str) -> Any:
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    if low in ("none", "null"):
        return None
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    if "," in text:
        return [_parse_scalar(t) for t in text.split(",") if t]
    return text


def apply_overrides(cfg: Any, overrides: list[str]) -> Any:
    """Return a copy of `cfg` with `a.b.c=value` overrides applied, then validated."""
    cfg = _deep_copy(cfg)
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r} must look like key.sub=value")
        dotted, text = item.split("=", 1)
        parts = dotted.split(".")
        node = cfg
        for i, p in enumerate(parts):
            if not dataclasses.is_dataclass(node) or p not in {f.name for f in dataclasses.fields(node)}:
                raise ConfigError(f"unknown config key '{'.'.join(parts[: i + 1])}'")
            if i < len(parts) - 1:
                node = getattr(node, p)
        hint = _hints(type(node))[parts[-1]]
        setattr(node, parts[-1], _coerce(dotted, _parse_scalar(text), hint))
    return validate(cfg)


def field_docs(cls: type) -> dict[str, str]:
    """The first line of each field's docstring (the string literal below it) in a dataclass's source."""
    import ast
    import inspect
    import textwrap

    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError):
        return {}
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    docs = {}
    for node, nxt in itertools.pairwise(body):
        named = isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
        text = nxt.value.value if isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant) else None
        if named and isinstance(text, str):
            docs[node.target.id] = " ".join(text.split())
    return docs


def describe(cfg: Any, prefix: str = "") -> list[tuple[str, Any, str, str]]:
    """Every leaf key of a config tree: (dotted key, value, allowed range or values, docstring)."""
    rows = []
    docs, hints = field_docs(type(cfg)), _hints(type(cfg))
    for f in dataclasses.fields(cfg):
        key = f"{prefix}.{f.name}" if prefix else f.name
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            rows.extend(describe(value, key))
            continue
        rng = f.metadata.get(_RANGE)
        hint = hints[f.name]
        if typing.get_origin(hint) is typing.Literal:
            allowed = " | ".join(map(str, typing.get_args(hint)))
        elif rng and rng[:2] != (None, None):
            allowed = _range_text(*rng)
        else:
            allowed = "true | false" if hint is bool else getattr(hint, "__name__", str(hint))
        rows.append((key, value, allowed, docs.get(f.name, "")))
    return rows


def _deep_copy(cfg: Any) -> Any:
    import copy

    return copy.deepcopy(cfg)
