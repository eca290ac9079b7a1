"""Benchmark: real-time factor of the rigid-body quadrotor model hovering at 240 Hz.

Physics and inner loop only (no MPC, no particles): n drones hold a zero acceleration
command, stepped in 50 ms control periods as the swarm loop calls them. Prints a table of
simulated seconds per wall-clock second. For scale, gym-pybullet-drones' README reports about
16x real time for 1 drone and about 2x for 10 drones at 240 Hz (different machine).

    /tmp/venv/bin/python bench/hover_speed.py [--sim-s 5] [--drones 1 8 32]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from bullet_swarm.quadrotor import QuadrotorFleet
from bullet_swarm.world import World, agent_colors


def real_time_factor(n_drones: int, sim_s: float = 5.0, physics_hz: float = 240.0,
                     control_period_s: float = 0.05) -> float:
    """Simulated seconds per wall-clock second for ``n_drones`` hovering for ``sim_s``."""
    side = int(np.ceil(np.sqrt(n_drones)))
    idx = np.arange(n_drones)
    positions = np.column_stack([0.5 * (idx % side), 0.5 * (idx // side), np.ones(n_drones)])
    with World(physics_hz=physics_hz) as world:
        fleet = QuadrotorFleet(world, positions, agent_colors(n_drones))
        command = np.zeros((n_drones, 3))
        fleet.step(command, control_period_s)               # warm-up
        periods = int(round(sim_s / control_period_s))
        start = time.perf_counter()
        for _ in range(periods):
            fleet.step(command, control_period_s)
        wall_s = time.perf_counter() - start
    return periods * control_period_s / wall_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sim-s", type=float, default=5.0)
    parser.add_argument("--drones", type=int, nargs="+", default=[1, 8, 32])
    args = parser.parse_args()
    print("| drones | real-time factor | wall time per physics step |")
    print("|---:|---:|---:|")
    for n in args.drones:
        rtf = real_time_factor(n, args.sim_s)
        print(f"| {n} | {rtf:.1f}x | {1e6 / (240.0 * rtf):.0f} µs |", flush=True)


if __name__ == "__main__":
    main()
