"""Benchmark: the compiled particle kernels on one thread, on two, and on as many as the free
cores allow (the default), in one run, interleaved tick by tick.

    python bench/kernel_threads.py [--scenario swarm_1024] [--seconds 3] [--busy]
                                   [--set model=quadrotor downwash.enabled=true ...]

One run of the scenario (built and stepped as a run steps it; default: 1024 quadrotors with
particles), the first second left out as setup (the particles build up); then the control
ticks go in rounds, each round one tick per arm in turn (``1``, ``2``, ``auto``), the kernels'
``threads`` set before each (native.Kernels: the same numbers on any number, so the run flies
one trajectory whatever the arm). Per arm: the median wall and CPU ms of a tick (CPU: this
process, all threads), the ticks, and how the kernels' calls were run (threads: calls).
``--busy`` starts one CPU-bound process (nice 0) for the measurement, as another user's run
would be, and stops it after. The header gives the load average at the start and end.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ab_speed import set_pair
from clocks import header, load_average

import bullet_swarm as bs
from bullet_swarm.physics.downwash.system import ParticleSystem
from bullet_swarm.sim.build import build
from bullet_swarm.sim.stepper import Simulation

ARMS = {"1": 1, "2": 2, "auto": 0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="swarm_1024")
    ap.add_argument("--seconds", type=float, default=3.0, help="simulated, after the setup")
    ap.add_argument("--busy", action="store_true", help="one CPU-bound process meanwhile")
    ap.add_argument("--set", nargs="*", default=["model=quadrotor", "downwash.enabled=true"],
                    metavar="KEY=VALUE")
    args = ap.parse_args()
    overrides = dict(set_pair(item) for item in args.set)
    sc = bs.load(args.scenario).with_overrides(
        {**overrides, "duration_s": 1.0 + args.seconds + 1.0})
    parts = build(sc)
    busy = None
    try:
        systems = [f for f in parts.fleet.force_sources if isinstance(f, ParticleSystem)]
        kernels = systems[0].kernels if systems else None
        if kernels is None:
            sys.exit("no compiled particle kernels in this run (particles off, or no compiler)")
        run = Simulation(parts, None)
        setup_ticks = max(1, round(1.0 / sc.mpc.T_s))
        for _ in range(setup_ticks):
            run.tick()
        if args.busy:
            busy = subprocess.Popen([sys.executable, "-c", "while 1: pass"])
            time.sleep(1.0)
        load0 = load_average()
        times: dict[str, list[tuple[float, float]]] = {arm: [] for arm in ARMS}
        used: dict[str, dict[int, int]] = {arm: {} for arm in ARMS}
        rounds = max(1, round(args.seconds / sc.mpc.T_s / len(ARMS)))
        for _ in range(rounds):
            for arm, threads in ARMS.items():
                if run.done:
                    break
                kernels.threads = threads
                kernels.threads_used = {}
                wall0, cpu0 = time.perf_counter(), time.process_time()
                run.tick()
                times[arm].append((time.perf_counter() - wall0, time.process_time() - cpu0))
                for k, v in kernels.threads_used.items():
                    used[arm][k] = used[arm].get(k, 0) + v
        load1 = load_average()
        run.close()
    finally:
        if busy is not None:
            busy.terminate()
            busy.wait()
        parts.close()
    print(header())
    print(f"# {args.scenario}, {overrides}, {args.seconds:g} s after 1 s of setup, "
          f"{'one CPU-bound process running' if args.busy else 'no process added'}; "
          f"load average {load0:.1f} -> {load1:.1f}")
    print("| kernel threads | wall ms/tick | CPU ms/tick | ticks | calls (threads: calls) |")
    print("|---|---:|---:|---:|---|")
    for arm, rows in times.items():
        if not rows:
            continue
        wall = statistics.median(r[0] for r in rows) * 1e3
        cpu = statistics.median(r[1] for r in rows) * 1e3
        calls = ", ".join(f"{k}: {v}" for k, v in sorted(used[arm].items()))
        print(f"| {arm} | {wall:.1f} | {cpu:.1f} | {len(rows)} | {calls} |")


if __name__ == "__main__":
    main()
