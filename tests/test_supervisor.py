"""Supervisor (issue 6): switching, brakes, several faults, safe stops; the controller's brake phase."""

import numpy as np
import pytest

from coopft_drake.control.modes import JOINT_LOCKED, JOINT_PASSIVE, PHASE_BRAKING, PHASE_RECONFIGURED, PHASE_STOPPED
from coopft_drake.kinematics.planar import cooperative_inverse_kinematics
from coopft_drake.plant.cooperative import default_geometry
from coopft_drake.scenario import PlantConfig, Scenario
from coopft_drake.supervisor import supervisor as S

G = default_geometry(PlantConfig())
Q0 = cooperative_inverse_kinematics(np.zeros(3), G)


def test_reconfiguration_problem_codes(monkeypatch):
    status = np.zeros(6)
    assert S.reconfiguration_problem(Q0, status, G) == 0
    status[[0, 3]] = JOINT_PASSIVE
    assert S.reconfiguration_problem(Q0, status, G) == 0
    status[[1, 4]] = JOINT_PASSIVE  # n_a = 2 < k = 3
    assert S.reconfiguration_problem(Q0, status, G) == 1
    status = np.zeros(6)
    status[[0, 1]] = JOINT_LOCKED
    assert S.reconfiguration_problem(Q0, status, G) == 2
    status = np.zeros(6)
    status[2] = JOINT_PASSIVE
    monkeypatch.setattr(S, "Q_MIN_CONDITION", 1.0)  # every Q counts as ill-conditioned
    assert S.reconfiguration_problem(Q0, status, G) == 3


def _supervisor(strategy="current_velocity"):
    sup = S.Supervisor(G, np.array([0.03, 0.02, 0.1]), 3.0, 0.05, strategy)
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
    mode = sup.GetOutputPort("controller_mode").Eval(ctx)
    assert mode[0] == PHASE_RECONFIGURED and list(mode[1:7]) == [JOINT_PASSIVE, 0, 0, 0, 0, 0]
    _tick(sup, ctx, 1.15)
    mode = sup.GetOutputPort("controller_mode").Eval(ctx)
    assert list(mode[1:7]) == [JOINT_PASSIVE, 0, 0, 0, JOINT_LOCKED, 0]
    events = S.decode_transitions(sup.GetOutputPort("transitions").Eval(ctx))
    assert [(e["event"], e["joint"]) for e in events] == [("passive", 0), ("locked", 4)]
    assert sup.GetOutputPort("replan").Eval(ctx)[0] == 1.0


def test_fewer_actuated_joints_than_load_dofs_is_a_safe_brake_stop():
    sup, ctx = _supervisor()
    declared = {0: 1.0, 1: 1.0, 3: 1.0, 4: 1.0}  # four free-swinging joints: n_a = 2 < 3
    _declare(sup, ctx, declared)
    for k in range(4):
        _tick(sup, ctx, 1.1 + 0.05 * k)
    mode = sup.GetOutputPort("controller_mode").Eval(ctx)
    assert mode[0] == PHASE_STOPPED
    assert np.all(sup.GetOutputPort("joint_brake_commanded").Eval(ctx) == 1.0)
    events = S.decode_transitions(sup.GetOutputPort("transitions").Eval(ctx))
    assert events[-1]["event"] == "stopped" and events[-1]["reason"] == S.STOP_REASONS[1]
    _tick(sup, ctx, 2.0)  # stays stopped
    assert sup.GetOutputPort("controller_mode").Eval(ctx)[0] == PHASE_STOPPED


def test_brake_strategy_brakes_then_releases_with_a_replan_from_rest():
    sup, ctx = _supervisor("brake")
    _declare(sup, ctx, {2: 1.0})
    _tick(sup, ctx, 1.05)
    assert sup.GetOutputPort("controller_mode").Eval(ctx)[0] == PHASE_BRAKING
    assert np.all(sup.GetOutputPort("joint_brake_commanded").Eval(ctx) == 1.0)
    _tick(sup, ctx, 1.05 + S.BRAKE_HOLD)
    assert sup.GetOutputPort("controller_mode").Eval(ctx)[0] == PHASE_RECONFIGURED
    assert np.all(sup.GetOutputPort("joint_brake_commanded").Eval(ctx) == 0.0)
    plan = S.decode_plan(sup.GetOutputPort("replan").Eval(ctx))
    assert plan is not None and abs(plan.t0 - (1.05 + S.BRAKE_HOLD)) < 1e-12
    assert [e["event"] for e in S.decode_transitions(sup.GetOutputPort("transitions").Eval(ctx))] == [
        "passive",
        "brake",
        "release",
    ]


def test_lost_tracking_under_the_reconfigured_law_is_a_safe_stop():
    sup, ctx = _supervisor()
    _declare(sup, ctx, {2: 1.0})
    _tick(sup, ctx, 1.05)
    _tick(sup, ctx, 1.1)
    assert sup.GetOutputPort("controller_mode").Eval(ctx)[0] == PHASE_RECONFIGURED
    far = cooperative_inverse_kinematics(np.array([0.04, 0.0, 0.0]), G)  # 4 cm off the replanned path
    sup.GetInputPort("joint_position").FixValue(ctx, far)
    _tick(sup, ctx, 1.15)
    events = S.decode_transitions(sup.GetOutputPort("transitions").Eval(ctx))
    assert events[-1]["event"] == "stopped" and events[-1]["reason"] == S.STOP_REASONS[4]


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
    for phase, zero in ((PHASE_BRAKING, True), (PHASE_STOPPED, True), (PHASE_RECONFIGURED, False)):
        ctl.GetInputPort("controller_mode").FixValue(ctx, np.concatenate([[phase], [JOINT_PASSIVE], np.zeros(11)]))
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
    ctl.GetInputPort("controller_mode").FixValue(ctl_ctx, np.zeros(6 * arms + 1))
    sim.Initialize()
    sim.AdvanceTo(1.0)
    status = np.zeros(3 * arms)
    status[joint] = JOINT_PASSIVE
    ctl.GetInputPort("controller_mode").FixValue(ctl_ctx, np.concatenate([[PHASE_RECONFIGURED], status, np.zeros(3 * arms)]))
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
    with caplog.at_level("WARNING", logger="coopft_drake"):
        r = simulate(sc, progress=False)
    s = r.summary
    assert (s["detections"][0]["arm"], s["detections"][0]["joint"]) == (1, 3)
    assert s["completed"] and not s["diverged"] and not s["isolated_correctly"]
    assert s["safe_stop"] is not None and s["safe_stop"]["reason"] == S.STOP_REASONS[4]
    assert "safe stop" in caplog.text
    t, v = r.log["true_time"], r.log["v_true"]
    # every joint held by its brake (a near-rigid SAP actuator: it creeps by torque / BRAKE_KD)
    assert np.abs(v[t > s["safe_stop"]["time"] + 0.1]).max() < 2e-5


def test_active_test_decision_finds_the_joint_whose_torque_does_not_reach_the_sensor():
    from coopft_drake.kinematics.planar import chain_kinematics

    J = chain_kinematics(Q0, G).J[0]
    tau = np.array(S.TEST_TORQUE)
    for dead in range(3):
        applied = tau.copy()
        applied[dead] = 0.0
        dh = np.linalg.solve(J.T, applied)  # tau = J^T h for the arm with a fixed end
        for declared in range(3):
            j, outcome, response = S.active_test_decision(J, dh, tau, declared)
            assert j == dead and S.TEST_OUTCOMES[outcome] == ("confirmed" if declared == dead else "re-isolated")
            np.testing.assert_allclose(response, np.where(np.arange(3) == dead, 0.0, 1.0), atol=1e-12)
    j, outcome, _ = S.active_test_decision(J, np.linalg.solve(J.T, tau), tau, 1)  # every joint works
    assert (j, S.TEST_OUTCOMES[outcome]) == (1, "inconclusive")
    j, outcome, _ = S.active_test_decision(J, np.full(3, np.nan), tau, 2)  # no reading
    assert (j, S.TEST_OUTCOMES[outcome]) == (2, "inconclusive")


def test_active_test_sequence_brakes_the_other_arm_and_pulses_the_declared_arm():
    sup = S.Supervisor(G, np.array([0.03, 0.02, 0.1]), 3.0, 0.05, "auto", active_isolation=True)
    ctx = sup.CreateDefaultContext()
    sup.GetInputPort("joint_position").FixValue(ctx, Q0)
    sup.GetInputPort("joint_velocity").FixValue(ctx, np.zeros(6))
    sup.GetInputPort("wrist_wrench").FixValue(ctx, np.zeros(6))
    _declare(sup, ctx, {4: 1.0})  # FSJF arm 2 joint 2
    _tick(sup, ctx, 1.05)
    mode = sup.GetOutputPort("controller_mode").Eval(ctx)
    assert mode[0] == S.PHASE_TESTING and np.all(mode[7:] == 0.0)
    assert np.all(sup.GetOutputPort("joint_brake_commanded").Eval(ctx) == 1.0)  # first every joint stops
    _tick(sup, ctx, 1.10)
    assert list(sup.GetOutputPort("joint_brake_commanded").Eval(ctx)) == [1, 1, 1, 0, 0, 0]
    _tick(sup, ctx, 1.15)  # baseline taken, test torques on arm 2
    mode = sup.GetOutputPort("controller_mode").Eval(ctx)
    assert list(mode[7:]) == [0, 0, 0, *S.TEST_TORQUE]
    # arm 2 joint 3 transmits nothing (in world axes the sensor angle is the end-effector's)
    from coopft_drake.kinematics.planar import chain_kinematics, rotate_wrenches

    ck = chain_kinematics(Q0, G)
    applied = np.array([S.TEST_TORQUE[0], S.TEST_TORQUE[1], 0.0])
    h_world = np.concatenate([np.zeros(3), np.linalg.solve(ck.J[1].T, applied)])
    sup.GetInputPort("wrist_wrench").FixValue(ctx, rotate_wrenches(h_world, -ck.ee[:, 2]))
    _tick(sup, ctx, 1.20)
    _tick(sup, ctx, 1.25)  # decision
    mode = sup.GetOutputPort("controller_mode").Eval(ctx)
    assert mode[0] == S.PHASE_RECONFIGURED and list(mode[1:7]) == [0, 0, 0, 0, 0, JOINT_PASSIVE]
    assert np.all(sup.GetOutputPort("joint_brake_commanded").Eval(ctx) == 0.0)
    events = S.decode_transitions(sup.GetOutputPort("transitions").Eval(ctx))
    assert [(e["event"], e["joint"], e["reason"]) for e in events] == [
        ("brake", 4, None),
        ("test", 5, "re-isolated"),
        ("passive", 5, None),
    ]
    _tick(sup, ctx, 1.30)  # the FDI's own (wrong) declaration is not taken again
    assert len(S.decode_transitions(sup.GetOutputPort("transitions").Eval(ctx))) == 3


def test_active_isolation_repairs_a_misisolated_run(tmp_path):
    """The same misisolating FDI with active_isolation: the test finds joint 1 and the load reaches its goal."""
    from coopft_drake.scenario import default_scenario
    from coopft_drake.simulation.run import simulate

    sc = default_scenario()
    sc.fdi.model = str(_swapped_model(tmp_path))
    sc.active_isolation = True
    s = simulate(sc, progress=False).summary
    assert (s["detections"][0]["arm"], s["detections"][0]["joint"]) == (1, 3)
    test = next(r for r in s["reconfigurations"] if r["event"] == "test")
    assert test["outcome"] == "re-isolated" and test["joint_found"] == "arm 1 joint 1"
    assert s["safe_stop"] is None and not s["diverged"]
    assert s["final_load_error"]["position"] < 5e-3 and s["final_load_error"]["orientation"] < 0.02
