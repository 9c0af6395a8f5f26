"""Components: everything in the closed loop that is neither the plant nor the controller.

A component (sensors, wind and gusts, an external load, ground effect, ...) is a frozen,
hashable object (its numbers are part of the compiled flight, like the reference's) with a
state of its own that lives in the loop's carry, a named random stream, and hooks the loop
calls at every control step ``k`` (time ``t = k dt``):

1. :meth:`Component.observe` -- what it does to the controller's observation (sensors: noise,
   bias, delay).  Applied in the order the components are given;
2. :meth:`Component.load` -- what it adds to the plant's inputs over the step: an external
   force (world frame, N) and torque (body frame, N m), :class:`~birotor.plants.base.External`,
   summed over the components;
3. :meth:`Component.advance` -- its state one control period on (after the plant's step).

A run that has ended keeps its components' state (as it keeps the plant's).  A new disturbance
is one subclass in one module; the loop (:mod:`birotor.sim.loop`) does not change::

    @dataclasses.dataclass(frozen=True)
    class GroundEffect(Component):
        height: float = 0.5   # m
        gain: float = 0.2     # extra thrust fraction at the ground

        def load(self, state, plant, s, act, t, dt):
            ...  # a force along the rotors' thrust while z < height

    simulate(ctrl, ref, components=(GroundEffect(),))

Actuator dynamics are not a component: a motor or servo lag is integrated with the airframe in
the same RK4 stages, so it wraps the plant (:class:`~birotor.actuators.ActuatedPlant`).

Random streams: a component that draws (``stream`` is a name) gets the per-step key words of
its stream (:func:`birotor.noise.stream_words`, for :func:`birotor.noise.normals`) in
``observe`` and ``advance``, and a key of its own for ``init`` (:func:`birotor.noise.stream_keys`).
The streams of a run depend on its key and the stream's name only, never on the other
components or the batch.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from typing import Any, ClassVar

from jax import Array

from birotor.config import ConfigError, shorten
from birotor.conventions import Actuators, State


class Component(abc.ABC):  # noqa: B024 - every hook has a default; subclasses pick theirs
    """Base class of the loop's components (see the module's docstring).

    Subclasses are frozen dataclasses (hashable: they are static parts of the compiled flight).
    Every hook has a do-nothing default; override those the component needs.
    """

    #: name of the component's random stream, or ``None`` if it draws nothing
    stream: ClassVar[str | None] = None

    @property
    def inert(self) -> bool:
        """True when the component does nothing (it is then left out of the loop)."""
        return False

    def init(self, plant: Any, s0: State, dt: float, key: Array | None) -> Any:
        """The component's state at ``t = 0`` (a pytree; ``()`` for none).  ``key``: its own
        initial key (``None`` if ``stream`` is ``None``)."""
        return ()

    def observe(self, state: Any, y: State, k: Array, dt: float, words: Any) -> tuple[State, Any]:
        """The controller's observation ``y`` after this component, and its next state."""
        return y, state

    def load(self, state: Any, plant: Any, s: State, act: Actuators, t: Array, dt: float) -> Any:
        """The external load over the step at ``t`` (an :class:`~birotor.plants.base.External`),
        or ``None``.  ``s`` is the true state at ``t``, ``act`` the actuators held."""
        return None

    def advance(self, state: Any, k: Array, dt: float, words: Any) -> Any:
        """The component's state one control period on."""
        return state


def active(components: Sequence[Any] | None) -> tuple[Component, ...]:
    """The components that act (``inert`` ones dropped), checked: a tuple of :class:`Component`."""
    if components is None:
        return ()
    if isinstance(components, Component) or not isinstance(components, (list, tuple)):
        raise ConfigError(f"components must be a list or tuple of birotor.components.Component, got "
                          f"{shorten(components)}")
    out = []
    for c in components:
        if not isinstance(c, Component):
            raise ConfigError(f"components: each must be a birotor.components.Component, got {shorten(c)}")
        try:
            hash(c)
        except TypeError:
            raise ConfigError(f"components: {type(c).__name__} must be hashable (a frozen dataclass "
                              "of numbers and tuples)") from None
        if not c.inert:
            out.append(c)
    names = [c.stream for c in out if c.stream is not None]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"components: two components draw from the same random stream {dup[0]!r}; "
                          "give each its own stream name")
    return tuple(out)


__all__ = ["Component", "active"]
