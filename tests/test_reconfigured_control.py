"""Passive- and locked-joint control math (§5.2 eq 13-28, §5.3 eq 29-32) on consistent closed chains."""

import numpy as np
import pytest

from coopft_drake.control import reconfigured as RC
from coopft_drake.kinematics import planar as K
from coopft_drake.plant.cooperative import default_geometry
from coopft_drake.scenario import PlantConfig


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
            qp = RC.passive_joint_velocities(D, [p], qdot[act], v_o)
            np.testing.assert_allclose(qp, [qdot[p]], atol=1e-9)  # eq 17 / 19
            F = rng.normal(size=3)
            tau_a = RC.motion_torques_passive(Q, F, np.zeros(3), np.ones(3), np.zeros(3))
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
            np.testing.assert_allclose(RC.locked_joint_jacobian(D, [locked]) @ qdot[act], v_o, atol=1e-9)  # eq 29-30


def test_squeeze_torques_leave_out_the_passive_joint():
    rng = np.random.default_rng(6)
    g, D = _chain(2, rng)
    beta = rng.normal(size=6)
    tau = RC.squeeze_torques_passive(D, [1], beta)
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
    np.testing.assert_allclose(RC.reconfigured_jacobian(D, [], [2])[:, [0, 1, 3, 4, 5]], RC.locked_joint_jacobian(D, [2]))
