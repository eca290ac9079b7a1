"""The comparison command: one run per method, and a table that is the runs' own numbers."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from bullet_swarm.compare import COLUMNS, cell

REPO = Path(__file__).resolve().parent.parent


def test_compare_writes_table_equal_to_each_run_summary(tmp_path):
    out = tmp_path / "cmp"
    r = subprocess.run([sys.executable, "-m", "bullet_swarm.compare", "paper_motion_8",
                        "--avoidance", "orca2d", "none", "--duration", "3", "--no-video",
                        "--quiet", "--out", str(out)], capture_output=True, text=True,
                       cwd=REPO, timeout=600)
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(open(out / "comparison.csv")))
    assert [row["avoidance"] for row in rows] == ["orca2d", "none"]
    md = (out / "comparison.md").read_text().splitlines()
    for row in rows:
        summary = json.loads((out / row["avoidance"] / "summary.json").read_text())
        assert summary["avoidance"] == row["avoidance"] and summary["duration_s"] == \
            pytest.approx(3.0)
        md_row = next(line for line in md if line.startswith(f"| {row['avoidance']} |"))
        md_cells = [c.strip() for c in md_row.strip("|").split("|")][1:]
        for (key, _, scale, fmt), md_cell in zip(COLUMNS, md_cells):
            want = summary.get(key)
            got = row[key]
            assert (got == "" and want is None) or float(got) == pytest.approx(want, rel=1e-12)
            assert md_cell == cell(summary, key, scale, fmt)
    # The methods really differ where they must: none overlaps, orca2d does not.
    by = {row["avoidance"]: row for row in rows}
    assert float(by["none"]["vertical_overlap_time_s"]) > 0
    assert float(by["orca2d"]["vertical_overlap_time_s"]) == 0
    for name in ("compare_min_horizontal_distance.png", "compare_curve_distance.png"):
        assert (out / name).stat().st_size > 1000
