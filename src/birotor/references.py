"""Reference paths with analytic derivatives: circle eq. (89)/(90), paraboloid eq. (91), and more.

A reference is a frozen dataclass with a pure method ``sample(t) -> RefSample`` giving the
position and its first four time derivatives, and the yaw reference with two derivatives.
``t`` may be a scalar or an array.  The built-in analytic paths are sums of sinusoids per axis,
``c + sum_k A_k sin(w_k t + p_k)``, whose n-th derivative is ``A_k w_k^n sin(w_k t + p_k + n pi/2)``:
exact to every order.  :class:`Waypoints` turns a CSV of timed waypoints into a C2 piecewise
quintic path (continuous position, velocity and acceleration, at rest at both ends).
"""

from __future__ import annotations

import abc
import csv
import dataclasses
import math
from pathlib import Path
from typing import Any, ClassVar, NamedTuple

import jax.numpy as jnp
import numpy as np
from jax import Array

from birotor.config import ConfigError, build

Vec3 = tuple[Array, Array, Array]


class RefSample(NamedTuple):
    """Reference at one time: position ``p`` and derivatives ``v, a, j, s`` (3-tuples), yaw."""

    p: Vec3
    v: Vec3
    a: Vec3
    j: Vec3
    s: Vec3
    psi: Array
    psi_d: Array
    psi_dd: Array


# One axis of a harmonic path: constant, then (amplitude, angular frequency, phase) terms.
_Axis = tuple[float, tuple[tuple[float, float, float], ...]]


def _eval_axis(axis: _Axis, t: Array) -> tuple[Array, ...]:
    c, terms = axis
    zero = jnp.zeros_like(t)
    out = [zero + c, zero, zero, zero, zero]
    for A, w, ph in terms:
        arg = w * t + ph
        sn, cs = jnp.sin(arg), jnp.cos(arg)
        # d^n/dt^n A sin(arg) = A w^n sin(arg + n pi/2): sin, cos, -sin, -cos, sin
        out[0] = out[0] + A * sn
        out[1] = out[1] + A * w * cs
        out[2] = out[2] - A * w * w * sn
        out[3] = out[3] - A * w**3 * cs
        out[4] = out[4] + A * w**4 * sn
    return tuple(out)


class _Harmonic(abc.ABC):
    """Base of the analytic paths: given per axis by :meth:`axes`, with constant yaw ``yaw``."""

    yaw: float

    @abc.abstractmethod
    def axes(self) -> tuple[_Axis, _Axis, _Axis]:
        """Per axis: the constant and the (amplitude, angular frequency, phase) terms."""

    def sample(self, t: Array) -> RefSample:
        t = jnp.asarray(t, dtype=float)
        ex, ey, ez = (_eval_axis(a, t) for a in self.axes())
        zero = jnp.zeros_like(t)
        return RefSample(
            *((ex[n], ey[n], ez[n]) for n in range(5)), psi=zero + self.yaw, psi_d=zero, psi_dd=zero
        )


def _positive(obj: Any, source: str, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        if not v > 0:
            raise ConfigError(f"{source}: '{n}' must be positive, got {v!r}")


@dataclasses.dataclass(frozen=True)
class Circle(_Harmonic):
    """Circle of eq. (89)/(90): ``x = r sin(w t), y = r cos(w t), z = h`` with ``w = 2 pi/T``.

    Defaults are eq. (90): ``r = 10 m``, ``h = 10 m``, ``T = 16 pi s`` (``w = 1/8 rad/s``).
    Eq. (89) (the co-simulation case) is ``height = 3``.
    """

    radius: float = 10.0
    height: float = 10.0
    period: float = 16.0 * math.pi
    yaw: float = 0.0
    kind: ClassVar[str] = "circle"

    def validate(self, source: str) -> None:
        _positive(self, source, "radius", "period")

    def axes(self) -> tuple[_Axis, _Axis, _Axis]:
        w = 2.0 * math.pi / self.period
        return (
            (0.0, ((self.radius, w, 0.0),)),  # eq. (90) X_r
            (0.0, ((self.radius, w, math.pi / 2),)),  # eq. (90) Y_r = r cos(w t)
            (self.height, ()),  # eq. (90) Z_r
        )


@dataclasses.dataclass(frozen=True)
class Paraboloid(_Harmonic):
    """Paraboloid-hyperbolic (saddle) path of eq. (91).

    ``x = r sin(w t), y = r cos(w t), z = h + A sin(2 w t)`` with ``w = 2 pi / T``; defaults are
    eq. (91): ``r = 10``, ``h = 10``, ``A = 10``, ``T = 16 pi`` (``w = 1/8``, ``2w = 1/4``).
    """

    radius: float = 10.0
    height: float = 10.0
    amplitude: float = 10.0
    period: float = 16.0 * math.pi
    yaw: float = 0.0
    kind: ClassVar[str] = "paraboloid"

    def validate(self, source: str) -> None:
        _positive(self, source, "radius", "period")

    def axes(self) -> tuple[_Axis, _Axis, _Axis]:
        w = 2.0 * math.pi / self.period
        return (
            (0.0, ((self.radius, w, 0.0),)),  # eq. (91) X_r
            (0.0, ((self.radius, w, math.pi / 2),)),  # eq. (91) Y_r
            (self.height, ((self.amplitude, 2.0 * w, 0.0),)),  # eq. (91) Z_r
        )


@dataclasses.dataclass(frozen=True)
class Hover(_Harmonic):
    """Hold a fixed point ``(x, y, z)`` with yaw ``yaw``."""

    x: float = 0.0
    y: float = 0.0
    z: float = 1.0
    yaw: float = 0.0
    kind: ClassVar[str] = "hover"

    def validate(self, source: str) -> None:
        return None

    def axes(self) -> tuple[_Axis, _Axis, _Axis]:
        return ((self.x, ()), (self.y, ()), (self.z, ()))


@dataclasses.dataclass(frozen=True)
class FigureEight(_Harmonic):
    """Lemniscate of Gerono: ``x = s sin(w t), y = (s/2) sin(2 w t), z = h``, ``w = 2 pi/T``."""

    size: float = 5.0
    height: float = 5.0
    period: float = 30.0
    yaw: float = 0.0
    kind: ClassVar[str] = "figure8"

    def validate(self, source: str) -> None:
        _positive(self, source, "size", "period")

    def axes(self) -> tuple[_Axis, _Axis, _Axis]:
        w = 2.0 * math.pi / self.period
        return (
            (0.0, ((self.size, w, 0.0),)),
            (0.0, ((self.size / 2.0, 2.0 * w, 0.0),)),
            (self.height, ()),
        )


@dataclasses.dataclass(frozen=True)
class Waypoints:
    """A smooth path through timed waypoints: piecewise quintic, C2, at rest at both ends.

    Each segment is the quintic Hermite polynomial matching position, velocity and acceleration
    at its two knots; the knot velocities and accelerations are those of the clamped cubic
    spline through the waypoints (zero velocity at the ends), with zero acceleration at the two
    ends.  Position, velocity and acceleration are therefore continuous everywhere, including
    where the reference holds still before the first and after the last waypoint; jerk and snap
    are given analytically inside each segment.  Yaw, when given, is splined the same way.
    Build it with :func:`load_waypoints` from a CSV with a header ``t,x,y,z`` and optionally ``psi``.
    """

    times: tuple[float, ...]
    coeffs: tuple[tuple[tuple[float, ...], ...], ...]  # (4 axes, N-1 segments, 6 coeffs)
    file: str = ""
    kind: ClassVar[str] = "waypoints"

    def sample(self, t: Array) -> RefSample:
        t = jnp.asarray(t, dtype=float)
        knots = jnp.asarray(self.times)
        C = jnp.asarray(self.coeffs)  # (4, N-1, 6): sum_i c_i h^i
        tc = jnp.clip(t, knots[0], knots[-1])
        k = jnp.clip(jnp.searchsorted(knots, tc, side="right") - 1, 0, knots.shape[0] - 2)
        h = tc - knots[k]
        inside = (t >= knots[0]) & (t <= knots[-1])
        c = [C[:, k, i] for i in range(6)]  # each (4, ...)
        pos = c[0] + h * (c[1] + h * (c[2] + h * (c[3] + h * (c[4] + h * c[5]))))
        vel = c[1] + h * (2 * c[2] + h * (3 * c[3] + h * (4 * c[4] + h * 5 * c[5])))
        acc = 2 * c[2] + h * (6 * c[3] + h * (12 * c[4] + h * 20 * c[5]))
        jerk = jnp.where(inside, 6 * c[3] + h * (24 * c[4] + h * 60 * c[5]), 0.0)
        snap = jnp.where(inside, 24 * c[4] + h * 120 * c[5], 0.0)
        vel, acc = jnp.where(inside, vel, 0.0), jnp.where(inside, acc, 0.0)
        return RefSample(
            (pos[0], pos[1], pos[2]), (vel[0], vel[1], vel[2]), (acc[0], acc[1], acc[2]),
            (jerk[0], jerk[1], jerk[2]), (snap[0], snap[1], snap[2]), pos[3], vel[3], acc[3],
        )


def _quintic_segments(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Coefficients ``(N-1, 6)`` of the C2 quintic Hermite path of :class:`Waypoints`."""
    cub = _clamped_cubic(t, y)
    h = np.diff(t)
    v = np.append(cub[:, 1], 0.0)  # knot velocities (clamped: zero at both ends)
    a = np.append(2 * cub[:, 2], 0.0)  # knot accelerations of the cubic...
    a[0] = 0.0  # ...set to zero at the ends, where the path joins the hold
    out = np.zeros((h.size, 6))
    for i, T in enumerate(h):
        p0, p1, v0, v1, a0, a1 = y[i], y[i + 1], v[i], v[i + 1], a[i], a[i + 1]
        # quintic Hermite: match (p, v, a) at h = 0 and h = T
        d = p1 - p0 - v0 * T - 0.5 * a0 * T * T
        e = v1 - v0 - a0 * T
        f = a1 - a0
        c3 = (10 * d - 4 * e * T + 0.5 * f * T * T) / T**3
        c4 = (-15 * d + 7 * e * T - f * T * T) / T**4
        c5 = (6 * d - 3 * e * T + 0.5 * f * T * T) / T**5
        out[i] = (p0, v0, 0.5 * a0, c3, c4, c5)
    return out


def _clamped_cubic(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Coefficients ``(N-1, 4)`` of the clamped cubic spline (zero end slopes) through (t, y)."""
    n = t.size
    h = np.diff(t)
    if n == 2:
        dy = y[1] - y[0]
        return np.array([[y[0], 0.0, 3 * dy / h[0] ** 2, -2 * dy / h[0] ** 3]])
    # Solve for the knot second derivatives M with clamped ends (slope 0).
    A = np.zeros((n, n))
    rhs = np.zeros(n)
    A[0, 0], A[0, 1] = 2 * h[0], h[0]
    rhs[0] = 6 * ((y[1] - y[0]) / h[0])
    A[-1, -2], A[-1, -1] = h[-1], 2 * h[-1]
    rhs[-1] = 6 * (0.0 - (y[-1] - y[-2]) / h[-1])
    for i in range(1, n - 1):
        A[i, i - 1], A[i, i], A[i, i + 1] = h[i - 1], 2 * (h[i - 1] + h[i]), h[i]
        rhs[i] = 6 * ((y[i + 1] - y[i]) / h[i] - (y[i] - y[i - 1]) / h[i - 1])
    M = np.linalg.solve(A, rhs)
    c0 = y[:-1]
    c1 = (y[1:] - y[:-1]) / h - h * (2 * M[:-1] + M[1:]) / 6
    c2 = M[:-1] / 2
    c3 = (M[1:] - M[:-1]) / (6 * h)
    return np.stack([c0, c1, c2, c3], axis=1)


def load_waypoints(path: str | Path) -> Waypoints:
    """Read ``t,x,y,z[,psi]`` waypoints from a CSV file into a :class:`Waypoints` reference."""
    p = Path(path)
    try:
        with p.open(newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError:
        raise ConfigError(f"{p}: cannot read waypoint file") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not a text (UTF-8) CSV file") from None
    if not rows:
        raise ConfigError(f"{p}: empty waypoint file")
    header = [h.strip() for h in rows[0]]
    if header[:4] != ["t", "x", "y", "z"] or header[4:] not in ([], ["psi"]):
        raise ConfigError(f"{p}: header must be 't,x,y,z' or 't,x,y,z,psi', got {','.join(header)!r}")
    data = []
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise ConfigError(f"{p}:{lineno}: expected {len(header)} values, got {len(row)}")
        try:
            vals = [float(c) for c in row]
        except ValueError:
            raise ConfigError(f"{p}:{lineno}: not a number in {row!r}") from None
        if not all(math.isfinite(v) for v in vals):
            raise ConfigError(f"{p}:{lineno}: non-finite value in {row!r}")
        data.append(vals)
    arr = np.array(data)
    if arr.shape[0] < 2:
        raise ConfigError(f"{p}: need at least 2 waypoints, got {arr.shape[0]}")
    t = arr[:, 0]
    if np.any(np.diff(t) <= 0):
        bad = int(np.argmax(np.diff(t) <= 0)) + 3
        raise ConfigError(f"{p}:{bad}: times must increase strictly")
    cols = [arr[:, i] for i in range(1, 4)] + [arr[:, 4] if arr.shape[1] == 5 else np.zeros_like(t)]
    coeffs = np.stack([_quintic_segments(t, c) for c in cols])
    return Waypoints(
        times=tuple(t.tolist()),
        coeffs=tuple(tuple(tuple(seg) for seg in ax.tolist()) for ax in coeffs),
        file=str(p),
    )


REFERENCES: dict[str, type] = {c.kind: c for c in (Circle, Paraboloid, Hover, FigureEight)}
TRAJECTORY_NAMES = (*REFERENCES, "waypoints")


def make_reference(kind: str, params: dict[str, Any] | None = None, source: str = "trajectory") -> Any:
    """Build a reference by name with parameters (strictly checked).

    ``kind`` is one of ``circle, paraboloid, hover, figure8, waypoints``; for ``waypoints`` the
    parameter ``file`` names the CSV.
    """
    params = dict(params or {})
    if kind == "waypoints":
        file = params.pop("file", None)
        if params:
            key = next(iter(params))
            raise ConfigError(f"{source}: unknown key '{key}' for waypoints (only 'file')")
        if not isinstance(file, str):
            raise ConfigError(f"{source}: waypoints need 'file' = path of a t,x,y,z CSV")
        return load_waypoints(file)
    if kind not in REFERENCES:
        from birotor.config import suggest

        raise ConfigError(
            f"{source}: unknown trajectory {kind!r}{suggest(kind, TRAJECTORY_NAMES)}; "
            f"choose from {', '.join(TRAJECTORY_NAMES)}"
        )
    return build(REFERENCES[kind], params, source)


def reference_to_dict(ref: Any) -> dict[str, Any]:
    """Resolved parameters of a reference, for ``run.json``."""
    if isinstance(ref, Waypoints):
        return {"kind": "waypoints", "file": ref.file, "n_waypoints": len(ref.times)}
    return {"kind": ref.kind, **dataclasses.asdict(ref)}
