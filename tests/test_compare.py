"""birotor compare: entrants, paired statistics on synthetic cells, and a small comparison end to
end (every entrant on the same draws; MuJoCo confirming the rigid flights)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from birotor.compare import (
    PATHS,
    check_settings,
    entrants,
    mujoco_check,
    paired,
    reference_of,
    select,
)
from birotor.config import ConfigError


def _cols(status, e2, runs=None):
    n = len(status)
    return {
        "run": np.arange(n) if runs is None else np.asarray(runs),
        "status": np.asarray(status, object),
        "reason": np.asarray(["completed" if s == "ok" else f"why {s}" for s in status], object),
        "int_e_sq": np.asarray(e2, float),
        "int_u1_sq": np.ones(n),
        "int_u2_sq": np.ones(n),
    }


def test_entrants_exist_where_their_gains_are_shipped():
    names = {p: [e.name for e in entrants(p)] for p in PATHS}
    for p in PATHS:  # the paper's, bounded and exact variants of every cascade, and LQR, everywhere
        for c in ("cbfl", "bs", "fl"):
            assert {c, f"{c} bounded", f"{c} exact"} <= set(names[p])
        assert names[p][-1] == "lqr"
    assert not any("tuned" in n or "robust" in n for n in names["eq89"])  # no gains for eq. (89)
    assert {"cbfl tuned", "bs tuned", "fl tuned"} <= set(names["eq90"]) and "cbfl robust" in names["eq91"]
    robust = next(e for e in entrants("eq91") if e.name == "cbfl robust")
    assert robust.sections()["controller"]["name"] == "cbfl" and robust.to_dict()["gains"].endswith(
        "robust/paraboloid-cbfl.toml"
    )


def test_select_and_settings_refuse_in_one_line():
    assert [e.name for e in select(["eq91"], ["lqr", "cbfl"])["eq91"]] == ["cbfl", "lqr"]
    assert select(["eq89", "eq91"], ["cbfl robust"]) == {
        "eq89": [],
        "eq91": select(["eq91"], ["cbfl robust"])["eq91"],
    }
    for args, match in (
        ((["eq92"], None), "unknown path 'eq92'"),
        ((["eq91", "eq91"], None), "twice"),
        ((["eq91"], ["nope"]), "no entrant 'nope'"),
        ((["eq91"], ["lqr", "lqr"]), "twice"),
    ):
        with pytest.raises(ConfigError, match=match):
            select(*args)
    for n, m, match in ((1, 0, "'--n'"), (True, 0, "'--n'"), (10, -1, "'--mujoco'"), (10, 11, "exceeds")):
        with pytest.raises(ConfigError, match=match):
            check_settings(n, m)


def test_paired_differences_and_reference_on_synthetic_cells():
    from birotor.compare import cell_summary

    rng = np.random.default_rng(0)
    n = 400
    e_ref = rng.lognormal(0, 0.3, n)
    ok_ref = rng.random(n) < 0.99
    ok_b = ok_ref & (rng.random(n) < 0.8)  # b fails on a fifth of the draws ref completes
    a = _cols(np.where(ok_ref, "ok", "diverged"), e_ref)
    b = _cols(np.where(ok_b, "ok", "loop_unsolved"), e_ref * 1.5)
    sa, sb = cell_summary(a, 0), cell_summary(b, 0)
    assert reference_of({"a": sa, "b": sb}) == "a"
    assert sb["reasons"][0]["reason"] == "why loop_unsolved" and sb["reasons"][0]["runs"] == int(
        (~ok_b).sum()
    )
    d = paired(b, a, seed=0)
    assert d["only_a"] == 0 and d["only_b"] == int((ok_ref & ~ok_b).sum())
    assert d["success_diff"]["estimate"] == pytest.approx((ok_b.sum() - ok_ref.sum()) / n)
    assert d["success_diff"]["excludes_zero"] and d["mcnemar_p"] < 1e-6
    both = ok_ref & ok_b
    assert d["int_e_sq_diff"]["n"] == int(both.sum())
    assert d["int_e_sq_diff"]["estimate"] == pytest.approx(float(np.median(0.5 * e_ref[both])))
    assert d["int_e_sq_diff"]["excludes_zero"]
    # an identical cell: no difference, nothing real
    same = paired(a, a, seed=0)
    assert same["success_diff"]["estimate"] == 0 and not same["success_diff"]["excludes_zero"]
    assert same["mcnemar_p"] == 1.0
    with pytest.raises(ValueError, match="same runs"):
        paired(a, _cols(["ok"] * n, e_ref, runs=np.arange(1, n + 1)), 0)
    # ties in the Wilson bound: the lower median error wins
    assert (
        reference_of({"a": sa, "c": cell_summary(_cols(np.where(ok_ref, "ok", "nan"), e_ref * 0.5), 0)})
        == "c"
    )


def test_failure_reasons_count_by_kind():
    from birotor.compare import cell_summary, reason_kind

    a = "roll/pitch |phi| = 1.60402 rad exceeds sim.max_tilt = 1.5708 rad at t = 0.042 s"
    b = "roll/pitch |phi| = 1.7 rad exceeds sim.max_tilt = 1.5708 rad at t = 1e-3 s"
    c = "|Phi(u1) - u1| = 45.1 N > controller.loop_tol = 1e-09 N after 30 Newton steps"
    assert reason_kind(a) == reason_kind(b) != reason_kind(c)
    assert "Phi(u1) - u1" in reason_kind(c) and "45.1" not in reason_kind(c)
    cols = _cols(["diverged", "diverged", "loop_unsolved", "ok"], [np.nan, np.nan, np.nan, 1.0])
    cols["reason"] = np.asarray([a, b, c, "completed"], object)
    top = cell_summary(cols, 0)["reasons"]
    assert [(r["runs"], r["reason"]) for r in top] == [(2, a), (1, c)]


def test_mujoco_check_matches_draws_by_run():
    rigid = _cols(["ok", "ok", "diverged", "ok"], [1.0, 2.0, np.nan, 4.0])
    mj = _cols(["ok", "diverged"], [1.0 + 1e-9, np.nan], runs=[0, 2])
    m = mujoco_check(rigid, mj)
    assert m["n"] == 2 and m["same_outcome"] == 1.0 and m["mujoco_success"]["k"] == 1
    assert m["int_e_sq_rel_diff_max"] == pytest.approx(1e-9, rel=1e-3)


#: The small comparison of the end-to-end tests.
SMALL = ["compare", "--paths", "eq91", "--entrants", "cbfl,lqr", "--n", "6", "--mujoco", "2",
         "--duration", "0.3"]


@pytest.fixture(scope="module")
def small_compare(tmp_path_factory):
    """``birotor compare`` on eq. (91), CBFL with the paper's gains and LQR, 6 draws of 0.3 s, 2 of
    them again on MuJoCo."""
    from birotor.cli import main

    out = tmp_path_factory.mktemp("compare")
    code = main([*SMALL, "--out", str(out), "--quiet"])
    assert code == 0
    return out


@pytest.mark.slow  # two entrants compiled for the rigid batch, the nominal flight and MuJoCo (1-4 min)
def test_compare_writes_the_verdict_on_the_same_draws(small_compare):
    import pyarrow.parquet as pq

    out = small_compare
    for name in ("verdict.md", "verdict.csv", "compare.json", "success.png", "paired.png", "run.json"):
        assert (out / name).is_file(), name
    res = json.loads((out / "compare.json").read_text())
    p = res["paths"]["eq91"]
    assert set(p["entrants"]) == {"cbfl", "lqr"}
    assert all(("paired" in r) == (n != p["reference"]) for n, r in p["entrants"].items())
    # each draw flown by every entrant: the same drawn vehicles, run by run
    tables = {
        n: pq.read_table(out / "cells" / "eq91" / n.replace(" ", "-") / "runs.parquet").to_pydict()
        for n in p["entrants"]
    }
    ms = [t["p_m"] for t in tables.values()]
    assert ms[0] == ms[1] and len(set(ms[0])) == 6
    for n, r in p["entrants"].items():
        assert r["success"]["n"] == 6 and r["nominal"]["status"] in ("ok", "saturated")
        mj = r["mujoco"]
        assert mj["n"] == 2 and mj["same_outcome"] == 1.0
        if mj["mujoco_success"]["k"]:  # MuJoCo is the rigid body again, to round-off
            assert mj["int_e_sq_rel_diff_max"] < 1e-6, (n, mj)
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "ok" and run["seed"] == 1_000_003 and len(run["cells"]) == 2
    assert "versions" in run and run["timing"]["total_s"] > 0
    md = (out / "verdict.md").read_text()
    assert "(reference)" in md and "Wilson" in md and "MuJoCo" in md
    for key in ("cells", "rigid_s", "mujoco_s", "nominal_s"):  # where the time went
        assert key in run["timing"]
    assert set(run["timing"]["cells"]) == {"eq91/cbfl", "eq91/lqr"}


@pytest.mark.slow  # the comparison of the test above
def test_compare_resume_reuses_the_cells(small_compare, capsys):
    """A resumed comparison flies nothing again and writes the same verdict."""
    from birotor.cli import main

    before = json.loads((small_compare / "compare.json").read_text())["paths"]
    code = main([*SMALL, "--out", str(small_compare), "--quiet", "--resume"])
    assert code == 0
    after = json.loads((small_compare / "compare.json").read_text())["paths"]
    assert after == before


def test_compare_dry_run_and_refusals(tmp_path, capsys):
    from birotor.cli import main

    assert (
        main(
            [
                "compare",
                "--paths",
                "eq90",
                "--entrants",
                "cbfl",  # (LQR's design linearizes and imports python-control: 17 s)
                "--mujoco",
                "0",
                "--n",
                "10",
                "--out",
                str(tmp_path / "x"),
                "--dry-run",
            ]
        )
        == 0
    )
    rec = json.loads(capsys.readouterr().out)
    assert rec["settings"]["n"] == 10 and rec["cells"][0]["config"]["plant"]["name"] == "rigid"
    assert rec["cells"][0]["config"]["trajectory"]["kind"] == "circle"
    assert not (tmp_path / "x").exists()
    for argv, match in (
        (["--paths", "eq92"], "unknown path"),
        (["--n", "5", "--mujoco", "6"], "exceeds"),
        (["--entrants", "fl robust", "--paths", "eq89"], "no entrant"),
    ):
        assert main(["compare", *argv, "--out", str(tmp_path / "y"), "--dry-run"]) == 2
        err = capsys.readouterr().err
        assert match in err and err.count("\n") == 1, err
