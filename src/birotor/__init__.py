"""birotor: modelling, nonlinear control and simulation of tilt-rotor bicopters.

Public API (everything else is internal).  The names are loaded on first use (PEP 562), so
``import birotor`` and the command line's ``--help`` or a refused argument do not wait for JAX:
``birotor.simulate`` imports the simulator the first time it is read.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING, Any

from birotor import _compat  # noqa: F401 - first: JAX and MuJoCo within the supported versions (one line)

#: public name -> the module that defines it
_WHERE: dict[str, str] = {
    "ConfigError": "birotor.config",
    **{n: "birotor.controllers" for n in ("CONTROLLERS", "AbstractController", "make_controller",
                                          "register", "stack_controllers")},
    **{n: "birotor.conventions" for n in ("Actuators", "Inputs", "State", "StateIndex")},
    **{n: "birotor.plants" for n in ("PLANTS", "AbstractPlant", "make_plant", "register_plant")},
    **{n: "birotor.references" for n in ("Circle", "FigureEight", "Hover", "Paraboloid", "Waypoints",
                                         "load_waypoints", "make_reference", "waypoints_from_arrays")},
    **{n: "birotor.sim" for n in ("Result", "SimConfig", "Status", "make_flight", "simulate",
                                  "simulate_batch", "stack_vehicles")},
    **{n: "birotor.vehicle" for n in ("Vehicle", "load_vehicle", "paper_vehicle")},
    **{n: "birotor.rundata" for n in ("load_run", "load_study", "load_tuning")},
}

try:
    __version__ = version("birotor")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0"


def __getattr__(name: str) -> Any:
    where = _WHERE.get(name)
    if where is None:
        try:  # a submodule (birotor.trig, birotor.sensors, ...)
            return importlib.import_module(f"birotor.{name}")
        except ModuleNotFoundError as e:
            if e.name != f"birotor.{name}":
                raise
            raise AttributeError(f"module 'birotor' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(where), name)
    globals()[name] = value  # the next read is a plain attribute
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_WHERE])


if TYPE_CHECKING:  # the names as type checkers and editors see them
    from birotor.config import ConfigError
    from birotor.controllers import (
        CONTROLLERS,
        AbstractController,
        make_controller,
        register,
        stack_controllers,
    )
    from birotor.conventions import Actuators, Inputs, State, StateIndex
    from birotor.plants import PLANTS, AbstractPlant, make_plant, register_plant
    from birotor.references import (
        Circle,
        FigureEight,
        Hover,
        Paraboloid,
        Waypoints,
        load_waypoints,
        make_reference,
        waypoints_from_arrays,
    )
    from birotor.rundata import load_run, load_study, load_tuning
    from birotor.sim import Result, SimConfig, Status, make_flight, simulate, simulate_batch, stack_vehicles
    from birotor.vehicle import Vehicle, load_vehicle, paper_vehicle

__all__ = [
    "Actuators", "AbstractController", "AbstractPlant", "CONTROLLERS", "Circle", "ConfigError", "FigureEight",
    "Hover", "Inputs", "Paraboloid", "Result", "SimConfig", "State", "StateIndex", "Status",
    "Vehicle", "Waypoints", "load_run", "load_study", "load_tuning", "load_vehicle", "load_waypoints",
    "make_controller",
    "make_plant", "make_reference", "paper_vehicle", "PLANTS", "register", "register_plant",
    "make_flight", "simulate", "simulate_batch", "stack_controllers",
    "stack_vehicles", "waypoints_from_arrays", "__version__",
]
