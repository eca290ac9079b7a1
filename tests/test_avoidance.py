"""Neighbour selection, the swarm-wide ORCA rows, and the right-hand rule."""

import numpy as np
import pytest

from bullet_swarm import registry
from bullet_swarm.config import AvoidanceConfig
from bullet_swarm.method.avoidance import right_hand_bias, select_neighbours, swarm_rows
from bullet_swarm.method.orca import horizon_halfplanes


def test_neighbours_are_nearest_within_radius_and_horizontal_for_2d():
    p = np.array([[0, 0, 1.0], [0.3, 0, 3.0], [0.5, 0, 1.0], [5.0, 0, 1.0]])
    config = AvoidanceConfig(max_neighbours=2, neighbour_radius_m=2)
    nb2 = select_neighbours(p, config, dims=2)
    nb3 = select_neighbours(p, config, dims=3)
    assert nb2[0].tolist() == [1, 2]  # 2D: agent 1, 2 m higher, is the nearest cylinder
    assert nb3[0].tolist() == [2, -1]  # 3D: agent 1 is 2.02 m away, outside the radius
    assert nb2[3].tolist() == [-1, -1]
    assert (select_neighbours(p, config, dims=0) == -1).all()
    rows = registry.AVOIDANCE.get("none").rows(p, np.zeros_like(p), config, 0.1, 10, 0.05)
    assert rows.offsets.shape == (4, 10, 0) and not rows.neighbours.any()


@pytest.mark.parametrize("method", ["orca2d", "orca3d"])
def test_swarm_rows_equal_per_agent_horizon_rows(method):
    rng = np.random.default_rng(0)
    p = rng.uniform([-1, -1, 0.5], [1, 1, 2.5], (6, 3))
    v = rng.normal(0, 0.2, (6, 3))
    p[1] = p[0] + [0.05, 0.0, 0.3]    # overlapping as cylinders (0.05 m apart), not as spheres
    p[3], v[3] = p[2], v[2]           # coincident, same velocity: the degenerate case
    config = AvoidanceConfig(method=method, max_neighbours=4, neighbour_radius_m=1.2)
    orca = registry.AVOIDANCE.get(method)
    nbrs = orca.neighbours(p, config)
    normals, offsets = swarm_rows(p, v, nbrs, config, 0.1, orca.dims, 10, 0.05)
    rows = orca.rows(p, v, config, 0.1, 10, 0.05)  # the method's interface: the same rows
    np.testing.assert_array_equal(rows.offsets, offsets)
    assert rows.neighbours.tolist() == (nbrs >= 0).sum(axis=1).tolist()
    for i, nb in enumerate(nbrs):
        nb = nb[nb >= 0]
        ref_n, ref_o = horizon_halfplanes(p[i], v[i], 0.1, p[nb], v[nb], 0.1, 0.5, 0.05, 10,
                                          orca.dims)
        np.testing.assert_allclose(normals[i, :, :len(nb)], ref_n, atol=1e-12)
        np.testing.assert_allclose(offsets[i, :, :len(nb)], ref_o, atol=1e-12)
        assert np.all(np.isnan(offsets[i, :, len(nb):]))


def test_right_hand_rule_sends_head_on_agents_to_opposite_sides():
    # Agent 0 heads +x, agent 1 heads −x, 0.3 m apart: they must sidestep to −y and +y.
    p = np.array([[0.0, 0.0, 1.0], [0.3, 0.0, 2.0]])
    tangent = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    on = AvoidanceConfig(right_hand_mps=0.1, right_hand_range_m=0.5)
    b = right_hand_bias(p, tangent, on, dims=2)
    assert b[0, 1] < 0 < b[1, 1]
    np.testing.assert_allclose(np.abs(b[:, 1]), 0.1 * (1 - 0.3 / 0.5))
    assert np.all(b[:, [0, 2]] == 0)
    # Behind, out of range, vertical heading, or rule off: no bias.
    off = AvoidanceConfig(right_hand_mps=0.0)
    assert not right_hand_bias(p, tangent, off, dims=2).any()
    assert not right_hand_bias(p, tangent, on, dims=0).any()  # no avoidance, no rule
    assert not right_hand_bias(p, -tangent, on, dims=2).any()
    vertical = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    assert not right_hand_bias(p, vertical, on, dims=2).any()


@pytest.mark.parametrize("dims", [2, 3])
def test_neighbours_equal_the_brute_force_ties_included(dims):
    """The k-d tree's choice equals the full distance matrix's, on random layouts and on a
    lattice where many neighbours are exactly equally far (ties go to the lower index)."""
    from bullet_swarm.method.neighbours import (nearest_within, nearest_within_brute_force,
                                                nearest_within_tree)
    rng = np.random.default_rng(dims)
    for trial in range(200):
        n, k, r = int(rng.integers(1, 80)), int(rng.integers(1, 9)), float(rng.uniform(0.1, 3))
        p = (rng.integers(0, 4, (n, dims)) * 0.5 if trial % 2 else rng.uniform(0, 3, (n, dims)))
        want = nearest_within_brute_force(p, k, r)
        np.testing.assert_array_equal(nearest_within_tree(p, k, r), want)
        np.testing.assert_array_equal(nearest_within(p, k, r), want)  # either side of the size
    # the check bites: the k-d tree's raw order (no tie rule) differs on the lattice
    lattice = (np.indices((5, 5)).reshape(2, -1).T * 0.5).astype(float)
    tied = nearest_within_brute_force(lattice, 4, 0.6)
    assert (tied[12] == [7, 11, 13, 17]).all()  # the centre's four equidistant neighbours


def test_right_hand_rule_from_close_pairs_equals_the_all_pairs_rule():
    """The rule looks only at pairs within its range (k-d tree): the same bias as weighing
    every pair, for a crowded random swarm."""
    rng = np.random.default_rng(5)
    p = rng.uniform(0, 2, (60, 3))
    tangent = rng.normal(size=(60, 3))
    config = AvoidanceConfig(right_hand_mps=0.1, right_hand_range_m=0.5)
    got = right_hand_bias(p, tangent, config, dims=2)
    # all pairs, as the rule is written
    heading = tangent[:, :2] / np.linalg.norm(tangent[:, :2], axis=1)[:, None]
    rel = p[None, :, :2] - p[:, None, :2]
    dist = np.linalg.norm(rel, axis=-1)
    ahead = (rel * heading[:, None, :]).sum(-1) > 0
    w = np.where(ahead & (dist < 0.5), 1 - dist / 0.5, 0.0)
    np.fill_diagonal(w, 0.0)
    norm = np.linalg.norm(tangent[:, :2], axis=1)
    strength = 0.1 * w.max(axis=1) * np.clip(norm / 0.3, 0, 1)
    want = np.column_stack([strength * heading[:, 1], -strength * heading[:, 0],
                            np.zeros(60)])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
    assert np.count_nonzero(got[:, 0]) > 20  # crowded: most agents have someone ahead


def test_right_hand_rule_of_few_agents_from_every_pair_equals_the_trees(monkeypatch):
    """Below BRUTE_FORCE_BELOW agents the rule weighs every pair instead of the k-d tree's
    close pairs: the same bias bit for bit (the same distances, the same pairs), on crowded
    swarms where most agents have someone ahead."""
    from bullet_swarm.method import avoidance
    rng = np.random.default_rng(6)
    config = AvoidanceConfig(right_hand_mps=0.1, right_hand_range_m=0.5)
    for n in (2, 8, 30):
        p = rng.uniform(0, 0.2 * np.sqrt(n), (n, 3))
        tangent = rng.normal(size=(n, 3))
        every_pair = right_hand_bias(p, tangent, config, dims=2)
        monkeypatch.setattr(avoidance, "BRUTE_FORCE_BELOW", 0)  # the tree's path
        tree = right_hand_bias(p, tangent, config, dims=2)
        monkeypatch.undo()
        np.testing.assert_array_equal(every_pair, tree)
        assert np.count_nonzero(every_pair[:, 0]) >= n // 3


def test_the_head_on_priority_makes_3d_orca_step_aside_of_a_stack():
    # a stack on one vertical, closing: with head_on = "priority" the higher index steps away
    # horizontally at the full yielding speed inside the bodies' clearance (2 x 0.15 m), less
    # beyond it, nothing beyond twice it or when parting; the lower index keeps its path
    orca3d = registry.AVOIDANCE.get("orca3d")
    on = AvoidanceConfig(method="orca3d", head_on="priority")
    p = np.array([[1.0, 0.0, 1.85], [1.07, 0.0, 1.55]])
    v = np.array([[0.0, 0.0, -0.05], [0.0, 0.0, 0.05]])
    b = orca3d.reference_bias(p, v, on, 0.15)
    assert np.all(b[0] == 0.0) and b[1, 2] == 0.0
    np.testing.assert_allclose(b[1, :2], [on.yield_mps, 0.0], atol=1e-12)  # away: +x
    def moved(dx, dz):
        return p + np.array([[0.0, 0.0, 0.0], [dx, 0.0, dz]])

    aside = moved(0.38, -0.2)                 # 0.45 m apart horizontally, 0.5 m in height
    assert 0.0 < orca3d.reference_bias(aside, v, on, 0.15)[1, 0] < on.yield_mps
    for beyond in (moved(0.6, -0.2), moved(0.0, -0.4), moved(0.38, 0.1)):
        # beyond the reach (twice the clearance) horizontally or in height, or level
        assert not orca3d.reference_bias(beyond, v, on, 0.15).any()
    assert not orca3d.reference_bias(p, -v, on, 0.15).any()
    # off (the default, the paper's baseline), and 2D ORCA: no bias
    assert orca3d.reference_bias(p, v, AvoidanceConfig(method="orca3d"), 0.15) is None
    assert registry.AVOIDANCE.get("orca2d").reference_bias(p, v, on, 0.15) is None


def test_a_deeper_yield_acts_on_stacks_closing_vertically_only():
    # avoidance.yield_depth_m: a stack 1.5 m apart in height, closing vertically, yields
    # (it does not at the spheres' reach, 0.6 m); the same pair closing horizontally (two
    # drones crossing at different heights) does not, nor one beyond the depth, nor one
    # beyond the bodies' clearance (2 x 0.15 m) horizontally
    orca3d = registry.AVOIDANCE.get("orca3d")
    deep = AvoidanceConfig(method="orca3d", head_on="priority", yield_depth_m=2.0)
    p = np.array([[1.0, 0.0, 2.6], [1.07, 0.0, 1.1]])
    vertical = np.array([[0.0, 0.0, -0.05], [0.0, 0.0, 0.05]])
    level = np.array([[0.05, 0.0, 0.0], [-0.05, 0.0, 0.0]])
    b = orca3d.reference_bias(p, vertical, deep, 0.15)
    assert np.all(b[0] == 0.0)
    np.testing.assert_allclose(b[1, :2], [deep.yield_mps, 0.0], atol=1e-12)
    shallow = AvoidanceConfig(method="orca3d", head_on="priority")
    assert not orca3d.reference_bias(p, vertical, shallow, 0.15).any()
    assert not orca3d.reference_bias(p, level, deep, 0.15).any()
    far = p + np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -0.6]])      # 2.1 m apart in height
    assert not orca3d.reference_bias(far, vertical, deep, 0.15).any()
    aside = p + np.array([[0.0, 0.0, 0.0], [0.33, 0.0, 0.0]])    # 0.4 m apart horizontally
    assert not orca3d.reference_bias(aside, vertical, deep, 0.15).any()


def test_the_head_on_prioritys_sidestep_holds_its_direction_and_lasts_until_clear():
    """The two parts of the sidestep that completes (bullet_swarm/method/head_on.py). A stack
    closing vertically, with the horizontal jitter of flight in the closing velocity: the
    yield goes straight away (+x) in every draw, where the part of "away" across the jitter
    (the rule before) turns from draw to draw. A pair at rest in contact, tilted 50 degrees
    from the vertical (farther apart horizontally than in height, not closing): it still
    yields, until its bodies clear; the same pair level, or parting, or out of contact, not."""
    orca3d = registry.AVOIDANCE.get("orca3d")
    on = AvoidanceConfig(method="orca3d", head_on="priority")
    p = np.array([[1.0, 0.0, 1.85], [1.07, 0.0, 1.45]])          # 0.41 m apart: no contact
    rng = np.random.default_rng(3)
    old = []
    for _ in range(20):
        v = np.array([[0.0, 0.0, -0.08], [0.0, 0.0, 0.08]])
        v[:, :2] += rng.normal(0.0, 0.02, (2, 2))
        b = orca3d.reference_bias(p, v, on, 0.15)
        np.testing.assert_allclose(b[1], [on.yield_mps, 0.0, 0.0], atol=1e-12)
        away, wh = p[1, :2] - p[0, :2], (v[1] - v[0])[:2]
        across = away - (away @ wh) / (wh @ wh) * wh      # the rule before, as it was written
        old.append(np.degrees(np.arctan2(across[1], across[0])))
    assert np.ptp(old) > 120.0, np.ptp(old)            # ... turned with the jitter
    rest = np.zeros((2, 3))
    tilt = np.radians(50.0)
    def pair(angle, dist=0.3):
        return np.array([[1.0, 0.0, 1.8],
                         [1.0 + dist * np.sin(angle), 0.0, 1.8 - dist * np.cos(angle)]])
    b = orca3d.reference_bias(pair(tilt), rest, on, 0.15)
    np.testing.assert_allclose(b[1], [on.yield_mps, 0.0, 0.0], atol=1e-12)
    assert not b[0].any()
    parting = np.array([[0.0, 0.0, 0.1], [0.0, 0.0, -0.1]])   # at v_r, as after a pass
    for still in (orca3d.reference_bias(pair(np.radians(85.0)), rest, on, 0.15),   # level
                  orca3d.reference_bias(pair(tilt, 0.36), rest, on, 0.15),         # apart
                  orca3d.reference_bias(pair(tilt), parting, on, 0.15)):           # passed
        assert not still.any(), still
    # a pair farther apart horizontally than in height, closing more vertically (wake's
    # meeting at the top of downwash_pair's loop): across, as before, not straight away,
    # which would send the yielder back along its path
    from bullet_swarm.method import head_on
    from bullet_swarm.method.avoidance import NeighbourView

    near = np.array([[0.56, 0.0, 2.32], [0.89, 0.0, 2.22]])
    v = np.array([[0.05, 0.0, -0.05], [-0.03, 0.0, 0.05]])
    b = head_on.yield_bias(near, v, np.full((2, 2), 0.9), np.full((2, 2), 2.0), on.yield_mps,
                           NeighbourView.of_true_state(near, v), full_m=0.3)
    assert abs(b[1, 0]) < 1e-12 and abs(b[1, 1]) > 0.5 * on.yield_mps, b


def _standoff_pass_s(seed: int, seconds: float = 12.0) -> float | None:
    """downwash_pair's meeting, synthetic: the two drones stacked on the curve's vertical
    (x = 1 m), 0.49 m apart in height and 3 cm horizontally, closing at v_r, each flown by the
    scenario's MPC with 3D ORCA and the head-on priority as an exact double integrator,
    the controllers measuring the velocities with 1 cm/s of horizontal jitter (seeded).
    Returns the time (s) at which the lower drone is no longer below the upper, None if it
    never passes within ``seconds``."""
    import bullet_swarm as bs

    sc = bs.load("downwash_pair", {"avoidance.method": "orca3d", "avoidance.head_on": "priority"})
    ctl = bs.SwarmController(sc)
    rng = np.random.default_rng(seed)
    p = np.array([[1.0, 0.0, 1.95], [1.03, 0.0, 1.45]])
    v = np.array([[0.0, 0.0, -0.1], [0.0, 0.0, 0.1]])
    dt = sc.mpc.T_s
    for k in range(round(seconds / dt)):
        jitter = np.zeros((2, 3))
        jitter[:, :2] = rng.normal(0.0, 0.01, (2, 2))
        u = ctl.step(k * dt, p, v + jitter).commands_mps2
        p, v = p + v * dt + 0.5 * u * dt ** 2, v + u * dt
        if p[1, 2] > p[0, 2]:
            return (k + 1) * dt
    return None


def test_the_head_on_priority_completes_the_sidestep_of_a_stack(monkeypatch):
    """The stack's standoff of downwash_pair (docs/method.md §3.6, "3D ORCA's stack"), on the
    real MPC and rows without the simulator: with the sidestep that completes the pair
    passes within 7 s (4.5-4.7 s measured, seeds 0-3). The rule before it (the yield across the
    jitter, ended by the 45-degree line and by the rows stopping the closing: both parts
    undone here) is the baseline that must fail: the pair comes to rest in contact, tilted
    about 40 degrees, the field presses it back towards the stack, and it has not passed in
    12 s."""
    from bullet_swarm.method import head_on

    for seed in (0, 1):
        t = _standoff_pass_s(seed)
        assert t is not None and t < 7.0, t
    monkeypatch.setattr(head_on, "CONTACT_MARGIN", -1.0)     # no pair is ever in contact
    monkeypatch.setattr(head_on, "LEVEL_CLOSING", np.inf)    # every meeting level
    for seed in (0, 1):
        assert _standoff_pass_s(seed) is None


def test_the_head_on_priority_ends_3d_orcas_standstill_on_downwash_pair():
    """downwash_pair flown with 3D ORCA: the two drones meet on the curve's vertical, stack
    0.3 m apart (the spheres' contact) and stand still there to the end of the run (the
    baseline that must fail: the longest stall along the curve 13.6 s in 24 s, from 10.4 s
    on). Without particles, so that no push breaks the symmetry (with them the paper's loop
    is knocked out of it, 5-9 s; the firmware loop with the feed-forward rejects the push and
    stands still for 19.6 s of 30). With the head-on priority the upper index steps aside and
    the pair passes: under 10 s (no stall at all measured; 7.9 s with the rule's first
    form, before its sidestep completed)."""
    import bullet_swarm as bs

    base = bs.load("downwash_pair", {"avoidance.method": "orca3d", "duration_s": 24.0,
                                     "downwash.enabled": False})
    old = bs.simulate(base, progress=False).summary
    new = bs.simulate(base.with_overrides({"avoidance.head_on": "priority"}),
                      progress=False).summary
    key = "progress_stall_max_s"
    assert new[key] < 10.0 < old[key], (new[key], old[key])
    assert new["vertical_overlap_time_s"] < old["vertical_overlap_time_s"]


def test_length_gives_the_norms_of_the_numpy_norm():
    """rotations.length, which the neighbour search and the right-hand rule use in place of
    np.linalg.norm, gives its numbers: the same reduction and square root, on vectors of 2
    and 3 components, stacked in 1 to 3 leading axes, with zeros, tiny and huge values."""
    from bullet_swarm.rotations import length
    rng = np.random.default_rng(3)
    for shape in ((7, 2), (5, 3), (4, 6, 2), (2, 3, 4, 3)):
        v = rng.normal(0.0, 1.0, shape) * 10.0 ** rng.integers(-150, 150, shape)
        v[0] = 0.0
        np.testing.assert_array_equal(length(v), np.linalg.norm(v, axis=-1))
