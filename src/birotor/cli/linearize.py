"""``birotor linearize``: ``A``, ``B``, eigenvalues and controllability rank of a plant with the
allocation about its trim (:mod:`birotor.linearize`)."""

from __future__ import annotations

import argparse
from typing import Any


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add the ``linearize`` sub-command."""
    from birotor.cli.trim import add_common

    p = sub.add_parser("linearize", help="linearise a plant with the allocation about its trim: A, B, "
                       "eigenvalues, controllability rank")
    p._sub = "linearize"  # type: ignore[attr-defined]
    add_common(p)
    p.add_argument("--out", metavar="DIR", help="write linearization.npz (A, B, x_trim, u_trim, "
                   "eigenvalues) and linearization.md into DIR")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    return p


def _matrix(name: str, M: Any, rows: tuple[str, ...], cols: tuple[str, ...]) -> list[str]:
    out = [f"{name} (rows {', '.join(rows)}; columns {', '.join(cols)}):", "",
           "| | " + " | ".join(cols) + " |", "|---|" + "---|" * len(cols)]
    for r, row in zip(rows, M, strict=True):
        out.append(f"| {r} | " + " | ".join(f"{x + 0.0:.6g}" for x in row) + " |")
    return [*out, ""]


def report(lin: Any) -> str:
    """The linearisation as Markdown: the trim, ``A``, ``B``, eigenvalues and rank."""
    from birotor.cli.trim import format_trim
    from birotor.conventions import INPUT_NAMES, STATE_NAMES
    from birotor.linearize import RANK_TOL

    eig = ", ".join(f"{e.real + 0.0:.6g}" + (f"{e.imag:+.6g}j" if e.imag else "") for e in lin.eigenvalues)
    lines = [f"# Linearisation of the {lin.plant} plant about its trim", "", "```",
             format_trim(lin.trim), "```", "",
             "x' = A (x - x_trim) + B (u - u_trim); x: the 12 states of eq. (36), u: the virtual inputs "
             "u1..u4 of eq. (22) through the allocation eq. (32)-(35).", ""]
    lines += _matrix("A", lin.A, STATE_NAMES, STATE_NAMES)
    lines += _matrix("B", lin.B, STATE_NAMES, INPUT_NAMES)
    lines += [f"Eigenvalues of A: {eig}", "",
              f"Controllability rank: {lin.rank} of 12 (python-control ctrb, scaled, singular values "
              f"above {RANK_TOL:g} of the largest)", ""]
    return "\n".join(lines)


def cmd_linearize(args: argparse.Namespace) -> int:
    """Entry point of ``birotor linearize``."""
    import numpy as np

    from birotor.cli.trim import load_cli_vehicle
    from birotor.config import ConfigError
    from birotor.experiment import prepare_out
    from birotor.files import atomic_path, atomic_write_text
    from birotor.linearize import linearize, plant_rhs

    vehicle, _ = load_cli_vehicle(args.vehicle)
    plant_rhs(args.plant, vehicle)  # refuse mujoco before anything else
    out = prepare_out(args.out) if args.out is not None else None
    lin = linearize(vehicle, args.plant, args.velocity)
    text = report(lin)
    if out is not None:
        try:
            with atomic_path(out / "linearization.npz") as tmp, open(tmp, "wb") as fh:
                np.savez(fh, A=lin.A, B=lin.B, x_trim=lin.x_trim, u_trim=lin.u_trim,
                         eigenvalues=lin.eigenvalues, rank=lin.rank)
            atomic_write_text(out / "linearization.md", text)
        except OSError as exc:
            raise ConfigError(f"--out: cannot write to {out}: {exc.strerror or exc}") from None
    if not args.quiet:
        print(text + (f"\nwritten: {out / 'linearization.npz'}, {out / 'linearization.md'}"
                      if out is not None else ""))
    return 0
