"""A whole sweep: spec -> runs -> engine -> table, aggregates and plots.

Owns the order of things and what survives a stop. The finished runs of earlier sweeps of the
same folder are read first and not run again; the others go to the engine; every outcome is
counted once, by run key. However the sweep ends (all done, some failed, a stop signal or
Ctrl-C), the table, the aggregates and the plots are written from the finished runs on disk
(signals deferred meanwhile), so that what was finished is never lost and a second sweep of
the same spec runs only what is missing.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import multiprocessing
import shutil
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from bullet_swarm import extras
from bullet_swarm.sim import signals
from bullet_swarm.sweep import engine, store
from bullet_swarm.sweep.plan import DEFAULT_MAX_RUNS, Run, plan
from bullet_swarm.sweep.progress import SweepProgress
from bullet_swarm.sweep.spec import SweepSpec, load_spec, spec_from_dict

if TYPE_CHECKING:                    # the sweep extra: imported where a sweep runs
    import pandas as pd

SCRIPT_GUARD = ("bullet_swarm.sweep.run was called by a worker process as it started: a script "
                "that runs a sweep must do it under `if __name__ == \"__main__\":` (worker "
                "processes import the script that started them)")


@dataclasses.dataclass
class SweepResult:
    """What a sweep left: its ``folder``, the ``spec`` and its ``runs`` (plan order), the tidy
    ``table`` and the ``aggregate`` table (pandas DataFrames, also on disk), ``plots`` (the
    files; none without the ``plots`` extra, and then ``plots_skipped`` is the one line
    saying so, :func:`bullet_swarm.extras.plots_skipped`, else None), ``failed`` (run key
    -> one-line error), ``ran`` (runs simulated by this call), ``skipped`` (finished
    before it), ``interrupted`` (the stop signal's name, or None) and ``timings`` (s:
    ``startup`` of the cluster, ``runs`` from the first task submitted to the last result,
    ``shutdown`` of the cluster, ``collect``: table, aggregates and plots, and ``total``)."""

    folder: Path
    spec: SweepSpec
    runs: list[Run]
    table: pd.DataFrame
    aggregate: pd.DataFrame
    plots: list[Path]
    failed: dict[str, str]
    ran: int
    skipped: int
    interrupted: str | None
    timings: dict
    plots_skipped: str | None = None

    @property
    def done(self) -> int:
        """Finished runs, this call's and earlier ones."""
        return int((self.table["status"] == "done").sum()) if len(self.table) else 0

    @property
    def missing(self) -> int:
        """Runs of the spec without a result (not run yet: the sweep was stopped)."""
        return len(self.runs) - self.done - len(self.failed)

    def run_dir(self, key: str) -> Path:
        """The folder of run ``key`` (the table's ``run`` column)."""
        return store.SweepFolder(self.folder).run_dir(key)


def as_spec(spec: SweepSpec | str | Path | Mapping) -> SweepSpec:
    """A spec from a file path, a table or a :class:`SweepSpec`."""
    if isinstance(spec, SweepSpec):
        return spec
    if isinstance(spec, Mapping):
        return spec_from_dict(spec)
    return load_spec(spec)


def run(spec: SweepSpec | str | Path | Mapping, out: str | Path | None = None, *,
        scheduler: str | None = None, workers: int | None = None, video: bool | None = None,
        progress: bool = True, max_runs: int | None = DEFAULT_MAX_RUNS) -> SweepResult:
    """Run a sweep (see :mod:`bullet_swarm.sweep`). ``out``: its folder (default
    ``videos/sweep-<name>``); ``scheduler``: an existing Dask scheduler's address, else an
    embedded cluster of ``workers`` processes (default: one per core); ``video`` overrides
    the spec's; ``max_runs``: the most runs it plans (:data:`.plan.DEFAULT_MAX_RUNS`; None:
    no limit). Raises ScenarioError (bad spec, or too many runs), OutputError (bad folder) or
    EngineError (no cluster) before anything runs; :class:`~bullet_swarm.extras.MissingExtra`
    without the sweep extra."""
    t0 = time.perf_counter()
    if getattr(multiprocessing.current_process(), "_inheriting", False):
        # a script without the guard, re-run by a worker process as it starts (spawn); the
        # flag is the one multiprocessing checks for its own "bootstrapping phase" error
        raise RuntimeError(SCRIPT_GUARD)
    extras.require("sweep", "a sweep")
    spec = as_spec(spec)
    if video is not None:
        spec = dataclasses.replace(spec, video=bool(video))
    if scheduler is not None:
        engine.check_address(scheduler)  # before the folder: a bad address leaves nothing
    engine.check_workers(workers)
    runs = plan(spec, max_runs, progress=progress)
    folder = store.SweepFolder(out if out is not None else store.default_folder(spec.name))
    created = not folder.path.exists()
    try:
        return _run(spec, runs, folder, scheduler, workers, progress, t0)
    except engine.EngineError:
        if created:  # a bad --scheduler leaves nothing behind
            shutil.rmtree(folder.path, ignore_errors=True)
        raise


def _run(spec: SweepSpec, runs: list[Run], folder: store.SweepFolder, scheduler, workers,
         progress: bool, t0: float) -> SweepResult:
    """:func:`run` once the runs and the folder are known."""
    timings = {"startup": 0.0, "runs": 0.0, "shutdown": 0.0, "collect": 0.0}
    with folder.locked(), contextlib.ExitStack() as open_bars:
        folder.check_spec(spec.as_dict())
        folder.prepare(spec.as_dict())
        summaries = {r.key: s for r in runs if (s := folder.finished(r.key)) is not None}
        skipped = len(summaries)
        todo = [r for r in runs if r.key not in summaries]
        for r in todo:
            folder.set_aside(r.key)
        errors: dict[str, str] = {}
        ran: list[str] = []  # keys simulated by this call, filled as they arrive
        interrupted = None
        bars: list[SweepProgress] = []  # the bar, made by _execute once the cluster is there

        def make_bar() -> SweepProgress:
            bars.append(open_bars.enter_context(contextlib.closing(SweepProgress(
                spec.name, len(runs), skipped, enabled=progress))))
            return bars[-1]

        try:
            if todo:
                _execute(todo, spec, folder, scheduler, workers, summaries, errors, ran,
                         make_bar, timings)
        except KeyboardInterrupt as exc:
            interrupted = signals.signal_name(exc)
        t1 = time.perf_counter()
        with signals.deferred():  # a stop signal now must not cut the tables short
            for r in todo:        # what finished while the engine was stopping
                if r.key not in summaries and (s := folder.finished(r.key)) is not None:
                    summaries[r.key] = s
                    was_failed = errors.pop(r.key, None) is not None
                    ran.append(r.key)
                    for bar in bars:  # its last line counts them, as the summary does
                        bar.update(done=1, failed=-int(was_failed))
            open_bars.close()
            result = _write_outputs(spec, runs, folder, summaries, errors)
        timings["collect"] = time.perf_counter() - t1
    timings["total"] = time.perf_counter() - t0
    return SweepResult(folder.path, spec, runs, *result, failed=errors, ran=len(ran),
                       skipped=skipped, interrupted=interrupted, timings=timings,
                       plots_skipped=extras.plots_skipped())


def _execute(todo: list[Run], spec: SweepSpec, folder: store.SweepFolder, scheduler, workers,
             summaries: dict, errors: dict, ran: list, make_bar, timings: dict) -> None:
    """Run the runs on the engine; fills ``summaries``, ``errors`` and ``ran`` (the keys this
    call simulated) as outcomes arrive, so that a stop keeps what came. The bar
    (``make_bar()``) appears once the cluster is there, so that a cluster that cannot be had
    is one line; the caller closes it after adding the runs that finished while the engine
    stopped."""
    from bullet_swarm.sweep.task import run_one

    t0 = time.perf_counter()
    jobs = [{"key": r.key, "scenario": r.scenario, "source": r.source,
             "folder": str(folder.path), "video": spec.video,
             # without the plots extra here the workers (the same install, on one machine)
             # are not asked: the sweep says so once, not each run
             "plots": spec.run_plots and extras.plots_skipped() is None}
            for r in todo]
    unseen = False
    with engine.connect(scheduler, workers) as client:
        bar = make_bar()  # closed by the caller, once it has counted the late runs
        t1 = time.perf_counter()
        timings["startup"] = t1 - t0
        threading.Thread(target=_import_collectors, name="sweep-imports", daemon=True).start()
        for item in engine.execute(client, run_one, jobs, _task_prefix(folder)):
            if isinstance(item, int):
                bar.update(running=item)
                continue
            if item.error is not None:
                errors[item.key] = item.error
                bar.write(f"bullet_swarm: sweep run {item.key} failed: {item.error}")
                bar.update(failed=1)
                continue
            assert item.result is not None  # a task without an error returned its result
            summary = folder.finished(item.key)
            if summary is None:  # written where this machine cannot see it
                summary = item.result["summary"]
                if not unseen:
                    unseen = True
                    bar.write(f"bullet_swarm: warning: the workers' run folders are not "
                              f"visible here ({folder.runs}): give the sweep a folder on a "
                              "filesystem every worker shares (--out)")
            summaries[item.key] = summary
            if not item.result["skipped"]:
                ran.append(item.key)
            bar.update(done=1)
        t2 = time.perf_counter()
        timings["runs"] = t2 - t1
    timings["shutdown"] = time.perf_counter() - t2


def _task_prefix(folder: store.SweepFolder) -> str:
    """The name of this sweep's tasks: the run key is not enough on a shared cluster (see
    :func:`.engine.execute`)."""
    return "bullet_swarm-run-" + hashlib.sha256(str(folder.path).encode()).hexdigest()[:8]


def _import_collectors() -> None:
    """Import what writing the outputs needs (pandas, pyarrow, matplotlib: about 1.5 s) while
    the workers run, rather than after the last run, when the cluster's cores are idle."""
    with contextlib.suppress(Exception):  # the outputs import them again, and say what fails
        import pandas  # noqa: F401
        import pyarrow.parquet  # noqa: F401
        import scipy.special  # noqa: F401
    if extras.plots_skipped() is None:
        with contextlib.suppress(Exception):
            import matplotlib
            matplotlib.use("Agg")
            import matplotlib.pyplot


def _write_outputs(spec: SweepSpec, runs: list[Run], folder: store.SweepFolder,
                   summaries: dict, errors: dict
                   ) -> tuple[pd.DataFrame, pd.DataFrame, list[Path]]:
    """The table, the aggregates and the plots, from the summaries: (table, aggregate,
    plots)."""
    from bullet_swarm.sweep import plots, stats, table

    frame = table.build(runs, summaries, errors)
    table.write(frame, folder.path)
    by = ["scenario", *spec.swept_keys]
    agg = stats.aggregate(frame, by)
    stats.write(agg, by, f"Sweep {spec.name}" + (f": {spec.description}" if spec.description
                                                 else ""), folder.path)
    written: list[Path] = []
    if extras.plots_skipped() is not None:  # an earlier collection's plots are kept
        return frame, agg, written
    x = plots.choose_x(frame, spec.swept_keys, spec.plot_x)
    if x is not None and not agg.empty:
        series = [k for k in by if k != x and (k != "scenario" or len(spec.scenarios) > 1)]
        written = plots.plot(agg, x, series, spec.plot_metrics, folder.path)
    plots.keep_only(folder.path, written)  # an earlier spec's plots go
    return frame, agg, written
