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
A controller with an inner solve (the cascade's algebraic loop) may add the flag
``info["loop_unsolved"]``: where true the run ends with status ``loop_unsolved``, worded by
``loop_reason(info)``.
"""

from __future__ import annotations

import abc
import dataclasses
import functools
from collections.abc import Callable, Mapping
from typing import Any, ClassVar

import jax
import numpy as np
from jax import Array

from birotor.config import Bound, ConfigError, build, check_float, shorten, source_of, suggest
from birotor.conventions import Inputs, State
from birotor.references import RefSample
from birotor.vehicle import Vehicle

#: Keys every controller's ``info`` holds (logged in ``timeseries.csv``).
INFO_KEYS: tuple[str, ...] = (
    "phi_cmd", "theta_cmd", "V_phi", "V_theta", "V_psi", "singular", "cmd_limited",
)


#: Boolean ``info`` keys the simulator acts on (status, saturation) but does not log
#: (``loop_unsolved`` is optional: a controller without an inner solve leaves it out).
FLAG_KEYS: tuple[str, ...] = ("singular", "cmd_limited", "loop_unsolved")


def logged_info_keys(controller: AbstractController) -> tuple[str, ...]:
    """The ``info`` keys logged per row (``timeseries.csv`` columns after the actuators)."""
    return tuple(k for k in (*INFO_KEYS, *controller.extra_info) if k not in FLAG_KEYS)


class AbstractController(abc.ABC):
    """Base class of all controllers (abstract-or-final: subclasses are final).

    **A controller is a pytree** (every subclass is registered): its leaves are its gains, when
    its gains class is registered as a pytree (:func:`register_gains`), and the arrays it
    derives from them (the attributes named in :attr:`_leaf_attrs`); its vehicle, period,
    options and every other attribute (its structure) are static.  So a new gain set of the
    same structure reuses a compiled flight, a batch of gain sets (:func:`stack_controllers`)
    flies as a batch of plants does, and ``jax.grad`` of a flight's metric with respect to the
    controller gives the gradient with respect to its gains.  A gains class that is not a
    pytree stays static (each gain set compiles anew).
    """

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        jax.tree_util.register_pytree_node(cls, _flatten_controller,
                                           functools.partial(_unflatten_controller, cls))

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

    #: attributes holding arrays derived from the gains: pytree leaves beside the gains.  Any
    #: other attribute a subclass sets travels as static data (so it must be hashable), part of
    #: the compiled flight's key.
    _leaf_attrs: ClassVar[tuple[str, ...]] = ()

    def replace_gains(self, **gains: Any) -> AbstractController:
        """This controller with some gains (or options) replaced, checked as any gains and with
        what is derived from them recomputed: ``ctrl.replace_gains(kp=(3.0, 3.0, 2.0))``."""
        name = getattr(self, "name", type(self).__name__)
        fields = [f.name for f in dataclasses.fields(self.gains)]
        for key in gains:
            if key not in fields:
                raise ConfigError(f"{name}: unknown gain {shorten(key)}{suggest(key, fields)}; "
                                  f"the gains of {name} are {', '.join(fields)}")
        with source_of(f"{name} gains"):
            new = dataclasses.replace(self.gains, **gains)
        return type(self)(self.vehicle, new, self.dt)

    def singular_reason(self, info: Mapping[str, Any]) -> str:
        """One line explaining why the step whose logged ``info`` this is was singular.

        ``info`` holds the controller's logged values at the failing step (NumPy scalars, keys
        :func:`logged_info_keys`).  Controllers that know their singularity override this to
        name the quantity, its value and the limit; this default is generic.
        """
        name = getattr(self, "name", type(self).__name__)  # unregistered subclasses too
        return f"the {name} controller cannot realise its demand (singular step)"

    def loop_reason(self, info: Mapping[str, Any]) -> str:
        """One line explaining why the inner solve of the step whose logged ``info`` this is did
        not converge (status ``loop_unsolved``); controllers with such a solve override it."""
        name = getattr(self, "name", type(self).__name__)
        return f"the {name} controller's inner solve did not converge"

    @abc.abstractmethod
    def init(self, state: State, ref: RefSample) -> Any:
        """Initial controller state (a pytree) for a run starting at ``state``."""

    @abc.abstractmethod
    def step(
        self, t: Array, state: State, ref: RefSample, cstate: Any
    ) -> tuple[Inputs, Any, dict[str, Array]]:
        """One control update: virtual inputs, new controller state, logged info."""

    def step_active(
        self, t: Array, state: State, ref: RefSample, cstate: Any, active: Array
    ) -> tuple[Inputs, Any, dict[str, Array]]:
        """:meth:`step` as the simulator's loop calls it: ``active`` (bool, one per run) is false
        for a run that has ended, whose result the loop discards.  The default steps every run;
        a controller with an iterative inner solve skips its extra iterations for the others
        (under ``vmap`` a ``while_loop`` runs until its last run has converged, and a run frozen
        at the step that ended it may never converge)."""
        return self.step(t, state, ref, cstate)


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


#: Attributes every controller has, carried by the pytree itself.
_CORE = ("vehicle", "gains", "dt")


def _gains_are_data(gains: Any) -> bool:
    return getattr(type(gains), "_birotor_pytree", False)


def _flatten_controller(c: AbstractController) -> tuple[tuple, tuple]:
    data = _gains_are_data(c.gains)
    # a subclass's own attributes (set in its __init__) travel as static data
    extra = tuple(sorted((k, v) for k, v in vars(c).items()
                         if k not in _CORE and k not in c._leaf_attrs))
    return ((c.gains if data else None, tuple(getattr(c, a) for a in c._leaf_attrs)),
            (c.vehicle, c.dt, None if data else c.gains, extra))


def _unflatten_controller(cls: type, aux: tuple, children: tuple) -> AbstractController:
    obj = object.__new__(cls)
    obj.vehicle, obj.dt, static_gains, extra = aux
    gains, derived = children
    obj.gains = gains if static_gains is None else static_gains
    for k, v in (*extra, *zip(cls._leaf_attrs, derived, strict=True)):
        setattr(obj, k, v)
    return obj


def register_gains(cls: type) -> type:
    """Register a frozen gains dataclass as a pytree: the fields declared with ``gain=True``
    (:func:`birotor.controllers.cascade.gain_param`) are its leaves, the others (options) static.
    A rebuilt gains object (leaves that are arrays or tracers) is not checked again."""
    fields = dataclasses.fields(cls)
    leaves = tuple(f.name for f in fields if f.metadata.get("gain"))
    static = tuple(f.name for f in fields if not f.metadata.get("gain"))

    def flatten(g: Any) -> tuple[tuple, tuple]:
        return tuple(getattr(g, n) for n in leaves), tuple(getattr(g, n) for n in static)

    def unflatten(aux: tuple, children: tuple) -> Any:
        obj = object.__new__(cls)
        for n, v in (*zip(leaves, children, strict=True), *zip(static, aux, strict=True)):
            object.__setattr__(obj, n, v)
        return obj

    jax.tree_util.register_pytree_node(cls, flatten, unflatten)
    cls._birotor_pytree = True
    return cls


def stack_controllers(controllers: list[AbstractController]) -> AbstractController:
    """One controller whose gains are arrays of shape ``(n,)``: a batch of gain sets for
    :func:`birotor.sim.simulate_batch` (run ``i`` flies ``controllers[i]``).  They must share
    their class, vehicle, period, options and structure (which loops integrate)."""
    if (not isinstance(controllers, (list, tuple)) or not controllers
            or not all(isinstance(c, AbstractController) for c in controllers)):
        raise ConfigError(f"stack_controllers needs a non-empty list of controllers, got "
                          f"{shorten(controllers)}")
    if not _gains_are_data(controllers[0].gains):
        raise ConfigError(f"stack_controllers: the gains of {type(controllers[0]).__name__} are not "
                          "data (register its gains class with birotor.controllers.register_gains)")
    tree = jax.tree_util.tree_structure(controllers[0])
    for i, c in enumerate(controllers[1:], 1):
        if jax.tree_util.tree_structure(c) != tree:
            raise ConfigError(f"stack_controllers: controller {i} differs from controller 0 in "
                              "more than its gains (class, vehicle, dt, options, or which loops "
                              "integrate: ki = 0 or not)")
    cols = zip(*(jax.tree_util.tree_leaves(c) for c in controllers), strict=True)
    return jax.tree_util.tree_unflatten(tree, [np.stack([np.asarray(v, dtype=float) for v in col])
                                               for col in cols])


def concrete_controller(controller: AbstractController, source: str = "controller") -> AbstractController:
    """``controller`` with plain-number gains, checked: one whose gains are arrays (after a
    gradient step, ``tree_map`` over the controller) is rebuilt through its gains class, so its
    gains pass the same checks as any.  A stacked batch (:func:`stack_controllers`) must be
    finite."""
    if not _gains_are_data(controller.gains):
        return controller  # gains that are not data are static: checked when they were built
    leaves = jax.tree_util.tree_leaves(controller.gains)
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in leaves):
        return controller
    if any(isinstance(v, jax.core.Tracer) for v in leaves):
        raise ConfigError(f"{source}: gains are JAX tracers: simulate and simulate_batch cannot be "
                          "traced; use birotor.make_flight inside jit, vmap or grad")
    arrays = [np.asarray(v) for v in leaves]
    if not all(a.dtype.kind in "fiu" for a in arrays):
        raise ConfigError(f"{source}: gains must be numbers, got {shorten(leaves)}")
    if controller_batch_size(controller) is not None:
        if not all(np.all(np.isfinite(a)) for a in arrays):
            raise ConfigError(f"{source}: a stacked controller's gains must be finite")
        return controller
    tree = jax.tree_util.tree_structure(controller.gains)
    g = jax.tree_util.tree_unflatten(tree, [float(a) for a in arrays])
    values = {f.name: getattr(g, f.name) for f in dataclasses.fields(g)}
    return controller.replace_gains(**values)


def controller_batch_size(controller: AbstractController) -> int | None:
    """The number of gain sets of a stacked controller (:func:`stack_controllers`), or ``None``
    for one controller."""
    sizes = {np.shape(leaf)[0] if np.ndim(leaf) else None
             for leaf in jax.tree_util.tree_leaves(controller.gains)}
    if sizes <= {None}:
        return None
    if len(sizes) != 1:
        raise ConfigError(f"a stacked controller's gains must all have one leading size, got "
                          f"{sorted(map(str, sizes))}")
    return sizes.pop()


def gains_to_dict(gains: Any) -> dict[str, Any]:
    """Resolved gains as a plain dict (for ``run.json``)."""
    return dataclasses.asdict(gains)
