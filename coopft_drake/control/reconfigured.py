"""Control laws for a chain with a passive (FSJF, §5.2) or locked (LJF, §5.3) joint: the pure math.

Notation (paper §5.2): the stacked joint vector q of all arms splits into the actuated joints q_a and the
passive (or locked) joints q_p, given as stacked indices. D_i is arm i's load Jacobian (eq 5) and
v_o the load twist. Every function takes the arms' D_i as an (m, 3, 3) array (``ChainKinematics.D``).
The supervisor (coopft_drake/supervisor) switches to these laws; the controller (control/hybrid.py
``passive_hybrid_control``) applies them through :func:`reconfigured_jacobian`. ``motion_torques_passive``
and ``squeeze_torques_passive`` are the paper's literal eq 24 and eq 28 forms, kept as tested references:
the controller uses Q^T F (eq 24 with the eq 25/26 compensation folded into F) and eq 28 as J^T of the
squeeze wrench projected on the reachable subspace.
"""

import numpy as np


def _columns(D: np.ndarray, indices) -> np.ndarray:
    """(3, len(indices)) columns of the stacked [D_1 ... D_m] at the given stacked joint indices."""
    stacked = np.hstack(list(D))
    return stacked[:, list(indices)]


def actuated_indices(num_joints: int, passive) -> list:
    return [j for j in range(num_joints) if j not in set(passive)]


def partition_load_jacobian(D: np.ndarray, passive) -> tuple:
    """D_a, D_p of eq 15: m v_o = D_a q̇_a + D_p q̇_p (the columns of [D_1 ... D_m])."""
    n = 3 * D.shape[0]
    return _columns(D, actuated_indices(n, passive)), _columns(D, passive)


def alternating_partition(D: np.ndarray, passive) -> tuple:
    """R_a, R_p of eq 17 (m even: R_a q̇_a + R_p q̇_p = 0) and eq 19 (m odd: = v_o), from the
    alternating sum sum_i (-1)^(i+1) D_i q̇_i (eq 16, 18)."""
    signs = np.array([(-1.0) ** i for i in range(D.shape[0])])  # +1 for arm 1, -1 for arm 2, ...
    return partition_load_jacobian(D * signs[:, None, None], passive)


def passive_joint_jacobian(D: np.ndarray, passive) -> np.ndarray:
    """Q(q) with v_o = Q q̇_a (eq 20): eq 21 for m even, eq 22 for m odd, R_p^# the pseudo-inverse.

    Raises:
        np.linalg.LinAlgError: R_p is rank deficient (the configurations Liu et al. 1999 exclude); the
            caller must not use Q there (brake and report).
    """
    m = D.shape[0]
    D_a, D_p = partition_load_jacobian(D, passive)
    R_a, R_p = alternating_partition(D, passive)
    if np.linalg.matrix_rank(R_p, tol=1e-9) < R_p.shape[1]:
        raise np.linalg.LinAlgError(f"R_p is rank deficient (passive joints {list(passive)}): Q(q) is undefined")
    R_p_pinv = np.linalg.pinv(R_p)
    if m % 2 == 0:
        return (D_a - D_p @ R_p_pinv @ R_a) / m  # eq 21
    return np.linalg.solve(m * np.eye(3) - D_p @ R_p_pinv, D_a - D_p @ R_p_pinv @ R_a)  # eq 22


def passive_joint_velocities(D: np.ndarray, passive, qdot_a: np.ndarray, v_o: np.ndarray | None = None) -> np.ndarray:
    """q̇_p from the actuated joint velocities: eq 17 (m even) or eq 19 (m odd, needs v_o)."""
    R_a, R_p = alternating_partition(D, passive)
    rhs = -R_a @ qdot_a if D.shape[0] % 2 == 0 else v_o - R_a @ qdot_a
    return np.linalg.pinv(R_p) @ rhs


def motion_torques_passive(Q: np.ndarray, dx: np.ndarray, dv: np.ndarray, kp: np.ndarray, kv: np.ndarray) -> np.ndarray:
    """tau_am = Q^T (T^-1 K_p dx_o + K_v dv_o), eq 24 (T = I in the plane)."""
    return Q.T @ (kp * dx + kv * dv)


def squeeze_torques_passive(D: np.ndarray, passive, beta_s: np.ndarray) -> np.ndarray:
    """tau_as = -D_sa^T beta_s, eq 28: D_sa = blockdiag(D_a1, ..., D_am), each D_ai arm i's actuated
    columns; beta_s (3m) the squeeze forces each arm should apply (sign as in the paper).

    Returns the torques of the actuated joints, in stacked order."""
    out = []
    for i in range(D.shape[0]):
        cols = [k for k in range(3) if 3 * i + k not in set(passive)]
        out.append(-D[i][:, cols].T @ beta_s[3 * i : 3 * i + 3])
    return np.concatenate(out)


def locked_joint_jacobian(D: np.ndarray, locked) -> np.ndarray:
    """Q_l = D_a / m, eq 30: with the locked joints still, ẋ_o = Q_l q̇_a (eq 29)."""
    return partition_load_jacobian(D, locked)[0] / D.shape[0]


def reconfigured_jacobian(D: np.ndarray, passive, locked=()) -> np.ndarray:
    """Q(q) for passive joints ``passive`` when joints ``locked`` are also held still: eq 21/22 on the
    chain without the locked joints (their columns of D are zero since q̇_l = 0; Q keeps a zero column
    there, so Q^T F gives them no torque). With no passive joint it is eq 30's Q_l = D_a / m (zero
    columns at the locked joints); with no locked joint, eq 21/22.

    Raises:
        np.linalg.LinAlgError: R_p rank deficient (see :func:`passive_joint_jacobian`).
    """
    D = np.array(D, dtype=float)
    for idx in locked:
        f, j = divmod(int(idx), 3)
        D[f][:, j] = 0.0
    if not list(passive):
        return np.hstack(list(D)) / D.shape[0]
    return passive_joint_jacobian(D, passive)
