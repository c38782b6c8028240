"""An ``lcm-logger`` recording of a hardware run turned into a run directory (``coopft lcmlog``).

The recording holds what crossed the bus: the board's ``servo_status_t`` (encoder readings, velocity
estimates, wrist wrenches, brake states) and the controller side's ``servo_command_t`` (torques, brakes).
Each control tick k is one row of log.parquet (the columns of
:func:`coopft_drake.simulation.run_log.log_columns`): its time is the command's ``utime`` (t_k on the
controller's clock), its torques are the first command with ``seq`` k, and its readings are those of the
last status recorded before that command, which is the status the controller side computed the command
from. What never crosses the bus is NaN or empty (docs/training_from_runs.md lists it): the readings
after the kinematic FDI, the residuals, the true state, the load pose, the squeeze force, the supervisor
phase, the joint statuses and the declared faults.

summary.json says what the directory is (``source: lcmlog``): the recording, the channels and message
counts, the time span, the arm count and control period found in the messages, and per joint the first
time a brake was commanded and reported engaged. Its ``faults_injected`` is empty and
``fault_schedule: servo_board`` says the faults are not known from the bus: training from such a
directory needs a ``faults.yaml`` sidecar (coopft_drake.recorded_runs).

Everything is written into a hidden staging folder inside the output directory first and moved into
place file by file, summary.json last (as coopft_drake.simulation.outputs does), so the directory holds
a complete set or the one it had before.
"""

from __future__ import annotations

import collections
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from coopft_drake.hardware.lcmtypes import servo_command_t, servo_status_t
from coopft_drake.hardware.messages import from_utime
from coopft_drake.scenario import JOINTS_PER_ARM
from coopft_drake.simulation.outputs import STAGING_PREFIX
from coopft_drake.simulation.run_log import log_table, transitions_table

LCMLOG_OUTPUTS = ("log.parquet", "transitions.parquet", "summary.json")
"""What :func:`write_lcmlog_run` puts in the output directory, in the order they are moved into place."""


class LcmLogError(ValueError):
    """The recording cannot be read or holds no usable run (the message names the file and why)."""


@dataclass(frozen=True)
class Recording:
    """The messages of one run, decoded, in the order they were recorded."""

    statuses: list
    """(log event index, servo_status_t) of the run's nonce."""
    commands: list
    """(log event index, servo_command_t) of the run's nonce."""
    channel_counts: dict
    """Messages per channel in the whole recording."""
    undecodable: dict
    """Messages on the status and command channels that did not decode, per channel."""
    foreign: int
    """Decoded messages with another nonce than the run's (another board or controller on the bus)."""
    nonce: int
    event_time_span: tuple
    """(first, last) event timestamp [s] of the recording (the logger's wall clock)."""


def read_recording(path, status_channel: str, command_channel: str) -> Recording:
    """Decodes the status and command messages of ``path``. The run is that of the first command's nonce.

    Raises:
        LcmLogError: the file does not open or read as an LCM log, or has no command on ``command_channel``.
    """
    import lcm

    path = Path(path)
    if not path.is_file():
        raise LcmLogError(f"{str(path)!r} is not a file")
    counts = collections.Counter()
    undecodable = collections.Counter()
    statuses, commands = [], []
    stamps = []
    try:
        log = lcm.EventLog(str(path), "r")
        for k, ev in enumerate(log):
            counts[ev.channel] += 1
            stamps.append(ev.timestamp)
            kind = {status_channel: servo_status_t, command_channel: servo_command_t}.get(ev.channel)
            if kind is None:
                continue
            try:
                msg = kind.decode(ev.data)
            except Exception:  # a malformed message on the bus is counted, not fatal
                undecodable[ev.channel] += 1
                continue
            (statuses if kind is servo_status_t else commands).append((k, msg))
        log.close()
    except (OSError, ValueError) as e:
        raise LcmLogError(f"{str(path)!r} is not a readable LCM log ({' '.join(str(e).split())})") from e
    if not counts:
        raise LcmLogError(f"{str(path)!r} is not an LCM log (no event reads from it)")
    if not commands:
        seen = ", ".join(f"{c} ({n})" for c, n in sorted(counts.items())) or "none"
        raise LcmLogError(f"{str(path)!r} has no servo_command_t on {command_channel!r} (channels in it: {seen})")
    nonce = int(commands[0][1].nonce)
    ours_s = [(k, m) for k, m in statuses if int(m.nonce) == nonce]
    ours_c = [(k, m) for k, m in commands if int(m.nonce) == nonce]
    foreign = len(statuses) + len(commands) - len(ours_s) - len(ours_c)
    return Recording(ours_s, ours_c, dict(counts), dict(undecodable), foreign, nonce, (stamps[0] * 1e-6, stamps[-1] * 1e-6))


def _ticks(rec: Recording):
    """(commands of the ticks, the status each was computed from or None), one per tick seq in order."""
    first = {}
    for k, msg in rec.commands:
        first.setdefault(int(msg.seq), (k, msg))
    ticks = []
    order = [k for k, _ in rec.statuses]
    for seq in sorted(first):
        k, cmd = first[seq]
        i = int(np.searchsorted(order, k)) - 1
        ticks.append((cmd, rec.statuses[i][1] if i >= 0 else None))
    return ticks


def _vector(values, n: int) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    return v if v.shape == (n,) else np.full(n, np.nan)


def recording_log(rec: Recording) -> tuple:
    """(log dict for :func:`coopft_drake.simulation.run_log.log_table`, num_arms, control period) of a
    recording. The joint count is the first command's; the period the median step of ``utime`` per
    ``seq`` step of the commands."""
    ticks = _ticks(rec)
    n = int(ticks[0][0].num_joints)
    if n <= 0 or n % JOINTS_PER_ARM:
        raise LcmLogError(f"the commands have num_joints {n} (allowed: a positive multiple of {JOINTS_PER_ARM})")
    seq = np.array([int(c.seq) for c, _ in ticks], dtype=float)
    utime = np.array([int(c.utime) for c, _ in ticks], dtype=float)
    steps = np.diff(utime) / np.maximum(np.diff(seq), 1.0)
    period = float(np.median(steps)) / 1e6 if len(steps) else float("nan")
    blank = np.full(n, np.nan)
    data = {
        "time": np.array([from_utime(c.utime) for c, _ in ticks]),
        "joint_torque_commanded": np.array([_vector(c.joint_torque, n) for c, _ in ticks]),
        "joint_position_measured": np.array([blank if s is None else _vector(s.joint_position, n) for _, s in ticks]),
        "joint_velocity_estimated": np.array([blank if s is None else _vector(s.joint_velocity, n) for _, s in ticks]),
        "wrist_wrench_measured": np.array([blank if s is None else _vector(s.wrist_wrench, n) for _, s in ticks]),
    }
    return data, n // JOINTS_PER_ARM, period


def _first_engaged(times, brakes, n: int) -> dict:
    """Per joint, the first time its brake flag is 1 (None if never)."""
    out = {}
    for i in range(n):
        hit = [t for t, b in zip(times, brakes, strict=True) if len(b) == n and b[i]]
        out[f"arm{i // JOINTS_PER_ARM + 1}_joint{i % JOINTS_PER_ARM + 1}"] = min(hit) if hit else None
    return out


def recording_summary(
    rec: Recording, source, status_channel: str, command_channel: str, num_arms: int, period: float, rows: int
) -> dict:
    """summary.json of a converted recording (what it is and what it holds)."""
    n = JOINTS_PER_ARM * num_arms
    t_cmd = [from_utime(m.utime) for _, m in rec.commands]
    t_sts = [from_utime(m.utime) for _, m in rec.statuses]
    return {
        "source": "lcmlog",
        "recording": str(Path(source).resolve()),
        "hardware": True,
        "fault_schedule": "servo_board",
        "faults_injected": [],
        "status_channel": status_channel,
        "command_channel": command_channel,
        "channels": rec.channel_counts,
        "messages": {
            "statuses": len(rec.statuses),
            "commands": len(rec.commands),
            "undecodable": rec.undecodable,
            "foreign": rec.foreign,
        },
        "nonce": rec.nonce,
        "arms": num_arms,
        "control_period": period,
        "ticks": rows,
        "time_span": [min(t_cmd), max(t_cmd)],
        "status_time_span": [min(t_sts), max(t_sts)] if t_sts else None,
        "recording_wall_time_span": list(rec.event_time_span),
        "brake_engaged_commanded": _first_engaged(t_cmd, [list(m.joint_brake) for _, m in rec.commands], n),
        "brake_engaged_reported": _first_engaged(t_sts, [list(m.joint_brake) for _, m in rec.statuses], n),
        "not_recorded": "position/velocity_corrected, residual, *_true, load pose, squeeze_force, supervisor_phase, "
        "joint status, declared_faults: they never cross the bus (NaN or empty in log.parquet)",
    }


def foreign_run(out_dir) -> str | None:
    """Why ``out_dir`` must not take a converted recording (it holds another kind of run, whose other
    files would stay beside the new log), or None (a new or empty directory, or an earlier conversion)."""
    out = Path(out_dir)
    if not out.is_dir():
        return None
    summary = out / "summary.json"
    try:
        source = json.loads(summary.read_text()).get("source") if summary.is_file() else "lcmlog"
    except (OSError, ValueError, AttributeError):
        source = None
    if source != "lcmlog" or (out / "log.npz").exists():
        return f"{str(out)!r} holds another run (allowed: a new or empty directory, or an earlier coopft lcmlog output)"
    return None


def write_lcmlog_run(source, out_dir, *, status_channel: str, command_channel: str) -> dict:
    """Converts the recording ``source`` into ``out_dir`` (log.parquet, transitions.parquet with no rows,
    summary.json); returns the summary. Raises LcmLogError for an unusable recording (nothing written)."""
    import uuid

    rec = read_recording(source, status_channel, command_channel)
    data, num_arms, period = recording_log(rec)
    run_id = uuid.uuid4().hex
    summary = recording_summary(rec, source, status_channel, command_channel, num_arms, period, len(data["time"]))
    summary["run_id"] = run_id
    out = Path(out_dir)
    foreign = foreign_run(out)
    if foreign is not None:
        raise FileExistsError(foreign)
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob(f"{STAGING_PREFIX}*"):  # a killed conversion's
        shutil.rmtree(stale, ignore_errors=True)
    staging = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=out))
    try:
        pq.write_table(log_table(data, num_arms, run_id=run_id, period=period), staging / "log.parquet")
        pq.write_table(transitions_table({}, run_id=run_id), staging / "transitions.parquet")
        (staging / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        if (out / "summary.json").exists():
            os.unlink(out / "summary.json")  # summary.json present marks a complete set
        for name in LCMLOG_OUTPUTS:
            os.replace(staging / name, out / name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return summary
