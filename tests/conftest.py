"""Shared fixtures.  Importing birotor.simulate enables float64 in JAX."""

from __future__ import annotations

import numpy as np
import pytest

import birotor
import birotor.simulate  # noqa: F401  (x64)


@pytest.fixture(scope="session")
def vehicle() -> birotor.Vehicle:
    return birotor.paper_vehicle()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


def write(tmp_path, name: str, text: str):
    p = tmp_path / name
    p.write_text(text)
    return p
