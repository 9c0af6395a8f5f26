"""References: eq. (89)-(91), analytic derivatives against autodiff, waypoint splines."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from birotor.config import ConfigError
from birotor.references import (
    Circle,
    FigureEight,
    Hover,
    Paraboloid,
    load_waypoints,
    make_reference,
)

PATHS = [Circle(), Circle(height=3.0), Paraboloid(), Hover(1.0, 2.0, 3.0), FigureEight(),
         Paraboloid(radius=4.0, height=6.0, amplitude=2.0, period=20.0)]


def test_eq90_circle():
    r = Circle().sample(jnp.asarray(8.0))
    assert float(r.p[0]) == pytest.approx(10 * math.sin(1.0))
    assert float(r.p[1]) == pytest.approx(10 * math.cos(1.0))
    assert float(r.p[2]) == 10.0


def test_eq89_cosimulation_circle():
    r = make_reference("circle", {"height": 3.0}).sample(jnp.asarray(4.0))
    assert float(r.p[2]) == 3.0 and float(r.p[0]) == pytest.approx(10 * math.sin(0.5))


def test_eq91_paraboloid():
    t = 7.3
    r = Paraboloid().sample(jnp.asarray(t))
    assert float(r.p[0]) == pytest.approx(10 * math.sin(t / 8))
    assert float(r.p[1]) == pytest.approx(10 * math.cos(t / 8))
    assert float(r.p[2]) == pytest.approx(10 + 10 * math.sin(t / 4))


@pytest.mark.parametrize("ref", PATHS, ids=lambda r: type(r).__name__)
def test_analytic_derivatives_match_autodiff(ref):
    for name, lower in (("v", "p"), ("a", "v"), ("j", "a"), ("s", "j")):
        for t in (0.0, 1.7, 13.1, 40.0):
            d = jax.jacfwd(lambda tt, lo=lower: jnp.stack(getattr(ref.sample(tt), lo)))(jnp.asarray(t))
            np.testing.assert_allclose(np.asarray(d), np.stack(getattr(ref.sample(jnp.asarray(t)), name)),
                                       rtol=1e-12, atol=1e-12)


def _csv(tmp_path, text):
    p = tmp_path / "wp.csv"
    p.write_text(text)
    return p


def test_waypoints_pass_through_and_are_smooth(tmp_path):
    p = _csv(tmp_path, "t,x,y,z\n0,0,0,0\n2,1,0,1\n5,3,2,2\n8,3,4,1\n")
    wp = load_waypoints(p)
    for t, x, y, z in ((0, 0, 0, 0), (2, 1, 0, 1), (5, 3, 2, 2), (8, 3, 4, 1)):
        r = wp.sample(jnp.asarray(float(t)))
        assert [float(c) for c in r.p] == pytest.approx([x, y, z], abs=1e-12)
    # continuity of position, velocity and acceleration at every knot, the ends included
    for tk in (0.0, 2.0, 5.0, 8.0):
        lo, hi = wp.sample(jnp.asarray(tk - 1e-9)), wp.sample(jnp.asarray(tk + 1e-9))
        for f in ("p", "v", "a"):
            assert np.allclose(np.stack(getattr(lo, f)), np.stack(getattr(hi, f)), atol=1e-6)
    # clamped: at rest at both ends, and holding still outside the time range
    assert np.allclose(np.stack(wp.sample(jnp.asarray(0.0)).v), 0.0)
    assert np.allclose(np.stack(wp.sample(jnp.asarray(8.0)).v), 0.0, atol=1e-12)
    after = wp.sample(jnp.asarray(20.0))
    assert [float(c) for c in after.p] == pytest.approx([3, 4, 1])
    assert np.allclose(np.stack(after.v), 0.0)
    # each derivative is the derivative of the one below it inside a segment
    for name, lower in (("v", "p"), ("a", "v"), ("j", "a"), ("s", "j")):
        d = jax.jacfwd(lambda tt, lo=lower: jnp.stack(getattr(wp.sample(tt), lo)))(jnp.asarray(3.3))
        np.testing.assert_allclose(np.asarray(d), np.stack(getattr(wp.sample(jnp.asarray(3.3)), name)),
                                   rtol=1e-10, atol=1e-12)


def test_waypoints_non_utf8(tmp_path):
    p = tmp_path / "wp.csv"
    p.write_bytes(b"t,x,y,z\n0,0,0,0\n\xff\xfe,1,1,1\n")
    with pytest.raises(ConfigError, match="not a text"):
        load_waypoints(p)


@pytest.mark.parametrize(
    "text, match",
    [
        ("t,x,y\n0,0,0\n1,1,1\n", "must be the header"),
        ("t,x,y,z\n0,0,0,0\n", "at least 2 waypoints"),
        ("t,x,y,z\n0,0,0,0\n0,1,1,1\n", "times must increase"),
        ("t,x,y,z\n0,0,0,0\n1,a,1,1\n", "not a number"),
        ("t,x,y,z\n0,0,0,0\n1,nan,1,1\n", "non-finite"),
        ("t,x,y,z\n0,0,0,0\n1,1,1\n", "expected 4 values"),
    ],
)
def test_bad_waypoint_files(tmp_path, text, match):
    with pytest.raises(ConfigError, match=match):
        load_waypoints(_csv(tmp_path, text))


def test_unknown_trajectory_and_keys():
    with pytest.raises(ConfigError, match=r"unknown trajectory 'circel' \(did you mean 'circle'"):
        make_reference("circel")
    with pytest.raises(ConfigError, match=r"unknown key 'radious' \(did you mean 'radius'"):
        make_reference("circle", {"radious": 3.0})
    with pytest.raises(ConfigError, match="'period' must be in"):
        make_reference("paraboloid", {"period": 0.0})
