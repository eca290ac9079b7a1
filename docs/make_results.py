"""Generate docs/results.md from sweeps: ``python docs/make_results.py [--seeds 20]``.

For each scenario below, one sweep (:func:`bullet_swarm.sweep.run`, on the embedded Dask
cluster) runs the three avoidance methods over seeds 0 .. K-1, videos off. Every run's starts
carry a seeded placement error (``agents.jitter_m``, :data:`JITTER_M`); with particles, the
seed also draws the air particles. The page then gets, per scenario:

* a table: each metric's mean ± the half-width of its 95 % confidence interval over the seeds
  (the sweep's own statistics, bullet_swarm.sweep.stats), for every method;
* the central claim in counts: in how many runs each method has no vertical overlap at all,
  and the median and interquartile range of its overlap time;
* the distributions, one dot per run (a small PNG);
* one frame per method, from its *median run* (:func:`median_run`, a fixed rule), drawn again
  from that run's replay log at the moment of its closest horizontal approach.

Numbers come from the runs' summaries; nothing is typed by hand. The discussion at the end is
``docs/results_discussion.md``, copied verbatim. Sweeps resume: running the script again
reuses the finished runs in ``--work``. About 20 minutes on 2 cores for 20 seeds.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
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
from bullet_swarm.sweep.stats import describe

DOCS = Path(__file__).resolve().parent
REPO = DOCS.parent
OUT = DOCS / "results"
SCENARIOS = [
    ("paper_motion_8", "The paper's motion simulation: 8 point-mass agents, one direction."),
    ("paper_physics_4", "The paper's physics simulation: 4 quadrotors, two pairs in opposite "
                        "directions, air-particle downwash."),
    ("downwash_pair", "The paper's real-world demonstration: 2 quadrotors head-on where the "
                      "curve is vertical, with downwash."),
    ("crossing_16", "Ours: 16 agents on a figure-eight whose branches cross 0.6 m apart in "
                    "height."),
    ("faults_8", "An imperfect world: paper_motion_8 as quadrotors with particles, 1 cm "
                 "sensing noise, messages with 100 ms latency and 20 % loss, one drone turning "
                 "non-cooperative at 10 s and one losing a rotor at 30 s (its fall is "
                 "reported apart: a crashed drone leaves the overlap metric)."),
    ("windy_pair", "downwash_pair in a 1 m/s crosswind with light Dryden turbulence: the wake "
                   "drifts downwind."),
    ("mixed_6", "Mixed airframes: two 250 g quadrotors and four Crazyflies on crossing_16's "
                "figure-eight, each with its own ORCA radius and wake."),
]
METHODS = ("orca2d", "orca3d", "none")
METHOD_KEY = "avoidance.method"
#: Start placement error (std. dev., m) of every run: a few millimetres, far inside the
#: spacing of the starts, is enough to make point-mass runs differ from seed to seed.
JITTER_M = 0.003
#: The distributions drawn for every scenario (summary key, axis label, scale).
SPREAD_METRICS = (("vertical_overlap_time_s", "vertical-overlap time (s)", 1.0),
                  ("min_horizontal_distance_m", "min horizontal distance (m)", 1.0),
                  ("path_error_p95_m", "path error p95 (cm)", 100.0))
FRAME_SIZE = (640, 240)  # px: both views, side by side; palette PNGs of ~50 kB
PLOT_DPI = 80


def median_run(runs):
    """The representative run of one method: its runs ordered by vertical-overlap time, then
    p95 path error, then seed; the middle one (the lower of the two middle ones for an even
    count). ``runs`` is that method's rows of the sweep table."""
    ordered = runs.sort_values(["vertical_overlap_time_s", "path_error_p95_m", "seed"],
                               kind="mergesort")
    return ordered.iloc[(len(ordered) - 1) // 2]


def cell(stats, key: str, scale: float, fmt: str) -> str:
    """mean ± CI half-width, scaled ("-" where no run has the metric)."""
    row = stats[stats["metric"] == key]
    if row.empty or not np.isfinite(row["mean"].iloc[0]):
        return "-"
    mean, low, high = (float(row[c].iloc[0]) * scale for c in ("mean", "ci95_low", "ci95_high"))
    fmt = "{:.1f}" if fmt == "{:d}" else fmt           # a mean of counts is not an integer
    half = (high - low) / 2 if np.isfinite(high) else math.nan
    return f"{fmt.format(mean)} ± {fmt.format(half)}" if np.isfinite(half) else fmt.format(mean)


def overlap_counts(table, method: str) -> tuple[int, int, float, float, float, float]:
    """(runs with overlap, runs, median, first quartile, third quartile and maximum of the
    overlap time over all the method's runs)."""
    t = table[table[METHOD_KEY] == method]["vertical_overlap_time_s"].to_numpy(float)
    q1, med, q3 = np.percentile(t, [25, 50, 75])
    return int((t > 0).sum()), len(t), float(med), float(q1), float(q3), float(t.max())


def claim(table) -> str:
    """The central claim in counts, with the median and IQR of the overlap time."""
    lines = []
    for method in METHODS:
        k, n, med, q1, q3, top = overlap_counts(table, method)
        lines.append(f"- **{method}**: some vertical overlap in {k} of {n} runs, none in "
                     f"{n - k} of {n}; overlap time median {med:.2f} s, interquartile range "
                     f"{q1:.2f}–{q3:.2f} s, maximum {top:.2f} s.")
    return "\n".join(lines)


def claim_row(name: str, table) -> str:
    """The page's summary table: one scenario's overlap counts for every method."""
    cells = []
    for method in METHODS:
        k, n, med, q1, q3, top = overlap_counts(table, method)
        cells.append(f"{k} of {n}" + (f"; {med:.1f} s ({q1:.1f}–{q3:.1f}), max {top:.1f} s"
                                      if k else ""))
    return f"| {name} | " + " | ".join(cells) + " |"


def spread_plot(table, name: str, png: Path) -> None:
    """One dot per run, per method, for each of :data:`SPREAD_METRICS`; the mean and its
    95 % CI as a bar."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(SPREAD_METRICS), figsize=(10, 2.8), dpi=PLOT_DPI)
    rng = np.random.default_rng(0)  # the dots' horizontal scatter, for legibility only
    for ax, (key, label, scale) in zip(axes, SPREAD_METRICS):
        for i, method in enumerate(METHODS):
            y = table[table[METHOD_KEY] == method][key].to_numpy(float) * scale
            y = y[np.isfinite(y)]
            if not len(y):
                continue
            ax.scatter(i + rng.uniform(-0.15, 0.15, len(y)), y, s=9, alpha=0.6)
            st = describe(y.tolist())
            if st["n"] > 1:
                ax.errorbar(i + 0.3, st["mean"], yerr=st["mean"] - st["ci95_low"],
                            fmt="_", color="k", capsize=3)
        ax.set_xticks(range(len(METHODS)), METHODS)
        ax.set_title(label, fontsize=9)
        ax.tick_params(labelsize=8)
    fig.suptitle(f"{name}: one dot per seed; black: mean and 95 % CI", fontsize=9)
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)
    small_png(png)


def small_png(png: Path) -> None:
    """Rewrite a PNG with a 256-colour palette (a few times smaller, the same picture)."""
    from PIL import Image

    with Image.open(png) as im:
        im = im.convert("RGB").quantize(256)
    im.save(png, optimize=True)


def frame_png(run_dir: Path, t_s: float, png: Path) -> None:
    """The frame at ``t_s`` of a run, drawn again from its replay log at :data:`FRAME_SIZE`."""
    with tempfile.TemporaryDirectory() as tmp:
        video = bs.rerender(run_dir, size=FRAME_SIZE, start_s=max(0.0, t_s - 0.5),
                            end_s=t_s + 0.5, out=Path(tmp) / "frame.mp4", jobs=1)
        frames = list(iio.imiter(video))
    iio.imwrite(png, frames[len(frames) // 2])
    small_png(png)


@dataclass
class FinishedSweep:
    """A sweep finished earlier, read back from its folder (``--reuse``): the same three
    things :func:`section` takes from a :class:`bullet_swarm.sweep.SweepResult`."""

    folder: Path
    table: object
    aggregate: object

    @classmethod
    def read(cls, folder: Path) -> "FinishedSweep | None":
        """The sweep in ``folder`` if every run of it finished, else None."""
        if not (folder / "runs.parquet").is_file():
            return None
        table = sweep.read_table(folder)
        if len(table) == 0 or (table["status"] != "done").any():
            return None
        return cls(folder, table, sweep.aggregate(table, ["scenario", METHOD_KEY]))

    def run_dir(self, key: str) -> Path:
        return store.SweepFolder(self.folder).run_dir(key)


def section(name: str, what: str, result) -> tuple[str, str]:
    """A scenario's section of the page and its row of the summary table."""
    table = result.table
    table = table[table["status"] == "done"]
    agg = result.aggregate
    header = ["avoidance", "runs"] + [c[1] for c in COLUMNS]
    lines = [f"## {name}", "", what, ""]
    first = table.iloc[0]
    lines += [f"Model: {first['model']}, {int(first['agents'])} agents, "
              f"{first['duration_s']:.0f} s simulated; seeds 0–{int(table['seed'].max())}, "
              f"starts placed with a {1e3 * JITTER_M:.0f} mm seeded error. Each cell: mean ± "
              "half-width of the 95 % confidence interval over the seeds.", "",
              "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for method in METHODS:
        stats = agg[agg[METHOD_KEY] == method]
        runs = int((table[METHOD_KEY] == method).sum())
        lines.append("| " + " | ".join([method, str(runs)] + [cell(stats, k, s, f)
                                                              for k, _, s, f in COLUMNS]) + " |")
    lines += ["", claim(table), "",
              f"![{name}: distributions over the seeds]({OUT.name}/{name}_spread.png)", "",
              "Frames from each method's median run (ordered by vertical-overlap time, then "
              "p95 path error, then seed), at its closest horizontal approach:", ""]
    for method in METHODS:
        rep = median_run(table[table[METHOD_KEY] == method])
        t_s = float(rep["min_horizontal_distance_at_s"])
        png = OUT / f"{name}_{method}.png"
        frame_png(result.run_dir(rep["run"]), t_s, png)
        lines.append(f"![{name} {method}, seed {int(rep['seed'])}, t = {t_s:.1f} s]"
                     f"({OUT.name}/{png.name})")
        lines.append("")
        lines.append(f"*{method}, seed {int(rep['seed'])}, t = {t_s:.1f} s: vertical overlap "
                     f"{rep['vertical_overlap_time_s']:.2f} s, min horizontal distance "
                     f"{rep['min_horizontal_distance_m']:.3f} m.*")
        lines.append("")
    spread_plot(table, name, OUT / f"{name}_spread.png")
    return "\n".join(lines), claim_row(name, table)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20, help="seeds per method (0 .. K-1)")
    ap.add_argument("--work", type=Path, default=REPO / "videos" / "results",
                    help="where the sweeps go (their run folders stay there)")
    ap.add_argument("--reuse", action="store_true",
                    help="take a scenario's finished sweep in --work as it is, even if this "
                         "version of the code would key its runs differently (a new scenario "
                         "section changes every run's key); the summary table says which")
    args = ap.parse_args()
    OUT.mkdir(exist_ok=True)
    for old in OUT.glob("*.png"):  # the page's images are all rewritten below
        old.unlink()
    sections, claims, walls = [], [], []
    for name, what in SCENARIOS:
        spec = {"name": f"results_{name}", "scenarios": [name], "seeds": args.seeds,
                "set": {"agents.jitter_m": JITTER_M}, "grid": {METHOD_KEY: list(METHODS)}}
        t0 = time.perf_counter()
        result = FinishedSweep.read(args.work / name) if args.reuse else None
        if result is None:
            result = sweep.run(spec, out=args.work / name, progress=True)
            if result.failed or result.interrupted:
                raise SystemExit(f"{name}: sweep incomplete ({len(result.failed)} failed, "
                                 f"interrupted by {result.interrupted}): run again to resume")
            ran = result.ran
        else:
            ran = 0
        cpu = float(result.table["wall_time_s"].sum())
        walls.append((name, len(result.table), cpu, time.perf_counter() - t0, ran))
        text, row = section(name, what, result)
        sections.append(text)
        claims.append(row)
    discussion = (DOCS / "results_discussion.md").read_text()
    page = ["# Results", "",
            f"Generated by `python docs/make_results.py --seeds {args.seeds}` "
            f"({time.strftime('%Y-%m-%d')}) from one sweep per scenario "
            "(`bullet_swarm.sweep`); every number below comes from the runs' `summary.json`. "
            "A claim about a method is a count over seeds, with its spread, not one run.", "",
            "| scenario | runs | simulated by this call | simulation wall time, summed over "
            "the runs (s) |", "|---|---:|---:|---:|",
            *[f"| {n} | {k} | {r} | {c:.0f} |" for n, k, c, _, r in walls], "",
            "## The central claim, in counts", "",
            "Runs in which some drone was ever vertically above another (horizontal distance "
            "below the sum of the footprint radii); where there were any, the overlap time's "
            "median (interquartile range) over all the method's runs, and its maximum:", "",
            "| scenario | " + " | ".join(METHODS) + " |", "|---|" + "---|" * len(METHODS),
            *claims, "", *sections, discussion]
    (DOCS / "results.md").write_text("\n".join(page) + "\n")
    print(json.dumps({n: {"runs": k, "ran_now": r, "sweep_wall_s": round(w)}
                      for n, k, _, w, r in walls}))
    print(f"wrote {DOCS / 'results.md'}")


if __name__ == "__main__":
    main()
