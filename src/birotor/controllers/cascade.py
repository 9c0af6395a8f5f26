"""The cascade shared by the paper's three controllers (section 4, Fig. 4).

Every controller of the paper has the same structure; they differ only in the law used on each
double-integrator loop:

1. **Outer loop** (``x, y, z``): a desired acceleration per axis, by feedback linearization
   (eq. 57) or by backstepping (eq. 67 applied to position), gives the force
   ``F = m a* + gamma v (+ m g e_z)`` and the virtual inputs ``u_x, u_y, u_z`` of eq. (62)-(64).
2. **Attitude commands** (eq. 51-55): roll and pitch commands and the thrust ``u2``.
3. **Inner loop** (``phi, theta, psi``): a desired angular acceleration per axis (backstepping,
   eq. 67/84/86/88, or feedback linearization, eq. 57 on attitude), turned into ``u1`` (pitch,
   eq. 85), ``u3`` and ``u4`` (eq. 83, 87 and eq. 46 inverted) by cancelling the drift ``F(X)``.

================  ====================  =====================
controller        outer loop            inner loop
================  ====================  =====================
``cbfl``          feedback lin. (PD)    backstepping
``bs``            backstepping          backstepping
``fl``            feedback lin. (PD)    feedback lin. (PD)
================  ====================  =====================

On a double integrator, backstepping with gains ``(c1, c2)`` *is* PD feedback linearization
with ``kP = 1 + c1 c2`` and ``kD = c1 + c2`` (expand eq. 84); ``docs/controllers.md`` explains
the consequence for the paper's comparison.

Decisions on what the paper leaves open (``docs/controllers.md``):

(a) **The algebraic loop.** ``u_x, u_y, u_z`` (eq. 62-64) contain ``u1``, which eq. (85)
    computes from ``u2``, which eq. (55) computes from ``u_x, u_y, u_z``.  With ``loop="exact"``
    (default) the scalar equation ``u1 = Phi(u1)`` is solved by Newton's method (derivative by
    forward-mode autodiff): to full precision at the start, then with ``loop_iterations`` (2)
    steps per control step warm-started from the previous ``u1``; the residual is logged as
    ``loop_residual`` (about 1e-13 N).  ``loop="previous"`` uses the previous step's ``u1`` once instead (it
    diverges within two seconds on the paper's paths: ``tests/test_simulate.py``).
(b) **Derivatives of the commanded angles** in eq. (67): ``cmd_derivatives="neglect"`` (default,
    as eq. 83-88 print them) or ``"filter"``, a critically damped second-order command filter of
    bandwidth ``filter_bandwidth`` (rad/s) whose states give the command's rate and acceleration.
(c) **Sign in eq. (52)/(54):** ``u_x sin(psi) - u_y cos(psi)``
    (:func:`~birotor.controllers.laws.attitude_commands`).
(d) **Rotor momentum** ``sigma_x, sigma_z`` in the drift terms (eq. 83, 85, 87) depends on the
    rotor speeds being computed; the previous step's values are used.
"""

from __future__ import annotations

import abc
import dataclasses
import math
from typing import Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from birotor.allocation import rotor_momentum_from_inputs
from birotor.config import ConfigError
from birotor.controllers.base import AbstractController
from birotor.controllers.laws import attitude_commands, backstep, fl_acceleration
from birotor.conventions import Inputs, State
from birotor.dynamics import coefficients, rotational_drift, torques_from_torque_inputs
from birotor.references import RefSample
from birotor.vehicle import Vehicle


@dataclasses.dataclass(frozen=True)
class LoopOptions:
    """Options shared by all cascade controllers: decisions (a), (b) and command limits.

    ``max_tilt_cmd`` (rad) clips the roll and pitch commands and ``min_thrust`` (a fraction of
    ``m g``) is a floor on ``u_z``; both are off by default (the paper has neither).  Without
    the floor a demand ``u_z <= 0`` stops the run as ``singular``.
    """

    loop: str = "exact"
    loop_iterations: int = 2
    cmd_derivatives: str = "neglect"
    filter_bandwidth: float = 5.0
    max_tilt_cmd: float = dataclasses.field(default=math.inf, metadata={"allow_inf": True})
    min_thrust: float = 0.0

    def check_options(self, source: str) -> None:
        if self.loop not in ("exact", "previous"):
            raise ConfigError(f"{source}: 'loop' must be 'exact' or 'previous', got {self.loop!r}")
        if not 1 <= self.loop_iterations <= 20:
            raise ConfigError(
                f"{source}: 'loop_iterations' must be in 1..20, got {self.loop_iterations!r}")
        if self.cmd_derivatives not in ("neglect", "filter"):
            raise ConfigError(f"{source}: 'cmd_derivatives' must be 'neglect' or 'filter', "
                              f"got {self.cmd_derivatives!r}")
        if not 0 < self.max_tilt_cmd:
            raise ConfigError(f"{source}: 'max_tilt_cmd' must be positive, got {self.max_tilt_cmd!r}")
        if not 0.0 <= self.min_thrust < 1.0:
            raise ConfigError(f"{source}: 'min_thrust' must be in [0, 1), got {self.min_thrust!r}")
        if not self.filter_bandwidth > 0:
            raise ConfigError(
                f"{source}: 'filter_bandwidth' must be positive, got {self.filter_bandwidth!r}")


class Law(NamedTuple):
    """The law on one double-integrator loop: ``kind`` is ``"fl"`` or ``"bs"``.

    For ``"fl"``: ``(a, b, ki) = (kP, kD, kI)`` of eq. (57).  For ``"bs"``: ``(a, b) =
    (c_{2i-1}, c_{2i})`` of eq. (67); ``ki`` is unused.
    """

    kind: str
    a: float
    b: float
    ki: float = 0.0


def fl_laws(kp: tuple[float, ...], kd: tuple[float, ...], ki: tuple[float, ...]) -> tuple[Law, ...]:
    """Feedback-linearization laws (eq. 57) for three axes."""
    return tuple(Law("fl", kp[i], kd[i], ki[i]) for i in range(3))


def bs_laws(c: tuple[float, ...]) -> tuple[Law, ...]:
    """Backstepping laws (eq. 67) for three axes from ``(c_1, c_2, ..., c_6)`` pairs."""
    return tuple(Law("bs", c[2 * i], c[2 * i + 1]) for i in range(3))


def lyapunov_matrix(law: Law) -> np.ndarray:
    """``P`` with ``A^T P + P A = -I`` for the error dynamics of an FL loop, eq. (59)-(61).

    The state is ``(e, e')`` without integral action, ``(int e, e, e')`` with it; ``V = z^T P z``
    decreases as ``V' = -|z|^2`` along the exact closed loop.
    """
    kp, kd, ki = law.a, law.b, law.ki
    if ki:
        A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-ki, -kp, -kd]])
    else:
        A = np.array([[0.0, 1.0], [-kp, -kd]])
    n = A.shape[0]
    # vec(A^T P + P A) = (I kron A^T + A^T kron I) vec(P)
    M = np.kron(np.eye(n), A.T) + np.kron(A.T, np.eye(n))
    P = np.linalg.solve(M, -np.eye(n).reshape(-1)).reshape(n, n)
    return 0.5 * (P + P.T)


def apply_law(
    law: Law, P: np.ndarray | None, x: Array, x_dot: Array, r: Array, r_dot: Array,
    r_ddot: Array, e_int: Array,
) -> tuple[Array, Array]:
    """Desired second derivative of ``x`` and the loop's Lyapunov function.

    ``"bs"``: eq. (67) through :func:`~birotor.controllers.laws.backstep`, ``V`` of eq. (78).
    ``"fl"``: eq. (57) through :func:`~birotor.controllers.laws.fl_acceleration`, ``V = z^T P z``.
    """
    if law.kind == "bs":
        b = backstep(x, x_dot, r, r_dot, r_ddot, law.a, law.b)
        return b.acc, b.V
    e, ed = r - x, r_dot - x_dot
    acc = fl_acceleration(e, ed, e_int, r_ddot, law.a, law.b, law.ki)
    z = (e_int, e, ed) if law.ki else (e, ed)
    V = sum(float(P[i, j]) * z[i] * z[j] for i in range(len(z)) for j in range(len(z)))
    return acc, V


class CommandFilter(NamedTuple):
    """States of the second-order command filters for roll and pitch (decision b)."""

    phi: Array
    phi_d: Array
    theta: Array
    theta_d: Array
    phi_cmd: Array  # last roll command
    theta_cmd: Array  # last pitch command


class CascadeState(NamedTuple):
    """Controller state: error integrals, last ``u1``, last rotor momentum, command filters.

    ``filt`` is ``None`` unless ``cmd_derivatives="filter"``.
    """

    e_int: tuple[Array, Array, Array]  # int (x_r - x) dt per position axis
    e_int_att: tuple[Array, Array, Array]  # int (cmd - angle) dt per attitude axis
    u1: Array
    sigma: tuple[Array, Array]
    filt: CommandFilter | None


def hover_inputs(v: Vehicle) -> Inputs:
    """Virtual inputs at hover: ``zc u1 = xc u2`` (eq. 22) and ``|(u1, u2)| = m g`` (eq. 17)."""
    th = v.hover_pitch
    u2 = v.m * v.g * jnp.cos(th)
    return Inputs(u2 * v.xc / v.zc, u2, 0.0 * u2, 0.0 * u2)


def filter_update(
    x: Array, xd: Array, cmd: Array, wf: float, dt: float
) -> tuple[Array, Array]:
    """One semi-implicit Euler step of ``x'' = wf^2 (cmd - x) - 2 wf x'``."""
    xdd = wf * wf * (cmd - x) - 2.0 * wf * xd
    xd_new = xd + dt * xdd
    return x + dt * xd_new, xd_new


class CascadeController(AbstractController):
    """Base of the paper's controllers; subclasses define the six loop laws."""

    extra_info: ClassVar[tuple[str, ...]] = ("V_x", "V_y", "V_z", "loop_residual")

    @property
    @abc.abstractmethod
    def outer_laws(self) -> tuple[Law, Law, Law]:
        """Laws of the ``x, y, z`` loops."""

    @property
    @abc.abstractmethod
    def inner_laws(self) -> tuple[Law, Law, Law]:
        """Laws of the ``phi, theta, psi`` loops."""

    def check(self, vehicle: Vehicle) -> None:
        if vehicle.zc == 0:
            raise ConfigError(f"{self.name}: vehicle 'zc' must be non-zero (eq. 85 divides by zc)")
        self._P_outer = tuple(lyapunov_matrix(w) if w.kind == "fl" else None for w in self.outer_laws)
        self._P_inner = tuple(lyapunov_matrix(w) if w.kind == "fl" else None for w in self.inner_laws)

    def init(self, state: State, ref: RefSample) -> CascadeState:
        v = self.vehicle
        hov = hover_inputs(v)
        z = jnp.zeros_like(state.x)
        filt = (CommandFilter(state.phi, z, state.theta, z, state.phi, state.theta)
                if self.gains.cmd_derivatives == "filter" else None)
        sigma = rotor_momentum_from_inputs(Inputs(*(z + u for u in hov)), v)
        cs = CascadeState((z, z, z), (z, z, z), z + hov.u1, sigma, filt)
        if self.gains.loop == "exact":
            # solve the loop at the start to full precision (from the hover guess), so that the
            # warm-started Newton steps of every later step start next to the solution
            u, _, _ = self._step(jnp.zeros_like(state.x), state, ref, cs, 12)
            cs = cs._replace(u1=u.u1, sigma=rotor_momentum_from_inputs(u, v))
        return cs

    def position_force(self, s: State, ref: RefSample, cs: CascadeState) -> tuple[tuple, tuple]:
        """Outer loop: ``F = m a* + gamma v (+ m g e_z)`` (eq. 57/67, 62-64) and the ``V``'s."""
        v = self.vehicle
        pos, vel = (s.x, s.y, s.z), (s.x_dot, s.y_dot, s.z_dot)
        gam = (v.gamma_x, v.gamma_y, v.gamma_z)
        F, V = [], []
        for i, law in enumerate(self.outer_laws):
            a, Vi = apply_law(law, self._P_outer[i], pos[i], vel[i], ref.p[i], ref.v[i], ref.a[i],
                              cs.e_int[i])
            F.append(v.m * a + gam[i] * vel[i])
            V.append(Vi)
        F[2] = F[2] + v.m * v.g
        return tuple(F), tuple(V)

    def step(
        self, t: Array, s: State, ref: RefSample, cs: CascadeState
    ) -> tuple[Inputs, CascadeState, dict[str, Array]]:
        return self._step(t, s, ref, cs, self.gains.loop_iterations)

    def _step(
        self, t: Array, s: State, ref: RefSample, cs: CascadeState, n_newton: int
    ) -> tuple[Inputs, CascadeState, dict[str, Array]]:
        g, v, dt = self.gains, self.vehicle, self.dt
        co = coefficients(v)
        (Fx, Fy, Fz), V_pos = self.position_force(s, ref, cs)
        ct, st = jnp.cos(s.theta), jnp.sin(s.theta)
        cp, sp = jnp.cos(s.psi), jnp.sin(s.psi)
        dr = rotational_drift(s, cs.sigma[0], cs.sigma[1], co, v)  # decision (d)
        if g.cmd_derivatives == "filter":
            wf, f = g.filter_bandwidth, cs.filt
            cmd_d = (f.phi_d, f.theta_d)
            cmd_dd = (wf * wf * (f.phi_cmd - f.phi) - 2.0 * wf * f.phi_d,
                      wf * wf * (f.theta_cmd - f.theta) - 2.0 * wf * f.theta_d)
        else:
            zero = jnp.zeros_like(s.x)
            cmd_d = cmd_dd = (zero, zero)
        law_phi, law_theta, law_psi = self.inner_laws
        P_phi, P_theta, P_psi = self._P_inner
        # roll and yaw do not depend on u1 except through phi_c: computed inside the loop too
        acc_psi, V_psi = apply_law(law_psi, P_psi, s.psi, s.psi_dot, ref.psi, ref.psi_d,
                                   ref.psi_dd, cs.e_int_att[2])

        def realise(u1: Array) -> tuple[Array, Any]:
            # eq. (62)-(64) with the actual attitude, eq. (51)-(55), then eq. (85)-(86)
            ux = Fx - ct * cp * u1
            uy = Fy - ct * sp * u1
            uz = Fz + st * u1
            ac = attitude_commands(ux, uy, uz, s.psi, g.max_tilt_cmd, g.min_thrust * v.m * v.g)
            acc_theta, V_theta = apply_law(law_theta, P_theta, s.theta, s.theta_dot, ac.theta,
                                           cmd_d[1], cmd_dd[1], cs.e_int_att[1])
            u1_new = (v.xc * ac.u2 + (acc_theta - dr.f_theta) / co.a10) / v.zc  # eq. (85)
            return u1_new, (ac, V_theta)

        u1 = cs.u1
        if g.loop == "exact":
            for _ in range(n_newton):  # Newton on u1 - Phi(u1) = 0
                phi_u1, dphi, _ = jax.jvp(realise, (u1,), (jnp.ones_like(u1),), has_aux=True)
                u1 = u1 - (phi_u1 - u1) / (dphi - 1.0)
        new_u1, (ac, V_theta) = realise(u1)
        residual = jnp.abs(new_u1 - u1)
        u1 = new_u1
        acc_phi, V_phi = apply_law(law_phi, P_phi, s.phi, s.phi_dot, ac.phi, cmd_d[0], cmd_dd[0],
                                   cs.e_int_att[0])
        u5 = acc_phi - dr.f_phi  # eq. (83)
        u6 = acc_psi - dr.f_psi  # eq. (87)
        u3, u4 = torques_from_torque_inputs(u5, u6, v)  # eq. (46) inverted
        inputs = Inputs(u1, ac.u2, u3, u4)
        # controller-state updates
        # error integrals of eq. (57), advanced only on loops with integral action
        pos, cmds = (s.x, s.y, s.z), (ac.phi, ac.theta, ref.psi)
        e_int = tuple(cs.e_int[i] + dt * (ref.p[i] - pos[i]) if law.ki else cs.e_int[i]
                      for i, law in enumerate(self.outer_laws))
        e_int_att = tuple(cs.e_int_att[i] + dt * (cmds[i] - a) if law.ki else cs.e_int_att[i]
                          for i, (a, law) in enumerate(zip((s.phi, s.theta, s.psi),
                                                           self.inner_laws, strict=True)))
        if g.cmd_derivatives == "filter":
            f = cs.filt
            fp, fpd = filter_update(f.phi, f.phi_d, ac.phi, g.filter_bandwidth, dt)
            ft, ftd = filter_update(f.theta, f.theta_d, ac.theta, g.filter_bandwidth, dt)
            filt = CommandFilter(fp, fpd, ft, ftd, ac.phi, ac.theta)
        else:
            filt = None
        info = {
            "phi_cmd": ac.phi, "theta_cmd": ac.theta, "V_phi": V_phi, "V_theta": V_theta,
            "V_psi": V_psi, "singular": ac.singular, "cmd_limited": ac.limited, "loop_residual": residual,
            "V_x": V_pos[0], "V_y": V_pos[1], "V_z": V_pos[2],
        }
        new = CascadeState(e_int, e_int_att, u1, rotor_momentum_from_inputs(inputs, v), filt)
        return inputs, new, info  # type: ignore[arg-type]
