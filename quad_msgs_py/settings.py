"""The one configuration pattern: a frozen dataclass per section, built by :func:`from_mapping`.

A section is a frozen dataclass whose fields are the section's keys (typed, with defaults)
and whose ``__post_init__`` checks ranges with :func:`require`. :func:`from_mapping` builds
it from any mapping, a YAML section or the node's ROS parameters alike: unknown keys are
refused, each value is checked against its field's type (an int is taken for a float, a
list for a tuple), and every error names the field, what was expected and what came,
prefixed with where the mapping came from. :func:`read_yaml` is the one place a
configuration file is read; it wraps every failure in :class:`ConfigError` naming the file.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import functools
import math
import types
import typing
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from quad_msgs_py.errors import ConfigError

__all__ = [
    "config_error",
    "from_mapping",
    "read_yaml",
    "require",
    "require_finite",
    "require_one_of",
    "require_positive",
    "section",
]

T = TypeVar("T")


def config_error(field: str, expected: str, got: object) -> ConfigError:
    """``field: expected ..., got ...`` (the got value shortened to 120 characters)."""
    shown = repr(got)
    if len(shown) > 120:
        shown = shown[:117] + "..."
    return ConfigError(f"{field}: expected {expected}, got {shown}")


def require(ok: bool, field: str, expected: str, got: object) -> None:
    """Raise :func:`config_error` unless ``ok`` (the range checks of ``__post_init__``)."""
    if not ok:
        raise config_error(field, expected, got)


def require_positive(obj: object, *names: str, allow_zero: bool = False) -> None:
    """Each named number field is finite and > 0 (>= 0 with ``allow_zero``)."""
    for name in names:
        value = getattr(obj, name)
        ok = math.isfinite(value) and (value >= 0.0 if allow_zero else value > 0.0)
        require(ok, name, "a finite number >= 0" if allow_zero else "a number > 0", value)


def require_finite(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        require(math.isfinite(value), name, "a finite number", value)


def require_one_of(obj: object, name: str, choices: Iterable[str]) -> None:
    options = tuple(choices)
    require(getattr(obj, name) in options, name, f"one of {list(options)}", getattr(obj, name))


@functools.lru_cache(maxsize=64)
def _safe_load(text: str) -> Any:
    return yaml.safe_load(text)


def safe_load_text(text: str) -> Any:
    """``yaml.safe_load(text)``, parsed once per distinct text (a copy each call, so callers
    may change what they get): the same configuration files are read again and again by one
    process (a run's analysis read the sim's, the criteria and the vehicle's in 20 ms)."""
    return copy.deepcopy(_safe_load(text))


def read_yaml(path: Path | str, what: str) -> dict[str, Any]:
    """The mapping at the top of a YAML file (``{}`` for an empty file).

    Any failure (missing file, bad YAML, not a mapping) is a :class:`ConfigError` that names
    the file and says what it should hold.
    """
    try:
        raw = safe_load_text(Path(path).read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read {what}: {exc}") from exc
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping of {what}, got {type(raw).__name__}")
    return raw


def section(raw: Mapping[str, Any], key: str, where: str) -> dict[str, Any]:
    """The nested mapping ``raw[key]`` (``{}`` when absent or null)."""
    value = raw.get(key)
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise config_error(f"{where}.{key}" if where else key, "a mapping", value)
    return dict(value)


def _check(field: str, hint: Any, value: Any) -> Any:
    """``value`` as the annotated type ``hint`` (lists become tuples, ints floats)."""
    origin = typing.get_origin(hint)
    if origin in (types.UnionType, typing.Union):
        options = typing.get_args(hint)
        if value is None and type(None) in options:
            return None
        for option in (o for o in options if o is not type(None)):
            with contextlib.suppress(ConfigError):
                return _check(field, option, value)
        raise config_error(field, " or ".join(_describe(o) for o in options), value)
    if hint is bool:
        require(isinstance(value, bool), field, "true or false", value)
        return value
    if hint is int:
        require(isinstance(value, int) and not isinstance(value, bool), field, "an integer", value)
        return value
    if hint is float:
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        require(ok, field, "a number", value)
        return float(value)
    if hint is str:
        require(isinstance(value, str), field, "a string", value)
        return value
    if origin is tuple:
        args = typing.get_args(hint)
        require(isinstance(value, list | tuple), field, "a list", value)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_check(f"{field}[{i}]", args[0], v) for i, v in enumerate(value))
        require(len(value) == len(args), field, f"a list of {len(args)}", value)
        return tuple(
            _check(f"{field}[{i}]", a, v) for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if origin is dict or hint is dict:
        require(isinstance(value, Mapping), field, "a mapping", value)
        return dict(value)
    return value  # arrays and the like: the section's __post_init__ checks them


def _describe(hint: Any) -> str:
    names = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}
    return names.get(hint, "null" if hint is type(None) else str(hint))


def from_mapping(cls: type[T], raw: Mapping[str, Any], source: Path | str = "") -> T:
    """The section ``cls`` (a frozen dataclass) from ``raw`` (YAML or ROS parameters).

    Keys are the dataclass' init fields: unknown keys are refused, missing ones take the
    field's default (a field without default is required), values are checked against
    the field types, then ``cls.__post_init__`` checks the ranges. Every error is a
    :class:`ConfigError` ``"<source>: <field>: expected ..., got ..."``.
    """
    prefix = f"{source}: " if str(source) else ""
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{prefix}expected a mapping of {cls.__name__} keys, got {raw!r}")
    hints = typing.get_type_hints(cls)
    init = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    unknown = sorted(set(raw) - set(init))
    if unknown:
        raise ConfigError(
            f"{prefix}{unknown[0]}: expected one of the keys {sorted(init)}, "
            f"got unknown keys {unknown}"
        )
    values: dict[str, Any] = {}
    for name, fld in init.items():
        if name in raw:
            try:
                values[name] = _check(name, hints[name], raw[name])
            except ConfigError as exc:
                raise ConfigError(f"{prefix}{exc}") from None
        elif fld.default is dataclasses.MISSING and fld.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{prefix}{name}: expected a value, got none (the key is missing)")
    try:
        return cls(**values)
    except ConfigError as exc:
        raise ConfigError(f"{prefix}{exc}") from None
