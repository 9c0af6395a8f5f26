"""Actuator dynamics (birotor.actuators): analytic step responses, limits never exceeded, the
ideal model changes nothing, configuration."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_table_refused
from hypothesis import given, settings
from hypothesis import strategies as st

import birotor
from birotor.actuators import IDEAL, ActuatedPlant, ActuatorModel, ActuatorState
from birotor.actuators import advance as _advance
from birotor.conventions import Actuators
from birotor.experiment import resolve, run

#: One substep of the actuators, compiled (the model and the step are static).
advance = jax.jit(_advance, static_argnums=(0, 3))

#: The settings of the Monte-Carlo tests too: their compiled flights are shared within a session.
SHORT = {"sim": {"duration": 0.3, "log_every": 10}, "trajectory": {"kind": "hover"}}


def _response(m: ActuatorModel, cmd: tuple[float, float], start: tuple[float, float], h: float, n: int):
    """``n`` substeps from ``start`` (omega, tilt) with the command held: states and means."""
    c = Actuators(*(jnp.asarray([v]) for v in (cmd[0], cmd[0], cmd[1], cmd[1])))
    a = ActuatorState.from_arrays(jnp.full((1, 2), start[0]), jnp.full((1, 2), start[1]), jnp.zeros((1, 2)))
    states, means = [], []
    with jax.enable_x64(True):
        for _ in range(n):
            a, mean = advance(m, a, c, h)
            states.append((float(a.omega[0][0]), float(a.tilt[0][0]), float(a.rate[0][0])))
            means.append((float(mean.omega1[0]), float(mean.tilt1[0])))
    return np.array(states), np.array(means)


def test_first_order_motor_and_servo_match_their_analytic_step_responses():
    m = ActuatorModel(motor_tau=0.02, servo="first", servo_tau=0.05)
    h, n = 1e-3, 200
    s, mean = _response(m, (500.0, 0.3), (400.0, 0.0), h, n)
    t = h * np.arange(1, n + 1)
    np.testing.assert_allclose(s[:, 0], 500 - 100 * np.exp(-t / 0.02), rtol=1e-13)
    np.testing.assert_allclose(s[:, 1], 0.3 * (1 - np.exp(-t / 0.05)), rtol=1e-12, atol=1e-15)
    # the mean over a substep is the integral of the exponential
    t0 = t - h
    exact = 500 - 100 * 0.02 / h * (np.exp(-t0 / 0.02) - np.exp(-t / 0.02))
    np.testing.assert_allclose(mean[:, 0], exact, rtol=1e-12)


def test_second_order_servo_matches_its_analytic_step_response():
    wn, zeta = 40.0, 0.6
    m = ActuatorModel(servo="second", servo_wn=wn, servo_zeta=zeta)
    h, n = 1e-3, 400
    s, _ = _response(m, (0.0, 0.2), (0.0, 0.0), h, n)
    t = h * np.arange(1, n + 1)
    wd = wn * math.sqrt(1 - zeta**2)
    exact = 0.2 * (1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2)
                                                  * np.sin(wd * t)))
    # RK4 in two half-steps of 0.5 ms: error (wn h)^4 / 120 per step, far below 1e-7 rad
    np.testing.assert_allclose(s[:, 1], exact, atol=1e-8)


def test_rate_limited_first_order_servo_ramps_then_follows_the_exponential():
    r, tau, h = 2.0, 0.05, 1e-3
    m = ActuatorModel(servo="first", servo_tau=tau, tilt_rate_max=r)
    s, mean = _response(m, (0.0, 0.5), (0.0, 0.0), h, 500)
    t = h * np.arange(1, 501)
    t1 = (0.5 - r * tau) / r  # the ramp lasts until |c - tilt| = r tau: 0.2 s
    exact = np.where(t <= t1, r * t, 0.5 - r * tau * np.exp(-(t - t1) / tau))
    np.testing.assert_allclose(s[:, 1], exact, atol=1e-12)
    assert np.all(np.abs(np.diff(np.concatenate([[0.0], s[:, 1]]))) <= r * h * (1 + 1e-12))
    assert np.all((mean[:, 1] >= 0) & (mean[:, 1] <= 0.5))


@settings(max_examples=30, deadline=None, derandomize=True)
@given(servo=st.sampled_from(["ideal", "first", "second"]), r=st.sampled_from([0.5, 3.0, 50.0, math.inf]),
       tau=st.sampled_from([0.0, 0.005, 0.05]), zeta=st.sampled_from([0.2, 0.7, 1.5]),
       cmds=st.lists(st.tuples(st.floats(0, 1e3), st.floats(-1.5, 1.5)), min_size=1, max_size=8))
@pytest.mark.slow  # limited flights (about 15 s)
def test_limits_are_never_exceeded(servo, r, tau, zeta, cmds):
    """Rate limit and ranges hold whatever the commands: rotor speeds stay between their
    commands (hence inside [omega_min, omega_max]); tilts move at most r h per substep and the
    first-order ones stay between their commands."""
    m = ActuatorModel(motor_tau=tau, servo=servo, servo_tau=max(tau, 0.001), servo_zeta=zeta,
                      tilt_rate_max=r)
    h = 1e-3
    a = ActuatorState.from_arrays(jnp.full((1, 2), cmds[0][0]), jnp.full((1, 2), cmds[0][1]),
                                  jnp.zeros((1, 2)))
    lo_w = hi_w = cmds[0][0]
    lo_t = hi_t = cmds[0][1]
    with jax.enable_x64(True):
        for w, tilt in cmds:
            lo_w, hi_w, lo_t, hi_t = min(lo_w, w), max(hi_w, w), min(lo_t, tilt), max(hi_t, tilt)
            c = Actuators(*(jnp.asarray([v]) for v in (w, w, tilt, tilt)))
            for _ in range(20):
                prev = float(a.tilt[0][0])
                a, mean = advance(m, a, c, h)
                om, ti = float(a.omega[0][0]), float(a.tilt[0][0])
                mw = float(mean.omega1[0])
                assert lo_w - 1e-9 <= om <= hi_w + 1e-9 and lo_w - 1e-9 <= mw <= hi_w + 1e-9
                assert abs(ti - prev) <= r * h * (1 + 1e-9) + 1e-15
                if servo != "second":
                    assert lo_t - 1e-12 <= ti <= hi_t + 1e-12


@pytest.mark.slow  # about 40 s of compiled flights
def test_ideal_model_is_no_wrapper_and_changes_nothing():
    base = resolve(SHORT)
    same = resolve({**SHORT, "actuators": {"motor_tau": 0.0, "servo": "ideal"}})
    assert not isinstance(same.the_plant, ActuatedPlant) and IDEAL.ideal
    a, _ = run(base)
    b, _ = run(same)
    np.testing.assert_array_equal(a.state, b.state)
    assert base.to_dict()["actuators"] == same.to_dict()["actuators"]


@pytest.mark.slow  # CLI runs (about 55 s each); the default suite reruns a run.json in test_boundary.py
@pytest.mark.parametrize("plant", ["paper", "rigid"])
def test_lagging_actuators_fly_and_rerun_from_run_json_bit_identical(plant, tmp_path):
    act = {"motor_tau": 0.02, "servo": "second", "servo_wn": 40.0, "servo_zeta": 0.7,
           "tilt_rate_max": 3.0}
    spec = resolve({**SHORT, "plant": {"name": plant}, "actuators": act})
    assert isinstance(spec.the_plant, ActuatedPlant)
    res, _ = run(spec)
    again, _ = run(resolve(spec.to_dict()))
    np.testing.assert_array_equal(res.state, again.state)
    if plant == "paper":  # (one more compilation per plant: the paper's is enough)
        ideal, _ = run(resolve({**SHORT, "plant": {"name": plant}}))
        assert not np.array_equal(res.state, ideal.state)  # the lag is felt
    assert spec.to_dict()["actuators"]["tilt_rate_max"] == 3.0


@pytest.mark.slow  # about 45 s of compiled batches
def test_batch_of_lagging_plants_equals_single_runs():
    spec = resolve({**SHORT, "actuators": {"motor_tau": 0.03}})
    vehicles = [spec.vehicle, birotor.paper_vehicle()]
    from birotor.sim import stack_vehicles

    batch = birotor.simulate_batch(spec.controller, spec.trajectory, spec.sim,
                                   spec.the_plant.replace_vehicle(stack_vehicles(vehicles)),
                                   np.tile(spec.x0, (2, 1)))
    single = birotor.simulate(spec.controller, spec.trajectory, spec.sim, spec.the_plant, np.array(spec.x0))
    np.testing.assert_allclose(batch.state[0], single.state, rtol=0, atol=1e-12)


@pytest.mark.parametrize("table, why", [
    ({"motor_tau": -1.0}, "'motor_tau' must be"),
    ({"servo": "third"}, "'servo' must be one of"),
    ({"servo": "first"}, "needs 'servo_tau' > 0"),
    ({"tilt_rate_max": 0.0}, "'tilt_rate_max' must be"),
    ({"motor_tua": 0.1}, "did you mean 'motor_tau'"),
])
def test_bad_actuators_table_is_one_line(table, why):
    assert_table_refused("actuators", table, why)


def test_rate_limited_second_order_servo_does_not_wind_up_and_stops_at_tilt_max():
    """A 1 rad step with 3 rad/s: the velocity never passes the limit and the overshoot stays
    that of the linear servo's tail (< 5 %, not the 79 % of a winding-up velocity); with
    tilt_max = 0.5 and a command at 0.5 the tilt never passes 0.5."""
    m = ActuatorModel(servo="second", servo_wn=40.0, servo_zeta=0.7, tilt_rate_max=3.0)
    c = Actuators(*(jnp.asarray([v]) for v in (0.0, 0.0, 1.0, 1.0)))
    a = ActuatorState.from_arrays(jnp.zeros((1, 2)), jnp.zeros((1, 2)), jnp.zeros((1, 2)))
    tilts, rates = [], []
    with jax.enable_x64(True):
        for _ in range(1500):
            a, _ = advance(m, a, c, 1e-3)
            tilts.append(float(a.tilt[0][0]))
            rates.append(abs(float(a.rate[0][0])))
    assert max(rates) <= 3.0 and 1.0 < max(tilts) < 1.05 and abs(tilts[-1] - 1.0) < 1e-6
    c = Actuators(*(jnp.asarray([v]) for v in (0.0, 0.0, 0.5, 0.5)))
    a = ActuatorState.from_arrays(jnp.zeros((1, 2)), jnp.zeros((1, 2)), jnp.zeros((1, 2)))
    m = ActuatorModel(servo="second", servo_wn=40.0, servo_zeta=0.3)  # 37 % overshoot unlimited
    with jax.enable_x64(True):
        for _ in range(500):
            a, mean = advance(m, a, c, 1e-3, 0.5)
            assert float(a.tilt[0][0]) <= 0.5 and float(mean.tilt1[0]) <= 0.5
