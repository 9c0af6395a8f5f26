"""Table 4 of the paper: our CBFL integrals on eq. (91) against the printed values."""

from __future__ import annotations

import numpy as np
import pytest

import birotor
from birotor.report.table4 import PAPER_TABLE4, linear_error_integral

#: Stated tolerance on Table 4's CBFL entries (relative), for the entries that are reachable.
TOLERANCE = 0.15


@pytest.fixture(scope="module")
def cbfl_paraboloid(vehicle):
    ctrl = birotor.make_controller("cbfl", vehicle)
    return birotor.simulate(ctrl, birotor.make_reference("paraboloid"),
                            birotor.SimConfig(duration=50.0, log_every=10))


@pytest.mark.parametrize("metric", ["int_u1_sq", "int_u2_sq", "int_ey_sq", "int_ez_sq", "int_e_sq"])
def test_table4_cbfl_entries(cbfl_paraboloid, metric):
    assert cbfl_paraboloid.status_enum() is birotor.Status.OK
    ours = float(cbfl_paraboloid.metrics[metric])
    paper = PAPER_TABLE4[metric]["cbfl"]
    assert abs(ours - paper) / paper < TOLERANCE, (metric, ours, paper)


def test_table4_cbfl_ex_below_linear_bound(cbfl_paraboloid):
    """E12: the printed 0.0095 is 20x below what eq. (59) with kP = kD = 2 allows from rest."""
    bound = linear_error_integral(2.0, 2.0, 0.0, -10.0 / 8.0)
    assert bound == pytest.approx(0.1953125)
    ours = float(cbfl_paraboloid.metrics["int_ex_sq"])
    assert ours > 0.9 * bound > 10 * PAPER_TABLE4["int_ex_sq"]["cbfl"]


def test_table4_last_row_is_the_sum():
    """Guards our transcription of Table 4: its last row is the sum of the three error rows."""
    for c in ("bs", "fl", "cbfl"):
        s = sum(PAPER_TABLE4[k][c] for k in ("int_ex_sq", "int_ey_sq", "int_ez_sq"))
        assert s == pytest.approx(PAPER_TABLE4["int_e_sq"][c], rel=1e-3)


def test_eq59_linear_error_integral_matches_simulation():
    """The closed form of int e^2 for e'' + kd e' + kp e = 0 against a fine integration."""
    for kp, kd, e0, v0 in ((2.0, 2.0, 0.0, -1.25), (2.0, 3.0, -10.0, 0.0), (10.0, 6.0, 1.0, 2.0)):
        dt, e, v, J = 1e-4, e0, v0, 0.0
        for _ in range(int(60 / dt)):
            a = -kd * v - kp * e
            J += dt * e * e
            e, v = e + dt * v + 0.5 * dt * dt * a, v + dt * a
        assert J == pytest.approx(linear_error_integral(kp, kd, e0, v0), rel=2e-3)


def test_metrics_use_full_rate_not_log_rate(cbfl_paraboloid):
    # metrics accumulate at every control step: the logged rows alone give a coarser estimate
    ex = cbfl_paraboloid.state[:, 0] - cbfl_paraboloid.ref[:, 0]
    coarse = float(np.sum(ex * ex) * 0.01)
    assert coarse == pytest.approx(float(cbfl_paraboloid.metrics["int_ex_sq"]), rel=0.05)
