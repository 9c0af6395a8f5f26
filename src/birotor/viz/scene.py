"""What every renderer of a run draws, as pure numpy: frames, vehicle scale, geometry, title.

Frames (:func:`frame_plan`)
---------------------------
Let ``T = t_last - t_first`` be the time flown (a failed run's folder holds its valid rows, so
it animates what was flown).  Then ``n_frames = min(floor(T * fps / speed + 1e-9) + 1,
max_frames)`` (the ``1e-9`` absorbs rounding where ``T * fps / speed`` is whole).  Frame ``k`` is
at ``t_first + k * h`` with ``h = speed / fps`` -- unless the cap applies: then ``h = T /
(max_frames - 1)``, so that the frames still span the flight and the video plays faster
(:attr:`FramePlan.speed`).  Each frame shows the last logged row at or before its time (within
1e-9 of the time scale).

Vehicle scale (:func:`vehicle_scale`)
-------------------------------------
The scene size is the largest extent over x, y, z of the flown and reference paths.  A vehicle
whose arm ``|(xc, l, zc)|`` is below :data:`MIN_ARM_FRACTION` of it is drawn larger, by the
smallest of 1, 2, 5, 10, 20, ... that makes the arm at least :data:`TARGET_ARM_FRACTION` of the
scene; the frame then says ``vehicle drawn x N``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from birotor.viz.track import RunTrack

#: Frame size: a figure of FIGSIZE inches at DPI dots per inch, 800 x 600 px for an MP4 and
#: 480 x 360 px for a GIF (whose frames are all held in memory until it is written).
FIGSIZE = (8.0, 6.0)
DPI = {"mp4": 100, "gif": 60}
MIN_ARM_FRACTION = 0.02
TARGET_ARM_FRACTION = 0.05
#: Drawn rotor disc radius and thrust-axis length, in arm lengths l (illustrative: a vehicle
#: file has no rotor radius); points of each disc.
DISC_RADIUS = 0.3
AXIS_LENGTH = 0.6
DISC_POINTS = 33
_EPS = 1e-9


def frame_size(fmt: str) -> tuple[int, int]:
    """``(width, height)`` in pixels of the frames of an ``"mp4"`` or a ``"gif"``."""
    return round(FIGSIZE[0] * DPI[fmt]), round(FIGSIZE[1] * DPI[fmt])


@dataclasses.dataclass(frozen=True)
class FramePlan:
    """The frames: their simulated times, the rows shown, the interval ``h`` (s) and the speed shown."""

    times: np.ndarray
    rows: np.ndarray
    interval: float
    speed: float

    @property
    def clock_decimals(self) -> int:
        """Decimals of the clock that tell frames apart (1 to 3)."""
        return max(1, min(3, math.ceil(-math.log10(self.interval)))) if self.interval > 0 else 3


def _uncapped_count(flown: float, fps: float, speed: float, limit: int) -> int:
    """``floor(flown * fps / speed + 1e-9) + 1``, or ``limit + 1`` where that is larger (or inf)."""
    x = flown * fps / speed
    return math.floor(x + _EPS) + 1 if x < limit else int(limit) + 1


def frame_count(flown: float, fps: float, speed: float, max_frames: int) -> int:
    """``min(floor(flown * fps / speed + 1e-9) + 1, max_frames)``."""
    return min(_uncapped_count(flown, fps, speed, max_frames), int(max_frames))


def frame_plan(track: RunTrack, fps: float, speed: float, max_frames: int) -> FramePlan:
    """The frames' times and the logged rows they show (the rule of the module docstring)."""
    uncapped = _uncapped_count(track.flown, fps, speed, max_frames)
    n = min(uncapped, int(max_frames))
    if uncapped > n:
        h = track.flown / (n - 1) if n > 1 else 0.0
    else:
        h = speed / fps
    times = track.t[0] + h * np.arange(n)
    tol = _EPS * max(1.0, abs(float(track.t[0])), abs(float(track.t[-1])))
    rows = np.clip(np.searchsorted(track.t, times + tol, side="right") - 1, 0, track.n_rows - 1)
    return FramePlan(times=times, rows=rows, interval=float(h), speed=float(h * fps) if h > 0 else speed)


def rotation_matrices(euler: np.ndarray) -> np.ndarray:
    """``R_B^G = Rz(psi) Ry(theta) Rx(phi)`` of ``euler`` ``(..., 3)``: ``(..., 3, 3)``; the numpy
    twin of :func:`birotor.dynamics.rotation_matrix` (eq. 1, errata E1)."""
    cf, sf = np.cos(euler[..., 0]), np.sin(euler[..., 0])
    ct, st = np.cos(euler[..., 1]), np.sin(euler[..., 1])
    cp, sp = np.cos(euler[..., 2]), np.sin(euler[..., 2])
    rows = ((cp * ct, cp * st * sf - sp * cf, cf * st * cp + sf * sp),
            (sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf),
            (-st, ct * sf, ct * cf))
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def bounds(track: RunTrack, reach: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Low and high corners of the flown and reference paths, and the half side of a cube around
    them with room ``1.1 * reach`` for the drawn vehicle."""
    pts = np.concatenate([track.position, track.reference])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return lo, hi, 0.5 * float(np.max(hi - lo)) + 1.1 * reach


def vehicle_scale(track: RunTrack) -> float:
    """The factor the vehicle is drawn at (the rule of the module docstring)."""
    lo, hi, _ = bounds(track, 0.0)
    size = float(np.max(hi - lo))
    if track.arm >= MIN_ARM_FRACTION * size:
        return 1.0
    return nice_ceil(TARGET_ARM_FRACTION * size / track.arm)


def nice_ceil(x: float) -> float:
    """The smallest of ..., 0.1, 0.2, 0.5, 1, 2, 5, 10, ... that is at least ``x`` (> 0)."""
    k = math.floor(math.log10(x))
    return next(m * 10.0 ** k for m in (1, 2, 5, 10) if m * 10.0 ** k >= x * (1 - 1e-12))


def nice_floor(x: float) -> float:
    """The largest of ..., 0.1, 0.2, 0.5, 1, 2, 5, 10, ... at most ``x`` (> 0)."""
    k = math.floor(math.log10(x))
    return next(m * 10.0 ** k for m in (5, 2, 1) if m * 10.0 ** k <= x * (1 + 1e-12))


def sample(n: int, limit: int) -> np.ndarray:
    """At most about ``limit`` increasing indices of ``range(n)``, the first and last included."""
    idx = np.arange(0, n, max(1, math.ceil(n / limit)))
    return idx if idx[-1] == n - 1 else np.append(idx, n - 1)


def vehicle_geometry(track: RunTrack, rows: np.ndarray, scale: float = 1.0) -> dict[str, np.ndarray]:
    """The drawn vehicle at ``rows``, in frame G (m); each array is ``(len(rows), k, 3)``.

    ``arms``: hub 1, centre of mass, hub 2; ``nose``: the centre of mass and a point ``l / 2``
    ahead on ``x_B``; ``axis1``, ``axis2``: hub to the end of the thrust axis ``(sin tilt_i, 0,
    cos tilt_i)``; ``disc1``, ``disc2``: closed circles of the discs, perpendicular to that axis.
    Body-frame offsets are multiplied by ``scale``.
    """
    rows = np.asarray(rows)
    p, R, tilt, n = track.position[rows], rotation_matrices(track.euler[rows]), track.tilt[rows], len(rows)

    def to_g(body: np.ndarray) -> np.ndarray:  # body-frame points (k, 3) or (n, k, 3) to G: (n, k, 3)
        body = np.broadcast_to(body, (n, *body.shape[-2:]))
        return p[:, None, :] + scale * np.einsum("nij,nkj->nki", R, body)

    hubs = np.array([[track.xc, track.l, track.zc], [track.xc, -track.l, track.zc]])
    out = {"arms": to_g(np.array([hubs[0], [0.0, 0.0, 0.0], hubs[1]])),
           "nose": to_g(np.array([[0.0, 0.0, 0.0], [0.5 * track.l, 0.0, 0.0]]))}
    ang = np.linspace(0.0, 2.0 * np.pi, DISC_POINTS)[None, :, None]
    for i in (0, 1):
        s, c, zero = np.sin(tilt[:, i]), np.cos(tilt[:, i]), np.zeros(n)
        axis = np.stack([s, zero, c], axis=-1)[:, None, :]     # the rotor axis in B
        e1 = np.stack([c, zero, -s], axis=-1)[:, None, :]      # perpendicular to it, in the x-z plane
        e2 = np.array([0.0, 1.0, 0.0])
        out[f"axis{i + 1}"] = to_g(hubs[i] + np.concatenate([0 * axis, AXIS_LENGTH * track.l * axis], axis=1))
        out[f"disc{i + 1}"] = to_g(hubs[i] + DISC_RADIUS * track.l * (np.cos(ang) * e1 + np.sin(ang) * e2))
    return out


def _plain(text: str, limit: int) -> str:
    """One printable line of at most ``limit`` characters."""
    t = " ".join("".join(ch if ch.isprintable() else " " for ch in text).split())
    return t if len(t) <= limit else t[: limit - 3] + "..."


def describe(track: RunTrack) -> str:
    """The title of an animation: what ran and how it ended (one line, two for a failed run with
    a reason)."""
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
