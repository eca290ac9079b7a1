"""The one definition of every metric a run reports.

Inputs are plain arrays from the trajectory log (times, positions, curve distances, solver
statistics); outputs are numbers (SI units) for ``summary.json``. Nothing here runs a simulation.
"""

from __future__ import annotations

import numpy as np

from bullet_swarm import report
from bullet_swarm.sim import wake_band

# Path-following statistics start, per agent, when it first comes this close to the curve
# (its initial convergence), or at CONVERGENCE_CAP_S if it has not converged by then, so an
# agent that never converges is still counted.
CONVERGED_M = 0.02
CONVERGENCE_CAP_S = 15.0
#: An ORCA slack above this counts as an activation (the solvers' tolerance is ~1e-6), m/s.
SLACK_ACTIVE_MPS = 1e-4

#: Every key :func:`summarise` can return whose value is a number (None where a run has no such
#: figure), in the order it returns them (their labels, units and formats:
#: bullet_swarm/report.py, whose table they are read from): the metrics a sweep may plot
#: (bullet_swarm/sweep/spec.py checks a spec's ``[plots] metrics`` against it). The list values
#: (``*_per_drone_*``, ``min_horizontal_distance_pair``, ``crashed``) are not in it.
#: tests/test_sweep.py runs summarise on hand-built logs (with and without downwash, crashes,
#: wake regions, a reference speed) and checks that it returns exactly these numbers.
SUMMARY_METRICS = report.keys("metrics")


def pair_distances(positions_m: np.ndarray):
    """Horizontal and 3D distances of every pair at every time.

    positions_m (T, n, 3) -> (horizontal (T, P), full (T, P), pairs (P, 2)), P = n(n−1)/2.
    """
    n = positions_m.shape[1]
    i, j = np.triu_indices(n, k=1)
    diff = positions_m[:, i, :] - positions_m[:, j, :]
    return (np.linalg.norm(diff[..., :2], axis=-1), np.linalg.norm(diff, axis=-1),
            np.column_stack([i, j]))


def min_horizontal_distance_series(positions_m: np.ndarray) -> np.ndarray:
    """Minimum horizontal distance over all pairs at each time, (T,) m (inf for one agent).

    From all pairs at once while that is small (:func:`all_pairs_at_once`), else tick by tick
    from the nearest neighbours (:func:`min_horizontal_distance`: the same distances, O(n)
    memory, where all pairs of a thousand agents take gigabytes)."""
    positions_m = np.asarray(positions_m, float)
    ticks, n = positions_m.shape[:2]
    if n < 2:
        return np.full(ticks, np.inf)
    if all_pairs_at_once(ticks, n):
        h, _, _ = pair_distances(positions_m)
        return h.min(axis=1)
    return np.array([min_horizontal_distance(p) for p in positions_m], float)


def min_horizontal_distance(positions_m: np.ndarray) -> float:
    """Minimum horizontal distance over all pairs at one tick, positions (n, 3) -> m (inf for
    one agent): the nearest neighbours from a k-d tree, exact as :func:`pair_distances`."""
    from bullet_swarm.method.neighbours import nearest_within
    p = np.asarray(positions_m, dtype=float)[:, :2]
    if len(p) < 2:
        return float("inf")
    nearest = nearest_within(p, 1, np.inf)[:, 0]
    return float(np.linalg.norm(p - p[nearest], axis=-1).min())


def pair_thresholds(footprint_radius_m, i: np.ndarray, j: np.ndarray):
    """The overlap threshold of pairs (i, j), m: the sum of their footprint radii. One
    number for a fleet of one airframe (``footprint_radius_m`` a float), else per pair
    (``footprint_radius_m`` (n,), one radius per agent: mixed airframes)."""
    if np.ndim(footprint_radius_m) == 0:
        return 2.0 * footprint_radius_m
    f = np.asarray(footprint_radius_m, float)
    return f[i] + f[j]


def overlap_mask(positions_m: np.ndarray, footprint_radius_m) -> np.ndarray:
    """(T, P) True where a pair's horizontal distance is below the sum of footprint radii,
    i.e. one drone's rotor discs are (partly) above the other's: vertical overlap.
    ``footprint_radius_m``: one radius, or one per agent (n,)."""
    h, _, pairs = pair_distances(positions_m)
    return h < pair_thresholds(footprint_radius_m, pairs[:, 0], pairs[:, 1])


def converged_mask(t_s: np.ndarray, curve_distance_m: np.ndarray,
                   valid: np.ndarray | None = None) -> np.ndarray:
    """(T, n) True from each agent's initial convergence on: the first tick it is within
    CONVERGED_M of the curve, or CONVERGENCE_CAP_S if that is later; and where ``valid``
    (T, n) is True (None: everywhere; a crashed drone's ticks are not)."""
    near = curve_distance_m < CONVERGED_M
    if not len(t_s):
        return near
    first = np.where(near.any(axis=0), t_s[near.argmax(axis=0)], np.inf)
    out = t_s[:, None] >= np.minimum(first, CONVERGENCE_CAP_S)[None, :]
    return out if valid is None else out & valid


def path_following(t_s: np.ndarray, curve_distance_m: np.ndarray,
                   valid: np.ndarray | None = None) -> dict:
    """Distance to the curve after each agent's initial convergence (:func:`converged_mask`):
    mean, p95, max (m); ``valid`` (T, n): the agent-ticks counted (None: all; a crashed
    drone's are not)."""
    samples = []
    counted = converged_mask(t_s, curve_distance_m, valid)
    for a in range(curve_distance_m.shape[1]):
        samples.append(curve_distance_m[counted[:, a], a])
    s = np.concatenate(samples) if samples else np.zeros(0)
    if s.size == 0:
        return {"path_error_mean_m": None, "path_error_p95_m": None, "path_error_max_m": None}
    return {"path_error_mean_m": float(s.mean()), "path_error_p95_m": float(np.percentile(s, 95)),
            "path_error_max_m": float(s.max())}


#: A step of a drone's closest curve point faster than this (m/s over one tick) is a jump to
#: another branch of the curve, not continuous motion: on the logged runs the closest point of a
#: flying drone moves at most 0.7 m/s, of one falling to the ground at up to 12.5 m/s (faults_8),
#: and a jump between crossing_16's branches, 0.6 m apart at the crossing, takes 12.6-17 m/s at
#: the 0.05 s tick. A fall split by it is still measured from the branch it fell from.
BRANCH_JUMP_MPS = 5.0
#: After a jump the new branch becomes the drone's own once the drone is this close to it (m):
#: it has flown back to its branch, or joined the other one and follows it.
BRANCH_JOIN_M = 0.05


def reference_height_m(t_s: np.ndarray, positions_m: np.ndarray,
                       curve_point_m: np.ndarray) -> np.ndarray:
    """(T, n) the height of each drone's own branch of the curve, m: the height against which
    both altitude losses are measured (:func:`altitude_loss`, :func:`downwash`).

    The closest point (``curve_point_m`` (T, n, 3)) is searched over the whole curve every
    tick, so on a curve that crosses itself a drone pushed aside near the crossing can get
    its closest point on the other branch, the branches' separation above or below it. The
    own branch is followed instead: the closest point is the drone's own from the first tick
    until it jumps (a step faster than :data:`BRANCH_JUMP_MPS`); after a jump the new branch
    is its own only from the first tick the drone (``positions_m`` (T, n, 3)) is within
    :data:`BRANCH_JOIN_M` of it, the drone having flown back or joined it. Between, the
    own branch's height is interpolated in time between its last height before the jump and
    its first after the drone is on a branch again (held at the last one if the run ends
    first). On a curve that does not cross itself the closest point never jumps and the
    reference is the closest point's height."""
    z = np.array(curve_point_m[..., 2], dtype=float)
    if len(t_s) < 2:
        return z
    step = np.linalg.norm(np.diff(curve_point_m, axis=0), axis=-1)
    jump = step > BRANCH_JUMP_MPS * np.diff(t_s)[:, None]
    for a in np.nonzero(jump.any(axis=0))[0]:
        segment = np.r_[0, np.cumsum(jump[:, a])]          # which stretch between jumps
        near = np.linalg.norm(positions_m[:, a] - curve_point_m[:, a], axis=-1) < BRANCH_JOIN_M
        joined = np.zeros(len(t_s), bool)
        for g in np.unique(segment[1:]):
            ticks = np.nonzero(segment == g)[0]
            first = np.nonzero(near[ticks])[0]
            if first.size:
                joined[ticks[first[0]]:ticks[-1] + 1] = True
        own = (segment == 0) | joined
        z[~own, a] = np.interp(t_s[~own], t_s[own], z[own, a])
    return z


def altitude_loss(t_s: np.ndarray, positions_m: np.ndarray, curve_point_m: np.ndarray,
                  curve_distance_m: np.ndarray, valid: np.ndarray | None = None, *,
                  reference_m: np.ndarray | None = None) -> dict:
    """The worst drop below the reference height over the whole run, whatever caused it
    (a wake, a jam, the controller): per drone, the largest height of its own branch of the
    curve (:func:`reference_height_m`) above the drone itself, from its initial convergence
    on (:func:`converged_mask`, as the path statistics; ``valid`` leaves out a crashed
    drone's ticks), 0 if it never was below; and the worst over the drones (m). Unlike the
    downwash's altitude loss, which is measured over episodes of hits only, it says whether
    a drone sank at all: a run can have hits and no loss, or loss and no hits.
    ``reference_m`` (T, n): :func:`reference_height_m` of this log, when the caller has it
    (:func:`summarise`, for both losses); None: computed here."""
    counted = converged_mask(t_s, curve_distance_m, valid)
    ref = (reference_height_m(t_s, positions_m, curve_point_m) if reference_m is None
           else reference_m)
    below = np.where(counted, ref - positions_m[..., 2], 0.0)
    per = below.max(axis=0, initial=0.0) + 0.0  # + 0.0: never -0.0 in the summary
    return {"altitude_loss_run_max_m": float(per.max()) if counted.any() else None,
            "altitude_loss_run_per_drone_m": [float(x) for x in per]}


# A downwash episode of a drone: ticks with hits, gaps shorter than this merged into one.
DOWNWASH_EPISODE_GAP_S = 0.5
# The altitude an episode costs is measured until this long after its last hit (the drone is
# still falling, or recovering, once the hits stop).
DOWNWASH_AFTERMATH_S = 1.0


def downwash_episodes(hit: np.ndarray, dt_s: float) -> list[tuple[int, int]]:
    """One drone's downwash episodes, ``hit`` (T,) True at ticks with hits: [(first, last)]
    tick of each, gaps shorter than :data:`DOWNWASH_EPISODE_GAP_S` merged."""
    ticks = np.nonzero(hit)[0]
    if ticks.size == 0:
        return []
    gap = max(1, round(DOWNWASH_EPISODE_GAP_S / dt_s))
    breaks = np.nonzero(np.diff(ticks) > gap)[0]
    return list(zip(np.r_[ticks[0], ticks[breaks + 1]].tolist(),
                    np.r_[ticks[breaks], ticks[-1]].tolist()))


def episode_drops(height_m: np.ndarray, hit: np.ndarray, dt_s: float) -> np.ndarray:
    """(n,) per drone, the worst drop of ``height_m`` (T, n: its height above a reference)
    over its downwash episodes (``hit`` (T, n), :func:`downwash_episodes`): from the height
    at an episode's first hit, or from the reference where the drone was above it then, to
    the lowest height until :data:`DOWNWASH_AFTERMATH_S` after its last hit; 0 without
    hits or drop, m."""
    after = round(DOWNWASH_AFTERMATH_S / dt_s)
    loss = np.zeros(height_m.shape[1])
    for a in range(height_m.shape[1]):
        z = height_m[:, a]
        for k0, k1 in downwash_episodes(hit[:, a], dt_s):
            loss[a] = max(loss[a], min(z[k0], 0.0) - z[k0:k1 + after + 1].min())
    return loss + 0.0  # never -0.0


def push_altitude_loss(t_s: np.ndarray, positions_m: np.ndarray, curve_point_m: np.ndarray,
                       hits: np.ndarray, baseline_positions_m: np.ndarray,
                       baseline_curve_point_m: np.ndarray, dt_s: float) -> dict:
    """What the downwash's push costs in altitude: the downwash episodes' loss
    (:func:`episode_drops`, as :func:`downwash`'s) of the drone's height above its own branch
    (:func:`reference_height_m`) less that height in the same run without particles (the
    baseline: the same scenario and seed with ``downwash.enabled`` false, and so without the
    wake feed-forward). A drop that the drone's own manoeuvre or its loop's tracking makes (a
    side step off a sloping stretch of the curve, the overshoot where a vertical stretch
    turns) is in both runs and cancels; a drop that the push makes is not in the baseline.
    Heights above the branch, not above the ground, so that where the two runs drift apart
    along a sloping curve (a push delays a drone by a fraction of a second) the curve's own
    slope is not booked either. What the runs' drift leaves (their avoidance deciding
    differently once apart) is booked, so the figure is an upper bound of the push's cost.

    ``positions_m``, ``curve_point_m`` (T, n, 3) and ``hits`` (T, n): the run with particles;
    ``baseline_positions_m``, ``baseline_curve_point_m`` (T, n, 3): the baseline's, same
    ticks (ValueError otherwise); ``t_s`` (T,). Also ``below_baseline_run_max_m``: the most
    the drone's height above its branch falls below the baseline's anywhere in the run, hits
    or not, m."""
    positions_m = np.asarray(positions_m, float)
    baseline_positions_m = np.asarray(baseline_positions_m, float)
    if positions_m.shape != baseline_positions_m.shape:
        raise ValueError(f"the run and its baseline must have the same ticks and drones, got "
                         f"{positions_m.shape} and {baseline_positions_m.shape}")
    above = positions_m[..., 2] - reference_height_m(t_s, positions_m, curve_point_m)
    base = baseline_positions_m[..., 2] - reference_height_m(t_s, baseline_positions_m,
                                                             baseline_curve_point_m)
    gap = above - base  # (T, n): how much higher above its branch than without particles
    loss = episode_drops(gap, np.asarray(hits) > 0, dt_s)
    below = np.maximum(-gap, 0.0).max(axis=0, initial=0.0) + 0.0
    return {"push_altitude_loss_max_m": float(loss.max(initial=0.0)),
            "push_altitude_loss_per_drone_m": [float(x) for x in loss],
            "below_baseline_run_max_m": float(below.max(initial=0.0))}


def downwash(t_s: np.ndarray, positions_m: np.ndarray, curve_point_m: np.ndarray,
             impulse_Ns: np.ndarray, hits: np.ndarray, dt_s: float, *,
             reference_m: np.ndarray | None = None) -> dict:
    """Downwash received, per drone and in all (from the log of a run with particles).

    impulse: the downward component (−z) of the impulse received, summed over the run, N·s;
    hit time: time during which a drone was being hit, s; altitude loss: for each episode of
    hits, how far the drone sank relative to the curve, i.e. its height above its own
    branch of the curve (:func:`reference_height_m`, as the whole-run loss) at its first hit,
    or the branch itself where the drone was above it then, minus the lowest such height
    until ``DOWNWASH_AFTERMATH_S`` after its last hit (worst over episodes), m. Relative to
    the curve, so that a drone that is hit while the curve itself descends is not counted as
    losing altitude; from no higher than the branch, so that a drone hit while above its
    branch and flown back onto it is not either. A drop that the drone's own manoeuvre
    makes during its hits is booked too (a side step off a sloping stretch, the loop's lag
    at a bend): :func:`push_altitude_loss` measures the push alone, against the same run
    without particles. ``reference_m`` (T, n): that reference of this log, when the caller
    has it (as :func:`altitude_loss`'s).
    """
    down = 0.0 - impulse_Ns[..., 2].sum(axis=0)  # (n,); 0.0 - s: never -0.0 in the summary
    hit = hits > 0
    ref = (reference_height_m(t_s, positions_m, curve_point_m) if reference_m is None
           else reference_m)
    loss = episode_drops(positions_m[..., 2] - ref, hit, dt_s)
    return {"downwash_impulse_total_Ns": float(down.sum()),
            "downwash_impulse_per_drone_Ns": [float(x) for x in down],
            "downwash_hit_time_s": float(hit.sum(axis=0).max() * dt_s),
            "downwash_hit_time_per_drone_s": [float(x) for x in hit.sum(axis=0) * dt_s],
            "downwash_hits": int(hits.sum()),
            "downwash_altitude_loss_max_m": float(loss.max()),
            "downwash_altitude_loss_per_drone_m": [float(x) for x in loss]}


# Outside the jams: an agent is "free" when no other agent has come within JAM_RANGE_M of it
# horizontally during the last JAM_RECOVERY_S (time for the field to bring it back: from 0.2 m
# off the curve to 1 cm takes about 2.5 s at v_r = 0.1 m/s, k_f = 30 1/m; 5 s leaves margin).
JAM_RANGE_M = 0.4
JAM_RECOVERY_S = 5.0


def jam_mask(horizontal_m: np.ndarray, pairs: np.ndarray, n: int) -> np.ndarray:
    """(T, n) True where an agent has a neighbour within JAM_RANGE_M horizontally;
    ``horizontal_m`` (T, P) and ``pairs`` (P, 2) are :func:`pair_distances`' output."""
    jam = np.zeros((horizontal_m.shape[0], n), dtype=bool)
    close = horizontal_m < JAM_RANGE_M
    for a in range(n):
        jam[:, a] = close[:, (pairs == a).any(axis=1)].any(axis=1)
    return jam


def free_mask(t_s: np.ndarray, horizontal_m: np.ndarray, pairs: np.ndarray, n: int,
              dt_s: float) -> np.ndarray:
    """(T, n) True where an agent is outside any jam (see JAM_RANGE_M, JAM_RECOVERY_S).

    ``horizontal_m`` (T, P) and ``pairs`` (P, 2) are :func:`pair_distances`' output.
    """
    return jam_free(t_s, jam_mask(horizontal_m, pairs, n), dt_s)


#: Up to this many (tick, pair) distances the pair metrics are computed from all pairs at once
#: (fast for small swarms); above it, tick by tick from the close pairs only (k-d tree), so
#: that a thousand agents over 2400 ticks need O(n) memory, not 10 GB of distances (the
#: measurements that placed it: docs/implementation.md).
DENSE_PAIR_LIMIT = 3_000_000


def all_pairs_at_once(ticks: int, n: int) -> bool:
    """Whether a run of ``ticks`` ticks and n agents is small enough for the all-pairs path
    (:data:`DENSE_PAIR_LIMIT`)."""
    return ticks * n * (n - 1) // 2 <= DENSE_PAIR_LIMIT


def _dense_pair_metrics(t_s, pos, footprint_radius_m):
    """The pair metrics from every pair at every tick: (metrics, jam (T, n))."""
    h, full, pairs = pair_distances(pos)
    k = np.unravel_index(np.argmin(h), h.shape)
    overlap = h < pair_thresholds(footprint_radius_m, pairs[:, 0], pairs[:, 1])
    vertical_gap = np.abs(pos[:, pairs[:, 0], 2] - pos[:, pairs[:, 1], 2])
    jam = jam_mask(h, pairs, pos.shape[1])
    return {
        "min_distance_3d_m": float(full.min()),
        "min_horizontal_distance_m": float(h.min()),
        "min_horizontal_distance_at_s": float(t_s[k[0]]),
        "min_horizontal_distance_pair": [int(x) for x in pairs[k[1]]],
        "overlap_threshold_m": float(2.0 * np.max(footprint_radius_m)),
        "vertical_overlap_time_s": int(overlap.any(axis=1).sum()),
        "vertical_overlap_pair_time_s": int(overlap.sum()),
        "max_vertical_gap_in_overlap_m": float(vertical_gap[overlap].max())
        if overlap.any() else None,
    }, jam


def _sparse_pair_metrics(t_s, pos, footprint_radius_m):
    """The same metrics tick by tick, from the nearest neighbours and the close pairs (k-d
    tree, exact distances as :func:`pair_distances` computes them)."""
    from bullet_swarm.method.neighbours import nearest_within, pairs_within
    ticks, n = pos.shape[:2]
    h_min, d_min = np.empty(ticks), np.empty(ticks)
    jam = np.zeros((ticks, n), dtype=bool)
    overlap_ticks = overlap_pairs = 0
    gap = None
    threshold = float(2.0 * np.max(footprint_radius_m))  # the widest pair's
    per_pair = np.ndim(footprint_radius_m) > 0
    for k in range(ticks):
        p = pos[k]
        for axes, out in ((slice(0, 2), h_min), (slice(0, 3), d_min)):
            nearest = nearest_within(p[:, axes], 1, np.inf)[:, 0]
            out[k] = np.linalg.norm(p[:, axes] - p[nearest, axes], axis=-1).min()
        i, j, d = pairs_within(p[:, :2], threshold)
        if per_pair:
            keep = d < pair_thresholds(footprint_radius_m, i, j)
            i, j = i[keep], j[keep]
        if len(i):
            overlap_ticks += 1
            overlap_pairs += len(i)
            g = np.abs(p[i, 2] - p[j, 2]).max()
            gap = g if gap is None else max(gap, g)
        i, j, _ = pairs_within(p[:, :2], JAM_RANGE_M)
        jam[k, i] = jam[k, j] = True
    k0 = int(np.argmin(h_min))
    h0, _, pairs0 = pair_distances(pos[k0:k0 + 1])  # the first pair at the first minimum
    return {
        "min_distance_3d_m": float(d_min.min()),
        "min_horizontal_distance_m": float(h_min.min()),
        "min_horizontal_distance_at_s": float(t_s[k0]),
        "min_horizontal_distance_pair": [int(x) for x in pairs0[int(np.argmin(h0[0]))]],
        "overlap_threshold_m": threshold,
        "vertical_overlap_time_s": overlap_ticks,
        "vertical_overlap_pair_time_s": overlap_pairs,
        "max_vertical_gap_in_overlap_m": None if gap is None else float(gap),
    }, jam


def pair_metrics(t_s: np.ndarray, positions_m: np.ndarray, footprint_radius_m,
                 dt_s: float, dense: bool | None = None) -> tuple[dict, np.ndarray]:
    """Distances between agents over a run, and who was in a jam: (metrics, jam (T, n)).

    Minimum 3D and horizontal distance (and when, and which pair), the vertical-overlap time
    (ticks with some pair horizontally closer than the sum of their footprint radii,
    ``footprint_radius_m``: one number, or (n,) one per agent; times dt) and
    its pair-time, the largest height gap seen in an overlap; ``jam`` marks agents with a
    neighbour within JAM_RANGE_M horizontally. ``dense`` None chooses by size
    (DENSE_PAIR_LIMIT); both ways give the same numbers (tested)."""
    ticks, n = positions_m.shape[:2]
    if dense is None:
        dense = all_pairs_at_once(ticks, n)
    out, jam = (_dense_pair_metrics if dense else _sparse_pair_metrics)(
        t_s, positions_m, footprint_radius_m)
    out["vertical_overlap_time_s"] = float(out["vertical_overlap_time_s"] * dt_s)
    out["vertical_overlap_pair_time_s"] = float(out["vertical_overlap_pair_time_s"] * dt_s)
    return out, jam


def jam_free(t_s: np.ndarray, jam: np.ndarray, dt_s: float) -> np.ndarray:
    """(T, n) True where an agent is outside any jam: no jam during the last JAM_RECOVERY_S."""
    n = jam.shape[1]
    k = max(1, round(JAM_RECOVERY_S / dt_s))
    c = np.vstack([np.zeros((1, n), int), np.cumsum(jam, axis=0)])
    recent = c[1:] - c[np.maximum(np.arange(1, len(t_s) + 1) - k, 0)]
    return (recent == 0) & (t_s[:, None] >= JAM_RECOVERY_S)


#: A drone whose centre of mass comes this low has crashed (m): a Crazyflie lying on the
#: ground has its centre 1-3 cm up (its collision shapes reach ~2 cm below it), while no
#: start or curve point may be below scenario.GROUND_CLEARANCE_M = 0.1 m.
CRASH_HEIGHT_M = 0.05
#: In the pair metrics a crashed drone is moved this far out along x (m, times one plus its
#: index): out of every distance, overlap and jam, as if it had left the scene.
OUT_OF_SCENE_M = 1e9


def crashed_mask(positions_m: np.ndarray) -> np.ndarray:
    """(T, n) True from the first tick a drone's centre is below CRASH_HEIGHT_M after it
    has flown above it: a drone that has crashed stays crashed (positions that never rose
    above it, as in a flat test scene, are not a crash)."""
    low = positions_m[..., 2] < CRASH_HEIGHT_M
    flown = np.logical_or.accumulate(~low, axis=0)
    return np.logical_or.accumulate(low & flown, axis=0)


def without_crashed(positions_m: np.ndarray, crashed: np.ndarray) -> np.ndarray:
    """The positions with each crashed drone moved out of the scene (OUT_OF_SCENE_M) while
    crashed, so that the pair metrics leave it out: a fallen drone is not a drone above
    another (it is reported separately, summary ``crashed``)."""
    far = np.zeros(positions_m.shape[1:])
    far[:, 0] = OUT_OF_SCENE_M * (1.0 + np.arange(positions_m.shape[1]))
    return np.where(crashed[..., None], far, positions_m)


def crashes(t_s: np.ndarray, crashed: np.ndarray) -> list:
    """The crashed drones: [{"agent", "time_s"}] (the first tick on the ground); none in a
    run without ticks (stopped before the first)."""
    if not crashed.any():
        return []
    first = crashed.argmax(axis=0)
    return [{"agent": int(a), "time_s": float(t_s[first[a]])}
            for a in np.nonzero(crashed.any(axis=0))[0]]


def fault_metrics(log: dict, faults, footprint_radius_m, dt_s: float,
                  contacts: list) -> list:
    """For each fault (bullet_swarm/sense/config.py FaultEvent), measured on the affected
    drone a from the fault's tick on: the minimum horizontal distance between a and any
    other drone (and which, when), the vertical-overlap time of pairs involving a, the
    downwash impulse a received (downward, N·s; with the particles), the body contacts
    involving a ((tick, pair) samples; quadrotor model), the minimum 3D distance, and when
    a crashed (None if it did not); ``started`` False for a fault the run ended before.
    Crashed drones leave the distances and the overlap from their crash on, as in
    :func:`summarise`."""
    t, pos = log["t_s"], log["positions_m"]
    n = pos.shape[1]
    crashed = crashed_mask(pos)
    scene = without_crashed(pos, crashed) if crashed.any() else pos
    out = []
    for fault in faults:
        a = fault.agent
        after = t >= fault.time_s - 0.5 * dt_s
        others = np.arange(n) != a
        row = {"agent": a, "kind": fault.kind, "time_s": fault.time_s,
               "started": bool(after.any()),  # False: the run ended before it
               "min_horizontal_distance_m": None, "min_horizontal_distance_to": None,
               "min_horizontal_distance_at_s": None, "min_distance_3d_m": None,
               "vertical_overlap_time_s": 0.0, "downwash_impulse_Ns": None,
               "contacts": sum(1 for tc, i, j in contacts
                               if a in (i, j) and tc >= fault.time_s - 0.5 * dt_s),
               "crash_time_s": float(t[crashed[:, a].argmax()]) if crashed[:, a].any()
               else None}
        if after.any() and n > 1:
            gap = scene[after][:, others, :] - scene[after][:, [a], :]
            h = np.linalg.norm(gap[..., :2], axis=-1)  # (T', n - 1)
            full = np.linalg.norm(gap, axis=-1)
            alive = ~(crashed[after][:, others] | crashed[after][:, [a]])
            if alive.any():
                hm = np.where(alive, h, np.inf)
                k = np.unravel_index(np.argmin(hm), hm.shape)
                row.update(min_horizontal_distance_m=float(hm[k]),
                           min_horizontal_distance_to=int(np.arange(n)[others][k[1]]),
                           min_horizontal_distance_at_s=float(t[after][k[0]]),
                           min_distance_3d_m=float(np.where(alive, full, np.inf).min()))
                overlap = alive & (h < pair_thresholds(footprint_radius_m,
                                                       np.full(n - 1, a), np.arange(n)[others]))
                row["vertical_overlap_time_s"] = float(overlap.any(axis=1).sum() * dt_s)
        if "downwash_impulse_Ns" in log:
            row["downwash_impulse_Ns"] = float(
                0.0 - log["downwash_impulse_Ns"][after, a, 2].sum())
        out.append(row)
    return out


#: An agent is stalled at t when its centre has moved (net, 3D) less than STALL_FRACTION of
#: what the field's speed v_r would carry it over the STALL_WINDOW_S before t (0.25 m at the
#: packaged scenarios' 0.1 m/s): an agent that follows the field, even at a third of its
#: speed, is never stalled; one held in a jam or a deadlock for 10 s is.
STALL_WINDOW_S = 10.0
STALL_FRACTION = 0.25


def stalls(positions_m: np.ndarray, dt_s: float, speed_mps: float,
           flying: np.ndarray | None = None) -> dict:
    """Deadlocks: ``stalled_agents``, the agents stalled at some tick, i.e. that made less
    than STALL_FRACTION × ``speed_mps`` × STALL_WINDOW_S of headway in some window; and
    ``stall_time_max_s``, the longest stall: the longest stretch of time covered by one
    agent's consecutive stalled windows (0 if none; a pause of P s at the field's speed
    gives P + 5 s, the windows reaching into the flight on each side). Both None for a run
    shorter than one window. Positions (T, n, 3) m; ``flying`` (T, n): only windows whose two
    ends are flying count (a crashed drone is not stalled)."""
    ticks, n = positions_m.shape[:2]
    w = round(STALL_WINDOW_S / dt_s)
    if ticks <= w or n == 0:  # no whole window: nothing can be said
        return {"stalled_agents": None, "stall_time_max_s": None}
    moved = np.linalg.norm(positions_m[w:] - positions_m[:-w], axis=-1)
    stalled = moved < STALL_FRACTION * speed_mps * STALL_WINDOW_S  # (T - w, n): at its end
    if flying is not None:
        stalled &= flying[w:] & flying[:-w]
    edges = np.diff(np.pad(stalled, ((1, 1), (0, 0))).astype(np.int8), axis=0).T  # (n, ·)
    _, start = np.nonzero(edges == 1)                         # runs in order, agent by agent
    _, end = np.nonzero(edges == -1)
    longest = int((end - start).max()) if len(start) else 0
    return {"stalled_agents": int(stalled.any(axis=0).sum()),
            "stall_time_max_s": float((longest - 1 + w) * dt_s) if longest else 0.0}


#: An agent's progress stalls at t when its closest point on the curve has advanced (net arc
#: length, either way) less than PROGRESS_FRACTION of what the field's speed v_r would carry it
#: over the PROGRESS_WINDOW_S around t (5 cm in 2 s at 0.1 m/s): a quarter of the speed the
#: field asks for, over a window short enough to see a pause of a few seconds.
PROGRESS_WINDOW_S = 2.0
PROGRESS_FRACTION = 0.25


def progress_stall(curve_point_m: np.ndarray, s_star_rad: np.ndarray, dt_s: float,
                   speed_mps: float, flying: np.ndarray | None = None) -> dict:
    """``progress_stall_max_s``, the longest stall along the curve: the longest stretch of
    time covered by one agent's consecutive windows of PROGRESS_WINDOW_S in which its closest
    curve point advanced less than PROGRESS_FRACTION × ``speed_mps`` × the window (0 if none;
    None for a run shorter than one window). Progress is the arc length the closest point
    (``curve_point_m`` (T, n, 3) m) sweeps, tick by tick, signed by the way its parameter
    (``s_star_rad`` (T, n), period 2π) moves, so a drone that rocks back and forth makes none.
    ``flying`` (T, n): only windows whose two ends are flying count."""
    ticks, n = curve_point_m.shape[:2]
    w = round(PROGRESS_WINDOW_S / dt_s)
    if ticks <= w or n == 0:
        return {"progress_stall_max_s": None}
    ds = np.angle(np.exp(1j * np.diff(s_star_rad, axis=0)))     # wrapped to (−π, π]
    step = np.linalg.norm(np.diff(curve_point_m, axis=0), axis=-1) * np.sign(ds)
    arc = np.concatenate([np.zeros((1, n)), np.cumsum(step, axis=0)])
    slow = np.abs(arc[w:] - arc[:-w]) < PROGRESS_FRACTION * speed_mps * PROGRESS_WINDOW_S
    if flying is not None:
        slow &= flying[w:] & flying[:-w]
    edges = np.diff(np.pad(slow, ((1, 1), (0, 0))).astype(np.int8), axis=0).T
    _, start = np.nonzero(edges == 1)
    _, end = np.nonzero(edges == -1)
    longest = int((end - start).max()) if len(start) else 0
    return {"progress_stall_max_s": float((longest - 1 + w) * dt_s) if longest else 0.0}


#: Times of a whole number of control ticks are kept to this many decimals of a second (1 ns),
#: so that 100 ticks of 0.1 s are 10.0 s, not the 10.000000000000002 s of floating point.
TIME_DECIMALS = 9


def ticks_duration_s(ticks: int, dt_s: float) -> float:
    """The simulated time of ``ticks`` control ticks of ``dt_s``, s (to :data:`TIME_DECIMALS`)."""
    return round(ticks * dt_s, TIME_DECIMALS)


def summarise(log: dict, footprint_radius_m, dt_s: float,
              exclude_crashed: bool = False,
              wake_regions: wake_band.WakeRegions | None = None,
              reference_speed_mps: float | None = None) -> dict:
    """All metrics of a run from its log (see ``log.TrajectoryLog.arrays`` for the keys).
    ``footprint_radius_m``: one number, or (n,) one per agent (mixed airframes: a pair
    overlaps below the sum of its two radii).

    ``exclude_crashed`` (the run loop sets it for a scenario with ``[[faults]]``): a drone
    that crashes (:func:`crashed_mask`) leaves the pair metrics and the path-following
    statistics from then on, and the worst sinking under downwash (its per-drone figure
    stays, and includes its fall if it was hit while falling), and the
    crashes are listed under ``crashed`` (empty list: none). Without it the metrics are
    those of every drone wherever it is, as before faults existed (a drone the downwash
    knocks to the ground still counts).

    ``wake_regions`` (the fleet's, bullet_swarm/sim/wake_band.py): adds the wake-band time
    (``wake_band_time_s``, ``wake_band_pair_time_s``); ``reference_speed_mps`` (the field's
    v_r): adds the deadlocks (:func:`stalls`) and the stalls along the curve
    (:func:`progress_stall`)."""
    pos = log["positions_m"]
    t = log["t_s"]
    out: dict = {"duration_s": ticks_duration_s(len(t), dt_s),
                 "ticks": len(t), "agents": int(pos.shape[1])}
    jam = None
    scene, flying = pos, None
    if exclude_crashed:
        crashed = crashed_mask(pos)
        out["crashed"] = crashes(t, crashed)
        if crashed.any():
            scene, flying = without_crashed(pos, crashed), ~crashed
    if pos.shape[1] > 1 and len(t):
        pairs_out, jam = pair_metrics(t, scene, footprint_radius_m, dt_s)
        out.update(pairs_out)
        if wake_regions is not None:
            out.update(wake_band.wake_band_metrics(
                scene, wake_regions, dt_s, dense=all_pairs_at_once(*scene.shape[:2])))
    if reference_speed_mps is not None:
        out.update(stalls(pos, dt_s, reference_speed_mps, flying))
        if "s_star_rad" in log:
            out.update(progress_stall(log["curve_point_m"], log["s_star_rad"], dt_s,
                                      reference_speed_mps, flying))
    out.update(path_following(t, log["curve_distance_m"], flying))
    # both altitude losses are measured against the same reference: followed once
    ref = reference_height_m(t, pos, log["curve_point_m"]) if len(t) else None
    if len(t):
        out.update(altitude_loss(t, pos, log["curve_point_m"], log["curve_distance_m"],
                                 flying, reference_m=ref))
    if jam is not None:
        free = jam_free(t, jam, dt_s)
        if flying is not None:
            free = free & flying
        d = log["curve_distance_m"][free]
        # before JAM_RECOVERY_S no agent can be free: a run that ends by then has no figure
        out["free_fraction"] = float(free.mean()) if (t >= JAM_RECOVERY_S).any() else None
        out["path_error_free_p95_m"] = float(np.percentile(d, 95)) if d.size else None
    if "downwash_impulse_Ns" in log and len(t):
        out.update(downwash(t, pos, log["curve_point_m"], log["downwash_impulse_Ns"],
                            log["downwash_hits"], dt_s, reference_m=ref))
        if flying is not None:  # a crashed drone's fall is not a sinking under downwash
            kept = [x for x, down in zip(out["downwash_altitude_loss_per_drone_m"],
                                         np.asarray(crashed.any(axis=0))) if not down]
            out["downwash_altitude_loss_max_m"] = max(kept, default=0.0)
    st = log["mpc_time_s"][np.isfinite(log["mpc_time_s"])]  # per tick, all agents' solves
    out.update({
        "mpc_time_median_s": float(np.median(st)) if st.size else None,
        "mpc_time_p99_s": float(np.percentile(st, 99)) if st.size else None,
        "mpc_time_max_s": float(st.max()) if st.size else None,
        "slack_activations": int((log["slack_mps"] > SLACK_ACTIVE_MPS).sum()),
        "solver_failures": int((~log["solver_ok"]).sum()),
    })
    return out
