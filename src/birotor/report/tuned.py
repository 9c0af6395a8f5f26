"""The fair comparison: FL, BS and CBFL each tuned on the same objective (``birotor tune``).

The tuned gains ship with the package (``birotor/data/tuned/<scenario>-<controller>.toml``,
each a ``gains.toml`` written by ``birotor tune``, the exact command in its comment lines), so
``birotor reproduce`` flies them without tuning; ``reproduce --retune`` runs those commands
again and flies what they give.  Every controller is tuned from the paper's gains (ours for FL,
``docs/controllers.md``), from the paper's initial state, on the default objective
(``docs/tuning.md``), on the Table 1 vehicle without limits: the same conditions for the three.

The table (``tuned.md``, ``tuned.csv``) sets each controller's tuned run beside its run with the
paper's gains and the bounded variant; the spread is that of the tuned gains on vehicles drawn
from ``birotor/data/example_uncertainty.toml`` (:data:`SPREAD_RUNS` runs, seed 0).
"""

from __future__ import annotations

import csv
import math
import shlex
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from birotor.report.items import CONTROLLERS

#: The scenarios tuned: the circle of eq. (90) and the paraboloid-hyperbolic path of eq. (91).
TUNED_SCENARIOS = ("circle", "paraboloid")
#: Vehicles drawn for the spread of the tuned gains.
SPREAD_RUNS = 20
#: The folder of the shipped tuned gains.
SHIPPED = Path(__file__).resolve().parent.parent / "data" / "tuned"
#: The quantities of the table: metric key, label.
QUANTITIES = (("int_e_sq", "∫e² (m² s)"), ("int_u1_sq", "∫u1² (N² s)"), ("int_u2_sq", "∫u2² (N² s)"),
              ("rms_position_error", "RMS error (m)"), ("final_position_error", "final error (m)"))
VARIANTS = ("strict", "bounded", "tuned")
VARIANT_TITLES = {"strict": "paper's gains", "bounded": "paper's gains, bounded", "tuned": "tuned"}


def gains_file(scenario: str, controller: str, folder: Path | None = None) -> Path:
    """The ``gains.toml`` of a tuned controller: shipped, or in ``folder/<sc>-<c>/`` (retuned)."""
    if folder is None:
        return SHIPPED / f"{scenario}-{controller}.toml"
    return folder / f"{scenario}-{controller}" / "gains.toml"


def tuned_controller_table(scenario: str, controller: str, folder: Path | None = None) -> dict[str, Any]:
    """The ``[controller]`` table of a tuned controller (without its name)."""
    from birotor.config import ConfigError
    from birotor.experiment import load_config_file

    path = gains_file(scenario, controller, folder)
    table = dict(load_config_file(path).get("controller", {}))
    if table.pop("name", controller) != controller:
        raise ConfigError(f"{path}: its [controller] is not {controller}")
    return table


def tune_command(scenario: str, controller: str) -> list[str]:
    """The command that made the shipped gains (read from the file's comment lines)."""
    for line in gains_file(scenario, controller).read_text(encoding="utf-8").splitlines():
        if line.startswith("# command: "):
            return shlex.split(line[len("# command: "):])
    return ["birotor", "tune", "--controller", controller, "--trajectory", scenario]


def retune_argv(scenario: str, controller: str, folder: Path) -> list[str]:
    """The recorded command of a shipped tuning (without ``birotor``), into ``folder/<sc>-<c>``."""
    args = list(tune_command(scenario, controller)[1:])
    if "--out" in args:  # the recorded folder is replaced by ours
        i = args.index("--out")
        del args[i:i + 2]
    return [*args, "--out", str(folder / f"{scenario}-{controller}"), "--quiet"]


def retune(folder: Path, progress: Callable[[str], None] | None = None) -> None:
    """Run every shipped tuning command again (:func:`birotor.tuning.run`), its gains into
    ``folder/<sc>-<c>/``.  An error of a command is raised as it is (one line); its exit code 1
    (tuned gains that do not complete the flight) is not an error here: the table reports it."""
    from birotor.config import ConfigError
    from birotor.tuning import parse_command, run

    for sc in TUNED_SCENARIOS:
        for c in CONTROLLERS:
            argv = retune_argv(sc, c, folder)
            source = f"--retune: the command recorded in {gains_file(sc, c)}"
            if argv[:1] != ["tune"]:
                raise ConfigError(f"{source} is not a birotor tune command")
            run(parse_command(argv[1:], source), argv)
            if progress is not None:
                progress(f"tuned {c} on {sc}")


def spread(spec: Any, n: int = SPREAD_RUNS, seed: int = 0) -> dict[str, Any]:
    """The tuned gains on ``n`` drawn vehicles (the example uncertainty file): how many complete,
    and the 5 %, 50 % and 95 % quantiles of ∫e² over those that do."""
    import dataclasses

    from birotor.montecarlo import load_uncertainty
    from birotor.sim import simulate_batch, stack_vehicles

    unc = load_uncertainty(SHIPPED.parent / "example_uncertainty.toml", spec.vehicle)
    vehicles = []  # the first n valid draws
    for i in range(20 * n):
        v, _ = unc.vehicle(spec.vehicle, unc.draw(seed, i))
        if v is not None:
            vehicles.append(v)
        if len(vehicles) == n:
            break
    n = len(vehicles)
    cfg = dataclasses.replace(spec.sim, series="none", log_every=spec.sim.n_steps, unroll=1)
    res = simulate_batch(spec.controller, spec.trajectory, cfg, plants=stack_vehicles(vehicles),
                         x0=np.tile(np.asarray(spec.x0, dtype=float), (n, 1)))
    ok = np.array([not s.failed for s in res.statuses()])
    e2 = np.asarray(res.metrics["int_e_sq"], dtype=float)[ok]
    q = np.quantile(e2, [0.05, 0.5, 0.95]).tolist() if len(e2) else [math.nan] * 3
    return {"runs": n, "completed": int(ok.sum()), "int_e_sq_q05": q[0], "int_e_sq_q50": q[1],
            "int_e_sq_q95": q[2]}


def tuned_rows(results: dict[tuple[str, str, str], tuple[Any, Any]],
               spreads: dict[tuple[str, str], dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per scenario, controller and variant: status, end time, the quantities."""
    rows = []
    for sc in TUNED_SCENARIOS:
        for c in CONTROLLERS:
            for var in VARIANTS:
                if (sc, var, c) not in results:
                    continue
                res = results[(sc, var, c)][1]
                st = res.status_enum()
                row = {"scenario": sc, "controller": c, "variant": var, "status": str(st),
                       "completed": not st.failed, "end_time": float(res.end_time)}
                row.update({k: float(res.metrics[k]) for k, _ in QUANTITIES})
                if var == "tuned" and (sc, c) in spreads:
                    row.update({f"spread_{k}": v for k, v in spreads[(sc, c)].items()})
                rows.append(row)
    return rows


def _fmt(x: Any) -> str:
    if isinstance(x, float):
        if not math.isfinite(x):
            return "—"
        return f"{x:.4g}"
    return str(x)


def write_tuned(rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """``tuned.csv`` and ``tuned.md`` in ``out``."""
    from birotor.files import atomic_path, atomic_write_text

    cols = ["scenario", "controller", "variant", "status", "end_time", *(k for k, _ in QUANTITIES),
            "spread_runs", "spread_completed", "spread_int_e_sq_q05", "spread_int_e_sq_q50",
            "spread_int_e_sq_q95"]
    csv_path, md_path = out / "tuned.csv", out / "tuned.md"
    with atomic_path(csv_path) as tmp, tmp.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow([repr(r[k]) if isinstance(r.get(k), float) else r.get(k, "") for k in cols])
    md = ["# Each controller at its best: tuned gains against the paper's", "",
          "| path | controller | gains | status | " + " | ".join(lab for _, lab in QUANTITIES)
          + " | drawn vehicles: completed, ∫e² 5-50-95 % |",
          "|---|---|---|---|" + "---|" * len(QUANTITIES) + "---|"]
    for r in rows:
        sp = (f"{r['spread_completed']}/{r['spread_runs']}, {_fmt(r['spread_int_e_sq_q05'])} - "
              f"{_fmt(r['spread_int_e_sq_q50'])} - {_fmt(r['spread_int_e_sq_q95'])}"
              if "spread_runs" in r else "")
        status = r["status"] if r["completed"] else f"{r['status']} at {r['end_time']:.3g} s"
        md.append(f"| {r['scenario']} | {r['controller']} | {VARIANT_TITLES[r['variant']]} | {status} | "
                  + " | ".join(_fmt(r[k]) for k, _ in QUANTITIES) + f" | {sp} |")
    atomic_write_text(md_path, "\n".join(md) + "\n")
    return [md_path, csv_path]


def verdict(rows: list[dict[str, Any]]) -> list[str]:
    """Sentences (plain text) on whether CBFL tracks best once every controller is tuned, and how
    firmly (the spread over the drawn vehicles); every run of this item flies the paper's model
    (the exact physics: :mod:`birotor.report.exact`)."""
    out = []
    for sc in TUNED_SCENARIOS:
        tuned = {r["controller"]: r for r in rows if r["scenario"] == sc and r["variant"] == "tuned"}
        if len(tuned) < len(CONTROLLERS):
            continue
        done = {c: r for c, r in tuned.items() if r["completed"]}
        if not done:
            out.append(f"On the {sc} (on the paper's model), no tuned controller completes the flight.")
            continue
        order = sorted(done, key=lambda c: done[c]["int_e_sq"])
        best = order[0]
        rank = ", ".join(f"{c} {done[c]['int_e_sq']:.4g}" for c in order)
        failed = [c for c in tuned if c not in done]
        s = f"On the {sc} (on the paper's model), tuned, the ∫e² ranking is {rank} m² s"
        s += f" ({', '.join(failed)}: does not complete)" if failed else ""
        holds = best == "cbfl"
        s += ": the paper's conclusion (CBFL tracks best) " + ("holds" if holds else "does not hold")
        if len(order) > 1:
            a, b = done[order[0]], done[order[1]]
            if "spread_int_e_sq_q95" in a and "spread_int_e_sq_q05" in b:
                firm = a["spread_int_e_sq_q95"] < b["spread_int_e_sq_q05"]
                s += (f"; on the drawn vehicles the 95 % quantile of {order[0]} "
                      f"({a['spread_int_e_sq_q95']:.4g}) is {'below' if firm else 'not below'} the 5 % "
                      f"quantile of {order[1]} ({b['spread_int_e_sq_q05']:.4g}), so the ranking is "
                      + ("firm" if firm else "within the spread"))
        drawn = [f"{c} {r['spread_completed']}/{r['spread_runs']}" for c, r in tuned.items()
                 if "spread_runs" in r]
        if drawn:
            s += (". The tuned gains complete only some of the drawn vehicles (" + ", ".join(drawn)
                  + "): tuned on the nominal vehicle they sit near the edge of what flies")
        out.append(s + ".")
    return out


def tuned_figure(results: dict[tuple[str, str, str], tuple[Any, Any]]) -> Any:
    """Distance to the reference of the tuned runs (solid) and the paper's gains (dashed); a run
    that stops early ends in a cross and says when in the legend.  The time axis is logarithmic
    from 10 ms, so a run that stops within the first second is seen beside 50 s flights."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(TUNED_SCENARIOS), figsize=(5.5 * len(TUNED_SCENARIOS), 4.6),
                             sharey=True, squeeze=False)
    axes = axes[0]
    colors = {"cbfl": "C0", "bs": "C1", "fl": "C2"}
    for ax, sc in zip(axes, TUNED_SCENARIOS, strict=True):
        for c in CONTROLLERS:
            for var, ls in (("tuned", "-"), ("strict", "--")):
                if (sc, var, c) not in results:
                    continue
                res = results[(sc, var, c)][1]
                m = np.asarray(res.valid)
                t = np.asarray(res.t)[m]
                err = np.maximum(np.asarray(res.position_error)[m], 1e-6)
                st = res.status_enum()
                label = f"{c.upper()} {VARIANT_TITLES[var]}"
                if st.failed:
                    label += f" ({st}, t = {float(res.end_time):.2g} s)"
                keep = t >= 0.01  # the log time axis starts at 10 ms
                ax.loglog(t[keep], err[keep], ls, color=colors[c], lw=1.2, label=label)
                if st.failed and t.size:
                    ax.plot(t[-1], err[-1], "x", color=colors[c], ms=8, mew=2)
        ax.set_title({"circle": "circle, eq. (90)", "paraboloid": "paraboloid-hyperbolic, eq. (91)"}[sc])
        ax.set_xlabel("t [s]")
        ax.set_xlim(0.01, None)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="lower left")
    axes[0].set_ylabel("|p - p_r| [m]")
    fig.suptitle("Tuned gains (solid) against the paper's (dashed); × where a run stopped")
    fig.tight_layout()
    return fig
