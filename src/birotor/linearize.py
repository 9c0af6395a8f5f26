"""Linearisation of a plant with the allocation about a trim: ``x' = A dx + B du``.

The model linearised is the continuous-time ``x' = f(x, u)`` in the 12 paper states of
eq. (36), with ``u`` the virtual inputs ``(u1, u2, u3, u4)`` of eq. (22), turned into actuators
by the nominal allocation eq. (32)-(35) (:func:`birotor.allocation.actuators_from_inputs`) and
into the plant's wrench by eq. (11)-(25) (:func:`birotor.dynamics.actuator_wrench`):

.. math::

    A = \\frac{\\partial f}{\\partial x}(x^*, u^*), \\qquad
    B = \\frac{\\partial f}{\\partial u}(x^*, u^*),

both by ``jax.jacfwd`` (exact to round-off), at the trim ``(x*, u*)`` of :mod:`birotor.trim`.

* ``paper``: ``f`` is eq. (29), :func:`birotor.dynamics.derivative_from_wrench`.
* ``rigid``: the exact rigid body (:meth:`birotor.plants.RigidPlant.derivative`), whose state is
  the body ``(p, v, q, omega)``; the paper-state derivative is the tangent map of the
  conversion body -> paper states along the body's motion,
  ``x' = d/dt paper_state_from_body(body(t))`` = ``jax.jvp(paper_state_from_body, (body,),
  (body',))``, with ``body = body_from_paper_state(x)`` (quaternion from the Euler angles,
  body rates from the Euler rates).  Away from the level attitude this differs from the paper's
  model at first order in the rates (``docs/conventions.md`` section 5).

The controllability rank is that of python-control's ``ctrb(A, B)``, computed after scaling
each state and input (below), with NumPy's ``matrix_rank`` at the tolerance
:data:`RANK_TOL` relative to the largest singular value.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from birotor.allocation import actuators_from_inputs
from birotor.config import ConfigError, shorten
from birotor.conventions import Inputs, state_from_array, state_to_array
from birotor.dynamics import actuator_wrench, derivative_from_wrench
from birotor.trim import Trim, trim
from birotor.vehicle import Vehicle

#: Plants that can be linearised (JAX plants; MuJoCo is not differentiable here).
LINEAR_PLANTS: tuple[str, ...] = ("paper", "rigid")
#: Relative tolerance of the controllability rank (singular values below it times the largest).
RANK_TOL = 1e-9


def plant_rhs(plant: str, v: Vehicle) -> Any:
    """``f(x, u) -> x'``: the paper-state derivative ``(12,)`` of ``plant`` for the state
    ``x (12,)`` and the virtual inputs ``u (4,)`` through the nominal allocation (eq. 32-35)."""
    if plant not in LINEAR_PLANTS:
        raise ConfigError(f"linearize: plant {shorten(plant)} cannot be linearised; choose from "
                          f"{', '.join(LINEAR_PLANTS)} (MuJoCo's C engine has no derivatives here)")

    def wrench(u: Any) -> Any:
        return actuator_wrench(actuators_from_inputs(Inputs(*(u[i] for i in range(4))), v), v)

    if plant == "paper":
        def f(x: Any, u: Any) -> Any:
            return state_to_array(derivative_from_wrench(state_from_array(x), wrench(u), v))  # eq. (29)
        return f

    from birotor.plants.rigid import RigidPlant, body_from_paper_state, paper_state_from_body

    rigid = RigidPlant(v)

    def f(x: Any, u: Any) -> Any:
        s = state_from_array(x)
        body, psi = body_from_paper_state(s)
        act = actuators_from_inputs(Inputs(*(u[i] for i in range(4))), v)
        body_dot = rigid.derivative(body, actuator_wrench(act, v), jnp.zeros(3), None, act)  # drag too
        # the yaw state's rate is psi_dot itself (body rates were built from the Euler rates)
        _, x_dot = jax.jvp(lambda b, p: state_to_array(paper_state_from_body(b, p)), (body, psi),
                           (body_dot, s.psi_dot))
        return x_dot

    return f


@functools.lru_cache(maxsize=32)
def _jacobians(plant: str, v: Vehicle) -> Any:
    """``(x, u) -> (A, B)``, jitted once per plant and vehicle (the rigid one compiles in
    seconds)."""
    return jax.jit(jax.jacfwd(plant_rhs(plant, v), argnums=(0, 1)))


@dataclasses.dataclass(frozen=True, eq=False)
class Linearization:
    """``x' = A (x - x_trim) + B (u - u_trim)`` about a trim (SI units, radians).

    Attributes
    ----------
    A, B : ``(12, 12)`` and ``(12, 4)``; states in the order of eq. (36), inputs ``u1..u4``.
    x_trim, u_trim : the trim's state ``(12,)`` and virtual inputs ``(4,)``.
    eigenvalues : of ``A`` (complex, sorted by real part, then imaginary part).
    rank : controllability rank of ``(A, B)`` (12 = controllable).
    trim : the :class:`~birotor.trim.Trim` linearised about.
    """

    A: np.ndarray
    B: np.ndarray
    x_trim: np.ndarray
    u_trim: np.ndarray
    eigenvalues: np.ndarray
    rank: int
    trim: Trim

    @property
    def plant(self) -> str:
        return self.trim.plant


def controllability_rank(A: np.ndarray, B: np.ndarray, tol: float = RANK_TOL) -> int:
    """Rank of python-control's ``ctrb(A, B)`` (``[B, AB, ..., A^{n-1} B]``) at the relative
    tolerance ``tol``.  The states and inputs are first scaled so that every row of ``A`` and
    ``B`` together, and every column of ``B``, has unit largest entry (a change of units, which
    leaves the rank unchanged but keeps the powers of ``A`` from spanning dozens of decades)."""
    import control

    d = np.max(np.abs(np.hstack([A, B])), axis=1)
    d = np.where(d > 0, d, 1.0)
    Ts = np.diag(1.0 / d)
    As, Bs = Ts @ A @ np.linalg.inv(Ts), Ts @ B
    e = np.max(np.abs(Bs), axis=0)
    Bs = Bs / np.where(e > 0, e, 1.0)
    C = np.asarray(control.ctrb(As, Bs))
    s = np.linalg.svd(C, compute_uv=False)
    return int(np.sum(s > tol * s[0])) if s.size and s[0] > 0 else 0


def linearize(vehicle: Vehicle | Any, plant: str | None = None, velocity: Any = (0.0, 0.0, 0.0),
              at: Trim | None = None) -> Linearization:
    """The linearisation of ``plant`` (``paper`` or ``rigid``; default ``paper``) of ``vehicle``
    (or a plant) about its trim at ``velocity`` (default hover), or about the trim ``at``.

    Raises :class:`~birotor.config.ConfigError` for a plant that cannot be linearised and
    :class:`~birotor.trim.TrimError` where there is no trim.
    """
    from birotor.plants import AbstractPlant

    if isinstance(vehicle, AbstractPlant):
        plant, vehicle = vehicle.name, vehicle.vehicle
    plant = "paper" if plant is None else plant
    plant_rhs(plant, vehicle)  # refuses an unknown plant before trimming
    t = trim(vehicle, plant, velocity) if at is None else at
    with jax.enable_x64(True):
        x = jnp.asarray(t.state, dtype=jnp.float64)
        u = jnp.asarray(t.inputs, dtype=jnp.float64)
        A, B = _jacobians(plant, vehicle)(x, u)
        A, B = np.array(A), np.array(B)
    eig = np.linalg.eigvals(A)
    eig = eig[np.lexsort((eig.imag, eig.real))]
    return Linearization(A, B, np.asarray(t.state), np.asarray(t.inputs), eig,
                         controllability_rank(A, B), t)


__all__ = ["LINEAR_PLANTS", "RANK_TOL", "Linearization", "controllability_rank", "linearize", "plant_rhs"]
