"""The downwash model as flown: the particle system run on logged trajectories.

The probe (probe.py) holds both drones still. In the flights (flightlogs.py) they move: a
moving upper drone's wake at depth dz left it a travel time earlier, from where it was then,
so below a drone flying at v it trails by about v·τ(dz) and is smeared along the path; a
moving lower drone sweeps through it. Rather than a correction of the held-still force, the
model itself is run on the flights: every drone of every flight is moved along its logged
track, the particle system emits from where the drones are and strikes where they are, and
the force on each drone is read at every logged sample.

How: all flights in one world, each shifted :data:`FLIGHT_SPACING_M` along x from the last
(their wakes never meet). Before every physics step each drone is put at its track's
position at that instant (linear interpolation of the 100 Hz grid) with the track's velocity
(its finite difference) and, with ``attitude``, the track's tilt (its body z axis as logged,
no yaw), at rest in rotation; the attitude loop is commanded the horizontal acceleration that
tilts the thrust so (g·tan of the tilt), so its rotors hold the weight's vertical share, as
flown, and their jets leave along the logged axis. Without ``attitude`` the drones are level
at hover thrust. The logged thrust itself is not replayed. The air is still: the
particles move in the world frame as emitted (they do not inherit the emitter's velocity, as
the air a rotor accelerates starts at rest). The tracks are held at their first sample for
:data:`WARMUP_S` first, so the wake is established when the first sample is read, and at
their last once they end. The force of a sample is the particle system's force on the drone
over the particle window around it (``update_period_steps``), interpolated to the
sample's time.

The particle system's own discretisation applies as in any run: each emission (every
``emission_period_steps``) leaves from the pose at its start, with birth times spread over the
period, so a drone moving at v sheds its wake from points up to v·period behind where it is
(2.5 cm at 1.5 m/s with the defaults' 33 ms; params.py).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from bullet_swarm.constants import GRAVITY_MPS2, PHYSICS_HZ
from bullet_swarm.validation.flightlogs import DroneTrack
from bullet_swarm.validation.posed import Posed

#: Distance along x between the flights' rooms (m): far beyond a wake's lateral reach.
FLIGHT_SPACING_M = 12.0
#: Seconds the tracks are held at their first sample before it is read (the wake reaches
#: 2 m in 0.7 s; the flights' drones are within 0.8 m of each other).
WARMUP_S = 0.6


def track_at(track: DroneTrack, t_s: np.ndarray, attitude: bool = False
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position (k, 3) m, velocity (k, 3) m/s and body z axis (k, 3) of ``track`` at times
    ``t_s`` (k,) on its own clock: linear interpolation, held at the ends (velocity zero
    there). The axis is the track's with ``attitude`` (and a track that has one), else
    vertical."""
    vel = np.gradient(track.pos_m, track.t_s, axis=0)
    inside = (t_s >= track.t_s[0]) & (t_s <= track.t_s[-1])

    def at(x):
        return np.column_stack([np.interp(t_s, track.t_s, x[:, k]) for k in range(3)])

    axis = np.tile([0.0, 0.0, 1.0], (len(t_s), 1))
    if attitude and track.axis is not None:
        axis = at(track.axis)
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return at(track.pos_m), np.where(inside[:, None], at(vel), 0.0), axis


def tilt_quaternion(axis: np.ndarray) -> np.ndarray:
    """The rotation (…, 4) x, y, z, w that takes the vertical to the unit ``axis`` (…, 3) by
    the shortest way (no yaw about it): half-angle form of e3 × b, 1 + e3·b."""
    q = np.stack([-axis[..., 1], axis[..., 0], np.zeros(axis.shape[:-1]), 1.0 + axis[..., 2]],
                 axis=-1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def replay_forces(flights: Sequence[Sequence[DroneTrack]], *, airframe="crazyflie21",
                  params=None, seed: int = 0, warmup_s: float = WARMUP_S,
                  attitude: bool = True) -> list[np.ndarray]:
    """The particle system's force (d, n, 3) N, world frame, z up, on each of a flight's d
    drones at each of its n samples (its tracks' ``t_s``), for every flight of ``flights``
    (each a list of tracks on one time grid), all replayed together (module docstring).

    ``airframe``: every drone's (a name of ``agents.airframe`` or a CrazyflieParams);
    ``params``: the DownwashParams (default: the defaults, the particle cap raised to hold
    every drone's whole wake); ``attitude``: tilt the drones as their tracks' axes (else
    level)."""
    from bullet_swarm.models.quadrotor import QuadrotorFleet
    from bullet_swarm.physics.downwash.params import DownwashParams
    from bullet_swarm.physics.downwash.system import ParticleSystem
    from bullet_swarm.physics.world import World, agent_colors
    from bullet_swarm.validation.probe import airframe_named

    if not flights or any(not f for f in flights):
        raise ValueError("flights: at least one flight, each with at least one track")
    for f in flights:
        if any(len(tr.t_s) != len(f[0].t_s) or not np.array_equal(tr.t_s, f[0].t_s) for tr in f):
            raise ValueError("flights: the tracks of a flight must share one time grid")
    frame = airframe_named(airframe)
    n = sum(len(f) for f in flights)
    if params is None:
        params = DownwashParams().holding_wakes(n)
    dt = 1.0 / PHYSICS_HZ
    # a control tick of one particle window: the finest the forces are resolved, and every
    # tick holds one whole window (its impulse is booked when it starts)
    tick_steps = params.update_period_steps
    longest = max(f[0].t_s[-1] - f[0].t_s[0] for f in flights)
    ticks = int(np.ceil((warmup_s + longest) / (tick_steps * dt))) + 1
    sim_t = np.arange(ticks * tick_steps) * dt                 # each physics step's start
    pos = np.empty((len(sim_t), n, 3))
    vel, axis = np.empty_like(pos), np.empty_like(pos)
    k = 0
    for i, f in enumerate(flights):
        shift = np.array([FLIGHT_SPACING_M * i, 0.0, 0.0])
        for tr in f:
            pos[:, k], vel[:, k], axis[:, k] = track_at(tr, tr.t_s[0] - warmup_s + sim_t,
                                                        attitude)
            pos[:, k] += shift
            k += 1
    # the horizontal acceleration whose thrust vector m·(a + g·ẑ) lies along the axis (a
    # glitch of the log past 60° of tilt is commanded as 60°; the attitude loop limits it)
    tilt_cmd = GRAVITY_MPS2 * axis / np.maximum(axis[..., 2:3], 0.5)
    tilt_cmd[..., 2] = 0.0
    with World(physics_hz=PHYSICS_HZ) as world:
        fleet = QuadrotorFleet(world, pos[0], agent_colors(n), [frame] * n)
        fleet.add_force_source(Posed(world.client, fleet.body_ids, pos, vel,
                                     tilt_quaternion(axis)))
        system = ParticleSystem(world, fleet, params, seed=seed)
        fleet.add_force_source(system)
        force = np.empty((ticks, n, 3))
        for j in range(ticks):
            fleet.step(tilt_cmd[j * tick_steps], tick_steps * dt)
            impulse, _ = system.pop_tick_totals()
            force[j] = impulse / (tick_steps * dt)
    centre_t = (np.arange(ticks) + 0.5) * tick_steps * dt
    out, k = [], 0
    for f in flights:
        tau = f[0].t_s - f[0].t_s[0] + warmup_s
        per = np.empty((len(f), len(tau), 3))
        for m in range(len(f)):
            for c in range(3):
                per[m, :, c] = np.interp(tau, centre_t, force[:, k + m, c])
        out.append(per)
        k += len(f)
    return out
