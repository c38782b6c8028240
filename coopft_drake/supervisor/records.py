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
    """Every brake on: before a replan from rest, the start of an active isolation test, or of a sensor
    check."""
    RELEASE = 4
    """Brakes released, load replanned from rest."""
    STOP = 5
    """Safe stop: every brake on for the rest of the run (``reason``: a StopReason)."""
    TEST = 6
    """An active isolation test decided (``joint``: the joint it found, or the declared one when it found
    none; ``reason``: a TestOutcome)."""
    CANCEL = 7
    """An active test found every joint healthy: the declaration is cancelled as a false alarm and the
    fault-free law resumes, the load replanned from rest (``joint``: the declared joint)."""
    ALARM = 8
    """The hedge (``hedge: true``): the FSJF/LJF detector's first anomalous vote, before any declaration;
    every brake on and an active test that starts at the voted joint (``joint``)."""
    SEARCH = 9
    """Load tracking lost, or a measured joint speed over its limit, under a reconfigured law (``reason``:
    StopReason.TRACKING_LOST or SPEED_LIMIT), with active isolation on: every brake on and an active test
    that searches the joints not known faulty for a further fault, starting at ``joint`` (for a speed,
    the fastest healthy joint). A fault it finds is the supervisor's own declaration (TestOutcome.FOUND); when it
    finds none, the safe stop for the reason follows (for lost tracking, TRACKING_LOST_UNTESTABLE when
    some healthy joints could not be tested)."""
    CHECK = 10
    """A sensor check (``sensor_check``): the kinematic FDI's velocity alarm stayed open without isolating
    a joint under the fault-free law; every brake on for ``check_hold`` (the standstill test's ticks, 3 + 2
    + 1 periods), in which the standstill test finds the reading that does not read zero, then the load
    replanned from rest (Event.RELEASE). The next check waits until that alarm has closed."""

    @property
    def label(self) -> str:
        """The event's name in summaries (``reconfigurations[].event``)."""
        return {Event.STOP: "stopped", Event.CANCEL: "cancelled"}.get(self, self.name.lower())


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
    SPEED_LIMIT = 6
    TRACKING_LOST_UNTESTABLE = 7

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
    StopReason.SPEED_LIMIT: "a measured joint speed above the joint's velocity limit (a fault no detector declared?)",
    StopReason.TRACKING_LOST_UNTESTABLE: (
        "load tracking lost under the reconfigured law; the joints a search could test are healthy, the others"
        " cannot be tested behind a known locked joint"
    ),
}


class TestOutcome(IntEnum):
    """``TransitionRow.reason`` of a TEST: what the active isolation test found, against the declaration."""

    __test__ = False  # (not a pytest test class)

    CONFIRMED = 0
    """The declared joint has the declared fault (kind and joint confirmed)."""
    REISOLATED = 1
    """Another joint has a fault of the declared kind: the switch uses that joint."""
    INCONCLUSIVE = 2
    """No verdict could be reached (no reading): the declaration is kept as it is."""
    KIND_CORRECTED = 3
    """The declared joint has the other fault kind (an LJF declared as an FSJF or the reverse)."""
    REISOLATED_OTHER_KIND = 4
    """Another joint has the other fault kind: both joint and kind corrected."""
    NO_FAULT = 5
    """Every tested joint is healthy: the declaration is a false alarm (an Event.CANCEL follows)."""
    FOUND = 6
    """A test started by an alarm (Event.ALARM) or by a search (Event.SEARCH), with nothing declared,
    found the fault: joint and kind are the test's."""

    @property
    def label(self) -> str:
        return _OUTCOME_TEXT[self]


_OUTCOME_TEXT = {
    TestOutcome.CONFIRMED: "confirmed",
    TestOutcome.REISOLATED: "re-isolated",
    TestOutcome.INCONCLUSIVE: "inconclusive",
    TestOutcome.KIND_CORRECTED: "kind corrected",
    TestOutcome.REISOLATED_OTHER_KIND: "re-isolated, kind corrected",
    TestOutcome.NO_FAULT: "no fault found",
    TestOutcome.FOUND: "found",
}


class TestOrigin(IntEnum):
    """``ActiveTest.origin``: what started an active isolation test."""

    __test__ = False

    DECLARATION = 0
    """The FSJF/LJF detector's declaration: the test confirms or corrects it."""
    ALARM = 1
    """The hedge's alarm (Event.ALARM): nothing declared; a fault found is the supervisor's own."""
    TRACKING = 2
    """Lost tracking under a reconfigured law (Event.SEARCH): nothing declared; a fault found is the
    supervisor's own, none found ends in a safe stop."""
    SPEED = 3
    """A measured joint speed over its limit under a reconfigured law (Event.SEARCH, ``reason``
    StopReason.SPEED_LIMIT): as TRACKING, and none found ends in the speed watchdog's safe stop."""

    @property
    def searching(self) -> bool:
        """A search for a fault nothing declared, over every arm (TRACKING, SPEED)."""
        return self in (TestOrigin.TRACKING, TestOrigin.SPEED)


class JointVerdict(IntEnum):
    """What the active test found for one joint (:func:`coopft_drake.supervisor.checks.joint_verdict`)."""

    HEALTHY = 0
    """It moves when driven and its own torque moves the chain / reaches the wrist sensor."""
    FREE = 1
    """It moves when driven, but its own torque does nothing: no working actuator (FSJF)."""
    LOCKED = 2
    """It does not move when driven: locked (LJF)."""


class TestStep(IntEnum):
    """``ActiveTest.step``: the tick of the test of one joint k of arm a (coopft_drake.supervisor.active_test).

    The controller applies the torque of the mode the supervisor set one tick earlier, while the brakes
    follow the supervisor's command within the brake delay: a push commanded at DRIVE acts during the
    tick after it, between the DRIVE_SAMPLE baseline and the next sample."""

    __test__ = False

    STOP = 0
    """Every brake on, no torque."""
    DRIVE = 1
    """Configuration C_k (arm a braked except k, every other arm released); the drive torques commanded."""
    DRIVE_SAMPLE = 2
    """C_k; baseline joint angles; the drive acts until the next tick."""
    STOP_DRIVE = 3
    """Every brake on again, no torque."""
    PULSE = 4
    """C_k; joint k's own test torque commanded."""
    PULSE_SAMPLE = 5
    """C_k; baseline joint angles and wrist wrench; the pulse acts until the next tick."""


TransitionRow = namedview("TransitionRow", ["time", "event", "joint", "strategy", "reason"])
"""One row of ``transitions``: [time [s] (NaN: unused row), Event, stacked joint index (-1: none),
Strategy (0: none), StopReason / TestOutcome (0 otherwise)]."""
TRANSITION_FIELDS = len(TransitionRow.get_fields())
MAX_EVENTS = 32
"""Rows of the ``transitions`` output; later transitions are counted but not stored (a run with several
faults, tests and searches records a few rows per fault: 32 leaves room for the final stop)."""
TRANSITIONS_SIZE = MAX_EVENTS * TRANSITION_FIELDS

ActiveTest = namedview(
    "ActiveTest",
    [
        "step",
        "arm",
        "joint",
        "kind",
        "candidate",
        "start",
        "baseline_fx",
        "baseline_fy",
        "baseline_mz",
        "origin",
        "partner",
        "still",
        "first_still",
        "tried_partner",
    ],
)
"""The active isolation test in progress: [TestStep of the joint under test (NaN: no test), declared arm,
declared joint of that arm (0-2), declared kind (a JointStatus: PASSIVE for an FSJF, LOCKED for an LJF,
HEALTHY for a test nothing declared: started by an alarm or by lost tracking), position of the joint
under test in the test order (coopft_drake.supervisor.active_test.test_order), time the test started [s],
baseline wrist wrench of the tested joint's arm (world axes), what started the test (a TestOrigin), the
second joint released with the tested one in a pair configuration (stacked index; -1: none), the joint
whose drive left the chain still and waits for its cross-check (stacked index; -1: none), the first joint
of the test whose drive did (stacked index; -1: none), the partner of a pair configuration that left the
chain still at a joint declared free-swinging, tried again with the other partner (stacked index; -1:
none)]."""
ACTIVE_TEST_SIZE = len(ActiveTest.get_fields())


def no_active_test() -> np.ndarray:
    """The ActiveTest vector of "no test running"."""
    return np.array(
        [np.nan, -1.0, -1.0, 0.0, 0.0, np.nan, 0.0, 0.0, 0.0, float(TestOrigin.DECLARATION), -1.0, -1.0, -1.0, -1.0]
    )


Progress = namedview(
    "Progress", ["release_time", "transition_count", "goal_x", "goal_y", "goal_theta", "hedge_after", "check_armed"]
)
"""The rest of the supervisor's state: [time the brakes release (NaN: not braking), transitions so far
(stored or not), the goal the load is sent to now (3), time before which an alarm starts no test or
check (the cooldown after a cancelled test or a sensor check), 1.0 while a sensor check may start (0.0
from a check until the kinematic velocity alarm has closed)]."""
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
