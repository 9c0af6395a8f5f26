"""Fixed-step integration over pytrees (the classical fourth-order Runge-Kutta method).

Every plant integrates with :func:`rk4`: the state may be any pytree of arrays (the paper's
:class:`~birotor.conventions.State` tuple of scalars, or the rigid body's position, velocity,
quaternion and body rates), so one integrator serves every plant, single runs and batches.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

import jax

Y = TypeVar("Y")


def rk4(f: Callable[[Y], Y], y: Y, h: float, n: int = 1, project: Callable[[Y], Y] | None = None) -> Y:
    """``n`` classical RK4 steps of size ``h`` of ``y' = f(y)`` (``f`` autonomous over the step:
    inputs are held, a zero-order hold).

    .. math::

        k_1 = f(y),\\; k_2 = f(y + \\tfrac{h}{2} k_1),\\; k_3 = f(y + \\tfrac{h}{2} k_2),\\;
        k_4 = f(y + h k_3),\\quad y \\leftarrow y + \\tfrac{h}{6}(k_1 + 2 k_2 + 2 k_3 + k_4)

    ``project`` (optional) maps each new ``y`` back onto its manifold (a unit quaternion).
    The local error is ``O(h^5)``, the global ``O(h^4)`` (``tests/test_dynamics.py`` checks the
    order).  ``n`` is unrolled (a Python loop): keep it small.
    """
    tm = jax.tree_util.tree_map
    half, sixth = 0.5 * h, h / 6.0
    for _ in range(n):
        k1 = f(y)
        k2 = f(tm(lambda a, b: a + half * b, y, k1))
        k3 = f(tm(lambda a, b: a + half * b, y, k2))
        k4 = f(tm(lambda a, b: a + h * b, y, k3))
        y = tm(lambda a, b1, b2, b3, b4: a + sixth * (b1 + 2.0 * b2 + 2.0 * b3 + b4), y, k1, k2, k3, k4)
        if project is not None:
            y = project(y)
    return y
