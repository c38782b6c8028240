"""Per-mode MLPs of the neural FDI: the model file, which MLP the detector uses, the mode data, the fit's
selection and scale, and `coopft train --modes-for`."""

import json
import subprocess
import sys

import numpy as np
import pytest
from test_neural_fdi import _tiny_mlp, _tiny_model

from coopft_drake.fdi import dataset as DS
from coopft_drake.fdi import networks as NN
from coopft_drake.fdi.mode_training import fit_modes, mode_scale
from coopft_drake.fdi.neural import ModelError, NeuralFDI, load_model, save_model
from coopft_drake.fdi.neural_model import ModeMlp


def _mlp(rng, hidden=5):
    return _tiny_mlp(rng, hidden)


def _model(rng, modes=()):
    model = _tiny_model(seed=int(rng.integers(1 << 30)))
    model.modes = list(modes)
    return model


def test_model_file_round_trip_with_modes_and_bad_modes(tmp_path):
    rng = np.random.default_rng(0)
    mode = ModeMlp("FSJF", 1, 1, _mlp(rng, 4), np.array([0.5, 1.0, 0.25]))
    path = tmp_path / "m.npz"
    save_model(path, _model(rng, [mode]))
    back = load_model(path, 2)
    assert [(m.kind, m.index, m.arm) for m in back.modes] == [("FSJF", 1, 1)]
    np.testing.assert_array_equal(back.modes[0].weights.W1, mode.weights.W1)
    np.testing.assert_array_equal(back.modes[0].scale, [0.5, 1.0, 0.25])
    save_model(path, _model(rng))  # a model without modes loads with none
    assert load_model(path, 2).modes == []
    for bad, match in (
        (ModeMlp("JPF", 1, 1, _mlp(rng), np.ones(3)), "kind one of FSJF, LJF"),
        (ModeMlp("LJF", 1, 0, _mlp(rng), np.ones(3)), "the arm of the declared joint"),
        (ModeMlp("LJF", 6, 0, _mlp(rng), np.ones(3)), r"index is 6, expected an integer in \[0, 6\)"),
        (ModeMlp("LJF", 4, 0, _mlp(rng), np.array([0.5, 1.5, 1.0])), "outside \\(0, 1\\]"),
    ):
        save_model(path, _model(rng, [bad]))
        with pytest.raises(ModelError, match=match):
            load_model(path, 2)
    save_model(path, _model(rng, [mode, mode]))
    with pytest.raises(ModelError, match="a second entry"):
        load_model(path, 2)


def _residual(fdi, x_prev, qd, tau, declared_fsjf0: bool):
    ctx = fdi.CreateDefaultContext()
    if declared_fsjf0:
        faults = np.full(12, np.nan)
        faults[0] = 0.5
        ctx.get_mutable_discrete_state(fdi._faults).SetFromVector(faults)
    ctx.get_mutable_discrete_state(fdi._prev).SetFromVector(np.concatenate([x_prev, [1.0]]))
    fdi.GetInputPort("joint_position").FixValue(ctx, np.zeros(6))
    fdi.GetInputPort("joint_velocity").FixValue(ctx, qd)
    fdi.GetInputPort("wrist_wrench").FixValue(ctx, np.zeros(6))
    fdi.GetInputPort("joint_torque_commanded").FixValue(ctx, tau)
    ctx.SetTime(1.0)
    ctx.SetDiscreteState(fdi.EvalUniquePeriodicDiscreteUpdate(ctx))
    return fdi.GetOutputPort("residual").Eval(ctx)


def test_the_detector_predicts_an_arm_with_its_mode_mlp_once_the_other_arm_has_a_declared_fault():
    rng = np.random.default_rng(1)
    scale = np.array([0.5, 1.0, 0.25])
    model = _model(rng, [ModeMlp("FSJF", 0, 1, _mlp(rng), scale)])
    x_prev, qd, tau = rng.normal(size=18), rng.normal(size=6), rng.normal(size=6)
    x2 = np.concatenate([x_prev[3:6], x_prev[9:12], x_prev[15:18], tau[3:6]])  # arm 2's [q, q̇, h, tau]
    general = qd[3:6] - model.mlps[1].predict(x2[None])[0]
    moded = (qd[3:6] - model.modes[0].weights.predict(x2[None])[0]) * scale
    r = _residual(NeuralFDI(model, 0.05, max_faults=2), x_prev, qd, tau, True)
    np.testing.assert_allclose(r[3:6], moded, atol=1e-12)
    # no declared fault, or one fault per run (no later fault looked for): the fault-free MLP
    np.testing.assert_allclose(
        _residual(NeuralFDI(model, 0.05, max_faults=2), x_prev, qd, tau, False)[3:6], general, atol=1e-12
    )
    np.testing.assert_allclose(
        _residual(NeuralFDI(model, 0.05, max_faults=1), x_prev, qd, tau, True)[3:6], general, atol=1e-12
    )


def _run(fault, known=(), switched=None, n=20, seed=0):
    rng = np.random.default_rng(seed)
    spec = DS.RunSpec(seed, 1.0, fault=fault, known_faults=known)
    t = 0.05 * np.arange(n)
    data = [rng.normal(size=(n, 6)) for _ in range(4)]
    return DS.RunData(spec, t, *data, np.zeros(n, dtype=int), summary={"reconfigured_at": switched})


def test_mode_data_is_the_other_arms_ticks_the_detector_judges_under_the_faults_law():
    summary = {
        "reconfigurations": [
            {"time": 0.3, "event": "brake"},
            {"time": 0.6, "event": "passive", "fault": "FSJF arm 1 joint 2"},
            {"time": 1.5, "event": "brake"},
        ]
    }
    spec = DS.RunSpec(0, 1.0, fault=("FSJF", 1, 0.2))
    assert DS.reconfiguration_window(spec, summary) == (0.6, 1.5)
    assert DS.reconfiguration_window(spec, {"reconfigurations": summary["reconfigurations"][:2]}) == (0.6, None)
    assert DS.reconfiguration_window(DS.RunSpec(0, 1.0, fault=("FSJF", 2, 0.2)), summary) is None  # another joint's law
    assert DS.reconfiguration_window(DS.RunSpec(0, 1.0), summary) is None
    switched = _run(("FSJF", 1, 0.2), switched=0.6, n=40)
    switched.summary["reconfigured_until"] = 1.5
    X, Y = DS.mode_patterns([switched], "FSJF", 1, 1)
    t = switched.time
    # after the brakes' settle ticks (the detector holds for them), tick k + 1 before the next brake
    ok = (t[:-1] > 0.6 + (DS.MODE_SETTLE_TICKS - 0.5) * 0.05) & (t[1:] < 1.5 - 1e-9)
    assert len(X) == ok.sum() == 9  # ticks 1.0 ... 1.4
    np.testing.assert_array_equal(X[:, 0:3], switched.q[:-1][ok][:, 3:6])
    np.testing.assert_array_equal(Y, switched.qd[1:][ok][:, 3:6])
    known = _run(None, known=(("FSJF", 1),))
    assert len(DS.mode_patterns([known], "FSJF", 1, 1)[0]) == 19  # every tick of a known-fault run
    for other in (_run(("FSJF", 1, 0.2), switched=None), _run(("LJF", 1, 0.2), switched=0.6), _run(None)):
        assert len(DS.mode_patterns([other], "FSJF", 1, 1)[0]) == 0
    pre = DS.pre_onset_patterns([switched], 0)[0]
    assert len(pre) == 3  # ticks 0, 0.05, 0.1: tick k + 1 before the onset at 0.2


def test_the_mode_follows_the_earliest_declared_fault_in_either_column():
    """FSJF declarations are columns 0..n-1 of joint_faults, LJF ones n..2n-1; the earliest declared fault
    with a mode MLP for an arm decides that arm's MLP."""
    rng = np.random.default_rng(3)
    ljf = ModeMlp("LJF", 2, 1, _mlp(rng), np.ones(3))
    fsjf = ModeMlp("FSJF", 0, 1, _mlp(rng), np.ones(3))
    fdi = NeuralFDI(_model(rng, [ljf, fsjf]), 0.05, max_faults=2)
    ctx = fdi.CreateDefaultContext()
    faults = np.full(12, np.nan)
    faults[6 + 2] = 0.7  # LJF arm 1 joint 3 first
    faults[0] = 0.9  # then FSJF arm 1 joint 1
    ctx.get_mutable_discrete_state(fdi._faults).SetFromVector(faults)
    chosen = fdi._arm_modes(ctx)
    assert set(chosen) == {1} and chosen[1][0]._w is ljf.weights
    faults[6 + 2] = 1.1  # now the FSJF came first
    ctx.get_mutable_discrete_state(fdi._faults).SetFromVector(faults)
    assert fdi._arm_modes(ctx)[1][0]._w is fsjf.weights


def test_mode_scale_is_the_fault_free_spread_over_the_modes_at_most_one():
    np.testing.assert_allclose(mode_scale([0.01, 0.01, 0.02], [0.02, 0.005, 0.02]), [0.5, 1.0, 1.0])


def test_fit_keeps_a_mode_mlp_only_where_it_beats_the_fault_free_one_and_scales_the_fault_free_one_elsewhere():
    """Before the onset arm 2 follows its fault-free MLP (noise 0.01 rad/s). After it, in mode (FSJF,
    joint 0), it follows another map: a mode MLP is fitted and kept, scaled by the fault-free rms before
    the onsets over its held-out rms. In mode (LJF, joint 0) it keeps following the fault-free MLP but with
    three times the noise: that MLP stays, with the residual scaled back by about 1/3 (its rms on all
    the mode's runs)."""
    rng = np.random.default_rng(2)
    general = _mlp(rng)
    model = _model(rng)
    model.mlps[1] = general
    shift = NN.MlpWeights(**{**general.__dict__, "b2": general.b2 + 3.0})
    runs = []
    for k in range(10):
        for kind, truth, noise in (("FSJF", shift, 0.01), ("LJF", general, 0.03)):
            r = _run((kind, 0, 0.5), switched=0.5, n=60, seed=100 * k + len(kind))
            for j in range(59):  # q̇ of tick j + 1 from tick j's [q, q̇, h, tau], as the MLPs see it
                x = np.concatenate([r.q[j, 3:6], r.qd[j, 3:6], r.h[j, 3:6], r.tau[j, 3:6]])
                after = r.time[j + 1] >= 0.5
                law = truth if after else general
                r.qd[j + 1, 3:6] = law.predict(x[None])[0] + (noise if after else 0.01) * rng.normal(size=3)
            runs.append(r)
    modes, metrics = fit_modes(model, runs, hidden=8, epochs=1500, workers=1, log=lambda *_: None)
    assert [(m.kind, m.index, m.arm) for m in modes] == [("FSJF", 0, 1), ("LJF", 0, 1)]
    kept = {(e["kind"], e["index"]): e for e in metrics if e["arm"] == 1 and e["index"] == 0}
    assert kept[("FSJF", 0)]["kept"] and not kept[("LJF", 0)]["kept"] and kept[("LJF", 0)]["mlp"] == "fault_free"
    held = np.asarray(kept[("FSJF", 0)]["held_out_residual_rms"])
    np.testing.assert_allclose(modes[0].scale, np.minimum(1.0, 0.01 / held), rtol=0.25)
    assert modes[1].weights is general  # the fault-free MLP itself, its residual scaled
    np.testing.assert_allclose(modes[1].scale, 1.0 / 3.0, rtol=0.25)
    assert all(e.get("skipped") for e in metrics if e["index"] != 0)  # no data for the other modes


def test_modes_for_adds_mode_mlps_to_a_model_and_bad_options_exit_2(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    from coopft_drake.fdi.neural_model import default_model_path

    cmd = [sys.executable, "-m", "coopft_drake", "train", "--modes-for", str(default_model_path(2)), "--no-progress"]
    r = subprocess.run(
        [*cmd, "--out", str(tmp_path / "o"), "--mode-runs", "1", "--epochs", "50", "--workers", "2"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    report = json.loads((tmp_path / "o" / "report.json").read_text())
    assert report["modes"]["runs"] == 12 and len(report["modes"]["mlps"]) == 12
    back = load_model(tmp_path / "o" / "model_m2.npz", 2)
    shipped = load_model(default_model_path(2), 2)
    np.testing.assert_array_equal(back.rbfn.W, shipped.rbfn.W)
    np.testing.assert_array_equal(back.mlps[0].W1, shipped.mlps[0].W1)
    for extra, field in (
        (["--mode-runs", "0"], "--mode-runs"),
        (["--per-class", "3"], "--per-class"),
        (["--profile", "realistic"], "--profile"),
        (["--epochs", "0"], "--epochs"),
        (["--seed", "-1"], "--seed"),
        (["--arms", "3"], "--arms"),
    ):
        r = subprocess.run([*cmd, "--out", str(tmp_path / "x"), *extra], capture_output=True, text=True)
        assert r.returncode == 2 and field in r.stderr, (extra, r.stderr)
    r = subprocess.run(
        [*cmd[:-3], "--modes-for", str(tmp_path / "none.npz"), "--out", str(tmp_path / "x")], capture_output=True, text=True
    )
    assert r.returncode == 2 and "--modes-for" in r.stderr
