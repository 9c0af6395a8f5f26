"""`birotor reproduce --only exact`: every controller variant on the exact physics, from the
level start and from the hover trim (birotor.report.exact)."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from birotor.cli import main
from birotor.conventions import StateIndex
from birotor.report import exact as E
from birotor.report.items import BOUNDED, ITEMS
from birotor.sim import Status


def test_the_matrix_covers_every_variant_plant_path_and_start():
    """The variants of the issue: the paper's gains, bounded, the exact inversion (and bounded),
    for each cascade controller, LQR, and the tuned gains on the paths that have them; on the
    paper's model and the rigid body for eq. (89)-(91), on MuJoCo for eq. (89)."""
    assert "exact" in ITEMS
    for c in ("cbfl", "bs", "fl"):
        assert E.VARIANTS[c] == E.Variant(c, {})
        assert E.VARIANTS[f"{c} bounded"] == E.Variant(c, BOUNDED)
        assert E.VARIANTS[f"{c} exact"] == E.Variant(c, {"model": "exact"})
        assert E.VARIANTS[f"{c} exact bounded"] == E.Variant(c, {"model": "exact", **BOUNDED})
        assert E.VARIANTS[f"{c} tuned"] == E.Variant(c, {}, tuned=True)
    assert E.VARIANTS["lqr"] == E.Variant("lqr", {})
    assert E.STARTS == ("rest-level", "trim")
    g = E.groups()
    assert len(g) == len(set(g))
    for p in ("paper", "rigid"):
        assert {sc for q, sc, _ in g if q == p} == {"cosim", "circle", "paraboloid"}
        assert E.PLANTS[p][1] is None  # the reproduction's 50 s
    assert {sc for q, sc, _ in g if q == "mujoco"} == {"cosim"} and E.PLANTS["mujoco"][1] == 10.0
    tuned = {(q, sc) for q, sc, v in g if E.VARIANTS[v].tuned}
    assert {sc for _, sc in tuned} == {"circle", "paraboloid"}  # eq. (89) has no tuned gains
    assert len(g) == 2 * (13 + 16 + 16) + 13


def test_a_variant_is_one_line_of_the_table():
    """A new option of the controllers is flown by adding one entry to VARIANTS."""
    table = E.controller_table("circle", E.Variant("cbfl", {"model": "exact", "loop_tol": 1e-10}))
    assert table == {"name": "cbfl", "model": "exact", "loop_tol": 1e-10}
    spec = E.group_spec("rigid", "cosim", E.Variant("cbfl", {"loop_tol": 1e-10}), 0.01)
    assert spec.controller.gains.loop_tol == 1e-10 and spec.the_plant.name == "rigid"
    tuned = E.controller_table("paraboloid", E.Variant("bs", {"model": "exact"}, tuned=True))
    assert tuned["model"] == "exact" and len(tuned["c"]) == 12  # the tuned gains beside it


def test_the_trim_start_is_the_hover_trim_of_the_plant(vehicle):
    from birotor.trim import trim

    spec = E.group_spec("rigid", "cosim", E.VARIANTS["cbfl"], 0.01)
    assert np.all(E.start_state(spec, "rest-level") == 0.0)
    x = E.start_state(spec, "trim")
    assert np.array_equal(x, np.asarray(trim(spec.the_plant).state))
    assert x[StateIndex.THETA] == pytest.approx(-0.24437465818, abs=1e-10)  # -14.0 deg


@pytest.fixture
def short_exact(monkeypatch):
    """The item on the rigid plant, eq. (89) only, two variants, 0.3 s, in this process."""
    from birotor.report import reproduce as R

    monkeypatch.setattr(R, "DURATION", 0.3)
    monkeypatch.setattr(E, "PLANTS", {"rigid": (("cosim",), None)})
    monkeypatch.setattr(E, "VARIANTS", {"cbfl exact": E.VARIANTS["cbfl exact"], "bs": E.VARIANTS["bs"]})
    return R


@pytest.mark.slow  # the exact item (about 26 s)
def test_exact_item_writes_its_table_report_section_and_manifest(short_exact, tmp_path):
    """The table has a row per plant, path, variant and start with the columns of
    :data:`COLUMNS`; BS with Table 2's gains ends within 0.3 s on the rigid body from both
    starts (the loop unsolved, reason given), CBFL with the exact inversion flies; no valid row
    of any run has a loop residual above the controller's loop_tol."""
    out = tmp_path / "rep"
    assert main(["reproduce", "--only", "exact", "--out", str(out), "--quiet"]) == 0
    man = json.loads((out / "manifest.json").read_text())
    assert man["status"] == "complete" and {"exact.md", "exact.csv"} <= {e["path"] for e in man["files"]}
    with (out / "exact.csv").open(encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == E.COLUMNS
    assert [(r["variant"], r["start"]) for r in rows] == [
        ("cbfl exact", "rest-level"), ("cbfl exact", "trim"), ("bs", "rest-level"), ("bs", "trim")]
    assert {r["plant"] for r in rows} == {"rigid"} and {r["scenario"] for r in rows} == {"cosim"}
    for r in rows:
        assert float(r["duration"]) == 0.3 and json.loads(r["options"]) == E.VARIANTS[r["variant"]].params
        done = r["variant"] == "cbfl exact"
        assert r["status"] == ("ok" if done else "loop_unsolved") and r["completed"] == str(done), r
        assert (float(r["end_time"]) == 0.3) == done
        assert (r["reason"] == "completed") == done and ("loop_tol = 1e-09 N" in r["reason"]) != done
        for k, _ in E.QUANTITIES:
            assert math.isfinite(float(r[k])), (k, r)
        assert float(r["loop_tol"]) == 1e-9 and float(r["max_loop_residual"]) <= float(r["loop_tol"])
    rep = json.loads((out / "reproduce.json").read_text())
    assert rep["exact"]["loop_residual_violations"] == 0 and len(rep["exact"]["rows"]) == 4
    assert rep["exact"]["plants"] == {"rigid": {"scenarios": ["cosim"], "duration": 0.3}}
    assert any("exact rigid body (rigid), eq. (89)" in v for v in rep["exact"]["verdict"])
    md = (out / "exact.md").read_text()
    assert "## On the exact rigid body (`rigid`), 0.3 s" in md and md.count("| eq. (89) |") == 4
    assert "loop_unsolved at 0.28" in md
    page = (out / "report.html").read_text()
    assert "id=exact" in page and "plant <code>paper</code>" in page
    assert {"exact.md", "exact.csv"} <= set(short_exact.TOP_FILES)  # a later generation removes them


def test_loop_residual_violations_names_the_rows_above_loop_tol():
    base = {"loop_tol": 1e-9, "max_loop_residual": 1e-12}
    rows = [base, {**base, "max_loop_residual": 2e-9}, {"loop_tol": math.nan, "max_loop_residual": math.nan},
            {**base, "max_loop_residual": math.nan}]
    assert E.loop_residual_violations(rows) == [rows[1]]


@pytest.mark.slow  # about 90 s: 6 compiled flights of 50 s
def test_loop_residual_is_bounded_on_every_shipped_path_on_the_rigid_body():
    """CBFL with the paper's and with the exact inversion, 50 s of eq. (89), (90), (91) on the
    rigid body from both starts: every valid step solved the algebraic loop to loop_tol (a step
    that does not ends the run as loop_unsolved), and the exact variant completes all six."""
    variants = {k: E.VARIANTS[k] for k in ("cbfl", "cbfl exact")}
    rows = E.fly(50.0, plants={"rigid": (("cosim", "circle", "paraboloid"), None)}, variants=variants)
    assert len(rows) == 12 and not E.loop_residual_violations(rows)
    for r in rows:
        assert r["max_loop_residual"] <= 1e-9, r
        if r["variant"] == "cbfl exact":
            assert r["status"] == str(Status.OK) and r["final_position_error"] < 0.05, r
