"""physics/bodies.py: many bodies' states read and wrenches applied through PyBullet's C API.

The C path makes the requests PyBullet's own per-body calls make, so the checks are exact: the
same numbers read, the same flight flown, bit for bit (the same arithmetic on the same
machine: copies of doubles, no maths of ours). The check that guards a wrong handle is shown
to catch one, and the ELF reader is checked on a library built here.
"""

from __future__ import annotations

import ctypes
import subprocess
import sys
import warnings

import numpy as np
import pytest

from bullet_swarm.compiled import compiler_available
from bullet_swarm.models.quadrotor import QuadrotorFleet
from bullet_swarm.physics import bodies
from bullet_swarm.physics.bodies import Bodies, elf_symbols, locate
from bullet_swarm.physics.bullet import pybullet as p
from bullet_swarm.physics.downwash import DownwashParams
from bullet_swarm.physics.downwash.system import ParticleSystem
from bullet_swarm.physics.world import World, agent_colors
from pinning import Pin

#: Where the C API must be reached: the Linux wheels of pybullet ship their symbol table.
REACHABLE = sys.platform.startswith("linux") and compiler_available()


def _tumbling(world: World, n: int, seed: int) -> list[int]:
    """n free Crazyflie bodies in ``world``, spread out, moving and spinning at random."""
    from bullet_swarm.airframes import Airframe
    rng = np.random.default_rng(seed)
    ids = []
    for k in range(n):
        bid = p.loadURDF(str(Airframe().urdf_path), [k * 0.5, 0.0, 2.0], [0, 0, 0, 1],
                         useMaximalCoordinates=True, physicsClientId=world.client)
        p.resetBaseVelocity(bid, rng.normal(size=3).tolist(), rng.normal(size=3).tolist(),
                            physicsClientId=world.client)
        ids.append(bid)
    p.stepSimulation(world.client)
    return ids


@pytest.mark.skipif(not REACHABLE, reason="the C API is reached on Linux with a C compiler")
def test_the_c_api_is_reached_and_reads_what_pybullet_reads():
    with World(physics_hz=240.0) as world:
        ids = _tumbling(world, 7, seed=1)
        fast, slow = Bodies(world.client, ids), Bodies(world.client, ids, compiled=False)
        assert fast.compiled and not slow.compiled
        state = fast.read()
        np.testing.assert_array_equal(state, slow.read())
        # and what the per-body calls give, one by one (the columns' layout)
        for row, bid in zip(state, ids):
            pos, quat = p.getBasePositionAndOrientation(bid, physicsClientId=world.client)
            lin, ang = p.getBaseVelocity(bid, physicsClientId=world.client)
            assert tuple(row) == (*pos, *quat, *lin, *ang)
        assert not np.all(state[:, 7:] == 0.0)      # (the bodies do move)


@pytest.mark.skipif(not REACHABLE, reason="the C API is reached on Linux with a C compiler")
def test_a_removed_body_is_an_error_not_a_stale_row():
    with World(physics_hz=240.0) as world:
        ids = _tumbling(world, 3, seed=2)
        reader = Bodies(world.client, ids)
        p.removeBody(ids[1], physicsClientId=world.client)
        with pytest.raises(RuntimeError, match=f"could not read body {ids[1]}"):
            reader.read()


@pytest.mark.skipif(not REACHABLE, reason="the C API is reached on Linux with a C compiler")
def test_a_handle_that_reads_other_bodies_is_refused(monkeypatch):
    """The check on a new client's handle works: given the handle of another client (whose
    bodies have the same ids but other states), Bodies warns and falls back to the Python
    calls, and reads the right bodies."""
    with World(physics_hz=240.0) as mine, World(physics_hz=240.0) as other:
        ids = _tumbling(mine, 4, seed=3)
        _tumbling(other, 4, seed=4)
        api = locate()
        assert api is not None
        wrong, wrong_slot = api.handle(other.client), api.slot(other.client)
        monkeypatch.setattr(bodies.CApi, "handle", lambda self, client: wrong)
        monkeypatch.setattr(bodies.CApi, "slot", lambda self, client: wrong_slot)
        with pytest.warns(RuntimeWarning, match="differs from PyBullet's"):
            reader = Bodies(mine.client, ids)
        assert not reader.compiled
        np.testing.assert_array_equal(reader.read(), Bodies(mine.client, ids,
                                                            compiled=False).read())


def _flight(compiled_io: bool):
    """Six drones flown 0.5 s with particles: two stacked 0.3 m apart (the wake hits), a
    pinned sensor below a third (a source that moves bodies: the state read again), two
    touching each other (contacts), one near the ground (its collision pairs on). Returns the
    states after every control period, the particle totals and whether the C path ran."""
    start = np.array([[0.0, 0.0, 1.0], [0.02, 0.0, 1.3], [1.5, 0.0, 1.4], [1.5, 0.0, 1.0],
                      [3.0, 0.0, 1.0], [3.09, 0.0, 1.0]])
    start = np.vstack([start, [[5.0, 0.0, 0.3]]])
    with World(physics_hz=240.0) as world:
        fleet = QuadrotorFleet(world, start, agent_colors(len(start)), compiled_io=compiled_io)
        fleet.add_force_source(Pin(world.client, start, (3,)))
        system = ParticleSystem(world, fleet, DownwashParams(lifetime_s=0.4), seed=0)
        fleet.add_force_source(system)
        states = []
        for _ in range(10):
            pos, vel = fleet.state()
            fleet.step(6.0 * (start - pos) - 4.0 * vel, 0.05)
            states.append(np.hstack([*fleet.state(), fleet.attitude_xyzw()]))
        return np.array(states), system.totals(), fleet.contacts()


@pytest.mark.skipif(not REACHABLE, reason="the C API is reached on Linux with a C compiler")
def test_the_fleet_flies_the_same_through_either_path():
    fast, slow = _flight(True), _flight(False)
    np.testing.assert_array_equal(fast[0], slow[0])
    for key in ("impulse_Ns", "hits"):
        np.testing.assert_array_equal(fast[1][key], slow[1][key])
    assert fast[2] == slow[2]
    assert fast[1]["hits"][0] > 0 and fast[1]["hits"][3] > 0     # the wakes did hit


def test_the_elf_reader_finds_static_symbols(tmp_path):
    """On a library built here: the static table's size, and an exported function's place
    (its value plus the load base) where the dynamic loader put it."""
    if not compiler_available():
        pytest.skip("needs a C compiler")
    source = tmp_path / "probe.c"
    source.write_text("static long hidden_table[9] = {1, 2, 3};\n"
                      "long exported_read(int k) { return hidden_table[k]; }\n"
                      "long exported_other(void) { return hidden_table[2] + 1; }\n")
    built = tmp_path / "probe.so"
    subprocess.run(["cc", "-O0", "-shared", "-fPIC", str(source), "-o", str(built)], check=True)
    found = elf_symbols(built, ("hidden_table", "exported_read", "exported_other"))
    assert found["hidden_table"][1] == 9 * 8
    lib = ctypes.CDLL(str(built))
    lib.exported_read.restype = ctypes.c_long
    placed = ctypes.cast(lib.exported_read, ctypes.c_void_p).value
    base = placed - found["exported_read"][0]
    other = ctypes.cast(lib.exported_other, ctypes.c_void_p).value
    assert other == base + found["exported_other"][0]
    table = (ctypes.c_long * 9).from_address(base + found["hidden_table"][0])
    assert list(table)[:4] == [1, 2, 3, 0] and lib.exported_read(1) == 2
    with pytest.raises(RuntimeError, match="defined 0 times"):
        elf_symbols(built, ("no_such_symbol",))
    with pytest.raises(RuntimeError, match="not a 64-bit little-endian ELF"):
        elf_symbols(source, ("hidden_table",))


def test_without_the_c_api_the_python_calls_run(monkeypatch):
    """Where the API cannot be reached (locate gives None: macOS, Windows, no compiler), the
    per-body calls read the same states, and no warning is given by Bodies itself."""
    monkeypatch.setattr(bodies, "locate", lambda: None)
    with World(physics_hz=240.0) as world:
        ids = _tumbling(world, 3, seed=5)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            reader = Bodies(world.client, ids)
        assert not reader.compiled
        for row, bid in zip(reader.read(), ids):
            pos, quat = p.getBasePositionAndOrientation(bid, physicsClientId=world.client)
            assert tuple(row[:7]) == (*pos, *quat)


@pytest.mark.skipif(not REACHABLE, reason="the C API is reached on Linux with a C compiler")
def test_a_closed_client_is_refused_as_pybullet_refuses_it():
    """After the world is closed the handle is freed: neither a read nor an apply reaches
    it (PyBullet's own calls raise too)."""
    world = World(physics_hz=240.0)
    ids = _tumbling(world, 2, seed=6)
    reader = Bodies(world.client, ids)
    assert reader.compiled
    world.close()
    with pytest.raises(p.error):
        p.getBasePositionAndOrientation(ids[0], physicsClientId=world.client)
    with pytest.raises(RuntimeError, match="is not connected"):
        reader.read()
    with pytest.raises(RuntimeError, match="is not connected"):
        reader.apply(np.zeros((2, 3)), np.zeros((2, 3)))
