"""`birotor reproduce`: items, Table 4 files, the self-contained report, and a browser render."""

from __future__ import annotations

import hashlib
import html
import json
import os
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import pytest

import birotor
from birotor.cli import main
from birotor.experiment import dump_json, resolve
from birotor.report.reproduce import FIGURES, ITEMS, needed_runs, parse_only


@pytest.fixture(scope="module")
def table4_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro")
    assert main(["reproduce", "--only", "table4,fig16", "--out", str(out), "--quiet"]) == 0
    return out


@pytest.fixture(scope="module")
def report_out(tmp_path_factory):
    """A report without flights (the shipped verdict's item), for the report's own checks: a
    report is put together the same way whatever its items (Table 4's is checked, slow, in
    ``test_table4_files``)."""
    out = tmp_path_factory.mktemp("report")
    assert main(["reproduce", "--only", "compare", "--out", str(out), "--quiet"]) == 0
    return out


def test_list(capsys):
    assert main(["reproduce", "--list"]) == 0
    out = capsys.readouterr().out
    for item in ITEMS:
        assert item in out
    assert "Fig. 12" in out and "Table 4" in out


def test_only_parsing():
    assert parse_only(["12", "table4"]) == ["fig12", "table4"]
    assert parse_only(["fig15,fig16"]) == ["fig15", "fig16"]
    assert parse_only(None) == [k for k in ITEMS if k != "exact-paper"]  # opt-in
    assert parse_only(["exact-paper"]) == ["exact-paper"]
    runs = needed_runs(["table4"])
    assert ("paraboloid", "strict", "cbfl") in runs and ("paraboloid", "bounded", "bs") in runs
    assert set(FIGURES) <= set(ITEMS)


def test_only_unknown_item_exits_2(tmp_path, capsys):
    assert main(["reproduce", "--only", "fig99", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown item 'fig99'" in err[0]


@pytest.mark.slow  # the whole reproduction (about 2 min)
def test_table4_files(table4_out):
    md = (table4_out / "table4.md").read_text()
    csv = (table4_out / "table4.csv").read_text().splitlines()
    assert "CBFL: paper" in md and "9231" in md
    assert csv[0].startswith("metric,bs_strict,bs_bounded,bs_paper,bs_rel")
    assert len(csv) == 7  # header + six integrals
    import csv as csv_module

    for row in csv_module.DictReader(csv):
        for c in ("bs", "fl", "cbfl"):
            done = row[f"{c}_strict_status"] in ("ok", "saturated")
            assert (row[f"{c}_rel"] != "") == done, (c, row)
            assert (row[f"{c}_strict_interval_s"] == "0-50") == done, (c, row)
    assert "∫₀⁵⁰" not in md
    assert (table4_out / "manifest.json").exists()
    assert (table4_out / "figures" / "fig16.png").stat().st_size > 10_000
    assert (table4_out / "figures" / "fig16.svg").exists()
    for run in ("paraboloid-strict-cbfl", "paraboloid-bounded-fl"):
        for f in ("timeseries.parquet", "metrics.json", "run.json"):
            assert (table4_out / "runs" / run / f).exists()
    page = (table4_out / "report.html").read_text()
    assert "<h2>Table 4</h2>" in page and "<h2>Discussion</h2>" in page
    assert "0.0095" in page and "singular" in page  # the honest discussion is there


def test_report_is_self_contained(report_out):
    page = (report_out / "report.html").read_text()
    assert page.startswith("<!DOCTYPE html>") and page.rstrip().endswith("</html>")
    assert "<h2 id=compare>" in page and "<h2>Discussion</h2>" in page
    assert "data:image/png;base64," in page
    # no external resource of any kind
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:|//)""", page)
    assert "<script" not in page and "@import" not in page


@pytest.mark.browser
def test_report_renders_in_chromium(report_out, tmp_path):
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        if os.environ.get("BIROTOR_REQUIRE_BROWSER"):  # set by `make test` (and so by CI)
            pytest.fail("chromium is not installed, but BIROTOR_REQUIRE_BROWSER is set")
        pytest.skip("chromium is not installed (`make test` installs Debian's chromium)")
    shot = tmp_path / "shot.png"
    cmd = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", f"--user-data-dir={tmp_path / 'profile'}",
           f"--screenshot={shot}", "--window-size=1200,2400",
           (report_out / "report.html").as_uri()]
    subprocess.run(cmd, check=True, timeout=120, capture_output=True)
    assert shot.stat().st_size > 20_000
    dom = subprocess.run([*cmd[:-3], "--dump-dom", (report_out / "report.html").as_uri()],
                         check=True, timeout=120, capture_output=True, text=True).stdout
    assert "verdict over uncertainty" in dom and "<img" in dom


def test_only_empty_is_an_error(tmp_path, capsys):
    assert main(["reproduce", "--only", "", "--out", str(tmp_path)]) == 2
    assert "no item given" in capsys.readouterr().err


# --- the report escapes every string that reaches it -----------------------------------------

XSS = ("<script>alert(1)</script>", '"><img src=x onerror=alert(1)>')


class _Tags(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict[str, str | None]]] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))


def test_report_escapes_user_strings(tmp_path):
    """Vehicle names, file names, run labels, statuses: only their escaped forms reach the page."""
    from birotor.report.html import write_report

    vehicle = f"my bi-rotor {XSS[0]}{XSS[1]}"
    waypoints = f"path{XSS[1]}{XSS[0]}.csv"
    run = {"failed": False, "status": "ok", "reason": XSS[1], "end_time": 50.0,
           "saturated_steps": 0, "metrics": {"int_e_sq": 1.0, "final_position_error": 0.01}}
    runs = {f"paraboloid-strict-{XSS[0]}": run,
            f"circle-strict-{XSS[1]}": {**run, "failed": True, "status": XSS[0], "end_time": 0.3},
            f"paraboloid-bounded-{XSS[1]}": run}
    configs = {k: {"vehicle": {"name": vehicle, "mass": 1.0},
                   "trajectory": {"kind": "waypoints", "file": waypoints}} for k in runs}
    png = tmp_path / "figures" / f"fig16{XSS[1]}.png"  # a figure file name with markup
    png.parent.mkdir()
    png.write_bytes(b"\x89PNG\r\n\x1a\n")
    summary = {"items": [f"fig16{XSS[0]}"], "runs": runs, "configs": configs,
               "versions": {"birotor": XSS[1], "platform": vehicle}, "elapsed_s": 1.0}
    page = write_report(tmp_path / "report.html", summary, None, {"fig16": [png]}, {}).read_text()

    for x in XSS:
        assert x not in page
        assert html.escape(x) in page  # in the runs table (labels, status, reason)
    # inside the configurations (JSON in <pre>): the vehicle name and the waypoint file name
    assert html.escape(json.dumps(vehicle)) in page
    assert html.escape(json.dumps(waypoints)) in page
    assert html.escape(f"figures/{png.name}") in page
    # and nothing the strings carried became markup
    parser = _Tags()
    parser.feed(page)
    assert {t for t, _ in parser.tags} <= {
        "html", "head", "meta", "title", "style", "body", "h1", "h2", "p", "i", "b", "code",
        "table", "tr", "th", "td", "figure", "img", "figcaption", "pre", "details", "summary"}
    for tag, attrs in parser.tags:
        assert not any(a.startswith("on") for a in attrs), (tag, attrs)
        if tag == "img":
            assert attrs["src"].startswith("data:image/png;base64,")


# --- the output folder: atomic files, a manifest written last, one generation at a time -------


@pytest.fixture
def short_flights(monkeypatch):
    """Flights of 0.3 s, and CBFL alone on the circle, so that a reproduction takes seconds."""
    from birotor.report import reproduce as R

    monkeypatch.setattr(R, "DURATION", 0.3)
    scenarios = dict(R.SCENARIOS)
    scenarios["circle"] = (scenarios["circle"][0], ("cbfl",), scenarios["circle"][2])
    monkeypatch.setattr(R, "SCENARIOS", scenarios)
    return R


def _files(out: Path) -> set[str]:
    return {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}


def _check_manifest(out: Path, items: list[str]) -> dict:
    man = json.loads((out / "manifest.json").read_text())
    assert man["status"] == "complete" and man["items"] == items
    listed = {e["path"] for e in man["files"]}
    for e in man["files"]:
        data = (out / e["path"]).read_bytes()
        assert e["size"] == len(data) and e["sha256"] == hashlib.sha256(data).hexdigest()
    return man | {"listed": listed}


@pytest.mark.slow  # two reproductions (about 35 s)
def test_rerun_leaves_one_generation(short_flights, tmp_path):
    out = tmp_path / "rep"
    assert main(["reproduce", "--only", "fig7", "--out", str(out), "--quiet"]) == 0
    first = _check_manifest(out, ["fig7"])
    assert first["listed"] == _files(out) - {"manifest.json"}
    assert {"figures/fig7.png", "figures/fig7.svg", "report.html", "reproduce.json",
            "runs/cosim-strict-cbfl/run.json"} <= first["listed"]

    (out / "notes.txt").write_text("not ours")  # a file of the user's: kept, not listed
    (out / "figures" / "fig10.png").write_bytes(b"stale")  # e.g. from an older version
    assert main(["reproduce", "--only", "fig12", "--out", str(out), "--quiet"]) == 0
    second = _check_manifest(out, ["fig12"])
    present = _files(out)
    assert second["listed"] == present - {"manifest.json", "notes.txt"}
    assert "notes.txt" in present
    assert not any("fig7" in f or "fig10" in f or "cosim" in f for f in present)
    assert "figures/fig12.png" in present and "runs/circle-strict-cbfl/metrics.json" in present
    assert not [f for f in present if f.endswith(".tmp")]


@pytest.mark.slow  # a reproduction interrupted (about 20 s)
def test_interrupted_run_is_marked_incomplete(short_flights, tmp_path, monkeypatch):
    from birotor import figures

    out = tmp_path / "rep"
    assert main(["reproduce", "--only", "fig7", "--out", str(out), "--quiet"]) == 0
    assert _check_manifest(out, ["fig7"])

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(figures, "save", interrupted)  # after the flight, before any figure
    assert main(["reproduce", "--only", "fig7", "--out", str(out), "--quiet"]) == 130
    man = json.loads((out / "manifest.json").read_text())
    assert man["status"] == "incomplete" and man["files"] == []
    present = _files(out)
    # the earlier generation's outputs are gone, none half written is left
    assert not {"report.html", "reproduce.json", "figures/fig7.png"} & present
    assert not [f for f in present if f.endswith(".tmp")]


def test_atomic_path_leaves_nothing_on_error(tmp_path):
    from birotor.report.reproduce import atomic_path

    target = tmp_path / "a.txt"
    target.write_text("old")
    with pytest.raises(KeyboardInterrupt), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise KeyboardInterrupt
    assert target.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["a.txt"]


@pytest.mark.slow  # about 50 s: the whole validation and an animation
def test_reproduce_validation_and_animation_items(short_flights, tmp_path):
    """The validation (section 5.1-5.2 with MuJoCo instead of ADAMS) and the animation are items
    of the reproduction: their files are in the manifest and the report embeds them."""
    out = tmp_path / "rep"
    assert main(["reproduce", "--only", "validation,animation", "--out", str(out), "--quiet"]) == 0
    man = _check_manifest(out, ["validation", "animation"])
    assert {"animation.mp4", "validation/validation.json", "validation/figures/open-loop.png",
            "validation/runs/paper-table1-cbfl-circle-mujoco/run.json", "runs/circle-strict-cbfl/run.json"} \
        <= man["listed"]
    html = (out / "report.html").read_text()
    assert "id=validation" in html and "data:video/mp4;base64," in html
    assert "rigid vs mujoco" in html and "passes 1 cm" in html
    rep = json.loads((out / "reproduce.json").read_text())
    assert rep["animation"]["frames"] == int(0.3 * 20 / 5) + 1
    # a later generation without them removes them
    assert main(["reproduce", "--only", "fig7", "--out", str(out), "--quiet"]) == 0
    assert not (out / "validation").exists() and not (out / "animation.mp4").exists()


@pytest.fixture
def short_tuned(short_flights, monkeypatch):
    """The tuned item on the paraboloid only, with 4 drawn vehicles."""
    from birotor.report import tuned as T

    monkeypatch.setattr(T, "TUNED_SCENARIOS", ("paraboloid",))
    monkeypatch.setattr(T, "VARIANTS", ("strict", "tuned"))  # the bounded runs: tests of Table 4
    monkeypatch.setattr(T, "SPREAD_RUNS", 4)
    return T


@pytest.mark.slow
def test_reproduce_tuned_item_flies_the_shipped_gains(short_tuned, tmp_path):
    """The "tuned" item: every controller with its paper's gains, bounded, and the tuned gains
    shipped in birotor/data/tuned (each made by the birotor tune command in its header)."""
    T = short_tuned
    out = tmp_path / "rep"
    assert main(["reproduce", "--only", "tuned", "--out", str(out), "--quiet"]) == 0
    man = _check_manifest(out, ["tuned"])
    assert {"tuned.md", "tuned.csv", "figures/tuned.png", "runs/paraboloid-tuned-fl/run.json",
            "runs/paraboloid-strict-bs/run.json"} <= man["listed"]
    rep = json.loads((out / "reproduce.json").read_text())
    rows = rep["tuned"]["rows"]
    assert len(rows) == 6 and {r["variant"] for r in rows} == {"strict", "tuned"}
    assert all(r["spread_runs"] == 4 for r in rows if r["variant"] == "tuned")
    for c in ("cbfl", "bs", "fl"):  # the tuned run flies the shipped gains
        cfg = rep["configs"][f"paraboloid-tuned-{c}"]["controller"]
        shipped = json.loads(dump_json(T.tuned_controller_table("paraboloid", c)))
        assert all(cfg[k] == v for k, v in shipped.items()), (cfg, shipped)
        cmd = T.tune_command("paraboloid", c)
        assert cmd[:2] == ["birotor", "tune"] and c in cmd and "paraboloid" in cmd
    html = (out / "report.html").read_text()
    assert "id=tuned" in html and "birotor tune --controller" in html
    md = (out / "tuned.md").read_text()
    assert md.count("| paraboloid |") == 6


@pytest.mark.parametrize("sc", ["circle", "paraboloid"])
@pytest.mark.parametrize("c", ["cbfl", "bs", "fl"])
def test_shipped_tuned_gains_are_checked_controllers_with_their_command(sc, c):
    """Each shipped gain set builds a checked controller (eq. 61, c > 0) that differs from the
    paper's, and records the birotor tune command that made it and its objective."""
    from birotor.report import tuned as T

    spec = resolve({"controller": {"name": c, **T.tuned_controller_table(sc, c)}})
    assert spec.controller.gains != birotor.make_controller(c, spec.vehicle).gains
    cmd = T.tune_command(sc, c)
    assert cmd[:2] == ["birotor", "tune"] and cmd[cmd.index("--controller") + 1] == c
    assert cmd[cmd.index("--trajectory") + 1] == sc
    assert not Path(cmd[cmd.index("--out") + 1]).is_absolute()  # no machine's path in shipped data
    head = T.gains_file(sc, c).read_text().splitlines()[:3]
    assert "200 iterations" in head[0] and "(start) ->" in head[2]


def test_retune_needs_the_tuned_item(tmp_path, capsys):
    assert main(["reproduce", "--only", "fig7", "--retune", "--out", str(tmp_path / "r")]) == 2
    assert "--only tuned" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_retune_runs_the_recorded_commands_into_the_folder(monkeypatch, tmp_path):
    import birotor.tuning
    from birotor.report import tuned as T

    calls = []
    monkeypatch.setattr(birotor.tuning, "run", lambda args, argv: calls.append((args, argv)) or 0)
    T.retune(tmp_path / "g")
    assert len(calls) == len(T.TUNED_SCENARIOS) * 3
    for args, argv in calls:
        assert argv[0] == "tune" and argv.count("--out") == 1 and argv[-1] == "--quiet"
        assert args.out.startswith(str(tmp_path / "g")) and args.quiet


@pytest.mark.slow
def test_retuned_gains_land_within_tolerance_of_the_shipped(tmp_path):
    """``reproduce --retune`` recomputes the tuned gains: one of them, CBFL on eq. (91), tuned
    again by its recorded command, reaches an objective within 5 % of the shipped one's (the
    same machine gives the same bits; another CPU may take other steps past a cliff)."""
    import re

    from birotor.report import tuned as T

    out = tmp_path
    assert main(T.retune_argv("paraboloid", "cbfl", out)) == 0
    out = out / "paraboloid-cbfl"
    pat = re.compile(r"-> ([0-9.e+-]+)")
    shipped = float(pat.search(T.gains_file("paraboloid", "cbfl").read_text()).group(1))
    again = float(pat.search((out / "gains.toml").read_text()).group(1))
    assert abs(again - shipped) <= 0.05 * shipped


def test_reproduce_compare_item_renders_the_shipped_verdict(report_out):
    """The ``compare`` item renders the shipped verdict (birotor/data/compare/verdict.json, made
    by the command recorded in it) without flying anything: its tables and figures in
    ``compare/`` and a section of the report with every path and entrant of the verdict."""
    import json

    from birotor.report.compare import SHIPPED, load_shipped, verdict_markdown

    shipped = load_shipped()
    assert shipped["command"][:2] == ["birotor", "compare"] and shipped["settings"]["n"] >= 1000
    out = report_out
    for name in ("verdict.md", "verdict.csv", "success.png", "paired.png"):
        assert (out / "compare" / name).is_file(), name
    assert (out / "compare" / "verdict.md").read_text() == verdict_markdown(shipped, shipped["title"])
    html = (out / "report.html").read_text()
    assert "id=compare" in html
    for path, p in shipped["paths"].items():
        for name in p["entrants"]:
            assert f"<td>{name}</td>" in html, (path, name)
    summary = json.loads((out / "reproduce.json").read_text())
    assert summary["compare"]["source"].startswith("shipped") and SHIPPED.is_file()


def test_recompute_needs_the_compare_item(tmp_path, capsys):
    assert main(["reproduce", "--only", "fig7", "--recompute", "--out", str(tmp_path / "r")]) == 2
    assert "--recompute flies the 'compare' item again" in capsys.readouterr().err
