"""The closed loop of one run, as a pure function (:func:`make_flight`).

The time loop is a ``lax.scan`` whose :class:`Carry` holds the plant's own state, the
controller's state, each component's state (:mod:`birotor.components`), the status, the
integrals and what explains a failure.  Each control step ``k`` (time ``t_k = k dt``):

1. the plant's observation ``x_k`` (the 12 states of eq. 36), after each component's
   ``observe`` (sensors), and ``ref(t_k)`` give the controller's virtual inputs ``u`` (eq. 22);
2. the controller's allocation (with its nominal vehicle) turns them into rotor speeds and
   tilts (eq. 32-35), which the plant's limits clip (saturation is counted);
3. the plant advances one period with the actuators held and the components' loads applied
   (wind, external loads); the components advance (turbulence filters);
4. the status, the Table 4 integrals and the logged row (:mod:`birotor.recorder`) follow.

A run stops advancing (its state is frozen and the rest of its rows marked invalid) as soon as
the state is not finite, leaves the envelope of :class:`~birotor.sim.settings.SimConfig`, the
controller reports a singular demand or an unsolved inner solve (``info["loop_unsolved"]``) or
the plant a fault.  The first failing step's next state and the controller's info are kept in
the carry (:class:`Failure`), so the reason is worded from the loop's own numbers
(:func:`birotor.sim.outcome.reasons`), never by flying the step again.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from birotor import noise, trig
from birotor.allocation import actuators_from_inputs, allocate, saturate_each
from birotor.components import Component, active
from birotor.config import ConfigError, shorten
from birotor.controllers.base import AbstractController
from birotor.conventions import N_STATES, Actuators, Inputs, State
from birotor.dynamics import actuator_wrench
from birotor.metrics import METRIC_KEYS
from birotor.plants import AbstractPlant, External, PaperPlant
from birotor.recorder import layout_for
from birotor.references import RefSample
from birotor.sim.outcome import Status
from birotor.sim.settings import SimConfig, envelope_ok
from birotor.vehicle import Vehicle


def rk4_step(s: State, act: Actuators, plant: Vehicle, dt: float, substeps: int = 1) -> State:
    """Advance the paper's model (eq. 29) over one control period with actuators held
    (zero-order hold): :meth:`PaperPlant.step <birotor.plants.PaperPlant.step>`."""
    return PaperPlant(plant).step(s, act, 0.0, dt, substeps)


class Failure(NamedTuple):
    """What explains the step that ended a run (kept by the loop at that step)."""

    state: Array  # (12,) the observed state the step led to (non-finite, outside the envelope)
    info: Array  # (n,) the controller's logged info at the step (recorder.Layout.info order)


class Carry(NamedTuple):
    """What the time loop carries from one control step to the next (one run)."""

    plant_state: Any  # the plant's own state (a pytree)
    cstate: Any  # the controller's state
    comps: tuple[Any, ...]  # each component's state
    status: Array  # int32 Status
    end_k: Array  # steps kept so far (the run ends at end_k * dt)
    n_sat: Array  # steps with a clipped actuator or command
    acc: tuple[Array, ...]  # the Table 4 integrals so far
    n_clip: Array  # (4,) steps in which each actuator (omega1, omega2, tilt1, tilt2) was clipped
    fault: Array  # the plant's fault code at the step that ended the run (0 if none)
    unalloc: Any  # ((4,) sum of dt * du^2, (4,) max |du|) of the unallocated wrench du
    #: the logged, valid step of largest squared position error so far: (e^2, e_x, e_y, e_z)
    emax: Any
    failure: Failure


class Pending(NamedTuple):
    """What a control step decided before the plant advances."""

    s: State  # the observed (true) state x_k
    cstate: Any  # the controller's next state
    info: dict  # the controller's info
    act: Actuators  # the actuators held over the step, clipped by the plant's limits
    u: Inputs  # what the plant receives, eq. (22) of its vehicle
    clipped: Array  # an actuator or command was clipped
    clip_each: Array  # (4,) which actuators were clipped
    comps: tuple[Any, ...]  # the components' state after their observe hooks
    unalloc: Any  # (4,) the unallocated wrench (birotor.allocation.allocate)


def decide_step(controller: AbstractController, plant: AbstractPlant, t: Array, s: State,
                ref: RefSample, cs: Any, allocation: str = "clip", limited: bool = True,
                active: Array | None = None) -> tuple[Any, dict, Actuators, Inputs, Array, Array, Array]:
    """The controller's part of a control period: its inputs from the observed state ``s``,
    allocated with its nominal vehicle (eq. 32-35) within the plant's limits
    (:func:`birotor.allocation.allocate`, ``allocation`` = ``"clip"`` or ``"priority"``).
    Returns ``(controller state, info, actuators, inputs the plant receives (eq. 22 of its
    vehicle), clipped, clipped per actuator (4,), unallocated wrench (4,))``.

    ``limited`` (static) is false when no run's vehicle has a finite limit
    (:func:`~birotor.sim.api.has_limits`): nothing can then be clipped, and the loop is exactly
    the paper's (no unallocated wrench to form: zeros).  ``active`` (bool, one per run; ``None``:
    all) is false for runs that have ended (:meth:`AbstractController.step_active`).
    """
    if active is None:
        u_cmd, cs_new, info = controller.step(t, s, ref, cs)
    else:
        u_cmd, cs_new, info = controller.step_active(t, s, ref, cs, active)
    if limited:
        act, each, unalloc = allocate(u_cmd, controller.vehicle, plant.vehicle, allocation)
    else:
        act, each = saturate_each(actuators_from_inputs(u_cmd, controller.vehicle), plant.vehicle)
        unalloc = jnp.zeros(jnp.shape(u_cmd.u1) + (4,), jnp.result_type(u_cmd.u1))
    clipped = each.omega1 | each.omega2 | each.tilt1 | each.tilt2
    u = actuator_wrench(act, plant.vehicle).inputs  # what the plant receives, eq. (22)/(31)
    return cs_new, info, act, u, clipped, jnp.stack(each, -1), unalloc


def total_load(components: tuple[Component, ...], states: tuple[Any, ...], plant: AbstractPlant,
               s: State, act: Actuators, t: Array, dt: float) -> External | None:
    """The sum of the components' loads over the step at ``t`` (``None`` if none has one)."""
    ext = None
    for comp, st in zip(components, states, strict=True):
        e = comp.load(st, plant, s, act, t, dt)
        if e is not None:
            air = e.air if ext is None or ext.air is None else (
                ext.air if e.air is None else ext.air + e.air)  # air velocities superpose
            ext = e if ext is None else External(ext.force + e.force, ext.torque + e.torque, air)
    return ext


def _status(c: Carry, plant: AbstractPlant, ps_new: Any, s_new: State, info: dict, clipped: Array,
            cfg: SimConfig) -> tuple[Array, Array]:
    """The status after a step and the plant's fault code (see the module's docstring)."""
    f_now = plant.fault(c.plant_state)
    fault = jnp.where(f_now != 0, f_now, plant.fault(ps_new))
    finite = jnp.all(jnp.stack([jnp.isfinite(v) for v in s_new]))
    singular = info["singular"]
    unsolved = info.get("loop_unsolved", False)  # a controller's inner solve failed
    # a fault of the observed state comes first: the controller saw a state that is not
    # defined (e.g. Euler rates at gimbal lock), so what it computed means nothing
    checks = ((f_now != 0, Status.FAULT), (singular, Status.SINGULAR), (unsolved, Status.LOOP_UNSOLVED),
              (fault != 0, Status.FAULT), (~finite, Status.NAN), (~envelope_ok(s_new, cfg), Status.DIVERGED))
    new = jnp.where(clipped, jnp.maximum(c.status, Status.SATURATED), c.status)
    for cond, st in reversed(checks):
        new = jnp.where(cond, st, new)
    return new.astype(jnp.int32), fault


def make_flight(reference: Any, cfg: SimConfig, sensors: Component | None = None,
                wind: Component | None = None, limited: bool = True, checkpoint: bool = False,
                components: tuple[Component, ...] = ()) -> Flight:
    """The pure closed-loop flight ``flight(controller, plant, x0, key) -> dict of arrays``.

    ``controller`` is a pytree (its gains are leaves, :class:`~birotor.controllers.base.
    AbstractController`), so one jitted ``flight`` flies any gain set of the same structure
    without compiling again, ``jax.vmap`` flies a batch of gain sets, and ``jax.grad`` of an
    output (``out["acc"]``: the Table 4 integrals ``int u1^2, int u2^2, int ex^2, int ey^2,
    int ez^2``) differentiates the whole flight with respect to the gains.  ``plant`` is an
    :class:`~birotor.plants.AbstractPlant`, ``x0`` a :class:`~birotor.conventions.State`,
    ``key`` the run's raw key (2 uint32: its streams drive the components' draws);
    ``sensors``, ``wind`` and ``components``: the loop's components (:mod:`birotor.components`;
    sensors first, then wind, then the others; inert ones are left out); ``limited``: whether
    the vehicle has actuator limits (:func:`~birotor.sim.api.has_limits`).  Run it under
    :data:`~birotor.sim.settings.float64`.

    The flight is also three pure pieces (:class:`Flight`): ``start`` (the carry before the
    first step), ``segment`` (a number of steps from a carry) and ``finish`` (the outputs);
    :func:`~birotor.sim.simulate` and :func:`~birotor.sim.simulate_batch` fly the segments one
    after another, so that Ctrl-C stops a run between two of them.

    For gradients, jit the gradient and fly ``cfg.unroll = 1`` (the default): XLA compiles the
    reverse pass of a loop body unrolled four times slowly and in many GB (a 0.5 s CBFL flight:
    30 s and 1.2 GB with ``unroll = 1``; more than 12 GB with ``unroll = 4``, not jitted).
    ``checkpoint``: each control step is a ``jax.checkpoint``, so the reverse pass keeps only
    the carry of every step and computes the rest again (less memory for long flights, about
    one more forward pass of time; the values are the same).
    """
    check_types(None, reference, cfg)
    comps = active(tuple(c for c in (sensors, wind) if c is not None) + tuple(components))
    return Flight(reference, cfg, comps, limited, checkpoint)


class Flight:
    """The closed loop of one run (see :func:`make_flight`): ``flight(controller, plant, x0,
    key)``, or its pieces ``start``, ``segment`` and ``finish``.  Static: the reference, the
    settings, the components and whether the vehicle has limits (hashable, so equal flights
    share compilations)."""

    def __init__(self, reference: Any, cfg: SimConfig, comps: tuple[Component, ...], limited: bool,
                 checkpoint: bool = False) -> None:
        self.reference, self.cfg, self.comps = reference, cfg, comps
        self.limited, self.checkpoint = limited, checkpoint

    def _key(self) -> tuple:
        return (self.reference, self.cfg, self.comps, self.limited, self.checkpoint)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Flight) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    # -- the whole flight ------------------------------------------------------------------------
    def __call__(self, controller: AbstractController, plant: AbstractPlant, x0: State, key: Array
                 ) -> dict[str, Any]:
        carry = self.start(controller, plant, x0, key)
        carry, rows = self.segment(controller, plant, carry, key, 0, self.cfg.n_steps)
        return self.finish(controller, plant, carry, rows)

    def _check(self, controller: Any, plant: Any) -> None:
        """Checked while JAX traces (what is checked is static: types, the period)."""
        if not isinstance(controller, AbstractController) or not isinstance(plant, AbstractPlant):
            raise ConfigError(f"make_flight: flight(controller, plant, x0, key) takes a controller and a "
                              f"plant (birotor.make_plant), got {shorten(controller)}, {shorten(plant)}")
        if not math.isclose(controller.dt, self.cfg.dt):
            raise ConfigError(f"make_flight: controller dt ({controller.dt}) differs from simulation "
                              f"dt ({self.cfg.dt})")

    def _streams(self, key: Array) -> tuple[tuple[Any, Any], ...]:
        key = jax.random.wrap_key_data(key)
        return tuple(noise.stream_keys(key, c.stream) if c.stream is not None else (None, None)
                     for c in self.comps)

    # -- the pieces ------------------------------------------------------------------------------
    def start(self, controller: AbstractController, plant: AbstractPlant, x0: State, key: Array) -> Carry:
        """The carry of a run before its first step."""
        self._check(controller, plant)
        if not isinstance(x0, State):
            raise ConfigError(f"make_flight: x0 must be a birotor.conventions.State "
                              f"(state_from_array), got {shorten(x0)}")
        with trig.using(self.cfg.trig):
            layout = layout_for(controller)
            z = jnp.zeros_like(x0.x)
            i0 = jnp.asarray(0, dtype=jnp.int32)
            ps0 = plant.init(x0)
            s0 = plant.observe(ps0)
            z4 = jnp.zeros(jnp.shape(z) + (4,), z.dtype)
            dt = self.cfg.dt
            return Carry(
                ps0, controller.init(s0, self.reference.sample(z)),
                tuple(c.init(plant, s0, dt, ik) for c, (_, ik) in zip(self.comps, self._streams(key),
                                                                       strict=True)),
                jnp.asarray(Status.OK, dtype=jnp.int32), i0, i0, tuple(z for _ in METRIC_KEYS[:5]),
                jnp.zeros(jnp.shape(i0) + (4,), jnp.int32), i0, (z4, z4),
                (jnp.full_like(z, -jnp.inf), z, z, z),
                Failure(jnp.zeros(N_STATES, z.dtype), jnp.zeros(len(layout.info), z.dtype)))

    def segment(self, controller: AbstractController, plant: AbstractPlant, carry: Carry, key: Array,
                k0: Any, length: int) -> tuple[Carry, Any]:
        """Steps ``k0 .. k0 + length - 1`` from ``carry`` (``length`` static, a multiple of
        ``log_every``; ``k0`` may be traced): the next carry and the logged rows.  Steps at or
        past the end of the run (``k >= n_steps``) change nothing."""
        self._check(controller, plant)
        with trig.using(self.cfg.trig):
            return self._segment(controller, plant, carry, key, k0, length)

    def _segment(self, controller: AbstractController, plant: AbstractPlant, carry0: Carry, key: Array,
                 k0: Any, length: int) -> tuple[Carry, Any]:
        cfg, comps, reference, limited = self.cfg, self.comps, self.reference, self.limited
        dt, n_steps, le = cfg.dt, cfg.n_steps, cfg.log_every
        layout = layout_for(controller)
        words = tuple(w for w, _ in self._streams(key))
        padded = not (isinstance(k0, int) and k0 + length <= n_steps)  # steps past the end possible

        def decide(c: Carry, k: Array, ref: RefSample, live: Array) -> Pending:
            s = plant.observe(c.plant_state)
            y, states = s, list(c.comps)
            for i, comp in enumerate(comps):  # the controller sees the measurement
                y, states[i] = comp.observe(states[i], y, k, dt, words[i])
            cs_new, info, act, u, clipped, each, du = decide_step(controller, plant, k * dt, y, ref,
                                                                  c.cstate, cfg.allocation, limited, live)
            return Pending(s, cs_new, info, act, u, clipped | info["cmd_limited"], each, tuple(states), du)

        def settle(c: Carry, k: Array, ref: RefSample, p: Pending, ps_new: Any, live: Array
                   ) -> tuple[Carry, Any]:
            alive = live
            s, info, u = p.s, p.info, p.u
            s_new = plant.observe(ps_new)
            new_status, fault = _status(c, plant, ps_new, s_new, info, p.clipped, cfg)
            # a step whose demand was not realised (singular, unsolved loop) is not flown
            ok_step = alive & ~(info["singular"] | info.get("loop_unsolved", False))
            status = jnp.where(alive, new_status, c.status)
            advance = alive & (status <= Status.SATURATED)
            keep = lambda new, old: jax.tree_util.tree_map(lambda a, b: jnp.where(advance, a, b), new, old)
            end_k = jnp.where(advance, k + 1, c.end_k).astype(jnp.int32)
            n_sat = c.n_sat + (ok_step & p.clipped).astype(jnp.int32)
            n_clip = c.n_clip + (ok_step & p.clip_each).astype(jnp.int32)
            fault_code = jnp.where(alive & (status == Status.FAULT), fault, c.fault).astype(jnp.int32)
            # Table 4 integrals: ZOH inputs are exact; errors by the left rectangle rule.
            e = (s.x - ref.p[0], s.y - ref.p[1], s.z - ref.p[2])
            incr = (u.u1 * u.u1, u.u2 * u.u2, e[0] * e[0], e[1] * e[1], e[2] * e[2])
            # only steps whose result is kept count, so the integrals cover [0, end_time] exactly
            acc = tuple(a + jnp.where(advance, dt * d, 0.0) for a, d in zip(c.acc, incr, strict=True))
            # the largest error over the rows that are logged and valid (metrics.finish_metrics)
            e2 = incr[2] + incr[3] + incr[4]
            logged = ok_step if le == 1 else ok_step & (k % le == 0)
            larger = logged & (e2 > c.emax[0])
            emax = tuple(jnp.where(larger, a, b) for a, b in zip((e2, *e), c.emax, strict=True))
            du = jnp.where(advance, p.unalloc, 0.0)
            unalloc = (c.unalloc[0] + dt * du * du, jnp.maximum(c.unalloc[1], jnp.abs(du)))
            states = tuple(comp.advance(st, k, dt, w)
                           for comp, st, w in zip(comps, p.comps, words, strict=True))
            # what explains the run's end, kept at the step that ended it
            first = alive & (status >= Status.NAN)
            info_vec = jnp.stack([jnp.asarray(info[n], jnp.float64) for n in layout.info]) if layout.info \
                else c.failure.info
            failure = Failure(jnp.where(first, jnp.stack(s_new), c.failure.state),
                              jnp.where(first, info_vec, c.failure.info))
            nxt = Carry(keep(ps_new, c.plant_state), keep(p.cstate, c.cstate), keep(states, c.comps),
                        status, end_k, n_sat, acc, n_clip, fault_code, unalloc, emax, failure)
            # time, reference and validity are rebuilt after the loop from its inputs and end step
            if cfg.series == "full":
                return nxt, layout.row(s, u, p.act, plant.actual(c.plant_state, p.act), info)
            return nxt, (jnp.stack(e) if cfg.series == "error" else None)

        def step(carry: Carry, xs: tuple[Array, RefSample]) -> tuple[Carry, Any]:
            k, ref = xs
            live = carry.status <= Status.SATURATED
            if padded:
                live = live & (k < n_steps)
            p = decide(carry, k, ref, live)
            ext = total_load(comps, p.comps, plant, p.s, p.act, k * dt, dt)
            ps_new = plant.step_active(carry.plant_state, p.act, k * dt, dt, cfg.substeps, live, ext)
            return settle(carry, k, ref, p, ps_new, live)

        stepf = jax.checkpoint(step) if self.checkpoint else step
        # the reference does not depend on the run: sampled once per segment, outside the loop
        ks = k0 + jnp.arange(length)
        refs = reference.sample(ks * dt)
        if le == 1 or cfg.series == "none":  # one scan: nothing logged, or every step
            return jax.lax.scan(stepf, carry0, (ks, refs), unroll=cfg.unroll)
        blocks = jax.tree_util.tree_map(lambda a: a.reshape(length // le, le), (ks, refs))

        def block(c: Carry, xs: tuple) -> tuple[Carry, Any]:
            c, first = stepf(c, jax.tree_util.tree_map(lambda a: a[0], xs))
            rest = jax.tree_util.tree_map(lambda a: a[1:], xs)
            c, _ = jax.lax.scan(stepf, c, rest, unroll=min(cfg.unroll, le - 1) or 1)
            return c, first
        return jax.lax.scan(block, carry0, blocks)

    def finish(self, controller: AbstractController, plant: AbstractPlant, carry: Carry, rows: Any
               ) -> dict[str, Any]:
        """A run's outputs from its last carry and its logged rows (``cfg.series``: the full rows,
        the position error vectors, or ``None``), exactly ``n_steps / log_every`` of them."""
        with trig.using(self.cfg.trig):
            return _outputs(controller, self.reference, self.cfg, plant, carry, rows)


def _outputs(controller: AbstractController, reference: Any, cfg: SimConfig, plant: AbstractPlant,
             carry: Carry, rows: Any) -> dict[str, Any]:
    """A run's outputs from its last carry and its logged rows (``cfg.series``: the full rows,
    the position error vectors, or ``None``)."""
    dt, le = cfg.dt, cfg.log_every
    layout = layout_for(controller)
    k_rows = jnp.arange(0, cfg.n_steps, le)
    err_rows = jnp.zeros((0, 3))
    refs = reference.sample(k_rows * dt)
    if cfg.series != "full":  # the per-row outputs have no rows (but t and valid, for "error")
        if rows is not None:
            err_rows = rows
        else:
            k_rows = k_rows[:0]
        refs = jax.tree_util.tree_map(lambda a: a[:0], refs)
        rows = jnp.zeros((0, layout.n_columns), jnp.result_type(float))
    s_end = plant.observe(carry.plant_state)
    status, end_k = carry.status, carry.end_k
    ref_end = reference.sample(end_k * dt)
    final_err = jnp.sqrt((s_end.x - ref_end.p[0]) ** 2 + (s_end.y - ref_end.p[1]) ** 2
                         + (s_end.z - ref_end.p[2]) ** 2)
    # a row is valid if its state was inside the envelope; the row of a step whose demand
    # was not realised (singular, unsolved loop) is not
    valid = k_rows < end_k + ((status != Status.SINGULAR) & (status != Status.LOOP_UNSOLVED))
    cols = layout.split(rows)
    return {
        "t": k_rows * dt, "state": cols["state"],
        "ref": jnp.stack([refs.p[0], refs.p[1], refs.p[2], refs.psi], -1),
        "inputs": cols["inputs"], "actuators": cols["actuators"], "actual": cols["actual"],
        "info": cols["info"],
        "valid": valid, "final_state": jnp.stack(s_end, -1), "status": status,
        "end_time": end_k * dt, "saturated_steps": carry.n_sat, "acc": carry.acc,
        "clipped_steps": carry.n_clip, "unallocated_sq": carry.unalloc[0],
        "unallocated_max": carry.unalloc[1], "final_error": final_err, "fault": carry.fault,
        "error_rows": err_rows, "max_error2": carry.emax[0], "max_error_at": jnp.stack(carry.emax[1:]),
        "failure_state": carry.failure.state, "failure_info": carry.failure.info,
    }


def check_types(controller: AbstractController | None, reference: Any, cfg: SimConfig) -> None:
    """Refuse a controller, reference or settings of the wrong type (one line)."""
    if controller is not None and not isinstance(controller, AbstractController):
        raise ConfigError(f"controller must be an AbstractController (make_controller), got "
                          f"{shorten(controller)}")
    if not callable(getattr(reference, "sample", None)):
        raise ConfigError(f"reference must be a path with a sample(t) method (make_reference), "
                          f"got {shorten(reference)}")
    if not isinstance(cfg, SimConfig):
        raise ConfigError(f"cfg must be a SimConfig, got {shorten(cfg)}")


__all__ = ["Carry", "Failure", "Flight", "Pending", "check_types", "decide_step",
           "make_flight", "rk4_step", "total_load"]
