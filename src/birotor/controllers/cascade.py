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

In code each is a :class:`Cascade` of :class:`LoopLaw` objects (:class:`FLLaw`, :class:`BSLaw`):
``CBFL.cascade()`` is ``Cascade(outer=FLLaw.axes(kp, kd, ki), inner=BSLaw.axes(c))``; a new
law is a new :class:`LoopLaw` subclass.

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
from collections.abc import Mapping
from typing import Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from birotor import trig
from birotor.allocation import rotor_momentum_from_inputs
from birotor.config import ConfigError, Validated, param
from birotor.controllers.base import AbstractController
from birotor.controllers.laws import (
    GAIN_MAX,
    GAIN_MAX_WHY,
    AttitudeCommand,
    attitude_commands,
    backstep,
    fl_acceleration,
)
from birotor.conventions import Inputs, State
from birotor.dynamics import (
    Coefficients,
    Drift,
    coefficients,
    rotational_drift,
    torques_from_torque_inputs,
)
from birotor.references import RefSample
from birotor.vehicle import Vehicle

#: Largest ``filter_bandwidth`` x ``dt`` for which the discrete command filter is stable: the
#: semi-implicit Euler step of :func:`filter_update` has spectral radius < 1 iff
#: ``wf dt < 2 (sqrt(2) - 1)`` (Jury's test on its 2x2 matrix).
FILTER_STABLE_WDT = 2.0 * (math.sqrt(2.0) - 1.0)


def gain_param(default: Any, *, gt: float | None = None, ge: float | None = None, why: str) -> Any:
    """A gain field: its lower bound (``gt`` or ``ge``) and the common cap :data:`GAIN_MAX`.
    Gain fields are the leaves of the gains pytree (:func:`~birotor.controllers.base.register_gains`)."""
    f = param(default, gt=gt, ge=ge, le=GAIN_MAX, why=f"{why}; {GAIN_MAX_WHY}")
    return dataclasses.field(default=f.default, metadata={**f.metadata, "gain": True})


#: Reason of the bound on backstepping gains (section 4.4).
BS_WHY = "backstepping gains must be positive for V' < 0 in eq. (73), (82)"
#: Reason of the bound on ``kp, kd``: their sign is checked by eq. (61) across ``kp, kd, ki``.
PD_WHY = "their sign is checked by eq. (61) together with kd, ki"
#: Reason of the bound on integral gains.
KI_WHY = "integral gains are non-negative, the constant term of eq. (61)"


@dataclasses.dataclass(frozen=True)
class LoopOptions(Validated):
    """Options shared by all cascade controllers: decisions (a), (b) and command limits.

    ``max_tilt_cmd`` (rad) clips the roll and pitch commands and ``min_thrust`` (a fraction of
    ``m g``) is a floor on ``u_z``; both are off by default (the paper has neither).  Without
    the floor a demand ``u_z <= 0`` stops the run as ``singular``.

    Every field carries its allowed range (:func:`birotor.config.param`), checked when the
    options are built from a file or ``--set`` and when constructed from Python (the gains
    classes derive from :class:`birotor.config.Validated`).
    """

    loop: str = param("exact", choices=("exact", "previous"),
                      why="decision (a): how the u1 / u2 algebraic loop is resolved")
    loop_iterations: int = param(2, ge=1, le=20, why="Newton steps per control step on the "
                                 "algebraic loop; it converges quadratically, 20 is plenty")
    cmd_derivatives: str = param("neglect", choices=("neglect", "filter"),
                                 why="decision (b): derivatives of the commanded angles")
    filter_bandwidth: float = param(5.0, gt=0, le=1e4, why=(
        "rad/s; the discrete filter needs filter_bandwidth x dt < 0.83, so 1e4 rad/s already "
        "needs dt < 83 us"))
    max_tilt_cmd: float = param(math.inf, gt=0, le=0.5 * math.pi, allow_inf=True, why=(
        "rad; a roll or pitch command beyond pi/2 rad points the thrust down; inf (the "
        "default) turns the limit off"))
    min_thrust: float = param(0.0, ge=0, lt=1, why=(
        "a fraction of m g; a floor of m g or more would forbid the vehicle to descend"))


class LoopLaw(abc.ABC):
    """The law on one double-integrator loop ``x'' = w`` of the cascade (section 4).

    A controller of the paper is a :class:`Cascade` of six such laws; a new law is a new
    subclass.  It gives the desired second derivative of ``x`` and a Lyapunov function of its
    error (:meth:`acceleration`).  Its gains are its fields: concrete numbers when the controller
    is built, arrays or tracers when the flight runs with gains as data.
    """

    @property
    def has_integral(self) -> bool:
        """Whether the loop integrates its error (then :meth:`acceleration` gets the integral)."""
        return False

    def with_integral(self, flag: bool) -> LoopLaw:
        """This law with its structure (integral action or not) fixed, as the controller has it."""
        return self

    def derive(self) -> Any:
        """Arrays derived from concrete gains once, when the controller is built (NumPy is fine
        here), and handed to :meth:`acceleration` as ``derived``; ``None`` when there are none.

        They stay those of the gains the controller was built with when its gains become data
        (a batch of gain sets, a gradient, ``birotor tune``), so they must only serve what is
        logged (``FLLaw``'s Lyapunov matrix for ``V``), never the acceleration itself."""
        return None

    @abc.abstractmethod
    def acceleration(
        self, x: Array, x_dot: Array, r: Array, r_dot: Array, r_ddot: Array, e_int: Array,
        derived: Any,
    ) -> tuple[Array, Array]:
        """Desired ``x''`` tracking ``r`` (with ``r'``, ``r''``), and the loop's ``V``.
        ``e_int`` is the integral of ``r - x`` (zero unless :attr:`has_integral`)."""


@dataclasses.dataclass(frozen=True)
class FLLaw(LoopLaw):
    """Feedback linearization with PD(+I) gains on one loop, eq. (57)-(61).

    ``x'' = r'' + kD e' + kP e + kI int(e)`` with ``e = r - x``; ``V = z^T P z`` with ``P`` of
    :func:`lyapunov_matrix`.  ``integral``: whether the loop integrates (``None``: ``ki != 0``).
    """

    kp: Any
    kd: Any
    ki: Any = 0.0
    integral: bool | None = None

    @classmethod
    def axes(cls, kp: Any, kd: Any, ki: Any) -> tuple[FLLaw, FLLaw, FLLaw]:
        """Three laws from per-axis gains ``kp, kd, ki``."""
        return tuple(cls(kp[i], kd[i], ki[i]) for i in range(3))  # type: ignore[return-value]

    @property
    def has_integral(self) -> bool:
        return bool(float(self.ki) != 0.0) if self.integral is None else self.integral

    def with_integral(self, flag: bool) -> FLLaw:
        return dataclasses.replace(self, integral=flag)

    def derive(self) -> np.ndarray:
        return lyapunov_matrix(self)

    def acceleration(self, x, x_dot, r, r_dot, r_ddot, e_int, derived):  # type: ignore[no-untyped-def]
        """Eq. (57) through :func:`~birotor.controllers.laws.fl_acceleration`, ``V = z^T P z``."""
        e, ed = r - x, r_dot - x_dot
        acc = fl_acceleration(e, ed, e_int, r_ddot, self.kp, self.kd, self.ki, self.has_integral)
        z = (e_int, e, ed) if self.has_integral else (e, ed)
        P = derived
        V = sum(P[i, j] * z[i] * z[j] for i in range(len(z)) for j in range(len(z)))
        return acc, V


@dataclasses.dataclass(frozen=True)
class BSLaw(LoopLaw):
    """Backstepping with gains ``(c_{2i-1}, c_{2i})`` on one loop, eq. (67)-(82).

    Through :func:`~birotor.controllers.laws.backstep`; ``V`` of eq. (78).
    """

    c1: Any
    c2: Any

    @classmethod
    def axes(cls, c: Any) -> tuple[BSLaw, BSLaw, BSLaw]:
        """Three laws from ``(c_1, c_2, ..., c_6)``: one pair per axis."""
        return tuple(cls(c[2 * i], c[2 * i + 1]) for i in range(3))  # type: ignore[return-value]

    def acceleration(self, x, x_dot, r, r_dot, r_ddot, e_int, derived):  # type: ignore[no-untyped-def]
        """Eq. (67) (eq. 84, 86, 88 on attitude) and ``V`` of eq. (78)."""
        b = backstep(x, x_dot, r, r_dot, r_ddot, self.c1, self.c2)
        return b.acc, b.V


class Cascade(NamedTuple):
    """The laws of a cascade controller: ``outer`` on ``x, y, z``, ``inner`` on ``phi, theta,
    psi``.  CBFL is ``Cascade(outer=FLLaw.axes(kp, kd, ki), inner=BSLaw.axes(c))``."""

    outer: tuple[LoopLaw, LoopLaw, LoopLaw]
    inner: tuple[LoopLaw, LoopLaw, LoopLaw]


def lyapunov_matrix(law: FLLaw) -> np.ndarray:
    """``P`` with ``A^T P + P A = -I`` for the error dynamics of an FL loop, eq. (59)-(61).

    The state is ``(e, e')`` without integral action, ``(int e, e, e')`` with it; ``V = z^T P z``
    decreases as ``V' = -|z|^2`` along the exact closed loop.
    """
    kp, kd, ki = law.kp, law.kd, law.ki
    if ki:
        A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-ki, -kp, -kd]])
    else:
        A = np.array([[0.0, 1.0], [-kp, -kd]])
    n = A.shape[0]
    # vec(A^T P + P A) = (I kron A^T + A^T kron I) vec(P)
    M = np.kron(np.eye(n), A.T) + np.kron(A.T, np.eye(n))
    P = np.linalg.solve(M, -np.eye(n).reshape(-1)).reshape(n, n)
    return 0.5 * (P + P.T)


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
    u2 = v.m * v.g * trig.cos(th)
    return Inputs(u2 * v.xc / v.zc, u2, 0.0 * u2, 0.0 * u2)


def filter_update(
    x: Array, xd: Array, cmd: Array, wf: float, dt: float
) -> tuple[Array, Array]:
    """One semi-implicit Euler step of ``x'' = wf^2 (cmd - x) - 2 wf x'``."""
    xdd = wf * wf * (cmd - x) - 2.0 * wf * xd
    xd_new = xd + dt * xdd
    return x + dt * xd_new, xd_new


class AttitudeSolution(NamedTuple):
    """Step 2 of the cascade: the attitude commands and ``u1`` that solve the algebraic loop."""

    u1: Array  # pitch input, eq. (85), consistent with the commands (decision a)
    commands: AttitudeCommand  # roll and pitch commands and u2, eq. (51)-(55)
    V_theta: Array
    u_z: Array  # vertical force demanded, eq. (64), before any floor
    residual: Array  # |Phi(u1) - u1| after the Newton steps


class CascadeController(AbstractController):
    """Base of the paper's controllers; a subclass composes its six loop laws (:meth:`cascade`).

    A step (:meth:`step`) is the three stages of Fig. 4: :meth:`outer_loop` (the force),
    :meth:`solve_attitude` (commands, thrust and ``u1``, decision a) and the rest of the inner
    loop (:meth:`roll_yaw_torques`), then :meth:`advance` (the controller's state).  The inner
    loop is also available on its own, for given commands and thrust (:meth:`inner_loop`).
    """

    #: ``u_z`` is the vertical force demanded by the outer loop (eq. 64) before any floor: a
    #: singular step is one where it is ``<= 0`` (:meth:`singular_reason`).
    extra_info: ClassVar[tuple[str, ...]] = ("V_x", "V_y", "V_z", "loop_residual", "u_z")

    @abc.abstractmethod
    def cascade(self) -> Cascade:
        """The six laws, from :attr:`gains`: ``Cascade(outer=..., inner=...)``."""

    def check(self, vehicle: Vehicle) -> None:
        if vehicle.zc == 0:
            raise ConfigError(f"{self.name}: vehicle 'zc' must be non-zero (eq. 85 divides by zc)")
        g = self.gains
        if g.cmd_derivatives == "filter" and not g.filter_bandwidth * self.dt < FILTER_STABLE_WDT:
            raise ConfigError(
                f"{self.name}: 'filter_bandwidth' = {g.filter_bandwidth!r} rad/s with dt = "
                f"{self.dt!r} s makes the command filter unstable: filter_bandwidth x dt must be "
                f"below {FILTER_STABLE_WDT:.4f}")

    def __init__(self, vehicle: Vehicle, gains: Any, dt: float, source: str | None = None) -> None:
        super().__init__(vehicle, gains, dt, source)
        c = self.cascade()
        if not (isinstance(c, Cascade) and len(c.outer) == 3 and len(c.inner) == 3
                and all(isinstance(w, LoopLaw) for w in (*c.outer, *c.inner))):
            raise TypeError(f"{type(self).__name__}.cascade() must return Cascade(outer=(3 laws), "
                            f"inner=(3 laws)) of LoopLaw, not {c!r}")
        # the structure (which loops integrate) and what the laws derive (Lyapunov matrices),
        # from concrete gains
        self._integral = (tuple(w.has_integral for w in c.outer),
                          tuple(w.has_integral for w in c.inner))
        self._derived = (tuple(w.derive() for w in c.outer), tuple(w.derive() for w in c.inner))

    #: what the laws derive from the gains are leaves; ``_integral`` is structure
    _leaf_attrs: ClassVar[tuple[str, ...]] = ("_derived",)

    def laws(self, which: int) -> tuple[LoopLaw, LoopLaw, LoopLaw]:
        """The outer (``which = 0``) or inner (1) laws, with the structure fixed at construction."""
        laws = self.cascade()[which]
        return tuple(w.with_integral(f) for w, f in zip(laws, self._integral[which], strict=True))  # type: ignore[return-value]

    def singular_reason(self, info: Mapping[str, Any]) -> str:
        """``u_z <= 0``: eq. (51)-(55) need an upward vertical force to compute the commands."""
        uz = info.get("u_z")
        if uz is not None and float(uz) <= 0.0:
            return (f"u_z = {float(uz):.3g} N <= 0: the outer loop demands a downward thrust, "
                    "which eq. (51)-(55) cannot realise (controller.min_thrust > 0 puts a floor under it)")
        return super().singular_reason(info)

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

    # -- 1. the outer loop (eq. 57/67, 62-64) -----------------------------------------------
    def outer_loop(self, s: State, ref: RefSample, cs: CascadeState) -> tuple[tuple, tuple]:
        """``F = m a* + gamma v (+ m g e_z)`` (eq. 57/67, 62-64) and the ``V``'s of ``x, y, z``."""
        v = self.vehicle
        pos, vel = (s.x, s.y, s.z), (s.x_dot, s.y_dot, s.z_dot)
        gam = (v.gamma_x, v.gamma_y, v.gamma_z)
        F, V = [], []
        for i, law in enumerate(self.laws(0)):
            a, Vi = law.acceleration(pos[i], vel[i], ref.p[i], ref.v[i], ref.a[i], cs.e_int[i],
                                     self._derived[0][i])
            F.append(v.m * a + gam[i] * vel[i])
            V.append(Vi)
        F[2] = F[2] + v.m * v.g
        return tuple(F), tuple(V)

    # -- 2. attitude commands, thrust and u1 (eq. 51-55, 85; decision a) ----------------------
    def command_derivatives(self, s: State, cs: CascadeState) -> tuple[tuple, tuple]:
        """Rates and accelerations of the roll and pitch commands (decision b): zero, or the
        command filter's."""
        if self.gains.cmd_derivatives == "filter":
            wf, f = self.gains.filter_bandwidth, cs.filt
            return ((f.phi_d, f.theta_d),
                    (wf * wf * (f.phi_cmd - f.phi) - 2.0 * wf * f.phi_d,
                     wf * wf * (f.theta_cmd - f.theta) - 2.0 * wf * f.theta_d))
        zero = jnp.zeros_like(s.x)
        return (zero, zero), (zero, zero)

    def solve_attitude(
        self, s: State, F: tuple[Array, Array, Array], cs: CascadeState, cmd_d: tuple,
        cmd_dd: tuple, dr: Drift, co: Coefficients, n_newton: int,
    ) -> AttitudeSolution:
        """Commands, ``u2`` and ``u1`` consistent with each other (decision a).

        ``u1 = Phi(u1)``: ``u1`` enters ``u_x, u_y, u_z`` (eq. 62-64, actual attitude), which
        give the commands and ``u2`` (eq. 51-55), which give ``u1`` through the pitch law
        (eq. 85-86).  ``n_newton`` Newton steps from the previous ``u1`` with ``loop="exact"``.
        """
        g, v = self.gains, self.vehicle
        Fx, Fy, Fz = F
        st, ct = trig.sincos(s.theta)
        sp, cp = trig.sincos(s.psi)

        def realise(u1: Array) -> tuple[Array, Any]:
            ux = Fx - ct * cp * u1
            uy = Fy - ct * sp * u1
            uz = Fz + st * u1
            ac = attitude_commands(ux, uy, uz, s.psi, g.max_tilt_cmd, g.min_thrust * v.m * v.g)
            acc_theta, V_theta = self.attitude_law(1, s, ac.theta, cmd_d[1], cmd_dd[1],
                                                   cs.e_int_att[1])
            return self.pitch_input(ac.u2, acc_theta, dr, co), (ac, V_theta, uz)

        u1 = cs.u1
        if g.loop == "exact":
            for _ in range(n_newton):  # Newton on u1 - Phi(u1) = 0
                phi_u1, dphi, _ = jax.jvp(realise, (u1,), (jnp.ones_like(u1),), has_aux=True)
                u1 = u1 - (phi_u1 - u1) / (dphi - 1.0)
        new_u1, (ac, V_theta, uz) = realise(u1)
        return AttitudeSolution(new_u1, ac, V_theta, uz, jnp.abs(new_u1 - u1))

    # -- 3. the inner loop (eq. 83-88), in pieces ----------------------------------------------
    def attitude_law(self, axis: int, s: State, cmd: Array, cmd_d: Array, cmd_dd: Array,
                     e_int: Array) -> tuple[Array, Array]:
        """Desired angular acceleration of attitude ``axis`` (0 roll, 1 pitch, 2 yaw) and its ``V``.

        The law of the axis (eq. 67/84/86/88 or eq. 57) tracking ``cmd`` with derivatives
        ``cmd_d``, ``cmd_dd``; ``e_int`` is the error integral (used by laws with integral action).
        """
        angle, rate = ((s.phi, s.phi_dot), (s.theta, s.theta_dot), (s.psi, s.psi_dot))[axis]
        return self.laws(1)[axis].acceleration(angle, rate, cmd, cmd_d, cmd_dd, e_int,
                                               self._derived[1][axis])

    def pitch_input(self, u2: Array, acc_theta: Array, dr: Drift, co: Coefficients) -> Array:
        """``u1`` that gives pitch the acceleration ``acc_theta`` with thrust ``u2``, eq. (85)."""
        v = self.vehicle
        return (v.xc * u2 + (acc_theta - dr.f_theta) / co.a10) / v.zc

    def roll_yaw_torques(self, acc_phi: Array, acc_psi: Array, dr: Drift) -> tuple[Array, Array]:
        """``(u3, u4)`` for the roll and yaw accelerations: eq. (83), (87), then eq. (46) inverted."""
        return torques_from_torque_inputs(acc_phi - dr.f_phi, acc_psi - dr.f_psi, self.vehicle)

    def inner_loop(
        self, s: State, u2: Array, cmd: tuple[Array, Array, Array],
        cmd_d: tuple[Array, Array, Array], cmd_dd: tuple[Array, Array, Array],
        e_int_att: tuple[Array, Array, Array], sigma: tuple[Array, Array],
    ) -> tuple[Inputs, tuple[Array, Array, Array]]:
        """The inner loop alone: inputs that track attitude commands with thrust ``u2``.

        ``cmd = (phi_c, theta_c, psi_r)`` and its derivatives; ``sigma`` the rotor momentum used
        in the drift (decision d).  Returns the inputs and ``(V_phi, V_theta, V_psi)``.  This is
        what :meth:`step` does once the outer loop has fixed the commands and ``u2``.
        """
        v = self.vehicle
        co = coefficients(v)
        dr = rotational_drift(s, sigma[0], sigma[1], co, v)
        (acc_phi, V_phi), (acc_theta, V_theta), (acc_psi, V_psi) = (
            self.attitude_law(i, s, cmd[i], cmd_d[i], cmd_dd[i], e_int_att[i]) for i in range(3))
        u1 = self.pitch_input(u2, acc_theta, dr, co)
        u3, u4 = self.roll_yaw_torques(acc_phi, acc_psi, dr)
        return Inputs(u1, u2, u3, u4), (V_phi, V_theta, V_psi)

    # -- the controller's state -------------------------------------------------------------
    def advance(self, s: State, ref: RefSample, cs: CascadeState, ac: AttitudeCommand,
                inputs: Inputs) -> CascadeState:
        """The state after a step: error integrals of eq. (57) (advanced only on loops with
        integral action), ``u1``, the rotor momentum of the inputs, the command filter."""
        g, dt = self.gains, self.dt
        pos, cmds = (s.x, s.y, s.z), (ac.phi, ac.theta, ref.psi)
        e_int = tuple(cs.e_int[i] + dt * (ref.p[i] - pos[i]) if law.has_integral else cs.e_int[i]
                      for i, law in enumerate(self.laws(0)))
        e_int_att = tuple(cs.e_int_att[i] + dt * (cmds[i] - a) if law.has_integral else cs.e_int_att[i]
                          for i, (a, law) in enumerate(zip((s.phi, s.theta, s.psi),
                                                           self.laws(1), strict=True)))
        if g.cmd_derivatives == "filter":
            f = cs.filt
            fp, fpd = filter_update(f.phi, f.phi_d, ac.phi, g.filter_bandwidth, dt)
            ft, ftd = filter_update(f.theta, f.theta_d, ac.theta, g.filter_bandwidth, dt)
            filt = CommandFilter(fp, fpd, ft, ftd, ac.phi, ac.theta)
        else:
            filt = None
        return CascadeState(e_int, e_int_att, inputs.u1, rotor_momentum_from_inputs(inputs, self.vehicle),
                            filt)

    def step(
        self, t: Array, s: State, ref: RefSample, cs: CascadeState
    ) -> tuple[Inputs, CascadeState, dict[str, Array]]:
        return self._step(t, s, ref, cs, self.gains.loop_iterations)

    def _step(
        self, t: Array, s: State, ref: RefSample, cs: CascadeState, n_newton: int
    ) -> tuple[Inputs, CascadeState, dict[str, Array]]:
        v = self.vehicle
        co = coefficients(v)
        F, V_pos = self.outer_loop(s, ref, cs)  # 1.
        dr = rotational_drift(s, cs.sigma[0], cs.sigma[1], co, v)  # decision (d)
        cmd_d, cmd_dd = self.command_derivatives(s, cs)
        sol = self.solve_attitude(s, F, cs, cmd_d, cmd_dd, dr, co, n_newton)  # 2.
        ac = sol.commands
        # 3. roll (through phi_c) and yaw (independent of u1)
        acc_phi, V_phi = self.attitude_law(0, s, ac.phi, cmd_d[0], cmd_dd[0], cs.e_int_att[0])
        acc_psi, V_psi = self.attitude_law(2, s, ref.psi, ref.psi_d, ref.psi_dd, cs.e_int_att[2])
        u3, u4 = self.roll_yaw_torques(acc_phi, acc_psi, dr)
        inputs = Inputs(sol.u1, ac.u2, u3, u4)
        info = {
            "phi_cmd": ac.phi, "theta_cmd": ac.theta, "V_phi": V_phi, "V_theta": sol.V_theta,
            "V_psi": V_psi, "singular": ac.singular, "cmd_limited": ac.limited,
            "loop_residual": sol.residual, "V_x": V_pos[0], "V_y": V_pos[1], "V_z": V_pos[2],
            "u_z": sol.u_z,
        }
        return inputs, self.advance(s, ref, cs, ac, inputs), info  # type: ignore[arg-type]
