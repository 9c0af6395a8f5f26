"""The Monte-Carlo baselines' model (``benchmarks/_scalar_mc.py``) against ``birotor`` itself.

``_scalar_mc`` restates one closed-loop flight of a study (CBFL, the nominal controller, a plant of
drawn mass, optionally actuator dynamics, wind and sensor noise) on scalars (the numba ``prange``
baseline of ``benchmarks/bench_montecarlo.py`` compiles it) and on arrays over the runs (its NumPy
baseline).  These tests keep it equal to birotor in the default suite without numba: the
building blocks of the "on" case pointwise (motor, servo, actuator substep, Dryden filters, wind
force, plant step with an external force), and short flights of the "off" case, run by run,
against ``birotor.simulate_batch``.  The "on" flight run by run (with birotor's own normals) and
the numba batch are marked ``slow`` (each compiles for 10-20 s).

As in ``tests/test_scalar_model.py``, both sides compute in float64 with the same operations in
the same order; only who evaluates ``sin``, ``exp``, ``atan2``, ``sqrt`` and FMA contraction
differ, a few ulps each: the tolerances are a few thousand ulps of the values compared.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import birotor
from birotor import noise
from birotor.actuators import ActuatedPlant, ActuatorModel, ActuatorState, advance
from birotor.conventions import Actuators, State, state_to_array
from birotor.metrics import METRIC_KEYS
from birotor.montecarlo.uncertainty import uncertainty_from_mapping
from birotor.plants import External, PaperPlant
from birotor.sensors import key_data, sensors_from_mapping
from birotor.sim import SimConfig, Status, simulate_batch, stack_vehicles
from birotor.wind import dryden, wind_advance, wind_from_mapping, wind_init

_DIR = Path(__file__).resolve().parents[1] / "benchmarks"


def _load(name: str):
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, _DIR / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


sm = _load("_scalar_model")
mc = _load("_scalar_mc")

#: 0.3 s at 1 kHz; ``max_speed`` low enough that a run started at 7.9 m/s leaves the envelope.
SHORT = SimConfig(duration=0.3, unroll=1, max_speed=8.0)
#: The "on" case of bench_montecarlo.py.
ACT = ActuatorModel(motor_tau=0.02, servo="second", servo_wn=40.0, servo_zeta=0.7, tilt_rate_max=3.0)
WIND = wind_from_mapping({"mean": [3.0, 0.0, 0.0], "turbulence": "moderate"}, "test")
SENSORS = sensors_from_mapping({"noise": {"x": 0.01, "y": 0.01, "z": 0.01, "phi": 0.002, "theta": 0.002,
                                          "psi": 0.002}, "delay_steps": 5}, "test")
MASS = {"parameters": {"m": {"dist": "normal", "rel_std": 0.03}}}
#: Relative tolerance of pointwise blocks (a few operations deep: a few ulps each).
POINT_RTOL = 1e-12
#: Flights of 300 steps: measured differences 5e-16 (integrals, relative) and 4e-16 (states).
FLIGHT_RTOL = 1e-12
STATE_ATOL = 1e-12


@pytest.fixture(scope="module")
def veh():
    return dataclasses.replace(birotor.paper_vehicle(), gamma_x=0.5, gamma_y=0.5, gamma_z=0.5)


@pytest.fixture(scope="module")
def cbfl(veh):
    return birotor.make_controller("cbfl", veh)


@pytest.fixture(scope="module")
def paraboloid():
    return birotor.make_reference("paraboloid")


def _masses(veh, n):
    unc = uncertainty_from_mapping(MASS, veh, "test")
    return np.array([unc.draw(0, i)["m"] for i in range(n)])


def _integrals(res) -> np.ndarray:
    return np.stack([np.asarray(res.metrics[k]) for k in METRIC_KEYS[:5]], 1)


# --- building blocks of the "on" case, pointwise ---------------------------------------------


@pytest.mark.parametrize("model, tilt_max", [
    (ACT, np.inf),  # the benchmark's: first-order motor, rate-limited second-order servo
    (ACT, 0.6),  # the same with mechanical stops
    (ActuatorModel(motor_tau=0.05, servo="second", servo_wn=80.0, servo_zeta=0.4), 0.6),  # no rate limit
    (ActuatorModel(motor_tau=0.0, servo="first", servo_tau=0.03), np.inf),  # ideal motor, 1st-order servo
])
def test_actuator_substep_matches_advance(model, tilt_max, veh, cbfl, paraboloid, rng):
    """``actuate`` is ``birotor.actuators.advance`` (motor closed form, servo RK4 half-steps,
    rate limit, Simpson mean, stops), on scalars and on arrays."""
    v = dataclasses.replace(veh, tilt_max=tilt_max)
    n = 200
    lim = min(tilt_max, 1.0)
    omega = rng.uniform(100, 900, (n, 2))
    tilt = rng.uniform(-lim, lim, (n, 2))
    near = rng.random((n, 2)) < 0.3  # some next to the stops, moving outward
    tilt = np.where(near, np.sign(tilt) * lim * rng.uniform(0.995, 1.0, (n, 2)), tilt)
    rate = np.where(near, np.sign(tilt) * 3.0, rng.uniform(-4.0, 4.0, (n, 2)))
    if model.servo != "second":
        rate = np.zeros((n, 2))
    cmd = np.stack([rng.uniform(100, 900, n), rng.uniform(100, 900, n),
                    rng.uniform(-1.2, 1.2, n), rng.uniform(-1.2, 1.2, n)], 1)
    cmd[:, 2:] = np.clip(cmd[:, 2:], -tilt_max, tilt_max)  # commands are clipped first
    h = SHORT.dt / SHORT.substeps
    start = ActuatorState.from_arrays(jnp.asarray(omega), jnp.asarray(tilt), jnp.asarray(rate))
    a, mean = advance(model, start, Actuators(*(jnp.asarray(c) for c in cmd.T)), h, v.tilt_max)
    want = np.concatenate([np.asarray(x) for x in a.arrays()] + [
                           np.stack([np.asarray(c) for c in mean], 1)], 1)
    ns = mc.build_mc(v, cbfl.gains, paraboloid, SHORT, model)
    got = np.array([ns.actuate(*omega[i], *tilt[i], *rate[i], *cmd[i]) for i in range(n)])
    np.testing.assert_allclose(got, want, rtol=POINT_RTOL, atol=1e-12)
    nv = mc.build_mc(v, cbfl.gains, paraboloid, SHORT, model, vector=True)
    got_v = np.stack(nv.actuate(*omega.T, *tilt.T, *rate.T, *cmd.T), 1)
    np.testing.assert_array_equal(got_v, got)  # the same operations on arrays
    if model.servo == "second" and np.isfinite(model.tilt_rate_max):  # the limit was exercised
        assert np.sum(np.abs(want[:, 4:6]) == model.tilt_rate_max) > 5
    if np.isfinite(tilt_max) and model.servo == "second":  # and the stops
        assert np.sum(np.abs(want[:, 2:4]) == tilt_max) > 5


def test_dryden_and_wind_force_match(veh, cbfl, paraboloid):
    """``dryden_init`` / ``dryden_step`` are ``wind_init`` / ``wind_advance`` given the same
    normals; ``air_force`` is the force of the wind's load (``WindModel.load``)."""
    d = dryden(WIND, SHORT.dt)
    ns = mc.build_mc(veh, cbfl.gains, paraboloid, SHORT, wind=WIND)
    plant = PaperPlant(veh)
    for seed in range(5):
        key = jax.random.wrap_key_data(jnp.asarray(key_data(seed)))
        n = np.asarray(jax.random.normal(key, (5,), jnp.float64))
        x0 = np.asarray(wind_init(WIND, d, key))
        np.testing.assert_allclose(ns.dryden_init(*n), x0, rtol=POINT_RTOL, atol=1e-15)
        words = noise.stream_words(key, 1)
        z = np.asarray(noise.normals(words, 7, 5))
        x1 = wind_advance(d, tuple(jnp.asarray(x0)), words, 7)
        np.testing.assert_allclose(ns.dryden_step(*x0, *z), np.asarray(x1), rtol=POINT_RTOL, atol=1e-15)
        f = np.asarray(WIND.load(x1, plant, None, None, jnp.asarray(0.1), SHORT.dt).force)
        np.testing.assert_allclose(ns.air_force(*x1), f, rtol=POINT_RTOL, atol=1e-14)
    # without turbulence, the mean wind alone: gamma * mean
    assert ns.air_force(0.0, 0.0, 0.0, 0.0, 0.0) == (0.5 * 3.0, 0.0, 0.0)


def test_plant_step_with_external_force_matches(veh, cbfl, paraboloid, rng):
    """``rk4`` (plant mass and external force as arguments) is ``PaperPlant.step`` with an
    external load, one step of ``h``."""
    ns = mc.build_mc(veh, cbfl.gains, paraboloid, SHORT, wind=WIND)
    h = SHORT.dt
    for _ in range(20):
        x = rng.normal(size=12) * np.array([5, 2, 5, 2, 5, 2, 0.5, 2, 0.5, 2, 1, 2])
        act = (rng.uniform(100, 900), rng.uniform(100, 900), rng.uniform(-1, 1), rng.uniform(-1, 1))
        m = veh.m * (1 + 0.03 * rng.normal())
        force = rng.normal(size=3) * 2.0
        want = np.asarray(state_to_array(PaperPlant(dataclasses.replace(veh, m=m)).step(
            State(*(jnp.asarray(c) for c in x)), Actuators(*(jnp.asarray(a) for a in act)), 0.0, h, 1,
            External(jnp.asarray(force), jnp.zeros(3)))))
        got = ns.rk4(m, force[0] / m, force[1] / m, force[2] / m, *x, *ns.wrench(*act))
        np.testing.assert_allclose(got, want, rtol=POINT_RTOL, atol=1e-12)


@pytest.mark.slow  # the streams compiled (about 9 s)
def test_jax_normals_are_birotors_streams(veh, cbfl, paraboloid):
    """``jax_normals`` lays out the normals birotor draws: those ``measure`` adds to the state
    (sensor stream, folded with the step) and those ``wind_advance`` and ``wind_init`` use."""
    from birotor.sensors import measure, sensor_init

    n_steps = 4
    raw = key_data(0, 3)
    Z = mc.jax_normals(raw[None], SENSORS, WIND, n_steps)[0]
    n_init, n_s, n_w, length = mc.noise_layout(SENSORS, WIND, n_steps)
    key = jax.random.wrap_key_data(jnp.asarray(raw))
    d = dryden(WIND, SHORT.dt)
    ns = mc.build_mc(veh, cbfl.gains, paraboloid, SHORT, wind=WIND)
    x0 = np.asarray(wind_init(WIND, d, jax.random.fold_in(key, 2)))
    np.testing.assert_allclose(ns.dryden_init(*Z[:n_init]), x0, rtol=POINT_RTOL, atol=1e-15)
    s = State(*(jnp.asarray(v) for v in np.linspace(0.1, 1.2, 12)))
    st = sensor_init(SENSORS, s)
    sig = np.asarray(SENSORS.noise)
    for k in range(n_steps):
        zi = n_init + k * (n_s + n_w)
        y, st = measure(SENSORS, st, s, noise.stream_keys(key, "sensors")[0], k)
        noisy = sig > 0
        np.testing.assert_allclose(((np.asarray(y) - np.asarray(s)) / np.where(noisy, sig, 1.0))[noisy],
                                   Z[zi:zi + n_s], rtol=1e-9, atol=1e-9)
        x1 = np.asarray(wind_advance(d, tuple(jnp.asarray(x0)), noise.stream_keys(key, "wind")[0], k))
        np.testing.assert_allclose(ns.dryden_step(*x0, *Z[zi + n_s:zi + n_s + n_w]), x1, rtol=POINT_RTOL,
                                   atol=1e-15)


# --- short flights, run by run ----------------------------------------------------------------


@pytest.mark.slow  # birotor's flights for the scalar loop (about 18 s)
def test_off_flights_equal_birotor(veh, cbfl, paraboloid):
    """0.3 s, drawn masses, four runs: two complete, one whose algebraic loop has no solution
    (6 m above the path: loop_unsolved), one leaves
    the envelope (7.9 m/s against sim.max_speed = 8): the plain-Python flight and the NumPy batch
    give birotor's integrals, final states, statuses and end steps."""
    X0 = np.zeros((4, 12))
    X0[1, 1] = 0.3
    X0[2, 4] = 16.0
    X0[3, 1] = 7.9
    masses = _masses(veh, 4)
    masses[3] = veh.m  # nominal: also flown by _scalar_model below
    res = simulate_batch(cbfl, paraboloid, SHORT, stack_vehicles([dataclasses.replace(veh, m=float(m))
                                                                  for m in masses]), X0)
    assert [int(s) for s in res.status] == [Status.OK, Status.OK, Status.LOOP_UNSOLVED, Status.DIVERGED]
    want_I, want_end = _integrals(res), np.rint(res.end_time / SHORT.dt).astype(int)
    assert 0 < want_end[3] < want_end[2] < SHORT.n_steps
    ns = mc.build_mc(veh, cbfl.gains, paraboloid, SHORT)
    nv = mc.build_mc(veh, cbfl.gains, paraboloid, SHORT, vector=True)
    for I, F, S, E in (mc.scalar_batch(ns, masses, X0, np.arange(4)), mc.numpy_batch(nv, masses, X0)):
        np.testing.assert_array_equal(S, res.status)
        np.testing.assert_array_equal(E, want_end)
        np.testing.assert_allclose(I, want_I, rtol=FLIGHT_RTOL)
        np.testing.assert_allclose(F, res.final_state, rtol=0, atol=STATE_ATOL)
    # _scalar_model counts, like birotor, only the steps whose result is kept: not the diverging one
    integ, final, status, end_k = sm.build_flight(veh, cbfl.gains, paraboloid, SHORT)(tuple(X0[3]))
    assert status == Status.DIVERGED and end_k == want_end[3]
    np.testing.assert_allclose(integ, want_I[3], rtol=FLIGHT_RTOL)


def test_fresh_random_numbers_are_reproducible(veh, cbfl, paraboloid):
    """Without given normals, a seed fixes the runs (plain Python: per run; NumPy: per batch)."""
    cfg = SimConfig(duration=0.02, unroll=1)
    args = (veh, cbfl.gains, paraboloid, cfg, ACT, WIND, SENSORS)
    nv = mc.build_mc(*args, vector=True)
    m, X0 = _masses(veh, 3), np.zeros((3, 12))
    a, b, c = mc.numpy_batch(nv, m, X0, seed=1), mc.numpy_batch(nv, m, X0, seed=1), mc.numpy_batch(
        nv, m, X0, seed=2)
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[1], c[1])
    ns = mc.build_mc(*args)
    m[2] = m[0]
    s1, s2 = mc.scalar_batch(ns, m, X0, [5, 6, 5]), mc.scalar_batch(ns, m, X0, [5, 6, 5])
    np.testing.assert_array_equal(s1[1], s2[1])
    np.testing.assert_array_equal(s1[1][0], s1[1][2])  # same seed, same mass: same run
    assert not np.array_equal(s1[1][0], s1[1][1])
    n_init, n_s, n_w, length = mc.noise_layout(SENSORS, WIND, cfg.n_steps)
    n_noisy = sum(1 for sd in SENSORS.noise if sd)  # one normal per noisy state (birotor.sensors)
    assert (n_init, n_s, n_w, length) == (5, n_noisy, 5, 5 + (n_noisy + 5) * cfg.n_steps)


def _on_case(veh, cbfl, paraboloid, n):
    masses = _masses(veh, n)
    plant = ActuatedPlant(PaperPlant(stack_vehicles([dataclasses.replace(veh, m=float(m))
                                                     for m in masses])), ACT)
    keys = np.stack([key_data(0, i) for i in range(n)])
    res = simulate_batch(cbfl, paraboloid, SHORT, plant, np.zeros((n, 12)), sensors=SENSORS, keys=keys,
                         wind=WIND)
    return masses, keys, res


@pytest.mark.slow
def test_on_flights_equal_birotor_given_its_normals(veh, cbfl, paraboloid):
    """Actuators, wind and noise on, 0.3 s, three runs: fed birotor's own normals
    (``jax_normals``), the plain-Python flight and the NumPy batch fly birotor's runs."""
    masses, keys, res = _on_case(veh, cbfl, paraboloid, 3)
    Z = mc.jax_normals(keys, SENSORS, WIND, SHORT.n_steps)
    args = (veh, cbfl.gains, paraboloid, SHORT, ACT, WIND, SENSORS)
    X0 = np.zeros((3, 12))
    for I, F, S, E in (mc.scalar_batch(mc.build_mc(*args), masses, X0, np.arange(3), Z),
                       mc.numpy_batch(mc.build_mc(*args, vector=True), masses, X0, Z=Z)):
        np.testing.assert_array_equal(S, res.status)
        np.testing.assert_array_equal(E, SHORT.n_steps)
        np.testing.assert_allclose(I, _integrals(res), rtol=FLIGHT_RTOL)
        np.testing.assert_allclose(F, res.final_state, rtol=0, atol=STATE_ATOL)
    # the noise mattered: without it the runs differ by far more than the tolerance
    I0, *_ = mc.numpy_batch(mc.build_mc(*args, vector=True), masses, X0, Z=0 * Z)
    assert np.max(np.abs(I0 - _integrals(res)) / _integrals(res)) > 1e-6


@pytest.mark.slow
def test_numba_batch_equals_plain_python():
    """The numba ``prange`` batch computes what the plain-Python flight computes, given normals;
    with fresh ones, a trajectory's numbers do not depend on the number of threads."""
    numba = pytest.importorskip("numba")
    veh = dataclasses.replace(birotor.paper_vehicle(), gamma_x=0.5, gamma_y=0.5, gamma_z=0.5)
    cbfl, par = birotor.make_controller("cbfl", veh), birotor.make_reference("paraboloid")
    args = (veh, cbfl.gains, par, SHORT, ACT, WIND, SENSORS)
    batch = mc.numba_batch(mc.build_mc(*args, jit=numba.njit))
    n = 6
    masses, X0 = _masses(veh, n), np.zeros((n, 12))
    Z = np.random.default_rng(0).standard_normal((n, mc.noise_layout(SENSORS, WIND, SHORT.n_steps)[3]))
    want = mc.scalar_batch(mc.build_mc(*args), masses, X0, np.arange(n), Z)
    got = batch(masses, X0, np.arange(n), Z)
    np.testing.assert_array_equal(got[2], want[2])
    np.testing.assert_allclose(got[0], want[0], rtol=FLIGHT_RTOL)
    np.testing.assert_allclose(got[1], want[1], rtol=0, atol=STATE_ATOL)
    threads = numba.get_num_threads()
    a = batch(masses, X0, np.arange(n))
    numba.set_num_threads(1)
    try:
        b = batch(masses, X0, np.arange(n))
    finally:
        numba.set_num_threads(threads)
    np.testing.assert_array_equal(a[1], b[1])
