"""Strict YAML <-> frozen-dataclass loading shared by every layer.

Unknown keys are errors naming the key; values are type-checked against the field annotation
(int/float/bool/str/tuple of floats) so a typo in a config file never passes silently.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Iterable
from pathlib import Path
from typing import Any, TypeVar

import yaml

from stabletracker.errors import ConfigError

T = TypeVar("T")


class NonFiniteValue(ValueError):
    """A number that is inf or nan where a finite one is needed."""


def parse_finite_float(text: str) -> float:
    """``text`` as a finite float: ValueError if it is not a number, NonFiniteValue if inf/nan."""
    value = float(text)
    if not math.isfinite(value):
        raise NonFiniteValue(text)
    return value


def _coerce(name: str, value: Any, annotation: Any) -> Any:
    """Convert ``value`` to the field type, or raise ConfigError naming ``name``."""
    origin = typing.get_origin(annotation)
    if origin is typing.Union or origin is types.UnionType:  # Optional[X] and X | None
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        if value is None:
            return None
        return _coerce(name, value, args[0])
    if origin is tuple:
        args = typing.get_args(annotation)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{name}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(name, v, args[0]) for v in value)
        if len(value) != len(args):
            raise ConfigError(f"{name}: expected {len(args)} values, got {len(value)}")
        return tuple(_coerce(name, v, a) for v, a in zip(value, args, strict=True))
    if dataclasses.is_dataclass(annotation):
        if isinstance(value, annotation):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"{name}: expected a mapping, got {value!r}")
        return from_dict(annotation, value, prefix=f"{name}.")
    if annotation is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{name}: expected true/false, got {value!r}")
        return value
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name}: expected an integer, got {value!r}")
        return value
    if annotation is float:
        if isinstance(value, str):
            # YAML 1.1 (PyYAML) reads exponents without a dot, such as 2e-4, as strings.
            try:
                value = parse_finite_float(value)
            except ValueError as exc:
                expected = "a finite number" if isinstance(exc, NonFiniteValue) else "a number"
                raise ConfigError(f"{name}: expected {expected}, got {value!r}") from None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{name}: expected a number, got {value!r}")
        if math.isnan(value):  # YAML's .nan: no setting means "not a number" (inf may: a limit that never binds)
            raise ConfigError(f"{name}: expected a number, got nan")
        return float(value)
    if annotation is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name}: expected a string, got {value!r}")
        return value
    return value


def from_dict(cls: type[T], data: dict[str, Any], prefix: str = "") -> T:
    """Build dataclass ``cls`` from ``data``; unknown keys and wrong types raise ConfigError."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(
            f"unknown key '{prefix}{unknown[0]}' for {cls.__name__} (valid: {', '.join(sorted(fields))})"
        )
    kwargs = {k: _coerce(prefix + k, v, hints[k]) for k, v in data.items()}
    return cls(**kwargs)


def to_dict(obj: Any) -> dict[str, Any]:
    """Plain-python dict of a (nested) dataclass, tuples as lists, for YAML/JSON dumps."""

    def conv(v: Any) -> Any:
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, (tuple, list)):
            return [conv(x) for x in v]
        return v

    return conv(obj)


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping, with one-line errors for a missing or malformed file."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file not found: {p}")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        line = getattr(getattr(exc, "problem_mark", None), "line", None)
        where = f" (line {line + 1})" if line is not None else ""
        raise ConfigError(f"{p}: not valid YAML{where}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: expected a mapping at top level")
    return data


def check_unique_keys(items: Iterable[str], flag: str = "") -> None:
    """Each key of ``KEY=VALUE`` items given once, or a ConfigError naming it (``flag``: the option
    they came from, e.g. "--sensor"): were the last one to win, the value typed first would be
    dropped without a word. The one check of every key=value list a user types (overrides,
    ``--perturb``, ``--grid``, the options of ``--sensor`` and ``--sim``)."""
    seen: dict[str, str] = {}
    for item in items:
        key = item.partition("=")[0].strip()
        if key in seen:
            where = f"{flag}: " if flag else ""
            raise ConfigError(f"{where}key '{key}' is given twice ({seen[key]} and {item.strip()}); give it once")
        seen[key] = item.strip()


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply ``key.sub=value`` overrides (value parsed as YAML) to a nested dict copy; a key given
    twice among ``overrides`` is an error (one given in ``data`` too is overridden, as meant)."""
    check_unique_keys(overrides)
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override '{item}' is not of the form key=value")
        key, raw = item.split("=", 1)
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            raise ConfigError(f"override '{item}': value is not valid YAML") from None
        parts = key.strip().split(".")
        node = out
        for part in parts[:-1]:
            child = node.get(part)
            child = dict(child) if isinstance(child, dict) else {}
            node[part] = child
            node = child
        node[parts[-1]] = value
    return out


def parse_spec(text: str, flag: str, kinds: tuple[str, ...], optionless: tuple[str, ...] = ()) -> tuple[str, list[str]]:
    """``KIND[,key=value...]`` (the ``--sensor`` and ``--sim`` specs) -> (kind, ["key=value", ...]),
    the one parser of every such spec: the kind checked against ``kinds`` (those in ``optionless``
    take no options), each item KEY=VALUE and each key once. The values are then read like any
    override (:func:`apply_overrides` + :func:`from_dict`: strict keys, typed, one-line errors)."""
    kind, *items = [p.strip() for p in text.split(",")]
    if kind not in kinds:
        raise ConfigError(f"{flag}: must be one of {', '.join(kinds)} (then ,key=value...), got '{kind}'")
    if kind in optionless and items:
        raise ConfigError(f"{flag}: '{kind}' takes no options")
    for item in items:
        if "=" not in item or not item.partition("=")[0].strip():
            raise ConfigError(f"{flag}: option '{item}' is not KEY=VALUE")
    check_unique_keys(items, flag)
    return kind, items


def replace_nested(cfg: T, data: dict[str, Any]) -> T:
    """A copy of dataclass ``cfg`` with a nested dict of overrides applied (from YAML or
    ``key=value``); unknown keys at any depth raise ConfigError naming the dotted key."""

    def merge(a: dict[str, Any], b: dict[str, Any], prefix: str = "") -> dict[str, Any]:
        out = dict(a)
        for k, v in b.items():
            if k not in a:
                raise ConfigError(f"unknown config key '{prefix}{k}'")
            out[k] = merge(a[k], v, f"{prefix}{k}.") if isinstance(a[k], dict) and isinstance(v, dict) else v
        return out

    return from_dict(type(cfg), merge(to_dict(cfg), data))
