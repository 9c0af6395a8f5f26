"""Strict loading of frozen dataclasses from TOML tables and ``key=value`` overrides.

Every configurable object of birotor (vehicle, controller gains, reference paths, simulation
settings) is a frozen dataclass whose fields carry their type.  :func:`build` turns a mapping
into such a dataclass and rejects, with a one-line :class:`ConfigError` naming the key, the
value and the source: unknown keys (with the nearest valid key as a suggestion), wrong types,
non-finite numbers, and whatever the class's own ``validate`` rejects.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration, vehicle file or command-line value is invalid (one-line message)."""


def suggest(key: str, valid: typing.Iterable[str]) -> str:
    """Return ``" (did you mean 'x'?)"`` for the closest valid key, or ``""``."""
    valid = list(valid)
    close = difflib.get_close_matches(key, valid, n=1, cutoff=0.5)
    if not close:  # 'mass' -> 'm', 'Ixx' -> 'Ix': a valid key that the typo starts with
        close = sorted((v for v in valid if key.lower().startswith(v.lower())), key=len)[-1:]
    return f" (did you mean '{close[0]}'?)" if close else ""


def _check_float(name: str, value: Any, source: str, allow_inf: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{source}: '{name}' must be a number, got {value!r}")
    v = float(value)
    if math.isnan(v) or (math.isinf(v) and not (allow_inf and v > 0)):
        raise ConfigError(f"{source}: '{name}' must be finite, got {value!r}")
    return v


def _coerce(name: str, tp: Any, value: Any, source: str, allow_inf: bool) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is typing.Union or (origin is not None and str(origin) == "<class 'types.UnionType'>"):
        non_none = [a for a in args if a is not type(None)]
        if value is None:
            return None
        return _coerce(name, non_none[0], value, source, allow_inf)
    if tp is float:
        return _check_float(name, value, source, allow_inf)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{source}: '{name}' must be an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{source}: '{name}' must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{source}: '{name}' must be a string, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{source}: '{name}' must be a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(name, args[0], v, source, allow_inf) for v in value)
        if len(value) != len(args):
            raise ConfigError(
                f"{source}: '{name}' must have {len(args)} entries, got {len(value)}: {value!r}"
            )
        return tuple(_coerce(name, a, v, source, allow_inf) for a, v in zip(args, value, strict=True))
    raise TypeError(f"unsupported field type {tp!r} for {name}")  # programming error


def build(cls: type[T], mapping: Mapping[str, Any], source: str, base: T | None = None) -> T:
    """Build the frozen dataclass ``cls`` from ``mapping``, strictly.

    Parameters
    ----------
    cls
        A frozen dataclass.  Fields whose metadata has ``allow_inf=True`` accept ``+inf``.
    mapping
        Keys and values (from TOML or ``--set``).
    source
        Where the values came from (a file name, ``--set``): used in error messages.
    base
        Values not in ``mapping`` are taken from ``base``; without it, from the field defaults.
    """
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    values: dict[str, Any] = {}
    for key, value in mapping.items():
        if key not in fields:
            raise ConfigError(f"{source}: unknown key '{key}'{suggest(key, fields)}")
        f = fields[key]
        values[key] = _coerce(key, hints[key], value, source, f.metadata.get("allow_inf", False))
    try:
        obj = dataclasses.replace(base, **values) if base is not None else cls(**values)  # type: ignore[type-var]
    except TypeError as exc:  # a required field is missing
        missing = [n for n, f in fields.items() if n not in values and
                   f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
        raise ConfigError(f"{source}: missing key(s) {', '.join(repr(m) for m in missing)}") from exc
    validate = getattr(obj, "validate", None)
    if validate is not None:
        validate(source)
    return obj


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning I/O and syntax errors into :class:`ConfigError`."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{p}: file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: invalid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror}") from None


def parse_set(items: typing.Sequence[str]) -> dict[str, dict[str, Any]]:
    """Parse ``--set section.key=value`` items (values in TOML syntax) into nested dicts.

    ``--set controller.kp=[2,2,2]`` gives ``{"controller": {"kp": [2, 2, 2]}}``.  A value that
    is not valid TOML is taken as a string (``--set trajectory.kind=circle``,
    ``--set trajectory.file=path/wp.csv``), unless it starts like a list, table or quoted string.
    """
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set: expected section.key=value, got {item!r}")
        key, raw = item.split("=", 1)
        key = key.strip()
        if "." not in key:
            raise ConfigError(f"--set: key {key!r} must be section.key (e.g. vehicle.m)")
        section, name = key.split(".", 1)
        text = raw.strip()
        if not text:
            raise ConfigError(f"--set: no value given for {key}")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            if text[0] in "[{\"'":  # meant as TOML (a list, table or quoted string), but broken
                raise ConfigError(f"--set: cannot parse value of {key}: {raw!r}") from None
            value = text  # a bare word or path: taken as a string
        out.setdefault(section, {})[name] = value
    return out
