"""QuadrotorFleet: n rigid-body Crazyflies in the World, flown by acceleration commands.

Owns the drones' PyBullet bodies and the per-physics-step loop: measured state → inner loop
(control.py) → motor lag (rotors.py) → per-rotor thrust and yaw reaction torque applied to the
bodies → optional external forces (downwash) → ``p.stepSimulation``. It offers the same
interface as the point-mass model, so the swarm loop can use either.

PyBullet specifics handled here:

* the URDF is loaded with ``URDF_USE_INERTIA_FROM_FILE`` (otherwise PyBullet replaces the
  inertia by that of the collision shapes' bounding box, 2.8e-5 instead of 1.4e-5 kg·m²) and
  ``URDF_USE_IMPLICIT_CYLINDER`` (true cylinders for the rotor discs, not convex hulls);
* PyBullet's default linear and angular damping (0.04 each) are set to zero: they are not
  physical for a 27 g body and would act as an unmodelled drag; sleeping is disabled, or a
  hovering drone, nearly still, could be frozen by the deactivation logic;
* forces are given in WORLD_FRAME with world positions (for the base, PyBullet takes the
  moment about the centre of mass from the position given) and are cleared by each
  ``stepSimulation``, so they are applied again every step.
"""

from __future__ import annotations

from typing import Callable, Optional

import numpy as np
import pybullet as p

from bullet_swarm.quadrotor.control import ControllerGains, GeometricController, quat_to_rotmat
from bullet_swarm.quadrotor.params import URDF_PATH, CrazyflieParams
from bullet_swarm.quadrotor.rotors import MotorLag, rotor_thrusts_N, yaw_reaction_torque_Nm
from bullet_swarm.world import World

#: Visual shape indices of the URDF that take the agent's colour (body, arms, rotor discs);
#: the motor pods (3-6) keep their dark default, so the four rotors read clearly.
_COLORED_VISUAL_SHAPES = (0, 1, 2, 7, 8, 9, 10)

#: Bodies farther apart than this (times the footprint) cannot touch: skip the exact test.
_BROADPHASE_FACTOR = 2.2


class QuadrotorFleet:
    """n quadrotors, each a rigid body in ``world``, flown by world-frame acceleration commands.

    Parameters
    ----------
    world : World
        Owns the PyBullet client; its ``physics_hz`` is the rate of the inner loop.
    positions_m : (n, 3) array
        Start positions of the centres of mass; the drones start level, at rest, heading +x,
        with the rotors already at hover speed (as if they had been hovering).
    colors : (n, 4) array
        RGBA per drone, values in [0, 1].
    params : CrazyflieParams
    gains : ControllerGains

    Attributes
    ----------
    external_force_hook : callable(fleet, step_index) or None
        Called every physics step after the rotor forces are applied and before
        ``stepSimulation``; ``step_index`` counts physics steps since the fleet was made.
        Forces it applies with ``p.applyExternalForce`` act during that step only.
    yaw_sp_rad : (n,) array
        Heading each drone holds (0 at the start).
    """

    def __init__(self, world: World, positions_m: np.ndarray, colors: np.ndarray,
                 params: CrazyflieParams = CrazyflieParams(),
                 gains: ControllerGains = ControllerGains()) -> None:
        positions_m = np.asarray(positions_m, dtype=float)
        colors = np.asarray(colors, dtype=float)
        if positions_m.ndim != 2 or positions_m.shape[1] != 3:
            raise ValueError(f"positions_m must have shape (n, 3), got {positions_m.shape}")
        n = len(positions_m)
        if colors.shape != (n, 4):
            raise ValueError(f"colors must have shape ({n}, 4), got {colors.shape}")
        self.world = world
        self.params = params
        self.controller = GeometricController(params, gains)
        self._cid = world.client
        self.dt_s = 1.0 / world.physics_hz
        flags = p.URDF_USE_INERTIA_FROM_FILE | p.URDF_USE_IMPLICIT_CYLINDER
        self.body_ids: list[int] = []
        for pos, rgba in zip(positions_m, colors):
            bid = p.loadURDF(str(URDF_PATH), pos.tolist(), [0, 0, 0, 1], flags=flags,
                             physicsClientId=self._cid)
            p.changeDynamics(bid, -1, linearDamping=0.0, angularDamping=0.0,
                             activationState=p.ACTIVATION_STATE_DISABLE_SLEEPING,
                             physicsClientId=self._cid)
            for shape in _COLORED_VISUAL_SHAPES:
                p.changeVisualShape(bid, -1, shapeIndex=shape, rgbaColor=rgba.tolist(),
                                    physicsClientId=self._cid)
            self.body_ids.append(bid)
        world.body_ids.extend(self.body_ids)
        self.n = n
        self.motors = MotorLag(np.full((n, 4), params.hover_rpm), self.dt_s, params)
        self.yaw_sp_rad = np.zeros(n)
        self.external_force_hook: Optional[Callable[["QuadrotorFleet", int], None]] = None
        self.step_index = 0
        self._rotor_pos_body = params.rotor_positions_m          # (4, 3)

    # ----- measured state -----
    def _read(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        cid = self._cid
        get_pose, get_velocity = p.getBasePositionAndOrientation, p.getBaseVelocity
        poses = [get_pose(b, physicsClientId=cid) for b in self.body_ids]
        twists = [get_velocity(b, physicsClientId=cid) for b in self.body_ids]
        pos, quat = zip(*poses)
        vel, omega = zip(*twists)
        return np.array(pos), np.array(quat), np.array(vel), np.array(omega)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """(positions_m (n, 3), velocities_mps (n, 3)) of the centres of mass, world frame."""
        pos, _, vel, _ = self._read()
        return pos, vel

    def attitude_quat(self) -> np.ndarray:
        """Orientations, (n, 4) quaternions xyzw (PyBullet's order), body → world."""
        return np.array([p.getBasePositionAndOrientation(b, physicsClientId=self._cid)[1]
                         for b in self.body_ids])

    def rotor_speeds_rpm(self) -> np.ndarray:
        """Actual (lagged) rotor speeds during the last physics step, (n, 4), rpm."""
        return self.motors.rpm.copy()

    def rotor_thrusts_N(self) -> np.ndarray:
        """Thrust of each rotor during the last physics step, (n, 4), newtons."""
        return rotor_thrusts_N(self.motors.rpm, self.params)

    # ----- stepping -----
    def steps_for(self, duration_s: float) -> int:
        """Physics steps in ``duration_s``; ValueError unless it is a positive whole number."""
        steps = duration_s * self.world.physics_hz
        n_steps = int(round(steps))
        if n_steps < 1 or abs(steps - n_steps) > 1e-6 * max(1.0, steps):
            raise ValueError(f"duration_s={duration_s} must be a positive integer multiple of "
                             f"the physics step 1/{self.world.physics_hz} s")
        return n_steps

    def step(self, accel_cmd_mps2: np.ndarray, duration_s: float) -> None:
        """Hold the acceleration command (n, 3), world frame, for ``duration_s`` of physics."""
        accel = np.asarray(accel_cmd_mps2, dtype=float)
        if accel.shape != (self.n, 3):
            raise ValueError(f"accel_cmd_mps2 must have shape ({self.n}, 3), got {accel.shape}")
        if not np.all(np.isfinite(accel)):
            raise ValueError("accel_cmd_mps2 contains NaN or inf")
        n_steps = self.steps_for(duration_s)
        # The thrust vector and attitude set-points depend on the held command only.
        force, desired = self.controller.setpoint(accel, self.yaw_sp_rad)
        for _ in range(n_steps):
            self._physics_step(force, desired)

    def _physics_step(self, force: np.ndarray, desired: np.ndarray) -> None:
        pos, quat, _, omega_world = self._read()
        rot = quat_to_rotmat(quat)
        omega_body = np.einsum("nji,nj->ni", rot, omega_world)      # Rᵀ ω
        rpm = self.motors.step(
            self.controller.rotor_speeds_from_setpoint(force, desired, rot, omega_body))
        thrust = rotor_thrusts_N(rpm, self.params)                   # (n, 4)
        yaw_torque = yaw_reaction_torque_Nm(rpm, self.params)       # (n,)
        body_z = rot[:, :, 2]                                        # (n, 3)
        forces = (thrust[:, :, None] * body_z[:, None, :]).tolist()  # (n, 4, 3)
        points = (pos[:, None, :] + np.einsum("nij,rj->nri", rot, self._rotor_pos_body)).tolist()
        torques = (yaw_torque[:, None] * body_z).tolist()
        cid, world_frame = self._cid, p.WORLD_FRAME
        apply_force, apply_torque = p.applyExternalForce, p.applyExternalTorque
        for bid, f_i, x_i, tau_i in zip(self.body_ids, forces, points, torques):
            for f_r, x_r in zip(f_i, x_i):
                apply_force(bid, -1, f_r, x_r, world_frame, physicsClientId=cid)
            apply_torque(bid, -1, tau_i, world_frame, physicsClientId=cid)
        if self.external_force_hook is not None:
            self.external_force_hook(self, self.step_index)
        p.stepSimulation(physicsClientId=cid)
        self.step_index += 1

    # ----- contacts -----
    def contacts(self) -> list[tuple[int, int]]:
        """Pairs (i, j), i < j, of drones whose collision shapes touch or overlap now.

        Uses ``p.getClosestPoints`` on the current poses rather than ``p.getContactPoints``,
        which reports the narrow phase of the last ``stepSimulation`` (run before that step's
        integration, so one step old, and empty before the first step).
        """
        pos = self.state()[0]
        reach = _BROADPHASE_FACTOR * self.params.footprint_radius_m
        dist = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=2)
        pairs = []
        for i, j in zip(*np.nonzero(np.triu(dist < reach, k=1))):
            points = p.getClosestPoints(self.body_ids[i], self.body_ids[j], 0.0,
                                        physicsClientId=self._cid)
            if any(pt[8] <= 0.0 for pt in points):
                pairs.append((int(i), int(j)))
        return pairs
