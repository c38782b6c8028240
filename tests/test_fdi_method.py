"""fdi.method paper (the paper's §4 method as a preset) and `coopft train --budget/--method/--profile/--set`."""

import json
import subprocess
import sys

import numpy as np
import pytest

from coopft_drake import cli
from coopft_drake import training as RUNS
from coopft_drake.fdi import dataset as DS
from coopft_drake.fdi import networks as NN
from coopft_drake.fdi import training as TR
from coopft_drake.fdi.neural import ModelError, NeuralFdiModel, default_model_path, load_model, save_model
from coopft_drake.scenario import (
    DEFAULT_SCENARIO_YAML,
    FdiConfig,
    ScenarioError,
    default_scenario,
    load_scenario,
    resolve_fdi,
)

NOISE = {"sigma_q": 1.0e-4, "sigma_v": 4.0e-3}
"""A kinematic FDI noise calibration for the test-made models (coopft train stores a measured one)."""

PAPER = {"detector": "mlp_rbfn", "criterion": "paper", "consecutive": 4, "zeta_threshold": 4e-3}
PAPER_GAMMAS = {"gamma_p1": 0.05, "gamma_p2": 0.05, "gamma_v1": 1.5, "gamma_v2": 1.5}


def _model_file(path, leak: float, method: str, arms: int = 2):
    """A small random model with the right sizes (the diagram only needs to build)."""
    rng = np.random.default_rng(0)
    n = 3 * arms
    mlps = [
        NN.MlpWeights(
            rng.normal(size=(5, 12)),
            rng.normal(size=5),
            rng.normal(size=(3, 5)),
            rng.normal(size=3),
            np.zeros(12),
            np.ones(12),
            np.zeros(3),
            np.ones(3),
        )
        for _ in range(arms)
    ]
    rbfn = NN.RbfnWeights(rng.normal(size=(7, 2 * n)), np.ones(7), rng.normal(size=(8, 6 * arms + 1)), np.ones(n))
    save_model(
        path,
        NeuralFdiModel(
            mlps, rbfn, {"residual_leak": leak, "control_period": 0.05, "method": method, "kinematic_noise": NOISE}
        ),
    )
    return path


def _scenario(*overrides):
    return load_scenario(overrides=[DEFAULT_SCENARIO_YAML, *overrides])


def test_paper_preset_fills_what_the_scenario_leaves_and_explicit_values_win():
    f = resolve_fdi(load_scenario(overrides=["fdi: {method: paper}"]).fdi)
    assert {k: getattr(f, k) for k in {**PAPER, **PAPER_GAMMAS}} == {**PAPER, **PAPER_GAMMAS}
    d = resolve_fdi(load_scenario().fdi)  # the default method: joint criterion, noise-based kinematic tests
    assert (d.criterion, d.detector, d.gamma_p1, d.gamma_v2, d.consecutive) == ("joint", "auto", None, None, 4)
    explicit = load_scenario(
        overrides=["fdi: {method: paper, criterion: joint, gamma_p1: 0.1, consecutive: 6, detector: momentum}"]
    ).fdi
    e = resolve_fdi(explicit)
    assert (e.criterion, e.gamma_p1, e.consecutive, e.detector) == ("joint", 0.1, 6, "momentum")
    assert (e.gamma_p2, e.gamma_v1, e.gamma_v2) == (0.05, 1.5, 1.5)  # the ones left null: the paper's
    assert explicit.criterion == "joint" and explicit.gamma_p2 is None  # the scenario itself is not changed
    assert resolve_fdi(e) == e and resolve_fdi(resolve_fdi(FdiConfig())) == resolve_fdi(FdiConfig())
    assert resolve_fdi(FdiConfig(criterion="paper")).criterion == "paper"  # default method, explicit criterion
    with pytest.raises(ScenarioError, match=r"fdi.method.*default, paper"):
        load_scenario(overrides=["fdi: {method: published}"])
    with pytest.raises(ScenarioError, match=r"fdi.criterion"):
        load_scenario(overrides=["fdi: {criterion: class}"])


def test_a_paper_method_diagram_uses_the_paper_criterion_raw_residual_and_gammas(tmp_path):
    """Read back from the built systems: the neural FDI's criterion / leak / d / delta and the kinematic
    FDI's thresholds."""
    from coopft_drake.simulation.diagram import build_diagram

    model = _model_file(tmp_path / "paper_m2.npz", 0.0, "paper")
    built = build_diagram(_scenario(f"fdi: {{method: paper, model: '{model}'}}"))
    neural = built.diagram.GetSubsystemByName("neural_fdi")
    assert (neural.criterion, neural.residual_leak, neural.consecutive, neural.zeta_threshold) == ("paper", 0.0, 4, 4e-3)
    cfg = built.diagram.GetSubsystemByName("kinematic_fdi")._cfg
    assert {k: getattr(cfg, k) for k in PAPER_GAMMAS} == PAPER_GAMMAS
    assert built.diagram.HasSubsystemNamed("supervisor")
    # the default method on the shipped model: joint criterion, its leak, noise-based kinematic tests
    built = build_diagram(default_scenario())
    neural = built.diagram.GetSubsystemByName("neural_fdi")
    assert (neural.criterion, neural.residual_leak) == ("joint", load_model(default_model_path(2), 2).residual_leak)
    cfg = built.diagram.GetSubsystemByName("kinematic_fdi")._cfg
    assert all(getattr(cfg, k) is None for k in PAPER_GAMMAS)
    # a paper-trained (raw-residual) model under the default method is accepted, with its own leak 0
    neural = build_diagram(_scenario(f"fdi: {{model: '{model}'}}")).diagram.GetSubsystemByName("neural_fdi")
    assert (neural.criterion, neural.residual_leak) == ("joint", 0.0)


def test_the_paper_method_refuses_a_model_trained_on_the_accumulated_residual(tmp_path, capsys):
    from coopft_drake.simulation.diagram import build_diagram

    leaky = _model_file(tmp_path / "leaky.npz", 0.5, "default")
    with pytest.raises(ModelError, match=r"leaky.npz was trained on the accumulated residual \(residual_leak 0.5\).*"
                       r"fdi.method paper.*coopft train --method paper"):  # fmt: skip
        build_diagram(_scenario(f"fdi: {{method: paper, model: '{leaky}'}}"))
    if not default_model_path(2, method="paper").is_file():  # no raw-residual model shipped: say how to make one
        with pytest.raises(ModelError, match=r"fdi.method paper needs a model.*coopft train --method paper"):
            build_diagram(_scenario("fdi: {method: paper}"))
    code = cli.main(["simulate", "--set", f"fdi: {{method: paper, model: '{leaky}'}}", "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "fdi.method paper" in err[0] and "residual_leak 0.5" in err[0]


def test_the_paper_budget_run_lists():
    """50 fault-free MLP runs of 3.325 s; FSJF and LJF at 6 joints x 20 + 20 fault-free RBFN runs."""
    mlp, rbfn = TR.training_specs(0, budget="paper", method="paper", overrides=("plant: {profile: realistic}",))
    assert len(mlp) == 50 and all(s.fault is None and s.duration == 3.325 and s.spread == TR.MLP_SPREAD for s in mlp)
    faulty = [s for s in rbfn if s.fault is not None]
    assert len(faulty) == 240 and len(rbfn) == 260
    classes = {(kind, idx) for kind, idx, _ in (s.fault for s in faulty)}
    assert classes == {(k, j) for k in ("FSJF", "LJF") for j in range(6)}
    assert all(sum(1 for s in faulty if s.fault[:2] == c) == 20 for c in classes)
    assert all(s.overrides == (json.dumps({"fdi": {"method": "paper"}}), "plant: {profile: realistic}") for s in mlp + rbfn)
    assert len({s.seed for s in mlp + rbfn}) == 310  # every run its own seed
    mlp_d, rbfn_d = TR.training_specs(0)  # today's recipe: + 5 reconfigured runs per known FSJF/LJF class
    assert (len(mlp_d), len(rbfn_d), mlp_d[0].duration, mlp_d[0].overrides) == (250 + 60, 380, 4.0, ())
    known = [s.known_faults for s in mlp_d if s.known_faults]
    assert len(known) == 60 and {k for (k,) in known} == {(kind, j) for kind in ("FSJF", "LJF") for j in range(6)}
    assert len({s.seed for s in mlp_d + rbfn_d}) == len(mlp_d) + len(rbfn_d)
    mlp_x, rbfn_x = TR.training_specs(0, budget="paper", mlp_runs=3, per_class=1, fault_free=2)  # explicit counts win
    assert (len(mlp_x), len(rbfn_x)) == (3, 14)
    # a paper MLP run logs 66 ticks at 0.05 s: 65 patterns, 50 x 65 = 3250 (the paper's count)
    run = RUNS.simulate_run(mlp[0])
    assert len(DS.mlp_patterns([run], 0)[0]) == 65 and run.spec.scenario().plant.profile == "realistic"


def test_coopft_train_passes_budget_method_profile_and_overrides_to_the_runs(tmp_path, monkeypatch):
    """The CLI computes the paper budget's run lists and gives every run the overrides (no simulation)."""
    seen = []

    class Stop(Exception):
        pass

    def fake_generate(specs, *a, **k):
        seen.append(list(specs))
        raise Stop

    monkeypatch.setattr(RUNS, "generate", fake_generate)
    with pytest.raises(Stop):
        cli.main(
            ["train", "--budget", "paper", "--method", "paper", "--profile", "realistic", "--set",
             "sensors: {position_noise_std: 2.0e-4}", "--out", str(tmp_path)]
        )  # fmt: skip
    (mlp,) = seen
    assert len(mlp) == 50 and mlp[0].duration == 3.325
    assert mlp[0].overrides[1:] == ('{"plant": {"profile": "realistic"}}', "sensors: {position_noise_std: 2.0e-4}")
    sc = mlp[0].scenario()
    assert (sc.fdi.method, sc.fdi.detector, sc.plant.profile, sc.sensors.position_noise_std) == (
        "paper",
        "none",
        "realistic",
        2.0e-4,
    )


@pytest.mark.parametrize(
    "args, names",
    [
        (["--budget", "huge"], ["--budget", "default, paper"]),
        (["--method", "mine"], ["--method", "default, paper"]),
        (["--profile", "rough"], ["--profile", "ideal, realistic"]),
        (["--method", "paper", "--residual-leak", "0.5"], ["--residual-leak", "--method paper"]),
        (["--set", "plant: {arms: 3}"], ["--set", "plant.arms", "--arms"]),
        (["--set", "control: {period: 0.025}"], ["control.period", "--period"]),
        (["--set", "fdi: {detector: mlp_rbfn}"], ["fdi.detector"]),
        (["--set", "sensors: {bogus: 1}"], ["--set", "sensors.bogus", "encoder_counts_per_rev"]),
        (["--set", "plant: {load_mass: -1}"], ["--set", "plant.load_mass"]),
        (["--set", "plant: [1"], ["--set", "YAML"]),
    ],
)
def test_bad_train_options_exit_2_before_any_run(args, names, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(RUNS, "generate", lambda *a, **k: pytest.fail("a run was simulated"))
    assert cli.main(["train", "--out", str(tmp_path), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and all(n in err[0] for n in names), err


def test_train_paper_method_end_to_end_tiny(tmp_path):
    """`coopft train --method paper --budget paper` with tiny counts: a raw-residual model recording its
    method, budget, profile and pattern counts, which a paper-method scenario accepts."""
    from coopft_drake.simulation.diagram import build_diagram

    r = subprocess.run(
        [sys.executable, "-m", "coopft_drake", "train", "--out", str(tmp_path), "--method", "paper", "--budget", "paper",
         "--mlp-runs", "2", "--per-class", "1", "--fault-free", "1", "--epochs", "50", "--workers", "2", "--no-progress",
         "--set", "sensors: {position_noise_std: 1.0e-4}"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    report = json.loads((tmp_path / "report.json").read_text())
    assert (report["budget"], report["method"], report["profile"]) == ("paper", "paper", "ideal")
    assert report["overrides"] == ["sensors: {position_noise_std: 1.0e-4}"] and report["settings"]["residual_leak"] == 0.0
    assert report["patterns"]["mlp"] == [130, 130]  # 2 runs x 65
    assert report["patterns"]["rbfn"] == report["rbfn"]["patterns"] > 0 and report["data"]["rbfn_faulty_runs"] == 12
    model = load_model(tmp_path / "model_m2.npz", 2)
    assert (model.method, model.residual_leak, model.meta["budget"]) == ("paper", 0.0, "paper")
    built = build_diagram(_scenario(f"fdi: {{method: paper, model: '{tmp_path / 'model_m2.npz'}'}}"))
    assert built.diagram.GetSubsystemByName("neural_fdi").criterion == "paper"
