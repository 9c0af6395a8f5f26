"""What a run logs: the one definition of the logged columns.

The simulator stacks one row per logged step in the order of :class:`Layout` (state, virtual
inputs, actuators, the controller's info), splits the rows back by the same layout, and
``timeseries.csv`` writes them with the time and the reference in the order of
:func:`csv_columns`.  A new logged quantity is added here, once.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from birotor.conventions import (
    ACTUAL_NAMES,
    ACTUATOR_NAMES,
    INPUT_NAMES,
    STATE_NAMES,
    Actuators,
    Inputs,
    State,
)

#: The reference columns (position and yaw of the reference path).
REF_NAMES: tuple[str, ...] = ("x_ref", "y_ref", "z_ref", "psi_ref")
#: The fixed groups of a logged row, in order, with their column names.
GROUPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("state", STATE_NAMES), ("inputs", INPUT_NAMES), ("actuators", ACTUATOR_NAMES), ("actual", ACTUAL_NAMES),
)
#: Columns of ``timeseries.csv`` before the controller's info columns.
BASE_COLUMNS: tuple[str, ...] = ("t", *STATE_NAMES, *REF_NAMES, *INPUT_NAMES, *ACTUATOR_NAMES, *ACTUAL_NAMES)


@dataclasses.dataclass(frozen=True)
class Layout:
    """The columns of a logged row: :data:`GROUPS`, then the controller's logged ``info`` keys."""

    info: tuple[str, ...]

    @property
    def columns(self) -> tuple[str, ...]:
        return (*(c for _, names in GROUPS for c in names), *self.info)

    @property
    def n_columns(self) -> int:
        return len(self.columns)

    def slices(self) -> dict[str, slice]:
        out, i = {}, 0
        for group, names in GROUPS:
            out[group] = slice(i, i + len(names))
            i += len(names)
        return out

    def row(self, s: State, u: Inputs, act: Actuators, actual: Actuators, info: dict[str, Any]) -> Array:
        """One row (a single stacked buffer update per step instead of one per quantity): the
        state, the inputs and commands over the step, the actuators' actual values at its start."""
        vals = [*s, *u, *act, *actual, *(jnp.asarray(info[k], dtype=float) for k in self.info)]
        return jnp.stack(jax.lax.optimization_barrier(vals))

    def split(self, rows: Any) -> dict[str, Any]:
        """``rows[..., n_columns]`` back into ``state, inputs, actuators, actual`` and ``info[key]``."""
        out: dict[str, Any] = {g: rows[..., sl] for g, sl in self.slices().items()}
        base = sum(len(n) for _, n in GROUPS)
        out["info"] = {k: rows[..., base + i] for i, k in enumerate(self.info)}
        return out


def layout_for(controller: Any) -> Layout:
    """The layout of a run flown by ``controller``."""
    from birotor.controllers.base import logged_info_keys

    return Layout(logged_info_keys(controller))


def csv_columns(layout: Layout) -> list[str]:
    """Header of ``timeseries.csv``."""
    return [*BASE_COLUMNS, *layout.info]


def csv_table(layout: Layout, res: Any) -> np.ndarray:
    """The valid rows of a single run (a :class:`~birotor.sim.Result`) in the order of
    :func:`csv_columns`."""
    m = res.valid
    parts = [res.t[m, None], res.state[m], res.ref[m], res.inputs[m], res.actuators[m], res.actual[m]]
    parts += [res.info[k][m, None].astype(float) for k in layout.info]
    return np.concatenate(parts, axis=1)
