"""Which neighbours each agent avoids, and the ORCA rows its MPC receives.

This module owns the choice of method (``orca2d``: horizontal cylinders, the paper's method;
``orca3d``: spheres, the baseline; ``none``), the neighbour selection (nearest within a radius,
measured horizontally for the 2D method since its cylinders are infinitely tall) and the packing
of the half-planes of ORCA into fixed-size arrays, for all agents at once. It works on the
measured state of all agents at one tick (every agent sees the same snapshot: distributed MPC
with broadcast states, as in the paper).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .orca import orca_halfplanes, propagate_constant_velocity

DIMS = {"orca2d": 2, "orca3d": 3, "none": 0}


@dataclass(frozen=True)
class AvoidanceParams:
    method: str = "orca2d"
    tau_s: float = 0.5
    neighbour_radius_m: float = 2.0
    max_neighbours: int = 7
    radius_m: float = 0.1
    right_hand_mps: float = 0.0  # lateral bias speed of the right-hand rule; 0: off (paper)
    right_hand_range_m: float = 0.5

    @property
    def dims(self) -> int:
        return DIMS[self.method]


def select_neighbours(p_m: np.ndarray, params: AvoidanceParams) -> list[np.ndarray]:
    """For each agent, the indices of its nearest neighbours within the radius (sorted by distance).

    Ties in distance are broken by index, so the selection is deterministic.
    """
    n = p_m.shape[0]
    if params.dims == 0 or n < 2:
        return [np.zeros(0, dtype=int) for _ in range(n)]
    axes = slice(0, params.dims)
    d = np.linalg.norm(p_m[:, None, axes] - p_m[None, :, axes], axis=-1)
    d[np.diag_indices(n)] = np.inf
    order = np.argsort(d, axis=1, kind="stable")
    out = []
    for i in range(n):
        idx = order[i, :params.max_neighbours]
        out.append(idx[d[i, idx] <= params.neighbour_radius_m])
    return out


def swarm_rows(p_m: np.ndarray, v_mps: np.ndarray, neighbours: list[np.ndarray],
               params: AvoidanceParams, n_steps: int, dt_s: float):
    """ORCA rows of every agent over the horizon, in one vectorised call.

    Neighbour lists are padded to ``max_neighbours`` slots; for each agent i, slot j and step
    k = 1..N the half-plane is ``orca.horizon_halfplanes``'s (positions propagated at constant
    velocity). Returns normals (n, N, M, dims) and offsets (n, N, M) m/s; empty slots have
    offset NaN (the MPC drops those rows).
    """
    n, m, d = p_m.shape[0], params.max_neighbours, params.dims
    normals = np.zeros((n, n_steps, m, max(d, 1)))
    offsets = np.full((n, n_steps, m), np.nan)
    if d == 0 or n < 2:
        return normals, offsets
    idx = np.zeros((n, m), dtype=int)
    used = np.zeros((n, m), dtype=bool)
    for i, nb in enumerate(neighbours):
        idx[i, :len(nb)], used[i, :len(nb)] = nb, True
    pj, vj = p_m[idx], v_mps[idx]  # (n, M, 3)
    # Empty slots get a far, still stand-in so the geometry stays regular; masked below.
    pj = np.where(used[..., None], pj, p_m[:, None, :] + np.array([1e3, 0.0, 0.0]))
    vj = np.where(used[..., None], vj, 0.0)
    pi_k = propagate_constant_velocity(p_m, v_mps, n_steps, dt_s)  # (N, n, 3)
    pj_k = propagate_constant_velocity(pj, vj, n_steps, dt_s)  # (N, n, M, 3)
    nrm, off = orca_halfplanes(pi_k[:, :, None, :d], v_mps[None, :, None, :d],
                               params.radius_m, pj_k[..., :d], vj[None, ..., :d],
                               params.radius_m, params.tau_s, dt_s)  # (N, n, M, ·)
    normals[:] = np.moveaxis(nrm, 0, 1)
    offsets[:] = np.where(used[:, None, :], np.moveaxis(off, 0, 1), np.nan)
    return normals, offsets


def right_hand_bias(p_m: np.ndarray, tangent: np.ndarray, params: AvoidanceParams) -> np.ndarray:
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
    """
    n = p_m.shape[0]
    out = np.zeros((n, 3))
    if params.right_hand_mps <= 0 or params.dims == 0 or n < 2:
        return out
    heading = tangent[:, :2]
    norm = np.linalg.norm(heading, axis=1)
    heading = heading / np.maximum(norm, 1e-9)[:, None]
    rel = p_m[None, :, :2] - p_m[:, None, :2]  # (i, j, 2): from i to j
    dist = np.linalg.norm(rel, axis=-1)
    ahead = (rel * heading[:, None, :]).sum(-1) > 0
    weight = np.where(ahead & (dist < params.right_hand_range_m),
                      1.0 - dist / params.right_hand_range_m, 0.0)
    weight[np.diag_indices(n)] = 0.0
    # Fade the rule out as the heading turns vertical (|horizontal tangent| -> 0).
    strength = params.right_hand_mps * weight.max(axis=1) * np.clip(norm / 0.3, 0.0, 1.0)
    right = np.column_stack([heading[:, 1], -heading[:, 0]])  # heading rotated by −90°
    out[:, :2] = strength[:, None] * right
    return out
