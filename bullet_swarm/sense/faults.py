"""The faults of a run: which drone is in which state at each control tick (``[[faults]]``).

Owns the schedule and the per-agent state it gives: not avoiding (``noncooperative``,
``freeze``, ``rotor_loss``: its own ORCA rows and right-hand rule dropped), frozen (its
MPC's command replaced by a position hold at the point where it froze: :meth:`hold`),
rotor lost (the fleet is told once, at the
fault's time, through ``fail_rotor``), silent (sends no messages). A fault lasts to the
end of the run; several may hit one drone. A fault starts at the first control tick t with
t >= time_s − T_s/2 (the tick nearest its time).
"""

from __future__ import annotations

import numpy as np

from bullet_swarm.sense.config import NOT_AVOIDING, FaultEvent

#: The frozen drone's position hold: a critically damped second-order loop of this natural
#: frequency, rad/s (ours): from 0.1 m/s it stops within 0.1/(ω e) = 1.8 cm of the point.
HOLD_OMEGA_RADPS = 2.0


class FaultSchedule:
    """The faults of n agents; :meth:`update` at every control tick."""

    def __init__(self, faults: tuple[FaultEvent, ...], n: int) -> None:
        self.pending = sorted(faults, key=lambda f: (f.time_s, f.agent))
        self.avoiding = np.ones(n, dtype=bool)
        self.frozen = np.zeros(n, dtype=bool)
        self.silent = np.zeros(n, dtype=bool)
        self.rotor_lost = np.zeros(n, dtype=bool)
        self.freeze_point_m = np.full((n, 3), np.nan)

    def update(self, t_s: float, p_m: np.ndarray, dt_s: float) -> list[FaultEvent]:
        """Start the faults due by ``t_s`` (half a control period of rounding allowed);
        ``p_m`` (n, 3): the positions a freezing drone holds (its own estimate). Returns the
        faults started now."""
        started = []
        while self.pending and self.pending[0].time_s <= t_s + 0.5 * dt_s:
            f = self.pending.pop(0)
            started.append(f)
            if f.kind in NOT_AVOIDING:
                self.avoiding[f.agent] = False
            if f.kind == "freeze" and not self.frozen[f.agent]:
                self.frozen[f.agent] = True
                self.freeze_point_m[f.agent] = p_m[f.agent]
            elif f.kind == "silent":
                self.silent[f.agent] = True
            elif f.kind == "rotor_loss":
                self.rotor_lost[f.agent] = True
        return started

    def hold(self, u_mps2: np.ndarray, p_m: np.ndarray, v_mps: np.ndarray,
             u_max_mps2: float) -> np.ndarray:
        """The commands (n, 3) m/s² with each frozen drone's replaced by its position hold
        (a drone whose planner froze hovers under its low-level loop): u = −ω²(p − p_f)
        − 2ωv from its own estimate (p, v), clipped to ±``u_max_mps2`` per axis."""
        u = u_mps2.copy()
        f, w = self.frozen, HOLD_OMEGA_RADPS
        u[f] = np.clip(-w * w * (p_m[f] - self.freeze_point_m[f]) - 2 * w * v_mps[f],
                       -u_max_mps2, u_max_mps2)
        return u
