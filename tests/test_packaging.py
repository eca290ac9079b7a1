"""What a user meets before any simulation: the extras (the core imports none of them; a
missing one is one line naming the pip command, exit 2), the command lines' help (every flag
says its default), no third-party banner, the packaged sweep specs, the version in one place,
the licence and the citation."""

import argparse
import csv
import json
import re
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest

import bullet_swarm
from bullet_swarm import extras, resources

REPO = Path(__file__).resolve().parents[1]
#: Every module an extra brings: blocked, the core must still run.
EXTRA_MODULES = sorted({m for mods in extras.EXTRAS.values() for m in mods})
BLOCK = "import sys\nfor m in {mods!r}:\n    sys.modules[m] = None  # as if not installed\n"


def run_python(code: str, cwd: Path, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout)


def test_the_extras_are_pyprojects():
    """extras.EXTRAS names the modules of pyproject.toml's extras, one entry per extra."""
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    optional = project["optional-dependencies"]
    assert set(extras.EXTRAS) <= set(optional)
    core = " ".join(project["dependencies"]).lower()
    for extra, modules in extras.EXTRAS.items():
        assert not any(m in core for m in modules), (extra, core)  # not in the core too
    assert "dask[distributed]" in " ".join(optional["sweep"])
    # test includes every extra's packages (the tests cover them all)
    assert set(re.findall(r"bullet_swarm\[([\w,]+)\]", " ".join(optional["test"]))[0]
               .split(",")) >= {"plots", "sweep", "viz", "rl", "docs", "fly"}
    # all: every extra a user runs
    assert set(re.findall(r"bullet_swarm\[([\w,]+)\]", " ".join(optional["all"]))[0]
               .split(",")) == {"plots", "sweep", "viz", "rl", "fly"}
    assert "matplotlib" not in core   # the PNG plots are the plots extra


@pytest.mark.slow
def test_the_core_runs_and_saves_without_any_extra(tmp_path):
    """The API's saved run without any extra: everything but the PNG plots, and the one
    line saying they were skipped, in the summary and once as a warning."""
    code = BLOCK.format(mods=EXTRA_MODULES) + textwrap.dedent("""
        import bullet_swarm as bs
        r = bs.simulate(bs.load("paper_motion_8", {"duration_s": 1.0}), out="run", video=False)
        print(sorted(p.name for p in r.out_dir.iterdir()))
        print(r.summary["plots"], r.summary["plots_skipped"])
        assert all(sys.modules.get(m) is None for m in %r)
    """ % EXTRA_MODULES)
    proc = run_python(code, tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "summary.json" in proc.stdout and "trajectory.npz" in proc.stdout
    assert ".png" not in proc.stdout
    line = 'PNG plots skipped: the \'plots\' extra is not installed (no module matplotlib): ' \
        'pip install "bullet_swarm[plots]"'
    assert f"[] {line}" in proc.stdout and proc.stderr.count(line) == 1


#: The line a command prints without the plots extra (bullet_swarm.extras.plots_skipped).
PLOTS_SKIPPED = ('bullet_swarm: PNG plots skipped: the \'plots\' extra is not installed (no '
                 'module matplotlib): pip install "bullet_swarm[plots]"')
#: Run a command line's module as ``python -m`` does, with matplotlib unimportable.
COMMAND = BLOCK.format(mods=["matplotlib"]) + textwrap.dedent("""
    import runpy
    sys.argv = ["bullet_swarm"] + {argv!r}
    try:
        runpy.run_module({module!r}, run_name="__main__")
    finally:   # nothing of matplotlib was imported (the block stays in place)
        assert [m for m in sys.modules if m.startswith("matplotlib")] == ["matplotlib"]
        assert sys.modules["matplotlib"] is None
""")


@pytest.mark.slow
def test_without_matplotlib_a_run_writes_everything_else_and_says_so_in_one_line(tmp_path):
    """A run without the plots extra: video, trajectory, replay and summary written as
    always, no PNG, exit 0, and one line on stderr saying the plots were skipped and the pip
    command (the summary keeps it). Before the plots were an extra, the same run died of
    the ImportError as its plots were drawn."""
    proc = run_python(COMMAND.format(module="bullet_swarm.run", argv=[
        "paper_motion_8", "--duration", "1", "--fps", "5", "--quiet", "--out", "run"]),
        tmp_path)
    assert proc.returncode == 0, proc.stderr
    run = tmp_path / "run"
    names = {p.name for p in run.iterdir()}
    assert {"video.mp4", "trajectory.npz", "replay.npz", "summary.json",
            "scenario.json"} <= names and not any(n.endswith(".png") for n in names)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["video"]["status"] == "ok" and summary["video"]["frames"] == 6
    assert summary["ticks"] == 20 and summary["plots"] == []
    assert f"bullet_swarm: {summary['plots_skipped']}" == PLOTS_SKIPPED
    assert [line for line in proc.stderr.splitlines() if "plots" in line] == [PLOTS_SKIPPED]


@pytest.mark.slow
def test_without_matplotlib_a_comparison_writes_its_tables_and_runs_and_says_so_once(
        tmp_path):
    """compare without the plots extra: the table (Markdown and CSV), every method's run
    folder with its video, no PNG anywhere, and the one line once for all of them."""
    proc = run_python(COMMAND.format(module="bullet_swarm.compare", argv=[
        "paper_motion_8", "--avoidance", "orca2d", "none", "--duration", "1", "--fps", "5",
        "--quiet", "--out", "cmp"]), tmp_path)
    assert proc.returncode == 0, proc.stderr
    cmp = tmp_path / "cmp"
    with open(cmp / "comparison.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["avoidance"] for r in rows] == ["orca2d", "none"]
    for method in ("orca2d", "none"):
        summary = json.loads((cmp / method / "summary.json").read_text())
        assert summary["avoidance"] == method and summary["video"]["status"] == "ok"
        assert (cmp / method / "trajectory.npz").is_file()
        assert f"| {method} |" in (cmp / "comparison.md").read_text()
    assert list(cmp.rglob("*.png")) == []
    assert [line for line in proc.stderr.splitlines() if "plots" in line] == [PLOTS_SKIPPED]


def test_the_skipped_line_names_the_pip_command_and_is_none_when_installed(monkeypatch):
    assert extras.plots_skipped() is None   # the test extra brings matplotlib
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    line = extras.plots_skipped()
    assert line is not None and "\n" not in line and line.startswith("PNG plots skipped")
    assert line.endswith('pip install "bullet_swarm[plots]"') and "matplotlib" in line
    with pytest.raises(SystemExit) as stop:    # the figure scripts' check
        extras.require_or_exit("plots", "this figure")
    assert str(stop.value).startswith("error: this figure needs the 'plots' extra")


@pytest.mark.parametrize("extra", sorted(extras.EXTRAS))
def test_a_missing_extra_is_one_line_naming_the_pip_command(extra, monkeypatch):
    monkeypatch.setitem(sys.modules, extras.EXTRAS[extra][0], None)
    with pytest.raises(extras.MissingExtra) as err:
        extras.require(extra, "this job")
    text = str(err.value)
    assert "\n" not in text and text.endswith(f'pip install "bullet_swarm[{extra}]"')
    assert extras.EXTRAS[extra][0] in text


def test_reading_a_sweep_needs_pandas_and_pyarrow_only_and_says_so_in_one_line(
        tmp_path, monkeypatch):
    """sweep.read_table and sweep.aggregate (for scripts over finished sweeps) check the part
    of the sweep extra they use: without Dask they read and aggregate a table; without
    pandas, or pyarrow for the Parquet file, the one line naming the pip command."""
    import pandas as pd

    from bullet_swarm import sweep
    from bullet_swarm.sweep.table import TABLE_STEM

    frame = pd.DataFrame({"run": ["a", "b", "c"], "scenario": ["s"] * 3, "seed": [0, 1, 2],
                          "status": ["done", "done", "failed"], "error": [None, None, "x"],
                          "min_gap_m": [0.25, 0.75, 9.0]})
    frame.to_parquet(tmp_path / f"{TABLE_STEM}.parquet", index=False)
    with monkeypatch.context() as m:
        for module in ("dask", "distributed"):
            m.setitem(sys.modules, module, None)
        table = sweep.read_table(tmp_path)
        agg = sweep.aggregate(table, ["scenario"])
    assert table["min_gap_m"].tolist() == [0.25, 0.75, 9.0]
    row = agg.set_index("metric").loc["min_gap_m"]  # the failed run left out
    assert row["n"] == 2 and row["mean"] == pytest.approx(0.5)
    for blocked, calls in (("pandas", (lambda: sweep.read_table(tmp_path),
                                       lambda: sweep.aggregate(table, ["scenario"]))),
                           ("pyarrow", (lambda: sweep.read_table(tmp_path),))):
        with monkeypatch.context() as m:
            m.setitem(sys.modules, blocked, None)
            for call in calls:
                with pytest.raises(extras.MissingExtra) as err:
                    call()
                text = str(err.value)
                assert "\n" not in text and f"no module {blocked}" in text
                assert text.endswith('pip install "bullet_swarm[sweep]"')
    # a job's modules are the extra's own: a name outside it is a programming error
    with pytest.raises(ValueError, match="not polars"):
        extras.require("sweep", "this job", ("pandas", "polars"))


@pytest.mark.slow
def test_a_sweep_without_the_extra_exits_2_with_one_line_and_writes_nothing(tmp_path):
    code = BLOCK.format(mods=extras.EXTRAS["sweep"]) + textwrap.dedent("""
        from bullet_swarm.sweep.__main__ import main
        sys.exit(main(["example", "--out", "sw"]))
    """)
    proc = run_python(code, tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].endswith('pip install "bullet_swarm[sweep]"'), lines
    assert list(tmp_path.iterdir()) == []
    # the dry run needs no extra: it validates the packaged spec and counts its runs
    dry = run_python(code.replace('"sw"]', '"sw", "--dry-run"]'), tmp_path)
    assert dry.returncode == 0, dry.stderr
    assert re.search(r"sweep downwash_pair_methods: 40 runs", dry.stdout)


def test_packaged_sweep_specs_are_found_by_name_like_scenarios():
    from bullet_swarm.sweep import load_spec

    assert resources.sweep_names() == ["example"]
    by_name, by_path = load_spec("example"), load_spec(REPO / "sweeps" / "example.toml")
    assert by_name == by_path
    with pytest.raises(bullet_swarm.ScenarioError, match="packaged specs .by name.: example"):
        load_spec("exampel")


def _parsers(monkeypatch) -> dict[str, argparse.ArgumentParser]:
    """Each command line's parser, caught as it parses (nothing runs)."""
    from bullet_swarm import compare, render, run
    from bullet_swarm.fly import __main__ as fly_main
    from bullet_swarm.sweep import __main__ as sweep_main

    class Caught(Exception):
        pass

    def catch(self, *args, **kwargs):
        raise Caught(self)

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", catch)
    parsers = {}
    for name, module in (("run", run), ("compare", compare), ("render", render),
                         ("sweep", sweep_main), ("fly", fly_main)):
        with pytest.raises(Caught) as caught:
            module.main(["x"])
        parsers[name] = caught.value.args[0]
    return parsers


def test_every_flag_of_every_command_line_says_what_it_does_and_its_default(monkeypatch):
    parsers = _parsers(monkeypatch)
    assert set(parsers) == {"run", "compare", "render", "sweep", "fly"}
    for name, parser in parsers.items():
        for action in parser._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            assert action.help and len(action.help) > 10, (name, action.dest)
            if action.option_strings:
                assert "default" in action.help, (name, action.option_strings)
    run_flags = {s for a in parsers["run"]._actions for s in a.option_strings}
    assert {"--avoidance", "--seed", "--solver", "--model"} <= run_flags


def test_the_readme_lists_every_flag(monkeypatch):
    readme = (REPO / "README.md").read_text()
    for name, parser in _parsers(monkeypatch).items():
        for action in parser._actions:
            for flag in action.option_strings:
                if flag.startswith("--") and flag != "--help":
                    assert f"`{flag}" in readme, (name, flag)


@pytest.mark.slow
def test_no_pybullet_banner_on_either_stream(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "bullet_swarm.run", "paper_motion_8",
                           "--duration", "0.5", "--no-video", "--quiet", "--out", "run"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "" and "build time" not in proc.stderr, (proc.stdout, proc.stderr)
    # the baseline: PyBullet imported directly prints it (so the check above can fail)
    direct = run_python("import pybullet", tmp_path)
    assert "build time" in direct.stdout + direct.stderr


def test_the_version_is_written_once():
    from importlib.metadata import version

    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    assert "version" not in project and "version" in project["dynamic"]
    assert version("bullet_swarm") == bullet_swarm.__version__
    citation = (REPO / "CITATION.cff").read_text()
    assert re.search(r"^version: (\S+)$", citation, re.M).group(1) == bullet_swarm.__version__
    changelog = (REPO / "CHANGELOG.md").read_text()
    assert f"## [{bullet_swarm.__version__}]" in changelog


def test_the_licence_is_the_declared_one():
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    assert project["license"] == "MIT" and project["license-files"] == ["LICENSE"]
    text = (REPO / "LICENSE").read_text()
    assert text.startswith("MIT License") and "WITHOUT WARRANTY OF ANY KIND" in text
    assert re.search(r"^license: MIT$", (REPO / "CITATION.cff").read_text(), re.M)


@pytest.mark.slow
def test_without_matplotlib_a_sweep_writes_its_tables_and_loses_no_earlier_plot(
        tmp_path, monkeypatch):
    """A sweep without the plots extra: its table and aggregates, no PNG (its runs are not
    asked for theirs either), and the one line in its result (the command prints it); with
    matplotlib the same folder gets its plots without running again, and a later collection
    without it keeps them (nothing written is lost)."""
    from bullet_swarm import sweep

    base = tmp_path / "tiny.toml"
    base.write_text('name = "tiny"\nduration_s = 1.0\n[agents]\ncount = 2\njitter_m = 0.01\n')
    spec = {"name": "noplots", "scenarios": [str(base)], "seeds": 1, "run_plots": True,
            "grid": {"mpc.N": [8, 12]}}
    out = tmp_path / "sw"
    with monkeypatch.context() as m:
        m.setitem(sys.modules, "matplotlib", None)
        first = sweep.run(spec, out, workers=1, progress=False)
    assert first.ran == 2 and not first.failed and first.plots == []
    assert f"bullet_swarm: {first.plots_skipped}" == PLOTS_SKIPPED
    assert len(sweep.read_table(out)) == 2 and (out / "aggregate.md").is_file()
    assert list(out.rglob("*.png")) == []
    again = sweep.run(spec, out, workers=1, progress=False)
    assert again.ran == 0 and again.plots_skipped is None and len(again.plots) == 3
    with monkeypatch.context() as m:
        m.setitem(sys.modules, "matplotlib", None)
        third = sweep.run(spec, out, workers=1, progress=False)
    assert third.ran == 0 and third.plots == [] and third.plots_skipped is not None
    assert sorted(out.rglob("*.png")) == sorted(again.plots)
