"""Fixed-step closed-loop simulation: controller at the control rate, zero-order hold, RK4 plant.

One code path serves a single run and a batch: the single-run function is written once;
:func:`simulate` runs it under ``jit`` and :func:`simulate_batch` under ``jit(vmap(...))`` over
initial states and plant parameters (see :func:`_run_batch` for why batches are padded).  The
time loop is a ``lax.scan`` whose carry holds the state as a tuple of scalars
(see :class:`~birotor.conventions.State`).

Each control step ``k`` (time ``t_k = k dt``):

1. the controller maps ``(t_k, x_k, ref(t_k))`` to virtual inputs ``u`` (eq. 22);
2. the controller's allocation (with its nominal vehicle) turns them into rotor speeds and
   tilts (eq. 32-35), which the plant's limits clip (saturation is counted);
3. the plant's wrench from the clipped actuators (eq. 11-25) is held over the step while RK4
   integrates eq. (29) with ``substeps`` substeps.

A run stops advancing (its state is frozen and the rest of its rows marked invalid) as soon as
the state is not finite, leaves the envelope of :class:`SimConfig`, or the controller reports a
singular demand; the :class:`Status`, time and reason are returned with everything computed.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from birotor.allocation import actuators_from_inputs, saturate
from birotor.config import ConfigError
from birotor.controllers.base import AbstractController, logged_info_keys
from birotor.conventions import N_STATES, Actuators, Inputs, State, state_from_array
from birotor.dynamics import Wrench, actuator_wrench, derivative_from_wrench
from birotor.metrics import METRIC_KEYS
from birotor.references import RefSample
from birotor.vehicle import Vehicle

jax.config.update("jax_enable_x64", True)


class Status(enum.IntEnum):
    """Outcome of a run (stored per run in a batch)."""

    OK = 0  # ran to the end, no actuator ever clipped
    SATURATED = 1  # ran to the end, but actuators or commands were clipped at some steps
    NAN = 2  # the state stopped being finite
    DIVERGED = 3  # the state left the envelope of SimConfig
    SINGULAR = 4  # the controller could not realise its demand (e.g. u_z <= 0)

    @property
    def failed(self) -> bool:
        return self >= Status.NAN


STATUS_REASONS = {
    Status.OK: "completed",
    Status.SATURATED: "completed with actuator saturation",
    Status.NAN: "state became non-finite",
    Status.DIVERGED: "state left the envelope",
    Status.SINGULAR: "controller demand not realisable (u_z <= 0)",
}


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Simulation settings.

    Attributes
    ----------
    duration : simulated time (s).  dt : control period (s), default 1 ms (1 kHz).
    substeps : RK4 steps per control period.  log_every : keep every n-th control step.
    max_position, max_speed : envelope on ``|x|, |y|, |z|`` (m) and on each velocity (m/s).
    max_tilt : envelope on ``|phi|`` and ``|theta|`` (rad).  max_rate : on each Euler rate (rad/s).
    unroll : control steps unrolled per scan iteration (a speed knob, results unchanged).
    """

    duration: float = 50.0
    dt: float = 1e-3
    substeps: int = 1
    log_every: int = 1
    max_position: float = 1e4
    max_speed: float = 1e3
    max_tilt: float = 0.5 * math.pi
    max_rate: float = 1e3
    unroll: int = 4

    @property
    def n_steps(self) -> int:
        return int(round(self.duration / self.dt))

    def validate(self, source: str) -> None:
        for k in ("duration", "dt", "max_position", "max_speed", "max_tilt", "max_rate"):
            v = getattr(self, k)
            if not v > 0:
                raise ConfigError(f"{source}: '{k}' must be positive, got {v!r}")
        for k in ("substeps", "log_every", "unroll"):
            v = getattr(self, k)
            if not v >= 1:
                raise ConfigError(f"{source}: '{k}' must be an integer >= 1, got {v!r}")
        n = self.duration / self.dt
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise ConfigError(
                f"{source}: 'duration' ({self.duration!r}) must be a whole number of 'dt' ({self.dt!r})"
            )
        if self.n_steps % self.log_every:
            raise ConfigError(
                f"{source}: 'log_every' ({self.log_every}) must divide the number of steps "
                f"({self.n_steps})"
            )


@dataclasses.dataclass
class Result:
    """Everything a run computed, as NumPy arrays (a leading batch axis for batches).

    ``t, state, ref, inputs, actuators, info[key], valid`` are per logged row; ``inputs`` and
    ``actuators`` are what the plant received over the step starting at that row.  ``ref``
    holds ``(x_r, y_r, z_r, psi_r)``.  ``metrics`` holds the Table 4 integrals over the valid
    part of the run (accumulated at every control step, whatever ``log_every``).
    """

    t: np.ndarray
    state: np.ndarray
    ref: np.ndarray
    inputs: np.ndarray
    actuators: np.ndarray
    info: dict[str, np.ndarray]
    valid: np.ndarray
    final_state: np.ndarray
    status: np.ndarray
    end_time: np.ndarray
    saturated_steps: np.ndarray
    metrics: dict[str, np.ndarray]

    def status_enum(self) -> Status:
        """The status of a single run."""
        return Status(int(self.status))


def _rk4(s: State, w: Wrench, plant: Vehicle, h: float, n: int) -> State:
    """``n`` RK4 steps of size ``h`` of eq. (29) (eq. 17 and 27) with the wrench ``w`` held."""

    def f(x: State) -> State:
        return derivative_from_wrench(x, w, plant)

    for _ in range(n):
        k1 = f(s)
        k2 = f(State(*(a + 0.5 * h * b for a, b in zip(s, k1, strict=True))))
        k3 = f(State(*(a + 0.5 * h * b for a, b in zip(s, k2, strict=True))))
        k4 = f(State(*(a + h * b for a, b in zip(s, k3, strict=True))))
        s = State(*(a + (h / 6.0) * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
                    for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4, strict=True)))
    return s


def rk4_step(s: State, act: Actuators, plant: Vehicle, dt: float, substeps: int = 1) -> State:
    """Advance the plant (eq. 29) over one control period with actuators held (zero-order hold)."""
    return _rk4(s, actuator_wrench(act, plant), plant, dt / substeps, substeps)


def _make_run(controller: AbstractController, reference: Any, cfg: SimConfig):
    """Build the single-run function ``run(plant, x0) -> dict of arrays`` (pure, jittable)."""
    dt, n_sub = cfg.dt, cfg.substeps
    n_steps, le = cfg.n_steps, cfg.log_every
    n_rows = n_steps // le
    nominal = controller.vehicle

    def envelope_ok(s: State) -> Array:
        pos_ok = (jnp.abs(s.x) <= cfg.max_position) & (jnp.abs(s.y) <= cfg.max_position) & (
            jnp.abs(s.z) <= cfg.max_position)
        vel_ok = (jnp.abs(s.x_dot) <= cfg.max_speed) & (jnp.abs(s.y_dot) <= cfg.max_speed) & (
            jnp.abs(s.z_dot) <= cfg.max_speed)
        ang_ok = (jnp.abs(s.phi) <= cfg.max_tilt) & (jnp.abs(s.theta) <= cfg.max_tilt)
        rate_ok = (jnp.abs(s.phi_dot) <= cfg.max_rate) & (jnp.abs(s.theta_dot) <= cfg.max_rate) & (
            jnp.abs(s.psi_dot) <= cfg.max_rate)
        return pos_ok & vel_ok & ang_ok & rate_ok

    logged_info = logged_info_keys(controller)

    def step(plant: Vehicle, carry: tuple, xs: tuple[Array, RefSample]) -> tuple[tuple, Array]:
        s, cs, status, end_k, n_sat, acc = carry
        k, ref = xs
        alive = status <= Status.SATURATED
        t = k * dt
        u_cmd, cs_new, info = controller.step(t, s, ref, cs)
        act, clipped = saturate(actuators_from_inputs(u_cmd, nominal), plant)
        clipped = clipped | info["cmd_limited"]
        w = actuator_wrench(act, plant)  # eq. (11)-(25), held over the step
        u = Inputs(w.u1, w.u2, w.Mz, w.Mx)  # what the plant receives, eq. (22)/(31)
        s_new = _rk4(s, w, plant, dt / n_sub, n_sub)
        finite = jnp.all(jnp.stack([jnp.isfinite(c) for c in s_new]))
        singular = info["singular"]
        new_status = jnp.where(
            singular, Status.SINGULAR,
            jnp.where(~finite, Status.NAN,
                      jnp.where(~envelope_ok(s_new), Status.DIVERGED,
                                jnp.where(clipped, jnp.maximum(status, Status.SATURATED),
                                          status)))).astype(jnp.int32)
        ok_step = alive & ~singular
        status = jnp.where(alive, new_status, status)
        advance = alive & (status <= Status.SATURATED)
        end_k = jnp.where(advance, k + 1, end_k).astype(jnp.int32)
        n_sat = n_sat + (ok_step & clipped).astype(jnp.int32)
        # Table 4 integrals: ZOH inputs are exact; errors by the left rectangle rule.
        e = (s.x - ref.p[0], s.y - ref.p[1], s.z - ref.p[2])
        incr = (u.u1 * u.u1, u.u2 * u.u2, e[0] * e[0], e[1] * e[1], e[2] * e[2])
        acc = tuple(a + jnp.where(ok_step, dt * d, 0.0) for a, d in zip(acc, incr, strict=True))
        keep = lambda new, old: jax.tree_util.tree_map(lambda a, b: jnp.where(advance, a, b), new, old)
        s_next = keep(s_new, s)
        cs_next = keep(cs_new, cs)
        # one stacked row per step (a single buffer update instead of one per quantity); time,
        # reference and validity are rebuilt after the loop from its inputs and end step
        vals = [*s, *u, *act, *(jnp.asarray(info[kk], dtype=float) for kk in logged_info)]
        row = jnp.stack(jax.lax.optimization_barrier(vals))
        return (s_next, cs_next, status, end_k, n_sat, acc), row

    def run(plant: Vehicle, x0: State) -> dict[str, Any]:
        z = jnp.zeros_like(x0.x)
        cs0 = controller.init(x0, reference.sample(z))
        carry0 = (x0, cs0, jnp.asarray(Status.OK, dtype=jnp.int32), jnp.asarray(0, dtype=jnp.int32),
                  jnp.asarray(0, dtype=jnp.int32), tuple(z for _ in METRIC_KEYS[:5]))
        stepf = functools.partial(step, plant)
        # the reference does not depend on the run: sampled once, outside the loop
        ks = jnp.arange(n_steps)
        refs = reference.sample(ks * dt)
        if le == 1:
            carry, rows = jax.lax.scan(stepf, carry0, (ks, refs), unroll=cfg.unroll)
        else:
            blocks = jax.tree_util.tree_map(lambda a: a.reshape(n_rows, le), (ks, refs))

            def block(c: tuple, xs: tuple) -> tuple[tuple, Array]:
                c, first = stepf(c, jax.tree_util.tree_map(lambda a: a[0], xs))
                rest = jax.tree_util.tree_map(lambda a: a[1:], xs)
                c, _ = jax.lax.scan(stepf, c, rest, unroll=min(cfg.unroll, le - 1) or 1)
                return c, first
            carry, rows = jax.lax.scan(block, carry0, blocks)
        s_end, _, status, end_k, n_sat, acc = carry
        ref_end = reference.sample(end_k * dt)
        final_err = jnp.sqrt((s_end.x - ref_end.p[0]) ** 2 + (s_end.y - ref_end.p[1]) ** 2
                             + (s_end.z - ref_end.p[2]) ** 2)
        k_rows = ks[::le]
        # a row is valid if its state was inside the envelope; a singular step's row is not
        valid = k_rows < end_k + (status != Status.SINGULAR)
        return {
            "t": k_rows * dt, "state": rows[:, 0:12],
            "ref": jnp.stack([refs.p[0][::le], refs.p[1][::le], refs.p[2][::le], refs.psi[::le]], -1),
            "inputs": rows[:, 12:16], "actuators": rows[:, 16:20],
            "info": {kk: rows[:, 20 + i] for i, kk in enumerate(logged_info)},
            "valid": valid, "final_state": jnp.stack(s_end, -1), "status": status,
            "end_time": end_k * dt, "saturated_steps": n_sat, "acc": acc, "final_error": final_err,
        }

    return run


#: Batches are padded to a multiple of this many runs (see :func:`_run_batch`).
BATCH_MULTIPLE = 8


@functools.lru_cache(maxsize=32)
def _compiled(controller: AbstractController, reference: Any, cfg: SimConfig, batched: bool):
    """The jitted run (``vmap``-ed when ``batched``) for one (controller, reference, settings)."""
    run = _make_run(controller, reference, cfg)
    return jax.jit(jax.vmap(run) if batched else run)


def _run_batch(controller: AbstractController, reference: Any, cfg: SimConfig,
               plants: Vehicle, xs: State) -> dict[str, Any]:
    """Run a batch, padded to a multiple of :data:`BATCH_MULTIPLE` runs by repeating its last.

    On FMA-capable CPUs XLA's vectorised loop body and the scalar code of a single run agree
    bit for bit, but the remainder loop that handles the last few elements of a batch whose
    size is not a multiple of the vector width does not (it does not contract ``a*b + c``
    into FMAs).  Padding keeps every run of a batch in the vector body, so a batch equals a
    loop of single runs exactly (``tests/test_simulate.py::test_batch_equals_loop_exactly``).
    """
    n = xs.x.shape[0]
    pad = -n % BATCH_MULTIPLE
    if pad:
        rep = lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], pad, axis=0)], axis=0)
        xs = jax.tree_util.tree_map(rep, xs)
        plants = jax.tree_util.tree_map(rep, plants)
    out = _compiled(controller, reference, cfg, True)(plants, xs)
    return jax.tree_util.tree_map(lambda a: a[:n], out) if pad else out


def _to_result(out: dict[str, Any], cfg: SimConfig) -> Result:
    from birotor.metrics import finish_metrics

    o = jax.device_get(out)
    acc = o.pop("acc")
    metrics = finish_metrics(acc, o["end_time"], o.pop("final_error"), o["state"], o["ref"],
                             o["valid"])
    return Result(
        t=np.asarray(o["t"]), state=np.asarray(o["state"]), ref=np.asarray(o["ref"]),
        inputs=np.asarray(o["inputs"]), actuators=np.asarray(o["actuators"]),
        info={k: np.asarray(v) for k, v in o["info"].items()},
        valid=np.asarray(o["valid"]),
        final_state=np.asarray(o["final_state"]), status=np.asarray(o["status"]),
        end_time=np.asarray(o["end_time"]), saturated_steps=np.asarray(o["saturated_steps"]),
        metrics=metrics,
    )


def _initial_state(x0: Any, shape: tuple[int, ...] = ()) -> State:
    if x0 is None:
        a = jnp.zeros((*shape, N_STATES))
    else:
        a = jnp.asarray(x0, dtype=float)
        if a.shape[-1:] != (N_STATES,):
            raise ConfigError(f"initial state must have {N_STATES} entries, got shape {a.shape}")
        if not bool(jnp.all(jnp.isfinite(a))):
            raise ConfigError("initial state must be finite")
    return state_from_array(a)


#: Largest log the simulator will allocate (bytes); beyond it, ask for --log-every.
MAX_LOG_BYTES = 4 * 2**30


def _check_run(controller: AbstractController, cfg: SimConfig, xs: State, n_runs: int = 1) -> None:
    """Refuse settings that cannot run: dt mismatch, an oversized log, a start off the envelope."""
    if not math.isclose(controller.dt, cfg.dt):
        raise ConfigError(f"controller dt ({controller.dt}) differs from simulation dt ({cfg.dt})")
    n_cols = 20 + len(logged_info_keys(controller))
    size = n_runs * (cfg.n_steps // cfg.log_every) * n_cols * 8
    if size > MAX_LOG_BYTES:
        need = math.ceil(size / MAX_LOG_BYTES) * cfg.log_every
        raise ConfigError(
            f"the log would take {size / 2**30:.1f} GiB ({cfg.n_steps} steps x {n_runs} run(s)); "
            f"log fewer rows with --log-every {need} (sim.log_every) or a shorter duration")
    ref_size = cfg.n_steps * 8 * 8  # the reference, sampled once for every step
    if ref_size > MAX_LOG_BYTES:
        raise ConfigError(f"{cfg.n_steps} steps need {ref_size / 2**30:.1f} GiB for the reference "
                          "alone; simulate in shorter pieces (duration) or with a larger dt")
    checks = (("position", (xs.x, xs.y, xs.z), cfg.max_position),
              ("speed", (xs.x_dot, xs.y_dot, xs.z_dot), cfg.max_speed),
              ("roll/pitch", (xs.phi, xs.theta), cfg.max_tilt),
              ("angular rate", (xs.phi_dot, xs.theta_dot, xs.psi_dot), cfg.max_rate))
    for what, comps, lim in checks:
        worst = max(float(jnp.max(jnp.abs(c))) for c in comps)
        if worst > lim:
            raise ConfigError(f"initial state outside the envelope: {what} {worst:g} exceeds {lim:g}")


def simulate(
    controller: AbstractController, reference: Any, cfg: SimConfig | None = None,
    plant: Vehicle | None = None, x0: Any = None,
) -> Result:
    """Simulate one closed-loop run.

    Parameters
    ----------
    controller : a controller from :func:`~birotor.controllers.make_controller`; its vehicle is
        the controller's model.
    reference : a reference path (:mod:`birotor.references`).
    cfg : simulation settings (default :class:`SimConfig`).
    plant : the simulated vehicle (default: the controller's own vehicle, i.e. no model error).
    x0 : initial state, 12 entries in the order of eq. (36) (default: at rest at the origin).
    """
    cfg = cfg or SimConfig()
    plant = plant or controller.vehicle
    xs = _initial_state(x0)
    _check_run(controller, cfg, xs)
    out = _compiled(controller, reference, cfg, False)(plant, xs)
    return _to_result(out, cfg)


def simulate_batch(
    controller: AbstractController, reference: Any, cfg: SimConfig | None = None,
    plants: Vehicle | None = None, x0: Any = None, n: int | None = None,
) -> Result:
    """Simulate a batch of runs on the same code path as :func:`simulate` (``vmap``).

    ``x0`` is ``(n, 12)`` (or ``None`` with ``n`` given: all at rest at the origin); ``plants``
    is a :class:`Vehicle` whose numeric fields are arrays of shape ``(n,)`` (see
    :func:`stack_vehicles`), or ``None`` for the controller's vehicle in every run.
    """
    cfg = cfg or SimConfig()
    if x0 is None and n is None:
        raise ConfigError("simulate_batch needs x0 of shape (n, 12) or n")
    xs = _initial_state(x0, (n,) if x0 is None else ())
    if xs.x.ndim != 1:
        raise ConfigError(f"simulate_batch needs x0 of shape (n, 12), got {tuple(xs.x.shape) + (12,)}")
    nb = xs.x.shape[0]
    if n is not None and n != nb:
        raise ConfigError(f"simulate_batch: n={n} but x0 holds {nb} initial states")
    _check_run(controller, cfg, xs, nb)
    if plants is None:
        plants = stack_vehicles([controller.vehicle] * nb)
    n_plants = {np.shape(leaf)[0] if np.ndim(leaf) else None
                for leaf in jax.tree_util.tree_leaves(plants)}
    if n_plants != {nb}:
        raise ConfigError(f"simulate_batch: plants must hold {nb} vehicles (stack_vehicles), "
                          f"got leading sizes {sorted(map(str, n_plants))}")
    out = _run_batch(controller, reference, cfg, plants, xs)
    return _to_result(out, cfg)


def stack_vehicles(vehicles: list[Vehicle]) -> Vehicle:
    """Stack vehicles into one whose numeric fields are arrays (for :func:`simulate_batch`)."""
    return jax.tree_util.tree_map(lambda *xs: jnp.asarray(xs, dtype=float), *vehicles)
