"""Parameter uncertainty: distributions of vehicle parameters, read strictly from TOML, and the
per-run draws.

An uncertainty file has one table per uncertain parameter of :class:`~birotor.vehicle.Vehicle`,
under ``[parameters]``::

    [parameters.m]           # the mass: normal around the nominal value, truncated
    dist = "normal"
    rel_std = 0.05           # or std = 0.06 (kg); mean defaults to the nominal value
    min = 1.0                # optional bounds (the distribution truncated to [min, max])

    [parameters.b]
    dist = "lognormal"
    sigma = 0.1              # standard deviation of ln(b); median defaults to the nominal

    [parameters.xc]
    dist = "uniform"
    low = -0.01              # or rel = 0.2: nominal * (1 - 0.2) to nominal * (1 + 0.2)
    high = 0.01

Distributions (``x`` the parameter, ``x0`` its nominal value):

* ``normal``: ``x = mean + std z``, ``z ~ N(0, 1)``; ``mean`` (default ``x0``); ``std`` or
  ``rel_std`` (``std = rel_std |mean|``), ``>= 0``.
* ``uniform``: ``x ~ U(low, high)``; ``low`` and ``high``, or ``rel`` (``x0 (1 -+ rel)``).
* ``lognormal``: ``ln x ~ N(ln median, sigma^2)``; ``median`` (default ``x0``, > 0), ``sigma >= 0``.

Bounds ``min``/``max`` truncate the distribution: a value outside is drawn again (rejection).
Every key is checked before anything runs: an unknown parameter or key, a negative standard
deviation, reversed bounds, bounds that exclude the whole distribution are one-line errors naming
the file and the key.

**Randomness.** Run ``i`` of a study with seed ``s`` draws from
``numpy.random.default_rng(SeedSequence(s, spawn_key=(i,)))`` (:func:`birotor.noise.draw_generator`), which is
``SeedSequence(s).spawn(n)[i]`` without spawning the others: a run's draw does not depend on the
number of runs, the chunking or the workers.  The parameters are drawn in the order of the
fields of :class:`~birotor.vehicle.Vehicle`.  A drawn vehicle is checked like a vehicle file (a
mass, an inertia that no rigid body has, a vehicle that cannot hover): one that fails is not
flown, and its run is recorded with status ``invalid`` and the reason.

**Actuators.** The numbers of the run's ``[actuators]`` model (``motor_tau``, ``servo_tau``,
``servo_wn``, ``servo_zeta``, ``tilt_rate_max``) can be drawn the same way, after the vehicle's.
The nominal model fixes the structure, so a number can be drawn only where it acts: ``motor_tau``
when the nominal motor lags (``motor_tau > 0``), ``servo_tau`` with ``servo = "first"``,
``servo_wn`` and ``servo_zeta`` with ``servo = "second"``, ``tilt_rate_max`` when it is finite.
A drawn model outside the model's ranges, or one that would change the structure (a ``motor_tau``
of 0), is an ``invalid`` run.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from pathlib import Path
from typing import Any

import numpy as np

from birotor.actuators import IDEAL, PARAM_NAMES, ActuatorModel
from birotor.config import (
    ConfigError,
    check_float,
    field_bound,
    file_label,
    load_toml,
    shorten,
    suggest,
)
from birotor.noise import draw_generator
from birotor.vehicle import Vehicle

#: The vehicle's parameters that can be uncertain (every number of a vehicle).
VEHICLE_PARAMETERS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Vehicle) if f.name != "name")
#: The actuator model's numbers that can be uncertain (where the nominal structure uses them).
ACTUATOR_PARAMETERS: tuple[str, ...] = PARAM_NAMES
PARAMETERS: tuple[str, ...] = VEHICLE_PARAMETERS + ACTUATOR_PARAMETERS
DISTRIBUTIONS = ("normal", "uniform", "lognormal")
_KEYS = {
    "normal": ("dist", "mean", "std", "rel_std", "min", "max"),
    "uniform": ("dist", "low", "high", "rel", "min", "max"),
    "lognormal": ("dist", "median", "sigma", "min", "max"),
}
#: Draws of one value tried before a run is given up as ``invalid`` (bounds that keep almost
#: none of the distribution).
MAX_TRIES = 1000


@dataclasses.dataclass(frozen=True)
class Distribution:
    """One parameter's distribution (resolved: every number explicit).  Built in Python it is
    checked as the table of a file is (the rules that need no nominal vehicle)."""

    param: str
    dist: str
    a: float  # normal: mean; uniform: low; lognormal: median
    b: float  # normal: std; uniform: high; lognormal: sigma
    lo: float = -math.inf  # truncation bounds (either may be infinite)
    hi: float = math.inf

    def __post_init__(self) -> None:
        src = "Distribution"
        if self.param not in PARAMETERS:
            raise ConfigError(f"{src}: 'param' must be a vehicle or actuator parameter, got "
                              f"{shorten(self.param)}{suggest(self.param, PARAMETERS)}")
        if self.dist not in DISTRIBUTIONS:
            raise ConfigError(f"{src}: 'dist' must be one of {', '.join(DISTRIBUTIONS)}, got "
                              f"{shorten(self.dist)}")
        for k in ("a", "b"):
            object.__setattr__(self, k, check_float(k, getattr(self, k), src))
        for k in ("lo", "hi"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or math.isnan(v):
                raise ConfigError(f"{src}: '{k}' must be a number (or +-inf), got {shorten(v)}")
            object.__setattr__(self, k, float(v))
        if not self.lo < self.hi:
            raise ConfigError(f"{src}: 'lo' ({self.lo:g}) must be below 'hi' ({self.hi:g})")
        if self.dist == "normal" and not self.b >= 0:
            raise ConfigError(f"{src}: a normal distribution's std 'b' must be >= 0, got {self.b:g}")
        if self.dist == "uniform" and not self.a <= self.b:
            raise ConfigError(f"{src}: a uniform distribution's low 'a' ({self.a:g}) must not exceed "
                              f"its high 'b' ({self.b:g})")
        if self.dist == "lognormal" and not (self.a > 0 and 0 <= self.b <= 10):
            raise ConfigError(f"{src}: a lognormal distribution needs a median 'a' > 0 and a sigma "
                              f"'b' in [0, 10], got {self.a:g} and {self.b:g}")

    def draw(self, rng: np.random.Generator) -> float:
        """One value (NaN if :data:`MAX_TRIES` draws all fell outside the bounds)."""
        for _ in range(MAX_TRIES):
            if self.dist == "normal":
                x = self.a + self.b * rng.standard_normal()
            elif self.dist == "uniform":
                x = self.a + (self.b - self.a) * rng.random()
            else:
                x = self.a * math.exp(self.b * rng.standard_normal())
            if self.lo <= x <= self.hi:
                return float(x)
        return math.nan

    def to_dict(self) -> dict[str, Any]:
        names = {"normal": ("mean", "std"), "uniform": ("low", "high"), "lognormal": ("median", "sigma")}
        k1, k2 = names[self.dist]
        out: dict[str, Any] = {"dist": self.dist, k1: self.a, k2: self.b}
        if self.lo > -math.inf:
            out["min"] = self.lo
        if self.hi < math.inf:
            out["max"] = self.hi
        return out


@dataclasses.dataclass(frozen=True)
class Uncertainty:
    """The uncertain parameters of a study (in the order of :data:`PARAMETERS`) and where they
    were read from."""

    dists: tuple[Distribution, ...]
    source: str = "no uncertainty"

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(d.param for d in self.dists)

    def to_dict(self) -> dict[str, Any]:
        return {"source": self.source, "parameters": {d.param: d.to_dict() for d in self.dists}}

    def draw(self, seed: int, index: int) -> dict[str, float]:
        """The drawn values of run ``index`` (see the module's notes on randomness)."""
        rng = draw_generator(seed, index)
        return {d.param: d.draw(rng) for d in self.dists}

    @property
    def draws_actuators(self) -> bool:
        return any(n in ACTUATOR_PARAMETERS for n in self.names)

    def vehicle(self, nominal: Vehicle, values: dict[str, float]) -> tuple[Vehicle | None, str]:
        """The vehicle of drawn ``values``, or ``(None, reason)`` if it is not a valid vehicle
        (or a drawn number is missing)."""
        bad = [k for k, v in values.items() if not math.isfinite(v)]
        if bad:
            return None, (f"no value of {', '.join(bad)} within its bounds in {MAX_TRIES} draws "
                          "(the bounds keep almost none of the distribution)")
        try:
            return dataclasses.replace(nominal, **{k: v for k, v in values.items()
                                                   if k in VEHICLE_PARAMETERS}), ""
        except ConfigError as exc:
            return None, f"the drawn vehicle is not valid: {exc}"

    def actuators(self, nominal: ActuatorModel, values: dict[str, float]
                  ) -> tuple[ActuatorModel | None, str]:
        """The actuator model of drawn ``values`` (the nominal where none is drawn), or
        ``(None, reason)`` if it is not valid or would change the nominal structure."""
        drawn = {k: v for k, v in values.items() if k in ACTUATOR_PARAMETERS}
        if not drawn:
            return nominal, ""
        try:
            m = dataclasses.replace(nominal, **drawn)
        except ConfigError as exc:
            return None, f"the drawn actuators are not valid: {exc}"
        for k in drawn:  # the structure a drawn number needs must survive its draw (_NEEDS)
            what, ok = _NEEDS[k]
            if not ok(m):
                return None, f"the drawn actuators are not valid: {k} = {drawn[k]:g} leaves {what}"
        return m, ""


def _number(table: dict[str, Any], key: str, where: str) -> float | None:
    if key not in table:
        return None
    return check_float(key, table[key], where)


def _distribution(name: str, table: Any, nominal: Vehicle | ActuatorModel, where: str) -> Distribution:
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: must be a table (dist = ..., ...), got {shorten(table)}")
    dist = table.get("dist")
    if dist not in DISTRIBUTIONS:
        hint = suggest(dist, DISTRIBUTIONS) if isinstance(dist, str) else ""
        raise ConfigError(f"{where}: 'dist' must be one of {', '.join(DISTRIBUTIONS)}, got "
                          f"{shorten(dist)}{hint}")
    for k in table:
        if k not in _KEYS[dist]:
            raise ConfigError(f"{where}: unknown key {shorten(k)} for a {dist} distribution"
                              f"{suggest(k, _KEYS[dist])} (keys: {', '.join(_KEYS[dist])})")
    x0 = float(getattr(nominal, name))
    if name in ACTUATOR_PARAMETERS:
        _check_actuator_structure(name, nominal, where)
    if not math.isfinite(x0):
        raise ConfigError(f"{where}: the nominal value of '{name}' is {x0}: an unlimited "
                          "parameter cannot be drawn")
    lo = _number(table, "min", where)
    hi = _number(table, "max", where)
    lo = -math.inf if lo is None else lo
    hi = math.inf if hi is None else hi
    if not lo < hi:
        raise ConfigError(f"{where}: 'min' ({lo:g}) must be below 'max' ({hi:g})")
    if dist == "normal":
        mean = _number(table, "mean", where)
        mean = x0 if mean is None else mean
        std, rel = _number(table, "std", where), _number(table, "rel_std", where)
        if (std is None) == (rel is None):
            raise ConfigError(f"{where}: give one of 'std' and 'rel_std'")
        for k, v in (("std", std), ("rel_std", rel)):
            if v is not None and v < 0:
                raise ConfigError(f"{where}: '{k}' must be >= 0, got {v:g}")
        std = std if std is not None else rel * abs(mean)  # type: ignore[operator]
        a, b = mean, std
        support = (mean - 8 * std, mean + 8 * std)  # beyond 8 sigma: probability < 1e-15
    elif dist == "uniform":
        low, high, rel = (_number(table, k, where) for k in ("low", "high", "rel"))
        if rel is not None:
            if low is not None or high is not None:
                raise ConfigError(f"{where}: give 'low' and 'high', or 'rel', not both")
            if rel < 0:
                raise ConfigError(f"{where}: 'rel' must be >= 0, got {rel:g}")
            low, high = x0 - rel * abs(x0), x0 + rel * abs(x0)
        if low is None or high is None:
            raise ConfigError(f"{where}: a uniform distribution needs 'low' and 'high' (or 'rel')")
        if not low <= high:
            raise ConfigError(f"{where}: 'low' ({low:g}) must not exceed 'high' ({high:g})")
        a, b = low, high
        support = (low, high)
    else:
        median = _number(table, "median", where)
        median = x0 if median is None else median
        if not median > 0:
            raise ConfigError(f"{where}: a lognormal distribution needs a positive 'median' (the "
                              f"nominal value by default), got {median:g}")
        sigma = _number(table, "sigma", where)
        if sigma is None or sigma < 0:
            raise ConfigError(f"{where}: 'sigma' (the standard deviation of the logarithm) must "
                              f"be given and >= 0, got {shorten(table.get('sigma'))}")
        if sigma > 10:
            raise ConfigError(f"{where}: 'sigma' must be at most 10 (a factor e^10 per standard "
                              f"deviation), got {sigma:g}")
        a, b = median, sigma
        support = (median * math.exp(-8 * sigma), median * math.exp(8 * sigma))
    if support[1] < lo or support[0] > hi:
        raise ConfigError(f"{where}: the bounds [{lo:g}, {hi:g}] exclude the distribution "
                          f"(it lies within [{support[0]:.6g}, {support[1]:.6g}])")
    _check_reaches_valid(name, (max(lo, support[0]), min(hi, support[1])), nominal, where)
    # (a draw outside the parameter's own range of values is recorded as an invalid run)
    return Distribution(name, dist, float(a), float(b), float(lo), float(hi))


def _check_reaches_valid(name: str, draws: tuple[float, float], nominal: Vehicle | ActuatorModel,
                         where: str) -> None:
    """Refuse a distribution whose draws (within ``draws``, its support cut by ``min``/``max``)
    all lie outside the declared range of the parameter: every run would be invalid."""
    bound = field_bound(type(nominal), name)
    if bound is None or bound.choices is not None:
        return
    a, b = draws
    low = bound.gt if bound.gt is not None else bound.ge
    high = bound.lt if bound.lt is not None else bound.le
    below = low is not None and (b < low or (b == low and bound.gt is not None))
    above = high is not None and (a > high or (a == high and bound.lt is not None))
    if below or above:
        raise ConfigError(f"{where}: the distribution lies wholly outside the valid values of "
                          f"'{name}' ({bound.describe()}" + (f": {bound.why}" if bound.why else "")
                          + f"): its draws fall within [{a:.6g}, {b:.6g}], so every run would be invalid")


#: Where each actuator number acts (the nominal model's structure it needs).
_NEEDS = {"motor_tau": ("a lagging motor, motor_tau > 0", lambda m: m.motor_tau > 0),
          "servo_tau": ('servo = "first"', lambda m: m.servo == "first"),
          "servo_wn": ('servo = "second"', lambda m: m.servo == "second"),
          "servo_zeta": ('servo = "second"', lambda m: m.servo == "second"),
          "tilt_rate_max": ("a finite tilt_rate_max", lambda m: math.isfinite(m.tilt_rate_max))}


def _check_actuator_structure(name: str, nominal: ActuatorModel, where: str) -> None:
    what, ok = _NEEDS[name]
    if not ok(nominal):
        raise ConfigError(f"{where}: '{name}' can be drawn only when the run's [actuators] has {what} "
                          f"(the nominal model fixes the structure)")


def uncertainty_from_mapping(data: Any, nominal: Vehicle, source: str,
                             actuators: ActuatorModel = IDEAL) -> Uncertainty:
    """An :class:`Uncertainty` from a parsed TOML mapping (strict); ``nominal`` and ``actuators``
    (the run's ``[actuators]``) give the nominal values."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: an uncertainty file must be a table, got {shorten(data)}")
    for k in data:
        if k != "parameters":
            raise ConfigError(f"{source}: unknown table {shorten(k)}{suggest(k, ['parameters'])} "
                              "(an uncertainty file has [parameters.<name>] tables)")
    params = data.get("parameters", {})
    if not isinstance(params, dict):
        raise ConfigError(f"{source}: 'parameters' must be a table, got {shorten(params)}")
    for k in params:
        if k not in PARAMETERS:
            raise ConfigError(f"{source}: unknown vehicle or actuator parameter {shorten(k)}"
                              f"{suggest(k, PARAMETERS)}")
    dists = tuple(_distribution(k, params[k], actuators if k in ACTUATOR_PARAMETERS else nominal,
                                f"{source} [parameters.{k}]")
                  for k in PARAMETERS if k in params)
    return Uncertainty(dists, source)


def load_uncertainty(path: str | Path, nominal: Vehicle, actuators: ActuatorModel = IDEAL) -> Uncertainty:
    """Read an uncertainty TOML file (see the module's docstring)."""
    data = load_toml(path)
    return uncertainty_from_mapping(data, nominal, file_label(path), actuators)


#: No uncertainty: every run flies the nominal vehicle.
NONE = Uncertainty(())

__all__ = ["ACTUATOR_PARAMETERS", "DISTRIBUTIONS", "MAX_TRIES", "NONE", "PARAMETERS", "VEHICLE_PARAMETERS",
           "Distribution", "Uncertainty",
           "load_uncertainty", "uncertainty_from_mapping"]
