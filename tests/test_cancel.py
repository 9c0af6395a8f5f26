"""Ctrl-C stops a flight within one segment (birotor.sim.api.fly): the compiled loop runs in
segments of about 2**16 run-steps, and KeyboardInterrupt is raised between two of them, when
the computation has ended (no thread is left running XLA, no host callback is needed, and the
persistent compilation cache still stores the flight)."""

from __future__ import annotations

import signal
import threading

import numpy as np
import pytest

import birotor
from birotor.conventions import state_from_array
from birotor.plants import PaperPlant
from birotor.sensors import key_data
from birotor.sim import SimConfig, simulate
from birotor.sim.api import SEGMENT_WORK, compiled_flight, fly, segment_steps
from birotor.sim.settings import float64

CFG = SimConfig(duration=1.2, dt=2e-3, unroll=1, log_every=3)


def test_segments_cover_the_run_in_equal_parts():
    assert segment_steps(SimConfig(duration=1.0), 1) == 1000  # short: one segment
    n = segment_steps(SimConfig(duration=50.0), 1)
    assert n <= SEGMENT_WORK and 50_000 % n == 0  # 50 s: equal parts, no padding
    assert segment_steps(SimConfig(duration=10.0), 256) == 1000  # 1024 steps at least
    odd = SimConfig(duration=1.0, dt=1e-3 / 7, log_every=7)  # 7000 steps, log every 7th
    m = segment_steps(odd, 16)
    assert segment_steps(SimConfig(duration=50.0), 1, cost=4.0) == 12_500  # MuJoCo: 4 parts
    assert m % 7 == 0 and m * -(-7000 // m) >= 7000


@pytest.mark.slow  # flights in segments (about 20 s)
def test_a_run_in_segments_is_the_run_in_one(monkeypatch):
    """Flying in segments (padded at the end) changes no bit: rows, metrics, status."""
    ctrl = birotor.make_controller("cbfl", birotor.paper_vehicle(), dt=CFG.dt)
    ref = birotor.make_reference("circle")
    whole = simulate(ctrl, ref, CFG)
    monkeypatch.setattr("birotor.sim.api.segment_steps", lambda cfg, n, cost: 96)  # 600 = 6 x 96 + 24
    parts = simulate(ctrl, ref, CFG)
    np.testing.assert_array_equal(parts.state, whole.state)
    np.testing.assert_array_equal(parts.info["phi_cmd"], whole.info["phi_cmd"])
    for k in whole.metrics:
        np.testing.assert_array_equal(parts.metrics[k], whole.metrics[k])
    assert parts.reason() == whole.reason() and float(parts.end_time) == float(whole.end_time)


def test_ctrl_c_stops_a_flight_between_two_segments(monkeypatch):
    """SIGINT while a segment runs: KeyboardInterrupt as soon as that segment returns (the next
    one never starts), and the next flight runs normally (in the same segments: the very
    compiled flight that was interrupted)."""
    ctrl = birotor.make_controller("cbfl", birotor.paper_vehicle(), dt=CFG.dt)
    ref = birotor.make_reference("circle")
    with float64():
        fn = compiled_flight(ref, CFG, (), False, False, length=96)
        calls: list[float] = []
        main = threading.main_thread().ident

        def segment(*a):
            calls.append(len(calls))
            if len(calls) == 2:  # while the second segment runs
                signal.pthread_kill(main, signal.SIGINT)
            return fn.segment(*a)

        x0 = state_from_array(np.zeros(12))
        # Python's own SIGINT handler, whatever an earlier test in this process left installed
        previous = signal.signal(signal.SIGINT, signal.default_int_handler)
        try:
            with pytest.raises(KeyboardInterrupt):
                fly(fn._replace(segment=segment), CFG, ctrl, PaperPlant(ctrl.vehicle), x0, key_data(0))
        finally:
            signal.signal(signal.SIGINT, previous)
    assert len(calls) == 2  # CFG has 7 segments of 96 steps
    monkeypatch.setattr("birotor.sim.api.segment_steps", lambda cfg, n, cost: 96)
    misses = compiled_flight.cache_info().misses
    res = simulate(ctrl, ref, CFG)
    assert res.status_enum().name == "OK"
    assert compiled_flight.cache_info().misses == misses  # the flight above, not one more
