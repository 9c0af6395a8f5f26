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


# ---- what "ok" hides: the response of a logged run --------------------------------------------

#: Settling band: ``|e|`` within ``max(SETTLE_FRACTION x max |e|, SETTLE_FLOOR_M)`` (m).
SETTLE_FRACTION, SETTLE_FLOOR_M = 0.02, 0.01
#: The steady part of a run judged for oscillation: its last ``OSC_TAIL_FRACTION`` (at least
#: ``OSC_TAIL_MIN_S``); an axis oscillates when its error, less its mean there, crosses zero at
#: least ``OSC_MIN_CROSSINGS`` times (two periods) with a half peak-to-peak of at least
#: ``OSC_MIN_AMPLITUDE_M``.
OSC_TAIL_FRACTION, OSC_TAIL_MIN_S, OSC_MIN_CROSSINGS, OSC_MIN_AMPLITUDE_M = 0.3, 2.0, 4, 0.01
#: Below this initial error (m) an axis has no overshoot to speak of.
OVERSHOOT_MIN_START_M = 0.01


def response_metrics(t: Any, e: Any) -> dict[str, Any]:
    """Settling time, overshoot and steady-state oscillation of a run from its logged position
    error ``e = p - p_r`` ``(n, 3)`` (m) at the times ``t`` ``(n,)`` (s).

    - ``settling_time_s``: the first time after which ``|e|`` stays within the band
      ``max(SETTLE_FRACTION max|e|, SETTLE_FLOOR_M)`` (``settling_band_m``) to the end; None where
      the last row is outside it.
    - ``overshoot_m``: the largest excursion of an axis' error past zero, against the sign of its
      initial error (axes starting within :data:`OVERSHOOT_MIN_START_M` are left out; 0 where none
      crosses).
    - ``oscillation``: over the last :data:`OSC_TAIL_FRACTION` of the run (at least
      :data:`OSC_TAIL_MIN_S`), each axis' error less its mean; ``oscillating`` where one crosses
      zero :data:`OSC_MIN_CROSSINGS` times or more with a half peak-to-peak ``amplitude_m`` of at
      least :data:`OSC_MIN_AMPLITUDE_M`; ``period_s`` twice the mean time between its
      crossings; the axis with the largest amplitude is reported.
    """
    t = np.asarray(t, dtype=float)
    e = np.asarray(e, dtype=float).reshape(-1, 3)
    n = t.shape[0]
    d = distance(e)
    band = max(SETTLE_FRACTION * float(np.max(d)) if n else 0.0, SETTLE_FLOOR_M)
    outside = np.flatnonzero(d > band)
    if n == 0 or (outside.size and outside[-1] == n - 1):
        settling = None
    else:
        settling = float(t[outside[-1] + 1]) if outside.size else float(t[0])
    over = 0.0
    for i in range(3):
        e0 = e[0, i] if n else 0.0
        if abs(e0) >= OVERSHOOT_MIN_START_M:
            over = max(over, float(np.max(-np.sign(e0) * e[:, i])))
    osc: dict[str, Any] = {"oscillating": False, "amplitude_m": 0.0, "period_s": None, "axis": None}
    if n > 2:
        span = t[-1] - t[0]
        tail = t >= t[-1] - max(OSC_TAIL_FRACTION * span, min(OSC_TAIL_MIN_S, span))
        for i, axis in enumerate("xyz"):
            x = e[tail, i] - np.mean(e[tail, i])
            amp = 0.5 * float(np.max(x) - np.min(x))
            s = np.signbit(x)
            cross = np.flatnonzero(s[1:] != s[:-1])
            if amp > osc["amplitude_m"]:
                period = float(2.0 * np.mean(np.diff(t[tail][cross]))) if cross.size >= 2 else None
                osc = {"oscillating": bool(cross.size >= OSC_MIN_CROSSINGS and amp >= OSC_MIN_AMPLITUDE_M),
                       "amplitude_m": amp, "period_s": period, "axis": axis}
    return {"settling_time_s": settling, "settling_band_m": band, "overshoot_m": max(over, 0.0),
            "oscillation": osc}
