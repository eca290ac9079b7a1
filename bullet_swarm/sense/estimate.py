"""Each agent's estimate of its own state: the truth plus noise (``[sensing]``).

Owns the noise model and its random stream: white Gaussian noise on position and velocity
(std. devs. ``position_sigma_m``, ``velocity_sigma_mps`` per axis, drawn anew every control
tick), plus a constant per-agent offset drawn once per run (``position_bias_m``,
``velocity_bias_mps``), as a motion-capture calibration error or an on-board estimator's drift
over a short flight would be. Seeded from the scenario seed (stream :data:`STREAM`).
"""

from __future__ import annotations

import numpy as np

from bullet_swarm.sense.config import SensingConfig

#: The random stream of the own-state noise: numpy ``default_rng([seed, STREAM])``.
STREAM = 1201


class OwnStateNoise:
    """The own-state estimates of n agents: :meth:`estimate` once per control tick."""

    def __init__(self, config: SensingConfig, n: int, seed: int) -> None:
        self.config = config
        self.rng = np.random.default_rng([seed, STREAM])
        # the constant offsets first, so that they do not depend on the run's length
        self.bias_p_m = self.rng.normal(0.0, config.position_bias_m, (n, 3))
        self.bias_v_mps = self.rng.normal(0.0, config.velocity_bias_mps, (n, 3))
        self.n = n

    @property
    def position_sigma_m(self) -> float:
        """The std. dev. of an estimate's position error per axis, noise and offset, m."""
        c = self.config
        return float(np.hypot(c.position_sigma_m, c.position_bias_m))

    def estimate(self, p_m: np.ndarray, v_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(positions (n, 3) m, velocities (n, 3) m/s) as the agents estimate them now."""
        c = self.config
        noise = self.rng.normal(0.0, 1.0, (2, self.n, 3))
        return (p_m + self.bias_p_m + c.position_sigma_m * noise[0],
                v_mps + self.bias_v_mps + c.velocity_sigma_mps * noise[1])
