"""``birotor animate RUN_DIR``: a 3-D animation (MP4 or GIF) of a run folder.

Exit codes as for every command (see :mod:`birotor.cli`): 0 written; 2 a usage or input error
(one line); 1 the rendering failed (ffmpeg failed, the disk filled up: one line).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any


def _bounded(name: str, high: float):
    """argparse type: a finite number in ``(0, high]`` (the style of :func:`birotor.cli.number`)."""
    from birotor.cli import number
    from birotor.config import shorten

    conv = number(name)

    def check(text: str) -> float:
        v = conv(text)
        if v > high:
            raise argparse.ArgumentTypeError(f"{name} must be a finite number in (0, {high:g}], "
                                             f"got {shorten(text)}")
        return v
    return check


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add the ``animate`` sub-command to the argparse sub-parsers object ``sub``."""
    from birotor.cli import number
    from birotor.viz.animate import (
        DEFAULT_MAX_FRAMES,
        FORMATS,
        FPS_BOUND,
        MAX_FRAMES_RANGE,
        RENDERERS,
        SPEED_BOUND,
    )

    a = sub.add_parser("animate", help="render a run folder to a 3-D animation (MP4 or GIF)",
                       description="Render a run folder (from 'birotor simulate --out DIR') to a 3-D "
                       "animation: the vehicle with its arms and tilting rotors, the reference path, the "
                       "path flown and a clock.  A failed run animates what was flown.")
    a._sub = "animate"  # type: ignore[attr-defined]
    a.add_argument("run_dir", metavar="RUN_DIR", help="run folder holding its time series "
                   "(timeseries.parquet or .csv) and run.json")
    a.add_argument("--out", metavar="FILE", help="output file, .mp4 or .gif (default RUN_DIR/animation.mp4, "
                   "or animation.gif with --gif)")
    a.add_argument("--fps", type=_bounded("--fps", FPS_BOUND.le), default=30.0,
                   help=f"frames per second of the video, in (0, {FPS_BOUND.le:g}] (30)")
    a.add_argument("--speed", type=_bounded("--speed", SPEED_BOUND.le), default=1.0,
                   help=f"simulated seconds per second of video, in (0, {SPEED_BOUND.le:g}] (1)")
    fmt = a.add_mutually_exclusive_group()
    fmt.add_argument("--format", choices=FORMATS, dest="format", help="mp4 or gif (default: from --out, "
                     "else mp4)")
    fmt.add_argument("--gif", action="store_const", const="gif", dest="format", help="same as --format gif")
    lo, hi = MAX_FRAMES_RANGE
    a.add_argument("--max-frames", type=number("--max-frames", True, lo, hi + 1), default=DEFAULT_MAX_FRAMES,
                   help=f"most frames written, {lo} to {hi} ({DEFAULT_MAX_FRAMES}); a longer flight is "
                   "then shown faster, its frames still spanning the whole flight")
    a.add_argument("--renderer", choices=RENDERERS, default="auto",
                   help="auto (default): MuJoCo's offscreen renderer where it works headless here (EGL or "
                   "OSMesa), else matplotlib; mujoco: MuJoCo or an error; matplotlib: a matplotlib 3-D plot")
    a.add_argument("--quiet", action="store_true", help="print nothing on success")
    return a


def cmd_animate(args: argparse.Namespace) -> int:
    """Run ``birotor animate``; a :class:`~birotor.config.ConfigError` propagates to ``main``."""
    from birotor.viz import RenderError, animate_run

    try:
        info = animate_run(args.run_dir, args.out, fps=args.fps, speed=args.speed, fmt=args.format,
                           max_frames=args.max_frames, progress=not args.quiet and sys.stderr.isatty(),
                           renderer=args.renderer)
    except RenderError as exc:
        print(f"birotor: error: {exc}", file=sys.stderr)
        return 1
    if not args.quiet:
        print(f"wrote {info.path} ({info.n_frames} frames, {info.renderer} renderer)")
    return 0
