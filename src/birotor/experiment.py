"""Resolve a run's configuration, run it, and write its output folder.

A run is specified by a nested mapping with the sections ``vehicle``, ``controller``,
``trajectory``, ``sim`` and ``initial`` (the same layout as a ``--config`` TOML file and as
``--set section.key=value`` overrides).  :func:`resolve` checks every key strictly and returns a
:class:`RunSpec`; :func:`run` simulates it; :func:`write_outputs` writes ``timeseries.csv``,
``metrics.json`` and ``run.json`` (resolved config, seed, versions, status, timing).
"""

from __future__ import annotations

import dataclasses
import json
import math
import platform
import sys
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np

from birotor.config import ConfigError, build, load_toml, suggest
from birotor.controllers import AbstractController, gains_to_dict, make_controller
from birotor.conventions import STATE_NAMES
from birotor.references import make_reference, reference_to_dict
from birotor.simulate import STATUS_REASONS, Result, SimConfig, simulate
from birotor.vehicle import Vehicle, load_vehicle, vehicle_from_mapping, vehicle_to_dict

SECTIONS = ("vehicle", "controller", "trajectory", "sim", "initial")

#: Columns of ``timeseries.csv`` before the controller's info columns.
BASE_COLUMNS: tuple[str, ...] = (
    "t", *STATE_NAMES, "x_ref", "y_ref", "z_ref", "psi_ref",
    "u1", "u2", "u3", "u4", "omega1", "omega2", "tilt1", "tilt2",
)


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """A fully resolved run."""

    vehicle: Vehicle
    vehicle_file: str | None
    controller_name: str
    controller: AbstractController
    trajectory: Any
    sim: SimConfig
    x0: tuple[float, ...]
    seed: int = 0

    def to_dict(self) -> dict[str, Any]:
        """The resolved configuration (every default filled in), JSON-friendly."""
        sim = dataclasses.asdict(self.sim)
        return {
            "vehicle": {**vehicle_to_dict(self.vehicle), "file": self.vehicle_file},
            "controller": {"name": self.controller_name, **gains_to_dict(self.controller.gains)},
            "trajectory": reference_to_dict(self.trajectory),
            "sim": sim,
            "initial": dict(zip(STATE_NAMES, self.x0, strict=True)),
            "seed": self.seed,
        }


def merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """Merge nested section dicts (``override`` wins)."""
    out = {k: dict(v) for k, v in base.items()}
    for sec, vals in override.items():
        out.setdefault(sec, {}).update(vals)
    return out


def load_config_file(path: str | Path) -> dict[str, Any]:
    """Read a run config TOML: only the sections of :data:`SECTIONS` are allowed."""
    data = load_toml(path)
    for k, v in data.items():
        if k not in SECTIONS:
            raise ConfigError(f"{path}: unknown section '{k}'{suggest(k, SECTIONS)}")
        if not isinstance(v, dict):
            raise ConfigError(f"{path}: '{k}' must be a table, got {v!r}")
    return data


def resolve(
    sections: dict[str, Any], controller: str = "cbfl", trajectory: str = "paraboloid",
    vehicle_file: str | None = None, seed: int = 0, source: str = "config",
) -> RunSpec:
    """Resolve a run from its sections; every key is checked strictly."""
    for k in sections:
        if k not in SECTIONS:
            raise ConfigError(f"{source}: unknown section '{k}'{suggest(k, SECTIONS)}")
    base = load_vehicle(vehicle_file)
    vsec = sections.get("vehicle", {})
    if vsec:
        merged = {**vehicle_to_dict(base), **vsec}
        merged = {k: (math.inf if v == "inf" else v) for k, v in merged.items()}
        vehicle = vehicle_from_mapping(merged, f"{source} [vehicle]")
    else:
        vehicle = base
    sim = build(SimConfig, sections.get("sim", {}), f"{source} [sim]")
    tsec = dict(sections.get("trajectory", {}))
    kind = tsec.pop("kind", trajectory)
    if not isinstance(kind, str):
        raise ConfigError(f"{source} [trajectory]: 'kind' must be a string, got {kind!r}")
    ref = make_reference(kind, tsec, f"{source} [trajectory]")
    csec = dict(sections.get("controller", {}))
    name = csec.pop("name", controller)
    ctrl = make_controller(name, vehicle, csec, sim.dt, f"{source} [controller]")
    init = sections.get("initial", {})
    x0 = [0.0] * len(STATE_NAMES)
    for k, val in init.items():
        if k not in STATE_NAMES:
            raise ConfigError(f"{source} [initial]: unknown state '{k}'{suggest(k, STATE_NAMES)}")
        if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val):
            raise ConfigError(f"{source} [initial]: '{k}' must be a finite number, got {val!r}")
        x0[STATE_NAMES.index(k)] = float(val)
    return RunSpec(vehicle, vehicle_file, name, ctrl, ref, sim, tuple(x0), seed)


def run(spec: RunSpec) -> tuple[Result, dict[str, float]]:
    """Simulate a resolved run; returns the result and timing (seconds)."""
    t0 = time.perf_counter()
    res = simulate(spec.controller, spec.trajectory, spec.sim, spec.vehicle, np.array(spec.x0))
    return res, {"simulate_s": time.perf_counter() - t0}


def versions() -> dict[str, str]:
    """Versions of Python and the packages that determine the results."""
    out = {"python": platform.python_version()}
    for pkg in ("birotor", "jax", "jaxlib", "numpy"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "not installed"
    out["platform"] = platform.platform()
    return out


def timeseries_columns(spec: RunSpec) -> list[str]:
    """Header of ``timeseries.csv`` for this run's controller."""
    from birotor.controllers.base import logged_info_keys

    return [*BASE_COLUMNS, *logged_info_keys(spec.controller)]


def timeseries_table(spec: RunSpec, res: Result) -> np.ndarray:
    """The valid rows of a single run as a 2-D array in the order of :func:`timeseries_columns`."""
    cols = timeseries_columns(spec)
    info_cols = cols[len(BASE_COLUMNS):]
    m = res.valid
    parts = [res.t[m, None], res.state[m], res.ref[m], res.inputs[m], res.actuators[m]]
    parts += [res.info[k][m, None].astype(float) for k in info_cols]
    return np.concatenate(parts, axis=1)


def status_dict(res: Result) -> dict[str, Any]:
    st = res.status_enum()
    return {
        "status": st.name.lower(), "reason": STATUS_REASONS[st], "failed": st.failed,
        "end_time": float(res.end_time), "saturated_steps": int(res.saturated_steps),
    }


def prepare_out(out: str | Path) -> Path:
    """Create the output folder and check that it is writable (before any simulation runs)."""
    d = Path(out)
    try:
        d.mkdir(parents=True, exist_ok=True)
        probe = d / ".birotor-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f"--out: cannot write to {d}: {exc.strerror or exc}") from None
    return d


def _clean(o: Any) -> Any:
    """JSON-safe copy: infinite floats as ``"inf"``/``"-inf"``, NaN as ``null``."""
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None if math.isnan(o) else ("inf" if o > 0 else "-inf")
    return o


def dump_json(obj: Any) -> str:
    """Strict JSON (no ``Infinity``/``NaN`` tokens)."""
    return json.dumps(_clean(obj), indent=2, allow_nan=False, default=str) + "\n"


def write_outputs(
    out: str | Path, spec: RunSpec, res: Result, timing: dict[str, float],
    argv: list[str] | None = None,
) -> Path:
    """Write ``timeseries.csv``, ``metrics.json`` and ``run.json`` into ``out``."""
    d = prepare_out(out)
    try:
        return _write(d, spec, res, timing, argv)
    except OSError as exc:
        raise ConfigError(f"--out: cannot write to {d}: {exc.strerror or exc}") from None


def _write(d: Path, spec: RunSpec, res: Result, timing: dict[str, float],
           argv: list[str] | None) -> Path:
    t0 = time.perf_counter()
    table = timeseries_table(spec, res)
    # '%.17g' round-trips every float64 exactly
    np.savetxt(d / "timeseries.csv", table, fmt="%.17g", delimiter=",",
               header=",".join(timeseries_columns(spec)), comments="")
    status = status_dict(res)
    metrics = {k: float(v) for k, v in res.metrics.items()}
    (d / "metrics.json").write_text(dump_json({**metrics, **status}))
    timing = {**timing, "write_s": time.perf_counter() - t0}
    run_info = {
        "config": spec.to_dict(), "seed": spec.seed, "versions": versions(), **status,
        "timing": timing, "argv": argv if argv is not None else sys.argv,
    }
    (d / "run.json").write_text(dump_json(run_info))
    return d
