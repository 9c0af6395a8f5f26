"""``birotor animate`` and :mod:`birotor.viz`: the frame rule, the drawn geometry, MP4/GIF output
with both renderers, input checks, fuzz."""

from __future__ import annotations

import contextlib
import io
import json
import math
import shutil
from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from birotor.config import ConfigError
from birotor.viz import (
    REQUIRED_COLUMNS,
    RenderError,
    RunTrack,
    animate_run,
    describe,
    frame_count,
    frame_plan,
    load_run,
    vehicle_geometry,
    vehicle_of_run,
    vehicle_scale,
)
from birotor.viz import mpl as viz_mpl
from birotor.viz import mujoco as viz_mujoco
from birotor.viz.scene import AXIS_LENGTH, DISC_RADIUS, rotation_matrices

# ffmpeg and the renderer's child are started with fork + exec after JAX ran the fixture's
# simulation: JAX warns about forking a multithreaded process, harmless when the child execs at once
pytestmark = pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")

#: Longest error message accepted (values are cut to 80 characters, file names to 200).
MAX_MESSAGE = 700


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    """One short run folder (cbfl on the circle, 2 s at dt = 0.01: 200 rows, t = 0 .. 1.99; the
    motors and servos lag: the run of test_plot.py, its flight compiled once per session)."""
    from birotor.experiment import resolve, run, write_outputs

    lagged = {"motor_tau": 0.05, "servo": "first", "servo_tau": 0.05}
    spec = resolve({"trajectory": {"kind": "circle"}, "sim": {"duration": 2.0, "dt": 0.01},
                    "actuators": lagged})
    res, timing = run(spec)
    assert not res.status_enum().failed
    # CSV: the text reader's checks below mutate its lines (Parquet: test_parquet_run_reads_the_same)
    return write_outputs(tmp_path_factory.mktemp("animate") / "run", spec, res, timing, ["test"], fmt="csv")


@pytest.fixture
def copy_run(run_dir, tmp_path):
    """A fresh copy of the run folder (csv and json only) to mutate."""
    def make(name: str = "run") -> Path:
        d = tmp_path / name
        d.mkdir()
        for f in ("timeseries.csv", "run.json"):
            shutil.copyfile(run_dir / f, d / f)
        return d
    return make


def expected_frames(flown: float, fps: float, speed: float, max_frames: int) -> int:
    """The documented rule: min(floor(T * fps / speed + 1e-9) + 1, max_frames)."""
    return min(math.floor(flown * fps / speed + 1e-9) + 1, max_frames)


def one_line(exc: BaseException) -> str:
    msg = str(exc)
    assert "\n" not in msg and "\r" not in msg and 0 < len(msg) <= MAX_MESSAGE, msg
    return msg


def synthetic(t, position=None, reference=None, l=0.5, xc=0.0, zc=0.0, **kw) -> RunTrack:
    t = np.asarray(t, dtype=float)
    n = t.shape[0]
    pos = np.zeros((n, 3)) if position is None else np.asarray(position, dtype=float)
    ref = pos if reference is None else np.asarray(reference, dtype=float)
    return RunTrack(run_dir=Path("synthetic"), t=t, position=pos, euler=np.zeros((n, 3)),
                    reference=ref, tilt=np.zeros((n, 2)), xc=xc, l=l, zc=zc, **kw)


def test_viz_modules_import_downwards():
    """track < scene < writer < (mpl | mujoco) < animate: no module imports one after it (nor the
    package), and the two renderers are independent -- so there is no import cycle in viz."""
    import grimp

    graph = grimp.build_graph("birotor", cache_dir=None)
    order = ["track", "scene", "writer", "mpl", "mujoco", "animate"]
    assert {m.rsplit(".", 1)[1] for m in graph.find_children("birotor.viz")} == set(order)
    for i, low in enumerate(order):
        imported = graph.find_modules_directly_imported_by(f"birotor.viz.{low}")
        assert "birotor.viz" not in imported
        for high in order[i + 1:]:
            assert not graph.chain_exists(f"birotor.viz.{low}", f"birotor.viz.{high}"), (low, high)
    assert not graph.chain_exists("birotor.viz.mujoco", "birotor.viz.mpl")


# --------------------------------------------------------------------------------------------
# The frame rule, the scale rule and the geometry (no rendering)
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("fps", "speed", "max_frames", "n"), [
    (10, 1.0, 1500, 20),      # floor(1.99 * 10) + 1
    (30, 1.0, 1500, 60),      # floor(59.7) + 1
    (30, 0.5, 1500, 120),     # floor(119.4) + 1
    (10, 2.0, 1500, 10),      # floor(9.95) + 1
    (30, 1.0, 7, 7),          # capped
    (240, 1000.0, 1500, 1),   # floor(0.4776) + 1
    (0.5, 1.0, 1500, 1),
])
def test_frame_count_rule(run_dir, fps, speed, max_frames, n):
    track = load_run(run_dir)
    assert track.flown == pytest.approx(1.99)
    assert frame_count(track.flown, fps, speed, max_frames) == n
    assert expected_frames(track.flown, fps, speed, max_frames) == n
    plan = frame_plan(track, fps, speed, max_frames)
    assert plan.times.shape == plan.rows.shape == (n,)
    # each frame shows the last logged row at or before its time
    t = track.t
    assert np.all(t[plan.rows] <= plan.times + 1e-9)
    nxt = np.minimum(plan.rows + 1, track.n_rows - 1)
    assert np.all((t[nxt] > plan.times) | (plan.rows == track.n_rows - 1))


def test_frame_times_uncapped_and_capped():
    t = np.arange(201) * 0.01            # t_last = 2.0 exactly: the rounding guard matters here
    track = synthetic(t)
    assert frame_count(track.flown, 30, 1.0, 1500) == 61
    plan = frame_plan(track, 30, 1.0, 1500)
    assert np.allclose(np.diff(plan.times), 1 / 30) and plan.speed == pytest.approx(1.0)
    assert plan.rows[-1] == 200 and plan.rows[3] == 10   # t = 0.1 is row 10, not row 9
    capped = frame_plan(track, 30, 1.0, 11)
    assert capped.rows.shape == (11,)
    assert capped.times[-1] == pytest.approx(2.0) and capped.rows[-1] == 200  # spans the flight
    assert capped.speed == pytest.approx(0.2 * 30)
    single = frame_plan(synthetic([5.0]), 30, 1.0, 1500)
    assert single.rows.tolist() == [0] and single.times.tolist() == [5.0]
    huge = frame_plan(synthetic([0.0, 1e12]), 240, 1e-300, 100)  # inf frames asked: capped
    assert huge.rows.tolist() == [0] * 99 + [1]


def test_vehicle_scale_rule():
    line = lambda extent: np.array([[0.0, 0.0, 0.0], [extent, 0.0, 0.0]])
    t = [0.0, 1.0]
    assert vehicle_scale(synthetic(t, line(10.0), l=1.0)) == 1.0     # 10 % of the scene
    assert vehicle_scale(synthetic(t, line(49.9), l=1.0)) == 1.0     # just above 2 %
    assert vehicle_scale(synthetic(t, line(100.0), l=1.0)) == 5.0    # 1 %: 5 % needs x 5
    assert vehicle_scale(synthetic(t, line(1000.0), l=1.0)) == 50.0
    assert vehicle_scale(synthetic(t, line(300.0), l=1.0)) == 20.0   # x 15 rounds up to x 20
    assert vehicle_scale(synthetic(t, line(0.0), l=1.0)) == 1.0      # hovering at one point
    # the arm is |(xc, l, zc)|, and the reference counts in the scene size
    assert vehicle_scale(synthetic(t, line(0.0), line(100.0), l=0.6, xc=0.8)) == 5.0


def test_rotation_matches_dynamics(rng):
    from birotor.dynamics import rotation_matrix

    angles = rng.uniform(-3, 3, size=(20, 3))
    ours = rotation_matrices(angles)
    theirs = np.array(rotation_matrix(angles[:, 0], angles[:, 1], angles[:, 2]))  # (3, 3, 20)
    assert np.allclose(ours, np.moveaxis(theirs, -1, 0), atol=1e-12)


def test_vehicle_geometry(rng):
    n = 6
    t = np.arange(n, dtype=float)
    pos = rng.normal(size=(n, 3))
    track = synthetic(t, pos, l=0.8, xc=0.05, zc=0.03)
    track = RunTrack(**{**track.__dict__, "euler": rng.uniform(-1, 1, (n, 3)),
                        "tilt": rng.uniform(-1, 1, (n, 2))})
    rows = np.arange(n)
    for scale in (1.0, 5.0):
        g = vehicle_geometry(track, rows, scale)
        R = rotation_matrices(track.euler)
        assert np.allclose(g["arms"][:, 1], pos)                                # the CoM
        assert np.allclose(g["nose"][:, 1] - pos, scale * 0.5 * track.l * R[:, :, 0])  # along x_B
        for i, sign in ((0, 1.0), (1, -1.0)):
            hub_b = np.array([track.xc, sign * track.l, track.zc])
            hub = pos + scale * R @ hub_b
            assert np.allclose(g["arms"][:, 2 * i], hub)
            axis_b = np.stack([np.sin(track.tilt[:, i]), 0 * t, np.cos(track.tilt[:, i])], axis=1)
            axis_g = np.einsum("nij,nj->ni", R, axis_b)
            a = g[f"axis{i + 1}"]
            assert np.allclose(a[:, 0], hub)
            assert np.allclose(a[:, 1] - hub, scale * AXIS_LENGTH * track.l * axis_g)
            d = g[f"disc{i + 1}"] - hub[:, None, :]
            assert np.allclose(np.linalg.norm(d, axis=-1), scale * DISC_RADIUS * track.l)
            assert np.allclose(np.einsum("nkj,nj->nk", d, axis_g), 0.0, atol=1e-12)  # perpendicular
    level = synthetic([0.0], np.zeros((1, 3)), l=1.0)
    g = vehicle_geometry(level, np.array([0]))
    assert np.allclose(g["arms"][0], [[0, 1, 0], [0, 0, 0], [0, -1, 0]])
    assert np.allclose(g["axis1"][0, 1], [0, 1, AXIS_LENGTH])  # tilt 0: thrust straight up


def test_title_says_how_a_run_ended(run_dir):
    track = load_run(run_dir)
    assert describe(track).startswith("cbfl on circle (run): ok")
    failed = RunTrack(**{**track.__dict__, "status": "diverged", "failed": True, "end_time": 0.5,
                         "reason": "|phi| = 2 > max_tilt = 1.57 $x$\x07"})
    text = describe(failed)
    assert "DIVERGED at t = 0.5 s" in text and "|phi| = 2" in text and text.endswith("$x$")  # printable
    assert describe(RunTrack(**{**track.__dict__, "status": None})).endswith("status unknown")
    # matplotlib's title is not mathtext
    scene = viz_mpl.Scene(failed, "gif", frame_plan(failed, 5, 1.0, 3), 1.0)
    assert scene.fig.get_suptitle().endswith(r"\$x\$")


# --------------------------------------------------------------------------------------------
# Rendering with matplotlib, the writer
# --------------------------------------------------------------------------------------------


def _read_mp4(path: Path) -> tuple[dict, list[np.ndarray]]:
    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    w, h = meta["size"]
    frames = [np.frombuffer(f, dtype=np.uint8).reshape(h, w, 3) for f in gen]
    return meta, frames


def test_mp4_is_written_and_reads_back(run_dir, capsys):
    info = animate_run(run_dir, fps=10, renderer="matplotlib", progress=True)  # RUN_DIR/animation.mp4
    assert info.path == run_dir / "animation.mp4" and info.path.is_file()
    assert info.format == "mp4" and info.fps == 10 and info.size == (800, 600)
    assert info.n_frames == expected_frames(1.99, 10, 1.0, 1500) == 20
    assert info.duration == pytest.approx(1.9) and info.speed == 1.0 and info.vehicle_scale == 1.0
    assert info.renderer == "matplotlib"
    assert capsys.readouterr().err.endswith("\rbirotor animate: frame 20/20\n")
    meta, frames = _read_mp4(info.path)
    assert meta["size"] == (800, 600) and meta["fps"] == pytest.approx(10)
    assert len(frames) == 20
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).max() > 100  # it moves
    assert not [p for p in run_dir.iterdir() if p.name.endswith(".tmp")]  # written atomically


def test_blitted_frames_match_a_full_redraw(run_dir):
    track = load_run(run_dir)
    plan = frame_plan(track, 10, 1.0, 1500)
    scene = viz_mpl.Scene(track, "mp4", plan, 1.0)
    for k in (0, len(plan.rows) - 1):
        fast = scene.render(k).copy()
        full = scene.full_render(k)
        assert fast.shape == full.shape == (600, 800, 3)
        differ = np.abs(fast.astype(int) - full.astype(int)).max(axis=2) > 32
        assert differ.mean() < 1e-3


def test_failed_and_single_row_runs_animate(copy_run, tmp_path):
    d = copy_run()
    lines = (d / "timeseries.csv").read_text().splitlines()
    (d / "timeseries.csv").write_text("\n".join(lines[:2]) + "\n")   # header and one row
    info = json.loads((d / "run.json").read_text())
    info.update(status="diverged", failed=True, end_time=0.01, reason="|z| = 1e4 > max_position")
    (d / "run.json").write_text(json.dumps(info))
    track = load_run(d)
    assert track.n_rows == 1 and track.failed and "DIVERGED" in describe(track)
    res = animate_run(d, tmp_path / "one.gif", renderer="matplotlib")
    assert res.n_frames == 1 and res.duration == 0.0
    with Image.open(res.path) as im:
        assert im.n_frames == 1


def _fake_ffmpeg(tmp_path: Path) -> Path:
    fake = tmp_path / "ffmpeg"
    fake.write_text("#!/bin/sh\ncat > /dev/null\necho 'noise' >&2\necho 'Unknown encoder h264' >&2\nexit 3\n")
    fake.chmod(0o755)
    return fake


def test_ffmpeg_missing_or_failing(run_dir, tmp_path, monkeypatch):
    def missing():
        raise RuntimeError("No ffmpeg exe could be found.\nInstall ffmpeg on your system")

    monkeypatch.setattr(imageio_ffmpeg, "get_ffmpeg_exe", missing)
    with pytest.raises(ConfigError, match="ffmpeg not found") as exc:
        animate_run(run_dir, tmp_path / "a.mp4", max_frames=2)
    one_line(exc.value)
    monkeypatch.setattr(imageio_ffmpeg, "get_ffmpeg_exe", lambda: str(tmp_path / "none"))
    with pytest.raises(ConfigError, match="ffmpeg not found, cannot write an MP4: .*none' is not an exec"):
        animate_run(run_dir, tmp_path / "a.mp4", max_frames=2)
    monkeypatch.setattr(imageio_ffmpeg, "get_ffmpeg_exe", lambda: str(_fake_ffmpeg(tmp_path)))
    with pytest.raises(RenderError, match="ffmpeg failed writing .*a.mp4: Unknown encoder h264") as exc:
        animate_run(run_dir, tmp_path / "a.mp4", max_frames=2, renderer="matplotlib")
    one_line(exc.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ffmpeg"]  # no partial file left


@pytest.mark.slow
def test_ffmpeg_failing_cli_exit_code(run_dir, tmp_path, monkeypatch):
    """With either renderer (auto: MuJoCo where it works), a failing ffmpeg is exit code 1."""
    monkeypatch.setenv("IMAGEIO_FFMPEG_EXE", str(_fake_ffmpeg(tmp_path)))
    for renderer in ("auto", "matplotlib"):
        code, _, stderr = _cli(["animate", str(run_dir), "--renderer", renderer, "--max-frames", "3",
                                "--out", str(tmp_path / "a.mp4")], None)
        assert code == 1 and stderr.count("\n") == 1 and "Unknown encoder h264" in stderr, stderr
        assert sorted(p.name for p in tmp_path.iterdir()) == ["ffmpeg"]


# --------------------------------------------------------------------------------------------
# The MuJoCo renderer (birotor.viz.mujoco) and the choice of renderer
# --------------------------------------------------------------------------------------------


def _needs_mujoco_gl() -> None:
    found = viz_mujoco.probe()
    if not found.ok:
        pytest.skip(f"MuJoCo's offscreen renderer does not work here: {found.reason}")


def _probe_answers(monkeypatch, backend: str | None, reason: str = "") -> None:
    answer = viz_mujoco.Probe(backend, reason)
    monkeypatch.setattr(viz_mujoco, "probe", lambda refresh=False: answer)


def test_probe_is_cached_and_names_the_backend(monkeypatch):
    first = viz_mujoco.probe()
    assert viz_mujoco.probe() is first
    assert first.ok == (first.backend in viz_mujoco.KNOWN_BACKENDS)
    assert first.ok or first.reason
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    assert viz_mujoco.candidate_backends() == ("osmesa",)
    monkeypatch.setenv("MUJOCO_GL", "vtk")
    assert viz_mujoco.candidate_backends() == viz_mujoco.BACKENDS


def test_mujoco_frames_pose_the_model_on_a_copy(run_dir):
    """The pose of a frame (no OpenGL needed): position, attitude and tilts, on a copy of the
    cached model; and the clock stamped into each frame."""
    from birotor.plants.mjcf import build_model

    track = load_run(run_dir)
    plan = frame_plan(track, 5, 1.0, 1500)
    vehicle = vehicle_of_run(run_dir)
    fr = viz_mujoco.Frames(track, vehicle, plan, (320, 240))
    k = len(plan.rows) - 1
    fr.pose(k)
    row = plan.rows[k]
    body = lambda name: mujoco_body(fr.model, name)
    assert np.allclose(fr.data.xpos[body("airframe")], track.position[row])
    air = fr.data.xquat[body("airframe")]
    R = np.zeros(9)
    import mujoco

    mujoco.mju_quat2Mat(R, air)
    assert np.allclose(R.reshape(3, 3), rotation_matrices(track.euler[row]), atol=1e-12)
    # the rotor 1 body is the airframe turned about y_B by tilt1
    rel = quat_mul(quat_conj(air), fr.data.xquat[body("tilt1")])
    half = track.tilt[row, 0] / 2
    assert np.allclose(np.abs(rel), np.abs([np.cos(half), 0, np.sin(half), 0]), atol=1e-9)
    # the tilts were set on a copy: the cached model is still untilted
    cached = build_model(vehicle, viz_mujoco._TIMESTEP, "run.json config.vehicle")
    assert cached is not fr.model
    assert np.array_equal(cached.body_quat[1:], np.tile([1.0, 0.0, 0.0, 0.0], (cached.nbody - 1, 1)))
    # the camera follows at the distance where the vehicle (both rotors' reach) spans
    # VEHICLE_FILL of the frame's height
    assert fr.px_per_m * 2 * 1.4 * track.arm == pytest.approx(viz_mujoco.VEHICLE_FILL * 240)
    # the clock (top left) and the inset (top right: the vehicle's dot moves) differ between the
    # first and the last frame, stamped in dark on the light sky; a scale bar bottom right
    blank = np.full((240, 320, 3), 235, dtype=np.uint8)
    first, last = fr.stamp(blank, int(plan.rows[0])), fr.stamp(blank, int(row))
    assert first.shape == (240, 320, 3) and first.dtype == np.uint8
    assert np.abs(first[:70, :160].astype(int) - last[:70, :160].astype(int)).max() > 100
    side = fr.stamp.inset.side
    inset = lambda im: im[8:8 + side, -side - 8:].astype(int)
    assert np.abs(inset(first) - inset(last)).max() > 100
    assert fr.stamp.bar_m > 0 and (first[-60:, -fr.stamp.bar_px - 12:-12] < 60).all(axis=2).any()


def mujoco_body(model, name: str) -> int:
    import mujoco

    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)


def quat_conj(q):
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_mul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


@pytest.mark.slow
def test_mujoco_mp4_frames(run_dir, tmp_path, capsys):
    _needs_mujoco_gl()
    out = tmp_path / "mj.mp4"
    info = animate_run(run_dir, out, fps=10, renderer="mujoco", progress=True)
    assert capsys.readouterr().err.endswith("\rbirotor animate: frame 20/20\n")  # the child's count
    assert info.renderer == "mujoco" and info.path == out and info.format == "mp4"
    assert info.size == (800, 600) and info.n_frames == expected_frames(1.99, 10, 1.0, 1500) == 20
    assert info.duration == pytest.approx(1.9) and info.vehicle_scale == 1.0
    meta, frames = _read_mp4(out)
    assert meta["size"] == (800, 600) and meta["fps"] == pytest.approx(10) and len(frames) == 20
    for f in (frames[0], frames[10], frames[-1]):
        assert f.astype(float).std() > 5   # not blank
    # below the title and the clock, above the legend: the scene alone; the vehicle moves
    scene = [f[90:560].astype(int) for f in frames]
    assert np.abs(scene[0] - scene[-1]).max() > 100
    assert (np.abs(scene[0] - scene[-1]).max(axis=2) > 40).mean() > 1e-3
    # the clock (top left) differs
    assert np.abs(frames[0][:70, :160].astype(int) - frames[-1][:70, :160].astype(int)).max() > 100
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


@pytest.mark.slow
def test_cli_gif_auto_and_matplotlib(run_dir, tmp_path, capsys):
    out = tmp_path / "flight.gif"
    code, stdout, stderr = _cli(["animate", str(run_dir), "--gif", "--fps", "5", "--speed", "0.5",
                                 "--out", str(out)], capsys)
    n = expected_frames(1.99, 5, 0.5, 1500)
    assert (code, stderr) == (0, "") and n == 20
    renderer = "mujoco" if viz_mujoco.probe().ok else "matplotlib"   # auto
    assert stdout == f"wrote {out} ({n} frames, {renderer} renderer)\n"
    with Image.open(out) as im:
        assert im.format == "GIF" and im.n_frames == n and im.size == (480, 360)
    code, stdout, _ = _cli(["animate", str(run_dir), "--format", "gif", "--max-frames", "3",
                            "--out", str(out), "--quiet"], capsys)
    assert (code, stdout) == (0, "")
    with Image.open(out) as im:
        assert im.n_frames == 3
    code, stdout, stderr = _cli(["animate", str(run_dir), "--renderer", "matplotlib", "--fps", "5",
                                 "--max-frames", "3", "--out", str(out)], capsys)
    assert (code, stderr) == (0, "") and stdout == f"wrote {out} (3 frames, matplotlib renderer)\n"
    with Image.open(out) as im:
        assert im.n_frames == 3 and im.size == (480, 360)


@pytest.mark.slow
def test_cli_mujoco(run_dir, tmp_path, capsys):
    _needs_mujoco_gl()
    out = tmp_path / "mj.gif"
    code, stdout, stderr = _cli(["animate", str(run_dir), "--renderer", "mujoco", "--max-frames", "4",
                                 "--out", str(out)], capsys)
    assert (code, stderr) == (0, "") and stdout == f"wrote {out} (4 frames, mujoco renderer)\n"
    with Image.open(out) as im:
        assert im.format == "GIF" and im.n_frames == 4 and im.size == (480, 360)


def test_mujoco_unavailable(run_dir, tmp_path, monkeypatch, capsys):
    _probe_answers(monkeypatch, None, "egl: ImportError: Unable to load EGL library")
    with pytest.raises(ConfigError) as exc:
        animate_run(run_dir, tmp_path / "a.mp4", max_frames=2, renderer="mujoco")
    msg = one_line(exc.value)
    assert msg.startswith("--renderer mujoco: MuJoCo's offscreen renderer needs EGL (Debian: libegl1 "
                          "libegl-mesa0) or OSMesa (libosmesa6); set MUJOCO_GL"), msg
    assert "Unable to load EGL library" in msg and not (tmp_path / "a.mp4").exists()
    info = animate_run(run_dir, tmp_path / "a.mp4", max_frames=2)          # auto: matplotlib
    assert info.renderer == "matplotlib" and len(_read_mp4(info.path)[1]) == 2
    code, stdout, stderr = _cli(["animate", str(run_dir), "--renderer", "mujoco", "--out",
                                 str(tmp_path / "b.gif")], capsys)
    assert code == 2 and stdout == "" and stderr.count("\n") == 1 and "needs EGL" in stderr


def test_mujoco_child_fails(run_dir, tmp_path, monkeypatch):
    """A renderer process that fails (here: MuJoCo refuses the backend as it is imported) leaves
    nothing behind: one line with ``--renderer mujoco``, a fallback to matplotlib with auto."""
    _probe_answers(monkeypatch, "no-such-gl")
    with pytest.raises(ConfigError, match=r"^--renderer mujoco: the renderer process failed \(.*MUJOCO_GL"
                       ) as exc:
        animate_run(run_dir, tmp_path / "a.gif", max_frames=2, renderer="mujoco")
    one_line(exc.value)
    assert list(tmp_path.iterdir()) == []
    assert animate_run(run_dir, tmp_path / "a.gif", max_frames=2).renderer == "matplotlib"


@pytest.mark.slow
def test_mujoco_without_a_context(run_dir, tmp_path, monkeypatch):
    """GLFW without a display: the OpenGL context fails in the renderer process."""
    for var in ("DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(var, raising=False)
    track = load_run(run_dir)
    options = {"fps": 5.0, "speed": 1.0, "max_frames": 2, "exe": None}
    with pytest.raises(ConfigError, match=r"^--renderer mujoco: the glfw OpenGL context failed: .*needs EGL"
                       ) as exc:
        viz_mujoco.render_run(track, tmp_path / "a.gif", tmp_path / "a.gif", "gif", options, "glfw", print)
    one_line(exc.value)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_mujoco_needs_the_whole_vehicle(copy_run, tmp_path):
    d = copy_run()
    _edit_json(d, lambda i: i["config"]["vehicle"].pop("m"))
    assert load_run(d).l > 0                                     # the matplotlib path needs xc, l, zc only
    info = animate_run(d, tmp_path / "a.gif", max_frames=2)      # auto: falls back
    assert info.renderer == "matplotlib"
    if viz_mujoco.probe().ok:
        match = r"^--renderer mujoco: cannot rebuild the run's vehicle: .*run.json"
        with pytest.raises(ConfigError, match=match) as exc:
            animate_run(d, tmp_path / "b.gif", max_frames=2, renderer="mujoco")
        one_line(exc.value)
        assert not (tmp_path / "b.gif").exists()
    with pytest.raises(ConfigError, match=r"run.json config.vehicle") as exc:
        vehicle_of_run(d)
    one_line(exc.value)
    (d / "run.json").write_text("{}")
    with pytest.raises(ConfigError, match=r"run.json: no 'config.vehicle' table"):
        vehicle_of_run(d)


# --------------------------------------------------------------------------------------------
# Bad inputs: one-line ConfigError naming the file or option and the value
# --------------------------------------------------------------------------------------------


def _edit_csv(d: Path, fn) -> None:
    p = d / "timeseries.csv"
    p.write_text(fn(p.read_text().splitlines(keepends=True)))


def _set_cell(lines, row, col, value):
    header = lines[0].rstrip("\n").split(",")
    fields = lines[row].rstrip("\n").split(",")
    fields[header.index(col)] = value
    lines[row] = ",".join(fields) + "\n"
    return "".join(lines)


def _drop_col(lines, col):
    j = lines[0].rstrip("\n").split(",").index(col)
    return "".join(",".join(f for i, f in enumerate(ln.rstrip("\n").split(",")) if i != j) + "\n"
                   for ln in lines)


def _swap(lines, i, j):
    lines[i], lines[j] = lines[j], lines[i]
    return "".join(lines)


def _edit_json(d: Path, fn) -> None:
    p = d / "run.json"
    info = json.loads(p.read_text())
    fn(info)
    p.write_text(json.dumps(info))


CSV_CASES = [
    ("missing column", lambda ls: _drop_col(ls, "tilt1"),
     r"timeseries.csv: header lacks column\(s\) 'tilt1'"),
    ("two missing", lambda ls: _drop_col(_drop_col(ls, "x").splitlines(True), "psi"),
     r"lacks column\(s\) 'x', 'psi'"),
    ("no header", lambda ls: "".join(ls[1:]), r"header lacks column\(s\) 't', 'x'"),
    ("text", lambda ls: _set_cell(ls, 5, "y", "abc"), r"line 6, column 'y': not a number: 'abc'"),
    ("hex", lambda ls: _set_cell(ls, 3, "omega1", "0x10"), r"line 4, column 'omega1': not a number: '0x10'"),
    ("empty field", lambda ls: _set_cell(ls, 2, "z", ""), r"line 3, column 'z': not a number: ''"),
    ("nan", lambda ls: _set_cell(ls, 7, "z", "nan"), r"column 'z' must be finite, got nan in data row 7"),
    ("inf", lambda ls: _set_cell(ls, 9, "tilt2", "-inf"),
     r"column 'tilt2' must be finite, got -inf in data row 9"),
    ("overflow", lambda ls: _set_cell(ls, 4, "x", "1e999"), r"column 'x' must be finite, got inf"),
    ("far away", lambda ls: _set_cell(ls, 4, "x_ref", "1e12"),
     r"'x_ref' must be at most 1e\+09 in magnitude"),
    ("unsorted t", lambda ls: _swap(ls, 3, 4),
     r"'t' must increase strictly, but data row 4 has t = 0.02\d* after t = 0.03"),
    ("repeated t", lambda ls: _set_cell(ls, 6, "t", "0.04"),
     r"'t' must increase strictly, but data row 6 has t"),
    ("ragged row", lambda ls: _set_cell(ls, 8, "x", "1,2"), r"line 9 has 40 fields, the header has 39"),
    ("short row", lambda ls: "".join(ls[:5]) + "1,2,3\n", r"line 6 has 3 fields, the header has 39"),
    ("header only", lambda ls: ls[0], r"no data rows \(at least 1 is needed\)"),
    ("empty", lambda ls: "", r"timeseries.csv: empty file"),
    ("duplicate column", lambda ls: ls[0].replace(",x_dot,", ",x,", 1) + "".join(ls[1:]),
     r"column 'x' appears twice"),
]


@pytest.mark.parametrize(("fn", "match"), [c[1:] for c in CSV_CASES], ids=[c[0] for c in CSV_CASES])
def test_bad_timeseries(copy_run, fn, match):
    d = copy_run()
    _edit_csv(d, fn)
    with pytest.raises(ConfigError, match=match) as exc:
        load_run(d)
    assert str(d / "timeseries.csv") in one_line(exc.value)


def test_binary_timeseries(copy_run):
    d = copy_run()
    p = d / "timeseries.csv"
    data = p.read_bytes()
    line = data[:500].count(b"\n") + 1
    cases = [
        (data[:500] + b"\x00\x01" + data[500:], f"binary file, not text .NUL byte on line {line}."),
        (data[:500] + b"\xff\xfe" + data[500:], rf"not a text \(UTF-8\) file: invalid byte on line {line},"),
        (b"\x89PNG\r\n\x1a\n" + bytes(range(256)), "binary file|not a text"),
        (b"\xef\xbb\xbf" + data, None),  # a byte-order mark is fine
    ]
    for blob, match in cases:
        p.write_bytes(blob)
        if match is None:
            assert load_run(d).n_rows == 200
            continue
        with pytest.raises(ConfigError, match=match) as exc:
            load_run(d)
        assert str(p) in one_line(exc.value)


def _vehicle(**kw):
    return lambda info: info["config"]["vehicle"].update(**kw)


JSON_CASES = [
    ("no vehicle", lambda i: i["config"].pop("vehicle"), r"'config.vehicle' must be an object"),
    ("no config", lambda i: i.pop("config"), r"'config' must be an object"),
    ("no l", lambda i: i["config"]["vehicle"].pop("l"), r"'config.vehicle' lacks 'l'"),
    ("text xc", _vehicle(xc="abc"), r"'config.vehicle.xc' must be a number, got 'abc'"),
    ("null zc", _vehicle(zc=None), r"'config.vehicle.zc' must be a number, got None"),
    ("inf l", _vehicle(l="inf"), r"'config.vehicle.l' must be a number, got 'inf'"),
    ("zero l", _vehicle(l=0), r"'config.vehicle.l' must be in \[1e-06, 1e\+06\], got 0"),
    ("bool xc", _vehicle(xc=True), r"'config.vehicle.xc' must be a number, got True"),
    ("huge xc", _vehicle(xc=10 ** 400), r"'config.vehicle.xc' is too large"),
    ("status", lambda i: i.update(status=3), r"'status' must be a string, got 3"),
    ("failed", lambda i: i.update(failed="yes"), r"'failed' must be true or false, got 'yes'"),
]


@pytest.mark.parametrize(("fn", "match"), [c[1:] for c in JSON_CASES], ids=[c[0] for c in JSON_CASES])
def test_bad_run_json(copy_run, fn, match):
    d = copy_run()
    _edit_json(d, fn)
    with pytest.raises(ConfigError, match=match) as exc:
        load_run(d)
    assert str(d / "run.json") in one_line(exc.value)


@pytest.mark.parametrize(("text", "match"), [
    ("{not json", "invalid JSON"),
    ('{"config": {"vehicle": {"xc": NaN, "l": 1, "zc": 0}}}', "'NaN' is not strict JSON"),
    ("[1, 2]", "must be a JSON object, got"),
    ("", "invalid JSON"),
])
def test_invalid_run_json(copy_run, text, match):
    d = copy_run()
    (d / "run.json").write_text(text)
    with pytest.raises(ConfigError, match=match) as exc:
        load_run(d)
    assert str(d / "run.json") in one_line(exc.value)


def test_bad_run_folder(copy_run, tmp_path):
    cases = [(tmp_path / "nope", "no such folder"), ((tmp_path / "afile"), "not a folder")]
    (tmp_path / "afile").write_text("x")
    d = copy_run()
    (d / "timeseries.csv").unlink()
    cases.append((d, r"timeseries.parquet: file not found \(a run folder, .* holds timeseries.parquet or "
                     r"timeseries.csv"))
    d2 = copy_run("run2")
    (d2 / "run.json").unlink()
    cases.append((d2, r"run.json: file not found"))
    d3 = copy_run("run3")
    (d3 / "timeseries.csv").unlink()
    (d3 / "timeseries.csv").mkdir()
    cases.append((d3, r"timeseries.csv: is a folder"))
    for path, match in cases:
        with pytest.raises(ConfigError, match=match) as exc:
            animate_run(path)
        assert str(path) in one_line(exc.value)
    for bad in ("", "a\x00b", 5):
        with pytest.raises(ConfigError) as exc:
            load_run(bad)
        one_line(exc.value)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"fps": 0}, r"'fps' must be in \(0, 240\]"),
    ({"fps": 241}, r"'fps' must be in \(0, 240\].*got 241"),
    ({"fps": float("nan")}, r"'fps' must be finite, got nan"),
    ({"fps": "30"}, r"'fps' must be a number, got '30'"),
    ({"fps": True}, r"'fps' must be a number, got True"),
    ({"speed": 0}, r"'speed' must be in \(0, 1000\]"),
    ({"speed": 1001}, r"'speed' must be in \(0, 1000\].*got 1001"),
    ({"speed": -1}, r"'speed' must be in"),
    ({"max_frames": 0}, r"'max_frames' must be an integer in \[1, 100000\], got 0"),
    ({"max_frames": 100001}, r"'max_frames' must be an integer in \[1, 100000\], got 100001"),
    ({"max_frames": 2.5}, r"'max_frames' must be an integer .* got 2.5"),
    ({"max_frames": True}, r"'max_frames' must be an integer .* got True"),
    ({"fmt": "avi"}, r"'fmt' must be one of mp4, gif, got 'avi'"),
    ({"renderer": "vtk"}, r"'renderer' must be one of auto, mujoco, matplotlib, got 'vtk'"),
    ({"renderer": None}, r"'renderer' must be one of auto, mujoco, matplotlib, got None"),
])
def test_bad_options(run_dir, kwargs, match):
    with pytest.raises(ConfigError, match=match) as exc:
        animate_run(run_dir, **kwargs)
    assert one_line(exc.value).startswith("animate_run: ")


def test_bad_output_paths(run_dir, tmp_path):
    csv_before = (run_dir / "timeseries.csv").read_bytes()
    (tmp_path / "dir.mp4").mkdir()
    link = tmp_path / "link.mp4"
    link.symlink_to(run_dir / "timeseries.csv")
    (tmp_path / "file").write_text("")
    cases = [
        (tmp_path / "missing" / "a.mp4", {}, r"folder .*missing does not exist"),
        (tmp_path / "file" / "a.mp4", {}, r"file is not a folder"),
        (tmp_path / "a.avi", {}, r"must end in .mp4 or .gif, got '.avi'"),
        (tmp_path / "a", {}, r"must end in .mp4 or .gif, got 'a'"),
        (tmp_path / "a.mp4", {"fmt": "gif"}, r"a .mp4 file name, but the format asked is 'gif'"),
        (tmp_path / "dir.mp4", {}, r"dir.mp4: is a folder"),
        (link, {}, r"refusing to overwrite the run's own timeseries.csv"),
        (run_dir / "timeseries.csv", {}, r"must end in .mp4 or .gif, got '.csv'"),
        (run_dir / "run.json", {"fmt": "mp4"}, r"must end in .mp4 or .gif, got '.json'"),
        ("", {}, r"--out: empty path"),
    ]
    for out, kw, match in cases:
        with pytest.raises(ConfigError, match=match) as exc:
            animate_run(run_dir, out, max_frames=1, **kw)
        one_line(exc.value)
    assert (run_dir / "timeseries.csv").read_bytes() == csv_before


# --------------------------------------------------------------------------------------------
# The command line
# --------------------------------------------------------------------------------------------


def _cli(argv: list[str], capsys) -> tuple[int, str, str]:
    """Run ``birotor.cli.main`` in-process: exit code, stdout, stderr."""
    from birotor.cli import main

    out, err = io.StringIO(), io.StringIO()
    if capsys is not None:
        capsys.readouterr()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse errors
            code = int(exc.code)
    return code, out.getvalue(), err.getvalue()


@pytest.mark.parametrize(("args", "match"), [
    (["--fps", "500"], "--fps must be a finite number in (0, 240], got '500'"),
    (["--fps", "abc"], "--fps must be a finite number > 0, got 'abc'"),
    (["--speed", "0"], "--speed must be a finite number > 0, got '0'"),
    (["--speed", "2000"], "--speed must be a finite number in (0, 1000], got '2000'"),
    (["--max-frames", "0"], "--max-frames must be an integer >= 1 and below 100001, got '0'"),
    (["--max-frames", "1.5"], "--max-frames must be an integer"),
    (["--gif", "--format", "mp4"], "not allowed with argument"),
    (["--format", "avi"], "invalid choice: 'avi'"),
    (["--out", "x.mp4", "--gif"], "x.mp4: a .mp4 file name, but the format asked is 'gif'"),
    (["--out", "/nonexistent-dir/x.mp4"], "folder /nonexistent-dir does not exist"),
    (["--renderer", "vtk"], "invalid choice: 'vtk'"),
])
def test_cli_errors_are_one_line(run_dir, args, match, capsys):
    code, stdout, stderr = _cli(["animate", str(run_dir), *args], capsys)
    assert code == 2 and stdout == ""
    assert stderr.startswith("birotor: error: ") and stderr.count("\n") == 1 and match in stderr, stderr


def test_cli_bad_run_folder(tmp_path, capsys):
    code, _, stderr = _cli(["animate", str(tmp_path / "nope")], capsys)
    assert code == 2 and stderr == f"birotor: error: run folder {tmp_path / 'nope'}: no such folder\n"
    code, _, stderr = _cli(["animate"], capsys)
    assert code == 2 and stderr.count("\n") == 1 and "RUN_DIR" in stderr


# --------------------------------------------------------------------------------------------
# Fuzz: a mutated run folder loads, or fails with a one-line ConfigError -- nothing else
# --------------------------------------------------------------------------------------------

_CELLS = st.one_of(
    st.sampled_from(["nan", "inf", "-inf", "", " ", "abc", "1e999", "-1e400", "0x10", "1_0", "\u0661",
                     "1e12", "-0", "+5", ".5", "5.", "1e-320", "\x00", "\"1\"", "#"]),
    st.text(max_size=12),
    st.floats().map(repr),
)
_JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=20),
    lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=5), c, max_size=3),
    max_leaves=8)

_CSV_OPS = st.one_of(
    st.tuples(st.just("insert"), st.integers(0, 40), st.text(max_size=60)),
    st.tuples(st.just("drop_col"), st.sampled_from(REQUIRED_COLUMNS + ("u1", "V_x")), st.booleans()),
    st.tuples(st.just("cell"), st.integers(0, 40), st.sampled_from(REQUIRED_COLUMNS + ("omega2",)), _CELLS),
    st.tuples(st.just("swap"), st.integers(1, 40), st.integers(1, 40)),
    st.tuples(st.just("splice"), st.integers(0, 6000), st.binary(max_size=40)),
    st.tuples(st.just("truncate"), st.integers(0, 6000)),
    st.tuples(st.just("keep_rows"), st.integers(0, 3)),
)
_JSON_OPS = st.one_of(
    st.tuples(st.just("vehicle"), st.sampled_from(["xc", "l", "zc"]), _JSON),
    st.tuples(st.just("vehicle_nan"), st.sampled_from(["xc", "l", "zc"]),
              st.sampled_from([math.nan, math.inf])),
    st.tuples(st.just("delete"), st.sampled_from(["config", "vehicle", "xc", "l", "zc", "status"])),
    st.tuples(st.just("top"), st.sampled_from(["status", "reason", "failed", "end_time", "config"]), _JSON),
    st.tuples(st.just("replace"), _JSON),
    st.tuples(st.just("splice"), st.integers(0, 3000), st.binary(max_size=20)),
)


def _mutate_csv(data: bytes, ops) -> bytes:
    for op in ops:
        lines = data.decode("utf-8", errors="surrogateescape").split("\n")
        kind = op[0]
        if kind == "insert":
            lines.insert(min(op[1], len(lines)), op[2])
        elif kind == "drop_col":
            header = lines[0].split(",")
            if op[1] in header:
                j = header.index(op[1])
                upto = 1 if op[2] else len(lines)  # the header only, or every line
                lines[:upto] = [",".join(f for i, f in enumerate(ln.split(",")) if i != j)
                                for ln in lines[:upto]]
        elif kind == "cell":
            header = lines[0].split(",")
            if op[2] in header and op[1] < len(lines):
                fields = lines[op[1]].split(",")
                j = header.index(op[2])
                if j < len(fields):
                    fields[j] = op[3]
                    lines[op[1]] = ",".join(fields)
        elif kind == "swap":
            i, j = min(op[1], len(lines) - 1), min(op[2], len(lines) - 1)
            lines[i], lines[j] = lines[j], lines[i]
        elif kind == "keep_rows":
            lines = lines[: op[1] + 1]
        data = "\n".join(lines).encode("utf-8", errors="surrogateescape")
        if kind == "splice":
            data = data[: op[1]] + op[2] + data[op[1]:]
        elif kind == "truncate":
            data = data[: op[1]]
    return data


def _mutate_json(text: str, ops) -> bytes:
    info = json.loads(text)
    raw = None
    for op in ops:
        kind = op[0]
        veh = info.get("config", {}).get("vehicle") if isinstance(info, dict) and isinstance(
            info.get("config"), dict) else None
        if kind in ("vehicle", "vehicle_nan") and isinstance(veh, dict):
            veh[op[1]] = op[2]
        elif kind == "delete" and isinstance(info, dict):
            if op[1] in ("config", "status"):
                info.pop(op[1], None)
            elif isinstance(veh, dict):
                if op[1] == "vehicle":
                    info["config"].pop("vehicle")
                else:
                    veh.pop(op[1], None)
        elif kind == "top" and isinstance(info, dict):
            info[op[1]] = op[2]
        elif kind == "replace":
            info = op[1]
        elif kind == "splice":
            b = json.dumps(info).encode()
            raw = b[: op[1]] + op[2] + b[op[1]:]
    return raw if raw is not None else json.dumps(info).encode()  # NaN/Infinity tokens included


@pytest.fixture(scope="module")
def fuzz_base(run_dir) -> tuple[bytes, str]:
    lines = (run_dir / "timeseries.csv").read_bytes().split(b"\n")
    return b"\n".join(lines[:41]) + b"\n", (run_dir / "run.json").read_text()


@settings(max_examples=40, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(csv_ops=st.lists(_CSV_OPS, max_size=3), json_ops=st.lists(_JSON_OPS, max_size=2))
def test_fuzz_load_run(fuzz_base, tmp_path_factory, csv_ops, json_ops):
    csv0, json0 = fuzz_base
    d = tmp_path_factory.getbasetemp() / "animate-fuzz"
    d.mkdir(exist_ok=True)
    (d / "timeseries.csv").write_bytes(_mutate_csv(csv0, csv_ops))
    (d / "run.json").write_bytes(_mutate_json(json0, json_ops))
    try:
        track = load_run(d)
    except ConfigError as exc:
        msg = one_line(exc)
        assert "timeseries.csv" in msg or "run.json" in msg, msg
        return
    # loaded: everything the renderer computes from it works, without rendering
    assert track.n_rows >= 1 and np.all(np.diff(track.t) > 0)
    for a in (track.position, track.euler, track.reference, track.tilt):
        assert a.shape[0] == track.n_rows and np.all(np.isfinite(a))
    plan = frame_plan(track, 30, 1.0, 50)
    scale = vehicle_scale(track)
    assert math.isfinite(scale) and scale >= 1
    g = vehicle_geometry(track, plan.rows, scale)
    assert all(np.all(np.isfinite(v)) for v in g.values())
    assert describe(track)


def test_parquet_run_reads_the_same(run_dir, tmp_path):
    """A run folder with ``timeseries.parquet`` (the default of ``simulate``) reads as the same
    track as its CSV twin; a damaged or mistyped Parquet file is refused in one line."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from birotor.experiment import write_timeseries
    from birotor.viz.track import read_timeseries

    names, data = read_timeseries(run_dir / "timeseries.csv")
    d = tmp_path / "pq"
    d.mkdir()
    shutil.copyfile(run_dir / "run.json", d / "run.json")
    write_timeseries(d / "timeseries.parquet", list(names), data, "parquet")
    a, b = load_run(run_dir), load_run(d)
    for f in ("t", "position", "euler", "reference", "tilt"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    p = d / "timeseries.parquet"
    pq.write_table(pa.table({n: (data[:, j].astype(np.int64) if n == "x" else data[:, j])
                             for j, n in enumerate(names)}), p)
    with pytest.raises(ConfigError, match=r"column 'x' must be float64, got int64"):
        load_run(d)
    pq.write_table(pa.table({n: data[:, j] for j, n in enumerate(names) if n != "tilt1"}), p)
    with pytest.raises(ConfigError, match=r"timeseries.parquet: lacks column\(s\) 'tilt1'"):
        load_run(d)
    p.write_bytes(b"PAR1 not really")
    with pytest.raises(ConfigError, match=r"timeseries.parquet: not a Parquet file") as exc:
        load_run(d)
    assert "\n" not in str(exc.value)
    x = data.copy()
    x[3, names.index("z")] = np.nan
    write_timeseries(p, list(names), x, "parquet")
    with pytest.raises(ConfigError, match=r"column 'z' must be finite, got nan in data row 4"):
        load_run(d)


def test_scale_bar_lengths_are_round_and_never_longer_than_asked():
    """``nice_floor`` (the scale bar's length) is the largest 1-2-5 number at most ``x``."""
    from birotor.viz.scene import nice_floor

    for x, want in ((1.0, 1.0), (0.99, 0.5), (2.4, 2.0), (7.0, 5.0), (0.031, 0.02), (12.0, 10.0)):
        assert nice_floor(x) == pytest.approx(want)
