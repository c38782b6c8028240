"""The supervisor's tests of a situation (paper §3, §5.2, §5.3): does the reconfigured law exist, which
goal can the load still reach with a locked joint, which replanning strategy, what did an active test find.

Pure numpy functions of the chain's state; :mod:`coopft_drake.supervisor.logic` calls them at its ticks.
"""

import numpy as np

from coopft_drake.control.modes import JointStatus
from coopft_drake.kinematics.planar import CooperativeGeometry, chain_kinematics
from coopft_drake.supervisor.records import StopReason, TestOutcome

Q_MIN_CONDITION = 1.0e-3
"""Smallest sigma_min / sigma_max of Q(q) the passive-joint law is used with (eq 21/22 blow up as it goes
to zero; at the Fig 3 case it stays well above this)."""
AUTO_MAX_LOAD_SPEED = 0.1
"""auto: above this load speed [m/s, or rad/s for the orientation] at the declaration, brake (§6: the
current-velocity replan "should not be applied in cases where the velocities of the load are high").
The campaigns' random plans (up to 4 cm per axis and 0.2 rad in 2 s or more, quintic: peak speed
1.875 d/T) stay below it."""
TEST_RESPONSE = 0.5
"""A joint whose torque reaches the wrist sensor at less than this fraction of its test torque has no
working actuator (a working one measures about 1, a free-swinging one about 0)."""


def reachable_goal_with_locked_joint(
    q: np.ndarray, locked: int, goal: np.ndarray, geometry: CooperativeGeometry, angle_weight: float = 0.2
) -> np.ndarray:
    """§3 / §5.3: the load pose nearest to ``goal`` that the chain can reach with joint ``locked`` held at
    its current angle: arm f = locked // 3 keeps that joint, its two others move (least squares on
    [x, y, angle_weight * theta] over them), and every other arm must reach the result (IK; raises
    UnreachablePoseError, a ValueError, if one cannot)."""
    from scipy.optimize import least_squares

    from coopft_drake.kinematics.planar import cooperative_inverse_kinematics, load_pose_from_arm, wrap_angle

    f, j = divmod(int(locked), 3)
    qf = np.array(q[3 * f : 3 * f + 3], dtype=float)
    free = [k for k in range(3) if k != j]
    w = np.array([1.0, 1.0, angle_weight])

    def pose(x):
        qq = qf.copy()
        qq[free] = x
        return load_pose_from_arm(qq, geometry.bases[f], geometry.grasps[f], geometry.link_lengths)

    def resid(x):
        d = pose(x) - goal
        d[2] = wrap_angle(d[2])
        return w * d

    sol = least_squares(resid, qf[free], method="lm")
    best = pose(sol.x)
    cooperative_inverse_kinematics(best, geometry)  # raises UnreachablePoseError if another arm cannot follow
    return best


def choose_strategy(strategy: str, v_o: np.ndarray, current_velocity_plan_problem: str | None) -> str:
    """§3: brake + replan from rest, or replan from the current velocity without brakes. ``auto`` brakes
    when the load is fast (§6) or the current-velocity plan leaves the reachable/joint-limit-safe set
    (``current_velocity_plan_problem``: why, or None)."""
    if strategy != "auto":
        return strategy
    if np.linalg.norm(v_o[:2]) > AUTO_MAX_LOAD_SPEED or abs(v_o[2]) > AUTO_MAX_LOAD_SPEED:
        return "brake"
    return "brake" if current_velocity_plan_problem else "current_velocity"


def reconfiguration_problem(q: np.ndarray, status: np.ndarray, geometry: CooperativeGeometry) -> StopReason | None:
    """None if the reconfigured law exists for the joint ``status`` (JointStatus per joint) at q, else why
    not: fewer actuated joints than the k = 3 load degrees of freedom (n_a < k, §5.2), two locked joints
    on one arm (§5.3), or Q(q) (eq 21/22 with the locked joints' columns removed) ill-conditioned."""
    from coopft_drake.control.reconfigured import reconfigured_jacobian

    status = np.asarray(status)
    if np.sum(status == JointStatus.HEALTHY) < 3:
        return StopReason.TOO_FEW_ACTUATED
    if np.any(np.sum(status.reshape(-1, 3) == JointStatus.LOCKED, axis=1) > 1):
        return StopReason.TWO_LOCKED_ON_ONE_ARM
    passive = [int(i) for i in np.flatnonzero(status == JointStatus.PASSIVE)]
    if passive:
        locked = [int(i) for i in np.flatnonzero(status == JointStatus.LOCKED)]
        try:
            Q = reconfigured_jacobian(chain_kinematics(q, geometry).D, passive, locked)
        except np.linalg.LinAlgError:
            return StopReason.Q_ILL_CONDITIONED
        sv = np.linalg.svd(Q, compute_uv=False)
        if not np.all(np.isfinite(sv)) or sv[-1] < Q_MIN_CONDITION * sv[0]:
            return StopReason.Q_ILL_CONDITIONED
    return None


def active_test_decision(J_f: np.ndarray, dh_world: np.ndarray, tau_test, declared: int) -> tuple:
    """Which joint of arm f lost its actuator, from one active test (see Scenario.active_isolation).

    With the other arms braked the load is fixed, so arm f is a 3R chain with a fixed end: its joint
    torques balance the wrist wrench exactly, tau = J_f^T h_f. The torque that reached the sensor is
    J_f^T dh_f (dh_f: wrench change between the test sample and the baseline, world axes); each joint's
    response is that over its test torque. Returns (joint 0-2, TestOutcome, responses (3,)): the one
    joint below TEST_RESPONSE (CONFIRMED if it is ``declared``, else REISOLATED), or ``declared`` when
    none or several are (INCONCLUSIVE)."""
    response = (np.asarray(J_f).T @ np.asarray(dh_world)) / np.asarray(tau_test, dtype=float)
    dead = np.flatnonzero(~(response >= TEST_RESPONSE))  # NaN counts as dead
    if len(dead) != 1:
        return int(declared), TestOutcome.INCONCLUSIVE, response
    j = int(dead[0])
    return j, TestOutcome.CONFIRMED if j == int(declared) else TestOutcome.REISOLATED, response
