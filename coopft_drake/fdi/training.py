"""`coopft train`: train the per-arm MLPs and the RBFN on data runs, write the model and a report.

The runs come from a ``generate`` callable (coopft_drake.training.generate simulates them; this layer
does not import the simulation) or from the files a previous training saved.

What runs a training uses (budgets, specs, overrides) is in coopft_drake.fdi.training_runs, re-exported
here.

The method (``method``, as ``fdi.method``): ``default`` trains the RBFN on the accumulated residual
(RESIDUAL_LEAK); ``paper`` on the raw residual of eq 12 (residual_leak 0) and runs the data with the paper's
FDI settings (``fdi: {method: paper}``: the Euclidean kinematic tests, the detector off as in every data
run). The model file records method, budget, profile and residual_leak. The data is saved next to the
model so training can be repeated without re-simulating (``--data DIR``).
"""

import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from coopft_drake.fdi import dataset as DS
from coopft_drake.fdi import networks as NN
from coopft_drake.fdi.neural_model import NeuralFdiModel, save_model
from coopft_drake.fdi.training_runs import (
    BUDGETS,
    MLP_SPREAD,
    RUN_KEYS,
    Budget,
    check_training_overrides,
    run_overrides,
    training_specs,
)
from coopft_drake.scenario import FDI_METHODS, ScenarioError

__all__ = [
    "BUDGETS",
    "MLP_SPREAD",
    "QUIET_RELABEL",
    "RBFN_WINDOW",
    "RESIDUAL_LEAK",
    "RUN_KEYS",
    "Budget",
    "calibrate_model",
    "check_training_overrides",
    "kinematic_calibration",
    "method_residual_leak",
    "rbfn_patterns",
    "rbfn_samples",
    "run_overrides",
    "train",
    "train_momentum_classifier",
    "training_specs",
]

RBFN_WINDOW = 1.0
"""[s] after the onset: faulty runs contribute their samples up to this long after the fault (later the
fault-free controller may have driven the chain far from anything the network will see online)."""
RESIDUAL_LEAK = 0.5
"""lambda of coopft_drake.fdi.neural.accumulate_residual for the RBFN's residual inputs with the default
method (0 = the paper's raw residual, ``method="paper"``; the value is chosen on validation runs)."""
QUIET_RELABEL = 3.0
"""Samples after the onset whose residuals are all within this many std look normal and are labelled
normal (the fault has no visible effect yet)."""


def _train_mlp(job) -> tuple:
    """One arm's MLP: networks.train_mlp, ``epochs`` full-batch L-BFGS iterations on one torch thread."""
    X, Y, hidden, seed, epochs = job
    return NN.train_mlp(X, Y, hidden, seed=seed, epochs=epochs)


def _train_mlps(jobs: list, workers: int | None) -> list:
    """The arms' MLPs, [(weights, metrics)] in arm order: each arm in its own process when there are
    ``workers`` > 1 (the arms are independent and each fit uses one thread), else one after the other in
    this process."""
    workers = min(len(jobs), workers or os.cpu_count() or 1)
    if workers <= 1:
        return [_train_mlp(j) for j in jobs]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        return list(pool.map(_train_mlp, jobs))


def method_residual_leak(method: str, residual_leak: float | None = None) -> float:
    """The leak a method trains with: ``residual_leak`` if given, else RESIDUAL_LEAK (default) or 0
    (paper). Raises ValueError for an unknown method or a non-zero leak with the paper's method."""
    if method not in FDI_METHODS:
        raise ValueError(f"method {method!r} (allowed: {', '.join(FDI_METHODS)})")
    if method == "paper":
        if residual_leak not in (None, 0.0):
            raise ValueError(f"residual_leak {residual_leak} with method paper (the paper classifies the raw residual: 0)")
        return 0.0
    return RESIDUAL_LEAK if residual_leak is None else float(residual_leak)


def train(
    out_dir,
    *,
    generate=None,
    runs=None,
    plant=None,
    seed: int = 0,
    workers: int | None = None,
    arms: int = 2,
    budget: str = "default",
    method: str = "default",
    overrides=(),
    mlp_runs: int | None = None,
    per_class: int | None = None,
    fault_free: int | None = None,
    hidden: int = 37,
    epochs: int = 2000,
    grid=(15, 15),
    zeta_threshold: float = 4e-3,
    residual_leak: float | None = None,
    period: float = 0.05,
    data_dir=None,
    progress: bool = True,
    log=print,
) -> dict:
    """Runs the whole pipeline; returns the metrics report (also written as report.json / report.md).

    ``generate(specs, workers, progress, desc)`` returns the RunData of the run specs (in order);
    coopft_drake.training.train passes the simulating one.

    ``budget`` "default" | "paper" (:data:`BUDGETS`; explicit ``mlp_runs``, ``per_class``, ``fault_free``
    win), ``method`` "default" | "paper" (the residual leak: :func:`method_residual_leak`), ``overrides``
    scenario YAML texts applied to every run (checked first: :func:`check_training_overrides`). With
    ``data_dir`` the runs saved there are reused as they are (their own overrides). ``hidden`` and ``epochs``
    are each arm's MLP's (coopft_drake.fdi.networks.train_mlp: an epoch is one full-batch L-BFGS iteration).

    With ``runs`` (recorded RunData, e.g. coopft_drake.recorded_runs; ``plant`` the PlantConfig they were
    recorded on) nothing is simulated: the MLPs learn the fault-free ticks of every run (those before a
    fault's onset included), the fault-free residual spread and the kinematic noise come from the
    fault-free runs, and the RBFN learns every run with its labels; ``arms`` and ``period`` must be the
    runs'. Budgets, counts, overrides and ``data_dir`` do not apply (the report's budget is ``recorded``)."""
    leak = method_residual_leak(method, residual_leak)
    if runs is not None and (overrides or data_dir):
        raise ScenarioError("--from-runs", "overrides and reused data do not apply to recorded runs")
    overrides = tuple(str(t) for t in overrides)
    data = Path(data_dir) if data_dir else None
    mlp_path = data / "mlp_runs.npz" if data else None
    rbfn_path = data / "rbfn_runs.npz" if data else None
    if data and overrides:
        raise ScenarioError("--set", "overrides do not apply to reused runs (--data): simulate new ones without --data")
    if runs is not None:
        profile = plant.profile if plant is not None else "ideal"
        budget = "recorded"
        specs_mlp = specs_rbfn = ()
    else:
        profile = check_training_overrides(overrides, arms=arms, period=period, method=method)
        specs_mlp, specs_rbfn = training_specs(
            seed,
            arms=arms,
            period=period,
            budget=budget,
            method=method,
            overrides=overrides,
            mlp_runs=mlp_runs,
            per_class=per_class,
            fault_free=fault_free,
        )
    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if runs is not None:
        runs_mlp = list(runs)
        DS.save_runs(out / "mlp_runs.npz", runs_mlp)
    elif data and mlp_path.is_file():
        runs_mlp = DS.load_runs(mlp_path)
    else:
        runs_mlp = generate(specs_mlp, workers, progress, desc="MLP data (fault-free runs)")
        DS.save_runs(out / "mlp_runs.npz", runs_mlp)
    t_data_mlp = time.perf_counter() - t0
    mlps, mlp_metrics = [], []
    jobs = [(*DS.mlp_patterns(runs_mlp, arm), hidden, seed * 100 + arm, epochs) for arm in range(arms)]
    for arm, (w, m) in enumerate(_train_mlps(jobs, workers)):
        mlps.append(w)
        mlp_metrics.append(m)
        log(f"MLP arm {arm + 1}: {m['patterns']} patterns, residual std {np.round(m['residual_std'], 4).tolist()} rad/s")
    noise = kinematic_calibration([r for r in runs_mlp if not r.spec.known_faults], plant)
    log(f"kinematic FDI noise (fault-free runs): sigma_q {noise['sigma_q']:.3g} rad, sigma_v {noise['sigma_v']:.3g} rad/s")
    free_runs = [r for r in runs_mlp if not r.spec.known_faults and r.spec.fault is None]  # the fault-free residual's spread
    r_ff = np.vstack([DS.residual_features(r, mlps, zeta_threshold, leak)[0] for r in free_runs])
    r_std = r_ff.std(axis=0)
    t_mlp = time.perf_counter() - t0
    if runs is not None:
        runs_rbfn = list(runs)
        DS.save_runs(out / "rbfn_runs.npz", runs_rbfn)
    elif data and rbfn_path.is_file():
        runs_rbfn = DS.load_runs(rbfn_path)
    else:
        runs_rbfn = generate(specs_rbfn, workers, progress, desc="RBFN data (faulty + fault-free runs)")
        DS.save_runs(out / "rbfn_runs.npz", runs_rbfn)
    if data:  # the reused runs' own profile (their recorded overrides)
        profile = (runs_mlp or runs_rbfn)[0].spec.scenario().plant.profile
    R, Z, L = rbfn_patterns(runs_rbfn, mlps, r_std, zeta_threshold, arms, leak)
    rbfn, rbfn_metrics = NN.train_rbfn(R, Z, L, DS.num_classes(arms), r_std, grid=grid, seed=seed)
    log(
        f"RBFN: {rbfn_metrics['patterns']} patterns, {rbfn_metrics['centres']} centres, "
        f"per-sample accuracy {rbfn_metrics['per_sample_accuracy']:.3f}"
    )
    wall = time.perf_counter() - t0
    command = (
        "coopft train " + " ".join(sys.argv[2:])
        if sys.argv[1:2] == ["train"]
        else f"coopft_drake.training.train(seed={seed}, budget={budget!r}, method={method!r})"
    )
    faulty = [r for r in runs_rbfn if r.spec.fault is not None]
    normal = DS.class_index(None, 0, arms)
    report = {
        "command": command,
        "seed": seed,
        "arms": arms,
        "budget": budget,
        "method": method,
        "profile": profile,
        "overrides": list(overrides),
        "machine": f"{platform.machine()} python {platform.python_version()}",
        "wall_time": wall,
        "wall_time_data_mlp": t_data_mlp,
        "wall_time_mlp": t_mlp,
        "mlp": mlp_metrics,
        "residual_std_fault_free": r_std.tolist(),
        "kinematic_noise": noise,
        "rbfn": rbfn_metrics,
        "patterns": {
            "mlp": [m["patterns"] for m in mlp_metrics],
            "rbfn": int(len(L)),
            "rbfn_normal": int(np.sum(L == normal)),
            "rbfn_faulty_class": int(np.sum(L != normal)),
        },
        "data": {
            "mlp_runs": len(runs_mlp),
            "rbfn_runs": len(runs_rbfn),
            "rbfn_faulty_runs": len(faulty),
            "rbfn_fault_free_runs": len(runs_rbfn) - len(faulty),
            "rbfn_class_counts": np.bincount(L, minlength=DS.num_classes(arms)).tolist(),
            "reused_from": str(data) if data else None,
            "recorded_runs": [r.summary.get("directory") for r in runs] if runs is not None else None,
            "run_overrides": list(runs_rbfn[0].spec.overrides) if runs_rbfn else [],
        },
        "settings": {
            "hidden": hidden,
            "epochs": epochs,
            "grid": list(grid),
            "zeta_threshold": zeta_threshold,
            "residual_leak": leak,
            "control_period": period,
            "mlp_duration": runs_mlp[0].spec.duration if runs_mlp else None,
            "mlp_spread": MLP_SPREAD,
            "rbfn_window": RBFN_WINDOW,
            "quiet_relabel": QUIET_RELABEL,
        },
    }
    meta = {
        "training": report,
        "kinematic_noise": noise,
        "residual_leak": leak,
        "control_period": period,
        "method": method,
        "budget": budget,
        "profile": profile,
    }
    save_model(out / f"model_m{arms}.npz", NeuralFdiModel(mlps, rbfn, meta))
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    (out / "report.md").write_text(_report_md(report))
    log(f"wrote {out / f'model_m{arms}.npz'} in {wall:.0f} s")
    return report


def kinematic_calibration(runs, plant=None) -> dict:
    """The kinematic FDI's noise model calibrated on the readings of fault-free runs
    (:func:`coopft_drake.fdi.kinematic.calibrate_reading_noise`), stored in the model file so a run's
    kinematic FDI never takes it from the simulator's settings. ``plant`` gives the geometry (default:
    the first run's scenario's)."""
    from coopft_drake.fdi.kinematic import calibrate_reading_noise
    from coopft_drake.plant.cooperative import default_geometry
    from coopft_drake.scenario import FdiConfig

    free = [r for r in runs if r.spec.fault is None and not r.diverged]
    if not free:
        raise ValueError("no fault-free runs to calibrate the kinematic FDI on")
    geometry = default_geometry(plant if plant is not None else free[0].spec.scenario().plant)
    return calibrate_reading_noise(
        np.vstack([r.q for r in free]), np.vstack([r.qd for r in free]), geometry, FdiConfig().k_detect
    )


def rbfn_patterns(runs, mlps, r_std, zeta_threshold: float, arms: int, residual_leak: float = 0.0):
    """RBFN training samples from the (accumulated) MLP residuals (see :func:`rbfn_samples`)."""
    return rbfn_samples(runs, lambda r: DS.residual_features(r, mlps, zeta_threshold, residual_leak), r_std, arms)


def rbfn_samples(runs, features, r_std, arms: int):
    """RBFN training samples: every fault-free sample; faulty runs up to RBFN_WINDOW after the onset,
    with samples that still look normal (QUIET_RELABEL) labelled normal. ``features(run)`` gives a run's
    (R, Z, labels, times)."""
    R, Z, L = [], [], []
    normal = DS.class_index(None, 0, arms)
    for r in runs:
        Rr, Zr, Lr, t = features(r)
        if r.spec.fault is not None:
            keep = t < r.spec.fault[2] + RBFN_WINDOW
            Rr, Zr, Lr = Rr[keep], Zr[keep], Lr[keep].copy()
            Lr[np.abs(Rr / r_std).max(axis=1) < QUIET_RELABEL] = normal
        R.append(Rr)
        Z.append(Zr)
        L.append(Lr)
    return np.vstack(R), np.vstack(Z), np.concatenate(L)


def _report_md(r: dict) -> str:
    lines = [
        "# Neural FDI training report",
        "",
        f"- command: `{r['command']}` (seed {r['seed']}, {r['arms']} arms, {r['machine']})",
        f"- wall time: {r['wall_time']:.0f} s (MLP data {r['wall_time_data_mlp']:.0f} s, "
        f"MLPs done at {r['wall_time_mlp']:.0f} s)",
        f"- budget {r['budget']}, method {r['method']} (residual_leak {r['settings']['residual_leak']:g}), "
        f"profile {r['profile']}, overrides {r['overrides'] or 'none'}",
        f"- data: {r['data']['mlp_runs']} fault-free runs for the MLPs, {r['data']['rbfn_runs']} runs for the RBFN "
        f"({r['data']['rbfn_faulty_runs']} faulty); patterns: MLP {r['patterns']['mlp']}, RBFN {r['patterns']['rbfn']}",
    ]
    for i, m in enumerate(r["mlp"]):
        lines.append(
            f"- MLP arm {i + 1}: {m['patterns']} patterns, {m['hidden']} hidden, validation residual std "
            f"{', '.join(f'{x:.4f}' for x in m['residual_std'])} rad/s"
        )
    lines.append(
        f"- RBFN: {r['rbfn']['centres']} centres (Kohonen SOM), {r['rbfn']['patterns']} patterns, "
        f"per-sample accuracy {r['rbfn']['per_sample_accuracy']:.3f}"
    )
    return "\n".join(lines) + "\n"


def train_momentum_classifier(
    out_dir, *, runs_dir, seed: int = 0, arms: int = 2, grid=(15, 15), zeta_threshold: float = 4e-3, log=print
) -> dict:
    """The momentum-observer baseline's RBFN, trained on the same runs as the neural FDI's (``runs_dir``
    holds mlp_runs.npz and rbfn_runs.npz from `coopft train`); writes momentum_m{arms}.npz."""
    from pydrake.systems.framework import DiagramBuilder

    from coopft_drake.fdi.momentum import OBSERVER_GAIN, momentum_residual_sequence
    from coopft_drake.plant.cooperative import add_cooperative_plant, arm_inertias
    from coopft_drake.scenario import PlantConfig

    t0 = time.perf_counter()
    cp = add_cooperative_plant(DiagramBuilder(), PlantConfig(arms=arms))
    nominal = arm_inertias(cp)

    def residuals(run):
        model = [a.scaled(1.0 + run.spec.model_error) for a in nominal]
        R = momentum_residual_sequence(run.q, run.qd, run.h, run.tau, cp.geometry, model, OBSERVER_GAIN)
        return R[1:], (np.abs(run.qd[1:]) < zeta_threshold).astype(float), run.labels[1:], run.time[1:]

    runs_dir = Path(runs_dir)
    free = DS.load_runs(runs_dir / "mlp_runs.npz")
    period = free[0].spec.period if free else 0.05
    r_std = np.vstack([residuals(r)[0] for r in free]).std(axis=0)
    R, Z, L = rbfn_samples(DS.load_runs(runs_dir / "rbfn_runs.npz"), residuals, r_std, arms)
    rbfn, metrics = NN.train_rbfn(R, Z, L, DS.num_classes(arms), r_std, grid=grid, seed=seed)
    report = {
        "residual": "momentum",
        "observer_gain": OBSERVER_GAIN,
        "residual_std_fault_free": r_std.tolist(),
        "rbfn": metrics,
        "wall_time": time.perf_counter() - t0,
        "runs_dir": str(runs_dir),
        "seed": seed,
    }
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    save_model(
        out / f"momentum_m{arms}.npz",
        NeuralFdiModel([], rbfn, {"training": report, "num_arms": arms, "residual": "momentum", "control_period": period}),
    )
    log(f"momentum baseline RBFN: {metrics['patterns']} patterns, per-sample accuracy {metrics['per_sample_accuracy']:.3f}")
    return report


def calibrate_model(model_path, runs) -> dict:
    """Adds (or replaces) the kinematic FDI noise calibration of a model file from fault-free runs
    (:func:`kinematic_calibration`), for a model file that lacks it."""
    from coopft_drake.fdi.neural import load_model

    model = load_model(model_path)
    noise = kinematic_calibration(runs)
    model.meta["kinematic_noise"] = noise
    save_model(model_path, model)
    return noise
