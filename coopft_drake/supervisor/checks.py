"""The supervisor's tests of a situation (paper §3, §5.2, §5.3): does the reconfigured law exist, which
goal can the load still reach with a locked joint, which replanning strategy, how an active test drives the
chain and what it found.

Pure numpy functions of the chain's state; :mod:`coopft_drake.supervisor.logic` calls them at its ticks.
"""

import math

import numpy as np

from coopft_drake.control.modes import JointStatus
from coopft_drake.kinematics.planar import CooperativeGeometry, chain_kinematics
from coopft_drake.supervisor.records import JointVerdict, StopReason, TestOutcome

Q_MIN_CONDITION = 1.0e-3
"""Smallest sigma_min / sigma_max of Q(q) the passive-joint law is used with (eq 21/22 blow up as it goes
to zero; at the Fig 3 case it stays well above this)."""
AUTO_MAX_LOAD_SPEED = 0.1
"""auto: above this load speed [m/s, or rad/s for the orientation] at the declaration, brake (§6: the
current-velocity replan "should not be applied in cases where the velocities of the load are high").
The campaigns' random plans (up to 4 cm per axis and 0.2 rad in 2 s or more, quintic: peak speed
1.875 d/T) stay below it."""
TEST_TORQUE = (1.0, 1.0, 0.5)
"""[N m] the pulse on the tested joint, joints 1-3 of an arm (20 % of the SDF effort limits 5, 5, 2.5): large
against the realistic breakaway friction of the joint itself (0.075, 0.075, 0.0375 N m, which takes its
share before the chain moves) and against the wrench noise, so that a working joint's response stays
far above TEST_RESPONSE (the margins: docs/results.md)."""
DRIVE_TORQUE = (0.5, 0.5, 0.25)
"""[N m] the largest drive torque per joint of the other arms (10 % of the effort limits): 6.7 times the
realistic profile's breakaway friction, so the driven chain moves unless a joint is locked."""
TEST_MOTION = 2.5e-3
"""[rad] a chain that moved less than this along its free direction (joint space, the tested joint and
the other arms') in the tick of a push did not move: above encoder noise and the brakes' creep, well below
what a driven free chain moves (the margins: docs/results.md)."""
TEST_RESPONSE = 0.5
"""A joint whose torque reaches the wrist sensor at less than this fraction of its test torque has no
working actuator (a working one measures about 1, a free-swinging one about 0)."""


def reachable_goal_with_locked_joint(
    q: np.ndarray, locked: int, goal: np.ndarray, geometry: CooperativeGeometry, angle_weight: float = 0.2
) -> np.ndarray:
    """§3 / §5.3: the load pose nearest to ``goal`` that the chain can reach with joint ``locked`` held at
    its current angle: arm f = locked // 3 keeps that joint, its two others move (least squares on
    [x, y, angle_weight * theta] over them), and every other arm must reach the result (IK; raises
    UnreachablePoseError, a ValueError, if one cannot).

    Solved in one dimension: with one joint of a planar 3R arm fixed, the load position the arm reaches at
    load angle theta is c(theta) + rho e(alpha), c(theta) = P + R(theta) u0, for a free angle alpha (P, u0,
    rho depend on which joint is locked and its angle). For each theta the nearest such point to the goal
    lies on the line from c(theta) to it, at squared distance (|p_goal - c(theta)| - rho)^2, which leaves
    a cost of the angle offset delta = wrap(theta - theta_goal) alone: a grid over (-pi, pi], then a
    zoom around its best point to 1e-12 rad. The angle returned is theta_goal + delta (the goal's branch).
    """
    from coopft_drake.kinematics.planar import cooperative_inverse_kinematics

    f, j = divmod(int(locked), 3)
    bx, by, yaw = (float(v) for v in geometry.bases[f])
    gx, gy, beta = (float(v) for v in geometry.grasps[f])
    L0, L1, L2 = (float(v) for v in geometry.link_lengths)
    qj = float(q[int(locked)])
    # u0: the part of the load position that turns with theta (link 3 and the grasp; link 2 with it when
    # joint 3 is locked); P: the fixed centre (the elbow when joint 1 is locked); rho: the swung radius
    ux, uy = L2 * math.cos(beta) - gx, L2 * math.sin(beta) - gy
    px, py, rho = bx, by, L1
    if j == 0:
        px, py = bx + L0 * math.cos(yaw + qj), by + L0 * math.sin(yaw + qj)
    elif j == 1:
        rho = math.hypot(L0 + L1 * math.cos(qj), L1 * math.sin(qj))
    else:
        ux, uy, rho = ux + L1 * math.cos(beta - qj), uy + L1 * math.sin(beta - qj), L0
    xg, yg, thg = (float(v) for v in goal)
    w2 = float(angle_weight) ** 2

    def centre_offset(d):
        c, s = np.cos(thg + d), np.sin(thg + d)
        return xg - (px + c * ux - s * uy), yg - (py + s * ux + c * uy)

    def cost(d):
        ex, ey = centre_offset(d)
        return (np.hypot(ex, ey) - rho) ** 2 + w2 * d * d

    step = 2.0 * math.pi / 1440
    d = np.linspace(-math.pi + step, math.pi, 1440)
    best = float(d[np.argmin(cost(d))])
    while step > 1e-12:
        d = np.clip(best + np.linspace(-step, step, 21), -math.pi, math.pi)
        best = float(d[np.argmin(cost(d))])
        step /= 10.0
    ex, ey = (float(v) for v in centre_offset(best))
    r = math.hypot(ex, ey)
    k = 1.0 - rho / r if r > 0.0 else 1.0  # the goal at the centre: every point of the circle is as near
    pose = np.array([xg - k * ex, yg - k * ey, thg + best])
    cooperative_inverse_kinematics(pose, geometry)  # raises UnreachablePoseError if another arm cannot follow
    return pose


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


def mobility_direction(q: np.ndarray, joint: int, geometry: CooperativeGeometry) -> np.ndarray | None:
    """(n,) joint velocities of the chain's one free motion when arm a = joint // 3 is braked except
    ``joint`` and every other arm is free, per unit velocity of ``joint`` (:func:`free_motion` of that
    configuration; None where it has none through ``joint``, e.g. a singular other arm).

    DOF = (unbraked joints) + 3 - 3m = 1 + 3(m - 1) + 3 - 3m = 1. The load moves with D_a[:, j] (eq 5),
    and every other arm i follows it: D_i q̇_i = D_a[:, j]."""
    a = int(joint) // 3
    return free_motion(q, [int(joint)] + [k for k in range(len(q)) if k // 3 != a], joint, geometry)


def free_motion(q: np.ndarray, free, joint: int, geometry: CooperativeGeometry) -> np.ndarray | None:
    """(n,) joint velocities of the chain's free motion with only the joints ``free`` (indices) unbraked,
    per unit velocity of ``joint``; None unless that motion is one-dimensional with ``joint`` in it.

    The unknowns are the free joints' velocities and the load twist v_o; every arm i must give the load
    twist: D_i q̇_i = v_o (eq 5, braked joints at rest). A one-dimensional null space is the motion."""
    n = len(q)
    free = sorted(int(k) for k in free)
    D = chain_kinematics(q, geometry).D
    A = np.zeros((n, len(free) + 3))
    for c, k in enumerate(free):
        A[3 * (k // 3) : 3 * (k // 3) + 3, c] = D[k // 3][:, k % 3]
    for i in range(n // 3):
        A[3 * i : 3 * i + 3, len(free) :] = -np.eye(3)
    _, sv, vt = np.linalg.svd(A)
    rank = int(np.sum(sv > 1e-9 * max(sv[0], 1.0)))
    if A.shape[1] - rank != 1 or int(joint) not in free:
        return None
    v = vt[-1]
    scale = v[free.index(int(joint))]
    if abs(scale) < 1e-6 * np.max(np.abs(v[: len(free)])):
        return None
    d = np.zeros(n)
    d[free] = v[: len(free)] / scale
    return d


def drive_torques(d: np.ndarray, joint: int, status: np.ndarray) -> np.ndarray:
    """(n,) the test's drive: torques on the actuated joints of the arms other than ``joint``'s that push
    the chain along its free direction ``d`` (every term tau_j d_j >= 0): DRIVE_TORQUE with the sign of
    d_j on every joint whose |d_j| is at least a tenth of the largest, proportionally less below. Not
    proportional to d: a joint that cannot push (an undeclared free-swinging one) must not carry most of
    the drive. Zero on the tested arm."""
    n = len(d)
    a = int(joint) // 3
    bound = np.tile(np.asarray(DRIVE_TORQUE, dtype=float), n // 3)
    use = np.asarray(status) == JointStatus.HEALTHY
    use[3 * a : 3 * a + 3] = False
    dd = np.where(use, np.asarray(d, dtype=float), 0.0)
    peak = np.max(np.abs(dd))
    if not (peak > 0 and np.isfinite(peak)):
        return np.zeros(n)
    return bound * np.clip(dd / (0.1 * peak), -1.0, 1.0)


def test_motion(d: np.ndarray, dq: np.ndarray) -> float:
    """[rad] how far the chain moved along its free direction ``d``: the joint displacements ``dq``
    projected on the unit vector d / |d| (the length of the joint-space step, whichever joints take it).
    About zero on a locked chain (the encoders' noise, ~1e-4 rad, aside), TEST_MOTION or more when it
    was driven."""
    d = np.asarray(d, dtype=float)
    return float(d @ np.asarray(dq, dtype=float) / np.linalg.norm(d))


def joint_response(J_a: np.ndarray, j: int, dh_world: np.ndarray, tau: float) -> float:
    """The fraction of joint j's test torque that reached arm a's wrist sensor: J_a[:, j]^T dh_a / tau
    (dh_a: wrench change between the test sample and the baseline, world axes). The links beyond j are
    held together by their brakes, so at rest the torque balance of that part gives exactly 1 for a working
    actuator (less by what accelerates those links when the chain moves), about 0 for a free-swinging
    joint; NaN without a reading."""
    return float(np.asarray(J_a)[:, int(j)] @ np.asarray(dh_world, dtype=float) / float(tau))


def joint_verdict(drive_motion: float, pulse_motion: float | None = None, response: float | None = None) -> JointVerdict:
    """One joint's verdict from its test: LOCKED when the drive did not move it (``drive_motion`` <
    TEST_MOTION, the pulse is then not needed), HEALTHY when its own pulse moved the chain or reached the
    wrist sensor (``response`` >= TEST_RESPONSE), FREE otherwise (NaN readings count as no response)."""
    if not drive_motion >= TEST_MOTION:
        return JointVerdict.LOCKED
    moved = pulse_motion is not None and pulse_motion >= TEST_MOTION
    responded = response is not None and response >= TEST_RESPONSE
    return JointVerdict.HEALTHY if moved or responded else JointVerdict.FREE


def test_outcome(declared: int, declared_kind: int, found: int | None, found_kind: int | None) -> TestOutcome:
    """The test's TestOutcome: the found joint (stacked index, None: every joint healthy) and kind
    (JointStatus.PASSIVE / LOCKED) against the declared ones."""
    if found is None:
        return TestOutcome.NO_FAULT
    same_kind = int(found_kind) == int(declared_kind)
    if int(found) == int(declared):
        return TestOutcome.CONFIRMED if same_kind else TestOutcome.KIND_CORRECTED
    return TestOutcome.REISOLATED if same_kind else TestOutcome.REISOLATED_OTHER_KIND
