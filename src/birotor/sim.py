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
import numbers
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from birotor.allocation import actuators_from_inputs, saturate
from birotor.config import ConfigError, Validated, param, shorten
from birotor.controllers.base import AbstractController, logged_info_keys
from birotor.conventions import (
    N_STATES,
    STATE_NAMES,
    Actuators,
    State,
    StateIndex,
    state_from_array,
)
from birotor.dynamics import Wrench, actuator_wrench, derivative_from_wrench
from birotor.metrics import METRIC_KEYS
from birotor.references import RefSample
from birotor.vehicle import Vehicle

#: The simulator computes in float64.  It does not switch JAX's global setting: each public
#: entry point runs under this context (see docs/conventions.md, "Floating point").
float64 = functools.partial(jax.enable_x64, True)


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

    def __str__(self) -> str:
        return self.name.lower()

    def __format__(self, spec: str) -> str:
        return format(str(self), spec)


#: The envelope of a run: (what, state indices, SimConfig limit, unit).  Used by the traced
#: check in the loop, by the check of the initial state, and to explain a diverged run.
ENVELOPE: tuple[tuple[str, tuple[int, ...], str, str], ...] = (
    ("position", (StateIndex.X, StateIndex.Y, StateIndex.Z), "max_position", "m"),
    ("speed", (StateIndex.X_DOT, StateIndex.Y_DOT, StateIndex.Z_DOT), "max_speed", "m/s"),
    ("roll/pitch", (StateIndex.PHI, StateIndex.THETA), "max_tilt", "rad"),
    ("angular rate", (StateIndex.PHI_DOT, StateIndex.THETA_DOT, StateIndex.PSI_DOT), "max_rate",
     "rad/s"),
)


def envelope_ok(s: State, cfg: SimConfig) -> Array:
    """True where the state is inside the envelope of ``cfg`` (traced; any batch shape)."""
    ok = None
    for _, idx, limit, _ in ENVELOPE:
        lim = getattr(cfg, limit)
        for i in idx:
            c = jnp.abs(s[i]) <= lim
            ok = c if ok is None else ok & c
    return ok


def envelope_violation(x: np.ndarray, cfg: SimConfig) -> str | None:
    """The first envelope limit a state (12 values) breaks, in words, or ``None``."""
    for what, idx, limit, unit in ENVELOPE:
        lim = getattr(cfg, limit)
        for i in idx:
            v = float(x[i])
            if not abs(v) <= lim:
                return (f"{what} |{STATE_NAMES[i]}| = {abs(v):.6g} {unit} exceeds "
                        f"sim.{limit} = {lim:g} {unit}")
    return None


#: Default resource guards (each can be raised deliberately, see :class:`SimConfig`).
MAX_WORK = 10**8
MAX_UNROLLED = 256


@dataclasses.dataclass(frozen=True)
class SimConfig(Validated):
    """Simulation settings.

    Attributes
    ----------
    duration : simulated time (s).  dt : control period (s), default 1 ms (1 kHz).
    substeps : RK4 steps per control period.  log_every : keep every n-th control step.
    max_position, max_speed : envelope on ``|x|, |y|, |z|`` (m) and on each velocity (m/s).
    max_tilt : envelope on ``|phi|`` and ``|theta|`` (rad).  max_rate : on each Euler rate (rad/s).
    unroll : control steps unrolled per scan iteration (a speed knob, results unchanged).
    max_work : resource guard: at most this many RK4 steps (``steps x substeps``) per run
        (default 1e8, about 10 minutes of one core); raise it to go past deliberately.
    max_unrolled : resource guard: at most this many RK4 steps in the compiled loop body
        (``substeps x unroll``; compile time grows with it); raise it to go past deliberately.
    """

    duration: float = param(50.0, gt=0, le=1e7, why="a run lasts a positive time, at most 1e7 s")
    dt: float = param(1e-3, ge=1e-7, le=1.0, why="a control period is positive, at least 0.1 us; "
                      "above 1 s RK4 cannot follow a rotorcraft's attitude")
    substeps: int = param(1, ge=1, le=10_000, why="at least one RK4 step per control period")
    log_every: int = param(1, ge=1, why="keep every n-th step, n >= 1")
    max_position: float = param(1e4, gt=0, le=1e9, why="an envelope is a positive bound")
    max_speed: float = param(1e3, gt=0, le=1e9, why="an envelope is a positive bound")
    max_tilt: float = param(0.5 * math.pi, gt=0, le=0.5 * math.pi,
                            why="beyond pi/2 rad of roll or pitch the vehicle is upside down, where "
                            "the paper's small-angle rate model (eq. 9) means nothing")
    max_rate: float = param(1e3, gt=0, le=1e9, why="an envelope is a positive bound")
    unroll: int = param(4, ge=1, le=64, why="more than 64 gives no speed and compiles for minutes")
    max_work: int = param(MAX_WORK, ge=1, le=10**13, why="resource guard")
    max_unrolled: int = param(MAX_UNROLLED, ge=1, le=10**5, why="resource guard")

    @property
    def n_steps(self) -> int:
        return int(round(self.duration / self.dt))

    def validate(self, source: str) -> None:
        n = self.duration / self.dt
        if not math.isfinite(n) or n > 1e15:
            raise ConfigError(f"{source}: 'duration' / 'dt' = {n:g} steps, more than 1e15")
        if self.n_steps < 1:
            raise ConfigError(f"{source}: 'duration' ({self.duration!r}) is shorter than one step "
                              f"'dt' ({self.dt!r}): at least one step is needed")
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise ConfigError(
                f"{source}: 'duration' ({self.duration!r}) must be a whole number of 'dt' ({self.dt!r})"
            )
        if self.n_steps % self.log_every:
            raise ConfigError(
                f"{source}: 'log_every' ({self.log_every}) must divide the number of steps "
                f"({self.n_steps})"
            )
        work = self.n_steps * self.substeps
        if work > self.max_work:
            raise ConfigError(
                f"{source}: {self.n_steps} steps x {self.substeps} substeps = {work:.3g} RK4 steps "
                f"exceeds sim.max_work = {self.max_work:.3g} (about {self.max_work / 1.5e5 / 60:.0f} "
                "min per run); shorten 'duration', raise 'dt', or set sim.max_work to go past it")
        body = self.substeps * min(self.unroll, self.n_steps)
        if body > self.max_unrolled:
            raise ConfigError(
                f"{source}: 'substeps' x 'unroll' = {self.substeps} x {self.unroll} = {body} RK4 steps "
                f"in the compiled loop body exceeds sim.max_unrolled = {self.max_unrolled} (compile "
                "time grows with it); use a smaller 'dt' instead of substeps, lower 'unroll', or "
                "set sim.max_unrolled to go past it")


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
    reasons: np.ndarray  # str per run: what ended it, naming the quantity, value and limit

    @property
    def batched(self) -> bool:
        return np.ndim(self.status) > 0

    def status_enum(self) -> Status:
        """The status of a single run (for a batch use :meth:`statuses`)."""
        if self.batched:
            raise ValueError("a batch result holds one status per run: use statuses() or "
                             "status_of(i)")
        return Status(int(self.status))

    def statuses(self) -> list[Status]:
        """The :class:`Status` of every run (one entry for a single run)."""
        return [Status(int(v)) for v in np.atleast_1d(self.status)]

    def status_of(self, i: int) -> Status:
        """The :class:`Status` of run ``i`` of a batch."""
        return Status(int(np.atleast_1d(self.status)[i]))

    def reason(self, i: int | None = None) -> str:
        """Why the run (run ``i`` of a batch) ended: e.g. ``"completed"`` or
        ``"roll/pitch |theta| = 1.6 rad exceeds sim.max_tilt = 1.5708 rad at t = 0.412 s"``."""
        r = np.atleast_1d(self.reasons)
        if i is None:
            if self.batched:
                raise ValueError("a batch result: give the run index, reason(i)")
            i = 0
        return str(r[i])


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


#: Layout of a logged row in the loop: state, inputs, actuators, then the controller's info.
_ROW_STATE = slice(0, N_STATES)
_ROW_INPUTS = slice(N_STATES, N_STATES + 4)
_ROW_ACTUATORS = slice(N_STATES + 4, N_STATES + 8)
_ROW_INFO = N_STATES + 8


def _make_run(controller: AbstractController, reference: Any, cfg: SimConfig):
    """Build the single-run function ``run(plant, x0) -> dict of arrays`` (pure, jittable)."""
    dt = cfg.dt
    n_steps, le = cfg.n_steps, cfg.log_every
    n_rows = n_steps // le

    logged_info = logged_info_keys(controller)

    def step(plant: Vehicle, carry: tuple, xs: tuple[Array, RefSample]) -> tuple[tuple, Array]:
        s, cs, status, end_k, n_sat, acc = carry
        k, ref = xs
        alive = status <= Status.SATURATED
        t = k * dt
        s_new, cs_new, info, act, w, clipped = control_step(controller, plant, cfg, t, s, ref, cs)
        clipped = clipped | info["cmd_limited"]
        u = w.inputs  # what the plant receives, eq. (22)/(31)
        finite = jnp.all(jnp.stack([jnp.isfinite(c) for c in s_new]))
        singular = info["singular"]
        new_status = jnp.where(
            singular, Status.SINGULAR,
            jnp.where(~finite, Status.NAN,
                      jnp.where(~envelope_ok(s_new, cfg), Status.DIVERGED,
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
        # only steps whose result is kept count, so the integrals cover [0, end_time] exactly
        acc = tuple(a + jnp.where(advance, dt * d, 0.0) for a, d in zip(acc, incr, strict=True))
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
        s_end, cs_end, status, end_k, n_sat, acc = carry
        ref_end = reference.sample(end_k * dt)
        final_err = jnp.sqrt((s_end.x - ref_end.p[0]) ** 2 + (s_end.y - ref_end.p[1]) ** 2
                             + (s_end.z - ref_end.p[2]) ** 2)
        k_rows = ks[::le]
        # a row is valid if its state was inside the envelope; a singular step's row is not
        valid = k_rows < end_k + (status != Status.SINGULAR)
        return {
            "t": k_rows * dt, "state": rows[:, _ROW_STATE],
            "ref": jnp.stack([refs.p[0][::le], refs.p[1][::le], refs.p[2][::le], refs.psi[::le]], -1),
            "inputs": rows[:, _ROW_INPUTS], "actuators": rows[:, _ROW_ACTUATORS],
            "info": {kk: rows[:, _ROW_INFO + i] for i, kk in enumerate(logged_info)},
            "valid": valid, "final_state": jnp.stack(s_end, -1), "status": status,
            "end_time": end_k * dt, "saturated_steps": n_sat, "acc": acc, "final_error": final_err,
            "cstate_end": cs_end,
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


def control_step(controller: AbstractController, plant: Vehicle, cfg: SimConfig, t: Array,
                 s: State, ref: RefSample, cs: Any) -> tuple[State, Any, dict, Actuators, Wrench, Array]:
    """One control period: the controller's inputs, allocated with its nominal vehicle (eq. 32-35)
    and clipped by the plant's limits, then the plant's wrench (eq. 11-25) held while RK4
    integrates eq. (29).  Returns ``(next state, controller state, info, actuators, wrench,
    clipped)``; the loop and the replay of a failed step both use it."""
    u_cmd, cs_new, info = controller.step(t, s, ref, cs)
    act, clipped = saturate(actuators_from_inputs(u_cmd, controller.vehicle), plant)
    w = actuator_wrench(act, plant)
    return _rk4(s, w, plant, cfg.dt / cfg.substeps, cfg.substeps), cs_new, info, act, w, clipped


def _replay(controller: AbstractController, reference: Any, cfg: SimConfig, plant: Vehicle,
            s: State, cs: Any, k: Array) -> tuple[State, dict[str, Array]]:
    """The step that ended a run, again from its last valid state: ``(next state, info)``."""
    t = k * cfg.dt
    s_new, _, info, *_ = control_step(controller, plant, cfg, t, s, reference.sample(t), cs)
    return s_new, info


@functools.lru_cache(maxsize=32)
def _compiled_replay(controller: AbstractController, reference: Any, cfg: SimConfig):
    return jax.jit(jax.vmap(functools.partial(_replay, controller, reference, cfg)))


def _reasons(out: dict[str, Any], controller: AbstractController, reference: Any, cfg: SimConfig,
             plants: Vehicle) -> np.ndarray:
    """One line per run saying what ended it (batched ``out``; ``plants`` batched alike)."""
    status = np.asarray(out["status"])
    end_k = np.asarray(out["end_time"]) / cfg.dt
    n_sat = np.asarray(out["saturated_steps"])
    reasons = np.empty(status.shape, dtype=object)
    for i, st in enumerate(status):
        if st == Status.OK:
            reasons[i] = "completed"
        elif st == Status.SATURATED:
            reasons[i] = (f"completed; actuators or commands were clipped in {int(n_sat[i])} of "
                          f"{cfg.n_steps} steps")
    failed = np.flatnonzero(status >= Status.NAN)
    if not failed.size:
        return reasons
    k_end = np.rint(end_k[failed]).astype(np.int64)
    # The failing step's actuators and info are in its logged row when that step was logged:
    # then only the plant's step is redone (cheap).  Otherwise the whole step is replayed.
    le = cfg.log_every
    n_rows = np.asarray(out["actuators"]).shape[1]
    logged = (k_end % le == 0) & (k_end // le < n_rows)
    take = lambda a, sel: jnp.asarray(np.asarray(a)[sel])
    pl_all = jax.tree_util.tree_map(lambda a: np.broadcast_to(np.asarray(a), status.shape), plants)
    s_new = np.empty((failed.size, N_STATES))
    info: dict[str, np.ndarray] = {}
    if logged.any():
        sel, rows = failed[logged], k_end[logged] // le
        s = state_from_array(take(out["final_state"], sel))
        act = Actuators(*(jnp.asarray(np.asarray(out["actuators"])[sel, rows, c]) for c in range(4)))
        pl = jax.tree_util.tree_map(lambda a: jnp.asarray(a[sel]), pl_all)
        nxt = rk4_step(s, act, pl, cfg.dt, cfg.substeps)
        s_new[logged] = np.stack([np.asarray(c) for c in nxt], -1)
        for kk, v in out["info"].items():
            info.setdefault(kk, np.full(failed.size, np.nan))[logged] = np.asarray(v)[sel, rows]
    if (~logged).any():
        sel = failed[~logged]
        s = state_from_array(take(out["final_state"], sel))
        cs = jax.tree_util.tree_map(lambda a: take(a, sel), out["cstate_end"])
        pl = jax.tree_util.tree_map(lambda a: jnp.asarray(a[sel]), pl_all)
        nxt, inf = _compiled_replay(controller, reference, cfg)(pl, s, cs, jnp.asarray(k_end[~logged]))
        s_new[~logged] = np.stack([np.asarray(c) for c in nxt], -1)
        for kk, v in inf.items():
            info.setdefault(kk, np.full(failed.size, np.nan))[~logged] = np.asarray(v, dtype=float)
    for j, i in enumerate(failed):
        t = f" at t = {k_end[j] * cfg.dt:.6g} s"
        x = s_new[j]
        if status[i] == Status.SINGULAR:
            reasons[i] = controller.singular_reason({kk: v[j] for kk, v in info.items()}) + t
        elif status[i] == Status.NAN:
            bad = [STATE_NAMES[n] for n in range(N_STATES) if not np.isfinite(x[n])]
            reasons[i] = ("state became non-finite" + (f": {', '.join(bad)} = nan/inf" if bad
                          else "") + t + " (the last finite state is kept)")
        else:
            v = envelope_violation(x, cfg)
            reasons[i] = (f"state left the envelope: {v or 'a limit of SimConfig'}" + t
                          + " (the last state inside is kept)")
    return reasons


def _to_result(out: dict[str, Any], reasons: np.ndarray) -> Result:
    from birotor.metrics import finish_metrics

    o = jax.device_get(out)
    acc = o.pop("acc")
    o.pop("cstate_end")
    metrics = finish_metrics(acc, o["end_time"], o.pop("final_error"), o["state"], o["ref"],
                             o["valid"])
    return Result(
        t=np.asarray(o["t"]), state=np.asarray(o["state"]), ref=np.asarray(o["ref"]),
        inputs=np.asarray(o["inputs"]), actuators=np.asarray(o["actuators"]),
        info={k: np.asarray(v) for k, v in o["info"].items()},
        valid=np.asarray(o["valid"]),
        final_state=np.asarray(o["final_state"]), status=np.asarray(o["status"]),
        end_time=np.asarray(o["end_time"]), saturated_steps=np.asarray(o["saturated_steps"]),
        metrics=metrics, reasons=reasons,
    )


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


def _check_run(controller: AbstractController, reference: Any, cfg: SimConfig, xs: np.ndarray,
               n_runs: int = 1) -> None:
    """Refuse what cannot run, before compiling: wrong types, dt mismatch, an oversized log."""
    _check_types(controller, reference, cfg)
    check_resources(controller, cfg, n_runs)
    check_initial_state(xs, cfg)


def _check_types(controller: AbstractController, reference: Any, cfg: SimConfig) -> None:
    if not isinstance(controller, AbstractController):
        raise ConfigError(f"controller must be an AbstractController (make_controller), got "
                          f"{shorten(controller)}")
    if not callable(getattr(reference, "sample", None)):
        raise ConfigError(f"reference must be a path with a sample(t) method (make_reference), "
                          f"got {shorten(reference)}")
    if not isinstance(cfg, SimConfig):
        raise ConfigError(f"cfg must be a SimConfig, got {shorten(cfg)}")


def check_resources(controller: AbstractController, cfg: SimConfig, n_runs: int = 1,
                    source: str = "sim") -> None:
    """Refuse a run whose memory would not fit: the log and the sampled reference, each at most
    :data:`MAX_LOG_BYTES`; and a controller built for another ``dt``."""
    if not math.isclose(controller.dt, cfg.dt):
        raise ConfigError(f"{source}: controller dt ({controller.dt}) differs from simulation dt "
                          f"({cfg.dt})")
    n_cols = _ROW_INFO + len(logged_info_keys(controller))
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

    Returns
    -------
    Result
        Arrays per logged row, the final (last valid) state, the :class:`Status` and the
        reason the run ended (``res.status_enum()``, ``res.reason()``), and the metrics.
        Runs in float64 without changing JAX's global setting.
    """
    cfg = SimConfig() if cfg is None else cfg
    xs = _initial_state(x0)
    if xs.ndim != 1:
        raise ConfigError(f"simulate needs one initial state of 12 entries, got shape {xs.shape} "
                          "(use simulate_batch for several)")
    _check_run(controller, reference, cfg, xs)
    plant = controller.vehicle if plant is None else plant
    if not isinstance(plant, Vehicle) or not plant.is_single:
        raise ConfigError(f"plant must be one Vehicle of numbers (a stacked batch of vehicles goes "
                          f"to simulate_batch), got {shorten(plant)}")
    with float64():
        out = _compiled(controller, reference, cfg, False)(plant, state_from_array(jnp.asarray(xs)))
        out = jax.device_get(out)
        one = jax.tree_util.tree_map(lambda a: np.asarray(a)[None], out)
        reasons = _reasons(one, controller, reference, cfg, plant)
    return _to_result(out, np.asarray(reasons[0], dtype=object))


def simulate_batch(
    controller: AbstractController, reference: Any, cfg: SimConfig | None = None,
    plants: Vehicle | None = None, x0: Any = None, n: int | None = None,
) -> Result:
    """Simulate a batch of runs on the same code path as :func:`simulate` (``vmap``).

    ``x0`` is ``(n, 12)`` (or ``None`` with ``n`` given: all at rest at the origin); ``plants``
    is a :class:`Vehicle` whose numeric fields are arrays of shape ``(n,)`` (see
    :func:`stack_vehicles`), or ``None`` for the controller's vehicle in every run.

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
    _check_types(controller, reference, cfg)
    if x0 is None:
        check_resources(controller, cfg, n)  # before allocating n initial states
    xs = _initial_state(x0, (n,) if x0 is None else ())  # type: ignore[arg-type]
    if xs.ndim != 2:
        raise ConfigError(f"simulate_batch needs x0 of shape (n, 12), got {xs.shape}")
    nb = xs.shape[0]
    if n is not None and n != nb:
        raise ConfigError(f"simulate_batch: n={n} but x0 holds {nb} initial states")
    _check_run(controller, reference, cfg, xs, nb)
    if plants is None:
        plants = stack_vehicles([controller.vehicle] * nb)
    if not isinstance(plants, Vehicle):
        raise ConfigError(f"plants must be a Vehicle of arrays (stack_vehicles), got {shorten(plants)}")
    n_plants = {np.shape(leaf)[0] if np.ndim(leaf) else None
                for leaf in jax.tree_util.tree_leaves(plants)}
    if n_plants != {nb}:
        raise ConfigError(f"simulate_batch: plants must hold {nb} vehicles (stack_vehicles), "
                          f"got leading sizes {sorted(map(str, n_plants))}")
    with float64():
        out = _run_batch(controller, reference, cfg, plants, state_from_array(jnp.asarray(xs)))
        out = jax.device_get(out)
        reasons = _reasons(out, controller, reference, cfg, plants)
    return _to_result(out, reasons)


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
