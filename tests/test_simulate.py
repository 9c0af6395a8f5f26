"""Closed loop: CBFL tracking of eq. (90)/(91), batch == loop, reproducibility, statuses."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import birotor
import birotor.trig
from birotor.metrics import POSITION
from birotor.plants import make_plant
from birotor.sim import SimConfig, Status, compiled_flight, simulate, simulate_batch, stack_vehicles

SHORT = SimConfig(duration=3.0)


@pytest.fixture(scope="module")
def cbfl(vehicle):
    return birotor.make_controller("cbfl", vehicle)


@pytest.mark.parametrize("traj", ["circle", "paraboloid"])
def test_cbfl_tracks_paper_paths_from_rest(cbfl, traj):
    """Eq. (90) and eq. (91) from rest at the origin: 50 s, final error well under 5 cm.  (Every
    step logged: on eq. (91) the very flight of test_table4.py, compiled once per session.)"""
    res = simulate(cbfl, birotor.make_reference(traj), SimConfig(duration=50.0))
    assert res.status_enum() is Status.OK
    assert float(res.end_time) == 50.0
    assert float(res.metrics["final_position_error"]) < 0.02
    # the initial error is the paper's (10 m in y and z): large at first, then it decays
    assert float(res.metrics["max_position_error"]) == pytest.approx(np.sqrt(200.0), rel=0.01)
    last10 = res.t >= 40.0
    err = np.linalg.norm(res.state[last10][:, POSITION] - res.ref[last10][:, :3], axis=1)
    assert err.max() < 0.05
    assert float(res.info["loop_residual"].max()) < 1e-6  # decision (a): loop solved exactly


def test_batch_equals_single_runs_to_round_off(cbfl, vehicle, rng):
    """A run inside a batch is the same run alone to 1e-12 relative (the contract of
    ``simulate_batch``: XLA's vector code of a batch and the scalar code of a single run
    contract products into FMAs differently), with the same status and reason."""
    ref = birotor.make_reference("paraboloid")
    x0 = np.zeros((3, 12))
    x0[:, POSITION] = rng.normal(scale=0.5, size=(3, 3))
    plants = [dataclasses.replace(vehicle, m=vehicle.m * s) for s in (1.0, 1.05, 0.97)]
    batch = simulate_batch(cbfl, ref, SHORT, plants=stack_vehicles(plants), x0=x0)
    for i in range(3):
        single = simulate(cbfl, ref, SHORT, plant=plants[i], x0=x0[i])
        close = lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
        close(batch.state[i], single.state)
        close(batch.inputs[i], single.inputs)
        close(batch.final_state[i], single.final_state)
        assert batch.status_of(i) is single.status_enum() and batch.reason(i) == single.reason()
        for k in single.metrics:
            close(batch.metrics[k][i], single.metrics[k])


def test_same_config_is_bit_identical(cbfl):
    ref = birotor.make_reference("paraboloid")  # the single run of the batch test above
    a = simulate(cbfl, ref, SHORT)
    compiled_flight.cache_clear()  # recompile from scratch
    b = simulate(cbfl, ref, SHORT)
    np.testing.assert_array_equal(a.state, b.state)
    np.testing.assert_array_equal(a.actuators, b.actuators)
    assert all(np.array_equal(a.metrics[k], b.metrics[k]) for k in a.metrics)


@pytest.mark.slow  # flights at three log rates (about 24 s)
def test_log_every_does_not_change_results(cbfl):
    ref = birotor.make_reference("paraboloid")
    a = simulate(cbfl, ref, SHORT)
    b = simulate(cbfl, ref, dataclasses.replace(SHORT, log_every=10))
    np.testing.assert_allclose(b.state, a.state[::10], rtol=1e-12, atol=1e-12)
    for k in ("int_u1_sq", "int_u2_sq", "int_e_sq"):
        assert float(b.metrics[k]) == pytest.approx(float(a.metrics[k]), rel=1e-12)


@pytest.mark.slow  # flights at three substep counts (about 18 s)
def test_substeps_converge(cbfl):
    ref = birotor.make_reference("paraboloid")
    a = simulate(cbfl, ref, SHORT)
    b = simulate(cbfl, ref, dataclasses.replace(SHORT, substeps=4))
    np.testing.assert_allclose(b.final_state, a.final_state, rtol=1e-6, atol=1e-8)


def test_leaving_the_envelope_stops_the_run_and_keeps_what_was_computed(cbfl):
    cfg = dataclasses.replace(SHORT, max_position=2.0)
    res = simulate(cbfl, birotor.make_reference("paraboloid"), cfg)
    assert res.status_enum() is Status.DIVERGED
    end = float(res.end_time)
    assert 0.0 < end < 3.0
    # rows up to and including the last state inside the envelope are kept
    assert res.valid.sum() == round(end / cfg.dt) + 1
    assert np.all(np.abs(res.state[res.valid][:, POSITION]) <= 2.0)
    assert np.all(np.isfinite(res.state)) and np.isfinite(res.metrics["int_e_sq"])
    assert np.abs(res.final_state[list(POSITION)]).max() <= 2.0


def test_singular_demand_is_reported(vehicle):
    """Decision (a): using the previous step's u1 instead of solving the loop fails quickly.

    It fails as a singular demand (u_z <= 0, eq. 55), not by leaving the envelope: the reason
    names the quantity, its value and the limit, and the run keeps every step before it."""
    ctrl = birotor.make_controller("cbfl", vehicle, {"loop": "previous"})
    res = simulate(ctrl, birotor.make_reference("paraboloid"), SHORT)
    assert res.status_enum() is Status.SINGULAR
    end = float(res.end_time)
    assert 1.0 < end < 3.0
    assert res.reason().startswith("u_z = -") and "<= 0" in res.reason()
    assert res.reason().endswith(f"at t = {end:.6g} s")
    assert res.valid.sum() == round(end / SHORT.dt)
    assert np.all(np.isfinite(res.state[res.valid]))


def test_integrals_cover_exactly_the_kept_steps(cbfl):
    """The Table 4 integrals run over [0, end_time]: a step whose result is not kept adds nothing."""
    x0 = np.zeros(12)
    x0[0], x0[1] = 1.999, 5.0  # leaves |x| <= 2 within the first step
    res = simulate(cbfl, birotor.make_reference("paraboloid"), dataclasses.replace(SHORT, max_position=2.0),
                   x0=x0)
    assert res.status_enum() is Status.DIVERGED and float(res.end_time) == 0.0
    assert all(float(res.metrics[k]) == 0.0 for k in ("int_u1_sq", "int_u2_sq", "int_e_sq"))


def test_envelope_reason_names_quantity_value_and_limit(cbfl):
    # the flight of the two tests above, from a roll rate that passes max_tilt (pi/2) in 3 steps
    cfg = dataclasses.replace(SHORT, max_position=2.0)
    x0 = np.zeros(12)
    x0[6], x0[7] = 1.4, 50.0  # phi, phi_dot
    res = simulate(cbfl, birotor.make_reference("paraboloid"), cfg, x0=x0)
    assert res.status_enum() is Status.DIVERGED
    assert "roll/pitch |phi| = " in res.reason() and "exceeds sim.max_tilt = 1.5708 rad" in res.reason()
    value = float(res.reason().split("|phi| = ")[1].split()[0])
    # the last state inside is kept
    assert value > cfg.max_tilt and abs(res.final_state[6]) <= cfg.max_tilt
    assert str(res.status_enum()) == "diverged" and f"{res.status_enum()}" == "diverged"


@pytest.mark.slow  # a failing batch compiled (about 18 s)
def test_batch_statuses_and_reasons(cbfl):
    cfg = dataclasses.replace(SHORT, max_position=25.0)
    x0 = np.zeros((2, 12))
    x0[1, 0], x0[1, 1] = 24.9, 5.0  # 0.1 m inside the limit, moving out at 5 m/s
    res = simulate_batch(cbfl, birotor.make_reference("paraboloid"), cfg, x0=x0)
    assert res.statuses() == [Status.OK, Status.DIVERGED]
    assert res.reason(0) == "completed" and "position |x| = 25.0" in res.reason(1)
    assert res.status_of(1) is Status.DIVERGED
    with pytest.raises(ValueError, match="statuses"):
        res.status_enum()


def test_saturation_is_counted_and_reported(cbfl, vehicle):
    plant = dataclasses.replace(vehicle, omega_max=700.0)
    res = simulate(cbfl, birotor.make_reference("paraboloid"), SHORT, plant=plant)
    assert int(res.saturated_steps) > 0
    assert res.status_enum() is not Status.OK
    assert res.actuators[res.valid][:, :2].max() <= 700.0


def test_initial_state_validation(cbfl):
    with pytest.raises(birotor.ConfigError, match="12 entries"):
        simulate(cbfl, birotor.make_reference("hover"), SHORT, x0=np.zeros(5))
    with pytest.raises(birotor.ConfigError, match="finite"):
        simulate(cbfl, birotor.make_reference("hover"), SHORT, x0=np.full(12, np.nan))


def test_sim_config_validation():
    for kw, match in (({"dt": 0.0}, r"'dt' must be in \[1e-07, 1\], got 0.0"),
                      ({"duration": 1.0005}, "whole number"),
                      ({"log_every": 7}, "must divide"),
                      ({"substeps": 0}, r"'substeps' must be in \[1, 10000\], got 0"),
                      ({"duration": 1e-4}, "at least one step"),
                      ({"duration": 1e7, "dt": 1e-7}, r"1e\+14 RK4 steps exceeds sim.max_work"),
                      ({"duration": 2e5}, r"exceeds sim.max_work = 1e\+08 .* set sim.max_work"),
                      ({"substeps": 300}, r"exceeds sim.max_unrolled = 256 .* set sim.max_unrolled"),
                      ({"unroll": 10**6}, r"'unroll' must be in \[1, 64\]")):
        with pytest.raises(birotor.ConfigError, match=match):
            birotor.config.build(SimConfig, kw, "sim")


def test_batch_argument_checks(cbfl, vehicle):
    ref = birotor.make_reference("hover")
    with pytest.raises(birotor.ConfigError, match="n=3 but x0 holds 2"):
        simulate_batch(cbfl, ref, SHORT, x0=np.zeros((2, 12)), n=3)
    with pytest.raises(birotor.ConfigError, match="plants must hold 2 vehicles"):
        simulate_batch(cbfl, ref, SHORT, x0=np.zeros((2, 12)),
                       plants=stack_vehicles([vehicle] * 3))
    with pytest.raises(birotor.ConfigError, match="differs from simulation dt"):
        simulate_batch(cbfl, ref, dataclasses.replace(SHORT, dt=2e-3), n=2)


@pytest.mark.slow
def test_monte_carlo_mass_and_inertia_uncertainty(cbfl, vehicle):
    """64 runs of eq. (91) with 5 % mass and inertia errors: CBFL keeps tracking in all.

    Ix and Iz share their error: the vehicle is nearly flat (Ix = 1.161 against Iy + Iz =
    1.167 kg m^2), so independent errors of the two would draw bodies that violate the triangle
    inequality, which the vehicle check refuses."""
    rng = np.random.default_rng(7)
    scale = rng.normal(1.0, 0.05, size=(64, 3))
    plants = [dataclasses.replace(vehicle, m=vehicle.m * a, Ix=vehicle.Ix * b, Iy=vehicle.Iy * c,
                                  Iz=vehicle.Iz * b) for a, b, c in scale]
    res = simulate_batch(cbfl, birotor.make_reference("paraboloid"),
                         SimConfig(duration=50.0, log_every=100), plants=stack_vehicles(plants), n=64)
    assert np.all(res.status == Status.OK)
    # without integral action a mass error dm leaves a height error of about g dm/(m kP)
    expected = vehicle.g * np.abs(scale[:, 0] - 1.0) / 2.0
    err = res.metrics["final_position_error"]
    assert np.all(err < 1.5 * expected + 0.05)
    assert np.corrcoef(err, expected)[0, 1] > 0.9


@pytest.mark.slow  # two more compiled flights of the filtered commands (about 30 s each)
@pytest.mark.parametrize("bandwidth, completes", [(5.0, True), (10.0, False)])
def test_command_filter_option(vehicle, bandwidth, completes):
    """Decision (b), measured: a 5 rad/s command filter tracks eq. (91); 10 rad/s does not."""
    ctrl = birotor.make_controller("cbfl", vehicle, {"cmd_derivatives": "filter",
                                                    "filter_bandwidth": bandwidth})
    res = simulate(ctrl, birotor.make_reference("paraboloid"),
                   SimConfig(duration=50.0, log_every=10, unroll=1))
    if completes:
        assert res.status_enum() is Status.OK
        assert float(res.metrics["final_position_error"]) < 0.02
        # docs/controllers.md: 189.0 with the filter against 190.2 with the derivatives
        # neglected (this code's own runs): the filtered derivatives lower the error integral,
        # by under 2 %.  Compared with the neglected run here, so that either change is caught.
        neglected = simulate(birotor.make_controller("cbfl", vehicle), birotor.make_reference(
            "paraboloid"), SimConfig(duration=50.0, log_every=10, unroll=1))
        f, n = float(res.metrics["int_e_sq"]), float(neglected.metrics["int_e_sq"])
        assert f < n and f == pytest.approx(n, rel=0.02)
    else:
        assert res.status_enum().failed and float(res.end_time) < 2.0


@pytest.mark.slow  # two allocations compiled (about 19 s)
def test_priority_allocation_flies_where_clipping_fails(cbfl, vehicle):
    """Tilts limited to 0.3 rad (the hover tilt is 0.244): clipping each tilt on its own breaks
    the roll/pitch balance and CBFL's algebraic loop has no solution at 1.581 s (the run ends
    there as ``loop_unsolved``; its last iterate asks for ``u_z < 0``); "priority" gives up yaw torque
    first and tracks eq. (91) to the end, and says how much yaw it could not allocate."""
    ref = birotor.make_reference("paraboloid")
    plant = dataclasses.replace(vehicle, tilt_max=0.3)
    clip = simulate(cbfl, ref, SimConfig(duration=3.0, allocation="clip"), plant=plant)
    assert clip.status_enum() is Status.LOOP_UNSOLVED and float(clip.end_time) == pytest.approx(1.581)
    pri = simulate(cbfl, ref, SimConfig(duration=3.0, allocation="priority"), plant=plant)
    assert pri.status_enum() is Status.SATURATED and float(pri.end_time) == 3.0
    assert "clipped in" in pri.reason()
    assert pri.clipped_steps[2] + pri.clipped_steps[3] > 0 and pri.clipped_steps[0] == 0
    assert np.abs(pri.actuators[pri.valid][:, 2:]).max() <= 0.3
    # what was given up is mostly yaw torque u3
    assert pri.unallocated_max[2] > 1.0 and pri.unallocated_rms[2] > 3 * pri.unallocated_rms[[0, 1, 3]].max()
    # finite limits never reached: "priority" runs its bisection and gives nothing up
    roomy = simulate(cbfl, ref, SimConfig(duration=3.0, allocation="priority"),
                     plant=dataclasses.replace(vehicle, tilt_max=1.5, omega_max=5000.0))
    assert roomy.status_enum() is Status.OK and np.all(roomy.clipped_steps == 0)
    assert np.all(roomy.unallocated_rms == 0.0) and np.all(roomy.unallocated_max == 0.0)
    free = simulate(cbfl, ref, SimConfig(duration=3.0, allocation="priority"))
    np.testing.assert_allclose(roomy.state, free.state, rtol=1e-9, atol=1e-9)


@pytest.mark.slow  # a limited batch and its single runs (about 19 s)
def test_batch_equals_loop_with_limits(cbfl, vehicle, rng):
    """With limits hit and the "priority" allocation, a batch equals a loop of single runs to
    round-off, not bit for bit: the vectorised and the scalar code of a step that clips differ
    in the last bit (also with "clip"), and the bisection on the yaw scale passes such a bit
    on as a step of 2**-24 in lam.  The statuses, reasons and clip counts are equal."""
    ref = birotor.make_reference("paraboloid")
    cfg = SimConfig(duration=3.0, allocation="priority")
    x0 = np.zeros((3, 12))
    x0[:, POSITION] = rng.normal(scale=0.3, size=(3, 3))
    plants = [dataclasses.replace(vehicle, m=vehicle.m * s, tilt_max=t, omega_max=w)
              for s, t, w in ((1.0, 0.3, np.inf), (1.02, 0.28, 700.0), (0.98, np.inf, 650.0))]
    batch = simulate_batch(cbfl, ref, cfg, plants=stack_vehicles(plants), x0=x0)
    assert batch.clipped_steps.sum() > 0
    for i in range(3):
        single = simulate(cbfl, ref, cfg, plant=plants[i], x0=x0[i])
        np.testing.assert_allclose(batch.state[i], single.state, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(batch.actuators[i], single.actuators, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(batch.unallocated_rms[i], single.unallocated_rms, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(batch.unallocated_max[i], single.unallocated_max, rtol=1e-6, atol=1e-9)
        np.testing.assert_array_equal(batch.clipped_steps[i], single.clipped_steps)
        assert batch.reason(i) == single.reason()


@pytest.mark.slow  # the fast-trig loop compiled once more (about 25 s)
def test_fast_trig_flies_the_same_run_to_round_off(cbfl):
    """[sim] trig = "fast" (birotor.fastmath in the loop): the same flight as XLA's trigonometry
    to round-off."""
    ref = birotor.make_reference("paraboloid")
    xla = simulate(cbfl, ref, SHORT)
    one = simulate(cbfl, ref, SimConfig(duration=3.0, trig="fast"))
    assert one.status_enum() is xla.status_enum() is Status.OK
    assert not np.array_equal(one.state, xla.state)  # another implementation did fly it
    np.testing.assert_allclose(one.state, xla.state, rtol=1e-9, atol=1e-9)
    with pytest.raises(ValueError, match="trig must be one of"):
        with birotor.trig.using("XLA"):
            pass
    for k in xla.metrics:
        assert float(one.metrics[k]) == pytest.approx(float(xla.metrics[k]), rel=1e-9)


@pytest.mark.slow  # two more compilations of the fast loop (about 15 s)
def test_fast_trig_batch_equals_single_runs_to_round_off(cbfl, rng):
    """With trig = "fast" a batch equals single runs to round-off (not bit for bit)."""
    ref = birotor.make_reference("paraboloid")
    x0 = np.zeros((3, 12))
    x0[:, POSITION] = rng.normal(scale=0.5, size=(3, 3))
    fast = SimConfig(duration=3.0, trig="fast")
    batch = simulate_batch(cbfl, ref, fast, x0=x0)
    for i in range(3):
        one = simulate(cbfl, ref, fast, x0=x0[i])
        np.testing.assert_allclose(batch.state[i], one.state, rtol=1e-9, atol=1e-9)


@pytest.mark.slow  # three compiled flights, one per series (about 60 s)
def test_runs_without_series_give_the_same_results(cbfl, rng):
    """``sim.series = "error"`` logs only the distance to the reference and ``"none"`` no rows;
    every other output is the same bit for bit: metrics (``max_position_error`` included, which
    the loop tracks at the logged steps), status, reason (a failed step is replayed instead of
    read from its row), final state."""
    ref = birotor.make_reference("paraboloid")
    cfg = dataclasses.replace(SHORT, max_position=25.0, log_every=10)
    x0 = np.zeros((4, 12))
    x0[:3, POSITION] = rng.normal(scale=0.5, size=(3, 3))
    x0[3, 0], x0[3, 1] = 24.9, 5.0  # leaves the envelope between two logged rows
    a = simulate_batch(cbfl, ref, cfg, x0=x0)
    # the distance per row, from the rows
    err = np.linalg.norm(a.state[..., list(POSITION)] - a.ref[..., :3], axis=-1)
    np.testing.assert_array_equal(a.position_error, err)
    # (the loop's own error vector: XLA may recompute the reference in each of its consumers)
    np.testing.assert_allclose(a.metrics["max_position_error"], np.where(a.valid, err, -np.inf).max(-1),
                               rtol=1e-14)
    for series in ("error", "none"):
        b = simulate_batch(cbfl, ref, dataclasses.replace(cfg, series=series), x0=x0)
        rows = 300 if series == "error" else 0
        assert b.state.shape == (4, 0, 12) and b.inputs.shape == (4, 0, 4) and b.t.shape == (4, rows)
        assert b.valid.shape == b.position_error.shape == (4, rows)
        if rows:  # the loop's own error vectors: XLA may contract the state's last add differently
            np.testing.assert_allclose(b.position_error, a.position_error, rtol=1e-14, atol=1e-14)
            np.testing.assert_array_equal(b.valid, a.valid)
        assert a.statuses() == b.statuses() and a.statuses()[3] is Status.DIVERGED
        assert list(a.reasons) == list(b.reasons) and "position |x|" in b.reason(3)
        for name in ("final_state", "end_time", "saturated_steps", "clipped_steps", "unallocated_max"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        for k in a.metrics:
            np.testing.assert_array_equal(a.metrics[k], b.metrics[k], err_msg=f"{series}: {k}")
    one = simulate(cbfl, ref, dataclasses.replace(cfg, series="none"), x0=x0[3])
    assert one.state.shape == (0, 12) and one.reason() == b.reason(3)
    assert float(one.metrics["max_position_error"]) == b.metrics["max_position_error"][3]


def test_series_setting_is_checked():
    with pytest.raises(birotor.ConfigError, match="series"):
        SimConfig(series="all")


def test_unsolved_loop_ends_the_run_at_its_step(cbfl, vehicle):
    """Decision (a) checked: CBFL on eq. (89) from the level start on the exact rigid body has no
    solution of its algebraic loop ``u1 = Phi(u1)`` from t = 1.558 s.  The run ends at that step
    as ``loop_unsolved`` (not 23 steps later as ``singular``), its reason names the residual and
    the tolerance, every valid row solved the loop to ``loop_tol``, and the logged ``u_z``, the
    commands and the thrust ``u2`` the plant received come from one iterate (eq. 55)."""
    ref = birotor.make_reference("circle", {"height": 3.0})
    res = simulate(cbfl, ref, SimConfig(duration=1.6, unroll=1), plant=make_plant("rigid", vehicle))
    assert res.status_enum() is Status.LOOP_UNSOLVED and res.status_enum().failed
    assert float(res.end_time) == pytest.approx(1.558, abs=1e-9)
    why = res.reason()
    assert "|Phi(u1) - u1| = " in why and "loop_tol = 1e-09 N" in why and "t = 1.558 s" in why
    v = res.valid
    assert float(res.info["loop_residual"][v].max()) <= cbfl.gains.loop_tol
    # the unsolved step's row is not valid (its demand was never realised), the one before is
    assert not v[1558] and v[1557]
    uz = res.inputs[v, 1] * np.cos(res.info["phi_cmd"][v]) * np.cos(res.info["theta_cmd"][v])
    np.testing.assert_allclose(uz, res.info["u_z"][v], rtol=1e-9, atol=1e-9)


def test_ended_runs_take_no_extra_newton_steps(vehicle, rng):
    """``step_active``: a run that has ended (``active`` false) takes only the controller's
    ``loop_iterations`` Newton steps, as a solve capped there does (under ``vmap`` the
    ``while_loop`` would otherwise run until a frozen run converged, which it may never do);
    a live run takes the whole checked solve, as ``step`` does."""
    import jax.numpy as jnp

    from birotor.conventions import State

    ctrl = birotor.make_controller("cbfl", vehicle, {"loop_iterations": 1})
    ref = birotor.make_reference("paraboloid")
    x = rng.normal(size=12) * np.array([1, 1, 1, 1, 1, 1, 0.2, 0.6, 0.2, 0.6, 0.3, 0.6])
    s = State(*(jnp.asarray(c) for c in x))
    t = jnp.asarray(3.0)
    r = ref.sample(t)
    cs = ctrl.init(s, r)._replace(u1=jnp.asarray(-40.0))  # a poor start: one Newton step is not enough
    full, capped = ctrl.step(t, s, r, cs), ctrl._step(t, s, r, cs, 1, n_max=1)
    assert float(full[2]["loop_residual"]) <= 1e-9 < float(capped[2]["loop_residual"])
    live = ctrl.step_active(t, s, r, cs, jnp.asarray(True))
    ended = ctrl.step_active(t, s, r, cs, jnp.asarray(False))
    for a, b in ((live, full), (ended, capped)):
        np.testing.assert_array_equal(np.asarray(a[0]), np.asarray(b[0]))
        assert float(a[2]["loop_residual"]) == float(b[2]["loop_residual"])


def test_a_batch_whose_runs_all_ended_stops_flying_with_the_same_results(cbfl, vehicle, monkeypatch):
    """Without logged rows a batch stops after the segment in which its last run ended: CBFL on
    eq. (91) from the level start leaves an envelope of 0.02 rad of tilt within the first second
    in every run, so of the 4 segments of 1000 steps only the first is flown, and the results equal
    those of the same compiled batch made to fly every segment.  (That the results do not depend on
    what is logged: test_runs_without_series_give_the_same_results.)"""
    from birotor.sim import api

    calls = []
    real, real_fly = api.cancel.check, api.fly
    monkeypatch.setattr(api.cancel, "check", lambda: calls.append(1) or real())
    ref = birotor.make_reference("paraboloid")
    x0 = np.zeros((64, 12))
    x0[:, 0] = np.linspace(0.0, 0.5, 64)  # 64 different runs
    cfg = SimConfig(duration=4.0, unroll=1, series="none", max_tilt=0.02)
    assert api.segment_steps(cfg, 64) == 1000
    out = {}
    for stops in (True, False):
        calls.clear()
        # fly() stops early on series = "none" only: told "error", it flies every segment
        monkeypatch.setattr(api, "fly", real_fly if stops else lambda fn, c, *a: real_fly(
            fn, dataclasses.replace(c, series="error"), *a))
        out[stops] = (simulate_batch(cbfl, ref, cfg, stack_vehicles([vehicle] * 64), x0), len(calls) - 1)
    (a, flown_a), (b, flown_b) = out[True], out[False]
    assert (flown_a, flown_b) == (1, 4)
    assert all(s is Status.DIVERGED for s in a.statuses()) and float(np.max(a.end_time)) < 1.0
    np.testing.assert_array_equal(a.end_time, b.end_time)
    np.testing.assert_array_equal(a.status, b.status)
    np.testing.assert_array_equal(a.final_state, b.final_state)
    for k in a.metrics:
        np.testing.assert_array_equal(a.metrics[k], b.metrics[k])
    assert [a.reason(i) for i in range(64)] == [b.reason(i) for i in range(64)]
