"""The paper's figures 7 and 10-19, drawn from our runs (matplotlib, PNG and SVG).

Each figure function takes ``runs``: controller name -> :class:`~birotor.simulate.Result` of one
scenario, and returns the matplotlib figure.  Angles are plotted in degrees (labels only); the
position error is ``e = x - x_r`` as in the paper's Fig. 12.  A run that stopped early is drawn
up to where it stopped, with a cross at its end and its status in the legend; where the
reproduction has it, the same controller with bounded commands is drawn beside it (dotted).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from birotor.simulate import Result  # noqa: E402

STYLE = {"cbfl": ("C0", "-"), "bs": ("C3", "--"), "fl": ("C2", "-."),
         "bs (bounded)": ("C1", ":"), "fl (bounded)": ("C4", ":")}
NAMES = {"cbfl": "CBFL", "bs": "Backstepping", "fl": "Feedback linearization",
         "bs (bounded)": "Backstepping, bounded commands",
         "fl (bounded)": "Feedback linearization, bounded commands"}


def _label(name: str, res: Result) -> str:
    st = res.status_enum()
    if st.failed:
        return f"{NAMES.get(name, name)} ({st.name.lower()} at {float(res.end_time):.2f} s)"
    return NAMES.get(name, name)


def _series(res: Result) -> tuple[np.ndarray, ...]:
    m = res.valid
    return res.t[m], res.state[m], res.ref[m], res.inputs[m], res.actuators[m]


def _panels(runs: dict[str, Result], title: str, ylabels: list[str],
            values: Callable[[Result], np.ndarray], ref: Callable[[Result], np.ndarray] | None = None):
    n = len(ylabels)
    fig, axes = plt.subplots(n, 1, figsize=(7.5, 1.9 * n + 0.8), sharex=True)
    axes = np.atleast_1d(axes)
    for name, res in runs.items():
        t = _series(res)[0]
        vals = values(res)
        color, ls = STYLE.get(name, ("k", "-"))
        for i, ax in enumerate(axes):
            ax.plot(t, vals[:, i], color=color, ls=ls, lw=1.3, label=_label(name, res) if i == 0 else None)
            if res.status_enum().failed and t.size:
                ax.plot(t[-1], vals[-1, i], "x", color=color, ms=7)
    if ref is not None:
        first = next(iter(runs.values()))
        t = _series(first)[0]
        for i, ax in enumerate(axes):
            ax.plot(t, ref(first)[:, i], color="k", lw=0.8, ls=":", label="reference" if i == 0 else None)
    for ax, yl in zip(axes, ylabels, strict=True):
        ax.set_ylabel(yl)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time t [s]")
    axes[0].legend(fontsize=8, loc="best")
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return fig


def fig_path3d(runs: dict[str, Result], title: str):
    """3-D path against the reference (Fig. 7, 10, 15)."""
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    first = next(iter(runs.values()))
    _, _, ref, _, _ = _series(first)
    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k:", lw=1.0, label="reference")
    for name, res in runs.items():
        _, st, _, _, _ = _series(res)
        color, ls = STYLE.get(name, ("k", "-"))
        ax.plot(st[:, 0], st[:, 2], st[:, 4], color=color, ls=ls, lw=1.3, label=_label(name, res))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=11)
    fig.tight_layout()
    return fig


def fig_euler(runs: dict[str, Result], title: str):
    """Euler angles (Fig. 11, 17), in degrees."""
    return _panels(runs, title, ["roll φ [deg]", "pitch θ [deg]", "yaw ψ [deg]"],
                   lambda r: np.degrees(_series(r)[1][:, [6, 8, 10]]))


def fig_errors(runs: dict[str, Result], title: str):
    """Position errors ``e = x - x_r`` (Fig. 12, 16)."""
    return _panels(runs, title, ["e_x [m]", "e_y [m]", "e_z [m]"],
                   lambda r: _series(r)[1][:, [0, 2, 4]] - _series(r)[2][:, :3])


def fig_inputs(runs: dict[str, Result], title: str):
    """Virtual inputs u1..u4 (Fig. 13, 18)."""
    return _panels(runs, title, ["u1 [N]", "u2 [N]", "u3 [N m]", "u4 [N m]"],
                   lambda r: _series(r)[3])


def fig_tilts(runs: dict[str, Result], title: str):
    """Tilt angles of the two rotors (Fig. 14, 19), in degrees."""
    return _panels(runs, title, ["tilt 1 [deg]", "tilt 2 [deg]"],
                   lambda r: np.degrees(_series(r)[4][:, 2:]))


KINDS: dict[str, Callable[..., Any]] = {
    "path3d": fig_path3d, "euler": fig_euler, "errors": fig_errors, "inputs": fig_inputs,
    "tilts": fig_tilts,
}


def save(fig: Any, out: Path, stem: str) -> list[Path]:
    """Save as PNG and SVG; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in ("png", "svg"):
        p = out / f"{stem}.{ext}"
        fig.savefig(p, dpi=110, metadata={"Date": None} if ext == "svg" else None)
        paths.append(p)
    plt.close(fig)
    return paths
