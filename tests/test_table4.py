"""Table 4 of the paper: our CBFL integrals on eq. (91) against the printed values."""

from __future__ import annotations

import csv

import numpy as np
import pytest

import birotor
from birotor.conventions import StateIndex
from birotor.report.table4 import PAPER_TABLE4, linear_error_integral, table4_rows, write_table4

#: Tolerance on Table 4's CBFL entries (relative), for the entries that are reachable: the
#: README and docs/errata.md claim CBFL reproduces the u1², u2², e_y² and e_z² integrals "to within
#: 10 %", so that is what we test.  Measured (printed gains, 50 s at 1 kHz): u1² +1.1 %, u2²
#: +1.4 %, e_y² +8.3 %, e_z² -9.0 %, e² -0.2 % -- the model differs from the printed equations
#: (docs/errata.md), so the match is not closer than that.
TOLERANCE = 0.10
#: Full-rate metrics of runs that differ only in log_every: the same sums over the same control
#: steps, so equal to rounding (they are bitwise equal today); a log-rate estimate is not.
FULL_RATE_RTOL = 1e-9


def _cbfl_paraboloid(vehicle, log_every):
    ctrl = birotor.make_controller("cbfl", vehicle)
    return birotor.simulate(ctrl, birotor.make_reference("paraboloid"),
                            birotor.SimConfig(duration=50.0, log_every=log_every))


@pytest.fixture(scope="module")
def cbfl_paraboloid(vehicle):
    return _cbfl_paraboloid(vehicle, 1)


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


def _log_rate_integrals(res, log_every: int, dt: float = 1e-3) -> dict[str, float]:
    """The left-rectangle sums over the logged rows only (what a log-rate metric would be)."""
    h = dt * log_every
    ex = res.state[:, StateIndex.X] - res.ref[:, 0]
    return {"int_u1_sq": float(np.sum(res.inputs[:, 0] ** 2) * h),
            "int_ex_sq": float(np.sum(ex * ex) * h)}


@pytest.mark.slow  # two more flights (about 12 s)
def test_metrics_use_full_rate_not_log_rate(vehicle, cbfl_paraboloid):
    """Metrics accumulate at every control step, whatever ``log_every``."""
    sparse = _cbfl_paraboloid(vehicle, 50)
    assert sparse.status_enum() is cbfl_paraboloid.status_enum() is birotor.Status.OK
    assert sparse.t.shape[0] * 50 == cbfl_paraboloid.t.shape[0]
    for k in ("int_u1_sq", "int_u2_sq", "int_ex_sq", "int_ey_sq", "int_ez_sq", "int_e_sq"):
        assert float(sparse.metrics[k]) == pytest.approx(float(cbfl_paraboloid.metrics[k]),
                                                         rel=FULL_RATE_RTOL), k
    # with log_every=1 the logged rows are every step: their rectangle sum is the full-rate value
    dense = _log_rate_integrals(cbfl_paraboloid, 1)
    coarse = _log_rate_integrals(sparse, 50)
    for k in dense:
        full = float(cbfl_paraboloid.metrics[k])
        assert dense[k] == pytest.approx(full, rel=1e-9), k
        # ... and a log-rate metric would differ by far more than the tolerance above, so the
        # comparison of the two runs' metrics can fail (u1² by about 0.7 %, e_x² by 3e-6)
        assert abs(coarse[k] - full) > 100 * FULL_RATE_RTOL * abs(full), (k, coarse[k], full)


def test_table4_files_of_runs_that_stopped(tmp_path):
    """A stopped run: no relative difference (md and csv), and its cells name the interval flown."""
    metrics = {k: 2.0 * v["cbfl"] for k, v in PAPER_TABLE4.items()}
    runs = {"cbfl": {"metrics": metrics, "status": "ok", "end_time": 50.0},
            "bs": {"metrics": metrics, "status": "singular", "end_time": 0.334},
            "fl": {"metrics": metrics, "status": "saturated", "end_time": 50.0}}
    rows = table4_rows({"strict": runs, "bounded": {"bs": runs["fl"]}})
    paths = write_table4(rows, tmp_path, ("strict", "bounded"))
    assert sorted(p.name for p in paths) == ["table4.csv", "table4.md"]
    with (tmp_path / "table4.csv").open(newline="") as fh:
        table = list(csv.DictReader(fh))
    assert [r["metric"] for r in table] == list(PAPER_TABLE4)
    for r in table:
        assert r["bs_rel"] == "" and r["bs_strict_status"] == "singular"
        assert r["bs_strict_interval_s"] == "0-0.334" and r["bs_bounded_interval_s"] == "0-50"
        assert float(r["cbfl_rel"]) == pytest.approx(1.0) and r["fl_rel"] != ""  # saturated: done
        assert r["cbfl_strict_interval_s"] == "0-50" and r["cbfl_bounded_interval_s"] == ""
    md = (tmp_path / "table4.md").read_text()
    assert "∫₀⁵⁰" not in md and "over 0–0.33 s only: singular" in md
    tables = {}  # one table per controller, headed "### <controller>"
    for part in md.split("### ")[1:]:
        title, _, rest = part.partition("\n")
        tables[title] = [ln for ln in rest.splitlines() if ln.startswith("| ∫")]
    assert list(tables) == ["Backstepping", "Feedback linearization", "CBFL"]
    for title, body in tables.items():
        assert len(body) == 6, title
        for line in body:
            cells = [c.strip() for c in line.strip("|").split("|")]
            if title == "Backstepping":  # ours, ours (bounded), paper: stopped, so no diff column
                assert len(cells) == 4
            else:  # FL saturated but completed: its difference is given, as CBFL's
                assert len(cells) == 5 and cells[-1] != "—"
                assert cells[-1] == "+100.0 %" or title != "CBFL"
    assert "No difference to the paper for Backstepping" in md
