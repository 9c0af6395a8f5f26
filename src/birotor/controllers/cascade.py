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
    forward-mode autodiff) to the tolerance ``loop_tol`` (1e-9 N): to full precision at the
    start, then every control step ``loop_iterations`` (2) steps warm-started from the previous
    ``u1`` and, while ``|Phi(u1) - u1| > loop_tol``, more, up to ``loop_max_iterations`` (30).
    Where the loop is still unsolved the run ends at that step with status ``loop_unsolved``
    and a reason naming the residual and the tolerance; where the solution demands ``u_z <= 0``
    it ends as ``singular``.  The applied ``u1``, ``u2``, the commands and the logged ``u_z``
    all come from the same iterate; its residual is logged as ``loop_residual``.
    ``loop="previous"`` uses the previous step's ``u1`` once instead, without solving the loop (it
    diverges within two seconds on the paper's paths: ``tests/test_simulate.py``); its residual
    is logged, not checked.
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
from birotor.attitude import body_rates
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
    euler_equation,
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

    ``model`` chooses the attitude inversion (the paper's, or the exact rigid body's: see
    :meth:`CascadeController.exact_torques`).
    ``max_tilt_cmd`` (rad) clips the roll and pitch commands and ``min_thrust`` (a fraction of
    ``m g``) is a floor on ``u_z``; both are off by default (the paper has neither).  Without
    the floor a demand ``u_z <= 0`` stops the run as ``singular``.  ``feasible`` turns on the
    feasibility filter (:func:`feasible_force`, :meth:`CascadeController.advance`), off by default.

    Every field carries its allowed range (:func:`birotor.config.param`), checked when the
    options are built from a file or ``--set`` and when constructed from Python (the gains
    classes derive from :class:`birotor.config.Validated`).
    """

    model: str = param("paper", choices=("paper", "exact"), why=(
        "the attitude inversion: 'paper' cancels the drift of eq. (39) written in Euler rates "
        "(eq. 9: Euler rates taken for body rates), 'exact' inverts the rigid body: omega = W "
        "eta', tau = I omega' + omega x (I omega + h) (docs/controllers.md)"))
    loop: str = param("exact", choices=("exact", "previous"),
                      why="decision (a): how the u1 / u2 algebraic loop is resolved")
    loop_iterations: int = param(2, ge=1, le=20, why="Newton steps taken every control step on "
                                 "the algebraic loop (warm-started from the last u1); it converges "
                                 "quadratically, 20 is plenty")
    loop_max_iterations: int = param(30, ge=1, le=200, why=(
        "most Newton steps per control step: beyond loop_iterations, steps go on while the "
        "residual exceeds loop_tol; must be at least loop_iterations"))
    loop_tol: float = param(1e-9, gt=0, le=1.0, why=(
        "N; the algebraic loop is solved when |Phi(u1) - u1| <= loop_tol, otherwise the run ends "
        "as loop_unsolved; Newton reaches 1e-13 N where a solution exists, 1 N is no solution"))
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
    feasible: bool = param(False, why=(
        "the feasibility filter: the outer loop's force projected on what the vehicle can "
        "produce, commands rate-limited, the effect carried by compensated tracking errors "
        "(docs/controllers.md, 'Commands a bi-rotor can realise')"))
    feasible_min_thrust: float = param(0.2, gt=0, lt=1, why=(
        "a fraction of m g: the filter's floor on the vertical force; positive, so eq. (51)-(55) "
        "always have an upright solution, below m g so the vehicle can still descend"))
    feasible_max_thrust: float = param(2.0, gt=1, le=100, why=(
        "a fraction of m g: the filter's cap on the force; above 1 so the vehicle can climb "
        "(the vehicle's own 2 b omega_max^2 caps it too where finite)"))
    feasible_max_tilt: float = param(0.6, gt=0, lt=0.5 * math.pi, why=(
        "rad: the filter's limit on the tilt of the force from the vertical; below pi/2"))
    feasible_max_rate: float = param(3.0, gt=0, le=1e3, why=(
        "rad/s: the filter's limit on the rate of the roll and pitch commands, what the attitude "
        "loop follows (CBFL's inner poles are at -5.5 rad/s)"))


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


class Compensation(NamedTuple):
    """States of the feasibility filter (``feasible=True``): per position axis the compensating
    signal ``xi`` of the command-filtered design, its rate and integral, and the last roll and
    pitch commands (for the rate limit)."""

    xi: tuple[Array, Array, Array]
    xi_d: tuple[Array, Array, Array]
    xi_int: tuple[Array, Array, Array]
    cmd_prev: tuple[Array, Array]


class CascadeState(NamedTuple):
    """Controller state: error integrals, last ``u1``, last rotor momentum, command filters.

    ``filt`` is ``None`` unless ``cmd_derivatives="filter"``, ``comp`` unless ``feasible``.
    """

    e_int: tuple[Array, Array, Array]  # int (x_r - x) dt per position axis
    e_int_att: tuple[Array, Array, Array]  # int (cmd - angle) dt per attitude axis
    u1: Array
    sigma: tuple[Array, Array]
    filt: CommandFilter | None
    comp: Compensation | None = None


def feasible_force(F: tuple[Array, Array, Array], m: float, g: float, min_thrust: float,
                   max_thrust: float, max_tilt: float) -> tuple[tuple[Array, Array, Array], Array]:
    """The force nearest ``F`` (world frame, gravity included) that the vehicle can produce, and
    whether ``F`` was changed.

    In turn: the vertical component at least ``min_thrust m g``; the horizontal part scaled down
    so that the tilt of the force from the vertical is at most ``max_tilt``; the whole force
    scaled down to at most ``max_thrust m g`` (which keeps its tilt).  The result satisfies all
    three when ``max_thrust cos(max_tilt) >= min_thrust`` (checked when the controller is built):
    ``F_z >= min_thrust m g``, ``|F_xy| <= F_z tan(max_tilt)``, ``|F| <= max_thrust m g``.
    """
    Fx, Fy, Fz = F
    fz = jnp.maximum(Fz, min_thrust * m * g)
    h2 = Fx * Fx + Fy * Fy
    hmax = fz * math.tan(max_tilt)
    big = h2 > hmax * hmax
    k = jnp.where(big, hmax / jnp.sqrt(jnp.where(big, h2, 1.0)), 1.0)
    fx, fy = k * Fx, k * Fy
    n2 = fx * fx + fy * fy + fz * fz
    tmax = max_thrust * m * g
    over = n2 > tmax * tmax
    kn = jnp.where(over, tmax / jnp.sqrt(jnp.where(over, n2, 1.0)), 1.0)
    out = (kn * fx, kn * fy, kn * fz)
    return out, (fz != Fz) | big | over


def hover_inputs(v: Vehicle) -> Inputs:
    """Virtual inputs at hover: ``zc u1 = xc u2`` (eq. 22) and ``|(u1, u2)| = m g`` (eq. 17)."""
    th = v.hover_pitch
    u2 = v.m * v.g * trig.cos(th)
    return Inputs(u2 * v.xc / v.zc, u2, 0.0 * u2, 0.0 * u2)


def rate_limited(ac: AttitudeCommand, prev: tuple[Array, Array], step: float) -> AttitudeCommand:
    """Roll and pitch commands within ``step`` (rad) of the previous ones, with the thrust that
    keeps the vertical force of eq. (55): ``u2 = u_z / (cos phi_c cos theta_c)``."""
    phi = jnp.clip(ac.phi, prev[0] - step, prev[0] + step)
    theta = jnp.clip(ac.theta, prev[1] - step, prev[1] + step)
    uz = ac.u2 * trig.cos(ac.phi) * trig.cos(ac.theta)
    limited = ac.limited | (phi != ac.phi) | (theta != ac.theta)
    return ac._replace(phi=phi, theta=theta, u2=uz / (trig.cos(phi) * trig.cos(theta)), limited=limited)


def filter_update(
    x: Array, xd: Array, cmd: Array, wf: float, dt: float
) -> tuple[Array, Array]:
    """One semi-implicit Euler step of ``x'' = wf^2 (cmd - x) - 2 wf x'``."""
    xdd = wf * wf * (cmd - x) - 2.0 * wf * xd
    xd_new = xd + dt * xdd
    return x + dt * xd_new, xd_new


class AttitudeSolution(NamedTuple):
    """Step 2 of the cascade: the attitude commands and ``u1`` that solve the algebraic loop.
    Every field comes from the same iterate ``u1`` (decision a)."""

    u1: Array  # pitch input, eq. (85), consistent with the commands (decision a)
    commands: AttitudeCommand  # roll and pitch commands and u2, eq. (51)-(55), from u1
    V_theta: Array
    acc_theta: Array  # desired pitch acceleration tracking the pitch command
    u_z: Array  # vertical force demanded, eq. (64), from u1, before any floor
    residual: Array  # |Phi(u1) - u1| after the Newton steps
    unsolved: Array  # loop="exact" and the residual is not <= loop_tol (or not finite)


def _stop_tracers(tree: Any) -> Any:
    """``tree`` with gradients stopped at its tracers (plain numbers stay compile-time constants)."""
    return jax.tree_util.tree_map(
        lambda a: jax.lax.stop_gradient(a) if isinstance(a, jax.core.Tracer) else a, tree)


class CascadeController(AbstractController):
    """Base of the paper's controllers; a subclass composes its six loop laws (:meth:`cascade`).

    A step (:meth:`step`) is the three stages of Fig. 4: :meth:`outer_loop` (the force),
    :meth:`solve_attitude` (commands, thrust and ``u1``, decision a) and the rest of the inner
    loop (:meth:`roll_yaw_torques`), then :meth:`advance` (the controller's state).  The inner
    loop is also available on its own, for given commands and thrust (:meth:`inner_loop`).
    """

    #: ``u_z`` is the vertical force demanded by the outer loop (eq. 64) before any floor: a
    #: singular step is one where it is ``<= 0`` (:meth:`singular_reason`).
    _extra_info: ClassVar[tuple[str, ...]] = ("V_x", "V_y", "V_z", "loop_residual", "u_z")

    @property
    def extra_info(self) -> tuple[str, ...]:  # type: ignore[override]
        """The logged keys beyond :data:`~birotor.controllers.base.INFO_KEYS`; with the
        feasibility filter also ``filter_active`` (1 where it changed the demand) and ``xi_norm``
        (m, the size of its compensating signal)."""
        return self._extra_info + (("filter_active", "xi_norm") if self.gains.feasible else ())

    @abc.abstractmethod
    def cascade(self) -> Cascade:
        """The six laws, from :attr:`gains`: ``Cascade(outer=..., inner=...)``."""

    def check(self, vehicle: Vehicle) -> None:
        if vehicle.zc == 0:
            raise ConfigError(f"{self.name}: vehicle 'zc' must be non-zero (eq. 85 divides by zc)")
        g = self.gains
        if g.loop_max_iterations < g.loop_iterations:
            raise ConfigError(
                f"{self.name}: 'loop_max_iterations' = {g.loop_max_iterations!r} is below "
                f"'loop_iterations' = {g.loop_iterations!r}: the Newton steps taken every step "
                "cannot exceed the most allowed")
        if g.feasible and not (g.feasible_max_thrust * math.cos(g.feasible_max_tilt)
                               > g.feasible_min_thrust):
            raise ConfigError(
                f"{self.name}: 'feasible_max_thrust' x cos('feasible_max_tilt') = "
                f"{g.feasible_max_thrust!r} x cos({g.feasible_max_tilt!r}) must exceed "
                f"'feasible_min_thrust' = {g.feasible_min_thrust!r}: no force satisfies the three")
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

    def loop_reason(self, info: Mapping[str, Any]) -> str:
        """The algebraic loop ``u1 = Phi(u1)`` (decision a) left unsolved: its residual, the
        tolerance and the number of Newton steps."""
        g = self.gains
        res = float(info.get("loop_residual", float("nan")))
        uz = info.get("u_z")
        last = "" if uz is None else f"; its last iterate gives u_z = {float(uz):.4g} N"
        return (f"the algebraic loop u1 = Phi(u1) (decision a) is unsolved: |Phi(u1) - u1| = "
                f"{res:.3g} N > controller.loop_tol = {g.loop_tol:g} N after "
                f"{g.loop_max_iterations} Newton steps: no pitch input u1 is consistent with the "
                f"attitude commands and the thrust u2 it implies{last}")

    def init(self, state: State, ref: RefSample) -> CascadeState:
        v = self.vehicle
        hov = hover_inputs(v)
        z = jnp.zeros_like(state.x)
        filt = (CommandFilter(state.phi, z, state.theta, z, state.phi, state.theta)
                if self.gains.cmd_derivatives == "filter" else None)
        sigma = rotor_momentum_from_inputs(Inputs(*(z + u for u in hov)), v)
        comp = (Compensation((z, z, z), (z, z, z), (z, z, z), (state.phi, state.theta))
                if self.gains.feasible else None)
        cs = CascadeState((z, z, z), (z, z, z), z + hov.u1, sigma, filt, comp)
        if self.gains.loop == "exact":
            # solve the loop at the start to full precision (from the hover guess), so that the
            # warm-started Newton steps of every later step start next to the solution
            u, _, _ = self._step(jnp.zeros_like(state.x), state, ref, cs, 12,
                                 max(12, self.gains.loop_max_iterations))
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
        cmd_dd: tuple, dr: Drift, co: Coefficients, n_newton: int, n_max: int | None = None,
        acc_psi: Array | None = None, active: Array | None = None,
    ) -> AttitudeSolution:
        """Commands, ``u2`` and ``u1`` consistent with each other (decision a).

        ``u1 = Phi(u1)``: ``u1`` enters ``u_x, u_y, u_z`` (eq. 62-64, actual attitude), which
        give the commands and ``u2`` (eq. 51-55), which give ``u1`` through the pitch law
        (eq. 85-86).  With ``loop="exact"``: ``n_newton`` Newton steps from the previous ``u1``
        (differentiable: gradients flow through them), then more while ``|Phi(u1) - u1| >
        loop_tol``, up to ``n_max`` in all (default ``loop_max_iterations``; a ``while_loop``
        that takes no step where the first ones converged).  The extra steps run on inputs
        whose gradients are stopped (reverse-mode differentiation cannot pass a ``while_loop``);
        the gradient is then that of the first ``n_newton`` steps.  The solution returned is the
        last iterate ``u1`` with the commands, ``u2`` and ``u_z`` it gives, and its residual.

        With ``model="exact"`` the pitch input is that of the exact torque
        (:meth:`exact_torques`, which needs the yaw law's acceleration ``acc_psi``), otherwise
        eq. (85).  ``active`` false (a run that has ended, :meth:`step_active`) takes only the
        first ``n_newton`` steps.
        """
        g, v = self.gains, self.vehicle
        n_max = g.loop_max_iterations if n_max is None else max(n_max, n_newton)
        st, ct = trig.sincos(s.theta)
        sp, cp = trig.sincos(s.psi)
        exact = g.model == "exact"
        args = (s, F, (st, ct, sp, cp), cs.e_int_att, cmd_d, cmd_dd, dr,
                acc_psi if exact else None, self.exact_drift(s, cs.sigma) if exact else None,
                cs.comp.cmd_prev if g.feasible else None)

        def realise(ctrl: CascadeController, args: tuple, u1: Array) -> tuple[Array, Any]:
            s, (Fx, Fy, Fz), (st, ct, sp, cp), e_int, c_d, c_dd, dr, acc_psi, base, prev = args
            ux = Fx - ct * cp * u1  # eq. (62)
            uy = Fy - ct * sp * u1  # eq. (63)
            uz = Fz + st * u1  # eq. (64)
            ac = attitude_commands(ux, uy, uz, s.psi, g.max_tilt_cmd, g.min_thrust * v.m * v.g)
            if prev is not None:  # the feasibility filter's rate limit on the commands
                ac = rate_limited(ac, prev, g.feasible_max_rate * self.dt)
            acc_theta, V_theta = ctrl.attitude_law(1, s, ac.theta, c_d[1], c_dd[1], e_int[1])
            if exact:  # the pitch torque of the exact inversion: My = zc u1 - xc u2 (eq. 22)
                acc_phi, _ = ctrl.attitude_law(0, s, ac.phi, c_d[0], c_dd[0], e_int[0])
                _, My, _ = ctrl.exact_torques(s, (acc_phi, acc_theta, acc_psi), None, base)
                u1_new = (v.xc * ac.u2 + My) / v.zc
            else:
                u1_new = ctrl.pitch_input(ac.u2, acc_theta, dr, co)
            return u1_new, (ac, V_theta, uz, acc_theta)

        def newton(ctrl: CascadeController, args: tuple, u1: Array) -> Array:
            # Newton on u1 - Phi(u1) = 0, Phi' by forward-mode autodiff
            phi_u1, dphi, _ = jax.jvp(lambda u: realise(ctrl, args, u), (u1,),
                                      (jnp.ones_like(u1),), has_aux=True)
            return u1 - (phi_u1 - u1) / (dphi - 1.0)

        u1 = cs.u1
        if g.loop != "exact":  # the previous step's u1 in eq. (62)-(64), Phi(u1) applied
            phi_u1, (ac, V_theta, uz, acc_theta) = realise(self, args, u1)
            res = jnp.abs(phi_u1 - u1)
            return AttitudeSolution(phi_u1, ac, V_theta, acc_theta, uz, res,
                                    jnp.zeros(jnp.shape(res), bool))
        for _ in range(n_newton):
            u1 = newton(self, args, u1)
        phi_u1, aux = realise(self, args, u1)
        if n_max > n_newton:
            ctrl_s, args_s = _stop_tracers((self, args))
            tol = g.loop_tol

            def unsolved(c: tuple) -> Array:
                k, u, ph, _ = c
                go = (k < n_max) & ~(jnp.abs(ph - u) <= tol)
                return go if active is None else go & active

            def more(c: tuple) -> tuple:
                k, u, _, _ = c
                u = newton(ctrl_s, args_s, u)
                ph, ax = realise(ctrl_s, args_s, u)
                return k + 1, u, ph, ax

            c0 = _stop_tracers((jnp.asarray(n_newton, jnp.int32), u1, phi_u1, aux))
            _, u1_x, phi_x, aux_x = jax.lax.while_loop(unsolved, more, c0)
            # the value of the extra steps, the gradient of the first ones (exactly the first
            # ones' value where no extra step was taken: a + (a - a) = a)
            extend = lambda a, b: a + jax.lax.stop_gradient(b - a)
            u1, phi_u1 = extend(u1, u1_x), extend(phi_u1, phi_x)
            aux = jax.tree_util.tree_map(
                lambda a, b: b if jnp.issubdtype(jnp.result_type(a), jnp.bool_) else extend(a, b),
                aux, aux_x)
        ac, V_theta, uz, acc_theta = aux
        res = jnp.abs(phi_u1 - u1)
        return AttitudeSolution(u1, ac, V_theta, acc_theta, uz, res, ~(res <= g.loop_tol))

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

    def exact_torques(self, s: State, acc: tuple[Array, Array, Array], sigma: tuple[Array, Array],
                      base: tuple | None = None) -> tuple[Array, Array, Array]:
        r"""Body torque ``(Mx, My, Mz)`` that gives the Euler angles the accelerations ``acc`` on
        the exact rigid body (``model="exact"``; ``docs/controllers.md``, "The exact variant").

        .. math::

            \omega = W(\eta)\,\dot\eta, \quad
            \dot\omega^* = W(\eta)\,\ddot\eta^* + \dot W(\eta, \dot\eta)\,\dot\eta, \quad
            M = I \dot\omega^* + \omega \times (I \omega + h) + \gamma\, \omega |\omega|

        with ``W`` of :func:`birotor.attitude.body_rates` (``omega'`` as its derivative along
        ``(phi', theta', eta'')``, by forward-mode autodiff), the full inertia of eq. (8), the
        rotor momentum ``h = J_r (sigma_x, 0, sigma_z)`` (eq. 24, 25; decision d) and the
        friction of eq. (26) on the body rates, as the rigid plant has them.  The torque is
        ``M = I (omega'* - omega'_0)`` with ``omega'_0`` the plant's own Euler equation
        (:func:`birotor.dynamics.euler_equation`) at zero torque, so it inverts that equation
        exactly.  ``W`` is defined everywhere; only the Euler rates themselves are not at
        ``theta = +-pi/2`` (the rigid plant ends such a run with a fault).
        """
        if base is None:
            base = self.exact_drift(s, sigma)
        v = self.vehicle
        # omega'* = W eta''* + (W' eta' - omega'_0): body_rates is linear in its third argument
        wa = body_rates(s.phi, s.theta, jnp.stack(jnp.broadcast_arrays(*acc), -1))
        dp, dq, dr = wa[..., 0] + base[0], wa[..., 1] + base[1], wa[..., 2] + base[2]
        return v.Ix * dp + v.Ixz * dr, v.Iy * dq, v.Ixz * dp + v.Iz * dr  # I (omega'* - omega'_0)

    def exact_drift(self, s: State, sigma: tuple[Array, Array]) -> tuple[Array, Array, Array]:
        """The part of :meth:`exact_torques` that does not depend on the desired accelerations:
        ``W'(eta, eta') eta' - omega'_0`` (``omega'_0``: the Euler equation at zero torque), computed
        once per control step, outside the algebraic loop's Newton steps."""
        v = self.vehicle
        eta_d = jnp.stack([s.phi_dot, s.theta_dot, s.psi_dot], -1)
        w, wd0 = jax.jvp(lambda f, t, ed: body_rates(f, t, ed), (s.phi, s.theta, eta_d),
                         (s.phi_dot, s.theta_dot, jnp.zeros_like(eta_d)))
        p, q, r = w[..., 0], w[..., 1], w[..., 2]
        z = jnp.zeros_like(p)
        w0 = euler_equation(p, q, r, z, z, z, sigma[0], sigma[1], v)  # omega' at zero torque
        return wd0[..., 0] - w0[0], wd0[..., 1] - w0[1], wd0[..., 2] - w0[2]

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
        if self.gains.model == "exact":
            Mx, My, Mz = self.exact_torques(s, (acc_phi, acc_theta, acc_psi), sigma)
            return Inputs((v.xc * u2 + My) / v.zc, u2, Mz, Mx), (V_phi, V_theta, V_psi)
        u1 = self.pitch_input(u2, acc_theta, dr, co)
        u3, u4 = self.roll_yaw_torques(acc_phi, acc_psi, dr)
        return Inputs(u1, u2, u3, u4), (V_phi, V_theta, V_psi)

    # -- the controller's state -------------------------------------------------------------
    def advance(self, s: State, ref: RefSample, cs: CascadeState, ac: AttitudeCommand,
                inputs: Inputs, defect: tuple | None = None) -> CascadeState:
        """The state after a step: error integrals of eq. (57) (advanced only on loops with
        integral action), ``u1``, the rotor momentum of the inputs, the command filter, and
        the feasibility filter's compensation (``defect``: :meth:`force_defect`).

        The compensating signal of each position axis follows the axis's own law on a zero
        reference, driven by the acceleration the filter took away (semi-implicit Euler):
        ``xi'' = a_law(xi, xi', int xi) + (a* - a)``, so that the compensated error
        ``e - xi`` obeys the designed error dynamics exactly (docs/controllers.md)."""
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
        comp = None
        if g.feasible:
            c, z = cs.comp, jnp.zeros_like(s.x)
            xi, xi_d, xi_int = [], [], []
            for i, law in enumerate(self.laws(0)):
                a_xi, _ = law.acceleration(c.xi[i], c.xi_d[i], z, z, z, -c.xi_int[i], self._derived[0][i])
                xd = c.xi_d[i] + dt * (a_xi + defect[i])
                xi.append(c.xi[i] + dt * xd)
                xi_d.append(xd)
                xi_int.append(c.xi_int[i] + dt * c.xi[i] if law.has_integral else c.xi_int[i])
            comp = Compensation(tuple(xi), tuple(xi_d), tuple(xi_int), (ac.phi, ac.theta))
        return CascadeState(e_int, e_int_att, inputs.u1, rotor_momentum_from_inputs(inputs, self.vehicle),
                            filt, comp)

    def max_thrust_ratio(self) -> float:
        """The feasibility filter's cap on the force, a fraction of ``m g``: ``feasible_max_thrust``,
        or less where the vehicle's rotors give less (``2 b omega_max^2``, eq. 11)."""
        v, g = self.vehicle, self.gains
        if math.isfinite(v.omega_max):
            return min(g.feasible_max_thrust, 2.0 * v.b * v.omega_max ** 2 / (v.m * v.g))
        return g.feasible_max_thrust

    def force_defect(self, s: State, F_demand: tuple, ac: AttitudeCommand, u1: Array) -> tuple:
        """``a* - a``: the acceleration the outer loop asked for less the one its (filtered)
        commands realise, assuming the attitude follows them: ``(F* - u2 R(phi_c, theta_c, psi)
        e_z - u1 c)/m`` with ``u2 R e_z`` of eq. (48)-(50) at the commands and ``u1 c`` the
        ``u1`` terms of eq. (62)-(64); zero where the filter did not act (to the loop's residual)."""
        v = self.vehicle
        sf, cf = trig.sincos(ac.phi)
        sc, cc = trig.sincos(ac.theta)
        sp, cp = trig.sincos(s.psi)
        st, ct = trig.sincos(s.theta)
        u2 = ac.u2
        real = (u2 * (cf * sc * cp + sf * sp) + ct * cp * u1,  # eq. (48) + the u1 term of eq. (62)
                u2 * (cf * sc * sp - sf * cp) + ct * sp * u1,  # eq. (49), (63)
                u2 * cf * cc - st * u1)  # eq. (50), (64)
        return tuple((F_demand[i] - real[i]) / v.m for i in range(3))

    def step(
        self, t: Array, s: State, ref: RefSample, cs: CascadeState
    ) -> tuple[Inputs, CascadeState, dict[str, Array]]:
        return self._step(t, s, ref, cs, self.gains.loop_iterations)

    def step_active(
        self, t: Array, s: State, ref: RefSample, cs: CascadeState, active: Array
    ) -> tuple[Inputs, CascadeState, dict[str, Array]]:
        return self._step(t, s, ref, cs, self.gains.loop_iterations, active=active)

    def _step(
        self, t: Array, s: State, ref: RefSample, cs: CascadeState, n_newton: int,
        n_max: int | None = None, active: Array | None = None,
    ) -> tuple[Inputs, CascadeState, dict[str, Array]]:
        v = self.vehicle
        co = coefficients(v)
        g = self.gains
        F, V_pos = self.outer_loop(s, ref, cs)  # 1.
        F_demand, F_lim = F, jnp.zeros(jnp.shape(F[0]), bool)
        if g.feasible:  # the force the vehicle can produce (feasibility filter)
            F, F_lim = feasible_force(F, v.m, v.g, g.feasible_min_thrust, self.max_thrust_ratio(),
                                      g.feasible_max_tilt)
        dr = rotational_drift(s, cs.sigma[0], cs.sigma[1], co, v)  # decision (d)
        cmd_d, cmd_dd = self.command_derivatives(s, cs)
        # yaw (independent of u1)
        acc_psi, V_psi = self.attitude_law(2, s, ref.psi, ref.psi_d, ref.psi_dd, cs.e_int_att[2])
        sol = self.solve_attitude(s, F, cs, cmd_d, cmd_dd, dr, co, n_newton, n_max, acc_psi,  # 2.
                                  active)
        ac = sol.commands
        # 3. roll (through phi_c)
        acc_phi, V_phi = self.attitude_law(0, s, ac.phi, cmd_d[0], cmd_dd[0], cs.e_int_att[0])
        if self.gains.model == "exact":
            u4, _, u3 = self.exact_torques(s, (acc_phi, sol.acc_theta, acc_psi), cs.sigma)
        else:
            u3, u4 = self.roll_yaw_torques(acc_phi, acc_psi, dr)
        inputs = Inputs(sol.u1, ac.u2, u3, u4)
        defect = self.force_defect(s, F_demand, ac, sol.u1) if g.feasible else None
        info = {
            "phi_cmd": ac.phi, "theta_cmd": ac.theta, "V_phi": V_phi, "V_theta": sol.V_theta,
            "V_psi": V_psi, "singular": ac.singular & ~sol.unsolved, "cmd_limited": ac.limited | F_lim,
            "loop_unsolved": sol.unsolved,
            "loop_residual": sol.residual, "V_x": V_pos[0], "V_y": V_pos[1], "V_z": V_pos[2],
            "u_z": sol.u_z,
        }
        if g.feasible:
            info["filter_active"] = (ac.limited | F_lim).astype(jnp.result_type(float))
            c = cs.comp
            info["xi_norm"] = jnp.sqrt(c.xi[0] ** 2 + c.xi[1] ** 2 + c.xi[2] ** 2)
        return inputs, self.advance(s, ref, cs, ac, inputs, defect), info  # type: ignore[arg-type]
