"""End to end, as a user types it, against numba: a Monte-Carlo study and the marginal cost of a
long single flight through the command line.

Usage::

    python benchmarks/bench_e2e.py [--n 2000] [--duration 20] [--old-defaults] [--no-study] [--no-cli]

1. **Study.** ``birotor montecarlo --n N --duration D --out TMP`` with no other option (the
   study's own defaults: chunks, workers, trig), as a subprocess, with an empty compilation cache
   (``BIROTOR_CACHE_DIR``; "cold": import, compilation, flights, report) and again with it filled
   ("warm").  ``--old-defaults`` adds the defaults of issue 19's start (``--chunk 256 --set
   sim.trig=xla``).  Against numba: the same closed loop (``benchmarks/_scalar_mc.py``: CBFL on
   eq. 91 with the Table 1 vehicle, from rest) as a ``prange`` over numba's threads, in a child
   process that counts numba's import, its compilation and the run (not the import of birotor,
   which only builds the model).
2. **CLI marginal cost.** ``birotor simulate --duration 50`` less ``--duration 5`` (warm cache,
   best of 2 each: the cost of 45 s of flight, its log and its file included) against numba's
   single flight, 50 s less 5 s (``benchmarks/_scalar_model.py``, best of 3).

The figures are ratios from one run of this script on one machine; the output says the machine's
load before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def numba_child(n: int, duration: float) -> None:
    """Child process: numba's import, compilation and run of the study, and its single flights."""
    t0 = time.perf_counter()
    import numba
    import numpy as np
    t_import = time.perf_counter() - t0
    sys.path.insert(0, str(HERE))
    import jax

    jax.config.update("jax_enable_x64", True)
    import _scalar_mc as smc
    from _scalar_model import build_flight

    import birotor
    from birotor.actuators import actuator_model
    from birotor.experiment import resolve

    spec = resolve({"sim": {"duration": duration}})  # the study's run, as the CLI resolves it
    ctrl, ref = spec.controller, spec.trajectory
    t0 = time.perf_counter()
    ns = smc.build_mc(spec.vehicle, ctrl.gains, ref, spec.sim, actuator_model(spec.the_plant),
                      spec.wind, spec.sensors, jit=numba.njit)
    batch = smc.numba_batch(ns)
    batch(np.full(2, spec.vehicle.m), np.zeros((2, 12)), np.arange(2))
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    _, _, status, _ = batch(np.full(n, spec.vehicle.m), np.zeros((n, 12)), np.arange(n))
    t_run = time.perf_counter() - t0
    single = {}
    for d in (5.0, 50.0):
        cfg = birotor.SimConfig(duration=d)
        f = build_flight(ctrl.vehicle, ctrl.gains, ref, cfg, jit=numba.njit)
        x0 = (0.0,) * 12
        f(x0)
        best = float("inf")
        for _ in range(3):
            t = time.perf_counter()
            f(x0)
            best = min(best, time.perf_counter() - t)
        single[str(d)] = best
    print(json.dumps({"import": t_import, "compile": t_compile, "run": t_run,
                      "threads": numba.get_num_threads(),
                      "completed": int(np.sum(np.asarray(status) <= 1)), "single": single}))


def run(cmd: list[str], env: dict[str, str]) -> float:
    t = time.perf_counter()
    p = subprocess.run(cmd, env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}): {p.stderr.strip()[-400:]}")
    return dt


def load() -> str:
    return " / ".join(f"{v:.2f}" for v in os.getloadavg())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--old-defaults", action="store_true", help="also fly --chunk 256 --set sim.trig=xla")
    ap.add_argument("--no-study", action="store_true")
    ap.add_argument("--no-cli", action="store_true")
    ap.add_argument("--numba-child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.numba_child:
        numba_child(args.n, args.duration)
        return 0
    birotor = shutil.which("birotor") or sys.exit("the birotor command is not on PATH (make setup)")
    tmp = Path(tempfile.mkdtemp(prefix="bench-e2e-"))
    env = {**os.environ, "BIROTOR_CACHE_DIR": str(tmp / "cache")}
    print(f"machine: {os.cpu_count()} CPUs, Python {sys.version.split()[0]}; load before {load()}")
    p = subprocess.run([sys.executable, __file__, "--numba-child", "--n", str(args.n), "--duration",
                        str(args.duration)], capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"numba child failed: {p.stderr.strip()[-600:]} (pip install -e '.[bench]')")
    nb = json.loads(p.stdout.strip().splitlines()[-1])
    nb_e2e = nb["import"] + nb["compile"] + nb["run"]
    steps = args.n * args.duration * 1000
    print(f"numba ({nb['threads']} threads): import {nb['import']:.1f} s, compile {nb['compile']:.1f} s, "
          f"run {nb['run']:.1f} s ({steps / nb['run'] / 1e6:.2f} M traj-steps/s); end to end "
          f"{nb_e2e:.1f} s; {nb['completed']}/{args.n} completed")
    if not args.no_study:
        base = [birotor, "montecarlo", "--n", str(args.n), "--duration", f"{args.duration:g}", "--quiet"]
        cases = [("defaults, cold", [], True), ("defaults, warm", [], False)]
        if args.old_defaults:
            cases.append(("--chunk 256 --set sim.trig=xla, warm", ["--chunk", "256", "--set", "sim.trig=xla"],
                          False))
        print(f"\n1. birotor montecarlo --n {args.n} --duration {args.duration:g} (subprocess, wall time)")
        for i, (name, extra, cold) in enumerate(cases):
            if cold:
                shutil.rmtree(tmp / "cache", ignore_errors=True)
            dt = run([*base, *extra, "--out", str(tmp / f"study{i}")], env)
            print(f"   {name:<40} {dt:7.1f} s   JAX/numba throughput, end to end {nb_e2e / dt:5.2f}"
                  f"   (numba's run alone {nb['run'] / dt:5.2f})")
        info = json.loads((tmp / "study0" / "run.json").read_text())
        print(f"   chosen: {'; '.join(info.get('defaults', {}).get('reasons', []))}")
    if not args.no_cli:
        nb_marginal = nb["single"]["50.0"] - nb["single"]["5.0"]
        times = {}
        for d in (5, 50):
            cmd = [birotor, "simulate", "--duration", str(d), "--quiet", "--out", str(tmp / f"sim{d}")]
            run(cmd, env)  # compile into the cache
            times[d] = min(run(cmd, env) for _ in range(2))
        m = times[50] - times[5]
        print(f"\n2. birotor simulate: 50 s {times[50]:.2f} s, 5 s {times[5]:.2f} s (warm, best of 2): "
              f"45 s of flight cost {m:.2f} s = {m / nb_marginal:.0f}x numba's {nb_marginal * 1e3:.1f} ms "
              f"({m / 45000 * 1e6:.1f} against {nb_marginal / 45000 * 1e6:.2f} us a step)")
    print(f"\nload after {load()}")
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
