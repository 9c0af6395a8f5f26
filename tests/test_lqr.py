"""The LQR controller (controllers/lqr.py): K is python-control's on the rigid linearisation, the
linear closed loop is stable, and it flies the rigid plant (a perturbed hover, the circle of
eq. 89 from the trim start)."""

from __future__ import annotations

import control
import numpy as np
import pytest

from birotor.config import ConfigError
from birotor.controllers import INFO_KEYS, make_controller
from birotor.controllers.lqr import design
from birotor.experiment import resolve
from birotor.linearize import linearize
from birotor.plants import make_plant
from birotor.references import make_reference
from birotor.sim import SimConfig, Status, simulate
from birotor.trim import trim


@pytest.fixture(scope="module")
def lqr(vehicle):
    return make_controller("lqr", vehicle)


def test_gain_is_python_controls_lqr_on_the_rigid_linearisation(vehicle, lqr):
    """K from an independent augmentation of linearize(rigid) and control.lqr, to 1e-12."""
    lin = linearize(vehicle, "rigid")
    Aa = np.zeros((15, 15))
    Aa[:12, :12] = lin.A
    Aa[12, 0] = Aa[13, 2] = Aa[14, 4] = 1.0  # xi' = p - p_ref
    Ba = np.zeros((15, 4))
    Ba[:12] = lin.B
    Q, R = lqr.gains.weights()
    assert np.array_equal(np.diag(Q)[[0, 2, 4, 12]], [1.0, 1.0, 1.0, 1.0]) and R[0, 0] == 0.04
    K, _, _ = control.lqr(Aa, Ba, Q, R)
    np.testing.assert_allclose(lqr._K, K, rtol=1e-12, atol=1e-12 * np.max(np.abs(K)))
    np.testing.assert_allclose(lqr._u_trim, trim(vehicle, "rigid").inputs, rtol=1e-15)


def test_linear_closed_loop_is_stable(vehicle, lqr):
    d = design(vehicle, lqr.gains)
    eig = np.linalg.eigvals(d["A"] - d["B"] @ d["K"])
    assert np.max(eig.real) < -0.5  # slowest pole about -0.67 with the default weights


def test_feed_forward_keeps_the_pitch_torque_zero(vehicle, lqr):
    """The feed-forward increments for an acceleration give no pitch torque (zc du1 = xc du2)
    and, for a vertical acceleration, scale the trim thrust along its own direction."""
    ff = lqr._ff
    for c in range(3):
        assert abs(vehicle.zc * ff[2, c] - vehicle.xc * ff[3, c]) < 1e-12
    u1, u2 = lqr._u_trim[:2]
    np.testing.assert_allclose(ff[2, 2] / ff[3, 2], u1 / u2, rtol=1e-12)
    np.testing.assert_allclose(np.hypot(ff[2, 2], ff[3, 2]), vehicle.m, rtol=1e-12)  # m a_z


@pytest.mark.slow  # an LQR flight on the rigid plant (about 11 s)
def test_lqr_converges_from_a_perturbed_trim_on_the_rigid_plant(vehicle, lqr):
    t = trim(vehicle, "rigid")
    x0 = np.array(t.state)
    x0[0] += 0.2  # 0.2 m off in x
    x0[4] = 1.0
    res = simulate(lqr, make_reference("hover", {"z": 1.0}), SimConfig(duration=10.0, log_every=100),
                   make_plant("rigid", vehicle), x0)
    assert res.status_enum() == Status.OK
    assert res.position_error[0] == pytest.approx(0.2)
    assert res.metrics["final_position_error"] < 0.01
    assert set(INFO_KEYS) <= set(res.info) | {"singular", "cmd_limited"}


@pytest.mark.slow
def test_lqr_flies_the_circle_of_eq89_from_the_trim_start(vehicle, lqr):
    """Eq. (89) (the circle at 3 m) on the rigid plant for 50 s from the hover trim at the
    origin: the start is 10.4 m from the path, the error then settles below 1 cm.  Measured:
    int e^2 = 142.9 m^2 s, final error 1.8 mm (docs/trim-and-lqr.md).  Slow (20 s: a 50 s
    flight compiled and flown)."""
    spec = resolve({"controller": {"name": "lqr"}, "plant": {"name": "rigid"},
                    "trajectory": {"kind": "circle", "height": 3.0}, "initial": {"start": "trim"},
                    "sim": {"log_every": 100}})
    res = simulate(spec.controller, spec.trajectory, spec.sim, spec.the_plant, np.array(spec.x0))
    assert res.status_enum() == Status.OK
    assert res.metrics["final_position_error"] < 0.01
    assert res.metrics["int_e_sq"] == pytest.approx(142.9, rel=0.01)
    assert res.metrics["max_position_error"] < 10.5


@pytest.mark.parametrize("table, why", [
    ({"q_position": [0.0, 1.0, 1.0]}, "'q_position[0]' must be in (0, 1e+08]"),
    ({"r": [1.0, 1.0, 1.0]}, "'r' must have 4 entries"),
    ({"kp": [1.0, 1.0, 1.0]}, "unknown key 'kp'"),
])
def test_bad_weights_refused_in_one_line(table, why):
    with pytest.raises(ConfigError) as e:
        resolve({"controller": {"name": "lqr", **table}}, source="run.toml")
    assert why in str(e.value) and "\n" not in str(e.value), str(e.value)


def test_weights_change_the_design(vehicle, lqr):
    stiff = lqr.replace_gains(q_position=(100.0, 100.0, 100.0))
    assert stiff != lqr and np.max(np.abs(stiff._K)) > np.max(np.abs(lqr._K))
