"""Gymnasium 1.x environments over :class:`~birotor.envs.core.FunctionalEnv`: one
(:class:`BirotorEnv`) and a batch stepped in one compiled call (:class:`BirotorVectorEnv`, with
Gymnasium's next-step autoreset).

Seeding: ``reset(seed=s)`` seeds the environment's generator (:func:`gymnasium.utils.seeding.
np_random`), and every reset draws the episode's key from it, so the same seed gives the same
episodes.  Sub-environment ``i`` of a vector environment reset with ``seed=s`` is the single
environment reset with ``seed=s + i`` (its later episodes too), as Gymnasium's own vector
environments seed theirs.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector.utils import batch_space
from gymnasium.vector.vector_env import AutoresetMode

from birotor.config import ConfigError, shorten
from birotor.envs.core import ENVELOPE_REASONS, FunctionalEnv
from birotor.envs.make import make_functional
from birotor.sim.outcome import Status
from birotor.sim.settings import float64


def _key(gen: np.random.Generator) -> np.ndarray:
    """An episode's key (2 uint32) from an environment's generator."""
    return gen.integers(0, 2**32, size=2, dtype=np.uint32)


def _space(box: Any) -> gymnasium.spaces.Box:
    return gymnasium.spaces.Box(np.asarray(box.low, np.float32), np.asarray(box.high, np.float32),
                                dtype=np.float32)


def _action(action: Any, shape: tuple[int, ...], source: str) -> np.ndarray:
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{source}: an action must be numbers of shape {shape}, "
                          f"got {shorten(action)}") from None
    if a.shape != shape:
        raise ConfigError(f"{source}: an action must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{source}: an action must be finite, got {shorten(a.tolist())}")
    return a


def describe(status: int, envelope: int) -> str:
    """Why an episode ended, in words: the loop's status or the environment's envelope."""
    if envelope:
        return ENVELOPE_REASONS[envelope]
    return str(Status(status))


class BirotorEnv(gymnasium.Env):
    """One bi-rotor (``birotor/Track-v0``, ``birotor/Hover-v0``): the arguments of
    :func:`birotor.envs.make_functional`.  ``info`` holds ``status`` (the loop's,
    :class:`birotor.sim.Status`, as a word), ``reason`` (why it terminated: the status or the
    envelope; empty while it flies), ``end_time`` (s) and ``draw`` (the vehicle drawn)."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, config: Any = None, **kwargs: Any) -> None:
        self.env: FunctionalEnv = make_functional(config, **kwargs)
        self.params = self.env.default_params
        self.observation_space = _space(self.env.observation_space())
        self.action_space = _space(self.env.action_space())
        self._reset = jax.jit(self.env.reset_env)
        self._step = jax.jit(self.env.step_env)
        self._state: Any = None
        self._dummy = np.zeros(2, np.uint32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if options:
            raise ConfigError(f"birotor env reset: takes no options, got {shorten(options)} (the "
                              "environment's options are given to gymnasium.make)")
        with float64():
            obs, self._state = self._reset(jnp.asarray(_key(self.np_random)), self.params)
            return np.asarray(obs), {"draw": int(self._state.draw)}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._state is None:
            raise ConfigError("birotor env step: call reset() first")
        a = _action(action, self.action_space.shape, "birotor env step")
        with float64():
            obs, self._state, r, term, trunc, info = self._step(self._dummy, self._state, a, self.params)
            obs, r, term, trunc = np.asarray(obs), float(r), bool(term), bool(trunc)
            st, env = int(info["status"]), int(info["envelope"])
            return obs, r, term, trunc, {"status": str(Status(st)),
                                         "reason": describe(st, env) if term else "",
                                         "end_time": float(info["end_time"]), "draw": int(info["draw"])}


class BirotorVectorEnv(gymnasium.vector.VectorEnv):
    """``num_envs`` bi-rotors stepped in one compiled call (``vmap`` of the functional
    environment), with Gymnasium's next-step autoreset: the step after an episode ended resets
    that sub-environment (its action is ignored; reward 0, not terminated, not truncated).  The
    other arguments are those of :func:`birotor.envs.make_functional`.  ``info`` holds arrays:
    ``status`` (int, :class:`birotor.sim.Status`), ``envelope`` (an index into
    :data:`birotor.envs.ENVELOPE_REASONS`), ``end_time`` and ``draw``."""

    metadata: dict[str, Any] = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, config: Any = None, **kwargs: Any) -> None:
        if (isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer))
                or not 1 <= num_envs <= 1_000_000):
            raise ConfigError(f"birotor vector env: num_envs must be an integer in [1, 1000000], got "
                              f"{shorten(num_envs)}")
        self.num_envs = int(num_envs)
        self.env: FunctionalEnv = make_functional(config, **kwargs)
        self.params = self.env.default_params
        self.single_observation_space = _space(self.env.observation_space())
        self.single_action_space = _space(self.env.action_space())
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        env = self.env

        def step(key: Any, state: Any, action: Any, renew: Any, params: Any) -> tuple:
            obs, st, r, term, trunc, info = env.step_env(key, state, action, params)
            obs_r, st_r = env.reset_env(key, params)
            pick = lambda a, b: jnp.where(renew, a, b)
            return (pick(obs_r, obs), jax.tree_util.tree_map(pick, st_r, st), jnp.where(renew, 0.0, r),
                    term & ~renew, trunc & ~renew, {k: pick(jnp.zeros_like(v), v) for k, v in info.items()})

        self._reset = jax.jit(jax.vmap(env.reset_env, in_axes=(0, None)))
        self._step = jax.jit(jax.vmap(step, in_axes=(0, 0, 0, 0, None)))
        self._state: Any = None
        self._gens: list[np.random.Generator] = []
        self._renew = np.zeros(self.num_envs, bool)

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        if options:
            raise ConfigError(f"birotor vector env reset: takes no options, got {shorten(options)}")
        if seed is None:
            seeds: list[int | None] = [None] * self.num_envs
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ConfigError(f"birotor vector env reset: {len(seeds)} seeds for {self.num_envs} "
                                  "environments")
        self._gens = [seeding.np_random(s)[0] for s in seeds]
        keys = np.stack([_key(g) for g in self._gens])
        with float64():
            obs, self._state = self._reset(jnp.asarray(keys), self.params)
            self._renew = np.zeros(self.num_envs, bool)
            return np.asarray(obs), {"draw": np.asarray(self._state.draw)}

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if self._state is None:
            raise ConfigError("birotor vector env step: call reset() first")
        a = _action(actions, self.action_space.shape, "birotor vector env step")
        keys = np.stack([_key(g) if r else np.zeros(2, np.uint32) for g, r in zip(self._gens, self._renew,
                                                                                    strict=True)])
        with float64():
            obs, self._state, r, term, trunc, info = self._step(jnp.asarray(keys), self._state, a,
                                                                jnp.asarray(self._renew), self.params)
            term, trunc = np.asarray(term), np.asarray(trunc)
            self._renew = term | trunc
            return (np.asarray(obs), np.asarray(r, np.float64), term, trunc,
                    {k: np.asarray(v) for k, v in info.items()})


__all__ = ["BirotorEnv", "BirotorVectorEnv", "describe"]
