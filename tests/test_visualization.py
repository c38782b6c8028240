"""Meshcat views: replay.html rendered offline in headless Chromium, figures/animation.gif, the live
visualizer only when asked for, and --meshcat's bad input (coopft_drake/simulation/visualization.py)."""

import json
import re
import shutil
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from PIL import Image

from coopft_drake.cli import main
from coopft_drake.scenario import DEFAULT_SCENARIO_YAML, ScenarioError, load_scenario
from coopft_drake.simulation.visualization import VISUALIZER_NAME

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

# The paper's Fig 3 case cut at 2 s: FSJF on arm 1 joint 1 from 1 s, declared at 1.35 s.
REPLAY_ARGS = ["simulate", "--no-progress", "--set", "duration: 2.0"]


@pytest.fixture(scope="module")
def replay_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("replay") / "run"
    assert main([*REPLAY_ARGS, "--out", str(out), "--replay"]) == 0
    return out


def _shoot(png, url: str, profile, *options) -> np.ndarray:
    """Chromium's headless 800 x 600 screenshot of ``url`` into ``png`` (a fresh profile directory),
    as an (H, W, 3) int array; ``options``: more chromium flags."""
    cmd = [CHROMIUM, "--headless", "--disable-gpu", "--no-sandbox", "--no-first-run", f"--user-data-dir={profile}"]
    cmd += [*options, "--window-size=800,600", f"--screenshot={png}", url]
    subprocess.run(cmd, check=True, timeout=90, capture_output=True)
    return np.asarray(Image.open(png).convert("RGB")).astype(int)


def _screenshot(html, png, at: float):
    """Chromium's headless screenshot of ``html`` paused at ``at`` seconds of the recording, with every
    host name unresolvable (nothing can be fetched)."""
    options = ("--host-resolver-rules=MAP * ~NOTFOUND", "--virtual-time-budget=2000")
    return _shoot(png, f"file://{html}#t={at}", png.parent / "chromium-profile", *options)


def _count(img, color) -> int:
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    if color == "arm":  # the SDF links' orange (0.8, 0.5, 0.1), lit
        return int(((r > 170) & (g > 100) & (g < 200) & (b < 110) & (r - g > 35)).sum())
    if color == "fault":  # FAULT_COLORS["FSJF"]
        return int(((r > 180) & (g < 90) & (b < 90)).sum())
    raise ValueError(color)


def test_replay_html_is_self_contained(replay_run):
    page = (replay_run / "replay.html").read_text()
    assert not re.search(r"<script[^>]+src=", page) and not re.search(r"<link[^>]+href=\"https?:", page)
    assert "coopft-overlay" in page and "RECONFIGURED" in page and "FSJF arm 1 joint 1" in page
    summary = json.loads((replay_run / "summary.json").read_text())
    assert "replay_error" not in summary and "figures_error" not in summary


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium binary (Debian's chromium; .ci/run installs it)")
def test_replay_renders_arms_and_the_declared_fault_offline(replay_run, tmp_path):
    before = _screenshot(replay_run / "replay.html", tmp_path / "before.png", 0.5)
    after = _screenshot(replay_run / "replay.html", tmp_path / "after.png", 1.9)
    assert _count(before, "arm") > 1000 and _count(after, "arm") > 1000  # the arms drew, not a blank page
    assert _count(before, "fault") < 20 < 200 < _count(after, "fault")  # the faulty link red once declared


def test_animation_gif_only_with_replay(replay_run, tmp_path):
    gif = replay_run / "figures" / "animation.gif"
    assert gif.stat().st_size < 1_000_000
    with Image.open(gif) as im:
        assert 10 <= im.n_frames <= 100
    # a run without replay in the same directory replaces the whole set: no replay.html, no GIF left
    again = tmp_path / "again"
    shutil.copytree(replay_run, again)
    assert main([*REPLAY_ARGS, "--set", "duration: 0.3", "--set", "faults: []", "--out", str(again)]) == 0
    assert not (again / "replay.html").exists() and not (again / "figures" / "animation.gif").exists()
    assert (again / "summary.json").exists()


def test_replay_scenario_key():
    assert load_scenario(None, [DEFAULT_SCENARIO_YAML]).replay is False
    assert load_scenario(None, [DEFAULT_SCENARIO_YAML, "replay: true"]).replay is True
    with pytest.raises(ScenarioError, match="replay"):
        load_scenario(None, [DEFAULT_SCENARIO_YAML, "replay: 3"])


def test_visualizer_only_when_asked():
    from coopft_drake.simulation.diagram import build_diagram
    from coopft_drake.simulation.visualization import open_meshcat

    scenario = load_scenario(None, [DEFAULT_SCENARIO_YAML])
    off = build_diagram(scenario).diagram
    assert not any(VISUALIZER_NAME in s.get_name() for s in off.GetSystems())
    on = build_diagram(scenario, meshcat=open_meshcat(0)).diagram
    assert [s.get_name() for s in on.GetSystems() if s.get_name() == VISUALIZER_NAME] == [VISUALIZER_NAME]


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium binary (Debian's chromium; .ci/run installs it)")
def test_live_view_serves_the_arms(tmp_path):
    with socket.socket() as probe:  # a free port, given back for the run to take
        probe.bind(("localhost", 0))
        port = probe.getsockname()[1]
    cmd = [sys.executable, "-m", "coopft_drake", "simulate", "--no-progress", "--scenario-name", "fault_free"]
    cmd += ["--set", "duration: 30.0"]  # paced at real time: stopped once the screenshot is taken
    run = subprocess.Popen(
        [*cmd, "--meshcat-port", str(port), "--out", str(tmp_path / "o")], stderr=subprocess.PIPE, text=True
    )
    try:
        line = run.stderr.readline()
        assert f"http://localhost:{port}" in line, line
        # The URL is printed when Meshcat starts, before the diagram is built and its first frame is
        # published, which takes longer on a loaded machine: the page is shot again (each shot waits
        # longer) until the arms are there, while the paced run goes on.
        counts = []
        for attempt, wait_ms in enumerate((3000, 5000, 8000, 12000)):
            time.sleep(1.0)
            png = tmp_path / f"live{attempt}.png"
            image = _shoot(png, f"http://localhost:{port}", tmp_path / f"p{attempt}", f"--timeout={wait_ms}")
            counts.append(_count(image, "arm"))
            if counts[-1] > 1000:
                break
        assert run.poll() is None, "the paced run ended before the view showed the arms"
        assert counts[-1] > 1000, counts
    finally:
        run.terminate()
        run.wait(timeout=30)


def test_meshcat_port_taken_is_bad_input(tmp_path, capsys):
    with socket.socket() as taken:
        taken.bind(("localhost", 0))
        taken.listen()
        port = taken.getsockname()[1]
        rc = main([*REPLAY_ARGS, "--meshcat-port", str(port), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "--meshcat" in err
    assert not (tmp_path / "o").exists()
    assert main([*REPLAY_ARGS, "--meshcat-port", "80", "--out", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o").exists()
