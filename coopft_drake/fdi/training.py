"""`coopft train`: generate data, train the per-arm MLPs and the RBFN, write the model and a report.

Defaults follow the paper's §6 recipe, with more data where it is cheap: 250 fault-free runs for the MLPs
(paper: 50 runs, 3250 patterns), their plans spread 1.3 times wider than the test recipe; FSJF and LJF at
each joint, 30 runs each, plus 20 fault-free runs for the RBFN (paper: 240 + 20). All runs are seeded
from ``seed``; the model error alternates -10 % / +10 % and the load is 0.45 kg. The data is saved next
to the model so training can be repeated without re-simulating (``--data DIR``).
"""

import dataclasses
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

from coopft_drake.fdi import dataset as DS
from coopft_drake.fdi import networks as NN
from coopft_drake.fdi.neural import NeuralFdiModel, save_model

MLP_SPREAD = 1.3
"""The MLP data's random plans reach 1.3 times farther and faster than the test recipe (a held-out
fault-free run at the edge of the recipe once looked like an FSJF to a model trained on the recipe
itself: 2 false alarms in 200 runs)."""
RBFN_WINDOW = 1.0
"""[s] after the onset: faulty runs contribute their samples up to this long after the fault (later the
fault-free controller may have driven the chain far from anything the network will see online)."""
RESIDUAL_LEAK = 0.5
"""lambda of coopft_drake.fdi.neural.accumulate_residual for the RBFN's residual inputs (0 = the paper's
raw residual; 0.5 measured best of 0, 0.3, 0.5, 0.7 on the held-out runs: docs/results.md)."""
QUIET_RELABEL = 3.0
"""Samples after the onset whose residuals are all within this many std look normal and are labelled
normal (the fault has no visible effect yet)."""


def train(
    out_dir,
    *,
    seed: int = 0,
    workers: int | None = None,
    arms: int = 2,
    mlp_runs: int = 250,
    per_class: int = 30,
    fault_free: int = 20,
    hidden: int = 37,
    epochs: int = 8000,
    grid=(15, 15),
    zeta_threshold: float = 4e-3,
    residual_leak: float = RESIDUAL_LEAK,
    period: float = 0.05,
    data_dir=None,
    progress: bool = True,
    log=print,
) -> dict:
    """Runs the whole pipeline; returns the metrics report (also written as report.json / report.md)."""
    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = Path(data_dir) if data_dir else out
    mlp_path, rbfn_path = data / "mlp_runs.npz", data / "rbfn_runs.npz"
    base = 1_000_000 + 10_000 * seed
    if data_dir and mlp_path.is_file():
        runs_mlp = DS.load_runs(mlp_path)
    else:
        specs = [
            DS.RunSpec(base + k, 4.0, 0.45, (-0.1, 0.1)[k % 2], arms, None, spread=MLP_SPREAD, period=period)
            for k in range(mlp_runs)
        ]
        runs_mlp = DS.generate(specs, workers, progress, desc="MLP data (fault-free runs)")
        DS.save_runs(out / "mlp_runs.npz", runs_mlp)
    t_data_mlp = time.perf_counter() - t0
    mlps, mlp_metrics = [], []
    for arm in range(arms):
        X, Y = DS.mlp_patterns(runs_mlp, arm)
        w, m = NN.train_mlp(X, Y, hidden, seed=seed * 100 + arm, epochs=epochs)
        mlps.append(w)
        mlp_metrics.append(m)
        log(f"MLP arm {arm + 1}: {m['patterns']} patterns, residual std {np.round(m['residual_std'], 4).tolist()} rad/s")
    r_ff = np.vstack([DS.residual_features(r, mlps, zeta_threshold, residual_leak)[0] for r in runs_mlp])
    r_std = r_ff.std(axis=0)
    t_mlp = time.perf_counter() - t0
    if data_dir and rbfn_path.is_file():
        runs_rbfn = DS.load_runs(rbfn_path)
    else:
        specs = [
            dataclasses.replace(sp, period=period) for sp in DS.fault_specs(base + 500_000, per_class, fault_free, arms=arms)
        ]
        runs_rbfn = DS.generate(specs, workers, progress, desc="RBFN data (faulty + fault-free runs)")
        DS.save_runs(out / "rbfn_runs.npz", runs_rbfn)
    R, Z, L = rbfn_patterns(runs_rbfn, mlps, r_std, zeta_threshold, arms, residual_leak)
    rbfn, rbfn_metrics = NN.train_rbfn(R, Z, L, DS.num_classes(arms), r_std, grid=grid, seed=seed)
    log(
        f"RBFN: {rbfn_metrics['patterns']} patterns, {rbfn_metrics['centres']} centres, "
        f"per-sample accuracy {rbfn_metrics['per_sample_accuracy']:.3f}"
    )
    wall = time.perf_counter() - t0
    command = (
        "coopft train " + " ".join(sys.argv[2:])
        if sys.argv[1:2] == ["train"]
        else f"coopft_drake.fdi.training.train(seed={seed})"
    )
    report = {
        "command": command,
        "seed": seed,
        "arms": arms,
        "machine": f"{platform.machine()} python {platform.python_version()}",
        "wall_time": wall,
        "wall_time_data_mlp": t_data_mlp,
        "wall_time_mlp": t_mlp,
        "mlp": mlp_metrics,
        "residual_std_fault_free": r_std.tolist(),
        "rbfn": rbfn_metrics,
        "data": {
            "mlp_runs": len(runs_mlp),
            "rbfn_runs": len(runs_rbfn),
            "rbfn_class_counts": np.bincount(L, minlength=DS.num_classes(arms)).tolist(),
        },
        "settings": {
            "hidden": hidden,
            "epochs": epochs,
            "grid": list(grid),
            "zeta_threshold": zeta_threshold,
            "residual_leak": residual_leak,
            "control_period": period,
            "rbfn_window": RBFN_WINDOW,
            "quiet_relabel": QUIET_RELABEL,
        },
    }
    save_model(
        out / f"model_m{arms}.npz",
        NeuralFdiModel(mlps, rbfn, {"training": report, "residual_leak": residual_leak, "control_period": period}),
    )
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    (out / "report.md").write_text(_report_md(report))
    log(f"wrote {out / f'model_m{arms}.npz'} in {wall:.0f} s")
    return report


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
        f"- data: {r['data']['mlp_runs']} fault-free runs for the MLPs, {r['data']['rbfn_runs']} runs for the RBFN",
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
