"""LQR: a linear-quadratic regulator about the hover trim of the exact rigid body, with integral
action on the position.

Not in the paper: a baseline designed on the plant the paper's controllers are flown against
(``docs/trim-and-lqr.md``).  At construction (NumPy and python-control, once):

1. the hover trim ``(x*, u*)`` of the controller's vehicle on the ``rigid`` plant
   (:func:`birotor.trim.trim`), and its linearisation ``x' = A dx + B du`` with the nominal
   allocation (:func:`birotor.linearize.linearize`, ``u`` the virtual inputs of eq. 22);
2. the augmented system with the integral ``xi = int (p - p_ref) dt`` of the position error
   (3 states): ``A_a = [[A, 0], [C, 0]]``, ``B_a = [B; 0]``, ``C`` selecting ``x, y, z``;
3. ``K`` (4 x 15) from ``control.lqr(A_a, B_a, Q, R)`` with ``Q = diag(q_position, q_velocity,
   q_angle, q_rate, q_integral)`` (per state, in the order of eq. 36 then ``xi``) and
   ``R = diag(r)``; ``P`` the Riccati solution.

The law (one step):

.. math::

    u = u^* + \\delta u_{ff} - K \\begin{pmatrix} x - x_{ref} \\\\ \\xi \\end{pmatrix},

where ``x_ref`` has the reference's position and velocity, the trim's attitude plus the
feed-forward tilt ``(delta phi, delta theta)``, zero roll and pitch rates, yaw ``psi_r`` and
yaw rate ``psi_r'``.  The feed-forward is the quasi-static trim increment for the acceleration
``a_ff = a_ref + Gamma v_ref / m`` (the reference acceleration and the friction of eq. 15 at
the reference velocity): the ``(delta phi, delta theta, delta u1, delta u2)`` that give the
linear model that acceleration with no pitch acceleration (``zc du1 - xc du2 = 0``, eq. 22),
i.e. the thrust turned and scaled along the trim force direction.  Position, velocity,
feed-forward and integral are taken in the frame of the reference yaw (the linearisation is at
``psi = 0``, and the dynamics do not depend on the yaw), so the gains hold for any constant
``psi_r``.  The inputs then go through the same allocation as every controller's.

The gains class is not a pytree: each set of weights is a new design (``K`` from the Riccati
equation), so it compiles anew; ``K``, ``P`` and the trim are arrays of the controller
(:attr:`_leaf_attrs`).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, ClassVar, NamedTuple

import jax.numpy as jnp
import numpy as np
from jax import Array

from birotor import trig
from birotor.config import ConfigError, Validated, param
from birotor.controllers.base import AbstractController, register
from birotor.conventions import Inputs, State
from birotor.references import RefSample
from birotor.vehicle import Vehicle

F3 = tuple[float, float, float]
_Q_WHY = ("LQR state weights are positive (every state, the integrals included, must be "
          "penalised for the Riccati equation to have a stabilising solution); 1e8 is far beyond use")
_R_WHY = "LQR input weights are positive (R must be positive definite); 1e8 is far beyond use"
#: Indices of position, velocity, angles and rates in eq. (36).
_POS, _VEL, _ANG, _RATE = (0, 2, 4), (1, 3, 5), (6, 8, 10), (7, 9, 11)


@dataclasses.dataclass(frozen=True)
class LQRGains(Validated):
    """Weights of the LQR design (SI units; a weight is ``1 / (acceptable deviation)^2``).

    Defaults (Bryson's rule): position 1 m, velocity 1 m/s, roll and pitch 0.1 rad, yaw 0.3 rad,
    rates 1 rad/s, position integral 1 m s; thrusts ``u1``, ``u2`` 5 N, torques ``u3``, ``u4``
    1 N m.  They give closed-loop position poles near those of the paper's PD gains
    (``docs/trim-and-lqr.md``).
    """

    q_position: F3 = param((1.0, 1.0, 1.0), gt=0, le=1e8, why=_Q_WHY)
    q_velocity: F3 = param((1.0, 1.0, 1.0), gt=0, le=1e8, why=_Q_WHY)
    q_angle: F3 = param((100.0, 100.0, 10.0), gt=0, le=1e8, why=_Q_WHY)
    q_rate: F3 = param((1.0, 1.0, 1.0), gt=0, le=1e8, why=_Q_WHY)
    q_integral: F3 = param((1.0, 1.0, 1.0), gt=0, le=1e8, why=_Q_WHY)
    r: tuple[float, float, float, float] = param((0.04, 0.04, 1.0, 1.0), gt=0, le=1e8, why=_R_WHY)

    def weights(self) -> tuple[np.ndarray, np.ndarray]:
        """``Q`` (15 x 15, the 12 states of eq. 36 then the 3 integrals) and ``R`` (4 x 4)."""
        q = np.zeros(15)
        for idx, w in ((_POS, self.q_position), (_VEL, self.q_velocity), (_ANG, self.q_angle),
                       (_RATE, self.q_rate), ((12, 13, 14), self.q_integral)):
            q[list(idx)] = w
        return np.diag(q), np.diag(np.asarray(self.r, dtype=float))


class LQRState(NamedTuple):
    """The integral ``int (p - p_ref) dt`` of the position error (world frame, m s)."""

    xi: tuple[Array, Array, Array]


@functools.lru_cache(maxsize=16)
def design(vehicle: Vehicle, gains: LQRGains) -> dict[str, np.ndarray]:
    """The LQR design of the module docstring: trim, linearisation, ``K``, ``P`` and the
    feed-forward map (read-only NumPy arrays; cached per vehicle and weights)."""
    import control

    from birotor.linearize import linearize

    lin = linearize(vehicle, "rigid")
    A, B = lin.A, lin.B
    C = np.zeros((3, 12))
    C[[0, 1, 2], list(_POS)] = 1.0
    Aa = np.block([[A, np.zeros((12, 3))], [C, np.zeros((3, 3))]])
    Ba = np.vstack([B, np.zeros((3, 4))])
    Q, R = gains.weights()
    K, P, _ = control.lqr(Aa, Ba, Q, R)
    # feed-forward: [A_va, B_vu; 0, B_qu] (dphi, dtheta, du1, du2) = (a_ff, 0)
    vel, ang = list(_VEL), [6, 8]
    M = np.zeros((4, 4))
    M[:3, :2] = A[np.ix_(vel, ang)]
    M[:3, 2:] = B[vel][:, :2]
    M[3, 2:] = B[9, :2]  # the pitch acceleration (eq. 22's M_y) stays zero
    ff = np.linalg.solve(M, np.vstack([np.eye(3), np.zeros((1, 3))]))  # (4, 3): a_ff -> increments
    out = {"K": np.array(K), "P": np.array(P), "x_trim": np.array(lin.x_trim),
           "u_trim": np.array(lin.u_trim), "ff": ff, "A": Aa, "B": Ba, "Q": Q, "R": R}
    for a in out.values():
        a.flags.writeable = False
    return out


@register("lqr")
class LQR(AbstractController):
    """LQR with position integral about the rigid body's hover trim (module docstring)."""

    gains_class = LQRGains
    #: the value ``z^T P z`` of the LQR cost-to-go at the step's error
    extra_info: ClassVar[tuple[str, ...]] = ("V",)
    _leaf_attrs: ClassVar[tuple[str, ...]] = ("_K", "_P", "_x_trim", "_u_trim", "_ff")

    def __init__(self, vehicle: Vehicle, gains: Any, dt: float, source: str | None = None) -> None:
        super().__init__(vehicle, gains, dt, source)
        try:
            d = design(vehicle, gains)
        except ConfigError as exc:
            raise ConfigError(f"{source or 'lqr'}: no LQR design: {exc}") from None
        except Exception as exc:  # noqa: BLE001 - python-control's Riccati failures, in one line
            raise ConfigError(f"{source or 'lqr'}: no LQR design for these weights: "
                              f"{type(exc).__name__}: {' '.join(str(exc).split())[:200]}") from None
        self._K, self._P = d["K"], d["P"]
        self._x_trim, self._u_trim, self._ff = d["x_trim"], d["u_trim"], d["ff"]

    def init(self, state: State, ref: RefSample) -> LQRState:
        z = jnp.zeros_like(state.x)
        return LQRState((z, z, z))

    def step(self, t: Array, s: State, ref: RefSample, cs: LQRState
             ) -> tuple[Inputs, LQRState, dict[str, Array]]:
        v = self.vehicle
        sp, cp = trig.sincos(ref.psi)

        def to_ref_yaw(a: Any) -> tuple[Array, Array, Array]:  # world -> frame of the yaw reference
            return (cp * a[0] + sp * a[1], -sp * a[0] + cp * a[1], a[2])

        ep = to_ref_yaw((s.x - ref.p[0], s.y - ref.p[1], s.z - ref.p[2]))
        ev = to_ref_yaw((s.x_dot - ref.v[0], s.y_dot - ref.v[1], s.z_dot - ref.v[2]))
        gam = (v.gamma_x, v.gamma_y, v.gamma_z)
        a_ff = to_ref_yaw(tuple(ref.a[i] + gam[i] * ref.v[i] / v.m for i in range(3)))
        ff = self._ff
        inc = [sum(ff[r, c] * a_ff[c] for c in range(3)) for r in range(4)]  # dphi, dtheta, du1, du2
        xt = self._x_trim
        phi_r, theta_r = xt[6] + inc[0], xt[8] + inc[1]
        xi = to_ref_yaw(cs.xi)
        zero = jnp.zeros_like(s.x)
        err = (ep[0], ev[0], ep[1], ev[1], ep[2], ev[2], s.phi - phi_r, s.phi_dot, s.theta - theta_r,
               s.theta_dot, s.psi - ref.psi, s.psi_dot - ref.psi_d, *xi)
        K, ut = self._K, self._u_trim
        base = (ut[0] + inc[2], ut[1] + inc[3], ut[2] + zero, ut[3] + zero)
        u = tuple(base[i] - sum(K[i, j] * err[j] for j in range(15)) for i in range(4))
        P = self._P

        def quad(idx: tuple[int, ...]) -> Array:
            return sum(P[i, j] * err[i] * err[j] for i in idx for j in idx)

        new = LQRState(tuple(cs.xi[i] + self.dt * (p - ref.p[i])
                             for i, p in enumerate((s.x, s.y, s.z))))
        info = {"phi_cmd": phi_r + zero, "theta_cmd": theta_r + zero, "V_phi": quad((6, 7)),
                "V_theta": quad((8, 9)), "V_psi": quad((10, 11)), "V": quad(tuple(range(15))),
                "singular": jnp.zeros_like(s.x, dtype=bool), "cmd_limited": jnp.zeros_like(s.x, dtype=bool)}
        return Inputs(*u), new, info
