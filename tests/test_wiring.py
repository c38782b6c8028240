"""Structural checks of the diagram: names, and what the controller side may read."""

from coopft_drake.plant.station import STATION_INPUTS, STATION_OUTPUTS
from coopft_drake.scenario import Scenario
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
