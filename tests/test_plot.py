"""``birotor plot`` and ``birotor.load_run``: a run folder read back into pandas equals the flight;
runs overlaid, a tuning's convergence; every refusal one line."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

import birotor
from birotor.cli import main
from birotor.recorder import BASE_COLUMNS


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two short run folders (CBFL and FL on the circle, 2 s at dt = 0.01), Parquet and CSV; CBFL's
    motors and servos lag (first order, 50 ms): CBFL's is the run of test_animate.py (its flight
    compiled once per session)."""
    from birotor.experiment import resolve, run, write_outputs

    root = tmp_path_factory.mktemp("plot")
    out = {}
    for name, fmt in (("cbfl", "parquet"), ("fl", "csv")):
        lagged = {"motor_tau": 0.05, "servo": "first", "servo_tau": 0.05}
        lags = {"actuators": lagged} if name == "cbfl" else {}
        spec = resolve({"controller": {"name": name}, "trajectory": {"kind": "circle"},
                        "sim": {"duration": 2.0, "dt": 0.01}, **lags})
        res, timing = run(spec)
        out[name] = (write_outputs(root / name, spec, res, timing, ["test"], fmt=fmt), res)
    return out


def test_load_run_returns_the_flight_as_a_dataframe(runs):
    for name, (d, res) in runs.items():
        r = birotor.load_run(d)
        assert list(r.timeseries.columns[: len(BASE_COLUMNS)]) == list(BASE_COLUMNS)
        assert all(str(t) == "float64" for t in r.timeseries.dtypes)
        ok = np.asarray(res.valid)  # the rows flown (FL stops early on the circle)
        np.testing.assert_array_equal(r.timeseries[list(BASE_COLUMNS[1:13])].to_numpy(), res.state[ok])
        np.testing.assert_array_equal(r.timeseries[["u1", "u2", "u3", "u4"]].to_numpy(), res.inputs[ok])
        assert r.status == str(res.status_enum()) and r.reason == res.reason()
        assert r.metrics["int_e_sq"] == float(res.metrics["int_e_sq"])
        assert r.config["controller"]["name"] == name and r.label == f"{name} on circle"


def test_actual_actuators_are_logged_behind_their_commands(runs):
    """The logged ``*_actual`` columns are the actuators' state at each row: with a first-order lag
    (tau = 50 ms, dt = 10 ms, no rate limit) each follows the held command in closed form,
    ``a[k+1] = c[k] + (a[k] - c[k]) exp(-dt / tau)``, starting at the first command; with ideal
    actuators they are the commands."""
    from birotor.conventions import ACTUAL_NAMES, ACTUATOR_NAMES

    lagged = birotor.load_run(runs["cbfl"][0]).timeseries
    c, a = lagged[list(ACTUATOR_NAMES)].to_numpy(), lagged[list(ACTUAL_NAMES)].to_numpy()
    np.testing.assert_array_equal(a[0], c[0])
    f = np.exp(-0.01 / 0.05)
    np.testing.assert_allclose(a[1:], c[:-1] + (a[:-1] - c[:-1]) * f, rtol=1e-12, atol=1e-9)
    assert np.abs(a - c)[1:, :2].max() > 1.0  # rad/s: the motors do lag
    ideal = birotor.load_run(runs["fl"][0]).timeseries
    np.testing.assert_array_equal(ideal[list(ACTUAL_NAMES)].to_numpy(),
                                  ideal[list(ACTUATOR_NAMES)].to_numpy())


def test_plot_overlays_runs(runs, tmp_path, capsys):
    dirs = [str(d) for d, _ in runs.values()]
    assert main(["plot", *dirs, "--out", str(tmp_path / "two.svg")]) == 0
    assert "runs: 2 folder(s)" in capsys.readouterr().out
    svg = (tmp_path / "two.svg").read_text()
    assert "cbfl on circle" in svg and "fl on circle" in svg  # the legend and the titles
    assert "faint: commanded; bold: actual" in svg  # CBFL's actuators lag
    assert main(["plot", dirs[0], "--quiet"]) == 0  # default: plot.png in the folder
    assert (runs["cbfl"][0] / "plot.png").stat().st_size > 20_000


def test_plot_draws_a_tuning(tmp_path):
    """A CMA-ES tuning's history (the columns birotor tune --method cmaes writes)."""
    from birotor.rundata import load_tuning

    d = tmp_path / "tune"
    d.mkdir()
    (d / "run.json").write_text(json.dumps({"config": {"controller": {"name": "bs"}}}))
    (d / "history.csv").write_text("generation,horizon,best_cost,median_cost,success,sigma,seconds\n"
                                   + "".join(f"{g},10.0,{5.0 / (g + 1)},{6.0 / (g + 1)},0.5,0.3,1.0\n"
                                             for g in range(6)))
    assert load_tuning(d).method == "cmaes"
    assert main(["plot", str(d), "--out", str(tmp_path / "t.png"), "--quiet"]) == 0
    assert (tmp_path / "t.png").stat().st_size > 10_000


def test_plot_refusals_are_one_line(runs, tmp_path, capsys):
    cbfl = str(runs["cbfl"][0])
    empty = tmp_path / "empty"
    empty.mkdir()
    bare = tmp_path / "bare"  # a run whose time series is gone
    shutil.copytree(runs["cbfl"][0], bare)
    (bare / "timeseries.parquet").unlink()
    for argv, match in (
        ([str(tmp_path / "nope")], "no such folder"),
        ([str(empty)], "not an output folder of birotor"),
        ([cbfl] * 11, "at most 10 run folders"),
        ([cbfl, "--out", str(tmp_path / "x.jpg")], "must end in .png, .svg, .pdf"),
        ([str(bare)], "has no time series to plot"),
        ([cbfl, str(runs["fl"][0]), cbfl + "/"], "is given twice"),
    ):
        assert main(["plot", *argv]) == 2, argv
        err = capsys.readouterr().err
        assert match in err and err.count("\n") == 1, err


def test_response_metrics_find_settling_overshoot_and_oscillation():
    """What "ok" hides, on errors whose answers are known: a damped response settles at the
    time it enters the band for good, with the overshoot of its first swing; a ±0.2 m sine of
    3.5 s period in the last part is flagged with its amplitude and period."""
    from birotor.metrics import response_metrics

    t = np.arange(0.0, 20.0, 0.001)
    e = np.zeros((t.size, 3))
    e[:, 0] = 2.0 * np.exp(-t) * np.cos(2.0 * t)
    m = response_metrics(t, e)
    band = m["settling_band_m"]
    assert band == pytest.approx(0.04)
    inside = np.abs(e[:, 0]) <= band
    first_for_good = t[np.flatnonzero(~inside)[-1] + 1]
    assert m["settling_time_s"] == pytest.approx(first_for_good)
    # the first swing past zero: the minimum of 2 exp(-t) cos(2t), at tan(2t) = -1/2
    t1 = (np.pi - np.arctan(0.5)) / 2.0
    assert m["overshoot_m"] == pytest.approx(-2.0 * np.exp(-t1) * np.cos(2.0 * t1), rel=1e-6)
    assert not m["oscillation"]["oscillating"]
    e[:, 1] = 0.2 * np.sin(2.0 * np.pi * t / 3.5)
    m = response_metrics(t, e)
    osc = m["oscillation"]
    assert osc["oscillating"] and osc["axis"] == "y"
    assert osc["amplitude_m"] == pytest.approx(0.2, rel=1e-3)
    assert osc["period_s"] == pytest.approx(3.5, rel=0.05)
    assert m["settling_time_s"] is None  # it never stays within the band


def test_metrics_json_says_what_ok_hides(runs):
    m = json.loads((runs["cbfl"][0] / "metrics.json").read_text())
    for k in ("settling_time_s", "settling_band_m", "overshoot_m", "oscillation", "saturated_fraction",
              "clipped_fraction"):
        assert k in m, k
    assert 0.0 <= m["saturated_fraction"] <= 1.0 and set(m["clipped_fraction"]) == {
        "omega1", "omega2", "tilt1", "tilt2"}


def test_figure_defects_are_found():
    """The checker finds each defect it names on a figure made to have it, and none on a clean
    one."""
    import matplotlib.pyplot as plt

    from birotor.figures import defects

    fig, ax = plt.subplots(figsize=(4, 3), layout="constrained")
    t = np.linspace(0, 1, 50)
    ax.plot(t, t, label="a")
    ax.plot(t, 1 - t, "--", label="b")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("x [m]")
    ax.legend()
    assert defects(fig) == []
    ax.plot(t, t, label="a again")  # the same points and style, over "a"
    ax.plot(t + 5.0, t, label="far")  # nothing within the view
    ax.set_xlim(0, 1)
    ax.set_ylabel("x (m)")
    ax.set_xticks(np.linspace(0, 1, 60))  # crowded tick labels
    fig.text(0.98, 0.5, "a note that runs off the right edge")
    found = "\n".join(defects(fig))
    for what in ("drawn wholly under", "'far' has nothing to see", "unit in parentheses", "overlap",
                 "cut at the edge"):
        assert what in found, (what, found)
    plt.close(fig)


@pytest.mark.slow  # the same figure drawn again (about 5 s): `birotor plot` checks it for defects
# (BIROTOR_CHECK_FIGURES) in test_plot_overlays_runs
def test_plot_figures_have_no_defects(runs):
    from birotor.figures import defects
    from birotor.report.plot import plot_runs

    fig = plot_runs([birotor.load_run(d) for d, _ in runs.values()])
    assert defects(fig) == []
