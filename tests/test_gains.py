"""Gains as data: a controller is a pytree whose gains are leaves (issue "Each controller at its
best"): new gains reuse the compiled flight, a batch over gain sets equals a loop of single runs,
and ``jax.grad`` goes through the whole flight."""

from __future__ import annotations

import dataclasses

import hypothesis.strategies as st
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import example, given, settings

import birotor
from birotor.config import ConfigError
from birotor.controllers import controller_batch_size, stack_controllers
from birotor.conventions import state_from_array
from birotor.plants import as_plant
from birotor.sensors import key_data
from birotor.sim import SimConfig, compiled_flight, float64, make_flight, simulate, simulate_batch

SHORT = SimConfig(duration=2.0, log_every=10)


@pytest.fixture(scope="module")
def ref():
    return birotor.make_reference("paraboloid")


def _x0() -> np.ndarray:
    x0 = np.zeros(12)
    x0[0], x0[2], x0[4] = 0.3, -0.2, 0.1  # x, y, z (eq. 36): away from the path
    return x0


def test_controller_is_a_pytree_of_its_gains(vehicle):
    c = birotor.make_controller("fl", vehicle)
    leaves, tree = jax.tree_util.tree_flatten(c)
    back = jax.tree_util.tree_unflatten(tree, leaves)
    assert back == c and back.gains == c.gains and back._integral == c._integral
    assert all(np.array_equal(p, q) for p, q in zip(back._derived[1], c._derived[1], strict=True))
    g = jax.tree_util.tree_leaves(c.gains)
    assert len(g) == 18  # kp, kd, ki, kp_att, kd_att, ki_att: three each
    # options and structure are static: another loop option or integral action is another tree
    other = birotor.make_controller("fl", vehicle, {"loop_iterations": 3})
    assert jax.tree_util.tree_structure(other) != tree
    integ = birotor.make_controller("fl", vehicle, {"ki": [0.5, 0.0, 0.0], "kd": [3.0, 2.0, 3.0]})
    assert jax.tree_util.tree_structure(integ) != tree
    assert jax.tree_util.tree_structure(c.replace_gains(kp=(3.0, 3.0, 3.0))) == tree


@pytest.mark.slow  # a batch of gain sets compiled (about 40 s); the default suite counts the single
# run's compilations: test_simulate_with_new_gains_compiles_nothing
def test_new_gains_reuse_the_compiled_flight(vehicle, ref):
    """A new gain set of the same structure is flown by the same compiled loop (counted): through
    the pure flight, and through a batch of gain sets; its results are its own.  A new structure
    compiles once more (the count can move)."""
    a = birotor.make_controller("cbfl", vehicle)
    b = a.replace_gains(kp=(3.0, 2.5, 2.0), c=(6.0, 6.0, 5.0, 6.0, 5.0, 7.0))
    flight = jax.jit(make_flight(ref, SHORT, limited=False))
    plant = as_plant(None, vehicle)
    with float64():
        x0, key = state_from_array(jnp.asarray(_x0())), jnp.asarray(key_data(0))
        ea = flight(a, plant, x0, key)["acc"][2]
        n = flight._cache_size()
        eb = flight(b, plant, x0, key)["acc"][2]
        assert flight._cache_size() == n and float(ea) != float(eb)
        c = birotor.make_controller("cbfl", vehicle, {"ki": [0.2, 0.0, 0.0], "kd": [3.0, 2.0, 3.0]})
        flight(c, plant, x0, key)
        assert flight._cache_size() == n + 1
    # a batch of gain sets: another batch of the same size and structure compiles nothing
    x0s = np.tile(_x0(), (2, 1))
    r1 = simulate_batch(stack_controllers([a, b]), ref, SHORT, x0=x0s)
    f = compiled_flight(ref, SHORT, (), False, True, True, SHORT.n_steps).segment
    traces, misses = f._cache_size(), compiled_flight.cache_info().misses
    assert traces >= 1  # the very function the batch flew
    r2 = simulate_batch(stack_controllers([b, b.replace_gains(kd=(2.5, 2.5, 3.0))]), ref, SHORT, x0=x0s)
    assert f._cache_size() == traces and compiled_flight.cache_info().misses == misses
    np.testing.assert_allclose(r1.state[1], r2.state[0], rtol=1e-12, atol=1e-12)  # gain set b
    assert float(r1.metrics["int_ex_sq"][1]) == pytest.approx(float(eb), rel=1e-12)


def test_simulate_with_new_gains_compiles_nothing(vehicle, ref):
    """``simulate`` flies gains as data: a second gain set of the same controller reuses the
    compiled single flight (0 new traces, 0 new cache entries), and gives its own results.
    (FL: the flight of the gradient-step test below, compiled once for the module.)"""
    a = birotor.make_controller("fl", vehicle)
    b = a.replace_gains(kp=(3.0, 2.5, 2.0))
    ra = simulate(a, ref, SHORT, x0=_x0())
    f = compiled_flight(ref, SHORT, (), False, False, length=SHORT.n_steps).segment
    traces, misses = f._cache_size(), compiled_flight.cache_info().misses
    rb = simulate(b, ref, SHORT, x0=_x0())
    assert (f._cache_size(), compiled_flight.cache_info().misses) == (traces, misses)
    assert float(ra.metrics["int_e_sq"]) != float(rb.metrics["int_e_sq"])
    np.testing.assert_array_equal(simulate(a, ref, SHORT, x0=_x0()).state, ra.state)


@pytest.mark.slow  # about 50 s; the batch contract: test_simulate.py (single runs, to round-off)
def test_batch_over_gain_sets_equals_a_loop_of_single_runs(vehicle, ref):
    """Run ``i`` of a batch of gain sets is the single run of gain set ``i`` (to round-off: XLA
    contracts products into FMAs differently in a batch's vector code and a single run's
    scalar code), whatever the other gain sets."""
    base = birotor.make_controller("fl", vehicle)
    sets = [base.replace_gains(kp=(2.5, 2.0, 2.2)), base.replace_gains(kd_att=(9.0, 6.5, 8.0))]
    stacked = stack_controllers(sets)
    assert controller_batch_size(stacked) == 2 and controller_batch_size(base) is None
    x0 = np.tile(_x0(), (2, 1))
    batch = simulate_batch(stacked, ref, SHORT, x0=x0)
    for i, c in enumerate(sets):
        one = simulate(c, ref, SHORT, x0=x0[i])
        np.testing.assert_allclose(batch.state[i], one.state, rtol=1e-12, atol=1e-12)
        assert batch.reason(i) == one.reason()
        for k in one.metrics:
            np.testing.assert_allclose(batch.metrics[k][i], one.metrics[k], rtol=1e-12, err_msg=k)
    assert not np.allclose(batch.state[0], batch.state[1])
    # the same gain set in another batch: the same run to round-off
    again = simulate_batch(stack_controllers([sets[1], sets[0]]), ref, SHORT, x0=x0)
    np.testing.assert_allclose(again.state[1], batch.state[0], rtol=1e-12, atol=1e-12)


def test_stacked_controllers_are_checked(vehicle, ref):
    a = birotor.make_controller("cbfl", vehicle)
    with pytest.raises(ConfigError, match="differs from controller 0"):
        stack_controllers([a, birotor.make_controller("cbfl", vehicle, {"loop_iterations": 3})])
    with pytest.raises(ConfigError, match="differs from controller 0"):
        stack_controllers([a, birotor.make_controller("fl", vehicle)])
    with pytest.raises(ConfigError, match="non-empty list"):
        stack_controllers([])
    with pytest.raises(ConfigError, match="non-empty list"):
        stack_controllers(a)
    s = stack_controllers([a, a])
    with pytest.raises(ConfigError, match="simulate_batch"):
        simulate(s, ref, SHORT)
    with pytest.raises(ConfigError, match="2 gain sets"):
        simulate_batch(s, ref, SHORT, n=3)
    with pytest.raises(ConfigError, match="kp"):  # replaced gains are checked as any gains
        a.replace_gains(kp=(-1.0, 2.0, 2.0))


def _grad_case(vehicle, ref, checkpoint):
    cfg = SimConfig(duration=0.5, log_every=500, unroll=1, series="none")
    ctrl = birotor.make_controller("cbfl", vehicle)
    plant = as_plant(None, vehicle)
    flight = make_flight(ref, cfg, limited=False, checkpoint=checkpoint)
    x0 = state_from_array(jnp.asarray(_x0()))
    key = jnp.asarray(key_data(0))

    def cost(c):
        acc = flight(c, plant, x0, key)["acc"]
        return acc[2] + acc[3] + acc[4]

    return ctrl, cost


@pytest.mark.slow  # the default suite checks the same gradient through tune's objective
def test_gradient_through_the_flight_matches_central_differences(vehicle, ref):
    """``jax.grad`` of the flight's ``int e^2`` (Table 4) with respect to CBFL's gains, every
    step checkpointed (as for long flights), agrees with central finite differences of the
    plain compiled flight to 1e-6 relative."""
    with float64():
        ctrl, cost = _grad_case(vehicle, ref, checkpoint=True)
        _, plain = _grad_case(vehicle, ref, checkpoint=False)
        value, grad = jax.jit(jax.value_and_grad(cost))(ctrl)
        f = jax.jit(plain)
        assert float(f(ctrl)) == float(value)
        for name, i in (("kp", 0), ("kd", 2), ("c", 1)):
            g = float(getattr(grad.gains, name)[i])
            v0 = getattr(ctrl.gains, name)
            h = 1e-5 * max(1.0, abs(v0[i]))
            up = ctrl.replace_gains(**{name: tuple(v + h * (j == i) for j, v in enumerate(v0))})
            dn = ctrl.replace_gains(**{name: tuple(v - h * (j == i) for j, v in enumerate(v0))})
            fd = (float(f(up)) - float(f(dn))) / (2 * h)
            assert np.isfinite(g) and g != 0.0, name
            assert abs(g - fd) <= 1e-6 * abs(fd), (name, g, fd)


@pytest.mark.slow  # one more compilation of a reverse pass (about 20 s)
def test_checkpointed_gradient_equals_the_plain_one(vehicle, ref):
    with float64():
        ctrl, cost = _grad_case(vehicle, ref, checkpoint=True)
        _, plain = _grad_case(vehicle, ref, checkpoint=False)
        v1, g1 = jax.jit(jax.value_and_grad(cost))(ctrl)
        v2, g2 = jax.jit(jax.value_and_grad(plain))(ctrl)
    assert float(v1) == float(v2)
    pairs = zip(jax.tree_util.tree_leaves(g1.gains), jax.tree_util.tree_leaves(g2.gains), strict=True)
    for a, b in pairs:
        np.testing.assert_allclose(float(a), float(b), rtol=1e-12, atol=1e-300)


_GAIN_VALUES = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**7, 10**7),
                         st.sampled_from([0.0, -0.0, 1e-300, 1e6, 1e6 + 1, "2", None, True]))


@settings(max_examples=150, deadline=None)
@example(name="fl", field="kp_att", values=[0.0, 0.0, 0.0])  # found by Hypothesis: the field named
@given(name=st.sampled_from(["cbfl", "bs", "fl"]), field=st.sampled_from(["kp", "kd", "ki", "c", "kp_att"]),
       values=st.lists(_GAIN_VALUES, min_size=0, max_size=13))
def test_fuzz_replace_gains_is_checked(vehicle, name, field, values):
    """Any replaced gains give a controller whose gains passed the checks, or one ConfigError
    line naming the field; never another exception, never a silent default."""
    c = birotor.make_controller(name, vehicle)
    try:
        new = c.replace_gains(**{field: tuple(values)})
    except ConfigError as exc:
        msg = str(exc)
        assert "\n" not in msg and field in msg, msg
        if field not in {f.name for f in dataclasses.fields(c.gains)}:
            assert "unknown gain" in msg
        return
    assert all(np.isfinite(v) and abs(v) <= 1e6 for v in jax.tree_util.tree_leaves(new.gains))
    assert jax.tree_util.tree_structure(new) == jax.tree_util.tree_structure(c) or field in ("ki",)


def test_a_controller_after_a_gradient_step_is_checked_and_flies(vehicle, ref):
    """Gains that became arrays (``tree_map`` over the controller, as a gradient step does) are
    rebuilt and checked by ``simulate``: the same run as the plain controller, and a step that
    breaks eq. (61) is one ConfigError line."""
    c = birotor.make_controller("fl", vehicle)
    as_arrays = jax.tree_util.tree_map(jnp.asarray, c)
    a = simulate(c, ref, SHORT, x0=_x0())
    b = simulate(as_arrays, ref, SHORT, x0=_x0())
    np.testing.assert_array_equal(a.state, b.state)
    bad = jax.tree_util.tree_map(lambda g: -g, as_arrays)
    with pytest.raises(ConfigError, match="eq. \\(61\\)"):
        simulate(bad, ref, SHORT)


def test_make_flight_refuses_what_it_cannot_fly(vehicle, ref):
    flight = make_flight(ref, SHORT, limited=False)
    ctrl = birotor.make_controller("cbfl", vehicle, dt=2e-3)
    with float64():
        x0, key = state_from_array(jnp.zeros(12)), jnp.asarray(key_data(0))
        with pytest.raises(ConfigError, match="controller dt"):
            flight(ctrl, as_plant(None, vehicle), x0, key)
        with pytest.raises(ConfigError, match="a plant"):
            flight(birotor.make_controller("cbfl", vehicle), vehicle, x0, key)
        with pytest.raises(ConfigError, match="State"):
            flight(birotor.make_controller("cbfl", vehicle), as_plant(None, vehicle), np.zeros(12), key)
    with pytest.raises(ConfigError, match="SimConfig"):
        make_flight(ref, {"dt": 1e-3})


@dataclasses.dataclass(frozen=True)
class _HoverGains:
    k: float = 2.0


class _Hover(birotor.AbstractController):
    """A user's controller (not registered, gains not data, an attribute of its own): hover
    thrust plus a PD on altitude, nothing else."""

    gains_class = _HoverGains

    def __init__(self, vehicle, gains, dt):
        super().__init__(vehicle, gains, dt)
        self.weight = vehicle.m * vehicle.g

    def init(self, state, ref):
        return ()

    def step(self, t, s, ref, cs):
        from birotor.controllers.cascade import hover_inputs

        u = hover_inputs(self.vehicle)
        uz = self.weight + self.gains.k * (ref.p[2] - s.z) - self.gains.k * s.z_dot
        scale = uz / self.weight
        z = jnp.zeros_like(s.x)
        info = {k: z for k in ("phi_cmd", "theta_cmd", "V_phi", "V_theta", "V_psi")}
        info.update(singular=z > 1.0, cmd_limited=z > 1.0)
        return birotor.Inputs(u.u1 * scale, u.u2 * scale, z, z), cs, info


def test_a_users_controller_with_static_gains_and_its_own_attributes_flies(vehicle):
    ctrl = _Hover(vehicle, _HoverGains(), 1e-3)
    back = jax.tree_util.tree_unflatten(*reversed(jax.tree_util.tree_flatten(ctrl)))
    assert back.weight == ctrl.weight and back.gains == ctrl.gains
    assert jax.tree_util.tree_leaves(ctrl) == []  # its gains are static: nothing is data
    res = simulate(ctrl, birotor.make_reference("hover"), SimConfig(duration=0.5))
    assert res.status_enum() is birotor.Status.OK
    with pytest.raises(ConfigError, match="not data"):
        stack_controllers([ctrl, ctrl])
