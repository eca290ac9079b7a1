"""Command line: ``python -m bullet_swarm.run SCENARIO [overrides]``.

Owns what a run leaves behind: one new folder per run (never overwriting an earlier one) with
``scenario.json`` (the scenario as run, overrides applied), ``trajectory.npz``, ``summary.json``,
the video and the plots; the summary table printed at the end; and the exit codes:

* 0: done (also when the video failed: the summary's ``video`` entry says why);
* 2: a bad scenario, flag or output folder (one line naming the file, key, value and rule;
  nothing is simulated or left behind);
* 128 + the signal's number when stopped by a signal: 130 Ctrl-C (SIGINT), 143 SIGTERM,
  129 SIGHUP. The outputs of the ticks done are still written, and the summary says
  ``"interrupted": true`` and ``"stopped_by"`` the signal (bullet_swarm.sim.signals).
"""

from __future__ import annotations

import argparse
import signal
import sys
import warnings

from bullet_swarm import extras, registry, report
from bullet_swarm import scenario as scenario_mod
from bullet_swarm.config import RENDERERS, solver_names
from bullet_swarm.output.paths import (FOLDER_TO_CREATE, OutputError, new_file,
                                       new_run_outputs, path_arg)
from bullet_swarm.scenario import ScenarioError
from bullet_swarm.sim import signals

DEFAULT_SCENARIO = "paper_motion_8"
EXIT_BAD_INPUT = 2
#: The run ended but some of its outputs could not be written (a full disk, a size limit).
EXIT_NOT_WRITTEN = 1
#: --avoidance and --model in words, for every command line that takes them.
AVOIDANCE_HELP = ("collision avoidance: orca2d (ORCA on the horizontal velocity, the "
                  "paper's), orca3d (spherical ORCA, the baseline), wake (ORCA shaped like "
                  "the wake), none")
MODEL_HELP = ("agent model: point-mass (double integrators, fast) or quadrotor (rigid "
              "bodies with rotors, attitude control and air-particle downwash)")


class ArgumentParser(argparse.ArgumentParser):
    """argparse, with a bad flag reported like a bad scenario key: one line, exit 2."""

    def error(self, message: str):
        self.exit(EXIT_BAD_INPUT, f"error: {self.prog}: {message} (see --help)\n")


def parse_args(argv=None) -> argparse.Namespace:
    ap = ArgumentParser(
        prog="python -m bullet_swarm.run",
        description="Run a swarm scenario: scenarios/NAME.toml or a path to a .toml file.")
    ap.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO,
                    help=f"scenario name or path (default: {DEFAULT_SCENARIO})")
    ap.add_argument("--duration", type=float, metavar="S",
                    help="simulated duration, s (default: the scenario's duration_s)")
    ap.add_argument("--avoidance", choices=registry.AVOIDANCE.names(),
                    help=AVOIDANCE_HELP + " (default: the scenario's avoidance.method)")
    ap.add_argument("--seed", type=int, metavar="N", help="random seed of the start jitter and "
                    "the air particles, an integer >= 0 (default: the scenario's seed)")
    ap.add_argument("--solver", choices=solver_names(),
                    help="the MPC's solver: auto (batched where it can be used, else daqp), "
                    "daqp (dual active-set QP), batched (every agent's QP in one compiled "
                    "call), CasADi's other QP solvers, or ipopt (the paper's NLP solver) "
                    "(default: the scenario's mpc.solver)")
    ap.add_argument("--model", choices=registry.MODELS.names(),
                    help=MODEL_HELP + " (default: the scenario's model)")
    ap.add_argument("--out", type=path_arg(FOLDER_TO_CREATE), metavar="DIR",
                    help="run folder (default: videos/<scenario>-<avoidance>-seed<seed>-"
                    "<date>-<time>); an existing non-empty folder is never overwritten: a "
                    "suffix is added")
    ap.add_argument("--no-video", action="store_true",
                    help="do not render a video (default: the scenario's video.enabled)")
    ap.add_argument("--no-downwash", action="store_true",
                    help="no air particles (quadrotor model), for comparisons (default: the "
                    "scenario's downwash.enabled)")
    ap.add_argument("--renderer", choices=RENDERERS,
                    help="off-screen renderer: egl (OpenGL through EGL), tiny (PyBullet's "
                    "software TinyRenderer), auto (EGL if it loads) (default: the scenario's "
                    "video.renderer)")
    ap.add_argument("--fps", type=int, metavar="N", help="video frames per simulated second "
                    "(default: the scenario's video.fps)")
    ap.add_argument("--size", type=parse_size, metavar="WxH", help="video frame size in pixels, "
                    "both views side by side, e.g. 1280x480 (default: the scenario's "
                    "video.size)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar or summary table "
                    "(default: both shown)")
    ap.add_argument("--gui", action="store_true",
                    help="watch the run in PyBullet's GUI window (needs a display; default: "
                    "off)")
    ap.add_argument("--realtime", action="store_true",
                    help="pace the run to the wall clock (with --gui: watch it at real speed; "
                    "default: as fast as it computes)")
    ap.add_argument("--rerun", type=path_arg("the path of a new .rrd file"), metavar="FILE.rrd",
                    help="also write a Rerun recording (open it with: rerun FILE.rrd; needs "
                    "the viz extra: pip install \"bullet_swarm[viz]\"; default: none)")
    return ap.parse_args(argv)


def parse_size(text: str) -> list[int]:
    """``--size WxH`` as [width, height] pixels (argparse's error otherwise)."""
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--size {text!r}: expected WIDTHxHEIGHT, e.g. 1280x480") from None
    return [w, h]


def _check_viewers(args) -> None:
    """``--gui`` needs a display, ``--rerun`` the viz extra and a folder to write in: checked
    before anything is simulated (OutputError, one line)."""
    if args.gui:
        from bullet_swarm.output.gui import gui_unavailable
        why = gui_unavailable()
        if why is not None:
            raise OutputError(why)
    if args.rerun is not None:
        from bullet_swarm.output.rerun_log import rerun_unavailable
        why = rerun_unavailable()
        if why is not None:
            raise OutputError(why)
        if args.rerun.exists() or args.rerun.is_symlink():  # before the run folder is made
            new_file(args.rerun, "--rerun")                 # (raises: never overwritten)


#: The console summary's rows: the keys of the one table of reported numbers
#: (bullet_swarm/report.py), a row of several keys showing their values side by side.
CONSOLE_ROWS = (("duration_s",), ("wall_time_s",), ("setup_time_s",), ("real_time_factor",),
                ("min_horizontal_distance_m",), ("min_distance_3d_m",),
                ("vertical_overlap_time_s",), ("wake_band_time_s",), ("stalled_agents",),
                ("progress_stall_max_s",),
                ("path_error_mean_m", "path_error_p95_m", "path_error_max_m"),
                ("mpc_time_median_s", "mpc_time_p99_s"), ("slack_activations",),
                ("solver_failures",), ("contacts",))
#: Rows shown only for a run with the downwash's particles.
DOWNWASH_ROWS = (("downwash_impulse_total_Ns",), ("downwash_hit_time_s",),
                 ("downwash_altitude_loss_max_m",))


def _row(summary: dict, keys: tuple[str, ...]) -> tuple[str, str]:
    """(label, value) of one console row: one number with its unit, or several side by side
    ("path error mean / p95 / max  1.2 / 3.4 / 5.6 cm")."""
    metrics = [report.METRICS[k] for k in keys]
    if len(metrics) == 1:
        m = metrics[0]
        label = ("  " + m.label) if m.key == "setup_time_s" else m.label
        return label, m.shown(summary)
    first = metrics[0]
    stem = first.label.rsplit(" ", 1)[0]
    label = stem + " " + " / ".join(m.label.rsplit(" ", 1)[-1] for m in metrics)
    return label, " / ".join(m.cell(summary) for m in metrics) + f" {first.unit}"


def summary_table(summary: dict) -> str:
    rows = [_row(summary, keys) for keys in CONSOLE_ROWS]
    for k, (label, value) in enumerate(rows):
        if label == report.METRICS["wake_band_time_s"].label and \
                summary.get("wake_band_force_fraction") is not None:
            fraction = report.METRICS["wake_band_force_fraction"]
            rows[k] = (f"{label} ({fraction.shown(summary)})", value)
        if label == report.METRICS["stalled_agents"].label:
            longest = report.METRICS["stall_time_max_s"].shown(summary)
            rows[k] = (label + " (longest)",
                       "- (the run is shorter than 10 s)" if summary.get("stalled_agents")
                       is None else f"{value} ({longest})")
    if summary.get("downwash_impulse_total_Ns") is not None:
        rows += [_row(summary, keys) for keys in DOWNWASH_ROWS]
    # what the registered force sources declare they report, where this run has it
    rows += [(m.label, m.shown(summary)) for m in report.force_metrics()
             if summary.get(m.key) is not None]
    w = max(len(r[0]) for r in rows)
    lines = [f"  {k:<{w}}  {v}" for k, v in rows]
    for fault in summary.get("faults") or []:  # each on its own two lines, after the table
        lines.append(f"  fault: {report.fault_label(fault)}")
        if fault.get("started", True):
            lines.append("    " + ", ".join(f"{m.title} {m.cell(fault)}"
                                           for m in report.FAULT_METRICS))
    return "\n".join(lines)


def one_line_warnings() -> None:
    """The command lines' warnings as one line each, ``bullet_swarm: warning: ...`` (Python's
    default adds the warning's source line, which means nothing to a user)."""
    warnings.formatwarning = lambda message, category, *_, **__: (
        f"bullet_swarm: warning: {message}\n")


def main(argv=None) -> int:
    one_line_warnings()
    args = parse_args(argv)
    with signals.stop_on_signals():
        try:
            return _run(args)
        except KeyboardInterrupt as exc:  # before the loop started: nothing simulated
            name = signals.signal_name(exc)
            print(f"bullet_swarm: stopped by {name} before the run started", file=sys.stderr)
            return signals.exit_code(signals.received() or signal.SIGINT)


def _run(args) -> int:
    try:
        sc = scenario_mod.load(args.scenario)
        sc = scenario_mod.with_overrides(sc, origin="command-line", **{
            "duration_s": args.duration, "avoidance.method": args.avoidance,
            "seed": args.seed, "mpc.solver": args.solver, "model": args.model,
            "video.enabled": False if args.no_video else None,
            "downwash.enabled": False if args.no_downwash else None,
            "video.renderer": args.renderer, "video.fps": args.fps, "video.size": args.size})
        _check_viewers(args)
        out_dir = new_run_outputs(args.out, sc, args.rerun)  # the recording never over a file
    except (ScenarioError, OutputError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    # heavy imports only once the input is known good
    from bullet_swarm.output.folder import run_and_save, unwritten_line

    result = run_and_save(sc, out_dir, progress=not args.quiet, gui=args.gui,
                          realtime=args.realtime, rerun=args.rerun)
    s = result.summary
    if not args.quiet:
        state = f"stopped by {s['stopped_by']}" if result.interrupted else "done"
        print(f"\n{sc.name} ({sc.avoidance.method}, {sc.model}, seed {sc.seed}): {state}")
        print(summary_table(s))
        print(f"  outputs in {out_dir}")
    if s.get("solver_failures"):
        print(f"bullet_swarm: warning: {s['solver_failures']} agent-ticks had failed solves "
              "(those agents braked); see solver_ok in trajectory.npz", file=sys.stderr)
    extras.say_skipped(s.get("plots_skipped"))
    if result.interrupted or signals.received():   # also one that came as outputs were written
        return signals.exit_code(signals.received() or signal.SIGINT)
    failed = unwritten_line(out_dir, s)
    if failed is not None:
        print(failed, file=sys.stderr)
        return EXIT_NOT_WRITTEN
    return 0


if __name__ == "__main__":
    sys.exit(main())
