"""Shared helpers for the test suite."""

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
