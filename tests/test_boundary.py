"""The input boundary end to end: the installed `birotor` on the worst classes of bad input,
flags against config files, repeating a run from its run.json, and library constructors."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import birotor
from birotor.cli import main

BIROTOR = Path(sys.executable).parent / "birotor"


def _cli(args: list[str], cwd: Path, timeout: float = 60.0) -> subprocess.CompletedProcess:
    exe = [str(BIROTOR)] if BIROTOR.exists() else [sys.executable, "-m", "birotor.cli"]
    return subprocess.run(exe + args, cwd=cwd, capture_output=True, text=True, timeout=timeout)


def _write(path: Path, data: str | bytes) -> Path:
    if isinstance(data, bytes):
        path.write_bytes(data)
    else:
        path.write_text(data)
    return path


# name -> (files to create, arguments, text expected in the one error line)
WORST = {
    "binary config": ({"c.toml": bytes(range(256)) * 4}, ["--config", "c.toml"], "binary file"),
    "non-UTF-8 vehicle": ({"v.toml": b"m = 5\nname = '\xff\xfe'\n"}, ["--vehicle", "v.toml"],
                          "not a text (UTF-8) file"),
    "nested 5000 deep": ({"c.toml": "[sim]\nx = " + "[" * 5000 + "]" * 5000 + "\n"},
                         ["--config", "c.toml"], "c.toml"),
    "int too large for a float": ({}, ["--set", "vehicle.m=1" + "0" * 400], "too large for a float"),
    "digits past int limit": ({}, ["--set", "vehicle.m=" + "9" * 5000], "--set"),
    "controller name 5": ({}, ["--set", "controller.name=5"], "'name' must be a string, got 5"),
    "trajectory kind [1]": ({"c.toml": "[trajectory]\nkind = [1]\n"}, ["--config", "c.toml"],
                            "'kind' must be a string"),
    "controller name table": ({"c.toml": "[controller]\nname = {a = 1}\n"}, ["--config", "c.toml"],
                              "'name' must be a string"),
    "step count overflow": ({}, ["--duration", "1e300", "--dt", "1e-300"], "'duration' must be in"),
    "zero steps": ({}, ["--duration", "0.0001"], "at least one step"),
    "csv field over limit": ({"w.csv": "t,x,y,z\n0,0,0," + "1" * 200_000 + "\n"},
                             ["--waypoints", "w.csv"], "w.csv"),
    "NUL in file name": ({}, ["--set", 'trajectory.file="a\\u0000b"', "--set",
                              "trajectory.kind=waypoints"], "NUL"),
    "tiny period": ({}, ["--set", "trajectory.period=1e-300"], "'period' must be in [0.01, 1e+09]"),
    "overflowing inertia": ({}, ["--set", "vehicle.Ix=1e308"], "'Ix' must be in (0, 1e+07]"),
    "unroll in the millions": ({}, ["--set", "sim.unroll=1000000"], "'unroll' must be in [1, 64]"),
    "substeps in the millions": ({}, ["--substeps", "1000000"], "'substeps' must be in [1, 10000]"),
    "triangle inequality": ({}, ["--set", "vehicle.Iy=5.0"], "triangle inequality"),
    "empty --out": ({}, ["--out", ""], "--out: empty path"),
    "empty --config": ({}, ["--config", ""], "--config: empty path"),
    "empty --waypoints": ({}, ["--waypoints", ""], "--waypoints: empty path"),
    "waypoints all before 0": ({"w.csv": "t,x,y,z\n-10,0,0,0\n-5,1,1,1\n"}, ["--waypoints", "w.csv"],
                               "outside the run"),
    "omega_min above omega_max": ({}, ["--set", "vehicle.omega_min=600", "--set",
                                       "vehicle.omega_max=500"], "must exceed 'omega_min'"),
    "rotors cannot hover": ({}, ["--set", "vehicle.omega_max=100"], "cannot hover"),
    "100 kB value": ({}, ["--set", "vehicle.name=\"" + "x" * 100_000 + "\""], "100002 characters"),
    "100 kB flag": ({}, ["--controller", "c" * 100_000], "characters)"),
    "line break in --set": ({}, ["--set", "vehicle.m=6\nvehicle.Ix=2"], "without line breaks"),
    "non-ASCII digit in CSV": ({"w.csv": "t,x,y,z\n0,0,0,0\n1,\u0661,1,1\n"}, ["--waypoints", "w.csv"],
                               "row 3: not a number"),
    "underscore number flag": ({}, ["--duration", "1_0"], "--duration must be a finite number"),
    "log too large for --dry-run": ({}, ["--dt", "1e-4", "--duration", "2000"],
                                    "the log would take 5.1 GiB"),
    "b against aerodynamic data": ({"v.toml": ""}, ["--set", "vehicle.b=2e-4", "--set",
                                                    "vehicle.rho=1.184"], "disagrees with eq. (12)"),
}


#: The sample that goes through the installed command (a new process each, 3-5 s): two in the
#: default suite (one refused by the argument parser, one by the physics of the resolved
#: config), the rest in the slow tier; all of WORST also goes through ``main()`` in-process below.
INSTALLED_SAMPLE = ("100 kB value", "rotors cannot hover", *(
    pytest.param(c, marks=pytest.mark.slow) for c in (
    "binary config", "nested 5000 deep", "digits past int limit", "controller name 5",
    "step count overflow", "csv field over limit", "unroll in the millions", "triangle inequality",
    "empty --out", "waypoints all before 0")))


def _check_one_line(code: int, stderr: str, expected: str, out: Path) -> None:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert code == 2, (code, stderr[-2000:])
    assert "Traceback" not in stderr and len(lines) == 1, stderr[-2000:]
    assert lines[0].startswith("birotor: error: ") and expected in lines[0], lines[0][:500]
    assert len(lines[0]) < 600, len(lines[0])
    assert not out.exists()  # nothing written, nothing compiled


def _args(tmp_path: Path, case: str) -> list[str]:
    files, args, _ = WORST[case]
    for name, data in files.items():
        _write(tmp_path / name, data)
    return ["simulate", *args, *([] if "--out" in args else ["--out", "out"]), "--dry-run"]


@pytest.mark.parametrize("case", INSTALLED_SAMPLE)
def test_worst_inputs_through_the_installed_command(tmp_path, case):
    p = _cli(_args(tmp_path, case), tmp_path)
    _check_one_line(p.returncode, p.stderr, WORST[case][2], tmp_path / "out")


@pytest.mark.parametrize("case", list(WORST))
def test_worst_inputs_exit_2_with_one_line(tmp_path, case, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = _args(tmp_path, case)
    code, _, err = _run(args, capsys)
    _check_one_line(code, err, WORST[case][2], tmp_path / "out")


def test_fifo_is_refused_without_waiting(tmp_path):
    fifo = tmp_path / "v.toml"
    os.mkfifo(fifo)
    p = _cli(["simulate", "--vehicle", str(fifo), "--dry-run"], tmp_path, timeout=30)
    _check_one_line(p.returncode, p.stderr, "not a regular file", tmp_path / "out")


def test_overriding_b_or_the_aerodynamic_data_keeps_the_rotor_coherent(capsys):
    """b alone replaces the file's aerodynamic data; aerodynamic data alone re-derives b, d."""
    code, out, err = _run(["simulate", "--set", "vehicle.b=2e-4", "--dry-run"], capsys)
    assert code == 0, err
    assert json.loads(out)["vehicle"]["b"] == 2e-4
    code, out, err = _run(["simulate", "--set", "vehicle.rho=1.0", "--dry-run"], capsys)
    assert code == 0, err
    v = json.loads(out)["vehicle"]
    assert v["b"] == pytest.approx(0.0047 * 1.0 * 0.283 * 0.3**2, rel=1e-12)  # eq. (12)
    assert v["d"] == pytest.approx(0.228e-3 * 1.0 * 0.283 * 0.3**3, rel=1e-12)  # eq. (19)


@pytest.mark.slow  # a long waypoint file (about 10 s)
def test_20000_waypoints_load(tmp_path):
    """The largest path accepted loads (a banded spline solve; its speed is measured by
    benchmarks, not here) and passes through its points."""
    rows = "\n".join(f"{i * 1e-3!r},{i * 1e-4!r},0,0" for i in range(20_000))
    path = _write(tmp_path / "w.csv", "t,x,y,z\n" + rows + "\n")
    ref = birotor.load_waypoints(path)
    assert len(ref.times) == 20_000
    np.testing.assert_allclose(np.asarray(ref.sample(np.asarray([5.0])).p[0]), 5e-1, rtol=1e-9)


def test_interrupt_exits_130_without_a_crash(tmp_path):
    exe = [str(BIROTOR)] if BIROTOR.exists() else [sys.executable, "-m", "birotor.cli"]
    p = subprocess.Popen([*exe, "simulate", "--duration", "50", "--out", "o"], cwd=tmp_path,
                         stderr=subprocess.PIPE, text=True)
    time.sleep(5.0)  # past the imports, inside compilation or the run
    p.send_signal(signal.SIGINT)
    err = p.communicate(timeout=60)[1]
    assert p.returncode == 130, (p.returncode, err[-1000:])
    assert err.strip().splitlines()[-1] == "birotor: interrupted"


def test_bom_in_waypoints_is_accepted(tmp_path, capsys, monkeypatch):
    # in this process: the installed command is sampled by test_worst_inputs_through_the_installed_command
    monkeypatch.chdir(tmp_path)
    _write(tmp_path / "w.csv", "\ufefft,x,y,z\n0,0,0,0\n2,1,0,1\n".encode())
    code, out, err = _run(["simulate", "--waypoints", "w.csv", "--duration", "3", "--dry-run", "--out", "o"],
                          capsys)
    assert code == 0, err
    assert json.loads(out)["trajectory"]["n_waypoints"] == 2


def _run(args, capsys):
    try:
        code = main(args)
    except SystemExit as exc:
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


def test_explicit_flags_beat_the_config_file(tmp_path, capsys, monkeypatch):
    cfg = _write(tmp_path / "c.toml", "seed = 5\n[controller]\nname = 'bs'\n[trajectory]\nkind = "
                 "'circle'\nradius = 3.0\n[sim]\nduration = 7.0\ndt = 0.002\n")
    code, out, err = _run(["simulate", "--config", str(cfg), "--controller", "cbfl", "--duration",
                           "1", "--seed", "9", "--dry-run", "--out", "x"], capsys)
    assert code == 0, err
    spec = json.loads(out)
    assert spec["controller"]["name"] == "cbfl" and spec["sim"]["duration"] == 1.0
    assert spec["sim"]["dt"] == 0.002 and spec["seed"] == 9  # dt: from the file, not a flag
    assert spec["trajectory"] == {**spec["trajectory"], "kind": "circle", "radius": 3.0}
    # --trajectory of another kind replaces the file's table, and says so
    code, out, err = _run(["simulate", "--config", str(cfg), "--trajectory", "hover", "--dry-run",
                           "--out", "x"], capsys)
    assert code == 0 and json.loads(out)["trajectory"]["kind"] == "hover"
    assert "note: --trajectory hover replaces [trajectory]" in err
    # --set beats both
    code, out, _ = _run(["simulate", "--config", str(cfg), "--duration", "1", "--set",
                         "sim.duration=2", "--dry-run", "--out", "x"], capsys)
    assert code == 0 and json.loads(out)["sim"]["duration"] == 2.0
    # without flags, the file's values hold
    code, out, _ = _run(["simulate", "--config", str(cfg), "--dry-run", "--out", "x"], capsys)
    spec = json.loads(out)
    assert spec["controller"]["name"] == "bs" and spec["seed"] == 5 and spec["sim"]["duration"] == 7.0


def test_rerun_from_run_json_is_bit_identical(tmp_path, capsys, monkeypatch):
    wp = _write(tmp_path / "wp.csv", "t,x,y,z,psi\n0,0,0,0,0\n1,0.5,0.2,1,0.1\n2,1,0,1.5,0\n")
    a, b = tmp_path / "a", tmp_path / "b"
    code, _, err = _run(["simulate", "--waypoints", str(wp), "--duration", "2", "--log-every", "2",
                         "--set", "controller.kp=[2.5,2,2]", "--set", "vehicle.m=6.0", "--seed",
                         "3", "--set", "initial.z=0.1", "--out", str(a)], capsys)
    assert code == 0, err
    monkeypatch.chdir(tmp_path.parent)  # the record holds absolute paths: any folder works
    code, _, err = _run(["simulate", "--config", str(a / "run.json"), "--out", str(b)], capsys)
    assert code == 0, err
    assert (a / "timeseries.parquet").read_bytes() == (b / "timeseries.parquet").read_bytes()
    ja, jb = (json.loads((d / "run.json").read_text()) for d in (a, b))
    assert ja["config"] == jb["config"] and jb["seed"] == 3
    assert json.loads((a / "metrics.json").read_text()) == json.loads((b / "metrics.json").read_text())
    assert (a / "waypoints.csv").read_bytes() == wp.read_bytes()


def test_outputs_are_strict_json_with_one_convention(tmp_path, capsys, monkeypatch):
    out = tmp_path / "o"
    # (the failed flight of test_cli.py and test_simulate.py: compiled once per session)
    code, _, _ = _run(["simulate", "--trajectory", "paraboloid", "--duration", "3", "--set",
                       "sim.max_position=2.0", "--out", str(out)], capsys)
    assert code == 1
    for name in ("run.json", "metrics.json"):
        data = json.loads((out / name).read_text(),
                          parse_constant=lambda c, n=name: pytest.fail(f"{n}: non-strict {c}"))
        assert data["status"] == "diverged"
        assert data["reason"].startswith("state left the envelope: position |")
        assert "exceeds sim.max_position = 2 m at t = " in data["reason"]
        assert set(data["final_state"]) == set(birotor.conventions.STATE_NAMES)
    run = json.loads((out / "run.json").read_text())
    assert run["config"]["vehicle"]["omega_max"] == "inf"  # +inf is written "inf"


def test_library_constructors_are_checked(vehicle):
    with pytest.raises(birotor.ConfigError, match=r"Vehicle: 'm' must be in \[0.0001, 100000\], got -1"):
        dataclasses.replace(vehicle, m=-1.0)
    with pytest.raises(birotor.ConfigError, match="triangle inequality"):
        dataclasses.replace(vehicle, Iy=3.0)
    with pytest.raises(birotor.ConfigError, match=r"SimConfig: 'dt' must be in \[1e-07, 1\]"):
        birotor.SimConfig(dt=-1.0)
    with pytest.raises(birotor.ConfigError, match="Circle: 'radius' must be finite, got nan"):
        birotor.Circle(radius=math.nan)
    with pytest.raises(birotor.ConfigError, match="must be a number"):
        birotor.Hover(x="1")  # type: ignore[arg-type]
    with pytest.raises(birotor.ConfigError, match="controller"):
        birotor.make_controller(5, vehicle)  # type: ignore[arg-type]
    with pytest.raises(birotor.ConfigError, match="stack_vehicles"):
        birotor.stack_vehicles([])
    # an int where a float is meant is accepted and stored as a float
    assert isinstance(dataclasses.replace(vehicle, m=6).m, float)


@pytest.mark.slow  # a batch compiled (about 12 s); the default suite checks str(Status) and a batch's
# statuses() and reason(i) in test_simulate.py (test_envelope_reason_names_quantity_value_and_limit,
# test_batch_equals_single_runs_to_round_off, test_a_batch_whose_runs_all_ended_stops_flying_...)
def test_status_prints_its_name_and_batches_report_each_run(vehicle):
    assert str(birotor.Status.OK) == "ok" and f"{birotor.Status.SINGULAR}" == "singular"
    ctrl = birotor.make_controller("cbfl", vehicle)
    res = birotor.simulate_batch(ctrl, birotor.make_reference("hover"),
                                 birotor.SimConfig(duration=0.02), n=2)
    assert res.statuses() == [birotor.Status.OK] * 2 and res.reason(1) == "completed"


@pytest.mark.slow  # a fresh interpreter (about 12 s)
def test_import_does_not_switch_jax_to_float64(tmp_path):
    code = (
        "import jax, jax.numpy as jnp, birotor\n"
        "assert not jax.config.jax_enable_x64\n"
        "v = birotor.paper_vehicle()\n"
        "r = birotor.simulate(birotor.make_controller('cbfl', v), birotor.make_reference('hover'),"
        " birotor.SimConfig(duration=0.05))\n"
        "assert r.state.dtype.name == 'float64' and str(r.status_enum()) == 'ok'\n"
        "assert not jax.config.jax_enable_x64 and jnp.ones(2).dtype.name == 'float32'\n"
        "print('ok')\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       cwd=tmp_path, env={**os.environ, "JAX_ENABLE_X64": "0"})
    assert p.returncode == 0 and p.stdout.strip() == "ok", p.stderr[-2000:]


@pytest.mark.slow  # a second interpreter session (about 60 s)
def test_float64_results_match_a_global_float64_session(vehicle):
    """float64 by context (a fresh process) gives the same bits as the global flag (this suite)."""
    ctrl = birotor.make_controller("cbfl", vehicle)
    res = birotor.simulate(ctrl, birotor.make_reference("circle"), birotor.SimConfig(duration=0.2))
    code = (
        "import jax, numpy as np, birotor, sys\n"
        "v = birotor.paper_vehicle()\n"
        "r = birotor.simulate(birotor.make_controller('cbfl', v), birotor.make_reference('circle'),"
        " birotor.SimConfig(duration=0.2))\n"
        "np.save(sys.argv[1], r.state)\n"
    )
    out = Path(os.environ.get("TMPDIR", "/tmp")) / f"birotor-x64-{os.getpid()}.npy"
    p = subprocess.run([sys.executable, "-c", code, str(out)], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    np.testing.assert_array_equal(np.load(out), res.state)
    out.unlink()
