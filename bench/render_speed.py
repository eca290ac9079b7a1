"""Rendering speed: frames per second of FrameRenderer per renderer, frame size and particles.

Run: ``python bench/render_speed.py`` (headless). Prints a table; also the time of one bare
``getCameraImage`` at the full frame size (the back-end alone, no mirror, overlays or second
view) and the MP4 writer's throughput. Speed is measured here, never asserted in tests.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bullet_swarm.render import FrameRenderer, RenderBackendError, VideoWriter
from bullet_swarm.world import World, agent_colors


def _scene(n_agents: int):
    s = np.linspace(0.0, 2 * np.pi, 241)
    curve = np.column_stack([np.cos(s), 0.2 * np.sin(2 * s), 1.5 - np.sin(s)])
    s0 = np.linspace(0.0, 2 * np.pi, n_agents, endpoint=False)
    return curve, s0


def _positions(s: np.ndarray) -> np.ndarray:
    return np.column_stack([np.cos(s), 0.2 * np.sin(2 * s), 1.5 - np.sin(s)])


def time_renderer(renderer: str, size, n_particles: int, frames: int, n_agents: int):
    """Median ms per frame of FrameRenderer.render and of one bare full-size image."""
    curve, s0 = _scene(n_agents)
    rng = np.random.default_rng(0)
    with World() as world:
        colors = agent_colors(n_agents)
        ids = world.add_marker_bodies(_positions(s0), 0.066, colors)
        with FrameRenderer(world.client, ids, colors, curve, size=size, renderer=renderer,
                           footprint_sum_m=0.132) as fr:
            if fr.backend.name != renderer:
                raise RenderBackendError(f"{renderer} unavailable")
            times = []
            for k in range(frames + 2):
                pos = _positions(s0 + 0.02 * k)
                world.set_positions(ids, pos)
                parts = None
                if n_particles:
                    parts = (pos[rng.integers(0, n_agents, n_particles)]
                             + rng.normal(0.0, 0.04, (n_particles, 3)) * [1, 1, 0]
                             - [0, 0, 1] * rng.uniform(0.05, 0.8, (n_particles, 1)))
                t0 = time.perf_counter()
                fr.render(k / 30, pos, 0.3, parts)
                times.append(time.perf_counter() - t0)
            cam = fr.perspective_camera
            bare = []
            for _ in range(5):
                t0 = time.perf_counter()
                fr.backend.capture(size[0], size[1], cam.view_gl, cam.projection_gl)
                bare.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times[2:])), 1e3 * float(np.median(bare[1:]))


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


def main(renderers=("egl", "tiny"), sizes=((640, 480), (1280, 720)), particles=(0, 5000),
         frames: int = 20, n_agents: int = 8) -> list[dict]:
    rows = []
    print(f"FrameRenderer, {n_agents} agents, median of {frames} frames "
          f"(two views of half the width each, overlays, caption)")
    print(f"{'renderer':8} {'size':>9} {'particles':>9} {'ms/frame':>9} {'fps':>6} "
          f"{'bare image ms':>14}")
    for renderer in renderers:
        for size in sizes:
            for n_p in particles:
                try:
                    ms, bare_ms = time_renderer(renderer, size, n_p, frames, n_agents)
                except RenderBackendError as err:
                    print(f"{renderer:8} skipped: {err}")
                    break
                rows.append({"renderer": renderer, "size": size, "particles": n_p,
                             "ms_per_frame": ms, "bare_image_ms": bare_ms})
                print(f"{renderer:8} {size[0]:>4}x{size[1]:<4} {n_p:>9} {ms:>9.1f} "
                      f"{1e3 / ms:>6.1f} {bare_ms:>14.1f}", flush=True)
    print("\nVideoWriter (libx264 veryfast, crf 20), write + close:")
    for size in sizes:
        print(f"  {size[0]}x{size[1]}: {time_video(size, 60):.0f} frames/s")
    return rows


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--agents", type=int, default=8)
    args = ap.parse_args()
    main(frames=args.frames, n_agents=args.agents)
    sys.exit(0)
