"""The velocity increment test (coopft_drake/fdi/increment.py): a velocity reading the board's filter
made agrees with its joint's last encoder increment within the filter's band; one that does not is a JVF."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from coopft_drake.fdi import kinematic as KF
from coopft_drake.fdi.increment import INCREMENT_CONSECUTIVE, increment_exceedances, increment_residual
from coopft_drake.kinematics import planar as K
from coopft_drake.plant.station import encoder_resolution
from coopft_drake.scenario import FaultConfig, PlantConfig, Scenario, ScenarioError
from coopft_drake.scenario.loading import load_scenario
from coopft_drake.sensors.encoders import quantize
from coopft_drake.sensors.velocity_filter import default_band, end_fit_slopes
from coopft_drake.simulation.run import simulate

T = 0.05
RES = encoder_resolution(65536)
NOISE = 1.0e-4
BAND = default_band(RES, NOISE)


def _filtered(y: np.ndarray, window: int = 8) -> np.ndarray:
    """The board's velocity readings of encoder samples y (k, n): the end-fit filter at every sample, its
    history filled with the first sample (as AdaptiveVelocityFilter starts)."""
    hist = [y[0].tolist()] * window
    out = []
    for row in y:
        out.append(end_fit_slopes(hist + [row.tolist()], T, BAND))
        hist = hist[1:] + [row.tolist()]
    return np.array(out)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_reading_of_the_filter_is_within_the_band_of_its_last_increment(seed):
    """The bound the test rests on, against the filter itself: rest, constant speed, hard accelerations
    (an FSJF's swing: 15 rad/s^2) and a jump (a JPF's bias, which corrupts both sides alike)."""
    rng = np.random.default_rng(seed)
    t = np.arange(400) * T
    q = np.stack(
        [
            np.zeros_like(t),
            0.3 * t,
            0.5 * np.sin(2.0 * t) + 7.5 * np.clip(t - 10.0, 0.0, None) ** 2,
            np.cumsum(rng.normal(scale=0.01, size=t.size)),
        ],
        axis=1,
    )
    q[200:, 0] += 0.2
    y = np.array(quantize(q + rng.normal(scale=NOISE, size=q.shape), RES))
    v = _filtered(y)
    r = increment_residual(y[1:], y[:-1], v[1:], T)
    assert np.abs(r).max() <= BAND * (1.0 + 1e-9)
    assert np.abs(r).max() > 0.5 * BAND  # not vacuous: the bound is reached within a factor of 2


def test_counts_need_consecutive_ticks_above_the_bound():
    r = np.array([0.0, 2e-3, 2e-3, np.nan])
    excluded = np.array([False, False, True, False])
    counts, bad = increment_exceedances(r, 1e-3, excluded, np.zeros(4))
    assert counts.tolist() == [0.0, 1.0, 0.0, 0.0] and bad == []
    counts, bad = increment_exceedances(r, 1e-3, excluded, counts)
    assert counts.tolist() == [0.0, 2.0, 0.0, 0.0] and bad == [1] and INCREMENT_CONSECUTIVE == 2
    counts, bad = increment_exceedances(np.array([0.0, 5e-4, 0.0, 0.0]), 1e-3, excluded, counts)
    assert counts.tolist() == [0.0] * 4 and bad == []


def _frozen_run(geometry, cfg, frozen_joint, onset, ticks, actuator_faulty=None):
    """Ticks of kinematic_fdi_step on a slow closed-chain motion whose velocities come from the one-sample
    increment of exact angles; ``frozen_joint``'s reading freezes at ``onset``. Returns (tick, joint) of
    each JVF declared."""
    n = 3 * geometry.num_arms
    jpf, jvf = np.zeros(n, bool), np.zeros(n, bool)
    ev, counts, prev, inc = np.zeros(2 * n), (0, 0), None, None
    out, frozen = [], None
    for k in range(ticks):
        x_o = np.array([0.0, 0.0, 0.05 * np.sin(0.15 * k)])
        q = K.cooperative_inverse_kinematics(x_o, geometry)
        qd = np.zeros(n) if prev is None else (q - prev) / T
        if k == onset:
            frozen = qd[frozen_joint]
        if frozen is not None:
            qd[frozen_joint] = frozen
        st = KF.kinematic_fdi_step(
            q, qd, jpf, jvf, geometry, cfg, ev, counts, actuator_faulty, previous_reading=prev, increment_counts=inc
        )
        ev, counts, inc, prev = st.evidence, tuple(int(c) for c in st.counts), st.increment_counts, q
        jpf[st.new_jpf] = True
        jvf[st.new_jvf] = True
        out += [(k, j) for j in st.new_jvf]
    return out


def test_a_frozen_reading_is_declared_at_its_joint_when_the_joint_moves_away_from_it():
    """Declared INCREMENT_CONSECUTIVE ticks after the reading first breaks the bound, on the arm of a
    declared FSJF too (whose closure tests are blocked), at the frozen joint; with the test off the
    closure tests see nothing of it in the same ticks."""
    from coopft_drake.plant.cooperative import default_geometry

    g = default_geometry(PlantConfig())
    sigma_q = 1.1e-4
    cfg = KF.KinematicFdiConfig(sigma_q=sigma_q, sigma_v=np.sqrt(2) * sigma_q / T, period=T, increment_threshold=1.1 * BAND)
    onset = 10
    found = _frozen_run(g, cfg, 1, onset, 40)
    assert len(found) == 1 and found[0][1] == 1
    assert onset + INCREMENT_CONSECUTIVE <= found[0][0] <= onset + 6
    fsjf = np.zeros(6, bool)
    fsjf[0] = True
    assert _frozen_run(g, cfg, 1, onset, 40, actuator_faulty=fsjf) == found
    off = KF.KinematicFdiConfig(sigma_q=sigma_q, sigma_v=cfg.sigma_v, period=T)
    assert _frozen_run(g, off, 1, onset, 40) == []
    assert _frozen_run(g, cfg, 1, 1000, 40) == []  # nothing frozen: nothing declared


def test_fdi_system_declares_a_velocity_reading_that_disagrees_with_still_encoders():
    """The LeafSystem: angle readings that do not change and a velocity reading of 0.02 rad/s (below what
    the closure tests isolate) give a JVF INCREMENT_CONSECUTIVE ticks after the first tick with a
    previous reading; fdi.velocity_increment 0 and the paper's method run no increment test."""
    from coopft_drake.simulation.diagram import build_diagram, make_kinematic_fdi

    cp = build_diagram(Scenario()).cooperative
    q = K.cooperative_inverse_kinematics(np.zeros(3), cp.geometry)
    qd = np.zeros(6)
    qd[4] = 0.02

    def declarations(scenario):
        fdi = make_kinematic_fdi(scenario, cp)
        ctx = fdi.CreateDefaultContext()
        fdi.GetInputPort("joint_position_measured").FixValue(ctx, q)
        fdi.GetInputPort("joint_velocity_estimated").FixValue(ctx, qd)
        sim = Simulator(fdi, ctx)
        period = scenario.control.period
        out = []
        for k in range(8):
            sim.AdvanceTo((k + 0.5) * period)
            decl = fdi.GetOutputPort("sensor_faults").Eval(ctx)[6:]
            out += [(k, int(j)) for j in np.flatnonzero(np.isfinite(decl)) if int(j) not in [x for _, x in out]]
        return out

    assert declarations(Scenario()) == [(INCREMENT_CONSECUTIVE, 4)]
    assert declarations(load_scenario(overrides=["fdi: {velocity_increment: 0}"])) == []
    assert declarations(load_scenario(overrides=["fdi: {method: paper}"])) == []


def test_a_whole_run_declares_a_frozen_base_reading_the_closure_tests_miss():
    """A frozen velocity reading of arm 1 joint 1 at 0.8 s, where the joint's speed turns: declared within
    0.2 s (2 ticks after the true speed leaves the frozen reading by the bound), the load at its goal;
    without the increment test it is never declared."""
    s = Scenario(duration=3.0)
    s.faults = [FaultConfig(kind="JVF", arm=1, joint=1, onset=0.8, mode="frozen")]
    r = simulate(s, progress=False).summary
    assert [(d["kind"], d["arm"], d["joint"]) for d in r["detections"]] == [("JVF", 1, 1)]
    assert r["detections"][0]["time"] <= 0.8 + 2 * INCREMENT_CONSECUTIVE * s.control.period + 1e-9
    assert r["final_load_error"]["position"] < 1e-3
    s.fdi.velocity_increment = 0.0
    assert simulate(s, progress=False).summary["detections"] == []


@pytest.mark.parametrize("value", [0.5, -1.0, float("nan")])
def test_a_bound_below_the_band_is_refused_naming_the_field(value):
    with pytest.raises(ScenarioError, match="fdi.velocity_increment"):
        load_scenario(overrides=[f"fdi: {{velocity_increment: {value}}}"])


def test_fdi_system_compares_new_statuses_only_when_the_link_holds_one():
    """Hardware runs: a status the link did not deliver in time leaves the station's last readings held
    (link_status.missed > 0). Held readings of a moving joint break the bound twice (the held tick and the
    next); with the station's link_status the test skips both, without it they would declare a JVF."""
    from coopft_drake.sensors.link_status import LINK_STATUS_SIZE, LinkStatus
    from coopft_drake.simulation.diagram import build_diagram, make_kinematic_fdi

    s = Scenario()
    cp = build_diagram(s).cooperative
    period = s.control.period

    def angles(k):  # the load turning at 0.2 rad/s: a closed-chain motion
        return K.cooperative_inverse_kinematics(np.array([0.0, 0.0, 0.2 * period * k]), cp.geometry)

    def declarations(link: bool):
        """(tick, stacked index) of every JPF and JVF declared (JVF indices + 6)."""
        s.hardware = link  # the hardware station's link_status input
        fdi = make_kinematic_fdi(s, cp)
        ctx = fdi.CreateDefaultContext()
        sim = Simulator(fdi, ctx)
        held = (angles(0), np.zeros(6))
        out = []
        for k in range(8):
            status = LinkStatus(np.zeros(LINK_STATUS_SIZE))
            q, qd = angles(k), (angles(k) - angles(k - 1)) / period
            if k == 4:  # the status of tick 4 is late: tick 3's readings are held
                q, qd = held
                status.missed = 1
            held = (q, qd)
            fdi.GetInputPort("joint_position_measured").FixValue(ctx, q)
            fdi.GetInputPort("joint_velocity_estimated").FixValue(ctx, qd)
            if link:
                fdi.GetInputPort("link_status").FixValue(ctx, np.asarray(status))
            sim.AdvanceTo((k + 0.5) * period)
            decl = fdi.GetOutputPort("sensor_faults").Eval(ctx)
            out += [(k, int(j)) for j in np.flatnonzero(np.isfinite(decl)) if int(j) not in [x for _, x in out]]
        return out

    assert declarations(link=True) == []
    found = declarations(link=False)
    assert found and all(k == 5 and j >= 6 for k, j in found)  # JVFs, at the tick after the held one
