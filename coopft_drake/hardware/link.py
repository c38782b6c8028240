"""Link checks for the servo-board status stream: pure functions, tested directly (tests/test_hardware_link.py).

At every control tick the controller side looks at the newest status message and decides whether the link
still works. A link fault is one of:

- ``missing``: no new status (sequence number unchanged) for more than ``link.max_missed_periods`` ticks;
- ``late``: a new status whose sample time is older than ``link.max_status_age`` at the tick that reads it;
- ``out_of_order``: a status whose sequence number is lower than the last one accepted;
- ``nonfinite``: a status with a NaN or infinite reading;
- ``malformed``: a status whose sizes do not match the controller's arms, or bytes on the status channel
  that do not decode as ``servo_status_t`` (the subscriber then holds a stand-in message, see
  :func:`coopft_drake.hardware.messages.undecodable_status`; ``link_status`` shows sequence number -1).

A repeated sequence number is a re-sent status and counts as "no new status". A gap in the sequence
numbers (lost messages) is fine as long as the next status arrives in time. The first fault is latched:
the supervisor brakes every joint, the command encoder sends zero torque with every brake engaged, and
the run loop stops (coopft_drake/hardware/run.py).
"""

from dataclasses import dataclass

LINK_OK, LINK_MISSING, LINK_LATE, LINK_OUT_OF_ORDER, LINK_NONFINITE, LINK_MALFORMED = range(6)
LINK_FAULT_NAMES = {
    LINK_OK: "ok",
    LINK_MISSING: "missing",
    LINK_LATE: "late",
    LINK_OUT_OF_ORDER: "out_of_order",
    LINK_NONFINITE: "nonfinite",
    LINK_MALFORMED: "malformed",
}
LINK_STATUS_SIZE = 6
"""``link_status`` vector: [fault code (LINK_*), fault time (NaN if none), consecutive missed ticks, age of
the newest accepted status [s], last accepted sequence number (-1 before any), sequence number of the
status that caused the fault (-1 if none)]."""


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
    """
    if received and not decodable:
        return LinkCheck(LINK_MALFORMED, last_seq, missed, float("nan"), False)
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
    return "ok"
