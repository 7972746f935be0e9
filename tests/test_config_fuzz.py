"""Config fuzzing: a bad value in any numeric field of TrainCfg is one ConfigError naming the dotted key and its
allowed range, raised before any simulator is built, both from a saved config (from_dict) and from --set overrides."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
import tempfile
import typing
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import astrostab.envs.env as env_module
from astrostab.cli import main
from astrostab.config import _RANGE, ConfigError, apply_overrides, from_dict, to_dict
from astrostab.tasks import cpu
from astrostab.train.config import ADDED_KEYS, TrainCfg


@dataclasses.dataclass(frozen=True)
class Field:
    key: str  # dotted
    kind: type  # int or float (of the elements, for tuples)
    length: int | None  # None: a scalar; else the tuple's length in the preset
    rng: tuple | None  # (lo, hi, open_lo)


def _walk(cls: type, prefix: str = ""):
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        key = f"{prefix}.{f.name}" if prefix else f.name
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            yield from _walk(hint, key)
        elif hint in (int, float):
            yield Field(key, hint, None, f.metadata.get(_RANGE))
        elif typing.get_origin(hint) is tuple and typing.get_args(hint)[0] in (int, float):
            yield Field(key, typing.get_args(hint)[0], -1, f.metadata.get(_RANGE))


def _get(tree: dict, key: str):
    for part in key.split("."):
        tree = tree[part]
    return tree


def _numeric_fields() -> list[Field]:
    base = to_dict(cpu())
    return [dataclasses.replace(f, length=len(_get(base, f.key))) if f.length else f for f in _walk(TrainCfg)]


FIELDS = _numeric_fields()
SECTIONS = sorted({f.key.rsplit(".", 1)[0] for f in FIELDS if "." in f.key})
VALUE_KINDS = ("string", "bool", "none", "fraction", "negative", "zero", "below", "above", "nan", "inf", "-inf")


def _in_range(v: float, rng: tuple | None) -> bool:
    if rng is None:
        return True
    lo, hi, open_lo = rng
    return not ((lo is not None and (v <= lo if open_lo else v < lo)) or (hi is not None and v > hi))


def _bad_value(field: Field, kind: str):
    """The mutated value, or None when this kind is a valid value for this field."""
    lo, hi, open_lo = field.rng or (None, None, False)
    number = {"negative": -1, "zero": 0, "below": None if lo is None else (lo if open_lo else lo - 1),
              "above": None if hi is None else hi + 1}
    if kind in number:
        v = number[kind]
        if v is None or _in_range(v, field.rng):
            return None
        return v if field.kind is int else float(v)
    if kind == "fraction":
        return 2.5 if field.kind is int else None
    return {"string": "abc", "bool": True, "none": "None", "nan": math.nan, "inf": math.inf, "-inf": -math.inf}[kind]


def _mutate(data: dict, field: Field, value, index: int) -> str:
    """Put `value` at `field` (at element `index` of a tuple) of plain config data; returns the key to name."""
    section, name = field.key.rsplit(".", 1) if "." in field.key else ("", field.key)
    node = _get(data, section) if section else data
    value = None if value == "None" else value
    if field.length is None:
        node[name] = value
        return field.key
    items = list(node[name])
    items[index:index + 1] = [value]  # an empty tuple in the preset gets one element
    node[name] = items
    return f"{field.key}[{index}]"


def _check_message(text: str, key: str, rng: tuple | None) -> None:
    assert f"'{key}'" in text, f"message does not name {key!r}: {text}"
    assert "allowed range" in text, f"message does not give the allowed range: {text}"
    lo, hi, _ = rng
    for bound in (lo, hi):
        if bound is not None:
            assert str(bound) in text, f"message lacks the bound {bound}: {text}"


def test_every_numeric_field_declares_its_range():
    assert len(FIELDS) > 60
    undeclared = [f.key for f in FIELDS if f.rng is None]
    assert not undeclared, f"numeric config fields without bounded(...): {undeclared}"
    from_dict(TrainCfg, to_dict(cpu()))  # the unmutated config is valid


def test_every_bad_value_of_every_numeric_field_names_key_and_range():
    """Exhaustive over fields x kinds (x every tuple element), through from_dict and apply_overrides."""
    checked = 0
    for field in FIELDS:
        for kind in VALUE_KINDS:
            value = _bad_value(field, kind)
            if value is None:
                continue
            for index in range(field.length or 1):
                data = to_dict(cpu())
                key = _mutate(data, field, value, index)
                with pytest.raises(ConfigError) as err:
                    from_dict(TrainCfg, data)
                _check_message(str(err.value), key, field.rng)
                with pytest.raises(ConfigError) as err:
                    apply_overrides(cpu(), [_override(data, field)])
                _check_message(str(err.value), key, field.rng)
                checked += 1
    assert checked > 300


def _override(data: dict, field: Field) -> str:
    value = _get(data, field.key)
    text = ",".join(_text(v) for v in value) + ("," if len(value) == 1 else "") if isinstance(value, list) \
        else _text(value)
    return f"{field.key}={text}"


def _text(v) -> str:
    return "None" if v is None else str(v)


@pytest.mark.parametrize("section", ["", *SECTIONS])
def test_unknown_and_missing_keys_are_named(section):
    data = to_dict(cpu())
    node = _get(data, section) if section else data
    node["bogus_key"] = 1
    prefix = f"{section}." if section else ""
    with pytest.raises(ConfigError, match=rf"unknown config key '{prefix}bogus_key'"):
        from_dict(TrainCfg, data)
    with pytest.raises(ConfigError, match=rf"unknown config key '{prefix}bogus_key'"):
        apply_overrides(cpu(), [f"{prefix}bogus_key=1"])
    del node["bogus_key"]
    name = next(iter(node))
    del node[name]
    with pytest.raises(ConfigError, match=rf"missing config key '{prefix}{name}'"):
        from_dict(TrainCfg, data)


# ------------------------------------------------------------------------------------------ through the CLI
@st.composite
def _cases(draw):
    kind = draw(st.sampled_from((*VALUE_KINDS, "unknown", "missing")))
    if kind == "unknown":
        return kind, draw(st.sampled_from(FIELDS)), None, 0
    if kind == "missing":  # keys added after runs were first saved are filled on resume, by design
        return kind, draw(st.sampled_from([f for f in FIELDS if f.key not in ADDED_KEYS])), None, 0
    field = draw(st.sampled_from([f for f in FIELDS if _bad_value(f, kind) is not None]))
    index = draw(st.integers(0, (field.length or 1) - 1))
    return kind, field, _bad_value(field, kind), index


def _cli(argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(argv)
    return code, err.getvalue().strip()


@settings(max_examples=200, deadline=None)
@given(case=_cases(), via=st.sampled_from(["resume-config", "set"]))
def test_cli_rejects_fuzzed_config_before_building_the_simulator(case, via):
    kind, field, value, index = case
    data = to_dict(cpu())
    if kind == "unknown":
        section = field.key.rsplit(".", 1)[0] if "." in field.key else ""
        key = f"{section}.bogus_key" if section else "bogus_key"
        (_get(data, section) if section else data)["bogus_key"] = 1
        override = f"{key}=1"
    elif kind == "missing":
        section, name = field.key.rsplit(".", 1) if "." in field.key else ("", field.key)
        del (_get(data, section) if section else data)[name]
        key, override = field.key, None
        via = "resume-config"  # an override cannot remove a key
    else:
        key = _mutate(data, field, value, index)
        override = _override(data, field)

    def no_simulator(*args, **kwargs):
        raise AssertionError("the simulator was built for an invalid config")

    with pytest.MonkeyPatch.context() as mp, tempfile.TemporaryDirectory() as tmp:
        mp.setattr(env_module, "make_sim", no_simulator)
        run = Path(tmp) / "run"
        if via == "set":
            code, err = _cli(["train", "--run-dir", str(run), "--set", override])
        else:
            run.mkdir()
            (run / "config.json").write_text(json.dumps(data))
            code, err = _cli(["train", "--resume", str(run)])
        assert code != 0
        assert len(err.splitlines()) == 1, err
        assert err.startswith("astrostab train: error: config") or "config key" in err, err
        if kind in ("unknown", "missing"):
            assert f"{kind} config key '{key}'" in err, err
        else:
            _check_message(err, key, field.rng)
        if via == "set":
            assert not run.exists(), "the run directory was created for an invalid config"


def test_fuzz_cases_cover_every_numeric_field():
    """The hypothesis strategy can reach every field (sampled_from over the walked tree)."""
    reachable = {f.key for kind in VALUE_KINDS for f in FIELDS if _bad_value(f, kind) is not None}
    assert reachable == {f.key for f in FIELDS}
