"""The plant interface: the paper's plant (the previous simulator to round-off), the exact
rigid body (quaternion attitude) and the Euler-angle conversions it rests on."""

from __future__ import annotations

import dataclasses
import importlib.util
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import birotor
from birotor.attitude import (
    body_rates,
    euler_from_quat,
    euler_rates,
    gimbal_locked,
    quat_from_euler,
    quat_to_matrix,
)
from birotor.config import ConfigError
from birotor.conventions import Actuators, State
from birotor.dynamics import rotation_matrix
from birotor.plants import PaperPlant, RigidPlant, make_plant
from birotor.plants.rigid import GIMBAL_LOCK
from birotor.references import make_reference
from birotor.sim import SimConfig, Status, simulate, simulate_batch, stack_vehicles

GOLDEN = Path(__file__).parent / "golden"


def _golden_module():
    spec = importlib.util.spec_from_file_location("make_paper_plant", GOLDEN / "make_paper_plant.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow  # four golden flights compiled (about 60 s)
def test_paper_plant_equals_the_previous_simulator_to_round_off():
    """The paper's plant through AbstractPlant gives the numbers of the simulator before the plant
    interface (commit 1076c02): single runs, substeps with log_every, a batch of different
    vehicles and initial states, and a failed run with its reason.

    To round-off (1e-12 relative), not to the bit: the bits of a run depend on the code XLA
    generates for the loop (its CPU, its jaxlib, how the loop is unrolled and cut), and the
    contract across versions is round-off (docs/performance.md, "Gains as data"); the same
    inputs and seed give the same bits within a version (test_simulate.py).  The reasons, the
    statuses and the end times are identical."""
    g = _golden_module()
    ref = np.load(GOLDEN / "paper_plant.npz")
    for name, fn in g.cases():
        for k, a in g.arrays(fn()).items():
            b = ref[f"{name}/{k}"]
            assert a.shape == b.shape, (name, k)
            if a.dtype.kind in "USbi" or k in ("t", "end_time", "valid"):
                assert np.array_equal(a, b), (name, k, a, b)
            else:
                np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12, err_msg=f"{name}/{k}")


# -- attitude conversions -----------------------------------------------------------------------

def test_quaternion_matches_eq1_rotation(rng):
    ang = rng.uniform([-3, -1.5, -3], [3, 1.5, 3], size=(500, 3))
    q = quat_from_euler(*(jnp.asarray(ang[:, i]) for i in range(3)))
    R = np.asarray(quat_to_matrix(q))
    R1 = np.moveaxis(np.array(rotation_matrix(*(ang[:, i] for i in range(3)))), [0, 1], [1, 2])
    np.testing.assert_allclose(R, R1, atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(q), axis=-1), 1.0, atol=1e-15)


def test_euler_quaternion_round_trip(rng):
    ang = rng.uniform([-3.1, -1.55, -3.1], [3.1, 1.55, 3.1], size=(2000, 3))
    back = np.stack(euler_from_quat(quat_from_euler(*(jnp.asarray(ang[:, i]) for i in range(3)))), -1)
    np.testing.assert_allclose(back, ang, atol=1e-12)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_euler_round_trip_near_90_degrees_pitch(sign):
    """atan2-based pitch keeps precision within 1e-5 rad of +-pi/2 (asin would lose half the
    digits), and the yaw/roll split stays right."""
    for gap in (1e-2, 1e-4, 1e-5):
        theta = sign * (math.pi / 2 - gap)
        q = quat_from_euler(jnp.asarray(0.3), jnp.asarray(theta), jnp.asarray(-0.7))
        phi, th, psi = euler_from_quat(q)
        assert abs(float(th) - theta) < 1e-13
        assert abs(float(phi) - 0.3) < 1e-9 / gap and abs(float(psi) + 0.7) < 1e-9 / gap


def test_euler_rates_round_trip_and_fail_clearly_at_gimbal_lock(rng):
    phi, theta = rng.uniform(-1.5, 1.5, 300), rng.uniform(-1.5, 1.5, 300)
    w = rng.normal(size=(300, 3))
    back = np.asarray(body_rates(phi, theta, euler_rates(phi, theta, jnp.asarray(w))))
    np.testing.assert_allclose(back, w, atol=1e-11)
    # level: body rates are Euler rates (the paper's eq. 9 holds exactly there)
    np.testing.assert_allclose(np.asarray(euler_rates(0.0, 0.0, jnp.asarray(w))), w, atol=0)
    # at +-90 deg pitch the rates are not defined: NaN, never a silent huge number
    for th in (math.pi / 2, -math.pi / 2, math.pi / 2 - 1e-8):
        assert bool(gimbal_locked(th))
        assert np.all(np.isnan(np.asarray(euler_rates(0.2, th, jnp.asarray([0.1, 0.2, 0.3])))[[0, 2]]))
    assert not bool(gimbal_locked(math.pi / 2 - 1e-4))


# -- the rigid-body plant -------------------------------------------------------------------------

def _state(**kw) -> State:
    vals = dict.fromkeys(State._fields, 0.0) | kw
    return State(*(jnp.asarray(float(vals[k])) for k in State._fields))


def _fly(plant, x0: State, acts, dt: float = 1e-3) -> np.ndarray:
    """Open loop: the actuator sequence ``acts (n, 4)`` held per period; the observed states."""
    step = jax.jit(lambda ps, a: plant.step(ps, Actuators(*a), 0.0, dt, 1))

    def body(ps, a):
        ps = step(ps, a)
        return ps, jnp.stack(plant.observe(ps))
    _, xs = jax.lax.scan(body, plant.init(x0), jnp.asarray(acts))
    return np.asarray(xs)


def _manoeuvre(v, amp: float, n: int = 1000, dt: float = 1e-3) -> np.ndarray:
    t = np.arange(n) * dt
    w0, t0 = float(v.hover_rotor_speed), float(v.hover_tilt)
    return np.stack([w0 * (1 + amp * np.sin(7 * t)), w0 * (1 - amp * np.sin(7 * t)),
                     t0 + amp * np.sin(3 * t), t0 - amp * np.cos(5 * t)], -1)


def test_rigid_agrees_with_paper_model_near_level_hover_to_second_order(vehicle):
    """Where the hover is level (xc = 0), eq. (9) is exact to first order: the gap between the
    paper's model and the rigid body grows with the square of the manoeuvre."""
    v = dataclasses.replace(vehicle, xc=0.0)
    gaps = []
    for amp in (1e-3, 1e-2):
        acts = _manoeuvre(v, amp)
        a = _fly(PaperPlant(v), _state(), acts)
        b = _fly(RigidPlant(v), _state(), acts)
        gaps.append(np.abs(a[:, [0, 2, 4]] - b[:, [0, 2, 4]]).max())
    assert gaps[0] < 1e-4, gaps
    assert 60 < gaps[1] / gaps[0] < 160, gaps  # quadratic: x10 amplitude -> x100 gap


def test_rigid_differs_from_paper_model_at_first_order_when_hover_is_pitched(vehicle):
    """Table 1's vehicle hovers pitched by -atan(xc/zc) = -14 deg: there body rates are not
    Euler rates even for small rates (p = phi' - psi' sin(theta)), so the gap is linear."""
    x0 = _state(theta=float(vehicle.hover_pitch))
    gaps = []
    for amp in (1e-3, 1e-2):
        acts = _manoeuvre(vehicle, amp)
        a = _fly(PaperPlant(vehicle), x0, acts)
        b = _fly(RigidPlant(vehicle), x0, acts)
        gaps.append(np.abs(a[:, [0, 2, 4]] - b[:, [0, 2, 4]]).max())
    assert 7 < gaps[1] / gaps[0] < 14, gaps


def test_rigid_conserves_momentum_and_energy_in_free_rotation(vehicle):
    """Rotors stopped (no thrust), no friction: the inertial angular momentum R I w and the
    kinetic energy are constants of the motion of Euler's equation (eq. 27) with the full
    inertia (Ixz), whatever the attitude: a check of the quaternion kinematics and eq. (27)."""
    v = dataclasses.replace(vehicle, Iy=0.3, Ixz=0.05)
    x0 = _state(phi=0.3, theta=-0.4, psi=1.0, phi_dot=2.0, theta_dot=-1.0, psi_dot=3.0)
    p = RigidPlant(v)
    ps = p.init(x0)
    I = np.array(v.inertia)
    act = Actuators(*(jnp.asarray(a) for a in (0.0, 0.0, 0.2, -0.1)))

    def invariants(ps):
        w = np.asarray(ps.body.omega)
        R = np.asarray(quat_to_matrix(ps.body.quat))
        return R @ (I @ w), 0.5 * w @ I @ w
    L0, E0 = invariants(ps)
    step = jax.jit(lambda ps: p.step(ps, act, 0.0, 1e-3, 1))
    for _ in range(2000):
        ps = step(ps)
    L1, E1 = invariants(ps)
    np.testing.assert_allclose(L1, L0, rtol=1e-9, atol=1e-12)
    assert abs(E1 - E0) < 1e-9 * E0
    assert abs(float(jnp.linalg.norm(ps.body.quat)) - 1.0) < 1e-14


def test_rigid_tilt_rate_torque_is_the_rotor_momentum_change(vehicle):
    """Tilting a spinning rotor by d(tilt) gives the body the angular impulse
    -Jr omega1 d(tilt) (cos tilt, 0, -sin tilt) (option off: none)."""
    v = dataclasses.replace(vehicle, Jr=0.02)
    x0 = _state()
    dt, w1 = 1e-3, 500.0
    outs = {}
    for opt in (False, True):
        p = make_plant("rigid", v, {"tilt_rate_torque": opt})
        ps = p.step(p.init(x0), Actuators(*(jnp.asarray(a) for a in (w1, 0.0, 0.0, 0.0))), 0.0, dt, 1)
        ps = p.step(ps, Actuators(*(jnp.asarray(a) for a in (w1, 0.0, 0.01, 0.0))), dt, dt, 1)
        outs[opt] = np.asarray(ps.body.omega)
    impulse = np.array(v.inertia) @ (outs[True] - outs[False])
    expect = -v.Jr * w1 * 0.01 * np.array([math.cos(0.01), 0.0, -math.sin(0.01)])
    # to first order: within the step the new rate already couples with the rotor momentum
    # (-w x h, eq. 23), which adds a y part of order |w| Jr omega1 dt
    np.testing.assert_allclose(impulse, expect, rtol=2e-2, atol=1e-2 * np.abs(expect).max())


@pytest.mark.slow  # about 30 s; the batch contract is in test_simulate.py
def test_rigid_plant_batch_equals_single_runs_to_round_off(vehicle):
    """Same code path; XLA vectorises the quaternion algebra of a batch differently from a
    single run, so they agree to round-off (the paper plant agrees bit for bit)."""
    v2 = dataclasses.replace(vehicle, m=vehicle.m * 1.05)
    c = birotor.make_controller("cbfl", vehicle, dt=1e-3)
    ref = make_reference("hover", {"z": 1.0})
    cfg = SimConfig(duration=0.5, log_every=5)
    x0 = np.zeros((2, 12))
    x0[1, 6] = 0.02
    batch = simulate_batch(c, ref, cfg, make_plant("rigid", stack_vehicles([vehicle, v2])), x0)
    for i, vi in enumerate((vehicle, v2)):
        one = simulate(c, ref, cfg, make_plant("rigid", vi), x0[i])
        np.testing.assert_allclose(batch.state[i], one.state, rtol=1e-12, atol=1e-15)
        assert batch.status_of(i) == one.status_enum()


@pytest.mark.slow  # a rigid flight of its own (about 12 s)
def test_rigid_plant_gimbal_lock_ends_the_run_with_a_fault(vehicle):
    c = birotor.make_controller("cbfl", vehicle, dt=1e-3)
    ref = make_reference("hover", {"z": 1.0})
    x0 = np.zeros(12)
    x0[8] = math.pi / 2 - 1e-7
    res = simulate(c, ref, SimConfig(duration=0.1), make_plant("rigid", vehicle), x0)
    assert res.status_enum() == Status.FAULT
    assert "gimbal lock" in res.reason() and "t = 0 s" in res.reason()
    ps = RigidPlant(vehicle).init(_state(theta=math.pi / 2))
    assert int(RigidPlant(vehicle).fault(ps)) == GIMBAL_LOCK


def test_make_plant_rejects_bad_names_and_options(vehicle):
    for bad, match in ((("rigd", {}), "unknown plant 'rigd' \\(did you mean 'rigid'\\?\\)"),
                       (("rigid", {"tilt_rate": True}), "unknown key 'tilt_rate'"),
                       (("rigid", {"tilt_rate_torque": "yes"}), "tilt_rate_torque"),
                       (("paper", {"vehicle": vehicle}), "not a plant option"),
                       ((5, {}), "unknown plant 5")):
        with pytest.raises(ConfigError, match=match):
            make_plant(bad[0], vehicle, bad[1])
    with pytest.raises(ConfigError, match="plant must be a Vehicle or a plant"):
        simulate(birotor.make_controller("cbfl", vehicle), make_reference("hover", {}),
                 SimConfig(duration=0.01), "mujoco")
