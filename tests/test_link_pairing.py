"""The servo link admits only its paired controller (issue 14; docs/lcm_link.md).

A fake controller over memq:// drives the board in-process (as tests/test_hardware_lockstep.py does) and
sends what a foreign, stale or broken sender would: each is refused, every brake engaged with zero
torque, the run ends, the refusal is counted per reason and recorded in the board's summary and (through
the board's last status) in the controller side's."""

import dataclasses
import json

import numpy as np
import pytest
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator

from coopft_drake.hardware.interface import ServoStatusDecoder, join_nonce
from coopft_drake.hardware.lcmtypes import servo_command_t, servo_status_t
from coopft_drake.hardware.link import LINK_FOREIGN, LINK_OK, LinkLimits
from coopft_drake.hardware.messages import make_command, make_status
from coopft_drake.hardware.run import simulate_hardware
from coopft_drake.hardware.servo import ServoBoard
from coopft_drake.scenario import load_scenario

RUN = ["duration: 1.0", "faults: []", "lcm_url: 'memq://'", "link: {status_timeout: 0.05, command_timeout: 1.0}"]
N = 6
T = 0.05
CREEP = 1e-5  # what the brakes let a held joint creep [rad] (README: torque / Kd, ~1e-6 rad)


def pump(lcm) -> None:
    while lcm.HandleSubscriptions(0) > 0:
        pass


class FakeController:
    """Reads the board's statuses on a memq:// bus and publishes whatever a test wants on the command channel."""

    def __init__(self, scenario, lcm, board):
        self.s, self.lcm, self.board = scenario, lcm, board
        self.statuses = []
        lcm.Subscribe(scenario.link.status_channel, lambda data: self.statuses.append(servo_status_t.decode(data)))

    @property
    def nonce(self) -> int:
        return int(self.statuses[0].nonce)

    def command(self, k, torque=None, brake=None, nonce=None) -> servo_command_t:
        torque = np.zeros(N) if torque is None else torque
        brake = np.zeros(N) if brake is None else brake
        return make_command(k * T, k, torque, brake, self.nonce if nonce is None else nonce)

    def send(self, msg) -> bool:
        """Publishes ``msg`` (a message or raw bytes), lets the board handle it and poll once."""
        self.lcm.Publish(self.s.link.command_channel, msg if isinstance(msg, bytes) else msg.encode())
        pump(self.lcm)
        done = self.board.poll()
        pump(self.lcm)  # what the board published in return
        return done


def _board(overrides=()):
    s = load_scenario(overrides=[*RUN, *overrides])
    lcm = DrakeLcm("memq://")
    board = ServoBoard(s, lcm)
    ctrl = FakeController(s, lcm, board)
    board.start()
    pump(lcm)
    return s, board, ctrl


def _true_q(board) -> np.ndarray:
    return board._true_q()


def _decoder_outputs(board):
    dec = board.diagram.GetSubsystemByName("command_decoder")
    ctx = dec.GetMyContextFromRoot(board.context)
    return (
        dec.GetOutputPort("joint_torque_commanded").Eval(ctx),
        dec.GetOutputPort("joint_brake_commanded").Eval(ctx),
        dec.GetInputPort("servo_command").Eval(ctx),
    )


def _assert_braked_and_still(board, q_ref):
    """Zero torque, every brake, and the plant held where it was (beyond the brakes' creep) for 0.5 s more."""
    tau, brake, _ = _decoder_outputs(board)
    assert not tau.any() and brake.all()
    t = board.context.get_time()
    board.simulator.AdvanceTo(t + T)  # the brakes engage from the next plant step
    q0 = _true_q(board)
    board.simulator.AdvanceTo(t + 0.5)
    assert np.abs(_true_q(board) - q0).max() < CREEP
    if q_ref is not None:
        assert np.abs(_true_q(board) - q_ref).max() < CREEP


def test_the_board_publishes_a_nonce_and_the_paired_controller_drives_it():
    s, board, ctrl = _board()
    assert ctrl.nonce == board.nonce and 0 < board.nonce < 2**63
    assert board.nonce != ServoBoard(s, DrakeLcm("memq://")).nonce  # drawn anew per run
    for k in range(4):
        assert not ctrl.send(ctrl.command(k))
    assert board._k == 4 and {m.nonce for m in ctrl.statuses} == {board.nonce}
    assert not ctrl.send(ctrl.command(3))  # an exact re-send of the last command (UDP re-send): no fault
    assert board._duplicates == 1 and board._refusal is None and board._k == 4
    assert all(m.command_fault == 0 for m in ctrl.statuses)


def test_a_valid_torque_does_move_the_plant():
    """The positive control of the checks below: the motion a refused 1 N m would have caused."""
    s, board, ctrl = _board()
    q0 = _true_q(board)
    for k in range(4):
        ctrl.send(ctrl.command(k, torque=[1.0, 0, 0, 0, 0, 0]))
    assert np.abs(_true_q(board) - q0).max() > 100 * CREEP


def _attacks(ctrl, k):
    """(name, bytes, refusal reason) a foreign or broken sender puts on the command channel at tick k."""
    one = [1.0, 0, 0, 0, 0, 0]
    no_joints = ctrl.command(k)
    no_joints.num_joints, no_joints.joint_torque, no_joints.joint_brake = 0, [], []
    brake7 = ctrl.command(k)
    brake7.joint_brake = [7, 0, 0, 0, 0, 0]
    return [
        ("seq 1e15, no nonce (the issue's attack)", make_command(k * T, 10**15, one, np.zeros(N)).encode(), "foreign"),
        ("seq 1e15 with the stolen nonce", make_command(k * T, 10**15, one, np.zeros(N), ctrl.nonce).encode(), "sequence"),
        ("seq one tick ahead", ctrl.command(k + 1, torque=one).encode(), "sequence"),
        ("wrong nonce", ctrl.command(k, torque=one, nonce=ctrl.nonce ^ 1).encode(), "foreign"),
        ("num_joints 0", no_joints.encode(), "malformed"),
        ("NaN torque", ctrl.command(k, torque=[np.nan, 0, 0, 0, 0, 0]).encode(), "nonfinite"),
        ("inf torque", ctrl.command(k, torque=[0, 0, 0, 0, 0, -np.inf]).encode(), "nonfinite"),
        ("wrong size", make_command(k * T, k, np.ones(9), np.zeros(9), ctrl.nonce).encode(), "malformed"),
        ("brake flag 7", brake7.encode(), "malformed"),
        ("garbage bytes", b"\x00not an LCM message", "undecodable"),
        ("truncated command", ctrl.command(k, torque=one).encode()[:40], "undecodable"),
    ]


ATTACK_NAMES = [a[0] for a in _attacks(type("C", (), {"nonce": 5, "command": FakeController.command})(), 0)]


@pytest.mark.parametrize("index", range(len(ATTACK_NAMES)), ids=ATTACK_NAMES)
@pytest.mark.parametrize("at_tick", [0, 3])
def test_a_foreign_or_broken_command_is_refused_with_brakes_on(index, at_tick, tmp_path):
    s, board, ctrl = _board()
    for k in range(at_tick):
        ctrl.send(ctrl.command(k))
    name, data, reason = _attacks(ctrl, at_tick)[index]
    q_before = _true_q(board)
    assert ctrl.send(data), name  # the run ends
    b = board.summary
    assert b["completed"] is False and b["stop_reason"].startswith("link fault")
    assert b["link_fault"]["reason"] == reason and b["commands_refused"][reason] == 1
    assert sum(b["commands_refused"].values()) == 1 and b["commands_received"] == at_tick
    assert b["watchdog"] is not None and b["ticks"] == at_tick  # not one period simulated on it
    last = ctrl.statuses[-1]  # the board told the controller side
    assert last.nonce == board.nonce and last.command_fault > 0 and sum(last.commands_refused) == 1
    _, _, applied = _decoder_outputs(board)
    assert applied.seq == at_tick - 1 if at_tick else applied.num_joints == 0  # never reached the decoder
    _assert_braked_and_still(board, q_before if at_tick == 0 else None)
    board.write_outputs(tmp_path)
    assert json.loads((tmp_path / "summary.json").read_text())["commands_refused"][reason] == 1
    assert ctrl.send(ctrl.command(at_tick))  # a valid command afterwards changes nothing: braked for good
    assert board.summary["commands_received"] == at_tick


@pytest.mark.parametrize(
    "index, reason", [(0, "foreign"), (1, "sequence"), (4, "malformed"), (5, "nonfinite"), (9, "undecodable")]
)
def test_both_summaries_record_a_refused_command(tmp_path, index, reason):
    """The in-process pair (the real controller side) with an attack injected while it runs: the board
    refuses it and brakes, the controller side stops with link_fault refused_by_board and the board's counts."""
    s = load_scenario(overrides=RUN)
    lcm = DrakeLcm("memq://")
    board = ServoBoard(s, lcm)
    spy = FakeController(s, lcm, board)
    board.start()
    sent = []

    def idle():
        board.poll()
        if board.summary is None and board._k >= 5 and not sent:
            data = _attacks(spy, board._k)[index][1]
            lcm.Publish(s.link.command_channel, data)
            sent.append(board._k)

    res = simulate_hardware(dataclasses.replace(s, hardware=True), tmp_path / "controller", lcm=lcm, idle=idle)
    pump(lcm)
    board.poll()
    board.finish("the controller side stopped")
    c, b = res.summary, board.summary
    assert sent and b["link_fault"]["reason"] == reason and b["commands_refused"][reason] == 1
    assert b["completed"] is False and b["watchdog"]["reason"].startswith("link fault")
    assert c["completed"] is False and c["link_fault"]["kind"] == "refused_by_board"
    assert reason in c["link_fault"]["detail"] and c["link"]["board_commands_refused"][reason] == 1
    assert json.loads((tmp_path / "controller" / "summary.json").read_text())["link_fault"]["kind"] == "refused_by_board"
    tau, brake, _ = _decoder_outputs(board)
    assert not tau.any() and brake.all()


def test_the_controller_side_refuses_a_foreign_status():
    dec = ServoStatusDecoder(N, T, LinkLimits(3, 0.1))
    ctx = dec.CreateDefaultContext()
    port, link = dec.GetInputPort("servo_status"), dec.GetOutputPort("link_status")
    q = np.zeros(N)
    port.FixValue(ctx, make_status(0.0, 0, -1, q, q, q, q, nonce=41))
    sim = Simulator(dec, ctx)
    sim.Initialize()
    assert link.Eval(ctx)[0] == LINK_OK and join_nonce(dec.GetOutputPort("pairing").Eval(ctx)) == 41
    sim.AdvanceTo(0.5 * T)
    port.FixValue(ctx, make_status(T, 1, 0, q, q, q, q, nonce=42))  # another board on the bus
    sim.AdvanceTo(T)
    assert link.Eval(ctx)[0] == LINK_FOREIGN
    dec2 = ServoStatusDecoder(N, T, LinkLimits(3, 0.1))
    ctx2 = dec2.CreateDefaultContext()
    dec2.GetInputPort("servo_status").FixValue(ctx2, make_status(0.0, 0, -1, q, q, q, q))  # no nonce at all
    assert dec2.GetOutputPort("link_status").Eval(ctx2)[0] == LINK_FOREIGN


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_the_watchdog_of_either_mode_means_not_completed(tmp_path, mode):
    """The realtime board used to report completed: true, stop_reason: null after its watchdog tripped."""
    s = load_scenario(overrides=[*RUN, f"link: {{mode: {mode}, command_timeout: 0.3, connect_timeout: 2.0}}"])
    lcm = DrakeLcm("memq://")
    board = ServoBoard(s, lcm, nonce=1234)
    lcm.Publish(s.link.command_channel, make_command(0.0, 0, np.zeros(N), np.zeros(N), 1234).encode())  # then silence
    summary = board.run(tmp_path)
    assert summary["commands_received"] == 1 and summary["watchdog"] is not None
    assert summary["completed"] is False and summary["stop_reason"]
    assert ("no new command" if mode == "realtime" else "no command") in summary["stop_reason"]
    tau, brake, _ = _decoder_outputs(board)
    assert not tau.any() and brake.all()
    assert json.loads((tmp_path / "summary.json").read_text())["completed"] is False
