"""BS: backstepping on all six loops (eq. 65-82 applied to position and attitude).

Gains of Table 2: ``[c1, ..., c12] = [Q, K, Q, K, H, H, 4, 4, H, H, c11, c12]`` with ``H = 3``,
``K = 2``, ``Q = 0.5``.  Table 2 lists only ten of the twelve gains; the yaw pair is taken equal
to the roll pair, ``(c11, c12) = (4, 4)``: yaw is, like roll, driven by a torque input through
an inertia of the same size (``Iz = 1.135`` against ``Ix = 1.161``), so the same gains give it
the same closed-loop poles.
"""

from __future__ import annotations

import dataclasses

from birotor.controllers.base import register, register_gains
from birotor.controllers.cascade import BS_WHY, BSLaw, Cascade, CascadeController, LoopOptions, gain_param

H, K, Q = 3.0, 2.0, 0.5


@register_gains
@dataclasses.dataclass(frozen=True)
class BSGains(LoopOptions):
    """``c = (c1, ..., c12)``: pairs for ``x, y, z, phi, theta, psi`` (eq. 67, 72, 74)."""

    c: tuple[float, float, float, float, float, float, float, float, float, float, float, float] = (
        gain_param((Q, K, Q, K, H, H, 4.0, 4.0, H, H, 4.0, 4.0), gt=0, why=BS_WHY))


@register("bs")
class Backstepping(CascadeController):
    """Backstepping tracking controller on position and attitude (section 4.4)."""

    gains_class = BSGains

    def cascade(self) -> Cascade:
        g = self.gains
        return Cascade(outer=BSLaw.axes(g.c[:6]), inner=BSLaw.axes(g.c[6:]))
