"""bullet_swarm: downwash-aware multi-quadrotor navigation.

Distributed MPC (CasADi) following a time-varying vector field along a shared curve, with ORCA
collision-avoidance constraints on the horizontal velocity only (2D) or, as a baseline, on the
full 3D velocity; simulated in PyBullet.
"""

__version__ = "0.1.0"
