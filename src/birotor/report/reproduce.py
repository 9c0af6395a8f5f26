"""``birotor reproduce``: the paper's comparison of its three controllers, with one command.

Runs the scenarios of section 5 (from rest at the origin, 50 s at 1 kHz, the paper's gains),
writes the figures (Fig. 7, 10-19) as PNG and SVG, Table 4 as ``table4.md``/``table4.csv`` with
our values beside the paper's, every run's own output folder (``runs/``), and one
self-contained ``report.html``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from birotor.config import ConfigError
from birotor.experiment import (
    RunSpec,
    dump_json,
    prepare_out,
    resolve,
    status_dict,
    versions,
    write_outputs,
)
from birotor.simulate import Result, simulate

CONTROLLERS = ("cbfl", "bs", "fl")
#: The command limits of the "bounded" variant (not in the paper; see docs/controllers.md).
BOUNDED = {"max_tilt_cmd": 0.5, "min_thrust": 0.2}

#: scenario -> (trajectory sections, controllers, description)
SCENARIOS: dict[str, tuple[dict[str, Any], tuple[str, ...], str]] = {
    "cosim": ({"kind": "circle", "height": 3.0}, ("cbfl",), "circle of eq. (89), 10 m radius at 3 m"),
    "circle": ({"kind": "circle"}, CONTROLLERS, "circle of eq. (90), 10 m radius at 10 m"),
    "paraboloid": ({"kind": "paraboloid"}, CONTROLLERS, "paraboloid-hyperbolic path of eq. (91)"),
}

#: item -> (scenario, figure kind, title)
FIGURES: dict[str, tuple[str, str, str]] = {
    "fig7": ("cosim", "path3d", "Fig. 7 - Circular trajectory tracking, eq. (89), CBFL"),
    "fig10": ("circle", "path3d", "Fig. 10 - Circular trajectory tracking, eq. (90)"),
    "fig11": ("circle", "euler", "Fig. 11 - Euler angles, circle of eq. (90)"),
    "fig12": ("circle", "errors", "Fig. 12 - Position errors e = x - x_r, circle of eq. (90)"),
    "fig13": ("circle", "inputs", "Fig. 13 - Control inputs, circle of eq. (90)"),
    "fig14": ("circle", "tilts", "Fig. 14 - Tilt angles, circle of eq. (90)"),
    "fig15": ("paraboloid", "path3d", "Fig. 15 - Paraboloid-hyperbolic trajectory, eq. (91)"),
    "fig16": ("paraboloid", "errors", "Fig. 16 - Position errors e = x - x_r, eq. (91)"),
    "fig17": ("paraboloid", "euler", "Fig. 17 - Euler angles, eq. (91)"),
    "fig18": ("paraboloid", "inputs", "Fig. 18 - Control inputs, eq. (91)"),
    "fig19": ("paraboloid", "tilts", "Fig. 19 - Tilt angles, eq. (91)"),
}
ITEMS: dict[str, str] = {
    **{k: v[2] for k, v in FIGURES.items()},
    "table4": "Table 4 - integrals over the eq. (91) flight, ours beside the paper's "
              "(also with bounded commands)",
}


def parse_only(values: list[str] | None) -> list[str]:
    """``--only table4,12 --only fig15`` -> ``['table4', 'fig12', 'fig15']`` (checked)."""
    if not values:
        return list(ITEMS)
    out: list[str] = []
    if not any(part.strip() for v in values for part in v.split(",")):
        raise ConfigError("--only: no item given; see 'birotor reproduce --list'")
    for v in values:
        for part in v.split(","):
            p = part.strip().lower().replace(" ", "")
            if not p:
                continue
            if p.isdigit():
                p = f"fig{p}"
            p = p.replace("figure", "fig").replace("fig.", "fig")
            if p not in ITEMS:
                from birotor.config import suggest

                raise ConfigError(f"--only: unknown item {part!r}{suggest(p, ITEMS)}; "
                                  f"see 'birotor reproduce --list'")
            if p not in out:
                out.append(p)
    return out


def needed_runs(items: list[str]) -> list[tuple[str, str, str]]:
    """``(scenario, variant, controller)`` triples the items need, in a stable order."""
    runs: list[tuple[str, str, str]] = []
    for it in items:
        if it == "table4":
            new = [("paraboloid", "strict", c) for c in CONTROLLERS]
            new += [("paraboloid", "bounded", c) for c in CONTROLLERS]
        else:
            sc = FIGURES[it][0]
            new = [(sc, "strict", c) for c in SCENARIOS[sc][1]]
            # bounded runs too, drawn for the controllers whose strict run stops early
            new += [(sc, "bounded", c) for c in SCENARIOS[sc][1] if c != "cbfl"]
        runs += [r for r in new if r not in runs]
    return runs


class Progress:
    """A minimal progress bar on stderr (a line per step when stderr is not a terminal)."""

    def __init__(self, total: int, enabled: bool = True) -> None:
        self.total, self.done, self.enabled = total, 0, enabled
        self.tty = sys.stderr.isatty()
        self.t0 = time.perf_counter()

    def step(self, label: str) -> None:
        if not self.enabled:
            return
        width = 30
        fill = int(width * self.done / max(self.total, 1))
        bar = "#" * fill + "-" * (width - fill)
        msg = f"[{bar}] {self.done}/{self.total} {time.perf_counter() - self.t0:5.1f}s {label}"
        if self.tty:
            sys.stderr.write("\r" + msg.ljust(100))
        else:
            sys.stderr.write(msg + "\n")
        sys.stderr.flush()

    def advance(self, label: str) -> None:
        self.done += 1
        self.step(label)

    def close(self) -> None:
        if self.enabled and self.tty:
            sys.stderr.write("\n")


def run_spec(scenario: str, variant: str, controller: str) -> RunSpec:
    traj = SCENARIOS[scenario][0]
    sections: dict[str, Any] = {"trajectory": dict(traj), "sim": {"duration": 50.0, "log_every": 10}}
    if variant == "bounded":
        sections["controller"] = dict(BOUNDED)
    return resolve(sections, controller=controller, source=f"reproduce {scenario}/{variant}")


def reproduce(out: Path, items: list[str], progress: bool = True) -> dict[str, Any]:
    """Run what ``items`` need and write their outputs into ``out``; returns a summary."""
    from birotor.report import figures as F
    from birotor.report.html import write_report
    from birotor.report.table4 import table4_rows, write_table4

    t_start = time.perf_counter()
    todo = needed_runs(items)
    n_fig = sum(1 for it in items if it in FIGURES)
    bar = Progress(len(todo) + n_fig + 1, progress)
    results: dict[tuple[str, str, str], tuple[RunSpec, Result]] = {}
    for sc, var, c in todo:
        bar.step(f"simulating {c} on {sc} ({var})")
        spec = run_spec(sc, var, c)
        t0 = time.perf_counter()
        res = simulate(spec.controller, spec.trajectory, spec.sim, spec.vehicle)
        write_outputs(out / "runs" / f"{sc}-{var}-{c}", spec, res,
                      {"simulate_s": time.perf_counter() - t0}, argv=["reproduce"])
        results[(sc, var, c)] = (spec, res)
        bar.advance(f"{c} on {sc} ({var}): {res.status_enum().name.lower()}")

    fig_files: dict[str, list[Path]] = {}
    for it in items:
        if it not in FIGURES:
            continue
        sc, kind, title = FIGURES[it]
        runs = {c: results[(sc, "strict", c)][1] for c in SCENARIOS[sc][1]}
        for c in SCENARIOS[sc][1]:
            if runs[c].status_enum().failed and (sc, "bounded", c) in results:
                runs[f"{c} (bounded)"] = results[(sc, "bounded", c)][1]
        fig_files[it] = F.save(F.KINDS[kind](runs, title), out / "figures", it)
        bar.advance(f"{it}")

    summary_runs = {
        f"{sc}-{var}-{c}": {**status_dict(res), "metrics": {k: float(v) for k, v in res.metrics.items()}}
        for (sc, var, c), (_, res) in results.items()
    }
    rows = None
    if "table4" in items:
        tab: dict[str, dict[str, Any]] = {}
        for (sc, var, c), (_, res) in results.items():
            if sc == "paraboloid":
                tab.setdefault(var, {})[c] = {**status_dict(res), "metrics": res.metrics}
        rows = table4_rows(tab)
        write_table4(rows, out, ("strict", "bounded"))
    summary = {
        "items": items, "runs": summary_runs, "versions": versions(),
        "configs": {f"{sc}-{var}-{c}": spec.to_dict() for (sc, var, c), (spec, _) in results.items()},
        "figures": {k: [str(p.relative_to(out)) for p in v] for k, v in fig_files.items()},
        "elapsed_s": time.perf_counter() - t_start,
    }
    write_report(out / "report.html", summary, rows, fig_files, results)
    summary["elapsed_s"] = time.perf_counter() - t_start
    (out / "reproduce.json").write_text(dump_json(summary))
    bar.advance("report.html")
    bar.close()
    return summary


def cmd_reproduce(args: argparse.Namespace) -> int:
    """Entry point of ``birotor reproduce``."""
    if args.list:
        for k, v in ITEMS.items():
            print(f"{k:8s} {v}")
        return 0
    items = parse_only(args.only)
    out = prepare_out(args.out)
    from birotor.cli import _enable_compile_cache

    _enable_compile_cache()
    summary = reproduce(out, items, progress=not args.quiet)
    if not args.quiet:
        failed = [k for k, r in summary["runs"].items() if r["failed"]]
        print(f"reproduced {', '.join(items)} in {summary['elapsed_s']:.0f} s -> {out / 'report.html'}")
        if failed:
            print(f"runs that stopped early (reported, not errors): {', '.join(failed)}")
    return 0


__all__ = ["BOUNDED", "FIGURES", "ITEMS", "SCENARIOS", "cmd_reproduce", "reproduce"]
