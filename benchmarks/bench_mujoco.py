"""Time of a warm 50 s CBFL flight at 1 kHz on the MuJoCo plant, with the paper and rigid plants
for reference, on one core; with ``--batch N``, a batch of N flights of ``--batch-duration`` s
on every CPU.

Usage::

    python benchmarks/bench_mujoco.py [SRC] [--duration 50] [--repeat 2]
    python benchmarks/bench_mujoco.py [SRC] --batch 256 [--batch-duration 10] [--plants mujoco]

``SRC`` (default: this checkout's ``src``) is put first on ``sys.path``, so a worktree of an
older commit can be timed the same way (``git worktree add /tmp/base HEAD``; ``python
benchmarks/bench_mujoco.py /tmp/base/src``).  The process pins itself to one CPU
(``os.sched_setaffinity(0, {cpu})``, before JAX starts its threads: every thread of JAX, XLA
and MuJoCo shares that core), so the figures are one core's.

The flight is the default run of :func:`birotor.experiment.resolve` (CBFL, Table 1 vehicle, the
paraboloid of eq. 91) with ``sim.duration`` and ``plant.name`` set: each plant is flown once to
compile and then ``--repeat`` times; the best time is printed with the run's reason (a run that
ends early, e.g. with status ``singular``, is flagged: its time does not cover the whole
flight), with the process's CPU time (every thread; on a loaded machine the wall time grows
with the other processes' load, the CPU time much less).  The last line is the ratio MuJoCo /
paper.

``--batch N`` flies ``simulate_batch`` of N runs of the same flight (``--batch-duration`` s,
default 10), each from the start moved by a few millimetres (so the runs differ), not pinned
(the MuJoCo handler steps the batch on every CPU the process may use): compile and a first
batch, then ``--repeat`` timed batches; the best is printed with how many runs completed.
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import time
from pathlib import Path

PLANTS = ("mujoco", "paper", "rigid")


def pin_one_core() -> str:
    """Pin this process (and the threads it starts later) to one CPU; say which."""
    if not hasattr(os, "sched_setaffinity"):
        return "not pinned (no sched_setaffinity on this platform)"
    cpu = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    return f"pinned to CPU {cpu} (sched_setaffinity)"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("src", nargs="?", default=str(Path(__file__).resolve().parents[1] / "src"))
    ap.add_argument("--duration", type=float, default=50.0)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--batch", type=int, default=0, help="fly a batch of this many runs instead")
    ap.add_argument("--batch-duration", type=float, default=10.0)
    ap.add_argument("--plants", default=",".join(PLANTS), help="comma-separated plants to time")
    args = ap.parse_args(argv)
    plants = [p for p in args.plants.split(",") if p]
    if args.batch:
        sys.path.insert(0, args.src)
        return batch(args.batch, args.batch_duration, args.repeat, plants)
    pinned = pin_one_core()  # before jax is imported: its thread pools inherit the affinity
    sys.path.insert(0, args.src)
    import birotor
    from birotor.experiment import resolve, run

    print(f"birotor from {Path(birotor.__file__).parent}; {pinned}")
    print(f"CBFL on eq. (91) (paraboloid), Table 1 vehicle, {args.duration:g} s at 1 kHz, "
          f"best of {args.repeat} warm runs")
    best: dict[str, float] = {}
    for plant in plants:
        spec = resolve({"plant": {"name": plant}, "sim": {"duration": args.duration}})
        t0 = time.perf_counter()
        res, _ = run(spec)  # compile (and a first flight)
        first = time.perf_counter() - t0
        times, cpu = [], []
        for _ in range(args.repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            res, _ = run(spec)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        best[plant] = min(times)
        end = float(res.end_time)
        flag = "" if end >= args.duration - 1e-9 else f"  [ENDED EARLY at {end:g} s: not a full flight]"
        print(f"{plant:>7}: {best[plant]:8.3f} s warm ({best[plant] / spec.sim.n_steps * 1e6:7.1f} us/step; "
              f"CPU time {min(cpu):.3f} s; first run {first:.2f} s); {res.status_enum()}: "
              f"{res.reason()}{flag}")
    if {"mujoco", "paper", "rigid"} <= set(best):
        print(f"ratio mujoco/paper: {best['mujoco'] / best['paper']:.1f}; "
              f"rigid/paper: {best['rigid'] / best['paper']:.2f}")
    return 0


def batch(n: int, duration: float, repeat: int, plants: list[str]) -> int:
    """Time ``simulate_batch`` of ``n`` flights of ``duration`` s on each plant (every CPU)."""
    import numpy as np

    import birotor
    from birotor.experiment import resolve
    from birotor.sim import simulate_batch, stack_vehicles

    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"birotor from {Path(birotor.__file__).parent}; {cpus} CPUs")
    print(f"CBFL on eq. (91), Table 1 vehicle: a batch of {n} flights of {duration:g} s at 1 kHz, "
          f"best of {repeat} warm batches")
    for plant in plants:
        spec = resolve({"plant": {"name": plant}, "sim": {"duration": duration}})
        x0 = np.tile(np.asarray(spec.x0, dtype=np.float64), (n, 1))
        x0[:, [0, 2, 4]] += 1e-3 * np.random.default_rng(0).normal(size=(n, 3))  # x, y, z
        stacked = spec.the_plant.replace_vehicle(stack_vehicles([spec.the_plant.vehicle] * n))
        fly = functools.partial(simulate_batch, spec.controller, spec.trajectory, spec.sim, stacked, x0)
        t0 = time.perf_counter()
        res = fly()
        first = time.perf_counter() - t0
        times, cpu = [], []
        for _ in range(repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            res = fly()
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        ok = sum(1 for s in res.statuses() if s.name == "OK")
        print(f"{plant:>7}: {min(times):8.3f} s warm ({min(times) / (n * spec.sim.n_steps) * 1e6:6.2f} us "
              f"per run-step; CPU time of all threads {min(cpu):.2f} s; first batch {first:.2f} s); "
              f"{ok}/{n} completed")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
