"""Rotor drag and body drag (the vehicle's ``rotor_drag`` and ``body_drag_*``): the rigid plant's
forces against their formulas and against MuJoCo's (actuators with an affine gain, the
inertia-box fluid model), MuJoCo flown in the air's frame, and the refusals (the paper's model,
a wind that cannot act, a box with a missing face)."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import birotor
from birotor.config import ConfigError
from birotor.conventions import Actuators, State
from birotor.experiment import resolve
from birotor.plants import External, make_plant, mujoco_engine
from birotor.plants.rigid import Body
from birotor.vehicle import AIR_DENSITY, vehicle_from_mapping, vehicle_to_dict
from birotor.wind import WindModel

#: Table 1 with the drag of docs/wind.md (the values of data/paper_table1_drag.toml).
DRAG = {"rotor_drag": 0.016, "body_drag_x": 0.1, "body_drag_y": 0.05, "body_drag_z": 0.2}


@pytest.fixture(scope="module")
def vd() -> birotor.Vehicle:
    return dataclasses.replace(birotor.paper_vehicle(), **DRAG)


def _moving_body(rng: np.random.Generator) -> tuple[Body, Actuators, np.ndarray]:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    body = Body(jnp.asarray(rng.normal(size=3)), jnp.asarray(rng.normal(size=3) * 3.0), jnp.asarray(q),
                jnp.asarray(rng.normal(size=3)))
    act = Actuators(*(jnp.asarray(a) for a in (430.0, 450.0, 0.2, -0.3)))
    return body, act, rng.normal(size=3) * 2.0


def test_rigid_drag_is_the_formula(vd):
    """Rotor i: -k T_i (v_h - (v_h . a_i) a_i) at its hub, v_h the hub's air-relative velocity in
    B; body: -c |u| u on the air-relative velocity in B, and the box's rotational drag."""
    from birotor.attitude import quat_to_matrix

    rng = np.random.default_rng(3)
    with jax.enable_x64(True):
        body, act, air = _moving_body(rng)
        f, m = make_plant("rigid", vd).drag(body, act, jnp.asarray(air))
        R = np.asarray(quat_to_matrix(body.quat))
    u = R.T @ (np.asarray(body.vel) - air)
    w = np.asarray(body.omega)
    fb, mb = np.zeros(3), np.zeros(3)
    for hub, om, tilt in (((vd.xc, vd.l, vd.zc), 430.0, 0.2), ((vd.xc, -vd.l, vd.zc), 450.0, -0.3)):
        a = np.array([math.sin(tilt), 0.0, math.cos(tilt)])
        vh = u + np.cross(w, hub)
        fi = -vd.rotor_drag * vd.b * om**2 * (vh - (vh @ a) * a)
        fb += fi
        mb += np.cross(hub, fi)
    c = np.array([vd.body_drag_x, vd.body_drag_y, vd.body_drag_z])
    fb -= c * np.abs(u) * u
    r = np.array([float(x) for x in vd.drag_box()])
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        assert 2 * AIR_DENSITY * r[j] * r[k] == pytest.approx(c[i], rel=1e-14)  # the box's faces
        mb[i] -= 0.5 * AIR_DENSITY * r[i] * (r[j] ** 4 + r[k] ** 4) * abs(w[i]) * w[i]
    np.testing.assert_allclose(np.asarray(f), R @ fb, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(np.asarray(m), mb, rtol=1e-13, atol=1e-15)


def test_mujoco_drag_forces_are_the_rigid_plants(vd):
    """MuJoCo's rotor-drag actuators and its inertia-box fluid force on the drag box give the
    rigid plant's drag force and moment (at a moving, turning state, in the air's frame)."""
    import mujoco

    rng = np.random.default_rng(5)
    with jax.enable_x64(True):
        body, act, air = _moving_body(rng)
        f, m = make_plant("rigid", vd).drag(body, act, jnp.asarray(air))
    nodrag = dataclasses.replace(vd, rotor_drag=0.0, body_drag_x=0.0, body_drag_y=0.0, body_drag_z=0.0)
    gen = []
    for v in (vd, nodrag):
        eng = mujoco_engine.engine_for(v, 1e-3)
        x = np.concatenate([np.asarray(body.pos), np.asarray(body.quat), np.asarray(body.vel) - air,
                            np.asarray(body.omega)])
        eng.accelerations(x, np.asarray(act))  # mj_forward at the air-relative velocity
        d = eng.data
        gen.append((d.qfrc_actuator[:6] + d.qfrc_passive[:6]).copy())
    extra = gen[0] - gen[1]  # what the drag adds to the free joint's generalized force
    # the free joint: world force on the linear dofs, body torque (about the CoM) on the angular
    np.testing.assert_allclose(extra[:3], np.asarray(f), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(extra[3:], np.asarray(m), rtol=1e-9, atol=1e-12)
    assert mujoco.mj_name2id(eng.model, mujoco.mjtObj.mjOBJ_BODY, "dragbox") < 0  # nodrag has none


@pytest.mark.parametrize("air", [(0.0, 0.0, 0.0), (3.0, -1.0, 0.5)])
def test_open_loop_mujoco_in_the_airs_frame_equals_rigid(vd, air):
    """200 control steps with held actuators, an external load and the air's velocity: MuJoCo
    (flown in the air's frame) and the rigid plant agree to round-off."""
    rng = np.random.default_rng(7)
    v = dataclasses.replace(vd, gamma_x=0.3, gamma_y=0.2, gamma_z=0.1, gamma_phi=0.01)
    x0 = State(*(jnp.asarray(float(a)) for a in rng.normal(size=12) * 0.3))
    act = Actuators(*(jnp.asarray(a) for a in (440.0, 436.0, 0.05, -0.02)))
    with jax.enable_x64(True):
        a = jnp.asarray(air)
        ext = External(jnp.asarray([0.2, 0.1, 0.0]) + jnp.asarray([0.3, 0.2, 0.1]) * a,
                       jnp.asarray([0.0, 0.01, 0.0]), a)
        out = {}
        for name in ("rigid", "mujoco"):
            p = make_plant(name, v)
            ps = p.init(x0)
            # the load an argument: both air cases fly the same compiled step of each plant
            step = jax.jit(lambda s, e, p=p: p.step(s, act, 0.0, 1e-3, 1, e))
            for _ in range(200):
                ps = step(ps, ext)
            out[name] = np.asarray(jnp.stack(p.observe(ps)))
    np.testing.assert_allclose(out["mujoco"], out["rigid"], rtol=0, atol=1e-11)
    assert np.abs(out["rigid"]).max() > 0.1


def test_a_drag_vehicle_is_refused_by_the_papers_model(vd):
    with pytest.raises(ConfigError, match=r"paper's model has no rotor or body drag.*rigid or mujoco") as e:
        resolve({"vehicle": vehicle_to_dict(vd)})
    assert "\n" not in str(e.value)
    spec = resolve({"vehicle": vehicle_to_dict(vd), "plant": {"name": "rigid"}})
    assert spec.the_plant.vehicle.rotor_drag == DRAG["rotor_drag"]


def test_a_wind_that_cannot_act_is_refused():
    """Table 1 has no friction and no drag: a wind would fly the still-air run."""
    with pytest.raises(ConfigError, match=r"\[wind\]: the wind \(mean wind \(3, 0, 0\) m/s\) cannot act on "
                                          r"this vehicle: it has no drag") as e:
        resolve({"wind": {"mean": [3.0, 0.0, 0.0]}})
    assert "\n" not in str(e.value)
    resolve({"wind": {"force": [1.0, 0.0, 0.0]}})  # an external load acts on any vehicle
    v = birotor.paper_vehicle()
    ctrl, ref = birotor.make_controller("cbfl", v), birotor.make_reference("hover")
    with pytest.raises(ConfigError, match="cannot act on this vehicle"):
        birotor.simulate(ctrl, ref, birotor.SimConfig(duration=0.01), wind=WindModel(w20=5.0))


def test_body_drag_needs_every_face():
    base = vehicle_to_dict(birotor.paper_vehicle())
    with pytest.raises(ConfigError, match=r"body drag is all zero or all positive.*body_drag_y=0.0") as e:
        vehicle_from_mapping({**base, "body_drag_x": 0.1}, "v.toml")
    assert "\n" not in str(e.value)


def test_shipped_drag_vehicle_is_table1_with_the_documented_drag():
    from pathlib import Path

    from birotor.vehicle import load_vehicle

    v = load_vehicle(Path(birotor.__file__).parent / "data" / "paper_table1_drag.toml")
    table1 = birotor.paper_vehicle()
    for key, value in DRAG.items():
        assert getattr(v, key) == value
    assert dataclasses.replace(v, **{k: 0.0 for k in DRAG}, name=table1.name) == table1


@settings(deadline=None)
@given(k=st.floats(0.0, 1.0), c=st.tuples(*(st.floats(1e-6, 1e4) for _ in range(3))))
def test_drag_box_has_the_faces_of_the_coefficients(k, c):
    v = dataclasses.replace(birotor.paper_vehicle(), rotor_drag=k, body_drag_x=c[0], body_drag_y=c[1],
                            body_drag_z=c[2])
    r = [float(x) for x in v.drag_box()]
    for i in range(3):
        assert 2 * AIR_DENSITY * r[(i + 1) % 3] * r[(i + 2) % 3] == pytest.approx(c[i], rel=1e-12)
