"""Linearisation (birotor.linearize, birotor linearize): A, B against finite differences and the
plants' own steps, the hover structure, controllability, the CLI."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from birotor.allocation import actuators_from_inputs
from birotor.cli import main
from birotor.conventions import Inputs, state_from_array, state_to_array
from birotor.linearize import controllability_rank, linearize, plant_rhs
from birotor.plants import make_plant


@pytest.mark.parametrize("plant", ["paper", pytest.param("rigid", marks=pytest.mark.slow)])  # rigid: 11 s
def test_jacobians_match_central_differences(vehicle, plant):
    """A, B by jax.jacfwd against central differences of the same f (step 1e-6): 1e-7 absolute."""
    v = dataclasses.replace(vehicle, gamma_x=0.5, gamma_y=0.3, gamma_z=0.2, gamma_phi=0.1)
    lin = linearize(v, plant, (1.0, 0.5, 0.0))
    f = jax.jit(plant_rhs(plant, v))
    x, u = jnp.asarray(lin.x_trim), jnp.asarray(lin.u_trim)
    h = 1e-6
    A = np.stack([(f(x + h * e, u) - f(x - h * e, u)) / (2 * h) for e in jnp.eye(12)], 1)
    B = np.stack([(f(x, u + h * e) - f(x, u - h * e)) / (2 * h) for e in jnp.eye(4)], 1)
    np.testing.assert_allclose(lin.A, A, atol=1e-7)
    np.testing.assert_allclose(lin.B, B, atol=1e-7)
    assert np.max(np.abs(np.asarray(f(x, u))[1::2])) <= 1e-10  # a trim: accelerations vanish


def test_rigid_rhs_is_the_derivative_of_the_rigid_plant_step(vehicle, rng):
    """The rigid paper-state derivative (jvp of the body -> paper-state map) equals the rate of
    the rigid plant's own RK4 step over a short period, at states away from the trim (the
    difference quotient is first order in the period: 1e-5 s gives about 1e-5 relative)."""
    f = jax.jit(plant_rhs("rigid", vehicle))
    plant = make_plant("rigid", vehicle)
    h = 1e-5

    @jax.jit
    def rate(x, u):
        act = actuators_from_inputs(Inputs(*u), vehicle)
        ps = plant.init(state_from_array(x))
        x1 = state_to_array(plant.observe(plant.step(ps, act, 0.0, h, 1)))
        x_1 = state_to_array(plant.observe(plant.step(ps, act, 0.0, -h, 1)))
        return (x1 - x_1) / (2 * h)

    for _ in range(3):
        x = jnp.asarray(rng.normal(0, 0.3, 12))
        u = jnp.asarray([13.0, 53.0, 0.0, 0.0]) + jnp.asarray(rng.normal(0, 1.0, 4))
        np.testing.assert_allclose(rate(x, u), f(x, u), rtol=1e-6, atol=1e-6)


def test_hover_structure_and_controllability(vehicle):
    """At hover: x'' = g theta, y'' = -g cos(theta_h) phi (eq. 17 linearised); pitch is driven by
    u1 and u2 through M_y = zc u1 - xc u2 (eq. 22); all eigenvalues 0 (chains of integrators);
    rank 12.  On the rigid plant a yaw torque also accelerates the Euler roll, by
    tan(theta_h) r' (the kinematics the paper's eq. 9 drops)."""
    p, r = linearize(vehicle, "paper"), linearize(vehicle, "rigid")
    th = vehicle.hover_pitch
    for lin in (p, r):
        assert lin.rank == 12
        np.testing.assert_allclose(lin.A[1, 8], vehicle.g, rtol=1e-12)
        np.testing.assert_allclose(lin.A[3, 6], -vehicle.g * np.cos(th), rtol=1e-12)
        np.testing.assert_allclose(lin.B[9, :2], np.array([vehicle.zc, -vehicle.xc]) / vehicle.Iy,
                                   rtol=1e-12)
        assert np.max(np.abs(lin.eigenvalues)) < 1e-6
    np.testing.assert_allclose(p.B[7, 2], -vehicle.Ixz / vehicle.det_xz, rtol=1e-12)  # I^-1 of eq. (8)
    np.testing.assert_allclose(r.B[7, 2] - p.B[7, 2], np.tan(th) * r.B[11, 2] * np.cos(th), rtol=1e-9)


def test_controllability_rank_drops_without_an_input():
    A = np.diag(np.ones(3), 1)[:4, :4]
    B = np.array([[0.0], [0.0], [0.0], [1.0]])
    assert controllability_rank(A, B) == 4
    assert controllability_rank(A, np.array([[1.0], [0.0], [0.0], [0.0]])) == 1


def test_cli_linearize_writes_npz_and_markdown(tmp_path, capsys):
    out = tmp_path / "lin"
    assert main(["linearize", "--plant", "rigid", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Controllability rank: 12 of 12" in text and "| phi_dot |" in text
    d = np.load(out / "linearization.npz")
    assert d["A"].shape == (12, 12) and d["B"].shape == (12, 4) and int(d["rank"]) == 12
    np.testing.assert_allclose(d["x_trim"][8], -0.24437465818242773, rtol=1e-15)
    assert (out / "linearization.md").read_text().startswith("# Linearisation of the rigid plant")


@pytest.mark.parametrize("argv, why", [
    (["--plant", "mujoco"], "cannot be linearised"),
    (["--velocity", "1,2,x"], "--velocity must be"),
    (["--out", ""], "--out: empty path"),
])
def test_cli_linearize_refusals(argv, why, capsys):
    try:
        code = main(["linearize", *argv])
    except SystemExit as e:
        code = e.code
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("birotor: error:") and why in err[-1], err


def test_linearize_is_float64_inside(vehicle):
    """The Jacobians come out in float64 whatever JAX's global flag."""
    with jax.enable_x64(False):
        lin = linearize(vehicle, "paper")
    assert lin.A.dtype == np.float64 and abs(lin.A[1, 8] - vehicle.g) < 1e-12
