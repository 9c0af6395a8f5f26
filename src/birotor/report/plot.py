"""``birotor plot``: a figure of what a command wrote (:mod:`birotor.rundata`).

- **runs** (one or more run folders, overlaid, a colour each): position against the reference,
  the position error, Euler angles, Euler rates, virtual inputs, rotor speeds and tilts (the
  allocation's commands, and beside them, bold, the actuators' actual values where the
  ``[actuators]`` table gave them dynamics), the end of each run marked with its status, the
  title naming each run's status, reason and ``int_e_sq``;
- **a study** (``birotor montecarlo``): the error envelope (median and quantile bands, log scale)
  and the histograms of its metrics;
- **a tuning** (``birotor tune``): its convergence (best and median cost, success fraction).

Angles are drawn in degrees (labels only, the documented exception to "radians everywhere").
"""

from __future__ import annotations

import math
import textwrap
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from birotor.config import ConfigError, file_label  # noqa: E402
from birotor.figures import DPI, checked  # noqa: E402
from birotor.files import atomic_path  # noqa: E402
from birotor.report.montecarlo_figures import hist_panel  # noqa: E402
from birotor.rundata import Run, Study, Tuning, folder_kind, load_run, load_study, load_tuning  # noqa: E402

#: Most run folders overlaid in one figure (a colour each, from matplotlib's cycle of 10).
MAX_RUNS = 10
#: Formats of ``--out`` (by its suffix).
FORMATS = (".png", ".svg", ".pdf")
#: The metric columns of a study drawn as histograms.
STUDY_METRICS = ("int_e_sq", "int_u1_sq", "int_u2_sq", "rms_position_error", "final_position_error",
                 "end_time", "saturated_fraction")



def _end_marks(ax: Any, runs: Sequence[Run], colours: Sequence[str]) -> None:
    """A vertical line where each run that failed ended."""
    for r, c in zip(runs, colours, strict=True):
        if r.metrics.get("failed"):
            ax.axvline(r.end_time, color=c, ls=":", lw=1.0)


def _names(runs: Sequence[Run]) -> list[str]:
    """A legend name per run: its label, with the folder's name where labels repeat."""
    labels = [r.label for r in runs]
    return [f"{lab} [{r.path.name}]" if labels.count(lab) > 1 else lab
            for lab, r in zip(labels, runs, strict=True)]


def plot_runs(runs: Sequence[Run]) -> Any:
    """The figure of one or more runs (module docstring); runs without a time series are refused
    (one line naming the folder)."""
    for r in runs:
        if r.timeseries is None:
            why = r.record.get("timeseries", "sim.series was not 'full'")
            raise ConfigError(f"run folder {file_label(r.path)}: has no time series to plot ({why})")
    colours = [f"C{i}" for i in range(len(runs))]
    names = _names(runs)
    lagged = False
    fig, axes = plt.subplots(4, 2, figsize=(11.0, 11.5), sharex=True, layout="constrained")
    (ax_p, ax_e), (ax_a, ax_w), (ax_u12, ax_u34), (ax_o, ax_t) = axes
    deg = 180.0 / math.pi
    for r, c, name in zip(runs, colours, names, strict=True):
        d = r.timeseries
        t = d["t"].to_numpy()
        for k, (q, ls) in enumerate((("x", "-"), ("y", "--"), ("z", "-."))):
            ax_p.plot(t, d[q], color=c, ls=ls, lw=1.2, label=f"{q}" if r is runs[0] else None)
            if r is runs[0]:
                ax_p.plot(t, d[f"{q}_ref"], color="k", ls=ls, lw=0.8, alpha=0.6,
                          label=f"{q} reference" if k == 0 else None)
        e = np.sqrt(sum((d[q] - d[f"{q}_ref"]) ** 2 for q in ("x", "y", "z")))
        ax_e.semilogy(t, np.maximum(e.to_numpy(), 1e-9), color=c, lw=1.2, label=name)
        for q, ls in (("phi", "-"), ("theta", "--"), ("psi", "-.")):
            ax_a.plot(t, deg * d[q], color=c, ls=ls, lw=1.0)
            ax_w.plot(t, deg * d[f"{q}_dot"], color=c, ls=ls, lw=1.0)
        ax_u12.plot(t, d["u1"], color=c, ls="-", lw=1.0)
        ax_u12.plot(t, d["u2"], color=c, ls="--", lw=1.0)
        ax_u34.plot(t, d["u3"], color=c, ls="-", lw=1.0)
        ax_u34.plot(t, d["u4"], color=c, ls="--", lw=1.0)
        lag = _lags(d)
        for ax, q, scale in ((ax_o, "omega", 1.0), (ax_t, "tilt", deg)):
            for j, ls in ((1, "-"), (2, "--")):
                cmd = scale * d[f"{q}{j}"].to_numpy()
                # commands faint where the actual values differ from them (drawn bold over them)
                ax.plot(t, cmd, color=c, ls=ls, lw=0.8 if lag else 1.0, alpha=0.45 if lag else 1.0)
                if lag:
                    ax.plot(t, scale * d[f"{q}{j}_actual"].to_numpy(), color=c, ls=ls, lw=1.4)
        lagged = lagged or lag
    for ax in axes.flat:
        _end_marks(ax, runs, colours)
        ax.grid(True, alpha=0.3)
    ax_p.set_ylabel("position [m]")
    ax_e.set_ylabel("|p - p_ref| [m]")
    ax_a.set_ylabel("φ (—), θ (--), ψ (-.) [deg]")
    ax_w.set_ylabel("φ', θ', ψ' [deg/s]")
    ax_u12.set_ylabel("u₁ (—), u₂ (--) [N]")
    ax_u34.set_ylabel("u₃ (—), u₄ (--) [N m]")
    ax_o.set_ylabel("ω₁ (—), ω₂ (--) [rad/s]")
    ax_t.set_ylabel("tilt₁ (—), tilt₂ (--) [deg]")
    if lagged:
        for ax in (ax_o, ax_t):
            ax.set_title("faint: commanded; bold: actual (actuator dynamics)", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    # line styles of the position panel in its own legend; the runs in the error panel's
    ax_p.legend(loc="best", fontsize=8, ncol=2)
    ax_e.legend(loc="best", fontsize=8)
    fig.suptitle("\n".join(_run_title(r, n) for r, n in zip(runs, names, strict=True)), fontsize=9)
    return fig


def _lags(d: Any) -> bool:
    """Whether the time series logs actual actuator values that differ from the commands (a
    run with actuator dynamics; older folders and ideal actuators: no)."""
    from birotor.conventions import ACTUAL_NAMES, ACTUATOR_NAMES

    if not all(n in d.columns for n in ACTUAL_NAMES):
        return False
    return any(not np.array_equal(d[a].to_numpy(), d[c].to_numpy())
               for a, c in zip(ACTUAL_NAMES, ACTUATOR_NAMES, strict=True))


def _run_title(r: Run, name: str) -> str:
    m = r.metrics
    e2 = m.get("int_e_sq")
    text = f"{name}: {r.status} at t = {r.end_time:g} s ({r.reason})"
    if isinstance(e2, (int, float)):
        text += f", ∫|e|² = {e2:.4g} m² s"
    osc = m.get("oscillation")
    if isinstance(osc, dict) and osc.get("oscillating"):
        text += f", oscillating ±{osc['amplitude_m']:.2g} m, period {osc['period_s']:.2g} s"
    st = m.get("settling_time_s")
    if isinstance(st, (int, float)):
        text += f", settles in {st:.3g} s"
    return textwrap.shorten(text, 170, placeholder=" ...")


def plot_study(study: Study) -> Any:
    """The error envelope (from ``series.npz``, where written) and the metric histograms."""
    cols = [k for k in STUDY_METRICS if k in study.runs.columns]
    err = np.asarray(study.series.get("error", np.zeros((0, 0))), dtype=float)
    env = err.ndim == 2 and err.shape[0] > 0 and "t" in study.series
    n_hist = len(cols)
    rows = (n_hist + 2) // 3 + (1 if env else 0)
    fig = plt.figure(figsize=(11.0, 3.0 * rows + 0.6), layout="constrained")
    grid = fig.add_gridspec(rows, 3)
    r0 = 0
    if env:
        ax = fig.add_subplot(grid[0, :])
        t = np.asarray(study.series["t"], dtype=float)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns: every run had ended
            q = np.nanpercentile(err, [5.0, 25.0, 50.0, 75.0, 95.0], axis=0)
        floor = lambda a: np.maximum(a, 1e-6)
        ax.fill_between(t, floor(q[0]), floor(q[4]), color="C0", alpha=0.2, lw=0, label="5-95 %")
        ax.fill_between(t, floor(q[1]), floor(q[3]), color="C0", alpha=0.4, lw=0, label="25-75 %")
        ax.semilogy(t, floor(q[2]), color="C0", lw=1.4, label="median")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("|p - p_ref| [m]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        ax.set_title(f"position error of the {err.shape[0]} runs whose series were kept (log scale)",
                     fontsize=9)
        r0 = 1
    ok = study.runs["status"].isin(["ok", "saturated"]).to_numpy() if "status" in study.runs else None
    for k, key in enumerate(cols):
        ax = fig.add_subplot(grid[r0 + k // 3, k % 3])
        v = study.runs[key].to_numpy(dtype=float)
        v = v[np.isfinite(v) & (ok if ok is not None else True)]
        hist_panel(ax, v, key)
    n = len(study.runs)
    k_ok = int(np.sum(ok)) if ok is not None else n
    fig.suptitle(f"{study.label}: {n} runs, {k_ok} completed (histograms: the completed runs)", fontsize=10)
    return fig


def plot_tuning(t: Tuning) -> Any:
    """Convergence: the cost per iteration (gradient) or the best and median cost and the
    success fraction per generation (CMA-ES)."""
    h = t.history
    fig, ax = plt.subplots(figsize=(8.0, 4.5), layout="constrained")
    if t.method == "cmaes":
        g = h["generation"].to_numpy()
        ax.semilogy(g, h["best_cost"], ".-", color="C0", label="best of the generation")
        ax.semilogy(g, h["median_cost"], ".-", color="C1", alpha=0.7, label="median of the generation")
        ax.set_xlabel("generation")
        ax2 = ax.twinx()
        ax2.plot(g, 100 * h["success"], color="C2", lw=1.0, label="completed flights")
        ax2.set_ylabel("completed flights [%]")
        ax2.set_ylim(0, 105)
        if "horizon" in h.columns:  # where the flight length changes (a cost per second again)
            hz = h["horizon"].to_numpy(dtype=float)
            for k in np.flatnonzero(np.diff(hz) != 0) + 1:
                ax.axvline(g[k] - 0.5, color="grey", ls=":", lw=1.0)
                ax.text(g[k] - 0.4, 0.98, f"{hz[k]:g} s flights", transform=ax.get_xaxis_transform(),
                        fontsize=7, va="top", color="grey")
        lines = ax.get_lines() + ax2.get_lines()
        ax.legend(lines, [ln.get_label() for ln in lines], loc="best", fontsize=8)
    else:
        x = h[h.columns[0]].to_numpy()
        cost = next((c for c in ("objective", "cost", "loss") if c in h.columns), h.columns[1])
        ax.semilogy(x, h[cost], ".-", ms=3, color="C0", label=cost)
        ax.set_xlabel(h.columns[0])
        ax.legend(loc="best", fontsize=8)
    ax.set_ylabel("cost [-]")
    ax.grid(True, which="both", alpha=0.3)
    name = t.record.get("config", {}).get("controller", {}).get("name", "?")
    what = "generations" if t.method == "cmaes" else "iterations"
    ax.set_title(f"tuning of {name} ({t.method}): {len(h)} {what}", fontsize=10)
    return fig


def plot_folders(paths: Sequence[str | Path]) -> tuple[Any, str]:
    """The figure of ``paths`` and the kind drawn: one or more run folders (overlaid), or one
    study or tuning folder.  Refused in one line: no folder, more than :data:`MAX_RUNS` runs, a
    study or tuning mixed with others, a comparison (its figures are in its folder), a run folder
    given twice."""
    if not paths:
        raise ConfigError("plot: give at least one folder")
    kinds = [folder_kind(p) for p in paths]
    if kinds[0] in ("study", "tuning") and len(paths) > 1:
        raise ConfigError(f"plot: a {kinds[0]} folder is drawn alone, got {len(paths)} folders")
    if kinds[0] == "study":
        return plot_study(load_study(paths[0])), "study"
    if kinds[0] == "tuning":
        return plot_tuning(load_tuning(paths[0])), "tuning"
    if "compare" in kinds:
        p = paths[kinds.index("compare")]
        raise ConfigError(f"plot: {file_label(Path(p))} is a comparison: its figures are success.png and "
                          "paired.png in that folder")
    other = next((k for k in kinds if k != "run"), None)
    if other is not None:
        raise ConfigError(f"plot: run folders are overlaid with run folders only, got a {other} folder")
    if len(paths) > MAX_RUNS:
        raise ConfigError(f"plot: at most {MAX_RUNS} run folders in one figure, got {len(paths)}")
    seen: dict[Path, str | Path] = {}
    for p in paths:  # a run overlaid on itself would hide one curve under the other
        key = Path(p).resolve()
        if key in seen:
            raise ConfigError(f"plot: the run folder {file_label(Path(p))} is given twice")
        seen[key] = p
    return plot_runs([load_run(p) for p in paths]), "runs"


def default_out(paths: Sequence[str | Path]) -> Path:
    """Where the figure goes without ``--out``: ``plot.png`` in the (first) folder."""
    return Path(paths[0]) / "plot.png"


def check_out(out: Path) -> Path:
    """``out`` if its suffix is one of :data:`FORMATS`, else one line saying so."""
    if out.suffix.lower() not in FORMATS:
        raise ConfigError(f"--out: {file_label(out)} must end in {', '.join(FORMATS)}, got {out.suffix!r}")
    return out


def write(fig: Any, out: Path) -> Path:
    """Save ``fig`` to ``out`` (its suffix: :data:`FORMATS`) atomically, and close it."""
    check_out(out)
    checked(fig, out)
    try:
        with atomic_path(out) as tmp:
            fig.savefig(tmp, dpi=DPI, format=out.suffix.lower().lstrip("."))
    except OSError as exc:
        raise ConfigError(f"--out: cannot write {file_label(out)}: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
    return out


__all__ = ["FORMATS", "MAX_RUNS", "check_out", "default_out", "plot_folders", "plot_runs", "plot_study",
           "plot_tuning", "write"]
