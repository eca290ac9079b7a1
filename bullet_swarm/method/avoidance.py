"""Avoidance methods: which neighbours each agent avoids, and the velocity rows its MPC gets.

This module owns the interface of an avoidance method (:class:`AvoidanceMethod`: its rows
n·v(k) ≥ o on the first ``dims`` velocity axes at every horizon step, for all agents at once)
and the built-in methods, registered in :data:`bullet_swarm.registry.AVOIDANCE`: ``orca2d``
(horizontal cylinders, the paper's method), ``orca3d`` (spheres, the baseline) and ``none``.
For ORCA it owns the neighbour selection (nearest within a radius, measured horizontally for
the 2D method since its cylinders are infinitely tall) and the packing of the half-planes into
fixed-size arrays. It works on the measured state of all agents at one tick (every agent sees
the same snapshot: distributed MPC with broadcast states, as in the paper; docs/method.md §3),
or, when the scenario's sensing, messages or faults are on, on what each agent knows of the
others (:class:`NeighbourView`, built by bullet_swarm/sense; docs/method.md §8.8). Radii are
one number or one per agent (a pair's radius r_i + r_j, plus the view's growth).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from bullet_swarm import compiled
from bullet_swarm.method import head_on
from bullet_swarm.config import AvoidanceConfig
from bullet_swarm.method.neighbours import BRUTE_FORCE_BELOW, nearest_within, pairs_within
from bullet_swarm.method.orca import RECIPROCAL_SHARE, halfplane_sx
from bullet_swarm.rotations import length


@dataclass(frozen=True)
class AvoidanceRows:
    """One tick's rows n·v(k) ≥ o of every agent, k = 1..N.

    normals (n, N, M, dims) and offsets (n, N, M), m/s, with M ≤ ``avoidance.max_neighbours``
    slots per step; an empty slot has offset NaN (the MPC drops it). neighbours (n,) counts
    the neighbours each agent avoids (logged)."""

    normals: np.ndarray
    offsets: np.ndarray
    neighbours: np.ndarray


@dataclass(frozen=True)
class NeighbourView:
    """What each agent knows of the others when it does not see the true state (the sensing
    and communication layer, bullet_swarm.sense, builds it; docs/method.md "Sensing"): plain
    data, one row per receiving agent i and one column per other agent j.

    positions_m (n, n, 3) and velocities_mps (n, n, 3): agent j as agent i believes it now
    (its last message extrapolated at constant velocity); ``known`` (n, n) bool: i has a
    message of j it still trusts (the diagonal is False); ``age_s`` (n, n): how old that
    message is, s (inf where unknown); ``inflation_m`` (n, n): what i adds to the pair's
    radius r_i + r_j for its uncertainty about j (m, >= 0); ``responsibility`` (n, n): the
    share λ of the avoidance i takes towards j (0.5 reciprocal, 1 full, for a neighbour
    i has detected as non-responsive)."""

    positions_m: np.ndarray
    velocities_mps: np.ndarray
    known: np.ndarray
    age_s: np.ndarray
    inflation_m: np.ndarray
    responsibility: np.ndarray

    @classmethod
    def of_true_state(cls, positions_m: np.ndarray,
                      velocities_mps: np.ndarray) -> NeighbourView:
        """The view of agents that all see the true state (no layer): every other agent
        known, where it is, with no age, no inflation and the reciprocal share. The (n, n)
        arrays are read-only broadcast views (no copy): row i's entry j is agent j's own."""
        p = np.asarray(positions_m, dtype=float)
        v = np.asarray(velocities_mps, dtype=float)
        n = len(p)
        return cls(np.broadcast_to(p, (n, n, 3)), np.broadcast_to(v, (n, n, 3)), _others(n),
                   np.broadcast_to(0.0, (n, n)), np.broadcast_to(0.0, (n, n)),
                   np.broadcast_to(RECIPROCAL_SHARE, (n, n)))


@lru_cache(maxsize=4)
def _others(n: int) -> np.ndarray:
    """(n, n) True but on the diagonal, read-only (made once per n: a view hands it out)."""
    known = ~np.eye(n, dtype=bool)
    known.flags.writeable = False
    return known


class AvoidanceMethod:
    """What an avoidance method offers the run loop. Subclass it (its defaults give
    :meth:`for_scenario` and :meth:`reference_bias`; an object of another class needs all
    four members) and register it with :func:`bullet_swarm.register_avoidance`.

    ``dims``: the velocity axes the rows constrain, 2 (v_x, v_y) or 3 (v_x, v_y, v_z), or 0
    for a method without rows. ``uses_views``: the method's :meth:`rows` takes the keyword
    ``view`` (a :class:`NeighbourView`); the run loop passes it only when the scenario's
    sensing, communication or faults are on, and refuses a method without it then."""

    dims: int = 0
    uses_views: bool = False

    def for_scenario(self, sc) -> AvoidanceMethod:
        """The method as one run uses it: the run loop calls this once, before the first
        tick, with the scenario (bullet_swarm.scenario.Scenario), so that a method whose
        rows depend on the fleet (its airframes, its jet: ``wake``) can bind them. The
        default returns the method itself."""
        return self

    def reference_bias(self, positions_m: np.ndarray, velocities_mps: np.ndarray,
                       config: AvoidanceConfig, radius_m: float | np.ndarray,
                       view: NeighbourView | None = None) -> np.ndarray | None:
        """A velocity (n, 3) m/s the method adds to every agent's reference this tick (as the
        right-hand rule does: the rows are not changed), or None for none (the default; the
        ``wake`` and ``orca3d`` methods' head-on priority uses it). Same arguments as
        :meth:`rows`."""
        return None

    def rows(self, positions_m: np.ndarray, velocities_mps: np.ndarray,
             config: AvoidanceConfig, radius_m: float | np.ndarray, horizon: int,
             dt_s: float) -> AvoidanceRows:
        """The rows of every agent for this tick, from the measured positions (n, 3) m and
        velocities (n, 3) m/s, the ``[avoidance]`` section, the agents' radii (m: one
        number for all, or an (n,) array of per-agent radii r_i; a pair's radius is
        r_i + r_j), and the MPC's horizon N and sample time T_s (s). A method with
        ``uses_views`` also takes ``view=``: the neighbours as each agent knows them
        (:class:`NeighbourView`, or None for the true state)."""
        raise NotImplementedError


class NoAvoidance(AvoidanceMethod):
    """``none``: no rows; the agents only follow the field."""

    dims = 0
    uses_views = True

    def rows(self, positions_m, velocities_mps, config, radius_m, horizon, dt_s, view=None):
        n = len(positions_m)
        return AvoidanceRows(np.zeros((n, horizon, 0, 1)), np.zeros((n, horizon, 0)),
                             np.zeros(n, dtype=int))


class Orca(AvoidanceMethod):
    """ORCA on the first ``dims`` axes: 2, the paper's infinitely tall cylinders (no agent
    above another); 3, spheres (the baseline, which lets agents stack). Neighbours are
    propagated at constant velocity over the horizon (docs/method.md §3)."""

    uses_views = True

    def __init__(self, dims: int) -> None:
        if dims not in (2, 3):
            raise ValueError(f"ORCA works on 2 or 3 velocity axes, not {dims}")
        self.dims = dims

    def neighbours(self, p_m: np.ndarray, config: AvoidanceConfig) -> np.ndarray:
        """See :func:`select_neighbours`."""
        return select_neighbours(p_m, config, self.dims)

    def rows(self, positions_m, velocities_mps, config, radius_m, horizon, dt_s, view=None):
        # the neighbours from a k-d tree on the true state, or among those each agent knows
        if view is None:
            nbrs = self.neighbours(positions_m, config)
            normals, offsets = swarm_rows(positions_m, velocities_mps, nbrs, config, radius_m,
                                          self.dims, horizon, dt_s)
        else:
            nbrs = view_neighbours(positions_m, view, config, self.dims)
            normals, offsets = view_rows(positions_m, velocities_mps, nbrs, view, config,
                                         radius_m, self.dims, horizon, dt_s)
        return AvoidanceRows(normals, offsets, (nbrs >= 0).sum(axis=1))

    def reference_bias(self, positions_m, velocities_mps, config, radius_m, view=None):
        """3D ORCA with ``avoidance.head_on = "priority"``: the yielding drone of each
        stacked meeting steps aside (bullet_swarm/method/head_on.py), at ``yield_mps`` until
        the pair is r_i + r_j apart horizontally, fading to zero at twice that, for pairs
        within twice r_i + r_j in height and farther apart in height than horizontally, or
        in contact and not yet clear (head_on.yield_bias's ``stacked_only``).
        Spheres let a pair stack and close vertically; at rest their rows, normal to the line
        between them, forbid closing and never ask for a sidestep, and the field's pull back
        onto the curve holds them there (a stack on the paper's vertical, downwash_pair,
        stood still from 10 s to the run's end). Level meetings are left to the right-hand
        rule (§8.1): yielding in them too, the followers of crossing_16's queues stepped
        aside and stacked more. ``avoidance.yield_depth_m`` > 0: a stack closing vertically
        within r_i + r_j of one vertical meets from that far apart in height (the deeper
        start for a vertical approach, §3.6). 2D ORCA has none (no stacks)."""
        if self.dims != 3 or config.head_on != "priority":
            return None
        n = len(positions_m)
        r = pair_radii(radius_m, n)
        r = np.full(n, r) if np.ndim(r) == 0 else np.asarray(r, dtype=float)
        clear = r[:, None] + r[None, :]
        reach = HEAD_ON_REACH * clear
        if view is None:
            view = NeighbourView.of_true_state(positions_m, velocities_mps)
        return head_on.yield_bias(positions_m, velocities_mps, reach, reach, config.yield_mps,
                                  view, full_m=clear, stacked_only=True,
                                  vertical_depth_m=config.yield_depth_m)


#: 3D ORCA's head-on priority acts on pairs within this many times r_i + r_j, horizontally
#: and in height: a stack at the spheres' contact (|Δz| = r_i + r_j) is inside it, with room
#: for the yielding speed to fade after the bodies clear.
HEAD_ON_REACH = 2.0

ORCA_2D = Orca(2)
ORCA_3D = Orca(3)
NO_AVOIDANCE = NoAvoidance()


def select_neighbours(p_m: np.ndarray, config: AvoidanceConfig, dims: int) -> np.ndarray:
    """For each agent, the indices of its nearest neighbours within ``neighbour_radius_m``
    (on the first ``dims`` axes: horizontally for 2D ORCA's infinitely tall cylinders), at
    most ``max_neighbours``, nearest first: (n, max_neighbours) int, padded with −1.

    Ties in distance are broken by index, so the selection is deterministic
    (bullet_swarm.method.neighbours: a k-d tree, equal to the brute force).
    """
    n, m = p_m.shape[0], config.max_neighbours
    if dims == 0 or n < 2:
        return np.full((n, m), -1, dtype=np.int64)
    return nearest_within(p_m[:, :dims], m, config.neighbour_radius_m)


def view_neighbours(p_m: np.ndarray, view: NeighbourView, config: AvoidanceConfig,
                    dims: int) -> np.ndarray:
    """:func:`select_neighbours` on what each agent knows: for agent i, the agents j it has
    a message of (``view.known``), nearest first by the distance from its own position to
    where it believes j is (first ``dims`` axes), within ``neighbour_radius_m``, at most
    ``max_neighbours``, ties by index: (n, max_neighbours) int, padded with −1. Dense, O(n²)
    per tick, as the view itself."""
    n, m = p_m.shape[0], config.max_neighbours
    out = np.full((n, m), -1, dtype=np.int64)
    if dims == 0 or n < 2:
        return out
    gap = view.positions_m[..., :dims] - p_m[:, None, :dims]
    d = np.sqrt(np.einsum("ijk,ijk->ij", gap, gap))
    d = np.where(view.known & (d <= config.neighbour_radius_m), d, np.inf)
    order = np.argsort(d, axis=1, kind="stable")[:, :m]  # stable: ties by index
    k = order.shape[1]
    out[:, :k] = np.where(np.isfinite(np.take_along_axis(d, order, axis=1)), order, -1)
    return out


def pair_radii(radius_m, n: int) -> np.ndarray | float:
    """The agents' radii as given to :meth:`AvoidanceMethod.rows` checked: a number > 0, or
    an (n,) array of numbers > 0 (m). ValueError otherwise."""
    if np.ndim(radius_m) == 0:
        r = float(radius_m)
        if not r > 0.0:
            raise ValueError(f"radius_m must be > 0 m, got {radius_m!r}")
        return r
    radii = np.asarray(radius_m, dtype=float)
    if radii.shape != (n,) or not np.all(radii > 0.0):
        raise ValueError(f"radius_m must be a number or an ({n},) array of radii > 0 m, got "
                         f"shape {radii.shape}")
    return radii


def swarm_rows(p_m: np.ndarray, v_mps: np.ndarray, neighbours: np.ndarray,
               config: AvoidanceConfig, radius_m, dims: int, n_steps: int,
               dt_s: float):
    """ORCA rows of every agent over the horizon, in one call, from the true state.

    ``neighbours`` (n, max_neighbours) from :func:`select_neighbours` (−1: empty slot);
    ``radius_m`` one radius or (n,) per-agent radii (a pair's radius is r_i + r_j). For each
    agent i, slot j and step k = 1..N the half-plane is ``orca.horizon_halfplanes``'s
    (positions propagated at constant velocity), computed by the compiled
    ``orca.halfplane_sx`` (see :class:`_PairRows`). Returns normals (n, N, M, dims) and
    offsets (n, N, M) m/s; empty slots have offset NaN (the MPC drops those rows).

    The same rows as :func:`view_rows` with :meth:`NeighbourView.of_true_state`, without the
    view: each neighbour's own state, the pair's radius alone (no inflation) and the
    reciprocal share.
    """
    used = neighbours >= 0
    idx = np.where(used, neighbours, 0)
    return slot_rows(p_m, v_mps, p_m[idx], v_mps[idx], used,
                     _pair_radius(radius_m, len(p_m), idx), RECIPROCAL_SHARE, config, dims,
                     n_steps, dt_s)


def view_rows(p_m: np.ndarray, v_mps: np.ndarray, neighbours: np.ndarray,
              view: NeighbourView, config: AvoidanceConfig, radius_m, dims: int,
              n_steps: int, dt_s: float):
    """:func:`swarm_rows` from what each agent knows (:class:`NeighbourView`): agent i's
    neighbour j at the position and velocity i believes, the pair's radius r_i + r_j plus
    i's inflation for j, and i's share of responsibility towards j."""
    n = p_m.shape[0]
    used = neighbours >= 0
    idx = np.where(used, neighbours, 0)
    rows_i = np.arange(n)[:, None]
    base = _pair_radius(radius_m, n, idx)
    return slot_rows(p_m, v_mps, view.positions_m[rows_i, idx],
                     view.velocities_mps[rows_i, idx], used,
                     base + view.inflation_m[rows_i, idx], view.responsibility[rows_i, idx],
                     config, dims, n_steps, dt_s)


def _pair_radius(radius_m, n: int, idx: np.ndarray) -> np.ndarray:
    """r_i + r_j (m) of each agent i and the neighbour j = ``idx`` (n, M) in its slots."""
    r = pair_radii(radius_m, n)
    return np.full(idx.shape, 2.0 * r) if isinstance(r, float) else r[:, None] + r[idx]


#: Where an empty slot's stand-in neighbour sits, from the agent, m: far enough that its row
#: never binds (it is masked anyway).
_FAR_M = np.array([1e3, 0.0, 0.0])


def slot_rows(p_m: np.ndarray, v_mps: np.ndarray, pj: np.ndarray, vj: np.ndarray,
              used: np.ndarray, pair_radius_m, responsibility, config: AvoidanceConfig,
              dims: int, n_steps: int, dt_s: float):
    """The rows of every agent i against the neighbours in its slots: positions pj and
    velocities vj (n, M, 3) of the slots, ``used`` (n, M) bool, the pair radius (m) and the
    responsibility λ (a number or (n, M) each). Returns (normals, offsets) as
    :func:`swarm_rows`."""
    n, m, d = p_m.shape[0], config.max_neighbours, dims
    if d == 0 or n < 2:
        return np.zeros((n, n_steps, m, max(d, 1))), np.full((n, n_steps, m), np.nan)
    # Empty slots get a far, still stand-in so the geometry stays regular; masked below.
    pj = np.where(used[..., None], pj, p_m[:, None, :] + _FAR_M)
    vj = np.where(used[..., None], vj, 0.0)
    rows = _pair_rows(d, n_steps, n * m)
    # (the pairs' inputs written in place, each agent's row broadcast over its m slots)
    rows.args[0].reshape(n, m, 3)[:] = p_m[:, None, :]
    rows.args[1].reshape(n, m, 3)[:] = v_mps[:, None, :]
    rows.args[2][:] = pj.reshape(n * m, 3)
    rows.args[3][:] = vj.reshape(n * m, 3)
    rows.args[4].reshape(n, m)[:] = pair_radius_m
    rows.args[5].reshape(n, m)[:] = responsibility
    rows.args[6][0] = config.tau_s
    rows.args[7][0] = dt_s
    rows.evaluate()
    normals = rows.normals.reshape(n, m, n_steps, d).transpose(0, 2, 1, 3).copy()
    offsets = np.where(used[:, None, :],
                       rows.offsets.reshape(n, m, n_steps).transpose(0, 2, 1), np.nan)
    return normals, offsets



class _PairRows:
    """The compiled ORCA rows of ``pairs`` (agent, neighbour slot) pairs over the horizon.

    One pair: positions propagated at constant velocity to k = 1..N (orca.py,
    ``propagate_constant_velocity``), then ``halfplane_sx`` at each step on the first ``dims``
    axes. Mapped over the pairs, JIT-compiled (compiled.py) and bound to the arrays here:
    inputs p_i, v_i, p_j, v_j (pairs, 3), the pair's radius r_i + r_j (+ inflation) and
    responsibility λ (pairs,), then τ, T_s; outputs normals (pairs, N, dims) and offsets
    (pairs, N)."""

    def __init__(self, dims: int, n_steps: int, pairs: int) -> None:
        one = _pair_function(dims, n_steps)
        self.function = one.map(f"orca_rows_{dims}d_map", "serial", pairs, [6, 7], [])
        self.args = ([np.zeros((pairs, 3)) for _ in range(4)]
                     + [np.zeros(pairs) for _ in range(2)] + [np.zeros(1) for _ in range(2)])
        self.normals = np.zeros((pairs, n_steps, dims))
        self.offsets = np.zeros((pairs, n_steps))
        self.buffer, self.evaluate = compiled.bind(self.function, self.args,
                                                   (self.normals, self.offsets))


@lru_cache(maxsize=4)
def _pair_function(dims: int, n_steps: int) -> ca.Function:
    """One pair's rows over the horizon, compiled (~0.5 s on the first run, then cached on
    disk): 0.17 ms per tick for 8 agents, 7 slots and N = 10, against 0.66 ms for the same
    rows in numpy."""
    p_i, v_i, p_j, v_j = (ca.SX.sym(name, 3) for name in ("p_i", "v_i", "p_j", "v_j"))
    r, lam = ca.SX.sym("r"), ca.SX.sym("lam")
    tau, dt = ca.SX.sym("tau"), ca.SX.sym("dt")
    normals, offsets = [], []
    for k in range(1, n_steps + 1):
        lead = k * dt
        normal, offset = halfplane_sx((p_i + lead * v_i)[:dims], v_i[:dims],
                                      (p_j + lead * v_j)[:dims], v_j[:dims], r, tau, dt, lam)
        normals.append(normal)
        offsets.append(offset)
    return compiled.jit(ca.Function(f"orca_rows_{dims}d_pairwise",
                                    [p_i, v_i, p_j, v_j, r, lam, tau, dt],
                                    [ca.horzcat(*normals), ca.horzcat(*offsets)]),
                        opt_level=1)


@lru_cache(maxsize=8)
def _pair_rows(dims: int, n_steps: int, pairs: int) -> _PairRows:
    return _PairRows(dims, n_steps, pairs)


def right_hand_bias(p_m: np.ndarray, tangent: np.ndarray, config: AvoidanceConfig,
                    dims: int, view: NeighbourView | None = None) -> np.ndarray:
    """Lateral reference velocity (n, 3) m/s that makes agents keep to their right (ours).

    Why: with 2D ORCA, two agents that meet head-on in the horizontal projection (on the
    paper's curve, every agent on the upper half meets every agent on the lower half) brake to
    a standstill, and the vector field's pull back onto the curve then holds them in a stable
    symmetric deadlock: at rest, ORCA only forbids approaching and never asks for a sidestep.
    A traffic rule breaks the symmetry: each agent adds to its reference a horizontal velocity
    to the right of its direction of travel, of magnitude ``right_hand_mps`` times
    (1 − d/range) for the closest neighbour ahead of it within ``right_hand_range_m``
    horizontally. Agents meeting head-on then form two lanes and pass. Where the direction
    of travel is vertical (no horizontal heading) the rule is silent.

    With a ``view`` (:class:`NeighbourView`), agent i sees the neighbours it knows, where it
    believes they are (dense, O(n²)); without, every agent sees every other's ``p_m``.
    """
    n = p_m.shape[0]
    out = np.zeros((n, 3))
    if config.right_hand_mps <= 0 or dims == 0 or n < 2:
        return out
    heading = tangent[:, :2]
    norm = length(heading)
    heading = heading / np.maximum(norm, 1e-9)[:, None]
    if view is None and n < BRUTE_FORCE_BELOW:
        # few agents: every pair (cheaper than the tree), the same distances and pairs
        gap = p_m[None, :, :2] - p_m[:, None, :2]  # from i to j
        apart = length(gap)
        near = apart < config.right_hand_range_m
        np.fill_diagonal(near, False)              # (not its own neighbour)
        i, j = np.nonzero(near)
        rel, dist = gap[i, j], apart[i, j]
    elif view is None:
        # the pairs within range horizontally (k-d tree), each seen from both of its agents
        i, j, _ = pairs_within(p_m[:, :2], config.right_hand_range_m)
        i, j = np.concatenate([i, j]), np.concatenate([j, i])
        rel = p_m[j, :2] - p_m[i, :2]  # from i to j
        dist = length(rel)
    else:
        gap = view.positions_m[..., :2] - p_m[:, None, :2]
        near = view.known & (np.einsum("ijk,ijk->ij", gap, gap)
                             < config.right_hand_range_m ** 2)
        i, j = np.nonzero(near)
        rel = gap[i, j]
        dist = length(rel)
    ahead = (rel * heading[i]).sum(-1) > 0
    weight = np.where(ahead, 1.0 - dist / config.right_hand_range_m, 0.0)
    closest = np.zeros(n)
    np.maximum.at(closest, i, weight)
    # Fade the rule out as the heading turns vertical (|horizontal tangent| -> 0).
    strength = (config.right_hand_mps * closest
                * np.minimum(np.maximum(norm / 0.3, 0.0), 1.0))  # np.clip's numbers
    # the heading rotated by −90°: (h_y, −h_x)
    np.multiply(strength, heading[:, 1], out=out[:, 0])
    np.multiply(strength, -heading[:, 0], out=out[:, 1])
    return out
