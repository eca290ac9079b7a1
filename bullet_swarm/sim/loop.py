"""The control loop of a swarm run: the method, tick by tick.

Every control period T_s, for every agent: measured state -> field reference over the horizon
-> avoidance rows from its neighbours -> its own MPC -> acceleration command; then the model
(a registered fleet: point mass, quadrotor, ...) advances the world by T_s, with its force
sources (the downwash) acting at every physics step, and the tick is logged. This module
composes the pieces through their declared interfaces (bullet_swarm.models.base,
bullet_swarm.method.avoidance.AvoidanceMethod); each of them knows nothing of the others.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from bullet_swarm import registry
from bullet_swarm.method.avoidance import AvoidanceRows, right_hand_bias
from bullet_swarm.method.disturbance import DisturbanceObserver
from bullet_swarm.method.field import horizon_reference
from bullet_swarm.method.mpc import SwarmMPC, spare_threads
from bullet_swarm.models.base import Fleet
from bullet_swarm.physics.world import World, agent_colors
from bullet_swarm.scenario import Scenario
from bullet_swarm.sense import layer as sense
from bullet_swarm.sim import metrics, signals
from bullet_swarm.sim.log import TrajectoryLog
from bullet_swarm.sim.wake_band import WakeRegions


@dataclass
class TickInfo:
    """What observers (video, recorders, viewers) see after each tick: the state at ``t_s``
    (the end of the tick) and what the controllers decided during it. Observers only read.

    The minimum horizontal distance and the particles' positions are computed when an
    observer first asks for them, once per tick: most ticks fall between video frames,
    and their observers read neither."""

    t_s: float
    positions_m: np.ndarray
    velocities_mps: np.ndarray
    #: Returns the air particles alive, (P, 3) m; None when downwash is off.
    particle_positions: Callable[[], np.ndarray] | None = None
    #: The tick's decisions, at its start (t_s − T_s): each agent's avoidance rows
    #: (normals (n, N, M, d), offsets (n, N, M); NaN = empty), its reference over the
    #: horizon x_ref (n, N, 6) [p, v], its planned inputs (n, N, 3) m/s², and the state
    #: the plan starts from (n, 6) [p, v] (the plan's positions follow from
    #: bullet_swarm.method.mpc.prediction_matrices).
    rows: object = None
    reference: np.ndarray | None = None
    plan_mps2: np.ndarray | None = None
    plan_start: np.ndarray | None = None

    @cached_property
    def min_horizontal_distance_m(self) -> float:
        """The smallest horizontal distance between two agents at ``t_s``, m."""
        return metrics.min_horizontal_distance(self.positions_m)

    @cached_property
    def particles_m(self) -> np.ndarray | None:
        """The air particles alive at ``t_s``, (P, 3) m; None when downwash is off."""
        return None if self.particle_positions is None else self.particle_positions()


@dataclass
class SimResult:
    """A finished (or interrupted) run: the scenario as run, the per-tick log arrays
    (bullet_swarm.sim.log), the summary metrics (bullet_swarm.sim.metrics) and the body
    contacts (time s, agent i, agent j)."""

    scenario: Scenario
    log: dict
    summary: dict
    interrupted: bool
    wall_time_s: float
    contacts: list = field(default_factory=list)
    out_dir: Path | None = None  # the run folder, when the run was saved


#: The phases of a tick, timed (summary "phase_time_s"): the field reference, the avoidance
#: rows (neighbour search, ORCA, right-hand rule), the MPC solves, the model (physics, inner
#: loop, force sources such as the downwash) and the rest (log, contacts, observers).
PHASES = ("field", "avoidance", "mpc", "model", "log")


def make_particles(sc: Scenario, world: World, fleet: Fleet):
    """The air-particle downwash of a fleet with rotors, added to its force sources; None for
    a model without rotors (point masses emit nothing) or with ``downwash.enabled`` false."""
    caps = fleet.capabilities
    if not sc.downwash.enabled or not (caps.rotors and caps.force_sources):
        return None
    from bullet_swarm.physics.downwash.system import ParticleSystem
    particles = ParticleSystem(world, fleet, sc.downwash, seed=sc.seed)
    fleet.add_force_source(particles)
    return particles


def _check_rows(rows, name: str, n: int, horizon: int, slots: int, dims: int) -> None:
    """An avoidance method's rows have the shapes the MPC takes (a user's method may not)."""
    m = rows.offsets.shape[2] if rows.offsets.ndim == 3 else -1
    if (rows.offsets.shape[:2] != (n, horizon) or not 0 <= m <= slots
            or rows.normals.shape != (n, horizon, m, max(dims, 1)) and m > 0
            or len(rows.neighbours) != n):
        raise ValueError(f"avoidance method {name!r} returned normals {rows.normals.shape}, "
                         f"offsets {rows.offsets.shape}, neighbours {len(rows.neighbours)}: "
                         f"expected ({n}, {horizon}, M, {dims}), ({n}, {horizon}, M) with "
                         f"M <= avoidance.max_neighbours = {slots}, and {n}")


def _stop_avoiding(faults, rows: AvoidanceRows, bias: np.ndarray):
    """A drone that no longer avoids (bullet_swarm/sense/faults.py) gets no ORCA rows and
    no right-hand rule: it follows the field alone. Returns (rows, bias)."""
    off = ~faults.avoiding
    if not off.any():
        return rows, bias
    offsets = rows.offsets.copy()
    offsets[off] = np.nan
    bias = bias.copy()
    bias[off] = 0.0
    return AvoidanceRows(rows.normals, offsets, np.where(off, 0, rows.neighbours)), bias


class Observer(Protocol):
    """Something that watches the run (the video): called after every tick, closed at the end."""

    def __call__(self, info: TickInfo) -> None: ...
    def close(self) -> None: ...


def simulate(sc: Scenario, *, progress: bool = True,
             observers: Callable[[World, Fleet, np.ndarray], list[Observer]] | None = None,
             threads: int | None = None) -> SimResult:
    """Run the scenario for its duration. Ctrl-C (or a stop signal, bullet_swarm.sim.signals)
    stops it cleanly, during the setup too: the ticks done are kept.

    The parts are the ones the scenario names in the registries (bullet_swarm.registry): the
    curve, the avoidance method, the MPC's solver and the model. ``observers(world, fleet,
    colors)`` builds the observers once the bodies exist; they are closed however the loop
    ends (so a video file is always finalised). ``threads`` sets the MPC's solver threads
    (default: :func:`~bullet_swarm.method.mpc.spare_threads`; 1 inside a sweep).
    """
    curve = sc.curve
    n, dt, horizon = sc.agents.count, sc.mpc.T_s, sc.mpc.N
    n_ticks = int(round(sc.duration_s / dt))
    direction = sc.directions()
    avoidance = registry.AVOIDANCE.get(sc.avoidance.method).for_scenario(sc)
    dims, slots = avoidance.dims, sc.avoidance.max_neighbours
    radii_m = sc.agent_radii_m  # one number, or one per agent for mixed airframes
    # the overlap threshold of a pair is the sum of its footprint radii (one per airframe)
    footprint_m = (sc.footprint_radius_m if np.isscalar(radii_m)
                   else sc.footprint_radii_m())
    # What the controllers know: the true state, or (noise, messages, faults) the sensing
    # and communication layer's perception (bullet_swarm/sense).
    layer = sense.SenseLayer(sc) if sense.needed(sc) else None
    if layer is not None and not avoidance.uses_views:
        raise ValueError(f"avoidance method {sc.avoidance.method!r} does not take a "
                         "NeighbourView (uses_views is False): it cannot run with [sensing] "
                         "noise, [comms] or [[faults]]")
    # A video renders in a worker process, which then holds a core.
    video = observers is not None and sc.video.enabled
    if threads is None:
        threads = spare_threads(n, registry.SOLVERS.get(sc.mpc.solver),
                                busy_cores=1 if video else 0)
    u_prev = np.zeros((n, 3))
    observer = (DisturbanceObserver(n, 3, dt, sc.mpc.disturbance_tau_s, sc.mpc.u_max_mps2)
                if sc.mpc.disturbance_tau_s > 0.0 else None)
    lead = dt * np.arange(1, horizon + 1)[:, None]  # time ahead of each horizon step, s
    contacts: list = []
    interrupted, stopped_by = False, None
    bar = None
    if progress:
        import sys

        from tqdm import tqdm
        # In a log file (not a terminal) redraw every 5 s rather than 10 times a second.
        bar = tqdm(total=n_ticks, unit="tick", desc=sc.name, dynamic_ncols=True, leave=True,
                   mininterval=0.1 if sys.stderr.isatty() else 5.0)
    wall0 = time.perf_counter()
    watchers: list[Observer] = []
    setup_s = None
    log = TrajectoryLog(0, n)  # until the model's arrays are known (a stop during setup)
    particles = None
    clock = time.perf_counter
    phase_s = dict.fromkeys(PHASES, 0.0)
    try:
        controllers = SwarmMPC(sc.mpc, n, rows=slots, dims=dims, threads=threads)
        with World(physics_hz=sc.physics_hz) as world:
            colors = agent_colors(n)
            fleet = registry.MODELS.get(sc.model).make(world, sc, colors)
            particles = make_particles(sc, world, fleet)
            if any(f.kind == "rotor_loss" for f in sc.faults) and \
                    not fleet.capabilities.rotor_faults:
                raise ValueError(f"model {sc.model!r} cannot lose a rotor (its fleet's "
                                 "capabilities.rotor_faults is False): remove the rotor_loss "
                                 "faults or use model = 'quadrotor'")
            sources = [particles] if particles is not None else []
            extra = dict(fleet.log_fields())
            for source in sources:
                extra.update(source.log_fields())
            if layer is not None:
                extra.update(layer.log_fields())
            log = TrajectoryLog(n_ticks, n, extra)
            try:
                if observers is not None:
                    watchers = observers(world, fleet, colors)
                p, v = fleet.state()
                for tick in range(n_ticks):
                    t = tick * dt
                    c0 = clock()
                    model_row = fleet.log_row()
                    seen = None
                    if layer is not None:
                        seen = layer.perceive(tick, t, p, v)
                        for fault in seen.started:
                            if fault.kind == "rotor_loss":
                                fleet.fail_rotor(fault.agent, fault.rotor)
                        model_row.update(layer.log_row(seen))
                    pc, vc = (p, v) if seen is None else (seen.positions_m,
                                                          seen.velocities_mps)
                    ref = horizon_reference(curve, pc, t, horizon, dt, sc.field.v_r_mps,
                                            sc.field.k_f_per_m, direction)
                    here = ref.here
                    c1 = clock()
                    if seen is None:
                        bias = right_hand_bias(p, here.tangent, sc.avoidance, dims)
                        rows = avoidance.rows(p, v, sc.avoidance, radii_m,
                                              horizon, dt)
                    else:
                        bias = right_hand_bias(pc, here.tangent, sc.avoidance, dims,
                                               view=seen.view)
                        rows = avoidance.rows(pc, vc, sc.avoidance, radii_m,
                                              horizon, dt, view=seen.view)
                    _check_rows(rows, sc.avoidance.method, n, horizon, slots, dims)
                    if seen is not None:
                        rows, bias = _stop_avoiding(seen.faults, rows, bias)
                    x_ref = np.concatenate(
                        [ref.positions_m[:, 1:] + bias[:, None, :] * lead,
                         ref.velocities_mps[:, 1:] + bias[:, None, :]], axis=2)  # (n, N, 6)
                    c2 = clock()
                    res = controllers.solve(np.concatenate([pc, vc], axis=1), x_ref,
                                            rows.normals, rows.offsets, u_prev)
                    u = res.u_mps2
                    if seen is not None and seen.faults.frozen.any():
                        u = seen.faults.hold(u, pc, vc, sc.mpc.u_max_mps2)
                    c3 = clock()
                    # the MPC's command, less the disturbance it does not model (off: u)
                    sent = u if observer is None else observer.command(u, vc)
                    fleet.step(sent, dt)
                    u_prev = u
                    c4 = clock()
                    for source in sources:
                        model_row.update(source.log_row())
                    log.record(t_s=t, positions_m=p, velocities_mps=v, commands_mps2=sent,
                               reference_positions_m=ref.positions_m[:, 1],
                               reference_velocities_mps=here.velocity_mps,
                               curve_distance_m=here.distance_m, curve_point_m=here.closest_m,
                               s_star_rad=here.s_star,
                               mpc_time_s=res.solve_time_s,
                               slack_mps=res.slack_max_mps, solver_ok=res.success,
                               neighbours=rows.neighbours, **model_row)
                    p_next, v_next = fleet.state()
                    for pair in fleet.contacts(p_next):
                        contacts.append((t + dt, *pair))
                    if watchers:
                        info = TickInfo(t + dt, p_next, v_next,
                                        particles.positions_m if particles is not None
                                        else None, rows=rows, reference=x_ref,
                                        plan_mps2=res.u_plan_mps2,
                                        plan_start=np.concatenate([p, v], axis=1))
                        for obs in watchers:
                            obs(info)
                    p, v = p_next, v_next
                    if tick == 0:  # bodies, observers and the functions compiled on first use
                        setup_s = time.perf_counter() - wall0
                    if bar is not None:
                        bar.update(1)
                    c5 = clock()
                    if tick:  # the first tick compiles and loads: it is setup (setup_time_s)
                        for phase, seconds in zip(PHASES, (c1 - c0, c2 - c1, c3 - c2,
                                                           c4 - c3, c5 - c4)):
                            phase_s[phase] += seconds
            finally:
                if bar is not None:
                    bar.close()
                with signals.deferred():  # a stop signal now must not cut the video short
                    for obs in watchers:
                        try:
                            obs.close()
                        except KeyboardInterrupt as exc:  # a plain Ctrl-C while finalising:
                            interrupted = True  # the observer closed, then passed it on
                            stopped_by = stopped_by or signals.signal_name(exc)
    except KeyboardInterrupt as exc:
        interrupted, stopped_by = True, signals.signal_name(exc)
    arrays = log.arrays()
    regions = WakeRegions.of(sc.airframes(), sc.downwash, sc.avoidance.wake_force_fraction)
    summary = metrics.summarise(arrays, footprint_m, dt, exclude_crashed=bool(sc.faults),
                                wake_regions=regions, reference_speed_mps=sc.field.v_r_mps)
    summary["downwash"] = particles is not None
    summary["interrupted"] = interrupted
    summary["stopped_by"] = stopped_by  # the signal's name (SIGINT, SIGTERM, SIGHUP) or None
    summary["contacts"] = len(contacts)  # (tick, pair) samples in contact
    summary["collision_pairs"] = sorted({(int(i), int(j)) for _, i, j in contacts})
    if sc.faults:
        summary["faults"] = metrics.fault_metrics(arrays, sc.faults, footprint_m,
                                                  dt, contacts)
    if layer is not None:
        summary.update(layer.summary())
    wall = time.perf_counter() - wall0
    summary["wall_time_s"] = wall
    summary["setup_time_s"] = setup_s
    summary["real_time_factor"] = summary["duration_s"] / wall if wall > 0 else None
    # wall time of the loop's phases, summed over the ticks after the first
    summary["phase_time_s"] = phase_s
    if particles is not None:  # CPU time of the downwash, inside the model's phase
        summary["phase_time_s"]["downwash_cpu"] = particles.profile["update_s"]
    return SimResult(sc, arrays, summary, interrupted, wall, contacts)
