"""MuJoCo as a plant: the vehicle's generated MJCF (:mod:`birotor.plants.mjcf`) stepped by
MuJoCo's own C engine inside the simulator's loop.

:meth:`MujocoPlant.step` hands the state and the held actuators to MuJoCo through
``jax.pure_callback`` (``mj_step`` with MuJoCo's RK4 at ``dt / substeps``): traced code (the
replay of a failed step, a user's own ``jit``) takes that path.  The simulator's time loop does
not: a ``pure_callback`` inside ``lax.scan`` costs about 0.2 ms per call on a CPU, more than the
step itself, so the plant is stepped on the host (``host_step``): the simulator runs the same
two halves of each control step (:func:`birotor.sim._make_step`) as jitted calls around
:meth:`MujocoPlant.host_stepper`, which calls the same engine (:meth:`Engine.advance
<birotor.plants.mjcf.Engine.advance>`) with the same inputs, so both paths give the same bits.
The plant state is the rigid body ``[p, q, v, w]`` (13 values,
:func:`~birotor.plants.mjcf.advance_batch`), the continuous yaw and the fault code of the last
step (a MuJoCo warning, a non-finite state).

MuJoCo is not differentiable here (a C engine behind a callback): gradients need the paper's or
the rigid plant.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from birotor.attitude import euler_from_quat, gimbal_locked, unwrap_yaw
from birotor.conventions import Actuators, State
from birotor.plants import mjcf
from birotor.plants.base import HostPlant, register_plant
from birotor.plants.rigid import Body, body_from_paper_state, paper_state_from_body
from birotor.vehicle import Vehicle

#: Fault bit: the pitch reached +-pi/2 (outside MuJoCo's own codes, see mjcf.fault_text).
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
class MujocoPlant(HostPlant):
    """The vehicle in MuJoCo (free airframe, ideal tilts, propellers spinning on hinges with
    ``Jr``, thrust and drag torque as site actuators, friction at every RK4 stage); see
    ``docs/validation.md`` for the options and why."""

    vehicle: Vehicle
    differentiable: ClassVar[bool] = False

    def check(self, dt: float, substeps: int, source: str = "vehicle") -> None:
        """Refuse a vehicle MuJoCo cannot build (one line naming ``source`` and the values)."""
        cols = np.broadcast_arrays(*(np.atleast_1d(np.asarray(getattr(self.vehicle, f), dtype=float))
                                     for f in mjcf.PARAM_FIELDS))
        for key in sorted({tuple(map(float, row)) for row in zip(*(c.ravel() for c in cols), strict=True)}):
            mjcf.build_model(mjcf.vehicle_from_values(key, str(self.vehicle.name)), dt / substeps,
                             source)

    def init(self, x0: State) -> MujocoState:
        b, psi = body_from_paper_state(x0)
        x = jnp.concatenate([b.pos, b.quat, b.vel, b.omega], axis=-1)
        return MujocoState(x, psi, jnp.zeros(jnp.shape(psi), dtype=jnp.int32))

    def step(self, ps: MujocoState, act: Actuators, t: Array, dt: float, substeps: int) -> MujocoState:
        params = jnp.stack([jnp.asarray(getattr(self.vehicle, f), dtype=jnp.float64)
                            for f in mjcf.PARAM_FIELDS], axis=-1)
        a = _act_vector(act)
        # the inputs go and the state comes back as the bits of float64 in uint32 pairs: JAX's
        # float64 context is thread-local, and the thread that runs the callback would otherwise
        # see float32 (the inputs rounded) and cast the result to float32
        shapes = (jax.ShapeDtypeStruct((*ps.x.shape, 2), jnp.uint32),
                  jax.ShapeDtypeStruct(ps.psi.shape, jnp.int32))
        cb = functools.partial(_advance, n=int(substeps), h=float(dt) / int(substeps))
        to_bits = functools.partial(jax.lax.bitcast_convert_type, new_dtype=jnp.uint32)
        bits, code = jax.pure_callback(cb, shapes, to_bits(params), to_bits(ps.x), to_bits(a),
                                       vmap_method="expand_dims")
        return _next_state(ps, jax.lax.bitcast_convert_type(bits, jnp.float64), code)

    def host_inputs(self, ps: MujocoState, act: Actuators) -> Array:
        """``[x (13), omega1, omega2, tilt1, tilt2]`` of one run."""
        return jnp.concatenate([ps.x, _act_vector(act)], axis=-1)

    def host_outputs(self, ps: MujocoState, out: Array) -> MujocoState:
        """The state from ``[x_new (13), fault]`` of :meth:`host_stepper` (as :meth:`step`)."""
        return _next_state(ps, out[..., :13], out[..., 13].astype(jnp.int32))

    def host_stepper(self, dt: float, substeps: int) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """One control period of every run: ``(inputs (n, 17), alive (n,)) -> (n, 14)``, each
        run on the cached :class:`~birotor.plants.mjcf.Engine` of its vehicle (resolved once
        here, not at every step)."""
        params = mjcf.vehicle_params(self.vehicle).reshape(-1, len(mjcf.PARAM_FIELDS))
        n = int(substeps)
        return mjcf.Stepper(params, n, float(dt) / n)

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
        return mjcf.fault_text(code)

    def options(self) -> dict[str, Any]:
        return {"mujoco": mjcf.mujoco_version()}


def _act_vector(act: Actuators) -> Array:
    return jnp.stack([jnp.asarray(c, dtype=jnp.float64) for c in act], axis=-1)


def _next_state(ps: MujocoState, x_new: Array, code: Array) -> MujocoState:
    _, _, psi_raw = euler_from_quat(x_new[..., 3:7])
    return MujocoState(x_new, unwrap_yaw(psi_raw, ps.psi), code)


def _from_bits(bits: np.ndarray) -> np.ndarray:
    """float64 from the uint32 pairs of ``jax.lax.bitcast_convert_type`` (last axis)."""
    return np.ascontiguousarray(bits, dtype=np.uint32).view(np.float64)[..., 0]


def _advance(params: np.ndarray, x: np.ndarray, act: np.ndarray, n: int, h: float):
    x_new, code = mjcf.advance_batch(_from_bits(params), _from_bits(x), _from_bits(act), n, h)
    bits = np.ascontiguousarray(x_new, dtype=np.float64).view(np.uint32)
    return bits.reshape(*x_new.shape, 2), np.asarray(code, dtype=np.int32)


__all__ = ["GIMBAL_LOCK", "MujocoPlant", "MujocoState"]
