"""Analytic cases of the model (free fall, hover, torque-free spin), RK4 order, the two forms."""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from birotor.allocation import actuators_from_inputs, inputs_from_actuators
from birotor.controllers.cascade import hover_inputs
from birotor.conventions import Actuators, State, state_from_array, state_to_array
from birotor.dynamics import (
    actuator_wrench,
    derivative_from_wrench,
    kinetic_energy_rot,
    rotation_matrix,
    state_derivative,
    state_space_derivative,
)
from birotor.sim import rk4_step


@functools.partial(jax.jit, static_argnums=(3, 4))
def _integrate(s, act, v, dt, n):
    return jax.lax.fori_loop(0, n, lambda i, x: rk4_step(x, act, v, dt), s)


def _zero_act():
    return Actuators(*(jnp.asarray(0.0) for _ in range(4)))


def test_free_fall_is_exact(vehicle):
    s = state_from_array(jnp.array([1.0, 2.0, 0, 0, 50.0, 0, 0.1, 0, -0.2, 0, 0.3, 0]))
    dt, n = 0.01, 100
    end = _integrate(s, _zero_act(), vehicle, dt, n)
    t = dt * n
    assert float(end.x) == pytest.approx(1.0 + 2.0 * t, abs=1e-12)
    assert float(end.z) == pytest.approx(50.0 - 0.5 * vehicle.g * t * t, abs=1e-10)
    assert float(end.z_dot) == pytest.approx(-vehicle.g * t, abs=1e-10)
    assert float(end.phi) == pytest.approx(0.1, abs=1e-14)


def test_free_fall_with_friction_reaches_terminal_velocity(vehicle):
    v = dataclasses.replace(vehicle, gamma_z=2.0)
    s = state_from_array(jnp.zeros(12))
    end = _integrate(s, _zero_act(), v, 0.01, 3000)
    assert float(end.z_dot) == pytest.approx(-v.m * v.g / 2.0, rel=1e-4)


def test_hover_equilibrium(vehicle):
    """At the hover pitch forced by the CoM offset, the hover actuators give zero acceleration."""
    th = vehicle.hover_pitch
    assert th == pytest.approx(-np.arctan(vehicle.xc / vehicle.zc))
    act = actuators_from_inputs(hover_inputs(vehicle), vehicle)
    s = State(*(jnp.asarray(c) for c in (0, 0, 0, 0, 5.0, 0, 0, 0, th, 0, 0, 0)))
    ds = np.asarray(state_to_array(state_derivative(s, act, vehicle)))
    np.testing.assert_allclose(ds, 0.0, atol=1e-12)
    # symmetric: equal rotor speeds and tilts, and both rotors tilted forward by the same angle
    assert float(act.omega1) == pytest.approx(float(act.omega2), rel=1e-12)
    assert float(act.tilt1) == pytest.approx(float(act.tilt2), rel=1e-12)
    # the thrust vector passes through the centre of mass: tilt = atan(xc/zc)
    assert float(act.tilt1) == pytest.approx(np.arctan(vehicle.xc / vehicle.zc), rel=1e-12)
    # level attitude is not an equilibrium: the pitch torque is zero but x accelerates
    s0 = s._replace(theta=jnp.asarray(0.0))
    assert abs(float(state_derivative(s0, act, vehicle).x_dot)) > 0.1


def _angular_momentum_norm(s, v, hx=0.0, hz=0.0):
    p, q, r = s.phi_dot, s.theta_dot, s.psi_dot
    L = (v.Ix * p + v.Ixz * r + hx, v.Iy * q, v.Ixz * p + v.Iz * r + hz)
    return float(jnp.sqrt(L[0] ** 2 + L[1] ** 2 + L[2] ** 2))


def test_torque_free_spin_conserves_energy_and_momentum(vehicle):
    s = state_from_array(jnp.array([0, 0, 0, 0, 0, 0, 0, 1.0, 0, 0.5, 0, -0.7]))
    ke0, L0 = float(kinetic_energy_rot(s, vehicle)), _angular_momentum_norm(s, vehicle)
    end = _integrate(s, _zero_act(), vehicle, 1e-3, 5000)
    assert float(kinetic_energy_rot(end, vehicle)) == pytest.approx(ke0, rel=1e-9)
    assert _angular_momentum_norm(end, vehicle) == pytest.approx(L0, rel=1e-9)
    # the motion is not trivial: the rates changed (Ixz couples roll and yaw)
    assert abs(float(end.phi_dot) - 1.0) > 1e-3


def test_gyroscopic_torque_does_no_work(vehicle):
    """Spinning rotors without thrust or drag: energy and |I w + h| are conserved.

    The wrench of spinning, tilted rotors with its thrust and torques set to zero keeps only
    the rotor momentum ``h = Jr (sigma_x, 0, sigma_z)`` (eq. 24, 25): the gyroscopic torque
    ``-w x h`` alone (a vehicle with ``b = d = 0`` is not a valid :class:`Vehicle`).
    """
    act = Actuators(*(jnp.asarray(a) for a in (400.0, 300.0, 0.3, -0.2)))
    zero = jnp.asarray(0.0)
    w = actuator_wrench(act, vehicle)._replace(u1=zero, u2=zero, Mx=zero, My=zero, Mz=zero)
    hx, hz = vehicle.Jr * float(w.sigma_x), vehicle.Jr * float(w.sigma_z)
    assert abs(hx) > 1e-3 and abs(hz) > 1e-3  # the rotors do carry momentum
    s = state_from_array(jnp.array([0, 0, 0, 0, 0, 0, 0, 0.8, 0, -0.4, 0, 0.6]))
    ke0, L0 = float(kinetic_energy_rot(s, vehicle)), _angular_momentum_norm(s, vehicle, hx, hz)
    end = _integrate_wrench(s, w, vehicle, 1e-3, 3000)
    # RK4 at dt = 1 ms over 3 s: the invariants drift by 4e-15 (measured); 1e-9 is a wide
    # margin.  The gyroscopic torque does no work whatever its sign, but with the printed sign
    # (errata E3) |I w + h| would change by 15 % here
    assert float(kinetic_energy_rot(end, vehicle)) == pytest.approx(ke0, rel=1e-9)
    assert _angular_momentum_norm(end, vehicle, hx, hz) == pytest.approx(L0, rel=1e-9)
    assert _angular_momentum_norm(end, vehicle) != pytest.approx(_angular_momentum_norm(s, vehicle),
                                                                 rel=1e-4)


@functools.partial(jax.jit, static_argnums=(3, 4))
def _integrate_wrench(s, w, v, dt, n):
    """Classic RK4 of eq. (29) with the wrench ``w`` held (as the simulator integrates)."""

    def f(x):
        return derivative_from_wrench(x, w, v)

    def rk4(_, x):
        k1 = f(x)
        k2 = f(State(*(a + 0.5 * dt * b for a, b in zip(x, k1, strict=True))))
        k3 = f(State(*(a + 0.5 * dt * b for a, b in zip(x, k2, strict=True))))
        k4 = f(State(*(a + dt * b for a, b in zip(x, k3, strict=True))))
        return State(*(a + dt / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
                       for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)))

    return jax.lax.fori_loop(0, n, rk4, s)


@jax.jit
def _integrate_steps(s, act, v, dt, n):
    """:func:`_integrate` with the step and the count as data: one compilation for every step."""
    return jax.lax.fori_loop(0, n, lambda i, x: rk4_step(x, act, v, dt), s)


def test_rk4_convergence_order(vehicle):
    v = dataclasses.replace(vehicle, gamma_x=0.3, gamma_phi=0.02)
    s0 = state_from_array(jnp.array([0, 1.0, 0, -0.5, 2, 0.2, 0.1, 0.8, -0.2, 0.3, 0.05, -0.4]))
    act = Actuators(*(jnp.asarray(a) for a in (460.0, 440.0, 0.25, 0.15)))
    T = 1.0

    def run(dt, n):
        return np.asarray(state_to_array(_integrate_steps(s0, act, v, jnp.asarray(dt), jnp.asarray(n))))

    ref = run(T / 4000, 4000)
    dts = np.array([T / 25, T / 50, T / 100, T / 200])
    errs = [np.max(np.abs(run(dt, int(round(T / dt))) - ref)) for dt in dts]
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert 3.8 < slope < 4.3, (slope, errs)


def test_two_forms_of_the_model_agree(vehicle, rng):
    """Eq. (29) from actuators and the state-space form eq. (37)-(47) give the same X'."""
    v = dataclasses.replace(vehicle, gamma_x=0.1, gamma_y=0.2, gamma_z=0.3, gamma_phi=0.01,
                            gamma_theta=0.02, gamma_psi=0.03)
    X = rng.normal(size=(200, 12)) * np.array([5, 2, 5, 2, 5, 2, 0.5, 2, 0.5, 2, 1, 2])
    s = state_from_array(jnp.asarray(X))
    act = Actuators(*(jnp.asarray(a) for a in (rng.uniform(100, 900, 200), rng.uniform(100, 900, 200),
                                                rng.uniform(-1, 1, 200), rng.uniform(-1, 1, 200))))
    u = inputs_from_actuators(act, v)
    w = actuator_wrench(act, v)
    a = np.asarray(state_to_array(state_derivative(s, act, v)))
    b = np.asarray(state_to_array(state_space_derivative(s, u, w.sigma_x, w.sigma_z, v)))
    np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-9)


def test_rotation_matrix_is_orthonormal(rng):
    for phi, th, psi in rng.uniform(-3, 3, size=(20, 3)):
        R = np.array(rotation_matrix(phi, th, psi), dtype=float)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(R) == pytest.approx(1.0)
