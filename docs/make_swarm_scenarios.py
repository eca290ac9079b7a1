"""Writes scenarios/swarm_1024.toml and scenarios/swarm_64.toml: a large swarm on a coil.

The coil (curve kind "coil") winds three times around the z axis at radii and heights that
swing once per lap, so its loops cross each other, one above the other, in the horizontal
projection. The starts come from bullet_swarm.layouts.spread_starts: nearly evenly spaced,
moved past the crossings, 2.5 ORCA radii apart at least.

    python docs/make_swarm_scenarios.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bullet_swarm.layouts import spread_starts
from bullet_swarm.method.curves import CoilCurve
from bullet_swarm.method.neighbours import pairs_within

ROOT = Path(__file__).resolve().parent.parent
RADIUS_M = 0.1           # ORCA radius of the agents
CLEARANCE = 2.5          # start at least this many ORCA radii apart horizontally


def write(name: str, count: int, curve: CoilCurve, description: str, duration_s: float,
          block: int) -> None:
    s0 = spread_starts(curve, count, CLEARANCE * RADIUS_M)
    xy = curve.position(s0, 0.0)[:, :2]
    i, _, _ = pairs_within(xy, CLEARANCE * RADIUS_M)
    assert len(i) == 0, "starts too close"
    direction = [1 if (k // block) % 2 == 0 else -1 for k in range(count)]
    lines = [
        f"# Written by docs/make_swarm_scenarios.py: {description}",
        f'name = "{name}"',
        f'description = "{description}"',
        f"duration_s = {duration_s}",
        "seed = 0",
        'model = "point-mass"',
        "",
        "[curve]",
        'kind = "coil"',
        *(f"{key} = {getattr(curve, key)!r}" for key in
          ("windings", "radius_m", "radius_swing_m", "height_m", "height_swing_m")),
        "",
        "[agents]",
        f"count = {count}",
        f"radius_m = {RADIUS_M}",
        "# start parameters: evenly spread, moved past the coil's crossings (module docstring)",
        "s0 = [" + ", ".join(f"{x:.6f}" for x in s0) + "]",
        f"# blocks of {block} agents fly in alternating directions",
        "direction = [" + ", ".join(map(str, direction)) + "]",
        "",
        "[mpc]",
        "# every agent's QP in one compiled call (bullet_swarm/method/qp.py): at 1024 agents",
        "# about 20 times faster than DAQP, the same commands to DAQP's own tolerance",
        'solver = "batched"',
        "",
        "[avoidance]",
        'method = "orca2d"',
        "right_hand_mps = 0.1",
        "",
        "[video]",
        "enabled = false",
        "",
    ]
    (ROOT / "scenarios" / f"{name}.toml").write_text("\n".join(lines))
    print(f"{name}: {count} agents, spacing {np.diff(s0).mean():.5f} rad "
          f"(min {np.diff(s0).min():.5f})")


if __name__ == "__main__":
    write("swarm_1024", 1024, CoilCurve(), "1024 agents on a three-loop coil whose loops cross "
          "one above another; blocks of 128 in alternating directions", 60.0, 128)
    write("swarm_64", 64, CoilCurve(radius_m=1.6, radius_swing_m=0.4, height_swing_m=0.6),
          "swarm_1024's layout at 64 agents (the coil scaled to keep the density)", 30.0, 8)
