"""Generate docs/results.md from sweeps: ``python docs/make_results.py [--seeds 20]``.

For each section below, one sweep (:func:`bullet_swarm.sweep.run`, on the embedded Dask
cluster) runs the avoidance methods (:data:`METHODS`) over seeds 0 .. K-1, videos off. The
seeds are samples of a family, whose ranges the page states: every run's starts carry a
seeded placement error (``agents.jitter_m``, :data:`JITTER_M`), each agent's start phase is
drawn from ± the section's ``spread_rad`` (``agents.s_spread_rad``) and the field speed from
v_r·(1 ± :data:`V_R_SPREAD`) (``field.v_r_spread``); with particles, the seed also draws the
air particles. The page then gets, per section:

* a table: each metric's mean ± the half-width of its 95 % confidence interval over the seeds
  (:func:`bullet_swarm.sweep.stats.describe`), for every method;
* the central claim in counts: in how many runs each method has no vertical overlap at all,
  and the median and interquartile range of its overlap time;
* for the metrics that are zero in many runs or bimodal (:data:`ZERO_HEAVY`): in how many runs
  they are above 0, their median and interquartile range;
* the p95 path error as a ratio to the paper's method (orca2d) with a seeded bootstrap
  interval (:func:`bullet_swarm.sweep.stats.ratio_interval`);
* a per-run CSV, ``docs/results/<section>.csv``, so that every cell can be checked without
  simulating again;
* the distributions, one dot per run (a small PNG);
* one frame per method, from its *median run* (:func:`median_run`, a fixed rule), drawn again
  from that run's replay log at the moment of its closest horizontal approach.

The quadrotor sections are also flown as the hardware flies: beside every method on the
paper's loop (:data:`PAPER_LOOP`), :data:`COMPENSATED_METHODS` run *compensated*
(:data:`COMPENSATED`: the firmware's Mellinger loop fed the MPC's full-state set-points, with
the neighbours' predicted wake fed forward), rows labelled "orca3d, compensated"
(:func:`quadrotor_configs`).

One more sweep varies the height of ``crossing_16``'s crossing with quadrotors and particles
(:data:`HEIGHTS_M`, :data:`HEIGHT_CONFIGS`: every method on both loops, and 3D ORCA without
the particles as the wake-free reference on each loop, each loop's runs as long as
:data:`LOOP_DURATION_S` or the command line gives); its lowest height is also the page's
``crossing_16_quadrotor`` section. Its plot gives p95 path error and worst altitude loss
against the separation, and :func:`goals` checks issue 17's goals on these runs and on
``downwash_pair``'s, then the flight goals (:func:`flight_goals`: the crossing goal, one method
safe and efficient at every separation against the reference on its own loop; the anchors'
factor; the crosswind; no stall; 2D ORCA's guarantee compensated); "not worse" is a
non-inferiority test whose margin (:data:`GOAL_NOT_WORSE_RATIO`, :data:`GOAL_P95_RATIO`) the
page prints before the result, with the other goals' limits.

Numbers come from the runs' summaries; nothing is typed by hand. The discussion at the end is
``docs/results_discussion.md``, copied verbatim. Sweeps resume: running the script again
reuses the finished runs in ``--work``.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
import math
import tempfile
import time
from pathlib import Path

import imageio.v3 as iio
import numpy as np

import bullet_swarm as bs
from bullet_swarm import extras, sweep
from bullet_swarm.sweep import store
from bullet_swarm import report
from bullet_swarm.compare import COLUMNS
from bullet_swarm.config import AvoidanceConfig, MPCConfig, QuadrotorConfig
from bullet_swarm.sweep.stats import (NonInferiority, describe, non_inferiority,
                                      ratio_interval)

DOCS = Path(__file__).resolve().parent
REPO = DOCS.parent
OUT = DOCS / "results"
METHODS = ("orca2d", "orca3d", "none", "wake")
METHOD_KEY = "avoidance.method"
DOWNWASH_KEY = "downwash.enabled"
HEIGHT_KEY = "curve.height_wave_m"
CONTROLLER_KEY = "quadrotor.controller"
FEEDFORWARD_KEY = "mpc.wake_feedforward"
#: The paper's loop: the MPC's accelerations flown by the quadrotor model's own attitude loop,
#: no prediction of the wake (the two keys' defaults, bullet_swarm/config.py).
PAPER_LOOP = {CONTROLLER_KEY: QuadrotorConfig().controller,
              FEEDFORWARD_KEY: MPCConfig().wake_feedforward}
#: Flown as the hardware flies: the MPC's plan sent as full-state set-points to the firmware's
#: Mellinger loop (integral action), with the neighbours' predicted wake fed forward, and the
#: head-on priority that ends a stacked standstill (orca3d and wake; orca2d never stacks:
#: docs/method.md §3.6) — scenarios/crossing_16_compensated.toml's settings.
HEAD_ON_KEY = "avoidance.head_on"
COMPENSATED = {CONTROLLER_KEY: "mellinger", FEEDFORWARD_KEY: True, HEAD_ON_KEY: "priority"}
#: The same firmware loop without the feed-forward: the wake-free reference's (no particles,
#: nothing to predict).
MELLINGER_LOOP = {CONTROLLER_KEY: "mellinger", FEEDFORWARD_KEY: False}
#: The methods that also fly compensated in the quadrotor sections, and their rows' label.
COMPENSATED_METHODS = ("orca2d", "orca3d", "wake")
COMPENSATED_LABEL = "{}, compensated"
#: The values of the loop's keys in a sweep run before they were swept (its table lacks the
#: columns; ``--reuse`` of such a sweep): the scenarios' defaults.
UNSWEPT = PAPER_LOOP | {HEAD_ON_KEY: AvoidanceConfig().head_on}
#: Start placement error (std. dev., m) of every run: a few millimetres, far inside the
#: spacing of the starts, is enough to make point-mass runs differ from seed to seed.
JITTER_M = 0.003
#: The field speed's range: each seed draws v_r·(1 + u), u uniform in ± this (a 0.1 m/s field
#: flies 0.09-0.11 m/s), so that a claim covers runs at more than one speed.
V_R_SPREAD = 0.1
#: The crossing's start-phase range (rad, ± per agent; agents.s_spread_rad): see
#: Section.spread_rad (the limit is 0.05 at every height of the sweep).
CROSSING_SPREAD_RAD = 0.04
#: Metrics that are zero in many runs or bimodal: the page gives how many runs are above 0
#: (and, for the altitude losses, above the goals' 2 cm: a whole-run loss is a few mm in any
#: run, the tracking's own), their median and interquartile range beside the mean ± CI.
ZERO_HEAVY = ("vertical_overlap_time_s", "downwash_impulse_total_Ns",
              "downwash_altitude_loss_max_m", "altitude_loss_run_max_m",
              "progress_stall_max_s")
#: The ratio the sections give with its bootstrap interval: this metric of each method over
#: the first configuration's (orca2d, the paper's method).
RATIO_METRIC = "path_error_p95_m"
#: crossing_16's height wave (m) in the height sweep; the branches cross 2x this apart.
HEIGHTS_M = (0.3, 0.5, 0.75, 1.0)
#: The height sweep's runs: crossing_16 as quadrotors with particles (issue 17's 60 s).
HEIGHT_SET = {"model": "quadrotor", "duration_s": 60.0}
#: The distributions drawn for every section (summary key, axis label, scale).
SPREAD_METRICS = (("vertical_overlap_time_s", "vertical-overlap time (s)", 1.0),
                  ("wake_band_time_s", "time in a wake band (s)", 1.0),
                  ("min_horizontal_distance_m", "min horizontal distance (m)", 1.0),
                  ("path_error_p95_m", "path error p95 (cm)", 100.0))
#: The height sweep's plot and table (summary key, label, scale, format).
HEIGHT_METRICS = (("path_error_p95_m", "path error p95 (cm)", 100.0, "{:.1f}"),
                  ("downwash_altitude_loss_max_m", "worst altitude loss (cm)", 100.0, "{:.1f}"),
                  ("altitude_loss_run_max_m", "worst drop below the curve, whole run (cm)",
                   100.0, "{:.1f}"),
                  ("downwash_impulse_total_Ns", "downwash impulse received (mN·s)", 1e3,
                   "{:.1f}"),
                  ("wake_band_time_s", "time in a wake band (s)", 1.0, "{:.1f}"),
                  ("stalled_agents", "agents stalled > 10 s", 1.0, "{:.1f}"),
                  ("progress_stall_max_s", "longest stall along the curve (s)", 1.0,
                   "{:.1f}"))
#: Issue 17's goals (docs/results.md, "Issue 17's goals"): wake's worst altitude loss at every
#: separation (m), its p95 path error at the largest against orca3d without particles (ratio).
#: The crossing goal (:func:`crossing_goal`) asks the same two of one method at every separation.
GOAL_ALTITUDE_LOSS_M = 0.02
GOAL_P95_RATIO = 1.5
#: The margin of "not worse than orca2d" (issue 17's goal 1), fixed before the runs: wake's
#: mean p95 path error at most 10 % above orca2d's, i.e. the 95 % bootstrap interval of the
#: ratio of the means below 1.10 (a non-inferiority test, not "the difference's interval
#: reaches zero", which a noisier sample passes more easily).
GOAL_NOT_WORSE_RATIO = 1.10
#: The flight goals (:func:`flight_goals`). No deadlock: no drone's longest stall along the
#: curve (``progress_stall_max_s``) above this (s) in any run.
GOAL_STALL_S = 10.0
#: The anchors' factor: orca3d compensated loses at least this many times less altitude than
#: orca3d on the paper's loop, at the crossing ANCHOR_HEIGHT_M (height wave, m: 1 m apart);
#: met when the 95 % bootstrap interval of the ratio of the medians (compensated over paper's
#: loop) lies below 1 / this.
GOAL_ANCHOR_FACTOR = 4.0
ANCHOR_HEIGHT_M = 0.5
#: The configuration the packaged scenario ships (scenarios/crossing_16_compensated.toml:
#: 3D ORCA, compensated), whose runs the wind and no-deadlock goals are judged on (the
#: page also names every other configuration that meets them).
SHIPPED_METHOD = COMPENSATED_LABEL.format("orca3d")
#: The wind goal: in CROSSWIND, SHIPPED_METHOD loses <= GOAL_ALTITUDE_LOSS_M in its
#: worst run, and receives no more downwash impulse than orca2d on the paper's loop in still
#: air (non-inferiority at GOAL_NOT_WORSE_RATIO on the ratio of the means). windy_pair's
#: still-air twin is downwash_pair: the same scenario key for key but [wind].
CROSSWIND = "windy_pair_crosswind"
STILL_TWIN = "downwash_pair"
#: The sections whose compensated runs also fly their twin without particles
#: (bullet_swarm/sim/twin.py): the wind goal's altitude loss is the push's cost against it
#: (:data:`PUSH_KEY`), the episode loss against the curve beside it.
TWINNED = (CROSSWIND, STILL_TWIN)
PUSH_KEY = "push_altitude_loss_max_m"
#: The twin's figures kept in each run's folder, so that a resumed regeneration flies no twin
#: twice.
PUSH_FILE = "push_cost.json"
#: Counted per configuration in the zero-heavy table: runs above these (the goals' limits).
COUNTED_ABOVE = {"downwash_altitude_loss_max_m": GOAL_ALTITUDE_LOSS_M,
                 "altitude_loss_run_max_m": GOAL_ALTITUDE_LOSS_M,
                 "progress_stall_max_s": GOAL_STALL_S}
FRAME_SIZE = (576, 216)  # px: both views, side by side
#: The frames' palette: 128 colours keep the agents' colours apart (64 merge some), ~50 kB.
FRAME_COLOURS = 128
PLOT_DPI = 80


@dataclass(frozen=True)
class Config:
    """One row of a section: a label and the swept values that select its runs."""

    label: str
    where: dict

    def rows(self, table):
        mask = np.ones(len(table), dtype=bool)
        for key, value in self.where.items():
            if key in table:
                mask &= (swept_column(table, key) == value).to_numpy(dtype=bool,
                                                                    na_value=False)
            elif UNSWEPT.get(key) != value:  # a sweep run before the key was swept
                mask[:] = False
        return table[mask]

    @property
    def controller(self) -> str:
        """The flight controller of the configuration's runs (``quadrotor.controller``)."""
        return self.where.get(CONTROLLER_KEY, PAPER_LOOP[CONTROLLER_KEY])


def swept_column(table, key: str):
    """A swept key's column, with the default where a run's scenario left the key out (a
    run's ``scenario.json`` omits a section at its defaults, e.g. ``[quadrotor]`` on the
    paper's loop, so its table cell is empty)."""
    column = table[key]
    return column.fillna(UNSWEPT[key]) if key in UNSWEPT else column


def method_configs(methods=METHODS) -> tuple[Config, ...]:
    return tuple(Config(m, {METHOD_KEY: m}) for m in methods)


def quadrotor_configs(fixed: dict | None = None) -> tuple[Config, ...]:
    """A quadrotor section's rows: every method on the paper's loop, then
    :data:`COMPENSATED_METHODS` flown compensated (``fixed``: more keys every row has)."""
    fixed = fixed or {}
    return (tuple(Config(m, {METHOD_KEY: m} | fixed | PAPER_LOOP) for m in METHODS)
            + tuple(Config(COMPENSATED_LABEL.format(m), {METHOD_KEY: m} | fixed | COMPENSATED)
                    for m in COMPENSATED_METHODS))


#: The height sweep's configurations: every method with particles on both loops, and 3D ORCA
#: without them (the wake-free reference) on each loop.
REFERENCE = Config("orca3d, no particles", {METHOD_KEY: "orca3d", DOWNWASH_KEY: False}
                   | PAPER_LOOP)
REFERENCE_MELLINGER = Config("orca3d, no particles, Mellinger loop",
                             {METHOD_KEY: "orca3d", DOWNWASH_KEY: False} | MELLINGER_LOOP)
REFERENCES = (REFERENCE, REFERENCE_MELLINGER)
_HEIGHT_QUAD = quadrotor_configs({DOWNWASH_KEY: True})
HEIGHT_CONFIGS = (*_HEIGHT_QUAD[:len(METHODS)], REFERENCE, *_HEIGHT_QUAD[len(METHODS):],
                  REFERENCE_MELLINGER)
#: The columns of the page's summary table (configuration labels).
PAGE_COLUMNS = METHODS + tuple(COMPENSATED_LABEL.format(m) for m in COMPENSATED_METHODS)


def reference_of(config: Config) -> Config:
    """The wake-free reference flown by the same controller as ``config``."""
    return next(r for r in REFERENCES if r.controller == config.controller)


def config_named(configs, label: str) -> Config:
    return next(c for c in configs if c.label == label)
#: The check of goals (1) and (2) at issue 17's run length when the height sweep is shorter:
#: the two ends of the sweep, the three configurations the goals compare.
CHECK_HEIGHTS_M = (HEIGHTS_M[0], HEIGHTS_M[-1])
CHECK_CONFIGS = (HEIGHT_CONFIGS[0], HEIGHT_CONFIGS[METHODS.index("wake")], REFERENCE)
#: The height sweep's run length (s) per controller when the command line gives none: the
#: paper's loop at issue 17's (HEIGHT_SET), the firmware loop as bench/crossing_flight.py
#: measured it.
LOOP_DURATION_S = {"paper": HEIGHT_SET["duration_s"], "mellinger": 30.0}


@dataclass(frozen=True)
class Section:
    """A section of the page: a heading (also its sweep's folder), a base scenario, what it
    shows, the overrides its runs get beyond the jitter, and its rows."""

    name: str
    scenario: str
    what: str
    set: dict = field(default_factory=dict)
    configs: tuple[Config, ...] = method_configs()
    #: ± each agent's start phase (rad, agents.s_spread_rad): below the largest of 0.01, 0.02,
    #: 0.03, 0.05, 0.1, 0.15, 0.2, 0.3 with which no seed of 0-19 starts two agents closer
    #: than their ORCA radii allow (the paper's scenarios place their starts near that limit;
    #: 0: the 1024 agents' starts are 6 mrad apart).
    spread_rad: float = 0.0


SECTIONS = [
    Section("paper_motion_8", "paper_motion_8",
            "The paper's motion simulation: 8 point-mass agents, one direction.",
            spread_rad=0.02),
    Section("paper_physics_4", "paper_physics_4",
            "The paper's physics simulation: 4 quadrotors, two pairs in opposite directions, "
            "air-particle downwash.", configs=quadrotor_configs(), spread_rad=0.05),
    Section("downwash_pair", "downwash_pair",
            "The paper's real-world demonstration: 2 quadrotors head-on where the curve is "
            "vertical, with downwash.", configs=quadrotor_configs(), spread_rad=0.015),
    Section("crossing_16", "crossing_16",
            "Ours: 16 point-mass agents on a figure-eight whose branches cross 0.6 m apart in "
            "height (no particles: point masses have no rotors).",
            spread_rad=CROSSING_SPREAD_RAD),
    Section("crossing_16_quadrotor", "crossing_16",
            "crossing_16 as Crazyflie quadrotors with air-particle downwash (the height "
            "sweep's lowest crossing, 0.6 m apart), with 3D ORCA without the particles as the "
            "wake-free reference.", set=HEIGHT_SET | {HEIGHT_KEY: HEIGHTS_M[0]},
            configs=HEIGHT_CONFIGS, spread_rad=CROSSING_SPREAD_RAD),
    Section("faults_8", "faults_8",
            "An imperfect world: paper_motion_8 as quadrotors with particles, 1 cm sensing "
            "noise, messages with 100 ms latency and 20 % loss, one drone turning "
            "non-cooperative at 10 s and one losing a rotor at 30 s (its fall is reported "
            "apart: a crashed drone leaves the overlap metric).", spread_rad=0.02),
    Section("windy_pair", "windy_pair",
            "downwash_pair in a light wind (0.2 m/s along +x, in the curve's plane, from the "
            "upper drone towards the lower one, with light Dryden turbulence): the wake drifts "
            "downwind, onto the drone 2D ORCA keeps 0.3 m away.", configs=quadrotor_configs(),
            spread_rad=0.015),
    Section(CROSSWIND, "windy_pair",
            "windy_pair in a 1 m/s crosswind: the mean wind along +y, across the curve's "
            "plane (x-z), with the scenario's Dryden turbulence at W20 = the mean wind's "
            "speed (σ_u ≈ 0.2 m/s at 1.5 m). The wake drifts about 0.4 m sideways over 1.5 m "
            "of fall, and the drag pushes both drones off the curve: the paper's loop has no "
            "integral action against it, the firmware loop has.",
            set={"wind.mean_mps": [0.0, 1.0, 0.0], "wind.turbulence_w20_mps": 1.0},
            configs=quadrotor_configs(), spread_rad=0.015),
    Section("mixed_6", "mixed_6",
            "Mixed airframes: two 250 g quadrotors and four Crazyflies on crossing_16's "
            "figure-eight, each with its own ORCA radius and wake.",
            configs=quadrotor_configs(), spread_rad=0.1),
    Section("swarm_1024", "swarm_1024",
            "1024 point-mass agents on a three-loop coil whose loops cross one above another, "
            "blocks of 128 in alternating directions (no particles)."),
]
HEIGHT_SWEEP = "crossing_16_height"
CHECK_SWEEP = "crossing_16_height_full"
#: Written beside a sweep's table when this script ran it: its wall time (s), runs simulated.
WALL_FILE = "make_results_wall.json"


def median_run(runs):
    """The representative run of one configuration: its runs ordered by vertical-overlap
    time, then p95 path error, then seed; the middle one (the lower of the two middle ones
    for an even count). ``runs`` is that configuration's rows of the sweep table."""
    ordered = runs.sort_values(["vertical_overlap_time_s", "path_error_p95_m", "seed"],
                               kind="mergesort")
    return ordered.iloc[(len(ordered) - 1) // 2]


def values(rows, key: str) -> np.ndarray:
    """A metric's finite values over some runs (none where the runs lack the metric)."""
    if key not in rows:
        return np.zeros(0)
    v = rows[key].to_numpy(float)
    return v[np.isfinite(v)]


def cell(rows, key: str, scale: float, fmt: str) -> str:
    """mean ± CI half-width over the runs, scaled ("-" where no run has the metric)."""
    st = describe(values(rows, key).tolist())
    if not st["n"]:
        return "-"
    fmt = "{:.1f}" if fmt == "{:d}" else fmt           # a mean of counts is not an integer
    mean = st["mean"] * scale
    if not np.isfinite(st["ci95_high"]):
        return fmt.format(mean)
    return f"{fmt.format(mean)} ± {fmt.format((st['ci95_high'] - st['ci95_low']) * scale / 2)}"


def overlap_counts(rows) -> tuple[int, int, float, float, float, float]:
    """(runs with overlap, runs, median, first quartile, third quartile and maximum of the
    overlap time over the runs)."""
    t = rows["vertical_overlap_time_s"].to_numpy(float)
    q1, med, q3 = np.percentile(t, [25, 50, 75])
    return int((t > 0).sum()), len(t), float(med), float(q1), float(q3), float(t.max())


def claim(table, configs) -> str:
    """The central claim in counts, with the median and IQR of the overlap time."""
    lines = []
    for c in configs:
        k, n, med, q1, q3, top = overlap_counts(c.rows(table))
        lines.append(f"- **{c.label}**: some vertical overlap in {k} of {n} runs, none in "
                     f"{n - k} of {n}; overlap time median {med:.2f} s, interquartile range "
                     f"{q1:.2f}–{q3:.2f} s, maximum {top:.2f} s.")
    return "\n".join(lines)


def claim_row(name: str, table, configs) -> str:
    """The page's summary table: one section's overlap counts for every method."""
    cells = {}
    for c in configs:
        k, n, med, q1, q3, top = overlap_counts(c.rows(table))
        cells[c.label] = (f"{k} of {n}" + (f"; {med:.1f} s ({q1:.1f}–{q3:.1f}), max {top:.1f} s"
                                           if k else ""))
    return f"| {name} | " + " | ".join(cells.get(m, "—") for m in PAGE_COLUMNS) + " |"


def counts_table(table, configs) -> list[str]:
    """The zero-heavy metrics (:data:`ZERO_HEAVY`) per configuration: in how many runs each is
    above 0, and its median (interquartile range) over all the runs."""
    metrics = [report.metric(k) for k in ZERO_HEAVY]
    lines = ["| method | " + " | ".join(f"{m.label}: runs > 0; median (IQR), {m.unit}"
                                        for m in metrics) + " |",
             "|---|" + "---|" * len(metrics)]
    for c in configs:
        rows = c.rows(table)
        cells = []
        for m in metrics:
            st = describe(values(rows, m.key).tolist())
            if not st["n"]:
                cells.append("-")
                continue
            f = "{:.1f}" if m.fmt == "{:d}" else m.fmt
            med, q1, q3 = (f.format(st[k] * m.scale) for k in ("median", "q1", "q3"))
            above = ""
            if m.key in COUNTED_ABOVE:
                limit = COUNTED_ABOVE[m.key]
                big = int((values(rows, m.key) > limit).sum())
                above = f" ({big} > {limit * m.scale:g} {m.unit})"
            cells.append(f"{st['positive']} of {st['n']}{above}; {med} ({q1}–{q3})")
        lines.append(f"| {c.label} | " + " | ".join(cells) + " |")
    return lines + [""]


def ratio_cell(a: np.ndarray, b: np.ndarray) -> str:
    """Ratio of the means a / b and of the medians, each with its 95 % bootstrap interval."""
    if len(a) < 2 or len(b) < 2:
        return "-"
    out = []
    for statistic in ("mean", "median"):
        r, lo, hi = ratio_interval(a, b, statistic)
        out.append("-" if not np.isfinite(r) else f"{r:.2f} ({lo:.2f}–{hi:.2f})")
    return " | ".join(out)


def ratio_table(table, configs, ref: Config, key: str = RATIO_METRIC) -> list[str]:
    """Each configuration's ``key`` over ``ref``'s: the ratio of the means and of the medians,
    each with its seeded 95 % bootstrap interval (not the ends of two CIs put together)."""
    label = report.metric(key).label
    lines = [f"{label}, each method's over {ref.label}'s: ratio of the means and of the "
             "medians, each with its 95 % bootstrap interval (9999 resamples of each "
             "method's runs, seeded):", "",
             "| method | ratio of means (95 % CI) | ratio of medians (95 % CI) |",
             "|---|---|---|"]
    b = values(ref.rows(table), key)
    for c in configs:
        if c is not ref:
            lines.append(f"| {c.label} | {ratio_cell(values(c.rows(table), key), b)} |")
    return lines + [""]


#: Identity columns of the per-run CSVs (those a table has), before the metrics.
CSV_ID = ("run", "seed", METHOD_KEY, CONTROLLER_KEY, FEEDFORWARD_KEY, DOWNWASH_KEY, HEIGHT_KEY,
          "duration_s")


def write_csv(table, speeds: dict, csv: Path) -> None:
    """The runs of a section, one row each: run key, seed, the swept values, the field speed
    the seed drew, then every reported number the runs have (SI units, as in summary.json)."""
    ids = [c for c in CSV_ID if c in table]
    metrics = [k for k in (*report.METRICS, PUSH_KEY) if k in table and k not in ids]
    out = table[ids].copy()
    for key in ids:
        out[key] = swept_column(out, key)
    out.insert(2, "field_speed_mps", [speeds.get(r, math.nan) for r in table["run"]])
    out = out.join(table[metrics])
    out.to_csv(csv, index=False, float_format="%.6g")


def spread_plot(table, name: str, configs, png: Path) -> None:
    """One dot per run, per configuration, for each of :data:`SPREAD_METRICS`; the mean and
    its 95 % CI as a bar."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(SPREAD_METRICS), figsize=(11, 2.9), dpi=PLOT_DPI)
    rng = np.random.default_rng(0)  # the dots' horizontal scatter, for legibility only
    labels = [c.label.replace(", compensated", ", comp.").replace(", ", "\n")
              for c in configs]
    for ax, (key, label, scale) in zip(axes, SPREAD_METRICS):
        for i, c in enumerate(configs):
            y = values(c.rows(table), key) * scale
            if not len(y):
                continue
            ax.scatter(i + rng.uniform(-0.15, 0.15, len(y)), y, s=9, alpha=0.6,
                       color=f"C{i % 10}")       # one colour per configuration in every panel
            st = describe(y.tolist())
            if st["n"] > 1:
                ax.errorbar(i + 0.3, st["mean"], yerr=st["mean"] - st["ci95_low"],
                            fmt="_", color="k", capsize=3)
        ax.set_xticks(range(len(configs)), labels, rotation=40 if len(configs) > 4 else 0,
                      ha="right" if len(configs) > 4 else "center")
        ax.set_title(label, fontsize=9)
        ax.tick_params(labelsize=7)
    fig.suptitle(f"{name}: one dot per seed; black: mean and 95 % CI", fontsize=9)
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)
    small_png(png)


def small_png(png: Path, colours: int = 256) -> None:
    """Rewrite a PNG with a palette of ``colours`` (a few times smaller, the same picture)."""
    from PIL import Image

    with Image.open(png) as im:
        im = im.convert("RGB").quantize(colours)
    im.save(png, optimize=True)


def frame_png(run_dir: Path, t_s: float, png: Path) -> None:
    """The frame at ``t_s`` of a run, drawn again from its replay log at :data:`FRAME_SIZE`."""
    with tempfile.TemporaryDirectory() as tmp:
        video = bs.rerender(run_dir, size=FRAME_SIZE, start_s=max(0.0, t_s - 0.5),
                            end_s=t_s + 0.5, out=Path(tmp) / "frame.mp4", jobs=1)
        frames = list(iio.imiter(video))
    iio.imwrite(png, frames[len(frames) // 2])
    small_png(png, FRAME_COLOURS)


@dataclass
class FinishedSweep:
    """A sweep finished earlier, read back from its folder (``--reuse``): the two things
    :func:`section` takes from a :class:`bullet_swarm.sweep.SweepResult`."""

    folder: Path
    table: object

    @classmethod
    def read(cls, folder: Path) -> "FinishedSweep | None":
        """The sweep in ``folder`` if every run of it finished, else None."""
        if not (folder / "runs.parquet").is_file():
            return None
        table = sweep.read_table(folder)
        if len(table) == 0 or (table["status"] != "done").any():
            return None
        return cls(folder, table)

    def run_dir(self, key: str) -> Path:
        return store.SweepFolder(self.folder).run_dir(key)

    def speeds(self) -> dict:
        """Each done run's field speed (m/s) from its own ``scenario.json``, by run key: the
        runs of a reused sweep keep the keys they were made with, which this code's plan
        need not give them."""
        return {key: run_scenario(self.run_dir(key)).field_speed_mps
                for key, status in zip(self.table["run"], self.table["status"])
                if status == "done"}

    def resummarise(self) -> int:
        """Recompute every done run's :data:`RESUMMARISED` metrics with this code's
        definitions (bullet_swarm/sim/metrics.py) from its ``trajectory.npz`` and its
        ``scenario.json``, write them into its ``summary.json`` and into the table the page
        reads (``--resummarise``: runs simulated before a metric's definition changed).
        The number of runs whose figures changed."""
        changed = 0
        for row, key in enumerate(self.table["run"]):
            if self.table["status"].iloc[row] != "done":
                continue
            run = self.run_dir(key)
            summary = json.loads((run / store.SUMMARY_FILE).read_text())
            new = altitude_metrics(run)
            if any(summary.get(k) != v for k, v in new.items()):
                changed += 1
                summary.update(new)
                (run / store.SUMMARY_FILE).write_text(json.dumps(summary, indent=2))
            for k, v in new.items():  # a column the runs lacked is added
                self.table.loc[self.table.index[row], k] = (
                    json.dumps(v) if isinstance(v, list) else v)
        return changed


#: The summary keys ``--resummarise`` recomputes from a saved run: the altitude losses, whose
#: reference became the drone's own branch of the curve (bullet_swarm/sim/metrics.py
#: ``reference_height_m``), and the stall along the curve, which runs made before it existed
#: lack; the rest of a summary is as the run wrote it.
RESUMMARISED = ("altitude_loss_run_max_m", "altitude_loss_run_per_drone_m",
                "downwash_altitude_loss_max_m", "downwash_altitude_loss_per_drone_m",
                "progress_stall_max_s")


#: The sections of a run's ``scenario.json`` that :func:`run_scenario` reads back: those the
#: re-summarised metrics use (the seed and field for the drawn speed, the control period, the
#: faults) and those they need to parse. Not the rest, so that a run made before another
#: section's keys moved (``[avoidance]``'s wake keys) still reads.
RUN_SCENARIO_KEYS = ("name", "seed", "duration_s", "model", "physics_hz", "curve", "agents",
                     "field", "mpc", "faults")


def run_scenario(run: Path):
    """The scenario a run folder's ``scenario.json`` holds, its :data:`RUN_SCENARIO_KEYS`
    sections (the others at their defaults)."""
    from bullet_swarm.scenario import from_dict
    table = json.loads((run / "scenario.json").read_text())
    return from_dict({k: table[k] for k in RUN_SCENARIO_KEYS if k in table})


def altitude_metrics(run: Path) -> dict:
    """A saved run's :data:`RESUMMARISED` metrics, computed again by
    ``bullet_swarm.sim.metrics.summarise`` from its log (``trajectory.npz``) with its
    scenario's control period, field speed and crash rule (a scenario with faults leaves
    crashed drones out, as the run loop does); the keys the run has no figure for are left
    out."""
    from bullet_swarm.sim import metrics
    scenario = run_scenario(run)
    with np.load(run / "trajectory.npz") as npz:
        log = {k: npz[k] for k in npz.files}
    out = metrics.summarise(log, 0.0, scenario.mpc.T_s, exclude_crashed=bool(scenario.faults),
                            reference_speed_mps=scenario.field_speed_mps)
    return {k: out[k] for k in RESUMMARISED if k in out}


def section(sec: Section, result, speeds: dict, seeds_note: str = "") -> tuple[str, str]:
    """A section of the page and its row of the summary table; its runs go to
    ``docs/results/<name>.csv``."""
    table = result.table
    table = table[table["status"] == "done"]
    if HEIGHT_KEY in table and HEIGHT_KEY in sec.set:
        table = table[table[HEIGHT_KEY] == sec.set[HEIGHT_KEY]]
    # a configuration with no runs (a --reuse'd sweep made before it existed) has no row
    name, configs = sec.name, tuple(c for c in sec.configs if len(c.rows(table)))
    write_csv(table, speeds, OUT / f"{name}.csv")
    header = ["avoidance", "runs"] + [c[1] for c in COLUMNS]
    lines = [f"## {name}", "", sec.what, ""]
    first = table.iloc[0]
    lines += [f"Model: {first['model']}, {int(first['agents'])} agents, "
              f"{run_lengths(table, configs)} simulated; seeds 0–{int(table['seed'].max())}, "
              f"each a sample of the family: {family(sec.spread_rad)}.{seeds_note} Every run: "
              f"[{name}.csv]({OUT.name}/{name}.csv). Each cell: mean ± half-width of the 95 % "
              "confidence interval over the seeds.", "",
              "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for c in configs:
        rows = c.rows(table)
        lines.append("| " + " | ".join([c.label, str(len(rows))] + [cell(rows, k, s, f)
                                                                   for k, _, s, f in COLUMNS])
                     + " |")
    lines += ["", claim(table, configs), "",
              "Metrics that are zero in many runs or bimodal:", ""]
    lines += counts_table(table, configs)
    lines += ratio_table(table, configs, configs[0])
    lines += [f"![{name}: distributions over the seeds]({OUT.name}/{name}_spread.png)", "",
              "Frames from each method's median run (ordered by vertical-overlap time, then "
              "p95 path error, then seed), at its closest horizontal approach:", ""]
    for c in configs:
        rep = median_run(c.rows(table))
        t_s = float(rep["min_horizontal_distance_at_s"])
        slug = c.label.replace(", ", "_").replace(" ", "_")
        png = OUT / f"{name}_{slug}.png"
        frame_png(result.run_dir(rep["run"]), t_s, png)
        lines.append(f"![{name} {c.label}, seed {int(rep['seed'])}, t = {t_s:.1f} s]"
                     f"({OUT.name}/{png.name})")
        lines.append("")
        lines.append(f"*{c.label}, seed {int(rep['seed'])}, t = {t_s:.1f} s: vertical overlap "
                     f"{rep['vertical_overlap_time_s']:.2f} s, min horizontal distance "
                     f"{rep['min_horizontal_distance_m']:.3f} m.*")
        lines.append("")
    spread_plot(table, name, configs, OUT / f"{name}_spread.png")
    return "\n".join(lines), claim_row(name, table, configs)


def family(spread_rad: float) -> str:
    """The ranges the seeds draw from, in words."""
    v = 0.1  # every packaged section's v_r_mps (the CSVs give each run's drawn speed)
    return (f"starts placed with a {1e3 * JITTER_M:.0f} mm seeded error, "
            + (f"each agent's start phase within ±{spread_rad:g} rad, " if spread_rad else
               "start phases as the scenario gives them, ")
            + f"the field speed within v_r·(1 ± {V_R_SPREAD:g}), {v * (1 - V_R_SPREAD):.2f}–"
            f"{v * (1 + V_R_SPREAD):.2f} m/s")


def run_lengths(table, configs) -> str:
    """The simulated time of a section's runs in words: one length, or one per flight loop
    (the height sweep runs each loop as long as it needs)."""
    by_loop = {}
    for c in configs:
        for d in values(c.rows(table), "duration_s"):
            by_loop.setdefault(c.controller, set()).add(float(d))
    every = set().union(*by_loop.values()) if by_loop else set()
    if len(every) <= 1:
        return f"{next(iter(every), math.nan):.0f} s"
    names = {"paper": "the paper's loop", "mellinger": "the Mellinger loop"}
    return ", ".join(f"{'/'.join(f'{d:.0f}' for d in sorted(ds))} s on "
                     f"{names.get(loop, loop)}" for loop, ds in by_loop.items())


def separation_m(height_wave_m: float) -> float:
    """The vertical distance (m) between the figure-eight's branches where they cross."""
    return 2.0 * height_wave_m


def height_plot(table, png: Path) -> None:
    """:data:`HEIGHT_METRICS`' first two (and the impulse) against the separation, every
    configuration's mean with its 95 % CI as a band."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics = HEIGHT_METRICS[:3]
    fig, axes = plt.subplots(1, len(metrics), figsize=(11, 3.3), dpi=PLOT_DPI)
    x = np.array([separation_m(h) for h in HEIGHTS_M])
    for ax, (key, label, scale, _) in zip(axes, metrics):
        for i, c in enumerate(HEIGHT_CONFIGS):
            st = [describe(values(c.rows(table[table[HEIGHT_KEY] == h]), key).tolist())
                  for h in HEIGHTS_M]
            mean = np.array([s["mean"] for s in st]) * scale
            if not np.isfinite(mean).any():
                continue
            low = np.array([s["ci95_low"] for s in st]) * scale
            high = np.array([s["ci95_high"] for s in st]) * scale
            # one colour per configuration in every panel: a panel that skips one (the
            # reference has no downwash loss) must not shift the others' colours
            color = f"C{i % 10}"
            ax.plot(x, mean, marker="o", ms=3, label=c.label, color=color,
                    ls="--" if c in REFERENCES else "-")
            ax.fill_between(x, low, high, color=color, alpha=0.2, lw=0)
        if key == "downwash_altitude_loss_max_m":
            ax.axhline(GOAL_ALTITUDE_LOSS_M * scale, color="k", lw=0.8, ls=":")
        ax.set_xlabel("separation at the crossing (m)", fontsize=8)
        ax.set_title(label, fontsize=9)
        ax.set_yscale("symlog", linthresh=1.0)
        ax.set_ylim(bottom=0.0)
        ax.tick_params(labelsize=7)
        ax.set_xticks(x)
    axes[0].legend(fontsize=7)
    fig.suptitle("crossing_16, quadrotors: mean over the seeds, band: 95 % CI (symlog "
                 "axes; dotted: the 2 cm goal)", fontsize=9)
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)
    small_png(png)


def height_section(result, speeds: dict) -> str:
    """The height sweep: its plot, one table per metric (configurations x separations), the
    zero-heavy metrics' counts and the p95 path error over the wake-free reference's, with
    bootstrap intervals; its runs go to ``docs/results/<sweep>.csv``."""
    table = result.table
    table = table[table["status"] == "done"]
    write_csv(table, speeds, OUT / f"{HEIGHT_SWEEP}.csv")
    n = sorted({len(c.rows(table[table[HEIGHT_KEY] == h])) for c in HEIGHT_CONFIGS
                for h in HEIGHTS_M})
    first = table.iloc[0]
    lines = ["## The crossing's height (crossing_16, quadrotors with particles)", "",
             f"crossing_16 as {first['model']}s ({int(first['agents'])} Crazyflies), "
             f"{run_lengths(table, HEIGHT_CONFIGS)}, `{HEIGHT_KEY}` = "
             + ", ".join(f"{h:g}" for h in HEIGHTS_M)
             + " m (the branches cross " + ", ".join(f"{separation_m(h):g}" for h in HEIGHTS_M)
             + f" m apart); {'/'.join(map(str, n))} seeds per cell, each a sample of the "
             f"family: {family(CROSSING_SPREAD_RAD)}; every method with the particles and 3D "
             f"ORCA without them (the wake-free reference), on the paper's loop; "
             + ", ".join(COMPENSATED_METHODS) + " also compensated (the firmware's Mellinger "
             "loop with the wake feed-forward), beside the same reference on the Mellinger "
             f"loop. Every run: [{HEIGHT_SWEEP}.csv]"
             f"({OUT.name}/{HEIGHT_SWEEP}.csv). Each cell: mean ± half-width of the 95 % CI.",
             "",
             f"![crossing_16: against the separation]({OUT.name}/{HEIGHT_SWEEP}.png)", ""]
    head = "| method | " + " | ".join(f"{separation_m(h):g} m" for h in HEIGHTS_M) + " |"
    for key, label, scale, fmt in HEIGHT_METRICS:
        lines += [f"**{label}**", "", head, "|---|" + "---|" * len(HEIGHTS_M)]
        for c in HEIGHT_CONFIGS:
            lines.append(f"| {c.label} | " + " | ".join(
                cell(c.rows(table[table[HEIGHT_KEY] == h]), key, scale, fmt)
                for h in HEIGHTS_M) + " |")
        lines.append("")
    for h in HEIGHTS_M:
        at = table[table[HEIGHT_KEY] == h]
        lines += [f"**{separation_m(h):g} m apart: metrics that are zero in many runs or "
                  "bimodal**", ""]
        lines += counts_table(at, HEIGHT_CONFIGS)
    head = "| method | " + " | ".join(f"{separation_m(h):g} m" for h in HEIGHTS_M) + " |"
    lines += ["**p95 path error over the wake-free reference's** (orca3d without particles, "
              "same separation, same controller): ratio of the means, 95 % bootstrap "
              "interval", "", head,
              "|---|" + "---|" * len(HEIGHTS_M)]
    for c in HEIGHT_CONFIGS:
        if c in REFERENCES:
            continue
        cells = []
        for h in HEIGHTS_M:
            at = table[table[HEIGHT_KEY] == h]
            a = values(c.rows(at), RATIO_METRIC)
            b = values(reference_of(c).rows(at), RATIO_METRIC)
            r, lo, hi = ratio_interval(a, b) if len(a) > 1 and len(b) > 1 else (math.nan,) * 3
            cells.append("-" if not np.isfinite(r) else f"{r:.2f} ({lo:.2f}–{hi:.2f})")
        lines.append(f"| {c.label} | " + " | ".join(cells) + " |")
    lines.append("")
    height_plot(table, OUT / f"{HEIGHT_SWEEP}.png")
    return "\n".join(lines)


def margins() -> list[str]:
    """The margins of the goals' tests, as fixed before the runs (printed before them)."""
    return [f"Margins, fixed in docs/make_results.py before these runs: altitude loss ≤ "
            f"{100 * GOAL_ALTITUDE_LOSS_M:.0f} cm in the worst run; \"p95 path error not worse "
            f"than orca2d's\": at most {100 * (GOAL_NOT_WORSE_RATIO - 1):.0f} % worse, the 95 % "
            f"bootstrap interval of the ratio of the means below {GOAL_NOT_WORSE_RATIO:g} "
            f"(non-inferiority at margin {GOAL_NOT_WORSE_RATIO:g}); \"within "
            f"{GOAL_P95_RATIO:g}× of orca3d without particles\": that interval's high end below "
            f"{GOAL_P95_RATIO:g} (non-inferiority at margin {GOAL_P95_RATIO:g}), against the "
            "reference flown by the same controller. Issue 24's: the anchors' factor "
            f"{GOAL_ANCHOR_FACTOR:g}× at the {separation_m(ANCHOR_HEIGHT_M):g} m crossing, the "
            "95 % bootstrap interval of the ratio of the medians (orca3d compensated over "
            f"orca3d) below {1 / GOAL_ANCHOR_FACTOR:.2f}; in the 1 m/s crosswind, "
            f"{SHIPPED_METHOD} (the packaged scenario's method) ≤ "
            f"{100 * GOAL_ALTITUDE_LOSS_M:.0f} cm in the worst run and its impulse "
            f"non-inferior at margin {GOAL_NOT_WORSE_RATIO:g} to orca2d's on the paper's loop "
            f"in still air ({STILL_TWIN}, windy_pair without its wind); no drone's longest "
            f"stall along the curve above {GOAL_STALL_S:g} s in any run; orca2d compensated: "
            "0 s of vertical overlap in every run. A ratio's interval is a seeded percentile "
            "bootstrap of the two methods' runs, each resampled on its own.", ""]


def ratio_test(a, b, margin: float) -> NonInferiority:
    """:func:`non_inferiority` on the ratio of the means, or an undecided outcome (NaN, not
    non-inferior) where a sample has fewer than 2 runs (a pilot's single seed)."""
    if len(a) < 2 or len(b) < 2:
        return NonInferiority("ratio", math.nan, math.nan, math.nan, float(margin), 0.95,
                              False)
    return non_inferiority(a, b, margin, ratio=True)


def ni_text(ni) -> str:
    """A non-inferiority result in a table cell: ratio (interval), margin, verdict."""
    if not np.isfinite(ni.estimate):
        return "- | -"
    return (f"{ni.estimate:.2f}× ({ni.low:.2f}–{ni.high:.2f}) | "
            f"{'yes' if ni.non_inferior else 'no'}")


def goals_1_2(table, heights) -> list[str]:
    """Issue 17's goals (1) and (2) on a height sweep's runs at ``heights``: the numbers, met or
    not."""
    wake, orca2d = HEIGHT_CONFIGS[METHODS.index("wake")], HEIGHT_CONFIGS[0]
    lines = [f"**(1) At every separation: wake's worst altitude loss ≤ "
             f"{100 * GOAL_ALTITUDE_LOSS_M:.0f} cm, and its p95 path error not worse than "
             "orca2d's.** The altitude loss (under downwash, per episode of hits) is judged on "
             "the worst run of all the seeds; the whole run's worst drop below the curve is "
             f"beside it. \"Not worse\": non-inferiority at margin {GOAL_NOT_WORSE_RATIO:g} "
             "on the ratio of the means.", "",
             "| separation | wake: altitude loss, mean / worst run (cm) | whole run: mean / "
             "worst (cm) | ≤ 2 cm? | p95, wake / orca2d (95 % CI) | not worse? |",
             "|---|---|---|---|---|---|"]
    all_met = True
    for h in heights:
        at = table[table[HEIGHT_KEY] == h]
        loss = values(wake.rows(at), "downwash_altitude_loss_max_m")
        run_loss = values(wake.rows(at), "altitude_loss_run_max_m")
        worst = float(loss.max()) if len(loss) else math.nan
        loss_ok = bool(worst <= GOAL_ALTITUDE_LOSS_M)
        ni = ratio_test(values(wake.rows(at), "path_error_p95_m"),
                        values(orca2d.rows(at), "path_error_p95_m"), GOAL_NOT_WORSE_RATIO)
        all_met &= loss_ok and ni.non_inferior
        whole = (f"{100 * run_loss.mean():.2f} / {100 * run_loss.max():.2f}" if len(run_loss)
                 else "-")
        verdict = ("yes" if loss_ok else
                   f"no, by {100 * (worst - GOAL_ALTITUDE_LOSS_M):.2f} cm")
        lines.append(f"| {separation_m(h):g} m | {100 * loss.mean():.2f} / {100 * worst:.2f} | "
                     f"{whole} | {verdict} | {ni_text(ni)} |")
    lines += ["", f"Goal (1): **{'met' if all_met else 'not met'}**.", ""]
    top = table[table[HEIGHT_KEY] == heights[-1]]
    ni = ratio_test(values(wake.rows(top), "path_error_p95_m"),
                    values(REFERENCE.rows(top), "path_error_p95_m"), GOAL_P95_RATIO)
    w = describe(values(wake.rows(top), "path_error_p95_m").tolist())
    r = describe(values(REFERENCE.rows(top), "path_error_p95_m").tolist())
    lines += [f"**(2) At {separation_m(heights[-1]):g} m: wake's p95 path error within "
              f"{GOAL_P95_RATIO:g}× of orca3d without particles** (non-inferiority at margin "
              f"{GOAL_P95_RATIO:g}). wake {100 * w['mean']:.1f} cm, reference "
              f"{100 * r['mean']:.1f} cm: ratio of the means {ni.estimate:.2f}× (95 % bootstrap "
              f"interval {ni.low:.2f}–{ni.high:.2f}×). Goal (2): "
              f"**{'met' if ni.non_inferior else 'not met'}**"
              + ("" if ni.non_inferior else
                 f", the ratio {ni.estimate / GOAL_P95_RATIO:.2f}× the allowed one") + ".", ""]
    return lines


def crossing_goal(table, heights, configs=HEIGHT_CONFIGS) -> tuple[list[str], bool]:
    """The crossing goal: at every separation, one method with both a worst altitude
    loss ≤ :data:`GOAL_ALTITUDE_LOSS_M` and a p95 path error non-inferior to
    :data:`GOAL_P95_RATIO` × the wake-free reference's on the same loop (its lines, met)."""
    lines = [f"**Issue 24's crossing goal: at every separation one method does both, worst "
             f"altitude loss ≤ {100 * GOAL_ALTITUDE_LOSS_M:.0f} cm and p95 path error within "
             f"{GOAL_P95_RATIO:g}× of orca3d without particles** (non-inferiority at margin "
             f"{GOAL_P95_RATIO:g}). Per method and separation: worst run's altitude loss under "
             "downwash / whole run (cm); p95 over the reference's on the same loop (95 % "
             "bootstrap interval); both?", "",
             "| method | " + " | ".join(f"{separation_m(h):g} m" for h in heights) + " |",
             "|---|" + "---|" * len(heights)]
    both_at = {h: [] for h in heights}
    for c in configs:
        if c in REFERENCES:
            continue
        cells = []
        for h in heights:
            at = table[table[HEIGHT_KEY] == h]
            loss = values(c.rows(at), "downwash_altitude_loss_max_m")
            whole = values(c.rows(at), "altitude_loss_run_max_m")
            a = values(c.rows(at), "path_error_p95_m")
            b = values(reference_of(c).rows(at), "path_error_p95_m")
            if len(loss) == 0 or len(a) < 2 or len(b) < 2:
                cells.append("-")
                continue
            ni = non_inferiority(a, b, GOAL_P95_RATIO, ratio=True)
            ok = bool(loss.max() <= GOAL_ALTITUDE_LOSS_M and ni.non_inferior)
            if ok:
                both_at[h].append(c.label)
            whole_max = f"{100 * whole.max():.1f}" if len(whole) else "-"
            cells.append(f"{100 * loss.max():.1f} / {whole_max}; "
                         f"{ni.estimate:.2f}× ({ni.low:.2f}–{ni.high:.2f}); "
                         f"{'**yes**' if ok else 'no'}")
        lines.append(f"| {c.label} | " + " | ".join(cells) + " |")
    one = set.intersection(*(set(v) for v in both_at.values())) if both_at else set()
    lines += ["", "Crossing goal: **" + (f"met by {', '.join(sorted(one))}" if one else
                                         "not met") + "**" + ("" if one else
              " (no method does both at every separation; where some method does: "
              + "; ".join(f"{separation_m(h):g} m: {', '.join(v) or 'none'}"
                          for h, v in both_at.items()) + ")") + ".", ""]
    return lines, bool(one)


def met_text(ok: bool) -> str:
    return "**met**" if ok else "**not met**"


def anchor_goal(table) -> tuple[list[str], bool]:
    """orca3d compensated against orca3d on the paper's loop at the crossing
    :data:`ANCHOR_HEIGHT_M`: the ratio of the medians of the worst altitude loss under
    downwash (compensated over paper's loop) and its bootstrap interval, whose high end must
    be below 1 / :data:`GOAL_ANCHOR_FACTOR` (its lines, met)."""
    at = table[table[HEIGHT_KEY] == ANCHOR_HEIGHT_M]
    paper = config_named(HEIGHT_CONFIGS, "orca3d")
    comp = config_named(HEIGHT_CONFIGS, COMPENSATED_LABEL.format("orca3d"))
    a = values(comp.rows(at), "downwash_altitude_loss_max_m")
    b = values(paper.rows(at), "downwash_altitude_loss_max_m")
    head = (f"**At the {separation_m(ANCHOR_HEIGHT_M):g} m crossing: orca3d compensated loses "
            f"at least {GOAL_ANCHOR_FACTOR:g}× less altitude than orca3d on the paper's loop** "
            "(worst altitude loss under downwash per run; ratio of the medians, compensated "
            f"over paper's loop, 95 % bootstrap interval; met if its high end is below "
            f"1/{GOAL_ANCHOR_FACTOR:g} = {1 / GOAL_ANCHOR_FACTOR:.2f}).")
    if len(a) < 2 or len(b) < 2:
        return [head + " Not enough runs (" f"{len(a)} and {len(b)}): **not met**.", ""], False
    r, lo, hi = ratio_interval(a, b, "median")
    ok = bool(np.isfinite(hi) and hi < 1 / GOAL_ANCHOR_FACTOR)
    factor = (f"{1 / r:.1f}×" if r > 0 else "all of it") if np.isfinite(r) else "-"
    comp_s = values(comp.rows(at), "duration_s")
    paper_s = values(paper.rows(at), "duration_s")
    lengths = ""
    if len(comp_s) and len(paper_s) and set(comp_s) != set(paper_s):
        # a longer run can only lose more: say which loop the difference favours
        shorter = "the paper's loop" if paper_s.max() < comp_s.min() else "the compensated loop"
        lengths = (f" (runs of {'/'.join(f'{d:g}' for d in sorted(set(paper_s)))} s on the "
                   f"paper's loop, {'/'.join(f'{d:g}' for d in sorted(set(comp_s)))} s "
                   f"compensated: {shorter} had the shorter time to lose altitude"
                   + (", so the ratio is if anything too large: the test is conservative)"
                      if shorter.startswith("the paper") else ", which favours it)"))
    return [head + f" Medians: compensated {100 * np.median(a):.2f} cm (n = {len(a)}), "
            f"paper's loop {100 * np.median(b):.2f} cm (n = {len(b)}); ratio {r:.3f} "
            f"({lo:.3f}–{hi:.3f}), {factor} less" + lengths
            + f". Anchor goal: {met_text(ok)}"
            + ("" if ok or not np.isfinite(hi) else
               f", the interval's high end {hi * GOAL_ANCHOR_FACTOR:.2f}× the allowed one")
            + ".", ""], ok


def wind_goal(crosswind, still) -> tuple[list[str], bool]:
    """In the 1 m/s crosswind (``crosswind``: that section's done runs), the compensated
    method :data:`SHIPPED_METHOD` loses ≤ :data:`GOAL_ALTITUDE_LOSS_M` to the push in its
    worst run and receives no more downwash impulse than orca2d on the paper's loop in still
    air (``still``: :data:`STILL_TWIN`'s runs; non-inferiority at
    :data:`GOAL_NOT_WORSE_RATIO` on the ratio of the means). The loss judged is the push's
    cost against the run's twin without particles (:data:`PUSH_KEY`, :func:`push_costs`)
    where the runs have it, else the episodes' drop below the curve, which also books the
    drone's own manoeuvre; both are shown. Every compensated method's figures are given; the
    verdict is the shipped method's (its lines, met)."""
    configs = quadrotor_configs()
    base = values(config_named(configs, "orca2d").rows(still), "downwash_impulse_total_Ns")
    lines = [f"**Wind: in the 1 m/s crosswind ({CROSSWIND}), {SHIPPED_METHOD} loses ≤ "
             f"{100 * GOAL_ALTITUDE_LOSS_M:g} cm to the push (worst run) and receives no more "
             "downwash impulse than orca2d on the paper's loop in still air** "
             f"({STILL_TWIN}, windy_pair's twin without the wind; non-inferiority at margin "
             f"{GOAL_NOT_WORSE_RATIO:g} on the ratio of the means). orca2d in still air: "
             + (f"{1e3 * base.mean():.1f} mN·s mean over {len(base)} runs." if len(base)
                else "no runs."), "",
             "| method | push's cost, against the twin without particles: median / worst "
             "run (cm) | episodes' drop below the curve: median / worst (cm) | "
             f"≤ {100 * GOAL_ALTITUDE_LOSS_M:g} cm? | impulse, mean "
             "(mN·s) | over orca2d's in still air (95 % CI) | no more? |",
             "|---|---|---|---|---|---|---|"]
    met, meeting, why, judged = False, [], "", set()
    for m in COMPENSATED_METHODS:
        c = config_named(configs, COMPENSATED_LABEL.format(m))
        curve = values(c.rows(crosswind), "downwash_altitude_loss_max_m")
        push = values(c.rows(crosswind), PUSH_KEY)
        imp = values(c.rows(crosswind), "downwash_impulse_total_Ns")
        loss = push if len(push) == len(curve) else curve
        judged.add("push" if loss is push else "curve")
        if len(loss) < 2 or len(imp) < 2 or len(base) < 2:
            lines.append(f"| {c.label} | - | - | - | - | - | - |")
            continue
        loss_ok = bool(loss.max() <= GOAL_ALTITUDE_LOSS_M)
        ni = non_inferiority(imp, base, GOAL_NOT_WORSE_RATIO, ratio=True)
        if loss_ok and ni.non_inferior:
            meeting.append(c.label)
        if c.label == SHIPPED_METHOD:
            met = loss_ok and ni.non_inferior
            why = ("" if met or not loss_ok else
                   f" {c.label} keeps its altitude but flies in the wake: 3D ORCA lets the "
                   "drones stack by construction, and the loop rejects the push it receives "
                   "instead of avoiding it.")
        pushed = (f"{100 * np.median(push):.2f} / {100 * push.max():.2f}" if len(push)
                  else "-")
        lines.append(f"| {c.label} | {pushed} | {100 * np.median(curve):.2f} / "
                     f"{100 * curve.max():.2f} | {'yes' if loss_ok else 'no'} | "
                     f"{1e3 * imp.mean():.1f} | {ni_text(ni)} |")
    others = [m for m in meeting if m != SHIPPED_METHOD]
    lines += ["", "The push's cost (`push_altitude_loss_max_m`, docs/method.md §8.7) is the hit "
              "episodes' drop of the drone's height above its branch below the same height in "
              "the run's twin, the same scenario and seed flown without particles (and so "
              "without the feed-forward): the drone's own manoeuvre during its hits is in both "
              "runs and cancels; what the two runs' drift leaves is booked, so it is an upper "
              "bound. The episodes' drop below the curve (`downwash_altitude_loss_max_m`, the "
              "other sections' figure) books the manoeuvre too: for the avoiding methods, "
              "flown compensated, their twins drop as much."
              + ("" if judged == {"push"} else
                 " Some rows have no twins: their verdict is on the drop below the curve.")]
    return [*lines, "", f"Wind goal ({SHIPPED_METHOD}): {met_text(met)}"
            + (f"; both limits are met by {'; '.join(others)}" if others else "") + "." + why,
            ""], met


def stall_goal(sections: dict) -> tuple[list[str], bool]:
    """No drone stalled along the curve for more than :data:`GOAL_STALL_S` in any run:
    per section (``sections``: name -> (done runs, configurations)) and configuration, the
    runs above the limit and the longest stall; met when :data:`SHIPPED_METHOD` has none in
    any section, and the configurations that have none are named (its lines, met)."""
    labels = list(dict.fromkeys(c.label for _, configs in sections.values() for c in configs))
    lines = [f"**No deadlock: no drone stalled along the curve for more than "
             f"{GOAL_STALL_S:g} s in any run** (`progress_stall_max_s`, the longest time one "
             "drone's closest curve point advances less than a quarter of the field's speed; "
             f"a run shorter than {GOAL_STALL_S:g} s plus the approach cannot show such a "
             "stall, so the run length is beside each section). Each cell: runs above the "
             "limit of runs; the longest stall (s).", "",
             "| section | run length | " + " | ".join(labels) + " |",
             "|---|---|" + "---|" * len(labels)]
    stalled = dict.fromkeys(labels, 0)
    seen = dict.fromkeys(labels, 0)
    for name, (table, configs) in sections.items():
        cells = dict.fromkeys(labels, "—")
        for c in configs:
            stall = values(c.rows(table), "progress_stall_max_s")
            if not len(stall):
                continue
            seen[c.label] += len(stall)
            above = int((stall > GOAL_STALL_S).sum())
            stalled[c.label] += above
            cells[c.label] = (f"**{above}** of {len(stall)}" if above else
                              f"0 of {len(stall)}") + f"; {stall.max():.1f}"
        lines.append(f"| {name} | {run_lengths(table, configs)} | "
                     + " | ".join(cells.values()) + " |")
    free = [label for label in labels if seen[label] and not stalled[label]]
    met = SHIPPED_METHOD in free                      # no figure at all checks nothing
    return [*lines, "", f"No-deadlock goal ({SHIPPED_METHOD}): {met_text(met)}; no run "
            "above the limit in any section: " + ("; ".join(free) if free else "none") + ".",
            ""], bool(met)


def overlap_goal(sections: dict) -> tuple[list[str], bool]:
    """2D ORCA's guarantee with compensation on: orca2d compensated has no vertical overlap
    in any run of any section (``sections`` as :func:`stall_goal`'s; its lines, met)."""
    label = COMPENSATED_LABEL.format("orca2d")
    lines = [f"**2D ORCA's guarantee kept: {label} has 0 vertical overlap in every run.** "
             "Per section: runs with some overlap of runs; the longest overlap (s).", "",
             "| section | runs with overlap | longest (s) |", "|---|---:|---:|"]
    met, seen = True, 0
    for name, (table, configs) in sections.items():
        for c in configs:
            if c.label != label:
                continue
            t = values(c.rows(table), "vertical_overlap_time_s")
            if not len(t):
                continue
            seen += len(t)
            met &= bool((t == 0).all())
            lines.append(f"| {name} | {int((t > 0).sum())} of {len(t)} | {t.max():.2f} |")
    met = met and seen > 0
    return [*lines, "", f"2D ORCA goal: {met_text(met)}.", ""], bool(met)


def flight_goals(height_table, sections: dict) -> tuple[list[str], dict]:
    """The flight goals (safe and efficient at once) checked on the runs: the crossing goal
    (:func:`crossing_goal`), the anchors' factor, the wind, no deadlock and 2D ORCA's
    guarantee. ``height_table``: the
    height sweep's done runs; ``sections``: name -> (done runs, configurations) of every
    section the page shows (the height sweep among them). Its lines and each goal's
    verdict by name."""
    lines = ["### Issue 24's goals", ""]
    verdicts = {}
    for name, (part, ok) in (
            ("crossing", crossing_goal(height_table, HEIGHTS_M)),
            ("anchor", anchor_goal(height_table)),
            ("wind", wind_goal(sections[CROSSWIND][0], sections[STILL_TWIN][0])
             if CROSSWIND in sections and STILL_TWIN in sections else
             ([f"**Wind:** not checked ({CROSSWIND} or {STILL_TWIN} not run).", ""], False)),
            ("no deadlock", stall_goal(sections)),
            ("2D ORCA", overlap_goal(sections))):
        lines += part
        verdicts[name] = ok
    lines += ["Issue 24's goals: " + ", ".join(f"{k} {'met' if v else 'not met'}"
                                               for k, v in verdicts.items()) + ".", ""]
    return lines, verdicts


def check_rows(table, heights) -> list[str]:
    """The check sweep's own numbers: p95 path error and worst altitude loss per configuration
    and separation."""
    lines = ["| method | " + " | ".join(f"p95, {separation_m(h):g} m (cm)" for h in heights)
             + " | " + " | ".join(f"altitude loss, {separation_m(h):g} m (cm)" for h in heights)
             + " |", "|---|" + "---|" * (2 * len(heights))]
    for c in CHECK_CONFIGS:
        cells = [cell(c.rows(table[table[HEIGHT_KEY] == h]), key, 100.0, "{:.1f}")
                 for key in ("path_error_p95_m", "downwash_altitude_loss_max_m") for h in heights]
        lines.append(f"| {c.label} | " + " | ".join(cells) + " |")
    return lines + [""]


def goals(height, pair, check=None, sections: dict | None = None) -> str:
    """Issue 17's three goals checked on the runs: what each asks, the numbers, met or not;
    with ``check`` (the 60 s runs at the two ends), goals (1) and (2) again on those; then
    the flight goals (:func:`flight_goals`) on ``sections`` (name -> (done runs,
    configurations))."""
    table = height.table[height.table["status"] == "done"]
    lines = ["## The goals, checked on these runs", ""]
    lines += margins()
    lines += goals_1_2(table, HEIGHTS_M)
    pt = pair.table[pair.table["status"] == "done"]
    paper = quadrotor_configs()
    pw = values(config_named(paper, "wake").rows(pt), "downwash_impulse_total_Ns")
    p2 = describe(values(config_named(paper, "orca2d").rows(pt),
                         "downwash_impulse_total_Ns").tolist())
    sw = describe(pw.tolist())
    ok = bool(sw["mean"] <= p2["ci95_high"])
    lines += ["**(3) downwash_pair: wake receives no more downwash impulse than orca2d, within "
              "orca2d's 95 % CI.** wake " + f"{1e3 * sw['mean']:.2f} mN·s (CI "
              f"{1e3 * sw['ci95_low']:.2f}–{1e3 * sw['ci95_high']:.2f}, n = {sw['n']}), orca2d "
              f"{1e3 * p2['mean']:.2f} mN·s (CI {1e3 * p2['ci95_low']:.2f}–"
              f"{1e3 * p2['ci95_high']:.2f}, n = {p2['n']}). Goal (3): "
              f"**{'met' if ok else 'not met'}**"
              + ("" if ok else f", by {1e3 * (sw['mean'] - p2['ci95_high']):.2f} mN·s above "
                               "orca2d's CI") + ".", ""]
    if check is not None:
        ct = check.table[check.table["status"] == "done"]
        first = ct.iloc[0]
        n = sorted({len(c.rows(ct[ct[HEIGHT_KEY] == h])) for c in CHECK_CONFIGS
                    for h in CHECK_HEIGHTS_M})
        lines += [f"### Goals (1) and (2) with issue 17's {first['duration_s']:.0f} s runs, at "
                  "the two ends", "",
                  f"The height sweep above runs {run_lengths(table, HEIGHT_CONFIGS)} (the "
                  f"compute budget); this sweep repeats the two ends ({', '.join(f'{separation_m(h):g}' for h in CHECK_HEIGHTS_M)} m "
                  f"apart) at {first['duration_s']:.0f} s, {'/'.join(map(str, n))} seeds, for "
                  "the three configurations the goals compare. Each cell: mean ± half-width of "
                  "the 95 % CI.", ""]
        write_csv(ct, {}, OUT / f"{CHECK_SWEEP}.csv")
        lines += check_rows(ct, CHECK_HEIGHTS_M)
        lines += [line.replace("**(1) At every separation:", "**(1) At these separations:")
                  for line in goals_1_2(ct, CHECK_HEIGHTS_M)]
    lines += flight_goals(table, sections or {HEIGHT_SWEEP: (table, HEIGHT_CONFIGS)})[0]
    return "\n".join(lines)


def done(result):
    """A sweep's finished runs."""
    return result.table[result.table["status"] == "done"]


def goal_sections(sweeps: dict) -> dict:
    """What the flight goals look at: name -> (done runs, configurations) for the height
    sweep and every other section that ran (crossing_16_quadrotor is the height sweep's)."""
    out = {HEIGHT_SWEEP: (done(sweeps[HEIGHT_SWEEP]), HEIGHT_CONFIGS)}
    for sec in SECTIONS:
        if sec.name in sweeps and sec.name != "crossing_16_quadrotor":
            out[sec.name] = (done(sweeps[sec.name]), sec.configs)
    return out


def family_set(spread_rad: float) -> dict:
    """The overrides that make the seeds samples of the family (see the module docstring)."""
    return {"agents.jitter_m": JITTER_M, "field.v_r_spread": V_R_SPREAD} | (
        {"agents.s_spread_rad": spread_rad} if spread_rad else {})


def spec_of(sec: Section, seeds: int) -> dict:
    """A section's sweep: one case per configuration (the run keys follow the resolved
    scenarios, so a case that names a default value keys its runs as a grid did)."""
    return {"name": f"results_{sec.name}", "scenarios": [sec.scenario], "seeds": seeds,
            "set": family_set(sec.spread_rad) | sec.set,
            "cases": [dict(c.where) for c in sec.configs]}


def height_spec(seeds: int, durations_s: dict | None = None) -> dict:
    """The height sweep: every :data:`HEIGHT_CONFIGS` at every height, each configuration's
    runs as long as ``durations_s`` gives for its controller (default
    :data:`LOOP_DURATION_S`)."""
    durations_s = LOOP_DURATION_S | (durations_s or {})
    fixed = family_set(CROSSING_SPREAD_RAD) | {"model": HEIGHT_SET["model"]}
    cases = [dict(c.where) | {"duration_s": durations_s[c.where[CONTROLLER_KEY]]}
             for c in HEIGHT_CONFIGS]
    return {"name": f"results_{HEIGHT_SWEEP}", "scenarios": ["crossing_16"], "seeds": seeds,
            "set": fixed,
            "grid": {HEIGHT_KEY: list(HEIGHTS_M)},
            "cases": cases,
            "plots": {"x": HEIGHT_KEY, "metrics": [m[0] for m in HEIGHT_METRICS]}}


def check_spec(seeds: int) -> dict:
    return {"name": f"results_{CHECK_SWEEP}", "scenarios": ["crossing_16"], "seeds": seeds,
            "set": family_set(CROSSING_SPREAD_RAD) | HEIGHT_SET,
            "grid": {HEIGHT_KEY: list(CHECK_HEIGHTS_M)},
            "cases": [dict(c.where) for c in CHECK_CONFIGS]}


def obtain(name: str, spec: dict, work: Path, reuse: bool, walls: list,
           workers: int | None = None, resummarise: bool = False):
    """A sweep's result: read back (``--reuse``; with ``resummarise`` its runs' altitude
    losses computed again, :meth:`FinishedSweep.resummarise`) or run (resuming what is in
    ``work``) on ``workers`` processes (None: one per core)."""
    t0 = time.perf_counter()
    result = FinishedSweep.read(work / name) if reuse else None
    if result is not None and resummarise:
        print(f"{name}: {result.resummarise()} of {len(result.table)} runs' "
              "summaries changed on re-summarising")
    timing = work / name / WALL_FILE
    if result is None:
        result = sweep.run(spec, out=work / name, progress=True, workers=workers)
        if result.failed or result.interrupted:
            raise SystemExit(f"{name}: sweep incomplete ({len(result.failed)} failed, "
                             f"interrupted by {result.interrupted}): run again to resume")
        before = json.loads(timing.read_text()) if timing.is_file() else {}
        # a resumed sweep adds its part to the earlier calls' (their runs were kept)
        timing.write_text(json.dumps(
            {"sweep_wall_s": before.get("sweep_wall_s", 0.0) + time.perf_counter() - t0,
             "ran": before.get("ran", 0) + result.ran}))
    cpu = float(result.table["wall_time_s"].sum())
    last = json.loads(timing.read_text()) if timing.is_file() else {}
    done = result.table[result.table["status"] == "done"]
    walls.append((name, len(result.table), cpu, last.get("sweep_wall_s", math.nan),
                  last.get("ran", 0), int(done["seed"].nunique()),
                  "/".join(f"{d:g}" for d in sorted(set(done["duration_s"].astype(float))))))
    return result


def push_costs(result, workers: int | None = None) -> int:
    """Each done compensated run's push cost against its twin without particles
    (:func:`bullet_swarm.sim.twin.push_cost`), flown on ``workers`` processes (None: one per
    core) where its folder has no :data:`PUSH_FILE` yet, written there, and put into
    ``result``'s table as :data:`PUSH_KEY` (NaN for the other runs). Returns the number of
    twins flown."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from bullet_swarm.machine import usable_cpus
    from bullet_swarm.sim import twin
    table = result.table
    done = table[table["status"] == "done"]
    configs = quadrotor_configs()
    keys = [k for m in COMPENSATED_METHODS
            for k in config_named(configs, COMPENSATED_LABEL.format(m)).rows(done)["run"]]
    files = {k: result.run_dir(k) / PUSH_FILE for k in keys}
    todo = [k for k, f in files.items() if not f.is_file()]
    if todo:
        print(f"{len(todo)} twins without particles to fly", flush=True)
        with ProcessPoolExecutor(max_workers=workers or usable_cpus(),  # a fresh process
                                 mp_context=multiprocessing.get_context("spawn")) as pool:
            for k, cost in zip(todo, pool.map(twin.push_cost, [result.run_dir(k) for k in todo])):
                files[k].write_text(json.dumps(cost, indent=2))
    cost = {k: json.loads(f.read_text())[PUSH_KEY] for k, f in files.items()}
    table[PUSH_KEY] = [cost.get(k, math.nan) for k in table["run"]]
    return len(todo)


def drawn_speeds(spec: dict) -> dict:
    """Each run's field speed (m/s) as its seed drew it, by run key (from the plan: the same
    resolved scenarios the runs were made from)."""
    from bullet_swarm.scenario import from_dict
    return {r.key: from_dict(r.scenario).field_speed_mps
            for r in sweep.plan(sweep.spec_from_dict(spec), progress=False)}


def pairs(items: list[str], what: str) -> dict[str, float]:
    """``NAME=VALUE`` arguments as a dict (exit 2 on a malformed one)."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        try:
            out[key] = float(value)
        except ValueError:
            sep = ""
        if not sep:
            raise SystemExit(f"make_results.py: {what} {item!r}: must be SWEEP=NUMBER")
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20, help="seeds per method (0 .. K-1)")
    ap.add_argument("--seeds-for", nargs="*", default=[], metavar="SWEEP=K",
                    help="fewer (or more) seeds for these sweeps only, e.g. swarm_1024=5; "
                         "the page says so where it shows them")
    ap.add_argument("--duration-for", nargs="*", default=[], metavar="SWEEP=S",
                    help="simulated time of these sweeps' runs (default: the scenario's; "
                         "the height sweep's: --height-duration-s)")
    ap.add_argument("--swarm-duration-s", type=float, default=None,
                    help="simulated time of swarm_1024's runs (default: the scenario's)")
    ap.add_argument("--height-duration-s", type=float, default=None,
                    help="simulated time of the height sweep's runs on the paper's loop "
                         f"(default: {HEIGHT_SET['duration_s']:g} s, issue 17's)")
    ap.add_argument("--compensated-duration-s", type=float, default=None,
                    help="simulated time of the height sweep's runs on the Mellinger loop "
                         f"(default: {LOOP_DURATION_S['mellinger']:g} s)")
    ap.add_argument("--skip", nargs="*", default=[], metavar="SWEEP",
                    help="leave these sweeps out (sections, or " + CHECK_SWEEP + "); the "
                         "page says which were not run")
    ap.add_argument("--workers", type=int, default=None,
                    help="sweep worker processes (default: one per core)")
    ap.add_argument("--work", type=Path, default=REPO / "videos" / "results",
                    help="where the sweeps go (their run folders stay there)")
    ap.add_argument("--only", nargs="*", default=None,
                    help="run these sweeps only (section names or " + HEIGHT_SWEEP
                         + "), write no page")
    ap.add_argument("--runs-from", default=None, metavar="COMMIT",
                    help="the commit whose code simulated the runs (a snapshot's), for the page")
    ap.add_argument("--reuse", action="store_true",
                    help="take a section's finished sweep in --work as it is, even if this "
                         "version of the code would key its runs differently (a new scenario "
                         "section changes every run's key); the summary table says which")
    ap.add_argument("--resummarise", action="store_true",
                    help="with --reuse: compute the saved runs' altitude losses again from "
                         "their trajectory.npz with this code's metrics and write them into "
                         "their summary.json (runs simulated before the definition changed)")
    args = ap.parse_args()
    extras.require_or_exit("plots", "docs/make_results.py (the page's figures)")
    seeds_for = {k: int(v) for k, v in pairs(args.seeds_for, "--seeds-for").items()}
    durations = pairs(args.duration_for, "--duration-for")
    if args.swarm_duration_s:
        durations["swarm_1024"] = args.swarm_duration_s
    walls = []
    sweeps, specs = {}, {}
    loop_s = {k: v for k, v in (("paper", args.height_duration_s),
                                ("mellinger", args.compensated_duration_s)) if v}
    plan = [(HEIGHT_SWEEP, height_spec(seeds_for.get(HEIGHT_SWEEP, args.seeds), loop_s))]
    short = args.height_duration_s and args.height_duration_s != HEIGHT_SET["duration_s"]
    if short:
        plan.append((CHECK_SWEEP, check_spec(seeds_for.get(CHECK_SWEEP, args.seeds))))
    for sec in SECTIONS:
        if sec.name == "crossing_16_quadrotor":
            continue                       # the height sweep's lowest crossing
        spec = spec_of(sec, seeds_for.get(sec.name, args.seeds))
        if sec.name in durations:
            spec["set"]["duration_s"] = durations[sec.name]
        plan.append((sec.name, spec))
    plan = [(n, sp) for n, sp in plan if n not in args.skip]
    if args.only is not None:
        for name, spec in plan:
            if name in args.only:
                obtain(name, spec, args.work, args.reuse, walls, args.workers,
                       args.resummarise)
        print(json.dumps({n: {"runs": k, "ran": r, "sweep_wall_s": w, "cpu_s": c}
                          for n, k, c, w, r, _, _ in walls}))
        return
    for name, spec in plan:
        sweeps[name] = obtain(name, spec, args.work, args.reuse, walls, args.workers,
                              args.resummarise)
        specs[name] = spec
        if name in TWINNED:
            push_costs(sweeps[name], args.workers)
    speeds = {}
    for name, spec in specs.items():
        speeds.update(drawn_speeds(spec))
        if isinstance(sweeps[name], FinishedSweep):  # as its runs drew them (keys may differ)
            speeds.update(sweeps[name].speeds())
    OUT.mkdir(exist_ok=True)
    ours = {sec.name for sec in SECTIONS} | {HEIGHT_SWEEP, CHECK_SWEEP}
    for old in [*OUT.glob("*.png"), *(OUT / f"{n}.csv" for n in ours)]:  # rewritten below;
        old.unlink(missing_ok=True)             # other CSVs there are other scripts' (bench/)
    sections, claims = [], []
    for sec in SECTIONS:
        source = HEIGHT_SWEEP if sec.name == "crossing_16_quadrotor" else sec.name
        if source not in sweeps:
            continue
        note = ""
        if source in seeds_for or source in durations:
            note = (" Fewer seeds or a shorter run than the other sections: the compute budget "
                    "of this regeneration (see the discussion).")
        text, row = section(sec, sweeps[source], speeds, note)
        sections.append(text)
        claims.append(row)
    height = height_section(sweeps[HEIGHT_SWEEP], speeds)
    goal_text = goals(sweeps[HEIGHT_SWEEP], sweeps["downwash_pair"], sweeps.get(CHECK_SWEEP),
                      goal_sections(sweeps))
    discussion = (DOCS / "results_discussion.md").read_text()
    command = (f"python docs/make_results.py --seeds {args.seeds}"
               + (f" --height-duration-s {args.height_duration_s:g}"
                  if args.height_duration_s else "")
               + (f" --compensated-duration-s {args.compensated_duration_s:g}"
                  if args.compensated_duration_s else "")
               + (" --seeds-for " + " ".join(args.seeds_for) if args.seeds_for else "")
               + (" --duration-for " + " ".join(args.duration_for) if args.duration_for else "")
               + (f" --swarm-duration-s {args.swarm_duration_s:g}"
                  if args.swarm_duration_s else "")
               + (" --skip " + " ".join(args.skip) if args.skip else "")
               + (f" --workers {args.workers}" if args.workers else ""))
    skipped = [n for n in args.skip]
    page = ["# Results", "",
            f"Generated by `{command}` ({time.strftime('%Y-%m-%d')}) from one sweep per "
            "section (`bullet_swarm.sweep`); every number below comes from the runs' "
            "`summary.json`" + (f", simulated by the code of commit {args.runs_from}"
                                if args.runs_from else "")
            + (", their altitude losses computed again from their logs by this code's "
               "metrics (`--reuse --resummarise`)" if args.resummarise else "")
            + ", and every run is a row of "
            "the section's CSV in `docs/results/`. A claim about a method is a count over "
            "seeds, with its spread, not one run; the seeds are samples of a family (each "
            "section states its ranges: start placement, start phases, field speed). "
            "Methods: `orca2d` (the paper's, infinitely tall cylinders), `orca3d` "
            "(spheres), `none`, and `wake` (ours, docs/method.md §3.6), each on the paper's "
            "loop (the MPC's accelerations to the model's attitude loop); in the quadrotor "
            "sections " + ", ".join(f"`{m}`" for m in COMPENSATED_METHODS) + " also fly "
            "*compensated*, as the hardware flies: the MPC's plan sent as full-state "
            "set-points to the firmware's Mellinger loop (integral action) with the "
            "neighbours' predicted wake fed forward (`quadrotor.controller = \"mellinger\"`, "
            "`mpc.wake_feedforward = true`).", "",
            "| sweep | runs | seeds | simulated per run (s) | runs simulated by this script's "
            "calls to it, all of them | simulation wall time, summed over the runs (s) | the "
            "calls' wall time, summed (s) |", "|---|---:|---:|---:|---:|---:|---:|",
            *[f"| {n} | {k} | {sd} | {d} | {r} | {c:.0f} | {w:.0f} |"
              for n, k, c, w, r, sd, d in walls], ""]
    if skipped:
        page += ["Not run in this regeneration (the compute budget; see the discussion): "
                 + ", ".join(f"`{n}`" for n in skipped) + ".", ""]
    page += ["## The central claim, in counts", "",
             "Runs in which some drone was ever vertically above another (horizontal distance "
             "below the sum of the footprint radii); where there were any, the overlap time's "
             "median (interquartile range) over all the method's runs, and its maximum:", "",
             "| section | " + " | ".join(PAGE_COLUMNS) + " |",
             "|---|" + "---|" * len(PAGE_COLUMNS),
             *claims, "", goal_text, height, "", *sections, discussion]
    (DOCS / "results.md").write_text("\n".join(page) + "\n")
    print(json.dumps({n: {"runs": k, "ran": r, "sweep_wall_s": w}
                      for n, k, _, w, r, _, _ in walls}))
    print(f"wrote {DOCS / 'results.md'}")


if __name__ == "__main__":
    main()
