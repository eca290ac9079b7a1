"""Benchmark: two source trees' loops, their ticks interleaved in small batches.

    python bench/ab_ticks.py --a /path/to/old/tree --b . [--scenario paper_motion_8]
                             [--rounds 30] [--ticks 40] [--set model=quadrotor ...]

Where ``bench/ab_speed.py`` alternates whole runs, one fresh interpreter each, this keeps one
standing process per tree, each with its run built (bullet_swarm.sim.build, its first tick
left out as setup) from that tree's own scenario file, and asks them in turn for ``--ticks``
ticks at a time, A then B and B then A in alternate rounds: a load that comes and goes within
seconds falls on both. A run that ends is built again (the same scenario and seed: the same
ticks again). Each batch is timed inside its process (its CPU time, all threads, and its wall
time); the table gives both trees' totals per tick, A over B of the totals and the median of
the rounds' ratios, and the 1-minute load average over the rounds. Both trees need
bullet_swarm.sim.build (``ab_speed.py --via simulate`` times older ones).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ab_speed import set_pair
from clocks import header, load_average

#: The standing process of one tree: builds the run, then answers each line "k" with the CPU
#: and wall seconds of its next k ticks.
WORKER = """
import json, sys, time
sys.path.insert(0, sys.argv[1])
import bullet_swarm as bs
from bullet_swarm.sim.build import build
from bullet_swarm.sim.stepper import Simulation
own = sys.argv[1] + "/scenarios/" + sys.argv[2] + ".toml"
overrides = {"video.enabled": False, **json.loads(sys.argv[3])}

def start():
    parts = build(bs.load(own, overrides))
    run = Simulation(parts, None)
    run.tick()
    return parts, run

parts, run = start()
print("ready", flush=True)
for line in sys.stdin:
    k = int(line)
    if run.tick_index + k > parts.n_ticks:
        run.close()
        parts.close()
        parts, run = start()
    cpu0, wall0 = time.process_time(), time.perf_counter()
    for _ in range(k):
        run.tick()
    print(json.dumps([time.process_time() - cpu0, time.perf_counter() - wall0]), flush=True)
run.close()
parts.close()
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--a", type=Path, required=True, help="tree A (the baseline)")
    ap.add_argument("--b", type=Path, required=True, help="tree B (the change)")
    ap.add_argument("--scenario", default="paper_motion_8")
    ap.add_argument("--rounds", type=int, default=30)
    ap.add_argument("--ticks", type=int, default=40, help="ticks per batch")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="overrides of both runs, e.g. model=quadrotor downwash.enabled=true")
    args = ap.parse_args()
    overrides = dict(set_pair(item) for item in args.set)
    trees = [args.a.resolve(), args.b.resolve()]
    for tree in trees:
        if not (tree / "bullet_swarm" / "sim" / "build.py").is_file():
            ap.error(f"{tree} has no bullet_swarm/sim/build.py (use bench/ab_speed.py)")
    print(f"{header()}; A = {trees[0]}, B = {trees[1]}; {args.scenario}, {args.rounds} rounds "
          f"of {args.ticks} ticks each" + (f"; {overrides}" if overrides else ""))
    workers = [subprocess.Popen([sys.executable, "-c", WORKER, str(tree), args.scenario,
                                 json.dumps(overrides)], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, text=True) for tree in trees]
    try:
        for w in workers:
            if w.stdout.readline().strip() != "ready":
                raise SystemExit("a tree's run failed to build (its error is above)")
        batches: list[list[tuple[float, float]]] = [[], []]
        loads = []
        for r in range(args.rounds):
            loads.append(load_average())
            for i in ((0, 1) if r % 2 == 0 else (1, 0)):
                workers[i].stdin.write(f"{args.ticks}\n")
                workers[i].stdin.flush()
                batches[i].append(tuple(json.loads(workers[i].stdout.readline())))
        loads.append(load_average())
    finally:
        for w in workers:
            w.stdin.close()
            w.wait()
    ticks = args.rounds * args.ticks
    total = [[sum(b[m] for b in batches[i]) for m in (0, 1)] for i in (0, 1)]
    median = [statistics.median(a[m] / b[m] for a, b in zip(*batches)) for m in (0, 1)]
    print("| | CPU ms/tick A | CPU ms/tick B | A/B (median of rounds) | wall ms/tick A | "
          "wall ms/tick B | A/B (median of rounds) | load |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    print(f"| {args.scenario} | {1e3 * total[0][0] / ticks:.3f} | {1e3 * total[1][0] / ticks:.3f}"
          f" | {total[0][0] / total[1][0]:.3f} ({median[0]:.3f}) | "
          f"{1e3 * total[0][1] / ticks:.3f} | {1e3 * total[1][1] / ticks:.3f} | "
          f"{total[0][1] / total[1][1]:.3f} ({median[1]:.3f}) | "
          f"{min(loads):.1f}-{max(loads):.1f} |")


if __name__ == "__main__":
    main()
