"""Control allocation, eq. (30)-(35): virtual inputs <-> rotor speeds and tilt angles.

With ``X = (c1 w1^2, c2 w2^2, s1 w1^2, s2 w2^2)`` (``c_i = cos tilt_i``, ``s_i = sin tilt_i``)
the virtual inputs are linear in ``X``: ``u = A X`` (eq. 31).  The inverse ``R = A^-1 u``
(eq. 32, 35) gives ``w_i^2 = sqrt(R_i^2 + R_{i+2}^2)`` and ``tilt_i = atan2(R_{i+2}, R_i)``.
The paper's eq. (33) divides by ``b`` once more; that is dimensionally wrong (``R`` already
has units of ``rad^2/s^2``) and the round trip fails with it (errata E6).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jax import Array

from birotor.conventions import Actuators, Inputs
from birotor.dynamics import actuator_wrench
from birotor.vehicle import Vehicle


def allocation_matrix(v: Vehicle) -> np.ndarray:
    """The matrix ``A`` of eq. (31) (rows u1..u4, columns c1w1^2, c2w2^2, s1w1^2, s2w2^2)."""
    b, d, bl = v.b, v.d, v.b * v.l
    return np.array([[0, 0, b, b], [b, b, 0, 0], [-d, d, -bl, bl], [bl, -bl, -d, d]], dtype=float)


def allocation_matrix_inverse(v: Vehicle) -> np.ndarray:
    """The closed-form inverse of eq. (32)."""
    b, d, bl = v.b, v.d, v.b * v.l
    k = 2.0 * (bl * bl + d * d)
    return np.array(
        [
            [0, 1 / (2 * b), -d / k, bl / k],
            [0, 1 / (2 * b), d / k, -bl / k],
            [1 / (2 * b), 0, -bl / k, -d / k],
            [1 / (2 * b), 0, bl / k, d / k],
        ]
    )


def inputs_from_actuators(act: Actuators, v: Vehicle) -> Inputs:
    """Forward map, eq. (31): ``u = A (c1 w1^2, c2 w2^2, s1 w1^2, s2 w2^2)``.

    Eq. (31) is eq. (22) written as a matrix: the one definition is
    :func:`birotor.dynamics.actuator_wrench` (``u3 = Mz``, ``u4 = Mx``); ``tests/test_allocation.py``
    checks it against :func:`allocation_matrix`.
    """
    return actuator_wrench(act, v).inputs


def _inverse(u: Inputs, v: Vehicle) -> tuple[Array, Array, Array, Array]:
    """``R = A^-1 u``, eq. (32)/(35), in closed form."""
    bl = v.b * v.l
    k = 2.0 * (bl * bl + v.d * v.d)
    half_u2 = u.u2 / (2.0 * v.b)
    half_u1 = u.u1 / (2.0 * v.b)
    dD = (bl * u.u4 - v.d * u.u3) / k  # (R1 - R2)/2
    dE = (bl * u.u3 + v.d * u.u4) / k  # -(R3 - R4)/2
    return half_u2 + dD, half_u2 - dD, half_u1 - dE, half_u1 + dE


def actuators_from_inputs(u: Inputs, v: Vehicle) -> Actuators:
    """Inverse map, eq. (32)-(35) corrected: rotor speeds and tilt angles from ``u``.

    ``R = A^-1 u`` (eq. 35, closed form of eq. 32), ``w_i = (R_i^2 + R_{i+2}^2)^(1/4)``
    (eq. 33 without the spurious ``1/b``), ``tilt_i = atan2(R_{i+2}, R_i)`` (eq. 34).
    """
    R1, R2, R3, R4 = _inverse(u, v)
    return Actuators(
        omega1=jnp.sqrt(jnp.sqrt(R1 * R1 + R3 * R3)),  # eq. (33), corrected
        omega2=jnp.sqrt(jnp.sqrt(R2 * R2 + R4 * R4)),
        tilt1=jnp.arctan2(R3, R1),  # eq. (34)
        tilt2=jnp.arctan2(R4, R2),
    )


def rotor_momentum_from_inputs(u: Inputs, v: Vehicle) -> tuple[Array, Array]:
    """``(sigma_x, sigma_z)`` of eq. (24), (25) for the actuators that realise ``u``.

    Since ``w_i^2 = |(R_i, R_{i+2})|``, ``w_i sin(tilt_i) = R_{i+2} / w_i`` and
    ``w_i cos(tilt_i) = R_i / w_i``: no trigonometry needed.
    """
    R1, R2, R3, R4 = _inverse(u, v)
    w1 = jnp.sqrt(jnp.sqrt(R1 * R1 + R3 * R3))
    w2 = jnp.sqrt(jnp.sqrt(R2 * R2 + R4 * R4))
    return R3 / w1 - R4 / w2, R1 / w1 - R2 / w2


def saturate_each(act: Actuators, v: Vehicle) -> tuple[Actuators, Actuators]:
    """Clip rotor speeds to ``[omega_min, omega_max]`` and tilts to ``[-tilt_max, tilt_max]``.

    Returns the clipped actuators and, per actuator, a boolean: true where it was clipped.  With
    the default (unlimited) vehicle nothing is ever clipped.
    """
    o1 = jnp.clip(act.omega1, v.omega_min, v.omega_max)
    o2 = jnp.clip(act.omega2, v.omega_min, v.omega_max)
    t1 = jnp.clip(act.tilt1, -v.tilt_max, v.tilt_max)
    t2 = jnp.clip(act.tilt2, -v.tilt_max, v.tilt_max)
    return Actuators(o1, o2, t1, t2), Actuators(o1 != act.omega1, o2 != act.omega2, t1 != act.tilt1,
                                                t2 != act.tilt2)


def saturate(act: Actuators, v: Vehicle) -> tuple[Actuators, Array]:
    """:func:`saturate_each`, with one boolean: true where anything was clipped."""
    out, each = saturate_each(act, v)
    return out, each.omega1 | each.omega2 | each.tilt1 | each.tilt2
