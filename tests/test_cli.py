"""The command line: outputs of `birotor simulate`, exit codes and one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

import birotor
from birotor.cli import main
from birotor.recorder import BASE_COLUMNS

ISSUE_COLUMNS = (
    "t, x, x_dot, y, y_dot, z, z_dot, phi, phi_dot, theta, theta_dot, psi, psi_dot, x_ref, y_ref, "
    "z_ref, psi_ref, u1, u2, u3, u4, omega1, omega2, tilt1, tilt2, omega1_actual, omega2_actual, "
    "tilt1_actual, tilt2_actual, phi_cmd, theta_cmd"
).split(", ")


def _run(args, capsys):
    try:
        code = main(args)
    except SystemExit as exc:  # argparse errors
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


def test_simulate_writes_outputs(tmp_path, capsys):
    out = tmp_path / "run"
    code, stdout, _ = _run(["simulate", "--controller", "cbfl", "--trajectory", "paraboloid",
                            "--duration", "2", "--log-every", "5", "--out", str(out)], capsys)
    assert code == 0 and stdout.startswith("cbfl on paraboloid: ok at t=2 s (completed)")
    table = pq.read_table(out / "timeseries.parquet")  # the default format: typed float64 columns
    header = table.column_names
    assert header[: len(ISSUE_COLUMNS)] == ISSUE_COLUMNS
    assert header[: len(BASE_COLUMNS)] == list(BASE_COLUMNS)
    assert all(str(f.type) == "double" for f in table.schema) and table.num_rows == 400
    assert not (out / "timeseries.csv").exists()
    metrics = json.loads((out / "metrics.json").read_text())
    for k in ("int_u1_sq", "int_u2_sq", "int_ex_sq", "int_ey_sq", "int_ez_sq", "int_e_sq",
              "rms_position_error", "final_position_error"):
        assert np.isfinite(metrics[k])
    assert metrics["status"] == "ok"
    run = json.loads((out / "run.json").read_text())
    assert run["config"]["sim"]["duration"] == 2.0 and run["config"]["sim"]["log_every"] == 5
    assert run["config"]["controller"]["kp"] == [2.0, 2.0, 2.0]
    assert run["config"]["vehicle"]["m"] == 5.549
    assert run["seed"] == 0 and "jax" in run["versions"] and run["status"] == "ok"
    assert "simulate_s" in run["timing"]


@pytest.mark.slow  # two more compiled series (about 55 s)
@pytest.mark.parametrize("series", ["error", "none"])
def test_simulate_without_full_rows_writes_no_time_series(tmp_path, capsys, series):
    """``sim.series`` other than "full": the metrics and run.json are written (the same
    metrics), the time series is not (and one of an earlier run in the folder is removed)."""
    out = tmp_path / "run"
    args = ["simulate", "--duration", "1", "--log-every", "5", "--out", str(out)]
    assert _run(args, capsys)[0] == 0
    full = json.loads((out / "metrics.json").read_text())
    code, stdout, _ = _run([*args, "--set", f"sim.series={series}"], capsys)
    assert code == 0 and "(completed)" in stdout
    assert not (out / "timeseries.parquet").exists()
    assert json.loads((out / "metrics.json").read_text()) == full
    run = json.loads((out / "run.json").read_text())
    assert run["config"]["sim"]["series"] == series and run["timeseries"].startswith("none: sim.series")


def test_csv_and_parquet_round_trip_exactly(tmp_path, capsys, vehicle):
    """Both formats of the time series read back as the simulated float64 values, bit for bit;
    a folder written again in the other format keeps one time series only.  (The flight of
    test_simulate_writes_outputs: compiled once for the module.)"""
    out = tmp_path / "run"
    argv = ["simulate", "--trajectory", "paraboloid", "--duration", "2", "--log-every", "5",
            "--out", str(out)]
    assert _run([*argv, "--format", "csv"], capsys)[0] == 0
    data = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1)
    res = birotor.simulate(birotor.make_controller("cbfl", vehicle), birotor.make_reference("paraboloid"),
                           birotor.SimConfig(duration=2.0, log_every=5))
    np.testing.assert_array_equal(data[:, 1:13], res.state)
    np.testing.assert_array_equal(data[:, 17:21], res.inputs)
    np.testing.assert_array_equal(data[:, 21:25], res.actuators)
    assert _run(argv, capsys)[0] == 0
    assert not (out / "timeseries.csv").exists()
    table = pq.read_table(out / "timeseries.parquet")
    np.testing.assert_array_equal(np.stack([c.to_numpy() for c in table.columns], axis=1), data)
    assert json.loads((out / "run.json").read_text())["timeseries"] == "timeseries.parquet"


def test_set_overrides_and_config_file(tmp_path, capsys):
    """The resolved run (what run.json records as "config", printed by --dry-run without flying
    it) takes the file's values, and --set's over them."""
    cfg = tmp_path / "c.toml"
    cfg.write_text("[trajectory]\nkind = 'circle'\nradius = 3.0\n[initial]\nz = 1.0\n")
    code, stdout, _ = _run(["simulate", "--config", str(cfg), "--duration", "1", "--set",
                            "controller.kp=[3,3,3]", "--set", "vehicle.m=6.0", "--dry-run"], capsys)
    assert code == 0
    run = json.loads(stdout)
    assert run["trajectory"]["radius"] == 3.0 and run["controller"]["kp"] == [3.0, 3.0, 3.0]
    assert run["vehicle"]["m"] == 6.0 and run["initial"]["z"] == 1.0


@pytest.mark.parametrize(
    "args, match",
    [
        (["--set", "vehicle.mass=3"], "unknown key 'mass' (did you mean 'm'?)"),
        (["--set", "vehicle.m=-1"], "'m' must be in [0.0001, 100000], got -1"),
        (["--set", "controller.kp=[1,2]"], "'kp' must have 3 entries"),
        (["--set", "controller.c=[5,6,5,6,5,-6]"], "[controller]: 'c[5]' must be in (0, 1e+06], got -6"),
        (["--set", "sim.dtt=0.1"], "unknown key 'dtt' (did you mean 'dt'?)"),
        (["--set", "foo.x=1"], "unknown section 'foo'"),
        (["--set", "novalue"], "expected section.key=value"),
        (["--set", "initial.zz=1"], "unknown state 'zz' (did you mean 'z'?)"),
        (["--controller", "fll"], "unknown controller 'fll'"),
        (["--trajectory", "parabola"], "unknown trajectory 'parabola' (did you mean 'paraboloid'?)"),
        (["--vehicle", "/nonexistent/v.toml"], "file not found"),
        (["--duration", "abc"], "--duration must be a finite number > 0, got 'abc'"),
        (["--duration", "nan"], "--duration must be a finite number > 0, got 'nan'"),
        (["--dt", "0"], "--dt must be a finite number > 0, got '0'"),
        (["--log-every", "7", "--duration", "1"], "'log_every' (7) must divide"),
        (["--waypoints", "/nonexistent.csv"], "/nonexistent.csv: file not found"),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, args, match):
    code, _, err = _run(["simulate", *args, "--out", str(tmp_path / "o")], capsys)
    assert code == 2
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("birotor: error:") and match in lines[0], err
    assert "Traceback" not in err


def test_argparse_errors_exit_2_one_line(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--duration", "-3", "--out", "x"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--duration must be a finite number > 0, got '-3'" in err[0]


def test_bad_vehicle_file_via_cli(tmp_path, capsys):
    v = tmp_path / "v.toml"
    v.write_text("m = 5.0\nIx = 1.0\n")
    code, _, err = _run(["simulate", "--vehicle", str(v), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "missing key(s)" in err and str(v) in err


def test_failed_run_exits_1_and_keeps_results(tmp_path, capsys):
    out = tmp_path / "o"
    # (the failed flight of test_boundary.py and test_simulate.py: compiled once per session)
    code, _, err = _run(["simulate", "--trajectory", "paraboloid", "--duration", "3", "--set",
                         "sim.max_position=2.0", "--out", str(out)], capsys)
    assert code == 1 and "diverged" in err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "diverged" and metrics["failed"] and 0 < metrics["end_time"] < 3
    t = pq.read_table(out / "timeseries.parquet").column("t").to_numpy()
    assert t[-1] == pytest.approx(metrics["end_time"])


@pytest.mark.slow  # a waypoint flight of its own (about 13 s)
def test_waypoints_cli(tmp_path, capsys):
    wp = tmp_path / "wp.csv"
    wp.write_text("t,x,y,z\n0,0,0,0\n3,1,1,2\n6,2,0,2\n")
    out = tmp_path / "o"
    code, _, _ = _run(["simulate", "--waypoints", str(wp), "--duration", "8", "--out", str(out)],
                      capsys)
    assert code == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["final_position_error"] < 0.1


def test_unwritable_out_is_a_config_error(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, err = _run(["simulate", "--duration", "1", "--out", str(blocker / "sub")], capsys)
    assert code == 2 and "--out: cannot write" in err and len(err.strip().splitlines()) == 1
    code, _, err = _run(["simulate", "--duration", "1", "--out", "/proc/birotor"], capsys)
    assert code == 2 and "--out" in err


def test_directory_as_vehicle_and_config_key_errors_name_the_file(tmp_path, capsys):
    code, _, err = _run(["simulate", "--vehicle", str(tmp_path), "--out", str(tmp_path / "o")],
                        capsys)
    assert code == 2 and str(tmp_path) in err and "Traceback" not in err
    cfg = tmp_path / "c1.toml"
    cfg.write_text("[controller]\nkpp = [1, 2, 3]\n")
    code, _, err = _run(["simulate", "--config", str(cfg), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "c1.toml" in err and "unknown key 'kpp' (did you mean 'kp'?)" in err
    cfg.write_text("[controler]\nkp = [1, 2, 3]\n")
    code, _, err = _run(["simulate", "--config", str(cfg), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "unknown section 'controler' (did you mean 'controller'?)" in err


def test_set_accepts_paths_and_run_json_is_strict_json(tmp_path, capsys):
    # the path, vehicle and settings of test_boundary.py's rerun (its flight, once per session)
    wp = tmp_path / "w p.csv"
    wp.write_text("t,x,y,z,psi\n0,0,0,0,0\n1,0.5,0.2,1,0.1\n2,1,0,1.5,0\n")
    out = tmp_path / "o"
    code, _, _ = _run(["simulate", "--set", "trajectory.kind=waypoints", "--set",
                       f"trajectory.file={wp}", "--duration", "2", "--log-every", "2", "--set",
                       "vehicle.m=6.0", "--out", str(out)], capsys)
    assert code == 0
    for name in ("run.json", "metrics.json"):
        json.loads((out / name).read_text(), parse_constant=lambda c, n=name: pytest.fail(f"{n}: {c}"))
    run = json.loads((out / "run.json").read_text())
    assert run["config"]["vehicle"]["omega_max"] == "inf"
    assert run["config"]["controller"]["max_tilt_cmd"] == "inf"


def test_start_outside_envelope_and_oversized_log_are_config_errors(tmp_path, capsys):
    code, _, err = _run(["simulate", "--set", "initial.phi=2.0", "--out", str(tmp_path / "o")],
                        capsys)
    assert code == 2 and ("[initial]: the initial state is outside the envelope: roll/pitch |phi| = 2 "
                          "rad exceeds sim.max_tilt = 1.5708 rad") in err
    code, _, err = _run(["simulate", "--duration", "90000", "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "--log-every" in err and "GiB" in err


def test_the_catalog_is_the_registries():
    """The command line's names (birotor.catalog, importable without JAX) are the library's."""
    from birotor import catalog
    from birotor.controllers import CONTROLLERS
    from birotor.montecarlo.runner import CHUNK, MAX_RUNS
    from birotor.plants import PLANT_NAMES
    from birotor.references import TRAJECTORY_NAMES

    assert set(catalog.CONTROLLER_NAMES) <= set(CONTROLLERS)
    assert {n for n in CONTROLLERS if CONTROLLERS[n].__module__.startswith("birotor.")} \
        == set(catalog.CONTROLLER_NAMES)
    assert catalog.PLANT_NAMES == PLANT_NAMES and catalog.TRAJECTORY_NAMES == TRAJECTORY_NAMES
    assert (catalog.MC_CHUNK, catalog.MC_MAX_RUNS) == (CHUNK, MAX_RUNS)
    from birotor.experiment import SECTIONS, TIMESERIES_FILES

    assert SECTIONS == catalog.CONFIG_SECTIONS and tuple(TIMESERIES_FILES) == catalog.TIMESERIES_FORMATS


def test_simulate_help_lists_every_config_table(capsys):
    from birotor.experiment import SECTIONS

    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert all(f"[{t}]" in text for t in SECTIONS), text


@pytest.mark.parametrize("argv", [["--help"], ["simulate", "--help"], ["montecarlo", "--n", "-3"],
                                  ["tune", "--help"], ["simulate", "--duration", "x"], ["plot", "--help"],
                                  ["montecarlo", "--n", "2", "--seed", "-1", "--out", "x"]])
def test_help_and_refused_arguments_do_not_import_jax(argv):
    """``--help`` and a refused argument are answered before JAX (or MuJoCo, Dask) loads."""
    code = ("import sys\nfrom birotor.cli import main\n"
            f"try:\n    main({argv!r})\nexcept SystemExit:\n    pass\n"
            "heavy = [m for m in ('jax', 'mujoco', 'distributed', 'matplotlib') if m in sys.modules]\n"
            "print('HEAVY', heavy)\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert "HEAVY []" in p.stdout, (p.stdout[-500:], p.stderr[-500:])
