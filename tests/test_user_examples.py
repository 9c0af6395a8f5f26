"""The files of ``examples/`` (README: "One flight", "Many flights", "Tuned gains", "Run
config"): each is used by the README as written, each resolves before anything is flown, and
(slow) each flies as written, the walkthrough script included."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from birotor.cli import main

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
README = (ROOT / "README.md").read_text(encoding="utf-8")
FILES = ("run.toml", "my_vehicle.toml", "path.csv", "gusty.toml", "uncertainty.toml", "weights.toml",
         "walkthrough.py", "learn_ppo.py")


def test_every_example_is_used_by_the_readme():
    assert sorted(p.name for p in EXAMPLES.iterdir() if p.is_file()) == sorted(FILES)
    for name in FILES:
        assert f"examples/{name}" in README or (name in ("my_vehicle.toml", "path.csv")
                                                and f'"{name}"' in README), name


def test_readme_run_config_is_examples_run_toml():
    block = re.search(r"```toml\n(seed = 0.*?)```", README, re.S).group(1)
    body = (EXAMPLES / "run.toml").read_text(encoding="utf-8").split("\n", 3)[3]
    assert block == body


@pytest.mark.parametrize("argv", [
    ["simulate", "--config", "examples/run.toml"],
    ["simulate", "--vehicle", "examples/my_vehicle.toml", "--plant", "rigid", "--waypoints",
     "examples/path.csv", "--duration", "28"],
    ["montecarlo", "--n", "500", "--uncertainty", "examples/uncertainty.toml", "--wind",
     "examples/gusty.toml", "--plant", "rigid", "--vehicle", "src/birotor/data/paper_table1_drag.toml"],
    ["tune", "--controller", "bs", "--objective", "examples/weights.toml", "--horizons", "25,50",
     "--iterations", "100"],
    ["tune", "--method", "cmaes", "--controller", "fl", "--uncertainty", "examples/uncertainty.toml"],
])
def test_examples_resolve_as_the_readme_uses_them(argv, monkeypatch, capsys, tmp_path):
    monkeypatch.chdir(ROOT)
    assert main([*argv, "--out", str(tmp_path / "o"), "--dry-run"]) == 0, capsys.readouterr().err
    if argv[0] == "simulate" and argv[2] == "examples/run.toml":
        cfg = json.loads(capsys.readouterr().out)
        assert cfg["vehicle"]["name"] == "my-3kg-birotor" and cfg["vehicle"]["m"] == 3.3
        assert cfg["trajectory"]["kind"] == "waypoints" and cfg["plant"]["name"] == "rigid"


@pytest.mark.slow  # the rigid plant with lags, noise and wind compiled (about 1 min)
def test_run_toml_flies(tmp_path):
    assert main(["simulate", "--config", str(EXAMPLES / "run.toml"), "--duration", "3", "--out",
                 str(tmp_path / "run"), "--quiet"]) == 0


@pytest.mark.slow  # three flights compiled (about 1 min)
def test_walkthrough_runs(tmp_path):
    env = {**os.environ, "BIROTOR_WALKTHROUGH_DURATION": "1", "BIROTOR_WALKTHROUGH_OUT": str(tmp_path)}
    p = subprocess.run([sys.executable, str(EXAMPLES / "walkthrough.py")], capture_output=True, text=True,
                       env=env, timeout=600, cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "m = 2.88 kg: ok" in p.stdout and (tmp_path / "cbfl-circle.png").is_file()
