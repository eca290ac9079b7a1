"""A saved run's twin without particles, and what the downwash's push cost the run against it.

The twin is the run's own scenario (its ``scenario.json``: the same seed, start and field) with
``downwash.enabled`` false and so without the wake feed-forward, which needs the particles. The
push's cost is :func:`bullet_swarm.sim.metrics.push_altitude_loss` of the run's log against the
twin's: a drop that the drone's own manoeuvre makes is in both runs and cancels, a drop that
the push makes is not (docs/method.md §8.7). Used by docs/make_results.py (the wind goal) and
bench/push_cost.py.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from bullet_swarm.scenario import Scenario, from_dict
from bullet_swarm.sim import metrics

#: The overrides that make a run's twin: no particles, and no feed-forward of their wake.
TWIN_OVERRIDES = {"downwash.enabled": False, "mpc.wake_feedforward": False}


def twin_scenario(run_dir: Path) -> Scenario:
    """The scenario of the run saved in ``run_dir`` (its ``scenario.json``) without particles."""
    table = json.loads((Path(run_dir) / "scenario.json").read_text())
    table.pop("source", None)
    return from_dict(table).with_overrides(TWIN_OVERRIDES)


def push_cost(run_dir: Path) -> dict:
    """Fly the twin of the run saved in ``run_dir`` (single-threaded, no outputs written) and
    return :func:`~bullet_swarm.sim.metrics.push_altitude_loss`'s figures of the run against
    it, with the twin's own whole-run loss and its episode loss against the curve over the
    run's hit episodes (the twin has no hits), m, and the twin's CPU time, s."""
    from bullet_swarm.sim.loop import simulate  # the simulator only where a twin is flown
    run_dir = Path(run_dir)
    with np.load(run_dir / "trajectory.npz") as npz:
        saved = {k: npz[k] for k in ("t_s", "positions_m", "curve_point_m", "downwash_hits")}
    sc = twin_scenario(run_dir)
    t0 = time.process_time()
    twin = simulate(sc, progress=False, threads=1)
    cpu_s = time.process_time() - t0
    hits = saved["downwash_hits"]
    dt_s = sc.mpc.T_s
    ref = metrics.reference_height_m(twin.log["t_s"], twin.log["positions_m"],
                                     twin.log["curve_point_m"])
    twin_episode = metrics.episode_drops(twin.log["positions_m"][..., 2] - ref, hits > 0, dt_s)
    return {**metrics.push_altitude_loss(saved["t_s"], saved["positions_m"],
                                         saved["curve_point_m"], hits,
                                         twin.log["positions_m"], twin.log["curve_point_m"],
                                         dt_s),
            "twin_episode_loss_m": float(twin_episode.max(initial=0.0)),
            "twin_altitude_loss_run_max_m": twin.summary["altitude_loss_run_max_m"],
            "twin_cpu_s": cpu_s}
