"""Who yields in a head-on meeting: the priority rule of the ``wake`` and ``orca3d`` methods
(docs/method.md §3.6, "Head-on meetings").

This module owns the rule's geometry, one definition for every method that uses it: of two
drones closing on each other inside a method's reach, the higher index adds a sideways
velocity to its reference and the lower keeps its path. The rows are not changed, so their
guarantee holds; the rule only decides who steps aside, which the rows of a pair standing
still head-on (their half-spaces forbid closing, never ask for a sidestep) cannot. The
sidestep holds one direction and lasts until the bodies clear horizontally: the field presses
a pair in contact back together until its line is tilted well past the diagonal
(docs/method.md §3.6, "The sidestep that completes").
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the methods (avoidance.py) import this module
    from bullet_swarm.method.avoidance import NeighbourView

#: A pair no farther apart than (1 + this) x the bodies' clearance is in contact: its rows
#: hold it there (the spheres' pair stood 0.300-0.321 m apart at a 0.3 m clearance).
CONTACT_MARGIN = 0.1
#: A pair in contact and not yet clear horizontally stays a stack (``stacked_only``) while
#: its height difference exceeds this fraction of its horizontal distance: its line tilted
#: up to atan(1/0.25) = 76 degrees from the vertical. The field alone completes the pass only
#: beyond tan(phi) = (G_i + G_j) / (H_i + H_j) (docs/method.md §2.2; 45-53 degrees for the
#: offsets of a stack's sidestep, 1 for two drones on the curve), and a pair that met level
#: (a queue's follower) is not a stack.
LEVEL_FRACTION = 0.25
#: A pair in contact parting faster than this fraction of the yielding speed is not held
#: (it has passed); at rest the measured closing speed is the tracking's jitter, 1-4 cm/s.
PARTING_FRACTION = 0.5
#: A meeting is level, and its yield goes across the closing velocity, where the pair closes
#: horizontally at least this times as fast as vertically; else (a stack closing
#: vertically) the yield goes straight away.
LEVEL_CLOSING = 1.0


def yield_bias(positions_m: np.ndarray, velocities_mps: np.ndarray, reach_m: np.ndarray,
               depth_m: np.ndarray, yield_mps: float, view: NeighbourView,
               full_m: np.ndarray | float = 0.0, stacked_only: bool = False,
               vertical_depth_m: float = 0.0) -> np.ndarray:
    """The yielding drones' sideways reference velocity (n, 3) m/s.

    Drones i and j meet head-on when they close on each other ((v_i − v_j)·(p_j − p_i) > 0),
    or are in contact (within (1 + :data:`CONTACT_MARGIN`) × ``full_m``, not parting faster
    than :data:`PARTING_FRACTION` × ``yield_mps``) and not yet clear horizontally, while i is
    within ``reach_m[i, j]`` (m, (n, n)) of j horizontally and within ``depth_m[i, j]`` (m)
    vertically. The higher index yields: it adds ``yield_mps`` horizontally while the pair is
    closer than ``full_m`` (m, (n, n) or one number: the bodies' clearance), fading linearly
    to zero at the reach. Its direction: where the pair closes at least
    :data:`LEVEL_CLOSING` times as fast horizontally as vertically, away from the other
    across the closing velocity (to its right of it when they are in line, ±x by index on
    one vertical); else straight away horizontally. The strongest meeting counts.
    ``vertical_depth_m`` (m, 0: off): a pair closing more vertically than horizontally and
    closer than ``full_m`` horizontally (a stack approaching along one vertical) meets from
    this far apart in height, if that is deeper than ``depth_m``; a pair farther apart
    horizontally keeps ``depth_m`` (its sidestep, begun early, held the yielding drone
    beside the curve past 10 s on paper_physics_4).
    ``stacked_only``: only stacks meet, pairs farther apart in height than horizontally, or
    in contact and farther apart in height than :data:`LEVEL_FRACTION` of their horizontal
    distance (a stack the sidestep has tilted). Full strength up to the clearance because the field
    pulls a drone D off the curve back at v_r·(2/π)·atan(k_f·D) (docs/method.md §2.2),
    93 % of v_r at 0.3 m: a yield that fades from the start, or one below v_r, is held a
    few centimetres off the curve and never clears the other. The positions (n, 3) m and
    velocities (n, 3) m/s are the agents'
    own; ``view``: the others as each agent knows them (NeighbourView.of_true_state for the
    true state)."""
    p = np.asarray(positions_m, dtype=float)
    v = np.asarray(velocities_mps, dtype=float)
    n = len(p)
    out = np.zeros((n, 3))
    if n < 2 or yield_mps <= 0.0:
        return out
    y = view.positions_m - p[:, None, :]                       # (n, n, 3): i to j
    w = v[:, None, :] - view.velocities_mps                    # closing velocity
    rho = np.hypot(y[..., 0], y[..., 1])
    full_ij = np.broadcast_to(full_m, reach_m.shape)
    # in contact, not yet clear: the rows hold such a pair at rest, so it has no closing
    # velocity to measure, and the field presses it back together (below)
    dist = np.sqrt(rho ** 2 + y[..., 2] ** 2)
    closing = np.einsum("ijk,ijk->ij", w, y)                   # m²/s: > 0 closing
    held = ((dist <= (1.0 + CONTACT_MARGIN) * full_ij) & (rho < full_ij)
            & (closing > -PARTING_FRACTION * yield_mps * dist))
    depth = depth_m
    if vertical_depth_m > 0.0:
        # a stack closing vertically within the clearance meets from vertical_depth_m apart
        # (the others' entries an agent does not know are not finite: not compared)
        with np.errstate(invalid="ignore", over="ignore"):
            closes_vertically = ((w[..., 2] ** 2
                                  > LEVEL_CLOSING ** 2 * (w[..., 0] ** 2 + w[..., 1] ** 2))
                                 & (rho < full_ij))
        depth = np.where(closes_vertically, np.maximum(depth_m, vertical_depth_m), depth_m)
    meets = (view.known & (np.arange(n)[:, None] > np.arange(n)[None, :])
             & ((closing > 0.0) | held) & (rho < reach_m)
             & (np.abs(y[..., 2]) < depth))
    stacked = np.abs(y[..., 2]) > rho
    tilted = held & (np.abs(y[..., 2]) > LEVEL_FRACTION * rho)  # a stack the sidestep tilted
    if stacked_only:
        meets &= stacked | tilted       # a stack stays one until its bodies clear horizontally
    i, j = np.nonzero(meets)
    if not len(i):
        return out
    away = -y[i, j, :2]
    wh = w[i, j, :2]
    wn = np.einsum("ij,ij->i", wh, wh)
    # across the closing velocity: the part of "away" perpendicular to its horizontal part.
    # Straight away in a stack closing more vertically than horizontally, or tilted and held
    # at rest: there that part is the jitter of flight, and a direction across it turned
    # with it from tick to tick (the sidestep went nowhere). Not in a pair farther apart
    # horizontally than in height: straight away would be back along its path.
    vertical = (stacked[i, j] & (w[i, j, 2] ** 2 > LEVEL_CLOSING ** 2 * wn)) | tilted[i, j]
    level = ~vertical
    along = np.where(level, np.einsum("ij,ij->i", away, wh) / np.maximum(wn, 1e-18), 0.0)
    across = away - along[:, None] * wh
    right = np.stack([wh[:, 1], -wh[:, 0]], axis=-1)            # w turned −90°
    small = (np.hypot(*across.T) < 1e-3) & level   # straight away needs no closing
    across = np.where(small[:, None], right, across)
    still = np.hypot(*across.T) < 1e-9
    across = np.where(still[:, None], np.stack([np.where(j > i, -1.0, 1.0), 0.0 * i], -1),
                      across)
    across = across / np.hypot(*across.T)[:, None]
    full = np.minimum(full_ij[i, j], reach_m[i, j])
    fade = np.maximum(reach_m[i, j] - full, 1e-12)     # a reach no wider than the clearance
    weight = np.clip((reach_m[i, j] - rho[i, j]) / fade, 0.0, 1.0)
    strongest = np.zeros(n)
    np.maximum.at(strongest, i, weight)
    pick = weight >= strongest[i]
    out[i[pick], :2] = yield_mps * weight[pick, None] * across[pick]
    return out
