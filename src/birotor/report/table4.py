"""Table 4 of the paper: integrals over the paraboloid-hyperbolic flight, ours beside the paper's.

The paper's integrals are over the whole flight, 0-50 s.  A run of ours that stopped early is
integrated over the interval it flew, ``0 - end_time``: its cells say so (``table4.md``: "over
0–0.33 s"; ``table4.csv``: the ``<controller>_<variant>_interval_s`` columns), and no relative
difference to the paper is given for it (``<controller>_rel`` is empty in the CSV).

Also the analytic value of ``int e_x^2 dt`` that the outer loop's linear error dynamics
(eq. 59) allow from rest, which shows that the paper's CBFL ``e_x`` entry cannot be reached
with its own x gains (``docs/errata.md``).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

#: Table 4 as printed: metric -> controller -> value.
PAPER_TABLE4: dict[str, dict[str, float]] = {
    "int_u1_sq": {"bs": 9255.0, "fl": 8892.0, "cbfl": 9231.0},
    "int_u2_sq": {"bs": 1.494e5, "fl": 1.431e5, "cbfl": 1.489e5},
    "int_ex_sq": {"bs": 0.173, "fl": 0.056, "cbfl": 0.0095},
    "int_ey_sq": {"bs": 111.8, "fl": 197.7, "cbfl": 95.22},
    "int_ez_sq": {"bs": 84.09, "fl": 182.0, "cbfl": 95.31},
    "int_e_sq": {"bs": 196.063, "fl": 379.756, "cbfl": 190.5395},
}
#: Row labels; the interval (0-50 s, or shorter for a run that stopped) is given per cell.
LABELS = {
    "int_u1_sq": "∫ u1² dt", "int_u2_sq": "∫ u2² dt", "int_ex_sq": "∫ e_x² dt",
    "int_ey_sq": "∫ e_y² dt", "int_ez_sq": "∫ e_z² dt", "int_e_sq": "∫ e² dt",
}
#: Statuses of a run that flew the whole 50 s (a saturated run completed, with limits active).
COMPLETED = ("ok", "saturated")
CONTROLLER_ORDER = ("bs", "fl", "cbfl")
CONTROLLER_TITLES = {"bs": "Backstepping", "fl": "Feedback linearization", "cbfl": "CBFL"}


def linear_error_integral(kp: float, kd: float, e0: float, v0: float) -> float:
    """``int_0^inf e^2 dt`` for ``e'' + kd e' + kp e = 0`` (eq. 59 without integral action).

    ``= z0^T P z0`` with ``A^T P + P A = -diag(1, 0)``, ``A = [[0, 1], [-kp, -kd]]``; in closed
    form ``e0^2 (kp + kd^2)/(2 kp kd) + e0 v0 / kp + v0^2 / (2 kp kd)``.
    """
    return e0 * e0 * (kp + kd * kd) / (2 * kp * kd) + e0 * v0 / kp + v0 * v0 / (2 * kp * kd)


def rel_diff(ours: float, paper: float) -> float:
    """Relative difference ``(ours - paper) / paper``."""
    return (ours - paper) / paper


def table4_rows(results: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows of Table 4: ``results[variant][controller]`` is a dict with ``metrics`` and ``status``.

    Variants are ``"strict"`` (printed gains, no limits) and optionally ``"bounded"``.  The
    relative difference ``<c>_rel`` is set only where the strict run completed.
    """
    rows = []
    for key, label in LABELS.items():
        row: dict[str, Any] = {"metric": key, "label": label}
        for c in CONTROLLER_ORDER:
            paper = PAPER_TABLE4[key][c]
            row[f"{c}_paper"] = paper
            for variant, runs in results.items():
                if c not in runs:
                    continue
                r = runs[c]
                ours = float(r["metrics"][key])
                row[f"{c}_{variant}"] = ours
                row[f"{c}_{variant}_status"] = r["status"]
                row[f"{c}_{variant}_end"] = float(r["end_time"])
                if variant == "strict" and r["status"] in COMPLETED:
                    row[f"{c}_rel"] = rel_diff(ours, paper)
        rows.append(row)
    return rows


def _fmt(x: float) -> str:
    if not math.isfinite(x):
        return str(x)
    if abs(x) >= 1e4:
        return f"{x:.4g}"
    if abs(x) >= 100:
        return f"{x:.1f}"
    if abs(x) >= 1:
        return f"{x:.2f}"
    return f"{x:.4f}"


def completed(row: dict[str, Any], c: str, variant: str) -> bool:
    """Whether the ``variant`` run of ``c`` flew the whole flight (True where there is none)."""
    return row.get(f"{c}_{variant}_status", "ok") in COMPLETED


def interval_s(row: dict[str, Any], c: str, variant: str) -> str:
    """The interval a cell's integral covers, ``"0-50"`` or ``"0-0.334"`` (seconds; CSV form)."""
    end = row.get(f"{c}_{variant}_end")
    return "" if end is None else f"0-{end:g}"


def status_note(row: dict[str, Any], c: str, variant: str) -> str:
    """What a cell adds to its value: " (sat.)", or the interval and status of a stopped run."""
    st = row.get(f"{c}_{variant}_status", "ok")
    if st in COMPLETED:
        return "" if st == "ok" else " (sat.)"
    return f" (over 0–{row[f'{c}_{variant}_end']:.2f} s only: {st})"


def write_table4(rows: list[dict[str, Any]], out: Path, variants: tuple[str, ...]) -> list[Path]:
    """Write ``table4.md`` and ``table4.csv`` into ``out`` (each atomically); returns their paths.

    CSV columns: per controller, each variant's value, the paper's, the relative difference of
    the strict run (empty unless it completed); then each run's status and the interval its
    integrals cover (``<c>_<variant>_interval_s``, e.g. ``0-50`` or ``0-0.334``).
    """
    from birotor.files import atomic_path, atomic_write_text

    out.mkdir(parents=True, exist_ok=True)
    cols = ["metric"]
    for c in CONTROLLER_ORDER:
        cols += [f"{c}_{v}" for v in variants] + [f"{c}_paper", f"{c}_rel"]
    extra = [f"{c}_{v}_status" for c in CONTROLLER_ORDER for v in variants]
    extra += [f"{c}_{v}_interval_s" for c in CONTROLLER_ORDER for v in variants]
    csv_path, md_path = out / "table4.csv", out / "table4.md"
    with atomic_path(csv_path) as tmp, tmp.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols + extra)
        for r in rows:
            w.writerow([repr(r[k]) if isinstance(r.get(k), float) else r.get(k, "") for k in cols]
                       + [r.get(f"{c}_{v}_status", "") for c in CONTROLLER_ORDER for v in variants]
                       + [interval_s(r, c, v) for c in CONTROLLER_ORDER for v in variants])
    atomic_write_text(md_path, table4_markdown(rows, variants))
    return [md_path, csv_path]


def table4_markdown(rows: list[dict[str, Any]], variants: tuple[str, ...]) -> str:
    """Table 4 as Markdown, one table per controller (so that each fits a page): ours (each
    variant), the paper's and the relative difference; a controller whose run with the paper's
    gains stopped has no difference column, and a line below its table says why."""
    lines: list[str] = []
    for c in CONTROLLER_ORDER:
        t = CONTROLLER_TITLES[c]
        with_diff = any(r.get(f"{c}_rel") is not None for r in rows)
        head = ["Integral", *(f"{t}: ours" + ("" if v == "strict" else f" ({v})") for v in variants),
                f"{t}: paper", *([f"{t}: diff"] if with_diff else [])]
        lines += [f"### {t}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in rows:
            cells = [r["label"]]
            for v in variants:
                val = r.get(f"{c}_{v}")
                cells.append("—" if val is None else _fmt(val) + status_note(r, c, v))
            cells.append(_fmt(r[f"{c}_paper"]))
            if with_diff:
                rel = r.get(f"{c}_rel")
                cells.append("—" if rel is None else f"{100 * rel:+.1f} %")
            lines.append("| " + " | ".join(cells) + " |")
        if not with_diff:
            lines += ["", f"No difference to the paper for {t}: with the paper's gains the run stopped "
                      "early (its cells give the interval flown and the status)."]
        lines.append("")
    notes = [
        "",
        "*ours*: this package, the paper's gains (Table 2/3), exact model, from rest at the origin, "
        "50 s at 1 kHz. Integrals are over 0–50 s, as the paper's, except for a run that stopped "
        "early: its cells give the shorter interval it flew (\"over 0–0.33 s only\") and its status. "
        "*diff*: (ours - paper)/paper, shown only for runs that completed.",
    ]
    if "bounded" in variants:
        notes.append("*bounded*: the same gains with roll/pitch commands limited to 0.5 rad and a "
                     "thrust floor u_z >= 0.2 m g (not in the paper).")
    return "\n".join(lines + notes) + "\n"


def ex_bound_text(kp: float, kd: float, v0: float) -> tuple[float, str]:
    """The linear-dynamics value of ``int e_x^2`` from rest and a sentence about it."""
    J = linear_error_integral(kp, kd, 0.0, v0)
    return J, (
        f"With kP = {kp:g}, kD = {kd:g} the x error obeys e'' + {kd:g} e' + {kp:g} e = 0 once "
        f"the attitude tracks its command; from rest, e(0) = 0 and e'(0) = {v0:g} m/s, so "
        f"int e_x^2 dt = v0^2/(2 kP kD) = {J:.4f} m^2 s, about "
        f"{J / PAPER_TABLE4['int_ex_sq']['cbfl']:.0f} times the paper's CBFL entry (0.0095)."
    )
