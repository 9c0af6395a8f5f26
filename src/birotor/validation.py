"""Validation of the paper's model against an exact rigid body and MuJoCo (``birotor validate``).

The paper validated its model by co-simulating its controller with an ADAMS multibody model
(section 5.1-5.2, eq. 89, Fig. 7-9).  Here the independent engines are the exact rigid-body
plant (:class:`~birotor.plants.RigidPlant`, quaternion attitude, body rates) and MuJoCo
(:class:`~birotor.plants.mujoco_plant.MujocoPlant`, a model generated from the vehicle):

* :func:`cosim`: the co-simulation scenario of section 5.2, CBFL with the gains of Table 3 on
  the circle of eq. (89), flown against each plant at the origin, at rest, from the level start
  (the paper's) or from the hover trim of the vehicle on that plant (:data:`STARTS`);
* :func:`agreement`: max and RMS difference of position and of each Euler angle, plant against
  plant, over the time both runs flew;
* :func:`open_loop`: the same input sequence from hover on the three plants, for manoeuvres of
  growing amplitude; the paper's model takes the Euler rates for the body rates (eq. 9), so
  its error grows with the attitude rates; :func:`threshold` finds the amplitude at which it
  passes 1 cm and 1 degree;
* :func:`validate`: all of it, with figures (:func:`save_cosim_figures`,
  :func:`save_open_loop_figure`, drawn with :mod:`birotor.figures`) and tables, into an output
  folder.
"""

from __future__ import annotations

import dataclasses
import math
import re
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from birotor.conventions import Actuators, StateIndex
from birotor.plants import PLANT_NAMES, make_plant
from birotor.vehicle import Vehicle

#: Euler angle columns of the 12-state (eq. 36 order).
EULER = (StateIndex.PHI, StateIndex.THETA, StateIndex.PSI)
POSITION = (StateIndex.X, StateIndex.Y, StateIndex.Z)
#: Pairs compared in the agreement table.
PAIRS = (("paper", "rigid"), ("paper", "mujoco"), ("rigid", "mujoco"))
#: Default amplitudes of the open-loop study (relative rotor-speed and absolute tilt, rad).
AMPLITUDES = tuple(float(a) for a in np.geomspace(1e-4, 0.3, 13))
#: The starts of the co-simulation (``[initial] start``): the paper's level start at rest, and the
#: hover trim of the vehicle on each plant (Table 1's vehicle hovers pitched by -14 deg, so the
#: level start is not an equilibrium of it).
STARTS = ("rest-level", "trim")
#: The co-simulation cases of :func:`validate`, by suffix of the case name: suffix -> (vehicle:
#: "table1" (the vehicle given) or "level" (its level-hover variant), start).  The level-hover
#: vehicle (``xc = 0``) trims level, so its trim start is its level start.
CASE_KINDS: dict[str, tuple[str, str]] = {
    "": ("table1", "rest-level"),
    "-trim": ("table1", "trim"),
    "-level-hover": ("level", "rest-level"),
}
#: The scenario of the paper's co-simulation (section 5.2): CBFL, Table 3 gains (the CBFL
#: defaults), the circle of eq. (89) at 3 m; ``birotor validate --config/--controller/
#: --trajectory/--waypoints`` replaces it.
DEFAULT_SCENARIO: dict[str, Any] = {"controller": {"name": "cbfl"},
                                    "trajectory": {"kind": "circle", "height": 3.0}}
#: Progress steps of :func:`validate`: per case, a run per plant and the figures; the open loop
#: per plant.
STEPS = len(CASE_KINDS) * (len(PLANT_NAMES) + 1) + len(PLANT_NAMES)
#: Error limits whose crossing the open-loop study reports.
LIMITS = {"position": 0.01, "angle": math.radians(1.0)}


def slug(text: str) -> str:
    """``text`` as a file-name part: lower case, runs of other characters as one ``-``."""
    return re.sub(r"[^a-z0-9]+", "-", str(text).lower()).strip("-")[:40] or "vehicle"


def scenario_name(scenario: dict[str, Any] | None) -> str:
    """``"cbfl-circle"``: the controller and the path of a scenario (:data:`DEFAULT_SCENARIO`)."""
    sc = DEFAULT_SCENARIO if scenario is None else scenario
    ctrl = sc.get("controller", {}).get("name", "cbfl")
    traj = sc.get("trajectory", {})
    kind = traj.get("kind", "paraboloid") if traj else "paraboloid"
    if kind == "waypoints" and traj.get("file"):
        kind = Path(str(traj["file"])).stem
    return f"{slug(ctrl)}-{slug(kind)}"


def case_names(vehicle_name: str, scenario: dict[str, Any] | None = None) -> dict[str, tuple[str, str]]:
    """The cases of a validation of ``vehicle_name`` on ``scenario``: name -> (vehicle, start)
    (:data:`CASE_KINDS`), named ``<vehicle>-<controller>-<path>[-trim|-level-hover]``."""
    base = f"{slug(vehicle_name)}-{scenario_name(scenario)}"
    return {base + suffix: kind for suffix, kind in CASE_KINDS.items()}


def cosim_spec(vehicle: Vehicle | None = None, plant: str = "paper", duration: float = 50.0,
               log_every: int = 10, name: str = "validate", start: str = "rest-level",
               scenario: dict[str, Any] | None = None) -> Any:
    """The resolved run of the co-simulation: ``scenario`` (run-config sections without
    ``[plant]`` and ``[initial]``; default :data:`DEFAULT_SCENARIO`, section 5.2: CBFL, Table 3
    gains, circle of eq. (89) at 3 m) on ``plant``, at rest at the origin, 1 kHz; ``start`` is
    ``[initial] start``: ``"rest-level"`` (the paper's) or ``"trim"`` (the hover trim of
    ``vehicle`` on ``plant``).  ``vehicle`` (default: the scenario's) replaces the scenario's."""
    from birotor.experiment import merge, resolve

    sc = DEFAULT_SCENARIO if scenario is None else scenario
    sim = {**sc.get("sim", {}), "duration": duration, "log_every": log_every}
    sections: dict[str, Any] = merge({k: v for k, v in sc.items() if k not in ("plant", "initial")},
                                     {"plant": {"name": plant}, "sim": sim, "initial": {"start": start}})
    if vehicle is not None:  # the vehicle given, whole, in place of the scenario's
        from birotor.vehicle import vehicle_to_dict

        sections["vehicle"] = vehicle_to_dict(vehicle)
    return resolve(sections, source=name)


def cosim(vehicle: Vehicle | None = None, plants: tuple[str, ...] = PLANT_NAMES,
          duration: float = 50.0, log_every: int = 10,
          tick: Callable[[str], None] | None = None,
          start: str = "rest-level", scenario: dict[str, Any] | None = None) -> dict[str, tuple[Any, Any]]:
    """Fly the co-simulation ``scenario`` (:func:`cosim_spec`) against each plant from ``start``:
    ``plant -> (RunSpec, Result)``."""
    from birotor.experiment import run

    out = {}
    for p in plants:
        spec = cosim_spec(vehicle, p, duration, log_every, start=start, scenario=scenario)
        out[p] = (spec, run(spec)[0])
        if tick:
            tick(f"co-simulation on the {p} plant ({start})")
    return out


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a * a))) if a.size else math.nan


def agreement(runs: dict[str, Any]) -> list[dict[str, Any]]:
    """Max and RMS difference, plant against plant, over the rows both runs flew (``runs``:
    plant -> Result on the same time grid).  Position: the distance ``|p_a - p_b|`` (m);
    angles: ``|phi_a - phi_b|`` etc. (rad)."""
    rows = []
    for a, b in PAIRS:
        if a not in runs or b not in runs:
            continue
        ra, rb = runs[a], runs[b]
        m = ra.valid & rb.valid
        d = ra.state[m] - rb.state[m]
        dist = np.sqrt(np.sum(d[:, list(POSITION)] ** 2, axis=1))
        row: dict[str, Any] = {"pair": f"{a} vs {b}", "common_time_s": float(ra.t[m][-1]) if m.any() else 0.0,
                               "position_max_m": float(dist.max()) if dist.size else math.nan,
                               "position_rms_m": _rms(dist)}
        for i, n in zip(EULER, ("phi", "theta", "psi"), strict=True):
            row[f"{n}_max_rad"] = float(np.abs(d[:, i]).max()) if d.size else math.nan
            row[f"{n}_rms_rad"] = _rms(d[:, i])
        rows.append(row)
    return rows


# -- open loop ---------------------------------------------------------------------------------

def manoeuvre(vehicle: Vehicle, amplitude: float, duration: float = 1.0, dt: float = 1e-3) -> np.ndarray:
    """The open-loop input sequence ``(n, 4)`` from hover: rotor speeds
    ``omega_0 (1 +- a sin 7t)`` (a roll and yaw torque), tilts ``tau_0 + a sin 3t`` and
    ``tau_0 - a sin 5t`` (pitch, yaw and forward force), held per period ``dt``; ``omega_0`` and
    ``tau_0`` are the hover speed and tilt (``Vehicle.hover_rotor_speed``, ``hover_tilt``)."""
    t = np.arange(int(round(duration / dt))) * dt
    w0, t0 = float(vehicle.hover_rotor_speed), float(vehicle.hover_tilt)
    s7 = amplitude * np.sin(7.0 * t)
    return np.stack([w0 * (1 + s7), w0 * (1 - s7), t0 + amplitude * np.sin(3.0 * t),
                     t0 - amplitude * np.sin(5.0 * t)], -1)


def hover_state(vehicle: Vehicle) -> np.ndarray:
    """The hover of ``vehicle``: at rest at the origin, pitched by ``Vehicle.hover_pitch``."""
    x0 = np.zeros(12)
    x0[StateIndex.THETA] = float(vehicle.hover_pitch)
    return x0


def fly_open_loop(plant_name: str, vehicle: Vehicle, acts: np.ndarray, dt: float = 1e-3,
                  x0: np.ndarray | None = None) -> np.ndarray:
    """Fly ``acts`` (``(n, 4)``, or ``(k, n, 4)`` for ``k`` sequences) open loop from ``x0``
    (default: hover) on a plant; the observed 12 states after each period, ``(..., n, 12)``."""
    from birotor.conventions import state_from_array
    from birotor.sim import float64

    plant = make_plant(plant_name, vehicle)
    plant.check(dt, 1, "open loop")
    x0 = hover_state(vehicle) if x0 is None else np.asarray(x0, dtype=float)

    def one(seq: jax.Array) -> jax.Array:
        def body(ps: Any, a: jax.Array) -> tuple[Any, jax.Array]:
            ps = plant.step(ps, Actuators(*(a[i] for i in range(4))), 0.0, dt, 1)
            return ps, jnp.stack(plant.observe(ps))
        return jax.lax.scan(body, plant.init(state_from_array(jnp.asarray(x0))), seq)[1]

    with float64():
        a = jnp.asarray(np.asarray(acts, dtype=float))
        f = jax.jit(jax.vmap(one) if a.ndim == 3 else one)
        return np.asarray(f(a))


def open_loop(vehicle: Vehicle, amplitudes: tuple[float, ...] = AMPLITUDES, duration: float = 1.0,
              dt: float = 1e-3, plants: tuple[str, ...] = PLANT_NAMES,
              tick: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The open-loop study: each amplitude's manoeuvre (:func:`manoeuvre`) on each plant.

    Returns per amplitude the largest body rate reached (rad/s, of the rigid body), and per pair
    of plants the largest position distance (m) and Euler-angle difference (rad) over the
    flight; plus the amplitudes at which the paper model's error passes :data:`LIMITS`."""
    amps = np.asarray(amplitudes, dtype=float)
    acts = np.stack([manoeuvre(vehicle, a, duration, dt) for a in amps])
    states = {}
    for p in plants:
        states[p] = fly_open_loop(p, vehicle, acts, dt)
        if tick:
            tick(f"open loop on the {p} plant")
    ref = "rigid" if "rigid" in states else plants[0]
    rates = np.abs(states[ref][..., [StateIndex.PHI_DOT, StateIndex.THETA_DOT, StateIndex.PSI_DOT]])
    out: dict[str, Any] = {"amplitude": amps, "max_euler_rate_rad_s": rates.max(axis=(1, 2)),
                           "duration_s": duration, "dt_s": dt, "pairs": {}}
    for a, b in PAIRS:
        if a in states and b in states:
            d = states[a] - states[b]
            pos = np.sqrt(np.sum(d[..., list(POSITION)] ** 2, axis=-1)).max(axis=1)
            ang = np.abs(d[..., list(EULER)]).max(axis=(1, 2))
            out["pairs"][f"{a} vs {b}"] = {"position_m": pos, "angle_rad": ang}
    model = out["pairs"].get("paper vs rigid")
    if model is not None:
        lim = {"position": threshold(amps, model["position_m"], LIMITS["position"]),
               "angle": threshold(amps, model["angle_rad"], LIMITS["angle"])}
        out["paper_model_limit"] = lim
        # the attitude rate reached at those amplitudes (log-log interpolation)
        out["paper_model_limit_rate_rad_s"] = {
            k: (None if a is None else float(np.exp(np.interp(np.log(a), np.log(amps),
                                                               np.log(out["max_euler_rate_rad_s"])))))
            for k, a in lim.items()}
    return out


def threshold(amplitudes: np.ndarray, errors: np.ndarray, limit: float) -> float | None:
    """The amplitude at which ``errors`` first passes ``limit`` (log-log interpolation between
    the two amplitudes around the crossing), or ``None`` if it never does."""
    a, e = np.asarray(amplitudes, dtype=float), np.asarray(errors, dtype=float)
    above = np.flatnonzero(e >= limit)
    if not above.size:
        return None
    i = int(above[0])
    if i == 0:
        return float(a[0])
    la, le = np.log(a[i - 1:i + 1]), np.log(np.maximum(e[i - 1:i + 1], 1e-300))
    return float(np.exp(la[0] + (math.log(limit) - le[0]) * (la[1] - la[0]) / (le[1] - le[0])))


# -- the whole study ---------------------------------------------------------------------------

def level_variant(vehicle: Vehicle) -> Vehicle:
    """The vehicle with ``xc = 0``: it hovers level, where eq. (9) holds to first order."""
    return dataclasses.replace(vehicle, xc=0.0, name=f"{vehicle.name} (xc = 0)")


def figure_stems(cases: dict[str, Any]) -> tuple[str, ...]:
    """Figure stems of a validation of ``cases`` (``figures/<stem>.png`` and ``.svg``)."""
    return (*(f"{c}-{k}" for c in cases for k in ("path3d", "euler", "errors")), "open-loop")


def outputs(cases: dict[str, Any]) -> tuple[list[str], list[str]]:
    """The files and the folders a validation of ``cases`` writes into its folder (removed when it
    starts)."""
    files = ["validation.json", "validation.md",
             *(f"figures/{s}.{ext}" for s in figure_stems(cases) for ext in ("png", "svg"))]
    return files, [f"runs/{case}-{p}" for case in cases for p in PLANT_NAMES]


def scenario_vehicle(scenario: dict[str, Any] | None) -> Vehicle:
    """The vehicle of ``scenario`` (its ``[vehicle]`` table; Table 1 without one)."""
    from birotor.experiment import merge, resolve

    sc = DEFAULT_SCENARIO if scenario is None else scenario
    rest = {k: v for k, v in sc.items() if k not in ("plant", "initial")}
    return resolve(merge(rest, {"plant": {"name": "rigid"}}), source="validate").vehicle


def check_vehicle(v: Vehicle) -> Vehicle:
    """``v`` if the three plants can fly it: a vehicle with rotor or body drag is refused in one
    line (the paper's model, the first of the three, has neither)."""
    from birotor.config import ConfigError

    if v.has_drag:
        raise ConfigError(f"validate: the vehicle {v.name!r} has rotor or body drag (rotor_drag = "
                          f"{v.rotor_drag:g}, body_drag_x = {v.body_drag_x:g}, ...), which the paper's "
                          "model, the first of the three plants compared, does not have: validate it "
                          "with them set to 0 (birotor compare and the rigid and mujoco plants fly it)")
    return v


def validate(out: Path, vehicle: Vehicle | None = None, duration: float = 50.0,
             progress: Callable[[str], None] | None = None,
             scenario: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run the whole validation into ``out``: co-simulation figures and agreement table of
    ``scenario`` (:func:`cosim_spec`; default the paper's, :data:`DEFAULT_SCENARIO`) for the
    vehicle (default the scenario's) and for its level-hover variant, the open-loop study,
    ``validation.json`` and ``validation.md``.  The cases are named after the vehicle and the
    scenario (:func:`case_names`).  Returns the summary (also in ``validation.json``).

    The folder is locked meanwhile (a second writer is refused), marked incomplete
    (``status.json``) and cleared of an earlier validation's outputs of the same names until it
    is complete, and nothing is written through a symbolic link (:mod:`birotor.outdir`).
    """
    from birotor import outdir

    v = check_vehicle(scenario_vehicle(scenario) if vehicle is None else vehicle)
    cases = case_names(v.name, scenario)
    with outdir.locked(out, "validate"):
        outdir.inside(out, "runs/_")
        outdir.inside(out, "figures/_")
        files, trees = outputs(cases)
        outdir.begin(out, "validate", files, trees)
        outdir.remove_empty_dirs(out, ["runs", "figures"])
        summary = _validate(out, v, duration, progress, scenario, cases)
        outdir.finish(out, "validate")
    return summary


def _validate(out: Path, v: Vehicle, duration: float, progress: Callable[[str], None] | None,
              scenario: dict[str, Any] | None, cases: dict[str, tuple[str, str]]) -> dict[str, Any]:
    from birotor import outdir
    from birotor.experiment import dump_json, write_outputs
    from birotor.files import atomic_write_text

    t0 = time.perf_counter()
    tick = progress or (lambda _msg: None)
    vehicles = {"table1": v, "level": level_variant(v)}
    what = scenario_name(scenario)
    summary: dict[str, Any] = {"vehicle": v.name, "scenario": what,
                               "scenario_config": DEFAULT_SCENARIO if scenario is None else scenario,
                               "duration_s": duration, "cases": {}}
    for case, (which, start) in cases.items():
        veh = vehicles[which]
        runs = cosim(veh, duration=duration, tick=tick, start=start, scenario=scenario)
        res = {p: r for p, (_, r) in runs.items()}
        for p, (spec, r) in runs.items():
            write_outputs(outdir.subdir(out, f"runs/{case}-{p}"), spec, r, {}, ["birotor", "validate"])
        summary["cases"][case] = {
            "vehicle": veh.name, "start": start,
            "runs": {p: run_summary(r) for p, r in res.items()},
            "agreement": agreement(res),
        }
        save_cosim_figures(res, outdir.subdir(out, "figures"), case, f"{veh.name}, {start} start",
                           what if scenario is not None else None)
        tick(f"figures of {case}")
    ol = open_loop(v, tick=tick)
    save_open_loop_figure(ol, outdir.subdir(out, "figures"))
    summary["open_loop"] = _jsonable(ol)
    summary["elapsed_s"] = time.perf_counter() - t0
    atomic_write_text(out / "validation.json", dump_json(summary))
    atomic_write_text(out / "validation.md", markdown(summary))
    return summary


def save_cosim_figures(runs: dict[str, Any], out: Path, case: str, vehicle: str,
                       scenario: str | None = None) -> list[Path]:
    """Path (Fig. 7), Euler angles and position errors (Fig. 8-9) of the co-simulation
    scenario (``scenario``, e.g. ``"bs-figure8"``; None: the paper's), one curve per plant
    (``runs``: plant -> Result)."""
    from birotor import figures

    what = f"{'CBFL on eq. (89)' if scenario is None else scenario}, {vehicle}"
    paths = []
    paths += figures.save(figures.fig_path3d(runs, f"Co-simulation: path, {what}"), out, f"{case}-path3d")
    paths += figures.save(figures.fig_euler(runs, f"Co-simulation: Euler angles, {what}"), out,
                          f"{case}-euler")
    paths += figures.save(figures.fig_errors(runs, f"Co-simulation: position errors e = x - x_r, {what}"),
                          out, f"{case}-errors")
    return paths


def save_open_loop_figure(ol: dict[str, Any], out: Path) -> list[Path]:
    """Largest position and angle difference between plants against the amplitude of the
    open-loop manoeuvre (log-log), with the 1 cm and 1 degree lines."""
    from birotor.figures import plt, save

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4), layout="constrained")
    styles = {"paper vs rigid": ("C3", "-o"), "paper vs mujoco": ("C2", "--s"),
              "rigid vs mujoco": ("k", ":^")}
    for pair, d in ol["pairs"].items():
        color, fmt = styles.get(pair, ("C0", "-"))
        # paper vs MuJoCo lies on paper vs rigid (rigid = MuJoCo to round-off): drawn as larger
        # hollow squares over the dots, so both are seen
        kw = {"ms": 8, "mfc": "none", "mew": 1.2} if pair == "paper vs mujoco" else {"ms": 4}
        axes[0].loglog(ol["amplitude"], d["position_m"], fmt, color=color, label=pair, **kw)
        axes[1].loglog(ol["amplitude"], [math.degrees(a) for a in d["angle_rad"]], fmt, color=color,
                       label=pair, **kw)
    axes[0].axhline(0.01, color="grey", lw=0.8)
    axes[0].set_ylabel("largest position difference [m]")
    axes[1].axhline(1.0, color="grey", lw=0.8)
    axes[1].set_ylabel("largest Euler-angle difference [deg]")
    for ax in axes:
        ax.set_xlabel("manoeuvre amplitude a (relative rotor speed; tilt, rad)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8, title="paper vs MuJoCo lies on paper vs rigid", title_fontsize=7)
    fig.suptitle(f"Open loop from hover, {ol['duration_s']:g} s: the paper's model (eq. 9: Euler rates "
                 "taken for body rates) against the exact rigid body and MuJoCo", fontsize=10)
    return save(fig, out, "open-loop")


def run_summary(r: Any) -> dict[str, Any]:
    """What the validation records of a co-simulation run: how it ended and how well it tracked
    (``max_loop_residual``: the largest residual of CBFL's algebraic loop over the valid logged
    rows, against its ``loop_tol`` of 1e-9 N)."""
    res = r.info.get("loop_residual")
    res = np.asarray(res, dtype=float)[np.asarray(r.valid, dtype=bool)] if res is not None else np.zeros(0)
    return {"status": str(r.status_enum()), "reason": r.reason(), "end_time_s": float(r.end_time),
            "rms_position_error_m": float(r.metrics["rms_position_error"]),
            "final_position_error_m": float(r.metrics["final_position_error"]),
            "int_e_sq": float(r.metrics["int_e_sq"]),
            "max_loop_residual": float(res.max()) if res.size else math.nan}


def _jsonable(o: Any) -> Any:
    if isinstance(o, dict):
        return {k: _jsonable(v) for k, v in o.items()}
    if isinstance(o, np.ndarray):
        return o.tolist()
    return o


def _fmt(x: Any, unit: str = "", digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}g}{unit}"


def markdown(summary: dict[str, Any]) -> str:
    """The validation summary as Markdown tables (``validation.md``)."""
    lines = [f"# Validation of the model of {summary['vehicle']}", ""]
    for c in summary["cases"].values():
        start = c.get("start", "rest-level")
        what = ("eq. (89), CBFL" if summary.get("scenario", "cbfl-circle") == scenario_name(None)
                else summary["scenario"])
        lines += [f"## Co-simulation, {what}: {c['vehicle']}, from the {start} start", "",
                  "| plant | status | ended at (s) | ∫e² (m² s) | RMS tracking error (m) | final error (m) "
                  "| max loop residual (N) | reason |",
                  "|---|---|---|---|---|---|---|---|"]
        for p, r in c["runs"].items():
            lines.append(f"| {p} | {r['status']} | {r['end_time_s']:.3f} | "
                         f"{_fmt(r.get('int_e_sq'), digits=5)} | {r['rms_position_error_m']:.4g} | "
                         f"{_fmt(r.get('final_position_error_m'))} | "
                         f"{_fmt(r.get('max_loop_residual'))} | {r['reason'].replace('|', chr(92) + '|')} |")
        lines += ["", "| pair | over (s) | position max (m) | position RMS (m) | phi max (rad) | "
                  "theta max (rad) | psi max (rad) |", "|---|---|---|---|---|---|---|"]
        for a in c["agreement"]:
            lines.append(f"| {a['pair']} | {a['common_time_s']:.3f} | {_fmt(a['position_max_m'])} | "
                         f"{_fmt(a['position_rms_m'])} | {_fmt(a['phi_max_rad'])} | "
                         f"{_fmt(a['theta_max_rad'])} | {_fmt(a['psi_max_rad'])} |")
        lines.append("")
    ol = summary["open_loop"]
    lines += [f"## Open loop from hover, {ol['duration_s']:g} s", "",
              "| amplitude | max Euler rate (rad/s) | " + " | ".join(
                  f"{k}: position (m) | {k}: angle (rad)" for k in ol["pairs"]) + " |",
              "|---|---|" + "---|---|" * len(ol["pairs"])]
    for i, a in enumerate(ol["amplitude"]):
        cells = [f"{a:.3g}", f"{ol['max_euler_rate_rad_s'][i]:.3g}"]
        for k in ol["pairs"]:
            cells += [_fmt(ol["pairs"][k]["position_m"][i]), _fmt(ol["pairs"][k]["angle_rad"][i])]
        lines.append("| " + " | ".join(cells) + " |")
    lim = ol.get("paper_model_limit", {})
    rate = ol.get("paper_model_limit_rate_rad_s", {})
    lines += ["", f"The paper's model passes 1 cm at amplitude {_fmt(lim.get('position'))} (Euler rates up "
              f"to {_fmt(rate.get('position'))} rad/s) and 1 degree at amplitude {_fmt(lim.get('angle'))} "
              f"(rates up to {_fmt(rate.get('angle'))} rad/s).", ""]
    return "\n".join(lines)
