"""Link checks for the servo-board status stream: pure functions, tested directly (tests/test_hardware_link.py).

At every control tick the controller side looks at the newest status message and decides whether the link
still works. A link fault is one of:

- ``missing``: no new status (sequence number unchanged) for more than ``link.max_missed_periods`` ticks;
- ``late``: a new status whose sample time is older than ``link.max_status_age`` at the tick that reads it;
- ``out_of_order``: a status whose sequence number is lower than the last one accepted;
- ``nonfinite``: a status with a NaN or infinite reading;
- ``malformed``: a status whose sizes do not match the controller's arms, or bytes on the status channel
  that do not decode as ``servo_status_t`` (the subscriber then holds a stand-in message, see
  :func:`coopft_drake.hardware.messages.undecodable_status`; ``link_status`` shows sequence number -1);
- ``foreign``: a status whose pairing nonce is not the one of the first status accepted (another or a
  stale board on the bus), or 0 (a board without a nonce).

A repeated sequence number is a re-sent status and counts as "no new status". A gap in the sequence
numbers (lost messages) is fine as long as the next status arrives in time. The first fault is latched:
the supervisor brakes every joint, the command encoder sends zero torque with every brake engaged, and
the run loop stops (coopft_drake/hardware/run.py).

The board's side of the link (:func:`check_command`, pure as well): it admits only the commands of its
paired controller, in order; anything else is refused (see COMMAND_REFUSALS and docs/lcm_link.md).
"""

import math
from dataclasses import dataclass

from coopft_drake.sensors.link_status import LINK_STATUS_SIZE, LinkStatus  # noqa: F401 (re-exported: the record lives below its readers)

LINK_OK, LINK_MISSING, LINK_LATE, LINK_OUT_OF_ORDER, LINK_NONFINITE, LINK_MALFORMED, LINK_FOREIGN = range(7)
LINK_FAULT_NAMES = {
    LINK_OK: "ok",
    LINK_MISSING: "missing",
    LINK_LATE: "late",
    LINK_OUT_OF_ORDER: "out_of_order",
    LINK_NONFINITE: "nonfinite",
    LINK_MALFORMED: "malformed",
    LINK_FOREIGN: "foreign",
}


@dataclass(frozen=True)
class LinkLimits:
    """When the status stream counts as broken (scenario ``link``)."""

    max_missed_periods: int
    max_status_age: float


@dataclass(frozen=True)
class LinkCheck:
    """The outcome of one tick's check. ``accept`` is True when the new status's readings may be used."""

    code: int
    last_seq: int
    missed: int
    age: float
    accept: bool


def check_status(
    last_seq: int,
    missed: int,
    now: float,
    *,
    received: bool,
    seq: int,
    sample_time: float,
    well_formed: bool,
    finite: bool,
    limits: LinkLimits,
    decodable: bool = True,
    nonce_ok: bool = True,
) -> LinkCheck:
    """Checks the newest status at the tick ``now`` against the state of the previous tick.

    Args:
        last_seq: sequence number of the last accepted status (-1 before any).
        missed: consecutive ticks without a new status so far.
        now: the tick's time [s] (the controller's clock).
        received: False while the subscriber holds no message at all.
        seq, sample_time, well_formed, finite: the newest message's (see messages.DecodedStatus).
        limits: the scenario's thresholds.
        decodable: False when the newest message is the stand-in for undecodable bytes: malformed, whatever
            its (meaningless) seq and sample time.
        nonce_ok: False when the newest message carries another pairing nonce than the paired board's
            (or none): ``foreign``, whatever its other fields.
    """
    if received and not decodable:
        return LinkCheck(LINK_MALFORMED, last_seq, missed, float("nan"), False)
    if received and not nonce_ok:
        return LinkCheck(LINK_FOREIGN, last_seq, missed, float("nan"), False)
    age = now - sample_time
    if not received or seq == last_seq:
        missed += 1
        code = LINK_MISSING if missed > limits.max_missed_periods else LINK_OK
        return LinkCheck(code, last_seq, missed, now - sample_time if received else float("inf"), False)
    if seq < last_seq:
        return LinkCheck(LINK_OUT_OF_ORDER, last_seq, missed, age, False)
    if not well_formed:
        return LinkCheck(LINK_MALFORMED, last_seq, missed, age, False)
    if not finite:
        return LinkCheck(LINK_NONFINITE, last_seq, missed, age, False)
    if age > limits.max_status_age + 1e-9:
        return LinkCheck(LINK_LATE, last_seq, missed, age, False)
    return LinkCheck(LINK_OK, seq, 0, age, True)


def describe_link_fault(link_status, limits: LinkLimits) -> str:
    """A one-line reason for the summary and the log, from a ``link_status`` vector."""
    code, t, missed, age, last_seq, bad_seq = (float(x) for x in link_status[:LINK_STATUS_SIZE])
    code = int(code)
    if code == LINK_MISSING:
        return f"no new status for {int(missed)} control periods (limit {limits.max_missed_periods}); last seq {int(last_seq)}"
    if code == LINK_LATE:
        return f"status seq {int(bad_seq)} sampled {age:.3f} s before the tick that read it (limit {limits.max_status_age} s)"
    if code == LINK_OUT_OF_ORDER:
        return f"status seq {int(bad_seq)} arrived after seq {int(last_seq)}"
    if code == LINK_NONFINITE:
        return f"status seq {int(bad_seq)} holds a non-finite reading"
    if code == LINK_MALFORMED and bad_seq < 0:
        return "a status message that does not decode as servo_status_t (LCM decode error)"
    if code == LINK_MALFORMED:
        return f"status seq {int(bad_seq)} has sizes that do not match the controller's arms"
    if code == LINK_FOREIGN:
        return f"status seq {int(bad_seq)} carries another pairing nonce than the paired servo board's"
    return "ok"


# -- the board's side: which commands it admits ------------------------------------------------------------

COMMAND_REFUSALS = ("undecodable", "foreign", "sequence", "malformed", "nonfinite")
"""Why the board refuses a command (``servo_status_t.command_fault`` is 1 + the index here, 0 = none;
``servo_status_t.commands_refused`` counts them per reason in this order):

- ``undecodable``: bytes on the command channel that are not a ``servo_command_t`` (bytes beyond the
  message included);
- ``foreign``: a pairing nonce other than the board's (another controller, a stale one from an earlier run,
  a process that never saw the board's statuses);
- ``sequence``: lock-step: a ``seq`` other than the current tick's (the command of tick k answers the
  status of tick k, exactly one per tick); real time: a ``seq`` not above the last one applied, or further
  ahead of the board's tick than the controller side's own link checks let it run (``ahead``, see
  :func:`realtime_lead`);
- ``malformed``: ``num_joints`` or a vector length other than the board's joint count (0 included), or a
  brake flag other than 0 or 1;
- ``nonfinite``: a NaN or infinite torque.

An exact re-send of the last command applied (the same bytes: the controller re-sends after a lost
message, ``link.resend_interval``) is no fault; it is counted and ignored."""

CMD_ACCEPT, CMD_DUPLICATE, CMD_REFUSE = "accept", "duplicate", "refuse"


def realtime_lead(limits: LinkLimits, period: float) -> int:
    """Real time: how many ticks the controller side's commands may run ahead of a board lagging the wall
    clock. The controller goes on without a new status for up to ``max_missed_periods`` ticks and accepts
    statuses up to ``max_status_age`` old, so it cannot be further ahead than that without its own link
    fault; one more tick for the command in flight."""
    return int(limits.max_missed_periods) + int(math.ceil(limits.max_status_age / period - 1e-9)) + 1


COMMAND_HEADER_BYTES = 8 + 8 + 8 + 8 + 4
"""Bytes of an encoded servo_command_t before its vectors (fingerprint, utime, seq, nonce, num_joints); a
message is this plus 9 bytes per joint (a double and an int8)."""


@dataclass(frozen=True)
class CommandCheck:
    """The board's verdict on one message of the command channel: ``verdict`` CMD_ACCEPT (apply
    ``message``), CMD_DUPLICATE (an exact re-send of the last one applied: ignore) or CMD_REFUSE (a link
    fault: ``reason`` one of COMMAND_REFUSALS, ``detail`` one line)."""

    verdict: str
    reason: str | None = None
    detail: str = ""
    message: object = None


def _refuse(reason: str, detail: str, message=None) -> CommandCheck:
    return CommandCheck(CMD_REFUSE, reason, detail, message)


def check_command(
    data: bytes,
    *,
    nonce: int,
    num_joints: int,
    tick: int,
    last_seq: int,
    last_data: bytes | None,
    lockstep: bool,
    ahead: int = 1,
) -> CommandCheck:
    """The board's admission check of the bytes ``data`` received on the command channel.

    Args:
        nonce: the board's pairing nonce (what it publishes in its statuses).
        num_joints: the board's joint count.
        tick: the board's current tick k (lock-step: it has published the status of tick k and waits for
            the command of tick k).
        last_seq, last_data: seq and bytes of the last command admitted (-1 and None before the first).
        lockstep: the link mode (see COMMAND_REFUSALS for the sequence rule of each mode).
        ahead: real time: how many ticks a command's seq may be ahead of ``tick`` (the board lagging the
            wall clock on a loaded machine; :func:`realtime_lead`).
    """
    from coopft_drake.hardware.lcmtypes import servo_command_t

    if last_data is not None and data == last_data:
        return CommandCheck(CMD_DUPLICATE)
    try:
        msg = servo_command_t.decode(data)
    except Exception:  # whatever lcm-gen's decoder raises (ValueError, struct.error, ...)
        return _refuse("undecodable", "a command message that does not decode as servo_command_t (LCM decode error)")
    if len(data) != COMMAND_HEADER_BYTES + 9 * int(msg.num_joints):  # lcm-gen's decoder ignores what follows
        return _refuse("undecodable", f"a command message of {len(data)} bytes, not the size its num_joints gives", msg)
    seq = int(msg.seq)
    if int(msg.nonce) != int(nonce):
        return _refuse("foreign", f"command seq {seq} carries pairing nonce {int(msg.nonce)}, not this board's", msg)
    n = int(num_joints)
    torque, brake = list(msg.joint_torque), list(msg.joint_brake)
    if msg.num_joints != n or len(torque) != n or len(brake) != n:
        return _refuse("malformed", f"command seq {seq} has {msg.num_joints} joints ({len(torque)} torques), not {n}", msg)
    if any(b not in (0, 1) for b in brake):
        return _refuse("malformed", f"command seq {seq} has brake flags other than 0 or 1", msg)
    if not all(math.isfinite(x) for x in torque):
        return _refuse("nonfinite", f"command seq {seq} holds a non-finite torque", msg)
    if lockstep:
        ok = seq == tick and last_seq == tick - 1
        rule = f"the board waits for the command of tick {tick}"
    else:
        ok = last_seq < seq <= tick + int(ahead)
        rule = f"the last command applied was seq {last_seq}, the board is at tick {tick} (at most {int(ahead)} ahead)"
    if seq == last_seq and all(b == 1 for b in brake) and not any(torque):
        ok = True  # the safe command (zero torque, every brake) for the tick just applied: only safer
    if not ok:
        return _refuse("sequence", f"command seq {seq} out of sequence ({rule})", msg)
    return CommandCheck(CMD_ACCEPT, message=msg)
