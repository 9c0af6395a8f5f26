"""``birotor compare``: every controller on the same held-out draws (:mod:`birotor.compare`), into
a folder: ``verdict.md``, ``verdict.csv``, ``compare.json``, ``success.png``, ``paired.png``,
``run.json`` and the cells' runs (``cells/PATH/ENTRANT/runs.parquet``; ``cells-mujoco/`` for the
MuJoCo subset).  Everything is checked before anything is flown.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from birotor.progress import Progress


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add the ``compare`` sub-command."""
    from birotor.argtypes import number, seed
    from birotor.compare import BOUNDS, PATHS

    s = sub.add_parser(
        "compare",
        help="every controller on the same held-out draws (uncertainty, "
        "actuators, wind, noise) on the exact plant, with MuJoCo confirming a subset: "
        "success and int e^2 with intervals, paired differences, figures",
    )
    s._sub = "compare"  # type: ignore[attr-defined]
    s.add_argument(
        "--config",
        metavar="FILE.toml",
        help="the conditions: a run config (plant, vehicle, "
        "actuators, sensors, wind, sim; its [controller] and [trajectory] are replaced); "
        "default birotor/data/conditions/robust.toml",
    )
    s.add_argument(
        "--uncertainty",
        metavar="FILE.toml",
        help="the drawn vehicles (default "
        "birotor/data/example_uncertainty.toml; 'none': every draw the nominal vehicle)",
    )
    s.add_argument("--paths", help=f"comma-separated, of {', '.join(PATHS)} (default all)")
    s.add_argument(
        "--entrants",
        help="comma-separated entrant names (e.g. 'cbfl,cbfl robust,lqr'; "
        "default every one that exists on the path)",
    )
    lo, hi, _ = BOUNDS["n"]
    s.add_argument(
        "--n",
        type=number("--n", True, lo, hi + 1),
        default=1000,
        help="held-out draws per path and entrant (1000)",
    )
    lo, hi, _ = BOUNDS["mujoco"]
    s.add_argument(
        "--mujoco",
        type=number("--mujoco", True, lo, hi + 1),
        default=50,
        help="of them, how many MuJoCo flies again per cell (50; 0: none)",
    )
    s.add_argument("--duration", type=number("--duration"), help="flight length, s (the conditions', 50)")
    s.add_argument(
        "--seed",
        type=seed(),
        help="the conditions' seed (the held-out draws are those of "
        "seed + 1000003, which tuning never uses; default 0)",
    )
    s.add_argument(
        "--chunk",
        type=number("--chunk", True, 1, 100_001),
        help="runs per chunk (default: one chunk per worker)",
    )
    s.add_argument(
        "--workers",
        type=number("--workers", True, 1, 257),
        help="local Dask worker processes (default: this process)",
    )
    s.add_argument("--resume", action="store_true", help="fly only the chunks missing from --out")
    s.add_argument("--out", metavar="DIR", required=True, help="output folder")
    s.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    s.add_argument(
        "--dry-run",
        action="store_true",
        help="check everything, print the cells (JSON) and exit; flies nothing",
    )
    return s


def _names(text: str | None, flag: str) -> tuple[str, ...] | None:
    from birotor.config import ConfigError, shorten

    if text is None:
        return None
    names = tuple(t.strip() for t in text.split(","))
    if any(not t for t in names):
        raise ConfigError(f"{flag}: an empty name in {shorten(text)}")
    return names


def cmd_compare(args: argparse.Namespace, argv: list[str]) -> int:
    """Entry point of ``birotor compare``."""
    from birotor import outdir
    from birotor.compare import CONDITIONS, UNCERTAINTY, Settings, compare_into, plan
    from birotor.config import check_path
    from birotor.experiment import dump_json
    from birotor.montecarlo.runner import check_workers
    from birotor.report.compare import write

    unc = (
        UNCERTAINTY
        if args.uncertainty is None
        else None
        if args.uncertainty == "none"
        else check_path(args.uncertainty, "--uncertainty")
    )
    settings = Settings(
        CONDITIONS if args.config is None else check_path(args.config, "--config"),
        unc,
        _names(args.paths, "--paths"),
        _names(args.entrants, "--entrants"),
        args.n,
        args.mujoco,
        args.duration,
        args.seed,
        args.chunk,
        args.workers,
    )
    cells, record = plan(settings, argv)
    warning = check_workers(args.workers) if args.workers is not None else None
    if warning:
        print(f"birotor: warning: {warning}", file=sys.stderr)
    out = check_path(args.out, "--out")
    if args.dry_run:
        print(dump_json(record), end="")
        return 0
    with Progress(len(cells), not args.quiet, unit=" cells") as bar:

        def show(what: str, i: int, total: int) -> None:
            left = f", {bar.elapsed / i * (total - i):.0f} s left" if i else ""
            bar.update(i, f"{what}{left}" if what else "done", total)

        result = compare_into(
            out, settings, cells, record, args.resume, show, writer=lambda o, r: write(o, r, r["title"])
        )
    if not args.quiet:
        for path, p in result["paths"].items():
            s = p["entrants"][p["reference"]]["success"]
            print(
                f"{path}: best {p['reference']}, {s['k']}/{s['n']} completed (95 % interval "
                f"{100 * s['low']:.1f}-{100 * s['high']:.1f} %)"
            )
        print(
            f"{len(cells)} cells in {result['timing']['total_s']:.0f} s -> {outdir.label(out / 'verdict.md')}"
        )
    return 0
