"""The paper's model as a plant: eq. (29) (eq. 17 and 27) integrated by RK4.

Its state is the 12-state :class:`~birotor.conventions.State` itself, a tuple of scalars that
XLA keeps in registers; body rates are taken equal to the Euler rates (eq. 9).
"""

from __future__ import annotations

import dataclasses

from jax import Array

from birotor.conventions import Actuators, State
from birotor.dynamics import actuator_wrench, derivative_from_wrench
from birotor.integrate import rk4
from birotor.plants.base import AbstractPlant, register_plant
from birotor.vehicle import Vehicle


@register_plant("paper")
@dataclasses.dataclass(frozen=True)
class PaperPlant(AbstractPlant):
    """The model of the paper, eq. (11)-(29), with the corrections of ``docs/errata.md``."""

    vehicle: Vehicle

    def init(self, x0: State) -> State:
        return x0

    def step(self, ps: State, act: Actuators, t: Array, dt: float, substeps: int) -> State:
        v = self.vehicle
        w = actuator_wrench(act, v)  # eq. (11)-(25), held over the period
        return rk4(lambda x: derivative_from_wrench(x, w, v), ps, dt / substeps, substeps)  # eq. (29)

    def observe(self, ps: State) -> State:
        return ps
