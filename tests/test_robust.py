"""Robust tuning by CMA-ES (birotor.robust): the search on a problem with a known optimum, resume
equals an uninterrupted search, common random numbers within a generation, held-out draws apart
from the tuning draws, the flight cost, and a short flight whose best gain a scan knows."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import birotor
from birotor.config import ConfigError
from birotor.experiment import resolve
from birotor.montecarlo import load_uncertainty
from birotor.robust import (
    HELDOUT_SEED_OFFSET,
    check_search,
    cma_search,
    fly_candidates,
    generation_horizons,
    heldout_draws,
    mean_cost,
    tuning_draws,
)
from birotor.tune import Objective

EXAMPLE_U = Path(birotor.__file__).parent / "data" / "example_uncertainty.toml"


def _quadratic(centre: np.ndarray):
    calls = []

    def evaluate(xs: np.ndarray, g: int) -> tuple[np.ndarray, float]:
        calls.append(g)
        return np.sum((xs - centre) ** 2 * np.arange(1, xs.shape[1] + 1), axis=1), 1.0
    return evaluate, calls


def test_cma_search_finds_the_optimum_of_a_quadratic():
    centre = np.array([0.7, -1.2, 0.3])
    evaluate, calls = _quadratic(centre)
    state = cma_search(evaluate, np.zeros(3), generations=80, population=8, sigma0=0.5, seed=3)
    np.testing.assert_allclose(state.optimizer.mean, centre, atol=1e-4)
    assert calls == list(range(80)) and len(state.history) == 80
    assert state.best_cost < 1e-7 and np.allclose(state.best, centre, atol=1e-3)
    costs = [h.best_cost for h in state.history]
    assert costs[-1] < costs[0] * 1e-6


def test_resumed_search_equals_the_uninterrupted_one(tmp_path):
    """Stopped after 6 of 12 generations and resumed from its state file: the same candidates,
    costs and final distribution, bit for bit; another search's state is refused."""
    centre = np.array([0.5, 0.5])
    whole = cma_search(_quadratic(centre)[0], np.zeros(2), 12, 6, seed=1)
    path = tmp_path / "state.pickle"
    cma_search(_quadratic(centre)[0], np.zeros(2), 6, 6, seed=1, state_path=path, fingerprint="a")
    evaluate, calls = _quadratic(centre)
    resumed = cma_search(evaluate, np.zeros(2), 12, 6, seed=1, state_path=path, resume=True, fingerprint="a")
    assert calls == list(range(6, 12))  # only the missing generations are flown
    assert np.array_equal(resumed.optimizer.mean, whole.optimizer.mean)
    for a, b in zip(resumed.history, whole.history, strict=True):
        assert np.array_equal(a.costs, b.costs) and np.array_equal(a.best, b.best)
    with pytest.raises(ConfigError, match="holds another tuning") as e:
        cma_search(evaluate, np.zeros(2), 12, 6, seed=1, state_path=path, resume=True, fingerprint="b")
    assert "\n" not in str(e.value)
    path.write_bytes(b"not a pickle")
    with pytest.raises(ConfigError, match="is not a tuning's state"):
        cma_search(evaluate, np.zeros(2), 12, 6, seed=1, state_path=path, resume=True, fingerprint="a")


def test_a_generations_candidates_share_its_draws_and_held_out_draws_are_apart():
    spec = resolve({})
    unc = load_uncertainty(EXAMPLE_U, spec.vehicle)
    g0, g1 = tuning_draws(spec, unc, 0, 4), tuning_draws(spec, unc, 1, 4)
    assert g0.indices == (0, 1, 2, 3) and g1.indices == (4, 5, 6, 7)
    assert tuning_draws(spec, unc, 1, 4).vehicles == g1.vehicles  # the same draws every time
    assert not set(v.m for v in g0.vehicles) & set(v.m for v in g1.vehicles)  # fresh per generation
    held = heldout_draws(spec, unc, 8)
    assert held.seed == spec.seed + HELDOUT_SEED_OFFSET != g0.seed
    tuned = {v.m for g in range(10) for v in tuning_draws(spec, unc, g, 4).vehicles}
    assert not tuned & {v.m for v in held.vehicles}
    assert not any(np.array_equal(k, h) for k in np.concatenate([g0.keys, g1.keys]) for h in held.keys)


def test_generation_horizons_follow_the_gradient_paths_stages():
    from birotor.tune import default_horizons

    hs = generation_horizons(default_horizons(50.0, 1e-3), 20)
    assert hs[0] < hs[-1] == 50.0 and list(hs) == sorted(hs) and len(hs) == 20
    assert hs.count(50.0) == 4  # the last fifth flies the whole flight


def test_mean_cost_counts_only_valid_draws():
    costs = np.array([[1.0, 100.0, 3.0], [2.0, 0.0, 4.0]])
    np.testing.assert_array_equal(mean_cost(costs, np.array([True, False, True])), [2.0, 3.0])
    assert np.all(np.isinf(mean_cost(costs, np.zeros(3, dtype=bool))))


@pytest.mark.slow  # one compiled batch of 2 s flights and its single runs (about 40 s)
def test_candidates_fly_as_one_batch_equal_to_single_runs():
    """fly_candidates: candidate-major, each candidate on each draw as ``simulate`` flies it, and
    the cost of a flight is the objective of its integrals."""
    spec = resolve({"sim": {"duration": 2.0}, "trajectory": {"kind": "hover"},
                    "initial": {"x": 0.3, "z": -0.2}})
    unc = load_uncertainty(EXAMPLE_U, spec.vehicle)
    ds = tuning_draws(spec, unc, 0, 2)
    ctrls = [spec.controller, spec.controller.replace_gains(kp=(1.5, 1.5, 1.5))]
    obj = Objective()
    costs, done, _ = fly_candidates(spec, ctrls, ds, 2.0, obj)
    assert costs.shape == (2, 2) and done.all()
    for p, c in enumerate(ctrls):
        for d in range(2):
            r = birotor.simulate(c, spec.trajectory, dataclasses.replace(spec.sim, series="none"),
                                 spec.the_plant.replace_vehicle(ds.vehicles[d]), np.asarray(spec.x0))
            m = r.metrics
            mg = ds.vehicles[d].m * ds.vehicles[d].g
            want = (obj.error * m["int_e_sq"] + obj.effort * (m["int_u1_sq"] + m["int_u2_sq"]) / mg**2) / 2.0
            assert costs[p, d] == pytest.approx(float(want), rel=1e-10)


@pytest.mark.slow  # 8 generations of 9 x 1 flights of 1.5 s and a scan of 9 gains, one batch (60 s)
def test_cma_finds_the_gain_a_scan_finds_on_a_short_flight():
    """One free number, the scale of FL's position kP, on a 1.5 s recovery from an offset: the
    search ends where a scan of the same cost is lowest (within the scan's step)."""
    spec = resolve({"controller": {"name": "fl"}, "sim": {"duration": 1.5}, "trajectory": {"kind": "hover"},
                    "initial": {"x": 0.5}})
    unc = load_uncertainty(EXAMPLE_U, spec.vehicle)
    ds = tuning_draws(spec, unc, 0, 1)
    kp0 = np.asarray(spec.controller.gains.kp, dtype=float)
    ctrl = lambda x: spec.controller.replace_gains(kp=tuple(float(k) for k in kp0 * math.exp(float(x))))
    obj = Objective(effort=0.0, unallocated=0.0)

    def evaluate(xs: np.ndarray, g: int) -> tuple[np.ndarray, float]:
        costs, done, _ = fly_candidates(spec, [ctrl(x[0]) for x in xs], ds, 1.5, obj)
        return costs[:, 0], float(done.mean())

    grid = np.linspace(-1.0, 1.0, 9)
    scan, _ = evaluate(grid[:, None], 0)
    state = cma_search(evaluate, np.zeros(1), generations=8, population=9, sigma0=0.4, seed=0)
    assert abs(float(state.optimizer.mean[0]) - grid[int(np.argmin(scan))]) <= grid[1] - grid[0]


@pytest.mark.slow  # 2 x 4 generations of 4 x 2 flights of 1 s, one compiled batch (about 40 s)
def test_tune_cmaes_flies_generations_and_resumes_to_the_same_gains(tmp_path):
    """A robust tuning over drawn vehicles: each generation one batch of candidates x draws; its
    result is a checked controller; interrupted after 2 of 4 generations and resumed, it ends
    with the gains of the uninterrupted tuning, bit for bit."""
    from birotor.robust import tune_cmaes

    spec = resolve({"sim": {"duration": 1.0}, "trajectory": {"kind": "hover"}, "initial": {"x": 0.3}})
    unc = load_uncertainty(EXAMPLE_U, spec.vehicle)
    kw = {"population": 4, "draws": 2, "schedule": ((1.0, 1.0),)}
    whole = tune_cmaes(spec, unc, Objective(), generations=4, **kw)
    assert len(whole.state.history) == 4 and all(h.horizon == 1.0 for h in whole.state.history)
    assert all(0.0 <= h.success <= 1.0 and np.isfinite(h.best_cost) for h in whole.state.history)
    assert whole.controller.replace_gains() == whole.controller  # checked, plain-number gains
    path = tmp_path / "state.pickle"

    def stop(gen, state):  # Ctrl-C after the second generation was written
        if gen.index == 1:
            raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        tune_cmaes(spec, unc, Objective(), generations=4, state_path=path, on_generation=stop, **kw)
    with pytest.raises(ConfigError, match="holds another tuning"):  # another population
        tune_cmaes(spec, unc, Objective(), generations=4, state_path=path, resume=True,
                   **{**kw, "population": 6})
    resumed = tune_cmaes(spec, unc, Objective(), generations=4, state_path=path, resume=True, **kw)
    assert resumed.controller.gains == whole.controller.gains
    assert [h.best_cost for h in resumed.state.history] == [h.best_cost for h in whole.state.history]


_ANY = st.one_of(st.integers(-10, 10**6), st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
                 st.none(), st.text(max_size=5))


@settings(deadline=None)
@given(population=_ANY, draws=_ANY, generations=_ANY, sigma0=_ANY)
def test_fuzz_search_settings_are_checked_in_one_line(population, draws, generations, sigma0):
    """Any setting of the search either passes the check or is refused in one line naming it."""
    try:
        check_search(population, draws, generations, sigma0)
    except ConfigError as exc:
        msg = str(exc)
        assert "\n" not in msg and msg.startswith("robust tuning: ")
        assert any(name in msg for name in ("population", "draws", "generations", "sigma0"))
    else:
        assert 2 <= population <= 1024 and 1 <= draws <= 4096 and 0 < sigma0 <= 5


def test_tune_method_cmaes_dry_run_and_refusals(tmp_path, capsys):
    """The command line: --dry-run prints the resolved search (defaults 16 x 16, 40 generations,
    held-out = one batch); flags of one method are refused with the other, in one line."""
    import json

    from birotor.cli import main

    assert main(["tune", "--method", "cmaes", "--dry-run", "--out", str(tmp_path / "t")]) == 0
    full = json.loads(capsys.readouterr().out)
    rec = full["tuning"]
    assert (rec["method"], rec["population"], rec["draws"], rec["generations"], rec["heldout"]) == \
        ("cmaes", 16, 16, 40, 256)
    assert full["config"]["sim"]["trig"] == "fast"  # a generation is a batch, as a study's chunk
    assert main(["tune", "--method", "cmaes", "--set", "sim.trig=xla", "--dry-run", "--out",
                 str(tmp_path / "t")]) == 0
    assert json.loads(capsys.readouterr().out)["config"]["sim"]["trig"] == "xla"
    for argv, why in ((["--population", "8"], "--population: only with --method cmaes"),
                      (["--method", "cmaes", "--batch", "4"], "--batch is the gradient's batch"),
                      (["--method", "cmaes", "--sigma", "9"], "'sigma0' must be a number in (0, 5]")):
        assert main(["tune", *argv, "--dry-run", "--out", str(tmp_path / "t")]) == 2
        err = capsys.readouterr().err
        assert why in err and err.count("\n") == 1
    assert main(["tune", "--method", "cmaes", "--resume", "--generations", "1",
                 "--out", str(tmp_path / "t")]) == 2
    assert "holds no tuning state" in capsys.readouterr().err


def test_tune_start_takes_the_gains_of_a_gains_file(tmp_path, capsys):
    """``--start FILE.toml``: the [controller] table of a gains file replaces the config's (here the
    robust conditions' config, whose plant, actuators and wind stay); a file that is not a gains
    file is refused in one line."""
    import json
    import tomllib

    import birotor
    from birotor.cli import main

    data = Path(birotor.__file__).parent / "data"
    start = data / "tuned" / "paraboloid-fl.toml"
    assert main(["tune", "--method", "cmaes", "--config", str(data / "conditions" / "robust.toml"),
                 "--start", str(start), "--dry-run", "--out", str(tmp_path / "t")]) == 0
    cfg = json.loads(capsys.readouterr().out)["config"]
    want = tomllib.loads(start.read_text())["controller"]
    assert cfg["controller"]["name"] == "fl" and cfg["controller"]["kp"] == want["kp"]
    assert cfg["plant"]["name"] == "rigid" and cfg["actuators"]["servo"] == "second"
    assert main(["tune", "--start", str(data / "paper_table1.toml"), "--dry-run", "--out",
                 str(tmp_path / "t")]) == 2
    err = capsys.readouterr().err
    assert "--start:" in err and "[controller] table alone" in err and err.count("\n") == 1


@pytest.mark.slow  # 3 generations of 4 x 2 flights of 1 s and 8 held-out flights (about 30 s)
def test_tune_method_cmaes_writes_gains_history_heldout_and_resumes(tmp_path, capsys):
    import json
    import tomllib

    from birotor.cli import main

    out = tmp_path / "t"
    argv = ["tune", "--method", "cmaes", "--trajectory", "hover", "--duration", "1", "--set", "initial.x=0.3",
            "--uncertainty", str(EXAMPLE_U), "--population", "4", "--draws", "2", "--generations", "3",
            "--horizons", "1", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    for f in ("gains.toml", "history.csv", "heldout.json", "comparison.md", "convergence.png", "run.json",
              "state.pickle"):
        assert (out / f).is_file(), f
    gains = tomllib.loads((out / "gains.toml").read_text())["controller"]
    held = json.loads((out / "heldout.json").read_text())
    t = held["tuned"]
    assert t["n"] == 8 and 0 <= t["low"] <= t["rate"] <= t["high"]
    assert len((out / "history.csv").read_text().splitlines()) == 4
    assert main([*argv, "--resume"]) == 0  # nothing left to fly: the same gains
    assert tomllib.loads((out / "gains.toml").read_text())["controller"] == gains


def test_shipped_robust_gains_record_their_command_and_verdict_and_load():
    """data/robust/*.toml: a [controller] table usable as --config, whose header records the
    command that made it and its held-out verdict."""
    import tomllib

    files = sorted((Path(birotor.__file__).parent / "data" / "robust").glob("*.toml"))
    assert [f.name for f in files] == ["circle-bs.toml", "circle-cbfl.toml", "paraboloid-bs.toml",
                                       "paraboloid-cbfl.toml",
                                       "paraboloid-fl.toml"]
    from birotor.tune import load_objective

    w = load_objective(Path(birotor.__file__).parent / "data" / "conditions" / "robust-objective.toml")
    assert w.incomplete == 1e5  # a failure costs more than any completed flight (its comment)
    for f in files:
        text = f.read_text()
        assert "# command: birotor tune --method cmaes" in text and "held-out draws (256)" in text
        spec = resolve({"controller": tomllib.loads(text)["controller"]})
        assert spec.controller_name == f.stem.split("-")[1]
