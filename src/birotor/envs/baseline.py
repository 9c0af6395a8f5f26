"""A learning baseline: PPO from ``rejax`` on the functional environment, and its judge.

:func:`train_ppo` trains rejax's PPO (a Gaussian policy and a value network, two hidden layers)
on a :class:`~birotor.envs.core.FunctionalEnv`, the whole training one compiled JAX program;
its learning curve is the mean return of evaluation episodes at every ``eval_freq`` steps.
:func:`judge` flies a policy (the mean of the Gaussian, no exploration noise) over the held-out
draws exactly as ``birotor compare`` flies its entrants (draw ``i`` of the held-out seed, its
raw key, the config's start, no perturbation), so a learned policy is compared with the
model-based controllers on the same flights: completion with its Wilson interval and the
median ``int |e|^2`` of the completed flights.

rejax is an optional dependency (``pip install birotor[rl]``); without it :func:`train_ppo`
refuses in one line.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from birotor.config import ConfigError
from birotor.envs.core import FunctionalEnv
from birotor.sim.outcome import Status
from birotor.sim.settings import float64

#: PPO's settings unless given (rejax's names).
PPO_DEFAULTS: dict[str, Any] = {
    "num_envs": 64, "num_steps": 64, "num_epochs": 4, "num_minibatches": 8, "learning_rate": 3e-4,
    "max_grad_norm": 0.5, "gamma": 0.99, "gae_lambda": 0.95, "clip_eps": 0.2, "ent_coef": 0.0,
    "vf_coef": 0.5, "normalize_observations": False, "normalize_rewards": False,
    "agent_kwargs": {"hidden_layer_sizes": (64, 64), "activation": "tanh"},
}
#: The exploration noise's initial log standard deviation (normalised actions).
INIT_LOG_STD = -1.5
#: Evaluation episodes per point of the learning curve.
EVAL_EPISODES = 16


@dataclasses.dataclass
class Trained:
    """A training's outcome: the actor's parameters, the learning curve (environment steps, mean
    return, mean episode length of :data:`EVAL_EPISODES` evaluation episodes), its settings and
    wall time (compilation included)."""

    actor: Any
    steps: np.ndarray
    returns: np.ndarray
    lengths: np.ndarray
    settings: dict[str, Any]
    seconds: float
    algo: Any = None
    state: Any = None  # rejax's train state (its obs_rms_state normalises the observations)


def _rejax() -> Any:
    try:
        import rejax
    except ImportError:
        raise ConfigError("the learning baseline needs rejax: pip install 'birotor[rl]'") from None
    return rejax


def train_ppo(env: FunctionalEnv, total_timesteps: int, seed: int = 0, eval_freq: int | None = None,
              init_log_std: float = INIT_LOG_STD, **settings: Any) -> Trained:
    """Train PPO on ``env`` for ``total_timesteps`` environment steps (``settings``: rejax PPO's,
    over :data:`PPO_DEFAULTS`), from a policy whose exploration noise starts at
    ``exp(init_log_std)`` (rejax starts at 1, the whole action range: a bi-rotor driven by such
    noise tumbles within a second, before anything is learned)."""
    rejax = _rejax()
    from rejax.evaluate import evaluate
    cfg = {**PPO_DEFAULTS, **settings}
    cfg["agent_kwargs"] = dict(cfg["agent_kwargs"])
    if eval_freq is None:
        eval_freq = max(total_timesteps // 20, cfg["num_envs"] * cfg["num_steps"])
    n_steps = env.n_steps

    def eval_callback(algo: Any, ts: Any, rng: Any) -> Any:
        return evaluate(algo.make_act(ts), rng, env, algo.env_params, EVAL_EPISODES, n_steps)

    t0 = time.perf_counter()
    with float64():
        algo = rejax.PPO.create(env=env, env_params=env.default_params, total_timesteps=int(total_timesteps),
                                eval_freq=int(eval_freq), **cfg)
        algo = algo.replace(eval_callback=eval_callback)
        ts0 = algo.init_state(jax.random.PRNGKey(seed))
        params = ts0.actor_ts.params
        inner = dict(params["params"])
        inner["action_log_std"] = jnp.full_like(inner["action_log_std"], init_log_std)
        ts0 = ts0.replace(actor_ts=ts0.actor_ts.replace(params={**params, "params": inner}))
        ts, (lengths, returns) = jax.jit(algo.train)(train_state=ts0)
        jax.block_until_ready(ts)
    seconds = time.perf_counter() - t0
    returns, lengths = np.asarray(returns, float), np.asarray(lengths, float)
    steps = np.arange(returns.shape[0]) * eval_freq
    return Trained(ts.actor_ts.params, steps, returns.mean(axis=1), lengths.mean(axis=1),
                   {**cfg, "total_timesteps": int(total_timesteps), "eval_freq": int(eval_freq),
                    "seed": seed, "init_log_std": init_log_std},
                   seconds, algo, ts)


def mean_action(algo: Any, actor_params: Any, obs_rms: Any = None) -> Any:
    """The deterministic policy of a trained actor: ``obs -> clip(mean)`` (observations
    normalised as in training)."""
    actor = algo.actor

    def act(obs: Any) -> Any:
        if obs_rms is not None:
            obs = algo.normalize_obs(obs_rms, obs)
        mean = actor.apply(actor_params, obs[None], method=lambda m, o: m.action_mean(m.features(o)))
        return jnp.clip(mean[0], -1.0, 1.0)

    return act


def judge(env: FunctionalEnv, act: Any, n: int, keys: np.ndarray | None = None,
          x0s: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Fly ``act`` (``obs -> action``, pure) over runs ``0 .. n-1``: run ``i`` flies draw
    ``i mod M`` of ``env``'s ``M`` drawn vehicles from ``x0s[i]`` (default: the config's start, no
    perturbation) with the raw key ``keys[i]`` (default: the draw set's keys, as ``birotor
    compare`` flies them).  Returns per run: ``completed`` (flew to the end without a loop
    failure or an envelope exit), ``int_e_sq``, ``return``, ``status``, ``envelope`` and
    ``end_time``."""
    if keys is None:
        ds = getattr(env, "draws", None)
        if ds is None:
            raise ConfigError("judge: give the runs' keys, or an environment built with draws")
        keys = np.asarray(ds.keys)[:n]
    if len(keys) != n or (x0s is not None and np.shape(x0s) != (n, 12)):
        raise ConfigError(f"judge: {n} runs need {n} keys and starts, got {len(keys)} and "
                          f"{None if x0s is None else np.shape(x0s)}")
    params = env.default_params
    if x0s is None:
        x0s = np.tile(np.asarray(params.x0), (n, 1))

    def episode(draw: Any, key: Any, x0: Any) -> tuple:
        obs, st = env.start(params, draw, x0, key)

        def body(c: tuple, _: Any) -> tuple:
            obs, st, ret, done, term, info = c
            o2, st2, r, te, tr, inf2 = env.step_env(key, st, act(obs), params)
            keep = lambda a, b: jnp.where(done, b, a)
            info = jax.tree_util.tree_map(keep, inf2, info)
            return (keep(o2, obs), jax.tree_util.tree_map(keep, st2, st), ret + jnp.where(done, 0.0, r),
                    done | te | tr, term | (te & ~done), info), None

        info0 = {"status": jnp.asarray(0, jnp.int32), "envelope": jnp.asarray(0, jnp.int32),
                 "end_time": jnp.asarray(0.0), "draw": jnp.asarray(0, jnp.int32)}
        c0 = (obs, st, jnp.asarray(0.0), jnp.asarray(False), jnp.asarray(False), info0)
        (_, st, ret, _, term, info), _ = jax.lax.scan(body, c0, None, env.n_steps)
        acc = st.carry.acc
        return ret, term, acc[2] + acc[3] + acc[4], info

    with float64():
        ret, term, e2, info = jax.jit(jax.vmap(episode))(jnp.arange(n) % env.n_draws, jnp.asarray(keys),
                                                          jnp.asarray(x0s, jnp.float64))
    status = np.asarray(info["status"])
    return {"completed": ~np.asarray(term) & (status <= Status.SATURATED), "int_e_sq": np.asarray(e2),
            "return": np.asarray(ret), "status": status, "envelope": np.asarray(info["envelope"]),
            "end_time": np.asarray(info["end_time"])}


def save_actor(path: Path, trained: Trained, header: dict[str, Any]) -> None:
    """The actor's parameters (and the observation statistics) as ``.npz`` with a JSON header."""
    import json

    leaves, _ = jax.tree_util.tree_flatten_with_path(trained.actor)
    arrays = {jax.tree_util.keystr(k): np.asarray(v) for k, v in leaves}
    np.savez_compressed(path, __header__=np.asarray(json.dumps(header)), **arrays)


__all__ = ["EVAL_EPISODES", "PPO_DEFAULTS", "Trained", "judge", "mean_action", "save_actor", "train_ppo"]
