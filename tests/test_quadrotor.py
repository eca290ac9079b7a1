"""Rigid-body quadrotor model: asset/params agreement, hover, step and tilt responses,
saturation, the mixer's priorities, force sources and contacts; and the model interface
(models/base.py) both fleets declare: capabilities, log arrays, force sources."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pybullet as p
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bullet_swarm.models.base import Capabilities, ForceSource, StepState
from bullet_swarm.models.pointmass import PointMassFleet
from bullet_swarm.models.quadrotor import (URDF_PATH, ControllerGains, CrazyflieParams, Mixer,
                                    QuadrotorFleet)
from bullet_swarm.rotations import cross, quat_to_rotmat, skew_vee, tilt_rad, unit
from bullet_swarm.physics.world import World, agent_colors
from urdf_shapes import urdf_discs

PARAMS = CrazyflieParams()
GAINS = ControllerGains()
DT_S = 1.0 / 240.0


@pytest.fixture
def world():
    with World(physics_hz=240.0) as w:
        yield w


def make_fleet(world: World, positions) -> QuadrotorFleet:
    positions = np.asarray(positions, dtype=float)
    return QuadrotorFleet(world, positions, agent_colors(len(positions)))


class Source:
    """A force source for the tests: ``fn(fleet, step_index, state)`` gives the wrench."""

    def __init__(self, fn, moves_bodies: bool = False) -> None:
        self.fn = fn
        self.moves_bodies = moves_bodies

    def wrench(self, fleet, step_index: int, state: StepState):
        return self.fn(fleet, step_index, state)

    def log_fields(self) -> dict:
        return {}

    def log_row(self) -> dict:
        return {}


def yaw_rad(quats: np.ndarray) -> np.ndarray:
    rot = quat_to_rotmat(quats)
    return np.arctan2(rot[:, 1, 0], rot[:, 0, 0])


# ----- the asset and the constants -----

def test_urdf_file_and_pybullet_agree_with_params(world):
    inertial = ET.parse(URDF_PATH).getroot().find("link/inertial")
    assert float(inertial.find("mass").get("value")) == PARAMS.mass_kg
    inertia = inertial.find("inertia")
    assert [float(inertia.get(k)) for k in ("ixx", "iyy", "izz")] == list(PARAMS.inertia_kgm2)
    assert all(float(inertia.get(k)) == 0.0 for k in ("ixy", "ixz", "iyz"))

    fleet = make_fleet(world, [[0, 0, 1]])
    bid = fleet.body_ids[0]
    assert p.getNumJoints(bid, physicsClientId=world.client) == 0   # one link: nothing hidden
    info = p.getDynamicsInfo(bid, -1, physicsClientId=world.client)
    assert info[0] == pytest.approx(PARAMS.mass_kg, rel=1e-12)
    np.testing.assert_allclose(info[2], PARAMS.inertia_kgm2, rtol=1e-12)
    np.testing.assert_allclose(info[3], 0.0, atol=1e-12)      # centre of mass at the link origin
    assert info[6] == 0.0 and info[7] == 0.0                   # no rolling/spinning friction

    discs = urdf_discs(URDF_PATH)
    assert len(discs) == 4
    np.testing.assert_allclose([s[5] for s in discs], PARAMS.rotor_positions_m, atol=1e-7)
    np.testing.assert_allclose([s[3][1] for s in discs], PARAMS.prop_radius_m, rtol=1e-12)
    tip = max(np.linalg.norm(s[5][:2]) + s[3][1] for s in discs)
    assert tip == pytest.approx(PARAMS.footprint_radius_m, abs=1e-7)


def test_derived_rotor_figures():
    """The derived figures from the published constants, worked out here (not read back from
    the properties that define them): Crazyflie 2.1 mass 27 g, c_T = 3.16e-10 N/rpm²,
    thrust-to-weight 2.25, arm 39.7 mm, propeller radius 23.1 mm (docs/method.md §5.2, §7.3)."""
    weight = 0.027 * 9.81                                   # 0.2649 N
    hover = math.sqrt(weight / 4 / 3.16e-10)                # four rotors carry the weight
    assert PARAMS.weight_N == pytest.approx(weight, rel=1e-12)
    assert PARAMS.hover_rpm == pytest.approx(hover, rel=1e-12)
    assert PARAMS.hover_rpm == pytest.approx(14_476, abs=1)  # "hover ≈ 14 500 rpm"
    # Thrust grows as ω²: 2.25 times the weight needs 1.5 times the hover speed.
    assert PARAMS.rotor_max_rpm == pytest.approx(1.5 * hover, rel=1e-12)
    assert PARAMS.rotor_max_rpm == pytest.approx(21_714, abs=1)  # "≈ 21 700 rpm"
    assert PARAMS.max_thrust_N == pytest.approx(2.25 * weight, rel=1e-12)   # 0.596 N
    assert PARAMS.rotor_max_thrust_N == pytest.approx(3.16e-10 * (1.5 * hover) ** 2, rel=1e-12)
    assert PARAMS.rotor_max_thrust_N == pytest.approx(0.596 / 4, abs=5e-4)
    # Rotor tip from the centre: arm + propeller radius, the overlap metric's 0.0628 m.
    assert PARAMS.footprint_radius_m == pytest.approx(0.0397 + 0.0231, rel=1e-12)
    # X layout: every hub at the arm's length, on the diagonals, one per quadrant.
    hubs = PARAMS.rotor_positions_m
    np.testing.assert_allclose(np.hypot(hubs[:, 0], hubs[:, 1]), 0.0397, rtol=1e-12)
    np.testing.assert_allclose(np.abs(hubs[:, 0]), np.abs(hubs[:, 1]), rtol=1e-12)
    assert sorted(map(tuple, np.sign(hubs[:, :2]).astype(int).tolist())) == [
        (-1, -1), (-1, 1), (1, -1), (1, 1)]


# ----- flight -----

def test_hover_holds_position_and_thrust_equals_weight(world):
    """Outer PD at the MPC's 50 ms period; drone 1 starts rolled by 2° and must recover."""
    fleet = make_fleet(world, [[0, 0, 1.0], [1.0, 0, 1.2]])
    p.resetBasePositionAndOrientation(fleet.body_ids[1], [1.0, 0, 1.2],
                                      p.getQuaternionFromEuler([math.radians(2.0), 0, 0]),
                                      physicsClientId=world.client)
    start, _ = fleet.state()
    worst_m = np.zeros(2)
    for _ in range(200):                                        # 10 s
        pos, vel = fleet.state()
        fleet.step(6.0 * (start - pos) - 4.0 * vel, 0.05)
        worst_m = np.maximum(worst_m, np.linalg.norm(fleet.state()[0] - start, axis=1))
    assert np.all(worst_m < 0.01), worst_m
    np.testing.assert_allclose(fleet.rotor_thrusts_N().sum(axis=1), PARAMS.weight_N, rtol=0.01)
    assert np.all(tilt_rad(quat_to_rotmat(fleet.attitude_xyzw())) < math.radians(0.1))


@pytest.mark.parametrize("accel_z_mps2, tau_s", [(2.0, PARAMS.motor_tau_up_s),
                                                  (-2.0, PARAMS.motor_tau_down_s)])
def test_vertical_acceleration_step_response(world, accel_z_mps2, tau_s):
    """Level, the vertical channel is the motor lag alone: collective m(g + a_z) is commanded at
    once (no attitude loop in between), and T = k_f ω² of a first-order ω is monotone. So:
    no overshoot (bound 1 %), and a 10–90 % rise time of τ·ln 9 for the linearised lag
    (27.5 ms up, 54.9 ms down); the ω² curvature and the zero-order hold move it by less than
    one physics step (4.2 ms)."""
    fleet = make_fleet(world, [[0, 0, 2.0]])
    vz = [fleet.state()[1][0, 2]]
    for _ in range(int(0.4 / DT_S)):
        fleet.step(np.array([[0.0, 0.0, accel_z_mps2]]), DT_S)
        vz.append(fleet.state()[1][0, 2])
    achieved = np.diff(vz) / DT_S / accel_z_mps2       # normalised: 0 before, 1 at the end
    times = np.arange(1, len(achieved) + 1) * DT_S

    def crossing(level):
        return float(np.interp(level, achieved[: np.argmax(achieved >= 0.999)],
                               times[: np.argmax(achieved >= 0.999)]))

    rise_s = crossing(0.9) - crossing(0.1)
    assert abs(rise_s - tau_s * math.log(9.0)) < DT_S, rise_s
    assert achieved.max() - 1.0 < 0.01
    assert achieved[-1] == pytest.approx(1.0, abs=0.005)


def test_lateral_command_gives_tilt_atan_a_over_g(world):
    """At steady state the attitude loop needs no torque, so the body z settles exactly on the
    commanded thrust direction; after 0.6 s (four 2 % settling times of the 0.15 s tilt
    response) the residual transient is below 0.05°, the tolerance. The achieved acceleration
    must then equal the command (1 %) and the heading stay held."""
    cmds = np.array([[1.0, 0.0, 0.0], [0.0, -2.5, 0.0], [2.0, 2.0, 0.0]])
    fleet = make_fleet(world, [[0, 0, 1.0], [0, 2.0, 1.0], [0, 4.0, 1.0]])
    for _ in range(int(0.6 / DT_S)):
        fleet.step(cmds, DT_S)
    v0 = fleet.state()[1]
    fleet.step(cmds, DT_S)
    accel = (fleet.state()[1] - v0) / DT_S
    rot = quat_to_rotmat(fleet.attitude_xyzw())
    expected = np.arctan(np.linalg.norm(cmds, axis=1) / PARAMS.gravity_mps2)
    np.testing.assert_allclose(tilt_rad(rot), expected, atol=math.radians(0.05))
    tilt_dir = rot[:, :2, 2] / np.linalg.norm(rot[:, :2, 2], axis=1, keepdims=True)
    cmd_dir = cmds[:, :2] / np.linalg.norm(cmds[:, :2], axis=1, keepdims=True)
    np.testing.assert_allclose(tilt_dir, cmd_dir, atol=1e-3)
    np.testing.assert_allclose(accel, cmds, atol=0.01 * np.abs(cmds).max())
    np.testing.assert_allclose(yaw_rad(fleet.attitude_xyzw()), 0.0, atol=math.radians(1.0))


def test_commands_beyond_the_limits_keep_rotors_in_range_and_body_upright(world):
    cmds = np.array([[40.0, 0.0, 40.0],      # far beyond full thrust and tilt
                     [0.0, 0.0, 100.0],      # straight up, beyond full thrust
                     [0.0, 0.0, -50.0],      # faster than free fall
                     [-30.0, 30.0, 0.0],     # sideways only, beyond the tilt limit
                     [5.0, -60.0, -30.0]])
    fleet = make_fleet(world, [[0, 3.0 * i, 20.0] for i in range(len(cmds))])
    max_tilt, rpm_lo, rpm_hi, thrust_hi = 0.0, np.inf, 0.0, 0.0
    for _ in range(int(1.0 / DT_S)):
        fleet.step(cmds, DT_S)
        rpm = fleet.rotor_speeds_rpm()
        rpm_lo, rpm_hi = min(rpm_lo, rpm.min()), max(rpm_hi, rpm.max())
        thrust_hi = max(thrust_hi, fleet.rotor_thrusts_N().sum(axis=1).max())
        max_tilt = max(max_tilt, tilt_rad(quat_to_rotmat(fleet.attitude_xyzw())).max())
    assert rpm_lo >= PARAMS.rotor_min_rpm and rpm_hi <= PARAMS.rotor_max_rpm
    assert rpm_hi > 0.999 * PARAMS.rotor_max_rpm          # the commands did saturate
    assert thrust_hi <= PARAMS.max_thrust_N * (1 + 1e-9)
    assert max_tilt < GAINS.tilt_max_rad + math.radians(3.0), math.degrees(max_tilt)
    np.testing.assert_allclose(yaw_rad(fleet.attitude_xyzw()), 0.0, atol=math.radians(2.0))


def test_yaw_setpoint_is_reached(world):
    """Catches sign errors in the spin directions, the reaction torque or the mixer."""
    fleet = make_fleet(world, [[0, 0, 1.0], [1.0, 0, 1.0]])
    fleet.yaw_sp_rad = np.array([0.3, -0.5])
    for _ in range(40):
        fleet.step(np.zeros((2, 3)), 0.05)
    np.testing.assert_allclose(yaw_rad(fleet.attitude_xyzw()), [0.3, -0.5], atol=math.radians(1))


# ----- the mixer alone -----

@settings(max_examples=300, deadline=None)
@given(collective=st.floats(-0.2, 1.0), tau_xy=st.floats(-4e-3, 4e-3),
       tau_yx=st.floats(-4e-3, 4e-3), tau_z=st.floats(-4e-3, 4e-3))
def test_mixer_limits_and_priorities(collective, tau_xy, tau_yx, tau_z):
    mixer = Mixer(PARAMS)
    torque = np.array([[tau_xy, tau_yx, tau_z]])
    thrust = mixer.thrusts_N(np.array([collective]), torque)
    assert np.all(thrust >= mixer.f_lo_N - 1e-15) and np.all(thrust <= mixer.f_hi_N + 1e-15)
    achieved = mixer.allocation @ thrust[0]         # collective, tau_x, tau_y, tau_z
    wanted = np.array([collective, tau_xy, tau_yx, tau_z])
    exact = np.linalg.solve(mixer.allocation, wanted)
    if np.all(exact >= mixer.f_lo_N) and np.all(exact <= mixer.f_hi_N):
        np.testing.assert_allclose(achieved, wanted, atol=1e-12)
        return
    no_yaw = np.linalg.solve(mixer.allocation, [collective, tau_xy, tau_yx, 0.0])
    if np.all(no_yaw >= mixer.f_lo_N) and np.all(no_yaw <= mixer.f_hi_N):
        # feasible without yaw: collective and roll/pitch kept, only yaw given up (same sign)
        np.testing.assert_allclose(achieved[:3], wanted[:3], atol=1e-12)
        assert 0.0 <= achieved[3] * np.sign(tau_z) <= abs(tau_z) + 1e-15


# ----- interface -----

def test_duration_must_be_a_multiple_of_the_physics_step(world):
    fleet = make_fleet(world, [[0, 0, 1.0]])
    with pytest.raises(ValueError):
        fleet.step(np.zeros((1, 3)), 0.01)           # 2.4 physics steps
    with pytest.raises(ValueError):
        fleet.step(np.zeros((2, 3)), 0.05)           # wrong shape
    fleet.step(np.zeros((1, 3)), 0.05)
    assert fleet.step_index == 12


def test_a_force_source_acts_every_physics_step(world):
    """A source that lifts the drone by its own weight doubles the net upward force: a = +g."""
    fleet = make_fleet(world, [[0, 0, 1.0]])
    seen = []

    def lift(f: QuadrotorFleet, step_index: int, state: StepState):
        seen.append(step_index)
        return np.array([[0.0, 0.0, PARAMS.weight_N]]), np.zeros((1, 3))

    fleet.add_force_source(Source(lift))
    fleet.step(np.zeros((1, 3)), 0.05)
    assert seen == list(range(12))
    v0 = fleet.state()[1][0, 2]
    fleet.step(np.zeros((1, 3)), 0.05)
    assert (fleet.state()[1][0, 2] - v0) / 0.05 == pytest.approx(PARAMS.gravity_mps2, rel=0.01)


def test_contacts_reports_touching_drones_only(world):
    # Side by side along x the rotor discs reach 0.0512 m: at 0.100 m apart they overlap by
    # 2.4 mm, at 0.110 m a 7.6 mm gap is left. Drone 3 sits 2 cm above drone 0.
    fleet = make_fleet(world, [[0, 0, 1.0], [0.100, 0, 1.0], [0.210, 0, 1.0], [0, 0, 1.02]])
    assert sorted(fleet.contacts()) == [(0, 1), (0, 3)]
    assert sorted(fleet.contacts(fleet.state()[0])) == [(0, 1), (0, 3)]  # positions given
    p.resetBasePositionAndOrientation(fleet.body_ids[3], [0, 0, 1.5], [0, 0, 0, 1],
                                      physicsClientId=world.client)
    p.resetBasePositionAndOrientation(fleet.body_ids[1], [0.100, 0.5, 1.0], [0, 0, 0, 1],
                                      physicsClientId=world.client)
    assert fleet.contacts() == []



def _all_pairs_touching(fleet: QuadrotorFleet, client: int) -> list[tuple[int, int]]:
    """Brute force: every pair of drones through PyBullet's exact test."""
    return [(i, j) for i in range(fleet.n) for j in range(i + 1, fleet.n)
            if any(pt[8] <= 0.0 for pt in p.getClosestPoints(fleet.body_ids[i], fleet.body_ids[j],
                                                             0.0, physicsClientId=client))]


def test_contacts_from_the_spatial_index_are_the_brute_force_ones(world):
    """64 drones in a 0.8 × 0.8 × 0.4 m box, packed so that some touch (some tilted): the k-d
    tree's candidate pairs miss none of the touching pairs that all 2016 exact tests find."""
    rng = np.random.default_rng(3)
    start = rng.uniform([0.0, 0.0, 1.0], [0.8, 0.8, 1.4], (64, 3))
    fleet = make_fleet(world, start)
    for j in range(0, 64, 3):
        quat = p.getQuaternionFromEuler(rng.uniform(-0.6, 0.6, 3).tolist())
        p.resetBasePositionAndOrientation(fleet.body_ids[j], start[j].tolist(), quat,
                                          physicsClientId=world.client)
    want = _all_pairs_touching(fleet, world.client)
    assert len(want) >= 3
    assert fleet.contacts() == want
    assert fleet.contacts(fleet.state()[0]) == want


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 300), st.floats(0.05, 1.0))
def test_close_pairs_are_the_all_pairs_distances_below_the_reach(seed, n, reach_m):
    """fleet.close_pairs (every pair below CLOSE_PAIRS_BRUTE_BELOW points, the k-d tree from
    there: n spans both) against all n² distances, on random layouts with repeated points and
    points exactly at the reach on an axis (ties): the same sorted pairs."""
    from bullet_swarm.models.quadrotor.fleet import close_pairs
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0.0, 3.0, (n, 3))
    pos[n // 2:n // 2 + 3] = pos[0]                        # repeated points
    pos[-1] = pos[1] + [reach_m, 0.0, 0.0]                 # exactly at the reach: not closer
    gap = pos[:, None, :] - pos[None, :, :]
    close = np.einsum("ijk,ijk->ij", gap, gap) < reach_m * reach_m
    want = np.argwhere(np.triu(close, k=1))
    np.testing.assert_array_equal(close_pairs(pos, reach_m), want)


def _ground_flight(gate_m: float, monkeypatch, landing: bool):
    """(states (ticks, n, 13), ground pairs on (ticks,)) with the ground gate at ``gate_m``: a
    drone hovering at 1 m and two touching side by side at 1.5 m (0.1 m apart), and one falling
    from 2 m at -g, braked too late: it strikes the ground and climbs away; with ``landing``,
    one more at 0.3 m commanded down at 2 m/s² onto the ground (it lands and rests there)."""
    from bullet_swarm.models.quadrotor import fleet as fleet_module
    monkeypatch.setattr(fleet_module, "GROUND_GATE_M", gate_m)
    with World(physics_hz=240.0) as w:
        start = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.3], [2.0, 0.0, 2.0], [3.0, 0.0, 1.5],
                          [3.1, 0.0, 1.5]])
        command = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -2.0], [0.0, 0.0, -PARAMS.gravity_mps2],
                            [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
        if not landing:
            start, command = np.delete(start, 1, axis=0), np.delete(command, 1, axis=0)
        fleet = make_fleet(w, start)
        fall = 2 if landing else 1
        states, gated = [], []
        for tick in range(30):
            if tick == 12:
                command[fall, 2] = 8.0                     # brake the falling one
            fleet.step(command, 0.05)
            states.append(fleet._read())
            gated.append(fleet.ground_pairs_on)
        return np.array(states), np.array(gated)


def test_the_ground_gate_changes_no_trajectory_and_lets_drones_land(monkeypatch):
    """The drone–ground collision pairs are only on while a drone is below GROUND_GATE_M: the
    same states, bit for bit, as with the pairs always on (a gate above everything), for drones
    hovering, landing and crashing (the pairs switch on as the falling one passes the gate,
    and off once all are above it again, while two drones touch in the air); the landing drone
    rests on the ground (contact works)."""
    gated, enabled = _ground_flight(0.5, monkeypatch, landing=False)
    always, always_on = _ground_flight(1e9, monkeypatch, landing=False)
    np.testing.assert_array_equal(gated, always)
    assert always_on.all() and not enabled[0] and enabled.any() and not enabled[-1]
    gated, enabled = _ground_flight(0.5, monkeypatch, landing=True)
    always, _ = _ground_flight(1e9, monkeypatch, landing=True)
    np.testing.assert_array_equal(gated, always)
    assert enabled.all()
    landed_z = gated[-1, 1, 2]
    assert 0.0 < landed_z < 0.03 and abs(gated[-1, 1, 9]) < 1e-3  # resting on the ground


# ----- the rotor model alone -----

def test_rotor_torques_match_the_mixer_allocation():
    """The fleet applies torques from rotors.py, the controller plans with the mixer's matrix:
    they must share the sign conventions (spin directions, rotor order)."""
    from bullet_swarm.models.quadrotor.rotors import body_torques_Nm, rotor_thrusts_N
    rpm = np.random.default_rng(1).uniform(PARAMS.rotor_min_rpm, PARAMS.rotor_max_rpm, (20, 4))
    planned = rotor_thrusts_N(rpm, PARAMS) @ Mixer(PARAMS).allocation[1:].T
    np.testing.assert_allclose(body_torques_Nm(rpm, PARAMS), planned, rtol=1e-12, atol=1e-18)


def test_motor_lag_is_first_order_with_the_stated_time_constants():
    from bullet_swarm.models.quadrotor.rotors import MotorLag
    lag = MotorLag(np.full((2, 4), 10000.0), DT_S, PARAMS)
    target = np.array([[20000.0] * 4, [5000.0] * 4])
    for _ in range(12):                                   # 50 ms
        speeds = lag.step(target)
    expected = target + (10000.0 - target) * np.exp(-0.05 / np.array(
        [[PARAMS.motor_tau_up_s], [PARAMS.motor_tau_down_s]]))
    np.testing.assert_allclose(speeds, expected, rtol=1e-12)
    assert np.all(lag.step(np.full((2, 4), 1e6)) <= PARAMS.rotor_max_rpm)


# ----- the compiled inner loop and the fast physics step -----

def random_inputs(n: int, seed: int):
    """States (n, 13), commands and rotor speeds spread well past every limit: half the drones
    near level, half at any attitude; commands up to ±3 g per axis; speeds over the full range."""
    rng = np.random.default_rng(seed)
    quat = rng.normal(size=(n, 4))
    quat[: n // 2] = [0.0, 0.0, 0.0, 1.0] + rng.normal(0.0, 0.1, (n // 2, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    state = np.column_stack([rng.normal(size=(n, 3)), quat, rng.normal(size=(n, 3)),
                             rng.normal(0.0, 2.0, (n, 3))])
    accel = rng.normal(0.0, 10.0, (n, 3))
    yaw = rng.uniform(-math.pi, math.pi, n)
    rpm = rng.uniform(PARAMS.rotor_min_rpm, PARAMS.rotor_max_rpm, (n, 4))
    return state, accel, yaw, rpm


@pytest.mark.parametrize("jit", [True, False])
def test_compiled_inner_loop_equals_the_numpy_reference(jit):
    from bullet_swarm.models.quadrotor.control import GeometricController
    from bullet_swarm.models.quadrotor.kernel import CompiledStep, reference_step
    from bullet_swarm.models.quadrotor.rotors import MotorLag
    n = 300
    state, accel, yaw, rpm = random_inputs(n, seed=7)
    controller = GeometricController(PARAMS, GAINS)
    force, desired = controller.setpoint(accel, yaw)
    setpoint = np.column_stack([force, desired.reshape(n, 9)])
    # The sample must exercise the mixer's saturation on both sides.
    rot = quat_to_rotmat(state[:, 3:7])
    commanded = controller.rotor_speeds_from_setpoint(
        force, desired, rot, np.einsum("nji,nj->ni", rot, state[:, 10:13]))
    assert np.sum(np.any(commanded >= PARAMS.rotor_max_rpm * (1 - 1e-12), axis=1)) > n // 20
    assert np.sum(np.any(commanded <= PARAMS.rotor_min_rpm + 1e-3, axis=1)) > n // 20

    if jit:  # the compiled case must really run compiled code, not the fallback
        from bullet_swarm import compiled
        from bullet_swarm.models.quadrotor.kernel import drone_functions
        if not compiled.compiler_available():
            pytest.skip("no C compiler")
        assert all(f.class_name() == "External"
                   for f in drone_functions(PARAMS, GAINS, DT_S, True))
    kernel = CompiledStep(controller, n, DT_S, rpm, jit=jit)
    kernel.hold(accel, yaw)
    np.testing.assert_allclose(kernel.setpoint, setpoint, rtol=1e-9, atol=1e-12)
    kernel.state[...] = state
    kernel()
    rpm_ref, force_ref, torque_ref = reference_step(controller, MotorLag(rpm, DT_S, PARAMS),
                                                    state, setpoint)
    # A thrust that should be 0 comes out as ±1e-18 N from either rounding, which √ turns into
    # 1e-4 rpm; the thrusts (what acts on the body) agree to 1e-9 of full scale.
    np.testing.assert_allclose(kernel.rpm, rpm_ref, rtol=1e-9, atol=1e-3)
    f_hi = PARAMS.rotor_max_thrust_N
    np.testing.assert_allclose(PARAMS.thrust_coeff_N_per_rpm2 * kernel.rpm ** 2,
                               PARAMS.thrust_coeff_N_per_rpm2 * rpm_ref ** 2,
                               rtol=1e-9, atol=1e-9 * f_hi)
    np.testing.assert_allclose(kernel.force_N, force_ref, rtol=1e-9, atol=1e-9 * f_hi)
    np.testing.assert_allclose(kernel.torque_Nm, torque_ref, rtol=1e-9,
                               atol=1e-9 * f_hi * PARAMS.arm_m)


def test_mixer_treats_each_drone_alone():
    """A drone whose exact allocation fits keeps it even when another drone saturates."""
    mixer = Mixer(PARAMS)
    rng = np.random.default_rng(2)
    collective = rng.uniform(-0.1, 0.8, 200)
    torque = rng.uniform(-4e-3, 4e-3, (200, 3))
    batch = mixer.thrusts_N(collective, torque)
    alone = np.vstack([mixer.thrusts_N(collective[i:i + 1], torque[i:i + 1])
                       for i in range(200)])
    np.testing.assert_allclose(batch, alone, rtol=1e-12, atol=1e-15)   # matmul rounding only


def fly_aggressively(per_rotor_reference: bool,
                     rigid_bodies: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """0.5 s of tilting, climbing, braking and yawing commands, some beyond the limits (drone 2
    saturates its rotors), for three drones; the states read at every physics step,
    (steps, 3, 13), and the rotor speeds during it, (steps, 3, 4)."""
    commands = [[[8.0, 0.0, 1.0], [0.0, -6.0, -3.0], [9.0, 9.0, 30.0]],
                [[-8.0, 3.0, -2.0], [3.0, 8.0, 4.0], [-20.0, 0.0, -40.0]]]
    states, speeds = [], []
    with World(physics_hz=240.0) as w:
        fleet = QuadrotorFleet(w, [[0, 0, 2.0], [3.0, 0, 2.0], [0, 3.0, 2.0]],
                               agent_colors(3), per_rotor_reference=per_rotor_reference,
                               rigid_bodies=rigid_bodies)
        fleet.yaw_sp_rad = np.array([0.0, 0.6, -1.0])

        def record(f: QuadrotorFleet, step_index: int, state: StepState) -> None:
            states.append(state.raw.copy())
            speeds.append(f.rotor_speeds_rpm())

        fleet.add_force_source(Source(record))
        for k in range(5):
            fleet.step(np.array(commands[k % 2]), 0.1)
    return np.array(states), np.array(speeds)


def test_net_wrench_flies_like_thrusts_applied_at_the_rotors():
    """The fast path (compiled inner loop, one force at the centre of mass and one torque, both
    body frame) against the reference (numpy inner loop, four world-frame thrusts at the rotor
    positions and a yaw torque): the same rigid-body wrench, so the same flight; and the fast
    path is deterministic."""
    fast, speeds = fly_aggressively(per_rotor_reference=False)
    reference, _ = fly_aggressively(per_rotor_reference=True)
    assert len(fast) == 120
    tilt = tilt_rad(quat_to_rotmat(fast[:, :, 3:7].reshape(-1, 4)))
    assert tilt.max() > math.radians(20.0)                         # it was aggressive
    assert speeds[:, 2].max() > 0.99 * PARAMS.rotor_max_rpm        # and saturated
    assert speeds[:, 2].min() < 0.3 * PARAMS.hover_rpm
    # Rounding differs (sums in another order), so not bit-equal: 1e-13 m seen after 0.5 s.
    np.testing.assert_allclose(fast[:, :, 0:3], reference[:, :, 0:3], rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast[:, :, 3:7], reference[:, :, 3:7], rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast[:, :, 7:], reference[:, :, 7:], rtol=0, atol=1e-7)
    np.testing.assert_array_equal(fly_aggressively(per_rotor_reference=False)[0], fast)


@pytest.mark.parametrize("per_rotor_reference", [False, True])
def test_rigid_bodies_fly_as_multibodies(per_rotor_reference):
    """The drones loaded as btRigidBody (maximal coordinates, the default) fly the aggressive
    manoeuvre as one-link btMultiBody drones do, with the wrench applied either way (body
    frame at the centre, or world-frame thrusts at the rotors), to the two integrators'
    difference: btRigidBody takes the gyroscopic term implicitly, btMultiBody explicitly
    (the test below: both precess as Euler's equations say). Measured over these 0.5 s of
    20-degree tilts, yawing and saturated rotors: 1.2e-5 m, 3.0e-5 of the quaternion,
    6.0e-5 m/s and 1.7e-3 rad/s; over 10 s of paper_motion_8 without particles 4e-12 m."""
    rigid, _ = fly_aggressively(per_rotor_reference, rigid_bodies=True)
    multibody, _ = fly_aggressively(per_rotor_reference, rigid_bodies=False)
    assert len(rigid) == 120
    np.testing.assert_allclose(rigid[:, :, 0:3], multibody[:, :, 0:3], rtol=0, atol=5e-5)
    np.testing.assert_allclose(rigid[:, :, 3:7], multibody[:, :, 3:7], rtol=0, atol=1e-4)
    np.testing.assert_allclose(rigid[:, :, 7:10], multibody[:, :, 7:10], rtol=0, atol=2e-4)
    np.testing.assert_allclose(rigid[:, :, 10:], multibody[:, :, 10:], rtol=0, atol=5e-3)


@pytest.mark.parametrize("rigid_bodies", [True, False])
def test_a_spinning_drone_precesses_as_eulers_equations_say(rigid_bodies):
    """Torque-free, in zero gravity, a drone spun about z at 10 rad/s with 2 rad/s about x:
    its body-frame angular velocity follows Euler's equations I ω' = -ω × I ω (integrated
    here by scipy) within the first-order integrator's error (0.11 rad/s after 1 s, either
    body type); a body without the gyroscopic term (ω constant) is 2.8 rad/s off."""
    from scipy.integrate import solve_ivp

    inertia = np.array(PARAMS.inertia_kgm2)
    w0 = np.array([2.0, 0.0, 10.0])
    with World(physics_hz=240.0) as w:
        p.setGravity(0.0, 0.0, 0.0, physicsClientId=w.client)
        fleet = QuadrotorFleet(w, [[0.0, 0.0, 2.0]], agent_colors(1), rigid_bodies=rigid_bodies)
        bid = fleet.body_ids[0]
        p.resetBaseVelocity(bid, [0.0, 0.0, 0.0], w0.tolist(), physicsClientId=w.client)
        body_rates = []
        for _ in range(240):
            p.stepSimulation(w.client)
            rot = quat_to_rotmat(fleet.attitude_xyzw())[0]
            body_rates.append(rot.T @ np.array(p.getBaseVelocity(bid, w.client)[1]))

    def euler(_t, omega):
        return -np.cross(omega, inertia * omega) / inertia

    times = np.arange(1, 241) / 240.0
    exact = solve_ivp(euler, (0.0, 1.0), w0, t_eval=times, rtol=1e-10, atol=1e-12).y.T
    assert np.abs(np.array(body_rates) - exact).max() < 0.2
    assert np.abs(w0 - exact).max() > 2.0              # the baseline: no precession


def test_the_state_a_source_gets_is_what_the_step_started_from(world):
    fleet = make_fleet(world, [[0, 0, 1.0], [1.0, 0, 1.5]])
    seen = []

    def check(f: QuadrotorFleet, step_index: int, s: StepState) -> None:
        poses = [p.getBasePositionAndOrientation(b, physicsClientId=world.client)
                 for b in f.body_ids]
        twists = [p.getBaseVelocity(b, physicsClientId=world.client) for b in f.body_ids]
        np.testing.assert_array_equal(s.positions_m, [q[0] for q in poses])
        np.testing.assert_array_equal(s.quaternions_xyzw, [q[1] for q in poses])
        np.testing.assert_array_equal(s.velocities_mps, [v[0] for v in twists])
        np.testing.assert_array_equal(s.angular_velocities_radps, [v[1] for v in twists])
        seen.append(s)

    fleet.add_force_source(Source(check))
    fleet.step(np.array([[2.0, 0.0, 1.0], [0.0, 0.0, -1.0]]), 0.05)
    assert len(seen) == 12
    first = seen[0].raw.copy()
    assert not np.array_equal(seen[-1].raw, first)       # it moved ...
    np.testing.assert_array_equal(seen[0].raw, first)    # ... and what was kept stays as read


@pytest.mark.parametrize("per_rotor_reference", [False, True])
def test_a_wrench_returned_by_a_source_acts_like_one_it_applies(per_rotor_reference):
    """A world-frame force and torque about the centre of mass, once returned by a source and
    once applied by the source itself with PyBullet: the same trajectory (the states read at
    the start of every physics step)."""
    force_N = np.array([[0.05, -0.02, 0.1], [-0.03, 0.0, -0.05]])
    torque_Nm = np.array([[2e-5, -1e-5, 4e-6], [0.0, 3e-5, -5e-6]])

    def fly(returned: bool) -> np.ndarray:
        with World(physics_hz=240.0) as w:
            fleet = QuadrotorFleet(w, [[0, 0, 2.0], [2.0, 0, 2.0]], agent_colors(2),
                                   per_rotor_reference=per_rotor_reference)

            out = []

            def push(f: QuadrotorFleet, step_index: int, state: StepState):
                out.append(state.raw)
                if returned:
                    return force_N, torque_Nm
                for bid, x, fi, ti in zip(f.body_ids, state.positions_m, force_N, torque_Nm):
                    p.applyExternalForce(bid, -1, fi.tolist(), x.tolist(), p.WORLD_FRAME,
                                         physicsClientId=w.client)
                    p.applyExternalTorque(bid, -1, ti.tolist(), p.WORLD_FRAME,
                                          physicsClientId=w.client)
                return None

            fleet.add_force_source(Source(push))
            for _ in range(8):
                fleet.step(np.array([[1.0, 0.0, 0.0], [0.0, -2.0, 1.0]]), 0.05)
            fleet.step(np.zeros((2, 3)), DT_S)                  # the state after the last
            return np.array(out)

    returned, applied = fly(True), fly(False)
    pushed = returned[-1, :, 7:10] - fly_hover_velocity()
    assert np.abs(pushed).max() > 0.1                         # the push mattered
    np.testing.assert_allclose(returned, applied, rtol=0, atol=1e-9)


def fly_hover_velocity() -> np.ndarray:
    """Velocities after the same commands as above with no push."""
    with World(physics_hz=240.0) as w:
        fleet = QuadrotorFleet(w, [[0, 0, 2.0], [2.0, 0, 2.0]], agent_colors(2))
        for _ in range(8):
            fleet.step(np.array([[1.0, 0.0, 0.0], [0.0, -2.0, 1.0]]), 0.05)
        return fleet.state()[1]


def test_a_source_wrench_of_the_wrong_shape_is_refused_naming_the_source(world):
    class Faulty(Source):
        pass

    fleet = make_fleet(world, [[0, 0, 1.0], [1.0, 0, 1.0]])
    fleet.add_force_source(Source(lambda f, i, s: None))
    fleet.add_force_source(Faulty(lambda f, i, s: (np.zeros((1, 3)), np.zeros((2, 3)))))
    with pytest.raises(ValueError, match=r"force source 1 \(Faulty\)"):
        fleet.step(np.zeros((2, 3)), 0.05)
    fleet = make_fleet(world, [[0, 0, 3.0]])
    fleet.add_force_source(Faulty(lambda f, i, s: np.zeros(3)))
    with pytest.raises(TypeError, match=r"force source 0 \(Faulty\) must return None or"):
        fleet.step(np.zeros((1, 3)), 0.05)
    with pytest.raises(TypeError, match="not a ForceSource"):
        fleet.add_force_source(lambda f, i, s: None)          # the old hook's shape


# ----- force sources compose -----

def fly_with_sources(make_sources, seconds: float = 0.5) -> np.ndarray:
    """States (steps, 2, 13) of two drones holding a zero command, with the sources that
    ``make_sources()`` returns added in order."""
    out = []
    with World(physics_hz=240.0) as w:
        fleet = QuadrotorFleet(w, [[0, 0, 2.0], [2.0, 0, 2.0]], agent_colors(2))
        for source in make_sources():
            fleet.add_force_source(source)
        fleet.add_force_source(Source(lambda f, i, s: out.append(s.raw)))
        fleet.step(np.zeros((2, 3)), seconds)
    return np.array(out)


def test_two_sources_add_their_wrenches():
    """Two sources, each lifting both drones by half their weight (and one also pushing
    sideways and twisting), fly as one source returning the sum; the lift makes a = +g."""
    half = np.array([[0.0, 0.0, 0.5 * PARAMS.weight_N]] * 2)
    side = np.array([[0.02, 0.0, 0.0], [0.0, -0.01, 0.0]])
    twist = np.array([[0.0, 0.0, 2e-6], [1e-6, 0.0, 0.0]])
    zero = np.zeros((2, 3))
    two = fly_with_sources(lambda: [Source(lambda f, i, s: (half + side, twist)),
                                    Source(lambda f, i, s: None),
                                    Source(lambda f, i, s: (half, zero))])
    one = fly_with_sources(lambda: [Source(lambda f, i, s: (2 * half + side, twist))])
    np.testing.assert_allclose(two, one, rtol=0, atol=1e-12)
    # the lift: vertical velocity grows at g (the rotors keep holding the weight)
    lifted = fly_with_sources(lambda: [Source(lambda f, i, s: (half, zero)),
                                       Source(lambda f, i, s: (half, zero))])
    vz = lifted[:, :, 9]
    assert (vz[-1] - vz[len(vz) // 2]) / (DT_S * (len(vz) - 1 - len(vz) // 2)) == \
        pytest.approx(PARAMS.gravity_mps2, rel=0.02)


def test_a_source_that_moves_bodies_makes_the_fleet_read_the_state_again(world):
    """A pinning source (moves_bodies) puts drone 0 somewhere else before every step: the
    source after it sees it there; the one before, and one after a source that only claims not
    to move bodies, see it where the step started."""
    fleet = make_fleet(world, [[0, 0, 1.0], [1.0, 0, 1.0]])
    elsewhere = [0.0, 0.5, 1.2]
    before, after = [], []

    def pin(f, i, s):
        p.resetBasePositionAndOrientation(f.body_ids[0], elsewhere, [0, 0, 0, 1],
                                          physicsClientId=world.client)

    fleet.add_force_source(Source(lambda f, i, s: before.append(s.positions_m[0].copy())))
    fleet.add_force_source(Source(pin, moves_bodies=True))
    fleet.add_force_source(Source(lambda f, i, s: after.append(s.positions_m[0].copy())))
    fleet.step(np.zeros((2, 3)), 2 * DT_S)
    np.testing.assert_array_equal(after, [elsewhere, elsewhere])
    assert before[0].tolist() == [0.0, 0.0, 1.0]
    assert abs(before[1][1] - 0.5) < 1e-3                  # the step went on from there

    fleet = make_fleet(world, [[3.0, 0, 1.0]])
    unseen = []
    fleet.add_force_source(Source(lambda f, i, s: p.resetBasePositionAndOrientation(
        f.body_ids[0], [3.0, 0.5, 1.0], [0, 0, 0, 1], physicsClientId=world.client)))
    fleet.add_force_source(Source(lambda f, i, s: unseen.append(s.positions_m[0].copy())))
    fleet.step(np.zeros((1, 3)), DT_S)
    assert unseen[0].tolist() == [3.0, 0.0, 1.0]           # no re-read without the flag


@pytest.mark.parametrize("per_rotor_reference", [False, True])
def test_a_world_frame_wrench_stays_world_frame_when_a_source_turns_the_body(
        per_rotor_reference):
    """A source that yaws the drone by 90° (and stops it) before each step, then one pushing
    along world +x: the push accelerates along +x, not along the old body x (now +y); the yaw
    keeps the thrust vertical, so x and y see the push alone."""
    force_N = 0.02
    with World(physics_hz=240.0) as w:
        fleet = QuadrotorFleet(w, [[0, 0, 2.0]], agent_colors(1),
                               per_rotor_reference=per_rotor_reference)
        turned = p.getQuaternionFromEuler([0.0, 0.0, math.pi / 2])

        def turn(f, i, s):
            p.resetBasePositionAndOrientation(f.body_ids[0], [0, 0, 2.0], turned,
                                              physicsClientId=w.client)
            p.resetBaseVelocity(f.body_ids[0], [0, 0, 0], [0, 0, 0], physicsClientId=w.client)

        fleet.add_force_source(Source(turn, moves_bodies=True))
        fleet.add_force_source(Source(lambda f, i, s: (np.array([[force_N, 0.0, 0.0]]),
                                                       np.zeros((1, 3)))))
        fleet.step(np.zeros((1, 3)), DT_S)
        vel = fleet.state()[1][0]
    np.testing.assert_allclose(vel[:2], [force_N / PARAMS.mass_kg * DT_S, 0.0], rtol=1e-9,
                               atol=1e-12)


# ----- the model interface: declared capabilities -----

def check_log(fields: dict, row: dict, n: int) -> None:
    """A log row has exactly the declared arrays, of the declared shapes and kinds."""
    assert set(row) == set(fields)
    for name, (shape, dtype) in fields.items():
        value = np.asarray(row[name])
        assert value.shape == tuple(n if d == "n" else d for d in shape), name
        assert np.issubdtype(value.dtype, np.dtype(dtype).type) or \
            np.dtype(dtype).kind == value.dtype.kind, (name, value.dtype)


def make_fleets(world: World):
    positions = np.array([[0, 0, 1.0], [1.0, 0, 1.0], [2.0, 0, 1.0]])
    colors = agent_colors(3)
    return [PointMassFleet(world, positions, colors, PARAMS.footprint_radius_m),
            QuadrotorFleet(world, positions + 3.0, colors)]


def test_the_declared_capabilities_are_what_each_fleet_offers(world):
    """Every fleet: the Fleet interface with its shapes; each capability it declares works
    with the promised shapes; a fleet without force sources refuses one (TypeError)."""
    from bullet_swarm.physics.downwash.system import ParticleSystem
    point_mass, quadrotor = make_fleets(world)
    assert point_mass.capabilities == Capabilities()
    assert quadrotor.capabilities == Capabilities(attitude=True, rotors=True, force_sources=True,
                                                  rotor_faults=True)
    for fleet in (point_mass, quadrotor):
        n, caps = fleet.n, fleet.capabilities
        assert n == 3 and len(fleet.body_ids) == n
        pos, vel = fleet.state()
        assert pos.shape == vel.shape == (n, 3)
        check_log(fleet.log_fields(), fleet.log_row(), n)
        fleet.step(np.zeros((n, 3)), 0.05)
        check_log(fleet.log_fields(), fleet.log_row(), n)
        assert fleet.contacts() == [] and fleet.contacts(fleet.state()[0]) == []
        if caps.attitude:
            quat = fleet.attitude_xyzw()
            assert quat.shape == (n, 4)
            np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, rtol=1e-9)
        if caps.rotors:
            assert fleet.rotor_speeds_rpm().shape == fleet.rotor_thrusts_N().shape == (n, 4)
            assert np.all(fleet.rotor_thrusts_N() > 0.0)
            assert fleet.airframe.rotor_positions_m.shape == (4, 3)
            assert fleet.airframe.prop_radius_m > 0.0
        calls = []
        source = Source(lambda f, i, s: calls.append((i, s.raw.shape)))
        if caps.force_sources:
            fleet.add_force_source(source)
            fleet.step(np.zeros((n, 3)), 2 * DT_S)
            assert calls == [(12, (n, 13)), (13, (n, 13))]          # after 12 steps
            system = ParticleSystem(world, fleet)              # what the downwash needs
            fleet.add_force_source(system)
            fleet.step(np.zeros((n, 3)), 0.05)
            check_log(system.log_fields(), system.log_row(), n)
            assert isinstance(system, ForceSource)
        else:
            with pytest.raises(TypeError, match="point-mass model takes no force sources"):
                fleet.add_force_source(source)
            with pytest.raises(TypeError, match="rotors and force sources"):
                ParticleSystem(world, fleet)
    # the quadrotor's rows are its own read-outs
    row = quadrotor.log_row()
    np.testing.assert_array_equal(row["attitude_xyzw"], quadrotor.attitude_xyzw())
    np.testing.assert_array_equal(row["rotor_thrusts_N"], quadrotor.rotor_thrusts_N())
    # rotor_faults: a failed rotor gives no thrust from the next step on, the others do
    quadrotor.fail_rotor(1, 2)
    quadrotor.step(np.zeros((3, 3)), DT_S)
    thrust = quadrotor.rotor_thrusts_N()
    assert thrust[1, 2] == 0.0 and np.all(np.delete(thrust.ravel(), 1 * 4 + 2) > 0.0)


def test_a_source_is_added_once(world):
    fleet = make_fleet(world, [[0, 0, 1.0]])
    source = Source(lambda f, i, s: None)
    fleet.add_force_source(source)
    with pytest.raises(ValueError, match="already added"):
        fleet.add_force_source(source)
    assert fleet.force_sources == (source,)


def test_the_inner_loop_matrices_are_read_only():
    """kernel.py compiles what these properties give: they cannot be changed behind it."""
    from bullet_swarm.models.quadrotor.control import GeometricController
    controller = GeometricController(PARAMS, GAINS)
    mixer = controller.mixer
    arrays = [controller.inertia_kgm2, controller.k_R, controller.k_omega, mixer.allocation,
              mixer.per_collective, mixer.per_roll_pitch, mixer.per_yaw, mixer.inverse_torque]
    for a in arrays:
        with pytest.raises(ValueError):
            a[...] = 0.0
    inverse = np.linalg.inv(mixer.allocation)
    np.testing.assert_array_equal(mixer.inverse_torque, inverse[:, 1:].T)
    np.testing.assert_allclose(mixer.per_collective, 0.25, rtol=1e-12)


@pytest.mark.parametrize("jit", [True, False])
def test_the_compiled_external_wrench_is_the_numpy_rotation(jit):
    """CompiledStep.add_external: rotor wrench + (Rᵀ f, Rᵀ τ) for any attitude, as numpy."""
    from bullet_swarm.models.quadrotor.control import GeometricController
    from bullet_swarm.models.quadrotor.kernel import CompiledStep
    n = 50
    state, accel, yaw, rpm = random_inputs(n, seed=3)
    kernel = CompiledStep(GeometricController(PARAMS, GAINS), n, DT_S, rpm, jit=jit)
    kernel.hold(accel, yaw)
    kernel.state[...] = state
    kernel()
    external = np.random.default_rng(4).normal(size=(n, 6))
    kernel.external[...] = external
    kernel.add_external()
    rot = quat_to_rotmat(state[:, 3:7])
    np.testing.assert_allclose(kernel.force_total_N, kernel.force_N + np.einsum(
        "nji,nj->ni", rot, external[:, :3]), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(kernel.torque_total_Nm, kernel.torque_Nm + np.einsum(
        "nji,nj->ni", rot, external[:, 3:]), rtol=1e-12, atol=1e-15)


def test_the_row_wise_vector_math_is_numpys():
    """rotations.cross, unit and skew_vee (the controllers' and the renderer's) against
    numpy's cross product, norm and the matrix's transpose, on random rows."""
    rng = np.random.default_rng(7)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    np.testing.assert_allclose(cross(a, b), np.cross(a, b), rtol=1e-12, atol=1e-12)
    u = unit(a)
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0, rtol=1e-12)
    np.testing.assert_allclose(u * np.linalg.norm(a, axis=1)[:, None], a, rtol=1e-12)
    m = rng.normal(size=(50, 3, 3))
    skew = 0.5 * (m - np.transpose(m, (0, 2, 1)))
    w = skew_vee(m)
    # the skew part applied to any vector is w × v
    np.testing.assert_allclose(np.einsum("nij,nj->ni", skew, b), np.cross(w, b), rtol=1e-12,
                               atol=1e-12)
