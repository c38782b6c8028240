"""Ctrl-C and SIGTERM: both sides engage every brake (zero torque), write their outputs, then re-raise."""

import dataclasses
import json
import select
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from pydrake.lcm import DrakeLcm

from coopft_drake.hardware.lcmtypes import servo_command_t
from coopft_drake.hardware.run import simulate_hardware
from coopft_drake.hardware.servo import ServoBoard
from coopft_drake.scenario import load_scenario
from coopft_drake.simulation import run as simulation_run

COOPFT = [sys.executable, "-m", "coopft_drake"]
RUN = ["duration: 1.0", "faults: []", "lcm_url: 'memq://'", "link: {status_timeout: 0.05}"]


def _read_line(stream, timeout: float) -> str:
    """The next line of a subprocess pipe, or '' after ``timeout`` s."""
    ready, _, _ = select.select([stream], [], [], timeout)
    return stream.readline() if ready else ""


def test_servo_stopped_with_sigterm_brakes_and_writes_its_outputs(tmp_path):
    """`coopft servo --out DIR &` then `kill`: no traceback, summary.json and log.npz written."""
    out = tmp_path / "board"
    cmd = [*COOPFT, "servo", "--lcm-url", "memq://", "--set", "link: {connect_timeout: 30}", "--out", str(out)]
    board = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = _read_line(board.stderr, 30.0)
        assert "waiting for the controller" in line, line
        time.sleep(0.3)  # into the lock-step wait for the first command
        board.send_signal(signal.SIGTERM)
        _, err = board.communicate(timeout=20)
    finally:
        if board.poll() is None:
            board.kill()
            board.wait(timeout=10)
    assert board.returncode == 128 + signal.SIGTERM, err
    assert "Traceback" not in err and "interrupted (SIGTERM)" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["completed"] is False and summary["stop_reason"] == "interrupted (SIGTERM)"
    assert summary["watchdog"]["reason"] == "interrupted (SIGTERM)"
    assert (out / "log.npz").is_file()


def test_board_interrupted_mid_run_trips_its_watchdog_and_writes(tmp_path, monkeypatch):
    s = load_scenario(overrides=RUN)
    board = ServoBoard(s, DrakeLcm("memq://"))
    polls = []

    def interrupted_poll():
        polls.append(1)
        if len(polls) == 3:
            raise KeyboardInterrupt
        return False

    monkeypatch.setattr(board, "poll", interrupted_poll)
    with pytest.raises(KeyboardInterrupt):
        board.run(tmp_path)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["stop_reason"] == "interrupted (KeyboardInterrupt)" and summary["watchdog"] is not None
    decoder = board.diagram.GetSubsystemByName("command_decoder")
    dec_ctx = decoder.GetMyContextFromRoot(board.context)
    assert decoder.GetOutputPort("joint_brake_commanded").Eval(dec_ctx).all()
    assert not decoder.GetOutputPort("joint_torque_commanded").Eval(dec_ctx).any()
    assert (tmp_path / "log.npz").is_file()


def test_controller_interrupted_sends_the_safe_command_and_writes(tmp_path):
    s = load_scenario(overrides=RUN)
    lcm = DrakeLcm("memq://")
    board = ServoBoard(s, lcm)
    board.start()
    commands = []
    lcm.Subscribe(s.link.command_channel, lambda data: commands.append(servo_command_t.decode(data)))

    def idle():
        board.poll()
        if board.context.get_time() > 0.25:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        simulate_hardware(dataclasses.replace(s, hardware=True), tmp_path, lcm=lcm, idle=idle)
    lcm.HandleSubscriptions(0)
    last = commands[-1]
    assert all(last.joint_brake) and not any(last.joint_torque)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["error"] == "KeyboardInterrupt" and summary["completed"] is False
    assert (tmp_path / "log.npz").is_file()


def test_simulation_interrupted_writes_its_outputs(tmp_path, monkeypatch):
    def interrupted(simulator, built, duration, progress, reason):
        simulator.AdvanceTo(0.2)
        raise KeyboardInterrupt

    monkeypatch.setattr(simulation_run, "_advance_with_progress", interrupted)
    with pytest.raises(KeyboardInterrupt):
        simulation_run.simulate(load_scenario(overrides=["duration: 1.0"]), tmp_path, progress=False)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["completed"] is False and summary["sim_time"] == pytest.approx(0.2)
    assert np.load(tmp_path / "log.npz")["time"].size > 0


def test_simulate_stopped_by_sigterm_writes_its_summary(tmp_path):
    """`coopft simulate` killed with SIGTERM mid-run: the outputs so far are written, one line, exit 143."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "run"
    p = subprocess.Popen(
        [sys.executable, "-m", "coopft_drake", "simulate", "--set", "duration: 600.0", "--no-progress", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(10.0)  # past start-up (a fresh checkout compiles its .pyc first), inside the 600 s simulation (~35 s)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 128 + signal.SIGTERM, err
    assert "interrupted" in err and "Traceback" not in err
    summary = (out / "summary.json").read_text()
    assert '"completed": false' in summary and "KeyboardInterrupt" in summary
