"""The supervisor's named records: the codes of its ``transitions`` table and the vectors of its state.

The numeric values are what the logs, summary files and the LCM hardware station see; they never change.
The joint status and the phase of ``controller_mode`` are :mod:`coopft_drake.control.modes` (the
contract with the controller), the plan vector is :data:`coopft_drake.control.trajectory.PlanRecord`.
"""

from enum import IntEnum
from typing import NamedTuple

import numpy as np
from pydrake.common.containers import namedview


class Event(IntEnum):
    """``TransitionRow.event``: what the supervisor did (paper §3, Fig 1)."""

    PASSIVE = 1
    """Switched to the §5.2 passive-joint law for an FSJF."""
    LOCKED = 2
    """Switched to the §5.3 locked-joint law for an LJF (and replanned to a reachable goal)."""
    BRAKE = 3
    """Every brake on: before a replan from rest, or the start of an active isolation test."""
    RELEASE = 4
    """Brakes released, load replanned from rest."""
    STOP = 5
    """Safe stop: every brake on for the rest of the run (``reason``: a StopReason)."""
    TEST = 6
    """An active isolation test decided (``joint``: the joint it found, ``reason``: a TestOutcome)."""

    @property
    def label(self) -> str:
        """The event's name in summaries (``reconfigurations[].event``)."""
        return "stopped" if self is Event.STOP else self.name.lower()


class Strategy(IntEnum):
    """``TransitionRow.strategy``: how the load motion continues (§3)."""

    CURRENT_VELOCITY = 1
    """Replan at once from the current load pose and velocity."""
    BRAKE = 2
    """Brake every joint, then replan from rest."""

    @property
    def label(self) -> str:
        """The strategy's name in scenarios and summaries."""
        return self.name.lower()


class StopReason(IntEnum):
    """``TransitionRow.reason`` of a STOP: why the reconfigured law cannot run."""

    TOO_FEW_ACTUATED = 1
    TWO_LOCKED_ON_ONE_ARM = 2
    Q_ILL_CONDITIONED = 3
    TRACKING_LOST = 4
    LINK_FAULT = 5

    @property
    def label(self) -> str:
        """The reason as summaries write it (``safe_stop.reason``)."""
        return _STOP_TEXT[self]


_STOP_TEXT = {
    StopReason.TOO_FEW_ACTUATED: "fewer actuated joints than the load's degrees of freedom (n_a < k)",
    StopReason.TWO_LOCKED_ON_ONE_ARM: "two locked joints on one arm",
    StopReason.Q_ILL_CONDITIONED: "Q(q) ill-conditioned (R_p of eq 21/22 near rank deficiency)",
    StopReason.TRACKING_LOST: "load tracking lost under the reconfigured law (a misisolated joint?)",
    StopReason.LINK_FAULT: "servo-board link fault (hardware runs)",
}


class TestOutcome(IntEnum):
    """``TransitionRow.reason`` of a TEST: what the active isolation test found."""

    __test__ = False  # (not a pytest test class)

    CONFIRMED = 0
    """The declared joint is the one without a working actuator."""
    REISOLATED = 1
    """Another joint of the arm is: the switch uses that one."""
    INCONCLUSIVE = 2
    """None or several joints look dead: the declared joint is kept."""

    @property
    def label(self) -> str:
        return {0: "confirmed", 1: "re-isolated", 2: "inconclusive"}[int(self)]


TransitionRow = namedview("TransitionRow", ["time", "event", "joint", "strategy", "reason"])
"""One row of ``transitions``: [time [s] (NaN: unused row), Event, stacked joint index (-1: none),
Strategy (0: none), StopReason / TestOutcome (0 otherwise)]."""
TRANSITION_FIELDS = len(TransitionRow.get_fields())
MAX_EVENTS = 16
"""Rows of the ``transitions`` output; later transitions are counted but not stored."""
TRANSITIONS_SIZE = MAX_EVENTS * TRANSITION_FIELDS

ActiveTest = namedview("ActiveTest", ["step", "arm", "joint", "baseline_fx", "baseline_fy", "baseline_mz"])
"""The active isolation test in progress: [tick of the test (NaN: no test), tested arm, declared joint of
that arm (0-2), baseline wrist wrench of the arm (world axes)]."""
ACTIVE_TEST_SIZE = len(ActiveTest.get_fields())


def no_active_test() -> np.ndarray:
    """The ActiveTest vector of "no test running"."""
    return np.array([np.nan, -1.0, -1.0, 0.0, 0.0, 0.0])


Progress = namedview("Progress", ["release_time", "transition_count", "goal_x", "goal_y", "goal_theta"])
"""The rest of the supervisor's state: [time the brakes release (NaN: not braking), transitions so far
(stored or not), the goal the load is sent to now (3)]."""
PROGRESS_SIZE = len(Progress.get_fields())


class Transition(NamedTuple):
    """A decoded ``transitions`` row."""

    time: float
    event: Event
    joint: int | None
    strategy: Strategy | None
    reason: StopReason | TestOutcome | None


def _code(enum: type, value) -> IntEnum | None:
    try:
        return enum(int(value))
    except ValueError:
        return None


def read_transitions(v: np.ndarray) -> list[Transition]:
    """The transitions recorded in a ``transitions`` vector, in order."""
    out = []
    for row in np.asarray(v, dtype=float).reshape(MAX_EVENTS, TRANSITION_FIELDS):
        r = TransitionRow(row)
        if not np.isfinite(r.time):
            break
        event = Event(int(r.event))
        reason = _code(TestOutcome if event is Event.TEST else StopReason, r.reason)
        out.append(
            Transition(float(r.time), event, int(r.joint) if r.joint >= 0 else None, _code(Strategy, r.strategy), reason)
        )
    return out


def decode_transitions(v: np.ndarray) -> list:
    """[{"time", "event", "joint" (stacked index or None), "strategy", "reason"}] from ``transitions``,
    with the labels of the codes (None where a row has no strategy or reason)."""
    return [
        {
            "time": tr.time,
            "event": tr.event.label,
            "joint": tr.joint,
            "strategy": tr.strategy.label if tr.strategy is not None else None,
            "reason": tr.reason.label if tr.reason is not None else None,
        }
        for tr in read_transitions(v)
    ]
