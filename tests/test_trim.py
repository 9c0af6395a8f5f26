"""Trim (birotor.trim, birotor trim): equilibria of the three plants, the closed-form hover, steady
flight with friction, refusals, and the run config it writes."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from birotor.cli import main
from birotor.controllers.cascade import hover_inputs
from birotor.experiment import load_config_file, resolve
from birotor.trim import TOLERANCE, TrimError, accelerations, hover_guess, refine_mujoco, trim

PLANTS = ("paper", "rigid", "mujoco")


@pytest.fixture(scope="module")
def draggy(vehicle):
    """Table 1's vehicle with translational friction (Table 1 has none)."""
    return dataclasses.replace(vehicle, gamma_x=0.5, gamma_y=0.5, gamma_z=0.5)


@pytest.mark.parametrize("plant", PLANTS)
def test_hover_trim_residual_and_closed_form(vehicle, plant):
    """Hover of Table 1's vehicle on each plant: accelerations <= 1e-10, and the closed form of
    docs/conventions.md section 9 (Vehicle.hover_pitch, hover_tilt, hover_rotor_speed,
    cascade.hover_inputs) to round-off."""
    t = trim(vehicle, plant)
    assert t.residual <= TOLERANCE and t.plant == plant
    np.testing.assert_allclose(t.theta, vehicle.hover_pitch, rtol=0, atol=1e-12)
    assert abs(t.phi) <= 1e-12
    np.testing.assert_allclose(t.actuators[2:], [vehicle.hover_tilt] * 2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(t.actuators[:2], [vehicle.hover_rotor_speed] * 2, rtol=1e-12)
    np.testing.assert_allclose(t.inputs, [float(u) for u in hover_inputs(vehicle)], rtol=1e-6,
                               atol=1e-9)  # hover_inputs computes in the input precision (float32)
    assert all(t.state[i] == 0.0 for i in (1, 3, 5, 7, 9, 11))  # at rest


@pytest.mark.parametrize("plant", PLANTS)
def test_steady_flight_trim_balances_the_drag(draggy, vehicle, plant):
    """At (1, 0, 0) m/s with gamma = 0.5 N s/m the vehicle pitches forward (nose down) by about
    atan(gamma v / m g) from hover, and the accelerations are <= 1e-10."""
    t = trim(draggy, plant, (1.0, 0.0, 0.0))
    assert t.residual <= TOLERANCE
    dtheta = t.theta - vehicle.hover_pitch
    np.testing.assert_allclose(dtheta, math.atan(0.5 / (vehicle.m * vehicle.g)), rtol=1e-9)
    assert abs(t.phi) <= 1e-12 and t.state[1] == 1.0
    # the thrust grows to carry the drag: |(u1, u2)| = sqrt((m g)^2 + (gamma v)^2)
    np.testing.assert_allclose(math.hypot(t.inputs[0], t.inputs[1]),
                               math.hypot(vehicle.m * vehicle.g, 0.5), rtol=1e-12)


def test_sideways_and_climbing_flight_rolls_and_converges(draggy):
    t = trim(draggy, "rigid", (0.0, 2.0, -1.0))
    assert t.residual <= TOLERANCE and t.phi < 0  # positive roll moves the vehicle to the right
    assert 1 <= t.iterations <= 10


def test_paper_and_rigid_residuals_agree_at_the_trim(draggy):
    """At zero rates the paper's model and the rigid body have the same accelerations."""
    t = trim(draggy, "paper", (1.0, -0.5, 0.3))
    z = np.array([t.phi, t.theta, t.actuators[2], t.actuators[3], *t.actuators[:2]])
    import jax.numpy as jnp

    a = accelerations("rigid", draggy, jnp.asarray(z), jnp.asarray(t.velocity))
    assert np.max(np.abs(np.asarray(a))) <= TOLERANCE


def test_mujoco_refinement_converges_from_a_perturbed_start(vehicle):
    """The finite-difference Newton of the MuJoCo trim, from a start off by 0.01 rad and 5 rad/s."""
    z0 = hover_guess(vehicle) + np.array([0.01, 0.02, 0.01, -0.01, 5.0, -3.0])
    z, res, k = refine_mujoco(vehicle, z0, (0.0, 0.0, 0.0))
    assert res <= TOLERANCE and 1 <= k <= 10
    np.testing.assert_allclose(z, hover_guess(vehicle), rtol=1e-9, atol=1e-9)


def test_trim_refused_when_the_rotors_cannot_carry_weight_and_drag(vehicle):
    """omega_max 1 % above the hover speed: hover trims, flight at 5 m/s against 5 N s/m does not."""
    v = dataclasses.replace(vehicle, gamma_x=5.0, omega_max=1.01 * float(vehicle.hover_rotor_speed))
    assert trim(v, "rigid").residual <= TOLERANCE
    with pytest.raises(TrimError, match=r"needs omega1 = .* outside \[omega_min, omega_max\]") as e:
        trim(v, "rigid", (5.0, 0.0, 0.0))
    assert "\n" not in str(e.value)


def test_trim_refuses_an_unknown_plant(vehicle):
    with pytest.raises(Exception, match="unknown plant 'rigd'"):
        trim(vehicle, "rigd")


def test_extreme_drag_trims_pitched_nearly_horizontal(vehicle):
    """1000 m/s against 5 N s/m: Newton's angles are wrapped into [-pi, pi) (it wanders), and the
    pitch found is the physical one, below pi/2."""
    t = trim(dataclasses.replace(vehicle, gamma_x=5.0), "rigid", (1000.0, 0.0, 0.0))
    assert t.residual <= TOLERANCE and 1.2 < t.theta < 0.5 * math.pi


@pytest.mark.parametrize("velocity", [(1.0, 2.0), ("a", 0, 0), (math.nan, 0, 0), (1e4, 0, 0)])
def test_trim_refuses_bad_velocities(vehicle, velocity):
    with pytest.raises(Exception, match="velocity must be three"):
        trim(vehicle, "paper", velocity)


def test_cli_trim_prints_and_writes_a_config_that_simulate_accepts(tmp_path, capsys):
    out = tmp_path / "trim.toml"
    assert main(["trim", "--plant", "rigid", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "theta = -0.2443746582 rad (-14.0016 deg)" in text and "438.1808403" in text
    cfg = load_config_file(out)
    assert cfg["plant"] == {"name": "rigid"} and cfg["initial"]["theta"] == -0.24437465818242773
    spec = resolve(cfg)
    assert spec.x0[8] == cfg["initial"]["theta"] and spec.the_plant.name == "rigid"
    assert main(["simulate", "--config", str(out), "--dry-run"]) == 0


def test_cli_trim_with_a_vehicle_file_names_it_in_the_config(tmp_path, capsys):
    from birotor.vehicle import vehicle_to_dict

    vf = tmp_path / "v.toml"
    d = vehicle_to_dict(dataclasses.replace(__import__("birotor").paper_vehicle(), gamma_x=0.5))
    vf.write_text("".join(f"{k} = {v!r}\n".replace("'", '"') for k, v in d.items()))
    out = tmp_path / "t.toml"
    assert main(["trim", "--vehicle", str(vf), "--velocity", "1,0,0", "--out", str(out), "--quiet"]) == 0
    assert capsys.readouterr().out == ""
    cfg = load_config_file(out)
    assert cfg["vehicle"]["file"] == str(vf.resolve()) and cfg["initial"]["x_dot"] == 1.0
    assert resolve(cfg).vehicle.gamma_x == 0.5


@pytest.mark.parametrize("argv, why", [
    (["--velocity", "1,2"], "--velocity must be three comma-separated numbers"),
    (["--velocity", "1,nan,0"], "--velocity must be"),
    (["--velocity", "1e5,0,0"], "each within +-1000"),
    (["--velocity", "1_0,0,0"], "--velocity must be"),
    (["--plant", "rigd"], "invalid choice"),
    (["--vehicle", "/nonexistent.toml"], "file not found"),
])
def test_cli_trim_refusals_are_one_line(argv, why, capsys):
    try:
        code = main(["trim", *argv])
    except SystemExit as e:  # argparse's usage errors
        code = e.code
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("birotor: error:") and why in err[-1], err


def test_cli_trim_refuses_an_impossible_flight(tmp_path, capsys):
    vf = tmp_path / "heavy.toml"
    from birotor.vehicle import paper_vehicle, vehicle_to_dict

    v = paper_vehicle()
    d = {**vehicle_to_dict(v), "gamma_x": 5.0, "omega_max": 1.01 * float(v.hover_rotor_speed)}
    vf.write_text("".join(f"{k} = {val!r}\n".replace("'", '"') for k, val in d.items()))
    assert main(["trim", "--vehicle", str(vf), "--velocity", "5,0,0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot carry weight and drag" in err[0]


# -- [initial] start ------------------------------------------------------------------------------

def test_default_start_is_the_level_rest_and_is_recorded():
    spec = resolve({"initial": {"z": 1.0}})
    assert spec.x0 == (0.0,) * 4 + (1.0,) + (0.0,) * 7 and spec.start == "rest-level"
    assert spec.to_dict()["initial"]["start"] == "rest-level"


@pytest.mark.parametrize("plant", ["paper", "rigid"])
def test_trim_start_takes_the_trim_attitude_at_the_given_position(vehicle, plant):
    spec = resolve({"initial": {"start": "trim", "x": 1.0, "z": 2.0}, "plant": {"name": plant}})
    t = trim(vehicle, plant)
    assert spec.start == "trim" and spec.x0[0] == 1.0 and spec.x0[4] == 2.0
    assert spec.x0[8] == t.theta and spec.x0[6] == t.phi
    assert all(spec.x0[i] == 0.0 for i in (1, 2, 3, 5, 7, 9, 10, 11))
    again = resolve({"initial": spec.to_dict()["initial"], "plant": {"name": plant}})  # run.json
    assert again.x0 == spec.x0 and again.start == "trim"


@pytest.mark.parametrize("table, why", [
    ({"start": "trimm"}, "'start' must be one of 'rest-level', 'trim', got 'trimm' (did you mean 'trim'?)"),
    ({"start": 1}, "'start' must be one of"),
    ({"start": "trim", "theta": 0.0}, "give only the position x, y, z"),
    ({"start": "trim", "x_dot": 1.0}, "give only the position x, y, z"),
    ({"strat": "trim"}, "unknown state 'strat' (did you mean 'start'?)"),
])
def test_bad_start_refused_in_one_line(table, why):
    from conftest import assert_table_refused

    assert_table_refused("initial", table, why)


def test_trim_start_flies_from_the_command_line(tmp_path):
    """``--set initial.start=trim``: run.json records it and repeats it."""
    import json

    out = tmp_path / "run"
    # (3 s towards the default hover: the flight of test_controllers.py, compiled once per session)
    argv = ["simulate", "--trajectory", "hover", "--duration", "3", "--set", "initial.start=trim",
            "--set", "initial.z=1", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    run = json.loads((out / "run.json").read_text())
    assert run["config"]["initial"]["start"] == "trim" and run["config"]["initial"]["theta"] < -0.24
    assert main(["simulate", "--config", str(out / "run.json"), "--dry-run"]) == 0
