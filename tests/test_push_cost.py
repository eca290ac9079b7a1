"""The push's cost (bullet_swarm/sim/metrics.py ``push_altitude_loss``) on flown runs: a
constant downward push planted on one drone of downwash_pair, flown by the integrating loop
without particles, registers against the same run without the push; the same run unpushed
books nothing, where the curve-relative episode figure books the drone's side step."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

import bullet_swarm as bs
from bullet_swarm import registry
from bullet_swarm.config import Section, option
from bullet_swarm.models.base import ForceKind
from bullet_swarm.sim import metrics

PUSH_FROM_S, PUSH_TO_S = 6.0, 10.0  # drone 0 steps aside (2D ORCA), 1.9 cm lower on its branch


@dataclass(frozen=True)
class PushConfig(Section):
    """``[push]``: a constant downward force on drone 0 from PUSH_FROM_S to PUSH_TO_S."""

    force_N: float = option(0.0, "the push, N", lo=0.0, hi=1.0)


class Push:
    moves_bodies = False

    def __init__(self, n: int, force_N: float, physics_dt_s: float) -> None:
        self.force = np.zeros((n, 3))
        self.force[0, 2] = -force_N
        self.dt = physics_dt_s

    def wrench(self, fleet, step_index, state):
        on = PUSH_FROM_S <= step_index * self.dt < PUSH_TO_S
        return (self.force if on else np.zeros_like(self.force)), np.zeros_like(self.force)

    def log_fields(self):
        return {}

    def log_row(self):
        return {}


class PushKind(ForceKind):
    section = "push"
    config = PushConfig

    def make(self, world, fleet, scenario):
        f = scenario.section("push").force_N
        return Push(fleet.n, f, 1.0 / scenario.physics_hz) if f > 0 else None

    def summary(self, source):
        return {}

    def profile(self, source):
        return {}


@pytest.fixture
def push():
    bs.register_force("push", PushKind)
    yield
    registry.FORCES.unregister("push")


def fly(force_N: float):
    sc = bs.load("downwash_pair").with_overrides({
        "duration_s": 12.0, "downwash.enabled": False, "quadrotor.controller": "mellinger",
        "video.enabled": False, "push.force_N": force_N})
    return bs.simulate(sc, progress=False).log


@pytest.mark.slow
def test_a_planted_push_registers_and_the_side_step_does_not(push):
    plain, pushed = fly(0.0), fly(0.1 * 0.027 * 9.81)       # 10 % of a Crazyflie's weight
    t = plain["t_s"]
    hits = np.zeros(plain["positions_m"].shape[:2], int)
    hits[(t >= PUSH_FROM_S) & (t < PUSH_TO_S), 0] = 1
    # the baseline that must fail: against the curve, the unpushed side step is booked
    ref = metrics.reference_height_m(t, plain["positions_m"], plain["curve_point_m"])
    curve_booked = metrics.episode_drops(plain["positions_m"][..., 2] - ref, hits > 0, 0.05)[0]
    assert curve_booked > 0.01
    none = metrics.push_altitude_loss(t, plain["positions_m"], plain["curve_point_m"], hits,
                                      plain["positions_m"], plain["curve_point_m"], 0.05)
    assert none["push_altitude_loss_max_m"] == 0.0
    got = metrics.push_altitude_loss(t, pushed["positions_m"], pushed["curve_point_m"], hits,
                                     plain["positions_m"], plain["curve_point_m"], 0.05)
    # 106 mN·s on 27 g: it sinks (a metric that explained the push away gives 0), and by less
    # than with no loop at all (half of 0.98 m/s² times the 4 s squared)
    assert 0.002 < got["push_altitude_loss_max_m"] < 0.5 * 0.981 * 4.0 ** 2
    assert got["push_altitude_loss_per_drone_m"][1] < 0.25 * got["push_altitude_loss_max_m"]


@pytest.mark.slow
def test_a_saved_runs_twin_flies_without_particles_and_books_a_planted_drop(tmp_path):
    """bullet_swarm.sim.twin on a saved run folder: the twin is the run's scenario without
    particles and without the feed-forward; a run whose saved heights are its twin's own
    costs nothing (the baseline), and the same heights lowered by 2 cm through one planted
    hit episode cost 2 cm."""
    from bullet_swarm.sim import twin

    sc = bs.load("downwash_pair").with_overrides({
        "duration_s": 3.0, "quadrotor.controller": "mellinger", "mpc.wake_feedforward": True,
        "video.enabled": False})
    run = bs.simulate(sc, out=tmp_path / "run", video=False, plots=False).out_dir
    flown = twin.twin_scenario(run)
    assert flown.downwash.enabled is False and flown.mpc.wake_feedforward is False
    assert flown.seed == sc.seed and flown.agents == sc.agents and flown.duration_s == 3.0
    ghost = bs.simulate(flown, progress=False, threads=1).log   # the twin, flown here too,
    # single-threaded as push_cost flies it
    with np.load(run / "trajectory.npz") as npz:
        saved = {k: npz[k] for k in npz.files}
    t = saved["t_s"]
    hits = np.zeros_like(saved["downwash_hits"])
    episode = (t >= 1.0) & (t < 1.5)
    hits[episode, 1] = 1
    drop = np.where((t >= 1.2) & (t < 2.0), 0.02, 0.0)   # 2 cm lower from 1.2 s to 2 s
    for label, lowered in (("its twin's own heights", 0.0), ("2 cm lower", 1.0)):
        pos = ghost["positions_m"].copy()
        pos[:, 1, 2] -= lowered * drop
        np.savez(run / "trajectory.npz", **(saved | {"positions_m": pos,
                                                     "curve_point_m": ghost["curve_point_m"],
                                                     "downwash_hits": hits}))
        cost = twin.push_cost(run)
        assert cost["push_altitude_loss_per_drone_m"][0] == 0.0, label
        assert cost["push_altitude_loss_max_m"] == pytest.approx(0.02 * lowered, abs=1e-9), label
