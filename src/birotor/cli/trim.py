"""``birotor trim``: the equilibrium of a vehicle on a plant (:mod:`birotor.trim`), printed and
written as a run config that starts there."""

from __future__ import annotations

import argparse
import math
from typing import Any


def velocity_arg(text: str) -> tuple[float, float, float]:
    """argparse type of ``--velocity``: ``vx,vy,vz`` in m/s, three finite ASCII numbers, each at
    most :data:`birotor.trim.MAX_SPEED` in magnitude."""
    from birotor.config import parse_number, shorten
    from birotor.trim import MAX_SPEED

    what = f"three comma-separated numbers vx,vy,vz in m/s, each within +-{MAX_SPEED:g}"
    parts = text.split(",") if len(text) <= 200 else []
    try:
        vel = tuple(parse_number(p) for p in parts)
    except ValueError:
        vel = ()
    if len(vel) != 3 or not all(math.isfinite(v) and abs(v) <= MAX_SPEED for v in vel):
        raise argparse.ArgumentTypeError(f"--velocity must be {what}, got {shorten(text)}")
    return vel  # type: ignore[return-value]


def add_common(p: argparse.ArgumentParser) -> None:
    """The flags ``trim`` and ``linearize`` share: ``--vehicle``, ``--plant``, ``--velocity``."""
    p.add_argument("--vehicle", metavar="FILE.toml", help="vehicle file (default: the paper's Table 1)")
    p.add_argument("--plant", default="paper", choices=("paper", "rigid", "mujoco"),
                   help="the plant whose equilibrium is sought (default paper)")
    p.add_argument("--velocity", type=velocity_arg, default=(0.0, 0.0, 0.0), metavar="VX,VY,VZ",
                   help="inertial velocity of steady level flight, m/s (default 0,0,0: hover)")


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add the ``trim`` sub-command."""
    t = sub.add_parser("trim", help="the equilibrium (hover or steady flight) of a vehicle on a plant; "
                       "writes a run config that starts there")
    t._sub = "trim"  # type: ignore[attr-defined]
    add_common(t)
    t.add_argument("--out", metavar="FILE.toml", help="write the trim as a run config "
                   "(birotor simulate --config FILE.toml starts at it)")
    t.add_argument("--quiet", action="store_true", help="print nothing on success")
    return t


def load_cli_vehicle(path: str | None) -> tuple[Any, str | None]:
    """The vehicle of ``--vehicle`` (Table 1 without it) and its resolved path (or ``None``)."""
    from pathlib import Path

    from birotor.config import check_path
    from birotor.vehicle import load_vehicle

    if path is None:
        return load_vehicle(), None
    p = check_path(path, "--vehicle")
    return load_vehicle(p), str(Path(p).resolve())


def format_trim(t: Any) -> str:
    """The trim as a few readable lines (angles also in degrees)."""
    deg = math.degrees
    w1, w2, t1, t2 = t.actuators
    u1, u2, u3, u4 = t.inputs
    return "\n".join([
        f"trim of {t.vehicle!r} on the {t.plant} plant at velocity "
        f"({', '.join(f'{x:g}' for x in t.velocity)}) m/s",
        f"  attitude: phi = {t.phi:.10g} rad ({deg(t.phi):.4f} deg), theta = {t.theta:.10g} rad "
        f"({deg(t.theta):.4f} deg), psi = {t.state[10]:.10g} rad",
        f"  rotor speeds: omega1 = {w1:.10g} rad/s, omega2 = {w2:.10g} rad/s",
        f"  tilts: tilt1 = {t1:.10g} rad ({deg(t1):.4f} deg), tilt2 = {t2:.10g} rad ({deg(t2):.4f} deg)",
        f"  inputs: u1 = {u1:.10g} N, u2 = {u2:.10g} N, u3 = {u3:.4g} N m, u4 = {u4:.4g} N m",
        f"  residual: {t.residual:.3e} m/s^2 or rad/s^2 (tolerance 1e-10), {t.iterations} Newton steps",
    ])


def cmd_trim(args: argparse.Namespace) -> int:
    """Entry point of ``birotor trim``."""
    from birotor.config import ConfigError, check_path
    from birotor.files import atomic_write_text
    from birotor.trim import trim

    vehicle, vfile = load_cli_vehicle(args.vehicle)
    out = check_path(args.out, "--out") if args.out is not None else None
    if out is not None and out.is_dir():
        raise ConfigError(f"--out: {out} is a folder; give the name of the TOML file to write")
    t = trim(vehicle, args.plant, args.velocity)
    if out is not None:
        try:
            atomic_write_text(out, t.to_toml(vfile))
        except OSError as exc:
            raise ConfigError(f"--out: cannot write {out}: {exc.strerror or exc}") from None
    if not args.quiet:
        print(format_trim(t) + (f"\n  written: {out}" if out is not None else ""))
    return 0
