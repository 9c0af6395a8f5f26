"""The verdict: every controller on the same held-out draws, with intervals (``birotor compare``).

The question a user asks is not which controller has the smallest error on the nominal model,
but which one flies *their* vehicle, with its lags, wind, noise and uncertainty, and what it gives
up for that.  A comparison answers it on one set of **conditions** (a run config: by default the
robust conditions of ``birotor/data/conditions/robust.toml``, the exact rigid body with drag,
actuator lags, a 3 m/s wind with moderate turbulence and sensor noise) and an **uncertainty
file** (the vehicles drawn), for each **path** of :data:`PATHS` and each **entrant** of
:func:`entrants` (a controller with its gains: the paper's, bounded, exact-kinematics, LQR,
nominal-tuned, robust-tuned, each where it exists).

**Paired draws.**  Every entrant of a path flies the same ``n`` held-out draws: runs ``0 .. n-1``
of the seed ``conditions seed +`` :data:`birotor.robust.HELDOUT_SEED_OFFSET`, which robust tuning
never draws from (:func:`birotor.robust.heldout_draws`; the same vehicles, actuator numbers,
noise and turbulence streams for the same run index, :mod:`birotor.montecarlo`).  A cell (path,
entrant) is a Monte-Carlo study of those draws (:class:`birotor.montecarlo.Study`), resumable
chunk by chunk and flown on this process or on Dask workers.

**Per cell** (:func:`cell_summary`): the success rate with its 95 % Wilson interval; the 5, 50
and 95 % quantiles of ``int |e|^2`` and ``int (u1^2 + u2^2)`` over the runs that completed, with
95 % percentile-bootstrap intervals (:func:`birotor.stats.summarize`); the most frequent failure
reasons; and the **nominal** flight (the conditions' plant and vehicle, ideal actuators and
sensors, still air: one deterministic flight).

**Paired differences** (:func:`paired`): each entrant against the path's *reference*, the
entrant with the highest Wilson lower bound (ties: the lower median ``int |e|^2``): the
difference of the success rates on the same draws with a paired-bootstrap interval and the exact
McNemar p-value, and the median of the paired differences of ``int |e|^2`` over the draws both
completed, with a paired-bootstrap interval.  A difference whose interval excludes 0 is *real* at
95 %.

**MuJoCo confirms** (:func:`mujoco_check`): the first ``m`` draws of each cell flown again on the
``mujoco`` plant; the fraction of draws with the same outcome and the largest relative
difference of ``int |e|^2`` over the draws both plants completed.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from birotor.config import ConfigError, shorten

#: The paths of the reproduction: name -> (``[trajectory]`` table, description, stem of the
#: shipped gain files (``birotor/data/tuned``, ``birotor/data/robust``) or ``None``).
PATHS: dict[str, tuple[dict[str, Any], str, str | None]] = {
    "eq89": ({"kind": "circle", "height": 3.0}, "circle of eq. (89), 10 m radius at 3 m", None),
    "eq90": ({"kind": "circle"}, "circle of eq. (90), 10 m radius at 10 m", "circle"),
    "eq91": ({"kind": "paraboloid"}, "paraboloid-hyperbolic path of eq. (91)", "paraboloid"),
}
#: The cascade controllers and their variants: variant -> ``[controller]`` options (``None``: the
#: shipped gain file of that kind).  ``bounded``: the command limits of the reproduction
#: (docs/controllers.md); ``exact``: the exact rigid-body inversion.
CASCADES = ("cbfl", "bs", "fl")
BOUNDED = {"max_tilt_cmd": 0.5, "min_thrust": 0.2}
VARIANTS: dict[str, dict[str, Any] | None] = {
    "paper": {},
    "bounded": dict(BOUNDED),
    "exact": {"model": "exact"},
    "tuned": None,
    "robust": None,
}
#: Where the shipped gains are.
DATA = Path(__file__).resolve().parent / "data"
#: The default conditions and uncertainty.
CONDITIONS = DATA / "conditions" / "robust.toml"
UNCERTAINTY = DATA / "example_uncertainty.toml"
#: Metrics of a cell (``int_u_sq`` = ``int_u1_sq + int_u2_sq``).
METRICS = ("int_e_sq", "int_u_sq")
QUANTILES = (0.05, 0.5, 0.95)
#: Bounds of the settings: (low, high, why).
BOUNDS = {
    "n": (2, 100_000, "held-out draws per cell"),
    "mujoco": (0, 10_000, "draws flown again on MuJoCo per cell (0: none)"),
}
#: Failure reasons kept per cell.
TOP_REASONS = 3


@dataclasses.dataclass(frozen=True)
class Entrant:
    """A controller with its gains: ``controller`` a registered name, ``options`` its
    ``[controller]`` keys, or ``gains`` a shipped gain file (its ``[controller]`` table)."""

    name: str
    controller: str
    options: dict[str, Any]
    gains: Path | None = None

    def sections(self) -> dict[str, Any]:
        if self.gains is not None:
            from birotor.config import load_toml

            table = dict(load_toml(self.gains)["controller"])
            return {"controller": table}
        return {"controller": {"name": self.controller, **self.options}}

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "controller": self.controller,
            "options": self.options,
            "gains": None
            if self.gains is None
            else f"birotor/data/{self.gains.parent.name}/{self.gains.name}",
        }


def entrants(path: str) -> list[Entrant]:
    """Every entrant that exists for ``path`` (:data:`PATHS`): each cascade's variants
    (:data:`VARIANTS`; ``tuned`` and ``robust`` where a gain file is shipped), then LQR."""
    stem = PATHS[path][2]
    out = []
    for c in CASCADES:
        for variant, opts in VARIANTS.items():
            name = c if variant == "paper" else f"{c} {variant}"
            if opts is not None:
                out.append(Entrant(name, c, dict(opts)))
            elif stem is not None and (DATA / variant / f"{stem}-{c}.toml").is_file():
                out.append(Entrant(name, c, {}, DATA / variant / f"{stem}-{c}.toml"))
    out.append(Entrant("lqr", "lqr", {}))
    return out


def select(paths: Sequence[str] | None, names: Sequence[str] | None) -> dict[str, list[Entrant]]:
    """The entrants of each path: all of :func:`entrants`, or those named (each name must exist
    on at least one of the paths; on a path without it, it is left out)."""
    paths = list(PATHS) if paths is None else list(paths)
    for p in paths:
        if p not in PATHS:
            from birotor.config import suggest

            raise ConfigError(
                f"--paths: unknown path {shorten(p)}{suggest(p, PATHS)}; choose from {', '.join(PATHS)}"
            )
    if len(set(paths)) != len(paths):
        raise ConfigError(f"--paths: a path is named twice in {', '.join(paths)}")
    table = {p: entrants(p) for p in paths}
    if names is None:
        return table
    known = sorted({e.name for es in table.values() for e in es})
    for n in names:
        if n not in known:
            from birotor.config import suggest

            raise ConfigError(
                f"--entrants: no entrant {shorten(n)} on {', '.join(paths)}"
                f"{suggest(n, known)}; choose from {', '.join(known)}"
            )
    if len(set(names)) != len(names):
        raise ConfigError("--entrants: an entrant is named twice")
    return {p: [e for e in es if e.name in names] for p, es in table.items()}


def check_settings(n: Any, mujoco: Any) -> None:
    """Refuse, in one line naming the setting and the value, a comparison that cannot run."""
    for name, value in (("n", n), ("mujoco", mujoco)):
        lo, hi, why = BOUNDS[name]
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
            raise ConfigError(
                f"compare: '--{name}' must be an integer in [{lo}, {hi}] ({why}), got {shorten(value)}"
            )
    if mujoco > n:
        raise ConfigError(
            f"compare: '--mujoco' ({mujoco}) exceeds '--n' ({n}): MuJoCo flies the first "
            "draws of the held-out set again"
        )


# --------------------------------------------------------------------------------------------
# The cells
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Cell:
    """A (path, entrant) of a comparison, resolved: the held-out study and the nominal run."""

    path: str
    entrant: Entrant
    study: Any  # birotor.montecarlo.Study
    nominal: Any  # birotor.experiment.RunSpec
    mujoco: Any = None  # the Study of the first draws on the mujoco plant, or None

    @property
    def key(self) -> str:
        return f"{self.path}/{self.entrant.name.replace(' ', '-')}"


def resolve_cells(
    conditions: dict[str, Any],
    uncertainty_file: Path | None,
    table: dict[str, list[Entrant]],
    n: int,
    n_mujoco: int = 0,
    duration: float | None = None,
    source: str = "conditions",
) -> list[Cell]:
    """Every cell of ``table``, resolved and checked before anything is flown: the conditions'
    sections with the path's ``[trajectory]`` and the entrant's ``[controller]``; the held-out
    study of ``n`` draws; the nominal run (no uncertainty, ideal actuators and sensors, still
    air); with ``n_mujoco``, the study of the first ``n_mujoco`` draws on the ``mujoco``
    plant."""
    from birotor.actuators import actuator_model
    from birotor.experiment import merge, resolve
    from birotor.montecarlo import NONE, Study, load_uncertainty
    from birotor.montecarlo.runner import study_log_every
    from birotor.robust import HELDOUT_SEED_OFFSET

    cells = []
    unc = None
    for path, es in table.items():
        for e in es:
            sections = merge(conditions, {"trajectory": dict(PATHS[path][0]), **e.sections()})
            sections["trajectory"] = dict(PATHS[path][0])  # the path, whole (not merged key by key)
            sections["controller"] = e.sections()["controller"]  # the entrant's, whole
            if duration is not None:
                sections = merge(sections, {"sim": {"duration": duration}})
            what = f"{source}, {path}, {e.name}"
            spec = resolve(sections, source=what)
            sim = {"series": "none"}
            if "log_every" not in sections.get("sim", {}):
                sim["log_every"] = study_log_every(spec.sim)
            if "trig" not in sections.get("sim", {}):
                sim["trig"] = "fast"  # a batch: the vectorised trig path, as a study chooses it
            seed = spec.seed + HELDOUT_SEED_OFFSET
            from birotor.noise import SEED_LIMIT

            if seed >= SEED_LIMIT:
                raise ConfigError(
                    f"{source}: 'seed' = {spec.seed} leaves no room for the held-out seed "
                    f"(seed + {HELDOUT_SEED_OFFSET} must be below 2^64)"
                )
            held = resolve(merge(sections, {"sim": sim, "seed": seed}), source=what)
            if unc is None:
                unc = (
                    NONE
                    if uncertainty_file is None
                    else load_uncertainty(uncertainty_file, held.vehicle, actuator_model(held.the_plant))
                )
            nom_sections = {k: v for k, v in sections.items() if k not in ("actuators", "sensors", "wind")}
            nominal = resolve(merge(nom_sections, {"sim": {"series": "none"}}), source=f"{what} (nominal)")
            mj = None
            if n_mujoco:
                mj_spec = resolve(
                    merge(sections, {"sim": sim, "seed": seed, "plant": {"name": "mujoco"}}),
                    source=f"{what} (mujoco)",
                )
                mj = Study(mj_spec, n_mujoco, unc, n_mujoco, 0)
                mj_spec.the_plant.check(mj_spec.sim.dt, mj_spec.sim.substeps, f"{what} (mujoco)")
            cells.append(Cell(path, e, Study(held, n, unc, n, 0), nominal, mj))
    return cells


def fly_cell(
    cell: Cell,
    out: Path,
    resume: bool,
    client: Any,
    chunk: int,
    progress: Callable[[int, int, int], None] | None = None,
) -> tuple[dict[str, np.ndarray], float]:
    """The held-out study of ``cell`` into ``out`` (chunks of ``chunk`` runs): its columns and
    the seconds its runs took to fly (``cell.json``; those of the flight that flew them, when a
    resumed cell flies nothing again).  With ``resume`` the chunks already there are kept, unless
    they belong to another study (the entrant's gains, the conditions or the draws changed): that
    cell is flown again."""
    import json

    from birotor.experiment import dump_json
    from birotor.files import atomic_write_text
    from birotor.montecarlo.runner import done_chunks, run_study

    study = dataclasses.replace(cell.study, chunk=chunk)
    if resume and out.is_dir():
        try:
            done_chunks(out, study)
        except ConfigError:
            resume = False  # another study's chunks: this cell starts again
    before = 0.0
    if resume and (out / "cell.json").is_file():
        try:
            old = json.loads((out / "cell.json").read_text(encoding="utf-8"))
            before = float(old["fly_s"]) if old.get("fingerprint") == study.fingerprint else 0.0
        except (OSError, ValueError, KeyError, TypeError):
            before = 0.0
    res = run_study(study, out, resume, client, progress)
    fly_s = res["timing"]["fly_s"] + (before if res["timing"]["runs_flown"] < study.n else 0.0)
    atomic_write_text(out / "cell.json", dump_json({"fingerprint": study.fingerprint, "fly_s": fly_s}))
    return res["columns"], fly_s


def nominal_of(cell: Cell, folder: Path, resume: bool) -> dict[str, Any]:
    """The nominal flight of ``cell`` (:func:`fly_nominal`), kept in the cell's ``nominal.json``
    with the fingerprint of its configuration; with ``resume`` a kept one of the same
    configuration is read back instead of flown again."""
    import json

    from birotor.experiment import dump_json
    from birotor.files import atomic_write_text
    from birotor.robust import fingerprint_of

    fp = fingerprint_of(cell.nominal.to_dict())
    path = folder / "nominal.json"
    kept = None
    if resume and path.is_file():
        try:  # a torn or foreign file is flown again
            old = json.loads(path.read_text(encoding="utf-8"))
            kept = old["nominal"] if old.get("fingerprint") == fp else None
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            kept = None
    if isinstance(kept, dict):
        return {k: (math.nan if v is None else v) for k, v in kept.items()}
    nom = fly_nominal(cell)
    atomic_write_text(path, dump_json({"fingerprint": fp, "nominal": nom}))
    return nom


def fly_nominal(cell: Cell) -> dict[str, Any]:
    """The nominal flight of ``cell``: status, reason, end time, ``int_e_sq``, ``int_u_sq``."""
    from birotor.experiment import run
    from birotor.sim import float64

    with float64():
        res, _ = run(cell.nominal)
    m = res.metrics
    return {
        "status": str(res.statuses()[0]),
        "reason": res.reason(0),
        "end_time": float(np.asarray(res.end_time).ravel()[0]),
        "int_e_sq": float(np.asarray(m["int_e_sq"]).ravel()[0]),
        "int_u_sq": float(np.asarray(m["int_u1_sq"]).ravel()[0] + np.asarray(m["int_u2_sq"]).ravel()[0]),
    }


# --------------------------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------------------------


def with_effort(cols: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The columns with ``int_u_sq = int_u1_sq + int_u2_sq`` added."""
    return {**cols, "int_u_sq": np.asarray(cols["int_u1_sq"], float) + np.asarray(cols["int_u2_sq"], float)}


def cell_summary(cols: dict[str, np.ndarray], seed: int) -> dict[str, Any]:
    """Success with its Wilson interval, the metrics' quantiles with bootstrap intervals over the
    completed runs (:func:`birotor.stats.summarize`), and the most frequent failure reasons."""
    from collections import Counter

    from birotor.stats import SUCCESS, summarize

    cols = with_effort(cols)
    s = summarize(cols, list(METRICS), seed=seed, quantiles=QUANTILES)
    st = np.asarray(cols["status"], dtype=str)
    failed = ~np.isin(st, sorted(SUCCESS)) & (st != "invalid")
    kinds: Counter[str] = Counter()
    example: dict[str, str] = {}
    for r in np.asarray(cols["reason"], dtype=object)[failed]:
        k = reason_kind(str(r))
        kinds[k] += 1
        example.setdefault(k, str(r))
    s["reasons"] = [{"reason": example[k], "kind": k, "runs": c} for k, c in kinds.most_common(TOP_REASONS)]
    return s


def reason_kind(reason: str) -> str:
    """A failure reason with its numbers left out (``#``), so the reasons of one kind count
    together: ``"... |phi| = 1.6 rad exceeds ... at t = 0.04 s"`` -> ``"... |phi| = # rad exceeds
    ... at t = # s"``."""
    import re

    return re.sub(r"(?<!\w)[-+]?\d+(\.\d*)?([eE][-+]?\d+)?", "#", reason)


def reference_of(summaries: dict[str, dict[str, Any]]) -> str:
    """The reference entrant: the highest Wilson lower bound of success, ties broken by the lower
    median ``int |e|^2``."""

    def rank(name: str) -> tuple[float, float]:
        s = summaries[name]
        med = s["metrics"]["int_e_sq"]["quantiles"]["q50"]["estimate"]
        return (-s["success"]["low"], med if math.isfinite(med) else math.inf)

    return min(summaries, key=rank)


def paired(a: dict[str, np.ndarray], b: dict[str, np.ndarray], seed: int) -> dict[str, Any]:
    """Entrant ``a`` against ``b`` on the same draws (the columns of two cells, run by run):
    the success-rate difference ``a - b`` with a paired-bootstrap interval and McNemar's exact
    p-value, and the median paired difference of ``int |e|^2`` over the draws both completed."""
    from birotor.stats import SUCCESS, mcnemar_exact, paired_bootstrap

    ra, rb = np.asarray(a["run"]), np.asarray(b["run"])
    if ra.shape != rb.shape or not np.array_equal(ra, rb):
        raise ValueError("paired cells must hold the same runs")
    sa, sb = np.asarray(a["status"], dtype=str), np.asarray(b["status"], dtype=str)
    flown = (sa != "invalid") & (sb != "invalid")
    oka, okb = np.isin(sa, sorted(SUCCESS)) & flown, np.isin(sb, sorted(SUCCESS)) & flown
    only_a, only_b = int((oka & ~okb).sum()), int((okb & ~oka).sum())
    success = paired_bootstrap(oka[flown].astype(float), okb[flown].astype(float), "mean", seed=seed)
    both = oka & okb
    e2 = paired_bootstrap(
        np.asarray(a["int_e_sq"], float)[both],
        np.asarray(b["int_e_sq"], float)[both],
        "median",
        seed=seed + 1,
    )
    return {
        "success_diff": success,
        "only_a": only_a,
        "only_b": only_b,
        "mcnemar_p": mcnemar_exact(only_a, only_b),
        "int_e_sq_diff": e2,
    }


def mujoco_check(rigid: dict[str, np.ndarray], mj: dict[str, np.ndarray]) -> dict[str, Any]:
    """The MuJoCo re-flight of a cell's first draws against the rigid flights of the same draws:
    the fraction with the same outcome (completed or not), both success rates, and the largest
    and median relative difference of ``int |e|^2`` where both completed."""
    from birotor.stats import SUCCESS, wilson_interval

    runs = np.asarray(mj["run"])
    idx = np.searchsorted(np.asarray(rigid["run"]), runs)
    sr = np.asarray(rigid["status"], dtype=str)[idx]
    sm = np.asarray(mj["status"], dtype=str)
    flown = (sr != "invalid") & (sm != "invalid")
    okr, okm = np.isin(sr, sorted(SUCCESS)) & flown, np.isin(sm, sorted(SUCCESS)) & flown
    both = okr & okm
    er = np.asarray(rigid["int_e_sq"], float)[idx][both]
    em = np.asarray(mj["int_e_sq"], float)[both]
    rel = np.abs(em - er) / np.maximum(np.abs(er), 1e-300)
    k, m = int(okm.sum()), int(flown.sum())
    low, high = wilson_interval(k, m)
    return {
        "n": m,
        "same_outcome": float(np.mean(okr[flown] == okm[flown])) if m else math.nan,
        "mujoco_success": {"k": k, "n": m, "rate": k / m if m else math.nan, "low": low, "high": high},
        "rigid_success_same_draws": int(okr.sum()),
        "int_e_sq_rel_diff_max": float(rel.max()) if rel.size else math.nan,
        "int_e_sq_rel_diff_median": float(np.median(rel)) if rel.size else math.nan,
    }


# --------------------------------------------------------------------------------------------
# The whole comparison
# --------------------------------------------------------------------------------------------


def verdict(
    cells: list[Cell],
    columns: dict[str, dict[str, np.ndarray]],
    nominal: dict[str, dict[str, Any]],
    mujoco: dict[str, dict[str, np.ndarray]],
    seed: int,
) -> dict[str, Any]:
    """The comparison's results, JSON-friendly: per path, each entrant's cell summary and nominal
    flight, the reference, the paired differences against it, and the MuJoCo check."""
    out: dict[str, Any] = {}
    for path in dict.fromkeys(c.path for c in cells):
        mine = [c for c in cells if c.path == path]
        summaries = {c.entrant.name: cell_summary(columns[c.key], seed) for c in mine}
        ref = reference_of(summaries)
        ref_cols = columns[next(c.key for c in mine if c.entrant.name == ref)]
        rows = {}
        for c in mine:
            row = {"entrant": c.entrant.to_dict(), **summaries[c.entrant.name], "nominal": nominal[c.key]}
            if c.entrant.name != ref:
                row["paired"] = paired(columns[c.key], ref_cols, seed)
            if c.key in mujoco:
                row["mujoco"] = mujoco_check(columns[c.key], mujoco[c.key])
            rows[c.entrant.name] = row
        out[path] = {"description": PATHS[path][1], "reference": ref, "entrants": rows}
    return out


def run_compare(
    cells: list[Cell],
    out: Path,
    resume: bool = False,
    client: Any = None,
    chunk: int | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Fly every cell (held-out draws, the nominal flight, the MuJoCo subset) into ``out/cells``
    (``out/cells-mujoco``) and return :func:`verdict` with the timing of each part."""
    columns, nominal, mujoco = {}, {}, {}
    timing: dict[str, Any] = {"rigid_s": 0.0, "nominal_s": 0.0, "mujoco_s": 0.0, "cells": {}}
    total = len(cells)
    for i, cell in enumerate(cells):
        n = cell.study.n
        if progress:
            progress(f"{cell.path} {cell.entrant.name}", i, total)
        columns[cell.key], rigid_s = fly_cell(cell, out / "cells" / cell.key, resume, client, chunk or n)
        t0 = time.perf_counter()
        nominal[cell.key] = nominal_of(cell, out / "cells" / cell.key, resume)
        nominal_s = time.perf_counter() - t0
        mujoco_s = 0.0
        if cell.mujoco is not None:  # in this process: the engine is not a Dask task's
            mujoco[cell.key], mujoco_s = fly_cell(
                dataclasses.replace(cell, study=cell.mujoco), out / "cells-mujoco" / cell.key, resume,
                None, cell.mujoco.n)
        timing["cells"][cell.key] = {"rigid_s": rigid_s, "nominal_s": nominal_s, "mujoco_s": mujoco_s}
        timing["rigid_s"] += rigid_s
        timing["nominal_s"] += nominal_s
        timing["mujoco_s"] += mujoco_s
    if progress:
        progress("", total, total)
    return {"paths": verdict(cells, columns, nominal, mujoco, seed), "timing": timing}


# --------------------------------------------------------------------------------------------
# A comparison from its settings (the command's and the reproduction's)
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Settings:
    """What ``birotor compare`` was asked: the conditions file, the uncertainty file (``None``:
    every draw nominal), the paths and entrants (``None``: all), the draws, the MuJoCo subset,
    the flight length (``None``: the conditions'), the seed (``None``: the conditions'), the
    chunk size and the local workers."""

    conditions: Path = CONDITIONS
    uncertainty: Path | None = UNCERTAINTY
    paths: tuple[str, ...] | None = None
    entrants: tuple[str, ...] | None = None
    n: int = 1000
    mujoco: int = 50
    duration: float | None = None
    seed: int | None = None
    chunk: int | None = None
    workers: int | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly, the shipped files by their place in the package (``birotor/data/...``)."""

        def where(p: Path | None) -> str | None:
            if p is None:
                return None
            try:
                return "birotor/data/" + Path(p).resolve().relative_to(DATA).as_posix()
            except ValueError:
                return str(p)

        d = dataclasses.asdict(self)
        d.update(
            conditions=where(self.conditions),
            uncertainty=where(self.uncertainty),
            paths=None if self.paths is None else list(self.paths),
            entrants=None if self.entrants is None else list(self.entrants),
        )
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Settings:
        def path(v: str | None) -> Path | None:
            if v is None:
                return None
            return DATA / v[len("birotor/data/") :] if v.startswith("birotor/data/") else Path(v)

        return cls(
            path(d["conditions"]) or CONDITIONS,
            path(d["uncertainty"]),
            None if d["paths"] is None else tuple(d["paths"]),
            None if d["entrants"] is None else tuple(d["entrants"]),
            int(d["n"]),
            int(d["mujoco"]),
            d["duration"],
            d["seed"],
            d["chunk"],
            d["workers"],
        )


def plan(settings: Settings, argv: Sequence[str]) -> tuple[list[Cell], dict[str, Any]]:
    """The cells of ``settings``, every one resolved and checked (nothing flown), and the record
    of the comparison (``run.json``; ``argv``: the command line, recorded)."""
    from birotor.config import file_label
    from birotor.experiment import load_config_file

    check_settings(settings.n, settings.mujoco)
    conditions = load_config_file(settings.conditions)
    if settings.seed is not None:
        conditions["seed"] = settings.seed
    table = select(settings.paths, settings.entrants)
    cells = resolve_cells(
        conditions,
        settings.uncertainty,
        table,
        settings.n,
        settings.mujoco,
        settings.duration,
        source=file_label(settings.conditions),
    )
    if not cells:
        raise ConfigError("compare: no entrant to fly on the paths chosen")
    chunk = settings.chunk or -(-settings.n // (settings.workers or 1))
    record = {
        "command": ["birotor", *argv],
        "settings": settings.to_dict(),
        "seed": cells[0].study.seed,
        "chunk": chunk,
        "cells": [
            {
                "path": c.path,
                "entrant": c.entrant.to_dict(),
                "config": c.study.spec.to_dict(),
                "fingerprint": c.study.fingerprint,
            }
            for c in cells
        ],
    }
    return cells, record


def compare_into(
    out: Path,
    settings: Settings,
    cells: list[Cell],
    record: dict[str, Any],
    resume: bool = False,
    progress: Callable[[str, int, int], None] | None = None,
    writer: Callable[[Path, dict[str, Any]], Any] | None = None,
) -> dict[str, Any]:
    """Fly the comparison of :func:`plan` into ``out`` (locked; marked incomplete until the end):
    the cells' runs, ``compare.json`` (the verdict, with the command and settings), what
    ``writer(out, verdict)`` writes (the tables and figures:
    :func:`birotor.report.compare.write`) and ``run.json`` (the record, the versions, the
    timing).  Returns the verdict with its title."""
    from birotor import outdir
    from birotor.cache import enable_compile_cache
    from birotor.experiment import dump_json, versions
    from birotor.files import atomic_write_text

    out = outdir.prepare(out)
    with outdir.locked(out, "compare"):
        outdir.begin(
            out,
            "compare",
            ("verdict.md", "verdict.csv", "compare.json", "success.png", "paired.png", "run.json"),
        )
        enable_compile_cache()
        client, cluster = None, None
        t0 = time.perf_counter()
        try:
            if settings.workers is not None:
                from dask.distributed import Client

                from birotor.montecarlo.runner import local_cluster

                cluster = local_cluster(settings.workers)
                client = Client(cluster, timeout="60s")
            result = run_compare(cells, out, resume, client, record["chunk"], progress, record["seed"])
        finally:
            if client is not None:
                client.close()
            if cluster is not None:
                from birotor.montecarlo.runner import close_cluster

                close_cluster(cluster)
        result["timing"]["total_s"] = time.perf_counter() - t0
        spec = cells[0].study.spec
        result = {
            "title": (
                f"birotor compare: {settings.n} held-out draws per cell on the "
                f"{spec.the_plant.name} plant ({record['settings']['conditions']}; "
                f"{spec.wind.describe()})"
            ),
            "command": record["command"],
            "settings": record["settings"],
            "n": settings.n,
            "mujoco": settings.mujoco,
            "seed": record["seed"],
            **result,
        }
        atomic_write_text(out / "compare.json", dump_json(result))
        if writer is not None:
            writer(out, result)
        atomic_write_text(
            out / "run.json",
            dump_json({**record, "status": "ok", "versions": versions(), "timing": result["timing"]}),
        )
        outdir.finish(out, "compare")
    return result


__all__ = [
    "BOUNDED",
    "BOUNDS",
    "CASCADES",
    "CONDITIONS",
    "DATA",
    "METRICS",
    "PATHS",
    "QUANTILES",
    "UNCERTAINTY",
    "VARIANTS",
    "Cell",
    "Entrant",
    "Settings",
    "cell_summary",
    "check_settings",
    "compare_into",
    "entrants",
    "fly_cell",
    "fly_nominal",
    "mujoco_check",
    "nominal_of",
    "reason_kind",
    "paired",
    "plan",
    "reference_of",
    "resolve_cells",
    "run_compare",
    "select",
    "verdict",
    "with_effort",
]
