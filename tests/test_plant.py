"""The cooperative plant: loop closure, statics of the wrist sensors, time-step accuracy, bad input."""

import numpy as np
import pytest
from conftest import run_hold
from pydrake.systems.framework import DiagramBuilder

from coopft_drake.kinematics import planar as K
from coopft_drake.plant import models
from coopft_drake.plant.cooperative import add_cooperative_plant, default_geometry
from coopft_drake.scenario import PlantConfig, Scenario, ScenarioError

BIAS = 0.2  # N m on every joint: a nonzero torque the joint hold has to fight


@pytest.mark.parametrize("time_step, bound", [(0.001, 2e-6), (0.005, 5e-5)])
def test_loop_closure_with_nonzero_torques(time_step, bound):
    s = Scenario(duration=5.0)
    s.plant.time_step = time_step
    s.control.hold_bias_torque = [BIAS] * 6
    built, log = run_hold(s)
    assert log["true_time"][-1] == pytest.approx(5.0)
    assert np.abs(log["joint_torque_commanded"]).max() > 0.1  # the torques really are nonzero
    assert np.abs(log["q_true"] - built.cooperative.q0).max() > 0.01  # and they moved the chain
    assert log["loop_closure_error"].max() < bound


def test_three_arms_build_and_run():
    s = Scenario(duration=1.0)
    s.plant.arms = 3
    s.control.hold_bias_torque = [BIAS] * 9
    built, log = run_hold(s)
    cp = built.cooperative
    assert cp.num_arms == 3 and cp.plant.num_positions() == 9
    assert log["q_true"].shape[1] == 9
    assert log["loop_closure_error"].max() < 5e-5
    assert np.all(np.isfinite(log["q_true"]))


def test_default_time_step_matches_one_millisecond():
    """5 ms (the default) vs 1 ms under the same 20 Hz joint hold to a displaced closed-chain reference.

    Stated tolerance: 1 mm and 5 mrad on the load pose at every control tick over 3 s (measured
    0.50 mm and 2.1 mrad; part of it is the one-plant-step actuation latency, 5 ms vs 1 ms).
    """
    poses = {}
    for dt in (0.001, 0.005):
        s = Scenario(duration=3.0)
        s.plant.time_step = dt
        q_ref = K.cooperative_inverse_kinematics(np.array([0.02, 0.015, 0.08]), default_geometry(s.plant))
        _, log = run_hold(s, q_ref)
        ticks = np.isin(np.round(log["true_time"], 6), np.round(np.arange(0.0, 3.0 + 1e-9, 0.05), 6))
        poses[dt] = log["load_pose_true"][ticks]
    a, b = poses[0.001], poses[0.005]
    assert len(a) == len(b) == 61
    assert np.abs(a[-1, :2]).max() > 0.01  # the load really moved
    assert np.linalg.norm(a[:, :2] - b[:, :2], axis=1).max() < 1e-3
    assert np.abs(K.wrap_angle(a[:, 2] - b[:, 2])).max() < 5e-3


def test_statics_wrist_wrench_matches_torques():
    """At rest with torques tau, the measured wrist wrenches satisfy J^T h_meas = tau (1e-5 N m).

    The torques are a pure squeeze set tau = J^T h_s (h_s in the null space of the grasp matrix) plus
    the joint hold's PD terms, which keep the neutrally stable closed chain from drifting; the test
    compares against the torque actually commanded at the end, once the chain is at rest.
    """
    s = Scenario(duration=3.0)
    s.sensors.wrench_noise_std = [0.0, 0.0, 0.0]
    s.sensors.position_noise_std = 0.0
    s.sensors.encoder_counts_per_rev = 2**24  # no quantization limit cycle: a true rest
    cp_geometry = default_geometry(s.plant)
    q0 = K.cooperative_inverse_kinematics(np.asarray(s.plant.load_initial_pose, dtype=float), cp_geometry)
    x_o = np.asarray(s.plant.load_initial_pose, dtype=float)
    # 5 N compression along the bar plus a squeeze moment pair: both in the null space of the grasp matrix.
    h_s = K.squeeze_projector(x_o, cp_geometry) @ np.array([5.0, 0.3, 0.2, -5.0, -0.3, 0.1])
    tau_s = np.concatenate(
        [K.arm_jacobian(q0[3 * i : 3 * i + 3], cp_geometry.bases[i]).T @ h_s[3 * i : 3 * i + 3] for i in range(2)]
    )
    s.control.hold_bias_torque = tau_s.tolist()
    built, log = run_hold(s)
    g = built.cooperative.geometry
    assert np.abs(log["v_true"][-1]).max() < 1e-5  # at rest
    q = log["q_true"][-1]
    tau = log["joint_torque_commanded"][-1]
    h_sensor = log["wrist_wrench_measured"][-1]
    for i in range(2):
        qi = q[3 * i : 3 * i + 3]
        theta = K.arm_forward_kinematics(qi, g.bases[i])[2]
        h_world = K.rotate_wrenches(h_sensor[3 * i : 3 * i + 3], theta)
        np.testing.assert_allclose(K.arm_jacobian(qi, g.bases[i]).T @ h_world, tau[3 * i : 3 * i + 3], atol=1e-5)
    np.testing.assert_allclose(log["wrist_wrench_world"][-1], h_s, atol=0.05)  # and the squeeze is the one asked for


def test_fewer_than_two_arms_is_rejected():
    with pytest.raises(ScenarioError, match="plant.arms"):
        add_cooperative_plant(DiagramBuilder(), PlantConfig(arms=1))


def test_unreachable_load_pose_is_rejected():
    with pytest.raises(ScenarioError, match="plant.load_initial_pose.*arm 1 cannot reach"):
        add_cooperative_plant(DiagramBuilder(), PlantConfig(base_radius=1.0))


def test_missing_model_file_is_reported(monkeypatch):
    monkeypatch.setattr(models, "ARM_URL", "package://coopft_drake/sdf/no_such_arm.sdf")
    import coopft_drake.plant.cooperative as coop

    monkeypatch.setattr(coop, "ARM_URL", models.ARM_URL)
    with pytest.raises(models.ModelFileError, match="no_such_arm.sdf"):
        add_cooperative_plant(DiagramBuilder(), PlantConfig())
