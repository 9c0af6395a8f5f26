"""MuJoCo as a plant: the vehicle's model (:mod:`birotor.plants.mjcf`) stepped by MuJoCo's own
C engine inside the simulator's loop.

:meth:`MujocoPlant.step` is one XLA FFI call (``jax.ffi.ffi_call``) to a compiled handler
(:mod:`birotor.plants.mujoco_engine`, ``_mujoco_ffi.cc``) that runs ``mj_step`` with MuJoCo's
RK4 at ``dt / substeps`` for every run of a batch, in C: the simulator's ``lax.scan``,
``vmap`` (one call steps the whole batch), a user's own ``jit`` and the replay of a failed step
all take that one path.  No Python runs in MuJoCo's step (friction is damping, the rotor speed
an armature).  The plant state is the rigid body ``[p, q, v, w]`` (13 values), the continuous
yaw and the fault code of the last step (a MuJoCo warning, a non-finite state).  In the loop
(:meth:`MujocoPlant.step_active`) a run that has ended is not stepped.

The handler is built by ``make setup`` (:mod:`birotor.plants.mujoco_build`, a C++ compiler);
without it the plant refuses in one line (:meth:`MujocoPlant.check`) and the other plants fly.
MuJoCo is not differentiable here (a C engine behind an FFI call): gradients need the paper's or
the rigid plant.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from birotor.attitude import euler_from_quat, gimbal_locked, unwrap_yaw
from birotor.conventions import Actuators, State
from birotor.plants import mjcf, mujoco_engine
from birotor.plants.base import AbstractPlant, External, register_plant
from birotor.plants.rigid import Body, body_from_paper_state, paper_state_from_body
from birotor.vehicle import Vehicle

#: Fault bit: the pitch reached +-pi/2 (outside MuJoCo's own codes, see mujoco_engine.fault_text).
GIMBAL_LOCK = 1 << 13


class MujocoState(NamedTuple):
    """``x = [p (3), q (4, w x y z), v (3, inertial), w (3, body)]``, continuous yaw, fault."""

    x: Array
    psi: Array
    fault: Array


def _body(x: Array) -> Body:
    return Body(x[..., 0:3], x[..., 7:10], x[..., 3:7], x[..., 10:13])


@register_plant("mujoco")
@dataclasses.dataclass(frozen=True)
class MujocoPlant(AbstractPlant):
    """The vehicle in MuJoCo (free airframe, ideal tilts, propellers spinning on hinges with
    ``Jr`` held by an armature, thrust and drag torque as site actuators, friction as the free
    joint's damping); see ``docs/validation.md`` for the options and why."""

    vehicle: Vehicle
    differentiable: ClassVar[bool] = False
    step_cost: ClassVar[float] = 4.0  # MuJoCo's RK4 step: 12-45 us, the paper's 3-10 us

    def check(self, dt: float, substeps: int, source: str = "vehicle") -> None:
        """Refuse, in one line naming ``source``: a vehicle MuJoCo cannot build (with the values),
        a JAX whose default device is not the CPU (the FFI handler is the CPU's), and a missing
        compiled handler (``make setup`` builds it)."""
        from birotor.config import ConfigError

        if jax.default_backend() != "cpu":
            raise ConfigError(f"{source}: the mujoco plant runs on the CPU, and JAX's default device "
                              f"is {jax.default_backend()}: set JAX_PLATFORMS=cpu")
        cols = np.broadcast_arrays(*(np.atleast_1d(np.asarray(getattr(self.vehicle, f), dtype=float))
                                     for f in mujoco_engine.PARAM_FIELDS))
        for key in sorted({tuple(map(float, row)) for row in zip(*(c.ravel() for c in cols), strict=True)}):
            mjcf.build_model(mujoco_engine.vehicle_from_values(key, str(self.vehicle.name)), dt / substeps,
                             source, visual=False)
        mujoco_engine.require_handler(source)

    def init(self, x0: State) -> MujocoState:
        b, psi = body_from_paper_state(x0)
        x = jnp.concatenate([b.pos, b.quat, b.vel, b.omega], axis=-1)
        return MujocoState(x, psi, jnp.zeros(jnp.shape(psi), dtype=jnp.int32))

    def step(self, ps: MujocoState, act: Actuators, t: Array, dt: float, substeps: int,
             ext: External | None = None) -> MujocoState:
        return self.step_active(ps, act, t, dt, substeps, jnp.ones(jnp.shape(ps.psi), dtype=bool), ext)

    def step_active(self, ps: MujocoState, act: Actuators, t: Array, dt: float, substeps: int,
                    active: Array, ext: External | None = None) -> MujocoState:
        """One control period in MuJoCo: ``substeps`` steps of ``mj_step`` at ``dt / substeps``
        for every run, in one call of the compiled handler; a run that is not ``active`` keeps
        its state.  An external load ``ext`` (wind) is MuJoCo's ``qfrc_applied`` of the free
        joint, held over the steps: the world-frame force on its linear dofs (at the centre of
        mass), the body-frame torque on its angular dofs, as the rigid plant holds them; with
        the air's velocity MuJoCo flies in the air's frame (:meth:`mujoco_engine.Engine.advance`),
        so friction and drag act on the air-relative velocity."""
        n = int(substeps)
        air = None if ext is None else (jnp.zeros_like(ext.force) if ext.air is None else ext.air)
        load = [] if ext is None else [*jnp.moveaxis(ext.force, -1, 0), *jnp.moveaxis(ext.torque, -1, 0),
                                       *jnp.moveaxis(air, -1, 0)]
        parts = [*(getattr(self.vehicle, f) for f in mujoco_engine.PARAM_FIELDS), *ps.x.T, *act, *load,
                 active]
        # one operand and one result, a row per run: [params (P), x (13), act (4), (ext (9),) active]
        batch = jnp.shape(ps.psi)
        inp = jnp.stack([jnp.broadcast_to(jnp.asarray(v, dtype=jnp.float64), batch) for v in parts], -1)
        mujoco_engine.require_handler("mujoco plant")
        out = jax.ffi.ffi_call(mujoco_engine.TARGET, jax.ShapeDtypeStruct((*batch, 14), jnp.float64),
                               vmap_method="broadcast_all")(
            inp, substeps=np.int64(n), h=np.float64(float(dt) / n), nparams=np.int64(_N_PARAMS),
            has_ext=ext is not None)
        x_new, code = out[..., :13], out[..., 13].astype(jnp.int32)
        return _next_state(ps, x_new, code)

    def observe(self, ps: MujocoState) -> State:
        return paper_state_from_body(_body(ps.x), ps.psi)

    def fault(self, ps: MujocoState) -> Array:
        _, theta, _ = euler_from_quat(ps.x[..., 3:7])
        return jnp.where(ps.fault != 0, ps.fault,
                         jnp.where(gimbal_locked(theta), GIMBAL_LOCK, 0)).astype(jnp.int32)

    def fault_reason(self, code: int) -> str:
        if code == GIMBAL_LOCK:
            return ("pitch reached +-pi/2 (gimbal lock): the paper's Euler angles and rates, which "
                    "the controller needs, are not defined there")
        return mujoco_engine.fault_text(code)

    def options(self) -> dict[str, Any]:
        return {"mujoco": mjcf.mujoco_version()}


def _next_state(ps: MujocoState, x_new: Array, code: Array) -> MujocoState:
    _, _, psi_raw = euler_from_quat(x_new[..., 3:7])
    return MujocoState(x_new, unwrap_yaw(psi_raw, ps.psi), code)


_N_PARAMS = len(mujoco_engine.PARAM_FIELDS)


__all__ = ["GIMBAL_LOCK", "MujocoPlant", "MujocoState"]
