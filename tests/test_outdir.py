"""Output folders (birotor.outdir): the lock and its stale rule, no symbolic link followed when
writing or removing, the status marker, and clear messages for bad folders."""

from __future__ import annotations

import fcntl
import json
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from conftest import HOLDER
from hypothesis import given, settings
from hypothesis import strategies as st

from birotor import outdir
from birotor.config import ConfigError


@pytest.fixture
def holder(tmp_path):
    """Start a process holding the lock of ``tmp_path / "out"``; yields (out, process)."""
    out = tmp_path / "out"
    out.mkdir()
    p = subprocess.Popen([sys.executable, "-c", HOLDER, str(out / outdir.LOCK)], stdout=subprocess.PIPE,
                         text=True)
    assert p.stdout.readline().strip() == "locked"
    yield out, p
    p.kill()
    p.wait()


def test_a_second_writer_is_refused_with_one_line_naming_the_holder(holder):
    out, p = holder
    with pytest.raises(ConfigError) as exc, outdir.locked(out, "tune"):
        pass
    msg = str(exc.value)
    assert "\n" not in msg and "in use by birotor montecarlo" in msg and f"PID {p.pid}" in msg


def test_the_lock_of_a_killed_holder_is_taken_over(holder):
    """kill -9 ends the holder's flock with it: the stale lock file is simply taken over."""
    out, p = holder
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert (out / outdir.LOCK).exists()  # left behind by the dead holder
    with outdir.locked(out, "montecarlo"):
        rec = json.loads((out / outdir.LOCK).read_text())
        assert rec["pid"] == os.getpid() and rec["command"] == "montecarlo"
    assert not (out / outdir.LOCK).exists()


def test_lock_is_reentrant_in_one_process_and_released_after(tmp_path):
    out = tmp_path / "o"
    with outdir.locked(out, "montecarlo"):
        with outdir.locked(out, "montecarlo"):
            assert outdir.holds_lock(out)
        assert outdir.holds_lock(out)
        fd = os.open(out / outdir.LOCK, os.O_RDWR)  # another open file: locked out
        with pytest.raises(BlockingIOError):
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        os.close(fd)
    assert not outdir.holds_lock(out) and not (out / outdir.LOCK).exists()


def test_lock_is_released_when_the_block_raises(tmp_path):
    out = tmp_path / "o"
    with pytest.raises(KeyboardInterrupt), outdir.locked(out, "tune"):
        raise KeyboardInterrupt
    with outdir.locked(out, "tune"):
        pass


def test_without_flock_a_lock_file_of_a_dead_pid_is_stale(tmp_path, monkeypatch):
    """The PID rule, for file systems without flock: a live holder refuses, a dead one is stale."""
    import socket

    monkeypatch.setattr(outdir, "fcntl", None)
    out = tmp_path / "o"
    out.mkdir()
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        rec = {"command": "tune", "pid": sleeper.pid, "host": socket.gethostname(), "started": "then"}
        (out / outdir.LOCK).write_text(json.dumps(rec))
        with pytest.raises(ConfigError, match=f"in use by birotor tune \\(PID {sleeper.pid}"):
            with outdir.locked(out, "montecarlo"):
                pass
    finally:
        sleeper.kill()
        sleeper.wait()
    with outdir.locked(out, "montecarlo"):  # its holder is dead now
        assert json.loads((out / outdir.LOCK).read_text())["pid"] == os.getpid()
    assert not (out / outdir.LOCK).exists()


def test_subdir_and_inside_refuse_a_symbolic_link(tmp_path):
    out, elsewhere = tmp_path / "out", tmp_path / "elsewhere"
    out.mkdir()
    elsewhere.mkdir()
    (out / "chunks").symlink_to(elsewhere)
    with pytest.raises(ConfigError, match="chunks is a symbolic link") as exc:
        outdir.subdir(out, "chunks")
    assert "\n" not in str(exc.value)
    with pytest.raises(ConfigError, match="symbolic link"):
        outdir.inside(out, "chunks/chunk-000000.parquet")
    for bad in ("/etc/passwd", "../x", "a/../../x", ""):
        with pytest.raises(ConfigError, match="not a path inside"):
            outdir.inside(out, bad)
    assert outdir.subdir(out, "runs/a") == out / "runs" / "a" and (out / "runs" / "a").is_dir()


def test_remove_never_follows_a_link(tmp_path):
    out, elsewhere = tmp_path / "out", tmp_path / "elsewhere"
    (out / "figures").mkdir(parents=True)
    elsewhere.mkdir()
    (elsewhere / "keep.txt").write_text("theirs")
    (out / "linked").symlink_to(elsewhere)
    (out / "figures" / "fig7.png").symlink_to(elsewhere / "keep.txt")
    assert not outdir.remove(out, "linked/keep.txt")  # through a link: left alone
    assert outdir.remove(out, "figures/fig7.png")  # a link: the link alone goes
    assert outdir.remove_tree(out, "linked")  # a linked folder: the link alone goes
    assert (elsewhere / "keep.txt").read_text() == "theirs"
    assert not (out / "linked").exists() and not (out / "figures" / "fig7.png").is_symlink()


_PARTS = st.sampled_from(["a", "b", "link", "..", ".", "keep.txt", "", "/", "x y", "\n"])


@settings(max_examples=60, deadline=None)
@given(rels=st.lists(st.lists(_PARTS, max_size=5).map("/".join), min_size=1, max_size=6))
def test_removing_any_path_never_touches_a_file_outside(rels):
    """Whatever the path (absolute, climbing, through a link), nothing outside ``out`` goes."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        out, elsewhere = root / "out", root / "elsewhere"
        (out / "a" / "b").mkdir(parents=True)
        (elsewhere / "a").mkdir(parents=True)
        for f in (elsewhere / "keep.txt", elsewhere / "a" / "keep.txt", root / "keep.txt"):
            f.write_text("theirs")
        (out / "link").symlink_to(elsewhere)
        (out / "a" / "link").symlink_to(elsewhere / "a")
        for rel in rels:
            for fn in (outdir.remove, outdir.remove_tree):
                try:
                    fn(out, rel)
                except (ConfigError, ValueError):
                    pass
        for f in (elsewhere / "keep.txt", elsewhere / "a" / "keep.txt", root / "keep.txt"):
            assert f.read_text() == "theirs", (rels, f)


def test_prepare_names_a_dangling_link_and_a_file(tmp_path):
    link = tmp_path / "gone"
    link.symlink_to(tmp_path / "missing")
    with pytest.raises(ConfigError, match="is a symbolic link to .*missing, which does not exist"):
        outdir.prepare(str(link))
    (tmp_path / "f").write_text("")
    with pytest.raises(ConfigError, match="exists and is not a folder"):
        outdir.prepare(str(tmp_path / "f"))
    assert outdir.prepare(str(tmp_path / "new" / "deep")).is_dir()


def test_label_keeps_a_path_with_a_newline_on_one_line(tmp_path):
    assert "\n" not in outdir.label(tmp_path / "a\nb") and "\\n" in outdir.label(tmp_path / "a\nb")
    assert outdir.label("results") == "results"


def test_status_marker_incomplete_then_complete(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "gains.toml").write_text("old")
    (out / "runs" / "x").mkdir(parents=True)
    outdir.begin(out, "tune", ["gains.toml"], ["runs/x"])
    assert outdir.read_status(out)["status"] == "incomplete"
    assert not (out / "gains.toml").exists() and not (out / "runs" / "x").exists()
    outdir.finish(out, "tune")
    assert outdir.read_status(out)["status"] == "complete"
