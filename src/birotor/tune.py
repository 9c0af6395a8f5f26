"""Gains tuned by gradient descent through the simulator (``birotor tune``).

The flight is a pure JAX function of the controller (:func:`birotor.make_flight`), so
``jax.value_and_grad`` of an objective of the flight gives its gradient with respect to the
gains; optax's Adam, with the gradient's global norm clipped, follows it.

**The objective** (:class:`Objective`, a TOML file of weights) is the Table 4 integrals of the
paper (M. Ganji-Nahoji and A. Keymasi-Khalaji, *Lyapunov-Based Tracking Control of a Bi-Rotor*)
per second of flight, with smooth penalties for what makes a flight fail or saturate:

.. math::
    J = \\frac{1}{T}\\Big[w_e \\int |e|^2 dt + w_u \\int \\frac{u_1^2 + u_2^2}{(m g)^2} dt
        + w_a \\int |\\Delta u|^2_{\\mathrm{scaled}}\\,dt
        + w_s \\int \\max(0, \\mu - \\tfrac{u_z}{m g})^2 dt\\Big]
        + w_i \\Big(1 - \\frac{t_\\mathrm{end}}{T}\\Big),

with ``e`` the position error, ``Delta u`` the wrench the actuators could not give
(:func:`birotor.allocation.allocate`; forces over ``m g``, torques over ``m g l``), ``u_z`` the
vertical force the outer loop demands (eq. 64; a flight stops as ``singular`` where it is
``<= 0``) and ``mu`` the thrust margin.  The last term counts the part of the flight that was
not flown (a flight that stops early has small integrals; it must not look good).  With a batch
of vehicles (robust tuning) ``J`` is the mean over the batch.

**Every iterate is stable by construction** (:class:`GainSpace`): each gain is ``exp`` of a free
coordinate, so ``kP, kD > 0`` (eq. 61 without integral action: ``s^2 + kD s + kP`` is Hurwitz
if and only if both are positive) and backstepping's ``c > 0`` (eq. 73, 82); a loop with
integral action gets ``kI = kP kD sigmoid(.)``, inside the Routh-Hurwitz bound
``0 < kI < kP kD`` of the cubic of eq. (61).  A loop without integral action keeps ``kI = 0``.

**The horizon schedule**: the first half of the iterations flies the first fifth of the
flight, the next 30 % half of it, the last 20 % all of it (:func:`default_horizons`).  Short
flights cost less (a gradient of a 50 s flight takes about 5 flights of compute), and their
costs per second are on the same scale, so Adam's state carries over.  The gains returned are
the best iterate on the full horizon that never needed the thrust floor (:func:`tune`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from birotor.config import ConfigError, Validated, build, file_label, load_toml, param
from birotor.controllers.base import AbstractController, _gains_are_data, concrete_controller
from birotor.controllers.laws import GAIN_MAX

_W = "a weight of the objective is a non-negative number below 1e6"


@dataclasses.dataclass(frozen=True)
class Objective(Validated):
    """The weights of the tuning objective (module docstring); the defaults are documented in
    ``docs/tuning.md``."""

    error: float = param(1.0, ge=0, le=1e6, why=f"{_W}; it multiplies int |e|^2 (m^2 s)")
    effort: float = param(0.01, ge=0, le=1e6, why=f"{_W}; it multiplies int (u1^2 + u2^2) / (m g)^2")
    unallocated: float = param(10.0, ge=0, le=1e6, why=f"{_W}; it multiplies the squared wrench "
                               "the actuators could not give, scaled by m g (m g l for torques)")
    singular: float = param(1e4, ge=0, le=1e6, why=f"{_W}; it multiplies int max(0, margin - "
                            "u_z / (m g))^2")
    thrust_margin: float = param(0.2, ge=0, lt=1, why="a fraction of m g below which the demanded "
                                 "vertical force u_z is penalised; 1 or more would penalise hover")
    incomplete: float = param(100.0, ge=0, le=1e6, why=f"{_W}; it multiplies the fraction of the "
                              "flight not flown")

    def validate(self, source: str) -> None:
        if self.error == 0 and self.effort == 0:
            raise ConfigError(f"{source}: 'error' and 'effort' are both 0: the objective would "
                              "only count penalties, and any gains that fly would do")


def load_objective(path: str | Path) -> Objective:
    """An :class:`Objective` from a TOML file of weights (unknown keys refused)."""
    from birotor.config import check_path

    p = check_path(path, "--objective")
    return build(Objective, load_toml(p), file_label(p))


# -- the parametrisation ------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class _Group:
    """Gains of one kind: ``"pid"`` (``kp``, ``kd``, ``ki`` fields with one suffix) or
    ``"positive"`` (one field of gains that must be > 0)."""

    kind: str
    fields: tuple[str, ...]
    size: int
    integral: tuple[bool, ...] = ()  # per axis, "pid" only


#: ``kI < kP kD`` strictly, also where ``sigmoid`` rounds to 1.
_KI_SHRINK = 1.0 - 1e-9


class GainSpace:
    """Free coordinates ``theta`` (a dict of arrays) and the stable gains they give.

    Gains fields named ``kp<s>``, ``kd<s>``, ``ki<s>`` (one suffix ``s``: ``""``, ``"_att"``)
    are PID gains of eq. (57): ``kp = exp(theta)``, ``kd = exp(theta)``, and ``ki = kp kd
    sigmoid(theta)`` on the axes that integrate (``ki != 0`` in the starting gains), ``0``
    elsewhere.  Every other gain field must be declared ``> 0`` (backstepping's ``c``):
    ``exp(theta)``.  A controller whose gains are not data (:func:`~birotor.controllers.base.
    register_gains`) cannot be tuned.
    """

    def __init__(self, controller: AbstractController) -> None:
        name = getattr(controller, "name", type(controller).__name__)
        if not _gains_are_data(controller.gains):
            raise ConfigError(f"tune: the gains of {name} are not data (register_gains): they "
                              "cannot be differentiated")
        if jax.tree_util.tree_leaves(controller.gains) and not all(
                isinstance(x, (int, float)) for x in jax.tree_util.tree_leaves(controller.gains)):
            controller = concrete_controller(controller)
        self.controller0 = controller
        g = controller.gains
        fields = [f for f in dataclasses.fields(g) if f.metadata.get("gain")]
        names = [f.name for f in fields]
        groups, seen = [], set()
        for f in fields:
            if f.name in seen:
                continue
            val = getattr(g, f.name)
            size = len(val) if isinstance(val, tuple) else 1
            if f.name[:2] in ("kp", "kd", "ki") and all(p + f.name[2:] in names for p in ("kp", "kd", "ki")):
                sfx = f.name[2:]
                trio = ("kp" + sfx, "kd" + sfx, "ki" + sfx)
                ki = np.atleast_1d(np.asarray(getattr(g, trio[2]), dtype=float))
                groups.append(_Group("pid", trio, size, tuple(bool(k != 0.0) for k in ki)))
                seen.update(trio)
                continue
            bound = f.metadata.get("bound")
            if bound is None or bound.gt is None or bound.gt < 0:
                raise ConfigError(f"tune: cannot keep gain '{f.name}' of {name} stable by "
                                  "construction: only kp/kd/ki triples and gains declared > 0 are tuned")
            groups.append(_Group("positive", (f.name,), size))
            seen.add(f.name)
        self.groups = tuple(groups)
        self.name = name
        self._treedef = jax.tree_util.tree_structure(controller)
        self._n_gain_leaves = len(jax.tree_util.tree_leaves(controller.gains))
        self._rest = jax.tree_util.tree_leaves(controller)[self._n_gain_leaves:]
        self._gain_order = names

    def initial(self) -> dict[str, np.ndarray]:
        """The coordinates of the starting gains."""
        g, theta = self.controller0.gains, {}
        for grp in self.groups:
            if grp.kind == "positive":
                theta[grp.fields[0]] = np.log(np.atleast_1d(np.asarray(getattr(g, grp.fields[0]), float)))
                continue
            kp, kd, ki = (np.atleast_1d(np.asarray(getattr(g, n), float)) for n in grp.fields)
            theta[grp.fields[0]], theta[grp.fields[1]] = np.log(kp), np.log(kd)
            if any(grp.integral):
                r = np.clip(np.where(grp.integral, ki / (kp * kd * _KI_SHRINK), 0.5), 1e-12, 1 - 1e-12)
                theta[grp.fields[2]] = np.log(r / (1 - r))
        return theta

    def gains(self, theta: dict[str, Any]) -> dict[str, Any]:
        """The gains (arrays of each field) of coordinates ``theta``; jax-traceable."""
        cap = math.log(GAIN_MAX)
        pos = lambda t: jnp.exp(jnp.minimum(t, cap))
        out: dict[str, Any] = {}
        for grp in self.groups:
            if grp.kind == "positive":
                out[grp.fields[0]] = pos(theta[grp.fields[0]])
                continue
            kp, kd = pos(theta[grp.fields[0]]), pos(theta[grp.fields[1]])
            out[grp.fields[0]], out[grp.fields[1]] = kp, kd
            if any(grp.integral):
                mask = jnp.asarray(grp.integral)
                # strictly inside the Routh-Hurwitz bound, also where sigmoid rounds to 1
                ki = kp * kd * _KI_SHRINK * jax.nn.sigmoid(jnp.clip(theta[grp.fields[2]], -30.0, 30.0))
                out[grp.fields[2]] = jnp.where(mask, jnp.minimum(ki, GAIN_MAX), 0.0)
            else:
                out[grp.fields[2]] = jnp.zeros_like(kp)
        return out

    def controller(self, theta: dict[str, Any]) -> AbstractController:
        """The controller of coordinates ``theta`` (gains as data; what the controller derives from
        its gains, such as the logged Lyapunov matrices, stays that of the starting gains)."""
        gains = self.gains(theta)
        leaves = []
        for name in self._gain_order:
            v = gains[name]
            leaves.extend(v[i] for i in range(v.shape[0]))
        return jax.tree_util.tree_unflatten(self._treedef, leaves + list(self._rest))

    def concrete(self, theta: dict[str, Any]) -> AbstractController:
        """The controller of ``theta`` with Python-float gains, checked as any controller."""
        g = {k: tuple(float(x) for x in np.asarray(v)) for k, v in self.gains(theta).items()}
        g = {k: (v if isinstance(getattr(self.controller0.gains, k), tuple) else v[0]) for k, v in g.items()}
        return self.controller0.replace_gains(**g)

    def columns(self) -> list[str]:
        """Names of the gains, one per number (``kp_0, kp_1, ...``), as in ``history.csv``."""
        return [f"{n}_{i}" for grp in self.groups for n in grp.fields for i in range(grp.size)]

    def flat(self, theta: dict[str, Any]) -> np.ndarray:
        """The gains of ``theta`` as one vector, in the order of :meth:`columns`."""
        g = self.gains(theta)
        return np.concatenate([np.atleast_1d(np.asarray(g[n], float)) for grp in self.groups
                               for n in grp.fields])


# -- the objective of a flight ------------------------------------------------------------------

def integral_cost(objective: Objective, int_e_sq: Any, int_u_sq: Any, unallocated_sq: Any,
                  end_time: Any, vehicle: Any, horizon: float, xp: Any = jnp,
                  shortfall: Any = None) -> tuple[Any, Any, Any, Any]:
    """``J`` of the module docstring from a flight's integrals: ``int |e|^2``, ``int (u1^2 +
    u2^2)``, the integral of the squared unallocated wrench ``(..., 4)``, the end time and (the
    thrust-margin term, which only shapes a gradient) ``int shortfall^2`` or ``None`` to leave it
    out; ``xp`` is ``jax.numpy`` or ``numpy``.  Returns ``(J, scaled effort, scaled unallocated,
    fraction not flown)``; the gradient path (:func:`cost_terms`) and the robust tuning
    (:func:`birotor.robust.flight_cost`) both use it."""
    mg = vehicle.m * vehicle.g
    ua = unallocated_sq
    u2 = int_u_sq / mg**2  # Table 4: int u1^2 + int u2^2
    sat = (ua[..., 0] + ua[..., 1]) / mg**2 + (ua[..., 2] + ua[..., 3]) / (mg * vehicle.l) ** 2
    incomplete = xp.maximum(1.0 - end_time / horizon, 0.0)
    weighted = objective.error * int_e_sq + objective.effort * u2 + objective.unallocated * sat
    if shortfall is not None:
        weighted = weighted + objective.singular * shortfall
    return weighted / horizon + objective.incomplete * incomplete, u2, sat, incomplete


def cost_terms(out: dict[str, Any], objective: Objective, vehicle: Any, horizon: float,
               row_dt: float) -> dict[str, Any]:
    """The terms of ``J`` (module docstring) from a flight's outputs (:func:`birotor.make_flight`
    with ``series = "full"``; ``row_dt`` is the time between logged rows)."""
    mg = vehicle.m * vehicle.g
    acc = out["acc"]
    e2 = acc[2] + acc[3] + acc[4]  # Table 4: int ex^2 + int ey^2 + int ez^2
    uz = out["info"]["u_z"]
    short = jnp.maximum(objective.thrust_margin - uz / mg, 0.0)
    sing = row_dt * jnp.sum(jnp.where(out["valid"] | (jnp.arange(uz.shape[-1]) == 0), short * short, 0.0),
                            axis=-1)
    total, u2, sat, incomplete = integral_cost(objective, e2, acc[0] + acc[1], out["unallocated_sq"],
                                               out["end_time"], vehicle, horizon, jnp, sing)
    return {"cost": total, "int_e_sq": e2, "int_u_sq_scaled": u2, "unallocated": sat,
            "thrust_shortfall": sing, "incomplete": incomplete,
            "min_u_z": jnp.min(jnp.where(out["valid"], uz, jnp.inf), axis=-1) / mg}


def schedule_fractions(k: int) -> tuple[float, ...]:
    """The share of the iterations of each of ``k`` stages: half for the first, a fifth for the
    last (the full flight), the rest shared by the others (``k = 2``: 0.8, 0.2)."""
    if k == 1:
        return (1.0,)
    if k == 2:
        return (0.8, 0.2)
    return (0.5, *([0.3 / (k - 2)] * (k - 2)), 0.2)


def default_horizons(duration: float, dt: float | None = None) -> tuple[tuple[float, float], ...]:
    """``((horizon, fraction of the iterations), ...)``: a fifth of the flight for half the
    iterations, half of it for 30 %, all of it for the last 20 %; with ``dt``, each a whole
    number of control periods."""
    hs = [duration / 5.0, duration / 2.0]
    if dt is not None:
        hs = [max(round(h / dt), 1) * dt for h in hs]
    return tuple(zip((*hs, duration), schedule_fractions(3), strict=True))


#: Memory of a checkpointed gradient, per control step and flight (the carry kept for the
#: reverse pass and the logged row with its cotangent): 1.0 GB for a 50 s flight at 1 kHz
#: (``benchmarks/bench_gradient.py``), rounded up.
GRADIENT_BYTES_PER_STEP = 24_000
#: The most memory a tuning gradient may need (:func:`check_tune_memory`).
MAX_TUNE_BYTES = 16 * 2**30


def stage_config(cfg: Any, horizon: float, source: str = "--horizons") -> Any:
    """The flight of a stage: ``cfg`` for ``horizon`` seconds, every step logged, unrolled once;
    a horizon that is not a whole number of control periods is refused naming ``source``."""
    try:
        return dataclasses.replace(cfg, duration=horizon, series="full", unroll=1, log_every=1)
    except ConfigError as exc:
        raise ConfigError(f"{source}: a stage of {horizon:g} s cannot be flown: {exc}") from None


def check_tune_memory(cfg: Any, batch: int, source: str = "tune") -> None:
    """Refuse a tuning whose gradient would not fit in :data:`MAX_TUNE_BYTES`."""
    need = batch * cfg.n_steps * GRADIENT_BYTES_PER_STEP
    if need > MAX_TUNE_BYTES:
        raise ConfigError(f"{source}: a gradient of {batch} flight(s) of {cfg.n_steps} steps needs about "
                          f"{need / 2**30:.0f} GiB (about {GRADIENT_BYTES_PER_STEP // 1000} kB a step "
                          f"and a flight), more than {MAX_TUNE_BYTES / 2**30:g} GiB: tune fewer "
                          "vehicles (--batch) or a shorter flight (--duration)")


def stage_iterations(schedule: Sequence[tuple[float, float]], iterations: int) -> list[int]:
    """Iterations per stage, in proportion to the fractions; the last stage gets at least one."""
    cum = np.cumsum([f for _, f in schedule])
    ends = [min(int(round(c / cum[-1] * iterations)), iterations - 1) for c in cum[:-1]]
    ends = [*np.maximum.accumulate(ends).tolist(), iterations] if ends else [iterations]
    return [int(b - a) for a, b in zip([0, *ends[:-1]], ends, strict=True)]


#: A step whose cost exceeds this many times the stage's best is not stepped from (:func:`tune`).
BLOWUP = 3.0

#: The thrust floor (a fraction of ``m g``, :class:`~birotor.controllers.cascade.LoopOptions`
#: ``min_thrust``) of the flights flown while tuning, where the controller has a lower one.
TUNE_MIN_THRUST = 0.05


@dataclasses.dataclass
class TuneResult:
    """What :func:`tune` found: the best coordinates on the full horizon, its controller (with
    the options it was given), and the history (one dict per iteration) and stages."""

    theta: dict[str, np.ndarray]
    controller: AbstractController
    best_cost: float
    best_iteration: int
    initial_cost: float  # of the starting gains, on the full horizon
    best_costs: list[float]  # per flight of the batch
    initial_costs: list[float]
    history: list[dict[str, Any]]
    stages: list[dict[str, Any]]
    space: GainSpace
    #: whether the result's flights keep the demanded ``u_z`` above the thrust floor of tuning
    #: (then they fly the same without it); false when no iterate on the full horizon did
    floor_free: bool = True


def tuning_controller(controller: AbstractController) -> AbstractController:
    """The controller flown while tuning: with a thrust floor of at least
    :data:`TUNE_MIN_THRUST` where it has the option.

    A demand for a downward thrust (``u_z <= 0``) ends a flight as ``singular``, and a flight
    that ends early has small integrals: its cost jumps, and has no gradient toward the gains
    that fly.  With the floor such a demand saturates instead (the flight goes on), and the
    objective's thrust-margin term penalises the demand smoothly.
    """
    floor = getattr(controller.gains, "min_thrust", None)
    if floor is not None and floor < TUNE_MIN_THRUST:
        return controller.replace_gains(min_thrust=TUNE_MIN_THRUST)
    return controller


def make_loss(space: GainSpace, reference: Any, cfg: Any, objective: Objective, plant: Any, x0: Any,
              keys: Any, batched: bool, sensors: Any = None, wind: Any = None,
              ) -> Callable[[float], Callable]:
    """``horizon -> loss(theta) -> (cost, terms)``: the mean :func:`cost_terms` of the flights of
    the controller of ``theta`` on ``plant`` from ``x0`` with ``keys`` (all three batched along
    their first axis when ``batched``).  Every step is logged (``u_z`` of each step enters the
    thrust-margin term); each control step is a ``jax.checkpoint``."""
    from birotor.sensors import IDEAL
    from birotor.sim import has_limits, make_flight
    from birotor.wind import STILL

    vehicle = space.controller0.vehicle
    limited = has_limits(plant.vehicle)

    def for_horizon(horizon: float) -> Callable:
        c = stage_config(cfg, horizon)
        flight = make_flight(reference, c, IDEAL if sensors is None else sensors,
                             STILL if wind is None else wind, limited, checkpoint=True)
        fly = jax.vmap(flight, in_axes=(None, 0, 0, 0)) if batched else flight

        def loss(theta: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
            out = fly(space.controller(theta), plant, x0, keys)
            terms = cost_terms(out, objective, vehicle, c.n_steps * c.dt, c.dt)
            per_flight, min_uz = terms["cost"], jnp.min(terms.pop("min_u_z"))
            terms = {k: jnp.mean(v) for k, v in terms.items()}
            return terms["cost"], {**terms, "per_flight": per_flight, "min_u_z": min_uz}

        return loss

    return for_horizon


def tune(controller: AbstractController, reference: Any, cfg: Any, plant: Any, x0: Any, keys: Any,
         objective: Objective | None = None, batched: bool = False, sensors: Any = None,
         wind: Any = None, iterations: int = 200, learning_rate: float = 0.05, clip_norm: float = 1.0,
         schedule: Sequence[tuple[float, float]] | None = None,
         progress: Callable[[dict[str, Any]], None] | None = None) -> TuneResult:
    """Tune ``controller``'s gains on ``reference`` for a flight of ``cfg.duration`` seconds.

    Adam (``learning_rate``) on the coordinates of :class:`GainSpace`, the gradient's global
    norm clipped to ``clip_norm``.  ``plant``, ``x0`` (a :class:`~birotor.conventions.State`)
    and ``keys`` (raw run keys) are one flight, or a batch along their first axis with
    ``batched`` (robust tuning: the mean cost).  The flights are those of
    :func:`tuning_controller`.  Each stage of ``schedule`` (``((horizon, fraction), ...)``,
    default :func:`default_horizons`) jits its ``value_and_grad`` once, and starts from the best,
    on its horizon, of where the last stage ended, the last stage's best iterate and the starting
    gains (gains tuned on a short flight can fail later in a long one).  An iterate whose cost or
    gradient is not finite, or whose cost exceeds :data:`BLOWUP` times the stage's best (the step
    went over a cliff), is not stepped from: the coordinates go back to the stage's best iterate
    and Adam starts afresh with half the learning rate (down to 1/64 of it; ``accepted`` and
    ``learning_rate`` in the history).  The result is the best iterate on the full horizon whose
    flights keep the demanded ``u_z`` above the thrust floor (so they fly the same without it),
    or the starting gains where none is better (``best_iteration = -1``); where no iterate keeps
    above it, the best of all (``floor_free = False``).  Run it under :data:`~birotor.sim.float64`.
    """
    import optax

    objective = Objective() if objective is None else objective
    if not (isinstance(iterations, int) and iterations >= 1):
        raise ConfigError(f"tune: iterations must be an integer >= 1, got {iterations!r}")
    if schedule is not None:
        schedule = tuple(schedule)
        bad = [s for s in schedule if not (len(s) == 2 and s[0] > 0 and s[1] > 0)]
        if not schedule or bad or not math.isclose(schedule[-1][0], cfg.duration):
            raise ConfigError(f"tune: schedule must be ((horizon > 0, fraction > 0), ...) ending with the "
                              f"whole flight ({cfg.duration:g} s), got {schedule!r}")
    space = GainSpace(tuning_controller(controller))
    losses = make_loss(space, reference, cfg, objective, plant, x0, keys, batched, sensors, wind)
    schedule = tuple(schedule if schedule is not None else default_horizons(cfg.duration, cfg.dt))
    for h, _ in schedule:
        stage_config(cfg, h, "tune: schedule")
    counts = stage_iterations(schedule, iterations)
    make_opt = lambda lr: optax.chain(optax.clip_by_global_norm(clip_norm), optax.adam(lr))
    lr = learning_rate
    opt = make_opt(lr)
    theta = {k: jnp.asarray(v) for k, v in space.initial().items()}
    state = opt.init(theta)
    history: list[dict[str, Any]] = []
    stages: list[dict[str, Any]] = []
    theta0 = theta
    candidates: list[tuple[str, Any]] = []
    # the thrust floor of the flights flown (the demanded u_z, before it, is logged): gains whose
    # flights keep u_z above it fly the same without it
    floor = float(getattr(space.controller0.gains, "min_thrust", 0.0))
    any_feasible = False
    best_theta, best_cost, best_it, best_costs = theta, math.inf, -1, []
    it = 0
    for si, ((horizon, _), n) in enumerate(zip(schedule, counts, strict=True)):
        final = si == len(schedule) - 1
        if n == 0:
            continue
        t0 = time.perf_counter()
        vg = jax.jit(jax.value_and_grad(losses(horizon), has_aux=True))
        stage_best, stage_theta = math.inf, theta
        compile_s = None
        start = "continued"
        lr = learning_rate  # each stage starts with the full step (Adam's moments carry over)
        opt = make_opt(lr)
        if candidates:  # gains tuned on a shorter flight may fail on this one: start from the
            # best, on this horizon, of where the last stage ended, its best and the start
            costs = [float(vg(c)[0][0]) for _, c in candidates]
            costs = [c if math.isfinite(c) else math.inf for c in costs]
            k = int(np.argmin(costs))
            start = candidates[k][0]
            if k:
                theta, state = candidates[k][1], opt.init(candidates[k][1])
            compile_s = time.perf_counter() - t0  # compilation and the candidates' evaluation
        for _ in range(n):
            t1 = time.perf_counter()
            (cost, terms), grad = vg(theta)
            cost = float(cost)
            gnorm = float(jnp.sqrt(sum(jnp.sum(g * g) for g in jax.tree_util.tree_leaves(grad))))
            if compile_s is None:
                compile_s = time.perf_counter() - t0
            finite = math.isfinite(cost) and math.isfinite(gnorm)
            # a step that made the cost blow up (over a cliff: a flight that saturates for good)
            # is not stepped from
            accepted = finite and cost <= BLOWUP * stage_best
            row = {"iteration": it, "stage": si, "horizon": horizon, "cost": cost, "grad_norm": gnorm,
                   "finite": finite, "accepted": accepted, "learning_rate": lr,
                   **{k: float(v) for k, v in terms.items() if k not in ("cost", "per_flight")},
                   "floor_free": float(terms["min_u_z"]) > floor,
                   "gains": space.flat(theta), "seconds": time.perf_counter() - t1}
            history.append(row)
            if finite and cost < stage_best:
                stage_best, stage_theta = cost, theta
            if final and finite:  # the result: the best iterate whose flights never used the floor
                feasible = float(terms["min_u_z"]) > floor
                take = ((feasible and (not any_feasible or cost < best_cost))
                        or (not feasible and not any_feasible and cost < best_cost))
                if take:
                    best_cost, best_theta, best_it = cost, theta, it
                    best_costs = np.atleast_1d(np.asarray(terms["per_flight"], float)).tolist()
                any_feasible = any_feasible or feasible
            if accepted:
                updates, state = opt.update(grad, state, theta)
                theta = optax.apply_updates(theta, updates)
            else:  # back to the stage's best, with a fresh Adam of half the step
                lr = max(0.5 * lr, learning_rate / 64)
                opt = make_opt(lr)
                if not math.isfinite(stage_best):  # no finite point yet: toward the start
                    stage_theta = jax.tree_util.tree_map(lambda a, b: 0.5 * (a + b), theta, theta0)
                theta, state = stage_theta, opt.init(stage_theta)
            it += 1
            if progress is not None:
                progress({**row, "total": iterations, "best": stage_best})
        stages.append({"horizon": horizon, "iterations": n, "compile_s": compile_s, "start": start,
                       "seconds": time.perf_counter() - t0, "best_cost": stage_best})
        candidates = [("continued", theta), (f"best of stage {si}", stage_theta), ("start", theta0)]
        if final:  # the starting gains on the full horizon, for the before/after comparison
            (c0, terms0), _ = vg(theta0)
            initial_cost = float(c0)
            initial_costs = np.atleast_1d(np.asarray(terms0["per_flight"], float)).tolist()
            start_feasible = float(terms0["min_u_z"]) > floor
            # never worse than where it started (among gains whose flights never used the floor)
            if (start_feasible and (initial_cost <= best_cost or not any_feasible)
                    or not any_feasible and initial_cost <= best_cost):
                best_cost, best_theta, best_it, best_costs = initial_cost, theta0, -1, initial_costs
                any_feasible = start_feasible
    if not math.isfinite(best_cost):
        raise ConfigError("tune: no iterate on the full horizon gave a finite cost; the flight "
                          "fails for every gain set tried (try a smaller --learning-rate)")
    best_np = {k: np.asarray(v) for k, v in best_theta.items()}
    if best_it == -1:  # the starting gains, as they were given (not through exp(log(.)))
        tuned = concrete_controller(controller)
    else:
        opts = {f.name: getattr(controller.gains, f.name) for f in dataclasses.fields(controller.gains)
                if not f.metadata.get("gain")}
        tuned = space.concrete(best_np).replace_gains(**opts)
    return TuneResult(best_np, tuned, best_cost, best_it, initial_cost, best_costs,
                      initial_costs, history, stages, space, any_feasible)
