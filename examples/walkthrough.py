# ruff: noqa: E402 - a notebook: each cell imports what it shows
# ---
# jupyter:
#   jupytext:
#     formats: py:percent
# ---
# %% [markdown]
# # birotor from Python: your vehicle, one flight, a batch, a plot
#
# A walk through the library (run it as a script, `python examples/walkthrough.py`, or open it
# as a notebook with jupytext).  Units are SI, angles radians (docs/conventions.md).
# `BIROTOR_WALKTHROUGH_DURATION` shortens the flights (the test suite runs it at 2 s).

# %%
import os
from pathlib import Path

import numpy as np

import birotor

HERE = Path(__file__).resolve().parent if "__file__" in globals() else Path("examples")
DURATION = float(os.environ.get("BIROTOR_WALKTHROUGH_DURATION", "20"))
OUT = Path(os.environ.get("BIROTOR_WALKTHROUGH_OUT", "walkthrough-out"))

# %% [markdown]
# ## Your vehicle
# A vehicle file is checked as it is read (a typo or an impossible value is one line naming it).

# %%
vehicle = birotor.load_vehicle(HERE / "my_vehicle.toml")
hover = np.sqrt(vehicle.m * vehicle.g / (2 * vehicle.b))  # eq. (11) at hover: 2 b omega^2 = m g
print(vehicle.name, f"m = {vehicle.m} kg, hover at {hover:.0f} rad/s")

# %% [markdown]
# ## One flight
# CBFL (the paper's combined controller) on the circle of eq. (90), flown on the exact rigid
# body (this vehicle has rotor and body drag, which the paper's model does not have).

# %%
controller = birotor.make_controller("cbfl", vehicle)
reference = birotor.make_reference("circle")
cfg = birotor.SimConfig(duration=DURATION)
res = birotor.simulate(controller, reference, cfg, plant=birotor.make_plant("rigid", vehicle))
print(f"{res.status_enum()}: {res.reason()}; int e^2 = {float(res.metrics['int_e_sq']):.4g} m^2 s")

# %% [markdown]
# ## A batch: eight vehicles 10 % lighter to 10 % heavier, one compiled call
# The controller keeps the nominal vehicle; each run flies its own.

# %%
import dataclasses

masses = np.linspace(0.9, 1.1, 8) * vehicle.m
plants = birotor.stack_vehicles([dataclasses.replace(vehicle, m=float(m)) for m in masses])
batch = birotor.simulate_batch(controller, reference, cfg, plants=birotor.make_plant("rigid", plants),
                               x0=np.zeros((8, 12)))
for m, e2, st in zip(masses, batch.metrics["int_e_sq"], batch.statuses(), strict=True):
    print(f"  m = {m:.2f} kg: {st.name.lower()}, int e^2 = {float(e2):.4g} m^2 s")

# %% [markdown]
# ## The same flight from the command line, and a plot
# `birotor simulate` writes a run folder; `birotor.load_run` reads it back (pandas), and
# `birotor plot` draws one or more of them.

# %%
from birotor.cli import main

run_dir = OUT / "cbfl-circle"
assert main(["simulate", "--vehicle", str(HERE / "my_vehicle.toml"), "--plant", "rigid", "--trajectory",
             "circle", "--duration", str(DURATION), "--out", str(run_dir), "--quiet"]) == 0
run = birotor.load_run(run_dir)
print(run.label, run.status, "settling time", run.metrics["settling_time_s"], "s")
print(run.timeseries[["t", "x", "y", "z", "x_ref", "y_ref", "z_ref"]].tail(3))
assert main(["plot", str(run_dir), "--out", str(OUT / "cbfl-circle.png"), "--quiet"]) == 0
print("figure:", OUT / "cbfl-circle.png")
