"""A 3-D animation of a run folder (``birotor simulate --out DIR``), as an MP4 or a GIF.

:func:`load_run` reads and checks the folder (``timeseries.csv`` and ``run.json``) into a
:class:`RunTrack`; :func:`animate_run` renders it with MuJoCo's offscreen renderer on the run's
vehicle model (:mod:`birotor.animate_mujoco`, where headless OpenGL -- EGL or OSMesa -- works
and ``run.json`` holds the whole vehicle) or else with matplotlib (Agg canvas, a 3-D axes),
and writes the frames with the ``ffmpeg`` binary of ``imageio-ffmpeg`` (matplotlib's
``FFMpegWriter`` on the matplotlib path) or, for a GIF, with Pillow.  The rest of this
docstring describes the matplotlib drawing; the frame rule and the vehicle scale are those of
both renderers.

Each frame draws the vehicle at the logged state: its two arms, from the centre of mass to the
hubs at ``(x_c, +l, z_c)`` (rotor 1, red) and ``(x_c, -l, z_c)`` (rotor 2, green) of the body
frame, turned by ``R_B^G = Rz(psi) Ry(theta) Rx(phi)`` (see :mod:`birotor.conventions`); per
rotor its thrust axis ``(sin tilt_i, 0, cos tilt_i)`` (body frame) as a short line from the hub
and its disc as a circle perpendicular to that axis; a short nose line along ``x_B``; the
reference path (dashed, the whole run), the path flown so far, and a clock.  The rotor discs
and axes are illustrative: their radius is :data:`DISC_RADIUS` and their length
:data:`AXIS_LENGTH` times the arm length ``l`` (the vehicle description has no rotor radius).

Frames (the rule :func:`frame_count` and :func:`frame_plan` implement)
---------------------------------------------------------------------
Let ``T = t_last - t_first`` be the time flown (the logged rows of ``timeseries.csv``; a failed
run's folder holds only its valid rows, so it animates what was flown).  Then::

    n_frames = min(floor(T * fps / speed + 1e-9) + 1, max_frames)

(the ``1e-9`` only absorbs rounding where ``T * fps / speed`` is a whole number).  Frame ``k``
(``k = 0 .. n_frames - 1``) is at the simulated time ``t_first + k * h``, with the frame
interval ``h = speed / fps`` -- unless the cap applies, in which case ``h = T / (max_frames - 1)``,
so that the frames still span the whole flight and the video plays faster than ``speed``
(:attr:`AnimationInfo.speed` reports the speed shown).  Each frame shows the last logged row at
or before its time (within a tolerance of 1e-9 of the time scale, against rounding).  The video
plays at ``fps`` frames per second.

Vehicle scale
-------------
The scene size is the largest extent, over x, y and z, of the flown and reference paths.  The
vehicle is drawn at its real size unless its arm (``|(x_c, l, z_c)|``, centre of mass to hub) is
below :data:`MIN_ARM_FRACTION` (2 %) of the scene size; then it is scaled up by the smallest
factor of the series 1, 2, 5, 10, 20, 50, ... that makes the drawn arm at least
:data:`TARGET_ARM_FRACTION` (5 %) of the scene, and the frame says ``vehicle drawn x N``.
"""

from __future__ import annotations

import dataclasses
import io
import logging
import math
import os
import subprocess
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from birotor.config import (
    Bound,
    ConfigError,
    check_float,
    check_path,
    decode_text,
    file_label,
    load_json,
    parse_number,
    shorten,
)
from birotor.files import atomic_path

#: Columns of ``timeseries.csv`` that an animation needs (any others are ignored).
REQUIRED_COLUMNS: tuple[str, ...] = (
    "t", "x", "y", "z", "phi", "theta", "psi", "x_ref", "y_ref", "z_ref", "tilt1", "tilt2",
)
#: Largest ``timeseries.csv`` read (bytes): about 780 s logged at 1 kHz.
MAX_TIMESERIES_BYTES = 512 << 20
#: Longest header line and longest data line of ``timeseries.csv`` (bytes / characters).
MAX_HEADER_BYTES = 64 << 10
MAX_LINE_CHARS = 1 << 20
#: Bounds on the logged values (|position| in m, |t| in s, |angle| in rad) and the geometry
#: (|xc|, |zc| and l in m; l at least MIN_ARM).
MAX_POSITION = 1e9
MAX_TIME = 1e12
MAX_ANGLE = 1e6
MAX_GEOMETRY = 1e6
MIN_ARM = 1e-6
#: Allowed options of :func:`animate_run`.
FPS_BOUND = Bound(gt=0, le=240, why="frames per second of the video")
SPEED_BOUND = Bound(gt=0, le=1000, why="simulated seconds per second of video")
MAX_FRAMES_RANGE = (1, 100_000)
DEFAULT_MAX_FRAMES = 1500
FORMATS = ("mp4", "gif")
#: Renderers of :func:`animate_run`: ``auto`` is MuJoCo where its offscreen renderer works,
#: else matplotlib.
RENDERERS = ("auto", "mujoco", "matplotlib")
#: Figure size (inches) and resolution (dots per inch) of each format: 800 x 600 px for MP4,
#: 480 x 360 px for GIF (every frame of a GIF is held in memory until it is written).
FIGSIZE = (8.0, 6.0)
DPI = {"mp4": 100, "gif": 60}
#: The vehicle is scaled up when its arm is below MIN_ARM_FRACTION of the scene size, so that
#: the drawn arm is at least TARGET_ARM_FRACTION of it (see the module docstring).
MIN_ARM_FRACTION = 0.02
TARGET_ARM_FRACTION = 0.05
#: Drawn rotor disc radius and thrust-axis length, in units of the arm length l.
DISC_RADIUS = 0.3
AXIS_LENGTH = 0.6
#: Points of each rotor circle; most points drawn for the reference path and the trail.
DISC_POINTS = 33
MAX_PATH_POINTS = 4000
#: Files of a run folder that an animation is never written over.
RUN_FILES = ("timeseries.csv", "run.json", "metrics.json", "waypoints.csv")
#: Rounding tolerance of the frame count and of the row chosen for each frame.
_EPS = 1e-9


class RenderError(RuntimeError):
    """Writing the animation failed (ffmpeg failed, the disk filled up): one line."""

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(str(message).split()))


@dataclasses.dataclass(frozen=True)
class RunTrack:
    """The checked content of a run folder, as needed to animate it.

    Attributes
    ----------
    run_dir : the run folder.
    t : logged times, shape ``(n,)``, strictly increasing (s).
    position : ``(x, y, z)`` of the centre of mass, shape ``(n, 3)`` (m, frame G).
    euler : ``(phi, theta, psi)``, shape ``(n, 3)`` (rad).
    reference : ``(x_ref, y_ref, z_ref)``, shape ``(n, 3)`` (m).
    tilt : ``(tilt1, tilt2)``, shape ``(n, 2)`` (rad).
    xc, l, zc : hub position in the body frame, ``(xc, +-l, zc)`` (m).
    status, reason : how the run ended, from ``run.json`` (None where it does not say).
    failed : whether ``run.json`` marks the run as failed.
    end_time : the time the run ended, from ``run.json`` (None where absent).
    controller, trajectory : names from ``run.json``'s config (None where absent).
    """

    run_dir: Path
    t: np.ndarray
    position: np.ndarray
    euler: np.ndarray
    reference: np.ndarray
    tilt: np.ndarray
    xc: float
    l: float
    zc: float
    status: str | None = None
    reason: str | None = None
    failed: bool = False
    end_time: float | None = None
    controller: str | None = None
    trajectory: str | None = None

    @property
    def n_rows(self) -> int:
        """Number of logged rows."""
        return int(self.t.shape[0])

    @property
    def flown(self) -> float:
        """Time flown, ``t_last - t_first`` (s)."""
        return float(self.t[-1] - self.t[0])

    @property
    def arm(self) -> float:
        """Distance from the centre of mass to a hub, ``|(xc, l, zc)|`` (m)."""
        return math.sqrt(self.xc ** 2 + self.l ** 2 + self.zc ** 2)


@dataclasses.dataclass(frozen=True)
class AnimationInfo:
    """What :func:`animate_run` wrote.

    Attributes
    ----------
    path : the file written.
    n_frames : number of frames.
    fps : frames per second of the video.
    format : ``"mp4"`` or ``"gif"``.
    duration : simulated time from the first frame to the last (s).
    speed : simulated seconds per second of video (the requested speed unless the frame cap
        applied, see the module docstring).
    vehicle_scale : factor the vehicle is drawn at (1: real size).
    size : frame size in pixels, ``(width, height)``.
    renderer : the renderer that drew the frames, ``"mujoco"`` or ``"matplotlib"``.
    """

    path: Path
    n_frames: int
    fps: float
    format: str
    duration: float
    speed: float
    vehicle_scale: float
    size: tuple[int, int]
    renderer: str = "matplotlib"


@dataclasses.dataclass(frozen=True)
class FramePlan:
    """The frames of an animation: their simulated times, the rows shown and the interval."""

    times: np.ndarray
    rows: np.ndarray
    interval: float
    speed: float


# --------------------------------------------------------------------------------------------
# Loading and checking a run folder
# --------------------------------------------------------------------------------------------


def _parse_header(raw: bytes, where: str) -> tuple[str, ...]:
    if not raw:
        raise ConfigError(f"{where}: empty file, expected a header line ({', '.join(REQUIRED_COLUMNS)}, ...)")
    if len(raw) > MAX_HEADER_BYTES:
        raise ConfigError(f"{where}: header line longer than {MAX_HEADER_BYTES} bytes")
    text = decode_text(raw, where, " in the header line").rstrip("\r\n")
    names = tuple(n.strip() for n in text.split(","))
    missing = [c for c in REQUIRED_COLUMNS if c not in names]
    if missing:
        raise ConfigError(f"{where}: header lacks column(s) {', '.join(repr(m) for m in missing)}; "
                          f"first line: {shorten(text)}")
    seen: set[str] = set()
    for n in names:
        if n in seen:
            raise ConfigError(f"{where}: column {shorten(n)} appears twice in the header")
        seen.add(n)
    return names


def _diagnose(path: Path, names: Sequence[str], where: str, exc: Exception) -> ConfigError:
    """Find the first bad line of a table that numpy could not read (the slow, exact path).

    Lines are split as Python's text files split them (``\\n``, ``\\r\\n`` or a lone ``\\r``),
    as numpy read them.
    """
    try:
        with path.open("rb") as fh:
            fh.readline(MAX_HEADER_BYTES + 1)
            lineno = 1
            while True:
                raw = fh.readline(MAX_LINE_CHARS + 1)
                if not raw:
                    break
                if len(raw) > MAX_LINE_CHARS:
                    return ConfigError(f"{where}: line {lineno + 1} is longer than {MAX_LINE_CHARS} bytes")
                body = raw.removesuffix(b"\n").removesuffix(b"\r")
                for part in body.split(b"\r"):
                    lineno += 1
                    if not part:
                        continue  # numpy skips empty lines too
                    if b"\x00" in part:
                        return ConfigError(f"{where}: a binary file, not text (NUL byte on line {lineno})")
                    try:
                        line = part.decode("utf-8")
                    except UnicodeDecodeError as err:
                        return ConfigError(f"{where}: not a text (UTF-8) file: invalid byte on line "
                                           f"{lineno}, column {err.start + 1}")
                    fields = line.split(",")
                    if len(fields) != len(names):
                        return ConfigError(f"{where}: line {lineno} has {len(fields)} fields, the header has "
                                           f"{len(names)}: {shorten(line)}")
                    for name, field in zip(names, fields, strict=True):
                        try:
                            parse_number(field)
                        except ValueError:
                            return ConfigError(f"{where}: line {lineno}, column {shorten(name)}: not a "
                                               f"number: {shorten(field)}")
    except OSError as err:
        return ConfigError(f"{where}: cannot read: {err.strerror or err}")
    return ConfigError(f"{where}: cannot read the table: {shorten(str(exc), 200)}")


def read_timeseries(path: str | Path, what: str | None = None) -> tuple[tuple[str, ...], np.ndarray]:
    """Read a ``timeseries.csv``: its column names and its rows as a float array ``(n, columns)``.

    Every row must have as many numeric fields as the header has names, and the header must
    hold :data:`REQUIRED_COLUMNS`; empty lines are skipped.  Values are not checked here (see
    :func:`load_run`).  Every failure is a :class:`~birotor.config.ConfigError` naming the file.
    """
    p = check_path(path, what or "timeseries")
    where = what or file_label(p)
    try:
        if p.is_dir():
            raise ConfigError(f"{where}: is a folder, not a file")
        if not p.exists():
            raise ConfigError(f"{where}: file not found")
        if not p.is_file():
            raise ConfigError(f"{where}: not a regular file")
        size = p.stat().st_size
        if size > MAX_TIMESERIES_BYTES:
            raise ConfigError(f"{where}: {size} bytes, larger than {MAX_TIMESERIES_BYTES} bytes")
        with p.open("rb") as fh:
            names = _parse_header(fh.readline(MAX_HEADER_BYTES + 1), where)
            text = io.TextIOWrapper(fh, encoding="utf-8", newline=None)
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # "input contained no data": checked below
                    data = np.loadtxt(text, delimiter=",", comments=None, ndmin=2, dtype=np.float64)
            except (ValueError, UnicodeError, OverflowError) as exc:
                raise _diagnose(p, names, where, exc) from None
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read: {exc.strerror or exc}") from None
    if data.shape[0] == 0:
        raise ConfigError(f"{where}: no data rows (at least 1 is needed)")
    if data.shape[1] != len(names):
        raise ConfigError(f"{where}: the rows have {data.shape[1]} fields, the header has {len(names)}")
    return names, data


def _check_values(where: str, name: str, col: np.ndarray, limit: float) -> None:
    bad = np.flatnonzero(~(np.abs(col) <= limit))  # NaN fails the comparison too
    if bad.size:
        i = int(bad[0])
        v = float(col[i])
        what = "finite" if not math.isfinite(v) else f"at most {limit:g} in magnitude"
        raise ConfigError(f"{where}: column '{name}' must be {what}, got {v!r} in data row {i + 1}")


def _optional_str(data: dict[str, Any], key: str, where: str, strict: bool) -> str | None:
    v = data.get(key)
    if v is None:
        return None
    if not isinstance(v, str):
        if strict:
            raise ConfigError(f"{where}: '{key}' must be a string, got {shorten(v)}")
        return None
    return v


def load_run(run_dir: str | Path) -> RunTrack:
    """Read and check a run folder (``timeseries.csv`` and ``run.json``) for :func:`animate_run`.

    Parameters
    ----------
    run_dir
        A folder written by ``birotor simulate --out`` (or :func:`birotor.experiment.write_outputs`).

    Returns
    -------
    RunTrack
        The logged rows of the required columns and the vehicle geometry.

    Raises
    ------
    ConfigError
        One line naming the file and the value: the folder or a file missing; a header without
        :data:`REQUIRED_COLUMNS`; a non-numeric field; a non-finite or implausibly large value in
        a required column; no data row; ``t`` not strictly increasing; ``run.json`` not valid
        JSON or without finite ``config.vehicle`` ``xc``, ``l`` (> 0) and ``zc``.
    """
    d = check_path(run_dir, "run folder")
    label = file_label(d)
    try:
        if not d.exists():
            raise ConfigError(f"run folder {label}: no such folder")
        if not d.is_dir():
            raise ConfigError(f"run folder {label}: not a folder")
    except OSError as exc:
        raise ConfigError(f"run folder {label}: cannot read: {exc.strerror or exc}") from None
    csv_path, json_path = d / "timeseries.csv", d / "run.json"
    for f in (csv_path, json_path):
        if not f.exists():
            raise ConfigError(f"{file_label(f)}: file not found (a run folder, as written by "
                              "'birotor simulate --out DIR', holds timeseries.csv and run.json)")

    # run.json first: it is small
    jwhere = file_label(json_path)
    info = load_json(json_path, jwhere)
    if not isinstance(info, dict):
        raise ConfigError(f"{jwhere}: must be a JSON object, got {shorten(info)}")
    config = info.get("config")
    if not isinstance(config, dict):
        raise ConfigError(f"{jwhere}: 'config' must be an object holding the run's config, got "
                          f"{shorten(config)}")
    vehicle = config.get("vehicle")
    if not isinstance(vehicle, dict):
        raise ConfigError(f"{jwhere}: 'config.vehicle' must be an object holding xc, l, zc, got "
                          f"{shorten(vehicle)}")
    geometry = {}
    for key, bound in (("xc", Bound(ge=-MAX_GEOMETRY, le=MAX_GEOMETRY)),
                       ("l", Bound(ge=MIN_ARM, le=MAX_GEOMETRY, why="the arm length is positive")),
                       ("zc", Bound(ge=-MAX_GEOMETRY, le=MAX_GEOMETRY))):
        if key not in vehicle:
            raise ConfigError(f"{jwhere}: 'config.vehicle' lacks '{key}' (the rotor hubs sit at "
                              "(xc, +-l, zc) in the body frame)")
        geometry[key] = check_float(f"config.vehicle.{key}", vehicle[key], jwhere, bound)
    status = _optional_str(info, "status", jwhere, strict=True)
    reason = _optional_str(info, "reason", jwhere, strict=True)
    failed = info.get("failed", False)
    if not isinstance(failed, bool):
        raise ConfigError(f"{jwhere}: 'failed' must be true or false, got {shorten(failed)}")
    end_time = info.get("end_time")
    if end_time is not None:
        end_time = check_float("end_time", end_time, jwhere)
    ctrl = config.get("controller")
    traj = config.get("trajectory")
    controller = _optional_str(ctrl, "name", jwhere, strict=False) if isinstance(ctrl, dict) else None
    trajectory = _optional_str(traj, "kind", jwhere, strict=False) if isinstance(traj, dict) else None

    cwhere = file_label(csv_path)
    names, data = read_timeseries(csv_path, cwhere)
    col = {n: data[:, names.index(n)] for n in REQUIRED_COLUMNS}
    limits = {"t": MAX_TIME, "phi": MAX_ANGLE, "theta": MAX_ANGLE, "psi": MAX_ANGLE,
              "tilt1": MAX_ANGLE, "tilt2": MAX_ANGLE}
    for n in REQUIRED_COLUMNS:
        _check_values(cwhere, n, col[n], limits.get(n, MAX_POSITION))
    t = np.ascontiguousarray(col["t"])
    bad = np.flatnonzero(~(np.diff(t) > 0))
    if bad.size:
        i = int(bad[0])
        raise ConfigError(f"{cwhere}: 't' must increase strictly, but data row {i + 2} has t = "
                          f"{float(t[i + 1])!r} after t = {float(t[i])!r}")
    stack = lambda *ns: np.stack([col[n] for n in ns], axis=1)
    return RunTrack(
        run_dir=d, t=t, position=stack("x", "y", "z"), euler=stack("phi", "theta", "psi"),
        reference=stack("x_ref", "y_ref", "z_ref"), tilt=stack("tilt1", "tilt2"),
        xc=geometry["xc"], l=geometry["l"], zc=geometry["zc"], status=status, reason=reason,
        failed=failed, end_time=end_time, controller=controller, trajectory=trajectory,
    )


# --------------------------------------------------------------------------------------------
# Frames, scale and geometry (pure functions)
# --------------------------------------------------------------------------------------------


def _uncapped_count(flown: float, fps: float, speed: float, limit: int) -> int:
    """``floor(flown * fps / speed + 1e-9) + 1``, or ``limit + 1`` where that is larger."""
    x = flown * fps / speed
    if not x < limit:  # also inf
        return int(limit) + 1
    return math.floor(x + _EPS) + 1


def frame_count(flown: float, fps: float, speed: float, max_frames: int) -> int:
    """``min(floor(flown * fps / speed + 1e-9) + 1, max_frames)``, see the module docstring."""
    return min(_uncapped_count(flown, fps, speed, max_frames), int(max_frames))


def frame_plan(track: RunTrack, fps: float = 30.0, speed: float = 1.0,
               max_frames: int = DEFAULT_MAX_FRAMES) -> FramePlan:
    """The frames' simulated times and the logged rows they show (rule: module docstring)."""
    uncapped = _uncapped_count(track.flown, fps, speed, max_frames)
    n = min(uncapped, int(max_frames))
    if uncapped > n:  # the cap applies: the frames still span the flight
        h = track.flown / (n - 1) if n > 1 else 0.0
    else:
        h = speed / fps
    times = track.t[0] + h * np.arange(n)
    tol = _EPS * max(1.0, abs(float(track.t[0])), abs(float(track.t[-1])))
    rows = np.searchsorted(track.t, times + tol, side="right") - 1
    rows = np.clip(rows, 0, track.n_rows - 1)
    return FramePlan(times=times, rows=rows, interval=float(h), speed=float(h * fps) if h > 0 else speed)


def rotation_matrices(euler: np.ndarray) -> np.ndarray:
    """``R_B^G = Rz(psi) Ry(theta) Rx(phi)`` for each row of ``euler`` ``(..., 3)``: ``(..., 3, 3)``.

    The numpy twin of :func:`birotor.dynamics.rotation_matrix` (eq. 1, errata E1).
    """
    phi, theta, psi = euler[..., 0], euler[..., 1], euler[..., 2]
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    rows = (
        (cp * ct, cp * st * sf - sp * cf, cf * st * cp + sf * sp),
        (sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf),
        (-st, ct * sf, ct * cf),
    )
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def scene_size(track: RunTrack) -> float:
    """The largest extent over x, y, z of the flown and reference paths (m)."""
    pts = np.concatenate([track.position, track.reference])
    return float(np.max(pts.max(axis=0) - pts.min(axis=0)))


def _nice_ceil(x: float) -> float:
    """The smallest of 1, 2, 5, 10, 20, 50, ... that is >= x (x > 1)."""
    k = math.floor(math.log10(x))
    for m in (1, 2, 5, 10):
        v = m * 10.0 ** k
        if v >= x * (1 - 1e-12):
            return float(v)
    return 10.0 ** (k + 1)  # pragma: no cover - the loop ends at 10 * 10**k > x


def vehicle_scale(track: RunTrack) -> float:
    """The factor the vehicle is drawn at (rule: module docstring, "Vehicle scale")."""
    scene = scene_size(track)
    arm = track.arm
    if arm >= MIN_ARM_FRACTION * scene:
        return 1.0
    return _nice_ceil(TARGET_ARM_FRACTION * scene / arm)


def vehicle_geometry(track: RunTrack, rows: np.ndarray, scale: float = 1.0) -> dict[str, np.ndarray]:
    """The drawn vehicle at the given rows, in frame G (m); every array is ``(len(rows), k, 3)``.

    ``arms``: hub 1, centre of mass, hub 2 (k = 3); ``axis1``, ``axis2``: hub to the end of the
    thrust axis (k = 2); ``disc1``, ``disc2``: closed circles of the rotor discs
    (k = :data:`DISC_POINTS`); ``nose``: the centre of mass and a point ahead on ``x_B`` (k = 2).
    Body-frame offsets are multiplied by ``scale``.
    """
    rows = np.asarray(rows)
    p = track.position[rows]                     # (n, 3)
    R = rotation_matrices(track.euler[rows])     # (n, 3, 3)
    tilt = track.tilt[rows]                      # (n, 2)
    n = rows.shape[0]
    to_g = lambda body: p[:, None, :] + scale * np.einsum("nij,nkj->nki", R, body)
    hubs = np.array([[track.xc, track.l, track.zc], [track.xc, -track.l, track.zc]])
    out: dict[str, np.ndarray] = {}
    out["arms"] = to_g(np.broadcast_to(np.array([hubs[0], [0.0, 0.0, 0.0], hubs[1]]), (n, 3, 3)))
    out["nose"] = to_g(np.broadcast_to(np.array([[0.0, 0.0, 0.0], [0.5 * track.l, 0.0, 0.0]]), (n, 2, 3)))
    ang = np.linspace(0.0, 2.0 * np.pi, DISC_POINTS)
    for i in (0, 1):
        s, c = np.sin(tilt[:, i]), np.cos(tilt[:, i])
        axis = np.stack([s, np.zeros(n), c], axis=-1)        # rotor axis in B
        e1 = np.stack([c, np.zeros(n), -s], axis=-1)         # perpendicular to it, in the x-z plane
        e2 = np.broadcast_to(np.array([0.0, 1.0, 0.0]), (n, 3))
        hub = np.broadcast_to(hubs[i], (n, 3))
        out[f"axis{i + 1}"] = to_g(np.stack([hub, hub + AXIS_LENGTH * track.l * axis], axis=1))
        r = DISC_RADIUS * track.l
        circle = (hub[:, None, :] + r * (np.cos(ang)[None, :, None] * e1[:, None, :]
                                         + np.sin(ang)[None, :, None] * e2[:, None, :]))
        out[f"disc{i + 1}"] = to_g(circle)
    return out


def _plain(text: str, limit: int) -> str:
    """Text safe for a matplotlib label: one line, printable, no mathtext, at most ``limit``."""
    t = "".join(ch if ch.isprintable() else " " for ch in text)
    t = " ".join(t.split())
    if len(t) > limit:
        t = t[: limit - 3] + "..."
    return t.replace("$", r"\$")


def describe(track: RunTrack) -> str:
    """The title of the animation: what ran and how it ended (one or two lines)."""
    what = " on ".join(_plain(s, 40) for s in (track.controller, track.trajectory) if s) or "run"
    what += f" ({_plain(track.run_dir.name or str(track.run_dir), 40)})"
    if track.status is None:
        return f"{what}: status unknown"
    status = _plain(track.status, 40)
    if track.failed:
        end = track.end_time if track.end_time is not None else float(track.t[-1])
        line = f"{what}: {status.upper()} at t = {end:.3g} s; shows the flight up to t = {track.t[-1]:.3g} s"
        return line + (f"\n{_plain(track.reason, 110)}" if track.reason else "")
    return f"{what}: {status}" + (f" ({_plain(track.reason, 40)})" if track.reason else "")


def _decimate(n: int, limit: int) -> np.ndarray:
    """At most about ``limit`` row indices of ``range(n)``, the first and the last included."""
    step = max(1, math.ceil(n / limit))
    idx = np.arange(0, n, step)
    return idx if idx[-1] == n - 1 else np.append(idx, n - 1)


# --------------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------------


def _check_renderer(renderer: Any) -> str:
    if not isinstance(renderer, str) or renderer.lower() not in RENDERERS:
        raise ConfigError(f"animate_run: 'renderer' must be one of {', '.join(RENDERERS)}, got "
                          f"{shorten(renderer)}")
    return renderer.lower()


def _check_options(fps: Any, speed: Any, max_frames: Any, fmt: Any) -> tuple[float, float, int, str | None]:
    src = "animate_run"
    fps_v = check_float("fps", fps, src, FPS_BOUND)
    speed_v = check_float("speed", speed, src, SPEED_BOUND)
    lo, hi = MAX_FRAMES_RANGE
    if isinstance(max_frames, float) and max_frames.is_integer():
        max_frames = int(max_frames)
    if isinstance(max_frames, (bool, np.bool_)) or not isinstance(max_frames, (int, np.integer)) \
            or not lo <= max_frames <= hi:
        raise ConfigError(f"{src}: 'max_frames' must be an integer in [{lo}, {hi}], "
                          f"got {shorten(max_frames)}")
    if fmt is not None and (not isinstance(fmt, str) or fmt.lower() not in FORMATS):
        raise ConfigError(f"{src}: 'fmt' must be one of {', '.join(FORMATS)}, got {shorten(fmt)}")
    return fps_v, speed_v, int(max_frames), None if fmt is None else fmt.lower()


def _output(run_dir: Path, out: Any, fmt: str | None) -> tuple[Path, str]:
    """The checked output path and format."""
    if out is None:
        fmt = fmt or "mp4"
        p = run_dir / f"animation.{fmt}"
    else:
        p = check_path(out, "--out")
        suffix = p.suffix.lower()
        if suffix not in (".mp4", ".gif"):
            raise ConfigError(f"--out {file_label(p)}: the file name must end in .mp4 or .gif, got "
                              f"{shorten(p.suffix or p.name)}")
        if fmt is not None and fmt != suffix[1:]:
            raise ConfigError(f"--out {file_label(p)}: a {suffix} file name, but the format asked is "
                              f"{fmt!r}")
        fmt = suffix[1:]
    where = f"--out {file_label(p)}"
    parent = p.parent
    try:
        if not parent.is_dir():
            raise ConfigError(f"{where}: folder {file_label(parent)} does not exist"
                              if not parent.exists() else f"{where}: {file_label(parent)} is not a folder")
        if p.is_dir():
            raise ConfigError(f"{where}: is a folder")
        if p.exists() and not p.is_file():
            raise ConfigError(f"{where}: exists and is not a regular file")
        if p.exists():
            for name in RUN_FILES:
                own = run_dir / name
                if own.exists() and os.path.samefile(own, p):
                    raise ConfigError(f"{where}: refusing to overwrite the run's own {name}")
        probe = parent / f".birotor-write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f"{where}: cannot write to {file_label(parent)}: {exc.strerror or exc}") from None
    return p, fmt


def _ffmpeg() -> str:
    try:
        import imageio_ffmpeg

        exe = imageio_ffmpeg.get_ffmpeg_exe()
    except Exception as exc:  # noqa: BLE001 - imageio-ffmpeg raises RuntimeError, or is missing
        raise ConfigError(f"ffmpeg not found, cannot write an MP4 ({shorten(str(exc), 160)}); install "
                          "imageio-ffmpeg, or set IMAGEIO_FFMPEG_EXE, or write a GIF instead") from None
    if not exe or not os.path.isfile(exe) or not os.access(exe, os.X_OK):
        raise ConfigError(f"ffmpeg not found, cannot write an MP4: {shorten(exe)} is not an executable file")
    return exe


class _Scene:
    """The figure and its artists.

    The static part (axes, panes, ticks, reference path, legend, title) is drawn once; each
    frame restores it and draws the moving artists over it (:meth:`render`), which is several
    times faster than redrawing the figure.  :meth:`full_render` redraws everything (the same
    picture; the tests compare the two).
    """

    def __init__(self, track: RunTrack, fmt: str, plan: FramePlan, scale: float) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from mpl_toolkits.mplot3d import Axes3D  # noqa: F401 - registers the 3-D projection

        self.track = track
        self.rows = plan.rows
        self.dpi = DPI[fmt]
        self.fig = fig = Figure(figsize=FIGSIZE, dpi=self.dpi)
        self.canvas = FigureCanvasAgg(fig)
        fig.subplots_adjust(left=0.0, right=0.97, bottom=0.02, top=0.9)
        ax = fig.add_subplot(projection="3d")
        self.ax = ax
        pos, ref = track.position, track.reference
        keep = _decimate(track.n_rows, MAX_PATH_POINTS)
        ax.plot(ref[keep, 0], ref[keep, 1], ref[keep, 2], "--", color="0.45", lw=1.0, label="reference")
        self.trail_rows = keep
        line = lambda fmt_, **kw: ax.plot([], [], [], fmt_, animated=True, **kw)[0]
        self.trail = line("-", color="C0", lw=1.4, label="flown")
        self.ref_dot = line("x", color="0.3", ms=5)
        self.arms = line("-", color="k", lw=2.8, solid_capstyle="round")
        self.com = line("o", color="k", ms=4)
        self.nose = line("-", color="0.35", lw=1.8)
        self.rotor = [(line("-", color=c, lw=2.2), line("-", color=c, lw=1.6, label=f"rotor {i}"))
                      for i, c in ((1, "C3"), (2, "C2"))]
        self.geometry = vehicle_geometry(track, plan.rows, scale)
        # equal scales: one cube around both paths, with room for the drawn vehicle
        pts = np.concatenate([pos, ref])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        centre = 0.5 * (lo + hi)
        reach = scale * (track.arm + max(DISC_RADIUS, AXIS_LENGTH) * track.l)
        half = 0.5 * float(np.max(hi - lo)) + 1.1 * reach
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(centre[2] - half, centre[2] + half)
        ax.set_box_aspect((1.0, 1.0, 1.0), zoom=0.95)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.view_init(elev=25, azim=-60)
        ax.legend(loc="upper right", fontsize=8, frameon=False)
        fig.suptitle(describe(track), fontsize=10)
        self.decimals = max(1, min(3, math.ceil(-math.log10(plan.interval)))) if plan.interval > 0 else 3
        # an axes artist (not a figure one), so that a full redraw while saving includes it
        self.clock = ax.text2D(0.03, 0.86, "", transform=fig.transFigure, fontsize=12,
                               family="monospace", va="top", animated=True)
        if scale != 1.0:
            fig.text(0.03, 0.03, f"vehicle drawn x {scale:g}", fontsize=8, color="0.3")
        self.moving = [self.trail, self.ref_dot, self.arms, self.nose, *self.rotor[0], *self.rotor[1],
                       self.com, self.clock]
        self._background: Any = None

    @property
    def size(self) -> tuple[int, int]:
        """Frame size in pixels, ``(width, height)``."""
        w, h = self.canvas.get_width_height()
        return int(w), int(h)

    def update(self, k: int) -> None:
        """Move the artists to frame ``k``."""
        row = int(self.rows[k])
        pos, ref = self.track.position, self.track.reference
        n = int(np.searchsorted(self.trail_rows, row, side="right"))
        trail = np.concatenate([pos[self.trail_rows[:n]], pos[row][None, :]])
        self.trail.set_data_3d(trail[:, 0], trail[:, 1], trail[:, 2])
        self.ref_dot.set_data_3d(ref[row, :1], ref[row, 1:2], ref[row, 2:3])
        self.com.set_data_3d(pos[row, :1], pos[row, 1:2], pos[row, 2:3])
        g = self.geometry
        for artist, key in ((self.arms, "arms"), (self.nose, "nose"), (self.rotor[0][0], "axis1"),
                            (self.rotor[0][1], "disc1"), (self.rotor[1][0], "axis2"),
                            (self.rotor[1][1], "disc2")):
            xyz = g[key][k]
            artist.set_data_3d(xyz[:, 0], xyz[:, 1], xyz[:, 2])
        self.clock.set_text(f"t = {self.track.t[row]:.{self.decimals}f} s")

    def render(self, k: int) -> memoryview:
        """Frame ``k`` as RGBA bytes, ``(height, width, 4)``: the static background, then the
        moving artists over it."""
        if self._background is None:
            self.canvas.draw()  # the animated artists are left out
            self._background = self.canvas.copy_from_bbox(self.fig.bbox)
        self.canvas.restore_region(self._background)
        self.update(k)
        for artist in self.moving:
            self.ax.draw_artist(artist)
        return self.canvas.buffer_rgba()

    def full_render(self, k: int) -> np.ndarray:
        """Frame ``k`` redrawn from scratch (as saving a figure does), RGBA ``(height, width, 4)``."""
        self.update(k)
        buf = io.BytesIO()
        self.fig.savefig(buf, format="rgba", dpi=self.dpi)
        w, h = self.size
        return np.frombuffer(buf.getvalue(), dtype=np.uint8).reshape(h, w, 4)


def _writer(fmt: str, fps: float, scene: _Scene) -> Any:
    """A matplotlib movie writer whose ``grab_frame`` takes the scene's current frame as it is."""
    from matplotlib.animation import FFMpegWriter, PillowWriter

    if fmt == "mp4":
        class _Mp4Writer(FFMpegWriter):
            def grab_frame(self, **savefig_kwargs: Any) -> None:
                proc = getattr(self, "_proc", None)
                if proc is None or proc.stdin is None:  # pragma: no cover - another matplotlib
                    super().grab_frame(**savefig_kwargs)  # a full redraw: the same picture, slower
                    return
                proc.stdin.write(scene.canvas.buffer_rgba())

        return _Mp4Writer(fps=fps, codec="h264",
                          extra_args=["-pix_fmt", "yuv420p", "-movflags", "+faststart", "-f", "mp4"])

    class _GifWriter(PillowWriter):
        """Keeps each frame as a palette image (a quarter of the memory of RGBA) and names the
        format (the temporary file's suffix is not .gif)."""

        def grab_frame(self, **savefig_kwargs: Any) -> None:
            from PIL import Image

            im = Image.frombuffer("RGBA", scene.size, bytes(scene.canvas.buffer_rgba()), "raw", "RGBA", 0, 1)
            self._frames.append(im.convert("RGB").quantize(colors=255))

        def finish(self) -> None:
            self._frames[0].save(self.outfile, format="GIF", save_all=True, append_images=self._frames[1:],
                                 duration=round(1000 / self.fps), loop=0)

    return _GifWriter(fps=fps)


def animate_run(
    run_dir: str | Path,
    out: str | Path | None = None,
    *,
    fps: float = 30,
    speed: float = 1.0,
    fmt: str | None = None,
    max_frames: int = DEFAULT_MAX_FRAMES,
    progress: bool = False,
    renderer: str = "auto",
) -> AnimationInfo:
    """Render a run folder to an MP4 (default) or a GIF animation.

    Parameters
    ----------
    run_dir
        A run folder (``timeseries.csv`` and ``run.json``), checked by :func:`load_run`.  A
        failed run's folder animates what was flown, and its title says how it ended.
    out
        The file to write, ending in ``.mp4`` or ``.gif``; its folder must exist.  Default:
        ``RUN_DIR/animation.mp4`` (``animation.gif`` with ``fmt="gif"``).  Written atomically
        (a temporary name beside it, then a rename).
    fps
        Frames per second of the video, in (0, 240].
    speed
        Simulated seconds per second of video, in (0, 1000].
    fmt
        ``"mp4"`` or ``"gif"``; by default taken from ``out``'s suffix (then it must agree).
    max_frames
        Most frames written, an integer in [1, 100000]; see the frame rule in the module
        docstring (past the cap the frames still span the whole flight).
    progress
        Print the frame count on stderr while rendering.
    renderer
        ``"auto"`` (default): MuJoCo's offscreen renderer (:mod:`birotor.animate_mujoco`) where
        it works here (:func:`birotor.animate_mujoco.probe`) and the run's vehicle can be
        rebuilt from ``run.json``, else matplotlib; ``"mujoco"``: MuJoCo or an error;
        ``"matplotlib"``: the matplotlib 3-D axes.  :attr:`AnimationInfo.renderer` says which
        drew the frames.

    Returns
    -------
    AnimationInfo

    Raises
    ------
    ConfigError
        Invalid options, run folder or output path (checked before anything is rendered), no
        ffmpeg for an MP4, or (``renderer="mujoco"``) no working offscreen OpenGL or a vehicle
        that cannot be rebuilt.  One line.
    RenderError
        ffmpeg or the GIF writer failed while writing.  One line.
    """
    fps_v, speed_v, max_frames_v, fmt_v = _check_options(fps, speed, max_frames, fmt)
    renderer_v = _check_renderer(renderer)
    track = load_run(run_dir)
    path, fmt_v = _output(track.run_dir, out, fmt_v)
    exe = _ffmpeg() if fmt_v == "mp4" else None
    plan = frame_plan(track, fps_v, speed_v, max_frames_v)
    scale = vehicle_scale(track)
    n = int(plan.rows.shape[0])
    if renderer_v != "matplotlib":
        size = _mujoco_render(track, plan, path, fmt_v, fps_v, exe, progress, forced=renderer_v == "mujoco")
        if size is not None:
            return AnimationInfo(path=path, n_frames=n, fps=fps_v, format=fmt_v,
                                 duration=float(plan.times[-1] - plan.times[0]), speed=plan.speed,
                                 vehicle_scale=scale, size=size, renderer="mujoco")

    import matplotlib

    with matplotlib.rc_context({"animation.ffmpeg_path": exe} if exe else {}):
        scene = _Scene(track, fmt_v, plan, scale)
        writer = _writer(fmt_v, fps_v, scene)
        step = max(1, n // 50)
        # matplotlib logs ffmpeg's stderr as a warning when it fails: the error below says it in one line
        log = logging.getLogger("matplotlib.animation")
        level = log.level
        log.setLevel(logging.ERROR)
        try:
            with atomic_path(path) as tmp, writer.saving(scene.fig, str(tmp), scene.dpi):
                for k in range(n):
                    scene.render(k)
                    writer.grab_frame()
                    if progress and (k % step == 0 or k == n - 1):
                        print(f"\rbirotor animate: frame {k + 1}/{n}", end="", file=sys.stderr, flush=True)
        except subprocess.CalledProcessError as exc:
            err = exc.stderr.decode(errors="replace") if isinstance(exc.stderr, bytes) else (exc.stderr or "")
            last = err.strip().splitlines()[-1] if err.strip() else f"exit status {exc.returncode}"
            raise RenderError(f"ffmpeg failed writing {file_label(path)}: {last[:200]}") from None
        except OSError as exc:  # a broken pipe to ffmpeg, a full disk
            raise RenderError(f"cannot write {file_label(path)}: {exc.strerror or exc}") from None
        finally:
            log.setLevel(level)
            if progress:
                print(file=sys.stderr)
    return AnimationInfo(path=path, n_frames=n, fps=fps_v, format=fmt_v,
                         duration=float(plan.times[-1] - plan.times[0]), speed=plan.speed,
                         vehicle_scale=scale, size=scene.size, renderer="matplotlib")


def _mujoco_render(track: RunTrack, plan: FramePlan, path: Path, fmt: str, fps: float, exe: str | None,
                   progress: bool, forced: bool) -> tuple[int, int] | None:
    """Render with MuJoCo; the frame size, or None where it cannot and ``forced`` is False."""
    from birotor import animate_mujoco as am

    found = am.probe()
    if not found.ok:
        if forced:
            raise ConfigError(f"--renderer mujoco: {am.unavailable_message(found)}")
        return None
    try:
        vehicle = am.vehicle_of_run(track.run_dir)
    except ConfigError as exc:
        if forced:
            raise ConfigError(f"--renderer mujoco: cannot rebuild the run's vehicle: {exc}") from None
        return None
    try:
        return am.render_run(track, vehicle, plan, path, fmt, fps, str(found.backend), exe, progress)
    except ConfigError as exc:  # MuJoCo cannot build this vehicle
        if forced:
            raise ConfigError(f"--renderer mujoco: {exc}") from None
        return None
    except (RuntimeError, ImportError, OSError) as exc:  # the OpenGL context; RenderError is not one
        if isinstance(exc, RenderError):
            raise
        if forced:
            raise ConfigError(f"--renderer mujoco: the {found.backend} OpenGL context failed: "
                              f"{' '.join(str(exc).split())[:200]}; {am.MISSING_HINT}") from None
        return None
