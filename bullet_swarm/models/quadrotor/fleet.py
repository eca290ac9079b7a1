"""QuadrotorFleet: n rigid-body Crazyflies in the World, flown by acceleration commands (or,
with a firmware-like flight controller, by the plan's full-state set-points: ``track``, or
by a set-point held as a Crazyflie's firmware holds a streamed one: ``hold``).

Owns the drones' PyBullet bodies and the per-physics-step loop: measured state (every drone's
pose and velocity in one call, physics/bodies.py) → inner loop, motor lag and rotor wrench
(kernel.py: control.py and rotors.py compiled into one function) → the force sources'
wrenches (the downwash particles, test fixtures), summed → the total wrench applied to the
bodies (one call) → ``p.stepSimulation``. It
offers the :class:`~bullet_swarm.models.base.Fleet` interface of every model, so the swarm loop
can use either, and declares what it offers beyond it (``capabilities``: attitude, rotors and
force sources; full-state set-points when its flight controller takes them) and what it adds
to the log (``log_fields``/``log_row``). With a full-state controller (flight.py) the inner
loop is flight.FullStateLoop, in numpy, and the rest of the step is the same.

Rotor forces: each rotor's thrust acts along body z at the rotor's position, and the rotors'
drag gives a yaw reaction torque. For a rigid body this system of forces is applied through its
exact resultant: one force (0, 0, ΣT) at the centre of mass and one torque Σ r_i × T_i ẑ + yaw
reaction, both in the body frame (``rotors.body_torques_Nm``), i.e. 2 PyBullet calls per drone
instead of 5. The per-rotor application is kept as a reference path (``per_rotor_reference``),
and a test checks that both give the same trajectories.

Force sources (:class:`~bullet_swarm.models.base.ForceSource`, ``add_force_source``) compose:
they are called in the order added, each with the state read at the start of the step (read
again after a source that declares ``moves_bodies``), and their world-frame wrenches about the
centres of mass are summed, turned into the body frame with the attitudes the bodies have
after the last source and added to the rotor wrench (one compiled call,
``CompiledStep.add_external``): no PyBullet call of their own.

PyBullet specifics handled here:

* each drone is a btRigidBody (``useMaximalCoordinates``), not a one-link btMultiBody:
  a single free body needs no articulated-body algorithm, and PyBullet steps and reads
  the rigid body cheaper (docs/implementation.md; bench/physics_floor.py --multibody); the
  motion is the same but for the integrators' treatment of the gyroscopic term (implicit
  for the rigid body, explicit for the multibody; tests/test_quadrotor.py compares the
  two). PyBullet's
  ``getCollisionShapeData`` does not answer for rigid bodies (the tests read the URDF's
  shapes from a multibody load); contacts, rays, AABBs and the ground's collision pair
  work as for multibodies;
* the URDF is loaded with ``URDF_USE_INERTIA_FROM_FILE`` (otherwise PyBullet replaces the
  inertia by that of the collision shapes' bounding box, 2.8e-5 instead of 1.4e-5 kg·m²) and
  ``URDF_USE_IMPLICIT_CYLINDER`` (true cylinders for the rotor discs, not convex hulls);
* PyBullet's default linear and angular damping (0.04 each) are set to zero: they are not
  physical for a 27 g body and would act as an unmodelled drag; sleeping is disabled, or a
  hovering drone, nearly still, could be frozen by the deactivation logic;
* external forces are cleared by each ``stepSimulation``, so they are applied again every
  step. A WORLD_FRAME force's moment is taken, when the call is made, about the base's position
  at that moment; the fleet applies its wrench in LINK_FRAME at the centre of mass, after the
  sources, so a source that moves a body (tests pin sensor drones) neither gives it a moment
  arm nor leaves the rotor thrust pointing along a stale body z;
* the per-body Python calls left (and physics/bodies.py's fallback) pass the client id
  positionally: keyword parsing costs ~30 % of a call.
"""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache
from collections.abc import Sequence

import numpy as np
from scipy.spatial import cKDTree

from bullet_swarm.models.base import (QUADROTOR_CAPABILITIES, ForceSource,
                                      FullStateSetpoint, LogFields, PlanSegment, StepState,
                                      Wrench)
from bullet_swarm.models.quadrotor.control import ControllerGains, GeometricController
from bullet_swarm.models.quadrotor.flight import (FLIGHT_CONTROLLERS, FullStateLoop,
                                                 SetpointStream)
from bullet_swarm.models.quadrotor.kernel import (CompiledStep, GroupedStep,
                                                  reference_step)
from bullet_swarm.airframes import Airframe
from bullet_swarm.models.quadrotor.rotors import (MotorLag, body_torques_Nm, rotor_thrusts_N,
                                                  yaw_reaction_torque_Nm)
from bullet_swarm.physics.bodies import Bodies
from bullet_swarm.physics.bullet import pybullet as p
from bullet_swarm.physics.wind import Wind
from bullet_swarm.physics.world import World
from bullet_swarm.rotations import quat_to_rotmat

__all__ = ["QuadrotorFleet", "StepState", "Wrench"]

#: Visual shape indices of the URDF that take the agent's colour (body, arms, rotor discs);
#: the motor pods (3-6) keep their dark default, so the four rotors read clearly.
_COLORED_VISUAL_SHAPES = (0, 1, 2, 7, 8, 9, 10)

#: Bodies farther apart than this (times the footprint) cannot touch: skip the exact test.
_BROADPHASE_FACTOR = 2.2

#: The drones' collision pairs with the ground are enabled only while some drone's centre of
#: mass is below this height (m). Their collision shapes reach 6.4 cm from the centre, so while
#: all are higher the pairs make no contact and change nothing, but PyBullet tests every drone
#: against the infinite ground plane at every step (2.7 of 4.7 ms per step for 1024 drones).
#: All pairs switch together, and only while no drone is near the ground: switching a pair
#: makes PyBullet rebuild the ground's pairs, which would perturb a drone resting on it.
#: Checked at every physics step before stepSimulation (one reduction): a drone would need
#: 100 m/s to cross it unseen.
GROUND_GATE_M = 0.5

#: Per-drone arrays the model adds to the log (``log_fields``).
_LOG_FIELDS: LogFields = {
    "attitude_xyzw": (("n", 4), float),
    "rotor_speeds_rpm": (("n", 4), float),
    "rotor_thrusts_N": (("n", 4), float),
}

#: How the drones' URDF is loaded: its inertia as written, true cylinders for the rotor discs,
#: the graphics shapes tessellated once and shared by the copies (2.6 instead of 4.5 s for
#: 1024 drones); see the module docstring.
URDF_FLAGS = (p.URDF_USE_INERTIA_FROM_FILE | p.URDF_USE_IMPLICIT_CYLINDER
              | p.URDF_ENABLE_CACHED_GRAPHICS_SHAPES)

_ORIGIN = (0.0, 0.0, 0.0)
#: ndarray.min without its Python wrapper (the same reduction): called at every physics step.
_lowest = np.minimum.reduce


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
    params : Airframe, or a sequence of n
        The airframe of every drone, or of each (kept as ``airframes``): a fleet of mixed
        airframes flies each kind with its own constants (URDF, inner loop, rotors, drag).
    gains : ControllerGains
    air : Wind or None
        The moving air it flies in (bullet_swarm/physics/wind.py): the air particles are
        carried by it and its drag is a force source of its own (``WindDrag.of_fleet``, the
        ``wind`` entry of bullet_swarm.registry.FORCES, which a run adds first). None: still
        air.
    flight : str
        The flight controller (:data:`~bullet_swarm.models.quadrotor.flight.FLIGHT_CONTROLLERS`):
        ``"paper"``, the acceleration interface (the geometric inner loop, compiled), or a
        firmware-like controller that tracks full-state set-points (``track``; the fleet's
        ``capabilities.full_state`` is then True).
    setpoint_anchor : str
        For a full-state controller, where each tick's set-point starts
        (:data:`~bullet_swarm.models.quadrotor.flight.SETPOINT_ANCHORS`).
    flight_controller : object or None
        For tests: the full-state controller itself (the call of
        :class:`~bullet_swarm.models.quadrotor.mellinger.MellingerController`), in place of
        the one ``flight`` names.
    rigid_bodies : bool
        Each drone a btRigidBody (PyBullet's ``useMaximalCoordinates``: the default, cheaper
        to step and to read) or, False, a one-link btMultiBody (reduced coordinates; for
        tests: the two fly the same within the integrators' rounding, see the module
        docstring).
    compiled_io : bool
        Read the drones' states and apply their wrenches through PyBullet's C API, one call
        for all drones (physics/bodies.py), where it can be reached; False: PyBullet's
        per-body Python calls always (the same numbers, slower).
    per_rotor_reference : bool
        For tests only: run the inner loop in numpy (``kernel.reference_step``) and apply each
        rotor's thrust at its position plus the yaw torque (5 PyBullet calls per drone, before
        the sources' wrench), the independent computation the fast path is checked against.

    Attributes
    ----------
    capabilities : Capabilities
        Attitude, rotors and force sources.
    airframes : tuple of Airframe
        Each drone's constants (rotor positions, propeller radius, mass, ...).
    airframe : Airframe
        The constants of every drone (a property: ValueError in a mixed fleet).
    air : Wind or None
        The moving air (None: still air).
    controller : GeometricController
        The inner loop (its gains, mixer and derived matrices): the first drone's airframe's
        (in a mixed fleet each kind has its own, in the compiled step).
    n : int
    body_ids : list of int
        PyBullet body uid of each drone.
    step_index : int
        Physics steps since the fleet was made (what force sources are called with).
    yaw_sp_rad : (n,) array
        Heading each drone holds (0 at the start).
    """

    capabilities = QUADROTOR_CAPABILITIES

    def __init__(self, world: World, positions_m: np.ndarray, colors: np.ndarray,
                 params: Airframe | Sequence[Airframe] = Airframe(),
                 gains: ControllerGains = ControllerGains(), *,
                 per_rotor_reference: bool = False, air: Wind | None = None,
                 flight: str = "paper", setpoint_anchor: str = "setpoint",
                 flight_controller=None, rigid_bodies: bool = True,
                 compiled_io: bool = True) -> None:
        positions_m = np.asarray(positions_m, dtype=float)
        colors = np.asarray(colors, dtype=float)
        if positions_m.ndim != 2 or positions_m.shape[1] != 3:
            raise ValueError(f"positions_m must have shape (n, 3), got {positions_m.shape}")
        n = len(positions_m)
        if colors.shape != (n, 4):
            raise ValueError(f"colors must have shape ({n}, 4), got {colors.shape}")
        self.world = world
        airframes = ((params,) * n if isinstance(params, Airframe) else tuple(params))
        if len(airframes) != n or not all(isinstance(a, Airframe) for a in airframes):
            raise ValueError(f"params must be one Airframe or {n}, one per drone")
        self.airframes = airframes
        kinds = list(dict.fromkeys(airframes))             # in order of first appearance
        # the contacts' broad phase: bodies farther apart cannot touch (once, not per tick)
        self._broadphase_reach_m = _BROADPHASE_FACTOR * max(
            (a.footprint_radius_m for a in kinds), default=0.0)
        self._uniform = len(kinds) == 1
        # (no drone: the airframe given, for the controller and the motors that stay unused)
        params = airframes[0] if n else (params if isinstance(params, Airframe)
                                         else Airframe())
        self.controller = GeometricController(params, gains)
        self._cid = world.client
        self.dt_s = 1.0 / world.physics_hz
        self.body_ids: list[int] = []
        for pos, rgba, frame in zip(positions_m, colors, airframes):
            bid = p.loadURDF(str(frame.urdf_path), pos.tolist(), [0, 0, 0, 1], flags=URDF_FLAGS,
                             useMaximalCoordinates=rigid_bodies,
                             physicsClientId=self._cid)
            p.changeDynamics(bid, -1, linearDamping=0.0, angularDamping=0.0,
                             activationState=p.ACTIVATION_STATE_DISABLE_SLEEPING,
                             physicsClientId=self._cid)
            for shape in _COLORED_VISUAL_SHAPES:
                p.changeVisualShape(bid, -1, shapeIndex=shape, rgbaColor=rgba.tolist(),
                                    physicsClientId=self._cid)
            self.body_ids.append(bid)
        world.body_ids.extend(self.body_ids)
        self._bodies = Bodies(self._cid, self.body_ids, compiled=compiled_io)
        self.n = n
        self._ground_id = world.ground_id
        self._ground_pairs_on = True                   # PyBullet's default
        self._gate_ground(positions_m[:, 2])
        if self._uniform:
            hover = np.full((n, 4), params.hover_rpm)
        else:
            hover = np.repeat([[a.hover_rpm] for a in airframes], 4, axis=1)
            if per_rotor_reference:
                raise ValueError("per_rotor_reference flies one airframe only")
        if flight not in FLIGHT_CONTROLLERS:
            raise ValueError(f"flight must be one of {', '.join(FLIGHT_CONTROLLERS)}, got "
                             f"{flight!r}")
        self._loop: FullStateLoop | None = None
        if flight != "paper":
            if per_rotor_reference:
                raise ValueError("per_rotor_reference flies the paper's inner loop only")
            self.capabilities = replace(QUADROTOR_CAPABILITIES, full_state=True)
            self._loop = FullStateLoop(flight, airframes, hover, self.dt_s,
                                       controller=flight_controller)
            self._stream = SetpointStream(setpoint_anchor)
            self._motors: MotorLag | None = None
            self._kernel: CompiledStep | GroupedStep | None = None
            if not self._uniform:
                self._thrust_coeff = np.array([[a.thrust_coeff_N_per_rpm2] for a in airframes])
                self._kind_rows = [(kind, np.asarray([i for i, a in enumerate(airframes)
                                                      if a == kind], dtype=np.int64))
                                   for kind in kinds]
        elif per_rotor_reference:
            self._motors = MotorLag(hover, self.dt_s, params)
            self._kernel = None
        elif self._uniform:
            self._motors = None
            self._kernel = CompiledStep(self.controller, n, self.dt_s, hover)
        else:
            self._motors = None
            groups = [[i for i, a in enumerate(airframes) if a == kind] for kind in kinds]
            self._kernel = GroupedStep([GeometricController(kind, gains) for kind in kinds],
                                       groups, self.dt_s, hover)
            self._thrust_coeff = np.array([[a.thrust_coeff_N_per_rpm2] for a in airframes])
            # each airframe kind with its drones' indices (a failed rotor's share is its own)
            self._kind_rows = [(kind, np.asarray(g, dtype=np.int64))
                               for kind, g in zip(kinds, groups)]
        self.yaw_sp_rad = np.zeros(n)
        self._sources: list[ForceSource] = []
        # per source index: the last wrench tuple it returned and its checked arrays
        self._last_checked: dict[int, tuple] = {}
        self.step_index = 0
        self._rotor_pos_body = params.rotor_positions_m          # (4, 3)
        self._rotor_alive: np.ndarray | None = None  # (n, 4) 1.0/0.0 once a rotor fails
        self.air = air

    @property
    def airframe(self) -> Airframe:
        """The airframe of every drone; ValueError in a fleet of mixed airframes (see
        ``airframes``)."""
        if not self._uniform:
            raise ValueError("this fleet mixes airframes: read airframes[i], one per drone")
        return self.airframes[0]

    @property
    def mixed(self) -> bool:
        """True when the drones do not all have the same airframe."""
        return not self._uniform

    # ----- the ground -----
    def _gate_ground(self, z_m: np.ndarray) -> None:
        """Enable the drones' collision pairs with the ground while some drone's centre is
        below GROUND_GATE_M, disable them while all are above (``z_m`` (n,): the heights the
        bodies are stepped from)."""
        near = bool(_lowest(z_m) < GROUND_GATE_M) if len(z_m) else True
        if near != self._ground_pairs_on:
            ground, cid, on = self._ground_id, self._cid, int(near)
            for bid in self.body_ids:
                p.setCollisionFilterPair(ground, bid, -1, -1, on, physicsClientId=cid)
            self._ground_pairs_on = near

    @property
    def ground_pairs_on(self) -> bool:
        """Whether the drones' collision pairs with the ground are on (see GROUND_GATE_M)."""
        return self._ground_pairs_on

    # ----- force sources -----
    def add_force_source(self, source: ForceSource) -> None:
        """Call ``source.wrench(fleet, step_index, state)`` at every physics step from now on,
        after the sources added before it (see the module docstring)."""
        if not isinstance(source, ForceSource):
            raise TypeError(f"{type(source).__name__} is not a ForceSource: it needs "
                            "moves_bodies, wrench(fleet, step_index, state), log_fields() "
                            "and log_row()")
        if any(source is s for s in self._sources):
            raise ValueError(f"{type(source).__name__} was already added to this fleet")
        self._sources.append(source)

    @property
    def force_sources(self) -> tuple[ForceSource, ...]:
        """The sources added, in the order they are called."""
        return tuple(self._sources)

    # ----- measured state -----
    def _read(self) -> np.ndarray:
        """(n, 13) state, kernel.py's layout (physics/bodies.py: one C call for all drones, or
        one pose and one velocity call per drone)."""
        return self._bodies.read()

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """(positions_m (n, 3), velocities_mps (n, 3)) of the centres of mass, world frame."""
        raw = self._read()
        return raw[:, 0:3], raw[:, 7:10]

    def attitude_xyzw(self) -> np.ndarray:
        """Orientations, (n, 4) quaternions xyzw (PyBullet's order), body → world."""
        return self._read()[:, 3:7].copy()

    #: The former name of :meth:`attitude_xyzw`.
    attitude_quat = attitude_xyzw

    @property
    def _rpm(self) -> np.ndarray:
        if self._loop is not None:
            return self._loop.rpm
        if self._kernel is not None:
            return self._kernel.rpm
        assert self._motors is not None            # the per-rotor reference path has them
        return self._motors.rpm

    def rotor_speeds_rpm(self) -> np.ndarray:
        """Actual (lagged) rotor speeds during the last physics step, (n, 4), rpm."""
        return self._rpm.copy()

    def rotor_thrusts_N(self) -> np.ndarray:
        """Thrust of each rotor during the last physics step, (n, 4), newtons (0 for a
        failed rotor)."""
        if self._uniform:
            thrust = rotor_thrusts_N(self._rpm, self.airframe)
        else:
            rpm = self._rpm
            thrust = self._thrust_coeff * rpm * rpm
        return thrust if self._rotor_alive is None else thrust * self._rotor_alive

    # ----- faults -----
    def fail_rotor(self, agent: int, rotor: int) -> None:
        """From the next physics step on, rotor ``rotor`` (0-3, the airframe's order) of
        drone ``agent`` gives neither thrust nor drag torque (a motor or propeller lost in
        flight). The inner loop is not told: it keeps commanding all four rotors, so the
        drone rolls over and falls (bullet_swarm/sense, docs/method.md "Faults")."""
        if not (0 <= agent < self.n and 0 <= rotor < 4):
            raise ValueError(f"no rotor {rotor} of drone {agent} (n = {self.n}, rotors 0-3)")
        if self._rotor_alive is None:
            self._rotor_alive = np.ones((self.n, 4))
        self._rotor_alive[agent, rotor] = 0.0

    def _remove_failed_rotors(self, rpm: np.ndarray, force: np.ndarray,
                              torque: np.ndarray) -> None:
        """Subtract the failed rotors' share from the rotors' body-frame wrench (in place):
        thrust along body z and r × T ẑ plus the drag reaction, as rotors.body_torques_Nm,
        each drone with its own airframe's constants (one call per airframe kind)."""
        assert self._rotor_alive is not None       # called once a rotor has failed
        lost = rpm * (1.0 - self._rotor_alive)
        if self._uniform:
            force[:, 2] -= rotor_thrusts_N(lost, self.airframe).sum(axis=1)
            torque -= body_torques_Nm(lost, self.airframe)
            return
        for kind, rows in self._kind_rows:
            lost_k = lost[rows]
            force[rows, 2] -= rotor_thrusts_N(lost_k, kind).sum(axis=1)
            torque[rows] -= body_torques_Nm(lost_k, kind)

    # ----- log -----
    def log_fields(self) -> LogFields:
        """Per-drone log arrays: attitude_xyzw (n, 4), rotor_speeds_rpm (n, 4) and
        rotor_thrusts_N (n, 4); in moving air also wind_mps (3,), the air's velocity."""
        fields = dict(_LOG_FIELDS)
        if self.air is not None:
            fields["wind_mps"] = ((3,), float)
        return fields

    def log_row(self) -> dict[str, np.ndarray]:
        """Their values now: the attitudes read now, the rotor speeds and thrusts of the last
        physics step (and the wind over the coming one)."""
        row = {"attitude_xyzw": self.attitude_xyzw(), "rotor_speeds_rpm": self.rotor_speeds_rpm(),
               "rotor_thrusts_N": self.rotor_thrusts_N()}
        if self.air is not None:
            row["wind_mps"] = self.air.velocity_mps(self.step_index).copy()
        return row

    # ----- stepping -----
    def steps_for(self, duration_s: float) -> int:
        """Physics steps in ``duration_s``; ValueError unless it is a positive whole number."""
        steps = duration_s * self.world.physics_hz
        n_steps = round(steps)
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
        if self._loop is not None:
            raise TypeError(f"this fleet flies full-state set-points ({self._loop.kind!r}): "
                            "call track(segment, duration_s)")
        # The thrust vector and attitude set-points depend on the held command only.
        if self._kernel is None:
            force, desired = self.controller.setpoint(accel, self.yaw_sp_rad)
            setpoint = np.column_stack([force, desired.reshape(self.n, 9)])
            for _ in range(n_steps):
                self._physics_step_per_rotor(setpoint)
            return
        self._kernel.hold(accel, self.yaw_sp_rad)
        for _ in range(n_steps):
            self._physics_step()

    def track(self, segment: PlanSegment, duration_s: float) -> None:
        """Fly the plan's first step (the state it planned from, the acceleration held) for
        ``duration_s``: the tick's set-point starts there or where the last one ended (the
        anchor, flight.SetpointStream), and at every physics step the flight controller gets
        the set-point of that instant (``PlanSegment.at``). TypeError for the paper's loop."""
        if self._loop is None:
            raise TypeError("this fleet flies acceleration commands (flight 'paper'): call "
                            "step(accel_cmd_mps2, duration_s)")
        for name in ("positions_m", "velocities_mps", "accelerations_mps2", "feedforward_mps2"):
            if getattr(segment, name) is None and name == "feedforward_mps2":
                continue
            value = np.asarray(getattr(segment, name), dtype=float)
            if value.shape != (self.n, 3) or not np.all(np.isfinite(value)):
                raise ValueError(f"segment.{name} must be a finite ({self.n}, 3) array")
        n_steps = self.steps_for(duration_s)
        positions, velocities = self.state()
        segment = self._stream.segment(segment, duration_s, positions, velocities)
        for k in range(n_steps):
            self._physics_step_full_state(segment.at(k * self.dt_s, self.yaw_sp_rad))

    def hold(self, setpoint: FullStateSetpoint, duration_s: float) -> None:
        """Fly one full-state set-point, unchanged, for ``duration_s``: what a Crazyflie's
        firmware does with a streamed set-point until the next one arrives (the dry run of
        bullet_swarm/fly). The same flight controller and physics step as :meth:`track`;
        TypeError for the paper's loop."""
        if self._loop is None:
            raise TypeError("this fleet flies acceleration commands (flight 'paper'): call "
                            "step(accel_cmd_mps2, duration_s)")
        for name in ("positions_m", "velocities_mps", "accelerations_mps2"):
            value = np.asarray(getattr(setpoint, name), dtype=float)
            if value.shape != (self.n, 3) or not np.all(np.isfinite(value)):
                raise ValueError(f"setpoint.{name} must be a finite ({self.n}, 3) array")
        for _ in range(self.steps_for(duration_s)):
            self._physics_step_full_state(setpoint)

    def _physics_step_full_state(self, setpoint: FullStateSetpoint) -> None:
        """One physics step of a firmware-like flight controller (numpy, flight.py) towards
        ``setpoint``, the rotor wrench applied as the compiled path applies it (LINK_FRAME,
        at the centre)."""
        loop = self._loop
        assert loop is not None                    # the caller checked this fleet has one
        raw = self._read()
        rot = quat_to_rotmat(raw[:, 3:7])
        force, torque = loop.step(setpoint, raw, rot)
        if self._rotor_alive is not None:
            self._remove_failed_rotors(loop.rpm, force, torque)
        if self._sources:
            total = np.empty((self.n, 6))
            now = self._gather(StepState(raw), total)
            if now is not None:
                rot_now = rot if now is raw else quat_to_rotmat(now[:, 3:7])
                # each drone's rows f, τ times R are (Rᵀ f)ᵀ, (Rᵀ τ)ᵀ: the body frame
                body = total.reshape(self.n, 2, 3) @ rot_now
                force = force + body[:, 0]
                torque = torque + body[:, 1]
            self._gate_ground(now[:, 2] if now is not None else self._heights_now(raw))
        else:
            self._gate_ground(raw[:, 2])
        self._apply_and_step(force, torque)

    def _physics_step(self) -> None:
        raw = self._read()
        kernel = self._kernel
        assert kernel is not None                  # step() takes this path with a kernel only
        kernel.state[...] = raw
        kernel()
        if self._rotor_alive is not None:
            self._remove_failed_rotors(kernel.rpm, kernel.force_N, kernel.torque_Nm)
        forces, torques = kernel.force_N, kernel.torque_Nm
        if self._sources:
            now = self._gather(StepState(raw), kernel.external)
            if now is not None:
                if now is not raw:                      # a source moved bodies
                    kernel.state[...] = now
                kernel.add_external()
                forces, torques = kernel.force_total_N, kernel.torque_total_Nm
            self._gate_ground(now[:, 2] if now is not None else self._heights_now(raw))
        else:
            self._gate_ground(raw[:, 2])
        self._apply_and_step(forces, torques)

    def _apply_and_step(self, forces: np.ndarray, torques: np.ndarray) -> None:
        """Each body's wrench (n, 3) N and (n, 3) N·m, body frame, at its centre, then one
        physics step."""
        self._bodies.apply(forces, torques)
        p.stepSimulation(self._cid)
        self.step_index += 1

    def _heights_now(self, raw: np.ndarray) -> np.ndarray:
        """The heights the bodies will be stepped from: ``raw``'s, or read again if a source
        that moves bodies ran this step (and returned no wrench, so nothing was re-read)."""
        if any(s.moves_bodies for s in self._sources):
            return self._read()[:, 2]
        return raw[:, 2]

    def _gather(self, state: StepState, total: np.ndarray) -> np.ndarray | None:
        """Call the sources for this step and write the sum of their wrenches, world frame,
        into ``total`` (n, 6): force then torque. Returns None when every source returned
        None, else the (n, 13) state the bodies are in now, whose attitudes turn the sum into
        the body frame: ``state.raw`` itself, or read again after the last source that moved
        bodies (the fleet applies the wrench in LINK_FRAME, so it then acts in the world
        frame the sources meant on the body where it is)."""
        some, stale = False, False
        for k, source in enumerate(self._sources):
            if stale:                   # only when a later source needs it
                state, stale = StepState(self._read()), False
            returned = source.wrench(self, self.step_index, state)
            if returned is not None:
                forces, torques = self._checked(returned, k, source)
                if some:
                    total[:, :3] += forces
                    total[:, 3:] += torques
                else:
                    total[:, :3] = forces
                    total[:, 3:] = torques
                    some = True
            stale = source.moves_bodies
        if not some:
            return None
        return self._read() if stale else state.raw

    def _checked(self, returned, k: int, source: ForceSource) -> tuple[np.ndarray, np.ndarray]:
        """A source's returned wrench as (forces_N (n, 3), torques_Nm (n, 3)) arrays;
        TypeError or ValueError naming the source if it is not that. The same tuple of
        float arrays returned again (the particles hold a window's wrench over its steps) is
        not checked again: a tuple cannot change what it holds, nor an array its shape."""
        last = self._last_checked.get(k)
        if last is not None and last[0] is returned:
            return last[1], last[2]
        name = f"force source {k} ({type(source).__name__})"
        try:
            forces, torques = returned
            forces, torques = np.asarray(forces, dtype=float), np.asarray(torques, dtype=float)
        except (TypeError, ValueError) as err:
            raise TypeError(f"{name} must return None or (forces_N, torques_Nm)") from err
        if forces.shape != (self.n, 3) or torques.shape != (self.n, 3):
            raise ValueError(f"{name} returned forces {forces.shape} and torques "
                             f"{torques.shape}, both must have shape ({self.n}, 3)")
        if (isinstance(returned, tuple) and len(returned) == 2 and forces is returned[0]
                and torques is returned[1]):          # (no copy made: the source's own)
            self._last_checked[k] = (returned, forces, torques)
        return forces, torques

    def _physics_step_per_rotor(self, setpoint: np.ndarray) -> None:
        """The reference path: numpy inner loop, each rotor's thrust applied at its position."""
        raw = self._read()
        pos = raw[:, 0:3]
        rot = quat_to_rotmat(raw[:, 3:7])
        assert self._motors is not None            # per_rotor_reference: its motors
        rpm, _, _ = reference_step(self.controller, self._motors, raw, setpoint)
        if self._rotor_alive is not None:
            rpm = rpm * self._rotor_alive                            # failed rotors: nothing
        thrust = rotor_thrusts_N(rpm, self.airframe)                 # (n, 4)
        yaw_torque = yaw_reaction_torque_Nm(rpm, self.airframe)     # (n,)
        body_z = rot[:, :, 2]                                        # (n, 3)
        forces = (thrust[:, :, None] * body_z[:, None, :]).tolist()  # (n, 4, 3)
        points = (pos[:, None, :] + np.einsum("nij,rj->nri", rot, self._rotor_pos_body)).tolist()
        torques = (yaw_torque[:, None] * body_z).tolist()
        cid, world_frame = self._cid, p.WORLD_FRAME
        for bid, f_i, x_i, tau_i in zip(self.body_ids, forces, points, torques):
            for f_r, x_r in zip(f_i, x_i):
                p.applyExternalForce(bid, -1, f_r, x_r, world_frame, cid)
            p.applyExternalTorque(bid, -1, tau_i, world_frame, cid)
        if self._sources:
            total = np.empty((self.n, 6))
            now = self._gather(StepState(raw), total)
            if now is not None:
                # (n, 2, 3) @ (n, 3, 3): each drone's rows f, τ times R are (Rᵀ f)ᵀ, (Rᵀ τ)ᵀ
                body = total.reshape(self.n, 2, 3) @ quat_to_rotmat(now[:, 3:7])
                for bid, (f_i, tau_i) in zip(self.body_ids, body.tolist()):
                    p.applyExternalForce(bid, -1, f_i, _ORIGIN, p.LINK_FRAME, cid)
                    p.applyExternalTorque(bid, -1, tau_i, p.LINK_FRAME, cid)
            self._gate_ground(now[:, 2] if now is not None else self._heights_now(raw))
        else:
            self._gate_ground(raw[:, 2])
        p.stepSimulation(cid)
        self.step_index += 1

    # ----- contacts -----
    def contacts(self, positions_m: np.ndarray | None = None) -> list[tuple[int, int]]:
        """Pairs (i, j), i < j, of drones whose collision shapes touch or overlap now.

        ``positions_m`` (n, 3): the current centres of mass if the caller has just read them
        (the broad phase needs them); otherwise they are read here.

        Uses ``p.getClosestPoints`` on the current poses rather than ``p.getContactPoints``,
        which reports the narrow phase of the last ``stepSimulation`` (run before that step's
        integration, so one step old, and empty before the first step).
        """
        pos = self.state()[0] if positions_m is None else np.asarray(positions_m, float)
        reach = self._broadphase_reach_m
        pairs = []
        for i, j in close_pairs(pos, reach).tolist():
            points = p.getClosestPoints(self.body_ids[i], self.body_ids[j], 0.0,
                                        physicsClientId=self._cid)
            if any(pt[8] <= 0.0 for pt in points):
                pairs.append((i, j))
        return pairs


#: Drones below which :func:`close_pairs` takes every pair rather than the k-d tree, whose
#: fixed cost dominates a small fleet's broad phase (once a tick). Measured (random layouts
#: at ~1.3 pairs per drone, best of 5 x 500 calls, shared 2-core EPYC at load 9): 39 against
#: 125 µs at 8 drones, 89 against 150 at 32, 273 against 182 at 48.
CLOSE_PAIRS_BRUTE_BELOW = 40


@lru_cache(maxsize=8)
def _upper_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Every pair (i, j), i < j, of n points, sorted (i, then j)."""
    i, j = np.triu_indices(n, k=1)
    return i.astype(np.int64), j.astype(np.int64)


def close_pairs(positions_m: np.ndarray, reach_m: float) -> np.ndarray:
    """(k, 2) pairs i < j of the points (n, 3) closer than ``reach_m``, sorted (i, then j):
    every pair's distance below :data:`CLOSE_PAIRS_BRUTE_BELOW` points, else from a k-d tree
    (scipy's cKDTree), O(n log n); the same pairs as all n² distances ``< reach_m``, but, for
    the tree, for distances within rounding of ``reach_m`` (it tests ≤ on its own numbers)."""
    positions_m = np.asarray(positions_m, dtype=float)
    if len(positions_m) < 2:
        return np.empty((0, 2), dtype=np.int64)
    if len(positions_m) < CLOSE_PAIRS_BRUTE_BELOW:
        i, j = _upper_pairs(len(positions_m))
        gap = positions_m[i] - positions_m[j]
        close = np.einsum("ki,ki->k", gap, gap) < reach_m * reach_m
        return np.stack([i[close], j[close]], axis=1)
    found = cKDTree(positions_m).query_pairs(reach_m, output_type="ndarray")
    if len(found) == 0:
        return np.empty((0, 2), dtype=np.int64)
    gap = positions_m[found[:, 0]] - positions_m[found[:, 1]]
    found = found[np.einsum("ki,ki->k", gap, gap) < reach_m * reach_m]   # strictly closer
    return found[np.lexsort((found[:, 1], found[:, 0]))].astype(np.int64)
