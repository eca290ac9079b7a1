"""Benchmark: the cost of one tick's avoidance rows, ``wake`` against its peers.

    python bench/wake_rows.py [--scenarios paper_motion_8 swarm_1024] [--repeat 7]

For each scenario, the rows of all agents at its start positions (velocities drawn once,
seeded, 0.1 m/s per axis at most), every method called once to warm up (compilation, the
wake's geometry), then ``--repeat`` rounds calling the methods in turn (A, B, C, A, B, C, ...);
CPU time per call (process_time), medians. ``wake (numpy)`` is the wake's numpy reference
(``WakeAvoidance(compiled=False)``: the same rows to rounding, uncompiled). Prints a markdown
table.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

import bullet_swarm as bs
from bullet_swarm import registry
from bullet_swarm.method.wake import WakeAvoidance

METHODS = ("wake", "wake (numpy)", "orca2d", "orca3d")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=["paper_motion_8", "swarm_1024"])
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)
    print(f"{platform.node()}, {platform.processor() or platform.machine()}, "
          f"{args.repeat} interleaved rounds, CPU time per call, median\n")
    print("| scenario | agents | " + " | ".join(METHODS) + " |")
    print("|---|---:|" + "---:|" * len(METHODS))
    for name in args.scenarios:
        sc = bs.load(name)
        p = sc.start_positions()
        n = len(p)
        v = np.random.default_rng([0, 1]).uniform(-0.1, 0.1, (n, 3))
        methods = {m: WakeAvoidance(compiled=False) if m == "wake (numpy)"
                   else registry.AVOIDANCE.get(m) for m in METHODS}
        for method in methods.values():
            method.rows(p, v, sc.avoidance, sc.agents.radius_m, sc.mpc.N, sc.mpc.T_s)
        times = {m: [] for m in METHODS}
        for _ in range(args.repeat):
            for m, method in methods.items():
                t0 = time.process_time()
                method.rows(p, v, sc.avoidance, sc.agents.radius_m, sc.mpc.N, sc.mpc.T_s)
                times[m].append(time.process_time() - t0)
        print(f"| {name} | {n} | "
              + " | ".join(f"{1e3 * np.median(times[m]):.2f} ms" for m in METHODS) + " |")


if __name__ == "__main__":
    main()
