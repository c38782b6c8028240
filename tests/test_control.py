"""Fault-free hybrid motion/squeeze control: the pure law, the LeafSystem, and closed-loop quality."""

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder

from coopft_drake.control import hybrid as H
from coopft_drake.kinematics import planar as K
from coopft_drake.plant.cooperative import add_cooperative_plant, default_geometry
from coopft_drake.scenario import PlantConfig, Scenario
from coopft_drake.simulation.diagram import make_hybrid_controller
from coopft_drake.simulation.run import simulate


@pytest.fixture(scope="module", params=[2, 3])
def geometry(request):
    return default_geometry(PlantConfig(arms=request.param))


def hybrid_control_reference(theta, theta_dot, h_sensor, desired, z, gains, load, geometry, period, squeeze, w=None):
    """The fault-free law written with the paper's matrices (stacked D, M_o, b_o, the full P_s(x_o), R per
    arm): the reference H.hybrid_control is checked against."""
    g = geometry
    m = g.num_arms
    x_d, v_d, a_d = desired[:3], desired[3:6], desired[6:9]
    D = K.stacked_load_jacobian(theta, g)  # 3 x 3m
    phi = K.load_poses_from_arms(theta, g)
    x_o = phi.mean(axis=0)
    x_o[2] = phi[0, 2] + np.mean(K.wrap_angle(phi[:, 2] - phi[0, 2]))
    v_o = D @ theta_dot / m
    dx = K.pose_difference(x_d, x_o)
    F = (
        K.load_mass_matrix(x_o, load.mass, load.inertia_zz) @ a_d
        + K.load_bias(x_o, v_o, load.mass)
        + gains.kp * dx
        + gains.kv * (v_d - v_o)
        + (np.zeros(3) if w is None else w)
    )
    tau_m = D.T @ F / m
    R = np.zeros((3 * m, 3 * m))
    for i in range(m):
        theta_i = K.arm_forward_kinematics(theta[3 * i : 3 * i + 3], g.bases[i], g.link_lengths)[2]
        R[3 * i : 3 * i + 2, 3 * i : 3 * i + 2] = K.rot2(theta_i)
        R[3 * i + 2, 3 * i + 2] = 1.0
    h_world = R @ h_sensor
    h_sd = K.squeeze_projector(x_o, g) @ np.concatenate(
        [
            np.r_[K.rot2(x_o[2]) @ squeeze.desired_load_frame[3 * i : 3 * i + 2], squeeze.desired_load_frame[3 * i + 2]]
            for i in range(m)
        ]
    )
    e = h_sd - K.squeeze_projector(x_o, g) @ h_world
    integral = np.clip(z + gains.kf * period * e, -gains.integral_limit, gains.integral_limit)
    q_pred = theta + 0.5 * period * theta_dot
    x_pred = x_o + 0.5 * period * v_o
    J_pred = [K.arm_jacobian(q_pred[3 * i : 3 * i + 3], g.bases[i], g.link_lengths) for i in range(m)]
    h_c = K.squeeze_projector(x_pred, g) @ (h_sd + integral)
    tau_s = np.concatenate([J_pred[i].T @ h_c[3 * i : 3 * i + 3] for i in range(m)])
    return tau_m + tau_s, e, x_o, integral


def _static_wrenches(q, tau, g):
    """End-effector wrenches that balance joint torques: h_i = J_i^-T tau_i (world axes)."""
    ck = K.chain_kinematics(q, g)
    return np.concatenate([np.linalg.solve(ck.J[i].T, tau[3 * i : 3 * i + 3]) for i in range(g.num_arms)])


def test_motion_torques_apply_the_desired_wrench_to_the_load(geometry):
    g = geometry
    rng = np.random.default_rng(0)
    for _ in range(50):
        x_o = np.array([rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02), rng.uniform(-0.2, 0.2)])
        q = K.cooperative_inverse_kinematics(x_o, g)
        F = rng.normal(size=3)
        h = _static_wrenches(q, H.motion_torques(K.chain_kinematics(q, g).D, F), g)
        np.testing.assert_allclose(K.grasp_matrix(x_o, g) @ h, F, atol=1e-10)  # eq 3: the net load wrench is F


def test_squeeze_terms_live_in_the_squeeze_subspace(geometry):
    g = geometry
    rng = np.random.default_rng(1)
    for _ in range(50):
        x_o = np.array([rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02), rng.uniform(-0.2, 0.2)])
        q = K.cooperative_inverse_kinematics(x_o, g)
        h_sd = H.desired_squeeze_wrench(x_o, g, 5.0)
        np.testing.assert_allclose(K.grasp_matrix(x_o, g) @ h_sd, 0, atol=1e-12)
        # every arm pushes 5 N toward the load centre (symmetric grasps: the projection keeps it)
        np.testing.assert_allclose(np.linalg.norm(h_sd.reshape(-1, 3)[:, :2], axis=1), 5.0, atol=1e-9)
        tau_s = H.squeeze_torques(K.chain_kinematics(q, g).J, h_sd)
        np.testing.assert_allclose(K.grasp_matrix(x_o, g) @ _static_wrenches(q, tau_s, g), 0, atol=1e-10)


def test_law_at_rest_on_target_with_the_desired_squeeze_is_pure_squeeze(geometry):
    """Zero motion error, the measured squeeze equal to the desired one: the law commands exactly
    tau = J^T h_sd (no motion wrench, zero squeeze error)."""
    g = geometry
    x0 = np.zeros(3)
    q = K.cooperative_inverse_kinematics(x0, g)
    gains = H.design_gains(np.diag([1.0, 1.0, 0.01]), 10.0, 0.7, 10.0, 5.0)
    h_sd = H.desired_squeeze_wrench(x0, g, 5.0)
    ck = K.chain_kinematics(q, g)
    h_sensor = K.rotate_wrenches(h_sd, -ck.ee[:, 2])  # what the wrist sensors read in their own axes
    tau, e, x_est, z_next = H.hybrid_control(
        q,
        np.zeros_like(q),
        h_sensor,
        np.zeros(9),
        np.zeros_like(q),
        gains,
        H.LoadModel(0.45, 0.00156),
        g,
        0.05,
        H.SqueezeReference.make(g, 5.0),
    )
    np.testing.assert_allclose(e, 0, atol=1e-12)
    np.testing.assert_allclose(x_est, x0, atol=1e-12)
    np.testing.assert_allclose(tau, H.squeeze_torques(ck.J, h_sd), atol=1e-12)
    np.testing.assert_allclose(z_next, 0, atol=1e-12)


def test_squeeze_integral_is_clamped():
    gains = H.design_gains(np.diag([1.0, 1.0, 0.01]), 10.0, 0.7, 10.0, 5.0)  # limit 15, K_f T = 0.5
    assert H.squeeze_integral([14.0, -14.0, 1.0], [10.0, -10.0, 2.0], gains, 0.05) == [15.0, -15.0, 2.0]


@pytest.mark.parametrize("arms", [2, 3])
def test_per_tick_law_equals_the_matrix_form_of_the_law(arms):
    """hybrid_control gives the torques, squeeze error, load pose and next squeeze integral of the law
    written with the paper's matrices (to rounding)."""
    s = Scenario()
    s.plant.arms = arms
    cp = add_cooperative_plant(DiagramBuilder(), s.plant)
    ctrl = make_hybrid_controller(s, cp)
    gains, load, squeeze = ctrl.design(ctrl.CreateDefaultContext())
    args = (gains, load, cp.geometry, ctrl._T, squeeze)
    rng = np.random.default_rng(3)
    n = 3 * arms
    for _ in range(300):
        q = cp.q0 + rng.normal(0, 0.1, n)
        inputs = (q, rng.normal(0, 0.5, n), rng.normal(0, 5, n), rng.normal(0, 0.1, 9), rng.normal(0, 3, n))
        fast, ref = H.hybrid_control(*inputs, *args), hybrid_control_reference(*inputs, *args)
        for a, b in zip(fast, ref, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-12)
        w = rng.normal(0, 0.5, 3)  # the load-pose error integral adds to F
        fast, ref = H.hybrid_control(*inputs, *args, motion_integral=w.tolist()), hybrid_control_reference(*inputs, *args, w)
        for a, b in zip(fast, ref, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-12)


def test_motion_integral_accumulates_the_pose_error_within_its_limit():
    m_eff = np.diag([2.0, 2.0, 0.02])
    gains = H.design_gains(m_eff, 10.0, 0.7, 10.0, 5.0, motion_ki=2.0, motion_integral_limit=(1.0, 1.0, 0.1))
    kp = np.asarray(gains.kp)  # 200, 200, 2
    w = H.motion_integral([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1e-3, -2e-3, 0.01], gains, 0.05)
    np.testing.assert_allclose(w, 0.05 * 2.0 * kp * [1e-3, -2e-3, 0.01])
    w = H.motion_integral([0.99, -0.99, 0.099], [0.0, 0.0, 0.0], [1e-3, -2e-3, 0.01], gains, 0.05)
    assert w == [1.0, -1.0, 0.1]  # clamped
    # the orientation error wrapped: a goal at pi - 0.01 seen from -pi + 0.01 is 0.02 rad behind
    w = H.motion_integral([0.0, 0.0, 0.0], [0.0, 0.0, -np.pi + 0.01], [0.0, 0.0, np.pi - 0.01], gains, 0.05)
    assert w[2] == pytest.approx(0.05 * 2.0 * kp[2] * -0.02)
    off = H.design_gains(m_eff, 10.0, 0.7, 10.0, 5.0)  # motion_ki 0: the paper's PD law
    assert H.motion_integral([0.3, 0.3, 0.03], [0.0, 0.0, 0.0], [1.0, 1.0, 1.0], off, 0.05) == [0.0, 0.0, 0.0]


def test_controller_integrates_the_pose_error_and_freezes_it_while_the_brakes_hold():
    from pydrake.systems.analysis import Simulator

    from coopft_drake.control.modes import JointStatus, Phase, mode_size

    s = Scenario()
    s.control.motion_integral = 2.0
    cp = add_cooperative_plant(DiagramBuilder(), s.plant)
    ctrl = make_hybrid_controller(s, cp)
    ctx = ctrl.CreateDefaultContext()
    x0 = K.load_poses_from_arms(cp.q0, cp.geometry).mean(axis=0)
    for name, value in (("joint_position", cp.q0), ("joint_velocity", np.zeros(6)), ("wrist_wrench", np.zeros(6))):
        ctrl.GetInputPort(name).FixValue(ctx, value)
    ctrl.GetInputPort("load_desired").FixValue(ctx, np.r_[x0 + [2e-3, 0.0, 0.0], np.zeros(6)])
    mode = np.zeros(mode_size(6))
    mode[0], mode[1:7] = float(Phase.NORMAL), float(JointStatus.HEALTHY)
    ctrl.GetInputPort("controller_mode").FixValue(ctx, mode)
    sim = Simulator(ctrl, ctx)
    integral = lambda: ctx.get_discrete_state(3).value().copy()  # noqa: E731  (tau, z, e, then the integral)
    sim.AdvanceTo(0.01)
    gains = ctrl.design(ctx)[0]
    step = 0.05 * 2.0 * gains.kp[0] * 2e-3
    np.testing.assert_allclose(integral(), [step, 0.0, 0.0], atol=1e-9 * step)
    tau1 = ctrl.GetOutputPort("joint_torque_commanded").Eval(ctx).copy()
    sim.AdvanceTo(0.06)
    np.testing.assert_allclose(integral(), [2 * step, 0.0, 0.0], atol=1e-9 * step)
    assert not np.allclose(ctrl.GetOutputPort("joint_torque_commanded").Eval(ctx), tau1)  # the integral pushes
    mode[0] = float(Phase.BRAKING)
    ctrl.GetInputPort("controller_mode").FixValue(ctx, mode)
    held = integral()
    sim.AdvanceTo(0.16)
    np.testing.assert_array_equal(integral(), held)
    np.testing.assert_array_equal(ctrl.GetOutputPort("joint_torque_commanded").Eval(ctx), 0.0)  # no law torque


def test_the_motion_integral_brings_a_realistic_load_to_its_goal_against_stiction():
    """The realistic plant's static friction holds a PD-controlled load short of its goal (2.2 mm, 6.8
    mrad); the integral (control.motion_integral: 2) removes most of it (0.5 mm, 2.5 mrad). Both sides
    in one test, fault-free, 3 s."""

    def final(rate):
        s = Scenario()
        s.faults, s.duration, s.plant.profile, s.control.motion_integral = [], 3.0, "realistic", rate
        return simulate(s, progress=False).summary["final_load_error"]

    pd, pi = final(0.0), final(2.0)
    assert pi["position"] < 0.5 * pd["position"] and pi["orientation"] < 0.5 * pd["orientation"]


def test_controller_system_ticks_and_holds_its_torque():
    s = Scenario()
    cp = add_cooperative_plant(DiagramBuilder(), s.plant)
    ctrl = make_hybrid_controller(s, cp)
    ctx = ctrl.CreateDefaultContext()
    ctrl.GetInputPort("joint_position").FixValue(ctx, cp.q0)
    ctrl.GetInputPort("joint_velocity").FixValue(ctx, np.zeros(6))
    ctrl.GetInputPort("wrist_wrench").FixValue(ctx, np.zeros(6))
    ctrl.GetInputPort("load_desired").FixValue(ctx, np.r_[0.01, 0.0, 0.0, np.zeros(6)])
    np.testing.assert_array_equal(ctrl.GetOutputPort("joint_torque_commanded").Eval(ctx), 0.0)  # before the first tick
    from pydrake.systems.analysis import Simulator

    sim = Simulator(ctrl, ctx)
    sim.AdvanceTo(0.01)  # the tick at t = 0
    tau = ctrl.GetOutputPort("joint_torque_commanded").Eval(ctx).copy()
    assert np.abs(tau).max() > 0
    e = ctrl.GetOutputPort("squeeze_error").Eval(ctx)
    np.testing.assert_allclose(np.linalg.norm(e.reshape(2, 3)[:, :2], axis=1), 5.0, atol=1e-9)  # none measured yet
    sim.AdvanceTo(0.04)
    np.testing.assert_array_equal(ctrl.GetOutputPort("joint_torque_commanded").Eval(ctx), tau)  # held until t = 0.05
    sim.AdvanceTo(0.06)
    assert not np.array_equal(ctrl.GetOutputPort("joint_torque_commanded").Eval(ctx), tau)  # the integral moved it


def _quality(overrides):
    s = Scenario()
    for key, value in overrides.items():
        section, name = key.split(".")
        setattr(getattr(s, section), name, value)
    return simulate(s, progress=False).summary


@pytest.mark.parametrize(
    "overrides, pos_bound, rot_bound",
    [
        ({}, 2e-3, 0.01),
        ({"plant.load_mass": 0.025}, 2e-3, 0.01),
        ({"plant.arms": 3}, 2e-3, 0.01),
        ({"control.model_error": 0.1}, 5e-3, 0.02),
        ({"control.model_error": -0.1}, 5e-3, 0.02),
    ],
)
def test_fault_free_quality(overrides, pos_bound, rot_bound):
    """Issue 3 quality: final load error, squeeze within 10 % after transients, bounded tracking."""
    s = _quality(overrides)
    assert s["completed"] and not s["diverged"]
    assert s["final_load_error"]["position"] < pos_bound
    assert s["final_load_error"]["orientation"] < rot_bound
    assert s["squeeze_error_after_transient"] < 0.10
    assert s["tracking_rms"]["position"] < 1e-3 and s["tracking_rms"]["orientation"] < 5e-3


def test_fig3_case_is_detected_and_reconfigured():
    """Paper Fig 3: FSJF at arm 1 joint 1 from t = 1 s; the supervisor replans from the current velocity
    and switches to the passive-joint law (eq 21, 24, 28); the load still reaches its goal. (The paper's
    supervisor: it switches on the FDI's declaration, without an active test.)"""
    from coopft_drake.scenario import default_scenario

    sc = default_scenario()
    sc.active_isolation = False
    s = simulate(sc, progress=False).summary
    assert s["detections"][0]["kind"] == "FSJF" and (s["detections"][0]["arm"], s["detections"][0]["joint"]) == (1, 1)
    assert s["isolated_correctly"] and not s["diverged"]
    r = s["reconfigurations"][0]
    assert r["controller"] == "passive" and r["strategy"] == "current_velocity" and r["time"] >= s["detections"][0]["time"]
    assert s["final_load_error"]["position"] < 5e-3 and s["final_load_error"]["orientation"] < 0.02
    assert s["max_stray"]["position"] < 0.05


def test_brake_strategy_holds_every_joint_then_replans_from_rest():
    from coopft_drake.scenario import default_scenario
    from coopft_drake.supervisor.supervisor import BRAKE_HOLD

    sc = default_scenario()
    sc.reconfiguration = "brake"
    sc.active_isolation = False  # the brake strategy itself, without an active test before it
    r = simulate(sc, progress=False)
    s = r.summary
    t_switch = s["reconfigurations"][0]["time"]
    assert s["reconfigurations"][0]["strategy"] == "brake" and not s["diverged"]
    t, v = r.log["true_time"], r.log["v_true"]
    # The brakes (ideal: no engagement delay) grip from the plant step after the switch tick and release
    # from the step after the tick BRAKE_HOLD later; held, a near-rigid SAP actuator creeps by torque / Kd.
    h = sc.plant.time_step
    held = (t > t_switch + 2 * h + 1e-6) & (t < t_switch + BRAKE_HOLD - 1e-6)
    assert held.any() and np.abs(v[held]).max() < 2e-5
    assert np.abs(v[t > t_switch + BRAKE_HOLD + 0.15]).max() > 1e-3  # released and moving again
    assert s["final_load_error"]["position"] < 5e-3 and s["final_load_error"]["orientation"] < 0.02


@pytest.mark.parametrize("joint", [1, 2, 3])
def test_locked_joint_is_reconfigured_to_the_nearest_reachable_goal(joint):
    """§5.3: after an LJF the supervisor replans to the nearest goal reachable with the joint locked; the
    load gets there (the remaining error to the original goal is reported)."""
    from coopft_drake.scenario import FaultConfig, default_scenario

    sc = default_scenario()
    sc.faults = [FaultConfig(kind="LJF", arm=1, joint=joint, onset=1.0)]
    sc.active_isolation = False  # the §5.3 switch on the FDI's declaration (tests/test_active_isolation.py: with a test)
    s = simulate(sc, progress=False).summary
    assert s["detections"][0]["kind"] == "LJF" and s["isolated_correctly"]
    assert s["reconfigurations"][0]["controller"] == "locked" and not s["diverged"]
    assert s["final_load_error"]["position"] < 5e-3 and s["final_load_error"]["orientation"] < 0.02
    assert s["remaining_goal_error"]["position"] > 1e-3  # the original goal was not reachable any more


def test_per_tick_law_on_infinite_readings_gives_nans_and_the_controller_zero_torque():
    """An infinite reading makes the numpy form's torque non-finite; the float form returns NaN throughout,
    and the controller commands zero torque and keeps its squeeze integral."""
    from pydrake.systems.analysis import Simulator

    s = Scenario()
    cp = add_cooperative_plant(DiagramBuilder(), s.plant)
    ctrl = make_hybrid_controller(s, cp)
    gains, load, squeeze = ctrl.design(ctrl.CreateDefaultContext())
    args = (gains, load, cp.geometry, ctrl._T, squeeze)
    qd = np.zeros(6)
    qd[2] = np.inf
    with np.errstate(invalid="ignore"):
        ref = hybrid_control_reference(cp.q0, qd, np.zeros(6), np.zeros(9), np.zeros(6), *args)
    assert not np.isfinite(ref[0]).all()
    for a in H.hybrid_control(cp.q0, qd, np.zeros(6), np.zeros(9), np.zeros(6), *args):
        assert np.isnan(a).all()
    ctx = ctrl.CreateDefaultContext()
    for port, value in [("joint_position", cp.q0), ("joint_velocity", qd), ("wrist_wrench", np.zeros(6))]:
        ctrl.GetInputPort(port).FixValue(ctx, value)
    ctrl.GetInputPort("load_desired").FixValue(ctx, np.zeros(9))
    Simulator(ctrl, ctx).AdvanceTo(0.01)
    np.testing.assert_array_equal(ctrl.GetOutputPort("joint_torque_commanded").Eval(ctx), 0.0)
    np.testing.assert_array_equal(ctx.get_discrete_state(1).value(), 0.0)
