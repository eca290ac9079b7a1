"""docs/make_results.py's check of the flight goals (the crossing, the anchors' factor, the
wind, no deadlock, 2D ORCA's guarantee with compensation on) on hand-built sweep tables whose
verdicts are worked out here: each goal once met and once missed, by the one figure that
decides it."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

pd = pytest.importorskip("pandas")

SEEDS = 8


@pytest.fixture(scope="module")
def mr():
    path = Path(__file__).resolve().parents[1] / "docs" / "make_results.py"
    spec = importlib.util.spec_from_file_location("make_results", path)
    module = importlib.util.module_from_spec(spec)
    saved = sys.modules.get("make_results")
    sys.modules["make_results"] = module  # its dataclasses look their module up
    try:
        spec.loader.exec_module(module)
        yield module
    finally:
        if saved is None:
            sys.modules.pop("make_results", None)
        else:
            sys.modules["make_results"] = saved


def rows(config, n=SEEDS, height=None, **metrics) -> list[dict]:
    """``n`` runs of one configuration; each metric a value or a list of ``n`` values."""
    out = []
    for i in range(n):
        row = {"run": f"{config.label}-{height}-{i}", "seed": i, "status": "done",
               "duration_s": 30.0, **config.where}
        if height is not None:
            row["curve.height_wave_m"] = height
        for key, v in metrics.items():
            row[key] = v[i] if isinstance(v, (list, np.ndarray)) else v
        out.append(row)
    return out


def spread(centre, rel=0.05, n=SEEDS):
    """n values around ``centre`` (a deterministic ± rel spread, so the bootstrap has
    something to resample)."""
    return list(centre * (1 + rel * np.linspace(-1, 1, n)))


def height_table(mr, comp_loss=0.01, comp_p95=0.07, paper_orca3d_loss=0.9,
                 mellinger_ref_p95=0.07, paper_ref_p95=0.07, bad_run=None):
    """A height sweep: every configuration at every height; orca3d compensated loses
    ``comp_loss`` with p95 ``comp_p95``; the other methods lose decimetres (p95 3x the
    reference's). ``bad_run``: (height, loss) of one compensated orca3d run."""
    out = []
    for h in mr.HEIGHTS_M:
        for c in mr.HEIGHT_CONFIGS:
            if c is mr.REFERENCE:
                out += rows(c, height=h, path_error_p95_m=spread(paper_ref_p95),
                            downwash_altitude_loss_max_m=0.0, altitude_loss_run_max_m=0.004)
            elif c is mr.REFERENCE_MELLINGER:
                out += rows(c, height=h, path_error_p95_m=spread(mellinger_ref_p95),
                            downwash_altitude_loss_max_m=0.0, altitude_loss_run_max_m=0.004)
            elif c.label == "orca3d, compensated":
                loss = spread(comp_loss)
                if bad_run is not None and bad_run[0] == h:
                    loss[3] = bad_run[1]
                out += rows(c, height=h, path_error_p95_m=spread(comp_p95),
                            downwash_altitude_loss_max_m=loss, altitude_loss_run_max_m=loss)
            else:
                loss = paper_orca3d_loss if c.label == "orca3d" else 0.5
                out += rows(c, height=h, path_error_p95_m=spread(0.21),
                            downwash_altitude_loss_max_m=spread(loss),
                            altitude_loss_run_max_m=spread(loss))
    return pd.DataFrame(out)


def test_the_crossing_goal_is_met_by_one_method_at_every_separation(mr):
    lines, ok = mr.crossing_goal(height_table(mr), mr.HEIGHTS_M)
    assert ok
    assert "met by orca3d, compensated" in "\n".join(lines)


def test_one_run_above_2_cm_at_one_separation_misses_the_crossing_goal(mr):
    # the worst run of all the seeds is judged, not the mean (which stays at 1.3 cm)
    lines, ok = mr.crossing_goal(height_table(mr, bad_run=(0.5, 0.031)), mr.HEIGHTS_M)
    assert not ok
    text = "\n".join(lines)
    assert "not met" in text and "1 m: none" in text and "0.6 m: orca3d, compensated" in text


def test_the_crossing_goal_compares_with_the_reference_on_the_same_loop(mr):
    # compensated p95 12 cm: 1.2x the Mellinger loop's reference (10 cm), 2.4x the paper
    # loop's (5 cm); only the same loop's comparison is the goal's
    table = height_table(mr, comp_p95=0.12, mellinger_ref_p95=0.10, paper_ref_p95=0.05)
    assert mr.crossing_goal(table, mr.HEIGHTS_M)[1]
    # ... and one 1.8x above its own loop's reference misses it
    table = height_table(mr, comp_p95=0.18, mellinger_ref_p95=0.10, paper_ref_p95=0.20)
    assert not mr.crossing_goal(table, mr.HEIGHTS_M)[1]


def test_the_anchor_factor_is_a_ratio_of_medians_with_its_interval(mr):
    lines, ok = mr.anchor_goal(height_table(mr, comp_loss=0.01, paper_orca3d_loss=0.9))
    assert ok and "90.0× less" in "\n".join(lines)
    # 3.6x less: the point estimate and the interval above 1/4
    assert not mr.anchor_goal(height_table(mr, comp_loss=0.25, paper_orca3d_loss=0.9))[1]


def pair_tables(mr, comp_loss=0.01, comp_impulse=0.05, still_orca2d_impulse=0.10,
                comp_push=None):
    """The crosswind and still-air sections; the shipped method loses ``comp_loss`` below
    the curve and, with ``comp_push``, that much to the push against its twins."""
    configs = mr.quadrotor_configs()
    cross, still = [], []
    for c in configs:
        if c.label == mr.SHIPPED_METHOD:
            twins = {} if comp_push is None else {mr.PUSH_KEY: spread(comp_push)}
            cross += rows(c, downwash_altitude_loss_max_m=spread(comp_loss),
                          downwash_impulse_total_Ns=spread(comp_impulse), **twins)
        else:
            cross += rows(c, downwash_altitude_loss_max_m=spread(0.3),
                          downwash_impulse_total_Ns=spread(0.01))
        still += rows(c, downwash_altitude_loss_max_m=spread(0.1),
                      downwash_impulse_total_Ns=spread(still_orca2d_impulse
                                                       if c.label == "orca2d" else 0.01))
    return pd.DataFrame(cross), pd.DataFrame(still)


def test_the_wind_goal_needs_both_the_loss_and_the_impulse(mr):
    assert mr.wind_goal(*pair_tables(mr))[1]
    # 1.5x orca2d's still-air impulse: not non-inferior at the 1.1 margin
    lines, ok = mr.wind_goal(*pair_tables(mr, comp_impulse=0.15))
    assert not ok and "1.50×" in "\n".join(lines)
    assert "flies in the wake" in lines[-2]          # the reason a stacking method misses
    # 3 cm of loss: the loss fails though the impulse is half
    lines, ok = mr.wind_goal(*pair_tables(mr, comp_loss=0.03))
    assert not ok and "flies in the wake" not in lines[-2]


def test_the_wind_goal_judges_the_push_against_the_twin_where_there_is_one(mr):
    # 3 cm below the curve, of which the push costs 0.5 cm: met, both figures shown
    lines, ok = mr.wind_goal(*pair_tables(mr, comp_loss=0.03, comp_push=0.005))
    row = next(line for line in lines if line.startswith(f"| {mr.SHIPPED_METHOD} |"))
    assert ok and "| 0.50 / 0.53 | 3.00 / 3.15 | yes |" in row
    # the push itself costs 3 cm: missed, though the curve figure is 1 cm
    lines, ok = mr.wind_goal(*pair_tables(mr, comp_loss=0.01, comp_push=0.03))
    assert not ok
    assert "| 3.00 / 3.15 | 1.00 / 1.05 | no |" in "\n".join(lines)


def sections_with(mr, stall=None, overlap=None, overlap_label="orca2d, compensated",
                  stall_label="orca3d, compensated"):
    """Two sections (the page's quadrotor rows); ``stall`` / ``overlap``: one run's figure
    in the second section (the stall in ``stall_label``'s row, the overlap in
    ``overlap_label``'s)."""
    configs = mr.quadrotor_configs()
    out = {}
    for name in ("downwash_pair", "mixed_6"):
        table = []
        for c in configs:
            s = [3.0] * SEEDS
            o = [0.0] * SEEDS
            if name == "mixed_6" and stall is not None and c.label == stall_label:
                s[5] = stall
            if name == "mixed_6" and overlap is not None and c.label == overlap_label:
                o[2] = overlap
            table += rows(c, progress_stall_max_s=s, vertical_overlap_time_s=o)
        out[name] = (pd.DataFrame(table), configs)
    return out


def test_one_stall_above_10_s_misses_the_no_deadlock_goal(mr):
    assert mr.stall_goal(sections_with(mr, stall=9.9))[1]
    lines, ok = mr.stall_goal(sections_with(mr, stall=10.5))
    assert not ok
    row = next(line for line in lines if line.startswith("| mixed_6 |"))
    cells = [c.strip() for c in row.split("|")[1:-1]]
    column = [c.label for c in mr.quadrotor_configs()].index("orca3d, compensated")
    assert cells[2 + column] == "**1** of 8; 10.5"
    assert "**" not in next(line for line in lines if line.startswith("| downwash_pair |"))
    # another configuration's stall is shown and leaves it out of the named ones, but the
    # verdict is the shipped configuration's
    lines, ok = mr.stall_goal(sections_with(mr, stall=10.5, stall_label="wake"))
    free = lines[-2].split("section: ")[1].rstrip(".").split("; ")
    assert ok and "wake" not in free and "orca3d, compensated" in free


def test_2d_orca_compensated_must_never_overlap(mr):
    assert mr.overlap_goal(sections_with(mr))[1]
    lines, ok = mr.overlap_goal(sections_with(mr, overlap=0.05))
    assert not ok and "| mixed_6 | 1 of 8 | 0.05 |" in lines
    # overlap of another row (orca3d compensated) is not the guarantee's
    assert mr.overlap_goal(sections_with(mr, overlap=2.0,
                                         overlap_label="orca3d, compensated"))[1]


def test_all_goals_together_and_their_verdicts(mr):
    height = height_table(mr)
    cross, still = pair_tables(mr)
    sections = {mr.HEIGHT_SWEEP: (height, mr.HEIGHT_CONFIGS),
                mr.CROSSWIND: (cross, mr.quadrotor_configs()),
                mr.STILL_TWIN: (still, mr.quadrotor_configs())}
    # no stall or overlap figure in any table: those goals are not met (nothing checked)
    verdicts = mr.flight_goals(height, sections)[1]
    assert verdicts == {"crossing": True, "anchor": True, "wind": True, "no deadlock": False,
                        "2D ORCA": False}
    for table, _ in sections.values():
        table["progress_stall_max_s"] = 2.0
        table["vertical_overlap_time_s"] = 0.0
    lines, verdicts = mr.flight_goals(height, sections)
    assert all(verdicts.values()) and len(verdicts) == 5
    assert lines[-2].startswith("Issue 24's goals: crossing met")
    del sections[mr.CROSSWIND]
    assert not mr.flight_goals(height, sections)[1]["wind"]


def test_a_sweep_run_before_the_loop_was_swept_reads_as_the_paper_loop(mr):
    # a reused sweep's table has no controller or feed-forward column: its runs flew the
    # paper's loop, so the paper's rows take them and the compensated rows none
    table = pd.DataFrame([{"avoidance.method": m, "seed": 0, "status": "done"}
                          for m in mr.METHODS])
    configs = mr.quadrotor_configs()
    assert [len(c.rows(table)) for c in configs] == [1, 1, 1, 1, 0, 0, 0]


def test_a_run_whose_scenario_left_the_loop_out_is_on_the_paper_loop(mr):
    # a paper-loop run's scenario.json has no [quadrotor] section (its defaults), so the
    # sweep table's cell is empty (pandas NA), not "paper"
    table = pd.DataFrame({"avoidance.method": pd.array(["orca2d", "orca2d"], dtype="string"),
                          "quadrotor.controller": pd.array([None, "mellinger"],
                                                           dtype="string"),
                          "mpc.wake_feedforward": pd.array([False, True], dtype="boolean"),
                          "avoidance.head_on": pd.array([None, "priority"], dtype="string"),
                          "seed": [0, 0], "status": ["done", "done"]})
    paper, comp = (mr.config_named(mr.quadrotor_configs(), label)
                   for label in ("orca2d", "orca2d, compensated"))
    assert paper.rows(table).index.tolist() == [0]
    assert comp.rows(table).index.tolist() == [1]


def test_the_height_sweep_runs_each_loop_as_long_as_asked(mr):
    spec = mr.height_spec(2, {"paper": 14.0})
    by_loop = {}
    for case in spec["cases"]:
        by_loop.setdefault(case["quadrotor.controller"], set()).add(case["duration_s"])
    assert by_loop == {"paper": {14.0}, "mellinger": {mr.LOOP_DURATION_S["mellinger"]}}
    # every configuration is a case; the wake-free reference is on both loops
    assert len(spec["cases"]) == len(mr.HEIGHT_CONFIGS) == 9
    assert {mr.reference_of(c).label for c in mr.HEIGHT_CONFIGS} == {
        "orca3d, no particles", "orca3d, no particles, Mellinger loop"}
