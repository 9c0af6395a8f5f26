"""The MuJoCo model of a :class:`~birotor.vehicle.Vehicle`, built with MuJoCo's ``MjSpec``.

MuJoCo is the independent check of the paper's model (the paper made it with ADAMS): the
vehicle is written as a multibody system (an airframe, two tilt bodies, two spinning
propellers), and MuJoCo's own multibody dynamics produce what eq. (17) and (27)-(29) write
down by hand, in particular the gyroscopic torque of the spinning rotors (eq. 23-25).  Every
force of the paper is MuJoCo's own (actuators, per-dof damping, armature): MuJoCo steps the
model without calling Python.  The engine that steps it is :mod:`birotor.plants.mujoco_engine`.

Model (:func:`spec_from_vehicle`)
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
* Aerodynamic friction is the free joint's per-dof damping (:func:`set_friction`), a passive
  force MuJoCo evaluates at every Runge-Kutta stage: the linear dofs are the world-frame
  velocity, so the linear damping ``gamma_{x,y,z}`` is eq. (15), ``-gamma_x x'``; the angular
  dofs are the body rates, so the quadratic coefficient of MuJoCo's polynomial damping
  ``f(v) = -(a v + b v |v|)`` is eq. (26), ``-gamma_phi p |p|`` (errata E4's sign).  MJCF writes
  damping per joint, not per dof: the six coefficients travel in the model's
  ``<custom><numeric name="birotor_friction">`` and :func:`build_model` sets them per dof.

* Drag (not in the paper; the vehicle's ``rotor_drag`` and ``body_drag_*``, the rigid plant's
  :meth:`~birotor.plants.rigid.RigidPlant.drag`), when the vehicle has it.  Rotor drag is two
  more site actuators per hub, along the rotor plane's axes ``x_T``, ``y_T``, with MuJoCo's
  affine gain in the actuator velocity (the hub's velocity along the axis): ``force = -k b
  v_axis ctrl`` with ``ctrl = omega^2``, i.e. ``-k T_i v_axis``.  Body drag is MuJoCo's
  inertia-box fluid model (``option density`` = :data:`~birotor.vehicle.AIR_DENSITY`, no
  viscosity) on a ``dragbox`` body welded at the centre of mass, whose tiny mass ``m_d`` and
  inertia make its equivalent box the vehicle's :meth:`~birotor.vehicle.Vehicle.drag_box`; the
  airframe and the propellers carry a tiny ellipsoid fluid geom (``fluidshape`` with all
  coefficients 0, radius :data:`NO_FLUID_RADIUS`) that takes them out of the inertia-box model
  (their added mass, about ``rho r^3``, is far below rounding).  The engine flies in the air's
  frame (:mod:`birotor.plants.mujoco_engine`), so every drag sees the air-relative velocity.

Rotor spin (the gyroscopic torque)
----------------------------------
The rotor speeds are prescribed relative to the airframe, as the paper's motors hold them: the
engine sets the spin joints' velocities to ``omega_1`` and ``omega_2`` before every ``mj_step``,
and the spin joints carry an armature ``A`` (:data:`SPIN_ARMATURE`) that holds them through
the Runge-Kutta stages.  With ``M`` the joint-space inertia, ``S`` the spin dofs and ``B`` the
airframe's, the spin rows ``(M_SS + A) q''_S + M_SB q''_B = f_S`` give
``q''_S = O(J_r / A)``, and the airframe's rows become ``M_BB q''_B = f_B`` up to a relative
``(J_r / A) (J_r / I)``: Euler's equation with the total inertia ``I`` and the rotor momentum
``h = J_r (omega_1 a_1 - omega_2 a_2)`` (eq. 24, 25), whose gyroscopic term ``-w x h`` comes
out of MuJoCo's recursive Newton-Euler bias forces (the armature has no gyroscopic term of its
own).  With ``A = 1e10 kg m^2`` that residue, about ``4e-16``, is below float64 rounding (the
measured error is in ``docs/validation.md``).  Without a hold the propellers would spin freely
(their absolute axial rate conserved), and the airframe would feel the inertia
``I - J_r (a_1 a_1^T + a_2 a_2^T)``: a relative error of ``J_r / I`` (0.07 % for Table 1).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import mujoco
import numpy as np

from birotor.config import ConfigError, shorten
from birotor.vehicle import AIR_DENSITY, Vehicle

#: Mass of each propeller as a fraction of the vehicle's (MuJoCo needs a moving body to have
#: a mass of at least ``mjMINVAL`` = 1e-15); the airframe carries the rest.
PROP_MASS_FRACTION = 1e-6
#: Mass of the drag box (:func:`spec_from_vehicle`) as a fraction of the vehicle's.
DRAGBOX_MASS_FRACTION = 1e-6
#: Radius (m) of the fluid geoms that take the airframe and the propellers out of MuJoCo's
#: inertia-box fluid model.
NO_FLUID_RADIUS = 1e-6
#: Smallest non-zero rotor inertia MuJoCo accepts for a spinning body (``mjMINVAL``).
MIN_ROTOR_INERTIA = mujoco.mjMINVAL
#: Armature of the spin joints (kg m^2): it holds the rotor speeds through MuJoCo's Runge-Kutta
#: stages to a relative ``J_r / A`` (module docstring).
SPIN_ARMATURE = 1e10
#: Bytes of MuJoCo's arena and stack per ``MjData`` (the default, 13.6 MB, is sized for contacts
#: this model never has; an engine cache holds many data).
MEMORY = 1 << 18

_FRICTION = "birotor_friction"
_GAMMAS = ("gamma_x", "gamma_y", "gamma_z", "gamma_phi", "gamma_theta", "gamma_psi")
#: MuJoCo stages this model never needs (no contacts, constraints, limits, springs, sensors).
_DISABLED = ("mjDSBL_CONTACT", "mjDSBL_CONSTRAINT", "mjDSBL_EQUALITY", "mjDSBL_FRICTIONLOSS",
             "mjDSBL_LIMIT", "mjDSBL_SPRING", "mjDSBL_SENSOR", "mjDSBL_MIDPHASE", "mjDSBL_WARMSTART",
             "mjDSBL_FILTERPARENT", "mjDSBL_ISLAND", "mjDSBL_AUTORESET", "mjDSBL_CLAMPCTRL")


def mujoco_version() -> str:
    """The version of the MuJoCo library in use, e.g. ``"4.0.1"``."""
    return str(mujoco.mj_versionString())


def _label(name: str) -> str:
    """The vehicle's name as MuJoCo's model name: printable characters only, at most 200."""
    return "".join(c if c.isprintable() else "?" for c in str(name))[:200]


def _check_vehicle(v: Any, source: str) -> None:
    if not isinstance(v, Vehicle):
        raise ConfigError(f"{source}: a MuJoCo model needs a Vehicle, got {shorten(v)}")
    if not v.is_single:
        raise ConfigError(f"{source}: a MuJoCo model is built for one vehicle, not a stacked batch "
                          f"(name {shorten(v.name)})")


def check_timestep(timestep: Any, source: str) -> float:
    """``timestep`` as a float, or one line naming ``source`` if it is not finite and positive."""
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
    com : ``c_a = -m_p (r_1 + r_2) / m_a`` in B (m), the airframe's inertial position.
    inertia : ``I_a = I - 2 J_r I_3 - m_p (S(r_1) + S(r_2)) - m_a S(c_a)`` about ``c_a`` (kg m^2).
    prop_mass : ``m_p`` of each propeller (kg); 0 when ``J_r = 0`` (no spinning bodies then).
    dragbox_mass, dragbox_inertia : ``m_d`` and the diagonal inertia ``m_d (r_j^2 + r_k^2) / 3``
        of the drag box at the centre of mass (zeros without body drag).
    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray
    prop_mass: float
    dragbox_mass: float = 0.0
    dragbox_inertia: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def principal_moments(self) -> np.ndarray:
        """Eigenvalues of :attr:`inertia`, ascending."""
        return np.linalg.eigvalsh(self.inertia)


def airframe_of(v: Vehicle) -> Airframe:
    """The airframe's mass, centre of mass and inertia that make the totals exactly the vehicle's."""
    mp = PROP_MASS_FRACTION * float(v.m) if float(v.Jr) > 0 else 0.0
    box = [float(x) for x in v.drag_box()]
    md = DRAGBOX_MASS_FRACTION * float(v.m) if box[0] > 0 else 0.0
    Id = tuple(md * (box[(i + 1) % 3] ** 2 + box[(i + 2) % 3] ** 2) / 3.0 for i in range(3))
    r = hub_positions(v)
    ma = float(v.m) - 2.0 * mp - md
    ca = -mp * (r[0] + r[1]) / ma
    I = np.array(v.inertia, dtype=np.float64)  # eq. (8)
    Ia = (I - 2.0 * float(v.Jr) * np.eye(3) - mp * (_shift(r[0]) + _shift(r[1])) - ma * _shift(ca)
          - np.diag(Id))
    Ia = 0.5 * (Ia + Ia.T)
    return Airframe(ma, ca, Ia, mp, md, Id)


def check_buildable(v: Vehicle, source: str) -> Airframe:
    """Refuse, in one line, a vehicle whose airframe MuJoCo cannot represent; its airframe."""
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


def spec_from_vehicle(v: Vehicle, timestep: float, source: str = "vehicle",
                      visual: bool = True) -> mujoco.MjSpec:
    """The vehicle's MuJoCo model as an ``MjSpec`` (see the module docstring).

    Parameters
    ----------
    v
        One vehicle (not a stacked batch).
    timestep
        MuJoCo's integration step ``h`` (s); the integrator is RK4.
    source
        Names the vehicle in error messages.
    visual
        Add the geoms that draw the vehicle (massless, collision-free: they change nothing in
        the dynamics); the engine steps a model without them.

    The tilt bodies are untilted; :func:`set_tilts` turns them.  The friction coefficients are
    in the ``birotor_friction`` numeric; :func:`build_model` sets them per dof.
    """
    _check_vehicle(v, source)
    h = check_timestep(timestep, source)
    af = airframe_of(v)
    spin = af.prop_mass > 0
    r = hub_positions(v)
    scale = float(v.l)
    arm_r = 0.03 * scale
    disc_r, disc_h = 0.35 * scale, 0.01 * scale
    Ia = af.inertia

    spec = mujoco.MjSpec()
    spec.modelname = _label(v.name)
    spec.memory = MEMORY
    c = spec.compiler
    # radians; no inertia from geoms (they are visual only); no fusing of the (static) tilt
    # bodies into the airframe: their orientation is set at run time; the free joint stays in
    # frame B; the masses and inertias as given (MuJoCo 4 would otherwise silently fix them)
    c.degree = False
    c.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    c.fusestatic = False
    c.alignfree = False
    c.boundmass = 0.0
    c.boundinertia = 0.0
    c.balanceinertia = False
    c.settotalmass = -1.0
    o = spec.option
    # No medium (density, viscosity, wind): the only aerodynamic forces are eq. (11), (15),
    # (18), (26).  Dampers stay enabled: they are the friction.
    o.timestep = h
    o.integrator = mujoco.mjtIntegrator.mjINT_RK4
    o.gravity = [0.0, 0.0, -float(v.g)]
    o.wind = [0.0, 0.0, 0.0]  # the engine flies in the air's frame
    o.density = AIR_DENSITY if af.dragbox_mass > 0 else 0.0  # the drag box's fluid forces only
    o.viscosity = 0.0
    o.disableflags = functools.reduce(lambda a, b: a | b,
                                      (int(getattr(mujoco.mjtDisableBit, f)) for f in _DISABLED))
    o.enableflags = 0
    spec.add_numeric(name=_FRICTION, size=6, data=[float(getattr(v, g)) for g in _GAMMAS])

    frame = spec.worldbody.add_body(name="airframe", pos=[0.0, 0.0, 0.0], quat=[1.0, 0.0, 0.0, 0.0])
    frame.add_joint(name="root", type=mujoco.mjtJoint.mjJNT_FREE)
    frame.explicitinertial = True
    frame.mass = af.mass
    frame.ipos = list(af.com)
    frame.fullinertia = [Ia[0, 0], Ia[1, 1], Ia[2, 2], Ia[0, 1], Ia[0, 2], Ia[1, 2]]
    box, capsule, cylinder = (mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CAPSULE,
                              mujoco.mjtGeom.mjGEOM_CYLINDER)
    fluid = af.dragbox_mass > 0

    def no_fluid(body: Any, name: str) -> None:
        """A tiny ellipsoid fluid geom, all coefficients 0: the body leaves the inertia-box model."""
        body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[NO_FLUID_RADIUS, 0.0, 0.0],
                      contype=0, conaffinity=0, group=3, fluid_ellipsoid=1, fluid_coefs=[0.0] * 5)

    if fluid:
        no_fluid(frame, "no_fluid_airframe")
        dbox = frame.add_body(name="dragbox", pos=[0.0, 0.0, 0.0], quat=[1.0, 0.0, 0.0, 0.0])
        dbox.explicitinertial = True
        dbox.mass = af.dragbox_mass
        dbox.ipos = [0.0, 0.0, 0.0]
        dbox.iquat = [1.0, 0.0, 0.0, 0.0]
        dbox.inertia = list(af.dragbox_inertia)

    def draw(body: Any, name: str, kind: Any, rgba: list[float], **kw: Any) -> None:
        if visual:
            body.add_geom(name=name, type=kind, contype=0, conaffinity=0, group=1, rgba=rgba, **kw)

    draw(frame, "hull", box, [0.3, 0.3, 0.35, 1.0], size=[0.15 * scale, 0.1 * scale, 0.05 * scale])
    for i in (0, 1):
        draw(frame, f"arm{i + 1}", capsule, [0.5, 0.5, 0.55, 1.0], size=[arm_r, 0.0, 0.0],
             fromto=[0.0, 0.0, 0.0, *r[i]])
    for i in (0, 1):
        k = i + 1
        tilt = frame.add_body(name=f"tilt{k}", pos=list(r[i]), quat=[1.0, 0.0, 0.0, 0.0])
        tilt.add_site(name=f"hub{k}", pos=[0.0, 0.0, 0.0], size=[0.5 * arm_r, 0.0, 0.0], group=1)
        prop = tilt.add_body(name=f"prop{k}", pos=[0.0, 0.0, 0.0], quat=[1.0, 0.0, 0.0, 0.0])
        if spin:
            # rotor 1 spins about +z_T1, rotor 2 about -z_T2; the armature holds the speed
            prop.add_joint(name=f"spin{k}", type=mujoco.mjtJoint.mjJNT_HINGE, pos=[0.0, 0.0, 0.0],
                           axis=[0.0, 0.0, 1.0 if i == 0 else -1.0],
                           limited=mujoco.mjtLimited.mjLIMITED_FALSE, armature=SPIN_ARMATURE)
            prop.explicitinertial = True
            prop.mass = af.prop_mass
            prop.ipos = [0.0, 0.0, 0.0]
            prop.inertia = [float(v.Jr)] * 3
            if fluid:
                no_fluid(prop, f"no_fluid_prop{k}")
        color = [0.8, 0.2, 0.2, 0.6] if i == 0 else [0.2, 0.3, 0.8, 0.6]
        draw(prop, f"disc{k}", cylinder, color, size=[disc_r, disc_h, 0.0])
        draw(prop, f"blade{k}", box, [0.1, 0.1, 0.1, 1.0], size=[disc_r, 0.08 * disc_r, disc_h],
             pos=[0.0, 0.0, 2 * disc_h])
    for i in (0, 1):
        drag = -float(v.d) if i == 0 else float(v.d)  # eq. (20): -M_1 a_1, +M_2 a_2
        # ctrl = omega^2: f = b omega^2 eq. (11), M = d omega^2 eq. (18), along the hub's z
        spec.add_actuator(name=f"rotor{i + 1}", target=f"hub{i + 1}",
                          trntype=mujoco.mjtTrn.mjTRN_SITE, gear=[0.0, 0.0, float(v.b), 0.0, 0.0, drag],
                          dyntype=mujoco.mjtDyn.mjDYN_NONE, gaintype=mujoco.mjtGain.mjGAIN_FIXED,
                          gainprm=[1.0] + [0.0] * 9, biastype=mujoco.mjtBias.mjBIAS_NONE,
                          ctrllimited=mujoco.mjtLimited.mjLIMITED_FALSE,
                          forcelimited=mujoco.mjtLimited.mjLIMITED_FALSE)
    if float(v.rotor_drag) > 0:  # ctrl = omega^2 (the engine writes it): -k T v along x_T, y_T
        for i in (0, 1):
            for j, axis in enumerate(("x", "y")):
                spec.add_actuator(name=f"rotor{i + 1}_drag_{axis}", target=f"hub{i + 1}",
                                  trntype=mujoco.mjtTrn.mjTRN_SITE,
                                  gear=[1.0 if j == 0 else 0.0, 1.0 if j == 1 else 0.0, 0.0, 0.0, 0.0, 0.0],
                                  dyntype=mujoco.mjtDyn.mjDYN_NONE, gaintype=mujoco.mjtGain.mjGAIN_AFFINE,
                                  gainprm=[0.0, 0.0, -float(v.rotor_drag) * float(v.b)] + [0.0] * 7,
                                  biastype=mujoco.mjtBias.mjBIAS_NONE,
                                  ctrllimited=mujoco.mjtLimited.mjLIMITED_FALSE,
                                  forcelimited=mujoco.mjtLimited.mjLIMITED_FALSE)
    return spec


def mjcf_from_vehicle(v: Vehicle, timestep: float, source: str = "vehicle") -> str:
    """The MJCF (XML) text of :func:`spec_from_vehicle`, as MuJoCo writes it (``MjSpec.to_xml``).

    Loaded with ``mujoco.MjModel.from_xml_string`` it gives the model of :func:`build_model`
    but for the per-dof friction, which MJCF cannot write: apply :func:`set_friction`.
    """
    spec = spec_from_vehicle(v, timestep, source)
    spec.compile()
    return str(spec.to_xml())


def friction_coefficients(model: mujoco.MjModel) -> np.ndarray:
    """The six ``(gamma_x, gamma_y, gamma_z, gamma_phi, gamma_theta, gamma_psi)`` of a model of
    this module (its ``birotor_friction`` numeric)."""
    k = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, _FRICTION)
    if k < 0 or model.numeric_size[k] != 6:
        raise ValueError("not a model of birotor.plants.mjcf (no birotor_friction numeric)")
    adr = int(model.numeric_adr[k])
    return np.array(model.numeric_data[adr:adr + 6], dtype=np.float64)


def set_friction(model: mujoco.MjModel) -> None:
    """Set the free joint's per-dof damping to the model's friction coefficients.

    Linear damping on the linear dofs (world-frame velocity): ``-gamma_x x'``, eq. (15); the
    quadratic term of MuJoCo's polynomial damping on the angular dofs (body rates):
    ``-gamma_phi p |p|``, eq. (26).  Every other damping coefficient of the free joint is 0.
    """
    gam = friction_coefficients(model)
    j = int(model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "root")])
    model.dof_damping[j:j + 6] = (*gam[:3], 0.0, 0.0, 0.0)  # eq. (15)
    model.dof_dampingpoly[j:j + 6] = 0.0
    model.dof_dampingpoly[j + 3:j + 6, 0] = gam[3:]  # eq. (26): b v |v|


def _values(v: Vehicle) -> tuple[float, ...]:
    return tuple(float(getattr(v, f.name)) for f in dataclasses.fields(Vehicle) if f.name != "name")


@functools.lru_cache(maxsize=64)
def _compile(values: tuple[float, ...], name: str, h: float, visual: bool) -> mujoco.MjModel:
    fields = [f.name for f in dataclasses.fields(Vehicle) if f.name != "name"]
    v = Vehicle(**dict(zip(fields, values, strict=True)), name=name)
    model = spec_from_vehicle(v, h, visual=visual).compile()
    set_friction(model)
    return model


def build_model(v: Vehicle, timestep: float, source: str = "vehicle", visual: bool = True) -> mujoco.MjModel:
    """The compiled MuJoCo model of ``v`` (cached by the vehicle's values, name and the timestep),
    its friction set per dof (:func:`set_friction`).

    Raises
    ------
    ConfigError
        One line naming ``source`` and the values, when MuJoCo cannot represent the vehicle: the
        airframe inertia left after removing the rotors' ``J_r`` and the propellers is not
        positive definite or breaks the triangle inequality, ``0 < J_r < 1e-15``, or MuJoCo's
        compiler refuses the model for another reason.

    The model is shared between callers: do not change it (copy it first).  Its tilt bodies are
    untilted; see :func:`set_tilts`.  ``visual=False`` leaves the drawing geoms out.
    """
    _check_vehicle(v, source)
    h = check_timestep(timestep, source)
    check_buildable(v, source)
    try:
        return _compile(_values(v), str(v.name), h, bool(visual))
    except ValueError as exc:  # MuJoCo's compiler
        raise ConfigError(f"{source}: MuJoCo cannot build this vehicle: "
                          f"{shorten(' '.join(str(exc).split()), 300)}") from None


def set_tilts(model: mujoco.MjModel, tilt1: float, tilt2: float) -> None:
    """Turn the tilt bodies of a model of :func:`build_model` to the tilt angles (rad).

    The tilt is ideal: ``body_quat`` of ``tilt1`` and ``tilt2`` is set, and it holds until the
    next call (a zero-order hold, eq. 2, 3).
    """
    for name, tilt in (("tilt1", tilt1), ("tilt2", tilt2)):
        model.body_quat[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)] = tilt_quat(tilt)


__all__ = ["DRAGBOX_MASS_FRACTION", "MEMORY", "MIN_ROTOR_INERTIA", "NO_FLUID_RADIUS", "PROP_MASS_FRACTION",
           "SPIN_ARMATURE", "Airframe", "airframe_of",
           "build_model", "check_buildable", "check_timestep", "friction_coefficients", "hub_positions",
           "mjcf_from_vehicle", "mujoco_version", "set_friction", "set_tilts", "spec_from_vehicle",
           "tilt_quat"]
