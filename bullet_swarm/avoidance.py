"""Which neighbours each agent avoids, and the ORCA rows its MPC receives.

This module owns the choice of method (``orca2d``: horizontal cylinders, the paper's method;
``orca3d``: spheres, the baseline; ``none``), the neighbour selection (nearest within a radius,
measured horizontally for the 2D method since its cylinders are infinitely tall) and the packing
of the half-planes of ``orca.horizon_halfplanes`` into fixed-size arrays. It works on the
measured state of all agents at one tick (every agent sees the same snapshot: distributed MPC
with broadcast states, as in the paper).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .orca import horizon_halfplanes

DIMS = {"orca2d": 2, "orca3d": 3, "none": 0}


@dataclass(frozen=True)
class AvoidanceParams:
    method: str = "orca2d"
    tau_s: float = 0.5
    neighbour_radius_m: float = 2.0
    max_neighbours: int = 7
    radius_m: float = 0.1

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


def agent_rows(i: int, p_m: np.ndarray, v_mps: np.ndarray, neighbours: np.ndarray,
               params: AvoidanceParams, n_steps: int, dt_s: float):
    """ORCA rows of agent i over the horizon, padded to ``max_neighbours`` slots.

    Returns normals (N, M, dims) and offsets (N, M) m/s; empty slots have offset NaN.
    """
    m, d = params.max_neighbours, params.dims
    normals = np.zeros((n_steps, m, max(d, 1)))
    offsets = np.full((n_steps, m), np.nan)
    if d == 0 or len(neighbours) == 0:
        return normals, offsets
    nrm, off = horizon_halfplanes(p_m[i], v_mps[i], params.radius_m, p_m[neighbours],
                                  v_mps[neighbours], params.radius_m, params.tau_s, dt_s,
                                  n_steps, d)
    k = len(neighbours)
    normals[:, :k], offsets[:, :k] = nrm, off
    return normals, offsets
