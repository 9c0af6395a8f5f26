"""Independent SymPy derivation of the bi-rotor equations of motion, checked against the code.

The model is derived here from first principles, *not* from the formulas of
:mod:`birotor.dynamics`:

* ``R_B^G = Rz(psi) Ry(theta) Rx(phi)`` as a product of SymPy's elementary rotations;
* tilt frames ``R_T(t_i)`` = rotation about ``y_B`` by ``t_i``; thrust ``f_i = b w_i^2`` along
  ``z_Ti``; rotor 1 at ``(xc, +l, zc)``, rotor 2 at ``(xc, -l, zc)``; rotor 1 spins about
  ``+z_T1``, rotor 2 about ``-z_T2``, so the drag reaction on the body is ``-d w1^2 z_T1`` and
  ``+d w2^2 z_T2``; thrust moments ``r_i x F_i`` by SymPy cross products;
* ``omega_B = (phi', theta', psi')`` (the paper's model assumption, eq. 9), inertia of eq. (8),
  rotor momentum ``h = Jr (w1 z_T1 - w2 z_T2)``, constant in the body frame;
* Euler's equation for body + rotors, ``d/dt (I w + h) + w x (I w + h) = M``, i.e.
  ``I w' = M_thrust + M_drag - M_f - w x (I w + h)``, ``M_f = gamma * w * |w|``, solved for
  ``w'`` with ``LUsolve``;
* Newton: ``m a = R (F1 + F2) - m g e_z - diag(gamma_x, gamma_y, gamma_z) v``.

The derived model is lambdified once per module and compared with
:func:`birotor.dynamics.state_derivative` and :func:`birotor.dynamics.state_space_derivative`
at random states, actuators and random (physical) vehicles with non-zero friction.

The ``test_eqNN_*`` tests document where the *printed* paper disagrees with the derivation;
each asserts the disagreement numerically.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import sympy as sp

import birotor.sim  # noqa: F401  (enables float64 in JAX)
from birotor.allocation import inputs_from_actuators
from birotor.conventions import STATE_NAMES, Actuators, State
from birotor.dynamics import (
    coefficients,
    rotation_matrix,
    state_derivative,
    state_space_derivative,
)
from birotor.vehicle import Vehicle

jax.config.update("jax_enable_x64", True)

N_SAMPLES = 50
RTOL = 1e-10

# ---------------------------------------------------------------------------------------------
# Symbols
# ---------------------------------------------------------------------------------------------
X, XD, Y, YD, Z, ZD, PHI, P, THETA, Q, PSI, RR = sp.symbols(
    "x x_dot y y_dot z z_dot phi phi_dot theta theta_dot psi psi_dot", real=True
)
STATE_SYMS = (X, XD, Y, YD, Z, ZD, PHI, P, THETA, Q, PSI, RR)
W1, W2, T1, T2 = sp.symbols("omega1 omega2 tilt1 tilt2", real=True)
ACT_SYMS = (W1, W2, T1, T2)
PARAM_NAMES = (
    "m", "g", "Ix", "Iy", "Iz", "Ixz", "xc", "l", "zc", "Jr", "b", "d",
    "gamma_x", "gamma_y", "gamma_z", "gamma_phi", "gamma_theta", "gamma_psi",
)
PARAM_SYMS = sp.symbols(PARAM_NAMES, real=True)
PS = dict(zip(PARAM_NAMES, PARAM_SYMS, strict=True))
ALL_SYMS = STATE_SYMS + ACT_SYMS + PARAM_SYMS

# generic symbols for the torque/momentum form of Euler's equation (eq. 27 structure)
MX, MY, MZ, SX, SZ, FP, FQ, FR = sp.symbols("Mx My Mz sigma_x sigma_z fp fq fr", real=True)
GENERIC_GENS = (P, Q, RR, SX, SZ, MX, MY, MZ, FP, FQ, FR)


def _inertia() -> sp.Matrix:
    return sp.Matrix([[PS["Ix"], 0, PS["Ixz"]], [0, PS["Iy"], 0], [PS["Ixz"], 0, PS["Iz"]]])


def _derive() -> dict[str, object]:
    """First-principles derivation; returns the SymPy objects used by the tests."""
    m, g, xc, l, zc = PS["m"], PS["g"], PS["xc"], PS["l"], PS["zc"]
    Jr, b, d = PS["Jr"], PS["b"], PS["d"]
    ez = sp.Matrix([0, 0, 1])

    R = sp.rot_ccw_axis3(PSI) * sp.rot_ccw_axis2(THETA) * sp.rot_ccw_axis1(PHI)
    zT1 = sp.rot_ccw_axis2(T1) * ez
    zT2 = sp.rot_ccw_axis2(T2) * ez
    F1 = b * W1**2 * zT1
    F2 = b * W2**2 * zT2
    r1 = sp.Matrix([xc, l, zc])
    r2 = sp.Matrix([xc, -l, zc])
    M_thrust = r1.cross(F1) + r2.cross(F2)
    M_drag = -d * W1**2 * zT1 + d * W2**2 * zT2
    F_body = F1 + F2

    w = sp.Matrix([P, Q, RR])
    inertia = _inertia()
    h = Jr * (W1 * zT1 - W2 * zT2)
    M_fric = sp.Matrix([
        PS["gamma_phi"] * P * sp.Abs(P),
        PS["gamma_theta"] * Q * sp.Abs(Q),
        PS["gamma_psi"] * RR * sp.Abs(RR),
    ])
    rhs = M_thrust + M_drag - M_fric - w.cross(inertia * w + h)
    wdot = inertia.LUsolve(rhs)

    vel = sp.Matrix([XD, YD, ZD])
    fric_t = sp.diag(PS["gamma_x"], PS["gamma_y"], PS["gamma_z"])
    acc = (R * F_body - m * g * ez - fric_t * vel) / m

    xdot = [XD, acc[0], YD, acc[1], ZD, acc[2], P, wdot[0], Q, wdot[1], RR, wdot[2]]

    # Generic form: I w' = M - f - w x (I w + Jr (sx, 0, sz)), with M, sigma, f as symbols.
    h_gen = Jr * sp.Matrix([SX, 0, SZ])
    rhs_gen = sp.Matrix([MX, MY, MZ]) - sp.Matrix([FP, FQ, FR]) - w.cross(inertia * w + h_gen)
    wdot_gen = inertia.LUsolve(rhs_gen)
    polys = [sp.Poly(sp.expand(sp.together(e) * 1), *GENERIC_GENS) for e in wdot_gen]

    return {
        "R": R, "F_body": F_body, "M_thrust": M_thrust, "M_drag": M_drag, "h": h,
        "xdot": xdot, "wdot": wdot, "polys": polys,
    }


def _lam(exprs):
    """Lambdify a list of expressions in ALL_SYMS; the result broadcasts to the inputs."""
    f = sp.lambdify(ALL_SYMS, list(exprs), modules="numpy", cse=True)

    def call(vals: dict[str, np.ndarray]) -> np.ndarray:
        args = [vals[str(s)] for s in ALL_SYMS]
        shape = np.broadcast(*args).shape
        return np.array([np.broadcast_to(np.asarray(o, dtype=float), shape) for o in f(*args)])

    return call


@pytest.fixture(scope="module")
def model():
    """The derivation and its lambdified functions (built once per module)."""
    dv = _derive()
    Fb, Mt, Md, h = dv["F_body"], dv["M_thrust"], dv["M_drag"], dv["h"]
    M_tot = Mt + Md
    Jr = PS["Jr"]
    sigma = [sp.cancel(h[0] / Jr), sp.cancel(h[2] / Jr)]
    # derived virtual inputs: u1, u2 the body x/z thrust, u3 the yaw and u4 the roll torque
    u = [Fb[0], Fb[2], M_tot[2], M_tot[0]]
    coeff_monos, coeff_exprs = [], []
    for row, poly in enumerate(dv["polys"]):
        for monom, c in zip(poly.monoms(), poly.coeffs(), strict=True):
            coeff_monos.append((row, monom))
            coeff_exprs.append(c)
    return {
        **dv,
        "f_xdot": _lam(dv["xdot"]),
        "f_R": _lam(list(dv["R"])),
        "f_h": _lam(list(h)),
        "f_sigma": _lam(sigma),
        "f_u": _lam(u),
        "f_M": _lam(list(M_tot)),
        "coeff_monos": coeff_monos,
        "f_coeffs": _lam(coeff_exprs),
    }


@pytest.fixture(scope="module")
def samples() -> dict[str, np.ndarray]:
    """Random states, actuators and physical vehicles (one vehicle per sample)."""
    rng = np.random.default_rng(20240613)
    n = N_SAMPLES
    U = lambda lo, hi: rng.uniform(lo, hi, n)
    vals: dict[str, np.ndarray] = {}
    # states (eq. 36): rates of both signs so that the |w| in the friction matters
    for name in ("x", "y", "z"):
        vals[name] = U(-5.0, 5.0)
        vals[name + "_dot"] = U(-3.0, 3.0)
    vals["phi"], vals["theta"], vals["psi"] = U(-1.2, 1.2), U(-1.2, 1.2), U(-np.pi, np.pi)
    for name in ("phi_dot", "theta_dot", "psi_dot"):
        vals[name] = U(-2.5, 2.5)
    # actuators
    vals["omega1"], vals["omega2"] = U(200.0, 800.0), U(200.0, 800.0)
    vals["tilt1"], vals["tilt2"] = U(-0.7, 0.7), U(-0.7, 0.7)
    # vehicle: positive definite inertia |Ixz| < sqrt(Ix Iz)
    vals["m"], vals["g"] = U(0.5, 3.0), U(9.7, 9.9)
    vals["Ix"], vals["Iy"], vals["Iz"] = U(0.01, 0.08), U(0.005, 0.05), U(0.01, 0.08)
    vals["Ixz"] = U(-0.6, 0.6) * np.sqrt(vals["Ix"] * vals["Iz"])
    vals["xc"], vals["l"], vals["zc"] = U(-0.05, 0.05), U(0.1, 0.4), U(0.02, 0.2)
    vals["Jr"] = U(5e-5, 5e-4)
    vals["b"] = U(5e-6, 2e-5)
    vals["d"] = vals["b"] * U(0.02, 0.2)
    for name in ("gamma_x", "gamma_y", "gamma_z"):
        vals[name] = U(0.1, 1.0)
    for name in ("gamma_phi", "gamma_theta", "gamma_psi"):
        vals[name] = U(0.005, 0.05)
    assert np.all(vals["Ix"] * vals["Iz"] - vals["Ixz"] ** 2 > 0)
    return vals


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------
def _vehicle(vals: dict[str, np.ndarray], **over) -> Vehicle:
    fields = {f.name for f in dataclasses.fields(Vehicle)}
    kw = {k: jnp.asarray(vals[k]) for k in PARAM_NAMES if k in fields}
    kw.update({k: jnp.asarray(v) for k, v in over.items()})
    return Vehicle(**kw)


def _state(vals) -> State:
    return State(*(jnp.asarray(vals[k]) for k in STATE_NAMES))


def _act(vals) -> Actuators:
    return Actuators(*(jnp.asarray(vals[k]) for k in ("omega1", "omega2", "tilt1", "tilt2")))


def _np(tree) -> np.ndarray:
    return np.array([np.asarray(a) for a in tree])


def _close(a, b, rtol=RTOL) -> bool:
    """Elementwise closeness with a scale taken from the reference (for near-zero entries)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = np.max(np.abs(b)) + 1e-300
    return bool(np.all(np.abs(a - b) <= rtol * np.abs(b) + 1e-13 * scale))


def _assert_close(actual, desired, rtol=RTOL, what=""):
    actual, desired = np.asarray(actual, float), np.asarray(desired, float)
    scale = np.max(np.abs(desired)) + 1e-300
    np.testing.assert_allclose(actual, desired, rtol=rtol, atol=1e-13 * scale, err_msg=what)


def _rel_err(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / (np.max(np.abs(b)) + 1e-300))


def _with(vals, **over):
    out = dict(vals)
    out.update(over)
    return out


def _derived_wdot(model, vals) -> np.ndarray:
    xd = model["f_xdot"](vals)
    return xd[[7, 9, 11]]


def _inertia_num(vals) -> np.ndarray:
    """Inertia matrices of eq. (8), shape (3, 3, n)."""
    z = np.zeros_like(vals["Ix"])
    return np.array([
        [vals["Ix"], z, vals["Ixz"]],
        [z, vals["Iy"], z],
        [vals["Ixz"], z, vals["Iz"]],
    ])


def _matvec(A, x):
    return np.einsum("ijn,jn->in", A, x)


# ---------------------------------------------------------------------------------------------
# Derivation sanity checks (symbolic)
# ---------------------------------------------------------------------------------------------
@pytest.mark.slow  # the symbolic derivation (about 9 s)
def test_derivation_structure(model):
    """The derived quantities have the structure the paper relies on (eq. 13, 22, 24, 25)."""
    Fb, Mt, h = model["F_body"], model["M_thrust"] + model["M_drag"], model["h"]
    b, xc, zc, Jr = PS["b"], PS["xc"], PS["zc"], PS["Jr"]
    # no lateral thrust in the body frame
    assert sp.simplify(Fb[1]) == 0
    # pitch torque M_y = zc u1 - xc u2 (eq. 22)
    assert sp.simplify(Mt[1] - (zc * Fb[0] - xc * Fb[2])) == 0
    # rotor momentum h = Jr (sigma_x, 0, sigma_z) with sigma of eq. (24), (25)
    sx = W1 * sp.sin(T1) - W2 * sp.sin(T2)
    sz = W1 * sp.cos(T1) - W2 * sp.cos(T2)
    assert sp.simplify(h - Jr * sp.Matrix([sx, 0, sz])) == sp.zeros(3, 1)
    # u1, u2 of eq. (13)/(31)
    assert sp.simplify(Fb[0] - b * (sp.sin(T1) * W1**2 + sp.sin(T2) * W2**2)) == 0
    assert sp.simplify(Fb[2] - b * (sp.cos(T1) * W1**2 + sp.cos(T2) * W2**2)) == 0
    # R is a rotation
    R = model["R"]
    assert sp.simplify(R.T * R - sp.eye(3)) == sp.zeros(3, 3)
    assert sp.simplify(R.det()) == 1


def test_generic_form_matches_full_derivation(model, samples):
    """The torque/momentum form (symbols M, sigma, f) equals the full derivation numerically."""
    polys = model["polys"]
    vals = samples
    M = model["f_M"](vals)
    sig = model["f_sigma"](vals)
    fric = [vals[k] * vals[r] * np.abs(vals[r]) for k, r in (
        ("gamma_phi", "phi_dot"), ("gamma_theta", "theta_dot"), ("gamma_psi", "psi_dot"))]
    gen_vals = dict(zip(("Mx", "My", "Mz"), M, strict=True))
    gen_vals.update(sigma_x=sig[0], sigma_z=sig[1], fp=fric[0], fq=fric[1], fr=fric[2])
    coeffs = model["f_coeffs"](vals)
    got = np.zeros((3, N_SAMPLES))
    names = [str(s) for s in GENERIC_GENS]
    for (row, monom), c in zip(model["coeff_monos"], coeffs, strict=True):
        term = c.copy()
        for name, power in zip(names, monom, strict=True):
            if power:
                term = term * vals.get(name, gen_vals.get(name)) ** power
        got[row] += term
    _assert_close(got, _derived_wdot(model, vals))
    assert len(polys) == 3


# ---------------------------------------------------------------------------------------------
# Code vs derivation
# ---------------------------------------------------------------------------------------------
def test_rotation_matrix_matches_derivation(model, samples):
    R_code = np.array(rotation_matrix(
        jnp.asarray(samples["phi"]), jnp.asarray(samples["theta"]), jnp.asarray(samples["psi"])
    ))
    R_der = model["f_R"](samples).reshape(3, 3, -1)
    _assert_close(R_code, R_der)


def test_allocation_matches_derivation(model, samples):
    """``inputs_from_actuators`` (eq. 31) equals the derived body thrusts and torques."""
    v = _vehicle(samples)
    u = inputs_from_actuators(_act(samples), v)
    _assert_close(_np(u), model["f_u"](samples))


def test_state_derivative_matches_derivation(model, samples):
    """``state_derivative`` equals the first-principles model in all 12 components."""
    got = _np(state_derivative(_state(samples), _act(samples), _vehicle(samples)))
    ref = model["f_xdot"](samples)
    for i, name in enumerate(STATE_NAMES):
        _assert_close(got[i], ref[i], what=f"d/dt {name}")


def test_state_derivative_matches_derivation_without_friction_or_rotors(model, samples):
    """Same check with friction and rotor inertia switched off (isolates the rigid-body part)."""
    zero = np.zeros(N_SAMPLES)
    over = {k: zero for k in ("gamma_x", "gamma_y", "gamma_z", "gamma_phi", "gamma_theta",
                              "gamma_psi", "Jr")}
    vals = _with(samples, **over)
    got = _np(state_derivative(_state(vals), _act(vals), _vehicle(vals)))
    _assert_close(got, model["f_xdot"](vals))


def test_state_space_derivative_matches_derivation(model, samples):
    """``state_space_derivative`` (eq. 37-47 corrected) equals the first-principles model."""
    v = _vehicle(samples)
    u = inputs_from_actuators(_act(samples), v)
    sig = model["f_sigma"](samples)
    got = _np(state_space_derivative(_state(samples), u, jnp.asarray(sig[0]),
                                     jnp.asarray(sig[1]), v))
    ref = model["f_xdot"](samples)
    for i, name in enumerate(STATE_NAMES):
        _assert_close(got[i], ref[i], what=f"d/dt {name}")


def test_coefficients_match_derivation(model, samples):
    """Each monomial coefficient of the derived phi'', theta'', psi'' equals the code's a_i.

    The sign pattern is the one :func:`birotor.dynamics.rotational_drift` and
    :func:`birotor.dynamics.torque_inputs` use; ``My`` stands for ``zc u1 - xc u2``.
    """
    c = coefficients(_vehicle(samples))
    expected = _code_pattern(c)
    derived = _derived_coefficient_table(model, samples)
    assert set(derived) == set(expected)
    for key, val in expected.items():
        _assert_close(np.broadcast_to(np.asarray(val), (N_SAMPLES,)), derived[key],
                      what=str(key))


# monomial keys: (row, name) with row 0 = phi'', 1 = theta'', 2 = psi''
def _derived_coefficient_table(model, vals) -> dict[tuple[int, str], np.ndarray]:
    coeffs = model["f_coeffs"](vals)
    names = [str(s) for s in GENERIC_GENS]
    short = {"phi_dot": "p", "theta_dot": "q", "psi_dot": "r", "sigma_x": "sx", "sigma_z": "sz"}
    table = {}
    for (row, monom), cv in zip(model["coeff_monos"], coeffs, strict=True):
        parts = []
        for name, power in zip(names, monom, strict=True):
            parts += [short.get(name, name)] * power
        table[(row, "*".join(parts))] = cv
    return table


def _code_pattern(c) -> dict[tuple[int, str], object]:
    """Sign pattern of the code's corrected eq. (39)/(46)."""
    return {
        (0, "p*q"): c.a5, (0, "q*r"): -c.a6, (0, "q*sx"): -c.a3, (0, "q*sz"): -c.a4,
        (0, "fp"): -c.a1, (0, "fr"): c.a2, (0, "Mx"): c.a1, (0, "Mz"): -c.a2,
        (1, "r*r"): -c.a8, (1, "p*p"): c.a8, (1, "p*r"): c.a7, (1, "p*sz"): c.a9,
        (1, "r*sx"): -c.a9, (1, "fq"): -c.a10, (1, "My"): c.a10,
        (2, "p*q"): c.a13, (2, "q*r"): -c.a5, (2, "q*sz"): c.a3, (2, "q*sx"): c.a12,
        (2, "fp"): c.a2, (2, "fr"): -c.a11, (2, "Mz"): c.a11, (2, "Mx"): -c.a2,
    }


def _printed_pattern(c) -> dict[tuple[int, str], object]:
    """Sign pattern of the PRINTED eq. (39), (40)-(43) and (46)."""
    return {
        (0, "p*q"): c.a5, (0, "q*r"): -c.a6, (0, "q*sx"): c.a3, (0, "q*sz"): c.a4,
        (0, "fp"): -c.a1, (0, "fr"): c.a2, (0, "Mx"): c.a1, (0, "Mz"): -c.a2,
        (1, "r*r"): -c.a8, (1, "p*p"): c.a8, (1, "p*r"): c.a7, (1, "p*sz"): -c.a9,
        (1, "r*sx"): c.a9, (1, "fq"): -c.a10, (1, "My"): c.a10,
        (2, "p*q"): c.a13, (2, "q*r"): -c.a5, (2, "q*sz"): -c.a3, (2, "q*sx"): -c.a12,
        (2, "fp"): c.a2, (2, "fr"): -c.a11, (2, "Mz"): c.a11, (2, "Mx"): -c.a2,
    }


class _Printed47:
    """The coefficients a1..a13 exactly as printed in eq. (47)."""

    def __init__(self, v):
        Ix, Iy, Iz, Ixz, Jr = v["Ix"], v["Iy"], v["Iz"], v["Ixz"], v["Jr"]
        a = Ix * Iz - Ixz**2
        self.a1 = -Iz / a
        self.a2 = -Ixz / a
        self.a3 = -Ixz * Jr / a
        self.a4 = -Iz * Jr / a
        self.a5 = Ixz * (Ix - Iy - Iz) / a
        self.a6 = -(Ixz**2 + Iz**2 - Iy * Iz) / a
        self.a7 = -(Ix - Iz) / Iy
        self.a8 = Ixz / Iy
        self.a9 = Jr / Iy
        self.a10 = 1.0 / Iy
        self.a11 = -Ix / a
        self.a12 = -Ix * Jr / a
        self.a13 = -(Ix**2 - Iy * Ix + Ixz**2) / a


def _printed_state_space_rot(c, vals, sig, u):
    """phi'', theta'', psi'' from the PRINTED F(X) eq. (39), G eq. (40)-(43), eq. (46).

    The printed friction ``gamma w^2`` is evaluated as ``gamma w |w|`` so that only the
    coefficients are under test.
    """
    p, q, r = vals["phi_dot"], vals["theta_dot"], vals["psi_dot"]
    sx, sz = sig
    u1, u2, u3, u4 = u
    fp = vals["gamma_phi"] * p * np.abs(p)
    fq = vals["gamma_theta"] * q * np.abs(q)
    fr = vals["gamma_psi"] * r * np.abs(r)
    f8 = (c.a5 * p * q - c.a6 * q * r + c.a3 * q * sx + c.a4 * q * sz - c.a1 * fp + c.a2 * fr)
    f10 = (-c.a8 * (r**2 - p**2) + c.a7 * p * r - c.a9 * (p * sz - r * sx) - c.a10 * fq)
    f12 = (c.a13 * p * q - c.a5 * q * r - c.a3 * q * sz - c.a12 * q * sx + c.a2 * fp
           - c.a11 * fr)
    u5 = -c.a2 * u3 + c.a1 * u4
    u6 = c.a11 * u3 - c.a2 * u4
    return np.array([
        f8 + u5,
        f10 + c.a10 * vals["zc"] * u1 - c.a10 * vals["xc"] * u2,
        f12 + u6,
    ])


# ---------------------------------------------------------------------------------------------
# Errata of the printed paper, each backed by a numerical disagreement
# ---------------------------------------------------------------------------------------------
def test_eq1_entry_22(model, samples):
    """Eq. (1) prints entry (2,2) as ``sin psi sin theta sin phi``; the product of the
    elementary rotations gives ``sin psi sin theta sin phi + cos psi cos phi``."""
    f, t, s = sp.symbols("f t s", real=True)
    cf, sf, ct, st, cp, spp = sp.cos(f), sp.sin(f), sp.cos(t), sp.sin(t), sp.cos(s), sp.sin(s)
    printed = sp.Matrix([
        [cp * ct, cp * st * sf - spp * cf, cf * st * cp + sf * spp],
        [spp * ct, spp * st * sf, spp * st * cf - cp * sf],
        [-st, ct * sf, ct * cf],
    ])
    f_printed = sp.lambdify((f, t, s), list(printed), modules="numpy")
    phi, theta, psi = samples["phi"], samples["theta"], samples["psi"]
    P = np.array([np.broadcast_to(e, phi.shape) for e in f_printed(phi, theta, psi)])
    R = model["f_R"](samples)
    diff = R - P
    # only entry (2,2) (flat index 4) differs, by exactly cos(psi) cos(phi)
    mask = np.ones(9, bool)
    mask[4] = False
    assert np.max(np.abs(diff[mask])) < 1e-14
    _assert_close(diff[4], np.cos(psi) * np.cos(phi))
    assert np.min(np.abs(diff[4])) > 0 and np.max(np.abs(diff[4])) > 0.1
    # the printed matrix is not a rotation
    P3 = P.reshape(3, 3, -1)
    gram = np.einsum("kin,kjn->ijn", P3, P3)
    assert np.max(np.abs(gram - np.eye(3)[:, :, None])) > 0.1
    # the code uses the corrected entry
    R_code = np.array(rotation_matrix(jnp.asarray(phi), jnp.asarray(theta), jnp.asarray(psi)))
    _assert_close(R_code[1, 1], R[4])


def test_eq23_gyroscopic_sign(model, samples):
    """The rotor-momentum (gyroscopic) torque on the body is ``-w x h``; eq. (23) writes
    ``+w x h``, and its printed result vector matches neither sign in every component."""
    vals = samples
    w = np.array([vals["phi_dot"], vals["theta_dot"], vals["psi_dot"]])
    h = model["f_h"](vals)
    wxh = np.cross(w, h, axis=0)
    # derived gyroscopic torque: I * (w'(Jr) - w'(Jr = 0))
    dwd = _derived_wdot(model, vals) - _derived_wdot(model, _with(vals, Jr=0.0 * vals["Jr"]))
    M_g = _matvec(_inertia_num(vals), dwd)
    _assert_close(M_g, -wxh, rtol=1e-9)
    assert _rel_err(M_g, +wxh) > 1.0  # the paper's +w x h is the wrong sign
    # the code agrees with -w x h
    v = _vehicle(vals)
    v0 = _vehicle(vals, Jr=np.zeros(N_SAMPLES))
    s, a = _state(vals), _act(vals)
    code = _np(state_derivative(s, a, v))[[7, 9, 11]] - _np(state_derivative(s, a, v0))[[7, 9, 11]]
    _assert_close(_matvec(_inertia_num(vals), code), -wxh, rtol=1e-9)
    # printed result vector [Jr sz q, -Jr (p sz + r sx), Jr sx q]
    sx, sz = model["f_sigma"](vals)
    p, q, r, Jr = vals["phi_dot"], vals["theta_dot"], vals["psi_dot"], vals["Jr"]
    printed = np.array([Jr * sz * q, -Jr * (p * sz + r * sx), Jr * sx * q])
    assert _rel_err(printed, +wxh) > 0.1 and _rel_err(printed, -wxh) > 0.1
    assert _close(printed[0], +wxh[0]) and not _close(printed[0], -wxh[0])  # x: the + sign
    assert _close(printed[2], -wxh[2]) and not _close(printed[2], +wxh[2])  # z: the - sign
    assert not _close(printed[1], wxh[1]) and not _close(printed[1], -wxh[1])  # y: neither
    # in y, the p-term has the sign of +w x h and the r-term that of -w x h
    _assert_close(-Jr * p * sz, wxh[1] - Jr * r * sx)
    _assert_close(-Jr * r * sx, -wxh[1] - Jr * p * sz)


def _printed_eq29_rot(vals, sig, u, gyro: bool, friction_abs: bool):
    """phi'', theta'', psi'' of the PRINTED eq. (29) (gyroscopic terms only if ``gyro``)."""
    Ix, Iy, Iz, Ixz = vals["Ix"], vals["Iy"], vals["Iz"], vals["Ixz"]
    Jr = vals["Jr"] if gyro else 0.0 * vals["Jr"]
    p, q, r = vals["phi_dot"], vals["theta_dot"], vals["psi_dot"]
    gp, gt, gs = vals["gamma_phi"], vals["gamma_theta"], vals["gamma_psi"]
    sx, sz = sig
    u1, u2, u3, u4 = u
    a = Ix * Iz - Ixz**2
    sq = (lambda w: w * np.abs(w)) if friction_abs else (lambda w: w**2)
    phi = ((Jr * q * (Iz * sz + Ixz * sx) - q * p * Ixz * (Ix - Iy + Iz)
            - q * r * (Iz**2 - Iz * Iy + Ixz**2)) / a
           + (Ixz * gs * sq(r) - Iz * gp * sq(p) + Iz * u4 - Ixz * u3) / a)
    theta = (p * r * (Iz - Ix) / Iy - (r**2 - p**2) * Ixz / Iy + Jr / Iy * (r * sx - p * sz)
             + (u1 * vals["zc"] - u2 * vals["xc"]) / Iy - gt / Iy * sq(q))
    psi = ((Jr * q * (Ix * sx + Ixz * sz) + q * r * Ixz * (Ix - Iy + Iz)
            + q * p * (Ix**2 - Ix * Iy + Ixz**2)) / a
           + (Ixz * gp * sq(p) - Ix * gs * sq(r) - (Ixz * u4 - Ix * u3)) / a)
    return np.array([phi, theta, psi])


def test_eq29_gyro_terms(model, samples):
    """In the printed eq. (29) the phi'' and theta'' gyroscopic terms have the opposite sign
    to the derivation; psi'''s agrees.  Everything else in eq. (29) agrees (with the friction
    read as ``gamma w |w|``)."""
    vals = samples
    sig = model["f_sigma"](vals)
    u = model["f_u"](vals)
    derived = _derived_wdot(model, vals)
    derived_nogyro = _derived_wdot(model, _with(vals, Jr=0.0 * vals["Jr"]))
    gyro_derived = derived - derived_nogyro
    gyro_printed = (_printed_eq29_rot(vals, sig, u, gyro=True, friction_abs=True)
                    - _printed_eq29_rot(vals, sig, u, gyro=False, friction_abs=True))
    assert np.all(np.max(np.abs(gyro_derived), axis=1) > 1e-3)  # the terms are not negligible
    _assert_close(gyro_printed[0], -gyro_derived[0], rtol=1e-9)  # phi'': opposite sign
    _assert_close(gyro_printed[1], -gyro_derived[1], rtol=1e-9)  # theta'': opposite sign
    _assert_close(gyro_printed[2], +gyro_derived[2], rtol=1e-9)  # psi'': agrees
    # non-gyroscopic part of eq. (29) agrees with the derivation
    _assert_close(_printed_eq29_rot(vals, sig, u, gyro=False, friction_abs=True), derived_nogyro)
    # hence the full printed eq. (29) does not
    full = _printed_eq29_rot(vals, sig, u, gyro=True, friction_abs=True)
    assert not _close(full[0], derived[0]) and not _close(full[1], derived[1])
    assert _close(full[2], derived[2])


def test_eq26_friction_sign(model, samples):
    """Eq. (26) prints ``M_f = gamma w^2``: for a negative rate it *adds* energy.  The
    derivation (and the code) use ``gamma w |w|``, which always opposes the motion."""
    vals = samples
    neg = vals["phi_dot"] < 0
    assert neg.any()
    p = vals["phi_dot"]
    printed_power = -(vals["gamma_phi"] * p**2) * p  # power of -M_f about x
    assert np.all(printed_power[neg] > 0)
    sig, u = model["f_sigma"](vals), model["f_u"](vals)
    derived = _derived_wdot(model, _with(vals, Jr=0.0 * vals["Jr"]))
    lit = _printed_eq29_rot(vals, sig, u, gyro=False, friction_abs=False)
    assert not _close(lit, derived)


def test_eq47_coefficient_signs(model, samples):
    """With the printed a1..a13 (eq. 47) in the printed F(X) (eq. 39) and eq. (46), the
    state-space form does not reproduce the derived phi'' and psi''; with the corrected
    ``birotor.dynamics.coefficients`` (in the code's state-space form) it does."""
    vals = samples
    v = _vehicle(vals)
    sig = model["f_sigma"](vals)
    u = model["f_u"](vals)
    derived = _derived_wdot(model, vals)
    printed_c = _Printed47(vals)
    ss_printed = _printed_state_space_rot(printed_c, vals, sig, u)
    assert _rel_err(ss_printed[0], derived[0]) > 0.1  # phi''
    assert _rel_err(ss_printed[2], derived[2]) > 0.1  # psi''
    # the corrected coefficients in the code's state-space form reproduce the derivation
    got = _np(state_space_derivative(_state(vals), inputs_from_actuators(_act(vals), v),
                                     jnp.asarray(sig[0]), jnp.asarray(sig[1]), v))
    _assert_close(got[[7, 9, 11]], derived)

    # term by term: which monomials of the printed pattern + printed a_i are wrong
    table = _derived_coefficient_table(model, vals)
    printed = _printed_pattern(printed_c)
    wrong = {k for k, val in printed.items() if not _close(val, table[k])}
    assert wrong == {
        (0, "p*q"), (0, "q*r"), (0, "fp"), (0, "fr"), (0, "Mx"), (0, "Mz"),
        (1, "p*sz"), (1, "r*sx"),
        (2, "p*q"), (2, "q*r"), (2, "fp"), (2, "fr"), (2, "Mx"), (2, "Mz"),
    }
    # a5 is wrong beyond its sign: derived p*q coefficient of phi'' is -Ixz (Ix - Iy + Iz)/a
    assert not _close(-printed_c.a5, table[(0, "p*q")])
    # the corrected a_i in the PRINTED sign pattern of eq. (39) get every non-gyroscopic term
    # right but the sigma terms wrong: eq. (39)'s sigma-term signs go with the printed
    # a3, a4, a12 (rows 8, 12), and row 10's a9 term is wrong either way.
    c = coefficients(v)
    printed_fixed = _printed_pattern(c)
    wrong_fixed = {k for k, val in printed_fixed.items() if not _close(val, table[k])}
    assert wrong_fixed == {(0, "q*sx"), (0, "q*sz"), (1, "p*sz"), (1, "r*sx"),
                           (2, "q*sz"), (2, "q*sx")}
    ss_fixed = _printed_state_space_rot(c, vals, sig, u)
    ss_fixed_nogyro = _printed_state_space_rot(
        coefficients(_vehicle(vals, Jr=np.zeros(N_SAMPLES))), _with(vals, Jr=0 * vals["Jr"]),
        sig, u)
    _assert_close(ss_fixed_nogyro, _derived_wdot(model, _with(vals, Jr=0.0 * vals["Jr"])))
    assert not _close(ss_fixed, derived)


def test_eq39_translational_friction_subscripts(model, samples):
    """Eq. (39) prints ``gamma_x`` in the y and z rows; eq. (17) (and the derivation) use
    ``gamma_y`` and ``gamma_z``."""
    vals = samples
    ref = model["f_xdot"](vals)
    R = model["f_R"](vals).reshape(3, 3, -1)
    u = model["f_u"](vals)
    thrust = R[:, 0] * u[0] + R[:, 2] * u[1]
    m = vals["m"]
    printed_y = thrust[1] / m - vals["gamma_x"] / m * vals["y_dot"]
    printed_z = thrust[2] / m - vals["g"] - vals["gamma_x"] / m * vals["z_dot"]
    assert not _close(printed_y, ref[3]) and not _close(printed_z, ref[5])
    _assert_close(thrust[1] / m - vals["gamma_y"] / m * vals["y_dot"], ref[3])
    _assert_close(thrust[2] / m - vals["g"] - vals["gamma_z"] / m * vals["z_dot"], ref[5])


def test_eq21_rotor_height_sign():
    """With the rotors at ``(xc, +-l, -zc)`` as printed in eq. (21), ``M_y = -zc u1 - xc u2``,
    contradicting eq. (22) ``M_y = zc u1 - xc u2``; with ``+zc`` it agrees."""
    b, xc, l, zc = PS["b"], PS["xc"], PS["l"], PS["zc"]
    ez = sp.Matrix([0, 0, 1])
    F1 = b * W1**2 * sp.rot_ccw_axis2(T1) * ez
    F2 = b * W2**2 * sp.rot_ccw_axis2(T2) * ez
    u1, u2 = (F1 + F2)[0], (F1 + F2)[2]

    def my(height):
        return (sp.Matrix([xc, l, height]).cross(F1) + sp.Matrix([xc, -l, height]).cross(F2))[1]

    my_printed, my_plus = my(-zc), my(zc)
    assert sp.simplify(my_printed - (-zc * u1 - xc * u2)) == 0
    assert sp.simplify(my_plus - (zc * u1 - xc * u2)) == 0
    # numerically: the printed geometry contradicts eq. (22)
    rng = np.random.default_rng(7)
    syms = (b, xc, l, zc, W1, W2, T1, T2)
    f = sp.lambdify(syms, [my_printed, my_plus, zc * u1 - xc * u2], modules="numpy")
    args = (rng.uniform(5e-6, 2e-5, 50), rng.uniform(-0.05, 0.05, 50), rng.uniform(0.1, 0.4, 50),
            rng.uniform(0.02, 0.2, 50), rng.uniform(200, 800, 50), rng.uniform(200, 800, 50),
            rng.uniform(-0.7, 0.7, 50), rng.uniform(-0.7, 0.7, 50))
    printed, plus, eq22 = (np.asarray(a) for a in f(*args))
    assert _rel_err(printed, eq22) > 0.1
    _assert_close(plus, eq22)
