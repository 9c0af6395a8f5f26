"""Figures of merit of a run: the integrals of Table 4 and position-error statistics.

The integrals are accumulated inside the simulation loop at every control step (so they do
not depend on ``log_every``): ``int u_i^2 dt`` exactly for the zero-order-held inputs, and
``int e^2 dt`` by the left rectangle rule, with the paper's error ``e = x - x_r``.
``int_e_sq`` is ``int (e_x^2 + e_y^2 + e_z^2) dt``, the last row of Table 4 (which there equals
the sum of the three rows above it).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from birotor.conventions import StateIndex

#: Columns of the position ``(x, y, z)`` in a state row (eq. 36).
POSITION: tuple[int, ...] = (StateIndex.X, StateIndex.Y, StateIndex.Z)

METRIC_KEYS: tuple[str, ...] = (
    "int_u1_sq", "int_u2_sq", "int_ex_sq", "int_ey_sq", "int_ez_sq",
    "int_e_sq", "rms_position_error", "final_position_error", "max_position_error",
)


def distance(e: Any) -> np.ndarray:
    """``|e|`` over the last axis (of length 3), always summed in the same order: the order of a
    NumPy reduction depends on the memory layout, and arrays from XLA come in several."""
    return np.linalg.norm(np.ascontiguousarray(e, dtype=float), axis=-1)


def finish_metrics(
    acc: tuple[Any, ...], end_time: Any, final_error: Any, max_error2: Any, max_error_at: Any
) -> dict[str, np.ndarray]:
    """Complete the metrics (the rows of Table 4) from what the loop accumulated.

    ``rms_position_error`` is ``sqrt(int_e_sq / T)`` over the valid time ``T``;
    ``final_position_error`` is the distance to the reference at the end of the run (the last
    valid state); ``max_position_error`` the largest distance over the valid logged rows (every
    ``log_every``-th step; ``-inf`` if none is valid).  The loop keeps the error vector
    ``max_error_at`` (``(..., 3)``) of the row whose squared error ``max_error2`` is largest, and
    its norm is taken here, as over the rows of a :class:`~birotor.sim.Result`.  It is computed
    whether or not the rows are logged, so a run's metrics do not depend on ``series``.
    """
    out = {k: np.asarray(v, dtype=float) for k, v in zip(METRIC_KEYS[:5], acc, strict=True)}
    out["int_e_sq"] = out["int_ex_sq"] + out["int_ey_sq"] + out["int_ez_sq"]
    T = np.asarray(end_time, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        out["rms_position_error"] = np.where(T > 0, np.sqrt(out["int_e_sq"] / np.where(T > 0, T, 1)),
                                             np.nan)
    out["final_position_error"] = np.asarray(final_error, dtype=float)
    err = distance(max_error_at)
    out["max_position_error"] = np.where(np.asarray(max_error2) >= 0, err, -np.inf)
    return out
