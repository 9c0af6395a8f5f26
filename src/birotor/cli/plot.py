"""``birotor plot``: a figure of run folders (overlaid), a study or a tuning
(:mod:`birotor.report.plot`), written to ``--out`` (default ``plot.png`` in the first folder)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add the ``plot`` sub-command."""
    s = sub.add_parser(
        "plot",
        help="a figure of run folders (overlaid), a Monte-Carlo study or a tuning",
        description="Draw what birotor wrote.  Run folders (birotor simulate --out DIR, up to 10, "
        "overlaid): position and reference, error, Euler angles and rates, virtual inputs, rotor "
        "speeds and tilts, each run's end and status.  A study folder (birotor montecarlo): the "
        "error envelope on a log scale and the metric histograms.  A tuning folder (birotor tune): "
        "its convergence.",
    )
    s._sub = "plot"  # type: ignore[attr-defined]
    s.add_argument("folders", nargs="+", metavar="DIR", help="run folders, or one study or tuning folder")
    s.add_argument("--out", metavar="FILE", help="the figure: .png, .svg or .pdf (default "
                   "DIR/plot.png, in the first folder)")
    s.add_argument("--quiet", action="store_true", help="print nothing on success")
    return s


def cmd_plot(args: argparse.Namespace) -> int:
    from birotor.config import check_path
    from birotor.report.plot import check_out, default_out, plot_folders, write

    for f in args.folders:
        check_path(f, "DIR")
    out = check_out(check_path(args.out, "--out") if args.out is not None else default_out(args.folders))
    fig, kind = plot_folders(args.folders)
    write(fig, Path(out))
    if not args.quiet:
        print(f"{kind}: {len(args.folders)} folder(s) -> {out}")
    return 0


__all__ = ["add_parser", "cmd_plot"]
