"""ParticleSystem: the downwash of a quadrotor fleet as air particles, run in the physics loop.

Composes the particle state (particles.py), the cull (cull.py) and the hit tests (hits.py) into
a force source of the fleet (:class:`~bullet_swarm.models.base.ForceSource`: the fleet calls
:meth:`ParticleSystem.wrench` before each ``stepSimulation`` and adds the wrench it returns to
the rotors'), and keeps the books the log and the renderer read. Wiring::

    system = ParticleSystem(world, fleet, DownwashParams(), seed=0)
    fleet.add_force_source(system)     # after any source that moves bodies it should see

Time is cut into windows of ``update_period_steps`` physics steps, aligned on the fleet's step
index. At the first step of a window [t, t + W]:

1. every ``emission_period_steps``: drop the dead particles and emit the period's particles
   from every rotor with its current thrust and pose (``rate·period`` per rotor, a fractional
   credit carried over), with birth times spread over the period;
2. cull: only particles whose wake-up time has come are looked at; each gets its next one, and
   those whose swept segment over the window may pass within a drone's bounding sphere are
   ray-tested against the drones' collision shapes (cull.py, hits.py);
3. hits: each struck particle is removed; on a rotor disc it gives the rotor's thrust change,
   on the body its absorbed momentum (hits.py); the impulses on each drone become a force at
   its centre of mass and a torque (the window's impulse and its moment about the centre of mass,
   divided by the window's duration), constant over the window: the wrench returned at every
   step of it.

Positions are analytic in time (particles.py), so particles nobody looks at cost nothing but
one comparison per window. The drones' poses and velocities are the step state the fleet
passes in (read at the start of the physics step, or again after a source that moved bodies):
the system makes no PyBullet call but the ray tests. numpy's per-call overhead (µs) would
dominate the cost: the cull, the emission's steps, the compaction and the rays' outcome run
compiled (native.py) when a C compiler works, the rest favours few numpy calls on whole
arrays and plain Python for the per-drone bookkeeping.
"""

from __future__ import annotations

import functools
import math
import time

import numpy as np

from bullet_swarm.models.base import LogFields, StepState, Wrench
from bullet_swarm.physics.downwash import cull, hits, native
from bullet_swarm.physics.downwash.params import DownwashParams
from bullet_swarm.physics.downwash.particles import (ABSORBED, CHECK_T, CORE, DEATH_T, DX, DZ, FATE,
                                             MOMENTUM, U0, BIRTH_T, Particles,
                                             emission_constants, emit, speed_at, to_air_frame)
from bullet_swarm.rotations import quat_to_rotmat

_REASONS = ("expired", "ground", "hit", "obstacle", "capped")
#: DEATH_T, CHECK_T, FATE of an absorbed particle: dead now, never looked at again.
_ABSORBED_ROWS = np.array([[-np.inf], [np.inf], [ABSORBED]])
assert (DEATH_T, CHECK_T, FATE) == (DEATH_T, DEATH_T + 1, DEATH_T + 2)


def particle_cap(params: DownwashParams, n_drones: int) -> int:
    """The particles a fleet of ``n_drones`` may store: the larger of ``max_particles`` and
    ``max_particles_per_drone``·n (params.py)."""
    return max(params.max_particles, params.max_particles_per_drone * n_drones)


class ParticleSystem:
    """Air particles emitted by every rotor of ``fleet``, pushing the drones they hit: a
    :class:`~bullet_swarm.models.base.ForceSource` (add it with ``fleet.add_force_source``).

    Parameters
    ----------
    world : World
        The fleet's world (its client runs the ray tests).
    fleet : Fleet
        Emitters and targets; its rotor thrusts set the emission. Its capabilities must include
        rotors and force sources (TypeError otherwise).
    params : DownwashParams
    seed : int
        Seed of the numpy Generator that draws emission points, directions and times: the same
        seed and the same flight give identical particles and impulses.
    compiled : bool
        Use the compiled kernels (native.py) when a C compiler works; False: the numpy code
        always (the same particles, hits and impulses; ~2.3× the CPU time).

    Attributes
    ----------
    particles : Particles
        The particle state (struct of arrays).
    emitted : int
        Particles emitted so far (including a batch waiting to be born).
    removed : dict
        Particles gone so far, by reason: 'expired', 'ground' (reached z = 0 or struck the
        ground plane), 'hit' (absorbed by a drone), 'obstacle' (struck another body), 'capped'
        (dropped, oldest first, to stay within the cap, :func:`particle_cap`). Expired and
        grounded ones are counted when they are dropped, at the next emission.
    profile : dict
        CPU seconds spent in :meth:`wrench`'s windows ('update_s') and in their ray tests
        ('ray_s'), rays cast ('rays'), calls ('steps') and windows run ('windows'), for the
        benchmarks.
    """

    #: It only reads the state and returns a wrench.
    moves_bodies = False

    def __init__(self, world, fleet, params: DownwashParams = DownwashParams(),
                 seed: int = 0, compiled: bool = True) -> None:
        caps = fleet.capabilities
        if not (caps.rotors and caps.force_sources):
            raise TypeError(f"the downwash needs a fleet with rotors and force sources; "
                            f"{type(fleet).__name__} declares {caps}")
        self.world = world
        self.fleet = fleet
        self.params = params
        self.rng = np.random.default_rng(seed)
        self.particles = Particles(particle_cap(params, fleet.n))
        self._kernels = (native.compiled_kernels(self.particles, params.kernel_threads)
                         if compiled else None)
        if self._kernels is not None:
            self._window, self._compact = self._kernels.window, self._kernels.compact
        else:
            self._window = functools.partial(cull.window, self.particles)
            self._compact = self.particles.compact
        self.dt_s = 1.0 / world.physics_hz
        self._client = world.client
        self._body_ids = list(fleet.body_ids)
        # drone index of a body uid, −1 for any other body (the last entry, for larger uids)
        self._uid_to_drone = np.full(max(self._body_ids) + 2, -1, dtype=np.int64)
        self._uid_to_drone[self._body_ids] = np.arange(fleet.n)
        self._body_uid = np.asarray(self._body_ids, dtype=np.int64)
        # Each airframe emits from its own rotor positions (4, 3), body frame, with the
        # constants of its own propeller disc: its wake follows from its thrust alone.
        frames = fleet.airframes
        kinds = list(dict.fromkeys(frames))
        self._kind_rotors = [a.rotor_positions_m for a in kinds]
        self._kind_emission = [emission_constants(params, a.prop_radius_m) for a in kinds]
        self._kind_of = np.array([kinds.index(a) for a in frames], dtype=np.int64)
        # the bounding sphere of the cull and of a ray's restart past its emitter holds the
        # largest body (the Crazyflie's is within the default)
        self._cull_radius = max([params.cull_radius_m] + [a.bounding_radius_m for a in kinds])
        # each drone's rotor discs (hits.RotorDiscs): body-frame hubs, radius², 1/(2ρA)
        self._rotor_body = np.stack([a.rotor_positions_m for a in frames]) if frames else None
        radius = np.array([a.prop_radius_m for a in frames])
        self._disc_r2 = radius * radius
        self._inv_2rhoA = 1.0 / (2.0 * params.air_density_kgpm3 * math.pi * radius * radius)
        # the same, for the compiled absorption (None: every hit absorbed as by a plate)
        self._rotor_model = (native.RotorModel(self._rotor_body, self._inv_2rhoA,
                                               self._disc_r2, 2.0 * params.rotor_inflow_gain)
                             if params.rotor_model and self._rotor_body is not None else None)
        self._credit = 0.0
        # The moving air (bullet_swarm/physics/wind.py), or None: still air. See _start_window.
        self._air = fleet.air
        self._speed_floor = params.max_drone_speed_mps + (
            self._air.speed_bound_mps if self._air is not None else 0.0)
        self._speed_bound = self._speed_floor
        self._prev_pos: np.ndarray | None = None
        self._prev_step: int | None = None
        self._window_end = -1                  # step index at which the current window ends
        self._emit_end = -1
        self._wrench: Wrench = None            # this window's (forces_N, torques_Nm), world
        self._window_rot: np.ndarray | None = None     # the drones' attitudes at its start
        self._window_thrust: np.ndarray | None = None  # and their rotors' thrusts (n, 4) N
        n = fleet.n
        self._tick_impulse = np.zeros((n, 3))
        self._tick_hits = np.zeros(n, dtype=np.int64)
        self._total_impulse = np.zeros((n, 3))
        self._total_hits = np.zeros(n, dtype=np.int64)
        self._hit_steps = np.zeros(n, dtype=np.int64)
        self.emitted = 0
        self.removed = {reason: 0 for reason in _REASONS}
        self.profile = {"update_s": 0.0, "ray_s": 0.0, "rays": 0, "steps": 0, "windows": 0}

    # ----- read-outs -----
    @property
    def kernels(self) -> native.Kernels | None:
        """The compiled kernels it runs (their ``threads`` may be changed between steps: the
        same numbers on any number), or None: the numpy code."""
        return self._kernels

    @property
    def alive(self) -> int:
        """Number of live particles (born and not yet expired, grounded or absorbed)."""
        return len(self.particles.live())

    def positions_m(self) -> np.ndarray:
        """Positions of the live particles, (P, 3), world frame (a copy, for the renderer),
        at the end of the current window."""
        return self.particles.positions_m()

    def pop_tick_totals(self) -> tuple[np.ndarray, np.ndarray]:
        """Downwash impulse (n, 3) N·s and number of hits (n,) per drone since the last call.

        A window's impulse and hits are booked when it starts; windows are aligned on the step
        index, so with a control period that is a multiple of the window (12 steps and 2 at
        the defaults) every tick holds whole windows."""
        impulse, count = self._tick_impulse.copy(), self._tick_hits.copy()
        self._tick_impulse[:] = 0.0
        self._tick_hits[:] = 0
        return impulse, count

    def log_fields(self) -> LogFields:
        """The log arrays it adds: the impulse (n, 3) N·s and the hits (n,) per drone."""
        return {"downwash_impulse_Ns": (("n", 3), float), "downwash_hits": (("n",), int)}

    def log_row(self) -> dict[str, np.ndarray]:
        """:meth:`pop_tick_totals` under the names of :meth:`log_fields`: what was received
        since the last call (the loop calls it after each control tick's step)."""
        impulse, count = self.pop_tick_totals()
        return {"downwash_impulse_Ns": impulse, "downwash_hits": count}

    def totals(self) -> dict[str, np.ndarray]:
        """Since the start, per drone: 'impulse_Ns' (n, 3), 'impulse_down_Ns' (n,) (the
        downward component, −z), 'hit_time_s' (n,) (time during which downwash loads acted on
        it) and 'hits' (n,)."""
        return {"impulse_Ns": self._total_impulse.copy(),
                "impulse_down_Ns": -self._total_impulse[:, 2],
                "hit_time_s": self._hit_steps * self.dt_s,
                "hits": self._total_hits.copy()}

    # ----- the force source -----
    def wrench(self, fleet, step_index: int, state: StepState) -> Wrench:
        """The downwash wrench for physics step ``step_index``: world-frame forces (n, 3) N
        and torques (n, 3) N·m about the centres of mass of ``state``, or None when nothing
        hit. Starts a window if one is due (from ``state``'s poses and velocities); the
        window's wrench then holds for each of its steps."""
        if fleet is not self.fleet:
            raise ValueError("this ParticleSystem was built for another fleet")
        profile = self.profile
        profile["steps"] += 1
        if step_index >= self._window_end:     # (the other steps return the window's wrench)
            t0 = time.process_time()
            self._start_window(step_index, state)
            profile["update_s"] += time.process_time() - t0
        return self._wrench

    def _start_window(self, step_index: int, state: StepState) -> None:
        params, parts, dt = self.params, self.particles, self.dt_s
        period = params.update_period_steps
        steps = period - step_index % period               # aligned on the step index
        self._window_end = step_index + steps
        self._window_rot = None
        self._window_thrust = None
        t_start = step_index * dt
        t_end = t_start + steps * dt
        pos = state.positions_m
        twist = (state.velocities_mps, state.angular_velocities_radps)
        # In moving air the particles are stored in the air's frame (origins o − D(t_birth),
        # D = ∫W, wind.py): there they still move on straight lines, so the cull runs
        # unchanged on the drones' centres in that frame, c − D(t_start), which move at
        # v − W (the guard measures that speed), with the radius grown by the air's motion
        # over the window (the rays span the particles' world-frame motion, which adds
        # D(t) − D(t_start)). The rays go back to the world frame, and an absorbed particle
        # moves at its jet velocity plus W: the impulse m·(u·d + W − v_point) is the still-air
        # formula with the drone's velocity taken relative to the air.
        centres, radius, air = pos, self._cull_radius, self._air
        if air is not None:
            drift = (air.displacement_at_step_m(step_index),
                     air.displacement_at_step_m(step_index + steps))
            centres = pos - drift[0]
            moved = drift[1] - drift[0]
            radius = radius + math.sqrt(float(moved @ moved))
            twist = (twist[0] - moved / (t_end - t_start), twist[1])
        self._guard_speed_bound(centres, step_index, t_start)
        if step_index >= self._emit_end:
            every = params.emission_period_steps
            emit_steps = every - step_index % every
            self._emit_end = step_index + emit_steps
            parts.time_s = t_start
            expired, grounded = self._compact()
            self.removed["expired"] += expired
            self.removed["ground"] += grounded
            self._emit(state, step_index, t_start, emit_steps * dt)
        parts.time_s = t_end
        if air is not None:
            parts.drift_m, parts.air_mps = drift[1], moved / (t_end - t_start)
        self.profile["windows"] += 1

        self._wrench = None
        rays = self._window(centres, t_start, t_end, self._speed_bound, radius)
        if rays is None:
            return
        if air is not None:
            rays = rays._replace(start_m=rays.start_m + drift[0][:, None],
                                 end_m=rays.end_m + drift[1][:, None])
        struck = self._hit(state, twist, air is not None, rays)
        if struck is None:
            return
        impulse, moment, count = struck
        # constant over the window: its impulse and moment spread over its duration
        window_s = t_end - t_start
        self._wrench = (impulse / window_s, moment / window_s)
        hit = np.flatnonzero(count)
        self._tick_impulse += impulse
        self._tick_hits += count
        self._total_impulse += impulse
        self._total_hits += count
        self._hit_steps[hit] += steps

    def _guard_speed_bound(self, pos: np.ndarray, step_index: int, t_start: float) -> None:
        """Keep the schedule's drone-speed bound v above the drones' measured speed (the
        largest displacement of a centre of mass since the last window, per second: the very
        test points the schedule bounds).

        When a drone exceeds v/1.5, v is raised to twice its speed and every particle is
        looked at again now: the wake-up times were computed with the old bound (scaling
        them instead would miss the ones put to sleep for good, and the margin of one window
        of drone motion grows with v too). Raises are rare (the paper's scenarios fly below
        0.5 m/s against v = 2 m/s), so one full look each costs little. v returns towards
        ``max_drone_speed_mps`` as the drones slow."""
        pos = np.array(pos)                # (a copy: the state's rows are reused)
        if (self._prev_pos is not None and self._prev_step is not None
                and step_index > self._prev_step):
            gap = pos - self._prev_pos
            gap *= gap
            # (the sum of each row's three squares in order: the same as x² + y² + z²)
            largest = math.sqrt(float(gap.sum(axis=1).max()))
            fastest = largest / ((step_index - self._prev_step) * self.dt_s)
            v = self._speed_bound
            if 1.5 * fastest > v:
                self.particles.field(CHECK_T)[:] = t_start
                self._speed_bound = 2.0 * fastest
            else:
                self._speed_bound = max(self._speed_floor, min(v, 2.0 * fastest))
        self._prev_pos, self._prev_step = pos, step_index

    def _emit(self, state: StepState, step_index: int, t_start: float,
              period_s: float) -> None:
        self._credit += self.params.emission_rate_hz * period_s
        per_rotor = int(self._credit)
        self._credit -= per_rotor
        if per_rotor == 0:
            return
        thrust = self._thrusts()                                          # (n, 4)
        drone, rotor = np.nonzero(thrust > 0.0)
        if len(drone) == 0:
            return
        parts, kernels = self.particles, self._kernels
        total = len(drone) * per_rotor
        # compiled: the columns are written where they are stored (the oldest dropped first,
        # as append does), from the state in one call; else made, then appended
        direct = kernels is not None and total <= parts.capacity
        if direct:
            first, dropped = parts.reserve(total)
            self.removed["capped"] += dropped
        column = first if direct else 0
        batches = []
        kinds = (range(len(self._kind_rotors)) if len(self._kind_rotors) > 1 else (None,))
        for kind in kinds:                   # one emission per airframe (just one: all drones)
            if kind is not None:
                mine = self._kind_of[drone] == kind
                if not mine.any():
                    continue
                drone_k, rotor_k = drone[mine], rotor[mine]
            else:
                drone_k, rotor_k = drone, rotor
            k = 0 if kind is None else kind
            if direct and kernels is not None:
                assert self._rotor_body is not None     # a fleet with rotors has their positions
                kernels.emit(column, drone_k, rotor_k, state.raw, self._rotor_body, thrust,
                             per_rotor, t_start, period_s, step_index,
                             self._kind_emission[k], self.rng)
                column += len(drone_k) * per_rotor
                continue
            pos = state.positions_m
            rot = self._rotations(state.quaternions_xyzw)[drone_k]
            hubs = pos[drone_k] + (rot @ self._kind_rotors[k][rotor_k][:, :, None])[:, :, 0]
            # random emission times over the period: a continuous stream, not sheets
            birth = t_start + period_s * self.rng.random(len(drone_k) * per_rotor)
            batches.append(emit(hubs, rot, thrust[drone_k, rotor_k], drone_k,
                                thrust.sum(axis=1)[drone_k], per_rotor, birth, step_index,
                                self._kind_emission[k], self.rng, kernels))
        if direct:
            new = parts.data[:, first:first + total]
        else:
            new = batches[0] if len(batches) == 1 else np.concatenate(batches, axis=1)
        if self._air is not None:
            to_air_frame(new, self._air.displacement_m(new[BIRTH_T]))
        if not direct:
            self.removed["capped"] += parts.append(new)
        self.emitted += new.shape[1]

    def _thrusts(self) -> np.ndarray:
        """The rotors' thrusts (n, 4) N during the step before the window: read from the
        fleet once a window, for the emission and the rotor discs."""
        if self._window_thrust is None:
            self._window_thrust = self.fleet.rotor_thrusts_N()
        return self._window_thrust

    def _rotations(self, quats: np.ndarray) -> np.ndarray:
        """The drones' rotation matrices (n, 3, 3) from ``quats``, the attitudes at the
        window's start: computed once a window, for the emission and the rotor discs."""
        if self._window_rot is None:
            self._window_rot = quat_to_rotmat(quats)
        return self._window_rot

    def _discs(self, pos: np.ndarray, quats: np.ndarray) -> hits.RotorDiscs | None:
        """The drones' rotor discs now (hits.RotorDiscs), or None when every hit is absorbed
        as by a plate (``rotor_model`` off)."""
        if not self.params.rotor_model:
            return None
        assert self._rotor_body is not None         # a fleet with rotors has their positions
        rot = self._rotations(quats)                                     # (n, 3, 3)
        hubs = pos[:, None, :] + np.einsum("nij,nrj->nri", rot, self._rotor_body)
        v_i = np.sqrt(np.maximum(self._thrusts(), 0.0) * self._inv_2rhoA[:, None])
        return hits.RotorDiscs(hubs, rot[:, :, 2], self._disc_r2,
                               2.0 * self.params.rotor_inflow_gain * v_i)

    def _hit(self, state: StepState, twist: tuple[np.ndarray, np.ndarray], moving_air: bool,
             rays: cull.Rays):
        """Ray tests and impulses for the particles the cull found (cull.py), with the drones
        in ``state`` (their centres and attitudes), moving at ``twist`` (velocities, relative
        to the air when ``moving_air``, and angular velocities (n, 3)). Returns the window's
        impulse (n, 3), its moment about the centres of mass (n, 3) and the hits (n,) per
        drone, or None when nothing hit a drone. Vectors are (3, k) rows."""
        d, n, emitter = self.particles.data, self.fleet.n, rays.emitter
        pos = state.positions_m
        t_ray = time.process_time()
        uid, hit_pos = hits.cast(rays.start_m, rays.end_m, self._body_uid[emitter],
                                 pos[emitter].T, self._cull_radius, self._client,
                                 self.params.ray_threads)
        self.profile["ray_s"] += time.process_time() - t_ray
        self.profile["rays"] += len(uid)
        if uid.max() < 0:
            return None
        if self._kernels is not None:
            rotors = self._rotor_model
            window_impulse, moment, count, tally = self._kernels.absorb(
                uid, hit_pos, rays, self._uid_to_drone, self.world.ground_id, state.raw,
                twist[0] if moving_air else None, rotors,
                None if rotors is None else self._thrusts())
            self.removed["hit"] += int(tally[0])
            self.removed["ground"] += int(tally[1])
            self.removed["obstacle"] += int(tally[2])
            if tally[0] == 0:
                return None
        else:
            struck = np.flatnonzero(uid >= 0)
            if len(struck) == 0:
                return None
            discs = self._discs(pos, state.quaternions_xyzw)
            # absorbed by whatever it strikes first: dead from now on, never looked at again
            d[DEATH_T:FATE + 1, rays.rows[struck]] = _ABSORBED_ROWS
            uid = uid[struck]
            drone = self._uid_to_drone.take(uid, mode="clip")
            on = np.flatnonzero(drone >= 0)
            on_ground = int(np.count_nonzero(uid == self.world.ground_id))
            self.removed["hit"] += len(on)
            self.removed["ground"] += on_ground
            self.removed["obstacle"] += len(uid) - len(on) - on_ground
            if len(on) == 0:
                return None
            keep = struck[on]
            j, x, row = drone[on], hit_pos[:, keep], rays.rows[keep]
            direction, momentum = d[DX:DZ + 1, row], d[MOMENTUM, row]
            # the distance travelled at the hit point gives the particle's speed and mass
            s_hit = rays.s_end_m[keep] - ((rays.end_m[:, keep] - x) * direction).sum(axis=0)
            mass = momentum / speed_at(s_hit, d[U0, row], d[CORE, row])
            vel, omega = twist[0][j].T, twist[1][j].T      # (3, k): the drone of each hit
            lever = x - pos[j].T
            impulse = hits.absorbed_impulse_Ns(momentum, direction, mass, lever, vel, omega)
            if discs is not None:
                disc = hits.rotor_disc_of(x, j, discs)
                on_disc = np.flatnonzero(disc >= 0)
                impulse[:, on_disc] = hits.rotor_impulse_Ns(
                    impulse[:, on_disc], mass[on_disc], j[on_disc], disc[on_disc], discs)
            window_impulse, moment, count = hits.per_drone(j, impulse, lever, n)
        return window_impulse, moment, count
