"""Scalar re-implementation of one CBFL closed-loop flight, for the benchmarks.

The same source serves two baselines of :mod:`bench_simulate`:

* ``build_flight(..., jit=None)``: plain Python on NumPy scalars (``np.sin`` etc. on
  ``np.float64``), the "straightforward NumPy loop";
* ``build_flight(..., jit=numba.njit)``: the same functions compiled by numba, scalars only
  (the state is 12 local floats, tuples for multiple returns, no array in the hot loop).

It mirrors, line for line, what ``birotor.sim`` does at each control step with the
``cbfl`` controller (``loop="exact"``, ``cmd_derivatives="neglect"``) and a harmonic reference
(at most one sinusoid per axis, constant yaw, e.g. the paraboloid of eq. 91):

1. reference sample, outer loop force (eq. 57, 62-64), Newton on the algebraic loop for ``u1``
   (warm-started from the previous ``u1``; the derivative ``dPhi/du1`` is analytic here where
   ``birotor`` uses ``jax.jvp``), attitude commands (eq. 51-55), backstepping (eq. 83-88);
2. allocation with the nominal vehicle (eq. 32-35, corrected), clipping to the plant limits,
   the forward map (eq. 31) for the Table 4 integrals;
3. RK4 of eq. (29) (the Newton-Euler model of ``birotor.dynamics.state_derivative``) with the
   wrench held over the step (zero-order hold), then the finiteness / envelope / singularity
   checks that freeze a failed run.

Vehicle parameters and gains are closure constants (numba folds them into the code).  The
constants computed once per flight are taken from ``birotor`` itself (the coefficients of
eq. 47 from :func:`birotor.dynamics.coefficients`, ``Ix Iz - Ixz^2`` from
:attr:`birotor.Vehicle.det_xz`, the hover inputs from
:func:`birotor.controllers.cascade.hover_inputs`); what runs at every step is restated here.

``tests/test_scalar_model.py`` checks this restatement against ``birotor`` in the default test
suite, on the plain-Python path (numba is not needed): the building blocks pointwise
(:func:`build_model` exposes them) and a short flight step by step (``record=True``).
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import jax
import numpy as np

from birotor.controllers.cascade import hover_inputs
from birotor.dynamics import coefficients


def _harmonic_axes(reference: Any) -> tuple[tuple[float, float, float, float], ...]:
    """``(c, A, w, ph)`` per axis of a harmonic reference with at most one term per axis."""
    out = []
    for c, terms in reference.axes():
        if len(terms) > 1:
            raise ValueError("scalar model supports at most one sinusoid per axis")
        A, w, ph = terms[0] if terms else (0.0, 0.0, 0.0)
        out.append((float(c), float(A), float(w), float(ph)))
    return tuple(out)


def build_flight(vehicle: Any, gains: Any, reference: Any, cfg: Any, jit: Any = None,
                 record: bool = False):
    """Return ``flight(x0: tuple of 12 floats) -> (integrals(5), final_state(12), status, end_k)``.

    ``jit`` is ``None`` (plain Python / NumPy scalars) or a decorator such as ``numba.njit``.
    ``integrals`` are ``int u1^2, int u2^2, int ex^2, int ey^2, int ez^2`` as in
    ``birotor.metrics``; ``status`` follows ``birotor.Status``.  With ``record=True`` the flight
    also returns the states, an array ``(n_steps + 1, 12)``: row ``k`` is the state at the start
    of step ``k`` (the last row the final state; NaN after a failure).
    """
    flight = build_model(vehicle, gains, reference, cfg, jit, record).flight
    if record:
        return flight

    def flight4(x0):
        integrals, final, status, end_k, _rows = flight(x0)
        return integrals, final, status, end_k

    return flight4


def build_model(vehicle: Any, gains: Any, reference: Any, cfg: Any, jit: Any = None,
                record: bool = False) -> SimpleNamespace:
    """The building blocks of :func:`build_flight` (for the tests) and the flight itself.

    Returns a namespace with ``allocate``, ``realise``, ``newton``, ``drift``, ``deriv``,
    ``rk4``, ``wrench``, ``axis`` and ``flight`` (which returns the states as a fifth item, an
    array with one row unless ``record``), and the constants ``coefficients`` and ``hover``.
    """
    if gains.loop != "exact" or gains.cmd_derivatives != "neglect":
        raise ValueError("scalar model implements loop='exact', cmd_derivatives='neglect' only")
    deco = jit if jit is not None else (lambda f: f)

    # ---- constants (closure: folded by numba) ---------------------------------------------
    m, g = float(vehicle.m), float(vehicle.g)
    xc, l, zc = float(vehicle.xc), float(vehicle.l), float(vehicle.zc)
    Ix, Iy, Iz, Ixz = float(vehicle.Ix), float(vehicle.Iy), float(vehicle.Iz), float(vehicle.Ixz)
    Jr, b, d = float(vehicle.Jr), float(vehicle.b), float(vehicle.d)
    gx, gy, gz = float(vehicle.gamma_x), float(vehicle.gamma_y), float(vehicle.gamma_z)
    gphi, gth, gpsi = (float(vehicle.gamma_phi), float(vehicle.gamma_theta),
                       float(vehicle.gamma_psi))
    om_lo, om_hi = float(vehicle.omega_min), float(vehicle.omega_max)
    tl_hi = float(vehicle.tilt_max)
    tl_lo = -tl_hi
    bl = b * l
    kal = 2.0 * (bl * bl + d * d)
    # eq. (47), corrected: birotor.dynamics.coefficients itself (computed once per flight)
    co = tuple(float(a) for a in coefficients(vehicle))
    a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, a12, a13 = co
    det = float(vehicle.det_xz)  # Ix Iz - Ixz^2, as in rotational_acceleration
    kpx, kpy, kpz = (float(k) for k in gains.kp)
    kdx, kdy, kdz = (float(k) for k in gains.kd)
    kix, kiy, kiz = (float(k) for k in gains.ki)
    c7, c8, c9, c10, c11, c12 = (float(c) for c in gains.c)
    n_newton = int(gains.loop_iterations)
    n_max = int(gains.loop_max_iterations)
    tol = float(gains.loop_tol)
    dpsi_dth = 1.0 + c9 * c10  # d(pitch backstepping acc)/d(theta_c), cmd derivatives zero
    (cx, Ax, wx, phx), (cy, Ay, wy, phy), (cz, Az, wz, phz) = _harmonic_axes(reference)
    yaw = float(reference.yaw)
    dt = float(cfg.dt)
    n_sub = int(cfg.substeps)
    h = dt / n_sub
    half_h = 0.5 * h
    h6 = h / 6.0
    n_steps = int(cfg.n_steps)
    max_pos, max_spd = float(cfg.max_position), float(cfg.max_speed)
    max_tilt, max_rate = float(cfg.max_tilt), float(cfg.max_rate)
    # hover inputs: birotor.controllers.cascade.hover_inputs itself
    with jax.enable_x64(True):  # in float64 whatever JAX's global setting, as birotor.sim runs
        hov = hover_inputs(vehicle)
        u1_h, u2_h = float(hov.u1), float(hov.u2)
    n_rows = n_steps + 1 if record else 1

    # ---- building blocks ---------------------------------------------------------------------
    @deco
    def axis(c, A, w, ph, t):
        arg = w * t + ph
        sn = np.sin(arg)
        cs = np.cos(arg)
        return c + A * sn, A * w * cs, -(A * w * w * sn)

    @deco
    def allocate(u1, u2, u3, u4):
        """actuators_from_inputs (nominal vehicle)."""
        half_u2 = u2 / (2.0 * b)
        half_u1 = u1 / (2.0 * b)
        dD = (bl * u4 - d * u3) / kal
        dE = (bl * u3 + d * u4) / kal
        R1 = half_u2 + dD
        R2 = half_u2 - dD
        R3 = half_u1 - dE
        R4 = half_u1 + dE
        return (np.sqrt(np.sqrt(R1 * R1 + R3 * R3)), np.sqrt(np.sqrt(R2 * R2 + R4 * R4)),
                np.arctan2(R3, R1), np.arctan2(R4, R2))

    @deco
    def clip(x, lo, hi):
        y = lo if x < lo else x
        return hi if y > hi else y

    @deco
    def wrench(o1, o2, t1, t2):
        """The forward map eq. (22)/(31) and rotor momentum (dynamics.actuator_wrench)."""
        w1s = o1 * o1
        w2s = o2 * o2
        c1 = np.cos(t1)
        s1 = np.sin(t1)
        c2 = np.cos(t2)
        s2 = np.sin(t2)
        wu1 = b * (s1 * w1s + s2 * w2s)
        wu2 = b * (c1 * w1s + c2 * w2s)
        Mx = bl * (c1 * w1s - c2 * w2s) - d * (s1 * w1s - s2 * w2s)
        My = zc * wu1 - xc * wu2
        Mz = -d * (c1 * w1s - c2 * w2s) - bl * (s1 * w1s - s2 * w2s)
        return wu1, wu2, Mx, My, Mz, o1 * s1 - o2 * s2, o1 * c1 - o2 * c2

    @deco
    def put(rows, k, x, xd, y, yd, z, zd, ph, phd, th, thd, ps, psd):
        rows[k, 0] = x
        rows[k, 1] = xd
        rows[k, 2] = y
        rows[k, 3] = yd
        rows[k, 4] = z
        rows[k, 5] = zd
        rows[k, 6] = ph
        rows[k, 7] = phd
        rows[k, 8] = th
        rows[k, 9] = thd
        rows[k, 10] = ps
        rows[k, 11] = psd

    @deco
    def realise(u1, Fx, Fy, Fz, ct, st, cp, sp, phi, phi_dot, theta, theta_dot, psi, psi_dot,
                f_phi, f_theta, f_psi):
        """Phi(u1), dPhi/du1 and what the step needs: eq. (62)-(64), (51)-(55), (83)-(88)."""
        ux = Fx - ct * cp * u1
        uy = Fy - ct * sp * u1
        uz = Fz + st * u1
        dux = -(ct * cp)
        duy = -(ct * sp)
        duz = st
        # attitude_commands (recomputes cos/sin of psi, as birotor does)
        cps = np.cos(psi)
        sps = np.sin(psi)
        n1 = ux * cps + uy * sps
        dn1 = dux * cps + duy * sps
        th_c = np.arctan2(n1, uz)
        dth_c = (uz * dn1 - n1 * duz) / (n1 * n1 + uz * uz)
        cth_c = np.cos(th_c)
        sth_c = np.sin(th_c)
        n2 = ux * sps - uy * cps
        dn2 = dux * sps - duy * cps
        mm = cth_c * n2
        dmm = -sth_c * dth_c * n2 + cth_c * dn2
        ph_c = np.arctan2(mm, uz)
        dph_c = (uz * dmm - mm * duz) / (mm * mm + uz * uz)
        cph_c = np.cos(ph_c)
        sph_c = np.sin(ph_c)
        D = cph_c * cth_c
        u2 = uz / D
        dD = -sph_c * dph_c * cth_c - cph_c * sth_c * dth_c
        du2 = (duz - u2 * dD) / D
        # backstepping (laws.backstep), command derivatives neglected
        e1 = ph_c - phi
        e2 = phi_dot - 0.0 - c7 * e1
        acc_phi = 0.0 + (e1 - c7 * (e2 + c7 * e1) - c8 * e2)
        e1t = th_c - theta
        e2t = theta_dot - 0.0 - c9 * e1t
        acc_th = 0.0 + (e1t - c9 * (e2t + c9 * e1t) - c10 * e2t)
        e1s = yaw - psi
        e2s = psi_dot - 0.0 - c11 * e1s
        acc_psi = 0.0 + (e1s - c11 * (e2s + c11 * e1s) - c12 * e2s)
        u5 = acc_phi - f_phi
        u6 = acc_psi - f_psi
        u1n = (xc * u2 + (acc_th - f_theta) / a10) / zc
        du1n = (xc * du2 + dpsi_dth * dth_c / a10) / zc
        u3 = Ixz * u5 + Iz * u6
        u4 = Ix * u5 + Ixz * u6
        return u1n, du1n, u2, u3, u4, uz <= 0.0

    @deco
    def deriv(x_dot, y_dot, z_dot, phi, phi_dot, theta, theta_dot, psi, psi_dot,
              wu1, wu2, Mx, My, Mz, sx, sz):
        """Accelerations of eq. (29) (state_derivative) for a held wrench."""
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
        ax = (R02 * wu2 + R00 * wu1 - gx * x_dot) / m
        ay = (R12 * wu2 + R10 * wu1 - gy * y_dot) / m
        az = (R22 * wu2 + R20 * wu1 - gz * z_dot) / m - g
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
    def rk4(x, xd, y, yd, z, zd, ph, phd, th, thd, ps, psd, wu1, wu2, Mx, My, Mz, sx, sz):
        """n_sub RK4 steps of size h of eq. (29), wrench held (simulate._rk4)."""
        for _ in range(n_sub):
            a1x, a1y, a1z, b1p, b1t, b1s = deriv(xd, yd, zd, ph, phd, th, thd, ps, psd,
                                                 wu1, wu2, Mx, My, Mz, sx, sz)
            # stage 2: s + 0.5 h k1 (k1 = (xd, a1x, yd, a1y, ...)); positions do not enter
            # the derivative, so only their final update is computed
            xd2 = xd + half_h * a1x
            yd2 = yd + half_h * a1y
            zd2 = zd + half_h * a1z
            ph2, phd2 = ph + half_h * phd, phd + half_h * b1p
            th2, thd2 = th + half_h * thd, thd + half_h * b1t
            ps2, psd2 = ps + half_h * psd, psd + half_h * b1s
            a2x, a2y, a2z, b2p, b2t, b2s = deriv(xd2, yd2, zd2, ph2, phd2, th2, thd2, ps2, psd2,
                                                 wu1, wu2, Mx, My, Mz, sx, sz)
            xd3 = xd + half_h * a2x
            yd3 = yd + half_h * a2y
            zd3 = zd + half_h * a2z
            ph3, phd3 = ph + half_h * phd2, phd + half_h * b2p
            th3, thd3 = th + half_h * thd2, thd + half_h * b2t
            ps3, psd3 = ps + half_h * psd2, psd + half_h * b2s
            a3x, a3y, a3z, b3p, b3t, b3s = deriv(xd3, yd3, zd3, ph3, phd3, th3, thd3, ps3, psd3,
                                                 wu1, wu2, Mx, My, Mz, sx, sz)
            xd4 = xd + h * a3x
            yd4 = yd + h * a3y
            zd4 = zd + h * a3z
            ph4, phd4 = ph + h * phd3, phd + h * b3p
            th4, thd4 = th + h * thd3, thd + h * b3t
            ps4, psd4 = ps + h * psd3, psd + h * b3s
            a4x, a4y, a4z, b4p, b4t, b4s = deriv(xd4, yd4, zd4, ph4, phd4, th4, thd4, ps4, psd4,
                                                 wu1, wu2, Mx, My, Mz, sx, sz)
            x, xd = x + h6 * (xd + 2.0 * xd2 + 2.0 * xd3 + xd4), \
                xd + h6 * (a1x + 2.0 * a2x + 2.0 * a3x + a4x)
            y, yd = y + h6 * (yd + 2.0 * yd2 + 2.0 * yd3 + yd4), \
                yd + h6 * (a1y + 2.0 * a2y + 2.0 * a3y + a4y)
            z, zd = z + h6 * (zd + 2.0 * zd2 + 2.0 * zd3 + zd4), \
                zd + h6 * (a1z + 2.0 * a2z + 2.0 * a3z + a4z)
            ph, phd = ph + h6 * (phd + 2.0 * phd2 + 2.0 * phd3 + phd4), \
                phd + h6 * (b1p + 2.0 * b2p + 2.0 * b3p + b4p)
            th, thd = th + h6 * (thd + 2.0 * thd2 + 2.0 * thd3 + thd4), \
                thd + h6 * (b1t + 2.0 * b2t + 2.0 * b3t + b4t)
            ps, psd = ps + h6 * (psd + 2.0 * psd2 + 2.0 * psd3 + psd4), \
                psd + h6 * (b1s + 2.0 * b2s + 2.0 * b3s + b4s)
        return x, xd, y, yd, z, zd, ph, phd, th, thd, ps, psd

    @deco
    def drift(p, q, r, sx, sz):
        """Rows 8, 10, 12 of F(X) (dynamics.rotational_drift); they do not depend on u1."""
        fp = gphi * p * abs(p)
        fq = gth * q * abs(q)
        fr = gpsi * r * abs(r)
        f_phi = a5 * p * q - a6 * q * r - a3 * q * sx - a4 * q * sz - a1 * fp + a2 * fr
        f_theta = -a8 * (r * r - p * p) + a7 * p * r + a9 * (p * sz - r * sx) - a10 * fq
        f_psi = a13 * p * q - a5 * q * r + a3 * q * sz + a12 * q * sx + a2 * fp - a11 * fr
        return f_phi, f_theta, f_psi

    if jit is None:
        any_ = np.any  # scalars and the vector model's arrays alike
    else:
        @deco
        def any_(a):  # numba: scalars only
            return a

    @deco
    def newton(u1, n, Fx, Fy, Fz, ct, st, cp, sp, ph, phd, th, thd, ps, psd,
               f_phi, f_theta, f_psi):
        """Decision (a) as ``CascadeController.solve_attitude``: ``n`` Newton steps on
        ``u1 - Phi(u1) = 0``, then more while ``|Phi(u1) - u1| > loop_tol`` (up to
        ``max(n, loop_max_iterations)`` in all; a run of a vector batch that has converged is
        frozen).  Returns the iterate ``u1`` (the one applied), ``dPhi``, the ``u2, u3, u4`` of
        it, and a status code: 0, 4 (``u_z <= 0``: singular) or 6 (the loop unsolved)."""
        for _ in range(n):
            phi_u1, dphi, _u2, _u3, _u4, _sg = realise(
                u1, Fx, Fy, Fz, ct, st, cp, sp, ph, phd, th, thd, ps, psd, f_phi, f_theta, f_psi)
            u1 = u1 - (phi_u1 - u1) / (dphi - 1.0)
        phi_u1, dphi, u2, u3, u4, sg = realise(u1, Fx, Fy, Fz, ct, st, cp, sp, ph, phd, th, thd,
                                               ps, psd, f_phi, f_theta, f_psi)
        for _ in range(max(n, n_max) - n):
            more = np.logical_not(np.abs(phi_u1 - u1) <= tol)
            if not any_(more):
                break
            u1 = u1 - more * ((phi_u1 - u1) / (dphi - 1.0))
            phi_u1, dphi, u2, u3, u4, sg = realise(u1, Fx, Fy, Fz, ct, st, cp, sp, ph, phd, th,
                                                   thd, ps, psd, f_phi, f_theta, f_psi)
        unsolved = np.logical_not(np.abs(phi_u1 - u1) <= tol)
        return u1, dphi, u2, u3, u4, 6 * unsolved + 4 * (sg * np.logical_not(unsolved))

    @deco
    def flight(x0):
        x, xd, y, yd, z, zd, ph, phd, th, thd, ps, psd = x0
        # controller init: hover inputs and their actuators
        u1_prev = u1_h
        o1, o2, t1, t2 = allocate(u1_h, u2_h, 0.0, 0.0)
        eix = 0.0
        eiy = 0.0
        eiz = 0.0
        I_u1 = 0.0
        I_u2 = 0.0
        I_ex = 0.0
        I_ey = 0.0
        I_ez = 0.0
        status = 0
        end_k = 0
        rows = np.full((n_rows, 12), np.nan)
        for k in range(n_steps):
            if record:
                put(rows, k, x, xd, y, yd, z, zd, ph, phd, th, thd, ps, psd)
            t = k * dt
            # reference
            xr, xrd, xrdd = axis(cx, Ax, wx, phx, t)
            yr, yrd, yrdd = axis(cy, Ay, wy, phy, t)
            zr, zrd, zrdd = axis(cz, Az, wz, phz, t)
            # ---- controller (CBFL.step) ----
            Fx = m * (xrdd + kdx * (xrd - xd) + kpx * (xr - x) + kix * eix) + gx * xd
            Fy = m * (yrdd + kdy * (yrd - yd) + kpy * (yr - y) + kiy * eiy) + gy * yd
            Fz = m * (zrdd + kdz * (zrd - zd) + kpz * (zr - z) + kiz * eiz) + gz * zd + m * g
            ct = np.cos(th)
            st = np.sin(th)
            cp = np.cos(ps)
            sp = np.sin(ps)
            sx = o1 * np.sin(t1) - o2 * np.sin(t2)
            sz = o1 * np.cos(t1) - o2 * np.cos(t2)
            f_phi, f_theta, f_psi = drift(phd, thd, psd, sx, sz)
            args = (Fx, Fy, Fz, ct, st, cp, sp, ph, phd, th, thd, ps, psd)
            if k == 0:
                # as CascadeController.init: the loop solved to full precision from the hover
                # guess, then the rotor momentum of the solved inputs
                u1c, _d, u2c, u3c, u4c, _sg = newton(u1_prev, 12, *args, f_phi, f_theta, f_psi)
                u1_prev = u1c
                o1, o2, t1, t2 = allocate(u1c, u2c, u3c, u4c)
                sx = o1 * np.sin(t1) - o2 * np.sin(t2)
                sz = o1 * np.cos(t1) - o2 * np.cos(t2)
                f_phi, f_theta, f_psi = drift(phd, thd, psd, sx, sz)
            u1c, _d, u2c, u3c, u4c, code = newton(u1_prev, n_newton, *args,
                                                      f_phi, f_theta, f_psi)
            u1_prev = u1c
            eix = eix + dt * (xr - x)
            eiy = eiy + dt * (yr - y)
            eiz = eiz + dt * (zr - z)
            o1, o2, t1, t2 = allocate(u1c, u2c, u3c, u4c)  # controller's memory (nominal)
            # ---- simulator: allocation (nominal), clip (plant), forward map ----
            a_o1, a_o2, a_t1, a_t2 = allocate(u1c, u2c, u3c, u4c)
            s_o1 = clip(a_o1, om_lo, om_hi)
            s_o2 = clip(a_o2, om_lo, om_hi)
            s_t1 = clip(a_t1, tl_lo, tl_hi)
            s_t2 = clip(a_t2, tl_lo, tl_hi)
            clipped = (s_o1 != a_o1) or (s_o2 != a_o2) or (s_t1 != a_t1) or (s_t2 != a_t2)
            # actuator_wrench: the wrench held over the step, whose u1, u2 the integrals use
            wu1, wu2, Mx, My, Mz, wsx, wsz = wrench(s_o1, s_o2, s_t1, s_t2)
            (nx, nxd, ny, nyd, nz, nzd, nph, nphd, nth, nthd, nps, npsd) = rk4(
                x, xd, y, yd, z, zd, ph, phd, th, thd, ps, psd,
                wu1, wu2, Mx, My, Mz, wsx, wsz)
            # ---- status (simulate._make_run.step) ----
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
            if status <= 1:  # integrals: ZOH inputs, left rectangle rule on errors; only
                # steps whose result is kept count, as in birotor.sim (not the singular,
                # non-finite or diverging step that ends the run)
                ex = x - xr
                ey = y - yr
                ez = z - zr
                I_u1 = I_u1 + dt * (wu1 * wu1)
                I_u2 = I_u2 + dt * (wu2 * wu2)
                I_ex = I_ex + dt * (ex * ex)
                I_ey = I_ey + dt * (ey * ey)
                I_ez = I_ez + dt * (ez * ez)
            if status >= 2:
                break
            end_k = k + 1
            x, xd, y, yd, z, zd = nx, nxd, ny, nyd, nz, nzd
            ph, phd, th, thd, ps, psd = nph, nphd, nth, nthd, nps, npsd
        if record and end_k == n_steps:
            put(rows, n_steps, x, xd, y, yd, z, zd, ph, phd, th, thd, ps, psd)
        return ((I_u1, I_u2, I_ex, I_ey, I_ez),
                (x, xd, y, yd, z, zd, ph, phd, th, thd, ps, psd), status, end_k, rows)

    return SimpleNamespace(
        allocate=allocate, realise=realise, newton=newton, drift=drift, deriv=deriv, rk4=rk4,
        wrench=wrench, axis=axis, flight=flight, coefficients=co, hover=(u1_h, u2_h),
    )
