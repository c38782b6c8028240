"""`coopft lcmlog LOG --out DIR` on a real `lcm-logger` recording of a two-process hardware run
(`coopft servo` + `coopft simulate` with hardware: true over UDP multicast on lo), and training from the
converted directory with its faults.yaml sidecar. The recording tests skip unless the multicast group
routes through lo (.ci/run adds the route), so no packet leaves this machine. Bad input: one line, exit 2,
nothing written; and the `.lcm` files ship in the wheel."""

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import lcm
import numpy as np
import pytest

from coopft_drake.cli import main
from coopft_drake.hardware.lcmtypes import servo_status_t
from coopft_drake.hardware.messages import make_status
from coopft_drake.simulation.run_log import load_run

COOPFT = [sys.executable, "-m", "coopft_drake"]
GROUP = "239.255.76.67"
REPO = Path(__file__).resolve().parents[1]
READINGS = ("position_measured", "velocity_estimated", "torque_commanded")
"""log.parquet columns the bus carries (with the wrist wrenches), per joint."""
NOT_ON_THE_BUS = ("position_corrected", "velocity_corrected", "residual", "position_true", "velocity_true")


def _multicast_on_loopback() -> bool:
    if shutil.which("ip") is None:
        return False
    r = subprocess.run(["ip", "route", "get", GROUP], capture_output=True, text=True, timeout=10)
    return r.returncode == 0 and " dev lo " in f" {r.stdout} "


needs_multicast = pytest.mark.skipif(
    not _multicast_on_loopback(), reason=f"no route for {GROUP} via lo (ip route add 239.0.0.0/8 dev lo; see .ci/run)"
)


def _lcm_logger() -> str:
    """The lcm-logger binary of the lcm wheel (the venv's bin/lcm-logger is a Python launcher of it)."""
    return os.path.join(lcm.LCM_BIN_DIR, "lcm-logger")


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A 2 s lock-step run with the default FSJF (arm 1 joint 1 at 1 s), recorded by lcm-logger."""
    if not _multicast_on_loopback():
        pytest.skip("no multicast route via lo")
    root = tmp_path_factory.mktemp("hw")
    url = f"udpm://{GROUP}:{random.randint(20000, 60000)}?ttl=0"
    logfile = root / "run.lcm"
    logger = subprocess.Popen([_lcm_logger(), "-q", "-f", "-l", url, str(logfile)], stderr=subprocess.PIPE, text=True)
    board = None
    try:
        deadline = time.monotonic() + 10
        while not logfile.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)  # subscribed
        sets = ["--set", "duration: 2.0"]
        board = subprocess.Popen(
            [*COOPFT, "servo", "--lcm-url", url, *sets, "--out", str(root / "board")], stderr=subprocess.PIPE
        )
        ctrl = subprocess.run(
            [*COOPFT, "simulate", "--set", "hardware: true", "--set", f"lcm_url: '{url}'", *sets]
            + ["--out", str(root / "controller"), "--no-progress"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        board.communicate(timeout=30)
        assert ctrl.returncode == 0 and board.returncode == 0, ctrl.stderr
        time.sleep(0.3)  # the last messages flushed
    finally:
        for p in (board, logger):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(timeout=10)
    return root


@needs_multicast
def test_the_converted_recording_has_the_controller_logs_columns_and_readings(recording, capsys):
    out = recording / "converted"
    assert main(["lcmlog", str(recording / "run.lcm"), "--out", str(out)]) == 0
    ctrl, conv = load_run(recording / "controller"), load_run(out)
    assert conv.log.schema.names == ctrl.log.schema.names and conv.log.num_rows == ctrl.log.num_rows == 40
    meta = conv.log.schema.metadata
    assert meta[b"num_arms"] == b"2" and float(meta[b"control_period"]) == pytest.approx(0.05)
    np.testing.assert_allclose(conv.column("time"), ctrl.column("time"), atol=1e-9)
    names = [f"arm{a}_joint{j}_{s}" for s in READINGS for a in (1, 2) for j in (1, 2, 3)]
    names += [f"arm{a}_wrench_{x}" for a in (1, 2) for x in ("fx", "fy", "mz")]
    for name in names:  # what crossed the bus is what the controller side logged
        np.testing.assert_allclose(conv.column(name), ctrl.column(name), atol=1e-12, err_msg=name)
    for name in [f"arm1_joint1_{s}" for s in NOT_ON_THE_BUS] + ["load_x", "load_x_true", "squeeze_force"]:
        assert np.isnan(conv.column(name)).all(), name
    assert set(conv.column("supervisor_phase")) == {""} and set(conv.column("declared_faults")) == {""}
    s = conv.summary
    assert s["source"] == "lcmlog" and s["recording"] == str((recording / "run.lcm").resolve())
    assert s["messages"]["commands"] >= 40 and s["messages"]["statuses"] >= 40 and s["messages"]["foreign"] == 0
    assert s["channels"]["COOPFT_SERVO_COMMAND"] >= 40 and s["arms"] == 2 and s["ticks"] == 40
    assert s["time_span"] == pytest.approx([0.0, 1.95]) and s["fault_schedule"] == "servo_board"
    assert sorted(p.name for p in out.iterdir()) == ["log.parquet", "summary.json", "transitions.parquet"]


@needs_multicast
def test_train_from_the_converted_recording_with_its_sidecar(recording, tmp_path, capsys):
    conv = tmp_path / "hw"
    assert main(["lcmlog", str(recording / "run.lcm"), "--out", str(conv)]) == 0
    free = tmp_path / "free"
    sim = ["simulate", "--set", "duration: 2.0", "--set", "faults: []", "--set", "fdi: {detector: none}"]
    assert main([*sim, "--out", str(free), "--no-progress"]) == 0
    capsys.readouterr()
    train = ["train", "--from-runs", str(conv), str(free), "--epochs", "30", "--no-progress"]
    assert main([*train, "--out", str(tmp_path / "refused")]) == 2  # a hardware run without its faults
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "faults.yaml" in err[0] and not (tmp_path / "refused").exists()
    board_faults = json.loads((recording / "board" / "summary.json").read_text())["faults_injected"]
    faults = [{k: f[k] for k in ("kind", "arm", "joint", "onset")} for f in board_faults]  # what the board injected
    (conv / "faults.yaml").write_text(json.dumps({"faults": faults}))
    assert main([*train, "--out", str(tmp_path / "model")]) == 0
    report = json.loads((tmp_path / "model" / "report.json").read_text())
    assert report["data"]["rbfn_faulty_runs"] == 1 and report["data"]["recorded_runs"] == [str(conv), str(free)]
    from coopft_drake.fdi.neural import load_model

    assert load_model(tmp_path / "model" / "model_m2.npz", num_arms=2).control_period == pytest.approx(0.05)


def _status_only_log(path: Path) -> None:
    log = lcm.EventLog(str(path), "w", overwrite=True)
    msg = make_status(0.0, 0, -1, np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6), nonce=1)
    assert isinstance(msg, servo_status_t)
    log.write_event(0, "COOPFT_SERVO_STATUS", msg.encode())
    log.close()


@pytest.mark.parametrize("case", ["missing", "garbage", "no_commands", "directory", "unwritable_out", "another_run_in_out"])
def test_bad_input_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, case):
    log = tmp_path / "run.lcm"
    out = tmp_path / "out"
    want = {"missing": "is not a file", "garbage": "is not an LCM log", "no_commands": "no servo_command_t"}
    if case == "garbage":
        log.write_bytes(np.random.default_rng(0).bytes(4000))
    elif case in ("no_commands", "unwritable_out", "another_run_in_out"):
        _status_only_log(log)
    elif case == "directory":
        log.mkdir()
        want["directory"] = "is not a file"
    if case == "unwritable_out":
        (tmp_path / "a_file").write_text("x")
        out = tmp_path / "a_file" / "out"
        want[case] = "--out"
    if case == "another_run_in_out":  # a coopft simulate directory: its log.npz would stay beside the new log
        out.mkdir()
        (out / "summary.json").write_text(json.dumps({"completed": True}))
        want[case] = "holds another run"
    before = sorted(p.name for p in out.iterdir()) if out.is_dir() else None
    assert main(["lcmlog", str(log), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and want[case] in err[0], err
    assert (sorted(p.name for p in out.iterdir()) if out.is_dir() else None) == before


def test_the_lcm_message_definitions_ship_in_the_wheel(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp_path), str(REPO)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    (wheel,) = tmp_path.glob("coopft_drake-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for source in ("servo_command_t.lcm", "servo_status_t.lcm"):
        assert f"coopft_drake/lcmtypes/{source}" in names
        assert (REPO / "lcmtypes" / source).is_file()
