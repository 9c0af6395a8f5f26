"""FL: feedback linearization on all six loops (eq. 56-61 for position and attitude).

The paper gives no gains for it.  They are chosen so that every FL loop has closed-loop poles
that the paper's own gains give the same loop in one of the other two methods:

* position ``(x, y, z)``: Table 2's PD gains ``kP = (2, 2, 2)``, ``kD = (2, 2, 3)`` - the outer
  loop of CBFL is already feedback linearization (poles ``-1 +- 1j`` in x, y; ``-1, -2`` in z);
* attitude ``(phi, theta, psi)``: the PD gains equivalent to Table 2's backstepping gains,
  ``kP = 1 + c1 c2``, ``kD = c1 + c2`` with ``(c1, c2) = (4, 4), (3, 3), (4, 4)``:
  ``kP = (17, 10, 17)``, ``kD = (8, 6, 8)`` (poles ``-4 +- 1j``, ``-3 +- 1j``, ``-4 +- 1j``).

So FL pairs CBFL's outer loop with BS's inner loop; the three methods differ only in gains.
"""

from __future__ import annotations

import dataclasses

from birotor.controllers.base import register, register_gains
from birotor.controllers.cascade import (
    KI_WHY,
    PD_WHY,
    Cascade,
    CascadeController,
    FLLaw,
    LoopOptions,
    gain_param,
)
from birotor.controllers.laws import GAIN_MAX, check_hurwitz

F3 = tuple[float, float, float]


@register_gains
@dataclasses.dataclass(frozen=True)
class FLGains(LoopOptions):
    """PD(+I) gains of eq. (57) for position (``kp, kd, ki``) and attitude (``*_att``)."""

    kp: F3 = gain_param((2.0, 2.0, 2.0), ge=-GAIN_MAX, why=PD_WHY)
    kd: F3 = gain_param((2.0, 2.0, 3.0), ge=-GAIN_MAX, why=PD_WHY)
    ki: F3 = gain_param((0.0, 0.0, 0.0), ge=0, why=KI_WHY)
    kp_att: F3 = gain_param((17.0, 10.0, 17.0), ge=-GAIN_MAX, why=PD_WHY)
    kd_att: F3 = gain_param((8.0, 6.0, 8.0), ge=-GAIN_MAX, why=PD_WHY)
    ki_att: F3 = gain_param((0.0, 0.0, 0.0), ge=0, why=KI_WHY)

    def validate(self, source: str) -> None:
        """Eq. (61) per axis: a rule across ``kp``, ``kd``, ``ki`` (ranges are on the fields)."""
        check_hurwitz(source, self.kp, self.kd, self.ki)
        check_hurwitz(source, self.kp_att, self.kd_att, self.ki_att, axes=("phi", "theta", "psi"),
                      suffix="_att")


@register("fl")
class FeedbackLinearization(CascadeController):
    """Feedback-linearization tracking controller on position and attitude (section 4.3)."""

    gains_class = FLGains

    def cascade(self) -> Cascade:
        g = self.gains
        return Cascade(outer=FLLaw.axes(g.kp, g.kd, g.ki), inner=FLLaw.axes(g.kp_att, g.kd_att, g.ki_att))
