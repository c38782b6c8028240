"""One builder for the whole diagram of a scenario."""

from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, VectorLogSink, ZeroOrderHold

from coopft_drake.control.hybrid import HybridController, LoadModel, design_gains
from coopft_drake.control.joint_hold import JointHoldController
from coopft_drake.control.trajectory import LoadPlan, LoadTrajectorySource, quintic_plan
from coopft_drake.kinematics.arm_dynamics import load_space_inertia
from coopft_drake.kinematics.planar import load_mass_matrix
from coopft_drake.plant.cooperative import arm_inertias
from coopft_drake.plant.station import STATION_OUTPUTS, Station, make_station
from coopft_drake.scenario import Scenario

CONTROL_LOG_DELAY = 1
"""Control-rate logs publish at tick k + 1 what the tick-k updates stored (held samples, controller and
trajectory state); :func:`coopft_drake.simulation.run.collect_log` shifts their times back by one period."""

CONTROLLER_INPUTS = ("joint_position_measured", "joint_velocity_estimated", "wrist_wrench_measured")


def nominal_plan(scenario: Scenario) -> LoadPlan:
    """The scenario's desired load motion: rest-to-rest quintic from the initial pose by ``trajectory.goal``."""
    x0 = np.asarray(scenario.plant.load_initial_pose, dtype=float)
    return quintic_plan(x0, x0 + np.asarray(scenario.trajectory.goal, dtype=float), scenario.trajectory.duration)


def make_hybrid_controller(scenario: Scenario, cp) -> HybridController:
    """The hybrid controller with gains designed on the controller's (possibly wrong) model."""
    c = scenario.control
    scale = 1.0 + c.model_error
    load_izz = cp.load_body.default_rotational_inertia().get_moments()[2]
    load = LoadModel(mass=scenario.plant.load_mass * scale, inertia_zz=load_izz * scale)
    arms = [a.scaled(scale) for a in arm_inertias(cp)]
    m_eff = load_space_inertia(cp.q0, cp.geometry, arms, load_mass_matrix(np.zeros(3), load.mass, load.inertia_zz))
    gains = design_gains(m_eff, c.motion_omega, c.motion_zeta, c.squeeze_kf, c.squeeze_force)
    return HybridController(cp.geometry, gains, load, c.period)


@dataclass
class CoopftDiagram:
    """The built diagram (named ``coopft``) and handles to its parts.

    Attributes:
        loggers: name -> VectorLogSink. ``plant_state`` is sampled at the plant step, every other
            signal at the control period.
    """

    diagram: Diagram
    station: Station
    scenario: Scenario
    loggers: dict = field(default_factory=dict)

    @property
    def cooperative(self):
        return self.station.cooperative


def build_diagram(scenario: Scenario) -> CoopftDiagram:
    """Builds station + controller + loggers for ``scenario``.

    The controller side is connected to the station only through the station's measured outputs
    (``STATION_OUTPUTS``) and its ``joint_torque_commanded`` input.
    """
    builder = DiagramBuilder()
    st = make_station(scenario)
    station = builder.AddNamedSystem("station", st.diagram)
    cp = st.cooperative
    c = scenario.control
    plan = nominal_plan(scenario)
    trajectory = builder.AddNamedSystem("trajectory", LoadTrajectorySource(plan))
    if c.controller == "hybrid":
        controller = builder.AddNamedSystem("controller", make_hybrid_controller(scenario, cp))
        builder.Connect(trajectory.GetOutputPort("load_desired"), controller.GetInputPort("load_desired"))
        inputs = CONTROLLER_INPUTS
    else:
        bias = c.hold_bias_torque or None
        controller = builder.AddNamedSystem("controller", JointHoldController(cp.q0, c.hold_kp, c.hold_kd, c.period, bias))
        inputs = CONTROLLER_INPUTS[:2]
    for name in inputs:
        builder.Connect(station.GetOutputPort(name), controller.GetInputPort(name))
    builder.Connect(controller.GetOutputPort("joint_torque_commanded"), station.GetInputPort("joint_torque_commanded"))

    loggers = {}

    def log(name, port, period):
        sink: VectorLogSink = LogVectorOutput(port, builder, period)
        sink.set_name(f"log_{name}")
        loggers[name] = sink

    log("plant_state", station.GetOutputPort("plant_state"), scenario.plant.time_step)
    # What the controller reads is logged through zero-order holds that sample it in the same discrete
    # update as the controller, so the log holds exactly what the controller read, computed once per
    # tick; the controller's own state outputs are logged directly (see CONTROL_LOG_DELAY).
    sampled = [(name, station.GetOutputPort(name)) for name in STATION_OUTPUTS]
    sampled.append(("load_desired", trajectory.GetOutputPort("load_desired")))
    for name, port in sampled:
        hold = builder.AddNamedSystem(f"sample_{name}", ZeroOrderHold(c.period, port.size()))
        builder.Connect(port, hold.get_input_port())
        log(name, hold.get_output_port(), c.period)
    log("joint_torque_commanded", controller.GetOutputPort("joint_torque_commanded"), c.period)
    diagram = builder.Build()
    diagram.set_name("coopft")
    return CoopftDiagram(diagram=diagram, station=st, scenario=scenario, loggers=loggers)
