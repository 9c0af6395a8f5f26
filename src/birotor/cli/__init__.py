"""Command-line interface: a thin layer over the library, one module per command.

Exit codes: 0 success; 1 a valid run that failed (diverged, non-finite, singular); 2 a usage or
configuration error (always one line, ``birotor: error: ...``, never a traceback); 3 an
internal error (a bug: one line, and the traceback with ``BIROTOR_DEBUG=1``); 130 interrupted.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import NoReturn

from birotor.argtypes import number, seed

#: Longest usage-error line printed (argparse echoes values; they are cut to this).
MAX_ERROR_LINE = 300


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit code 2
        msg = " ".join(message.split())
        if len(msg) > MAX_ERROR_LINE:
            msg = msg[: MAX_ERROR_LINE - 20] + f"... ({len(msg)} characters)"
        sub = getattr(self, "_sub", None)
        self.exit(2, f"birotor: error: {msg}" + (f" (see 'birotor {sub} --help')" if sub else "")
                  + "\n")


def build_parser() -> argparse.ArgumentParser:
    from birotor.catalog import CONFIG_SECTIONS, PLANT_NAMES, TIMESERIES_FORMATS, TRAJECTORY_NAMES
    from birotor.catalog import CONTROLLER_NAMES as CONTROLLERS

    p = _Parser(prog="birotor", description="Bi-rotor modelling, control and simulation.")
    sub = p.add_subparsers(dest="command", parser_class=_Parser, required=True)
    s = sub.add_parser("simulate", help="simulate one closed-loop flight and write its results")
    s._sub = "simulate"  # type: ignore[attr-defined]
    s.add_argument("--controller", help=f"one of {', '.join(sorted(CONTROLLERS))} (default cbfl)")
    s.add_argument("--plant", help=f"what the controller flies: one of {', '.join(PLANT_NAMES)} "
                   "(default paper: the paper's model; rigid: an exact rigid body; mujoco: MuJoCo)")
    s.add_argument("--trajectory", help=f"one of {', '.join(TRAJECTORY_NAMES)} (default paraboloid)")
    s.add_argument("--vehicle", metavar="FILE.toml", help="vehicle file (default: the paper's Table 1)")
    s.add_argument("--config", metavar="FILE", help="run config: a TOML file with the tables "
                   + ", ".join(f"[{t}]" for t in CONFIG_SECTIONS) + " (each optional) and a top-level "
                   "seed, or a run.json to repeat a run")
    s.add_argument("--duration", type=number("--duration"), help="simulated time, s (50)")
    s.add_argument("--dt", type=number("--dt"), help="control period, s (0.001)")
    s.add_argument("--substeps", type=number("--substeps", True, 1), help="RK4 steps per period (1)")
    s.add_argument("--log-every", type=number("--log-every", True, 1), help="log every n-th step (1)")
    s.add_argument("--waypoints", metavar="FILE.csv", help="t,x,y,z[,psi] CSV (trajectory waypoints)")
    s.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a config value, e.g. controller.kp=[2,2,2] or vehicle.m=6")
    s.add_argument("--seed", type=seed(), help="seed of the sensor noise and "
                   "turbulence ([sensors], [wind]); recorded in run.json (default 0; the same seed, "
                   "the same bits)")
    s.add_argument("--out", metavar="DIR", help="output folder (required unless --dry-run)")
    s.add_argument("--format", choices=TIMESERIES_FORMATS, default="parquet",
                   help="the time series' file: parquet (timeseries.parquet, float64 columns, about "
                   "10 MB for 50 s at 1 kHz) or csv (timeseries.csv, text, about 38 MB); default parquet")
    s.add_argument("--quiet", action="store_true", help="print nothing on success")
    s.add_argument("--dry-run", action="store_true",
                   help="check the configuration, print it resolved (JSON) and exit; runs nothing")
    r = sub.add_parser("reproduce", help="reproduce the paper's figures, Table 4 and a report")
    r._sub = "reproduce"  # type: ignore[attr-defined]
    r.add_argument("--out", default="results", metavar="DIR", help="output folder (results)")
    r.add_argument("--list", action="store_true", help="list what can be reproduced and exit")
    r.add_argument("--only", action="append", metavar="ITEM",
                   help="reproduce only these items (e.g. table4, fig12 or 12; comma-separated)")
    r.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    r.add_argument("--retune", action="store_true", help="tune the gains of the 'tuned' item again "
                   "(birotor tune, about 50 minutes) instead of flying the shipped ones")
    r.add_argument("--recompute", action="store_true", help="fly the 'compare' item's comparison again "
                   "(birotor compare with the shipped verdict's settings; about an hour and more on 2 "
                   "cores) instead of rendering the shipped verdict")
    from birotor.cli.animate import add_parser as add_animate
    from birotor.cli.compare import add_parser as add_compare
    from birotor.cli.linearize import add_parser as add_linearize
    from birotor.cli.montecarlo import add_parser as add_montecarlo
    from birotor.cli.plot import add_parser as add_plot
    from birotor.cli.trim import add_parser as add_trim
    from birotor.cli.tune import add_parser as add_tune
    from birotor.cli.validate import add_parser as add_validate

    add_validate(sub)
    add_animate(sub)
    add_plot(sub)
    add_montecarlo(sub)
    add_tune(sub)
    add_compare(sub)
    add_trim(sub)
    add_linearize(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    from birotor import cancel

    previous = cancel.install()  # a Ctrl-C swallowed by a callback is raised again (birotor.cancel)
    try:
        return _main(argv)
    except KeyboardInterrupt:  # also while the parser imports the library
        print("birotor: interrupted", file=sys.stderr)
        return 130
    finally:
        cancel.restore(previous)


def _main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    from birotor.config import ConfigError

    try:
        if args.command == "simulate":
            from birotor.cli.simulate import cmd_simulate

            return cmd_simulate(args, argv)
        if args.command == "reproduce":
            from birotor.cli.reproduce import cmd_reproduce

            return cmd_reproduce(args)
        if args.command == "validate":
            from birotor.cli.validate import cmd_validate

            return cmd_validate(args)
        if args.command == "montecarlo":
            from birotor.cli.montecarlo import cmd_montecarlo

            return cmd_montecarlo(args, argv)
        if args.command == "tune":
            from birotor.cli.tune import cmd_tune

            return cmd_tune(args, argv)
        if args.command == "plot":
            from birotor.cli.plot import cmd_plot

            return cmd_plot(args)
        if args.command == "compare":
            from birotor.cli.compare import cmd_compare

            return cmd_compare(args, argv)
        if args.command == "linearize":
            from birotor.cli.linearize import cmd_linearize

            return cmd_linearize(args)
        if args.command == "trim":
            from birotor.cli.trim import cmd_trim

            return cmd_trim(args)
        if args.command == "animate":
            from birotor.cli.animate import cmd_animate

            return cmd_animate(args)
    except ConfigError as exc:
        print(f"birotor: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("birotor: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - the last line of defence: one line, not a traceback
        if os.environ.get("BIROTOR_DEBUG"):
            raise
        from birotor.config import shorten

        print(f"birotor: internal error: {type(exc).__name__}: {shorten(str(exc), 200)} "
              "(a bug: please report it; BIROTOR_DEBUG=1 shows the traceback)", file=sys.stderr)
        return 3
    parser.error(f"unknown command {args.command!r}")


def entry() -> NoReturn:
    """The ``birotor`` command: :func:`main`, then exit with its code.

    A flight stops between two segments (:mod:`birotor.cancel`), with nothing left running.
    An interrupt can also land while JAX traces or XLA compiles on its own threads; tearing the
    interpreter down then can end in a segmentation fault instead of 130 (seen once in
    ``tests/test_boundary.py``), so after an interrupt the command leaves at once, its outputs
    already marked incomplete.
    """
    try:
        code = main()
    except KeyboardInterrupt:  # between the handler and the exit
        code = 130
    if code == 130:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(130)
    raise SystemExit(code)


if __name__ == "__main__":
    entry()
