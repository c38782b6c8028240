"""Neural FDI: networks, model files, the LeafSystem's decision rule, and `coopft train` end to end."""

import json
import subprocess
import sys

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from coopft_drake.fdi import dataset as DS
from coopft_drake.fdi import networks as NN
from coopft_drake.fdi.neural import (
    ModelError,
    NeuralFDI,
    NeuralFdiModel,
    RbfnInference,
    default_model_path,
    load_model,
    save_model,
)


def _tiny_mlp(rng, hidden=5):
    return NN.MlpWeights(
        rng.normal(size=(hidden, 12)),
        rng.normal(size=hidden),
        rng.normal(size=(3, hidden)),
        rng.normal(size=3),
        rng.normal(size=12),
        rng.uniform(0.5, 2, 12),
        rng.normal(size=3),
        rng.uniform(0.5, 2, 3),
    )


def _tiny_model(arms=2, seed=0):
    rng = np.random.default_rng(seed)
    n = 3 * arms
    rbfn = NN.RbfnWeights(rng.normal(size=(7, 2 * n)), rng.uniform(0.5, 2, 7), rng.normal(size=(8, 6 * arms + 1)), np.ones(n))
    return NeuralFdiModel([_tiny_mlp(rng) for _ in range(arms)], rbfn, {"note": "test"})


def test_class_layout_round_trip():
    for arms in (2, 3):
        assert DS.num_classes(arms) == 6 * arms + 1
        assert DS.class_name(DS.class_index(None, 0, arms), arms) == (None, None, None)
        for kind in DS.ACTUATOR_KINDS:
            for idx in range(3 * arms):
                assert DS.class_name(DS.class_index(kind, idx, arms), arms) == (kind, idx // 3 + 1, idx % 3 + 1)


def test_mlp_learns_a_smooth_map_and_single_sample_inference_matches():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(3000, 12))
    Y = np.stack([np.sin(X[:, 0]) + 0.5 * X[:, 3], X[:, 1] * X[:, 2] * 0.3, np.tanh(X[:, 6] - X[:, 9])], axis=1)
    w, m = NN.train_mlp(X, Y, 37, seed=0, epochs=800)
    assert np.all(np.array(m["residual_std"]) < 0.15 * Y.std(0))  # explains > 97 % of each output's variance
    inf = NN.MlpInference(w)
    for x in X[:20]:
        np.testing.assert_allclose(inf(x), w.predict(x[None])[0], rtol=1e-10, atol=1e-12)


def test_rbfn_separates_clusters_and_single_sample_inference_matches():
    rng = np.random.default_rng(2)
    centres = rng.normal(scale=5, size=(13, 6))
    labels = np.repeat(np.arange(13), 60)
    R = centres[labels] + rng.normal(size=(len(labels), 6))
    Z = (rng.random((len(labels), 6)) < 0.1).astype(float)
    w, m = NN.train_rbfn(R, Z, labels, 13, np.ones(6), grid=(8, 8), seed=0)
    assert m["per_sample_accuracy"] > 0.9
    inf = RbfnInference(w)
    for k in range(10):
        np.testing.assert_allclose(inf(R[k], Z[k]), w.outputs(R[k : k + 1], Z[k : k + 1])[0], rtol=1e-9, atol=1e-12)


def test_som_is_deterministic_per_seed():
    U = np.random.default_rng(3).normal(size=(500, 4))
    np.testing.assert_array_equal(NN.kohonen_som(U, (4, 4), seed=1), NN.kohonen_som(U, (4, 4), seed=1))


@pytest.mark.parametrize("bad", [np.zeros((0, 12)), np.full((10, 12), np.nan)])
def test_training_refuses_empty_or_nan_data(bad):
    with pytest.raises(NN.TrainingDataError, match="empty|non-finite"):
        NN.train_mlp(bad, np.zeros((len(bad), 3)), 5, epochs=2)


def test_model_file_round_trip_and_errors(tmp_path):
    model = _tiny_model()
    path = tmp_path / "m.npz"
    save_model(path, model)
    back = load_model(path, 2)
    np.testing.assert_array_equal(back.mlps[1].W1, model.mlps[1].W1)
    np.testing.assert_array_equal(back.rbfn.W, model.rbfn.W)
    with pytest.raises(ModelError, match="trained for 2 arms, the scenario has 3"):
        load_model(path, 3)
    with pytest.raises(ModelError, match="not found"):
        load_model(tmp_path / "none.npz")
    (tmp_path / "corrupt.npz").write_bytes(b"not a zip")
    with pytest.raises(ModelError, match="corrupt.npz"):
        load_model(tmp_path / "corrupt.npz")


@pytest.mark.parametrize(
    "criterion, speed, declared",
    [("paper", 0.0, 4), ("joint", 0.1, 4), ("joint", 0.0, 6 + 4)],  # joint: the kind from zeta (at rest = LJF)
)
def test_decision_needs_d_consecutive_wins(criterion, speed, declared):
    """A model whose RBFN always picks class 4 (FSJF at arm 2 joint 2): declared at the d-th residual; by
    the joint criterion the kind follows the joint's motion over those samples."""
    model = _tiny_model()
    model.rbfn.W[:] = 0.0
    model.rbfn.W[-1, 4] = 1.0  # bias row -> class 4 always wins
    fdi = NeuralFDI(model, 0.05, consecutive=4, criterion=criterion)
    ctx = fdi.CreateDefaultContext()
    for name in ("joint_position", "wrist_wrench", "joint_torque_commanded"):
        fdi.GetInputPort(name).FixValue(ctx, np.zeros(6))
    fdi.GetInputPort("joint_velocity").FixValue(ctx, np.full(6, speed))
    sim = Simulator(fdi, ctx)
    sim.AdvanceTo(0.16)  # ticks at 0 (no previous sample), 0.05, 0.10, 0.15: three residuals
    assert np.all(np.isnan(fdi.GetOutputPort("joint_faults").Eval(ctx)))
    sim.AdvanceTo(0.21)  # the fourth
    faults = fdi.GetOutputPort("joint_faults").Eval(ctx)
    assert faults[declared] == pytest.approx(0.2) and np.isnan(np.delete(faults, declared)).all()


def _class_4_detector(speed, **kwargs):
    """(model, NeuralFDI, context) of a tiny model whose RBFN always votes class 4 (FSJF arm 2 joint 2),
    every joint moving at ``speed`` [rad/s], the other inputs zero."""
    model = _tiny_model()
    model.rbfn.W[:] = 0.0
    model.rbfn.W[-1, 4] = 1.0
    fdi = NeuralFDI(model, 0.05, **kwargs)
    ctx = fdi.CreateDefaultContext()
    for name in ("joint_position", "wrist_wrench", "joint_torque_commanded"):
        fdi.GetInputPort(name).FixValue(ctx, np.zeros(6))
    fdi.GetInputPort("joint_velocity").FixValue(ctx, np.full(6, speed))
    return model, fdi, ctx


@pytest.mark.parametrize("criterion, speed, declared", [("paper", 0.0, 4), ("joint", 0.0, 6 + 4), ("joint", 0.1, 4)])
def test_a_later_fault_needs_consecutive_after_fault_wins(criterion, speed, declared):
    """With a joint fault of arm 1 known (declared at t = 0) and max_faults = 2, the RBFN voting for arm 2
    joint 2 every sample declares it at the 8th residual (consecutive_after_fault = 8), not at the 4th;
    by the joint criterion its kind is judged on the last d = 8 samples of zeta."""
    known = np.full(12, np.nan)
    known[0] = 0.0  # FSJF arm 1 joint 1, known from the start
    _, fdi, ctx = _class_4_detector(
        speed, consecutive=4, criterion=criterion, max_faults=2, declared=known, consecutive_after_fault=8
    )
    assert fdi.consecutive_after_fault == 8
    sim = Simulator(fdi, ctx)
    sim.AdvanceTo(0.36)  # seven residuals (ticks 0.05 .. 0.35)
    assert np.isfinite(fdi.GetOutputPort("joint_faults").Eval(ctx)).sum() == 1
    sim.AdvanceTo(0.41)  # the eighth
    faults = fdi.GetOutputPort("joint_faults").Eval(ctx)
    assert faults[declared] == pytest.approx(0.4) and faults[0] == 0.0
    assert np.isfinite(faults).sum() == 2


def test_a_held_reading_holds_the_decision_for_its_tick_and_the_next():
    """On hardware (``link_status``), a tick whose readings are the last status held (a missed tick) and
    the tick after, whose residual starts from it, add no vote: the RBFN voting class 4 every sample
    declares it at 0.2 s (the fourth residual) with fresh readings, at 0.4 s after a held status at 0.15 s
    (votes at 0.05 and 0.1, held 0.15 and 0.2, then four from 0.25). A link fault holds it throughout."""
    from coopft_drake.sensors.link_status import LINK_STATUS_SIZE, LinkStatus

    def status(code=0.0, missed=0.0):
        s = LinkStatus(np.zeros(LINK_STATUS_SIZE))
        s.code, s.missed = code, missed
        return np.asarray(s)

    for held_at, declared in ((None, 0.2), (0.15, 0.4)):
        _, fdi, ctx = _class_4_detector(0.1, consecutive=4, link_input=True)
        link = fdi.GetInputPort("link_status")
        link.FixValue(ctx, status())
        sim = Simulator(fdi, ctx)
        if held_at is not None:
            sim.AdvanceTo(held_at - 0.01)
            link.FixValue(ctx, status(missed=1.0))
            sim.AdvanceTo(held_at + 0.01)
            link.FixValue(ctx, status())
        sim.AdvanceTo(declared - 0.01)
        assert np.isfinite(fdi.GetOutputPort("joint_faults").Eval(ctx)).sum() == 0, held_at
        sim.AdvanceTo(declared + 0.01)
        assert fdi.GetOutputPort("joint_faults").Eval(ctx)[4] == pytest.approx(declared), held_at
    _, fdi, ctx = _class_4_detector(0.1, consecutive=4, link_input=True)
    fdi.GetInputPort("link_status").FixValue(ctx, status(code=1.0))
    Simulator(fdi, ctx).AdvanceTo(1.0)
    assert np.isfinite(fdi.GetOutputPort("joint_faults").Eval(ctx)).sum() == 0


def test_a_declaration_the_supervisor_cancelled_is_withdrawn_but_kept_on_record():
    """joint_faults_cancelled: the FSJF of arm 2 joint 2 declared at 0.2 s and cancelled at 0.3 s stays in
    joint_faults (the record), but no longer fills the detector (its alarm is live again); the same
    column is not declared again, the joint's other kind is (the joint at rest: LJF)."""
    _, fdi, ctx = _class_4_detector(0.1, consecutive=4, max_faults=1)
    sim = Simulator(fdi, ctx)
    sim.AdvanceTo(0.21)
    assert fdi.GetOutputPort("joint_faults").Eval(ctx)[4] == pytest.approx(0.2)
    assert fdi.GetOutputPort("fault_alarm").Eval(ctx)[0] == 0.0  # full: one fault per run
    cancelled = np.full(12, np.nan)
    cancelled[4] = 0.3
    fdi.GetInputPort("joint_faults_cancelled").FixValue(ctx, cancelled)
    sim.AdvanceTo(0.81)  # moving: class 4 keeps winning, its column stays as it was
    faults = fdi.GetOutputPort("joint_faults").Eval(ctx)
    assert faults[4] == pytest.approx(0.2) and np.isfinite(faults).sum() == 1
    assert fdi.GetOutputPort("fault_alarm").Eval(ctx)[0] == 0.0  # no alarm for the column the test cleared
    assert np.isnan(fdi.GetOutputPort("joint_faults_in_force").Eval(ctx)).all()  # the kinematic FDI's view
    fdi.GetInputPort("joint_velocity").FixValue(ctx, np.zeros(6))  # now at rest: the LJF column
    sim.AdvanceTo(1.21)
    faults = fdi.GetOutputPort("joint_faults").Eval(ctx)
    assert faults[4] == pytest.approx(0.2) and np.isfinite(faults[6 + 4]) and faults[6 + 4] > 0.8


def test_a_withdrawn_declaration_unmasks_its_arm_and_restores_d():
    """Two faults allowed, d = 4 and 8 after a fault: arm 2 joint 2 declared at 0.2 s and cancelled at
    0.3 s; a vote for arm 1 joint 1 from then on is declared at its 4th counted sample (no fault in force:
    d = 4, nothing masked), as a first fault would be. A finding of the supervisor's on the withdrawn column is
    adopted over the withdrawn time."""
    model, fdi, ctx = _class_4_detector(0.1, consecutive=4, max_faults=2, consecutive_after_fault=8)
    sim = Simulator(fdi, ctx)
    sim.AdvanceTo(0.21)
    cancelled = np.full(12, np.nan)
    cancelled[4] = 0.3
    fdi.GetInputPort("joint_faults_cancelled").FixValue(ctx, cancelled)
    model.rbfn.W[-1, 4], model.rbfn.W[-1, 0] = 0.0, 1.0  # now class 0 (FSJF arm 1 joint 1) wins
    # the detector holds its decision for BRAKE_SETTLE_TICKS after its own declaration (0.25 .. 0.55 s),
    # then votes at 0.60 .. 0.75: the fourth declares (with arm 2 still masked, d = 8: at 0.95 s)
    sim.AdvanceTo(0.76)
    faults = fdi.GetOutputPort("joint_faults").Eval(ctx)
    assert faults[0] == pytest.approx(0.75) and faults[4] == pytest.approx(0.2)
    found = np.full(12, np.nan)
    found[4] = 0.9
    fdi.GetInputPort("joint_faults_found").FixValue(ctx, found)
    sim.AdvanceTo(1.01)
    assert fdi.GetOutputPort("joint_faults").Eval(ctx)[4] == pytest.approx(0.9)
    assert fdi.GetOutputPort("joint_faults_in_force").Eval(ctx)[4] == pytest.approx(0.9)


def test_the_first_fault_still_needs_d_wins_with_consecutive_after_fault():
    """consecutive_after_fault only applies once a joint fault is declared: the first comes at d = 4."""
    _, fdi, ctx = _class_4_detector(0.1, consecutive=4, max_faults=2, consecutive_after_fault=8)
    Simulator(fdi, ctx).AdvanceTo(0.21)  # the fourth residual
    assert fdi.GetOutputPort("joint_faults").Eval(ctx)[4] == pytest.approx(0.2)


def test_joint_criterion_judges_the_kind_on_the_last_d_samples():
    """A run buffer longer than d (a detector whose d grows after a fault): the kind comes from the last
    d samples only. Over the six samples [moving, moving, at rest x 4] with d = 6, zeta holds in 4 of 6:
    LJF (the whole 8-sample buffer, padded with zeros at the run's start, would say 4 of 8: FSJF)."""
    from coopft_drake.fdi.neural import joint_criterion

    faults = np.full(12, np.nan)
    last, count, zrun, f = -1, 0, np.zeros((8, 8)), None
    for i, z in enumerate([0, 0, 1, 1, 1, 1]):
        last, count, zrun, f = joint_criterion(4, np.full(6, float(z)), last, count, zrun, faults, 6, 0.05 * i)
    assert zrun.shape == (8, 8) and f is not None
    assert f[6 + 4] == pytest.approx(0.25) and np.isnan(f[4])
    with pytest.raises(ValueError, match="cannot judge d = 9"):
        joint_criterion(4, np.zeros(6), -1, 0, np.zeros((8, 8)), faults, 9, 0.0)


def test_joint_criterion_survives_kind_flicker():
    """The RBFN alternating FSJF j / LJF j keeps the joint's count going (the per-class count restarts)."""
    from coopft_drake.fdi.neural import fault_criterion, joint_criterion

    faults = np.full(12, np.nan)
    last, count, zrun, declared_at = -1, 0, np.zeros((8, 4)), None
    c_last, c_count, c_declared = -1, 0, None
    for i, k in enumerate([5, 11, 5, 11, 5, 11]):
        last, count, zrun, f = joint_criterion(k, np.zeros(6), last, count, zrun, faults, 4, 0.05 * i)
        if f is not None and declared_at is None:
            declared_at = (int(np.flatnonzero(np.isfinite(f))[0]), 0.05 * i)
        c_count, g = fault_criterion(k, c_last, c_count, faults, 4, 0.05 * i)
        c_last = k
        c_declared = c_declared or g
    assert declared_at == (5, pytest.approx(0.15)) and c_declared is None  # moving joint: FSJF at the 4th sample
    last, count, zrun, f = joint_criterion(12, np.zeros(6), 5, 3, np.zeros((8, 4)), faults, 4, 1.0)
    assert (last, count, f) == (-1, 0, None)  # normal won: the run restarts


def test_accumulated_residual_matches_training_features():
    """The online accumulation and the training features use one function: same numbers."""
    from coopft_drake.fdi.neural import accumulate_residual

    rng = np.random.default_rng(0)
    r = rng.normal(size=(10, 6))
    acc, online = np.zeros(6), []
    for x in r:
        acc = accumulate_residual(x, acc, 0.5)
        online.append(acc)
    np.testing.assert_allclose(online[-1], sum(0.5 ** (9 - k) * r[k] for k in range(10)))


def test_shipped_model_loads():
    model = load_model(default_model_path(2), 2)
    assert model.num_arms == 2 and model.mlps[0].hidden == 37
    assert "command" in model.meta["training"]


def test_train_end_to_end_on_a_tiny_data_set(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "coopft_drake",
            "train",
            "--out",
            str(tmp_path),
            "--seed",
            "3",
            "--workers",
            "2",
            "--mlp-runs",
            "2",
            "--per-class",
            "1",
            "--fault-free",
            "1",
            "--epochs",
            "100",
            "--no-progress",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["data"]["rbfn_runs"] == 13 and report["seed"] == 3
    load_model(tmp_path / "model_m2.npz", 2)
    r = subprocess.run([sys.executable, "-m", "coopft_drake", "train", "--per-class", "0"], capture_output=True, text=True)
    assert r.returncode == 2 and "--per-class" in r.stderr


def test_momentum_observer_recovers_an_unmodelled_joint_torque():
    """Simulate one free arm (no load, h = 0) with its own model plus a constant disturbance torque on
    joint 2; the observer's residual converges to that torque (De Luca & Mattone)."""
    from pydrake.systems.framework import DiagramBuilder

    from coopft_drake.fdi.momentum import momentum_residual_sequence
    from coopft_drake.kinematics.arm_dynamics import arm_bias, arm_mass_matrix
    from coopft_drake.plant.cooperative import add_cooperative_plant, arm_inertias
    from coopft_drake.scenario import PlantConfig

    cp = add_cooperative_plant(DiagramBuilder(), PlantConfig())
    arm = arm_inertias(cp)[0]
    T, dt, steps = 0.05, 0.0005, 20
    disturbance = np.array([0.0, 0.05, 0.0])
    q, qd = cp.q0[:3].copy(), np.zeros(3)
    Q, QD, TAU = [], [], []
    for k in range(steps):
        tau = 0.02 * np.array([np.sin(0.3 * k), np.cos(0.2 * k), 0.5])
        Q.append(q.copy())
        QD.append(qd.copy())
        TAU.append(tau)
        for _ in range(int(round(T / dt))):  # semi-implicit Euler through the tick, torque held
            qdd = np.linalg.solve(arm_mass_matrix(q, arm), tau + disturbance - arm_bias(q, qd, arm))
            qd = qd + dt * qdd
            q = q + dt * qd
    # Both arms fed the same motion: the residual of each is the disturbance.
    Q, QD, TAU = (np.hstack([np.array(a), np.array(a)]) for a in (Q, QD, TAU))
    R = momentum_residual_sequence(Q, QD, np.zeros_like(Q), TAU, cp.geometry, [arm, arm])
    # K = 8/s: after ~10 samples (0.5 s) within 15 % (the 20 Hz rectangle rule limits it as the arm speeds up)
    np.testing.assert_allclose(R[12:, :3], np.tile(disturbance, (steps - 12, 1)), atol=0.15 * 0.05)


def test_momentum_detector_runs_in_the_diagram_and_finds_the_fig3_fault():
    from coopft_drake.scenario import default_scenario
    from coopft_drake.simulation.run import simulate

    s = default_scenario()
    s.fdi.detector = "momentum"
    r = simulate(s, progress=False).summary
    assert r["completed"] and r["detections"] and r["detections"][0]["kind"] == "FSJF"


def test_online_residuals_equal_the_training_features():
    """The NeuralFDI system, fed a recorded run tick by tick, computes exactly the (accumulated) residuals
    the RBFN was trained on (coopft_drake.fdi.dataset.residual_features): no train/online mismatch (up to
    its declaration, after which the detector holds and restarts its accumulation, BRAKE_SETTLE_TICKS)."""
    from coopft_drake.fdi import dataset as DS
    from coopft_drake.training import simulate_run

    model = load_model(default_model_path(2), 2)
    assert model.residual_leak > 0.0
    run = simulate_run(DS.RunSpec(9_123_456, 1.5, 0.45, 0.1, 2, ("FSJF", 2, 0.6)))
    R, _, _, _ = DS.residual_features(run, model.mlps, 4e-3, model.residual_leak)
    fdi = NeuralFDI(model, 0.05)
    ctx = fdi.CreateDefaultContext()
    acc_index = fdi._acc  # the accumulated-residual state group (no output port exposes it)
    online = []
    for k in range(len(run.time)):
        ctx.SetTime(run.time[k])
        fdi.GetInputPort("joint_position").FixValue(ctx, run.q[k])
        fdi.GetInputPort("joint_velocity").FixValue(ctx, run.qd[k])
        fdi.GetInputPort("wrist_wrench").FixValue(ctx, run.h[k])
        # the torque input is the controller's held output: what it commanded at the previous tick
        fdi.GetInputPort("joint_torque_commanded").FixValue(ctx, run.tau[k - 1] if k else np.zeros(6))
        ctx.SetDiscreteState(fdi.EvalUniquePeriodicDiscreteUpdate(ctx))
        if k:
            if np.isfinite(fdi.GetOutputPort("joint_faults").Eval(ctx)).any():
                R = R[: len(online)]
                break
            online.append(ctx.get_discrete_state(acc_index).value().copy())
            np.testing.assert_allclose(  # the raw residual output (Fig 5) is eq 12 itself
                fdi.GetOutputPort("residual").Eval(ctx),
                R[k - 1] - model.residual_leak * (R[k - 2] if k > 1 else 0.0),
                atol=1e-12,
            )
    assert len(online) > 10
    np.testing.assert_allclose(np.array(online), R, rtol=1e-9, atol=1e-12)


def test_a_second_fault_needs_max_joint_faults_and_another_arm():
    """With max_faults = 2 an arm with a declared fault is masked and a later fault of the other arm is
    declared; with the default 1, or on the same arm, it is not."""
    from coopft_drake.fdi.neural import joint_criterion

    faults = np.full(12, np.nan)
    faults[0] = 1.0  # FSJF arm 1 joint 1 declared
    for max_faults, k, expect in ((1, 4, False), (2, 4, True), (2, 1, False)):
        last, count, zrun, declared = -1, 0, np.zeros((8, 4)), None
        for i in range(4):
            last, count, zrun, f = joint_criterion(k, np.zeros(6), last, count, zrun, faults, 4, 2.0 + 0.05 * i, max_faults)
            declared = declared if f is None else f
        assert (declared is not None) == expect, (max_faults, k)
        if expect:
            assert declared[k] == pytest.approx(2.15) and declared[0] == 1.0


def test_three_arm_model_ships_and_a_three_arm_fsjf_is_reconfigured():
    """m = 3 end to end: the shipped 3-arm model detects an FSJF and the supervisor switches to the
    passive-joint law of eq 22 (m odd); the load reaches its goal."""
    from coopft_drake.scenario import load_scenario
    from coopft_drake.simulation.run import simulate

    model = load_model(default_model_path(3), 3)
    assert model.num_arms == 3 and len(model.mlps) == 3
    sc = load_scenario(
        overrides=["plant: {arms: 3}", "faults: [{kind: FSJF, arm: 2, joint: 2, onset: 1.0}]", "active_isolation: false"]
    )
    s = simulate(sc, progress=False).summary
    assert s["isolated_correctly"] and not s["diverged"] and s["reconfigurations"][0]["controller"] == "passive"
    assert s["final_load_error"]["position"] < 5e-3 and s["final_load_error"]["orientation"] < 0.02


def test_a_model_serves_only_its_control_period(tmp_path):
    """The MLPs predict one period ahead: a scenario at another period is refused, naming the file."""
    from coopft_drake.scenario import load_scenario
    from coopft_drake.simulation.diagram import build_diagram

    assert load_model(default_model_path(2), 2).control_period == 0.05
    sc = load_scenario(overrides=["control: {period: 0.025}"])
    with pytest.raises(ModelError, match=r"default_m2.npz was trained at control.period 0.05 s.*0.025"):
        build_diagram(sc)
    r = subprocess.run(
        [sys.executable, "-m", "coopft_drake", "train", "--period", "0", "--out", str(tmp_path / "t")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "--period" in r.stderr


def test_confident_vote_is_the_joints_lead_over_every_other_class():
    from coopft_drake.fdi.neural_decision import confident_vote

    out = np.zeros(13)
    out[[4, 10, 2, 12]] = [0.9, 0.95, 0.3, 0.4]  # FSJF and LJF of joint 4, FSJF of joint 2, normal
    assert confident_vote(out, 10, 6) == pytest.approx(0.55)  # 0.95 over normal's 0.4
    assert confident_vote(out, 4, 6) == pytest.approx(0.55)  # the joint's larger output, whichever won
    assert confident_vote(out, 12, 6) == -np.inf


@pytest.mark.parametrize(
    "margin, known, declared_at", [(None, False, 0.2), (0.5, False, 0.15), (1.5, False, 0.2), (0.5, True, 0.2)]
)
def test_a_clear_vote_is_declared_one_sample_sooner(margin, known, declared_at):
    """The RBFN voting class 4 with a lead of 1.0 over every other class: with ``confident_margin`` below
    that lead the joint is declared at the third residual instead of the fourth; not with a larger
    margin, and not once a joint fault is declared (a known FSJF of arm 1: ``consecutive_after_fault``
    = d = 4 decides)."""
    declared = np.full(12, np.nan)
    if known:
        declared[0] = 0.0
    _, fdi, ctx = _class_4_detector(0.1, consecutive=4, max_faults=2, declared=declared, confident_margin=margin)
    Simulator(fdi, ctx).AdvanceTo(0.21)
    assert fdi.GetOutputPort("joint_faults").Eval(ctx)[4] == pytest.approx(declared_at)


@pytest.mark.parametrize("margin, declared_at", [(None, 0.2), (0.5, 0.2), (1.5, None)])
def test_after_a_fault_only_a_clear_vote_is_declared(margin, declared_at):
    """With a joint fault of arm 1 known, the RBFN voting class 4 with a lead of 1.0: with
    ``confident_margin_after_fault`` below that lead the joint is declared at the d-th residual as
    before; above it, never (the run goes on, every vote as unclear)."""
    known = np.full(12, np.nan)
    known[0] = 0.0
    _, fdi, ctx = _class_4_detector(0.1, consecutive=4, max_faults=2, declared=known, confident_margin_after_fault=margin)
    Simulator(fdi, ctx).AdvanceTo(0.41)
    got = fdi.GetOutputPort("joint_faults").Eval(ctx)[4]
    assert np.isnan(got) if declared_at is None else got == pytest.approx(declared_at)


def test_the_kind_by_the_angle_readings_when_zeta_lags():
    """With lock_span the kind comes from the joint's angle readings over the run: a lock whose velocity
    readings still lag (zeta 0, 0, 1: FSJF by zeta) but whose readings stay within the span is an LJF; a
    free joint leaving rest (zeta 1, 1, 1: LJF by zeta) whose readings move is an FSJF. Without lock_span
    zeta decides (the paper-era rule)."""
    from coopft_drake.fdi.neural import joint_criterion, run_at_rest

    band = 0.35e-3
    locked = (np.array([0, 0, 1.0]), -0.8976 + np.array([0.0, -0.29e-3, -0.29e-3]))  # set 1 run 56, validation
    leaving = (np.array([1.0, 1, 1]), 0.5 + np.array([0.0, 0.4e-3, 1.2e-3]))
    for (zeta, q), lock_kind, zeta_kind in ((locked, "LJF", "FSJF"), (leaving, "FSJF", "LJF")):
        for span, expect in ((2 * band, lock_kind), (None, zeta_kind)):
            faults = np.full(12, np.nan)
            last, count, run, f = -1, 0, np.zeros((8, 4)), None
            for i in range(3):
                readings = np.zeros(6)
                readings[2] = q[i]
                last, count, run, f = joint_criterion(
                    2, np.full(6, zeta[i]), last, count, run, faults, 3, 0.05 * i, readings=readings, lock_span=span
                )
            assert f is not None
            assert np.isfinite(f[2 + 6]) == (expect == "LJF"), (zeta, span)
            assert run_at_rest(run, 2, 3, span) == (expect == "LJF")
    with pytest.raises(ValueError, match="readings"):
        joint_criterion(2, np.zeros(6), -1, 0, np.zeros((8, 4)), np.full(12, np.nan), 3, 0.0, lock_span=2 * band)


def test_a_lock_the_classifier_puts_on_a_moving_neighbour():
    """With lock_arm, votes for the LJF class of a joint whose readings move while exactly one other joint
    of its arm is at rest declare that one an LJF. The readings are validation multi set 1 run 166's (arm
    1 over the three votes after its joint 2 locked at 2.55 s under the law of arm 2's locked joint 2; the
    classifier voted LJF of joint 1): joint 1 spans 1.05 mrad, joint 2 0.19, joint 3 0.86, against 2 d =
    0.7. The vote stands (an FSJF of joint 1) without lock_arm, with two other joints at rest, and unless
    every vote is for the LJF class (a free joint swings while a neighbour can be still: validation set 1
    run 5's free wrist got FSJF votes, realistic set 1 run 115's LJF, LJF, FSJF); a voted joint at rest is
    its own lock."""
    from coopft_drake.fdi.neural import joint_criterion, locked_joint

    band = 0.35e-3
    readings = 1e-3 * np.array(
        [[-682.14, 1828.22, -1230.73], [-681.66, 1828.31, -1230.25], [-681.09, 1828.41, -1229.87]]
    )  # samples x arm 1's joints
    faults = np.full(12, np.nan)
    faults[6 + 4] = 1.2  # arm 2 joint 2 locked, declared
    still_three = readings.copy()
    still_three[:, 2] = readings[0, 2]  # joint 3 at rest too
    voted_still = readings[:, [1, 0, 2]]  # the voted joint 1 at rest, joint 2 moving
    lj, fj = (6, 6, 6), (0, 0, 0)  # the RBFN's classes over the votes: LJF and FSJF of arm 1 joint 1
    for arm1, votes, lock_arm, expect in (
        (readings, lj, True, ("LJF", 1)),
        (readings, lj, False, ("FSJF", 0)),
        (readings, fj, True, ("FSJF", 0)),
        (readings, (6, 6, 0), True, ("FSJF", 0)),
        (still_three, lj, True, ("FSJF", 0)),
        (voted_still, fj, True, ("LJF", 0)),
    ):
        last, count, run, f = -1, 0, np.zeros((8, 4)), None
        for i in range(3):
            q = np.zeros(6)
            q[:3] = arm1[i]
            last, count, run, f = joint_criterion(
                votes[i], np.zeros(6), last, count, run, faults, 3, 2.65 + 0.05 * i, 2, q, 2 * band, lock_arm
            )
        case = (votes, lock_arm, expect)
        assert f is not None, case
        kind, joint = expect
        column = joint + (6 if kind == "LJF" else 0)
        assert f[column] == pytest.approx(2.75) and np.sum(np.isfinite(f)) == 2, case
        assert locked_joint(run, 0, 3, 2 * band, lock_arm) == (joint if kind == "LJF" else None), case
    with pytest.raises(ValueError, match="lock_arm"):
        joint_criterion(0, np.zeros(6), -1, 0, np.zeros((8, 4)), faults, 3, 0.0, 2, np.zeros(6), None, True)
    with pytest.raises(ValueError, match="rows"):
        joint_criterion(0, np.zeros(6), -1, 0, np.zeros((2, 4)), faults, 3, 0.0)


def test_lock_arm_waits_for_a_first_fault_and_skips_a_cancelled_lock():
    """The NeuralFDI applies lock_arm only once a joint fault is in force: LJF votes for arm 2 joint 2,
    whose readings move with joint 1's while joint 3's stay still, declare an FSJF of joint 2 with nothing
    declared, the lock of joint 3 after a known fault of arm 1, and an FSJF of joint 2 again when a test
    has cancelled joint 3's lock (the declaration record keeps it: the vote stands instead of waiting)."""
    from pydrake.systems.analysis import Simulator

    def declared_column(known, cancelled=None):
        model = _tiny_model()
        model.rbfn.W[:] = 0.0
        model.rbfn.W[-1, 6 + 4] = 1.0  # every sample votes LJF of arm 2 joint 2
        fdi = NeuralFDI(model, 0.05, 4, max_faults=2, declared=known, lock_span=0.7e-3, lock_arm=True)
        ctx = fdi.CreateDefaultContext()
        for name in ("wrist_wrench", "joint_torque_commanded", "joint_velocity"):
            fdi.GetInputPort(name).FixValue(ctx, np.zeros(6))
        if cancelled is not None:
            fdi.GetInputPort("joint_faults_cancelled").FixValue(ctx, cancelled)
        sim = Simulator(fdi, ctx)
        for i in range(7):
            q = np.zeros(6)
            q[[3, 4]] = 2e-3 * i  # arm 2 joints 1 and 2 move, joint 3 stays
            fdi.GetInputPort("joint_position").FixValue(ctx, q)
            sim.AdvanceTo(0.05 * i + 0.001)
        new = np.isfinite(fdi.GetOutputPort("joint_faults").Eval(ctx)) & ~np.isfinite(known)
        return [int(c) for c in np.flatnonzero(new)]

    none = np.full(12, np.nan)
    arm1 = none.copy()
    arm1[0] = 0.0  # FSJF arm 1 joint 1, known
    assert declared_column(none) == [4]  # the vote's own joint, an FSJF (it moves)
    assert declared_column(arm1) == [6 + 5]  # the still joint's lock
    gone = arm1.copy()
    gone[6 + 5] = 0.0  # arm 2 joint 3's lock declared at the start ...
    cancelled = np.full(12, np.nan)
    cancelled[6 + 5] = 0.0  # ... and cancelled by a test
    assert declared_column(gone, cancelled) == [4]


def test_lock_arm_defaults_and_the_paper_method_turns_it_off():
    from coopft_drake.scenario import ScenarioError, load_scenario, resolve_fdi
    from coopft_drake.simulation.controller_side import make_neural_fdi

    assert resolve_fdi(load_scenario(None, []).fdi).lock_arm is True
    assert resolve_fdi(load_scenario(None, ["fdi: {method: paper}"]).fdi).lock_arm is False
    with pytest.raises(ScenarioError, match="fdi.lock_arm"):
        load_scenario(None, ["fdi: {lock_arm: sometimes}"])
    assert make_neural_fdi(load_scenario(None, ["fdi: {lock_span: 0}"]))._lock_arm is False  # no effect without a span
    # the momentum baseline's joint criterion names the kind the same way
    from pydrake.systems.framework import DiagramBuilder

    from coopft_drake.plant.cooperative import add_cooperative_plant
    from coopft_drake.plant.station import velocity_filter_band
    from coopft_drake.simulation.controller_side import make_momentum_fdi

    scenario = load_scenario(None, ["fdi: {detector: momentum}"])
    cp = add_cooperative_plant(DiagramBuilder(), scenario.plant)
    momentum = make_momentum_fdi(scenario, cp)
    assert momentum._lock_span == pytest.approx(2.0 * velocity_filter_band(scenario.sensors)) and momentum._lock_arm
    off = make_momentum_fdi(load_scenario(None, ["fdi: {detector: momentum, lock_span: 0}"]), cp)
    assert off._lock_span is None and off._lock_arm is False


def test_lock_span_is_checked_and_the_paper_method_turns_it_off():
    from coopft_drake.scenario import ScenarioError, load_scenario, resolve_fdi

    assert resolve_fdi(load_scenario(None, ["fdi: {method: paper}"]).fdi).lock_span == 0.0
    assert resolve_fdi(load_scenario(None, []).fdi).lock_span == 2.0
    for bad in ("-1", ".nan"):
        with pytest.raises(ScenarioError, match="fdi.lock_span"):
            load_scenario(None, [f"fdi: {{lock_span: {bad}}}"])
