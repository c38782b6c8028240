"""Kinematic FDI (eq 6-9): false alarms, isolation of every joint, m = 3 vote, the paper's gammas."""

import dataclasses

import numpy as np
import pytest
from conftest import validation_multi_scenario
from pydrake.systems.analysis import Simulator

from coopft_drake.fdi import kinematic as KF
from coopft_drake.kinematics import planar as K
from coopft_drake.plant.cooperative import default_geometry
from coopft_drake.scenario import FaultConfig, PlantConfig, Scenario
from coopft_drake.simulation.run import simulate

SIGMA_Q, T = 1.1e-4, 0.05
CFG = KF.KinematicFdiConfig(sigma_q=SIGMA_Q, sigma_v=np.sqrt(2) * SIGMA_Q / T)


def _readings(geometry, rng, x_o, v_o):
    """Consistent closed-chain joint angles/velocities plus reading noise."""
    q = K.cooperative_inverse_kinematics(x_o, geometry)
    ck = K.chain_kinematics(q, geometry)
    qd = np.concatenate([np.linalg.solve(ck.D[i], v_o) for i in range(geometry.num_arms)])
    return q + rng.normal(scale=SIGMA_Q, size=q.size), qd + rng.normal(scale=CFG.sigma_v, size=q.size)


def _truth(geometry, k):
    """The fault-free joint angles and velocities of sample k (a slow load motion)."""
    x_o = np.array([0.01 * np.sin(0.3 * k), 0.01 * np.cos(0.2 * k), 0.05 * np.sin(0.1 * k)])
    v_o = np.array([0.003 * np.cos(0.3 * k), -0.002 * np.sin(0.2 * k), 0.005 * np.cos(0.1 * k)])
    q = K.cooperative_inverse_kinematics(x_o, geometry)
    ck = K.chain_kinematics(q, geometry)
    return q, np.concatenate([np.linalg.solve(ck.D[i], v_o) for i in range(geometry.num_arms)])


def _run(geometry, rng, samples, fault=None, faults=(), declared=(), errors=None):
    """Feeds samples to kinematic_fdi_step with state carried over; returns (tick, kind, index) of the
    declarations. ``fault`` (kind, index, magnitude) from the first sample, ``faults`` (kind, index,
    magnitude, onset); ``declared`` (kind, index) declared from the start; ``errors`` collects, per sample,
    the corrected readings minus the truth (angles, velocities)."""
    n = 3 * geometry.num_arms
    jpf, jvf = np.zeros(n, bool), np.zeros(n, bool)
    for kind, idx in declared:
        (jpf if kind == "JPF" else jvf)[idx] = True
    ev, counts, previous = np.zeros(2 * n), (0, 0), None
    faults = list(faults) + ([(*fault, 0)] if fault is not None else [])
    out = []
    for k in range(samples):
        q_true, qd_true = _truth(geometry, k)
        q = q_true + rng.normal(scale=SIGMA_Q, size=n)
        qd = qd_true + rng.normal(scale=CFG.sigma_v, size=n)
        for kind, idx, mag, onset in faults:
            if k >= onset:
                (q if kind == "JPF" else qd)[idx] += mag
        st = KF.kinematic_fdi_step(q, qd, jpf, jvf, geometry, CFG, ev, counts, previous_theta=previous)
        ev, counts, previous = st.evidence, tuple(int(c) for c in st.counts), st.theta
        jpf[st.new_jpf] = True
        jvf[st.new_jvf] = True
        out += [(k, "JPF", i) for i in st.new_jpf] + [(k, "JVF", i) for i in st.new_jvf]
        if errors is not None:
            errors.append((st.theta - q_true, st.theta_dot - qd_true))
    return out


@pytest.mark.parametrize("arms", [2, 3])
def test_no_false_alarm_on_noisy_fault_free_readings(arms):
    g = default_geometry(PlantConfig(arms=arms))
    assert _run(g, np.random.default_rng(arms), 1500) == []


@pytest.mark.parametrize("arms", [2, 3])
@pytest.mark.parametrize("kind, mag, samples", [("JPF", 0.05, 3), ("JPF", -0.3, 1), ("JVF", 0.1, 6), ("JVF", -0.5, 3)])
def test_every_joint_is_isolated(arms, kind, mag, samples):
    """Worst-case velocity noise on every sample (one-sample differences): a JPF from 0.05 rad within
    3 samples, a JVF of 0.1 rad/s within 6 (the campaign in docs/results.md measures real runs)."""
    g = default_geometry(PlantConfig(arms=arms))
    for idx in range(3 * arms):
        declared = _run(g, np.random.default_rng(100 + idx), samples, fault=(kind, idx, mag))
        assert declared and declared[0][1:] == (kind, idx), (kind, idx, declared)


def test_three_arms_vote_finds_the_arm():
    """eq 6 with m = 3: only the faulty arm disagrees with both others."""
    g = default_geometry(PlantConfig(arms=3))
    q = K.cooperative_inverse_kinematics(np.zeros(3), g)
    q[4] += 0.1  # arm 2, joint 2
    ck = K.chain_kinematics(q, g)
    E = KF.estimate_jacobians(ck.D, {}, [0, 1, 2])
    S = [
        [KF.disagreement(KF.pose_difference(ck.phi[a], ck.phi[b]), E[a] - E[b], SIGMA_Q, None) for b in range(3)]
        for a in range(3)
    ]
    assert S[1][0] > 6 and S[1][2] > 6 and S[0][2] < 1e-6


def test_nonfinite_reading_is_a_fault_of_its_channel():
    g = default_geometry(PlantConfig())
    rng = np.random.default_rng(0)
    q, qd = _readings(g, rng, np.zeros(3), np.zeros(3))
    q[2] = np.nan
    qd[4] = np.inf
    st = KF.kinematic_fdi_step(q, qd, np.zeros(6, bool), np.zeros(6, bool), g, CFG)
    assert st.new_jpf == [2] and st.new_jvf == [4]
    assert np.all(np.isfinite(st.theta)) and np.all(np.isfinite(st.theta_dot))
    q_true = K.cooperative_inverse_kinematics(np.zeros(3), g)
    assert abs(st.theta[2] - q_true[2]) < 1e-3  # replaced by its eq 7 estimate


def test_paper_gammas_switch_to_euclidean_thresholds():
    g = default_geometry(PlantConfig())
    cfg = KF.KinematicFdiConfig(sigma_q=SIGMA_Q, sigma_v=CFG.sigma_v, gamma_p1=0.05, gamma_p2=0.05, gamma_v1=1.5, gamma_v2=1.5)
    q = K.cooperative_inverse_kinematics(np.zeros(3), g)
    small, large = q.copy(), q.copy()
    small[1] += 0.03
    large[1] += 0.2
    none = np.zeros(6, bool)
    assert KF.kinematic_fdi_step(small, np.zeros(6), none, none, g, cfg).new_jpf == []
    assert KF.kinematic_fdi_step(large, np.zeros(6), none, none, g, cfg).new_jpf == [1]


def test_fdi_system_corrects_in_the_tick_it_declares():
    s = Scenario()
    from coopft_drake.simulation.diagram import build_diagram, make_kinematic_fdi

    g = build_diagram(s).cooperative.geometry
    fdi = make_kinematic_fdi(s, build_diagram(s).cooperative)
    ctx = fdi.CreateDefaultContext()
    q = K.cooperative_inverse_kinematics(np.zeros(3), g)
    bad = q.copy()
    bad[3] += 0.2
    fdi.GetInputPort("joint_position_measured").FixValue(ctx, bad)
    fdi.GetInputPort("joint_velocity_estimated").FixValue(ctx, np.zeros(6))
    np.testing.assert_allclose(fdi.GetOutputPort("joint_position_corrected").Eval(ctx), q, atol=1e-9)
    assert np.all(np.isnan(fdi.GetOutputPort("sensor_faults").Eval(ctx)))  # not latched before the tick
    now = fdi.GetOutputPort("sensor_faults_now").Eval(ctx)  # but in the tick's own declarations
    assert now[3] == 0.0 and np.isnan(np.delete(now, 3)).all()
    sim = Simulator(fdi, ctx)
    sim.AdvanceTo(0.01)
    decl = fdi.GetOutputPort("sensor_faults").Eval(ctx)
    assert decl[3] == 0.0 and np.isnan(np.delete(decl, 3)).all()


def test_fig6_case_isolated_within_one_sample_and_load_error_as_fault_free():
    """JPF arm 1 joint 2 at t = 1 s, bias 0.2 rad (paper Fig 6: isolated 0.05 s after the onset)."""
    s = Scenario()
    s.faults = [FaultConfig(kind="JPF", arm=1, joint=2, onset=1.0, mode="bias", magnitude=0.2)]
    r = simulate(s, progress=False).summary
    assert r["detections"][0] == {"time": pytest.approx(1.0), "kind": "JPF", "arm": 1, "joint": 2}
    assert len(r["detections"]) == 1
    assert r["first_detection_delay"] <= 0.05 + 1e-9 and r["isolated_correctly"] and not r["false_alarm"]
    assert r["final_load_error"]["position"] < 5e-3
    assert r["reconfigurations"][0]["strategy"] == "estimated_reading"


def test_three_arm_run_finds_the_faulty_arm():
    s = Scenario(duration=2.0)
    s.plant.arms = 3
    s.faults = [FaultConfig(kind="JPF", arm=3, joint=1, onset=1.0, mode="bias", magnitude=0.1)]
    r = simulate(s, progress=False).summary
    assert r["isolated_correctly"] and r["first_detection_delay"] <= 0.05 + 1e-9


def test_nonfinite_sensor_at_run_time_is_flagged_not_a_crash():
    s = Scenario(duration=2.0)
    s.faults = [FaultConfig(kind="JVF", arm=2, joint=2, onset=1.0, mode="nonfinite")]
    r = simulate(s, progress=False).summary
    assert r["completed"] and not r["diverged"]
    assert r["detections"][0]["kind"] == "JVF" and (r["detections"][0]["arm"], r["detections"][0]["joint"]) == (2, 2)


@pytest.mark.parametrize("arms", [2, 3])
def test_fault_free_fast_path_returns_what_the_general_path_does(arms, monkeypatch):
    """The fast path (nothing declared, no test fires) must be indistinguishable from the general one."""
    g = default_geometry(PlantConfig(arms=arms))
    rng = np.random.default_rng(40 + arms)
    n = 3 * arms
    cases = []
    for _ in range(150):
        q, qd = _readings(g, rng, rng.uniform(-0.03, 0.03, 3) * [1, 1, 3], rng.normal(0, 0.02, 3))
        if rng.uniform() < 0.3:  # some samples fire (a reading error), most do not
            q[rng.integers(n)] += rng.choice([1e-3, 0.05])
        ev = rng.uniform(0, 2, 2 * n) * (rng.uniform() < 0.5)
        cases.append((q, qd, ev, (int(rng.integers(3)), int(rng.integers(3)))))
    none = np.zeros(n, bool)
    fast = [KF.kinematic_fdi_step(q, qd, none, none, g, CFG, ev, c) for q, qd, ev, c in cases]
    monkeypatch.setattr(KF, "fault_free_statistics", lambda *a: None)  # forces the general path
    general = [KF.kinematic_fdi_step(q, qd, none, none, g, CFG, ev, c) for q, qd, ev, c in cases]
    for a, b in zip(fast, general, strict=True):
        assert a.theta.tobytes() == b.theta.tobytes() and a.theta_dot.tobytes() == b.theta_dot.tobytes()
        assert (a.new_jpf, a.new_jvf) == (b.new_jpf, b.new_jvf)
        assert a.jpf_statistic == pytest.approx(b.jpf_statistic, rel=1e-14)  # the same statistic both ways
        assert a.jvf_statistic == pytest.approx(b.jvf_statistic, rel=1e-14)
        assert a.evidence.tobytes() == b.evidence.tobytes() and a.counts.tobytes() == b.counts.tobytes()


def test_scalar_covariance_and_twists_match_the_vectorized_forms():
    rng = np.random.default_rng(12)
    for _ in range(200):
        D = rng.normal(size=(2, 3, 3))
        D[:, 2, :] = 1.0
        qd = rng.normal(size=6)
        want = np.einsum("mij,mj->mi", D, qd.reshape(2, 3))
        got = [K.arm_load_twist(D[a], *qd[3 * a : 3 * a + 3]) for a in range(2)]
        np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-15)
        d = rng.normal(size=3) * 1e-3
        DD = np.einsum("mij,mkj->mik", D, D) * SIGMA_Q**2
        ref = float(np.sqrt(max(d @ np.linalg.solve(DD[0] + DD[1], d), 0.0)))
        assert KF.independent_disagreement(d, D[0], D[1], SIGMA_Q**2) == pytest.approx(ref, rel=1e-12)
    # a singular C (both arms' D_a D_a^T rank-deficient alike) takes the pseudo-inverse, no error
    D = np.zeros((3, 3))
    D[2, :] = 1.0
    assert KF.independent_disagreement([0.0, 0.0, 1e-3], D, D, SIGMA_Q**2) > 0.0


def test_noise_calibration_recovers_the_reading_noise_of_fault_free_data():
    from coopft_drake.fdi.kinematic import CALIBRATION_TAIL, calibrate_reading_noise
    from coopft_drake.kinematics.planar import cooperative_inverse_kinematics
    from coopft_drake.plant.cooperative import default_geometry
    from coopft_drake.scenario import PlantConfig

    g = default_geometry(PlantConfig())
    q0 = cooperative_inverse_kinematics(np.zeros(3), g)
    rng = np.random.default_rng(1)
    sq, sv = 2.0e-4, 5.0e-3
    P = q0 + sq * rng.standard_normal((3000, 6))
    V = sv * rng.standard_normal((3000, 6))
    cal = calibrate_reading_noise(P, V, g, k_detect=6.0)
    assert cal["chi2_sigma_q"] == pytest.approx(sq, rel=0.05) and cal["chi2_sigma_v"] == pytest.approx(sv, rel=0.05)
    # the tail rule: the largest fault-free statistic ends below CALIBRATION_TAIL * k_detect
    assert cal["tail_q"] / cal["sigma_q"] <= CALIBRATION_TAIL * 6.0 + 1e-12
    assert cal["sigma_q"] >= cal["chi2_sigma_q"] and cal["samples"] == 3000
    with pytest.raises(ValueError, match="no finite"):
        calibrate_reading_noise(np.full((2, 6), np.nan), np.zeros((2, 6)), g, 6.0)


# --- a second sensor fault after a first one (beyond the paper: kinematic_fit) ---
SECOND_FAULTS = {
    # name: (first (kind, arm, joint, magnitude), second (kind, arm, joint, magnitude)), arms and joints 0-based
    "JPF then JPF on the other arm": (("JPF", 0, 1, 0.2), ("JPF", 1, 0, 0.1)),
    "JPF then JPF on the same arm": (("JPF", 0, 0, -0.3), ("JPF", 0, 1, 0.05)),
    "JPF then JVF on the same arm": (("JPF", 1, 0, 0.2), ("JVF", 1, 1, 0.3)),
    "JVF then JPF on another joint": (("JVF", 0, 2, 0.5), ("JPF", 1, 1, 0.2)),
    "JVF then JVF on the other arm": (("JVF", 1, 0, -0.3), ("JVF", 0, 1, 0.2)),
}


@pytest.mark.parametrize("arms", [2, 3])
@pytest.mark.parametrize("name", list(SECOND_FAULTS))
def test_second_sensor_fault_is_isolated_and_substituted(arms, name):
    """A second JPF/JVF after a first is declared at its joint within a few samples, nothing else is
    declared, and every declared reading is replaced by an estimate within a few sigma of the truth."""
    g = default_geometry(PlantConfig(arms=arms))
    first, second = SECOND_FAULTS[name]
    if arms == 3:  # the second fault on the third arm where it was on the other one
        second = (second[0], 2 if second[1] != first[1] else second[1], *second[2:])
    faults = [(k, 3 * a + j, mag, onset) for (k, a, j, mag), onset in ((first, 5), (second, 20))]
    errors = []
    declared = _run(g, np.random.default_rng(7 * arms), 60, faults=faults, errors=errors)
    assert [d[1:] for d in declared] == [(f[0], f[1]) for f in faults], declared
    assert declared[0][0] == 5 and 20 <= declared[1][0] <= 23, declared
    dq, dqd = (np.array([e[i] for e in errors[-20:]]) for i in (0, 1))
    assert np.abs(dq).max() < 6 * SIGMA_Q, np.abs(dq).max(axis=0) / SIGMA_Q
    assert np.abs(dqd).max() < 6 * CFG.sigma_v, np.abs(dqd).max(axis=0) / CFG.sigma_v


@pytest.mark.parametrize("arms", [2, 3])
def test_no_declaration_on_fault_free_data_with_two_declared_readings(arms):
    """The fit's detection (chi-square with 3(m-1) - |S| dof) on correct readings: no new declaration,
    and the declared readings' estimates track the truth."""
    g = default_geometry(PlantConfig(arms=arms))
    for declared in ((("JPF", 0), ("JPF", 4)), (("JPF", 1), ("JPF", 2)), (("JVF", 2), ("JPF", 3)), (("JVF", 0), ("JVF", 5))):
        errors = []
        assert _run(g, np.random.default_rng(arms), 400, declared=declared, errors=errors) == [], declared
        idx = [i for _, i in declared]
        assert np.abs([e[0][idx] for e in errors]).max() < 8 * SIGMA_Q
        assert np.abs([e[1][idx] for e in errors]).max() < 8 * CFG.sigma_v


def test_closure_fit_reduces_to_eq7_for_one_declared_joint():
    """One declared joint: the fit pins its arm's orientation exactly, as eq 7 does, and with m = 2 and
    noise-free readings both give the truth; its chi-square has 3(m-1) - 1 dof."""
    from coopft_drake.fdi.kinematic_fit import fit_positions, fit_velocities

    g = default_geometry(PlantConfig())
    q, qd = _truth(g, 3)
    bad = q.copy()
    bad[4] += 0.4
    mask = np.zeros(6, bool)
    mask[4] = True
    f = fit_positions(bad, mask, g, SIGMA_Q)
    assert f.dof == 2 and f.chi2 < 1e-12
    np.testing.assert_allclose(f.values, q, atol=1e-10)
    eq7 = KF.joint_position_estimate(bad[3:], 1, K.chain_kinematics(q, g).phi[0], g.bases[1], g.grasps[1])
    assert eq7 == pytest.approx(q[4], abs=1e-12)
    mask[[0, 2]] = True  # three declared of six readings: exactly determined, no test left
    fv = fit_velocities(qd + mask * 0.3, mask, K.chain_kinematics(q, g).D, CFG.sigma_v)
    assert fv.dof == 0
    np.testing.assert_allclose(fv.values, qd, atol=1e-10)
    mask[:] = True
    assert fit_positions(bad, mask, g, SIGMA_Q) is None  # more unknowns than closure equations


def test_two_sensor_fault_run_declares_both():
    """A whole run (the LeafSystem, the controller on corrected readings): the second JPF on the other arm
    is declared at its onset and no actuator fault is declared."""
    s = Scenario(duration=3.0)
    s.faults = [
        FaultConfig(kind="JPF", arm=1, joint=1, onset=1.0, mode="bias", magnitude=0.2),
        FaultConfig(kind="JPF", arm=2, joint=1, onset=2.0, mode="drift", magnitude=0.2),
    ]
    r = simulate(s, progress=False).summary
    assert [(d["kind"], d["arm"], d["joint"]) for d in r["detections"]] == [("JPF", 1, 1), ("JPF", 2, 1)]
    assert r["detections"][1]["time"] <= 2.0 + 0.1 + 1e-9
    assert r["final_load_error"]["position"] < 5e-3


def test_standstill_counts_need_a_held_joint_above_the_threshold_in_consecutive_ticks():
    from coopft_drake.fdi import standstill as SS

    assert SS.held_joints([0, 3, 4, 9]).tolist() == [False, False, True, True]  # more than the settle ticks
    held = np.array([True, True, True, False])
    excluded = np.array([False, True, False, False])
    v = np.array([0.1, 0.1, 0.01, 0.1])
    counts, bad = SS.standstill_exceedances(v, held, excluded, 0.03, np.zeros(4))
    assert counts.tolist() == [1, 0, 0, 0] and bad == []  # one tick is not enough
    counts, bad = SS.standstill_exceedances(v, held, excluded, 0.03, counts)
    assert counts.tolist() == [2, 0, 0, 0] and bad == [0]
    counts, bad = SS.standstill_exceedances(np.array([0.0, 0.1, 0.01, 0.1]), held, excluded, 0.03, counts)
    assert counts.tolist() == [0, 0, 0, 0] and bad == []  # back within the threshold: the count restarts
    counts, bad = SS.standstill_exceedances(np.array([np.nan] * 4), held, excluded, 0.03, counts)
    assert bad == []  # a non-finite reading is the channel check's


def _held_readings(g, bias):
    """The chain at rest, every joint held; JVF ``bias`` (index, rad/s) on one reading."""
    q = K.cooperative_inverse_kinematics(np.zeros(3), g)
    qd = np.zeros(6)
    qd[bias[0]] += bias[1]
    return q, qd


def test_a_held_joint_moving_in_its_reading_is_a_jvf():
    """At rest with one reading substituted, the closure cannot tell two joints of an arm apart; the
    standstill test can. The bias is below what the closure isolates."""
    g = default_geometry(PlantConfig())
    q, qd = _held_readings(g, (0, 0.25))
    none, jvf = np.zeros(6, bool), np.zeros(6, bool)
    jvf[3] = True  # arm 2 joint 1 already declared (its reading substituted)
    held = np.ones(6, bool)
    counts = None
    declared = []
    for _ in range(3):
        st = KF.kinematic_fdi_step(q, qd, none, jvf, g, CFG, held=held, still_counts=counts)
        counts = st.still_counts
        declared.append(st.new_jvf)
    assert declared[0] == [] and declared[1] == [0]
    assert abs(st.theta_dot[0]) < 0.05  # substituted in the tick it is declared
    # not held, or the paper's Euclidean test, or no brake input: no standstill test
    paper = dataclasses.replace(CFG, gamma_v1=1.5, gamma_v2=1.5)
    for kwargs, cfg in (({"held": np.zeros(6, bool)}, CFG), ({"held": held}, paper), ({}, CFG)):
        counts = None
        for _ in range(3):
            st = KF.kinematic_fdi_step(q, qd, none, jvf, g, cfg, still_counts=counts, **kwargs)
            counts = st.still_counts
            assert 0 not in st.new_jvf
    # a joint whose position reading is declared is not tested (its velocity is derived from it)
    jpf = np.zeros(6, bool)
    jpf[0] = True
    counts = None
    for _ in range(3):
        st = KF.kinematic_fdi_step(q, qd, jpf, none, g, CFG, held=held, still_counts=counts)
        counts = st.still_counts
        assert st.new_jvf == []


def _without_increment_test() -> Scenario:
    """The default scenario without the velocity increment test: readings held fixed while a velocity is
    read fail that test at once (tests/test_fdi_increment.py), and these tests are about the others."""
    s = Scenario()
    s.fdi.velocity_increment = 0.0
    return s


def test_fdi_system_standstill_test_follows_the_brake_command():
    """The LeafSystem: a brake commanded for more than the settle ticks holds its joint, and the JVF of a
    held joint is latched STANDSTILL_CONSECUTIVE ticks later, on the arm of a declared FSJF too, whose
    other joints the closure tests leave alone."""
    from coopft_drake.fdi.standstill import STANDSTILL_CONSECUTIVE, STANDSTILL_SETTLE_TICKS
    from coopft_drake.simulation.diagram import build_diagram, make_kinematic_fdi

    s = _without_increment_test()
    cp = build_diagram(s).cooperative
    fdi = make_kinematic_fdi(s, cp)
    period = s.control.period

    def declarations(qd, brake, faults):
        """(tick, joints) of each new JVF over 12 ticks."""
        q = K.cooperative_inverse_kinematics(np.zeros(3), cp.geometry)
        ctx = fdi.CreateDefaultContext()
        fdi.GetInputPort("joint_position_measured").FixValue(ctx, q)
        fdi.GetInputPort("joint_velocity_estimated").FixValue(ctx, qd)
        fdi.GetInputPort("actuator_faults").FixValue(ctx, faults)
        fdi.GetInputPort("joint_brake_commanded").FixValue(ctx, brake)
        sim = Simulator(fdi, ctx)
        out, seen = [], set()
        for k in range(12):
            sim.AdvanceTo((k + 0.5) * period)
            decl = fdi.GetOutputPort("sensor_faults").Eval(ctx)[6:]
            new = [int(j) for j in np.flatnonzero(np.isfinite(decl)) if j not in seen]
            if new:
                out.append((k, new))
                seen.update(new)
        return out

    no_faults = np.full(12, np.nan)
    # arm 2 joint 1 reads NaN (declared at once, substituted); arm 1 joint 1 reads 0.25 rad/s at rest,
    # which the closure cannot isolate with that substitution
    qd = np.zeros(6)
    qd[3], qd[0] = np.nan, 0.25
    assert declarations(qd, np.zeros(6), no_faults) == [(0, [3])]
    assert declarations(qd, np.ones(6), no_faults) == [(0, [3]), (STANDSTILL_SETTLE_TICKS + STANDSTILL_CONSECUTIVE - 1, [0])]
    # an FSJF declared at arm 1 joint 1: the closure tests declare no JVF on arm 1 (its free joint may
    # swing); the standstill test still finds a held joint's wrong reading there, and only a held one's
    qd = np.zeros(6)
    qd[2] = 0.2  # arm 1 joint 3
    fsjf = no_faults.copy()
    fsjf[0] = 0.0
    assert declarations(qd, np.ones(6), fsjf) == [(STANDSTILL_SETTLE_TICKS + STANDSTILL_CONSECUTIVE - 1, [2])]
    assert declarations(qd, np.array([1.0, 1.0, 0.0, 1.0, 1.0, 1.0]), fsjf) == []  # joint 3 released
    assert declarations(qd, np.zeros(6), fsjf) == []
    assert [j for _, j in declarations(qd, np.zeros(6), no_faults)] == [[2]]  # no FSJF: the closure alone


def test_fdi_system_with_the_paper_tests_and_brakes_runs_no_standstill_test():
    """fdi.method paper (the Euclidean gammas): the brake input is read, the standstill test is not run,
    and a held joint's wrong reading is left to the paper's own tests."""
    from coopft_drake.scenario.loading import load_scenario
    from coopft_drake.simulation.diagram import build_diagram, make_kinematic_fdi

    s = load_scenario(overrides=["fdi: {method: paper}"])
    cp = build_diagram(Scenario()).cooperative
    fdi = make_kinematic_fdi(s, cp)
    ctx = fdi.CreateDefaultContext()
    qd = np.zeros(6)
    qd[0] = 0.25  # below the paper's gamma_v1 = 1.5
    fdi.GetInputPort("joint_position_measured").FixValue(ctx, K.cooperative_inverse_kinematics(np.zeros(3), cp.geometry))
    fdi.GetInputPort("joint_velocity_estimated").FixValue(ctx, qd)
    fdi.GetInputPort("joint_brake_commanded").FixValue(ctx, np.ones(6))
    Simulator(fdi, ctx).AdvanceTo(0.5)
    assert np.isnan(fdi.GetOutputPort("sensor_faults").Eval(ctx)).all()


def test_fdi_system_sensor_alarm_counts_the_samples_of_an_unisolated_alarm():
    """``sensor_alarm`` gives, as of the last tick, the samples of the velocity alarm open without a
    joint isolated (what the supervisor's sensor check reads): it grows while the closure cannot choose,
    stays 0 for consistent readings, and is 0 again once the brake lets the standstill test isolate."""
    from coopft_drake.fdi.kinematic import SensorAlarm
    from coopft_drake.fdi.standstill import STANDSTILL_CONSECUTIVE, STANDSTILL_SETTLE_TICKS
    from coopft_drake.simulation.diagram import build_diagram, make_kinematic_fdi

    s = _without_increment_test()
    cp = build_diagram(s).cooperative
    fdi = make_kinematic_fdi(s, cp)
    period = s.control.period

    def samples(qd, brake):
        ctx = fdi.CreateDefaultContext()
        fdi.GetInputPort("joint_position_measured").FixValue(ctx, K.cooperative_inverse_kinematics(np.zeros(3), cp.geometry))
        fdi.GetInputPort("joint_velocity_estimated").FixValue(ctx, qd)
        fdi.GetInputPort("actuator_faults").FixValue(ctx, np.full(12, np.nan))
        fdi.GetInputPort("joint_brake_commanded").FixValue(ctx, brake)
        sim = Simulator(fdi, ctx)
        out = []
        for k in range(10):
            sim.AdvanceTo((k + 0.5) * period)
            out.append(int(SensorAlarm(fdi.GetOutputPort("sensor_alarm").Eval(ctx)).velocity_samples))
        return out

    assert samples(np.zeros(6), np.zeros(6)) == [0] * 10
    # arm 2 joint 1 reads NaN (declared, substituted); arm 1 joint 1's 0.25 rad/s at rest opens an alarm
    # the closure cannot isolate with that substitution
    qd = np.zeros(6)
    qd[3], qd[0] = np.nan, 0.25
    assert samples(qd, np.zeros(6)) == list(range(1, 11))  # (open from the tick of the NaN on)
    found = STANDSTILL_SETTLE_TICKS + STANDSTILL_CONSECUTIVE - 1  # the tick the standstill test declares it
    held = samples(qd, np.ones(6))
    assert held[:found] == list(range(1, found + 1)) and held[found:] == [0] * (10 - found)


def test_the_neural_fdi_declares_nothing_in_the_tick_a_reading_it_uses_is_declared_faulty():
    """Sensor campaign run 50 (a JPF bias of -0.056 rad at arm 1 joint 2): the neural FDI's votes from
    the samples before the JPF's declaration would have completed an FSJF of that joint in the very tick
    the kinematic FDI declares the JPF; it reads sensor_faults_now, so it holds in that tick (§4: sensor
    faults first) and only the JPF is declared."""
    import json

    from coopft_drake.evaluation.sensor_campaign import run_spec
    from coopft_drake.scenario.loading import load_scenario

    s = load_scenario(overrides=[json.dumps(run_spec(50, True, 1000))])
    detections = simulate(s, progress=False).summary["detections"]
    assert [(d["kind"], d["arm"], d["joint"]) for d in detections] == [("JPF", 1, 2)]


def test_carried_readings_advance_the_angles_at_their_velocities():
    from coopft_drake.fdi.substitution import carried_readings

    q, qd = np.array([0.1, -0.2, 0.3]), np.array([1.0, 0.0, -2.0])
    q_next, qd_next = carried_readings(q, qd, 0.05)
    np.testing.assert_allclose(q_next, [0.15, -0.2, 0.2])
    np.testing.assert_allclose(qd_next, qd)
    qd_next[0] = 9.0  # (a copy: the caller's last readings stay as they were)
    assert qd[0] == 1.0


def test_a_position_alarm_that_opens_with_a_jump_carries_the_last_corrected_readings():
    """Two angle readings wrong in one tick (arm 1 joint 2 and arm 2 joint 2, 0.1 rad each): the arms'
    pose estimates disagree by about 190 detection thresholds and no single joint explains it. In the
    alarm's first two samples the corrected outputs are the last tick's carried on, every joint's (which
    reading is wrong is not known); the tests still judge this tick's readings. From the third sample on
    (a single passing joint is declared then), below the jump, with ``alarm_jump`` 0, or with no last tick,
    the readings pass as before."""
    from coopft_drake.fdi.kinematic_fit import ISOLATION_SETTLED
    from coopft_drake.fdi.substitution import carried_readings

    g = default_geometry(PlantConfig())
    cfg = KF.KinematicFdiConfig(sigma_q=1.04e-4, sigma_v=5.2e-3, period=0.05, alarm_jump=20.0)
    none = np.zeros(6, bool)
    consistent = K.cooperative_inverse_kinematics(np.array([0.01, -0.02, 0.1]), g)
    q, qd = consistent.copy(), np.array([0.3, -0.5, 0.2, -0.3, 0.6, -0.4])  # (the velocities a wrong angle gives)
    q[[1, 4]] += 0.1
    v_last = np.array([0.02, -0.08, 0.05, -0.01, 0.08, -0.08])
    last = (consistent - 0.05 * v_last, v_last)
    first = KF.kinematic_fdi_step(q, qd, none, none, g, cfg, previous_corrected=last)
    assert first.new_jpf == [] and first.counts[0] == 1 and first.jpf_statistic > cfg.alarm_jump
    carried = carried_readings(*last, cfg.period)
    np.testing.assert_allclose(first.theta, carried[0])
    np.testing.assert_allclose(first.theta, consistent)
    np.testing.assert_allclose(first.theta_dot, v_last)  # the velocities held, not this tick's
    np.testing.assert_allclose(first.tested_theta, q)  # (what the next ticks' fit and widening start from)
    off = KF.kinematic_fdi_step(q, qd, none, none, g, replace_cfg(cfg, alarm_jump=0.0), previous_corrected=last)
    np.testing.assert_allclose(off.theta, q)
    np.testing.assert_allclose(off.theta_dot, qd)
    assert off.tested_theta is None
    assert off.counts[0] == 1 and np.allclose(off.evidence, first.evidence)  # the same tests either way
    unknown = KF.kinematic_fdi_step(q, qd, none, none, g, cfg)  # no last tick: this tick's
    np.testing.assert_allclose(unknown.theta, q)
    second = KF.kinematic_fdi_step(q, qd, none, none, g, cfg, first.evidence, (1, 0), previous_corrected=last)
    assert second.new_jpf == [] and second.counts[0] == 2
    np.testing.assert_allclose(second.theta, carried[0])
    settled = ISOLATION_SETTLED - 1
    late = KF.kinematic_fdi_step(q, qd, none, none, g, cfg, settled * first.evidence, (settled, 0), previous_corrected=last)
    assert late.new_jpf == [] and late.counts[0] == ISOLATION_SETTLED  # still open at the third sample
    np.testing.assert_allclose(late.theta, q)
    high = replace_cfg(cfg, alarm_jump=2.0 * first.jpf_statistic)  # the same alarm below the jump
    below = KF.kinematic_fdi_step(q, qd, none, none, g, high, previous_corrected=last)
    np.testing.assert_allclose(below.theta, q)
    quiet = KF.kinematic_fdi_step(consistent, np.zeros(6), none, none, g, cfg, previous_corrected=last)
    assert quiet.counts[0] == 0 and quiet.new_jpf == []  # no position alarm: the readings pass
    np.testing.assert_allclose(quiet.theta, consistent)


def replace_cfg(cfg, **changes):
    return dataclasses.replace(cfg, **changes)


def test_three_arms_that_all_disagree_keep_their_readings():
    """m = 3, wrong readings on arms 1 and 2 in one tick: every pair of arms disagrees, no arm is the
    suspect and the alarm counts no sample; nothing says the readings will be isolated soon, so they
    pass (carrying them on would go on for as long as the alarm stays open)."""
    g = default_geometry(PlantConfig(arms=3))
    cfg = KF.KinematicFdiConfig(sigma_q=1.04e-4, sigma_v=5.2e-3, period=0.05, alarm_jump=20.0)
    none = np.zeros(9, bool)
    q = K.cooperative_inverse_kinematics(np.zeros(3), g)
    q[[1, 4]] += 0.1
    last = (K.cooperative_inverse_kinematics(np.zeros(3), g), np.zeros(9))
    st = KF.kinematic_fdi_step(q, np.zeros(9), none, none, g, cfg, previous_corrected=last)
    assert st.jpf_statistic > cfg.alarm_jump and st.new_jpf == [] and st.counts[0] == 0
    np.testing.assert_allclose(st.theta, q)


def test_fdi_system_carries_its_own_last_outputs_over_a_wrong_readings_first_ticks():
    """The KinematicFDI system: its last tick's corrected outputs are state, so two carried ticks in a
    row advance the same angles twice at the same velocities; the third sample of the alarm passes this
    tick's readings."""
    from coopft_drake.simulation.diagram import build_diagram, make_kinematic_fdi

    s = _without_increment_test()
    cp = build_diagram(s).cooperative
    fdi = make_kinematic_fdi(s, cp)
    period = s.control.period
    rng = np.random.default_rng(3)
    q0, qd0 = _readings(cp.geometry, rng, np.array([0.01, -0.02, 0.1]), np.array([0.01, 0.02, -0.05]))
    ctx = fdi.CreateDefaultContext()
    fdi.GetInputPort("joint_position_measured").FixValue(ctx, q0)
    fdi.GetInputPort("joint_velocity_estimated").FixValue(ctx, qd0)
    sim = Simulator(fdi, ctx)
    sim.AdvanceTo(0.5 * period)  # the tick at 0 latches consistent outputs
    np.testing.assert_allclose(fdi.GetOutputPort("joint_position_corrected").Eval(ctx), q0)
    wrong = q0 + period * qd0
    wrong[[1, 4]] += 0.1
    fdi.GetInputPort("joint_position_measured").FixValue(ctx, wrong)
    outputs = []
    for k in range(3):
        outputs.append(fdi.GetOutputPort("joint_position_corrected").Eval(ctx).copy())
        np.testing.assert_allclose(fdi.GetOutputPort("joint_velocity_corrected").Eval(ctx), qd0)
        sim.AdvanceTo((k + 1.5) * period)
    np.testing.assert_allclose(outputs[0], q0 + period * qd0)
    np.testing.assert_allclose(outputs[1], q0 + 2 * period * qd0)
    np.testing.assert_allclose(outputs[2], wrong)


def test_a_wrong_reading_the_closure_isolates_a_tick_late_does_not_reach_the_controller():
    """Validation multi (seed 7, 10 runs per class) set 1 run 9: LJF arm 2 joint 1 (the locked law from
    1.15 s), then a JPF (bias of -0.20 rad) at arm 2 joint 2 from 2.132 s, which the closure isolates at
    its second sample (2.2 s). With ``fdi.alarm_jump`` (the default) the controller gets the carried
    readings at 2.15 s and the load reaches its goal; given the wrong reading (``alarm_jump: 0``), the
    locked law loses the load's tracking and the run ends in a safe stop."""
    sc = validation_multi_scenario(1, 9, [("LJF", 2, 1), ("JPF", 2, 2)])
    s = simulate(sc, progress=False).summary
    assert [(d["kind"], d["arm"], d["joint"]) for d in s["detections"]] == [("LJF", 2, 1), ("JPF", 2, 2)]
    assert s["safe_stop"] is None and s["final_load_error"]["position"] < 1e-3
    off = simulate(dataclasses.replace(sc, fdi=dataclasses.replace(sc.fdi, alarm_jump=0.0)), progress=False).summary
    assert off["safe_stop"] is not None and "tracking" in off["safe_stop"]["reason"]


def test_a_chain_stretched_by_a_free_joint_keeps_its_readings():
    """Validation multi set 1 run 4: FSJF arm 2 joint 2, then FSJF arm 1 joint 3 at 1.92 s. The second
    free joint's swing stretches the closed chain, and the position test opens an alarm near its threshold
    (1.2, then about 10 thresholds) that isolates no joint. The readings are right, and the controller
    needs them: carried on through such an alarm (``fdi.alarm_jump: 1``) the chain diverges. From the
    default jump on they pass, and both faults are declared."""
    sc = validation_multi_scenario(1, 4, [("FSJF", 2, 2), ("FSJF", 1, 3)])
    s = simulate(sc, progress=False).summary
    assert not s["diverged"]
    assert [(d["kind"], d["arm"], d["joint"]) for d in s["detections"]] == [("FSJF", 2, 2), ("FSJF", 1, 3)]
    every = simulate(dataclasses.replace(sc, fdi=dataclasses.replace(sc.fdi, alarm_jump=1.0)), progress=False).summary
    assert every["diverged"]


@pytest.mark.parametrize("seed", [22, 37])
def test_a_large_wrong_base_angle_is_isolated_at_its_first_sample(seed):
    """A JPF of -0.47 rad at arm 1 joint 1 (the protocols draw up to 0.5 rad): isolation judges each
    candidate's residual under its covariance, which depends on the arm's D (eq 5). Taken at the wrong
    reading, D is turned by 0.47 rad, and in these two load poses (of 40 drawn) the right joint's residual
    was judged too large on 6 samples in a row. At the candidate's corrected angle it passes on the first."""
    g = default_geometry(PlantConfig())
    cfg = KF.KinematicFdiConfig(sigma_q=1.04e-4, sigma_v=5.2e-3, period=0.05)
    none = np.zeros(6, bool)
    rng = np.random.default_rng(seed)
    x = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), rng.uniform(-0.3, 0.3)])
    q = K.cooperative_inverse_kinematics(x, g) + rng.normal(scale=1.04e-4, size=6)
    q[0] -= 0.47
    st = KF.kinematic_fdi_step(q, np.zeros(6), none, none, g, cfg)
    assert st.new_jpf == [0]
    consistent = K.cooperative_inverse_kinematics(x, g)
    np.testing.assert_allclose(st.theta[0], consistent[0], atol=2e-3)
