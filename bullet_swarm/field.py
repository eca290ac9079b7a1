"""Time-varying vector field (Rezende et al. 2021) and the MPC's reference over the horizon.

This module owns the path-following law: the closest point of a curve to each agent, the unit
static field Ψ_s that converges to and circulates along the curve, the feed-forward of the
curve's own motion, and the field Φ with |Φ| = v_r (ALGORITHM.md §1), plus the horizon reference
obtained by integrating Φ from the agent's position (§2, paper eq. 9). Everything is vectorised
over agents; nothing here knows of the MPC or of PyBullet.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .curves import TWO_PI

# Coarse samples for the global search of the closest point. 64 samples on a unit-radius loop
# are 0.1 rad apart, so the Newton refinement below starts inside the basin of the true minimum
# for every curve in curves.py (their curvature radius is far above 0.1 m times their size).
N_COARSE_SAMPLES = 64
NEWTON_ITERATIONS = 5
# From the previous horizon step's s* (v_r·T_s = 5 mm away along the curve, ~0.005 rad),
# Newton's quadratic convergence reaches ~1e-9 rad in 2 iterations.
NEWTON_ITERATIONS_WARM = 2
_EPS_DISTANCE_M = 1e-9


def closest_parameter(curve, p_m: np.ndarray, t_s: float,
                      s_guess: np.ndarray | None = None) -> np.ndarray:
    """s*(p, t) = argmin_s |p − C(s, t)| for each point: (n, 3) metres -> (n,) radians.

    Without a guess: a coarse global search over ``N_COARSE_SAMPLES`` values of s, then Newton
    iterations on f(s) = (C − p)·∂C/∂s = 0, each step clipped to one sample spacing so it cannot
    jump to another branch. With ``s_guess`` (used along the MPC horizon, where the reference
    moves v_r·T_s per step) only the Newton iterations run, from the guess. The measured
    position of every tick is always searched globally, so results never depend on history.
    """
    p = np.atleast_2d(np.asarray(p_m, float))
    spacing = TWO_PI / N_COARSE_SAMPLES
    if s_guess is None:
        grid = np.linspace(0.0, TWO_PI, N_COARSE_SAMPLES, endpoint=False)
        pts = curve.position(grid, t_s)  # (K, 3)
        d2 = ((p[:, None, :] - pts[None, :, :]) ** 2).sum(-1)
        s = grid[np.argmin(d2, axis=1)]
        iterations = NEWTON_ITERATIONS
    else:
        s = np.asarray(s_guess, float).copy()
        iterations = NEWTON_ITERATIONS_WARM
    jet = getattr(curve, "jet", None) or (
        lambda s_, t_: (curve.position(s_, t_), curve.d_ds(s_, t_), curve.d_ds2(s_, t_)))
    for _ in range(iterations):
        c, cs, css = jet(s, t_s)
        e = c - p
        f = (e * cs).sum(-1)
        fp = (cs * cs).sum(-1) + (e * css).sum(-1)
        # Where the second derivative is not positive (near a local maximum of the distance)
        # Newton would climb; step downhill by a fixed fraction of the spacing instead.
        step = np.where(fp > 0, -f / np.where(fp > 0, fp, 1.0), -np.sign(f) * 0.25 * spacing)
        s = s + np.clip(step, -spacing, spacing)
    return np.mod(s, TWO_PI)


@dataclass(frozen=True)
class FieldSample:
    """The field and its ingredients at n points (arrays over agents)."""

    velocity_mps: np.ndarray  # Φ, (n, 3), |Φ| = v_r
    s_star: np.ndarray  # closest curve parameter, (n,)
    distance_m: np.ndarray  # D, distance to the curve, (n,)
    tangent: np.ndarray  # T, unit tangent in the direction of travel, (n, 3)
    closest_m: np.ndarray  # C(s*, t), the closest point of the curve, (n, 3)


def vector_field(curve, p_m: np.ndarray, t_s: float, v_r_mps: float, k_f_per_m: float,
                 direction: np.ndarray | float = 1.0,
                 s_guess: np.ndarray | None = None) -> FieldSample:
    """Φ(p, t) for each point (ALGORITHM.md §1).

    Parameters
    ----------
    p_m : (n, 3) positions, metres.
    t_s : time, seconds.
    v_r_mps : field speed |Φ|, m/s.
    k_f_per_m : convergence gain k_f > 0, 1/m: G = (2/π)·atan(k_f·D).
    direction : +1 travels along increasing s, −1 against it; scalar or (n,).
    s_guess : optional starting point of the closest-point search (see closest_parameter).
    """
    p = np.atleast_2d(np.asarray(p_m, float))
    s = closest_parameter(curve, p, t_s, s_guess)
    c = curve.position(s, t_s)
    diff = p - c
    dist = np.linalg.norm(diff, axis=1)
    grad = diff / np.maximum(dist, _EPS_DISTANCE_M)[:, None]  # ∇D; its weight G vanishes at D=0
    cs = curve.d_ds(s, t_s)
    tangent = np.asarray(direction, float).reshape(-1, 1) * cs / np.linalg.norm(cs, axis=1,
                                                                               keepdims=True)
    g = (2.0 / np.pi) * np.arctan(k_f_per_m * dist)
    h = np.sqrt(np.clip(1.0 - g * g, 0.0, None))
    psi_s = -g[:, None] * grad + h[:, None] * tangent
    psi_t = curve.d_dt(s, t_s)
    dot = (psi_s * psi_t).sum(-1)
    eta = -dot + np.sqrt(dot * dot + v_r_mps ** 2 - (psi_t * psi_t).sum(-1))
    return FieldSample(eta[:, None] * psi_s + psi_t, s, dist, tangent, c)


@dataclass(frozen=True)
class HorizonReference:
    """Reference states over the MPC horizon, k = 0..N (paper eq. 9)."""

    positions_m: np.ndarray  # (n, N + 1, 3); positions_m[:, 0] is the measured position
    velocities_mps: np.ndarray  # (n, N + 1, 3); Φ at each reference position
    here: FieldSample  # the field at the measured positions (k = 0)


def horizon_reference(curve, p_m: np.ndarray, t_s: float, n_steps: int, dt_s: float,
                      v_r_mps: float, k_f_per_m: float,
                      direction: np.ndarray | float = 1.0) -> HorizonReference:
    """Integrate the field from each agent's position: p̂(k+1) = p̂(k) + Φ(p̂(k), t_k)·T_s."""
    p = np.atleast_2d(np.asarray(p_m, float)).copy()
    pos = np.empty((p.shape[0], n_steps + 1, 3))
    vel = np.empty_like(pos)
    here = sample = vector_field(curve, p, t_s, v_r_mps, k_f_per_m, direction)
    for k in range(n_steps + 1):
        if k:
            sample = vector_field(curve, p, t_s + k * dt_s, v_r_mps, k_f_per_m, direction,
                                  s_guess=sample.s_star)
        pos[:, k], vel[:, k] = p, sample.velocity_mps
        p = p + sample.velocity_mps * dt_s
    return HorizonReference(pos, vel, here)
