"""The hardware station: same port names as the simulated one, wiring without truth, LeafSystem units."""

import numpy as np
import pytest
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from test_wiring import CONTROLLER_SIDE, _connections

from coopft_drake.hardware.interface import (
    HARDWARE_OUTPUTS,
    ServoCommandEncoder,
    ServoStatusDecoder,
    make_tolerant_subscriber,
)
from coopft_drake.hardware.lcmtypes import servo_command_t, servo_status_t
from coopft_drake.hardware.link import LINK_MALFORMED, LINK_NONFINITE, LINK_OK, LINK_STATUS_SIZE, LinkLimits
from coopft_drake.hardware.messages import UNDECODABLE, make_command, make_status, undecodable_status
from coopft_drake.hardware.servo import ServoBoard, ServoCommandDecoder, ServoStatusSampler
from coopft_drake.plant.station import STATION_INPUTS, STATION_OUTPUTS
from coopft_drake.scenario import default_scenario
from coopft_drake.simulation.diagram import build_diagram

T = 0.05


def _ports(system):
    inputs = [system.get_input_port(i).get_name() for i in range(system.num_input_ports())]
    return inputs, [system.get_output_port(i).get_name() for i in range(system.num_output_ports())]


@pytest.fixture(scope="module")
def built_pair():
    s = default_scenario()
    simulated = build_diagram(s)
    s.hardware = True
    return simulated, build_diagram(s, lcm=DrakeLcm("memq://"))


def test_hardware_station_has_the_simulated_station_port_names(built_pair):
    simulated, hardware = built_pair
    sim_in, sim_out = _ports(simulated.station.diagram)
    hw_in, hw_out = _ports(hardware.station.diagram)
    assert hw_in == sim_in == list(STATION_INPUTS)
    assert hw_out == list(HARDWARE_OUTPUTS) == [*STATION_OUTPUTS, "link_status"]
    assert sim_out[: len(STATION_OUTPUTS)] == list(STATION_OUTPUTS)
    assert hardware.station.diagram.get_name() == "station"


def test_controller_side_is_wired_identically_and_sees_no_truth(built_pair):
    simulated, hardware = built_pair
    hw = _connections(hardware.diagram)
    link = ("station", "link_status", "supervisor", "link_status")
    assert link in hw
    assert sorted(c for c in hw if c[:2] != link[:2] and not c[2].startswith("log_")) == sorted(
        c for c in _connections(simulated.diagram) if not c[2].startswith("log_")
    )
    for src, src_port, dst, dst_port in hw:
        if dst in CONTROLLER_SIDE:
            ok = (src == "station" and src_port in HARDWARE_OUTPUTS) or src in CONTROLLER_SIDE or src == "trajectory"
            assert ok, f"{dst}.{dst_port} <- {src}.{src_port}"
    systems = [*hardware.diagram.GetSystems(), *hardware.station.diagram.GetSystems()]
    names = {s.get_name() for s in systems}
    for truth in ("plant", "scene_graph", "fault_injector", "encoders", "position_fault_channel", "log_plant_state"):
        assert truth not in names
    assert hardware.scenario.faults == [] and simulated.scenario.faults  # the fault schedule stays with the board
    for sys_ in systems:
        assert sys_.get_name() and not sys_.get_name().startswith(("drake/", "LcmSubscriberSystem("))


def test_servo_board_diagram_is_named():
    board = ServoBoard(default_scenario(), DrakeLcm("memq://"))
    names = [s.get_name() for s in board.diagram.GetSystems()]
    assert names == ["station", "command_decoder", "status_sampler"]  # commands reach the decoder only once admitted
    assert board.diagram.get_name() == "servo_board"


def _decoder_context(n=6):
    dec = ServoStatusDecoder(n, T, LinkLimits(3, 0.1))
    return dec, dec.CreateDefaultContext()


NONCE = 0x1234_5678_9ABC_DEF0


def _status(k, q0=0.0, n=6, nonce=NONCE, **kw):
    q = np.full(n, q0)
    return make_status(k * T, k, k - 1, q, 0.5 * q, 2.0 * q, np.zeros(n), nonce, **kw)


def test_status_decoder_accepts_holds_and_latches():
    dec, ctx = _decoder_context()
    port = dec.GetInputPort("servo_status")
    q_out = dec.GetOutputPort("joint_position_measured")
    link_out = dec.GetOutputPort("link_status")
    port.FixValue(ctx, _status(0, 0.1))
    np.testing.assert_array_equal(q_out.Eval(ctx), np.full(6, 0.1))
    np.testing.assert_array_equal(dec.GetOutputPort("joint_velocity_estimated").Eval(ctx), np.full(6, 0.05))
    assert link_out.Eval(ctx)[0] == LINK_OK and link_out.size() == LINK_STATUS_SIZE
    sim = Simulator(dec, ctx)
    sim.Initialize()
    sim.AdvanceTo(0.5 * T)  # the tick-0 update stored the sample
    np.testing.assert_array_equal(q_out.Eval(ctx), np.full(6, 0.1))
    assert link_out.Eval(ctx)[4] == 0  # last accepted seq
    bad = _status(1, 0.2)
    bad.joint_position = [float("nan")] * 6
    port.FixValue(ctx, bad)
    sim.AdvanceTo(T)  # at tick 1, before its update: the check runs on the new message
    status = link_out.Eval(ctx)
    assert status[0] == LINK_NONFINITE and status[1] == pytest.approx(T) and status[5] == 1
    np.testing.assert_array_equal(q_out.Eval(ctx), np.full(6, 0.1))  # the last good reading is held
    sim.AdvanceTo(1.5 * T)
    port.FixValue(ctx, _status(2, 0.3))
    sim.AdvanceTo(2.5 * T)
    assert link_out.Eval(ctx)[0] == LINK_NONFINITE  # latched
    np.testing.assert_array_equal(q_out.Eval(ctx), np.full(6, 0.1))


def test_tolerant_subscriber_turns_undecodable_bytes_into_a_malformed_status():
    """drake's own serializer raises ValueError('Decode error') at the step after a bad message; ours
    outputs the stand-in, which the decoder reports as a malformed link fault."""
    lcm = DrakeLcm("memq://")
    sub = make_tolerant_subscriber("STATUS", servo_status_t, lcm, undecodable_status)
    dec = ServoStatusDecoder(6, T, LinkLimits(3, 0.1))
    ctx, dec_ctx = sub.CreateDefaultContext(), dec.CreateDefaultContext()
    sim = Simulator(sub, ctx)
    sim.Initialize()
    lcm.Publish("STATUS", _status(0, 0.1).encode())
    lcm.HandleSubscriptions(0)
    sim.AdvanceTo(T)
    assert sub.get_output_port().Eval(ctx).seq == 0
    for garbage in (b"not an LCM message", _status(1, 0.1).encode()[:30]):  # wrong fingerprint, truncated
        lcm.Publish("STATUS", garbage)
        lcm.HandleSubscriptions(0)
        sim.AdvanceTo(sim.get_context().get_time() + T)  # the subscriber decodes in this step: no exception
        msg = sub.get_output_port().Eval(ctx)
        assert msg.num_joints == UNDECODABLE
        dec.GetInputPort("servo_status").FixValue(dec_ctx, msg)
        assert dec.GetOutputPort("link_status").Eval(dec_ctx)[0] == LINK_MALFORMED


def test_command_encoder_stamps_the_tick_and_fails_safe():
    enc = ServoCommandEncoder(6, T)
    ctx = enc.CreateDefaultContext()
    enc.GetInputPort("joint_torque_commanded").FixValue(ctx, np.arange(6.0))
    ctx.SetTime(3 * T + 1e-4)
    msg = enc.GetOutputPort("servo_command").Eval(ctx)
    assert (msg.seq, msg.utime) == (3, 150000) and list(msg.joint_torque) == list(np.arange(6.0))
    assert list(msg.joint_brake) == [0] * 6  # brake input unconnected: released
    enc.GetInputPort("joint_brake_commanded").FixValue(ctx, [1, 0, 0, 0, 0, 0])
    assert list(enc.GetOutputPort("servo_command").Eval(ctx).joint_brake) == [1, 0, 0, 0, 0, 0]
    enc.GetInputPort("link_status").FixValue(ctx, [LINK_NONFINITE, 0.1, 0, 0, 2, 3])
    msg = enc.GetOutputPort("servo_command").Eval(ctx)
    assert not any(msg.joint_torque) and all(msg.joint_brake)


def test_command_decoder_applies_commands_safely():
    dec = ServoCommandDecoder(6)
    ctx = dec.CreateDefaultContext()
    port = dec.GetInputPort("servo_command")
    tau, brake, seq = (dec.GetOutputPort(name) for name in ("joint_torque_commanded", "joint_brake_commanded", "command_seq"))
    port.FixValue(ctx, servo_command_t())
    assert not tau.Eval(ctx).any() and not brake.Eval(ctx).any() and seq.Eval(ctx)[0] == -1
    port.FixValue(ctx, make_command(0.05, 1, np.arange(6.0), [0, 0, 1, 0, 0, 0]))
    np.testing.assert_array_equal(tau.Eval(ctx), np.arange(6.0))
    np.testing.assert_array_equal(brake.Eval(ctx), [0, 0, 1, 0, 0, 0])
    assert seq.Eval(ctx)[0] == 1
    port.FixValue(ctx, make_command(0.05, 2, [np.inf, 0, 0, 0, 0, 0], np.zeros(6)))
    assert not tau.Eval(ctx).any() and brake.Eval(ctx).all()
    port.FixValue(ctx, make_command(0.05, 3, np.arange(6.0), np.zeros(6)))
    dec.trip(ctx)
    assert not tau.Eval(ctx).any() and brake.Eval(ctx).all()


def test_status_sampler_samples_at_the_tick():
    smp = ServoStatusSampler(6, T)
    ctx = smp.CreateDefaultContext()
    values = {"joint_position_measured": 1.0, "joint_velocity_estimated": 2.0, "wrist_wrench_measured": 3.0}
    for name, v in values.items():
        smp.GetInputPort(name).FixValue(ctx, np.full(6, v))
    smp.GetInputPort("joint_brake_applied").FixValue(ctx, np.ones(6))
    smp.GetInputPort("command_seq").FixValue(ctx, [4.0])
    sim = Simulator(smp, ctx)
    sim.Initialize()
    sim.AdvanceTo(2 * T + 1e-4)  # samples at 0, T, 2T
    smp.GetInputPort("joint_position_measured").FixValue(ctx, np.full(6, 9.0))  # between ticks: not sampled
    msg = smp.GetOutputPort("servo_status").Eval(ctx)
    assert (msg.seq, msg.utime, msg.command_seq) == (2, 100000, 4)
    assert list(msg.joint_position) == [1.0] * 6 and list(msg.wrist_wrench) == [3.0] * 6 and list(msg.joint_brake) == [1] * 6
