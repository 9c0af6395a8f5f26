"""Where a robust tuning's generation spends its time: one batch of ``P x D`` flights on the rigid
plant (as :func:`birotor.robust.fly_candidates` flies a generation), with each of its parts
switched off in turn, in one run.

Usage::

    python benchmarks/bench_robust.py [--flights 256] [--horizon 5] [--controller cbfl]
        [--trajectory paraboloid] [--cases full,no-drag,...] [--repeat 1]

The full case is the robust conditions (``birotor/data/conditions/robust.toml``: the rigid plant,
the Table 1 vehicle with drag, motor and servo lags, a 3 m/s wind with moderate turbulence, sensor
noise) over the example uncertainty file.  Each other case changes one thing (printed).  Each
case is compiled and flown once, then timed ``--repeat`` times (best kept); printed: seconds,
microseconds per trajectory-step, and the ratio to the full case.  Compare the figures of one
run only (a shared machine is noisy).
"""

from __future__ import annotations

import argparse
import copy
import time
from typing import Any

CASES: dict[str, tuple[str, Any]] = {
    "full": ("the robust conditions", lambda c: c),
    "xla-trig": ("sim.trig = xla (not fast)", lambda c: _set(c, "sim", "trig", "xla")),
    "no-drag": (
        "the Table 1 vehicle (no rotor or body drag; wind through gamma = 0.5)",
        lambda c: _nodrag(c),
    ),
    "no-turbulence": ("mean wind only", lambda c: _set(c, "wind", "turbulence", "none")),
    "no-noise": ("ideal sensors", lambda c: _drop(c, "sensors")),
    "no-actuators": ("ideal actuators", lambda c: _drop(c, "actuators")),
    "loop-1": ("controller.loop_iterations = 1", lambda c: _set(c, "controller", "loop_iterations", 1)),
    "paper-plant": (
        "the paper's plant (eq. 29), no drag",
        lambda c: _set(_nodrag(c), "plant", "name", "paper"),
    ),
    "bare": ("rigid plant, Table 1 vehicle, nothing else", lambda c: {"plant": {"name": "rigid"}}),
}


def _set(c: dict, table: str, key: str, value: Any) -> dict:
    c = copy.deepcopy(c)
    c.setdefault(table, {})[key] = value
    return c


def _drop(c: dict, table: str) -> dict:
    c = copy.deepcopy(c)
    c.pop(table, None)
    return c


def _nodrag(c: dict) -> dict:
    c = copy.deepcopy(c)
    c["vehicle"] = {"gamma_x": 0.5, "gamma_y": 0.5, "gamma_z": 0.5}
    return c


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--flights", type=int, default=256)
    ap.add_argument("--horizon", type=float, default=5.0)
    ap.add_argument("--controller", default="cbfl")
    ap.add_argument("--trajectory", default="paraboloid")
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--repeat", type=int, default=1)
    a = ap.parse_args()

    from pathlib import Path

    import birotor
    from birotor.actuators import actuator_model
    from birotor.config import load_toml
    from birotor.experiment import resolve
    from birotor.montecarlo import load_uncertainty
    from birotor.robust import fly_candidates, tuning_draws
    from birotor.sim import float64
    from birotor.tune import Objective

    data = Path(birotor.__file__).parent / "data"
    base = load_toml(data / "conditions" / "robust.toml")
    base.setdefault("controller", {})["name"] = a.controller
    base.setdefault("trajectory", {})["kind"] = a.trajectory
    base.setdefault("sim", {})["trig"] = "fast"
    base["vehicle"]["file"] = str(data / "conditions" / base["vehicle"]["file"])
    full_s = None
    print(
        f"{a.controller} on {a.trajectory}: {a.flights} flights of {a.horizon:g} s at 1 kHz, "
        f"best of {a.repeat}"
    )
    print(f"{'case':14s} {'s':>8s} {'us/traj-step':>13s} {'x full':>7s}  what")
    for name in a.cases.split(","):
        what, change = CASES[name]
        spec = resolve(change(base), source=f"case {name}")
        unc = load_uncertainty(
            data / "example_uncertainty.toml", spec.vehicle, actuator_model(spec.the_plant)
        )
        with float64():
            ds = tuning_draws(spec, unc, 0, a.flights)
            fly_candidates(spec, [spec.controller], ds, a.horizon, Objective())  # compile
            best = float("inf")
            for _ in range(a.repeat):
                t0 = time.perf_counter()
                fly_candidates(spec, [spec.controller], ds, a.horizon, Objective())
                best = min(best, time.perf_counter() - t0)
        steps = a.flights * round(a.horizon / spec.sim.dt)
        full_s = best if name == "full" else full_s
        ratio = f"{best / full_s:7.2f}" if full_s else "      -"
        print(f"{name:14s} {best:8.2f} {1e6 * best / steps:13.2f} {ratio}  {what}", flush=True)


if __name__ == "__main__":
    main()
