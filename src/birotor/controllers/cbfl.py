"""CBFL: combined backstepping and feedback linearization, section 4 of the paper.

Outer loop (feedback linearization, eq. 57, 62-64): desired accelerations of ``x, y, z`` give
the virtual inputs ``u_x, u_y, u_z``; eq. (51)-(55) turn them into commanded roll and pitch and
the thrust ``u2``.  Inner loop (backstepping, eq. 65-88): ``phi, theta, psi`` track
``(phi_c, theta_c, psi_r)`` through ``u4`` (roll torque), ``u1`` (pitch, via the lever ``zc``,
eq. 85) and ``u3`` (yaw torque).

Decisions on what the paper leaves open (see ``docs/controllers.md``):

(a) **The algebraic loop.** ``u_x, u_y, u_z`` (eq. 62-64) contain ``u1``, which eq. (85)
    computes from ``u2``, which eq. (55) computes from ``u_x, u_y, u_z``.  With ``loop="exact"``
    (default) the scalar equation ``u1 = Phi(u1)`` is solved by Newton's method (derivative by
    forward-mode autodiff), warm-started from the previous step's ``u1``; the residual is logged
    as ``loop_residual``.  ``loop="previous"`` uses the previous step's ``u1`` once instead.
(b) **Derivatives of the commanded angles** needed by eq. (67): ``cmd_derivatives="neglect"``
    (default: zero, as eq. 83-88 print them) or ``"filter"``, a critically damped second-order
    command filter of bandwidth ``filter_bandwidth`` (rad/s) whose states give the rate and
    acceleration of the command.
(c) **Sign in eq. (52)/(54):** ``u_x sin(psi) - u_y cos(psi)``, derived from eq. (48)-(50)
    (:func:`~birotor.controllers.laws.attitude_commands`).
(d) **Rotor momentum** ``sigma_x, sigma_z`` in the drift terms (eq. 83, 85, 87) depends on the
    rotor speeds being computed; the previous step's actuator values are used.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from birotor.allocation import rotor_momentum_from_inputs
from birotor.config import ConfigError
from birotor.controllers.base import AbstractController, register
from birotor.controllers.laws import (
    attitude_commands,
    backstep,
    check_hurwitz,
    check_positive,
    fl_acceleration,
)
from birotor.conventions import Inputs, State
from birotor.dynamics import coefficients, rotational_drift, torques_from_torque_inputs
from birotor.references import RefSample
from birotor.vehicle import Vehicle

F3 = tuple[float, float, float]


@dataclasses.dataclass(frozen=True)
class CBFLGains:
    """Gains of Table 3 (defaults) and the options of decisions (a), (b).

    ``kp, kd, ki`` are per axis ``(x, y, z)`` (eq. 57, 62-64); ``c`` is ``(c7, ..., c12)`` of
    eq. (84), (86), (88).  Table 3 prints six integral gains for three axes (errata E9).
    """

    kp: F3 = (2.0, 2.0, 2.0)
    kd: F3 = (2.0, 2.0, 3.0)
    ki: F3 = (0.0, 0.0, 0.0)
    c: tuple[float, float, float, float, float, float] = (5.0, 6.0, 5.0, 6.0, 5.0, 6.0)
    loop: str = "exact"
    loop_iterations: int = 3
    cmd_derivatives: str = "neglect"
    filter_bandwidth: float = 40.0

    def validate(self, source: str) -> None:
        check_hurwitz(source, self.kp, self.kd, self.ki)
        check_positive(source, self.c, "c")
        check_options(self, source)


def check_options(g: Any, source: str) -> None:
    """Validate the shared options ``loop``, ``loop_iterations``, ``cmd_derivatives``."""
    if g.loop not in ("exact", "previous"):
        raise ConfigError(f"{source}: 'loop' must be 'exact' or 'previous', got {g.loop!r}")
    if not 1 <= g.loop_iterations <= 20:
        raise ConfigError(f"{source}: 'loop_iterations' must be in 1..20, got {g.loop_iterations!r}")
    if g.cmd_derivatives not in ("neglect", "filter"):
        raise ConfigError(
            f"{source}: 'cmd_derivatives' must be 'neglect' or 'filter', got {g.cmd_derivatives!r}"
        )
    if not g.filter_bandwidth > 0:
        raise ConfigError(f"{source}: 'filter_bandwidth' must be positive, got {g.filter_bandwidth!r}")


class CommandFilter(NamedTuple):
    """States of the second-order command filters for roll and pitch (decision b)."""

    phi: Array
    phi_d: Array
    theta: Array
    theta_d: Array
    phi_cmd: Array  # last roll command
    theta_cmd: Array  # last pitch command


class CBFLState(NamedTuple):
    """Controller state: position-error integrals, last ``u1``, last rotor momentum, filters.

    ``filt`` is ``None`` unless ``cmd_derivatives="filter"``.
    """

    e_int: tuple[Array, Array, Array]
    u1: Array
    sigma: tuple[Array, Array]
    filt: CommandFilter | None


def hover_inputs(v: Vehicle) -> Inputs:
    """Virtual inputs at hover: ``zc u1 = xc u2`` and ``|(u1, u2)| = m g``."""
    th = v.hover_pitch
    u2 = v.m * v.g * jnp.cos(th)
    return Inputs(u2 * v.xc / v.zc, u2, 0.0 * u2, 0.0 * u2)


def filter_update(x: Array, xd: Array, cmd: Array, wf: float, dt: float) -> tuple[Array, Array, Array]:
    """One semi-implicit Euler step of ``x'' = wf^2 (cmd - x) - 2 wf x'``; returns x, x', x''."""
    xdd = wf * wf * (cmd - x) - 2.0 * wf * xd
    xd_new = xd + dt * xdd
    return x + dt * xd_new, xd_new, xdd


class AttitudeLoop(NamedTuple):
    """Output of the inner loop for given commands: inputs and Lyapunov functions."""

    u1: Array
    u3: Array
    u4: Array
    V_phi: Array
    V_theta: Array
    V_psi: Array


def attitude_loop(
    s: State, u2: Array, cmd: tuple[Array, Array, Array], cmd_d: tuple[Array, Array, Array],
    cmd_dd: tuple[Array, Array, Array], c: tuple[float, ...], sigma: tuple[Array, Array],
    v: Vehicle,
) -> AttitudeLoop:
    """Backstepping inner loop, eq. (83)-(88): ``(u1, u3, u4)`` so that the attitude tracks ``cmd``.

    Roll and yaw: ``u5 = phi_c'' + Delta_phi - f_phi`` (eq. 83, 84), ``u6 = psi_r'' + Delta_psi -
    f_psi`` (eq. 87, 88), then ``(u3, u4)`` from eq. (46).  Pitch: ``u1 = (xc u2 + Iy (theta_c'' +
    Delta_theta - f_theta)) / zc`` (eq. 85, 86).  ``f_*`` are rows 8, 10, 12 of ``F(X)``.
    """
    co = coefficients(v)
    dr = rotational_drift(s, sigma[0], sigma[1], co, v)
    bp = backstep(s.phi, s.phi_dot, cmd[0], cmd_d[0], cmd_dd[0], c[0], c[1])
    bt = backstep(s.theta, s.theta_dot, cmd[1], cmd_d[1], cmd_dd[1], c[2], c[3])
    bs = backstep(s.psi, s.psi_dot, cmd[2], cmd_d[2], cmd_dd[2], c[4], c[5])
    u5 = bp.acc - dr.f_phi  # eq. (83)
    u6 = bs.acc - dr.f_psi  # eq. (87)
    u1 = (v.xc * u2 + (bt.acc - dr.f_theta) / co.a10) / v.zc  # eq. (85)
    u3, u4 = torques_from_torque_inputs(u5, u6, v)  # eq. (46) inverted
    return AttitudeLoop(u1, u3, u4, bp.V, bt.V, bs.V)


def position_force(
    s: State, ref: RefSample, e_int: tuple[Array, Array, Array], kp: F3, kd: F3, ki: F3, v: Vehicle
) -> tuple[Array, Array, Array]:
    """Force the outer loop asks for: ``m a* + gamma v`` (+ ``m g`` on z), eq. (57), (62)-(64).

    The virtual inputs are then ``u_x = F_x - cos(theta) cos(psi) u1``, ``u_y = F_y - cos(theta)
    sin(psi) u1``, ``u_z = F_z + sin(theta) u1``; the friction compensation ``gamma v`` is part of
    ``-F(X)`` in eq. (57) (zero with the paper's friction-free vehicle).
    """
    pos = (s.x, s.y, s.z)
    vel = (s.x_dot, s.y_dot, s.z_dot)
    gam = (v.gamma_x, v.gamma_y, v.gamma_z)
    F = []
    for i in range(3):
        e = ref.p[i] - pos[i]
        ed = ref.v[i] - vel[i]
        a = fl_acceleration(e, ed, e_int[i], ref.a[i], kp[i], kd[i], ki[i])
        F.append(v.m * a + gam[i] * vel[i])
    return F[0], F[1], F[2] + v.m * v.g


@register("cbfl")
class CBFL(AbstractController):
    """Combined backstepping / feedback-linearization tracking controller (section 4)."""

    gains_class = CBFLGains
    extra_info = ("loop_residual",)

    def check(self, vehicle: Vehicle) -> None:
        if vehicle.zc == 0:
            raise ConfigError("cbfl: vehicle 'zc' must be non-zero (eq. 85 divides by zc)")

    def init(self, state: State, ref: RefSample) -> CBFLState:
        v = self.vehicle
        hov = hover_inputs(v)
        z = jnp.zeros_like(state.x)
        filt = (CommandFilter(state.phi, z, state.theta, z, state.phi, state.theta)
                if self.gains.cmd_derivatives == "filter" else None)
        sigma = rotor_momentum_from_inputs(Inputs(*(z + u for u in hov)), v)
        return CBFLState(e_int=(z, z, z), u1=z + hov.u1, sigma=sigma, filt=filt)

    def step(
        self, t: Array, s: State, ref: RefSample, cs: CBFLState
    ) -> tuple[Inputs, CBFLState, dict[str, Array]]:
        g, v, dt = self.gains, self.vehicle, self.dt
        Fx, Fy, Fz = position_force(s, ref, cs.e_int, g.kp, g.kd, g.ki, v)
        ct, st = jnp.cos(s.theta), jnp.sin(s.theta)
        cp, sp = jnp.cos(s.psi), jnp.sin(s.psi)
        sigma = cs.sigma  # decision (d): rotor momentum of the previous step
        if g.cmd_derivatives == "filter":
            wf, f = g.filter_bandwidth, cs.filt
            phi_d, theta_d = f.phi_d, f.theta_d
            phi_dd = wf * wf * (f.phi_cmd - f.phi) - 2.0 * wf * f.phi_d
            theta_dd = wf * wf * (f.theta_cmd - f.theta) - 2.0 * wf * f.theta_d
        else:
            phi_d = theta_d = phi_dd = theta_dd = jnp.zeros_like(s.x)

        def realise(u1: Array) -> tuple[Array, Any]:
            # eq. (62)-(64) with the actual attitude, then eq. (51)-(55), then eq. (83)-(88)
            ux = Fx - ct * cp * u1
            uy = Fy - ct * sp * u1
            uz = Fz + st * u1
            ac = attitude_commands(ux, uy, uz, s.psi)
            il = attitude_loop(
                s, ac.u2, (ac.phi, ac.theta, ref.psi), (phi_d, theta_d, ref.psi_d),
                (phi_dd, theta_dd, ref.psi_dd), g.c, sigma, v,
            )
            return il.u1, (ac, il)

        u1 = cs.u1
        if g.loop == "exact":
            for _ in range(g.loop_iterations):  # Newton on u1 - Phi(u1) = 0
                phi_u1, dphi, _ = jax.jvp(realise, (u1,), (jnp.ones_like(u1),), has_aux=True)
                u1 = u1 - (phi_u1 - u1) / (dphi - 1.0)
        new_u1, (ac, il) = realise(u1)
        residual = jnp.abs(new_u1 - u1)
        u1 = new_u1
        inputs = Inputs(u1, ac.u2, il.u3, il.u4)
        # controller-state updates
        e_int = tuple(cs.e_int[i] + dt * (ref.p[i] - p) for i, p in enumerate((s.x, s.y, s.z)))
        if g.cmd_derivatives == "filter":
            wf = g.filter_bandwidth
            fp, fpd, _ = filter_update(cs.filt.phi, cs.filt.phi_d, ac.phi, wf, dt)
            ft, ftd, _ = filter_update(cs.filt.theta, cs.filt.theta_d, ac.theta, wf, dt)
            filt = CommandFilter(fp, fpd, ft, ftd, ac.phi, ac.theta)
        else:
            filt = cs.filt
        sigma_new = rotor_momentum_from_inputs(inputs, v)
        info = {
            "phi_cmd": ac.phi, "theta_cmd": ac.theta, "V_phi": il.V_phi, "V_theta": il.V_theta,
            "V_psi": il.V_psi, "singular": ac.singular, "loop_residual": residual,
        }
        return inputs, CBFLState(e_int, u1, sigma_new, filt), info  # type: ignore[arg-type]

