"""Figures of ``birotor validate``: the co-simulation in the manner of the paper's Fig. 7-9
(paths, Euler angles, errors; one curve per plant) and the open-loop study (the paper model's
error against the manoeuvre's amplitude)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from birotor.report import figures
from birotor.report.figures import plt, save


def save_cosim_figures(runs: dict[str, Any], out: Path, case: str, vehicle: str) -> list[Path]:
    """Path (Fig. 7), Euler angles and position errors (Fig. 8-9) of the co-simulation
    scenario, one curve per plant (``runs``: plant -> Result)."""
    what = f"CBFL on eq. (89), {vehicle}"
    paths = []
    paths += save(figures.fig_path3d(runs, f"Co-simulation: path, {what}"), out, f"{case}-path3d")
    paths += save(figures.fig_euler(runs, f"Co-simulation: Euler angles, {what}"), out, f"{case}-euler")
    paths += save(figures.fig_errors(runs, f"Co-simulation: position errors e = x - x_r, {what}"),
                  out, f"{case}-errors")
    return paths


def save_open_loop_figure(ol: dict[str, Any], out: Path) -> list[Path]:
    """Largest position and angle difference between plants against the amplitude of the
    open-loop manoeuvre (log-log), with the 1 cm and 1 degree lines."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4), layout="constrained")
    styles = {"paper vs rigid": ("C3", "-o"), "paper vs mujoco": ("C2", "--s"),
              "rigid vs mujoco": ("k", ":^")}
    for pair, d in ol["pairs"].items():
        color, fmt = styles.get(pair, ("C0", "-"))
        axes[0].loglog(ol["amplitude"], d["position_m"], fmt, color=color, ms=4, label=pair)
        axes[1].loglog(ol["amplitude"], [math.degrees(a) for a in d["angle_rad"]], fmt, color=color,
                       ms=4, label=pair)
    axes[0].axhline(0.01, color="grey", lw=0.8)
    axes[0].set_ylabel("largest position difference [m]")
    axes[1].axhline(1.0, color="grey", lw=0.8)
    axes[1].set_ylabel("largest Euler-angle difference [deg]")
    for ax in axes:
        ax.set_xlabel("manoeuvre amplitude a (relative rotor speed; tilt, rad)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Open loop from hover, {ol['duration_s']:g} s: the paper's model (eq. 9: Euler rates "
                 "taken for body rates) against the exact rigid body and MuJoCo", fontsize=10)
    return save(fig, out, "open-loop")
