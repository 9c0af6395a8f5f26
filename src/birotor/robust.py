"""Robust tuning by a derivative-free search: CMA-ES (the ``cmaes`` library) over the gains'
free coordinates, each generation's candidates flown as one batch over drawn vehicles.

The gradient path (:func:`birotor.tune.tune`) follows one flight's derivative; a robust tuning
asks which gains fly *every* vehicle of an uncertainty file, with actuator lags, wind and sensor
noise, where a flight that fails has no useful gradient.  CMA-ES (Hansen's covariance matrix
adaptation, as ``cmaes.CMA`` implements it) needs only the costs, and a generation of ``P``
candidates times ``D`` draws is one :func:`birotor.sim.simulate_batch` call of ``P D`` flights
(stacked gain sets, stacked vehicles): the batch path is about ten times cheaper per flight
than single runs.

**The search space** is that of :class:`birotor.tune.GainSpace`: log-gains (and the logit of
``kI / (kP kD)``), so every candidate is stable by construction; CMA-ES starts at the starting
gains with step ``sigma0`` (0.3: about 35 % on each gain).

**The objective** of a candidate is the mean over the generation's ``D`` draws of the flight's
cost (:func:`flight_cost`: Table 4's integrals per second, with :class:`~birotor.tune.Objective`'s
weights, plus ``incomplete`` times the fraction of the flight not flown).  The last term is the
smooth penalty for failing: a flight that stops at ``t`` costs ``w_i (1 - t / T)`` more, so the
mean counts both how often and how early the candidates fail.  (CVaR, the mean of the worst
draws, would weigh the tail alone; with 16 draws its estimate rests on 2-3 flights, so the mean
is the steadier choice at this batch size.)

**Common random numbers**: the ``P`` candidates of generation ``g`` fly the same ``D`` draws
(vehicles, actuator numbers, sensor noise and turbulence streams), runs ``g D`` to ``(g+1) D -
1`` of the tuning stream (:func:`tuning_draws`); the next generation draws fresh ones.  The
**held-out** draws (:func:`heldout_draws`) come from a seed that tuning never uses, and only
judge the result.

**Horizons**: the generations are split into stages of increasing flight length, as the
gradient path's (:func:`birotor.tune.default_horizons`), the costs per second on one scale.

**Resume**: after each generation the optimizer's state, the history and the best candidate
are written (``state.pickle``, with the fingerprint of the tuning it belongs to); ``--resume``
continues from the last generation written, and gives the same result as an uninterrupted
tuning (the optimizer's random state is part of it).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import pickle
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from birotor.config import ConfigError

#: Seed offset of the held-out draws (a root seed tuning never draws from).
HELDOUT_SEED_OFFSET = 1_000_003
#: Default step of the search on the log-gains (about 35 % on each gain).
SIGMA0 = 0.3


# --------------------------------------------------------------------------------------------
# The optimizer: CMA-ES over a vector, resumable
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass
class Generation:
    """What one generation found: the candidates' mean costs, the best of them, and the
    fraction of its flights that completed."""

    index: int
    horizon: float
    costs: np.ndarray  # (P,)
    best: np.ndarray  # the best candidate's vector
    best_cost: float
    success: float  # fraction of the generation's flights that completed
    mean: np.ndarray  # the distribution's mean after the update
    sigma: float
    seconds: float


@dataclasses.dataclass
class SearchState:
    """The whole state of a search (pickled after each generation)."""

    fingerprint: str
    optimizer: Any  # cmaes.CMA
    history: list[Generation]
    best: np.ndarray | None = None  # best candidate on the full horizon
    best_cost: float = math.inf


def cma_search(evaluate: Callable[[np.ndarray, int], tuple[np.ndarray, float]], x0: np.ndarray,
               generations: int, population: int, sigma0: float = SIGMA0, seed: int = 0,
               horizons: Sequence[float] | None = None, full_horizon: float | None = None,
               state_path: Path | None = None, resume: bool = False, fingerprint: str = "",
               on_generation: Callable[[Generation, SearchState], None] | None = None) -> SearchState:
    """CMA-ES from ``x0``: ``evaluate(X, g) -> (costs, success)`` for the ``(P, n)`` candidates of
    generation ``g`` (lower is better).

    ``horizons`` (one per generation) is passed through to the history; the best candidate is
    tracked over the generations flown on ``full_horizon``.  With ``state_path`` the state is
    written after each generation (atomically), and ``resume`` continues from it when its
    ``fingerprint`` is this search's (another tuning's state is refused).
    """
    import cmaes

    x0 = np.asarray(x0, dtype=float)
    if x0.ndim != 1 or x0.size < 1 or not np.all(np.isfinite(x0)):
        raise ConfigError(f"cma_search: the start must be a finite vector, got shape {x0.shape}")
    state = None
    if resume and state_path is not None and state_path.is_file():
        state = load_state(state_path, fingerprint)
    if state is None:
        opt = cmaes.CMA(mean=x0.copy(), sigma=float(sigma0), population_size=int(population),
                        seed=int(seed) % (2**31))
        state = SearchState(fingerprint, opt, [])
    horizons = list(horizons) if horizons is not None else [math.nan] * generations
    for g in range(len(state.history), generations):
        t0 = time.perf_counter()
        xs = np.stack([state.optimizer.ask() for _ in range(state.optimizer.population_size)])
        costs, success = evaluate(xs, g)
        costs = np.asarray(costs, dtype=float)
        ranked = np.where(np.isfinite(costs), costs, np.finfo(float).max)
        state.optimizer.tell(list(zip(xs, ranked, strict=True)))
        k = int(np.argmin(ranked))
        gen = Generation(g, float(horizons[g]), costs, xs[k].copy(), float(ranked[k]), float(success),
                         np.asarray(state.optimizer.mean, dtype=float).copy(), float(state.optimizer._sigma),
                         time.perf_counter() - t0)
        state.history.append(gen)
        if full_horizon is None or math.isclose(gen.horizon, full_horizon):
            if gen.best_cost < state.best_cost:
                state.best, state.best_cost = gen.best.copy(), gen.best_cost
        if state_path is not None:
            save_state(state_path, state)
        if on_generation is not None:
            on_generation(gen, state)
    return state


# --------------------------------------------------------------------------------------------
# The flights: draws, the cost of a batch, a generation as one batch
# --------------------------------------------------------------------------------------------


def flight_cost(res: Any, objective: Any, vehicle: Any, horizon: float) -> np.ndarray:
    """The cost of each flight of a batch (:class:`~birotor.sim.Result`): the tuning objective of
    :mod:`birotor.tune` (:func:`birotor.tune.integral_cost`) without its thrust-margin term
    (which only shapes a gradient; here a flight that stops pays ``incomplete``), from the
    integrals the loop accumulates:

    ``J = [w_e int|e|^2 + w_u int (u1^2 + u2^2) / (m g)^2 + w_a int |du|^2_scaled] / T
    + w_i (1 - t_end / T)``.
    """
    from birotor.tune import integral_cost

    m = res.metrics
    e2 = np.asarray(m["int_e_sq"], dtype=float)
    u12 = np.asarray(m["int_u1_sq"], dtype=float) + np.asarray(m["int_u2_sq"], dtype=float)
    t_end = np.asarray(res.end_time, dtype=float)
    ua = np.asarray(res.unallocated_rms, dtype=float) ** 2 * t_end[..., None]  # int du^2 dt
    v = _Numbers(*(np.asarray(getattr(vehicle, k), dtype=float) for k in ("m", "g", "l")))
    total = integral_cost(objective, e2, u12, ua, t_end, v, horizon, np)[0]
    return np.where(np.isfinite(total), total, np.inf)


class _Numbers(NamedTuple):
    """The vehicle numbers the cost needs, as NumPy arrays."""

    m: Any
    g: Any
    l: Any  # noqa: E741 - the paper's name of the arm


@dataclasses.dataclass(frozen=True)
class DrawSet:
    """Drawn runs: vehicles, actuator numbers and the streams' keys of runs ``indices`` of a
    seed, and which are valid (an invalid draw flies the nominal vehicle and is not counted)."""

    indices: tuple[int, ...]
    seed: int
    vehicles: tuple[Any, ...]
    actuators: tuple[Any, ...]
    keys: np.ndarray  # (D, 2) uint32
    valid: np.ndarray  # (D,) bool


def draw_set(spec: Any, uncertainty: Any, seed: int, indices: Sequence[int]) -> DrawSet:
    """The runs ``indices`` drawn from ``uncertainty`` under ``seed``, as a Monte-Carlo study of
    that seed draws them (:func:`birotor.montecarlo.runner.draw_runs`: the same vehicle and the
    same noise streams for the same seed and index)."""
    from birotor.montecarlo.runner import MAX_RUNS, Study, draw_runs
    from birotor.noise import key_data

    study = Study(dataclasses.replace(spec, seed=int(seed)), MAX_RUNS, uncertainty, 1)
    runs = list(indices)
    vehicles, _, why, acts = draw_runs(study, runs)
    keys = np.stack([key_data(int(seed), i) for i in runs])
    return DrawSet(tuple(runs), int(seed), tuple(vehicles), tuple(acts), keys,
                   np.asarray([not w for w in why], dtype=bool))


def tuning_draws(spec: Any, uncertainty: Any, generation: int, draws: int) -> DrawSet:
    """Generation ``g``'s draws (common to its candidates): runs ``g D .. (g+1) D - 1`` of the
    run's seed."""
    return draw_set(spec, uncertainty, spec.seed, range(generation * draws, (generation + 1) * draws))


def heldout_draws(spec: Any, uncertainty: Any, n: int) -> DrawSet:
    """The held-out draws: runs ``0 .. n-1`` of the seed ``spec.seed +``
    :data:`HELDOUT_SEED_OFFSET`, a stream the tuning never draws from."""
    return draw_set(spec, uncertainty, spec.seed + HELDOUT_SEED_OFFSET, range(n))


def fly_candidates(spec: Any, controllers: Sequence[Any], ds: DrawSet, horizon: float,
                   objective: Any) -> tuple[np.ndarray, np.ndarray, Any]:
    """Every candidate on every draw of ``ds``, as one batch (candidate-major): the costs
    ``(P, D)``, which flights completed ``(P, D)``, and the batch's result."""
    from birotor.actuators import actuator_model
    from birotor.controllers import stack_controllers
    from birotor.sim import simulate_batch, stack_vehicles
    from birotor.tune import stage_config

    p, d = len(controllers), len(ds.indices)
    cfg = dataclasses.replace(stage_config(spec.sim, horizon), series="none")
    ctrl = stack_controllers([c for c in controllers for _ in range(d)])
    vehicles = list(ds.vehicles) * p
    plant = spec.the_plant.replace_vehicle(stack_vehicles(vehicles))
    if any(a != actuator_model(spec.the_plant) for a in ds.actuators):
        plant = plant.replace_params(list(ds.actuators) * p)
    x0 = np.tile(np.asarray(spec.x0, dtype=float), (p * d, 1))
    res = simulate_batch(ctrl, spec.trajectory, cfg, plant, x0, sensors=spec.sensors,
                         keys=np.tile(ds.keys, (p, 1)), wind=spec.wind)
    costs = flight_cost(res, objective, stack_vehicles(vehicles), horizon).reshape(p, d)
    done = np.asarray([s.name in ("OK", "SATURATED") for s in res.statuses()]).reshape(p, d)
    return costs, done, res


def mean_cost(costs: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Each candidate's mean cost over the valid draws (``inf`` without any)."""
    if not valid.any():
        return np.full(costs.shape[0], np.inf)
    return costs[:, valid].mean(axis=1)


# --------------------------------------------------------------------------------------------
# The robust tuning
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass
class RobustResult:
    """A robust tuning: the tuned controller (the search's final mean), the best candidate of
    the full-horizon generations, the search state and the gain space."""

    controller: Any
    best_controller: Any
    state: SearchState
    space: Any
    horizons: tuple[float, ...]


def _flat(theta: dict[str, np.ndarray]) -> np.ndarray:
    return np.concatenate([np.atleast_1d(np.asarray(theta[k], dtype=float)) for k in theta])


def _unflat(x: np.ndarray, like: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    out, i = {}, 0
    for k, v in like.items():
        n = np.atleast_1d(v).size
        out[k] = np.asarray(x[i:i + n], dtype=float)
        i += n
    return out


#: Bounds of the search's settings: (low, high) inclusive, and why.
SEARCH_BOUNDS = {
    "population": (2, 1024, "CMA-ES needs at least 2 candidates a generation; 1024 is far beyond "
                   "what the gains' dozen dimensions need (4 + 3 ln n is CMA-ES's default)"),
    "draws": (1, 4096, "the draws a generation's candidates share"),
    "generations": (1, 100_000, "generations of the search"),
}
#: Most flights of one generation (population x draws): one batch.
MAX_GENERATION_FLIGHTS = 65_536


def check_search(population: Any, draws: Any, generations: Any, sigma0: Any) -> None:
    """Refuse, in one line naming the setting and the value, a search that cannot run."""
    from birotor.config import shorten

    for name, value in (("population", population), ("draws", draws), ("generations", generations)):
        lo, hi, why = SEARCH_BOUNDS[name]
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
            raise ConfigError(f"robust tuning: '{name}' must be an integer in [{lo}, {hi}] ({why}), got "
                              f"{shorten(value)}")
    if population * draws > MAX_GENERATION_FLIGHTS:
        raise ConfigError(f"robust tuning: population x draws = {population * draws} flights a generation, "
                          f"more than {MAX_GENERATION_FLIGHTS} (one batch)")
    if isinstance(sigma0, bool) or not isinstance(sigma0, (int, float)) or not (
            math.isfinite(sigma0) and 0 < sigma0 <= 5):
        raise ConfigError(f"robust tuning: 'sigma0' must be a number in (0, 5] (the search's first step "
                          f"on the log-gains; 5 is a factor e^5 = 148), got {shorten(sigma0)}")


def generation_horizons(schedule: Sequence[tuple[float, float]], generations: int) -> tuple[float, ...]:
    """The flight length of each generation: the stages of ``schedule`` (``(horizon, fraction)``,
    :func:`birotor.tune.default_horizons`) share the generations as the gradient path shares its
    iterations (:func:`birotor.tune.stage_iterations`)."""
    from birotor.tune import stage_iterations

    counts = stage_iterations(schedule, generations)
    return tuple(float(h) for (h, _), c in zip(schedule, counts, strict=True) for _ in range(c))


def tune_cmaes(spec: Any, uncertainty: Any, objective: Any, population: int = 16, draws: int = 16,
               generations: int = 40, sigma0: float = SIGMA0,
               schedule: Sequence[tuple[float, float]] | None = None, state_path: Path | None = None,
               resume: bool = False, on_generation: Callable[[Generation, SearchState], None] | None = None,
               settings: dict[str, Any] | None = None) -> RobustResult:
    """Tune ``spec``'s controller (its gains the start) by CMA-ES over the draws of
    ``uncertainty`` (module docstring): ``generations`` of ``population`` candidates, each flown
    on the generation's ``draws`` (one batch of ``population x draws`` flights), on ``spec``'s
    plant, actuators, sensors and wind.  ``settings`` (JSON-friendly) joins the fingerprint that
    a resumed state must carry."""
    from birotor.tune import GainSpace, default_horizons

    check_search(population, draws, generations, sigma0)
    space = GainSpace(spec.controller)
    theta0 = space.initial()
    schedule = default_horizons(spec.sim.duration, spec.sim.dt) if schedule is None else schedule
    horizons = generation_horizons(schedule, generations)
    record = {"run": spec.to_dict(), "uncertainty": uncertainty.to_dict(), "population": population,
              "draws": draws, "generations": generations, "sigma0": sigma0,
              "horizons": list(horizons), "objective": dataclasses.asdict(objective), **(settings or {})}
    record["uncertainty"].pop("source", None)

    def evaluate(xs: np.ndarray, g: int) -> tuple[np.ndarray, float]:
        ds = tuning_draws(spec, uncertainty, g, draws)
        ctrls = [space.concrete(_unflat(x, theta0)) for x in xs]
        costs, done, _ = fly_candidates(spec, ctrls, ds, horizons[g], objective)
        return mean_cost(costs, ds.valid), float(done[:, ds.valid].mean()) if ds.valid.any() else 0.0

    state = cma_search(evaluate, _flat(theta0), generations, population, sigma0, seed=spec.seed,
                       horizons=horizons, full_horizon=spec.sim.duration, state_path=state_path,
                       resume=resume, fingerprint=fingerprint_of(record), on_generation=on_generation)
    final = space.concrete(_unflat(np.asarray(state.optimizer.mean), theta0))
    best = final if state.best is None else space.concrete(_unflat(state.best, theta0))
    return RobustResult(final, best, state, space, horizons)


def save_state(path: Path, state: SearchState) -> None:
    """Write ``state`` (atomically).  The optimizer is saved by its whole ``__dict__`` (its
    random generator and covariance included): ``cmaes.CMA``'s own pickling rebuilds the
    covariance from its upper triangle and reseeds its generator, so a resumed search would
    not be the uninterrupted one."""
    from birotor.files import atomic_path

    data = dataclasses.replace(state, optimizer=dict(state.optimizer.__dict__))
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        pickle.dump({"birotor_search": 1, "state": data}, f)


def load_state(path: Path, fingerprint: str) -> SearchState:
    """The search state of ``path``; one line if it is not one, or another tuning's."""
    from birotor.config import file_label

    try:
        with open(path, "rb") as f:
            data = pickle.load(f)  # noqa: S301 - the tuning's own file in its own output folder
        state = data["state"]
        ok = data.get("birotor_search") == 1 and isinstance(state, SearchState)
    except Exception as exc:  # noqa: BLE001 - a torn or foreign file
        raise ConfigError(f"--resume: {file_label(path)} is not a tuning's state ({type(exc).__name__}); "
                          "start again without --resume") from None
    if not ok:
        raise ConfigError(f"--resume: {file_label(path)} is not a tuning's state; start again without "
                          "--resume")
    if state.fingerprint != fingerprint:
        raise ConfigError(f"--resume: {file_label(path)} holds another tuning (its configuration, "
                          "seed, draws or search settings differ); use another --out, or start again")
    import cmaes

    opt = cmaes.CMA.__new__(cmaes.CMA)
    opt.__dict__.update(state.optimizer)
    return dataclasses.replace(state, optimizer=opt)


def fingerprint_of(record: dict[str, Any]) -> str:
    """SHA-256 of what determines a tuning's result (its resolved record, JSON)."""
    from birotor.experiment import dump_json

    return hashlib.sha256(dump_json(record).encode()).hexdigest()


__all__ = ["HELDOUT_SEED_OFFSET", "MAX_GENERATION_FLIGHTS", "SEARCH_BOUNDS", "SIGMA0", "DrawSet",
           "Generation", "RobustResult", "SearchState", "check_search", "cma_search", "draw_set",
           "fingerprint_of", "flight_cost", "fly_candidates", "generation_horizons", "heldout_draws",
           "load_state", "mean_cost", "save_state", "tune_cmaes", "tuning_draws"]
