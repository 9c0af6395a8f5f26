"""Controllers behind one interface, by name: ``make_controller("cbfl", vehicle)``.

Registered: ``cbfl`` (section 4.2), ``bs`` (backstepping on all loops), ``fl`` (feedback
linearization on all loops), ``lqr`` (an LQR about the rigid body's hover trim,
:mod:`birotor.controllers.lqr`).  See :mod:`birotor.controllers.cascade` for their shared structure.
"""

from birotor.controllers.base import (
    CONTROLLERS,
    INFO_KEYS,
    AbstractController,
    concrete_controller,
    controller_batch_size,
    gains_to_dict,
    make_controller,
    register,
    register_gains,
    stack_controllers,
)
from birotor.controllers.bs import Backstepping, BSGains
from birotor.controllers.cascade import BSLaw, Cascade, CascadeController, FLLaw, LoopLaw, gain_param
from birotor.controllers.cbfl import CBFL, CBFLGains
from birotor.controllers.fl import FeedbackLinearization, FLGains
from birotor.controllers.lqr import LQR, LQRGains

__all__ = [
    "BSGains", "BSLaw", "Backstepping", "CBFL", "CBFLGains", "CONTROLLERS", "Cascade",
    "CascadeController", "FLLaw", "LoopLaw",
    "FLGains", "FeedbackLinearization", "LQR", "LQRGains", "INFO_KEYS", "AbstractController", "gains_to_dict",
    "concrete_controller", "controller_batch_size", "gain_param", "make_controller", "register",
    "register_gains", "stack_controllers",
]
