"""Active isolation tests (issue 16 item 1): a locked, a free-swinging and a healthy joint told apart by
moving the chain, the declaration confirmed or corrected (kind, arm, joint) before reconfiguring."""

import dataclasses

import numpy as np
import pytest

from coopft_drake.control.modes import JointStatus, Phase
from coopft_drake.kinematics.planar import chain_kinematics, cooperative_inverse_kinematics, rotate_wrenches
from coopft_drake.plant.cooperative import default_geometry
from coopft_drake.scenario import PlantConfig
from coopft_drake.supervisor import active_test, checks
from coopft_drake.supervisor import logic as L
from coopft_drake.supervisor.records import Event, JointVerdict, StopReason, TestOutcome, TestStep, read_transitions

G = default_geometry(PlantConfig())
Q0 = cooperative_inverse_kinematics(np.zeros(3), G)
N = 6
PARAMS = L.SupervisorParams(G, nominal_end=3.0, strategy="auto", active_isolation=True)
GAIN = 0.01
"""[rad per N m] of generalized force along the free direction: the fake plant's response in one tick."""


class FakeChain:
    """A quasi-static stand-in for the plant: the joint ``fault_joint`` is locked (LJF: its brake grips),
    free-swinging (FSJF: its motor gives no torque) or None. In a one-degree-of-freedom configuration
    (one arm braked except one joint, every other arm free) the chain moves along the free direction d
    by GAIN x (applied torque . d) per tick unless a locked joint is free in it; the wrist wrench of the
    nearly braked arm balances its applied torques. The torque applied during a tick is what the
    supervisor commanded at the previous one (the controller's one-tick lag)."""

    def __init__(self, fault_joint, fault_kind, locked=()):
        self.q = Q0.copy()
        self.h_world = np.zeros(N)
        self.joint, self.kind = fault_joint, fault_kind
        self.locked = tuple(locked)  # joints locked from the start (known faults)
        self.applied = np.zeros(N)
        self.largest_torque = np.zeros(N)

    def advance(self, brakes, commanded):
        tau = self.applied.copy()
        if self.kind == JointStatus.PASSIVE:
            tau[self.joint] = 0.0
        self.largest_torque = np.maximum(self.largest_torque, np.abs(tau))
        free = np.flatnonzero(np.asarray(brakes) < 0.5)
        if self.kind == JointStatus.LOCKED:
            free = free[free != self.joint]
        free = np.array([k for k in free if k not in self.locked], dtype=int)
        arms = {k // 3 for k in range(N) if k not in free}
        if len(arms) == 1:
            (a,) = arms
            k = [j for j in free if j // 3 == a]
            if len(k) == 1 and len(free) == 1 + 3 * (N // 3 - 1):
                d = checks.mobility_direction(self.q, k[0], G)
                self.q = self.q + GAIN * (tau @ d) * d
                J = chain_kinematics(self.q, G).J[a]
                self.h_world = np.zeros(N)
                self.h_world[3 * a : 3 * a + 3] = np.linalg.solve(J.T, tau[3 * a : 3 * a + 3])
                self.applied = np.asarray(commanded, dtype=float).copy()
                return
        if len(free) and len(free) < N:  # any other configuration with one free motion (a pair one)
            d = next((m for m in (checks.free_motion(self.q, free, int(j), G) for j in free) if m is not None), None)
            if d is not None:
                self.q = self.q + GAIN * (tau @ d) * d
        self.applied = np.asarray(commanded, dtype=float).copy()

    def wrist(self):
        return rotate_wrenches(self.h_world, -chain_kinematics(self.q, G).ee[:, 2])


def run_test(declared, declared_kind, fault_joint=None, fault_kind=None, ticks=60, state=None, locked=()):
    """Declare ``declared`` (FSJF: JointStatus.PASSIVE, LJF: LOCKED) at 1.0 s, step the supervisor against
    a FakeChain until it leaves TESTING; (final state, the chain, ticks spent testing)."""
    faults = np.full(2 * N, np.nan)
    faults[declared + (N if declared_kind == JointStatus.LOCKED else 0)] = 1.0
    chain = FakeChain(fault_joint, fault_kind, locked)
    s = L.initial_state(N, [0.03, 0.02, 0.1]) if state is None else state
    for k in range(ticks):
        t = 1.05 + 0.05 * k
        u = L.SupervisorInputs(t, faults, chain.q, np.zeros(N), chain.wrist())
        s, out = L.step(s, u, PARAMS)
        chain.advance(out.joint_brake_commanded, out.controller_mode[1 + N :])
        if k > 0 and s.phase is not Phase.TESTING:
            return s, chain, k
    raise AssertionError("the test did not end")


def _events(s):
    return [(tr.event, tr.joint, tr.reason) for tr in read_transitions(s.transitions)]


@pytest.mark.parametrize(
    "declared, declared_kind, truth, outcome",
    [
        (0, JointStatus.LOCKED, 0, TestOutcome.CONFIRMED),
        (1, JointStatus.PASSIVE, 1, TestOutcome.KIND_CORRECTED),  # an LJF declared as an FSJF
        (5, JointStatus.PASSIVE, 3, TestOutcome.REISOLATED_OTHER_KIND),
    ],
)
def test_a_locked_joint_is_the_one_the_drive_cannot_move(declared, declared_kind, truth, outcome):
    s, chain, ticks = run_test(declared, declared_kind, truth, JointStatus.LOCKED)
    assert s.phase is Phase.RECONFIGURED and s.status[truth] == JointStatus.LOCKED
    assert np.sum(s.status != JointStatus.HEALTHY) == 1
    assert _events(s) == [(Event.BRAKE, declared, None), (Event.TEST, truth, outcome), (Event.LOCKED, truth, None)]
    order = active_test.test_order(declared, np.zeros(N))
    i = order.index(truth)
    agreed = (declared, declared_kind) == (truth, JointStatus.LOCKED)  # the detector declared this lock
    cross = not agreed and i + 1 < len(order) and order[i + 1] // 3 == truth // 3  # a joint of its arm to cross-check with
    assert ticks == 6 * i + (6 if cross else 3)  # 3 ticks for a locked joint's drive, 3 for the cross-check
    np.testing.assert_array_equal(s.plan.coeffs[:, 1], 0.0)  # replanned from rest


def test_a_lock_no_detector_declared_in_the_other_arm_is_not_taken_for_the_declared_joint():
    """An FSJF declared at joint 1 of arm 1 while joint 3 of arm 2 (stacked 5) is locked and undeclared:
    that lock keeps C_1 still too. The cross-check (C_0, still as well) puts the lock in the other arm,
    where the test finds it; without it, joint 1 was taken for locked."""
    s, chain, ticks = run_test(1, JointStatus.PASSIVE, 1, JointStatus.PASSIVE, locked=(5,))
    assert _events(s)[:2] == [(Event.BRAKE, 1, None), (Event.TEST, 5, TestOutcome.REISOLATED_OTHER_KIND)]
    assert s.status[5] == JointStatus.LOCKED and s.status[1] == JointStatus.HEALTHY
    # C_1 and C_0 still (3 + 3 ticks), joints 3 and 4 healthy (6 + 6), joint 5 still with no joint left
    # to cross-check it with (3)
    assert ticks == 3 + 3 + 6 + 6 + 3


def test_a_still_chain_nothing_explains_falls_back_to_the_first_still_joint():
    """Two locks on arm 1 (joints 0 and 1; 1 declared free-swinging): every drive is still, the
    cross-checks never move, and the test ends with the declared joint's lock as without them."""
    s, chain, ticks = run_test(1, JointStatus.PASSIVE, 1, JointStatus.LOCKED, locked=(0,))
    assert _events(s)[1] == (Event.TEST, 1, TestOutcome.KIND_CORRECTED) and s.status[1] == JointStatus.LOCKED
    assert ticks == 4 * 3  # the drives of 1, 0 (arm 1), 3, 4 (arm 2): the rest of each arm skipped


@pytest.mark.parametrize(
    "declared, declared_kind, truth, outcome",
    [
        (2, JointStatus.PASSIVE, 2, TestOutcome.CONFIRMED),
        (4, JointStatus.LOCKED, 4, TestOutcome.KIND_CORRECTED),  # an FSJF declared as an LJF
        (2, JointStatus.PASSIVE, 0, TestOutcome.REISOLATED),
    ],
)
def test_a_free_swinging_joint_moves_when_driven_but_its_own_torque_does_nothing(declared, declared_kind, truth, outcome):
    s, chain, ticks = run_test(declared, declared_kind, truth, JointStatus.PASSIVE)
    assert s.phase is Phase.RECONFIGURED and s.status[truth] == JointStatus.PASSIVE
    assert _events(s) == [(Event.BRAKE, declared, None), (Event.TEST, truth, outcome), (Event.PASSIVE, truth, None)]
    assert ticks == 6 + 6 * (active_test.test_order(declared, np.zeros(N)).index(truth))


def _hedge_run(alarm_joint, fault_joint=None, fault_kind=None, ticks=60, state=None, t0=1.05):
    """The hedge: an alarm for ``alarm_joint`` at ``t0`` (nothing declared), then the supervisor against a
    FakeChain until it leaves TESTING; (final state, ticks spent testing), or (state, None) when the
    alarm started nothing."""
    params = dataclasses.replace(PARAMS, hedge=True)
    chain = FakeChain(fault_joint, fault_kind)
    s = L.initial_state(N, [0.03, 0.02, 0.1]) if state is None else state
    none = np.full(2 * N, np.nan)
    for k in range(ticks):
        u = L.SupervisorInputs(t0 + 0.05 * k, none, chain.q, np.zeros(N), chain.wrist(), alarm_joint=alarm_joint)
        s, out = L.step(s, u, params)
        if k == 0 and s.phase is not Phase.TESTING:
            return s, None
        chain.advance(out.joint_brake_commanded, out.controller_mode[1 + N :])
        if k > 0 and s.phase is not Phase.TESTING:
            return s, k
    raise AssertionError("the test did not end")


@pytest.mark.parametrize(
    "alarm, truth, kind", [(2, 2, JointStatus.PASSIVE), (0, 2, JointStatus.PASSIVE), (0, 1, JointStatus.LOCKED)]
)
def test_the_hedge_brakes_on_an_alarm_and_its_test_declares_what_it_finds(alarm, truth, kind):
    s, ticks = _hedge_run(alarm, truth, kind)
    assert s.phase is Phase.RECONFIGURED and s.status[truth] == kind and np.sum(s.status != 0) == 1
    events = _events(s)
    assert events[:2] == [(Event.ALARM, alarm, None), (Event.BRAKE, alarm, None)]
    assert events[2] == (Event.TEST, truth, TestOutcome.FOUND)
    found = np.flatnonzero(np.isfinite(s.found))
    assert list(found) == [truth + (N if kind == JointStatus.LOCKED else 0)]  # the supervisor's declaration


def test_a_hedge_that_finds_nothing_is_undone_and_waits_before_the_next():
    s, ticks = _hedge_run(1)
    assert ticks == 6 * N and s.phase is Phase.NORMAL and np.all(s.status == 0) and np.all(np.isnan(s.found))
    assert np.all(np.isnan(s.cancelled))  # nothing was declared: nothing for the detector to withdraw
    assert _events(s)[-2:] == [(Event.TEST, 1, TestOutcome.NO_FAULT), (Event.CANCEL, 1, None)]
    assert s.handled[1] == 0.0  # a later declaration of that joint is still acted on
    end = 1.05 + 0.05 * ticks
    assert s.hedge_after == pytest.approx(end + L.HEDGE_COOLDOWN)
    again, started = _hedge_run(1, state=s, t0=end + 0.5)  # within the cooldown: nothing
    assert started is None and again is s
    again, started = _hedge_run(1, state=s, t0=end + L.HEDGE_COOLDOWN + 0.05)
    assert started is not None


def test_the_hedge_is_a_first_reaction_only():
    """Under a reconfigured law an alarm starts no hedge: a later fault is met by its declaration."""
    s, _ = _hedge_run(0, 2, JointStatus.PASSIVE)  # the hedge found the first fault: the §5.2 law runs
    assert s.phase is Phase.RECONFIGURED
    later, started = _hedge_run(4, state=s, t0=s.hedge_after + 1.0)  # an alarm for a healthy joint of arm 2
    assert started is None and later.phase is Phase.RECONFIGURED


def test_without_the_hedge_an_alarm_does_nothing():
    s0 = L.initial_state(N, [0.03, 0.02, 0.1])
    u = L.SupervisorInputs(1.0, np.full(2 * N, np.nan), Q0, np.zeros(N), np.zeros(N), alarm_joint=2)
    assert L.step(s0, u, PARAMS)[0] is s0


@pytest.mark.parametrize("kind", [JointStatus.PASSIVE, JointStatus.LOCKED])
def test_a_cancelled_declaration_is_published_in_its_own_column(kind):
    s, _, ticks = run_test(1, kind)
    column = 1 + (N if kind == JointStatus.LOCKED else 0)
    assert s.cancelled[column] == pytest.approx(1.05 + 0.05 * ticks) and np.isnan(np.delete(s.cancelled, column)).all()
    assert s.hedge_after == pytest.approx(s.cancelled[column] + L.HEDGE_COOLDOWN)  # no hedge on it at once


def test_every_joint_healthy_cancels_the_declaration_as_a_false_alarm():
    s, chain, ticks = run_test(1, JointStatus.PASSIVE)
    assert s.phase is Phase.NORMAL and np.all(s.status == JointStatus.HEALTHY) and s.handled[1] == 0.0
    assert s.cancelled[1] == pytest.approx(1.05 + 0.05 * ticks) and np.isnan(np.delete(s.cancelled, 1)).all()
    assert _events(s) == [(Event.BRAKE, 1, None), (Event.TEST, 1, TestOutcome.NO_FAULT), (Event.CANCEL, 1, None)]
    assert ticks == 6 * N  # every joint tested
    np.testing.assert_array_equal(s.plan.coeffs[:, 1], 0.0)
    # the torques stayed within their bounds
    bound = np.tile(np.maximum(checks.TEST_TORQUE, checks.DRIVE_TORQUE), N // 3)
    assert np.all(chain.largest_torque <= bound + 1e-12) and chain.largest_torque.max() > 0
    # the FDI's (still latched) declaration is not taken again, a later one of the same joint is
    u = L.SupervisorInputs(5.0, np.where(np.arange(2 * N) == 1, 1.0, np.nan), chain.q, np.zeros(N), chain.wrist())
    assert L.step(s, u, PARAMS)[0] is s
    np.testing.assert_array_equal(L.step(s, u, PARAMS)[1].joint_faults_cancelled, s.cancelled)
    u = L.SupervisorInputs(5.0, np.where(np.arange(2 * N) == N + 1, 4.9, np.nan), chain.q, np.zeros(N), chain.wrist())
    assert L.step(s, u, PARAMS)[0].phase is Phase.TESTING


def test_a_cancelled_second_declaration_keeps_the_law_of_the_first_fault():
    """After an FSJF of arm 1 joint 1 (passive law), a spurious declaration on arm 2: the test drives arm
    2's joints through arm 1's other joints, finds nothing (arm 1, with its known fault, is not tested)
    and goes back to the passive law."""
    first = L.initial_state(N, [0.03, 0.02, 0.1])
    status = np.array([JointStatus.PASSIVE, 0, 0, 0, 0, 0], dtype=float)
    first = dataclasses.replace(first, phase=Phase.RECONFIGURED, status=status, handled=np.eye(N)[0])
    s, chain, ticks = run_test(4, JointStatus.PASSIVE, 0, JointStatus.PASSIVE, state=first)
    assert s.phase is Phase.RECONFIGURED and list(s.status) == list(status)
    assert [e for e, _, _ in _events(s)] == [Event.BRAKE, Event.TEST, Event.CANCEL]
    assert ticks == 6 * 3  # arm 2's three joints


def test_a_known_locked_joint_leaves_the_other_arm_only_its_pair_configurations():
    """With arm 1 joint 2 locked (a handled LJF), arm 2's single-joint configurations have no free motion
    (DOF = 1 + 2 + 3 - 6 = 0); releasing a second joint of arm 2 gives it back (2 + 2 + 3 - 6 = 1). A joint
    without a healthy partner on its arm stays untestable."""
    status = np.array([0, JointStatus.LOCKED, 0, 0, 0, 0], dtype=float)
    assert [active_test.testable(k, status) for k in range(N)] == [True] * N
    assert [active_test.pair_configuration(k, status) for k in range(N)] == [False, False, False, True, True, True]
    assert active_test.test_order(0, status) == [0, 2, 3, 4, 5]
    assert active_test.test_order(4, status) == [4, 3, 5]  # arm 1 has its known fault
    lonely = np.array([JointStatus.LOCKED, 0, 0, JointStatus.PASSIVE, JointStatus.PASSIVE, 0], dtype=float)
    assert active_test.untestable_joints(lonely) == [5]
    assert active_test.test_order(3, np.array([JointStatus.PASSIVE, 0, 0, 0, 0, 0])) == [3, 4, 5]
    passive = np.array([0, JointStatus.PASSIVE, 0, 0, 0, 0], dtype=float)  # a free joint leaves the motion
    assert all(active_test.testable(k, passive) for k in range(N))


@pytest.mark.parametrize("kind, event", [(JointStatus.PASSIVE, Event.PASSIVE), (JointStatus.LOCKED, Event.LOCKED)])
def test_a_declaration_the_test_cannot_check_is_taken_as_it_is(kind, event):
    """Three arms, LJFs of arm 1 joint 1 and arm 3 joint 1 (locked law): arm 2's configurations have no
    free motion, single (1 + 2 + 2 + 3 - 9 = -1) or pair (0), so a declaration there is not tested (the
    drive could not move the chain and a healthy joint would read as locked); the supervisor switches."""
    g3 = default_geometry(PlantConfig(arms=3))
    n = 9
    q3 = cooperative_inverse_kinematics(np.zeros(3), g3)
    status = np.array([JointStatus.LOCKED, 0, 0, 0, 0, 0, JointStatus.LOCKED, 0, 0], dtype=float)
    assert not active_test.testable(4, status) and active_test.untestable_joints(status) == [3, 4, 5]
    first = L.initial_state(n, [0.03, 0.02, 0.1])
    first = dataclasses.replace(first, phase=Phase.RECONFIGURED, status=status, handled=(status != 0) * 1.0)
    faults = np.full(2 * n, np.nan)
    faults[n + 0], faults[n + 6] = 0.5, 0.6
    faults[4 + (n if kind == JointStatus.LOCKED else 0)] = 2.0
    params = L.SupervisorParams(g3, nominal_end=3.0, strategy="auto", active_isolation=True)
    s, _ = L.step(first, L.SupervisorInputs(2.05, faults, q3, np.zeros(n), np.zeros(n)), params)
    assert s.phase is not Phase.TESTING and s.status[4] == kind
    assert [e for e, _, _ in _events(s)][0] is event


def test_the_test_steps_brake_the_tested_arm_except_the_joint_and_free_the_others():
    test = active_test.new_test(4, JointStatus.PASSIVE, 1.0)  # FSJF arm 2 joint 2
    status = np.zeros(N)
    assert active_test.test_order(4, status) == [4, 3, 5, 0, 1, 2]
    assert list(active_test.test_brakes(test, status)) == [1] * N  # STOP
    test[0] = TestStep.DRIVE
    assert list(active_test.test_brakes(test, status)) == [0, 0, 0, 1, 0, 1]
    d = checks.mobility_direction(Q0, 4, G)
    tau = checks.drive_torques(d, 4, status)
    assert np.all(tau[3:] == 0.0) and tau @ d > 0  # the other arm pushes along the free direction
    assert np.max(np.abs(tau) / np.tile(checks.DRIVE_TORQUE, 2)) == pytest.approx(1.0)
    assert np.all(tau * d >= 0.0)
    # every arm follows the load: D_i d_i is the same load twist for both arms
    D = chain_kinematics(Q0, G).D
    np.testing.assert_allclose(D[0] @ d[:3], D[1] @ d[3:], atol=1e-12)


def test_joint_verdicts():
    m = checks.TEST_MOTION
    assert checks.joint_verdict(0.1 * m) is JointVerdict.LOCKED
    assert checks.joint_verdict(float("nan")) is JointVerdict.LOCKED
    assert checks.joint_verdict(3 * m, 0.0, 0.02) is JointVerdict.FREE
    assert checks.joint_verdict(3 * m, 0.0, float("nan")) is JointVerdict.FREE
    assert checks.joint_verdict(3 * m, 3 * m, 0.1) is JointVerdict.HEALTHY  # moved
    assert checks.joint_verdict(3 * m, 0.0, 0.95) is JointVerdict.HEALTHY  # held by stiction, torque transmitted
    J = chain_kinematics(Q0, G).J[0]
    tau = np.array([0.0, 0.5, 0.0])
    assert checks.joint_response(J, 1, np.linalg.solve(J.T, tau), 0.5) == pytest.approx(1.0)
    assert TestOutcome.REISOLATED_OTHER_KIND.label == "re-isolated, kind corrected"
    assert Event.CANCEL.label == "cancelled"


def test_a_cancelled_later_declaration_keeps_the_law_of_the_earlier_fault():
    """summary.json's ``controller`` after a test that cancels a second declaration is the law of the
    first fault (passive), not the fault-free one; after a cancelled first declaration it is fault_free."""
    from coopft_drake.simulation.summary import supervisor_transitions
    from coopft_drake.supervisor.records import Strategy

    s = L.initial_state(N, np.zeros(3))
    s = L._record(s, 1.0, Event.BRAKE, 1, Strategy.BRAKE)
    s = L._record(s, 1.3, Event.TEST, 1, Strategy.BRAKE, TestOutcome.NO_FAULT)
    s = L._record(s, 1.3, Event.CANCEL, 1, Strategy.BRAKE)
    s = L._record(s, 1.5, Event.PASSIVE, 1, Strategy.BRAKE)
    s = L._record(s, 2.0, Event.BRAKE, 3, Strategy.BRAKE)
    s = L._record(s, 3.5, Event.TEST, 3, Strategy.BRAKE, TestOutcome.NO_FAULT)
    s = L._record(s, 3.5, Event.CANCEL, 3, Strategy.BRAKE)
    laws = [(e["event"], e["controller"]) for e in supervisor_transitions(s.transitions)]
    assert laws == [
        ("brake", "braking"),
        ("test", "testing"),
        ("cancelled", "fault_free"),
        ("passive", "passive"),
        ("brake", "braking"),
        ("test", "testing"),
        ("cancelled", "passive"),
    ]


# --- whole diagram ---


@pytest.mark.parametrize("kind, profile", [("FSJF", "ideal"), ("LJF", "ideal"), ("LJF", "realistic")])
def test_whole_diagram_active_test_confirms_the_kind_with_bounded_load_motion(kind, profile):
    from coopft_drake.scenario import default_scenario
    from coopft_drake.simulation.run import simulate

    sc = default_scenario()  # Fig 3: arm 1 joint 1 at 1 s
    sc.active_isolation, sc.duration, sc.plant.profile = True, 3.0, profile
    sc.faults[0].kind = kind
    s = simulate(sc, progress=False).summary
    assert s["confirmed_isolation"] | {"time": 0} == {"time": 0, "kind": kind, "arm": 1, "joint": 1}
    test = s["active_test"]
    assert test["outcome"] == "confirmed"
    assert s["time_to_confirmed_isolation"] == pytest.approx(test["end"] - 1.0)
    assert s["time_to_confirmed_isolation"] > s["first_detection_delay"]
    assert test["duration"] == pytest.approx(0.15 if kind == "LJF" else 0.3)  # LJF: the drive; FSJF: drive and pulse
    bound = active_test.ACTIVE_TEST_MOTION_BOUND
    assert test["test_motion"]["position"] <= bound[0] and test["test_motion"]["orientation"] <= bound[1]
    assert s["safe_stop"] is None and not s["diverged"]
    switch = [r for r in s["reconfigurations"] if r.get("fault")]
    assert switch[0]["controller"] == ("locked" if kind == "LJF" else "passive") and switch[0]["strategy"] == "brake"


def test_a_fault_known_before_the_run_is_not_tested():
    """fdi.known_joint_faults are declared at t = 0: the supervisor switches at once, as without tests."""
    faults = np.full(2 * N, np.nan)
    faults[N + 2] = 0.0  # LJF arm 1 joint 3, known
    s, out = L.step(L.initial_state(N, [0.03, 0.02, 0.1]), L.SupervisorInputs(0.0, faults, Q0, np.zeros(N)), PARAMS)
    assert s.phase is Phase.RECONFIGURED and s.status[2] == JointStatus.LOCKED
    assert [e for e, _, _ in _events(s)] == [Event.LOCKED]


def test_whole_diagram_hedge_brakes_at_the_alarm_and_bounds_the_stray():
    """The elbow FSJF that strays most without the hedge (arm 1 joint 2, onset just before a tick): with
    it, the brakes are commanded in the tick of the detector's first vote, the test finds the joint, and
    the load strays a fraction of what it does when the chain keeps moving until the declaration. (One
    joint fault per run, so that no later declaration under the passive law, and its test, can outlast
    this 3 s run; docs/results.md.)"""
    from coopft_drake.scenario import default_scenario
    from coopft_drake.simulation.run import simulate

    runs = {}
    for hedge in (False, True):
        sc = default_scenario()
        sc.duration, sc.hedge, sc.fdi.max_joint_faults = 3.0, hedge, 1
        sc.faults[0].joint, sc.faults[0].onset = 2, 0.998
        runs[hedge] = simulate(sc, progress=False).summary
    off, on = runs[False], runs[True]
    events = [r["event"] for r in on["reconfigurations"]]
    assert events[:4] == ["alarm", "brake", "test", "passive"]
    alarm, test = on["reconfigurations"][0], on["reconfigurations"][2]
    assert test["outcome"] == "found" and test["fault_found"] == "FSJF arm 1 joint 2"
    first_brake_off = next(r["time"] for r in off["reconfigurations"] if r["event"] == "brake")
    assert alarm["time"] < first_brake_off  # the hedge acts before the declaration
    assert [(d["kind"], d["arm"], d["joint"]) for d in on["detections"]] == [("FSJF", 1, 2)]  # the test's finding
    assert on["detections"][0]["time"] == pytest.approx(test["time"])
    assert on["max_stray"]["position"] < 0.5 * off["max_stray"]["position"]
    assert on["completed"] and on["final_load_error"]["position"] < 5e-3


def test_the_hedge_needs_the_active_test():
    from coopft_drake.scenario import ScenarioError, load_scenario

    with pytest.raises(ScenarioError) as e:
        load_scenario(overrides=["hedge: true", "active_isolation: false"])
    assert e.value.field == "hedge"


def test_the_supervisor_brakes_in_the_alarm_tick_once_it_has_its_votes():
    """joint_brake_commanded follows the fault_alarm input directly (no tick of delay) once the alarm has
    ``hedge_votes`` votes; then the next update starts the test at the voted joint."""
    from coopft_drake.supervisor import Supervisor

    sup = Supervisor(G, np.array([0.03, 0.02, 0.1]), 3.0, 0.05, "auto", active_isolation=True, hedge=True, hedge_votes=2)
    ctx = sup.CreateDefaultContext()
    for name, value in (("joint_position", Q0), ("joint_velocity", np.zeros(N)), ("wrist_wrench", np.zeros(N))):
        sup.GetInputPort(name).FixValue(ctx, value)
    sup.GetInputPort("joint_faults").FixValue(ctx, np.full(2 * N, np.nan))
    alarm = sup.GetInputPort("fault_alarm")
    brakes = sup.GetOutputPort("joint_brake_commanded")
    alarm.FixValue(ctx, [1.0, 4.0, 1.0])  # one vote: not yet
    assert np.all(brakes.Eval(ctx) == 0.0)
    alarm.FixValue(ctx, [1.0, 4.0, 2.0])
    assert np.all(brakes.Eval(ctx) == 1.0)
    ctx.SetTime(1.0)
    ctx.SetDiscreteState(sup.EvalUniquePeriodicDiscreteUpdate(ctx))  # the next tick
    state = sup.state(ctx)
    assert state.phase is Phase.TESTING and active_test.declared_joint(state.test) == 4
    assert [(tr.event, tr.joint) for tr in read_transitions(state.transitions)] == [(Event.ALARM, 4), (Event.BRAKE, 4)]


def test_hedge_votes_must_come_before_a_declaration():
    from coopft_drake.scenario import ScenarioError, load_scenario

    assert load_scenario(overrides=["hedge: true", "hedge_votes: 3"]).hedge_votes == 3
    with pytest.raises(ScenarioError) as e:
        load_scenario(overrides=["hedge: true", "hedge_votes: 4"])
    assert e.value.field == "hedge_votes" and "fdi.consecutive_after_fault) - 1 = 3" in str(e.value)
    with pytest.raises(ScenarioError, match=r"- 1 = 1"):  # a later declaration at d = 2 would come first
        load_scenario(overrides=["hedge: true", "hedge_votes: 2", "fdi: {consecutive_after_fault: 2}"])


def _lost_tracking(status, chain, ticks=60, velocity=None, params=PARAMS, offset=0.04):
    """A reconfigured law for the known faults ``status`` whose replanned path runs ``offset`` (4 cm:
    tracking lost) from where the load is, stepped against ``chain`` from 2.0 s until the supervisor leaves
    TESTING; (final state, ticks)."""
    from coopft_drake.control.trajectory import cubic_plan_from_state

    s = L.initial_state(N, [0.03, 0.02, 0.1])
    x = chain_kinematics(Q0, G).load_pose()
    plan = cubic_plan_from_state(x + [offset, 0.0, 0.0], np.zeros(3), x + [offset, 0.0, 0.0], 1.5, 1.9)
    status = np.asarray(status, dtype=float)
    s = dataclasses.replace(s, phase=Phase.RECONFIGURED, status=status, handled=(status != 0).astype(float), plan=plan)
    none = np.full(2 * N, np.nan)
    for k in range(ticks):
        v = np.zeros(N) if velocity is None or k > 0 else velocity
        s, out = L.step(s, L.SupervisorInputs(2.0 + 0.05 * k, none, chain.q, v, chain.wrist()), params)
        if k == 0 and s.phase is not Phase.TESTING:
            return s, 0
        chain.advance(out.joint_brake_commanded, out.controller_mode[1 + N :])
        if k > 0 and s.phase is not Phase.TESTING:
            return s, k
    raise AssertionError("the search did not end")


def test_lost_tracking_under_a_reconfigured_law_searches_for_a_second_free_joint():
    """After an FSJF of arm 1 joint 1 (passive law), a second free joint nobody declared (arm 2 joint 2)
    runs the load off its path: every brake grips and a test searches the joints of arm 2, the arm without
    a known fault; it finds the free joint (the supervisor's own declaration) and the law takes both."""
    status = [JointStatus.PASSIVE, 0, 0, 0, 0, 0]
    s, ticks = _lost_tracking(status, FakeChain(4, JointStatus.PASSIVE))
    assert _events(s) == [
        (Event.SEARCH, 3, StopReason.TRACKING_LOST),
        (Event.BRAKE, 3, None),
        (Event.TEST, 4, TestOutcome.FOUND),
        (Event.PASSIVE, 4, None),
    ]
    assert s.phase is Phase.RECONFIGURED and list(s.status) == [JointStatus.PASSIVE, 0, 0, 0, JointStatus.PASSIVE, 0]
    assert list(np.flatnonzero(np.isfinite(s.found))) == [4]  # published for the detector
    assert ticks == 12  # arm 2 joint 1 healthy (6 ticks), joint 2 free (6 ticks)
    np.testing.assert_array_equal(s.plan.coeffs[:, 1], 0.0)  # replanned from rest


def test_a_search_that_finds_no_fault_ends_in_the_safe_stop_for_lost_tracking():
    s, ticks = _lost_tracking([JointStatus.PASSIVE, 0, 0, 0, 0, 0], FakeChain(None, None))
    assert s.phase is Phase.STOPPED and ticks == 30  # arm 2's three joints, then arm 1's two healthy ones
    assert _events(s)[-2:] == [(Event.TEST, 3, TestOutcome.NO_FAULT), (Event.STOP, None, StopReason.TRACKING_LOST)]
    assert np.all(np.isnan(s.found)) and np.all(np.isnan(s.cancelled))


def test_lost_tracking_is_a_safe_stop_at_once_without_a_joint_to_test_or_without_active_isolation():
    # a lock on each arm and a free joint beside it: no joint has a healthy partner for a pair configuration
    nothing = np.array([JointStatus.LOCKED, JointStatus.PASSIVE, 0, JointStatus.LOCKED, JointStatus.PASSIVE, 0])
    assert active_test.search_start(nothing) is None and active_test.untestable_joints(nothing) == [2, 5]
    lonely = [JointStatus.LOCKED, 0, 0, JointStatus.PASSIVE, JointStatus.PASSIVE, 0]  # arm 2 joint 3 untestable
    s, ticks = _lost_tracking(lonely, FakeChain(None, None, locked=(0,)))
    assert _events(s)[-1] == (Event.STOP, None, StopReason.TRACKING_LOST_UNTESTABLE) and ticks == 12
    passive = dataclasses.replace(PARAMS, active_isolation=False)
    s, _ = _lost_tracking([JointStatus.PASSIVE, 0, 0, 0, 0, 0], FakeChain(4, JointStatus.PASSIVE), params=passive)
    assert s.phase is Phase.STOPPED and _events(s) == [(Event.STOP, None, StopReason.TRACKING_LOST)]


def test_a_search_starts_at_the_voted_joint_else_on_an_arm_without_a_known_fault():
    status = np.array([JointStatus.PASSIVE, 0, 0, 0, 0, 0], dtype=float)
    assert active_test.search_start(status) == 3
    assert active_test.search_start(status, alarm_joint=5) == 5
    assert active_test.search_start(status, alarm_joint=0) == 3  # a known fault is not searched again
    locked = np.array([0, 0, 0, JointStatus.LOCKED, 0, 0], dtype=float)
    assert active_test.search_start(locked) == 0  # arm 1 in its pair configurations (arm 2 holds a lock)


def test_the_speed_watchdog_waits_while_every_brake_grips():
    """A chain running away when tracking is lost: the search's first tick commands every brake (what a
    stop would), and the speed read in the tick after covers the interval the brakes gripped in, so the
    watchdog lets the test begin; a joint still too fast after a tick with joints released is a safe stop."""
    params = dataclasses.replace(PARAMS, velocity_limit=np.full(N, 6.0))
    fast = np.array([0.0, 0.0, 0.0, 0.0, 7.0, 0.0])
    s, ticks = _lost_tracking(
        [JointStatus.PASSIVE, 0, 0, 0, 0, 0], FakeChain(4, JointStatus.PASSIVE), velocity=fast, params=params
    )
    assert s.phase is Phase.RECONFIGURED and _events(s)[2] == (Event.TEST, 4, TestOutcome.FOUND)
    u = L.SupervisorInputs(3.0, np.full(2 * N, np.nan), Q0, fast, np.zeros(N))
    testing = L.step(
        L.initial_state(N, [0.03, 0.02, 0.1]),
        dataclasses.replace(u, joint_faults=np.where(np.arange(2 * N) == 1, 2.9, np.nan), v=np.zeros(N)),
        params,
    )[0]
    assert testing.phase is Phase.TESTING
    driving = L.step(testing, u, params)[0]  # the reading covers the STOP tick
    assert driving.phase is Phase.TESTING
    stopped = L.step(driving, dataclasses.replace(u, time=3.05), params)[0]  # joints were released: it acts
    assert (
        stopped.phase is Phase.STOPPED
        and StopReason(read_transitions(stopped.transitions)[-1].reason) is StopReason.SPEED_LIMIT
    )


def test_a_joint_over_its_speed_limit_under_a_reconfigured_law_starts_a_search_from_it():
    """Tracking still fine, a joint over its velocity limit under a reconfigured law (a second free joint
    swinging before any declaration): every brake grips and a search starts at the fastest joint
    (Event.SEARCH, reason SPEED_LIMIT); the free joint it finds is reconfigured for. With nothing to
    find, or without active isolation, the watchdog's safe stop."""
    params = dataclasses.replace(PARAMS, velocity_limit=np.full(N, 6.0))
    fast = np.array([0.0, 0.0, 0.0, 0.0, 7.0, 0.5])
    known = [JointStatus.PASSIVE, 0, 0, 0, 0, 0]
    s, _ = _lost_tracking(known, FakeChain(4, JointStatus.PASSIVE), velocity=fast, params=params, offset=0.0)
    events = _events(s)
    assert events[0] == (Event.SEARCH, 4, StopReason.SPEED_LIMIT)
    assert (Event.TEST, 4, TestOutcome.FOUND) in events and s.phase is Phase.RECONFIGURED
    assert s.status[4] == JointStatus.PASSIVE and np.isfinite(s.found[4])
    s, _ = _lost_tracking(known, FakeChain(None, None), velocity=fast, params=params, offset=0.0)
    assert s.phase is Phase.STOPPED and _events(s)[-1][::2] == (Event.STOP, StopReason.SPEED_LIMIT)
    assert L.fastest_joint(fast, params) == 4 and L.fastest_joint(fast, params, [0, 0, 0, 0, 1, 0]) is None
    assert L.fastest_joint(0.5 * fast, params) is None
    off = dataclasses.replace(params, active_isolation=False)
    s, ticks = _lost_tracking(known, FakeChain(4, JointStatus.PASSIVE), velocity=fast, params=off, offset=0.0)
    assert ticks == 0 and s.phase is Phase.STOPPED and [e[0] for e in _events(s)] == [Event.STOP]


@pytest.mark.parametrize(
    "declared, declared_kind, truth, kind",
    [
        (2, JointStatus.PASSIVE, 0, JointStatus.PASSIVE),  # re-isolated
        (1, JointStatus.PASSIVE, 1, JointStatus.LOCKED),  # kind corrected
        (5, JointStatus.PASSIVE, 3, JointStatus.LOCKED),  # both
    ],
)
def test_a_corrected_declaration_is_published_as_the_supervisors_own_and_the_declared_column_withdrawn(
    declared, declared_kind, truth, kind
):
    """The detector then masks the right arm and predicts with the MLP of the law that runs; a later
    declaration of a joint the test found healthy is acted on again."""
    s, _, ticks = run_test(declared, declared_kind, truth, kind)
    t_end = 1.05 + 0.05 * ticks
    col = lambda j, k: j + (N if k == JointStatus.LOCKED else 0)  # noqa: E731
    assert list(np.flatnonzero(np.isfinite(s.found))) == [col(truth, kind)] and s.found[col(truth, kind)] == pytest.approx(
        t_end
    )
    assert list(np.flatnonzero(np.isfinite(s.cancelled))) == [col(declared, declared_kind)]
    assert s.handled[truth] == 1.0 and s.handled[declared] == (1.0 if truth == declared else 0.0)


def test_a_confirmed_declaration_publishes_nothing_more():
    s, _, _ = run_test(2, JointStatus.PASSIVE, 2, JointStatus.PASSIVE)
    assert np.all(np.isnan(s.found)) and np.all(np.isnan(s.cancelled))


def test_a_search_also_tests_the_arm_with_a_known_fault():
    """A second free joint on the arm of the first (FSJF arm 1 joint 1 known, arm 1 joint 2 free): the
    detector masks that arm, so only the search can find it, after arm 2's healthy joints."""
    status = [JointStatus.PASSIVE, 0, 0, 0, 0, 0]
    assert active_test.test_order(3, np.asarray(status, dtype=float), every_arm=True) == [3, 4, 5, 1, 2]
    assert active_test.test_order(3, np.asarray(status, dtype=float)) == [3, 4, 5]
    s, ticks = _lost_tracking(status, FakeChain(1, JointStatus.PASSIVE))
    assert _events(s)[-2:] == [(Event.TEST, 1, TestOutcome.FOUND), (Event.PASSIVE, 1, None)]
    assert ticks == 4 * 6 and list(s.status) == [JointStatus.PASSIVE, JointStatus.PASSIVE, 0, 0, 0, 0]


def test_a_search_withdraws_the_other_kind_the_detector_declared_for_the_found_joint_meanwhile():
    """The detector declares FSJF arm 2 joint 2 while a search runs, and the search finds that joint
    locked: the FSJF column is withdrawn (the supervisor published the LJF)."""
    from coopft_drake.control.trajectory import cubic_plan_from_state

    status = np.array([JointStatus.PASSIVE, 0, 0, 0, 0, 0], dtype=float)
    chain = FakeChain(4, JointStatus.LOCKED)
    x = chain_kinematics(Q0, G).load_pose()
    plan = cubic_plan_from_state(x + [0.04, 0.0, 0.0], np.zeros(3), x + [0.04, 0.0, 0.0], 1.5, 1.9)
    s = dataclasses.replace(
        L.initial_state(N, [0.03, 0.02, 0.1]), phase=Phase.RECONFIGURED, status=status, handled=(status != 0) * 1.0, plan=plan
    )
    for k in range(40):
        faults = np.full(2 * N, np.nan)
        if k >= 2:
            faults[4] = 2.1  # FSJF arm 2 joint 2, declared during the search
        s, out = L.step(s, L.SupervisorInputs(2.0 + 0.05 * k, faults, chain.q, np.zeros(N), chain.wrist()), PARAMS)
        chain.advance(out.joint_brake_commanded, out.controller_mode[1 + N :])
        if k > 0 and s.phase is not Phase.TESTING:
            break
    assert s.status[4] == JointStatus.LOCKED and np.isfinite(s.found[N + 4])
    assert np.isfinite(s.cancelled[4]) and np.isnan(np.delete(s.cancelled, 4)).all()


def test_a_search_that_cannot_reach_every_joint_says_so_when_it_stops():
    """After an LJF of arm 1 joint 1 and FSJFs of arm 2 joints 1 and 2, arm 2 joint 3 has no partner for a
    pair configuration: the search covers arm 1's other joints, finds them healthy, and the safe stop
    names the joints it could not reach."""
    status = [JointStatus.LOCKED, 0, 0, JointStatus.PASSIVE, JointStatus.PASSIVE, 0]
    s, ticks = _lost_tracking(status, FakeChain(None, None, locked=(0,)))
    assert _events(s)[0] == (Event.SEARCH, 1, StopReason.TRACKING_LOST)
    assert s.phase is Phase.STOPPED and _events(s)[-1] == (Event.STOP, None, StopReason.TRACKING_LOST_UNTESTABLE)
    assert ticks == 12


def test_behind_a_known_lock_a_pair_configuration_tests_the_other_arm():
    """After an LJF of arm 1 joint 1 no single-joint configuration of arm 2 moves; releasing a second
    joint of arm 2 gives the chain its free motion back. A second free joint (arm 2 joint 2) is found by
    the search, and a declared second lock (arm 2 joint 2) is confirmed by its still pair configuration."""
    status = np.array([JointStatus.LOCKED, 0, 0, 0, 0, 0], dtype=float)
    assert not active_test._single_testable(4, status) and active_test.pair_configuration(4, status)
    assert active_test.testable(4, status) and active_test.untestable_joints(status) == []
    assert not active_test.pair_configuration(
        4, np.array([JointStatus.LOCKED, 0, 0, JointStatus.PASSIVE, 0, JointStatus.PASSIVE])
    )
    s, ticks = _lost_tracking(status, FakeChain(4, JointStatus.PASSIVE, locked=(0,)))
    assert _events(s)[-2:] == [(Event.TEST, 4, TestOutcome.FOUND), (Event.PASSIVE, 4, None)]
    assert list(s.status) == [JointStatus.LOCKED, 0, 0, 0, JointStatus.PASSIVE, 0] and ticks == 12
    known = dataclasses.replace(L.initial_state(N, [0.03, 0.02, 0.1]), phase=Phase.RECONFIGURED, status=status)
    known = dataclasses.replace(known, handled=(status != 0) * 1.0)
    s, _, ticks = run_test(4, JointStatus.LOCKED, 4, JointStatus.LOCKED, state=known, locked=(0,))
    assert _events(s) == [(Event.BRAKE, 4, None), (Event.TEST, 4, TestOutcome.CONFIRMED), (Event.LOCKED, 4, None)]
    assert ticks == 3 and s.status[4] == JointStatus.LOCKED
    # a healthy joint declared there is cleared: it and its arm's other joints move in their pair configurations
    s, _, ticks = run_test(4, JointStatus.PASSIVE, state=known, locked=(0,))
    assert _events(s)[-2:] == [(Event.TEST, 4, TestOutcome.NO_FAULT), (Event.CANCEL, 4, None)] and ticks == 18


def test_in_a_pair_configuration_a_declared_joint_keeps_its_kind_when_its_pulse_does_nothing():
    """A declared LJF behind a known lock whose pair configuration still moves (the chain's compliance,
    here a free joint standing in for it): the test confirms the lock instead of turning it into an FSJF.
    (The price, a known limitation: a free joint declared as locked there is confirmed as locked too.)"""
    status = np.array([JointStatus.LOCKED, 0, 0, 0, 0, 0], dtype=float)
    known = dataclasses.replace(L.initial_state(N, [0.03, 0.02, 0.1]), phase=Phase.RECONFIGURED, status=status)
    known = dataclasses.replace(known, handled=(status != 0) * 1.0)
    s, _, ticks = run_test(4, JointStatus.LOCKED, 4, JointStatus.PASSIVE, state=known, locked=(0,))
    assert _events(s) == [(Event.BRAKE, 4, None), (Event.TEST, 4, TestOutcome.CONFIRMED), (Event.LOCKED, 4, None)]
    assert ticks == 6


def test_a_declared_free_joint_whose_pair_configuration_is_still_is_tried_with_the_other_partner():
    """Behind a known lock (arm 1 joint 1), an FSJF declared at arm 2 joint 2 while its first partner is
    locked and undeclared: that pair configuration is still, the other partner's moves, and the pulse
    does nothing: the FSJF is confirmed (it was taken for a lock before). A real lock at the declared
    joint keeps both still and is found locked; the retry costs one drive (3 ticks)."""
    status = np.array([JointStatus.LOCKED, 0, 0, 0, 0, 0], dtype=float)
    known = dataclasses.replace(L.initial_state(N, [0.03, 0.02, 0.1]), phase=Phase.RECONFIGURED, status=status)
    known = dataclasses.replace(known, handled=(status != 0) * 1.0)
    p = active_test.choose_partner(Q0, 4, status, G)
    assert p >= 0 and active_test.choose_partner(Q0, 4, status, G, p) not in (-1, p)
    s, _, ticks = run_test(4, JointStatus.PASSIVE, 4, JointStatus.PASSIVE, state=known, locked=(0, p))
    assert _events(s) == [(Event.BRAKE, 4, None), (Event.TEST, 4, TestOutcome.CONFIRMED), (Event.PASSIVE, 4, None)]
    assert ticks == 3 + 6
    s, _, ticks = run_test(4, JointStatus.PASSIVE, 4, JointStatus.LOCKED, state=known, locked=(0,))
    assert _events(s)[1] == (Event.TEST, 4, TestOutcome.KIND_CORRECTED) and s.status[4] == JointStatus.LOCKED
    assert ticks == 3 + 3


def test_a_pair_retry_that_finds_no_partner_keeps_the_still_one(monkeypatch):
    """If the other partner gives no motion by the time the retry starts, the still pair configuration
    stands: the declared joint is taken for locked, as without the retry (it is not skipped)."""
    status = np.array([JointStatus.LOCKED, 0, 0, 0, 0, 0], dtype=float)
    known = dataclasses.replace(L.initial_state(N, [0.03, 0.02, 0.1]), phase=Phase.RECONFIGURED, status=status)
    known = dataclasses.replace(known, handled=(status != 0) * 1.0)
    p = active_test.choose_partner(Q0, 4, status, G)
    answers = iter([p, active_test.choose_partner(Q0, 4, status, G, p), -1])
    monkeypatch.setattr(active_test, "choose_partner", lambda *args: next(answers))
    s, _, ticks = run_test(4, JointStatus.PASSIVE, 4, JointStatus.PASSIVE, state=known, locked=(0, p))
    assert _events(s)[1] == (Event.TEST, 4, TestOutcome.KIND_CORRECTED) and ticks == 3 + 1


def test_a_pair_configuration_without_a_partner_that_moves_the_joint_tells_nothing(monkeypatch):
    """When no partner gives the tested joint a free motion, the joint is not judged (no single-joint
    configuration stands in for it: its still chain would read as a lock): the test goes on."""
    monkeypatch.setattr(active_test, "choose_partner", lambda *args: -1)
    status = np.array([JointStatus.LOCKED, 0, 0, 0, 0, 0], dtype=float)
    known = dataclasses.replace(L.initial_state(N, [0.03, 0.02, 0.1]), phase=Phase.RECONFIGURED, status=status)
    known = dataclasses.replace(known, handled=(status != 0) * 1.0)
    s, _, _ = run_test(4, JointStatus.PASSIVE, state=known, locked=(0,))
    assert _events(s)[-2:] == [(Event.TEST, 4, TestOutcome.NO_FAULT), (Event.CANCEL, 4, None)]
