"""Benchmark of the birotor simulator: JAX single run, JAX batches, NumPy and numba baselines, CLI.

Run from the repository root::

    python benchmarks/bench_simulate.py            # full: 50 s flights, batches of 1,000 / 10,000
    python benchmarks/bench_simulate.py --quick    # smoke: 5 s flights, batches of 100 / 1,000

It prints one table, measured in one process (ratios are only meaningful within a run):

1. one 50 s CBFL flight along the paraboloid (eq. 91) at 1 kHz: the first call of the jitted
   single-run function (``birotor.make_flight`` jitted; before issue 19
   ``birotor.sim._compiled``: trace + compile + run, with JAX's own trace / lowering /
   XLA-compile durations), its run time once compiled (best of 3), and the wall time of the
   public ``birotor.simulate`` (run + conversion to NumPy, best of 3);
2. trajectory-steps per second of ``birotor.simulate_batch`` on batches of such flights with
   small random initial offsets (``log_every=100`` to bound memory; the Table 4 integrals are
   still accumulated at every step).  The batch function is compiled ahead of time first, so
   the timed call is run + conversion only (a compile during it would be reported);
3. the same closed loop as a plain Python loop on NumPy scalars, and
4. the same source compiled with numba ``@njit`` (scalars only), both from
   ``benchmarks/_scalar_model.py``; their Table 4 integrals and final state are compared with
   the JAX run;
5. two runs of the ``birotor simulate`` command (5 s flight) as subprocesses with a fresh
   persistent-compilation-cache folder (``BIROTOR_CACHE_DIR``): cold, then warm.

A "step" is one control step (1 ms of simulated time) of one trajectory.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import inspect
import math
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import jax
import jax.monitoring
import numpy as np

import birotor
import birotor.sim as bsim
from birotor.conventions import State, state_from_array

try:
    from birotor.sim import _compiled, _initial_state, stack_vehicles
except ImportError:  # since issue 19: birotor.sim is a package, gains are data, no padding
    from birotor.sim import stack_vehicles
    from birotor.sim.api import _initial_state

    _compiled = None

try:
    from _scalar_model import build_flight
except ImportError:  # imported as benchmarks.bench_simulate
    from benchmarks._scalar_model import build_flight

METRICS = ("int_u1_sq", "int_u2_sq", "int_ex_sq", "int_ey_sq", "int_ez_sq", "int_e_sq")
TOL = 1e-6
CLI_DURATION = 5.0


# ---- helpers ----------------------------------------------------------------------------------
class CompileLog:
    """Collects JAX's own compile-phase durations (jax.monitoring events)."""

    EVENTS = {
        "/jax/core/compile/jaxpr_trace_duration": "trace",
        "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
        "/jax/core/compile/backend_compile_duration": "compile",
    }

    def __init__(self) -> None:
        self.totals: dict[str, float] = {}
        jax.monitoring.register_event_duration_secs_listener(self)

    def __call__(self, event: str, duration: float, **_: Any) -> None:
        key = self.EVENTS.get(event)
        if key:
            self.totals[key] = self.totals.get(key, 0.0) + duration
            self.totals[key + "_max"] = max(self.totals.get(key + "_max", 0.0), duration)

    def take(self) -> dict[str, float]:
        out, self.totals = self.totals, {}
        return out


def timed(fn, *args) -> tuple[float, Any]:
    t0 = time.perf_counter()
    out = fn(*args)
    return time.perf_counter() - t0, out


def best_of(n: int, fn, *args) -> tuple[float, Any]:
    best, out = math.inf, None
    for _ in range(n):
        t, out = timed(fn, *args)
        best = min(best, t)
    return best, out


def initial_state(x0: Any) -> State:
    """The jitted run's initial-state argument: ``_initial_state`` gives a State or an array."""
    a = _initial_state(x0)
    return a if isinstance(a, State) else state_from_array(jax.numpy.asarray(a))


def _plant(v: Any) -> Any:
    """The run's plant argument: the paper's plant of ``v`` (a plain vehicle before issue 7)."""
    return bsim.PaperPlant(v) if hasattr(bsim, "PaperPlant") else v


def _keys(n: int | None) -> tuple:
    """The run's key argument (after the sensors came in), or nothing."""
    if _compiled is not None and "sensors" not in inspect.signature(_compiled).parameters:
        return ()
    from birotor.sensors import key_data

    k = key_data(0) if n is None else np.stack([key_data(0, i) for i in range(n)])
    return (jax.numpy.asarray(k),)


def single_run(ctrl: Any, ref: Any, cfg: Any) -> tuple[Any, tuple, str]:
    """The jitted function and arguments that run one flight the way ``birotor.simulate`` does.

    Copes with both forms of the internal ``_compiled``: ``(controller, reference, cfg,
    batched)`` (a single run is ``jit(run)``) and ``(controller, reference, cfg)`` (always
    ``jit(vmap(run))``; ``simulate`` then pads a batch of one to two, see ``_run_padded``).
    """
    x0 = initial_state(None)
    if _compiled is None:  # the whole flight, jitted, its gains as data (simulate flies it in segments)
        fn = jax.jit(bsim.make_flight(ref, cfg, limited=False))
        return fn, (ctrl, _plant(ctrl.vehicle), x0, *_keys(None)), "jit(flight), gains as data"
    if "batched" in inspect.signature(_compiled).parameters:
        return _compiled(ctrl, ref, cfg, False), (_plant(ctrl.vehicle), x0, *_keys(None)), "jit(run)"
    xs = jax.tree_util.tree_map(lambda a: a[None], x0)
    plants = stack_vehicles([ctrl.vehicle])
    desc = "jit(vmap(run)), batch of 1"
    if hasattr(bsim, "_run_padded"):  # simulate() pads odd batches by repeating the last run
        rep = lambda a: jax.numpy.concatenate([a, a], axis=0)
        xs, plants = jax.tree_util.tree_map(rep, xs), jax.tree_util.tree_map(rep, plants)
        desc = "jit(vmap(run)), batch of 1 padded to 2 as simulate() does"
    return _compiled(ctrl, ref, cfg), (plants, xs), desc


def batch_fn(ctrl: Any, ref: Any, cfg: Any, n: int) -> tuple[Any, tuple]:
    """The jitted batch function and arguments (shapes) that ``simulate_batch`` uses for ``n``.

    ``simulate_batch`` may pad a batch (to a multiple of ``BATCH_MULTIPLE`` runs, or to an even
    size in an older form); the arguments here have the padded size so that compiling them
    ahead of time warms exactly the executable the timed call uses.
    """
    if hasattr(bsim, "BATCH_MULTIPLE"):
        n += -n % int(bsim.BATCH_MULTIPLE)
    elif hasattr(bsim, "_run_padded"):
        n += n % 2
    plants = stack_vehicles([ctrl.vehicle] * n)
    xs = initial_state(np.zeros((n, 12)))
    if _compiled is None:
        fn = jax.jit(jax.vmap(bsim.make_flight(ref, cfg, limited=False), in_axes=(None, 0, 0, 0)))
        return fn, (ctrl, _plant(plants), xs, *_keys(n))
    if "batched" in inspect.signature(_compiled).parameters:
        return _compiled(ctrl, ref, cfg, True), (_plant(plants), xs, *_keys(n))
    return _compiled(ctrl, ref, cfg), (plants, xs)


def rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(b), 1e-300)


class Table:
    """Rows of (label, time s, steps/s, throughput relative to the compiled JAX single run)."""

    def __init__(self) -> None:
        self.rows: list[tuple[str, ...]] = []

    def section(self, title: str) -> None:
        self.rows.append((title,))

    def add(self, label: str, t: float | None = None, steps: float | None = None,
            ref_rate: float | None = None, note: str = "") -> None:
        ts = "" if t is None else f"{t:10.3f}"
        rate = None if (t is None or steps is None) else steps / t
        rs = "" if rate is None else f"{rate:12.4g}"
        xs = "" if (rate is None or ref_rate is None) else f"{rate / ref_rate:9.3g}"
        self.rows.append((label, ts, rs, xs, note))

    def print(self) -> None:
        w = max(len(r[0]) for r in self.rows if len(r) > 1) + 2
        head = f"  {'figure':<{w}}{'time [s]':>10}  {'steps/s':>12}  {'x JAX-1':>9}  note"
        print(head)
        print("  " + "-" * (len(head) + 20))
        for r in self.rows:
            if len(r) == 1:
                print(r[0])
            else:
                print(f"  {r[0]:<{w}}{r[1]:>10}  {r[2]:>12}  {r[3]:>9}  {r[4]}")


def machine_header(mode: str) -> None:
    import jaxlib

    try:
        import numba

        nb = numba.__version__
    except ImportError:
        nb = "not installed"
    print(f"birotor benchmark ({mode})")
    print(f"  date      {datetime.datetime.now().astimezone().isoformat(timespec='seconds')}")
    print(f"  machine   {platform.platform()}, {platform.machine()}, "
          f"{os.cpu_count()} CPUs (os.cpu_count), processor {platform.processor() or '?'}")
    print(f"  python    {platform.python_version()} ({platform.python_implementation()})")
    print(f"  versions  birotor {birotor.__version__}, jax {jax.__version__}, "
          f"jaxlib {jaxlib.__version__}, numpy {np.__version__}, numba {nb}")
    print(f"  jax       backend {jax.default_backend()}, devices {jax.devices()}, "
          f"x64 {jax.config.jax_enable_x64}")
    print(f"  load      {load_average()} (1/5/15 min, before the benchmark; other processes "
          "on the machine skew the figures)")


def load_average() -> str:
    try:
        return " / ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:
        return "?"


def batch_x0(n: int, seed: int) -> np.ndarray:
    """Small random initial offsets from rest at the origin: 0.1 m, 0.05 m/s, 0.02 rad(/s)."""
    rng = np.random.default_rng(seed)
    sigma = np.array([0.1, 0.05] * 3 + [0.02, 0.02] * 3)
    return rng.normal(size=(n, 12)) * sigma


def _hlo_op(line: str) -> str | None:
    """The opcode of one HLO instruction line ``%name = TYPE op(...)`` (TYPE may be a tuple)."""
    if " = " not in line:
        return None
    rest = line.split(" = ", 1)[1].lstrip()
    if rest.startswith("("):  # tuple type: skip to its closing parenthesis
        depth = 0
        for i, ch in enumerate(rest):
            depth += (ch == "(") - (ch == ")")
            if depth == 0:
                rest = rest[i + 1:]
                break
    else:
        rest = rest.split(" ", 1)[1] if " " in rest else ""
    m = re.match(r"\s*([a-z][\w\-]*)\(", rest)
    return m.group(1) if m else None


def xla_loop_stats(jitted, args: tuple, unroll: int, n_steps: int, run_s: float) -> str:
    """Kernels (fusions, copies, ...) in the body of the compiled time loop, per control step."""
    txt = jitted.lower(*args).compile().as_text()
    comps: dict[str, list[str]] = {}
    cur = None
    for line in txt.splitlines():
        m = re.match(r"^(?:ENTRY )?%?([\w.\-]+) \(.*\{$", line)
        if m:
            cur = m.group(1)
            comps[cur] = []
        elif line.startswith("}"):
            cur = None
        elif cur is not None:
            comps[cur].append(line)
    bodies = re.findall(r"body=%?([\w.\-]+)", txt)
    ops: dict[str, int] = {}
    for b in bodies:
        for line in comps.get(b, []):
            op = _hlo_op(line)
            if op:
                ops[op] = ops.get(op, 0) + 1
    ops = {k: v for k, v in ops.items()
           if k not in ("get-tuple-element", "tuple", "parameter", "constant", "bitcast")}
    kernels = sum(ops.values())
    per_step_ns = run_s / n_steps * 1e9
    per_step_k = kernels / unroll
    top = ", ".join(f"{k} {v}" for k, v in sorted(ops.items(), key=lambda kv: -kv[1])[:4])
    return (f"XLA time-loop body ({len(bodies)} while loop(s), {unroll} control steps per "
            f"iteration): {kernels} kernels ({top}), i.e. {per_step_k:.0f} per control step. "
            f"At {per_step_ns:.0f} ns per step that is ~{per_step_ns / max(per_step_k, 1):.0f} "
            "ns per kernel (the scalar numba step does all of it in well under a microsecond): "
            "per-kernel dispatch in the loop, not arithmetic, dominates the single run")


def run_cli(duration: float) -> tuple[list[float] | None, str]:
    exe = shutil.which("birotor")
    if exe is None:
        return None, "birotor command not found"
    with tempfile.TemporaryDirectory(prefix="birotor-bench-") as tmp:
        cache = Path(tmp) / "jax-cache"
        env = dict(os.environ, BIROTOR_CACHE_DIR=str(cache))
        times = []
        for i in range(2):
            cmd = [exe, "simulate", "--controller", "cbfl", "--trajectory", "paraboloid",
                   "--duration", f"{duration:g}", "--out", str(Path(tmp) / f"run{i}")]
            t0 = time.perf_counter()
            try:
                p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
            except (OSError, subprocess.TimeoutExpired) as e:
                return None, f"{type(e).__name__}: {e}"
            times.append(time.perf_counter() - t0)
            if p.returncode != 0:
                lines = (p.stderr or p.stdout).strip().splitlines()
                return None, f"rc={p.returncode}: {lines[-1] if lines else ''}"[:120]
        n = sum(1 for f in cache.rglob("*") if f.is_file()) if cache.exists() else 0
    return times, f"{n} file(s) in the fresh persistent cache after the runs"


# ---- main ---------------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="smoke run: 5 s flights, batches of 100 and 1,000")
    ap.add_argument("--no-cli", action="store_true", help="skip the CLI row")
    args = ap.parse_args(argv)
    # birotor.simulate runs in float64 under its own context; the internal functions timed here
    # (_compiled, _initial_state) are called directly, so the benchmark turns float64 on itself
    jax.config.update("jax_enable_x64", True)
    duration = 5.0 if args.quick else 50.0
    batches = (100, 1000) if args.quick else (1000, 10000)
    t_start = time.perf_counter()

    mode = "quick: 5 s flights" if args.quick else "full: 50 s flights"
    machine_header(f"{mode}, CBFL on the paraboloid of eq. 91 at 1 kHz")
    log = CompileLog()

    vehicle = birotor.paper_vehicle()
    ctrl = birotor.make_controller("cbfl", vehicle)
    ref = birotor.make_reference("paraboloid")
    cfg = birotor.SimConfig(duration=duration)
    n_steps = cfg.n_steps
    tab = Table()
    notes: list[str] = []

    # 1. single flight ----------------------------------------------------------------------------
    fn, fargs, how = single_run(ctrl, ref, cfg)
    tab.section(f"1. JAX, one {duration:g} s flight ({n_steps:,} steps, log every step, "
                f"unroll={cfg.unroll}; {how})")
    log.take()
    t_first, _ = timed(lambda: jax.block_until_ready(fn(*fargs)))
    ev = log.take()
    t_run, out = best_of(3, lambda: jax.block_until_ready(fn(*fargs)))
    rate_jax = n_steps / t_run
    tab.add("first call: trace + compile + run", t_first)
    tab.add("  JAX's own: trace / lower to StableHLO / XLA compile", None,
            note=" / ".join(f"{ev.get(k, 0.0):.3f}" for k in ("trace", "lower", "compile")) + " s")
    tab.add("compile = first call - run", t_first - t_run)
    tab.add("run, compiled (best of 3)", t_run, n_steps, rate_jax,
            note=f"{t_run / n_steps * 1e6:.2f} us/step")
    t_sim, res = best_of(3, birotor.simulate, ctrl, ref, cfg)
    tab.add("birotor.simulate() wall, compiled (best of 3)", t_sim, n_steps, rate_jax,
            note=f"minus run = {t_sim - t_run:+.3f} s (to NumPy + metrics, within noise); "
                 f"status {res.status_enum().name}")
    # the same flight logging every 10th step (the Table 4 integrals still use every step)
    cfg10 = dataclasses.replace(cfg, log_every=10)
    fn10, fargs10, _ = single_run(ctrl, ref, cfg10)
    jax.block_until_ready(fn10(*fargs10))
    t_run10, _ = best_of(3, lambda: jax.block_until_ready(fn10(*fargs10)))
    tab.add("run, compiled, log_every=10 (best of 3)", t_run10, n_steps, rate_jax,
            note=f"{t_run10 / n_steps * 1e6:.2f} us/step; logging every step costs "
                 f"{(t_run - t_run10) / n_steps * 1e6:.2f} us/step")
    if _compiled is not None and "batched" not in inspect.signature(_compiled).parameters:
        # for comparison: the same single run without vmap/padding, plain jit(run)
        f1 = jax.jit(bsim._make_run(ctrl, ref, cfg))
        a1 = (ctrl.vehicle, initial_state(None))
        t1_first, _ = timed(lambda: jax.block_until_ready(f1(*a1)))
        t1_run, _ = best_of(3, lambda: jax.block_until_ready(f1(*a1)))
        tab.add("for comparison: plain jit(run), no vmap: first call", t1_first)
        tab.add("for comparison: plain jit(run), no vmap: run (best of 3)", t1_run, n_steps,
                rate_jax, note=f"{t1_run / n_steps * 1e6:.2f} us/step")
    log.take()
    try:
        notes.append(xla_loop_stats(fn, fargs, cfg.unroll, n_steps, t_run))
    except Exception as e:  # analysis is a bonus; never fail the benchmark on it
        notes.append(f"XLA cost analysis unavailable: {type(e).__name__}: {e}")
    if log.take().get("compile"):
        notes.append("  (lower().compile() for this analysis compiled the single run once more: "
                     "the jit call's executable is not reused by the AOT path)")
    jax_metrics = {k: float(res.metrics[k]) for k in METRICS}
    jax_final = np.asarray(res.final_state, dtype=float)
    del out

    # 2. batches ----------------------------------------------------------------------------------
    cfg_b = birotor.SimConfig(duration=duration, log_every=100)
    tab.section(f"2. JAX simulate_batch, {duration:g} s flights, log_every=100 (memory), "
                "random initial offsets")
    for n in batches:
        x0b = batch_x0(n, seed=n)
        fb, bargs = batch_fn(ctrl, ref, cfg_b, n)
        log.take()
        t_c, _ = timed(lambda fb=fb, bargs=bargs: fb.lower(*bargs).compile())
        log.take()
        t_b, rb = timed(birotor.simulate_batch, ctrl, ref, cfg_b, None, x0b)
        # a compile of the simulation itself takes seconds; eager padding/slicing ops take ms
        ev_b = log.take()
        recompiled = ev_b.get("compile_max", 0.0)
        recompiled = recompiled if recompiled > 0.5 else 0.0
        small = ev_b.get("compile", 0.0) - recompiled
        if recompiled and n * cfg_b.n_steps <= 10**8:  # warm-up missed: time it again, cached
            del rb
            t_b, rb = timed(birotor.simulate_batch, ctrl, ref, cfg_b, None, x0b)
            recompiled = -recompiled
        steps = n * cfg_b.n_steps
        st = np.bincount(np.asarray(rb.status, dtype=int), minlength=5)
        e_sq = np.asarray(rb.metrics["int_e_sq"])
        tab.add(f"batch {n:,}: trace + compile (ahead of time)", t_c)
        tab.add(f"batch {n:,}: simulate_batch wall", t_b, steps, rate_jax,
                note=f"{t_b / steps * 1e9:.0f} ns/traj-step; status OK/SAT/NAN/DIV/SING "
                     f"{'/'.join(str(int(s)) for s in st)}; int_e_sq {e_sq.min():.4g}.."
                     f"{e_sq.max():.4g}" + (f"; RECOMPILED in the timed call ({recompiled:.1f} s)"
                                            if recompiled > 0 else "")
                     + (f"; timed twice (1st call compiled, {-recompiled:.1f} s)"
                        if recompiled < 0 else "")
                     + (f"; incl. {small:.2f} s compiling small eager ops (batch padding)"
                        if small > 0.05 else ""))
        del rb

    # 3. / 4. scalar baselines ---------------------------------------------------------------------
    x0s = (0.0,) * 12
    agree: dict[str, tuple[tuple[float, ...], np.ndarray, int, int]] = {}
    tab.section("3. plain Python loop on NumPy scalars (same closed loop), one flight")
    f_np = build_flight(ctrl.vehicle, ctrl.gains, ref, cfg, jit=None)
    t_np, (I_np, fs_np, st_np, ek_np) = timed(f_np, x0s)
    agree["NumPy"] = (tuple(float(v) for v in I_np), np.array(fs_np, dtype=float), st_np, ek_np)
    tab.add("NumPy scalar loop (1 run)", t_np, n_steps, rate_jax,
            note=f"{t_np / t_run:.1f}x the JAX run time")

    tab.section("4. numba @njit, scalars only (same source), one flight")
    try:
        import numba
    except ImportError:
        numba = None
        tab.add("numba not available")
    if numba is not None:
        f_nb = build_flight(ctrl.vehicle, ctrl.gains, ref, cfg, jit=numba.njit)
        t_nb_first, _ = timed(f_nb, x0s)
        t_nb, (I_nb, fs_nb, st_nb, ek_nb) = best_of(3, f_nb, x0s)
        agree["numba"] = (tuple(float(v) for v in I_nb), np.array(fs_nb, dtype=float),
                          st_nb, ek_nb)
        tab.add("numba compile = first call - run", t_nb_first - t_nb)
        tab.add("numba run, compiled (best of 3)", t_nb, n_steps, rate_jax,
                note=f"JAX run takes {t_run / t_nb:.1f}x this; {t_nb / n_steps * 1e9:.0f} "
                     "ns/step, 1 thread")

    # 5. CLI --------------------------------------------------------------------------------------
    tab.section(f"5. CLI cold start: birotor simulate --controller cbfl --trajectory paraboloid "
                f"--duration {CLI_DURATION:g} (subprocess)")
    if args.no_cli:
        tab.add("CLI skipped (--no-cli)")
    else:
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, "-c", "import birotor.sim"],
                           capture_output=True)
        t_imp = time.perf_counter() - t0
        tab.add("python -c 'import birotor.sim' (import floor)", t_imp,
                note="" if p.returncode == 0 else f"rc={p.returncode}")
        times, msg = run_cli(CLI_DURATION)
        if times is None:
            tab.add("CLI not available", note=msg)
        else:
            tab.add("CLI run 1 (fresh persistent cache)", times[0])
            tab.add("CLI run 2 (same cache)", times[1],
                    note=f"{msg}; run 1 - run 2 = {times[0] - times[1]:.2f} s")

    # ---- print -----------------------------------------------------------------------------------
    print()
    print("  'x JAX-1' = steps/s relative to the compiled JAX single run of row 1 "
          f"({rate_jax:,.0f} steps/s); all figures from this one run")
    tab.print()

    print()
    print(f"agreement with the JAX single flight (Table 4 integrals, relative difference; "
          f"tolerance {TOL:g})")
    names = list(agree)
    print(f"  {'metric':<12}{'JAX':>22}" + "".join(f"{n + ' rel.diff':>18}" for n in names))
    worst = {n: 0.0 for n in names}
    for i, k in enumerate(METRICS):
        vals = []
        for n in names:
            I = agree[n][0]
            v = sum(I[2:5]) if k == "int_e_sq" else I[i]
            r = rel(v, jax_metrics[k])
            worst[n] = max(worst[n], r)
            vals.append(f"{r:18.2e}")
        print(f"  {k:<12}{jax_metrics[k]:22.12g}" + "".join(vals))
    fs_line = "".join(f"{float(np.max(np.abs(agree[n][1] - jax_final))):18.2e}" for n in names)
    print(f"  {'final state':<12}{'max |diff|':>22}" + fs_line)
    jax_end = int(round(float(res.end_time) / cfg.dt))
    print(f"  {'status/end':<12}{res.status_enum().name + '/' + str(jax_end):>22}"
          + "".join(f"{birotor.Status(agree[n][2]).name + '/' + str(agree[n][3]):>18}"
                    for n in names))
    ok = all(w <= TOL for w in worst.values()) and all(
        agree[n][2] == int(res.status) and agree[n][3] == jax_end for n in names)
    print("  verdict: " + ("AGREE" if ok else "DISAGREE") + " (worst: " + ", ".join(
        f"{n} {w:.1e}" for n, w in worst.items()) + ")")

    print()
    print("notes")
    for n in notes:
        print("  " + n)
    print(f"  total benchmark wall time {time.perf_counter() - t_start:.0f} s; load average at "
          f"the end {load_average()}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
