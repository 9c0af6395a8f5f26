"""Controllers behind one interface, by name: ``make_controller("cbfl", vehicle)``."""

from birotor.controllers.base import (
    CONTROLLERS,
    INFO_KEYS,
    AbstractController,
    gains_to_dict,
    make_controller,
    register,
)
from birotor.controllers.cbfl import CBFL, CBFLGains

__all__ = [
    "CBFL", "CBFLGains", "CONTROLLERS", "INFO_KEYS", "AbstractController", "gains_to_dict",
    "make_controller", "register",
]
