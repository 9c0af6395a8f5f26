"""The package's layers (pyproject.toml, [tool.importlinter]): no module imports from a layer
above its own, so there is no import cycle between layers; no import is exempted from it."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]


def test_import_layers_hold():
    exe = shutil.which("lint-imports", path=str(Path(sys.executable).parent))
    if exe is None:
        pytest.fail("import-linter is a test dependency (pip install -e '.[test]')")
    p = subprocess.run([exe, "--no-cache"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, (p.stdout + p.stderr)[-3000:]
    assert "1 kept, 0 broken" in p.stdout
    assert "ignored" not in p.stdout, p.stdout[-3000:]
