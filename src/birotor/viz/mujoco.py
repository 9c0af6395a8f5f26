"""The MuJoCo renderer: ``mujoco.Renderer`` drawing a run on its generated vehicle model.

Each frame poses the model of :func:`birotor.plants.mjcf.spec_from_vehicle` (rebuilt from
``run.json``, at its real size, under a light sky) at the logged position, attitude and tilts,
with each rotor's thrust axis drawn, over a ground grid, the reference path (dashed), the path
flown so far and a mark at the reference point.  The camera **follows the vehicle** from a fixed
direction (no orbit), at the distance where the vehicle spans :data:`VEHICLE_FILL` of the frame's
height, so tilts and attitude can be seen.  Pillow stamps the title, the clock, a scale bar (at
the vehicle's distance), a legend, and an inset with the whole path seen from above (the
reference, the path flown so far, the vehicle now).

``mujoco.Renderer`` takes its OpenGL context from ``MUJOCO_GL`` as it was when ``mujoco`` was
first imported: EGL (Debian's ``libegl1 libegl-mesa0``), OSMesa (``libosmesa6``) or GLFW (with
a display).  So :func:`render_run` draws in a child process started with ``MUJOCO_GL`` set,
whatever this process imported before, and a driver that crashes takes only the child down.
:func:`probe` renders one tiny frame per backend (``MUJOCO_GL``'s, else EGL, then OSMesa), in a
child too, and remembers the first that works.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from birotor.config import ConfigError, file_label
from birotor.viz.scene import (
    FramePlan,
    bounds,
    describe,
    frame_plan,
    frame_size,
    nice_ceil,
    nice_floor,
    rotation_matrices,
    sample,
)
from birotor.viz.track import RunTrack, load_run, vehicle_of_run
from birotor.viz.writer import RenderError, Writer

BACKENDS: tuple[str, ...] = ("egl", "osmesa")
KNOWN_BACKENDS: tuple[str, ...] = ("egl", "osmesa", "glfw")
PROBE_TIMEOUT = 60.0
MISSING_HINT = ("MuJoCo's offscreen renderer needs EGL (Debian: libegl1 libegl-mesa0) or OSMesa "
                "(libosmesa6); set MUJOCO_GL=egl or MUJOCO_GL=osmesa")
#: Most segments of the reference path (every other one drawn: dashes) and of the trail; lines
#: of the ground grid; widths (pixels at a frame height of 600) and colours (RGBA) of each.
MAX_SEGMENTS, GRID_LINES = 300, 11
STYLE = {"grid": (1.0, (0.45, 0.47, 0.5, 0.7)), "ref": (2.5, (0.3, 0.3, 0.3, 1.0)),
         "trail": (3.5, (0.12, 0.47, 0.71, 1.0)), "mark": (0.0, (0.2, 0.2, 0.2, 1.0)),  # trail: C0
         "axis1": (3.0, (0.8, 0.15, 0.15, 1.0)), "axis2": (3.0, (0.15, 0.25, 0.8, 1.0))}
#: matplotlib's view (elevation 25 deg, azimuth -60 deg) in MuJoCo's convention; the camera
#: looks at the vehicle from there (a chase view that never turns).
CAMERA_AZIMUTH, CAMERA_ELEVATION = 120.0, -25.0
#: Share of the frame's height the vehicle (both rotors' reach) spans.
VEHICLE_FILL = 0.3
#: Length of each drawn thrust axis, in arm lengths ``l``.
THRUST_AXIS = 0.9
#: The sky (a vertical gradient, RGB 0-1) and the text colours on it (RGB 0-255).
SKY = ((0.93, 0.95, 0.98), (0.72, 0.78, 0.86))
TEXT_RGB, NOTE_RGB = (25, 25, 30), (80, 80, 90)
#: The inset (the whole path from above): its side as a share of the frame's height.
INSET = 0.3
LEGEND = "dark dashes: reference   blue: flown   red / blue: rotor 1 / rotor 2 and thrust axes"
_TIMESTEP = 0.01  # of the model built (nothing is simulated)
#: Exit codes of render_run's child besides 0 (any other: it failed or crashed).
_RENDER_FAILED, _BAD_INPUT, _NO_CONTEXT = 4, 5, 6
_PROBE_CODE = """
import sys, mujoco
m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><light pos="0 0 3"/>'
                                   '<geom type="sphere" size="0.5" rgba="1 0 0 1"/></worldbody></mujoco>')
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
with mujoco.Renderer(m, 48, 64) as r:
    r.update_scene(d)
    sys.exit(0 if r.render()[..., 0].max() >= 50 else "rendered a blank frame")
"""


@dataclasses.dataclass(frozen=True)
class Probe:
    """The backend that rendered (None: none did), and why each one tried did not."""

    backend: str | None
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.backend is not None


def candidate_backends() -> tuple[str, ...]:
    """The backend ``MUJOCO_GL`` names, else :data:`BACKENDS`."""
    gl = os.environ.get("MUJOCO_GL", "").strip().lower()
    return (gl,) if gl in KNOWN_BACKENDS else BACKENDS


def _child(backend: str, args: list[str], timeout: float | None = None,
           on_line: Callable[[bytes], None] | None = None) -> tuple[int, str]:
    """Run ``python -c args...`` with ``MUJOCO_GL=backend``, each line it prints to ``on_line``:
    its exit status and the last line of its stderr."""
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen([sys.executable, "-c", *args], stdin=subprocess.DEVNULL, stderr=err,
                                stdout=subprocess.DEVNULL if on_line is None else subprocess.PIPE,
                                env={**os.environ, "MUJOCO_GL": backend})
        try:
            for line in proc.stdout or ():
                on_line(line)  # type: ignore[misc]
            code = proc.wait(timeout)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        err.seek(0)
        text = err.read().decode(errors="replace").strip().splitlines()
    return code, " ".join((text[-1] if text else f"exit status {code}").split())


def probe(refresh: bool = False) -> Probe:
    """Whether ``mujoco.Renderer`` works here headless, and with which backend (cached per
    ``MUJOCO_GL``; ``refresh=True`` asks again)."""
    if refresh:
        _probe.cache_clear()
    return _probe(candidate_backends())


@functools.cache
def _probe(backends: tuple[str, ...]) -> Probe:
    reasons = []
    for backend in backends:
        try:
            code, why = _child(backend, [_PROBE_CODE], PROBE_TIMEOUT)
        except subprocess.TimeoutExpired:
            code, why = 1, f"no answer within {PROBE_TIMEOUT:g} s"
        except OSError as exc:
            code, why = 1, f"cannot start {sys.executable}: {exc.strerror or exc}"
        if code == 0:
            return Probe(backend)
        reasons.append(f"{backend}: " + (f"crashed (signal {-code})" if code < 0 else why[:160]))
    return Probe(None, "; ".join(reasons))


def render_run(track: RunTrack, file: Path, name: Path, fmt: str, options: dict[str, Any], backend: str,
               on_frame: Callable[[int], None]) -> None:
    """Render ``track`` (``options``: its ``fps``, ``speed``, ``max_frames`` and ``exe``, the ffmpeg
    of an MP4) with MuJoCo in a child process and write it to ``file``.

    Raises
    ------
    ConfigError
        One line, ``--renderer mujoco: ...``: the vehicle cannot be rebuilt or built, the OpenGL
        context failed, or the child crashed.  Nothing was written; another renderer may try.
    RenderError
        ffmpeg or the GIF writer failed.
    """
    job = json.dumps({"run_dir": str(track.run_dir), "file": str(file), "name": str(name), "fmt": fmt,
                      **options})
    code = "import sys; from birotor.viz.mujoco import _render_job; sys.exit(_render_job(sys.argv[1]))"

    def on_line(line: bytes) -> None:  # the child prints each frame's number (and maybe other lines)
        if line.strip().isdigit():
            on_frame(int(line))

    status, why = _child(backend, [code, job], on_line=on_line)
    if status == _RENDER_FAILED:
        raise RenderError(why)
    if status == _NO_CONTEXT:
        why = f"the {backend} OpenGL context failed: {why[:200]}; {MISSING_HINT}"
    elif status != _BAD_INPUT and status != 0:
        why = f"the renderer process failed ({f'signal {-status}' if status < 0 else why[:200]})"
    if status != 0:
        raise ConfigError(f"--renderer mujoco: {why}")


def _render_job(job_text: str) -> int:
    """The child of :func:`render_run`: render the job and print each frame's number."""
    job = json.loads(job_text)
    fmt, size = job["fmt"], frame_size(job["fmt"])
    try:
        import mujoco

        track = load_run(job["run_dir"])
        plan = frame_plan(track, job["fps"], job["speed"], job["max_frames"])
        try:
            vehicle = vehicle_of_run(track.run_dir)
        except ConfigError as exc:
            raise ConfigError(f"cannot rebuild the run's vehicle: {exc}") from None
        frames = Frames(track, vehicle, plan, size)
        try:
            renderer = mujoco.Renderer(frames.model, size[1], size[0], max_geom=frames.max_geom)
        except (RuntimeError, ImportError, OSError, ValueError, mujoco.FatalError) as exc:
            print(exc, file=sys.stderr)
            return _NO_CONTEXT
        with renderer, Writer(Path(job["file"]), fmt, job["fps"], size, Path(job["name"]), job["exe"]) as out:
            for k in range(len(plan.rows)):
                out.write(frames.render(renderer, k))
                print(k + 1, flush=True)
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return _BAD_INPUT
    except (RenderError, OSError) as exc:
        print(exc if isinstance(exc, RenderError) else
              f"cannot write {file_label(job['name'])}: {exc.strerror or exc}", file=sys.stderr)
        return _RENDER_FAILED
    return 0


def _scene_model(vehicle: Any, size: tuple[int, int], extent: float) -> Any:
    """The vehicle's drawing model (its own compile, never the cached one) under a light sky,
    set up to render ``size`` pixels of a scene of ``extent`` metres."""
    import mujoco

    from birotor.plants.mjcf import spec_from_vehicle

    spec = spec_from_vehicle(vehicle, _TIMESTEP, "run.json config.vehicle")
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, rgb1=list(SKY[0]), rgb2=list(SKY[1]),
                     width=256, height=256)
    model = spec.compile()
    g = model.vis.global_
    g.offwidth, g.offheight = max(int(g.offwidth), size[0]), max(int(g.offheight), size[1])
    model.stat.extent = max(float(extent), 1e-6)
    model.vis.map.znear, model.vis.map.zfar = 0.002, 50.0  # x the extent: about 0.1 mm to 1 km
    light = model.vis.headlight
    light.ambient[:], light.diffuse[:], light.specular[:] = 0.55, 0.6, 0.15
    return model


def _add(scene: Any, style: str, px: float, a: np.ndarray, b: np.ndarray | None = None,
         radius: float = 0.0) -> None:
    """Append to ``scene`` a line from ``a`` to ``b`` or, ``b`` None, a sphere of ``radius`` at ``a``
    (nothing where the scene is full)."""
    import mujoco

    if scene.ngeom < scene.maxgeom:
        g, (width, rgba) = scene.geoms[scene.ngeom], STYLE[style]
        kind = mujoco.mjtGeom.mjGEOM_SPHERE if b is None else mujoco.mjtGeom.mjGEOM_LINE
        mujoco.mjv_initGeom(g, kind, np.full(3, radius), a, np.eye(3).ravel(), np.array(rgba, np.float32))
        if b is not None:
            mujoco.mjv_connector(g, kind, max(1.0, width * px), a, b)
        g.category = mujoco.mjtCatBit.mjCAT_DECOR
        scene.ngeom += 1


def _grid(centre: np.ndarray, half: float, z0: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Ground grid lines at height ``z0`` over ``centre +- half``, a 1-2-5 step apart."""
    step = nice_ceil(2.0 * half / (GRID_LINES - 1))
    (x0, y0), n = np.floor((centre[:2] - half) / step) * step, GRID_LINES + 2
    nx, ny = (min(n, math.ceil((centre[i] + half - o) / step) + 1) for i, o in ((0, x0), (1, y0)))
    x1, y1 = x0 + (nx - 1) * step, y0 + (ny - 1) * step
    return ([(np.array([x0 + i * step, y0, z0]), np.array([x0 + i * step, y1, z0])) for i in range(nx)]
            + [(np.array([x0, y0 + j * step, z0]), np.array([x1, y0 + j * step, z0])) for j in range(ny)])


class Frames:
    """The frames of ``plan`` on the model of ``vehicle``, ``(width, height)`` = ``size`` pixels:
    :meth:`pose` needs no OpenGL, :meth:`render` draws with a ``mujoco.Renderer`` of :attr:`model`
    (at most :attr:`max_geom` geoms)."""

    def __init__(self, track: RunTrack, vehicle: Any, plan: FramePlan, size: tuple[int, int]) -> None:
        import mujoco


        self.track, self.plan, self.px = track, plan, size[1] / 600.0
        reach = track.arm * 1.4  # hub plus the disc, at the vehicle's real size
        lo, hi, half = bounds(track, reach)
        self.centre = 0.5 * (lo + hi)
        self.model = _scene_model(vehicle, size, max(half, 2 * reach))
        self.data = mujoco.MjData(self.model)
        self.quat = np.zeros((len(plan.rows), 4))
        for q, r in zip(self.quat, rotation_matrices(track.euler[plan.rows]).reshape(-1, 9), strict=True):
            mujoco.mju_mat2Quat(q, r)
        self.camera = cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.azimuth, cam.elevation = CAMERA_AZIMUTH, CAMERA_ELEVATION
        # the vehicle's span 2 reach is VEHICLE_FILL of the height seen at the distance looked at
        fovy = math.radians(float(self.model.vis.global_.fovy))
        cam.distance = 2.0 * reach / (VEHICLE_FILL * 2.0 * math.tan(0.5 * fovy))
        #: pixels per metre at the vehicle's distance (the scale bar)
        self.px_per_m = size[1] / (2.0 * cam.distance * math.tan(0.5 * fovy))
        ref, idx = track.reference, sample(track.n_rows, 2 * MAX_SEGMENTS)
        self.static = [("grid", a, b) for a, b in _grid(self.centre, half, float(lo[2]) - reach)]
        self.static += [("ref", ref[i], ref[j]) for i, j in zip(idx[:-1:2], idx[1::2], strict=False)
                        if np.any(ref[i] != ref[j])]
        self.trail_rows, self.mark = sample(track.n_rows, MAX_SEGMENTS), 0.15 * reach
        self.max_geom = self.model.ngeom + self.model.nsite + len(self.static) + len(self.trail_rows) + 16
        self.stamp = _Stamp(track, plan, size, self.px_per_m)
        body = mujoco.mjtObj.mjOBJ_BODY
        self._tilt_bodies = [mujoco.mj_name2id(self.model, body, f"tilt{i}") for i in (1, 2)]
        self._axis_length = THRUST_AXIS * float(track.l)

    def pose(self, k: int) -> None:
        """Set the tilts (on this copy of the model) and the free joint to frame ``k``; run the kinematics."""
        import mujoco

        from birotor.plants.mjcf import set_tilts

        row = int(self.plan.rows[k])
        set_tilts(self.model, *map(float, self.track.tilt[row]))
        self.data.qpos[:3], self.data.qpos[3:7] = self.track.position[row], self.quat[k]
        mujoco.mj_kinematics(self.model, self.data)

    def render(self, renderer: Any, k: int) -> np.ndarray:
        """Frame ``k``, RGB ``(height, width, 3)``, with its text."""
        row, pos = int(self.plan.rows[k]), self.track.position
        self.pose(k)
        self.camera.lookat[:] = pos[row]
        renderer.update_scene(self.data, self.camera)
        for style, a, b in self.static:
            _add(renderer.scene, style, self.px, a, b)
        for i, b in enumerate(self._tilt_bodies):  # each rotor's thrust axis z_Ti, from its hub
            hub, z = self.data.xpos[b], self.data.xmat[b].reshape(3, 3)[:, 2]
            _add(renderer.scene, f"axis{i + 1}", self.px, hub.copy(), hub + self._axis_length * z)
        n = int(np.searchsorted(self.trail_rows, row, side="right"))
        pts = [pos[i] for i in self.trail_rows[:n]] + ([pos[row]] if self.trail_rows[n - 1] != row else [])
        for a, b in zip(pts[:-1], pts[1:], strict=True):
            _add(renderer.scene, "trail", self.px, a, b)
        _add(renderer.scene, "mark", self.px, self.track.reference[row], radius=self.mark)
        return self.stamp(renderer.render(), row)


class _Stamp:
    """Stamps the title, the clock, the legend, a scale bar and the inset into a frame (Pillow)."""

    def __init__(self, track: RunTrack, plan: FramePlan, size: tuple[int, int], px_per_m: float) -> None:
        width, height = size
        px = max(10, round(height / 36))
        self.small, self.big, self.line = _font(px), _font(round(1.4 * px)), round(1.3 * px)
        self.t, self.decimals, self.title = track.t, plan.clock_decimals, describe(track).splitlines()
        self.notes = [LEGEND]
        # the scale bar: a round length of about a sixth of the frame's width at the vehicle
        self.bar_m = nice_floor(width / 6.0 / px_per_m)
        self.bar_px = max(2, round(self.bar_m * px_per_m))
        self.inset = _Inset(track, round(INSET * height), self.small)
        self.size = size

    def __call__(self, rgb: np.ndarray, row: int) -> np.ndarray:
        from PIL import Image, ImageDraw

        im = Image.fromarray(rgb)
        draw = ImageDraw.Draw(im)
        for i, line in enumerate(self.title):
            draw.text((8, 6 + i * self.line), line, fill=TEXT_RGB, font=self.small)
        draw.text((8, 10 + len(self.title) * self.line), f"t = {self.t[row]:.{self.decimals}f} s",
                  fill=TEXT_RGB, font=self.big)
        for i, note in enumerate(self.notes):
            draw.text((8, im.size[1] - (i + 1) * self.line - 4), note, fill=NOTE_RGB, font=self.small)
        # the scale bar, bottom right, above the legend's line
        w, h = self.size
        x1, y = w - 12, h - 2 * self.line - 10
        x0 = x1 - self.bar_px
        draw.line([(x0, y), (x1, y)], fill=TEXT_RGB, width=3)
        for x in (x0, x1):
            draw.line([(x, y - 5), (x, y + 5)], fill=TEXT_RGB, width=2)
        label = f"{self.bar_m:g} m at the vehicle"
        tw = draw.textlength(label, font=self.small)
        draw.text((x1 - tw, y - self.line - 4), label, fill=TEXT_RGB, font=self.small)
        self.inset.draw(im, row)
        return np.asarray(im)


class _Inset:
    """The whole path from above (x right, y up), top right of the frame: the reference (grey),
    the path flown up to the frame (blue) and the vehicle (a red dot)."""

    def __init__(self, track: RunTrack, side: int, font: Any) -> None:
        from PIL import Image, ImageDraw

        self.side, self.pad = max(40, side), 8
        pts = np.concatenate([track.position[:, :2], track.reference[:, :2]])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        span = max(float(np.max(hi - lo)), 1e-6)
        inner = self.side - 2 * self.pad
        self.to_px = lambda xy: np.stack([self.pad + (xy[..., 0] - lo[0]) / span * inner,
                                          self.side - self.pad - (xy[..., 1] - lo[1]) / span * inner], -1)
        self.background = bg = Image.new("RGBA", (self.side, self.side), (255, 255, 255, 215))
        d = ImageDraw.Draw(bg)
        d.rectangle([0, 0, self.side - 1, self.side - 1], outline=(120, 120, 130, 255))
        ref = self.to_px(track.reference[sample(track.n_rows, 400), :2])
        d.line([tuple(p) for p in ref], fill=(110, 110, 110, 255), width=1)
        d.text((4, 2), "from above", fill=(*NOTE_RGB, 255), font=font)
        self.rows = sample(track.n_rows, 400)
        self.flown = self.to_px(track.position[:, :2])

    def draw(self, im: Any, row: int) -> None:
        from PIL import ImageDraw

        x0 = im.size[0] - self.side - 8
        panel = self.background.copy()
        d = ImageDraw.Draw(panel)
        n = int(np.searchsorted(self.rows, row, side="right"))
        trail = [tuple(self.flown[i]) for i in self.rows[:n]] + [tuple(self.flown[row])]
        if len(trail) > 1:
            d.line(trail, fill=(31, 119, 180, 255), width=2)
        cx, cy = self.flown[row]
        d.ellipse([cx - 4, cy - 4, cx + 4, cy + 4], fill=(214, 39, 40, 255))
        im.paste(panel, (x0, 8), panel)


def _font(size: int) -> Any:
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # pragma: no cover - Pillow < 10.1: its fixed bitmap font
        return ImageFont.load_default()
