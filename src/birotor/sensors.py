"""Sensors: what the controller measures is not the state (noise, bias, delay).

The paper's controller sees the exact state.  A :class:`SensorModel` (the ``[sensors]`` table of
a run config; ideal by default, and then nothing changes) gives it instead, at control step
``k``,

.. math:: y_k = x_{k-d} + b + \\sigma \\odot n_k, \\qquad n_k \\sim N(0, I_{12}),

with ``x`` the 12 states of eq. (36), ``d = delay_steps`` control periods of delay (before the
first ``d`` steps the initial state is seen), ``b`` a constant bias and ``sigma`` the standard
deviations, each given per state by name.  ``n_k`` holds the normals of step ``k`` of the run's
sensor stream (its key folded with 0; the turbulence has streams 1 and 2), one per noisy state in
the order of eq. (36) (:mod:`birotor.noise`): a run's noise depends on its key and the step
only, not on the batch it is flown in.
Everything else the simulator computes (the envelope, the metrics, the logged state) uses the
true state.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar, NamedTuple

import jax.numpy as jnp
from jax import Array

from birotor import noise
from birotor.components import Component
from birotor.config import ConfigError, Validated, check_float, param, shorten, suggest
from birotor.conventions import STATE_NAMES, State
from birotor.noise import key_data  # a run's key: one of the streams of its seed

#: Longest measurement delay accepted, in control steps.
MAX_DELAY = 1000


@dataclasses.dataclass(frozen=True)
class SensorModel(Validated, Component):
    """Noise (standard deviations), bias and delay of the measured states (static).

    ``noise`` and ``bias`` hold 12 numbers in the order of eq. (36) (:data:`STATE_NAMES`); see
    :func:`sensors_from_mapping` for the config form (tables by state name).  A loop
    :class:`~birotor.components.Component` acting on the observation (its stream: ``"sensors"``).
    Built in Python it is checked as a ``[sensors]`` table is.
    """

    noise: tuple[float, ...] = param((0.0,) * 12, ge=0.0, le=1e6,
                                     why="a standard deviation, at most 1e6")
    bias: tuple[float, ...] = param((0.0,) * 12, ge=-1e6, le=1e6, why="a bias within +-1e6")
    delay_steps: int = param(0, ge=0, le=MAX_DELAY, why="a delay in control steps")

    stream: ClassVar[str | None] = "sensors"

    def validate(self, source: str) -> None:
        for name in ("noise", "bias"):
            if len(getattr(self, name)) != len(STATE_NAMES):
                raise ConfigError(f"{source}: '{name}' must hold {len(STATE_NAMES)} numbers (one per "
                                  f"state of eq. 36), got {len(getattr(self, name))}")

    @property
    def ideal(self) -> bool:
        return self.delay_steps == 0 and not any(self.noise) and not any(self.bias)

    @property
    def inert(self) -> bool:
        return self.ideal

    def init(self, plant: Any, s0: State, dt: float, key: Array | None) -> SensorState:
        return sensor_init(self, s0)

    def observe(self, state: SensorState, y: State, k: Array, dt: float, words: Any
                ) -> tuple[State, SensorState]:
        return measure(self, state, y, words, k)

    def to_dict(self) -> dict[str, Any]:
        return {"noise": dict(zip(STATE_NAMES, self.noise, strict=True)),
                "bias": dict(zip(STATE_NAMES, self.bias, strict=True)), "delay_steps": self.delay_steps}


IDEAL = SensorModel()


def _by_state(table: Any, key: str, source: str, nonneg: bool) -> tuple[float, ...]:
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: '{key}' must be a table of state = value (e.g. {key} = "
                          f"{{ x = 0.01, phi = 0.002 }}), got {shorten(table)}")
    out = [0.0] * 12
    for name, v in table.items():
        if name not in STATE_NAMES:
            raise ConfigError(f"{source}: '{key}' has an unknown state {shorten(name)}"
                              f"{suggest(name, STATE_NAMES)}")
        x = check_float(f"{key}.{name}", v, source)
        if nonneg and x < 0:
            raise ConfigError(f"{source}: '{key}.{name}' must be >= 0 (a standard deviation), got {x:g}")
        if abs(x) > 1e6:
            raise ConfigError(f"{source}: '{key}.{name}' must be within +-1e6, got {x:g}")
        out[STATE_NAMES.index(name)] = x
    return tuple(out)


def sensors_from_mapping(table: Any, source: str) -> SensorModel:
    """A :class:`SensorModel` from a ``[sensors]`` table (strict): ``noise = {state = sigma}``,
    ``bias = {state = value}``, ``delay_steps = d`` (``0 <= d <= 1000``)."""
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: must be a table, got {shorten(table)}")
    keys = ("noise", "bias", "delay_steps")
    for k in table:
        if k not in keys:
            raise ConfigError(f"{source}: unknown key {shorten(k)}{suggest(k, keys)} (keys: "
                              f"{', '.join(keys)})")
    noise = _by_state(table.get("noise", {}), "noise", source, True)
    bias = _by_state(table.get("bias", {}), "bias", source, False)
    d = table.get("delay_steps", 0)
    if isinstance(d, float) and d.is_integer():
        d = int(d)
    if isinstance(d, bool) or not isinstance(d, int) or not 0 <= d <= MAX_DELAY:
        raise ConfigError(f"{source}: 'delay_steps' must be an integer in [0, {MAX_DELAY}], got {shorten(d)}")
    return SensorModel(noise, bias, d)


class SensorState(NamedTuple):
    """The last ``delay_steps`` true states, oldest first (``(..., d, 12)``; empty for d = 0)."""

    buffer: Array


def sensor_init(m: SensorModel, s0: State) -> SensorState:
    """The buffer of a run starting at ``s0`` (a delayed measurement sees ``s0`` at first)."""
    x = jnp.stack(s0, -1)
    return SensorState(jnp.repeat(x[..., None, :], m.delay_steps, axis=-2))


def measure(m: SensorModel, st: SensorState, s: State, words: tuple[Array, Array], k: Array
            ) -> tuple[State, SensorState]:
    """The measurement ``y_k`` of the true state ``s = x_k`` and the next buffer; ``words`` are
    the run's sensor stream (:func:`birotor.noise.stream_words`), whose normals of step ``k``
    (:func:`birotor.noise.normals`) make the noise."""
    if m.delay_steps:
        x = jnp.stack(s, -1)
        seen = [st.buffer[..., 0, i] for i in range(12)]
        st = SensorState(jnp.concatenate([st.buffer[..., 1:, :], x[..., None, :]], axis=-2))
    else:
        seen = list(s)
    noisy = [i for i, sd in enumerate(m.noise) if sd]
    # one normal per noisy state, in the order of eq. (36); state by state, never stacked (XLA
    # would fuse the draws into the stack, whose fused loop it does not vectorise)
    z = dict(zip(noisy, noise.normals(words, k, len(noisy)), strict=True))
    y = [seen[i] + m.bias[i] + m.noise[i] * z[i] if i in z else seen[i] + m.bias[i] for i in range(12)]
    return State(*y), st


__all__ = ["IDEAL", "MAX_DELAY", "SensorModel", "SensorState", "key_data", "measure", "sensor_init",
           "sensors_from_mapping"]
