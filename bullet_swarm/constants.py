"""Physical constants and defaults shared by the models, the world and the scenario (SI units)."""

GRAVITY_MPS2 = 9.81
"""Standard gravity, m/s² (rounded as gym-pybullet-drones and the Crazyflie firmware use it)."""

PHYSICS_HZ = 240.0
"""The default physics rate, Hz: the scenario's ``physics_hz`` and a bare World's (PyBullet's
own default step, and the rate of gym-pybullet-drones' examples)."""
