"""Peers side by side: bullet_swarm and PyFlyt on the same workloads, 8 to 256 drones.

    pip install -e ".[bench]"            # PyFlyt (pins numpy < 2: use a venv of its own)
    python bench/peers.py [--drones 8 32 64 256] [--seconds 5] [--repeat 3]

Workloads, each at 240 Hz physics with Crazyflie-sized quadrotors (PyFlyt's ``quadx`` is its
``cf2x`` Crazyflie model; ours the Crazyflie 2.1 of assets/):

* **hover**: n drones in a grid 0.5 m apart at 1 m (bench/hover_speed.py's layout) holding
  their place. Ours: the quadrotor fleet's compiled inner loop at every physics step under a
  zero acceleration command (hover_speed.hover_timing). PyFlyt: its position mode (mode 7:
  cascaded PID, setpoint = start position) with ``control_hz = 240``, so that both run their
  controller at every physics step. Like for like: physics, controller rate, drone size.
* **ring**: n drones on a circle at 1 m, 0.45 m apart (radius n·0.45/2π, at least 1 m), all
  going round. Ours: the whole method (vector field, MPC per drone, 2D ORCA, 20 Hz control,
  240 Hz physics; ``--particles`` adds a row with the air particles). PyFlyt has no avoidance
  nor a path follower: its drones get position setpoints moving round the circle at the
  field's speed (``field.v_r_mps``), renewed every 50 ms. Not like for like: PyFlyt does
  less work per step (no MPC, no avoidance); the ratio says what our method costs on top of
  comparable physics, against a simulator that only tracks setpoints.

All in this one process, the two simulators interleaved (ours, PyFlyt, ours, PyFlyt, ...)
``--repeat`` times, medians; progress on stderr. A first, untimed round at the smallest size
warms both up: PyFlyt's PID is a numba jitclass, compiled in each process (some 10 s) and
not cacheable; ours loads its compiled functions from the disk cache. The real-time factor
is simulated seconds over the wall time of the stepping loop; setup (bodies, compiled
functions, PyFlyt's Aviary and its first control period) is timed apart. "ratio" is ours
over PyFlyt's. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from bullet_swarm.config import MPCConfig
from bullet_swarm.scenario import Scenario

HERE = Path(__file__).resolve().parent
PHYSICS_HZ = Scenario().physics_hz  # our physics rate (the scenarios' default), and PyFlyt's
CONTROL_PERIOD_S = MPCConfig().T_s  # our control tick (mpc.T_s's default), and PyFlyt's setpoints
RING_SPACING_M = 0.45
RING_HEIGHT_M = 1.0
PYFLYT_POSITION_MODE = 7          # PyFlyt QuadX: setpoint (x, y, yaw, z), cascaded PID


@contextlib.contextmanager
def _quiet_stdout():
    """Send what Python and native code print on fd 1 to /dev/null meanwhile."""
    sys.stdout.flush()
    saved, devnull = os.dup(1), os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def ring_radius_m(n: int) -> float:
    return max(n * RING_SPACING_M / (2 * np.pi), 1.0)


def ring_positions(n: int, phase_rad: float = 0.0) -> np.ndarray:
    a = phase_rad + 2 * np.pi * np.arange(n) / n
    r = ring_radius_m(n)
    return np.column_stack([r * np.cos(a), r * np.sin(a), np.full(n, RING_HEIGHT_M)])


def grid_positions(n: int) -> np.ndarray:
    sys.path.insert(0, str(HERE))
    from hover_speed import positions_of
    return positions_of("grid", n)


# --- one measurement (run in a process of its own) -------------------------------------------

def ours_hover(n: int, seconds: float) -> dict:
    sys.path.insert(0, str(HERE))
    from hover_speed import hover_timing
    rtf, _, setup_s = hover_timing(n, seconds, PHYSICS_HZ, CONTROL_PERIOD_S)
    return {"rtf": rtf, "setup_s": setup_s}


def ours_ring(n: int, seconds: float, particles: bool) -> dict:
    import bullet_swarm as bs
    table = {"name": f"peers_ring_{n}", "duration_s": seconds, "model": "quadrotor",
             "curve": {"kind": "circle", "radius_m": ring_radius_m(n),
                       "height_m": RING_HEIGHT_M, "omega_radps": 0.0},
             "agents": {"count": n},
             "avoidance": {"method": "orca2d"},
             "downwash": {"enabled": particles},
             "video": {"enabled": False}}
    sc = bs.from_dict(table, f"<peers ring {n}>")
    r = bs.simulate(sc)
    setup = r.summary["setup_time_s"]
    # The first control tick is counted in the setup (it compiles and loads): see run_speed.
    return {"rtf": (sc.duration_s - sc.mpc.T_s) / (r.wall_time_s - setup), "setup_s": setup,
            "v_r_mps": sc.field.v_r_mps}


def pyflyt(n: int, seconds: float, workload: str, v_mps: float) -> dict:
    from PyFlyt.core import Aviary

    start = grid_positions(n) if workload == "hover" else ring_positions(n)
    t0 = time.perf_counter()
    with _quiet_stdout():                # it prints cursor moves, PyBullet its argv[0]
        env = Aviary(start_pos=start, start_orn=np.zeros((n, 3)), drone_type="quadx",
                     drone_options={"control_hz": round(PHYSICS_HZ)},   # PyFlyt's are int
                     physics_hz=round(PHYSICS_HZ),
                     render=False, seed=1)
    env.set_mode(PYFLYT_POSITION_MODE)
    steps_per_period = round(CONTROL_PERIOD_S * PHYSICS_HZ)   # Aviary.step = 1 physics step
    for _ in range(steps_per_period):       # warm-up, as ours: its first steps JIT-compile
        env.step()
    setup_s = time.perf_counter() - t0
    periods = round(seconds / CONTROL_PERIOD_S)
    omega = v_mps / ring_radius_m(n)
    t0 = time.perf_counter()
    for k in range(periods):
        if workload == "ring":
            p = ring_positions(n, omega * (k + 1) * CONTROL_PERIOD_S)
            yaw = np.zeros(n)
            env.set_all_setpoints(np.column_stack([p[:, 0], p[:, 1], yaw, p[:, 2]]))
        for _ in range(steps_per_period):
            env.step()
    wall = time.perf_counter() - t0
    final = np.array([env.state(i)[3] for i in range(n)])
    env.disconnect()
    target = (start if workload == "hover"
              else ring_positions(n, omega * periods * CONTROL_PERIOD_S))
    return {"rtf": periods * CONTROL_PERIOD_S / wall, "setup_s": setup_s,
            # How well it held its setpoints: a check that it flew, not a speed figure.
            "max_error_m": float(np.max(np.linalg.norm(final - target, axis=1)))}


def measure(who: str, workload: str, n: int, seconds: float, v_mps: float) -> dict:
    """One run of one side; ``{"error": ...}`` if it failed."""
    try:
        if who == "ours":
            if workload == "hover":
                return ours_hover(n, seconds)
            return ours_ring(n, seconds, particles=workload == "ring+particles")
        return pyflyt(n, seconds, workload.replace("+particles", ""), v_mps)
    except Exception as err:                    # noqa: BLE001 - reported in the table
        return {"error": f"{type(err).__name__}: {err}"}


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}"


def versions() -> str:
    from importlib.metadata import PackageNotFoundError, version
    out = []
    for name in ("bullet_swarm", "PyFlyt", "pybullet", "numpy"):
        try:
            out.append(f"{name} {version(name)}")
        except PackageNotFoundError:
            out.append(f"{name} missing")
    return ", ".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drones", type=int, nargs="+", default=[8, 32, 64, 256])
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per run")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each cell (medians)")
    ap.add_argument("--workloads", nargs="+", default=["hover", "ring"],
                    choices=["hover", "ring"])
    ap.add_argument("--particles", action="store_true",
                    help="also our ring with the air particles (ours only)")
    args = ap.parse_args()
    import importlib.util
    if importlib.util.find_spec("PyFlyt") is None:
        sys.exit('bench/peers.py: PyFlyt is not installed (pip install -e ".[bench]")')

    from bullet_swarm import scenario
    v_mps = scenario.from_dict({"name": "v", "agents": {"count": 1}}).field.v_r_mps
    cells = [(w, n) for w in args.workloads for n in args.drones]
    if args.particles and "ring" in args.workloads:
        cells += [("ring+particles", n) for n in args.drones]
    results: dict = {c: {"ours": [], "pyflyt": []} for c in cells}
    t0 = time.perf_counter()
    for workload, _ in cells:                               # warm-up, untimed
        for who in ("ours", "pyflyt"):
            measure(who, workload, min(args.drones), CONTROL_PERIOD_S * 4, v_mps)
    for k in range(args.repeat):                            # interleaved: ours, PyFlyt, ...
        for workload, n in cells:
            sides = ("ours",) if workload == "ring+particles" else ("ours", "pyflyt")
            for who in sides:
                r = measure(who, workload, n, args.seconds, v_mps)
                results[(workload, n)][who].append(r)
                print(f"[{time.perf_counter() - t0:6.0f} s] round {k + 1}: {workload} {n} "
                      f"{who}: {r}", file=sys.stderr, flush=True)

    def med(runs, key):
        good = [r[key] for r in runs if key in r]
        return float(np.median(good)) if good else float("nan")

    def err(runs):
        bad = [r["error"] for r in runs if "error" in r]
        return f" ({bad[0]})" if bad else ""

    print(f"# {machine()}; {versions()}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print(f"# {args.seconds:g} s simulated per run, {PHYSICS_HZ:g} Hz physics, median of "
          f"{args.repeat} interleaved runs; real-time factor of the stepping loop (setup apart)")
    print("| workload | drones | bullet_swarm | PyFlyt | ratio | setup s (ours / PyFlyt) |")
    print("|---|---:|---:|---:|---:|---:|")
    label = {"hover": "hover (physics + inner loop)",
             "ring": "ring: ours MPC + 2D ORCA; PyFlyt tracks moving setpoints",
             "ring+particles": "ring, ours with air particles (PyFlyt: no downwash)"}
    for workload, n in cells:
        ours, peer = results[(workload, n)]["ours"], results[(workload, n)]["pyflyt"]
        if workload == "ring+particles":
            peer = results[("ring", n)]["pyflyt"]
        a, b = med(ours, "rtf"), med(peer, "rtf")
        print(f"| {label[workload]} | {n} | {a:.2f}x{err(ours)} | {b:.2f}x{err(peer)} | "
              f"{a / b:.1f}x | {med(ours, 'setup_s'):.1f} / {med(peer, 'setup_s'):.1f} |",
              flush=True)
    worst = max((r.get("max_error_m", 0.0) for c in cells for r in results[c]["pyflyt"]),
                default=0.0)
    print(f"\nPyFlyt's largest distance from its setpoint at the end of a run: {worst:.3f} m")


if __name__ == "__main__":
    main()
