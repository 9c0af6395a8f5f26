"""The gradient of a whole flight with respect to the gains, against the flight alone.

Usage::

    python benchmarks/bench_gradient.py [--controller cbfl] [--durations 1,5,50] [--checkpoint]

For each duration, CBFL (or ``--controller``) on eq. (91) at 1 kHz from the paper's initial
state, ``sim.series = "none"``, ``unroll = 1``: the jitted forward flight
(:func:`birotor.make_flight`) and the jitted ``value_and_grad`` of its ``int e^2`` (Table 4)
with respect to the controller, each compiled by a first call (its time printed), then timed
as the best of ``--repeat`` calls.  Printed: the times, their ratio (the issue's target: the
gradient within 5x the flight) and the peak resident memory of this process after each
measurement (``VmHWM``; the target is 2 GiB).  ``--checkpoint`` makes every control step a
``jax.checkpoint`` (the reverse pass keeps only the carries).  Each duration runs in its own
process, so the peaks do not mix.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time


def _peak_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def measure(controller: str, duration: float, checkpoint: bool, repeat: int) -> dict:
    import jax
    import jax.numpy as jnp

    import birotor
    from birotor.conventions import state_from_array
    from birotor.experiment import resolve
    from birotor.sensors import key_data

    spec = resolve({"controller": {"name": controller}, "trajectory": {"kind": "paraboloid"},
                    "sim": {"duration": duration, "series": "none", "unroll": 1}})
    flight = birotor.make_flight(spec.trajectory, spec.sim, limited=False, checkpoint=checkpoint)
    out: dict = {"duration": duration, "checkpoint": checkpoint}
    with jax.enable_x64(True):
        x0, key = state_from_array(jnp.asarray(spec.x0, dtype=float)), jnp.asarray(key_data(0))

        def cost(c):
            acc = flight(c, spec.the_plant, x0, key)["acc"]
            return acc[2] + acc[3] + acc[4]

        for name, f in (("flight", jax.jit(cost)), ("gradient", jax.jit(jax.value_and_grad(cost)))):
            t0 = time.perf_counter()
            jax.block_until_ready(f(spec.controller))
            out[f"{name}_first_s"] = time.perf_counter() - t0
            best = float("inf")
            for _ in range(repeat):
                t0 = time.perf_counter()
                r = jax.block_until_ready(f(spec.controller))
                best = min(best, time.perf_counter() - t0)
            out[f"{name}_s"] = best
            out[f"{name}_peak_mb"] = _peak_mb()
        out["int_e_sq"] = float(r[0])
        out["grad_kp"] = [float(g) for g in r[1].gains.kp]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--controller", default="cbfl")
    ap.add_argument("--durations", default="1,5,50")
    ap.add_argument("--checkpoint", action="store_true")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(measure(args.controller, float(args.child), args.checkpoint, args.repeat)))
        return
    print(f"{'T (s)':>6} {'ckpt':>5} {'flight':>9} {'gradient':>9} {'ratio':>6} {'compile f/g (s)':>16} "
          f"{'peak MB f/g':>13}  int e^2, d/dkp")
    for d in args.durations.split(","):
        cmd = [sys.executable, __file__, "--child", d, "--controller", args.controller,
               "--repeat", str(args.repeat)] + (["--checkpoint"] if args.checkpoint else [])
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode:
            why = p.stderr.strip().splitlines()[-1] if p.stderr.strip() else f"exit {p.returncode}"
            print(f"{float(d):6g} failed: {why}")
            continue
        r = json.loads(p.stdout.strip().splitlines()[-1])
        print(f"{r['duration']:6g} {str(r['checkpoint']):>5} {r['flight_s']:8.3f}s {r['gradient_s']:8.3f}s "
              f"{r['gradient_s'] / r['flight_s']:6.2f} "
              f"{r['flight_first_s']:7.1f}/{r['gradient_first_s']:<7.1f} "
              f"{r['flight_peak_mb']:6.0f}/{r['gradient_peak_mb']:<6.0f}  {r['int_e_sq']:.6g}, "
              f"{', '.join(f'{g:.4g}' for g in r['grad_kp'])}", flush=True)


if __name__ == "__main__":
    main()
