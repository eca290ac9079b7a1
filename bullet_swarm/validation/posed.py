"""A force source that poses the drones: before every physics step it puts each drone at a
scheduled position, attitude and velocity, at rest in rotation, and adds no force. The
probe (probe.py) holds its drones still with one pose; the replay (replay.py) moves them
along logged tracks with one pose per physics step."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class Posed:
    """Poses of ``body_ids`` per physics step: ``pos_m``, ``vel_mps`` (steps, n, 3) and
    ``quat_xyzw`` (steps, n, 4); past the last step, the last pose is held."""

    moves_bodies = True

    def __init__(self, client: int, body_ids: Sequence[int], pos_m: np.ndarray,
                 vel_mps: np.ndarray, quat_xyzw: np.ndarray) -> None:
        if not (len(pos_m) == len(vel_mps) == len(quat_xyzw) > 0):
            raise ValueError("pos_m, vel_mps and quat_xyzw: one pose per step, at least one")
        self.client, self.body_ids = client, list(body_ids)
        self.pos_m, self.vel_mps, self.quat_xyzw = pos_m, vel_mps, quat_xyzw

    @classmethod
    def held(cls, client: int, body_ids: Sequence[int], pos_m: np.ndarray) -> Posed:
        """The drones held at ``pos_m`` (n, 3), level and at rest."""
        n = len(pos_m)
        level = np.tile([0.0, 0.0, 0.0, 1.0], (1, n, 1))
        return cls(client, body_ids, np.asarray(pos_m, dtype=float)[None], np.zeros((1, n, 3)),
                   level)

    def wrench(self, fleet, step_index: int, state) -> None:
        from bullet_swarm.physics.bullet import pybullet as p
        i = min(step_index, len(self.pos_m) - 1)
        for bid, pos, vel, q in zip(self.body_ids, self.pos_m[i].tolist(),
                                    self.vel_mps[i].tolist(), self.quat_xyzw[i].tolist()):
            p.resetBasePositionAndOrientation(bid, pos, q, physicsClientId=self.client)
            p.resetBaseVelocity(bid, vel, [0, 0, 0], physicsClientId=self.client)

    def log_fields(self) -> dict:
        return {}

    def log_row(self) -> dict:
        return {}
