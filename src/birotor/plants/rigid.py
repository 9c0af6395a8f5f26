"""An exact rigid body as a plant: unit quaternion, body angular velocity, full Newton-Euler.

Where the paper's model (eq. 29) takes the Euler rates for the body rates (eq. 9), this plant
integrates the attitude exactly:

.. math::

    \\dot p = v,\\quad m \\dot v = R(q) (u_1, 0, u_2)^T - m g e_z - \\Gamma v,\\quad
    \\dot q = \\tfrac12 q \\otimes (0, \\omega),

    I \\dot\\omega = M - \\omega \\times (I \\omega + h) - \\gamma\\, \\omega |\\omega| + M_{tilt},

with the full inertia of eq. (8) (``Ixz`` included), the rotor momentum
``h = J_r (sigma_x, 0, sigma_z)`` of eq. (24)-(25), friction eq. (15) on the inertial velocity
and eq. (26) on the body rates.  ``M_tilt`` (option ``tilt_rate_torque``, off by default as in
the paper) is the reaction to turning a spinning rotor: rotor ``i``'s momentum
``s_i J_r omega_i z_Ti`` (``s_1 = +1``, ``s_2 = -1``, :mod:`birotor.conventions`) changes at
``s_i J_r omega_i tilt_i' (cos tilt_i, 0, -sin tilt_i)`` when the tilt moves, so

.. math:: M_{tilt} = -\\sum_i s_i J_r \\omega_i \\dot{tilt}_i (\\cos tilt_i, 0, -\\sin tilt_i)^T .

**Drag** (not in the paper; :attr:`~birotor.vehicle.Vehicle.rotor_drag`, ``body_drag_*``),
on the air-relative velocity ``v_a = v - w`` (``w`` the air's velocity, :class:`External`):
rotor ``i`` at its hub ``r_i`` with axis ``a_i`` (B) and thrust ``T_i = b omega_i^2`` feels

.. math:: F_i = -k T_i \\left(v_h - (v_h \\cdot a_i) a_i\\right), \\qquad
          v_h = R^T v_a + \\omega \\times r_i ,

in B, with the moment ``r_i x F_i``; the body feels ``f_j = -c_j |u_j| u_j`` with ``u = R^T
v_a``, and the box of those faces (:meth:`~birotor.vehicle.Vehicle.drag_box`, half-sides ``r``)
turns against rotation, ``g_j = -rho r_j (r_k^4 + r_l^4) |omega_j| omega_j / 2``: MuJoCo's
inertia-box fluid model, which the MuJoCo plant uses for it.  Computed only when the vehicle has
drag (:attr:`~birotor.vehicle.Vehicle.has_drag`, a static fact of the plant).

The tilts are held over a control period (zero-order hold), so ``tilt_i'`` is taken as the
change of the commanded tilt over the period divided by ``dt`` (the angular impulse of the jump,
spread over the period).  The rotor-acceleration reaction ``J_r omega_i'`` is left out, as in the
paper and in the MuJoCo plant.  The controller sees the paper's 12 states: Euler angles from the
quaternion and Euler rates from the body rates (:mod:`birotor.attitude`); at ``theta = +-pi/2``
those are not defined and the run ends with a fault, not silently.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from birotor import trig
from birotor.attitude import (
    body_rates,
    euler_from_quat,
    euler_rates,
    gimbal_locked,
    normalize,
    quat_derivative,
    quat_from_euler,
    quat_to_matrix,
    unwrap_yaw,
)
from birotor.conventions import Actuators, State
from birotor.dynamics import Wrench, actuator_wrench, euler_equation
from birotor.integrate import rk4
from birotor.plants.base import AbstractPlant, External, register_plant
from birotor.vehicle import AIR_DENSITY, Vehicle

#: Fault code: the pitch reached +-pi/2, where the paper's Euler angles are singular.
GIMBAL_LOCK = 1


class Body(NamedTuple):
    """Rigid-body state: position and velocity (inertial, m, m/s), unit quaternion ``(w, x, y,
    z)`` body to inertial, body angular velocity ``(p, q, r)`` (rad/s)."""

    pos: Array
    vel: Array
    quat: Array
    omega: Array


class RigidState(NamedTuple):
    """The plant state: the body, the continuous yaw (the quaternion's yaw is only known modulo
    ``2 pi``) and the tilts of the last period (for the tilt-rate torque)."""

    body: Body
    psi: Array
    tilt_prev: Array


def body_from_paper_state(x: State) -> tuple[Body, Array]:
    """The rigid body at the paper state ``x`` (Euler rates turned into body rates)."""
    q = quat_from_euler(x.phi, x.theta, x.psi)
    w = body_rates(x.phi, x.theta, jnp.stack([x.phi_dot, x.theta_dot, x.psi_dot], -1))
    pos = jnp.stack([x.x, x.y, x.z], -1)
    vel = jnp.stack([x.x_dot, x.y_dot, x.z_dot], -1)
    return Body(pos, vel, q, w), x.psi


def paper_state_from_body(b: Body, psi: Array) -> State:
    """The paper's 12 states of a rigid body whose continuous yaw is ``psi`` (NaN rates at
    gimbal lock, see :func:`birotor.attitude.euler_rates`)."""
    phi, theta, _ = euler_from_quat(b.quat)
    rates = euler_rates(phi, theta, b.omega)
    return State(b.pos[..., 0], b.vel[..., 0], b.pos[..., 1], b.vel[..., 1], b.pos[..., 2],
                 b.vel[..., 2], phi, rates[..., 0], theta, rates[..., 1], psi, rates[..., 2])


@register_plant("rigid")
@dataclasses.dataclass(frozen=True)
class RigidPlant(AbstractPlant):
    """Exact rigid-body Newton-Euler plant (quaternion attitude), see the module docstring.

    Parameters
    ----------
    vehicle : the simulated vehicle.
    tilt_rate_torque : include ``M_tilt``, the torque from tilting a spinning rotor (default
        False, as in the paper and the MuJoCo plant).
    """

    vehicle: Vehicle
    tilt_rate_torque: bool = False
    _drag: bool | None = dataclasses.field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self._drag is None:  # a fact of the (concrete) vehicle; True if it cannot be known
            try:
                drag = self.vehicle.has_drag
            except (TypeError, jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
                drag = True
            object.__setattr__(self, "_drag", drag)

    def init(self, x0: State) -> RigidState:
        b, psi = body_from_paper_state(x0)
        return RigidState(b, psi, jnp.full(jnp.shape(x0.x) + (2,), jnp.nan))

    def tilt_torque(self, ps: RigidState, act: Actuators, dt: float) -> Array:
        """``M_tilt`` of the module docstring (zeros without ``tilt_rate_torque``): the reaction to
        turning a spinning rotor, with the tilt rate taken over the period ``dt``."""
        v = self.vehicle
        if not self.tilt_rate_torque:
            return jnp.zeros(3)
        tilt = jnp.stack([act.tilt1, act.tilt2], -1)
        prev = jnp.where(jnp.isnan(ps.tilt_prev), tilt, ps.tilt_prev)
        rate = (tilt - prev) / dt
        h1 = v.Jr * act.omega1 * rate[0]
        h2 = -v.Jr * act.omega2 * rate[1]
        s1, c1 = trig.sincos(act.tilt1)
        s2, c2 = trig.sincos(act.tilt2)
        return -(h1 * jnp.stack([c1, 0.0, -s1]) + h2 * jnp.stack([c2, 0.0, -s2]))

    def drag(self, b: Body, act: Actuators, air: Array | None) -> tuple[Array, Array]:
        """Rotor and body drag at the body ``b`` (module docstring): the force in the world frame
        and the moment in B, on the air-relative velocity (``air`` the air's velocity, world;
        ``None``: still air)."""
        v = self.vehicle
        R = quat_to_matrix(b.quat)
        u = R.T @ (b.vel if air is None else b.vel - air)  # air-relative velocity in B
        w = b.omega
        force, moment = jnp.zeros(3), jnp.zeros(3)
        for sign, omega, tilt in ((1.0, act.omega1, act.tilt1), (-1.0, act.omega2, act.tilt2)):
            hub = jnp.stack([v.xc, sign * v.l, v.zc])
            st, ct = trig.sincos(tilt)
            a = jnp.stack([st, jnp.zeros_like(st), ct])  # the rotor axis in B (eq. 2, 3)
            vh = u + jnp.cross(w, hub)
            f = -v.rotor_drag * (v.b * omega * omega) * (vh - jnp.dot(vh, a) * a)
            force, moment = force + f, moment + jnp.cross(hub, f)
        c = jnp.stack([v.body_drag_x, v.body_drag_y, v.body_drag_z])
        force = force - c * jnp.abs(u) * u
        r = jnp.stack(v.drag_box(jnp))
        r4 = r**4
        k = 0.5 * AIR_DENSITY * r * (jnp.roll(r4, -1) + jnp.roll(r4, -2))
        moment = moment - k * jnp.abs(w) * w
        return R @ force, moment

    def derivative(self, b: Body, w: Wrench, m_extra: Array,
                   ext: External | None = None, act: Actuators | None = None) -> Body:
        """The right-hand side of the module docstring's equations at the body ``b``, for the
        wrench ``w`` (:func:`birotor.dynamics.actuator_wrench`, held), a body torque ``m_extra``
        added to it (``M_tilt`` and an external torque; ``(3,)``) and the world force of ``ext``
        (its torque is expected in ``m_extra``).

        Returns ``(p', v', q', omega')``: velocity, acceleration (eq. 17 with the exact
        rotation), the quaternion rate and Euler's equation (eq. 27) with body rates.  This is
        what :meth:`step` integrates and what :mod:`birotor.trim` and :mod:`birotor.linearize`
        differentiate.  With the actuators ``act`` (held) and a vehicle with drag, the rotor
        and body drag of :meth:`drag` are added, on the air velocity of ``ext``.
        """
        v = self.vehicle
        force_b = jnp.stack([w.u1, jnp.zeros_like(w.u1), w.u2])  # eq. (13): (u1, 0, u2) in B
        gamma = jnp.stack([v.gamma_x, v.gamma_y, v.gamma_z])
        e_z = jnp.array([0.0, 0.0, 1.0])
        f = quat_to_matrix(b.quat) @ force_b - gamma * b.vel  # eq. (15)-(16)
        if ext is not None:
            f = f + ext.force  # wind (gamma w) and external loads
        if self._drag and act is not None:
            f_drag, m_drag = self.drag(b, act, None if ext is None else ext.air)
            f, m_extra = f + f_drag, m_extra + m_drag
        acc = f / v.m - v.g * e_z  # eq. (17)
        p, q, r = b.omega[0], b.omega[1], b.omega[2]
        wd = euler_equation(p, q, r, w.Mx + m_extra[0], w.My + m_extra[1], w.Mz + m_extra[2],
                            w.sigma_x, w.sigma_z, v)  # eq. (27) with body rates
        return Body(b.vel, acc, quat_derivative(b.quat, b.omega), jnp.stack(wd))

    def step(self, ps: RigidState, act: Actuators, t: Array, dt: float, substeps: int,
             ext: External | None = None) -> RigidState:
        w = actuator_wrench(act, self.vehicle)  # eq. (11)-(25), held over the period
        tilt = jnp.stack([act.tilt1, act.tilt2], -1)
        m_tilt = self.tilt_torque(ps, act, dt)
        if ext is not None:
            m_tilt = m_tilt + ext.torque
        body = rk4(lambda b: self.derivative(b, w, m_tilt, ext, act), ps.body, dt / substeps, substeps,
                   project=lambda b: b._replace(quat=normalize(b.quat)))
        _, _, psi_raw = euler_from_quat(body.quat)
        return RigidState(body, unwrap_yaw(psi_raw, ps.psi), tilt)

    def observe(self, ps: RigidState) -> State:
        return paper_state_from_body(ps.body, ps.psi)

    def fault(self, ps: RigidState) -> Array:
        _, theta, _ = euler_from_quat(ps.body.quat)
        return jnp.where(gimbal_locked(theta), GIMBAL_LOCK, 0).astype(jnp.int32)

    def fault_reason(self, code: int) -> str:
        if code == GIMBAL_LOCK:
            return ("pitch reached +-pi/2 (gimbal lock): the paper's Euler angles and rates, which "
                    "the controller needs, are not defined there")
        return super().fault_reason(code)
