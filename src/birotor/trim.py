"""Equilibria (trims) of a vehicle on a plant: hover, and steady level flight at a velocity.

A trim is a state at which the plant's own right-hand side gives zero acceleration with the
actuators held: the attitude ``(phi, theta)`` and the actuators ``(omega1, omega2, tilt1,
tilt2)`` for a given yaw ``psi`` (default 0), inertial velocity ``V = (vx, vy, vz)`` and zero
body rates.  The six unknowns

.. math:: z = (\\phi, \\theta, tilt_1, tilt_2, \\omega_1, \\omega_2)

solve six equations, the accelerations of the plant:

.. math::

    m \\ddot p = R(\\phi, \\theta, \\psi) (u_1, 0, u_2)^T - m g e_z - \\Gamma V = 0
    \\quad\\text{(eq. 15-17)},\\qquad
    I \\dot\\omega = M(z) = 0 \\quad\\text{(eq. 22, 27 at zero rates)},

with ``u1, u2, M`` the wrench of eq. (11)-(25) of the actuators (:func:`birotor.dynamics.
actuator_wrench`) and ``Gamma = diag(gamma_x, gamma_y, gamma_z)`` the friction of eq. (15).  At
zero rates the gyroscopic and rotational friction terms vanish, so for the ``paper`` plant
(eq. 29) and the ``rigid`` plant the equations are the same; they are nevertheless evaluated
through each plant's own right-hand side (:func:`birotor.dynamics.derivative_from_wrench` and
:meth:`birotor.plants.RigidPlant.derivative`), and for ``mujoco`` through MuJoCo's
``mj_forward`` (``qacc``, :meth:`birotor.plants.mujoco_engine.Engine.accelerations`).

Solution: Newton's method with the Jacobian by ``jax.jacfwd`` (in float64, without touching
JAX's global flag) for ``paper`` and ``rigid``; for ``mujoco`` the rigid trim refined by Newton
with a central-difference Jacobian in NumPy (often the rigid trim already meets the tolerance:
then no iteration is made).  The start is the closed-form hover (``docs/conventions.md`` §9):

.. math::

    \\tan tilt = x_c / z_c,\\quad \\theta = -tilt,\\quad \\phi = 0,\\quad
    2 b \\omega^2 = m g .

**Tolerance:** a trim is returned when the largest acceleration, in SI units (m/s^2 and
rad/s^2), is at most :data:`TOLERANCE` (1e-10), within :data:`MAX_ITERATIONS` Newton steps;
otherwise, and when the solution leaves the vehicle's limits (``omega_min``, ``omega_max``,
``tilt_max``) or the attitude leaves ``(-pi/2, pi/2)``, :class:`TrimError` (one line).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from birotor.config import ConfigError, shorten
from birotor.conventions import STATE_NAMES, Actuators, State
from birotor.dynamics import actuator_wrench, derivative_from_wrench
from birotor.vehicle import Vehicle

#: Largest acceleration (m/s^2, rad/s^2) of a trim.
TOLERANCE = 1e-10
#: Newton steps at most (the start is close: 3 to 6 steps are typical).
MAX_ITERATIONS = 50
#: Plants that can be trimmed.
TRIM_PLANTS: tuple[str, ...] = ("paper", "rigid", "mujoco")
#: Largest speed accepted (m/s): the simulator's default envelope (``SimConfig.max_speed``).
MAX_SPEED = 1e3


class TrimError(ConfigError):
    """No trim within the tolerance and the vehicle's limits (one line saying why)."""


@dataclasses.dataclass(frozen=True)
class Trim:
    """An equilibrium of a plant (SI units, radians).

    Attributes
    ----------
    plant : the plant's name (``paper``, ``rigid``, ``mujoco``).
    velocity : the inertial velocity ``(vx, vy, vz)`` (m/s); zero for hover.
    state : the 12 paper states of eq. (36) (position as given, rates zero).
    actuators : ``(omega1, omega2, tilt1, tilt2)`` (rad/s, rad).
    inputs : the virtual inputs ``(u1, u2, u3, u4)`` of eq. (22) of those actuators (N, N m).
    residual : the largest acceleration left (m/s^2 or rad/s^2), at most :data:`TOLERANCE`.
    iterations : Newton steps taken (for ``mujoco``: the refinement's, after the rigid trim).
    vehicle : the vehicle's name.
    """

    plant: str
    velocity: tuple[float, float, float]
    state: tuple[float, ...]
    actuators: tuple[float, float, float, float]
    inputs: tuple[float, float, float, float]
    residual: float
    iterations: int
    vehicle: str = "vehicle"

    @property
    def phi(self) -> float:
        return self.state[6]

    @property
    def theta(self) -> float:
        return self.state[8]

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly: every field, the states by name."""
        return {"plant": self.plant, "vehicle": self.vehicle, "velocity": list(self.velocity),
                "state": dict(zip(STATE_NAMES, self.state, strict=True)),
                "actuators": dict(zip(("omega1", "omega2", "tilt1", "tilt2"), self.actuators, strict=True)),
                "inputs": dict(zip(("u1", "u2", "u3", "u4"), self.inputs, strict=True)),
                "residual": self.residual, "iterations": self.iterations}

    def to_toml(self, vehicle_file: str | None = None) -> str:
        """A run config (``birotor simulate --config``) that starts at this trim: ``[plant]``
        ``name`` and the 12 states in ``[initial]`` (``repr`` of each float, so they read back
        exactly); ``[vehicle] file`` when the vehicle came from a file.  The actuators, inputs
        and residual are comments."""
        lines = [f"# birotor trim of {self.vehicle!r} on the {self.plant} plant at velocity "
                 f"({', '.join(repr(v) for v in self.velocity)}) m/s",
                 f"# residual {self.residual:.3e} (m/s^2, rad/s^2) after {self.iterations} Newton steps",
                 "# actuators: " + ", ".join(f"{k} = {v!r}" for k, v in zip(
                     ("omega1", "omega2", "tilt1", "tilt2"), self.actuators, strict=True)),
                 "# inputs: " + ", ".join(f"{k} = {v!r}" for k, v in zip(
                     ("u1", "u2", "u3", "u4"), self.inputs, strict=True)), ""]
        if vehicle_file is not None:
            lines += ["[vehicle]", f"file = {_toml_string(vehicle_file)}", ""]
        lines += ["[plant]", f'name = "{self.plant}"', "", "[initial]"]
        lines += [f"{k} = {float(v)!r}" for k, v in zip(STATE_NAMES, self.state, strict=True)]
        return "\n".join(lines) + "\n"


def _toml_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def hover_guess(v: Vehicle) -> np.ndarray:
    """The closed-form hover ``z = (phi, theta, tilt1, tilt2, omega1, omega2)``: the thrust line
    through the centre of mass (``tan tilt = xc / zc``), the body pitched by ``-tilt`` so that it
    is vertical, each rotor carrying half the weight (``b omega^2 = m g / 2``, eq. 11)."""
    tilt = math.atan(v.xc / v.zc) if v.zc != 0 else math.copysign(0.5 * math.pi, v.xc)
    w = math.sqrt(v.m * v.g / (2.0 * v.b))
    return np.array([0.0, -tilt, tilt, tilt, w, w])


def _unknowns(z: Any) -> tuple[Any, Any, Actuators]:
    return z[0], z[1], Actuators(z[4], z[5], z[2], z[3])


def _state(z: Any, velocity: Any, psi: float, position: Any) -> State:
    phi, theta, _ = _unknowns(z)
    zero = 0.0 * phi
    return State(position[0] + zero, velocity[0] + zero, position[1] + zero, velocity[1] + zero,
                 position[2] + zero, velocity[2] + zero, phi, zero, theta, zero, psi + zero, zero)


def accelerations(plant: str, v: Vehicle, z: Any, velocity: Any, psi: float = 0.0,
                  position: Any = (0.0, 0.0, 0.0)) -> Any:
    """The six accelerations ``(x'', y'', z'', p', q', r')`` of a JAX plant (``paper`` or
    ``rigid``) at the unknowns ``z`` (rates zero): the residual of the trim equations."""
    _, _, act = _unknowns(z)
    s = _state(z, velocity, psi, position)
    w = actuator_wrench(act, v)  # eq. (11)-(25)
    if plant == "paper":
        d = derivative_from_wrench(s, w, v)  # eq. (29)
        return jnp.stack([d.x_dot, d.y_dot, d.z_dot, d.phi_dot, d.theta_dot, d.psi_dot])
    from birotor.plants.rigid import RigidPlant, body_from_paper_state

    b, _ = body_from_paper_state(s)
    d = RigidPlant(v).derivative(b, w, jnp.zeros(3), None, act)  # with its drag, in still air
    return jnp.concatenate([d.vel, d.omega])


def _mujoco_accelerations(v: Vehicle, z: np.ndarray, velocity: Any, psi: float, position: Any) -> np.ndarray:
    from birotor.attitude import quat_from_euler
    from birotor.plants import mujoco_engine

    eng = mujoco_engine.engine_for(v, 1e-3, "trim")
    with jax.enable_x64(True):
        q = np.asarray(quat_from_euler(jnp.float64(z[0]), jnp.float64(z[1]), jnp.float64(psi)))
    x = np.concatenate([np.asarray(position, float), q, np.asarray(velocity, float), np.zeros(3)])
    return eng.accelerations(x, np.array([z[4], z[5], z[2], z[3]]))


@functools.lru_cache(maxsize=32)
def _compiled(plant: str, v: Vehicle) -> tuple[Any, Any]:
    """The jitted residual ``f(z, velocity, psi, position)`` of a JAX plant and its Jacobian in
    ``z`` (``jax.jacfwd``), once per plant and vehicle."""
    def f(z: Any, vel: Any, psi: Any, pos: Any) -> Any:
        return accelerations(plant, v, z, vel, psi, pos)

    return jax.jit(f), jax.jit(jax.jacfwd(f))


def refine_mujoco(v: Vehicle, z: np.ndarray, velocity: Any, psi: float = 0.0,
                  position: Any = (0.0, 0.0, 0.0), tol: float = TOLERANCE,
                  max_iter: int = MAX_ITERATIONS) -> tuple[np.ndarray, float, int]:
    """Newton on MuJoCo's accelerations (``mj_forward``) from the unknowns ``z`` (the rigid
    trim), with a central-difference Jacobian (steps ``1e-6 max(1, |z_i|)``); returns
    ``(z, residual, steps)`` (no step when ``z`` already meets ``tol``)."""
    def fm(z: np.ndarray) -> np.ndarray:
        return _mujoco_accelerations(v, z, velocity, psi, position)

    def jm(z: np.ndarray) -> np.ndarray:
        h = 1e-6 * np.maximum(1.0, np.abs(z))
        cols = [(fm(z + h[i] * e) - fm(z - h[i] * e)) / (2.0 * h[i]) for i, e in enumerate(np.eye(6))]
        return np.stack(cols, axis=1)

    return _newton(fm, jm, np.asarray(z, dtype=float), tol, max_iter)


def _newton(f: Any, jac: Any, z: np.ndarray, tol: float, max_iter: int) -> tuple[np.ndarray, float, int]:
    """Newton's method with step halving (at most 30 halvings a step) on ``f(z) = 0``; returns
    ``(z, max |f(z)|, steps)``, stopping at ``max |f| <= tol`` or after ``max_iter`` steps."""
    r = f(z)
    res = float(np.max(np.abs(r)))
    k = 0
    while not res <= tol and k < max_iter:
        k += 1
        try:
            dz = np.linalg.solve(jac(z), -r)
        except np.linalg.LinAlgError:
            break
        lam = 1.0
        for _ in range(30):
            zn = z + lam * dz
            rn = f(zn)
            rn_max = float(np.max(np.abs(rn)))
            if rn_max < res or not math.isfinite(res):
                break
            lam *= 0.5
        else:
            break
        z, r, res = zn, rn, rn_max
    return z, res, k


def _check_velocity(velocity: Any) -> tuple[float, float, float]:
    try:
        vel = tuple(float(x) for x in velocity)
    except (TypeError, ValueError):
        raise ConfigError(f"trim: velocity must be three numbers (vx, vy, vz) in m/s, got "
                          f"{shorten(velocity)}") from None
    if len(vel) != 3 or not all(math.isfinite(x) and abs(x) <= MAX_SPEED for x in vel):
        raise ConfigError(f"trim: velocity must be three finite numbers (vx, vy, vz), each at most "
                          f"{MAX_SPEED:g} m/s in magnitude (the simulator's speed envelope), got "
                          f"{shorten(velocity)}")
    return vel  # type: ignore[return-value]


def trim(vehicle: Vehicle | Any, plant: str | None = None, velocity: Any = (0.0, 0.0, 0.0),
         psi: float = 0.0, position: Any = (0.0, 0.0, 0.0), tol: float = TOLERANCE,
         max_iter: int = MAX_ITERATIONS) -> Trim:
    """The trim of ``vehicle`` on ``plant`` at the inertial ``velocity`` (default: hover).

    Parameters
    ----------
    vehicle : a :class:`~birotor.vehicle.Vehicle`, or a plant (:func:`birotor.plants.make_plant`;
        its name and vehicle are used, its options do not matter at an equilibrium).
    plant : ``"paper"`` (default), ``"rigid"`` or ``"mujoco"``; ignored when ``vehicle`` is a
        plant.
    velocity : ``(vx, vy, vz)`` in m/s (level flight: the attitude balances the friction
        ``Gamma V`` of eq. 15; with the paper's vehicle, whose friction is zero, every velocity
        trims at the hover attitude).
    psi : the yaw (rad).  position : ``(x, y, z)`` of the returned state (m).
    tol, max_iter : the tolerance on the accelerations (m/s^2, rad/s^2) and the Newton steps.

    Returns
    -------
    Trim
        With ``residual <= tol``.

    Raises
    ------
    TrimError
        Newton did not reach ``tol`` (no equilibrium near the hover: a drag the thrust cannot
        balance), or the trim needs rotor speeds outside ``[omega_min, omega_max]``, tilts beyond
        ``tilt_max``, or a roll or pitch beyond ``pi/2``.
    """
    from birotor.plants import AbstractPlant

    if isinstance(vehicle, AbstractPlant):
        plant, vehicle = vehicle.name, vehicle.vehicle
    plant = "paper" if plant is None else plant
    if plant not in TRIM_PLANTS:
        raise ConfigError(f"trim: unknown plant {shorten(plant)}; choose from {', '.join(TRIM_PLANTS)}")
    if not isinstance(vehicle, Vehicle) or not vehicle.is_single:
        raise ConfigError(f"trim: the vehicle must be one Vehicle (load_vehicle), got {shorten(vehicle)}")
    vel = _check_velocity(velocity)
    pos = tuple(float(p) for p in position)
    v = vehicle
    what = (f"trim of {v.name!r} on the {plant} plant at velocity "
            f"({', '.join(f'{x:g}' for x in vel)}) m/s")
    f_jit, jac_jit = _compiled("rigid" if plant == "mujoco" else plant, v)
    with jax.enable_x64(True):
        args = (jnp.asarray(vel, dtype=jnp.float64), jnp.float64(psi), jnp.asarray(pos, dtype=jnp.float64))
        z, res, k = _newton(lambda z: np.asarray(f_jit(jnp.asarray(z), *args)),
                            lambda z: np.asarray(jac_jit(jnp.asarray(z), *args)), hover_guess(v), tol,
                            max_iter)
    if plant == "mujoco" and res <= tol:
        z, res, k = refine_mujoco(v, z, vel, psi, pos, tol, max_iter)
    if not res <= tol:
        raise TrimError(f"{what}: no equilibrium found: Newton's method stopped at "
                        f"accelerations of {res:.3g} (tolerance {tol:g} m/s^2, rad/s^2) after {k} steps")
    z = np.array(z, dtype=float)
    wrapped = np.remainder(z[:4] + math.pi, 2.0 * math.pi) - math.pi
    z[:4] = np.where(np.abs(z[:4]) > math.pi, wrapped, z[:4])  # angles into [-pi, pi]
    z[4:] = np.abs(z[4:])  # the thrust is b omega^2; at zero rates the sign does not enter
    phi, theta, t1, t2, w1, w2 = (float(x) for x in z)
    if not (abs(phi) < 0.5 * math.pi and abs(theta) < 0.5 * math.pi):
        raise TrimError(f"{what}: the equilibrium found has roll {phi:.4g} rad and pitch {theta:.4g} "
                        "rad, beyond pi/2 (upside down)")
    for name, w in (("omega1", w1), ("omega2", w2)):
        if not v.omega_min <= w <= v.omega_max:
            raise TrimError(f"{what}: needs {name} = {w:.6g} rad/s, outside [omega_min, omega_max] = "
                            f"[{v.omega_min:g}, {v.omega_max:g}]: the rotors cannot carry weight and drag")
    for name, t in (("tilt1", t1), ("tilt2", t2)):
        if not abs(t) <= v.tilt_max:
            raise TrimError(f"{what}: needs {name} = {t:.6g} rad, beyond tilt_max = {v.tilt_max:g}")
    act = Actuators(w1, w2, t1, t2)
    with jax.enable_x64(True):
        u = actuator_wrench(Actuators(*(jnp.float64(a) for a in act)), v).inputs
        state = _state(jnp.asarray(z), jnp.asarray(vel), psi, jnp.asarray(pos))
        inputs = tuple(float(x) + 0.0 for x in u)  # + 0.0: no negative zeros
        st = tuple(float(x) + 0.0 for x in state)
    return Trim(plant, vel, st, (w1, w2, t1, t2), inputs, res, k, str(v.name))  # type: ignore[arg-type]


__all__ = ["MAX_ITERATIONS", "TOLERANCE", "TRIM_PLANTS", "Trim", "TrimError", "accelerations",
           "hover_guess", "refine_mujoco", "trim"]
