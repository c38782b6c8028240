"""The station: the cooperative plant and the servo board's sensors, behind named ports.

The controller side (FDI, supervisor, controllers) talks to the station only through these ports, so an
LCM hardware interface exposing the same names can replace it:

.. pydrake_system::

    name: station
    input_ports:
    - joint_torque_commanded
    - joint_brake_commanded (optional)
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
passes the actuator fault injector (FSJF; LJF locks are applied by the run loop from its
``joint_locked`` output) and is clamped to the SDF effort limits (``torque_limits``) before it reaches
the plant. ``joint_brake_commanded`` (1.0 = brake on, per joint) holds joints still: the run loop
applies it with ``Joint.Lock`` at its step boundaries, like an LJF. The sensor fault channels sit after
the encoders (JPF, so a position fault also corrupts the derived velocity, as on the real board) and
after the velocity filter (JVF). The fault schedule comes from the scenario and is known only to this side.
``plant_state`` (true [q; v]) and ``query_object`` exist for logging and visualization only: nothing on
the controller side may read them (tests/test_wiring.py checks it).
"""

from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import MatrixGain, PassThrough, Saturation

from coopft_drake.faults.channels import SensorFaultChannel
from coopft_drake.faults.injector import FaultInjector
from coopft_drake.faults.schedule import schedule_from_scenario
from coopft_drake.plant.cooperative import CooperativePlant, actuation_order, add_cooperative_plant
from coopft_drake.scenario import Scenario
from coopft_drake.sensors.encoders import JointEncoders
from coopft_drake.sensors.velocity_filter import AdaptiveVelocityFilter, default_band
from coopft_drake.sensors.wrist_ft import WristForceTorqueSensors

STATION_INPUTS = ("joint_torque_commanded", "joint_brake_commanded")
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

    schedule = schedule_from_scenario(scenario.faults)
    injector = builder.AddNamedSystem("fault_injector", FaultInjector(schedule, n))
    limits = builder.AddNamedSystem("torque_limits", Saturation(-cp.effort_limit, cp.effort_limit))
    builder.Connect(injector.GetOutputPort("joint_torque_applied"), limits.get_input_port())
    order = actuation_order(cp)
    permutation = np.zeros((plant.num_actuated_dofs(), n))
    permutation[order, np.arange(n)] = 1.0
    to_actuation = builder.AddNamedSystem("actuation_order", MatrixGain(permutation))
    builder.Connect(limits.get_output_port(), to_actuation.get_input_port())
    builder.Connect(to_actuation.get_output_port(), plant.get_actuation_input_port())
    builder.ExportInput(injector.GetInputPort("joint_torque_commanded"), "joint_torque_commanded")
    brakes = builder.AddNamedSystem("brakes", PassThrough(n))
    builder.ExportInput(brakes.get_input_port(), "joint_brake_commanded")

    encoders = builder.AddNamedSystem(
        "encoders",
        JointEncoders(cp.position_indices, plant.num_multibody_states(), res, se.position_noise_std, period, scenario.seed),
    )
    builder.Connect(plant.get_state_output_port(), encoders.GetInputPort("plant_state"))
    # JPF channel before the velocity filter: the board derives velocities from the (faulty) positions.
    position_faults = builder.AddNamedSystem(
        "position_fault_channel", SensorFaultChannel(schedule, "JPF", n, period, scenario.seed)
    )
    builder.Connect(encoders.GetOutputPort("position_measured"), position_faults.GetInputPort("reading"))

    velocity = builder.AddNamedSystem(
        "velocity_filter",
        AdaptiveVelocityFilter(n, period, default_band(res, se.position_noise_std), se.velocity_filter_window),
    )
    builder.Connect(position_faults.GetOutputPort("reading_out"), velocity.GetInputPort("position_measured"))
    velocity_faults = builder.AddNamedSystem(
        "velocity_fault_channel", SensorFaultChannel(schedule, "JVF", n, period, scenario.seed)
    )
    builder.Connect(velocity.GetOutputPort("velocity_estimated"), velocity_faults.GetInputPort("reading"))

    ft = builder.AddNamedSystem(
        "wrist_ft_sensors",
        WristForceTorqueSensors([j.index() for j in cp.ft_joints], se.wrench_noise_std, period, scenario.seed),
    )
    builder.Connect(plant.get_reaction_forces_output_port(), ft.GetInputPort("reaction_forces"))

    builder.ExportOutput(position_faults.GetOutputPort("reading_out"), "joint_position_measured")
    builder.ExportOutput(velocity_faults.GetOutputPort("reading_out"), "joint_velocity_estimated")
    builder.ExportOutput(ft.GetOutputPort("wrench_measured"), "wrist_wrench_measured")
    builder.ExportOutput(plant.get_state_output_port(), "plant_state")
    builder.ExportOutput(cp.scene_graph.get_query_output_port(), "query_object")
    diagram = builder.Build()
    diagram.set_name("station")
    return Station(diagram=diagram, cooperative=cp)
