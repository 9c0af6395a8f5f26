"""``animate_run``: a run folder to an MP4 or a GIF, with MuJoCo where it renders, else matplotlib."""

from __future__ import annotations

import dataclasses
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from birotor.config import Bound, ConfigError, check_float, check_path, file_label, shorten
from birotor.files import atomic_path
from birotor.viz.scene import frame_plan, frame_size, vehicle_scale
from birotor.viz.track import load_run
from birotor.viz.writer import FORMATS, RenderError, Writer, ffmpeg_exe

FPS_BOUND = Bound(gt=0, le=240, why="frames per second of the video")
SPEED_BOUND = Bound(gt=0, le=1000, why="simulated seconds per second of video")
MAX_FRAMES_RANGE = (1, 100_000)
DEFAULT_MAX_FRAMES = 1500
#: ``auto``: MuJoCo where its offscreen renderer works here and rebuilds the run's vehicle, else
#: matplotlib.
RENDERERS = ("auto", "mujoco", "matplotlib")
#: Files of a run folder that an animation never overwrites.
RUN_FILES = ("timeseries.parquet", "timeseries.csv", "run.json", "metrics.json", "waypoints.csv")


@dataclasses.dataclass(frozen=True)
class AnimationInfo:
    """What :func:`animate_run` wrote: the file, its frames and frame rate, the format, the
    simulated time from first to last frame (s), the speed shown (simulated s per video s: the
    requested one unless the frame cap applied), the vehicle's drawn scale, ``(width, height)``
    in pixels and the renderer that drew it (``"mujoco"`` or ``"matplotlib"``)."""

    path: Path
    n_frames: int
    fps: float
    format: str
    duration: float
    speed: float
    vehicle_scale: float
    size: tuple[int, int]
    renderer: str


def _choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value.lower() not in choices:
        raise ConfigError(f"animate_run: '{name}' must be one of {', '.join(choices)}, got "
                          f"{shorten(value)}")
    return value.lower()


def _max_frames(value: Any) -> int:
    lo, hi = MAX_FRAMES_RANGE
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or not lo <= value <= hi:
        raise ConfigError(f"animate_run: 'max_frames' must be an integer in [{lo}, {hi}], got "
                          f"{shorten(value)}")
    return int(value)


def _output(run_dir: Path, out: Any, fmt: str | None) -> tuple[Path, str]:
    """The checked output path and format."""
    if out is None:
        fmt = fmt or "mp4"
        return run_dir / f"animation.{fmt}", fmt
    p = check_path(out, "--out")
    where = f"--out {file_label(p)}"
    suffix = p.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise ConfigError(f"{where}: the file name must end in .mp4 or .gif, got "
                          f"{shorten(p.suffix or p.name)}")
    if fmt is not None and fmt != suffix[1:]:
        raise ConfigError(f"{where}: a {suffix} file name, but the format asked is {fmt!r}")
    try:
        if not p.parent.is_dir():
            why = "is not a folder" if p.parent.exists() else "does not exist"
            raise ConfigError(f"{where}: folder {file_label(p.parent)} {why}")
        if p.is_dir():
            raise ConfigError(f"{where}: is a folder")
        if p.exists() and not p.is_file():
            raise ConfigError(f"{where}: exists and is not a regular file")
        for name in RUN_FILES:
            if p.exists() and (run_dir / name).exists() and os.path.samefile(run_dir / name, p):
                raise ConfigError(f"{where}: refusing to overwrite the run's own {name}")
        probe = p.parent / f".birotor-write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f"{where}: cannot write to {file_label(p.parent)}: {exc.strerror or exc}") from None
    return p, suffix[1:]


def animate_run(run_dir: str | Path, out: str | Path | None = None, *, fps: float = 30, speed: float = 1.0,
                fmt: str | None = None, max_frames: int = DEFAULT_MAX_FRAMES, progress: bool = False,
                renderer: str = "auto") -> AnimationInfo:
    """Render a run folder (:func:`~birotor.viz.track.load_run`) to an MP4 (default) or a GIF.

    A failed run animates what was flown, and its title says how it ended.

    Parameters
    ----------
    out
        ``.mp4`` or ``.gif`` in an existing folder (default ``RUN_DIR/animation.mp4``, or
        ``.gif`` with ``fmt="gif"``); written atomically.
    fps, speed
        Frames per second of the video, in (0, 240]; simulated seconds per second, in (0, 1000].
    fmt
        ``"mp4"`` or ``"gif"``; by default from ``out``'s suffix (then they must agree).
    max_frames
        Most frames, an integer in [1, 100000]; past it the frames still span the flight
        (:mod:`birotor.viz.scene`).
    progress
        Print the frame count on stderr.
    renderer
        ``"auto"``: MuJoCo (:mod:`birotor.viz.mujoco`) where it works and can rebuild the run's
        vehicle, else matplotlib; ``"mujoco"``: MuJoCo or an error; ``"matplotlib"``.

    Raises
    ------
    ConfigError
        Invalid options, run folder or output path (before anything is rendered), no ffmpeg for
        an MP4, or (``renderer="mujoco"``) no MuJoCo rendering.  One line.
    RenderError
        ffmpeg or the GIF writer failed.  One line.
    """
    src = "animate_run"
    fps_v, speed_v = check_float("fps", fps, src, FPS_BOUND), check_float("speed", speed, src, SPEED_BOUND)
    options = {"fps": fps_v, "speed": speed_v, "max_frames": _max_frames(max_frames)}
    fmt_v = None if fmt is None else _choice("fmt", fmt, FORMATS)
    renderer_v = _choice("renderer", renderer, RENDERERS)
    track = load_run(run_dir)
    path, fmt_v = _output(track.run_dir, out, fmt_v)
    options["exe"] = ffmpeg_exe() if fmt_v == "mp4" else None
    plan = frame_plan(track, fps_v, speed_v, options["max_frames"])
    n = len(plan.rows)

    def on_frame(k: int) -> None:  # k frames written
        if progress and ((k - 1) % max(1, n // 50) == 0 or k == n):
            print(f"\rbirotor animate: frame {k}/{n}", end="", file=sys.stderr, flush=True)

    # MuJoCo's camera follows the vehicle, drawn at its real size; matplotlib shows the whole
    # scene, the vehicle enlarged where it would be too small to see (scene.vehicle_scale)
    info = AnimationInfo(path, n, fps_v, fmt_v, float(plan.times[-1] - plan.times[0]), plan.speed,
                         1.0, frame_size(fmt_v), "mujoco")
    try:
        if renderer_v != "matplotlib":
            from birotor.viz import mujoco

            found = mujoco.probe()
            try:
                if not found.ok:
                    raise ConfigError(f"--renderer mujoco: {mujoco.MISSING_HINT}"
                                      + (f" ({found.reason[:300]})" if found.reason else ""))
                with atomic_path(path) as tmp:
                    mujoco.render_run(track, tmp, path, fmt_v, options, str(found.backend), on_frame)
                return info
            except ConfigError:
                if renderer_v == "mujoco":
                    raise
        from birotor.viz.mpl import Scene

        scale = vehicle_scale(track)
        scene = Scene(track, fmt_v, plan, scale)
        with atomic_path(path) as tmp, Writer(tmp, fmt_v, fps_v, scene.size, path, options["exe"]) as writer:
            for k in range(n):
                writer.write(scene.render(k))
                on_frame(k + 1)
        return dataclasses.replace(info, size=scene.size, renderer="matplotlib", vehicle_scale=scale)
    except OSError as exc:  # a full disk
        raise RenderError(f"cannot write {file_label(path)}: {exc.strerror or exc}") from None
    finally:
        if progress:
            print(file=sys.stderr)
