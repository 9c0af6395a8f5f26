"""Figures of runs (matplotlib, PNG and SVG): the paper's figures 7 and 10-19 drawn from our runs
(``birotor reproduce``, :mod:`birotor.report.reproduce`), the co-simulation figures of
``birotor validate`` (:mod:`birotor.validation`) and :func:`save`, which every figure of the
package is written with.

Each figure function takes ``runs``: name (a controller, or a plant) -> :class:`~birotor.sim.Result`
of one scenario, and returns the matplotlib figure.  Angles are plotted in degrees (labels only, the
documented exception to "radians everywhere"); the position error is ``e = x - x_r`` as in the
paper's Fig. 12.  A run that stopped early is drawn up to where it stopped, with a cross at its
end and its status in the legend; where the reproduction has it, the same controller with
bounded commands is drawn beside it (dotted).

Layout: the legends sit below the axes (never over the first seconds' transient); the input
figures (Fig. 13, 18) fit their y axes to the CBFL curves, since backstepping's spike before it
stops (about 0.33 s) would set the scale, and name each clipped run's peak in the panel; the
3-D paths have equal axis scaling, a start marker per path, and the reference dashed on top.
PNGs are written at :data:`DPI` (at least 1100 px wide).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from birotor.conventions import ACTUATOR_NAMES, StateIndex  # noqa: E402
from birotor.files import atomic_path  # noqa: E402
from birotor.sim import Result  # noqa: E402

STYLE = {"cbfl": ("C0", "-"), "bs": ("C3", "--"), "fl": ("C2", "-."),
         "bs (bounded)": ("C1", ":"), "fl (bounded)": ("C4", ":"),
         # the plants of birotor validate
         "paper": ("C0", "-"), "rigid": ("C3", "--"), "mujoco": ("C2", ":")}
NAMES = {"cbfl": "CBFL", "bs": "Backstepping", "fl": "Feedback linearization",
         "bs (bounded)": "Backstepping, bounded commands",
         "fl (bounded)": "Feedback linearization, bounded commands",
         "paper": "paper's model (eq. 29)", "rigid": "exact rigid body", "mujoco": "MuJoCo"}

#: figure kind -> what the figure shows beyond its title (added to its title and caption).
FIGURE_NOTES: dict[str, str] = {
    "inputs": "Y axes fitted to the CBFL curves; a run that leaves that range (backstepping's "
              "spike before it stops) is clipped, its peak named in the panel.",
    "path3d": "Equal scales on x, y and z; rings mark where each run starts, the dashed black "
              "line is the reference (drawn on top).",
}
#: Resolution of the PNGs (the narrowest figure is 7.5 in wide: 1125 px).
DPI = 150
#: Columns of ``Result.state`` drawn by the figures (eq. 36 order, see birotor.conventions).
POSITION = [StateIndex.X, StateIndex.Y, StateIndex.Z]
EULER = [StateIndex.PHI, StateIndex.THETA, StateIndex.PSI]
#: Columns of ``Result.ref`` (x_r, y_r, z_r, psi_r) and of ``Result.actuators``.
REF_POSITION = [0, 1, 2]
TILTS = [ACTUATOR_NAMES.index("tilt1"), ACTUATOR_NAMES.index("tilt2")]
#: The run whose range the input panels are fitted to (the others clipped, their peaks noted).
ZOOM_ON = "cbfl"
#: The input panels' time axis: the first ``ZOOM_T`` s (the transient) take ``ZOOM_SHARE`` of
#: the width, the rest of the flight the remainder (a marked change of scale).
ZOOM_T = 10.0
ZOOM_SHARE = 0.65
#: Short names of the runs, for notes inside a panel.
SHORT = {"cbfl": "CBFL", "bs": "BS", "fl": "FL", "bs (bounded)": "BS bounded", "fl (bounded)": "FL bounded"}


def _label(name: str, res: Result) -> str:
    st = res.status_enum()
    if st.failed:
        return f"{NAMES.get(name, name)} ({st.name.lower()} at {float(res.end_time):.2f} s)"
    return NAMES.get(name, name)


def _series(res: Result) -> tuple[np.ndarray, ...]:
    m = res.valid
    return res.t[m], res.state[m], res.ref[m], res.inputs[m], res.actuators[m]


def _legend_below(fig: Any, ax: Any) -> None:
    """One legend for the figure, outside the axes, below them (clear of every curve)."""
    handles, labels = ax.get_legend_handles_labels()
    for other in fig.axes:  # a run labelled on another panel (where its curve shows)
        if other is not ax:
            h, lab = other.get_legend_handles_labels()
            handles, labels = handles + h, labels + lab
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=2, fontsize=8, frameon=False)


def _zoom_limits(runs: dict[str, Result], values: Callable[[Result], np.ndarray],
                 n: int) -> list[tuple[float, float]] | None:
    """Per panel, the y range of the :data:`ZOOM_ON` run over its flight, with a 10 % margin
    (None without such a run, or where it covers every run's range anyway)."""
    if ZOOM_ON not in runs:
        return None
    vals = values(runs[ZOOM_ON])
    if vals.shape[0] == 0:
        return None
    lims = []
    for i in range(n):
        v = vals[:, i][np.isfinite(vals[:, i])]
        lo, hi = (float(v.min()), float(v.max())) if v.size else (-1.0, 1.0)
        pad = 0.1 * (hi - lo) or 0.1 * max(abs(hi), 1e-3)
        lims.append((lo - pad, hi + pad))
    every = [values(r) for r in runs.values()]
    every = [v for v in every if v.shape[0]]
    wider = any(float(np.nanmin(v[:, i])) < lims[i][0] or float(np.nanmax(v[:, i])) > lims[i][1]
                for v in every for i in range(n) if np.isfinite(v[:, i]).any())
    return lims if wider else None


def _clipped_note(ax: Any, runs: dict[str, Result], values: Callable[[Result], np.ndarray], i: int,
                  lim: tuple[float, float], unit: str) -> None:
    """Name, above the panel, each run whose curve leaves the fitted range: its extreme value
    and when (the curve is clipped there)."""
    notes = []
    for name, res in runs.items():
        t, v = _series(res)[0], values(res)[:, i]
        ok = np.isfinite(v)
        if not ok.any():
            continue
        k = int(np.nanargmax(np.abs(np.where(ok, v, 0.0))))
        if v[k] < lim[0] or v[k] > lim[1]:
            notes.append(f"{SHORT.get(name, name)} {v[k]:.3g} {unit} at {t[k]:.2f} s")
    if notes:
        ax.set_title("clipped, peak: " + "; ".join(notes), fontsize=7, loc="right", color="0.3")


def _two_scale_time(ax: Any, t_end: float) -> None:
    """The time axis of an input panel: ``[0, ZOOM_T]`` over :data:`ZOOM_SHARE` of the width,
    the rest of the flight over the remainder, the change marked by a dotted line."""
    from matplotlib.ticker import FixedLocator

    if not t_end > 2 * ZOOM_T:
        return
    a, T, s = ZOOM_T, float(math.ceil(t_end - 1e-6)), ZOOM_SHARE  # 49.98 s of rows: to 50 s

    def fwd(t: Any) -> Any:
        t = np.asarray(t, dtype=float)
        return np.where(t <= a, s * t / a, s + (1 - s) * (t - a) / (T - a))

    def inv(u: Any) -> Any:
        u = np.asarray(u, dtype=float)
        return np.where(u <= s, u * a / s, a + (u - s) * (T - a) / (1 - s))

    ax.set_xscale("function", functions=(fwd, inv))
    raw = (T - a) / 4  # at most about 4 ticks after the change, at a round step
    step = 10.0 ** math.floor(math.log10(raw))
    step = next(m * step for m in (1, 2, 5, 10) if m * step >= raw)
    late = np.arange(math.ceil((a + 0.5 * step) / step) * step, T + 1e-9, step)
    ax.xaxis.set_major_locator(FixedLocator([*np.arange(0.0, a + 1e-9, 2.0), *late]))
    ax.axvline(a, color="0.5", ls=":", lw=0.9)
    ax.set_xlim(0.0, T)


def _panels(runs: dict[str, Result], title: str, ylabels: list[str],
            values: Callable[[Result], np.ndarray], zoom: bool = False):
    """One panel per component of ``values`` against time; with ``zoom`` the y axes are fitted to
    the :data:`ZOOM_ON` (CBFL) curves, and the runs clipped by it are named with their peaks."""
    n = len(ylabels)
    lims = _zoom_limits(runs, values, n) if zoom else None
    fig, axes = plt.subplots(n, 1, figsize=(7.5, 1.9 * n + 1.4), sharex="col",
                             squeeze=False, layout="constrained")
    for name, res in runs.items():
        t = _series(res)[0]
        vals = values(res)
        color, ls = STYLE.get(name, ("k", "-"))
        # the legend's line: that of the first panel where the curve shows within the fitted range
        shown = [i for i in range(n) if lims is None
                 or np.any((vals[:, i] >= lims[i][0]) & (vals[:, i] <= lims[i][1]))]
        at = shown[0] if shown else 0
        for i in range(n):
            ax = axes[i, 0]
            ax.plot(t, vals[:, i], color=color, ls=ls, lw=1.3, label=_label(name, res) if i == at else None)
            if res.status_enum().failed and t.size:
                ax.plot(t[-1], vals[-1, i], "x", color=color, ms=7)
    for i, yl in enumerate(ylabels):
        axes[i, 0].set_ylabel(yl)
        axes[i, 0].grid(True, alpha=0.3)
        if lims is not None:
            axes[i, 0].set_ylim(*lims[i])
            _clipped_note(axes[i, 0], runs, values, i, lims[i], yl.split("[")[-1].rstrip("]"))
    if lims is not None:
        t_end = max((float(_series(r)[0][-1]) for r in runs.values() if _series(r)[0].size), default=0.0)
        for i in range(n):
            _two_scale_time(axes[i, 0], t_end)
        if t_end > 2 * ZOOM_T:
            axes[-1, 0].set_xlabel(f"time t [s] (the scale changes at {ZOOM_T:g} s, dotted)")
        else:
            axes[-1, 0].set_xlabel("time t [s]")
    else:
        axes[-1, 0].set_xlabel("time t [s]")
    _legend_below(fig, axes[0, 0])
    fig.suptitle(title, fontsize=11)
    return fig


def _equal_box(ax: Any, pts: np.ndarray) -> None:
    """Equal scaling on the three axes: limits from the data, box aspect from the spans."""
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if pts.size == 0:
        return
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre, span = (lo + hi) / 2, hi - lo
    # a flat path (a circle at one height) keeps a visible, still equally scaled, thickness
    span = np.maximum(span * 1.05, max(float(span.max()), 1.0) * 0.08)
    lo, hi = centre - span / 2, centre + span / 2
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    # a short axis (the height of a flat path) gets fewer ticks, so its labels never overlap
    from matplotlib.ticker import MaxNLocator

    for axis, s in zip((ax.xaxis, ax.yaxis, ax.zaxis), span, strict=True):
        axis.set_major_locator(MaxNLocator(nbins=max(2, round(8 * float(s) / float(span.max())))))
    # shrunk a little inside its box, so the axis labels stay within the figure
    ax.set_box_aspect(tuple(float(s) for s in span), zoom=0.88)


def fig_path3d(runs: dict[str, Result], title: str):
    """3-D path against the reference (Fig. 7, 10, 15)."""
    fig = plt.figure(figsize=(7.5, 7.5), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    ax.computed_zorder = False  # draw in zorder: the reference stays visible over the paths
    first = next(iter(runs.values()))
    ref = _series(first)[2][:, REF_POSITION]
    pts = [ref]
    for k, (name, res) in enumerate(runs.items()):
        pos = _series(res)[1][:, POSITION]
        if pos.shape[0] == 0:
            continue
        pts.append(pos)
        color, ls = STYLE.get(name, ("k", "-"))
        ax.plot(pos[:, 0], pos[:, 1], pos[:, 2], color=color, ls=ls, lw=1.6, zorder=2 + k,
                label=_label(name, res))
        # every run starts at the origin: concentric rings, so that each start stays visible
        ax.scatter(*pos[0], facecolor="none", edgecolor=color, linewidths=1.5, marker="o",
                   s=30 + 40 * k, zorder=20, depthshade=False)
        if res.status_enum().failed:
            ax.scatter(*pos[-1], color=color, marker="x", s=40, zorder=20, depthshade=False)
    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], color="k", ls=(0, (4, 3)), lw=1.1, zorder=10,
            label="reference (dashed)")
    if ref.shape[0]:
        ax.scatter(*ref[0], facecolor="white", edgecolor="k", marker="s", s=36, zorder=21,
                   depthshade=False, label="start of the reference")
    ax.scatter([], [], [], facecolor="none", edgecolor="grey", marker="o",
               label="start of each run (ring in its colour)")
    _equal_box(ax, np.concatenate(pts, axis=0))
    ax.set_xlabel("x [m]", labelpad=10)
    ax.set_ylabel("y [m]", labelpad=10)
    ax.set_zlabel("z [m]")
    _legend_below(fig, ax)
    ax.set_title(f"{title}\n(equal axis scales)", fontsize=11)
    return fig


def fig_euler(runs: dict[str, Result], title: str):
    """Euler angles (Fig. 11, 17), in degrees."""
    return _panels(runs, title, ["roll φ [deg]", "pitch θ [deg]", "yaw ψ [deg]"],
                   lambda r: np.degrees(_series(r)[1][:, EULER]))


def fig_errors(runs: dict[str, Result], title: str):
    """Position errors ``e = x - x_r`` (Fig. 12, 16)."""
    return _panels(runs, title, ["e_x [m]", "e_y [m]", "e_z [m]"],
                   lambda r: _series(r)[1][:, POSITION] - _series(r)[2][:, REF_POSITION])


def fig_inputs(runs: dict[str, Result], title: str):
    """Virtual inputs u1..u4 (Fig. 13, 18), full range and zoomed to the CBFL range."""
    return _panels(runs, title, ["u1 [N]", "u2 [N]", "u3 [N m]", "u4 [N m]"],
                   lambda r: _series(r)[3], zoom=True)


def fig_tilts(runs: dict[str, Result], title: str):
    """Tilt angles of the two rotors (Fig. 14, 19), in degrees."""
    return _panels(runs, title, ["tilt 1 [deg]", "tilt 2 [deg]"],
                   lambda r: np.degrees(_series(r)[4][:, TILTS]))


KINDS: dict[str, Callable[..., Any]] = {
    "path3d": fig_path3d, "euler": fig_euler, "errors": fig_errors, "inputs": fig_inputs,
    "tilts": fig_tilts,
}


#: Check every figure :func:`save` writes for :func:`defects` and raise :class:`FigureDefects`
#: after writing one that has any (``BIROTOR_CHECK_FIGURES=1``; the test suite turns it on, so
#: every figure a test makes, the reproduction's among them, is checked).
CHECK = os.environ.get("BIROTOR_CHECK_FIGURES", "").strip() == "1"


class FigureDefects(AssertionError):
    """A figure written by :func:`save` has defects (:func:`defects`, when :data:`CHECK`)."""


def checked(fig: Any, where: Any) -> None:
    """With :data:`CHECK`, raise :class:`FigureDefects` naming ``where`` if ``fig`` has
    :func:`defects` (for figures written without :func:`save`)."""
    if CHECK:
        found = defects(fig)
        if found:
            raise FigureDefects(f"{where}: " + "; ".join(found))


def save(fig: Any, out: Path, stem: str, formats: tuple[str, ...] = ("png", "svg")) -> list[Path]:
    """Save as PNG and SVG (or ``formats``), each atomically (a temporary name, then
    ``os.replace``); with :data:`CHECK`, then raise :class:`FigureDefects` naming the figure
    and each of its :func:`defects` (the files are written, to be looked at)."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    found: list[str] = []
    try:
        if CHECK:
            found = defects(fig)
        for ext in formats:
            p = out / f"{stem}.{ext}"
            with atomic_path(p) as tmp:
                fig.savefig(tmp, format=ext, dpi=DPI,
                            metadata={"Date": None} if ext == "svg" else None)
            paths.append(p)
    finally:
        plt.close(fig)
    if found:
        raise FigureDefects(f"{out / stem}: " + "; ".join(found))
    return paths


# ---- what a reviewer would see: the defects a figure can be checked for -----------------------

#: Units written in parentheses at the end of an axis label (our labels write them in brackets).
_PAREN_UNIT = re.compile(r"\((?:m|s|rad|deg|N|N m|m/s|rad/s|m² s|N² s|kg|Hz|-)\)\s*$")


def defects(fig: Any, tol_px: float = 1.0) -> list[str]:
    """What is wrong with ``fig``, drawn: one line per defect (an empty list: none).

    - a text (title, axis label, tick label, legend entry) cut at the edge of the figure;
    - tick labels of one axis overlapping each other;
    - a legend entry whose line has no finite point within its axes' view;
    - a line drawn wholly under another of the same style (the same points);
    - units in parentheses at the end of an axis label (they go in brackets: ``[m]``).
    """
    import itertools

    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    W, H = fig.bbox.width, fig.bbox.height
    out: list[str] = []

    def visible(t: Any) -> bool:
        return t.get_visible() and bool(t.get_text().strip())

    def cut(t: Any, where: str) -> None:
        b = t.get_window_extent(r)
        if b.x0 < -tol_px or b.y0 < -tol_px or b.x1 > W + tol_px or b.y1 > H + tol_px:
            out.append(f"{where}: {t.get_text()!r} is cut at the edge of the figure")

    texts = [(t, "text") for t in fig.texts if visible(t)]
    if getattr(fig, "_suptitle", None) is not None and visible(fig._suptitle):
        texts.append((fig._suptitle, "suptitle"))
    for k, ax in enumerate(fig.axes):
        if not ax.get_visible():
            continue
        name = f"axes {k}" + (f" ({ax.get_title()!r})" if ax.get_title() else "")
        axis_names = ["x", "y", *(["z"] if hasattr(ax, "zaxis") else [])]
        for a in axis_names:
            axis = getattr(ax, f"{a}axis")
            label = axis.label
            if visible(label):
                texts.append((label, f"{name} {a} label"))
                if _PAREN_UNIT.search(label.get_text()):
                    out.append(f"{name} {a} label: {label.get_text()!r} has its unit in parentheses, not "
                               "brackets")
            if hasattr(ax, "zaxis"):  # 3-D: the labels of the ticks within the view are drawn
                lo, hi = sorted(axis.get_view_interval())
                eps = 1e-9 * max(1.0, abs(hi - lo))
                ticks = [t for loc, t in zip(axis.get_majorticklocs(), axis.get_ticklabels(), strict=False)
                         if visible(t) and lo - eps <= loc <= hi + eps]
                # a label of a tick it did not draw keeps an old place, far off: those are left out
                # (the axis label's and the title's place are checked all the same)
                mid = lambda b: (0.5 * (b.x0 + b.x1), 0.5 * (b.y0 + b.y1))
                ticks = [t for t in ticks if fig.bbox.contains(*mid(t.get_window_extent(r)))]
            else:  # the ticks drawn (those within the view), not every tick label matplotlib keeps
                ticks = [lab for tk in axis._update_ticks() for lab in (tk.label1, tk.label2)
                         if visible(lab)]
            boxes = [t.get_window_extent(r) for t in ticks]
            for (i, bi), (j, bj) in itertools.combinations(enumerate(boxes), 2):
                if bi.overlaps(bj) and min(bi.x1, bj.x1) - max(bi.x0, bj.x0) > tol_px \
                        and min(bi.y1, bj.y1) - max(bi.y0, bj.y0) > tol_px:
                    out.append(f"{name} {a} tick labels {ticks[i].get_text()!r} and "
                               f"{ticks[j].get_text()!r} overlap")
                    break
            texts += [(t, f"{name} {a} tick label") for t in ticks]
        for t in (ax.title, ax._left_title, ax._right_title):
            if visible(t):
                texts.append((t, f"{name} title"))
        leg = ax.get_legend()
        if leg is not None:
            texts += [(t, f"{name} legend") for t in leg.get_texts() if visible(t)]
        x0, x1 = sorted(ax.get_xlim())
        y0, y1 = sorted(ax.get_ylim())
        lines = [ln for ln in ax.get_lines() if ln.get_visible()]
        for ln in lines:
            lab = ln.get_label()
            if lab.startswith("_") or not hasattr(ln, "get_xdata"):
                continue
            x = np.asarray(ln.get_xdata(), dtype=float)
            y = np.asarray(ln.get_ydata(), dtype=float)
            if x.size != y.size or not np.any(np.isfinite(x) & np.isfinite(y) & (x >= x0) & (x <= x1)
                                               & (y >= y0) & (y <= y1)):
                out.append(f"{name}: the legend's {lab!r} has nothing to see within the axes")
        for a, b in itertools.combinations(lines, 2):
            xa, ya = np.asarray(a.get_xdata(), float), np.asarray(a.get_ydata(), float)
            xb, yb = np.asarray(b.get_xdata(), float), np.asarray(b.get_ydata(), float)
            same_style = (a.get_linestyle() == b.get_linestyle() and a.get_marker() == b.get_marker()
                          and a.get_linewidth() <= b.get_linewidth())
            if same_style and xa.shape == xb.shape and xa.size > 1 and np.array_equal(xa, xb) \
                    and np.allclose(ya, yb, rtol=0, atol=1e-12 * max(1.0, float(np.nanmax(np.abs(yb))))):
                out.append(f"{name}: {a.get_label()!r} is drawn wholly under {b.get_label()!r} (the same "
                           "points, the same style): draw one dashed or offset")
    for t, where in texts:
        cut(t, where)
    return out
