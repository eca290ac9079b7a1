"""Every setting of the air-particle downwash model, in one frozen dataclass, with its source.

The physics behind the defaults (docs/downwash.md has the derivation and the comparison):

* **Emission** (momentum theory, docs/method.md §6.1): a rotor of thrust T and disc area A = πR²
  induces v_i = sqrt(T / (2ρA)) at the disc and 2·v_i in the fully contracted wake. Particles
  leave at u0 = ``emit_speed_factor``·v_i, each carrying the axial momentum T / rate, so the
  particles' axial momentum flux is exactly the thrust whatever the rate or speed.
* **Transport** (turbulent round jet): past a core length s_c the centre-line speed falls as
  u = u0·s_c/s, with s_c from the jet's decay constant B: u_c(z) = B·sqrt(4J/(πρ))/z for a jet
  of momentum flux J (the emitting drone's total thrust). Each particle's momentum is conserved
  while its speed falls: its mass grows by entrainment of still air, m = p/u.
* **Spread**: directions are Gaussian about the rotor axis with the wake's spreading rate
  (momentum-flux profile of the self-similar jet), truncated to a cone. A rotor's wake spreads
  about twice as fast as a nozzle jet (S = 0.19 against 0.094): below ≈ 0.3 m the wake's
  width is set by where its particles leave the four discs, beyond it by the spread, and the
  push on a drone below falls as the flights' does (docs/validation.md).

Sources: Hussein, Capp & George, "Velocity measurements in a high-Reynolds-number,
momentum-conserving, axisymmetric, turbulent jet", J. Fluid Mech. 258 (1994): B = 5.8,
S = dr_½/dz = 0.094 for a nozzle jet (also Pope, *Turbulent Flows*, 2000, Table 5.1), about
half a rotor wake's (Jain et al., "Modeling of aerodynamic disturbances for proximity flight
of multirotors", ICUAS 2019; the default S = 0.19, wake_shape.py); Bauersfeld et al.,
"Robotics meets Fluid Dynamics: A Characterization of the Induced Airflow below a Quadrotor as
a Turbulent Jet", RA-L 2024 (arXiv 2403.13321): the quadrotor's combined wake is such a jet
beyond ≈ 2.5 drone diameters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from bullet_swarm.config import PYTHON_SOURCE, ScenarioError, Section, option
from bullet_swarm.wake_shape import (AIR_DENSITY_KGPM3, EMIT_SPEED_FACTOR, JET_DECAY_CONSTANT,
                                     JET_SPREADING_RATE, LIFETIME_S, ROTOR_INFLOW_GAIN,
                                     SCATTER_HALF_ANGLE_DEG, spread_sigma)

#: The most threads the compiled particle kernels may run on (``kernel_threads``'s bound).
KERNEL_THREADS_MAX = 16


@dataclass(frozen=True)
class DownwashParams(Section):
    """Settings of :class:`~bullet_swarm.physics.downwash.system.ParticleSystem` (SI units):
    the scenario's ``[downwash]`` section. Validated when made (bullet_swarm.config)."""

    enabled: bool = option(True, "air-particle downwash (models with rotors only; point masses "
                           "emit nothing)")

    # --- air ---
    air_density_kgpm3: float = option(AIR_DENSITY_KGPM3, "air density, kg/m³", lo=0.0, hi=10.0,
                                      lo_open=True)
    """ISA sea-level density ρ, used for v_i = sqrt(T/(2ρA)) and the jet's centre-line law."""

    # --- emission ---
    emission_rate_hz: float = option(430.0, "particles per second per rotor (CoppeliaSim: 430); "
                                     "sets the shot noise, not the force", lo=1.0, hi=1e5)
    """Particles per second per rotor, CoppeliaSim's figure. The mean forces do not depend on
    it (each particle carries T/rate of axial momentum, 0.15 mN·s in hover); it sets the shot
    noise: a drone held 0.3 m below another takes 4.3 hits per physics step and its downward
    force varies by 21 % (standard deviation) from one 4-step window to the next; a free drone
    sinking into the wake wobbles by ≈ 10° (3.5° at 2000/s; docs/downwash.md). The cost
    grows with it (bench/particle_speed.py, 8 drones hovering in the paper layout: 80 µs per
    physics step at 250/s, 96 at 430, 148 at 1000)."""
    lifetime_s: float = option(LIFETIME_S, "particle lifetime, s (the wake then reaches about 2 m)",
                               lo=0.0, hi=10.0, lo_open=True)
    """Age at which a particle is dropped. CoppeliaSim uses 0.5 s, but its particles never slow
    down; ours slow as the jet does and travel s = sqrt(2·u0·s_c·t − s_c²) = 2.0 m below a
    hovering Crazyflie in 0.7 s (1.7 m in 0.5 s), the largest vertical separation of the
    paper's scenario (its curve spans z = 0.5…2.5 m). There the centre-line speed is 1.5 m/s
    and a drone below still feels 5 % of the upper drone's thrust (bench/downwash_profile.py):
    a longer lifetime would reach farther at a cost about linear in it."""
    max_particles: int = option(20_000, "cap on the particles stored, at least (the oldest go "
                                "first; see max_particles_per_drone)", lo=1, hi=10_000_000)
    """Cap on the particles stored (all drones), at least: the cap is the larger of this and
    ``max_particles_per_drone`` times the number of drones. When emission would exceed it the
    oldest particles (the far wake, which pushes least) are dropped, so the thrust is always
    emitted. Eight drones hovering high above the ground keep 8·4·rate·lifetime ≈ 9600 alive;
    near the ground far fewer (the paper's start positions: ≈ 5500)."""
    max_particles_per_drone: int = option(2_500, "cap on the particles stored per drone of the "
                                          "fleet (the cap is the larger of the two)",
                                          lo=1, hi=100_000)
    """The cap grows with the fleet: a drone hovering high above the ground keeps
    4·rate·lifetime ≈ 1204 particles alive at the defaults and stores ≈ 1320 (plus a batch
    waiting to be born and the dead awaiting removal), so 2500 leaves room for twice that;
    raise it with the rate or the lifetime (a rate of 1000/s keeps 2800 alive per drone), and
    with ``speed_profile``, which keeps about 1.8 times as many alive (≈ 2200 per drone: near
    the cap, past which the oldest are dropped).
    Memory: 168 bytes per particle stored (21 float64 fields, particles.py) plus 16 of the
    compiled kernels' buffers, allocated for the whole cap (the pages are touched as
    particles fill them): 1024 drones at the defaults, 2.56 million particles, ≤ 470 MB.
    8 drones: 20 000, the former fixed default."""
    update_period_steps: int = option(4, "physics steps per particle window", lo=1, hi=1000)
    """The particles are moved and tested in windows of this many physics steps: each window's
    swept segments (old → new position over the window) are ray-tested against the drones'
    poses at its start, and its hits' impulses act as constant forces F = Δp/window over the
    window's steps. The impulses are exact; only their timing is resolved to the window:
    16.7 ms at 240 Hz, the motors' time constants (12.5 ms up, 25 ms down) and less than half
    a particle's transit to a drone 0.3 m below (37 ms). The cost of a window is mostly fixed
    (one compiled cull over the particles due, one ray batch, some twenty numpy calls), so it
    is the lever on speed: bench/particle_speed.py measures 1.4× less CPU per physics step at
    4 than at 2, 3.5× less than at 1 (paper layout). 1: every physics step, as the
    momentum-transfer model is usually written."""
    emission_period_steps: int = option(8, "physics steps per emission (a multiple of "
                                        "update_period_steps)", lo=1, hi=1000)
    """Emission runs every this many physics steps (a multiple of ``update_period_steps``), for
    the whole period at once: the particles get birth times spread over the period (they wait
    on the disc until then), and the pose and thrust at the period's start. 8 steps is 33 ms
    at 240 Hz, shorter than the control period (50 ms), over which the thrust set-point is
    held; in hover or cruise at 0.5 m/s the pose moves by < 17 mm, less than a rotor radius."""
    emit_speed_factor: float = option(EMIT_SPEED_FACTOR, "emission speed / induced velocity",
                                      lo=0.0, hi=10.0, lo_open=True)
    """u0 = factor · v_i. 2 is the far-wake speed of momentum theory; the wake reaches it within
    about one rotor radius, less than a particle travels in one 240 Hz step (33 mm)."""

    # --- transport: the turbulent round jet (Hussein et al. 1994) ---
    jet_decay_constant: float = option(JET_DECAY_CONSTANT,
                                       "jet decay constant B (Hussein et al. 1994)",
                                       lo=0.0, hi=100.0, lo_open=True)
    """B in u_c(z) = B·sqrt(4J/(πρ))/z (equivalently u_c/U_j = B·d/z for a nozzle jet). For a
    hovering Crazyflie (J = 0.265 N) the core length s_c = B·sqrt(4J/(πρ))/u0 is 0.38 m."""
    jet_spreading_rate: float = option(JET_SPREADING_RATE,
                                       "the wake's spreading rate S = dr_1/2/dz (a rotor "
                                       "wake: 2x a nozzle jet's 0.094)",
                                       lo=0.0, hi=1.0, lo_open=True)
    """S = dr_½/dz, the growth of the half-velocity radius. The self-similar momentum-flux
    profile ρu² ∝ exp(−2 ln2 (r/r_½)²) is a Gaussian of standard deviation S·z/(2√ln2) per
    lateral axis, so particle directions are drawn Gaussian with that angular spread (6.5°).
    0.19, twice the round nozzle jet's 0.094 (Hussein et al. 1994), as rotor wakes spread
    (wake_shape.JET_SPREADING_RATE has the sources). With 0.094 the wake of a Crazyflie stays
    as wide as its four rotors (σ₀ = 3.5 cm) down to 0.6 m, entrainment keeps the mass flux
    through the lower drone's rotors up, and the modelled push stays flat to 0.65 m where the
    flights' falls by 40 % (docs/validation.md)."""
    speed_profile: bool = option(False, "each particle moves at the self-similar jet's speed "
                                 "at its angle, u/u_c = exp(-ln2 (tan(theta)/S)^2), so the "
                                 "mass flux profile is exp(-ln2 eta^2); false: every particle "
                                 "at the centre-line speed")
    """The speed across the wake. The self-similar round jet's velocity profile is
    u/u_c = exp(−ln2 η²), η = r/r_½ (Hussein et al. 1994; Pope, Turbulent Flows, §5.2): its
    momentum flux ρu² falls as exp(−2 ln2 η²), which the directions' Gaussian gives, but its
    mass flux ρu only as exp(−ln2 η²), √2 wider. False (the calibrated default): every particle
    moves at the centre-line speed, so off the axis the particles carry the right momentum flux
    but too little mass, and a rotor's push (per kilogram crossing it, hits.py) is understated
    by exp(−ln2 η²). True: a particle whose direction has the tangent t = tan θ gets the core
    length f·s_c, f = exp(−ln2 (t/S)²) = exp(−t²/(4σ²)): it leaves the disc at u0 as every
    particle does (momentum theory's uniform far wake: the emitted mass flux stays ρ·A·v_i),
    and beyond f·s_c its speed is u0·f·s_c/s = f·u_c(s), the self-similar profile at
    η = t/S. Its momentum is unchanged, so the momentum flux through a plane is still the
    thrust; its mass m = p/u is 1/f times larger. Needs its own κ (docs/validation.md). The
    wake feed-forward's prediction and the wake band (method/wake_force.py) model the
    default, not this profile: with it on they no longer match the particles."""
    scatter_half_angle_deg: float = option(SCATTER_HALF_ANGLE_DEG,
                                           "cone of the particle directions, degrees",
                                           lo=0.0, hi=60.0, lo_open=True)
    """Cone around the rotor axis to which the Gaussian directions are truncated (3.1 standard
    deviations: 0.8 % of the momentum would lie outside). CoppeliaSim scatters uniformly over
    30°, which spreads the wake about six times wider than the jet measurements."""

    # --- hits ---
    rotor_model: bool = option(True, "a particle that crosses a rotor disc changes the rotor's "
                               "thrust (blade-element momentum theory); false: every hit is "
                               "absorbed as by a flat plate")
    """What a hit on a rotor disc gives (hits.py): the thrust change of a rotor whose inflow
    the particle increases, −2κ·v_i·m along the rotor axis. False: the particle is absorbed
    as by a flat plate, m·(v_particle − v_point), as on the drone's body (the model before
    the calibration against flights, 2.4–3.4 times too strong below 0.5 m: docs/validation.md)."""
    rotor_inflow_gain: float = option(ROTOR_INFLOW_GAIN, "κ: the rotor's relative thrust "
                                      "change per relative inflow, ΔT/T = −κ·w/v_i (fitted to "
                                      "flights)",
                                      lo=0.0, hi=1.0)
    """κ in ΔT/T = −κ·w/v_i, the first-order thrust change of a rotor at fixed speed whose
    axial inflow grows by w (hits.py). Fitted (least squares, one parameter) to the
    interaction force measured on a Crazyflie 2.1 below another in the Neural-Swarm flights
    (Shi et al., ICRA 2020 / T-RO 2021), folder swap_ss of 2020-06-16 only, on-axis and
    off-axis bins, Δz 0.2–0.45 m, with the rotor wake's spread S = 0.19
    (bench/downwash_validation.py; docs/validation.md gives the fit's spread over flights and
    the held-out folders): 0.478, 0.42 ± 0.09 flight by flight. Blade-element theory puts it at
    (σa/4)/(4λ_i + σa/4): for the Crazyflie's 2-blade, 46 mm propeller (solidity σ ≈ 0.17,
    lift slope a ≈ 5.7 /rad, hover inflow λ_i = v_i/ΩR ≈ 0.11) about 0.34, so the fit is
    the physically expected size, not a free scale."""
    cull_radius_m: float = option(0.075, "bounding sphere of a drone for the ray-test cull, m",
                                  lo=0.0, hi=10.0, lo_open=True)
    """Bounding sphere of a drone for the cull before the ray tests: the farthest point of
    the Crazyflie's collision shape is 0.064 m from its centre of mass (rotor tip), plus 11 mm
    for the drone's own motion during one physics step (2.6 m/s)."""
    max_drone_speed_mps: float = option(2.0, "floor of the drone-speed bound of the wake-up "
                                        "schedule, m/s", lo=0.0, lo_open=True)
    """Floor of the drone-speed bound v of the particles' wake-up schedule (cull.py): a drone
    must cover the gap to a particle's path at no more than v, so a particle is not looked at
    again before then. The bound follows the drones: when one is measured faster than v/1.5, v
    becomes twice its speed and every particle is looked at again, so the schedule stays
    conservative whatever the flight (tests: bit-for-bit the hits of looking at every particle
    in every window); v returns to this floor as the drones slow. 2 m/s is four times the swarm
    scenarios' speed limit. The floor changes no hit, only the work: in the paper layout
    (hovering) ~1200 particles are looked at per window at 2 m/s, ~760 at 1 and ~510 at 0.5
    (~230 of them newly emitted), for 100, 95 and 92 µs of particle work per physics step
    with the compiled cull (bench/particle_speed.py): not worth a tighter floor."""
    ray_threads: int = option(1, "threads for PyBullet's ray batches (0: all)", lo=0, hi=256)
    """Threads PyBullet may use for ``rayTestBatch`` (1: the machine's cores belong to the
    physics and the other agents; the batches are small)."""
    kernel_threads: int = option(0, "threads for the compiled particle kernels (0: one plus "
                                 "one per core other processes leave free, measured)",
                                 lo=0, hi=KERNEL_THREADS_MAX)
    """Threads the compiled cull and emission may run on (native.py). Their work is cut into
    chunks by its size alone, so any number gives the same particles, rays and forces. 0: the
    calling thread plus one per core the other processes leave free, measured every half
    second as the run goes (machine.FreeCores): a second core helps the large swarms when it
    is idle and is left alone when another process holds it."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.emission_period_steps % self.update_period_steps:
            raise ScenarioError(PYTHON_SOURCE, "emission_period_steps",
                                self.emission_period_steps, "must be a positive multiple of "
                                f"update_period_steps ({self.update_period_steps})")

    def holding_wakes(self, drones: int, margin: float = 1.5) -> DownwashParams:
        """These settings with ``max_particles`` raised to hold the whole wake of ``drones``
        quadrotors, four rotors each emitting ``emission_rate_hz`` for ``lifetime_s``, times
        ``margin`` (the probes' and replays' cap: no particle is dropped for room)."""
        return replace(self, max_particles=int(margin * drones * 4 * self.emission_rate_hz
                                               * self.lifetime_s))

    # --- derived figures ---
    @property
    def spread_sigma(self) -> float:
        """Standard deviation of the direction's lateral tangent, per axis: S / (2·sqrt(ln 2))."""
        return spread_sigma(self.jet_spreading_rate)

    @property
    def scatter_tan(self) -> float:
        return math.tan(math.radians(self.scatter_half_angle_deg))
