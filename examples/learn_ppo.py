"""Train PPO (rejax) on a birotor environment, then judge the learned policy beside the
model-based controllers on the same held-out flights.

Usage (the shipped policies were made by exactly these, ``birotor/data/learned/*.json`` records
each command)::

    python examples/learn_ppo.py hover --out runs/ppo-hover
    python examples/learn_ppo.py residual --out runs/ppo-residual

``hover``: hold a point from a perturbed start (1 m, 0.2 rad, 0.5 m/s, 0.5 rad/s) on the exact
rigid body with the example actuator lags, normalised virtual inputs as actions; judged against
LQR and CBFL flying the same 256 held-out starts.

The judge counts a flight as completed as ``birotor compare`` does: it flew to the end with
status ``ok`` or ``saturated`` (the environment's envelope, which ends training episodes, is off).

``residual``: a residual over LQR on eq. (91) in the robust conditions (rigid plant, drag
vehicle, actuator lags, 3 m/s wind with moderate turbulence, sensor noise), vehicles drawn from
the example uncertainty file; judged on the held-out draws of ``birotor compare`` (draw i, its
key, from the level start), beside LQR itself on the same flights.

Writes to ``--out``: ``curve.csv`` and ``learning-curve.png`` (mean return of 16 evaluation
episodes against environment steps), ``actor.npz`` (the trained actor and the observation
statistics), ``judge.json`` (completion with its Wilson interval, median int |e|^2 of the
completed flights, for the policy and the model-based controllers) and ``summary.md``.
``--timesteps`` and ``--judge`` shorten a run (the test suite trains for a few thousand steps).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

TASKS = {
    "hover": {
        "config": {"plant": {"name": "rigid"}, "actuators": {"motor_tau": 0.02, "servo": "second",
                                                             "servo_wn": 40.0, "servo_zeta": 0.7,
                                                             "tilt_rate_max": 3.0},
                   "controller": {"name": "lqr"}},
        "options": {"task": "hover", "action": "virtual"},
        "timesteps": 2_000_000,
        "baselines": ("lqr", "cbfl"),
    },
    "residual": {
        "config": "conditions",  # birotor/data/conditions/robust.toml, with LQR
        "options": {"task": "track", "action": "residual"},
        "timesteps": 1_000_000,
        "baselines": ("lqr",),
    },
}


def build(task: str, heldout: bool, controller: str | None = None, duration: float | None = None):
    """The task's environment; ``heldout``: the judge's (the held-out draws, and only the loop's
    statuses end a flight, as in ``birotor compare``); ``controller``: fly that controller as a
    zero residual (the model-based baselines, on the very flights of the policy)."""
    from birotor.compare import CONDITIONS, UNCERTAINTY
    from birotor.envs import make_functional

    t = TASKS[task]
    options = dict(t["options"])
    if t["config"] == "conditions":
        from birotor.experiment import load_config_file

        config = load_config_file(CONDITIONS)
        config["controller"] = {"name": controller or "lqr"}
        kw: dict = {"uncertainty": UNCERTAINTY}
        if heldout:
            from birotor.robust import HELDOUT_SEED_OFFSET

            kw["seed"] = HELDOUT_SEED_OFFSET
    else:
        config = json.loads(json.dumps(t["config"]))
        kw = {}
    if controller is not None:
        config["controller"] = {"name": controller}
        options["action"] = "residual"
    if duration is not None:
        config.setdefault("sim", {})["duration"] = duration
    if heldout:
        options["envelope"] = False
    return make_functional(config, **kw, **options)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Train PPO on a birotor environment and judge it.")
    p.add_argument("task", choices=sorted(TASKS))
    p.add_argument("--out", required=True)
    p.add_argument("--timesteps", type=int, default=None)
    p.add_argument("--judge", type=int, default=256, help="held-out flights to judge on")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=None, help="episode length in s (default: the task's)")
    a = p.parse_args(argv)

    import jax
    import jax.numpy as jnp

    from birotor.envs.baseline import judge, mean_action, save_actor, train_ppo
    from birotor.stats import wilson_interval

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t = TASKS[a.task]
    steps = a.timesteps or t["timesteps"]
    env = build(a.task, heldout=False, duration=a.duration)
    print(f"training PPO on {a.task}: {steps} environment steps ...", flush=True)
    tr = train_ppo(env, steps, seed=a.seed)
    print(f"trained in {tr.seconds:.0f} s; return {tr.returns[0]:.1f} -> {tr.returns[-1]:.1f}", flush=True)
    np.savetxt(out / "curve.csv", np.c_[tr.steps, tr.returns, tr.lengths], delimiter=",",
               header="env_steps,mean_return,mean_length", comments="")
    _figure(out / "learning-curve.png", tr, a.task)

    # judge: the same held-out flights for the policy and the model-based controllers
    held = build(a.task, heldout=True, duration=a.duration)
    n = a.judge
    keys, x0s = _flights(held, n, a.seed)
    rms = getattr(tr.state, "obs_rms_state", None)
    act = mean_action(tr.algo, tr.actor, rms)
    rows = {"ppo": judge(held, act, n, keys, x0s)}
    for name in t["baselines"]:
        base = build(a.task, heldout=True, controller=name, duration=a.duration)
        rows[name] = judge(base, lambda obs: jnp.zeros(4) * obs[0], n, keys, x0s)
    verdict = {}
    for name, r in rows.items():
        done = r["completed"]
        lo, hi = wilson_interval(int(done.sum()), n)
        verdict[name] = {"completed": int(done.sum()), "n": n, "wilson95": [lo, hi],
                         "median_int_e_sq": float(np.median(r["int_e_sq"][done])) if done.any() else None,
                         "mean_return": float(np.mean(r["return"]))}
    args = sys.argv[1:] if argv is None else argv
    header = {"task": a.task, "command": "python examples/learn_ppo.py " + " ".join(args),
              "timesteps": steps, "seconds": tr.seconds, "seed": a.seed, "settings": _plain(tr.settings),
              "judge": verdict, "written": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    save_actor(out / "actor.npz", tr, header)
    (out / "judge.json").write_text(json.dumps(header, indent=2) + "\n")
    lines = [f"# PPO on {a.task}", "", f"{steps} environment steps in {tr.seconds:.0f} s.", "",
             "| policy | completed (95 % Wilson) | median int e^2 [m^2 s] | mean return |",
             "|---|---|---|---|"]
    for name, v in verdict.items():
        med = "—" if v["median_int_e_sq"] is None else f"{v['median_int_e_sq']:.3g}"
        lo, hi = (100 * x for x in v["wilson95"])
        lines.append(f"| {name} | {v['completed']}/{n} ({lo:.1f}-{hi:.1f} %) "
                     f"| {med} | {v['mean_return']:.1f} |")
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    del jax
    return 0


def _plain(d):
    return json.loads(json.dumps(d, default=lambda o: list(o) if isinstance(o, tuple) else str(o)))


def _flights(env, n: int, seed: int):
    """The judged flights: for a task with draws, the draw set's keys and the config's start; for
    the hover task, ``n`` starts perturbed as the task's resets perturb them, and keys, from a
    seed of their own (never a training episode's)."""
    from birotor.noise import key_data

    if env.draws is not None:
        return np.asarray(env.draws.keys)[:n], None
    from birotor.conventions import STATE_NAMES

    p, att, v, r = env.options.perturbation()
    half = {"x": p, "y": p, "z": p, "phi": att, "theta": att, "psi": att, "x_dot": v, "y_dot": v,
            "z_dot": v, "phi_dot": r, "theta_dot": r, "psi_dot": r}
    rng = np.random.default_rng(10_000 + seed)
    w = np.array([half[k] for k in STATE_NAMES])
    x0s = np.asarray(env.default_params.x0) + w * rng.uniform(-1, 1, (n, 12))
    return np.stack([key_data(10_000 + seed, i) for i in range(n)]), x0s


def _figure(path: Path, tr, task: str) -> None:
    from birotor.figures import checked, plt

    fig, ax = plt.subplots(figsize=(6, 3.5), layout="constrained")
    ax.plot(tr.steps, tr.returns, marker="o", ms=3)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("mean return of 16 episodes")
    ax.set_title(f"PPO on {task}")
    ax.grid(alpha=0.3)
    checked(fig, path)


if __name__ == "__main__":
    raise SystemExit(main())
