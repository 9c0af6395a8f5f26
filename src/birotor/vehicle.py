"""The vehicle: physical parameters of a bi-rotor, loaded strictly from TOML.

The default vehicle is Table 1 of the paper (``data/paper_table1.toml``).  A :class:`Vehicle`
is a frozen dataclass registered as a JAX pytree, so a batch of vehicles (for Monte-Carlo
runs over parameter uncertainty) is a :class:`Vehicle` whose fields are arrays.
"""

from __future__ import annotations

import dataclasses
import math
from importlib import resources
from pathlib import Path
from typing import Any

import jax
import numpy as np

from birotor.config import ConfigError, build, load_toml

_INF = {"allow_inf": True}


@dataclasses.dataclass(frozen=True)
class Vehicle:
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
    cT, cD, rho, A, R : optional aerodynamic data; when given, ``b = cT rho A R^2`` (eq. 12) and
        ``d = cD rho A R^3`` (eq. 19) and ``b``/``d`` may be omitted.
    omega_min, omega_max : rotor-speed limits (rad/s).  Default 0 and unlimited.
    tilt_max : tilt-angle limit, ``|tilt_i| <= tilt_max`` (rad).  Default unlimited.
    name : a label.
    """

    m: float
    Ix: float
    Iy: float
    Iz: float
    Ixz: float
    xc: float
    l: float
    zc: float
    Jr: float
    b: float
    d: float
    g: float = 9.806
    gamma_x: float = 0.0
    gamma_y: float = 0.0
    gamma_z: float = 0.0
    gamma_phi: float = 0.0
    gamma_theta: float = 0.0
    gamma_psi: float = 0.0
    omega_min: float = 0.0
    omega_max: float = dataclasses.field(default=math.inf, metadata=_INF)
    tilt_max: float = dataclasses.field(default=math.inf, metadata=_INF)
    name: str = "vehicle"

    # -- derived quantities (never stored) -------------------------------------------------
    @property
    def inertia(self) -> np.ndarray:
        """Inertia matrix of eq. (8)."""
        return np.array([[self.Ix, 0.0, self.Ixz], [0.0, self.Iy, 0.0], [self.Ixz, 0.0, self.Iz]])

    @property
    def det_xz(self) -> Any:
        """``a = Ix Iz - Ixz^2`` of eq. (47)."""
        return self.Ix * self.Iz - self.Ixz**2

    @property
    def hover_pitch(self) -> Any:
        """Pitch at hover forced by the centre-of-mass offset: ``theta = -atan(xc / zc)``.

        At hover the pitch torque ``zc u1 - xc u2`` (eq. 22) must vanish, so ``u1 = u2 xc/zc``,
        and the horizontal force ``cos(theta) u1 + sin(theta) u2`` (eq. 17) must vanish too.
        """
        return -np.arctan2(self.xc, self.zc)

    def validate(self, source: str) -> None:
        """Reject unphysical values with a :class:`ConfigError` naming the key."""
        for key in ("m", "g", "l", "Ix", "Iy", "Iz", "b", "d"):
            v = getattr(self, key)
            if not v > 0:
                raise ConfigError(f"{source}: '{key}' must be positive, got {v!r}")
        for key in ("Jr", "omega_min", "gamma_x", "gamma_y", "gamma_z",
                    "gamma_phi", "gamma_theta", "gamma_psi"):
            v = getattr(self, key)
            if v < 0:
                raise ConfigError(f"{source}: '{key}' must be non-negative, got {v!r}")
        if not self.omega_max > self.omega_min:
            raise ConfigError(
                f"{source}: 'omega_max' ({self.omega_max!r}) must exceed 'omega_min' "
                f"({self.omega_min!r})"
            )
        if not self.tilt_max > 0:
            raise ConfigError(f"{source}: 'tilt_max' must be positive, got {self.tilt_max!r}")
        if not self.det_xz > 0:
            raise ConfigError(
                f"{source}: inertia matrix is not positive definite: Ix*Iz - Ixz^2 = "
                f"{self.det_xz:.6g} <= 0 (Ix={self.Ix!r}, Iz={self.Iz!r}, Ixz={self.Ixz!r})"
            )


jax.tree_util.register_dataclass(
    Vehicle,
    data_fields=[f.name for f in dataclasses.fields(Vehicle) if f.name != "name"],
    meta_fields=["name"],
)

_AERO = ("cT", "cD", "rho", "A", "R")
_AERO_TOL = 0.01  # relative agreement required between b, d and eq. (12), (19)


def vehicle_from_mapping(mapping: dict[str, Any], source: str) -> Vehicle:
    """Build a :class:`Vehicle` from a flat mapping, resolving ``b`` and ``d`` from eq. (12), (19).

    If the aerodynamic data ``cT, cD, rho, A, R`` are given, ``b`` and ``d`` are computed from
    them when absent, and checked against them (1 % relative) when present.
    """
    data = dict(mapping)
    aero = {k: data.pop(k) for k in _AERO if k in data}
    if aero:
        missing = [k for k in _AERO if k not in aero]
        if missing:
            raise ConfigError(
                f"{source}: aerodynamic data incomplete, missing {', '.join(missing)} "
                "(give all of cT, cD, rho, A, R or none)"
            )
        from birotor.config import _check_float

        cT, cD, rho, A, R = (_check_float(k, aero[k], source) for k in _AERO)
        for k, v in zip(_AERO, (cT, cD, rho, A, R), strict=True):
            if not v > 0:
                raise ConfigError(f"{source}: '{k}' must be positive, got {v!r}")
        b = cT * rho * A * R**2  # eq. (12)
        d = cD * rho * A * R**3  # eq. (19) (printed with 'b' on the left: errata)
        for key, derived in (("b", b), ("d", d)):
            if key in data:
                given = _check_float(key, data[key], source)
                if abs(given - derived) > _AERO_TOL * abs(derived):
                    eq = "12" if key == "b" else "19"
                    raise ConfigError(
                        f"{source}: '{key}' = {given!r} disagrees with eq. ({eq}) from the "
                        f"aerodynamic data ({derived:.6g}) by more than {_AERO_TOL:.0%}"
                    )
            else:
                data[key] = derived
    return build(Vehicle, data, source)


def load_vehicle(path: str | Path | None = None) -> Vehicle:
    """Load a vehicle TOML file; ``None`` gives the paper's Table 1 vehicle."""
    if path is None:
        ref = resources.files("birotor") / "data" / "paper_table1.toml"
        with resources.as_file(ref) as p:
            return vehicle_from_mapping(load_toml(p), "paper_table1.toml")
    p = Path(path)
    return vehicle_from_mapping(load_toml(p), str(p))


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
