"""Control allocation, eq. (30)-(35): virtual inputs <-> rotor speeds and tilt angles.

With ``X = (c1 w1^2, c2 w2^2, s1 w1^2, s2 w2^2)`` (``c_i = cos tilt_i``, ``s_i = sin tilt_i``)
the virtual inputs are linear in ``X``: ``u = A X`` (eq. 31).  The inverse ``R = A^-1 u``
(eq. 32, 35) gives ``w_i^2 = sqrt(R_i^2 + R_{i+2}^2)`` and ``tilt_i = atan2(R_{i+2}, R_i)``.
The paper's eq. (33) divides by ``b`` once more; that is dimensionally wrong (``R`` already
has units of ``rad^2/s^2``) and the round trip fails with it (errata E6).

Limits (the vehicle's ``omega_min``, ``omega_max``, ``tilt_max``) are met in one of two ways
(:func:`allocate`, ``[sim] allocation``):

* ``"clip"`` (the default): each actuator is clipped to its range on its own;
* ``"priority"``: thrust and attitude before yaw.  When the demand ``u`` cannot be met, the yaw
  torque ``u3`` is scaled down, ``u3 -> lam u3`` with the largest ``lam`` in ``[0, 1]`` for
  which ``(u1, u2, lam u3, u4)`` is within the limits (bisection); ``u1`` and ``u2`` (the
  thrusts along ``x_B`` and ``z_B``, hence the pitch torque ``zc u1 - xc u2`` of eq. 22) and the
  roll torque ``u4`` are kept.  If even ``lam = 0`` is outside the limits, the rest is clipped
  per actuator as in ``"clip"``.  This is the order of PX4's allocator (thrust and roll/pitch
  before yaw); for a bi-rotor the yaw torque comes mostly from the differential tilt
  (``-b l (s1 w1^2 - s2 w2^2)``), which is what saturates the tilts first.

Either way, the *unallocated wrench* is what the controller asked minus what the clipped
actuators give in its own (nominal) model: ``u - A X(act)``, zero in a step where nothing was
reduced or clipped.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from birotor import trig
from birotor.conventions import Actuators, Inputs
from birotor.dynamics import actuator_wrench
from birotor.vehicle import Vehicle

#: How limits are met: each actuator clipped on its own, or thrust and attitude before yaw.
ALLOCATIONS: tuple[str, ...] = ("clip", "priority")
#: Bisection steps on the yaw scale of ``"priority"`` (``lam`` to within ``2**-24``).
PRIORITY_ITERATIONS = 24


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
        tilt1=trig.arctan2(R3, R1),  # eq. (34)
        tilt2=trig.arctan2(R4, R2),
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
    return out, _any(each)


def _tilt_limit(v: Vehicle) -> tuple[Array, Array, Array]:
    """``(t, sin t, cos t)`` of ``t = min(tilt_max, pi)`` (``cos t = -1``: no limit)."""
    t = jnp.minimum(v.tilt_max, jnp.pi)
    st, ct = trig.sincos(t)
    return t, st, ct


def _within(R: tuple[Array, ...], v: Vehicle, cmax: Array) -> Actuators:
    """Per actuator, whether ``R = A^-1 u`` is within the limits of ``v``, without trigonometry.

    With ``r_i = w_i^2 = |(R_i, R_{i+2})|``: ``omega_min^2 <= r_i <= omega_max^2``, and
    ``|tilt_i| <= tilt_max`` iff ``cos(tilt_i) = R_i / r_i >= cos(tilt_max)`` (any
    ``tilt_max`` in ``(0, pi]``; ``inf`` means no limit).
    """
    R1, R2, R3, R4 = R
    r1 = jnp.sqrt(R1 * R1 + R3 * R3)
    r2 = jnp.sqrt(R2 * R2 + R4 * R4)
    lo, hi = v.omega_min * v.omega_min, v.omega_max * v.omega_max
    return Actuators((r1 >= lo) & (r1 <= hi), (r2 >= lo) & (r2 <= hi), R1 >= cmax * r1, R2 >= cmax * r2)


def _all(ok: Actuators) -> Array:
    return ok.omega1 & ok.omega2 & ok.tilt1 & ok.tilt2


def _any(flags: Actuators) -> Array:
    return flags.omega1 | flags.omega2 | flags.tilt1 | flags.tilt2


def yaw_scale(u: Inputs, nominal: Vehicle, limits: Vehicle,
              iterations: int = PRIORITY_ITERATIONS, cmax: Array | None = None) -> tuple[Array, Actuators]:
    """The yaw scale ``lam`` of the ``"priority"`` allocation, and which actuators the demand
    ``u`` itself would drive past their limits.

    ``lam = 1`` if ``u`` is within the limits, else the largest ``lam`` in ``[0, 1]`` (to
    ``2**-iterations``, always on the feasible side) for which ``(u1, u2, lam u3, u4)`` is, and
    0 if none is.  ``R`` is linear in ``u``, so each bisection step is a few multiply-adds.
    ``cmax`` is ``cos(min(tilt_max, pi))`` if the caller has it.
    """
    cmax = _tilt_limit(limits)[2] if cmax is None else cmax  # once, not in every bisection step
    R = _inverse(u, nominal)
    over = jax.tree_util.tree_map(jnp.logical_not, _within(R, limits, cmax))
    zero = jnp.zeros_like(u.u3)
    R0 = _inverse(Inputs(u.u1, u.u2, zero, u.u4), nominal)
    dR = tuple(a - b for a, b in zip(R, R0, strict=True))  # the part of R due to u3
    ok0 = _all(_within(R0, limits, cmax))
    lo, hi = zero, jnp.ones_like(u.u3)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        ok = _all(_within(tuple(a + mid * b for a, b in zip(R0, dR, strict=True)), limits, cmax))
        lo, hi = jnp.where(ok, mid, lo), jnp.where(ok, hi, mid)
    feasible = ~_any(over)
    return jnp.where(feasible, 1.0, jnp.where(ok0, lo, 0.0)), over


def allocate(u: Inputs, nominal: Vehicle, limits: Vehicle, mode: str = "clip"
             ) -> tuple[Actuators, Actuators, Array]:
    """Actuators for the demand ``u``: the inverse map with the ``nominal`` vehicle (eq. 32-35),
    within the limits of ``limits`` (the plant's vehicle), by ``mode`` (:data:`ALLOCATIONS`).

    Returns ``(actuators, exceeded, unallocated)``: ``exceeded`` per actuator, true where the
    demand asked it for more than its range (what ``clipped_steps`` counts); ``unallocated``
    (4,) the wrench ``u - A X(actuators)`` of the nominal model (eq. 31), zero where nothing
    was reduced or clipped.  ``X`` is formed from ``R`` and the limits, not from the cosines of
    the clipped tilts (eq. 33-34 read backwards: ``c_i w_i^2 = R_i``, ``s_i w_i^2 = R_{i+2}``
    for an unclipped tilt, ``cos(tilt_max)``, ``sin(tilt_max)`` for a clipped one).
    """
    tmax, st, ct = _tilt_limit(limits)
    if mode == "clip":
        ua = u
        act, exceeded = saturate_each(actuators_from_inputs(u, nominal), limits)
    elif mode == "priority":
        lam, exceeded = yaw_scale(u, nominal, limits, cmax=ct)
        ua = Inputs(u.u1, u.u2, lam * u.u3, u.u4)
        act, _ = saturate_each(actuators_from_inputs(ua, nominal), limits)
    else:
        raise ValueError(f"allocation mode {mode!r} is not one of {ALLOCATIONS}")
    any_ = _any(exceeded)
    # the unallocated wrench is a side output: the barrier keeps XLA from fusing its arithmetic
    # into the main path's loops (the flight's own bits are kept only by not forming it at all
    # when no vehicle has a limit: birotor.sim.has_limits)
    u_, ua_, act_ = jax.lax.optimization_barrier((u, ua, act))
    R1, R2, R3, R4 = _inverse(ua_, nominal)

    def rotor(Rc: Array, Rs: Array, w: Array, tilt: Array) -> tuple[Array, Array]:
        r = jnp.sqrt(Rc * Rc + Rs * Rs)
        scale = w * w / jnp.where(r > 0, r, 1.0)  # clipped w^2 over the demanded one
        at_stop = jnp.abs(tilt) >= tmax
        w2 = w * w
        return (jnp.where(at_stop, w2 * ct, scale * Rc),
                jnp.where(at_stop, w2 * st * jnp.sign(tilt), scale * Rs))

    X1, X3 = rotor(R1, R3, act_.omega1, act_.tilt1)
    X2, X4 = rotor(R2, R4, act_.omega2, act_.tilt2)
    b, d, bl = nominal.b, nominal.d, nominal.b * nominal.l
    # eq. (31): the wrench of X
    got = (b * (X3 + X4), b * (X1 + X2), -d * (X1 - X2) - bl * (X3 - X4), bl * (X1 - X2) - d * (X3 - X4))
    unallocated = jnp.stack([jnp.where(any_, a - g, 0.0) for a, g in zip(u_, got, strict=True)], -1)
    return act, exceeded, unallocated
