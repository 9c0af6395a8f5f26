"""The plant interface: what the closed loop flies against.

A plant is an immutable pytree (its :class:`~birotor.vehicle.Vehicle` is the data, a batch of
plants is a plant whose vehicle holds arrays; its options are static) with pure methods, so
the simulator can ``jit``, ``scan`` and ``vmap`` it like the controllers:

* ``init(x0) -> plant_state``: the plant's own state (a pytree) from the 12 states of eq. (36);
* ``step(plant_state, actuators, t, dt, substeps) -> plant_state``: one control period with the
  actuators held (zero-order hold), integrated in ``substeps`` steps;
* ``observe(plant_state) -> State``: the 12 states the controller sees, in the conventions of
  :mod:`birotor.conventions` (Euler angles and Euler rates);
* ``fault(plant_state) -> int32``: 0, or a code of something the plant itself reports (a MuJoCo
  warning, gimbal lock); the run then ends with :attr:`~birotor.sim.Status.FAULT` and
  ``fault_reason(code)`` says why in one line.

Inside its loop the simulator calls ``step_active(..., active)``, which is ``step`` unless a
plant says otherwise: a plant on an external engine (MuJoCo, called from the loop through
XLA's FFI) skips the runs that have ended, whose result is discarded.

The plant's wrench is not part of the interface: the virtual inputs logged per step are the
forward map eq. (22) of the plant's vehicle (:attr:`birotor.dynamics.Wrench.inputs`).  Actuator
dynamics (motor and servo lags) will live inside a plant's state; wind and noise will enter as
inputs of ``step`` and ``observe``.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from birotor.conventions import Actuators, State
from birotor.vehicle import Vehicle

#: No fault.
NO_FAULT = 0


class External(NamedTuple):
    """An external load held over a control period: ``force`` in the world frame (N, ``(..., 3)``)
    and ``torque`` in the body frame (N m), and ``air``, the velocity of the air (world, m/s;
    ``None``: still air).

    Wind enters eq. (15) as the force ``gamma * w`` (:mod:`birotor.wind`), which ``force``
    holds, so a plant with no other drag needs nothing else; a plant with rotor and body drag
    (:attr:`~birotor.vehicle.Vehicle.rotor_drag`) takes them on the air-relative velocity
    ``v - air``.
    """

    force: Array
    torque: Array
    air: Array | None = None


class AbstractPlant(abc.ABC):
    """Base class of all plants (abstract-or-final: subclasses are final frozen dataclasses
    registered with :func:`plant_dataclass`; ``vehicle`` is their only data field)."""

    name: ClassVar[str]
    vehicle: Vehicle
    #: whether gradients flow through ``step`` (MuJoCo's C engine: no)
    differentiable: ClassVar[bool] = True
    #: the cost of one step relative to the paper's model (the simulator flies a run in segments
    #: of about the same wall time whatever the plant, so Ctrl-C stops it as soon)
    step_cost: ClassVar[float] = 1.0

    @abc.abstractmethod
    def init(self, x0: State) -> Any:
        """The plant state of a run starting at the paper state ``x0``."""

    @abc.abstractmethod
    def step(self, ps: Any, act: Actuators, t: Array, dt: float, substeps: int,
             ext: External | None = None) -> Any:
        """Advance one control period ``dt`` with ``act`` (and the external load ``ext``, if any)
        held, in ``substeps`` steps."""

    def step_active(self, ps: Any, act: Actuators, t: Array, dt: float, substeps: int,
                    active: Array, ext: External | None = None) -> Any:
        """:meth:`step` as the simulator's loop calls it: ``active`` (bool, one per run) is false
        for a run that has ended, whose result the loop discards.  The default steps every run
        (a JAX plant costs the same either way, and ``vmap`` computes every run); a plant whose
        step is an external engine skips the others."""
        return self.step(ps, act, t, dt, substeps, ext)

    @abc.abstractmethod
    def observe(self, ps: Any) -> State:
        """The 12 states of eq. (36) that the controller sees."""

    def actual(self, ps: Any, cmd: Actuators) -> Actuators:
        """The actuators' actual rotor speeds and tilts in the plant state ``ps``, before a step
        with the command ``cmd``: the command itself for ideal actuators (the default); a plant
        with actuator dynamics (:class:`~birotor.actuators.ActuatedPlant`) returns its motors'
        and servos' state."""
        return cmd

    def check(self, dt: float, substeps: int, source: str = "vehicle") -> None:  # noqa: B027
        """Refuse, before anything is compiled, a plant that cannot fly at this step
        (``dt / substeps``); raise :class:`~birotor.config.ConfigError` naming ``source``."""

    def fault(self, ps: Any) -> Array:
        """0, or a code the plant reports (ends the run with status ``fault``)."""
        return jnp.zeros((), dtype=jnp.int32)

    def fault_reason(self, code: int) -> str:
        """One line for a fault code of :meth:`fault`."""
        return f"the {self.name} plant reported fault {code}"

    def options(self) -> dict[str, Any]:
        """The plant's static options (recorded in ``run.json``; fields named ``_...`` are facts
        the plant derives from its vehicle, not options)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)  # type: ignore[arg-type]
                if f.name != "vehicle" and not f.name.startswith("_")}

    def replace_vehicle(self, vehicle: Vehicle) -> AbstractPlant:
        """The same plant with another (e.g. stacked) vehicle (its derived facts, the fields
        named ``_...``, derived again)."""
        derived = {f.name: None for f in dataclasses.fields(self)  # type: ignore[arg-type]
                   if f.name.startswith("_")}
        return dataclasses.replace(self, vehicle=vehicle, **derived)  # type: ignore[type-var]


PLANTS: dict[str, type[AbstractPlant]] = {}


def register_plant(name: str):
    """Class decorator: a frozen dataclass plant registered by ``name`` and as a JAX pytree
    (``vehicle`` the data, every other field static)."""

    def deco(cls: type[AbstractPlant]) -> type[AbstractPlant]:
        cls.name = name
        meta = [f.name for f in dataclasses.fields(cls) if f.name != "vehicle"]  # type: ignore[arg-type]
        jax.tree_util.register_dataclass(cls, data_fields=["vehicle"], meta_fields=meta)
        PLANTS[name] = cls
        return cls

    return deco
