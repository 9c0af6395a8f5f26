"""Gradient-based tuning against a derivative-free baseline, on the same objective and budget.

Usage::

    python benchmarks/bench_tune.py [--controller cbfl] [--trajectory paraboloid] [--duration 50]
                                    [--iterations 200] [--horizons 10,25,50] [--budget-s S]

1. **Adam through the simulator** (:func:`birotor.tune.tune`, as ``birotor tune`` runs it):
   ``--iterations`` gradient steps with the horizon schedule; its wall time (compilation
   included) and the objective it reaches on the full flight.
2. **Nelder-Mead** (``scipy.optimize.minimize``) on the same free coordinates
   (:class:`birotor.tune.GainSpace`, so its iterates are stable too) and the same objective on
   the full flight, evaluated by the jitted forward flight alone, for the same wall time as 1
   (or ``--budget-s``).

Printed: cost reached, wall time, evaluations, for both; the cost of the starting gains.  One
run each, on this machine; compare the two numbers of one run only.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--controller", default="cbfl")
    ap.add_argument("--trajectory", default="paraboloid")
    ap.add_argument("--duration", type=float, default=50.0)
    ap.add_argument("--iterations", type=int, default=200)
    ap.add_argument("--horizons", default=None, help="comma-separated stage lengths (default: tune's)")
    ap.add_argument("--budget-s", type=float, default=None, help="Nelder-Mead's wall time (default: Adam's)")
    a = ap.parse_args()

    import jax
    import jax.numpy as jnp
    from scipy.optimize import minimize

    from birotor.conventions import state_from_array
    from birotor.experiment import resolve
    from birotor.sensors import key_data
    from birotor.sim import float64
    from birotor.tune import GainSpace, Objective, make_loss, tune, tuning_controller
    from birotor.tuning import parse_horizons

    spec = resolve({"controller": {"name": a.controller}, "trajectory": {"kind": a.trajectory},
                    "sim": {"duration": a.duration}})
    schedule = parse_horizons(a.horizons, a.duration, spec.sim.dt)
    with float64():
        x0 = state_from_array(jnp.asarray(spec.x0, dtype=float))
        key = jnp.asarray(key_data(0))
        t0 = time.perf_counter()
        res = tune(spec.controller, spec.trajectory, spec.sim, spec.the_plant, x0, key, Objective(),
                   iterations=a.iterations, schedule=schedule)
        adam_s = time.perf_counter() - t0
        print(f"{a.controller} on {a.trajectory}, {a.duration:g} s flights, 1 kHz")
        print(f"start: objective {res.initial_cost:.6g}")
        print(f"adam: {a.iterations} gradients, schedule {[h for h, _ in schedule]}: objective "
              f"{res.best_cost:.6g} in {adam_s:.1f} s (compilation "
              f"{sum(s['compile_s'] or 0 for s in res.stages):.1f} s)")

        space = GainSpace(tuning_controller(spec.controller))
        loss = jax.jit(lambda th: make_loss(space, spec.trajectory, spec.sim, Objective(), spec.the_plant,
                                            x0, key, False)(a.duration)(th)[0])
        init = space.initial()
        names = list(init)
        sizes = [init[n].size for n in names]

        def unflat(z):
            out, i = {}, 0
            for n, k in zip(names, sizes, strict=True):
                out[n] = jnp.asarray(z[i:i + k])
                i += k
            return out

        z0 = np.concatenate([init[n] for n in names])
        t1 = time.perf_counter()
        loss(unflat(z0)).block_until_ready()
        compile_s = time.perf_counter() - t1
        budget = a.budget_s if a.budget_s is not None else adam_s
        evals, best = [0], [float("inf")]

        class _Done(Exception):
            pass

        def f(z):
            if time.perf_counter() - t1 > budget:
                raise _Done
            v = float(loss(unflat(z)))
            evals[0] += 1
            v = v if np.isfinite(v) else 1e12
            best[0] = min(best[0], v)
            return v

        try:
            minimize(f, z0, method="Nelder-Mead", options={"maxfev": 10**9, "adaptive": True})
        except _Done:
            pass
        nm_s = time.perf_counter() - t1
        print(f"nelder-mead: {evals[0]} forward flights: objective {best[0]:.6g} in {nm_s:.1f} s "
              f"(compilation {compile_s:.1f} s)")
        print(f"ratio of the costs reached (adam / nelder-mead): {res.best_cost / best[0]:.3f}")


if __name__ == "__main__":
    main()
