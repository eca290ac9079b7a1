"""The swarm of point masses. paper_motion_8: 2D ORCA never puts an agent above another, on the
shipped starts and over seeds (starts perturbed by a millimetre), and keeps the cylinders' 2 r
to a tolerance derived from the discretisation and the logged slack (tests/claims.py); the
baselines (none, 3D ORCA) do stack, so the check is shown able to fail; the right-hand rule
breaks the head-on deadlock that stalls the paper's method as written; determinism.
crossing_16: the same over seeds where the branches cross 0.6 m apart in height, and the price
of the cylinders there (README, "Beyond the paper")."""

import numpy as np
import pytest

from bullet_swarm import scenario
from bullet_swarm.sim import loop as sim
from bullet_swarm.sim import metrics

from claims import JITTER_M, SEEDS, distance_tolerance_m, laps, simulate_all

pytestmark = pytest.mark.slow

#: The baselines stack within seconds (the curve's two halves lie one above the other): by
#: 20 s every seed has spent over 8 s in vertical overlap with 3D ORCA.
BASELINE_S = 20.0
#: The deadlock shows within a minute: 60 s at v_r would be 0.95 laps of the 1 m loop. Over
#: seeds the runs with the rule last as long: by then every agent has met the other half of
#: the loop head-on (the shipped starts run the full 120 s, and the lap).
DEADLOCK_S = 60.0
#: An agent has stalled when it has made less than 5 % of that in DEADLOCK_S.
STALLED_LAPS = 0.05


@pytest.fixture(scope="module")
def paper():
    return scenario.load("paper_motion_8")


@pytest.fixture(scope="module")
def runs(paper):
    jit = {"agents.jitter_m": JITTER_M}
    todo = {"shipped": paper}
    todo.update({("orca2d", s): paper.with_overrides(
        {**jit, "seed": s, "duration_s": DEADLOCK_S}) for s in SEEDS})
    todo.update({("no rule", s): paper.with_overrides(
        {**jit, "seed": s, "avoidance.right_hand_mps": 0.0, "duration_s": DEADLOCK_S})
        for s in SEEDS})
    for method in ("orca3d", "none"):
        todo.update({(method, s): paper.with_overrides(
            {**jit, "seed": s, "avoidance.method": method, "duration_s": BASELINE_S})
            for s in SEEDS})
    return simulate_all(todo)


def assert_never_stacked(r):
    """No vertical overlap at any tick, and the cylinders kept to the derived tolerance."""
    sc, log, s = r.scenario, r.log, r.summary
    h = metrics.min_horizontal_distance_series(log["positions_m"])
    assert np.all(h > 2 * sc.footprint_radius_m), \
        f"seed {sc.seed}: {h.min():.4f} m at t = {log['t_s'][np.argmin(h)]:.2f} s"
    assert s["vertical_overlap_time_s"] == 0.0
    tol = distance_tolerance_m(sc, log)
    assert h.min() >= 2 * sc.agents.radius_m - tol, (sc.seed, h.min(), tol)
    assert s["solver_failures"] == 0


def test_orca2d_full_lap_without_vertical_overlap(runs, paper):
    """The shipped starts (no jitter: the seed changes nothing for point masses): every agent
    completes its lap within the scenario's 120 s (README, docs/method.md §8.1)."""
    r = runs["shipped"]
    assert np.all(laps(r.log, paper.directions()) >= 1.0), laps(r.log, paper.directions())
    assert_never_stacked(r)


@pytest.mark.parametrize("seed", SEEDS)
def test_orca2d_never_stacks_whatever_the_seed(runs, seed):
    assert_never_stacked(runs[("orca2d", seed)])


@pytest.mark.parametrize("seed", SEEDS)
def test_the_right_hand_rule_breaks_the_head_on_deadlock(runs, paper, seed):
    """Without the rule (the paper's method as written) the agents meeting head-on stall
    (docs/method.md §8.1); with it, none does (every agent makes at least five times the stall
    bound in the same time), and neither way stacks."""
    directions = paper.directions()
    stuck = runs[("no rule", seed)]
    tick = int(round(DEADLOCK_S / paper.mpc.T_s)) - 1
    assert len(stuck.log["t_s"]) == tick + 1
    assert laps(stuck.log, directions).min() < STALLED_LAPS, laps(stuck.log, directions)
    free = laps(runs[("orca2d", seed)].log, directions)
    assert free.min() > 5 * STALLED_LAPS, free
    assert stuck.summary["vertical_overlap_time_s"] == 0.0
    # the summary's deadlock metric (metrics.stalls, net headway per 10 s window) counts at
    # least the agents the laps call stalled; the stalls with the rule (slow passes through
    # jams) are far shorter
    assert stuck.summary["stalled_agents"] >= (laps(stuck.log, directions)
                                               < STALLED_LAPS).sum() >= 1
    assert stuck.summary["stall_time_max_s"] > 1.5 * runs[("orca2d", seed)].summary[
        "stall_time_max_s"]


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("method", ["none", "orca3d"])
def test_baselines_overlap_vertically(runs, paper, method, seed):
    r = runs[(method, seed)]
    h = metrics.min_horizontal_distance_series(r.log["positions_m"])
    assert h.min() < 2 * paper.footprint_radius_m
    assert r.summary["vertical_overlap_time_s"] > 0.0
    # ...and 3D ORCA does it by stacking, not by colliding: its spheres are kept, and the
    # agents in overlap pass farther apart vertically than the spheres' diameter.
    if method == "orca3d":
        tol = distance_tolerance_m(r.scenario, r.log, dims=3)
        assert r.summary["min_distance_3d_m"] >= 2 * paper.agents.radius_m - tol
        assert r.summary["max_vertical_gap_in_overlap_m"] > 2 * paper.agents.radius_m


#: The README's crossing_16 table is for 60 s (``compare crossing_16 --duration 60``).
CROSSING_S = 60.0


@pytest.fixture(scope="module")
def crossing():
    sc = scenario.load("crossing_16")
    return simulate_all({(method, s): sc.with_overrides(
        {"agents.jitter_m": JITTER_M, "seed": s, "avoidance.method": method,
         "duration_s": CROSSING_S}) for method in ("orca2d", "orca3d", "none") for s in SEEDS})


@pytest.mark.parametrize("seed", SEEDS)
def test_crossing_16_orca2d_never_stacks(crossing, seed):
    assert_never_stacked(crossing[("orca2d", seed)])


@pytest.mark.parametrize("seed", SEEDS)
def test_crossing_16_baselines_stream_over_each_other(crossing, seed):
    """3D ORCA and no avoidance pass the crossing one above the other (its branches are
    0.6 m apart in height): vertical overlap, at a height gap larger than the spheres'
    diameter; 3D ORCA keeps its spheres."""
    for method in ("orca3d", "none"):
        r = crossing[(method, seed)]
        assert r.summary["vertical_overlap_time_s"] > 0.0, method
        assert r.summary["max_vertical_gap_in_overlap_m"] > 2 * r.scenario.agents.radius_m
    r = crossing[("orca3d", seed)]
    tol = distance_tolerance_m(r.scenario, r.log, dims=3)
    assert r.summary["min_distance_3d_m"] >= 2 * r.scenario.agents.radius_m - tol


@pytest.mark.parametrize("seed", SEEDS)
def test_crossing_16_costs_2d_orca_a_multiple_of_the_path_error(crossing, seed):
    """The price of the cylinders (README): the crossing becomes an intersection the agents
    must share, so their 95th-percentile distance to the curve is several times that of 3D
    ORCA, which streams the branches over each other (at least twice, on every seed); and
    both avoidance methods stay behind the agents that avoid nothing."""
    p95 = {m: crossing[(m, seed)].summary["path_error_p95_m"] for m in ("orca2d", "orca3d",
                                                                         "none")}
    assert p95["orca2d"] > 2 * p95["orca3d"], p95
    assert p95["orca3d"] > p95["none"], p95


def test_same_seed_same_trajectory_bit_for_bit(paper):
    sc = scenario.with_overrides(paper, **{"duration_s": 6.0, "agents.jitter_m": 0.01})
    a = sim.simulate(sc, progress=False).log
    b = sim.simulate(sc, progress=False).log
    for key in ("positions_m", "velocities_mps", "commands_mps2", "slack_mps"):
        assert np.array_equal(a[key], b[key]), key
    c = sim.simulate(scenario.with_overrides(sc, seed=1), progress=False).log
    assert not np.array_equal(a["positions_m"], c["positions_m"])  # the seed matters
