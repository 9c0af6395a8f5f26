"""Loop components (birotor.components): a disturbance written here, outside ``src/``, flies
without touching the loop; loads add as the built-in wind's do; streams are per name."""

from __future__ import annotations

import dataclasses
from typing import Any

import hypothesis.strategies as st
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings

import birotor
from birotor import noise
from birotor.components import Component
from birotor.config import ConfigError
from birotor.dynamics import rotation_matrix
from birotor.plants import External
from birotor.sensors import SensorModel
from birotor.sim import SimConfig, Status, simulate, simulate_batch
from birotor.wind import WindModel

#: The short hover of this module (one compiled flight per component set): 3 s of CBFL towards
#: the default hover (1 m) from rest, the flight without components is the one of
#: test_controllers.py, test_sensors.py and test_trim.py (compiled once per session).
HOVER = SimConfig(duration=3.0)


@dataclasses.dataclass(frozen=True)
class GroundEffect(Component):
    """More thrust near the ground: below ``height`` (m) the rotors' thrust grows by ``gain``
    times its value (a crude in-ground-effect model, for the test only)."""

    height: float = 0.5
    gain: float = 0.3

    def load(self, state: Any, plant: Any, s: Any, act: Any, t: Any, dt: float) -> External:
        v = plant.vehicle
        thrust = v.b * (act.omega1 ** 2 + act.omega2 ** 2)  # eq. (12), both rotors, untilted
        R = rotation_matrix(s.phi, s.theta, s.psi)  # eq. (1): body z in the world
        extra = jnp.where(s.z < self.height, self.gain * thrust, 0.0)
        force = jnp.stack([extra * R[0][2], extra * R[1][2], extra * R[2][2]], -1)
        return External(force, jnp.zeros(3))


@dataclasses.dataclass(frozen=True)
class ConstantPush(Component):
    """A constant world force (N): what ``WindModel(force=...)`` applies."""

    force: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def load(self, state, plant, s, act, t, dt):
        return External(jnp.asarray(self.force), jnp.zeros(3))


@dataclasses.dataclass(frozen=True)
class DriftingBias(Component):
    """A sensor bias on x that random-walks (its own state and stream)."""

    sigma: float = 0.01  # m per sqrt(step)
    stream = "drifting-bias"

    def init(self, plant, s0, dt, key):
        return jnp.zeros_like(s0.x)

    def observe(self, state, y, k, dt, words):
        return y._replace(x=y.x + state), state

    def advance(self, state, k, dt, words):
        (z,) = noise.normals(words, k, 1)
        return state + self.sigma * z


@pytest.fixture(scope="module")
def cbfl(vehicle):
    return birotor.make_controller("cbfl", vehicle)


@pytest.fixture(scope="module")
def hover():
    return birotor.make_reference("hover")


def test_a_ground_effect_written_outside_src_flies(cbfl, hover):
    """The test's own ground effect flies through ``simulate(components=...)``: below 0.5 m the
    vehicle is pushed up, so it climbs from rest towards a 1 m hover faster (higher within the
    3 s) than without it; above the height its load is zero."""
    free = simulate(cbfl, hover, HOVER)
    ge = simulate(cbfl, hover, HOVER, components=(GroundEffect(),))
    assert free.status_enum() is Status.OK and ge.status_enum() is Status.OK
    assert ge.state[:, 4].max() > free.state[:, 4].max() + 1e-3
    from birotor.conventions import Actuators, state_from_array
    from birotor.plants import PaperPlant

    high = state_from_array(jnp.zeros(12).at[4].set(3.0))
    act = Actuators(*(jnp.asarray(v) for v in (400.0, 400.0, 0.1, 0.1)))
    load = GroundEffect().load((), PaperPlant(cbfl.vehicle), high, act, 0.0, HOVER.dt)
    np.testing.assert_array_equal(np.asarray(load.force), 0.0)


@pytest.mark.slow  # two component flights (about 22 s)
def test_a_component_load_equals_the_built_in_load(cbfl, hover):
    """A component's load goes where the wind's goes: a constant push equals ``WindModel(force)``
    bit for bit; the loads of several components add (``total_load``)."""
    from birotor.conventions import Actuators, state_from_array
    from birotor.plants import PaperPlant
    from birotor.sim.loop import total_load

    push = simulate(cbfl, hover, HOVER, components=(ConstantPush((0.5, -0.2, 0.0)),))
    wind = simulate(cbfl, hover, HOVER, wind=WindModel(force=(0.5, -0.2, 0.0)))
    np.testing.assert_array_equal(push.state, wind.state)
    assert not np.allclose(push.state, simulate(cbfl, hover, HOVER).state)
    s, act = state_from_array(jnp.zeros(12)), Actuators(*(jnp.asarray(400.0),) * 2, *(jnp.asarray(0.0),) * 2)
    both = total_load((ConstantPush((0.5, 0.0, 0.0)), ConstantPush((0.0, -0.2, 1.0))), ((), ()),
                      PaperPlant(cbfl.vehicle), s, act, 0.0, HOVER.dt)
    np.testing.assert_array_equal(np.asarray(both.force), [0.5, -0.2, 1.0])


@pytest.mark.slow  # a component flight of its own (about 27 s)
def test_a_component_with_state_and_stream_is_reproducible(cbfl, hover):
    """A component's own state and random stream: the same seed gives the same run, another
    seed another; in a batch, each run draws from its own key; and the built-in sensor noise
    is not moved by another component's stream."""
    comp = (DriftingBias(),)
    a = simulate(cbfl, hover, HOVER, components=comp, seed=1)
    b = simulate(cbfl, hover, HOVER, components=comp, seed=1)
    c = simulate(cbfl, hover, HOVER, components=comp, seed=2)
    np.testing.assert_array_equal(a.state, b.state)
    assert not np.array_equal(a.state, c.state)
    keys = np.stack([birotor.sensors.key_data(1), birotor.sensors.key_data(2)])
    batch = simulate_batch(cbfl, hover, HOVER, n=2, components=comp, keys=keys)
    np.testing.assert_allclose(batch.state[0], a.state, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(batch.state[1], c.state, rtol=1e-12, atol=1e-12)
    # streams by name: the sensors keep their number, another name gets its own
    assert noise.stream_numbers("sensors") == (0, 3)
    assert not set(noise.stream_numbers("drifting-bias")) & {0, 1, 2, 3}


def test_components_are_checked(cbfl, hover):
    with pytest.raises(ConfigError, match="list or tuple"):
        simulate(cbfl, hover, HOVER, components=GroundEffect())
    with pytest.raises(ConfigError, match="Component"):
        simulate(cbfl, hover, HOVER, components=("ground",))
    with pytest.raises(ConfigError, match="same random stream"):
        simulate(cbfl, hover, HOVER, components=(DriftingBias(), DriftingBias(sigma=0.1)))

    @dataclasses.dataclass(frozen=True)
    class Unhashable(Component):
        table: Any = None

    with pytest.raises(ConfigError, match="hashable"):
        simulate(cbfl, hover, HOVER, components=(Unhashable(table={}),))


_NUM = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**6, 10**6),
                 st.just("1"), st.none())
_WIND_FIELDS = ("w20", "altitude", "airspeed_min", "gust_start", "gust_length", "load_start",
                "load_end")


@settings(max_examples=150, deadline=None, derandomize=True)
@given(st.dictionaries(st.sampled_from(_WIND_FIELDS + ("mean", "gust", "force", "torque")),
                       st.one_of(_NUM, st.lists(_NUM, min_size=0, max_size=4).map(tuple)), max_size=4))
def test_fuzz_wind_and_sensor_constructors(kw):
    """``WindModel(...)`` and ``SensorModel(...)`` built in Python are checked as their tables
    are: a valid model (which survives its ``to_dict``) or one ConfigError line, nothing else."""
    from birotor.wind import wind_from_mapping

    try:
        m = WindModel(**kw)
    except ConfigError as e:
        assert "\n" not in str(e) and str(e).startswith("WindModel: ")
    else:
        assert wind_from_mapping(m.to_dict(), "run.json [wind]") == m
    vals = [v for v in kw.values() if not isinstance(v, tuple)]
    for field in ("noise", "bias"):
        try:
            s = SensorModel(**{field: tuple(vals) + (0.0,) * (12 - len(vals))})
        except ConfigError as e:
            assert "\n" not in str(e) and str(e).startswith("SensorModel: ")
        else:
            assert all(np.isfinite(getattr(s, field)))


@settings(max_examples=150, deadline=None, derandomize=True)
@given(st.sampled_from(["m", "Ix", "q", ""]), st.sampled_from(["normal", "uniform", "lognormal", "x"]),
       _NUM, _NUM, st.one_of(_NUM, st.just(-np.inf)), st.one_of(_NUM, st.just(np.inf)))
def test_fuzz_distribution_constructor(name, dist, a, b, lo, hi):
    """A ``Distribution`` built in Python: a valid one (which draws within its bounds or NaN)
    or one ConfigError line."""
    from birotor.montecarlo.uncertainty import Distribution

    try:
        d = Distribution(name, dist, a, b, lo, hi)
    except ConfigError as e:
        assert "\n" not in str(e) and str(e).startswith("Distribution: ")
    else:
        x = d.draw(np.random.default_rng(0))
        assert np.isnan(x) or d.lo <= x <= d.hi
