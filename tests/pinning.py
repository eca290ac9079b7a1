"""Shared by the tests that hold drones in place (test_downwash.py, test_airframes.py,
test_wind.py): :class:`Pin`, a force source that puts drones back at their start before every
physics step, so that they fly as fixed sensors or emitters."""

from __future__ import annotations

from typing import Iterable

import numpy as np
import pybullet as p


class Pin:
    """A force source (``bullet_swarm.models.base.ForceSource``) that puts the drones
    ``pinned`` (indices into the fleet; None: all of them) back at their ``positions`` (m,
    world frame), level and at rest, before every physics step, and adds no force. It moves
    bodies, so the fleet reads the state again for the sources added after it."""

    moves_bodies = True

    def __init__(self, client: int, positions: np.ndarray,
                 pinned: Iterable[int] | None = None) -> None:
        self.client, self.positions = client, np.asarray(positions, dtype=float)
        self.pinned = list(range(len(self.positions)) if pinned is None else pinned)

    def wrench(self, fleet, step_index: int, state) -> None:
        for j in self.pinned:
            p.resetBasePositionAndOrientation(fleet.body_ids[j], self.positions[j].tolist(),
                                              [0, 0, 0, 1], physicsClientId=self.client)
            p.resetBaseVelocity(fleet.body_ids[j], [0, 0, 0], [0, 0, 0],
                                physicsClientId=self.client)

    def log_fields(self) -> dict:
        return {}

    def log_row(self) -> dict:
        return {}
