"""The controller interface and the registry of controllers by name.

A controller is an immutable object built once from a nominal vehicle (the controller's model,
which may differ from the simulated plant), its gains and the control period ``dt``.  Its two
methods are pure functions, so the simulator can ``jit``, ``scan`` and ``vmap`` them:

* ``init(state, ref) -> controller_state`` (a pytree: integrators, filters, memories);
* ``step(t, state, ref, controller_state) -> (inputs, new_controller_state, info)`` where
  ``inputs`` are the virtual inputs ``(u1, u2, u3, u4)`` of eq. (22) and ``info`` is a dict of
  scalars to log (commanded angles, Lyapunov functions, ...).  ``info`` always holds the keys of
  :data:`INFO_KEYS` (``singular`` is true where the demand cannot be realised, ``cmd_limited``
  where a command limit of the controller was active: the run then counts as saturated).

A controller also owns the text that explains a singular step:
``singular_reason(info) -> str`` turns the logged ``info`` of the failing step into one line.
"""

from __future__ import annotations

import abc
import dataclasses
from collections.abc import Callable, Mapping
from typing import Any, ClassVar

from jax import Array

from birotor.config import Bound, ConfigError, build, check_float, shorten, suggest
from birotor.conventions import Inputs, State
from birotor.references import RefSample
from birotor.vehicle import Vehicle

#: Keys every controller's ``info`` holds (logged in ``timeseries.csv``).
INFO_KEYS: tuple[str, ...] = (
    "phi_cmd", "theta_cmd", "V_phi", "V_theta", "V_psi", "singular", "cmd_limited",
)


#: Boolean ``info`` keys the simulator acts on (status, saturation) but does not log.
FLAG_KEYS: tuple[str, ...] = ("singular", "cmd_limited")


def logged_info_keys(controller: AbstractController) -> tuple[str, ...]:
    """The ``info`` keys logged per row (``timeseries.csv`` columns after the actuators)."""
    return tuple(k for k in (*INFO_KEYS, *controller.extra_info) if k not in FLAG_KEYS)


class AbstractController(abc.ABC):
    """Base class of all controllers (abstract-or-final: subclasses are final)."""

    name: ClassVar[str]
    gains_class: ClassVar[type]
    #: extra ``info`` keys this controller logs beyond :data:`INFO_KEYS`
    extra_info: ClassVar[tuple[str, ...]] = ()

    def __init__(self, vehicle: Vehicle, gains: Any, dt: float, source: str | None = None) -> None:
        self.vehicle = vehicle
        self.gains = gains
        self.dt = check_float("dt", dt, source or type(self).__name__, _DT_BOUND)
        self.check(vehicle)

    def _key(self) -> tuple:
        return (type(self), self.vehicle, self.gains, self.dt)

    def __eq__(self, other: object) -> bool:
        """Controllers with the same class, vehicle, gains and period are interchangeable."""
        return isinstance(other, AbstractController) and self._key() == other._key()

    def __hash__(self) -> int:  # lets the simulator reuse compiled runs for equal controllers
        return hash(self._key())

    def check(self, vehicle: Vehicle) -> None:  # noqa: B027 - optional hook
        """Reject a vehicle the controller cannot handle (raise :class:`ConfigError`)."""

    def singular_reason(self, info: Mapping[str, Any]) -> str:
        """One line explaining why the step whose logged ``info`` this is was singular.

        ``info`` holds the controller's logged values at the failing step (NumPy scalars, keys
        :func:`logged_info_keys`).  Controllers that know their singularity override this to
        name the quantity, its value and the limit; this default is generic.
        """
        name = getattr(self, "name", type(self).__name__)  # unregistered subclasses too
        return f"the {name} controller cannot realise its demand (singular step)"

    @abc.abstractmethod
    def init(self, state: State, ref: RefSample) -> Any:
        """Initial controller state (a pytree) for a run starting at ``state``."""

    @abc.abstractmethod
    def step(
        self, t: Array, state: State, ref: RefSample, cstate: Any
    ) -> tuple[Inputs, Any, dict[str, Array]]:
        """One control update: virtual inputs, new controller state, logged info."""


CONTROLLERS: dict[str, type[AbstractController]] = {}

#: The control period: positive and finite (s).
_DT_BOUND = Bound(gt=0.0, why="the control period is a positive, finite time in seconds")


def register(name: str) -> Callable[[type[AbstractController]], type[AbstractController]]:
    """Class decorator adding a controller to the registry under ``name``."""

    def deco(cls: type[AbstractController]) -> type[AbstractController]:
        cls.name = name
        CONTROLLERS[name] = cls
        return cls

    return deco


def make_controller(
    name: str, vehicle: Vehicle, params: dict[str, Any] | None = None, dt: float = 1e-3,
    source: str = "controller",
) -> AbstractController:
    """Build a registered controller by name with gains from ``params`` (strictly checked).

    ``name`` must be a registered name (a string), ``dt`` a positive finite period in seconds;
    anything else raises :class:`ConfigError` naming ``source``.
    """
    choices = ", ".join(sorted(CONTROLLERS))
    if not isinstance(name, str):  # 5, True, [1], {}: not a name (and maybe not hashable)
        raise ConfigError(f"{source}: controller name must be a string, got {shorten(name)}; "
                          f"choose from {choices}")
    if name not in CONTROLLERS:
        raise ConfigError(
            f"{source}: unknown controller {shorten(name)}{suggest(name, CONTROLLERS)}; "
            f"choose from {choices}"
        )
    if not isinstance(vehicle, Vehicle) or not vehicle.is_single:
        raise ConfigError(f"{source}: the controller's vehicle must be one Vehicle (load_vehicle), "
                          f"got {shorten(vehicle)}")
    dt = check_float("dt", dt, source, _DT_BOUND)
    cls = CONTROLLERS[name]
    gains = build(cls.gains_class, {} if params is None else params, source)
    return cls(vehicle, gains, dt, source)


def gains_to_dict(gains: Any) -> dict[str, Any]:
    """Resolved gains as a plain dict (for ``run.json``)."""
    return dataclasses.asdict(gains)
