"""Frames, sign conventions, units and the order of states and inputs.

This is the one place where they are written down (``docs/conventions.md`` repeats it for
readers).  Everything is SI and radians.

Frames
------
* Inertial frame G: ``X_G`` east/forward, ``Y_G`` left, ``Z_G`` **up**.  Gravity is
  ``-g`` along ``Z_G`` (eq. 14).
* Body frame B: origin at the centre of mass, ``x_B`` forward, ``y_B`` left (towards
  rotor 1), ``z_B`` up, along the un-tilted thrust.  ``R_B^G = Rz(psi) Ry(theta) Rx(phi)``
  (eq. 1, Z-Y-X Euler angles, with the corrected (2,2) entry, see ``docs/errata.md``).
* Tilt frames T1, T2: the body frame rotated about ``y_B`` by the tilt angle ``tilt_i``
  (eq. 2, 3).  A positive tilt turns the thrust towards ``+x_B``.
* Rotor 1 sits at ``(x_c, +l, z_c)`` and rotor 2 at ``(x_c, -l, z_c)`` in B (eq. 21 with the
  sign of the vertical offset that makes eq. 22 hold, see ``docs/errata.md``).  Rotor 1 spins
  about ``+z_T1``, rotor 2 about ``-z_T2``.

Attitude of the exact plants
----------------------------
The plants ``rigid`` and ``mujoco`` carry the attitude as a unit quaternion ``(w, x, y, z)``
(scalar first, as MuJoCo) rotating body vectors into G, ``R(q) = R_B^G`` above, and the body
angular velocity ``(p, q, r)`` in B.  They hand the controller the 12 states below: the Z-Y-X
Euler angles of ``q`` (with a continuous yaw) and the Euler rates from ``(p, q, r)``
(:mod:`birotor.attitude`, which implements the conversions once).

Model assumption (eq. 9)
------------------------
The body angular velocity is taken equal to the Euler-angle rates,
``omega_B = (phi_dot, theta_dot, psi_dot)``.  This is the paper's model: it is exact only
near level attitude, and we keep it because every controller of the paper is built on it.

State order (eq. 36)
--------------------
=====  ============  =====  ======  ========
index  symbol        unit   frame   equation
=====  ============  =====  ======  ========
0      x             m      G       (17)
1      x_dot         m/s    G       (17)
2      y             m      G       (17)
3      y_dot         m/s    G       (17)
4      z             m      G       (17)
5      z_dot         m/s    G       (17)
6      phi (roll)    rad    G->B    (1)
7      phi_dot       rad/s  B       (9), (29)
8      theta (pitch) rad    G->B    (1)
9      theta_dot     rad/s  B       (9), (29)
10     psi (yaw)     rad    G->B    (1)
11     psi_dot       rad/s  B       (9), (29)
=====  ============  =====  ======  ========

Virtual inputs (eq. 22, 31)
---------------------------
=====  ======  =====  =====================================================
index  symbol  unit   meaning
=====  ======  =====  =====================================================
0      u1      N      total thrust along ``x_B`` (from the tilts)
1      u2      N      total thrust along ``z_B``
2      u3      N m    torque about ``z_B`` (yaw)
3      u4      N m    torque about ``x_B`` (roll)
=====  ======  =====  =====================================================

The pitch torque is not an independent input: ``M_y = z_c u1 - x_c u2`` (eq. 22).

Actuators (eq. 11, 18, 24, 25)
------------------------------
``omega1, omega2`` rotor speeds in rad/s (magnitudes, both non-negative) and ``tilt1, tilt2``
tilt angles in rad.
"""

from __future__ import annotations

from enum import IntEnum
from typing import NamedTuple

from jax import Array


class StateIndex(IntEnum):
    """Index of each state in the 12-vector of eq. (36)."""

    X = 0
    X_DOT = 1
    Y = 2
    Y_DOT = 3
    Z = 4
    Z_DOT = 5
    PHI = 6
    PHI_DOT = 7
    THETA = 8
    THETA_DOT = 9
    PSI = 10
    PSI_DOT = 11


STATE_NAMES: tuple[str, ...] = (
    "x", "x_dot", "y", "y_dot", "z", "z_dot",
    "phi", "phi_dot", "theta", "theta_dot", "psi", "psi_dot",
)
STATE_UNITS: tuple[str, ...] = (
    "m", "m/s", "m", "m/s", "m", "m/s", "rad", "rad/s", "rad", "rad/s", "rad", "rad/s",
)
INPUT_NAMES: tuple[str, ...] = ("u1", "u2", "u3", "u4")
INPUT_UNITS: tuple[str, ...] = ("N", "N", "N m", "N m")
ACTUATOR_NAMES: tuple[str, ...] = ("omega1", "omega2", "tilt1", "tilt2")
ACTUATOR_UNITS: tuple[str, ...] = ("rad/s", "rad/s", "rad", "rad")
#: The actuators' actual values (what the motors and servos reached, behind the commands
#: :data:`ACTUATOR_NAMES` when the ``[actuators]`` table gives them dynamics; equal otherwise).
ACTUAL_NAMES: tuple[str, ...] = tuple(f"{n}_actual" for n in ACTUATOR_NAMES)
N_STATES = 12
N_INPUTS = 4


class State(NamedTuple):
    """The 12 states of eq. (36), each an array of any (common) shape ``(...)``.

    Keeping the state as a tuple of arrays (a pytree) instead of one stacked ``(..., 12)``
    array lets XLA keep every component in registers inside the simulation loop; the same
    code serves a scalar run and a batch, since every operation is elementwise.
    """

    x: Array
    x_dot: Array
    y: Array
    y_dot: Array
    z: Array
    z_dot: Array
    phi: Array
    phi_dot: Array
    theta: Array
    theta_dot: Array
    psi: Array
    psi_dot: Array


class Inputs(NamedTuple):
    """Virtual inputs ``(u1, u2, u3, u4)`` of eq. (22)/(31)."""

    u1: Array
    u2: Array
    u3: Array
    u4: Array


class Actuators(NamedTuple):
    """Rotor speeds (rad/s) and tilt angles (rad) of the two rotors."""

    omega1: Array
    omega2: Array
    tilt1: Array
    tilt2: Array


def state_from_array(a: Array) -> State:
    """Split an array of shape ``(..., 12)`` into a :class:`State`."""
    return State(*(a[..., i] for i in range(N_STATES)))


def state_to_array(s: State) -> Array:
    """Stack a :class:`State` into an array of shape ``(..., 12)``."""
    import jax.numpy as jnp

    return jnp.stack(tuple(s), axis=-1)
