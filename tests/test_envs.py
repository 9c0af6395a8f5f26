"""The learning environments (birotor.envs): Gymnasium's checker, reproducible episodes, the
vector environment against single ones, the functional environment against ``simulate``, bounded
spaces, termination with its reason, and bad options refused.

The episodes are short (1 s of the paper's plant, actions held 10 ms) so that the compiled
environments are shared by the tests of this file."""

from __future__ import annotations

import functools

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import birotor
import birotor.envs
from birotor.allocation import actuators_from_inputs
from birotor.config import ConfigError
from birotor.conventions import State
from birotor.envs import BirotorEnv, BirotorVectorEnv, make_functional
from birotor.envs.policy import ActionScales, PolicyController, actuators_of_action
from birotor.noise import key_data
from birotor.sim.settings import float64

SHORT = {"sim": {"duration": 1.0}}
HOVER = {"sim": {"duration": 0.5}}
#: Environment steps of 25 ms: 20 per hover episode.
HOLD = 25


@functools.cache
def _env(task: str = "track", action: str = "residual") -> BirotorEnv:
    return BirotorEnv(HOVER if task == "hover" else SHORT, task=task, action=action, hold=HOLD)


def _episode(env: gymnasium.Env, seed: int, actions: np.ndarray) -> list[tuple]:
    obs, _ = env.reset(seed=seed)
    out = [(obs, 0.0, False, False)]
    for a in actions:
        obs, r, term, trunc, _ = env.step(a)
        out.append((obs, r, term, trunc))
        if term or trunc:
            break
    return out


@pytest.mark.parametrize("task, action", [("track", "residual"), ("hover", "actuators"),
                                          ("hover", "virtual")])
def test_check_env_passes(task, action):
    """Gymnasium's own checker passes on each task (spaces, seeding, determinism, API)."""
    env = _env(task, action)
    check_env(env, skip_render_check=True)


def test_registered_ids_make_the_environments():
    """``gymnasium.make`` by id (and by ``module:id`` without the import) builds the environment
    with its task; ``make_vec`` with the vector entry point builds the vector environment."""
    env = gymnasium.make("birotor/Hover-v0", config=HOVER)
    assert env.unwrapped.env.options.task == "hover"
    env2 = gymnasium.make("birotor.envs:birotor/Track-v0", config=SHORT)
    assert env2.unwrapped.env.options.task == "track"
    venv = gymnasium.make_vec("birotor/Track-v0", num_envs=2, vectorization_mode="vector_entry_point",
                              config=SHORT)
    assert isinstance(venv.unwrapped if hasattr(venv, "unwrapped") else venv, BirotorVectorEnv)
    assert venv.observation_space.shape == (2, birotor.envs.N_OBS)


def test_same_seed_same_episode():
    """The same seed and actions give bit-identical episodes; another seed another start."""
    env = _env("hover", "actuators")
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 0.3, (30, 4))
    a, b = _episode(env, 7, actions), _episode(env, 7, actions)
    for (o1, r1, *_), (o2, r2, *_) in zip(a, b, strict=True):
        assert np.array_equal(o1, o2) and r1 == r2
    c = _episode(env, 8, actions)
    assert not np.array_equal(a[0][0], c[0][0])


def test_vector_equals_single_environments():
    """Sub-environment i of a vector environment reset with seed s is the single environment reset
    with seed s + i, through an autoreset (next-step: the step after the end resets, reward 0)."""
    n, seed = 2, 11
    venv = BirotorVectorEnv(n, HOVER, task="hover", action="actuators", hold=HOLD)
    single = _env("hover", "actuators")
    rng = np.random.default_rng(1)
    steps = single.env.n_steps + 3  # at least one episode, its autoreset step and two more
    actions = rng.uniform(-0.05, 0.05, (steps, n, 4))
    obs, _ = venv.reset(seed=seed)
    got = [[(obs[i], 0.0, False, False)] for i in range(n)]
    for a in actions:
        obs, r, term, trunc, _ = venv.step(a)
        for i in range(n):
            got[i].append((obs[i], r[i], term[i], trunc[i]))
    for i in range(n):
        o, _ = single.reset(seed=seed + i)
        want = [(o, 0.0, False, False)]
        k = 0
        while len(want) < len(got[i]):
            o, r, term, trunc, _ = single.step(actions[k, i])
            want.append((o, r, term, trunc))
            k += 1
            if term or trunc:  # next-step autoreset: the vector env resets on the next step
                o, _ = single.reset()
                want.append((o, 0.0, False, False))
                k += 1
        for (o1, r1, t1, u1), (o2, r2, t2, u2) in zip(got[i], want, strict=False):
            np.testing.assert_allclose(o1, o2, rtol=1e-5, atol=1e-6)
            assert abs(r1 - r2) <= 1e-5 * max(1.0, abs(r2)) and t1 == t2 and u1 == u2
        assert any(w[2] or w[3] for w in want), "an episode ended (and the next one began)"


def test_functional_with_zero_residual_equals_simulate():
    """The functional environment with a zero residual on CBFL is ``birotor.simulate`` of CBFL
    (same vehicle, start and raw key): the Table 4 integrals and the final state to round-off."""
    fenv = make_functional(SHORT, action="residual", hold=HOLD)
    spec = fenv.spec
    params = fenv.default_params
    key = key_data(spec.seed)
    with float64():
        step = jax.jit(fenv.step_env)
        _, st = jax.jit(fenv.start)(params, 0, jnp.asarray(spec.x0), jnp.asarray(key))
        total = 0.0
        for _ in range(fenv.n_steps):
            _, st, r, term, trunc, _ = step(key, st, jnp.zeros(4), params)
            total += float(r)
        assert bool(trunc) and not bool(term)
        acc = [float(a) for a in st.carry.acc]
        final = np.asarray(jnp.stack(st.plant.observe(st.carry.plant_state)))
    res = birotor.simulate(spec.controller, spec.trajectory, spec.sim, spec.the_plant, np.asarray(spec.x0),
                           spec.sensors, spec.seed, spec.wind)
    m = res.metrics
    want = [m["int_u1_sq"], m["int_u2_sq"], m["int_ex_sq"], m["int_ey_sq"], m["int_ez_sq"]]
    np.testing.assert_allclose(acc, want, rtol=1e-10)
    np.testing.assert_allclose(final, res.final_state, rtol=1e-10, atol=1e-12)
    # the return is the integral cost over the step length and the envelope's cost rate
    o = fenv.options
    w = fenv.objective
    mg = spec.vehicle.m * spec.vehicle.g
    cost = w.error * sum(want[2:]) + w.effort * (want[0] + want[1]) / mg**2
    np.testing.assert_allclose(-total, cost / (fenv.step_dt * w.error * o.error_bound**2), rtol=1e-5)


def test_actuator_action_is_flown_as_commanded():
    """``action = "actuators"``: the loop's allocation (eq. 32-35) of the policy's inputs gives back
    the commanded rotor speeds and tilts (eq. 22 inverted exactly)."""
    v = birotor.load_vehicle()
    ctrl = PolicyController(v, ActionScales("actuators"), 1e-3)
    rng = np.random.default_rng(3)
    with float64():
        for a in rng.uniform(-1, 1, (20, 4)):
            s = State(*(jnp.zeros(()) for _ in range(12)))
            cs = ctrl.init(s, None)._replace(action=jnp.asarray(a))
            u, _, _ = ctrl.step(0.0, s, None, cs)
            got = actuators_from_inputs(u, v)
            want = actuators_of_action(jnp.asarray(a), v, ctrl.gains)
            np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-12, atol=1e-12)


def test_observations_stay_in_bounded_spaces():
    """Random actions: every observation is finite, float32 and inside the observation space, the
    spaces have finite bounds, every reward is finite."""
    env = _env("hover", "virtual")
    assert np.all(np.isfinite(env.observation_space.low)) and np.all(np.isfinite(env.observation_space.high))
    env.action_space.seed(0)
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            assert obs.dtype == np.float32 and env.observation_space.contains(obs)
            obs, r, term, trunc, info = env.step(env.action_space.sample())
            assert np.isfinite(r)
            done = term or trunc
        assert env.observation_space.contains(obs)


def test_termination_names_its_reason_and_pays_the_penalty():
    """Full thrust from the unperturbed hover climbs out of a 0.3 m envelope (0.5 g upwards: at
    0.35 s): terminated, with the reason in ``info`` and the penalty for the steps not flown in the
    reward; the loop's own status stays ``ok``."""
    env = BirotorEnv(HOVER, task="hover", action="virtual", hold=HOLD, max_error=0.3, perturb_position=0.0,
                     perturb_attitude=0.0, perturb_velocity=0.0, perturb_rate=0.0)
    env.reset(seed=0)
    k, term, trunc = 0, False, False
    while not (term or trunc):
        _, r, term, trunc, info = env.step(np.array([0.0, 1.0, 0.0, 0.0]))
        k += 1
    assert term and not trunc and info["reason"] == "position error beyond max_error", info
    assert info["status"] == "ok" and 0.3 <= k * HOLD * 1e-3 <= 0.4
    assert r <= -env.env.options.penalty * (env.env.n_steps - k) + 1e-6


@pytest.mark.parametrize("kwargs, field", [
    ({"task": "fly"}, "task"), ({"hold": 0}, "hold"), ({"action": "torque"}, "action"),
    ({"max_error": -2.0}, "max_error"), ({"max_error": -0.5}, "max_error"), ({"draws": 5}, "draws"),
    ({"holdd": 3}, "holdd"),
    ({"omega_range": 1.0}, "omega_range"), ({"penalty": float("nan")}, "penalty"),
])
def test_bad_options_are_refused_naming_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        make_functional(SHORT, **kwargs)


def test_bad_actions_and_hover_configs_are_refused():
    env = _env("hover", "actuators")
    env.reset(seed=0)
    for bad in ([0.0, 0.0], [np.nan, 0, 0, 0], "up"):
        with pytest.raises(ConfigError, match="action"):
            env.step(bad)
    with pytest.raises(ConfigError, match="hover"):
        make_functional({"trajectory": {"kind": "circle"}}, task="hover")
    fenv = make_functional(SHORT)
    with jax.enable_x64(False), pytest.raises(ConfigError, match="float64"):
        fenv.reset(jax.random.PRNGKey(0))


def test_readme_block_runs(monkeypatch):
    """The README's Python block of the environments runs as written (the vector environment is
    built, not stepped: 4096 runs are the benchmark's, not the suite's)."""
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    readme = (root / "README.md").read_text(encoding="utf-8")
    block = re.search(r"## Learning environments.*?```python\n(.*?)```", readme, re.S).group(1)
    monkeypatch.chdir(root)
    scope: dict = {}
    exec(compile(block, "README.md", "exec"), scope)
    assert scope["obs"].shape == (birotor.envs.N_OBS,) and scope["venv"].num_envs == 4096
    assert scope["fenv"].options.action == "residual"
