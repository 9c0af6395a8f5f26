"""Throughput of the functional environment against ``simulate_batch``, in one run.

Usage::

    python benchmarks/bench_envs.py [--batch 4096] [--seconds 2] [--hold 10] [--plant paper]
        [--action residual] [--repeat 2]

Both fly CBFL on eq. (91) (the environment: with a zero residual, so the very same closed loop)
for ``--seconds`` of simulated time at 1 kHz, ``--batch`` runs at once, each from its own start
(x offset by up to 0.1 m, so that the batch is a batch):

* **env**: ``jit(vmap(scan(step_env)))`` over the episode's environment steps (each holds the
  action ``--hold`` control periods), actions computed inside the scan (zero), observations and
  rewards formed at every environment step, as a learner's rollout would;
* **simulate_batch**: :func:`birotor.simulate_batch` with ``series = "none"`` (no rows logged),
  its per-batch Python work included.

Each is compiled and flown once, then timed ``--repeat`` times (best kept).  Printed: simulator
steps per second (runs x control steps / wall time) of each, and their ratio.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import time

import numpy as np


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batch", type=int, default=4096)
    p.add_argument("--seconds", type=float, default=2.0)
    p.add_argument("--hold", type=int, default=10)
    p.add_argument("--plant", default="paper")
    p.add_argument("--action", default="residual")
    p.add_argument("--repeat", type=int, default=2)
    a = p.parse_args()

    import jax
    import jax.numpy as jnp

    import birotor
    from birotor.envs import make_functional
    from birotor.noise import key_data
    from birotor.sim.settings import float64

    config = {"sim": {"duration": a.seconds}, "plant": {"name": a.plant}}
    env = make_functional(config, task="track", action=a.action, hold=a.hold)
    spec, params, n = env.spec, env.default_params, a.batch

    def rollout(keys: jax.Array, x0s: jax.Array) -> jax.Array:
        def one(key: jax.Array, x0: jax.Array) -> jax.Array:
            obs, st = env.start(params, 0, x0, key)

            def body(c: tuple, _: None) -> tuple:
                obs, st, ret = c
                obs, st, r, _, _, _ = env.step_env(key, st, jnp.zeros(4) * obs[0], params)
                return (obs, st, ret + r), None

            (_, st, ret), _ = jax.lax.scan(body, (obs, st, jnp.asarray(0.0)), None, env.n_steps)
            return ret
        return jax.vmap(one)(keys, x0s)

    keys = jnp.asarray(np.stack([key_data(0, i) for i in range(n)]))
    # each run its own start (0.1 m apart at most): a batch whose runs were all equal would fly
    # one run broadcast (vmap batches only what depends on the batched inputs)
    x0 = np.tile(np.asarray(spec.x0), (n, 1))
    x0[:, 0] += np.linspace(-0.1, 0.1, n)
    steps = n * env.cfg.n_steps
    with float64():
        f = jax.jit(rollout)
        t0 = time.perf_counter()
        jax.block_until_ready(f(keys, jnp.asarray(x0)))
        first_env = time.perf_counter() - t0
        env_s = min(_time(lambda: jax.block_until_ready(f(keys, jnp.asarray(x0)))) for _ in range(a.repeat))
    cfg = dataclasses.replace(spec.sim, series="none")
    plants = spec.the_plant.replace_vehicle(birotor.stack_vehicles([spec.vehicle] * n))
    fly = lambda: birotor.simulate_batch(spec.controller, spec.trajectory, cfg, plants, x0,
                                         sensors=spec.sensors, keys=np.asarray(keys), wind=spec.wind)
    t0 = time.perf_counter()
    fly()
    first_sim = time.perf_counter() - t0
    sim_s = min(_time(fly) for _ in range(a.repeat))
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs; plant {a.plant}, "
          f"batch {n}, {a.seconds:g} s at 1 kHz, hold {a.hold}, action {a.action}")
    print(f"env (jit vmap scan of step_env): {steps / env_s / 1e6:.3f} M simulator steps/s "
          f"({env_s:.2f} s; first call with compilation {first_env:.1f} s)")
    print(f"simulate_batch (series none):    {steps / sim_s / 1e6:.3f} M simulator steps/s "
          f"({sim_s:.2f} s; first call with compilation {first_sim:.1f} s)")
    print(f"ratio env / simulate_batch: {sim_s / env_s:.2f}")


def _time(f) -> float:
    t0 = time.perf_counter()
    f()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
