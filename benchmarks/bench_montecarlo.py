"""Monte-Carlo throughput: trajectory-steps per second of the JAX batch against the batch size,
with actuators, wind and sensor noise on and off, against a numba ``prange`` batch and a plain
NumPy batched loop of the same closed loop, with the ratios and the peak memory, in one run.

Usage::

    python benchmarks/bench_montecarlo.py [--sizes 100,1000,10000] [--duration 1] [--repeat 2]
        [--numpy-max-n 10000] [--numpy-duration D] [--cases off,on] [--no-numba] [--no-numpy]

Each case flies CBFL on eq. (91) with the Table 1 vehicle (``gamma = 0.5`` N s/m so that the
wind acts), drawn masses (normal, 3 %), at 1 kHz, from rest at the origin.  "on" adds
first-order motors (20 ms), a second-order servo (40 rad/s, 0.7, 3 rad/s), moderate Dryden
turbulence in a 3 m/s wind and sensor noise (1 cm, 2 mrad) with a 5-step delay.

* **JAX**: as ``birotor montecarlo`` does (:func:`birotor.montecarlo.runner.run_chunk`: one chunk
  of N runs, including its per-run Python work: drawing and checking the vehicles, the keys, the
  rows); compiled and flown once, then timed ``--repeat`` times (best kept).
* **numba**: ``benchmarks/_scalar_mc.py`` compiled with ``@njit``, each trajectory a scalar loop,
  the trajectories in a ``prange`` over numba's threads; compiled by a first call on 2 runs (not
  in the rates), then timed ``--repeat`` times (best kept).  Same masses as the JAX chunk.
* **NumPy**: the same source as a NumPy loop over the control steps, vectorised over the N runs,
  flown once per size; only up to ``--numpy-max-n`` runs, and for ``--numpy-duration`` (default
  ``--duration``) simulated seconds (the output says when either cap applies).

The random numbers of the baselines are not JAX's (numba's generator seeded per trajectory,
NumPy's ``default_rng``): the workload is the same, the draws are not.  Hence the checks printed
at the end: with everything off the baselines fly the very runs of the JAX chunk (Table 4
integrals compared run by run); with everything on, the baselines fly the first runs again with
JAX's own normals (:func:`_scalar_mc.jax_normals`, run by run), and the timed batches are compared
in distribution (median of int e^2, completion).

Peak memory: the resident set's high-water mark of this process during each measurement (reset
before it through ``/proc/self/clear_refs``), as its increase over the resident size at the start
of the measurement, and the largest resident size of the whole run.  Each measurement also says
how many CPUs other processes used meanwhile, on average ("others": ``/proc/stat`` less this
process's own CPU time): on a shared machine that is what skews a figure (``--cases on`` repeats
one case alone).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import platform
import resource
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

ON = {
    "actuators": {"motor_tau": 0.02, "servo": "second", "servo_wn": 40.0, "servo_zeta": 0.7,
                  "tilt_rate_max": 3.0},
    "wind": {"mean": [3.0, 0.0, 0.0], "turbulence": "moderate"},
    "sensors": {"noise": {"x": 0.01, "y": 0.01, "z": 0.01, "phi": 0.002, "theta": 0.002, "psi": 0.002},
                "delay_steps": 5},
}
MASS = {"parameters": {"m": {"dist": "normal", "rel_std": 0.03}}}
#: Runs flown again with JAX's own normals for the run-by-run check of the "on" case.
N_CHECK = 8
#: Run-by-run tolerance (relative, Table 4 integrals): the loops differ by round-off only (libm
#: against XLA's kernels, FMA contraction), a few ulps per operation; measured ~1e-15 over 1 s.
TOL_RUN = 1e-9
#: Distribution check of the "on" case: medians of int e^2 within this relative difference.
TOL_MEDIAN = 0.2
METRICS = ("int_u1_sq", "int_u2_sq", "int_ex_sq", "int_ey_sq", "int_ez_sq")
#: Average CPUs used by other processes during a measurement above which the summary flags it.
BUSY = 0.1
STATUS_NAMES = ("ok", "saturated", "nan", "diverged", "singular", "fault")


class Memory:
    """Resident-set high-water mark of this process per measurement (Linux ``VmHWM``, reset by
    writing 5 to ``/proc/self/clear_refs``); ``ru_maxrss`` (the process's peak so far) where the
    reset is not available."""

    def __init__(self) -> None:
        self.can_reset = self._reset()
        self.overall = self._status("VmHWM") or self._maxrss()
        self.start = 0.0

    @staticmethod
    def _maxrss() -> float:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    @staticmethod
    def _status(key: str) -> float | None:
        try:
            with open("/proc/self/status") as f:
                for line in f:
                    if line.startswith(key + ":"):
                        return float(line.split()[1]) / 1024
        except OSError:
            pass
        return None

    @staticmethod
    def _reset() -> bool:
        try:
            with open("/proc/self/clear_refs", "w") as f:
                f.write("5")
            return True
        except OSError:
            return False

    @staticmethod
    def _busy() -> float:
        """CPU-seconds the whole machine has been busy (``/proc/stat``; 0 where unavailable)."""
        try:
            with open("/proc/stat") as f:
                v = [int(x) for x in f.readline().split()[1:8]]
            return (v[0] + v[1] + v[2] + v[5] + v[6]) / os.sysconf("SC_CLK_TCK")
        except (OSError, ValueError, IndexError):
            return 0.0

    @staticmethod
    def _own() -> float:
        r = resource.getrusage(resource.RUSAGE_SELF)
        return r.ru_utime + r.ru_stime

    def begin(self) -> None:
        self.overall = max(self.overall, self._status("VmHWM") or self._maxrss())
        self.start = self._status("VmRSS") or 0.0
        if self.can_reset:
            self._reset()
        self.t0, self.busy0, self.own0 = time.perf_counter(), self._busy(), self._own()

    def end(self) -> tuple[float, float, float]:
        """``(peak MiB, peak - resident at begin MiB, CPUs used by other processes on average)``
        of the measurement (the last: what else ran on the machine meanwhile, which skews it)."""
        wall = time.perf_counter() - self.t0
        others = max(0.0, (self._busy() - self.busy0) - (self._own() - self.own0)) / max(wall, 1e-9)
        if wall < 0.3:  # /proc/stat counts in ticks of 10 ms: too coarse for this
            others = math.nan
        peak = (self._status("VmHWM") if self.can_reset else None) or self._maxrss()
        self.overall = max(self.overall, peak)
        return peak, peak - self.start, others


def best_of(n: int, fn, *args):
    best, out = float("inf"), None
    for _ in range(n):
        t0 = time.perf_counter()
        out = fn(*args)
        best = min(best, time.perf_counter() - t0)
    return best, out


def rel(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.abs(a - b) / np.maximum(np.abs(b), 1e-300)
    r = np.where(np.isnan(a) & np.isnan(b), 0.0, r)
    return float(np.max(r)) if r.size else 0.0


def counts(status: np.ndarray) -> str:
    c = np.bincount(np.asarray(status, dtype=int), minlength=len(STATUS_NAMES))
    return " ".join(f"{STATUS_NAMES[i]} {int(v)}" for i, v in enumerate(c) if v)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="100,1000,10000", help="batch sizes N, comma separated "
                    "(at most 100000: birotor's largest chunk)")
    ap.add_argument("--duration", type=float, default=1.0, help="simulated seconds per run")
    ap.add_argument("--repeat", type=int, default=2, help="timed calls of JAX and numba (best kept)")
    ap.add_argument("--numpy-max-n", type=int, default=10000,
                    help="largest N flown by the NumPy loop (it is slow)")
    ap.add_argument("--numpy-duration", type=float, default=None,
                    help="simulated seconds per NumPy run (default: --duration)")
    ap.add_argument("--cases", default="off,on", help="which cases: off, on or off,on")
    ap.add_argument("--trig", default="xla", choices=("xla", "fast"),
                    help="the JAX loop's sin/cos/atan2 ([sim] trig: birotor.trig)")
    ap.add_argument("--workers", type=int, default=0,
                    help="also fly each JAX batch as W chunks on a local Dask cluster of W worker "
                         "processes, as `birotor montecarlo --workers W` does (0: not)")
    ap.add_argument("--no-numba", action="store_true")
    ap.add_argument("--no-numpy", action="store_true")
    args = ap.parse_args(argv)
    here = Path(__file__).resolve().parent
    sys.path.insert(0, str(here.parent / "src"))
    sys.path.insert(0, str(here))
    import _scalar_mc as smc
    import jax

    from birotor.actuators import actuator_model
    from birotor.experiment import resolve
    from birotor.montecarlo.runner import Study, _vehicles, chunk_task, local_cluster, run_chunk
    from birotor.montecarlo.uncertainty import uncertainty_from_mapping
    from birotor.sensors import key_data

    sizes = [int(s) for s in args.sizes.split(",")]
    np_dur = args.duration if args.numpy_duration is None else args.numpy_duration
    t_start = time.perf_counter()
    mem = Memory()
    numba = None
    if not args.no_numba:
        try:
            import numba
        except ImportError:
            print("numba is not installed (pip install -e '.[bench]'): its rows are skipped")
    print(f"CBFL on eq. (91), {args.duration:g} s at 1 kHz per run, drawn masses (normal, 3 %), "
          f"from rest; JAX and numba best of {args.repeat}")
    print(f"  machine   {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
          f"jax {jax.__version__} ({jax.default_backend()}), numpy {np.__version__}, numba "
          + (f"{numba.__version__} with {numba.get_num_threads()} threads" if numba else "-"))
    try:
        print(f"  load      {' / '.join(f'{v:.2f}' for v in os.getloadavg())} (1/5/15 min, before)")
    except OSError:
        pass
    if args.no_numpy:
        print("  NumPy     skipped (--no-numpy)")
    else:
        print(f"  NumPy     one run per size, N <= {args.numpy_max_n}, {np_dur:g} s flights"
              + ("" if np_dur == args.duration else f" (CAPPED: --duration is {args.duration:g} s)"))
    if not mem.can_reset:
        print("  memory    /proc/self/clear_refs not writable: peaks are the process's peak so far")
    print()

    client = None
    if args.workers:
        from dask.distributed import Client

        client = Client(local_cluster(args.workers))
    res: dict[tuple[str, int, str], dict] = {}  # (case, n, who) -> {rate, t, peak, ...}
    checks: list[str] = []
    scaling: list[str] = []
    footprint: list[str] = []
    ok_all = True
    cases = [c for c in ("off", "on") if c in args.cases.split(",")]
    for case in cases:
        sections = {"vehicle": {"gamma_x": 0.5, "gamma_y": 0.5, "gamma_z": 0.5},
                    "sim": {"duration": args.duration, "trig": args.trig, "unroll": 1,  # as a study
                            "log_every": math.gcd(100, round(args.duration * 1000))},
                    **(ON if case == "on" else {})}
        spec = resolve(sections)
        unc = uncertainty_from_mapping(MASS, spec.vehicle, "bench")
        act = actuator_model(spec.the_plant)
        ctrl, ref = spec.controller, spec.trajectory
        n_steps = spec.sim.n_steps
        batch = nv = nv_full = None
        if numba is not None:
            ns = smc.build_mc(spec.vehicle, ctrl.gains, ref, spec.sim, act, spec.wind, spec.sensors,
                              jit=numba.njit)
            batch = smc.numba_batch(ns)
            t0 = time.perf_counter()
            batch(np.full(2, spec.vehicle.m), np.zeros((2, 12)), np.arange(2))
            print(f"  {case:>3}  numba compile (first call, 2 runs): {time.perf_counter() - t0:.1f} s; "
                  f"threading layer {numba.threading_layer()}")
        if not args.no_numpy:
            np_sim = dataclasses.replace(spec.sim, duration=np_dur, log_every=1)
            nv = smc.build_mc(spec.vehicle, ctrl.gains, ref, np_sim, act, spec.wind, spec.sensors,
                              vector=True)
            nv_full = nv if np_dur == args.duration else smc.build_mc(
                spec.vehicle, ctrl.gains, ref, spec.sim, act, spec.wind, spec.sensors, vector=True)
        if nv is not None:  # the NumPy loop's arrays at the largest N it flies (10 steps, untimed)
            n_fp = max([n for n in sizes if n <= args.numpy_max_n], default=0)
            if n_fp:
                short = smc.build_mc(spec.vehicle, ctrl.gains, ref, dataclasses.replace(
                    spec.sim, duration=10 * spec.sim.dt, log_every=1), act, spec.wind, spec.sensors,
                    vector=True)
                tracemalloc.start()
                smc.numpy_batch(short, np.full(n_fp, spec.vehicle.m), np.zeros((n_fp, 12)))
                _cur, fp = tracemalloc.get_traced_memory()
                tracemalloc.stop()
                footprint.append(f"  {case:>3}  NumPy loop, N = {n_fp}: {fp / 2**20:.1f} MiB of arrays at "
                                 "its peak (tracemalloc, 10 steps)")
        if batch is not None:
            d = max(int(spec.sensors.delay_steps), 1)
            nmax = max(sizes)
            io = nmax * (1 + 12 + 1 + 5 + 12 + 2) * 8 / 2**20  # masses, x0, seeds; integrals, final, S, E
            footprint.append(f"  {case:>3}  numba batch, N = {nmax}: {io:.1f} MiB of input/output arrays, "
                             f"plus one {d} x 12 delay line per trajectory in flight")
        first_rows = None
        for n in sizes:
            study = Study(spec, n, unc, chunk=n)
            steps = n * n_steps
            # ---- JAX ------------------------------------------------------------------------
            mem.begin()
            t0 = time.perf_counter()
            run_chunk(study, 0)
            first = time.perf_counter() - t0
            best, out = best_of(args.repeat, run_chunk, study, 0)
            peak, grow, oth = mem.end()
            t0 = time.perf_counter()
            _vehicles(study, study.chunk_runs(0))
            keys = np.stack([key_data(study.seed, i) for i in range(n)])
            t_py = time.perf_counter() - t0
            rows = out["rows"]
            masses = np.asarray(rows["p_m"], dtype=float)
            jI = np.stack([np.asarray(rows[k], dtype=float) for k in METRICS], 1)
            jS = np.array([STATUS_NAMES.index(s) for s in rows["status"]])
            if first_rows is None:
                first_rows = (jI, jS, masses, keys)
            res[case, n, "JAX"] = dict(t=best, rate=steps / best, peak=peak, grow=grow, I=jI, S=jS, oth=oth)
            print(f"  {case:>3}  N = {n:6d}  JAX    {best:8.3f} s  {steps / best / 1e6:7.3f} M traj-steps/s "
                  f"({best / steps * 1e9:6.0f} ns/traj-step; first call {first:.1f} s; incl. ~{t_py:.2f} s "
                  f"per-run Python: vehicle draws, checks, keys)  peak {peak:.0f} MiB (+{grow:.0f})"
                  f"  others {oth:.2f} CPU")
            if client is not None:  # ---- JAX on W worker processes, one chunk of N/W each ----
                wst = Study(spec, n, unc, chunk=-(-n // args.workers))
                payload = client.scatter([wst.payload()], broadcast=True)[0]
                fly = lambda wst=wst, payload=payload: client.gather(
                    [client.submit(chunk_task, payload, c, pure=False) for c in range(wst.n_chunks)])
                t0 = time.perf_counter()
                fly()
                first_w = time.perf_counter() - t0
                best_w, outs = best_of(args.repeat, fly)
                wI = np.concatenate([np.stack([np.asarray(o["rows"][k], dtype=float) for k in METRICS], 1)
                                     for o in outs])
                same = "bit for bit" if np.array_equal(wI, jI) else f"max rel. diff {rel(wI, jI):.1e}"
                if rel(wI, jI) > TOL_RUN:  # the workers must fly the single process's runs
                    same += " DISAGREE"
                    ok_all = False
                res[case, n, "JAX workers"] = dict(t=best_w, rate=steps / best_w)
                print(f"  {case:>3}  N = {n:6d}  JAX x{args.workers} {best_w:7.3f} s  "
                      f"{steps / best_w / 1e6:7.3f} M traj-steps/s "
                      f"({best_w / steps * 1e9:6.0f} ns/traj-step; "
                      f"{wst.n_chunks} chunks of {wst.chunk} on {args.workers} worker processes, first call "
                      f"{first_w:.1f} s; Table 4 integrals vs one process: {same})")
            x0 = np.zeros((n, 12))
            seeds = np.arange(n, dtype=np.int64)
            # ---- numba ----------------------------------------------------------------------
            if batch is not None:
                mem.begin()
                best_n, (nI, nF, nS, nE) = best_of(args.repeat, batch, masses, x0, seeds)
                peak, grow, oth = mem.end()
                res[case, n, "numba"] = dict(t=best_n, rate=steps / best_n, peak=peak, grow=grow, I=nI, S=nS,
                                             oth=oth)
                jw = res.get((case, n, "JAX workers"))
                print(f"  {case:>3}  N = {n:6d}  numba  {best_n:8.3f} s  {steps / best_n / 1e6:7.3f} M "
                      f"traj-steps/s ({best_n / steps * 1e9:6.0f} ns/traj-step, {numba.get_num_threads()} "
                      f"threads)  JAX/numba {best_n / best:.2f}"
                      + (f" (JAX x{args.workers}/numba {best_n / jw['t']:.2f})" if jw else "")
                      + f"  peak {peak:.0f} MiB (+{grow:.0f})  others {oth:.2f} CPU")
                if n == max(sizes) and numba.get_num_threads() > 1:  # what the threads give here
                    threads = numba.get_num_threads()
                    numba.set_num_threads(1)
                    mem.begin()
                    try:
                        t1, _ = best_of(1, batch, masses, x0, seeds)
                    finally:
                        numba.set_num_threads(threads)
                    oth1 = mem.end()[2]
                    scaling.append(f"  {case:>3}  N = {n:6d}: numba 1 thread {steps / t1 / 1e6:.3f} M "
                                   f"traj-steps/s (others {oth1:.2f} CPU), {threads} threads "
                                   f"{steps / best_n / 1e6:.3f} (others {oth:.2f} CPU): speed-up "
                                   f"{t1 / best_n:.2f}")
            # ---- NumPy ----------------------------------------------------------------------
            if nv is not None:
                if n > args.numpy_max_n:
                    print(f"  {case:>3}  N = {n:6d}  NumPy  skipped: N > --numpy-max-n {args.numpy_max_n}")
                else:
                    mem.begin()
                    t0 = time.perf_counter()
                    pI, pF, pS, pE = smc.numpy_batch(nv, masses, x0, seed=n)
                    t_np = time.perf_counter() - t0
                    peak, grow, oth = mem.end()
                    np_steps = n * nv.n_steps
                    res[case, n, "NumPy"] = dict(t=t_np, rate=np_steps / t_np, peak=peak, grow=grow,
                                                 I=pI if np_dur == args.duration else None, S=pS, oth=oth)
                    r_np = np_steps / t_np
                    print(f"  {case:>3}  N = {n:6d}  NumPy  {t_np:8.3f} s  {r_np / 1e6:7.3f} M traj-steps/s "
                          f"({1e9 / r_np:6.0f} ns/traj-step, 1 run"
                          + (f", {np_dur:g} s flights" if np_dur != args.duration else "")
                          + f")  JAX/NumPy {(steps / best) / r_np:.2f}  peak {peak:.0f} MiB "
                          f"(+{grow:.0f})  others {oth:.2f} CPU")
            sys.stdout.flush()
        # ---- agreement ----------------------------------------------------------------------
        checks.append(f"{case}:")
        if case == "off":
            # the baselines fly the very runs of the JAX chunks (same masses, deterministic)
            for n in sizes:
                j = res[case, n, "JAX"]
                for who in ("numba", "NumPy"):
                    r = res.get((case, n, who))
                    if r is None or r["I"] is None:
                        continue
                    d = rel(r["I"], j["I"])
                    same = bool(np.array_equal(r["S"], j["S"]))
                    good = d <= TOL_RUN and same
                    ok_all &= good
                    checks.append(f"  N = {n:6d}  {who:<5} vs JAX, run by run: Table 4 integrals max rel. "
                                  f"diff {d:.1e} (tol {TOL_RUN:g}), statuses {'equal' if same else 'DIFFER'}"
                                  f" -> {'AGREE' if good else 'DISAGREE'}")
        else:
            jI, jS, masses, keys = first_rows
            m = min(N_CHECK, len(masses))
            Z = smc.jax_normals(keys[:m], spec.sensors, spec.wind, n_steps)
            x0 = np.zeros((m, 12))
            got = {}
            if batch is not None:
                got["numba"] = batch(masses[:m], x0, np.arange(m), Z)
            if nv_full is not None:
                got["NumPy"] = smc.numpy_batch(nv_full, masses[:m], x0, Z=Z)
            for who, (I, _F, S, _E) in got.items():
                d = rel(I, jI[:m])
                same = bool(np.array_equal(S, jS[:m]))
                good = d <= TOL_RUN and same
                ok_all &= good
                checks.append(f"  runs 0-{m - 1}  {who:<5} with JAX's normals vs JAX, run by run: Table 4 "
                              f"integrals max rel. diff {d:.1e} (tol {TOL_RUN:g}), statuses "
                              f"{'equal' if same else 'DIFFER'} -> {'AGREE' if good else 'DISAGREE'}")
            for n in sizes:
                j = res[case, n, "JAX"]
                med_j = float(np.median(j["I"][:, 2:].sum(1)))
                sd_j = float(np.std(j["I"][:, 2:].sum(1)))
                spread = f"; std JAX {sd_j:.3g}"
                line = f"  N = {n:6d}  own random numbers: median int e^2 JAX {med_j:.4g}"
                stat = f"; completion JAX [{counts(j['S'])}]"
                for who in ("numba", "NumPy"):
                    r = res.get((case, n, who))
                    if r is None:
                        continue
                    if r["I"] is None:
                        line += f", {who} - (shorter flights)"
                        continue
                    med = float(np.median(r["I"][:, 2:].sum(1)))
                    d = abs(med - med_j) / med_j
                    same = bool(np.array_equal(np.bincount(r["S"], minlength=6),
                                               np.bincount(j["S"], minlength=6)))
                    good = d <= TOL_MEDIAN and same
                    ok_all &= good
                    line += f", {who} {med:.4g} ({d * 100:+.1f} %{'' if good else ' DISAGREE'})"
                    stat += f", {who} [{counts(r['S'])}]"
                    spread += f", {who} {float(np.std(r['I'][:, 2:].sum(1))):.3g}"
                checks.append(line + f" (tol {TOL_MEDIAN * 100:.0f} %)" + spread + stat)

    # ---- summary ----------------------------------------------------------------------------------
    print()
    print("summary: M trajectory-steps per second (JAX/x: the JAX rate over x's; below 1, x is faster)")
    hdr = f"  {'N':>6}  {'case':<4}{'JAX':>8}{'numba':>8}{'NumPy':>8}{'JAX/numba':>11}{'JAX/NumPy':>11}"
    print(hdr)
    for n in sizes:
        for case in cases:
            j = res[case, n, "JAX"]["rate"]
            nb = res.get((case, n, "numba"), {}).get("rate")
            npy = res.get((case, n, "NumPy"), {}).get("rate")
            f = lambda v: f"{v / 1e6:8.3f}" if v else f"{'-':>8}"
            g = lambda v, j=j: f"{j / v:11.2f}" if v else f"{'-':>11}"
            busy = [who for who in ("JAX", "numba", "NumPy")
                    if res.get((case, n, who), {}).get("oth", 0.0) > BUSY]  # (NaN: too short to say)
            print(f"  {n:6d}  {case:<4}{f(j)}{f(nb)}{f(npy)}{g(nb)}{g(npy)}"
                  + (f"   * other processes used > {BUSY:g} CPU during {', '.join(busy)}" if busy else ""))
    for n in sizes if len(cases) == 2 else ():
        if n == sizes[0]:
            print("  on/off throughput:")
        parts = []
        for who in ("JAX", "numba", "NumPy"):
            a, b = res.get(("on", n, who)), res.get(("off", n, who))
            if a and b:
                parts.append(f"{who} {a['rate'] / b['rate']:.2f}")
        print(f"    N = {n:6d}: " + ", ".join(parts))
    print("peak memory per measurement, MiB (resident high-water mark; in brackets its increase over "
          "the resident size before it):")
    for n in sizes:
        for case in cases:
            parts = [f"{who} {r['peak']:.0f} (+{r['grow']:.0f})" for who in ("JAX", "numba", "NumPy")
                     if (r := res.get((case, n, who)))]
            print(f"  N = {n:6d} {case:<4}: " + ", ".join(parts))
    peak_all = max(mem.overall, Memory._status("VmHWM") or 0.0)
    print(f"peak resident memory of the whole run: {peak_all:.0f} MiB (most of it JAX/XLA: the "
          "baselines' own arrays are small, and reuse memory the process already holds)")
    for line in footprint:
        print(line)
    if scaling:
        print("numba threads on this machine (same batch, the largest N):")
        for line in scaling:
            print(line)
    print()
    print("agreement of the baselines with the JAX batch")
    for line in checks:
        print(line)
    print(f"  verdict: {'AGREE' if ok_all else 'DISAGREE'}")
    if client is not None:
        print(f"JAX on {args.workers} worker processes (M traj-steps/s; its rate over numba's):")
        for n in sizes:
            for case in cases:
                jw, nb = res.get((case, n, "JAX workers")), res.get((case, n, "numba"))
                print(f"  {n:6d}  {case:<4}{jw['rate'] / 1e6:8.3f}"
                      + (f"{jw['rate'] / nb['rate']:8.2f}" if nb else ""))
        cluster = client.cluster
        client.close()
        cluster.close()
    try:
        load = " / ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:
        load = "?"
    print(f"total wall time {time.perf_counter() - t_start:.0f} s; load average at the end {load}")
    return 0 if ok_all else 1


if __name__ == "__main__":
    raise SystemExit(main())
