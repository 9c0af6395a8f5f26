"""Command-line interface: a thin layer over :mod:`birotor.experiment`.

Exit codes: 0 success, 1 the run failed (diverged, non-finite, singular), 2 usage or
configuration error (always a one-line message, never a traceback).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import NoReturn


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit code 2
        self.exit(2, f"birotor: error: {message} (see 'birotor {self._sub} --help')\n"
                  if getattr(self, "_sub", None) else f"birotor: error: {message}\n")


def _enable_compile_cache() -> None:
    """JAX's persistent compilation cache, so a second cold start skips compilation."""
    if os.environ.get("BIROTOR_NO_CACHE"):
        return
    import jax

    cache = os.environ.get("BIROTOR_CACHE_DIR") or str(Path.home() / ".cache" / "birotor" / "jax")
    try:
        Path(cache).mkdir(parents=True, exist_ok=True)
    except OSError:
        return
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def _positive(kind: type, name: str):
    """argparse type: a finite number > 0 (``float``) or an integer >= 1 (``int``)."""
    what = "a number" if kind is float else "an integer"

    def conv(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be {what}, got {text!r}") from None
        if not (0 < v < float("inf")):
            bound = "positive and finite" if kind is float else ">= 1"
            raise argparse.ArgumentTypeError(f"{name} must be {bound}, got {text!r}")
        return v
    return conv


def build_parser() -> argparse.ArgumentParser:
    from birotor.controllers import CONTROLLERS
    from birotor.references import TRAJECTORY_NAMES

    p = _Parser(prog="birotor", description="Bi-rotor modelling, control and simulation.")
    sub = p.add_subparsers(dest="command", parser_class=_Parser, required=True)
    s = sub.add_parser("simulate", help="simulate one closed-loop flight and write its results")
    s._sub = "simulate"  # type: ignore[attr-defined]
    s.add_argument("--controller", default="cbfl", help=f"one of {', '.join(sorted(CONTROLLERS))}")
    s.add_argument("--trajectory", default="paraboloid", help=f"one of {', '.join(TRAJECTORY_NAMES)}")
    s.add_argument("--vehicle", metavar="FILE.toml", help="vehicle file (default: the paper's Table 1)")
    s.add_argument("--config", metavar="FILE.toml", help="run config with [vehicle], [controller], "
                   "[trajectory], [sim], [initial] tables")
    s.add_argument("--duration", type=_positive(float, "--duration"), help="simulated time, s (50)")
    s.add_argument("--dt", type=_positive(float, "--dt"), help="control period, s (0.001)")
    s.add_argument("--substeps", type=_positive(int, "--substeps"), help="RK4 steps per period (1)")
    s.add_argument("--log-every", type=_positive(int, "--log-every"), help="log every n-th step (1)")
    s.add_argument("--waypoints", metavar="FILE.csv", help="t,x,y,z[,psi] CSV (trajectory waypoints)")
    s.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a config value, e.g. controller.kp=[2,2,2] or vehicle.m=6")
    s.add_argument("--seed", type=int, default=0, help="recorded in run.json (runs are deterministic)")
    s.add_argument("--out", required=True, metavar="DIR", help="output folder")
    s.add_argument("--quiet", action="store_true", help="print nothing on success")
    r = sub.add_parser("reproduce", help="reproduce the paper's figures, Table 4 and a report")
    r._sub = "reproduce"  # type: ignore[attr-defined]
    r.add_argument("--out", default="results", metavar="DIR", help="output folder (results)")
    r.add_argument("--list", action="store_true", help="list what can be reproduced and exit")
    r.add_argument("--only", action="append", metavar="ITEM",
                   help="reproduce only these items (e.g. table4, fig12 or 12; comma-separated)")
    r.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    return p


def cmd_simulate(args: argparse.Namespace, argv: list[str]) -> int:
    from birotor.config import parse_set
    from birotor.experiment import load_config_file, merge, prepare_out, resolve, run, write_outputs

    sections: dict = load_config_file(args.config) if args.config else {}
    cli_sim = {k: v for k, v in (("duration", args.duration), ("dt", args.dt),
                                 ("substeps", args.substeps), ("log_every", args.log_every))
               if v is not None}
    sections = merge(sections, {"sim": cli_sim} if cli_sim else {})
    trajectory = args.trajectory
    if args.waypoints:
        trajectory = "waypoints"
        sections = merge(sections, {"trajectory": {"kind": "waypoints", "file": args.waypoints}})
    sections = merge(sections, parse_set(args.set))
    source = " + ".join(([args.config] if args.config else []) + (["--set"] if args.set else [])
                        ) or "options"
    spec = resolve(sections, controller=args.controller, trajectory=trajectory,
                   vehicle_file=args.vehicle, seed=args.seed, source=source)
    prepare_out(args.out)
    _enable_compile_cache()
    res, timing = run(spec)
    out = write_outputs(args.out, spec, res, timing, argv)
    st = res.status_enum()
    if not args.quiet or st.failed:
        m = res.metrics
        print(f"{spec.controller_name} on {spec.trajectory.kind}: {st.name.lower()} at "
              f"t={float(res.end_time):g} s; int_e_sq={float(m['int_e_sq']):.6g}, final error "
              f"{float(m['final_position_error']):.3g} m -> {out}",
              file=sys.stderr if st.failed else sys.stdout)
    return 1 if st.failed else 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    from birotor.config import ConfigError

    try:
        if args.command == "simulate":
            return cmd_simulate(args, argv)
        if args.command == "reproduce":
            from birotor.report.reproduce import cmd_reproduce

            return cmd_reproduce(args)
    except ConfigError as exc:
        print(f"birotor: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("birotor: interrupted", file=sys.stderr)
        return 130
    parser.error(f"unknown command {args.command!r}")


if __name__ == "__main__":
    raise SystemExit(main())
