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
from birotor.plants.base import AbstractPlant, External, register_plant
from birotor.vehicle import Vehicle


@register_plant("paper")
@dataclasses.dataclass(frozen=True)
class PaperPlant(AbstractPlant):
    """The model of the paper, eq. (11)-(29), with the corrections of ``docs/errata.md``."""

    vehicle: Vehicle

    def init(self, x0: State) -> State:
        return x0

    def check(self, dt: float, substeps: int, source: str = "vehicle") -> None:
        """Refuse a vehicle with rotor or body drag: the paper's model has neither (eq. 15 and
        26 are its only aerodynamic friction), and leaving them out would be silent."""
        if self.vehicle.has_drag:
            from birotor.config import ConfigError

            raise ConfigError(f"{source}: the paper's model has no rotor or body drag, and the vehicle "
                              f"has some (rotor_drag = {self.vehicle.rotor_drag!r}, body_drag_x = "
                              f"{self.vehicle.body_drag_x!r}, ...): fly the rigid or mujoco plant "
                              "(plant.name = \"rigid\"), or set them to 0")

    def step(self, ps: State, act: Actuators, t: Array, dt: float, substeps: int,
             ext: External | None = None) -> State:
        v = self.vehicle
        w = actuator_wrench(act, v)  # eq. (11)-(25), held over the period
        if ext is None:
            return rk4(lambda x: derivative_from_wrench(x, w, v), ps, dt / substeps, substeps)  # eq. (29)
        f = ext.force / v.m
        w = w._replace(Mx=w.Mx + ext.torque[..., 0], My=w.My + ext.torque[..., 1],
                       Mz=w.Mz + ext.torque[..., 2])  # the body torque in eq. (27)

        def rhs(x: State) -> State:  # eq. (29) with the external force in eq. (17)
            d = derivative_from_wrench(x, w, v)
            return d._replace(x_dot=d.x_dot + f[..., 0], y_dot=d.y_dot + f[..., 1],
                              z_dot=d.z_dot + f[..., 2])
        return rk4(rhs, ps, dt / substeps, substeps)

    def observe(self, ps: State) -> State:
        return ps
