"""Benchmark: where one control tick's CPU time goes, part by part.

    python bench/tick_parts.py [--scenario paper_motion_8] [--seconds 20]
                               [--set model=quadrotor downwash.enabled=true ...]

The scenario is built (bullet_swarm.sim.build) and stepped (bullet_swarm.sim.stepper) as a
run steps it, its first tick left out as setup, three times in one process: untimed (the
reference, CPU ms per tick), with the tick's stages timed (the controllers' step, the
fleet's step, the state and log reads and the contacts after it, the log's record), and
with the parts inside them timed (in the controllers' step the field's horizon, the
right-hand rule, the avoidance rows and the MPC; in the others every PyBullet call: physics
steps, state reads, wrench applies, ray batches, closest points, and the fleet's reads and
applies of all its bodies at once (physics/bodies.py); the particle system's
compiled kernels and ray casts), each PyBullet call booked to the stage it is made in. The
same scenario and seed fly the same trajectory each time, so the three count the same calls.

Each timed call adds its wrapper and two reads of the CPU clock (a system call, ~1-3 µs on
this machine kind), measured on a wrapped no-op and taken off: from a stage, what its timer
holds of its own clock reads; from a part, the same. Per part: CPU ms per tick, calls per
tick, µs per call; per stage, the rest (its time less its timed parts: numpy and Python
glue); last, what the untimed loop spends outside the stages (the stepper's own work).
Parts of many small calls (the PyBullet reads and applies) carry the larger error. The header
gives the load average: on a shared machine, read the shares, not the absolute figures.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ab_speed import set_pair
from clocks import header, load_average

import bullet_swarm as bs
from bullet_swarm.physics.bodies import Bodies
from bullet_swarm.physics.bullet import pybullet
from bullet_swarm.physics.downwash import hits as hits_module
from bullet_swarm.physics.downwash.native import Kernels
from bullet_swarm.physics.downwash.system import ParticleSystem
from bullet_swarm.sim import controller as controller_module
from bullet_swarm.sim.build import build
from bullet_swarm.sim.stepper import Simulation

#: The PyBullet calls timed (module functions: the fleet and the particles call them by name).
PYBULLET_CALLS = ("stepSimulation", "getBasePositionAndOrientation", "getBaseVelocity",
                  "applyExternalForce", "applyExternalTorque", "rayTestBatch",
                  "getClosestPoints")
#: The parts timed inside another part (booked in both: shown under it).
INSIDE = {"particles.wrench": ("kernels.window", "kernels.emit", "kernels.compact",
                               "kernels.absorb", "hits.cast"),
          "hits.cast": ("rayTestBatch",),
          "bodies.read": ("getBasePositionAndOrientation", "getBaseVelocity"),
          "bodies.apply": ("applyExternalForce", "applyExternalTorque")}
#: The stages of a tick, in the order a tick runs them.
STAGES = ("controller.step", "fleet.step", "fleet.state", "fleet.contacts", "fleet.log_row",
          "log.record")


class Timers:
    """CPU seconds and calls per part, filled by the wrappers :meth:`wrap` installs; a part
    is booked under the stage running when it is called (``stage``, set by :meth:`enter`)."""

    def __init__(self) -> None:
        self.seconds: Counter[tuple[str, str]] = Counter()
        self.calls: Counter[tuple[str, str]] = Counter()
        self.stage = ""
        self.on = False

    def wrap(self, owner, attribute: str, part: str) -> None:
        """Time ``owner.attribute`` as ``part`` (inside the current stage)."""
        function = getattr(owner, attribute)
        clock, seconds, calls = time.process_time, self.seconds, self.calls

        def timed(*args, **kwargs):
            if not self.on:
                return function(*args, **kwargs)
            key = (self.stage, part)
            t0 = clock()
            try:
                return function(*args, **kwargs)
            finally:
                seconds[key] += clock() - t0
                calls[key] += 1

        setattr(owner, attribute, timed)

    def enter(self, owner, attribute: str, stage: str) -> None:
        """Book the parts called inside ``owner.attribute`` under ``stage`` (not timed)."""
        function = getattr(owner, attribute)

        def staged(*args, **kwargs):
            outer, self.stage = self.stage, stage
            try:
                return function(*args, **kwargs)
            finally:
                self.stage = outer

        setattr(owner, attribute, staged)


def _stage_methods(parts, run) -> list[tuple[object, str, str]]:
    """(owner, attribute, stage) of the tick's stages in this run."""
    fleet = parts.fleet
    return [(parts.controller, "step", "controller.step"), (fleet, "step", "fleet.step"),
            (fleet, "state", "fleet.state"), (fleet, "contacts", "fleet.contacts"),
            (fleet, "log_row", "fleet.log_row"), (run.log, "record", "log.record")]


def loop(sc, timers: Timers | None = None, inside: bool = False) -> tuple[float, int]:
    """Step the run (the first tick untimed): (CPU ms per tick, ticks timed). With
    ``timers``: the stages timed, or (``inside``) the parts inside them."""
    if timers is not None and inside:
        for name in PYBULLET_CALLS:
            timers.wrap(pybullet, name, name)
        timers.wrap(hits_module, "cast", "hits.cast")
        # the fleet's reads and applies of all drones at once (their per-body PyBullet calls
        # are booked inside them where the C API is not reached)
        timers.wrap(Bodies, "read", "bodies.read")
        timers.wrap(Bodies, "apply", "bodies.apply")
        # the particles' compiled kernels: methods of their class, wrapped before the run's
        # objects exist (the particle system keeps bound methods)
        for name in ("window", "emit", "compact", "absorb"):
            timers.wrap(Kernels, name, f"kernels.{name}")
        timers.wrap(ParticleSystem, "wrench", "particles.wrench")
        timers.wrap(controller_module, "horizon_reference", "horizon_reference")
        timers.wrap(controller_module, "right_hand_bias", "right_hand_bias")
    parts = build(sc)
    try:
        run = Simulation(parts, None)
        if timers is not None:
            if inside:
                ctl = parts.controller
                timers.wrap(ctl.avoidance, "rows", "avoidance.rows")
                timers.wrap(ctl.mpc, "solve", "mpc.solve")
            for owner, attribute, stage in _stage_methods(parts, run):
                if inside:
                    timers.enter(owner, attribute, stage)
                else:
                    timers.wrap(owner, attribute, stage)
        run.tick()
        if timers is not None:
            timers.on = True
        c0 = time.process_time()
        while not run.done:
            run.tick()
        ticks = max(run.tick_index - 1, 1)
        return 1e3 * (time.process_time() - c0) / ticks, ticks
    finally:
        parts.close()


def timer_costs_us() -> tuple[float, float]:
    """(µs a timed call adds to its caller's CPU time, µs of that its own figure holds),
    from a wrapped no-op."""
    clock, n = time.process_time, 20000
    holder = type("Holder", (), {"call": staticmethod(lambda: None)})
    bare = holder.call
    timers = Timers()
    timers.wrap(holder, "call", "no-op")
    timers.on = True
    wrapped = holder.call
    c0 = clock()
    for _ in range(n):
        bare()
    c1 = clock()
    for _ in range(n):
        wrapped()
    c2 = clock()
    return 1e6 * ((c2 - c1) - (c1 - c0)) / n, 1e6 * timers.seconds[("", "no-op")] / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper_motion_8")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--set", nargs="*", default=["model=quadrotor", "downwash.enabled=true"],
                    metavar="KEY=VALUE", help="overrides (default: quadrotors with particles)")
    args = ap.parse_args()
    overrides = dict(set_pair(item) for item in args.set)
    sc = bs.load(args.scenario, {"duration_s": args.seconds, "video.enabled": False,
                                 **overrides})
    print(header() + f"; {args.scenario}, {args.seconds:g} s, {overrides}")
    load0 = load_average()
    reference, _ = loop(sc)
    stages, parts = Timers(), Timers()
    loop(sc, stages)
    _, ticks = loop(sc, parts, inside=True)
    cost, held = timer_costs_us()
    print(f"# untimed loop: {reference:.3f} CPU ms per tick; a timed call adds {cost:.2f} µs, "
          f"{held:.2f} of them in its own figure (taken off); load {load0:.1f} -> "
          f"{load_average():.1f}")

    def ms(timers: Timers, key: tuple[str, str]) -> float:
        return 1e3 * (timers.seconds[key] - 1e-6 * held * timers.calls[key]) / ticks

    def show(stage: str, part: str, depth: int) -> float:
        """Print ``part`` of ``stage`` and the parts inside it; returns its ms per tick."""
        key = (stage, part)
        part_ms, calls = ms(parts, key), parts.calls[key] / ticks
        print(f"| {'&nbsp;&nbsp;' * depth}{part} | {part_ms:.3f} | {calls:.1f} | "
              f"{1e3 * part_ms / calls:.1f} |")
        inner = [k for k in INSIDE.get(part, ()) if parts.calls[(stage, k)]]
        if inner:
            rest = part_ms - sum(show(stage, k, depth + 1) for k in inner)
            print(f"| {'&nbsp;&nbsp;' * (depth + 1)}rest of {part} | {rest:.3f} | | |")
        return part_ms

    nested = {k for ks in INSIDE.values() for k in ks}
    print("| stage / part | CPU ms/tick | calls/tick | µs/call |")
    print("|---|---:|---:|---:|")
    total = 0.0
    for stage in STAGES:
        key = ("", stage)
        if not stages.calls[key]:
            continue
        stage_ms = ms(stages, key)
        total += stage_ms
        print(f"| **{stage}** | **{stage_ms:.3f}** | {stages.calls[key] / ticks:.1f} | |")
        top = sorted((k[1] for k in parts.calls if k[0] == stage and k[1] not in nested),
                     key=lambda p: -parts.seconds[(stage, p)])
        if top:
            timed = sum(show(stage, p, 1) for p in top)
            print(f"| &nbsp;&nbsp;rest of {stage} | {stage_ms - timed:.3f} | | |")
    print(f"| **the stepper's own work** (untimed loop less the stages) | "
          f"**{reference - total:.3f}** | | |")

if __name__ == "__main__":
    main()
