"""Visualisation of run folders: ``birotor animate`` as a library.

Its modules, each importing only those above it in this list: :mod:`~birotor.viz.track` (read a
run folder into arrays), :mod:`~birotor.viz.scene` (frames, vehicle scale and geometry, title),
:mod:`~birotor.viz.writer` (the one MP4/GIF writer), :mod:`~birotor.viz.mpl` and
:mod:`~birotor.viz.mujoco` (the two renderers), :mod:`~birotor.viz.animate` (:func:`animate_run`).
"""

from birotor.viz.animate import DEFAULT_MAX_FRAMES, RENDERERS, AnimationInfo, animate_run
from birotor.viz.scene import FramePlan, describe, frame_count, frame_plan, vehicle_geometry, vehicle_scale
from birotor.viz.track import REQUIRED_COLUMNS, RunTrack, load_run, read_timeseries, vehicle_of_run
from birotor.viz.writer import FORMATS, RenderError

__all__ = ["DEFAULT_MAX_FRAMES", "FORMATS", "RENDERERS", "REQUIRED_COLUMNS", "AnimationInfo", "FramePlan",
           "RenderError", "RunTrack", "animate_run", "describe", "frame_count", "frame_plan", "load_run",
           "read_timeseries", "vehicle_geometry", "vehicle_of_run", "vehicle_scale"]
