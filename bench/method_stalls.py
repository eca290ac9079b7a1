"""Benchmark: the methods' stalls along the curve, and the 1 m/s crosswind, flown compensated.

    python bench/method_stalls.py [--seeds 2] [--seconds 30] [--scenarios ...]
        [--methods ...] [--loops ...] [--head-on ...] [--set KEY=VALUE ...]
        [--csv docs/results/method_stalls_wind.csv]

Each scenario (downwash_pair, windy_pair, windy_pair in a 1 m/s crosswind across the curve's
plane, paper_physics_4, mixed_6, crossing_16 as quadrotors with particles at 0.6 and 2 m
separation) flown by orca2d, orca3d and ``wake``, through the paper's loop and compensated
(the Mellinger loop with the wake feed-forward), each without and with the head-on priority
(``avoidance.head_on``, for orca3d and wake), seeds 0 .. K-1, particles on. Prints one row per
run: the longest stall along the curve (``progress_stall_max_s``), p95 path error, the worst
altitude loss under downwash and over the whole run, the downward impulse and the vertical
overlap; ``--csv`` writes them. ``--methods``, ``--loops`` and ``--head-on`` pick a subset;
``--set`` adds overrides to every run, e.g. the results page's family of a seed
(``agents.jitter_m=0.003 field.v_r_spread=0.1 agents.s_spread_rad=0.015`` for
downwash_pair: docs/make_results.py). docs/method.md §3.6 ("Stalls and a crosswind", "Head-on
meetings") has the figures.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from ab_speed import set_pair

import bullet_swarm as bs
from bullet_swarm.sim.loop import simulate

CROSSWIND = {"wind.mean_mps": [0.0, 1.0, 0.0], "wind.turbulence_w20_mps": 1.0}
CROSSING = {"model": "quadrotor", "agents.jitter_m": 0.003}
#: name: (scenario, overrides)
SCENARIOS = {"downwash_pair": ("downwash_pair", {}),
             "windy_pair": ("windy_pair", {}),
             "windy_pair crosswind": ("windy_pair", CROSSWIND),
             "paper_physics_4": ("paper_physics_4", {}),
             "mixed_6": ("mixed_6", {}),
             "crossing_16 0.6 m": ("crossing_16", {**CROSSING, "curve.height_wave_m": 0.3}),
             "crossing_16 2 m": ("crossing_16", {**CROSSING, "curve.height_wave_m": 1.0})}
LOOPS = {"paper": {},
         "mellinger+feedforward": {"quadrotor.controller": "mellinger",
                                   "mpc.wake_feedforward": True}}
KEYS = ("progress_stall_max_s", "path_error_p95_m", "downwash_altitude_loss_max_m",
        "altitude_loss_run_max_m", "downwash_impulse_total_Ns", "vertical_overlap_time_s")


def one(name: str, method: str, loop: str, head_on: str, seed: int, seconds: float,
        extra: dict | None = None) -> dict:
    scenario, changes = SCENARIOS[name]
    sc = bs.load(scenario).with_overrides({
        **changes, **LOOPS[loop], "downwash.enabled": True, "duration_s": seconds,
        "seed": seed, "avoidance.method": method, "avoidance.head_on": head_on,
        **(extra or {})})
    s = simulate(sc, progress=False).summary
    return {"scenario": name, "method": method, "loop": loop, "head_on": head_on,
            "seed": seed, **{k: s.get(k) for k in KEYS}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=list(SCENARIOS))
    ap.add_argument("--methods", nargs="+", default=["orca2d", "orca3d", "wake"],
                    choices=["orca2d", "orca3d", "wake"])
    ap.add_argument("--loops", nargs="+", default=list(LOOPS), choices=list(LOOPS))
    ap.add_argument("--head-on", nargs="+", default=["none", "priority"],
                    choices=["none", "priority"], help="orca3d's and wake's (orca2d: none)")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="overrides of every run")
    ap.add_argument("--csv", type=Path, default=None)
    args = ap.parse_args()
    extra = dict(set_pair(item) for item in args.set)
    rows = []
    for name in args.scenarios:
        for method in args.methods:
            for loop in args.loops:
                for head_on in (("none",) if method == "orca2d" else args.head_on):
                    for seed in range(args.seeds):
                        r = one(name, method, loop, head_on, seed, args.seconds, extra)
                        rows.append(r)
                        print("  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                        for k, v in r.items()), flush=True)
    if args.csv and rows:
        with args.csv.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    print(f"# {len(rows)} runs of {args.seconds:g} s", file=sys.stderr)


if __name__ == "__main__":
    main()
