"""The velocity test widened by the chain's acceleration (``fdi.velocity_lag``): the readings of an
accelerating chain lag the motion, which must not look like a JVF, while a JVF still does."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from coopft_drake.fdi import kinematic as KF
from coopft_drake.fdi.kinematic_statistics import lagged_velocity_sigma
from coopft_drake.kinematics import planar as K
from coopft_drake.plant.cooperative import default_geometry
from coopft_drake.scenario import PlantConfig, Scenario, ScenarioError, load_scenario

SIGMA_Q, T = 1.1e-4, 0.05
SIGMA_V = math.sqrt(2) * SIGMA_Q / T
LAG = 0.05
NOISE = 6.0 * math.sqrt(6.0) * SIGMA_Q / T**2  # k_detect standard deviations of an angle second difference


def test_sigma_is_the_reading_noise_without_history_or_acceleration():
    th = np.array([0.1, 0.2, 0.3])
    assert lagged_velocity_sigma(SIGMA_V, SIGMA_Q, th, None, T, LAG, 6.0) == SIGMA_V
    steady = np.array([th - 0.01, th - 0.02])  # constant velocity: no second difference
    assert lagged_velocity_sigma(SIGMA_V, SIGMA_Q, th, steady, T, LAG, 6.0) == SIGMA_V
    noisy = steady.copy()
    noisy[0, 1] += 0.9 * NOISE * T**2 / 2  # a second difference just under the noise band
    assert lagged_velocity_sigma(SIGMA_V, SIGMA_Q, th, noisy, T, LAG, 6.0) == SIGMA_V
    assert lagged_velocity_sigma(SIGMA_V, SIGMA_Q, th, np.full((2, 3), np.nan), T, LAG, 6.0) == SIGMA_V
    for lag, period in ((0.0, T), (LAG, 0.0)):  # off
        assert lagged_velocity_sigma(SIGMA_V, SIGMA_Q, th, noisy * 0, period, lag, 6.0) == SIGMA_V


def test_sigma_grows_with_the_largest_acceleration_above_the_noise():
    a = np.array([0.0, 12.0, -3.0])  # rad/s^2 per joint
    th = np.array([0.5, -3.1, 3.1])  # joints 2 and 3 near -pi / pi: steps are wrapped
    recent = np.array([th, th])
    recent[1] = th + a * T**2  # theta_k - 2 theta_k-1 + theta_k-2 = a T^2 with theta_k-1 = theta_k
    recent[1] = K.wrap_angle(recent[1])
    want = math.hypot(SIGMA_V, LAG * T * (12.0 - NOISE))
    assert lagged_velocity_sigma(SIGMA_V, SIGMA_Q, th, recent, T, LAG, 6.0) == pytest.approx(want, rel=1e-9)
    th_nan = th.copy()
    th_nan[1] = np.nan  # a skipped joint: the next largest acceleration counts
    want = math.hypot(SIGMA_V, LAG * T * (3.0 - NOISE))
    assert lagged_velocity_sigma(SIGMA_V, SIGMA_Q, th_nan, recent, T, LAG, 6.0) == pytest.approx(want, rel=1e-9)


def test_nothing_widens_below_the_floor_acceleration():
    th = np.array([0.5, -3.1, 3.1])
    recent = np.array([th, K.wrap_angle(th + np.array([0.0, 12.0, -3.0]) * T**2)])
    assert lagged_velocity_sigma(SIGMA_V, SIGMA_Q, th, recent, T, LAG, 6.0, floor=12.5) == SIGMA_V
    want = math.hypot(SIGMA_V, LAG * T * (12.0 - 5.0))  # the floor above the noise band sets the excess
    assert lagged_velocity_sigma(SIGMA_V, SIGMA_Q, th, recent, T, LAG, 6.0, floor=5.0) == pytest.approx(want, rel=1e-9)


def _chain(geometry, k, w=10.0):
    """Angles and instantaneous velocities of sample k of a load at rest until sample 0, then swung at
    up to 2 m/s^2 and 5 rad/s^2 (an FSJF's swing)."""
    t = max(k, 0) * T
    x_o = np.array([0.02, 0.01, 0.05]) * (1 - np.cos(w * t))
    v_o = np.array([0.02, 0.01, 0.05]) * w * np.sin(w * t)
    q = K.cooperative_inverse_kinematics(x_o, geometry)
    ck = K.chain_kinematics(q, geometry)
    return q, np.concatenate([np.linalg.solve(ck.D[i], v_o) for i in range(geometry.num_arms)])


def _declared_jvfs(lag, bias=None, samples=30, floor=0.0):
    """JVFs declared on the swung chain of :func:`_chain` whose arm 1 joint 2 reads a velocity lagging by
    15 % of a one-sample difference's lag (its filter window shorter than the other joints'), every
    other reading exact; ``bias`` (joint, rad/s) adds a JVF from sample 10."""
    g = default_geometry(PlantConfig(arms=2))
    cfg = KF.KinematicFdiConfig(sigma_q=SIGMA_Q, sigma_v=SIGMA_V, velocity_lag=lag, period=T, velocity_lag_acceleration=floor)
    n = 6
    jpf, jvf = np.zeros(n, bool), np.zeros(n, bool)
    ev, counts, recent = np.zeros(2 * n), (0, 0), np.full((2, n), np.nan)
    q_prev = _chain(g, -5)[0]
    out = []
    for k in range(-4, samples):
        q, qd = _chain(g, k)
        qd[1] = 0.85 * qd[1] + 0.15 * (q[1] - q_prev[1]) / T
        q_prev = q
        if bias is not None and k >= 10:
            qd[bias[0]] += bias[1]
        st = KF.kinematic_fdi_step(q, qd, jpf, jvf, g, cfg, ev, counts, recent_theta=recent)
        ev, counts = st.evidence, tuple(int(c) for c in st.counts)
        recent = np.array([st.theta, recent[0]])
        jvf[st.new_jvf] = True
        out += [(k, i) for i in st.new_jvf]
    return out


def test_an_accelerating_chain_is_not_a_jvf_with_the_widening():
    assert _declared_jvfs(0.0) == [(1, 1)]  # the lagging reading, unwidened: a JVF in the swing's 2nd sample
    assert _declared_jvfs(LAG) == []
    assert _declared_jvfs(0.1, floor=5.0) == []  # the defaults: the swing reaches 8-16 rad/s^2


@pytest.mark.parametrize("joint", [0, 4])
@pytest.mark.parametrize("lag, floor", [(LAG, 0.0), (0.1, 5.0)])
def test_a_jvf_on_an_accelerating_chain_is_still_declared(joint, lag, floor):
    found = _declared_jvfs(lag, bias=(joint, 0.3), floor=floor)
    assert found and found[0][1] == joint and found[0][0] <= 12, found


def test_fdi_system_keeps_the_last_two_angles_and_widens_from_the_third_tick():
    """The system's state carries the corrected angles of the two ticks before: a step of the load held
    for two ticks is an acceleration only once three angles are in."""
    from coopft_drake.simulation.diagram import build_diagram, make_kinematic_fdi

    s = Scenario()
    cp = build_diagram(s).cooperative
    fdi = make_kinematic_fdi(s, cp)
    assert fdi._cfg.period == s.control.period and fdi._cfg.velocity_lag == s.fdi.velocity_lag
    assert fdi._cfg.velocity_lag_acceleration == s.fdi.velocity_lag_acceleration
    ctx = fdi.CreateDefaultContext()
    q0 = K.cooperative_inverse_kinematics(np.zeros(3), cp.geometry)
    fdi.GetInputPort("joint_position_measured").FixValue(ctx, q0)
    fdi.GetInputPort("joint_velocity_estimated").FixValue(ctx, np.zeros(6))
    sim = Simulator(fdi, ctx)
    sim.AdvanceTo(2.5 * s.control.period)
    recent = ctx.get_discrete_state(fdi._recent).value().reshape(2, 6)
    np.testing.assert_allclose(recent, [q0, q0], atol=1e-12)


def test_paper_method_and_bad_values():
    from coopft_drake.scenario.fdi import FdiConfig, resolve_fdi

    paper, default = resolve_fdi(FdiConfig(method="paper")), resolve_fdi(FdiConfig())
    assert (paper.velocity_lag, paper.velocity_lag_acceleration) == (0.0, 0.0)
    assert (default.velocity_lag, default.velocity_lag_acceleration) == (0.1, 5.0)
    for key in ("velocity_lag", "velocity_lag_acceleration"):
        for bad in ("-0.1", ".nan"):
            with pytest.raises(ScenarioError, match=rf"fdi.{key}\b"):
                load_scenario(overrides=[f"fdi: {{{key}: {bad}}}"])
