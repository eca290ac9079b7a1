"""A whole run through the command line: the video it writes, and Ctrl-C in the middle."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import imageio.v3 as iio
import numpy as np

REPO = Path(__file__).resolve().parent.parent

SCENARIO = """
name = "tiny_video"
duration_s = {duration}
[agents]
count = 3
s0 = [0.3, 2.2, 4.4]
[video]
enabled = true
fps = 10
size = [320, 160]
renderer = "tiny"
"""


def test_run_writes_video_of_expected_length_and_plots(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO.format(duration=2.0))
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "bullet_swarm.run", str(path), "--out", str(out),
                        "--quiet"], capture_output=True, text=True, cwd=REPO, timeout=300)
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    frames = np.stack(list(iio.imiter(out / "video.mp4")))
    assert abs(len(frames) - 2.0 * 10) <= 1
    assert len(frames) == summary["video_frames"]
    assert frames.shape[1:] == (160, 320, 3)
    assert frames.std() > 5  # not blank
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).mean() > 0.1  # it moves
    for name in summary["plots"]:
        assert (out / name).stat().st_size > 1000


def test_ctrl_c_leaves_a_playable_video_and_a_log(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO.format(duration=600.0))
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "bullet_swarm.run", str(path), "--out",
                             str(out), "--quiet"], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and not (out / "video.mp4").exists():
        time.sleep(0.2)
    time.sleep(3.0)  # let it run a while
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True
    log = np.load(out / "trajectory.npz")
    ticks = len(log["t_s"])
    assert 0 < ticks == summary["ticks"] < 600 / 0.05
    assert np.all(np.isfinite(log["positions_m"]))
    frames = list(iio.imiter(out / "video.mp4"))
    assert len(frames) >= 1
    # One frame per 0.1 s of simulated time, for the ticks that were simulated.
    assert abs(len(frames) - (ticks * 0.05 * 10 + 1)) <= 2
