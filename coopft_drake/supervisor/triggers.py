"""What makes the supervisor brake without a declaration to act on: the speed watchdog, the hedge's
alarm and the sensor check (pure functions of the supervisor's state, inputs and parameters; the step
that acts on them is :func:`coopft_drake.supervisor.logic.step`)."""

import numpy as np

from coopft_drake.control.modes import JointStatus, Phase
from coopft_drake.kinematics.planar import loop_closure_errors
from coopft_drake.supervisor.active_test import testable
from coopft_drake.supervisor.state import SupervisorInputs, SupervisorParams, SupervisorState

HEDGE_COOLDOWN = 1.0
"""[s] after a test found every joint healthy (a hedge's or a declaration's), or after a sensor check's
release, alarms start no test and no check for this long (the residual models' transient after the stop
and the replan from rest must not start a hedge again)."""


CLOSED_CHAIN_TOLERANCE = 5e-3
"""[m] the speed watchdog (:func:`over_speed`) acts only while the measured joint angles close the chain
this well: a position sensor fault's step (a JPF bias of 0.05-0.5 rad opens the measured chain by 1-10
cm) also looks like a fast joint to the velocity filter for a tick or two, and is the kinematic FDI's to
declare. (A step small enough to keep the chain within it, about 0.01-0.025 rad, reads as fast only at
control periods of a few ms.)"""


def fast_joint(v, p: SupervisorParams) -> bool:
    """A measured joint speed above its velocity limit (never with ``velocity_limit`` None)."""
    return p.velocity_limit is not None and bool(np.any(np.abs(np.asarray(v, dtype=float)) > p.velocity_limit))


def fastest_joint(v, p: SupervisorParams, status=None) -> int | None:
    """The joint furthest over its velocity limit, relative to it, among the joints still HEALTHY in
    ``status`` (None: every joint); None when none of them is over."""
    if not fast_joint(v, p):
        return None
    ratio = np.abs(np.asarray(v, dtype=float)) / np.asarray(p.velocity_limit, dtype=float)
    if status is not None:
        ratio = np.where(np.asarray(status) == JointStatus.HEALTHY, ratio, -np.inf)
    k = int(np.argmax(ratio))
    return k if ratio[k] > 1.0 else None


def over_speed(v, q, p: SupervisorParams) -> bool:
    """A measured joint speed above its velocity limit while the measured chain still closes: the chain
    is running away (e.g. two free joints no detector declared), and nothing but the brakes can help."""
    return fast_joint(v, p) and bool(
        loop_closure_errors(np.asarray(q, dtype=float), p.geometry).max() < CLOSED_CHAIN_TOLERANCE
    )


def hedge_wanted(s: SupervisorState, alarm_joint: int | None, time: float, p: SupervisorParams) -> bool:
    """Whether an alarm for ``alarm_joint`` (None: no alarm) starts a hedge at ``time``: hedging on, the
    fault-free law running (the hedge is the first reaction: under a reconfigured law a later fault is
    met by its declaration, or by the search on lost tracking), the voted joint healthy and not acted
    on, after the cooldown."""
    if not p.hedge or alarm_joint is None or s.phase != Phase.NORMAL:
        return False
    j = int(alarm_joint)
    fresh = s.status[j] == JointStatus.HEALTHY and s.handled[j] < 0.5
    return bool(fresh and time >= s.hedge_after - 1e-9 and testable(j, s.status))


def check_wanted(s: SupervisorState, u: SupervisorInputs, p: SupervisorParams) -> bool:
    """Whether a sensor check starts: checks on, the fault-free law running, the kinematic FDI's velocity
    alarm open for ``sensor_check`` samples without a joint isolated, after the cooldown, and not the
    alarm the last check answered (it must have closed since)."""
    return bool(
        p.sensor_check > 0
        and s.check_armed
        and s.phase == Phase.NORMAL
        and u.velocity_alarm_samples >= p.sensor_check
        and u.time >= s.hedge_after - 1e-9
    )
