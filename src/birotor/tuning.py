"""A tuning run (``birotor tune``): a controller's gains tuned by gradient descent through the
simulator (:mod:`birotor.tune`), into a folder: ``gains.toml`` (usable as ``--config``),
``history.csv``, a convergence figure, a before/after table and ``run.json``.

The flight is configured as for ``birotor simulate`` (``--config``, the flags, ``--set``); the
weights of the objective come from ``--objective FILE.toml``, a batch of drawn vehicles (robust
tuning) from ``--uncertainty FILE.toml``.  Everything is checked before anything is compiled.

The flags (:func:`add_arguments`) are the tuning's options, read in one place for both of the
tuning's callers: the ``tune`` command (:mod:`birotor.cli.tune`) and ``birotor reproduce
--retune`` (:mod:`birotor.report.tuned`), which runs the command lines recorded with the shipped
gains again (:func:`parse_command`).  Both run :func:`run`.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from birotor.config import ConfigError
from birotor.progress import Progress

#: Most iterations accepted (at about 2 s each on this kind of machine, 5.5 hours).
MAX_ITERATIONS = 10_000
#: Most vehicles in a robust-tuning batch.
MAX_BATCH = 256
#: What a tuning writes into its folder (removed when a tuning starts: an interrupted one leaves
#: no earlier result that looks like its own; ``status.json`` says "incomplete" until the end).
TUNE_OUTPUTS = ("gains.toml", "history.csv", "comparison.csv", "comparison.md", "convergence.png",
                "run.json")
#: Plants whose flight JAX can differentiate.
DIFFERENTIABLE_PLANTS = ("paper", "rigid")
#: Longest part of a refused recorded command line's error that is repeated.
MAX_MESSAGE = 200


def add_arguments(s: argparse.ArgumentParser) -> None:
    """The flags of a tuning, on the parser ``s``."""
    from birotor.argtypes import number, seed
    from birotor.catalog import CONTROLLER_NAMES as CONTROLLERS
    from birotor.catalog import TRAJECTORY_NAMES

    s.add_argument("--controller", help=f"one of {', '.join(sorted(CONTROLLERS))} (default cbfl)")
    s.add_argument("--trajectory", help=f"one of {', '.join(TRAJECTORY_NAMES)} (default paraboloid)")
    s.add_argument("--waypoints", metavar="FILE.csv", help="t,x,y,z[,psi] CSV (trajectory waypoints)")
    s.add_argument("--vehicle", metavar="FILE.toml", help="vehicle file (default: the paper's Table 1)")
    s.add_argument("--config", metavar="FILE", help="run config (TOML or run.json), as for simulate; "
                   "its [controller] gains are the starting point")
    s.add_argument("--start", metavar="FILE.toml", help="the starting gains: the [controller] table of a "
                   "gains file (a tuning's gains.toml, birotor/data/tuned/...), in place of the config's")
    s.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a config value, e.g. controller.kp=[2,2,2] or sim.duration=20")
    s.add_argument("--duration", type=number("--duration"), help="simulated time of a flight, s (50)")
    s.add_argument("--dt", type=number("--dt"), help="control period, s (0.001)")
    s.add_argument("--objective", metavar="FILE.toml", help="weights of the objective (keys error, "
                   "effort, unallocated, singular, thrust_margin, incomplete; default docs/tuning.md)")
    s.add_argument("--uncertainty", metavar="FILE.toml", help="distributions of vehicle parameters: "
                   "tune on the mean cost of --batch drawn vehicles (robust tuning)")
    s.add_argument("--batch", type=number("--batch", True, 1, MAX_BATCH + 1),
                   help=f"vehicles drawn from --uncertainty (default 8; at most {MAX_BATCH})")
    s.add_argument("--iterations", type=number("--iterations", True, 1, MAX_ITERATIONS + 1), default=200,
                   help=f"gradient steps (200; at most {MAX_ITERATIONS})")
    s.add_argument("--learning-rate", type=number("--learning-rate"), default=0.05,
                   help="Adam's step on the log-gains (0.05: about 5 %% a step)")
    s.add_argument("--clip", type=number("--clip"), default=1.0,
                   help="largest global norm of a gradient (1.0)")
    s.add_argument("--horizons", metavar="S,S,...", help="flight lengths of the stages, s, increasing, "
                   "the last the full duration (default: a fifth, half, all of it)")
    s.add_argument("--seed", type=seed(),
                   help="seed of the vehicle draws and of the sensor noise and turbulence (0)")
    s.add_argument("--method", choices=("gradient", "cmaes"), default="gradient",
                   help="gradient: Adam through the flight (default); cmaes: CMA-ES over fresh draws "
                   "of --uncertainty each generation, population x draws flights a batch (robust "
                   "tuning, any plant; docs/tuning.md)")
    s.add_argument("--population", type=number("--population", True, 2, 1025),
                   help="cmaes: candidates a generation (16)")
    s.add_argument("--draws", type=number("--draws", True, 1, 4097),
                   help="cmaes: draws a generation's candidates share (16)")
    s.add_argument("--generations", type=number("--generations", True, 1, 100_001),
                   help="cmaes: generations (40)")
    s.add_argument("--sigma", type=number("--sigma"), help="cmaes: first step on the log-gains (0.3)")
    s.add_argument("--heldout", type=number("--heldout", True, 1, 100_001),
                   help="cmaes: held-out draws that judge the result (default population x draws)")
    s.add_argument("--resume", action="store_true",
                   help="cmaes: go on from the last generation written to --out (an interrupted tuning)")
    s.add_argument("--out", metavar="DIR", required=True, help="output folder")
    s.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    s.add_argument("--dry-run", action="store_true",
                   help="check everything, print the resolved tuning (JSON) and exit; flies nothing")


class _CommandParser(argparse.ArgumentParser):
    """The parser of a recorded command line: an error is a one-line ConfigError, not an exit."""

    def __init__(self, source: str) -> None:
        super().__init__(prog="birotor tune", add_help=False)
        self.source = source

    def error(self, message: str) -> NoReturn:
        msg = " ".join(message.split())
        raise ConfigError(f"{self.source} is not a valid birotor tune command: {msg[:MAX_MESSAGE]}")


def parse_command(argv: list[str], source: str) -> argparse.Namespace:
    """The options of the tuning ``birotor tune ARGV`` (``argv`` without ``birotor tune``); a
    bad command line is a one-line :class:`~birotor.config.ConfigError` naming ``source``."""
    parser = _CommandParser(source)
    add_arguments(parser)
    return parser.parse_args(argv)


def parse_horizons(text: str | None, duration: float, dt: float | None = None
                   ) -> tuple[tuple[float, float], ...]:
    """The schedule ``((horizon, fraction), ...)`` of ``--horizons`` (default
    :func:`birotor.tune.default_horizons`)."""
    from birotor.config import parse_number, shorten
    from birotor.tune import default_horizons, schedule_fractions

    if text is None:
        return default_horizons(duration, dt)
    parts = text.split(",")
    if len(text) > 200 or len(parts) > 10:
        raise ConfigError(f"--horizons: at most 10 comma-separated lengths, got {shorten(text)}")
    try:
        hs = [parse_number(p.strip()) for p in parts]
    except ValueError:
        raise ConfigError(f"--horizons must be comma-separated numbers of seconds, got "
                          f"{shorten(text)}") from None
    for h in hs:
        if not (math.isfinite(h) and 0 < h <= duration * (1 + 1e-12)):
            raise ConfigError(f"--horizons: each length must be in (0, {duration:g}] s (the duration), "
                              f"got {h!r}")
    if any(b <= a for a, b in zip(hs, hs[1:], strict=False)):
        raise ConfigError(f"--horizons must increase, got {shorten(text)}")
    if not math.isclose(hs[-1], duration):
        raise ConfigError(f"--horizons: the last stage flies the whole flight, {duration:g} s "
                          f"(sim.duration), got {hs[-1]:g}")
    return tuple(zip(hs, schedule_fractions(len(hs)), strict=True))


def start_gains(path: Path) -> dict[str, Any]:
    """The ``[controller]`` table of the gains file ``path`` (``--start``): a TOML file holding
    that table alone; one line otherwise."""
    from birotor.config import file_label, load_toml, shorten

    data = load_toml(path)
    other = sorted(k for k in data if k != "controller")
    if not isinstance(data.get("controller"), dict) or other:
        raise ConfigError(f"--start: {file_label(path)} must hold a [controller] table alone (a gains "
                          f"file), got {shorten(sorted(data))}")
    return dict(data["controller"])


def _setup(args: argparse.Namespace) -> dict[str, Any]:
    """Everything checked and resolved, nothing compiled."""
    from birotor.config import check_path, parse_set
    from birotor.experiment import flag_sections, load_config_file, merge, resolve
    from birotor.tune import GainSpace, Objective, check_tune_memory, load_objective, stage_config

    for name in ("plant", "substeps", "log_every"):  # flag_sections reads them
        setattr(args, name, None)
    sections: dict = load_config_file(check_path(args.config, "--config")) if args.config is not None else {}
    start = getattr(args, "start", None)
    if start is not None:
        sections = {**sections, "controller": start_gains(check_path(start, "--start"))}
    sections, notes = flag_sections(args, sections)
    sections = merge(sections, parse_set(args.set))
    source = " + ".join(([str(args.config)] if args.config is not None else [])
                        + ([str(start)] if start is not None else []) + ["flags"]
                        + (["--set"] if args.set else []))
    spec = resolve(sections, source=source)
    cma_flags = ("population", "draws", "generations", "sigma", "heldout")
    cma_only = [f"--{n}" for n in cma_flags if getattr(args, n, None) is not None]
    cma_only += ["--resume"] if getattr(args, "resume", False) else []
    if getattr(args, "method", "gradient") == "cmaes":
        if args.batch is not None:
            raise ConfigError("--batch is the gradient's batch; with --method cmaes give --draws (the "
                              "vehicles a generation shares)")
        return {"spec": spec, "notes": notes, "source": source,
                "trig_set": "trig" in sections.get("sim", {})}
    if cma_only:
        raise ConfigError(f"{', '.join(cma_only)}: only with --method cmaes")
    if spec.the_plant.name not in DIFFERENTIABLE_PLANTS:
        raise ConfigError(f"tune: plant {spec.the_plant.name!r} is not written in JAX, so a flight "
                          f"on it has no gradient; tune on {' or '.join(DIFFERENTIABLE_PLANTS)}")
    objective = load_objective(args.objective) if args.objective is not None else Objective()
    space = GainSpace(spec.controller)  # refuses a controller it cannot keep stable
    schedule = parse_horizons(args.horizons, spec.sim.duration, spec.sim.dt)
    for h, _ in schedule:  # each stage is a flight: a whole number of control periods
        stage_config(spec.sim, h)
    if args.batch is not None and args.uncertainty is None:
        raise ConfigError("--batch needs --uncertainty (the vehicles of the batch are drawn from it)")
    vehicles, drawn = [spec.vehicle], []
    if args.uncertainty is not None:
        from birotor.actuators import actuator_model
        from birotor.montecarlo import load_uncertainty

        unc = load_uncertainty(check_path(args.uncertainty, "--uncertainty"), spec.vehicle,
                               actuator_model(spec.the_plant))
        if unc.draws_actuators:
            raise ConfigError(f"{unc.source}: tune draws vehicle parameters only, not actuator ones "
                              f"({', '.join(unc.names)})")
        n = 8 if args.batch is None else args.batch
        vehicles = []
        for i in range(20 * n):
            vals = unc.draw(spec.seed, i)
            v, _ = unc.vehicle(spec.vehicle, vals)
            if v is not None:
                vehicles.append(v)
                drawn.append({"draw": i, **vals})
            if len(vehicles) == n:
                break
        if len(vehicles) < n:
            raise ConfigError(f"{unc.source}: only {len(vehicles)} of {20 * n} draws are valid "
                              f"vehicles; --batch {n} needs {n}")
    check_tune_memory(stage_config(spec.sim, spec.sim.duration), len(vehicles))
    return {"spec": spec, "objective": objective, "space": space, "schedule": schedule,
            "vehicles": vehicles, "drawn": drawn, "notes": notes,
            "uncertainty": args.uncertainty}


def command_line(argv: list[str]) -> str:
    """``birotor`` and ``argv`` as one shell line (``shlex.join``; control characters escaped,
    so the line stays one comment line)."""
    import shlex

    line = shlex.join(["birotor", *argv])
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in line)


def _to_toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(_to_toml(v) for v in value) + "]"
    if isinstance(value, int):
        return str(value)
    v = float(value)
    return ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)


def gains_toml(name: str, gains: dict[str, Any], header: list[str]) -> str:
    """A ``[controller]`` table (a config file for ``--config``) with comment lines above it."""
    lines = [f"# {h}" for h in header] + ["", "[controller]", f"name = {_to_toml(name)}"]
    lines += [f"{k} = {_to_toml(v)}" for k, v in gains.items()]
    return "\n".join(lines) + "\n"


def _show(bar: Progress) -> Callable[[dict[str, Any]], None]:
    """The tuning's progress callback on ``bar``: iteration, stage horizon, cost, best cost of the
    stage, gradient norm."""

    def show(row: dict[str, Any]) -> None:
        bar.update(row["iteration"] + 1, f"horizon {row['horizon']:g} s, cost {row['cost']:.5g} "
                   f"(best {row['best']:.5g}), |grad| {row['grad_norm']:.3g}", row["total"])
    return show


def _evaluate(spec: Any, controller: Any) -> dict[str, Any]:
    """The full flight of ``controller`` on the nominal vehicle, as ``birotor simulate`` flies it."""
    import numpy as np

    from birotor.sim import simulate

    res = simulate(controller, spec.trajectory, spec.sim, spec.the_plant, np.asarray(spec.x0),
                   spec.sensors, spec.seed, spec.wind)
    m = res.metrics
    return {"status": str(res.status_enum()), "end_time": float(res.end_time),
            "int_e_sq": float(m["int_e_sq"]), "int_u1_sq": float(m["int_u1_sq"]),
            "int_u2_sq": float(m["int_u2_sq"]), "rms_position_error": float(m["rms_position_error"]),
            "final_position_error": float(m["final_position_error"]),
            "max_position_error": float(m["max_position_error"]), "reason": res.reason()}


def run(args: argparse.Namespace, argv: list[str]) -> int:
    """Run the tuning of ``args`` (:func:`add_arguments`) into ``args.out``; ``argv`` is its
    command line (``tune`` and the flags), recorded in ``run.json`` and ``gains.toml``.  Returns
    the exit code: 0, or 1 when the tuned gains do not complete the flight."""
    from birotor import outdir
    from birotor.tune import TUNE_MIN_THRUST

    if getattr(args, "method", "gradient") == "cmaes":
        raise ConfigError("tune --method cmaes runs through birotor.tuning_cma.run_cmaes")
    t_start = time.perf_counter()
    st = _setup(args)
    spec, objective, schedule = st["spec"], st["objective"], st["schedule"]
    settings = {"iterations": args.iterations, "learning_rate": args.learning_rate, "clip_norm": args.clip,
                "schedule": [{"horizon": h, "fraction": f} for h, f in schedule],
                "thrust_floor_while_tuning": TUNE_MIN_THRUST, "batch": len(st["vehicles"]),
                "uncertainty": st["uncertainty"], "drawn": st["drawn"]}
    record = tuning_record(argv, spec, objective, settings, st["space"].columns())
    if dry_run(args, st["notes"], record):
        return 0
    out = outdir.prepare(args.out)
    with outdir.locked(out, "tune"):  # a second writer into --out is refused from here on
        # an interrupted tuning must not leave an earlier one's gains looking like its own
        outdir.begin(out, "tune", TUNE_OUTPUTS)
        code = _tune_into(out, args, argv, st, spec, objective, record, t_start)
        outdir.finish(out, "tune")
    return code


def tuning_record(argv: list[str], spec: Any, objective: Any, settings: dict[str, Any],
                  columns: list[str]) -> dict[str, Any]:
    """What a tuning records (its ``--dry-run`` and ``run.json``): the command line, the resolved
    run, the seed, the objective's weights, the tuning's settings and the gains it tunes."""
    return {"command": ["birotor", *argv], "config": spec.to_dict(), "seed": spec.seed,
            "objective": {k: getattr(objective, k) for k in objective.__dataclass_fields__},
            "tuning": settings, "gains_tuned": columns}


def dry_run(args: argparse.Namespace, notes: list[str], record: dict[str, Any]) -> bool:
    """Print the notes, check ``--out``; with ``--dry-run`` print ``record`` and say so (True)."""
    from birotor.config import check_path
    from birotor.experiment import dump_json

    for n in notes:
        print(f"birotor: note: {n}", file=sys.stderr)
    check_path(args.out, "--out")
    if args.dry_run:
        print(dump_json(record), end="")
        return True
    return False


def _tune_into(out: Path, args: argparse.Namespace, argv: list[str], st: dict[str, Any], spec: Any,
               objective: Any, record: dict[str, Any], t_start: float) -> int:
    """Tune, then write the outputs into the locked folder ``out``."""
    import dataclasses

    import jax.numpy as jnp
    import numpy as np

    from birotor import outdir
    from birotor.cache import enable_compile_cache
    from birotor.controllers import gains_to_dict
    from birotor.conventions import state_from_array
    from birotor.experiment import dump_json, versions
    from birotor.files import atomic_write_text
    from birotor.noise import key_data
    from birotor.sim import float64, stack_vehicles
    from birotor.tune import tune

    schedule = st["schedule"]
    enable_compile_cache()
    batched = len(st["vehicles"]) > 1 or bool(st["drawn"])
    with float64():
        if batched:
            n = len(st["vehicles"])
            plant = spec.the_plant.replace_vehicle(stack_vehicles(st["vehicles"]))
            x0 = state_from_array(jnp.tile(jnp.asarray(spec.x0, dtype=float), (n, 1)))
            # the streams of draw i, as in a study of the same seed
            keys = jnp.asarray(np.stack([key_data(spec.seed, d["draw"]) for d in st["drawn"]]))
        else:
            plant = spec.the_plant
            x0 = state_from_array(jnp.asarray(spec.x0, dtype=float))
            keys = jnp.asarray(key_data(spec.seed))
        # on a terminal every iteration; in a log every tenth
        with Progress(args.iterations, not args.quiet, every=10) as bar:
            bar.step("compiling the flight and its gradient (a minute or more; the first iteration "
                     "waits for it)")
            res = tune(spec.controller, spec.trajectory, spec.sim, plant, x0, keys, objective, batched,
                       spec.sensors, spec.wind, args.iterations, args.learning_rate, args.clip, schedule,
                       _show(bar))
        tune_s = time.perf_counter() - t_start
        before, after = _evaluate(spec, spec.controller), _evaluate(spec, res.controller)
    tuned_gains = gains_to_dict(res.controller.gains)
    header = [f"birotor tune: {spec.controller_name} on {spec.trajectory.kind}, {args.iterations} "
              f"iterations, seed {spec.seed}",
              f"command: {command_line(argv)}",
              f"objective over {spec.sim.duration:g} s: {res.initial_cost:.6g} (start) -> "
              f"{res.best_cost:.6g}",
              "fly it: birotor simulate --config gains.toml (with the same trajectory and vehicle)"]
    atomic_write_text(out / "gains.toml", gains_toml(spec.controller_name, tuned_gains, header))
    _write_history(out / "history.csv", res)
    _write_comparison(out, spec, before, after, res)
    _figure(out / "convergence.png", res, spec)
    status = "ok" if after["status"] in ("ok", "saturated") else "failed"

    # run.json as a config flies the tuned gains (simulate --config run.json); the start beside
    record["config_start"] = record["config"]
    record["config"] = dataclasses.replace(spec, controller=res.controller).to_dict()
    record.update({"status": status, "versions": versions(),
                   "result": {"initial_cost": res.initial_cost, "best_cost": res.best_cost,
                              "floor_free": res.floor_free,
                              "best_iteration": res.best_iteration, "gains": tuned_gains,
                              "per_flight_cost": {"before": res.initial_costs, "after": res.best_costs},
                              "stages": res.stages, "before": before, "after": after},
                   "timing": {"tune_s": tune_s, "total_s": time.perf_counter() - t_start}})
    atomic_write_text(out / "run.json", dump_json(record))
    if not args.quiet:
        print(f"{spec.controller_name} on {spec.trajectory.kind}: objective {res.initial_cost:.5g} -> "
              f"{res.best_cost:.5g}; int e^2 {before['int_e_sq']:.4g} -> {after['int_e_sq']:.4g}; "
              f"{after['status']}; {tune_s:.0f} s; {outdir.label(out / 'gains.toml')}")
    return 0 if status == "ok" else 1


def _write_history(path: Path, res: Any) -> None:
    from birotor.files import atomic_path

    cols = res.space.columns()
    keys = ["iteration", "stage", "horizon", "cost", "grad_norm", "finite", "accepted", "learning_rate",
            "min_u_z", "floor_free", "int_e_sq",
            "int_u_sq_scaled", "unallocated", "thrust_shortfall", "incomplete", "seconds"]
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(keys + cols)
        for row in res.history:
            w.writerow([row[k] for k in keys] + [repr(float(g)) for g in row["gains"]])


def _write_comparison(out: Path, spec: Any, before: dict, after: dict, res: Any) -> None:
    from birotor.files import atomic_write_text

    rows = [("objective J (tuning batch)", res.initial_cost, res.best_cost),
            ("int e^2 (m^2 s)", before["int_e_sq"], after["int_e_sq"]),
            ("int u1^2 (N^2 s)", before["int_u1_sq"], after["int_u1_sq"]),
            ("int u2^2 (N^2 s)", before["int_u2_sq"], after["int_u2_sq"]),
            ("RMS position error (m)", before["rms_position_error"], after["rms_position_error"]),
            ("final position error (m)", before["final_position_error"], after["final_position_error"]),
            ("max position error (m)", before["max_position_error"], after["max_position_error"])]
    csv_lines = ["quantity,start,tuned"] + [f'"{q}",{a!r},{b!r}' for q, a, b in rows]
    csv_lines.append(f'"status",{before["status"]},{after["status"]}')
    atomic_write_text(out / "comparison.csv", "\n".join(csv_lines) + "\n")
    md = [f"# {spec.controller_name} on {spec.trajectory.kind}, {spec.sim.duration:g} s: start and "
          "tuned gains",
          "", "| quantity | start | tuned |", "|---|---|---|"]
    md += [f"| {q} | {a:.5g} | {b:.5g} |" for q, a, b in rows]
    md += [f"| status | {before['status']} | {after['status']} |", ""]
    atomic_write_text(out / "comparison.md", "\n".join(md))


def _figure(path: Path, res: Any, spec: Any) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from birotor.files import atomic_path

    it = np.array([r["iteration"] for r in res.history])
    cost = np.array([r["cost"] for r in res.history])
    gn = np.array([r["grad_norm"] for r in res.history])
    stage = np.array([r["stage"] for r in res.history])
    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for s in np.unique(stage):
        m = stage == s
        h = res.history[int(np.argmax(m))]["horizon"]
        a.semilogy(it[m], cost[m], ".-", ms=3, label=f"horizon {h:g} s")
        b.semilogy(it[m], np.where(gn[m] > 0, gn[m], np.nan), ".", ms=3)
    a.set_ylabel("objective J")
    a.legend()
    a.set_title(f"birotor tune: {spec.controller_name} on {spec.trajectory.kind}")
    b.set_ylabel("gradient norm (before clipping)")
    b.set_xlabel("iteration")
    fig.tight_layout()
    from birotor.figures import checked

    try:
        checked(fig, path)
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", dpi=110)
    finally:
        plt.close(fig)
