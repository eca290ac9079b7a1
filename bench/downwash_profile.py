"""Benchmark: the downwash force on a sensor drone below a hovering Crazyflie, against the
empirical model of gym-pybullet-drones and the momentum-flux bound.

Each sensor is a Crazyflie held still (its base put back, level and at rest, before every
physics step) at a vertical distance Δz (0.2…2 m) below and a horizontal offset Δxy from its
own upper drone, which hovers with a PD hold; all pairs fly in one world, 3 m apart, so they do not
interact. The time-averaged downward force is the impulse the particle system books on the
sensor divided by the measuring time.

Compared with:

* gym-pybullet-drones' ``BaseAviary._downwash`` (fit to Crazyflie experiments at UTIAS):
  F_z = −α·exp(−½(Δxy/β)²), α = 2267.18·(R/(4Δz))² in newtons (it is applied as is with
  ``p.applyExternalForce``, not scaled by the thrust), β = 0.16·Δz − 0.11, R = 0.0231 m (the
  cf2x.urdf has 0.023135). β ≤ 0 for Δz ≤ 0.6875 m: the lateral width shrinks to zero there
  and grows with |β| below, so off-axis values under ≈ 0.7 m are meaningless; on the axis the
  exponential is 1 and α alone remains;
* the momentum-flux bound: the thrust of the drone above (a body absorbing the whole jet).

Prints a markdown table and writes docs/downwash_profile.png.

    /tmp/venv/bin/python bench/downwash_profile.py [--sim-s 3] [--out docs/downwash_profile.png]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pybullet as p

from bullet_swarm import extras
from bullet_swarm.physics.downwash.params import DownwashParams
from bullet_swarm.physics.downwash.system import ParticleSystem
from bullet_swarm.models.quadrotor import QuadrotorFleet
from bullet_swarm.physics.world import World, agent_colors

DZ_M = (0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.25, 1.5, 2.0)
DXY_M = (0.0, 0.05, 0.1, 0.15, 0.2, 0.3)
UPPER_Z_M = 2.6
KP, KD = 6.0, 4.0
CONTROL_PERIOD_S = 0.05
ROOT = Path(__file__).resolve().parents[1]


def empirical_force_N(dz_m, dxy_m, prop_radius_m: float = 0.0231):
    """gym-pybullet-drones' downwash force magnitude (N, downward); NaN where β ≤ 0 off-axis
    (the fit is singular at Δz = 0.6875 m and has a negative width below)."""
    dz, dxy = np.asarray(dz_m, float), np.asarray(dxy_m, float)
    alpha = 2267.18 * (prop_radius_m / (4.0 * dz)) ** 2
    beta = 0.16 * dz - 0.11
    with np.errstate(divide="ignore", invalid="ignore"):
        force = alpha * np.exp(-0.5 * (dxy / beta) ** 2)
    return np.where(dxy == 0.0, alpha, np.where(beta > 0.0, force, np.nan))


class PinSensors:
    """A force source that puts the sensor drones back at their start, level and at rest,
    before every physics step (it moves bodies and adds no force)."""

    moves_bodies = True

    def __init__(self, world: World, start_m: np.ndarray, sensors) -> None:
        self.client, self.start_m, self.sensors = world.client, start_m, list(sensors)

    def wrench(self, fleet: QuadrotorFleet, step_index: int, state) -> None:
        for j in self.sensors:
            p.resetBasePositionAndOrientation(fleet.body_ids[j], self.start_m[j].tolist(),
                                              [0, 0, 0, 1], physicsClientId=self.client)
            p.resetBaseVelocity(fleet.body_ids[j], [0, 0, 0], [0, 0, 0],
                                physicsClientId=self.client)

    def log_fields(self) -> dict:
        return {}

    def log_row(self) -> dict:
        return {}


def measure(pairs: list[tuple[float, float]], sim_s: float, warmup_s: float = 0.6,
            params: DownwashParams | None = None, seed: int = 0):
    """Time-averaged downward force on each sensor (N) and the mean thrust of its upper drone.
    The default particle cap is raised to fit every pair's whole wake (the cap would otherwise
    drop the oldest particles, the far wake, first)."""
    n = len(pairs)
    if params is None:
        rate = DownwashParams().emission_rate_hz
        lifetime = DownwashParams().lifetime_s
        params = DownwashParams(max_particles=int(1.2 * 2 * n * 4 * rate * lifetime))
    uppers = np.array([[3.0 * (i % 10), 3.0 * (i // 10), UPPER_Z_M] for i in range(n)])
    sensors = uppers + np.array([[dxy, 0.0, -dz] for dz, dxy in pairs])
    start = np.vstack([uppers, sensors])
    with World(physics_hz=240.0) as world:
        fleet = QuadrotorFleet(world, start, agent_colors(2 * n))

        fleet.add_force_source(PinSensors(world, start, range(n, 2 * n)))  # before the wake
        system = ParticleSystem(world, fleet, params, seed=seed)
        fleet.add_force_source(system)

        def hold() -> None:
            pos, vel = fleet.state()
            fleet.step(KP * (start - pos) - KD * vel, CONTROL_PERIOD_S)

        for _ in range(int(round(warmup_s / CONTROL_PERIOD_S))):
            hold()
        system.pop_tick_totals()
        ticks = int(round(sim_s / CONTROL_PERIOD_S))
        thrust = np.zeros(n)
        for _ in range(ticks):
            hold()
            thrust += fleet.rotor_thrusts_N()[:n].sum(axis=1) / ticks
        impulse, _ = system.pop_tick_totals()
    return -impulse[n:, 2] / (ticks * CONTROL_PERIOD_S), thrust


def plot(force: np.ndarray, thrust_N: float, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dz_fine = np.linspace(0.15, 2.1, 300)
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.2))
    ax0.plot(DZ_M, force[:, 0], "o-", color="C0", label="particles (ours), Δxy = 0")
    ax0.plot(dz_fine, empirical_force_N(dz_fine, 0.0), "--", color="C3",
             label="gym-pybullet-drones fit, Δxy = 0")
    ax0.axhline(thrust_N, color="k", lw=1, ls=":", label=f"upper drone's thrust {thrust_N:.3f} N")
    ax0.axvspan(0.3, 0.6, color="0.9", zorder=0, label="0.3–0.6 m (comparison range)")
    ax0.set_yscale("log")
    ax0.set_ylim(0.01, 3.0)
    ax0.set_xlabel("vertical distance Δz (m)")
    ax0.set_ylabel("downward force on the drone below (N)")
    ax0.set_title("directly below")
    ax0.legend(fontsize=8)
    ax0.grid(True, which="both", alpha=0.3)
    for k, dz in enumerate(DZ_M):
        if dz not in (0.3, 0.5, 0.8, 1.0, 1.5, 2.0):
            continue
        color = f"C{k % 10}"
        ax1.plot(DXY_M, force[k], "o-", color=color, label=f"ours Δz = {dz} m")
        emp = empirical_force_N(dz, np.linspace(0, 0.3, 61))
        if dz > 0.6875:
            ax1.plot(np.linspace(0, 0.3, 61), emp, "--", color=color, lw=1,
                     label=f"fit Δz = {dz} m")
    ax1.set_xlabel("horizontal offset Δxy (m)")
    ax1.set_ylabel("downward force (N)")
    ax1.set_title("lateral profile (fit drawn only where β > 0, Δz > 0.69 m)")
    ax1.set_ylim(0.0, 0.2)
    ax1.legend(fontsize=7, ncol=2)
    ax1.grid(True, alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sim-s", type=float, default=3.0)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "downwash_profile.png")
    args = parser.parse_args()
    extras.require_or_exit("plots", "bench/downwash_profile.py (its figure)")
    pairs = [(dz, dxy) for dz in DZ_M for dxy in DXY_M]
    force_flat, thrust = measure(pairs, args.sim_s)
    force = force_flat.reshape(len(DZ_M), len(DXY_M))
    thrust_N = float(np.mean(thrust))
    print(f"upper drone's thrust (momentum-flux bound): {thrust_N:.4f} N\n")
    print("| Δz (m) | " + " | ".join(f"Δxy {d:.2f}" for d in DXY_M)
          + " | fit Δxy 0 | ours / fit (Δxy 0) | ours / thrust (Δxy 0) |")
    print("|---:|" + "---:|" * len(DXY_M) + "---:|---:|---:|")
    for k, dz in enumerate(DZ_M):
        emp = float(empirical_force_N(dz, 0.0))
        cells = " | ".join(f"{f + 0.0:.4f}" for f in np.maximum(force[k], 0.0))
        print(f"| {dz:.2f} | {cells} | {emp:.4f} | {force[k, 0] / emp:.2f} "
              f"| {force[k, 0] / thrust_N:.2f} |")
    print("\nfit off-axis where β > 0 (Δz > 0.69 m):")
    print("| Δz (m) | " + " | ".join(f"Δxy {d:.2f}" for d in DXY_M) + " |")
    print("|---:|" + "---:|" * len(DXY_M))
    for dz in DZ_M:
        if dz > 0.6875:
            cells = " | ".join(f"{float(empirical_force_N(dz, d)):.4f}" for d in DXY_M)
            print(f"| {dz:.2f} | {cells} |")
    plot(force, thrust_N, args.out)
    print(f"\nplot: {args.out}")


if __name__ == "__main__":
    main()
