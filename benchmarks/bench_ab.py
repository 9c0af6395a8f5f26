"""Before/after timing of the paper plant, for a change to the loop.

Usage::

    git worktree add /tmp/base <commit-before>
    python benchmarks/bench_ab.py /tmp/base/src src        # alternates the two, twice each

Each tree is timed in its own process (the two cannot share one), alternating A, B, A, B so
that drift of a noisy machine hits both alike.  Printed per tree: the best of 5 single 50 s
CBFL flights on eq. (91) at 1 kHz (logging every step), the best of 3 batches of 256 flights of
10 s (``log_every=100``), and the ∫e² of the single flight, which must agree to the last bit
when the change is meant to keep results; the time of a 50 s flight with a new gain set (a
compilation where gains are constants); the MuJoCo plant's time per step of a 10 s flight; and
the marginal cost of 45 s of flight through ``birotor simulate`` (50 s less 5 s, warm cache,
best of 3; ``benchmarks/bench_e2e.py`` sets it against numba).
The last lines give the ratios B/A from the same run.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

ROUNDS = 2


def measure(src: str) -> dict[str, float]:
    """Time one source tree (run in a child process with ``src`` first on ``sys.path``)."""
    sys.path.insert(0, src)
    import jax

    jax.config.update("jax_enable_x64", True)
    import birotor

    v = birotor.paper_vehicle()
    ctrl = birotor.make_controller("cbfl", v)
    ref = birotor.make_reference("paraboloid")
    cfg = birotor.SimConfig(duration=50.0)
    birotor.simulate(ctrl, ref, cfg)  # compile
    single = []
    for _ in range(5):
        t = time.perf_counter()
        res = birotor.simulate(ctrl, ref, cfg)
        single.append(time.perf_counter() - t)
    cfg_b = birotor.SimConfig(duration=10.0, log_every=100)
    birotor.simulate_batch(ctrl, ref, cfg_b, n=256)
    batch = []
    for _ in range(3):
        t = time.perf_counter()
        birotor.simulate_batch(ctrl, ref, cfg_b, n=256)
        batch.append(time.perf_counter() - t)
    # a new gain set of the same controller: compiled again (constant gains) or not (gains as data)
    t = time.perf_counter()
    birotor.simulate(ctrl.replace_gains(kp=(2.2, 2.2, 2.0)), ref, cfg)
    new_gains = time.perf_counter() - t
    # the MuJoCo plant: a 10 s flight once compiled, per step
    cfg_m = birotor.SimConfig(duration=10.0, log_every=10)
    plant = birotor.make_plant("mujoco", v)
    birotor.simulate(ctrl, ref, cfg_m, plant=plant)
    t = time.perf_counter()
    birotor.simulate(ctrl, ref, cfg_m, plant=plant)
    mujoco_us = (time.perf_counter() - t) / cfg_m.n_steps * 1e6
    # the command line: what 45 s more of flight cost (50 s less 5 s; its log and file included)
    cli = {d: min(_cli(src, d) for _ in range(3)) for d in (5, 50)}
    return {"single_s": min(single), "batch_s": min(batch), "cli_marginal_s": cli[50] - cli[5],
            "traj_steps_per_s": 256 * cfg_b.n_steps / min(batch),
            "new_gains_s": new_gains, "mujoco_us_per_step": mujoco_us,
            "int_e_sq": float(res.metrics["int_e_sq"])}


def _cli(src: str, duration: int) -> float:
    """Wall time of ``birotor simulate --duration D`` of the tree ``src`` (a subprocess, the
    compilation cache of this process's runs; the first of three calls fills it)."""
    import os
    import tempfile

    code = ("import sys; sys.path.insert(0, sys.argv[1]); from birotor.cli import entry; "
            "sys.argv = ['birotor', *sys.argv[2:]]; entry()")
    cache = os.path.join(tempfile.gettempdir(), f"bench-ab-cache-{os.getpid()}")
    with tempfile.TemporaryDirectory() as out:
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", code, src, "simulate", "--duration", str(duration),
                        "--quiet", "--out", out], check=True, capture_output=True,
                       env={**os.environ, "BIROTOR_CACHE_DIR": cache})
        return time.perf_counter() - t


def main() -> int:
    if len(sys.argv) == 3 and sys.argv[1] == "--child":
        print(json.dumps(measure(sys.argv[2])))
        return 0
    if len(sys.argv) != 3:
        print(__doc__)
        return 2
    a, b = sys.argv[1], sys.argv[2]
    runs: dict[str, list[dict[str, float]]] = {a: [], b: []}
    for _ in range(ROUNDS):
        for src in (a, b):
            out = subprocess.run([sys.executable, __file__, "--child", src], capture_output=True,
                                 text=True, check=True)
            r = json.loads(out.stdout.strip().splitlines()[-1])
            runs[src].append(r)
            print(f"{src}: single 50 s {r['single_s']:.4f} s; batch 256 x 10 s {r['batch_s']:.4f} s "
                  f"({r['traj_steps_per_s'] / 1e6:.3f} M traj-steps/s); new gain set "
                  f"{r['new_gains_s']:.3f} s; MuJoCo {r['mujoco_us_per_step']:.1f} us/step; "
                  f"CLI 45 s of flight {r['cli_marginal_s']:.2f} s; "
                  f"int_e_sq={r['int_e_sq']!r}")
    best = {s: {k: min(x[k] for x in v) if k != "traj_steps_per_s" else max(x[k] for x in v)
                for k in v[0]} for s, v in runs.items()}
    print(f"ratio B/A single run time: {best[b]['single_s'] / best[a]['single_s']:.3f}")
    print(f"ratio B/A batch throughput: {best[b]['traj_steps_per_s'] / best[a]['traj_steps_per_s']:.3f}")
    print(f"ratio B/A a new gain set's 50 s flight: {best[b]['new_gains_s'] / best[a]['new_gains_s']:.3f}")
    mj = best[b]["mujoco_us_per_step"] / best[a]["mujoco_us_per_step"]
    print(f"ratio B/A MuJoCo time per step: {mj:.3f}")
    print(f"ratio B/A CLI marginal cost of 45 s of flight: "
          f"{best[b]['cli_marginal_s'] / best[a]['cli_marginal_s']:.3f}")
    print("int_e_sq bit-identical:", best[a]["int_e_sq"] == best[b]["int_e_sq"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
