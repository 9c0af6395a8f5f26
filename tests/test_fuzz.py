"""Property-based fuzz of the whole input boundary (Hypothesis).

Every generated input (run-config tables, TOML and JSON documents, ``--set`` items, vehicle
files, waypoint CSVs, command lines, ``reproduce --only`` lists) must end in one of two ways: a valid, checked
configuration, or a :class:`~birotor.ConfigError` whose message is one line, names where the
value came from, and stays short.  Any other exception, or an example slower than the deadline,
fails the test.  The default suite runs 2,100 examples in all; the slow-marked variants (``-m
slow``) run ten times as many.

When an input surface is added (a file, a flag, a table), it is added here in the same commit.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import tempfile
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import birotor
from birotor.cli import main
from birotor.config import ConfigError, parse_set
from birotor.controllers import CONTROLLERS
from birotor.conventions import STATE_NAMES
from birotor.experiment import SECTIONS, load_config_file, resolve
from birotor.references import (
    REFERENCES,
    check_reference_span,
    load_waypoints,
    waypoints_from_arrays,
)
from birotor.report.items import ITEMS
from birotor.report.reproduce import parse_only
from birotor.sim import SimConfig
from birotor.vehicle import Vehicle, load_vehicle

#: Longest error message accepted: values are cut to 80 characters, file names to 200.
MAX_MESSAGE = 700
#: Per-example time bound (ms).  Validation never compiles or simulates; the bound is loose
#: for slow or loaded machines (a first example that imports a module took 4.5 s on a 2-core
#: machine at load 6) but catches hangs (a step count or an unroll factor in the millions).
DEADLINE_MS = 10_000

_TMP = Path(tempfile.mkdtemp(prefix="birotor-fuzz-"))


def _profile(n: int, deadline: float | None = DEADLINE_MS) -> settings:
    # derandomized, so CI is repeatable; BIROTOR_FUZZ_RANDOM=1 explores new examples instead
    return settings(max_examples=n, deadline=deadline, database=None,
                    derandomize=not os.environ.get("BIROTOR_FUZZ_RANDOM"),
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.filter_too_much])


def _check_error(exc: ConfigError) -> None:
    msg = str(exc)
    assert "\n" not in msg and msg.strip() == msg, repr(msg)
    assert 0 < len(msg) <= MAX_MESSAGE, f"{len(msg)} characters: {msg[:200]}"


@contextlib.contextmanager
def _boundary():
    """The property: either the body returns, or it raises a well-formed ConfigError."""
    try:
        yield
    except ConfigError as exc:
        _check_error(exc)
        event("ConfigError")
    else:
        event("valid")


# ---------------------------------------------------------------------------------------------
# Strategies
# ---------------------------------------------------------------------------------------------

_VALID_KEYS: dict[str, list[str]] = {
    "vehicle": [f for f in Vehicle.__dataclass_fields__] + ["cT", "cD", "rho", "A", "R", "file"],
    "controller": ["name", *sorted({f for c in CONTROLLERS.values()
                                    for f in c.gains_class.__dataclass_fields__})],
    "trajectory": ["kind", "file", "n_waypoints",
                   *sorted({f for c in REFERENCES.values() for f in c.__dataclass_fields__})],
    "sim": list(SimConfig.__dataclass_fields__),
    "initial": [*STATE_NAMES, "start"],
    "plant": ["name", "tilt_rate_torque", "mujoco"],
    "actuators": ["motor_tau", "servo", "servo_tau", "servo_wn", "servo_zeta", "tilt_rate_max"],
    "sensors": ["noise", "bias", "delay_steps"],
    "wind": ["mean", "turbulence", "w20", "altitude", "airspeed_min", "gust", "gust_start", "gust_length",
             "force", "torque", "load_start", "load_end", "load_file", "load_profile"],
}

_SPECIAL_FLOATS = [0.0, -0.0, 1e-300, -1e-300, 1e-9, 1e300, -1e300, math.inf, -math.inf, math.nan,
                   0.5 * math.pi, math.pi, 1e5, 1e7, 1e9, 1e15, 5e-324]
_SPECIAL_INTS = [0, -1, 1, 7, 64, 65, 10**6, 10**9, 2**63, 10**30, 10**400, -(10**400)]
_SPECIAL_STRINGS = ["", " ", "inf", "nan", "-inf", "cbfl", "bs", "fl", "circle", "paraboloid",
                    "hover", "figure8", "waypoints", "exact", "previous", "neglect", "filter",
                    "paper", "rigid", "mujoco", "ideal", "first", "second",
                    "\x00", "\ufeff", "<script>alert(1)</script>", "x" * 5000, "/nonexistent.csv",
                    "../../etc/passwd", "é"]

scalars = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(_SPECIAL_FLOATS),
    st.integers(min_value=-(10**20), max_value=10**20),
    st.sampled_from(_SPECIAL_INTS),
    st.booleans(),
    st.text(max_size=12),
    st.sampled_from(_SPECIAL_STRINGS),
)
values = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=7) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=12,
)


_PLAUSIBLE: dict[str, list[Any]] = {
    "name": ["cbfl", "bs", "fl"], "kind": ["circle", "paraboloid", "hover", "figure8"],
    "duration": [0.01, 0.1, 1.0, 2.0], "dt": [1e-3, 2e-3, 1e-2], "log_every": [1, 2, 5],
    "substeps": [1, 2, 4], "unroll": [1, 4, 8], "loop": ["exact", "previous"],
    "model": ["paper", "exact"], "feasible": [True, False], "loop_tol": [1e-9, 1e-6],
    "loop_max_iterations": [2, 30], "feasible_max_tilt": [0.3, 0.6], "feasible_max_rate": [1.0, 3.0],
    "cmd_derivatives": ["neglect", "filter"], "kp": [[2.0, 2.0, 2.0], [1.0, 1.0, 1.0]],
    "seed": [0, 1, 2**63], "tilt_rate_torque": [True, False], "motor_tau": [0.0, 0.02],
    "servo": ["ideal", "first", "second"], "servo_tau": [0.0, 0.05], "tilt_rate_max": [3.0, "inf"],
    "noise": [{"x": 0.01, "phi": 0.002}, {}, {"zz": 1.0}], "bias": [{"z": 0.1}, {"x": -1.0}],
    "delay_steps": [0, 3, 1000, 1001], "mean": [[3.0, 0.0, 0.0], [1e3, 0, 0], [1.0]],
    "turbulence": ["light", "moderate", "severe", "none", "storm"], "w20": [7.7, 0.0, -1.0],
    "gust": [[0.0, 0.0, 2.0]], "force": [[0.0, 1.0, 0.0]], "load_end": ["inf", 1.0, 0.0],
    "load_profile": [[[0, 0, 0, 0], [1, 1, 2, 3]], [[0, 0, 0, 0, 0, 0, 0], [0.5, 0, 0, 0, 0, 0, 1]], [],
                     [[0, 0, 0]], [[1, 0, 0, 0], [0.5, 0, 0, 0]]],
    "load_file": ["/nonexistent.csv", "", "a\x00.csv"],
    "allocation": ["clip", "priority", "yaw-first"], "trig": ["xla", "fast", "XLA"],
    "series": ["full", "error", "none", "all"],
    "start": ["rest-level", "trim", "rest", "Trim", ""],
}


@st.composite
def near_valid(draw: Any, key: str) -> Any:
    """A value for ``key`` that is often plausible: a default scaled, or a short list of them."""
    choice = draw(st.integers(0, 5))
    if choice == 0:
        return draw(values)
    if choice >= 4:  # a value the key plausibly takes
        return draw(st.sampled_from(_PLAUSIBLE.get(key, [1.0])))
    base = draw(st.sampled_from([0.0, 1.0, 0.03, 5.5, 10.0, 1e-3, 50.0, -2.0]))
    scale = draw(st.sampled_from([1.0, -1.0, 0.0, 1e-6, 1e6, 1e300, 2.0]))
    v = base * scale
    if choice == 3:
        return [v] * draw(st.integers(0, 7))
    return v


@st.composite
def sections_st(draw: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    names = draw(st.lists(st.sampled_from([*SECTIONS, "controler", "seed", "x"]), max_size=5,
                          unique=True))
    for name in names:
        if name == "seed":
            out["seed"] = draw(st.one_of(st.integers(-5, 2**70), values))
            continue
        if draw(st.integers(0, 20)) == 0:
            out[name] = draw(values)  # not a table at all
            continue
        keys = _VALID_KEYS.get(name, ["x"])
        table: dict[str, Any] = {}
        for _ in range(draw(st.integers(0, 4))):
            key = draw(st.sampled_from(keys)) if draw(st.integers(0, 5)) else draw(st.text(max_size=8))
            table[key] = draw(near_valid(key))
        out[name] = table
    return out


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def to_toml(data: dict[str, Any]) -> str:
    """A small TOML writer for the fuzz (top-level scalars first, then one table per section)."""
    lines = [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"[{json.dumps(k)}]")
            lines += [f"{json.dumps(kk)} = {_toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


@st.composite
def mutated(draw: Any, text: str) -> bytes:
    """The document as bytes, sometimes damaged: truncated, bytes flipped, a BOM, binary."""
    data = text.encode("utf-8", "surrogatepass")
    kind = draw(st.integers(0, 6))
    if kind == 1 and data:
        data = data[: draw(st.integers(0, len(data)))]
    elif kind == 2 and data:
        i = draw(st.integers(0, len(data) - 1))
        data = data[:i] + bytes([draw(st.integers(0, 255))]) + data[i + 1:]
    elif kind == 3:
        data = b"\xef\xbb\xbf" + data
    elif kind == 4:
        data = draw(st.binary(max_size=200))
    elif kind == 5:
        depth = draw(st.integers(1, 3000))
        data = data + b"deep = " + b"[" * depth + b"]" * depth + b"\n"
    return data


def _file(data: bytes, suffix: str) -> Path:
    fd, name = tempfile.mkstemp(suffix=suffix, dir=_TMP)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    return Path(name)


# ---------------------------------------------------------------------------------------------
# Properties (each used twice: the default count, and ten times more under -m slow)
# ---------------------------------------------------------------------------------------------


def prop_resolve(sections: dict[str, Any]) -> None:
    with _boundary():
        spec = resolve(sections, source="fuzz")
        assert spec.sim.n_steps >= 1 and spec.sim.n_steps * spec.sim.substeps <= spec.sim.max_work
        assert all(math.isfinite(v) for v in spec.x0)


def prop_config_file(sections: dict[str, Any], data: st.DataObject) -> None:
    as_json = data.draw(st.booleans())
    if as_json:
        try:  # strict JSON where the values allow it; NaN/Infinity tokens otherwise
            text = json.dumps(sections, allow_nan=False, default=str)
        except ValueError:
            text = json.dumps(sections, default=str)
    else:
        try:
            text = to_toml(sections)
        except TypeError:
            return
    path = _file(data.draw(mutated(text)), ".json" if as_json else ".toml")
    with _boundary():
        resolve(load_config_file(path), source=str(path))


def prop_set(items: list[str]) -> None:
    with _boundary():
        resolve(parse_set(items), source="--set")


def prop_vehicle_file(table: dict[str, Any], data: st.DataObject) -> None:
    try:
        text = to_toml(table)
    except TypeError:
        return
    path = _file(data.draw(mutated(text)), ".toml")
    with _boundary():
        v = load_vehicle(path)
        assert v.m > 0 and min(v.principal_moments) > 0


def prop_waypoints(text: str, data: st.DataObject) -> None:
    path = _file(data.draw(mutated(text)), ".csv")
    with _boundary():
        ref = load_waypoints(path)
        check_reference_span(ref, SimConfig(duration=data.draw(st.sampled_from([1.0, 50.0]))), "fuzz")
        assert len(ref.times) >= 2


def prop_waypoint_arrays(gaps: list[float], coords: list[list[float]], start: float) -> None:
    """The library constructor: arrays of any size, gaps down to 1e-12 s, coordinates to 1e12."""
    n = min(len(gaps) + 1, len(coords))
    times = [start]
    for g in gaps[: n - 1]:
        times.append(times[-1] + g)
    with _boundary():
        ref = waypoints_from_arrays(times, [c[:3] for c in coords[:n]], source="fuzz")
        sample = ref.sample(ref.times[0] + 0.5 * (ref.times[-1] - ref.times[0]))
        assert all(math.isfinite(float(x)) for x in sample.s)  # the snap stays finite


def prop_reproduce_only(values: list[str]) -> None:
    """``birotor reproduce --only ...``: the item list is checked before anything runs."""
    with _boundary():
        items = parse_only(values)
        assert items and set(items) <= set(ITEMS)


def _cli_property(argv: list[str]) -> None:
    """A command line run with ``--dry-run`` exits 0, or 2 with one well-formed error line last;
    never a traceback."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse's own exits (usage errors, --help)
            code = exc.code
    text = err.getvalue()
    assert code in (0, 2), (code, text[-500:])
    event(f"exit {code}")
    assert "Traceback" not in text
    if code == 2:
        lines = [ln for ln in text.splitlines() if ln.strip()]
        assert lines and lines[-1].startswith("birotor: error:"), text[-500:]
        assert all(ln.startswith("birotor: ") for ln in lines), text[-500:]
        assert len(lines[-1]) <= MAX_MESSAGE + 100, lines[-1][:200]


def prop_cli(argv: list[str]) -> None:
    _cli_property(["simulate", *argv, "--dry-run", "--out", str(_TMP / "never-written")])


# ---- strategies for the files and command lines ----------------------------------------------

_PAPER = {k: v for k, v in birotor.vehicle.vehicle_to_dict(birotor.paper_vehicle()).items()
          if k != "name"}


@st.composite
def vehicle_tables(draw: Any) -> dict[str, Any]:
    """The paper's vehicle with a few keys perturbed, dropped, misspelt or added."""
    table = dict(_PAPER)
    for _ in range(draw(st.integers(0, 3))):
        key = draw(st.sampled_from([*_PAPER, "cT", "rho", "mass", "Ixx", "name"]))
        how = draw(st.integers(0, 4))
        if how == 0:
            table.pop(key, None)
        elif how == 1 or not isinstance(_PAPER.get(key), float):
            table[key] = draw(values)
        else:
            table[key] = _PAPER[key] * draw(st.sampled_from([0.5, 2.0, 10.0, -1.0, 0.0, 1e6, 1e300,
                                                             1e-300, 100.0]))
    return table


@st.composite
def csv_texts(draw: Any, headers: list[str], junk: list[str], starts: list[float], steps: list[float],
              span: float, ints: bool = False) -> str:
    """Near-valid numeric CSVs of a time column and ``len(header) - 1`` values: mostly good rows
    (increasing times, values within ``+-span``), with junk cells, short or long rows, repeated
    or decreasing times, and any line ending."""
    header = draw(st.sampled_from(headers))
    ncol = max(1, len(header.split(",")))
    nums = st.floats(allow_nan=True, allow_infinity=True).map(repr)
    if ints:
        nums = nums | st.integers(-(10**6), 10**6).map(str)
    nums = nums | st.sampled_from(junk)
    rows = []
    t = draw(st.sampled_from(starts))
    for _ in range(draw(st.integers(0, 8) | st.integers(2, 5))):
        if draw(st.integers(0, 9)):
            t += draw(st.sampled_from(steps))
            row = [repr(t)] + [draw(nums) if draw(st.integers(0, 30)) == 0 else
                               repr(draw(st.floats(-span, span))) for _ in range(ncol - 1)]
        else:
            row = [draw(nums) for _ in range(draw(st.integers(0, ncol + 1)))]
        rows.append(",".join(row))
    return "\n".join([header, *rows]) + draw(st.sampled_from(["", "\n", "\r\n"]))


def waypoint_texts() -> st.SearchStrategy[str]:
    return csv_texts(
        ["t,x,y,z"] * 4 + ["t,x,y,z,psi"] * 2 + [" t , x , y , z ", "t,x,y", "x,y,z,t", "",
                                                 "t,x,y,z,psi,extra", "\ufefft,x,y,z"],
        ["", "abc", "1e999", "0x10", "1_0", "nan", "-0", "1" * 400, "\"1,2\"", "x" * 200_000],
        [0.0, 0.0, -5.0, 1.0, 60.0, -100.0], [0.5, 2.0, 10.0, 1.0, 3.0, 1e-9, -1.0, 0.0], 50.0, ints=True)


def load_profile_texts() -> st.SearchStrategy[str]:
    """External-load profiles (``[wind] load_file``): near-valid CSVs, as for the waypoints."""
    return csv_texts(
        ["t,fx,fy,fz"] * 3 + ["t,fx,fy,fz,mx,my,mz"] * 3 + [" t , fx , fy , fz ", "t,fx,fy", "fx,fy,fz,t",
                                                           "", "t,x,y,z", "\ufefft,fx,fy,fz"],
        ["", "abc", "1e999", "2e6", "-2e6", "nan", "-0", "1" * 400],
        [0.0, 0.0, -1.0, 0.5, 2e7], [0.1, 1.0, 1e-7, 1e-6, -1.0, 0.0], 100.0)


def prop_load_profile(text: str, data: st.DataObject) -> None:
    """A load-profile CSV is refused with one line, or gives rows whose load is finite at any
    time (linear between rows, zero outside)."""
    import jax.numpy as jnp

    from birotor.wind import WindModel, load_profile_file, profile_load

    path = _file(data.draw(mutated(text)), ".csv")
    with _boundary():
        rows = load_profile_file(path, "fuzz")
        ts = [r[0] for r in rows]
        assert len(rows) >= 2 and all(b > a for a, b in zip(ts, ts[1:], strict=False))
        t = data.draw(st.floats(-1.0, ts[-1] + 1.0))
        f, m = profile_load(WindModel(load_profile=rows), jnp.asarray(t))
        assert np.isfinite(np.asarray(f)).all() and np.isfinite(np.asarray(m)).all()


_FLAG_VALUES = {
    "--controller": st.sampled_from(["cbfl", "bs", "fl", "fll", "", "5", "[1]"]),
    "--plant": st.sampled_from(["paper", "rigid", "mujoco", "mujco", "", "<x/>", "5"]),
    "--trajectory": st.sampled_from(["circle", "paraboloid", "hover", "figure8", "waypoints", "x", ""]),
    "--duration": st.sampled_from(["1", "50", "0", "-1", "nan", "inf", "1e300", "1e-300", "abc",
                                   "1" * 5000, "0.0005"]),
    "--dt": st.sampled_from(["0.001", "0", "1e-300", "1e300", "0.0007", "2"]),
    "--substeps": st.sampled_from(["1", "4", "0", "-1", "1000000", "1.5", "9" * 50]),
    "--log-every": st.sampled_from(["1", "10", "7", "0", "1000000000"]),
    "--seed": st.sampled_from(["0", "1", "-1", "1e3", "9" * 5000, str(2**64)]),
    "--set": st.one_of(
        st.builds(lambda s, k, v: f"{s}.{k}={v}",
                  st.sampled_from([*SECTIONS, "foo"]),
                  st.sampled_from(sorted({k for ks in _VALID_KEYS.values() for k in ks}) + ["zz"]),
                  st.sampled_from(["1", "-1", "0", "1e400", "nan", "inf", "[1,2,3]", "[[[[1]]]]",
                                  "[" * 2000 + "]" * 2000, "\"a\"", "'unterminated", "{a=1}",
                                  "true", "9" * 5000, "<b>x</b>", "1" * 100_000])),
        st.text(max_size=30)),
    "--vehicle": st.sampled_from(["", "/nonexistent.toml", "/", "/dev/null", "/etc/passwd"]),
    "--config": st.sampled_from(["", "/nonexistent.toml", "/", "/dev/null", "/etc/hostname",
                                 "/nonexistent.json"]),
    "--waypoints": st.sampled_from(["", "/nonexistent.csv", "/", "/dev/null"]),
    "--format": st.sampled_from(["parquet", "csv", "CSV", "json", "", "parquet,csv"]),
}

argvs = st.lists(
    st.one_of(
        st.sampled_from(sorted(_FLAG_VALUES)).flatmap(
            lambda f: _FLAG_VALUES[f].map(lambda v, f=f: [f, v])),
        st.lists(st.text(max_size=10), max_size=2),
        st.sampled_from([["--quiet"], ["--unknown"], ["--duration"], ["-h"]]).filter(
            lambda a: a != ["-h"]),
    ),
    max_size=6,
).map(lambda parts: [x for p in parts for x in p])


# ---- Monte-Carlo: uncertainty files and the montecarlo command line ------------------------

_UNC_KEYS = ["dist", "mean", "std", "rel_std", "min", "max", "low", "high", "rel", "median", "sigma",
             "stdev", "lo"]
_UNC_PARAMS = ["m", "Ix", "Iy", "Iz", "Ixz", "xc", "l", "zc", "b", "d", "Jr", "gamma_x", "omega_max",
               "tilt_max", "mass", "name", ""]


@st.composite
def uncertainty_tables(draw: Any) -> dict[str, Any]:
    """Plausible distributions with keys and values perturbed, dropped, misspelt or added."""
    params: dict[str, Any] = {}
    for _ in range(draw(st.integers(0, 4))):
        name = draw(st.sampled_from(_UNC_PARAMS))
        dist = draw(st.sampled_from(["normal", "uniform", "lognormal", "gauss", ""]))
        table: dict[str, Any] = {"dist": dist}
        for key in draw(st.lists(st.sampled_from(_UNC_KEYS), max_size=4)):
            table[key] = draw(st.one_of(st.sampled_from([0.0, 0.01, 0.1, 1.0, -1.0, 5.0, 1e300, -1e300,
                                                         math.inf, math.nan, 1e-300]),
                                        st.floats(-10, 10), values))
        if draw(st.integers(0, 5)) == 0:
            table = draw(values)
        params[name] = table
    out: dict[str, Any] = {"parameters": params}
    if draw(st.integers(0, 6)) == 0:
        out[draw(st.sampled_from(["param", "wind", ""]))] = draw(values)
    return out


def prop_uncertainty_file(table: dict[str, Any], data: st.DataObject) -> None:
    """An uncertainty file is either refused with one line, or every draw is a number within
    its bounds (or NaN: bounds that keep almost nothing), reproducibly."""
    from birotor.montecarlo import load_uncertainty

    try:
        text = to_toml(table)
    except TypeError:
        return
    path = _file(data.draw(mutated(text)), ".toml")
    with _boundary():
        unc = load_uncertainty(path, birotor.paper_vehicle())
        seed = data.draw(st.sampled_from([0, 1, 2**63]))
        for i in (0, 1, 10**6):
            drawn = unc.draw(seed, i)
            assert drawn == unc.draw(seed, i)
            for d in unc.dists:
                x = drawn[d.param]
                assert math.isnan(x) or d.lo <= x <= d.hi
            v, why = unc.vehicle(birotor.paper_vehicle(), drawn)
            assert (v is None) == bool(why) and "\n" not in why


@st.composite
def wind_tables(draw: Any) -> dict[str, Any]:
    keys = _VALID_KEYS["wind"] + ["wind", "speed"]
    return {k: draw(near_valid(k)) for k in draw(st.lists(st.sampled_from(keys), max_size=5))}


def prop_wind_file(table: dict[str, Any], data: st.DataObject) -> None:
    """A ``--wind`` file is refused with one line, or gives a model whose turbulence is stationary
    with the intensity of MIL-F-8785C (finite filters)."""
    from birotor.config import load_toml
    from birotor.wind import dryden, wind_from_mapping

    try:
        text = to_toml(table)
    except TypeError:
        return
    path = _file(data.draw(mutated(text)), ".toml")
    with _boundary():
        m = wind_from_mapping(load_toml(path), str(path))
        if m.turbulent:
            d = dryden(m, 1e-3)
            assert all(np.isfinite(a).all() for a in d)


_MC_FLAGS = {
    "--n": st.sampled_from(["1", "10", "0", "-1", "1e3", "10000001", "9" * 50, ""]),
    "--uncertainty": st.sampled_from(["", "/nonexistent.toml", "/", "/dev/null", "/etc/passwd"]),
    "--wind": st.sampled_from(["", "/nonexistent.toml", "/", "/dev/null", "/etc/passwd"]),
    "--chunk": st.sampled_from(["1", "256", "0", "100001", "abc"]),
    "--keep-series": st.sampled_from(["0", "20", "-1", "1e9", "x"]),
    "--workers": st.sampled_from(["1", "2", "0", "257", "two"]),
    "--scheduler": st.sampled_from(["tcp://127.0.0.1:8786", "localhost:8786", "", "bad address",
                                    "http://x", "tcp://" + "a" * 400, "<b>"]),
    **{f: _FLAG_VALUES[f] for f in ("--controller", "--plant", "--trajectory", "--duration", "--dt",
                                     "--seed", "--vehicle", "--config", "--set", "--log-every")},
}
mc_argvs = st.lists(
    st.one_of(
        st.sampled_from(sorted(_MC_FLAGS)).flatmap(lambda f: _MC_FLAGS[f].map(lambda v, f=f: [f, v])),
        st.sampled_from([["--resume"], ["--quiet"], ["--unknown"], ["--n"], ["--workers", "2", "--scheduler",
                                                                           "tcp://x:1"]]),
    ),
    max_size=6,
).map(lambda parts: ["--n", "2", *[x for p in parts for x in p]])


def prop_montecarlo_cli(argv: list[str]) -> None:
    """``birotor montecarlo``: everything is checked before anything flies (``--dry-run``)."""
    _cli_property(["montecarlo", *argv, "--dry-run", "--out", str(_TMP / "mc-never-written")])


# ---- tuning: objective files and the tune command line ----------------------------------------

_OBJ_KEYS = ["error", "effort", "unallocated", "singular", "thrust_margin", "incomplete", "eror", "weights"]


@st.composite
def objective_tables(draw: Any) -> dict[str, Any]:
    """Weights of a tuning objective, plausible or not, sometimes misspelt or nested."""
    out: dict[str, Any] = {}
    for key in draw(st.lists(st.sampled_from(_OBJ_KEYS), max_size=6)):
        out[key] = draw(st.one_of(st.sampled_from([0.0, 0.2, 1.0, 0.99, 1.0001, -1.0, 1e6, 2e6, math.inf,
                                                   math.nan, "1"]), st.floats(-2, 2), values))
    if draw(st.integers(0, 8)) == 0:
        out = {"objective": out}
    return out


def prop_objective_file(table: dict[str, Any], data: st.DataObject) -> None:
    """An ``--objective`` file is refused with one line, or gives weights within their ranges."""
    from birotor.tune import load_objective

    try:
        text = to_toml(table)
    except TypeError:
        return
    path = _file(data.draw(mutated(text)), ".toml")
    with _boundary():
        obj = load_objective(path)
        assert 0 <= obj.thrust_margin < 1 and obj.error >= 0 and obj.effort >= 0
        assert obj.error > 0 or obj.effort > 0


_TUNE_FLAGS = {
    "--objective": st.sampled_from(["", "/nonexistent.toml", "/", "/dev/null", "/etc/passwd"]),
    "--uncertainty": _MC_FLAGS["--uncertainty"],
    "--batch": st.sampled_from(["1", "2", "0", "257", "-3", "x"]),
    "--iterations": st.sampled_from(["1", "200", "0", "10001", "1e3", "-5", ""]),
    "--learning-rate": st.sampled_from(["0.05", "0", "-1", "nan", "inf", "1e300", "x"]),
    "--clip": st.sampled_from(["1", "0", "-1", "nan", "1e-300"]),
    "--horizons": st.sampled_from(["10,25,50", "50", "1,2", "50,10", "0,50", "a", "", ",", "1," * 20 + "50",
                                   "nan,50", "-1,50", "25,50.0000001", "9" * 300]),
    "--method": st.sampled_from(["gradient", "cmaes", "adam", ""]),
    "--population": st.sampled_from(["16", "2", "1", "1025", "0", "-3", "x", "1e2"]),
    "--draws": st.sampled_from(["16", "1", "0", "4097", "nan"]),
    "--generations": st.sampled_from(["40", "1", "0", "100001", ""]),
    "--sigma": st.sampled_from(["0.3", "0", "-1", "5", "6", "nan", "inf", "x"]),
    "--heldout": st.sampled_from(["256", "1", "0", "100001"]),
    "--start": st.sampled_from(["", "/nonexistent.toml", "/", "/dev/null", *(
        str(Path(birotor.__file__).parent / "data" / f) for f in (
            "tuned/paraboloid-fl.toml", "paper_table1.toml", "conditions/robust.toml"))]),
    **{f: _FLAG_VALUES[f] for f in ("--controller", "--trajectory", "--duration", "--dt", "--seed",
                                     "--vehicle", "--config", "--set", "--waypoints")},
}
tune_argvs = st.lists(
    st.one_of(
        st.sampled_from(sorted(_TUNE_FLAGS)).flatmap(lambda f: _TUNE_FLAGS[f].map(lambda v, f=f: [f, v])),
        st.sampled_from([["--quiet"], ["--unknown"], ["--iterations"], ["--plant", "paper"], ["--resume"],
                         ["--method", "cmaes"]]),
    ),
    max_size=6,
).map(lambda parts: [x for p in parts for x in p])


def prop_tune_cli(argv: list[str]) -> None:
    """``birotor tune``: everything is checked before anything is compiled (``--dry-run``)."""
    _cli_property(["tune", *argv, "--dry-run", "--out", str(_TMP / "tune-never-written")])


_COMPARE_FLAGS = {
    "--paths": st.sampled_from(["eq91", "eq89,eq90", "eq92", "", ",", "eq91,eq91", "circle", "9" * 300]),
    "--entrants": st.sampled_from(["cbfl", "cbfl robust,lqr", "cbfl tuned", "fl robust", "lqr,lqr", "",
                                   "cbfl,", "nope", "bs exact"]),
    "--n": st.sampled_from(["2", "1000", "1", "0", "-1", "100001", "1e3", "x"]),
    "--mujoco": st.sampled_from(["0", "2", "50", "-1", "10001", "x"]),
    "--uncertainty": st.sampled_from(["none", "", "/nonexistent.toml", "/", "/dev/null", "/etc/passwd"]),
    "--config": _FLAG_VALUES["--config"],
    "--chunk": st.sampled_from(["1", "0", "100001", "abc"]),
    "--workers": st.sampled_from(["1", "0", "257", "two"]),
    **{f: _FLAG_VALUES[f] for f in ("--duration", "--seed")},
}
compare_argvs = st.lists(
    st.one_of(
        st.sampled_from(sorted(_COMPARE_FLAGS)).flatmap(
            lambda f: _COMPARE_FLAGS[f].map(lambda v, f=f: [f, v])),
        st.sampled_from([["--quiet"], ["--unknown"], ["--n"], ["--resume"]]),
    ),
    max_size=5,
).map(lambda parts: ["--paths", "eq91", "--entrants", "lqr", "--mujoco", "0", *[x for p in parts for x in p]])


def prop_compare_cli(argv: list[str]) -> None:
    """``birotor compare``: every cell is resolved and checked before anything is flown
    (``--dry-run``)."""
    _cli_property(["compare", *argv, "--dry-run", "--out", str(_TMP / "compare-never-written")])


# ---- birotor plot: folders and --out ---------------------------------------------------------


def _plot_folders() -> dict[str, str]:
    """Folders for ``birotor plot``: a well-formed run folder (synthetic rows), one whose time
    series is damaged, one without a time series, an empty folder, a file, a tuning folder."""
    import json

    import numpy as np

    from birotor.experiment import write_timeseries
    from birotor.recorder import BASE_COLUMNS

    root = _TMP / "plot"
    out: dict[str, str] = {}
    record = json.dumps({"config": {"controller": {"name": "cbfl"}, "trajectory": {"kind": "circle"},
                                    "vehicle": {"xc": 0.0, "l": 0.2, "zc": 0.1}}, "status": "ok"})
    metrics = json.dumps({"status": "ok", "reason": "completed", "failed": False, "end_time": 1.0,
                          "int_e_sq": 1.0})
    rows = np.zeros((11, len(BASE_COLUMNS)))
    rows[:, 0] = np.linspace(0, 1, 11)
    for name, series in (("run", "good"), ("bad", "damaged"), ("noseries", None)):
        d = root / name
        d.mkdir(parents=True, exist_ok=True)
        (d / "run.json").write_text(record)
        (d / "metrics.json").write_text(metrics)
        if series == "good":
            write_timeseries(d / "timeseries.parquet", list(BASE_COLUMNS), rows, "parquet")
        elif series == "damaged":
            (d / "timeseries.parquet").write_bytes(b"PAR1" + b"\x00" * 40)
        out[name] = str(d)
    (root / "empty").mkdir(exist_ok=True)
    out["empty"] = str(root / "empty")
    tune = root / "tune"
    tune.mkdir(exist_ok=True)
    (tune / "run.json").write_text(record)
    (tune / "history.csv").write_text("generation,horizon,best_cost,median_cost,success,sigma,seconds\n"
                                      "0,1.0,3.0,4.0,0.5,0.3,1.0\n1,1.0,2.0,3.0,0.75,0.3,1.0\n")
    out["tune"] = str(tune)
    out["file"] = str(root / "run" / "run.json")
    return out


_PLOT = _plot_folders()
plot_argvs = st.tuples(
    st.one_of(  # half of them drawable: the good run or the tuning alone (the run twice: refused)
        st.sampled_from([[_PLOT["run"]], [_PLOT["run"], _PLOT["run"]], [_PLOT["tune"]]]),
        st.lists(st.sampled_from([*_PLOT.values(), "/nonexistent", "", "/dev/null"]), max_size=12)),
    st.sampled_from([None, "p.png", "p.svg", "p.png", "p.PDF", "p.jpg", "p", ".png", "sub/missing/p.png"]),
    st.booleans(),
).map(lambda a: [*a[0], *([] if a[1] is None else ["--out", str(_TMP / "plot-out" / a[1])
                                                    if "missing" not in a[1] else str(_TMP / a[1])]),
                 *(["--quiet"] if a[2] else [])])


def prop_plot_cli(argv: list[str]) -> None:
    """``birotor plot``: a figure, or exit 2 with one line naming the folder, file or flag."""
    (_TMP / "plot-out").mkdir(exist_ok=True)
    _cli_property(["plot", *argv])


# ---- birotor validate: the scenario flags ------------------------------------------------------

_VALIDATE_FLAGS = {
    "--controller": _FLAG_VALUES["--controller"],
    "--trajectory": _FLAG_VALUES["--trajectory"],
    "--waypoints": st.sampled_from(["", "/nonexistent.csv", "/", "/dev/null",
                                    str(Path(birotor.__file__).parent / "data" / "example_waypoints.csv")]),
    "--config": st.sampled_from(["", "/nonexistent.toml", "/", "/dev/null",
                                 str(Path(birotor.__file__).parent / "data" / "conditions" / "robust.toml")]),
    "--vehicle": st.sampled_from(["", "/nonexistent.toml", "/dev/null", *(
        str(Path(birotor.__file__).parent / "data" / f)
        for f in ("paper_table1.toml", "paper_table1_drag.toml"))]),
    "--duration": _FLAG_VALUES["--duration"],
}
validate_argvs = st.lists(
    st.sampled_from(sorted(_VALIDATE_FLAGS)).flatmap(lambda f: _VALIDATE_FLAGS[f].map(lambda v, f=f: [f, v])),
    max_size=4,
).map(lambda parts: [x for p in parts for x in p])


def prop_validate_cli(argv: list[str]) -> None:
    """``birotor validate``: the scenario is resolved on every plant before anything flies."""
    _cli_property(["validate", *argv, "--dry-run", "--out", str(_TMP / "validate-never-written")])


# ---- trim and linearize: --velocity and the command lines ---------------------------------------

_VELOCITY_PARTS = st.one_of(st.floats(-2e3, 2e3).map(repr), st.sampled_from(
    ["0", "1", "-1", "1e3", "1000.0001", "nan", "inf", "-inf", "1_0", "", " ", "x", "1e400", "\u0661",
     "0x10", "5e-324"]))
velocity_texts = st.one_of(
    st.lists(_VELOCITY_PARTS, min_size=0, max_size=5).map(",".join),
    st.text(max_size=20),
    st.sampled_from(["0,0,0", "1,0,0", ",,", "1,2", "1,2,3,4", "1;2;3", "1 , 2 , 3", "9" * 300]),
)


def prop_velocity(text: str) -> None:
    """``--velocity``: three finite numbers within +-1000 m/s, or one line saying what is allowed."""
    import argparse

    from birotor.cli.trim import velocity_arg

    try:
        vel = velocity_arg(text)
    except argparse.ArgumentTypeError as exc:
        msg = str(exc)
        assert "\n" not in msg and msg.startswith("--velocity must be") and len(msg) <= MAX_MESSAGE
        event("refused")
    else:
        assert len(vel) == 3 and all(math.isfinite(v) and abs(v) <= 1e3 for v in vel)
        event("valid")


_TRIM_FLAGS = {
    "--velocity": velocity_texts,
    "--plant": st.sampled_from(["paper", "rigid", "mujoco", "mujco", "", "5"]),
    "--vehicle": _FLAG_VALUES["--vehicle"],
}
trim_argvs = st.lists(
    st.one_of(
        st.sampled_from(sorted(_TRIM_FLAGS)).flatmap(lambda f: _TRIM_FLAGS[f].map(lambda v, f=f: [f, v])),
        st.sampled_from([["--unknown"], ["--velocity"], ["--plant", "rigid"]]),
    ),
    max_size=4,
).map(lambda parts: [x for p in parts for x in p])


def prop_trim_cli(argv: list[str]) -> None:
    """``birotor trim``: a trim (exit 0) or one line (exit 2), never a traceback."""
    _cli_property(["trim", *argv, "--quiet"])


def prop_linearize_cli(argv: list[str]) -> None:
    """``birotor linearize``: a linearisation (exit 0) or one line (exit 2), never a traceback."""
    _cli_property(["linearize", *argv, "--quiet"])


# ---- the learning environments: make_functional's options and files ------------------------

_ENV_OPTIONS = {
    "task": st.sampled_from(["hover", "track", "fly", "", 1, None]),
    "action": st.sampled_from(["actuators", "virtual", "residual", "torque", 0]),
    "hold": st.sampled_from([1, 10, 0, -1, 100_001, 2.5, "10", True]),
    "draws": st.sampled_from([1, 256, 0, -1, 10**6, 1.5]),
    "max_error": st.sampled_from([5.0, -1.0, -0.5, 0.0, 1e5, math.nan, math.inf]),
    "max_speed_error": st.sampled_from([10.0, 0.0, -1.0, math.nan]),
    "max_rate": st.sampled_from([10.0, 0.0, 1e5]),
    "perturb_position": st.sampled_from([-1.0, 0.0, 1.0, -2.0, 1e4]),
    "perturb_attitude": st.sampled_from([-1.0, 0.2, 1.5]),
    "perturb_velocity": st.sampled_from([0.5, -3.0]),
    "perturb_rate": st.sampled_from([0.5, math.inf]),
    "penalty": st.sampled_from([1.0, 0.0, -1.0, math.nan]),
    "omega_range": st.sampled_from([0.5, 1.0, 0.0, 0.99]),
    "tilt_range": st.sampled_from([0.5, 1.6, 0.0]),
    "virtual_range": st.sampled_from([0.5, 1.0, 1.5]),
    "residual_range": st.sampled_from([0.1, 0.0, 2.0]),
    "holdd": st.just(3), "seed": st.sampled_from([0, -1, 2**70, "x"]),
    "uncertainty": st.sampled_from(["/nonexistent.toml", "/dev/null", "/", None]),
    "objective": st.sampled_from(["/nonexistent.toml", "/dev/null", 3, None]),
}


@st.composite
def env_options(draw: Any) -> tuple[Any, dict[str, Any]]:
    """A config (none, a short run, a circle, a hover point, a file that is not one) and options."""
    config = draw(st.sampled_from([None, {"sim": {"duration": 1.0}}, {"trajectory": {"kind": "circle"}},
                                   {"trajectory": {"kind": "hover", "z": 2.0}},
                                   {"initial": {"start": "rest-level"}},
                                   "/nonexistent.toml", 5, {"sim": {"duration": -1.0}}]))
    keys = draw(st.lists(st.sampled_from(sorted(_ENV_OPTIONS)), max_size=5, unique=True))
    return config, {k: draw(_ENV_OPTIONS[k]) for k in keys}


def prop_env_options(case: tuple[Any, dict[str, Any]]) -> None:
    """``make_functional`` (and so ``gymnasium.make("birotor/...")``) refuses bad options, configs
    and files in one line before anything is compiled, or builds an environment whose options are
    within their ranges."""
    from birotor.envs import make_functional

    config, options = case
    with _boundary():
        env = make_functional(config, **options)
        o = env.options
        assert o.hold >= 1 and o.error_bound > 0 and 0 < o.omega_range < 1 and env.n_steps >= 1


# ---- the tests ------------------------------------------------------------------------------

def _counts() -> tuple[float, float]:
    """The examples of each fuzz test as multiples of its weight, in the default suite and under
    ``-m slow``: ``[tool.birotor.fuzz]`` of ``pyproject.toml`` (``default``, ``slow``)."""
    table = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    fuzz = table.get("tool", {}).get("birotor", {}).get("fuzz", {})
    return float(fuzz.get("default", 1.0)), float(fuzz.get("slow", 10.0))


DEFAULT_SCALE, SLOW_SCALE = _counts()


def _pair(prop: Any, weight: int, *strategies: Any, deadline: float | None = DEADLINE_MS):
    """The default-suite test (``weight x default`` examples) and its ``-m slow`` twin (``weight x
    slow``) of one property."""
    fast = _profile(max(5, round(weight * DEFAULT_SCALE)), deadline)(given(*strategies)(prop))
    slow = _profile(max(5, round(weight * SLOW_SCALE)), deadline)(given(*strategies)(prop))
    return fast, pytest.mark.slow(slow)


test_fuzz_resolve_tables, test_fuzz_resolve_tables_slow = _pair(prop_resolve, 600, sections_st())
test_fuzz_config_files, test_fuzz_config_files_slow = _pair(prop_config_file, 300, sections_st(), st.data())
test_fuzz_set_items, test_fuzz_set_items_slow = _pair(prop_set, 300,
                                                      st.lists(_FLAG_VALUES["--set"], max_size=4))
test_fuzz_vehicle_files, test_fuzz_vehicle_files_slow = _pair(prop_vehicle_file, 300, vehicle_tables(),
                                                              st.data())
test_fuzz_waypoint_files, test_fuzz_waypoint_files_slow = _pair(prop_waypoints, 300, waypoint_texts(),
                                                                st.data())
test_fuzz_cli_argv, test_fuzz_cli_argv_slow = _pair(prop_cli, 300, argvs)
_gaps = st.lists(st.floats(1e-6, 100) | st.sampled_from([1e-12, 1e-7, 1e-6, 1e-3, 0.0, -1.0, 1e8]),
                 max_size=6)
_coords = st.lists(st.lists(st.floats(-100, 100) | st.floats(-2e6, 2e6) | st.sampled_from([0.0, 1e12]),
                            min_size=3, max_size=3), min_size=1, max_size=7)
_start = st.sampled_from([0.0, -1.0, 1e9, -2e9]) | st.floats(-1e3, 1e3)
test_fuzz_waypoint_arrays, test_fuzz_waypoint_arrays_slow = _pair(prop_waypoint_arrays, 300, _gaps,
                                                                  _coords, _start)
_only = st.lists(st.one_of(st.text(max_size=12), st.sampled_from(
    ["12", "fig12", "table4", "19,20", ",", "", " FIG 15 ", "fig7,table4", "0", "-1", "1e3"])),
    max_size=4)
test_fuzz_reproduce_only, test_fuzz_reproduce_only_slow = _pair(prop_reproduce_only, 200, _only)
test_fuzz_uncertainty_files, test_fuzz_uncertainty_files_slow = _pair(
    prop_uncertainty_file, 300, uncertainty_tables(), st.data())
test_fuzz_montecarlo_argv, test_fuzz_montecarlo_argv_slow = _pair(prop_montecarlo_cli, 200, mc_argvs)
test_fuzz_wind_files, test_fuzz_wind_files_slow = _pair(prop_wind_file, 200, wind_tables(), st.data())
test_fuzz_load_profiles, test_fuzz_load_profiles_slow = _pair(prop_load_profile, 200,
                                                              load_profile_texts(), st.data())
test_fuzz_objective_files, test_fuzz_objective_files_slow = _pair(prop_objective_file, 150,
                                                                  objective_tables(), st.data())
test_fuzz_tune_argv, test_fuzz_tune_argv_slow = _pair(prop_tune_cli, 150, tune_argvs)
test_fuzz_compare_argv, test_fuzz_compare_argv_slow = _pair(prop_compare_cli, 40, compare_argvs,
                                                            deadline=None)
test_fuzz_validate_argv, test_fuzz_validate_argv_slow = _pair(prop_validate_cli, 40, validate_argvs,
                                                              deadline=None)
# weight 20: each drawable example renders and checks a figure of 8 panels (a few seconds)
test_fuzz_plot_argv, test_fuzz_plot_argv_slow = _pair(prop_plot_cli, 20, plot_argvs, deadline=None)
test_fuzz_velocity, test_fuzz_velocity_slow = _pair(prop_velocity, 300, velocity_texts)
test_fuzz_trim_argv, test_fuzz_trim_argv_slow = _pair(prop_trim_cli, 100, trim_argvs)
test_fuzz_env_options, test_fuzz_env_options_slow = _pair(prop_env_options, 100, env_options())
# no deadline: a valid command line compiles the plant's Jacobian once per process (4-5 s on
# 2 cores), which is not a hang; a refused one still answers at once
test_fuzz_linearize_argv, test_fuzz_linearize_argv_slow = _pair(prop_linearize_cli, 50, trim_argvs,
                                                                deadline=None)
