"""Allocation eq. (30)-(35): closed-form inverse, exact round trips, saturation."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from birotor.allocation import (
    actuators_from_inputs,
    allocate,
    allocation_matrix,
    allocation_matrix_inverse,
    inputs_from_actuators,
    saturate,
    yaw_scale,
)
from birotor.conventions import Actuators, Inputs
from birotor.vehicle import paper_vehicle

V = paper_vehicle()
finite = dict(allow_nan=False, allow_infinity=False)


def test_eq32_closed_form_inverse(vehicle):
    np.testing.assert_allclose(allocation_matrix_inverse(vehicle) @ allocation_matrix(vehicle),
                               np.eye(4), atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(
    u1=st.floats(-200, 200, **finite), u2=st.floats(1e-3, 400, **finite),
    u3=st.floats(-20, 20, **finite), u4=st.floats(-50, 50, **finite),
)
def test_round_trip_inputs_actuators_inputs(u1, u2, u3, u4):
    u = Inputs(*(jnp.asarray(x) for x in (u1, u2, u3, u4)))
    back = inputs_from_actuators(actuators_from_inputs(u, V), V)
    scale = max(abs(u1), abs(u2), abs(u3), abs(u4), 1.0)
    for a, b in zip(u, back, strict=True):
        assert abs(float(a) - float(b)) <= 1e-12 * scale


@settings(max_examples=200, deadline=None)
@given(
    w1=st.floats(1.0, 2000, **finite), w2=st.floats(1.0, 2000, **finite),
    t1=st.floats(-1.5, 1.5, **finite), t2=st.floats(-1.5, 1.5, **finite),
)
def test_round_trip_actuators_inputs_actuators(w1, w2, t1, t2):
    act = Actuators(*(jnp.asarray(x) for x in (w1, w2, t1, t2)))
    back = actuators_from_inputs(inputs_from_actuators(act, V), V)
    assert float(back.omega1) == pytest.approx(w1, rel=1e-9)
    assert float(back.omega2) == pytest.approx(w2, rel=1e-9)
    assert float(back.tilt1) == pytest.approx(t1, abs=1e-9)
    assert float(back.tilt2) == pytest.approx(t2, abs=1e-9)


def test_eq31_matrix_matches_forward_map(vehicle, rng):
    act = Actuators(*(jnp.asarray(a) for a in (rng.uniform(100, 900, 50), rng.uniform(100, 900, 50),
                                                rng.uniform(-1, 1, 50), rng.uniform(-1, 1, 50))))
    w1s, w2s = np.asarray(act.omega1) ** 2, np.asarray(act.omega2) ** 2
    X = np.stack([np.cos(act.tilt1) * w1s, np.cos(act.tilt2) * w2s,
                  np.sin(act.tilt1) * w1s, np.sin(act.tilt2) * w2s])
    np.testing.assert_allclose(allocation_matrix(vehicle) @ X,
                               np.stack(inputs_from_actuators(act, vehicle)), rtol=1e-12)


def test_eq33_printed_form_is_dimensionally_wrong(vehicle):
    """Eq. (33) as printed, w = sqrt((R1^2 + R3^2)/b), does not invert eq. (31)."""
    act = Actuators(*(jnp.asarray(x) for x in (450.0, 430.0, 0.2, 0.25)))
    u = np.array(inputs_from_actuators(act, vehicle), dtype=float)
    R = allocation_matrix_inverse(vehicle) @ u
    printed = np.sqrt((R[0] ** 2 + R[2] ** 2) / vehicle.b)
    corrected = (R[0] ** 2 + R[2] ** 2) ** 0.25
    assert corrected == pytest.approx(450.0, rel=1e-12)
    assert abs(printed - 450.0) > 1e3


def test_saturation_clips_and_flags(vehicle):
    v = dataclasses.replace(vehicle, omega_max=500.0, tilt_max=0.3)
    act = Actuators(*(jnp.asarray(x) for x in (600.0, 400.0, 0.2, -0.5)))
    out, clipped = saturate(act, v)
    assert bool(clipped)
    assert float(out.omega1) == 500.0 and float(out.omega2) == 400.0
    assert float(out.tilt2) == -0.3 and float(out.tilt1) == 0.2
    out2, clipped2 = saturate(Actuators(*(jnp.asarray(x) for x in (450.0, 400.0, 0.2, -0.1))), v)
    assert not bool(clipped2)


# -- limits: "clip" and "priority" (thrust and attitude before yaw), unallocated wrench ---------

LIMITED = dataclasses.replace(V, omega_max=520.0, tilt_max=0.3)


def _inputs(u):
    return Inputs(*(jnp.asarray(float(x)) for x in u))


def _within_limits(act, v, tol=1e-9):
    a = [float(x) for x in act]
    return (all(v.omega_min - tol <= w <= v.omega_max + tol for w in a[:2])
            and all(abs(t) <= v.tilt_max + tol for t in a[2:]))


@pytest.mark.parametrize("mode", ["clip", "priority"])
def test_allocate_feasible_demand_is_the_inverse_map(mode):
    u = inputs_from_actuators(Actuators(*(jnp.asarray(x) for x in (450.0, 430.0, 0.2, 0.28))), V)
    act, exceeded, du = allocate(u, V, LIMITED, mode)
    ref = actuators_from_inputs(u, V)
    for a, b in zip(act, ref, strict=True):
        assert float(a) == float(b)
    assert not any(bool(e) for e in exceeded)
    assert np.all(np.asarray(du) == 0.0)


@pytest.mark.slow  # many allocations (about 8 s)
@given(st.tuples(st.floats(300, 600), st.floats(300, 600), st.floats(-0.6, 0.6), st.floats(-0.6, 0.6)))
@settings(max_examples=100, deadline=None)
def test_priority_keeps_thrust_and_attitude_and_scales_yaw_only(a):
    """Property: the "priority" actuators are within the limits; when the demand without yaw is
    feasible, u1, u2 and u4 are met exactly and u3 is scaled by the largest feasible lam (to
    2**-24); the unallocated wrench is the demand minus eq. (31) of the actuators."""
    u = inputs_from_actuators(Actuators(*(jnp.asarray(x) for x in a)), V)
    act, exceeded, du = allocate(u, V, LIMITED, "priority")
    assert _within_limits(act, LIMITED)
    got = inputs_from_actuators(act, V)
    np.testing.assert_allclose(np.asarray(du), np.asarray(u) - np.asarray(got), rtol=1e-9, atol=1e-9)
    lam, _ = yaw_scale(u, V, LIMITED)
    lam = float(lam)
    yaw_free = _inputs((u.u1, u.u2, 0.0, u.u4))
    feasible0 = _within_limits(actuators_from_inputs(yaw_free, V), LIMITED, tol=0.0)
    assert bool(np.any(exceeded)) == (lam < 1.0)
    if feasible0:
        for k in (0, 1, 3):  # thrusts (so the pitch torque zc u1 - xc u2) and roll are met
            assert float(got[k]) == pytest.approx(float(u[k]), rel=1e-9, abs=1e-9)
        assert float(got[2]) == pytest.approx(lam * float(u.u3), rel=1e-9, abs=1e-9)
        if lam < 1.0:  # a little more yaw would break a limit
            more = _inputs((u.u1, u.u2, min(lam + 2.0**-22, 1.0) * float(u.u3), u.u4))
            assert not _within_limits(actuators_from_inputs(more, V), LIMITED, tol=0.0)


@given(st.tuples(st.floats(0, 900), st.floats(0, 900), st.floats(-3, 3), st.floats(-3, 3)))
@settings(max_examples=100, deadline=None)
def test_clip_flags_and_unallocated_wrench(a):
    """Property: "clip" flags exactly the actuators outside their range; the trig-free
    unallocated wrench equals the demand minus eq. (31) of the clipped actuators."""
    u = inputs_from_actuators(Actuators(*(jnp.asarray(x) for x in a)), V)
    raw = actuators_from_inputs(u, V)
    act, exceeded, du = allocate(u, V, LIMITED, "clip")
    assert _within_limits(act, LIMITED)
    assert [bool(e) for e in exceeded] == [
        not (LIMITED.omega_min <= float(raw.omega1) <= LIMITED.omega_max),
        not (LIMITED.omega_min <= float(raw.omega2) <= LIMITED.omega_max),
        abs(float(raw.tilt1)) > LIMITED.tilt_max, abs(float(raw.tilt2)) > LIMITED.tilt_max]
    want = np.asarray(u) - np.asarray(inputs_from_actuators(act, V))
    np.testing.assert_allclose(np.asarray(du), want if np.any(exceeded) else 0.0, rtol=1e-9, atol=1e-8)


def test_allocate_refuses_unknown_mode():
    with pytest.raises(ValueError, match="allocation mode"):
        allocate(_inputs((0, 10, 0, 0)), V, LIMITED, "yaw-first")
