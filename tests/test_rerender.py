"""Re-rendering a saved run from its log (bullet_swarm.output.replay, python -m
bullet_swarm.render): every run keeps replay.npz; the re-rendered frames are the original
video's at the same size and fps; other sizes, rates, windows and views; the particles'
compact format; the command line's exit codes."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import imageio.v2 as iio
import numpy as np
import pytest

from bullet_swarm import scenario as scenario_mod
from bullet_swarm.output.folder import run_and_save
from bullet_swarm.output.replay.particles import GRID_REACH, to_grid
from bullet_swarm.output.replay import (REPLAY_FILE, Replay, ReplayError, decode_particles,
                                        encode_particles, frame_ticks, plan_frames,
                                        render_frames, rerender)

REPO = Path(__file__).resolve().parents[1]

POINT_MASS = {
    "name": "rerender_pm", "duration_s": 1.2, "seed": 0, "curve": {"kind": "paper"},
    "agents": {"count": 3, "s0": [0.3, 2.2, 4.4]},
    "video": {"enabled": True, "fps": 30, "size": [320, 200], "renderer": "tiny"},
}


def frames_of(path) -> np.ndarray:
    reader = iio.get_reader(path, "ffmpeg")
    try:
        return np.stack([f for f in reader])
    finally:
        reader.close()


@pytest.fixture(scope="module")
def point_mass_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("rerender") / "pm"
    out.mkdir()
    result = run_and_save(scenario_mod.from_dict(POINT_MASS), out, progress=False, plots=False)
    assert result.summary["video"]["status"] == "ok"
    return out, result


@pytest.fixture(scope="module")
def particle_run(tmp_path_factory):
    sc = scenario_mod.with_overrides(scenario_mod.load("paper_physics_4"), **{
        "duration_s": 1.5, "video.size": [320, 200], "video.renderer": "tiny"})
    out = tmp_path_factory.mktemp("rerender") / "pp4"
    out.mkdir()
    result = run_and_save(sc, out, progress=False, plots=False)
    assert result.summary["video"]["status"] == "ok" and result.summary["downwash"]
    return out, result


@pytest.fixture(scope="module")
def fed(tmp_path_factory):
    """A short paper_physics_4 run (quadrotors, air particles) drawn in this process, and a
    re-render of it, with every FrameRenderer.render call's inputs kept: the time, the
    positions, the caption's distance, the particles and the moving links' poses the
    renderer's scene held. ``(run calls, re-render calls, replay)``."""
    from bullet_swarm.output.folder import VideoRecorder
    from bullet_swarm.output.render import FrameRenderer
    from bullet_swarm.output.render.backend import scene_source

    calls: list[dict] = []
    render = FrameRenderer.render

    def kept(self, t_s, positions_m, d_m, particles_m=None):
        scene = scene_source(self.source_client)
        links = sorted({(b, row[0]) for b in self.body_ids for row in scene.visual_shapes(b)})
        calls.append({"t": t_s, "pos": np.array(positions_m, float), "d": d_m,
                      "parts": None if particles_m is None else np.array(particles_m, float),
                      "poses": {bl: tuple(np.array(v, float) for v in scene.pose(*bl))
                                for bl in links}})
        return render(self, t_s, positions_m, d_m, particles_m)

    sc = scenario_mod.with_overrides(scenario_mod.load("paper_physics_4"), **{
        "duration_s": 1.0, "video.size": [160, 100], "video.renderer": "tiny"})
    out = tmp_path_factory.mktemp("rerender") / "fed"
    out.mkdir()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(VideoRecorder, "BACKGROUND", False)
        mp.setattr(FrameRenderer, "render", kept)
        result = run_and_save(sc, out, progress=False, plots=False)
        run_calls = list(calls)
        calls.clear()
        rerender(out, jobs=1)
        again = list(calls)
    assert result.summary["video"]["status"] == "ok"
    return run_calls, again, Replay.load(out / REPLAY_FILE)


def test_the_rerender_feeds_the_renderer_what_the_run_fed_it(fed):
    """Frame by frame, the inputs of the re-rendered frames are the run's: times, captions,
    positions and poses exactly (float64 kept), so an error of a millimetre anywhere shows
    (pixels could not: at this size a pixel is centimetres)."""
    run_calls, again, _ = fed
    assert len(again) == len(run_calls) == 31
    for a, b in zip(run_calls, again):
        assert a["t"] == b["t"] and a["d"] == b["d"]
        assert np.array_equal(a["pos"], b["pos"])
        assert a["poses"].keys() == b["poses"].keys()
        assert len(a["poses"]) == 4                     # 4 drones, one visual link each
        for link, (pos, orn) in a["poses"].items():
            assert np.array_equal(pos, b["poses"][link][0]), link
            assert np.array_equal(orn, b["poses"][link][1]), link


def test_rerendered_particles_are_within_half_a_grid_step(fed):
    """Each particle the re-render draws is the one the run drew, rounded to the grid: at
    most half a step away in each coordinate (truncating would put them up to a whole step
    off), and as many of them."""
    run_calls, again, rep = fed
    q = rep.particle_quantum_m
    counted = 0
    for a, b in zip(run_calls, again):
        if a["parts"] is None:
            assert b["parts"] is None
            continue
        assert b["parts"].shape == a["parts"].shape
        # The reference: the run's particles to their nearest grid point, in float64, sorted
        # as the file sorts them.
        grid = np.round((a["parts"] - rep.particle_origin_m) / q).astype(np.int64)
        order = np.lexsort((grid[:, 2], grid[:, 1], grid[:, 0]))
        err = np.abs(b["parts"] - a["parts"][order])
        assert err.max() <= 0.5 * q + 1e-6, err.max() / q
        counted += len(err)
    assert counted > 10_000


def test_to_grid_rounds_to_the_nearest_grid_point():
    """Points a fraction of a step off the grid go to the nearest point, either way and on
    both sides of the origin; beyond the grid's reach they are clamped."""
    origin, q = np.array([1.0, -2.0, 0.5]), 1e-3
    k = np.array([[0, 0, 0], [5, -5, 7], [-300, 2000, -1], [10, 10, 10]])
    frac = np.array([[0.4, -0.4, 0.3], [0.6, -0.6, 0.7], [-0.45, 0.45, -0.7], [0.2, 0.8, -0.2]])
    pts = origin + q * (k + frac)
    got = to_grid(pts, origin.astype(np.float32), np.float32(1.0 / q))
    assert np.array_equal(got, np.round(k + frac).astype(np.int16))
    far = to_grid(origin + np.array([[100.0, -100.0, 0.0]]), origin.astype(np.float32),
                  np.float32(1.0 / q))
    assert far.tolist() == [[GRID_REACH, -GRID_REACH, 0]]


@pytest.mark.slow
def test_rerendered_frames_are_the_original_video(point_mass_run):
    """Same size and fps: the renderer is fed what it was fed during the run, so the frames
    are the same (both encoded by the same x264 settings)."""
    out, result = point_mass_run
    path = rerender(out, jobs=1)
    assert path.parent == out and path.name == "rerender-320x200-30fps.mp4"
    original, again = frames_of(out / "video.mp4"), frames_of(path)
    assert len(again) == len(original) == result.summary["video"]["frames"] == 37
    diff = np.abs(original.astype(int) - again)
    assert diff.mean() < 0.05 and np.percentile(diff, 99.9) <= 2, (diff.mean(), diff.max())
    assert again.std() > 5


@pytest.mark.slow
def test_rerendered_particles_match_within_their_rounding(particle_run):
    """Quadrotors with air particles: the particles are kept to 0.5 mm, so a few of their
    dots fall one pixel over; everything else is the original frame."""
    out, result = particle_run
    path = rerender(out, jobs=1)
    original = frames_of(out / "video.mp4").astype(float)
    again = frames_of(path).astype(float)
    assert len(again) == len(original) == result.summary["video"]["frames"]
    diff = np.abs(original - again)
    assert diff.mean(axis=(1, 2, 3)).max() < 4.0

    def blocks(x, k=8):
        n, h, w, c = x.shape
        x = x[:, :h // k * k, :w // k * k]
        return x.reshape(n, h // k, k, w // k, k, c).mean(axis=(2, 4))

    assert np.abs(blocks(original) - blocks(again)).max() < 32.0
    # The particles are drawn: blue dots in the top view, as in the original.
    blue = (again[..., 2] > again[..., 0] + 60)
    assert blue[-1].sum() > 100


def test_particles_are_kept_compactly_at_the_frame_ticks(particle_run):
    out, result = particle_run
    rep = Replay.load(out / REPLAY_FILE)
    n_ticks = len(result.log["t_s"])
    assert rep.n_ticks == n_ticks and rep.duration_s == pytest.approx(1.5)
    assert np.array_equal(rep.frame_tick, frame_ticks(rep.tick_t_s, 30))
    # 30 fps over 20 Hz ticks: every tick is shown, and its particles kept once.
    assert np.array_equal(rep.particle_tick, np.unique(rep.frame_tick))
    assert rep.particle_deltas.dtype == np.int16 and rep.particle_deltas.shape[0] == 3
    assert rep.particle_quantum_m == pytest.approx(1e-3)
    per_tick = np.diff(rep.particle_offsets)
    assert per_tick[-1] > 500                        # the wakes have grown
    assert result.summary["replay"]["bytes"] == (out / REPLAY_FILE).stat().st_size
    # Positions as the renderer read them: the last tick's, to the grid's half step.
    pts = rep.particles_at(rep.n_ticks - 1)
    assert pts.shape == (per_tick[-1], 3)
    assert np.all(np.isfinite(pts)) and pts[:, 2].min() >= -0.01


def test_particle_code_is_exact_on_its_grid():
    """Sorted, differenced modulo 2^16 and summed back: exact, wrap-around included."""
    rng = np.random.default_rng(3)
    ticks = [rng.integers(-32767, 32768, (k, 3)).astype(np.int16) for k in (0, 1, 7, 500)]
    deltas, offsets = encode_particles(ticks)
    assert offsets.tolist() == [0, 0, 1, 8, 508] and deltas.shape == (3, 508)
    for k, q in enumerate(ticks):
        got = decode_particles(deltas[:, offsets[k]:offsets[k + 1]], [1.0, 2.0, 0.5], 1e-3)
        want = np.asarray([1.0, 2.0, 0.5]) + 1e-3 * q.astype(float)
        order = np.lexsort(want.T[::-1])
        assert np.array_equal(got, want[order])


def test_frame_schedule_is_the_videos():
    """Frame j is due at j/fps and shows the first tick ending at or after it."""
    ends = 0.05 * np.arange(1, 25)
    ticks = frame_ticks(ends, 30)
    assert len(ticks) == 37 and ticks[0] == 0 and ticks[-1] == 23
    assert frame_ticks(ends, 10).tolist() == [0, 1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23]


def test_other_size_fps_window_and_views(point_mass_run):
    out, _ = point_mass_run
    path = rerender(out, size=(160, 128), fps=10, views="top", jobs=1)
    assert path.name == "rerender-160x128-10fps-top.mp4"
    frames = frames_of(path)
    assert frames.shape == (13, 128, 160, 3)          # t = 0, 0.1, ..., 1.2 s
    window = rerender(out, fps=10, start_s=0.5, end_s=1.0, jobs=1)
    assert window.name == "rerender-320x200-10fps-0.5-1s.mp4"
    part = frames_of(window)
    assert len(part) == 6                             # 0.5, 0.6, ..., 1.0 s
    # The window's frames are the whole re-render's, trails included (pushed first): drawn
    # frames, before the encoder.
    rep = Replay.load(out / REPLAY_FILE)
    whole, window_frames = [], []
    for plan, sink in ((plan_frames(rep, 10, None, None), whole),
                       (plan_frames(rep, 10, 0.5, 1.0), window_frames)):
        render_frames(rep, plan, (320, 200), "tiny", ("perspective", "top"), sink.append)
    assert len(whole) == 13 and len(window_frames) == 6
    assert all(np.array_equal(a, b) for a, b in zip(whole[5:11], window_frames))
    assert not np.array_equal(whole[5], whole[10])
    # A second re-render with the same settings gets a new name.
    assert rerender(out, fps=10, start_s=0.5, end_s=1.0, jobs=1).name == \
        "rerender-320x200-10fps-0.5-1s-2.mp4"


@pytest.mark.slow
def test_parallel_jobs_make_the_same_video(point_mass_run):
    out, _ = point_mass_run
    one = frames_of(rerender(out, out=out / "one.mp4", jobs=1))
    two = frames_of(rerender(out, out=out / "two.mp4", jobs=2))
    assert one.shape == two.shape
    assert np.abs(one.astype(int) - two).mean() < 0.5
    assert not list(out.glob(".*part*"))              # the segments are gone


def test_bad_requests_are_one_line(point_mass_run, tmp_path):
    out, _ = point_mass_run
    with pytest.raises(ReplayError, match="no replay.npz"):
        rerender(tmp_path)
    with pytest.raises(ReplayError, match="must be within the run"):
        rerender(out, start_s=5.0)
    with pytest.raises(ReplayError, match="exists"):
        rerender(out, out=out / "video.mp4")
    with pytest.raises(ReplayError, match="views"):
        rerender(out, views="side")


@pytest.mark.parametrize("kind", ["device", "fifo"])
def test_a_replay_log_that_is_no_regular_file_is_never_read(tmp_path, kind, capsys):
    """replay.npz linked to a device or made a pipe: one line saying so, exit 2, and it is
    not opened (np.load would read /dev/zero or block on the pipe)."""
    from bullet_swarm import render
    log = tmp_path / REPLAY_FILE
    if kind == "device":
        log.symlink_to(os.devnull if not Path("/dev/zero").exists() else "/dev/zero")
    else:
        os.mkfifo(log)
    with pytest.raises(ReplayError, match=r"replay.npz: is not a regular file \(a folder, "
                       r"device or pipe\): give a replay log"):
        rerender(tmp_path)
    if kind == "device":                   # opening a pipe with no writer would block
        with pytest.raises(ReplayError, match="is not a regular file"):
            Replay.load(log)
    assert render.main([str(tmp_path), "--quiet"]) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "is not a regular file" in lines[0], lines
    assert sorted(p.name for p in tmp_path.iterdir()) == [REPLAY_FILE]   # nothing written


def test_runs_without_video_keep_the_replay(tmp_path):
    table = {**POINT_MASS, "video": {**POINT_MASS["video"], "enabled": False}}
    out = tmp_path / "novideo"
    out.mkdir()
    result = run_and_save(scenario_mod.from_dict(table), out, progress=False, plots=False)
    assert not (out / "video.mp4").exists() and (out / REPLAY_FILE).is_file()
    assert result.summary["video"]["status"] == "none"
    assert len(frames_of(rerender(out, jobs=1))) == 37     # the frames the video would have had


@pytest.mark.slow
def test_command_line(point_mass_run, tmp_path):
    out, _ = point_mass_run
    run = subprocess.run([sys.executable, "-m", "bullet_swarm.render", str(out), "--size",
                          "160x128", "--fps", "5", "--views", "perspective", "--quiet"],
                         capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert run.returncode == 0, run.stderr
    made = Path(run.stdout.strip().splitlines()[-1])
    assert made.parent == out and made.name == "rerender-160x128-5fps-perspective.mp4"
    assert frames_of(made).shape == (7, 128, 160, 3)
    for args, needle in (([str(tmp_path / "nowhere")], "not a run folder"),
                         ([str(tmp_path)], "no replay.npz"),
                         ([str(out), "--size", "12"], "expected WIDTHxHEIGHT"),
                         ([str(out), "--fps", "inf"], "fps = inf: must be"),
                         ([str(out), "--fps", "1e9"], "from 1 to 240"),
                         ([str(out), "--fps", "0"], "fps = 0.0: must be")):
        run = subprocess.run([sys.executable, "-m", "bullet_swarm.render", *args, "--quiet"],
                             capture_output=True, text=True, cwd=tmp_path, timeout=120)
        assert run.returncode == 2, run.stderr
        lines = [ln for ln in run.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and needle in lines[0], run.stderr


def _damaged_copies(src: Path, root: Path):
    """Run folders whose replay.npz is damaged in one way each: (name, folder)."""
    good = dict(np.load(src / REPLAY_FILE, allow_pickle=False))
    raw = (src / REPLAY_FILE).read_bytes()
    scene = json.loads(str(good["scene_json"]))

    def folder(name: str) -> Path:
        d = root / name
        d.mkdir()
        return d

    def with_arrays(name: str, **change) -> None:
        arrays = {**good, **change}
        arrays = {k: v for k, v in arrays.items() if v is not None}
        np.savez_compressed(folder(name) / REPLAY_FILE, **arrays)

    def with_scene(name: str, **change) -> None:
        with_arrays(name, scene_json=np.array(json.dumps({**scene, **change})))

    (folder("not_a_zip") / REPLAY_FILE).write_bytes(b"PK\x03\x04" + b"\x00" * 200)
    (folder("truncated") / REPLAY_FILE).write_bytes(raw[:len(raw) // 2])
    (folder("empty") / REPLAY_FILE).write_bytes(b"")
    np.save(folder("one_array") / REPLAY_FILE, np.zeros(3))
    (root / "one_array" / (REPLAY_FILE + ".npy")).rename(root / "one_array" / REPLAY_FILE)
    with_arrays("bad_json", scene_json=np.array("{not json"))
    with_arrays("scene_list", scene_json=np.array("[1, 2]"))
    with_arrays("missing_key", tick_poses=None)
    with_arrays("wrong_agents", tick_positions_m=good["tick_positions_m"][:, :2])
    with_arrays("short_poses", tick_poses=good["tick_poses"][:-1])
    with_arrays("frame_past_end", frame_tick=good["frame_tick"] + 10_000)
    with_arrays("bad_offsets", particle_offsets=np.array([0, 5], np.int64),
                particle_tick=np.array([0], np.int32))
    with_arrays("text_times", tick_t_s=np.array(["a"] * len(good["tick_t_s"])))
    with_arrays("nan_times", tick_t_s=good["tick_t_s"] * np.nan)
    with_scene("fps_inf", video={**scene["video"], "fps": 1e309})
    with_scene("fps_text", video={**scene["video"], "fps": "30"})
    with_scene("no_video", video=None)
    with_scene("colors_short", colors=scene["colors"][:1])
    with_scene("shapes_bad", bodies={k: {**b, "shapes": [[1, 2]]}
                                     for k, b in scene["bodies"].items()})
    with_scene("agent_unknown", agents=[9999] * len(scene["agents"]))
    with_scene("agent_infinite", agents=[float("inf")] * len(scene["agents"]))
    return sorted(p for p in root.iterdir() if p.is_dir())


def test_damaged_replay_logs_are_one_line(point_mass_run, tmp_path):
    """A truncated or crafted replay.npz (not a zip, bad scene JSON, missing keys, wrong
    shapes, indices or settings out of range): ReplayError naming the file, no traceback
    from deeper down, and no video file left behind."""
    out, _ = point_mass_run
    folders = _damaged_copies(out, tmp_path)
    assert len(folders) == 20
    for d in folders:
        with pytest.raises(ReplayError) as err:
            rerender(d, jobs=1)
        text = str(err.value)
        assert "\n" not in text and str(d / REPLAY_FILE) in text, (d.name, text)
        assert [p.name for p in d.iterdir()] == [REPLAY_FILE], d.name


def test_arguments_of_the_wrong_type_or_range_are_one_line(point_mass_run):
    """bs.rerender's arguments are checked before anything is drawn: types, finite and
    bounded numbers (an infinite or huge fps would plan frames forever; 0 is not "the run's
    rate", None is)."""
    out, _ = point_mass_run
    bad = [dict(size="abc"), dict(size=(320,)), dict(size=(320.5, 200)), dict(size=(10, 200)),
           dict(fps="30"), dict(fps=float("inf")), dict(fps=float("nan")), dict(fps=0),
           dict(fps=-5), dict(fps=1e9), dict(start_s="1"), dict(end_s=float("inf")),
           dict(views=3), dict(views=["top", "top"]), dict(jobs=1.5), dict(jobs=0),
           dict(jobs=True), dict(jobs=10**6), dict(renderer=5), dict(renderer="gl"),
           dict(out=3)]
    before = sorted(out.iterdir())
    for kwargs in bad:
        with pytest.raises(ReplayError) as err:
            rerender(out, **kwargs)
        assert "\n" not in str(err.value), kwargs
    with pytest.raises(ReplayError, match="must be a path"):
        rerender(3)
    assert sorted(out.iterdir()) == before


def _children(root: int) -> dict[int, str]:
    """pid -> command line of every descendant of ``root`` (from /proc)."""
    procs = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                stat = Path(f"/proc/{name}/stat").read_text()
                args = Path(f"/proc/{name}/cmdline").read_bytes().replace(b"\0", b" ")
            except OSError:
                continue
            procs[int(name)] = (int(stat[stat.rindex(")") + 2:].split()[1]), args.decode())
    out, frontier = {}, [root]
    while frontier:
        parent = frontier.pop()
        for pid, (ppid, args) in procs.items():
            if ppid == parent and pid not in out:
                out[pid] = args
                frontier.append(pid)
    return out


def _running(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2] != "Z"


@pytest.mark.slow
def test_sigterm_to_the_process_group_during_a_parallel_rerender(point_mass_run, tmp_path):
    """What ``timeout`` and SLURM do: SIGTERM to every process of the group. The re-render
    stops (143, one line), leaves no MP4 (not even an empty one) and no segment, and no job
    or ffmpeg outlives it (the ffmpegs run in sessions of their own: the signal does not
    reach them). The frames are large (1280×800, 240 fps: two jobs of ~3 s each) so that
    both jobs are still drawing when the test looks for them; at 640×400 a job could finish
    before the other's encoder was seen."""
    out, _ = point_mass_run
    before = sorted(out.iterdir())
    with open(tmp_path / "err", "w") as err:
        cli = subprocess.Popen([sys.executable, "-m", "bullet_swarm.render", str(out),
                                "--fps", "240", "--size", "1280x800", "--jobs", "2",
                                "--quiet"], cwd=tmp_path, stdout=subprocess.DEVNULL,
                               stderr=err, start_new_session=True)
    try:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline:          # both jobs drawing, into their ffmpegs
            encoders = [p for p, a in _children(cli.pid).items() if "ffmpeg" in a and ".part" in a]
            if len(encoders) == 2:
                break
            assert cli.poll() is None, (tmp_path / "err").read_text()
            time.sleep(0.05)
        assert len(encoders) == 2, "the jobs' ffmpegs did not start"
        started = _children(cli.pid)
        os.killpg(cli.pid, signal.SIGTERM)
        cli.wait(timeout=60.0)
    finally:
        if cli.poll() is None:
            cli.kill()
    stderr = (tmp_path / "err").read_text()
    lines = [ln for ln in stderr.splitlines() if ln.strip() and "pybullet build" not in ln]
    assert cli.returncode == 143, stderr
    assert len(lines) == 1 and "stopped by SIGTERM" in lines[0], stderr
    assert sorted(out.iterdir()) == before          # no MP4, no segment, no listing
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline and any(_running(p) for p in started):
        time.sleep(0.05)
    assert not [p for p in started if _running(p)], "a job or ffmpeg outlived the re-render"
