"""Benchmark: sweep throughput in runs per hour, sequential against the embedded Dask cluster.

    python bench/sweep_speed.py [--scenario paper_motion_8] [--duration S] [--seeds 20]
                                [--rounds 2] [--workers N]

The same runs (the scenario x avoidance orca2d / orca3d x seeds; no video, no per-run plots),
made two ways, interleaved round by round so that a change in the machine's load (other
users of a shared machine) falls on both:

* sequential: one process, ``bullet_swarm.simulate(sc, out=..., threads=1)`` for one run
  after another, as a loop in a script would (the first run pays the imports and the loading
  of the compiled functions);
* sweep: ``bullet_swarm.sweep.run(spec)`` on the embedded LocalCluster (one single-threaded
  worker per core), everything included: planning, cluster start-up, the runs, the table,
  aggregates and plots, and the cluster's shutdown. Each round writes a new sweep folder,
  so nothing is skipped.

Then where the sweep's time goes, against the ideal of the sequential time over the workers:
the fixed costs (planning, start-up, collection, shutdown), the workers' time not spent
simulating (imports and the first use of the compiled-function cache in each new process,
dispatch, and the tail, when one worker has finished and the last run is still going), and
contention (a run takes longer when every core is busy: shared caches, memory bandwidth,
the clock).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import tempfile
import time
from pathlib import Path

# The sequential loop runs with the one-thread settings a sweep's worker gets (Dask's nanny
# sets these before a worker starts: distributed.nanny.pre-spawn-environ), so that both sides
# use one core per run and OpenBLAS's threads cannot lend the sequential runs part of the
# second core. Set before numpy is imported.
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import bullet_swarm as bs  # noqa: E402
from bullet_swarm import sweep  # noqa: E402
from bullet_swarm.sweep import engine  # noqa: E402

METHODS = ("orca2d", "orca3d")


def spec_table(args) -> dict:
    fixed = {"duration_s": args.duration} if args.duration else {}
    return {"name": "bench", "scenarios": [args.scenario], "seeds": args.seeds, "set": fixed,
            "grid": {"avoidance.method": list(METHODS)}}


def cpu_s() -> float:
    """CPU time of this process and of its finished children (the embedded cluster's workers,
    counted once the cluster has closed), s."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def sequential(runs, folder: Path) -> dict:
    """The runs one by one in this process: total time, per-run call and wall times."""
    calls, walls = [], []
    c0 = cpu_s()
    t0 = time.perf_counter()
    for r in runs:
        sc = bs.from_dict(r.scenario, r.source)
        t = time.perf_counter()
        result = bs.simulate(sc, out=folder / r.key, threads=1, video=False, plots=False)
        calls.append(time.perf_counter() - t)
        walls.append(result.summary["wall_time_s"])
    return {"total": time.perf_counter() - t0, "calls": calls, "walls": walls,
            "load": os.getloadavg()[0], "cpu": cpu_s() - c0}


def swept(table: dict, folder: Path, workers: int) -> dict:
    """The sweep on the embedded cluster, and its parts."""
    c0 = cpu_s()
    t0 = time.perf_counter()
    result = sweep.run(table, folder, workers=workers, progress=False)
    total = time.perf_counter() - t0
    cpu = cpu_s() - c0
    assert result.ran == len(result.runs) and not result.failed, "every run must run"
    walls = result.table["wall_time_s"].tolist()
    # each run's end: its summary's write time; the tail is what the other workers idle while
    # the last runs finish (with W workers, the last W - 1 gaps)
    ends = sorted((result.run_dir(k) / "summary.json").stat().st_mtime for k in
                  result.table["run"])
    tail = sum(ends[-1] - e for e in ends[-workers:-1])
    firsts = _first_runs(result, workers)
    return {"total": total, "walls": walls, "tail_worker_s": tail, **result.timings,
            "first_setup_s": firsts, "load": os.getloadavg()[0], "cpu": cpu}


def _first_runs(result, k: int) -> float:
    """Setup time (bodies, the compiled functions' first use) of the workers' first runs
    beyond the median run's: what each new process pays once, s per process."""
    setups = result.table["setup_time_s"].tolist()
    median = statistics.median(setups)
    return sum(sorted(setups)[-k:]) / k - median


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="paper_motion_8")
    ap.add_argument("--duration", type=float, help="simulated s per run (default: the "
                    "scenario's)")
    ap.add_argument("--seeds", type=int, default=20,
                    help="seeds per method (20: what a results page asks of each cell)")
    ap.add_argument("--rounds", type=int, default=2, help="sequential/sweep pairs")
    ap.add_argument("--workers", type=int, default=engine.default_workers())
    args = ap.parse_args()
    table = spec_table(args)
    runs = sweep.plan(sweep.spec_from_dict(table))
    n, w = len(runs), args.workers
    load0 = os.getloadavg()
    print(f"# {platform.machine()}, {os.cpu_count()} cores, {w} workers, "
          f"{time.strftime('%Y-%m-%d %H:%M')}; {n} runs of {args.scenario} "
          f"({runs[0].scenario['duration_s']:g} s simulated, {runs[0].scenario['model']}, "
          f"{runs[0].scenario['agents']['count']} agents), orca2d and orca3d x {args.seeds} "
          f"seeds; load average before {load0[0]:.2f}")
    seq, par = [], []
    with tempfile.TemporaryDirectory(prefix="sweep_speed-") as tmp:
        # warm-up: the compiled functions built once into the cache (not timed)
        bs.simulate(bs.from_dict({**runs[0].scenario, "duration_s": 1.0}), threads=1)
        for i in range(args.rounds):
            seq.append(sequential(runs, Path(tmp, f"seq{i}")))
            par.append(swept(table, Path(tmp, f"sweep{i}"), w))
    print()
    print("| round | sequential s | sweep s | sequential runs/h | sweep runs/h | speed-up | "
          "load average after (seq / sweep) |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for i, (s, p) in enumerate(zip(seq, par), 1):
        print(f"| {i} | {s['total']:.1f} | {p['total']:.1f} | {3600 * n / s['total']:.0f} | "
              f"{3600 * n / p['total']:.0f} | {s['total'] / p['total']:.2f}x | "
              f"{s['load']:.1f} / {p['load']:.1f} |")
    s_tot = sum(s["total"] for s in seq) / len(seq)
    p_tot = sum(p["total"] for p in par) / len(par)
    print(f"| mean | {s_tot:.1f} | {p_tot:.1f} | {3600 * n / s_tot:.0f} | "
          f"{3600 * n / p_tot:.0f} | **{s_tot / p_tot:.2f}x** (ideal {w}x) | |")

    mean = lambda key: sum(p[key] for p in par) / len(par)
    s_wall = sum(sum(s["walls"]) for s in seq) / len(seq)
    p_wall = sum(sum(p["walls"]) for p in par) / len(par)
    # writing a run's folder (trajectory.npz, summary.json) is outside its wall time; taken
    # from the sequential runs, and as long in a worker
    saving = sum(sum(s["calls"]) - sum(s["walls"]) for s in seq) / len(seq)
    ideal = s_tot / w
    contention = (p_wall - s_wall) / w
    tail = mean("tail_worker_s") / w
    not_simulating = mean("runs") - (p_wall + saving) / w - tail
    fixed = {"planning, folder scan": mean("total") - mean("startup") - mean("runs")
             - mean("shutdown") - mean("collect"),
             "cluster start-up": mean("startup"),
             "cluster shutdown": mean("shutdown"),
             "collection: table, aggregates, plots": mean("collect")}
    print()
    print(f"Where the sweep's {p_tot:.1f} s go, against the ideal {ideal:.1f} s (sequential / "
          f"{w}):")
    print()
    print("| part | s | of the sweep |")
    print("|---|---:|---:|")
    rows = [("ideal: the sequential time over the workers", ideal),
            *fixed.items(),
            ("workers idle: the tail (the last run alone)", tail),
            ("workers busy elsewhere: imports, compiled functions' first use, dispatch",
             not_simulating),
            ("contention: runs slower with every core busy (ours, and other users')",
             contention)]
    rows.append(("other (the sequential loop's own overhead, rounding)",
                 p_tot - sum(v for _, v in rows)))
    for name, v in rows:
        print(f"| {name} | {v:.2f} | {100 * v / p_tot:.1f} % |")
    print()
    print(f"Per run: wall time inside the simulation {s_wall / n:.2f} s sequential, "
          f"{p_wall / n:.2f} s in the sweep ({100 * (p_wall / s_wall - 1):+.1f} %); a worker's "
          f"first run sets up {mean('first_setup_s'):.2f} s longer than the median run "
          "(imports done, compiled functions loaded from the cache on first use). "
          f"Load average after {os.getloadavg()[0]:.2f}.")
    s_cpu = sum(s["cpu"] for s in seq) / len(seq)
    p_cpu = sum(p["cpu"] for p in par) / len(par)
    print()
    print(f"CPU time (all processes: the workers and the client, which holds the scheduler): "
          f"{s_cpu / n:.2f} s per run sequential, {p_cpu / n:.2f} s in the sweep "
          f"({100 * (p_cpu / s_cpu - 1):+.1f} %). On {w} cores of its own, fully used, the "
          f"sweep would be {w * s_cpu / p_cpu:.2f}x the sequential loop (a figure less "
          "sensitive than the wall times to the load of other users of the machine).")
    print(json.dumps({"speedup": s_tot / p_tot, "cpu_bound_speedup": w * s_cpu / p_cpu,
                      "runs": n, "workers": w}))


if __name__ == "__main__":
    main()
