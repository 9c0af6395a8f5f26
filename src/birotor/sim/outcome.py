"""The outcome of a run: its :class:`Status`, the reason in words, and the :class:`Result`.

The loop keeps what explains a failed run (:class:`~birotor.sim.loop.Failure`: the state the
failing step led to and the controller's info at that step); :func:`reasons` only words it.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any

import jax
import numpy as np

from birotor.conventions import N_STATES, STATE_NAMES
from birotor.metrics import POSITION, distance, finish_metrics
from birotor.recorder import layout_for
from birotor.sim.settings import SimConfig, envelope_violation


class Status(enum.IntEnum):
    """Outcome of a run (stored per run in a batch)."""

    OK = 0  # ran to the end, no actuator ever clipped
    SATURATED = 1  # ran to the end, but actuators or commands were clipped at some steps
    NAN = 2  # the state stopped being finite
    DIVERGED = 3  # the state left the envelope of SimConfig
    SINGULAR = 4  # the controller could not realise its demand (its singular_reason says why)
    FAULT = 5  # the plant reported a fault (a MuJoCo warning, gimbal lock; its fault_reason)
    #: the controller's inner solve (the algebraic loop of decision a) did not reach its
    #: tolerance (its loop_reason says the residual and the tolerance)
    LOOP_UNSOLVED = 6

    @property
    def failed(self) -> bool:
        return self >= Status.NAN

    def __str__(self) -> str:
        return self.name.lower()

    def __format__(self, spec: str) -> str:
        return format(str(self), spec)


@dataclasses.dataclass
class Result:
    """Everything a run computed, as NumPy arrays (a leading batch axis for batches).

    ``t, state, ref, inputs, actuators, info[key], valid, position_error`` are per logged row;
    ``inputs`` and ``actuators`` are what the plant received over the step starting at that row,
    ``actual`` the actuators' actual values at the row's time (behind ``actuators`` when the
    actuators have dynamics, :mod:`birotor.actuators`; equal to them otherwise).
    With ``SimConfig.series = "error"`` only ``t, valid, position_error`` have rows, with
    ``"none"`` none has (the other fields are the same).  ``ref``
    holds ``(x_r, y_r, z_r, psi_r)``.  ``metrics`` holds the Table 4 integrals over the valid
    part of the run (accumulated at every control step, whatever ``log_every``).
    """

    t: np.ndarray
    state: np.ndarray
    ref: np.ndarray
    inputs: np.ndarray
    actuators: np.ndarray
    actual: np.ndarray
    info: dict[str, np.ndarray]
    valid: np.ndarray
    #: (..., rows) distance to the reference ``|p - p_r|`` at each logged row (valid or not)
    position_error: np.ndarray
    final_state: np.ndarray
    status: np.ndarray
    end_time: np.ndarray
    saturated_steps: np.ndarray
    clipped_steps: np.ndarray  # (..., 4): steps in which omega1, omega2, tilt1, tilt2 were clipped
    #: (..., 4) RMS over the run (``sqrt(int du^2 dt / end_time)``) and max of each component of
    #: the unallocated wrench ``du`` of u1..u4 (birotor.allocation.allocate); 0 if never limited
    unallocated_rms: np.ndarray
    unallocated_max: np.ndarray
    metrics: dict[str, np.ndarray]
    reasons: np.ndarray  # str per run: what ended it, naming the quantity, value and limit
    #: (..., rows, 3) the position error ``e = p - p_r`` at each logged row (valid or not);
    #: ``position_error`` is its norm
    error_rows: np.ndarray | None = None

    @property
    def batched(self) -> bool:
        return np.ndim(self.status) > 0

    def status_enum(self) -> Status:
        """The status of a single run (for a batch use :meth:`statuses`)."""
        if self.batched:
            raise ValueError("a batch result holds one status per run: use statuses() or "
                             "status_of(i)")
        return Status(int(self.status))

    def statuses(self) -> list[Status]:
        """The :class:`Status` of every run (one entry for a single run)."""
        return [Status(int(v)) for v in np.atleast_1d(self.status)]

    def status_of(self, i: int) -> Status:
        """The :class:`Status` of run ``i`` of a batch."""
        return Status(int(np.atleast_1d(self.status)[i]))

    def reason(self, i: int | None = None) -> str:
        """Why the run (run ``i`` of a batch) ended: e.g. ``"completed"`` or
        ``"roll/pitch |theta| = 1.6 rad exceeds sim.max_tilt = 1.5708 rad at t = 0.412 s"``."""
        r = np.atleast_1d(self.reasons)
        if i is None:
            if self.batched:
                raise ValueError("a batch result: give the run index, reason(i)")
            i = 0
        return str(r[i])


def reasons(out: dict[str, Any], controller: Any, cfg: SimConfig, plant: Any) -> np.ndarray:
    """One line per run saying what ended it (``out``: the batched outputs of the flight, on
    the host; ``plant`` batched alike or one plant).  Worded from what the loop kept: the
    status, the end step, the saturated count, the plant's fault code and the failing step's
    next state and controller info (:class:`~birotor.sim.loop.Failure`)."""
    status = np.asarray(out["status"])
    k_end = np.rint(np.asarray(out["end_time"]) / cfg.dt).astype(np.int64)
    n_sat = np.asarray(out["saturated_steps"])
    fail_x = np.asarray(out["failure_state"])
    fail_info = np.asarray(out["failure_info"])
    fault = np.asarray(out["fault"])
    keys = layout_for(controller).info
    batched_plant = any(np.ndim(a) for a in jax.tree_util.tree_leaves(plant))
    plant_of = (lambda i: jax.tree_util.tree_map(lambda a: np.asarray(a)[i], plant)) if batched_plant \
        else (lambda i: plant)
    out_r = np.empty(status.shape, dtype=object)
    for i, st in enumerate(status):
        t = f" at t = {k_end[i] * cfg.dt:.6g} s"
        if st == Status.OK:
            out_r[i] = "completed"
        elif st == Status.SATURATED:
            out_r[i] = (f"completed; actuators or commands were clipped in {int(n_sat[i])} of "
                        f"{cfg.n_steps} steps")
        elif st == Status.SINGULAR:
            out_r[i] = controller.singular_reason(dict(zip(keys, fail_info[i], strict=True))) + t
        elif st == Status.LOOP_UNSOLVED:
            out_r[i] = controller.loop_reason(dict(zip(keys, fail_info[i], strict=True))) + t
        elif st == Status.FAULT:
            out_r[i] = (plant_of(i).fault_reason(int(fault[i])) + t
                        + " (the last state before it is kept)")
        elif st == Status.NAN:
            bad = [STATE_NAMES[n] for n in range(N_STATES) if not np.isfinite(fail_x[i, n])]
            out_r[i] = ("state became non-finite" + (f": {', '.join(bad)} = nan/inf" if bad else "")
                        + t + " (the last finite state is kept)")
        else:
            v = envelope_violation(fail_x[i], cfg)
            out_r[i] = (f"state left the envelope: {v or 'a limit of SimConfig'}" + t
                        + " (the last state inside is kept)")
    return out_r


def to_result(out: dict[str, Any], why: np.ndarray) -> Result:
    """The :class:`Result` of a flight's outputs (host arrays) and its reasons."""
    o = {k: v for k, v in jax.device_get(out).items()}
    metrics = finish_metrics(o["acc"], o["end_time"], o["final_error"], o["max_error2"],
                             o["max_error_at"])
    # the distance to the reference per row: from the full rows, or the loop's error vectors
    state, ref = np.asarray(o["state"]), np.asarray(o["ref"])
    e_rows = (state[..., list(POSITION)] - ref[..., :3]) if state.shape[-2] > 0 else o["error_rows"]
    T = np.asarray(o["end_time"], dtype=float)[..., None]
    with np.errstate(invalid="ignore", divide="ignore"):
        u_rms = np.where(T > 0, np.sqrt(np.asarray(o["unallocated_sq"]) / np.where(T > 0, T, 1.0)), 0.0)
    return Result(
        t=np.asarray(o["t"]), state=state, ref=ref,
        inputs=np.asarray(o["inputs"]), actuators=np.asarray(o["actuators"]),
        actual=np.asarray(o["actual"]),
        info={k: np.asarray(v) for k, v in o["info"].items()},
        valid=np.asarray(o["valid"]), position_error=distance(e_rows), error_rows=np.asarray(e_rows),
        final_state=np.asarray(o["final_state"]), status=np.asarray(o["status"]),
        end_time=np.asarray(o["end_time"]), saturated_steps=np.asarray(o["saturated_steps"]),
        clipped_steps=np.asarray(o["clipped_steps"]), unallocated_rms=u_rms,
        unallocated_max=np.asarray(o["unallocated_max"]), metrics=metrics, reasons=why,
    )


__all__ = ["Result", "Status", "reasons", "to_result"]
