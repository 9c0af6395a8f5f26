"""The verdict on the exact physics: every controller variant on the paper's model, the exact
rigid body and (briefly) MuJoCo, from the level start and from the hover trim.

The paper's reproduction (Table 4, Fig. 10-19, the ``tuned`` item) flies the paper's model
(eq. 29) from rest, level, at the origin.  This item (``exact``) flies the same scenarios
(eq. 89, 90, 91, 50 s at 1 kHz) with every controller variant of :data:`VARIANTS` on the plants
of :data:`PLANTS` and from both starts of :data:`STARTS`:

* ``rest-level``: the paper's start, at rest, level (not an equilibrium of Table 1's vehicle,
  which hovers pitched by -14.0 deg: ``docs/trim-and-lqr.md``);
* ``trim``: the hover trim of the vehicle on the run's plant, at rest at the origin
  (:func:`birotor.experiment.initial_state`, ``[initial] start = "trim"``).

Each row of the table (``exact.md``, ``exact.csv``) holds the run's status, the reason it
ended, its end time, the Table 4 integrals (``Result.metrics``) and the largest residual of the
algebraic loop (``loop_residual``, decision (a) of ``docs/controllers.md``) over the run's
valid logged rows, beside the controller's ``loop_tol``.  Every control step is logged
(:data:`LOG_EVERY`), so that maximum is over every step the run flew.

The two starts of one (plant, path, variant) are two :func:`~birotor.sim.simulate` calls of the
same controller, reference and settings: the second reuses the first one's compiled flight
(the initial state is data), which costs less than a two-run :func:`~birotor.sim.simulate_batch`
(padded to eight runs, and compiled for a ``vmap``).
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from birotor.report.items import BOUNDED, SCENARIOS


class Variant(NamedTuple):
    """A controller variant: the registered controller and its ``[controller]`` options; with
    ``tuned``, the shipped tuned gains of the path (``birotor/data/tuned``) beside them, and
    the variant is flown only on the paths that have them."""

    controller: str
    params: dict[str, Any]
    tuned: bool = False


#: Every controller variant flown: name -> (controller, options).  One line per variant; the
#: options are ``[controller]`` keys (docs/controllers.md).  ``bounded``: the command limits of
#: the paper's reproduction; ``exact``: the exact rigid-body attitude inversion.
VARIANTS: dict[str, Variant] = {
    "cbfl": Variant("cbfl", {}),
    "cbfl bounded": Variant("cbfl", dict(BOUNDED)),
    "cbfl exact": Variant("cbfl", {"model": "exact"}),
    "cbfl exact bounded": Variant("cbfl", {"model": "exact", **BOUNDED}),
    "cbfl tuned": Variant("cbfl", {}, tuned=True),
    "bs": Variant("bs", {}),
    "bs bounded": Variant("bs", dict(BOUNDED)),
    "bs exact": Variant("bs", {"model": "exact"}),
    "bs exact bounded": Variant("bs", {"model": "exact", **BOUNDED}),
    "bs tuned": Variant("bs", {}, tuned=True),
    "fl": Variant("fl", {}),
    "fl bounded": Variant("fl", dict(BOUNDED)),
    "fl exact": Variant("fl", {"model": "exact"}),
    "fl exact bounded": Variant("fl", {"model": "exact", **BOUNDED}),
    "fl tuned": Variant("fl", {}, tuned=True),
    "lqr": Variant("lqr", {}),
}
#: plant -> the scenarios (:data:`birotor.report.items.SCENARIOS`) flown on it and the length of
#: each flight (s; ``None``: the reproduction's duration, 50 s).  MuJoCo is the rigid body again
#: (they agree to 1e-12 m over 50 s, docs/validation.md) at ten times its cost: a short check.
PLANTS: dict[str, tuple[tuple[str, ...], float | None]] = {
    "paper": (("cosim", "circle", "paraboloid"), None),
    "rigid": (("cosim", "circle", "paraboloid"), None),
    "mujoco": (("cosim",), 10.0),
}
#: The items of ``birotor reproduce`` that fly this table, each on one plant (``--only exact``
#: flies the rigid body alone; each part costs minutes, mostly compiling: :func:`fly`).
ITEM_PLANTS: dict[str, str] = {"exact": "rigid", "exact-paper": "paper", "exact-mujoco": "mujoco"}
STARTS = ("rest-level", "trim")
#: Every control step is logged, so the largest loop residual is over every step flown.
LOG_EVERY = 1
#: The metrics of the table: key, label.
QUANTITIES = (("int_e_sq", "∫e² (m² s)"), ("int_ex_sq", "∫e_x²"), ("int_ey_sq", "∫e_y²"),
              ("int_ez_sq", "∫e_z²"), ("int_u1_sq", "∫u1² (N² s)"), ("int_u2_sq", "∫u2² (N² s)"),
              ("final_position_error", "final error (m)"))
SCENARIO_TITLES = {"cosim": "eq. (89)", "circle": "eq. (90)", "paraboloid": "eq. (91)"}
PLANT_TITLES = {"paper": "the paper's model (eq. 29)", "rigid": "the exact rigid body",
                "mujoco": "MuJoCo"}
COLUMNS = ("plant", "scenario", "variant", "controller", "options", "start", "duration", "status",
           "completed", "end_time", "reason", *(k for k, _ in QUANTITIES), "rms_position_error",
           "max_loop_residual", "loop_tol")


def groups(plants: dict[str, tuple[tuple[str, ...], float | None]] | None = None,
           variants: dict[str, Variant] | None = None) -> list[tuple[str, str, str]]:
    """The ``(plant, scenario, variant)`` triples flown (each from every start), in order."""
    from birotor.report.tuned import TUNED_SCENARIOS

    plants = PLANTS if plants is None else plants
    variants = VARIANTS if variants is None else variants
    return [(p, sc, v) for p, (scs, _) in plants.items() for sc in scs for v, var in variants.items()
            if not var.tuned or sc in TUNED_SCENARIOS]


def controller_table(scenario: str, variant: Variant, tuned_dir: Path | None = None) -> dict[str, Any]:
    """The ``[controller]`` table of a variant on a path (its name included)."""
    table: dict[str, Any] = {"name": variant.controller}
    if variant.tuned:
        from birotor.report.tuned import tuned_controller_table

        table.update(tuned_controller_table(scenario, variant.controller, tuned_dir))
    table.update(variant.params)
    return table


def group_spec(plant: str, scenario: str, variant: Variant, duration: float,
               tuned_dir: Path | None = None) -> Any:
    """The resolved run of a (plant, path, variant) from the level start."""
    from birotor.experiment import resolve

    sections: dict[str, Any] = {
        "plant": {"name": plant}, "trajectory": dict(SCENARIOS[scenario][0]),
        "controller": controller_table(scenario, variant, tuned_dir),
        "sim": {"duration": duration, "log_every": LOG_EVERY, "unroll": 1},
    }
    return resolve(sections, source=f"reproduce exact {plant}/{scenario}/{variant.controller}")


def start_state(spec: Any, start: str) -> np.ndarray:
    """The initial state of ``start`` on the spec's plant, as ``[initial] start`` makes it."""
    from birotor.experiment import initial_state

    return np.asarray(initial_state({"start": start}, spec.the_plant, f"start {start}")[0], dtype=float)


def max_loop_residual(res: Any) -> float:
    """The largest ``loop_residual`` over the valid logged rows (NaN without any, or for a
    controller that has no algebraic loop)."""
    r = res.info.get("loop_residual")
    if r is None:
        return math.nan
    r = np.asarray(r, dtype=float)[np.asarray(res.valid, dtype=bool)]
    return float(np.max(r)) if r.size else math.nan


def row(plant: str, scenario: str, name: str, variant: Variant, spec: Any, start: str,
        res: Any) -> dict[str, Any]:
    """One row of the table."""
    st = res.status_enum()
    out: dict[str, Any] = {
        "plant": plant, "scenario": scenario, "variant": name, "controller": spec.controller_name,
        "options": json.dumps({**variant.params, **({"gains": "tuned"} if variant.tuned else {})},
                              sort_keys=True),
        "start": start, "duration": float(spec.sim.duration), "status": str(st),
        "completed": not st.failed, "end_time": float(res.end_time), "reason": res.reason(),
    }
    out.update({k: float(res.metrics[k]) for k, _ in QUANTITIES})
    out["rms_position_error"] = float(res.metrics["rms_position_error"])
    out["max_loop_residual"] = max_loop_residual(res)
    out["loop_tol"] = float(getattr(spec.controller.gains, "loop_tol", math.nan))
    return out


def fly_group(plant: str, scenario: str, name: str, variant: Variant, duration: float,
              tuned_dir: Path | None = None) -> list[dict[str, Any]]:
    """Fly one (plant, path, variant) from every start: its rows.  The starts are separate
    :func:`~birotor.sim.simulate` calls of one spec (the second reuses the compiled flight)."""
    from birotor.sim import simulate

    spec = group_spec(plant, scenario, variant, duration, tuned_dir)
    rows = []
    for start in STARTS:
        res = simulate(spec.controller, spec.trajectory, spec.sim, spec.the_plant, start_state(spec, start))
        rows.append(row(plant, scenario, name, variant, spec, start, res))
    return rows


def fly(duration: float = 50.0, plants: dict[str, tuple[tuple[str, ...], float | None]] | None = None,
        variants: dict[str, Variant] | None = None, tuned_dir: Path | None = None,
        progress: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """Fly every (plant, path, variant) from every start: the rows of the table, in the order of
    :func:`groups`.  A plant's own duration is capped by ``duration`` (so a short reproduction
    stays short).

    Compiling is most of the cost: about 7 s a (plant, path, variant) on one core, 7 s more to
    replay the last step of a run that failed, against about 2.5 s to fly 50 s.  Two worker
    processes were measured on two cores and gave 12 %, since one process already keeps 1.5
    cores busy while XLA compiles: not worth a process pool."""
    plants = PLANTS if plants is None else plants
    variants = VARIANTS if variants is None else variants
    rows = []
    for plant, sc, name in groups(plants, variants):
        own = plants[plant][1]
        rs = fly_group(plant, sc, name, variants[name], duration if own is None else min(own, duration),
                       tuned_dir)
        rows += rs
        if progress is not None:
            progress(f"exact: {name} on {sc} ({plant}): {sum(r['completed'] for r in rs)}/{len(rs)} complete")
    return rows


def loop_residual_violations(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows whose largest loop residual over valid rows exceeds the controller's
    ``loop_tol`` (none, by the cascade's check: a step whose loop is unsolved ends the run)."""
    return [r for r in rows if math.isfinite(r["loop_tol"]) and math.isfinite(r["max_loop_residual"])
            and r["max_loop_residual"] > r["loop_tol"]]


def _fmt(x: Any) -> str:
    if isinstance(x, float):
        return "—" if not math.isfinite(x) else f"{x:.4g}"
    return str(x)


def status_text(r: dict[str, Any]) -> str:
    """``ok``, or ``singular at 1.16 s``."""
    return r["status"] if r["completed"] else f"{r['status']} at {r['end_time']:.4g} s"


def write_exact(rows: list[dict[str, Any]], out: Path, verdict: list[str] | None = None) -> list[Path]:
    """``exact.csv`` (every column, every row) and ``exact.md`` (a table per plant) in ``out``."""
    from birotor.files import atomic_path, atomic_write_text

    csv_path, md_path = out / "exact.csv", out / "exact.md"
    with atomic_path(csv_path) as tmp, tmp.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow([repr(r[k]) if isinstance(r[k], float) else r[k] for k in COLUMNS])
    md = ["# The verdict on the exact physics", "",
          "Every controller variant on each plant, from the level start (`rest-level`, the paper's) "
          "and from the hover trim (`trim`), at 1 kHz. Each table holds on the plant it names.", ""]
    md += [f"- {line}" for line in verdict or []]
    variants = {r["variant"]: (r["controller"], r["options"]) for r in rows}
    md += ["", "Variants (controller, `[controller]` options): " + "; ".join(
        f"`{n}` = {c} `{o}`" for n, (c, o) in variants.items()) + ".", ""]
    for plant in dict.fromkeys(r["plant"] for r in rows):
        prow = [r for r in rows if r["plant"] == plant]
        md += [f"## On {PLANT_TITLES.get(plant, plant)} (`{plant}`), {_fmt(prow[0]['duration'])} s", "",
               "| path | variant | start | status | " + " | ".join(lab for _, lab in QUANTITIES)
               + " | max loop residual (N) | reason |",
               "|---|---|---|---|" + "---|" * len(QUANTITIES) + "---|---|"]
        for r in prow:
            reason = "" if r["completed"] else r["reason"].replace("|", "\\|")
            md.append(f"| {SCENARIO_TITLES.get(r['scenario'], r['scenario'])} | {r['variant']} | "
                      f"{r['start']} | {status_text(r)} | "
                      + " | ".join(_fmt(r[k]) for k, _ in QUANTITIES)
                      + f" | {_fmt(r['max_loop_residual'])} | {reason} |")
        md.append("")
    atomic_write_text(md_path, "\n".join(md))
    return [md_path, csv_path]


def _best(rows: list[dict[str, Any]]) -> tuple[str, float] | None:
    done = [r for r in rows if r["completed"]]
    if not done:
        return None
    b = min(done, key=lambda r: r["int_e_sq"])
    return b["variant"], b["int_e_sq"]


def verdict(rows: list[dict[str, Any]]) -> list[str]:
    """Sentences (plain text), each naming the plant it holds on."""
    out = []
    for plant in dict.fromkeys(r["plant"] for r in rows):
        for sc in dict.fromkeys(r["scenario"] for r in rows if r["plant"] == plant):
            here = [r for r in rows if r["plant"] == plant and r["scenario"] == sc]
            dur = _fmt(here[0]["duration"])
            parts = []
            for start in STARTS:
                rs = [r for r in here if r["start"] == start]
                done = [r["variant"] for r in rs if r["completed"]]
                best = _best(rs)
                s = f"from {start} {len(done)} of {len(rs)} complete"
                if best is not None:
                    s += f", the smallest ∫e² is {best[0]}'s ({best[1]:.4g} m² s)"
                parts.append(s)
            failed_both = [v for v in dict.fromkeys(r["variant"] for r in here)
                           if not any(r["completed"] for r in here if r["variant"] == v)]
            s = (f"On {PLANT_TITLES.get(plant, plant)} ({plant}), {SCENARIO_TITLES.get(sc, sc)}, "
                 f"{dur} s: " + "; ".join(parts))
            if failed_both:
                s += f". Complete from neither start: {', '.join(failed_both)}"
            out.append(s + ".")
    return out


def selected_plants(items: list[str]) -> dict[str, tuple[tuple[str, ...], float | None]]:
    """The plants of :data:`PLANTS` that the items of :data:`ITEM_PLANTS` among ``items`` fly."""
    chosen = {ITEM_PLANTS[it] for it in items if it in ITEM_PLANTS}
    return {p: v for p, v in PLANTS.items() if p in chosen}


def run_item(out: Path, duration: float, items: list[str], tuned_dir: Path | None = None,
             progress: Callable[[str], None] | None = None) -> tuple[dict[str, Any], list[Path]]:
    """Fly the plants the ``items`` select and write their table: the summary (rows, verdict,
    wall time) and the files."""
    t0 = time.perf_counter()
    plants = selected_plants(items)
    rows = fly(duration, plants=plants, tuned_dir=tuned_dir, progress=progress)
    v = verdict(rows)
    files = write_exact(rows, out, v)
    return {"rows": rows, "verdict": v, "elapsed_s": time.perf_counter() - t0,
            "plants": {p: {"scenarios": list(scs), "duration": duration if d is None else min(d, duration)}
                       for p, (scs, d) in plants.items()},
            "variants": {n: {"controller": v.controller, "options": v.params, "tuned": v.tuned}
                         for n, v in VARIANTS.items()},
            "loop_residual_violations": len(loop_residual_violations(rows))}, files
