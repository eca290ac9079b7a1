"""Generate docs/results.md from sweeps: ``python docs/make_results.py [--seeds 20]``.

For each section below, one sweep (:func:`bullet_swarm.sweep.run`, on the embedded Dask
cluster) runs the avoidance methods (:data:`METHODS`) over seeds 0 .. K-1, videos off. Every
run's starts carry a seeded placement error (``agents.jitter_m``, :data:`JITTER_M`); with
particles, the seed also draws the air particles. The page then gets, per section:

* a table: each metric's mean ± the half-width of its 95 % confidence interval over the seeds
  (:func:`bullet_swarm.sweep.stats.describe`), for every method;
* the central claim in counts: in how many runs each method has no vertical overlap at all,
  and the median and interquartile range of its overlap time;
* the distributions, one dot per run (a small PNG);
* one frame per method, from its *median run* (:func:`median_run`, a fixed rule), drawn again
  from that run's replay log at the moment of its closest horizontal approach.

One more sweep varies the height of ``crossing_16``'s crossing with quadrotors and particles
(:data:`HEIGHTS_M`, :data:`HEIGHT_CONFIGS`: every method, and 3D ORCA without the particles as
the wake-free reference); its lowest height is also the page's ``crossing_16_quadrotor``
section. Its plot gives p95 path error and worst altitude loss against the separation, and
:func:`goals` checks issue 17's goals on these runs and on ``downwash_pair``'s.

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
from bullet_swarm import sweep
from bullet_swarm.sweep import store
from bullet_swarm.compare import COLUMNS
from bullet_swarm.sweep.stats import CONFIDENCE, describe

DOCS = Path(__file__).resolve().parent
REPO = DOCS.parent
OUT = DOCS / "results"
METHODS = ("orca2d", "orca3d", "none", "wake")
METHOD_KEY = "avoidance.method"
DOWNWASH_KEY = "downwash.enabled"
HEIGHT_KEY = "curve.height_wave_m"
#: Start placement error (std. dev., m) of every run: a few millimetres, far inside the
#: spacing of the starts, is enough to make point-mass runs differ from seed to seed.
JITTER_M = 0.003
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
                  ("downwash_impulse_total_Ns", "downwash impulse received (mN·s)", 1e3,
                   "{:.1f}"),
                  ("wake_band_time_s", "time in a wake band (s)", 1.0, "{:.1f}"),
                  ("stalled_agents", "agents stalled > 10 s", 1.0, "{:.1f}"))
#: Issue 17's goals (docs/results.md, "Issue 17's goals"): wake's worst altitude loss at every
#: separation (m), its p95 path error at the largest against orca3d without particles (ratio).
GOAL_ALTITUDE_LOSS_M = 0.02
GOAL_P95_RATIO = 1.5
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
            mask &= (table[key] == value).to_numpy()
        return table[mask]


def method_configs(methods=METHODS) -> tuple[Config, ...]:
    return tuple(Config(m, {METHOD_KEY: m}) for m in methods)


#: The height sweep's configurations: every method with particles, 3D ORCA without.
HEIGHT_CONFIGS = tuple(Config(m, {METHOD_KEY: m, DOWNWASH_KEY: True}) for m in METHODS) + (
    Config("orca3d, no particles", {METHOD_KEY: "orca3d", DOWNWASH_KEY: False}),)
REFERENCE = HEIGHT_CONFIGS[-1]
#: The check of goals (1) and (2) at issue 17's run length when the height sweep is shorter:
#: the two ends of the sweep, the three configurations the goals compare.
CHECK_HEIGHTS_M = (HEIGHTS_M[0], HEIGHTS_M[-1])
CHECK_CONFIGS = (HEIGHT_CONFIGS[0], HEIGHT_CONFIGS[METHODS.index("wake")], REFERENCE)


@dataclass(frozen=True)
class Section:
    """A section of the page: a heading (also its sweep's folder), a base scenario, what it
    shows, the overrides its runs get beyond the jitter, and its rows."""

    name: str
    scenario: str
    what: str
    set: dict = field(default_factory=dict)
    configs: tuple[Config, ...] = method_configs()


SECTIONS = [
    Section("paper_motion_8", "paper_motion_8",
            "The paper's motion simulation: 8 point-mass agents, one direction."),
    Section("paper_physics_4", "paper_physics_4",
            "The paper's physics simulation: 4 quadrotors, two pairs in opposite directions, "
            "air-particle downwash."),
    Section("downwash_pair", "downwash_pair",
            "The paper's real-world demonstration: 2 quadrotors head-on where the curve is "
            "vertical, with downwash."),
    Section("crossing_16", "crossing_16",
            "Ours: 16 point-mass agents on a figure-eight whose branches cross 0.6 m apart in "
            "height (no particles: point masses have no rotors)."),
    Section("crossing_16_quadrotor", "crossing_16",
            "crossing_16 as Crazyflie quadrotors with air-particle downwash (the height "
            "sweep's lowest crossing, 0.6 m apart), with 3D ORCA without the particles as the "
            "wake-free reference.", set=HEIGHT_SET | {HEIGHT_KEY: HEIGHTS_M[0]},
            configs=HEIGHT_CONFIGS),
    Section("faults_8", "faults_8",
            "An imperfect world: paper_motion_8 as quadrotors with particles, 1 cm sensing "
            "noise, messages with 100 ms latency and 20 % loss, one drone turning "
            "non-cooperative at 10 s and one losing a rotor at 30 s (its fall is reported "
            "apart: a crashed drone leaves the overlap metric)."),
    Section("windy_pair", "windy_pair",
            "downwash_pair in a light wind (0.2 m/s along +x, in the curve's plane, from the "
            "upper drone towards the lower one, with light Dryden turbulence): the wake drifts "
            "downwind, onto the drone 2D ORCA keeps 0.3 m away."),
    Section("mixed_6", "mixed_6",
            "Mixed airframes: two 250 g quadrotors and four Crazyflies on crossing_16's "
            "figure-eight, each with its own ORCA radius and wake."),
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
    return f"| {name} | " + " | ".join(cells.get(m, "—") for m in METHODS) + " |"


def spread_plot(table, name: str, configs, png: Path) -> None:
    """One dot per run, per configuration, for each of :data:`SPREAD_METRICS`; the mean and
    its 95 % CI as a bar."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(SPREAD_METRICS), figsize=(11, 2.9), dpi=PLOT_DPI)
    rng = np.random.default_rng(0)  # the dots' horizontal scatter, for legibility only
    labels = [c.label.replace(", ", "\n") for c in configs]
    for ax, (key, label, scale) in zip(axes, SPREAD_METRICS):
        for i, c in enumerate(configs):
            y = values(c.rows(table), key) * scale
            if not len(y):
                continue
            ax.scatter(i + rng.uniform(-0.15, 0.15, len(y)), y, s=9, alpha=0.6)
            st = describe(y.tolist())
            if st["n"] > 1:
                ax.errorbar(i + 0.3, st["mean"], yerr=st["mean"] - st["ci95_low"],
                            fmt="_", color="k", capsize=3)
        ax.set_xticks(range(len(configs)), labels)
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


def section(sec: Section, result, seeds_note: str = "") -> tuple[str, str]:
    """A section of the page and its row of the summary table."""
    table = result.table
    table = table[table["status"] == "done"]
    if HEIGHT_KEY in table and HEIGHT_KEY in sec.set:
        table = table[table[HEIGHT_KEY] == sec.set[HEIGHT_KEY]]
    name, configs = sec.name, sec.configs
    header = ["avoidance", "runs"] + [c[1] for c in COLUMNS]
    lines = [f"## {name}", "", sec.what, ""]
    first = table.iloc[0]
    lines += [f"Model: {first['model']}, {int(first['agents'])} agents, "
              f"{first['duration_s']:.0f} s simulated; seeds 0–{int(table['seed'].max())}, "
              f"starts placed with a {1e3 * JITTER_M:.0f} mm seeded error.{seeds_note} Each "
              "cell: mean ± half-width of the 95 % confidence interval over the seeds.", "",
              "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for c in configs:
        rows = c.rows(table)
        lines.append("| " + " | ".join([c.label, str(len(rows))] + [cell(rows, k, s, f)
                                                                   for k, _, s, f in COLUMNS])
                     + " |")
    lines += ["", claim(table, configs), "",
              f"![{name}: distributions over the seeds]({OUT.name}/{name}_spread.png)", "",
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
        for c in HEIGHT_CONFIGS:
            st = [describe(values(c.rows(table[table[HEIGHT_KEY] == h]), key).tolist())
                  for h in HEIGHTS_M]
            mean = np.array([s["mean"] for s in st]) * scale
            if not np.isfinite(mean).any():
                continue
            low = np.array([s["ci95_low"] for s in st]) * scale
            high = np.array([s["ci95_high"] for s in st]) * scale
            line, = ax.plot(x, mean, marker="o", ms=3, label=c.label,
                            ls="--" if c is REFERENCE else "-")
            ax.fill_between(x, low, high, color=line.get_color(), alpha=0.2, lw=0)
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


def height_section(result) -> str:
    """The height sweep: its plot and one table per metric (configurations x separations)."""
    table = result.table
    table = table[table["status"] == "done"]
    n = sorted({len(c.rows(table[table[HEIGHT_KEY] == h])) for c in HEIGHT_CONFIGS
                for h in HEIGHTS_M})
    first = table.iloc[0]
    lines = ["## The crossing's height (crossing_16, quadrotors with particles)", "",
             f"crossing_16 as {first['model']}s ({int(first['agents'])} Crazyflies), "
             f"{first['duration_s']:.0f} s, `{HEIGHT_KEY}` = "
             + ", ".join(f"{h:g}" for h in HEIGHTS_M)
             + " m (the branches cross " + ", ".join(f"{separation_m(h):g}" for h in HEIGHTS_M)
             + f" m apart); {'/'.join(map(str, n))} seeds per cell; every method with the "
             "particles and 3D ORCA without them (the wake-free reference). Each cell: mean ± "
             "half-width of the 95 % CI.", "",
             f"![crossing_16: against the separation]({OUT.name}/{HEIGHT_SWEEP}.png)", ""]
    head = "| method | " + " | ".join(f"{separation_m(h):g} m" for h in HEIGHTS_M) + " |"
    for key, label, scale, fmt in HEIGHT_METRICS:
        lines += [f"**{label}**", "", head, "|---|" + "---|" * len(HEIGHTS_M)]
        for c in HEIGHT_CONFIGS:
            lines.append(f"| {c.label} | " + " | ".join(
                cell(c.rows(table[table[HEIGHT_KEY] == h]), key, scale, fmt)
                for h in HEIGHTS_M) + " |")
        lines.append("")
    height_plot(table, OUT / f"{HEIGHT_SWEEP}.png")
    return "\n".join(lines)


def welch(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    """The difference of the means a - b and its 95 % confidence interval (Welch)."""
    from scipy import stats

    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    d = float(a.mean() - b.mean())
    se = math.sqrt(va + vb)
    if se == 0.0:
        return d, d, d
    dof = (va + vb) ** 2 / (va ** 2 / (len(a) - 1) + vb ** 2 / (len(b) - 1))
    half = float(stats.t.ppf(0.5 + CONFIDENCE / 2, dof)) * se
    return d, d - half, d + half


def goals_1_2(table, heights) -> list[str]:
    """Issue 17's goals (1) and (2) on a height sweep's runs at ``heights``: the numbers, met or
    not."""
    wake, orca2d = HEIGHT_CONFIGS[METHODS.index("wake")], HEIGHT_CONFIGS[0]
    lines = [f"**(1) At every separation: wake's worst altitude loss ≤ "
              f"{100 * GOAL_ALTITUDE_LOSS_M:.0f} cm, and its p95 path error not worse than "
              "orca2d's.** The altitude loss is judged on the worst run of all the seeds and "
              "on the mean's 95 % CI; \"not worse\" means that the 95 % CI of the difference "
              "of the means (Welch) reaches zero or below.", "",
              "| separation | wake: altitude loss, mean (CI high) / worst run (cm) | ≤ 2 cm? | "
              "p95, wake − orca2d (cm), 95 % CI | not worse? |", "|---|---|---|---|---|"]
    all_met = True
    for h in heights:
        at = table[table[HEIGHT_KEY] == h]
        loss = values(wake.rows(at), "downwash_altitude_loss_max_m")
        st = describe(loss.tolist())
        worst = float(loss.max()) if len(loss) else math.nan
        loss_ok = bool(worst <= GOAL_ALTITUDE_LOSS_M)
        d, lo, hi = welch(values(wake.rows(at), "path_error_p95_m"),
                          values(orca2d.rows(at), "path_error_p95_m"))
        p95_ok = lo <= 0.0
        all_met &= loss_ok and p95_ok
        lines.append(f"| {separation_m(h):g} m | {100 * st['mean']:.2f} "
                     f"({100 * st['ci95_high']:.2f}) / {100 * worst:.2f} | "
                     f"{'yes' if loss_ok else f'no, by {100 * (worst - GOAL_ALTITUDE_LOSS_M):.2f} cm'}"
                     f" | {100 * d:+.1f} ({100 * lo:+.1f} to {100 * hi:+.1f}) | "
                     f"{'yes' if p95_ok else 'no'} |")
    lines += ["", f"Goal (1): **{'met' if all_met else 'not met'}**.", ""]
    top = table[table[HEIGHT_KEY] == heights[-1]]
    w = describe(values(wake.rows(top), "path_error_p95_m").tolist())
    r = describe(values(REFERENCE.rows(top), "path_error_p95_m").tolist())
    ratio = w["mean"] / r["mean"]
    lines += [f"**(2) At {separation_m(heights[-1]):g} m: wake's p95 path error within "
              f"{GOAL_P95_RATIO:g}× of orca3d without particles.** wake "
              f"{100 * w['mean']:.1f} cm (95 % CI {100 * w['ci95_low']:.1f}–"
              f"{100 * w['ci95_high']:.1f}), reference {100 * r['mean']:.1f} cm "
              f"({100 * r['ci95_low']:.1f}–{100 * r['ci95_high']:.1f}): ratio of the means "
              f"{ratio:.2f}× (from the CIs' ends: {w['ci95_low'] / r['ci95_high']:.2f}–"
              f"{w['ci95_high'] / r['ci95_low']:.2f}×). Goal (2): "
              f"**{'met' if ratio <= GOAL_P95_RATIO else 'not met'}**"
              + ("" if ratio <= GOAL_P95_RATIO else
                 f", by {ratio / GOAL_P95_RATIO:.2f}× the allowed ratio") + ".", ""]
    return lines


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


def goals(height, pair, check=None) -> str:
    """Issue 17's three goals checked on the runs: what each asks, the numbers, met or not;
    with ``check`` (the 60 s runs at the two ends), goals (1) and (2) again on those."""
    table = height.table[height.table["status"] == "done"]
    lines = ["## Issue 17's goals, checked on these runs", ""]
    lines += goals_1_2(table, HEIGHTS_M)
    pt = pair.table[pair.table["status"] == "done"]
    pw = values(pt[pt[METHOD_KEY] == "wake"], "downwash_impulse_total_Ns")
    p2 = describe(values(pt[pt[METHOD_KEY] == "orca2d"], "downwash_impulse_total_Ns").tolist())
    sw = describe(pw.tolist())
    ok = sw["mean"] <= p2["ci95_high"]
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
                  f"The height sweep above runs {table['duration_s'].iloc[0]:.0f} s a run (the "
                  f"compute budget); this sweep repeats the two ends ({', '.join(f'{separation_m(h):g}' for h in CHECK_HEIGHTS_M)} m "
                  f"apart) at {first['duration_s']:.0f} s, {'/'.join(map(str, n))} seeds, for "
                  "the three configurations the goals compare. Each cell: mean ± half-width of "
                  "the 95 % CI.", ""]
        lines += check_rows(ct, CHECK_HEIGHTS_M)
        lines += [line.replace("**(1) At every separation:", "**(1) At these separations:")
                  for line in goals_1_2(ct, CHECK_HEIGHTS_M)]
    return "\n".join(lines)


def spec_of(sec: Section, seeds: int) -> dict:
    return {"name": f"results_{sec.name}", "scenarios": [sec.scenario], "seeds": seeds,
            "set": {"agents.jitter_m": JITTER_M} | sec.set,
            "grid": {METHOD_KEY: [c.where[METHOD_KEY] for c in sec.configs]}}


def height_spec(seeds: int, duration_s: float | None = None) -> dict:
    fixed = {"agents.jitter_m": JITTER_M} | HEIGHT_SET
    if duration_s:
        fixed["duration_s"] = duration_s
    return {"name": f"results_{HEIGHT_SWEEP}", "scenarios": ["crossing_16"], "seeds": seeds,
            "set": fixed,
            "grid": {HEIGHT_KEY: list(HEIGHTS_M)},
            "cases": [dict(c.where) for c in HEIGHT_CONFIGS],
            "plots": {"x": HEIGHT_KEY, "metrics": [m[0] for m in HEIGHT_METRICS]}}


def check_spec(seeds: int) -> dict:
    return {"name": f"results_{CHECK_SWEEP}", "scenarios": ["crossing_16"], "seeds": seeds,
            "set": {"agents.jitter_m": JITTER_M} | HEIGHT_SET,
            "grid": {HEIGHT_KEY: list(CHECK_HEIGHTS_M)},
            "cases": [dict(c.where) for c in CHECK_CONFIGS]}


def obtain(name: str, spec: dict, work: Path, reuse: bool, walls: list):
    """A sweep's result: read back (``--reuse``) or run (resuming what is in ``work``)."""
    t0 = time.perf_counter()
    result = FinishedSweep.read(work / name) if reuse else None
    timing = work / name / WALL_FILE
    if result is None:
        result = sweep.run(spec, out=work / name, progress=True)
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
    walls.append((name, len(result.table), cpu, last.get("sweep_wall_s", math.nan),
                  last.get("ran", 0)))
    return result


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20, help="seeds per method (0 .. K-1)")
    ap.add_argument("--seeds-for", nargs="*", default=[], metavar="SWEEP=K",
                    help="fewer (or more) seeds for these sweeps only, e.g. swarm_1024=5; "
                         "the page says so where it shows them")
    ap.add_argument("--swarm-duration-s", type=float, default=None,
                    help="simulated time of swarm_1024's runs (default: the scenario's)")
    ap.add_argument("--height-duration-s", type=float, default=None,
                    help="simulated time of the height sweep's runs (default: "
                         f"{HEIGHT_SET['duration_s']:g} s, issue 17's)")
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
    args = ap.parse_args()
    seeds_for = {k: int(v) for k, v in (a.split("=") for a in args.seeds_for)}
    walls = []
    sweeps = {}
    plan = [(HEIGHT_SWEEP, height_spec(seeds_for.get(HEIGHT_SWEEP, args.seeds),
                                       args.height_duration_s))]
    short = args.height_duration_s and args.height_duration_s != HEIGHT_SET["duration_s"]
    if short:
        plan.append((CHECK_SWEEP, check_spec(seeds_for.get(CHECK_SWEEP, args.seeds))))
    for sec in SECTIONS:
        if sec.name == "crossing_16_quadrotor":
            continue                       # the height sweep's lowest crossing
        spec = spec_of(sec, seeds_for.get(sec.name, args.seeds))
        if sec.name == "swarm_1024" and args.swarm_duration_s:
            spec["set"]["duration_s"] = args.swarm_duration_s
        plan.append((sec.name, spec))
    if args.only is not None:
        for name, spec in plan:
            if name in args.only:
                obtain(name, spec, args.work, args.reuse, walls)
        print(json.dumps({n: {"runs": k, "ran": r, "sweep_wall_s": w, "cpu_s": c}
                          for n, k, c, w, r in walls}))
        return
    for name, spec in plan:
        sweeps[name] = obtain(name, spec, args.work, args.reuse, walls)
    OUT.mkdir(exist_ok=True)
    for old in OUT.glob("*.png"):  # the page's images are all rewritten below
        old.unlink()
    sections, claims = [], []
    for sec in SECTIONS:
        result = sweeps[HEIGHT_SWEEP if sec.name == "crossing_16_quadrotor" else sec.name]
        source = HEIGHT_SWEEP if sec.name == "crossing_16_quadrotor" else sec.name
        note = ""
        if source in seeds_for or (sec.name == "swarm_1024" and args.swarm_duration_s):
            note = (" Fewer seeds or a shorter run than the other sections: the compute budget "
                    "of this regeneration (see the discussion).")
        text, row = section(sec, result, note)
        sections.append(text)
        claims.append(row)
    height = height_section(sweeps[HEIGHT_SWEEP])
    goal_text = goals(sweeps[HEIGHT_SWEEP], sweeps["downwash_pair"], sweeps.get(CHECK_SWEEP))
    discussion = (DOCS / "results_discussion.md").read_text()
    command = f"python docs/make_results.py --seeds {args.seeds}" + (
        f" --height-duration-s {args.height_duration_s:g}" if args.height_duration_s else "") + (
        " --seeds-for " + " ".join(args.seeds_for) if args.seeds_for else "") + (
        f" --swarm-duration-s {args.swarm_duration_s:g}" if args.swarm_duration_s else "")
    page = ["# Results", "",
            f"Generated by `{command}` ({time.strftime('%Y-%m-%d')}) from one sweep per "
            "section (`bullet_swarm.sweep`); every number below comes from the runs' "
            "`summary.json`" + (f", simulated by the code of commit {args.runs_from}"
                                if args.runs_from else "") + ". A claim about a method is a "
            "count over seeds, with its spread, not one run. Methods: `orca2d` (the paper's, infinitely tall cylinders), `orca3d` "
            "(spheres), `none`, and `wake` (ours, docs/method.md §3.6: the forbidden region "
            "is the wake's cone within a band below the upper drone).", "",
            "| sweep | runs | runs simulated by this script's calls to it, all of them | "
            "simulation wall time, summed over the runs (s) | the calls' wall time, summed (s) |", "|---|---:|---:|---:|---:|",
            *[f"| {n} | {k} | {r} | {c:.0f} | {w:.0f} |" for n, k, c, w, r in walls], "",
            "## The central claim, in counts", "",
            "Runs in which some drone was ever vertically above another (horizontal distance "
            "below the sum of the footprint radii); where there were any, the overlap time's "
            "median (interquartile range) over all the method's runs, and its maximum:", "",
            "| section | " + " | ".join(METHODS) + " |", "|---|" + "---|" * len(METHODS),
            *claims, "", goal_text, height, "", *sections, discussion]
    (DOCS / "results.md").write_text("\n".join(page) + "\n")
    print(json.dumps({n: {"runs": k, "ran": r, "sweep_wall_s": w} for n, k, _, w, r in walls}))
    print(f"wrote {DOCS / 'results.md'}")


if __name__ == "__main__":
    main()
