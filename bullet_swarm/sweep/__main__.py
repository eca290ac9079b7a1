"""Command line: ``python -m bullet_swarm.sweep SPEC [--out DIR] [--scheduler tcp://HOST:PORT]``.

Exit codes, as ``python -m bullet_swarm.run``'s:

* 0: every run of the spec is finished (this time or before);
* 1: some runs failed (each failure is one line on stderr and a ``failed`` row of the table);
* 2: a bad spec, flag or sweep folder, or no scheduler at ``--scheduler`` (one line naming
  the file and the key; nothing runs);
* 128 + the signal's number when stopped by a signal (130 Ctrl-C, 143 SIGTERM, 129 SIGHUP):
  every finished run is kept, the tables are written from them, and running the same command
  again runs only the missing runs.
"""

from __future__ import annotations

import argparse
import signal
import sys

from bullet_swarm import extras, resources
from bullet_swarm.config import ScenarioError
from bullet_swarm.extras import MissingExtra
from bullet_swarm.output.paths import OutputError, path_arg
from bullet_swarm.run import EXIT_BAD_INPUT, ArgumentParser, one_line_warnings
from bullet_swarm.sim import signals
from bullet_swarm.sweep.plan import DEFAULT_MAX_RUNS

EXIT_FAILED_RUNS = 1


def parse_args(argv=None) -> argparse.Namespace:
    ap = ArgumentParser(prog="python -m bullet_swarm.sweep",
                        description="Run a sweep spec (TOML): base scenarios x overrides x "
                        "seeds, on Dask; a second run of the same spec resumes it.")
    ap.add_argument("spec", help="the sweep spec: a .toml file, or a packaged spec's name "
                    f"({', '.join(resources.sweep_names())})")
    ap.add_argument("--out", type=path_arg("the path of a sweep folder (new, empty, or one "
                                              "to resume)"), metavar="DIR",
                    help="sweep folder (default: videos/sweep-<name>); on a cluster, a path "
                    "every worker sees")
    ap.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                    help="an existing Dask scheduler (default: an embedded local cluster)")
    ap.add_argument("--workers", type=_positive, metavar="N", help="worker processes of the "
                    "local cluster, each running one simulation at a time (default: one per "
                    "core this process may use)")
    ap.add_argument("--video", action="store_true", help="draw every run's video (default: "
                    "the spec's video key, false unless it says so)")
    ap.add_argument("--dry-run", action="store_true",
                    help="validate the spec and count the runs to do, run nothing (needs no "
                    "extra; default: run them)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar or summary (default: "
                    "both shown)")
    ap.add_argument("--max-runs", type=_positive, metavar="N", help="plan up to N runs "
                    f"(default: {DEFAULT_MAX_RUNS}; a larger spec is refused before planning)")
    args = ap.parse_args(argv)
    if args.scheduler is not None and args.workers is not None:
        ap.error("--workers is for the local cluster; an existing one has its own workers")
    return args


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a whole number >= 1")
    return value


def main(argv=None) -> int:
    one_line_warnings()
    args = parse_args(argv)
    with signals.stop_on_signals():
        try:
            return _sweep(args)
        except KeyboardInterrupt as exc:  # before the sweep's folder was taken
            print(f"bullet_swarm: sweep stopped by {signals.signal_name(exc)} before it "
                  "started", file=sys.stderr)
            return signals.exit_code(signals.received() or signal.SIGINT)


def _sweep(args) -> int:
    from bullet_swarm.sweep import engine, runner, store
    from bullet_swarm.sweep.plan import plan
    from bullet_swarm.sweep.spec import load_spec

    try:
        spec = load_spec(args.spec)
        if args.dry_run:
            return _dry_run(spec, args, plan, store)
        result = runner.run(spec, args.out, scheduler=args.scheduler, workers=args.workers,
                            video=True if args.video else None, progress=not args.quiet,
                            max_runs=args.max_runs or DEFAULT_MAX_RUNS)
    except (ScenarioError, OutputError, engine.EngineError, MissingExtra) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if not args.quiet:
        state = f"stopped by {result.interrupted}" if result.interrupted else "done"
        print(f"\nsweep {spec.name}: {state}: {result.done} of {len(result.runs)} runs "
              f"finished ({result.ran} this time, {result.skipped} before), "
              f"{len(result.failed)} failed, {result.missing} missing")
        print(f"  table: {result.folder / 'runs.parquet'} (and .csv)")
        print(f"  aggregates: {result.folder / 'aggregate.md'} (and .csv)")
        for p in result.plots:
            print(f"  plot: {p}")
    extras.say_skipped(result.plots_skipped)   # the sweep's plots and its runs' (run_plots)
    if result.interrupted:
        if result.missing:
            print(f"bullet_swarm: {result.missing} runs not done; run the same command again "
                  "to finish them", file=sys.stderr)
        return signals.exit_code(signals.received() or signal.SIGINT)
    return EXIT_FAILED_RUNS if result.failed else 0


def _dry_run(spec, args, plan, store) -> int:
    runs = plan(spec, args.max_runs or DEFAULT_MAX_RUNS, progress=not args.quiet)
    folder = store.SweepFolder(args.out if args.out is not None else
                               store.default_folder(spec.name))
    folder.check_usable()
    folder.check_spec(spec.as_dict())
    done = sum(folder.finished(r.key) is not None for r in runs)
    print(f"sweep {spec.name}: {len(runs)} runs ({len(spec.scenarios)} scenario(s) x "
          f"{len(runs) // max(len(spec.scenarios) * len(spec.seeds), 1)} override sets x "
          f"{len(spec.seeds)} seeds), {done} finished in {folder.path}, {len(runs) - done} "
          "to run")
    return 0


if __name__ == "__main__":
    sys.exit(main())
