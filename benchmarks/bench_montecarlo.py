"""Monte-Carlo throughput: trajectory-steps per second of the JAX batch against the batch size,
with actuators, wind and sensor noise on and off, and the peak memory, in one run.

Usage::

    python benchmarks/bench_montecarlo.py [--sizes 100,1000,10000] [--duration 1] [--repeat 2]

Each case flies CBFL on eq. (91) with the Table 1 vehicle (``gamma = 0.5`` N s/m so that the
wind acts), drawn masses (normal, 3 %), at 1 kHz, as ``birotor montecarlo`` does
(:func:`birotor.montecarlo.runner.run_chunk`: one chunk of N runs).  "on" adds first-order
motors (20 ms), a second-order servo (40 rad/s, 0.7, 3 rad/s), moderate Dryden turbulence in a
3 m/s wind and sensor noise (1 cm, 2 mrad) with a 5-step delay.  Each case is compiled and flown
once, then timed ``--repeat`` times (best kept).  The last lines give the on/off ratio per size
and the peak resident memory of the process (``ru_maxrss``).
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

ON = {
    "actuators": {"motor_tau": 0.02, "servo": "second", "servo_wn": 40.0, "servo_zeta": 0.7,
                  "tilt_rate_max": 3.0},
    "wind": {"mean": [3.0, 0.0, 0.0], "turbulence": "moderate"},
    "sensors": {"noise": {"x": 0.01, "y": 0.01, "z": 0.01, "phi": 0.002, "theta": 0.002, "psi": 0.002},
                "delay_steps": 5},
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="100,1000,10000")
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
    from birotor.experiment import resolve
    from birotor.montecarlo.runner import Study, run_chunk
    from birotor.montecarlo.uncertainty import uncertainty_from_mapping

    sizes = [int(s) for s in args.sizes.split(",")]
    print(f"CBFL on eq. (91), {args.duration:g} s at 1 kHz per run, drawn masses; best of {args.repeat}")
    rates: dict[tuple[str, int], float] = {}
    for case in ("off", "on"):
        sections = {"vehicle": {"gamma_x": 0.5, "gamma_y": 0.5, "gamma_z": 0.5},
                    "sim": {"duration": args.duration, "log_every": 100}, **(ON if case == "on" else {})}
        spec = resolve(sections)
        unc = uncertainty_from_mapping({"parameters": {"m": {"dist": "normal", "rel_std": 0.03}}},
                                       spec.vehicle, "bench")
        for n in sizes:
            study = Study(spec, n, unc, chunk=n)
            t0 = time.perf_counter()
            run_chunk(study, 0)
            first = time.perf_counter() - t0
            best = float("inf")
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                run_chunk(study, 0)
                best = min(best, time.perf_counter() - t0)
            steps = n * spec.sim.n_steps
            rates[case, n] = steps / best
            print(f"  {case:>3}  N = {n:6d}: {best:8.3f} s  {steps / best / 1e6:7.3f} M traj-steps/s  "
                  f"({best / steps * 1e9:6.0f} ns per trajectory-step; first call {first:.1f} s)")
    for n in sizes:
        print(f"ratio on/off throughput, N = {n}: {rates['on', n] / rates['off', n]:.2f}")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak resident memory: {peak:.0f} MiB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
