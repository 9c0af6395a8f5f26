"""Sensors (birotor.sensors): noise statistics, delay, bias, reproducibility, configuration."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_table_refused

import birotor
from birotor import noise
from birotor.conventions import STATE_NAMES, State
from birotor.experiment import resolve, run
from birotor.sensors import SensorModel, key_data, measure, sensor_init, sensors_from_mapping


def _states(n: int) -> np.ndarray:
    return np.arange(n * 12, dtype=float).reshape(n, 12) * 0.01


def test_delay_gives_the_state_d_steps_before_and_the_initial_state_at_first():
    m = SensorModel(delay_steps=3)
    xs = _states(10)
    with jax.enable_x64(True):
        st = sensor_init(m, State(*jnp.asarray(xs[0])))
        seen = []
        for k in range(10):
            y, st = measure(m, st, State(*jnp.asarray(xs[k])), (jnp.uint32(1), jnp.uint32(2)), k)
            seen.append(np.stack([np.asarray(v) for v in y]))
    seen = np.array(seen)
    np.testing.assert_array_equal(seen[:3], np.repeat(xs[:1], 3, axis=0))
    np.testing.assert_array_equal(seen[3:], xs[:7])


def test_noise_has_the_given_standard_deviations_and_bias_its_mean():
    sigma = np.array([0.01, 0.0, 0.02, 0.0, 0.05, 0.1, 0.001, 0.0, 0.002, 0.0, 0.003, 0.3])
    bias = np.zeros(12)
    bias[4] = 0.25
    m = SensorModel(tuple(sigma), tuple(bias), 0)
    n = 20000
    with jax.enable_x64(True):
        words = noise.stream_words(jax.random.wrap_key_data(jnp.asarray(key_data(7))), 0)
        x = State(*jnp.zeros(12))
        f = jax.jit(jax.vmap(lambda k: jnp.stack(measure(m, (), x, words, k)[0])))
        y = np.asarray(f(jnp.arange(n)))
    # sample standard deviation within 3 % (its relative standard error is 1/sqrt(2n) = 0.5 %)
    np.testing.assert_allclose(y.std(axis=0)[sigma > 0], sigma[sigma > 0], rtol=0.03)
    assert np.all(y[:, sigma == 0] == bias[sigma == 0])
    np.testing.assert_allclose(y.mean(axis=0), bias, atol=4 * sigma.max() / np.sqrt(n))
    c = np.corrcoef(y[:, sigma > 0].T)
    assert np.abs(c - np.eye(len(c))).max() < 0.05  # independent states


#: The settings of the Monte-Carlo tests too: their compiled flights are shared within a session.
SHORT = {"sim": {"duration": 0.3, "log_every": 10}, "trajectory": {"kind": "hover"}}
NOISE = {"noise": {"x": 0.01, "y": 0.01, "z": 0.01, "phi": 0.002, "theta": 0.002, "psi": 0.002,
                   "x_dot": 0.02}, "bias": {"z": 0.05}, "delay_steps": 5}


@pytest.mark.slow  # noisy flights compiled (about 30 s)
def test_noisy_run_is_reproducible_from_its_seed_and_changes_with_it():
    spec = resolve({**SHORT, "sensors": NOISE, "seed": 11})
    a, _ = run(spec)
    b, _ = run(resolve(spec.to_dict()))
    np.testing.assert_array_equal(a.state, b.state)
    c, _ = run(resolve({**SHORT, "sensors": NOISE, "seed": 12}))
    assert not np.array_equal(a.state, c.state)
    ideal, _ = run(resolve({**SHORT, "seed": 11}))
    assert not np.array_equal(a.state, ideal.state)
    assert spec.to_dict()["sensors"]["noise"]["x"] == 0.01 and spec.to_dict()["sensors"]["delay_steps"] == 5


#: 3 s towards the default hover: the flight of test_controllers.py, test_components.py and
#: test_trim.py (compiled once per session).
HOVER_3S = {"sim": {"duration": 3.0}, "trajectory": {"kind": "hover"}}


def test_ideal_sensors_change_nothing_whatever_the_seed():
    a, _ = run(resolve({**HOVER_3S, "seed": 1}))
    b, _ = run(resolve({**HOVER_3S, "seed": 2, "sensors": {"delay_steps": 0}}))
    np.testing.assert_array_equal(a.state, b.state)


@pytest.mark.slow  # about 35 s of compiled batches
def test_batch_with_noise_equals_single_runs_with_the_same_keys():
    spec = resolve({**SHORT, "sensors": NOISE})
    keys = np.stack([key_data(3), key_data(4)])
    from birotor.sim import stack_vehicles

    batch = birotor.simulate_batch(spec.controller, spec.trajectory, spec.sim,
                                   stack_vehicles([spec.vehicle] * 2), np.tile(spec.x0, (2, 1)),
                                   sensors=spec.sensors, keys=keys)
    for i, seed in enumerate((3, 4)):
        single = birotor.simulate(spec.controller, spec.trajectory, spec.sim, spec.the_plant,
                                  np.array(spec.x0), spec.sensors, seed)
        np.testing.assert_allclose(batch.state[i], single.state, rtol=1e-12, atol=1e-12)


@pytest.mark.slow  # two studies (about 45 s)
def test_study_with_noise_does_not_depend_on_chunk_size(tmp_path):
    from birotor.montecarlo import NONE, Study, run_study

    spec = resolve({**SHORT, "sensors": NOISE, "seed": 5})
    a = run_study(Study(spec, 6, NONE, chunk=2), tmp_path / "a")["columns"]
    b = run_study(Study(spec, 6, NONE, chunk=6), tmp_path / "b")["columns"]
    for k in ("int_e_sq", "final_position_error"):
        assert np.asarray(a[k]).tobytes() == np.asarray(b[k]).tobytes()
    assert len(set(np.asarray(a["int_e_sq"]).tolist())) == 6  # each run its own noise


@pytest.mark.parametrize("table, why", [
    ({"noise": {"xx": 0.1}}, "unknown state 'xx'"),
    ({"noise": {"x": -0.1}}, "'noise.x' must be >= 0"),
    ({"noise": {"x": float("nan")}}, "'noise.x' must be finite"),
    ({"noise": 0.1}, "'noise' must be a table of state = value"),
    ({"delay_steps": -1}, "'delay_steps' must be an integer in [0, 1000]"),
    ({"delay_steps": 1.5}, "'delay_steps' must be an integer"),
    ({"delay": 3}, "unknown key 'delay' (did you mean 'delay_steps'?)"),
    ({"bias": {"phi": 1e9}}, "within +-1e6"),
])
def test_bad_sensors_table_is_one_line(table, why):
    assert_table_refused("sensors", table, why)


def test_sensors_round_trip_through_to_dict():
    m = sensors_from_mapping(NOISE, "x")
    assert sensors_from_mapping(m.to_dict(), "x") == m and set(m.to_dict()["noise"]) == set(STATE_NAMES)
