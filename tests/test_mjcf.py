"""MuJoCo models generated from a vehicle (:mod:`birotor.plants.mjcf`, ``MjSpec``) against the
paper's model, and the engine that steps them (:mod:`birotor.plants.mujoco_engine`: the Python
engine and the compiled XLA FFI handler, which give the same bits).

Tolerances: the mass properties, the wrench and the instantaneous accelerations agree with
:mod:`birotor.dynamics` to rounding (relative 1e-12; measured 1e-15 .. 6e-14, the rotor-speed
hold by the spin joints' armature included: its residue ``(J_r / A) (J_r / I)`` is 2e-17 at
``A = 1e10``); a step of a Runge-Kutta integrator agrees with the exact solution of the friction
ODEs to 1e-10 and 1e-9 (measured 1e-13 and 1.3e-10, RK4's own error), which a friction force
held over the step (not evaluated at every stage) would miss by 5e-5 and 4e-4.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import birotor
from birotor import dynamics
from birotor.config import ConfigError
from birotor.conventions import Actuators, State
from birotor.plants import mjcf, mujoco_engine
from birotor.plants.mujoco_engine import Engine, advance_batch, engine_for, fault_text
from birotor.sim import stack_vehicles
from birotor.vehicle import load_vehicle

EXAMPLE = Path(birotor.__file__).parent / "data" / "example_vehicle.toml"
TILTS = [(0.0, 0.0), (0.3, -0.7), (1.2, 2.5), (-math.pi, 0.1)]


@pytest.fixture(scope="module", params=["paper", "example"])
def any_vehicle(request) -> birotor.Vehicle:
    return load_vehicle() if request.param == "paper" else load_vehicle(EXAMPLE)


@pytest.fixture(scope="module")
def paper() -> birotor.Vehicle:
    return load_vehicle()


def rot(q: np.ndarray) -> np.ndarray:
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(q, dtype=np.float64) / np.linalg.norm(q))
    return R.reshape(3, 3)


def random_state(rng: np.random.Generator, rates: float = 3.0, speed: float = 2.0) -> np.ndarray:
    q = rng.normal(size=4)
    return np.concatenate([rng.normal(size=3), q / np.linalg.norm(q), speed * rng.normal(size=3),
                           rates * rng.normal(size=3)])


def random_act(rng: np.random.Generator) -> np.ndarray:
    return np.array([380 + 120 * rng.random(), 380 + 120 * rng.random(), rng.normal(), rng.normal()])


def paper_accelerations(v: birotor.Vehicle, x: np.ndarray, act: np.ndarray) -> np.ndarray:
    """Eq. (17) in the world frame and eq. (27)-(29) (Euler's equation with rotor momentum).

    The paper's state is Euler angles; here the attitude enters eq. (17) through the rotation
    matrix of the quaternion, and eq. (27) needs only the body rates, so both are exact at any
    attitude (eq. 9 is a statement about the kinematics, not used here).
    """
    wr = dynamics.actuator_wrench(Actuators(*(jnp.float64(a) for a in act)), v)
    F = rot(x[3:7]) @ np.array([float(wr.u1), 0.0, float(wr.u2)])
    gam = np.array([v.gamma_x, v.gamma_y, v.gamma_z])
    lin = (F - gam * x[7:10]) / v.m - np.array([0.0, 0.0, v.g])  # eq. (17), (15)
    p, q, r = (jnp.float64(w) for w in x[10:13])
    z = jnp.float64(0.0)
    s = State(z, z, z, z, z, z, z, p, z, q, z, r)
    ang = dynamics.rotational_acceleration(s, wr.Mx, wr.My, wr.Mz, wr.sigma_x, wr.sigma_z, v)
    return np.concatenate([lin, np.array([float(a) for a in ang])])


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / max(np.max(np.abs(b)), 1e-300))


# ------------------------------------------------------------------------------------------
# The model
# ------------------------------------------------------------------------------------------


def test_model_is_built_with_mjspec_and_its_xml_loads(any_vehicle):
    v = dataclasses.replace(any_vehicle, gamma_x=0.1, gamma_y=0.2, gamma_z=0.3, gamma_phi=0.04,
                            gamma_theta=0.05, gamma_psi=0.06)
    m = mjcf.build_model(v, 1e-3)
    assert (m.nq, m.nv, m.nu) == (9, 8, 2)
    assert m.opt.timestep == 1e-3 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_AUTORESET
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert not m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_DAMPER  # the friction
    assert m.opt.density == 0 and m.opt.viscosity == 0 and np.all(m.opt.wind == 0)
    assert np.all(m.opt.gravity == [0.0, 0.0, -v.g])
    # friction per dof: eq. (15) linear on the world velocity, eq. (26) quadratic on the rates
    assert m.dof_damping.tolist() == [0.1, 0.2, 0.3, 0, 0, 0, 0, 0]
    assert m.dof_dampingpoly[:, 0].tolist() == [0, 0, 0, 0.04, 0.05, 0.06, 0, 0]
    assert np.all(m.dof_dampingpoly[:, 1:] == 0) and np.all(m.dof_frictionloss == 0)
    assert m.dof_armature.tolist() == [0] * 6 + [mjcf.SPIN_ARMATURE] * 2
    assert mjcf.build_model(v, 1e-3) is m  # cached
    assert mjcf.build_model(v, 1e-3, visual=False).ngeom == 0 < m.ngeom
    # the XML MuJoCo writes from the spec loads, and is the model to its 6 printed digits
    xml = mjcf.mjcf_from_vehicle(v, 1e-3)
    root = ET.fromstring(xml)
    assert root.tag == "mujoco" and root.find("option").get("integrator") == "RK4"
    flags = root.find("option").find("flag")
    assert flags.get("contact") == "disable" and flags.get("autoreset") == "disable"
    loaded = mujoco.MjModel.from_xml_string(xml)
    mjcf.set_friction(loaded)
    assert np.allclose(loaded.body_mass, m.body_mass, rtol=1e-5, atol=0)
    assert np.allclose(loaded.dof_damping, m.dof_damping)
    assert np.allclose(loaded.dof_dampingpoly, m.dof_dampingpoly)


@pytest.mark.parametrize("tilts", TILTS)
def test_mass_com_inertia_are_the_vehicles(any_vehicle, tilts):
    v = any_vehicle
    m = copy.copy(mjcf.build_model(v, 1e-3))
    mjcf.set_tilts(m, *tilts)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)  # airframe at the origin, level: world frame = B
    assert abs(m.body_subtreemass[1] - v.m) <= 1e-12 * v.m
    assert np.max(np.abs(d.subtree_com[1] - d.xpos[1])) <= 1e-12 * v.l
    I = v.inertia
    # joint-space inertia of the free joint: diag(m I3, I) (linear world, angular body)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    assert np.max(np.abs(M[:3, :3] - v.m * np.eye(3))) <= 1e-12 * v.m
    assert np.max(np.abs(M[:3, 3:6])) <= 1e-12 * v.m * v.l
    assert rel_err(M[3:6, 3:6], I) <= 1e-12
    # the same from the bodies' inertias (an independent sum, parallel-axis theorem)
    com = d.subtree_com[1]
    total = np.zeros((3, 3))
    for b in range(1, m.nbody):
        R = d.ximat[b].reshape(3, 3)
        r = d.xipos[b] - com
        total += R @ np.diag(m.body_inertia[b]) @ R.T + m.body_mass[b] * (r @ r * np.eye(3) - np.outer(r, r))
    assert rel_err(total, I) <= 1e-12
    # the spin axes are the tilted rotor axes: +z_T1 and -z_T2
    a1 = np.array([math.sin(tilts[0]), 0.0, math.cos(tilts[0])])
    a2 = np.array([math.sin(tilts[1]), 0.0, math.cos(tilts[1])])
    assert np.allclose(d.xaxis[1], a1, atol=1e-15) and np.allclose(d.xaxis[2], -a2, atol=1e-15)
    assert np.allclose(M[6, 3:6], v.Jr * a1, atol=1e-15) and np.allclose(M[7, 3:6], -v.Jr * a2, atol=1e-15)


def test_airframe_is_what_is_left(paper):
    af = mjcf.airframe_of(paper)
    mp = af.prop_mass
    assert mp == pytest.approx(1e-6 * paper.m)
    r = mjcf.hub_positions(paper)
    assert np.allclose(af.mass * af.com + mp * (r[0] + r[1]), 0.0, atol=1e-20)
    assert np.all(af.principal_moments > 0)


# ------------------------------------------------------------------------------------------
# Forces and accelerations against dynamics.py
# ------------------------------------------------------------------------------------------


def test_wrench_at_rest_is_actuator_wrench(any_vehicle, rng):
    v = any_vehicle
    eng = Engine(v, 1e-3)
    for _ in range(6):
        x = random_state(rng, rates=0.0, speed=0.0)
        act = random_act(rng)
        acc = eng.accelerations(x, act)
        wr = dynamics.actuator_wrench(Actuators(*(jnp.float64(a) for a in act)), v)
        force_b = np.array([float(wr.u1), 0.0, float(wr.u2)])
        torque_b = np.array([float(wr.Mx), float(wr.My), float(wr.Mz)])
        fa = eng.data.qfrc_actuator[:6]
        R = rot(x[3:7])
        assert rel_err(fa[:3], R @ force_b) <= 1e-12  # world-frame force on the free joint
        assert rel_err(fa[3:], torque_b) <= 1e-12  # body-frame torque about the CoM, eq. (22)
        assert rel_err(v.m * (acc[:3] + [0.0, 0.0, v.g]), R @ force_b) <= 1e-12
        assert rel_err(v.inertia @ acc[3:], torque_b) <= 1e-12


def test_gyroscopic_torque_is_the_papers(any_vehicle, rng):
    """Body rates and spinning rotors: MuJoCo's multibody dynamics give eq. (27)-(29)."""
    v = any_vehicle
    eng = Engine(v, 1e-3)
    for _ in range(8):
        x = random_state(rng)
        act = random_act(rng)
        acc = eng.accelerations(x, act)
        ref = paper_accelerations(v, x, act)
        assert rel_err(acc[3:], ref[3:]) <= 1e-12
        assert rel_err(acc[:3], ref[:3]) <= 1e-12
        # the motors hold the rotor speeds: no spin acceleration
        assert np.max(np.abs(eng.data.qacc[6:8])) <= 1e-12 * np.max(np.abs(act[:2]))
    # the gyroscopic part alone is large here (not hidden in the other terms)
    x = np.array([0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 2.0, 0.0, 0.0])
    act = np.array([500.0, 300.0, 0.0, 0.0])
    still = dataclasses.replace(v, Jr=0.0)
    gyro = Engine(v, 1e-3).accelerations(x, act) - Engine(still, 1e-3).accelerations(x, act)
    sigma_z = act[0] - act[1]
    assert gyro[4] == pytest.approx(2.0 * v.Jr * sigma_z / v.Iy, rel=1e-9)  # -w x h, eq. (23)-(25)


def test_gyroscopic_over_a_tiny_step(paper, rng):
    """The same over one step of h = 1e-7 s: (w(h) - w(0)) / h = w' + O(h)."""
    h = 1e-7
    eng = Engine(paper, h)
    for _ in range(3):
        x = random_state(rng)
        act = random_act(rng)
        x1, code = eng.advance(x, act, 1)
        assert code == 0
        ref = paper_accelerations(paper, x, act)
        assert rel_err((x1[10:13] - x[10:13]) / h, ref[3:]) <= 1e-5
        assert rel_err((x1[7:10] - x[7:10]) / h, ref[:3]) <= 1e-5
        assert np.allclose(eng.data.qvel[6:8], act[:2], rtol=1e-12)  # spin held through the stages


def test_friction(paper, rng):
    v = dataclasses.replace(paper, gamma_x=0.7, gamma_y=1.3, gamma_z=2.1, gamma_phi=0.05,
                            gamma_theta=0.02, gamma_psi=0.08)
    eng = Engine(v, 1e-3)
    for _ in range(4):
        x = random_state(rng, rates=4.0, speed=5.0)
        for act in (np.zeros(4), random_act(rng)):
            acc = eng.accelerations(x, act)
            assert rel_err(acc, paper_accelerations(v, x, act)) <= 1e-12
        # rotors off: only gravity and friction
        acc = eng.accelerations(x, np.zeros(4))
        gam = np.array([v.gamma_x, v.gamma_y, v.gamma_z])
        assert rel_err(acc[:3] + [0, 0, v.g], -gam * x[7:10] / v.m) <= 1e-12  # eq. (15)
        w = x[10:13]
        M = -np.array([v.gamma_phi, v.gamma_theta, v.gamma_psi]) * w * np.abs(w)  # eq. (26)
        I = v.inertia
        assert rel_err(I @ acc[3:] + np.cross(w, I @ w), M) <= 1e-12


def test_friction_acts_at_every_stage(paper):
    """One RK4 step of a pure friction motion against the exact solution."""
    v = dataclasses.replace(paper, gamma_x=paper.m, gamma_theta=paper.Iy)
    h = 0.01
    eng = Engine(v, h)
    vx0, q0 = 3.0, 2.0
    x = np.array([0, 0, 0, 1, 0, 0, 0, vx0, 0, 0, 0, q0, 0])
    x1, code = eng.advance(x, np.zeros(4), 1)
    assert code == 0
    assert x1[7] == pytest.approx(vx0 * math.exp(-h), rel=1e-10)  # x'' = -(gamma_x / m) x'
    # q' = -(gamma_theta / Iy) q|q|; RK4's local error is O((q0 h)^5) = 3e-9
    assert x1[11] == pytest.approx(q0 / (1 + q0 * h), rel=1e-9)
    # friction held over the step (evaluated once) would give the Euler step, off by O(h^2)
    assert abs(x1[7] - vx0 * (1 - h)) > 1e-5 * vx0 and abs(x1[11] - q0 * (1 - q0 * h)) > 1e-4 * q0


def test_zero_rotor_inertia(paper, rng):
    v = dataclasses.replace(paper, Jr=0.0)
    eng = Engine(v, 1e-3)
    assert eng.model.nv == 6
    x = random_state(rng)
    act = random_act(rng)
    assert rel_err(eng.accelerations(x, act), paper_accelerations(v, x, act)) <= 1e-12
    assert eng.advance(x, act, 3)[1] == 0


# ------------------------------------------------------------------------------------------
# Input boundary
# ------------------------------------------------------------------------------------------


def test_name_with_markup_is_escaped(paper):
    """The vehicle's name is the only text from the user: it is MuJoCo's model name (no XML is
    written by hand), and MuJoCo's writer escapes it."""
    name = "<x a=\"1\"/>&'\""
    v = dataclasses.replace(paper, name=name)
    xml = mjcf.mjcf_from_vehicle(v, 1e-3)
    assert name not in xml and "<x" not in xml
    assert ET.fromstring(xml).get("model") == name
    m = mjcf.build_model(v, 1e-3)
    assert m.names.split(b"\x00")[0].decode() == name
    odd = dataclasses.replace(paper, name="a\x01b\u00e9\n<")
    assert ET.fromstring(mjcf.mjcf_from_vehicle(odd, 1e-3)).get("model") == "a?b\u00e9?<"
    mjcf.build_model(odd, 1e-3)


@pytest.mark.parametrize("jr, why", [(0.003, "triangle inequality"), (0.02, "not positive definite"),
                                     (1e-17, "below 1e-15")])
def test_vehicle_mujoco_cannot_build(paper, jr, why):
    v = dataclasses.replace(paper, Jr=jr)  # the Vehicle itself accepts it
    with pytest.raises(ConfigError) as err:
        mjcf.build_model(v, 1e-3, source="my.toml")
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("my.toml: MuJoCo cannot build this vehicle")
    assert why in msg and repr(jr) in msg
    with pytest.raises(ConfigError):
        Engine(v, 1e-3)


def test_compiler_error_is_one_line(paper, monkeypatch):
    massless = "<mujoco><worldbody><body><freejoint/></body></worldbody></mujoco>"
    monkeypatch.setattr(mjcf, "spec_from_vehicle", lambda *a, **k: mujoco.MjSpec.from_string(massless))
    with pytest.raises(ConfigError) as err:
        mjcf.build_model(paper, 1.2345e-4, source="my.toml")  # a timestep not in the cache
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("my.toml: MuJoCo cannot build this vehicle: ")


def test_bad_arguments(paper):
    for h in (0.0, -1e-3, math.inf, math.nan, "x"):
        with pytest.raises(ConfigError, match="timestep"):
            mjcf.build_model(paper, h, source="sim")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="Vehicle"):
        mjcf.build_model("paper", 1e-3)  # type: ignore[arg-type]
    stacked = jax.tree.map(lambda a, b: np.array([a, b]), paper, paper)
    with pytest.raises(ConfigError, match="stacked"):
        mjcf.build_model(stacked, 1e-3)
    eng = engine_for(paper, 1e-3)
    with pytest.raises(ValueError):
        eng.advance(np.zeros(12), np.zeros(4), 1)


# ------------------------------------------------------------------------------------------
# Engine: faults, determinism, callbacks, batches
# ------------------------------------------------------------------------------------------


def test_divergence_gives_fault_codes(paper, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo would write MUJOCO_LOG.TXT here if it printed
    eng = Engine(paper, 1e-3)
    x0 = np.array([0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0.0])
    hover = np.array([438.2, 438.2, 0.2444, 0.2444])
    W = {name: 1 << int(w) for name, w in mujoco.mjtWarning.__members__.items() if name != "mjNWARNING"}
    cases = [
        (np.r_[x0[:10], 1e12, 0, 0], hover, W["mjWARN_BADQVEL"]),
        (np.r_[x0[:10], 1e8, -1e8, 1e8], hover, W["mjWARN_BADQACC"]),
        (np.r_[x0[:3], np.nan, x0[4:]], hover, mujoco_engine.FAULT_NONFINITE_STATE),
        (np.r_[x0[:12], np.inf], hover, mujoco_engine.FAULT_NONFINITE_STATE),
        (x0, np.array([np.nan, 1, 0, 0]), mujoco_engine.FAULT_NONFINITE_INPUT),
        (x0, np.array([1e6, 1e6, 0.0, 0.0]), W["mjWARN_BADCTRL"]),  # omega^2 > 1e10
        (x0, np.array([1e5, 1e5, 0.3, -0.3]),  # spins up beyond 1e10 rad/s
         W["mjWARN_BADQVEL"] | W["mjWARN_BADQACC"] | W["mjWARN_INERTIA"]),
        (np.r_[x0[:3], 0, 0, 0, 0, x0[7:]], hover, mujoco_engine.FAULT_BAD_QUATERNION),
    ]
    for x, act, bit in cases:
        out, code = eng.advance(x, act, 2000)
        assert code & bit, (x, act, code, fault_text(code))
        assert out.shape == (13,)
        text = fault_text(code)
        assert "\n" not in text and text != "no fault"
    assert "mjWARN_BADQACC" in fault_text(W["mjWARN_BADQACC"])
    assert "bad acceleration" in fault_text(W["mjWARN_BADQACC"])
    assert fault_text(0) == "no fault"
    assert "unknown" in fault_text(1 << 30)
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    # the engine is fine afterwards
    assert eng.advance(x0, hover, 5)[1] == 0


def test_deterministic(paper, rng):
    eng = Engine(paper, 1e-3)
    x = random_state(rng)
    act = random_act(rng)
    a, ca = eng.advance(x, act, 50)
    eng.advance(random_state(rng), random_act(rng), 7)  # nothing carries over
    b, cb = eng.advance(x, act, 50)
    c, cc = Engine(paper, 1e-3).advance(x, act, 50)
    assert ca == cb == cc == 0
    assert a.tobytes() == b.tobytes() == c.tobytes()
    assert abs(np.linalg.norm(a[3:7]) - 1.0) <= 1e-14  # MuJoCo normalises the quaternion


def test_hover_is_an_equilibrium(any_vehicle):
    v = any_vehicle
    th = float(v.hover_pitch)
    x = np.array([0, 0, 1, math.cos(th / 2), 0, math.sin(th / 2), 0, 0, 0, 0, 0, 0, 0])
    w, t = float(v.hover_rotor_speed), float(v.hover_tilt)
    assert abs(t + th) < 1e-15  # the rotor axes are vertical: thrust along z_G through the CoM
    acc = Engine(v, 1e-3).accelerations(x, np.array([w, w, t, t]))  # drag torques cancel
    assert np.max(np.abs(acc)) <= 1e-12 * v.g


def test_no_python_runs_inside_the_step(paper, rng):
    """Friction and the rotor-speed hold are MuJoCo's own (damping, armature): nothing is
    installed in MuJoCo's process-global callbacks, and a Python callback someone else installs
    (it would act on every model) makes the engine refuse to step, with its fault code, rather
    than fly a changed model."""
    rough = dataclasses.replace(paper, gamma_x=0.5, gamma_psi=0.1)
    x, act = random_state(rng), random_act(rng)
    assert engine_for(rough, 1e-3).advance(x, act, 3)[1] == 0
    assert mujoco.get_mjcb_passive() is None and mujoco.get_mjcb_control() is None
    try:
        mujoco.set_mjcb_control(lambda m, d: None)
        out, code = engine_for(rough, 1e-3).advance(x, act, 3)
        assert code == mujoco_engine.FAULT_CALLBACK and out.tobytes() == x.tobytes()
        assert handler_advance(mujoco_engine.vehicle_params(rough)[None], x[None], act[None], 3,
                               1e-3)[1].tolist() == [mujoco_engine.FAULT_CALLBACK]
        assert "callback" in fault_text(code)
    finally:
        mujoco.set_mjcb_control(None)


def test_advance_batch(paper, rng):
    heavy = dataclasses.replace(paper, m=6.0, gamma_z=0.4)
    params = np.stack([mujoco_engine.vehicle_params(paper), mujoco_engine.vehicle_params(heavy)])
    assert params.shape == (2, len(mujoco_engine.PARAM_FIELDS))
    x = np.stack([random_state(rng), random_state(rng)])
    act = random_act(rng)[None, :]  # broadcast over the batch
    out, fault = advance_batch(params, x, act, 4, 1e-3)
    assert out.shape == (2, 13) and fault.shape == (2,) and fault.dtype == np.int32
    for k, v in enumerate((paper, heavy)):
        ref, code = engine_for(v, 1e-3).advance(x[k], act[0], 4)
        assert out[k].tobytes() == ref.tobytes() and fault[k] == code == 0
    x[1, 3:7] = np.nan
    out, fault = advance_batch(params, x, act, 4, 1e-3)
    assert fault[0] == 0 and fault[1] == mujoco_engine.FAULT_NONFINITE_STATE


def test_mujoco_plant_step_is_the_engine_through_jit_and_vmap(paper, rng):
    """The plant's step (the compiled XLA FFI handler) gives the Python engine's bits, single
    and batched, under ``jit`` and ``vmap``, with and without an external load, and an inactive
    run keeps its state (not stepped: a NaN state comes back as it went, with no fault)."""
    from birotor.plants.base import External
    from birotor.plants.mujoco_plant import MujocoPlant, MujocoState

    heavy = dataclasses.replace(paper, m=6.0, gamma_z=0.4)
    xs = np.stack([random_state(rng) for _ in range(3)])
    act = random_act(rng)
    acts = Actuators(*(jnp.full(3, a) for a in act))
    with jax.enable_x64(True):
        plants = MujocoPlant(stack_vehicles([paper, heavy, paper]))
        ps = MujocoState(jnp.asarray(xs), jnp.zeros(3), jnp.zeros(3, dtype=jnp.int32))
        step = lambda pl, p_, a_: pl.step(p_, a_, 0.0, 2e-3, 2)
        out = jax.jit(jax.vmap(step))(plants, ps, acts)
        one = jax.jit(step)(MujocoPlant(heavy), jax.tree_util.tree_map(lambda a: a[1], ps),
                            Actuators(*(jnp.asarray(a) for a in act)))
        bad = xs.copy()
        bad[1, 3:7] = np.nan
        active = jnp.asarray([True, False, True])
        part = jax.jit(jax.vmap(lambda pl, p_, a_, on: pl.step_active(p_, a_, 0.0, 2e-3, 2, on)))(
            plants, ps._replace(x=jnp.asarray(bad)), acts, active)
    params = np.stack([mujoco_engine.vehicle_params(v) for v in (paper, heavy, paper)])
    ref, code = advance_batch(params, xs, act, 2, 1e-3)
    assert np.asarray(out.x).tobytes() == ref.tobytes() and np.all(np.asarray(out.fault) == 0)
    assert np.asarray(one.x).tobytes() == ref[1].tobytes()
    got = np.asarray(part.x)
    assert got[[0, 2]].tobytes() == ref[[0, 2]].tobytes()
    assert np.isnan(got[1, 3:7]).all() and np.asarray(part.fault)[1] == 0
    ext = External(jnp.asarray(rng.normal(size=(3, 3))), jnp.asarray(rng.normal(size=(3, 3))))
    with jax.enable_x64(True):
        step_ext = lambda pl, p_, a_, e_: pl.step(p_, a_, 0.0, 2e-3, 2, e_)
        loaded = jax.jit(jax.vmap(step_ext))(plants, ps, acts, ext)
    ref, code = advance_batch(params, xs, act, 2, 1e-3,
                              np.concatenate([ext.force, ext.torque, np.zeros((3, 3))], -1))
    assert np.asarray(loaded.x).tobytes() == ref.tobytes() and not code.any()
    assert np.abs(np.asarray(loaded.x) - np.asarray(out.x)).max() > 1e-9  # the load acts


def test_mujoco_version():
    """The MuJoCo found is the one reported, within the supported range (birotor._compat)."""
    from birotor._compat import SUPPORTED

    assert mjcf.mujoco_version() == mujoco.__version__
    lo, hi = SUPPORTED["mujoco"]
    as_tuple = lambda v: tuple(int(p) for p in v.split(".")[:3] if p.isdigit())
    assert as_tuple(lo) <= as_tuple(mujoco.__version__) < as_tuple(hi)


# ------------------------------------------------------------------------------------------
# The compiled handler: the Python engine's bits, inactive runs, cancel, refusal
# ------------------------------------------------------------------------------------------


def handler_advance(params: np.ndarray, x: np.ndarray, act: np.ndarray, n: int, h: float,
                    ext: np.ndarray | None = None,
                    active: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The compiled handler called directly (``jax.ffi.ffi_call``), one row per run as the
    plant lays them out."""
    mujoco_engine.require_handler("test")
    k = x.shape[0]
    on = np.ones((k, 1)) if active is None else np.asarray(active, dtype=np.float64)[:, None]
    cols = [params, x, act, *([] if ext is None else [ext]), on]
    inp = np.concatenate([np.broadcast_to(c, (k, c.shape[-1])) for c in cols], axis=1)
    with jax.enable_x64(True):
        out = jax.ffi.ffi_call(mujoco_engine.TARGET, jax.ShapeDtypeStruct((k, 14), jnp.float64))(
            jnp.asarray(inp), substeps=np.int64(n), h=np.float64(h),
            nparams=np.int64(len(mujoco_engine.PARAM_FIELDS)), has_ext=ext is not None)
    out = np.asarray(out)
    return out[:, :13], out[:, 13].astype(np.int32)


def test_handler_gives_the_python_engines_bits_and_faults(paper, rng, tmp_path, monkeypatch):
    """The C handler and :class:`Engine` load and step the same model the same way: the same bits
    and fault codes, for several vehicles (friction and drag, no rotor inertia), with and
    without an external load and the air's velocity, and on every fault of
    :func:`test_divergence_gives_fault_codes`."""
    monkeypatch.chdir(tmp_path)
    vehicles = [paper, dataclasses.replace(paper, m=6.0, gamma_x=0.3, gamma_z=0.4, gamma_phi=0.2,
                                           gamma_psi=0.05, rotor_drag=0.02, body_drag_x=0.1,
                                           body_drag_y=0.05, body_drag_z=0.2),
                dataclasses.replace(paper, Jr=0.0)]
    params = np.stack([mujoco_engine.vehicle_params(v) for v in vehicles] * 3)
    x = np.stack([random_state(rng) for _ in range(9)])
    act = np.stack([random_act(rng) for _ in range(9)])
    ext = rng.normal(size=(9, 9))  # force, torque, the air's velocity
    for n in (1, 7):
        for e in (None, ext):
            got, code = handler_advance(params, x, act, n, 1e-3, e)
            ref, ref_code = advance_batch(params, x, act, n, 1e-3, e)
            assert got.tobytes() == ref.tobytes() and code.tolist() == ref_code.tolist() == [0] * 9
    x0 = np.array([0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0.0])
    hover = np.array([438.2, 438.2, 0.2444, 0.2444])
    bad = [(np.r_[x0[:10], 1e12, 0, 0], hover), (np.r_[x0[:10], 1e8, -1e8, 1e8], hover),
           (np.r_[x0[:3], np.nan, x0[4:]], hover), (x0, np.array([np.nan, 1, 0, 0])),
           (x0, np.array([1e6, 1e6, 0.0, 0.0])), (x0, np.array([1e5, 1e5, 0.3, -0.3])),
           (np.r_[x0[:3], 0, 0, 0, 0, x0[7:]], hover)]
    xs, acts = np.stack([b[0] for b in bad]), np.stack([b[1] for b in bad])
    p = mujoco_engine.vehicle_params(paper)[None]
    got, code = handler_advance(p, xs, acts, 2000, 1e-3)
    ref, ref_code = advance_batch(p, xs, acts, 2000, 1e-3)
    assert code.tolist() == ref_code.tolist() and np.all(code != 0)
    assert np.array_equal(got, ref, equal_nan=True)
    bad_load = np.r_[0, 0, np.inf, 0, 0, 0, 0, 0, 0][None]
    got, code = handler_advance(p, x0[None], hover[None], 3, 1e-3, bad_load)
    assert code.tolist() == [mujoco_engine.FAULT_NONFINITE_INPUT] and got[0].tobytes() == x0.tobytes()
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_handler_steps_only_active_runs_and_threads_give_the_same_bits(paper, rng):
    """An inactive row is copied, not stepped (the trace counts the stepped runs of each call);
    a batch is split over the handler's threads, each on its own copy of the model, and gives
    the bits of the one-run calls."""
    params = mujoco_engine.vehicle_params(paper)[None]
    x = np.stack([random_state(rng) for _ in range(40)])
    act = np.stack([random_act(rng) for _ in range(40)])
    active = np.arange(40) % 3 != 0
    with mujoco_engine.traced_calls() as calls:
        got, code = handler_advance(params, x, act, 4, 1e-3, active=active)
        one = [handler_advance(params, x[k:k + 1], act[k:k + 1], 4, 1e-3) for k in range(3)]
    assert calls == [int(active.sum())] + [1, 1, 1]
    assert got[~active].tobytes() == x[~active].tobytes() and not code.any()
    assert np.concatenate([o[0] for o in one])[1:].tobytes() == got[1:3].tobytes()


def test_handler_fails_the_call_on_a_cancel_request(paper, rng):
    """Ctrl-C (:func:`birotor.cancel.request`) fails the handler's next call (it reads the
    request at most every 50 ms) with the error :func:`birotor.cancel.run` turns back into
    ``KeyboardInterrupt``."""
    import time

    from birotor import cancel

    p = mujoco_engine.vehicle_params(paper)[None]
    x, act = random_state(rng)[None], random_act(rng)[None]
    handler_advance(p, x, act, 1, 1e-3)
    cancel.request()
    try:
        time.sleep(0.06)
        with pytest.raises(Exception, match="cancelled by Ctrl-C"):
            handler_advance(p, x, act, 1, 1e-3)
    finally:
        cancel._requested.clear()
    time.sleep(0.06)
    assert handler_advance(p, x, act, 1, 1e-3)[1].tolist() == [0]


def test_without_the_compiled_handler_the_mujoco_plant_refuses_in_one_line(paper, monkeypatch):
    """A machine that could not build the handler: the package imports, the other plants fly,
    and the mujoco plant refuses before anything is compiled, in one line that says what to do."""
    from birotor.plants import make_plant

    why = "its compiled step (_mujoco_ffi.so) is not built: run 'make setup'"
    monkeypatch.setattr(mujoco_engine, "_library", lambda: mujoco_engine._Library(None, why))
    assert mujoco_engine.handler_problem() == why
    with pytest.raises(ConfigError) as err:
        make_plant("mujoco", paper).check(1e-3, 1, "my.toml")
    msg = str(err.value)
    assert msg == f"my.toml: the mujoco plant cannot run: {why}" and "\n" not in msg
    make_plant("rigid", paper).check(1e-3, 1, "my.toml")


def test_build_command_uses_the_shipped_headers():
    """The handler is built against jaxlib's XLA FFI headers and the mujoco wheel's headers and
    library (nothing else to install but a C++ compiler)."""
    from birotor.plants import mujoco_build

    cmd = mujoco_build.command("c++", Path("/tmp/x.so"))
    headers = {cmd[i + 1] for i, c in enumerate(cmd) if c == "-isystem"}
    assert headers == {str(jax.ffi.include_dir()), str(Path(mujoco.__file__).parent / "include")}
    assert any(c.startswith("-l:libmujoco.so") for c in cmd)
    assert mujoco_engine.handler_problem() is None  # built here (make setup)
