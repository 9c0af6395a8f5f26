"""The policy controller: a controller whose action is set from outside, between steps.

A learning environment (:mod:`birotor.envs`) holds an action for a number of control periods
and flies them through the simulator's own loop (:class:`birotor.sim.loop.Flight`), so a learned
policy meets exactly the plants, actuators, wind, sensors, statuses and Table 4 integrals of
every other controller.  :class:`PolicyController` is the piece that makes this possible: it is
a controller (:class:`~birotor.controllers.base.AbstractController`) whose state holds the
current action, and whose step turns that action into the virtual inputs ``(u1, u2, u3, u4)``
of eq. (22) in one of three ways (``action``):

``"actuators"``
    normalised actuator commands ``a = (a1, a2, a3, a4)`` in ``[-1, 1]``: rotor speeds
    ``omega_i = omega_h (1 + omega_range a_i)`` around the hover speed
    ``omega_h = sqrt(m g / (2 b))`` (eq. 11 at hover) and tilts ``tilt_i = tilt_range a_{i+2}``;
    the inputs are eq. (22) of those actuators (:func:`birotor.dynamics.actuator_wrench`), which
    the loop's allocation (eq. 32-35, its exact inverse) turns back into the same actuators, to
    round-off, within the plant's limits.
``"virtual"``
    normalised virtual inputs: ``u1 = virtual_range m g a1``, ``u2 = m g (1 + virtual_range a2)``,
    ``u3 = virtual_range m g l a3``, ``u4 = virtual_range m g l a4``.
``"residual"``
    a shipped controller (``base``) flies, and the action adds ``residual_range`` times the
    virtual-input scales above: ``u = u_base + residual_range (m g a1, m g a2, m g l a3, m g l a4)``.
    A zero action flies the base controller exactly.

``m, g, b, l`` are those of the controller's (nominal) vehicle.  The scales are
:class:`ActionScales`, the options of :class:`birotor.envs.EnvOptions`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, ClassVar, NamedTuple

import jax.numpy as jnp
from jax import Array

from birotor.config import ConfigError, Validated, param
from birotor.controllers.base import AbstractController
from birotor.conventions import Actuators, Inputs, State
from birotor.dynamics import actuator_wrench
from birotor.references import RefSample
from birotor.vehicle import Vehicle

#: The ways an action drives the vehicle (module docstring).
ACTIONS: tuple[str, ...] = ("actuators", "virtual", "residual")
#: Size of an action.
N_ACTIONS = 4


@dataclasses.dataclass(frozen=True)
class ActionScales(Validated):
    """How a normalised action in ``[-1, 1]^4`` maps onto the vehicle (module docstring)."""

    action: str = param("residual", choices=ACTIONS)
    omega_range: float = param(0.5, gt=0, lt=1, why="a fraction of the hover rotor speed; 1 or "
                               "more would command a stopped or reversed rotor")
    tilt_range: float = param(0.5, gt=0, lt=1.5707963267948966,
                              why="rad; a tilt of pi/2 or more turns the thrust sideways or down")
    virtual_range: float = param(0.5, gt=0, le=1, why="a fraction of m g (m g l for the torques); "
                                 "more than 1 would command a negative thrust u2")
    residual_range: float = param(0.1, gt=0, le=1, why="a fraction of m g (m g l for the torques) "
                                  "added to the base controller's inputs")


class PolicyState(NamedTuple):
    """The policy controller's state: the action it holds, the inputs it gave last (for the
    actuator observation) and the base controller's state (``None`` without one)."""

    action: Array  # (4,) in [-1, 1]
    inputs: Inputs  # the virtual inputs of the last step
    base: Any


def hover_speed(v: Vehicle) -> Array:
    """The rotor speed at which two vertical rotors carry the weight: ``sqrt(m g / (2 b))``
    (eq. 11 and eq. 13 at hover)."""
    return jnp.sqrt(v.m * v.g / (2.0 * v.b))


def actuators_of_action(a: Array, v: Vehicle, scales: ActionScales) -> Actuators:
    """The actuators of a normalised action (``action = "actuators"``)."""
    wh = hover_speed(v)
    return Actuators(wh * (1.0 + scales.omega_range * a[..., 0]), wh * (1.0 + scales.omega_range * a[..., 1]),
                     scales.tilt_range * a[..., 2], scales.tilt_range * a[..., 3])


def input_scales(v: Vehicle) -> tuple[Array, Array, Array, Array]:
    """The scales of the virtual inputs: ``(m g, m g, m g l, m g l)``."""
    mg = v.m * v.g
    return mg, mg, mg * v.l, mg * v.l


class PolicyController(AbstractController):
    """A controller flying the action held in its state (module docstring).  ``base`` is the
    shipped controller of ``action = "residual"`` (its vehicle and period must be this one's),
    and must be ``None`` otherwise."""

    name: ClassVar[str] = "policy"
    gains_class: ClassVar[type] = ActionScales

    def __init__(self, vehicle: Vehicle, gains: ActionScales, dt: float, source: str | None = None,
                 base: AbstractController | None = None) -> None:
        if not isinstance(gains, ActionScales):
            raise ConfigError(f"{source or 'policy'}: the gains must be ActionScales, "
                              f"got {type(gains).__name__}")
        if (gains.action == "residual") != (base is not None):
            raise ConfigError(f"{source or 'policy'}: action = {gains.action!r} "
                              + ("needs a base controller" if base is None else "takes no base controller"))
        if base is not None and (base.vehicle != vehicle or base.dt != dt):
            raise ConfigError(f"{source or 'policy'}: the base controller flies another vehicle or period")
        self.base = base
        self.extra_info = () if base is None else tuple(base.extra_info)
        super().__init__(vehicle, gains, dt, source)

    def init(self, state: State, ref: RefSample) -> PolicyState:
        z = jnp.zeros_like(state.x)
        u0 = Inputs(z, z + self.vehicle.m * self.vehicle.g, z, z)
        return PolicyState(jnp.zeros(jnp.shape(z) + (N_ACTIONS,), z.dtype), u0,
                           None if self.base is None else self.base.init(state, ref))

    def _inputs(self, a: Array, base_u: Inputs | None) -> Inputs:
        v, sc = self.vehicle, self.gains
        if sc.action == "actuators":
            return actuator_wrench(actuators_of_action(a, v, sc), v).inputs
        s1, s2, s3, s4 = input_scales(v)
        if sc.action == "virtual":
            r = sc.virtual_range
            return Inputs(r * s1 * a[..., 0], s2 * (1.0 + r * a[..., 1]), r * s3 * a[..., 2],
                          r * s4 * a[..., 3])
        r = sc.residual_range
        assert base_u is not None
        return Inputs(base_u.u1 + r * s1 * a[..., 0], base_u.u2 + r * s2 * a[..., 1],
                      base_u.u3 + r * s3 * a[..., 2], base_u.u4 + r * s4 * a[..., 3])

    def _info(self, state: State) -> dict[str, Array]:
        z = jnp.zeros_like(state.x)
        f = jnp.zeros(jnp.shape(z), bool)
        return {"phi_cmd": z, "theta_cmd": z, "V_phi": z, "V_theta": z, "V_psi": z,
                "singular": f, "cmd_limited": f}

    def step(self, t: Array, state: State, ref: RefSample, cstate: PolicyState
             ) -> tuple[Inputs, PolicyState, dict[str, Array]]:
        return self.step_active(t, state, ref, cstate, None)

    def step_active(self, t: Array, state: State, ref: RefSample, cstate: PolicyState, active: Any
                    ) -> tuple[Inputs, PolicyState, dict[str, Array]]:
        if self.base is None:
            u = self._inputs(cstate.action, None)
            return u, PolicyState(cstate.action, u, None), self._info(state)
        if active is None:
            ub, bs, info = self.base.step(t, state, ref, cstate.base)
        else:
            ub, bs, info = self.base.step_active(t, state, ref, cstate.base, active)
        u = self._inputs(cstate.action, ub)
        return u, PolicyState(cstate.action, u, bs), info

    def singular_reason(self, info: Mapping[str, Any]) -> str:
        return super().singular_reason(info) if self.base is None else self.base.singular_reason(info)

    def loop_reason(self, info: Mapping[str, Any]) -> str:
        return super().loop_reason(info) if self.base is None else self.base.loop_reason(info)


__all__ = ["ACTIONS", "N_ACTIONS", "ActionScales", "PolicyController", "PolicyState",
           "actuators_of_action", "hover_speed", "input_scales"]
