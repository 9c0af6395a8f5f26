"""The engine that steps the MuJoCo model of :mod:`birotor.plants.mjcf`, and its cache.

Two ways into MuJoCo's C engine, both stepping the same compiled model (``visual=False``) with
the same sequence of writes and ``mj_step`` calls, so they give the same bits:

* :class:`Engine` (numpy in, numpy out, through MuJoCo's Python bindings): for
  :mod:`birotor.trim`, tests and one-off use;
* the compiled XLA FFI handler ``_mujoco_ffi`` (``_mujoco_ffi.cc``, built by
  :mod:`birotor.plants.mujoco_build`): what :class:`~birotor.plants.mujoco_plant.MujocoPlant`
  calls from inside the simulator's ``lax.scan``.  It steps every run of a batch in C (on
  :data:`THREADS` threads), keeps one copy of the model and data per vehicle, timestep and
  thread, and calls Python only to build the model of a vehicle it has not seen (through
  :func:`_build_for_handler`) and, at most every 50 ms, to read the cancel request
  (:func:`birotor.cancel.requested`): a request fails the running call with "cancelled by
  Ctrl-C", and the simulator raises ``KeyboardInterrupt``.

No Python runs inside ``mj_step``: friction is the free joint's damping and the rotor speeds
are held by the spin joints' armature (:mod:`birotor.plants.mjcf`).

State and faults
----------------
The rigid-body state is the 13-vector ``[p (3, world), quat (4, w x y z, body to world),
v (3, world-frame velocity), w (3, body-frame angular velocity)]``: exactly MuJoCo's free joint
(its linear velocity is in the world frame, its angular velocity in the body frame).  The
actuators ``(omega1, omega2, tilt1, tilt2)`` are held over the ``n`` steps of a call.  The spin
joints' positions are zeroed at the start of every call (the propellers are isotropic with
their centre of mass on the axis, so their angle does not enter the dynamics) and their
velocities set to the rotor speeds before every step, which makes the engine stateless: the
same inputs give bit-identical outputs.

Numerical trouble never raises: it returns a fault code (:func:`fault_text`), a bit mask of the
MuJoCo warnings that were raised (bit ``1 << w`` for ``w`` in ``mjtWarning``: 1 INERTIA,
2 CONTACTFULL, 4 CNSTRFULL, 8 BADQPOS, 16 BADQVEL, 32 BADQACC, 64 BADCTRL) and of
:data:`FAULT_NONFINITE_STATE` (256), :data:`FAULT_NONFINITE_INPUT` (512), :data:`FAULT_CALLBACK`
(1024: someone installed a MuJoCo physics callback, which would act on this model too),
:data:`FAULT_ENGINE` (2048) and :data:`FAULT_BAD_QUATERNION` (4096).  MuJoCo's automatic reset
is disabled, so a divergence is seen and not silently restarted from ``qpos0``.
"""

from __future__ import annotations

import collections
import contextlib
import copy
import ctypes
import dataclasses
import functools
import os
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from birotor.config import ConfigError
from birotor.plants import mjcf
from birotor.vehicle import Vehicle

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
    FAULT_NONFINITE_INPUT: "the actuator command (rotor speeds, tilts) or the external load is not finite",
    FAULT_CALLBACK: "a MuJoCo physics callback (mjcb_passive or mjcb_control) is installed in this "
                    "process: it would act on the plant's model, which was not stepped",
    FAULT_ENGINE: "MuJoCo stopped with an error",
    FAULT_BAD_QUATERNION: "the attitude quaternion has (near) zero norm",
}


def fault_text(code: int) -> str:
    """One line saying what a fault code of the engine means (``"no fault"`` for 0)."""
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


def vehicle_params(v: Vehicle) -> np.ndarray:
    """The vehicle's numbers in the order of :data:`PARAM_FIELDS`: ``(..., P)`` (a stacked
    vehicle gives one row per run)."""
    return np.stack([np.asarray(getattr(v, f), dtype=np.float64) for f in PARAM_FIELDS], axis=-1)


def vehicle_from_values(values: tuple[float, ...], name: str = "vehicle") -> Vehicle:
    """The vehicle of a row of :func:`vehicle_params` (the inverse map)."""
    return Vehicle(**dict(zip(PARAM_FIELDS, values, strict=True)), name=name)


# --------------------------------------------------------------------------------------------
# The engine through MuJoCo's Python bindings
# --------------------------------------------------------------------------------------------


class Engine:
    """MuJoCo stepping one vehicle at a fixed timestep ``h`` (numpy in, numpy out).

    Parameters
    ----------
    v
        The vehicle (one, not a batch).
    h
        MuJoCo's timestep (s).
    source
        Names the vehicle in error messages (:func:`~birotor.plants.mjcf.build_model`).

    The engine steps its own copy of the model (the tilts are written into its ``body_quat``)
    and its own ``MjData``; :attr:`data` holds the last call's quantities.  One engine is not
    for two threads at once (nothing global is touched: two engines step in parallel).
    """

    def __init__(self, v: Vehicle, h: float, source: str = "vehicle") -> None:
        self.vehicle = v
        self.h = mjcf.check_timestep(h, source)
        self.model: mujoco.MjModel = copy.copy(mjcf.build_model(v, self.h, source, visual=False))
        self.data = mujoco.MjData(self.model)
        m, d = self.model, self.data
        body = mujoco.mjtObj.mjOBJ_BODY
        self._tilt_quat = (m.body_quat[mujoco.mj_name2id(m, body, "tilt1")],
                           m.body_quat[mujoco.mj_name2id(m, body, "tilt2")])  # views into the model
        if (m.nq, m.nv) not in ((9, 8), (7, 6)):
            raise ValueError("Engine: the model is not one of birotor.plants.mjcf")
        self._spin = m.nv == 8
        self._warn = d.warning.number  # a view into mjData

    @staticmethod
    def _inputs(x: Any, act: Any) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=np.float64)
        act = np.asarray(act, dtype=np.float64)
        if x.shape != (13,) or act.shape != (4,):
            raise ValueError(f"Engine: x must have shape (13,) and act (4,), got {x.shape} and {act.shape}")
        return x, act

    def _load(self, x: np.ndarray, act: np.ndarray, ext: np.ndarray | None) -> int:
        """Check the inputs and write them into the model and data; 0 or a fault code.

        The engine is stateless without ``mj_resetData``: ``mj_step`` recomputes everything from
        ``qpos``, ``qvel``, ``ctrl``, ``qfrc_applied`` and the model (no contacts or constraints,
        so no warm start; no activations, no plugins).  So the whole of ``qpos`` (the spin angles
        0), ``qvel`` (the spin velocities the rotor speeds), ``ctrl``, ``qfrc_applied``, the time
        and the warning counters are written here (``_mujoco_ffi.cc`` writes the same).
        """
        if not np.isfinite(x).all():
            return FAULT_NONFINITE_STATE
        if not np.isfinite(act).all() or (ext is not None and not np.isfinite(ext).all()):
            return FAULT_NONFINITE_INPUT
        q = x[3:7]
        if not float(q @ q) > 1e-20:
            return FAULT_BAD_QUATERNION
        if mujoco.get_mjcb_passive() is not None or mujoco.get_mjcb_control() is not None:
            return FAULT_CALLBACK  # global: it would change this model's dynamics
        w1, w2, t1, t2 = (float(a) for a in act)
        self._tilt_quat[0][:] = mjcf.tilt_quat(t1)  # eq. (2): the tilt, held
        self._tilt_quat[1][:] = mjcf.tilt_quat(t2)  # eq. (3)
        d = self.data
        air = np.zeros(3) if ext is None else ext[6:9]
        v_air = x[7:10] - air  # the air's frame: every drag sees the air-relative velocity
        if self._spin:
            d.qpos[:] = (*x[:7], 0.0, 0.0)  # spin angles 0: nothing left from earlier calls
            d.qvel[:] = (*v_air, *x[10:], w1, w2)
        else:
            d.qpos[:] = x[:7]
            d.qvel[:] = (*v_air, *x[10:])
        # ctrl = omega^2: thrust eq. (11), drag torque eq. (18), and the rotor drag actuators
        d.ctrl[:] = (w1 * w1, w2 * w2, w1 * w1, w1 * w1, w2 * w2, w2 * w2)[:self.model.nu]
        d.qfrc_applied[:] = 0.0
        if ext is not None:  # world force on the linear dofs, body torque on the angular ones;
            # the damping's -gamma (v - air) already holds the wind's gamma * air of the force
            d.qfrc_applied[:3] = ext[:3] - self.model.dof_damping[:3] * air
            d.qfrc_applied[3:6] = ext[3:6]
        d.time = 0.0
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

    def advance(self, x: Any, act: Any, n: int, ext: Any = None) -> tuple[np.ndarray, int]:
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
        ext
            ``(9,)`` or ``None``: a world-frame force (N) and a body-frame torque (N m) on the
            airframe at the centre of mass, and the air's velocity (world, m/s), held over the
            steps (wind, :class:`~birotor.plants.base.External`).  MuJoCo flies in the air's
            frame (the linear velocity less the air's, the position then moved with the air), so
            the friction (damping), the rotor drag and the body drag act on the air-relative
            velocity; the force's ``gamma * air`` (eq. 15 on the air-relative velocity, as the
            other plants take it) is left to the damping.

        Returns
        -------
        x_new, fault
            The state after the steps (the quaternion as MuJoCo's integrator normalises it) and
            0, or the fault code (:func:`fault_text`) of the first step that raised a MuJoCo
            warning (the steps stop there) or left the state non-finite.  A non-finite ``x``,
            ``act`` or ``ext``, or a zero quaternion, returns ``x`` unchanged with
            :data:`FAULT_NONFINITE_STATE`, :data:`FAULT_NONFINITE_INPUT` or
            :data:`FAULT_BAD_QUATERNION`.  Nothing raises on a diverging state.  ``n = 0``
            returns ``x`` as given.

        Before each ``mj_step`` the spin joints' velocities are set to the rotor speeds (rotor 1:
        ``+omega1`` about ``+z_T1``; rotor 2: ``omega2`` about its joint axis ``-z_T2``).
        """
        x, act = self._inputs(x, act)
        n = int(n)
        if n < 0:
            raise ValueError(f"Engine.advance: n must be >= 0, got {n}")
        if ext is not None:
            ext = np.asarray(ext, dtype=np.float64)
            if ext.shape != (9,):
                raise ValueError(f"Engine.advance: ext must have shape (9,), got {ext.shape}")
        code = self._load(x, act, ext)
        if code or n == 0:
            return x.copy(), code
        m, d = self.model, self.data
        w1, w2 = float(act[0]), float(act[1])
        steps = 0
        try:
            for i in range(n):
                if i and self._spin:
                    d.qvel[6] = w1
                    d.qvel[7] = w2
                mujoco.mj_step(m, d)
                steps += 1
                if self._warn.max() > 1:
                    break
        except mujoco.FatalError:  # reported, not raised
            code |= FAULT_ENGINE
        out = np.concatenate([d.qpos[:7], d.qvel[:6]])
        if ext is not None:  # back from the air's frame
            air = ext[6:9]
            out[:3] = out[:3] + air * (steps * m.opt.timestep)
            out[7:10] = out[7:10] + air
        code |= self._fault()
        if not np.isfinite(out).all():
            code |= FAULT_NONFINITE_STATE
        return out, code

    def accelerations(self, x: Any, act: Any) -> np.ndarray:
        """MuJoCo's accelerations at ``(x, act)`` (``mj_forward``): ``(6,)``, the world-frame
        acceleration of the centre of mass and the body-frame angular acceleration.

        The spin joints' velocities are the rotor speeds, as in :meth:`advance`.  :attr:`data`
        then holds the forward quantities (``qfrc_actuator``, ``qfrc_bias``, ``qfrc_damper``,
        ...).  A non-finite input gives NaNs.
        """
        x, act = self._inputs(x, act)
        if self._load(x, act, None):
            return np.full(6, np.nan)
        mujoco.mj_forward(self.model, self.data)
        return self.data.qacc[:6].copy()


@functools.lru_cache(maxsize=64)
def _engine(values: tuple[float, ...], h: float) -> Engine:
    return Engine(vehicle_from_values(values), h)


def engine_for(v: Vehicle, h: float, source: str = "vehicle") -> Engine:
    """A cached :class:`Engine` for the vehicle's values (its name aside) and the timestep."""
    mjcf._check_vehicle(v, source)
    h = mjcf.check_timestep(h, source)
    mjcf.check_buildable(v, source)
    return _engine(tuple(float(getattr(v, f)) for f in PARAM_FIELDS), h)


#: Engines of :func:`advance_batch` by the bytes of their parameter row and the timestep.
_BY_BYTES: collections.OrderedDict[tuple[bytes, float], Engine] = collections.OrderedDict()
ENGINES_KEPT = 1024


def _engine_of_row(row: np.ndarray, h: float) -> Engine:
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


def _scalar(value: Any, what: str) -> Any:
    a = np.asarray(value).reshape(-1)
    if a.size == 0 or not (a == a[0]).all():
        raise ValueError(f"advance_batch: '{what}' must be one value for the whole batch, got {value!r}")
    return a[0]


def advance_batch(params: Any, x: Any, act: Any, n: int, h: float,
                  ext: Any = None) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`Engine.advance` for a batch of runs (a Python loop; each run may fly another
    vehicle): the reference the compiled handler is tested against.

    Parameters
    ----------
    params
        ``(..., P)``: vehicle values in the order of :data:`PARAM_FIELDS` (:func:`vehicle_params`).
    x, act, ext
        ``(..., 13)`` states, ``(..., 4)`` actuators and ``(..., 9)`` external loads and air
        velocities (or ``None``, :meth:`Engine.advance`); the leading dimensions broadcast.
    n, h
        Number of steps and timestep, one value for the whole batch.

    Returns
    -------
    x_new, fault
        ``(..., 13)`` float64 and ``(...,)`` int32.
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
    shapes = [params.shape[:-1], x.shape[:-1], act.shape[:-1]]
    if ext is not None:
        ext = np.asarray(ext, dtype=np.float64)
        shapes.append(ext.shape[:-1])
    batch = np.broadcast_shapes(*shapes)
    n_p = params.shape[-1]
    P = np.broadcast_to(params, (*batch, n_p)).reshape(-1, n_p)
    X = np.broadcast_to(x, (*batch, 13)).reshape(-1, 13)
    A = np.broadcast_to(act, (*batch, 4)).reshape(-1, 4)
    E = None if ext is None else np.broadcast_to(ext, (*batch, 9)).reshape(-1, 9)
    out = np.empty((X.shape[0], 13))
    fault = np.zeros(X.shape[0], dtype=np.int32)
    for i in range(X.shape[0]):
        out[i], fault[i] = _engine_of_row(np.ascontiguousarray(P[i]), h).advance(
            X[i], A[i], n, None if E is None else E[i])
    return out.reshape(*batch, 13), fault.reshape(batch)


# --------------------------------------------------------------------------------------------
# The compiled XLA FFI handler
# --------------------------------------------------------------------------------------------

#: The FFI target of :meth:`~birotor.plants.mujoco_plant.MujocoPlant.step`.
TARGET = "birotor_mujoco_advance"
#: Version of the handler's interface (operand layout, attributes, C functions); the library
#: reports the one it was built with, and a stale build is refused.
ABI = 2


def _threads() -> int:
    given = os.environ.get("BIROTOR_MUJOCO_THREADS", "").strip()
    if given.isdigit() and int(given) > 0:
        return int(given)
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


#: Threads the handler steps a batch on (``BIROTOR_MUJOCO_THREADS``; default: the CPUs this
#: process may use, when it is imported).
THREADS = _threads()

_BUILDER = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_double), ctypes.c_int, ctypes.c_double,
                            ctypes.POINTER(ctypes.c_void_p), ctypes.c_char_p, ctypes.c_int)
_POLL = ctypes.CFUNCTYPE(ctypes.c_int)
#: Models handed to the handler (it copies them; kept here so the address stays valid meanwhile).
_HANDED: dict[tuple[bytes, float], mujoco.MjModel] = {}
_lock = threading.Lock()


def _build_for_handler(row: Any, n: int, h: float, address: Any, error: Any, size: int) -> int:
    """Called by the handler (through ``ctypes``, with the GIL) for a vehicle it has no model
    of: write the address of the compiled model (``visual=False``) into ``address[0]`` and
    return 0, or write a one-line error into ``error`` and return 1."""
    try:
        values = tuple(float(row[i]) for i in range(n))
        key = (np.asarray(values).tobytes(), float(h))
        with _lock:
            model = _HANDED.get(key)
            if model is None:
                model = mjcf.build_model(vehicle_from_values(values), h, "mujoco plant", visual=False)
                if len(_HANDED) >= 64:
                    _HANDED.pop(next(iter(_HANDED)))
                _HANDED[key] = model
        address[0] = model._address
        return 0
    except BaseException as exc:  # noqa: BLE001 - handed to XLA as the call's error, one line
        text = " ".join(str(exc).split()).encode("utf-8", "replace")[:max(size - 1, 0)]
        ctypes.memmove(error, text + b"\0", len(text) + 1)
        return 1


def _poll_cancel() -> int:
    """Called by the handler at most every 50 ms: 1 if a cancel is requested (Ctrl-C,
    :func:`birotor.cancel.request`)."""
    try:
        cancel = sys.modules.get("birotor.cancel")  # not imported: nobody can have asked
        return int(cancel is not None and cancel.requested())
    except BaseException:  # noqa: BLE001 - never raise into C
        return 0


_BUILDER_FN = _BUILDER(_build_for_handler)
_POLL_FN = _POLL(_poll_cancel)


@dataclasses.dataclass(frozen=True)
class _Library:
    lib: ctypes.CDLL | None
    reason: str


def library_path() -> Path:
    """Where :mod:`birotor.plants.mujoco_build` writes the compiled handler."""
    import sysconfig

    return Path(__file__).with_name("_mujoco_ffi" + (sysconfig.get_config_var("SHLIB_SUFFIX") or ".so"))


@functools.cache
def _library() -> _Library:
    path = library_path()
    if not path.is_file():
        return _Library(None, f"its compiled step ({path.name}) is not built: run 'make setup' or "
                              f"'python -m birotor.plants.mujoco_build' (needs a C++ compiler: "
                              f"apt-get install g++)")
    try:
        lib = ctypes.CDLL(str(path))
        lib.birotor_mujoco_abi.restype = ctypes.c_int
        lib.birotor_mujoco_version.restype = ctypes.c_int
        abi, version = lib.birotor_mujoco_abi(), lib.birotor_mujoco_version()
    except (OSError, AttributeError) as exc:
        why = " ".join(str(exc).split())
        return _Library(None, f"its compiled step ({path.name}) does not load ({why}): rebuild it with "
                              "'python -m birotor.plants.mujoco_build'")
    if abi != ABI or version != mujoco.mj_version():
        return _Library(None, f"its compiled step ({path.name}) was built for another birotor or MuJoCo "
                              f"(interface {abi}, MuJoCo {version}; this one: {ABI}, {mujoco.mj_version()}): "
                              "rebuild it with 'python -m birotor.plants.mujoco_build'")
    lib.birotor_mujoco_set_builder(_BUILDER_FN)
    lib.birotor_mujoco_set_poll(_POLL_FN)
    lib.birotor_mujoco_set_threads(ctypes.c_int(THREADS))
    lib.birotor_mujoco_trace.argtypes = [ctypes.c_int]
    lib.birotor_mujoco_traced.restype = ctypes.c_int64
    lib.birotor_mujoco_traced.argtypes = [ctypes.POINTER(ctypes.c_int64), ctypes.c_int64]
    import jax

    jax.ffi.register_ffi_target(TARGET, jax.ffi.pycapsule(lib.BirotorMujocoAdvance), platform="cpu")
    return _Library(lib, "")


def handler_problem() -> str | None:
    """``None`` when the compiled handler is loaded and registered with XLA, else why not (one
    line, for the plant's refusal)."""
    lib = _library()
    return None if lib.lib is not None else lib.reason


def require_handler(source: str) -> None:
    """Raise :class:`~birotor.config.ConfigError` (one line naming ``source``) when the compiled
    handler is not available."""
    problem = handler_problem()
    if problem is not None:
        raise ConfigError(f"{source}: the mujoco plant cannot run: {problem}")


@contextlib.contextmanager
def traced_calls() -> Iterator[list[int]]:
    """Record, for each call of the compiled handler inside the context, how many runs it
    stepped (the active ones); the list is filled when the context exits."""
    require_handler("traced_calls")
    lib = _library().lib
    assert lib is not None
    calls: list[int] = []
    lib.birotor_mujoco_trace(1)
    try:
        yield calls
    finally:
        n = lib.birotor_mujoco_traced(None, 0)
        buf = (ctypes.c_int64 * max(n, 1))()
        n = lib.birotor_mujoco_traced(buf, n)
        lib.birotor_mujoco_trace(0)
        calls.extend(int(buf[i]) for i in range(n))


__all__ = [
    "ABI", "ENGINES_KEPT", "FAULT_BAD_QUATERNION", "FAULT_CALLBACK", "FAULT_ENGINE", "FAULT_NONFINITE_INPUT",
    "FAULT_NONFINITE_STATE", "PARAM_FIELDS", "TARGET", "THREADS", "Engine", "advance_batch", "engine_for",
    "fault_text", "handler_problem", "library_path", "require_handler", "traced_calls", "vehicle_from_values",
    "vehicle_params",
]
