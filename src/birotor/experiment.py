"""Resolve a run's configuration, run it, and write its output folder.

A run is specified by a nested mapping with the sections ``vehicle``, ``controller``,
``trajectory``, ``sim`` and ``initial`` (the same layout as a ``--config`` TOML file and as
``--set section.key=value`` overrides).  :func:`resolve` checks every key strictly and returns a
:class:`RunSpec`; :func:`run` simulates it; :func:`write_outputs` writes ``timeseries.parquet``,
``metrics.json`` and ``run.json`` (resolved config, seed, versions, status, timing).
"""

from __future__ import annotations

import dataclasses
import json
import math
import platform
import shutil
import sys
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np

from birotor.actuators import ActuatorModel, actuator_model, with_actuators
from birotor.catalog import CONFIG_SECTIONS, TIMESERIES_FORMATS
from birotor.config import (
    ConfigError,
    build,
    check_float,
    check_path,
    file_label,
    load_json,
    load_toml,
    shorten,
    suggest,
)
from birotor.controllers import AbstractController, gains_to_dict, make_controller
from birotor.conventions import ACTUATOR_NAMES, INPUT_NAMES, STATE_NAMES
from birotor.files import atomic_path, atomic_write_text
from birotor.metrics import response_metrics
from birotor.noise import check_seed
from birotor.plants import AbstractPlant, PaperPlant, make_plant
from birotor.recorder import csv_columns, csv_table, layout_for
from birotor.references import Waypoints, check_reference_span, make_reference, reference_to_dict
from birotor.sensors import IDEAL as IDEAL_SENSORS
from birotor.sensors import SensorModel, sensors_from_mapping
from birotor.sim import Result, SimConfig, check_initial_state, check_resources, simulate
from birotor.vehicle import (
    Vehicle,
    override_vehicle,
    vehicle_from_mapping,
    vehicle_mapping,
    vehicle_to_dict,
)
from birotor.wind import STILL, WindModel, wind_from_mapping

SECTIONS = CONFIG_SECTIONS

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
    plant: AbstractPlant | None = None  # default: the paper's model of ``vehicle``
    sensors: SensorModel = IDEAL_SENSORS  # what the controller measures
    wind: WindModel = STILL  # the air and external loads
    start: str = "rest-level"  # how x0 was made: [initial] start (initial_state)

    @property
    def the_plant(self) -> AbstractPlant:
        return self.plant if self.plant is not None else PaperPlant(self.vehicle)

    def to_dict(self) -> dict[str, Any]:
        """The resolved configuration (every default filled in), JSON-friendly."""
        sim = dataclasses.asdict(self.sim)
        return {
            "vehicle": {**vehicle_to_dict(self.vehicle), "file": self.vehicle_file},
            "plant": {"name": self.the_plant.name, **self.the_plant.options()},
            "actuators": dataclasses.asdict(actuator_model(self.the_plant)),
            "sensors": self.sensors.to_dict(),
            "wind": self.wind.to_dict(),
            "controller": {"name": self.controller_name, **gains_to_dict(self.controller.gains)},
            "trajectory": reference_to_dict(self.trajectory),
            "sim": sim,
            "initial": {**dict(zip(STATE_NAMES, self.x0, strict=True)), "start": self.start},
            "seed": self.seed,
        }


def merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """Merge nested section dicts (``override`` wins); top-level scalars (``seed``) are replaced."""
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    for sec, vals in override.items():
        if isinstance(vals, dict) and isinstance(out.get(sec, {}), dict):
            out.setdefault(sec, {}).update(vals)
        else:
            out[sec] = vals
    return out


#: Keys of a section that name a file (resolved relative to the config file that holds them).
_FILE_KEYS = (("vehicle", "file"), ("trajectory", "file"), ("wind", "load_file"))


def _name_flag(out: dict, notes: list[str], section: str, key: str, value: str, what: str) -> None:
    """``--controller``/``--trajectory``: set the section's name; a table written for another
    name is replaced (with a note), since its keys would not fit."""
    table = out.get(section, {})
    old = table.get(key)
    if old is not None and old != value and len(table) > 1:
        notes.append(f"--{section} {value} replaces [{section}] of the config file (its {what} "
                     f"are for {old!r} and are not used)")
        table = {}
    out[section] = {**table, key: value}


def flag_sections(args: Any, sections: dict) -> tuple[dict, list[str]]:
    """Apply a command line's explicit flags over its config file's sections; returns them and
    any notes.  ``args`` (the parsed flags of ``simulate``, ``montecarlo`` or ``tune``) has the
    attributes ``vehicle``, ``controller``, ``plant``, ``waypoints``, ``trajectory``,
    ``duration``, ``dt``, ``substeps``, ``log_every`` and ``seed`` (``None``: not given)."""
    notes: list[str] = []
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in sections.items()}
    if args.vehicle is not None:
        check_path(args.vehicle, "--vehicle")
        if out.get("vehicle"):
            notes.append("--vehicle replaces the config file's [vehicle] table")
        out["vehicle"] = {"file": args.vehicle}
    if args.controller is not None:
        _name_flag(out, notes, "controller", "name", args.controller, "gains")
    if args.plant is not None:
        _name_flag(out, notes, "plant", "name", args.plant, "options")
    if args.waypoints is not None:
        check_path(args.waypoints, "--waypoints")
        if args.trajectory not in (None, "waypoints"):
            raise ConfigError(f"--waypoints conflicts with --trajectory {args.trajectory}")
        if out.get("trajectory"):
            notes.append("--waypoints replaces the config file's [trajectory] table")
        out["trajectory"] = {"kind": "waypoints", "file": args.waypoints}
    elif args.trajectory is not None:
        _name_flag(out, notes, "trajectory", "kind", args.trajectory, "parameters")
    cli_sim = {k: v for k, v in (("duration", args.duration), ("dt", args.dt),
                                 ("substeps", args.substeps), ("log_every", args.log_every))
               if v is not None}
    out = merge(out, {"sim": cli_sim} if cli_sim else {})
    if args.seed is not None:
        out["seed"] = args.seed
    return out, notes


def load_config_file(path: str | Path) -> dict[str, Any]:
    """Read a run config: a TOML file, or a JSON file such as a run's own ``run.json``.

    Only the tables of :data:`SECTIONS` and the top-level integer ``seed`` are allowed.  A
    ``run.json`` is recognised by its ``config`` block, which is taken as the config (so any run
    can be repeated from its own record).  Relative file paths inside the file (``vehicle.file``,
    ``trajectory.file``, ``wind.load_file``) are relative to the folder of the config file.
    """
    p = check_path(path, "--config")
    if p.suffix.lower() == ".json":
        data = load_json(p)
        if isinstance(data, dict) and "config" in data and "versions" in data:
            data = data["config"]  # a run.json: its resolved config
        where = file_label(p)
    else:
        data = load_toml(p)
        where = file_label(p)
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: must hold tables {', '.join(SECTIONS)}, got {shorten(data)}")
    for k, v in data.items():
        if k == "seed":
            continue
        if k not in SECTIONS:
            raise ConfigError(f"{where}: unknown section {shorten(k)}{suggest(k, SECTIONS)}; "
                              f"valid: {', '.join(SECTIONS)}, seed")
        if not isinstance(v, dict):
            raise ConfigError(f"{where}: '{k}' must be a table, got {shorten(v)}")
    for sec, key in _FILE_KEYS:
        f = data.get(sec, {}).get(key)
        if isinstance(f, str) and f and "\x00" not in f and not Path(f).is_absolute():
            data[sec][key] = str(p.parent / f)
    return data


def _name(section: dict[str, Any], key: str, default: str, where: str) -> str:
    value = section.pop(key, default)
    if not isinstance(value, str):
        raise ConfigError(f"{where}: '{key}' must be a string, got {shorten(value)}")
    return value


def resolve(
    sections: dict[str, Any], controller: str | None = None, trajectory: str | None = None,
    vehicle_file: str | None = None, seed: int | None = None, source: str = "config",
    plant: str | None = None,
) -> RunSpec:
    """Resolve a run from its sections; every key is checked strictly, before anything runs.

    ``controller``, ``trajectory``, ``vehicle_file``, ``seed`` and ``plant``, when given, beat
    the sections' ``controller.name``, ``trajectory.kind``, ``vehicle.file``, ``seed`` and
    ``plant.name``; without either, the defaults are CBFL on the paraboloid of eq. (91), the
    Table 1 vehicle flown by the paper's model (plant ``paper``), seed 0.  The ``[plant]`` table
    holds ``name`` and the plant's options (``tilt_rate_torque`` for ``rigid``).
    """
    if not isinstance(sections, dict):
        raise ConfigError(f"{source}: a run config must be a table, got {shorten(sections)}")
    for k, v in sections.items():
        if k == "seed":
            continue
        if k not in SECTIONS:
            raise ConfigError(f"{source}: unknown section {shorten(k)}{suggest(k, SECTIONS)}")
        if not isinstance(v, dict):
            raise ConfigError(f"{source}: '{k}' must be a table, got {shorten(v)}")
    seed_v = check_seed(sections.get("seed", 0) if seed is None else seed, f"{source}: 'seed'")
    vsec = dict(sections.get("vehicle", {}))
    vfile = vsec.pop("file", None)
    if vehicle_file is not None:
        vfile, vsec = vehicle_file, {}
    if vfile is not None:
        check_path(vfile, f"{source} [vehicle] file")
    base, base_name = vehicle_mapping(vfile)
    if vsec:
        vehicle = vehicle_from_mapping(override_vehicle(base, vsec), f"{source} [vehicle]")
    else:
        vehicle = vehicle_from_mapping(base, base_name)
    sim = build(SimConfig, sections.get("sim", {}), f"{source} [sim]")
    psec = dict(sections.get("plant", {}))
    pname = plant if plant is not None else _name(psec, "name", "paper", f"{source} [plant]")
    psec.pop("name", None)
    if pname == "mujoco":
        psec.pop("mujoco", None)  # the MuJoCo version a run.json records (not an option)
    the_plant = make_plant(pname, vehicle, psec, f"{source} [plant]")
    model = build(ActuatorModel, sections.get("actuators", {}), f"{source} [actuators]")
    the_plant = with_actuators(the_plant, model)
    sensors = sensors_from_mapping(sections.get("sensors", {}), f"{source} [sensors]")
    wind = wind_from_mapping(sections.get("wind", {}), f"{source} [wind]")
    vlabel = vfile or (vehicle.name if vsec else base_name)  # the overrides make it another vehicle
    the_plant.check(sim.dt, sim.substeps, f"{source} [vehicle] {vlabel}")
    wind.check_acts(vehicle, f"{source} [wind]")
    tsec = dict(sections.get("trajectory", {}))
    kind = trajectory if trajectory is not None else _name(tsec, "kind", "paraboloid",
                                                         f"{source} [trajectory]")
    tsec.pop("kind", None)
    ref = make_reference(kind, tsec, f"{source} [trajectory]")
    check_reference_span(ref, sim, f"{source} [trajectory]")
    csec = dict(sections.get("controller", {}))
    name = controller if controller is not None else _name(csec, "name", "cbfl",
                                                           f"{source} [controller]")
    csec.pop("name", None)
    ctrl = make_controller(name, vehicle, csec, sim.dt, f"{source} [controller]")
    x0, start = initial_state(sections.get("initial", {}), the_plant, f"{source} [initial]")
    check_initial_state(np.array(x0), sim, f"{source} [initial]")
    check_resources(ctrl, sim, 1, f"{source} [sim]")
    return RunSpec(vehicle, None if vfile is None else str(Path(vfile).resolve()), name, ctrl, ref,
                   sim, tuple(x0), seed_v, the_plant, sensors, wind, start)


#: How a run starts (``[initial] start``): the paper's level start at rest, or the hover trim.
STARTS: tuple[str, ...] = ("rest-level", "trim")
#: Largest difference accepted between a state given beside ``start = "trim"`` and the trim's.
TRIM_AGREEMENT = 1e-9
_POSITION = ("x", "y", "z")


def initial_state(table: Any, plant: AbstractPlant, where: str) -> tuple[list[float], str]:
    """The initial state of a run from its ``[initial]`` table, and the start it resolved to.

    ``start = "rest-level"`` (the default): the paper's start, at rest and level; every state
    not given is 0 and the states given (by name, :data:`~birotor.conventions.STATE_NAMES`) are
    taken as they are.

    ``start = "trim"``: the hover trim of the plant's vehicle on the run's plant
    (:func:`birotor.trim.trim`, velocity 0, yaw 0): its attitude ``(phi, theta)``, at rest, at
    the position ``x, y, z`` given in the table (default 0).  The position is the only thing the
    table sets: any other state given beside it must equal the trim's to
    :data:`TRIM_AGREEMENT` (as the full state a ``run.json`` records does when it is repeated),
    and is refused otherwise, since the trim's attitude, velocities and rates are the point of
    the start.  A plant that cannot hover (:class:`~birotor.trim.TrimError`) is refused in one
    line.
    """
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: must be a table of state = value, got {shorten(table)}")
    init = dict(table)
    start = init.pop("start", "rest-level")
    if not isinstance(start, str) or start not in STARTS:
        raise ConfigError(f"{where}: 'start' must be one of {', '.join(repr(s) for s in STARTS)}, got "
                          f"{shorten(start)}{suggest(start, STARTS)}")
    given: dict[str, float] = {}
    for k, val in init.items():
        if k not in STATE_NAMES:
            raise ConfigError(f"{where}: unknown state {shorten(k)}{suggest(k, [*STATE_NAMES, 'start'])}")
        given[k] = check_float(k, val, where)
    x0 = [given.get(k, 0.0) for k in STATE_NAMES]
    if start == "rest-level":
        return x0, start
    from birotor.trim import trim

    pos = tuple(given.get(k, 0.0) for k in _POSITION)
    try:
        t = trim(plant, velocity=(0.0, 0.0, 0.0), position=pos)
    except ConfigError as exc:
        raise ConfigError(f"{where}: start = 'trim': {exc}") from None
    for k, val in given.items():
        want = t.state[STATE_NAMES.index(k)]
        if k not in _POSITION and not abs(val - want) <= TRIM_AGREEMENT:
            raise ConfigError(f"{where}: '{k}' = {val!r} beside start = 'trim', whose {k} is {want!r}: "
                              "with start = 'trim' give only the position x, y, z (the attitude, "
                              "velocities and rates are the trim's)")
    return list(t.state), start


def run(spec: RunSpec) -> tuple[Result, dict[str, float]]:
    """Simulate a resolved run; returns the result and timing (seconds)."""
    t0 = time.perf_counter()
    res = simulate(spec.controller, spec.trajectory, spec.sim, spec.the_plant, np.array(spec.x0),
                   spec.sensors, spec.seed, spec.wind)
    return res, {"simulate_s": time.perf_counter() - t0}


def versions() -> dict[str, str]:
    """Versions of Python and the packages that determine the results."""
    out = {"python": platform.python_version()}
    for pkg in ("birotor", "jax", "jaxlib", "numpy", "mujoco"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "not installed"
    out["platform"] = platform.platform()
    return out


def timeseries_columns(spec: RunSpec) -> list[str]:
    """Columns of the time series for this run's controller (:mod:`birotor.recorder`)."""
    return csv_columns(layout_for(spec.controller))


def timeseries_table(spec: RunSpec, res: Result) -> np.ndarray:
    """The valid rows of a single run as a 2-D array in the order of :func:`timeseries_columns`."""
    return csv_table(layout_for(spec.controller), res)


def status_dict(res: Result) -> dict[str, Any]:
    """How a single run ended: status, its reason (quantity, value, limit), time, last state."""
    st = res.status_enum()
    return {
        "status": str(st), "reason": res.reason(), "failed": st.failed,
        "end_time": float(res.end_time), "saturated_steps": int(res.saturated_steps),
        "clipped_steps": dict(zip(ACTUATOR_NAMES, (int(v) for v in res.clipped_steps), strict=True)),
        "unallocated": {u: {"rms": float(r), "max": float(x)} for u, r, x in
                        zip(INPUT_NAMES, res.unallocated_rms, res.unallocated_max, strict=True)},
        "final_state": dict(zip(STATE_NAMES, (float(v) for v in res.final_state), strict=True)),
    }


def prepare_out(out: str | Path) -> Path:
    """Create the output folder and check that it is writable (before any simulation runs):
    :func:`birotor.outdir.prepare` (a dangling link, a file in the way or an unwritable folder
    is refused in one line)."""
    from birotor import outdir

    return outdir.prepare(out)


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


#: Formats of the time series (``simulate --format``): the file name of each.
TIMESERIES_FILES: dict[str, str] = {f: f"timeseries.{f}" for f in TIMESERIES_FORMATS}


def write_outputs(
    out: str | Path, spec: RunSpec, res: Result, timing: dict[str, float],
    argv: list[str] | None = None, fmt: str = "parquet",
) -> Path:
    """Write the time series (when ``sim.series = "full"``; ``fmt``: ``"parquet"``,
    ``timeseries.parquet``, or ``"csv"``, ``timeseries.csv``), ``metrics.json`` and ``run.json``
    into ``out``."""
    if fmt not in TIMESERIES_FILES:
        raise ConfigError(f"--format: {fmt!r} is not a time-series format; choose from "
                          f"{', '.join(TIMESERIES_FILES)}")
    d = prepare_out(out)
    try:
        return _write(d, spec, res, timing, argv, fmt)
    except OSError as exc:
        raise ConfigError(f"--out: cannot write to {d}: {exc.strerror or exc}") from None


def write_timeseries(path: Path, names: list[str], table: np.ndarray, fmt: str) -> None:
    """``table`` (rows x ``names``, float64) to ``path`` atomically (a temporary name, then a
    rename): Parquet (float64 columns, byte-stream split, zstd) or CSV (Arrow's writer prints the
    shortest text that reads back as the same float64, three times as fast as ``np.savetxt``)."""
    import pyarrow as pa

    cols = pa.table({n: pa.array(np.ascontiguousarray(table[:, j], dtype=np.float64))
                     for j, n in enumerate(names)})
    with atomic_path(path) as tmp:
        if fmt == "parquet":
            import pyarrow.parquet as pq

            # byte-stream split: zstd then finds the slowly changing high bytes (a third smaller)
            pq.write_table(cols, tmp, compression="zstd", use_dictionary=False, use_byte_stream_split=True)
        else:
            import pyarrow.csv as pcsv

            pcsv.write_csv(cols, tmp, pcsv.WriteOptions(quoting_style="none", quoting_header="none"))


def _write(d: Path, spec: RunSpec, res: Result, timing: dict[str, float],
           argv: list[str] | None, fmt: str = "parquet") -> Path:
    t0 = time.perf_counter()
    for f in TIMESERIES_FILES.values():  # none of an earlier run in the folder
        (d / f).unlink(missing_ok=True)
    response: dict[str, Any] = {}
    if spec.sim.series == "full":
        series = TIMESERIES_FILES[fmt]
        names, table = timeseries_columns(spec), timeseries_table(spec, res)
        write_timeseries(d / series, names, table, fmt)
        col = {n: j for j, n in enumerate(names)}
        e = np.stack([table[:, col[q]] - table[:, col[f"{q}_ref"]] for q in ("x", "y", "z")], axis=1)
        response = response_metrics(table[:, col["t"]], e)
    else:  # no full rows were logged: no time series (nor the response read from it)
        series = f"none: sim.series = {spec.sim.series!r} logs no full rows"
    status = status_dict(res)
    metrics = {k: float(v) for k, v in res.metrics.items()}
    steps = max(1, round(float(res.end_time) / spec.sim.dt))  # the steps flown
    metrics["saturated_fraction"] = status["saturated_steps"] / steps
    status["clipped_fraction"] = {k: v / steps for k, v in status["clipped_steps"].items()}
    metrics.update(response)
    atomic_write_text(d / "metrics.json", dump_json({**metrics, **status}))
    timing = {**timing, "write_s": time.perf_counter() - t0}
    run_info = {
        "config": spec.to_dict(), "seed": spec.seed, "versions": versions(), **status,
        "timing": timing, "argv": argv if argv is not None else sys.argv, "timeseries": series,
    }
    (d / "waypoints.csv").unlink(missing_ok=True)  # of an earlier run in the same folder
    if isinstance(spec.trajectory, Waypoints) and spec.trajectory.file:
        # the waypoints used, beside the run (the run.json config still names the original)
        with atomic_path(d / "waypoints.csv") as tmp:
            shutil.copyfile(spec.trajectory.file, tmp)
    atomic_write_text(d / "run.json", dump_json(run_info))
    return d
