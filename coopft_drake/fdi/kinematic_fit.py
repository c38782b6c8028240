"""Joint least-squares fit of the declared readings on the closure equations (eq 4, 5) and the detection
and isolation tests built on it: the kinematic FDI beyond one sensor fault at a time.

Beyond the paper. Tinós, Terra & Bergerman (§4, §4.1, §5.1) consider one fault at a time: a declared
joint is replaced by its eq 7 estimate from the *other* arms' load pose, and eq 6-9 run on the result.
A second sensor fault then breaks eq 7: with m = 2, once arm A's joint is pinned to arm B's orientation,
a fault on B moves A's replacement along with it (eq 7 from A back to B is circular), and when both arms
carry a declared joint no arm is healthy. This module replaces the per-arm eq 7 by one fit on the whole
closed chain:

    every arm implies the same load pose (eq 4) and twist (eq 5): phi_a(q_a) = x_o and D_a q̇_a = v_o,

3m equations in the load's 3 unknowns and the |S| unknown true values of the declared readings S (the
other readings are measured with noise sigma). Arm a's estimate moves with its own readings through D_a
(eq 5), so its noise has covariance sigma^2 D_a D_a^T and the generalized least-squares residual of arm a
is the joint-space correction D_a^-1 (phi_a(q_a) - x_o): what its readings would have to change by to
agree with x_o. The fit

    min over x_o, q_S of  sum_a || D_a^-1 (phi_a(q_a) - x_o) ||^2 / sigma^2          (positions)
    min over v_o, q̇_S of sum_a || q̇_a - D_a^-1 v_o ||^2 / sigma^2                  (velocities)

(a declared reading is free, so its column of the residual's Jacobian is a unit vector and it absorbs its
own residual) is solved by Gauss-Newton (positions, nonlinear, D_a re-evaluated each iteration) or in one
linear step (velocities, D_a at the corrected positions). Its minimum is chi-square with
dof = 3(m-1) - |S| degrees of freedom under the noise model: the eq 6/9 detection test of the readings
left (units of sigma, as the pairwise tests). A new faulty reading c is isolated (eq 8/9) when fitting
S + {c} explains the disagreement (its chi-square is below k_isolate^2) and no other candidate does; this
needs 3(m-1) - |S| - 1 >= 1. For |S| = 1 the fit reduces to eq 7 (the orientation row pins the declared
joint exactly) plus the arms' position rows, which is why :mod:`coopft_drake.fdi.kinematic` keeps eq 7
for a single declared reading. The covariance of the fitted values is sigma^2 (J^T J)^-1, J the
residual's Jacobian w.r.t. (x_o, q_S) (the linearization around the fit).
"""

from dataclasses import dataclass

import numpy as np

from coopft_drake.kinematics.planar import CooperativeGeometry, chain_kinematics, mean_load_pose, wrap_angle

ISOLATION_MARGIN = 4.0
"""During the first samples of an alarm the runner-up's mean squared residual must exceed this many
k_isolate^2 (twice the isolation distance) for the best joint to be declared."""
ISOLATION_SETTLED = 3
"""From this many samples of an alarm on, a single joint passing the isolation test is declared."""
FIT_ITERATIONS = 8
"""Gauss-Newton iterations of the position fit at most (it converges in 2-3 from the last tick's values)."""
FIT_TOLERANCE = 1e-12
"""[rad] the position fit stops when no unknown moves more than this."""


@dataclass(frozen=True)
class ClosureFit:
    """The fit of the declared readings on the closure equations.

    Attributes:
        values: (3m,) the readings with every fitted one replaced by its estimate.
        load: (3,) the fitted load pose (positions) or twist (velocities).
        estimates: (m, 3) every arm's load estimate at ``values`` (eq 4 or eq 5).
        chi2: the minimum, in units of sigma^2 (chi-square with ``dof`` degrees of freedom).
        dof: 3(m-1) minus the number of fitted readings.
        std: (3m,) standard deviation of each fitted value (zero for the measured ones).
        angle: positions (the third component of a load estimate an angle) rather than velocities.
    """

    values: np.ndarray
    load: np.ndarray
    estimates: np.ndarray
    chi2: float
    dof: int
    std: np.ndarray
    angle: bool = True

    @property
    def statistic(self) -> float:
        """sqrt(chi2): the detection statistic in units of the reading noise."""
        return float(np.sqrt(max(self.chi2, 0.0)))

    def spread(self) -> float:
        """The paper's Euclidean form: the largest distance between two arms' estimates at the fit."""
        e, m = self.estimates, self.estimates.shape[0]
        d = [_difference(e[a], e[b], self.angle) for a in range(m) for b in range(a + 1, m)]
        return float(max((np.linalg.norm(v) for v in d), default=0.0))


def _difference(a, b, angle: bool) -> np.ndarray:
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    if angle:
        d[..., 2] = wrap_angle(d[..., 2])
    return d


def _inverses(D: np.ndarray) -> np.ndarray:
    try:
        inv = np.linalg.inv(D)
        if np.all(np.isfinite(inv)):
            return inv
    except np.linalg.LinAlgError:
        pass
    return np.linalg.pinv(D)  # an arm at a singularity: the least-squares correction


def fit_closure(values, fitted, evaluate, sigma: float, *, angle: bool, initial=None, iterations=FIT_ITERATIONS):
    """The fit of the module docstring on one kind of reading.

    Args:
        values: (3m,) readings (a fitted one may be anything, non-finite included).
        fitted: (3m,) bool, the readings to estimate (S).
        evaluate: q -> ((m, 3) the arms' load estimates, (m, 3, 3) their D_a) at readings q.
        sigma: std of one reading.
        angle: positions (the third component an angle, wrapped) rather than velocities.
        initial: (3m,) starting values for the fitted readings (e.g. the last tick's fit); non-finite
            entries fall back to ``values``, then to 0.
        iterations: Gauss-Newton iterations at most (1 for the linear velocity fit).

    Returns:
        A :class:`ClosureFit`, or None when the fitted readings are not observable (dof < 0, a rank-
        deficient Jacobian) or a measured reading is non-finite.
    """
    v = np.array(values, dtype=float)
    fitted = np.asarray(fitted, dtype=bool)
    n = v.size
    m = n // 3
    idx = np.flatnonzero(fitted)
    k = idx.size
    dof = n - 3 - k
    if dof < 0 or not np.all(np.isfinite(v[~fitted])):
        return None
    if initial is not None:
        init = np.asarray(initial, dtype=float)
        use = fitted & np.isfinite(init)
        v[use] = init[use]
    v[~np.isfinite(v)] = 0.0
    est, D = evaluate(v)
    free = [a for a in range(m) if not fitted[3 * a : 3 * a + 3].any()] or list(range(m))
    x = np.array(mean_load_pose(est[free].tolist())) if angle else est[free].mean(axis=0)

    def residual(v_, x_):
        est_, D_ = evaluate(v_)
        Dinv = _inverses(D_)
        r_ = np.einsum("aij,aj->ai", Dinv, _difference(est_, x_, angle)).reshape(n)
        J_ = np.zeros((n, 3 + k))
        J_[:, :3] = -Dinv.reshape(n, 3)
        J_[idx, 3 + np.arange(k)] = 1.0
        return float(r_ @ r_), r_, J_, est_

    cost, r, J, est = residual(v, x)
    for _ in range(iterations):
        du, _, rank, _ = np.linalg.lstsq(J, -r, rcond=1e-10)
        if rank < 3 + k:
            return None
        step = 1.0
        for _ in range(6):  # a halving line search keeps the nonlinear (position) fit descending
            v_new = v.copy()
            v_new[idx] += step * du[3:]
            x_new = x + step * du[:3]
            trial = residual(v_new, x_new)
            if trial[0] <= cost or iterations == 1:
                break
            step *= 0.5
        else:
            break  # no descent: at the minimum to rounding
        v, x = v_new, x_new
        cost, r, J, est = trial
        if np.max(np.abs(step * du)) < FIT_TOLERANCE:
            break
    if angle:
        v[idx] = wrap_angle(v[idx])
        x[2] = float(wrap_angle(x[2]))
    std = np.zeros(n)
    JtJ = J.T @ J
    try:
        std[idx] = sigma * np.sqrt(np.clip(np.diag(np.linalg.inv(JtJ))[3:], 0.0, None))
    except np.linalg.LinAlgError:
        return None
    return ClosureFit(v, x, est, cost / sigma**2, dof, std, angle)


def fit_positions(theta, fitted, geometry: CooperativeGeometry, sigma: float, initial=None):
    """:func:`fit_closure` on joint angles: phi_a(q_a) = x_o for every arm (eq 4)."""

    def evaluate(q):
        ck = chain_kinematics(q, geometry)
        return ck.phi, ck.D

    return fit_closure(theta, fitted, evaluate, sigma, angle=True, initial=initial)


def fit_velocities(theta_dot, fitted, D: np.ndarray, sigma: float):
    """:func:`fit_closure` on joint velocities: D_a q̇_a = v_o for every arm (eq 5), D_a (m, 3, 3) at the
    corrected joint angles; linear, so one step."""

    def evaluate(qd):
        return np.einsum("aij,aj->ai", D, np.reshape(qd, (-1, 3))), D

    return fit_closure(theta_dot, fitted, evaluate, sigma, angle=False, iterations=1)


def sequential_decision(candidates, evidence, count, n: int, k_isolate_paper: bool = False):
    """Isolation (eq 8 / 9) over the samples of one alarm, shared by the eq 7 and the fit tests.

    ``candidates``: (score2, index, replacement) with score2 the candidate's squared residual in units of
    the isolation threshold. The paper's form (``k_isolate_paper``, Euclidean gammas) accepts the best
    passing candidate on one sample. Otherwise each candidate's score2 is summed in ``evidence`` from the
    first sample of an alarm; a fault is declared when exactly one candidate's mean is below 1 (and, in
    the first ISOLATION_SETTLED samples, the runner-up's is above ISOLATION_MARGIN). While a fault is
    small several joints may each explain one sample within the noise; their means separate as samples
    accumulate (beyond the paper, whose (8) accepts the first joint that passes, on one sample).

    Returns ((index, replacement) or None, new evidence (n,), new count).
    """
    if k_isolate_paper:
        passing = [c for c in candidates if c[0] < 1.0]
        if passing:
            best = min(passing, key=lambda c: c[0])
            return (best[1], best[2]), np.zeros(n), 0
        return None, np.zeros(n), 0
    new_evidence = np.array(evidence, dtype=float)
    new_count = int(count) + 1
    for score2, idx, _ in candidates:
        new_evidence[idx] += score2
    mean = {idx: new_evidence[idx] / new_count for _, idx, _ in candidates}
    accepted = [c for c in candidates if mean[c[1]] < 1.0]
    if len(accepted) == 1:
        # Early in an alarm, also ask the runner-up to be clearly out (ISOLATION_MARGIN) before deciding.
        rivals = [mean[c[1]] for c in candidates if c is not accepted[0]]
        if new_count >= ISOLATION_SETTLED or not rivals or min(rivals) >= ISOLATION_MARGIN:
            return (accepted[0][1], accepted[0][2]), np.zeros(n), 0
    return None, new_evidence, new_count


def isolate_by_fit(fit, declared, gamma2, k_isolate: float, evidence, count):
    """Isolation of a new faulty reading given the declared set S (beyond the paper, see the module).

    Every reading c not in S is a candidate: ``fit(S + {c})`` (a :class:`ClosureFit` or None) is its
    explanation, scored by its chi-square / k_isolate^2 (with the paper's ``gamma2``: its
    :meth:`ClosureFit.spread`^2 / gamma2^2). Candidates whose fit leaves no degree of freedom cannot be
    told apart and are left out. Returns (:func:`sequential_decision`'s result with the whole fitted
    reading vector as the replacement).
    """
    declared = np.asarray(declared, dtype=bool)
    n = declared.size
    candidates = []
    for c in np.flatnonzero(~declared):
        mask = declared.copy()
        mask[c] = True
        f = fit(mask)
        if f is None or f.dof < 1:
            continue
        score2 = f.chi2 / k_isolate**2 if gamma2 is None else f.spread() ** 2 / gamma2**2
        candidates.append((score2, int(c), f.values))
    return sequential_decision(candidates, evidence, count, n, gamma2 is not None)


def fit_test_and_isolate(base, fit, declared, sigma, gamma1, gamma2, cfg, evidence, count):
    """Detection (eq 6 / 9 on the fit of S, ``base``) then :func:`isolate_by_fit`; ``cfg`` gives k_detect
    and k_isolate (``sigma`` is already in the fits).

    Returns (statistic in units of the threshold, (index, fitted readings) or None, evidence, count).
    """
    n = np.asarray(declared).size
    if base is None or base.dof < 1:
        return 0.0, None, np.zeros(n), 0  # nothing left to test the readings with
    stat = base.statistic / cfg.k_detect if gamma1 is None else base.spread() / gamma1
    if not stat > 1.0:
        return float(stat), None, np.zeros(n), 0
    found, ev, cnt = isolate_by_fit(fit, declared, gamma2, cfg.k_isolate, evidence, count)
    return float(stat), found, ev, cnt
