"""``birotor tune`` (issue "Each controller at its best"): a parametrisation that keeps every
iterate stable, the objective's gradient against central finite differences, a tuning run that
lowers the objective, and the command line's outputs and refusals."""

from __future__ import annotations

import csv
import dataclasses
import json
import math

import hypothesis.strategies as st
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings

import birotor
from birotor.cli import main
from birotor.config import ConfigError
from birotor.controllers.laws import hurwitz_roots
from birotor.conventions import state_from_array
from birotor.experiment import load_config_file, resolve
from birotor.sensors import key_data
from birotor.sim import float64
from birotor.tune import (
    GainSpace,
    Objective,
    default_horizons,
    make_loss,
    stage_iterations,
    tune,
    tuning_controller,
)


@pytest.mark.parametrize("name", ["cbfl", "fl", "bs"])
def test_gain_space_starts_at_the_controllers_gains(vehicle, name):
    ctrl = birotor.make_controller(name, vehicle)
    space = GainSpace(ctrl)
    back = space.concrete(space.initial())
    for f in ("kp", "kd", "ki", "c", "kp_att", "kd_att", "ki_att"):
        if hasattr(ctrl.gains, f):
            np.testing.assert_allclose(getattr(back.gains, f), getattr(ctrl.gains, f), rtol=1e-13)
    # the traced controller flies the same gains
    traced = space.controller({k: jnp.asarray(v) for k, v in space.initial().items()})
    np.testing.assert_allclose(jax.tree_util.tree_leaves(traced.gains),
                               jax.tree_util.tree_leaves(ctrl.gains), rtol=1e-13)


def test_gain_space_keeps_integral_structure(vehicle):
    ctrl = birotor.make_controller("cbfl", vehicle, {"ki": [0.5, 0.0, 0.0], "kd": [3.0, 2.0, 3.0]})
    space = GainSpace(ctrl)
    g = space.gains({**space.initial(), "ki": np.array([5.0, 5.0, 5.0])})
    assert float(g["ki"][0]) > 0 and float(g["ki"][1]) == 0.0 and float(g["ki"][2]) == 0.0
    np.testing.assert_allclose(space.concrete(space.initial()).gains.ki, (0.5, 0.0, 0.0), rtol=1e-12)


@settings(max_examples=60, deadline=None, database=None, derandomize=True)
@given(st.lists(st.floats(-8, 8), min_size=18, max_size=18))
def test_every_iterate_satisfies_eq61_and_positive_backstepping_gains(vehicle, z):
    """Any coordinates give gains that pass the controllers' own checks: eq. (61) Hurwitz for
    FL loops (with integral action on x), c > 0 for backstepping (eq. 73, 82)."""
    for name, extra in (("cbfl", {"ki": [0.5, 0.0, 0.0], "kd": [3.0, 2.0, 3.0]}), ("bs", {}),
                        ("fl", {})):
        ctrl = birotor.make_controller(name, vehicle, extra)
        space = GainSpace(ctrl)
        init = space.initial()
        flat = np.resize(np.asarray(z), sum(v.size for v in init.values()))
        theta, i = {}, 0
        for k, v in init.items():
            theta[k], i = flat[i:i + v.size], i + v.size
        tuned = space.concrete(theta)  # built and checked as any controller
        g = tuned.gains
        if name == "bs":
            assert all(c > 0 for c in g.c)
            continue
        for ax in range(3):
            roots = hurwitz_roots(g.kp[ax], g.kd[ax], g.ki[ax])
            assert np.all(roots.real < 0)


def test_stage_iterations_share_the_budget():
    assert stage_iterations(default_horizons(50.0), 200) == [100, 60, 40]
    for n in range(1, 30):
        counts = stage_iterations(default_horizons(50.0), n)
        assert sum(counts) == n and counts[-1] >= 1
    assert [h for h, _ in default_horizons(50.0)] == [10.0, 25.0, 50.0]


def _loss(vehicle, horizon=0.4):
    spec = resolve({"controller": {"name": "cbfl"}, "trajectory": {"kind": "paraboloid"},
                    "sim": {"duration": horizon}})
    space = GainSpace(tuning_controller(spec.controller))
    x0 = state_from_array(jnp.asarray(spec.x0, dtype=float))
    losses = make_loss(space, spec.trajectory, spec.sim, Objective(), spec.the_plant, x0,
                       jnp.asarray(key_data(0)), False)
    return space, losses(horizon)


@pytest.mark.slow  # the gradient's compilation (about 2 min)
def test_tune_objective_gradient_matches_central_differences(vehicle):
    """``jax.grad`` of the tuning objective (Table 4 integrals and the penalties) with respect to
    the free coordinates agrees with central differences to 1e-6 relative."""
    with float64():
        space, loss = _loss(vehicle)
        theta = {k: jnp.asarray(v) for k, v in space.initial().items()}
        vg = jax.jit(jax.value_and_grad(loss, has_aux=True))
        (_, _), grad = vg(theta)
        h = 1e-5
        # the four coordinates with the largest gradients (others, such as yaw's in 0.4 s, are
        # below the round-off of a difference quotient)
        flat = sorted(((abs(float(g)), k, i) for k, v in grad.items() for i, g in enumerate(v)),
                      reverse=True)
        for _, name, i in flat[:4]:
            e = jnp.zeros_like(theta[name]).at[i].set(h)
            (up, _), _ = vg({**theta, name: theta[name] + e})
            (dn, _), _ = vg({**theta, name: theta[name] - e})
            fd = (float(up) - float(dn)) / (2 * h)
            g = float(grad[name][i])
            assert abs(g - fd) <= 1e-6 * abs(fd), (name, i, g, fd)


@pytest.mark.slow
def test_tune_lowers_the_objective_and_returns_a_checked_controller(vehicle):
    spec = resolve({"controller": {"name": "cbfl"}, "trajectory": {"kind": "paraboloid"},
                    "sim": {"duration": 0.4}})
    with float64():
        x0 = state_from_array(jnp.asarray(spec.x0, dtype=float))
        seen = []
        res = tune(spec.controller, spec.trajectory, spec.sim, spec.the_plant, x0,
                   jnp.asarray(key_data(0)), iterations=8, schedule=((0.2, 0.5), (0.4, 0.5)),
                   progress=seen.append)
    assert [r["iteration"] for r in seen] == list(range(8))
    assert [s["start"] for s in res.stages][0] == "continued" and len(res.stages) == 2
    assert res.best_cost < res.initial_cost and res.best_iteration >= 5
    assert res.best_cost == min(r["cost"] for r in res.history)
    # the options are the user's again (no thrust floor), the gains plain floats, checked
    assert res.controller.gains.min_thrust == 0.0
    assert all(isinstance(x, float) for x in res.controller.gains.kp)
    assert res.controller.gains != spec.controller.gains


def _cli(args, capsys):
    try:
        code = main(args)
    except SystemExit as exc:  # a usage error, from argparse
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.slow  # the whole tune command (about 100 s); the default suite checks the gradient
def test_cli_tune_writes_gains_history_figure_and_table(tmp_path, capsys):
    """A robust tuning run on two drawn vehicles: ``gains.toml`` is a config for ``simulate``,
    ``history.csv`` has a row per iteration with every gain, ``run.json`` records it all."""
    unc = tmp_path / "u.toml"
    unc.write_text('[parameters.m]\ndist = "normal"\nmean = 5.549\nrel_std = 0.03\n')
    out = tmp_path / "t"
    code, so, err = _cli(["tune", "--controller", "cbfl", "--duration", "0.4", "--horizons", "0.4",
                          "--iterations", "3", "--uncertainty", str(unc), "--batch", "2",
                          "--out", str(out)], capsys)
    assert code in (0, 1), err
    for f in ("gains.toml", "history.csv", "convergence.png", "comparison.csv", "comparison.md",
              "run.json"):
        assert (out / f).is_file(), f
    rows = list(csv.DictReader(open(out / "history.csv")))
    assert len(rows) == 3 and [r["horizon"] for r in rows] == ["0.4"] * 3
    assert {"kp_0", "kd_2", "c_5", "cost", "grad_norm"} <= set(rows[0])
    run = json.loads((out / "run.json").read_text())
    assert run["tuning"]["batch"] == 2 and len(run["result"]["per_flight_cost"]["after"]) == 2
    assert run["result"]["best_cost"] <= run["result"]["initial_cost"]  # never worse than the start
    assert [d["draw"] for d in run["tuning"]["drawn"]] == [0, 1]
    # run.json as a config flies the tuned gains; the start is beside them
    flown = resolve(load_config_file(out / "run.json")).controller.gains.kp
    assert flown == tuple(run["result"]["gains"]["kp"])
    assert run["config_start"]["controller"]["kp"] == [2.0, 2.0, 2.0]
    assert run["status"] in ("ok", "failed") and run["seed"] == 0 and "jax" in run["versions"]
    cfg = load_config_file(out / "gains.toml")
    spec = resolve(cfg)
    assert spec.controller_name == "cbfl"
    assert list(spec.controller.gains.kp) == run["result"]["gains"]["kp"]
    assert "birotor tune" in (out / "gains.toml").read_text().splitlines()[1]


@pytest.mark.parametrize("args, match", [
    (["--batch", "2"], "--batch needs --uncertainty"),
    (["--horizons", "10,5,50"], "must increase"),
    (["--horizons", "10,20"], "whole flight"),
    (["--horizons", "0,50"], "each length"),
    (["--horizons", "a,b"], "comma-separated numbers"),
    (["--plant", "mujoco"], None),
    (["--set", "plant.name=mujoco"], "not written in JAX"),
    (["--iterations", "0"], "--iterations"),
    (["--learning-rate", "-1"], "--learning-rate"),
])
def test_cli_tune_refuses_with_one_line(tmp_path, capsys, args, match):
    code, _, err = _cli(["tune", *args, "--out", str(tmp_path / "x"), "--dry-run"], capsys)
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    if match:
        assert match in err
    assert not (tmp_path / "x").exists()


def test_objective_file_is_checked(tmp_path, capsys):
    p = tmp_path / "o.toml"
    p.write_text("error = 1.0\neffrot = 0.1\n")
    code, _, err = _cli(["tune", "--objective", str(p), "--out", str(tmp_path / "x"), "--dry-run"], capsys)
    assert code == 2 and "effrot" in err and "effort" in err
    p.write_text("error = 0\neffort = 0\n")
    code, _, err = _cli(["tune", "--objective", str(p), "--out", str(tmp_path / "x"), "--dry-run"], capsys)
    assert code == 2 and "both 0" in err
    p.write_text("error = 2.0\nthrust_margin = 0.3\n")
    code, so, err = _cli(["tune", "--objective", str(p), "--out", str(tmp_path / "x"), "--dry-run"], capsys)
    assert code == 0, err
    d = json.loads(so)
    assert d["objective"]["error"] == 2.0 and d["objective"]["thrust_margin"] == 0.3
    assert d["objective"]["effort"] == Objective().effort
    with pytest.raises(ConfigError, match="thrust_margin"):
        Objective(thrust_margin=1.0)
    assert math.isclose(sum(f for _, f in default_horizons(50.0)), 1.0)


def test_a_controller_whose_gains_are_not_data_cannot_be_tuned(vehicle):
    @dataclasses.dataclass(frozen=True)
    class Plain:
        k: float = 1.0

    class Static(birotor.AbstractController):
        gains_class = Plain

        def init(self, state, ref):
            return ()

        def step(self, t, s, ref, cs):
            raise AssertionError("never flown")

    with pytest.raises(ConfigError, match="not data"):
        GainSpace(Static(vehicle, Plain(), 1e-3))


def test_integral_gain_stays_inside_the_routh_hurwitz_bound_at_extreme_coordinates(vehicle):
    ctrl = birotor.make_controller("cbfl", vehicle, {"ki": [0.5, 0.0, 0.0], "kd": [3.0, 2.0, 3.0]})
    space = GainSpace(ctrl)
    for z in (40.0, 1e3):  # sigmoid(z) rounds to 1 in float64
        th = {**space.initial(), "ki": np.array([z, 0.0, 0.0])}
        g = space.gains(th)
        assert float(g["ki"][0]) < float(g["kp"][0]) * float(g["kd"][0])
        space.concrete(th)  # passes eq. (61)


def test_tune_refuses_a_schedule_that_does_not_end_with_the_flight(vehicle):
    spec = resolve({"controller": {"name": "cbfl"}, "sim": {"duration": 1.0}})
    x0 = state_from_array(jnp.zeros(12))
    for kw in ({"schedule": ((0.5, 1.0),)}, {"schedule": ()}, {"schedule": ((1.0, 0.0),)},
               {"iterations": 0}, {"schedule": ((0.0005, 0.5), (1.0, 0.5))}):
        with pytest.raises(ConfigError):
            tune(spec.controller, spec.trajectory, spec.sim, spec.the_plant, x0, jnp.zeros(2), **kw)


def test_memory_of_a_tuning_is_checked_before_compiling(tmp_path, capsys):
    code, _, err = _cli(["tune", "--uncertainty", str(tmp_path / "missing.toml"), "--out",
                         str(tmp_path / "x"), "--dry-run"], capsys)
    assert code == 2
    from birotor.sim import SimConfig
    from birotor.tune import check_tune_memory, stage_config

    with pytest.raises(ConfigError, match="GiB"):
        check_tune_memory(stage_config(SimConfig(duration=50.0), 50.0), 20)
    check_tune_memory(stage_config(SimConfig(duration=50.0), 50.0), 8)


def test_a_recorded_tune_command_line_is_read_by_the_commands_own_flags():
    """``reproduce --retune`` reads the command lines recorded with the shipped gains through
    birotor.tuning.parse_command: the flags and defaults of ``birotor tune``, and a bad line is
    one line naming where it was recorded."""
    from birotor.tuning import parse_command

    args = parse_command(["--controller", "bs", "--trajectory", "circle", "--seed", "3", "--out", "x"], "f")
    assert (args.controller, args.trajectory, args.seed, args.out, args.iterations, args.quiet) \
        == ("bs", "circle", 3, "x", 200, False)
    for argv, what in ((["--out", "x", "--bogus"], "unrecognized arguments: --bogus"),
                       (["--out", "x", "--seed", "-1"], "--seed must be an integer in [0, 2^64), got -1"),
                       (["--out", "x", "--help"], "unrecognized arguments: --help"),
                       ([], "the following arguments are required: --out")):
        with pytest.raises(ConfigError) as exc:
            parse_command(argv, "recorded in g.toml")
        msg = str(exc.value)
        assert "\n" not in msg and msg.startswith("recorded in g.toml is not a valid birotor tune command: ")
        assert what in msg, msg
