"""Writing a run's folder: scenario as run, trajectory log, summary, video and plots.

Owns the file names and the order of writing: the scenario first (so even a crashed run says
what it was), then, when the loop ends for any reason, the log and the summary.
"""

from __future__ import annotations

import json
from pathlib import Path

from . import scenario as scenario_mod
from .sim import SimResult, simulate

SCENARIO_FILE = "scenario.json"
LOG_FILE = "trajectory.npz"
SUMMARY_FILE = "summary.json"
VIDEO_FILE = "video.mp4"


def _write_json(path: Path, data) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=float) + "\n")
    tmp.replace(path)


def run_and_save(sc, out_dir: Path, *, progress: bool = True) -> SimResult:
    """Simulate ``sc`` and write everything into ``out_dir`` (which must exist)."""
    out_dir = Path(out_dir)
    _write_json(out_dir / SCENARIO_FILE, {"source": sc.source, **scenario_mod.to_dict(sc)})
    result = simulate(sc, progress=progress)
    result.log_path = None
    from .log import TrajectoryLog  # noqa: F401  (log arrays are already plain)
    import numpy as np
    tmp = out_dir / (LOG_FILE + ".tmp.npz")
    np.savez_compressed(tmp, **result.log)
    tmp.replace(out_dir / LOG_FILE)
    summary = dict(result.summary)
    summary.update({"scenario": sc.name, "avoidance": sc.avoidance.method, "model": sc.model,
                    "seed": sc.seed, "solver": sc.mpc.solver})
    result.summary = summary
    _write_json(out_dir / SUMMARY_FILE, summary)
    return result
