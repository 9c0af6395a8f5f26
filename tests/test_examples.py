"""The example files shipped in ``birotor/data`` (README: "Vehicle file format", "Waypoint CSV
format"): they load, they are complete, and they describe the paper's vehicle."""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
import tomllib

import numpy as np
import pytest

import birotor

DATA = importlib.resources.files("birotor") / "data"
#: Keys a vehicle file may hold besides the Vehicle fields: the aerodynamic data of eq. (12), (19).
AERO = ("cT", "cD", "rho", "A", "R")
#: Vehicle fields the paper does not give (the example sets them explicitly).
NOT_IN_PAPER = ("omega_min", "omega_max", "tilt_max", "name")


@pytest.fixture(scope="module")
def example_vehicle() -> birotor.Vehicle:
    with importlib.resources.as_file(DATA / "example_vehicle.toml") as p:
        return birotor.load_vehicle(p)


@pytest.fixture(scope="module")
def example_waypoints() -> birotor.Waypoints:
    with importlib.resources.as_file(DATA / "example_waypoints.csv") as p:
        return birotor.load_waypoints(p)


def test_example_vehicle_has_every_key():
    keys = set(tomllib.loads((DATA / "example_vehicle.toml").read_text(encoding="utf-8")))
    fields = {f.name for f in dataclasses.fields(birotor.Vehicle)}
    assert keys == fields | set(AERO)


def test_example_vehicle_is_the_paper_vehicle(example_vehicle):
    paper = birotor.paper_vehicle()
    for f in dataclasses.fields(birotor.Vehicle):
        if f.name not in NOT_IN_PAPER:
            assert getattr(example_vehicle, f.name) == getattr(paper, f.name), f.name


def test_example_vehicle_limits_are_finite_and_can_hover(example_vehicle):
    v = example_vehicle
    assert math.isfinite(v.omega_max) and math.isfinite(v.tilt_max)
    assert v.omega_min <= v.hover_rotor_speed <= v.omega_max
    assert v.hover_tilt <= v.tilt_max


def test_example_waypoints(example_waypoints):
    w = example_waypoints
    assert 6 <= len(w.times) <= 10
    assert w.times[0] == 0.0 and 20.0 <= w.times[-1] <= 30.0
    header = (DATA / "example_waypoints.csv").read_text(encoding="utf-8").splitlines()[0]
    assert header == "t,x,y,z,psi"
    start = w.sample(np.asarray(0.0))
    assert np.linalg.norm([float(c) for c in start.p]) < 1.0  # starts near the origin


@pytest.mark.slow  # a flight of its own (about 12 s); the files are checked above without flying
def test_example_flight(example_vehicle, example_waypoints):
    ctrl = birotor.make_controller("cbfl", example_vehicle)
    res = birotor.simulate(ctrl, example_waypoints, birotor.SimConfig(duration=2.0))
    assert res.status_enum() == birotor.Status.OK, res.reason()
    assert str(res.status_enum()) == "ok"
    assert np.all(res.valid) and float(res.end_time) == 2.0
