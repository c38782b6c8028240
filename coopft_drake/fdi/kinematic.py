"""Kinematic FDI of joint position (JPF) and velocity (JVF) sensor faults (paper §4.1, eq 6–9, §5.1).

Every arm of the closed chain gives its own estimate of the load pose (eq 4) and twist (eq 5); a wrong
reading makes its arm disagree with the others. Per tick, in the paper's order:

1. non-finite readings are faults of their channel by inspection;
2. JPF: detect a pose disagreement (eq 6), re-estimate each joint of the suspect arm from the others'
   load pose (eq 7: psi_j = load orientation + grasp angle - base yaw - sum of the arm's other joints),
   and isolate the joint whose re-estimate makes the arm agree again (eq 8);
3. JVF: the same with twists (eq 9), on velocities already corrected for any JPF (a JPF corrupts the
   derived velocity of its joint too). Before it, beyond the paper, two tests of single readings: the
   velocity increment test (:mod:`.increment`: a reading the encoder filter made agrees with its joint's
   last angle increment) and the standstill test (:mod:`.standstill`: a braked joint reads zero).

m > 2: the suspect arm is the one that disagrees with every other arm (eq 6). m = 2: both arms are
suspects and each is tested against the other arm's estimate (the paper's m = 2 variant); the joint with
the smallest residual wins.

Thresholds. The paper's tests are Euclidean norms against constants (gamma_p1 = gamma_p2 = 0.05, gamma_v1
= gamma_v2 = 1.5 on its hardware). Here, by default, each test uses the noise statistics of the readings:
with sigma_q^2 = sigma_n^2 + res^2 / 12 the variance of an angle reading (additive noise plus uniform
quantization) and sigma_v^2 = 2 sigma_q^2 / T^2 that of a one-sample difference (the adaptive filter's
worst case), a pose disagreement between arms i and j has covariance C = sigma^2 (D_i D_i^T + D_j D_j^T)
(D_i = d phi_i / d q_i, eq 5). Detection (eq 6, 9) fires when the Mahalanobis distance
sqrt(dx^T C^-1 dx) exceeds ``k_detect`` (default 6: a false alarm per test below 1e-7 for Gaussian noise);
isolation (eq 8, 9) accepts the best joint when the position part of its residual is below ``k_isolate``
times the standard deviation sqrt(trace of the position block of C). Setting the paper's gammas in the
scenario (``fdi.gamma_p1`` ...) switches a test to the paper's Euclidean form. An accelerating chain's
velocity readings lag it, so the velocity test widens (:func:`.kinematic_statistics.lagged_velocity_sigma`).

More than one sensor fault (beyond the paper, which assumes one at a time, :mod:`.kinematic_fit`). With
one declared reading in a channel (the velocity channel counts the JPF joints too) the paper's eq 7
substitution and detection stay as they are; a new alarm is isolated by fitting the declared reading
together with each candidate on the whole chain's closure equations (eq 4 / 5), so the declared arm and,
with m = 2, the other arm are suspects again. With two or more declared readings in a channel the fit
also substitutes them every tick (§5.1) and gives the detection statistic (chi-square with 3(m-1) - |S|
degrees of freedom, units of sigma as above); a new fault is isolable while 3(m-1) - |S| - 1 >= 1.
"""

import math
from dataclasses import dataclass, replace

import numpy as np
from pydrake.common.containers import namedview

from coopft_drake.fdi.increment import increment_exceedances, increment_residual
from coopft_drake.fdi.kinematic_fit import (  # noqa: F401 (ISOLATION_*: the FDI's public API)
    ISOLATION_MARGIN,
    ISOLATION_SETTLED,
    fit_positions,
    fit_test_and_isolate,
    fit_velocities,
    isolate_by_fit,
    sequential_decision,
)
from coopft_drake.fdi.kinematic_statistics import (  # noqa: F401 (reading_noise, calibrate_reading_noise: the FDI's public API)
    CALIBRATION_TAIL,
    calibrate_reading_noise,
    disagreement,
    estimate_jacobians,
    fault_free_statistics,
    independent_disagreement,
    joint_position_estimate,
    joint_velocity_estimate,
    lagged_velocity_sigma,
    reading_noise,
)
from coopft_drake.fdi.standstill import standstill_exceedances
from coopft_drake.fdi.substitution import (
    carried_readings,
    declared_replaced,
    mean_pose,
    substitute_positions,
    substitute_velocities,
    substitutions,
)
from coopft_drake.kinematics.planar import (
    CooperativeGeometry,
    arm_load_twist,
    chain_kinematics,
    load_jacobian,
    load_pose_from_arm,
    pose_difference,
)


@dataclass(frozen=True)
class KinematicFdiConfig:
    """Noise model and thresholds of the kinematic FDI.

    Attributes:
        sigma_q: std of one joint angle reading [rad].
        sigma_v: std of one joint velocity reading [rad/s].
        k_detect: Mahalanobis detection threshold (default tests).
        k_isolate: isolation threshold in standard deviations of the residual's position part.
        gamma_p1, gamma_p2, gamma_v1, gamma_v2: the paper's Euclidean thresholds; None = noise-based test.
        velocity_lag, period, velocity_lag_acceleration: [periods] the share of the acceleration that widens the
            noise-based velocity test, T [s] (KinematicFDI sets it; 0: off) and the acceleration [rad/s^2]
            below which nothing widens (:func:`.kinematic_statistics.lagged_velocity_sigma`).
        increment_threshold: [rad] the bound of the velocity increment test (:mod:`.increment`; 0: off).
        alarm_jump: 0 (off) or the factor over the detection threshold from which a tick of an open
            position alarm (eq 6 fired, no joint isolated) among its first ISOLATION_SETTLED - 1 counted
            samples (none with m > 2 arms that all disagree, nor with the paper's one-sample isolation) is
            a wrong reading's jump: the outputs are then :func:`.substitution.carried_readings` of the
            last tick's.
    """

    sigma_q: float
    sigma_v: float
    k_detect: float = 6.0
    k_isolate: float = 3.0
    gamma_p1: float | None = None
    gamma_p2: float | None = None
    gamma_v1: float | None = None
    gamma_v2: float | None = None
    velocity_lag: float = 0.0
    period: float = 0.0
    velocity_lag_acceleration: float = 0.0
    increment_threshold: float = 0.0
    alarm_jump: float = 0.0


def _arm_pose(theta_f, geometry, f):
    return load_pose_from_arm(theta_f, geometry.bases[f], geometry.grasps[f], geometry.link_lengths)


SensorAlarm = namedview("SensorAlarm", ["position_samples", "velocity_samples"])
"""``sensor_alarm``: the samples of the position (eq 6) and velocity (eq 9) alarms open and not isolated
yet as of the last tick (0: none)."""
SENSOR_ALARM_SIZE = len(SensorAlarm.get_fields())


@dataclass
class FdiStep:
    """Result of one tick: corrected readings and the joints newly declared faulty (stacked indices)."""

    theta: np.ndarray
    theta_dot: np.ndarray
    new_jpf: list
    new_jvf: list
    jpf_statistic: float
    jvf_statistic: float
    evidence: np.ndarray
    counts: np.ndarray
    still_counts: np.ndarray | None = None
    """Per joint, held ticks in a row its velocity reading failed the standstill test (None: not run)."""
    increment_counts: np.ndarray | None = None
    """Per joint, ticks in a row its velocity reading failed the increment test (None: not run)."""
    tested_theta: np.ndarray | None = None
    """The corrected angles of the tick's own readings where ``theta`` is carried over (``alarm_jump``;
    None: ``theta`` is): where the next ticks' fit starts and whose second difference widens their
    velocity test, as without the carry."""


def _test_and_isolate(
    est, D, declared, sigma, gamma1, gamma2, cfg, diff, estimate_joint, arm_estimate, fit, evidence, count, arm_jacobian=None
):
    """Detection (eq 6 / 9) then isolation (eq 8 / 9) on one kind of reading, at most one reading of which
    is declared (two or more: :func:`~coopft_drake.fdi.kinematic_fit.fit_test_and_isolate`).

    Nothing declared: the paper's test. The suspect arms (eq 6; m = 2: both) re-estimate each of their
    joints by eq 7 from the other arms' load estimate, and :func:`sequential_decision` isolates the joint
    whose squared residual (the position part, in units of k_isolate^2 of its covariance) stays small.
    One reading declared (and substituted by eq 7): the same detection, but an alarm is isolated by
    :func:`isolate_by_fit` (beyond the paper: every arm is a suspect again, the declared reading refitted
    with each candidate; eq 7 from an arm whose replacement follows the suspect's own orientation would
    be circular).

    Returns (statistic, (index, replacement) or None, new evidence (n,), new count), the replacement a
    scalar (eq 7) or the fitted reading vector (fit).
    ``estimate_joint(f, j, reference)`` gives eq 7's replacement for joint j of arm f;
    ``arm_estimate(f, j, value)`` arm f's load estimate with joint j replaced by value;
    ``fit(mask)`` the closure fit with the readings of ``mask`` estimated;
    ``arm_jacobian(f, j, value)`` (optional) arm f's D (eq 5) with joint j replaced by value, where the
    candidate's residual covariance is evaluated (None: D at the readings, as for velocities, whose
    angles are already corrected): a wrong angle turns its arm's D by as much as its error.
    """
    m = est.shape[0]
    subs, unusable, healthy = substitutions(declared, m)
    usable = [a for a in range(m) if a not in unusable]
    n = 3 * m
    if len(usable) < 2:
        return 0.0, None, np.zeros(n), 0
    limit = cfg.k_detect if gamma1 is None else 1.0
    S = np.zeros((m, m))
    if subs or gamma1 is not None:
        E = estimate_jacobians(D, subs, healthy)
        for ia, a in enumerate(usable):
            for b in usable[ia + 1 :]:
                S[a, b] = S[b, a] = disagreement(diff(est[a], est[b]), E[a] - E[b], sigma, gamma1)
    else:  # no substitution: the arms' estimates are independent, C = sigma^2 (D_a D_a^T + D_b D_b^T)
        s2 = sigma**2
        for ia, a in enumerate(usable):
            for b in usable[ia + 1 :]:
                S[a, b] = S[b, a] = independent_disagreement(diff(est[a], est[b]), D[a], D[b], s2)
    stat = float(S.max() / limit)
    fires = S > limit
    if subs:
        if not fires.any():
            return stat, None, np.zeros(n), 0
        found, ev, cnt = isolate_by_fit(fit, declared, gamma2, cfg.k_isolate, evidence, count)
        return stat, found, ev, cnt
    if len(usable) == 2:
        suspects = list(usable) if fires[usable[0], usable[1]] else []
    else:
        suspects = []
        for f in usable:
            others = [i for i in usable if i != f]
            if all(fires[f, i] for i in others) and not any(fires[a, b] for a in others for b in others if a < b):
                suspects.append(f)
    if not suspects:
        return stat, None, np.zeros(n), 0
    candidates = []
    for f in suspects:
        refs = [i for i in usable if i != f]
        reference = mean_pose(est[refs]) if diff is pose_difference else est[refs].mean(axis=0)
        for jj in range(3):
            idx = 3 * f + jj
            if declared[idx]:
                continue
            value = estimate_joint(f, jj, reference)
            r = diff(reference, arm_estimate(f, jj, value))
            if gamma2 is None:
                D_c = D
                if arm_jacobian is not None:
                    D_c = D.copy()
                    D_c[f] = arm_jacobian(f, jj, value)
                E_ref = estimate_jacobians(D_c, {f: jj}, refs)
                J_r = np.mean([E_ref[i] for i in refs], axis=0) - E_ref[f]
                Cp = sigma**2 * (J_r @ J_r.T)[:2, :2]
                score2 = float(max(r[:2] @ np.linalg.pinv(Cp, rcond=1e-9, hermitian=True) @ r[:2], 0.0)) / cfg.k_isolate**2
            else:
                score2 = float(r @ r) / gamma2**2
            candidates.append((score2, idx, value))
    found, ev, cnt = sequential_decision(candidates, evidence, count, n, gamma2 is not None)
    return stat, found, ev, cnt


def kinematic_fdi_step(
    theta,
    theta_dot,
    jpf_declared,
    jvf_declared,
    geometry: CooperativeGeometry,
    cfg: KinematicFdiConfig,
    evidence=None,
    counts=(0, 0),
    actuator_faulty=None,
    previous_theta=None,
    held=None,
    still_counts=None,
    recent_theta=None,
    previous_reading=None,
    increment_counts=None,
    previous_corrected=None,
) -> FdiStep:
    """One tick of the kinematic FDI (eq 6–9) and of the §5.1 reading substitution.

    Args:
        theta, theta_dot: (3m,) readings.
        jpf_declared, jvf_declared: (3m,) bool, joints already declared faulty (their readings are
            replaced by estimates and the tests account for it).
        evidence: (6m,) isolation evidence of the current JPF and JVF alarms (zeros = none).
        counts: samples in the current JPF and JVF alarms.
        actuator_faulty: (3m,) bool, joints with a declared FSJF: the closure tests declare no JVF on
            their arm (a free-swinging joint's accelerations make the arm's velocity estimates lag; one
            fault at a time); the standstill test still tests the arm's held joints.
        previous_theta: (3m,) the last tick's corrected angles (``FdiStep.theta``): where the position fit
            of two or more declared joints starts (their own readings may be far off, e.g. drifting);
            None = from the readings.
        held, still_counts: (3m,) joints held by their brakes (:func:`~coopft_drake.fdi.standstill.held_joints`)
            and the standstill test's counts before this tick (``FdiStep.still_counts``; None = zeros).
            With ``held`` and the noise-based velocity test (``gamma_v1`` None), a held joint whose
            reading fails :func:`~coopft_drake.fdi.standstill.standstill_exceedances` (threshold
            ``k_detect * sigma_v``) is declared a JVF, after the position test and as the paper orders it,
            not while a position alarm is open; None = no standstill test.
        recent_theta: (2, 3m) the corrected angles one and two ticks before (``FdiStep.theta``; NaN: not
            known), whose acceleration widens the velocity test (``cfg.velocity_lag``); None = no widening.
        previous_reading, increment_counts: (3m,) the angle readings of the last tick (NaN: none) and the
            increment test's counts before this tick (``FdiStep.increment_counts``; None = zeros). With
            ``previous_reading`` and ``cfg.increment_threshold`` > 0, a joint whose velocity reading fails
            :func:`~coopft_drake.fdi.increment.increment_exceedances` is declared a JVF (on any arm, at
            any acceleration, whatever position alarm is open: a JPF corrupts both sides of its bound);
            None = no increment test.
        previous_corrected: ((3m,), (3m,)) the last tick's corrected angles and velocities (``FdiStep.theta``,
            ``FdiStep.theta_dot``), carried on in the ticks of ``cfg.alarm_jump`` instead of this tick's,
            every joint's, readings declared in this tick too (``FdiStep.tested_theta`` keeps this tick's,
            which the tests still judge); None or not finite = this tick's.
    """
    g = geometry
    m = g.num_arms
    n = 3 * m
    th = np.array(theta, dtype=float)
    thd = np.array(theta_dot, dtype=float)
    jpf = np.asarray(jpf_declared, dtype=bool).copy()
    jvf = np.asarray(jvf_declared, dtype=bool).copy()
    still = held is not None and cfg.gamma_v1 is None
    still_threshold = cfg.k_detect * cfg.sigma_v  # (the reading noise: a held joint does not accelerate)
    if recent_theta is not None and cfg.gamma_v1 is None:
        sv = lagged_velocity_sigma(
            cfg.sigma_v,
            cfg.sigma_q,
            np.where(jpf, np.nan, th),
            recent_theta,
            cfg.period,
            cfg.velocity_lag,
            cfg.k_detect,
            cfg.velocity_lag_acceleration,
        )
        if sv > cfg.sigma_v:
            cfg = replace(cfg, sigma_v=sv)
    if still:
        held = np.asarray(held, dtype=bool)
        still_counts = np.zeros(len(thd)) if still_counts is None else np.asarray(still_counts, dtype=float)
        quiet = not still_counts.any() and not (held.any() and (np.abs(thd[held]) > still_threshold).any())
    else:
        quiet = True
    new_increment, increment_bad = None, []
    if previous_reading is not None and cfg.increment_threshold > 0.0:
        prior = np.zeros(n) if increment_counts is None else np.asarray(increment_counts, dtype=float)
        new_increment, increment_bad = increment_exceedances(
            increment_residual(th, previous_reading, thd, cfg.period), cfg.increment_threshold, jpf | jvf, prior
        )
        quiet = quiet and not new_increment.any()
    if quiet and cfg.gamma_p1 is None and cfg.gamma_v1 is None and not (np.count_nonzero(jpf) or np.count_nonzero(jvf)):
        thl, thdl = th.tolist(), thd.tolist()
        if math.isfinite(sum(thl) + sum(thdl)):  # every reading finite (NaN and inf propagate into the sum)
            stats = fault_free_statistics(thl, thdl, g, cfg)
            if stats is not None:  # no test fires: the general path below would change nothing
                zeros = np.zeros(n) if still else None
                return FdiStep(th, thd, [], [], stats[0], stats[1], np.zeros(2 * n), np.zeros(2), zeros, new_increment)
    evidence = np.zeros(2 * n) if evidence is None else np.asarray(evidence, dtype=float)
    new_jpf = [int(i) for i in np.flatnonzero(~np.isfinite(th) & ~jpf)]
    jpf[new_jpf] = True
    new_jvf = [int(i) for i in np.flatnonzero(~np.isfinite(thd) & ~jvf & ~jpf)]
    jvf[new_jvf] = True

    # --- positions: substitute declared joints (eq 7 / the fit), then test (eq 6, 8) ---
    several = np.count_nonzero(jpf) > 1
    base = fit_positions(th, jpf, g, cfg.sigma_q, previous_theta) if several else None
    th = base.values if base is not None else substitute_positions(th, jpf, g)
    ck = chain_kinematics(th, g)

    def pos_estimate(f, j, reference):
        return joint_position_estimate(th[3 * f : 3 * f + 3], j, reference, g.bases[f], g.grasps[f])

    def arm_with(f, j, value):  # arm f's angles with joint j replaced by value
        t = th[3 * f : 3 * f + 3].copy()
        t[j] = value
        return t

    def pos_arm(f, j, value):
        return _arm_pose(arm_with(f, j, value), g, f)

    def pos_fit(mask):
        return fit_positions(th, mask, g, cfg.sigma_q)

    def pos_jacobian(f, j, value):
        return load_jacobian(arm_with(f, j, value), g.bases[f], g.grasps[f], g.link_lengths)

    p_args = (jpf, cfg.sigma_q, cfg.gamma_p1, cfg.gamma_p2, cfg)
    if several:
        stat_p, found, ev_p, count_p = fit_test_and_isolate(base, pos_fit, *p_args, evidence[:n], counts[0])
    else:
        tests = (pose_difference, pos_estimate, pos_arm, pos_fit)
        stat_p, found, ev_p, count_p = _test_and_isolate(ck.phi, ck.D, *p_args, *tests, evidence[:n], counts[0], pos_jacobian)
    if found is not None:
        new_jpf.append(found[0])
        jpf[found[0]] = True
        th = declared_replaced(th, found)
        ck = chain_kinematics(th, g)

    # --- velocities: the increment test, the standstill test of held joints, then substitute JPF- and
    # JVF-declared joints and test (eq 9) ---
    increment_bad = [j for j in increment_bad if not jpf[j] and not jvf[j]]
    if increment_bad:
        new_jvf.extend(increment_bad)
        jvf[increment_bad] = True
        evidence = np.concatenate([evidence[:n], np.zeros(n)])  # a new substitution: the velocity alarm restarts
        counts = (counts[0], 0)
    new_still = None
    if still:
        excluded = jpf | jvf | ~np.isfinite(thd)
        new_still, held_bad = standstill_exceedances(thd, held, excluded, still_threshold, still_counts)
        if held_bad and not (stat_p > 1.0 and found is None):
            new_jvf.extend(held_bad)
            jvf[held_bad] = True
            evidence = np.concatenate([evidence[:n], np.zeros(n)])  # a new substitution: the velocity alarm restarts
            counts = (counts[0], 0)
    declared_v = jpf | jvf
    several = np.count_nonzero(declared_v) > 1
    thd = np.where(np.isfinite(thd), thd, 0.0)
    base = fit_velocities(thd, declared_v, ck.D, cfg.sigma_v) if several else None
    thd = base.values if base is not None else substitute_velocities(thd, declared_v, ck, g)
    v_arms = np.array([arm_load_twist(ck.D[a], *thd[3 * a : 3 * a + 3]) for a in range(m)])

    def vel_estimate(f, j, reference):
        return joint_velocity_estimate(thd[3 * f : 3 * f + 3], j, reference)

    def vel_arm(f, j, value):
        t = thd[3 * f : 3 * f + 3].copy()
        t[j] = value
        return ck.D[f] @ t

    def vel_fit(mask):
        return fit_velocities(thd, mask, ck.D, cfg.sigma_v)

    position_alarm_open = stat_p > 1.0 and found is None
    v_args = (declared_v, cfg.sigma_v, cfg.gamma_v1, cfg.gamma_v2, cfg)
    if several:
        stat_v, found, ev_v, count_v = fit_test_and_isolate(base, vel_fit, *v_args, evidence[n:], counts[1])
    else:
        tests = (lambda a, b: a - b, vel_estimate, vel_arm, vel_fit)
        stat_v, found, ev_v, count_v = _test_and_isolate(v_arms, ck.D, *v_args, *tests, evidence[n:], counts[1])
    if found is not None and actuator_faulty is not None:
        arm = found[0] // 3
        if np.any(np.asarray(actuator_faulty, dtype=bool)[3 * arm : 3 * arm + 3]):
            found, ev_v, count_v = None, np.zeros(n), 0
    if position_alarm_open:
        # §4 order: an unisolated JPF corrupts the derived velocities, so no JVF is declared meanwhile.
        found, ev_v, count_v = None, np.zeros(n), 0
    if found is not None:
        new_jvf.append(found[0])
        thd = declared_replaced(thd, found)
    # (count_p 0 with an alarm open: no suspect arm (m > 2) or the paper's one-sample isolation; not carried)
    jump = cfg.alarm_jump > 0.0 and stat_p >= cfg.alarm_jump and 0 < count_p < ISOLATION_SETTLED
    tested = None
    if position_alarm_open and jump and previous_corrected is not None:
        carried = carried_readings(*previous_corrected, cfg.period)
        if np.isfinite(carried[0]).all() and np.isfinite(carried[1]).all():
            tested, (th, thd) = th, carried
    return FdiStep(
        theta=th,
        theta_dot=thd,
        new_jpf=new_jpf,
        new_jvf=new_jvf,
        jpf_statistic=stat_p,
        jvf_statistic=stat_v,
        evidence=np.concatenate([ev_p, ev_v]),
        counts=np.array([count_p, count_v], dtype=float),
        still_counts=new_still,
        increment_counts=new_increment,
        tested_theta=tested,
    )
