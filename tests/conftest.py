"""Shared helpers for the test suite."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from coopft_drake.scenario import Scenario
from coopft_drake.simulation.diagram import build_diagram
from coopft_drake.simulation.run import collect_log


def run_scenario(scenario: Scenario):
    """Runs ``scenario`` as built (no outputs written); returns (built, log)."""
    built = build_diagram(scenario)
    sim = Simulator(built.diagram)
    sim.Initialize()
    sim.AdvanceTo(scenario.duration)
    return built, collect_log(built, sim.get_context())


def validation_multi_scenario(set_id: int, run: int, faults: list) -> Scenario:
    """The scenario of run ``run`` of set ``set_id`` in the validation multi campaign that docs/results.md
    analyses (seed 7, 10 runs per class, 5 fault-free runs, 5 s), checked to hold ``faults`` ((kind,
    arm, joint) in onset order)."""
    from coopft_drake.evaluation import table1 as T

    job = next(j for j in T.campaign_runs([set_id], "multi", 10, 5, 7, 5.0, split="validation") if j.run == run)
    scenario = job.spec.scenario(detector="auto")
    assert [(f.kind, f.arm, f.joint) for f in scenario.faults] == list(faults)
    return scenario


def run_hold(scenario: Scenario, q_ref=None, duration=None):
    """Runs ``scenario`` under the joint-space hold (optionally to another closed-chain reference)."""
    scenario.control.controller = "joint_hold"
    built = build_diagram(scenario)
    sim = Simulator(built.diagram)
    ctx = sim.get_mutable_context()
    if q_ref is not None:
        ctrl = built.diagram.GetSubsystemByName("controller")
        cctx = ctrl.GetMyMutableContextFromRoot(ctx)
        cctx.get_mutable_numeric_parameter(ctrl.reference_parameter_index()).SetFromVector(np.asarray(q_ref))
    sim.Initialize()
    sim.AdvanceTo(scenario.duration if duration is None else duration)
    return built, collect_log(built, ctx)


@pytest.fixture
def tmp_out(tmp_path):
    return tmp_path / "out"


COOPFT = [sys.executable, "-m", "coopft_drake"]
SMALL_CAMPAIGN = ["--sets", "1,2", "--runs-per-class", "1", "--fault-free", "1", "--faults", "paper", "--duration", "2.0"]
"""A small Table 1 campaign: 2 sets x (12 faulty + 1 fault-free) runs of 2 s (about 15 s on 2 workers)."""


def run_coopft(args: list, timeout: float = 300.0, **kwargs) -> subprocess.CompletedProcess:
    """``coopft ARGS`` as a subprocess (never hangs: killed after ``timeout`` seconds)."""
    return subprocess.run([*COOPFT, *args], capture_output=True, text=True, timeout=timeout, **kwargs)


@pytest.fixture(scope="session")
def small_campaign(tmp_path_factory) -> Path:
    """The small campaign run once, uninterrupted, on 2 local workers (the reference the other tests compare with)."""
    out = tmp_path_factory.mktemp("campaign") / "ref"
    r = run_coopft(["evaluate", *SMALL_CAMPAIGN, "--workers", "2", "--out", str(out)])
    assert r.returncode == 0, r.stderr[-2000:]
    (out.parent / "ref_stderr.txt").write_text(r.stderr)
    return out
