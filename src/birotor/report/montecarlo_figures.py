"""Figures of a Monte-Carlo batch: histograms of the metrics over the successful runs and the
envelope (median, 5-95 % band) of the position error over time (PNG and SVG, via
:func:`birotor.figures.save`)."""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from birotor.figures import plt, save
from birotor.stats import success_mask

#: Most individual runs drawn (thin grey lines) in the envelope figure.
MAX_RUNS_DRAWN = 20
#: Spread of positive values (max / min) above which a histogram uses a log x axis.
LOG_SPAN = 100.0
#: What the metric columns are, with their units (a histogram's axis label): key -> (label, unit).
METRIC_LABELS: dict[str, tuple[str, str]] = {
    "int_e_sq": ("∫|e|² dt", "m² s"),
    "int_ex_sq": ("∫e_x² dt", "m² s"),
    "int_ey_sq": ("∫e_y² dt", "m² s"),
    "int_ez_sq": ("∫e_z² dt", "m² s"),
    "int_u1_sq": ("∫u₁² dt", "N² s"),
    "int_u2_sq": ("∫u₂² dt", "N² s"),
    "rms_position_error": ("RMS position error", "m"),
    "final_position_error": ("final position error", "m"),
    "max_position_error": ("largest position error, the start included", "m"),
    "end_time": ("end time", "s"),
    "saturated_fraction": ("share of the steps saturated", "-"),
    "settling_time_s": ("settling time", "s"),
    "overshoot_m": ("overshoot", "m"),
    "oscillation_amplitude_m": ("oscillation amplitude at the end", "m"),
    "oscillation_period_s": ("oscillation period", "s"),
}
#: Smallest position error drawn on the envelope's log axis (m).
ENVELOPE_FLOOR_M = 1e-6


def metric_label(name: str) -> str:
    """``"∫|e|² dt [m² s]"`` for a metric column (its key where it has no label)."""
    label, unit = METRIC_LABELS.get(name, (name, ""))
    return f"{label} [{unit}]" if unit else label


def _bins(v: np.ndarray, log: bool) -> np.ndarray | int:
    nb = int(min(50, max(10, round(math.sqrt(v.size)))))
    if log:
        return np.logspace(math.log10(float(v.min())), math.log10(float(v.max())), nb + 1)
    return nb


def hist_panel(ax: Any, v: np.ndarray, name: str) -> None:
    """One metric's histogram on ``ax`` (its finite values ``v``): a log axis and log bins where
    positive values span more than :data:`LOG_SPAN`; a share (``*_fraction``) over 0 to 1; one
    bar where every run has the same value; the median dashed; labels with units."""
    ax.set_title(METRIC_LABELS.get(name, (name, ""))[0], fontsize=9)
    ax.set_ylabel("runs")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel(f"{metric_label(name)} ({v.size} runs)", fontsize=8)
    if v.size == 0:
        ax.text(0.5, 0.5, "no finite values", ha="center", va="center", transform=ax.transAxes,
                color="grey")
        return
    fraction = name.endswith("_fraction")
    log = bool(not fraction and v.min() > 0 and v.max() / v.min() > LOG_SPAN)
    w = max(abs(float(v[0])) * 0.05, 1e-3)
    if fraction:  # a share: its whole range, 0 to 1
        bins: np.ndarray | int = np.linspace(0.0, 1.0, 21)
    elif v.max() == v.min():  # every run the same: one bar, a range around it
        bins = np.array([v[0] - w / 2, v[0] + w / 2])
    else:
        bins = _bins(v, log)
    ax.hist(v, bins=bins, color="C0", alpha=0.75, edgecolor="white", lw=0.4)
    if fraction:
        ax.set_xlim(0.0, 1.0)
    elif v.max() == v.min():
        ax.set_xlim(float(v[0]) - 2 * w, float(v[0]) + 2 * w)
    if log:
        ax.set_xscale("log")
    else:  # long labels of a narrow range ('0.9125'): at most 4 of them, never overlapping
        from matplotlib.ticker import MaxNLocator

        ax.xaxis.set_major_locator(MaxNLocator(nbins=4))
    ax.tick_params(labelsize=8)
    med = float(np.median(v))
    ax.axvline(med, color="C3", ls="--", lw=1.2, label=f"median {med:.4g}")
    ax.legend(fontsize=8, frameon=False)


def save_histograms(columns: dict[str, np.ndarray], metrics: list[str], out: Path,
                    title: str) -> list[Path]:
    """One figure, one histogram panel per metric, over the successful runs' finite values.

    A panel uses a log x axis (and log-spaced bins) when its values are positive and span more
    than two decades; a dashed vertical line marks the median.  Stem ``mc-histograms``; no
    metrics: no figure (``[]``).
    """
    if not metrics:
        return []
    ok = success_mask(columns)
    ncols = min(3, len(metrics))
    nrows = math.ceil(len(metrics) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols + 0.6, 3.2 * nrows + 0.9),
                             squeeze=False, layout="constrained")
    for ax, name in zip(axes.flat, metrics, strict=False):
        v = np.asarray(columns[name], dtype=float)[ok]
        hist_panel(ax, v[np.isfinite(v)], name)
    for ax in list(axes.flat)[len(metrics):]:
        ax.set_visible(False)
    fig.suptitle(f"{title}\n(successful runs: {int(ok.sum())} of {ok.size})", fontsize=10)
    return save(fig, out, "mc-histograms")


def save_envelope(t: np.ndarray, errors: np.ndarray, out: Path, title: str) -> list[Path]:
    """Envelope of the position-error norm over time.

    ``errors`` is ``(k_runs, len(t))``: the position-error norms [m] of the runs whose series
    were kept, NaN after a run ended.  Draws the median over the runs (``nanmedian``), the
    5-95 % band (``nanpercentile``, over the runs still flying at each time) and up to
    :data:`MAX_RUNS_DRAWN` individual runs as thin grey lines.  Stem ``mc-envelope``;
    ``k_runs == 0``: no figure (``[]``).
    """
    t = np.asarray(t, dtype=float).ravel()
    e = np.asarray(errors, dtype=float)
    if e.ndim == 1 and e.size == 0:
        e = e.reshape(0, t.size)
    if e.ndim != 2 or e.shape[1] != t.size:
        raise ValueError(f"errors must be (k_runs, {t.size}), got shape {e.shape}")
    k = e.shape[0]
    if k == 0:
        return []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns: every run had ended
        lo, med, hi = np.nanpercentile(e, [5.0, 50.0, 95.0], axis=0)
    fig, ax = plt.subplots(figsize=(7.5, 4.4), layout="constrained")
    pick = np.unique(np.linspace(0, k - 1, min(k, MAX_RUNS_DRAWN)).round().astype(int))
    for j, i in enumerate(pick):
        ax.plot(t, np.maximum(e[i], ENVELOPE_FLOOR_M), color="grey", lw=0.5, alpha=0.6, zorder=1,
                label=f"individual runs ({pick.size} of {k})" if j == 0 else None)
    floor = lambda a: np.maximum(a, ENVELOPE_FLOOR_M)  # a log axis: the spread near the path shows
    ax.fill_between(t, floor(lo), floor(hi), color="C0", alpha=0.3, lw=0, zorder=2, label="5-95 % band")
    ax.plot(t, floor(med), color="C0", lw=1.6, zorder=3, label="median")
    ax.set_yscale("log")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("position error |x - x_r| [m]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, frameon=False)
    ax.set_title(f"{title}\n({k} runs; after a run ends it leaves the statistics)", fontsize=10)
    return save(fig, out, "mc-envelope")
