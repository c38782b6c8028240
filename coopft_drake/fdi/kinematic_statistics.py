"""The statistics and estimates of the kinematic FDI (paper §4.1, eq 6–9) and its noise model.

Pure math on the arms' load Jacobians D_i (eq 5), used by :mod:`coopft_drake.fdi.kinematic` every tick:
the disagreement of two arms' load estimates (eq 6 for poses, eq 9 for twists) and the fault-free
tick's fast path over every arm pair, the sensitivity of an estimate to every reading when some are
substituted (§5.1), the eq 7 re-estimate of one joint, and the noise model (sigma_q, sigma_v) calibrated
on fault-free readings, with sigma_v widened while the chain accelerates.
"""

import math

import numpy as np

from coopft_drake.kinematics.planar import (
    CooperativeGeometry,
    arm_kinematics_terms,
    arm_load_twist,
    chain_kinematics,
    load_jacobian_rows,
    wrap_angle,
    wrap_float,
)


def reading_noise(resolution: float, noise_std: float, period: float) -> tuple:
    """(sigma_q, sigma_v) of the readings: additive noise plus uniform quantization, and a one-sample
    difference of two such angles over ``period``."""
    sq = float(np.sqrt(noise_std**2 + resolution**2 / 12.0))
    return sq, float(np.sqrt(2.0) * sq / period)


def lagged_velocity_sigma(
    sigma_v: float, sigma_q: float, theta, recent, period: float, lag: float, k: float, floor: float = 0.0
) -> float:
    """sigma_v of the velocity test (eq 9) while the chain accelerates (beyond the paper, whose Euclidean
    gamma_v1 = 1.5 rad/s dwarfs the effect).

    A velocity estimated from the encoder (the adaptive filter's end-fit) lags the motion by up to half a
    period of its acceleration, and the joints' filter windows differ, so under a large acceleration (an
    FSJF's swing) the arms' twists (eq 5) disagree although every reading is right. What reaches the
    disagreement is a small share of the lag: ``lag`` periods of the acceleration. The acceleration comes
    from the angle readings, which a velocity fault leaves alone: the largest second difference
    a = max_j |theta_k - 2 theta_k-1 + theta_k-2| / T^2 (steps wrapped) of the joints with three finite
    angles. Its noise has std sqrt(6) sigma_q / T^2; the part above ``k`` of those, and above ``floor``
    [rad/s^2], is the excess e, and

        sigma = sqrt(sigma_v^2 + (lag T e)^2).

    Args:
        theta: (3m,) this tick's angles (non-finite: skipped, e.g. a declared JPF's reading).
        recent: (2, 3m) the angles one and two ticks before (NaN: not yet known), or None.
        period: T [s]; lag [periods] and period <= 0 give sigma_v.
    """
    if recent is None or lag <= 0.0 or period <= 0.0:
        return sigma_v
    theta, recent = np.asarray(theta, dtype=float), np.asarray(recent, dtype=float)
    second = wrap_angle(theta - recent[0]) - wrap_angle(recent[0] - recent[1])  # (an eq 7 angle is wrapped)
    second = second[np.isfinite(second)]
    if not len(second):
        return sigma_v
    excess = float(np.max(np.abs(second))) / period**2 - max(k * math.sqrt(6.0) * sigma_q / period**2, floor)
    if excess <= 0.0:
        return sigma_v
    return math.hypot(sigma_v, lag * period * excess)


CALIBRATION_TAIL = 0.9
"""A calibration keeps the largest fault-free statistic it saw below this fraction of ``k_detect``: the
readings are not exactly Gaussian (quantization, the velocity filter's lag under acceleration, plant
effects), so the chi-square fit alone could leave the tail above the threshold."""


def calibrate_reading_noise(positions, velocities, geometry: CooperativeGeometry, k_detect: float) -> dict:
    """The kinematic FDI's noise model (sigma_q, sigma_v) from fault-free readings, never from the
    simulator's settings (eq 6 and eq 9 statistics under unit noise).

    For every tick and arm pair (a, b) the unit-noise statistic s^2 = d^T (D_a D_a^T + D_b D_b^T)^-1 d
    of the pose (twist) disagreement d is sigma^2 chi^2_3 under the model, so sigma^2 = mean(s^2) / 3;
    then sigma is raised where needed so that the largest fault-free statistic stays below
    CALIBRATION_TAIL * k_detect.

    Args:
        positions, velocities: (N, 3m) measured joint angles and velocity estimates of fault-free runs.

    Returns:
        {"sigma_q", "sigma_v", "samples", "chi2_sigma_q", "chi2_sigma_v", "tail_q", "tail_v"}: the
        chosen values, the chi-square fits and the largest unit-noise statistic of each.
    """
    P = np.asarray(positions, dtype=float)
    V = np.asarray(velocities, dtype=float)
    m = geometry.num_arms
    sq, sv = [], []
    for q, qd in zip(P, V, strict=True):
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            continue
        ck = chain_kinematics(q, geometry)
        D = ck.D.tolist()
        tw = [arm_load_twist(D[a], *qd[3 * a : 3 * a + 3]) for a in range(m)]
        for a in range(m):
            for b in range(a + 1, m):
                dp = ck.phi[a] - ck.phi[b]
                dp[2] = wrap_float(dp[2])
                sq.append(independent_disagreement(dp, D[a], D[b], 1.0) ** 2)
                sv.append(independent_disagreement([tw[a][i] - tw[b][i] for i in range(3)], D[a], D[b], 1.0) ** 2)
    if not sq:
        raise ValueError("no finite fault-free readings to calibrate the kinematic FDI on")
    out = {"samples": len(sq)}
    for name, s2 in (("q", np.array(sq)), ("v", np.array(sv))):
        chi2 = float(np.sqrt(s2.mean() / 3.0))
        tail = float(np.sqrt(s2.max()))
        out[f"chi2_sigma_{name}"] = chi2
        out[f"tail_{name}"] = tail
        out[f"sigma_{name}"] = max(chi2, tail / (CALIBRATION_TAIL * k_detect))
    return out


def disagreement(d: np.ndarray, J_d: np.ndarray, sigma: float, gamma: float | None) -> float:
    """Eq 6 (poses) / eq 9 (twists): how far two arms' estimates disagree.

    Args:
        d: the difference of the two estimates.
        J_d: (3, 3m) its sensitivity to every reading (see :func:`estimate_jacobians`).
        sigma: std of one reading.
        gamma: the paper's Euclidean threshold; None = the noise-based statistic.

    Returns:
        The Mahalanobis distance sqrt(d^T C^+ d) with C = sigma^2 J_d J_d^T (directions the substitutions
        pin exactly, such as the orientation after a JPF is replaced, drop out of C^+); with ``gamma`` the
        paper's ||d|| / gamma.
    """
    if gamma is not None:
        return float(np.linalg.norm(d) / gamma)
    C = sigma**2 * (J_d @ J_d.T)
    return _mahalanobis(d, C)


def _mahalanobis(d: np.ndarray, C: np.ndarray) -> float:
    """sqrt(d^T C^+ d) for a symmetric positive semi-definite C, from one eigendecomposition: directions
    whose variance is below 1e-9 of the largest (pinned by substitutions) drop out, as in
    ``np.linalg.pinv(C, rcond=1e-9, hermitian=True)``; a well-conditioned C keeps every direction, so this
    is d^T C^-1 d. A non-finite C goes through that pseudo-inverse itself."""
    if not np.isfinite(C).all():
        return float(np.sqrt(max(d @ np.linalg.pinv(C, rcond=1e-9, hermitian=True) @ d, 0.0)))
    w, V = np.linalg.eigh(C)
    a = np.abs(w)
    keep = a > 1e-9 * a.max()
    y = (V.T @ d)[keep]
    return float(np.sqrt(max(float(np.sum(y * y / w[keep])), 0.0)))


def _covariance(Da, Db, sigma2: float) -> list:
    """The 3x3 C = sigma^2 (D_a D_a^T + D_b D_b^T) on floats, from the rows of D_a and D_b."""
    c = [[0.0] * 3 for _ in range(3)]
    for i in range(3):
        ai, bi = Da[i], Db[i]
        for k in range(i, 3):
            ak, bk = Da[k], Db[k]
            v = sigma2 * (ai[0] * ak[0] + ai[1] * ak[1] + ai[2] * ak[2] + bi[0] * bk[0] + bi[1] * bk[1] + bi[2] * bk[2])
            c[i][k] = c[k][i] = v
    return c


def independent_disagreement(d, Da, Db, sigma2: float) -> float:
    """Eq 6 (poses) / eq 9 (twists) for two arms with no substituted reading: sqrt(d^T C^-1 d) with
    C = sigma^2 (D_a D_a^T + D_b D_b^T) (the arms' estimates are independent).

    Args:
        d: (3,) difference of the two estimates.
        Da, Db: the rows of D_a and D_b (sequences of three 3-vectors).
        sigma2: variance of one reading.

    The symmetric 3x3 solve is written out by cofactors on floats (this runs for every arm pair at every
    tick). An ill-conditioned C (the arms at a singularity) goes through :func:`_mahalanobis`'s
    pseudo-inverse, as the general test does.
    """
    c = _covariance(Da, Db, sigma2)
    c00, c01, c02, c11, c12, c22 = c[0][0], c[0][1], c[0][2], c[1][1], c[1][2], c[2][2]
    A00, A01, A02 = c11 * c22 - c12 * c12, c02 * c12 - c01 * c22, c01 * c12 - c02 * c11
    A11, A12, A22 = c00 * c22 - c02 * c02, c01 * c02 - c00 * c12, c00 * c11 - c01 * c01
    det = c00 * A00 + c01 * A01 + c02 * A02
    if not det > 1e-10 * c00 * c11 * c22:
        return _mahalanobis(np.asarray(d, dtype=float), np.array(c))
    d0, d1, d2 = d
    q = d0 * (A00 * d0 + A01 * d1 + A02 * d2) + d1 * (A01 * d0 + A11 * d1 + A12 * d2) + d2 * (A02 * d0 + A12 * d1 + A22 * d2)
    return math.sqrt(max(q / det, 0.0))


def estimate_jacobians(D: np.ndarray, substituted: dict, refs: list) -> np.ndarray:
    """(m, 3, 3m): sensitivity of each arm's load estimate (pose by eq 4 or twist by eq 5) to every reading.

    An arm's own estimate moves with its readings through D_a (eq 5). A joint j replaced by its eq 7
    estimate (psi_j = reference orientation - the arm's other joints + constants) moves with the arm's
    other joints k as D_a[:, k] - D_a[:, j] and with each joint of the reference arms ``refs`` as
    D_a[:, j] / len(refs) (the reference orientation is their mean; the angle row of D is [1 1 1]).

    Args:
        substituted: arm -> the joint (0..2) replaced in that arm.
    """
    m = D.shape[0]
    E = np.zeros((m, 3, 3 * m))
    for a in range(m):
        if a not in substituted:
            E[a][:, 3 * a : 3 * a + 3] = D[a]
            continue
        j = substituted[a]
        for k in range(3):
            if k != j:
                E[a][:, 3 * a + k] = D[a][:, k] - D[a][:, j]
        share = (D[a][:, j] / len(refs))[:, None]
        for r in refs:
            E[a][:, 3 * r : 3 * r + 3] += share
    return E


def joint_position_estimate(theta_f: np.ndarray, j: int, x_o_hat: np.ndarray, base: np.ndarray, grasp: np.ndarray) -> float:
    """psi_j, eq 7 (planar revolute arm): the angle of joint j that gives arm f the load orientation of
    ``x_o_hat``, from the arm's other measured joints."""
    others = float(np.sum(theta_f) - theta_f[j])
    return float(wrap_angle(x_o_hat[2] + grasp[2] - base[2] - others))


def joint_velocity_estimate(thetadot_f: np.ndarray, j: int, v_o_hat: np.ndarray) -> float:
    """The velocity analogue of eq 7 used by eq 9: the angular row of D_f is [1 1 1], so
    qdot_j = omega_o - sum of the arm's other joint velocities."""
    return float(v_o_hat[2] - (np.sum(thetadot_f) - thetadot_f[j]))


def fault_free_statistics(theta, theta_dot, geometry: CooperativeGeometry, cfg):
    """(pose statistic, twist statistic) of eq 6 and eq 9, in units of ``k_detect``, when no reading is
    declared faulty and no arm pair comes near firing; None otherwise (the general path then decides).

    The per-tick fast path of :func:`coopft_drake.fdi.kinematic.kinematic_fdi_step` (``cfg`` its
    KinematicFdiConfig: sigma_q, sigma_v, k_detect): every pair's statistic is the one the general path
    computes (:func:`independent_disagreement`), so a tick it clears is one the general path would pass
    unchanged.
    """
    terms = arm_kinematics_terms(theta, geometry)
    td = theta_dot.tolist() if isinstance(theta_dot, np.ndarray) else list(theta_dot)
    m = len(terms)
    one = (1.0, 1.0, 1.0)
    D = [(*load_jacobian_rows(t), one) for t in terms]
    twists = [arm_load_twist(D[a], td[3 * a], td[3 * a + 1], td[3 * a + 2]) for a in range(m)]
    sp, sv = 0.0, 0.0
    s2p, s2v = cfg.sigma_q**2, cfg.sigma_v**2
    clear = cfg.k_detect
    for a in range(m):
        pa, va = terms[a][1], twists[a]
        for b in range(a + 1, m):
            pb, vb = terms[b][1], twists[b]
            p = independent_disagreement((pa[0] - pb[0], pa[1] - pb[1], wrap_float(pa[2] - pb[2])), D[a], D[b], s2p)
            v = independent_disagreement((va[0] - vb[0], va[1] - vb[1], va[2] - vb[2]), D[a], D[b], s2v)
            if not (p <= clear and v <= clear):  # above the threshold, or NaN: the general path decides
                return None
            sp, sv = max(sp, p), max(sv, v)
    return sp / cfg.k_detect, sv / cfg.k_detect
