"""The coopft command line: outputs and exit codes (SPEC §4)."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from coopft_drake.cli import main

COOPFT = [sys.executable, "-m", "coopft_drake"]


def test_simulate_writes_summary_log_and_figures(tmp_path, capsys):
    scen = tmp_path / "s.yaml"
    scen.write_text("duration: 2.0\nseed: 3\nplant: {arms: 2, load_mass: 0.025}\n")
    assert main(["simulate", "--scenario", str(scen), "--out", str(tmp_path / "o"), "--no-progress"]) == 0
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    for key in (
        "completed",
        "diverged",
        "sim_time",
        "wall_time",
        "max_loop_closure_error",
        "final_load_error",
        "max_squeeze_force",
    ):
        assert key in s
    assert s["completed"] is True and s["diverged"] is False
    assert s["sim_time"] == pytest.approx(2.0)
    assert 0 < s["max_loop_closure_error"] < 5e-5
    assert s["first_detection_delay"] is None and s["isolated_correctly"] is None and s["false_alarm"] is False
    log = np.load(tmp_path / "o" / "log.npz")
    assert log["q_true"].shape[1] == 6 and len(log["time"]) == 40  # ticks 0, 0.05, ..., 1.95
    assert sorted(p.name for p in (tmp_path / "o" / "figures").glob("*.png")) == [
        "load_pose.png",
        "residuals.png",
        "squeeze.png",
        "tracking_error.png",
    ]


def test_override_text_applies_after_the_file(tmp_path):
    args = ["simulate", "--set", "duration: 0.5", "--set", "plant: {arms: 3}", "--set", "faults: []"]
    assert main([*args, "--out", str(tmp_path), "--no-progress"]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["arms"] == 3 and s["sim_time"] == pytest.approx(0.5)


@pytest.mark.parametrize(
    "yaml_text, field",
    [
        ("faults:\n  - {kind: FSJF, arm: 1, joint: 9, onset: 1.0}\n", "faults[0].joint"),
        ("faults:\n  - {kind: XYZ, arm: 1, joint: 1, onset: 1.0}\n", "faults[0].kind"),
        ("faults:\n  - {kind: FSJF, arm: 3, joint: 1, onset: 1.0}\n", "faults[0].arm"),
        ("faults:\n  - {kind: FSJF, arm: 1, joint: 1, onset: -1.0}\n", "faults[0].onset"),
        ("plant: {arms: 1}\n", "plant.arms"),
        ("plant: {armz: 2}\n", "plant.armz"),
        ("duration: .inf\n", "duration"),
        ("plant: {load_mass: heavy}\n", "plant.load_mass"),
        ("trajectory: {goal: [0.1, 0.2]}\n", "trajectory.goal"),
        ("reconfiguration: maybe\n", "reconfiguration"),
        ("plant: {base_radius: 2.0}\n", "plant.base_radius"),
        ("plant: {base_poses: [[-2, 0, 0], [2, 0, 3.14]]}\n", "plant.load_initial_pose"),
        ("[1, 2\n", "s.yaml"),
    ],
)
def test_bad_input_exits_2_naming_the_field(tmp_path, yaml_text, field):
    scen = tmp_path / "s.yaml"
    scen.write_text(yaml_text)
    r = subprocess.run(
        [*COOPFT, "simulate", "--scenario", str(scen), "--out", str(tmp_path / "o")], capture_output=True, text=True
    )
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and field in lines[0]


def test_unreadable_scenario_file_exits_2(tmp_path):
    r = subprocess.run([*COOPFT, "simulate", "--scenario", str(tmp_path / "nope.yaml")], capture_output=True, text=True)
    assert r.returncode == 2 and "nope.yaml" in r.stderr


@pytest.mark.skipif(shutil.which("dot") is None, reason="graphviz 'dot' not installed (.ci/run installs it)")
def test_diagram_writes_dot_and_svg(tmp_path):
    assert main(["diagram", "--out", str(tmp_path)]) == 0
    dot = (tmp_path / "coopft_diagram.dot").read_text()
    for name in ("station", "controller", "plant", "encoders", "velocity_filter", "wrist_ft_sensors"):
        assert name in dot
    assert Path(tmp_path / "coopft_diagram.svg").read_text().lstrip().startswith("<?xml")


def test_committed_diagram_is_up_to_date(tmp_path):
    """diagrams/coopft_diagram.dot must match what `coopft diagram` writes now (run `make diagrams`)."""
    r = subprocess.run([*COOPFT, "diagram", "--out", str(tmp_path)], capture_output=True, text=True)
    committed = Path(__file__).resolve().parents[1] / "diagrams" / "coopft_diagram.dot"
    # Drake writes the edges in an order that varies between runs: compare the sorted lines.
    now = sorted((tmp_path / "coopft_diagram.dot").read_text().splitlines())
    assert now == sorted(committed.read_text().splitlines()), "the diagram changed: run `make diagrams`"
    assert r.returncode in (0, 1)  # 1 only when graphviz is missing (no SVG)


def test_missing_model_file_exits_2_naming_it(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "coopft_drake",
            "simulate",
            "--set",
            "fdi: {model: /nonexistent/m.npz}",
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2 and "/nonexistent/m.npz" in r.stderr, r.stderr
