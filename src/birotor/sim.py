"""Fixed-step closed-loop simulation: controller at the control rate, zero-order hold, a plant.

One code path serves a single run and a batch, and every plant: the single-run function is
written once; :func:`simulate` runs it under ``jit`` and :func:`simulate_batch` under
``jit(vmap(...))`` over initial states and plants (see :func:`_run_batch` for why batches are
padded).  The time loop is a ``lax.scan`` whose :class:`Carry` holds the plant's own state
(for the paper's plant, the 12 states as a tuple of scalars, see
:class:`~birotor.conventions.State`), the controller's state, the status and the integrals.

Each control step ``k`` (time ``t_k = k dt``):

1. the plant's observation ``x_k`` (the 12 states of eq. 36, :meth:`AbstractPlant.observe
   <birotor.plants.AbstractPlant.observe>`) and ``ref(t_k)`` give the controller's virtual
   inputs ``u`` (eq. 22);
2. the controller's allocation (with its nominal vehicle) turns them into rotor speeds and
   tilts (eq. 32-35), which the plant's limits clip (saturation is counted);
3. the plant advances one period with the actuators held (:meth:`AbstractPlant.step
   <birotor.plants.AbstractPlant.step>`): for the paper's plant, RK4 on eq. (29) with
   ``substeps`` substeps; the logged row (:mod:`birotor.recorder`) holds ``x_k``, the inputs
   the plant received (eq. 22 of its vehicle), the actuators and the controller's info.

A run stops advancing (its state is frozen and the rest of its rows marked invalid) as soon as
the state is not finite, leaves the envelope of :class:`SimConfig`, the controller reports a
singular demand or an unsolved inner solve (``info["loop_unsolved"]``) or the plant a fault;
the :class:`Status`, time and reason (worded by the controller's ``singular_reason`` or
``loop_reason`` or the plant's ``fault_reason``) are returned with everything computed.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
import numbers
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from birotor import noise, trig, xla_ffi
from birotor.allocation import ALLOCATIONS, actuators_from_inputs, allocate, saturate_each
from birotor.config import ConfigError, Validated, param, shorten
from birotor.controllers.base import AbstractController, concrete_controller, controller_batch_size
from birotor.conventions import (
    N_STATES,
    STATE_NAMES,
    Actuators,
    Inputs,
    State,
    StateIndex,
    state_from_array,
)
from birotor.dynamics import actuator_wrench
from birotor.metrics import METRIC_KEYS, POSITION, distance
from birotor.plants import AbstractPlant, External, PaperPlant, as_plant
from birotor.recorder import layout_for
from birotor.references import RefSample
from birotor.sensors import IDEAL as IDEAL_SENSORS
from birotor.sensors import SensorModel, key_data, measure, sensor_init
from birotor.trig import TRIGS
from birotor.vehicle import Vehicle
from birotor.wind import (
    STILL,
    Dryden,
    WindModel,
    air_velocity,
    dryden,
    profile_load,
    wind_advance,
    wind_init,
)

#: The simulator computes in float64.  It does not switch JAX's global setting: each public
#: entry point runs under this context (see docs/conventions.md, "Floating point").
float64 = functools.partial(jax.enable_x64, True)


class Status(enum.IntEnum):
    """Outcome of a run (stored per run in a batch)."""

    OK = 0  # ran to the end, no actuator ever clipped
    SATURATED = 1  # ran to the end, but actuators or commands were clipped at some steps
    NAN = 2  # the state stopped being finite
    DIVERGED = 3  # the state left the envelope of SimConfig
    SINGULAR = 4  # the controller could not realise its demand (its singular_reason says why)
    FAULT = 5  # the plant reported a fault (a MuJoCo warning, gimbal lock; its fault_reason)
    #: the controller's inner solve (the algebraic loop of decision a) did not reach its
    #: tolerance (its loop_reason says the residual and the tolerance)
    LOOP_UNSOLVED = 6

    @property
    def failed(self) -> bool:
        return self >= Status.NAN

    def __str__(self) -> str:
        return self.name.lower()

    def __format__(self, spec: str) -> str:
        return format(str(self), spec)


#: What a logged row keeps (``SimConfig.series``).
SERIES: tuple[str, ...] = ("full", "error", "none")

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
    allocation : how the vehicle's actuator limits are met (:func:`birotor.allocation.allocate`):
        ``"clip"`` each actuator on its own (default), or ``"priority"``: thrust and attitude
        before yaw.
    trig : the loop's ``sin``, ``cos``, ``atan2`` (:mod:`birotor.trig`): ``"xla"`` (default;
        batches equal single runs bit for bit) or ``"fast"`` (:mod:`birotor.fastmath`: faster
        for large batches, slower for single runs; batches equal single runs to round-off).
    series : what each logged row keeps: ``"full"`` (default: state, reference, inputs,
        actuators, the controller's info), ``"error"`` (the distance to the reference only) or
        ``"none"`` (no rows).  The metrics, status and final state do not depend on it; a
        Monte-Carlo study flies ``"error"``, which keeps its memory small.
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
    allocation: str = param("clip", choices=ALLOCATIONS)
    trig: str = param("xla", choices=TRIGS)
    series: str = param("full", choices=SERIES)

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

    ``t, state, ref, inputs, actuators, info[key], valid, position_error`` are per logged row;
    ``inputs`` and ``actuators`` are what the plant received over the step starting at that row.
    With ``SimConfig.series = "error"`` only ``t, valid, position_error`` have rows, with
    ``"none"`` none has (the other fields are the same).  ``ref``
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
    #: (..., rows) distance to the reference ``|p - p_r|`` at each logged row (valid or not)
    position_error: np.ndarray
    final_state: np.ndarray
    status: np.ndarray
    end_time: np.ndarray
    saturated_steps: np.ndarray
    clipped_steps: np.ndarray  # (..., 4): steps in which omega1, omega2, tilt1, tilt2 were clipped
    #: (..., 4) RMS over the run (``sqrt(int du^2 dt / end_time)``) and max of each component of
    #: the unallocated wrench ``du`` of u1..u4 (birotor.allocation.allocate); 0 if never limited
    unallocated_rms: np.ndarray
    unallocated_max: np.ndarray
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


def rk4_step(s: State, act: Actuators, plant: Vehicle, dt: float, substeps: int = 1) -> State:
    """Advance the paper's model (eq. 29) over one control period with actuators held
    (zero-order hold): :meth:`PaperPlant.step <birotor.plants.PaperPlant.step>`."""
    return PaperPlant(plant).step(s, act, 0.0, dt, substeps)


class Carry(NamedTuple):
    """What the time loop carries from one control step to the next (one run)."""

    plant_state: Any  # the plant's own state (a pytree)
    cstate: Any  # the controller's state
    status: Array  # int32 Status
    end_k: Array  # steps kept so far (the run ends at end_k * dt)
    n_sat: Array  # steps with a clipped actuator or command
    acc: tuple[Array, ...]  # the Table 4 integrals so far
    n_clip: Array  # (4,) steps in which each actuator (omega1, omega2, tilt1, tilt2) was clipped
    fault: Array  # the plant's fault code at the step that ended the run (0 if none)
    sense: Any = ()  # the sensors' state (birotor.sensors; () for ideal sensors)
    air: Any = ()  # the turbulence filters' state (birotor.wind; () without turbulence)
    unalloc: Any = ()  # ((4,) sum of dt * du^2, (4,) max |du|) of the unallocated wrench du
    #: the logged, valid step of largest squared position error so far: (e^2, e_x, e_y, e_z)
    emax: Any = ()


class Pending(NamedTuple):
    """What a control step decided before the plant advances (:func:`_make_step`'s ``decide``)."""

    s: State  # the observed state x_k
    cstate: Any  # the controller's next state
    info: dict  # the controller's info
    act: Actuators  # the actuators held over the step, clipped by the plant's limits
    u: Inputs  # what the plant receives, eq. (22) of its vehicle
    clipped: Array  # an actuator or command was clipped
    clip_each: Array  # (4,) which actuators were clipped
    sense: Any = ()  # the sensors' next state
    unalloc: Any = ()  # (4,) the unallocated wrench (birotor.allocation.allocate)


def decide_step(controller: AbstractController, plant: AbstractPlant, t: Array, s: State,
                ref: RefSample, cs: Any, allocation: str = "clip", limited: bool = True
                ) -> tuple[Any, dict, Actuators, Inputs, Array, Array, Array]:
    """The controller's part of a control period: its inputs from the observed state ``s``,
    allocated with its nominal vehicle (eq. 32-35) within the plant's limits
    (:func:`birotor.allocation.allocate`, ``allocation`` = ``"clip"`` or ``"priority"``).
    Returns ``(controller state, info, actuators, inputs the plant receives (eq. 22 of its
    vehicle), clipped, clipped per actuator (4,), unallocated wrench (4,))``.

    ``limited`` (static) is false when no run's vehicle has a finite limit (:func:`has_limits`):
    nothing can then be clipped, and the loop is exactly the paper's (no unallocated wrench to
    form: zeros).
    """
    u_cmd, cs_new, info = controller.step(t, s, ref, cs)
    if limited:
        act, each, unalloc = allocate(u_cmd, controller.vehicle, plant.vehicle, allocation)
    else:
        act, each = saturate_each(actuators_from_inputs(u_cmd, controller.vehicle), plant.vehicle)
        unalloc = jnp.zeros(jnp.shape(u_cmd.u1) + (4,), jnp.result_type(u_cmd.u1))
    clipped = each.omega1 | each.omega2 | each.tilt1 | each.tilt2
    u = actuator_wrench(act, plant.vehicle).inputs  # what the plant receives, eq. (22)/(31)
    return cs_new, info, act, u, clipped, jnp.stack(each, -1), unalloc


def _make_step(controller: AbstractController, cfg: SimConfig, sensors: SensorModel = IDEAL_SENSORS,
               wind: WindModel = STILL, limited: bool = True):
    """The two pure halves of a control step of one run, around the plant's own step.

    ``decide(plant, carry, k, ref, key) -> Pending``: observe, measure (``sensors``), controller,
    allocation, saturation.  ``settle(plant, carry, k, ref, pending, ps_new, key) -> (carry, row)``
    (``key``: the run's :class:`Streams`):
    status, integrals, the turbulence filters (``wind``), row.  The scan's body is
    ``settle(..., decide(...), plant.step_active(..., external(...)))``; the replay of a failed
    step (:func:`_replay`) runs :func:`decide_step` and the plant's step the same way.
    """
    dt = cfg.dt
    layout = layout_for(controller)

    def decide(plant: AbstractPlant, c: Carry, k: Array, ref: RefSample, key: Streams) -> Pending:
        s = plant.observe(c.plant_state)
        if sensors.ideal:
            y, sense = s, c.sense
        else:  # the controller sees the measurement; the rest of the loop the true state
            y, sense = measure(sensors, c.sense, s, key.sensor, k)
        cs_new, info, act, u, clipped, each, du = decide_step(controller, plant, k * dt, y, ref, c.cstate,
                                                              cfg.allocation, limited)
        return Pending(s, cs_new, info, act, u, clipped | info["cmd_limited"], each, sense, du)

    def settle(plant: AbstractPlant, c: Carry, k: Array, ref: RefSample, p: Pending,
               ps_new: Any, key: Streams) -> tuple[Carry, Array]:
        alive = c.status <= Status.SATURATED
        s, info, clipped = p.s, p.info, p.clipped
        s_new = plant.observe(ps_new)
        # a fault of the observed state (e.g. the initial one) or of the next ends the run here
        f_now = plant.fault(c.plant_state)
        fault = jnp.where(f_now != 0, f_now, plant.fault(ps_new))
        finite = jnp.all(jnp.stack([jnp.isfinite(v) for v in s_new]))
        singular = info["singular"]
        unsolved = info.get("loop_unsolved", False)  # a controller's inner solve failed
        # a fault of the observed state comes first: the controller saw a state that is not
        # defined (e.g. Euler rates at gimbal lock), so what it computed means nothing
        new_status = jnp.where(
            f_now != 0, Status.FAULT,
            jnp.where(singular, Status.SINGULAR,
            jnp.where(unsolved, Status.LOOP_UNSOLVED,
            jnp.where(fault != 0, Status.FAULT,
                      jnp.where(~finite, Status.NAN,
                                jnp.where(~envelope_ok(s_new, cfg), Status.DIVERGED,
                                          jnp.where(clipped, jnp.maximum(c.status, Status.SATURATED),
                                                    c.status))))))).astype(jnp.int32)
        # a step whose demand was not realised (singular, unsolved loop) is not flown
        ok_step = alive & ~(singular | unsolved)
        status = jnp.where(alive, new_status, c.status)
        advance = alive & (status <= Status.SATURATED)
        end_k = jnp.where(advance, k + 1, c.end_k).astype(jnp.int32)
        n_sat = c.n_sat + (ok_step & clipped).astype(jnp.int32)
        n_clip = c.n_clip + (ok_step & p.clip_each).astype(jnp.int32)
        fault_code = jnp.where(alive & (status == Status.FAULT), fault, c.fault).astype(jnp.int32)
        # Table 4 integrals: ZOH inputs are exact; errors by the left rectangle rule.
        e = (s.x - ref.p[0], s.y - ref.p[1], s.z - ref.p[2])
        u = p.u
        incr = (u.u1 * u.u1, u.u2 * u.u2, e[0] * e[0], e[1] * e[1], e[2] * e[2])
        # only steps whose result is kept count, so the integrals cover [0, end_time] exactly
        acc = tuple(a + jnp.where(advance, dt * d, 0.0) for a, d in zip(c.acc, incr, strict=True))
        # the largest error over the rows that are logged and valid (metrics.finish_metrics)
        e2 = incr[2] + incr[3] + incr[4]
        logged = ok_step if cfg.log_every == 1 else ok_step & (k % cfg.log_every == 0)
        larger = logged & (e2 > c.emax[0])
        emax = tuple(jnp.where(larger, a, b) for a, b in zip((e2, *e), c.emax, strict=True))
        keep = lambda new, old: jax.tree_util.tree_map(lambda a, b: jnp.where(advance, a, b), new, old)
        du = jnp.where(advance, p.unalloc, 0.0)
        unalloc = (c.unalloc[0] + dt * du * du, jnp.maximum(c.unalloc[1], jnp.abs(du)))
        air = c.air
        if wind.turbulent:  # the Dryden filters, one control period on
            air = keep(wind_advance(dryden_of(wind, dt), c.air, key.wind, k), c.air)
        nxt = Carry(keep(ps_new, c.plant_state), keep(p.cstate, c.cstate), status, end_k, n_sat, acc,
                    n_clip, fault_code, keep(p.sense, c.sense), air, unalloc, emax)
        # time, reference and validity are rebuilt after the loop from its inputs and end step
        if cfg.series == "full":
            return nxt, layout.row(s, u, p.act, info)
        return nxt, (jnp.stack(e) if cfg.series == "error" else None)

    return decide, settle


def _make_start(controller: AbstractController, reference: Any, sensors: SensorModel = IDEAL_SENSORS,
                wind: WindModel = STILL, dt: float = 0.0):
    """``start(plant, x0, key) -> Carry``: the carry of a run before its first step."""

    def start(plant: AbstractPlant, x0: State, key: Array) -> Carry:
        z = jnp.zeros_like(x0.x)
        i0 = jnp.asarray(0, dtype=jnp.int32)
        ps0 = plant.init(x0)
        cs0 = controller.init(plant.observe(ps0), reference.sample(z))
        sense0 = () if sensors.ideal else sensor_init(sensors, plant.observe(ps0))
        air0 = wind_init(wind, dryden_of(wind, dt), stream(key, WIND_INIT)) if wind.turbulent else ()
        z4 = jnp.zeros(jnp.shape(z) + (4,), z.dtype)
        return Carry(ps0, cs0, jnp.asarray(Status.OK, dtype=jnp.int32), i0, i0,
                     tuple(z for _ in METRIC_KEYS[:5]), jnp.zeros(jnp.shape(i0) + (4,), jnp.int32), i0,
                     sense0, air0, (z4, z4), (jnp.full_like(z, -jnp.inf), z, z, z))

    return start


def _make_finish(controller: AbstractController, reference: Any, cfg: SimConfig):
    """``finish(plant, carry, rows, refs) -> dict of arrays``: a run's outputs from its last carry,
    its logged rows (``cfg.series``: the full rows, the position error vectors, or ``None``) and
    the reference sampled at every step."""
    dt = cfg.dt
    n_steps, le = cfg.n_steps, cfg.log_every
    layout = layout_for(controller)

    def finish(plant: AbstractPlant, carry: Carry, rows: Array | None, refs: RefSample) -> dict[str, Any]:
        ks = jnp.arange(n_steps)
        err_rows = jnp.zeros((0, 3))
        if cfg.series != "full":  # the per-row outputs have no rows (but t and valid, for "error")
            if rows is not None:
                err_rows = rows
            else:
                ks = ks[:0]
            refs = jax.tree_util.tree_map(lambda a: a[:0], refs)
            rows = jnp.zeros((0, layout.n_columns), jnp.result_type(float))
        s_end = plant.observe(carry.plant_state)
        status, end_k = carry.status, carry.end_k
        ref_end = reference.sample(end_k * dt)
        final_err = jnp.sqrt((s_end.x - ref_end.p[0]) ** 2 + (s_end.y - ref_end.p[1]) ** 2
                             + (s_end.z - ref_end.p[2]) ** 2)
        k_rows = ks[::le]
        # a row is valid if its state was inside the envelope; the row of a step whose demand
        # was not realised (singular, unsolved loop) is not
        valid = k_rows < end_k + ((status != Status.SINGULAR) & (status != Status.LOOP_UNSOLVED))
        cols = layout.split(rows)
        return {
            "t": k_rows * dt, "state": cols["state"],
            "ref": jnp.stack([refs.p[0][::le], refs.p[1][::le], refs.p[2][::le], refs.psi[::le]], -1),
            "inputs": cols["inputs"], "actuators": cols["actuators"], "info": cols["info"],
            "valid": valid, "final_state": jnp.stack(s_end, -1), "status": status,
            "end_time": end_k * dt, "saturated_steps": carry.n_sat, "acc": carry.acc,
            "clipped_steps": carry.n_clip, "unallocated_sq": carry.unalloc[0],
            "unallocated_max": carry.unalloc[1],
            "final_error": final_err, "fault": carry.fault,
            "cstate_end": carry.cstate, "plant_end": carry.plant_state, "sense_end": carry.sense,
            "air_end": carry.air, "error_rows": err_rows,
            "max_error2": carry.emax[0], "max_error_at": jnp.stack(carry.emax[1:]),
        }

    return finish


def make_flight(reference: Any, cfg: SimConfig, sensors: SensorModel = IDEAL_SENSORS,
                wind: WindModel = STILL, limited: bool = True, checkpoint: bool = False):
    """The pure closed-loop flight ``flight(controller, plant, x0, key) -> dict of arrays``.

    ``controller`` is a pytree (its gains are leaves, :class:`~birotor.controllers.base.
    AbstractController`), so one jitted ``flight`` flies any gain set of the same structure
    without compiling again, ``jax.vmap`` flies a batch of gain sets, and ``jax.grad`` of an
    output (``out["acc"]``: the Table 4 integrals ``int u1^2, int u2^2, int ex^2, int ey^2,
    int ez^2``) differentiates the whole flight with respect to the gains.  ``plant`` is an
    :class:`~birotor.plants.AbstractPlant`, ``x0`` a :class:`~birotor.conventions.State`,
    ``key`` the run's raw key (2 uint32: its streams drive the sensor noise and the turbulence);
    ``limited``: whether the vehicle has actuator limits (:func:`has_limits`).  Run it under
    :data:`float64`.  :func:`simulate` and :func:`simulate_batch` fly this function.

    For gradients, jit the gradient and fly ``cfg.unroll = 1``: XLA compiles the reverse pass
    of a loop body unrolled four times slowly and in many GB (a 0.5 s CBFL flight: 30 s and
    1.2 GB with ``unroll = 1``; more than 12 GB with the default 4, not jitted).
    ``checkpoint``: each control step is a ``jax.checkpoint``, so the reverse pass keeps only
    the carry of every step and computes the rest again (less memory for long flights, about
    one more forward pass of time; the values are the same).
    """
    _check_types(None, reference, cfg)
    dt = cfg.dt
    n_steps, le = cfg.n_steps, cfg.log_every
    n_rows = n_steps // le

    def flight(controller: AbstractController, plant: AbstractPlant, x0: State, key: Array) -> dict[str, Any]:
        # checked while JAX traces (what is checked is static: types, the period)
        if not isinstance(controller, AbstractController) or not isinstance(plant, AbstractPlant):
            raise ConfigError(f"make_flight: flight(controller, plant, x0, key) takes a controller and a "
                              f"plant (birotor.make_plant), got {shorten(controller)}, {shorten(plant)}")
        if not isinstance(x0, State):
            raise ConfigError(f"make_flight: x0 must be a birotor.conventions.State "
                              f"(state_from_array), got {shorten(x0)}")
        if not math.isclose(controller.dt, cfg.dt):
            raise ConfigError(f"make_flight: controller dt ({controller.dt}) differs from simulation "
                              f"dt ({cfg.dt})")
        with trig.using(cfg.trig):  # read while JAX traces the loop
            return _flight(controller, plant, x0, key)

    def _flight(controller: AbstractController, plant: AbstractPlant, x0: State, key: Array
                ) -> dict[str, Any]:
        decide, settle = _make_step(controller, cfg, sensors, wind, limited)
        start = _make_start(controller, reference, sensors, wind, dt)
        finish = _make_finish(controller, reference, cfg)

        def step(key: Streams, carry: Carry, xs: tuple[Array, RefSample]) -> tuple[Carry, Array]:
            k, ref = xs
            p = decide(plant, carry, k, ref, key)
            ext = external(wind, dryden_of(wind, dt), plant, carry.air, k * dt)
            ps_new = plant.step_active(carry.plant_state, p.act, k * dt, cfg.dt, cfg.substeps,
                                       carry.status <= Status.SATURATED, ext)
            return settle(plant, carry, k, ref, p, ps_new, key)

        key = jax.random.wrap_key_data(key)
        carry0 = start(plant, x0, key)
        stepf = functools.partial(step, streams(key))
        if checkpoint:
            stepf = jax.checkpoint(stepf)
        # the reference does not depend on the run: sampled once, outside the loop
        ks = jnp.arange(n_steps)
        refs = reference.sample(ks * dt)
        if le == 1 or cfg.series == "none":  # one scan: nothing logged, or every step
            carry, rows = jax.lax.scan(stepf, carry0, (ks, refs), unroll=cfg.unroll)
        else:
            blocks = jax.tree_util.tree_map(lambda a: a.reshape(n_rows, le), (ks, refs))

            def block(c: Carry, xs: tuple) -> tuple[Carry, Array]:
                c, first = stepf(c, jax.tree_util.tree_map(lambda a: a[0], xs))
                rest = jax.tree_util.tree_map(lambda a: a[1:], xs)
                c, _ = jax.lax.scan(stepf, c, rest, unroll=min(cfg.unroll, le - 1) or 1)
                return c, first
            carry, rows = jax.lax.scan(block, carry0, blocks)
        return finish(plant, carry, rows, refs)

    return flight


#: Batches are padded to a multiple of this many runs (see :func:`_run_batch`).
BATCH_MULTIPLE = 8


@functools.lru_cache(maxsize=32)
def _jitted(reference: Any, cfg: SimConfig, batched: bool, sensors: SensorModel = IDEAL_SENSORS,
            wind: WindModel = STILL, limited: bool = True,
            static_controller: AbstractController | None = None):
    """The jitted flight, ``vmap``-ed when ``batched``; ``jit`` traces it again for each kind of
    plant and each controller structure, never for new gains.

    With ``static_controller`` its gains are compile-time constants and the function is
    ``(plant, x0, key)``; without, it is ``(controller, plant, x0, key)`` and a batched flight
    takes a stacked controller (one gain set per run).  One controller flies with constant
    gains: XLA contracts products of run-time gains into FMAs differently in a batch's vector
    code and a single run's scalar code, so only constant gains keep a batch equal to a loop
    of single runs bit for bit (docs/controllers.md, "Gains as data").
    """
    flight = make_flight(reference, cfg, sensors, wind, limited)
    if static_controller is not None:
        run = functools.partial(flight, static_controller)
        return jax.jit(jax.vmap(run) if batched else run)
    return jax.jit(jax.vmap(flight) if batched else flight)


def _compiled(controller: AbstractController, reference: Any, cfg: SimConfig, batched: bool,
              sensors: SensorModel = IDEAL_SENSORS, wind: WindModel = STILL, limited: bool = True):
    """The jitted run ``(plant, x0, key)`` of this controller: its gains as constants, or as data
    for a stacked batch of gain sets (:func:`_jitted`)."""
    return _bind(_jitted, (reference, cfg, batched, sensors, wind, limited), controller)


def _bind(cached: Any, args: tuple, controller: AbstractController):
    """``cached(*args, static_controller)`` for one controller (its gains compiled in), or
    ``cached(*args)`` with a stacked controller bound as its first argument (gains as data)."""
    if controller_batch_size(controller) is None:
        return cached(*args, controller)
    return functools.partial(cached(*args), controller)


def _run_batch(controller: AbstractController, reference: Any, cfg: SimConfig,
               plant: AbstractPlant, xs: State, keys: Array, sensors: SensorModel,
               wind: WindModel) -> dict[str, Any]:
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
        plant = jax.tree_util.tree_map(rep, plant)
        keys = rep(keys)
        if controller_batch_size(controller) is not None:  # a batch of gain sets
            controller = jax.tree_util.tree_map(rep, controller)
    limited = has_limits(plant.vehicle)
    out = xla_ffi.call(_compiled(controller, reference, cfg, True, sensors, wind, limited), plant, xs, keys)
    return jax.tree_util.tree_map(lambda a: a[:n], out) if pad else out


def _replay(reference: Any, cfg: SimConfig, sensors: SensorModel, wind: WindModel, limited: bool,
            controller: AbstractController, plant: AbstractPlant, ps: Any, cs: Any, sense: Any, air: Any,
            key: Array, k: Array) -> tuple[State, dict[str, Array]]:
    """The step that ended a run, again from its last valid state: ``(next state, info)``."""
    with trig.using(cfg.trig):
        return _replay_traced(controller, reference, cfg, sensors, wind, plant, ps, cs, sense, air, key,
                              k, limited)


def _replay_traced(controller: AbstractController, reference: Any, cfg: SimConfig, sensors: SensorModel,
                   wind: WindModel, plant: AbstractPlant, ps: Any, cs: Any, sense: Any, air: Any,
                   key: Array, k: Array, limited: bool) -> tuple[State, dict[str, Array]]:
    t = k * cfg.dt
    y = plant.observe(ps)
    if not sensors.ideal:
        y, _ = measure(sensors, sense, y, streams(jax.random.wrap_key_data(key)).sensor, k)
    cs_new, info, act, *_ = decide_step(controller, plant, t, y, reference.sample(t), cs, cfg.allocation,
                                        limited)
    return _plant_step(cfg, wind, plant, ps, act, air, t), info


@functools.lru_cache(maxsize=32)
def _compiled_replay(reference: Any, cfg: SimConfig, sensors: SensorModel, wind: WindModel,
                     limited: bool = True, static_controller: AbstractController | None = None):
    """The jitted, batched :func:`_replay`: ``(controller, ...)`` for stacked gain sets, or with
    one controller's gains as constants (as :func:`_jitted`)."""
    replay = functools.partial(_replay, reference, cfg, sensors, wind, limited)
    if static_controller is not None:
        return jax.jit(jax.vmap(functools.partial(replay, static_controller)))
    return jax.jit(jax.vmap(replay))


def _plant_step(cfg: SimConfig, wind: WindModel, plant: AbstractPlant, ps: Any, act: Actuators,
                air: Any, t: Array) -> State:
    with trig.using(cfg.trig):
        ext = external(wind, dryden_of(wind, cfg.dt), plant, air, t)
        return plant.observe(plant.step(ps, act, t, cfg.dt, cfg.substeps, ext))


def _reasons(out: dict[str, Any], controller: AbstractController, reference: Any, cfg: SimConfig,
             plant: AbstractPlant, keys: np.ndarray, sensors: SensorModel, wind: WindModel) -> np.ndarray:
    """One line per run saying what ended it (batched ``out``; ``plant`` batched alike)."""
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
    take = lambda tree, sel: jax.tree_util.tree_map(lambda a: jnp.asarray(np.asarray(a)[sel]), tree)
    pl_all = jax.tree_util.tree_map(lambda a: np.broadcast_to(np.asarray(a), status.shape), plant)
    s_new = np.empty((failed.size, N_STATES))
    info: dict[str, np.ndarray] = {}
    if logged.any():
        sel, rows = failed[logged], k_end[logged] // le
        act = Actuators(*(jnp.asarray(np.asarray(out["actuators"])[sel, rows, c]) for c in range(4)))
        nxt = jax.vmap(functools.partial(_plant_step, cfg, wind))(
            take(pl_all, sel), take(out["plant_end"], sel), act, take(out["air_end"], sel),
            jnp.asarray(k_end[logged] * cfg.dt))
        s_new[logged] = np.stack([np.asarray(c) for c in nxt], -1)
        for kk, v in out["info"].items():
            info.setdefault(kk, np.full(failed.size, np.nan))[logged] = np.asarray(v)[sel, rows]
    if (~logged).any():
        sel = failed[~logged]
        batched_ctrl = controller_batch_size(controller) is not None
        replay = _bind(_compiled_replay, (reference, cfg, sensors, wind, has_limits(plant.vehicle)),
                       take(controller, sel) if batched_ctrl else controller)
        nxt, inf = replay(
            take(pl_all, sel), take(out["plant_end"], sel), take(out["cstate_end"], sel),
            take(out["sense_end"], sel), take(out["air_end"], sel), jnp.asarray(keys[sel]),
            jnp.asarray(k_end[~logged]))
        s_new[~logged] = np.stack([np.asarray(c) for c in nxt], -1)
        for kk, v in inf.items():
            info.setdefault(kk, np.full(failed.size, np.nan))[~logged] = np.asarray(v, dtype=float)
    one = lambda i: jax.tree_util.tree_map(lambda a: a[i], pl_all)
    fault = np.asarray(out["fault"])
    for j, i in enumerate(failed):
        t = f" at t = {k_end[j] * cfg.dt:.6g} s"
        x = s_new[j]
        if status[i] == Status.SINGULAR:
            reasons[i] = controller.singular_reason({kk: v[j] for kk, v in info.items()}) + t
        elif status[i] == Status.LOOP_UNSOLVED:
            reasons[i] = controller.loop_reason({kk: v[j] for kk, v in info.items()}) + t
        elif status[i] == Status.FAULT:
            reasons[i] = one(i).fault_reason(int(fault[i])) + t + " (the last state before it is kept)"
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
    o.pop("plant_end")
    o.pop("sense_end")
    o.pop("air_end")
    o.pop("fault")
    metrics = finish_metrics(acc, o["end_time"], o.pop("final_error"), o.pop("max_error2"),
                             o.pop("max_error_at"))
    # the distance to the reference per row: from the full rows, or the loop's error vectors
    e_rows = o.pop("error_rows")
    if np.shape(o["state"])[-2] > 0:
        e_rows = np.asarray(o["state"])[..., list(POSITION)] - np.asarray(o["ref"])[..., :3]
    T = np.asarray(o["end_time"], dtype=float)[..., None]
    with np.errstate(invalid="ignore", divide="ignore"):
        u_rms = np.where(T > 0, np.sqrt(np.asarray(o.pop("unallocated_sq")) / np.where(T > 0, T, 1.0)), 0.0)
    return Result(
        t=np.asarray(o["t"]), state=np.asarray(o["state"]), ref=np.asarray(o["ref"]),
        inputs=np.asarray(o["inputs"]), actuators=np.asarray(o["actuators"]),
        info={k: np.asarray(v) for k, v in o["info"].items()},
        valid=np.asarray(o["valid"]), position_error=distance(e_rows),
        final_state=np.asarray(o["final_state"]), status=np.asarray(o["status"]),
        end_time=np.asarray(o["end_time"]), saturated_steps=np.asarray(o["saturated_steps"]),
        clipped_steps=np.asarray(o["clipped_steps"]), unallocated_rms=u_rms,
        unallocated_max=np.asarray(o["unallocated_max"]), metrics=metrics, reasons=reasons,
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


def _check_types(controller: AbstractController | None, reference: Any, cfg: SimConfig) -> None:
    if controller is not None and not isinstance(controller, AbstractController):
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


def simulate(
    controller: AbstractController, reference: Any, cfg: SimConfig | None = None,
    plant: Vehicle | AbstractPlant | None = None, x0: Any = None,
    sensors: SensorModel | None = None, seed: int = 0, wind: WindModel | None = None,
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
    seed : the run's seed (its sensor noise and turbulence; :func:`birotor.sensors.key_data`).
    wind : the air (:class:`~birotor.wind.WindModel`: mean wind, Dryden turbulence, gust,
        external load); default still air.

    Returns
    -------
    Result
        Arrays per logged row, the final (last valid) state, the :class:`Status` and the
        reason the run ended (``res.status_enum()``, ``res.reason()``), and the metrics.
        Runs in float64 without changing JAX's global setting.
    """
    cfg = SimConfig() if cfg is None else cfg
    sensors = _check_sensors(sensors)
    wind = _check_wind(wind, plant)
    key = jnp.asarray(key_data(_check_seed(seed)))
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
    with float64():
        x0 = state_from_array(jnp.asarray(xs))
        compiled = _compiled(controller, reference, cfg, False, sensors, wind, has_limits(plant.vehicle))
        out = jax.device_get(xla_ffi.call(compiled,
                                          plant, x0, key))
        one = jax.tree_util.tree_map(lambda a: np.asarray(a)[None], out)
        reasons = _reasons(one, controller, reference, cfg, plant, np.asarray(key)[None], sensors, wind)
    return _to_result(out, np.asarray(reasons[0], dtype=object))


def simulate_batch(
    controller: AbstractController, reference: Any, cfg: SimConfig | None = None,
    plants: Vehicle | AbstractPlant | None = None, x0: Any = None, n: int | None = None,
    sensors: SensorModel | None = None, keys: Any = None, wind: WindModel | None = None,
) -> Result:
    """Simulate a batch of runs on the same code path as :func:`simulate` (``vmap``).

    ``x0`` is ``(n, 12)`` (or ``None`` with ``n`` given: all at rest at the origin); ``plants``
    is a :class:`Vehicle` whose numeric fields are arrays of shape ``(n,)`` (see
    :func:`stack_vehicles`) or a plant of such a vehicle (``make_plant("rigid", stacked)``),
    or ``None`` for the controller's vehicle in every run.  ``sensors`` as for :func:`simulate`;
    ``keys`` the runs' raw keys ``(n, 2)`` uint32 (:func:`birotor.sensors.key_data`; default
    run ``i`` gets ``key_data(0, i)``).  ``controller`` is one controller for every run, or a
    batch of ``n`` gain sets (:func:`~birotor.controllers.stack_controllers`): run ``i`` then
    flies gain set ``i``: its result does not depend on the other gain sets, and equals the single
    run of its gain set to round-off (1e-12).  A new gain set of the same structure reuses the
    compiled batch.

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
    sensors = _check_sensors(sensors)
    wind = _check_wind(wind, plant)
    if keys is None:
        keys = np.stack([key_data(0, i) for i in range(nb)])
    keys = np.asarray(keys)
    if keys.shape != (nb, 2) or keys.dtype != np.uint32:
        raise ConfigError(f"simulate_batch: keys must be uint32 of shape ({nb}, 2) (key_data), got "
                          f"{keys.dtype} {keys.shape}")
    with float64():
        out = _run_batch(controller, reference, cfg, plant, state_from_array(jnp.asarray(xs)),
                         jnp.asarray(keys), sensors, wind)
        out = jax.device_get(out)
        reasons = _reasons(out, controller, reference, cfg, plant, keys, sensors, wind)
    return _to_result(out, reasons)


def _check_sensors(sensors: Any) -> SensorModel:
    if sensors is None:
        return IDEAL_SENSORS
    if not isinstance(sensors, SensorModel):
        raise ConfigError(f"sensors must be a SensorModel (birotor.sensors), got {shorten(sensors)}")
    return sensors


def _check_wind(wind: Any, plant: AbstractPlant) -> WindModel:
    if wind is None:
        return STILL
    if not isinstance(wind, WindModel):
        raise ConfigError(f"wind must be a WindModel (birotor.wind), got {shorten(wind)}")
    return wind


#: The streams of a run's key (``jax.random.fold_in(key, stream)``): the per-step normals of the
#: sensors and of the turbulence (:mod:`birotor.noise`), and the turbulence's initial draw.
SENSOR_STREAM, WIND_STREAM, WIND_INIT = 0, 1, 2


def stream(key: Array, which: int) -> Array:
    return jax.random.fold_in(key, which)


class Streams(NamedTuple):
    """The key words of a run's per-step streams (:func:`birotor.noise.stream_words`), derived
    once before its loop."""

    sensor: tuple[Array, Array]
    wind: tuple[Array, Array]


def streams(key: Array) -> Streams:
    return Streams(noise.stream_words(key, SENSOR_STREAM), noise.stream_words(key, WIND_STREAM))


@functools.lru_cache(maxsize=64)
def dryden_of(wind: WindModel, dt: float) -> Dryden | None:
    """The Dryden filters of ``wind`` at the control period (``None`` without turbulence)."""
    return dryden(wind, dt) if wind.turbulent else None


def external(wind: WindModel, d: Dryden | None, plant: AbstractPlant, air: Any, t: Array) -> External | None:
    """The external load over the step at ``t``: the wind's force ``gamma * w`` through eq. (15)
    on the air-relative velocity, plus the load of the ``[wind]`` table; ``None`` in still air."""
    if wind.still:
        return None
    v = plant.vehicle
    w = air_velocity(wind, d, air, t)
    gamma = jnp.stack([jnp.asarray(v.gamma_x), jnp.asarray(v.gamma_y), jnp.asarray(v.gamma_z)], -1)
    on = ((t >= wind.load_start) & (t < wind.load_end)).astype(jnp.float64)
    force, torque = gamma * w + on * jnp.asarray(wind.force), on * jnp.asarray(wind.torque)
    if wind.load_profile:  # the time profile of the external load (load_file / load_profile)
        f, m = profile_load(wind, t)
        force, torque = force + f, torque + m
    return External(force, torque)


def _check_seed(seed: Any) -> int:
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or not 0 <= seed < 2**64:
        raise ConfigError(f"seed must be an integer in [0, 2^64), got {shorten(seed)}")
    return int(seed)


def has_limits(v: Vehicle) -> bool:
    """Whether any run of ``v`` (one vehicle or a stacked batch) has a finite actuator limit:
    ``omega_min > 0``, a finite ``omega_max`` or a finite ``tilt_max`` (a static fact of the
    compiled loop, :func:`decide_step`)."""
    a = lambda f: np.asarray(getattr(v, f), dtype=float)
    return bool(np.any(a("omega_min") > 0) or np.any(np.isfinite(a("omega_max")))
                or np.any(np.isfinite(a("tilt_max"))))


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
