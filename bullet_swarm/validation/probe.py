"""The downwash probe: the interaction force on a drone held below a hovering one, as the flight
logs measure it (flightlogs.py).

Each offset gets a pair in one world, pairs 3 m apart (their wakes never meet): the upper
drone and the lower one are both held still and level (their bases put back before every
physics step), their rotors at hover thrust (the attitude loop's command for zero
acceleration). The interaction force is the lower drone's aerodynamic force less its free-air
value: in this model exactly the particle system's wrench on it (the rotors' thrust in free
air is the rest), lift loss included, averaged over ``duration_s`` after a warm-up in which the
wake reaches the lower drone. ``wind_mps``: a steady wind the particles drift with
(bullet_swarm/physics/wind.py, no gusts); the drones are held against it (no drag acts).
"""

from __future__ import annotations

import numpy as np

from bullet_swarm.constants import PHYSICS_HZ
from bullet_swarm.validation.posed import Posed

#: Height of the upper drones: far above the ground for the offsets the probe takes.
UPPER_Z_M = 3.5
WARMUP_S = 0.6
CONTROL_PERIOD_S = 0.05
PAIR_SPACING_M = 3.0


def airframe_named(frame):
    """The CrazyflieParams of ``frame``: a name of ``agents.airframe`` (AIRFRAMES), or a
    CrazyflieParams itself; ValueError naming the allowed names otherwise."""
    from bullet_swarm.models.quadrotor.params import AIRFRAMES, CrazyflieParams
    if isinstance(frame, CrazyflieParams):
        return frame
    if frame not in AIRFRAMES:
        raise ValueError(f"airframe {frame!r}: allowed are {', '.join(AIRFRAMES)} "
                         "(or a CrazyflieParams)")
    return AIRFRAMES[frame]


def downwash_probe(offsets_m, *, upper="crazyflie21", lower="crazyflie21",
                   duration_s: float = 3.0, seed: int = 0, params=None,
                   wind_mps=None) -> np.ndarray:
    """Mean interaction force (k, 3) N, world frame, z up, on a lower drone at each offset
    (dx, dy, dz) (k, 3) m from a hovering upper drone (dz < 0: below), both held still and
    level with their rotors at hover thrust (see the module docstring).

    ``upper``, ``lower``: airframe names (``agents.airframe``) or CrazyflieParams;
    ``params``: the DownwashParams (default: the defaults, with the particle cap raised to hold
    every pair's whole wake); ``wind_mps`` (3,): a steady wind, m/s (None: still air)."""
    from bullet_swarm.models.quadrotor import QuadrotorFleet
    from bullet_swarm.physics.downwash.params import DownwashParams
    from bullet_swarm.physics.downwash.system import ParticleSystem
    from bullet_swarm.physics.world import World, agent_colors

    offsets = np.atleast_2d(np.asarray(offsets_m, dtype=float))
    if offsets.ndim != 2 or offsets.shape[1] != 3 or not np.isfinite(offsets).all():
        raise ValueError(f"offsets_m must be finite (k, 3) metres, got shape {offsets.shape}")
    if not duration_s > 0.0:
        raise ValueError(f"duration_s must be > 0, got {duration_s!r}")
    if (offsets[:, 2] < -UPPER_Z_M + 0.2).any():
        raise ValueError(f"offsets_m: dz must be above {-UPPER_Z_M + 0.2} m (the ground)")
    up, lo = airframe_named(upper), airframe_named(lower)
    n = len(offsets)
    if params is None:
        params = DownwashParams().holding_wakes(2 * n)
    side = int(np.ceil(np.sqrt(n)))
    uppers = np.array([[PAIR_SPACING_M * (i % side), PAIR_SPACING_M * (i // side), UPPER_Z_M]
                       for i in range(n)])
    start = np.vstack([uppers, uppers + offsets])
    frames = [up] * n + [lo] * n
    air = None
    if wind_mps is not None:
        from bullet_swarm.physics.wind import Wind, WindConfig
        air = Wind(WindConfig(enabled=True, mean_mps=tuple(float(w) for w in wind_mps)),
                   seed, 1.0 / PHYSICS_HZ)
    with World(physics_hz=PHYSICS_HZ) as world:
        fleet = QuadrotorFleet(world, start, agent_colors(2 * n), frames, air=air)
        fleet.add_force_source(Posed.held(world.client, fleet.body_ids, start))
        system = ParticleSystem(world, fleet, params, seed=seed)
        fleet.add_force_source(system)
        hover = np.zeros((2 * n, 3))
        for _ in range(round(WARMUP_S / CONTROL_PERIOD_S)):
            fleet.step(hover, CONTROL_PERIOD_S)
        system.pop_tick_totals()
        ticks = max(1, round(duration_s / CONTROL_PERIOD_S))
        for _ in range(ticks):
            fleet.step(hover, CONTROL_PERIOD_S)
        impulse, _ = system.pop_tick_totals()
    return impulse[n:] / (ticks * CONTROL_PERIOD_S)
