"""birotor: modelling, nonlinear control and simulation of tilt-rotor bicopters.

Public API (everything else is internal):
"""

from importlib.metadata import PackageNotFoundError, version

from birotor import _compat  # noqa: F401 - first: JAX and MuJoCo within the supported versions (one line)
from birotor.config import ConfigError
from birotor.controllers import CONTROLLERS, AbstractController, make_controller, register, stack_controllers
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
from birotor.sim import Result, SimConfig, Status, make_flight, simulate, simulate_batch, stack_vehicles
from birotor.vehicle import Vehicle, load_vehicle, paper_vehicle

try:
    __version__ = version("birotor")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0"

__all__ = [
    "Actuators", "AbstractController", "AbstractPlant", "CONTROLLERS", "Circle", "ConfigError", "FigureEight",
    "Hover", "Inputs", "Paraboloid", "Result", "SimConfig", "State", "StateIndex", "Status",
    "Vehicle", "Waypoints", "load_vehicle", "load_waypoints", "make_controller",
    "make_plant", "make_reference", "paper_vehicle", "PLANTS", "register", "register_plant",
    "make_flight", "simulate", "simulate_batch", "stack_controllers",
    "stack_vehicles", "waypoints_from_arrays", "__version__",
]
