"""``birotor validate``: the paper's model against an exact rigid body and MuJoCo
(:mod:`birotor.validation`), the check the paper made with ADAMS (section 5.1-5.2)."""

from __future__ import annotations

import argparse
from typing import Any

from birotor import outdir


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add the ``validate`` sub-command."""
    from birotor.argtypes import number

    v = sub.add_parser("validate", help="validate the paper's model against an exact rigid body and "
                       "MuJoCo (co-simulation of eq. 89, agreement table, open-loop study)")
    v._sub = "validate"  # type: ignore[attr-defined]
    v.add_argument("--out", default="validation", metavar="DIR", help="output folder (validation)")
    from birotor.catalog import CONTROLLER_NAMES, TRAJECTORY_NAMES

    v.add_argument("--vehicle", metavar="FILE.toml", help="vehicle file (default: the config's, else "
                   "the paper's Table 1)")
    v.add_argument("--config", metavar="FILE", help="the scenario: a run config (TOML or run.json) "
                   "whose controller, path, vehicle, actuators, sensors and wind every plant flies "
                   "([plant] and [initial] are validate's own); default the paper's: CBFL on eq. (89)")
    v.add_argument("--controller", help=f"one of {', '.join(sorted(CONTROLLER_NAMES))} (default: the "
                   "config's, else cbfl)")
    path = v.add_mutually_exclusive_group()
    path.add_argument("--trajectory", help=f"one of {', '.join(TRAJECTORY_NAMES)} (default: the "
                      "config's, else the circle of eq. 89 at 3 m)")
    path.add_argument("--waypoints", metavar="FILE.csv", help="t,x,y,z[,psi] CSV (the path flown)")
    v.add_argument("--duration", type=number("--duration"), default=50.0,
                   help="co-simulation time, s (50, as in the paper)")
    v.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    v.add_argument("--dry-run", action="store_true", help="check the scenario on every plant, print "
                   "it resolved (JSON: the paper plant's run) and exit; flies nothing")
    return v


def scenario_of(args: argparse.Namespace) -> dict[str, Any] | None:
    """The scenario of ``--config``, ``--controller``, ``--trajectory`` and ``--waypoints``
    (None: none given, the paper's); ``[plant]`` and ``[initial]`` of the config are dropped with
    a note (validate flies every plant from its own starts)."""
    import sys

    from birotor.config import check_path
    from birotor.experiment import load_config_file, merge
    from birotor.validation import DEFAULT_SCENARIO

    if args.config is None and args.controller is None and args.trajectory is None and args.waypoints is None:
        return None
    sc: dict[str, Any] = load_config_file(check_path(args.config, "--config")) if args.config else {}
    dropped = [f"[{k}]" for k in ("plant", "initial") if k in sc]
    if dropped:
        print(f"birotor: note: validate flies every plant from its own starts: {', '.join(dropped)} of "
              "--config left out", file=sys.stderr)
    sc = {k: v for k, v in sc.items() if k not in ("plant", "initial")}
    if "controller" not in sc and args.controller is None:
        sc["controller"] = dict(DEFAULT_SCENARIO["controller"])
    if "trajectory" not in sc and args.trajectory is None and args.waypoints is None:
        sc["trajectory"] = dict(DEFAULT_SCENARIO["trajectory"])
    if args.controller is not None:
        sc = merge(sc, {"controller": {"name": args.controller}})
    if args.trajectory is not None:
        sc["trajectory"] = {"kind": args.trajectory}
    if args.waypoints is not None:
        sc["trajectory"] = {"kind": "waypoints", "file": str(check_path(args.waypoints, "--waypoints"))}
    return sc


def cmd_validate(args: argparse.Namespace) -> int:
    """Entry point of ``birotor validate``."""
    from birotor.cache import enable_compile_cache
    from birotor.config import ConfigError, check_path
    from birotor.experiment import prepare_out
    from birotor.progress import Progress
    from birotor.validation import STEPS, validate
    from birotor.vehicle import load_vehicle

    if not args.duration <= 3600:
        raise ConfigError(f"--duration must be at most 3600 s for validate, got {args.duration:g}")
    scenario = scenario_of(args)
    vehicle = load_vehicle(check_path(args.vehicle, "--vehicle")) if args.vehicle else None
    from birotor.validation import check_vehicle, scenario_vehicle

    check_vehicle(vehicle if vehicle is not None else scenario_vehicle(scenario))
    from birotor.validation import PLANT_NAMES, cosim_spec

    specs = [cosim_spec(vehicle, p, args.duration, scenario=scenario, start=start)
             for p in PLANT_NAMES for start in ("rest-level", "trim")]  # checked before anything flies
    if args.dry_run:
        from birotor.experiment import dump_json

        print(dump_json(specs[0].to_dict()), end="")
        return 0
    out = prepare_out(args.out)
    enable_compile_cache()
    with Progress(STEPS, not args.quiet) as bar:
        bar.step("compiling the first co-simulation flight (a minute or more; each plant's first "
                 "flight compiles)")
        summary = validate(out, vehicle, args.duration, progress=bar.advance, scenario=scenario)
    if not args.quiet:
        lim = summary["open_loop"].get("paper_model_limit", {})
        where = outdir.label(out / "validation.md")
        print(f"validated {summary['vehicle']} in {summary['elapsed_s']:.0f} s -> {where}")
        for case, c in summary["cases"].items():
            rm = next((a for a in c["agreement"] if a["pair"] == "rigid vs mujoco"), None)
            print(f"  {case}: " + ", ".join(f"{p} {r['status']}" for p, r in c["runs"].items())
                  + (f"; rigid vs MuJoCo within {rm['position_max_m']:.2g} m over "
                     f"{rm['common_time_s']:.3g} s" if rm else ""))
        rate = summary["open_loop"].get("paper_model_limit_rate_rad_s", {})
        fmt = lambda x: "never" if x is None else f"{x:.3g}"
        print(f"  open loop: the paper's model passes 1 cm at amplitude {fmt(lim.get('position'))} "
              f"(rates {fmt(rate.get('position'))} rad/s) and 1 deg at {fmt(lim.get('angle'))} "
              f"(rates {fmt(rate.get('angle'))} rad/s)")
    return 0
