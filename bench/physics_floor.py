"""Benchmark: the quadrotor fleet's physics against the PyBullet calls it cannot avoid.

    python bench/physics_floor.py [--sizes 8 64 256 1024] [--ticks 10] [--multibody]

For n Crazyflies in a grid 0.5 m apart at 1 m (no force source, no contact), per control tick
(50 ms, 12 physics steps at 240 Hz): the fleet's whole step (``QuadrotorFleet.step``: the held
command's set-point, then at every physics step the state read, the compiled inner loop, the
ground gate, the wrench applied and ``stepSimulation``) and, in the same world, the PyBullet
work alone that those steps need, two ways: PyBullet's per-body Python calls (its Python API
has no batched state read or force apply: one pose and one velocity read and one force and
one torque apply per body, then one ``stepSimulation``, at every step) and the fleet's own
way, all bodies read in one call and their wrenches applied in another through Bullet's C API
(physics/bodies.py); each timed in CPU ms (this process; medians of 5 interleaved timings),
with what the fleet step spends beyond the C API's calls. A second fleet in a world of its
own, flown with the per-body calls (``compiled_io=False``), is timed in the same rounds: the
fleet's speed-up from the C API. ``--multibody`` adds, in a
second world timed in the same rounds, the fleet of one-link btMultiBody drones
(``rigid_bodies=False``) beside the default btRigidBody ones, and the ratio of the two fleet
steps. The header gives the load average: on a shared machine, read the ratios, not the
absolute figures.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from itertools import repeat
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from clocks import header, load_average

PHYSICS_HZ, TICK_S = 240.0, 0.05
STEPS_PER_TICK = round(PHYSICS_HZ * TICK_S)


def cpu_ms(fn: Callable[[], object], calls: int) -> float:
    """CPU ms per call of ``fn`` over ``calls`` calls (after one not timed)."""
    fn()
    c0 = time.process_time()
    for _ in range(calls):
        fn()
    return 1e3 * (time.process_time() - c0) / calls


def measure(n: int, ticks: int, multibody: bool) -> dict:
    from bullet_swarm.colors import agent_colors
    from bullet_swarm.models.quadrotor.fleet import QuadrotorFleet
    from bullet_swarm.physics.bodies import Bodies
    from bullet_swarm.physics.bullet import pybullet as p
    from bullet_swarm.physics.world import World

    side = int(np.ceil(np.sqrt(n)))
    start = np.array([[0.5 * (i % side), 0.5 * (i // side), 1.0] for i in range(n)])
    # (rigid bodies, the C API): the fleet, the same with the per-body calls, the multibody
    kinds = ((True, True), (True, False), (False, True))[:3 if multibody else 2]
    worlds = [World(physics_hz=PHYSICS_HZ) for _ in kinds]
    try:
        fleets = [QuadrotorFleet(w, start, agent_colors(n), rigid_bodies=rigid,
                                 compiled_io=io) for w, (rigid, io) in zip(worlds, kinds)]
        hold = np.zeros((n, 3))
        cid, ids = worlds[0].client, fleets[0].body_ids
        pose, velocity = p.getBasePositionAndOrientation, p.getBaseVelocity
        force, torque, frame = p.applyExternalForce, p.applyExternalTorque, p.LINK_FRAME
        # (the weight held up along body z, no torque: the drones hover, as the fleet's do)
        lift = [(0.0, 0.0, fleets[0].airframe.weight_N)] * n
        still = [(0.0, 0.0, 0.0)] * n
        origin = (0.0, 0.0, 0.0)
        batch = Bodies(cid, ids)
        lift_array, still_array = np.array(lift), np.array(still)

        def batched() -> None:
            for _ in range(STEPS_PER_TICK):
                batch.read()
                batch.apply(lift_array, still_array)
                p.stepSimulation(cid)

        def calls() -> None:
            for _ in range(STEPS_PER_TICK):
                list(map(pose, ids, repeat(cid)))
                list(map(velocity, ids, repeat(cid)))
                for bid, f_i, tau_i in zip(ids, lift, still):
                    force(bid, -1, f_i, origin, frame, cid)
                    torque(bid, -1, tau_i, frame, cid)
                p.stepSimulation(cid)

        timed: dict[str, Callable[[], object]] = {
            "fleet": lambda: fleets[0].step(hold, TICK_S), "calls": calls, "batched": batched,
            "python": lambda: fleets[1].step(hold, TICK_S)}
        if multibody:
            timed["multibody"] = lambda: fleets[2].step(hold, TICK_S)
        rounds: dict[str, list[float]] = {k: [] for k in timed}
        for _ in range(5):           # interleaved: fleet, calls, (multibody,) fleet, ...
            for key, fn in timed.items():
                rounds[key].append(cpu_ms(fn, ticks))
    finally:
        for w in worlds:
            w.close()
    return {k: float(np.median(v)) for k, v in rounds.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[8, 64, 256, 1024])
    ap.add_argument("--ticks", type=int, default=10, help="control ticks per timing (at 64 "
                    "drones; fewer for more, at least 2)")
    ap.add_argument("--multibody", action="store_true", help="also time the fleet of "
                    "one-link btMultiBody drones (rigid_bodies=False), interleaved")
    args = ap.parse_args()
    print(header() + f"; CPU ms per control tick ({STEPS_PER_TICK} physics steps), medians "
          "of 5 interleaved timings; the fleet's drones are btRigidBody")
    extra = " multibody fleet ms | multibody / rigid |" if args.multibody else ""
    print("| drones | fleet step ms | fleet, per-body calls ms | per-body / fleet | PyBullet "
          "per-body calls alone ms | C API calls alone ms | rest of the fleet step ms |"
          + extra + " load |")
    print("|---:|---:|---:|---:|---:|---:|---:|" + "---:|" * (2 if args.multibody else 0)
          + "---:|")
    for n in args.sizes:
        row = measure(n, max(2, args.ticks * 64 // max(n, 64)), args.multibody)
        fleet, calls, batched = row["fleet"], row["calls"], row["batched"]
        cells = (f" {row['multibody']:.3f} | {row['multibody'] / fleet:.2f} |"
                 if args.multibody else "")
        print(f"| {n} | {fleet:.3f} | {row['python']:.3f} | {row['python'] / fleet:.2f} | "
              f"{calls:.3f} | {batched:.3f} | {fleet - batched:.3f} |"
              + cells + f" {load_average():.1f} |", flush=True)


if __name__ == "__main__":
    main()
