"""Scalar and NumPy-batched re-implementations of the Monte-Carlo closed loop, for the benchmarks.

``benchmarks/bench_montecarlo.py`` times the JAX batch (:func:`birotor.montecarlo.runner.run_chunk`)
against two baselines built here from one source:

* ``build_mc(..., jit=numba.njit)`` + :func:`numba_batch`: each trajectory a fully scalar loop
  (as ``_scalar_model``), compiled by numba, the trajectories spread over the cores by a
  ``prange`` (``@njit(parallel=True)``);
* ``build_mc(..., jit=None, vector=True)`` + :func:`numpy_batch`: a plain NumPy loop, one Python
  iteration per control step, every quantity an array of shape ``(N,)`` (vectorised over the
  trajectories).

Both fly what ``birotor.sim`` flies for a study (``birotor montecarlo``): CBFL
(``loop="exact"``, ``cmd_derivatives="neglect"``) on a harmonic reference, the controller with the
*nominal* vehicle, the paper plant with a per-run mass (the only drawn parameter supported; the
actuator numbers are the model's in every run), and optionally

* **actuators** (:class:`birotor.actuators.ActuatorModel`; :class:`~birotor.actuators.ActuatedPlant`):
  first-order motor in closed form; servo ``ideal``, ``first`` (no rate limit) or ``second`` (two
  RK4 half-steps, the velocity a limited integrator, the rate limit, Simpson's mean); the plant's
  RK4 sees the actuators' mean over each substep; the tilts stop at ``tilt_max``; the actuators
  start at the first command;
* **wind** (:class:`birotor.wind.WindModel`, mean + Dryden turbulence; no gust, no external
  load): the filters of :func:`birotor.wind.dryden` (exact discretisation; block structure
  1 + 2 + 2 used, checked), drawn from their stationary law at ``t = 0``, advanced once per control
  period with 5 fresh normals; the world-frame force ``gamma * w`` (``birotor.wind.WindModel.load``)
  divided by the run's mass is added to the translational accelerations (``PaperPlant.step``);
* **sensors** (:class:`birotor.sensors.SensorModel`): ``y_k = x_{k-d} + bias + sigma * n_k``
  (one fresh normal per step for each state with noise, as birotor draws them) with a ring
  buffer of ``d`` states; the controller sees ``y``, everything else the true state; the
  controller's initial solve (``CascadeController.init``) uses the true initial state.

Per step, in birotor's order: measure, controller (outer loop, Newton on the algebraic loop,
backstepping), allocation (nominal), clipping (plant limits), the commanded wrench (whose ``u1``,
``u2`` the Table 4 integrals use, as ``birotor.sim.decide_step``), the external force from the
turbulence state of step ``k``, the plant (actuators per substep, RK4), the status checks, the
integrals (only for a step whose result is kept, as ``birotor.sim``), the turbulence filters one
period on.

**Random numbers.** Bit-identity with JAX's streams is not the aim (the same workload is): the
numba batch seeds numba's generator per trajectory (``np.random.seed(seed_i)`` inside the
``prange`` body, so a trajectory's numbers do not depend on the thread that flies it), NumPy's
batch draws from ``np.random.default_rng(seed)``.  Both accept instead an array ``Z`` of given
normals per run (:func:`noise_layout`; :func:`jax_normals` makes birotor's own), with which they
fly the very run birotor flies: that is how the tests and the benchmark check the "on" case.

``tests/test_scalar_mc.py`` checks the building blocks against birotor's functions pointwise and
short flights against ``birotor.simulate_batch``.
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np

from birotor.actuators import IDEAL as IDEAL_ACTUATORS
from birotor.actuators import ActuatorModel
from birotor.sensors import IDEAL as IDEAL_SENSORS
from birotor.sensors import SensorModel
from birotor.wind import STILL, WindModel, dryden

try:
    from _scalar_model import _harmonic_axes, build_model
except ImportError:  # imported as benchmarks._scalar_mc
    from benchmarks._scalar_model import _harmonic_axes, build_model

#: Normals per step: one per noisy state (birotor.sensors.measure), then 5 turbulence normals
#: (if turbulent).
N_WIND = 5


def noise_layout(sensors: SensorModel, wind: WindModel, n_steps: int) -> tuple[int, int, int, int]:
    """``(n_init, n_sense, n_wind, length)`` of a run's row of given normals: ``n_init`` normals
    for the turbulence's initial draw, then per step ``k`` the ``n_sense`` sensor normals and the
    ``n_wind`` turbulence normals, at ``n_init + k (n_sense + n_wind)``."""
    n_init = N_WIND if wind.turbulent else 0
    n_s = sum(1 for sd in sensors.noise if sd)
    n_w = N_WIND if wind.turbulent else 0
    return n_init, n_s, n_w, n_init + n_steps * (n_s + n_w)


def jax_normals(keys: np.ndarray, sensors: SensorModel, wind: WindModel, n_steps: int) -> np.ndarray:
    """birotor's own normals for runs of raw keys ``keys`` (``(N, 2)`` uint32,
    :func:`birotor.sensors.key_data`), in the layout of :func:`noise_layout`: the turbulence's
    initial draw (``jax.random.normal`` of the wind stream's initial key,
    :func:`birotor.noise.stream_keys`), then per step the normals of the sensor and turbulence
    streams (:func:`birotor.noise.normals`)."""
    import jax
    import jax.numpy as jnp

    from birotor import noise

    n_init, n_s, n_w, length = noise_layout(sensors, wind, n_steps)
    ks = jnp.arange(n_steps)

    def one(raw):
        key = jax.random.wrap_key_data(raw)
        (sensor_words, _), (wind_words, wind_key) = (noise.stream_keys(key, "sensors"),
                                                     noise.stream_keys(key, "wind"))
        parts = []
        if n_init:
            parts.append(jax.random.normal(wind_key, (N_WIND,), jnp.float64))
        per = []
        if n_s:
            per.append(jnp.stack(noise.normals(sensor_words, ks, n_s), -1))
        if n_w:
            per.append(jnp.stack(noise.normals(wind_words, ks, N_WIND), -1))
        if per:
            parts.append(jnp.concatenate(per, axis=1).reshape(-1))
        return jnp.concatenate(parts) if parts else jnp.zeros(0)

    with jax.enable_x64(True):
        Z = np.asarray(jax.jit(jax.vmap(one))(jnp.asarray(keys)), dtype=np.float64)
    assert Z.shape == (len(keys), length)
    return np.ascontiguousarray(Z)


def _blocks(M: np.ndarray) -> tuple[float, ...]:
    """The 9 entries of a 5x5 matrix with the Dryden filters' block structure (1 + 2 + 2)."""
    mask = np.zeros((5, 5), dtype=bool)
    mask[0, 0] = True
    mask[1:3, 1:3] = True
    mask[3:5, 3:5] = True
    if np.any(M[~mask] != 0.0):
        raise ValueError("Dryden matrix is not block diagonal (1 + 2 + 2)")
    return (float(M[0, 0]), float(M[1, 1]), float(M[1, 2]), float(M[2, 1]), float(M[2, 2]),
            float(M[3, 3]), float(M[3, 4]), float(M[4, 3]), float(M[4, 4]))


def build_mc(vehicle: Any, gains: Any, reference: Any, cfg: Any,
             actuators: ActuatorModel = IDEAL_ACTUATORS, wind: WindModel = STILL,
             sensors: SensorModel = IDEAL_SENSORS, jit: Any = None, vector: bool = False
             ) -> SimpleNamespace:
    """The building blocks and the single-run ``flight`` of the Monte-Carlo closed loop.

    ``vehicle`` is the nominal vehicle (the controller's; the plant's too, but for its mass,
    an argument of each run).  ``jit`` is ``None`` (plain Python) or ``numba.njit``;
    ``vector=True`` builds the blocks for arrays (``np.where`` for branches; for
    :func:`numpy_batch`; ``flight`` is then not usable).

    ``flight(m, x0, seed, Z) -> (integrals(5), final_state(12), status, end_k)`` flies one run of
    plant mass ``m`` from ``x0`` (12 floats); ``Z`` is a 1-D array of given normals
    (:func:`noise_layout`) or empty (then ``np.random.seed(seed)`` and fresh draws).
    """
    if not isinstance(actuators, ActuatorModel) or not isinstance(wind, WindModel) or not isinstance(
            sensors, SensorModel):
        raise TypeError("actuators, wind, sensors: an ActuatorModel, a WindModel, a SensorModel")
    if any(wind.gust) or any(wind.force) or any(wind.torque) or getattr(wind, "load_profile", ()):
        raise ValueError("scalar MC model: wind gust and external loads are not implemented")
    if getattr(cfg, "allocation", "clip") != "clip":
        raise ValueError("scalar MC model: only sim.allocation = \"clip\" is implemented")
    if not math.isinf(actuators.tilt_rate_max) and actuators.servo != "second":
        raise ValueError("scalar MC model: a tilt rate limit is implemented for the second-order servo only")
    base = build_model(vehicle, gains, reference, cfg, jit)
    deco = jit if jit is not None else (lambda f: f)
    allocate, wrench, drift, newton, axis = base.allocate, base.wrench, base.drift, base.newton, base.axis

    # ---- constants (closure: folded by numba) ---------------------------------------------
    m_nom, g = float(vehicle.m), float(vehicle.g)
    Ix, Iy, Iz, Ixz = float(vehicle.Ix), float(vehicle.Iy), float(vehicle.Iz), float(vehicle.Ixz)
    Jr = float(vehicle.Jr)
    gx, gy, gz = float(vehicle.gamma_x), float(vehicle.gamma_y), float(vehicle.gamma_z)
    gphi, gth, gpsi = (float(vehicle.gamma_phi), float(vehicle.gamma_theta),
                       float(vehicle.gamma_psi))
    om_lo, om_hi = float(vehicle.omega_min), float(vehicle.omega_max)
    tl_hi = float(vehicle.tilt_max)
    tl_lo = -tl_hi
    det = float(vehicle.det_xz)
    kpx, kpy, kpz = (float(k) for k in gains.kp)
    kdx, kdy, kdz = (float(k) for k in gains.kd)
    kix, kiy, kiz = (float(k) for k in gains.ki)
    n_newton = int(gains.loop_iterations)
    (cx, Ax, wx, phx), (cy, Ay, wy, phy), (cz, Az, wz, phz) = _harmonic_axes(reference)
    dt = float(cfg.dt)
    n_sub = int(cfg.substeps)
    h = dt / n_sub
    half_h = 0.5 * h
    h6 = h / 6.0
    n_steps = int(cfg.n_steps)
    max_pos, max_spd = float(cfg.max_position), float(cfg.max_speed)
    max_tilt, max_rate = float(cfg.max_tilt), float(cfg.max_rate)
    u1_h, u2_h = base.hover
    # actuators
    actuated = not actuators.ideal
    motor_tau = float(actuators.motor_tau)
    motor_ideal = motor_tau == 0.0
    m_e = math.exp(-h / motor_tau) if not motor_ideal else 0.0
    m_frac = motor_tau / h * (1.0 - m_e) if not motor_ideal else 0.0
    servo = actuators.servo
    servo_first = servo == "first"
    servo_second = servo == "second"
    s_tau = float(actuators.servo_tau)
    s_e = math.exp(-h / s_tau) if servo_first else 0.0
    s_frac = s_tau / h * (1.0 - s_e) if servo_first else 0.0
    rmax = float(actuators.tilt_rate_max)
    limited = math.isfinite(rmax)
    wn2 = float(actuators.servo_wn) ** 2
    zw2 = 2.0 * float(actuators.servo_zeta) * float(actuators.servo_wn)
    hs = 0.5 * h  # the servo's RK4 half-steps
    hs_half = 0.5 * hs
    hs6 = hs / 6
    # wind
    has_ext = not wind.still
    turbulent = wind.turbulent
    wm0, wm1, wm2 = (float(c) for c in wind.mean)
    R = wind.axes()
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = (float(c) for c in R.reshape(-1))
    if turbulent:
        dry = dryden(wind, dt)
        A00, A11, A12, A21, A22, A33, A34, A43, A44 = _blocks(dry.A)
        B00, B11, B12, B21, B22, B33, B34, B43, B44 = _blocks(dry.B)
        P00, P11, P12, P21, P22, P33, P34, P43, P44 = _blocks(dry.P0)
        C = dry.C
        if np.any(C[0, 1:] != 0) or np.any(C[1, [0, 3, 4]] != 0) or np.any(C[2, :3] != 0):
            raise ValueError("Dryden output matrix is not block structured")
        c00, c11, c12, c23, c24 = (float(C[0, 0]), float(C[1, 1]), float(C[1, 2]), float(C[2, 3]),
                                   float(C[2, 4]))
    else:
        A00 = A11 = A12 = A21 = A22 = A33 = A34 = A43 = A44 = 0.0
        B00 = B11 = B12 = B21 = B22 = B33 = B34 = B43 = B44 = 0.0
        P00 = P11 = P12 = P21 = P22 = P33 = P34 = P43 = P44 = 0.0
        c00 = c11 = c12 = c23 = c24 = 0.0
    # sensors
    sensed = not sensors.ideal
    noisy = any(sensors.noise)
    n_delay = int(sensors.delay_steps)
    (sg0, sg1, sg2, sg3, sg4, sg5, sg6, sg7, sg8, sg9, sg10, sg11) = (float(s) for s in sensors.noise)
    # the offset of each state's normal among the step's sensor normals (-1: not noisy)
    _offs = np.cumsum([1 if sd else 0 for sd in sensors.noise]) - 1
    (no0, no1, no2, no3, no4, no5, no6, no7, no8, no9, no10, no11) = (int(o) if sd else -1
                                                          for o, sd in zip(_offs, sensors.noise, strict=True))
    (bi0, bi1, bi2, bi3, bi4, bi5, bi6, bi7, bi8, bi9, bi10, bi11) = (float(s) for s in sensors.bias)
    n_init, n_s, n_w, n_z = noise_layout(sensors, wind, n_steps)
    n_per = n_s + n_w

    # ---- helpers that differ between scalars and arrays ----------------------------------------
    if vector:
        def sel(c, a, b):
            return np.where(c, a, b)

        def clip(x, lo, hi):
            return np.minimum(np.maximum(x, lo), hi)  # jnp.clip
    else:
        @deco
        def sel(c, a, b):
            return a if c else b

        @deco
        def clip(x, lo, hi):
            y = lo if x < lo else x
            return hi if y > hi else y

    # ---- building blocks -----------------------------------------------------------------------
    @deco
    def first_order(x, c, e, frac):
        """``_first_order``: end and mean over ``h`` of ``x' = (c - x) / tau`` (``e = exp(-h/tau)``)."""
        return c + (x - c) * e, c + (x - c) * frac

    @deco
    def servo_rhs(tilt, v, c):
        """``_servo_rhs``: the second-order servo, the velocity a limited integrator."""
        v = clip(v, -rmax, rmax)
        dv = wn2 * (c - tilt) - zw2 * v
        if limited:
            dv = sel(((v >= rmax) & (dv > 0)) | ((v <= -rmax) & (dv < 0)), 0.0, dv)
        return v, dv

    @deco
    def rk4_servo(tilt, v, c):
        """``_rk4_servo`` over one half-step ``hs``."""
        k1t, k1v = servo_rhs(tilt, v, c)
        k2t, k2v = servo_rhs(tilt + hs_half * k1t, v + hs_half * k1v, c)
        k3t, k3v = servo_rhs(tilt + hs_half * k2t, v + hs_half * k2v, c)
        k4t, k4v = servo_rhs(tilt + hs * k3t, v + hs * k3v, c)
        return (tilt + hs6 * (k1t + 2 * k2t + 2 * k3t + k4t),
                clip(v + hs6 * (k1v + 2 * k2v + 2 * k3v + k4v), -rmax, rmax))

    @deco
    def servo_step(tilt, v, c):
        """One substep of a tilt servo: ``(tilt, rate, mean tilt)`` (``advance``, one servo)."""
        if servo_second:
            t_half, v_half = rk4_servo(tilt, v, c)
            t_end, v_end = rk4_servo(t_half, v_half, c)
            mean = (tilt + 4.0 * t_half + t_end) / 6.0  # Simpson
            stopped = (abs(t_end) >= tl_hi) & (t_end * v_end > 0)
            t_end = clip(t_end, tl_lo, tl_hi)
            mean = clip(mean, tl_lo, tl_hi)
            v_end = sel(stopped, 0.0, v_end)
            return t_end, v_end, mean
        if servo_first:
            t_end, mean = first_order(tilt, c, s_e, s_frac)
            return t_end, v, mean
        return c, v, c

    @deco
    def actuate(o1, o2, t1, t2, v1, v2, c1, c2, c3, c4):
        """``birotor.actuators.advance`` over one substep: the new actuator state
        ``(omega1, omega2, tilt1, tilt2, rate1, rate2)`` and the means over the substep."""
        if motor_ideal:
            n1, mo1, n2, mo2 = c1, c1, c2, c2
        else:
            n1, mo1 = first_order(o1, c1, m_e, m_frac)
            n2, mo2 = first_order(o2, c2, m_e, m_frac)
        nt1, nv1, mt1 = servo_step(t1, v1, c3)
        nt2, nv2, mt2 = servo_step(t2, v2, c4)
        return n1, n2, nt1, nt2, nv1, nv2, mo1, mo2, mt1, mt2

    @deco
    def dryden_step(a0, a1, a2, a3, a4, n0, n1, n2, n3, n4):
        """``wind_advance``: ``A x + B n`` (block structure)."""
        return (A00 * a0 + B00 * n0,
                (A11 * a1 + A12 * a2) + (B11 * n1 + B12 * n2),
                (A21 * a1 + A22 * a2) + (B21 * n1 + B22 * n2),
                (A33 * a3 + A34 * a4) + (B33 * n3 + B34 * n4),
                (A43 * a3 + A44 * a4) + (B43 * n3 + B44 * n4))

    @deco
    def dryden_init(n0, n1, n2, n3, n4):
        """``wind_init``: ``P0 n``."""
        return (P00 * n0, P11 * n1 + P12 * n2, P21 * n1 + P22 * n2, P33 * n3 + P34 * n4,
                P43 * n3 + P44 * n4)

    @deco
    def air_force(a0, a1, a2, a3, a4):
        """``external`` (mean wind + turbulence, world frame): the force ``gamma * w``."""
        tu = c00 * a0
        tv = c11 * a1 + c12 * a2
        tw = c23 * a3 + c24 * a4
        w0 = wm0 + (r00 * tu + r01 * tv + r02 * tw)
        w1 = wm1 + (r10 * tu + r11 * tv + r12 * tw)
        w2 = wm2 + (r20 * tu + r21 * tv + r22 * tw)
        return gx * w0, gy * w1, gz * w2

    @deco
    def deriv(mp, fx, fy, fz, x_dot, y_dot, z_dot, phi, phi_dot, theta, theta_dot, psi, psi_dot,
              wu1, wu2, Mx, My, Mz, sx, sz):
        """Accelerations of eq. (29) for a held wrench, plant mass ``mp`` and the external force
        per unit mass ``(fx, fy, fz)`` (``PaperPlant.step``; ignored in still air)."""
        cf = np.cos(phi)
        sf = np.sin(phi)
        ct = np.cos(theta)
        st = np.sin(theta)
        cp = np.cos(psi)
        sp = np.sin(psi)
        R00 = cp * ct
        R02 = cf * st * cp + sf * sp
        R10 = sp * ct
        R12 = sp * st * cf - cp * sf
        R20 = -st
        R22 = ct * cf
        ax = (R02 * wu2 + R00 * wu1 - gx * x_dot) / mp
        ay = (R12 * wu2 + R10 * wu1 - gy * y_dot) / mp
        az = (R22 * wu2 + R20 * wu1 - gz * z_dot) / mp - g
        if has_ext:
            ax = ax + fx
            ay = ay + fy
            az = az + fz
        p = phi_dot
        q = theta_dot
        r = psi_dot
        Lx = Ix * p + Ixz * r
        Ly = Iy * q
        Lz = Ixz * p + Iz * r
        hx = Jr * sx
        hz = Jr * sz
        tx = Mx - (q * (Lz + hz) - r * Ly) - gphi * p * abs(p)
        ty = My - (r * (Lx + hx) - p * (Lz + hz)) - gth * q * abs(q)
        tz = Mz - (p * Ly - q * (Lx + hx)) - gpsi * r * abs(r)
        return ax, ay, az, (Iz * tx - Ixz * tz) / det, ty / Iy, (Ix * tz - Ixz * tx) / det

    @deco
    def rk4(mp, fx, fy, fz, x, xd, y, yd, z, zd, ph, phd, th, thd, ps, psd,
            wu1, wu2, Mx, My, Mz, sx, sz):
        """One RK4 step of size ``h`` of eq. (29), wrench and external force held."""
        a1x, a1y, a1z, b1p, b1t, b1s = deriv(mp, fx, fy, fz, xd, yd, zd, ph, phd, th, thd, ps, psd,
                                             wu1, wu2, Mx, My, Mz, sx, sz)
        xd2 = xd + half_h * a1x
        yd2 = yd + half_h * a1y
        zd2 = zd + half_h * a1z
        ph2, phd2 = ph + half_h * phd, phd + half_h * b1p
        th2, thd2 = th + half_h * thd, thd + half_h * b1t
        ps2, psd2 = ps + half_h * psd, psd + half_h * b1s
        a2x, a2y, a2z, b2p, b2t, b2s = deriv(mp, fx, fy, fz, xd2, yd2, zd2, ph2, phd2, th2, thd2,
                                             ps2, psd2, wu1, wu2, Mx, My, Mz, sx, sz)
        xd3 = xd + half_h * a2x
        yd3 = yd + half_h * a2y
        zd3 = zd + half_h * a2z
        ph3, phd3 = ph + half_h * phd2, phd + half_h * b2p
        th3, thd3 = th + half_h * thd2, thd + half_h * b2t
        ps3, psd3 = ps + half_h * psd2, psd + half_h * b2s
        a3x, a3y, a3z, b3p, b3t, b3s = deriv(mp, fx, fy, fz, xd3, yd3, zd3, ph3, phd3, th3, thd3,
                                             ps3, psd3, wu1, wu2, Mx, My, Mz, sx, sz)
        xd4 = xd + h * a3x
        yd4 = yd + h * a3y
        zd4 = zd + h * a3z
        ph4, phd4 = ph + h * phd3, phd + h * b3p
        th4, thd4 = th + h * thd3, thd + h * b3t
        ps4, psd4 = ps + h * psd3, psd + h * b3s
        a4x, a4y, a4z, b4p, b4t, b4s = deriv(mp, fx, fy, fz, xd4, yd4, zd4, ph4, phd4, th4, thd4,
                                             ps4, psd4, wu1, wu2, Mx, My, Mz, sx, sz)
        return (x + h6 * (xd + 2.0 * xd2 + 2.0 * xd3 + xd4),
                xd + h6 * (a1x + 2.0 * a2x + 2.0 * a3x + a4x),
                y + h6 * (yd + 2.0 * yd2 + 2.0 * yd3 + yd4),
                yd + h6 * (a1y + 2.0 * a2y + 2.0 * a3y + a4y),
                z + h6 * (zd + 2.0 * zd2 + 2.0 * zd3 + zd4),
                zd + h6 * (a1z + 2.0 * a2z + 2.0 * a3z + a4z),
                ph + h6 * (phd + 2.0 * phd2 + 2.0 * phd3 + phd4),
                phd + h6 * (b1p + 2.0 * b2p + 2.0 * b3p + b4p),
                th + h6 * (thd + 2.0 * thd2 + 2.0 * thd3 + thd4),
                thd + h6 * (b1t + 2.0 * b2t + 2.0 * b3t + b4t),
                ps + h6 * (psd + 2.0 * psd2 + 2.0 * psd3 + psd4),
                psd + h6 * (b1s + 2.0 * b2s + 2.0 * b3s + b4s))

    @deco
    def outer(t, x, xd, y, yd, z, zd, eix, eiy, eiz):
        """Reference sample and the outer loop's force (eq. 57, 62-64), nominal mass."""
        xr, xrd, xrdd = axis(cx, Ax, wx, phx, t)
        yr, yrd, yrdd = axis(cy, Ay, wy, phy, t)
        zr, zrd, zrdd = axis(cz, Az, wz, phz, t)
        Fx = m_nom * (xrdd + kdx * (xrd - xd) + kpx * (xr - x) + kix * eix) + gx * xd
        Fy = m_nom * (yrdd + kdy * (yrd - yd) + kpy * (yr - y) + kiy * eiy) + gy * yd
        Fz = m_nom * (zrdd + kdz * (zrd - zd) + kpz * (zr - z) + kiz * eiz) + gz * zd + m_nom * g
        return Fx, Fy, Fz, xr, yr, zr

    @deco
    def draw(Z, i):
        """A normal: ``Z[i]`` when normals are given, else a fresh one."""
        if i < Z.shape[0]:
            return Z[i]
        return np.random.standard_normal()

    @deco
    def controller(t, u1p, o1, o2, t1, t2, eix, eiy, eiz, x, xd, y, yd, z, zd, ph, phd, th, thd,
                   ps, psd, n_it):
        """``CascadeController._step`` on the measured state: ``(u1, u2, u3, u4, code, xr, yr,
        zr)`` (``code``: 0, 4 singular or 6 the algebraic loop unsolved)."""
        Fx, Fy, Fz, xr, yr, zr = outer(t, x, xd, y, yd, z, zd, eix, eiy, eiz)
        ct = np.cos(th)
        st = np.sin(th)
        cp = np.cos(ps)
        sp = np.sin(ps)
        sx = o1 * np.sin(t1) - o2 * np.sin(t2)
        sz = o1 * np.cos(t1) - o2 * np.cos(t2)
        f_phi, f_theta, f_psi = drift(phd, thd, psd, sx, sz)
        u1c, _d, u2c, u3c, u4c, code = newton(u1p, n_it, Fx, Fy, Fz, ct, st, cp, sp,
                                                  ph, phd, th, thd, ps, psd, f_phi, f_theta, f_psi)
        return u1c, u2c, u3c, u4c, code, xr, yr, zr

    @deco
    def flight(mp, x0, seed, Z):
        x, xd, y, yd, z, zd, ph, phd, th, thd, ps, psd = x0
        if Z.shape[0] == 0 and (noisy or turbulent):
            np.random.seed(seed)
        # controller init (CascadeController.init): hover guess, then the loop solved to full
        # precision on the true initial state, and the rotor momentum of the solution
        o1, o2, t1, t2 = allocate(u1_h, u2_h, 0.0, 0.0)
        u1c, u2c, u3c, u4c, _sg, _xr, _yr, _zr = controller(
            0.0, u1_h, o1, o2, t1, t2, 0.0, 0.0, 0.0, x, xd, y, yd, z, zd, ph, phd, th, thd, ps, psd, 12)
        u1_prev = u1c
        o1, o2, t1, t2 = allocate(u1c, u2c, u3c, u4c)
        eix = 0.0
        eiy = 0.0
        eiz = 0.0
        # turbulence filters: stationary draw
        a0 = a1 = a2 = a3 = a4 = 0.0
        if turbulent:
            a0, a1, a2, a3, a4 = dryden_init(draw(Z, 0), draw(Z, 1), draw(Z, 2), draw(Z, 3), draw(Z, 4))
        # sensor delay line: the initial state
        buf = np.empty((max(n_delay, 1), 12))
        for j in range(n_delay):
            buf[j, 0] = x
            buf[j, 1] = xd
            buf[j, 2] = y
            buf[j, 3] = yd
            buf[j, 4] = z
            buf[j, 5] = zd
            buf[j, 6] = ph
            buf[j, 7] = phd
            buf[j, 8] = th
            buf[j, 9] = thd
            buf[j, 10] = ps
            buf[j, 11] = psd
        head = 0
        # actuator state (starts at the first command)
        ao1 = ao2 = at1 = at2 = 0.0
        av1 = av2 = 0.0
        I_u1 = 0.0
        I_u2 = 0.0
        I_ex = 0.0
        I_ey = 0.0
        I_ez = 0.0
        status = 0
        end_k = 0
        for k in range(n_steps):
            t = k * dt
            zi = n_init + k * n_per
            # ---- sensors (birotor.sensors.measure) ----
            if sensed:
                if n_delay > 0:
                    s0 = buf[head, 0]
                    s1 = buf[head, 1]
                    s2 = buf[head, 2]
                    s3 = buf[head, 3]
                    s4 = buf[head, 4]
                    s5 = buf[head, 5]
                    s6 = buf[head, 6]
                    s7 = buf[head, 7]
                    s8 = buf[head, 8]
                    s9 = buf[head, 9]
                    s10 = buf[head, 10]
                    s11 = buf[head, 11]
                    buf[head, 0] = x
                    buf[head, 1] = xd
                    buf[head, 2] = y
                    buf[head, 3] = yd
                    buf[head, 4] = z
                    buf[head, 5] = zd
                    buf[head, 6] = ph
                    buf[head, 7] = phd
                    buf[head, 8] = th
                    buf[head, 9] = thd
                    buf[head, 10] = ps
                    buf[head, 11] = psd
                    head = head + 1
                    if head == n_delay:
                        head = 0
                else:
                    s0, s1, s2, s3, s4, s5 = x, xd, y, yd, z, zd
                    s6, s7, s8, s9, s10, s11 = ph, phd, th, thd, ps, psd
                s0 = s0 + bi0
                s1 = s1 + bi1
                s2 = s2 + bi2
                s3 = s3 + bi3
                s4 = s4 + bi4
                s5 = s5 + bi5
                s6 = s6 + bi6
                s7 = s7 + bi7
                s8 = s8 + bi8
                s9 = s9 + bi9
                s10 = s10 + bi10
                s11 = s11 + bi11
                if noisy:
                    if no0 >= 0:
                        s0 = s0 + sg0 * draw(Z, zi + no0)
                    if no1 >= 0:
                        s1 = s1 + sg1 * draw(Z, zi + no1)
                    if no2 >= 0:
                        s2 = s2 + sg2 * draw(Z, zi + no2)
                    if no3 >= 0:
                        s3 = s3 + sg3 * draw(Z, zi + no3)
                    if no4 >= 0:
                        s4 = s4 + sg4 * draw(Z, zi + no4)
                    if no5 >= 0:
                        s5 = s5 + sg5 * draw(Z, zi + no5)
                    if no6 >= 0:
                        s6 = s6 + sg6 * draw(Z, zi + no6)
                    if no7 >= 0:
                        s7 = s7 + sg7 * draw(Z, zi + no7)
                    if no8 >= 0:
                        s8 = s8 + sg8 * draw(Z, zi + no8)
                    if no9 >= 0:
                        s9 = s9 + sg9 * draw(Z, zi + no9)
                    if no10 >= 0:
                        s10 = s10 + sg10 * draw(Z, zi + no10)
                    if no11 >= 0:
                        s11 = s11 + sg11 * draw(Z, zi + no11)
            else:
                s0, s1, s2, s3, s4, s5 = x, xd, y, yd, z, zd
                s6, s7, s8, s9, s10, s11 = ph, phd, th, thd, ps, psd
            # ---- controller (CBFL.step) on the measurement ----
            u1c, u2c, u3c, u4c, code, xr, yr, zr = controller(
                t, u1_prev, o1, o2, t1, t2, eix, eiy, eiz,
                s0, s1, s2, s3, s4, s5, s6, s7, s8, s9, s10, s11, n_newton)
            u1_prev = u1c
            eix = eix + dt * (xr - s0)
            eiy = eiy + dt * (yr - s2)
            eiz = eiz + dt * (zr - s4)
            o1, o2, t1, t2 = allocate(u1c, u2c, u3c, u4c)  # controller's memory (nominal)
            # ---- simulator: allocation (nominal), clip (plant), commanded wrench ----
            a_o1, a_o2, a_t1, a_t2 = allocate(u1c, u2c, u3c, u4c)
            s_o1 = clip(a_o1, om_lo, om_hi)
            s_o2 = clip(a_o2, om_lo, om_hi)
            s_t1 = clip(a_t1, tl_lo, tl_hi)
            s_t2 = clip(a_t2, tl_lo, tl_hi)
            clipped = (s_o1 != a_o1) or (s_o2 != a_o2) or (s_t1 != a_t1) or (s_t2 != a_t2)
            wu1, wu2, Mx, My, Mz, wsx, wsz = wrench(s_o1, s_o2, s_t1, s_t2)
            # ---- external force (wind) over the step, per unit of the plant's mass ----
            fx = fy = fz = 0.0
            if has_ext:
                Fwx, Fwy, Fwz = air_force(a0, a1, a2, a3, a4)
                fx = Fwx / mp
                fy = Fwy / mp
                fz = Fwz / mp
            # ---- plant ----
            nx, nxd, ny, nyd, nz, nzd = x, xd, y, yd, z, zd
            nph, nphd, nth, nthd, nps, npsd = ph, phd, th, thd, ps, psd
            if actuated:
                if k == 0:
                    ao1, ao2, at1, at2 = s_o1, s_o2, s_t1, s_t2
                for _ in range(n_sub):
                    ao1, ao2, at1, at2, av1, av2, mo1, mo2, mt1, mt2 = actuate(
                        ao1, ao2, at1, at2, av1, av2, s_o1, s_o2, s_t1, s_t2)
                    pu1, pu2, pMx, pMy, pMz, psx, psz = wrench(mo1, mo2, mt1, mt2)
                    (nx, nxd, ny, nyd, nz, nzd, nph, nphd, nth, nthd, nps, npsd) = rk4(
                        mp, fx, fy, fz, nx, nxd, ny, nyd, nz, nzd, nph, nphd, nth, nthd, nps, npsd,
                        pu1, pu2, pMx, pMy, pMz, psx, psz)
            else:
                for _ in range(n_sub):
                    (nx, nxd, ny, nyd, nz, nzd, nph, nphd, nth, nthd, nps, npsd) = rk4(
                        mp, fx, fy, fz, nx, nxd, ny, nyd, nz, nzd, nph, nphd, nth, nthd, nps, npsd,
                        wu1, wu2, Mx, My, Mz, wsx, wsz)
            # ---- status (birotor.sim settle) ----
            finite = (np.isfinite(nx) and np.isfinite(nxd) and np.isfinite(ny)
                      and np.isfinite(nyd) and np.isfinite(nz) and np.isfinite(nzd)
                      and np.isfinite(nph) and np.isfinite(nphd) and np.isfinite(nth)
                      and np.isfinite(nthd) and np.isfinite(nps) and np.isfinite(npsd))
            env = (abs(nx) <= max_pos and abs(ny) <= max_pos and abs(nz) <= max_pos
                   and abs(nxd) <= max_spd and abs(nyd) <= max_spd and abs(nzd) <= max_spd
                   and abs(nph) <= max_tilt and abs(nth) <= max_tilt
                   and abs(nphd) <= max_rate and abs(nthd) <= max_rate
                   and abs(npsd) <= max_rate)
            if code:  # singular (4) or the algebraic loop unsolved (6)
                status = code
            elif not finite:
                status = 2
            elif not env:
                status = 3
            elif clipped:
                status = max(status, 1)
            if status >= 2:  # only steps whose result is kept count (birotor.sim)
                break
            ex = x - xr
            ey = y - yr
            ez = z - zr
            I_u1 = I_u1 + dt * (wu1 * wu1)
            I_u2 = I_u2 + dt * (wu2 * wu2)
            I_ex = I_ex + dt * (ex * ex)
            I_ey = I_ey + dt * (ey * ey)
            I_ez = I_ez + dt * (ez * ez)
            if turbulent:  # the filters one period on
                zw = zi + n_s
                a0, a1, a2, a3, a4 = dryden_step(a0, a1, a2, a3, a4, draw(Z, zw), draw(Z, zw + 1),
                                                 draw(Z, zw + 2), draw(Z, zw + 3), draw(Z, zw + 4))
            end_k = k + 1
            x, xd, y, yd, z, zd = nx, nxd, ny, nyd, nz, nzd
            ph, phd, th, thd, ps, psd = nph, nphd, nth, nthd, nps, npsd
        return ((I_u1, I_u2, I_ex, I_ey, I_ez),
                (x, xd, y, yd, z, zd, ph, phd, th, thd, ps, psd), status, end_k)

    return SimpleNamespace(
        base=base, sel=sel, clip=clip, first_order=first_order, servo_rhs=servo_rhs,
        rk4_servo=rk4_servo, servo_step=servo_step, actuate=actuate, dryden_step=dryden_step,
        dryden_init=dryden_init, air_force=air_force, deriv=deriv, rk4=rk4, outer=outer,
        controller=controller, flight=None if vector else flight, allocate=allocate, wrench=wrench,
        n_steps=n_steps, n_sub=n_sub, dt=dt, n_newton=n_newton, layout=(n_init, n_s, n_w, n_z),
        actuated=actuated,
        has_ext=has_ext, turbulent=turbulent, sensed=sensed, noisy=noisy, n_delay=n_delay,
        noise=np.array(sensors.noise), bias=np.array(sensors.bias), hover=(u1_h, u2_h),
        noisy_idx=np.flatnonzero(np.array(sensors.noise)),
        limits=(om_lo, om_hi, tl_lo, tl_hi), envelope=(max_pos, max_spd, max_tilt, max_rate),
        motor=(m_e, m_frac, motor_ideal),
    )


def numba_batch(ns: SimpleNamespace):
    """``batch(masses (N,), X0 (N, 12), seeds (N,) int64, Z (N, L)) -> (integrals (N, 5),
    final (N, 12), status (N,), end_k (N,))``: ``ns.flight`` (built with ``jit=numba.njit``) over
    the runs in a ``prange`` (``Z`` of shape ``(N, 0)``: fresh normals)."""
    import numba

    flight = ns.flight

    @numba.njit(parallel=True)
    def run(masses, X0, seeds, Z, I, F, S, E):
        for i in numba.prange(masses.shape[0]):
            x0 = (X0[i, 0], X0[i, 1], X0[i, 2], X0[i, 3], X0[i, 4], X0[i, 5], X0[i, 6], X0[i, 7],
                  X0[i, 8], X0[i, 9], X0[i, 10], X0[i, 11])
            integ, fin, st, ek = flight(masses[i], x0, seeds[i], Z[i])
            for j in range(5):
                I[i, j] = integ[j]
            for j in range(12):
                F[i, j] = fin[j]
            S[i] = st
            E[i] = ek

    def batch(masses, X0, seeds, Z=None):
        n = len(masses)
        Z = np.zeros((n, 0)) if Z is None else np.ascontiguousarray(Z, dtype=np.float64)
        I = np.empty((n, 5))
        F = np.empty((n, 12))
        S = np.empty(n, dtype=np.int64)
        E = np.empty(n, dtype=np.int64)
        run(np.ascontiguousarray(masses, dtype=np.float64), np.ascontiguousarray(X0, dtype=np.float64),
            np.ascontiguousarray(seeds, dtype=np.int64), Z, I, F, S, E)
        return I, F, S, E

    return batch


def scalar_batch(ns: SimpleNamespace, masses, X0, seeds, Z=None):
    """``ns.flight`` in a plain loop over the runs (any ``jit``; for the tests)."""
    n = len(masses)
    I, F = np.empty((n, 5)), np.empty((n, 12))
    S, E = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    for i in range(n):
        zrow = np.zeros(0) if Z is None else np.ascontiguousarray(Z[i], dtype=np.float64)
        integ, fin, S[i], E[i] = ns.flight(float(masses[i]), tuple(float(v) for v in X0[i]),
                                           int(seeds[i]), zrow)
        I[i], F[i] = integ, fin
    return I, F, S, E


def numpy_batch(ns: SimpleNamespace, masses, X0, seed: int = 0, Z=None):
    """The closed loop of :func:`build_mc` as a plain NumPy loop: one Python iteration per control
    step, every quantity an array over the ``N`` runs (``ns`` built with ``vector=True``).

    ``Z`` (``(N, L)``, :func:`noise_layout`) gives the normals; without it they come from
    ``np.random.default_rng(seed)``.  A failed run's state, integrals, status and end step are
    frozen (its controller keeps computing, on garbage, as the discarded lanes of a ``vmap``).
    Returns ``(integrals (N, 5), final (N, 12), status (N,), end_k (N,))``.
    """
    b = ns
    alloc, wrench = b.allocate, b.wrench
    masses = np.asarray(masses, dtype=np.float64)
    n = masses.shape[0]
    X0 = np.asarray(X0, dtype=np.float64)
    dt, n_steps, n_sub = b.dt, b.n_steps, b.n_sub
    n_init, n_s, n_w, n_z = b.layout
    om_lo, om_hi, tl_lo, tl_hi = b.limits
    max_pos, max_spd, max_tilt, max_rate = b.envelope
    rng = np.random.default_rng(seed) if Z is None else None
    if Z is not None:
        Z = np.asarray(Z, dtype=np.float64)
        assert Z.shape == (n, n_z), (Z.shape, (n, n_z))

    def normals(start, count):
        if Z is None:
            return rng.standard_normal((count, n))
        return Z[:, start:start + count].T

    S = [X0[:, j].copy() for j in range(12)]  # true state, 12 arrays (N,)
    zero = np.zeros(n)
    with np.errstate(all="ignore"):
        u1h, u2h = b.hover
        o1, o2, t1, t2 = alloc(zero + u1h, zero + u2h, zero, zero)
        u1c, u2c, u3c, u4c, _sg, _xr, _yr, _zr = b.controller(0.0, zero + u1h, o1, o2, t1, t2, zero,
                                                              zero, zero, *S, 12)
        u1_prev = u1c
        o1, o2, t1, t2 = alloc(u1c, u2c, u3c, u4c)
        ei = [zero, zero, zero]
        if b.turbulent:
            air = b.dryden_init(*normals(0, 5))
        if b.n_delay:
            buf = np.repeat(np.stack(S)[None], b.n_delay, axis=0)  # (d, 12, N)
        head = 0
        act = None
        acc = [zero.copy() for _ in range(5)]
        status = np.zeros(n, dtype=np.int64)
        end_k = np.zeros(n, dtype=np.int64)
        bias, sig = b.bias[:, None], b.noise[:, None]
        for k in range(n_steps):
            t = k * dt
            zi = n_init + k * (n_s + n_w)
            if b.sensed:
                if b.n_delay:
                    seen = buf[head].copy()
                    for j in range(12):
                        buf[head, j] = S[j]
                    head = (head + 1) % b.n_delay
                else:
                    seen = np.stack(S)
                Y = seen + bias
                if b.noisy:
                    Y[b.noisy_idx] = Y[b.noisy_idx] + sig[b.noisy_idx] * normals(zi, len(b.noisy_idx))
                Y = list(Y)
            else:
                Y = S
            u1c, u2c, u3c, u4c, code, xr, yr, zr = b.controller(
                t, u1_prev, o1, o2, t1, t2, ei[0], ei[1], ei[2], *Y, b.n_newton)
            u1_prev = u1c
            ei = [ei[0] + dt * (xr - Y[0]), ei[1] + dt * (yr - Y[2]), ei[2] + dt * (zr - Y[4])]
            o1, o2, t1, t2 = alloc(u1c, u2c, u3c, u4c)
            a_o1, a_o2, a_t1, a_t2 = alloc(u1c, u2c, u3c, u4c)
            s_o1 = b.clip(a_o1, om_lo, om_hi)
            s_o2 = b.clip(a_o2, om_lo, om_hi)
            s_t1 = b.clip(a_t1, tl_lo, tl_hi)
            s_t2 = b.clip(a_t2, tl_lo, tl_hi)
            clipped = (s_o1 != a_o1) | (s_o2 != a_o2) | (s_t1 != a_t1) | (s_t2 != a_t2)
            W = wrench(s_o1, s_o2, s_t1, s_t2)
            f = (zero, zero, zero)
            if b.has_ext:
                Fw = b.air_force(*air)
                f = (Fw[0] / masses, Fw[1] / masses, Fw[2] / masses)
            N_ = S
            if b.actuated:
                if act is None:
                    act = (s_o1, s_o2, s_t1, s_t2, zero, zero)
                for _ in range(n_sub):
                    out = b.actuate(*act, s_o1, s_o2, s_t1, s_t2)
                    act, mean = out[:6], out[6:]
                    N_ = b.rk4(masses, *f, *N_, *wrench(*mean))
            else:
                for _ in range(n_sub):
                    N_ = b.rk4(masses, *f, *N_, *W)
            finite = np.isfinite(N_[0])
            for j in range(1, 12):
                finite &= np.isfinite(N_[j])
            env = (np.abs(N_[0]) <= max_pos) & (np.abs(N_[2]) <= max_pos) & (np.abs(N_[4]) <= max_pos)
            env &= (np.abs(N_[1]) <= max_spd) & (np.abs(N_[3]) <= max_spd) & (np.abs(N_[5]) <= max_spd)
            env &= (np.abs(N_[6]) <= max_tilt) & (np.abs(N_[8]) <= max_tilt)
            env &= (np.abs(N_[7]) <= max_rate) & (np.abs(N_[9]) <= max_rate) & (np.abs(N_[11]) <= max_rate)
            alive = status <= 1
            new = np.where(code != 0, code, np.where(~finite, 2, np.where(~env, 3, np.where(
                clipped, np.maximum(status, 1), status))))
            status = np.where(alive, new, status)
            adv = alive & (status <= 1)
            end_k = np.where(adv, k + 1, end_k)
            e = (S[0] - xr, S[2] - yr, S[4] - zr)
            incr = (W[0] * W[0], W[1] * W[1], e[0] * e[0], e[1] * e[1], e[2] * e[2])
            acc = [a + np.where(adv, dt * d, 0.0) for a, d in zip(acc, incr, strict=True)]
            if b.turbulent:
                air = b.dryden_step(*air, *normals(zi + n_s, 5))
            S = [np.where(adv, a, o) for a, o in zip(N_, S, strict=True)]
    return np.stack(acc, 1), np.stack(S, 1), status, end_k
