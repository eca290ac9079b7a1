"""Benchmark: what installing the package costs a user, in fresh virtual environments.

``--wheels A.whl B.whl ...``: each wheel installed with its dependencies as a user does,
``python3 -m venv V && V/bin/pip install WHEEL`` (pip's cache and the index as they are here),
the wheels in turn (A B ... A B ...) so that drifting load moves them alike; per wheel the
median CPU seconds (user + system of the whole process tree, the kernel's accounting) and wall
seconds, and each one's ratio to the first, pair by pair. Name wheels of two commits (e.g.
before and after a change of dependencies) from ``python -m build --wheel``.

``--per-wheel DIR``: the share of each dependency: every wheel in DIR (``pip download -d DIR
WHEEL`` fills it) installed alone (``--no-deps --no-index``) into a fresh environment by this
interpreter's pip, with and without byte-compiling; pip's own start (the quickest
install) is taken off. The rows say where an install's time goes: unpacking, and compiling the
``.py`` files (most of them, for some packages, their tests).

The load average is printed before and after: on a shared machine quote ratios, not seconds.

    python bench/install_time.py --wheels new.whl old.whl [--rounds 3]
    python bench/install_time.py --per-wheel DIR [--rounds 2]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def timed(cmd: list[str]) -> tuple[float, float]:
    """(CPU s of the finished process tree, wall s) of ``cmd``; its output is dropped."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    if status != 0:
        raise SystemExit(f"failed ({status}): {' '.join(cmd)}")
    return usage.ru_utime + usage.ru_stime, wall


def fresh_install(wheel: Path, scratch: Path) -> tuple[float, float]:
    """A user's install of ``wheel``: the venv with its pip, then pip install, both timed."""
    venv = Path(tempfile.mkdtemp(dir=scratch)) / "v"
    try:
        cpu_v, wall_v = timed([sys.executable, "-m", "venv", str(venv)])
        cpu_i, wall_i = timed([str(venv / "bin" / "pip"), "install", "-q", str(wheel)])
        return cpu_v + cpu_i, wall_v + wall_i
    finally:
        shutil.rmtree(venv.parent, ignore_errors=True)


def one_wheel(wheel: Path, scratch: Path, compile_: bool) -> float:
    """CPU s of this interpreter's pip installing ``wheel`` alone into a venv without pip."""
    venv = Path(tempfile.mkdtemp(dir=scratch)) / "v"
    try:
        subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
        cmd = [sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"),
               "install", "-q", "--no-deps", "--no-index", str(wheel)]
        return timed(cmd if compile_ else [*cmd, "--no-compile"])[0]
    finally:
        shutil.rmtree(venv.parent, ignore_errors=True)


def compare_wheels(wheels: list[Path], rounds: int, scratch: Path) -> None:
    cpu: dict[Path, list[float]] = {w: [] for w in wheels}
    wall: dict[Path, list[float]] = {w: [] for w in wheels}
    for _ in range(rounds):
        for w in wheels:
            c, t = fresh_install(w, scratch)
            cpu[w].append(c)
            wall[w].append(t)
            # each install as it ends (stderr): any two wheels' pairwise ratios, not only
            # against the first's
            print(f"round {len(cpu[w])}: {w}: CPU {c:.1f} s, wall {t:.0f} s, load "
                  f"{os.getloadavg()[0]:.1f}", file=sys.stderr, flush=True)
    first = wheels[0]
    print("| wheel | CPU s (median) | wall s (median) | CPU / first's (pairwise median) |")
    print("|---|---:|---:|---:|")
    for w in wheels:
        ratio = statistics.median(a / b for a, b in zip(cpu[w], cpu[first]))
        print(f"| {w} | {statistics.median(cpu[w]):.1f} | {statistics.median(wall[w]):.0f} "
              f"| {ratio:.2f} |")


def per_wheel(folder: Path, rounds: int, scratch: Path) -> None:
    wheels = sorted(folder.glob("*.whl"))
    if not wheels:
        raise SystemExit(f"{folder}: no wheels (pip download -d {folder} WHEEL fills it)")
    with_c: dict[Path, list[float]] = {w: [] for w in wheels}
    without: dict[Path, list[float]] = {w: [] for w in wheels}
    for _ in range(rounds):
        for w in wheels:
            with_c[w].append(one_wheel(w, scratch, True))
            without[w].append(one_wheel(w, scratch, False))
    # pip's own start: the quickest install of any wheel (a tiny one's is nearly all start)
    start = min(min(min(with_c[w]), min(without[w])) for w in wheels)
    print(f"pip's own start (the quickest install): {start:.2f} CPU s, taken off each row")
    print("| wheel | MB | CPU s | of which byte-compiling |")
    print("|---|---:|---:|---:|")
    rows = sorted(wheels, key=lambda w: -min(with_c[w]))
    for w in rows:
        total, plain = min(with_c[w]) - start, min(without[w]) - start
        print(f"| {w.name.split('-')[0]} | {w.stat().st_size / 1e6:.0f} | {total:.2f} | "
              f"{max(total - plain, 0.0):.2f} |")
    print(f"sum: {sum(min(with_c[w]) - start for w in wheels):.1f} CPU s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = ap.add_mutually_exclusive_group(required=True)
    group.add_argument("--wheels", nargs="+", type=Path, help="wheels to install in turn")
    group.add_argument("--per-wheel", type=Path, metavar="DIR",
                       help="a folder of wheels, each installed alone")
    ap.add_argument("--rounds", type=int, default=3, help="installs of each (default: 3)")
    args = ap.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.1f}")
    with tempfile.TemporaryDirectory() as scratch:
        if args.wheels:
            compare_wheels(args.wheels, args.rounds, Path(scratch))
        else:
            per_wheel(args.per_wheel, args.rounds, Path(scratch))
    print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
