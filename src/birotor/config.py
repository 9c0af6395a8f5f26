"""The input boundary: strict loading of frozen dataclasses from TOML, JSON and ``key=value``.

Every configurable object of birotor (vehicle, controller gains, reference paths, simulation
settings) is a frozen dataclass whose fields carry their type and, declaratively, their allowed
range (:func:`param`).  One rule holds for all of them: a value is checked where it enters, and
an invalid one raises :class:`ConfigError` with one line that names the source (file and key,
or flag), the value (shortened to at most :data:`MAX_SHOWN` characters) and what is allowed.

* :func:`build` turns a mapping (a TOML table, ``--set`` values) into such a dataclass and
  rejects unknown keys (suggesting the closest valid one), wrong types, non-finite or
  out-of-range numbers, and whatever the class's own ``validate`` rejects;
* classes deriving from :class:`Validated` run the same checks when they are constructed
  directly from Python (``Vehicle(m=-1, ...)`` raises), so library users meet the same boundary;
* :func:`load_toml`, :func:`load_json` and :func:`read_text` read user files with a size cap,
  UTF-8 (a byte-order mark is accepted), and every failure (missing, binary, too deep, syntax,
  an integer past Python's digit limit) turned into a :class:`ConfigError`.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import difflib
import functools
import json
import math
import numbers
import re
import tomllib
import typing
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")

#: Longest rendering of a user value in an error message (characters).
MAX_SHOWN = 80
#: Largest configuration file (TOML or JSON) read, in bytes.
MAX_CONFIG_BYTES = 1 << 20
#: Deepest nesting of lists and tables accepted in a configuration value.
MAX_DEPTH = 8


class ConfigError(ValueError):
    """A configuration, vehicle file, waypoint file or command-line value is invalid.

    The message is one line naming the source, the key, the value and what is allowed.
    """

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(str(message).split()))  # always one line


def shorten(value: Any, limit: int = MAX_SHOWN) -> str:
    """``repr(value)`` cut to ``limit`` characters (with its full length when cut)."""
    try:
        text = repr(value)
    except Exception:  # noqa: BLE001 - a value whose repr fails is still reported
        text = f"<{type(value).__name__}>"
    text = text.replace("\n", "\\n").replace("\r", "\\r")
    if len(text) <= limit:
        return text
    return f"{text[: limit - 20]}... ({len(text)} characters)"


def suggest(key: Any, valid: typing.Iterable[str]) -> str:
    """Return ``" (did you mean 'x'?)"`` for the closest valid key, or ``""``."""
    if not isinstance(key, str) or len(key) > 200:
        return ""
    valid = [v for v in valid if isinstance(v, str)]
    close = difflib.get_close_matches(key, valid, n=1, cutoff=0.5)
    if not close and key:  # 'mass' -> 'm', 'Ixx' -> 'Ix': a valid key that the typo starts with
        close = sorted((v for v in valid if key.lower().startswith(v.lower())), key=len)[-1:]
    return f" (did you mean '{close[0]}'?)" if close else ""


# --------------------------------------------------------------------------------------------
# Declarative field constraints
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Bound:
    """The allowed values of a field: an interval (open or closed ends), or a set of choices.

    ``allow_inf`` admits ``+inf`` (an "unlimited" limit) beyond the upper bound; numbers are
    otherwise finite.  ``nonzero`` excludes 0.  ``why`` is the documented reason.

    ``at_least = (prop, factor, why)`` adds a lower bound relative to the rest of the object: the
    value is at least ``factor`` times the object's ``prop`` (a property computed from its other
    fields, e.g. the vehicle's size), for the reason ``why``.  It is checked after every field's
    own bound (:func:`check_fields`).
    """

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    allow_inf: bool = False
    nonzero: bool = False
    choices: tuple[Any, ...] | None = None
    why: str = ""
    at_least: tuple[str, float, str] | None = None

    def describe(self) -> str:
        """The allowed range in words, e.g. ``in (0, 1e+06]``."""
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        lo = "(" if self.gt is not None else "["
        lo_v = self.gt if self.gt is not None else self.ge
        hi = ")" if self.lt is not None else "]"
        hi_v = self.lt if self.lt is not None else self.le
        lo_s = "-inf" if lo_v is None else f"{lo_v:g}"
        hi_s = "inf" if hi_v is None else f"{hi_v:g}"
        if lo_v is None:
            lo = "("
        if hi_v is None:
            hi = ")"
        text = f"in {lo}{lo_s}, {hi_s}{hi}"
        if self.nonzero:
            text += " and non-zero"
        if self.allow_inf and hi_v is not None:
            text += " or inf"
        return text

    def ok(self, v: Any) -> bool:
        if self.choices is not None:
            return v in self.choices
        if isinstance(v, float) and math.isinf(v) and v > 0 and self.allow_inf:
            return True
        if isinstance(v, float) and not math.isfinite(v):
            return False
        return not (
            (self.gt is not None and not v > self.gt) or (self.ge is not None and not v >= self.ge)
            or (self.lt is not None and not v < self.lt) or (self.le is not None and not v <= self.le)
            or (self.nonzero and v == 0)
        )


def param(default: Any = dataclasses.MISSING, *, gt: float | None = None, ge: float | None = None,
          lt: float | None = None, le: float | None = None, allow_inf: bool = False,
          nonzero: bool = False, choices: tuple[Any, ...] | None = None, why: str = "",
          at_least: tuple[str, float, str] | None = None) -> Any:
    """A dataclass field with its allowed values (checked by :func:`build` and :class:`Validated`).

    For a tuple field the bound applies to each entry; ``at_least`` (a bound relative to the
    object, see :class:`Bound`) applies to numbers only.  Example::

        m: float = param(gt=0, le=1e5, why="a mass is positive")
        l: float = param(ge=1e-3, le=100, at_least=("size", 0.1, "a rotor arm spans the body"))
    """
    bound = Bound(gt, ge, lt, le, allow_inf, nonzero, choices, why, at_least)
    return dataclasses.field(default=default, metadata={"bound": bound})


def field_bound(cls: type, name: str) -> Bound | None:
    """The :class:`Bound` of a field (``None`` when it has none)."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            return f.metadata.get("bound")
    return None


_SOURCE: contextvars.ContextVar[str | None] = contextvars.ContextVar("birotor_source", default=None)


@contextlib.contextmanager
def source_of(source: str) -> Iterator[None]:
    """Within this block, objects built report errors as coming from ``source``."""
    token = _SOURCE.set(source)
    try:
        yield
    finally:
        _SOURCE.reset(token)


def _concrete(v: Any) -> bool:
    """A plain Python value (what a user writes), not an array or a JAX tracer."""
    if isinstance(v, (bool, numbers.Number, str)) or v is None:
        return True
    if isinstance(v, tuple):
        return all(_concrete(x) for x in v)
    return False


@functools.cache
def _field_specs(cls: type) -> tuple[tuple[str, Any, Bound | None], ...]:
    hints = typing.get_type_hints(cls)
    return tuple((f.name, hints[f.name], f.metadata.get("bound") or (
        Bound(allow_inf=True) if f.metadata.get("allow_inf") else None))
        for f in dataclasses.fields(cls) if f.init)


def check_fields(obj: Any, source: str) -> None:
    """Check the declared type and :class:`Bound` of every field of the dataclass ``obj``, then
    the bounds relative to the object (``Bound.at_least``)."""
    specs = _field_specs(type(obj))
    for name, tp, bound in specs:
        value = getattr(obj, name)
        coerced = _coerce(name, tp, value, source, bound)
        if type(coerced) is not type(value):
            object.__setattr__(obj, name, coerced)  # e.g. an int given for a float field
    for name, _, bound in specs:
        if bound is None or bound.at_least is None:
            continue
        prop, factor, why = bound.at_least
        value, ref = getattr(obj, name), float(getattr(obj, prop))
        if isinstance(value, numbers.Real) and not value >= factor * ref:
            raise ConfigError(f"{source}: '{name}' must be at least {factor:g} x {prop} = "
                              f"{factor * ref:.6g}, got {shorten(value)} ({why})")


class Validated:
    """Mixin for frozen dataclasses: construction from Python runs the boundary checks.

    Fields are checked against their types and bounds, then ``validate(source)`` (cross-field
    rules) runs.  Objects whose fields are arrays or JAX tracers (batched vehicles inside
    ``vmap``) are not checked here: they are built from checked scalar objects.
    """

    #: True for pytrees (the vehicle) whose fields become arrays or tracers in a batch: such
    #: objects are not checked; every other class checks whatever it is given.
    batchable: typing.ClassVar[bool] = False

    def __post_init__(self) -> None:
        if not self.batchable or all(_concrete(getattr(self, f.name))
                                     for f in dataclasses.fields(self)):  # type: ignore[arg-type]
            source = _SOURCE.get() or type(self).__name__
            check_fields(self, source)
            self.validate(source)

    def validate(self, source: str) -> None:  # noqa: B027 - optional cross-field rules
        """Cross-field rules (raise :class:`ConfigError`)."""


# --------------------------------------------------------------------------------------------
# Values
# --------------------------------------------------------------------------------------------


def check_float(name: str, value: Any, source: str, bound: Bound | None = None) -> float:
    """A finite float (``+inf`` only where ``bound.allow_inf``), within ``bound``."""
    allow_inf = bound is not None and bound.allow_inf
    if allow_inf and isinstance(value, str) and value.strip().lower() in ("inf", "+inf"):
        value = math.inf  # the JSON convention of run.json: +inf is written "inf"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{source}: '{name}' must be a number, got {shorten(value)}")
    try:
        v = float(value)
    except OverflowError:
        raise ConfigError(f"{source}: '{name}' is too large for a float: {shorten(value)}") from None
    if math.isnan(v) or (math.isinf(v) and not (allow_inf and v > 0)):
        raise ConfigError(f"{source}: '{name}' must be finite, got {shorten(value)}")
    if bound is not None and not bound.ok(v):
        raise ConfigError(f"{source}: '{name}' must be {bound.describe()}, got {shorten(value)}"
                          + (f" ({bound.why})" if bound.why else ""))
    return v


def _coerce(name: str, tp: Any, value: Any, source: str, bound: Bound | None) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is typing.Union or (origin is not None and str(origin) == "<class 'types.UnionType'>"):
        non_none = [a for a in args if a is not type(None)]
        if value is None:
            return None
        return _coerce(name, non_none[0], value, source, bound)
    if tp is float:
        return check_float(name, value, source, bound)
    if tp is int:
        if isinstance(value, float) and value.is_integer() and abs(value) < 2**53:
            value = int(value)  # 8.0 from JSON or a computation
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
            raise ConfigError(f"{source}: '{name}' must be an integer, got {shorten(value)}")
        value = int(value)
        if bound is not None and not bound.ok(value):
            raise ConfigError(f"{source}: '{name}' must be {bound.describe()}, got {shorten(value)}"
                              + (f" ({bound.why})" if bound.why else ""))
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{source}: '{name}' must be true or false, got {shorten(value)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{source}: '{name}' must be a string, got {shorten(value)}")
        if "\x00" in value or len(value) > 4096:
            raise ConfigError(f"{source}: '{name}' must be a short string without NUL bytes, "
                              f"got {shorten(value)}")
        if bound is not None and bound.choices is not None and value not in bound.choices:
            raise ConfigError(f"{source}: '{name}' must be {bound.describe()}, got {shorten(value)}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{source}: '{name}' must be a list, got {shorten(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            if len(value) > 1000:
                raise ConfigError(f"{source}: '{name}' has {len(value)} entries, at most 1000")
            return tuple(_coerce(f"{name}[{i}]", args[0], v, source, bound) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(
                f"{source}: '{name}' must have {len(args)} entries, got {len(value)}: {shorten(value)}"
            )
        return tuple(_coerce(f"{name}[{i}]", a, v, source, bound)
                     for i, (a, v) in enumerate(zip(args, value, strict=True)))
    raise TypeError(f"unsupported field type {tp!r} for {name}")  # programming error


def build(cls: type[T], mapping: Mapping[str, Any], source: str, base: T | None = None) -> T:
    """Build the frozen dataclass ``cls`` from ``mapping``, strictly.

    Parameters
    ----------
    cls
        A frozen dataclass; fields declared with :func:`param` are checked against their bound.
    mapping
        Keys and values (from TOML, JSON or ``--set``).
    source
        Where the values came from (a file name and table, ``--set``): used in error messages.
    base
        Values not in ``mapping`` are taken from ``base``; without it, from the field defaults.
    """
    if not isinstance(mapping, Mapping):
        raise ConfigError(f"{source}: must be a table of key = value, got {shorten(mapping)}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    values: dict[str, Any] = {}
    specs = {name: bound for name, _, bound in _field_specs(cls)}
    for key, value in mapping.items():
        if key not in fields:
            raise ConfigError(f"{source}: unknown key {shorten(key)}{suggest(key, fields)}; "
                              f"valid keys: {', '.join(fields)}")
        values[key] = _coerce(key, hints[key], value, source, specs[key])
    missing = [n for n, f in fields.items() if n not in values and base is None
               and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    if missing:
        raise ConfigError(f"{source}: missing key(s) {', '.join(repr(m) for m in missing)}")
    with source_of(source):
        obj = dataclasses.replace(base, **values) if base is not None else cls(**values)  # type: ignore[type-var]
    if not isinstance(obj, Validated):  # a plain dataclass: check it here
        check_fields(obj, source)
        validate = getattr(obj, "validate", None)
        if validate is not None:
            validate(source)
    return obj


# --------------------------------------------------------------------------------------------
# Files and command-line values
# --------------------------------------------------------------------------------------------


def check_path(text: Any, what: str) -> Path:
    """A user-given path: a non-empty string without NUL bytes (``what`` names the flag or key)."""
    if not isinstance(text, (str, Path)):
        raise ConfigError(f"{what}: a path must be a string, got {shorten(text)}")
    s = str(text)
    if not s.strip():
        raise ConfigError(f"{what}: empty path")
    if "\x00" in s:
        raise ConfigError(f"{what}: path contains a NUL byte: {shorten(s)}")
    if len(s) > 4096:
        raise ConfigError(f"{what}: path is {len(s)} characters long, at most 4096")
    return Path(s)


def file_label(path: str | Path) -> str:
    """How a file is named in messages: its path, shortened past 200 characters."""
    text = str(path)
    if not text.isprintable():
        text = repr(text)
    return text if len(text) <= 200 else f"{text[:180]}... ({len(text)} characters)"


def read_text(path: str | Path, what: str | None = None, max_bytes: int = MAX_CONFIG_BYTES) -> str:
    """Read a user's UTF-8 text file (a leading byte-order mark is dropped), at most ``max_bytes``.

    ``what`` names the file in messages (default: its path).
    """
    p = check_path(path, what or "file")
    where = what or file_label(p)
    try:
        if p.is_dir():
            raise ConfigError(f"{where}: is a folder, not a file")
        if p.exists() and not p.is_file():  # a FIFO, a device, a socket: reading could hang
            raise ConfigError(f"{where}: not a regular file")
        with p.open("rb") as fh:
            data = fh.read(max_bytes + 1)
    except FileNotFoundError:
        raise ConfigError(f"{where}: file not found") from None
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read: {exc.strerror or exc}") from None
    if len(data) > max_bytes:
        raise ConfigError(f"{where}: larger than {max_bytes} bytes")
    return decode_text(data, where)


def read_csv_rows(path: Any, what: str, max_bytes: int) -> tuple[str, list[tuple[int, list[str]]]]:
    """Read a small CSV file for a loader: ``(label of the file, [(line number, cells), ...])``
    without the blank lines; a missing, unreadable or malformed file is a one-line
    :class:`ConfigError` naming ``what`` or the file."""
    import csv
    import io

    p = check_path(path, what)
    where = file_label(p)
    text = read_text(p, where, max_bytes)
    try:
        rows = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error as exc:
        raise ConfigError(f"{where}: not a valid CSV file: {shorten(str(exc))}") from None
    return where, [(n, r) for n, r in enumerate(rows, start=1) if r and any(c.strip() for c in r)]


def decode_text(data: bytes, where: str, what: str = "") -> str:
    """``data`` as UTF-8 text without a leading byte-order mark; binary data (a NUL byte) or
    invalid UTF-8 raises :class:`ConfigError` naming ``where`` (``what``: the part read, e.g.
    ``" in the header line"``)."""
    if b"\x00" in data:
        raise ConfigError(f"{where}: a binary file, not text" + (f" (NUL byte{what})" if what else ""))
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{where}: not a text (UTF-8) file: invalid byte at offset {exc.start}") from None
    return text.removeprefix("\ufeff")


_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|[+-]?(?:inf|infinity|nan)",
                     re.IGNORECASE | re.ASCII)


def parse_number(text: str) -> float:
    """A decimal number written in ASCII (``1.5``, ``-2e3``, ``inf``), as a float.

    Stricter than ``float()``, which also takes ``1_0`` and non-ASCII digits such as ``١``:
    anything else raises ``ValueError``.
    """
    t = text.strip()
    if len(t) > 400 or not _NUMBER.fullmatch(t):
        raise ValueError(f"not a number: {text!r}")
    return float(t)


def _depth(value: Any, limit: int = MAX_DEPTH) -> int:
    """Nesting depth of lists and tables (stops counting past ``limit``)."""
    stack = [(value, 0)]
    deepest = 0
    while stack:
        v, d = stack.pop()
        deepest = max(deepest, d)
        if d > limit:
            return d
        if isinstance(v, dict):
            stack.extend((x, d + 1) for x in v.values())
        elif isinstance(v, list):
            stack.extend((x, d + 1) for x in v)
    return deepest


def _parse_toml(text: str, where: str) -> dict[str, Any]:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: invalid TOML: {shorten(str(exc), 200)}") from None
    except RecursionError:
        raise ConfigError(f"{where}: nested deeper than {MAX_DEPTH} levels") from None
    except ValueError as exc:  # e.g. an integer past Python's digit limit
        raise ConfigError(f"{where}: invalid value: {shorten(str(exc), 120)}") from None
    if _depth(data) > MAX_DEPTH:
        raise ConfigError(f"{where}: nested deeper than {MAX_DEPTH} levels")
    return data


def load_toml(path: str | Path, what: str | None = None) -> dict[str, Any]:
    """Read a TOML file; every failure is a :class:`ConfigError` naming the file."""
    where = what or file_label(path)
    return _parse_toml(read_text(path, where), where)


def load_json(path: str | Path, what: str | None = None) -> Any:
    """Read a strict JSON file (no ``NaN``/``Infinity`` tokens, no duplicate keys)."""
    where = what or file_label(path)
    text = read_text(path, where)

    def no_constant(name: str) -> Any:
        raise ConfigError(f"{where}: '{name}' is not strict JSON (non-finite numbers are written "
                          "as the strings \"inf\"/\"-inf\", or null)")

    def pairs(items: list[tuple[str, Any]]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for k, v in items:
            if k in out:
                raise ConfigError(f"{where}: duplicate key {shorten(k)}")
            out[k] = v
        return out

    try:
        data = json.loads(text, parse_constant=no_constant, object_pairs_hook=pairs)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{where}: invalid JSON: {exc.msg} at line {exc.lineno}") from None
    except RecursionError:
        raise ConfigError(f"{where}: nested deeper than {MAX_DEPTH} levels") from None
    except ValueError as exc:  # integer digit limit
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"{where}: invalid value: {shorten(str(exc), 120)}") from None
    if _depth(data) > MAX_DEPTH:
        raise ConfigError(f"{where}: nested deeper than {MAX_DEPTH} levels")
    return data


def parse_set(items: typing.Sequence[str]) -> dict[str, dict[str, Any]]:
    """Parse ``--set section.key=value`` items (values in TOML syntax) into nested dicts.

    ``--set controller.kp=[2,2,2]`` gives ``{"controller": {"kp": [2, 2, 2]}}``.  A value that
    is not valid TOML is taken as a string (``--set trajectory.kind=circle``,
    ``--set trajectory.file=path/wp.csv``), unless it starts like a list, table or quoted string.
    A key given twice is an error (it would be ambiguous which one wins).
    """
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        if not isinstance(item, str) or "=" not in item:
            raise ConfigError(f"--set: expected section.key=value, got {shorten(item)}")
        if "\x00" in item:
            raise ConfigError(f"--set: value contains a NUL byte: {shorten(item)}")
        if "\n" in item or "\r" in item:
            raise ConfigError(f"--set: one key=value per --set, without line breaks: {shorten(item)}")
        key, raw = item.split("=", 1)
        key = key.strip()
        if key.count(".") != 1 or not all(key.split(".")):
            raise ConfigError(f"--set: key {shorten(key)} must be section.key (e.g. vehicle.m)")
        section, name = key.split(".", 1)
        text = raw.strip()
        if not text:
            raise ConfigError(f"--set: no value given for {shorten(key)}")
        if len(text) > 10_000:
            raise ConfigError(f"--set: value of {shorten(key)} is {len(text)} characters, at most 10000")
        try:
            value = _parse_toml(f"v = {text}", f"--set {key}")["v"]
        except ConfigError:
            if text[0] in "[{\"'" or "\n" in text:  # meant as TOML but broken
                raise ConfigError(f"--set: cannot parse value of {shorten(key)}: {shorten(raw)}") from None
            value = text  # a bare word or path: taken as a string
        if name in out.get(section, {}):
            raise ConfigError(f"--set: {shorten(key)} given twice")
        out.setdefault(section, {})[name] = value
    return out
