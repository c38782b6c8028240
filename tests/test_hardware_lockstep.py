"""Lock-step over memq:// in one process (one shared DrakeLcm): same results as the in-process simulation;
link faults end the run safely with a clear summary."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator

from coopft_drake.hardware.run import simulate_hardware, simulate_in_process
from coopft_drake.hardware.servo import ServoBoard
from coopft_drake.scenario import default_scenario, load_scenario
from coopft_drake.simulation.diagram import build_diagram
from coopft_drake.simulation.run import simulate


@pytest.fixture(scope="module")
def fig3_reference():
    return simulate(default_scenario(), progress=False)


def test_lockstep_matches_the_in_process_simulation(fig3_reference, tmp_path):
    ref = fig3_reference
    res, board = simulate_in_process(default_scenario(), out_dir=tmp_path)
    s, b = res.summary, board.summary
    assert s["completed"] and b["completed"] and s["link_fault"] is None and b["watchdog"] is None
    assert s["fault_schedule"] == "servo_board" and b["faults_injected"][0]["kind"] == "FSJF"  # the schedule stays there
    # SPEC §4 types, nothing judged on this side
    assert s["faults_injected"] == [] and s["false_alarm"] is False
    assert s["first_detection_delay"] is None and s["isolated_correctly"] is None and s["max_stray"] is None
    period = default_scenario().control.period
    (d_ref,), (d_hw,) = ref.summary["detections"], s["detections"]
    assert (d_hw["kind"], d_hw["arm"], d_hw["joint"]) == (d_ref["kind"], d_ref["arm"], d_ref["joint"])
    assert abs(d_hw["time"] - d_ref["time"]) <= period + 1e-9
    assert s["reconfigurations"] == ref.summary["reconfigurations"]
    true_final = ref.log["load_pose_true"][-1]
    assert np.linalg.norm(np.asarray(b["final_load_pose"])[:2] - true_final[:2]) < 1e-3
    assert abs(s["final_load_error"]["position"] - ref.summary["final_load_error"]["position"]) < 1e-3
    # in fact bit for bit: the controller read the same samples and commanded the same torques
    for key in ("joint_position_measured", "joint_velocity_estimated", "wrist_wrench_measured", "joint_torque_commanded"):
        np.testing.assert_array_equal(res.log[key], ref.log[key])
    np.testing.assert_array_equal(b["final_load_pose"], true_final)
    assert json.loads((tmp_path / "summary.json").read_text())["hardware"] is True


LINK_FAULT_RUN = ["duration: 1.5", "faults: []", "link: {status_timeout: 0.05}"]


@pytest.mark.parametrize(
    "fault, kind, first_tick",
    [
        ("{kind: missing, onset: 0.5}", "missing", 0.5 + 3 * 0.05),  # 4th period without a status
        ("{kind: late, onset: 0.5, delay: 3}", "late", 0.5 + 3 * 0.05),  # arrives 3 periods late
        ("{kind: out_of_order, onset: 0.5}", "out_of_order", 0.5),
        ("{kind: nonfinite, onset: 0.5}", "nonfinite", 0.5),
    ],
)
def test_link_fault_brakes_safely_and_ends_with_a_summary(tmp_path, fault, kind, first_tick, caplog):
    controller = load_scenario(overrides=LINK_FAULT_RUN)
    board_scenario = load_scenario(overrides=[*LINK_FAULT_RUN, f"link: {{faults: [{fault}]}}"])
    res, board = simulate_in_process(controller, board_scenario, out_dir=tmp_path)
    s = res.summary
    assert s["completed"] is False and s["diverged"] is False
    assert s["link_fault"]["kind"] == kind and s["link_fault"]["time"] == pytest.approx(first_tick)
    assert s["link_fault"]["detail"] and kind.split("_")[0] in caplog.text.replace("-", "_")
    assert s["sim_time"] < 1.0
    # every brake engaged, zero torque: what the board applies at the end
    decoder = board.diagram.GetSubsystemByName("command_decoder")
    dec_ctx = decoder.GetMyContextFromRoot(board.context)
    assert decoder.GetOutputPort("joint_brake_commanded").Eval(dec_ctx).all()
    assert not decoder.GetOutputPort("joint_torque_commanded").Eval(dec_ctx).any()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["link_fault"]["kind"] == kind


def test_supervisor_brakes_every_joint_on_a_link_fault():
    s = dataclasses.replace(default_scenario(), hardware=True)
    sup = build_diagram(s, lcm=DrakeLcm("memq://")).diagram.GetSubsystemByName("supervisor")
    ctx = sup.CreateDefaultContext()
    sup.GetInputPort("joint_faults").FixValue(ctx, np.full(12, np.nan))
    sup.GetInputPort("joint_position").FixValue(ctx, np.zeros(6))
    sup.GetInputPort("joint_velocity").FixValue(ctx, np.zeros(6))
    sup.GetInputPort("link_status").FixValue(ctx, [0, np.nan, 0, 0, 3, -1])
    sim = Simulator(sup, ctx)
    sim.Initialize()
    sim.AdvanceTo(0.06)
    assert not sup.GetOutputPort("joint_brake_commanded").Eval(ctx).any()
    sup.GetInputPort("link_status").FixValue(ctx, [4, 0.1, 0, 0, 3, 4])  # nonfinite status at t = 0.1
    sim.AdvanceTo(0.11)
    assert sup.GetOutputPort("joint_brake_commanded").Eval(ctx).all()
    sup.GetInputPort("link_status").FixValue(ctx, [0, np.nan, 0, 0, 3, -1])
    sim.AdvanceTo(1.0)
    assert sup.GetOutputPort("joint_brake_commanded").Eval(ctx).all()  # never released


def test_controller_without_a_board_stops_after_the_connect_timeout(tmp_path):
    s = load_scenario(overrides=["duration: 1.0", "{hardware: true, lcm_url: 'memq://', link: {connect_timeout: 0.1}}"])
    res = simulate_hardware(s, tmp_path, lcm=DrakeLcm("memq://"))
    assert res.summary["completed"] is False and res.summary["link_fault"]["kind"] == "missing"
    assert "connect_timeout" in res.summary["link_fault"]["detail"]
    assert (tmp_path / "summary.json").is_file()


def test_board_without_a_controller_brakes_and_stops(tmp_path):
    s = load_scenario(overrides=["duration: 1.0", "{lcm_url: 'memq://', link: {connect_timeout: 0.1}}"])
    board = ServoBoard(s, DrakeLcm("memq://"))
    summary = board.run(tmp_path)
    assert summary["completed"] is False and "no command" in summary["stop_reason"]
    assert summary["watchdog"]["reason"].startswith("no command")
    assert json.loads((tmp_path / "summary.json").read_text())["role"] == "servo_board"


def test_board_scenario_is_its_own():
    """The controller side's scenario may list faults: they are ignored (the board's are the real ones)."""
    s = dataclasses.replace(default_scenario(), duration=0.5)
    res, board = simulate_in_process(s, dataclasses.replace(s, faults=[]))
    assert res.summary["faults_injected"] == [] and res.summary["fault_schedule"] == "servo_board"
    assert board.summary["faults_injected"] == []


def _pair_with_garbage(tmp_path, channel_of, tick: int):
    """The in-process pair of LINK_FAULT_RUN over one memq:// bus; right after the board's status of
    ``tick`` (i.e. while the controller computes that tick), bytes that are no LCM message of either type
    go out on the channel ``channel_of(scenario.link)``."""
    s = load_scenario(overrides=[*LINK_FAULT_RUN, "lcm_url: 'memq://'"])
    lcm = DrakeLcm("memq://")
    board = ServoBoard(s, lcm)
    board.start()
    sent = []

    def idle():
        board.poll()
        if board.summary is None and board.context.get_time() > tick * s.control.period and not sent:
            lcm.Publish(channel_of(s.link), b"\x00not an LCM message")
            sent.append(board.context.get_time())

    res = simulate_hardware(dataclasses.replace(s, hardware=True), tmp_path / "controller", lcm=lcm, idle=idle)
    lcm.HandleSubscriptions(0)  # the last command (as simulate_in_process does)
    board.poll()
    board.finish("the controller side stopped")
    board.write_outputs(tmp_path / "board")
    assert sent
    read = lambda side: json.loads((tmp_path / side / "summary.json").read_text())  # noqa: E731
    return res, board, read("controller"), read("board")


def test_undecodable_status_is_a_malformed_link_fault(tmp_path):
    """drake's subscriber used to raise 'Decode error' at the next step (the run ended as an error)."""
    res, board, ctrl, _ = _pair_with_garbage(tmp_path, lambda link: link.status_channel, 5)
    assert "error" not in ctrl and ctrl["completed"] is False
    assert ctrl["link_fault"]["kind"] == "malformed" and ctrl["link_fault"]["time"] == pytest.approx(0.25)
    assert "decode" in ctrl["link_fault"]["detail"] and ctrl["link"]["undecodable_statuses"] == 1
    decoder = board.diagram.GetSubsystemByName("command_decoder")
    dec_ctx = decoder.GetMyContextFromRoot(board.context)
    assert decoder.GetOutputPort("joint_brake_commanded").Eval(dec_ctx).all()  # the safe command arrived
    assert not decoder.GetOutputPort("joint_torque_commanded").Eval(dec_ctx).any()


def test_undecodable_command_trips_the_board(tmp_path):
    res, board, ctrl, b = _pair_with_garbage(tmp_path, lambda link: link.command_channel, 5)
    assert b["link_fault"]["kind"] == "malformed" and "decode" in b["link_fault"]["detail"]
    assert b["watchdog"]["reason"].startswith("link fault (malformed)") and b["completed"] is False
    assert b["undecodable_commands"] == 1 and b["sim_time"] < 0.5
    assert ctrl["link_fault"]["kind"] == "refused_by_board"  # the board said so in its last status
    assert ctrl["link"]["board_commands_refused"]["undecodable"] == 1


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_board_run_stops_on_an_undecodable_command_and_writes_its_summary(tmp_path, mode):
    s = load_scenario(overrides=["duration: 1.0", f"{{lcm_url: 'memq://', link: {{mode: {mode}, connect_timeout: 2.0}}}}"])
    lcm = DrakeLcm("memq://")
    board = ServoBoard(s, lcm)
    lcm.Publish(s.link.command_channel, b"garbage")
    summary = board.run(tmp_path)
    assert summary["link_fault"]["kind"] == "malformed" and summary["watchdog"] is not None
    assert json.loads((tmp_path / "summary.json").read_text())["link_fault"]["kind"] == "malformed"
    assert (tmp_path / "log.npz").is_file()


def test_a_sensor_fault_on_the_board_is_not_a_divergence(tmp_path):
    """The run loop's stop test reads the FDI-corrected joints: a JPF's biased encoder reading broke the
    measured loop closure and stopped the run as 'diverged' at the onset, though the FDI had handled it."""
    scenario = Path(__file__).resolve().parents[1] / "scenarios" / "fig6_jpf.yaml"
    ref = simulate(load_scenario(scenario, ["duration: 2.0"]), progress=False)
    res, board = simulate_in_process(load_scenario(scenario, ["duration: 2.0"]), out_dir=tmp_path)
    s = res.summary
    assert s["completed"] and not s["diverged"] and board.summary["completed"]
    assert [d["kind"] for d in s["detections"]] == [d["kind"] for d in ref.summary["detections"]] == ["JPF"]
    np.testing.assert_array_equal(board.summary["final_load_pose"], ref.log["load_pose_true"][-1])


def test_late_statuses_of_any_delay_arrive_late(tmp_path):
    """The board kept 16 statuses: a late fault with delay >= 16 sent nothing at all (a silent 'missing',
    here not even that before the end). Its buffer is now sized from the link faults."""
    controller = load_scenario(
        overrides=["duration: 2.0", "faults: []", "link: {status_timeout: 0.05, max_missed_periods: 30}"]
    )
    board_scenario = load_scenario(
        overrides=["duration: 2.0", "faults: []", "link: {faults: [{kind: late, onset: 0.5, delay: 20}]}"]
    )
    res, board = simulate_in_process(controller, board_scenario, out_dir=tmp_path)
    fault = res.summary["link_fault"]
    assert fault["kind"] == "late" and fault["time"] == pytest.approx(0.5 + 20 * 0.05)
    assert "sampled 1.000 s before" in fault["detail"]
    assert len(board._sent) <= 21
