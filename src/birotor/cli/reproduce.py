"""``birotor reproduce``: the paper's figures, Table 4 and a report (see :mod:`birotor.report`)."""

from __future__ import annotations

import argparse

from birotor import outdir


def cmd_reproduce(args: argparse.Namespace) -> int:
    """Entry point of ``birotor reproduce``."""
    from birotor.cache import enable_compile_cache
    from birotor.experiment import prepare_out
    from birotor.report.items import ITEMS
    from birotor.report.reproduce import parse_only, reproduce

    if args.list:
        for k, v in ITEMS.items():
            print(f"{k:8s} {v}")
        return 0
    items = parse_only(args.only)
    if args.retune and "tuned" not in items:
        from birotor.config import ConfigError

        raise ConfigError("--retune re-tunes the gains of the 'tuned' item; add it (--only tuned)")
    if args.recompute and "compare" not in items:
        from birotor.config import ConfigError

        raise ConfigError("--recompute flies the 'compare' item again; add it (--only compare)")
    out = prepare_out(args.out)
    enable_compile_cache()
    summary = reproduce(out, items, progress=not args.quiet, retune=args.retune, recompute=args.recompute)
    if not args.quiet:
        failed = [k for k, r in summary["runs"].items() if r["failed"]]
        where = outdir.label(out / "report.html")
        print(f"reproduced {', '.join(items)} in {summary['elapsed_s']:.0f} s -> {where}")
        if failed:
            print(f"runs that stopped early (reported, not errors): {', '.join(failed)}")
    return 0
