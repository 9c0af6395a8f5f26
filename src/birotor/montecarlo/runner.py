"""Monte-Carlo studies: many closed-loop flights of drawn vehicles, in chunks, on one process or
on a Dask cluster, with the same answer either way.

A study is a resolved run (controller with its *nominal* vehicle, path, settings, plant kind,
initial state), a number of runs ``n``, a seed and an :class:`~birotor.montecarlo.uncertainty.
Uncertainty`.  Run ``i`` flies the plant of the vehicle drawn for ``i``
(:meth:`Uncertainty.draw`); the controller keeps the nominal vehicle.

**Chunks.** Runs ``[c k, (c + 1) k)`` form chunk ``c`` (``k`` the chunk size), flown as one
batch (:func:`birotor.sim.simulate_batch`) of exactly ``k`` runs: a last, short chunk and the
runs whose draw is not a valid vehicle are filled with the nominal vehicle (flown, then
dropped), so every chunk reuses one compiled batch.  A batch equals a loop of single runs bit for
bit, so a run's row does not depend on the chunk size or on which worker flew it.  Each finished
chunk is written at once (``chunks/chunk-<c>.parquet``, atomically) with the study's fingerprint
(the SHA-256 of its resolved configuration); ``--resume`` flies only the chunks that are missing,
and the assembled ``runs.parquet`` is the same as that of an uninterrupted study.

**Dask.** With a cluster, each chunk is one task (:func:`chunk_task`: the study travels as its
JSON-friendly configuration and is resolved again in the worker); results are written by chunk
index, never by completion order.  :func:`local_cluster` starts worker processes (``spawn``,
one thread each, XLA limited to one thread each).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import math
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from birotor import outdir
from birotor.actuators import ActuatorModel, actuator_model
from birotor.catalog import MC_AUTO_CHUNK, MC_CHUNK, MC_MAX_RUNS
from birotor.config import ConfigError, file_label
from birotor.conventions import ACTUATOR_NAMES, INPUT_NAMES
from birotor.experiment import RunSpec, dump_json, resolve
from birotor.files import atomic_path
from birotor.metrics import METRIC_KEYS
from birotor.montecarlo.uncertainty import Uncertainty, uncertainty_from_mapping
from birotor.noise import key_data
from birotor.sim import SimConfig, simulate_batch, stack_vehicles
from birotor.vehicle import Vehicle

#: Most runs of a study (a sanity bound: 1e7 runs of the paper's 50 s is a month on one core).
MAX_RUNS = MC_MAX_RUNS
#: Default runs per chunk (a batch of this many flights: about 60 MB of logged rows).
CHUNK = MC_CHUNK
#: Most logged rows per run in a study (the logging interval is chosen to keep at most this).
MAX_ROWS = 1000
#: The response of each run (:func:`birotor.metrics.response_metrics` of its logged error, the
#: rows it flew; NaN for an invalid draw): ``oscillating`` is 1 or 0, the period NaN where none.
RESPONSE_COLUMNS = ("settling_time_s", "overshoot_m", "oscillating", "oscillation_amplitude_m",
                    "oscillation_period_s")
#: Columns of ``runs.parquet`` besides the drawn parameters (``p_<name>``) and the metrics.
BASE_COLUMNS = ("run", "status", "reason", "end_time", "saturated_fraction",
                *(f"clipped_{a}" for a in ACTUATOR_NAMES),
                *(f"unallocated_{q}_{u}" for q in ("rms", "max") for u in INPUT_NAMES))


def study_log_every(cfg: SimConfig) -> int:
    """The smallest logging interval that keeps at most :data:`MAX_ROWS` rows per run (a divisor
    of the number of steps)."""
    n = cfg.n_steps
    d = max(1, math.ceil(n / MAX_ROWS))
    while n % d:
        d += 1
    return d


@dataclasses.dataclass(frozen=True)
class Study:
    """A resolved Monte-Carlo study (see the module's docstring)."""

    spec: RunSpec
    n: int
    uncertainty: Uncertainty
    chunk: int = CHUNK
    keep_series: int = 0  # runs 0 .. keep_series-1 keep their time series

    def __post_init__(self) -> None:
        for name, v, lo, hi in (("n", self.n, 1, MAX_RUNS), ("chunk", self.chunk, 1, 100_000),
                                ("keep_series", self.keep_series, 0, MAX_RUNS)):
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise ConfigError(f"Monte-Carlo study: '{name}' must be an integer in [{lo}, {hi}], "
                                  f"got {v!r}")
        if self.keep_series > self.n:
            raise ConfigError(f"Monte-Carlo study: 'keep_series' ({self.keep_series}) exceeds the "
                              f"number of runs ({self.n})")

    @property
    def seed(self) -> int:
        return self.spec.seed

    @property
    def sim(self) -> SimConfig:
        """The settings the runs fly with: the run's, logging only the position error (at most
        :data:`MAX_ROWS` rows per run: the kept series, and every run's response metrics,
        :data:`RESPONSE_COLUMNS`).  One compiled batch serves every chunk, and the metrics do not
        depend on what is logged."""
        return dataclasses.replace(self.spec.sim, series="error")

    @property
    def n_chunks(self) -> int:
        return -(-self.n // self.chunk)

    def chunk_runs(self, c: int) -> range:
        return range(c * self.chunk, min(self.n, (c + 1) * self.chunk))

    def to_dict(self) -> dict[str, Any]:
        """The resolved study, JSON-friendly (its run, the draws, the chunking)."""
        run = self.spec.to_dict()
        run["sim"] = dataclasses.asdict(self.sim)  # what the runs fly (what they log included)
        return {"run": run, "n": self.n, "seed": self.seed, "chunk": self.chunk,
                "keep_series": self.keep_series, "uncertainty": self.uncertainty.to_dict()}

    def payload(self) -> dict[str, Any]:
        """:meth:`to_dict` as a worker resolves it: the vehicle by its values (a worker need
        not see the vehicle file)."""
        d = self.to_dict()
        d["run"]["vehicle"].pop("file", None)
        return d

    @property
    def fingerprint(self) -> str:
        """SHA-256 of what determines the runs' results (not the chunk size, which does not)."""
        d = self.payload()
        d.pop("chunk")
        d["uncertainty"].pop("source", None)
        # what the runs log does not change their results: the logging as it was before every
        # study logged the error (for RESPONSE_COLUMNS), so studies flown before still resume
        d["run"]["sim"]["series"] = "error" if self.keep_series else "none"
        return hashlib.sha256(dump_json(d).encode()).hexdigest()

    @property
    def columns(self) -> tuple[str, ...]:
        return (*BASE_COLUMNS[:1], *(f"p_{k}" for k in self.uncertainty.names), *BASE_COLUMNS[1:],
                *METRIC_KEYS, *RESPONSE_COLUMNS)


def study_from_dict(d: dict[str, Any]) -> Study:
    """The study of :meth:`Study.payload` (how a Dask worker gets it)."""
    spec = resolve(d["run"], source="Monte-Carlo study")
    unc = d["uncertainty"]
    params = unc.get("parameters", {})
    uncertainty = uncertainty_from_mapping({"parameters": params} if params else {}, spec.vehicle,
                                           unc.get("source", "uncertainty"), actuator_model(spec.the_plant))
    return Study(spec, int(d["n"]), uncertainty, int(d["chunk"]), int(d["keep_series"]))


def draw_runs(study: Study, runs: Sequence[int]) -> tuple[list[Vehicle], list[dict[str, float]], list[str],
                                                         list[ActuatorModel]]:
    """The vehicle of each run (the nominal one where a draw is invalid), the drawn values, the
    reason a draw is invalid (``""`` if valid) and the actuator model of each run."""
    nominal = study.spec.vehicle
    nominal_act = actuator_model(study.spec.the_plant)
    sim = study.spec.sim
    vehicles, values, why, acts = [], [], [], []
    for i in runs:
        vals = study.uncertainty.draw(study.seed, i)
        v, reason = study.uncertainty.vehicle(nominal, vals)
        a, why_a = study.uncertainty.actuators(nominal_act, vals)
        if v is not None and a is None:
            v, reason = None, why_a
        if v is not None and study.uncertainty.dists:
            try:  # a vehicle the plant cannot fly (MuJoCo cannot build it) is not flown either
                study.spec.the_plant.replace_vehicle(v).check(sim.dt, sim.substeps, f"run {i}")
            except ConfigError as exc:
                v, reason = None, f"the drawn vehicle cannot be built by the plant: {exc}"
        vehicles.append(nominal if v is None else v)
        acts.append(nominal_act if v is None or a is None else a)
        values.append(vals)
        why.append(reason)
    return vehicles, values, why, acts


def run_chunk(study: Study, c: int) -> dict[str, Any]:
    """Fly chunk ``c``: its rows (one per run, the columns of :attr:`Study.columns`) and the time
    series of its kept runs (``series_run``, ``series_t``, ``series_error``)."""
    runs = study.chunk_runs(c)
    if not len(runs):
        raise ValueError(f"chunk {c} of a study of {study.n} runs in chunks of {study.chunk} is empty")
    vehicles, values, why, acts = draw_runs(study, runs)
    k = study.chunk
    vehicles = vehicles + [study.spec.vehicle] * (k - len(vehicles))  # one compiled batch shape
    spec = study.spec
    plant = spec.the_plant.replace_vehicle(stack_vehicles(vehicles))
    if study.uncertainty.draws_actuators:  # the drawn actuator numbers, one per run (padded)
        plant = plant.replace_params(acts + [actuator_model(spec.the_plant)] * (k - len(acts)))
    x0 = np.tile(np.asarray(spec.x0, dtype=float), (k, 1))
    keys = np.stack([key_data(study.seed, i) for i in runs] + [key_data(study.seed, 0)] * (k - len(runs)))
    res = simulate_batch(spec.controller, spec.trajectory, study.sim, plant, x0, sensors=spec.sensors,
                         keys=keys, wind=spec.wind)
    m = len(runs)
    statuses = res.statuses()
    rows: dict[str, Any] = {"run": np.asarray(list(runs), dtype=np.int64)}
    for name in study.uncertainty.names:
        rows[f"p_{name}"] = np.asarray([v[name] for v in values], dtype=float)
    invalid = np.asarray([bool(w) for w in why])
    rows["status"] = np.asarray(["invalid" if bad else str(statuses[j]) for j, bad in enumerate(invalid)],
                                dtype=object)
    rows["reason"] = np.asarray([w if w else res.reason(j) for j, w in enumerate(why)], dtype=object)
    nan = lambda a: np.where(invalid, np.nan, np.asarray(a, dtype=float)[:m])
    rows["end_time"] = nan(res.end_time)
    rows["saturated_fraction"] = nan(np.asarray(res.saturated_steps, dtype=float) / spec.sim.n_steps)
    for j, name in enumerate(ACTUATOR_NAMES):  # the fraction of the steps each actuator was clipped
        rows[f"clipped_{name}"] = nan(np.asarray(res.clipped_steps, dtype=float)[:, j] / spec.sim.n_steps)
    for q, arr in (("rms", res.unallocated_rms), ("max", res.unallocated_max)):  # the wrench not met
        for j, name in enumerate(INPUT_NAMES):
            rows[f"unallocated_{q}_{name}"] = nan(np.asarray(arr, dtype=float)[:, j])
    for key in METRIC_KEYS:
        rows[key] = nan(res.metrics[key])
    rows.update(_responses(res, m, invalid))
    keep = [j for j, i in enumerate(runs) if i < study.keep_series and not invalid[j]]
    t = np.asarray(res.t, dtype=float)[0]  # the same logged times in every run (none unlogged)
    if keep:
        err = np.where(np.asarray(res.valid)[keep], np.asarray(res.position_error)[keep], np.nan)
    else:
        err = np.zeros((0, t.shape[-1]))
    return {"rows": rows, "series_run": np.asarray([runs[j] for j in keep], dtype=np.int64),
            "series_t": t, "series_error": err}


def _responses(res: Any, m: int, invalid: np.ndarray) -> dict[str, np.ndarray]:
    """:data:`RESPONSE_COLUMNS` of the first ``m`` runs of a batch, from their valid error rows."""
    from birotor.metrics import response_metrics

    out = {k: np.full(m, np.nan) for k in RESPONSE_COLUMNS}
    t, valid, err = np.asarray(res.t, dtype=float), np.asarray(res.valid), res.error_rows
    if err is None or err.shape[-2] == 0:
        return out
    for j in range(m):
        ok = valid[j]
        if invalid[j] or not ok.any():
            continue
        r = response_metrics(t[j][ok], err[j][ok])
        osc = r["oscillation"]
        out["settling_time_s"][j] = np.nan if r["settling_time_s"] is None else r["settling_time_s"]
        out["overshoot_m"][j] = r["overshoot_m"]
        out["oscillating"][j] = float(bool(osc["oscillating"]))
        out["oscillation_amplitude_m"][j] = osc["amplitude_m"]
        out["oscillation_period_s"][j] = np.nan if osc["period_s"] is None else osc["period_s"]
    return out


def chunk_task(study_dict: dict[str, Any], c: int) -> dict[str, Any]:
    """:func:`run_chunk` from the study's :meth:`~Study.payload` (a Dask task; resolved in the
    worker)."""
    return run_chunk(study_from_dict(study_dict), c)


# --------------------------------------------------------------------------------------------
# Files: chunks, resume, assembly
# --------------------------------------------------------------------------------------------


def _pa():
    import pyarrow as pa
    import pyarrow.parquet as pq

    return pa, pq


def chunk_path(out: Path, c: int) -> Path:
    return out / "chunks" / f"chunk-{c:06d}.parquet"


def series_path(out: Path, c: int) -> Path:
    return out / "chunks" / f"series-{c:06d}.npz"


def _table(rows: dict[str, Any], columns: tuple[str, ...], fingerprint: str):
    pa, _ = _pa()
    arrays = []
    for name in columns:
        v = rows[name]
        arrays.append(pa.array(list(v), type=pa.string()) if v.dtype == object else pa.array(v))
    first = int(rows["run"][0]) if len(rows["run"]) else -1
    return pa.table(arrays, names=list(columns),
                    metadata={"birotor_study": fingerprint, "birotor_first_run": str(first)})


def write_chunk(out: Path, study: Study, c: int, result: dict[str, Any]) -> None:
    """Write chunk ``c``'s rows and kept series, each atomically (series first: a chunk file on
    disk means its series are too)."""
    _, pq = _pa()
    outdir.subdir(out, "chunks")
    with atomic_path(series_path(out, c)) as tmp, open(tmp, "wb") as f:
        np.savez(f, run=result["series_run"], t=result["series_t"], error=result["series_error"])
    with atomic_path(chunk_path(out, c)) as tmp:
        pq.write_table(_table(result["rows"], study.columns, study.fingerprint), tmp)


def _chunk_intact(out: Path, study: Study, c: int) -> bool:
    """Whether chunk ``c``'s files read back whole: every page of the rows (not the footer
    alone) with the runs of the chunk in order, and every array of the series.  A damaged or
    torn chunk is flown again."""
    _, pq = _pa()
    try:
        table = pq.read_table(chunk_path(out, c))
        if table.column("run").to_pylist() != list(study.chunk_runs(c)):
            return False
        names = tuple(table.column_names)
        if names != study.columns and names != study.columns[: -len(RESPONSE_COLUMNS)]:
            return False  # (a chunk from before RESPONSE_COLUMNS is kept: assemble fills them NaN)
        with np.load(series_path(out, c)) as z:
            for k in ("run", "t", "error"):
                z[k]  # noqa: B018 - reads (and checks the CRC of) each array
    except Exception:  # noqa: BLE001 - any damage (OSError, ArrowInvalid, BadZipFile...): fly again
        return False
    return True


def done_chunks(out: Path, study: Study) -> set[int]:
    """The chunks of this study already on disk and intact (``--resume``); a chunk of another
    study, or of this study chunked differently, is an error naming the folder."""
    _, pq = _pa()
    done = set()
    chunks = out / "chunks"
    if chunks.is_symlink() or not chunks.is_dir():
        return done
    for c in range(study.n_chunks):
        p = chunk_path(out, c)
        if not p.is_file() or p.is_symlink():
            continue
        try:
            meta = pq.read_schema(p).metadata or {}
            num_rows = pq.read_metadata(p).num_rows
        except Exception as exc:  # noqa: BLE001 - a torn or foreign file: fly the chunk again
            del exc
            continue
        fp = meta.get(b"birotor_study", b"").decode()
        if fp != study.fingerprint:
            raise ConfigError(f"--resume: {file_label(out)} holds chunks of another study (its "
                              "configuration, seed, number of runs or uncertainty differ); use another "
                              "--out, or run without --resume to start again")
        runs = study.chunk_runs(c)
        first = meta.get(b"birotor_first_run", b"-1").decode()
        if first != str(runs[0]) or num_rows != len(runs):
            raise ConfigError(f"--resume: the chunks in {file_label(out)} were written with another "
                              f"--chunk: chunk {c} holds {num_rows} runs from run {first}, with --chunk "
                              f"{study.chunk} it would hold {len(runs)} runs from run {runs[0]}; resume "
                              "with the chunk size of the interrupted study (its run.json), or start again")
        if not series_path(out, c).is_file() or not _chunk_intact(out, study, c):
            continue
        done.add(c)
    return done


#: What a finished study writes beside its chunks (removed when a study starts again, so that a
#: study that does not finish leaves no outputs of an earlier one).
OUTPUTS = ("runs.parquet", "summary.json", "summary.md", "series.npz", "run.json",
           "mc-histograms.png", "mc-histograms.svg", "mc-envelope.png", "mc-envelope.svg")


def clear_chunks(out: Path, chunks: bool = True) -> None:
    """Remove the outputs of an earlier study in ``out`` and (``chunks``) its chunks (a study
    started again), never through a symbolic link (:mod:`birotor.outdir`): a linked ``chunks/``
    is refused."""
    if chunks:
        d = outdir.subdir(out, "chunks")
        for p in d.iterdir():
            if p.name.startswith(("chunk-", "series-")):
                outdir.remove(out, Path("chunks") / p.name)
    for name in OUTPUTS:
        outdir.remove(out, name)


def _with_responses(pa: Any, table: Any) -> Any:
    """A chunk's table with :data:`RESPONSE_COLUMNS`: NaN where it was written before them."""
    for name in RESPONSE_COLUMNS:
        if name not in table.column_names:
            table = table.append_column(name, pa.array(np.full(table.num_rows, np.nan)))
    return table


def assemble(out: Path, study: Study) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Read every chunk in run order: the columns of ``runs.parquet`` and the kept series."""
    pa, pq = _pa()
    tables = [_with_responses(pa, pq.read_table(chunk_path(out, c))) for c in range(study.n_chunks)]
    table = pa.concat_tables(tables).replace_schema_metadata({"birotor_study": study.fingerprint})
    if table.column("run").to_pylist() != list(range(study.n)):  # never a row twice or missing
        raise ValueError(f"the chunks in {out} do not hold runs 0..{study.n - 1} in order")
    with atomic_path(out / "runs.parquet") as tmp:
        pq.write_table(table, tmp)
    cols = {name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names}
    runs, errs, t = [], [], np.zeros(0)
    for c in range(study.n_chunks):
        with np.load(series_path(out, c)) as z:
            if z["run"].size:
                runs.append(z["run"])
                errs.append(z["error"])
                t = z["t"]
    series = {"run": np.concatenate(runs) if runs else np.zeros(0, dtype=np.int64), "t": t,
              "error": np.concatenate(errs) if errs else np.zeros((0, t.size))}
    return cols, series


# --------------------------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------------------------


#: Workers per core above which ``--workers`` is refused (a warning above one per core).
MAX_WORKERS_PER_CORE = 4


def cores() -> int:
    """The cores this process may run on (its CPU affinity, else the machine's count)."""
    import os

    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        return os.cpu_count() or 1


#: Most runs in a chunk a study chooses by itself.  A batch's throughput still grows up to about
#: this size (CBFL on eq. 91, ``trig = "fast"``, one process on 2 cores: 0.58, 0.80 and 0.88 M
#: trajectory-steps/s for batches of 500, 1000 and 2000 runs), and its logged error vectors stay
#: small (48 MB for 2000 runs of 1000 rows).
AUTO_CHUNK = MC_AUTO_CHUNK
#: Smallest study, in trajectory-steps (runs x control steps x RK4 substeps), for which a study
#: starts local workers by itself (on a machine of more than :data:`AUTO_WORKERS_MIN_CORES`
#: cores): about 40 s of flight in one process, against about 10 s to start the workers, each
#: importing JAX and compiling its own flight.
AUTO_WORKERS_STEPS = 50_000_000
#: Fewest cores on which a study starts local workers by itself.  On 2 cores one process, whose
#: XLA threads use both, is faster: ``montecarlo --n 2000 --duration 20`` took 97.7 s in one
#: process and 109.8 s with ``--workers 2`` (``--chunk 2000`` and ``1000``, ``trig = "fast"``,
#: compilation included).
AUTO_WORKERS_MIN_CORES = 4
#: Smallest chunk for which a study flies ``trig = "fast"`` by itself (:mod:`birotor.fastmath`:
#: vectorised ``sin``, ``cos``, ``atan2``; 1.2-1.3 times XLA's at 8 runs, 3 at 256, 4.4 at 2000,
#: slower for a single run; it agrees with ``"xla"`` to about 1e-9).
AUTO_FAST_TRIG_CHUNK = 8


@dataclasses.dataclass(frozen=True)
class Plan:
    """How a study flies where its user chose nothing: the chunk size, the local workers
    (``None``: this process) and the trig path (``None``: the configuration's), with the reason
    of each choice (recorded in ``run.json``)."""

    chunk: int
    workers: int | None
    trig: str | None
    reasons: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"chunk": self.chunk, "workers": self.workers, "trig": self.trig,
                "reasons": list(self.reasons)}


def plan_study(n: int, steps: int, chunk: int | None = None, workers: int | None = None,
               cluster: bool = False, trig_set: bool = False, n_cores: int | None = None) -> Plan:
    """The defaults of a study of ``n`` runs of ``steps`` trajectory-steps each (control steps
    times RK4 substeps), for what its user left unset.

    - ``workers`` (unset and no ``cluster`` given): local workers, one per core (at most one per
      run), on at least
      :data:`AUTO_WORKERS_MIN_CORES` cores and for a study of at least :data:`AUTO_WORKERS_STEPS`
      trajectory-steps; else this process.
    - ``chunk`` (unset): chunks of equal size (a short last chunk would fly padding), at most
      :data:`AUTO_CHUNK` runs, at least one per worker: ``ceil(n / max(W, ceil(n / AUTO_CHUNK)))``.
    - the trig path (unless ``trig_set``): ``"fast"`` for chunks of at least
      :data:`AUTO_FAST_TRIG_CHUNK` runs.

    The choice depends on ``n`` and the settings, and on the cores only through the workers, so
    ``--resume`` of a study on the same machine chooses the same chunks.
    """
    n_cores = cores() if n_cores is None else n_cores
    reasons = []
    if workers is None and not cluster and n_cores >= AUTO_WORKERS_MIN_CORES \
            and n * steps >= AUTO_WORKERS_STEPS:
        workers = min(n_cores, n)
        reasons.append(f"workers: {workers} local workers, at most one per core ({n} x {steps} "
                       f"trajectory-steps)")
    elif workers is None and not cluster:
        why = (f"{n_cores} cores" if n_cores < AUTO_WORKERS_MIN_CORES
               else f"{n * steps} trajectory-steps < {AUTO_WORKERS_STEPS}")
        reasons.append(f"workers: this process ({why})")
    if chunk is None:
        parts = max(workers or 1, -(-n // AUTO_CHUNK))
        chunk = -(-n // parts)
        reasons.append(f"chunk: {chunk} ({-(-n // chunk)} chunk(s) of equal size, at most {AUTO_CHUNK})")
    trig = None
    if not trig_set and chunk >= AUTO_FAST_TRIG_CHUNK:
        trig = "fast"
        reasons.append(f"trig: fast (chunks of {chunk} >= {AUTO_FAST_TRIG_CHUNK} runs)")
    return Plan(min(chunk, n), workers, trig, tuple(reasons))


def check_workers(workers: int, what: str = "--workers") -> str | None:
    """Refuse ``workers`` far above the cores (more than :data:`MAX_WORKERS_PER_CORE` each: the
    processes would only compete, each compiling its own flights); a warning (returned) above
    one per core, ``None`` otherwise."""
    n = cores()
    if workers > MAX_WORKERS_PER_CORE * n:
        raise ConfigError(f"{what}: {workers} worker processes on {n} core{'s' * (n > 1)} is far more "
                          f"than this machine can run (at most {MAX_WORKERS_PER_CORE * n}, "
                          f"{MAX_WORKERS_PER_CORE} per core; one per core is fastest)")
    if workers > n:
        return (f"{what} {workers} exceeds the {n} core{'s' * (n > 1)} of this machine: the workers "
                f"compete for them and the study is slower than with --workers {n}")
    return None


def start_timeout(workers: int) -> float:
    """Seconds a local cluster of ``workers`` processes may take to start (each imports Dask)."""
    return 60.0 + 10.0 * workers


def local_cluster(workers: int, timeout: float | None = None):
    """A local Dask cluster of ``workers`` processes (``spawn``: JAX and ``fork`` do not mix), one
    Dask thread each, and XLA's Eigen thread pool off in each (``--xla_cpu_multi_thread_eigen=
    false`` added to the worker's ``XLA_FLAGS`` before JAX is imported there), as is the MuJoCo
    handler's (``BIROTOR_MUJOCO_THREADS=1``: each worker steps its own chunk on one thread, so
    ``workers`` processes use ``workers`` cores, not ``workers`` squared threads).

    Every worker ends when this process ends, however it ends (the preload
    :mod:`birotor.montecarlo.watchdog`).  Dask's warnings (a nanny restarting or killing a worker
    at close) stay off stderr.  ``workers`` is bounded by :func:`check_workers`; a cluster not
    started within ``timeout`` seconds (default :func:`start_timeout`) is closed and a
    :class:`ConfigError` raised.
    """
    import logging
    import os

    import dask
    from dask.distributed import LocalCluster

    from birotor.montecarlo.watchdog import PARENT_ENV

    check_workers(workers)
    timeout = start_timeout(workers) if timeout is None else timeout
    flags = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip()
    env = {"XLA_FLAGS": flags, "OMP_NUM_THREADS": "1", "BIROTOR_MUJOCO_THREADS": "1",
           PARENT_ENV: str(os.getpid())}
    with dask.config.set({"distributed.worker.multiprocessing-method": "spawn"}):
        cluster = LocalCluster(n_workers=0, threads_per_worker=1, processes=True, dashboard_address=None,
                               env=env, preload=["birotor.montecarlo.watchdog"],
                               silence_logs=logging.ERROR)
        try:
            cluster.scale(workers)
            cluster.wait_for_workers(workers, timeout=timeout)
        except BaseException as exc:
            close_cluster(cluster)
            if isinstance(exc, TimeoutError):
                raise ConfigError(f"--workers: the local Dask cluster of {workers} worker processes did "
                                  f"not start within {timeout:g} s (too many workers for this machine's "
                                  "cores or memory?); use fewer --workers") from None
            raise
    return cluster


def close_cluster(cluster: Any, timeout: float = 30.0) -> None:
    """Close a local cluster; worker processes that do not end within ``timeout`` (one still
    starting, or stuck) are killed."""
    import os
    import signal

    pids = []
    for nanny in list(getattr(cluster, "workers", {}).values()):
        pid = getattr(getattr(getattr(nanny, "process", None), "process", None), "pid", None)
        if isinstance(pid, int):
            pids.append(pid)
    try:
        cluster.close(timeout=timeout)
    except Exception:  # noqa: BLE001 - a close that times out: end the processes ourselves
        for pid in pids:
            with contextlib.suppress(ProcessLookupError, PermissionError):  # already gone
                os.kill(pid, signal.SIGKILL)


def _results(study: Study, todo: list[int], client: Any) -> Iterator[tuple[int, dict[str, Any]]]:
    """``(chunk, result)`` as chunks finish: in this process, or as Dask tasks."""
    if client is None:
        for c in todo:
            yield c, run_chunk(study, c)
        return
    from dask.distributed import as_completed

    payload = client.scatter([study.payload()], broadcast=True)[0]  # a list: one future, not one per key
    futures = {client.submit(chunk_task, payload, c, key=f"birotor-chunk-{study.fingerprint[:12]}-{c}",
                             pure=False): c for c in todo}
    try:
        for fut in as_completed(futures):
            yield futures[fut], fut.result()
    finally:
        for fut in futures:
            fut.cancel()


def run_study(study: Study, out: Path, resume: bool = False, client: Any = None,
              progress: Callable[[int, int, int], None] | None = None,
              complete: bool = True) -> dict[str, Any]:
    """Fly every chunk not yet on disk, then assemble ``runs.parquet``.

    The folder is locked for the study (:func:`birotor.outdir.locked`: a second writer is
    refused) and marked incomplete until the end (``status.json``); ``complete=False`` leaves it
    so, for a caller that writes more (the command's report) and marks it itself.
    ``progress(runs_done, runs_total, runs_flown_now)`` is called after each chunk.  Returns the
    columns, the kept series, and the timing.
    """
    out = Path(out)
    with outdir.locked(out, "montecarlo"):
        outdir.subdir(out, "chunks")  # a linked chunks/ is refused before anything is removed
        outdir.mark(out, "montecarlo", "incomplete", fingerprint=study.fingerprint)
        if resume:
            clear_chunks(out, chunks=False)
            done = done_chunks(out, study)
        else:
            clear_chunks(out)
            done = set()
        todo = [c for c in range(study.n_chunks) if c not in done]
        n_done = sum(len(study.chunk_runs(c)) for c in done)
        t0 = time.perf_counter()
        flown = 0
        if progress:
            progress(n_done, study.n, 0)
        for c, result in _results(study, todo, client):
            write_chunk(out, study, c, result)
            n_done += len(study.chunk_runs(c))
            flown += len(study.chunk_runs(c))
            if progress:
                progress(n_done, study.n, flown)
        fly_s = time.perf_counter() - t0
        cols, series = assemble(out, study)
        if complete:
            outdir.finish(out, "montecarlo", fingerprint=study.fingerprint)
    return {"columns": cols, "series": series, "timing": {"fly_s": fly_s, "runs_flown": flown,
                                                          "chunks_resumed": len(done)}}


__all__ = ["AUTO_CHUNK", "AUTO_FAST_TRIG_CHUNK", "AUTO_WORKERS_MIN_CORES", "AUTO_WORKERS_STEPS",
           "BASE_COLUMNS", "CHUNK", "MAX_ROWS", "MAX_RUNS", "MAX_WORKERS_PER_CORE", "Plan",
           "RESPONSE_COLUMNS", "Study", "assemble", "check_workers", "chunk_task", "close_cluster", "cores",
           "done_chunks", "draw_runs",
           "local_cluster", "plan_study", "run_chunk", "run_study", "start_timeout", "study_from_dict",
           "study_log_every", "write_chunk"]
