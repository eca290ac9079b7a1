"""Which particles could come near which drone: the wake-up schedule and the window's cull.

Knows numpy only. A particle moves forward on a fixed line x = o + s·d (d unit, s the distance
travelled, which only grows, at a speed u that only falls); a drone's test point is its centre
of mass c at the start of each window. Relative to the line, a drone is described by two
numbers, its coordinate along the line and its squared distance from it:

    along = (c − o)·d = c·d − o·d,      perp² = |c − o|² − along² = |c|² − 2 o·c + |o|² − along²,

both from one small matrix product per window (o·d, |o|² and a 1 are stored per particle at
emission: the line features).

**Wake-up time** (conservative). After the window's end t₁, with v a bound on the drones' speed
and u the particle's speed at t₁, in a later window ending at t₁ + σ the particle lies on its
line at most u·σ ahead of x₁ = o + s₁·d, and never beyond x_death, where it dies (s₁ + ℓ, ℓ
what is left of its path); the drone's test point lies within v·σ of c (it is read at that
window's start, at most σ after this window's start). So their distance is at least
max(h − v·σ, |c − x₁| − (u + v)·σ), with h the distance from c to the path left, the segment
[x₁, x_death]. It cannot come within the cull radius r before σ = max((h − R)/v,
(|c − x₁| − R)/(u + v)), R = r + v·W (a margin of one window W of drone motion). Over the
drones other than the emitter, the particle sleeps for

    σ* = max((min(min h, L) − R)/v, (min(min |c − x₁|, L) − R)/(u + v), min(σ_behind, (L − R)/v))

(the minima taken separately: a little earlier than the minimum over drones of σ, a few
reductions instead of a square root per pair; clamped at the look-ahead L = ``LOOKAHEAD_M``,
or R + v·(death − t₁) if less, which only wakes earlier). A drone beside or behind the
particle's path must itself cover the gap (the first term), slowly next to the particles'
2–8 m/s: particles that pass beside a drone or have left it behind are looked at rarely, or
never again. The third term is the chase from behind: the particle never slows below u_d, its
speed where it dies, so a drone it leads by g along its line (g = s₁ − (c − o)·d) gains on it
at v − u_d at most, and cannot reach a later window's segment before σ = (g − r − u_d·W) /
(v − u_d) (never, if v ≤ u_d and g > r + u_d·W); σ_behind is that for the least g over the
drones within L of the path left (a drone farther away is covered by (L − R)/v). The clamp
makes the look local: a drone farther than L from the path left changes nothing, so the
compiled cull (native.py) tests each particle against the drones of a grid near its path only
(O(particles) instead of O(particles × drones)), and gets the numbers this module computes
over all drones.

**The window's test** (exact). The particle's swept segment over the window, s ∈ [s₀, s₁],
passes within r of a drone iff perp² + (along − clip(along, s₀, s₁))² ≤ r²; it can only if
|c − x₁| ≤ r + (s₁ − s₀), and s₁ − s₀ is at most W times the speed at s ≥ s₁ − u0·W, which
selects the few particles tested exactly. Those that pass get a ray test (hits.py).

:func:`window` does a window's work in numpy; native.py compiles the same computation (one
call instead of ~60 numpy calls, each ~2 µs here) and is used when a C compiler is found.
Arrays over (drone, particle) pairs are (n, k), a row per drone: numpy reduces and broadcasts
along long contiguous rows much faster than along a short last axis.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from bullet_swarm.physics.downwash.particles import (BIRTH_T, CHECK_T, CORE, CORE2, CORE_T, DEATH_T,
                                                     DX, DZ, EMITTER, OX, OZ, Q, U0, Particles,
                                                     distance_at, speed_at)

#: Rows of the line features: o (3), d (3), o·d, |o|², 1.
N_LINE_ROWS = 9

#: L (m), the look-ahead: the distances of the wake-up time are clamped at L, or at
#: R + v·(the particle's time left) if less (no drone farther can reach it before it dies), so
#: a particle with no drone within L of what is left of its path sleeps (L − R)/v (0.45 s at
#: the defaults, or for good), and only the drones within L of it need to be looked at
#: (native.py's grid). 1 m: 1024 drones on swarm_1024's coil, 79 000 looks per window and
#: 25 ms (0.5 m: 117 000 and 28 ms; 1.5 m: 65 000 and 24-30 ms, larger boxes).
LOOKAHEAD_M = 1.0
#: A particle whose next wake-up falls this close to its death, or later, is not woken again
#: (s). Where the look-ahead is cut by the particle's death (L = R + v·(death − t₁)), the
#: far-side delay (L − R)/v puts the wake-up at its death exactly, so ``wake < death`` without
#: a margin was decided by rounding, and numpy's SIMD maths (AVX-512) and libm's decided it
#: differently. A nanosecond of life left moves a particle by nanometres.
WAKE_TIE_S = 1e-9


def drone_matrix(centres_m: np.ndarray) -> np.ndarray:
    """(2n, 9) matrix M for drone centres c (n, 3): for the line features (9, k) of k
    particles, ``M @ features`` = [|c − o|²; along] (2n, k)."""
    n = len(centres_m)
    m = np.zeros((2 * n, N_LINE_ROWS))
    m[:n, 0:3] = -2.0 * centres_m
    m[:n, 7] = 1.0
    m[:n, 8] = (centres_m * centres_m).sum(axis=1)
    m[n:, 3:6] = centres_m
    m[n:, 6] = -1.0
    return m


@dataclass
class Look:
    """One look at k particles: ``delay_s`` (k,) σ*, the sleep before the next look (s, may
    be ≤ 0); ``candidates`` the particles that may pass within r of a drone in this window;
    ``along`` and ``perp2`` (n, k) for the exact test of those."""

    delay_s: np.ndarray
    candidates: np.ndarray
    along: np.ndarray
    perp2: np.ndarray


def look(features: np.ndarray, matrix: np.ndarray, emitter: np.ndarray, s_end_m: np.ndarray,
         speed_mps: np.ndarray, reach_m: np.ndarray, drone_speed_mps: float,
         margin_m: float, length_m: np.ndarray, lookahead_m: np.ndarray,
         slowest_mps: np.ndarray,
         radius_m: float, window_s: float) -> Look:
    """Look at k particles: line features (9, k), emitter indices (k,), distance travelled and
    speed at the window's end (k,), ``reach_m`` (k,) ≥ r + the distance travelled in the
    window, ``length_m`` (k,) what is left of each one's path (to its death, ≥ 0) and
    ``slowest_mps`` (k,) its speed there, ``lookahead_m`` (k,) its L, at which the distances are
    clamped; ``margin_m`` is R, ``radius_m`` r and ``window_s`` W. See the module docstring."""
    n = len(matrix) // 2
    v = drone_speed_mps
    g = matrix @ features                             # (2n, k)
    along, perp2 = g[n:], g[:n]
    perp2 -= along * along
    perp2[emitter, np.arange(len(emitter))] = np.inf  # never a target
    ahead = along - s_end_m                           # the drone's lead on x₁ along the line
    to_point = ahead * ahead
    to_point += perp2                                 # |c − x₁|²
    beside = ahead - np.minimum(np.maximum(ahead, 0.0), length_m)
    beside *= beside
    beside += perp2                                   # h²: to the path left, [x₁, x_death]
    limit2 = lookahead_m * lookahead_m                # (k,): each particle's L²
    # how far the particle is ahead of each drone within L of its path, along its line
    gap = np.where(beside <= limit2, s_end_m - along, np.inf).min(axis=0)
    # (rounding can make perp² ≈ −1e-16: clipped at 0, which only wakes earlier)
    nearest = np.sqrt(np.maximum(np.minimum(to_point.min(axis=0), limit2), 0.0))
    slow = np.sqrt(np.maximum(np.minimum(beside.min(axis=0), limit2), 0.0))
    slow -= margin_m
    slow *= 1.0 / v
    fast = nearest - margin_m
    fast /= speed_mps + v
    np.maximum(slow, fast, out=slow)
    with np.errstate(divide="ignore", invalid="ignore"):
        catch = np.where(v > slowest_mps, (gap - radius_m - slowest_mps * window_s)
                         / (v - slowest_mps),
                         np.where(gap > radius_m + slowest_mps * window_s, np.inf, -np.inf))
    np.minimum(catch, (np.sqrt(limit2) - margin_m) * (1.0 / v), out=catch)
    np.maximum(slow, catch, out=slow)
    return Look(slow, np.flatnonzero(nearest <= reach_m), along, perp2)


def window_near(along: np.ndarray, perp2: np.ndarray, s_start_m: np.ndarray,
                s_end_m: np.ndarray, radius_m: float) -> np.ndarray:
    """Which of the particles (columns of ``along``, ``perp2`` (n, m)) have a segment
    s ∈ [s_start, s_end] passing within ``radius_m`` of some drone."""
    off = along - np.minimum(np.maximum(along, s_start_m), s_end_m)
    off *= off
    off += perp2
    return np.flatnonzero(off.min(axis=0) <= radius_m * radius_m)


class Rays(NamedTuple):
    """The particles a window's cull sends to the ray tests, in storage order."""

    rows: np.ndarray           #: (k,) where they are stored
    emitter: np.ndarray        #: (k,) index of each one's emitting drone
    s_start_m: np.ndarray      #: (k,) distance travelled at the window's start
    s_end_m: np.ndarray        #: (k,) and at its end
    start_m: np.ndarray        #: (3, k) position at the window's start, o + s_start·d
    end_m: np.ndarray          #: (3, k) and at its end


Culled = Rays | None


def window(parts: Particles, centres_m: np.ndarray, t_start_s: float, t_end_s: float,
           drone_speed_mps: float, radius_m: float, lookahead_m: float = LOOKAHEAD_M) -> Culled:
    """A window's cull in numpy: look at the particles whose wake-up time has come (set their
    next one, for ever if they will be dead by then) and return the :class:`Rays` of those
    whose segment over [t_start, t_end] passes within ``radius_m`` of a drone centre (n, 3)
    other than their emitter, or None (see the module docstring)."""
    d = parts.data[:, : parts.n]
    due = np.flatnonzero(d[CHECK_T] <= t_end_s)
    if len(due) == 0:
        return None
    cols = d[: DEATH_T + 1, due]
    jet = (cols[U0], cols[CORE], cols[Q], cols[CORE2], cols[CORE_T])
    s_end = distance_at(t_end_s - cols[BIRTH_T], *jet)
    # what is left of the path: up to where it dies (0 for one already dead)
    length = np.maximum(distance_at(cols[DEATH_T] - cols[BIRTH_T], *jet) - s_end, 0.0)
    v, w, r = drone_speed_mps, t_end_s - t_start_s, radius_m
    # r + the distance travelled in the window: at most its speed at the window's start (its
    # speed only falls; s ≥ s_end − u0·W then) times W
    u0, core = cols[U0], cols[CORE]
    reach = r + w * u0 * np.minimum(1.0, core / np.maximum(s_end - w * u0, 1e-9))
    margin = r + v * w
    # the look-ahead: no farther than a drone can come before the particle dies
    ahead_m = np.maximum(np.minimum(margin + v * (cols[DEATH_T] - t_end_s), lookahead_m), 0.0)
    seen = look(cols[:N_LINE_ROWS], drone_matrix(centres_m), cols[EMITTER].astype(np.int64),
                s_end, speed_at(s_end, u0, core), reach, v, margin, length, ahead_m,
                speed_at(s_end + length, u0, core), r, w)
    wake = t_end_s + np.maximum(seen.delay_s, 0.0)
    d[CHECK_T, due] = np.where(wake < cols[DEATH_T] - WAKE_TIE_S, wake, np.inf)
    cand = seen.candidates
    if len(cand):
        cand = cand[cols[DEATH_T, cand] > t_start_s]   # (a reset schedule wakes the dead too)
    if len(cand) == 0:
        return None
    sub = cols[:, cand]
    s_start = distance_at(t_start_s - sub[BIRTH_T], sub[U0], sub[CORE], sub[Q], sub[CORE2],
                          sub[CORE_T])
    near = window_near(seen.along[:, cand], seen.perp2[:, cand], s_start, s_end[cand], r)
    if len(near) == 0:
        return None
    sub, s_start, s_end = sub[:, near], s_start[near], s_end[cand[near]]
    origin, direction = sub[OX:OZ + 1], sub[DX:DZ + 1]
    return Rays(due[cand[near]], sub[EMITTER].astype(np.int64), s_start, s_end,
                origin + s_start * direction, origin + s_end * direction)
