"""Two real processes over UDP multicast on loopback: `coopft servo` and `coopft simulate` with
hardware: true. Skipped unless the multicast group routes through lo (.ci/run adds the route), so no
packet (nor an IGMP report) leaves this machine."""

import json
import random
import shutil
import subprocess
import sys

import numpy as np
import pytest

from coopft_drake.scenario import default_scenario
from coopft_drake.simulation.run import simulate

COOPFT = [sys.executable, "-m", "coopft_drake"]
GROUP = "239.255.76.67"


def _multicast_on_loopback() -> bool:
    if shutil.which("ip") is None:
        return False
    r = subprocess.run(["ip", "route", "get", GROUP], capture_output=True, text=True, timeout=10)
    return r.returncode == 0 and " dev lo " in f" {r.stdout} "


pytestmark = pytest.mark.skipif(
    not _multicast_on_loopback(), reason=f"no route for {GROUP} via lo (ip route add 239.0.0.0/8 dev lo; see .ci/run)"
)


def _url() -> str:
    return f"udpm://{GROUP}:{random.randint(20000, 60000)}?ttl=0"  # a port of its own: no other run's traffic


def _run_pair(tmp_path, url: str, overrides: list, timeout: float = 120.0):
    sets = [a for o in overrides for a in ("--set", o)]
    board = subprocess.Popen(
        [*COOPFT, "servo", "--lcm-url", url, *sets, "--out", str(tmp_path / "board")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        ctrl = subprocess.run(
            [*COOPFT, "simulate", "--set", "hardware: true", "--set", f"lcm_url: '{url}'", *sets]
            + ["--out", str(tmp_path / "controller"), "--no-progress"],
            capture_output=True,
            text=True,
            timeout=timeout,
        )
        _, board_err = board.communicate(timeout=30)
    finally:
        if board.poll() is None:
            board.kill()
            board.wait(timeout=10)
    assert ctrl.returncode == 0, ctrl.stderr
    assert board.returncode == 0, board_err
    read = lambda side: json.loads((tmp_path / side / "summary.json").read_text())  # noqa: E731
    return read("controller"), read("board")


def test_two_processes_in_lockstep_match_the_in_process_fig3_run(tmp_path):
    ref = simulate(default_scenario(), progress=False)
    ctrl, board = _run_pair(tmp_path, _url(), [])
    assert ctrl["completed"] and board["completed"] and ctrl["link_fault"] is None
    period = default_scenario().control.period
    (d_ref,), (d_hw,) = ref.summary["detections"], ctrl["detections"]
    assert (d_hw["kind"], d_hw["arm"], d_hw["joint"]) == (d_ref["kind"], d_ref["arm"], d_ref["joint"])
    assert abs(d_hw["time"] - d_ref["time"]) <= period + 1e-9
    true_final = ref.log["load_pose_true"][-1]
    assert np.linalg.norm(np.asarray(board["final_load_pose"])[:2] - true_final[:2]) < 1e-3
    assert abs(ctrl["final_load_error"]["position"] - ref.summary["final_load_error"]["position"]) < 1e-3
    assert ctrl["link"]["statuses_received"] >= 100 and board["commands_received"] == 100
    np.testing.assert_allclose(board["final_load_pose"], true_final, atol=1e-12)  # in fact the same run


def test_two_processes_in_real_time(tmp_path):
    relaxed = "link: {mode: realtime, max_missed_periods: 10, max_status_age: 0.5}"  # a shared 2-core machine
    ctrl, board = _run_pair(tmp_path, _url(), ["duration: 1.5", "faults: []", relaxed])
    assert ctrl["completed"] and board["completed"], (ctrl["link_fault"], board["watchdog"])
    assert ctrl["link_fault"] is None and board["watchdog"] is None
    assert 1.0 < ctrl["wall_time"] and board["wall_time"] >= 1.5 - 1e-3  # the board kept the wall clock
    assert ctrl["final_load_error"]["position"] < 5e-3


def test_the_issue_14_attack_on_a_real_board_is_refused(tmp_path):
    """Issue 14: one servo_command_t with seq = 10**15 and 1 N m on joint 1, from another process, used to
    run the whole scenario (completed: true, commands_received: 1). Now the board refuses it (no nonce)."""
    import time

    from pydrake.lcm import DrakeLcm

    from coopft_drake.hardware.messages import make_command

    url = _url()
    board = subprocess.Popen(
        [*COOPFT, "servo", "--lcm-url", url, "--set", "link: {connect_timeout: 30}", "--out", str(tmp_path / "board")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert "waiting for the controller" in board.stderr.readline()
        attacker = DrakeLcm(url)
        attack = make_command(0.0, 10**15, [1.0, 0, 0, 0, 0, 0], [0] * 6).encode()
        for _ in range(50):  # until the board has gone (UDP: the first may arrive before it listens)
            attacker.Publish("COOPFT_SERVO_COMMAND", attack)
            if board.poll() is not None:
                break
            time.sleep(0.1)
        _, err = board.communicate(timeout=30)
    finally:
        if board.poll() is None:
            board.kill()
            board.wait(timeout=10)
    assert board.returncode == 0, err
    summary = json.loads((tmp_path / "board" / "summary.json").read_text())
    assert summary["completed"] is False and summary["commands_received"] == 0 and summary["ticks"] == 0
    assert summary["link_fault"]["reason"] == "foreign" and summary["commands_refused"]["foreign"] >= 1
    assert summary["watchdog"]["reason"].startswith("link fault (foreign)")
