"""Learning environments: Gymnasium 1.x and pure JAX (the gymnax convention).

Three ways in, on the same components as ``birotor simulate`` (plant, vehicle, actuators, wind,
sensors, reference and uncertainty from the same files):

* ``gymnasium.make("birotor/Track-v0")`` (or ``"birotor/Hover-v0"``) after ``import
  birotor.envs``, or ``gymnasium.make("birotor.envs:birotor/Track-v0")`` without it:
  :class:`BirotorEnv`;
* ``gymnasium.make_vec("birotor/Track-v0", num_envs=4096, vectorization_mode="vector_entry_point")``:
  :class:`BirotorVectorEnv`, the whole batch in one compiled call;
* :func:`make_functional`: :class:`FunctionalEnv`, pure functions ``reset(key, params)`` and
  ``step(key, state, action, params)`` that a JAX learner jits with its training loop.

Tasks (``task``): ``"hover"``, hold a point from a perturbed start at the hover trim (10 s by
default); ``"track"``, follow the config's reference (eq. 89-91, waypoints).  Actions
(``action``): ``"actuators"``, ``"virtual"`` or ``"residual"`` on the config's controller
(:mod:`birotor.envs.policy`).  The observation, reward, termination and scaling are documented
in :mod:`birotor.envs.core` and ``docs/envs.md``.
"""

from __future__ import annotations

from birotor.envs.core import (
    ENVELOPE_REASONS,
    N_OBS,
    OBS_NAMES,
    TASKS,
    Box,
    EnvOptions,
    EnvParams,
    EnvState,
    FunctionalEnv,
)
from birotor.envs.make import make_functional
from birotor.envs.policy import ACTIONS, ActionScales, PolicyController

#: The registered environments: id -> the task they fly.
ENV_IDS = {"birotor/Track-v0": "track", "birotor/Hover-v0": "hover"}


def register_envs() -> None:
    """Register :data:`ENV_IDS` with Gymnasium (done on ``import birotor.envs``; again is a no-op)."""
    import gymnasium

    for env_id, task in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point="birotor.envs.gym:BirotorEnv",
                               vector_entry_point="birotor.envs.gym:BirotorVectorEnv",
                               kwargs={"task": task})


def __getattr__(name: str):  # the Gymnasium classes import gymnasium: only when asked for
    if name in ("BirotorEnv", "BirotorVectorEnv"):
        from birotor.envs import gym

        return getattr(gym, name)
    raise AttributeError(f"module 'birotor.envs' has no attribute {name!r}")


register_envs()

__all__ = ["ACTIONS", "ENVELOPE_REASONS", "ENV_IDS", "N_OBS", "OBS_NAMES", "TASKS", "ActionScales",
           "BirotorEnv", "BirotorVectorEnv", "Box", "EnvOptions", "EnvParams", "EnvState",
           "FunctionalEnv", "PolicyController", "make_functional", "register_envs"]
