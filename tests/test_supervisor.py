"""Supervisor (issue 6): switching, brakes, several faults, safe stops; the controller's brake phase."""

import dataclasses

import numpy as np
import pytest

from coopft_drake.control.modes import JointStatus, Phase, controller_mode, encode_mode
from coopft_drake.control.trajectory import decode_plan
from coopft_drake.kinematics.planar import cooperative_inverse_kinematics
from coopft_drake.plant.cooperative import default_geometry
from coopft_drake.scenario import PlantConfig, Scenario
from coopft_drake.supervisor import Supervisor, checks
from coopft_drake.supervisor import logic as L
from coopft_drake.supervisor.records import Event, StopReason, Strategy, TestOutcome, TransitionRow, decode_transitions

G = default_geometry(PlantConfig())
Q0 = cooperative_inverse_kinematics(np.zeros(3), G)


def test_reconfiguration_problem_codes(monkeypatch):
    status = np.zeros(6)
    assert checks.reconfiguration_problem(Q0, status, G) is None
    status[[0, 3]] = JointStatus.PASSIVE
    assert checks.reconfiguration_problem(Q0, status, G) is None
    status[[1, 4]] = JointStatus.PASSIVE  # n_a = 2 < k = 3
    assert checks.reconfiguration_problem(Q0, status, G) is StopReason.TOO_FEW_ACTUATED
    status = np.zeros(6)
    status[[0, 1]] = JointStatus.LOCKED
    assert checks.reconfiguration_problem(Q0, status, G) is StopReason.TWO_LOCKED_ON_ONE_ARM
    status = np.zeros(6)
    status[2] = JointStatus.PASSIVE
    monkeypatch.setattr(checks, "Q_MIN_CONDITION", 1.0)  # every Q counts as ill-conditioned
    assert checks.reconfiguration_problem(Q0, status, G) is StopReason.Q_ILL_CONDITIONED


def _supervisor(strategy="current_velocity"):
    sup = Supervisor(G, np.array([0.03, 0.02, 0.1]), 3.0, 0.05, strategy)
    ctx = sup.CreateDefaultContext()
    sup.GetInputPort("joint_position").FixValue(ctx, Q0)
    sup.GetInputPort("joint_velocity").FixValue(ctx, np.zeros(6))
    return sup, ctx


def _tick(sup, ctx, t):
    ctx.SetTime(t)
    ctx.SetDiscreteState(sup.EvalUniquePeriodicDiscreteUpdate(ctx))


def _declare(sup, ctx, times):
    faults = np.full(12, np.nan)
    for k, t in times.items():
        faults[k] = t
    sup.GetInputPort("joint_faults").FixValue(ctx, faults)


def test_faults_are_taken_one_at_a_time_and_extend_the_joint_status():
    sup, ctx = _supervisor()
    _declare(sup, ctx, {0: 1.0, 6 + 4: 1.05})  # FSJF arm 1 joint 1, LJF arm 2 joint 2
    _tick(sup, ctx, 1.1)
    mode = controller_mode(sup.GetOutputPort("controller_mode").Eval(ctx))
    assert mode.phase == Phase.RECONFIGURED and list(mode.status) == [JointStatus.PASSIVE, 0, 0, 0, 0, 0]
    _tick(sup, ctx, 1.15)
    mode = controller_mode(sup.GetOutputPort("controller_mode").Eval(ctx))
    assert list(mode.status) == [JointStatus.PASSIVE, 0, 0, 0, JointStatus.LOCKED, 0]
    events = decode_transitions(sup.GetOutputPort("transitions").Eval(ctx))
    assert [(e["event"], e["joint"]) for e in events] == [("passive", 0), ("locked", 4)]
    assert decode_plan(sup.GetOutputPort("replan").Eval(ctx)) is not None


def test_fewer_actuated_joints_than_load_dofs_is_a_safe_brake_stop():
    sup, ctx = _supervisor()
    declared = {0: 1.0, 1: 1.0, 3: 1.0, 4: 1.0}  # four free-swinging joints: n_a = 2 < 3
    _declare(sup, ctx, declared)
    for k in range(4):
        _tick(sup, ctx, 1.1 + 0.05 * k)
    mode = controller_mode(sup.GetOutputPort("controller_mode").Eval(ctx))
    assert mode.phase == Phase.STOPPED
    assert np.all(sup.GetOutputPort("joint_brake_commanded").Eval(ctx) == 1.0)
    events = decode_transitions(sup.GetOutputPort("transitions").Eval(ctx))
    assert events[-1]["event"] == "stopped" and events[-1]["reason"] == StopReason.TOO_FEW_ACTUATED.label
    _tick(sup, ctx, 2.0)  # stays stopped
    assert controller_mode(sup.GetOutputPort("controller_mode").Eval(ctx)).phase == Phase.STOPPED


def test_brake_strategy_brakes_then_releases_with_a_replan_from_rest():
    sup, ctx = _supervisor("brake")
    _declare(sup, ctx, {2: 1.0})
    _tick(sup, ctx, 1.05)
    assert controller_mode(sup.GetOutputPort("controller_mode").Eval(ctx)).phase == Phase.BRAKING
    assert np.all(sup.GetOutputPort("joint_brake_commanded").Eval(ctx) == 1.0)
    _tick(sup, ctx, 1.05 + L.BRAKE_HOLD)
    assert controller_mode(sup.GetOutputPort("controller_mode").Eval(ctx)).phase == Phase.RECONFIGURED
    assert np.all(sup.GetOutputPort("joint_brake_commanded").Eval(ctx) == 0.0)
    plan = decode_plan(sup.GetOutputPort("replan").Eval(ctx))
    assert plan is not None and abs(plan.t0 - (1.05 + L.BRAKE_HOLD)) < 1e-12
    assert [e["event"] for e in decode_transitions(sup.GetOutputPort("transitions").Eval(ctx))] == [
        "passive",
        "brake",
        "release",
    ]


def test_lost_tracking_under_the_reconfigured_law_is_a_safe_stop():
    sup, ctx = _supervisor()
    _declare(sup, ctx, {2: 1.0})
    _tick(sup, ctx, 1.05)
    _tick(sup, ctx, 1.1)
    assert controller_mode(sup.GetOutputPort("controller_mode").Eval(ctx)).phase == Phase.RECONFIGURED
    far = cooperative_inverse_kinematics(np.array([0.04, 0.0, 0.0]), G)  # 4 cm off the replanned path
    sup.GetInputPort("joint_position").FixValue(ctx, far)
    _tick(sup, ctx, 1.15)
    events = decode_transitions(sup.GetOutputPort("transitions").Eval(ctx))
    assert events[-1]["event"] == "stopped" and events[-1]["reason"] == StopReason.TRACKING_LOST.label


def test_controller_commands_nothing_and_freezes_its_integral_while_the_brakes_hold():
    from coopft_drake.simulation.diagram import make_hybrid_controller, make_station

    sc = Scenario()
    cp = make_station(sc).cooperative
    ctl = make_hybrid_controller(sc, cp)
    ctx = ctl.CreateDefaultContext()
    for name, value in (("joint_position", Q0), ("joint_velocity", np.zeros(6)), ("wrist_wrench", np.ones(6))):
        ctl.GetInputPort(name).FixValue(ctx, value)
    ctl.GetInputPort("load_desired").FixValue(ctx, np.zeros(9))
    ctx.get_mutable_discrete_state(1).SetFromVector(np.full(6, 0.5))  # the squeeze integral z
    for phase, zero in ((Phase.BRAKING, True), (Phase.STOPPED, True), (Phase.RECONFIGURED, False)):
        ctl.GetInputPort("controller_mode").FixValue(ctx, encode_mode(phase, [JointStatus.PASSIVE, 0, 0, 0, 0, 0]))
        state = ctl.EvalUniquePeriodicDiscreteUpdate(ctx)
        tau, z = state.get_vector(0).value(), state.get_vector(1).value()
        assert np.all(np.isfinite(tau))
        if zero:
            assert np.all(tau == 0.0) and np.all(z == 0.5)
        else:
            assert np.any(tau != 0.0) and tau[0] == 0.0  # the passive joint gets no torque


@pytest.mark.parametrize("value", [0, 3, 1.5, True])
def test_max_joint_faults_is_checked(value):
    from coopft_drake.scenario import ScenarioError, load_scenario

    with pytest.raises(ScenarioError, match="fdi.max_joint_faults"):
        load_scenario(overrides=[f"fdi: {{max_joint_faults: {str(value).lower()}}}"])


@pytest.mark.parametrize("arms, joint", [(3, 1), (3, 5)])
def test_passive_joint_law_for_three_arms_reaches_the_goal(arms, joint):
    """m = 3 (eq 22, odd m): switched to the passive-joint law at the FSJF onset (no neural model ships
    for 3 arms, so the switch is commanded through the controller's controller_mode input)."""
    from pydrake.systems.analysis import Simulator

    from coopft_drake.kinematics.planar import chain_kinematics, pose_difference
    from coopft_drake.scenario import load_scenario
    from coopft_drake.simulation.diagram import build_diagram, nominal_plan

    sc = load_scenario(
        overrides=[
            f"plant: {{arms: {arms}}}",
            "fdi: {detector: none}",
            f"faults: [{{kind: FSJF, arm: {joint // 3 + 1}, joint: {joint % 3 + 1}, onset: 1.0}}]",
        ]
    )
    built = build_diagram(sc)
    sim = Simulator(built.diagram)
    ctx = sim.get_mutable_context()
    ctl = built.diagram.GetSubsystemByName("controller")
    ctl_ctx = ctl.GetMyMutableContextFromRoot(ctx)
    ctl.GetInputPort("controller_mode").FixValue(ctl_ctx, encode_mode(Phase.NORMAL, np.zeros(3 * arms)))
    sim.Initialize()
    sim.AdvanceTo(1.0)
    status = np.zeros(3 * arms)
    status[joint] = JointStatus.PASSIVE
    ctl.GetInputPort("controller_mode").FixValue(ctl_ctx, encode_mode(Phase.RECONFIGURED, status))
    sim.AdvanceTo(4.0)
    plant = built.cooperative.plant
    x = plant.get_state_output_port().Eval(plant.GetMyContextFromRoot(ctx))
    q = built.cooperative.stacked_positions(x[: plant.num_positions()])
    err = pose_difference(chain_kinematics(q, built.cooperative.geometry).load_pose(), nominal_plan(sc).goal)
    assert np.all(np.isfinite(x)) and np.linalg.norm(err[:2]) < 5e-3 and abs(err[2]) < 0.02


def _swapped_model(tmp_path):
    """The shipped model with the RBFN outputs of arm 1 joints 1 and 3 swapped (FSJF and LJF): an FDI that
    isolates a fault of joint 1 as joint 3 and vice versa, to exercise what follows a misisolation."""
    from coopft_drake.fdi.neural import default_model_path, load_model, save_model

    m = load_model(default_model_path(2), 2)
    for a, b in ((0, 2), (6, 8)):
        m.rbfn.W[:, [a, b]] = m.rbfn.W[:, [b, a]]
    path = tmp_path / "swapped_m2.npz"
    save_model(path, m)
    return path


def test_misisolated_fsjf_run_ends_in_a_logged_safe_stop(caplog, tmp_path):
    """The Fig 3 case (FSJF arm 1 joint 1) with an FDI that names joint 3: the passive law for the wrong
    joint loses the load, the supervisor brakes everything, the run completes and says why."""
    from coopft_drake.scenario import default_scenario
    from coopft_drake.simulation.run import simulate

    sc = default_scenario()
    sc.fdi.model = str(_swapped_model(tmp_path))
    sc.active_isolation = False  # (an active test would correct the joint: tests/test_active_isolation.py)
    with caplog.at_level("WARNING", logger="coopft_drake"):
        r = simulate(sc, progress=False)
    s = r.summary
    assert (s["detections"][0]["arm"], s["detections"][0]["joint"]) == (1, 3)
    assert s["completed"] and not s["diverged"] and not s["isolated_correctly"]
    assert s["safe_stop"] is not None and s["safe_stop"]["reason"] == StopReason.TRACKING_LOST.label
    assert "safe stop" in caplog.text
    t, v = r.log["true_time"], r.log["v_true"]
    # every joint held by its brake (a near-rigid SAP actuator: it creeps by torque / BRAKE_KD) once the
    # chain's motion at the stop has died out
    assert np.abs(v[t > s["safe_stop"]["time"] + 0.2]).max() < 2e-5


def test_active_test_sequence_through_the_leaf_system():
    """The LeafSystem keeps the test's state in its context: STOP, then C_k for the declared joint (arm 2
    braked except joint 2, arm 1 free) with the drive on arm 1; a chain that does not move is a locked
    joint (the test's whole logic: tests/test_active_isolation.py)."""
    sup = Supervisor(G, np.array([0.03, 0.02, 0.1]), 3.0, 0.05, "auto", active_isolation=True)
    ctx = sup.CreateDefaultContext()
    sup.GetInputPort("joint_position").FixValue(ctx, Q0)
    sup.GetInputPort("joint_velocity").FixValue(ctx, np.zeros(6))
    sup.GetInputPort("wrist_wrench").FixValue(ctx, np.zeros(6))
    _declare(sup, ctx, {4: 1.0})  # FSJF arm 2 joint 2
    _tick(sup, ctx, 1.05)
    mode = controller_mode(sup.GetOutputPort("controller_mode").Eval(ctx))
    assert mode.phase == Phase.TESTING and np.all(mode.test_torque == 0.0)
    assert np.all(sup.GetOutputPort("joint_brake_commanded").Eval(ctx) == 1.0)  # first every joint stops
    _tick(sup, ctx, 1.10)
    assert list(sup.GetOutputPort("joint_brake_commanded").Eval(ctx)) == [0, 0, 0, 1, 0, 1]
    mode = controller_mode(sup.GetOutputPort("controller_mode").Eval(ctx))
    assert np.any(mode.test_torque[:3] != 0.0) and np.all(mode.test_torque[3:] == 0.0)  # the drive, arm 1
    _tick(sup, ctx, 1.15)  # baseline
    np.testing.assert_array_equal(sup.state(ctx).test_q, Q0)
    _tick(sup, ctx, 1.20)  # nothing moved: joint 2 of arm 2 or a joint of arm 1 is locked; the cross-check
    assert sup.state(ctx).phase is Phase.TESTING
    assert list(sup.GetOutputPort("joint_brake_commanded").Eval(ctx)) == [1, 1, 1, 1, 1, 1]
    for k in range(8):  # C_3 (arm 2) still too: arm 1's C_0 and C_1, still as well
        _tick(sup, ctx, 1.25 + 0.05 * k)
        assert sup.state(ctx).phase is Phase.TESTING
    _tick(sup, ctx, 1.65)  # no drive ever moved: the first still joint is the lock (the fixed inputs never move)
    mode = controller_mode(sup.GetOutputPort("controller_mode").Eval(ctx))
    assert mode.phase == Phase.RECONFIGURED and list(mode.status) == [0, 0, 0, 0, JointStatus.LOCKED, 0]
    events = decode_transitions(sup.GetOutputPort("transitions").Eval(ctx))
    assert [(e["event"], e["joint"], e["reason"]) for e in events] == [
        ("brake", 4, None),
        ("test", 4, "kind corrected"),
        ("locked", 4, None),
    ]
    _tick(sup, ctx, 1.70)  # the FDI's own declaration is not taken again
    assert len(decode_transitions(sup.GetOutputPort("transitions").Eval(ctx))) == 3


def test_active_isolation_repairs_a_misisolated_run(tmp_path):
    """The same misisolating FDI with active_isolation: the test finds joint 1 and the load reaches its goal."""
    from coopft_drake.scenario import default_scenario
    from coopft_drake.simulation.run import simulate

    sc = default_scenario()
    sc.fdi.model = str(_swapped_model(tmp_path))
    sc.active_isolation = False  # (an active test would correct the joint: tests/test_active_isolation.py)
    sc.active_isolation = True
    s = simulate(sc, progress=False).summary
    assert (s["detections"][0]["arm"], s["detections"][0]["joint"]) == (1, 3)
    test = next(r for r in s["reconfigurations"] if r["event"] == "test")
    assert test["outcome"] == "re-isolated" and test["joint_found"] == "arm 1 joint 1"
    assert s["safe_stop"] is None and not s["diverged"]
    assert s["final_load_error"]["position"] < 5e-3 and s["final_load_error"]["orientation"] < 0.02


# --- the pure step function, without a Drake context ---

PARAMS = L.SupervisorParams(G, nominal_end=3.0, strategy="current_velocity")


def _inputs(t, declared=None, q=Q0):
    faults = np.full(12, np.nan)
    for k, tk in (declared or {}).items():
        faults[k] = tk
    return L.SupervisorInputs(time=t, joint_faults=faults, q=q, v=np.zeros(6))


def _rows(state):
    return [TransitionRow(state.transitions[5 * k : 5 * k + 5]) for k in range(state.transition_count)]


def test_step_without_declarations_changes_nothing():
    s0 = L.initial_state(6, [0.03, 0.02, 0.1])
    s1, out = L.step(s0, _inputs(0.5), PARAMS)
    assert s1 is s0 and controller_mode(out.controller_mode).phase == Phase.NORMAL
    assert decode_plan(out.replan) is None and not out.joint_brake_commanded.any()


def test_step_fsjf_declaration_switches_to_the_passive_law_and_records_the_transition():
    s0 = L.initial_state(6, [0.03, 0.02, 0.1])
    s1, out = L.step(s0, _inputs(1.05, {2: 1.0}), PARAMS)
    assert s1.phase is Phase.RECONFIGURED and list(s1.status) == [0, 0, JointStatus.PASSIVE, 0, 0, 0]
    assert s1.handled[2] == 1.0 and s1.plan is not None and s1.plan.t0 == 1.05
    (row,) = _rows(s1)
    assert (row.time, Event(row.event), row.joint, Strategy(row.strategy), row.reason) == (
        1.05,
        Event.PASSIVE,
        2,
        Strategy.CURRENT_VELOCITY,
        0,
    )
    assert controller_mode(out.controller_mode).status_2 == JointStatus.PASSIVE
    assert decode_plan(out.replan).t0 == 1.05
    assert s0.phase is Phase.NORMAL and s0.transition_count == 0  # the input state is untouched
    s2, _ = L.step(s1, _inputs(1.1, {2: 1.0}), PARAMS)  # the same declaration is not taken again
    assert s2.transition_count == 1 and s2.phase is Phase.RECONFIGURED


def test_step_stops_when_fewer_actuated_joints_than_load_dofs_remain():
    s = L.initial_state(6, [0.03, 0.02, 0.1])
    declared = {0: 1.0, 1: 1.0, 3: 1.0, 4: 1.0}  # four free-swinging joints: n_a = 2 < k = 3
    for k in range(4):
        s, out = L.step(s, _inputs(1.1 + 0.05 * k, declared), PARAMS)
    assert s.phase is Phase.STOPPED and np.all(out.joint_brake_commanded == 1.0)
    last = _rows(s)[-1]
    assert Event(last.event) is Event.STOP and StopReason(last.reason) is StopReason.TOO_FEW_ACTUATED
    assert decode_transitions(out.transitions)[-1]["reason"] == StopReason.TOO_FEW_ACTUATED.label
    assert L.step(s, _inputs(2.0, declared), PARAMS)[0] is s  # stopped for good


def test_step_link_fault_is_a_safe_stop_in_any_phase():
    s0 = L.initial_state(6, [0.03, 0.02, 0.1])
    for s in (s0, L.step(s0, _inputs(1.05, {2: 1.0}), PARAMS)[0]):
        u = L.SupervisorInputs(1.2, np.full(12, np.nan), Q0, np.zeros(6), link_fault=True)
        stopped, out = L.step(s, u, PARAMS)
        assert stopped.phase is Phase.STOPPED and np.all(out.joint_brake_commanded == 1.0)
        assert StopReason(_rows(stopped)[-1].reason) is StopReason.LINK_FAULT
        assert list(stopped.status) == list(s.status)


def test_step_brake_strategy_holds_then_releases():
    params = L.SupervisorParams(G, nominal_end=3.0, strategy="brake")
    s, out = L.step(L.initial_state(6, [0.03, 0.02, 0.1]), _inputs(1.05, {2: 1.0}), params)
    assert s.phase is Phase.BRAKING and s.release_time == 1.05 + L.BRAKE_HOLD and np.all(out.joint_brake_commanded == 1)
    assert L.step(s, _inputs(1.1, {2: 1.0}), params)[0] is s  # still holding
    s, out = L.step(s, _inputs(1.05 + L.BRAKE_HOLD, {2: 1.0}), params)
    assert s.phase is Phase.RECONFIGURED and np.isnan(s.release_time) and not out.joint_brake_commanded.any()
    assert [Event(r.event) for r in _rows(s)] == [Event.PASSIVE, Event.BRAKE, Event.RELEASE]
    np.testing.assert_array_equal(s.plan.coeffs[:, 1], 0.0)  # replanned from rest


def test_state_round_trips_through_the_context():
    sup = Supervisor(G, np.array([0.03, 0.02, 0.1]), 3.0, 0.05, "current_velocity")
    ctx = sup.CreateDefaultContext()
    s, _ = L.step(sup.state(ctx), _inputs(1.05, {2: 1.0}), sup.params)
    sup.write_state(s, ctx.get_mutable_discrete_state())
    back = sup.state(ctx)
    assert back.phase is s.phase and back.transition_count == s.transition_count
    np.testing.assert_array_equal(back.plan.coeffs, s.plan.coeffs)
    np.testing.assert_array_equal(back.transitions, s.transitions)
    assert TestOutcome(0) is TestOutcome.CONFIRMED


def test_set_run_writes_the_goal_and_the_plan_end_into_the_context():
    """A reused supervisor gets each run's goal and nominal end from set_run; a fresh context the
    constructor's."""
    sup = Supervisor(G, np.array([0.03, 0.02, 0.1]), 3.0, 0.05, "auto")
    ctx = sup.CreateDefaultContext()
    assert sup.run_params(ctx) == sup.params
    sup.set_run(ctx, np.array([0.01, -0.02, 0.05]), 4.5)
    assert sup.run_params(ctx).nominal_end == 4.5 and sup.params.nominal_end == 3.0
    np.testing.assert_array_equal(sup.state(ctx).goal, [0.01, -0.02, 0.05])
    assert sup.state(ctx).phase == Phase.NORMAL and np.isnan(sup.state(ctx).transitions).all()
    fresh = sup.CreateDefaultContext()
    assert sup.run_params(fresh).nominal_end == 3.0


def test_step_a_joint_faster_than_its_velocity_limit_is_a_safe_stop_whatever_was_declared():
    """Two free joints no detector declared run the chain away: a measured speed above a joint's velocity
    limit, the measured chain closed, brakes everything (StopReason.SPEED_LIMIT), in the fault-free phase
    and after a switch; below the limit, with the measured chain open, and with strategy none (never
    act), nothing happens."""
    params = L.SupervisorParams(G, nominal_end=3.0, strategy="current_velocity", velocity_limit=np.full(6, 6.0))
    s0 = L.initial_state(6, [0.03, 0.02, 0.1])
    fast = np.array([0.0, 0.0, 0.0, 0.0, -6.5, 0.0])
    switched = L.step(s0, _inputs(1.05, {2: 1.0}), params)[0]
    for s, declared in ((s0, {}), (switched, {2: 1.0})):
        stopped, out = L.step(s, L.SupervisorInputs(1.2, _inputs(1.2, declared).joint_faults, Q0, fast), params)
        assert stopped.phase is Phase.STOPPED and np.all(out.joint_brake_commanded == 1.0)
        assert StopReason(_rows(stopped)[-1].reason) is StopReason.SPEED_LIMIT
    slow = L.SupervisorInputs(1.2, np.full(12, np.nan), Q0, 0.9 * fast)
    assert L.step(s0, slow, params)[0] is s0
    # a position sensor's step opens the measured chain and looks fast to the velocity filter: not a runaway
    torn = L.SupervisorInputs(1.2, np.full(12, np.nan), Q0 + np.array([0.3, 0, 0, 0, 0, 0]), fast)
    assert L.step(s0, torn, params)[0] is s0
    never = L.SupervisorParams(G, nominal_end=3.0, strategy="none", velocity_limit=np.full(6, 6.0))
    assert L.step(s0, L.SupervisorInputs(1.2, np.full(12, np.nan), Q0, fast), never)[0] is s0


def test_the_leaf_systems_quiet_tick_still_watches_the_speed():
    """A NORMAL tick with nothing declared skips the step function, but not the speed check."""
    sup = Supervisor(G, np.array([0.03, 0.02, 0.1]), 3.0, 0.05, "auto", velocity_limit=np.full(6, 6.0))
    ctx = sup.CreateDefaultContext()
    sup.GetInputPort("joint_position").FixValue(ctx, Q0)
    sup.GetInputPort("wrist_wrench").FixValue(ctx, np.zeros(6))
    sup.GetInputPort("joint_velocity").FixValue(ctx, np.zeros(6))
    _declare(sup, ctx, {})
    _tick(sup, ctx, 1.0)
    assert controller_mode(sup.GetOutputPort("controller_mode").Eval(ctx)).phase == Phase.NORMAL
    sup.GetInputPort("joint_velocity").FixValue(ctx, np.array([7.0, 0, 0, 0, 0, 0]))
    _tick(sup, ctx, 1.05)
    assert controller_mode(sup.GetOutputPort("controller_mode").Eval(ctx)).phase == Phase.STOPPED
    events = decode_transitions(sup.GetOutputPort("transitions").Eval(ctx))
    assert events[-1]["event"] == "stopped" and events[-1]["reason"] == StopReason.SPEED_LIMIT.label


def test_the_speed_watchdog_stops_a_test_and_yields_to_a_link_fault():
    """Over the limit during an active test the chain is stopped too, once the speed read covers an
    interval in which not every brake was commanded (the test's first STOP is what a stop would command);
    a link fault in the same tick is the reason recorded (the tick's own decision comes first)."""
    params = L.SupervisorParams(G, nominal_end=3.0, strategy="auto", active_isolation=True, velocity_limit=np.full(6, 6.0))
    s0 = L.initial_state(6, [0.03, 0.02, 0.1])
    testing = L.step(s0, _inputs(1.05, {4: 1.0}), params)[0]
    assert testing.phase is Phase.TESTING
    fast = np.array([7.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    u = L.SupervisorInputs(1.1, _inputs(1.1, {4: 1.0}).joint_faults, Q0, fast, wrist_wrench=np.zeros(6))
    driving = L.step(testing, u, params)[0]  # the reading covers the STOP tick: the test goes on
    assert driving.phase is Phase.TESTING and not np.all(L.brake_command(driving) == 1.0)
    stopped = L.step(driving, dataclasses.replace(u, time=1.15), params)[0]
    assert stopped.phase is Phase.STOPPED and StopReason(_rows(stopped)[-1].reason) is StopReason.SPEED_LIMIT
    assert np.all(stopped.test_torque == 0.0)
    u = L.SupervisorInputs(1.1, np.full(12, np.nan), Q0, fast, link_fault=True)
    linked = L.step(s0, u, params)[0]
    assert [StopReason(r.reason) for r in _rows(linked)] == [StopReason.LINK_FAULT]


def test_step_sensor_check_brakes_on_an_unisolated_velocity_alarm_then_releases_from_rest():
    """``sensor_check`` samples of an open velocity alarm under the fault-free law brake every joint for
    ``check_hold`` (the standstill test's ticks), then the fault-free law resumes, replanned from rest, and
    no alarm starts another check or a hedge for HEDGE_COOLDOWN; a shorter alarm, checks off or a
    reconfigured law start none."""
    params = L.SupervisorParams(G, nominal_end=3.0, strategy="current_velocity", sensor_check=2, check_hold=0.3)
    s0 = L.initial_state(6, [0.03, 0.02, 0.1])

    def alarm(t, samples, declared=None):
        return dataclasses.replace(_inputs(t, declared), velocity_alarm_samples=samples)

    assert L.step(s0, alarm(1.0, 1), params)[0] is s0
    assert L.step(s0, alarm(1.0, 5), dataclasses.replace(params, sensor_check=0))[0] is s0
    s, out = L.step(s0, alarm(1.0, 2), params)
    assert s.phase is Phase.BRAKING and s.release_time == pytest.approx(1.3) and np.all(out.joint_brake_commanded == 1.0)
    assert [Event(r.event) for r in _rows(s)] == [Event.CHECK, Event.BRAKE]
    assert L.step(s, alarm(1.25, 3), params)[0] is s  # holding, whatever the alarm does
    s, out = L.step(s, alarm(1.3, 0), params)
    assert s.phase is Phase.NORMAL and np.isnan(s.release_time) and not out.joint_brake_commanded.any()
    assert [Event(r.event) for r in _rows(s)] == [Event.CHECK, Event.BRAKE, Event.RELEASE]
    assert s.plan is not None and s.plan.t0 == pytest.approx(1.3)
    np.testing.assert_array_equal(s.plan.coeffs[:, 1], 0.0)  # replanned from rest
    assert s.hedge_after == pytest.approx(1.3 + L.HEDGE_COOLDOWN)
    assert not s.check_armed
    assert L.step(s, alarm(1.35, 4), params)[0].phase is Phase.NORMAL  # the cooldown
    # the alarm the check answered, still open after the cooldown, starts no second check
    assert L.step(s, alarm(1.3 + L.HEDGE_COOLDOWN, 2), params)[0].phase is Phase.NORMAL
    closed = L.step(s, alarm(1.4, 0), params)[0]  # once it has closed, a new alarm is checked again
    assert closed.check_armed and closed.phase is Phase.NORMAL
    assert L.step(closed, alarm(1.3 + L.HEDGE_COOLDOWN, 2), params)[0].phase is Phase.BRAKING
    reconfigured = L.step(s0, _inputs(1.0, {2: 1.0}), params)[0]
    assert reconfigured.phase is Phase.RECONFIGURED
    assert L.step(reconfigured, alarm(1.05, 5, {2: 1.0}), params)[0].phase is Phase.RECONFIGURED
    # a declaration in the same tick is acted on first
    declared = L.step(s0, alarm(1.0, 5, {2: 1.0}), params)[0]
    assert [Event(r.event) for r in _rows(declared)] == [Event.PASSIVE]
    # a declaration during a check is acted on at once, from the brakes that hold: its active test
    tested = dataclasses.replace(params, active_isolation=True)
    checking = L.step(s0, alarm(1.0, 2), tested)[0]
    s = L.step(checking, dataclasses.replace(alarm(1.05, 3, {4: 1.0}), wrist_wrench=np.zeros(6)), tested)[0]
    assert s.phase is Phase.TESTING and np.isnan(s.release_time)
    assert [Event(r.event) for r in _rows(s)] == [Event.CHECK, Event.BRAKE, Event.BRAKE]


def test_the_leaf_system_reads_the_kinematic_alarm_for_its_sensor_check():
    """The Supervisor reads ``sensor_alarm`` (the kinematic FDI's SensorAlarm record) only with
    ``sensor_check``; its brake output and the summary's ``check`` event follow."""
    from coopft_drake.fdi.kinematic import SENSOR_ALARM_SIZE, SensorAlarm
    from coopft_drake.simulation.summary import supervisor_transitions

    for check in (0, 2):
        sup = Supervisor(G, np.array([0.03, 0.02, 0.1]), 3.0, 0.05, "auto", sensor_check=check)
        assert sup.params.check_hold == pytest.approx(0.3)  # the standstill test's settle and count, one tick more
        ctx = sup.CreateDefaultContext()
        sup.GetInputPort("joint_position").FixValue(ctx, Q0)
        sup.GetInputPort("joint_velocity").FixValue(ctx, np.zeros(6))
        _declare(sup, ctx, {})
        alarm = SensorAlarm(np.zeros(SENSOR_ALARM_SIZE))
        alarm.velocity_samples = 2
        sup.GetInputPort("sensor_alarm").FixValue(ctx, np.asarray(alarm))
        _tick(sup, ctx, 1.0)
        brakes = sup.GetOutputPort("joint_brake_commanded").Eval(ctx)
        events = supervisor_transitions(sup.GetOutputPort("transitions").Eval(ctx))
        if check:
            assert np.all(brakes == 1.0) and [e["event"] for e in events] == ["check", "brake"]
            assert events[0]["controller"] == "braking" and not sup.state(ctx).check_armed
            # released after the hold; the closed alarm re-arms the check through the quiet tick too
            alarm.velocity_samples = 0
            sup.GetInputPort("sensor_alarm").FixValue(ctx, np.asarray(alarm))
            _tick(sup, ctx, 1.3)
            assert sup.state(ctx).phase is Phase.NORMAL and not sup.state(ctx).check_armed
            _tick(sup, ctx, 1.35)
            assert sup.state(ctx).check_armed
        else:
            assert not brakes.any() and events == []


def test_sensor_check_is_a_sample_count_on_by_default_and_off_with_the_papers_tests():
    from coopft_drake.scenario import ScenarioError, load_scenario
    from coopft_drake.simulation.controller_side import sensor_check

    assert sensor_check(load_scenario()) == 2
    assert sensor_check(load_scenario(overrides=["fdi: {sensor_check: 3}"])) == 3
    assert sensor_check(load_scenario(overrides=["fdi: {method: paper}"])) == 0  # the paper's supervisor
    assert sensor_check(load_scenario(overrides=["fdi: {gamma_v1: 1.5, gamma_v2: 1.5}"])) == 0  # no standstill test
    with pytest.raises(ScenarioError) as e:
        load_scenario(overrides=["fdi: {sensor_check: -1}"])
    assert e.value.field == "fdi.sensor_check" and "an integer >= 0" in str(e.value)
