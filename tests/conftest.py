"""Shared helpers for the test suite."""

import numpy as np
import pytest
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import Simulator

from coopft_drake.scenario import Scenario
from coopft_drake.simulation.diagram import build_diagram
from coopft_drake.simulation.run import collect_log


def run_hold(scenario: Scenario, q_ref=None, duration=None):
    """Runs the joint-hold diagram of ``scenario`` (optionally to another closed-chain reference)."""
    built = build_diagram(scenario)
    sim = Simulator(built.diagram)
    ctx = sim.get_mutable_context()
    built.diagram.SetRandomContext(ctx, RandomGenerator(scenario.seed))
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
