"""``birotor tune``: a controller's gains tuned by gradient descent through the simulator; the
command line of :mod:`birotor.tuning` (its flags, checks, run and outputs)."""

from __future__ import annotations

import argparse
from typing import Any


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add the ``tune`` sub-command."""
    from birotor.tuning import add_arguments

    s = sub.add_parser("tune", help="tune a controller's gains by gradient descent through the "
                       "simulator, or by CMA-ES over drawn vehicles (--method cmaes); gains.toml, "
                       "history.csv, a convergence figure, a before/after table")
    s._sub = "tune"  # type: ignore[attr-defined]
    add_arguments(s)
    return s


def cmd_tune(args: argparse.Namespace, argv: list[str]) -> int:
    """Entry point of ``birotor tune`` (``argv``: ``tune`` and its flags, recorded with the gains)."""
    if args.method == "cmaes":
        from birotor.tuning_cma import run_cmaes

        return run_cmaes(args, argv)
    from birotor.tuning import run

    return run(args, argv)
