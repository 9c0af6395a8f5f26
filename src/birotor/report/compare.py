"""What ``birotor compare`` writes from its verdict (:func:`birotor.compare.verdict`): the tables
(``verdict.md``; ``verdict.csv``, a row per path and entrant with the paired differences) and the
figures (``success.png``: the success rate of every entrant with its Wilson interval, per path;
``paired.png``: the paired differences against each path's reference, with their intervals).
The same writer renders the shipped verdict in ``birotor reproduce``'s ``compare`` item."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any

import numpy as np


def _pct(x: float) -> str:
    return "—" if not math.isfinite(x) else f"{100 * x:.1f}"


def _num(x: float) -> str:
    return "—" if x is None or not math.isfinite(x) else f"{x:.4g}"


def _q(row: dict[str, Any], metric: str, q: str) -> dict[str, float]:
    return row["metrics"][metric]["quantiles"][q]


def _ci(d: dict[str, float]) -> str:
    if not math.isfinite(d["estimate"]):
        return "—"
    if not (math.isfinite(d["low"]) and math.isfinite(d["high"])):
        return _num(d["estimate"])
    return f"{_num(d['estimate'])} [{_num(d['low'])}, {_num(d['high'])}]"


def with_nans(result: dict[str, Any]) -> dict[str, Any]:
    """A verdict read back from JSON, its ``null`` numbers NaN again (strict JSON has no NaN:
    :func:`birotor.experiment.dump_json` writes ``null``); the entrants' descriptions are left
    as they are."""
    def fix(x: Any, key: str = "") -> Any:
        if key == "entrant":
            return x
        if x is None:
            return math.nan
        if isinstance(x, dict):
            return {k: fix(v, k) for k, v in x.items()}
        if isinstance(x, list):
            return [fix(v) for v in x]
        return x
    return {**result, "paths": fix(result["paths"])}


def verdict_rows(result: dict[str, Any]) -> list[dict[str, Any]]:
    """One flat row per (path, entrant): what ``verdict.csv`` holds."""
    rows = []
    for path, p in result["paths"].items():
        for name, r in p["entrants"].items():
            s = r["success"]
            row = {
                "path": path,
                "entrant": name,
                "reference": name == p["reference"],
                "completed": s["k"],
                "flown": s["n"],
                "success": s["rate"],
                "success_low": s["low"],
                "success_high": s["high"],
            }
            for m in ("int_e_sq", "int_u_sq"):
                for q in ("q05", "q50", "q95"):
                    d = _q(r, m, q)
                    row[f"{m}_{q}"], row[f"{m}_{q}_low"], row[f"{m}_{q}_high"] = (
                        d["estimate"],
                        d["low"],
                        d["high"],
                    )
            nom = r["nominal"]
            row.update(
                nominal_status=nom["status"],
                nominal_int_e_sq=nom["int_e_sq"],
                nominal_int_u_sq=nom["int_u_sq"],
            )
            pd = r.get("paired")
            row["success_diff"] = pd["success_diff"]["estimate"] if pd else 0.0
            row["success_diff_low"] = pd["success_diff"]["low"] if pd else math.nan
            row["success_diff_high"] = pd["success_diff"]["high"] if pd else math.nan
            row["mcnemar_p"] = pd["mcnemar_p"] if pd else math.nan
            row["int_e_sq_diff"] = pd["int_e_sq_diff"]["estimate"] if pd else 0.0
            row["int_e_sq_diff_low"] = pd["int_e_sq_diff"]["low"] if pd else math.nan
            row["int_e_sq_diff_high"] = pd["int_e_sq_diff"]["high"] if pd else math.nan
            mj = r.get("mujoco")
            row["mujoco_n"] = mj["n"] if mj else 0
            row["mujoco_same_outcome"] = mj["same_outcome"] if mj else math.nan
            row["mujoco_int_e_sq_rel_diff_max"] = mj["int_e_sq_rel_diff_max"] if mj else math.nan
            row["worst_reason"] = r["reasons"][0]["reason"] if r["reasons"] else ""
            rows.append(row)
    return rows


def verdict_csv(result: dict[str, Any]) -> str:
    rows = verdict_rows(result)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]) if rows else ["path"], lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def verdict_markdown(result: dict[str, Any], title: str) -> str:
    """The verdict as markdown: per path, a table of the entrants (success with its Wilson
    interval; median, 5 % and 95 % of ``int |e|^2`` and the median of ``int u^2`` with bootstrap
    intervals; the nominal flight; the paired difference against the reference), then the
    failure reasons and the MuJoCo check."""
    md = [f"# {title}", ""]
    for path, p in result["paths"].items():
        ref = p["reference"]
        md += [
            f"## {p['description']} ({path})",
            "",
            f"Reference (highest Wilson lower bound of success): **{ref}**. Intervals are 95 %: "
            "Wilson for success, percentile bootstrap for the quantiles (over the completed runs), "
            "paired bootstrap for the differences (on the same draws); **bold** differences are real "
            "(the interval excludes 0).",
            "",
            "| entrant | completed | success [%] (95 % CI) | median int e² [m² s] | 5-95 % int e² | "
            "median int u² [N² s] | nominal int e² | Δ success vs ref [pp] | Δ int e² vs ref (median) |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for name, r in p["entrants"].items():
            s = r["success"]
            e05, e50, e95 = (_q(r, "int_e_sq", q) for q in ("q05", "q50", "q95"))
            u50 = _q(r, "int_u_sq", "q50")
            spread = (f"{_num(e05['estimate'])}-{_num(e95['estimate'])}" if s["k"] else "—")
            nom = r["nominal"]
            nom_txt = _num(nom["int_e_sq"]) if nom["status"] in ("ok", "saturated") else f"{nom['status']}"
            pd = r.get("paired")
            if pd is None:
                ds, de = "(reference)", "(reference)"
            else:
                sd, ed = pd["success_diff"], pd["int_e_sq_diff"]
                ds = (
                    f"{100 * sd['estimate']:+.1f} [{100 * sd['low']:+.1f}, {100 * sd['high']:+.1f}]"
                    if math.isfinite(sd["low"])
                    else "—"
                )
                ds = f"**{ds}**" if sd["excludes_zero"] else ds
                de = (
                    f"{ed['estimate']:+.4g} [{ed['low']:+.4g}, {ed['high']:+.4g}] (n = {ed['n']})"
                    if math.isfinite(ed["low"])
                    else "—"
                )
                de = f"**{de}**" if ed["excludes_zero"] else de
            md.append(
                f"| {name} | {s['k']}/{s['n']} | {_pct(s['rate'])} ({_pct(s['low'])}-{_pct(s['high'])}) | "
                f"{_ci(e50)} | {spread} | {_ci(u50)} | {nom_txt} | "
                f"{ds} | {de} |"
            )
        md += ["", "Most frequent kinds of failure (reasons alike but for their numbers), each with one "
               "example:", ""]
        for name, r in p["entrants"].items():
            if r["reasons"]:
                top = "; ".join(f"{x['runs']}× like \"{x['reason']}\"" for x in r["reasons"])
                md.append(f"- {name}: {top}")
        mj = {n: r["mujoco"] for n, r in p["entrants"].items() if "mujoco" in r}
        if mj:
            md += [
                "",
                "MuJoCo on the first draws (the same draws flown again):",
                "",
                "| entrant | draws | same outcome [%] | MuJoCo success [%] | max rel. diff int e² |",
                "|---|---|---|---|---|",
            ]
            for name, m in mj.items():
                ms = m["mujoco_success"]
                md.append(
                    f"| {name} | {m['n']} | {_pct(m['same_outcome'])} | {_pct(ms['rate'])} | "
                    f"{_num(m['int_e_sq_rel_diff_max'])} |"
                )
        md.append("")
    return "\n".join(md) + "\n"


def _wrap(text: str, fig: Any) -> str:
    """``text`` wrapped to the figure's width (8-point characters: about 15 to the inch)."""
    import textwrap

    return textwrap.fill(text, max(30, int(15 * fig.get_figwidth())))


def save_figures(result: dict[str, Any], out: Path, title: str) -> list[Path]:
    """``success.png`` and ``paired.png`` (one panel per path)."""
    from matplotlib.ticker import MaxNLocator

    from birotor.figures import plt, save

    paths = list(result["paths"])
    figs = []
    n_max = max(len(p["entrants"]) for p in result["paths"].values())
    height = 1.2 + 0.28 * n_max
    fig, axes = plt.subplots(
        1, len(paths), figsize=(4.2 * len(paths), height), squeeze=False, layout="constrained", sharex=True
    )
    for ax, path in zip(axes[0], paths, strict=True):
        p = result["paths"][path]
        names = list(p["entrants"])
        y = np.arange(len(names))[::-1]
        s = [p["entrants"][n]["success"] for n in names]
        rate = np.array([100 * x["rate"] for x in s])
        lo = rate - np.array([100 * x["low"] for x in s])
        hi = np.array([100 * x["high"] for x in s]) - rate
        ax.errorbar(rate, y, xerr=[lo, hi], fmt="o", ms=4, capsize=3, color="C0")
        ref = names.index(p["reference"])
        ax.plot(rate[ref], y[ref], "o", ms=8, mfc="none", color="C3", label="reference")
        ax.set_yticks(y, names, fontsize=8)
        ax.set_xlabel("flights completed [%] (95 % Wilson)")
        ax.set_title(f"{path}: {p['description']}", fontsize=9)
        ax.set_xlim(-3, 103)
        ax.grid(axis="x", alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(_wrap(title, fig), fontsize=8)
    figs += save(fig, out, "success", formats=("png",))
    plt.close(fig)

    fig, axes = plt.subplots(
        2, len(paths), figsize=(4.2 * len(paths), 2 * height), squeeze=False, layout="constrained"
    )
    for j, path in enumerate(paths):
        p = result["paths"][path]
        names = [n for n in p["entrants"] if "paired" in p["entrants"][n]]
        y = np.arange(len(names))[::-1]
        for i, (key, scale, label) in enumerate(
            (
                ("success_diff", 100.0, "Δ completed [percentage points]"),
                ("int_e_sq_diff", 1.0, "Δ int e² [m² s] (median, both completed)"),
            )
        ):
            ax = axes[i][j]
            d = [p["entrants"][n]["paired"][key] for n in names]
            est = np.array([scale * x["estimate"] for x in d])
            lo = np.array([scale * x["low"] for x in d])
            hi = np.array([scale * x["high"] for x in d])
            real = np.array([x["excludes_zero"] for x in d], bool)
            ok = np.isfinite(lo) & np.isfinite(hi)
            for mask, color, lab in (
                (ok & real, "C3", "real (95 % CI excludes 0)"),
                (ok & ~real, "C7", "not resolved"),
            ):
                if mask.any():
                    ax.errorbar(
                        est[mask],
                        y[mask],
                        xerr=[est[mask] - lo[mask], hi[mask] - est[mask]],
                        fmt="o",
                        ms=4,
                        capsize=3,
                        color=color,
                        label=lab,
                    )
            ax.axvline(0.0, color="k", lw=0.8)
            if i == 1 and ok.any() and np.nanmax(np.abs(np.r_[lo[ok], hi[ok]])) > 100.0:
                # differences of several decades (a controller 10^4 m² s worse): symmetric log
                ax.set_xscale("symlog", linthresh=10.0)
                label = label.replace("[m² s]", "[m² s] (symmetric log)")
            else:
                ax.xaxis.set_major_locator(MaxNLocator(nbins=5))
            ax.tick_params(axis="x", labelsize=8)
            ax.set_yticks(y, names, fontsize=8)
            ax.set_xlabel(label, fontsize=8)
            ax.set_title(f"{path}: against {p['reference']}", fontsize=9)
            ax.grid(axis="x", alpha=0.3)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7, loc="best")
    fig.suptitle(_wrap(title + " - paired differences on the same draws", fig), fontsize=8)
    figs += save(fig, out, "paired", formats=("png",))
    plt.close(fig)
    return figs


def write(out: Path, result: dict[str, Any], title: str) -> list[Path]:
    """``verdict.md``, ``verdict.csv`` and the figures into ``out``; the files written."""
    from birotor.files import atomic_write_text

    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "verdict.md", verdict_markdown(result, title))
    atomic_write_text(out / "verdict.csv", verdict_csv(result))
    return [out / "verdict.md", out / "verdict.csv", *save_figures(result, out, title)]


#: The shipped verdict (``compare.json`` of the command recorded in it, without the cells' runs).
SHIPPED = Path(__file__).resolve().parent.parent / "data" / "compare" / "verdict.json"
#: The folder of the reproduction's ``compare`` item.
COMPARE_DIR = "compare"


def load_shipped(path: Path = SHIPPED) -> dict[str, Any]:
    """The shipped verdict; one line if it is missing or not one."""
    import json

    from birotor.config import ConfigError

    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        ok = isinstance(data, dict) and isinstance(data.get("paths"), dict) and "command" in data
    except (OSError, ValueError) as exc:
        raise ConfigError(
            f"compare: the shipped verdict {path.name} cannot be read ({type(exc).__name__}); "
            "reinstall birotor or run 'birotor reproduce --only compare --recompute'"
        ) from None
    if not ok:
        raise ConfigError(f"compare: {path.name} is not a verdict of birotor compare")
    return with_nans(data)


def item(out: Path, recompute: bool = False, progress: Any = None) -> tuple[dict[str, Any], list[Path]]:
    """The ``compare`` item of ``birotor reproduce``: the shipped verdict rendered into
    ``out/compare`` (tables and figures), or, with ``recompute``, the comparison flown again with
    the shipped verdict's settings into that folder (:func:`birotor.compare.compare_into`).
    Returns the report's summary and the files written."""
    from birotor.compare import Settings, compare_into, plan

    folder = out / COMPARE_DIR
    shipped = load_shipped()
    if recompute:
        settings = Settings.from_dict(shipped["settings"])
        cells, record = plan(settings, ["reproduce", "--only", "compare", "--recompute"])
        result = compare_into(folder, settings, cells, record, writer=lambda o, r: write(o, r, r["title"]))
        files = [folder]
    else:
        result = shipped
        files = write(folder, result, result["title"])
    summary = {
        "source": "recomputed by this run (--recompute)"
        if recompute
        else "shipped with birotor (birotor/data/compare/verdict.json)",
        "command": " ".join(shipped["command"]),
        "title": result["title"],
        "timing": result.get("timing", {}),
        "n": result.get("n"),
        "mujoco": result.get("mujoco"),
        "rows": verdict_rows(result),
        "folder": COMPARE_DIR,
    }
    if progress:
        progress("compare: the verdict over uncertainty")
    return summary, files


__all__ = [
    "COMPARE_DIR",
    "SHIPPED",
    "item",
    "load_shipped",
    "save_figures",
    "verdict_csv",
    "verdict_markdown",
    "verdict_rows",
    "write",
]
