"""The supervisor's decisions as a pure step function (paper §3, Fig 1): normal -> fault declared ->
(brakes) -> replanned -> reconfigured.

When the neural FDI declares an FSJF, the supervisor either replans the load motion as a cubic from the
current (estimated) load pose and velocity to the goal (§3, control.trajectory.cubic_plan_from_state) or
brakes every joint, then replans from rest, and switches the controller to the passive-joint law (§5.2).
After an LJF the load has one degree of freedom less: the supervisor replans (from the current velocity)
to the nearest goal reachable with the joint locked and switches to the locked-joint law (§5.3). Sensor
faults need no switch (§5.1: the kinematic FDI's substitution keeps the fault-free law).

Faults are handled one at a time, in the order they are declared; a later joint fault extends the set of
passive / locked joints the controller accounts for. Before every switch, and at every tick while a
passive joint is in the set, :func:`~coopft_drake.supervisor.checks.reconfiguration_problem` checks that
the reconfigured law exists (n_a >= k = 3, at most one locked joint per arm, Q(q) of eq 21/22
well-conditioned); under the reconfigured law the measured load must also stay near the replanned path.
If not, the supervisor brakes every joint for the rest of the run (a safe stop) and records why. One
exception: with active isolation, lost tracking, or a joint over its speed limit, under a reconfigured
law first starts a search (Event.SEARCH): every brake grips and an active test looks among the joints
not known faulty for a further fault no detector declared yet (a second free-swinging joint lets the
load run away within the detector's d samples), from the fastest healthy joint for a speed. A fault it finds is
the supervisor's own declaration, as the hedge's is; when it finds none, the safe stop follows.

With active isolation every FSJF or LJF declaration first goes through an active test
(:mod:`coopft_drake.supervisor.active_test`): the brakes stop the chain, then each tested joint is tried
in a one-degree-of-freedom configuration, driven by the other arms (a locked joint does not move) and by
its own torque (a free-swinging one does nothing). The test confirms or corrects the kind, arm and joint
(Event.TEST with a TestOutcome), then the supervisor switches with what it found (passive law for an
FSJF, locked law for an LJF) and replans from rest; a corrected declaration is withdrawn (``cancelled``)
and the fault found published in its place (``found``), so that the detector masks the right arm and
predicts with the MLP of the law that runs; when every joint is healthy it cancels the
declaration (Event.CANCEL: a false alarm, ``cancelled``: the ``joint_faults_cancelled`` output, which
the detector withdraws) and resumes the law in force before (the fault-free one, or that of faults
handled earlier), replanned from rest. Declarations that arrive during a test wait for its end.

The hedge (``hedge``, beyond the paper: a cautious first reaction) acts before any declaration: on the
FSJF/LJF detector's first anomalous vote (its ``fault_alarm``) every brake grips, in the same tick
(:class:`~coopft_drake.supervisor.Supervisor` feeds the alarm through to ``joint_brake_commanded``), and
an active test starts at the voted joint (Event.ALARM). A fault it finds is the supervisor's own
declaration (TestOutcome.FOUND, ``found``: the ``joint_faults_found`` output, which the detector takes as
declared); when every joint is healthy the hedge is undone (Event.CANCEL, the load replanned from rest)
and no alarm starts another test for HEDGE_COOLDOWN.

The sensor check (``sensor_check``, beyond the paper) answers the kinematic FDI's velocity alarm that
stays open without isolating a joint (with a reading already substituted, two joints of an arm can fit
the disagreement equally well, and a JVF the FDI has not isolated corrupts the FSJF/LJF detector's inputs
until it declares a joint fault that is not there): under the fault-free law every brake grips
(Event.CHECK) for ``check_hold``, in which the kinematic FDI's standstill test declares the held joint
whose velocity reading is not zero; then the brakes release and the load is replanned from rest
(Event.RELEASE), with the hedge's cooldown; the next check waits until that alarm has closed. A
declaration during the check is acted on at once (with active isolation: its test, from the brakes that
hold).

:func:`step` maps (state, inputs, params) to (state, outputs) without any Drake context;
:class:`coopft_drake.supervisor.Supervisor` is the LeafSystem that keeps the state in its context.
"""

import dataclasses

import numpy as np

from coopft_drake.control.modes import BRAKED_PHASES, JointStatus, Phase, encode_mode
from coopft_drake.control.trajectory import cubic_plan_from_state, encode_plan
from coopft_drake.fdi.neural_decision import in_force
from coopft_drake.kinematics.planar import CooperativeGeometry, chain_kinematics
from coopft_drake.supervisor.active_test import (
    advance,
    declared_joint,
    new_test,
    search_start,
    test_brakes,
    test_origin,
    testable,
    untestable_joints,
)
from coopft_drake.supervisor.checks import (
    choose_strategy,
    reachable_goal_with_locked_joint,
    reconfiguration_problem,
    test_outcome,
)
from coopft_drake.supervisor.records import (
    TRANSITION_FIELDS,
    ActiveTest,
    Event,
    StopReason,
    Strategy,
    TestOrigin,
    TestOutcome,
    no_active_test,
)
from coopft_drake.supervisor.state import SupervisorInputs, SupervisorOutputs, SupervisorParams, SupervisorState
from coopft_drake.supervisor.state import initial_state as initial_state  # (re-exported with the step)
from coopft_drake.supervisor.triggers import (  # noqa: F401 (re-exported: the supervisor's public API)
    CLOSED_CHAIN_TOLERANCE,
    HEDGE_COOLDOWN,
    check_wanted,
    fast_joint,
    fastest_joint,
    hedge_wanted,
    over_speed,
)

TRACKING_TOLERANCE = (0.03, 0.25)
"""[m, rad] under the reconfigured law, a measured load pose this far from the supervisor's own replanned
path means the law does not fit the chain (e.g. the wrong joint was isolated): safe stop rather than
divergence."""
REPLAN_MIN_DURATION = 1.5
"""[s] shortest replanned motion: the rest of the nominal plan, but at least this long."""
BRAKE_HOLD = 0.2
"""[s] the brakes hold every joint after an FSJF under the brake strategy, before the replan from rest."""


def brake_command(state: SupervisorState) -> np.ndarray:
    """``joint_brake_commanded``: 1.0 per joint whose brake the supervisor wants on.

    Every brake while braking or stopped; during an active test what the test's step wants
    (:func:`~coopft_drake.supervisor.active_test.test_brakes`: every brake, or the tested joint's arm
    braked except that joint and every other arm free).
    """
    if state.phase == Phase.TESTING:
        return test_brakes(state.test, state.status)
    return np.full(len(state.status), 1.0 if state.phase in BRAKED_PHASES else 0.0)


def supervisor_outputs(state: SupervisorState) -> SupervisorOutputs:
    """The output ports' values for ``state``."""
    return SupervisorOutputs(
        controller_mode=encode_mode(state.phase, state.status, state.test_torque),
        replan=encode_plan(state.plan),
        joint_brake_commanded=brake_command(state),
        transitions=state.transitions.copy(),
        joint_faults_found=state.found.copy(),
        joint_faults_cancelled=state.cancelled.copy(),
    )


def step(state: SupervisorState, inputs: SupervisorInputs, params: SupervisorParams) -> tuple:
    """One supervisor tick: (new state, its outputs). ``state`` itself is returned when nothing changes."""
    new = _decide(state, inputs, params)
    return new, supervisor_outputs(new)


def _decide(s: SupervisorState, u: SupervisorInputs, p: SupervisorParams) -> SupervisorState:
    """The tick's decision (:func:`_decide_law`), then the speed watchdog: a chain still moving with a
    joint over its velocity limit is stopped, unless the tick stopped it already for a reason that says
    more (link fault, tracking lost, too few actuated joints), the strategy is ``none``, or every brake is
    commanded now or was in the tick before: braking, or the start of an active test, is what a stop
    would command, the test may still find the cause, and the speed read in the tick after covers the
    interval in which the brakes gripped. Under a reconfigured law with active isolation the brakes grip
    for a search instead (:func:`_search`, from the fastest healthy joint), which stops the run when it finds
    no further fault."""
    new = _decide_law(s, u, p)
    if new.phase == Phase.STOPPED or p.strategy == "none" or not over_speed(u.v, u.q, p):
        return new
    if bool(np.all(brake_command(new) > 0.5)) or bool(np.all(brake_command(s) > 0.5)):
        return new
    if p.active_isolation and new.phase == Phase.RECONFIGURED:  # a further free joint swinging? look for it
        start = search_start(new.status, fastest_joint(u.v, p, new.status))
        if start is not None:
            return _search(new, u.time, start, TestOrigin.SPEED)
    return _stop(new, u.time, new.status, StopReason.SPEED_LIMIT)


def _search(s: SupervisorState, time: float, start: int, origin: TestOrigin) -> SupervisorState:
    """Every brake on and a search (Event.SEARCH) for a further fault nothing declared, from ``start``:
    on lost tracking (``origin`` TRACKING) or a joint over its speed limit (SPEED) under a reconfigured
    law."""
    reason = StopReason.SPEED_LIMIT if origin is TestOrigin.SPEED else StopReason.TRACKING_LOST
    s = _record(s, time, Event.SEARCH, start, Strategy.BRAKE, reason)
    s = _record(s, time, Event.BRAKE, start, Strategy.BRAKE)
    return dataclasses.replace(_mode(s, Phase.TESTING, s.status), test=new_test(start, JointStatus.HEALTHY, time, origin))


def _decide_law(s: SupervisorState, u: SupervisorInputs, p: SupervisorParams) -> SupervisorState:
    if s.phase == Phase.STOPPED:
        return s
    if u.link_fault:  # the board's readings are no longer trustworthy
        return _stop(s, u.time, s.status, StopReason.LINK_FAULT)
    if p.strategy == "none":
        return s
    if s.phase == Phase.TESTING:
        return _test_tick(s, u, p)
    faults = np.asarray(u.joint_faults, dtype=float)
    healthy = not np.any(s.status != JointStatus.HEALTHY)  # braking with every joint healthy: a sensor check
    if s.phase == Phase.BRAKING and not (healthy and _new_declarations(faults, s.status, s.handled, s.cancelled)):
        # (a declaration during a sensor check is acted on at once, from the brakes that hold)
        if u.time >= s.release_time - 1e-9:  # release the brakes, replan from rest
            s = dataclasses.replace(
                _mode(s, Phase.NORMAL if healthy else Phase.RECONFIGURED, s.status), release_time=float("nan")
            )
            if healthy:
                s = dataclasses.replace(s, hedge_after=u.time + HEDGE_COOLDOWN)
            s = _record(s, u.time, Event.RELEASE, -1, Strategy.BRAKE)
            s = _replan(s, u, p, s.goal, zero_velocity=True)
        return s
    if s.phase == Phase.BRAKING:  # a sensor check ends: the declaration's own handling below
        s = dataclasses.replace(s, release_time=float("nan"))
    if p.sensor_check and not s.check_armed and u.velocity_alarm_samples == 0:
        s = dataclasses.replace(s, check_armed=True)  # the alarm a check answered has closed
    quiet = u.alarm_joint is None and u.velocity_alarm_samples < max(p.sensor_check, 1)
    if s.phase == Phase.NORMAL and not np.isfinite(faults).any() and quiet:
        return s  # nothing declared, no alarm, nothing to do (the common tick)
    new = _new_declarations(faults, s.status, s.handled, s.cancelled)
    if not new:
        if hedge_wanted(s, u.alarm_joint, u.time, p):  # the hedge: stop the chain now, let the test find the fault
            joint = int(u.alarm_joint)
            s = _record(s, u.time, Event.ALARM, joint, Strategy.BRAKE)
            s = _record(s, u.time, Event.BRAKE, joint, Strategy.BRAKE)
            return dataclasses.replace(
                _mode(s, Phase.TESTING, s.status), test=new_test(joint, JointStatus.HEALTHY, u.time, TestOrigin.ALARM)
            )
        if check_wanted(s, u, p):  # which velocity reading is wrong? held joints read zero
            s = _record(s, u.time, Event.CHECK, -1, Strategy.BRAKE)
            s = _record(s, u.time, Event.BRAKE, -1, Strategy.BRAKE)
            s = dataclasses.replace(s, check_armed=False)
            return dataclasses.replace(_mode(s, Phase.BRAKING, s.status), release_time=u.time + p.check_hold)
        if s.phase == Phase.RECONFIGURED:
            reason = reconfiguration_problem(u.q, s.status, p.geometry) if np.any(s.status == JointStatus.PASSIVE) else None
            if reason is None and _tracking_lost(s, u, p):
                start = search_start(s.status, u.alarm_joint) if p.active_isolation else None
                if start is not None:  # a further fault no detector declared yet? brake and look for it
                    return _search(s, u.time, start, TestOrigin.TRACKING)
                reason = _lost_tracking_reason(s.status, p)
            if reason is not None:  # Q(q) changes as the chain moves; the tracking shows whether the law fits
                return _stop(s, u.time, s.status, reason)
        return s
    n = len(s.status)
    k = new[0]  # one fault at a time: the earliest declaration first, the others at the next ticks
    joint, locked = k % n, k >= n
    handled = s.handled.copy()
    handled[joint] = 1.0
    s = dataclasses.replace(s, handled=handled)
    status = s.status.copy()
    kind = JointStatus.LOCKED if locked else JointStatus.PASSIVE
    # brake, then test which joint is locked or free; a fault known before the run (declared at t = 0) or
    # one the test cannot drive (:func:`testable`) is taken as it is
    if p.active_isolation and faults[k] > 0.0 and testable(joint, s.status):
        s = _record(s, u.time, Event.BRAKE, joint, Strategy.BRAKE)
        return dataclasses.replace(_mode(s, Phase.TESTING, status), test=new_test(joint, kind, u.time))
    status[joint] = kind
    reason = reconfiguration_problem(u.q, status, p.geometry)
    if reason is not None:
        return _stop(s, u.time, status, reason)
    ck = chain_kinematics(u.q, p.geometry)
    x_o, v_o = ck.load_pose(), ck.load_twist(u.v)
    if locked:
        return _switch_locked(s, u, p, status, joint, Strategy.CURRENT_VELOCITY)
    problem = None
    t = u.time
    if p.strategy == "auto" and p.joint_lower is not None:
        from coopft_drake.control.trajectory import check_plan_feasible

        trial = cubic_plan_from_state(x_o, v_o, s.goal, max(p.nominal_end - t, REPLAN_MIN_DURATION), t)
        problem = check_plan_feasible(trial, p.geometry, p.joint_lower, p.joint_upper)
    strategy = Strategy[choose_strategy(p.strategy, v_o, problem).upper()]
    s = _record(s, t, Event.PASSIVE, joint, strategy)
    if strategy is Strategy.BRAKE:
        s = dataclasses.replace(_mode(s, Phase.BRAKING, status), release_time=t + BRAKE_HOLD)
        return _record(s, t, Event.BRAKE, joint, strategy)
    return _replan(_mode(s, Phase.RECONFIGURED, status), u, p, s.goal, zero_velocity=False)


def _new_declarations(faults: np.ndarray, status: np.ndarray, handled: np.ndarray, cancelled=None) -> list:
    """Indices into ``joint_faults`` (FSJF k, LJF n + k) of the declarations not acted on yet, earliest
    first; a joint declared twice (FSJF and LJF) counts once, by its first kind; a declaration a test
    cancelled (its time not after ``cancelled`` of its column) is not new."""
    n = len(status)
    faults = in_force(faults, cancelled)
    times = np.where(np.isfinite(faults), faults, np.inf)
    for k in range(n):
        times[k + (n if times[k] <= times[k + n] else 0)] = np.inf
    return [
        int(k)
        for k in np.argsort(times, kind="stable")
        if np.isfinite(times[k]) and status[k % n] == JointStatus.HEALTHY and handled[k % n] < 0.5
    ]


def _switch_locked(s, u, p, status, joint: int, strategy: Strategy) -> SupervisorState:
    """§5.3: the locked-joint law, the load replanned to the nearest goal reachable with ``joint`` locked
    (a second lock: stay where the load is); from the current velocity, or from rest after a test."""
    goal = chain_kinematics(u.q, p.geometry).load_pose()
    if np.sum(status == JointStatus.LOCKED) == 1:
        try:
            goal = reachable_goal_with_locked_joint(u.q, joint, s.goal, p.geometry)
        except ValueError:
            pass
    s = dataclasses.replace(_mode(s, Phase.RECONFIGURED, status), goal=np.array(goal, dtype=float))
    s = _record(s, u.time, Event.LOCKED, joint, strategy)
    return _replan(s, u, p, s.goal, zero_velocity=strategy is Strategy.BRAKE)


def _test_tick(s: SupervisorState, u: SupervisorInputs, p: SupervisorParams) -> SupervisorState:
    """One tick of an active isolation test; at its end, the switch (or the cancellation) it calls for."""
    test, test_q, torque, finding = advance(
        s.test, s.test_q, s.status, u.q, lambda arm: _arm_wrench(u, p.geometry, arm), p.geometry
    )
    s = dataclasses.replace(_mode(s, Phase.TESTING, s.status, torque), test=test, test_q=test_q)
    if finding is None:
        return s
    joint, kind = finding
    declared = declared_joint(test)
    declared_kind = int(round(float(ActiveTest(np.asarray(test)).kind)))
    origin = test_origin(test)
    hedged = origin is not TestOrigin.DECLARATION  # started by an alarm or a search: nothing was declared
    if hedged:
        outcome = TestOutcome.NO_FAULT if joint is None else TestOutcome.FOUND
    else:
        outcome = test_outcome(declared, declared_kind, joint, kind)
    s = _record(s, u.time, Event.TEST, declared if joint is None else joint, Strategy.BRAKE, outcome)
    s = dataclasses.replace(s, test=no_active_test(), test_q=np.zeros(len(s.status)))
    status = s.status.copy()
    if joint is None and origin is TestOrigin.SPEED:  # no further fault found: the chain runs away
        return _stop(s, u.time, status, StopReason.SPEED_LIMIT)
    if joint is None and origin is TestOrigin.TRACKING:  # no further fault found: the law does not fit
        return _stop(s, u.time, status, _lost_tracking_reason(status, p))
    if joint is None:  # a false alarm: the law in force before (fault-free, or the one of earlier faults), from rest
        phase = Phase.RECONFIGURED if np.any(status != JointStatus.HEALTHY) else Phase.NORMAL
        s = _record(_mode(s, phase, status), u.time, Event.CANCEL, declared, Strategy.BRAKE)
        s = dataclasses.replace(s, hedge_after=u.time + HEDGE_COOLDOWN)
        if not hedged:  # the detector withdraws its declaration; a later one of the joint is acted on again
            cancelled, handled = s.cancelled.copy(), s.handled.copy()
            cancelled[declared + (len(status) if declared_kind == JointStatus.LOCKED else 0)] = u.time
            handled[declared] = 0.0
            s = dataclasses.replace(s, cancelled=cancelled, handled=handled)
        return _replan(s, u, p, s.goal, zero_velocity=True)
    n = len(status)
    handled, found, cancelled = s.handled.copy(), s.found.copy(), s.cancelled.copy()
    corrected = not hedged and (joint, kind) != (declared, declared_kind)
    if hedged or corrected:  # the supervisor's own declaration (a corrected one replaces the detector's)
        found[joint + (n if kind == JointStatus.LOCKED else 0)] = u.time
    if corrected:  # the declared column is withdrawn; a later declaration of a joint found healthy counts again
        cancelled[declared + (n if declared_kind == JointStatus.LOCKED else 0)] = u.time
        handled[declared] = 0.0
        s = dataclasses.replace(s, hedge_after=u.time + HEDGE_COOLDOWN)  # (its arm is watched again)
    other = joint + (0 if kind == JointStatus.LOCKED else n)  # the found joint's other kind
    if hedged and np.isfinite(in_force(np.asarray(u.joint_faults, dtype=float), s.cancelled)[other]):
        cancelled[other] = u.time  # declared by the detector while the test ran: the test says otherwise
    handled[joint] = 1.0
    s = dataclasses.replace(s, handled=handled, found=found, cancelled=cancelled)
    status[joint] = kind
    reason = reconfiguration_problem(u.q, status, p.geometry)
    if reason is not None:
        return _stop(s, u.time, status, reason)
    if kind == JointStatus.LOCKED:
        return _switch_locked(s, u, p, status, joint, Strategy.BRAKE)
    s = _record(_mode(s, Phase.RECONFIGURED, status), u.time, Event.PASSIVE, joint, Strategy.BRAKE)
    return _replan(s, u, p, s.goal, zero_velocity=True)


def _arm_wrench(u: SupervisorInputs, geometry: CooperativeGeometry, f: int) -> np.ndarray:
    """Arm f's wrist wrench in world axes (the sensor turns with the end-effector)."""
    from coopft_drake.kinematics.planar import rotate_wrenches

    if u.wrist_wrench is None:
        raise ValueError("an active isolation test needs the supervisor's wrist_wrench input")
    h = rotate_wrenches(u.wrist_wrench, chain_kinematics(u.q, geometry).ee[:, 2])
    return h[3 * f : 3 * f + 3]


def _mode(s: SupervisorState, phase: Phase, status: np.ndarray, test_torque=None) -> SupervisorState:
    torque = np.zeros(len(status)) if test_torque is None else np.asarray(test_torque, dtype=float)
    return dataclasses.replace(s, phase=Phase(phase), status=np.array(status, dtype=float), test_torque=torque)


def _record(s: SupervisorState, t: float, event: Event, joint: int = -1, strategy: int = 0, reason: int = 0):
    """``s`` with one more transition (stored while there is room)."""
    k = s.transition_count
    rows = s.transitions
    if k < len(rows) // TRANSITION_FIELDS:
        rows = rows.copy()
        rows[TRANSITION_FIELDS * k : TRANSITION_FIELDS * (k + 1)] = [t, event, joint, strategy, reason]
    return dataclasses.replace(s, transitions=rows, transition_count=k + 1)


def _stop(s: SupervisorState, t: float, status: np.ndarray, reason: StopReason) -> SupervisorState:
    return _record(_mode(s, Phase.STOPPED, status), t, Event.STOP, -1, Strategy.BRAKE, reason)


def _replan(s: SupervisorState, u: SupervisorInputs, p: SupervisorParams, goal, zero_velocity: bool):
    """``s`` with the load replanned (§3 cubic) from its current pose, and its velocity or rest, to ``goal``."""
    ck = chain_kinematics(u.q, p.geometry)
    x_o, v_o = ck.load_pose(), ck.load_twist(u.v)
    t = u.time
    plan = cubic_plan_from_state(
        x_o, 0.0 * v_o if zero_velocity else v_o, goal, max(p.nominal_end - t, REPLAN_MIN_DURATION), t
    )
    return dataclasses.replace(s, plan=plan)


def _lost_tracking_reason(status, p: SupervisorParams) -> StopReason:
    """The safe stop for lost tracking: TRACKING_LOST_UNTESTABLE when a search (active isolation) could
    not reach every joint still healthy, for a known lock holds the chain in their test configurations
    (the further fault may be there), else TRACKING_LOST."""
    if p.active_isolation and untestable_joints(status):
        return StopReason.TRACKING_LOST_UNTESTABLE
    return StopReason.TRACKING_LOST


def _tracking_lost(s: SupervisorState, u: SupervisorInputs, p: SupervisorParams) -> bool:
    if s.plan is None:
        return False
    from coopft_drake.control.trajectory import evaluate_plan
    from coopft_drake.kinematics.planar import pose_difference

    d = pose_difference(chain_kinematics(u.q, p.geometry).load_pose(), evaluate_plan(s.plan, u.time)[0])
    return bool(np.hypot(d[0], d[1]) > TRACKING_TOLERANCE[0] or abs(d[2]) > TRACKING_TOLERANCE[1])
