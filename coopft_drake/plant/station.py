"""The station: the cooperative plant and the servo board's sensors, behind named ports.

The controller side (FDI, supervisor, controllers) talks to the station only through these ports, so an
LCM hardware interface exposing the same names can replace it:

.. pydrake_system::

    name: station
    input_ports:
    - joint_torque_commanded
    output_ports:
    - joint_position_measured
    - joint_velocity_estimated
    - wrist_wrench_measured
    - plant_state
    - query_object

The measured outputs are what the servo board reads when it samples: direct functions of the plant's
current state with a noise sample drawn every control period (seeded by ``scenario.seed``). The
controller side reads them in its periodic updates (every ``control.period``), as the board does. At a
tick t_k the plant's own step is applied first, so the sample is the state at t_k + h (h =
``plant.time_step``) and the torque computed from it acts from t_k + h for one period
(tests/test_timing.py pins this down).

All vectors are stacked arm-major (arm 1 joints 1-3, arm 2 joints 1-3, ...). ``joint_torque_commanded``
is clamped to the SDF effort limits (``torque_limits``) before it reaches the plant.
``plant_state`` (true [q; v]) and ``query_object`` exist for logging and visualization only: nothing on
the controller side may read them (tests/test_wiring.py checks it).
"""

from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import MatrixGain, Saturation

from coopft_drake.plant.cooperative import CooperativePlant, actuation_order, add_cooperative_plant
from coopft_drake.scenario import Scenario
from coopft_drake.sensors.encoders import JointEncoders
from coopft_drake.sensors.velocity_filter import AdaptiveVelocityFilter, default_band
from coopft_drake.sensors.wrist_ft import WristForceTorqueSensors

STATION_INPUTS = ("joint_torque_commanded",)
STATION_OUTPUTS = ("joint_position_measured", "joint_velocity_estimated", "wrist_wrench_measured")
"""The port names the controller side may use (identical on the hardware interface)."""


@dataclass
class Station:
    """The station diagram and the handles the run loop needs."""

    diagram: Diagram
    cooperative: CooperativePlant

    @property
    def plant(self):
        return self.cooperative.plant


def encoder_resolution(counts_per_rev: int) -> float:
    """Angle of one encoder count [rad]."""
    return 2.0 * np.pi / counts_per_rev


def make_station(scenario: Scenario) -> Station:
    """Builds the simulated station diagram (named ``station``) from the scenario."""
    builder = DiagramBuilder()
    cp = add_cooperative_plant(builder, scenario.plant)
    plant = cp.plant
    n = 3 * cp.num_arms
    period = scenario.control.period
    se = scenario.sensors
    res = encoder_resolution(se.encoder_counts_per_rev)

    limits = builder.AddNamedSystem("torque_limits", Saturation(-cp.effort_limit, cp.effort_limit))
    order = actuation_order(cp)
    permutation = np.zeros((plant.num_actuated_dofs(), n))
    permutation[order, np.arange(n)] = 1.0
    to_actuation = builder.AddNamedSystem("actuation_order", MatrixGain(permutation))
    builder.Connect(limits.get_output_port(), to_actuation.get_input_port())
    builder.Connect(to_actuation.get_output_port(), plant.get_actuation_input_port())
    builder.ExportInput(limits.get_input_port(), "joint_torque_commanded")

    encoders = builder.AddNamedSystem(
        "encoders",
        JointEncoders(cp.position_indices, plant.num_multibody_states(), res, se.position_noise_std, period, scenario.seed),
    )
    builder.Connect(plant.get_state_output_port(), encoders.GetInputPort("plant_state"))

    velocity = builder.AddNamedSystem(
        "velocity_filter",
        AdaptiveVelocityFilter(n, period, default_band(res, se.position_noise_std), se.velocity_filter_window),
    )
    builder.Connect(encoders.GetOutputPort("position_measured"), velocity.GetInputPort("position_measured"))

    ft = builder.AddNamedSystem(
        "wrist_ft_sensors",
        WristForceTorqueSensors([j.index() for j in cp.ft_joints], se.wrench_noise_std, period, scenario.seed),
    )
    builder.Connect(plant.get_reaction_forces_output_port(), ft.GetInputPort("reaction_forces"))

    builder.ExportOutput(encoders.GetOutputPort("position_measured"), "joint_position_measured")
    builder.ExportOutput(velocity.GetOutputPort("velocity_estimated"), "joint_velocity_estimated")
    builder.ExportOutput(ft.GetOutputPort("wrench_measured"), "wrist_wrench_measured")
    builder.ExportOutput(plant.get_state_output_port(), "plant_state")
    builder.ExportOutput(cp.scene_graph.get_query_output_port(), "query_object")
    diagram = builder.Build()
    diagram.set_name("station")
    return Station(diagram=diagram, cooperative=cp)
