"""`birotor reproduce`: items, Table 4 files, the self-contained report, and a browser render."""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest

from birotor.cli import main
from birotor.report.reproduce import FIGURES, ITEMS, needed_runs, parse_only


@pytest.fixture(autouse=True)
def _no_cache(monkeypatch):
    monkeypatch.setenv("BIROTOR_NO_CACHE", "1")


@pytest.fixture(scope="module")
def table4_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro")
    assert main(["reproduce", "--only", "table4,fig16", "--out", str(out), "--quiet"]) == 0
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
    assert parse_only(None) == list(ITEMS)
    runs = needed_runs(["table4"])
    assert ("paraboloid", "strict", "cbfl") in runs and ("paraboloid", "bounded", "bs") in runs
    assert set(FIGURES) <= set(ITEMS)


def test_only_unknown_item_exits_2(tmp_path, capsys):
    assert main(["reproduce", "--only", "fig99", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown item 'fig99'" in err[0]


def test_table4_files(table4_out):
    md = (table4_out / "table4.md").read_text()
    csv = (table4_out / "table4.csv").read_text().splitlines()
    assert "CBFL: paper" in md and "9231" in md
    assert csv[0].startswith("metric,bs_strict,bs_bounded,bs_paper,bs_rel")
    assert len(csv) == 7  # header + six integrals
    assert (table4_out / "figures" / "fig16.png").stat().st_size > 10_000
    assert (table4_out / "figures" / "fig16.svg").exists()
    for run in ("paraboloid-strict-cbfl", "paraboloid-bounded-fl"):
        for f in ("timeseries.csv", "metrics.json", "run.json"):
            assert (table4_out / "runs" / run / f).exists()


def test_report_is_self_contained(table4_out):
    page = (table4_out / "report.html").read_text()
    assert page.startswith("<!DOCTYPE html>") and page.rstrip().endswith("</html>")
    assert "<h2>Table 4</h2>" in page and "<h2>Discussion</h2>" in page
    assert "data:image/png;base64," in page
    # no external resource of any kind
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:|//)""", page)
    assert "<script" not in page and "@import" not in page
    assert "0.0095" in page and "singular" in page  # the honest discussion is there


@pytest.mark.browser
def test_report_renders_in_chromium(table4_out, tmp_path):
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("chromium is not installed (.ci/run installs Debian's chromium)")
    shot = tmp_path / "shot.png"
    cmd = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", f"--user-data-dir={tmp_path / 'profile'}",
           f"--screenshot={shot}", "--window-size=1200,2400",
           (table4_out / "report.html").as_uri()]
    subprocess.run(cmd, check=True, timeout=120, capture_output=True)
    assert shot.stat().st_size > 20_000
    dom = subprocess.run([*cmd[:-3], "--dump-dom", (table4_out / "report.html").as_uri()],
                         check=True, timeout=120, capture_output=True, text=True).stdout
    assert "Table 4" in dom and "<img" in dom


def test_only_empty_is_an_error(tmp_path, capsys):
    assert main(["reproduce", "--only", "", "--out", str(tmp_path)]) == 2
    assert "no item given" in capsys.readouterr().err
