"""Passive- and locked-joint control math (§5.2 eq 13-28, §5.3 eq 29-32) on consistent closed chains."""

import numpy as np
import pytest

from coopft_drake.control import hybrid as H
from coopft_drake.control import reconfigured as RC
from coopft_drake.kinematics import planar as K
from coopft_drake.plant.cooperative import default_geometry
from coopft_drake.scenario import PlantConfig

# The paper's literal forms, references for the controller's (control/reconfigured.py).


def passive_joint_velocities(D, passive, qdot_a, v_o=None):
    """q̇_p from the actuated joint velocities: eq 17 (m even) or eq 19 (m odd, needs v_o)."""
    R_a, R_p = RC.alternating_partition(D, passive)
    rhs = -R_a @ qdot_a if D.shape[0] % 2 == 0 else v_o - R_a @ qdot_a
    return np.linalg.pinv(R_p) @ rhs


def motion_torques_passive(Q, dx, dv, kp, kv):
    """tau_am = Q^T (T^-1 K_p dx_o + K_v dv_o), eq 24 (T = I in the plane)."""
    return Q.T @ (kp * dx + kv * dv)


def squeeze_torques_passive(D, passive, beta_s):
    """tau_as = -D_sa^T beta_s, eq 28: D_sa = blockdiag(D_a1, ..., D_am), each D_ai arm i's actuated
    columns; beta_s (3m) the squeeze forces each arm should apply. The actuated joints' torques, stacked."""
    out = []
    for i in range(D.shape[0]):
        cols = [k for k in range(3) if 3 * i + k not in set(passive)]
        out.append(-D[i][:, cols].T @ beta_s[3 * i : 3 * i + 3])
    return np.concatenate(out)


def locked_joint_jacobian(D, locked):
    """Q_l = D_a / m, eq 30: with the locked joints still, ẋ_o = Q_l q̇_a (eq 29)."""
    return RC.partition_load_jacobian(D, locked)[0] / D.shape[0]


def _chain(arms, rng):
    g = default_geometry(PlantConfig(arms=arms))
    x_o = np.array([rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02), rng.uniform(-0.15, 0.15)])
    q = K.cooperative_inverse_kinematics(x_o, g)
    return g, K.chain_kinematics(q, g).D


@pytest.mark.parametrize("arms", [2, 3])  # eq 21 (m even) and eq 22 (m odd)
def test_Q_maps_actuated_joint_velocities_to_the_load_twist(arms):
    rng = np.random.default_rng(arms)
    for _ in range(20):
        g, D = _chain(arms, rng)
        v_o = rng.normal(size=3)
        qdot = np.concatenate([np.linalg.solve(D[i], v_o) for i in range(arms)])
        for p in range(3 * arms):
            act = RC.actuated_indices(3 * arms, [p])
            Q = RC.passive_joint_jacobian(D, [p])
            assert Q.shape == (3, 3 * arms - 1)
            np.testing.assert_allclose(Q @ qdot[act], v_o, atol=1e-9)  # eq 20
            qp = passive_joint_velocities(D, [p], qdot[act], v_o)
            np.testing.assert_allclose(qp, [qdot[p]], atol=1e-9)  # eq 17 / 19
            F = rng.normal(size=3)
            tau_a = motion_torques_passive(Q, F, np.zeros(3), np.ones(3), np.zeros(3))
            assert abs(tau_a @ qdot[act] - F @ v_o) < 1e-9  # virtual work: the actuated torques apply F


def test_locked_joint_jacobian_on_a_motion_that_keeps_the_joint_still():
    rng = np.random.default_rng(5)
    for _ in range(20):
        g, D = _chain(2, rng)
        for locked in range(6):
            f, j = divmod(locked, 3)
            free = [k for k in range(3) if k != j]
            v_o = D[f][:, free] @ rng.normal(size=2)  # the twists the locked arm can still produce
            qdot = np.concatenate([np.linalg.solve(D[i], v_o) for i in range(2)])
            assert abs(qdot[locked]) < 1e-9
            act = RC.actuated_indices(6, [locked])
            np.testing.assert_allclose(locked_joint_jacobian(D, [locked]) @ qdot[act], v_o, atol=1e-9)  # eq 29-30


def test_squeeze_torques_leave_out_the_passive_joint():
    rng = np.random.default_rng(6)
    g, D = _chain(2, rng)
    beta = rng.normal(size=6)
    tau = squeeze_torques_passive(D, [1], beta)
    assert tau.shape == (5,)
    np.testing.assert_allclose(tau[:2], -D[0][:, [0, 2]].T @ beta[:3])
    np.testing.assert_allclose(tau[2:], -D[1].T @ beta[3:])


def test_rank_deficient_R_p_is_reported_not_a_nan():
    D = np.zeros((2, 3, 3))
    D[:, 2, :] = 1.0
    D[0][:, 1] = 0.0  # the passive column vanishes in both the sum and the alternating sum
    D[1][:, 1] = 0.0
    with pytest.raises(np.linalg.LinAlgError, match="rank deficient"):
        RC.passive_joint_jacobian(D, [1])


def test_reconfigured_jacobian_with_a_passive_and_a_locked_joint():
    """A passive joint on one arm, a locked one on the other: Q (eq 21 on the chain without the locked
    column) maps the actuated velocities of any motion that keeps the locked joint still to v_o."""
    rng = np.random.default_rng(8)
    for _ in range(10):
        g, D = _chain(2, rng)
        for locked in range(3, 6):
            j = locked - 3
            free = [k for k in range(3) if k != j]
            v_o = D[1][:, free] @ rng.normal(size=2)
            qdot = np.concatenate([np.linalg.solve(D[i], v_o) for i in range(2)])
            assert abs(qdot[locked]) < 1e-9
            for passive in range(3):
                act = RC.actuated_indices(6, [passive])
                Q = RC.reconfigured_jacobian(D, [passive], [locked])
                np.testing.assert_allclose(Q @ qdot[act], v_o, atol=1e-9)
                assert np.all(Q[:, act.index(locked)] == 0.0)  # no motion torque for the locked joint
    g, D = _chain(2, rng)
    np.testing.assert_allclose(RC.reconfigured_jacobian(D, [], [2])[:, [0, 1, 3, 4, 5]], locked_joint_jacobian(D, [2]))


def _law_inputs(arms, rng, squeeze_force=5.0, kf=10.0):
    g = default_geometry(PlantConfig(arms=arms))
    x_o = np.array([rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02), rng.uniform(-0.15, 0.15)])
    q = K.cooperative_inverse_kinematics(x_o, g)
    gains = H.design_gains(np.diag([1.0, 1.0, 0.01]), 10.0, 0.7, kf, squeeze_force)
    desired = np.r_[x_o + rng.normal(0, 0.01, 3), np.zeros(6)]
    fixed = (gains, H.LoadModel(0.45, 0.00156), g, 0.05, H.SqueezeReference.make(g, squeeze_force))
    return g, q, desired, fixed


@pytest.mark.parametrize("arms", [2, 3])
def test_passive_joint_law_motion_part_is_eq_24(arms):
    """No squeeze asked or measured, at rest: the §5.2 law's torques are eq 24's Q^T K_p dx_o at the
    actuated joints and zero at the passive one; the squeeze integral stays zero."""
    rng = np.random.default_rng(10 + arms)
    g, q, desired, fixed = _law_inputs(arms, rng, squeeze_force=0.0)
    n = 3 * arms
    D = K.chain_kinematics(q, g).D
    for p in range(n):
        tau, e, x_o, z_next = RC.passive_joint_control(q, np.zeros(n), np.zeros(n), desired, np.zeros(n), *fixed, [p])
        act = RC.actuated_indices(n, [p])
        dx = desired[:3] - x_o
        ref = motion_torques_passive(RC.passive_joint_jacobian(D, [p]), dx, np.zeros(3), fixed[0].kp, fixed[0].kv)
        np.testing.assert_allclose(tau[act], ref, atol=1e-12)
        assert tau[p] == 0.0
        np.testing.assert_allclose(e, 0.0, atol=1e-12)
        np.testing.assert_allclose(z_next, 0.0, atol=1e-12)


def test_passive_joint_law_returns_the_clamped_next_integral():
    rng = np.random.default_rng(12)
    g, q, desired, fixed = _law_inputs(2, rng)
    gains, period = fixed[0], fixed[3]
    z = rng.normal(0, 20.0, 6)  # beyond the clamp (15 N) in some components
    tau, e, _, z_next = RC.passive_joint_control(q, np.zeros(6), rng.normal(0, 5, 6), desired, z, *fixed, [1], [4])
    np.testing.assert_array_equal(z_next, np.clip(z + gains.kf * period * e, -gains.integral_limit, gains.integral_limit))
    assert tau[1] == 0.0 and tau[4] == 0.0  # the passive and the locked joint


@pytest.mark.parametrize("arms", [2, 3])
def test_locked_joint_law_is_the_fault_free_law_without_the_locked_torques(arms):
    """§5.3 (eq 29-32): Q_l^T F with Q_l = D_a / m is D^T F / m without the locked joints' columns."""
    rng = np.random.default_rng(20 + arms)
    g, q, desired, fixed = _law_inputs(arms, rng)
    n = 3 * arms
    inputs = (q, rng.normal(0, 0.5, n), rng.normal(0, 5, n), desired, rng.normal(0, 3, n))
    free = H.hybrid_control(*inputs, *fixed)
    locked = [1, n - 1]
    out = RC.locked_joint_control(*inputs, *fixed, locked)
    act = RC.actuated_indices(n, locked)
    np.testing.assert_array_equal(out[0][act], free[0][act])
    np.testing.assert_array_equal(out[0][locked], 0.0)
    for a, b in zip(out[1:], free[1:], strict=True):
        np.testing.assert_array_equal(a, b)
    # the motion part is eq 31-32's Q_l^T F
    D = K.chain_kinematics(q, g).D
    ck = K.chain_kinematics(q, g)
    F = H.motion_wrench(ck.load_pose(), ck.load_twist(inputs[1]), desired[:3], desired[3:6], desired[6:9], fixed[0], fixed[1])
    np.testing.assert_allclose(locked_joint_jacobian(D, locked).T @ F, np.array(H.motion_torques(D, F))[act], atol=1e-12)
