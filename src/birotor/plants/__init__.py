"""Plants: what the closed loop flies against (:class:`AbstractPlant`, registry by name).

* ``paper`` (:class:`PaperPlant`): the paper's model, eq. (29), RK4 (the default);
* ``rigid`` (:class:`RigidPlant`): an exact rigid body with quaternion attitude and body rates;
* ``mujoco`` (:class:`MujocoPlant`): MuJoCo's multibody engine on a model generated from the
  vehicle (:mod:`birotor.plants.mjcf`), the independent check the paper made with ADAMS.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any

from birotor.catalog import PLANT_NAMES
from birotor.config import ConfigError, shorten, suggest
from birotor.plants.base import NO_FAULT, PLANTS, AbstractPlant, External, register_plant
from birotor.plants.paper import PaperPlant
from birotor.plants.rigid import RigidPlant
from birotor.vehicle import Vehicle


def make_plant(name: str, vehicle: Vehicle, options: dict[str, Any] | None = None,
               source: str = "plant") -> AbstractPlant:
    """Build a registered plant by name for ``vehicle`` with its options (strictly checked)."""
    _load(name)
    if not isinstance(name, str) or name not in PLANTS:
        # the names of every plant, loaded or not (the MuJoCo plant registers when first used)
        known = [*PLANT_NAMES, *(n for n in PLANTS if n not in PLANT_NAMES)]
        raise ConfigError(f"{source}: unknown plant {shorten(name)}{suggest(name, known)}; choose "
                          f"from {', '.join(known)}")
    if not isinstance(vehicle, Vehicle):
        raise ConfigError(f"{source}: the plant's vehicle must be a Vehicle, got {shorten(vehicle)}")
    opts = dict(options or {})
    if "vehicle" in opts:
        raise ConfigError(f"{source}: 'vehicle' is not a plant option (the plant flies the run's "
                          "vehicle)")
    cls = PLANTS[name]
    hints = typing.get_type_hints(cls)
    valid = [f.name for f in dataclasses.fields(cls)  # type: ignore[arg-type]
             if f.name != "vehicle" and not f.name.startswith("_")]
    for key, value in opts.items():
        if key not in valid:
            raise ConfigError(f"{source}: unknown key {shorten(key)}{suggest(key, valid)} for the "
                              f"{name} plant; valid keys: {', '.join(valid) or 'none'}")
        if hints[key] is bool and not isinstance(value, bool):
            raise ConfigError(f"{source}: '{key}' must be true or false, got {shorten(value)}")
    return cls(vehicle, **opts)  # type: ignore[call-arg]


def as_plant(plant: Any, default: Vehicle, what: str = "plant") -> AbstractPlant:
    """A plant from what a library user hands :func:`~birotor.sim.simulate`: ``None`` (the
    paper plant of ``default``), a :class:`Vehicle` (its paper plant) or a plant."""
    if plant is None:
        return PaperPlant(default)
    if isinstance(plant, Vehicle):
        return PaperPlant(plant)
    if isinstance(plant, AbstractPlant):
        if not isinstance(plant.vehicle, Vehicle):
            raise ConfigError(f"{what}: the plant's vehicle must be a Vehicle, got "
                              f"{shorten(plant.vehicle)}")
        return plant
    raise ConfigError(f"{what} must be a Vehicle or a plant (make_plant), got {shorten(plant)}")


def _load(name: Any) -> None:
    """Import the MuJoCo plant on first use (MuJoCo loads only when asked for)."""
    if name == "mujoco" and "mujoco" not in PLANTS:
        import birotor.plants.mujoco_plant  # noqa: F401


__all__ = ["NO_FAULT", "PLANTS", "PLANT_NAMES", "AbstractPlant", "External", "PaperPlant", "RigidPlant",
           "as_plant", "make_plant", "register_plant"]
