"""Monte-Carlo studies (birotor.montecarlo): draws, uncertainty files, chunks, resume, Dask, CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path
from unittest.mock import patch

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import birotor
from birotor.cli import main
from birotor.config import ConfigError
from birotor.experiment import resolve
from birotor.montecarlo import NONE, Study, load_uncertainty, run_study
from birotor.montecarlo.runner import done_chunks, run_chunk
from birotor.montecarlo.uncertainty import uncertainty_from_mapping
from birotor.sim import simulate_batch, stack_vehicles

UNC = """
[parameters.m]
dist = "normal"
rel_std = 0.02
min = 5.0

[parameters.b]
dist = "lognormal"
sigma = 0.02

[parameters.zc]
dist = "uniform"
rel = 0.1
"""


#: The studies of this module fly chunks of 3 runs of ``spec`` (the command line's too: --chunk 3
#: --log-every 10): one compiled batch serves them all.
CHUNK = 3


@pytest.fixture(scope="module")
def spec():
    return resolve({"sim": {"duration": 0.3, "log_every": 10}, "trajectory": {"kind": "hover"}})


@pytest.fixture(scope="module")
def unc(spec, tmp_path_factory):
    p = tmp_path_factory.mktemp("unc") / "u.toml"
    p.write_text(UNC)
    return load_uncertainty(p, spec.vehicle)


def _table(out: Path) -> dict:
    """The table, NaN as None (so that equal tables compare equal)."""
    t = pq.read_table(out / "runs.parquet")
    nan = lambda v: None if isinstance(v, float) and v != v else v
    return {name: [nan(v) for v in t.column(name).to_pylist()] for name in t.column_names}


def test_draw_of_run_i_is_spawn_i_and_independent_of_n(unc):
    """Run i draws from SeedSequence(seed).spawn(n)[i], for any n."""
    seed = 12345
    children = np.random.SeedSequence(seed).spawn(7)
    for i in (0, 3, 6):
        rng = np.random.default_rng(children[i])
        ref = {d.param: d.draw(rng) for d in unc.dists}
        assert unc.draw(seed, i) == ref
    assert unc.draw(seed, 5) != unc.draw(seed, 6) and unc.draw(seed, 5) == unc.draw(seed, 5)


def test_draws_follow_the_distributions_and_bounds(unc, spec):
    v0 = spec.vehicle
    draws = [unc.draw(3, i) for i in range(2000)]
    m = np.array([d["m"] for d in draws])
    b = np.array([d["b"] for d in draws])
    zc = np.array([d["zc"] for d in draws])
    assert m.min() >= 5.0  # the truncation
    assert abs(np.median(m) - v0.m) < 0.01 * v0.m and abs(m.std() / v0.m - 0.02) < 0.004
    assert abs(np.median(np.log(b / v0.b))) < 0.003 and abs(np.log(b / v0.b).std() - 0.02) < 0.002
    lo, hi = sorted((v0.zc * 0.9, v0.zc * 1.1))
    assert lo <= zc.min() and zc.max() <= hi and zc.std() > 0.5 * (hi - lo) / math.sqrt(12)


@pytest.mark.parametrize("text, why", [
    ("[parameters.mass]\ndist='normal'\nstd=1",
     "unknown vehicle or actuator parameter 'mass' (did you mean 'm'?)"),
    ("[parameters.m]\ndist='normal'\nstd=-1", "[parameters.m]: 'std' must be >= 0, got -1"),
    ("[parameters.m]\ndist='normal'\nstd=0.1\nmin=3\nmax=2", "'min' (3) must be below 'max' (2)"),
    ("[parameters.m]\ndist='uniform'\nlow=2\nhigh=1", "'low' (2) must not exceed 'high' (1)"),
    ("[parameters.m]\ndist='normal'\nstd=0.1\nmax=1", "the bounds [-inf, 1] exclude the distribution"),
    ("[parameters.m]\ndist='gauss'\nstd=0.1", "'dist' must be one of normal, uniform, lognormal"),
    ("[parameters.m]\ndist='normal'\nstdev=0.1", "unknown key 'stdev' for a normal distribution"),
    ("[parameters.m]\ndist='normal'", "give one of 'std' and 'rel_std'"),
    ("[parameters.m]\ndist='lognormal'\nsigma=0.1\nmedian=-1", "needs a positive 'median'"),
    ("[parameters.omega_max]\ndist='normal'\nstd=1", "an unlimited parameter cannot be drawn"),
    ("[param.m]\ndist='normal'\nstd=1", "unknown table 'param'"),
    ("[parameters.m]\ndist='normal'\nstd=nan", "'std' must be finite"),
    ("[parameters.m]\ndist='normal'\nmean=-5\nstd=0.1", "lies wholly outside the valid values of 'm'"),
])
def test_bad_uncertainty_file_is_one_line_naming_file_and_key(tmp_path, spec, text, why):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_uncertainty(p, spec.vehicle)
    msg = str(e.value)
    assert "\n" not in msg and "bad.toml" in msg and why in msg, msg


@pytest.mark.slow  # a study of its own (about 15 s)
def test_invalid_draw_is_recorded_and_the_batch_goes_on(spec):
    """A draw that is no vehicle (an inertia no rigid body has) is status 'invalid' with the
    reason; the others fly."""
    unc = uncertainty_from_mapping({"parameters": {"Iy": {"dist": "uniform", "low": 0.001, "high": 0.06}}},
                                   spec.vehicle, "u.toml")  # Iy < 0.026: no rigid body (Table 1)
    study = Study(spec, 8, unc, chunk=8)
    rows = run_chunk(study, 0)["rows"]
    st = list(rows["status"])
    assert "invalid" in st and "ok" in st
    j = st.index("invalid")
    assert "not valid" in rows["reason"][j] and "triangle inequality" in rows["reason"][j]
    assert rows["p_Iy"][j] < 0.026 < rows["p_Iy"][st.index("ok")]
    assert math.isnan(rows["int_e_sq"][j]) and np.isfinite(rows["int_e_sq"][st.index("ok")])


@pytest.mark.slow  # about 40 s
def test_no_uncertainty_equals_todays_batch_of_the_nominal_vehicle_bit_for_bit(spec, tmp_path):
    """Without uncertainty every run is today's batch run of the nominal vehicle, bit for bit
    (and the single run to round-off: on a hover at the origin the lateral channel is pure
    round-off, about 1e-20 m, whose last bits differ between the batch's vector code and the
    single run's scalar code)."""
    batch = simulate_batch(spec.controller, spec.trajectory, spec.sim,
                           stack_vehicles([spec.vehicle] * 3), np.zeros((3, 12)))
    single = birotor.simulate(spec.controller, spec.trajectory, spec.sim, spec.the_plant,
                              np.array(spec.x0))
    out = run_study(Study(spec, 3, NONE, chunk=2), tmp_path / "mc")
    c = out["columns"]
    for key, v in batch.metrics.items():
        assert np.asarray(c[key]).tobytes() == np.asarray(v).tobytes(), key
        np.testing.assert_allclose(c[key], float(single.metrics[key]), rtol=1e-12, atol=1e-30)
    assert list(c["status"]) == ["ok"] * 3


@pytest.mark.slow  # three chunk sizes compiled (about 40 s)
def test_results_do_not_depend_on_chunk_size(spec, unc, tmp_path):
    a = run_study(Study(spec, 10, unc, chunk=3, keep_series=4), tmp_path / "a")
    b = run_study(Study(spec, 10, unc, chunk=8, keep_series=4), tmp_path / "b")
    assert _table(tmp_path / "a") == _table(tmp_path / "b")
    assert np.array_equal(a["series"]["error"], b["series"]["error"], equal_nan=True)
    assert a["series"]["run"].tolist() == [0, 1, 2, 3]
    # the kept series are the runs' position errors: their largest is the run's max_position_error
    np.testing.assert_allclose(np.nanmax(a["series"]["error"], axis=1),
                               a["columns"]["max_position_error"][:4], rtol=1e-14)


@pytest.mark.slow  # a study interrupted and resumed (about 16 s)
def test_interrupted_study_resumes_to_the_same_runs_parquet(spec, unc, tmp_path):
    full = tmp_path / "full"
    run_study(Study(spec, 9, unc, chunk=3), full)
    part = tmp_path / "part"
    seen = []

    def stop_after_one(done, total, flown):
        seen.append(done)
        if flown >= 3:
            raise KeyboardInterrupt

    study = Study(spec, 9, unc, chunk=3)
    with pytest.raises(KeyboardInterrupt):
        run_study(study, part, progress=stop_after_one)
    assert done_chunks(part, study) == {0} and not (part / "runs.parquet").exists()
    flown = []
    run_study(study, part, resume=True, progress=lambda d, n, f: flown.append(f))
    assert flown[-1] == 6  # only the two missing chunks
    assert _table(full) == _table(part)


def _damage_pages(path: Path) -> None:
    """Overwrite the middle of a Parquet file (its pages), keeping its header and footer."""
    data = bytearray(path.read_bytes())
    footer = int.from_bytes(data[-8:-4], "little") + 8
    for i in range(8, len(data) - footer - 8):
        data[i] = 0xFF
    path.write_bytes(bytes(data))


def test_resume_flies_again_a_chunk_whose_pages_are_damaged(spec, unc, tmp_path):
    """A chunk with an intact footer (fingerprint, first run, row count) but damaged pages is
    verified whole on --resume: not done, flown again, and the study is the same as without."""
    from birotor.montecarlo.runner import chunk_path, series_path

    study = Study(spec, 9, unc, chunk=3)
    full = tmp_path / "full"
    run_study(study, full)
    out = tmp_path / "damaged"
    run_study(study, out)
    _damage_pages(chunk_path(out, 1))
    series_path(out, 2).write_bytes(series_path(out, 2).read_bytes()[:-40])  # a torn series file
    assert pq.read_metadata(chunk_path(out, 1)).num_rows == 3  # the footer still reads
    assert done_chunks(out, study) == {0}
    flown = []
    run_study(study, out, resume=True, progress=lambda d, n, f: flown.append(f))
    assert flown[-1] == 6 and _table(full) == _table(out)
    assert json.loads((out / "status.json").read_text())["status"] == "complete"


@pytest.mark.slow  # two studies (about 12 s)
def test_resume_refuses_another_studys_chunks(spec, unc, tmp_path):
    out = tmp_path / "mc"
    run_study(Study(spec, 4, unc, chunk=2), out)
    other = Study(resolve({"sim": {"duration": 0.3, "log_every": 10}, "trajectory": {"kind": "hover"},
                           "seed": 1}), 4, unc, chunk=2)
    with pytest.raises(ConfigError, match="holds chunks of another study"):
        done_chunks(out, other)


@pytest.mark.slow  # a Dask cluster started and closed (about 30 s)
def test_dask_local_cluster_gives_the_same_runs_parquet(spec, unc, tmp_path, capfd):
    """Two worker processes (spawn) fly the chunks; runs.parquet equals the single process's,
    and no Dask warning (a nanny's, at close) reaches stderr."""
    from dask.distributed import Client

    from birotor.montecarlo.runner import local_cluster

    study = Study(spec, 6, unc, chunk=2, keep_series=2)
    run_study(study, tmp_path / "one")
    capfd.readouterr()
    with local_cluster(2) as cluster, Client(cluster) as client:
        run_study(study, tmp_path / "dask", client=client)
    assert _table(tmp_path / "one") == _table(tmp_path / "dask")
    err = capfd.readouterr().err
    assert "distributed." not in err and "WARNING" not in err, err


def test_cli_writes_parquet_summary_figures_and_run_json(tmp_path, capsys):
    u = tmp_path / "u.toml"
    u.write_text(UNC)
    out = tmp_path / "m\nc"  # a newline in --out: the success line stays one line
    code = main(["montecarlo", "--n", "5", "--trajectory", "hover", "--duration", "0.3",
                 "--log-every", "10", "--uncertainty", str(u), "--chunk", str(CHUNK),
                 "--keep-series", "2", "--seed", "7", "--out", str(out)])
    o = capsys.readouterr()
    assert code == 0, o.err
    assert o.out.count("\n") == 1 and "m\\nc" in o.out and "5 runs: 5/5 completed" in o.out, o.out
    assert json.loads((out / "status.json").read_text())["status"] == "complete"
    for f in ("runs.parquet", "summary.json", "summary.md", "run.json", "mc-histograms.png",
              "mc-envelope.png", "series.npz"):
        assert (out / f).exists(), f
    info = json.loads((out / "run.json").read_text())
    assert info["seed"] == 7 and info["config"]["n"] == 5 and info["status"] == "completed"
    assert info["config"]["uncertainty"]["parameters"]["m"]["dist"] == "normal"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_runs"] == 5 and summary["success"]["n"] == 5
    t = pq.read_table(out / "runs.parquet")
    assert t.column("run").to_pylist() == [0, 1, 2, 3, 4]
    assert {"p_m", "p_b", "p_zc", "status", "reason", "int_e_sq", "saturated_fraction"} <= set(t.column_names)
    from birotor.montecarlo.runner import RESPONSE_COLUMNS

    assert t.column_names[-len(RESPONSE_COLUMNS):] == list(RESPONSE_COLUMNS)
    assert np.isfinite(t.column("overshoot_m").to_numpy()).all()  # every run: its response
    assert "**Response of the completed runs:**" in (out / "summary.md").read_text()
    assert "settling_time_s" in summary["metrics"]
    # read back from Python, and drawn by birotor plot (the envelope of the kept series, histograms)
    import birotor

    study = birotor.load_study(out)
    assert len(study.runs) == 5 and study.series["error"].shape[0] == 2 and study.summary["n_runs"] == 5
    assert study.label == "cbfl on hover"
    assert main(["plot", str(out), "--out", str(tmp_path / "study.png"), "--quiet"]) == 0
    assert (tmp_path / "study.png").stat().st_size > 20_000
    from birotor.figures import defects
    from birotor.report.plot import plot_study

    assert defects(plot_study(study)) == []


def test_study_responses_and_chunks_from_before_them(spec, unc, tmp_path):
    """Each run's response (settling, overshoot, oscillation) comes from its valid error rows
    (:func:`birotor.metrics.response_metrics`, known answers: a +-0.2 m, 3.5 s sine is found);
    a chunk written before the response columns existed is kept on resume and reads back with
    them NaN."""
    import types

    from birotor.montecarlo import runner as R

    t = np.arange(0.0, 50.0, 0.01)
    e = np.zeros((2, t.size, 3))
    e[0, :, 0] = 0.2 * np.sin(2 * np.pi * t / 3.5)
    e[1, :, 2] = 2.0 * np.exp(-t)
    res = types.SimpleNamespace(t=np.stack([t, t]), valid=np.ones((2, t.size), bool), error_rows=e)
    out = R._responses(res, 2, np.array([False, False]))
    assert out["oscillating"].tolist() == [1.0, 0.0]
    assert out["oscillation_amplitude_m"][0] == pytest.approx(0.2, rel=0.01)
    assert out["oscillation_period_s"][0] == pytest.approx(3.5, rel=0.03)
    assert np.isnan(out["oscillation_period_s"][1]) and out["settling_time_s"][1] < 5.0
    assert np.isnan(R._responses(res, 2, np.array([True, False]))["overshoot_m"][0])  # invalid draw
    # a study, then one chunk rewritten as before (without the response columns): kept, NaN
    study = R.Study(spec, 2 * CHUNK, unc, chunk=CHUNK)
    d = tmp_path / "mc"
    R.run_study(study, d)
    _, pq = R._pa()
    p = R.chunk_path(d, 1)
    old = pq.read_table(p)
    old = old.drop_columns(list(R.RESPONSE_COLUMNS))
    pq.write_table(old, p)
    assert R.done_chunks(d, study) == {0, 1}
    cols, _ = R.assemble(d, study)
    assert np.isfinite(cols["overshoot_m"][:CHUNK]).all() and np.isnan(cols["overshoot_m"][CHUNK:]).all()


def test_resume_with_another_chunk_size_is_refused(spec, unc, tmp_path):
    """Chunk files are by index: resuming with another --chunk would take chunk 1 of size 3 for
    runs 2-3 of size 2; it is refused instead."""
    out = tmp_path / "mc"

    def stop(done, total, flown):
        if flown >= 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(Study(spec, 9, unc, chunk=3), out, progress=stop)
    with pytest.raises(ConfigError, match="written with another --chunk") as exc:
        done_chunks(out, Study(spec, 9, unc, chunk=2))
    # the message says what differs (not "chunk 0 starts at run 0, not 0")
    assert "chunk 0 holds 3 runs from run 0, with --chunk 2 it would hold 2 runs from run 0" in str(exc.value)


@pytest.mark.slow  # about 30 s
def test_clipped_fraction_of_each_actuator_is_recorded(tmp_path):
    """A rotor-speed limit just above hover: the runs complete `saturated`, each rotor's clipped
    fraction is recorded (at most the fraction of steps with anything clipped), the unlimited
    tilts are never clipped."""
    spec = resolve({"sim": {"duration": 0.3, "log_every": 10}, "trajectory": {"kind": "hover"},
                    "vehicle": {"omega_max": 445.0}})
    c = run_study(Study(spec, 2, NONE, chunk=2), tmp_path / "mc")["columns"]
    assert list(c["status"]) == ["saturated"] * 2
    w1, w2, t1, t2 = (np.asarray(c[f"clipped_{a}"]) for a in ("omega1", "omega2", "tilt1", "tilt2"))
    assert np.all(w1 > 0) and np.all(np.maximum(w1, w2) <= c["saturated_fraction"])
    assert np.all(t1 == 0) and np.all(t2 == 0)


def test_wind_file_is_the_wind_table_and_set_applies_over_it(tmp_path, capsys):
    w = tmp_path / "gusty.toml"
    w.write_text('mean = [3.0, 0.0, 0.0]\nturbulence = "light"\n')
    code = main(["montecarlo", "--n", "2", "--wind", str(w), "--set", "wind.altitude=30.0",
                 "--set", "vehicle.gamma_x=0.5", "--dry-run", "--out", str(tmp_path / "mc")])
    assert code == 0
    wind = json.loads(capsys.readouterr().out)["run"]["wind"]
    assert wind["mean"] == [3.0, 0.0, 0.0] and wind["altitude"] == 30.0 and wind["w20"] > 0
    w.write_text("mean = [3.0, 0.0]\n")
    assert main(["montecarlo", "--n", "2", "--wind", str(w), "--dry-run", "--out", str(tmp_path)]) == 2
    assert "gusty.toml" in capsys.readouterr().err
    w.write_text("mean = [3.0, 0.0, 0.0]\n")  # Table 1 has no friction and no drag
    assert main(["montecarlo", "--n", "2", "--wind", str(w), "--dry-run", "--out", str(tmp_path)]) == 2
    assert "cannot act on this vehicle" in capsys.readouterr().err


def test_a_study_started_again_removes_the_earlier_outputs(spec, tmp_path):
    """Until a study started again in the same folder finishes, no output of the earlier one is
    left to be mistaken for its own."""
    from birotor.montecarlo.runner import OUTPUTS, clear_chunks

    out = tmp_path / "mc"
    (out / "chunks").mkdir(parents=True)
    for name in (*OUTPUTS, "chunks/chunk-000000.parquet", "chunks/series-000000.npz", "notes.txt"):
        (out / name).write_text("old")
    clear_chunks(out)
    assert sorted(p.name for p in out.rglob("*") if p.is_file()) == ["notes.txt"]


LAGGING = {"motor_tau": 0.02, "servo": "first", "servo_tau": 0.03}


@pytest.mark.slow  # about 70 s of studies with actuators
def test_actuator_numbers_are_drawn_per_run(tmp_path):
    """motor_tau and servo_tau drawn per run: run i flies its own actuator numbers, exactly as a
    batch built with its drawn model; a draw outside the model's range is `invalid`."""
    from birotor.actuators import ActuatorModel, actuator_model, with_actuators
    from birotor.plants import PaperPlant
    from birotor.sensors import key_data

    spec = resolve({"sim": {"duration": 0.3, "log_every": 10}, "trajectory": {"kind": "hover"},
                    "initial": {"z": 0.3}, "actuators": LAGGING, "seed": 3})
    table = {"parameters": {"motor_tau": {"dist": "lognormal", "sigma": 0.5},
                            "servo_tau": {"dist": "uniform", "low": 0.01, "high": 0.05}}}
    unc = uncertainty_from_mapping(table, spec.vehicle, "u.toml", actuator_model(spec.the_plant))
    c = run_study(Study(spec, 3, unc, chunk=3), tmp_path / "mc")["columns"]
    assert list(c["status"]) == ["ok"] * 3 and len(set(c["int_e_sq"])) == 3
    models = [ActuatorModel(motor_tau=c["p_motor_tau"][i], servo="first", servo_tau=c["p_servo_tau"][i])
              for i in range(3)]
    # a batch of the three drawn models, built by hand (the same compiled batch as the study's)
    plant = with_actuators(PaperPlant(stack_vehicles([spec.vehicle] * 3)), actuator_model(spec.the_plant))
    res = simulate_batch(spec.controller, spec.trajectory, spec.sim, plant.replace_params(models),
                         np.tile(spec.x0, (3, 1)), keys=np.stack([key_data(spec.seed, i) for i in range(3)]))
    assert np.asarray(res.metrics["int_e_sq"]).tobytes() == np.asarray(c["int_e_sq"], dtype=float).tobytes()
    wide = {"parameters": {"motor_tau": {"dist": "uniform", "low": 5.0, "high": 20.0}}}
    unc = uncertainty_from_mapping(wide, spec.vehicle, "u.toml", actuator_model(spec.the_plant))
    c = run_study(Study(spec, 4, unc, chunk=3), tmp_path / "wide")["columns"]
    bad = [j for j, p in enumerate(c["p_motor_tau"]) if p > 10]
    assert bad and all(c["status"][j] == "invalid" and "actuators are not valid" in c["reason"][j]
                       for j in bad)


@pytest.mark.parametrize("name, actuators, why", [
    ("servo_wn", LAGGING, 'servo = "second"'),
    ("motor_tau", {}, "motor_tau > 0"),
    ("tilt_rate_max", LAGGING, "a finite tilt_rate_max"),
])
def test_actuator_number_drawn_where_the_model_does_not_use_it_is_refused(name, actuators, why):
    from birotor.actuators import ActuatorModel

    with pytest.raises(ConfigError) as e:
        uncertainty_from_mapping({"parameters": {name: {"dist": "normal", "rel_std": 0.1}}},
                                 birotor.paper_vehicle(), "u.toml", ActuatorModel(**actuators))
    msg = str(e.value)
    assert msg.startswith(f"u.toml [parameters.{name}]") and why in msg and "\n" not in msg, msg


def test_drawn_actuator_number_that_leaves_the_nominal_structure_is_invalid():
    """A drawn ``motor_tau = 0`` would make a lagging motor ideal: the run is recorded invalid
    with a one-line reason; a valid draw gives the nominal model with the drawn number."""
    from birotor.actuators import ActuatorModel

    unc = uncertainty_from_mapping({"parameters": {"motor_tau": {"dist": "uniform", "low": 0.0,
                                                                 "high": 0.03}}},
                                   birotor.paper_vehicle(), "u.toml", ActuatorModel(motor_tau=0.02))
    nominal = ActuatorModel(motor_tau=0.02)
    model, why = unc.actuators(nominal, {"motor_tau": 0.0})
    assert model is None and "motor_tau = 0 leaves a lagging motor" in why and "\n" not in why
    model, why = unc.actuators(nominal, {"motor_tau": 0.01})
    assert why == "" and model == ActuatorModel(motor_tau=0.01)


def test_cli_study_defaults_are_the_users_unless_unset_and_recorded(capsys):
    """A study flies SimConfig's unroll (1) and at most 1000 logged rows where the user set
    nothing, keeps what the user set, and logs only errors (none without kept series); the
    resolved study says so."""
    def study(*args):
        assert main(["montecarlo", "--n", "4", "--dry-run", "--out", "unused", *args]) == 0
        return json.loads(capsys.readouterr().out)["run"]["sim"]

    sim = study()
    assert (sim["unroll"], sim["series"], sim["log_every"]) == (1, "error", 50)
    sim = study("--keep-series", "0", "--set", "sim.unroll=3", "--log-every", "10")
    # every study logs the error (its runs' responses), whatever it keeps
    assert (sim["unroll"], sim["series"], sim["log_every"]) == (3, "error", 10)


def test_cli_study_chooses_chunk_workers_and_trig_where_the_user_did_not(capsys):
    """`montecarlo --n 2000` with no other option flies one process, one chunk of 2000 and the
    vectorised trig path (recorded under "defaults"); what the user sets is kept."""
    def study(*args):
        assert main(["montecarlo", "--n", "2000", "--duration", "20", "--dry-run", "--out", "unused",
                     *args]) == 0
        return json.loads(capsys.readouterr().out)

    with patch("birotor.montecarlo.runner.cores", return_value=2):
        d = study()
        assert (d["chunk"], d["run"]["sim"]["trig"], d["defaults"]["workers"]) == (2000, "fast", None)
        assert any(r.startswith("trig: fast") for r in d["defaults"]["reasons"])
        d = study("--chunk", "4", "--set", "sim.trig=xla")
        assert (d["chunk"], d["run"]["sim"]["trig"], d["defaults"]["trig"]) == (4, "xla", None)
        d = study("--chunk", "4")  # chunks too small for the vectorised path: the library's default
        assert d["run"]["sim"]["trig"] == "xla"


def test_plan_study_rules():
    """plan_study: equal chunks of at most AUTO_CHUNK and at least one per worker; workers only
    on 4+ cores for a large study; the user's choices kept."""
    from birotor.montecarlo.runner import plan_study

    p = plan_study(2000, 20_000, n_cores=2)
    assert (p.chunk, p.workers, p.trig) == (2000, None, "fast")
    p = plan_study(4001, 20_000, n_cores=2)  # three chunks of 1334 (the last one 1333)
    assert (p.chunk, p.workers) == (1334, None)
    p = plan_study(10_000, 50_000, n_cores=16)
    assert (p.chunk, p.workers) == (625, 16)
    assert plan_study(100, 1000, n_cores=16).workers is None  # too small to pay for the workers
    assert plan_study(10_000, 50_000, n_cores=16, cluster=True).workers is None
    p = plan_study(10_000, 50_000, chunk=300, workers=3, trig_set=True, n_cores=16)
    assert (p.chunk, p.workers, p.trig) == (300, 3, None)
    assert plan_study(5, 50_000, n_cores=2).trig is None and plan_study(5, 50_000, n_cores=2).chunk == 5


@settings(deadline=None)
@given(n=st.integers(1, 10_000_000), steps=st.integers(1, 10**6), n_cores=st.integers(1, 256))
def test_plan_study_chunks_are_equal_and_bounded(n, steps, n_cores):
    """No chunk is larger than AUTO_CHUNK; the chunks are as equal as their count allows (less
    than one padded run per chunk); the chunk is the smallest that needs no more chunks than
    workers (or than AUTO_CHUNK-sized pieces), so no worker waits while another flies two."""
    from birotor.montecarlo.runner import AUTO_CHUNK, plan_study

    p = plan_study(n, steps, n_cores=n_cores)
    chunks = -(-n // p.chunk)
    parts = max(p.workers or 1, -(-n // AUTO_CHUNK))
    assert 1 <= p.chunk <= min(n, AUTO_CHUNK)
    assert chunks * p.chunk - n < chunks  # less than one padded run per chunk
    assert chunks <= parts and (p.chunk == 1 or -(-n // (p.chunk - 1)) > parts)
    assert p.workers is None or p.workers <= min(n_cores, n)
