"""Command line: ``python -m bullet_swarm.compare SCENARIO --avoidance orca2d orca3d none``,
or ``python -m bullet_swarm.compare --folders DIR DIR ...``.

Runs one scenario once per avoidance method (same seed, same everything else), each into its
own run folder with its own video, then writes one comparison table (``comparison.md`` and
``comparison.csv``) and one set of plots. Every number in the table is read from the runs'
``summary.json``, so the table and the runs cannot disagree. With ``--folders`` it runs
nothing: the same table and plots of saved folders, simulated runs and flights
(``python -m bullet_swarm.fly``) alike (:func:`compare_folders`). The plots, the runs' and the
comparison's, need the ``plots`` extra: without it everything else is written and one line
says they were skipped (:func:`bullet_swarm.extras.plots_skipped`).
"""

from __future__ import annotations

import csv
import signal
import sys
import time
from pathlib import Path

from bullet_swarm import extras, registry, report
from bullet_swarm import scenario as scenario_mod
from bullet_swarm.config import RENDERERS
from bullet_swarm.output.paths import (DEFAULT_OUT_ROOT, FOLDER_TO_CREATE, OutputError,
                                       new_run_dir, path_arg)
from bullet_swarm.run import (AVOIDANCE_HELP, EXIT_BAD_INPUT, EXIT_NOT_WRITTEN, MODEL_HELP,
                              ArgumentParser, one_line_warnings)
from bullet_swarm.report import cell, fault_label
from bullet_swarm.scenario import ScenarioError
from bullet_swarm.sim import signals

#: The summary numbers the table compares, in order (their labels, units and formats: the one
#: table, bullet_swarm/report.py).
COMPARED = ("min_horizontal_distance_m", "vertical_overlap_time_s", "contacts",
            "min_distance_3d_m", "downwash_impulse_total_Ns", "downwash_hit_time_s",
            "downwash_altitude_loss_max_m", "altitude_loss_run_max_m", "wake_band_time_s",
            "stalled_agents", "progress_stall_max_s",
            "path_error_mean_m", "path_error_p95_m", "path_error_free_p95_m", "free_fraction",
            "slack_activations", "mpc_time_median_s")

# (summary key, column title, scale, format): the table's columns, in order.
COLUMNS = [(m.key, m.title, m.scale, m.fmt) for m in (report.METRICS[k] for k in COMPARED)]

#: (key of an entry of summary["faults"], column title, scale, format): the faults' table,
#: each fault measured on the affected drone from its start (metrics.fault_metrics).
FAULT_COLUMNS = [(m.key, m.title, m.scale, m.fmt) for m in report.FAULT_METRICS]


def run_state(summary: dict) -> str:
    """``"done"``, or how a run was cut short: ``"stopped by SIGINT at 4.2 s"`` (its figures
    cover that time only, so they are not comparable with a whole run's)."""
    if not summary.get("interrupted"):
        return "done"
    return (f"stopped by {summary.get('stopped_by') or 'a signal'} at "
            f"{summary.get('duration_s', 0.0):g} s")


def method_label(method: str, summary: dict) -> str:
    """The table's first cell: the method, and, for a run cut short, that it was."""
    state = run_state(summary)
    return method if state == "done" else f"{method} ({state})"


def table_rows(summaries: dict[str, dict]) -> list[list[str]]:
    return [[method_label(method, s)] + [cell(s, k, sc, f) for k, _, sc, f in COLUMNS]
            for method, s in summaries.items()]


def write_tables(summaries: dict[str, dict], out_dir: Path, title: str,
                 not_run: tuple[str, ...] = (), label: str = "avoidance") -> tuple[Path, Path]:
    """``comparison.md`` and ``comparison.csv`` from the runs' summaries; a run cut short is
    marked (its row's label, the CSV's ``status``), and ``not_run`` names the methods a stop
    left out. ``label``: the first column's title (what tells the rows apart)."""
    header = [label] + [c[1] for c in COLUMNS]
    rows = table_rows(summaries)
    md = out_dir / "comparison.md"
    lines = [f"# {title}", "", "| " + " | ".join(header) + " |",
             "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    cut = [m for m, s in summaries.items() if run_state(s) != "done"]
    if cut or not_run:
        lines += ["", "Not comparable as they stand: " + "; ".join(
            [f"{m} was {run_state(summaries[m])} (its figures cover that time only)"
             for m in cut] + [f"{m} did not run" for m in not_run]) + "."]
    if any(s.get("faults") for s in summaries.values()):
        head = [label, "fault"] + [c[1] for c in FAULT_COLUMNS]
        lines += ["", "Faults, each measured on the affected drone from its start:", "",
                  "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join([method, fault_label(f)] + [
            cell(f, k, sc, fm) for k, _, sc, fm in FAULT_COLUMNS]) + " |"
            for method, s in summaries.items() for f in s.get("faults") or []]
    md.write_text("\n".join(lines) + "\n")
    csv_path = out_dir / "comparison.csv"
    with open(csv_path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([label, "status"] + [c[0] for c in COLUMNS])
        for method, s in summaries.items():
            w.writerow([method, run_state(s)] + [s.get(k) for k, *_ in COLUMNS])
        for method in not_run:
            w.writerow([method, "not run"] + [None] * len(COLUMNS))
    return md, csv_path


def plot_comparison(logs: dict[str, dict], threshold_m: float | None,
                    out_dir: Path) -> list[Path]:
    """The comparison's PNGs (none without the ``plots`` extra); returns their paths."""
    if extras.plots_skipped() is not None:
        return []
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bullet_swarm.sim.metrics import min_horizontal_distance_series

    series = [("compare_min_horizontal_distance.png", "min horizontal distance (m)",
               lambda log: min_horizontal_distance_series(log["positions_m"]), threshold_m),
              ("compare_curve_distance.png", "mean distance to the curve (m)",
               lambda log: log["curve_distance_m"].mean(axis=1), None)]
    paths = []
    for name, ylabel, values, line_m in series:
        fig, ax = plt.subplots(figsize=(8, 3.5))
        for method, log in logs.items():
            ax.plot(log["t_s"], values(log), label=method)
        if line_m is not None:
            ax.axhline(line_m, color="k", ls="--", lw=1, label="overlap threshold")
        ax.set(xlabel="time (s)", ylabel=ylabel, ylim=(0, None))
        ax.legend()
        fig.tight_layout()
        paths.append(out_dir / name)
        fig.savefig(paths[-1], dpi=120)
        plt.close(fig)
    return paths


class FolderError(ValueError):
    """A folder that is not a saved run or flight: the message is one line naming it."""


#: The log arrays the comparison's plots read from each folder's ``trajectory.npz``.
PLOTTED = ("t_s", "positions_m", "curve_distance_m")


def read_folder(run_dir: Path) -> tuple[dict, dict]:
    """A saved run's or flight's summary and the log arrays the plots read (:data:`PLOTTED`);
    :class:`FolderError` (one line naming the folder and what is wrong) otherwise."""
    import json
    import zipfile

    import numpy as np

    from bullet_swarm.io import not_a_regular_file
    from bullet_swarm.output.folder import LOG_FILE, SUMMARY_FILE
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FolderError(f"--folders {str(run_dir)!r}: not a folder")
    for name in (SUMMARY_FILE, LOG_FILE):   # never read a device or a pipe (it may never end)
        why = not_a_regular_file(run_dir / name, "run or flight folder")
        if why is not None and (run_dir / name).exists():   # (a missing one: below)
            raise FolderError(f"--folders {str(run_dir)!r}: {name} {why}")
    try:
        summary = json.loads((run_dir / SUMMARY_FILE).read_text())
    except (OSError, ValueError) as exc:
        raise FolderError(f"--folders {str(run_dir)!r}: no readable {SUMMARY_FILE} "
                          f"({type(exc).__name__}): give a run or flight folder") from None
    if not isinstance(summary, dict):
        raise FolderError(f"--folders {str(run_dir)!r}: {SUMMARY_FILE} is not a run's summary")
    try:
        with np.load(run_dir / LOG_FILE) as log:
            logs = {key: log[key] for key in PLOTTED}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise FolderError(f"--folders {str(run_dir)!r}: no readable {LOG_FILE} with "
                          f"{', '.join(PLOTTED)} ({type(exc).__name__})") from None
    return summary, logs


def compare_folders(run_dirs, out_dir: Path, title: str = "runs compared") -> Path:
    """The comparison table (``comparison.md``, ``comparison.csv``) and plots of saved run
    folders, into ``out_dir`` (which must exist): simulated runs and flights
    (``python -m bullet_swarm.fly``) alike, each read from its ``summary.json`` and
    ``trajectory.npz`` (:func:`read_folder`) and labelled by its folder's name (a name seen
    before gets its place in the list: ``run (2)``). Returns ``comparison.md``."""
    summaries, logs = {}, {}
    for k, run_dir in enumerate(map(Path, run_dirs)):
        label = run_dir.name if run_dir.name not in summaries else f"{run_dir.name} ({k + 1})"
        summaries[label], logs[label] = read_folder(run_dir)
    md, _ = write_tables(summaries, Path(out_dir), title, label="run")
    plot_comparison(logs, None, Path(out_dir))
    return md


def main(argv=None) -> int:
    one_line_warnings()
    ap = ArgumentParser(prog="python -m bullet_swarm.compare",
                        description="Run one scenario with several avoidance methods, or "
                        "compare saved run and flight folders (--folders).")
    ap.add_argument("scenario", nargs="?", help="scenario name or path to a .toml file "
                    "(not with --folders)")
    ap.add_argument("--folders", nargs="+", type=Path, metavar="DIR",
                    help="compare these saved run folders (simulated runs, flights of "
                    "python -m bullet_swarm.fly) instead of running a scenario; with --out "
                    "and --quiet only (default: none)")
    ap.add_argument("--avoidance", nargs="+", choices=registry.AVOIDANCE.names(),
                    metavar="METHOD",
                    help=f"the methods compared, each run once with the same seed; "
                    f"{AVOIDANCE_HELP} (default: all, {' '.join(registry.AVOIDANCE.names())})")
    ap.add_argument("--duration", type=float, metavar="S",
                    help="simulated duration, s (default: the scenario's duration_s)")
    ap.add_argument("--seed", type=int, metavar="N",
                    help="random seed of every run, an integer >= 0 (default: the scenario's)")
    ap.add_argument("--model", choices=registry.MODELS.names(),
                    help=MODEL_HELP + " (default: the scenario's model)")
    ap.add_argument("--out", type=path_arg(FOLDER_TO_CREATE), metavar="DIR",
                    help="comparison folder, one run folder "
                    "per method inside (default: videos/compare-<scenario>-seed<seed>-<date>-"
                    "<time>; with --folders videos/compare-folders-<date>-<time>)")
    ap.add_argument("--no-video", action="store_true",
                    help="no videos (default: the scenario's video.enabled)")
    ap.add_argument("--fps", type=int, metavar="N", help="video frames per simulated second "
                    "(default: the scenario's video.fps)")
    ap.add_argument("--renderer", choices=RENDERERS,
                    help="off-screen renderer: egl, tiny or auto (default: the scenario's "
                    "video.renderer)")
    ap.add_argument("--quiet", action="store_true",
                    help="no progress bars or table (default: both shown)")
    args = ap.parse_args(argv)
    problem = _check(args)
    if problem:
        print(f"error: python -m bullet_swarm.compare: {problem}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.folders is not None:
        return _compare_folders(args)
    if args.avoidance is None:
        args.avoidance = list(registry.AVOIDANCE.names())
    with signals.stop_on_signals():
        try:
            return _compare(args)
        except KeyboardInterrupt as exc:
            print(f"bullet_swarm: stopped by {signals.signal_name(exc)} before the first run "
                  "started", file=sys.stderr)
            return signals.exit_code(signals.received() or signal.SIGINT)


#: The flags that run a scenario: none of them applies to --folders.
_RUN_FLAGS = ("avoidance", "duration", "seed", "model", "no_video", "fps", "renderer")


def _check(args) -> str | None:
    """What is wrong with the flags together, in one line, or None."""
    if args.folders is None:
        return None if args.scenario is not None else "give a scenario, or --folders DIR ..."
    if args.scenario is not None:
        return f"give a scenario or --folders, not both (got {args.scenario!r} and --folders)"
    given = [name for name in _RUN_FLAGS if getattr(args, name) not in (None, False)]
    if given:
        return (f"--{given[0].replace('_', '-')} runs a scenario: --folders compares saved "
                "folders (with --out and --quiet only)")
    return None


def _compare_folders(args) -> int:
    """The table and plots of ``args.folders``, into a new folder; every folder is read
    before anything is written (a bad one: one line, exit 2, nothing created)."""
    try:
        for run_dir in args.folders:
            read_folder(run_dir)
        default = DEFAULT_OUT_ROOT / f"compare-folders-{time.strftime('%Y%m%d-%H%M%S')}"
        out_dir = new_run_dir(args.out or default, None)
    except (FolderError, OutputError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    with signals.deferred():
        md = compare_folders(args.folders, out_dir,
                             "saved runs compared: " + ", ".join(str(d) for d in args.folders))
    if not args.quiet:
        print(md.read_text())
        print(f"outputs in {out_dir}")
    extras.say_skipped(extras.plots_skipped())      # (for all its runs)
    return 0


def _compare(args) -> int:
    twice = sorted({m for m in args.avoidance if args.avoidance.count(m) > 1})
    if twice:
        print(f"error: --avoidance lists {', '.join(twice)} more than once: each method runs "
              "once, with the same seed", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        base = scenario_mod.load(args.scenario)
        variants = {m: scenario_mod.with_overrides(base, origin="command-line", **{
            "avoidance.method": m, "duration_s": args.duration, "seed": args.seed,
            "model": args.model, "video.enabled": False if args.no_video else None,
            "video.fps": args.fps, "video.renderer": args.renderer})
            for m in args.avoidance}
        seed = base.seed if args.seed is None else args.seed
        default = DEFAULT_OUT_ROOT / (f"compare-{base.name}-seed{seed}-"
                                      f"{time.strftime('%Y%m%d-%H%M%S')}")
        out_dir = new_run_dir(args.out or default, base)
    except (ScenarioError, OutputError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    from bullet_swarm.output.folder import run_and_save, unwritten_line

    summaries, logs, failed = {}, {}, []
    for method, sc in variants.items():
        run_dir = out_dir / method
        run_dir.mkdir()
        result = run_and_save(sc, run_dir, progress=not args.quiet)
        summaries[method], logs[method] = result.summary, result.log
        failed.append(unwritten_line(run_dir, result.summary))
        if result.interrupted or signals.received():
            break
    with signals.deferred():
        md, _ = write_tables(summaries, out_dir,
                             f"{base.name}: avoidance methods compared (seed {seed})",
                             not_run=tuple(m for m in variants if m not in summaries))
        plot_comparison(logs, 2 * base.footprint_radius_m, out_dir)
    if not args.quiet:
        print(md.read_text())
        print(f"outputs in {out_dir}")
    extras.say_skipped(extras.plots_skipped())      # (for all its runs)
    stopped = signals.received() or (signal.SIGINT if any(
        s.get("interrupted") for s in summaries.values()) else None)
    if stopped:
        return signals.exit_code(stopped)
    for line in filter(None, failed):
        print(line, file=sys.stderr)
    return EXIT_NOT_WRITTEN if any(failed) else 0


if __name__ == "__main__":
    sys.exit(main())
