"""The compiled particle kernels on several threads (native.py, kernels.c's team_run): the
same rays, wake-up times, emitted particles and forces as on one, whatever the threads and
however the work is cut; and the free-core measure that picks the threads (machine.py)."""

from __future__ import annotations

import numpy as np
import pytest

from bullet_swarm import machine
from bullet_swarm.airframes import Airframe
from bullet_swarm.physics.downwash import DownwashParams, native
from bullet_swarm.physics.downwash import particles as pt
from bullet_swarm.physics.downwash.particles import CHECK_T, Particles
from bullet_swarm.physics.world import World
from test_downwash import DT_S, WINDOW_S, fly_swarm


@pytest.fixture(autouse=True)
def _compiled():
    if native.compiled_kernels(Particles(1)) is None:
        pytest.skip("no C compiler")


def _small_chunks(monkeypatch, stored: int = 64, emitted: int = 64) -> None:
    """Chunks of a few particles, so the test swarms' work is cut into MAX_CHUNKS."""
    monkeypatch.setattr(native, "PER_CHUNK_STORED", stored)
    monkeypatch.setattr(native, "PER_CHUNK_EMITTED", emitted)


def _window_case():
    """The 64-drone swarm mid-flight, every particle due (a speed bound that wakes them all):
    (world, particles, the window's arguments, the particle state before it)."""
    world = World(physics_hz=240.0)
    fleet, system = fly_swarm(world)
    parts = system.particles
    t0 = fleet.step_index * DT_S
    before = parts.data.copy()
    before[CHECK_T, : parts.n] = t0
    return world, parts, (fleet.state()[0], t0, t0 + WINDOW_S, 40.0, 0.075), before


def test_the_cull_gives_the_same_rays_and_wake_ups_on_any_threads_and_chunks(monkeypatch):
    """One window of the 64-drone swarm: the cull in one chunk on one thread (the single pass
    in storage order), and cut into 8 chunks on 1, 2 and 3 threads: the same rays (rows,
    emitters, distances, end points) in the same order and the same wake-up times, bit for
    bit. The rays come from most chunks (the chunks' outputs are put together, not just the
    first's)."""
    world, parts, args, before = _window_case()
    try:
        results = {}
        for label, stored, threads in (("whole", 10**9, 1), ("8 on 1", 1, 1),
                                       ("8 on 2", 1, 2), ("8 on 3", 1, 3)):
            monkeypatch.setattr(native, "PER_CHUNK_STORED", stored)
            kernels = native.compiled_kernels(parts, threads)
            parts.data[:] = before
            rays = kernels.window(*args)
            assert set(kernels.threads_used) == {1 if stored > 1 else min(threads, 8)}
            results[label] = (rays, parts.field(CHECK_T).copy())
    finally:
        world.close()
    rays, wake = results["whole"]
    assert rays is not None and len(rays.rows) > 200
    chunk_of = rays.rows * native.MAX_CHUNKS // parts.n
    assert len(np.unique(chunk_of)) >= native.MAX_CHUNKS // 2
    assert np.count_nonzero(wake != before[CHECK_T, : parts.n]) > 0.5 * parts.n
    for label, (other, other_wake) in results.items():
        for field, a, b in zip(rays._fields, rays, other):
            np.testing.assert_array_equal(a, b, err_msg=f"{label}: {field}")
        np.testing.assert_array_equal(wake, other_wake, err_msg=label)


def _emission_args(rng):
    """Kernels.emit's arguments after the first column, before the generator: 12 drones'
    48 rotors, 40 particles each (1920: 8 chunks of 64 or more)."""
    n, per = 12, 40
    quats = rng.normal(size=(n, 4))
    state = np.zeros((n, 13))
    state[:, 0:3] = rng.random((n, 3)) + np.array([0.0, 0.0, 0.5])
    state[:, 3:7] = quats / np.linalg.norm(quats, axis=1, keepdims=True)
    thrust = 0.07 * (1.0 + 0.1 * rng.random((n, 4)))
    drone, rotor = np.repeat(np.arange(n), 4), np.tile(np.arange(4), n)
    body = np.stack([Airframe().rotor_positions_m] * n)
    constants = pt.emission_constants(DownwashParams(speed_profile=True),
                                      Airframe().prop_radius_m)
    return (drone, rotor, state, body, thrust, per, 0.25, 8 / 240.0, 3, constants)


def test_the_emission_is_the_same_on_any_threads_and_chunks(monkeypatch):
    """Kernels.emit of 48 rotors in one chunk, and in 8 chunks on 1 and 2 threads: the same
    particle state bit for bit (each particle is computed alone)."""
    args = _emission_args(np.random.default_rng(3))
    states = {}
    for label, emitted, threads in (("whole", 10**9, 1), ("8 on 1", 1, 1), ("8 on 2", 1, 2)):
        monkeypatch.setattr(native, "PER_CHUNK_EMITTED", emitted)
        parts = Particles(4000)
        kernels = native.compiled_kernels(parts, threads)
        first, _ = parts.reserve(48 * 40)
        kernels.emit(first, *args, np.random.default_rng(9))
        states[label] = parts.data[:, : parts.n].copy()
    assert np.all(states["whole"][pt.MOMENTUM] > 0.0)
    for label, state in states.items():
        np.testing.assert_array_equal(state, states["whole"], err_msg=label)


def _threaded_flight(threads: int):
    """The 64-drone swarm for 0.4 s with the kernels on ``threads``: its totals and the drones'
    state at the end."""
    with World(physics_hz=240.0) as world:
        fleet, system = fly_swarm(world, kernel_threads=threads)
        assert system.kernels is not None and system.kernels.threads == threads
        return system.totals(), fleet.state(), system.kernels.threads_used


def test_one_and_two_threads_fly_the_same_forces(monkeypatch):
    """The 64-drone swarm, its kernels' work cut into 8 chunks: on one thread and on two,
    the same hits and impulses per drone and the same drone positions and velocities after
    0.4 s, bit for bit; and the two-thread flight did run its cull and emission on two."""
    _small_chunks(monkeypatch)
    (one, state_one, used_one), (two, state_two, used_two) = (_threaded_flight(1),
                                                              _threaded_flight(2))
    assert np.count_nonzero(one["hits"]) >= 10
    assert set(used_one) == {1} and used_two.get(2, 0) > 0.9 * sum(used_two.values())
    for key in one:
        np.testing.assert_array_equal(one[key], two[key], err_msg=key)
    for a, b in zip(state_one, state_two):
        np.testing.assert_array_equal(a, b)


def test_a_negative_thread_count_is_refused():
    with pytest.raises(ValueError, match="threads"):
        native.compiled_kernels(Particles(10), -1)
    with pytest.raises(Exception, match="kernel_threads"):
        DownwashParams(kernel_threads=-1)


class _Clocks:
    """Synthetic samples for machine.FreeCores: wall and CPU seconds and /proc/stat's busy
    and total ticks of this process's CPUs, advanced by :meth:`advance`."""

    def __init__(self):
        self.wall, self.cpu, self.busy, self.total = 100.0, 5.0, 1000, 4000

    def advance(self, wall_s: float, own_cores: float, busy_cores: float, cpus: int) -> None:
        ticks = 100 * wall_s                       # (USER_HZ ticks per second and CPU)
        self.wall += wall_s
        self.cpu += own_cores * wall_s
        self.busy += round(busy_cores * ticks)
        self.total += round(cpus * ticks)


@pytest.mark.parametrize("own_cores, others_cores, free, helpers", [
    (1.0, 0.0, 1.0, 1),          # quiet: this process on one core, the other idle
    (2.0, 0.0, 1.0, 1),          # this process on both (its helper): still nobody else
    (1.0, 1.0, 0.0, 0),          # another CPU-bound process holds the other core
    (1.4, 0.6, 0.4, 0),          # most of it
    (1.0, 0.3, 0.7, 1),          # a little of it
])
def test_free_cores_are_the_cpus_less_the_others_busy_time(monkeypatch, own_cores,
                                                           others_cores, free, helpers):
    """FreeCores on 2 CPUs from synthetic samples: the free cores are 2 less this process's
    main thread less the busy time that is not this process's (its own helpers' time is
    not taken for another process's); the helpers are the free cores rounded."""
    clocks = _Clocks()
    monkeypatch.setattr(machine, "usable_cpus", lambda: 2)
    monkeypatch.setattr(machine.os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    monkeypatch.setattr(machine, "_busy_and_total_ticks", lambda cpus: (clocks.busy,
                                                                        clocks.total))
    monkeypatch.setattr(machine.time, "monotonic", lambda: clocks.wall)
    monkeypatch.setattr(machine.time, "process_time", lambda: clocks.cpu)
    meter = machine.FreeCores(interval_s=0.5)
    clocks.advance(1.0, own_cores, own_cores + others_cores, 2)
    assert meter.update() == pytest.approx(free, abs=0.02)
    assert meter.helpers(1) == helpers
    assert meter.helpers(0) == 0
    clocks.advance(0.1, 1.0, 2.0, 2)                 # too soon: the last figure stands
    assert meter.update() == pytest.approx(free, abs=0.02)


def test_free_cores_without_proc_stat_follow_the_load_average(monkeypatch):
    """Where /proc/stat cannot be read, the 1-minute load average less this process stands
    for the others: 1.2 on 2 CPUs leaves 0.8 free (one helper), 2.5 none."""
    monkeypatch.setattr(machine, "usable_cpus", lambda: 2)
    monkeypatch.setattr(machine, "_busy_and_total_ticks", lambda cpus: None)
    for load, helpers in ((1.2, 1), (2.5, 0)):
        monkeypatch.setattr(machine.os, "getloadavg", lambda load=load: (load, load, load))
        meter = machine.FreeCores()
        assert meter.helpers(1) == helpers
