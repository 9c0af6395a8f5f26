"""The public entry points, :func:`simulate` and :func:`simulate_batch`: what they check before
anything is compiled, the compiled flights they share, and the vehicle stacking of a batch.

Gains are data everywhere: one compiled flight (per reference, settings, components and
controller structure) flies every gain set, single or batched.  The contract on numbers: the
same inputs and seed give bit-identical results (in one process and across processes); a run
inside a batch equals the same run alone to round-off (1e-12 relative), since XLA's vector code
of a batch and the scalar code of a single run contract products into FMAs differently.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from birotor import cancel
from birotor.components import Component, active
from birotor.config import ConfigError, shorten
from birotor.controllers.base import AbstractController, concrete_controller, controller_batch_size
from birotor.conventions import N_STATES, state_from_array
from birotor.noise import check_seed
from birotor.plants import AbstractPlant, as_plant
from birotor.recorder import layout_for
from birotor.sensors import SensorModel, key_data
from birotor.sim.loop import check_types, make_flight
from birotor.sim.outcome import Result, Status, reasons, to_result
from birotor.sim.settings import SimConfig, envelope_violation, float64
from birotor.vehicle import Vehicle
from birotor.wind import WindModel

#: About how many run-steps (runs x control steps) one segment of a flight holds: Ctrl-C stops a
#: run between two segments, so a segment lasts well under a second (a paper-plant step of a
#: single run takes about 10 us, of a large batch about 0.3 us per run; a MuJoCo step more).
SEGMENT_WORK = 2**16


def segment_steps(cfg: SimConfig, n_runs: int, cost: float = 1.0) -> int:
    """The length of the segments a flight of ``n_runs`` runs is flown in: ``n_steps`` split in
    equal parts of at most about :data:`SEGMENT_WORK` / (``n_runs`` x ``cost``) steps (at least
    1024, so that a segment's own cost, a few ms, stays near 1 % of a batch's; ``cost``: the
    plant's ``step_cost``), each a multiple of ``log_every`` (the last part is padded with steps
    that change nothing)."""
    n, le = cfg.n_steps, cfg.log_every
    target = max(1024, int(SEGMENT_WORK / max(1, n_runs) / max(1.0, cost)))
    if n <= target:
        return n
    parts = -(-n // target)
    length = -(-n // parts)
    return -(-length // le) * le


class Compiled(NamedTuple):
    """The jitted pieces of a flight (:class:`~birotor.sim.loop.Flight`) and the length of its
    segments."""

    start: Any
    segment: Any
    finish: Any
    length: int


@functools.lru_cache(maxsize=64)
def compiled_flight(reference: Any, cfg: SimConfig, components: tuple[Component, ...], limited: bool,
                    batched: bool, stacked_gains: bool = False, length: int | None = None) -> Compiled:
    """The jitted pieces of the flight ``(controller, plant, ...)``: ``vmap``-ed over plants,
    initial states and keys when ``batched``, and over gain sets too when ``stacked_gains``.
    One per reference, settings, components and segment length; ``jit`` traces again only for
    a new kind of plant or controller structure, never for new gains."""
    f = make_flight(reference, cfg, limited=limited, components=components)
    length = cfg.n_steps if length is None else length
    seg = lambda c, p, carry, key, k0: f.segment(c, p, carry, key, k0, length)
    if not batched:
        return Compiled(jax.jit(f.start), jax.jit(seg), jax.jit(f.finish), length)
    g = 0 if stacked_gains else None
    return Compiled(jax.jit(jax.vmap(f.start, in_axes=(g, 0, 0, 0))),
                    jax.jit(jax.vmap(seg, in_axes=(g, 0, 0, 0, None))),
                    jax.jit(jax.vmap(f.finish, in_axes=(g, 0, 0, 0))), length)


def fly(fn: Compiled, cfg: SimConfig, controller: Any, plant: Any, x0: Any, key: Any) -> dict[str, Any]:
    """Fly a compiled flight segment by segment (the rows gathered on the host); Ctrl-C raises
    ``KeyboardInterrupt`` between two segments, when the computation has ended.

    Without logged rows (``series = "none"``: a study, a tuning's generation) the flight stops
    after the segment in which its last run ended: the segments left would change nothing
    (a run that has ended is frozen) and cost as much as any other."""
    carry = fn.start(controller, plant, x0, key)
    n, le = cfg.n_steps, cfg.log_every
    parts = []
    for k0 in range(0, n, fn.length):
        if k0 and cfg.series == "none" and bool(np.all(np.asarray(carry.status) > Status.SATURATED)):
            break  # every run has ended
        cancel.check()  # a Ctrl-C that a callback swallowed (birotor.cancel)
        try:
            carry, rows = fn.segment(controller, plant, carry, key, jnp.asarray(k0, jnp.int32))
        except Exception:
            if cancel.requested():  # a plant's compiled step ended its call on the request
                raise KeyboardInterrupt from None
            raise
        if rows is not None:
            parts.append(np.asarray(rows))
    cancel.check()
    rows = None
    if parts:  # the logged rows: (..., rows, columns), the padding cut off
        axis = parts[0].ndim - 2
        rows = np.concatenate(parts, axis=axis) if len(parts) > 1 else parts[0]
        rows = np.take(rows, np.arange(n // le), axis=axis)
    return jax.device_get(fn.finish(controller, plant, carry, rows))


def has_limits(v: Vehicle) -> bool:
    """Whether any run of ``v`` (one vehicle or a stacked batch) has a finite actuator limit:
    ``omega_min > 0``, a finite ``omega_max`` or a finite ``tilt_max`` (a static fact of the
    compiled loop, :func:`decide_step`)."""
    a = lambda f: np.asarray(getattr(v, f), dtype=float)
    return bool(np.any(a("omega_min") > 0) or np.any(np.isfinite(a("omega_max")))
                or np.any(np.isfinite(a("tilt_max"))))


def _initial_state(x0: Any, shape: tuple[int, ...] = ()) -> np.ndarray:
    """The initial state(s) as a float64 NumPy array ``(..., 12)``, checked."""
    if x0 is None:
        return np.zeros((*shape, N_STATES))
    try:
        if np.iscomplexobj(np.asarray(x0)):
            raise TypeError("complex")
        a = np.array(x0, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ConfigError(f"initial state must be numbers, got {shorten(x0)}") from None
    if a.shape[-1:] != (N_STATES,):
        raise ConfigError(f"initial state must have {N_STATES} entries, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ConfigError("initial state must be finite")
    return a


def check_initial_state(x0: np.ndarray, cfg: SimConfig, source: str = "initial state") -> None:
    """Reject an initial state (or a batch of them) outside the envelope of ``cfg``."""
    for x in np.asarray(x0, dtype=float).reshape(-1, N_STATES):
        v = envelope_violation(x, cfg)
        if v is not None:
            raise ConfigError(f"{source}: the initial state is outside the envelope: {v}")


#: Largest log the simulator will allocate (bytes); beyond it, ask for --log-every.
MAX_LOG_BYTES = 4 * 2**30


def check_resources(controller: AbstractController, cfg: SimConfig, n_runs: int = 1,
                    source: str = "sim") -> None:
    """Refuse a run whose memory would not fit: the log and the sampled reference, each at most
    :data:`MAX_LOG_BYTES`; and a controller built for another ``dt``."""
    if not math.isclose(controller.dt, cfg.dt):
        raise ConfigError(f"{source}: controller dt ({controller.dt}) differs from simulation dt "
                          f"({cfg.dt})")
    n_cols = {"full": layout_for(controller).n_columns, "error": 3, "none": 0}[cfg.series]
    size = n_runs * (cfg.n_steps // cfg.log_every) * n_cols * 8
    if size > MAX_LOG_BYTES:
        least = math.ceil(size / MAX_LOG_BYTES) * cfg.log_every
        need = next((k for k in range(least, cfg.n_steps + 1) if cfg.n_steps % k == 0), None)
        if need is None:
            raise ConfigError(f"{source}: the log of {n_runs} run(s) would take "
                              f"{size / 2**30:.1f} GiB even with one row per run; run fewer at once")
        raise ConfigError(
            f"{source}: the log would take {size / 2**30:.1f} GiB ({cfg.n_steps} steps x {n_runs} "
            f"run(s), at most {MAX_LOG_BYTES / 2**30:g} GiB); log fewer rows with sim.log_every = "
            f"{need} (--log-every {need}) or simulate a shorter duration")
    ref_size = cfg.n_steps * 8 * 8  # the reference, sampled once for every step
    if ref_size > MAX_LOG_BYTES:
        raise ConfigError(f"{source}: {cfg.n_steps} steps need {ref_size / 2**30:.1f} GiB for the "
                          "reference alone; simulate in shorter pieces (duration) or with a larger dt")


def _check_run(controller: AbstractController, reference: Any, cfg: SimConfig, xs: np.ndarray,
               n_runs: int = 1) -> None:
    """Refuse what cannot run, before compiling: wrong types, dt mismatch, an oversized log."""
    check_types(controller, reference, cfg)
    check_resources(controller, cfg, n_runs)
    check_initial_state(xs, cfg)


def _components(sensors: Any, wind: Any, components: Any) -> tuple[Component, ...]:
    """The loop's components (sensors, wind, then the others), checked."""
    if sensors is not None and not isinstance(sensors, SensorModel):
        raise ConfigError(f"sensors must be a SensorModel (birotor.sensors), got {shorten(sensors)}")
    if wind is not None and not isinstance(wind, WindModel):
        raise ConfigError(f"wind must be a WindModel (birotor.wind), got {shorten(wind)}")
    extra = active(components)
    return active(tuple(c for c in (sensors, wind) if c is not None) + extra)


def simulate(
    controller: AbstractController, reference: Any, cfg: SimConfig | None = None,
    plant: Vehicle | AbstractPlant | None = None, x0: Any = None,
    sensors: SensorModel | None = None, seed: int = 0, wind: WindModel | None = None,
    components: tuple[Component, ...] | None = None,
) -> Result:
    """Simulate one closed-loop run.

    Parameters
    ----------
    controller : a controller from :func:`~birotor.controllers.make_controller`; its vehicle is
        the controller's model.
    reference : a reference path (:mod:`birotor.references`).
    cfg : simulation settings (default :class:`SimConfig`).
    plant : what the controller flies against: a plant (:func:`~birotor.plants.make_plant`:
        the paper's model, the exact rigid body or MuJoCo), or a :class:`Vehicle` (the paper's
        model of it).  Default: the paper's model of the controller's own vehicle (no model
        error).
    x0 : initial state, 12 entries in the order of eq. (36) (default: at rest at the origin).
    sensors : what the controller measures (:class:`~birotor.sensors.SensorModel`: noise, bias,
        delay); default ideal (the state itself).
    seed : the run's seed (the components' draws: sensor noise, turbulence;
        :func:`birotor.sensors.key_data`).
    wind : the air (:class:`~birotor.wind.WindModel`: mean wind, Dryden turbulence, gust,
        external load); default still air.
    components : further loop components (:class:`birotor.components.Component`: disturbances,
        loads, sensors of your own), after ``sensors`` and ``wind``.

    Returns
    -------
    Result
        Arrays per logged row, the final (last valid) state, the :class:`Status` and the
        reason the run ended (``res.status_enum()``, ``res.reason()``), and the metrics.
        Runs in float64 without changing JAX's global setting.  A new gain set of the same
        controller reuses the compiled flight.
    """
    cfg = SimConfig() if cfg is None else cfg
    comps = _components(sensors, wind, components)
    key = jnp.asarray(key_data(check_seed(seed)))
    xs = _initial_state(x0)
    if xs.ndim != 1:
        raise ConfigError(f"simulate needs one initial state of 12 entries, got shape {xs.shape} "
                          "(use simulate_batch for several)")
    _check_run(controller, reference, cfg, xs)
    controller = concrete_controller(controller)
    if controller_batch_size(controller) is not None:
        raise ConfigError("simulate flies one controller; a stacked batch of gain sets "
                          "(stack_controllers) goes to simulate_batch")
    plant = as_plant(plant, controller.vehicle)
    if not plant.vehicle.is_single:
        raise ConfigError(f"plant must be one Vehicle of numbers (a stacked batch of vehicles goes "
                          f"to simulate_batch), got {shorten(plant.vehicle)}")
    plant.check(cfg.dt, cfg.substeps, f"plant {plant.name}")
    if wind is not None:
        wind.check_acts(plant.vehicle)
    with float64():
        fn = compiled_flight(reference, cfg, comps, has_limits(plant.vehicle), False,
                             length=segment_steps(cfg, 1, plant.step_cost))
        out = fly(fn, cfg, controller, plant, state_from_array(jnp.asarray(xs)), key)
    why = reasons(jax.tree_util.tree_map(lambda a: np.asarray(a)[None], out), controller, cfg, plant)
    return to_result(out, np.asarray(why[0], dtype=object))


def simulate_batch(
    controller: AbstractController, reference: Any, cfg: SimConfig | None = None,
    plants: Vehicle | AbstractPlant | None = None, x0: Any = None, n: int | None = None,
    sensors: SensorModel | None = None, keys: Any = None, wind: WindModel | None = None,
    components: tuple[Component, ...] | None = None,
) -> Result:
    """Simulate a batch of runs on the same code path as :func:`simulate` (``vmap``).

    ``x0`` is ``(n, 12)`` (or ``None`` with ``n`` given: all at rest at the origin); ``plants``
    is a :class:`Vehicle` whose numeric fields are arrays of shape ``(n,)`` (see
    :func:`stack_vehicles`) or a plant of such a vehicle (``make_plant("rigid", stacked)``),
    or ``None`` for the controller's vehicle in every run.  ``sensors``, ``wind`` and
    ``components`` as for :func:`simulate`; ``keys`` the runs' raw keys ``(n, 2)`` uint32
    (:func:`birotor.sensors.key_data`; default run ``i`` gets ``key_data(0, i)``).
    ``controller`` is one controller for every run, or a batch of ``n`` gain sets
    (:func:`~birotor.controllers.stack_controllers`): run ``i`` then flies gain set ``i``.  A run's
    result does not depend on the other runs of the batch, and equals the single run
    (:func:`simulate`) to round-off (1e-12 relative).  A new gain set of the same structure
    reuses the compiled batch.

    Returns
    -------
    Result
        The same fields as :func:`simulate` with a leading axis of ``n`` runs: ``state`` is
        ``(n, rows, 12)``, ``status`` and ``end_time`` are ``(n,)``, each metric is ``(n,)``.
        ``res.statuses()`` gives every run's :class:`Status`, ``res.reason(i)`` why run ``i``
        ended; a failed run never stops the others.
    """
    cfg = SimConfig() if cfg is None else cfg
    if x0 is None and n is None:
        raise ConfigError("simulate_batch needs x0 of shape (n, 12) or n")
    if n is not None and (isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 1):
        raise ConfigError(f"simulate_batch: n must be an integer >= 1, got {shorten(n)}")
    n = None if n is None else int(n)
    check_types(controller, reference, cfg)
    if x0 is None:
        check_resources(controller, cfg, n)  # before allocating n initial states
    xs = _initial_state(x0, (n,) if x0 is None else ())  # type: ignore[arg-type]
    if xs.ndim != 2:
        raise ConfigError(f"simulate_batch needs x0 of shape (n, 12), got {xs.shape}")
    nb = xs.shape[0]
    if n is not None and n != nb:
        raise ConfigError(f"simulate_batch: n={n} but x0 holds {nb} initial states")
    _check_run(controller, reference, cfg, xs, nb)
    controller = concrete_controller(controller)
    n_ctrl = controller_batch_size(controller)
    if n_ctrl is not None and n_ctrl != nb:
        raise ConfigError(f"simulate_batch: the controller holds {n_ctrl} gain sets "
                          f"(stack_controllers) but x0 holds {nb} initial states")
    if plants is None:
        plants = stack_vehicles([controller.vehicle] * nb)
    if not isinstance(plants, (Vehicle, AbstractPlant)):
        raise ConfigError(f"plants must be a Vehicle of arrays (stack_vehicles) or a plant of one, "
                          f"got {shorten(plants)}")
    plant = as_plant(plants, controller.vehicle, "plants")
    n_plants = {np.shape(leaf)[0] if np.ndim(leaf) else None
                for leaf in jax.tree_util.tree_leaves(plant)}
    if n_plants != {nb}:
        raise ConfigError(f"simulate_batch: plants must hold {nb} vehicles (stack_vehicles), "
                          f"got leading sizes {sorted(map(str, n_plants))}")
    plant.check(cfg.dt, cfg.substeps, f"plant {plant.name}")
    comps = _components(sensors, wind, components)
    if wind is not None:
        wind.check_acts(plant.vehicle)
    if keys is None:
        keys = np.stack([key_data(0, i) for i in range(nb)])
    keys = np.asarray(keys)
    if keys.shape != (nb, 2) or keys.dtype != np.uint32:
        raise ConfigError(f"simulate_batch: keys must be uint32 of shape ({nb}, 2) (key_data), got "
                          f"{keys.dtype} {keys.shape}")
    with float64():
        fn = compiled_flight(reference, cfg, comps, has_limits(plant.vehicle), True, n_ctrl is not None,
                             segment_steps(cfg, nb, plant.step_cost))
        out = fly(fn, cfg, controller, plant, state_from_array(jnp.asarray(xs)), jnp.asarray(keys))
    return to_result(out, reasons(out, controller, cfg, plant))


def stack_vehicles(vehicles: list[Vehicle]) -> Vehicle:
    """Stack checked vehicles into one whose numeric fields are float64 arrays (for
    :func:`simulate_batch`)."""
    if isinstance(vehicles, Vehicle) or not isinstance(vehicles, (list, tuple)):
        raise ConfigError(f"stack_vehicles needs a list of Vehicle objects, got {shorten(vehicles)}")
    if not vehicles or not all(isinstance(v, Vehicle) and v.is_single for v in vehicles):
        raise ConfigError("stack_vehicles needs a non-empty list of Vehicle objects of numbers")
    # the name is a label, not data: the stack carries the first one's
    vehicles = [v if v.name == vehicles[0].name else dataclasses.replace(v, name=vehicles[0].name)
                for v in vehicles]
    return jax.tree_util.tree_map(lambda *xs: np.asarray(xs, dtype=np.float64), *vehicles)


__all__ = ["MAX_LOG_BYTES", "SEGMENT_WORK", "Compiled", "check_initial_state", "check_resources",
           "compiled_flight", "fly", "has_limits", "segment_steps", "simulate",
           "simulate_batch", "stack_vehicles"]
