"""The metrics alone (bullet_swarm/sim/metrics.py, docs/method.md §8.7), on hand-built logs
whose answers are known by construction: distances of every pair, the vertical-overlap time
and its threshold, the minimum and where it happens, path error after each agent's initial
convergence, the jam-free mask, downwash impulses, hit time and altitude loss per episode;
and the edge cases: one agent, zero ticks, interrupted rows (NaN MPC times), NaN-free output.

No simulation runs here: every number below is worked out by hand in the comments."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from bullet_swarm.sim import metrics

DT = 0.05  # s, the control period of every shipped scenario
R_FP = 0.0628  # m, the Crazyflie's footprint radius: threshold 2 r_fp = 0.1256 m
THRESHOLD = 2 * R_FP


def make_log(positions_m, curve_distance_m=None, **extra) -> dict:
    """A log as loop.simulate writes it, from positions (T, n, 3); the other arrays neutral
    (on the curve, no slack, every solve fine) unless given."""
    pos = np.asarray(positions_m, dtype=float)
    ticks, n = pos.shape[:2]
    log = {"t_s": DT * np.arange(ticks), "positions_m": pos,
           "curve_distance_m": (np.zeros((ticks, n)) if curve_distance_m is None
                                else np.asarray(curve_distance_m, float)),
           "curve_point_m": pos.copy(),
           "mpc_time_s": np.full(ticks, 1e-3), "slack_mps": np.zeros((ticks, n)),
           "solver_ok": np.ones((ticks, n), dtype=bool)}
    log.update(extra)
    return log


def finite_or_none(value) -> bool:
    """Every number in a summary is finite (or None when undefined): no NaN, no inf."""
    if isinstance(value, dict):
        return all(finite_or_none(v) for v in value.values())
    if isinstance(value, (list, tuple)):
        return all(finite_or_none(v) for v in value)
    if isinstance(value, (bool, str)) or value is None:
        return True
    return math.isfinite(value)


# ----- distances between agents -----

def test_pair_distances_by_hand():
    # (0, 0, 0), (3, 4, 12), (0, 0, 5): a 3-4-5 and a 3-4-12-13 triangle, and one stacked pair.
    pos = np.array([[[0, 0, 0], [3, 4, 12], [0, 0, 5]]], float)
    h, full, pairs = metrics.pair_distances(pos)
    assert pairs.tolist() == [[0, 1], [0, 2], [1, 2]]
    np.testing.assert_allclose(h, [[5.0, 0.0, 5.0]], rtol=0, atol=1e-15)
    np.testing.assert_allclose(full, [[13.0, 5.0, math.sqrt(9 + 16 + 49)]], rtol=1e-15)
    np.testing.assert_array_equal(metrics.min_horizontal_distance_series(pos), [0.0])
    assert metrics.min_horizontal_distance(pos[0]) == 0.0
    assert metrics.min_horizontal_distance(pos[0, :2]) == 5.0
    # One agent has no pair: no distance (inf), never an overlap.
    assert metrics.min_horizontal_distance(pos[0, :1]) == math.inf
    assert np.all(metrics.min_horizontal_distance_series(pos[:, :1]) == math.inf)
    # Zero ticks: empty series, of the right length.
    assert metrics.min_horizontal_distance_series(np.zeros((0, 3, 3))).shape == (0,)


def overlap_scene() -> tuple[np.ndarray, dict]:
    """4 agents for 40 ticks (2 s), and what the pair metrics must say about them.

    Agents 0, 1 sit at x = 0 and 2, 3 at x = 5 (never near each other). Agent 1 is 0.7 m
    above agent 0 and agent 3 0.3 m above agent 2; their horizontal offsets are set per tick:
    pair (0, 1) overlaps at ticks 10..14 (offset 0.12 < 0.1256), pair (2, 3) at ticks 12..16
    (0.10, and 0.05 at tick 13: the minimum); at tick 20 pair (0, 1) is exactly at the
    threshold (not an overlap: strictly below counts); at tick 30 agent 3 dips to 5 cm above
    agent 2, 0.2 m aside (the 3D minimum, elsewhere than the horizontal one); elsewhere both
    pairs are 0.5 m apart.
    """
    ticks = 40
    pos = np.zeros((ticks, 4, 3))
    pos[:, 0] = [0, 0, 1.0]
    pos[:, 2] = [5, 0, 1.0]
    off01 = np.full(ticks, 0.5)
    off01[10:15] = 0.12
    off01[20] = THRESHOLD
    off23 = np.full(ticks, 0.5)
    off23[12:17] = 0.10
    off23[13] = 0.05
    off23[30] = 0.2
    z3 = np.full(ticks, 1.3)
    z3[30] = 1.05
    pos[:, 1] = np.column_stack([off01, np.zeros(ticks), np.full(ticks, 1.7)])
    pos[:, 3] = np.column_stack([5 + off23 * 0.6, off23 * 0.8, z3])
    # ticks with an overlap: 10..16 (7 ticks); pair-ticks: 5 + 5 = 10.
    want = {"vertical_overlap_time_s": 7 * DT, "vertical_overlap_pair_time_s": 10 * DT,
            "max_vertical_gap_in_overlap_m": 0.7, "min_horizontal_distance_m": 0.05,
            "min_horizontal_distance_at_s": 13 * DT, "min_horizontal_distance_pair": [2, 3],
            "min_distance_3d_m": math.hypot(0.2, 0.05), "overlap_threshold_m": THRESHOLD}
    return pos, want


@pytest.mark.parametrize("dense", [True, False])
def test_overlap_time_minimum_and_gap_from_a_hand_built_scene(dense):
    """Both ways of computing the pair metrics (all pairs at once; tick by tick from the k-d
    tree, for large swarms) give the known answers."""
    pos, want = overlap_scene()
    got, jam = metrics.pair_metrics(DT * np.arange(len(pos)), pos, R_FP, DT, dense=dense)
    for key, value in want.items():
        assert got[key] == pytest.approx(value, rel=1e-12, abs=1e-15), key
    mask = metrics.overlap_mask(pos, R_FP)
    assert mask.shape == (40, 6)
    assert np.flatnonzero(mask.any(axis=1)).tolist() == list(range(10, 17))
    assert not mask[20].any()                                  # at the threshold: no overlap
    # jam: agents within 0.4 m horizontally; 0-1 and 2-3 are 0.5 m apart except when close
    # (and at tick 20, 0.1256 m; at tick 30, 0.2 m): ticks 10..14 and 20 for agents 0, 1;
    # 12..16 and 30 for 2, 3.
    assert np.flatnonzero(jam[:, 0]).tolist() == [10, 11, 12, 13, 14, 20]
    assert np.array_equal(jam[:, 0], jam[:, 1]) and np.array_equal(jam[:, 2], jam[:, 3])
    assert np.flatnonzero(jam[:, 2]).tolist() == [12, 13, 14, 15, 16, 30]


@pytest.mark.parametrize("dense", [True, False])
def test_mixed_airframes_overlap_below_the_sum_of_their_two_footprints(dense):
    """Agents 0, 1 small (footprint 0.0628 m), agent 2 large (0.132 m). The two small ones
    pass 0.15 m apart (over 2 x 0.0628 = 0.1256 m: no overlap), then the large one passes
    0.15 m from agent 0 (under 0.0628 + 0.132 = 0.1948 m: overlap), for 5 ticks each. With
    one radius for all (the largest), both passes would count: the per-pair threshold is what
    tells them apart."""
    radii = np.array([R_FP, R_FP, 0.132])
    pos = np.zeros((20, 3, 3))
    pos[:, :, 2] = [1.0, 2.0, 3.0]
    pos[:, 1, 0], pos[:, 2, 0] = 5.0, -5.0            # far apart in x ...
    pos[2:7, 1, 0] = 0.15                             # ... except agent 1, ticks 2-6
    pos[10:15, 2, 0] = 0.15                           # ... and agent 2, ticks 10-14
    t = DT * np.arange(len(pos))
    got, _ = metrics.pair_metrics(t, pos, radii, DT, dense=dense)
    assert got["vertical_overlap_time_s"] == pytest.approx(5 * DT)
    assert got["overlap_threshold_m"] == pytest.approx(2 * 0.132)
    widest, _ = metrics.pair_metrics(t, pos, 0.132, DT, dense=dense)
    assert widest["vertical_overlap_time_s"] == pytest.approx(10 * DT)   # the baseline
    assert np.flatnonzero(metrics.overlap_mask(pos, radii).any(axis=1)).tolist() == \
        list(range(10, 15))


def test_summary_carries_the_pair_metrics():
    pos, want = overlap_scene()
    s = metrics.summarise(make_log(pos), R_FP, DT)
    for key, value in want.items():
        assert s[key] == pytest.approx(value, rel=1e-12, abs=1e-15), key
    assert s["ticks"] == 40 and s["agents"] == 4
    assert s["duration_s"] == pytest.approx(40 * DT)


def test_no_overlap_gives_zero_time_and_no_gap():
    pos, _ = overlap_scene()
    pos[:, 1, :2] = [0.3, 0.0]            # both pairs 0.3 m apart at every tick
    pos[:, 3, :2] = [5.3, 0.0]
    s = metrics.summarise(make_log(pos), R_FP, DT)
    assert s["vertical_overlap_time_s"] == 0.0 and s["vertical_overlap_pair_time_s"] == 0.0
    assert s["max_vertical_gap_in_overlap_m"] is None
    assert s["min_horizontal_distance_m"] == pytest.approx(0.3)


# ----- path following -----

def test_path_error_counts_each_agent_from_its_initial_convergence():
    """600 ticks (30 s). Agent 0: 10 cm off until t = 3 s, then 1 cm, with one 3 cm spike at
    t = 5 s; it converges (first D < 2 cm) at tick 60, so its samples are ticks 60..599.
    Agent 1: exactly 2 cm (not below: not converged) until t = 20 s, then 0.5 cm: it
    converges after the 15 s cap, so its samples start at the cap (tick 300). Agent 2 never
    converges (4 cm throughout): from the cap too."""
    ticks = 600
    t = DT * np.arange(ticks)
    d = np.zeros((ticks, 3))
    d[:, 0] = np.where(np.arange(ticks) < 60, 0.10, 0.01)
    d[100, 0] = 0.03
    d[:, 1] = np.where(np.arange(ticks) < 400, 0.02, 0.005)
    d[:, 2] = 0.04
    samples = np.concatenate([d[60:, 0], d[300:, 1], d[300:, 2]])
    got = metrics.path_following(t, d)
    assert got["path_error_mean_m"] == pytest.approx(samples.mean(), rel=1e-12)
    assert got["path_error_p95_m"] == pytest.approx(np.percentile(samples, 95), rel=1e-12)
    assert got["path_error_max_m"] == pytest.approx(0.04)
    # By hand: 539 × 1 cm + 3 cm, 100 × 2 cm + 200 × 0.5 cm, 300 × 4 cm over 1140 samples.
    assert got["path_error_mean_m"] == pytest.approx(
        (539 * 0.01 + 0.03 + 100 * 0.02 + 200 * 0.005 + 300 * 0.04) / 1140, rel=1e-12)
    # The 10 cm of agent 0's approach are not path error: the max is agent 2's 4 cm.
    assert metrics.CONVERGED_M == 0.02 and metrics.CONVERGENCE_CAP_S == 15.0


def test_path_error_is_undefined_without_samples():
    assert metrics.path_following(np.zeros(0), np.zeros((0, 2))) == {
        "path_error_mean_m": None, "path_error_p95_m": None, "path_error_max_m": None}
    assert metrics.path_following(np.zeros(0), np.zeros((0, 0)))["path_error_p95_m"] is None


# ----- outside the jams -----

def jam_scene():
    """3 agents for 400 ticks (20 s): agents 0 and 1 are 0.3 m apart (a jam: < 0.4 m) during
    ticks 120..139 (t = 6.0..6.95 s), 1 m apart otherwise; agent 2 is always 3 m away.

    An agent is free when no neighbour came within 0.4 m during the last 5 s (100 ticks, the
    current one included) and t >= 5 s: agents 0, 1 at ticks 100..119 and from tick 239
    (t = 11.95 s, when the last jam tick 139 leaves the window 140..239); agent 2 from tick 100.
    At tick 300 the pair is exactly 0.4 m apart: not a jam (strictly closer counts)."""
    ticks = 400
    pos = np.zeros((ticks, 3, 3))
    pos[:, 1, 0] = 1.0
    pos[120:140, 1, 0] = 0.3
    pos[300, 1, 0] = 0.4
    pos[:, 2, 0] = 4.0
    free = np.zeros((ticks, 3), dtype=bool)
    free[100:120, :2] = True
    free[239:, :2] = True
    free[100:, 2] = True
    return pos, free


def test_free_mask_by_hand():
    pos, want = jam_scene()
    t = DT * np.arange(len(pos))
    h, _, pairs = metrics.pair_distances(pos)
    np.testing.assert_array_equal(metrics.free_mask(t, h, pairs, 3, DT), want)
    _, jam = metrics.pair_metrics(t, pos, R_FP, DT)
    np.testing.assert_array_equal(metrics.jam_free(t, jam, DT), want)
    assert metrics.JAM_RANGE_M == 0.4 and metrics.JAM_RECOVERY_S == 5.0


def test_free_fraction_and_free_p95_use_only_the_free_agent_ticks():
    pos, free = jam_scene()
    # 30 cm off the curve everywhere except on the free agent-ticks, where the error is a
    # ramp 0 .. 1 cm: the free p95 is the ramp's, whatever the jammed ticks hold.
    d = np.full(free.shape, 0.30)
    ramp = np.linspace(0.0, 0.01, free.sum())
    d[free] = ramp
    s = metrics.summarise(make_log(pos, d), R_FP, DT)
    assert s["free_fraction"] == pytest.approx(free.mean(), rel=1e-12)
    assert s["free_fraction"] == pytest.approx((2 * (20 + 161) + 300) / 1200, rel=1e-12)
    assert s["path_error_free_p95_m"] == pytest.approx(np.percentile(ramp, 95), rel=1e-12)


def test_free_p95_is_undefined_when_no_agent_is_ever_free():
    pos, _ = jam_scene()
    pos = pos[:90]  # shorter than the 5 s recovery: never free, and no fraction to give
    s = metrics.summarise(make_log(pos), R_FP, DT)
    assert s["free_fraction"] is None and s["path_error_free_p95_m"] is None


# ----- downwash -----

def downwash_scene():
    """3 drones for 200 ticks (10 s) under a curve that descends at 0.1 m/s.

    - drone 0: hits at ticks 20, 25 and 30 (gaps of 0.25 s: one episode). Its height above
      its curve point falls linearly from 0 at tick 20 to −0.10 m at tick 40 (10 ticks,
      0.5 s, after the last hit: inside the 1 s aftermath), then recovers: loss 0.10 m.
    - drone 1: follows the curve exactly (height above it 0) while hit at ticks 50..59: no
      loss, although its absolute height drops with the curve (by 0.05 m over those ticks).
    - drone 2: two episodes (hits at tick 60, and at ticks 100, 102: 40 ticks apart, so not
      merged). In the first its relative height rises (loss 0); in the second it falls
      linearly from 0 at tick 100 to −0.25 m at tick 125, i.e. −0.22 m at tick 122 (1 s after
      the last hit, the end of the aftermath): loss 0.22 m, not 0.25 (nor 0.02 without the
      aftermath).
    Impulses: 1 mN·s down per hit (two hits in tick 25), plus sideways and upward parts that
    the downward total must ignore or subtract."""
    ticks = 200
    t = DT * np.arange(ticks)
    curve_z = 2.0 - 0.1 * t
    rel = np.zeros((ticks, 3))
    k = np.arange(ticks)
    rel[:, 0] = np.where((k >= 20) & (k <= 40), -0.10 * (k - 20) / 20, 0.0)
    rel[41:, 0] = np.minimum(-0.10 + 0.01 * (k[41:] - 40), 0.0)     # back by tick 50
    rel[:, 2] = np.where((k >= 60) & (k <= 80), 0.01 * (k - 60), 0.0)
    rel[:, 2] = np.where((k >= 100) & (k <= 125), -0.01 * (k - 100), rel[:, 2])
    rel[126:, 2] = -0.25
    curve_point = np.zeros((ticks, 3, 3))
    curve_point[:, :, 2] = curve_z[:, None]
    pos = curve_point.copy()
    pos[:, :, 0] = [0.0, 1.0, 2.0]
    pos[:, :, 2] += rel
    hits = np.zeros((ticks, 3), dtype=int)
    hits[[20, 25, 30], 0] = [1, 2, 1]
    hits[50:60, 1] = 1
    hits[[60, 100, 102], 2] = 1
    impulse = np.zeros((ticks, 3, 3))
    impulse[..., 2] = -1e-3 * hits
    impulse[..., 0] = 5e-4 * hits             # sideways: not part of the downward total
    impulse[70, 1, 2] = +2e-4                 # an upward push without a hit
    want = {"downwash_altitude_loss_per_drone_m": [0.10, 0.0, 0.22],
            "downwash_altitude_loss_max_m": 0.22,
            "downwash_hits": 4 + 10 + 3,
            "downwash_hit_time_per_drone_s": [3 * DT, 10 * DT, 3 * DT],
            "downwash_hit_time_s": 10 * DT,
            "downwash_impulse_per_drone_Ns": [4e-3, 10e-3 - 2e-4, 3e-3],
            "downwash_impulse_total_Ns": 17e-3 - 2e-4}
    return t, pos, curve_point, impulse, hits, want


def test_downwash_metrics_by_hand():
    t, pos, curve_point, impulse, hits, want = downwash_scene()
    got = metrics.downwash(t, pos, curve_point, impulse, hits, DT)
    for key, value in want.items():
        assert got[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
    assert metrics.DOWNWASH_EPISODE_GAP_S == 0.5 and metrics.DOWNWASH_AFTERMATH_S == 1.0


def test_downwash_metrics_in_the_summary():
    t, pos, curve_point, impulse, hits, want = downwash_scene()
    log = make_log(pos, curve_point_m=curve_point, downwash_impulse_Ns=impulse,
                   downwash_hits=hits)
    s = metrics.summarise(log, R_FP, DT)
    for key, value in want.items():
        assert s[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
    assert finite_or_none(s)


def test_downwash_without_hits_is_zero_not_negative_zero():
    t, pos, curve_point, impulse, hits, _ = downwash_scene()
    got = metrics.downwash(t, pos, curve_point, np.zeros_like(impulse), np.zeros_like(hits), DT)
    assert got["downwash_hits"] == 0 and got["downwash_altitude_loss_max_m"] == 0.0
    assert got["downwash_hit_time_s"] == 0.0
    # summary.json shows 0.0, not -0.0, for a drone that nothing hit
    assert json.dumps(got["downwash_impulse_per_drone_Ns"]) == "[0.0, 0.0, 0.0]"


# ----- solver statistics -----

def test_slack_activations_solver_failures_and_mpc_times():
    pos, _ = overlap_scene()
    log = make_log(pos)
    log["slack_mps"][3, 1] = 2e-4                      # above 1e-4 m/s: counted
    log["slack_mps"][4, 2] = 1e-4                      # at the threshold: not counted
    log["slack_mps"][5, :] = 0.03                      # 4 agent-ticks
    log["solver_ok"][7, 0] = log["solver_ok"][8, 3] = False
    log["mpc_time_s"] = np.linspace(1e-3, 40e-3, 40)
    s = metrics.summarise(log, R_FP, DT)
    assert s["slack_activations"] == 5
    assert s["solver_failures"] == 2
    assert s["mpc_time_median_s"] == pytest.approx(np.median(log["mpc_time_s"]))
    assert s["mpc_time_p99_s"] == pytest.approx(np.percentile(log["mpc_time_s"], 99))
    assert s["mpc_time_max_s"] == pytest.approx(40e-3)


# ----- edge cases -----

def test_one_agent_has_no_pair_metrics_and_no_nan():
    ticks = 400
    pos = np.zeros((ticks, 1, 3))
    pos[:, 0, 0] = np.linspace(0, 1, ticks)
    d = np.full((ticks, 1), 0.01)
    s = metrics.summarise(make_log(pos, d), R_FP, DT)
    assert s["agents"] == 1 and s["ticks"] == ticks
    for key in ("min_horizontal_distance_m", "vertical_overlap_time_s", "free_fraction"):
        assert key not in s
    assert s["path_error_max_m"] == pytest.approx(0.01)
    assert finite_or_none(s)
    json.dumps(s, allow_nan=False)


def test_zero_ticks():
    pos = np.zeros((0, 3, 3))
    log = make_log(pos, downwash_impulse_Ns=np.zeros((0, 3, 3)),
                   downwash_hits=np.zeros((0, 3), dtype=int))
    s = metrics.summarise(log, R_FP, DT)
    assert s["ticks"] == 0 and s["duration_s"] == 0.0 and s["agents"] == 3
    assert s["path_error_mean_m"] is None and s["mpc_time_median_s"] is None
    assert s["slack_activations"] == 0 and s["solver_failures"] == 0
    assert "min_horizontal_distance_m" not in s and "downwash_hits" not in s
    assert finite_or_none(s)
    json.dumps(s, allow_nan=False)


def test_an_interrupted_tick_without_mpc_time_is_left_out():
    pos, _ = overlap_scene()
    log = make_log(pos)
    log["mpc_time_s"][-1] = np.nan
    s = metrics.summarise(log, R_FP, DT)
    assert s["mpc_time_max_s"] == pytest.approx(1e-3)
    assert finite_or_none(s)
    json.dumps(s, allow_nan=False)


# ----- deadlocks: agents stalled for more than STALL_WINDOW_S -----

V_R = 0.1  # m/s, the field speed of every shipped scenario: the stall bound is 0.25 m in 10 s


def _line(speeds_mps, seconds: float):
    """Positions (T, n, 3) of agents flying along x at constant speeds, 1 m up."""
    t = DT * np.arange(int(round(seconds / DT)))
    pos = np.zeros((len(t), len(speeds_mps), 3))
    pos[..., 0] = t[:, None] * np.asarray(speeds_mps)[None, :]
    pos[..., 1] = np.arange(len(speeds_mps))[None, :]
    pos[..., 2] = 1.0
    return pos


def test_stalls_count_the_agents_that_made_no_headway_for_a_window():
    # 30 s: at v_r, at a third of v_r (0.033 m/s: 0.33 m per 10 s > 0.25 m), at a fifth of
    # it (0.2 m per 10 s < 0.25 m: stalled from its first window to the end), standing still
    pos = _line([V_R, V_R / 3, V_R / 5, 0.0], 30.0)
    out = metrics.stalls(pos, DT, V_R)
    assert out["stalled_agents"] == 2
    # the two stall the whole 30 s: the windows ending at ticks 200 .. 599, 10 s + 399 ticks
    assert out["stall_time_max_s"] == pytest.approx(10.0 + 399 * DT)
    # a pause from 10 s to 22 s in an agent that otherwise flies at v_r: a window [t - 10, t]
    # holds under 0.25 m of flight when it overlaps the pause by over 7.5 s, i.e. for window
    # ends t in (17.5, 24.5) s; the stall is what those windows cover: 7.5 .. 24.5 s, 17 s
    pos = _line([V_R], 40.0)
    t = DT * np.arange(len(pos))
    x = np.where(t < 10.0, V_R * t, np.where(t < 22.0, V_R * 10.0, V_R * (t - 12.0)))
    pos[:, 0, 0] = x
    out = metrics.stalls(pos, DT, V_R)
    assert out["stalled_agents"] == 1
    assert out["stall_time_max_s"] == pytest.approx(17.0, abs=2 * DT)
    # a pause of 7 s leaves at least 3 s (0.3 m) of flight in every window: no stall
    pos[:, 0, 0] = np.where(t < 10.0, V_R * t, np.where(t < 17.0, V_R * 10.0, V_R * (t - 7.0)))
    assert metrics.stalls(pos, DT, V_R)["stalled_agents"] == 0


def test_stalls_leave_out_crashed_drones_and_short_runs():
    pos = _line([0.0, V_R], 30.0)
    flying = np.ones(pos.shape[:2], dtype=bool)
    flying[50:, 0] = False                      # on the ground from 2.5 s on
    assert metrics.stalls(pos, DT, V_R)["stalled_agents"] == 1
    assert metrics.stalls(pos, DT, V_R, flying)["stalled_agents"] == 0
    short = _line([0.0], 9.0)                   # no whole window: nothing can be said
    assert metrics.stalls(short, DT, V_R) == {"stalled_agents": None, "stall_time_max_s": None}
    s = metrics.summarise(make_log(pos), R_FP, DT, reference_speed_mps=V_R)
    assert s["stalled_agents"] == 1 and s["stall_time_max_s"] == pytest.approx(
        10.0 + (len(pos) - 201) * DT)


# ----- stalls along the curve: the closest point's progress over 2 s windows -----

def _on_circle(s_rad):
    """Closest curve points (T, n, 3) on a unit circle 1 m up, and the parameters wrapped to
    [0, 2π) as the log holds them."""
    s = np.asarray(s_rad, dtype=float)
    return (np.stack([np.cos(s), np.sin(s), np.ones_like(s)], axis=-1),
            np.mod(s, 2.0 * np.pi))


def test_progress_stall_is_the_longest_time_under_a_quarter_of_the_field_speed():
    t = DT * np.arange(int(round(40.0 / DT)))
    # at v_r across the wrap 2π -> 0 (starting at 6 rad); at a third of v_r (0.067 m per 2 s
    # > 0.05 m); rocking ±0.1 m about one point (1 s period): it moves, it makes no progress;
    # a pause from 10 s to 22 s: a window [t - 2, t] holds under 0.05 m of flight when it
    # overlaps the pause by over 1.5 s, for window ends in (11.5, 22.5) s: 9.5 .. 22.5 s, 13 s
    pause = np.where(t < 10.0, V_R * t, np.where(t < 22.0, V_R * 10.0, V_R * (t - 12.0)))
    cases = {"wrap": 6.0 + V_R * t, "third": V_R / 3.0 * t,
             "rocking": 0.1 * np.sin(2.0 * np.pi * t), "pause": pause}
    got = {}
    for name, s in cases.items():
        point, s_star = _on_circle(s[:, None])
        got[name] = metrics.progress_stall(point, s_star, DT, V_R)["progress_stall_max_s"]
    assert got["wrap"] == 0.0 and got["third"] == 0.0
    assert got["rocking"] == pytest.approx(40.0 - DT, abs=2 * DT)
    assert got["pause"] == pytest.approx(13.0, abs=2 * DT)
    point, s_star = _on_circle(pause[:, None])
    short = metrics.progress_stall(point[:30], s_star[:30], DT, V_R)
    assert short == {"progress_stall_max_s": None}  # shorter than one window
    flying = np.ones(s_star.shape, dtype=bool)
    flying[100:, 0] = False                          # on the ground from 5 s on
    assert metrics.progress_stall(point, s_star, DT, V_R, flying)["progress_stall_max_s"] == 0.0


def test_an_episode_is_measured_from_no_higher_than_the_branch():
    """Hit while above its branch, a drone's episode loss is how far it then goes below the
    branch, not the return from above (the earlier measure, from the height at the first hit,
    the baseline that fails); hit while below, it is how far it sinks from there."""
    ticks = 100
    t = DT * np.arange(ticks)
    k = np.arange(ticks)
    rel = np.zeros((ticks, 2))
    # drone 0: 0.04 m above at its hit (tick 20), then down to 0.03 m below at tick 30
    rel[:, 0] = np.interp(k, [0, 20, 30, 40], [0.04, 0.04, -0.03, 0.0])
    # drone 1: 0.02 m below at its hit (tick 20), then down to 0.05 m below at tick 30
    rel[:, 1] = np.interp(k, [0, 20, 30, 40], [-0.02, -0.02, -0.05, 0.0])
    curve_point = np.zeros((ticks, 2, 3))
    curve_point[..., 0] = [0.0, 1.0]
    curve_point[..., 2] = 1.5
    pos = curve_point.copy()
    pos[..., 2] += rel
    hits = np.zeros((ticks, 2), dtype=int)
    hits[20] = 1
    impulse = np.zeros((ticks, 2, 3))
    impulse[..., 2] = -1e-3 * hits
    got = metrics.downwash(t, pos, curve_point, impulse, hits, DT)
    assert got["downwash_altitude_loss_per_drone_m"] == pytest.approx([0.03, 0.03], abs=1e-12)
    earlier = [rel[20, a] - rel[20:41, a].min() for a in range(2)]
    assert earlier[0] == pytest.approx(0.07) and earlier[1] == pytest.approx(0.03)


# ----- the push's cost, against the same run without particles -----

def fly_height(t_s, setpoint_m, force_n, kp, kd, ki, mass_kg=0.027):
    """The height of a drone under a PID height loop (gains per kg) tracking ``setpoint_m``
    (T,) with an external vertical force ``force_n`` (T,): semi-implicit Euler at the log's
    tick, starting on the set-point at rest (an independent model, not the simulator)."""
    dt = t_s[1] - t_s[0]
    z, v, integral, out = setpoint_m[0], 0.0, 0.0, []
    for k in range(len(t_s)):
        out.append(z)
        e = setpoint_m[k] - z
        integral += e * dt
        a = kp * e - kd * v + ki * integral + force_n[k] / mass_kg
        v += a * dt
        z += v * dt
    return np.array(out)


def manoeuvre_scene(push_fraction, ki):
    """Two drones, the first flying a manoeuvre that takes it 3 cm under its (level) curve
    from 10 to 14 s, the second level; hits on the first from 11 to 13 s, with a downward
    push of ``push_fraction`` of its weight over them (0: the same manoeuvre unpushed).
    Returns (t, positions with the push, positions without, curve points, hits)."""
    t = np.arange(0.0, 20.0, 0.05)
    dip = np.where((t > 10) & (t < 14), 0.03 * np.sin(np.pi * (t - 10) / 4) ** 2, 0.0)
    hits = np.zeros((len(t), 2), int)
    hits[(t >= 11) & (t <= 13), 0] = 1
    force = -push_fraction * 0.027 * 9.81 * hits[:, 0]
    gains = dict(kp=25.0, kd=10.0, ki=ki)
    pos, base = np.zeros((len(t), 2, 3)), np.zeros((len(t), 2, 3))
    pos[:, :, 2] = base[:, :, 2] = 1.0
    pos[:, 0, 2] = fly_height(t, 1.0 - dip, force, **gains)
    base[:, 0, 2] = fly_height(t, 1.0 - dip, np.zeros(len(t)), **gains)
    curve = pos.copy()
    curve[..., 2] = 1.0
    return t, pos, base, curve, hits


def test_push_loss_books_the_push_and_not_the_manoeuvre():
    """The manoeuvre unpushed, with hits at its dip: the curve-relative episode metric books
    the dip (the baseline that must fail, ~3 cm); against the run without particles it is 0.
    Pushed with 2 % of the weight for 2 s under a loop without integral action: the push's
    cost is the loop's steady offset F / k_p (the push lasts 20 of its time constants),
    and the curve-relative figure mixes it with the dip."""
    t, unpushed, base, curve, hits = manoeuvre_scene(0.0, ki=0.0)
    books = metrics.downwash(t, unpushed, curve, np.zeros((len(t), 2, 3)), hits, DT)
    assert books["downwash_altitude_loss_max_m"] > 0.02          # the manoeuvre, misbooked
    unbooked = metrics.push_altitude_loss(t, unpushed, curve, hits, base, curve, DT)
    assert unbooked["push_altitude_loss_max_m"] == pytest.approx(0.0, abs=1e-12)
    t, pushed, base, curve, hits = manoeuvre_scene(0.02, ki=0.0)
    got = metrics.push_altitude_loss(t, pushed, curve, hits, base, curve, DT)
    steady = 0.02 * 9.81 / 25.0                                  # F / (m k_p), m
    assert got["push_altitude_loss_max_m"] == pytest.approx(steady, rel=0.02)
    assert got["push_altitude_loss_per_drone_m"][1] == 0.0
    assert got["below_baseline_run_max_m"] == pytest.approx(steady, rel=0.02)


def test_push_loss_of_a_loop_with_integral_action_is_smaller_but_registers():
    """The same push under a loop that integrates: it costs less than the offset of the loop
    without, and more than nothing (a planted push is not explained away)."""
    t, pushed, base, curve, hits = manoeuvre_scene(0.02, ki=40.0)
    loss = metrics.push_altitude_loss(t, pushed, curve, hits, base, curve,
                                      DT)["push_altitude_loss_max_m"]
    assert 0.2 * 0.02 * 9.81 / 25.0 < loss < 0.8 * 0.02 * 9.81 / 25.0


def test_push_loss_needs_matching_runs():
    t, pushed, base, curve, hits = manoeuvre_scene(0.02, ki=0.0)
    with pytest.raises(ValueError, match="same ticks and drones"):
        metrics.push_altitude_loss(t, pushed, curve, hits, base[:-1], curve[:-1], DT)


def test_push_loss_does_not_book_a_delay_along_a_sloping_curve():
    """A drone that the hits delay by 0.5 s along a curve climbing at 0.1 m/s, on the curve
    all along: against its baseline at the same time it is 5 cm lower, which a comparison of
    heights above the ground books as a 5 cm drop; above the branch both are at 0, and
    nothing is booked."""
    t = np.arange(0.0, 10.0, DT)
    along = np.minimum(np.maximum(t - 2.0, 0.0), 4.0)      # the baseline climbs 2..6 s
    late = np.minimum(np.maximum(t - 2.5, 0.0), 4.0)       # 0.5 s behind it
    base, pos = np.zeros((len(t), 1, 3)), np.zeros((len(t), 1, 3))
    base[:, 0, 0], base[:, 0, 2] = 0.1 * along, 1.0 + 0.1 * along
    pos[:, 0, 0], pos[:, 0, 2] = 0.1 * late, 1.0 + 0.1 * late
    hits = np.zeros((len(t), 1), int)
    hits[(t >= 1.5) & (t <= 2.5), 0] = 1
    ground = pos[..., 2] - base[..., 2]
    assert metrics.episode_drops(ground, hits > 0, DT)[0] == pytest.approx(0.05, abs=1e-9)
    got = metrics.push_altitude_loss(t, pos, pos, hits, base, base, DT)
    assert got["push_altitude_loss_max_m"] == 0.0 and got["below_baseline_run_max_m"] == 0.0
