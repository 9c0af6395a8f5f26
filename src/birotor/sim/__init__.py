"""Fixed-step closed-loop simulation: controller at the control rate, zero-order hold, a plant,
and the loop's components (sensors, wind, loads of your own).

One code path serves a single run and a batch, and every plant: the single run is written once
(:func:`~birotor.sim.loop.make_flight`); :func:`simulate` runs it under ``jit`` and
:func:`simulate_batch` under ``jit(vmap(...))``.  The modules, each one job:

* :mod:`birotor.sim.loop` -- the loop of one run (the carry, a control step, the outputs);
* :mod:`birotor.sim.outcome` -- :class:`Status`, the reasons in words, :class:`Result`;
* :mod:`birotor.sim.settings` -- :class:`SimConfig` (the ``[sim]`` table) and the envelope;
* :mod:`birotor.sim.api` -- :func:`simulate`, :func:`simulate_batch`, their checks and the
  compiled flights they share.
"""

from __future__ import annotations

from birotor.sim.api import (
    MAX_LOG_BYTES,
    check_initial_state,
    check_resources,
    compiled_flight,
    has_limits,
    simulate,
    simulate_batch,
    stack_vehicles,
)
from birotor.sim.loop import decide_step, make_flight, rk4_step
from birotor.sim.outcome import Result, Status
from birotor.sim.settings import (
    ENVELOPE,
    MAX_UNROLLED,
    MAX_WORK,
    SERIES,
    SimConfig,
    envelope_ok,
    envelope_violation,
    float64,
)

__all__ = ["ENVELOPE", "MAX_LOG_BYTES", "MAX_UNROLLED", "MAX_WORK", "SERIES", "Result", "SimConfig",
           "Status", "check_initial_state", "check_resources", "compiled_flight", "decide_step",
           "envelope_ok", "envelope_violation", "float64", "has_limits", "make_flight", "rk4_step",
           "simulate", "simulate_batch", "stack_vehicles"]
