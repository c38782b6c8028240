"""One builder for the whole diagram of a scenario."""

from dataclasses import dataclass, field

from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, VectorLogSink

from coopft_drake.control.joint_hold import JointHoldController
from coopft_drake.plant.station import STATION_OUTPUTS, Station, make_station
from coopft_drake.scenario import Scenario

CONTROLLER_INPUTS = ("joint_position_measured", "joint_velocity_estimated")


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
    bias = c.hold_bias_torque or None
    controller = builder.AddNamedSystem("controller", JointHoldController(cp.q0, c.hold_kp, c.hold_kd, bias))
    for name in CONTROLLER_INPUTS:
        assert name in STATION_OUTPUTS
        builder.Connect(station.GetOutputPort(name), controller.GetInputPort(name))
    builder.Connect(controller.GetOutputPort("joint_torque_commanded"), station.GetInputPort("joint_torque_commanded"))

    loggers = {}

    def log(name, port, period):
        sink: VectorLogSink = LogVectorOutput(port, builder, period)
        sink.set_name(f"log_{name}")
        loggers[name] = sink

    log("plant_state", station.GetOutputPort("plant_state"), scenario.plant.time_step)
    for name in STATION_OUTPUTS:
        log(name, station.GetOutputPort(name), c.period)
    log("joint_torque_commanded", controller.GetOutputPort("joint_torque_commanded"), c.period)
    diagram = builder.Build()
    diagram.set_name("coopft")
    return CoopftDiagram(diagram=diagram, station=st, scenario=scenario, loggers=loggers)
