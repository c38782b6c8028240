"""Structural checks of the diagram: names, and what the controller side may read."""

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant

from coopft_drake.hardware.interface import HARDWARE_OUTPUTS
from coopft_drake.plant.station import STATION_INPUTS, STATION_OUTPUTS
from coopft_drake.scenario import DEFAULT_SCENARIO_YAML, Scenario, load_scenario
from coopft_drake.simulation.diagram import build_diagram

TRUTH_PORTS = ("plant_state", "query_object")
CONTROLLER_SIDE = ("kinematic_fdi", "neural_fdi", "supervisor", "controller")


def _connections(diagram):
    """[(src_system_name, src_port_name, dst_system_name, dst_port_name)]."""
    out = []
    for (dst_sys, dst_idx), (src_sys, src_idx) in diagram.connection_map().items():
        out.append(
            (
                src_sys.get_name(),
                src_sys.get_output_port(src_idx).get_name(),
                dst_sys.get_name(),
                dst_sys.get_input_port(dst_idx).get_name(),
            )
        )
    return out


def test_controller_side_reads_only_measured_signals():
    built = build_diagram(Scenario())
    conns = _connections(built.diagram)
    for src, src_port, dst, dst_port in conns:
        if src == "station" and src_port in TRUTH_PORTS:
            assert dst.startswith("log_"), f"{dst}.{dst_port} reads true plant signal {src_port}"
        if dst in CONTROLLER_SIDE:
            ok = (src == "station" and src_port in STATION_OUTPUTS) or src in CONTROLLER_SIDE or src == "trajectory"
            assert ok, f"{dst}.{dst_port} <- {src}.{src_port}"
        if src == "station":
            assert src_port in STATION_OUTPUTS or dst.startswith("log_") or dst.startswith("sample_"), (src_port, dst)
    assert ("controller", "joint_torque_commanded", "station", "joint_torque_commanded") in conns
    # the controller reads the FDI's corrected joints, never the raw station readings
    assert ("kinematic_fdi", "joint_position_corrected", "controller", "joint_position") in conns
    assert ("kinematic_fdi", "joint_velocity_corrected", "controller", "joint_velocity") in conns


def test_every_system_and_port_is_named():
    built = build_diagram(Scenario())
    diagrams = [built.diagram, built.station.diagram]
    for d in diagrams:
        for sys_ in d.GetSystems():
            name = sys_.get_name()
            assert name and not name.startswith("drake/"), f"unnamed system {name!r} in {d.get_name()}"
    station = built.station.diagram
    assert [station.get_input_port(i).get_name() for i in range(station.num_input_ports())] == list(STATION_INPUTS)
    outs = [station.get_output_port(i).get_name() for i in range(station.num_output_ports())]
    assert outs == [*STATION_OUTPUTS, *TRUTH_PORTS]


VARIANTS = {
    "default": [],
    "momentum": ["fdi: {detector: momentum}"],
    "hardware": ["hardware: true", "lcm_url: 'memq://'"],
}


def _controller_side_inputs(built):
    """{(system, input port): (source system, source port)} of every controller-side input port."""
    conns = {(dst, dst_port): (src, src_port) for src, src_port, dst, dst_port in _connections(built.diagram)}
    out = {}
    for name in CONTROLLER_SIDE:
        if not built.diagram.HasSubsystemNamed(name):
            continue
        sys_ = built.diagram.GetSubsystemByName(name)
        for i in range(sys_.num_input_ports()):
            port = sys_.get_input_port(i).get_name()
            assert (name, port) in conns, f"{name}.{port} is not wired (a fixed or missing input)"
            out[(name, port)] = conns[(name, port)]
    return out


@pytest.mark.parametrize("variant", VARIANTS)
def test_controller_side_reads_only_the_station_measurements_in_every_variant(variant):
    """The fig 3 scenario (an FSJF in its schedule) with the default detector, the momentum observer, and
    as the controller side of a hardware run: every controller-side input is wired, from the station's
    measured outputs (on hardware also ``link_status``), the controller side itself or the trajectory,
    never from ``plant_state`` / geometry; the fault schedule stays inside the station (on hardware it is
    dropped: the board's), so nothing of it reaches the controller side."""
    scenario = load_scenario(overrides=[DEFAULT_SCENARIO_YAML, *VARIANTS[variant]])
    assert scenario.faults, "the scenario must carry a fault schedule for this check to mean anything"
    built = build_diagram(scenario)
    hardware = variant == "hardware"
    measured = (*STATION_OUTPUTS, "link_status") if hardware else STATION_OUTPUTS
    inputs = _controller_side_inputs(built)
    expected_fdi = {"default": "NeuralFDI", "momentum": "MomentumFDI", "hardware": "NeuralFDI"}[variant]
    assert type(built.diagram.GetSubsystemByName("neural_fdi")).__name__ == expected_fdi
    assert built.diagram.HasSubsystemNamed("supervisor")
    for (dst, dst_port), (src, src_port) in inputs.items():
        ok = (src == "station" and src_port in measured) or src in CONTROLLER_SIDE or src == "trajectory"
        assert ok, f"{dst}.{dst_port} <- {src}.{src_port}"
        assert src_port not in TRUTH_PORTS, f"{dst}.{dst_port} reads true plant signal {src_port}"
    # what the station's measured outputs feed on the controller side
    assert inputs[("kinematic_fdi", "joint_position_measured")] == ("station", "joint_position_measured")
    assert inputs[("kinematic_fdi", "joint_velocity_estimated")] == ("station", "joint_velocity_estimated")
    assert inputs[("neural_fdi", "wrist_wrench")] == ("station", "wrist_wrench_measured")
    assert inputs[("neural_fdi", "joint_position")] == ("kinematic_fdi", "joint_position_corrected")
    assert inputs[("neural_fdi", "joint_torque_commanded")] == ("controller", "joint_torque_commanded")
    assert inputs[("controller", "joint_position")] == ("kinematic_fdi", "joint_position_corrected")
    assert inputs[("controller", "joint_velocity")] == ("kinematic_fdi", "joint_velocity_corrected")
    link_readers = {dst for (dst, _), (src, port) in inputs.items() if src == "station" and port == "link_status"}
    assert link_readers == ({"supervisor", "kinematic_fdi", "neural_fdi"} if hardware else set())
    conns = _connections(built.diagram)
    for src, src_port, dst, _ in conns:
        if src == "station":
            assert src_port in measured or dst.startswith("log_") or dst.startswith("sample_"), (src_port, dst)
    assert ("controller", "joint_torque_commanded", "station", "joint_torque_commanded") in conns
    assert ("supervisor", "joint_brake_commanded", "station", "joint_brake_commanded") in conns
    station = built.station.diagram
    outs = [station.get_output_port(i).get_name() for i in range(station.num_output_ports())]
    if hardware:
        # no plant and no fault schedule on this side: the station is the LCM link, the faults are the board's
        assert outs == list(HARDWARE_OUTPUTS) and not set(outs) & set(TRUTH_PORTS)
        assert not any(isinstance(s, MultibodyPlant) for s in station.GetSystems())
        assert built.scenario.faults == [] and "plant_state" not in built.loggers
    else:
        assert outs == [*STATION_OUTPUTS, *TRUTH_PORTS]
        assert "plant_state" in built.loggers


@pytest.mark.parametrize("overrides", [["reconfiguration: none"], ["fdi: {detector: none}"]])
def test_an_unsupervised_hardware_controller_side_wires_the_link_to_the_kinematic_fdi(overrides):
    """Without a supervisor the kinematic FDI still runs on hardware, and still reads ``link_status`` (its
    velocity increment test skips held statuses; the port is required there); a tick runs."""
    from pydrake.systems.analysis import Simulator

    scenario = load_scenario(overrides=[DEFAULT_SCENARIO_YAML, *VARIANTS["hardware"], *overrides])
    built = build_diagram(scenario)
    assert not built.diagram.HasSubsystemNamed("supervisor")
    assert ("station", "link_status", "kinematic_fdi", "link_status") in _connections(built.diagram)
    fdi = built.diagram.GetSubsystemByName("kinematic_fdi")
    ctx = built.diagram.CreateDefaultContext()
    Simulator(built.diagram, ctx).AdvanceTo(0.0)
    # the FDI's step reads link_status (an unconnected required port would raise here)
    assert np.isfinite(fdi.GetOutputPort("joint_position_corrected").Eval(fdi.GetMyContextFromRoot(ctx))).all()
