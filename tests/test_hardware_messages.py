"""Servo-board LCM messages: the committed lcm-gen classes are current; conversions round-trip."""

import copy
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from coopft_drake.hardware.lcmtypes import LCM_SOURCES, servo_command_t, servo_status_t
from coopft_drake.hardware.messages import (
    decode_command,
    decode_status,
    make_command,
    make_status,
    safe_command,
    tick_index,
    to_utime,
    undecodable_command,
    undecodable_status,
)
from coopft_drake.hardware.servo import active_link_faults, injected_status
from coopft_drake.scenario import LinkFaultConfig

ROOT = Path(__file__).resolve().parents[1]
GENERATED = ROOT / "coopft_drake" / "hardware" / "lcmtypes" / "coopft_lcm"


def _lcm_gen():
    exe = Path(sys.executable).parent / "lcm-gen"
    return str(exe) if exe.is_file() else shutil.which("lcm-gen")


def _without_version(text: str) -> list:
    return [line for line in text.splitlines() if not line.startswith("lcm-gen ")]


@pytest.mark.skipif(_lcm_gen() is None, reason="lcm-gen not installed (pip install lcm)")
def test_committed_classes_match_lcm_gen_output(tmp_path):
    """coopft_drake/hardware/lcmtypes/coopft_lcm must be what `make lcmtypes` writes now."""
    sources = [str(ROOT / "lcmtypes" / name) for name in LCM_SOURCES]
    assert sorted(p.name for p in (ROOT / "lcmtypes").glob("*.lcm")) == sorted(LCM_SOURCES)
    subprocess.run([_lcm_gen(), "-p", *sources, "--ppath", str(tmp_path)], check=True, timeout=60)
    fresh = sorted(p.name for p in (tmp_path / "coopft_lcm").glob("*.py"))
    assert fresh == sorted(p.name for p in GENERATED.glob("*.py")), "run `make lcmtypes`"
    for name in fresh:
        now = (tmp_path / "coopft_lcm" / name).read_text()
        assert _without_version(now) == _without_version((GENERATED / name).read_text()), f"{name} is stale: make lcmtypes"


def test_command_round_trip():
    msg = make_command(0.15000000000000002, 3, [0.1, -0.2, 0.3, 0.0, 1.5, -1.0], [0, 1, 0, 0, 0, 1])
    assert msg.utime == 150000 and msg.seq == 3
    d = decode_command(servo_command_t.decode(msg.encode()), 6)
    assert d.valid and d.seq == 3 and d.time == pytest.approx(0.15)
    np.testing.assert_array_equal(d.torque, [0.1, -0.2, 0.3, 0.0, 1.5, -1.0])
    np.testing.assert_array_equal(d.brake, [0, 1, 0, 0, 0, 1])


def test_command_decoding_is_safe():
    before_any = decode_command(servo_command_t(), 6)
    assert before_any.valid and before_any.seq == -1 and not before_any.torque.any() and not before_any.brake.any()
    wrong_size = decode_command(make_command(0.0, 1, np.zeros(9), np.zeros(9)), 6)
    nonfinite = decode_command(make_command(0.0, 2, [np.nan, 0, 0, 0, 0, 0], np.zeros(6)), 6)
    for d in (wrong_size, nonfinite):
        assert not d.valid and not d.torque.any() and d.brake.all()
    s = safe_command(0.5, 10, 6)
    assert s.seq == 10 and not any(s.joint_torque) and all(s.joint_brake)


def test_status_round_trip_and_flags():
    q, v, h = np.arange(6) * 0.1, np.arange(6) * -0.01, np.arange(6) * 2.0
    msg = servo_status_t.decode(make_status(0.05, 1, 0, q, v, h, np.zeros(6)).encode())
    s = decode_status(msg, 6)
    assert s.received and s.well_formed and s.finite and (s.seq, s.command_seq) == (1, 0) and s.time == pytest.approx(0.05)
    np.testing.assert_array_equal(s.position, q)
    np.testing.assert_array_equal(s.velocity, v)
    np.testing.assert_array_equal(s.wrench, h)
    assert not decode_status(servo_status_t(), 6).received
    assert not decode_status(msg, 9).well_formed
    no_velocity = decode_status(make_status(0.05, 1, 0, q, None, h, np.zeros(6)), 6)
    assert no_velocity.received and not no_velocity.well_formed  # this controller needs the board's estimates
    bad = copy.deepcopy(msg)
    bad.wrist_wrench = (*msg.wrist_wrench[:2], float("inf"), *msg.wrist_wrench[3:])
    assert not decode_status(bad, 6).finite


def test_undecodable_stand_ins_are_flagged():
    s = decode_status(undecodable_status(), 6)
    assert s.received and not s.decodable and not s.well_formed and s.seq == -1
    assert decode_status(make_status(0.05, 1, 0, np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6)), 6).decodable
    c = decode_command(undecodable_command(), 6)
    assert not c.valid and not c.torque.any() and c.brake.all()


def test_time_helpers():
    assert to_utime(0.15000000000000002) == 150000
    assert tick_index(0.15000000000000002, 0.05) == 3 and tick_index(0.1499999999, 0.05) == 3 and tick_index(0.149, 0.05) == 2


def test_injected_link_faults():
    faults = [LinkFaultConfig(kind="missing", onset=1.0, clear=1.2), LinkFaultConfig(kind="late", onset=2.0)]
    assert active_link_faults(faults, 0.95) == frozenset()
    assert active_link_faults(faults, 1.0) == {"missing"} and active_link_faults(faults, 1.2) == frozenset()
    assert active_link_faults(faults, 2.5) == {"late"}
    assert injected_status(7, 6, frozenset(), 3) == (7, False)
    assert injected_status(7, 6, frozenset({"missing"}), 3) == (None, False)
    assert injected_status(7, 6, frozenset({"nonfinite"}), 3) == (7, True)
    assert injected_status(7, 6, frozenset({"out_of_order"}), 3) == (5, False)
    # late by 3: nothing while the held-back statuses are older than the last one sent, then in order
    assert [injected_status(k, 6, frozenset({"late"}), 3) for k in (7, 8, 9)] == [(None, False)] * 3
    assert injected_status(10, 6, frozenset({"late"}), 3) == (7, False)
