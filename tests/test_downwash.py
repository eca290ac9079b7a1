"""Air-particle downwash: momentum bookkeeping, the force profile below a hovering drone, the
downwash problem for a drone below, off-centre torques, particle removal, reproducibility."""

from __future__ import annotations

import copy
import functools
import math

import numpy as np
import pytest

from bullet_swarm.physics.downwash import DownwashParams
from bullet_swarm.physics.downwash.particles import Particles
from bullet_swarm.physics.downwash.system import ParticleSystem
from bullet_swarm.physics.downwash.particles import BIRTH_STEP, BIRTH_T, CHECK_T
from bullet_swarm.physics.downwash import cull, particles as pt
from bullet_swarm.models.quadrotor import CrazyflieParams, QuadrotorFleet
from bullet_swarm.rotations import quat_to_rotmat
from bullet_swarm.physics.world import World, agent_colors
from pinning import Pin

PARAMS = CrazyflieParams()
DEFAULTS = DownwashParams()
DT_S = 1.0 / 240.0
#: Outer position loop of the tests (as in tests/test_quadrotor.py): a = KP·e − KD·v.
KP, KD = 6.0, 4.0
#: A window of the particle system, in seconds: read-outs are exact at its end.
WINDOW_S = DEFAULTS.update_period_steps * DT_S


@pytest.fixture
def world():
    with World(physics_hz=240.0) as w:
        yield w


def make(world: World, positions, pinned=(), params: DownwashParams = DEFAULTS, seed: int = 0,
         compiled: bool = True):
    """Fleet at ``positions`` with particles; drones in ``pinned`` are sensors: their base is
    put back at its start, level and at rest, before every physics step (a force source that
    moves bodies, added before the particles, so they are tested at that pose)."""
    positions = np.asarray(positions, dtype=float)
    fleet = QuadrotorFleet(world, positions, agent_colors(len(positions)))
    if pinned:
        fleet.add_force_source(Pin(world.client, positions, pinned))
    system = ParticleSystem(world, fleet, params, seed=seed, compiled=compiled)
    fleet.add_force_source(system)
    return fleet, system


def hold_step(fleet: QuadrotorFleet, setpoints: np.ndarray, duration_s: float = 0.05) -> None:
    pos, vel = fleet.state()
    fleet.step(KP * (setpoints - pos) - KD * vel, duration_s)


# ----- momentum -----

@pytest.mark.parametrize("params, warmup_s", [(DEFAULTS, 0.3),
                                              (DownwashParams(speed_profile=True), 0.6)],
                         ids=["centre-line speed", "speed profile"])
def test_emitted_momentum_flux_equals_thrust_and_is_conserved_downstream(world, params,
                                                                         warmup_s):
    """Measured from the particles themselves (mass × velocity), not from the emission rule:
    at emission, Σ m·v_z per second equals the thrust (5 %); 0.5 m lower, the momentum flux
    through a horizontal slab of thickness h, Σ m·v_z²/h, still does: the jet slows but
    entrains air. (About 2000 particles cross per second: the flux estimate's noise is
    ~2 %.) The emitter never receives its own particles. With the jet's speed profile the
    off-axis particles are slower and heavier (tests/test_downwash_profile.py) and the flux is
    the same; their wake needs longer to be steady at 0.5 m (0.6 s)."""
    start = np.array([[0.0, 0.0, 2.0]])
    fleet, system = make(world, start, params=params)
    hold_step(fleet, start, warmup_s)   # the wake reaches 0.5 m; a multiple of the emission period
    parts = system.particles
    counted = set(parts.field(BIRTH_STEP).tolist())
    emitted_Ns, thrust_Ns, flux_N = 0.0, 0.0, []
    plane_z, slab_m = start[0, 2] - 0.5, 0.2
    for _ in range(int(round(1.0 / WINDOW_S))):
        hold_step(fleet, start, WINDOW_S)
        thrust_Ns += fleet.rotor_thrusts_N().sum() * WINDOW_S
        batch = parts.field(BIRTH_STEP)
        for step in set(batch.tolist()) - counted:               # each emission batch once
            new = np.flatnonzero(batch == step)
            emitted_Ns -= (parts.masses_kg(new) * parts.velocities_mps(new)[:, 2]).sum()
            counted.add(step)
        in_slab = np.abs(parts.positions_m()[:, 2] - plane_z) < slab_m / 2
        v_z = parts.velocities_mps()[in_slab, 2]
        flux_N.append((parts.masses_kg()[in_slab] * v_z * v_z).sum() / slab_m)
    assert emitted_Ns == pytest.approx(thrust_Ns, rel=1e-9)  # exact by construction: 9e-16
    assert np.mean(flux_N) == pytest.approx(thrust_Ns / 1.0, rel=0.05)
    assert system.totals()["hits"][0] == 0


def test_particles_leave_along_the_tilted_rotor_axis(world):
    """A drone held at a steady tilt (lateral acceleration command) blows along its own −body
    z: the emitted particles' mean direction is within 1° of it (the scatter is symmetric)."""
    fleet, system = make(world, np.array([[0.0, 0.0, 3.0]]))
    command = np.array([[3.0, -2.0, 0.0]])
    fleet.step(command, 0.6)                                     # tilt settled (test_quadrotor)
    fleet.step(command, DEFAULTS.emission_period_steps * DT_S)
    parts = system.particles
    new = np.flatnonzero(parts.field(BIRTH_STEP) == parts.field(BIRTH_STEP).max())
    mean_dir = parts.velocities_mps(new).mean(axis=0)
    axis = -quat_to_rotmat(fleet.attitude_quat())[0, :, 2]
    angle = math.degrees(math.acos(mean_dir @ axis / np.linalg.norm(mean_dir)))
    assert angle < 1.0, angle
    assert math.degrees(math.acos(-axis[2])) > 15.0                # it was tilted


# ----- the force below a hovering drone -----

#: (vertical distance, horizontal offset) of each sensor below its own hovering drone.
SENSORS = [(0.3, 0.0), (0.3, 0.05), (0.3, 0.1), (0.6, 0.0), (1.0, 0.0),
           (0.3, 0.5), (0.6, 0.5), (1.0, 0.5)]


def test_force_on_a_sensor_below_falls_with_offset_and_distance_and_is_bounded(world):
    """Each sensor (a drone whose base is put back every step, so it cannot move) sits below
    its own hovering drone; the pairs are 3 m apart and do not interact. The time-averaged
    downward force is largest straight below, falls with the horizontal offset and, by 1 m,
    with the vertical distance, never exceeds the thrust of the drone above (momentum-flux bound), and
    at 0.5 m to the side it is below 1 % of the peak up to 1 m down."""
    uppers = np.array([[3.0 * i, 0.0, 2.0] for i in range(len(SENSORS))])
    sensors = uppers - np.array([[-dx, 0.0, dz] for dz, dx in SENSORS])
    n = len(SENSORS)
    fleet, system = make(world, np.vstack([uppers, sensors]), pinned=range(n, 2 * n))
    setpoints = np.vstack([uppers, sensors])
    for _ in range(8):                                            # 0.4 s: the wake arrives
        hold_step(fleet, setpoints)
    system.pop_tick_totals()
    thrust, ticks = np.zeros(n), 40                               # 2 s
    for _ in range(ticks):
        hold_step(fleet, setpoints)
        thrust += fleet.rotor_thrusts_N()[:n].sum(axis=1) / ticks
    impulse, _ = system.pop_tick_totals()
    force = dict(zip(SENSORS, -impulse[n:, 2] / (ticks * 0.05)))
    peak = force[(0.3, 0.0)]
    assert peak > 0.2 * thrust[0], force                         # a strong, measurable push
    assert force[(0.3, 0.0)] > force[(0.3, 0.05)] > force[(0.3, 0.1)], force
    # on the axis the rotor model's push stays near its 0.3 m value down to 0.6 m (the mass
    # flux the lower rotors take in, not the jet's speed, sets it), then falls as the jet
    # widens past the drone (the flights fall by a third over 0.3–0.6 m: docs/validation.md)
    assert force[(0.3, 0.0)] > force[(1.0, 0.0)] > 0.0, force
    assert force[(0.6, 0.0)] > force[(1.0, 0.0)], force
    assert all(f <= t for f, t in zip(force.values(), thrust)), (force, thrust)
    for dz in (0.3, 0.6, 1.0):
        assert force[(dz, 0.5)] < 0.01 * peak, force
    # the sensors are level and centred, so the push is vertical
    assert np.abs(impulse[n:, :2]).max() < 0.05 * np.abs(impulse[n:, 2]).max()


# ----- the downwash problem -----

def test_a_drone_below_another_sinks_and_recovers_but_not_when_beside_it(world):
    """Free drones, each holding its start position with the PD loop (a = 6 e − 4 v). Pair A:
    one drone 0.3 m above the other. Pair B, 5 m away: 0.5 m apart horizontally.

    Below the PD's stiffness m·KP = 0.16 N/m, a steady downward force F shifts the lower
    drone by F/(m·KP); the wake still pushes with ≥ 25 % of the thrust 1 m down (the profile
    test), so the drop is tens of centimetres: assert more than 10 cm (ten times the hover
    tolerance of tests/test_quadrotor.py), and that it matches the measured downwash force
    through that stiffness (25 %). When the upper drone moves 1.5 m aside, the lower one
    returns to within 2 cm; drone B below never leaves 1 cm of its set-point."""
    start = np.array([[0.0, 0.0, 1.3], [0.0, 0.0, 1.0], [5.0, 0.0, 1.3], [5.5, 0.0, 1.0]])
    fleet, system = make(world, start)
    setpoints = start.copy()
    worst_b = 0.0
    for _ in range(50):                                           # 2.5 s: settle under the wake
        hold_step(fleet, setpoints)
        worst_b = max(worst_b, float(np.linalg.norm(fleet.state()[0][3] - start[3])))
    system.pop_tick_totals()
    heights = []
    for _ in range(20):                                           # 1 s of steady state
        hold_step(fleet, setpoints)
        heights.append(fleet.state()[0][1, 2])
        worst_b = max(worst_b, float(np.linalg.norm(fleet.state()[0][3] - start[3])))
    impulse, hits = system.pop_tick_totals()
    drop = start[1, 2] - float(np.mean(heights))
    force = -impulse[1, 2] / 1.0
    assert drop > 0.10, drop
    assert drop == pytest.approx(force / (PARAMS.mass_kg * KP), rel=0.25), (drop, force)
    assert hits[3] == 0 and hits[0] == 0 and hits[2] == 0
    setpoints[0] = [1.5, 0.0, 1.3]                                # the upper drone leaves
    for _ in range(60):                                           # 3 s
        hold_step(fleet, setpoints)
        worst_b = max(worst_b, float(np.linalg.norm(fleet.state()[0][3] - start[3])))
    assert abs(fleet.state()[0][1, 2] - start[1, 2]) < 0.02
    assert worst_b < 0.01, worst_b


def test_an_off_centre_wake_tilts_the_drone_below_towards_it(world):
    """A drone 0.3 m below and 5 cm to the side of another: the wake strikes the half of it
    nearer the upper drone's axis, whose push down gives a torque that tilts its body z
    towards that axis before the position loop reacts (the first 0.2 s). Mirrored offsets tilt
    it the other way, along x and along y."""
    offsets = [(0.05, 0.0), (-0.05, 0.0), (0.0, 0.05)]
    uppers = np.array([[3.0 * i, 0.0, 1.3] for i in range(len(offsets))])
    lowers = uppers + np.array([[dx, dy, -0.3] for dx, dy in offsets])
    fleet, _ = make(world, np.vstack([uppers, lowers]))
    setpoints = np.vstack([uppers, lowers])
    lean = []
    for _ in range(int(round(0.2 / WINDOW_S))):
        hold_step(fleet, setpoints, WINDOW_S)
        lean.append(quat_to_rotmat(fleet.attitude_quat())[3:, :2, 2])   # body z, x and y
    lean = np.mean(lean, axis=0)                                   # (3, 2)
    tilt_deg = np.degrees(np.arcsin(lean))
    assert tilt_deg[0, 0] < -2.0 and tilt_deg[1, 0] > 2.0, tilt_deg    # towards x = 0
    assert tilt_deg[2, 1] < -2.0, tilt_deg                              # towards y = 0
    assert abs(tilt_deg[0, 1]) < 0.5 * abs(tilt_deg[0, 0]), tilt_deg    # and not sideways


# ----- comparing the compiled kernels with the numpy code -----
#
# The two round differently: the C calls libm where numpy may run its own vectorised log1p,
# sin and cos (AVX-512); numpy's matrix products (the cull's geometry, the impulses' sum per
# drone) go through OpenBLAS kernels that fuse multiply-adds on some CPUs (Haswell and later);
# and the C computes the cull's geometry as c − o and dot products. One window's results then
# agree to ~1e-15, and over a 0.4 s flight the drones part by ~1e-16 m and the particles by
# ~1e-14 (m, s). So the tolerances follow from the quantities, not from the rounding: the
# smallest differences that would mean something, 1e5 times the rounding and a thousandth of
# the real disagreements the tests below plant (a momentum 1e-4 off, a particle 1 µm or 1 µs
# off, one ray or particle missing), which must fail.

#: Lengths: positions, distances travelled, o·d (a nanometre).
LENGTH_TOL_M = 1e-9
#: Times: birth, death, wake-up (a nanosecond: 2.5 nm of drone motion at the speed bound).
TIME_TOL_S = 1e-9
#: Unit directions (a nanoradian), and quantities compared to their own scale: speeds, core
#: lengths, momenta, impulses.
RELATIVE_TOL = 1e-9

#: Each particle field's (rows, rtol, atol), in the field's unit. The labels (emitter, fate,
#: birth step) and the row of ones must be equal.
FIELD_TOLERANCES = {
    "origin o (m)": (slice(pt.OX, pt.OZ + 1), 0.0, LENGTH_TOL_M),
    "direction d": (slice(pt.DX, pt.DZ + 1), 0.0, RELATIVE_TOL),
    "o·d (m)": (slice(pt.OD, pt.OD + 1), 0.0, LENGTH_TOL_M),
    "|o|² (m²)": (slice(pt.OO, pt.OO + 1), RELATIVE_TOL, 0.0),
    "ones": (slice(pt.ONE, pt.ONE + 1), 0.0, 0.0),
    "u0, s_c, 2·u0·s_c, s_c², s_c/u0": (slice(pt.U0, pt.CORE_T + 1), RELATIVE_TOL, 0.0),
    "emitter": (slice(pt.EMITTER, pt.EMITTER + 1), 0.0, 0.0),
    "birth, death, wake-up (s)": (slice(pt.BIRTH_T, pt.CHECK_T + 1), 0.0, TIME_TOL_S),
    "fate": (slice(pt.FATE, pt.FATE + 1), 0.0, 0.0),
    "momentum |p| (N·s)": (slice(pt.MOMENTUM, pt.MOMENTUM + 1), RELATIVE_TOL, 0.0),
    "birth step": (slice(pt.BIRTH_STEP, pt.BIRTH_STEP + 1), 0.0, 0.0),
}


def assert_same_totals(got: dict, want: dict) -> None:
    """Two flights' downwash totals (``system.totals()``): the same hits per drone, and the
    impulses (N·s) to RELATIVE_TOL of the largest. Equal hits are expected on any CPU: a hit is
    PyBullet's ray test on end points that agree to ~1e-14 m, which could differ only for a
    ray ending that close to a surface (odds ~1e-10 per flight); and the cull's one decision
    that rounding can flip, for a particle on the cull sphere, lies ~1 cm outside the
    collision shapes, where no ray hits."""
    np.testing.assert_array_equal(got["hits"], want["hits"], err_msg="hits per drone")
    scale_Ns = np.abs(want["impulse_Ns"]).max()
    np.testing.assert_allclose(got["impulse_Ns"], want["impulse_Ns"], rtol=0.0,
                               atol=RELATIVE_TOL * scale_Ns, err_msg="impulse per drone (N·s)")


def assert_same_particles(got: np.ndarray, want: np.ndarray) -> None:
    """Two particle states (N_FIELDS, n), column by column in storage order, each field to its
    tolerance (FIELD_TOLERANCES). The number stored, the order and the labels must be the
    same: rounding could change them only for a particle within ~1e-14 s of a threshold
    (grounding as its lifetime ends, dying as a window ends; odds below 1e-8 per flight)."""
    rows = [r for field, _, _ in FIELD_TOLERANCES.values() for r in range(pt.N_FIELDS)[field]]
    assert sorted(rows) == list(range(pt.N_FIELDS)), "a field without a tolerance"
    assert got.shape == want.shape, (got.shape, want.shape)
    for name, (field, rtol, atol) in FIELD_TOLERANCES.items():
        np.testing.assert_allclose(got[field], want[field], rtol=rtol, atol=atol, err_msg=name)


def assert_same_flight(got: tuple, want: tuple) -> None:
    """Two runs of :func:`_stacked_flight`: the totals, the removals (counts: equal), the
    particle states and the drone positions (to LENGTH_TOL_M)."""
    totals, removed, particles, drones_m = got
    assert_same_totals(totals, want[0])
    assert removed == want[1], (removed, want[1])
    assert_same_particles(particles, want[2])
    np.testing.assert_allclose(drones_m, want[3], rtol=0.0, atol=LENGTH_TOL_M,
                               err_msg="drone positions (m)")


def _totals_with_error(totals: dict, error: str) -> dict:
    """A copy of ``system.totals()`` with one real disagreement on the drone hit most: its
    vertical impulse 1e-4 off ("impulse") or one hit more ("hit")."""
    totals = copy.deepcopy(totals)
    j = int(np.argmax(totals["hits"]))
    if error == "impulse":
        totals["impulse_Ns"][j, 2] *= 1.0001
    else:
        totals["hits"][j] += 1
    return totals


#: Real disagreements planted in a copy of a flight: each at least a thousand times the
#: tolerance it must trip, and far below anything a flight's statistics would show.
FLIGHT_ERRORS = ("impulse", "hit", "one more grounded", "origin 1 µm off",
                 "direction 1 µrad off", "momentum 1e-4 off", "wake-up 1 µs late",
                 "a particle missing", "a drone 1 µm off")


def _flight_with_error(flight: tuple, error: str) -> tuple:
    """A copy of a :func:`_stacked_flight` result (totals, removed, particles, drone positions)
    with one of FLIGHT_ERRORS planted (on a particle still looked at, or the drone hit most)."""
    totals, removed, parts, drones_m = copy.deepcopy(flight)
    if error in ("impulse", "hit"):
        totals = _totals_with_error(totals, error)
    i = int(np.flatnonzero(np.isfinite(parts[pt.CHECK_T]))[0])
    if error == "one more grounded":
        removed["ground"] += 1
    elif error == "origin 1 µm off":
        parts[pt.OX, i] += 1e-6
    elif error == "direction 1 µrad off":
        parts[pt.DX, i] += 1e-6
    elif error == "momentum 1e-4 off":
        parts[pt.MOMENTUM, i] *= 1.0001
    elif error == "wake-up 1 µs late":
        parts[pt.CHECK_T, i] += 1e-6
    elif error == "a particle missing":
        parts = np.delete(parts, i, axis=1)
    elif error == "a drone 1 µm off":
        drones_m[int(np.argmax(totals["hits"])), 0] += 1e-6
    return totals, removed, parts, drones_m


def _segment_gap_m(state: np.ndarray, rows: np.ndarray, s_start_m: np.ndarray,
                   s_end_m: np.ndarray, centres_m: np.ndarray) -> np.ndarray:
    """Distance (m) from each particle's segment over a window, o + s·d for s in
    [s_start, s_end], to the nearest drone centre (n, 3) other than its emitter; computed
    directly (c − o), independently of both culls, from the particle state (N_FIELDS, ≥ n)."""
    o, d = state[pt.OX:pt.OZ + 1, rows], state[pt.DX:pt.DZ + 1, rows]      # (3, k)
    to_centre = centres_m[:, :, None] - o[None]                            # (n, 3, k)
    s = np.clip(np.einsum("nck,ck->nk", to_centre, d), s_start_m, s_end_m)
    gap = np.linalg.norm(to_centre - s[:, None] * d[None], axis=1)         # (n, k)
    gap[state[pt.EMITTER, rows].astype(np.int64), np.arange(len(rows))] = np.inf
    return gap.min(axis=0, initial=np.inf)


def assert_same_rays(got: cull.Rays, want: cull.Rays, state: np.ndarray,
                     centres_m: np.ndarray, radius_m: float) -> None:
    """One window's rays, compiled against numpy, from the particle state ``state`` and the
    drone centres (n, 3). A particle ray-tested by one cull only must lie on the cull sphere
    (its segment within LENGTH_TOL_M of ``radius_m`` from a drone): the one decision of the
    window rounding can flip. The rays both send: the same emitters, and the distances
    travelled and end points to LENGTH_TOL_M."""
    one_only = np.setxor1d(got.rows, want.rows)
    for rays in (got, want):
        lone = np.isin(rays.rows, one_only)
        gap_m = _segment_gap_m(state, rays.rows[lone], rays.s_start_m[lone],
                               rays.s_end_m[lone], centres_m)
        np.testing.assert_allclose(gap_m, radius_m, rtol=0.0, atol=LENGTH_TOL_M,
                                   err_msg="ray-tested by one cull only, off the cull sphere")
    mine, theirs = np.isin(got.rows, want.rows), np.isin(want.rows, got.rows)
    np.testing.assert_array_equal(got.rows[mine], want.rows[theirs], err_msg="storage order")
    np.testing.assert_array_equal(got.emitter[mine], want.emitter[theirs], err_msg="emitter")
    for name in ("s_start_m", "s_end_m", "start_m", "end_m"):
        np.testing.assert_allclose(getattr(got, name)[..., mine], getattr(want, name)[..., theirs],
                                   rtol=0.0, atol=LENGTH_TOL_M, err_msg=name)


def assert_same_wake_up(got_s: np.ndarray, want_s: np.ndarray, death_s: np.ndarray) -> None:
    """Wake-up times (s) set by two culls, to TIME_TOL_S. Where one puts a particle to sleep
    for good (inf: it will be dead by its next look) and the other does not, the finite time
    must be its death time (to TIME_TOL_S): the one decision there rounding can flip."""
    flipped = np.isinf(got_s) != np.isinf(want_s)
    finite_s = np.where(np.isinf(got_s), want_s, got_s)[flipped]
    np.testing.assert_allclose(finite_s, death_s[flipped], rtol=0.0, atol=TIME_TOL_S,
                               err_msg="asleep for good in one cull only, before its death")
    np.testing.assert_allclose(got_s[~flipped], want_s[~flipped], rtol=0.0, atol=TIME_TOL_S,
                               err_msg="wake-up times (s)")


def _dash(max_speed_mps: float, compiled: bool = True):
    """Two pairs: one hovering 0.3 m apart, and a drone that dashes 3 m under a hovering one
    (PD at the tilt limit: faster than 2 m/s) and back."""
    with World(physics_hz=240.0) as w:
        start = np.array([[0.0, 0.0, 1.3], [0.03, 0.0, 1.0], [5.0, 0.0, 1.3], [3.5, 0.0, 1.0]])
        fleet, system = make(w, start, params=DownwashParams(max_drone_speed_mps=max_speed_mps),
                             compiled=compiled)
        setpoints = start.copy()
        fastest = 0.0
        for tick in range(40):
            setpoints[3, 0] = 6.5 if tick < 20 else 3.5
            hold_step(fleet, setpoints)
            fastest = max(fastest, float(np.linalg.norm(fleet.state()[1][3])))
        return system.totals(), fastest


def test_the_wake_up_schedule_skips_no_hit():
    """Particles are only looked at when a drone could have reached them (system.py). With a
    speed bound so large that every particle is looked at in every window, the hits and
    impulses are exactly the same (the same code on the same rays), also for a drone faster
    than the default bound (which the guard then raises); the numpy cull's are the same to
    rounding (assert_same_totals), and a real disagreement fails that comparison."""
    scheduled, fastest = _dash(DEFAULTS.max_drone_speed_mps)
    # the largest bound allowed: R = r + v·W ≈ 17 m, so every particle is looked at each window
    brute, _ = _dash(1000.0)
    assert fastest > DEFAULTS.max_drone_speed_mps / 1.5, fastest
    assert scheduled["hits"][3] > 0 and scheduled["hits"][1] > 0
    np.testing.assert_array_equal(scheduled["hits"], brute["hits"])
    np.testing.assert_array_equal(scheduled["impulse_Ns"], brute["impulse_Ns"])
    numpy_cull, _ = _dash(DEFAULTS.max_drone_speed_mps, compiled=False)
    assert_same_totals(scheduled, numpy_cull)
    for error in ("impulse", "hit"):
        with pytest.raises(AssertionError):
            assert_same_totals(_totals_with_error(scheduled, error), numpy_cull)
    # A floor the dash stays under but comes within a factor 1.5 of: the bound is raised
    # while no drone exceeded it (particles asleep for good must still be woken).
    floor = 1.1 * fastest
    assert floor / 1.5 < fastest <= floor
    raised, _ = _dash(floor)
    np.testing.assert_array_equal(raised["hits"], brute["hits"])
    np.testing.assert_array_equal(raised["impulse_Ns"], brute["impulse_Ns"])


def _cull_case(world):
    """One window mid-flight (four pairs of drones 0.3 m apart, particles near the lower
    drones): (particles, compiled kernels, the window's arguments after the particles, the
    particle state before it). Skips without a C compiler."""
    from bullet_swarm.physics.downwash import native
    base = np.array([[x, 0.0, 1.0] for x in (0.0, 1.0, 2.0, 3.0)])
    start = np.vstack([base + [0.0, 0.0, 0.3], base + [0.02, -0.01, 0.0]])
    fleet, system = make(world, start)
    for _ in range(8):
        hold_step(fleet, start)
    compiled = native.compiled_kernels(system.particles)
    if compiled is None:
        pytest.skip("no C compiler")
    t0 = fleet.step_index * DT_S
    args = (fleet.state()[0], t0, t0 + WINDOW_S, 2.5, DEFAULTS.cull_radius_m)
    return system.particles, compiled, args, system.particles.data.copy()


def _run_cull(window, parts: Particles, state: np.ndarray, args: tuple):
    """(rays, wake-up times (n,)) of one window's cull, ``window(*args)``, run on the particle
    state ``state``."""
    parts.data[:] = state
    rays = window(*args)
    return rays, parts.field(CHECK_T).copy()


def test_the_compiled_cull_computes_what_the_numpy_one_does(world):
    """native.py against cull.window on the same particle state: the same particles to
    ray-test (but one on the cull sphere), the same distances travelled and end points (they
    become the rays), and the same wake-up times (but one at its death time), to the
    tolerances of assert_same_rays and assert_same_wake_up."""
    parts, compiled, args, before = _cull_case(world)
    reference, wake_numpy = _run_cull(functools.partial(cull.window, parts), parts, before, args)
    result, wake_compiled = _run_cull(compiled.window, parts, before, args)
    assert reference is not None and len(reference.rows) > 10
    assert_same_rays(result, reference, before, args[0], args[-1])
    death_s = before[pt.DEATH_T, : parts.n]
    assert_same_wake_up(wake_compiled, wake_numpy, death_s)
    assert np.count_nonzero(wake_numpy != before[CHECK_T, : parts.n]) > 100   # looked at


def test_the_cull_comparison_fails_on_a_real_disagreement(world):
    """assert_same_rays and assert_same_wake_up bite: the compiled cull run with one ray's
    particle 1 µm off fails; a ray missing fails, but passes when its particle lies on the
    cull sphere (a radius equal to its distance); a wake-up time 1 µs late fails, and so does
    a particle put to sleep for good long before its death, which passes at its death."""
    parts, compiled, args, before = _cull_case(world)
    centres_m, radius_m = args[0], args[-1]
    reference, wake_s = _run_cull(functools.partial(cull.window, parts), parts, before, args)
    moved = before.copy()
    moved[pt.OX, reference.rows[0]] += 1e-6
    with pytest.raises(AssertionError):
        assert_same_rays(_run_cull(compiled.window, parts, moved, args)[0], reference, before,
                         centres_m, radius_m)

    gap_m = _segment_gap_m(before, reference.rows, reference.s_start_m, reference.s_end_m,
                           centres_m)
    inner = int(np.argmin(gap_m))
    assert gap_m[inner] < radius_m - 1e-3                     # well inside the sphere
    fewer = cull.Rays(*(np.delete(field, inner, axis=-1) for field in reference))
    with pytest.raises(AssertionError):
        assert_same_rays(fewer, reference, before, centres_m, radius_m)
    assert_same_rays(fewer, reference, before, centres_m, gap_m[inner])

    death_s = before[pt.DEATH_T, : parts.n]
    looked = np.flatnonzero(np.isfinite(wake_s) & (wake_s != before[CHECK_T, : parts.n]))
    i = looked[np.argmax(death_s[looked] - wake_s[looked])]
    assert death_s[i] - wake_s[i] > 1e-3
    late, never = wake_s.copy(), wake_s.copy()
    late[i] += 1e-6
    never[i] = np.inf
    for wrong in (late, never):
        with pytest.raises(AssertionError):
            assert_same_wake_up(wrong, wake_s, death_s)
    at_death_s = death_s.copy()
    at_death_s[i] = wake_s[i]
    assert_same_wake_up(never, wake_s, at_death_s)


def swarm_start(rng) -> np.ndarray:
    """64 drones over 12 m × 12 m (the compiled cull's grid, more than 32 drones): 40 at random,
    24 of them with another 0.25–0.6 m above, a few cm off (their wakes hit), and 8 more packed
    on the grid's cell corners (multiples of native.CELL_M), 0.3 m apart."""
    from bullet_swarm.physics.downwash import native
    lower = np.column_stack([rng.uniform(-6.0, 6.0, (40, 2)), rng.uniform(0.8, 1.6, 40)])
    upper = lower[:16] + np.column_stack([rng.uniform(-0.05, 0.05, (16, 2)),
                                          rng.uniform(0.25, 0.6, 16)])
    corner = native.CELL_M * np.array([[i, j, 0.0] for i in (2, 3) for j in (2, 3)])
    corners = np.vstack([corner + [0.0, 0.0, 1.0], corner + [0.01, -0.01, 1.3]])
    return np.vstack([lower, upper, corners])


def fly_swarm(world, **params):
    """The 64-drone swarm (:func:`swarm_start`, seed 5) in ``world`` with
    DownwashParams(lifetime_s=0.4, **params), held at its start for 8 control periods (its
    wakes reaching the drones below): (fleet, particle system)."""
    start = swarm_start(np.random.default_rng(5))
    fleet, system = make(world, start, params=DownwashParams(lifetime_s=0.4, **params))
    for _ in range(8):
        hold_step(fleet, start)
    return fleet, system


def _swarm_flight(max_speed_mps: float):
    """The 64-drone swarm, 0.4 s: the hits and impulses per drone."""
    with World(physics_hz=240.0) as w:
        _, system = fly_swarm(w, max_drone_speed_mps=max_speed_mps)
        return system.totals()


def test_the_grid_cull_skips_no_hit_in_a_large_swarm():
    """64 drones, so the compiled cull looks through its grid: the same hits and impulses,
    bit for bit, as with every particle looked at in every window (the brute-force schedule),
    and many drones hit."""
    scheduled, brute = _swarm_flight(DEFAULTS.max_drone_speed_mps), _swarm_flight(1000.0)
    assert np.count_nonzero(scheduled["hits"]) >= 10, scheduled["hits"]
    np.testing.assert_array_equal(scheduled["hits"], brute["hits"])
    np.testing.assert_array_equal(scheduled["impulse_Ns"], brute["impulse_Ns"])


@pytest.mark.parametrize("every_particle", [False, True])
def test_the_grid_cull_computes_what_the_numpy_one_does_over_all_drones(world, every_particle):
    """One window mid-flight of the 64-drone swarm: the compiled cull (grid, tens of drones per
    particle) against cull.window (every drone for every particle) on the same particle state,
    as test_the_compiled_cull_computes_what_the_numpy_one_does; also with every particle due
    and a speed bound that wakes them all again (the widest boxes)."""
    from bullet_swarm.physics.downwash import native
    fleet, system = fly_swarm(world)
    compiled = native.compiled_kernels(system.particles)
    if compiled is None:
        pytest.skip("no C compiler")
    parts = system.particles
    t0 = fleet.step_index * DT_S
    args = (fleet.state()[0], t0, t0 + WINDOW_S, 40.0 if every_particle else 2.5,
            DEFAULTS.cull_radius_m)
    before = parts.data.copy()
    if every_particle:
        before[CHECK_T, : parts.n] = t0
    reference, wake_numpy = _run_cull(functools.partial(cull.window, parts), parts, before, args)
    result, wake_compiled = _run_cull(compiled.window, parts, before, args)
    assert reference is not None and len(reference.rows) > 20
    assert len(np.unique(reference.emitter)) >= 10
    assert_same_rays(result, reference, before, args[0], args[-1])
    assert_same_wake_up(wake_compiled, wake_numpy, before[pt.DEATH_T, : parts.n])
    looked = np.count_nonzero(wake_numpy != before[CHECK_T, : parts.n])
    assert looked > (0.5 * parts.n if every_particle else 1000)


def _stacked_flight(compiled: bool):
    """Four pairs 0.3 m apart vertically, one moving sideways, 0.4 s: hits in every window."""
    with World(physics_hz=240.0) as w:
        base = np.array([[x, 0.0, 1.0] for x in (0.0, 1.0, 2.0, 3.0)])
        start = np.vstack([base + [0.0, 0.0, 0.3], base + [0.02, -0.01, 0.0]])
        fleet, system = make(w, start, compiled=compiled)
        setpoints = start.copy()
        for tick in range(8):
            setpoints[7, 0] = 3.0 + 0.05 * tick
            hold_step(fleet, setpoints)
        parts = system.particles
        return (system.totals(), dict(system.removed), parts.data[:, : parts.n].copy(),
                fleet.state()[0])


@pytest.fixture(scope="module")
def stacked_flights():
    """(compiled, numpy) runs of :func:`_stacked_flight`, shared by the comparison and the
    checks that it bites. Skips without a C compiler."""
    from bullet_swarm.physics.downwash import native
    if native.compiled_kernels(Particles(1)) is None:
        pytest.skip("no C compiler")
    return _stacked_flight(True), _stacked_flight(False)


def test_compiled_and_numpy_particle_systems_fly_the_same(stacked_flights):
    """The compiled kernels (native.py: cull, emission, compaction, the rays' outcome) against
    the numpy code they stand for, over a flight with hits in every window: the same hits,
    impulses, removals, particle state (in the same storage order) and drone positions, to
    the tolerances of assert_same_flight."""
    fast, reference = stacked_flights
    assert fast[0]["hits"].sum() > 200
    assert_same_flight(fast, reference)


@pytest.mark.parametrize("error", FLIGHT_ERRORS)
def test_the_flight_comparison_fails_on_a_real_disagreement(stacked_flights, error):
    """Each disagreement of FLIGHT_ERRORS, planted in the compiled flight, fails it."""
    fast, reference = stacked_flights
    with pytest.raises(AssertionError):
        assert_same_flight(_flight_with_error(fast, error), reference)


def test_a_compiled_emission_that_disagrees_fails_the_flight_comparison(stacked_flights,
                                                                         monkeypatch):
    """End to end: compiled kernels whose emission gives momenta 1e-4 too large (all else
    unchanged) do not fly the same as the numpy code."""
    from bullet_swarm.physics.downwash import native
    emit = native.Kernels.emit       # (what the system calls: the columns written in place)

    def heavier(self, *args):
        new = emit(self, *args)
        new[pt.MOMENTUM] *= 1.0001
        return new

    monkeypatch.setattr(native.Kernels, "emit", heavier)
    with pytest.raises(AssertionError):
        assert_same_flight(_stacked_flight(True), stacked_flights[1])


def test_without_a_c_compiler_the_numpy_code_runs(world, monkeypatch):
    """No working compiler: one warning, and the particle system runs its numpy code."""
    from bullet_swarm import compiled
    from bullet_swarm.physics.downwash import native

    def no_compiler():
        raise FileNotFoundError("cc")

    monkeypatch.setattr(native, "KERNELS", compiled.CompiledOnce(
        "downwash kernels (test)", no_compiler, "numpy (slower)"))
    with pytest.warns(RuntimeWarning, match="not compiled"):
        assert native.compiled_kernels(Particles(10)) is None
    start = np.array([[0.0, 0.0, 1.3], [0.0, 0.0, 1.0]])
    fleet, system = make(world, start)
    hold_step(fleet, start, 0.3)
    assert system.totals()["hits"][1] > 0


# ----- removal -----

@pytest.mark.parametrize("height_m, lifetime_s, cap", [(6.0, 0.2, 20_000), (0.4, 0.5, 20_000),
                                                       (6.0, 0.5, 300)])
def test_particles_expire_reach_the_ground_and_stay_bounded(world, height_m, lifetime_s, cap):
    """High up, particles die of age (they reach 1 m in 0.2 s) and none reaches the ground;
    low down, all reach the ground first and none expires; none alive is older than its
    lifetime or below the ground. The number alive stays within what the emission rate and the
    lifetime allow (plus one emission batch of rounding), the number stored within that plus
    a batch waiting to be born and one of dead awaiting removal, and both within the cap
    (which drops the oldest when it bites); over the second half of the run it is steady."""
    params = DownwashParams(lifetime_s=lifetime_s, max_particles=cap,
                            max_particles_per_drone=cap)            # one drone
    start = np.array([[0.0, 0.0, height_m]])
    fleet, system = make(world, start, params=params)
    batch = math.ceil(params.emission_rate_hz * params.emission_period_steps * DT_S)
    steady = 4 * (params.emission_rate_hz * lifetime_s + batch)    # born within one lifetime
    stored_max = steady + 4 * 2 * batch          # + a batch waiting to be born, + dead ones
    most, live = 0, []
    for _ in range(int(round(3.0 / WINDOW_S))):                   # 3 s
        hold_step(fleet, start, WINDOW_S)
        parts = system.particles
        most = max(most, parts.n)
        live.append(system.alive)
        alive = parts.live()
        assert np.all(parts.time_s - parts.field(BIRTH_T)[alive] <= lifetime_s + 1e-9)
        assert np.all(system.positions_m()[:, 2] > 0.0)
        # the read-out of all live particles (on the stored rows, then masked) is the live
        # particles' own, read by index: the same set, in the same order, the same places
        np.testing.assert_allclose(system.positions_m(), parts.positions_m(alive),
                                   rtol=0, atol=1e-12)
    assert most <= min(cap, stored_max), (most, stored_max)
    assert max(live) <= min(cap, steady), (max(live), steady)
    removed = system.removed
    if cap < steady:                  # the cap drops the oldest before they can expire
        assert removed["capped"] > 0 and removed["expired"] == 0 and max(live) > 0.9 * cap
    elif height_m > 1.0:
        assert removed["capped"] == 0 and removed["ground"] == 0 and removed["expired"] > 0
    else:
        assert removed["capped"] == 0 and removed["expired"] == 0 and removed["ground"] > 0
    assert np.std(live[len(live) // 2:]) < 0.1 * np.mean(live[len(live) // 2:])   # steady


def test_the_emission_in_place_stores_what_emit_and_append_store():
    """Kernels.emit writes an emission's columns where they are stored (after
    Particles.reserve has dropped the oldest to make room), each rotor's hub, attitude and
    thrust taken from the fleet's state in C; particles.emit, given the hubs, attitudes and
    thrusts as numpy computes them from the same state (ParticleSystem._emit's other path),
    makes them apart for Particles.append. Both make the same draws (the birth times, then
    the disc and the directions): the same drops, the same state to the fields' tolerances
    (the attitude is the quaternion's polynomial in C, numpy's matrix product on its outer
    products), the generator left alike. A rotor without thrust emits nothing."""
    from bullet_swarm.physics.downwash import native
    if native.compiled_kernels(Particles(1)) is None:
        pytest.skip("no C compiler")
    rng = np.random.default_rng(5)
    n, per, cap = 3, 7, 400
    quats = rng.normal(size=(n, 4))
    state = np.zeros((n, 13))
    state[:, 0:3] = rng.random((n, 3)) + [0.0, 0.0, 0.5]
    state[:, 3:7] = quats / np.linalg.norm(quats, axis=1, keepdims=True)
    state[:, 7:] = rng.normal(size=(n, 6))                  # (not read by the emission)
    thrust = 0.07 * (1.0 + 0.1 * rng.random((n, 4)))
    thrust[1, 2] = 0.0                                      # a failed rotor
    drone, rotor = np.nonzero(thrust > 0.0)
    k = len(drone)
    body = np.stack([CrazyflieParams().rotor_positions_m] * n)
    old = rng.random((pt.N_FIELDS, cap - k * per + 25))         # 25 must go to make room
    stores = [Particles(cap), Particles(cap)]
    for parts in stores:
        parts.append(old)
    t0, period, step = 0.25, 8 / 240.0, 17
    constants = pt.emission_constants(DownwashParams(), CrazyflieParams().prop_radius_m)
    draws = [np.random.default_rng(9), np.random.default_rng(9)]
    kernels = [native.compiled_kernels(parts) for parts in stores]
    rot = quat_to_rotmat(state[:, 3:7])[drone]
    hubs = state[drone, 0:3] + (rot @ body[drone, rotor][:, :, None])[:, :, 0]
    birth = t0 + period * draws[0].random(k * per)
    made = pt.emit(hubs, rot, thrust[drone, rotor], drone, thrust.sum(axis=1)[drone], per,
                   birth, step, constants, draws[0], kernels[0])
    dropped = [stores[0].append(made)]
    first, gone = stores[1].reserve(k * per)
    dropped.append(gone)
    before = stores[1].data.copy()
    written = kernels[1].emit(first, drone, rotor, state, body, thrust, per, t0, period, step,
                              constants, draws[1])
    assert dropped == [25, 25] and stores[0].n == stores[1].n == cap
    assert np.shares_memory(written, stores[1].data)           # written in place, not a copy
    np.testing.assert_array_equal(stores[1].data[:, :first], before[:, :first])  # the rest kept
    assert_same_particles(stores[1].data[:, :cap], stores[0].data[:, :cap])
    np.testing.assert_array_equal(written[pt.EMITTER], np.repeat(drone, per))
    assert draws[0].random() == draws[1].random()


def test_the_emission_comparison_fails_on_a_misplaced_rotor():
    """The comparison above fails when one rotor's hub is 1 µm off in the numpy emission."""
    from bullet_swarm.physics.downwash import native
    if native.compiled_kernels(Particles(1)) is None:
        pytest.skip("no C compiler")
    state = np.zeros((1, 13))
    state[0, 2], state[0, 6] = 1.0, 1.0
    thrust = np.full((1, 4), 0.07)
    drone, rotor = np.nonzero(thrust > 0.0)
    body = CrazyflieParams().rotor_positions_m[None]
    constants = pt.emission_constants(DownwashParams(), CrazyflieParams().prop_radius_m)
    stores = [Particles(100), Particles(100)]
    draws = [np.random.default_rng(2), np.random.default_rng(2)]
    kernels = [native.compiled_kernels(parts) for parts in stores]
    hubs = state[drone, 0:3] + body[0, rotor]
    hubs[3, 0] += 1e-6
    birth = 0.1 * draws[0].random(4 * 5)
    stores[0].append(pt.emit(hubs, np.stack([np.eye(3)] * 4), thrust[0], drone,
                             thrust.sum(axis=1)[drone], 5, birth, 0, constants, draws[0],
                             kernels[0]))
    first, _ = stores[1].reserve(4 * 5)
    kernels[1].emit(first, drone, rotor, state, body, thrust, 5, 0.0, 0.1, 0, constants,
                    draws[1])
    with pytest.raises(AssertionError, match="origin"):
        assert_same_particles(stores[1].data[:, :20], stores[0].data[:, :20])


# ----- reproducibility and settings -----

def _flight(seed: int):
    with World(physics_hz=240.0) as w:
        start = np.array([[0.0, 0.0, 1.3], [0.03, 0.0, 1.0]])
        fleet, system = make(w, start, seed=seed)
        for _ in range(12):
            hold_step(fleet, start)
        return system.positions_m(), system.totals()["impulse_Ns"], fleet.state()[0]


def test_same_seed_same_particles_and_impulses():
    a, b, c = _flight(7), _flight(7), _flight(8)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert a[0].shape != c[0].shape or not np.array_equal(a[0], c[0])
    assert not np.array_equal(a[1], c[1])


@pytest.mark.parametrize("key, value", [("lifetime_s", 0.0), ("emission_rate_hz", -1.0),
                                        ("scatter_half_angle_deg", 95.0),
                                        ("emission_period_steps", 3), ("max_particles", 0),
                                        ("max_particles_per_drone", 0)])
def test_settings_are_validated_with_the_key_in_the_message(key, value):
    with pytest.raises(ValueError, match=key):
        DownwashParams(**{key: value})


def test_the_particle_cap_grows_with_the_fleet(world):
    """The cap is the larger of max_particles and max_particles_per_drone × drones: 20 000 up
    to 8 drones at the defaults (the former fixed cap), 2500 per drone beyond."""
    from bullet_swarm.physics.downwash.system import particle_cap
    assert [particle_cap(DEFAULTS, n) for n in (1, 8, 9, 1024)] == [20_000, 20_000, 22_500,
                                                                    2_560_000]
    assert particle_cap(DownwashParams(max_particles=10**6), 8) == 10**6
    fleet, system = make(world, np.array([[x, 0.0, 1.0] for x in range(12)]))
    assert system.particles.capacity == 30_000


def test_a_ray_passes_through_its_emitter_and_hits_what_lies_beyond(world):
    """hits.cast on real drone shapes: a segment through a rotor disc of drone 0 and on to
    drone 1 below reports drone 1 when drone 0 is its emitter (also when it starts inside the
    disc, as an emitted particle does), and drone 0 when drone 1 is."""
    from bullet_swarm.physics.downwash import hits
    fleet = QuadrotorFleet(world, np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.9]]), agent_colors(2))
    hub = PARAMS.rotor_positions_m[0]
    start = np.array([[hub[0], hub[0], hub[0]], [hub[1], hub[1], hub[1]], [1.05, 1.011, 1.05]])
    end = np.array([[hub[0]] * 3, [hub[1]] * 3, [0.8, 0.8, 0.95]])
    emitter = np.array(fleet.body_ids)[[0, 0, 1]]
    centres = fleet.state()[0][[0, 0, 1]].T
    uid, hit_pos = hits.cast(start, end, emitter, centres, DEFAULTS.cull_radius_m, world.client)
    assert uid.tolist() == [fleet.body_ids[1], fleet.body_ids[1], fleet.body_ids[0]]
    assert hit_pos[2, 0] == pytest.approx(0.9 + PARAMS.rotor_height_m + 0.001, abs=1e-4)
    assert hit_pos[2, 2] == pytest.approx(1.0 + PARAMS.rotor_height_m + 0.001, abs=1e-4)
