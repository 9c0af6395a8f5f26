"""The import-time check of the JAX and MuJoCo versions (birotor._compat)."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from birotor import _compat

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("found, bad", [
    ({"jax": "0.10.2", "jaxlib": "0.10.2", "mujoco": "4.0.1"}, []),
    ({"jax": "0.8.0", "jaxlib": "0.8.0", "mujoco": "4.0.0"}, []),
    ({"jax": "0.7.2", "jaxlib": "0.8.0", "mujoco": "4.0.0"}, ["jax 0.7.2"]),
    ({"jax": "0.11.0", "jaxlib": "0.11.0.dev20270101", "mujoco": "4.1.0"},
     ["jax 0.11.0", "jaxlib 0.11.0.dev20270101"]),
    ({"jax": "0.10.2", "jaxlib": "0.10.2", "mujoco": "5.0.0"}, ["mujoco 5.0.0"]),
    ({"jax": "0.10.2", "jaxlib": "0.10.2", "mujoco": None}, []),  # MuJoCo is needed by its plant only
])
def test_versions_outside_the_range_are_named(found, bad):
    got = _compat.problems(found)
    assert [p.split(" is installed")[0] for p in got] == bad
    for p in got:
        name = p.split()[0]
        lo, hi = _compat.SUPPORTED[name]
        assert f"supports {name} >= {lo}, < {hi}" in p


def test_the_range_is_the_one_declared_in_pyproject():
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    for name, (lo, hi) in _compat.SUPPORTED.items():
        assert f"{name}>={lo},<{hi}" in deps, (name, deps)


def test_an_incompatible_jax_stops_the_import_with_one_line(tmp_path):
    """A jax 0.3.0 found first on the path (its metadata only): ``import birotor`` ends with one
    line naming the version found and the range, no traceback, a non-zero exit."""
    info = tmp_path / "jax-0.3.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: jax\nVersion: 0.3.0\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT / "src")])}
    env.pop("BIROTOR_ALLOW_VERSIONS", None)
    r = subprocess.run([sys.executable, "-c", "import birotor"], env=env, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode != 0
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.startswith("birotor: error: jax 0.3.0 is installed, birotor supports jax >= 0.8.0")


def test_check_raises_unless_allowed(monkeypatch):
    monkeypatch.setattr(sys, "excepthook", sys.excepthook)  # check() installs its one-line hook
    monkeypatch.setattr(_compat, "problems", lambda: ["jax 0.3.0 is installed, birotor supports ..."])
    monkeypatch.delenv("BIROTOR_ALLOW_VERSIONS", raising=False)
    with pytest.raises(_compat.IncompatibleVersion, match="jax 0.3.0 is installed"):
        _compat.check()
    monkeypatch.setenv("BIROTOR_ALLOW_VERSIONS", "1")
    _compat.check()
