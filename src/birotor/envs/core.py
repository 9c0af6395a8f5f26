r"""The functional, pure-JAX learning environment (the gymnax convention).

:class:`FunctionalEnv` is a set of pure functions over an explicit state, so that a learner
written in JAX can ``jit`` and ``vmap`` a whole training loop over it:

* ``reset(key, params) -> (obs, state)``;
* ``step(key, state, action, params) -> (obs, state, reward, done, info)``, which resets an
  episode that ended (the observation and state returned then belong to the new episode; the
  last observation of the old one is ``info["final_obs"]``), as gymnax's environments do;
* ``reset_env`` and ``step_env``: the same without the automatic reset (``step_env`` returns
  ``terminated`` and ``truncated`` apart);
* ``action_space(params)``, ``observation_space(params)`` (:class:`Box`) and
  ``default_params``.

Everything flies on the simulator's own loop (:class:`birotor.sim.loop.Flight`): an environment
step holds the action for ``hold`` control periods and flies them as one segment of the loop,
with the run's plant, actuators, wind, sensors and statuses, exactly as ``birotor simulate``
would.  The action enters through :class:`~birotor.envs.policy.PolicyController`.

**Observation** (float32, :data:`OBS_NAMES`, each bounded by :meth:`FunctionalEnv.obs_bounds`
and clipped to it): what the controller would measure at the step (the components' ``observe``:
sensor noise, bias and delay) against the reference, as

* the position error ``R^T (p - p_ref)`` and the velocity error ``R^T (v - v_ref)`` in the body
  frame (``R`` of eq. 1), scaled by ``max_error`` and ``max_speed_error``;
* the attitude as the first and third columns of ``R`` (the body's x and z axes in the world
  frame: six numbers, no wrap-around) and the yaw error as ``(sin, cos)``;
* the body rates ``(p, q, r)`` over ``max_rate``;
* the actuators' actual state (rotor speeds ``omega_i / omega_h - 1`` over ``omega_range``,
  tilts over ``tilt_range``; clipped to ``[-3, 3]``);
* the previous action, the reference acceleration in the body frame over ``g`` (clipped to
  ``[-3, 3]``) and the fraction of the episode left.

**Reward**: the negative rate of the tuning objective's integral cost (:mod:`birotor.tune`,
eq. of :func:`birotor.tune.integral_cost` without the division by the horizon), over the step,
normalised by its value at the edge of the envelope:

.. math::

    r_k = -\frac{w_e \Delta\!\int |e|^2 + w_u \Delta\!\int (u_1^2 + u_2^2)/(m g)^2
    + w_a \Delta\!\int |\delta u|^2_{\rm scaled}}{\Delta t \; w_e e_{\max}^2}

so a step at the envelope's edge costs about 1, and the return of a completed episode is
``-W / (Delta t w_e e_max^2)`` with ``W`` the Table 4-like integral cost.  An episode that
terminates early pays ``penalty`` per environment step it did not fly (default 1: staying at
the envelope's edge to the end costs as much).

**Termination**: the run ended in the loop (status ``nan``, ``diverged``, ``singular``, ``fault``
or ``loop_unsolved``, :class:`birotor.sim.Status`), or it left the environment's envelope: a
position error beyond ``max_error``, a velocity error beyond ``max_speed_error`` or a body rate
beyond ``max_rate`` (unless ``envelope = False``: then only the loop's statuses end an episode,
as they end a run of ``birotor compare``).  ``info["status"]`` and ``info["envelope"]`` (an
index into :data:`ENVELOPE_REASONS`, reported either way) say which.  **Truncation** at the
duration of the run (``[sim] duration``).

**Uncertainty**: ``params.plants`` holds ``draws`` vehicles (and actuator numbers) drawn from an
uncertainty file as a Monte-Carlo study of the seed draws them; each reset picks one at random.
Held-out draws (:func:`birotor.robust.heldout_draws`) come from another seed and are never seen
in training.

The simulator computes in float64: run the functions under ``jax.enable_x64`` (the Gymnasium
environments do; a pure-JAX learner sets ``jax.config.update("jax_enable_x64", True)``).
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from birotor.config import ConfigError, Validated, build, param, shorten
from birotor.conventions import STATE_NAMES, State, state_from_array
from birotor.dynamics import rotation_matrix
from birotor.envs.policy import ACTIONS, N_ACTIONS, ActionScales, PolicyController, hover_speed
from birotor.sim.loop import Carry, Flight, make_flight
from birotor.sim.outcome import Status

#: The tasks (module docstring of :mod:`birotor.envs`).
TASKS: tuple[str, ...] = ("hover", "track")
#: Why an episode left the environment's envelope (``info["envelope"]``; 0: it did not).
ENVELOPE_REASONS: tuple[str, ...] = ("", "position error beyond max_error",
                                     "velocity error beyond max_speed_error", "body rate beyond max_rate")
#: The observation, in order.
OBS_NAMES: tuple[str, ...] = (
    "ex_b", "ey_b", "ez_b", "evx_b", "evy_b", "evz_b",
    "r11", "r21", "r31", "r13", "r23", "r33", "sin_epsi", "cos_epsi",
    "p", "q", "r",
    "omega1", "omega2", "tilt1", "tilt2",
    "a1_prev", "a2_prev", "a3_prev", "a4_prev",
    "ax_ref_b", "ay_ref_b", "az_ref_b", "time_left",
)
N_OBS = len(OBS_NAMES)
#: Bound of the clipped features (actuators, reference acceleration).
FEATURE_BOUND = 3.0


@dataclasses.dataclass(frozen=True)
class EnvOptions(Validated):
    """The options of an environment beyond its run config (``birotor.envs`` docstring)."""

    task: str = param("track", choices=TASKS)
    action: str = param("residual", choices=ACTIONS)
    hold: int = param(10, ge=1, le=100_000, why="control periods an action is held (10: 100 Hz at dt = 1 ms)")
    draws: int = param(0, ge=0, le=100_000,
                       why="vehicles drawn from the uncertainty file (0: the nominal one)")
    max_error: float = param(-1.0, ge=-1, le=1e4, nonzero=True, why="m, the envelope of the position "
                             "error (-1: the task's default, 5 for hover, 20 for track)")
    max_speed_error: float = param(10.0, gt=0, le=1e4, why="m/s; the envelope of the velocity error")
    max_rate: float = param(10.0, gt=0, le=1e4, why="rad/s; the envelope of the body rates")
    perturb_position: float = param(-1.0, ge=-1, le=1e3, why="m, half-width of the uniform start "
                                    "offset per axis (-1: the task's default, 1 for hover, 0 for track)")
    perturb_attitude: float = param(-1.0, ge=-1, le=1.0, why="rad, for roll, pitch and yaw (-1: the "
                                    "task's default, 0.2 for hover, 0 for track)")
    perturb_velocity: float = param(-1.0, ge=-1, le=100, why="m/s (-1: the task's default, 0.5 for "
                                    "hover, 0 for track)")
    perturb_rate: float = param(-1.0, ge=-1, le=100, why="rad/s, Euler rates (-1: the task's default, "
                                "0.5 for hover, 0 for track)")
    penalty: float = param(1.0, ge=0, le=1e6, why="reward lost per environment step not flown after "
                           "an early termination")
    envelope: bool = param(True, why="whether leaving the envelope ends an episode (false: only the "
                           "loop's own statuses do, as in birotor compare; the observation is still "
                           "scaled and clipped by it)")
    omega_range: float = param(0.5, gt=0, lt=1, why="a fraction of the hover rotor speed")
    tilt_range: float = param(0.5, gt=0, lt=1.5707963267948966, why="rad")
    virtual_range: float = param(0.5, gt=0, le=1, why="a fraction of m g (m g l for the torques)")
    residual_range: float = param(0.1, gt=0, le=1, why="a fraction of m g (m g l for the torques)")

    def scales(self) -> ActionScales:
        return ActionScales(self.action, self.omega_range, self.tilt_range, self.virtual_range,
                            self.residual_range)

    def validate(self, source: str) -> None:
        if -1 < self.max_error < 0:
            raise ConfigError(f"{source}: 'max_error' must be positive (or -1 for the task's default), "
                              f"got {self.max_error!r}")

    @property
    def error_bound(self) -> float:
        """``max_error`` with the task's default filled in (m)."""
        return self.max_error if self.max_error > 0 else (5.0 if self.task == "hover" else 20.0)

    def perturbation(self) -> tuple[float, float, float, float]:
        """``(position, attitude, velocity, rate)`` half-widths, the task's defaults filled in."""
        default = (1.0, 0.2, 0.5, 0.5) if self.task == "hover" else (0.0, 0.0, 0.0, 0.0)
        given = (self.perturb_position, self.perturb_attitude, self.perturb_velocity, self.perturb_rate)
        return tuple(d if g < 0 else g for g, d in zip(given, default, strict=True))  # type: ignore[return-value]


class Box(NamedTuple):
    """A bounded space of float32 arrays (``low <= x <= high`` elementwise), as gymnax's."""

    low: np.ndarray
    high: np.ndarray

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.low.shape)

    @property
    def dtype(self) -> Any:
        return jnp.float32

    def sample(self, key: Array) -> Array:
        return jax.random.uniform(key, self.shape, jnp.float32, self.low, self.high)

    def contains(self, x: Any) -> Array:
        x = jnp.asarray(x)
        return jnp.all((x >= self.low) & (x <= self.high))


class EnvParams(NamedTuple):
    """What an episode is drawn from: ``plants`` (a plant of ``M`` stacked vehicles, leading axis
    ``M``), the nominal start ``x0`` (12,) and the steps of an episode (gymnax's name)."""

    plants: Any
    x0: Array
    max_steps_in_episode: int


class EnvState(NamedTuple):
    """An episode: the loop's carry, the environment steps taken, the episode's plant and raw
    key (the noise and turbulence streams), its integral cost so far and its draw index."""

    carry: Carry
    k: Array  # int32 environment steps taken
    plant: Any
    key: Array  # (2,) uint32
    cost: Array
    draw: Array


class FunctionalEnv:
    """The pure-JAX environment (module docstring), built by :func:`birotor.envs.make_functional`.

    ``spec`` is a resolved run (:class:`birotor.experiment.RunSpec`: vehicle, plant with its
    actuators, sensors, wind, reference, period and duration, and for ``action = "residual"`` the
    base controller), ``options`` the :class:`EnvOptions`, ``objective`` the weights of the
    reward (:class:`birotor.tune.Objective`), ``draws`` the drawn runs (a
    :class:`birotor.robust.DrawSet`, or ``None`` for the nominal vehicle).
    """

    def __init__(self, spec: Any, options: EnvOptions, objective: Any, draws: Any = None) -> None:
        from birotor.actuators import actuator_model
        from birotor.sim import has_limits, stack_vehicles

        self.spec, self.options, self.objective = spec, options, objective
        cfg = dataclasses.replace(spec.sim, series="none")
        self.cfg = cfg
        base = spec.controller if options.action == "residual" else None
        self.controller = PolicyController(spec.vehicle, options.scales(), cfg.dt, "environment", base)
        if draws is None:
            vehicles, acts = [spec.vehicle], None
        else:
            vehicles, acts = list(draws.vehicles), list(draws.actuators)
        plant = spec.the_plant.replace_vehicle(stack_vehicles(vehicles))
        if acts is not None and any(a != actuator_model(spec.the_plant) for a in acts):
            plant = plant.replace_params(acts)
        self._plants = plant
        self.draws = draws
        self.n_draws = len(vehicles)
        self.flight: Flight = make_flight(spec.trajectory, cfg, sensors=spec.sensors, wind=spec.wind,
                                          limited=has_limits(plant.vehicle))
        self.n_steps = -(-cfg.n_steps // options.hold)  # environment steps of an episode
        self.step_dt = options.hold * cfg.dt
        self._perturb = options.perturbation()

    # -- the spaces ----------------------------------------------------------------------------
    @property
    def default_params(self) -> EnvParams:
        return EnvParams(self._plants, np.asarray(self.spec.x0, dtype=np.float64), self.n_steps)

    def action_space(self, params: EnvParams | None = None) -> Box:
        return Box(-np.ones(N_ACTIONS, np.float32), np.ones(N_ACTIONS, np.float32))

    def obs_bounds(self) -> np.ndarray:
        """The bound of each observation (:data:`OBS_NAMES`): ``|obs_i| <= bound_i``."""
        b = np.ones(N_OBS, np.float32)
        b[17:21] = FEATURE_BOUND  # actuators
        b[25:28] = FEATURE_BOUND  # reference acceleration
        return b

    def observation_space(self, params: EnvParams | None = None) -> Box:
        b = self.obs_bounds()
        lo = -b.copy()
        lo[-1] = 0.0  # time left
        return Box(lo, b)

    # -- the pieces ----------------------------------------------------------------------------
    def _check_x64(self) -> None:
        if jnp.zeros(()).dtype != jnp.float64:
            raise ConfigError("birotor.envs: the simulator computes in float64; run the environment under "
                              "jax.enable_x64(True) or set jax.config.update('jax_enable_x64', True)")

    def start(self, params: EnvParams, draw: Array, x0: Array, run_key: Array) -> tuple[Array, EnvState]:
        """The episode of draw ``draw`` from the state ``x0`` (12,) with the raw key ``run_key``
        (2 uint32, :func:`birotor.noise.key_data`): its first observation and state."""
        self._check_x64()
        plant = jax.tree_util.tree_map(lambda a: jnp.asarray(a)[draw], params.plants)
        carry = self.flight.start(self.controller, plant, state_from_array(jnp.asarray(x0, jnp.float64)),
                                  run_key)
        st = EnvState(carry, jnp.asarray(0, jnp.int32), plant, jnp.asarray(run_key, jnp.uint32),
                      jnp.asarray(0.0, jnp.float64), jnp.asarray(draw, jnp.int32))
        return self.observe(st), st

    def reset_env(self, key: Array, params: EnvParams) -> tuple[Array, EnvState]:
        """A new episode: a draw at random, the start perturbed (uniform half-widths of
        :meth:`EnvOptions.perturbation`), a fresh raw key."""
        self._check_x64()
        kd, kx, kk = jax.random.split(key, 3)
        draw = jax.random.randint(kd, (), 0, self.n_draws)
        p, a, v, r = self._perturb
        half = jnp.zeros(12)
        idx = {n: i for i, n in enumerate(STATE_NAMES)}
        for names, w in ((("x", "y", "z"), p), (("phi", "theta", "psi"), a),
                         (("x_dot", "y_dot", "z_dot"), v), (("phi_dot", "theta_dot", "psi_dot"), r)):
            for n in names:
                half = half.at[idx[n]].set(w)
        x0 = params.x0 + half * jax.random.uniform(kx, (12,), jnp.float64, -1.0, 1.0)
        run_key = jax.random.bits(kk, (2,), jnp.uint32)
        return self.start(params, draw, x0, run_key)

    def _cost(self, carry: Carry, plant: Any) -> Array:
        from birotor.tune import integral_cost

        acc = carry.acc
        return integral_cost(self.objective, acc[2] + acc[3] + acc[4], acc[0] + acc[1], carry.unalloc[0],
                             1.0, plant.vehicle, 1.0)[0]

    def step_env(self, key: Array, state: EnvState, action: Array, params: EnvParams
                 ) -> tuple[Array, EnvState, Array, Array, Array, dict[str, Array]]:
        """Hold ``action`` (clipped to ``[-1, 1]``) for ``hold`` control periods: ``(obs, state,
        reward, terminated, truncated, info)``."""
        o = self.options
        a = jnp.clip(jnp.asarray(action, jnp.float64).reshape(N_ACTIONS), -1.0, 1.0)
        c = state.carry
        c = c._replace(cstate=c.cstate._replace(action=a))
        k0 = state.k * o.hold
        c, _ = self.flight.segment(self.controller, state.plant, c, state.key, k0, o.hold)
        cost = self._cost(c, state.plant)
        k = state.k + 1
        st = EnvState(c, k, state.plant, state.key, cost, state.draw)
        env_reason = self._envelope(st)
        ended = c.status > Status.SATURATED
        terminated = ended | ((env_reason > 0) if o.envelope else False)
        truncated = ~terminated & (k >= self.n_steps)
        scale = self.step_dt * self.objective.error * o.error_bound**2 if self.objective.error > 0 else \
            self.step_dt * max(self.objective.effort, 1e-12)
        reward = -(cost - state.cost) / scale
        reward = reward - jnp.where(terminated, o.penalty * (self.n_steps - k), 0.0)
        info = {"status": c.status, "envelope": env_reason, "end_time": c.end_k * self.cfg.dt,
                "draw": state.draw}
        return self.observe(st), st, reward.astype(jnp.float32), terminated, truncated, info

    def reset(self, key: Array, params: EnvParams | None = None) -> tuple[Array, EnvState]:
        return self.reset_env(key, self.default_params if params is None else params)

    def step(self, key: Array, state: EnvState, action: Array, params: EnvParams | None = None
             ) -> tuple[Array, EnvState, Array, Array, dict[str, Array]]:
        """:meth:`step_env`, then a new episode where this one ended (gymnax's convention):
        ``(obs, state, reward, done, info)`` with ``done = terminated | truncated``; ``info`` adds
        ``terminated``, ``truncated`` and ``final_obs``."""
        params = self.default_params if params is None else params
        k_step, k_reset = jax.random.split(key)
        obs, st, reward, term, trunc, info = self.step_env(k_step, state, action, params)
        done = term | trunc
        obs_re, st_re = self.reset_env(k_reset, params)
        pick = lambda x, y: jnp.where(done, x, y)
        st_out = jax.tree_util.tree_map(pick, st_re, st)
        obs_out = pick(obs_re, obs)
        return obs_out, st_out, reward, done, {**info, "terminated": term, "truncated": trunc,
                                                "final_obs": obs}

    # -- what the policy sees ------------------------------------------------------------------
    def controller_view(self, st: EnvState) -> State:
        """The measurement of the step about to be flown: each component's ``observe`` on the
        plant's state, as the loop's own step does (its new component states are not kept)."""
        f, c = self.flight, st.carry
        y = st.plant.observe(c.plant_state)
        words = tuple(w for w, _ in f._streams(st.key))
        k = st.k * self.options.hold
        for comp, cs, w in zip(f.comps, c.comps, words, strict=True):
            y, _ = comp.observe(cs, y, k, self.cfg.dt, w)
        return y

    def _envelope(self, st: EnvState) -> Array:
        """Index into :data:`ENVELOPE_REASONS` (0: inside) from the true state."""
        o = self.options
        s = st.plant.observe(st.carry.plant_state)
        t = jnp.minimum(st.k * o.hold, self.cfg.n_steps) * self.cfg.dt
        ref = self.spec.trajectory.sample(t)
        e = jnp.sqrt((s.x - ref.p[0]) ** 2 + (s.y - ref.p[1]) ** 2 + (s.z - ref.p[2]) ** 2)
        ev = jnp.sqrt((s.x_dot - ref.v[0]) ** 2 + (s.y_dot - ref.v[1]) ** 2 + (s.z_dot - ref.v[2]) ** 2)
        from birotor.attitude import body_rates

        w = body_rates(s.phi, s.theta, jnp.stack([s.phi_dot, s.theta_dot, s.psi_dot]))
        bad_rate = ~(jnp.max(jnp.abs(w)) <= o.max_rate)
        out = jnp.where(bad_rate, 3, 0)
        out = jnp.where(~(ev <= o.max_speed_error), 2, out)
        out = jnp.where(~(e <= o.error_bound), 1, out)
        return out.astype(jnp.int32)

    def observe(self, st: EnvState) -> Array:
        """The observation of :data:`OBS_NAMES` (module docstring), float32, clipped to its bounds."""
        from birotor.allocation import actuators_from_inputs
        from birotor.attitude import body_rates

        o = self.options
        y = self.controller_view(st)
        t = jnp.minimum(st.k * o.hold, self.cfg.n_steps) * self.cfg.dt
        ref = self.spec.trajectory.sample(t)
        R = rotation_matrix(y.phi, y.theta, y.psi)
        Rt = lambda v: [R[0][i] * v[0] + R[1][i] * v[1] + R[2][i] * v[2] for i in range(3)]
        e_b = Rt((y.x - ref.p[0], y.y - ref.p[1], y.z - ref.p[2]))
        ev_b = Rt((y.x_dot - ref.v[0], y.y_dot - ref.v[1], y.z_dot - ref.v[2]))
        g = self.spec.vehicle.g
        a_b = Rt(ref.a)
        w = body_rates(y.phi, y.theta, jnp.stack([y.phi_dot, y.theta_dot, y.psi_dot]))
        cs = st.carry.cstate
        cmd = actuators_from_inputs(cs.inputs, self.controller.vehicle)
        act = st.plant.actual(st.carry.plant_state, cmd)
        wh = hover_speed(self.controller.vehicle)
        epsi = y.psi - ref.psi
        feats = [
            *(x / o.error_bound for x in e_b), *(x / o.max_speed_error for x in ev_b),
            R[0][0], R[1][0], R[2][0], R[0][2], R[1][2], R[2][2], jnp.sin(epsi), jnp.cos(epsi),
            *(w[i] / o.max_rate for i in range(3)),
            (act.omega1 / wh - 1.0) / o.omega_range, (act.omega2 / wh - 1.0) / o.omega_range,
            act.tilt1 / o.tilt_range, act.tilt2 / o.tilt_range,
            *(cs.action[i] for i in range(N_ACTIONS)),
            *(x / g for x in a_b),
            1.0 - st.k / self.n_steps,
        ]
        obs = jnp.stack([jnp.asarray(f, jnp.float64) for f in feats])
        obs = jnp.where(jnp.isfinite(obs), obs, 0.0)
        b = jnp.asarray(self.obs_bounds(), jnp.float64)
        lo = (-b).at[-1].set(0.0)
        return jnp.clip(obs, lo, b).astype(jnp.float32)

    def __hash__(self) -> int:
        return id(self)

    def __eq__(self, other: object) -> bool:
        return self is other


def load_options(options: dict[str, Any] | None, source: str = "environment") -> EnvOptions:
    """:class:`EnvOptions` from a mapping (unknown keys and bad values refused in one line)."""
    if options is None:
        return EnvOptions()
    if not isinstance(options, dict):
        raise ConfigError(f"{source}: options must be a mapping of name = value, got {shorten(options)}")
    return build(EnvOptions, options, source)


__all__ = ["ENVELOPE_REASONS", "N_OBS", "OBS_NAMES", "TASKS", "Box", "EnvOptions", "EnvParams",
           "EnvState", "FunctionalEnv", "load_options"]
