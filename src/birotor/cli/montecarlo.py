"""``birotor montecarlo``: many flights of drawn vehicles (:mod:`birotor.montecarlo`), on this
process or a Dask cluster; ``runs.parquet``, a summary with intervals, figures, ``run.json``.

The run is configured as for ``birotor simulate`` (``--config``, the flags, ``--set``); the
drawn parameters come from ``--uncertainty FILE.toml``.  Everything is checked before anything
is flown.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from birotor.progress import Progress

#: Metrics summarised and plotted (the Table 4 integrals of the position error and of the
#: inputs, and the error statistics).
SUMMARY_METRICS = ("int_e_sq", "rms_position_error", "max_position_error", "final_position_error",
                   "int_u1_sq", "int_u2_sq", "saturated_fraction", "settling_time_s", "overshoot_m",
                   "oscillation_amplitude_m")
_ADDRESS = re.compile(r"^(tcp|tls|inproc|ucx|ws|wss)://[\w.\-\[\]:]+(:\d{1,5})?$|^[\w.\-]+:\d{1,5}$")


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add the ``montecarlo`` sub-command."""
    from birotor.argtypes import number, seed
    from birotor.catalog import CONTROLLER_NAMES as CONTROLLERS
    from birotor.catalog import MC_AUTO_CHUNK as AUTO_CHUNK
    from birotor.catalog import MC_MAX_RUNS as MAX_RUNS
    from birotor.catalog import PLANT_NAMES, TRAJECTORY_NAMES

    s = sub.add_parser("montecarlo", help="fly many runs of drawn vehicles (parameter uncertainty); "
                       "runs.parquet, a summary with intervals and figures")
    s._sub = "montecarlo"  # type: ignore[attr-defined]
    s.add_argument("--n", type=number("--n", True, 1, MAX_RUNS + 1), required=True,
                   help=f"number of runs (1 to {MAX_RUNS})")
    s.add_argument("--uncertainty", metavar="FILE.toml",
                   help="distributions of vehicle parameters (default: none, every run nominal)")
    s.add_argument("--wind", metavar="FILE.toml", help="the air: mean wind, Dryden turbulence, gust, "
                   "external load (the keys of a [wind] table; default still air)")
    s.add_argument("--controller", help=f"one of {', '.join(sorted(CONTROLLERS))} (default cbfl)")
    s.add_argument("--plant", help=f"one of {', '.join(PLANT_NAMES)} (default paper)")
    s.add_argument("--trajectory", help=f"one of {', '.join(TRAJECTORY_NAMES)} (default paraboloid)")
    s.add_argument("--waypoints", metavar="FILE.csv", help="t,x,y,z[,psi] CSV (trajectory waypoints)")
    s.add_argument("--vehicle", metavar="FILE.toml", help="nominal vehicle (default: Table 1)")
    s.add_argument("--config", metavar="FILE", help="run config (TOML or run.json), as for simulate")
    s.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a config value, e.g. sim.duration=20")
    s.add_argument("--duration", type=number("--duration"), help="simulated time per run, s (50)")
    s.add_argument("--dt", type=number("--dt"), help="control period, s (0.001)")
    s.add_argument("--substeps", type=number("--substeps", True, 1), help="RK4 steps per period (1)")
    s.add_argument("--log-every", type=number("--log-every", True, 1),
                   help="log every n-th step (default: at most 1000 rows per run)")
    s.add_argument("--seed", type=seed(), help="seed of the draws (0)")
    s.add_argument("--chunk", type=number("--chunk", True, 1, 100_001),
                   help="runs per chunk: one batch, one file, one task (default: equal chunks of at most "
                   f"{AUTO_CHUNK}, at least one per worker)")
    s.add_argument("--keep-series", type=number("--keep-series", True, 0, MAX_RUNS + 1), default=20,
                   metavar="K", help="keep the time series of runs 0..K-1 for the error envelope (20)")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--workers", type=number("--workers", True, 1, 257),
                   help="start a local Dask cluster of N worker processes (default: one per core "
                   "on 4 or more cores for a large study, else this process)")
    g.add_argument("--scheduler", metavar="ADDRESS", help="use the Dask cluster at ADDRESS "
                   "(e.g. tcp://10.0.0.5:8786)")
    s.add_argument("--resume", action="store_true",
                   help="fly only the chunks missing from --out (an interrupted study)")
    s.add_argument("--out", metavar="DIR", required=True, help="output folder")
    s.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    s.add_argument("--dry-run", action="store_true",
                   help="check everything, print the resolved study (JSON) and exit; flies nothing")
    return s


def _show(bar: Progress) -> Callable[[int, int, int], None]:
    """The study's progress callback on ``bar``: runs done, runs per second and time left."""

    def show(done: int, total: int, flown: int) -> None:
        el = bar.elapsed
        rate = flown / el if el > 0 and flown else 0.0
        left = f"{(total - done) / rate:.0f} s left" if rate else "? s left"
        bar.update(done, f"{rate:.2f} runs/s, {left}", total)
    return show


def _client(args: argparse.Namespace):
    """A Dask client for ``--workers`` or ``--scheduler`` (``None`` for this process)."""
    if args.workers is None and args.scheduler is None:
        return None, None
    from dask.distributed import Client

    from birotor.config import ConfigError

    if args.scheduler is not None:
        try:
            return Client(args.scheduler, timeout="20s"), None
        except OSError as exc:
            raise ConfigError(f"--scheduler: cannot reach a Dask scheduler at {args.scheduler}: "
                              f"{exc}") from None
    from birotor.montecarlo.runner import close_cluster, local_cluster

    cluster = local_cluster(args.workers)
    try:
        return Client(cluster, timeout="60s"), cluster
    except BaseException:
        close_cluster(cluster)
        raise


def cmd_montecarlo(args: argparse.Namespace, argv: list[str]) -> int:
    """Entry point of ``birotor montecarlo``."""
    from birotor import outdir
    from birotor.cache import enable_compile_cache
    from birotor.config import ConfigError, check_path, parse_set, shorten
    from birotor.experiment import flag_sections, load_config_file, merge, resolve
    from birotor.montecarlo import NONE, Study, load_uncertainty
    from birotor.montecarlo.runner import check_workers, plan_study, study_log_every

    if args.scheduler is not None and (len(args.scheduler) > 300 or not _ADDRESS.match(args.scheduler)):
        raise ConfigError(f"--scheduler must be a Dask address such as tcp://host:8786, got "
                          f"{shorten(args.scheduler)}")
    sections: dict = load_config_file(check_path(args.config, "--config")) if args.config is not None else {}
    sections, notes = flag_sections(args, sections)
    if args.wind is not None:  # the file replaces the config's [wind]; --set still applies over it
        from birotor.config import file_label, load_toml
        from birotor.wind import wind_from_mapping

        path = check_path(args.wind, "--wind")
        table = load_toml(path)
        lf = table.get("load_file")  # relative to the wind file, as in a config file
        if isinstance(lf, str) and lf and "\x00" not in lf and not Path(lf).is_absolute():
            table["load_file"] = str(path.parent / lf)
        wind_from_mapping(table, file_label(path))  # its errors name the file
        sections = {**sections, "wind": table}
    sections = merge(sections, parse_set(args.set))
    source = " + ".join(([str(args.config)] if args.config is not None else []) + ["flags"]
                        + (["--set"] if args.set else []))
    spec = resolve(sections, source=source)
    study_sim = {}  # a study's own defaults, where the user chose nothing (recorded in run.json)
    if args.log_every is None and "log_every" not in sections.get("sim", {}):
        study_sim["log_every"] = study_log_every(spec.sim)
    plan = plan_study(args.n, spec.sim.n_steps * spec.sim.substeps, args.chunk, args.workers,
                      cluster=args.scheduler is not None, trig_set="trig" in sections.get("sim", {}))
    if plan.trig is not None:
        study_sim["trig"] = plan.trig
    args.workers = plan.workers
    if study_sim:
        sections = merge(sections, {"sim": study_sim})
        spec = resolve(sections, source=source)
    uncertainty = NONE
    if args.uncertainty is not None:
        from birotor.actuators import actuator_model

        uncertainty = load_uncertainty(check_path(args.uncertainty, "--uncertainty"), spec.vehicle,
                                       actuator_model(spec.the_plant))
    study = Study(spec, args.n, uncertainty, plan.chunk, min(args.keep_series, args.n))
    warning = check_workers(args.workers) if args.workers is not None else None
    for n in notes:
        print(f"birotor: note: {n}", file=sys.stderr)
    if warning:
        print(f"birotor: warning: {warning}", file=sys.stderr)
    out = check_path(args.out, "--out")
    if args.resume and out.is_dir():
        from birotor.montecarlo.runner import done_chunks

        done_chunks(out, study)  # another study's chunks: refused before anything runs
    if args.dry_run:
        from birotor.experiment import dump_json

        print(dump_json({**study.to_dict(), "defaults": plan.to_dict()}), end="")
        return 0
    out = outdir.prepare(args.out)
    with outdir.locked(out, "montecarlo"):  # a second study into --out is refused from here on
        outdir.inside(out, "chunks/_")  # a linked chunks/ is refused before a cluster starts
        enable_compile_cache()
        client, cluster = _client(args)
        t0 = time.perf_counter()
        try:
            from birotor.montecarlo.runner import run_study
            from birotor.report.montecarlo import write_report

            with Progress(study.n, not args.quiet, unit=" runs") as bar:
                result = run_study(study, out, args.resume, client, _show(bar), complete=False)
            where = ("this process" if client is None else f"{args.workers} local Dask workers"
                     if cluster is not None else f"Dask at {args.scheduler}")
            summary = write_report(out, study, result, argv, time.perf_counter() - t0, where,
                                   SUMMARY_METRICS, defaults=plan.to_dict())
            outdir.finish(out, "montecarlo", fingerprint=study.fingerprint)
        finally:
            if client is not None:
                client.close()
            if cluster is not None:
                from birotor.montecarlo.runner import close_cluster

                close_cluster(cluster)
    s = summary["success"]
    if not args.quiet:
        med = summary["metrics"].get("int_e_sq", {}).get("quantiles", {}).get("q50", {})
        print(f"{spec.controller_name} on {spec.trajectory.kind}, {study.n} runs: "
              f"{s['k']}/{s['n']} completed ({100 * s['rate']:.1f} %, 95 % interval "
              f"{100 * s['low']:.1f}-{100 * s['high']:.1f} %); median int_e_sq "
              f"{med.get('estimate', float('nan')):.4g} -> {outdir.label(out)}")
    return 0
