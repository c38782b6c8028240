"""One builder for the whole diagram of a scenario: the station, the controller side
(coopft_drake.simulation.controller_side) and the logs."""

import dataclasses
from dataclasses import dataclass, field

from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, Multiplexer, VectorLogSink, ZeroOrderHold

from coopft_drake.plant.meshcat import add_meshcat_visualizer, set_top_down
from coopft_drake.plant.station import STATION_OUTPUTS, Station, make_station, set_station_run
from coopft_drake.scenario import Scenario
from coopft_drake.simulation.controller_side import (  # noqa: F401 (the factories' names, re-exported)
    ControllerSide,
    add_controller_side,
    check_model_period,
    kinematic_noise,
    known_joint_faults,
    make_hybrid_controller,
    make_kinematic_fdi,
    make_momentum_fdi,
    make_neural_fdi,
    neural_detector,
    neural_model,
    nominal_plan,
    set_controller_side_run,
)
from coopft_drake.simulation.structure import structure_key

CONTROL_LOG_DELAY = 1
"""Control-rate logs publish at tick k + 1 what the tick-k updates stored (held samples, controller and
trajectory state); :func:`coopft_drake.simulation.run.collect_log` shifts their times back by one period."""


@dataclass(frozen=True)
class LoggedSignal:
    """One logged signal: rows ``start:start + size`` of a (possibly shared) VectorLogSink's data."""

    sink: VectorLogSink
    start: int
    size: int

    def read(self, context) -> tuple:
        """(sample times (N,), data (size, N)) of this signal in a root ``context``."""
        lg = self.sink.FindLog(context)
        return lg.sample_times(), lg.data()[self.start : self.start + self.size]


@dataclass
class CoopftDiagram:
    """The built diagram (named ``coopft``) and handles to its parts.

    Attributes:
        loggers: signal name -> LoggedSignal. ``plant_state`` is sampled at the plant step, every
            other signal at the control period.
        lcm: the DrakeLcm of a hardware run (``scenario.hardware``), else None.
    """

    diagram: Diagram
    station: Station
    scenario: Scenario
    loggers: dict = field(default_factory=dict)
    lcm: object = None
    side: ControllerSide = None
    key: str = None
    """The structure key of the scenario it was built for (:func:`coopft_drake.simulation.structure.structure_key`)."""

    def set_run(self, root_context, scenario: Scenario) -> "CoopftDiagram":
        """Writes ``scenario``'s per-run values (fault schedule, noise seeds, plan, the supervisor's goal,
        the plant profile's draws, the start pose, load mass and model error) into ``root_context``, a
        default context of this diagram, and returns this diagram's handles for that run (``scenario``
        replaced). ``scenario`` must have this diagram's structure
        (:func:`coopft_drake.simulation.structure.structure_key`; ValueError otherwise); a fresh build and a
        reused one both go through here."""
        if scenario is not self.scenario:
            if self.key is None:
                self.key = structure_key(self.scenario)
            if structure_key(scenario) != self.key:
                raise ValueError("set_run: the scenario has another structure than this diagram's (build one for it)")
        if not self.scenario.hardware:
            set_station_run(self.station, root_context, scenario)
        set_controller_side_run(self.side, root_context, scenario)
        return dataclasses.replace(self, scenario=scenario)

    @property
    def cooperative(self):
        return self.station.cooperative


def build_diagram(scenario: Scenario, lcm=None, meshcat=None) -> CoopftDiagram:
    """Builds station + controller + loggers for ``scenario``.

    Signal path: station (plant, sensors, plant-side faults) -> kinematic FDI (JPF/JVF, §5.1 substitution)
    -> controller -> station. The controller side is connected to the station only through the
    station's measured outputs (``STATION_OUTPUTS``) and its ``joint_torque_commanded`` input.

    With ``scenario.hardware`` the station is the LCM hardware interface
    (:func:`coopft_drake.hardware.interface.make_hardware_station`, same port names, plus ``link_status``
    into the supervisor) on ``lcm`` (a DrakeLcm; None = open ``scenario.lcm_url``), and the scenario's
    ``faults`` are dropped: they are the servo board's business.

    ``meshcat`` (a pydrake Meshcat): a live top-down view of the station's ``query_object`` is added
    (:func:`coopft_drake.plant.meshcat.add_meshcat_visualizer`); None = no visualizer system. The
    controller side is :func:`coopft_drake.simulation.controller_side.add_controller_side`.
    """
    builder = DiagramBuilder()
    if scenario.hardware:
        from coopft_drake.hardware.interface import make_hardware_station, open_lcm
        from coopft_drake.plant.cooperative import add_cooperative_plant

        scenario = dataclasses.replace(scenario, faults=[])
        lcm = open_lcm(scenario.lcm_url) if lcm is None else lcm
        st = make_hardware_station(scenario, lcm, add_cooperative_plant(DiagramBuilder(), scenario.plant))
        station = builder.AddNamedSystem("station", st.diagram)
        if meshcat is not None:
            set_top_down(meshcat, st.cooperative.geometry)
            add_meshcat_visualizer(builder, station.GetOutputPort("query_object"), meshcat)
    else:
        st = make_station(scenario, builder=builder, meshcat=meshcat)
        station = st.system
    cp = st.cooperative
    side = add_controller_side(builder, station, scenario, cp)
    c, trajectory, fdi, controller = scenario.control, side.trajectory, side.kinematic_fdi, side.controller
    neural, sup, supervised = side.neural_fdi, side.supervisor, side.supervisor is not None

    # Logging. Every control-rate signal goes through two logs (each logger and hold is one more system
    # the simulator visits at every plant step, so they are grouped): what the controller side reads
    # (station outputs, the desired load motion and the FDI's corrected readings) is multiplexed into one
    # zero-order hold that samples it in the same discrete update as the controller, so the log holds
    # exactly what the controller read, computed once per tick; the controller side's own state outputs
    # are multiplexed into a second log, published after the tick's updates (see CONTROL_LOG_DELAY).
    loggers = {}
    if not scenario.hardware:
        sink = LogVectorOutput(station.GetOutputPort("plant_state"), builder, scenario.plant.time_step)
        sink.set_name("log_plant_state")
        loggers["plant_state"] = LoggedSignal(sink, 0, station.GetOutputPort("plant_state").size())
    sampled = [(name, station.GetOutputPort(name)) for name in STATION_OUTPUTS]
    sampled.append(("load_desired", trajectory.GetOutputPort("load_desired")))
    sampled += [(name, fdi.GetOutputPort(name)) for name in ("joint_position_corrected", "joint_velocity_corrected")]
    if scenario.hardware:
        sampled.append(("link_status", station.GetOutputPort("link_status")))
    control = [
        ("joint_torque_commanded", controller.GetOutputPort("joint_torque_commanded")),
        ("sensor_faults", fdi.GetOutputPort("sensor_faults")),
    ]
    if neural is not None:
        control += [("joint_faults", neural.GetOutputPort("joint_faults")), ("residual", neural.GetOutputPort("residual"))]
    if supervised:
        control.append(("supervisor_mode", sup.GetOutputPort("controller_mode")))  # the ControllerMode record per tick

    def grouped_log(group: str, signals: list, hold: bool) -> None:
        mux_name = "sample_mux" if hold else f"log_{group}_mux"  # (system names reading the station start sample_/log_)
        mux = builder.AddNamedSystem(mux_name, Multiplexer([p.size() for _, p in signals]))
        for k, (_, port) in enumerate(signals):
            builder.Connect(port, mux.get_input_port(k))
        out = mux.get_output_port(0)
        if hold:
            zoh = builder.AddNamedSystem("sample_hold", ZeroOrderHold(c.period, out.size()))
            builder.Connect(out, zoh.get_input_port())
            out = zoh.get_output_port()
        sink = LogVectorOutput(out, builder, c.period)
        sink.set_name(f"log_{group}")
        start = 0
        for name, port in signals:
            loggers[name] = LoggedSignal(sink, start, port.size())
            start += port.size()

    grouped_log("sampled", sampled, hold=True)
    grouped_log("control", control, hold=False)
    diagram = builder.Build()
    diagram.set_name("coopft")
    return CoopftDiagram(diagram=diagram, station=st, scenario=scenario, loggers=loggers, lcm=lcm, side=side)
