"""The per-tick kernels against their plain numpy references: the FDI's Mahalanobis distance (one
eigendecomposition instead of cond + solve / pinv), Q(q) of eq 21/22 (one SVD for the rank test and
R_p^#), and the controller's read of the ``controller_mode`` record."""

import numpy as np
import pytest

from coopft_drake.control import reconfigured as RC
from coopft_drake.control.modes import JointStatus, Phase, controller_mode, encode_mode, mode_fields
from coopft_drake.fdi.kinematic_statistics import _mahalanobis


def mahalanobis_reference(d, C):
    """sqrt(d^T C^-1 d) by a solve when C is well conditioned, else through the pseudo-inverse."""
    try:
        if np.linalg.cond(C) < 1e8:
            return float(np.sqrt(max(d @ np.linalg.solve(C, d), 0.0)))
    except np.linalg.LinAlgError:
        pass
    return float(np.sqrt(max(d @ np.linalg.pinv(C, rcond=1e-9, hermitian=True) @ d, 0.0)))


@pytest.mark.parametrize("rank", [3, 2, 1])
def test_mahalanobis_agrees_with_solve_and_pinv(rank):
    rng = np.random.default_rng(rank)
    for _ in range(200):
        J = rng.normal(size=(3, rank)) * rng.uniform(1e-3, 1.0)
        C = 1e-6 * (J @ J.T)
        d = J @ rng.normal(size=rank) * 1e-3 + (rng.normal(size=3) * 1e-3 if rank == 3 else 0.0)
        ref = mahalanobis_reference(d, C)
        assert _mahalanobis(d, C) == pytest.approx(ref, rel=1e-7, abs=1e-9)


def test_mahalanobis_edge_cases():
    assert _mahalanobis(np.ones(3), np.zeros((3, 3))) == 0.0
    assert np.isnan(_mahalanobis(np.array([np.nan, 0.0, 0.0]), np.eye(3)))
    C = np.eye(3)
    C[0, 0] = np.nan
    assert _mahalanobis(np.ones(3), C) == mahalanobis_reference(np.ones(3), C)


def passive_joint_jacobian_reference(D, passive):
    m = D.shape[0]
    D_a, D_p = RC.partition_load_jacobian(D, passive)
    R_a, R_p = RC.alternating_partition(D, passive)
    if np.linalg.matrix_rank(R_p, tol=1e-9) < R_p.shape[1]:
        raise np.linalg.LinAlgError("rank deficient")
    R_p_pinv = np.linalg.pinv(R_p)
    if m % 2 == 0:
        return (D_a - D_p @ R_p_pinv @ R_a) / m
    return np.linalg.solve(m * np.eye(3) - D_p @ R_p_pinv, D_a - D_p @ R_p_pinv @ R_a)


def test_passive_joint_jacobian_is_the_numpy_pinv_form_bit_for_bit():
    rng = np.random.default_rng(0)
    for k in range(300):
        m = 2 + k % 2
        D = rng.normal(size=(m, 3, 3))
        D[:, 2, :] = 1.0
        passive = [int(rng.integers(0, 3 * m))] if k % 3 else [0, 4]
        np.testing.assert_array_equal(RC.passive_joint_jacobian(D, passive), passive_joint_jacobian_reference(D, passive))
    D = np.zeros((2, 3, 3))
    with pytest.raises(np.linalg.LinAlgError):
        RC.passive_joint_jacobian(D, [1])


def test_stacked_columns_are_hstack_columns():
    D = np.arange(2 * 9, dtype=float).reshape(2, 3, 3)
    np.testing.assert_array_equal(RC._columns(D, [0, 2, 4, 5]), np.hstack(list(D))[:, [0, 2, 4, 5]])


def test_mode_fields_read_what_controller_mode_views():
    status = [JointStatus.HEALTHY, JointStatus.PASSIVE, 0, 0, JointStatus.LOCKED, 0]
    v = encode_mode(Phase.TESTING, status, [0.0, 1.0, 0.0, 0.0, 0.0, -0.5])
    phase, st, test = mode_fields(v)
    view = controller_mode(v)
    assert phase is Phase.TESTING and int(view.phase) == phase
    assert st == view.status.tolist() and test == view.test_torque.tolist()
