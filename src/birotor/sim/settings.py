"""The simulation settings (:class:`SimConfig`, the ``[sim]`` table) and the envelope of a run."""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from birotor.allocation import ALLOCATIONS
from birotor.config import ConfigError, Validated, param
from birotor.conventions import STATE_NAMES, State, StateIndex
from birotor.trig import TRIGS

#: The simulator computes in float64.  It does not switch JAX's global setting: each public
#: entry point runs under this context (see docs/conventions.md, "Floating point").
float64 = functools.partial(jax.enable_x64, True)

#: What a logged row keeps (``SimConfig.series``).
SERIES: tuple[str, ...] = ("full", "error", "none")

#: Default resource guards (each can be raised deliberately, see :class:`SimConfig`).
MAX_WORK = 10**8
MAX_UNROLLED = 256


@dataclasses.dataclass(frozen=True)
class SimConfig(Validated):
    """Simulation settings.

    Attributes
    ----------
    duration : simulated time (s).  dt : control period (s), default 1 ms (1 kHz).
    substeps : RK4 steps per control period.  log_every : keep every n-th control step.
    max_position, max_speed : envelope on ``|x|, |y|, |z|`` (m) and on each velocity (m/s).
    max_tilt : envelope on ``|phi|`` and ``|theta|`` (rad).  max_rate : on each Euler rate (rad/s).
    unroll : control steps unrolled per scan iteration (a speed knob, results unchanged; the
        default 1 compiles in about half the time of 4 and runs as fast, docs/performance.md).
    max_work : resource guard: at most this many RK4 steps (``steps x substeps``) per run
        (default 1e8, about 10 minutes of one core); raise it to go past deliberately.
    max_unrolled : resource guard: at most this many RK4 steps in the compiled loop body
        (``substeps x unroll``; compile time grows with it); raise it to go past deliberately.
    allocation : how the vehicle's actuator limits are met (:func:`birotor.allocation.allocate`):
        ``"clip"`` each actuator on its own (default), or ``"priority"``: thrust and attitude
        before yaw.
    trig : the loop's ``sin``, ``cos``, ``atan2`` (:mod:`birotor.trig`): ``"xla"`` (default) or
        ``"fast"`` (:mod:`birotor.fastmath`: faster for large batches, slower for single runs;
        the same runs to round-off).
    series : what each logged row keeps: ``"full"`` (default: state, reference, inputs,
        actuators, the controller's info), ``"error"`` (the distance to the reference only) or
        ``"none"`` (no rows).  The metrics, status and final state do not depend on it; a
        Monte-Carlo study flies ``"error"``, which keeps its memory small.
    """

    duration: float = param(50.0, gt=0, le=1e7, why="a run lasts a positive time, at most 1e7 s")
    dt: float = param(1e-3, ge=1e-7, le=1.0, why="a control period is positive, at least 0.1 us; "
                      "above 1 s RK4 cannot follow a rotorcraft's attitude")
    substeps: int = param(1, ge=1, le=10_000, why="at least one RK4 step per control period")
    log_every: int = param(1, ge=1, why="keep every n-th step, n >= 1")
    max_position: float = param(1e4, gt=0, le=1e9, why="an envelope is a positive bound")
    max_speed: float = param(1e3, gt=0, le=1e9, why="an envelope is a positive bound")
    max_tilt: float = param(0.5 * math.pi, gt=0, le=0.5 * math.pi,
                            why="beyond pi/2 rad of roll or pitch the vehicle is upside down, where "
                            "the paper's small-angle rate model (eq. 9) means nothing")
    max_rate: float = param(1e3, gt=0, le=1e9, why="an envelope is a positive bound")
    unroll: int = param(1, ge=1, le=64, why="more than 64 gives no speed and compiles for minutes")
    max_work: int = param(MAX_WORK, ge=1, le=10**13, why="resource guard")
    max_unrolled: int = param(MAX_UNROLLED, ge=1, le=10**5, why="resource guard")
    allocation: str = param("clip", choices=ALLOCATIONS)
    trig: str = param("xla", choices=TRIGS)
    series: str = param("full", choices=SERIES)

    @property
    def n_steps(self) -> int:
        return int(round(self.duration / self.dt))

    def validate(self, source: str) -> None:
        n = self.duration / self.dt
        if not math.isfinite(n) or n > 1e15:
            raise ConfigError(f"{source}: 'duration' / 'dt' = {n:g} steps, more than 1e15")
        if self.n_steps < 1:
            raise ConfigError(f"{source}: 'duration' ({self.duration!r}) is shorter than one step "
                              f"'dt' ({self.dt!r}): at least one step is needed")
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise ConfigError(
                f"{source}: 'duration' ({self.duration!r}) must be a whole number of 'dt' ({self.dt!r})"
            )
        if self.n_steps % self.log_every:
            raise ConfigError(
                f"{source}: 'log_every' ({self.log_every}) must divide the number of steps "
                f"({self.n_steps})"
            )
        work = self.n_steps * self.substeps
        if work > self.max_work:
            raise ConfigError(
                f"{source}: {self.n_steps} steps x {self.substeps} substeps = {work:.3g} RK4 steps "
                f"exceeds sim.max_work = {self.max_work:.3g} (about {self.max_work / 1.5e5 / 60:.0f} "
                "min per run); shorten 'duration', raise 'dt', or set sim.max_work to go past it")
        body = self.substeps * min(self.unroll, self.n_steps)
        if body > self.max_unrolled:
            raise ConfigError(
                f"{source}: 'substeps' x 'unroll' = {self.substeps} x {self.unroll} = {body} RK4 steps "
                f"in the compiled loop body exceeds sim.max_unrolled = {self.max_unrolled} (compile "
                "time grows with it); use a smaller 'dt' instead of substeps, lower 'unroll', or "
                "set sim.max_unrolled to go past it")


#: The envelope of a run: (what, state indices, SimConfig limit, unit).  Used by the traced
#: check in the loop, by the check of the initial state, and to explain a diverged run.
ENVELOPE: tuple[tuple[str, tuple[int, ...], str, str], ...] = (
    ("position", (StateIndex.X, StateIndex.Y, StateIndex.Z), "max_position", "m"),
    ("speed", (StateIndex.X_DOT, StateIndex.Y_DOT, StateIndex.Z_DOT), "max_speed", "m/s"),
    ("roll/pitch", (StateIndex.PHI, StateIndex.THETA), "max_tilt", "rad"),
    ("angular rate", (StateIndex.PHI_DOT, StateIndex.THETA_DOT, StateIndex.PSI_DOT), "max_rate",
     "rad/s"),
)


def envelope_ok(s: State, cfg: SimConfig) -> Array:
    """True where the state is inside the envelope of ``cfg`` (traced; any batch shape)."""
    ok = None
    for _, idx, limit, _ in ENVELOPE:
        lim = getattr(cfg, limit)
        for i in idx:
            c = jnp.abs(s[i]) <= lim
            ok = c if ok is None else ok & c
    return ok


def envelope_violation(x: np.ndarray, cfg: SimConfig) -> str | None:
    """The first envelope limit a state (12 values) breaks, in words, or ``None``."""
    for what, idx, limit, unit in ENVELOPE:
        lim = getattr(cfg, limit)
        for i in idx:
            v = float(x[i])
            if not abs(v) <= lim:
                return (f"{what} |{STATE_NAMES[i]}| = {abs(v):.6g} {unit} exceeds "
                        f"sim.{limit} = {lim:g} {unit}")
    return None


__all__ = ["ENVELOPE", "MAX_UNROLLED", "MAX_WORK", "SERIES", "SimConfig", "envelope_ok",
           "envelope_violation", "float64"]
