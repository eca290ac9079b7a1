"""Benchmark: real-time factor (simulated s per wall s) of whole runs, and of hovering fleets.

    python bench/run_speed.py [--seconds 20] [--scenario paper_motion_8]

Rows: the scenario with the point-mass model, the quadrotor model without and with air
particles (MPC, field, ORCA, physics, downwash; no video), then 1, 8 and 32 drones hovering
(physics + inner loop only, from hover_speed.py).
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hover_speed import real_time_factor  # noqa: E402

from bullet_swarm import scenario, sim  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="paper_motion_8")
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per run")
    args = ap.parse_args()
    base = scenario.load(args.scenario)
    print(f"# {platform.machine()}, {time.strftime('%Y-%m-%d')}, {args.seconds:g} s simulated each")
    print("| run | model | real-time factor | wall s | ms per control tick |")
    print("|---|---|---:|---:|---:|")
    for model, particles in (("point-mass", False), ("quadrotor", False), ("quadrotor", True)):
        sc = scenario.with_overrides(base, model=model, duration_s=args.seconds,
                                     **{"video.enabled": False, "downwash.enabled": particles})
        r = sim.simulate(sc, progress=False)
        ticks = r.summary["ticks"]
        label = model + (" + particles" if particles else "")
        print(f"| {sc.name} ({sc.agents.count} agents, {sc.avoidance.method}) | {label} | "
              f"{r.summary['real_time_factor']:.2f}x | {r.wall_time_s:.1f} | "
              f"{1e3 * r.wall_time_s / ticks:.2f} |")
    for n in (1, 8, 32):
        rtf = real_time_factor(n, sim_s=min(args.seconds, 5.0))
        print(f"| {n} drones hovering (physics + inner loop, 240 Hz) | quadrotor | {rtf:.2f}x | - | - |")


if __name__ == "__main__":
    main()
