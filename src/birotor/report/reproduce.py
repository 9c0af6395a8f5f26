"""``birotor reproduce``: the paper's comparison of its three controllers, with one command.

Runs the scenarios of section 5 (from rest at the origin, 50 s at 1 kHz, the paper's gains),
writes the figures (Fig. 7, 10-19) as PNG and SVG, Table 4 as ``table4.md``/``table4.csv`` with
our values beside the paper's, every run's own output folder (``runs/``), the validation of
section 5.1-5.2 against an exact rigid body and MuJoCo (``validation/``, see
:mod:`birotor.validation`), the three controllers with tuned gains (``tuned.md``, see
:mod:`birotor.report.tuned`), every controller variant on the rigid body (items ``exact``;
``exact-paper`` and ``exact-mujoco`` on the other plants) from the level start and the hover trim
(``exact.md``, see :mod:`birotor.report.exact`), an animation of CBFL on eq. (90)
(``animation.mp4``), and one self-contained ``report.html``.

The output folder holds one *generation* of results at a time, described by ``manifest.json``:

* At the start, ``manifest.json`` is (atomically) rewritten with ``"status": "incomplete"``,
  then the files of the previous generation are **removed** (we remove, we do not move aside):
  every file listed by the previous manifest, and every name a reproduction can write
  (``report.html``, ``reproduce.json``, ``table4.*``, ``tuned.*``, ``exact.*``, ``animation.mp4``,
  ``figures/<item>.*``, the ``runs/<scenario>-<variant>-<controller>/`` folders,
  ``validation/``, ``tuned-gains/`` and leftover temporary files).  Other
  files in the folder are left alone (and are not in the manifest).
* Each file is written under a temporary name in its own folder and moved onto its name with
  ``os.replace``, so no file is ever seen half written (the ``runs/`` folders are written by
  :func:`birotor.experiment.write_outputs`; they belong to the generation all the same).
* Last, ``manifest.json`` is rewritten with ``"status": "complete"``, the items, and every file
  of the generation with its size and sha256.  A folder whose manifest does not say
  ``complete`` (an interrupted run) is not a valid reproduction.
"""

from __future__ import annotations

import contextlib
import hashlib
import time
from pathlib import Path
from typing import Any

from birotor import outdir
from birotor.config import ConfigError
from birotor.experiment import (
    RunSpec,
    dump_json,
    resolve,
    status_dict,
    versions,
    write_outputs,
)
from birotor.files import atomic_path, atomic_write_text
from birotor.progress import Progress
from birotor.report.compare import COMPARE_DIR
from birotor.report.items import ANIMATION, BOUNDED, CONTROLLERS, FIGURES, ITEMS, OPT_IN, SCENARIOS
from birotor.sim import Result, simulate

#: Length of every flight [s] (the paper's 50 s; tests shorten it).
DURATION = 50.0
MANIFEST = "manifest.json"
#: Files of the top folder a reproduction writes (besides ``figures/`` and ``runs/``).
TOP_FILES = ("report.html", "reproduce.json", "table4.md", "table4.csv", "animation.mp4", "tuned.md",
             "tuned.csv", "exact.md", "exact.csv")
#: The folder ``--retune`` writes the tuning runs into (``<scenario>-<controller>/``).
RETUNE_DIR = "tuned-gains"
#: The folder of the validation item (``birotor validate``'s outputs).
VALIDATION_DIR = "validation"
FIGURE_EXTS = ("png", "svg")


def run_names() -> list[str]:
    """Every ``runs/`` subfolder name a reproduction can write."""
    return [f"{sc}-{var}-{c}" for sc, (_, ctrls, _) in SCENARIOS.items()
            for var in ("strict", "bounded", "tuned") for c in ctrls]


def read_manifest(out: Path) -> dict[str, Any] | None:
    """The folder's manifest, or None when it has none (or an unreadable one)."""
    import json

    try:
        m = json.loads((out / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return m if isinstance(m, dict) else None


def _write_manifest(out: Path, status: str, items: list[str], files: list[str]) -> None:
    entries = []
    for rel in sorted(files):
        data = (out / rel).read_bytes()
        entries.append({"path": rel, "size": len(data), "sha256": hashlib.sha256(data).hexdigest()})
    atomic_write_text(out / MANIFEST, dump_json({
        "status": status, "items": items, "files": entries,
        "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "versions": versions(),
    }))


def begin_generation(out: Path, items: list[str]) -> None:
    """Mark ``out`` incomplete, then remove the previous generation's files (module docstring).

    Nothing is followed through a symbolic link (:mod:`birotor.outdir`): a listed file whose
    folder is a link is left alone, and a link where a reproduction writes a folder
    (``figures/``, ``runs/``) is refused before anything is removed.
    """
    for d in ("figures", "runs"):
        outdir.inside(out, f"{d}/_")  # the one-line error naming a link there
    old = read_manifest(out) or {}
    _write_manifest(out, "incomplete", items, [])
    doomed: list[str] = list(TOP_FILES)
    for e in old.get("files", []) if isinstance(old.get("files"), list) else []:
        rel = e.get("path", "") if isinstance(e, dict) else ""
        if isinstance(rel, str) and rel and Path(rel).name != MANIFEST:
            doomed.append(rel)
    doomed += [f"figures/{it}.{ext}" for it in (*FIGURES, "tuned") for ext in FIGURE_EXTS]
    for d in (out, out / "figures"):
        if d.is_dir() and not d.is_symlink():
            doomed += [p.relative_to(out).as_posix() for p in d.iterdir()
                       if p.name.startswith(".") and p.name.endswith(".tmp")]
    for rel in doomed:
        # a name the file system refuses cannot be a file of ours: nothing to remove
        with contextlib.suppress(OSError, ValueError):
            outdir.remove(out, rel)
    for name in run_names():
        outdir.remove_tree(out, f"runs/{name}")
    for d in (VALIDATION_DIR, RETUNE_DIR, COMPARE_DIR):
        outdir.remove_tree(out, d)
    # folders left empty by an older generation (a listed file in a subfolder, runs/, figures/)
    parents = set()
    for rel in doomed:
        try:
            parents |= {q.as_posix() for q in Path(rel).parents if q.parts}
        except (TypeError, ValueError):
            continue
    outdir.remove_empty_dirs(out, parents | {"runs"})


def finish_generation(out: Path, items: list[str], files: list[Path]) -> None:
    """Write the complete manifest, listing ``files`` (and everything under the runs written)."""
    rel: set[str] = set()
    for f in files:
        if f.is_dir():
            rel |= {p.relative_to(out).as_posix() for p in f.rglob("*") if p.is_file()}
        else:
            rel.add(f.relative_to(out).as_posix())
    _write_manifest(out, "complete", items, sorted(rel))


def parse_only(values: list[str] | None) -> list[str]:
    """``--only table4,12 --only fig15`` -> ``['table4', 'fig12', 'fig15']`` (checked); without
    ``--only``, every item but the opt-in ones (:data:`~birotor.report.items.OPT_IN`)."""
    if not values:
        return [k for k in ITEMS if k not in OPT_IN]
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
        elif it == "animation":
            new = [(ANIMATION[0], "strict", ANIMATION[1])]
        elif it in ("validation", "exact", "exact-paper", "exact-mujoco", "compare"):
            new = []  # their own runs (validation/runs/; the exact item keeps its table only)
        elif it == "tuned":
            from birotor.report.tuned import TUNED_SCENARIOS, VARIANTS

            new = [(sc, var, c) for sc in TUNED_SCENARIOS for c in CONTROLLERS for var in VARIANTS]
        else:
            sc = FIGURES[it][0]
            new = [(sc, "strict", c) for c in SCENARIOS[sc][1]]
            # bounded runs too, drawn for the controllers whose strict run stops early
            new += [(sc, "bounded", c) for c in SCENARIOS[sc][1] if c != "cbfl"]
        runs += [r for r in new if r not in runs]
    return runs


def run_spec(scenario: str, variant: str, controller: str, tuned_dir: Path | None = None) -> RunSpec:
    """A run of the reproduction: ``variant`` is ``strict`` (the paper's gains), ``bounded`` (with
    :data:`BOUNDED` command limits) or ``tuned`` (the shipped tuned gains, or those in
    ``tuned_dir``: :mod:`birotor.report.tuned`)."""
    traj = SCENARIOS[scenario][0]
    sections: dict[str, Any] = {"trajectory": dict(traj),
                                "sim": {"duration": DURATION, "log_every": 10}}
    if variant == "bounded":
        sections["controller"] = dict(BOUNDED)
    elif variant == "tuned":
        from birotor.report.tuned import tuned_controller_table

        sections["controller"] = tuned_controller_table(scenario, controller, tuned_dir)
    return resolve(sections, controller=controller, source=f"reproduce {scenario}/{variant}")


def reproduce(out: Path, items: list[str], progress: bool = True, retune: bool = False,
              recompute: bool = False) -> dict[str, Any]:
    """Run what ``items`` need and write their outputs into ``out``; returns a summary.

    ``retune``: the ``tuned`` item tunes its gains again (``birotor tune``, the commands
    recorded with the shipped gains, into ``out/tuned-gains/``) instead of flying the shipped ones.
    The folder is locked meanwhile (:func:`birotor.outdir.locked`: a second writer is refused).
    """
    with outdir.locked(out, "reproduce"):
        return _reproduce(out, items, progress, retune, recompute)


def _reproduce(out: Path, items: list[str], progress: bool, retune: bool, recompute: bool = False
               ) -> dict[str, Any]:
    from birotor import figures as F
    from birotor.report.html import write_report
    from birotor.report.table4 import table4_rows, write_table4

    if retune and "tuned" not in items:
        raise ConfigError("--retune re-tunes the gains of the 'tuned' item; add it (--only tuned)")
    if recompute and "compare" not in items:
        raise ConfigError("--recompute flies the 'compare' item again; add it (--only compare)")
    t_start = time.perf_counter()
    begin_generation(out, items)
    written: list[Path] = []
    todo = needed_runs(items)
    n_fig = sum(1 for it in items if it in FIGURES)
    from birotor.validation import STEPS as VALIDATION_STEPS

    n_extra = ("animation" in items) + VALIDATION_STEPS * ("validation" in items) + ("compare" in items)
    from birotor.report.tuned import TUNED_SCENARIOS

    n_tune = len(TUNED_SCENARIOS) * len(CONTROLLERS) if retune else 0
    n_extra += (1 + len(TUNED_SCENARIOS) * len(CONTROLLERS) + n_tune) if "tuned" in items else 0
    from birotor.report.exact import groups as exact_groups
    from birotor.report.exact import selected_plants

    exact_plants = selected_plants(items)
    n_extra += len(exact_groups(exact_plants)) if exact_plants else 0
    bar = Progress(len(todo) + n_fig + n_extra + 1, progress)
    tuned_dir = None
    if retune:
        from birotor.report.tuned import retune as run_retune

        tuned_dir = outdir.subdir(out, RETUNE_DIR)
        bar.step("tuning (birotor tune)")
        run_retune(tuned_dir, bar.advance)
        written.append(tuned_dir)
    results: dict[tuple[str, str, str], tuple[RunSpec, Result]] = {}
    for sc, var, c in todo:
        bar.step(f"simulating {c} on {sc} ({var})")
        spec = run_spec(sc, var, c, tuned_dir)
        t0 = time.perf_counter()
        res = simulate(spec.controller, spec.trajectory, spec.sim, spec.vehicle)
        written.append(write_outputs(outdir.subdir(out, f"runs/{sc}-{var}-{c}"), spec, res,
                                     {"simulate_s": time.perf_counter() - t0}, argv=["reproduce"]))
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
        fig_files[it] = F.save(F.KINDS[kind](runs, title), outdir.subdir(out, "figures"), it)
        written += fig_files[it]
        bar.advance(f"{it}")

    extra: dict[str, Any] = {}
    if "animation" in items:
        from birotor.viz import animate_run

        sc, c, fps, speed = ANIMATION
        bar.step("animation")
        info = animate_run(out / "runs" / f"{sc}-strict-{c}", out / "animation.mp4", fps=fps, speed=speed)
        written.append(info.path)
        extra["animation"] = {"file": info.path.relative_to(out).as_posix(), "frames": info.n_frames,
                              "fps": info.fps, "speed": info.speed, "run": f"{sc}-strict-{c}"}
        bar.advance("animation")
    if "validation" in items:
        from birotor.validation import validate

        vdir = outdir.subdir(out, VALIDATION_DIR)
        extra["validation"] = validate(vdir, duration=DURATION, progress=bar.advance)
        written.append(vdir)

    if "tuned" in items:
        from birotor.report import tuned as T

        spreads = {}
        for sc in T.TUNED_SCENARIOS:
            for c in CONTROLLERS:
                bar.step(f"tuned {c} on {sc}: drawn vehicles")
                spreads[(sc, c)] = T.spread(results[(sc, "tuned", c)][0], T.SPREAD_RUNS)
                bar.advance(f"tuned {c} on {sc}: {spreads[(sc, c)]['completed']} complete")
        tuned_rows = T.tuned_rows(results, spreads)
        written += T.write_tuned(tuned_rows, out)
        fig_files["tuned"] = F.save(T.tuned_figure(results), outdir.subdir(out, "figures"), "tuned")
        written += fig_files["tuned"]
        extra["tuned"] = {"rows": tuned_rows, "verdict": T.verdict(tuned_rows),
                          "gains": "retuned" if retune else "shipped",
                          "commands": {f"{sc}-{c}": T.tune_command(sc, c) for sc in T.TUNED_SCENARIOS
                                       for c in CONTROLLERS}}
        bar.advance("tuned table and figure")

    if exact_plants:
        from birotor.report.exact import run_item

        bar.step("exact: every controller variant on " + ", ".join(exact_plants))
        extra["exact"], files = run_item(out, DURATION, items, tuned_dir, bar.advance)
        written += files

    if "compare" in items:
        from birotor.report.compare import item as compare_item

        bar.step("compare: " + ("flying the comparison again (--recompute)" if recompute else
                                "the shipped verdict"))
        extra["compare"], files = compare_item(out, recompute, bar.advance)
        written += files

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
        written += write_table4(rows, out, ("strict", "bounded"))
    summary = {
        "items": items, "runs": summary_runs, "versions": versions(),
        "configs": {f"{sc}-{var}-{c}": spec.to_dict() for (sc, var, c), (spec, _) in results.items()},
        "figures": {k: [p.relative_to(out).as_posix() for p in v] for k, v in fig_files.items()},
        "elapsed_s": time.perf_counter() - t_start, **extra,
    }
    written.append(write_report(out / "report.html", summary, rows, fig_files, results))
    summary["elapsed_s"] = time.perf_counter() - t_start
    written.append(atomic_write_text(out / "reproduce.json", dump_json(summary)))
    finish_generation(out, items, written)  # last: the folder is complete from here on
    bar.advance("report.html")
    bar.close()
    return summary


__all__ = ["BOUNDED", "CONTROLLERS", "FIGURES", "ITEMS", "MANIFEST", "SCENARIOS", "atomic_path",
           "parse_only", "read_manifest", "reproduce"]
