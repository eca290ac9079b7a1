"""Time-varying vector field (Rezende et al. 2021) and the MPC's reference over the horizon.

This module owns the path-following law: the closest point of a curve to each agent, the unit
static field Ψ_s that converges to and circulates along the curve, the feed-forward of the
curve's own motion, and the field Φ with |Φ| = v_r (docs/method.md §2), plus the horizon reference
obtained by integrating Φ from the agent's position (§2, paper eq. 9). Nothing here knows of the
MPC or of PyBullet.

The law is written once, on CasADi symbols for one point (``_closest``, ``_field``), and
compiled into CasADi Functions cached per curve; the public functions evaluate them over arrays
of points. The horizon reference, evaluated every control tick for every agent (N + 1 field
evaluations each), is compiled to C (compiled.py) and runs as one mapped Function through a
zero-copy buffer: 0.07 ms for 8 agents and N = 10, where the same law in numpy took ~3.9 ms
(per-call overhead of ~60 small array ops per field evaluation).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from bullet_swarm import compiled
from bullet_swarm.method.curves import TWO_PI

# Coarse samples for the global search of the closest point. 64 samples on a unit-radius loop
# are 0.1 rad apart, so the Newton refinement below starts inside the basin of the true minimum
# for every curve in curves.py (their curvature radius is far above 0.1 m times their size).
N_COARSE_SAMPLES = 64
NEWTON_ITERATIONS = 5
# From the previous horizon step's s* (v_r·T_s = 5 mm away along the curve, ~0.005 rad),
# Newton's quadratic convergence reaches ~1e-9 rad in 2 iterations.
NEWTON_ITERATIONS_WARM = 2
_EPS_DISTANCE_M = 1e-9
_SPACING_RAD = TWO_PI / N_COARSE_SAMPLES


# ----------------------------------------------------------------- the law, for one point (SX)
def _closest(jet: ca.Function, p, t, s_guess=None):
    """s*(p, t) = argmin_s |p − C(s, t)|, symbolic (see :func:`closest_parameter`)."""
    if s_guess is None:
        best_s, best_d2 = 0.0, np.inf
        for s_k in np.linspace(0.0, TWO_PI, N_COARSE_SAMPLES, endpoint=False):
            d2 = ca.sumsqr(p - jet(s_k, t)[0])
            better = d2 < best_d2  # strict: the first of equal samples wins, as numpy's argmin
            best_s = ca.if_else(better, s_k, best_s)
            best_d2 = ca.if_else(better, d2, best_d2)
        s, iterations = best_s, NEWTON_ITERATIONS
    else:
        s, iterations = s_guess, NEWTON_ITERATIONS_WARM
    for _ in range(iterations):
        c, c_s, c_ss, _ = jet(s, t)
        e = c - p
        f = ca.dot(e, c_s)
        fp = ca.sumsqr(c_s) + ca.dot(e, c_ss)
        # Where the second derivative is not positive (near a local maximum of the distance)
        # Newton would climb; step downhill by a fixed fraction of the spacing instead.
        step = ca.if_else(fp > 0, -f / ca.if_else(fp > 0, fp, 1.0),
                          -ca.sign(f) * 0.25 * _SPACING_RAD)
        s = s + ca.fmin(ca.fmax(step, -_SPACING_RAD), _SPACING_RAD)
    return s - TWO_PI * ca.floor(s / TWO_PI)


def _field(jet: ca.Function, p, t, s, v_r, k_f, direction):
    """Φ(p, t) and its ingredients at the closest parameter ``s``, symbolic (docs/method.md §2).

    Returns (Φ, D, T, C(s, t)): the field (3×1, m/s), the distance to the curve (m), the unit
    tangent in the direction of travel and the closest point (m)."""
    c, c_s, _, c_t = jet(s, t)
    diff = p - c
    dist = ca.norm_2(diff)
    grad = diff / ca.fmax(dist, _EPS_DISTANCE_M)  # ∇D; its weight G vanishes at D = 0
    tangent = direction * c_s / ca.norm_2(c_s)
    g = (2.0 / np.pi) * ca.atan(k_f * dist)
    h = ca.sqrt(ca.fmax(1.0 - g * g, 0.0))
    psi_s = -g * grad + h * tangent
    dot = ca.dot(psi_s, c_t)
    eta = -dot + ca.sqrt(dot * dot + v_r * v_r - ca.sumsqr(c_t))
    return eta * psi_s + c_t, dist, tangent, c


# ----------------------------------------------------------------- compiled, cached per curve
@lru_cache(maxsize=64)
def _closest_function(curve, warm: bool) -> ca.Function:
    p, t, s0 = ca.SX.sym("p", 3), ca.SX.sym("t"), ca.SX.sym("s_guess")
    s = _closest(curve.jet_function(), p, t, s0 if warm else None)
    return ca.Function("closest", [p, t, s0], [s])


@lru_cache(maxsize=64)
def _field_function(curve, warm: bool) -> ca.Function:
    p, t, s0 = ca.SX.sym("p", 3), ca.SX.sym("t"), ca.SX.sym("s_guess")
    v_r, k_f, direction = ca.SX.sym("v_r"), ca.SX.sym("k_f"), ca.SX.sym("direction")
    jet = curve.jet_function()
    s = _closest(jet, p, t, s0 if warm else None)
    phi, dist, tangent, c = _field(jet, p, t, s, v_r, k_f, direction)
    return ca.Function("field", [p, t, s0, v_r, k_f, direction], [phi, s, dist, tangent, c])


@lru_cache(maxsize=64)
def _horizon_function(curve, n_steps: int, n_agents: int) -> ca.Function:
    """(p (3), direction; shared t, dt, v_r, k_f) -> positions, velocities (3 × N+1) and the
    field's ingredients at k = 0, mapped over ``n_agents`` columns."""
    p0, direction = ca.SX.sym("p", 3), ca.SX.sym("direction")
    t, dt, v_r, k_f = ca.SX.sym("t"), ca.SX.sym("dt"), ca.SX.sym("v_r"), ca.SX.sym("k_f")
    jet = curve.jet_function()
    p, s, pos, vel, here = p0, None, [], [], None
    for k in range(n_steps + 1):
        t_k = t + k * dt
        s = _closest(jet, p, t_k, s)  # global at k = 0, then warm-started from the last s*
        phi, dist, tangent, c = _field(jet, p, t_k, s, v_r, k_f, direction)
        if k == 0:
            here = [s, dist, tangent, c]
        pos.append(p)
        vel.append(phi)
        p = p + phi * dt
    # Compiled: ~4,000 operations per agent; 0.07 instead of 0.26 ms per tick for 8 agents
    # (SX virtual machine), for ~1 s of compiler on the first run with this curve and N.
    assert here is not None                       # set at k = 0: the horizon has a step
    one = compiled.jit(ca.Function("field_horizon", [p0, direction, t, dt, v_r, k_f],
                                   [ca.horzcat(*pos), ca.horzcat(*vel), *here]), opt_level=1)
    # t, dt, v_r and k_f are shared by all agents (not repeated per column).
    return one.map("horizon_map", "serial", n_agents, [2, 3, 4, 5], [])


# ----------------------------------------------------------------- numpy interface
def _columns(p_m) -> np.ndarray:
    return np.atleast_2d(np.asarray(p_m, float)).T


def _per_point(value, n: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(value, float), (n,)).reshape(1, n)


def closest_parameter(curve, p_m: np.ndarray, t_s: float,
                      s_guess: np.ndarray | None = None) -> np.ndarray:
    """s*(p, t) = argmin_s |p − C(s, t)| for each point: (n, 3) metres -> (n,) radians.

    Without a guess: a coarse global search over ``N_COARSE_SAMPLES`` values of s, then Newton
    iterations on f(s) = (C − p)·∂C/∂s = 0, each step clipped to one sample spacing so it cannot
    jump to another branch. With ``s_guess`` (used along the MPC horizon, where the reference
    moves v_r·T_s per step) only the Newton iterations run, from the guess. The measured
    position of every tick is always searched globally, so results never depend on history.
    """
    p = _columns(p_m)
    n = p.shape[1]
    guess = np.zeros(n) if s_guess is None else s_guess
    s = _closest_function(curve, s_guess is not None)(p, float(t_s), _per_point(guess, n))
    return np.asarray(s).reshape(n)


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
    """Φ(p, t) for each point (docs/method.md §2).

    Parameters
    ----------
    p_m : (n, 3) positions, metres.
    t_s : time, seconds.
    v_r_mps : field speed |Φ|, m/s.
    k_f_per_m : convergence gain k_f > 0, 1/m: G = (2/π)·atan(k_f·D).
    direction : +1 travels along increasing s, −1 against it; scalar or (n,).
    s_guess : optional starting point of the closest-point search (see closest_parameter).
    """
    p = _columns(p_m)
    n = p.shape[1]
    guess = np.zeros(n) if s_guess is None else s_guess
    phi, s, dist, tangent, c = _field_function(curve, s_guess is not None)(
        p, float(t_s), _per_point(guess, n), float(v_r_mps), float(k_f_per_m),
        _per_point(direction, n))
    return FieldSample(np.asarray(phi).T, np.asarray(s).reshape(n), np.asarray(dist).reshape(n),
                       np.asarray(tangent).T, np.asarray(c).T)


@dataclass(frozen=True)
class HorizonReference:
    """Reference states over the MPC horizon, k = 0..N (paper eq. 9)."""

    positions_m: np.ndarray  # (n, N + 1, 3); positions_m[:, 0] is the measured position
    velocities_mps: np.ndarray  # (n, N + 1, 3); Φ at each reference position
    here: FieldSample  # the field at the measured positions (k = 0)


class _HorizonBuffers:
    """Arrays bound once to a mapped horizon Function's zero-copy buffer.

    CasADi stores matrices column-major, so a (3, n) argument is a C-ordered (n, 3) array and a
    mapped (3, (N + 1)·n) result a C-ordered (n, N + 1, 3) one."""

    def __init__(self, function: ca.Function, n_steps: int, n: int) -> None:
        self.args = [np.zeros((n, 3)), np.zeros(n), *(np.zeros(1) for _ in range(4))]
        self.results = [np.zeros((n, n_steps + 1, 3)), np.zeros((n, n_steps + 1, 3)),
                        np.zeros(n), np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3))]
        self.function = function
        self.buffer, self.evaluate = compiled.bind(function, self.args, self.results)


@lru_cache(maxsize=16)
def _horizon_buffers(curve, n_steps: int, n: int) -> _HorizonBuffers:
    return _HorizonBuffers(_horizon_function(curve, n_steps, n), n_steps, n)


def horizon_reference(curve, p_m: np.ndarray, t_s: float, n_steps: int, dt_s: float,
                      v_r_mps: float, k_f_per_m: float,
                      direction: np.ndarray | float = 1.0) -> HorizonReference:
    """Integrate the field from each agent's position: p̂(k+1) = p̂(k) + Φ(p̂(k), t_k)·T_s.

    The closest point is searched globally at the measured position (k = 0) and refined from
    the previous step's s* along the horizon."""
    p = np.asarray(p_m, float)
    if p.ndim < 2:                  # one point
        p = p.reshape(1, -1)
    n = p.shape[0]
    bufs = _horizon_buffers(curve, int(n_steps), n)
    bufs.args[0][:] = p
    bufs.args[1][:] = direction     # (a number or (n,): numpy broadcasts the assignment)
    for a, value in zip(bufs.args[2:], (t_s, dt_s, v_r_mps, k_f_per_m)):
        a[0] = value
    bufs.evaluate()
    pos, vel, s, dist, tangent, c = (r.copy() for r in bufs.results)
    return HorizonReference(pos, vel, FieldSample(vel[:, 0], s, dist, tangent, c))
