"""Rendering speed: FrameRenderer per renderer, frame size and particles; full runs with video.

Run: ``python bench/render_speed.py`` (headless; about 3 minutes on 2 cores). Prints tables:

1. ``FrameRenderer.render``, 8 agents moving every frame (so no frame repeats an earlier
   state and the back-end's cache never answers): median ms per frame over ``--frames``
   frames, and fps = 1000 / ms. Sizes are of the whole frame: two views side by side, each
   half the width, above a caption strip. ``images`` is the back-end images drawn per frame
   (rectangles round the bodies, see ``FrameRenderer._capture``); ``view image`` is one
   back-end image of one whole view, what a frame would pay PyBullet per view without them.
2. Full runs: ``paper_motion_8`` for 10 simulated seconds, video at 30 fps, whole frame
   640x480 and 1280x480 (the scenarios' default), each renderer, frames drawn in a worker
   process (``worker``, the default) or in the simulation's process (``here``), and without
   video; median of ``--runs`` runs: wall time, real-time factor (simulated / wall time), and
   the wall time per video frame above the run without video.
3. ``FrameRenderer.render`` at scale: the 1024 agents of ``swarm_1024`` (``--swarm-scenario``)
   at 1280x480, synthetic poses along its coil (each agent at its start parameter, moving
   in its direction at ``SWARM_SPEED_MPS``, so that every frame moves every body and the
   trails are as long as the fastest flight makes them), with and without air particles
   scattered below the agents: median ms per frame, fps, and the CPU time per frame (all
   threads of this process: less moved by other work on a shared machine). ``--swarm``
   prints only this table.
4. The MP4 writer's throughput.
5. Re-rendering a saved run from its log (``python -m bullet_swarm.render``,
   bullet_swarm.output.replay.rerender): ``paper_motion_8`` run for its whole 120 s without
   video, then its video drawn at 1280x480 and 30 fps with TinyRenderer, in 1 and 2 jobs
   (processes drawing parts of it at once): wall time, real-time factor (simulated seconds
   per wall second) and the CPU time per frame (drawing and encoding, all processes), which
   does not depend on how busy the machine is. ``--rerender`` prints only this table.

The machine is shared: each number is a median, and the runs of table 2 are interleaved so
that a busy spell spreads over all of them. Speed is measured here, never asserted in tests.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bullet_swarm import scenario as scenario_mod
from bullet_swarm.output.folder import VideoRecorder, run_and_save
from bullet_swarm.output.render import FrameRenderer, RenderBackendError, VideoWriter
from bullet_swarm.physics.world import World, agent_colors

RUN_SCENARIO = "paper_motion_8"
RUN_DURATION_S = 10.0
RUN_FPS = 30


def _scene(n_agents: int):
    s = np.linspace(0.0, 2 * np.pi, 241)
    curve = np.column_stack([np.cos(s), 0.2 * np.sin(2 * s), 1.5 - np.sin(s)])
    s0 = np.linspace(0.0, 2 * np.pi, n_agents, endpoint=False)
    return curve, s0


def _positions(s: np.ndarray) -> np.ndarray:
    return np.column_stack([np.cos(s), 0.2 * np.sin(2 * s), 1.5 - np.sin(s)])


def time_renderer(renderer: str, size, n_particles: int, frames: int, n_agents: int) -> dict:
    """Median ms per frame of FrameRenderer.render, back-end images per frame, and the median
    ms of one whole-view image."""
    curve, s0 = _scene(n_agents)
    rng = np.random.default_rng(0)
    with World() as world:
        colors = agent_colors(n_agents)
        ids = world.add_marker_bodies(_positions(s0), 0.066, colors)
        with FrameRenderer(world.client, ids, colors, curve, size=size, renderer=renderer,
                           footprint_sum_m=0.132) as fr:
            if fr.backend.name != renderer:
                raise RenderBackendError(f"{renderer} unavailable")
            times, images = [], []
            for k in range(frames + 3):
                pos = _positions(s0 + 0.02 * k)
                world.set_positions(ids, pos)
                parts = None
                if n_particles:
                    parts = (pos[rng.integers(0, n_agents, n_particles)]
                             + rng.normal(0.0, 0.04, (n_particles, 3)) * [1, 1, 0]
                             - [0, 0, 1] * rng.uniform(0.05, 0.8, (n_particles, 1)))
                drawn = fr.backend.images_drawn
                t0 = time.perf_counter()
                fr.render(k / 30, pos, 0.3, parts)
                times.append(time.perf_counter() - t0)
                images.append(fr.backend.images_drawn - drawn)
            cam = fr.perspective_camera
            whole = []
            for _ in range(6):
                t0 = time.perf_counter()
                fr.backend.capture(cam.width_px, cam.height_px, cam.view_gl, cam.projection_gl,
                                   cache=False)
                whole.append(time.perf_counter() - t0)
    return {"ms_per_frame": 1e3 * float(np.median(times[3:])),
            "images_per_frame": float(np.mean(images[3:])),
            "view_image_ms": 1e3 * float(np.median(whole[1:]))}


def time_run(renderer: str | None, size, background: bool = True) -> dict:
    """One full run of RUN_SCENARIO with video (renderer None: without video), drawn in a
    worker process or in this one."""
    sc = scenario_mod.load(RUN_SCENARIO)
    sc = scenario_mod.with_overrides(sc, **{
        "duration_s": RUN_DURATION_S, "video.enabled": renderer is not None,
        "video.renderer": renderer, "video.size": list(size), "video.fps": RUN_FPS})
    default = VideoRecorder.BACKGROUND
    VideoRecorder.BACKGROUND = background
    try:
        with tempfile.TemporaryDirectory() as tmp:
            result = run_and_save(sc, Path(tmp), progress=False, plots=False)
    finally:
        VideoRecorder.BACKGROUND = default
    return {"wall_s": result.summary["wall_time_s"],
            "rtf": result.summary["real_time_factor"],
            "frames": result.summary.get("video_frames", 0)}


def time_video(size, frames: int) -> float:
    """Frames per second through VideoWriter (write + close), synthetic moving frames."""
    w, h = size
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        with VideoWriter(Path(tmp) / "bench.mp4", fps=30) as video:
            for k in range(frames):
                frame = np.full((h, w, 3), 200, np.uint8)
                frame[:, (7 * k) % w] = 0
                frame[(5 * k) % h, :] = 0
                video.write(frame)
        return frames / (time.perf_counter() - t0)


SWARM_SCENARIO = "swarm_1024"
SWARM_SIZE = (1280, 480)
SWARM_SPEED_MPS = 0.5
"""Speed of the synthetic poses of table 3: the agents' velocity bound (``mpc.v_max_mps``'s
default), the fastest they fly, so the longest trails."""


def time_swarm(renderer: str, scenario: str, size, frames: int, n_particles: int) -> dict:
    """Median ms per frame of FrameRenderer.render for a scenario's agents on its curve."""
    from bullet_swarm.method.curves import sample_curve

    sc = scenario_mod.load(scenario)
    n = sc.agents.count
    s0 = (np.array(sc.agents.s0, float) if sc.agents.s0 else
          2 * np.pi * np.arange(n) / n)
    direction = (np.array(sc.agents.direction, float) if sc.agents.direction
                 else np.ones(n))
    curve = sample_curve(sc.curve, 0.0)
    length_m = float(np.linalg.norm(np.diff(curve, axis=0), axis=1).sum())
    ds = SWARM_SPEED_MPS / RUN_FPS * 2 * np.pi / length_m       # rad of s per frame
    rng = np.random.default_rng(0)
    with World() as world:
        colors = agent_colors(n)
        ids = world.add_marker_bodies(sc.curve.position(s0, 0.0), sc.agents.radius_m, colors)
        t0 = time.perf_counter()
        with FrameRenderer(world.client, ids, colors, curve, size=size, renderer=renderer,
                           footprint_sum_m=2 * sc.footprint_radius_m) as fr:
            open_s = time.perf_counter() - t0
            if fr.backend.name != renderer:
                raise RenderBackendError(f"{renderer} unavailable")
            times, cpu = [], []
            for k in range(frames + 3):
                pos = sc.curve.position(s0 + direction * ds * k, 0.0)
                world.set_positions(ids, pos)
                parts = None
                if n_particles:
                    parts = (pos[rng.integers(0, n, n_particles)]
                             + rng.normal(0.0, 0.04, (n_particles, 3)) * [1, 1, 0]
                             - [0, 0, 1] * rng.uniform(0.05, 0.8, (n_particles, 1)))
                c0, t0 = time.process_time(), time.perf_counter()
                fr.render(k / RUN_FPS, pos, 0.3, parts)
                times.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
            sprites = fr.sprites
    return {"agents": n, "ms_per_frame": 1e3 * float(np.median(times[3:])),
            "cpu_ms_per_frame": 1e3 * float(np.median(cpu[3:])), "open_s": open_s,
            "agents_as": "sprites" if sprites else "bodies"}


def _particle_rows(renderer: str, particles, measure, line, **key) -> list[dict]:
    """The rows of one renderer over the particle counts ``particles`` (tables 1 and 3):
    ``measure(n_p)`` gives a row's figures, ``line(n_p, figures)`` its printed line; each row
    is ``{"renderer", **key, "particles", **figures}``. A back-end that is unavailable
    (RenderBackendError) is printed as skipped and ends the rows."""
    rows = []
    for n_p in particles:
        try:
            r = measure(n_p)
        except RenderBackendError as err:
            print(f"{renderer:8} skipped: {err}")
            break
        rows.append({"renderer": renderer, **key, "particles": n_p, **r})
        print(line(n_p, r), flush=True)
    return rows


def swarm_table(renderers, frames: int, scenario: str = SWARM_SCENARIO, size=SWARM_SIZE,
                particles=(0, 100_000)) -> list[dict]:
    print(f"\nFrameRenderer.render at scale: {scenario}'s agents on its curve, synthetic poses "
          f"at {SWARM_SPEED_MPS:g} m/s, {size[0]}x{size[1]}, median of {frames} frames")
    print(f"{'renderer':8} {'agents':>6} {'drawn as':>8} {'particles':>9} {'ms/frame':>9} "
          f"{'fps':>6} {'CPU ms/frame':>13} {'open s':>7}")
    rows = []
    for renderer in renderers:
        rows += _particle_rows(
            renderer, particles, lambda n_p: time_swarm(renderer, scenario, size, frames, n_p),
            lambda n_p, r: (f"{renderer:8} {r['agents']:>6} {r['agents_as']:>8} {n_p:>9} "
                            f"{r['ms_per_frame']:>9.1f} {1e3 / r['ms_per_frame']:>6.1f} "
                            f"{r['cpu_ms_per_frame']:>13.1f} {r['open_s']:>7.2f}"))
    return rows


RERENDER_SCENARIO = "paper_motion_8"


def time_rerender(run_dir: Path, renderer: str, size, fps: int, jobs: int) -> dict:
    """One re-render of a saved run: wall s, real-time factor, CPU ms per frame."""
    import resource

    from bullet_swarm.output.replay import Replay, plan_frames, rerender

    rep = Replay.load(run_dir / "replay.npz")
    frames = plan_frames(rep, fps, None, None).count

    def cpu() -> float:
        usages = [resource.getrusage(who) for who in
                  (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
        return sum(u.ru_utime + u.ru_stime for u in usages)

    c0, t0 = cpu(), time.perf_counter()
    path = rerender(run_dir, size=size, fps=fps, renderer=renderer, jobs=jobs)
    wall, used = time.perf_counter() - t0, cpu() - c0
    path.unlink()
    return {"wall_s": wall, "rtf": rep.duration_s / wall, "frames": frames,
            "cpu_ms_per_frame": 1e3 * used / frames}


def rerender_table(runs: int = 1, size=(1280, 480), fps: int = 30) -> list[dict]:
    sc = scenario_mod.load(RERENDER_SCENARIO)
    sc = scenario_mod.with_overrides(sc, **{"video.enabled": False})
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        run_and_save(sc, Path(tmp), progress=False, plots=False)
        sim_s = time.perf_counter() - t0
        print(f"\nRe-rendering {RERENDER_SCENARIO} ({sc.duration_s:g} simulated s, simulated "
              f"without video in {sim_s:.0f} s) at {size[0]}x{size[1]}, {fps} fps, "
              f"TinyRenderer; median of {runs}")
        print(f"{'jobs':>4} {'frames':>7} {'wall s':>7} {'real-time factor':>17} "
              f"{'CPU ms/frame':>13}")
        for jobs in (1, 2):
            got = [time_rerender(Path(tmp), "tiny", size, fps, jobs) for _ in range(runs)]
            r = {k: float(np.median([g[k] for g in got])) for k in got[0]}
            print(f"{jobs:>4} {int(r['frames']):>7} {r['wall_s']:>7.1f} {r['rtf']:>17.2f} "
                  f"{r['cpu_ms_per_frame']:>13.1f}", flush=True)
            rows.append({"jobs": jobs, **r})
    return rows


def frame_table(renderers, sizes, particles, frames: int, n_agents: int) -> list[dict]:
    rows = []
    print(f"FrameRenderer.render, {n_agents} agents, median of {frames} frames; size = whole "
          f"frame (two views of half the width each), overlays and caption included")
    print(f"{'renderer':8} {'size':>9} {'particles':>9} {'ms/frame':>9} {'fps':>6} "
          f"{'images':>7} {'view image ms':>14}")
    for renderer in renderers:
        for size in sizes:
            rows += _particle_rows(
                renderer, particles,
                lambda n_p: time_renderer(renderer, size, n_p, frames, n_agents),
                lambda n_p, r: (f"{renderer:8} {size[0]:>4}x{size[1]:<4} {n_p:>9} "
                                f"{r['ms_per_frame']:>9.1f} {1e3 / r['ms_per_frame']:>6.1f} "
                                f"{r['images_per_frame']:>7.1f} {r['view_image_ms']:>14.1f}"),
                size=size)
    return rows


def run_table(renderers, sizes, runs: int) -> list[dict]:
    configs = [(None, sizes[0], False)] + [(r, s, bg) for r in renderers for s in sizes
                                           for bg in (True, False)]
    results: dict = {c: [] for c in configs}
    for _ in range(runs):                                   # interleaved: see the docstring
        for c in configs:
            try:
                results[c].append(time_run(*c))
            except RenderBackendError as err:
                print(f"{c[0]} skipped: {err}")
    print(f"\nFull runs: {RUN_SCENARIO}, {RUN_DURATION_S:g} simulated s, video {RUN_FPS} fps "
          f"(size = whole frame), median of {runs} runs")
    print(f"{'video':20} {'wall s':>7} {'real-time factor':>17} {'frames':>7} "
          f"{'ms/frame over no video':>23}")
    base = float(np.median([r["wall_s"] for r in results[configs[0]]]))
    rows = []
    for c in configs:
        if not results[c]:
            continue
        wall = float(np.median([r["wall_s"] for r in results[c]]))
        rtf = float(np.median([r["rtf"] for r in results[c]]))
        frames = results[c][0]["frames"]
        label = ("none" if c[0] is None else
                 f"{c[0]} {c[1][0]}x{c[1][1]} {'worker' if c[2] else 'here'}")
        extra = f"{1e3 * (wall - base) / frames:>23.1f}" if frames else f"{'-':>23}"
        print(f"{label:20} {wall:>7.2f} {rtf:>17.2f} {frames:>7} {extra}", flush=True)
        rows.append({"renderer": c[0], "size": c[1], "worker": c[2], "wall_s": wall,
                     "rtf": rtf, "frames": frames})
    return rows


def main(renderers=("egl", "tiny"), sizes=((640, 480), (1280, 720)), particles=(0, 5000),
         frames: int = 30, n_agents: int = 8, runs: int = 3,
         run_sizes=((640, 480), (1280, 480))) -> dict:
    out = {"frames": frame_table(renderers, sizes, particles, frames, n_agents)}
    if runs:
        out["runs"] = run_table(renderers, run_sizes, runs)
    out["swarm"] = swarm_table(renderers, frames)
    print("\nVideoWriter (libx264 veryfast, crf 20), write + close:")
    for size in sizes:
        print(f"  {size[0]}x{size[1]}: {time_video(size, 60):.0f} frames/s")
    out["rerender"] = rerender_table()
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30, help="frames per row of table 1")
    ap.add_argument("--agents", type=int, default=8)
    ap.add_argument("--runs", type=int, default=3, help="runs per row of table 2 (0: none)")
    ap.add_argument("--rerender", action="store_true", help="only table 5 (re-rendering)")
    ap.add_argument("--swarm", action="store_true", help="only table 3 (at scale)")
    ap.add_argument("--swarm-scenario", default=SWARM_SCENARIO)
    ap.add_argument("--renderers", default="egl,tiny", help="comma-separated")
    args = ap.parse_args()
    renderers = tuple(args.renderers.split(","))
    if args.rerender:
        rerender_table(runs=max(1, args.runs))
    elif args.swarm:
        swarm_table(renderers, args.frames, args.swarm_scenario)
    else:
        main(renderers, frames=args.frames, n_agents=args.agents, runs=args.runs)
    sys.exit(0)
