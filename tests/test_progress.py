"""The one progress bar (birotor.progress) of montecarlo, tune, reproduce and validate: a line per
update in a log, one line redrawn on a terminal, nothing with --quiet."""

from __future__ import annotations

import io

from birotor.progress import WIDTH, Progress


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_log_gets_a_line_per_update_with_bar_count_time_and_detail():
    log = io.StringIO()
    bar = Progress(4, stream=log, unit=" runs")
    bar.step("starting")
    bar.advance("first")
    bar.update(4, "all")
    bar.close()
    lines = log.getvalue().splitlines()
    assert len(lines) == 3 and "\r" not in log.getvalue()
    assert lines[0].startswith("[" + "-" * WIDTH + "] 0/4 runs  ") and lines[0].endswith(" s  starting")
    assert lines[1].startswith("[" + "#" * (WIDTH // 4) + "-" * (WIDTH - WIDTH // 4) + "] 1/4 runs")
    assert lines[2].startswith("[" + "#" * WIDTH + "] 4/4 runs") and lines[2].endswith("all")


def test_every_thins_a_log_but_keeps_the_first_and_the_last():
    log = io.StringIO()
    bar = Progress(25, stream=log, every=10)
    for _ in range(25):
        bar.advance()
    counts = [ln.split("] ")[1].split()[0] for ln in log.getvalue().splitlines()]
    assert counts == ["1/25", "10/25", "20/25", "25/25"]


def test_a_terminal_gets_one_line_redrawn_and_ended_at_close():
    term = _Terminal()
    with Progress(2, stream=term, every=10) as bar:
        bar.advance("a much longer label than the next")
        bar.advance("short")
    out = term.getvalue()
    assert out.count("\r") == 2 and out.endswith("\n") and out.count("\n") == 1
    first, second = out.strip("\n").split("\r")[1:]
    assert len(second) == len(first)  # the shorter line blanks what the longer one left
    assert second.rstrip().endswith("short")


def test_disabled_writes_nothing_but_still_counts():
    log = _Terminal()
    with Progress(3, enabled=False, stream=log) as bar:
        bar.step("x")
        bar.advance("y")
        bar.update(2, total=5)
    assert log.getvalue() == "" and (bar.done, bar.total) == (2, 5)
