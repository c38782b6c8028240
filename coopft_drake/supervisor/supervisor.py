"""Supervisor (paper §3, Fig 1): normal -> fault declared -> (brakes) -> replanned -> reconfigured.

When the neural FDI declares an FSJF, the supervisor either replans the load motion as a cubic from the
current (estimated) load pose and velocity to the goal (§3, control.trajectory.cubic_plan_from_state) or
brakes every joint, then replans from rest, and switches the controller to the passive-joint law (§5.2).
After an LJF the load has one degree of freedom less: the supervisor replans (from the current velocity)
to the nearest goal reachable with the joint locked and switches to the locked-joint law (§5.3). Sensor
faults need no switch (§5.1: the kinematic FDI's substitution keeps the fault-free law).

Faults are handled one at a time, in the order they are declared; a later joint fault extends the set of
passive / locked joints the controller accounts for. Before every switch, and at every tick while a
passive joint is in the set, :func:`reconfiguration_problem` checks that the reconfigured law exists: at
least as many actuated joints as the load has degrees of freedom (n_a >= k = 3), at most one locked
joint per arm, and a well-conditioned Q(q) (R_p of eq 21/22). If not, the supervisor brakes every joint
for the rest of the run (a safe stop) and records why.
"""

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from coopft_drake.control.modes import (
    JOINT_HEALTHY,
    JOINT_LOCKED,
    JOINT_PASSIVE,
    PHASE_BRAKING,
    PHASE_NORMAL,
    PHASE_RECONFIGURED,
    PHASE_STOPPED,
    PHASE_TESTING,
    mode_size,
)
from coopft_drake.control.trajectory import cubic_plan_from_state, decode_plan, encode_plan
from coopft_drake.kinematics.planar import CooperativeGeometry, chain_kinematics
from coopft_drake.supervisor.link_status import LINK_STATUS_SIZE, LinkStatus

EVENT_PASSIVE, EVENT_LOCKED, EVENT_BRAKE, EVENT_RELEASE, EVENT_STOP, EVENT_TEST = 1, 2, 3, 4, 5, 6
EVENT_NAMES = {
    EVENT_PASSIVE: "passive",
    EVENT_LOCKED: "locked",
    EVENT_BRAKE: "brake",
    EVENT_RELEASE: "release",
    EVENT_STOP: "stopped",
    EVENT_TEST: "test",
}
TEST_OUTCOMES = {0: "confirmed", 1: "re-isolated", 2: "inconclusive"}
"""Outcome of an active isolation test (the ``reason`` column of a test transition)."""
TEST_TORQUE = (0.5, 0.5, 0.25)
"""[N m] active isolation test torque on joints 1-3 of the tested arm (10 % of the SDF effort limits)."""
TEST_RESPONSE = 0.5
"""A joint whose torque reaches the wrist sensor at less than this fraction of its test torque has no
working actuator (a working one measures about 1, a free-swinging one about 0)."""
TEST_STEPS = 4
"""Ticks of an active test: every brake on (0: the chain stops at its joints, not through the load), then
only one arm other than the tested one braked (1), baseline sample + test torque on (2), settle (3), test
sample and decision (4): 0.2 s at 0.05 s."""
STOP_REASONS = {
    1: "fewer actuated joints than the load's degrees of freedom (n_a < k)",
    2: "two locked joints on one arm",
    3: "Q(q) ill-conditioned (R_p of eq 21/22 near rank deficiency)",
    4: "load tracking lost under the reconfigured law (a misisolated joint?)",
    5: "servo-board link fault (hardware runs)",
}
TRACKING_LOST = (0.03, 0.25)
"""[m, rad] under the reconfigured law, a measured load pose this far from the supervisor's own replanned
path means the law does not fit the chain (e.g. the wrong joint was isolated): safe stop rather than
divergence. The runs that reach their goal stay within about a fifth of it (docs/results.md)."""
MAX_EVENTS = 16
"""Rows of the ``transitions`` output: [time, event, joint, strategy, reason] per transition."""
EVENT_FIELDS = 5
Q_MIN_CONDITION = 1.0e-3
"""Smallest sigma_min / sigma_max of Q(q) the passive-joint law is used with (at the Fig 3 case it is
about 0.065 throughout; eq 21/22 blow up as it goes to zero)."""
REPLAN_MIN_DURATION = 1.5
"""[s] shortest replanned motion: the rest of the nominal plan, but at least this long."""


STRATEGIES = {"current_velocity": 1, "brake": 2}
STRATEGY_NAMES = {v: k for k, v in STRATEGIES.items()}
BRAKE_HOLD = 0.2
"""[s] the brakes hold every joint after an FSJF under the brake strategy, before the replan from rest."""
AUTO_MAX_LOAD_SPEED = 0.1
"""auto: above this load speed [m/s, or rad/s for the orientation] at the declaration, brake (§6: the
current-velocity replan "should not be applied in cases where the velocities of the load are high").
The campaigns' random plans (up to 4 cm per axis and 0.2 rad in 2 s or more, quintic: peak speed
1.875 d/T) peak below 0.053 m/s and 0.19 rad/s; the default Fig 3 plan at 0.02 m/s and 0.063 rad/s."""


def reachable_goal_with_locked_joint(
    q: np.ndarray, locked: int, goal: np.ndarray, geometry: CooperativeGeometry, angle_weight: float = 0.2
) -> np.ndarray:
    """§3 / §5.3: the load pose nearest to ``goal`` that the chain can reach with joint ``locked`` held at
    its current angle: arm f = locked // 3 keeps that joint, its two others move (least squares on
    [x, y, angle_weight * theta] over them), and every other arm must reach the result (IK)."""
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
    when the load is fast or the current-velocity plan leaves the reachable/joint-limit-safe set."""
    if strategy != "auto":
        return strategy
    if np.linalg.norm(v_o[:2]) > AUTO_MAX_LOAD_SPEED or abs(v_o[2]) > AUTO_MAX_LOAD_SPEED:
        return "brake"
    return "brake" if current_velocity_plan_problem else "current_velocity"


def reconfiguration_problem(q: np.ndarray, status: np.ndarray, geometry: CooperativeGeometry) -> int:
    """0 if the reconfigured law exists for joint ``status`` (per joint: healthy, passive, locked) at q,
    else the STOP_REASONS code: n_a < k (k = 3 load degrees of freedom), two locked joints on one arm,
    or Q(q) (eq 21/22 with the locked joints' columns removed) ill-conditioned."""
    from coopft_drake.control.reconfigured import reconfigured_jacobian

    status = np.asarray(status)
    if np.sum(status == JOINT_HEALTHY) < 3:
        return 1
    if np.any(np.sum(status.reshape(-1, 3) == JOINT_LOCKED, axis=1) > 1):
        return 2
    passive = [int(i) for i in np.flatnonzero(status == JOINT_PASSIVE)]
    if passive:
        locked = [int(i) for i in np.flatnonzero(status == JOINT_LOCKED)]
        try:
            Q = reconfigured_jacobian(chain_kinematics(q, geometry).D, passive, locked)
        except np.linalg.LinAlgError:
            return 3
        sv = np.linalg.svd(Q, compute_uv=False)
        if not np.all(np.isfinite(sv)) or sv[-1] < Q_MIN_CONDITION * sv[0]:
            return 3
    return 0


def active_test_decision(J_f: np.ndarray, dh_world: np.ndarray, tau_test, declared: int) -> tuple:
    """Which joint of arm f lost its actuator, from one active test (see Scenario.active_isolation).

    With the other arms braked the load is fixed, so arm f is a 3R chain with a fixed end: its joint
    torques balance the wrist wrench exactly, tau = J_f^T h_f. The torque that reached the sensor is
    J_f^T dh_f (dh_f: wrench change between the test sample and the baseline, world axes); each joint's
    response is that over its test torque. Returns (joint 0-2, TEST_OUTCOMES code, responses (3,)): the
    one joint below TEST_RESPONSE (confirmed if it is ``declared``, else re-isolated), or ``declared``
    when none or several are (inconclusive)."""
    response = (np.asarray(J_f).T @ np.asarray(dh_world)) / np.asarray(tau_test, dtype=float)
    dead = np.flatnonzero(~(response >= TEST_RESPONSE))  # NaN counts as dead
    if len(dead) != 1:
        return int(declared), 2, response
    j = int(dead[0])
    return j, 0 if j == int(declared) else 1, response


def decode_transitions(v: np.ndarray) -> list:
    """[{"time", "event", "joint" (stacked index or None), "strategy", "reason"}] from ``transitions``."""
    out = []
    for row in np.asarray(v, dtype=float).reshape(MAX_EVENTS, EVENT_FIELDS):
        if not np.isfinite(row[0]):
            break
        out.append(
            {
                "time": float(row[0]),
                "event": EVENT_NAMES[int(row[1])],
                "joint": int(row[2]) if row[2] >= 0 else None,
                "strategy": STRATEGY_NAMES.get(int(row[3])),
                "reason": (TEST_OUTCOMES if int(row[1]) == EVENT_TEST else STOP_REASONS).get(int(row[4])),
            }
        )
    return out


class Supervisor(LeafSystem):
    """Switches the controller and replans when joint faults are declared (paper §3, Fig 1).

    .. pydrake_system::

        name: Supervisor
        input_ports:
        - joint_faults
        - joint_position
        - joint_velocity
        - wrist_wrench (optional: read by active isolation tests only)
        - link_status (only with ``link_input=True``)
        output_ports:
        - controller_mode
        - replan
        - joint_brake_commanded
        - transitions

    ``controller_mode`` = [phase (PHASE_*), status of each joint (JOINT_*: healthy, passive, locked), test
    torque of each joint (active isolation tests, else 0)];
    ``replan`` = the replanned trajectory (see :func:`encode_plan`), inactive until a replan;
    ``joint_brake_commanded`` = 1.0 per joint while the brakes hold (the run loop applies it at its next
    step boundary, one period later); ``transitions`` = every transition so far (see
    :func:`decode_transitions`). All discrete state, changed at ticks. Strategy ``brake``: all brakes on
    at an FSJF declaration, released BRAKE_HOLD later with a replan from rest; ``current_velocity``:
    replan at once from the current load velocity; ``auto``: :func:`choose_strategy`. With
    ``active_isolation`` every FSJF declaration first goes through an active test
    (:func:`active_test_decision`, TEST_STEPS ticks with the other arms braked), the switch uses the joint
    it finds, and the load is replanned from rest.

    With ``link_input=True`` (hardware runs, coopft_drake/hardware) a link fault on ``link_status``
    (``LinkStatus.code`` > 0, see :mod:`coopft_drake.supervisor.link_status`) is a safe stop (every brake on for
    good, reason 5) at the tick it is reported, whatever the phase; the run loop then logs why and ends.
    """

    def __init__(
        self,
        geometry: CooperativeGeometry,
        goal: np.ndarray,
        nominal_end: float,
        period: float,
        strategy: str,
        joint_lower=None,
        joint_upper=None,
        link_input: bool = False,
        active_isolation: bool = False,
    ):
        super().__init__()
        n = 3 * geometry.num_arms
        self._g, self._end, self._strategy = geometry, float(nominal_end), strategy
        self._lower, self._upper = joint_lower, joint_upper
        self._n = n
        self._faults = self.DeclareVectorInputPort("joint_faults", 2 * n)
        self._q = self.DeclareVectorInputPort("joint_position", n)
        self._v = self.DeclareVectorInputPort("joint_velocity", n)
        self._h = self.DeclareVectorInputPort("wrist_wrench", n)
        self._link = self.DeclareVectorInputPort("link_status", LINK_STATUS_SIZE) if link_input else None
        self._active = bool(active_isolation)
        self._mode = self.DeclareDiscreteState(BasicVector(np.zeros(mode_size(n))))
        # active test: [step (NaN = none), arm, declared joint (0-2), baseline wrench of the arm (3, world axes)]
        self._test = self.DeclareDiscreteState(BasicVector(np.concatenate([[np.nan, -1.0, -1.0], np.zeros(3)])))
        self._handled = self.DeclareDiscreteState(n)  # 1 per joint whose declaration has been acted on
        self._plan = self.DeclareDiscreteState(21)
        # [brake release time, number of transitions, goal (3)]: the goal the load is sent to now
        self._aux = self.DeclareDiscreteState(BasicVector(np.concatenate([[np.nan, 0.0], np.asarray(goal, dtype=float)])))
        self._events = self.DeclareDiscreteState(BasicVector(np.full(MAX_EVENTS * EVENT_FIELDS, np.nan)))
        self.DeclareStateOutputPort("controller_mode", self._mode)
        self.DeclareStateOutputPort("replan", self._plan)
        self.DeclareVectorOutputPort("joint_brake_commanded", n, self._calc_brake, prerequisites_of_calc={self.xd_ticket()})
        self.DeclareStateOutputPort("transitions", self._events)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._tick)

    def _calc_brake(self, context, output):
        phase = context.get_discrete_state(self._mode).value()[0]
        brakes = np.full(self._n, 1.0 if phase in (PHASE_BRAKING, PHASE_STOPPED, PHASE_TESTING) else 0.0)
        test = context.get_discrete_state(self._test).value()
        if phase == PHASE_TESTING and test[0] >= 1:
            # Stopped by the brakes: now one other arm alone holds the load and every other arm is free. Two
            # braked arms would hold the load twice over (stiff welds fighting: ~45 N of internal force
            # measured with three arms); a free arm with its end fixed cannot move, and one with no torque
            # carries no wrench.
            f = int(test[1])
            holder = 0 if f != 0 else 1
            brakes[:] = 0.0
            brakes[3 * holder : 3 * holder + 3] = 1.0
        output.SetFromVector(brakes)

    def _record(self, context, state, event: int, joint: int = -1, strategy: int = 0, reason: int = 0):
        aux = state.get_mutable_vector(self._aux).value().copy()
        k = int(aux[1])
        if k < MAX_EVENTS:
            ev = state.get_mutable_vector(self._events).value().copy()
            ev[EVENT_FIELDS * k : EVENT_FIELDS * (k + 1)] = [context.get_time(), event, joint, strategy, reason]
            state.get_mutable_vector(self._events).SetFromVector(ev)
        aux[1] = k + 1
        state.get_mutable_vector(self._aux).SetFromVector(aux)

    def _set_mode(self, state, phase: int, status: np.ndarray, test_torque=None):
        test = np.zeros(self._n) if test_torque is None else test_torque
        state.get_mutable_vector(self._mode).SetFromVector(np.concatenate([[phase], status, test]))

    def _arm_wrench(self, context, q, f: int) -> np.ndarray:
        """Arm f's wrist wrench in world axes (the sensor turns with the end-effector)."""
        from coopft_drake.kinematics.planar import rotate_wrenches

        h = rotate_wrenches(self._h.Eval(context), chain_kinematics(q, self._g).ee[:, 2])
        return h[3 * f : 3 * f + 3]

    def _test_tick(self, context, state, status, goal):
        """One tick of an active isolation test (TEST_STEPS ticks from the declaration)."""
        test = context.get_discrete_state(self._test).value().copy()
        step, f, declared = int(test[0]) + 1, int(test[1]), int(test[2])
        q = self._q.Eval(context)
        if step == 2:  # baseline sample (no torque for a tick), then the test torques for a tick
            test[3:6] = self._arm_wrench(context, q, f)
            torque = np.zeros(self._n)
            torque[3 * f : 3 * f + 3] = TEST_TORQUE
            self._set_mode(state, PHASE_TESTING, status, torque)
        elif step >= TEST_STEPS:
            J_f = chain_kinematics(q, self._g).J[f]
            j, outcome, _ = active_test_decision(J_f, self._arm_wrench(context, q, f) - test[3:6], TEST_TORQUE, declared)
            joint = 3 * f + j
            self._record(context, state, EVENT_TEST, joint, STRATEGIES["brake"], outcome)
            state.get_mutable_vector(self._test).SetFromVector(np.concatenate([[np.nan, -1.0, -1.0], np.zeros(3)]))
            status = status.copy()
            status[joint] = JOINT_PASSIVE
            reason = reconfiguration_problem(q, status, self._g)
            if reason:
                self._stop(context, state, status, reason)
                return
            self._set_mode(state, PHASE_RECONFIGURED, status)
            self._record(context, state, EVENT_PASSIVE, joint, STRATEGIES["brake"])
            self._replan_to(context, state, goal, zero_velocity=True)
            return
        test[0] = step
        state.get_mutable_vector(self._test).SetFromVector(test)

    def _replan_to(self, context, state, goal: np.ndarray, zero_velocity: bool):
        t = context.get_time()
        ck = chain_kinematics(self._q.Eval(context), self._g)
        x_o, v_o = ck.load_pose(), ck.load_twist(self._v.Eval(context))
        plan = cubic_plan_from_state(
            x_o, 0.0 * v_o if zero_velocity else v_o, goal, max(self._end - t, REPLAN_MIN_DURATION), t
        )
        state.get_mutable_vector(self._plan).SetFromVector(encode_plan(plan))

    def _tracking_lost(self, context, q) -> bool:
        plan = decode_plan(context.get_discrete_state(self._plan).value())
        if plan is None:
            return False
        from coopft_drake.control.trajectory import evaluate_plan
        from coopft_drake.kinematics.planar import pose_difference

        d = pose_difference(chain_kinematics(q, self._g).load_pose(), evaluate_plan(plan, context.get_time())[0])
        return bool(np.hypot(d[0], d[1]) > TRACKING_LOST[0] or abs(d[2]) > TRACKING_LOST[1])

    def _stop(self, context, state, status, reason: int):
        self._set_mode(state, PHASE_STOPPED, status)
        self._record(context, state, EVENT_STOP, -1, STRATEGIES["brake"], reason)

    def _tick(self, context, state):
        t = context.get_time()
        mode = context.get_discrete_state(self._mode).value()
        phase, status = int(mode[0]), mode[1 : self._n + 1].copy()
        aux = context.get_discrete_state(self._aux).value()
        goal = aux[2:5].copy()
        if phase == PHASE_STOPPED:
            return
        if self._link is not None and self._link.HasValue(context) and LinkStatus(self._link.Eval(context)).code > 0.5:
            self._stop(context, state, status, 5)  # the board's readings are no longer trustworthy
            return
        if self._strategy == "none":
            return
        if phase == PHASE_TESTING:
            self._test_tick(context, state, status, goal)
            return
        if phase == PHASE_BRAKING:
            if t >= aux[0] - 1e-9:  # release the brakes, replan from rest
                self._set_mode(state, PHASE_RECONFIGURED, status)
                a = aux.copy()
                a[0] = np.nan
                state.get_mutable_vector(self._aux).SetFromVector(a)
                self._record(context, state, EVENT_RELEASE, -1, STRATEGIES["brake"])
                self._replan_to(context, state, goal, zero_velocity=True)
            return
        faults = self._faults.Eval(context)
        if phase == PHASE_NORMAL and not np.isfinite(faults).any():
            return  # nothing declared, nothing to do (the common tick)
        q = self._q.Eval(context)
        times = np.where(np.isfinite(faults), faults, np.inf)
        for k in range(self._n):  # a joint declared twice (FSJF and LJF) counts once, by its first kind
            times[k + (self._n if times[k] <= times[k + self._n] else 0)] = np.inf
        handled = context.get_discrete_state(self._handled).value()
        new = [
            int(k)
            for k in np.argsort(times, kind="stable")
            if np.isfinite(times[k]) and status[k % self._n] == JOINT_HEALTHY and handled[k % self._n] < 0.5
        ]
        if not new:
            if phase == PHASE_RECONFIGURED:
                reason = reconfiguration_problem(q, status, self._g) if np.any(status == JOINT_PASSIVE) else 0
                if not reason and self._tracking_lost(context, q):
                    reason = 4
                if reason:  # Q(q) changes as the chain moves; the tracking shows whether the law fits
                    self._stop(context, state, status, reason)
            return
        k = new[0]  # one fault at a time: the earliest declaration first, the others at the next ticks
        joint, locked = k % self._n, k >= self._n
        h = handled.copy()
        h[joint] = 1.0
        state.get_mutable_vector(self._handled).SetFromVector(h)
        status[joint] = JOINT_LOCKED if locked else JOINT_PASSIVE
        reason = reconfiguration_problem(q, status, self._g)
        if reason:
            self._stop(context, state, status, reason)
            return
        ck = chain_kinematics(q, self._g)
        x_o, v_o = ck.load_pose(), ck.load_twist(self._v.Eval(context))
        if locked:  # §5.3: the nearest goal reachable with the joint locked (a second lock: stay where the load is)
            goal = x_o
            if np.sum(status == JOINT_LOCKED) == 1:
                try:
                    goal = reachable_goal_with_locked_joint(q, joint, aux[2:5], self._g)
                except ValueError:
                    pass
            a = aux.copy()
            a[2:5] = goal
            state.get_mutable_vector(self._aux).SetFromVector(a)
            self._set_mode(state, PHASE_RECONFIGURED, status)
            self._record(context, state, EVENT_LOCKED, joint, STRATEGIES["current_velocity"])
            self._replan_to(context, state, goal, zero_velocity=False)
            return
        if self._active:  # brake the other arms and test which joint of the declared arm is free
            self._record(context, state, EVENT_BRAKE, joint, STRATEGIES["brake"])
            state.get_mutable_vector(self._test).SetFromVector(np.concatenate([[0.0, joint // 3, joint % 3], np.zeros(3)]))
            status[joint] = JOINT_HEALTHY  # the test decides which joint
            self._set_mode(state, PHASE_TESTING, status)
            return
        problem = None
        if self._strategy == "auto" and self._lower is not None:
            from coopft_drake.control.trajectory import check_plan_feasible

            trial = cubic_plan_from_state(x_o, v_o, goal, max(self._end - t, REPLAN_MIN_DURATION), t)
            problem = check_plan_feasible(trial, self._g, self._lower, self._upper)
        strategy = choose_strategy(self._strategy, v_o, problem)
        self._record(context, state, EVENT_PASSIVE, joint, STRATEGIES[strategy])
        if strategy == "brake":
            self._set_mode(state, PHASE_BRAKING, status)
            a = state.get_mutable_vector(self._aux).value().copy()
            a[0] = t + BRAKE_HOLD
            state.get_mutable_vector(self._aux).SetFromVector(a)
            self._record(context, state, EVENT_BRAKE, joint, STRATEGIES[strategy])
        else:
            self._set_mode(state, PHASE_RECONFIGURED, status)
            self._replan_to(context, state, goal, zero_velocity=False)
