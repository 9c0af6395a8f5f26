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
    v.add_argument("--vehicle", metavar="FILE.toml", help="vehicle file (default: the paper's Table 1)")
    v.add_argument("--duration", type=number("--duration"), default=50.0,
                   help="co-simulation time, s (50, as in the paper)")
    v.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    return v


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
    vehicle = load_vehicle(check_path(args.vehicle, "--vehicle")) if args.vehicle else load_vehicle()
    out = prepare_out(args.out)
    enable_compile_cache()
    with Progress(STEPS, not args.quiet) as bar:
        bar.step("compiling the first co-simulation flight (a minute or more; each plant's first "
                 "flight compiles)")
        summary = validate(out, vehicle, args.duration, progress=bar.advance)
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
