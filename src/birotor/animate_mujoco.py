"""The MuJoCo renderer of ``birotor animate``: a run folder drawn with MuJoCo's offscreen OpenGL.

:func:`render_run` draws each frame of a :class:`~birotor.animate.RunTrack` on the MuJoCo model
generated from the run's vehicle (:func:`birotor.plants.mjcf.build_model`, rebuilt from
``run.json``'s ``config.vehicle`` by :func:`vehicle_of_run`): the airframe, its two arms and the
tilting rotor discs at the logged position, attitude and tilt angles.  Over it, as extra
geometry of the scene, are a ground grid, the reference path (dashed), the path flown so far
and a mark at the current reference point; the camera follows the vehicle at a distance fitted
to the scene.  The clock (``t = 1.23 s``) and the run's status are stamped into each frame with
Pillow (MuJoCo's offscreen buffer has no text of its own worth reading at video sizes).  Frames
are the same as those of the matplotlib renderer (:func:`birotor.animate.frame_plan`), and so is
the vehicle scale (:func:`birotor.animate.vehicle_scale`): the model's geometry is scaled on a
copy of the cached model.

Headless OpenGL
---------------
MuJoCo's offscreen rendering needs an OpenGL context without a display: EGL (Debian's
``libegl1`` and ``libegl-mesa0``, software rendering with llvmpipe where there is no GPU) or
OSMesa (``libosmesa6``).  ``mujoco.Renderer`` picks its context from ``MUJOCO_GL`` when
``mujoco`` is first imported -- which the simulator has usually done already -- so this module
creates the context itself (``mujoco.egl.GLContext`` or ``mujoco.osmesa.GLContext``) and renders
with MuJoCo's own calls (``mjv_updateScene``, ``mjr_render``, ``mjr_readPixels``), as
``mujoco.Renderer`` does.  ``MUJOCO_GL=egl`` (or ``osmesa``, or ``glfw`` with a display) picks
the backend; unset, EGL is tried, then OSMesa.

A broken OpenGL driver can crash the process rather than raise, so :func:`probe` first renders
one tiny frame in a child process (with a timeout) and remembers the answer for the process.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import math
import os
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from typing import Any

import numpy as np

from birotor.animate import (
    DPI,
    FIGSIZE,
    FramePlan,
    RenderError,
    RunTrack,
    describe,
    vehicle_scale,
)
from birotor.config import ConfigError, file_label, load_json
from birotor.files import atomic_path

#: OpenGL backends tried, in order, when ``MUJOCO_GL`` does not name one.
BACKENDS: tuple[str, ...] = ("egl", "osmesa")
#: Backends ``MUJOCO_GL`` may name (``glfw`` needs a display).
KNOWN_BACKENDS: tuple[str, ...] = ("egl", "osmesa", "glfw")
#: Seconds the child process of :func:`probe` may take per backend.
PROBE_TIMEOUT = 60.0
#: What to install when no backend works (the one-line error names it).
MISSING_HINT = ("MuJoCo's offscreen renderer needs EGL (Debian: libegl1 libegl-mesa0) or OSMesa "
                "(libosmesa6); set MUJOCO_GL=egl or MUJOCO_GL=osmesa")
#: Most line segments drawn for the reference path (every other one: dashes) and the trail.
MAX_SEGMENTS = 300
#: Lines of the ground grid along each axis (at most).
GRID_LINES = 11
#: Line widths (pixels at a frame height of 600, in proportion at other sizes) and colours
#: (RGBA) of the extra geometry.
PATH_WIDTH = 2.5
GRID_WIDTH = 1.0
REFERENCE_RGBA = (0.85, 0.85, 0.85, 1.0)
TRAIL_RGBA = (0.12, 0.47, 0.71, 1.0)      # matplotlib's C0, as the matplotlib renderer's trail
GRID_RGBA = (0.55, 0.55, 0.6, 0.6)
MARK_RGBA = (0.2, 0.2, 0.2, 1.0)
#: Camera: matplotlib's view of the other renderer (elevation 25 deg, azimuth -60 deg), in
#: MuJoCo's convention (the direction the camera looks in).
CAMERA_AZIMUTH = 120.0
CAMERA_ELEVATION = -25.0
#: The camera looks at this point between the scene's centre (0) and the vehicle (1), from
#: a distance at which the whole scene stays in view (see :class:`Frames`).
TRACKING = 0.5
#: Text colours (RGB) over MuJoCo's black background.
TEXT_RGB = (235, 235, 235)
NOTE_RGB = (170, 170, 170)
#: Timestep given to :func:`~birotor.plants.mjcf.build_model` (nothing is simulated here).
_TIMESTEP = 0.01

_PROBE_CODE = r"""
import os, sys
backend = sys.argv[1]
os.environ["MUJOCO_GL"] = backend
import mujoco
import numpy as np
if backend == "egl":
    from mujoco.egl import GLContext
elif backend == "osmesa":
    from mujoco.osmesa import GLContext
else:
    from mujoco.glfw import GLContext
ctx = GLContext(64, 48)
ctx.make_current()
m = mujoco.MjModel.from_xml_string(
    '<mujoco><worldbody><light pos="0 0 3"/><geom type="sphere" size="0.5" rgba="1 0 0 1"/>'
    '</worldbody></mujoco>')
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
con = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_100)
mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, con)
scn = mujoco.MjvScene(m, maxgeom=10)
cam = mujoco.MjvCamera()
cam.lookat[:] = 0.0
cam.distance = 3.0
mujoco.mjv_updateScene(m, d, mujoco.MjvOption(), None, cam, mujoco.mjtCatBit.mjCAT_ALL, scn)
rect = mujoco.MjrRect(0, 0, 64, 48)
mujoco.mjr_render(rect, scn, con)
px = np.zeros((48, 64, 3), np.uint8)
mujoco.mjr_readPixels(px, None, rect, con)
con.free()
ctx.free()
if int(px[..., 0].max()) < 50:
    sys.exit("rendered a blank frame")
print("birotor-probe-ok")
"""


@dataclasses.dataclass(frozen=True)
class Probe:
    """The answer of :func:`probe`.

    Attributes
    ----------
    backend : the OpenGL backend that rendered (``"egl"``, ``"osmesa"``, ``"glfw"``), or None.
    reason : why none did (one line per backend tried, joined by ``"; "``); empty when one did.
    """

    backend: str | None
    reason: str = ""

    @property
    def ok(self) -> bool:
        """Whether MuJoCo's offscreen renderer works here."""
        return self.backend is not None


_PROBED: dict[tuple[str, ...], Probe] = {}
_PROBE_LOCK = threading.Lock()


def candidate_backends() -> tuple[str, ...]:
    """The backends to try: the one ``MUJOCO_GL`` names, else :data:`BACKENDS`."""
    gl = os.environ.get("MUJOCO_GL", "").strip().lower()
    return (gl,) if gl in KNOWN_BACKENDS else BACKENDS


def _probe_one(backend: str) -> str | None:
    """Render a tiny frame with ``backend`` in a child process: None if it worked, else why not."""
    try:
        res = subprocess.run([sys.executable, "-c", _PROBE_CODE, backend], capture_output=True,
                             timeout=PROBE_TIMEOUT, stdin=subprocess.DEVNULL, check=False)
    except subprocess.TimeoutExpired:
        return f"{backend}: no answer within {PROBE_TIMEOUT:g} s"
    except OSError as exc:
        return f"{backend}: cannot start {sys.executable}: {exc.strerror or exc}"
    if res.returncode == 0 and b"birotor-probe-ok" in res.stdout:
        return None
    err = res.stderr.decode(errors="replace").strip().splitlines()
    if res.returncode < 0:
        why = f"crashed (signal {-res.returncode})"
    else:
        why = err[-1] if err else f"exit status {res.returncode}"
    why = " ".join(why.split())
    return f"{backend}: {why[:160]}"


def probe(refresh: bool = False) -> Probe:
    """Whether MuJoCo's offscreen renderer works in this environment, and with which backend.

    Each candidate backend (:func:`candidate_backends`) renders one tiny frame in a child
    process (a broken driver may crash instead of raising); the first that works is the answer.
    The answer is cached per process and per ``MUJOCO_GL`` (``refresh=True`` asks again).

    Returns
    -------
    Probe
    """
    key = candidate_backends()
    with _PROBE_LOCK:
        if not refresh and key in _PROBED:
            return _PROBED[key]
        reasons = []
        answer = None
        for backend in key:
            why = _probe_one(backend)
            if why is None:
                answer = Probe(backend)
                break
            reasons.append(why)
        if answer is None:
            answer = Probe(None, "; ".join(reasons))
        _PROBED[key] = answer
        return answer


def unavailable_message(p: Probe) -> str:
    """The one-line error of ``--renderer mujoco`` where :func:`probe` found no backend."""
    return f"{MISSING_HINT} ({' '.join(p.reason.split())[:300]})" if p.reason else MISSING_HINT


# --------------------------------------------------------------------------------------------
# The vehicle and its model
# --------------------------------------------------------------------------------------------


def vehicle_of_run(run_dir: str | Path) -> Any:
    """The :class:`~birotor.vehicle.Vehicle` of a run folder, rebuilt from ``run.json``.

    ``config.vehicle`` of ``run.json`` holds every field of the vehicle and the file it came
    from (``file``, dropped here).

    Raises
    ------
    ConfigError
        One line naming ``run.json``: the file or the table is missing or incomplete.
    """
    from birotor.vehicle import vehicle_from_mapping

    path = Path(run_dir) / "run.json"
    where = file_label(path)
    info = load_json(path, where)
    config = info.get("config") if isinstance(info, dict) else None
    vehicle = config.get("vehicle") if isinstance(config, dict) else None
    if not isinstance(vehicle, dict):
        raise ConfigError(f"{where}: no 'config.vehicle' table to rebuild the vehicle from")
    mapping = {k: v for k, v in vehicle.items() if k != "file"}
    return vehicle_from_mapping(mapping, f"{where} config.vehicle")


def _scaled_model(vehicle: Any, scale: float, size: tuple[int, int], extent: float) -> Any:
    """A copy of the cached model of ``vehicle``, its geometry scaled by ``scale``, set up to
    render ``size`` pixels of a scene of ``extent`` metres."""
    import mujoco

    from birotor.plants.mjcf import build_model

    model = copy.copy(build_model(vehicle, _TIMESTEP, "run.json config.vehicle"))  # never the cached one
    if scale != 1.0:
        root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "airframe")
        inner = [b for b in range(model.nbody) if b not in (0, root)]
        model.body_pos[inner] *= scale
        model.geom_pos[:] *= scale
        model.geom_size[:] *= scale
        model.geom_rbound[:] *= scale
        model.site_pos[:] *= scale
        model.site_size[:] *= scale
    w, h = size
    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), w)
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), h)
    model.stat.extent = max(float(extent), 1e-6)
    model.vis.map.znear = 0.005
    model.vis.map.zfar = 200.0
    model.vis.headlight.ambient[:] = 0.45
    model.vis.headlight.diffuse[:] = 0.55
    model.vis.headlight.specular[:] = 0.1
    return model


# --------------------------------------------------------------------------------------------
# Offscreen rendering
# --------------------------------------------------------------------------------------------


def _gl_context_class(backend: str) -> Any:
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    else:
        from mujoco.glfw import GLContext
    return GLContext


class _Offscreen:
    """An OpenGL context, MuJoCo's render context on its offscreen buffer, and a scene."""

    def __init__(self, model: Any, size: tuple[int, int], backend: str, maxgeom: int) -> None:
        import mujoco

        self.model = model
        self.width, self.height = size
        self.ctx: Any = None
        self.con: Any = None
        self.ctx = _gl_context_class(backend)(self.width, self.height)
        try:
            self.ctx.make_current()
            self.con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.con)
            if self.con.currentBuffer != mujoco.mjtFramebuffer.mjFB_OFFSCREEN:
                raise RuntimeError("MuJoCo has no offscreen framebuffer in this OpenGL context")
        except BaseException:
            self.close()
            raise
        self.scene = mujoco.MjvScene(model, maxgeom=maxgeom)
        self.option = mujoco.MjvOption()
        self.rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self.pixels = np.zeros((self.height, self.width, 3), dtype=np.uint8)

    def update(self, data: Any, camera: Any) -> None:
        """Fill the scene from ``data`` as seen by ``camera``."""
        import mujoco

        mujoco.mjv_updateScene(self.model, data, self.option, None, camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self.scene)

    def render(self) -> np.ndarray:
        """The scene as RGB pixels ``(height, width, 3)``, top row first (a new array)."""
        import mujoco

        self.ctx.make_current()
        mujoco.mjr_render(self.rect, self.scene, self.con)
        mujoco.mjr_readPixels(self.pixels, None, self.rect, self.con)
        return self.pixels[::-1].copy()

    def close(self) -> None:
        """Free the render context and the OpenGL context."""
        try:
            if self.con is not None and self.ctx is not None:
                self.ctx.make_current()
                self.con.free()
        finally:
            self.con = None
            if self.ctx is not None:
                self.ctx.free()
            self.ctx = None


def _add_line(scene: Any, a: np.ndarray, b: np.ndarray, width: float, rgba: np.ndarray) -> bool:
    """Append a line from ``a`` to ``b`` to the scene; False when the scene is full."""
    import mujoco

    if scene.ngeom >= scene.maxgeom:
        return False
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3), np.eye(3).ravel(), rgba)
    mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, width, a, b)
    g.category = mujoco.mjtCatBit.mjCAT_DECOR
    scene.ngeom += 1
    return True


def _add_sphere(scene: Any, p: np.ndarray, radius: float, rgba: np.ndarray) -> bool:
    import mujoco

    if scene.ngeom >= scene.maxgeom:
        return False
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_SPHERE, np.full(3, radius), p, np.eye(3).ravel(), rgba)
    g.category = mujoco.mjtCatBit.mjCAT_DECOR
    scene.ngeom += 1
    return True


def _sample(n: int, limit: int) -> np.ndarray:
    """At most ``limit + 1`` increasing indices of ``range(n)``, the first and last included."""
    if n <= limit + 1:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, limit + 1)).astype(int))


def _nice_step(x: float) -> float:
    """A grid step of 1, 2 or 5 times a power of ten, near ``x`` (> 0)."""
    k = math.floor(math.log10(x))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * 10.0 ** k >= x * (1 - 1e-12):
            return m * 10.0 ** k
    return 10.0 ** (k + 1)  # pragma: no cover


@dataclasses.dataclass(frozen=True)
class _Decor:
    """The extra geometry of every frame: grid and reference segments, and the trail's points."""

    grid: list[tuple[np.ndarray, np.ndarray]]
    dashes: list[tuple[np.ndarray, np.ndarray]]
    trail_rows: np.ndarray
    mark_radius: float


def _decor(track: RunTrack, reach: float) -> tuple[_Decor, np.ndarray, float]:
    """The extra geometry, the scene's centre and its half size (m)."""
    pos, ref = track.position, track.reference
    pts = np.concatenate([pos, ref])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = 0.5 * (lo + hi)
    half = 0.5 * float(np.max(hi - lo)) + 1.1 * reach
    # ground grid below everything, covering the horizontal extent of the scene
    z0 = float(lo[2]) - reach
    step = _nice_step(2.0 * half / (GRID_LINES - 1))
    x0 = math.floor((centre[0] - half) / step) * step
    y0 = math.floor((centre[1] - half) / step) * step
    nx = min(GRID_LINES + 2, int(math.ceil((centre[0] + half - x0) / step)) + 1)
    ny = min(GRID_LINES + 2, int(math.ceil((centre[1] + half - y0) / step)) + 1)
    x1, y1 = x0 + (nx - 1) * step, y0 + (ny - 1) * step
    grid = [(np.array([x0 + i * step, y0, z0]), np.array([x0 + i * step, y1, z0])) for i in range(nx)]
    grid += [(np.array([x0, y0 + j * step, z0]), np.array([x1, y0 + j * step, z0])) for j in range(ny)]
    # the reference path: 2 * MAX_SEGMENTS pieces, every other one drawn
    idx = _sample(track.n_rows, 2 * MAX_SEGMENTS)
    dashes = [(ref[idx[i]], ref[idx[i + 1]]) for i in range(0, len(idx) - 1, 2)
              if np.any(ref[idx[i]] != ref[idx[i + 1]])]
    trail_rows = _sample(track.n_rows, MAX_SEGMENTS - 1)
    return _Decor(grid, dashes, trail_rows, 0.15 * reach), centre, half


# --------------------------------------------------------------------------------------------
# Text
# --------------------------------------------------------------------------------------------


def _font(size: int) -> Any:
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # pragma: no cover - Pillow < 10.1: the fixed bitmap font
        return ImageFont.load_default()


class _Stamp:
    """Stamps the title, the clock and the notes into each frame (Pillow)."""

    def __init__(self, track: RunTrack, plan: FramePlan, scale: float, height: int) -> None:
        self.track = track
        px = max(10, round(height / 36))
        self.small = _font(px)
        self.big = _font(round(1.4 * px))
        self.line = round(1.3 * px)
        self.title = describe(track).replace("\\$", "$")
        self.decimals = max(1, min(3, math.ceil(-math.log10(plan.interval)))) if plan.interval > 0 else 3
        self.note = f"vehicle drawn x {scale:g}" if scale != 1.0 else ""

    def apply(self, rgb: np.ndarray, row: int) -> np.ndarray:
        """The frame with its text, RGB ``(height, width, 3)``."""
        from PIL import Image, ImageDraw

        im = Image.fromarray(rgb)
        draw = ImageDraw.Draw(im)
        h = im.size[1]
        y = 6
        for line in self.title.splitlines():
            draw.text((8, y), line, fill=TEXT_RGB, font=self.small)
            y += self.line
        draw.text((8, y + 4), f"t = {self.track.t[row]:.{self.decimals}f} s", fill=TEXT_RGB, font=self.big)
        legend = "grey dashes: reference   blue: flown   red / blue discs: rotor 1 / rotor 2"
        draw.text((8, h - self.line - 4), legend, fill=NOTE_RGB, font=self.small)
        if self.note:
            draw.text((8, h - 2 * self.line - 4), self.note, fill=NOTE_RGB, font=self.small)
        return np.asarray(im)


# --------------------------------------------------------------------------------------------
# Writers
# --------------------------------------------------------------------------------------------


class _Mp4:
    """Raw RGB frames piped into ffmpeg (imageio-ffmpeg's binary), H.264 in an MP4."""

    def __init__(self, exe: str, path: Path, tmp: Path, size: tuple[int, int], fps: float) -> None:
        from fractions import Fraction

        w, h = size
        rate = Fraction(fps).limit_denominator(1001)
        cmd = [exe, "-hide_banner", "-loglevel", "error", "-y", "-f", "rawvideo", "-vcodec", "rawvideo",
               "-s", f"{w}x{h}", "-pix_fmt", "rgb24", "-r", str(rate), "-i", "-", "-an",
               "-vcodec", "h264", "-pix_fmt", "yuv420p", "-movflags", "+faststart", "-f", "mp4", str(tmp)]
        self.path = path
        self.err = tempfile.TemporaryFile()
        try:
            self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                         stderr=self.err)
        except OSError as exc:
            self.err.close()
            raise RenderError(f"cannot start ffmpeg to write {file_label(path)}: {exc.strerror or exc}") \
                from None

    def write(self, rgb: np.ndarray) -> None:
        assert self.proc.stdin is not None
        try:
            self.proc.stdin.write(np.ascontiguousarray(rgb).tobytes())
        except BrokenPipeError:
            self.finish()  # raises with ffmpeg's error
            raise RenderError(f"ffmpeg stopped while writing {file_label(self.path)}") from None

    def finish(self) -> None:
        try:
            if self.proc.stdin is not None and not self.proc.stdin.closed:
                with contextlib.suppress(BrokenPipeError):  # ffmpeg already gone: its code says why
                    self.proc.stdin.close()
            code = self.proc.wait()
            if code != 0:
                self.err.seek(0)
                text = self.err.read().decode(errors="replace").strip()
                last = text.splitlines()[-1] if text else f"exit status {code}"
                raise RenderError(f"ffmpeg failed writing {file_label(self.path)}: {last[:200]}")
        finally:
            self.err.close()

    def abort(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        if not self.err.closed:
            self.err.close()


class _Gif:
    """Palette frames held in memory, written by Pillow at the end."""

    def __init__(self, tmp: Path, fps: float) -> None:
        self.tmp = tmp
        self.fps = fps
        self.frames: list[Any] = []

    def write(self, rgb: np.ndarray) -> None:
        from PIL import Image

        self.frames.append(Image.fromarray(rgb).quantize(colors=255))

    def finish(self) -> None:
        self.frames[0].save(self.tmp, format="GIF", save_all=True, append_images=self.frames[1:],
                            duration=round(1000 / self.fps), loop=0)

    def abort(self) -> None:
        self.frames.clear()


# --------------------------------------------------------------------------------------------
# Rendering a run
# --------------------------------------------------------------------------------------------


def frame_size(fmt: str) -> tuple[int, int]:
    """Frame size in pixels of each format, the same as the matplotlib renderer's."""
    return round(FIGSIZE[0] * DPI[fmt]), round(FIGSIZE[1] * DPI[fmt])


class Frames:
    """Renders the frames of a run with MuJoCo (see the module docstring).

    Parameters
    ----------
    track
        The run, from :func:`birotor.animate.load_run`.
    vehicle
        Its vehicle (:func:`vehicle_of_run`).
    plan
        The frames, from :func:`birotor.animate.frame_plan`.
    size
        ``(width, height)`` in pixels.
    backend
        The OpenGL backend (:attr:`Probe.backend`).

    Use as a context manager; :meth:`frame` gives frame ``k`` as RGB ``(height, width, 3)``.
    """

    def __init__(self, track: RunTrack, vehicle: Any, plan: FramePlan, size: tuple[int, int],
                 backend: str) -> None:
        import mujoco

        from birotor.attitude import quat_from_euler

        self.track = track
        self.plan = plan
        self.scale = vehicle_scale(track)
        reach = self.scale * track.arm * 1.4  # hub plus the disc (0.35 l)
        self.decor, centre, half = _decor(track, reach)
        self.model = _scaled_model(vehicle, self.scale, size, half)
        self.data = mujoco.MjData(self.model)
        rows = plan.rows
        e = track.euler[rows]
        self.quat = np.asarray(quat_from_euler(e[:, 0], e[:, 1], e[:, 2]), dtype=np.float64).reshape(-1, 4)
        fovy = math.radians(float(self.model.vis.global_.fovy))
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.azimuth = CAMERA_AZIMUTH
        self.camera.elevation = CAMERA_ELEVATION
        # the scene's cube is within (1 - TRACKING) * sqrt(3) * half of the point looked at
        self.camera.distance = max((2.0 - TRACKING) * half, 4.0 * reach) / math.tan(0.5 * fovy)
        self.centre = centre
        maxgeom = int(self.model.ngeom + self.model.nsite + len(self.decor.grid) + len(self.decor.dashes)
                      + len(self.decor.trail_rows) + 16)
        self.stamp = _Stamp(track, plan, self.scale, size[1])
        self.px = size[1] / 600.0
        self.gl = _Offscreen(self.model, size, backend, maxgeom)
        self._rgba = {k: np.array(v, dtype=np.float32) for k, v in (
            ("ref", REFERENCE_RGBA), ("trail", TRAIL_RGBA), ("grid", GRID_RGBA), ("mark", MARK_RGBA))}

    def __enter__(self) -> Frames:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Free the OpenGL resources."""
        self.gl.close()

    def pose(self, k: int) -> None:
        """Set the model (tilts) and the data (free joint) to frame ``k``; run the kinematics."""
        import mujoco

        from birotor.plants.mjcf import set_tilts

        row = int(self.plan.rows[k])
        t1, t2 = self.track.tilt[row]
        set_tilts(self.model, float(t1), float(t2))  # on this module's copy of the model
        self.data.qpos[:3] = self.track.position[row]
        self.data.qpos[3:7] = self.quat[k]
        mujoco.mj_kinematics(self.model, self.data)

    def frame(self, k: int) -> np.ndarray:
        """Frame ``k``: RGB ``(height, width, 3)`` with its text."""
        row = int(self.plan.rows[k])
        self.pose(k)
        pos = self.track.position
        self.camera.lookat[:] = self.centre + TRACKING * (pos[row] - self.centre)
        self.gl.update(self.data, self.camera)
        scene = self.gl.scene
        c = self._rgba
        for a, b in self.decor.grid:
            _add_line(scene, a, b, max(1.0, GRID_WIDTH * self.px), c["grid"])
        for a, b in self.decor.dashes:
            _add_line(scene, a, b, max(1.0, PATH_WIDTH * self.px), c["ref"])
        tr = self.decor.trail_rows
        n = int(np.searchsorted(tr, row, side="right"))
        pts = [pos[i] for i in tr[:n]]
        if not pts or tr[n - 1] != row:
            pts.append(pos[row])
        for a, b in zip(pts[:-1], pts[1:], strict=True):
            _add_line(scene, a, b, max(1.0, (PATH_WIDTH + 1.0) * self.px), c["trail"])
        _add_sphere(scene, self.track.reference[row], self.decor.mark_radius, c["mark"])
        rgb = self.gl.render()
        return self.stamp.apply(rgb, row)


def render_run(track: RunTrack, vehicle: Any, plan: FramePlan, path: Path, fmt: str, fps: float,
               backend: str, exe: str | None = None, progress: bool = False) -> tuple[int, int]:
    """Render the frames of ``plan`` with MuJoCo and write them to ``path`` (atomically).

    Parameters
    ----------
    track, vehicle, plan
        The run, its vehicle and its frames (see :class:`Frames`).
    path
        The MP4 or GIF file to write; a temporary name beside it until it is complete.
    fmt
        ``"mp4"`` or ``"gif"``.
    fps
        Frames per second of the video.
    backend
        The OpenGL backend (:attr:`Probe.backend`).
    exe
        The ffmpeg executable (for an MP4).
    progress
        Print the frame count on stderr.

    Returns
    -------
    tuple of int
        The frame size ``(width, height)``.

    Raises
    ------
    RuntimeError, ImportError, OSError
        The OpenGL context or MuJoCo's render context could not be made (before anything is
        written: the caller may fall back to another renderer).
    RenderError
        ffmpeg or the GIF writer failed.  One line.
    """
    size = frame_size(fmt)
    n = int(plan.rows.shape[0])
    frames = Frames(track, vehicle, plan, size, backend)
    step = max(1, n // 50)
    try:
        with atomic_path(path) as tmp:
            if fmt == "mp4":
                if exe is None:
                    raise RenderError("no ffmpeg executable given for an MP4")
                writer: Any = _Mp4(exe, path, tmp, size, fps)
            else:
                writer = _Gif(tmp, fps)
            try:
                for k in range(n):
                    writer.write(frames.frame(k))
                    if progress and (k % step == 0 or k == n - 1):
                        print(f"\rbirotor animate: frame {k + 1}/{n}", end="", file=sys.stderr, flush=True)
                writer.finish()
            except BaseException:
                writer.abort()
                raise
    except OSError as exc:  # a full disk
        raise RenderError(f"cannot write {file_label(path)}: {exc.strerror or exc}") from None
    finally:
        frames.close()
        if progress:
            print(file=sys.stderr)
    return size
