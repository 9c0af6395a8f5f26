"""CBFL: combined backstepping and feedback linearization, section 4 of the paper.

Outer loop by feedback linearization (eq. 57, 62-64) with the PD(+I) gains of Table 3; inner
loop by backstepping (eq. 65-88) with ``c7..c12`` of Table 3.  The shared machinery and the
decisions (a)-(d) on what the paper leaves open are in :mod:`birotor.controllers.cascade`.
"""

from __future__ import annotations

import dataclasses

from birotor.controllers.base import register, register_gains
from birotor.controllers.cascade import (
    BS_WHY,
    KI_WHY,
    PD_WHY,
    BSLaw,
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
class CBFLGains(LoopOptions):
    """Gains of Table 3 (defaults).

    ``kp, kd, ki`` per axis ``(x, y, z)`` (eq. 57, 62-64); ``c = (c7, ..., c12)`` of eq. (84),
    (86), (88).  Table 3 prints six integral gains for three axes (errata E9).
    """

    kp: F3 = gain_param((2.0, 2.0, 2.0), ge=-GAIN_MAX, why=PD_WHY)
    kd: F3 = gain_param((2.0, 2.0, 3.0), ge=-GAIN_MAX, why=PD_WHY)
    ki: F3 = gain_param((0.0, 0.0, 0.0), ge=0, why=KI_WHY)
    c: tuple[float, float, float, float, float, float] = gain_param(
        (5.0, 6.0, 5.0, 6.0, 5.0, 6.0), gt=0, why=BS_WHY)

    def validate(self, source: str) -> None:
        """Eq. (61) per axis: a rule across ``kp``, ``kd``, ``ki`` (ranges are on the fields)."""
        check_hurwitz(source, self.kp, self.kd, self.ki)


@register("cbfl")
class CBFL(CascadeController):
    """Combined backstepping / feedback-linearization tracking controller (section 4.2)."""

    gains_class = CBFLGains

    def cascade(self) -> Cascade:
        g = self.gains
        return Cascade(outer=FLLaw.axes(g.kp, g.kd, g.ki), inner=BSLaw.axes(g.c))
