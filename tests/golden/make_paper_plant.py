"""Regenerate ``paper_plant.npz``: outputs of the simulator with the paper's plant.

The file was written by the simulator of commit 1076c02 (before the plant interface existed)
and moved once, deliberately, when the algebraic loop became checked (issue 18): the applied
``u1`` is now the Newton iterate from which the commands and ``u2`` come, not ``Phi`` of it,
which moves results by about 1e-11 relative (the loop's residual, 1e-13 N, through the pitch
law); and once more when gains became data everywhere (issue 19: single runs no longer
compile their gains in as constants, batches are no longer padded), which moved the last bits
of the failed case (the state by at most 1.4e-17 m, 1e-13 relative); the single, substeps and
batch cases kept theirs.  ``tests/test_plants.py::test_paper_plant_bit_identical_to_previous_simulator``
checks that the paper plant through :class:`~birotor.plants.AbstractPlant` still gives these bits.  Rerun
only to move the reference deliberately, with the source tree of the reference commit first on
the path (``git worktree add /tmp/base <commit>``)::

    PYTHONPATH=/tmp/base/src python tests/golden/make_paper_plant.py
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

import birotor
from birotor.references import make_reference
from birotor.sim import SimConfig, simulate, simulate_batch, stack_vehicles

CASES = ("single", "substeps", "batch", "failed")
#: CPU features that change the code XLA generates (and so the last bits of results).
CPU_FEATURES = ("fma", "avx", "avx2", "avx512f", "avx512dq", "avx512vl", "avx512bw")


def cpu_signature() -> str:
    """The XLA-relevant CPU features of this machine and the jaxlib version, as one string."""
    import platform
    from importlib.metadata import version

    flags: set[str] = set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
                break
    except OSError:
        pass
    have = [f for f in CPU_FEATURES if f in flags]
    return f"{platform.machine()} {' '.join(have)} jaxlib {version('jaxlib')}"


def cases():
    v = birotor.load_vehicle()
    circle = make_reference("circle", {})
    para = make_reference("paraboloid", {})
    cbfl = birotor.make_controller("cbfl", v, dt=1e-3)
    yield "single", lambda: simulate(cbfl, circle, SimConfig(duration=1.0, log_every=5))
    ctrl2 = birotor.make_controller("bs", v, dt=2e-3)
    yield "substeps", lambda: simulate(ctrl2, para, SimConfig(duration=1.0, dt=2e-3, substeps=3,
                                                             log_every=4))
    v2 = dataclasses.replace(v, m=v.m * 1.1, Ixz=0.004)
    x0 = np.zeros((3, 12))
    x0[1, 4] = 0.3
    x0[2, 6] = 0.05
    yield "batch", lambda: simulate_batch(cbfl, para, SimConfig(duration=0.6, log_every=3),
                                          stack_vehicles([v, v2, v]), x0)
    fl = birotor.make_controller("fl", v, dt=1e-3)
    yield "failed", lambda: simulate(fl, circle, SimConfig(duration=1.0, max_tilt=0.05))


def arrays(res) -> dict[str, np.ndarray]:
    out = {k: np.asarray(getattr(res, k)) for k in
           ("t", "state", "ref", "inputs", "actuators", "valid", "final_state", "status",
            "end_time", "saturated_steps")}
    out.update({f"info.{k}": np.asarray(v) for k, v in res.info.items()})
    out.update({f"metric.{k}": np.asarray(v) for k, v in res.metrics.items()})
    out["reasons"] = np.asarray(res.reasons, dtype=str)
    return out


def main() -> None:
    data = {}
    for name, fn in cases():
        for k, a in arrays(fn()).items():
            data[f"{name}/{k}"] = a
    data["cpu_signature"] = np.asarray(cpu_signature())
    np.savez_compressed(Path(__file__).with_name("paper_plant.npz"), **data)


if __name__ == "__main__":
    main()
