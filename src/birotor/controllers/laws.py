"""Control laws shared by the paper's controllers (section 4), as pure elementwise functions.

* :func:`fl_acceleration` - the feedback-linearising outer law, eq. (57)-(59);
* :func:`backstep` - the two-step backstepping law of eq. (67)-(82) for one double integrator;
* :func:`attitude_commands` - commanded roll, pitch and thrust from virtual inputs,
  eq. (48)-(55) with the corrected sign of eq. (52)/(54);
* :func:`check_hurwitz` - the stability condition eq. (61) of section 4.3 (a rule across
  ``kp, kd, ki``; the range of each gain is declared on the gains dataclasses, see
  :class:`~birotor.controllers.cascade.LoopOptions` and :data:`GAIN_MAX`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jax import Array

from birotor import trig
from birotor.config import ConfigError

#: Largest value accepted for any gain (``kp``, ``kd``, ``ki``, ``c``; units 1/s^n).
GAIN_MAX = 1e6
#: The reason for :data:`GAIN_MAX`, given in error messages.
GAIN_MAX_WHY = "the cap 1e6 keeps gain x error products finite; useful gains are far below it"


def fl_acceleration(
    e: Array, e_dot: Array, e_int: Array, a_ref: Array, kp: float, kd: float, ki: float,
    integral: bool | None = None,
) -> Array:
    """Desired acceleration of eq. (57): ``a_r + kD e' + kP e + kI int(e)``, ``e = x_r - x``.

    Substituted into the double integrator it gives eq. (59), whose characteristic polynomial
    is eq. (61): ``s^3 + kD s^2 + kP s + kI``.  ``integral``: whether the loop integrates
    (default: ``ki != 0``, for concrete gains); without it no integral term is traced.
    """
    acc = a_ref + kd * e_dot + kp * e
    if integral is None:
        integral = bool(ki)
    return acc + ki * e_int if integral else acc


class Backstep(NamedTuple):
    """Result of :func:`backstep`: desired second derivative and the Lyapunov functions."""

    acc: Array  # desired x'' = x_r'' + Delta, eq. (67) without the model terms
    e1: Array  # e_{2i-1} = x_r - x, eq. (68)
    e2: Array  # e_{2i} = x' - x_r' - c1 e1, eq. (74)
    W: Array  # eq. (69): e1^2 / 2
    V: Array  # eq. (78): (e1^2 + e2^2) / 2


def backstep(
    x: Array, x_dot: Array, x_r: Array, x_r_dot: Array, x_r_ddot: Array, c1: float, c2: float
) -> Backstep:
    """Backstepping for ``x'' = f + g u``, eq. (65)-(82).

    With ``e1 = x_r - x`` (eq. 68) and ``e2 = x' - x_r' - c1 e1`` (eq. 74), the law of eq. (67)
    sets ``f + g u = x_r'' + Delta`` with ``Delta = e1 - c1 (e2 + c1 e1) - c2 e2`` (eq. 84, 86,
    88), which gives ``V' = -c1 e1^2 - c2 e2^2`` (eq. 82) for ``V = (e1^2 + e2^2)/2`` (eq. 78).
    """
    e1 = x_r - x
    e2 = x_dot - x_r_dot - c1 * e1
    delta = e1 - c1 * (e2 + c1 * e1) - c2 * e2
    return Backstep(x_r_ddot + delta, e1, e2, 0.5 * e1 * e1, 0.5 * (e1 * e1 + e2 * e2))


class AttitudeCommand(NamedTuple):
    """Commanded roll and pitch and the thrust ``u2`` realising virtual inputs (eq. 51-55)."""

    phi: Array
    theta: Array
    u2: Array
    singular: Array  # true where u_z <= 0 (and no thrust floor): the demand cannot be met
    limited: Array  # true where a command limit (max_tilt, min_uz) was active


def attitude_commands(
    ux: Array, uy: Array, uz: Array, psi: Array, max_tilt: float = math.inf, min_uz: float = 0.0
) -> AttitudeCommand:
    """Eq. (51)-(55): roll and pitch commands and ``u2`` from ``(u_x, u_y, u_z)`` of eq. (48)-(50).

    Projecting eq. (48)-(50) on the heading gives ``u_x cos psi + u_y sin psi = cos phi sin
    theta u2``, ``u_x sin psi - u_y cos psi = sin phi u2`` and ``u_z = cos phi cos theta u2``, so

    .. math::
        \\theta_c = \\arctan\\frac{u_x\\cos\\psi + u_y\\sin\\psi}{u_z}, \\quad
        \\varphi_c = \\arctan\\frac{\\cos\\theta_c (u_x\\sin\\psi - u_y\\cos\\psi)}{u_z}, \\quad
        u_2 = \\frac{u_z}{\\cos\\varphi_c\\cos\\theta_c}.

    The paper prints ``+ u_y cos psi`` in eq. (52)/(54) (errata E7).  ``arctan2`` with ``u_z``
    as second argument equals the printed ``arctan`` for ``u_z > 0``; where ``u_z <= 0`` the
    command is flagged ``singular``.  Two limits, not in the paper and off by default, turn such
    demands into saturation instead (flagged ``limited``): ``min_uz > 0`` raises ``u_z`` to at
    least ``min_uz`` (a vehicle cannot pull itself down), and a finite ``max_tilt`` clips both
    commands to ``[-max_tilt, max_tilt]``.
    """
    sp, cp = trig.sincos(psi)
    limited = jnp.zeros(jnp.shape(uz), dtype=bool)
    if min_uz > 0.0:
        limited = uz < min_uz
        uz = jnp.maximum(uz, min_uz)
    theta_c = trig.arctan2(ux * cp + uy * sp, uz)  # eq. (53)
    phi_c = trig.arctan2(trig.cos(theta_c) * (ux * sp - uy * cp), uz)  # eq. (54), corrected
    if math.isfinite(max_tilt):
        limited = limited | (jnp.abs(theta_c) > max_tilt) | (jnp.abs(phi_c) > max_tilt)
        theta_c = jnp.clip(theta_c, -max_tilt, max_tilt)
        phi_c = jnp.clip(phi_c, -max_tilt, max_tilt)
    u2 = uz / (trig.cos(phi_c) * trig.cos(theta_c))  # eq. (55)
    return AttitudeCommand(phi_c, theta_c, u2, uz <= 0.0, limited)


def hurwitz_roots(kp: float, kd: float, ki: float) -> np.ndarray:
    """Roots of eq. (61), ``s^3 + kD s^2 + kP s + kI``; without integral action, of ``s^2 + kD s + kP``."""
    if ki == 0.0:
        return np.roots([1.0, kd, kp])
    return np.roots([1.0, kd, kp, ki])


def check_hurwitz(
    name: str, kp: Sequence[float], kd: Sequence[float], ki: Sequence[float],
    axes: Sequence[str] = ("x", "y", "z"), suffix: str = "",
) -> None:
    """Refuse PID gains whose eq. (61) polynomial is not Hurwitz, reporting its roots and the
    fields by name (``kp<suffix>``, ...: ``suffix`` ``"_att"`` for the attitude gains).

    This is the rule across ``kp, kd, ki`` of one axis; the range of each gain (``ki >= 0``,
    at most :data:`GAIN_MAX`) is declared on the gains dataclass fields.
    """
    for i, ax in enumerate(axes):
        roots = hurwitz_roots(kp[i], kd[i], ki[i])
        if not np.all(roots.real < 0):
            txt = ", ".join(f"{r.real:.4g}{r.imag:+.4g}j" for r in roots)
            s = suffix
            raise ConfigError(
                f"{name}: gains of axis {ax} (kp{s}={kp[i]!r}, kd{s}={kd[i]!r}, ki{s}={ki[i]!r}) "
                f"violate eq. (61): s^3 + kD s^2 + kP s + kI is not Hurwitz (roots {txt})"
            )
