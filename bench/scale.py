"""How the cost of a tick grows with the swarm: n = 8, 16, ..., 1024 agents.

Each size flies the swarm_1024 layout (a three-loop coil whose loops cross one above another)
scaled to keep the density (arc length per agent) constant (widened where that leaves no room
for starts 0.25 m apart: 128 agents), for a few simulated seconds, in a
process of its own (so that the peak memory is its own). It prints the milliseconds per control
tick of each part of the loop: the neighbour search (timed inside the loop), the field
reference, the ORCA rows (the avoidance phase less the neighbour search: rows and right-hand
rule), the MPC, the physics (the model's phase less the particles), the air particles (the
downwash's CPU time) and the log (the rest of the tick); then the real-time factors of the
loop (the ticks after the first: simulated time over their wall time, the phases' sum) and of
the whole run (setup and the summary's metrics included), the setup time and the peak
resident memory, and draws a log-log plot.

``--saved`` runs each size as ``python -m bullet_swarm.run`` does, saving its run folder
(trajectory, replay, summary, plots) into a temporary folder, and adds the peak resident memory
of the loop alone (read as the loop returns) beside that of the whole saved run: the output
path must stay bounded at scale, not only the loop.

``--against TREE`` runs every size also with another source tree's bullet_swarm (e.g. a
snapshot of HEAD: ``git archive HEAD | tar -x -C /tmp/base``), with ``--against-solver``,
interleaved (ours, theirs, ours, ...) ``--repeats`` times; the table shows the medians.

    python bench/scale.py [--model point-mass|quadrotor] [--seconds 5] [--solver batched]
                          [--sizes 8 ... 1024] [--plot docs/scale.png] [--saved]
                          [--against /tmp/base --against-solver daqp --repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

SIZES = (8, 16, 32, 64, 128, 256, 512, 1024)
#: The columns: ms per tick of each part, in the order of a tick.
PARTS = ("neighbours", "field", "orca_rows", "mpc", "physics", "particles", "log")
PHASES = ("field", "avoidance", "mpc", "model", "log")  # the loop's timed phases (sim/loop.py)
ARC_PER_AGENT_M = 0.295  # swarm_1024's: 302 m of coil for 1024 agents
ROOT = Path(__file__).resolve().parents[1]


def one(n: int, model: str, seconds: float, solver: str, saved: bool = False) -> dict:
    """Fly n agents; the figures of the run (called in a subprocess). ``saved``: through
    :func:`bullet_swarm.output.folder.run_and_save` into a temporary folder."""
    import bullet_swarm as bs
    from bullet_swarm.layouts import spread_starts
    from bullet_swarm.method import avoidance
    from bullet_swarm.method.curves import CoilCurve

    # The neighbour search, timed where the avoidance method calls it (every tick but the
    # first, as the loop's phases).
    search, spent = avoidance.select_neighbours, []

    def timed(*args, **kwargs):
        t0 = time.perf_counter()
        out = search(*args, **kwargs)
        spent.append(time.perf_counter() - t0)
        return out

    avoidance.select_neighbours = timed
    scale = max(n * ARC_PER_AGENT_M / 302.1, 0.1)
    for _ in range(30):  # small coils cross too tightly for n starts 0.25 m apart: widen
        curve = CoilCurve(radius_m=16.0 * scale, radius_swing_m=4.0 * scale)
        try:
            s0 = spread_starts(curve, n, 0.25, candidates=max(20_000, 100 * n))
            break
        except ValueError:
            scale *= 1.1
    table = {"name": f"scale_{n}", "duration_s": seconds, "model": model,
             "curve": {"kind": "coil", "radius_m": curve.radius_m,
                       "radius_swing_m": curve.radius_swing_m},
             "agents": {"count": n, "s0": [float(x) for x in s0],
                        "direction": [1 if (k // max(1, n // 8)) % 2 == 0 else -1
                                      for k in range(n)]},
             "avoidance": {"method": "orca2d", "right_hand_mps": 0.1},
             "mpc": {"solver": solver},
             "video": {"enabled": False}}
    sc = bs.from_dict(table, f"<scale {n}>")
    loop_rss = []
    cpu0, load0 = time.process_time(), os.getloadavg()[0]
    if saved:
        import tempfile

        from bullet_swarm.output import folder

        simulate = folder.simulate

        def measured(*args, **kwargs):      # the loop's own peak, before anything is written
            out = simulate(*args, **kwargs)
            loop_rss.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)
            return out

        folder.simulate = measured
        with tempfile.TemporaryDirectory() as tmp:
            r = folder.run_and_save(sc, Path(tmp), progress=False)
    else:
        r = bs.simulate(sc, progress=False)
    cpu_s, load1 = time.process_time() - cpu0, os.getloadavg()[0]
    ticks = r.summary["ticks"]
    phase = {k: 1e3 * v / (ticks - 1) for k, v in r.summary["phase_time_s"].items()}
    neighbours = 1e3 * sum(spent[1:]) / max(len(spent) - 1, 1)
    particles = phase.get("downwash_cpu", 0.0)
    parts = {"neighbours": neighbours, "field": phase["field"],
             "orca_rows": phase["avoidance"] - neighbours, "mpc": phase["mpc"],
             "physics": phase["model"] - particles, "particles": particles,
             "log": phase["log"]}
    loop_s = sum(r.summary["phase_time_s"][k] for k in PHASES)
    return {"n": n, "ticks": ticks, "setup_s": r.summary["setup_time_s"],
            "coil_radius_m": curve.radius_m,
            "loop_rtf": (ticks - 1) * sc.mpc.T_s / loop_s, "ms_per_tick": parts,
            "run_rtf": sc.duration_s / r.wall_time_s,
            "run_cpu_rtf": sc.duration_s / cpu_s, "load": max(load0, load1),
            "solver_failures": r.summary["solver_failures"],
            "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            "loop_rss_mib": loop_rss[0] if loop_rss else None}


def run(tree: Path, n: int, model: str, seconds: float, solver: str,
        saved: bool = False) -> dict | str:
    """:func:`one` in a fresh process importing bullet_swarm from ``tree``; its figures, or
    the last line of its error."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, __file__, "--one", str(n), "--model", model,
                          "--seconds", str(seconds), "--solver", solver]
                         + (["--saved"] if saved else []),
                         capture_output=True, text=True, env=env)
    if out.returncode != 0:
        return (out.stderr.strip().splitlines() or ["?"])[-1]
    return json.loads(out.stdout.strip().splitlines()[-1])


def median_row(rows: list[dict]) -> dict:
    """The medians of repeated runs of one size."""
    med = statistics.median
    return {"n": rows[0]["n"], "runs": len(rows),
            "ms_per_tick": {k: med(r["ms_per_tick"][k] for r in rows) for k in PARTS},
            "total": med(sum(r["ms_per_tick"][k] for k in PARTS) for r in rows),
            "loop_rtf": med(r["loop_rtf"] for r in rows),
            "run_rtf": med(r["run_rtf"] for r in rows),
            "run_cpu_rtf": med(r["run_cpu_rtf"] for r in rows),
            "load": max(r["load"] for r in rows),
            "setup_s": med(r["setup_s"] for r in rows),
            "peak_rss_mib": max(r["peak_rss_mib"] for r in rows),
            "loop_rss_mib": max((r.get("loop_rss_mib") or 0.0) for r in rows),
            "solver_failures": max(r["solver_failures"] for r in rows)}


def print_row(label: str, row: dict) -> None:
    ms = row["ms_per_tick"]
    print(f"| {row['n']} | {label} | " + " | ".join(f"{ms[k]:.2f}" for k in PARTS)
          + f" | {row['total']:.2f} | {row['loop_rtf']:.2f}x | {row['run_rtf']:.2f}x | "
          f"{row['run_cpu_rtf']:.2f}x | {row['load']:.1f} | {row['setup_s']:.1f} | "
          f"{row['loop_rss_mib']:.0f} | {row['peak_rss_mib']:.0f} | "
          f"{row['solver_failures']} |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="point-mass", choices=("point-mass", "quadrotor"))
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per size")
    ap.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    ap.add_argument("--solver", default="batched", help="mpc.solver of our runs")
    ap.add_argument("--against", type=Path, help="another source tree to run side by side")
    ap.add_argument("--against-solver", default="daqp", help="mpc.solver of its runs")
    ap.add_argument("--repeats", type=int, default=1, help="runs of each size (medians)")
    ap.add_argument("--plot", type=Path, default=None, help="log-log plot to write (PNG)")
    ap.add_argument("--saved", action="store_true", help="save each run's folder (as the run "
                    "command does) and measure the saved run's peak memory too")
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.plot:
        from bullet_swarm import extras
        extras.require_or_exit("plots", "bench/scale.py --plot")
    if args.one:
        print(json.dumps(one(args.one, args.model, args.seconds, args.solver, args.saved)))
        return
    trees = [("ours", ROOT, args.solver)]
    if args.against:
        trees.append(("against", args.against.resolve(), args.against_solver))
    print(f"# {platform.machine()}, {os.cpu_count()} CPUs (load average "
          f"{os.getloadavg()[0]:.1f}), {time.strftime('%Y-%m-%d %H:%M')}, {args.model}, orca2d, "
          f"{args.seconds:g} s simulated per size, medians of {args.repeats} interleaved runs; "
          f"ms per control tick (50 ms)" + (", run folders saved" if args.saved else ""))
    for label, tree, solver in trees:
        print(f"# {label}: {tree}, mpc.solver = {solver}")
    print("| agents | tree | " + " | ".join(PARTS) + " | total | loop real-time factor | "
          "whole run | whole run per CPU s | load (max) | setup s | loop peak RSS MiB | "
          "peak RSS MiB | solver failures |")
    print("|---:|---|" + "---:|" * (len(PARTS) + 9))
    results: dict[str, list[dict]] = {label: [] for label, _, _ in trees}
    for n in args.sizes:
        runs: dict[str, list[dict]] = {label: [] for label, _, _ in trees}
        for _ in range(args.repeats):
            for label, tree, solver in trees:  # interleaved: ours, theirs, ours, ...
                got = run(tree, n, args.model, args.seconds, solver, args.saved)
                if isinstance(got, str):
                    print(f"| {n} | {label} | failed: {got} |", flush=True)
                else:
                    runs[label].append(got)
        for label, _, _ in trees:
            if runs[label]:
                row = median_row(runs[label])
                results[label].append(row)
                print_row(label, row)
    print(f"# load average at the end: {os.getloadavg()[0]:.1f}")
    if args.plot and results["ours"]:
        plot(results, args.plot, args.model, args.solver, args.against_solver)


def plot(results: dict, path: Path, model: str, solver: str, against_solver: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = results["ours"]
    n = [r["n"] for r in rows]
    fig, ax = plt.subplots(figsize=(6.8, 4.4), dpi=90)
    for k in PARTS:
        values = [r["ms_per_tick"][k] for r in rows]
        if max(values) > 0.0:
            ax.loglog(n, values, "o-", ms=3, lw=1, label=k.replace("_", " "))
    total = [r["total"] for r in rows]
    ax.loglog(n, total, "ko-", lw=2, label=f"total ({solver})")
    if results.get("against"):
        other = results["against"]
        ax.loglog([r["n"] for r in other], [r["total"] for r in other], "o--", color="0.5",
                  lw=1.5, label=f"total, before ({against_solver})")
    ax.loglog(n, [total[-1] * x / n[-1] for x in n], "k:", lw=1, label="linear in n")
    ax.axhline(50.0, color="r", lw=0.8, ls="--", label="real time (50 ms)")
    ax.set_xlabel("agents")
    ax.set_ylabel("ms per control tick")
    ax.set_title(f"cost of a tick, {model}, 2D ORCA")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    print(f"plot: {path}")


if __name__ == "__main__":
    main()
