"""What a run loop over the simulated plant shares (the in-process run and the servo board): where it
stops between control ticks, and when the true plant state counts as diverged."""

import math

import numpy as np

from coopft_drake.kinematics.planar import loop_closure_errors
from coopft_drake.scenario import Scenario

DIVERGENCE_LOOP_ERROR = 5e-3
"""A loop-closure error above this [m] means the chain is tearing apart: the run is stopped as diverged."""
DIVERGENCE_JOINT_SPEED = 30.0
"""A true joint speed above this [rad/s] (5x the SDF velocity limit) means divergence."""


def plant_divergence(built, root_context) -> str | None:
    """Why the true plant state counts as diverged, or None. ``built``: anything with the
    ``cooperative`` plant the context belongs to (a CoopftDiagram, the servo board)."""
    cp = built.cooperative
    plant = cp.plant
    nq = plant.num_positions()
    x = plant.get_state_output_port().Eval(plant.GetMyContextFromRoot(root_context)).tolist()
    if not all(map(math.isfinite, x)):  # (Python floats: this runs at every control tick)
        return "non-finite plant state"
    if max(map(abs, x[nq:])) > DIVERGENCE_JOINT_SPEED:
        return f"joint speed above {DIVERGENCE_JOINT_SPEED} rad/s"
    if loop_closure_errors([x[i] for i in cp.position_indices.tolist()], cp.geometry).max() > DIVERGENCE_LOOP_ERROR:
        return f"loop-closure error above {DIVERGENCE_LOOP_ERROR} m"
    return None


def control_tick_boundaries(scenario: Scenario):
    """Where the run loop stops to check for divergence, in order, generated as they are reached (no list
    of every tick in memory): every control tick before the end, then the end. (Brakes, locks and faults
    act inside the diagram: nothing is applied between these steps.)"""
    period, duration = scenario.control.period, scenario.duration
    for k in range(1, int(np.floor(duration / period + 1e-9)) + 1):
        t = round(k * period, 12)
        if t < duration:
            yield t
    yield duration
