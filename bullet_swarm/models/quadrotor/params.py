"""The Crazyflie 2.1 constants: the one place for the drone's physical figures.

``assets/crazyflie21.urdf`` repeats the mass, inertia and geometry for PyBullet;
``tests/test_quadrotor.py`` loads the URDF and checks it against this dataclass, so the two
cannot drift apart silently.

Body frame: x forward, y left, z up, origin at the centre of mass. X layout; rotor order as the
Crazyflie's M1..M4: 0 front-right, 1 back-right, 2 back-left, 3 front-left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bullet_swarm.constants import GRAVITY_MPS2
from bullet_swarm.resources import asset

#: The asset whose numbers must match :class:`CrazyflieParams` (checked by the tests).
URDF_PATH = asset("crazyflie21.urdf")


@dataclass(frozen=True)
class CrazyflieParams:
    """Physical constants of a Crazyflie 2.1-class quadrotor (SI units, rotor speeds in rpm)."""

    # --- rigid body (docs/method.md §5.2; the same figures as gym-pybullet-drones' cf2x.urdf) ---
    mass_kg: float = 0.027
    """Take-off mass."""
    arm_m: float = 0.0397
    """Centre of mass to motor axis."""
    inertia_kgm2: tuple[float, float, float] = (1.4e-5, 1.4e-5, 2.17e-5)
    """Principal moments (Ixx, Iyy, Izz) about the body axes."""

    # --- rotors (docs/method.md §5.2 / gym-pybullet-drones cf2x.urdf: kf, km, thrust2weight) ---
    prop_radius_m: float = 0.0231
    thrust_coeff_N_per_rpm2: float = 3.16e-10
    """k_f in T = k_f ω² (ω in rpm)."""
    torque_coeff_Nm_per_rpm2: float = 7.94e-12
    """k_m in Q = k_m ω² (ω in rpm): the rotor's drag torque, felt by the body as reaction."""
    thrust_to_weight: float = 2.25
    """Total maximum thrust / weight: 0.596 N in all, which fixes the maximum rotor speed."""
    rotor_min_rpm: float = 0.0
    """Brushed coreless motors driven by PWM stop at 0 % duty; the firmware idles at 0 by default."""
    spin_dirs: tuple[int, int, int, int] = (1, -1, 1, -1)
    """+1: the rotor spins counter-clockwise seen from above (angular velocity +z). M1 and M3
    counter-clockwise, M2 and M4 clockwise, as in CrazyS' crazyflie2.xacro (front-right and
    back-left 'ccw')."""
    rotor_height_m: float = 0.011
    """Rotor disc plane above the centre of mass. Ours: the Crazyflie 2.1 is 29 mm tall with the
    propellers on top and the battery below the PCB; only the collision geometry depends on it
    (thrust is parallel to body z, so its point of application along z makes no moment)."""

    # --- motor dynamics: CrazyS' crazyflie2.xacro (Silano et al. 2018) lists time_constant_up
    # 0.0125 s and time_constant_down 0.025 s among the constants it credits to Förster's
    # identification of the Crazyflie 2.0 (ETH, 2015). A 7 mm coreless motor with a 46 mm prop
    # spinning up in tens of milliseconds is the expected order; RotorS uses the same model. ---
    motor_tau_up_s: float = 0.0125
    """First-order time constant of the rotor speed when it speeds up."""
    motor_tau_down_s: float = 0.025
    """... and when it slows down (no active braking: only aerodynamic drag slows it)."""

    # --- rotor drag in moving air (bullet_swarm/physics/wind.py): F_body = −diag(k_xy, k_xy,
    # k_z)·Σ|ω_i|·Rᵀ(v − W), ω in rad/s. The Crazyflie 2.0's identified coefficients: J. Förster,
    # "System Identification of the Crazyflie 2.0 Nano Quadrocopter", BSc thesis, ETH Zürich
    # 2015 (research-collection.ethz.ch, handle 20.500.11850/214143), as gym-pybullet-drones'
    # cf2x.urdf also lists them (drag_coeff_xy, drag_coeff_z). ---
    drag_coeff_xy: float = 9.1785e-7
    """k_xy, N per (m/s of air-relative velocity) per (rad/s of summed rotor speed)."""
    drag_coeff_z: float = 10.311e-7
    """k_z, the same along body z."""

    gravity_mps2: float = GRAVITY_MPS2

    def __post_init__(self) -> None:
        positive = ("mass_kg", "arm_m", "prop_radius_m", "thrust_coeff_N_per_rpm2",
                    "torque_coeff_Nm_per_rpm2", "motor_tau_up_s", "motor_tau_down_s")
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ValueError(f"CrazyflieParams.{name} must be > 0, got {getattr(self, name)}")
        if not self.thrust_to_weight > 1.0:
            raise ValueError(f"CrazyflieParams.thrust_to_weight must be > 1 (it must lift itself), "
                             f"got {self.thrust_to_weight}")
        if not 0.0 <= self.rotor_min_rpm < self.rotor_max_rpm:
            raise ValueError(f"CrazyflieParams.rotor_min_rpm must be in [0, {self.rotor_max_rpm:.0f}),"
                             f" got {self.rotor_min_rpm}")
        if sorted(self.spin_dirs) != [-1, -1, 1, 1]:
            raise ValueError(f"CrazyflieParams.spin_dirs needs two +1 and two -1, got {self.spin_dirs}")

    # --- derived figures (never stored twice) ---
    @property
    def weight_N(self) -> float:
        return self.mass_kg * self.gravity_mps2

    @property
    def max_thrust_N(self) -> float:
        """All four rotors at full speed: thrust_to_weight · m · g ≈ 0.596 N."""
        return self.thrust_to_weight * self.weight_N

    @property
    def rotor_max_rpm(self) -> float:
        """Speed at which one rotor gives a quarter of max_thrust_N (≈ 21 714 rpm)."""
        return math.sqrt(self.max_thrust_N / (4.0 * self.thrust_coeff_N_per_rpm2))

    @property
    def hover_rpm(self) -> float:
        """Speed at which four rotors carry the weight (≈ 14 476 rpm)."""
        return math.sqrt(self.weight_N / (4.0 * self.thrust_coeff_N_per_rpm2))

    @property
    def rotor_min_thrust_N(self) -> float:
        return self.thrust_coeff_N_per_rpm2 * self.rotor_min_rpm ** 2

    @property
    def rotor_max_thrust_N(self) -> float:
        return self.thrust_coeff_N_per_rpm2 * self.rotor_max_rpm ** 2

    @property
    def footprint_radius_m(self) -> float:
        """Centre to rotor tip, arm + prop radius (0.0628 m): the horizontal extent of the body."""
        return self.arm_m + self.prop_radius_m

    @property
    def inertia_matrix_kgm2(self) -> np.ndarray:
        return np.diag(self.inertia_kgm2)

    @property
    def rotor_positions_m(self) -> np.ndarray:
        """Rotor hub positions in the body frame, shape (4, 3), order M1..M4."""
        d = self.arm_m / math.sqrt(2.0)
        xy = np.array([[d, -d], [-d, -d], [-d, d], [d, d]])
        return np.column_stack([xy, np.full(4, self.rotor_height_m)])

    @property
    def spin_dirs_array(self) -> np.ndarray:
        return np.asarray(self.spin_dirs, dtype=float)
