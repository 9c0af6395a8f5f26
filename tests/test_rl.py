"""The learning baseline (birotor.envs.baseline, examples/learn_ppo.py): a short, seeded PPO run
improves the return, the judge flies the held-out flights of ``birotor compare``, the example
runs as written.  All compile a PPO training or a batch of episodes (about a minute each): slow."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from birotor.envs import make_functional

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow  # compiles and runs a PPO training of 40,960 steps (about 1 min)
def test_short_ppo_run_improves_the_return():
    """PPO (rejax) on the hover task (0.5 s episodes of 20 steps on the paper's plant, seed 0):
    the initial policy falls out of the envelope (mean return -4.5, 16 of 20 steps); after 10
    updates the evaluation episodes fly (nearly all) to the end, with a return better by more
    than 2."""
    from birotor.envs.baseline import train_ppo

    env = make_functional({"sim": {"duration": 0.5}}, task="hover", action="virtual", hold=25)
    tr = train_ppo(env, 40_960, seed=0, eval_freq=4096, num_envs=64, num_steps=32)
    assert tr.returns.shape == tr.steps.shape == (11,)
    assert tr.lengths[0] < env.n_steps - 1
    assert np.mean(tr.returns[-3:]) > tr.returns[0] + 2.0
    assert np.mean(tr.lengths[-3:]) >= 0.95 * env.n_steps


@pytest.mark.slow  # compiles a batch of episodes and a batch of simulations (about 1 min)
def test_judge_flies_the_draws_of_simulate_batch():
    """The judge with a zero residual on CBFL flies draw i with key i from the config's start:
    the same runs as ``simulate_batch`` of CBFL on those vehicles and keys (completion, int e^2)."""
    from birotor.envs.baseline import judge
    from birotor.sim import simulate_batch

    unc = ROOT / "examples" / "uncertainty.toml"
    env = make_functional({"sim": {"duration": 1.0}}, uncertainty=unc, draws=4, envelope=False)
    n = 4
    got = judge(env, lambda obs: jnp.zeros(4) * obs[0], n)
    spec, ds = env.spec, env.draws
    res = simulate_batch(spec.controller, spec.trajectory, spec.sim, env.default_params.plants,
                         np.tile(spec.x0, (n, 1)),
                         sensors=spec.sensors, keys=np.asarray(ds.keys), wind=spec.wind)
    done = np.asarray([s.name in ("OK", "SATURATED") for s in res.statuses()])
    assert np.array_equal(got["completed"], done)
    np.testing.assert_allclose(got["int_e_sq"], res.metrics["int_e_sq"], rtol=1e-10)


@pytest.mark.slow  # trains PPO for 8,192 steps and judges it on 8 flights (about 2 min)
def test_learn_ppo_example_runs_as_written(tmp_path):
    out = tmp_path / "ppo"
    cmd = [sys.executable, str(ROOT / "examples" / "learn_ppo.py"), "hover", "--out", str(out),
           "--timesteps", "8192", "--duration", "1", "--judge", "8"]
    subprocess.run(cmd, check=True, cwd=ROOT, capture_output=True, timeout=900)
    for name in ("curve.csv", "learning-curve.png", "actor.npz", "judge.json", "summary.md"):
        assert (out / name).is_file(), name
    verdict = json.loads((out / "judge.json").read_text())["judge"]
    assert set(verdict) == {"ppo", "lqr", "cbfl"} and all(v["n"] == 8 for v in verdict.values())
    assert verdict["lqr"]["completed"] == 8  # LQR recovers from every perturbed start
