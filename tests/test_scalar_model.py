"""The benchmarks' scalar model (``benchmarks/_scalar_model.py``) against ``birotor`` itself.

The scalar model restates, on Python floats, what ``birotor.sim`` does at each control step
with CBFL (the numba baseline of ``benchmarks/bench_simulate.py`` compiles the same source).
It was only compared with ``birotor`` inside the benchmark; these tests keep the two equal in
the default suite, on the plain-Python path (numba is not needed, and not imported).

Both sides compute in float64 with the same operations in the same order; they differ only in
who evaluates ``sin``, ``cos``, ``atan2``, ``sqrt`` (NumPy's libm against XLA's own kernels) and
in whether XLA contracts ``a*b + c`` into one FMA.  Each of those differs by at most a few ulps,
so the tolerances below are a few hundred ulps of the values compared.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import birotor
from birotor.allocation import actuators_from_inputs
from birotor.controllers.cascade import hover_inputs
from birotor.conventions import Actuators, Inputs, State, state_to_array
from birotor.dynamics import (
    actuator_wrench,
    coefficients,
    derivative_from_wrench,
    rotational_drift,
)
from birotor.metrics import METRIC_KEYS
from birotor.sim import SimConfig, Status, rk4_step, simulate

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "_scalar_model.py"


def _load_scalar_model():
    spec = importlib.util.spec_from_file_location("_scalar_model", _PATH)
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("_scalar_model", module)
    spec.loader.exec_module(module)
    return module


sm = _load_scalar_model()

#: 3 s at 1 kHz: 3000 control steps, long enough to leave the start and short enough for the
#: pure-Python loop (~0.6 s); its compiled flight is test_simulate.py's (once per session).
SHORT = SimConfig(duration=3.0)
#: Absolute tolerance on states (m, m/s, rad, rad/s of size up to ~10) after 3000 steps: measured
#: difference 2e-15 (a few ulps: the stable closed loop does not amplify rounding over 3 s);
#: 1e-12 leaves a 1000x margin and is still 10^4 times below the smallest model change tried,
#: a rotational friction gamma_phi = 1e-6 (1e-8 in the states, see the last test).
STATE_ATOL = 1e-12
#: Relative tolerance of pointwise building blocks: each is a few operations deep, so a few
#: ulps (2e-16 each) of its result; 1e-12 is a wide margin that any wrong term exceeds.
POINT_RTOL = 1e-12
X0_REST = (0.0,) * 12


@pytest.fixture(scope="module")
def cbfl(vehicle):
    return birotor.make_controller("cbfl", vehicle)


@pytest.fixture(scope="module")
def paraboloid():
    return birotor.make_reference("paraboloid")


@pytest.fixture(scope="module")
def model(vehicle, cbfl, paraboloid):
    return sm.build_model(vehicle, cbfl.gains, paraboloid, SHORT)


def _random_states(rng, n):
    X = rng.normal(size=(n, 12)) * np.array([5, 2, 5, 2, 5, 2, 0.5, 2, 0.5, 2, 1, 2])
    return X


def _random_actuators(rng, n):
    return np.stack([rng.uniform(100, 900, n), rng.uniform(100, 900, n),
                     rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)], axis=1)


# --- constants and building blocks, pointwise ------------------------------------------------


def test_constants_are_birotors(model, vehicle):
    """The per-flight constants are birotor's own (derived, not restated)."""
    assert model.coefficients == tuple(float(a) for a in coefficients(vehicle))
    hov = hover_inputs(vehicle)
    assert model.hover == (float(hov.u1), float(hov.u2))


def test_allocation_matches(model, vehicle, rng):
    """``allocate`` is ``actuators_from_inputs`` (eq. 32-35 corrected)."""
    U = np.stack([rng.uniform(-50, 50, 50), rng.uniform(10, 200, 50),
                  rng.uniform(-5, 5, 50), rng.uniform(-10, 10, 50)], axis=1)
    want = np.stack(actuators_from_inputs(Inputs(*(jnp.asarray(c) for c in U.T)), vehicle), 1)
    got = np.array([model.allocate(*u) for u in U])
    np.testing.assert_allclose(got, want, rtol=POINT_RTOL, atol=1e-15)


def test_forward_map_matches(model, vehicle, rng):
    """``wrench`` is ``actuator_wrench`` (eq. 22/31, rotor momentum eq. 24, 25)."""
    A = _random_actuators(rng, 50)
    want = np.stack(actuator_wrench(Actuators(*(jnp.asarray(c) for c in A.T)), vehicle), 1)
    got = np.array([model.wrench(*a) for a in A])
    # the torques are differences of terms of size b l w^2 ~ 10 N m: absolute floor 1e-12
    np.testing.assert_allclose(got, want, rtol=POINT_RTOL, atol=1e-12)


def test_derivative_drift_and_rk4_match(model, vehicle, rng):
    """``deriv`` is eq. (29) (``derivative_from_wrench``), ``drift`` eq. (39), ``rk4`` the sim's."""
    v = dataclasses.replace(vehicle, gamma_x=0.1, gamma_y=0.2, gamma_z=0.3, gamma_phi=0.01,
                            gamma_theta=0.02, gamma_psi=0.03)
    m = sm.build_model(v, birotor.make_controller("cbfl", v).gains,
                       birotor.make_reference("paraboloid"), SHORT)
    X, A = _random_states(rng, 40), _random_actuators(rng, 40)
    s = State(*(jnp.asarray(c) for c in X.T))
    act = Actuators(*(jnp.asarray(c) for c in A.T))
    w = actuator_wrench(act, v)
    d = np.asarray(state_to_array(derivative_from_wrench(s, w, v)))
    dr = np.stack(rotational_drift(s, w.sigma_x, w.sigma_z, coefficients(v), v), 1)
    nxt = np.asarray(state_to_array(rk4_step(s, act, v, SHORT.dt)))
    Wn = np.stack(w, 1)
    for i in range(len(X)):
        x = X[i]
        got = m.deriv(x[1], x[3], x[5], x[6], x[7], x[8], x[9], x[10], x[11], *Wn[i])
        # accelerations up to ~1e3 (rad/s^2): absolute floor 1e-12 for the terms that cancel
        np.testing.assert_allclose(got, d[i, 1::2], rtol=POINT_RTOL, atol=1e-12)
        np.testing.assert_allclose(m.drift(x[7], x[9], x[11], Wn[i, 5], Wn[i, 6]), dr[i],
                                   rtol=POINT_RTOL, atol=1e-12)
        np.testing.assert_allclose(m.rk4(*x, *Wn[i]), nxt[i], rtol=POINT_RTOL, atol=1e-12)


# --- a short flight, step by step -----------------------------------------------------------


def test_short_flight_equals_birotor(cbfl, paraboloid, vehicle):
    """3 s of CBFL on eq. (91) from rest: every state, the integrals, the status agree."""
    res = simulate(cbfl, paraboloid, SHORT)
    flight = sm.build_flight(vehicle, cbfl.gains, paraboloid, SHORT, record=True)
    integrals, final, status, end_k, rows = flight(X0_REST)
    assert res.status_enum() is Status.OK and status == Status.OK and end_k == SHORT.n_steps
    np.testing.assert_allclose(rows[:-1], res.state, rtol=0, atol=STATE_ATOL)
    np.testing.assert_allclose(rows[-1], res.final_state, rtol=0, atol=STATE_ATOL)
    np.testing.assert_allclose(final, res.final_state, rtol=0, atol=STATE_ATOL)
    # the flight left the start: the comparison is not of zeros
    assert np.abs(res.final_state).max() > 0.1
    for i, k in enumerate(METRIC_KEYS[:5]):
        # sums of 3000 terms, each equal to a few ulps: relative 1e-12 (measured 9e-16)
        assert integrals[i] == pytest.approx(float(res.metrics[k]), rel=1e-12), k


def test_unsolved_loop_stop_equals_birotor(cbfl, paraboloid, vehicle):
    """Starting 6 m above the path, the z loop soon wants a downward force: from step 196 the
    algebraic loop of decision (a) has no solution (its iterates ask for ``u_z < 0``); both stop
    there with status ``loop_unsolved``."""
    x0 = np.zeros(12)
    x0[4] = 16.0
    res = simulate(cbfl, paraboloid, SHORT, x0=x0)
    flight = sm.build_flight(vehicle, cbfl.gains, paraboloid, SHORT, record=True)
    integrals, final, status, end_k, rows = flight(tuple(x0))
    assert res.status_enum() is Status.LOOP_UNSOLVED and status == Status.LOOP_UNSOLVED
    jax_end = int(round(float(res.end_time) / SHORT.dt))
    assert end_k == jax_end and 0 < end_k < SHORT.n_steps
    np.testing.assert_allclose(rows[:end_k], res.state[:end_k], rtol=0, atol=STATE_ATOL)
    np.testing.assert_allclose(final, res.final_state, rtol=0, atol=STATE_ATOL)
    for i, k in enumerate(METRIC_KEYS[:5]):
        assert integrals[i] == pytest.approx(float(res.metrics[k]), rel=1e-12), k
    # the reason the controller gives names the residual, the tolerance and the last u_z
    info = {k: res.info[k][end_k] for k in res.info}
    reason = cbfl.loop_reason(info)
    assert "loop_tol = 1e-09 N" in reason and "u_z = -" in reason and "\n" not in reason


def test_tolerance_detects_a_small_model_change(cbfl, paraboloid, vehicle):
    """The state tolerance is tight: a rotational friction of 1e-6 already exceeds it 10^4-fold."""
    base = sm.build_flight(vehicle, cbfl.gains, paraboloid, SHORT, record=True)(X0_REST)[4]
    other = dataclasses.replace(vehicle, gamma_phi=1e-6)
    changed = sm.build_flight(other, cbfl.gains, paraboloid, SHORT, record=True)(X0_REST)[4]
    assert np.abs(changed - base).max() > 1e4 * STATE_ATOL
