"""The matplotlib renderer: a run drawn on a 3-D axes (Agg canvas), where MuJoCo cannot render.

Each frame draws the vehicle of :func:`birotor.viz.scene.vehicle_geometry` -- the arms to the
hubs of rotor 1 (red) and rotor 2 (green), each rotor's thrust axis and disc, a nose line along
``x_B`` -- over the reference path (dashed, the whole run), with the path flown so far and a
clock.  The static part is drawn once; each frame restores it and draws the moving artists over
it (:meth:`Scene.render`), several times faster than a full redraw (:meth:`Scene.full_render`,
the same picture).
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np

from birotor.viz.scene import AXIS_LENGTH, DISC_RADIUS, DPI, FIGSIZE, FramePlan, bounds, describe, sample
from birotor.viz.scene import vehicle_geometry as geometry
from birotor.viz.track import RunTrack

#: Most points drawn of the reference path and of the trail.
MAX_PATH_POINTS = 4000
_PARTS = ("arms", "nose", "axis1", "disc1", "axis2", "disc2")


class Scene:
    """The figure of a run for ``fmt`` (its size), the frames of ``plan``, the vehicle drawn x ``scale``."""

    def __init__(self, track: RunTrack, fmt: str, plan: FramePlan, scale: float) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.track, self.rows, self.dpi = track, plan.rows, DPI[fmt]
        self.fig = fig = Figure(figsize=FIGSIZE, dpi=self.dpi)
        self.canvas = FigureCanvasAgg(fig)
        fig.subplots_adjust(left=0.0, right=0.97, bottom=0.02, top=0.9)
        self.ax = ax = fig.add_subplot(projection="3d")
        self.trail_rows = keep = sample(track.n_rows, MAX_PATH_POINTS)
        ref = track.reference[keep]
        ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "--", color="0.45", lw=1.0, label="reference")
        line = lambda style, **kw: ax.plot([], [], [], style, animated=True, **kw)[0]
        self.trail = line("-", color="C0", lw=1.4, label="flown")
        self.ref_dot = line("x", color="0.3", ms=5)
        self.com = line("o", color="k", ms=4)
        self.parts = {"arms": line("-", color="k", lw=2.8, solid_capstyle="round"),
                      "nose": line("-", color="0.35", lw=1.8)}
        for i, c in ((1, "C3"), (2, "C2")):
            self.parts[f"axis{i}"] = line("-", color=c, lw=2.2)
            self.parts[f"disc{i}"] = line("-", color=c, lw=1.6, label=f"rotor {i}")
        self.geometry = geometry(track, plan.rows, scale)
        lo, hi, half = bounds(track, scale * (track.arm + max(DISC_RADIUS, AXIS_LENGTH) * track.l))
        centre = 0.5 * (lo + hi)
        ax.set(xlim=(centre[0] - half, centre[0] + half), ylim=(centre[1] - half, centre[1] + half),
               zlim=(centre[2] - half, centre[2] + half), xlabel="x [m]", ylabel="y [m]", zlabel="z [m]")
        ax.set_box_aspect((1.0, 1.0, 1.0), zoom=0.95)
        ax.view_init(elev=25, azim=-60)
        ax.legend(loc="upper right", fontsize=8, frameon=False)
        fig.suptitle(describe(track).replace("$", r"\$"), fontsize=10)  # no mathtext
        self.decimals = plan.clock_decimals
        # an axes artist (not a figure one), so that a full redraw while saving includes it
        self.clock = ax.text2D(0.03, 0.86, "", transform=fig.transFigure, fontsize=12,
                               family="monospace", va="top", animated=True)
        if scale != 1.0:
            fig.text(0.03, 0.03, f"vehicle drawn x {scale:g}", fontsize=8, color="0.3")
        self.moving = [self.trail, self.ref_dot, *self.parts.values(), self.com, self.clock]
        self._background: Any = None

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        w, h = self.canvas.get_width_height()
        return int(w), int(h)

    def update(self, k: int) -> None:
        """Move the artists to frame ``k``."""
        row = int(self.rows[k])
        pos, ref = self.track.position, self.track.reference
        n = int(np.searchsorted(self.trail_rows, row, side="right"))
        trail = np.concatenate([pos[self.trail_rows[:n]], pos[row][None, :]])
        self.trail.set_data_3d(*trail.T)
        self.ref_dot.set_data_3d(*ref[row, :, None])
        self.com.set_data_3d(*pos[row, :, None])
        for key in _PARTS:
            self.parts[key].set_data_3d(*self.geometry[key][k].T)
        self.clock.set_text(f"t = {self.track.t[row]:.{self.decimals}f} s")

    def render(self, k: int) -> np.ndarray:
        """Frame ``k``, RGB ``(height, width, 3)``: the static background, the moving artists over it."""
        if self._background is None:
            self.canvas.draw()  # the animated artists are left out
            self._background = self.canvas.copy_from_bbox(self.fig.bbox)
        self.canvas.restore_region(self._background)
        self.update(k)
        for artist in self.moving:
            self.ax.draw_artist(artist)
        return np.asarray(self.canvas.buffer_rgba())[..., :3]

    def full_render(self, k: int) -> np.ndarray:
        """Frame ``k`` redrawn from scratch, as saving the figure does, RGB ``(height, width, 3)``."""
        self.update(k)
        buf = io.BytesIO()
        self.fig.savefig(buf, format="rgba", dpi=self.dpi)
        w, h = self.size
        return np.frombuffer(buf.getvalue(), dtype=np.uint8).reshape(h, w, 4)[..., :3]
