"""MuJoCo models generated from a :class:`~birotor.vehicle.Vehicle`, and a numpy engine that steps them.

MuJoCo is the independent check of the paper's model (the paper made it with ADAMS): the
vehicle is written as a multibody system (an airframe, two tilt bodies, two spinning
propellers), and MuJoCo's own multibody dynamics produce what eq. (17) and (27)-(29) write
down by hand, in particular the gyroscopic torque of the spinning rotors (eq. 23-25).

Model (:func:`mjcf_from_vehicle`)
---------------------------------
* ``airframe``: a free body whose frame is the body frame B of :mod:`birotor.conventions`
  (``x_B`` forward, ``y_B`` left, ``z_B`` up), with its origin at the centre of mass of the
  *whole* vehicle, so the free joint's position is ``(x, y, z)`` and its quaternion is
  ``R_B^G``.
* ``tilt1``, ``tilt2``: bodies at the hubs ``r_1 = (x_c, +l, z_c)`` and ``r_2 = (x_c, -l, z_c)``
  (eq. 21), rotated about ``y_B`` by the tilt angles (eq. 2, 3): the rotor axis is
  ``a_i = (sin tilt_i, 0, cos tilt_i)`` in B.  They have **no joint**: the tilt is set
  ideally through ``model.body_quat`` before each step (:func:`set_tilts`), a zero-order hold
  of the tilt exactly as in the paper's model (no servo dynamics, and no torque from turning a
  spinning rotor).  They carry no mass.
* ``prop1``, ``prop2``: the propellers, each on a hinge joint along its rotor axis: rotor 1
  spins about ``+z_T1`` and rotor 2 about ``-z_T2``.  A propeller has a tiny mass
  ``m_p = 1e-6 m`` at the hub and the isotropic inertia ``J_r I_3``: its spin-axis inertia is
  ``J_r`` and the total inertia of the vehicle does not depend on the tilt angles.
* The airframe's mass ``m_a = m - 2 m_p``, centre of mass ``c_a`` and inertia ``I_a`` (about
  ``c_a``) are what is left of the vehicle once the propellers are taken out (parallel-axis
  theorem), so that the totals are exactly the vehicle's:

  .. math::

     m_a c_a + m_p (r_1 + r_2) = 0, \\qquad
     I_a + m_a S(c_a) + \\sum_i \\left(J_r I_3 + m_p S(r_i)\\right) = I, \\qquad
     S(r) = |r|^2 I_3 - r r^T,

  with ``I = [[Ix, 0, Ixz], [0, Iy, 0], [Ixz, 0, Iz]]`` of eq. (8).
* Thrust ``f_i = b omega_i^2`` along ``a_i`` (eq. 11) and drag torque ``M_i = d omega_i^2``
  (eq. 18), ``-M_1 a_1`` for rotor 1 and ``+M_2 a_2`` for rotor 2 (eq. 20), are two site
  actuators at the hubs, with ``ctrl_i = omega_i^2``; their moment about the centre of mass
  is eq. (21), (22).
* Aerodynamic friction, force ``-gamma_{x,y,z} (x', y', z')`` (world frame, eq. 15) and
  torque ``-gamma_{phi,theta,psi} w |w|`` on the body rates (eq. 26), is added to
  ``qfrc_passive`` by ``mjcb_passive`` at every Runge-Kutta stage, with the coefficients read
  from the model (``<custom><numeric name="birotor_friction">``).

Rotor spin (the gyroscopic torque)
----------------------------------
The rotor speeds are prescribed relative to the airframe, as the paper's motors hold them: the
spin joints' velocities are set to ``omega_1`` and ``omega_2`` before every ``mj_step``, and at
every Runge-Kutta stage ``mjcb_control`` applies the motor torque ``tau`` (``qfrc_applied`` of
the two spin dofs) that keeps their accelerations exactly zero.  With ``M`` MuJoCo's joint-space
inertia, ``f`` every other generalized force (``qfrc_smooth``) and ``S`` the spin dofs:

.. math::

   \\ddot q_S = (M^{-1} f)_S + (M^{-1})_{SS} \\tau = 0
   \\quad\\Rightarrow\\quad \\tau = -\\left[(M^{-1})_{SS}\\right]^{-1} (M^{-1} f)_S .

The airframe's equations are then ``M_BB q''_B = f_B``: Euler's equation with the total inertia
``I`` and the rotor momentum ``h = J_r (omega_1 a_1 - omega_2 a_2)`` (eq. 24, 25), whose
gyroscopic term ``-w x h`` comes out of MuJoCo's recursive Newton-Euler bias forces.  Without
the motor torque the propellers would spin freely (their absolute axial rate conserved), and
the airframe would feel the inertia ``I - J_r (a_1 a_1^T + a_2 a_2^T)``: a relative error of
``J_r / I`` (0.07 % for Table 1) in the angular acceleration, which depends on the tilt.

Engine (:class:`Engine`, :func:`advance_batch`)
-----------------------------------------------
The rigid-body state is the 13-vector ``[p (3, world), quat (4, w x y z, body to world),
v (3, world-frame velocity), w (3, body-frame angular velocity)]``: exactly MuJoCo's free joint
(its linear velocity is in the world frame, its angular velocity in the body frame).  The
actuators ``(omega1, omega2, tilt1, tilt2)`` are held over the ``n`` steps of an
:meth:`Engine.advance`.  The spin joints' positions are zeroed at the start of every call (the
propellers are isotropic with their centre of mass on the axis, so their angle does not enter
the dynamics), which makes the engine stateless: the same inputs give bit-identical outputs.

Numerical trouble never raises: it returns a fault code (:func:`fault_text`), a bit mask of the
MuJoCo warnings that were raised (bit ``1 << w`` for ``w`` in ``mjtWarning``: 1 INERTIA,
2 CONTACTFULL, 4 CNSTRFULL, 8 BADQPOS, 16 BADQVEL, 32 BADQACC, 64 BADCTRL) and of
:data:`FAULT_NONFINITE_STATE` (256), :data:`FAULT_NONFINITE_INPUT` (512), :data:`FAULT_CALLBACK`
(1024), :data:`FAULT_ENGINE` (2048) and :data:`FAULT_BAD_QUATERNION` (4096).  MuJoCo's automatic
reset is disabled, so a divergence is seen and not silently restarted from ``qpos0``.
"""

from __future__ import annotations

import collections
import copy
import ctypes
import dataclasses
import functools
import math
import threading
from typing import Any
from xml.sax.saxutils import quoteattr

import mujoco
import numpy as np

from birotor.config import ConfigError, shorten
from birotor.vehicle import Vehicle

#: Mass of each propeller as a fraction of the vehicle's (MuJoCo needs a moving body to have
#: a mass of at least ``mjMINVAL`` = 1e-15); the airframe carries the rest.
PROP_MASS_FRACTION = 1e-6
#: Smallest non-zero rotor inertia MuJoCo accepts for a spinning body (``mjMINVAL``).
MIN_ROTOR_INERTIA = mujoco.mjMINVAL

#: Vehicle fields in the order of a parameter row of :func:`advance_batch` (every number).
PARAM_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Vehicle) if f.name != "name")

#: Fault bits (besides ``1 << w`` for each MuJoCo warning ``w`` of ``mjtWarning``).
FAULT_NONFINITE_STATE = 1 << 8
FAULT_NONFINITE_INPUT = 1 << 9
FAULT_CALLBACK = 1 << 10
FAULT_ENGINE = 1 << 11
FAULT_BAD_QUATERNION = 1 << 12

_N_WARNING = int(mujoco.mjtWarning.mjNWARNING)
_WARNING_TEXT = {
    "mjWARN_INERTIA": "(near) singular inertia matrix",
    "mjWARN_CONTACTFULL": "too many contacts",
    "mjWARN_CNSTRFULL": "too many constraints",
    "mjWARN_BADQPOS": "bad position: NaN, inf or |qpos| > 1e10",
    "mjWARN_BADQVEL": "bad velocity: NaN, inf or |qvel| > 1e10",
    "mjWARN_BADQACC": "bad acceleration: NaN, inf or |qacc| > 1e10",
    "mjWARN_BADCTRL": "bad control: NaN, inf or omega^2 > 1e10 (rotor speed above 1e5 rad/s); "
                      "MuJoCo zeroed the controls",
}
_OTHER_TEXT = {
    FAULT_NONFINITE_STATE: "the state is not finite (NaN or inf)",
    FAULT_NONFINITE_INPUT: "the actuator command (rotor speeds, tilts) is not finite",
    FAULT_CALLBACK: "a MuJoCo callback of the engine failed",
    FAULT_ENGINE: "MuJoCo stopped with an error",
    FAULT_BAD_QUATERNION: "the attitude quaternion has (near) zero norm",
}

#: First entry of the model's ``birotor_layout`` numeric: marks a model of this module (the
#: callbacks leave other models to the callbacks installed before them).
_MAGIC = 271828.125
_LAYOUT = "birotor_layout"
_FRICTION = "birotor_friction"
_GAMMAS = ("gamma_x", "gamma_y", "gamma_z", "gamma_phi", "gamma_theta", "gamma_psi")
#: MuJoCo's callbacks are process-wide: one engine steps (or one model compiles) at a time.
_LOCK = threading.RLock()


def mujoco_version() -> str:
    """The version of the MuJoCo library in use, e.g. ``"4.0.1"``."""
    return str(mujoco.mj_versionString())


# --------------------------------------------------------------------------------------------
# The model
# --------------------------------------------------------------------------------------------


def _num(x: Any) -> str:
    """A number for the XML: ``repr`` of the float, which reads back exactly."""
    return repr(float(x))


def _vec(*xs: Any) -> str:
    return " ".join(_num(x) for x in xs)


def _label(name: str) -> str:
    """The vehicle's name as an XML attribute: printable characters only, escaped and quoted."""
    text = "".join(c if c.isprintable() else "?" for c in str(name))[:200]
    return quoteattr(text)


def _check_vehicle(v: Any, source: str) -> None:
    if not isinstance(v, Vehicle):
        raise ConfigError(f"{source}: a MuJoCo model needs a Vehicle, got {shorten(v)}")
    if not v.is_single:
        raise ConfigError(f"{source}: a MuJoCo model is built for one vehicle, not a stacked batch "
                          f"(name {shorten(v.name)})")


def _check_timestep(timestep: Any, source: str) -> float:
    try:
        h = float(timestep)
    except (TypeError, ValueError, OverflowError):
        raise ConfigError(f"{source}: the MuJoCo timestep must be a number, got "
                          f"{shorten(timestep)}") from None
    if not (math.isfinite(h) and h > 0):
        raise ConfigError(f"{source}: the MuJoCo timestep must be finite and positive, got "
                          f"{shorten(timestep)}")
    return h


def hub_positions(v: Vehicle) -> np.ndarray:
    """Rotor hubs relative to the centre of mass in B: ``(x_c, +l, z_c)``, ``(x_c, -l, z_c)`` (eq. 21)."""
    return np.array([[v.xc, v.l, v.zc], [v.xc, -v.l, v.zc]], dtype=np.float64)


def _shift(r: np.ndarray) -> np.ndarray:
    """``S(r) = |r|^2 I - r r^T``: the parallel-axis term of a unit mass at ``r``."""
    return float(r @ r) * np.eye(3) - np.outer(r, r)


@dataclasses.dataclass(frozen=True)
class Airframe:
    """Mass properties of the airframe body (the vehicle minus its propellers).

    Attributes
    ----------
    mass : ``m_a = m - 2 m_p`` (kg).
    com : ``c_a = -m_p (r_1 + r_2) / m_a`` in B (m), the airframe's ``<inertial pos>``.
    inertia : ``I_a = I - 2 J_r I_3 - m_p (S(r_1) + S(r_2)) - m_a S(c_a)`` about ``c_a`` (kg m^2).
    prop_mass : ``m_p`` of each propeller (kg); 0 when ``J_r = 0`` (no spinning bodies then).
    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray
    prop_mass: float

    @property
    def principal_moments(self) -> np.ndarray:
        """Eigenvalues of :attr:`inertia`, ascending."""
        return np.linalg.eigvalsh(self.inertia)


def airframe_of(v: Vehicle) -> Airframe:
    """The airframe's mass, centre of mass and inertia that make the totals exactly the vehicle's."""
    mp = PROP_MASS_FRACTION * float(v.m) if float(v.Jr) > 0 else 0.0
    r = hub_positions(v)
    ma = float(v.m) - 2.0 * mp
    ca = -mp * (r[0] + r[1]) / ma
    I = np.array(v.inertia, dtype=np.float64)  # eq. (8)
    Ia = I - 2.0 * float(v.Jr) * np.eye(3) - mp * (_shift(r[0]) + _shift(r[1])) - ma * _shift(ca)
    Ia = 0.5 * (Ia + Ia.T)
    return Airframe(ma, ca, Ia, mp)


def _check_buildable(v: Vehicle, source: str) -> Airframe:
    """Refuse, in one line, a vehicle whose airframe MuJoCo cannot represent."""
    jr = float(v.Jr)
    if 0 < jr < MIN_ROTOR_INERTIA:
        raise ConfigError(f"{source}: MuJoCo cannot build this vehicle: 'Jr' ({v.Jr!r}) is below "
                          f"{MIN_ROTOR_INERTIA:g} kg m^2, the smallest inertia of a spinning body "
                          "(use 0 for no rotor inertia)")
    af = airframe_of(v)
    lo, mid, hi = (float(x) for x in af.principal_moments)
    values = (f"(Ix={v.Ix!r}, Iy={v.Iy!r}, Iz={v.Iz!r}, Ixz={v.Ixz!r}, Jr={v.Jr!r}, m={v.m!r}, "
              f"xc={v.xc!r}, l={v.l!r}, zc={v.zc!r})")
    what = (f"the airframe inertia left after removing the rotors (2 Jr = {2 * jr:.6g} from each "
            f"principal moment, and the propeller masses) has principal moments {lo:.6g}, {mid:.6g}, "
            f"{hi:.6g}")
    if not lo >= MIN_ROTOR_INERTIA:
        raise ConfigError(f"{source}: MuJoCo cannot build this vehicle: {what}, not positive definite "
                          f"{values}")
    if hi > (lo + mid) * (1.0 + 1e-12):
        raise ConfigError(f"{source}: MuJoCo cannot build this vehicle: {what}, which violate the "
                          f"triangle inequality (largest > sum of the others) {values}")
    return af


def tilt_quat(tilt: float) -> np.ndarray:
    """Quaternion ``(w, x, y, z)`` of the rotation about ``y_B`` by ``tilt`` (eq. 2, 3).

    It turns ``z_B`` into the rotor axis ``(sin tilt, 0, cos tilt)``: a positive tilt turns the
    thrust towards ``+x_B``.
    """
    half = 0.5 * float(tilt)
    return np.array([math.cos(half), 0.0, math.sin(half), 0.0])


def mjcf_from_vehicle(v: Vehicle, timestep: float, source: str = "vehicle") -> str:
    """The MJCF (XML) text of the vehicle's MuJoCo model (see the module docstring).

    Parameters
    ----------
    v
        One vehicle (not a stacked batch).
    timestep
        MuJoCo's integration step ``h`` (s); the integrator is RK4.
    source
        Names the vehicle in error messages.

    Every number is written with ``repr(float(x))`` (it reads back exactly), and the vehicle's
    name is the only text from the user: it is escaped (``quoteattr``).  The tilt bodies are
    written untilted; :func:`set_tilts` turns them.
    """
    _check_vehicle(v, source)
    h = _check_timestep(timestep, source)
    af = airframe_of(v)
    spin = af.prop_mass > 0
    r = hub_positions(v)
    scale = float(v.l)
    arm_r = 0.03 * scale
    disc_r, disc_h = 0.35 * scale, 0.01 * scale
    gam = [float(getattr(v, g)) for g in _GAMMAS]
    Ia = af.inertia
    lines = [
        f"<mujoco model={_label(v.name)}>",
        # No inertia from geoms (they are visual only); no fusing of the (static) tilt bodies into
        # the airframe: their orientation is set at run time; the free joint stays in frame B.
        '  <compiler angle="radian" inertiafromgeom="false" fusestatic="false" alignfree="false" '
        'boundmass="0" boundinertia="0" balanceinertia="false" settotalmass="-1"/>',
        # No medium (density, viscosity, wind): the only aerodynamic forces are eq. (11), (15),
        # (18), (26).  Springs and dampers stay enabled: with both disabled MuJoCo skips every
        # passive force, mjcb_passive (the friction) included; the joints have none of them.
        f'  <option timestep="{_num(h)}" integrator="RK4" gravity="{_vec(0.0, 0.0, -float(v.g))}" '
        'wind="0 0 0" density="0" viscosity="0">',
        '    <flag contact="disable" autoreset="disable" clampctrl="disable" energy="disable" '
        'gravity="enable" actuation="enable" sleep="disable"/>',
        "  </option>",
        "  <custom>",
        # layout: marker, free joint's first dof, spin dofs (-1: no spinning bodies, Jr = 0)
        f'    <numeric name="{_LAYOUT}" size="4" data="{_vec(_MAGIC, 0, *((6, 7) if spin else (-1, -1)))}"/>',
        f'    <numeric name="{_FRICTION}" size="6" data="{_vec(*gam)}"/>',
        "  </custom>",
        "  <worldbody>",
        '    <body name="airframe" pos="0 0 0" quat="1 0 0 0">',
        '      <joint name="root" type="free" damping="0" armature="0" frictionloss="0"/>',
        f'      <inertial pos="{_vec(*af.com)}" mass="{_num(af.mass)}" '
        f'fullinertia="{_vec(Ia[0, 0], Ia[1, 1], Ia[2, 2], Ia[0, 1], Ia[0, 2], Ia[1, 2])}"/>',
        f'      <geom name="hull" type="box" size="{_vec(0.15 * scale, 0.1 * scale, 0.05 * scale)}" '
        'contype="0" conaffinity="0" group="1" rgba="0.3 0.3 0.35 1"/>',
    ]
    for i in (0, 1):
        k = i + 1
        lines.append(f'      <geom name="arm{k}" type="capsule" fromto="{_vec(0, 0, 0, *r[i])}" '
                     f'size="{_num(arm_r)}" contype="0" conaffinity="0" group="1" rgba="0.5 0.5 0.55 1"/>')
    for i in (0, 1):
        k = i + 1
        axis = "0 0 1" if i == 0 else "0 0 -1"  # rotor 1 spins about +z_T1, rotor 2 about -z_T2
        color = "0.8 0.2 0.2 0.6" if i == 0 else "0.2 0.3 0.8 0.6"
        lines += [
            f'      <body name="tilt{k}" pos="{_vec(*r[i])}" quat="1 0 0 0">',
            f'        <site name="hub{k}" pos="0 0 0" size="{_num(0.5 * arm_r)}" group="1"/>',
            f'        <body name="prop{k}" pos="0 0 0" quat="1 0 0 0">',
        ]
        if spin:
            lines += [
                f'          <joint name="spin{k}" type="hinge" pos="0 0 0" axis="{axis}" limited="false" '
                'damping="0" stiffness="0" armature="0" frictionloss="0"/>',
                f'          <inertial pos="0 0 0" mass="{_num(af.prop_mass)}" '
                f'diaginertia="{_vec(v.Jr, v.Jr, v.Jr)}"/>',
            ]
        lines += [
            f'          <geom name="disc{k}" type="cylinder" size="{_vec(disc_r, disc_h)}" '
            f'contype="0" conaffinity="0" group="1" rgba="{color}"/>',
            f'          <geom name="blade{k}" type="box" size="{_vec(disc_r, 0.08 * disc_r, disc_h)}" '
            f'pos="{_vec(0, 0, 2 * disc_h)}" contype="0" conaffinity="0" group="1" rgba="0.1 0.1 0.1 1"/>',
            "        </body>",
            "      </body>",
        ]
    lines += ["    </body>", "  </worldbody>", "  <actuator>"]
    for i in (0, 1):
        k = i + 1
        drag = -float(v.d) if i == 0 else float(v.d)  # eq. (20): -M_1 a_1, +M_2 a_2
        lines.append(
            f'    <general name="rotor{k}" site="hub{k}" gear="{_vec(0, 0, v.b, 0, 0, drag)}" '
            'dyntype="none" gaintype="fixed" gainprm="1" biastype="none" ctrllimited="false" '
            'forcelimited="false"/>')  # ctrl = omega^2: f = b omega^2 eq. (11), M = d omega^2 eq. (18)
    lines += ["  </actuator>", "</mujoco>", ""]
    return "\n".join(lines)


def _values(v: Vehicle) -> tuple[float, ...]:
    return tuple(float(getattr(v, f)) for f in PARAM_FIELDS)


@functools.lru_cache(maxsize=32)
def _compile(values: tuple[float, ...], name: str, h: float) -> mujoco.MjModel:
    xml = mjcf_from_vehicle(vehicle_from_values(values, name), h)
    # MuJoCo's compiler runs the forward dynamics (mj_setConst) on a model that has no Python
    # object: a Python mjcb_passive or mjcb_control installed then fails the compilation
    # ("engine error: Python exception raised"), so none is installed while compiling.
    with _LOCK:
        old_p, old_c = mujoco.get_mjcb_passive(), mujoco.get_mjcb_control()
        try:
            if old_p is not None:
                mujoco.set_mjcb_passive(None)
            if old_c is not None:
                mujoco.set_mjcb_control(None)
            return mujoco.MjModel.from_xml_string(xml)
        finally:
            if old_p is not None:
                mujoco.set_mjcb_passive(old_p)
            if old_c is not None:
                mujoco.set_mjcb_control(old_c)


def build_model(v: Vehicle, timestep: float, source: str = "vehicle") -> mujoco.MjModel:
    """The compiled MuJoCo model of ``v`` (cached by the vehicle's values and the timestep).

    Raises
    ------
    ConfigError
        One line naming ``source`` and the values, when MuJoCo cannot represent the vehicle: the
        airframe inertia left after removing the rotors' ``J_r`` and the propellers is not
        positive definite or breaks the triangle inequality, ``0 < J_r < 1e-15``, or MuJoCo's
        compiler refuses the model for another reason.

    The model is shared between callers: do not change it (an :class:`Engine` steps a copy).
    Its tilt bodies are untilted; see :func:`set_tilts`.
    """
    _check_vehicle(v, source)
    h = _check_timestep(timestep, source)
    _check_buildable(v, source)
    try:
        return _compile(_values(v), str(v.name), h)
    except ValueError as exc:  # MuJoCo's compiler
        raise ConfigError(f"{source}: MuJoCo cannot build this vehicle: {shorten(str(exc), 300)}") from None


def set_tilts(model: mujoco.MjModel, tilt1: float, tilt2: float) -> None:
    """Turn the tilt bodies of a model of :func:`build_model` to the tilt angles (rad).

    The tilt is ideal: ``body_quat`` of ``tilt1`` and ``tilt2`` is set, and it holds until the
    next call (a zero-order hold, eq. 2, 3).
    """
    for name, tilt in (("tilt1", tilt1), ("tilt2", tilt2)):
        model.body_quat[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)] = tilt_quat(tilt)


# --------------------------------------------------------------------------------------------
# Callbacks: friction (mjcb_passive) and the motors holding the rotor speeds (mjcb_control)
# --------------------------------------------------------------------------------------------

_PREVIOUS: dict[str, Any] = {"passive": None, "control": None}
_FAILURES = [0]  # exceptions caught inside the callbacks


def _layout(m: mujoco.MjModel) -> tuple[int, int, int] | None:
    """``(free dof, spin dof 1, spin dof 2)`` of a model of this module, else ``None``."""
    if m.nnumeric < 2 or m.numeric_size[0] != 4 or m.numeric_data[0] != _MAGIC:
        return None
    lay = m.numeric_data[1:4]
    return int(lay[0]), int(lay[1]), int(lay[2])


class _Views:
    """Views into one model and data of this module, taken once for the callbacks' fast path.

    The friction coefficients are a view of the model's ``birotor_friction`` numeric: they are
    read from the model at every call (never copied).
    """

    def __init__(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        lay = _layout(m)
        if lay is None:
            raise ValueError("not a model of birotor.plants.mjcf")
        self.model, self.data = m, d
        j, self.s1, self.s2 = lay
        adr = int(m.numeric_adr[1])
        self.gamma = m.numeric_data[adr:adr + 6]  # (gamma_x, y, z, gamma_phi, theta, psi)
        self.friction = bool(np.any(self.gamma))
        #: the external load of the step now running (world force, body torque: 6 floats), or
        #: None; added to the free joint's passive forces with the friction
        self.ext: list[float] | None = None
        self.twist = d.qvel[j:j + 6]  # world-frame velocity, body rates
        self.force = d.qfrc_passive[j:j + 6]
        self.unit = np.zeros((2, m.nv))
        self.sol = np.zeros((2, m.nv))
        if self.s1 >= 0:
            if self.s2 != self.s1 + 1:
                raise ValueError("the spin dofs of a model of birotor.plants.mjcf are adjacent")
            spin = slice(self.s1, self.s2 + 1)
            self.unit[0, self.s1] = 1.0
            self.unit[1, self.s2] = 1.0
            self.tau = d.qfrc_applied[spin]  # the motor torques
            self.qacc_smooth = d.qacc_smooth[spin]
            self.inv_ss = self.sol[:, spin]  # (M^-1)_SS after mj_solveM(sol, unit)
        # the dofs the motor torques depend on: the free joint's angular dofs and the spin dofs
        # (M couples the spin dofs to nothing else: the total centre of mass is the free joint's
        # origin and each propeller's is on its axis)
        self.cols = slice(j + 3, j + 8)
        self.passive = d.qfrc_passive[self.cols]
        self.bias = d.qfrc_bias[self.cols]
        self.actuator = d.qfrc_actuator[self.cols]
        self.sol_cols = self.sol[:, self.cols]
        #: the motor torques' gains ``(g_1 (3), g_2 (3), c_1, c_2)`` (:func:`_hold`); ``None``
        #: until computed at the first stage after the tilts (or the state) were loaded
        self.gain: tuple[float, ...] | None = None
        self.data_address = int(d._address)


_ACTIVE: list[_Views | None] = [None]  # the views of the engine now stepping (under _LOCK)


def _views(m: mujoco.MjModel, d: mujoco.MjData) -> _Views | None:
    a = _ACTIVE[0]
    if a is not None and a.model is m and a.data is d:
        return a
    if _layout(m) is None:
        return None
    return _Views(m, d)  # a model of this module stepped by someone else: the slow path


def _ours(m: mujoco.MjModel, d: mujoco.MjData, kind: str) -> _Views | None:
    """The views of a model of this module, or ``None`` after handing another model to the
    ``kind`` callback (``"passive"`` or ``"control"``) that was installed before ours."""
    a = _views(m, d)
    if a is None:
        prev = _PREVIOUS[kind]
        if prev is not None:
            prev(m, d)
    return a


def _passive(m: mujoco.MjModel, d: mujoco.MjData) -> None:
    """Aerodynamic friction, added to ``qfrc_passive`` at every stage of the integrator.

    .. math:: F = -(\\gamma_x x', \\gamma_y y', \\gamma_z z') \\;\\text{(world, eq. 15)}, \\qquad
              M = -(\\gamma_\\phi p|p|, \\gamma_\\theta q|q|, \\gamma_\\psi r|r|) \\;\\text{(body, eq. 26)}

    The free joint's linear dofs are the world-frame velocity of the airframe origin (the centre
    of mass) and its angular dofs the body-frame rates, so these are its generalized forces.
    """
    try:
        a = _ours(m, d, "passive")
        if a is None:
            return
        f = a.force
        if a.friction:
            gx, gy, gz, gp, gq, gr = a.gamma.tolist()
            vx, vy, vz, p, q, r = a.twist.tolist()
            f += (-gx * vx, -gy * vy, -gz * vz,  # eq. (15)
                  -gp * p * abs(p), -gq * q * abs(q), -gr * r * abs(r))  # eq. (26)
        if a.ext is not None:  # wind (gamma w) and external loads: world force, body torque
            f += a.ext
    except Exception:  # noqa: BLE001 - never raise into MuJoCo; reported as FAULT_CALLBACK
        _FAILURES[0] += 1


def _hold(a: _Views, m: mujoco.MjModel, d: mujoco.MjData) -> None:
    """The motor torques that hold the rotor speeds (``mjcb_control`` of the model of ``a``).

    With the spin dofs' accelerations zero, the airframe's rows of ``M q'' = f + tau`` give
    ``M_BB q''_B = f_B`` and the spin rows give the torques:

    .. math:: \\tau = M_{SB} M_{BB}^{-1} f_B - f_S = G f, \\qquad
              G = -\\left[(M^{-1})_{SS}\\right]^{-1} (M^{-1})_{S,:} = [M_{SB} M_{BB}^{-1}, -I],

    with ``f = qfrc_passive - qfrc_bias + qfrc_actuator`` (``qfrc_smooth`` without ``tau``;
    nothing else is applied: an external load is part of ``qfrc_passive``, :func:`_passive`).
    ``M`` does not change while the tilts are held (in the free
    joint's coordinates, linear in the world frame and angular in the body frame, it depends on
    neither the attitude nor the spin angles: the total centre of mass is the joint's origin,
    each propeller's is on its axis and its inertia is isotropic), and ``M`` couples the spin
    dofs to the angular dofs only; nor does the actuators' part of ``f`` on those dofs (thrusts
    and drag torques fixed in the body frame).  So the rows ``g_i = (M_{SB} M_{BB}^{-1})_i``
    (from MuJoCo's ``mj_solveM``: ``-[(M^{-1})_{SS}]^{-1} (M^{-1})_{SB}``) and the actuators'
    part ``c_i = g_i qfrc_actuator_B - qfrc_actuator_{S_i}`` (MuJoCo's ``mj_fwdActuation``) are
    computed at the first stage after :meth:`Engine._load_values`, and every stage costs
    ``tau_i = g_i (qfrc_passive - qfrc_bias)_B - (qfrc_passive - qfrc_bias)_{S_i} + c_i``; the
    spin accelerations vanish to rounding.
    """
    g = a.gain
    if g is None:
        mujoco.mj_fwdActuation(m, d)  # qfrc_actuator
        mujoco.mj_solveM(m, d, a.sol, a.unit)  # rows: M^-1 e_s1, M^-1 e_s2
        (x1, y1, z1, a11, a21), (x2, y2, z2, a12, a22) = a.sol_cols.tolist()
        det = a11 * a22 - a12 * a21
        # g = -K (M^-1)_SB, K = [(M^-1)_SS]^-1 = [[a22, -a12], [-a21, a11]] / det
        k11, k12, k21, k22 = -a22 / det, a12 / det, a21 / det, -a11 / det
        g = (k11 * x1 + k12 * x2, k11 * y1 + k12 * y2, k11 * z1 + k12 * z2,
             k21 * x1 + k22 * x2, k21 * y1 + k22 * y2, k21 * z1 + k22 * z2)
        fx, fy, fz, f1, f2 = a.actuator.tolist()
        g = a.gain = (*g, g[0] * fx + g[1] * fy + g[2] * fz - f1, g[3] * fx + g[4] * fy + g[5] * fz - f2)
    g11, g12, g13, g21, g22, g23, c1, c2 = g
    p1, p2, p3, p4, p5 = a.passive.tolist()
    b1, b2, b3, b4, b5 = a.bias.tolist()
    f1, f2, f3 = p1 - b1, p2 - b2, p3 - b3
    a.tau[:] = (g11 * f1 + g12 * f2 + g13 * f3 - (p4 - b4) + c1,
                g21 * f1 + g22 * f2 + g23 * f3 - (p5 - b5) + c2)


def _control(m: mujoco.MjModel, d: mujoco.MjData) -> None:
    """``mjcb_control``: the motor torques of :func:`_hold` for a model of this module (other
    models go to the callback installed before)."""
    try:
        a = _ours(m, d, "control")
        if a is not None and a.s1 >= 0:
            _hold(a, m, d)
    except Exception:  # noqa: BLE001 - never raise into MuJoCo; reported as FAULT_CALLBACK
        _FAILURES[0] += 1


# The same callbacks as C function pointers (ctypes), for the engine's own stepping when no other
# callback is installed: MuJoCo then calls them with raw pointers (no Python model and data
# objects to look up), which costs a fraction of a Python callable's call.  They act on the
# engine now stepping (``_ACTIVE``, matched by the address of its data) and on nothing else.
_RAW = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)


def _raw_passive(_m: int, d: int) -> None:
    a = _ACTIVE[0]
    if a is not None and d == a.data_address:
        _passive(a.model, a.data)


def _raw_control(_m: int, d: int) -> None:
    try:
        a = _ACTIVE[0]
        if a is not None and d == a.data_address and a.s1 >= 0:
            _hold(a, a.model, a.data)
    except Exception:  # noqa: BLE001 - never raise into MuJoCo; reported as FAULT_CALLBACK
        _FAILURES[0] += 1


_RAW_PASSIVE = _RAW(_raw_passive)
_RAW_CONTROL = _RAW(_raw_control)


class _Installed:
    """Context of :func:`callbacks` (a class: cheaper than a generator on every call)."""

    __slots__ = ("friction", "motors", "views", "saved")

    def __init__(self, friction: bool, motors: bool, views: _Views | None) -> None:
        self.friction, self.motors, self.views = friction, motors, views
        self.saved: tuple[Any, ...] = ()

    def __enter__(self) -> None:
        _LOCK.acquire()
        try:
            old_p = mujoco.get_mjcb_passive()
            old_c = mujoco.get_mjcb_control()
            other_p = old_p is not None and old_p is not _passive and old_p is not _RAW_PASSIVE
            other_c = old_c is not None and old_c is not _control and old_c is not _RAW_CONTROL
            # ours where needed, and also where another callback is installed: ours passes other
            # models on to it and keeps it off the model being stepped
            self.saved = (old_p, old_c, _PREVIOUS["passive"], _PREVIOUS["control"], _ACTIVE[0],
                          self.friction or other_p, self.motors or other_c)
            _ACTIVE[0] = self.views
            # an engine stepping (views given) with no other callback: the C function pointers
            raw = self.views is not None
            if self.saved[5]:
                _PREVIOUS["passive"] = old_p if other_p else None
                mujoco.set_mjcb_passive(_passive if other_p or not raw else _RAW_PASSIVE)
            if self.saved[6]:
                _PREVIOUS["control"] = old_c if other_c else None
                mujoco.set_mjcb_control(_control if other_c or not raw else _RAW_CONTROL)
        except BaseException:
            self.__exit__(None, None, None)
            raise

    def __exit__(self, *exc: object) -> None:
        try:
            if self.saved:
                old_p, old_c, prev_p, prev_c, active, set_p, set_c = self.saved
                if set_p:
                    mujoco.set_mjcb_passive(old_p)
                if set_c:
                    mujoco.set_mjcb_control(old_c)
                _PREVIOUS["passive"], _PREVIOUS["control"] = prev_p, prev_c
                _ACTIVE[0] = active
                self.saved = ()
        finally:
            _LOCK.release()


def callbacks(friction: bool, motors: bool, views: _Views | None = None) -> _Installed:
    """A context that installs the engine's callbacks and restores the previous ones on exit.

    ``friction`` installs ``mjcb_passive`` and ``motors`` ``mjcb_control``.  A callback that is
    not needed is not installed (no Python call per Runge-Kutta stage), unless another one is
    installed already: then ours is, and it passes other models on to that one (and keeps it off
    the models of this module).  The context holds a process-wide lock (MuJoCo's callbacks are
    global).  ``views`` (of the model and data about to be stepped) selects the fast path.
    """
    return _Installed(friction, motors, views)


# --------------------------------------------------------------------------------------------
# The engine
# --------------------------------------------------------------------------------------------


def fault_text(code: int) -> str:
    """One line saying what a fault code of :meth:`Engine.advance` means (``"no fault"`` for 0)."""
    code = int(code)
    if code == 0:
        return "no fault"
    parts = []
    for w in range(_N_WARNING):
        if code & (1 << w):
            name = mujoco.mjtWarning(w).name
            parts.append(f"MuJoCo warning {name} ({_WARNING_TEXT.get(name, 'see mjtWarning')})")
    for bit, text in _OTHER_TEXT.items():
        if code & bit:
            parts.append(text)
    known = (1 << _N_WARNING) - 1
    for bit in _OTHER_TEXT:
        known |= bit
    if code & ~known:
        parts.append(f"unknown fault bits {code & ~known:#x}")
    return "; ".join(parts)


class Engine:
    """MuJoCo stepping one vehicle at a fixed timestep ``h`` (numpy in, numpy out).

    Parameters
    ----------
    v
        The vehicle (one, not a batch).
    h
        MuJoCo's timestep (s).
    source
        Names the vehicle in error messages (:func:`build_model`).

    The engine steps its own copy of the model (the tilts are written into its ``body_quat``)
    and its own ``MjData``; :attr:`data` holds the last step's quantities.  Calls are serialized
    by a process-wide lock (MuJoCo's callbacks are global).
    """

    def __init__(self, v: Vehicle, h: float, source: str = "vehicle") -> None:
        self.vehicle = v
        self.h = _check_timestep(h, source)
        self.model: mujoco.MjModel = copy.copy(build_model(v, self.h, source))
        self.data = mujoco.MjData(self.model)
        m, d = self.model, self.data
        self._views = _Views(m, d)
        body = mujoco.mjtObj.mjOBJ_BODY
        quat = m.body_quat
        self._tilt_quat = (quat[mujoco.mj_name2id(m, body, "tilt1")],
                           quat[mujoco.mj_name2id(m, body, "tilt2")])  # views into the model
        q = int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "root")])
        j = int(m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "root")])
        if (q, j, m.nq, m.nv) not in ((0, 0, 9, 8), (0, 0, 7, 6)):  # _load_values writes them whole
            raise ValueError("Engine: the model is not one of mjcf_from_vehicle")
        self._s1, self._s2 = self._views.s1, self._views.s2
        self._pose = d.qpos[q:q + 7]
        self._twist = d.qvel[j:j + 6]
        self._qpos = d.qpos
        self._qvel = d.qvel
        self._qacc = d.qacc[j:j + 6]
        self._ctrl = d.ctrl
        self._warn = d.warning.number  # a view into mjData
        self._friction = self._views.friction  # no friction callback if the gammas are all 0
        self._motors = self._s1 >= 0

    @staticmethod
    def _inputs(x: Any, act: Any) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=np.float64)
        act = np.asarray(act, dtype=np.float64)
        if x.shape != (13,) or act.shape != (4,):
            raise ValueError(f"Engine: x must have shape (13,) and act (4,), got {x.shape} and {act.shape}")
        return x, act

    def _load(self, x: np.ndarray, act: np.ndarray) -> int:
        """Check the inputs and write them into the model and data; 0 or a fault code."""
        return self._load_values(x.tolist(), act.tolist())

    def _load_values(self, xs: list[float], act: list[float]) -> int:
        """:meth:`_load` on lists of floats (13 and 4).

        The engine is stateless without ``mj_resetData``: ``mj_step`` recomputes everything from
        ``qpos``, ``qvel``, ``ctrl`` and the model (no contacts or constraints, so no warm start;
        no activations, no plugins), and everything else it reads (``qfrc_applied`` of the
        airframe, ``xfrc_applied``) stays zero.  So the whole of ``qpos`` (the spin angles 0),
        ``qvel`` (the spin velocities the rotor speeds), ``ctrl``, the time and the warning
        counters are written here.
        """
        if not math.isfinite(sum(xs)) and not all(map(math.isfinite, xs)):
            return FAULT_NONFINITE_STATE
        w1, w2, t1, t2 = act
        if not math.isfinite(w1 + w2 + t1 + t2) and not all(map(math.isfinite, act)):
            return FAULT_NONFINITE_INPUT
        if not xs[3] ** 2 + xs[4] ** 2 + xs[5] ** 2 + xs[6] ** 2 > 1e-20:
            return FAULT_BAD_QUATERNION
        h1, h2 = 0.5 * t1, 0.5 * t2
        self._tilt_quat[0][:] = (math.cos(h1), 0.0, math.sin(h1), 0.0)  # eq. (2): the tilt, held
        self._tilt_quat[1][:] = (math.cos(h2), 0.0, math.sin(h2), 0.0)  # eq. (3); tilt_quat()
        if self._motors:
            self._qpos[:] = (*xs[:7], 0.0, 0.0)  # spin angles 0: nothing left from earlier calls
            self._qvel[:] = (*xs[7:], w1, w2)
        else:
            self._qpos[:] = xs[:7]
            self._qvel[:] = xs[7:]
        self._ctrl[:] = (w1 * w1, w2 * w2)  # ctrl = omega^2: thrust eq. (11), drag torque eq. (18)
        self.data.time = 0.0
        self._views.gain = None  # the motor torques' gains depend on the tilts (_control)
        # MuJoCo prints (and appends to MUJOCO_LOG.TXT) a warning the first time its counter
        # leaves 0: the counters start at 1, and a rise is the warning.
        self._warn[:] = 1
        return 0

    def _fault(self) -> int:
        code = 0
        for w, count in enumerate(self._warn.tolist()):
            if count > 1:
                code |= 1 << w
        return code

    def advance(self, x: np.ndarray, act: np.ndarray, n: int,
                ext: np.ndarray | None = None) -> tuple[np.ndarray, int]:
        """``n`` MuJoCo steps from the state ``x`` with the actuators ``act`` held.

        Parameters
        ----------
        x
            ``(13,)``: position (world), quaternion ``(w, x, y, z)`` body to world, velocity
            (world frame), body rates ``(p, q, r)`` (body frame).
        act
            ``(4,)``: ``(omega1, omega2, tilt1, tilt2)`` (rad/s, rad), a zero-order hold.
        n
            Number of steps (``n h`` seconds).

        Returns
        -------
        x_new, fault
            The state after the steps (the quaternion as MuJoCo's integrator normalises it) and
            0, or the fault code (:func:`fault_text`) of the first step that raised a MuJoCo
            warning (the steps stop there) or left the state non-finite.  A non-finite ``x`` or
            ``act``, or a zero quaternion, returns ``x`` unchanged with
            :data:`FAULT_NONFINITE_STATE`, :data:`FAULT_NONFINITE_INPUT` or
            :data:`FAULT_BAD_QUATERNION`.  Nothing raises on a diverging state.  ``n = 0``
            returns ``x`` as given.

        Before each ``mj_step`` the spin joints' velocities are set to the rotor speeds (rotor 1:
        ``+omega1`` about ``+z_T1``; rotor 2: ``omega2`` about its joint axis ``-z_T2``); the
        motor torques of ``mjcb_control`` hold them through the Runge-Kutta stages.
        """
        x, act = self._inputs(x, act)
        n = int(n)
        if n < 0:
            raise ValueError(f"Engine.advance: n must be >= 0, got {n}")
        if ext is not None:
            ext = np.asarray(ext, dtype=np.float64)
            if ext.shape != (6,):
                raise ValueError(f"Engine.advance: ext must have shape (6,), got {ext.shape}")
        out = np.empty(13)
        code = self.advance_into(x.tolist(), act.tolist(), n, out, None if ext is None else ext.tolist())
        return out, code

    def advance_into(self, xs: list[float], act: list[float], n: int, out: np.ndarray,
                     ext: list[float] | None = None) -> int:
        """:meth:`advance` without the checks of the arguments' types and shapes: ``xs`` (13),
        ``act`` (4) and ``ext`` (6 or ``None``) are lists of floats, ``n >= 0``, and the new
        state is written into ``out`` (13 float64).  Returns the fault code."""
        with _LOCK:
            code = self._load_values(xs, act)
            if ext is not None and not all(map(math.isfinite, ext)):
                code |= FAULT_NONFINITE_INPUT
            if code or n == 0:
                out[:] = xs
                return code
            m, d, warn, qvel = self.model, self.data, self._warn, self._qvel
            w1, w2 = act[0], act[1]
            s1, s2 = self._s1, self._s2
            failures = _FAILURES[0]
            views = self._views
            views.ext = ext if ext is not None and any(ext) else None
            try:
                with callbacks(self._friction or views.ext is not None, self._motors, views):
                    for i in range(n):
                        if i and s1 >= 0:
                            qvel[s1] = w1
                            qvel[s2] = w2
                        mujoco.mj_step(m, d)
                        if max(warn.tolist()) > 1:
                            break
            except Exception:  # noqa: BLE001 - mujoco.FatalError and the like: reported, not raised
                code |= FAULT_ENGINE
            finally:
                views.ext = None
            if _FAILURES[0] != failures:
                code |= FAULT_CALLBACK
            out[:7] = self._pose
            out[7:] = self._twist
            code |= self._fault()
        if not math.isfinite(sum(out.tolist())) and not np.isfinite(out).all():
            code |= FAULT_NONFINITE_STATE
        return code

    def accelerations(self, x: np.ndarray, act: np.ndarray) -> np.ndarray:
        """MuJoCo's accelerations at ``(x, act)`` (``mj_forward``): ``(6,)``, the world-frame
        acceleration of the centre of mass and the body-frame angular acceleration.

        The spin joints' velocities are the rotor speeds, as in :meth:`advance`.  :attr:`data`
        then holds the forward quantities (``qfrc_actuator``, ``qfrc_bias``, the motor torques
        in ``qfrc_applied``, ...).  A non-finite input gives NaNs.
        """
        x, act = self._inputs(x, act)
        with _LOCK:
            if self._load(x, act):
                return np.full(6, np.nan)
            if self._s1 >= 0:
                self._qvel[self._s1] = act[0]
                self._qvel[self._s2] = act[1]
            with callbacks(self._friction, self._motors, self._views):
                mujoco.mj_forward(self.model, self.data)
            return self._qacc.copy()


def vehicle_from_values(values: tuple[float, ...], name: str = "vehicle") -> Vehicle:
    """The vehicle of a row of :func:`vehicle_params` (the inverse map)."""
    return Vehicle(**dict(zip(PARAM_FIELDS, values, strict=True)), name=name)


@functools.lru_cache(maxsize=64)
def _engine(values: tuple[float, ...], h: float) -> Engine:
    return Engine(vehicle_from_values(values), h)


#: Engines by the bytes of their parameter row and the timestep, least recently used first: a
#: batch steps each of its runs' engines at every step, so the cache holds at least a batch
#: (:data:`ENGINES_KEPT` runs; a larger batch of distinct vehicles builds engines again).
_BY_BYTES: collections.OrderedDict[tuple[bytes, float], Engine] = collections.OrderedDict()
ENGINES_KEPT = 4096


def _engine_of_row(row: np.ndarray, h: float) -> Engine:
    """The engine of a parameter row (float64), looked up by its bytes (cheaper than a tuple of
    floats)."""
    key = (row.tobytes(), h)
    eng = _BY_BYTES.get(key)
    if eng is None:
        eng = Engine(vehicle_from_values(tuple(map(float, row))), h)
        if len(_BY_BYTES) >= ENGINES_KEPT:
            _BY_BYTES.popitem(last=False)
        _BY_BYTES[key] = eng
    else:
        _BY_BYTES.move_to_end(key)
    return eng


def advance_rows(params: np.ndarray, x: np.ndarray, act: np.ndarray, n: int, h: float,
                 active: np.ndarray, x_out: np.ndarray, fault_out: np.ndarray,
                 ext: np.ndarray | None = None) -> None:
    """:meth:`Engine.advance` of every row, in place: the loop of :func:`advance_batch` and of
    the MuJoCo plant's FFI handler (no checks: the caller gives contiguous rows).

    Parameters
    ----------
    params, x, act
        ``(k, P)``, ``(k, 13)`` and ``(k, 4)`` float64: vehicle values (:data:`PARAM_FIELDS`),
        states and held actuators, one row per run.
    n, h
        Steps and MuJoCo's timestep, for every run.
    active
        ``(k,)``: a run that is not active (it ended) is not stepped: its state is copied,
        fault 0.
    x_out, fault_out
        ``(k, 13)`` float64 and ``(k,)`` integers, written.
    ext
        ``(k, 6)`` or ``None``: the external load held over the steps, a world-frame force (N)
        and a body-frame torque (N m) on the airframe at the centre of mass (wind, ``[wind]``).
    """
    rows, acts, live = x.tolist(), act.tolist(), active.tolist()
    exts = [None] * len(rows) if ext is None else ext.tolist()
    for i, ok in enumerate(live):
        if ok:
            fault_out[i] = _engine_of_row(params[i], h).advance_into(rows[i], acts[i], n, x_out[i], exts[i])
        else:
            x_out[i] = rows[i]
            fault_out[i] = 0


def engine_for(v: Vehicle, h: float, source: str = "vehicle") -> Engine:
    """A cached :class:`Engine` for the vehicle's values (its name aside) and the timestep."""
    _check_vehicle(v, source)
    h = _check_timestep(h, source)
    _check_buildable(v, source)
    return _engine(_values(v), h)


def vehicle_params(v: Vehicle) -> np.ndarray:
    """The vehicle's numbers in the order of :data:`PARAM_FIELDS`: ``(..., P)`` (a stacked
    vehicle gives one row per run)."""
    return np.stack([np.asarray(getattr(v, f), dtype=np.float64) for f in PARAM_FIELDS], axis=-1)


def _scalar(value: Any, what: str) -> Any:
    a = np.asarray(value).reshape(-1)
    if a.size == 0 or not (a == a[0]).all():
        raise ValueError(f"advance_batch: '{what}' must be one value for the whole batch, got {value!r}")
    return a[0]


def advance_batch(params: np.ndarray, x: np.ndarray, act: np.ndarray, n: int,
                  h: float) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`Engine.advance` for a batch of runs (a loop; each run may fly another vehicle).

    Parameters
    ----------
    params
        ``(..., P)``: vehicle values in the order of :data:`PARAM_FIELDS` (:func:`vehicle_params`).
    x, act
        ``(..., 13)`` states and ``(..., 4)`` actuators; the leading dimensions of the three
        broadcast.
    n, h
        Number of steps and timestep, one value for the whole batch.

    Returns
    -------
    x_new, fault
        ``(..., 13)`` float64 and ``(...,)`` int32.  Engines come from a cache keyed by the
        vehicle values and ``h``.
    """
    params = np.asarray(params, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    act = np.asarray(act, dtype=np.float64)
    n = int(_scalar(n, "n"))
    h = float(_scalar(h, "h"))
    if x.shape[-1:] != (13,) or act.shape[-1:] != (4,) or params.shape[-1:] != (len(PARAM_FIELDS),):
        raise ValueError(f"advance_batch: params, x and act must end in {len(PARAM_FIELDS)}, 13 "
                         f"and 4; got {params.shape}, {x.shape} and {act.shape}")
    if n < 0:
        raise ValueError(f"advance_batch: n must be >= 0, got {n}")
    batch = np.broadcast_shapes(params.shape[:-1], x.shape[:-1], act.shape[:-1])
    n_p = params.shape[-1]
    P = np.ascontiguousarray(np.broadcast_to(params, (*batch, n_p)).reshape(-1, n_p))
    X = np.broadcast_to(x, (*batch, 13)).reshape(-1, 13)
    A = np.broadcast_to(act, (*batch, 4)).reshape(-1, 4)
    out = np.empty((X.shape[0], 13))
    fault = np.zeros(X.shape[0], dtype=np.int32)
    advance_rows(P, X, A, n, h, np.ones(X.shape[0], dtype=bool), out, fault)
    return out.reshape(*batch, 13), fault.reshape(batch)
