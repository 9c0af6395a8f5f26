"""The faults a reliability trial found (issue 19, section 7), each with its test: a second
writer into an output folder, symbolic links inside one, an interrupted tuning, too many
workers and workers outliving their study, uncertainty that cannot give a valid run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import HOLDER
from hypothesis import given, settings
from hypothesis import strategies as st

import birotor
from birotor import outdir
from birotor.cli import main
from birotor.config import ConfigError

HOVER = ["--trajectory", "hover", "--duration", "0.3"]
PAPER = birotor.paper_vehicle()




def _hold(out: Path) -> subprocess.Popen:
    """A process holding the lock of ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    p = subprocess.Popen([sys.executable, "-c", HOLDER, str(out / outdir.LOCK)], stdout=subprocess.PIPE,
                         text=True)
    assert p.stdout.readline().strip() == "locked"
    return p


@pytest.mark.parametrize("argv", [
    ["montecarlo", "--n", "2", *HOVER],
    ["tune", "--duration", "0.4", "--horizons", "0.4", "--iterations", "1"],
])
def test_a_second_writer_into_the_same_out_is_refused(tmp_path, capsys, argv):
    out = tmp_path / "busy"
    p = _hold(out)
    try:
        code = main([*argv, "--out", str(out)])
    finally:
        p.kill()
        p.wait()
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "in use by birotor montecarlo" in err, err


@pytest.mark.parametrize("argv", [
    ["montecarlo", "--n", "2", *HOVER],
    ["tune", "--duration", "0.4", "--horizons", "0.4", "--iterations", "1"],
])
def test_a_dangling_out_link_is_named_not_file_exists(tmp_path, capsys, argv):
    link = tmp_path / "out"
    link.symlink_to(tmp_path / "gone")
    code = main([*argv, "--out", str(link)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "which does not exist" in err, err
    assert "File exists" not in err and not (tmp_path / "gone").exists()


def test_reproduce_and_validate_take_the_lock(tmp_path):
    from birotor.report.reproduce import reproduce
    from birotor.validation import validate

    out = tmp_path / "busy"
    p = _hold(out)
    try:
        for fn in (lambda: reproduce(out, ["fig7"], progress=False), lambda: validate(out, duration=0.1)):
            with pytest.raises(ConfigError, match="in use by"):
                fn()
    finally:
        p.kill()
        p.wait()


def test_a_chunks_symlink_is_refused_and_nothing_outside_is_touched(tmp_path, capsys):
    out, elsewhere = tmp_path / "mc", tmp_path / "elsewhere"
    out.mkdir()
    elsewhere.mkdir()
    (elsewhere / "chunk-000000.parquet").write_text("not a study's")
    (elsewhere / "series-000000.npz").write_text("not a study's")
    (out / "chunks").symlink_to(elsewhere)
    for extra in ([], ["--resume"]):
        code = main(["montecarlo", "--n", "2", *HOVER, "--out", str(out), "--quiet", *extra])
        err = capsys.readouterr().err
        assert code == 2 and "chunks is a symbolic link" in err and err.count("\n") == 1, err
    assert sorted(p.read_text() for p in elsewhere.iterdir()) == ["not a study's"] * 2


def test_reproduce_never_removes_through_a_linked_folder_of_an_old_manifest(tmp_path):
    from birotor.report.reproduce import MANIFEST, begin_generation

    out, elsewhere = tmp_path / "rep", tmp_path / "elsewhere"
    out.mkdir()
    elsewhere.mkdir()
    (elsewhere / "precious.txt").write_text("theirs")
    (out / "sub").symlink_to(elsewhere)
    (out / "report.html").write_text("old")
    (out / MANIFEST).write_text(json.dumps({"status": "complete", "files": [
        {"path": "sub/precious.txt"}, {"path": "report.html"}, {"path": "../elsewhere/precious.txt"},
        {"path": str(elsewhere / "precious.txt")}]}))
    begin_generation(out, ["fig7"])
    assert (elsewhere / "precious.txt").read_text() == "theirs"
    assert not (out / "report.html").exists()
    (out / "figures").symlink_to(elsewhere)  # a folder reproduce writes into: refused
    with pytest.raises(ConfigError, match="figures is a symbolic link"):
        begin_generation(out, ["fig7"])


def test_an_interrupted_tune_leaves_no_earlier_result_looking_like_its_own(tmp_path, capsys, monkeypatch):
    import birotor.tune as T
    from birotor.tuning import TUNE_OUTPUTS

    out = tmp_path / "t"
    out.mkdir()
    for name in (*TUNE_OUTPUTS, "notes.txt"):
        (out / name).write_text("earlier tuning")

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(T, "tune", interrupted)
    code = main(["tune", "--duration", "0.4", "--horizons", "0.4", "--iterations", "1", "--out", str(out),
                 "--quiet"])
    assert code == 130
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", outdir.STATUS]
    assert outdir.read_status(out)["status"] == "incomplete"


def test_tune_says_it_is_compiling_before_it_compiles(tmp_path, monkeypatch, capsys):
    """A user sees a first line before the first (long) compilation: ``tune`` says it is
    compiling before the tuning starts (here the tuning is replaced by an interruption, so
    nothing is compiled at all)."""
    import birotor.tune as T

    seen: list[str] = []

    def interrupted(*args, **kwargs):
        seen.append(capsys.readouterr().err)
        raise KeyboardInterrupt

    monkeypatch.setattr(T, "tune", interrupted)
    code = main(["tune", "--duration", "0.4", "--horizons", "0.4", "--iterations", "1", "--out",
                 str(tmp_path / "t")])
    assert code == 130 and "compiling the flight and its gradient" in seen[0]


# --- workers ----------------------------------------------------------------------------------


def test_workers_are_bounded_by_the_cores(monkeypatch, capsys, tmp_path):
    from birotor.montecarlo import runner

    monkeypatch.setattr(runner, "cores", lambda: 2)
    assert runner.check_workers(2) is None
    assert "exceeds the 2 cores" in runner.check_workers(8)
    with pytest.raises(ConfigError, match="100 worker processes on 2 cores is far more"):
        runner.check_workers(100)
    code = main(["montecarlo", "--n", "2", *HOVER, "--workers", "100", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "--workers" in err
    assert not (tmp_path / "x").exists()  # refused before anything is written
    code = main(["montecarlo", "--n", "2", *HOVER, "--workers", "3", "--dry-run", "--out", str(tmp_path)])
    assert code == 0 and "birotor: warning: --workers 3 exceeds the 2 cores" in capsys.readouterr().err


@pytest.mark.slow  # a Dask scheduler started and closed (a few seconds)
def test_a_cluster_that_does_not_start_in_time_is_a_clear_error():
    from birotor.montecarlo.runner import local_cluster

    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match="did not start within 0.01 s"):
        local_cluster(1, timeout=0.01)
    assert time.perf_counter() - t0 < 30


def _children(pid: int) -> list[int]:
    kids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                kids.append(int(d.name))
    return kids


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")  # a zombie has ended (init reaps it, or not, in a container)


@pytest.mark.slow  # a study with two Dask workers, killed (about 10-20 s on 2 cores)
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux's /proc")
def test_workers_end_when_their_study_is_killed(tmp_path):
    """SIGKILL (kill -9, a batch scheduler) runs no clean-up in the study: its workers must still
    end, not linger re-parented to init."""
    out = tmp_path / "mc"
    study = subprocess.Popen([sys.executable, "-c", "from birotor.cli import entry; entry()", "montecarlo",
                              "--n", "4", "--chunk", "2", "--trajectory", "hover", "--duration", "30",
                              "--workers", "2", "--quiet", "--out", str(out)],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        workers: list[int] = []
        while time.monotonic() < deadline:  # wait until both worker processes have started
            workers = [p for p in _children(study.pid)
                       if "spawn_main" in Path(f"/proc/{p}/cmdline").read_text(errors="replace")]
            if len(workers) >= 2:
                break
            assert study.poll() is None, "the study ended before its workers started"
            time.sleep(0.2)
        assert len(workers) >= 2, "no workers started"
        time.sleep(2.0)  # their preload (the watchdog) runs as the worker starts
    finally:
        study.send_signal(signal.SIGKILL)
        study.wait()
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and any(_alive(p) for p in workers):
        time.sleep(0.1)
    left = [p for p in workers if _alive(p)]
    for p in left:  # do not leave them running whatever the outcome
        os.kill(p, signal.SIGKILL)
    assert not left, f"workers {left} outlived their study"


# --- uncertainty that cannot give a valid run --------------------------------------------------


@settings(max_examples=50, deadline=None)
@given(mean=st.floats(-1e6, 1e6, allow_nan=False), std=st.floats(0, 1e5, allow_nan=False))
def test_a_distribution_is_refused_exactly_when_its_draws_miss_the_valid_range(mean, std):
    """A normal distribution of the mass is refused up front iff every value it can draw (within
    8 standard deviations) lies outside the mass's declared range [1e-4, 1e5]."""
    from birotor.config import field_bound
    from birotor.montecarlo.uncertainty import uncertainty_from_mapping
    from birotor.vehicle import Vehicle

    b = field_bound(Vehicle, "m")
    lo, hi = mean - 8 * std, mean + 8 * std
    misses = hi < b.ge or lo > b.le
    table = {"parameters": {"m": {"dist": "normal", "mean": mean, "std": std}}}
    try:
        uncertainty_from_mapping(table, PAPER, "u.toml")
    except ConfigError as exc:
        assert misses and "wholly outside the valid values of 'm'" in str(exc), str(exc)
        assert "\n" not in str(exc)
    else:
        assert not misses


@pytest.mark.parametrize("table", [
    {"m": {"dist": "normal", "mean": -5.0, "std": 0.5}},
    {"l": {"dist": "uniform", "low": -1.0, "high": 0.0}},
    {"Jr": {"dist": "normal", "mean": -1.0, "std": 0.01}},
    {"b": {"dist": "lognormal", "median": 1e5, "sigma": 0.01}},
])
def test_a_study_whose_draws_are_all_invalid_is_refused_up_front(tmp_path, capsys, table):
    name, t = next(iter(table.items()))
    u = tmp_path / "u.toml"
    u.write_text(f"[parameters.{name}]\n" + "".join(
        f"{k} = {json.dumps(v) if isinstance(v, str) else repr(v)}\n" for k, v in t.items()))
    code = main(["montecarlo", "--n", "2", *HOVER, "--uncertainty", str(u), "--dry-run",
                 "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert code == 2 and "wholly outside the valid values" in err and err.count("\n") == 1, err
