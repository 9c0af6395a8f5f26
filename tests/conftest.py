"""Shared fixtures.

birotor's simulator runs in float64 without touching JAX's global setting; the tests also call
the model's pure functions directly (dynamics, allocation, controllers), which compute in the
precision of their inputs, so the suite turns float64 on globally, as a user calling them from
their own JAX code would (see docs/conventions.md, "Floating point").
"""

from __future__ import annotations

import os
import tempfile

import jax
import numpy as np
import pytest

import birotor
import birotor.figures
from birotor.cache import enable_compile_cache

jax.config.update("jax_enable_x64", True)

# One persistent compilation cache for the whole session: this process and every command the
# tests start (``birotor ...`` in a subprocess, or ``main([...])`` in this one) share compiled
# flights, so a flight compiles once per session (set BIROTOR_CACHE_DIR to keep it between
# sessions).  It never touches the user's own cache (~/.cache/birotor).
os.environ.pop("BIROTOR_NO_CACHE", None)
# Every figure a test writes through birotor.figures.save is checked for defects (labels cut or
# overlapping, legend entries with nothing to see, hidden lines, units in parentheses), in this
# process and in the commands the tests start.
os.environ["BIROTOR_CHECK_FIGURES"] = "1"
birotor.figures.CHECK = True
os.environ.setdefault("BIROTOR_CACHE_DIR", tempfile.mkdtemp(prefix="birotor-test-cache-"))
enable_compile_cache()


@pytest.fixture(scope="session")
def vehicle() -> birotor.Vehicle:
    return birotor.paper_vehicle()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


#: A process that holds a folder's lock as a running ``birotor montecarlo`` does (flock on
#: .birotor.lock with the holder's record), then sleeps: a second writer, without importing
#: birotor (fast).  ``python -c HOLDER path/.birotor.lock``.
HOLDER = """
import fcntl, json, os, sys, time
fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT, 0o644)
fcntl.flock(fd, fcntl.LOCK_EX)
os.write(fd, json.dumps({"command": "montecarlo", "pid": os.getpid(), "host": "h",
                         "started": "now"}).encode())
print("locked", flush=True)
time.sleep(60)
"""


def write(tmp_path, name: str, text: str):
    p = tmp_path / name
    p.write_text(text)
    return p


def assert_table_refused(section: str, table: object, why: str) -> None:
    """``resolve`` refuses a ``[section]`` table with one line naming the table and saying
    ``why``."""
    from birotor.config import ConfigError
    from birotor.experiment import resolve

    with pytest.raises(ConfigError) as e:
        resolve({section: table}, source="run.toml")
    msg = str(e.value)
    assert why in msg and f"run.toml [{section}]" in msg and "\n" not in msg, msg
