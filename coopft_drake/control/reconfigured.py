"""Control laws for a chain with a passive (FSJF, §5.2) or locked (LJF, §5.3) joint.

Notation (paper §5.2): the stacked joint vector q of all arms splits into the actuated joints q_a and the
passive (or locked) joints q_p, given as stacked indices. D_i is arm i's load Jacobian (eq 5) and
v_o the load twist. Every function takes the arms' D_i as an (m, 3, 3) array (``ChainKinematics.D``).
The supervisor (coopft_drake/supervisor) switches to these laws; the controller (control/hybrid.py
``HybridController``) applies :func:`passive_joint_control` (§5.2) or :func:`locked_joint_control` (§5.3).
Both build on the fault-free pieces of control/hybrid.py (the desired load wrench F, J^T h, the squeeze
integral) and return, like :func:`~coopft_drake.control.hybrid.hybrid_control`, the next squeeze integral.
"""

import numpy as np

from coopft_drake.control.hybrid import (
    HybridGains,
    LoadModel,
    SqueezeReference,
    hybrid_control,
    motion_wrench,
    squeeze_integral,
    squeeze_torques,
)
from coopft_drake.kinematics.planar import CooperativeGeometry, chain_kinematics, grasp_matrix, rotate_wrenches


def _columns(D: np.ndarray, indices) -> np.ndarray:
    """(3, len(indices)) columns of the stacked [D_1 ... D_m] at the given stacked joint indices."""
    D = np.asarray(D)
    return D.transpose(1, 0, 2).reshape(3, -1)[:, list(indices)]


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
    # one SVD for the rank test and R_p^# (what np.linalg.pinv computes, with its default cutoff)
    u, sv, vt = np.linalg.svd(R_p, full_matrices=False)
    if np.count_nonzero(sv > 1e-9) < R_p.shape[1]:
        raise np.linalg.LinAlgError(f"R_p is rank deficient (passive joints {list(passive)}): Q(q) is undefined")
    large = sv > 1e-15 * np.max(sv)
    inv = np.divide(1.0, sv, where=large, out=sv)
    inv[~large] = 0.0
    R_p_pinv = np.matmul(np.transpose(vt), np.multiply(inv[:, None], np.transpose(u)))
    if m % 2 == 0:
        return (D_a - D_p @ R_p_pinv @ R_a) / m  # eq 21
    return np.linalg.solve(m * np.eye(3) - D_p @ R_p_pinv, D_a - D_p @ R_p_pinv @ R_a)  # eq 22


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


def reachable_squeeze_projector(x_o, J: np.ndarray, geometry: CooperativeGeometry, passive) -> np.ndarray:
    """Orthogonal projector on the squeeze wrenches the actuated joints can still apply (§5.2, eq 28).

    A squeeze wrench h (3m, world axes) adds to zero on the load (G h = 0, eq 3) and, with a passive joint p
    of arm f, also needs no torque there: J_f[:, p]^T h_f = 0. With one passive joint of two arms the
    squeeze subspace shrinks from 3 to 2 dimensions: pure compression along the bar is no longer reachable
    in general, so the desired squeeze is projected here (the "components that are not directly
    controlled" of eq 28 follow from the controlled ones through this projector)."""
    rows = [grasp_matrix(x_o, geometry)]
    n = 3 * geometry.num_arms
    for idx in passive:
        f, j = divmod(int(idx), 3)
        r = np.zeros(n)
        r[3 * f : 3 * f + 3] = J[f][:, j]
        rows.append(r[None, :])
    A = np.vstack(rows)
    _, sv, Vt = np.linalg.svd(A)
    rank = int(np.sum(sv > 1e-9 * sv[0]))
    N = Vt[rank:].T
    return N @ N.T


def passive_joint_control(
    theta,
    theta_dot,
    h_sensor,
    desired,
    z,
    gains: HybridGains,
    load: LoadModel,
    geometry: CooperativeGeometry,
    period: float,
    squeeze: SqueezeReference,
    passive: list,
    locked=(),
    motion_integral=None,
):
    """One tick of the §5.2 law for free-swinging joints ``passive`` (eq 13), with joints ``locked`` (LJF or
    a later fault) held still: their columns drop out of Q (eq 30) and their motor torque is zero.

    Motion (eq 23-24): tau_am = Q^T F, Q(q) by eq 21 (m even) / eq 22 (m odd) (:func:`reconfigured_jacobian`)
    and F the fault-free law's desired load wrench (PD on the load error plus the M_o a_d + b_o
    compensation; with g = 0 on the table the compensation of eq 25/26 reduces to the Q^T b_o inside
    Q^T F; with ``motion_integral``, beyond the paper, F includes that load-pose error integral,
    :func:`~coopft_drake.control.hybrid.motion_integral`). Squeeze (eq 28): the desired squeeze, the
    measured squeeze error and its integral projected on the reachable squeeze subspace
    (:func:`reachable_squeeze_projector`), applied through J^T at q + q̇ T/2; the passive joints get zero
    torque.

    Returns:
        (tau (3m,), squeeze error e (3m,), load pose estimate (3,), next squeeze integral (3m,)) like
        :func:`~coopft_drake.control.hybrid.hybrid_control`. tau uses the integral of the projected P_r z;
        the next integral accumulates e on z itself.

    Raises:
        np.linalg.LinAlgError: Q(q) is undefined (rank-deficient R_p).
    """
    g = geometry
    n = 3 * g.num_arms
    x_d, v_d, a_d = desired[:3], desired[3:6], desired[6:9]
    ck = chain_kinematics(theta, g)
    x_o, v_o = ck.load_pose(), ck.load_twist(theta_dot)
    Q = reconfigured_jacobian(ck.D, passive, locked)
    tau = np.zeros(n)
    tau[actuated_indices(n, passive)] = Q.T @ motion_wrench(x_o, v_o, x_d, v_d, a_d, gains, load, motion_integral)  # eq 23-24
    P_r = reachable_squeeze_projector(x_o, ck.J, g, passive)
    h_sd = P_r @ rotate_wrenches(squeeze.desired_load_frame, x_o[2])
    e = h_sd - P_r @ rotate_wrenches(h_sensor, ck.ee[:, 2])
    z, el = np.asarray(z, dtype=float), e.tolist()
    integral = np.array(squeeze_integral((P_r @ z).tolist(), el, gains, period))
    J_pred = chain_kinematics(np.asarray(theta) + 0.5 * period * np.asarray(theta_dot), g).J
    tau_s = np.array(squeeze_torques(J_pred, P_r @ (h_sd + integral)))  # eq 28
    tau_s[list(passive)] = 0.0
    tau = tau + tau_s
    tau[list(locked)] = 0.0
    return tau, e, x_o, np.array(squeeze_integral(z.tolist(), el, gains, period))


def locked_joint_control(
    theta,
    theta_dot,
    h_sensor,
    desired,
    z,
    gains: HybridGains,
    load: LoadModel,
    geometry: CooperativeGeometry,
    period: float,
    squeeze: SqueezeReference,
    locked: list,
    motion_integral=None,
):
    """One tick of the §5.3 law for locked joints ``locked`` (no passive joint).

    With the locked joints still, ẋ_o = Q_l q̇_a with Q_l = D_a / m (eq 29-30), and the motion torques
    tau_a = Q_l^T F (eq 31-32) are the fault-free D^T F / m without the locked joints' columns: this is
    :func:`~coopft_drake.control.hybrid.hybrid_control` with the locked joints' motor torque dropped (the
    lock holds them). Returns what hybrid_control returns.
    """
    tau, e, x_o, z_next = hybrid_control(
        theta, theta_dot, h_sensor, desired, z, gains, load, geometry, period, squeeze, motion_integral
    )
    tau[list(locked)] = 0.0
    return tau, e, x_o, z_next
