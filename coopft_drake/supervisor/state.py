"""What the supervisor is built with, what it remembers between ticks, what it reads at a tick and what
it outputs: the records its pure step (coopft_drake.supervisor.logic.step) maps between."""

from dataclasses import dataclass

import numpy as np

from coopft_drake.control.modes import Phase
from coopft_drake.control.trajectory import LoadPlan
from coopft_drake.kinematics.planar import CooperativeGeometry
from coopft_drake.supervisor.records import TRANSITIONS_SIZE, no_active_test


@dataclass(frozen=True)
class SupervisorParams:
    """What a supervisor is built with.

    Attributes:
        geometry: the cooperative chain.
        nominal_end: [s] end time of the nominal plan (a replan lasts until then, REPLAN_MIN_DURATION at least).
        strategy: ``auto``, ``brake``, ``current_velocity`` (FSJF replanning, §3) or ``none`` (never switch).
        joint_lower, joint_upper: joint limits; ``auto`` checks the current-velocity plan against them.
        active_isolation: test every FSJF / LJF declaration actively before switching.
        hedge: brake on the detector's first anomalous vote and test from the voted joint (needs
            ``active_isolation``).
        hedge_votes: the votes in a row for one joint an alarm needs before the hedge brakes.
        sensor_check: the samples of an unisolated kinematic velocity alarm that start a sensor check
            under the fault-free law (:func:`~coopft_drake.supervisor.triggers.check_wanted`); 0: never.
        check_hold: [s] how long a sensor check brakes.
        velocity_limit: (n,) [rad/s] the joints' velocity limits: a measured speed above one, while the
            measured chain closes (:func:`~coopft_drake.supervisor.triggers.over_speed`), is a safe stop
            (StopReason.SPEED_LIMIT) whatever was declared; None: no such check.
    """

    geometry: CooperativeGeometry
    nominal_end: float
    strategy: str
    joint_lower: np.ndarray | None = None
    joint_upper: np.ndarray | None = None
    active_isolation: bool = False
    hedge: bool = False
    hedge_votes: int = 1
    velocity_limit: np.ndarray | None = None
    sensor_check: int = 0
    check_hold: float = 0.0


@dataclass(frozen=True)
class SupervisorState:
    """Everything the supervisor remembers between ticks (treated as immutable: :func:`step` copies).

    Attributes:
        phase: what the controller does (``controller_mode.phase``).
        status: (n,) JointStatus code per joint.
        test_torque: (n,) [N m] torques of an active test (zero otherwise).
        test: ActiveTest vector (ACTIVE_TEST_SIZE).
        test_q: (n,) joint angles at the active test's last baseline sample (zero otherwise).
        handled: (n,) 1.0 per joint whose declaration has been acted on.
        plan: the replanned load motion (None until the first replan).
        release_time: [s] when the brakes release (NaN: not braking).
        goal: (3,) the load pose the load is sent to now.
        transitions: (MAX_EVENTS * TRANSITION_FIELDS,) TransitionRow records, NaN rows unused.
        transition_count: transitions so far (those beyond MAX_EVENTS are not stored).
        found: (2n,) [s] per joint, when a test found it faulty where the detector had not declared it
            (FSJF first, LJF next; NaN: not): a hedge's or a search's finding, or the fault a test found
            instead of the declared one.
        cancelled: (2n,) [s] per FSJF/LJF column, when a test found every joint healthy after the
            detector's declaration there, or another fault than the declared one (NaN: never): the
            detector withdraws it, and only a declaration made after that time is acted on.
        hedge_after: [s] alarms start no test and no sensor check before this time (HEDGE_COOLDOWN after a
            cancelled test or a sensor check).
        check_armed: a sensor check may start (False from a check until the kinematic FDI's velocity
            alarm has closed: a reading the check could not tell from zero is not checked again and again).
    """

    phase: Phase
    status: np.ndarray
    test_torque: np.ndarray
    test: np.ndarray
    test_q: np.ndarray
    handled: np.ndarray
    plan: LoadPlan | None
    release_time: float
    goal: np.ndarray
    transitions: np.ndarray
    transition_count: int
    found: np.ndarray
    cancelled: np.ndarray
    hedge_after: float = float("-inf")
    check_armed: bool = True


@dataclass(frozen=True)
class SupervisorInputs:
    """What the supervisor reads at a tick.

    Attributes:
        time: [s].
        joint_faults: (2n,) the neural FDI's declaration time per joint, FSJF then LJF (NaN: none).
        q, v: (n,) joint angles and velocities (after the kinematic FDI's §5.1 substitution).
        wrist_wrench: (n,) wrist sensor readings (sensor axes); needed only during an active test.
        link_fault: the servo-board link reports a fault (hardware runs).
        alarm_joint: the joint (stacked index) the detector's ``fault_alarm`` votes for; None: no alarm.
        velocity_alarm_samples: the samples of the kinematic FDI's open, unisolated velocity alarm.
    """

    time: float
    joint_faults: np.ndarray
    q: np.ndarray
    v: np.ndarray
    wrist_wrench: np.ndarray | None = None
    link_fault: bool = False
    alarm_joint: int | None = None
    velocity_alarm_samples: int = 0


@dataclass(frozen=True)
class SupervisorOutputs:
    """The supervisor's output ports, all functions of its state."""

    controller_mode: np.ndarray
    replan: np.ndarray
    joint_brake_commanded: np.ndarray
    transitions: np.ndarray
    joint_faults_found: np.ndarray
    joint_faults_cancelled: np.ndarray


def initial_state(num_joints: int, goal) -> SupervisorState:
    """Fault-free law, every joint healthy, no replan, the load sent to ``goal``."""
    n = int(num_joints)
    return SupervisorState(
        phase=Phase.NORMAL,
        status=np.zeros(n),
        test_torque=np.zeros(n),
        test=no_active_test(),
        test_q=np.zeros(n),
        handled=np.zeros(n),
        plan=None,
        release_time=float("nan"),
        goal=np.array(goal, dtype=float),
        transitions=np.full(TRANSITIONS_SIZE, np.nan),
        transition_count=0,
        found=np.full(2 * n, np.nan),
        cancelled=np.full(2 * n, np.nan),
    )
