"""Benchmark: what the downwash's push costs in altitude, against the same run without particles.

    python bench/push_cost.py WORK_SECTION [--controller mellinger] [--methods ...]
        [--seeds 0 1 ...] [--csv out.csv]

WORK_SECTION is one section's sweep folder of docs/make_results.py (``--work``/<section>, e.g.
a copy of the page's ``windy_pair_crosswind`` or ``downwash_pair``; read only). For each done run
of the chosen loop (``quadrotor.controller``; the compensated configurations are the
``mellinger`` ones) the script flies its twin, the run's own ``scenario.json`` with
``downwash.enabled`` false (and so the wake feed-forward off), and prints per run: the episode
metric against the curve (``downwash_altitude_loss_max_m``), the whole-run loss below the branch
(``altitude_loss_run_max_m``), the same two for the twin (the twin has no hits: its episode
figure is taken over the run's hit episodes), and the push's cost
(bullet_swarm/sim/metrics.py ``push_altitude_loss``: the episodes' loss against the twin), with
the downward impulse received. Nothing is written into WORK_SECTION.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from bullet_swarm.scenario import from_dict
from bullet_swarm.sim import metrics
from bullet_swarm.sim.loop import simulate

KEYS = ("downwash_altitude_loss_max_m", "altitude_loss_run_max_m", "downwash_impulse_total_Ns")


def twin_of(run: Path):
    """The scenario of a saved run without particles (and without the wake feed-forward,
    which needs them)."""
    table = json.loads((run / "scenario.json").read_text())
    table.pop("source", None)
    return from_dict(table).with_overrides({"downwash.enabled": False,
                                            "mpc.wake_feedforward": False})


def curve_episode_loss(log: dict, hits: np.ndarray, dt_s: float) -> float:
    """The episode metric against the curve (metrics.downwash's) of ``log``, over the
    episodes of ``hits`` (T, n) (those of the run with particles, for its twin)."""
    ref = metrics.reference_height_m(log["t_s"], log["positions_m"], log["curve_point_m"])
    return float(metrics.episode_drops(log["positions_m"][..., 2] - ref, hits > 0, dt_s).max())


def one(run: Path, dt_s: float) -> dict:
    saved = dict(np.load(run / "trajectory.npz"))
    summary = json.loads((run / "summary.json").read_text())
    t0 = time.process_time()
    twin = simulate(twin_of(run), progress=False, threads=1)
    cpu = time.process_time() - t0
    hits = saved["downwash_hits"]
    push = metrics.push_altitude_loss(saved["t_s"], saved["positions_m"], saved["curve_point_m"],
                                      hits, twin.log["positions_m"], twin.log["curve_point_m"],
                                      dt_s)
    return {**{k: summary.get(k) for k in KEYS},
            "twin_episode_loss_m": curve_episode_loss(twin.log, hits, dt_s),
            "twin_altitude_loss_run_max_m": twin.summary["altitude_loss_run_max_m"],
            **push, "twin_cpu_s": cpu}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("section", type=Path)
    ap.add_argument("--controller", default="mellinger")
    ap.add_argument("--methods", nargs="+", default=["orca2d", "orca3d", "wake"])
    ap.add_argument("--seeds", nargs="+", type=int, default=None)
    ap.add_argument("--csv", type=Path, default=None)
    args = ap.parse_args()
    table = pd.read_csv(args.section / "runs.csv")
    chosen = table[(table["status"] == "done")
                   & (table["quadrotor.controller"].fillna("paper") == args.controller)
                   & table["avoidance.method"].isin(args.methods)]
    if args.seeds is not None:
        chosen = chosen[chosen["seed"].isin(args.seeds)]
    rows = []
    for _, r in chosen.sort_values(["avoidance.method", "seed"]).iterrows():
        run = args.section / "runs" / r["run"]
        dt_s = json.loads((run / "scenario.json").read_text())["mpc"]["T_s"]
        row = {"section": args.section.name, "method": r["avoidance.method"],
               "head_on": r["avoidance.head_on"], "seed": int(r["seed"]), "run": r["run"],
               **one(run, dt_s)}
        rows.append(row)
        print("  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                        for k, v in row.items() if not isinstance(v, list)), flush=True)
    if not rows:
        sys.exit(f"{args.section}: no done run with quadrotor.controller = {args.controller}")
    frame = pd.DataFrame(rows)
    print("\nper method, cm (median / worst of the runs); impulse mN s (median / worst):")
    for m, g in frame.groupby("method"):
        def cell(k, scale=100, g=g):
            return f"{scale * g[k].median():.2f} / {scale * g[k].max():.2f}"
        print(f"  {m:7s} n={len(g):2d}  episode vs curve {cell('downwash_altitude_loss_max_m')}"
              f"  twin's, same episodes {cell('twin_episode_loss_m')}"
              f"  push (vs twin) {cell('push_altitude_loss_max_m')}"
              f"  whole run vs curve {cell('altitude_loss_run_max_m')}"
              f"  twin's {cell('twin_altitude_loss_run_max_m')}"
              f"  below twin, whole run {cell('below_baseline_run_max_m')}"
              f"  impulse {cell('downwash_impulse_total_Ns', 1e3)}")
    if args.csv:
        with args.csv.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=[k for k in rows[0]
                                              if not isinstance(rows[0][k], list)],
                               extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)


if __name__ == "__main__":
    main()
