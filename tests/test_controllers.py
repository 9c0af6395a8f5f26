"""The paper's controllers (section 4): gain conditions, laws, Lyapunov decrease, tracking.

Eq. (61) and the positivity of the backstepping gains are enforced when a controller is built;
the shared laws are checked against eq. (48)-(55) and (84); the inner loop's Lyapunov functions
(eq. 78, 82 and ``z^T P z`` for FL) are checked to decrease on the exact model; and each
controller is flown on the paper's paths, eq. (90) and (91).
"""

from __future__ import annotations

import dataclasses
import math
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import birotor
from birotor.allocation import actuators_from_inputs, rotor_momentum_from_inputs
from birotor.cli import main
from birotor.config import field_bound, shorten
from birotor.controllers import AbstractController, BSGains, CBFLGains, FLGains
from birotor.controllers.base import logged_info_keys
from birotor.controllers.cascade import BSLaw, Cascade, CascadeController, LoopLaw, hover_inputs
from birotor.controllers.laws import attitude_commands, backstep, fl_acceleration
from birotor.conventions import State, StateIndex
from birotor.dynamics import rotation_matrix
from birotor.sim import SimConfig, Status, rk4_step, simulate

BOUNDED = {"max_tilt_cmd": 0.5, "min_thrust": 0.2}
POSITION = [StateIndex.X, StateIndex.Y, StateIndex.Z]
LONG = SimConfig(duration=50.0, log_every=10)


# --- eq. (61) and the sign of the backstepping gains ------------------------------------------


@pytest.mark.parametrize(
    ("name", "params", "axis"),
    [
        ("cbfl", {"kp": [2.0, -1.0, 2.0]}, "y"),  # s^2 + 2 s - 1: a root at +0.41
        ("fl", {"kd_att": [8.0, -6.0, 8.0]}, "theta"),  # s^2 - 6 s + 10: roots 3 +- 1j
        ("cbfl", {"kp": [1.0, 2.0, 2.0], "kd": [1.0, 2.0, 3.0], "ki": [5.0, 0.0, 0.0]}, "x"),
        ("fl", {"kp": [1.0, 2.0, 2.0], "kd": [1.0, 2.0, 3.0], "ki": [5.0, 0.0, 0.0]}, "x"),
    ],
)
def test_eq61_hurwitz_refused(vehicle, name, params, axis):
    """Gains whose eq. (61) polynomial has a root with Re >= 0 are refused, with the roots."""
    with pytest.raises(birotor.ConfigError) as exc:
        birotor.make_controller(name, vehicle, params)
    msg = str(exc.value)
    assert "not Hurwitz" in msg and "roots" in msg and "eq. (61)" in msg
    assert f"axis {axis}" in msg
    # the reported roots are those of eq. (61): at least one in the closed right half-plane
    txt = msg.split("roots ")[1].rstrip(")")
    roots = [complex(r.replace(" ", "")) for r in txt.split(", ")]
    assert any(r.real >= 0 for r in roots)
    assert "\n" not in msg


def test_eq61_hurwitz_refused_ki_routh(vehicle):
    """kD kP > kI is the Routh condition of eq. (61): just above it passes, just below fails."""
    ok = {"kp": [1.0, 2.0, 2.0], "kd": [1.0, 2.0, 3.0], "ki": [0.9, 0.0, 0.0]}
    birotor.make_controller("cbfl", vehicle, ok)
    bad = dict(ok, ki=[1.1, 0.0, 0.0])
    with pytest.raises(birotor.ConfigError, match="not Hurwitz"):
        birotor.make_controller("cbfl", vehicle, bad)


def test_eq61_hurwitz_refused_by_cli(tmp_path, capsys, monkeypatch):
    out = tmp_path / "run"
    code = main(["simulate", "--set", "controller.kp=[2,-1,2]", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("birotor: error:")
    assert "not Hurwitz" in err and "roots" in err and "Traceback" not in err
    assert not (out / "timeseries.parquet").exists()


@pytest.mark.parametrize(
    ("name", "c", "index"),
    [
        ("bs", [0.5, 2.0, 0.5, 2.0, 3.0, 0.0, 4.0, 4.0, 3.0, 3.0, 4.0, 4.0], 5),
        ("bs", [0.5, 2.0, 0.5, 2.0, 3.0, 3.0, 4.0, 4.0, 3.0, 3.0, -4.0, 4.0], 10),
        ("cbfl", [5.0, 6.0, -5.0, 6.0, 5.0, 6.0], 2),
    ],
)
def test_backstepping_gains_must_be_positive(vehicle, name, c, index):
    """The declared bound of ``c`` (``param(gt=0)``): one line naming the key and the entry."""
    with pytest.raises(birotor.ConfigError) as exc:
        birotor.make_controller(name, vehicle, {"c": c})
    msg = str(exc.value)
    assert "must be positive" in msg and f"'c[{index}]'" in msg and f"got {c[index]!r}" in msg
    assert "eq. (73), (82)" in msg and "\n" not in msg


# --- the declared ranges of the gains and options -------------------------------------------

GAIN_FIELDS = {
    "cbfl": ("kp", "kd", "ki", "c"),
    "bs": ("c",),
    "fl": ("kp", "kd", "ki", "kp_att", "kd_att", "ki_att"),
}


@pytest.mark.parametrize(("name", "key"), [(n, k) for n, ks in GAIN_FIELDS.items() for k in ks])
@pytest.mark.parametrize("huge", [1e300, 1e7])
def test_huge_gains_are_refused(vehicle, name, key, huge):
    """Every gain has a finite cap (1e300 would overflow gain x error products to inf)."""
    cls = birotor.CONTROLLERS[name].gains_class
    default = list(getattr(cls(), key))
    default[0] = huge
    with pytest.raises(birotor.ConfigError) as exc:
        birotor.make_controller(name, vehicle, {key: default})
    msg = str(exc.value)
    assert f"'{key}[0]'" in msg and shorten(huge) in msg and "1e+06" in msg and "\n" not in msg
    # the same check when the gains are constructed from Python (Validated)
    with pytest.raises(birotor.ConfigError, match=re.escape(f"'{key}[0]'")):
        cls(**{key: tuple(default)})


@pytest.mark.parametrize(
    ("params", "key"),
    [
        ({"loop": "newton"}, "loop"),
        ({"cmd_derivatives": "exact"}, "cmd_derivatives"),
        ({"loop_iterations": 0}, "loop_iterations"),
        ({"loop_iterations": 21}, "loop_iterations"),
        ({"filter_bandwidth": 0.0}, "filter_bandwidth"),
        ({"filter_bandwidth": 1e300}, "filter_bandwidth"),
        ({"max_tilt_cmd": 0.0}, "max_tilt_cmd"),
        ({"max_tilt_cmd": 2.0}, "max_tilt_cmd"),
        ({"min_thrust": 1.0}, "min_thrust"),
        ({"min_thrust": -0.1}, "min_thrust"),
        ({"ki": [0.0, -1.0, 0.0]}, "ki"),
    ],
)
def test_option_ranges_are_declared(vehicle, params, key):
    with pytest.raises(birotor.ConfigError) as exc:
        birotor.make_controller("cbfl", vehicle, params)
    msg = str(exc.value)
    value = params[key]
    shown = f"'{key}[1]'" if isinstance(value, list) else f"'{key}'"  # a list: the entry
    assert msg.startswith("controller: ") and shown in msg and "\n" not in msg
    assert f"got {shorten(value[1] if isinstance(value, list) else value)}" in msg
    # the same bound, from the field: what is refused here is what config.build refuses
    assert field_bound(CBFLGains, key) is not None


def test_gains_constructed_from_python_are_checked():
    """The gains classes derive from ``Validated``: direct construction runs the same checks."""
    with pytest.raises(birotor.ConfigError, match=re.escape("'c[5]' must be in")):
        CBFLGains(c=(5.0, 6.0, 5.0, 6.0, 5.0, -6.0))
    with pytest.raises(birotor.ConfigError, match="not Hurwitz"):
        FLGains(kd_att=(8.0, -6.0, 8.0))
    with pytest.raises(birotor.ConfigError, match="'loop'"):
        BSGains(loop="both")
    assert CBFLGains(max_tilt_cmd=math.inf).max_tilt_cmd == math.inf  # inf: limit off


def test_command_filter_must_be_stable_at_dt(vehicle):
    """A rule across gains and ``dt``: the discrete filter needs ``bandwidth * dt < 2(sqrt 2 - 1)``."""
    p = {"cmd_derivatives": "filter", "filter_bandwidth": 800.0}
    birotor.make_controller("cbfl", vehicle, p, dt=1e-3)  # 0.8 < 0.828
    with pytest.raises(birotor.ConfigError, match="command filter unstable"):
        birotor.make_controller("cbfl", vehicle, p, dt=1.1e-3)  # 0.88
    # the limit is where the filter's step matrix reaches spectral radius 1
    a = 2.0 * (math.sqrt(2.0) - 1.0)
    for wdt, stable in ((0.999 * a, True), (1.001 * a, False)):
        M = np.array([[1 - wdt**2, 1 - 2 * wdt], [-(wdt**2), 1 - 2 * wdt]])  # (x, dt x')
        assert bool(np.max(np.abs(np.linalg.eigvals(M))) < 1.0) is stable


@pytest.mark.parametrize("name", [5, [1], True, {}, None, 1.5])
def test_controller_name_must_be_a_string(vehicle, name):
    with pytest.raises(birotor.ConfigError) as exc:
        birotor.make_controller(name, vehicle, source="--controller")
    msg = str(exc.value)
    assert msg.startswith("--controller: ") and "must be a string" in msg
    assert "cbfl" in msg and "\n" not in msg


@pytest.mark.parametrize("dt", [0.0, -1e-3, math.nan, math.inf, "1e-3", True])
def test_controller_dt_must_be_positive_and_finite(vehicle, dt):
    with pytest.raises(birotor.ConfigError) as exc:
        birotor.make_controller("cbfl", vehicle, dt=dt, source="sim")
    msg = str(exc.value)
    assert msg.startswith("sim: 'dt'") and "\n" not in msg


def test_singular_reason(vehicle):
    """The cascade names ``u_z`` and its value; the base class has a generic one-line text."""
    ctrl = birotor.make_controller("bs", vehicle)
    assert "u_z" in ctrl.extra_info and "u_z" in logged_info_keys(ctrl)
    info = {"u_z": np.float64(-3.2137), "singular": np.bool_(True)}
    assert ctrl.singular_reason(info) == (
        "u_z = -3.21 N <= 0: the outer loop demands a downward thrust, which eq. (51)-(55) "
        "cannot realise (controller.min_thrust > 0 puts a floor under it)")
    generic = AbstractController.singular_reason(ctrl, info)
    for r in (generic, ctrl.singular_reason({"u_z": np.float64(1.0)})):
        assert r and "\n" not in r and "bs" in r


# --- the laws ---------------------------------------------------------------------------------


def _thrust_vector(phi, theta, psi, u2):
    R = rotation_matrix(phi, theta, psi)
    return np.stack([np.asarray(u2 * R[i][2]) for i in range(3)])


def test_eq52_sign_of_uy_term(rng):
    """Eq. (51)-(55) invert eq. (48)-(50) exactly with ``u_x sin psi - u_y cos psi``.

    The printed eq. (52)/(54) (``+ u_y cos psi``) flips the roll command whenever
    ``u_y cos psi`` is not zero (errata E7); it is not a question of ``psi != 0`` only.
    """
    n = 200
    ux = rng.uniform(-20.0, 20.0, n)
    uy = rng.uniform(-20.0, 20.0, n)
    uz = rng.uniform(10.0, 80.0, n)
    psi = rng.uniform(-np.pi, np.pi, n)
    ac = attitude_commands(jnp.asarray(ux), jnp.asarray(uy), jnp.asarray(uz), jnp.asarray(psi))
    assert not np.any(np.asarray(ac.singular)) and not np.any(np.asarray(ac.limited))
    f = _thrust_vector(ac.phi, ac.theta, psi, ac.u2)
    # exact up to rounding: a handful of trigonometric operations, measured relative error
    # 1e-14; rtol 1e-12 (absolute floor 1e-12 of the largest input, 80 N) leaves 100x margin
    np.testing.assert_allclose(f, np.stack([ux, uy, uz]), rtol=1e-12, atol=1e-12 * 80.0)

    # the printed formula
    theta_p = np.arctan((ux * np.cos(psi) + uy * np.sin(psi)) / uz)  # eq. (53)
    phi_p = np.arctan(np.cos(theta_p) * (ux * np.sin(psi) + uy * np.cos(psi)) / uz)  # eq. (54)
    u2_p = uz / (np.cos(phi_p) * np.cos(theta_p))  # eq. (55)
    # eq. (53) is printed correctly: arctan(n/u_z) and arctan2(n, u_z) agree to rounding for
    # u_z > 0 (measured 1e-16 rad)
    np.testing.assert_allclose(theta_p, np.asarray(ac.theta), rtol=1e-12, atol=1e-14)
    f_p = _thrust_vector(phi_p, theta_p, psi, u2_p)
    miss = np.linalg.norm(f_p - np.stack([ux, uy, uz]), axis=0)
    # the printed sign turns u_x sin psi - u_y cos psi into u_x sin psi + u_y cos psi, so the
    # thrust misses the demand by about 2 |u_y cos psi| (> 2 N where it exceeds 1 N, 170 of the
    # 200 samples); 0.1 N is far above the 1e-14 rounding of the corrected inversion
    big = np.abs(uy * np.cos(psi)) > 1.0
    assert big.sum() > 100
    assert np.all(miss[big] > 0.1)
    # at psi = 0 the printed roll command is the corrected one with the opposite sign
    ac0 = attitude_commands(jnp.asarray(ux), jnp.asarray(uy), jnp.asarray(uz), 0.0)
    th0 = np.arctan(ux / uz)
    # the same expression up to sign: rounding only (measured 3e-16 relative)
    np.testing.assert_allclose(np.asarray(ac0.phi), -np.arctan(np.cos(th0) * uy / uz), rtol=1e-12)


def test_eq84_backstepping_is_pd(rng):
    """Expanding eq. (84): backstepping ``(c1, c2)`` is PD with ``kP = 1 + c1 c2``, ``kD = c1 + c2``."""
    n = 500
    x, xd, r, rd, rdd = (rng.normal(scale=s, size=n) for s in (3.0, 2.0, 3.0, 2.0, 5.0))
    c1, c2 = rng.uniform(0.1, 10.0, n), rng.uniform(0.1, 10.0, n)
    bs = backstep(x, xd, r, rd, rdd, c1, c2)
    pd = fl_acceleration(r - x, rd - xd, 0.0, rdd, 1.0 + c1 * c2, c1 + c2, 0.0)
    # the two forms group the same terms differently: they differ by rounding of the largest
    # term, ``scale`` (measured 1e-15 of it; 1e-14 of the result, which can be smaller)
    scale = np.abs(rdd) + (1 + c1 * c2) * np.abs(r - x) + (c1 + c2) * np.abs(rd - xd)
    np.testing.assert_allclose(np.asarray(bs.acc), np.asarray(pd), rtol=1e-12,
                               atol=0.0, err_msg="eq. (84) expanded")
    assert np.all(np.abs(np.asarray(bs.acc) - np.asarray(pd)) <= 1e-13 * scale)
    # and the Lyapunov functions of eq. (69) and (78): the same formulas, rounding only
    e1, e2 = r - x, xd - rd - c1 * (r - x)
    np.testing.assert_allclose(np.asarray(bs.W), 0.5 * e1**2, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(bs.V), 0.5 * (e1**2 + e2**2), rtol=1e-12)


# --- eq. (78)-(82): the inner loop's Lyapunov functions on the exact model --------------------


def _inner_loop_run(ctrl, x0, cmd, n_steps, dt=1e-3):
    """Regulate the attitude to a constant ``cmd`` with the controller's own inner loop.

    :meth:`CascadeController.inner_loop` (built from the pieces :meth:`step` uses, see
    :func:`test_inner_loop_is_the_steps`) with ``u2 = m g``, zero command derivatives and the
    rotor momentum of the inputs being applied (a fixed point, so the drift ``F(X)`` is
    cancelled exactly).  Returns ``V`` and the ``V'`` the proof predicts, per axis and per step,
    and the largest fixed-point residual of ``sigma``.
    """
    v = ctrl.vehicle
    laws = ctrl.laws(1)
    zero3 = (0.0, 0.0, 0.0)

    def control(s, sigma):
        u2 = v.m * v.g + 0.0 * s.x
        return ctrl.inner_loop(s, u2, cmd, zero3, zero3, zero3, sigma)

    def vdot(s):
        """V' of eq. (82) (``bs``) or ``-|z|^2`` (``fl``) at ``s``."""
        res = []
        for i, (a, ad) in enumerate(((s.phi, s.phi_dot), (s.theta, s.theta_dot),
                                     (s.psi, s.psi_dot))):
            w = laws[i]
            e = cmd[i] - a
            if isinstance(w, BSLaw):
                e2 = ad - w.c1 * e
                res.append(-w.c1 * e * e - w.c2 * e2 * e2)
            else:
                res.append(-(e * e + ad * ad))
        return tuple(res)

    def step(carry, h):
        s, sigma = carry
        for _ in range(30):  # fixed point: sigma of the inputs that use sigma
            u, V = control(s, sigma)
            sigma_new = rotor_momentum_from_inputs(u, v)
            sigma, dsig = sigma_new, jnp.maximum(jnp.abs(sigma_new[0] - sigma[0]),
                                                 jnp.abs(sigma_new[1] - sigma[1]))
        u, V = control(s, sigma)
        s_new = rk4_step(s, actuators_from_inputs(u, v), v, h)
        return (s_new, sigma), (jnp.stack(V), jnp.stack(vdot(s)), dsig)

    s0 = State(*(jnp.asarray(c, dtype=float) for c in x0))
    sigma0 = rotor_momentum_from_inputs(hover_inputs(v), v)
    # the step as data: runs of the same length share one compilation, whatever their step
    run = jax.jit(lambda s, sg, h: jax.lax.scan(lambda c, _: step(c, h), (s, sg), None, length=n_steps)[1])
    V, Vd, dsig = run(s0, sigma0, jnp.asarray(dt, dtype=float))
    return np.asarray(V), np.asarray(Vd), float(np.max(dsig))


X0_ATT = (0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.3, 0.5, -0.2, -0.3, 0.4, 0.2)
CMD_ATT = (0.0, -0.1, 0.0)


def test_inner_loop_is_the_steps(vehicle, rng):
    """``inner_loop`` with the step's own commands, thrust and memory gives the step's inputs.

    So the Lyapunov test below, which drives ``inner_loop``, tests the inner loop of ``step``.
    """
    for name in ("cbfl", "fl"):
        ctrl = birotor.make_controller(name, vehicle)
        ref = birotor.make_reference("paraboloid")
        for _ in range(5):
            x = rng.normal(size=12) * np.array([1, 1, 1, 1, 1, 1, 0.2, 0.5, 0.2, 0.5, 0.3, 0.5])
            s = State(*(jnp.asarray(c) for c in x))
            t = jnp.asarray(rng.uniform(0.0, 50.0))
            r = ref.sample(t)
            cs = ctrl.init(s, r)
            u, _, info = ctrl.step(t, s, r, cs)
            zero = jnp.zeros(())
            u_in, V = ctrl.inner_loop(s, u.u2, (info["phi_cmd"], info["theta_cmd"], r.psi),
                                      (zero,) * 3, (zero,) * 3, cs.e_int_att, cs.sigma)
            # the same operations in the same order: equal to rounding (values ~100 N), except
            # u1: the step applies its Newton iterate, inner_loop Phi of it (eq. 85), which
            # differ by the loop's residual (at most loop_tol)
            res = float(info["loop_residual"])
            assert res <= ctrl.gains.loop_tol
            np.testing.assert_allclose(np.stack(u_in)[1:], np.stack(u)[1:], rtol=1e-13, atol=1e-12)
            assert abs(float(u_in.u1) - float(u.u1)) <= res + 1e-12
            np.testing.assert_allclose(np.stack(V), np.stack([info["V_phi"], info["V_theta"],
                                                              info["V_psi"]]), rtol=1e-12)


@pytest.mark.parametrize(
    ("name", "n_steps"),
    [
        # backstepping inner loop, CBFL's c = (5, 6, 5, 6, 5, 6) (10 s, slow)
        pytest.param("cbfl", 3500, marks=pytest.mark.slow),
        ("fl", 5000),  # FL inner loop, kP = (17, 10, 17), kD = (8, 6, 8): theta is slowest
    ],
    ids=["bs-eq82", "fl-zPz"],
)
def test_eq82_lyapunov_decreases_inner_loop(vehicle, name, n_steps):
    """``V_i`` of eq. (78) (or ``z^T P z``) decreases at every step and as eq. (82) predicts."""
    ctrl = birotor.make_controller(name, vehicle)
    dt = 1e-3
    V, Vd, dsig = _inner_loop_run(ctrl, X0_ATT, CMD_ATT, n_steps, dt)
    # the fixed point on sigma converges (contraction ~Jr = 4e-4 per iteration, 30 iterations):
    # the rotor momentum used in the drift is the applied one, so F(X) is cancelled exactly
    assert dsig < 1e-9
    for i, axis in enumerate(("phi", "theta", "psi")):
        Vi = V[:, i]
        assert Vi[0] > 1e-2  # a real initial error (X0_ATT is 0.2-0.4 rad off the command)
        # 1e-12: where V reaches rounding level of the angles (~1e-16 rad squared, times 1e4
        # margin), below it the one-step differences are noise, not the law
        below = np.flatnonzero(Vi < 1e-12)
        assert below.size, f"{axis}: V never fell below 1e-12 (min {Vi.min():.3g})"
        k_end = below[0]
        dV = np.diff(Vi[: k_end + 1])
        assert np.all(dV < 0), f"{axis}: V increased at step {np.flatnonzero(dV >= 0)[:5]}"
        # the discrete rate over one step against V' of eq. (82) at the step's start (the
        # inputs are held over the step, so the mismatch is O(dt): about 1 % at dt = 1 ms)
        for k in (10, 100):
            rate = (Vi[k + 1] - Vi[k]) / dt
            assert rate == pytest.approx(Vd[k, i], rel=0.02), axis
    # ... and it is the zero-order hold: ten times smaller at dt = 0.1 ms (0.1 %, bound 0.2 %)
    # (as many steps as above: the same compiled run; the first hundred are checked)
    V, Vd, _ = _inner_loop_run(ctrl, X0_ATT, CMD_ATT, n_steps, 1e-4)
    for k in (0, 100):
        rate = (V[k + 1] - V[k]) / 1e-4
        np.testing.assert_allclose(rate, Vd[k], rtol=2e-3)


# --- V_psi along closed-loop runs --------------------------------------------------------------


@pytest.fixture(scope="module")
def controllers(vehicle):
    return {
        (name, bounded): birotor.make_controller(name, vehicle, BOUNDED if bounded else None)
        for name in ("cbfl", "bs", "fl") for bounded in (False, True)
    }


# bs, fl: a flight of its own each (about 12 s); their yaw laws are checked step by step in the
# default suite: BS's backstepping law of eq. (82) is CBFL's inner loop ([cbfl] here), FL's
# V' = -|z|^2 in test_eq82_lyapunov_decreases_inner_loop[fl-zPz]
@pytest.mark.parametrize("name", ["cbfl", *(pytest.param(n, marks=pytest.mark.slow) for n in ("bs", "fl"))])
def test_lyapunov_psi_decreases_along_tracking_runs(controllers, name):
    """With a constant yaw reference eq. (82) (or ``V' = -|z|^2``) holds for ``psi``."""
    x0 = np.zeros(12)
    x0[4], x0[10] = 1.0, 0.3
    ref = birotor.make_reference("hover", {"x": 0.0, "y": 0.0, "z": 1.0})
    # (cbfl: the flight of test_components.py, test_sensors.py and test_trim.py, once per session)
    res = simulate(controllers[(name, False)], ref, SimConfig(duration=3.0, unroll=1), x0=x0)
    assert res.status_enum() is Status.OK
    V = res.info["V_psi"]
    # eq. (82) gives V' <= -2 min(c) V: at least e^-24 in 3 s for the slowest yaw pair (4, 4)
    # (FL kP = 17, kD = 8 alike); 1e-3 only asks that yaw has converged, the next line is the
    # sharp check
    assert V[0] > 1e-2 and V[-1] < 1e-3 * V[0]
    # no increase at all while V is large: the absolute 1e-12 only admits changes at the scale
    # V has once the yaw error is ~1e-6 rad, where the one-step lag of the rotor momentum in the
    # drift (decision d) and rounding are of that size
    assert np.all(np.diff(V) <= 1e-12), np.flatnonzero(np.diff(V) > 1e-12)[:5]


# --- eq. (90), (91): tracking the paper's paths from rest -------------------------------------


def _final_error(res):
    return float(res.metrics["final_position_error"])


@pytest.mark.slow  # 50 s, about 50 s for both paths; the paper's flights: test_table4, test_simulate
@pytest.mark.parametrize("traj", ["circle", "paraboloid"])
def test_each_controller_tracks_circle_and_paraboloid(controllers, traj):
    """Each controller on eq. (90)/(91) from rest at the origin (10 m from the start point).

    * CBFL with the paper's gains and no limits tracks: OK, 50 s, final error < 2 cm.
    * BS and FL without limits stop within a second as LOOP_UNSOLVED (their z loop heads for
      ``u_z <= 0`` while braking the climb, and the algebraic loop loses its solution); with the
      command limits ``max_tilt_cmd = 0.5``,
      ``min_thrust = 0.2`` they complete 50 s (SATURATED: the limits act) and track.
    """
    ref = birotor.make_reference(traj)
    res = simulate(controllers[("cbfl", False)], ref, LONG)
    assert res.status_enum() is Status.OK and float(res.end_time) == 50.0
    # measured 3.4 mm on both paths (the PD outer loop without integral action lags the
    # curved path a little); 2 cm leaves 6x margin and is 500x below the 10 m start offset
    assert _final_error(res) < 0.02
    for name in ("bs", "fl"):
        strict = simulate(controllers[(name, False)], ref, LONG)
        # the algebraic loop of decision (a) has no solution as u_z heads for zero
        assert strict.status_enum() is Status.LOOP_UNSOLVED, name
        assert strict.status_enum().failed
        # measured 0.313 / 0.33 s (bs) and 0.646 / 0.796 s (fl): braking the initial climb
        assert float(strict.end_time) < 1.0, name
        bounded = simulate(controllers[(name, True)], ref, LONG)
        assert bounded.status_enum() is Status.SATURATED, name
        assert float(bounded.end_time) == 50.0, name
        # measured 2.3-6.6 cm at the end and 6-13 cm over the last 10 s (BS's outer gains are
        # softer than CBFL's); the bounds leave 2-3x margin and are still 30x below 10 m
        assert _final_error(bounded) < 0.2, name
        last10 = bounded.t >= 40.0
        err = np.linalg.norm(bounded.state[last10][:, POSITION] - bounded.ref[last10][:, :3],
                             axis=1)
        assert err.max() < 0.3, name


@pytest.mark.slow  # about 30 s
def test_bounded_options_do_not_change_cbfl_tracking(controllers):
    """The limits only act during the initial transient: CBFL ends where it ends without them."""
    ref = birotor.make_reference("circle")
    a = simulate(controllers[("cbfl", False)], ref, LONG)
    b = simulate(controllers[("cbfl", True)], ref, LONG)
    assert b.status_enum() is Status.SATURATED
    # measured 1.2e-11 relative: the runs differ only while a limit acts at the start, and the
    # stable closed loop contracts that difference over the remaining ~49 s; 1e-8 leaves 1000x
    assert _final_error(b) == pytest.approx(_final_error(a), rel=1e-8)



@pytest.mark.slow  # filtered flights (about 21 s)
def test_command_filter_int_e_sq(vehicle, controllers):
    """Decision (b): CBFL with the 5 rad/s command filter on eq. (91), its ``int e^2`` checked.

    Provenance of 189.0 (``docs/controllers.md``, decision b): it is not a paper value.  It is
    ``int e^2 dt`` of this code's CBFL with ``cmd_derivatives="filter"``,
    ``filter_bandwidth=5`` on eq. (91), 50 s at dt = 1 ms (RK4, one substep) from rest at the
    origin, measured by this code (188.99).  So the test does not trust it alone; it checks
    what that number must agree with:

    * the in-loop integral (left rectangle rule at every step) equals the same sum recomputed
      here from the logged states and reference (``log_every=1``);
    * it lies between the value with a perfect inner loop, eq. (59): the linear error dynamics
      of the PD outer loop from the start offset give ``z0^T P z0`` per axis (179.88,
      :func:`birotor.report.table4.linear_error_integral`), and the value of the same flight
      without the filter (190.15), whose inner loop lags more (the claim of decision b).
    """
    from birotor.report.table4 import linear_error_integral

    ref = birotor.make_reference("paraboloid")
    ctrl = birotor.make_controller("cbfl", vehicle, {"cmd_derivatives": "filter",
                                                    "filter_bandwidth": 5.0})
    res = simulate(ctrl, ref, SimConfig(duration=50.0, unroll=1))
    assert res.status_enum() is Status.OK
    e = res.state[:, POSITION] - res.ref[:, :3]
    rows = res.t[1] * np.sum(np.where(res.valid[:, None], e * e, 0.0), axis=0)
    for i, k in enumerate(("int_ex_sq", "int_ey_sq", "int_ez_sq")):
        # the same 50,000 positive terms summed in another order: rounding only (measured
        # 6e-15 relative); 1e-12 leaves a wide margin, a missed or doubled step is 2e-5
        assert rows[i] == pytest.approx(float(res.metrics[k]), rel=1e-12), k
    J = float(res.metrics["int_e_sq"])
    # eq. (91) at t = 0: x_r = 0, x_r' = r w = 1.25; y_r = 10, y_r' = 0; z_r = 10,
    # z_r' = 2 w A = 2.5 (w = 1/8), against rest at the origin; kP = (2, 2, 2), kD = (2, 2, 3)
    linear = (linear_error_integral(2.0, 2.0, 0.0, -1.25) + linear_error_integral(2.0, 2.0, -10.0, 0.0)
              + linear_error_integral(2.0, 3.0, -10.0, -2.5))
    neglect = float(simulate(controllers[("cbfl", False)], ref, LONG).metrics["int_e_sq"])
    assert linear < J < neglect, (linear, J, neglect)
    # the regression pin (provenance above): 0.1 % is 0.19, a sixth of the filter's gain
    # over neglecting the derivatives (1.16), so a change that matters shows
    assert J == pytest.approx(189.0, rel=1e-3)


# --- a user's law is a new class, composed in a Cascade ------------------------------------------


@dataclasses.dataclass(frozen=True)
class _PolePlacement(LoopLaw):
    """A user's law: PD placed by natural frequency and damping, ``kP = wn^2``, ``kD = 2 zeta wn``,
    with the energy ``(wn^2 e^2 + e'^2) / 2`` as its ``V``."""

    wn: float
    zeta: float

    def acceleration(self, x, x_dot, r, r_dot, r_ddot, e_int, derived):
        e, ed = r - x, r_dot - x_dot
        return r_ddot + 2.0 * self.zeta * self.wn * ed + self.wn**2 * e, 0.5 * (self.wn**2 * e * e + ed * ed)


class _PolePlacedCBFL(CascadeController):
    """CBFL's inner loop under an outer loop of the user's law."""

    gains_class = CBFLGains

    def cascade(self) -> Cascade:
        wn, zeta = (1.2, 1.2, 1.5), (0.9, 0.9, 1.0)
        return Cascade(outer=tuple(_PolePlacement(wn[i], zeta[i]) for i in range(3)),
                       inner=BSLaw.axes(self.gains.c))


@pytest.mark.slow  # about 40 s
def test_a_users_law_composes_into_a_cascade_and_flies_as_the_equivalent_pd(vehicle):
    ctrl = _PolePlacedCBFL(vehicle, CBFLGains(), 1e-3)
    kp = tuple(w**2 for w in (1.2, 1.2, 1.5))
    kd = tuple(2 * z * w for w, z in zip((1.2, 1.2, 1.5), (0.9, 0.9, 1.0), strict=True))
    pd = birotor.make_controller("cbfl", vehicle, {"kp": list(kp), "kd": list(kd)})
    ref = birotor.make_reference("paraboloid")
    cfg = SimConfig(duration=3.0, log_every=10)
    a, b = simulate(ctrl, ref, cfg), simulate(pd, ref, cfg)
    assert a.status_enum() is birotor.Status.OK
    np.testing.assert_allclose(np.asarray(a.state), np.asarray(b.state), rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(np.asarray(a.info["V_phi"]), np.asarray(b.info["V_phi"]), rtol=1e-9,
                               atol=1e-12)
    assert not np.allclose(np.asarray(a.info["V_x"]), np.asarray(b.info["V_x"]))  # its own V


def test_cascade_refuses_what_is_not_six_laws(vehicle):
    class _Bad(_PolePlacedCBFL):
        def cascade(self):
            return Cascade(outer=BSLaw.axes(self.gains.c), inner=("fl", "fl", "fl"))

    with pytest.raises(TypeError, match="must return Cascade"):
        _Bad(vehicle, CBFLGains(), 1e-3)


# --- the exact variant (model = "exact") --------------------------------------------------------


def _euler_accelerations_rigid(s: State, act, v) -> np.ndarray:
    """``(phi'', theta'', psi'')`` of the exact rigid body at ``s`` with actuators ``act``: its
    Euler equation on the body rates, then the derivative of the Euler rates along the motion
    (through :func:`birotor.attitude.euler_rates`, the inverse of what the controller uses)."""
    from birotor.attitude import body_rates, euler_rates
    from birotor.dynamics import actuator_wrench, euler_equation

    w = actuator_wrench(act, v)
    eta_d = jnp.stack([s.phi_dot, s.theta_dot, s.psi_dot])
    om = body_rates(s.phi, s.theta, eta_d)
    om_d = jnp.stack(euler_equation(om[0], om[1], om[2], w.Mx, w.My, w.Mz, w.sigma_x, w.sigma_z, v))
    _, eta_dd = jax.jvp(euler_rates, (s.phi, s.theta, om), (s.phi_dot, s.theta_dot, om_d))
    return np.asarray(eta_dd)


def _euler_accelerations_paper(s: State, act, v) -> np.ndarray:
    from birotor.dynamics import state_derivative

    d = state_derivative(s, act, v)
    return np.array([d.phi_dot, d.theta_dot, d.psi_dot])


@jax.jit
def _settled_step(ctrl, s: State, t):
    """The controller's step at ``s`` once its rotor momentum (decision d) is the one its inputs
    apply (a fixed point, contraction ~J_r per iteration), and the accelerations its inner laws
    ask for: ``(inputs, info, (phi''*, theta''*, psi''*))``."""
    r = birotor.make_reference("paraboloid").sample(t)
    cs = ctrl.init(s, r)

    def settle(_, carry):  # the 31st step is the one returned: one copy of the step compiled
        cs, _, _ = carry
        u, _, info = ctrl.step(t, s, r, cs)
        return cs._replace(sigma=rotor_momentum_from_inputs(u, ctrl.vehicle)), u, info

    _, u0, info0 = jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype),
                                          jax.eval_shape(settle, 0, (cs, None, None)))
    _, u, info = jax.lax.fori_loop(0, 31, settle, (cs, u0, info0))
    zero = jnp.zeros_like(t)
    cmd = ((info["phi_cmd"], zero, zero), (info["theta_cmd"], zero, zero), (r.psi, r.psi_d, r.psi_dd))
    want = tuple(ctrl.attitude_law(i, s, *cmd[i], cs.e_int_att[i])[0] for i in range(3))
    return u, info, want


@pytest.mark.parametrize("name", ["cbfl", *(pytest.param(n, marks=pytest.mark.slow) for n in ("bs", "fl"))])
def test_exact_variant_error_dynamics_are_the_designed_ones_on_the_rigid_plant(vehicle, rng, name):
    """``model="exact"``: on the exact rigid body the Euler angles get, to round-off, the
    accelerations the inner laws ask for (eq. 67/84-88 or eq. 57 on attitude), so the designed
    error dynamics (eq. 77-82, eq. 59) hold there; the paper variant passes the same check on
    the paper plant, eq. (29), and fails it on the rigid body (the check discriminates)."""
    cases = (("exact", _euler_accelerations_rigid, True), ("paper", _euler_accelerations_paper, True),
             ("paper", _euler_accelerations_rigid, False))
    x = rng.normal(size=(4, 12)) * np.array([1, 1, 1, 1, 1, 1, 0.2, 0.6, 0.2, 0.6, 0.3, 0.6])
    ts = rng.uniform(0.0, 50.0, size=4)
    for model, eta_dd_of, designed in cases:
        ctrl = birotor.make_controller(name, vehicle, {"model": model})
        worst = 0.0
        for xi, ti in zip(x, ts, strict=True):
            s = State(*(jnp.asarray(c) for c in xi))
            u, info, want = _settled_step(ctrl, s, jnp.asarray(ti))
            assert not bool(info["loop_unsolved"]) and float(info["loop_residual"]) <= 1e-9
            got = eta_dd_of(s, actuators_from_inputs(u, vehicle), vehicle)
            want = np.array([float(w) for w in want])
            worst = max(worst, float(np.max(np.abs(got - want) / (1.0 + np.abs(want)))))
        if designed:
            # round-off of ~100 N inputs through the allocation and back (1e-9 residual of the
            # loop moves theta'' by a10 zc 1e-9, about 1e-8)
            assert worst < 1e-7, (model, worst)
        else:
            assert worst > 1e-3, (model, worst)


# --- the feasibility filter (feasible = true) ------------------------------------------------------

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from birotor.controllers.cascade import feasible_force  # noqa: E402

# no subnormal forces: XLA flushes them to zero on the CPU (a force of 1e-309 N means nothing)
_force = st.floats(-1e4, 1e4, allow_nan=False, allow_subnormal=False)


@settings(max_examples=300, deadline=None)
@given(fx=_force, fy=_force, fz=_force, fmin=st.floats(0.01, 0.9), fmax=st.floats(1.01, 10.0),
       tilt=st.floats(0.01, 1.5))
def test_feasible_force_keeps_thrust_and_tilt_inside_their_limits(fx, fy, fz, fmin, fmax, tilt):
    """Whatever the outer loop asks, the filtered force has a vertical component of at least
    ``min_thrust m g``, a tilt from the vertical of at most ``max_tilt`` and a magnitude of at
    most ``max_thrust m g`` (where the three can hold together), and a feasible force is kept."""
    if not fmax * math.cos(tilt) > fmin:
        return  # refused when the controller is built (test below)
    m, g = 5.549, 9.81
    (ax, ay, az), changed = feasible_force((jnp.asarray(fx), jnp.asarray(fy), jnp.asarray(fz)),
                                           m, g, fmin, fmax, tilt)
    ax, ay, az = float(ax), float(ay), float(az)
    tol = 1e-9 * max(1.0, abs(fx), abs(fy), abs(fz))
    assert az >= fmin * m * g - tol
    assert math.hypot(ax, ay) <= az * math.tan(tilt) + tol
    assert math.sqrt(ax * ax + ay * ay + az * az) <= fmax * m * g + tol
    feasible = (fz >= fmin * m * g and math.hypot(fx, fy) <= fz * math.tan(tilt)
                and math.sqrt(fx * fx + fy * fy + fz * fz) <= fmax * m * g)
    if feasible:
        assert not bool(changed) and (ax, ay, az) == (fx, fy, fz)
    else:
        assert bool(changed)


def test_feasibility_limits_that_cannot_hold_together_are_refused(vehicle):
    with pytest.raises(birotor.ConfigError, match="feasible_max_thrust"):
        birotor.make_controller("cbfl", vehicle, {"feasible": True, "feasible_max_thrust": 1.1,
                                                  "feasible_max_tilt": 1.5})


@pytest.mark.slow  # the feasibility filter's flights (about 12 s)
def test_feasibility_filter_flies_bs_where_the_paper_gains_stop(vehicle):
    """BS with Table 2's gains stops within 0.4 s on eq. (91) (its outer loop asks for u_z <= 0);
    with the filter the demand is kept feasible: it flies, the filter is active only while the
    demand was infeasible (the run says how long), and the compensated error ``e - xi`` is what
    decays as designed while the filter acts."""
    ref = birotor.make_reference("paraboloid")
    ctrl = birotor.make_controller("bs", vehicle, {"feasible": True})
    res = simulate(ctrl, ref, SimConfig(duration=8.0, unroll=1))
    assert res.status_enum() is Status.SATURATED and float(res.end_time) == 8.0
    active = res.info["filter_active"][res.valid]
    n_active = int(active.sum())
    assert int(res.saturated_steps) == n_active and f"clipped in {n_active} of 8000" in res.reason()
    assert 0 < n_active < 8000 and active[-1000:].sum() == 0  # active at the start only
    # the feasibility limits hold on every row: thrust floor and command rate
    g = ctrl.gains
    assert np.all(res.info["u_z"][res.valid] > 0.0)
    rate = np.abs(np.diff(res.info["theta_cmd"][res.valid])) / 1e-3
    assert rate.max() <= g.feasible_max_rate * (1 + 1e-9)
    # the compensating signal returns to zero once the filter stops acting
    xi = res.info["xi_norm"][res.valid]
    assert xi.max() > 0.1 and xi[-1] < 0.05 * xi.max()


def test_loop_max_iterations_below_loop_iterations_is_refused(vehicle):
    """Decision (a): the Newton steps taken every step cannot exceed the most allowed."""
    with pytest.raises(birotor.ConfigError, match="loop_max_iterations"):
        birotor.make_controller("cbfl", vehicle, {"loop_iterations": 5, "loop_max_iterations": 3})
    birotor.make_controller("cbfl", vehicle, {"loop_iterations": 5, "loop_max_iterations": 5})
