"""Wind and external loads: constant wind, Dryden turbulence, a 1-cosine gust, an external force
and torque.

The paper flies in still air.  A :class:`WindModel` (the ``[wind]`` table of a run config;
still air by default, and then nothing changes) gives the air a velocity ``w(t)`` (world frame)

.. math:: w(t) = \\bar w + R_w\\, (u_g, v_g, w_g)(t) + g(t),

the mean wind ``\\bar w``, Dryden turbulence ``(u_g, v_g, w_g)`` along the mean wind, across it
and vertical (``R_w``), and a gust ``g``.  It acts through the translational friction of
eq. (15) on the **air-relative** velocity, ``F = -\\gamma \\odot (v - w)``: the plants receive the
external force ``\\gamma \\odot w`` (world frame; exact, since eq. 15 is linear in the velocity),
plus the external force and torque of the table.  With Table 1's ``gamma = 0`` (the paper gives
no values) wind does not move the vehicle: give ``gamma_x, gamma_y, gamma_z`` in the vehicle.

**Dryden turbulence** (MIL-F-8785C, section 3.7.2, low altitude; MIL-HDBK-1797 gives the same
forms).  With ``h`` the altitude in feet (clamped to [10, 1000] ft, the range of the low-altitude
model) and ``W_20`` the wind speed at 20 ft (light 15 kn, moderate 30 kn, severe 45 kn):

.. math:: L_w = h,\\quad L_u = L_v = \\frac{h}{(0.177 + 0.000823 h)^{1.2}},\\quad
          \\sigma_w = 0.1 W_{20},\\quad \\sigma_u = \\sigma_v = \\frac{\\sigma_w}{(0.177 + 0.000823 h)^{0.4}}

and the spectra (``T = L / V``) of the shaping filters driven by white noise

.. math:: H_u(s) \\propto \\frac{1}{1 + T_u s},\\qquad
          H_{v,w}(s) \\propto \\frac{1 + \\sqrt{3}\\, T s}{(1 + T s)^2},

each scaled to its variance ``sigma^2``.  The frozen-turbulence form turns distance into time
with the speed ``V`` of the air past the vehicle.  **At hover that speed is the wind's, not the
vehicle's**: here ``V = max(|mean|, airspeed_min)`` (default ``airspeed_min = 1 m/s``), constant
over the run, so the turbulence is a stationary process of known spectrum even at hover.  The
filters are discretized exactly at the control period (matrix exponential and the discrete
covariance of the white noise: Van Loan's method) and start in their stationary distribution;
their state lives in the simulator's loop, so a run is never restarted in the middle, and the
noise of step ``k`` comes from the run's key folded with ``k`` (:mod:`birotor.sensors`).

**Gust**: ``g(t) = gust (1 - cos(2 pi (t - t_g) / T_g)) / 2`` for ``t_g <= t <= t_g + T_g``
(MIL-F-8785C 3.7.3), ``gust`` a vector (m/s, world).

**External load**: ``force`` (world, N) and ``torque`` (body, N m) applied for
``load_start <= t < load_end``; and/or a time profile (``load_file``, a CSV with the header
``t,fx,fy,fz`` or ``t,fx,fy,fz,mx,my,mz``, or ``load_profile``, the same rows inline),
piecewise linear between its rows and zero before the first and after the last.  The two add.
A run's ``run.json`` records the profile inline (``load_profile``), so it repeats without the
file.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import operator
from collections.abc import Sequence
from typing import Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from birotor import noise, trig
from birotor.components import Component
from birotor.config import (
    Bound,
    ConfigError,
    Validated,
    check_float,
    param,
    parse_number,
    read_csv_rows,
    shorten,
    source_of,
    suggest,
)
from birotor.plants.base import External

KNOT = 0.514444  # m/s
FOOT = 0.3048  # m
#: Wind speed at 20 ft of MIL-F-8785C's turbulence levels (m/s).
W20 = {"none": 0.0, "light": 15 * KNOT, "moderate": 30 * KNOT, "severe": 45 * KNOT}
_KEYS = ("mean", "turbulence", "w20", "altitude", "airspeed_min", "gust", "gust_start", "gust_length",
         "force", "torque", "load_start", "load_end", "load_file", "load_profile")
#: Largest external-load profile (rows; the profile is a constant of the compiled loop).
MAX_PROFILE_ROWS = 100_000
MAX_PROFILE_BYTES = 16 * 2**20
#: Bounds of a profile's times (s) and loads (N, N m), as for the constant load.
MAX_PROFILE_TIME, MAX_LOAD = 1e7, 1e6
PROFILE_HEADERS = (("t", "fx", "fy", "fz"), ("t", "fx", "fy", "fz", "mx", "my", "mz"))


@dataclasses.dataclass(frozen=True)
class WindModel(Validated, Component):
    """Wind and external loads (static; see the module's docstring).  A loop
    :class:`~birotor.components.Component`: its state is the turbulence filters' (its stream:
    ``"wind"``), its load the force and torque of :meth:`load`.  Built in Python it is checked
    as a ``[wind]`` table is (:func:`wind_from_mapping`)."""

    mean: tuple[float, float, float] = param((0.0, 0.0, 0.0), ge=-100.0, le=100.0,
                                             why="a mean wind (m/s) within +-100")
    #: m/s; 0: no turbulence
    w20: float = param(0.0, ge=0.0, le=100.0, why="the wind at 20 ft (m/s), 0 for none")
    altitude: float = param(6.096, ge=0.0, le=1e4, why="an altitude (m)")  # 20 ft
    airspeed_min: float = param(1.0, ge=0.1, le=100.0, why="a speed (m/s)")
    gust: tuple[float, float, float] = param((0.0, 0.0, 0.0), ge=-100.0, le=100.0,
                                             why="a gust amplitude (m/s) within +-100")
    gust_start: float = param(0.0, ge=0.0, le=1e6, why="a time (s)")
    gust_length: float = param(1.0, ge=1e-3, le=1e4, why="a duration (s)")
    force: tuple[float, float, float] = param((0.0, 0.0, 0.0), ge=-MAX_LOAD, le=MAX_LOAD,
                                              why="a force (N) within +-1e6")
    torque: tuple[float, float, float] = param((0.0, 0.0, 0.0), ge=-MAX_LOAD, le=MAX_LOAD,
                                               why="a torque (N m) within +-1e6")
    load_start: float = param(0.0, ge=0.0, le=1e6, why="a time (s)")
    load_end: float = param(math.inf, ge=0.0, le=1e6, allow_inf=True, why="a time (s), or inf")
    #: rows ``(t, fx, fy, fz, mx, my, mz)`` of an external-load profile (world force, body
    #: torque), piecewise linear, zero outside ``[t_first, t_last]``; ``()``: none
    load_profile: tuple[tuple[float, ...], ...] = ()

    def validate(self, source: str) -> None:
        """Cross-field rules; the profile's rows as :func:`load_profile_rows` checks a file's."""
        if not self.load_end > self.load_start:
            raise ConfigError(f"{source}: 'load_end' ({self.load_end:g}) must be after 'load_start' "
                              f"({self.load_start:g})")
        if self.load_profile:
            rows = load_profile_rows(list(self.load_profile), f"{source} 'load_profile'")
            if any(len(r) != 7 for r in self.load_profile):
                object.__setattr__(self, "load_profile", rows)  # rows of 4 get their zero torque

    @property
    def still(self) -> bool:
        """No wind and no load (then nothing changes)."""
        return (not any(self.mean) and self.w20 == 0 and not any(self.gust) and not any(self.force)
                and not any(self.torque) and not self.load_profile)

    @property
    def turbulent(self) -> bool:
        return self.w20 > 0

    @property
    def moves_air(self) -> bool:
        """A mean wind, turbulence or a gust (not only an external load)."""
        return bool(any(self.mean) or self.w20 > 0 or any(self.gust))

    def describe(self) -> str:
        """The air in a few words, for titles and summaries (``"still air"`` when still)."""
        parts = []
        if any(self.mean):
            parts.append("mean wind (" + ", ".join(f"{c:g}" for c in self.mean) + ") m/s")
        if self.w20 > 0:
            parts.append(f"Dryden turbulence, w20 = {self.w20:g} m/s")
        if any(self.gust):
            parts.append("gust (" + ", ".join(f"{c:g}" for c in self.gust)
                         + f") m/s at {self.gust_start:g} s")
        if any(self.force) or any(self.torque) or self.load_profile:
            parts.append("external load")
        return "; ".join(parts) or "still air"

    def check_acts(self, vehicle: Any, source: str = "wind") -> None:
        """Refuse, in one line, a wind that moves the air around a vehicle with no drag at all
        (``gamma_x = gamma_y = gamma_z = 0``, no rotor or body drag, in every run): it would fly
        exactly the still-air run."""
        if not self.moves_air:
            return
        names = ("gamma_x", "gamma_y", "gamma_z", "rotor_drag", "body_drag_x")
        if any(np.any(np.asarray(getattr(vehicle, n), dtype=float) > 0) for n in names):
            return
        raise ConfigError(f"{source}: the wind ({self.describe()}) cannot act on this vehicle: it has "
                          "no drag (gamma_x = gamma_y = gamma_z = 0, rotor_drag = 0, body_drag_* = 0, "
                          "as in Table 1), so the run would be the still-air one; give the vehicle "
                          "drag coefficients (docs/wind.md) or fly without wind")

    @property
    def speed(self) -> float:
        """``V``: the speed of the air past the vehicle for the frozen-turbulence form."""
        return max(math.sqrt(sum(c * c for c in self.mean)), self.airspeed_min)

    def scales(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """``(L_u, L_v, L_w)`` (m) and ``(sigma_u, sigma_v, sigma_w)`` (m/s), MIL-F-8785C."""
        h = min(max(self.altitude / FOOT, 10.0), 1000.0)
        k = 0.177 + 0.000823 * h
        lw = h
        lu = h / k ** 1.2
        sw = 0.1 * self.w20
        su = sw / k ** 0.4
        return (lu * FOOT, lu * FOOT, lw * FOOT), (su, su, sw)

    def axes(self) -> np.ndarray:
        """``R_w``: columns along the mean wind (horizontal), across it and vertical (world x if
        there is no horizontal mean wind)."""
        mx, my = self.mean[0], self.mean[1]
        n = math.hypot(mx, my)
        ux, uy = (mx / n, my / n) if n > 0 else (1.0, 0.0)
        return np.array([[ux, -uy, 0.0], [uy, ux, 0.0], [0.0, 0.0, 1.0]])

    stream: ClassVar[str | None] = "wind"

    @property
    def inert(self) -> bool:
        return self.still

    def init(self, plant: Any, s0: Any, dt: float, key: Array | None) -> tuple[Array, ...]:
        """The turbulence filters' state, drawn from their stationary distribution."""
        return wind_init(self, dryden_of(self, dt), key) if self.turbulent else ()

    def load(self, state: Any, plant: Any, s: Any, act: Any, t: Array, dt: float) -> External:
        """The external load over the step at ``t``: the wind's force ``gamma * w`` through
        eq. (15) on the air-relative velocity, plus the load of the ``[wind]`` table, and the
        air's velocity ``w`` (for the plants' rotor and body drag)."""
        v = plant.vehicle
        w = air_velocity(self, dryden_of(self, dt), state, t)
        gamma = jnp.stack([jnp.asarray(v.gamma_x), jnp.asarray(v.gamma_y), jnp.asarray(v.gamma_z)], -1)
        on = ((t >= self.load_start) & (t < self.load_end)).astype(jnp.float64)
        force, torque = gamma * w + on * jnp.asarray(self.force), on * jnp.asarray(self.torque)
        if self.load_profile:  # the time profile of the external load (load_file / load_profile)
            f, m = profile_load(self, t)
            force, torque = force + f, torque + m
        return External(force, torque, w)

    def advance(self, state: Any, k: Array, dt: float, words: Any) -> Any:
        """The Dryden filters, one control period on."""
        return wind_advance(dryden_of(self, dt), state, words, k) if self.turbulent else state

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d = {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}
        if math.isinf(d["load_end"]):
            d["load_end"] = "inf"
        d["load_profile"] = [list(r) for r in self.load_profile]
        return d


STILL = WindModel()


def _vector(table: dict[str, Any], key: str, source: str, limit: float) -> tuple[float, float, float]:
    v = table[key]
    if not isinstance(v, (list, tuple)) or len(v) != 3:
        raise ConfigError(f"{source}: '{key}' must be a list of 3 numbers (x, y, z), got {shorten(v)}")
    out = tuple(check_float(f"{key}[{i}]", x, source) for i, x in enumerate(v))
    for i, x in enumerate(out):
        if abs(x) > limit:
            raise ConfigError(f"{source}: '{key}[{i}]' must be within +-{limit:g}, got {x:g}")
    return out  # type: ignore[return-value]


def _scalar(table: dict[str, Any], key: str, source: str, lo: float, hi: float,
            allow_inf: bool = False) -> float:
    return check_float(key, table[key], source, Bound(ge=lo, le=hi, allow_inf=allow_inf))


def wind_from_mapping(table: Any, source: str) -> WindModel:
    """A :class:`WindModel` from a ``[wind]`` table (strict; see the module's docstring)."""
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: must be a table, got {shorten(table)}")
    for k in table:
        if k not in _KEYS:
            raise ConfigError(f"{source}: unknown key {shorten(k)}{suggest(k, _KEYS)} "
                              f"(keys: {', '.join(_KEYS)})")
    kw: dict[str, Any] = {}
    for k, limit in (("mean", 100.0), ("gust", 100.0), ("force", 1e6), ("torque", 1e6)):
        if k in table:
            kw[k] = _vector(table, k, source, limit)
    if "turbulence" in table and "w20" in table:
        raise ConfigError(f"{source}: give 'turbulence' (a level) or 'w20' (m/s), not both")
    if "turbulence" in table:
        level = table["turbulence"]
        if not isinstance(level, str) or level not in W20:
            raise ConfigError(f"{source}: 'turbulence' must be one of {', '.join(W20)}, got {shorten(level)}")
        kw["w20"] = W20[level]
    for k, lo, hi in (("w20", 0.0, 100.0), ("altitude", 0.0, 1e4), ("airspeed_min", 0.1, 100.0),
                      ("gust_start", 0.0, 1e6), ("gust_length", 1e-3, 1e4), ("load_start", 0.0, 1e6)):
        if k in table:
            kw[k] = _scalar(table, k, source, lo, hi)
    if "load_end" in table:
        kw["load_end"] = _scalar(table, "load_end", source, 0.0, 1e6, allow_inf=True)
    if "load_file" in table and "load_profile" in table:
        raise ConfigError(f"{source}: give 'load_file' (a CSV) or 'load_profile' (its rows), not both")
    if "load_file" in table:
        kw["load_profile"] = load_profile_file(table["load_file"], f"{source} 'load_file'")
    elif "load_profile" in table and table["load_profile"] != []:  # [] (as run.json has it): none
        kw["load_profile"] = load_profile_rows(table["load_profile"], f"{source} 'load_profile'")
    with source_of(source):  # the cross-field rules (WindModel.validate) name the table
        return WindModel(**kw)


def load_profile_rows(rows: Any, source: str, lines: list[int] | None = None
                      ) -> tuple[tuple[float, ...], ...]:
    """Check an external-load profile: at least 2 rows of 4 ``(t, fx, fy, fz)`` or 7 numbers
    ``(t, fx, fy, fz, mx, my, mz)``, times in ``[0, 1e7]`` s strictly increasing (at least 1 us
    apart), loads within +-1e6 N (N m).  Returns rows of 7 (the torque 0 when not given)."""
    if not isinstance(rows, (list, tuple)) or isinstance(rows, str):
        raise ConfigError(f"{source}: must be a list of rows [t, fx, fy, fz(, mx, my, mz)], got "
                          f"{shorten(rows)}")
    if not 2 <= len(rows) <= MAX_PROFILE_ROWS:
        raise ConfigError(f"{source}: needs 2 to {MAX_PROFILE_ROWS} rows, got {len(rows)}")
    out: list[tuple[float, ...]] = []
    for i, row in enumerate(rows):
        where = f"line {lines[i]}" if lines else f"row {i + 1}"
        if not isinstance(row, (list, tuple)) or len(row) not in (4, 7):
            raise ConfigError(f"{source}: {where} must hold 4 (t, fx, fy, fz) or 7 (and mx, my, mz) "
                              f"numbers, got {shorten(row)}")
        vals = [check_float(n, x, f"{source}: {where}", Bound(ge=-MAX_LOAD, le=MAX_LOAD))
                for n, x in zip(PROFILE_HEADERS[len(row) == 7], row, strict=True)]
        if not 0.0 <= vals[0] <= MAX_PROFILE_TIME:
            raise ConfigError(f"{source}: {where}: 't' must be in [0, {MAX_PROFILE_TIME:g}] s, got "
                              f"{vals[0]:g}")
        if out and not vals[0] >= out[-1][0] + 1e-6:
            raise ConfigError(f"{source}: {where}: times must increase by at least 1e-6 s, got "
                              f"t = {vals[0]:.17g} after {out[-1][0]:.17g}")
        out.append(tuple(vals + [0.0] * (7 - len(vals))))
    return tuple(out)


def load_profile_file(path: Any, source: str) -> tuple[tuple[float, ...], ...]:
    """Read an external-load profile from a CSV file (header ``t,fx,fy,fz`` or
    ``t,fx,fy,fz,mx,my,mz``; UTF-8; blank lines skipped); errors name the file and line."""
    where, numbered = read_csv_rows(path, source, MAX_PROFILE_BYTES)
    if not numbered:
        raise ConfigError(f"{where}: empty load profile (expected a header t,fx,fy,fz[,mx,my,mz])")
    header = tuple(h.strip() for h in numbered[0][1])
    if header not in PROFILE_HEADERS:
        raise ConfigError(f"{where}: the first line must be the header 't,fx,fy,fz' or "
                          f"'t,fx,fy,fz,mx,my,mz', got {shorten(','.join(numbered[0][1]))}")
    if len(numbered) - 1 > MAX_PROFILE_ROWS:
        raise ConfigError(f"{where}: {len(numbered) - 1} rows, at most {MAX_PROFILE_ROWS}")
    data, lines = [], []
    for lineno, row in numbered[1:]:
        if len(row) != len(header):
            raise ConfigError(f"{where}: line {lineno}: expected {len(header)} values, got {len(row)}: "
                              f"{shorten(','.join(row))}")
        try:
            data.append([parse_number(c) for c in row])
        except ValueError:
            raise ConfigError(f"{where}: line {lineno}: not a number in {shorten(','.join(row))}") from None
        lines.append(lineno)
    return load_profile_rows(data, where, lines)


def profile_load(m: WindModel, t: Array) -> tuple[Array, Array]:
    """The profile's ``(force (3,), torque (3,))`` at ``t``: linear between rows, 0 outside."""
    P = np.asarray(m.load_profile, dtype=np.float64)
    ts = jnp.asarray(P[:, 0])
    i = jnp.clip(jnp.searchsorted(ts, t, side="right") - 1, 0, P.shape[0] - 2)
    t0, t1 = ts[i], ts[i + 1]
    lo, hi = jnp.asarray(P[:, 1:])[i], jnp.asarray(P[:, 1:])[i + 1]
    row = lo + ((t - t0) / (t1 - t0)) * (hi - lo)
    row = jnp.where((t >= P[0, 0]) & (t <= P[-1, 0]), row, 0.0)
    return row[..., :3], row[..., 3:]


# --------------------------------------------------------------------------------------------
# Dryden filters, discretized exactly
# --------------------------------------------------------------------------------------------


class Dryden(NamedTuple):
    """The discrete filters of the three components, stacked: ``x_{k+1} = A x_k + B n_k``,
    ``turbulence = C x`` (``x`` has 5 states: 1 for u, 2 for v, 2 for w; ``n_k`` 5 unit normals),
    and a square root ``P0`` of the stationary covariance (the initial draw)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    P0: np.ndarray


def _discrete(F: np.ndarray, G: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretization of ``x' = F x + G eta`` (unit white noise): ``(Phi, Q)`` by Van Loan's
    method."""
    n = F.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -F
    M[:n, n:] = G @ G.T
    M[n:, n:] = F.T
    with jax.enable_x64(True), jax.ensure_compile_time_eval():  # numbers, even inside a trace
        E = np.asarray(jax.scipy.linalg.expm(jnp.asarray(M * h)))
    Phi = E[n:, n:].T
    Q = Phi @ E[:n, n:]
    return Phi, 0.5 * (Q + Q.T)


def _stationary(Phi: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """``P = Phi P Phi^T + Q`` (the discrete Lyapunov equation, by vectorization)."""
    n = Phi.shape[0]
    P = np.linalg.solve(np.eye(n * n) - np.kron(Phi, Phi), Q.reshape(-1)).reshape(n, n)
    return 0.5 * (P + P.T)


def _sqrt_psd(S: np.ndarray) -> np.ndarray:
    """A square root ``R`` with ``R R^T = S`` of a symmetric positive semi-definite ``S`` (its
    eigenvalues rounded below zero are taken as zero)."""
    lam, vec = np.linalg.eigh(S)
    return vec * np.sqrt(np.clip(lam, 0.0, None))


def dryden(m: WindModel, h: float) -> Dryden:
    """The Dryden filters of ``m`` at the step ``h`` (see the module's docstring)."""
    (lu, lv, lw), (su, sv, sw) = m.scales()
    V = m.speed
    blocks = []
    # u: first order, T u' = -u + eta
    T = lu / V
    blocks.append((np.array([[-1.0 / T]]), np.array([[1.0 / T]]), np.array([[1.0]]), su))
    for L, s in ((lv, sv), (lw, sw)):  # (1 + sqrt3 T s) / (1 + T s)^2
        T = L / V
        F = np.array([[0.0, 1.0], [-1.0 / T**2, -2.0 / T]])
        G = np.array([[0.0], [1.0 / T**2]])
        blocks.append((F, G, np.array([[1.0, math.sqrt(3.0) * T]]), s))
    A = np.zeros((5, 5))
    B = np.zeros((5, 5))
    C = np.zeros((3, 5))
    P0 = np.zeros((5, 5))
    i = 0
    for j, (F, G, Cj, s) in enumerate(blocks):
        n = F.shape[0]
        Phi, Q = _discrete(F, G, h)
        P = _stationary(Phi, Q)
        scale = s / math.sqrt(float((Cj @ P @ Cj.T)[0, 0]))  # the output's stationary variance is s^2
        sl = slice(i, i + n)
        A[sl, sl] = Phi
        B[sl, sl] = _sqrt_psd(Q) * scale
        P0[sl, sl] = _sqrt_psd(P) * scale
        C[j, sl] = Cj[0]
        i += n
    return Dryden(A, B, C, P0)


@functools.lru_cache(maxsize=64)
def dryden_of(wind: WindModel, dt: float) -> Dryden | None:
    """The Dryden filters of ``wind`` at the control period (``None`` without turbulence)."""
    return dryden(wind, dt) if wind.turbulent else None


def gust(m: WindModel, t: Array) -> Array:
    """The 1-cosine gust at ``t`` (world, m/s)."""
    tau = (t - m.gust_start) / m.gust_length
    on = (tau >= 0) & (tau <= 1)
    shape = jnp.where(on, 0.5 * (1.0 - trig.cos(2.0 * jnp.pi * tau)), 0.0)
    return shape[..., None] * jnp.asarray(m.gust)


def _matvec(M: np.ndarray, x: Sequence[Array]) -> list[Array]:
    """``M @ x`` for a constant matrix ``M`` and ``x`` given by its components, without ``M``'s
    zeros.  The filters' state is kept as separate arrays, never stacked inside the loop: XLA
    fuses what feeds a ``stack`` into it, and a fused concatenation is not vectorised."""
    rows = []
    for r in range(M.shape[0]):
        terms = [float(M[r, j]) * x[j] for j in range(M.shape[1]) if M[r, j] != 0.0]
        rows.append(functools.reduce(operator.add, terms) if terms else jnp.zeros_like(x[0]))
    return rows


def wind_init(m: WindModel, d: Dryden, key: Array) -> tuple[Array, ...]:
    """The turbulence filters' state at ``t = 0`` (its 5 components), drawn from their
    stationary distribution: ``P0 n`` with ``n = jax.random.normal(key, (5,))``."""
    n = jax.random.normal(key, (5,), dtype=jnp.float64)
    return tuple(_matvec(d.P0, [n[..., i] for i in range(5)]))


def wind_advance(d: Dryden, x: Sequence[Array], words: tuple[Array, Array], k: Array
                 ) -> tuple[Array, ...]:
    """The filters' state one control period later, ``A x + B n_k``, with ``n_k`` the normals of
    step ``k`` of the run's turbulence stream ``words`` (:func:`birotor.noise.normals`)."""
    z = noise.normals(words, k, 5)
    return tuple(a + b for a, b in zip(_matvec(d.A, x), _matvec(d.B, z), strict=True))


def air_velocity(m: WindModel, d: Dryden | None, x: Sequence[Array], t: Array) -> Array:
    """``w(t)``: mean + turbulence (rotated to the world) + gust, world frame (m/s); ``x`` is the
    filters' state (its components; ``()`` without turbulence)."""
    w = jnp.asarray(m.mean) + gust(m, t)
    if d is not None:
        w = w + jnp.stack(_matvec(np.asarray(m.axes()) @ d.C, x), -1)
    return w


__all__ = ["FOOT", "KNOT", "STILL", "W20", "Dryden", "WindModel", "air_velocity", "dryden", "gust",
           "load_profile_file", "load_profile_rows", "profile_load", "wind_advance", "wind_from_mapping",
           "wind_init"]
