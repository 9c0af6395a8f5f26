"""Actuator dynamics: rotor motors and tilt servos that do not follow their commands at once.

The paper's actuators are ideal: the rotor speeds and tilts are what the allocation asks for
(eq. 32-35).  An :class:`ActuatorModel` (the ``[actuators]`` table of a run config; ideal by
default, and then nothing changes) puts dynamics between the command ``c`` (held over the
control period, already clipped to the vehicle's ``omega_min``, ``omega_max`` and ``tilt_max``)
and the plant:

* **motor**, first order: ``omega' = (c - omega) / motor_tau`` (``motor_tau = 0``: ideal);
* **servo**, one of
  - ``ideal``: ``tilt = c``;
  - ``first``: ``tilt' = (c - tilt) / servo_tau``;
  - ``second``: ``v' = wn^2 (c - tilt) - 2 zeta wn v``, ``tilt' = v``;
* a **tilt rate limit** ``|tilt'| <= tilt_rate_max`` on every servo (an ideal servo with a rate
  limit slews at ``tilt_rate_max`` toward its command); for the second-order servo the velocity
  ``v`` is a limited integrator (it stops at ``+-tilt_rate_max``: no wind-up);
* the tilts stay within the vehicle's ``+-tilt_max`` (mechanical stops; a second-order servo can
  overshoot its command).

The actuator state ``(omega1, omega2, tilt1, tilt2, v1, v2)`` lives in the plant's state
(:class:`ActuatedPlant` wraps any plant).  Over each substep ``h = dt / substeps`` it advances
with the command held, and the plant's own step sees the actuators held at their **mean over
the substep**: a splitting that is exact for the first-order actuators (fourth order for the
second-order servo) and second order in ``h`` for the coupling (more substeps, a closer
coupling).  The first-order responses are advanced in closed
form (exponentials; with the rate limit, a ramp then an exponential); the second-order servo by
two RK4 half-steps, the mean by Simpson's rule.  A clipped command stays inside the vehicle's
ranges, and so do the responses: a first-order lag moves between its start and its command,
and the rate never exceeds ``tilt_rate_max`` (``tests/test_actuators.py``).

The actuators start at the first command (the first period is ideal), so a run starts from the
controller's first demand rather than from an arbitrary spin-up.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from birotor.config import ConfigError, Validated, param
from birotor.conventions import Actuators, State
from birotor.plants.base import AbstractPlant, External
from birotor.vehicle import Vehicle

SERVOS = ("ideal", "first", "second")


@dataclasses.dataclass(frozen=True)
class ActuatorModel(Validated):
    """Motor and servo dynamics: the structure (static) and the nominal numbers (which a study
    can draw per run: :class:`ActuatorParams`).

    Attributes
    ----------
    motor_tau : time constant of the rotor speed's first-order response (s); 0: ideal.
    servo : ``"ideal"``, ``"first"`` or ``"second"`` (order of the tilt servo).
    servo_tau : time constant of a first-order servo (s).
    servo_wn, servo_zeta : natural frequency (rad/s) and damping ratio of a second-order servo.
    tilt_rate_max : largest tilt rate (rad/s); ``inf``: no limit.
    """

    motor_tau: float = param(0.0, ge=0, le=10, why="a motor time constant is >= 0 s (0: ideal); "
                             "10 s is beyond any rotor")
    servo: str = param("ideal", choices=SERVOS)
    servo_tau: float = param(0.0, ge=0, le=10, why="a servo time constant is >= 0 s; 10 s is "
                             "beyond any servo")
    servo_wn: float = param(50.0, gt=0, le=1e4, why="a natural frequency is positive; 1e4 rad/s "
                            "is beyond any servo")
    servo_zeta: float = param(0.7, gt=0, le=10, why="a damping ratio is positive")
    tilt_rate_max: float = param(math.inf, gt=0, le=1e4, allow_inf=True,
                                 why="a rate limit is positive (inf: none)")

    def validate(self, source: str) -> None:
        if self.servo == "first" and not self.servo_tau > 0:
            raise ConfigError(f"{source}: servo = \"first\" needs 'servo_tau' > 0 (s), got "
                              f"{self.servo_tau!r}")

    @property
    def ideal(self) -> bool:
        """Whether the actuators follow their commands at once (then no wrapper is used)."""
        return self.motor_tau == 0 and self.servo == "ideal" and math.isinf(self.tilt_rate_max)


IDEAL = ActuatorModel()

#: The numbers of an :class:`ActuatorModel` (the rest, ``servo``, is its structure).
PARAM_NAMES: tuple[str, ...] = ("motor_tau", "servo_tau", "servo_wn", "servo_zeta", "tilt_rate_max")


class ActuatorParams(NamedTuple):
    """The numbers of an actuator model as data (arrays: one value, or one per run of a batch),
    so that a Monte-Carlo study can draw them per run; the structure (which servo, whether the
    motor lags, whether the rate is limited) stays that of the static :class:`ActuatorModel`."""

    motor_tau: Any
    servo_tau: Any
    servo_wn: Any
    servo_zeta: Any
    tilt_rate_max: Any


def params_of(m: ActuatorModel, shape: tuple[int, ...] = ()) -> ActuatorParams:
    """The numbers of ``m`` as float64 arrays of ``shape``."""
    return ActuatorParams(*(np.full(shape, float(getattr(m, k))) for k in PARAM_NAMES))


class ActuatorState(NamedTuple):
    """Rotor speeds (rad/s), tilts (rad) and the second-order servo's velocity states (rad/s),
    each a pair ``(rotor 1, rotor 2)`` of arrays of the batch's shape; NaN before the first step
    (the actuators then start at the first command).  Pairs, not ``(..., 2)`` arrays: XLA fuses
    what feeds a ``stack`` into it, and does not vectorise a fused concatenation."""

    omega: tuple[Array, Array]
    tilt: tuple[Array, Array]
    rate: tuple[Array, Array]

    @classmethod
    def from_arrays(cls, omega: Any, tilt: Any, rate: Any) -> ActuatorState:
        """From ``(..., 2)`` arrays (rotor 1 and rotor 2 on the last axis)."""
        pair = lambda x: (jnp.asarray(x)[..., 0], jnp.asarray(x)[..., 1])
        return cls(pair(omega), pair(tilt), pair(rate))

    def arrays(self) -> tuple[Array, Array, Array]:
        """``(omega, tilt, rate)`` as ``(..., 2)`` arrays."""
        o, t, r = (jnp.stack(p, -1) for p in self)
        return o, t, r


def _first_order(x: Array, c: Array, tau: Any, h: float, ideal: bool) -> tuple[Array, Array]:
    """``x' = (c - x) / tau`` over ``h``, command held: ``(end, mean)`` in closed form
    (``ideal``, static: ``tau = 0``)."""
    if ideal:
        return c, c
    e = jnp.exp(-h / tau)
    frac = tau / h * (1.0 - e)  # mean of exp(-s/tau) over [0, h]
    return c + (x - c) * e, c + (x - c) * frac


def _first_order_limited(x: Array, c: Array, tau: Any, r: Any, h: float, ideal: bool
                         ) -> tuple[Array, Array]:
    """``x' = clip((c - x) / tau, -r, r)`` over ``h`` (``tau >= 0``, ``r`` finite): a ramp at
    rate ``r`` while ``|c - x| > r tau``, then the exponential; ``(end, mean)`` exactly
    (``ideal``, static: ``tau = 0``)."""
    err = c - x
    s = jnp.sign(err)
    d0 = jnp.abs(err)
    t1 = jnp.clip((d0 - r * tau) / r, 0.0, h)  # time on the ramp
    d1 = d0 - r * t1  # distance left after the ramp
    ramp_area = d0 * t1 - 0.5 * r * t1 * t1  # integral of the distance over the ramp
    rest = h - t1
    if ideal:  # no exponential phase: the ramp ends at the command or runs the whole step
        d_end, exp_area = d1, jnp.zeros_like(d1)
    else:
        d_end = d1 * jnp.exp(-rest / tau)
        exp_area = d1 * tau * (1.0 - jnp.exp(-rest / tau))
    return c - s * d_end, c - s * (ramp_area + exp_area) / h


def _servo_rhs(m: ActuatorModel, p: ActuatorParams, tilt: Array, v: Array, c: Array
               ) -> tuple[Array, Array]:
    """The second-order servo: ``tilt' = v``, ``v' = wn^2 (c - tilt) - 2 zeta wn v``, the
    velocity a limited integrator (``v'`` is 0 at ``+-tilt_rate_max`` when it pushes outward)."""
    r, wn, zeta = p.tilt_rate_max, p.servo_wn, p.servo_zeta
    v = jnp.clip(v, -r, r)
    dv = wn ** 2 * (c - tilt) - 2.0 * zeta * wn * v
    if math.isfinite(m.tilt_rate_max):
        dv = jnp.where(((v >= r) & (dv > 0)) | ((v <= -r) & (dv < 0)), 0.0, dv)
    return v, dv


def _rk4_servo(m: ActuatorModel, p: ActuatorParams, tilt: Array, v: Array, c: Array, h: float
               ) -> tuple[Array, Array]:
    k1 = _servo_rhs(m, p, tilt, v, c)
    k2 = _servo_rhs(m, p, tilt + 0.5 * h * k1[0], v + 0.5 * h * k1[1], c)
    k3 = _servo_rhs(m, p, tilt + 0.5 * h * k2[0], v + 0.5 * h * k2[1], c)
    k4 = _servo_rhs(m, p, tilt + h * k3[0], v + h * k3[1], c)
    r = p.tilt_rate_max
    return (tilt + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
            jnp.clip(v + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]), -r, r))


def advance(m: ActuatorModel, a: ActuatorState, cmd: Actuators, h: float, tilt_max: Any = math.inf,
            p: ActuatorParams | None = None) -> tuple[ActuatorState, Actuators]:
    """The actuator state after ``h`` with the command held, and the actuators' mean over the
    substep (what the plant's step is given); the tilts stop at ``+-tilt_max`` (the servo's
    velocity is zeroed there).  ``m`` gives the structure, ``p`` the numbers (default ``m``'s:
    a study may draw them per run)."""
    p = params_of(m) if p is None else p
    p = ActuatorParams(*(jnp.asarray(v) for v in p))
    lim = jnp.asarray(tilt_max)
    out = []
    # rotor by rotor, on arrays of the batch's shape: no (..., 2) arrays and broadcasts in the loop
    for j, (c_o, c_t) in enumerate(((cmd.omega1, cmd.tilt1), (cmd.omega2, cmd.tilt2))):
        w0, t0, v0 = a.omega[j], a.tilt[j], a.rate[j]
        omega, omega_mean = _first_order(w0, c_o, p.motor_tau, h, m.motor_tau == 0)
        rate = v0
        if m.servo == "second":
            t_half, v_half = _rk4_servo(m, p, t0, v0, c_t, 0.5 * h)
            tilt, rate = _rk4_servo(m, p, t_half, v_half, c_t, 0.5 * h)
            tilt_mean = (t0 + 4.0 * t_half + tilt) / 6.0  # Simpson
            # the stops (a first-order response stays between its command and start)
            stopped = (jnp.abs(tilt) >= lim) & (tilt * rate > 0)
            tilt = jnp.clip(tilt, -lim, lim)
            tilt_mean = jnp.clip(tilt_mean, -lim, lim)
            rate = jnp.where(stopped, 0.0, rate)
        else:
            first = m.servo == "first"
            tau = p.servo_tau if first else 0.0
            if math.isinf(m.tilt_rate_max):
                tilt, tilt_mean = _first_order(t0, c_t, tau, h, not first)
            else:
                tilt, tilt_mean = _first_order_limited(t0, c_t, tau, p.tilt_rate_max, h, not first)
        out.append((omega, tilt, rate, omega_mean, tilt_mean))
    (o1, t1, r1, om1, tm1), (o2, t2, r2, om2, tm2) = out
    st = ActuatorState((o1, o2), (t1, t2), (r1, r2))
    return st, Actuators(om1, om2, tm1, tm2)


class ActuatedState(NamedTuple):
    inner: Any  # the wrapped plant's state
    act: ActuatorState


@dataclasses.dataclass(frozen=True)
class ActuatedPlant(AbstractPlant):
    """A plant with actuator dynamics (:class:`ActuatorModel`) between the commands and it.

    ``inner`` is any plant (its vehicle is the data); ``model`` is static (the structure and
    the nominal numbers); ``params`` are the numbers as data, one per run of a batch like the
    vehicle (default: the model's).  It observes, checks and reports faults as ``inner`` does.
    """

    inner: AbstractPlant
    model: ActuatorModel
    params: ActuatorParams | None = None

    @property
    def step_cost(self) -> float:  # type: ignore[override]
        return self.inner.step_cost

    def __post_init__(self) -> None:
        if self.params is None:
            object.__setattr__(self, "params", params_of(self.model, _batch(self.inner.vehicle)))

    @property
    def name(self) -> str:  # type: ignore[override]
        return self.inner.name

    @property
    def vehicle(self) -> Vehicle:  # type: ignore[override]
        return self.inner.vehicle

    @property
    def differentiable(self) -> bool:  # type: ignore[override]
        return self.inner.differentiable

    def init(self, x0: State) -> ActuatedState:
        ps = self.inner.init(x0)
        nan = jnp.full(jnp.shape(x0.x), jnp.nan)
        zero = jnp.zeros_like(nan)
        return ActuatedState(ps, ActuatorState((nan, nan), (nan, nan), (zero, zero)))

    def _step(self, ps: ActuatedState, cmd: Actuators, t: Array, dt: float, substeps: int,
              active: Array | None, ext: External | None) -> ActuatedState:
        a = _started(ps.act, cmd)
        inner = ps.inner
        h = dt / substeps
        for i in range(substeps):
            a, mean = advance(self.model, a, cmd, h, self.inner.vehicle.tilt_max, self.params)
            if active is None:
                inner = self.inner.step(inner, mean, t + i * h, h, 1, ext)
            else:
                inner = self.inner.step_active(inner, mean, t + i * h, h, 1, active, ext)
        return ActuatedState(inner, a)

    def step(self, ps: ActuatedState, act: Actuators, t: Array, dt: float, substeps: int,
             ext: External | None = None) -> ActuatedState:
        return self._step(ps, act, t, dt, substeps, None, ext)

    def step_active(self, ps: ActuatedState, act: Actuators, t: Array, dt: float, substeps: int,
                    active: Array, ext: External | None = None) -> ActuatedState:
        return self._step(ps, act, t, dt, substeps, active, ext)

    def observe(self, ps: ActuatedState) -> State:
        return self.inner.observe(ps.inner)

    def actual(self, ps: ActuatedState, cmd: Actuators) -> Actuators:
        """The motors' speeds and the servos' tilts at the start of the step; at the first
        step (no state yet: the actuators start at the first command) the command."""
        a = _started(ps.act, cmd)
        return Actuators(a.omega[0], a.omega[1], a.tilt[0], a.tilt[1])

    def check(self, dt: float, substeps: int, source: str = "vehicle") -> None:
        self.inner.check(dt, substeps, source)

    def fault(self, ps: ActuatedState) -> Array:
        return self.inner.fault(ps.inner)

    def fault_reason(self, code: int) -> str:
        return self.inner.fault_reason(code)

    def options(self) -> dict[str, Any]:
        return self.inner.options()

    def replace_vehicle(self, vehicle: Vehicle) -> ActuatedPlant:
        """The plant with another vehicle (or a stacked batch); the actuator numbers are the
        model's, one per run."""
        return ActuatedPlant(self.inner.replace_vehicle(vehicle), self.model)

    def replace_params(self, models: list[ActuatorModel]) -> ActuatedPlant:
        """The plant with one actuator model's numbers per run of its (stacked) vehicle; each
        has the structure of :attr:`model` (checked by the caller,
        :meth:`birotor.montecarlo.uncertainty.Uncertainty.actuators`)."""
        shape = _batch(self.inner.vehicle)
        cols = ActuatorParams(*(np.asarray([float(getattr(m, k)) for m in models]) for k in PARAM_NAMES))
        if cols.motor_tau.shape != (shape[0] if shape else 1,):
            raise ValueError(f"replace_params: {len(models)} models for a batch of shape {shape}")
        return ActuatedPlant(self.inner, self.model,
                             cols if shape else ActuatorParams(*(c[0] for c in cols)))


def _started(a: ActuatorState, cmd: Actuators) -> ActuatorState:
    """The actuator state, or before the first step (NaN: no state yet) the command: the
    actuators start at the first command."""
    fresh = jnp.isnan(a.omega[0])
    pick = lambda c, x: jnp.where(fresh, c, x)
    return ActuatorState((pick(cmd.omega1, a.omega[0]), pick(cmd.omega2, a.omega[1])),
                         (pick(cmd.tilt1, a.tilt[0]), pick(cmd.tilt2, a.tilt[1])), a.rate)


def _batch(v: Vehicle) -> tuple[int, ...]:
    return tuple(np.shape(v.m))


jax.tree_util.register_dataclass(ActuatedPlant, data_fields=["inner", "params"], meta_fields=["model"])


def with_actuators(plant: AbstractPlant, model: ActuatorModel) -> AbstractPlant:
    """``plant`` with the actuator dynamics of ``model`` (``plant`` itself when they are ideal)."""
    return plant if model.ideal else ActuatedPlant(plant, model)


def actuator_model(plant: AbstractPlant) -> ActuatorModel:
    """The actuator model of a plant (:data:`IDEAL` unless it is an :class:`ActuatedPlant`)."""
    return plant.model if isinstance(plant, ActuatedPlant) else IDEAL


__all__ = ["IDEAL", "PARAM_NAMES", "SERVOS", "ActuatedPlant", "ActuatedState", "ActuatorModel",
           "ActuatorParams", "ActuatorState", "actuator_model", "advance", "params_of", "with_actuators"]
