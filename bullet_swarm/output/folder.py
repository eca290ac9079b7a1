"""Writing a run's folder: scenario as run, trajectory log, summary, video and plots.

Owns the file names, the video recorder that watches the loop, and the order of writing: the
scenario first (so even a crashed run says what it was), the video while the run goes, then,
when the loop ends for any reason (Ctrl-C included), the log, the summary and the plots.

The run owns its outputs, whatever happens to the video: a video that fails (its worker or
ffmpeg dies or hangs, the disk fills, the renderer cannot open) never stops or hangs the run,
which still writes ``trajectory.npz`` and ``summary.json``; the summary's ``"video"`` entry
says what became of it (:class:`VideoRecorder`, :class:`~.render.video.VideoStatus`)::

    "video": {"status": "ok" | "partial" | "failed" | "none",
              "reason": null or why it stopped early / is missing,
              "frames": frames in the playable file (0 without one),
              "frames_due": frames the run asked for (one per 1/fps simulated seconds),
              "file": "video.mp4" if that file exists, else null,
              "playable": whether it is a finished MP4,
              "renderer": "egl" | "tiny" | null (the back-end that drew)}

and ``"video_frames"`` repeats ``frames``. A failed video does not change the exit code of
``python -m bullet_swarm.run`` (0 for a finished run, 130 after Ctrl-C): read the status.

The PNG plots need the ``plots`` extra (matplotlib). Without it the rest is written as
always, ``"plots"`` is empty and ``"plots_skipped"`` holds the one line saying so and how to
install them (:func:`bullet_swarm.extras.plots_skipped`), which the command lines print.
"""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path
from typing import TYPE_CHECKING


from bullet_swarm import extras, io
from bullet_swarm import scenario as scenario_mod
from bullet_swarm.method.curves import sample_curve
from bullet_swarm.method.solvers import for_swarm
from bullet_swarm.output.replay.schedule import DUE_TOLERANCE_S
from bullet_swarm.output.video_spec import VideoSpec
from bullet_swarm.sim import signals
from bullet_swarm.sim.loop import SimResult, TickInfo, simulate

if TYPE_CHECKING:
    from bullet_swarm.output.render.video import VideoStatus

SCENARIO_FILE = "scenario.json"
LOG_FILE = "trajectory.npz"
SUMMARY_FILE = "summary.json"
VIDEO_FILE = "video.mp4"


def write_json(path: Path, data) -> None:
    """Write through a temporary file and a rename, so a reader never sees half a file."""
    io.write_json(path, data)


def save_log(path: Path, log: dict) -> None:
    """Save the log's arrays as a compressed npz, through a temporary file and a rename."""
    io.savez_compressed(path, log)


def frame_renderer(sc, world, fleet, colors, **changes):
    """A FrameRenderer of the run of ``sc`` in ``world`` (its video's views, curve and
    camera: :class:`VideoSpec`), ``changes`` overriding the spec's keyword arguments (e.g.
    ``size``): for frames drawn on demand, as a learning environment's ``render()``."""
    from bullet_swarm.output.render import FrameRenderer
    return FrameRenderer(world.client, fleet.body_ids, colors, sample_curve(sc.curve, 0.0),
                         **{**VideoSpec.from_scenario(sc).renderer_kwargs(), **changes})


class VideoRecorder:
    """Renders a frame every 1/fps simulated seconds (the latest tick's state) into an MP4.

    With ``background`` (the default: :attr:`BACKGROUND`) the frames are drawn and encoded by
    a worker process (:mod:`bullet_swarm.output.render.worker`), so that drawing overlaps the
    simulation on a second core; the video is the same. If the worker cannot start, they are
    drawn here, as with ``background=False`` (one line on stderr says why). ``renderer`` and
    ``writer`` are the in-process FrameRenderer and VideoWriter, None with a worker.

    The run owns its outputs, whatever happens to the video: as an observer of the loop
    (:func:`~bullet_swarm.sim.loop.simulate`) neither ``__call__`` nor :meth:`close` raises a
    video error, and neither waits more than some seconds (the worker's and ffmpeg's timeouts,
    :mod:`.render.worker`). When the video fails (the worker or ffmpeg dies or hangs, the disk
    is full, the renderer cannot open) one line on stderr says why, rendering stops, the
    simulation goes on, and :attr:`status` (a :class:`.render.video.VideoStatus`, set by
    :meth:`close`) says what is left: ``"partial"`` when the frames made until then are in a
    finished file (the worker died but ffmpeg finished), ``"failed"`` when there is no playable
    file (ffmpeg died: the file, if any, has no index), ``"none"`` when no frame was due.

    ``renderer = "egl"`` where EGL cannot load: the run goes on without a video, its summary
    says ``"failed"`` and why, and one line on stderr says so before the first tick. It does
    not fall back to TinyRenderer (``"auto"`` does): a video asked for with EGL is drawn with
    EGL or not at all. It does not stop the run either: the video is a by-product of a run
    whose results are the trajectory and the metrics, so a researcher who asked for EGL on a
    machine (or batch node) without it still gets them, is told at once (and can stop it), and
    finds the reason in ``summary.json``.

    :meth:`close` is idempotent, and safe in a ``finally`` after a KeyboardInterrupt: a Ctrl-C
    during it hurries it (the video is cut where it is, and still finished when ffmpeg lives)
    and is raised once, when all is closed; calling ``close()`` again returns at once.
    """

    BACKGROUND = True

    def __init__(self, sc, world, fleet, colors, path: Path, *, background: bool | None = None,
                 spec: VideoSpec | None = None):
        from bullet_swarm.output.render import FrameRenderer, VideoWriter

        v = VideoSpec.from_scenario(sc) if spec is None else spec
        self.path = Path(path)
        self.period_s = 1.0 / v.fps
        self.next_t = 0.0
        self.missed = 0
        """Frames due that were not handed on because the video had stopped or failed."""
        self.error: str | None = None
        """Why the video stopped early; None while it goes on."""
        self.status: VideoStatus | None = None
        self.renderer_name: str | None = None
        curve = sample_curve(sc.curve, 0.0)
        kwargs = v.renderer_kwargs()
        self.renderer = self.writer = self.background = None
        in_process = not (self.BACKGROUND if background is None else background)
        if not in_process:
            from bullet_swarm.output.render.worker import (BackgroundVideo, VideoRendererError,
                                                           VideoWorkerError)
            try:
                self.background = BackgroundVideo(world.client, fleet.body_ids, colors, curve,
                                                  path, v.fps, renderer_kwargs=kwargs)
                self.renderer_name = self.background.renderer_name
            except VideoRendererError as err:       # the same renderer would fail here too
                self._stop(f"{err} (renderer {v.renderer!r}; 'auto' falls back to 'tiny')")
            except VideoWorkerError as err:
                print(f"bullet_swarm: {err}; drawing the video in this process",
                      file=sys.stderr)
                in_process = True
        if in_process:
            try:
                self.renderer = FrameRenderer(world.client, fleet.body_ids, colors, curve,
                                              **kwargs)
                self.renderer_name = self.renderer.backend.name
                self.writer = VideoWriter(path, fps=v.fps)
            except Exception as err:                # noqa: BLE001 - the run goes on
                self._stop(f"the video renderer could not open: {type(err).__name__}: {err} "
                           f"(renderer {v.renderer!r})")

    @property
    def active(self) -> bool:
        """Whether frames are still being made."""
        return self.error is None and self.status is None

    @property
    def frames(self) -> int:
        """Frames due so far (one per 1/fps simulated seconds), drawn or not: those handed on
        (the writer's or the worker's own count) and those missed after the video stopped.
        Counted from the writer's side, not beside it: a stop signal that lands between a
        frame's hand-over and a second counter's update cannot make the file hold more frames
        than were due (a frame cut by the stop is due if it went out, not otherwise)."""
        return self._made() + self.missed

    def __call__(self, info: TickInfo) -> None:
        while self.next_t <= info.t_s + DUE_TOLERANCE_S:
            self.next_t += self.period_s
            if not self.active:
                self.missed += 1
                continue
            try:
                if self.background is not None:
                    self.background.write(info.t_s, info.positions_m,
                                          info.min_horizontal_distance_m, info.particles_m)
                else:                                # in-process: both made at the start
                    assert self.writer is not None and self.renderer is not None
                    self.writer.write(self.renderer.render(
                        info.t_s, info.positions_m, info.min_horizontal_distance_m,
                        info.particles_m))
            except Exception as err:                # noqa: BLE001 - the run goes on
                self.missed += 1                    # a failed write hands nothing on
                self._stop(_reason(err, self.frames - 1))

    def _made(self) -> int:
        """Frames handed on so far (to the worker, or to ffmpeg here)."""
        if self.background is not None:
            return self.background.frames_sent
        return self.writer.frames_written if self.writer is not None else 0

    def close(self) -> None:
        """Finish the video (bounded; see the class's notes) and set :attr:`status`."""
        if self.status is not None:
            return
        from bullet_swarm.output.render.video import sigint_deferred, video_status

        written, failed_before = 0, self.error is not None
        try:
            if self.background is not None:
                try:
                    self.background.close()          # never raises a video error; bounded
                finally:
                    written = self.background.frames_written
                    self.error = self.error or self.background.error
            elif self.writer is not None:
                with sigint_deferred() as sigint:
                    self._close_here(lambda: sigint.count >= 2)
                    written = self.writer.frames_written
        finally:
            self.status = video_status(self.path, written, self.frames, self.error,
                                       self.renderer_name)
            if self.error is not None and not failed_before:    # it failed while closing
                print(f"bullet_swarm: video {self.status.status}: {self.status.reason}",
                      file=sys.stderr)

    # --- internals ------------------------------------------------------------------------

    def _stop(self, reason: str) -> None:
        """The video failed: say so once, make no more frames, finish what can be."""
        if self.error is None:
            self.error = reason
            print(f"bullet_swarm: video stopped: {reason}; the simulation goes on without it",
                  file=sys.stderr)
        if self.writer is not None and self.background is None:
            with contextlib.suppress(Exception):
                from bullet_swarm.output.render.video import sigint_deferred
                with sigint_deferred() as sigint:
                    self._close_here(lambda: sigint.count >= 2)

    def _close_here(self, abort) -> None:
        """Finish the in-process video: ffmpeg writes the index (bounded), the renderer goes."""
        writer = self.writer
        assert writer is not None                   # called only for an in-process video
        try:
            writer.close(abort=abort)
        except Exception as err:                    # noqa: BLE001
            self.error = self.error or _reason(err, writer.frames_written)
        if self.renderer is not None:
            with contextlib.suppress(Exception):
                self.renderer.close()


def _reason(err: Exception, frames: int) -> str:
    """A video error as the reason in the status."""
    from bullet_swarm.output.render.video import VideoEncoderError
    from bullet_swarm.output.render.worker import VideoWorkerError

    if isinstance(err, (VideoEncoderError, VideoWorkerError)):
        return str(err)
    return f"drawing frame {frames + 1} failed: {type(err).__name__}: {err}"


def video_summary(recorder: VideoRecorder | None, enabled: bool = True) -> dict:
    """The ``"video"`` entry of ``summary.json``: :meth:`.VideoStatus.as_dict` of the
    recorder's status, or status ``"none"`` without a recorder (no video was asked for, or
    the run was stopped while its recorder started)."""
    if recorder is None:
        why = ("the run was stopped before its video started" if enabled else
               "no video was asked for (video.enabled is false)")
        return {"status": "none", "reason": why, "frames": 0, "frames_due": 0, "file": None,
                "playable": False, "renderer": None}
    if recorder.status is None:                     # not closed by the loop: close it now
        recorder.close()
    assert recorder.status is not None              # close() always sets it
    return recorder.status.as_dict()


def run_and_save(sc, out_dir: Path, *, progress: bool = True, plots: bool = True,
                 threads: int | None = None, replay: bool = True, gui: bool = False,
                 realtime: bool = False, rerun: Path | str | None = None) -> SimResult:
    """Simulate ``sc`` and write everything into ``out_dir`` (which must exist);
    ``threads`` as for :func:`~bullet_swarm.sim.loop.simulate`. ``replay`` keeps
    ``replay.npz``, what a re-render needs (:mod:`.replay`; off only for measurements).

    ``gui``: watch the run in PyBullet's GUI window (:mod:`.gui`; without a display,
    :class:`~.paths.OutputError` before anything is written);
    ``realtime``: pace the run to the wall clock; ``rerun``: also write a Rerun recording
    to that ``.rrd`` file (:mod:`.rerun_log`; needs the ``viz`` extra)."""
    out_dir = Path(out_dir)
    if gui:
        from bullet_swarm.output.gui import gui_unavailable
        why = gui_unavailable()
        if why is not None:
            from bullet_swarm.output.paths import OutputError
            raise OutputError(why)
    recorders: list[VideoRecorder] = []
    replays: list = []
    reruns: list = []
    curve = sample_curve(sc.curve, 0.0)
    spec = VideoSpec.from_scenario(sc)
    # Last before the run: from here a stop signal lands in simulate, which keeps a summary
    # of what was done (a signal that arrives once scenario.json exists must not lose it).
    write_json(out_dir / SCENARIO_FILE, {"source": sc.source, **scenario_mod.to_dict(sc)})

    def observers(world, fleet, colors):
        watchers: list = []
        if replay:
            from bullet_swarm.output.replay import ReplayRecorder
            replays.append(ReplayRecorder(sc, world, fleet, colors, curve, spec,
                                          spool_dir=out_dir))
            watchers += replays
        if sc.video.enabled:
            recorders.append(VideoRecorder(sc, world, fleet, colors, out_dir / VIDEO_FILE,
                                           spec=spec))
            watchers += recorders
        if rerun is not None:
            from bullet_swarm.output.rerun_log import RerunRecorder
            reruns.append(RerunRecorder(sc, world, fleet, colors, curve, Path(rerun)))
            watchers += reruns
        if gui:
            from bullet_swarm.output.gui import GuiView
            watchers.append(GuiView(world, fleet, colors, curve,
                                    camera_yaw_deg=spec.camera_yaw_deg,
                                    camera_pitch_deg=spec.camera_pitch_deg))
        if realtime:
            from bullet_swarm.output.gui import Pacer
            watchers.append(Pacer())
        return watchers

    try:
        result = simulate(sc, progress=progress, observers=observers, threads=threads)
    except BaseException:
        for recording in replays:               # its spool files: nothing will be saved
            recording.discard()
        raise
    finally:  # stopped before the recording started: no empty file left where it was asked
        if rerun is not None and not reruns and Path(rerun).is_file() and \
                Path(rerun).stat().st_size == 0:
            Path(rerun).unlink()
    result.out_dir = out_dir
    # What was simulated is written whatever arrives now: a stop signal waits (recorded, it
    # sets the exit code), and the summary goes before the plots, which may fail on their own.
    # A write that fails (a full disk, a file-size limit, a folder made read-only) leaves
    # that file absent, never half-written (io.atomic_path), and the others are still tried:
    # the summary's "unwritten" names each with the reason, for the caller to report.
    unwritten: dict[str, str] = {}

    def attempt(name: str, write) -> None:
        try:
            write()
        except OSError as err:
            unwritten[name] = err.strerror or str(err)

    with signals.deferred():
        attempt(LOG_FILE, lambda: save_log(out_dir / LOG_FILE, result.log))
        summary = {"scenario": sc.name, "avoidance": sc.avoidance.method, "model": sc.model,
                   # the solver that ran ("auto" resolved for the swarm's size)
                   "seed": sc.seed, "solver": for_swarm(sc.mpc, sc.agents.count).solver,
                   **result.summary}
        for recording in reruns:
            attempt(Path(rerun).name if rerun is not None else "rerun",
                    lambda recording=recording: recording.finish(result.log))
        if replays:
            from bullet_swarm.output.replay import REPLAY_FILE

            def save_replay() -> None:
                size = replays[0].save(out_dir / REPLAY_FILE)
                summary["replay"] = {"file": REPLAY_FILE, "bytes": size,
                                     "particle_frames": replays[0].particle_frames}
            attempt(REPLAY_FILE, save_replay)
        summary["video"] = video_summary(recorders[0] if recorders else None,
                                         sc.video.enabled)
        summary["video_frames"] = summary["video"]["frames"]
        summary["unwritten"] = unwritten
        result.summary = summary
        attempt(SUMMARY_FILE, lambda: write_json(out_dir / SUMMARY_FILE, summary))
        if plots:
            attempt("plots", lambda: save_plots(sc, result.log, out_dir, summary))
    return result


def unwritten_line(out_dir: Path, summary: dict) -> str | None:
    """One line naming the outputs of a run folder that could not be written and why, or
    None when all were (the command lines print it and exit 1)."""
    failed = summary.get("unwritten") or {}
    if not failed:
        return None
    return (f"bullet_swarm: error: in {out_dir}, not written: "
            + "; ".join(f"{name} ({why})" for name, why in failed.items())
            + " (what was simulated is in the files that were)")


def save_plots(sc, log: dict, out_dir: Path, summary: dict) -> None:
    """The run's PNG plots into ``out_dir`` (none for a log of fewer than two ticks), their
    names added to ``summary`` and ``summary.json`` written again (it was written before
    them, so a plot that fails loses no figure). Without the ``plots`` extra: no plots, and
    the summary's ``"plots_skipped"`` says so in one line naming the pip command."""
    if len(log["t_s"]) < 2:
        return
    skipped = extras.plots_skipped()
    if skipped is not None:
        summary["plots"] = []
        summary["plots_skipped"] = skipped
        write_json(out_dir / SUMMARY_FILE, summary)
        return
    from bullet_swarm.output.plots import plot_run
    written = plot_run(log, sample_curve(sc.curve, 0.0), out_dir, 2 * sc.footprint_radius_m)
    summary["plots"] = [Path(w).name for w in written]
    write_json(out_dir / SUMMARY_FILE, summary)
