"""The active isolation test (beyond the paper: its §7 names confirming the isolation by active tests as
future work): after an FSJF or LJF declaration, find which joint is locked, which is free-swinging and
which are healthy by moving the chain, before reconfiguring. Pure functions of the test's record; the
supervisor's step (coopft_drake.supervisor.logic) owns the state and acts on the finding.

Protocol, per tested joint k of arm a (one TestStep per control tick, T = 0.05 s; the controller
applies the torque the supervisor commanded one tick earlier, the brakes follow within their delay):

0. STOP: every brake on, no torque: the chain stops at its joints.
1. DRIVE: configuration C_k: arm a braked except k, every other arm released. The closed chain then
   has DOF = (unbraked joints) + 3 - 3m = 1 (:func:`~coopft_drake.supervisor.checks.mobility_direction`:
   q̇ = s d, d_k = 1). The drive is commanded: the other arms' actuators push along d
   (:func:`~coopft_drake.supervisor.checks.drive_torques`, at most DRIVE_TORQUE per joint).
2. DRIVE_SAMPLE: baseline joint angles; the push acts for one tick. At the next tick a locked joint k
   has kept the chain still (0 DOF). A free-swinging or healthy k let it move (the paper's own example:
   try to move the joint). A still chain says "k or a joint of another arm is locked" (C_k brakes the
   rest of arm a anyway, so a lock there changes nothing, but a lock no detector declared in another arm
   keeps C_k still too). Where the detector declared k locked, the two agree: **LOCKED**, the test ends
   there. Otherwise (k declared free-swinging, or not declared: a later joint of the order, a search)
   the still chain is cross-checked by the drive of the next joint j of arm a in the order. If C_j
   moves, no other arm holds the chain: k is **LOCKED** and the test ends there. If C_j is still too,
   the lock is in another arm: the test goes on with the first joint of another arm in the order.
   With no joint of arm a left to cross-check with, a still chain is k's lock at once; a test that
   ends without a finding after a still chain takes the first still joint as the lock (as without the
   cross-check).
3. STOP_DRIVE: every brake on again (the chain stops within the brake delay).
4. PULSE: C_k again; joint k's own test torque TEST_TORQUE[k] commanded, every other joint passive.
5. PULSE_SAMPLE: baseline angles and wrist wrench; the pulse acts for one tick. A healthy joint moves
   the chain and its torque reaches arm a's wrist sensor (J_a[:, k]^T dh_a = tau_k at rest); a
   free-swinging one does neither: **FREE** (the test ends), else **HEALTHY** and the next joint is
   tested from 0.

A test can also start with nothing declared: at the hedge's alarm (from the voted joint) or when the
load's tracking is lost under a reconfigured law (from :func:`search_start`); its finding is then the
supervisor's own declaration (:class:`~coopft_drake.supervisor.records.TestOrigin`).

Pair configuration C_kp (:func:`pair_configuration`): with one known locked joint in another arm, C_k has
no free motion, so k is tested with a partner p of its arm released too (DOF back to 1; the partner moving
k the most, :func:`choose_partner`; the motion from :func:`~coopft_drake.supervisor.checks.free_motion`).
The drive and the pulse are as above, with three differences: a still chain means k or p is locked,
which confirms a declared lock of k and tells nothing otherwise (the next joint is tested); at a k
declared free-swinging it is tried again with the other partner p' (a lock no detector declared at p,
or the free joint's stiction, can keep C_kp still), and only a still C_kp' too makes k locked (without a
p', k is locked at once); the pulse is
judged by the chain's motion alone (with p free the wrist balance of 5. does not hold); and a declared
joint whose pulse does nothing keeps its declared kind (the chain's compliance lets a pair
configuration move a little around a locked joint, so the drive does not tell the kinds apart).

Order: the declared joint, the other joints of its arm, then every other arm's joints; the first joint
found LOCKED or FREE is the fault. None found: the declaration was a false alarm. Joints already known to
be faulty are skipped (their arm cannot be driven through them: the test assumes every other joint moves),
and so are, after a declaration, the other joints of their arm (the detector masks that arm, so a later
declaration says nothing about it; a search tests them last, :func:`test_order`) and the joints of an arm
whose configuration a known locked joint of another arm leaves without a free motion (:func:`testable`;
the supervisor takes a declaration of such a joint as it is, untested).

Bounds: the drive is at most DRIVE_TORQUE (10 % of the effort limits) per joint of the other arms, the
pulse at most TEST_TORQUE (20 %) on the tested joint, each for one tick; the chain is braked before and
after each push, so the load moves only by what one tick of such a torque gives it plus the brake delay,
and successive joint tests push in alternating directions (:func:`push_sign`). Stated bound on the load
motion during a test (after its first STOP tick): ACTIVE_TEST_MOTION_BOUND, 10 mm and 0.03 rad
(summary ``active_test.test_motion``; measured in docs/results.md, checked on whole-diagram runs by
tests/test_active_isolation.py). The STOP tick itself stops a load still moving under the fault and the
law's last torque, within the brake delay and holding torque (``active_test.stop_motion``). Duration:
3 ticks (0.15 s) for a confirmed LJF, 6 ticks (0.3 s) when the first joint tested is locked but was
declared free-swinging (its drive, then the cross-check), 6 ticks (0.3 s) per free or healthy joint
tested: 0.3 s for a confirmed FSJF, at most 6 n ticks (and 3 more per pair configuration tried again).
"""

import numpy as np

from coopft_drake.control.modes import JointStatus
from coopft_drake.kinematics.planar import CooperativeGeometry
from coopft_drake.supervisor.checks import (
    TEST_TORQUE,
    drive_torques,
    free_motion,
    joint_response,
    joint_verdict,
    mobility_direction,
    test_motion,
)
from coopft_drake.supervisor.records import ActiveTest, JointVerdict, TestOrigin, TestStep, no_active_test

ACTIVE_TEST_MOTION_BOUND = (1.0e-2, 0.03)
"""[m, rad] the stated bound on the load's motion during an active test, after its first STOP tick
(module docstring; measured in docs/results.md)."""


def new_test(joint: int, kind: int, time: float, origin: TestOrigin = TestOrigin.DECLARATION) -> np.ndarray:
    """The ActiveTest record of a test that starts at ``time`` (STOP) at ``joint`` (stacked index): after a
    declaration of ``kind`` (JointStatus.PASSIVE: FSJF, LOCKED: LJF), or, with ``kind`` HEALTHY, after an
    alarm or lost tracking (``origin``)."""
    test = ActiveTest(no_active_test())
    test.step, test.arm, test.joint, test.kind = float(TestStep.STOP), joint // 3, joint % 3, float(kind)
    test.candidate, test.start, test.origin = 0.0, float(time), float(origin)
    return np.asarray(test)


def test_origin(test) -> TestOrigin:
    return TestOrigin(int(ActiveTest(np.asarray(test)).origin))


def search_start(status, alarm_joint: int | None = None) -> int | None:
    """Where a search for an undeclared fault (lost tracking under a reconfigured law) starts: the joint the
    detector votes for (``alarm_joint``: the supervisor passes it with the hedge on, else None), else the
    first joint of an arm without a known fault, else the first joint left; only joints still HEALTHY and
    :func:`testable`. None: nothing can be tested."""
    n = len(status)
    ok = [k for k in range(n) if int(status[k]) == JointStatus.HEALTHY and testable(k, status)]
    if alarm_joint is not None and int(alarm_joint) in ok:
        return int(alarm_joint)
    faulty = {k // 3 for k in range(n) if int(status[k]) != JointStatus.HEALTHY}
    clean = [k for k in ok if k // 3 not in faulty]
    return (clean or ok or [None])[0]


def declared_joint(test) -> int:
    t = ActiveTest(np.asarray(test))
    return int(t.arm) * 3 + int(t.joint)


def _single_testable(joint: int, status) -> bool:
    a = int(joint) // 3
    return not any(int(st) == JointStatus.LOCKED for k, st in enumerate(status) if k // 3 != a)


def pair_configuration(joint: int, status) -> bool:
    """Whether ``joint`` is tested in a pair configuration C_kp: its arm braked except it and a partner p
    (another of its arm's joints still HEALTHY), every other arm released. That is the case when a known
    locked joint of another arm leaves C_k without a free motion, and there is exactly one: DOF = 2 +
    (3(m - 1) - 1) + 3 - 3m = 1."""
    if _single_testable(joint, status):
        return False
    a = int(joint) // 3
    locks = sum(1 for k, st in enumerate(status) if k // 3 != a and int(st) == JointStatus.LOCKED)
    return locks == 1 and bool(_partners(joint, status))


def _partners(joint: int, status) -> list:
    a = int(joint) // 3
    return [j for j in range(3 * a, 3 * a + 3) if j != joint and int(status[j]) == JointStatus.HEALTHY]


def testable(joint: int, status) -> bool:
    """Whether ``joint`` can be tested: its configuration C_k (its arm braked except it, every other arm
    released) must leave the chain one free motion, DOF = 1 + (free joints of the other arms) + 3 - 3m
    >= 1, so no joint of another arm may be locked (a known LJF grips whatever the test commands; in a
    chain without that motion the drive moves nothing and a healthy joint would read as locked); with one
    such lock, the pair configuration C_kp gives the motion back (:func:`pair_configuration`)."""
    return _single_testable(joint, status) or pair_configuration(joint, status)


def _released(k: int, partner: int, status) -> list:
    """The joints free in the test configuration of ``k`` (with ``partner`` in a pair one, else -1)."""
    n = len(status)
    a = int(k) // 3
    return [j for j in range(n) if (j // 3 != a and int(status[j]) != JointStatus.LOCKED) or j in (k, partner)]


def choose_partner(q, k: int, status, geometry: CooperativeGeometry, exclude: int = -1) -> int:
    """The partner of ``k`` in its pair configuration at ``q``: the one whose free motion moves k the most
    against the whole motion (-1: no partner gives a one-dimensional motion through k), ``exclude`` aside."""
    best, share = -1, 0.0
    for p in _partners(k, status):
        if p == int(exclude):
            continue
        d = free_motion(q, _released(k, p, status), k, geometry)
        if d is not None and 1.0 / np.linalg.norm(d) > share:
            best, share = p, 1.0 / np.linalg.norm(d)
    return best


def _direction(q, k: int, partner: int, status, geometry: CooperativeGeometry):
    """The free motion of the test configuration of ``k`` (None: the configuration has none through k,
    or a pair configuration without a partner)."""
    if not pair_configuration(k, status):
        return mobility_direction(q, k, geometry)
    if partner < 0:
        return None
    return free_motion(q, _released(k, partner, status), k, geometry)


def untestable_joints(status) -> list:
    """The joints still HEALTHY in ``status`` that no test can drive (:func:`testable`)."""
    return [k for k in range(len(status)) if int(status[k]) == JointStatus.HEALTHY and not testable(k, status)]


def test_order(declared: int, status, every_arm: bool = False) -> list:
    """The joints to test, in order: ``declared``, the other joints of its arm, then the joints of the
    other arms without a known fault, and with ``every_arm`` (a search on lost tracking) those of the arms
    with one after them (only joints still HEALTHY in ``status`` and :func:`testable`). After a
    declaration an arm with a known fault is left out: the detector shows it to its classifier as normal,
    so a declaration elsewhere carries no evidence about it; a search has no evidence to go by."""
    n = len(status)
    a = declared // 3
    faulty = {k // 3 for k in range(n) if int(status[k]) != JointStatus.HEALTHY}
    order = [declared] + [3 * a + k for k in range(3) if 3 * a + k != declared]
    order += [k for k in range(n) if k // 3 != a and k // 3 not in faulty]
    if every_arm:
        order += [k for k in range(n) if k // 3 != a and k // 3 in faulty]
    return [k for k in order if status[k] == JointStatus.HEALTHY and testable(k, status)]


def _order(test, status) -> list:
    """:func:`test_order` of a running test (every arm for a search)."""
    return test_order(declared_joint(test), status, every_arm=test_origin(test).searching)


def tested_joint(test, status) -> int:
    """The stacked index of the joint under test."""
    t = ActiveTest(np.asarray(test))
    return _order(test, status)[int(t.candidate)]


def push_sign(test) -> float:
    """+1 or -1: the pushes of successive joint tests alternate in sign, so that the load's small moves
    do not add up over a long test."""
    return 1.0 if int(ActiveTest(np.asarray(test)).candidate) % 2 == 0 else -1.0


def test_brakes(test, status) -> np.ndarray:
    """(n,) brakes the test wants: every one at STOP and STOP_DRIVE, else the configuration C_k."""
    n = len(status)
    step = TestStep(int(ActiveTest(np.asarray(test)).step))
    if step in (TestStep.STOP, TestStep.STOP_DRIVE):
        return np.ones(n)
    k = tested_joint(test, status)
    brakes = np.zeros(n)
    brakes[3 * (k // 3) : 3 * (k // 3) + 3] = 1.0
    brakes[k] = 0.0
    partner = int(ActiveTest(np.asarray(test)).partner)
    if partner >= 0:
        brakes[partner] = 0.0
    return brakes


def advance(test, baseline_q, status, q, wrench, geometry: CooperativeGeometry) -> tuple:
    """One tick of the test, reading the joint angles ``q`` (and, at the pulse, ``wrench(arm)``: that arm's
    wrist wrench in world axes). Returns (test record, baseline q, torque (n,) to command, finding):
    finding is None while the test goes on, else (joint, JointStatus of its fault), or (None, None) when
    every joint is healthy."""
    t = ActiveTest(np.array(test, dtype=float))
    n = len(status)
    step = TestStep(int(t.step))
    k = tested_joint(test, status)
    torque = np.zeros(n)
    baseline_q = np.array(baseline_q, dtype=float)
    sign = push_sign(test)
    pair = pair_configuration(k, status)
    if step is TestStep.STOP:  # C_k (or C_kp), push with the other arms
        t.partner = float(choose_partner(q, k, status, geometry, int(t.tried_partner)) if pair else -1)
        d = _direction(q, k, int(t.partner), status, geometry)
        if d is None and int(t.tried_partner) >= 0:  # the retry lost its partner: the still one stands
            return np.asarray(t), baseline_q, torque, (k, JointStatus.LOCKED)
        if d is None:  # no pair configuration moves k here: it cannot be told apart
            return _next_candidate(t, baseline_q, torque, test, status)
        torque = sign * drive_torques(d, k, status)
    elif step in (TestStep.DRIVE, TestStep.STOP_DRIVE):  # baseline before the push / the pulse
        baseline_q = np.array(q, dtype=float)
        torque[k] = sign * TEST_TORQUE[k % 3] if step is TestStep.STOP_DRIVE else 0.0
    elif step is TestStep.DRIVE_SAMPLE:
        d = _direction(baseline_q, k, int(t.partner), status, geometry)
        moved = -np.inf if d is None else sign * test_motion(d, np.asarray(q) - baseline_q)
        if joint_verdict(moved) is JointVerdict.LOCKED:
            if not pair:
                return _still_chain(t, k, baseline_q, torque, test, status)
            # a still pair configuration has k or its partner locked: that confirms a declared lock of k,
            # and tells nothing otherwise
            if test_origin(test) is not TestOrigin.DECLARATION or k != declared_joint(test):
                return _next_candidate(t, baseline_q, torque, test, status)
            declared_free = int(round(float(t.kind))) == JointStatus.PASSIVE
            if declared_free and int(t.tried_partner) < 0:  # k declared free-swinging: the other partner, if any
                other = choose_partner(baseline_q, k, status, geometry, int(t.partner))
                if other >= 0:
                    t.tried_partner, t.step = t.partner, float(TestStep.STOP)
                    return np.asarray(t), baseline_q, torque, None
            return np.asarray(t), baseline_q, torque, (k, JointStatus.LOCKED)
        if int(t.still) >= 0 and int(t.still) // 3 == k // 3:  # the cross-check moved: the still joint is the lock
            return np.asarray(t), baseline_q, torque, (int(t.still), JointStatus.LOCKED)
    elif step is TestStep.PULSE:
        baseline_q = np.array(q, dtype=float)
        t[6:9] = wrench(k // 3)
        torque[k] = sign * TEST_TORQUE[k % 3]
    else:  # PULSE_SAMPLE: did joint k's own torque do anything?
        d = _direction(baseline_q, k, int(t.partner), status, geometry)
        moved = -np.inf if d is None else sign * test_motion(d, np.asarray(q) - baseline_q)
        tau_k = sign * TEST_TORQUE[k % 3]
        # (with a partner released the links beyond k are not held together: the wrist balance does not hold)
        response = None if pair else joint_response(_arm_jacobian(q, k // 3, geometry), k % 3, wrench(k // 3) - t[6:9], tau_k)
        if joint_verdict(np.inf, moved, response) is JointVerdict.FREE:
            if pair and test_origin(test) is TestOrigin.DECLARATION and k == declared_joint(test):
                # the chain's compliance lets a pair configuration move a little around a locked joint, so its
                # drive does not tell a lock from a free joint: the declared kind stands
                return np.asarray(t), baseline_q, torque, (k, JointStatus(int(round(float(t.kind)))))
            return np.asarray(t), baseline_q, torque, (k, JointStatus.PASSIVE)
        return _next_candidate(t, baseline_q, torque, test, status)
    t.step = float(step + 1)
    return np.asarray(t), baseline_q, torque, None


def _still_chain(t, k: int, baseline_q, torque, test, status) -> tuple:
    """A drive of C_k that left the chain still (module docstring, 2.): k's lock, its cross-check by the
    next joint of arm a, or, after a still cross-check, the test of another arm."""
    order = _order(test, status)
    still = int(t.still)
    declared_lock = (
        test_origin(test) is TestOrigin.DECLARATION
        and k == declared_joint(test)
        and int(round(float(t.kind))) == JointStatus.LOCKED
    )
    if declared_lock and still < 0:  # the detector and the drive agree: no cross-check
        return np.asarray(t), baseline_q, torque, (k, JointStatus.LOCKED)
    if still >= 0 and still // 3 == k // 3:  # two still joints of one arm: another arm holds the chain
        t.still = -1.0
        return _next_candidate(t, baseline_q, torque, test, status, skip_arm=k // 3)
    after = int(t.candidate) + 1
    if after < len(order) and order[after] // 3 == k // 3:  # cross-check with that joint
        t.still = float(k)
        if int(t.first_still) < 0:
            t.first_still = float(k)
        return _next_candidate(t, baseline_q, torque, test, status)
    return np.asarray(t), baseline_q, torque, (k, JointStatus.LOCKED)


def _next_candidate(t, baseline_q, torque, test, status, skip_arm: int | None = None) -> tuple:
    """The test of the next joint in the order from STOP (with ``skip_arm``, of the next joint of
    another arm), or after the last one the test's end: the first still joint as the lock (module
    docstring, 2.), else (None, None)."""
    order = _order(test, status)
    c = int(t.candidate) + 1
    while skip_arm is not None and c < len(order) and order[c] // 3 == skip_arm:
        c += 1
    if c >= len(order):
        first = int(t.first_still)
        return np.asarray(t), baseline_q, torque, ((first, JointStatus.LOCKED) if first >= 0 else (None, None))
    t.candidate, t.step, t.partner, t.tried_partner = float(c), float(TestStep.STOP), -1.0, -1.0
    return np.asarray(t), baseline_q, torque, None


def _arm_jacobian(q, arm: int, geometry: CooperativeGeometry) -> np.ndarray:
    from coopft_drake.kinematics.planar import chain_kinematics

    return chain_kinematics(q, geometry).J[arm]
