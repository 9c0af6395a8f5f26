"""The vehicle: physical parameters of a bi-rotor, loaded strictly from TOML.

The default vehicle is Table 1 of the paper (``data/paper_table1.toml``).  A :class:`Vehicle`
is a frozen dataclass registered as a JAX pytree, so a batch of vehicles (for Monte-Carlo
runs over parameter uncertainty) is a :class:`Vehicle` whose fields are arrays.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from importlib import resources
from pathlib import Path
from typing import Any, ClassVar

import jax
import numpy as np

from birotor.config import (
    Bound,
    ConfigError,
    Validated,
    build,
    check_float,
    check_path,
    load_toml,
    param,
    shorten,
    suggest,
)

#: Highest rotor speed accepted (rad/s; about 1e6 rpm, beyond any rotor).
MAX_ROTOR_SPEED = 1e5
_SPEED = "rotor speeds are non-negative; 1e5 rad/s (about 1e6 rpm) is beyond any rotor"

#: Reasons for the bounds of :class:`Vehicle` (also in docs/conventions.md).
_HUGE_MASS = ("a mass is positive: from 0.1 g (below any flying robot) to 1e5 kg (beyond any "
              "tilt-rotor: a V-22 weighs 2.7e4 kg)")
_HUGE_LEN = "100 m is beyond any centre-of-mass offset"
_HUGE_I = "principal inertias are positive, and 1e7 kg m^2 is beyond any rotorcraft"
_FRICTION = "friction dissipates energy (non-negative); 1e6 is beyond any airframe"
_COEF = "rotor coefficients are positive, and 1e4 is beyond any rotor"
#: Density of water (kg/m^3): a flying vehicle is less dense, so it spans more than a cube of
#: water of its mass (:attr:`Vehicle.size`).
WATER_DENSITY = 1000.0
#: The shortest rotor arm, as a fraction of :attr:`Vehicle.size` (Table 1: 4.4).
ARM_MIN_FRACTION = 0.1
#: The smallest drag-torque coefficient ``d``, as a fraction of ``b l`` (Table 1: 0.019).
DRAG_MIN_FRACTION = 1e-4
#: The smallest ``cD`` of eq. (19), as a fraction of the ideal rotor's ``cT^1.5 / sqrt(2)``
#: (momentum theory, figure of merit 1; Table 1's cD is that of the ideal rotor).
CD_MIN_FRACTION = 0.01
#: Density of the air (kg/m^3) that sets the rotational part of the body drag (ISA sea level;
#: :attr:`Vehicle.drag_box`).
AIR_DENSITY = 1.225
_ROTOR_DRAG = ("rotor drag per thrust per speed is non-negative; 1 s/m (drag equal to the thrust "
               "at 1 m/s) is beyond any rotor (measured multirotors: about 0.01-0.05 s/m)")
_BODY_DRAG = ("a body's quadratic drag 0.5 rho C_D A is non-negative; 1e4 N s^2/m^2 is beyond any "
              "airframe (a 1.6 m bi-rotor: about 0.05)")
_ARM = ("the rotors sit at the ends of the arms, which span a good part of the body, and a flying "
        "vehicle, less dense than water, spans more than 'size', the side of a cube of water of its "
        "mass")
_DRAG = ("a rotor's drag torque d w^2 is at least a small part of the moment b w^2 l of its thrust at "
         "the arm: d / b = R cD / cT, with a radius a fair fraction of the arm and cD / cT a few %")


@dataclasses.dataclass(frozen=True)
class Vehicle(Validated):
    """Physical parameters of a bi-rotor (SI units).

    Attributes
    ----------
    m : mass (kg).  g : gravity (m/s^2).
    xc, l, zc : rotor hub position relative to the centre of mass in the body frame: rotor 1 at
        ``(xc, +l, zc)``, rotor 2 at ``(xc, -l, zc)`` (m).  ``l`` is Table 1's ``y_c``.
    Ix, Iy, Iz, Ixz : body inertia of eq. (8) (kg m^2).
    Jr : rotor moment of inertia about its spin axis (kg m^2).
    b : thrust coefficient of eq. (11), ``f = b omega^2`` (N s^2/rad^2).
    d : drag-torque coefficient of eq. (18), ``M = d omega^2`` (N m s^2/rad^2).
    gamma_x, gamma_y, gamma_z : translational friction of eq. (15) (N s/m).  The paper gives no
        values; default 0.
    gamma_phi, gamma_theta, gamma_psi : rotational friction of eq. (26) (N m s^2/rad^2), applied
        as ``gamma * w * |w|`` (see errata).  Default 0.
    rotor_drag : rotor drag ``k`` (s/m), not in the paper: each rotor ``i`` feels
        ``F_i = -k T_i (v_h - (v_h . a_i) a_i)`` at its hub, with ``T_i = b omega_i^2`` its thrust,
        ``a_i`` its axis and ``v_h`` the hub's air-relative velocity: a force in the rotor's plane,
        linear in the airspeed and proportional to the thrust (blade flapping and induced drag).
        Default 0; the exact plants (``rigid``, ``mujoco``) model it, the paper's refuses it.
    body_drag_x, body_drag_y, body_drag_z : quadratic body drag ``c`` (N s^2/m^2) along the body
        axes, ``f_i = -c_i |v_i| v_i`` of the air-relative velocity in B at the centre of mass
        (``c = 0.5 rho C_D A``), with the rotational drag of the box of those faces
        (:attr:`drag_box`).  All zero (the default) or all positive.
    omega_min, omega_max : rotor-speed limits (rad/s).  Default 0 and unlimited.
    tilt_max : tilt-angle limit, ``|tilt_i| <= tilt_max`` (rad).  Default unlimited.
    name : a label.

    Every field has a declared range (see ``docs/conventions.md``, "Physical validity"), and
    :meth:`validate` adds the rules that tie fields together: the inertia matrix is positive
    definite and its principal moments satisfy the triangle inequality, and the vehicle can
    hover within its rotor-speed and tilt limits.  The aerodynamic data ``cT, cD, rho, A, R``
    of eq. (12) and (19) are accepted by :func:`vehicle_from_mapping`, which derives ``b`` and
    ``d`` from them.
    """

    m: float = param(ge=1e-4, le=1e5, why=_HUGE_MASS)
    Ix: float = param(gt=0, le=1e7, why=_HUGE_I)
    Iy: float = param(gt=0, le=1e7, why=_HUGE_I)
    Iz: float = param(gt=0, le=1e7, why=_HUGE_I)
    Ixz: float = param(ge=-1e7, le=1e7, why="1e7 kg m^2 is beyond any rotorcraft")
    xc: float = param(ge=-100, le=100, why=_HUGE_LEN)
    l: float = param(ge=1e-3, le=100, why="the rotor arm is a length from 1 mm to 100 m",
                     at_least=("size", ARM_MIN_FRACTION, _ARM))
    zc: float = param(ge=-100, le=100, why=_HUGE_LEN)
    Jr: float = param(ge=0, le=1e5, why="a rotor inertia is non-negative and far below 1e5 kg m^2")
    b: float = param(gt=0, le=1e4, why=_COEF)
    d: float = param(gt=0, le=1e4, why=_COEF, at_least=("thrust_moment", DRAG_MIN_FRACTION, _DRAG))
    g: float = param(9.806, ge=0.1, le=100, why="gravity points down, from 0.1 m/s^2 (a small moon) "
                     "to 100 m/s^2 (4 times Jupiter's)")
    gamma_x: float = param(0.0, ge=0, le=1e6, why=_FRICTION)
    gamma_y: float = param(0.0, ge=0, le=1e6, why=_FRICTION)
    gamma_z: float = param(0.0, ge=0, le=1e6, why=_FRICTION)
    gamma_phi: float = param(0.0, ge=0, le=1e6, why=_FRICTION)
    gamma_theta: float = param(0.0, ge=0, le=1e6, why=_FRICTION)
    gamma_psi: float = param(0.0, ge=0, le=1e6, why=_FRICTION)
    rotor_drag: float = param(0.0, ge=0, le=1.0, why=_ROTOR_DRAG)
    body_drag_x: float = param(0.0, ge=0, le=1e4, why=_BODY_DRAG)
    body_drag_y: float = param(0.0, ge=0, le=1e4, why=_BODY_DRAG)
    body_drag_z: float = param(0.0, ge=0, le=1e4, why=_BODY_DRAG)
    omega_min: float = param(0.0, ge=0, le=MAX_ROTOR_SPEED, why=_SPEED)
    omega_max: float = param(math.inf, gt=0, le=MAX_ROTOR_SPEED, allow_inf=True, why=_SPEED)
    tilt_max: float = param(math.inf, gt=0, le=math.pi, allow_inf=True,
                            why="a tilt beyond pi turns the rotor over")
    name: str = "vehicle"
    batchable: ClassVar[bool] = True  # stacked for simulate_batch: fields become arrays

    @property
    def is_single(self) -> bool:
        """Whether every numeric field is one real number (not the arrays of a stacked batch)."""
        return all(isinstance(getattr(self, f.name), numbers.Real)
                   and not isinstance(getattr(self, f.name), bool)
                   for f in dataclasses.fields(self) if f.name != "name")

    # -- derived quantities (never stored) -------------------------------------------------
    @property
    def size(self) -> Any:
        """The side of a cube of water of the vehicle's mass, ``(m / 1000 kg/m^3)^(1/3)`` (m): a
        length the vehicle exceeds, the scale of the relative bound of ``l``."""
        return (self.m / WATER_DENSITY) ** (1.0 / 3.0)

    @property
    def thrust_moment(self) -> Any:
        """``b l``: the moment of one rotor's thrust about the centre per squared rotor speed
        (N m s^2/rad^2), the scale of the relative bound of ``d``."""
        return self.b * self.l

    def drag_box(self, xp: Any = np) -> tuple[Any, Any, Any]:
        """Half-sides ``(r_x, r_y, r_z)`` (m) of the box whose faces have the body drag, in the
        array module ``xp`` (``numpy`` or ``jax.numpy``; a stacked vehicle gives arrays).

        MuJoCo's inertia-box fluid model gives a face ``f_i = -2 rho r_j r_k |v_i| v_i``, so
        ``r_j r_k = c_i / (2 rho)`` and ``r_i = sqrt(c_j c_k / (2 rho c_i))`` (``rho`` =
        :data:`AIR_DENSITY`).  The box also turns against rotation,
        ``g_i = -rho r_i (r_j^4 + r_k^4) |w_i| w_i / 2``.  Zeros without body drag.
        """
        c = (self.body_drag_x, self.body_drag_y, self.body_drag_z)
        on = (xp.asarray(c[0]) > 0) & (xp.asarray(c[1]) > 0) & (xp.asarray(c[2]) > 0)
        safe = [xp.where(on, ci, 1.0) for ci in c]
        return tuple(xp.where(on, xp.sqrt(safe[(i + 1) % 3] * safe[(i + 2) % 3]
                                          / (2.0 * AIR_DENSITY * safe[i])), 0.0)
                     for i in range(3))  # type: ignore[return-value]

    @property
    def has_drag(self) -> bool:
        """Whether any run of the vehicle (one, or a stacked batch) has rotor or body drag
        (a static fact for the exact plants; concrete values only)."""
        return bool(np.any(np.asarray(self.rotor_drag) > 0) or np.any(np.asarray(self.body_drag_x) > 0))

    @property
    def inertia(self) -> np.ndarray:
        """Inertia matrix of eq. (8)."""
        return np.array([[self.Ix, 0.0, self.Ixz], [0.0, self.Iy, 0.0], [self.Ixz, 0.0, self.Iz]])

    @property
    def det_xz(self) -> Any:
        """``a = Ix Iz - Ixz^2`` of eq. (47)."""
        return self.Ix * self.Iz - self.Ixz**2

    @property
    def principal_moments(self) -> tuple[float, float, float]:
        """Eigenvalues of :attr:`inertia`, ascending (the x-z block in closed form, and ``Iy``)."""
        mean = 0.5 * (self.Ix + self.Iz)
        rad = math.hypot(0.5 * (self.Ix - self.Iz), self.Ixz)
        return tuple(sorted((mean - rad, self.Iy, mean + rad)))  # type: ignore[return-value]

    @property
    def hover_pitch(self) -> Any:
        """Pitch at hover forced by the centre-of-mass offset: ``theta = -atan(xc / zc)``.

        At hover the pitch torque ``zc u1 - xc u2`` (eq. 22) must vanish, so ``u1 = u2 xc/zc``,
        and the horizontal force ``cos(theta) u1 + sin(theta) u2`` (eq. 17) must vanish too.
        """
        # atan(xc / zc) in (-pi/2, pi/2) for either sign of zc (atan2(xc, zc) is not, for zc < 0)
        return -np.arctan2(self.xc * np.sign(self.zc), np.abs(self.zc))

    @property
    def hover_rotor_speed(self) -> Any:
        """Rotor speed at hover, ``sqrt(m g / (2 b))`` (both rotors carry half the weight, eq. 11)."""
        return np.sqrt(self.m * self.g / (2.0 * self.b))

    @property
    def hover_tilt(self) -> Any:
        """Tilt of both rotors at hover, ``atan(xc / zc)`` (with its sign): the thrust then passes
        through the CoM, ``tan(tilt) = u1 / u2 = xc / zc`` (eq. 22)."""
        return np.arctan2(self.xc * np.sign(self.zc), np.abs(self.zc))

    def validate(self, source: str) -> None:
        """Rules that tie fields together (each field's own range is declared with it)."""
        drags = (self.body_drag_x, self.body_drag_y, self.body_drag_z)
        if any(c > 0 for c in drags) and not all(c > 0 for c in drags):
            raise ConfigError(
                f"{source}: body drag is all zero or all positive (the faces of a box), got "
                f"body_drag_x={self.body_drag_x!r}, body_drag_y={self.body_drag_y!r}, "
                f"body_drag_z={self.body_drag_z!r}")
        if not self.omega_max > self.omega_min:
            raise ConfigError(
                f"{source}: 'omega_max' ({self.omega_max!r}) must exceed 'omega_min' "
                f"({self.omega_min!r})"
            )
        lo, mid, hi = self.principal_moments
        if not lo > 0:
            raise ConfigError(
                f"{source}: inertia matrix is not positive definite: Ix*Iz - Ixz^2 = "
                f"{self.det_xz:.6g} <= 0 (Ix={self.Ix!r}, Iz={self.Iz!r}, Ixz={self.Ixz!r})"
            )
        if hi > (lo + mid) * (1.0 + 1e-9):  # equality: a plane body
            raise ConfigError(
                f"{source}: inertia violates the triangle inequality: principal moments "
                f"{lo:.6g}, {mid:.6g}, {hi:.6g} (largest > sum of the others; no rigid body has it: "
                f"Ix={self.Ix!r}, Iy={self.Iy!r}, Iz={self.Iz!r}, Ixz={self.Ixz!r})"
            )
        w_h = float(self.hover_rotor_speed)
        if not w_h <= MAX_ROTOR_SPEED:
            raise ConfigError(f"{source}: hover needs rotor speeds sqrt(m g / 2b) = {w_h:.6g} rad/s, "
                              f"above {MAX_ROTOR_SPEED:g} rad/s: 'b' ({self.b!r}) is too small for "
                              f"'m' ({self.m!r})")
        if not self.omega_min <= w_h <= self.omega_max:
            raise ConfigError(
                f"{source}: the rotors cannot hover the vehicle: hover speed sqrt(m g / 2b) = "
                f"{w_h:.6g} rad/s is outside [omega_min, omega_max] = [{self.omega_min:g}, "
                f"{self.omega_max:g}]")
        tilt_h = abs(float(self.hover_tilt))
        if not tilt_h <= self.tilt_max:
            raise ConfigError(f"{source}: the rotors cannot hover the vehicle: hover tilt "
                              f"atan(|xc|/|zc|) = {tilt_h:.6g} rad exceeds 'tilt_max' ({self.tilt_max!r})")


jax.tree_util.register_dataclass(
    Vehicle,
    data_fields=[f.name for f in dataclasses.fields(Vehicle) if f.name != "name"],
    meta_fields=["name"],
)

_AERO = ("cT", "cD", "rho", "A", "R")
_AERO_TOL = 0.01  # relative agreement required between b, d and eq. (12), (19)
_AERO_BOUNDS = {
    "cT": Bound(gt=0, le=10, why="a thrust coefficient is positive and of order 0.01"),
    "cD": Bound(gt=0, le=10, why="a drag coefficient is positive and of order 0.001"),
    "rho": Bound(gt=0, le=100, why="air density is positive (1.2 kg/m^3 at sea level)"),
    "A": Bound(gt=0, le=1e4, why="a rotor disc area is positive"),
    "R": Bound(ge=1e-3, le=100, why="a rotor radius is a length from 1 mm to 100 m"),
}


def vehicle_from_mapping(mapping: dict[str, Any], source: str) -> Vehicle:
    """Build a :class:`Vehicle` from a flat mapping, resolving ``b`` and ``d`` from eq. (12), (19).

    If the aerodynamic data ``cT, cD, rho, A, R`` are given, ``b`` and ``d`` are computed from
    them when absent, and checked against them (1 % relative) when present.
    """
    if not isinstance(mapping, dict):
        raise ConfigError(f"{source}: a vehicle must be a table of key = value, got {shorten(mapping)}")
    valid = [f.name for f in dataclasses.fields(Vehicle)] + list(_AERO)
    for key in mapping:
        if key not in valid:
            raise ConfigError(f"{source}: unknown key {shorten(key)}{suggest(key, valid)}; "
                              f"valid keys: {', '.join(valid)}")
    data = dict(mapping)
    aero = {k: data.pop(k) for k in _AERO if k in data}
    if aero:
        missing = [k for k in _AERO if k not in aero]
        if missing:
            raise ConfigError(
                f"{source}: aerodynamic data incomplete, missing {', '.join(missing)} "
                "(give all of cT, cD, rho, A, R or none)"
            )
        cT, cD, rho, A, R = (check_float(k, aero[k], source, _AERO_BOUNDS[k]) for k in _AERO)
        cd_min = CD_MIN_FRACTION * cT**1.5 / math.sqrt(2.0)
        if not cD >= cd_min:
            raise ConfigError(f"{source}: 'cD' must be at least {CD_MIN_FRACTION:g} x cT^1.5 / sqrt(2) = "
                              f"{cd_min:.6g} for cT = {cT:g}, got {shorten(cD)} (a rotor's torque "
                              "coefficient is at least the ideal rotor's of momentum theory, "
                              "cT^1.5 / sqrt(2); Table 1's is that)")
        b = cT * rho * A * R**2  # eq. (12)
        d = cD * rho * A * R**3  # eq. (19) (printed with 'b' on the left: errata)
        for key, derived in (("b", b), ("d", d)):
            if key in data:
                given = check_float(key, data[key], source)
                if abs(given - derived) > _AERO_TOL * abs(derived):
                    eq = "12" if key == "b" else "19"
                    raise ConfigError(
                        f"{source}: '{key}' = {given!r} disagrees with eq. ({eq}) from the "
                        f"aerodynamic data ({derived:.6g}) by more than {_AERO_TOL:.0%}: to set "
                        f"'{key}' yourself, remove the keys {', '.join(_AERO)} (then 'b' and 'd' are "
                        "given directly), or change them so that they give it"
                    )
            else:
                data[key] = derived
    return build(Vehicle, data, source)


def vehicle_mapping(path: str | Path | None = None) -> tuple[dict[str, Any], str]:
    """The raw table of a vehicle TOML file (``None``: Table 1) and the name to report it by."""
    if path is None:
        ref = resources.files("birotor") / "data" / "paper_table1.toml"
        with resources.as_file(ref) as p:
            return load_toml(p, "paper_table1.toml"), "paper_table1.toml"
    p = check_path(path, "--vehicle")
    data = load_toml(p)
    if "file" in data:
        raise ConfigError(f"{p}: 'file' is not a vehicle key (a vehicle file holds the values)")
    return data, str(p)


def override_vehicle(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """A vehicle table with some keys overridden, keeping the rotor's description coherent.

    ``b`` and ``d`` may be given directly or through the aerodynamic data of eq. (12), (19).
    Overriding ``b`` or ``d`` alone replaces the aerodynamic data of ``base`` (which no longer
    describes the rotor); overriding aerodynamic data alone derives ``b`` and ``d`` from it
    again.  Overriding both keeps both, and they must agree.
    """
    merged = {**base, **override}
    keys = set(override)
    if keys & {"b", "d"} and not keys & set(_AERO):
        merged = {k: v for k, v in merged.items() if k not in _AERO}
    elif keys & set(_AERO) and not keys & {"b", "d"}:
        merged = {k: v for k, v in merged.items() if k not in ("b", "d")}
    return merged


def load_vehicle(path: str | Path | None = None) -> Vehicle:
    """Load a vehicle TOML file; ``None`` gives the paper's Table 1 vehicle."""
    data, name = vehicle_mapping(path)
    return vehicle_from_mapping(data, name)


def vehicle_to_dict(v: Vehicle) -> dict[str, Any]:
    """A JSON/TOML-friendly dict of the vehicle (infinite limits as the string ``"inf"``)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(v):
        val = getattr(v, f.name)
        if isinstance(val, float) and math.isinf(val):
            val = "inf"
        out[f.name] = val
    return out


def paper_vehicle() -> Vehicle:
    """Table 1 of the paper."""
    return load_vehicle(None)
