"""Vehicle loading: Table 1, eq. (12)/(19), and every kind of bad vehicle file."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from importlib import resources

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from birotor.config import ConfigError
from birotor.vehicle import load_vehicle, paper_vehicle

TABLE1 = resources.files("birotor").joinpath("data", "paper_table1.toml").read_text()


def test_table1_values(vehicle):
    assert vehicle.m == 5.549 and vehicle.l == 0.782 and vehicle.Ixz == -2.173e-3
    assert vehicle.gamma_x == 0.0 and math.isinf(vehicle.omega_max)


def test_eq12_eq19_table1_coefficients_agree():
    """b = cT rho A R^2 (eq. 12), d = cD rho A R^3 (eq. 19, E8) against Table 1's b and d."""
    data = tomllib.loads(TABLE1)
    b = data["cT"] * data["rho"] * data["A"] * data["R"] ** 2
    d = data["cD"] * data["rho"] * data["A"] * data["R"] ** 3
    assert abs(b - data["b"]) / b < 1e-3 and data["b"] == 1.417e-4
    assert abs(d - data["d"]) / d < 1e-3 and data["d"] == 2.062e-6
    # the printed eq. (19), 'b = cD rho A R^3', would give a thrust coefficient 70x too small
    assert data["b"] / d > 50


def test_b_d_derived_when_omitted(tmp_path):
    text = "\n".join(line for line in TABLE1.splitlines() if not line.startswith(("b =", "d =")))
    p = tmp_path / "v.toml"
    p.write_text(text)
    v = load_vehicle(p)
    assert v.b == pytest.approx(1.417e-4, rel=1e-3)
    assert v.d == pytest.approx(2.062e-6, rel=1e-3)


def test_hover_pitch_from_com_offset(vehicle):
    assert vehicle.hover_pitch == pytest.approx(-math.atan(7.578e-3 / 3.039e-2))


@pytest.mark.parametrize(("xc", "zc"), [(7.578e-3, 3.039e-2), (-7.578e-3, 3.039e-2),
                                        (7.578e-3, -3.039e-2), (-7.578e-3, -3.039e-2)])
def test_hover_pitch_and_tilt_for_every_sign_of_the_com_offset(vehicle, xc, zc):
    """Hover: ``tan(tilt) = u1/u2 = xc/zc`` (eq. 22: no pitch torque) and ``theta = -tilt`` (no
    horizontal force, eq. 17), inside (-pi/2, pi/2) whatever the signs of ``xc`` and ``zc``."""
    v = dataclasses.replace(vehicle, xc=xc, zc=zc)
    assert float(v.hover_tilt) == pytest.approx(math.atan(xc / zc), rel=1e-14)
    assert float(v.hover_pitch) == pytest.approx(-math.atan(xc / zc), rel=1e-14)


def _variant(tmp_path, replace: dict[str, str | None], extra: str = ""):
    lines = []
    for line in TABLE1.splitlines():
        key = line.split("=")[0].strip() if "=" in line else None
        if key in replace:
            if replace[key] is not None:
                lines.append(f"{key} = {replace[key]}")
        else:
            lines.append(line)
    p = tmp_path / "bad.toml"
    p.write_text("\n".join(lines) + "\n" + extra)
    return p


@pytest.mark.parametrize(
    "replace, extra, match",
    [
        ({}, "mas = 3.0", r"unknown key 'mas' \(did you mean 'm'\?\)"),
        ({}, "Ixx = 3.0", r"unknown key 'Ixx' \(did you mean 'Ix'"),
        ({"m": '"heavy"'}, "", r"'m' must be a number, got 'heavy'"),
        ({"m": "true"}, "", r"'m' must be a number"),
        ({"m": "nan"}, "", r"'m' must be finite"),
        ({"Iy": "inf"}, "", r"'Iy' must be finite"),
        ({"m": "-5.549"}, "", r"'m' must be in \[0.0001, 100000\], got -5.549 \(a mass is positive"),
        ({"l": "0.0"}, "", r"'l' must be in \[0.001, 100\]"),
        ({"l": "5e-324"}, "", r"'l' must be in \[0.001, 100\], got 5e-324"),
        ({"l": "0.01"}, "", r"'l' must be at least 0.1 x size = 0.017704, got 0.01"),
        ({"cD": "4.6e-297"}, "", r"'cD' must be at least 0.01 x cT\^1.5 / sqrt\(2\) = 2.27841e-06"),
        ({"R": "1e-300"}, "", r"'R' must be in \[0.001, 100\]"),
        ({"Ix": "0.0"}, "", r"'Ix' must be in \(0, "),
        ({"Ixz": "1.2"}, "", r"not positive definite"),
        ({"gamma_x": "-1.0"}, "", r"'gamma_x' must be in \[0, "),
        ({"b": "2.0e-4"}, "", r"'b' = 0.0002 disagrees with eq. \(12\) .*: to set 'b' yourself, "
         r"remove the keys cT, cD, rho, A, R"),
        ({"d": "5.0e-6"}, "", r"'d' = 5e-06 disagrees with eq. \(19\)"),
        ({"rho": None}, "", r"aerodynamic data incomplete, missing rho"),
        ({"m": None}, "", r"missing key\(s\) 'm'"),
        ({}, "omega_max = -1.0", r"'omega_max' must be in \(0, 100000\] or inf"),
        ({}, "omega_min = 500.0\nomega_max = 400.0", r"'omega_max' .* must exceed 'omega_min'"),
        ({}, "omega_max = 300.0", r"cannot hover the vehicle: hover speed .* 438.18"),
        ({}, "omega_min = 500.0", r"cannot hover the vehicle: hover speed"),
        ({}, "tilt_max = 0.1", r"hover tilt .* exceeds 'tilt_max'"),
        ({"Iy": "3.0"}, "", r"triangle inequality"),
        ({"Ix": "1e400"}, "", r"'Ix' must be finite"),
        ({"Ix": "1" + "0" * 400}, "", r"'Ix' is too large for a float"),
        ({"Ix": "1" + "0" * 5000}, "", r"invalid value"),
        ({}, "tilt_max = 0.0", r"'tilt_max' must be in \(0, 3.14159\]"),
    ],
)
def test_bad_vehicle_file(tmp_path, replace, extra, match):
    p = _variant(tmp_path, replace, extra)
    with pytest.raises(ConfigError, match=match) as exc:
        load_vehicle(p)
    msg = str(exc.value)
    assert "\n" not in msg and str(p) in msg


def test_set_of_a_subnormal_length_or_coefficient_is_refused():
    """The trial's ``--set vehicle.l=5e-324`` and ``vehicle.cD=4.6e-297`` flew with exit 0."""
    from birotor.config import parse_set
    from birotor.experiment import resolve

    for item, match in (("vehicle.l=5e-324", "'l' must be in"),
                        ("vehicle.cD=4.6e-297", "'cD' must be at least"),
                        ("vehicle.d=1e-300", "'d' must be at least 0.0001 x thrust_moment")):
        with pytest.raises(ConfigError, match=match):
            resolve(parse_set([item]), source="--set")


@settings(max_examples=60, deadline=None)
@given(m=st.floats(-4, 5).map(lambda e: 10.0**e), l=st.floats(-3, 2).map(lambda e: 10.0**e))
def test_arm_bound_is_relative_to_the_size_of_the_mass(vehicle, m, l):
    """A vehicle is refused exactly when its rotor arm is shorter than a tenth of the side of a
    cube of water of its mass (or leaves [1 mm, 100 m]); the other rules are kept satisfied."""
    from birotor.vehicle import ARM_MIN_FRACTION, WATER_DENSITY

    floor = ARM_MIN_FRACTION * (m / WATER_DENSITY) ** (1 / 3)
    k = m / vehicle.m  # rotor coefficients and inertias scaled with the mass: it hovers, a valid body
    kw = {"m": m, "l": l, "b": vehicle.b * k, "d": vehicle.d * k, "Ix": vehicle.Ix * k,
          "Iy": vehicle.Iy * k, "Iz": vehicle.Iz * k, "Ixz": vehicle.Ixz * k}
    try:
        dataclasses.replace(vehicle, **kw)
    except ConfigError as exc:
        assert l < floor, str(exc)
        assert "'l' must be at least" in str(exc) and "\n" not in str(exc)
    else:
        assert l >= floor


@settings(max_examples=60, deadline=None)
@given(ratio=st.floats(-8, 2).map(lambda e: 10.0**e))
def test_drag_bound_is_relative_to_the_thrust_moment(vehicle, ratio):
    """``d`` is refused exactly when below 1e-4 of ``b l`` (Table 1: 0.019)."""
    d = ratio * vehicle.b * vehicle.l
    try:
        dataclasses.replace(vehicle, d=d)
    except ConfigError as exc:
        assert ratio < 1e-4 or d > 1e4, str(exc)
    else:
        assert ratio >= 1e-4 * (1 - 1e-12)


def test_bad_toml_and_missing_file(tmp_path):
    p = tmp_path / "x.toml"
    p.write_text("m = = 3\n")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_vehicle(p)
    with pytest.raises(ConfigError, match="file not found"):
        load_vehicle(tmp_path / "nope.toml")


def test_limits_accept_inf(tmp_path):
    p = _variant(tmp_path, {}, "omega_max = inf\ntilt_max = 0.5")
    v = load_vehicle(p)
    assert math.isinf(v.omega_max) and v.tilt_max == 0.5


def test_paper_vehicle_is_hashable_and_frozen():
    v = paper_vehicle()
    hash(v)
    with pytest.raises(AttributeError):
        v.m = 3.0  # type: ignore[misc]


def test_example_vehicle_comments_state_the_ranges_the_code_checks():
    """Every ``LOW <= key <= HIGH`` written in the example vehicle file's comments is the bound
    the code checks (:func:`birotor.config.field_bound`), so a user editing it reads the truth."""
    import re
    from pathlib import Path

    import birotor
    from birotor.config import field_bound
    from birotor.vehicle import _AERO_BOUNDS, Vehicle

    text = (Path(birotor.__file__).parent / "data" / "example_vehicle.toml").read_text()
    num = r"(-?[0-9.]+(?:e[+-]?[0-9]+)?|inf)"
    pat = re.compile(rf"{num}\s*(<=|<)\s*([A-Za-z_]+)\s*(<=|<)\s*{num}")
    seen = 0
    for line in text.splitlines():
        for lo, op_lo, key, op_hi, hi in pat.findall(line.partition("#")[2]):
            # the key named in the range, else the line's own (gamma of gamma_x, k of rotor_drag)
            own = line.partition("=")[0].strip()
            b = (field_bound(Vehicle, key) or _AERO_BOUNDS.get(key) or field_bound(Vehicle, own)
                 or _AERO_BOUNDS.get(own))
            assert b is not None, (key, line)
            want_lo = b.gt if op_lo == "<" else b.ge
            want_hi = b.lt if op_hi == "<" else b.le
            assert want_lo is not None and float(lo) == want_lo, (key, line, b)
            assert want_hi is not None and float(hi) == want_hi, (key, line, b)
            seen += 1
    assert seen >= 15
