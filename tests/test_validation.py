"""birotor validate: the paper's model against the exact rigid body and MuJoCo (the paper's
ADAMS co-simulation, section 5.1-5.2, eq. 89), the MuJoCo plant in the closed loop, --plant."""

from __future__ import annotations

import dataclasses
import json
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import birotor
from birotor.cli import main
from birotor.config import ConfigError
from birotor.conventions import StateIndex
from birotor.plants import make_plant
from birotor.references import make_reference
from birotor.sim import SimConfig, Status, simulate
from birotor.validation import (
    agreement,
    cosim,
    cosim_spec,
    fly_open_loop,
    level_variant,
    manoeuvre,
    open_loop,
    threshold,
)


@pytest.fixture(scope="module")
def level_runs(vehicle):
    return {p: r for p, (_, r) in cosim(level_variant(vehicle), duration=10.0).items()}


@pytest.mark.slow  # co-simulation on three plants (about 60 s)
def test_eq89_cosim_cbfl_tracks_on_all_three_plants(level_runs):
    """CBFL with Table 3's gains tracks eq. (89) on the paper's model, the exact rigid body and
    MuJoCo, for the vehicle with a level hover (xc = 0): 10 m off at t = 0, within 5 cm at 10 s."""
    for p, r in level_runs.items():
        assert r.status_enum() == Status.OK, (p, r.reason())
        assert float(r.metrics["final_position_error"]) < 0.05, p


def test_cosim_figures_have_no_defects(level_runs):
    """Fig. 7-9 of the co-simulation (10 s on the three plants) pass the figure checker: no text
    cut at the edge, no overlapping tick labels, no legend entry without a visible line, no line
    hidden under an identical one, units in brackets."""
    import matplotlib.pyplot as plt

    from birotor import figures

    for f in (figures.fig_path3d, figures.fig_euler, figures.fig_errors):
        fig = f(level_runs, "CBFL on eq. (89), level-hover vehicle")
        assert figures.defects(fig) == [], f.__name__
        plt.close(fig)


def test_eq89_cosim_rigid_and_mujoco_agree_within_1e4_m_over_10_s(level_runs):
    """The issue's closed-loop figure, 1e-4 m over 10 s of CBFL, met by far: two independent
    implementations of the exact dynamics (our quaternion RK4 with Euler's equation; MuJoCo's
    multibody RK4 with spinning propellers) integrate the same equations in float64 with the
    same step, so they agree to round-off, which the closed loop amplifies (measured 1e-13 m over
    10 s, 1.4e-12 m over 50 s).  1e-9 m leaves room for other CPUs and still catches a float32
    leak (which gave 3e-5 m)."""
    rows = {r["pair"]: r for r in agreement(level_runs)}
    rm = rows["rigid vs mujoco"]
    assert rm["common_time_s"] > 9.9
    assert rm["position_max_m"] < 1e-9 and max(rm["phi_max_rad"], rm["theta_max_rad"],
                                                 rm["psi_max_rad"]) < 1e-9
    # the paper's model is close but measurably different (eq. 9)
    assert 1e-3 < rows["paper vs rigid"]["position_max_m"] < 0.5


@pytest.mark.slow  # about 26 s; the co-simulation runs in test_eq89_cosim_cbfl_tracks_on_all_three_plants
def test_eq89_cosim_table1_vehicle_fails_on_the_exact_plants(vehicle):
    """Table 1's vehicle hovers pitched by 14 deg (xc/zc): from the level start, with the exact
    rigid body, the algebraic loop of CBFL (decision a) has no solution from t = 1.558 s, at the
    same step on both exact plants (the finding of docs/validation.md): the run ends there as
    ``loop_unsolved``, its reason naming the residual and the tolerance, and every step before
    it solved the loop to ``loop_tol``; on the paper's own model it flies."""
    runs = {p: r for p, (_, r) in cosim(vehicle, duration=2.0).items()}
    assert runs["paper"].status_enum() == Status.OK
    for p in ("rigid", "mujoco"):
        r = runs[p]
        assert r.status_enum() == Status.LOOP_UNSOLVED, r.reason()
        assert "loop_tol = 1e-09 N" in r.reason() and "|Phi(u1) - u1|" in r.reason()
        assert float(r.end_time) == pytest.approx(1.558, abs=1e-9)
        assert float(r.info["loop_residual"][r.valid].max()) <= 1e-9
    assert float(runs["rigid"].end_time) == float(runs["mujoco"].end_time)


def test_cosim_trim_start_is_the_hover_trim_of_the_vehicle_flown(vehicle):
    """``start = "trim"``: the co-simulation starts at rest at the origin in the hover trim of
    the vehicle it flies, on its plant (pitched by -atan(xc/zc) = -14.0 deg for Table 1's; level
    for the xc = 0 variant, whose trim start is its level start)."""
    from birotor.trim import trim

    for veh in (vehicle, dataclasses.replace(vehicle, xc=0.5 * vehicle.xc)):
        for p in ("paper", "rigid", "mujoco"):
            spec = cosim_spec(veh, p, duration=0.01, start="trim")
            assert spec.start == "trim" and spec.vehicle == veh
            assert np.array_equal(np.asarray(spec.x0), np.asarray(trim(spec.the_plant).state)), p
            assert spec.x0[StateIndex.THETA] == pytest.approx(-math.atan2(veh.xc, veh.zc), abs=1e-12)
            assert np.all(np.asarray(cosim_spec(veh, p, duration=0.01).x0) == 0.0)
    assert np.all(np.asarray(cosim_spec(level_variant(vehicle), "rigid", 0.01, start="trim").x0) == 0.0)


@pytest.mark.slow  # about 60 s: 50 s of eq. (89) on the rigid body and on MuJoCo
def test_eq89_cosim_table1_vehicle_flies_from_the_trim_start_on_the_exact_plants(vehicle):
    """From the hover trim (at rest at the origin, pitched by -14.0 deg) CBFL with Table 3's
    gains completes the 50 s of eq. (89) on both exact plants, which agree to round-off, every
    step's algebraic loop solved to loop_tol: the level start's failure is the start's."""
    runs = {p: r for p, (_, r) in cosim(vehicle, plants=("rigid", "mujoco"), start="trim").items()}
    for p, r in runs.items():
        assert r.status_enum() == Status.OK, (p, r.reason())
        assert float(r.metrics["final_position_error"]) < 0.01, p
        assert float(r.info["loop_residual"][r.valid].max()) <= 1e-9, p
    rm = agreement(runs)[0]
    assert rm["pair"] == "rigid vs mujoco" and rm["position_max_m"] < 1e-9


def test_open_loop_rigid_and_mujoco_agree_within_1e6_m_over_1_s(vehicle):
    """The same inputs from hover for 1 s: the issue asks for 1e-6 m; the two engines agree to
    round-off (measured 1e-15 m up to amplitude 0.02, 5e-14 m at 0.04), since they integrate the
    same equations with the same RK4 step.  1e-11 m and rad leave room for other CPUs and still
    catch a float32 leak (which gave 4e-7 m)."""
    acts = np.stack([manoeuvre(vehicle, a) for a in (1e-3, 1e-2, 4e-2)])
    a = fly_open_loop("rigid", vehicle, acts)
    b = fly_open_loop("mujoco", vehicle, acts)
    d = np.abs(a - b)
    assert d[..., [0, 2, 4]].max() < 1e-11 and d[..., [6, 8, 10]].max() < 1e-11


@pytest.mark.slow  # open-loop flights (about 7 s)
def test_open_loop_paper_model_error_grows_with_the_rates(vehicle):
    """Near hover the paper's model agrees with the exact plants; its error grows with the
    manoeuvre (eq. 9 takes Euler rates for body rates) and passes 1 cm and 1 degree."""
    ol = open_loop(vehicle, amplitudes=(1e-4, 1e-3, 1e-2, 1e-1), plants=("paper", "rigid"))
    e = ol["pairs"]["paper vs rigid"]["position_m"]
    assert np.all(np.diff(e) > 0) and e[0] < 1e-3 and e[-1] > 0.1
    assert np.all(np.diff(ol["max_euler_rate_rad_s"]) > 0)
    lim = ol["paper_model_limit"]
    assert 1e-3 < lim["position"] < 1e-2 and 1e-3 < lim["angle"] < 1e-1


def test_threshold_interpolates_the_first_crossing():
    a = np.array([1e-3, 1e-2, 1e-1])
    assert threshold(a, np.array([1e-4, 1e-2, 1.0]), 1e-3) == pytest.approx(10 ** -2.5)
    assert threshold(a, np.array([1e-4, 1e-3, 1e-2]), 1.0) is None
    assert threshold(a, np.array([2.0, 3.0, 4.0]), 1.0) == 1e-3


@pytest.mark.slow  # a MuJoCo flight of its own (about 13 s)
def test_mujoco_run_that_goes_unstable_reports_a_status(vehicle):
    """A rate MuJoCo cannot integrate ends the run with status fault and MuJoCo's warning as its
    reason, keeping what was computed; never a crash."""
    c = birotor.make_controller("cbfl", vehicle, dt=1e-3)
    x0 = np.zeros(12)
    x0[11] = 5e8  # psi_dot
    cfg = SimConfig(duration=0.05, max_rate=1e9, max_speed=1e9)
    res = simulate(c, make_reference("hover", {"z": 1.0}), cfg, make_plant("mujoco", vehicle), x0)
    assert res.status_enum() == Status.FAULT, res.reason()
    assert "mjWARN_BADQACC" in res.reason() and "t = 0 s" in res.reason()
    assert np.all(np.isfinite(res.final_state)) and res.final_state[11] == 5e8  # the state kept


@pytest.mark.slow  # a MuJoCo flight of its own (about 12 s); the plant's step_active and the handler
# stepping only the active runs: test_mjcf.py (test_mujoco_plant_step_is_the_engine_through_jit_and_vmap,
# test_handler_steps_only_active_runs_and_threads_give_the_same_bits)
def test_mujoco_runs_that_ended_are_not_stepped_again(vehicle):
    """In the loop MuJoCo steps only the runs still flying (``step_active``): a run that ends
    at its first step costs one engine step, not one per remaining step."""
    from birotor.plants import mujoco_engine

    c = birotor.make_controller("cbfl", vehicle, dt=1e-3)
    x0 = np.zeros(12)
    x0[11] = 5e8  # psi_dot: MuJoCo's warning at the first step
    cfg = SimConfig(duration=0.05, max_rate=1e9, max_speed=1e9)
    with mujoco_engine.traced_calls() as stepped:  # runs stepped by each call of the handler
        res = simulate(c, make_reference("hover", {"z": 1.0}), cfg, make_plant("mujoco", vehicle), x0)
    assert res.status_enum() == Status.FAULT
    loop = stepped[:cfg.n_steps]  # then the replay of the failed step, if any
    assert len(loop) == cfg.n_steps and loop[0] == 1 and sum(loop) == 1


def test_mujoco_refuses_a_vehicle_it_cannot_build(tmp_path, capsys, vehicle):
    """Jr so large that the airframe left after the two rotors breaks the triangle inequality:
    one line naming the vehicle file and the values, exit 2, before anything is compiled."""
    text = (birotor.vehicle.resources.files("birotor") / "data" / "paper_table1.toml").read_text()
    bad = tmp_path / "heavy_rotors.toml"
    bad.write_text(text.replace("Jr = 4.021e-4", "Jr = 3e-3"))
    code = main(["simulate", "--plant", "mujoco", "--vehicle", str(bad), "--duration", "0.01",
                 "--dry-run"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert "heavy_rotors.toml" in err and "Jr" in err
    with pytest.raises(ConfigError):
        simulate(birotor.make_controller("cbfl", vehicle), make_reference("hover", {}),
                 SimConfig(duration=0.01), make_plant("mujoco", dataclasses.replace(vehicle, Jr=3e-3)))


# a MuJoCo (rigid: 14 s) flight of its own, about 12 s; the default suite flies MuJoCo in the loop in
# test_cosim_figures_have_no_defects (the co-simulation), reruns a run.json bit for bit in
# test_boundary.py, and records the plant of --plant in test_user_examples.py
@pytest.mark.slow
@pytest.mark.parametrize("plant", ["rigid", "mujoco"])
def test_simulate_plant_flag_records_plant_and_reruns_bit_identical(tmp_path, plant):
    out = tmp_path / "a"
    assert main(["simulate", "--plant", plant, "--trajectory", "circle", "--duration", "0.3",
                 "--out", str(out), "--quiet"]) == 0
    info = json.loads((out / "run.json").read_text())
    assert info["config"]["plant"]["name"] == plant
    assert info["versions"]["mujoco"] == birotor.plants.mjcf.mujoco_version()
    if plant == "mujoco":
        assert info["config"]["plant"]["mujoco"] == info["versions"]["mujoco"]
    assert main(["simulate", "--config", str(out / "run.json"), "--out", str(tmp_path / "b"),
                 "--quiet"]) == 0
    assert (out / "timeseries.parquet").read_bytes() == (tmp_path / "b" / "timeseries.parquet").read_bytes()


def test_validate_takes_the_users_scenario_and_names_its_files_after_it(tmp_path, capsys):
    """``validate --config/--controller/--waypoints``: the cases are named after the vehicle and
    the scenario; everything is checked before anything is flown (a vehicle with drag, which the
    paper's model lacks, is refused in one line)."""
    from birotor.validation import case_names, cosim_spec, scenario_name
    from birotor.vehicle import load_vehicle

    sc = {"controller": {"name": "bs"}, "trajectory": {"kind": "figure8"}}
    assert scenario_name(None) == "cbfl-circle" and scenario_name(sc) == "bs-figure8"
    assert list(case_names("My Copter #2", sc)) == ["my-copter-2-bs-figure8", "my-copter-2-bs-figure8-trim",
                                                    "my-copter-2-bs-figure8-level-hover"]
    spec = cosim_spec(load_vehicle(), "rigid", 1.0, scenario=sc)
    assert spec.controller_name == "bs" and spec.trajectory.kind == "figure8"
    assert spec.the_plant.name == "rigid" and spec.sim.duration == 1.0
    drag = Path(birotor.__file__).parent / "data" / "paper_table1_drag.toml"
    assert main(["validate", "--vehicle", str(drag), "--out", str(tmp_path / "v")]) == 2
    err = capsys.readouterr().err
    assert "has rotor or body drag" in err and err.count("\n") == 1
    from birotor.validation import validate  # the library refuses it too, before writing anything

    with pytest.raises(birotor.ConfigError, match="has rotor or body drag"):
        validate(tmp_path / "v", load_vehicle(drag), 1.0)
    with pytest.raises(SystemExit) as exc:  # one path only (argparse's own refusal)
        main(["validate", "--trajectory", "circle", "--waypoints", "x.csv"])
    assert exc.value.code == 2 and "not allowed with argument" in capsys.readouterr().err
    assert not (tmp_path / "v").exists()


def test_plant_errors_are_one_line(capsys):
    assert main(["simulate", "--plant", "mujco", "--dry-run"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "did you mean 'mujoco'" in err
    assert main(["simulate", "--set", "plant.tilt_rate_torque=1", "--plant", "rigid", "--dry-run"]) == 2
    assert "true or false" in capsys.readouterr().err


@pytest.mark.slow  # about 56 s: the whole `birotor validate`
def test_validate_command_writes_figures_and_tables(tmp_path):
    out = tmp_path / "val"
    assert main(["validate", "--out", str(out), "--duration", "0.5", "--quiet"]) == 0
    summary = json.loads((out / "validation.json").read_text())
    base = "paper-table1-cbfl-circle"  # <vehicle>-<controller>-<path>
    assert set(summary["cases"]) == {base, f"{base}-trim", f"{base}-level-hover"}
    assert summary["cases"]["paper-table1-cbfl-circle-trim"]["start"] == "trim"
    assert (out / "runs" / "paper-table1-cbfl-circle-trim-mujoco" / "run.json").is_file()
    for stem in (f"{base}-path3d", f"{base}-trim-euler", f"{base}-level-hover-euler",
                 f"{base}-level-hover-errors", "open-loop"):
        assert (out / "figures" / f"{stem}.png").stat().st_size > 10_000
    md = (out / "validation.md").read_text()
    assert "rigid vs mujoco" in md and "passes 1 cm" in md
    assert math.isfinite(summary["open_loop"]["paper_model_limit"]["position"])


#: The fuzzed validate's --out: a folder of this process (parallel test processes and sessions
#: never share it; a fixed /tmp path did).
_FUZZ_OUT = tempfile.mkdtemp(prefix="birotor-fuzz-validate-")


@settings(max_examples=60, derandomize=True, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.one_of(
    st.sampled_from([["--duration", "1"], ["--duration", "0"], ["--duration", "-1"], ["--duration", "nan"],
                     ["--duration", "1e400"], ["--duration", "inf"], ["--duration", "4000"],
                     ["--vehicle", "/nonexistent.toml"], ["--vehicle", "/"], ["--vehicle", ""],
                     ["--out", ""], ["--out", "/dev/null/x"], ["--quiet"], ["--bogus"], ["--duration"]]),
    st.lists(st.text(max_size=8), max_size=2)), max_size=4).map(lambda ps: [x for p in ps for x in p]))
def test_fuzz_validate_argv_is_checked_before_anything_runs(capsys, monkeypatch, argv):
    """Bad flags of birotor validate: exit 2 with one line, before any simulation (validate
    itself is replaced by a sentinel, so a valid command line is only parsed and checked)."""
    import birotor.validation

    ran = []
    monkeypatch.setattr(birotor.validation, "validate", lambda *a, **k: ran.append(a) or {
        "vehicle": "v", "elapsed_s": 0.0, "cases": {}, "open_loop": {}})
    try:
        code = main(["validate", *argv, "--quiet"] if "--out" in argv else
                    ["validate", *argv, "--out", _FUZZ_OUT, "--quiet"])
    except SystemExit as exc:  # argparse
        code = exc.code
    err = capsys.readouterr().err.strip()
    assert code in (0, 2), (argv, code, err)
    if code == 2:
        assert len(err.splitlines()) == 1 and err.startswith("birotor: error:"), err
        assert not ran
