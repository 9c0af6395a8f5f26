"""CBFL: combined backstepping and feedback linearization, section 4 of the paper.

Outer loop by feedback linearization (eq. 57, 62-64) with the PD(+I) gains of Table 3; inner
loop by backstepping (eq. 65-88) with ``c7..c12`` of Table 3.  The shared machinery and the
decisions (a)-(d) on what the paper leaves open are in :mod:`birotor.controllers.cascade`.
"""

from __future__ import annotations

import dataclasses

from birotor.controllers.base import register
from birotor.controllers.cascade import CascadeController, Law, LoopOptions, bs_laws, fl_laws
from birotor.controllers.laws import check_hurwitz, check_positive

F3 = tuple[float, float, float]


@dataclasses.dataclass(frozen=True)
class CBFLGains(LoopOptions):
    """Gains of Table 3 (defaults).

    ``kp, kd, ki`` per axis ``(x, y, z)`` (eq. 57, 62-64); ``c = (c7, ..., c12)`` of eq. (84),
    (86), (88).  Table 3 prints six integral gains for three axes (errata E9).
    """

    kp: F3 = (2.0, 2.0, 2.0)
    kd: F3 = (2.0, 2.0, 3.0)
    ki: F3 = (0.0, 0.0, 0.0)
    c: tuple[float, float, float, float, float, float] = (5.0, 6.0, 5.0, 6.0, 5.0, 6.0)

    def validate(self, source: str) -> None:
        check_hurwitz(source, self.kp, self.kd, self.ki)
        check_positive(source, self.c, "c")
        self.check_options(source)


@register("cbfl")
class CBFL(CascadeController):
    """Combined backstepping / feedback-linearization tracking controller (section 4.2)."""

    gains_class = CBFLGains

    @property
    def outer_laws(self) -> tuple[Law, Law, Law]:
        return fl_laws(self.gains.kp, self.gains.kd, self.gains.ki)  # type: ignore[return-value]

    @property
    def inner_laws(self) -> tuple[Law, Law, Law]:
        return bs_laws(self.gains.c[:6])  # type: ignore[return-value]
