"""Wind and external loads (birotor.wind): MIL-F-8785C scales, Dryden variance and correlation,
gust, the force through eq. (15), still air changes nothing, reproducibility, configuration."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_table_refused

import birotor
from birotor.config import ConfigError
from birotor.experiment import resolve, run
from birotor.plants import External, PaperPlant
from birotor.wind import FOOT, KNOT, W20, WindModel, air_velocity, dryden, gust, wind_from_mapping


def test_mil_f_8785c_low_altitude_scales_and_intensities():
    m = WindModel(w20=W20["moderate"], altitude=100 * FOOT)
    (lu, lv, lw), (su, sv, sw) = m.scales()
    k = 0.177 + 0.000823 * 100
    assert lw == pytest.approx(100 * FOOT) and lu == lv == pytest.approx(100 / k**1.2 * FOOT)
    assert sw == pytest.approx(0.1 * 30 * KNOT) and su == sv == pytest.approx(sw / k**0.4)
    # below 10 ft the low-altitude model is held at 10 ft
    assert WindModel(w20=1.0, altitude=0.5).scales() == WindModel(w20=1.0, altitude=10 * FOOT).scales()


def _sample(m: WindModel, h: float, n: int, seed: int = 1) -> np.ndarray:
    d = dryden(m, h)
    A, B, C = map(jnp.asarray, (d.A, d.B, d.C))
    with jax.enable_x64(True):
        key = jax.random.key(seed)

        def step(x, k):
            x = A @ x + B @ jax.random.normal(jax.random.fold_in(key, k), (5,), dtype=jnp.float64)
            return x, C @ x
        x0 = jnp.asarray(d.P0) @ jax.random.normal(jax.random.key(seed + 1000), (5,), dtype=jnp.float64)
        _, y = jax.jit(lambda x: jax.lax.scan(step, x, jnp.arange(n)))(x0)
    return np.asarray(y)


@pytest.mark.slow  # long filter statistics (about 10 s)
def test_dryden_has_the_specified_variance_and_correlation():
    """400,000 samples of 0.05 s (about 900 correlation times of u): the standard deviations within
    6 % of MIL-F-8785C's, and the autocorrelations at lags T/2, T, 2T (T = L/V) within 0.06 of
    Dryden's exp(-x) (u) and (1 - x/2) exp(-x) (v, w), x = V tau / L."""
    m = WindModel(mean=(5.0, 0.0, 0.0), w20=10.0, altitude=20.0)
    (L, S) = m.scales()
    h = 0.05
    y = _sample(m, h, 400_000)
    np.testing.assert_allclose(y.std(axis=0), S, rtol=0.06)
    for j in range(3):
        for f in (0.5, 1.0, 2.0):
            lag = int(round(f * L[j] / m.speed / h))
            r = np.mean(y[:-lag, j] * y[lag:, j]) / y[:, j].var()
            x = m.speed * lag * h / L[j]
            expected = math.exp(-x) * (1.0 if j == 0 else 1.0 - 0.5 * x)
            assert abs(r - expected) < 0.06, (j, f, r, expected)


def test_turbulence_starts_stationary():
    """The filters start in their stationary distribution: the spread at t = 0 over many runs is
    the specified one (no transient)."""
    m = WindModel(w20=W20["light"], altitude=10.0)
    d = dryden(m, 1e-3)
    with jax.enable_x64(True):
        keys = jax.random.split(jax.random.key(0), 20000)
        x0 = jax.vmap(lambda k: jnp.asarray(d.P0) @ jax.random.normal(k, (5,), dtype=jnp.float64))(keys)
        y0 = np.asarray(x0 @ jnp.asarray(d.C).T)
    np.testing.assert_allclose(y0.std(axis=0), m.scales()[1], rtol=0.03)


def test_gust_is_one_minus_cosine():
    m = WindModel(gust=(0.0, 0.0, 4.0), gust_start=2.0, gust_length=1.0)
    with jax.enable_x64(True):
        g = np.asarray(gust(m, jnp.asarray([1.9, 2.0, 2.25, 2.5, 3.0, 3.1])))
    np.testing.assert_allclose(g[:, 2], [0.0, 0.0, 2.0, 4.0, 0.0, 0.0], atol=1e-12)
    with jax.enable_x64(True):
        w = np.asarray(air_velocity(WindModel(mean=(1.0, 2.0, 0.0)), None, (), jnp.asarray(0.0)))
    np.testing.assert_array_equal(w, [1.0, 2.0, 0.0])


def test_wind_acts_through_the_friction_of_eq15_on_the_air_relative_velocity():
    """A vehicle at rest, rotors off, in a 3 m/s wind: m a = gamma (w - v) - m g e_z."""
    v = dataclasses.replace(birotor.paper_vehicle(), gamma_x=0.4, gamma_y=0.2, gamma_z=0.1)
    plant = PaperPlant(v)
    from birotor.conventions import Actuators, State

    with jax.enable_x64(True):
        s0 = State(*jnp.zeros(12))
        act = Actuators(*(jnp.asarray(0.0) for _ in range(4)))
        w = jnp.asarray([3.0, -1.0, 0.5])
        gamma = jnp.asarray([0.4, 0.2, 0.1])
        s1 = plant.step(s0, act, 0.0, 1e-4, 1, External(gamma * w, jnp.zeros(3)))
    acc = np.array([float(s1.x_dot), float(s1.y_dot), float(s1.z_dot)]) / 1e-4
    np.testing.assert_allclose(acc, np.asarray(gamma * w) / v.m - [0, 0, v.g], rtol=1e-3)


@pytest.mark.slow  # two more compiled flights (about 12 s)
def test_still_air_changes_nothing():
    a, _ = run(resolve(SHORT))
    b, _ = run(resolve({**SHORT, "wind": {"mean": [0.0, 0.0, 0.0]}}))
    np.testing.assert_array_equal(a.state, b.state)


#: The settings of the Monte-Carlo tests too: their compiled flights are shared within a session.
SHORT = {"sim": {"duration": 0.3, "log_every": 10}, "trajectory": {"kind": "hover"}}
GUSTY = {"mean": [3.0, 1.0, 0.0], "turbulence": "moderate", "gust": [0.0, 0.0, 2.0], "gust_start": 0.1,
         "gust_length": 0.1, "force": [0.0, 1.0, 0.0], "torque": [0.0, 0.0, 0.05], "load_start": 0.1,
         "load_end": 0.2}
DRAGGY = {"gamma_x": 0.5, "gamma_y": 0.5, "gamma_z": 0.5}


@pytest.mark.parametrize("plant", ["paper", pytest.param("rigid", marks=pytest.mark.slow)])  # rigid: 40 s
def test_windy_run_is_reproducible_from_its_seed(plant):
    """The same seed flies the same windy run (from its run.json's config too); another seed
    another one: the wind (its turbulence) acts on the flight."""
    spec = resolve({**SHORT, "vehicle": DRAGGY, "wind": GUSTY, "plant": {"name": plant}, "seed": 4})
    a, _ = run(spec)
    b, _ = run(resolve(spec.to_dict()))
    np.testing.assert_array_equal(a.state, b.state)
    c, _ = run(resolve({**spec.to_dict(), "seed": 5}))
    assert not np.array_equal(a.state, c.state)


@pytest.mark.slow  # two compiled flights (about 25 s); that the wind acts: another seed, another run
# (test_windy_run_is_reproducible_from_its_seed)
def test_windy_run_differs_from_the_run_in_still_air():
    spec = resolve({**SHORT, "vehicle": DRAGGY, "wind": GUSTY, "seed": 4})
    a, _ = run(spec)
    still, _ = run(resolve({**SHORT, "vehicle": DRAGGY}))
    assert not np.array_equal(a.state, still.state)


@pytest.mark.slow  # two studies compiled (about 30 s)
def test_study_with_turbulence_does_not_depend_on_chunk_size(tmp_path):
    from birotor.montecarlo import NONE, Study, run_study

    spec = resolve({**SHORT, "vehicle": DRAGGY, "wind": GUSTY, "seed": 9})
    a = run_study(Study(spec, 5, NONE, chunk=2), tmp_path / "a")["columns"]
    b = run_study(Study(spec, 5, NONE, chunk=5), tmp_path / "b")["columns"]
    assert np.asarray(a["int_e_sq"]).tobytes() == np.asarray(b["int_e_sq"]).tobytes()
    assert len(set(np.asarray(a["int_e_sq"]).tolist())) == 5  # each run its own turbulence


@pytest.mark.parametrize("table, why", [
    ({"mean": [1.0, 2.0]}, "'mean' must be a list of 3 numbers"),
    ({"mean": [1e3, 0, 0]}, "'mean[0]' must be within +-100"),
    ({"turbulence": "storm"}, "'turbulence' must be one of none, light, moderate, severe"),
    ({"turbulence": "light", "w20": 3.0}, "not both"),
    ({"w20": -1.0}, "'w20' must be in [0, 100]"),
    ({"load_start": 2.0, "load_end": 1.0}, "must be after 'load_start'"),
    ({"gust_lenght": 1.0}, "did you mean 'gust_length'"),
    ({"airspeed_min": 0.0}, "'airspeed_min' must be in [0.1, 100]"),
])
def test_bad_wind_table_is_one_line(table, why):
    assert_table_refused("wind", table, why)


@pytest.mark.slow  # windy flights on two plants (about 60 s)
def test_wind_on_mujoco_equals_the_rigid_plant():
    """Turbulence, a gust, and an external force and body torque switched on mid-run, on a
    vehicle with friction, rotor drag and body drag: MuJoCo (the load in the free joint's
    generalized forces at every stage, flown in the air's frame) flies the same closed loop as
    the exact rigid plant, to round-off."""
    spec = {**SHORT, "vehicle": {**DRAGGY, "rotor_drag": 0.016, "body_drag_x": 0.1, "body_drag_y": 0.05,
                                 "body_drag_z": 0.2}, "wind": GUSTY, "seed": 4}
    rigid, _ = run(resolve({**spec, "plant": {"name": "rigid"}}))
    mj, _ = run(resolve({**spec, "plant": {"name": "mujoco"}}))
    assert str(mj.status_enum()) == str(rigid.status_enum()) == "ok"
    np.testing.assert_allclose(mj.state, rigid.state, rtol=0, atol=1e-10)
    assert np.abs(mj.state[:, 2]).max() > 1e-4  # the wind did act (still air: y ~ 1e-20 m)


def test_wind_round_trips_through_to_dict():
    m = wind_from_mapping(GUSTY, "x")
    assert wind_from_mapping(m.to_dict(), "x") == m


@pytest.mark.parametrize("plant_name", ["paper", "rigid", "mujoco"])
def test_external_force_and_body_torque_enter_newton_and_euler(plant_name):
    """At rest with the rotors off: a world force gives a = F/m - g e_z, and a body torque gives
    I w' = M (the product of inertia Ixz included), on the three plants."""
    from birotor.conventions import Actuators, State
    from birotor.plants import make_plant

    v = birotor.paper_vehicle()
    plant = make_plant(plant_name, v)
    F = np.array([1.0, -2.0, 0.5])
    M = np.array([0.02, -0.01, 0.03])
    h = 1e-5
    with jax.enable_x64(True):
        ps = plant.init(State(*jnp.zeros(12)))
        act = Actuators(*(jnp.asarray(0.0) for _ in range(4)))
        s1 = plant.observe(plant.step(ps, act, 0.0, h, 1, External(jnp.asarray(F), jnp.asarray(M))))
    acc = np.array([float(s1.x_dot), float(s1.y_dot), float(s1.z_dot)]) / h
    np.testing.assert_allclose(acc, F / v.m - [0, 0, v.g], rtol=1e-6)
    rates = np.array([float(s1.phi_dot), float(s1.theta_dot), float(s1.psi_dot)]) / h
    np.testing.assert_allclose(rates, np.linalg.solve(v.inertia, M), rtol=1e-6)


# -- external-load profile (load_file / load_profile) ---------------------------------------------

def test_load_profile_is_linear_between_rows_and_zero_outside():
    from birotor.wind import WindModel, profile_load

    m = WindModel(load_profile=((1.0, 0, 2, 0, 0, 0, 0), (2.0, 0, 4, -2, 0, 0, 1), (4.0, 0, 0, 0, 0, 0, 0)))
    with jax.enable_x64(True):
        for t, fy, fz, mz in ((0.5, 0, 0, 0), (1.0, 2, 0, 0), (1.5, 3, -1, 0.5), (3.0, 2, -1, 0.5),
                              (4.0, 0, 0, 0), (5.0, 0, 0, 0)):
            f, tq = profile_load(m, jnp.asarray(t))
            np.testing.assert_allclose(np.asarray(f), [0, fy, fz], atol=1e-15)
            np.testing.assert_allclose(np.asarray(tq), [0, 0, mz], atol=1e-15)


@pytest.mark.slow  # about 35 s of CLI runs
def test_load_profile_file_gives_the_constant_load_bit_for_bit(tmp_path):
    """A CSV profile that holds the load of GUSTY over the steps of its window flies the run of
    the constant load exactly; run.json records the profile inline and repeats it."""
    const = {"force": [0.0, 1.0, 0.0], "torque": [0.0, 0.0, 0.05], "load_start": 0.1, "load_end": 0.2}
    a, _ = run(resolve({**SHORT, "vehicle": DRAGGY, "wind": const}))
    (tmp_path / "load.csv").write_text("t,fx,fy,fz,mx,my,mz\n0.1,0,1,0,0,0,0.05\n0.1995,0,1,0,0,0,0.05\n")
    cfg = tmp_path / "run.toml"
    cfg.write_text('[wind]\nload_file = "load.csv"\n')  # relative to the config file
    from birotor.experiment import load_config_file

    spec = resolve({**SHORT, "vehicle": DRAGGY, "wind": load_config_file(cfg)["wind"]})
    b, _ = run(spec)
    np.testing.assert_array_equal(a.state, b.state)
    assert spec.to_dict()["wind"]["load_profile"][1] == [0.1995, 0, 1, 0, 0, 0, 0.05]
    c, _ = run(resolve(spec.to_dict()))
    np.testing.assert_array_equal(b.state, c.state)


@pytest.mark.parametrize("text, why", [
    ("t,fx,fy\n0,1,2\n1,1,2\n", "the first line must be the header"),
    ("t,fx,fy,fz\n0,1,2,3\n", "needs 2 to 100000 rows, got 1"),
    ("t,fx,fy,fz\n0,1,2,3\n0,1,2,3\n", "line 3: times must increase"),
    ("t,fx,fy,fz\n0,1,2,3\n1,a,2,3\n", "line 3: not a number"),
    ("t,fx,fy,fz\n0,1,2,3\n1,2e6,2,3\n", "'fx' must be in [-1e+06, 1e+06]"),
    ("t,fx,fy,fz\n0,1,2,3\n1,nan,2,3\n", "line 3: 'fx' must be finite, got nan"),
    ("t,fx,fy,fz\n-1,1,2,3\n1,1,2,3\n", "'t' must be in [0, 1e+07] s"),
    ("t,fx,fy,fz\n0,1,2,3\n1,2,3\n", "line 3: expected 4 values, got 3"),
    ("", "empty load profile"),
    ("t,fx,fy,fz\n", "needs 2 to 100000 rows, got 0"),
    ("t,fx,fy,fz\n0,1,2,3\n5e-7,1,2,3\n", "at least 1e-6 s"),
])
def test_bad_load_profile_file_is_one_line(tmp_path, text, why):
    (tmp_path / "load.csv").write_text(text)
    with pytest.raises(ConfigError) as e:
        resolve({"wind": {"load_file": str(tmp_path / "load.csv")}}, source="run.toml")
    msg = str(e.value)
    assert why in msg and "load.csv" in msg and "\n" not in msg, msg


def test_load_file_and_profile_together_are_refused():
    assert_table_refused("wind", {"load_file": "a.csv", "load_profile": [[0, 0, 0, 0], [1, 0, 0, 0]]},
                         "not both")
    assert_table_refused("wind", {"load_profile": [[0, 0, 0]]}, "needs 2 to 100000 rows")
    assert_table_refused("wind", {"load_profile": "x"}, "list of rows")
    assert_table_refused("wind", {"load_profile": [[0, 0, 0, 0], [1, 0, 0, 0, 0]]}, "row 2")
