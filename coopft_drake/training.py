"""The neural FDI's data runs, simulated, and `coopft train` on them.

This layer sits above the simulation: :func:`simulate_run` runs one :class:`coopft_drake.fdi.dataset.RunSpec`
through the full diagram and keeps its record (coopft_drake.fdi.dataset.run_data), :func:`generate` runs
many on local processes, and :func:`train` is coopft_drake.fdi.training.train with its runs simulated here
(:func:`train_from_runs` the same on recorded run directories).
"""

import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from coopft_drake.fdi import dataset as DS
from coopft_drake.fdi import training as TR
from coopft_drake.fdi.training_runs import MODE_RUNS_PER_CLASS, mode_specs
from coopft_drake.simulation.reuse import process_cache
from coopft_drake.simulation.run import simulate


def simulate_run(spec: DS.RunSpec) -> DS.RunData:
    """One run simulated and its record (with ``summary["reconfigured_at"]`` and ``["reconfigured_until"]``,
    coopft_drake.fdi.dataset.reconfiguration_window), on this process's reused diagrams
    (coopft_drake.simulation.reuse.process_cache). The neural detector is off (it is what the data
    trains) unless the spec's overrides turn it on (the mode runs: coopft_drake.fdi.mode_training)."""
    result = simulate(spec.scenario(), progress=False, reuse=process_cache())
    run = DS.run_data(spec, result.log, result.summary["diverged"])
    window = DS.reconfiguration_window(spec, result.summary)
    run.summary["reconfigured_at"], run.summary["reconfigured_until"] = window if window else (None, None)
    return run


def generate(specs, workers: int | None = None, progress: bool = True, desc: str = "runs") -> list:
    """Simulates the runs on local processes (order preserved, deterministic per spec)."""
    from tqdm import tqdm

    workers = workers or os.cpu_count() or 1
    if workers == 1:
        return [simulate_run(s) for s in tqdm(specs, desc=desc, disable=not progress)]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(tqdm(pool.map(simulate_run, specs, chunksize=2), total=len(specs), desc=desc, disable=not progress))


def train(out_dir, *, mode_runs: int = 0, **options) -> dict:
    """coopft_drake.fdi.training.train (same options) with the runs it needs simulated by :func:`generate`,
    then, with ``mode_runs`` > 0 runs per FSJF/LJF class, the per-mode MLPs added to the model it wrote
    (:func:`add_modes`)."""
    report = TR.train(out_dir, generate=generate, **options)
    if mode_runs:
        keep = ("seed", "workers", "overrides", "hidden", "epochs", "period", "data_dir", "progress", "log")
        path = Path(out_dir) / f"model_m{options.get('arms', 2)}.npz"
        report = add_modes(path, out_dir, per_class=int(mode_runs), **{k: v for k, v in options.items() if k in keep})
    return report


def add_modes(
    model_path,
    out_dir,
    *,
    seed: int = 0,
    workers: int | None = None,
    overrides=(),
    per_class: int = MODE_RUNS_PER_CLASS,
    hidden: int = 37,
    epochs: int = 2000,
    period: float | None = None,
    data_dir=None,
    progress: bool = True,
    log=print,
) -> dict:
    """Adds per-mode MLPs (coopft_drake.fdi.mode_training) to the model at ``model_path`` and writes the
    result as ``out_dir/model_m{m}.npz`` (the fault-free MLPs, the RBFN and the calibration unchanged),
    with the mode runs in ``out_dir/mode_runs.npz`` and the report in ``out_dir/report.json`` (its
    ``modes`` entry; a report already there, from the same training, is extended). The mode runs
    (coopft_drake.fdi.training_runs.mode_specs: ``per_class`` runs per FSJF/LJF class) run the model at
    ``model_path`` as their detector; with ``data_dir`` its ``mode_runs.npz``
    is reused instead. ``overrides``: scenario YAML texts of every run (the plant profile the model was
    trained on, e.g.; the model file does not record the ``--set`` texts of its own training, so a model
    trained with some must be given them again here)."""
    import json
    import time

    from coopft_drake.fdi.mode_training import fit_modes
    from coopft_drake.fdi.neural_model import load_model, save_model

    t0 = time.perf_counter()
    model_path, out = Path(model_path).resolve(), Path(out_dir)
    model = load_model(model_path)
    out.mkdir(parents=True, exist_ok=True)
    saved = Path(data_dir) / "mode_runs.npz" if data_dir else None
    if saved is not None and saved.is_file():
        runs = DS.load_runs(saved)
    else:
        specs = mode_specs(
            seed,
            model_path,
            arms=model.num_arms,
            period=model.control_period if period is None else period,
            method=model.method,
            overrides=overrides,
            per_class=per_class,
        )
        runs = generate(specs, workers, progress, desc="mode runs (faults declared, laws switched)")
    DS.save_runs(out / "mode_runs.npz", runs)
    switched = sum(r.summary.get("reconfigured_at") is not None for r in runs)
    log(f"mode runs: {len(runs)}, {switched} switched to their fault's law")
    modes, metrics = fit_modes(model, runs, hidden=hidden, seed=seed, epochs=epochs, workers=workers, log=log)
    model.modes = modes
    report_path = out / "report.json"
    report = json.loads(report_path.read_text()) if report_path.is_file() else {"command": f"add_modes({model_path})"}
    report["modes"] = {
        "source_model": str(model_path),
        "runs": len(runs),
        "runs_switched": switched,
        "per_class": per_class,
        "wall_time": time.perf_counter() - t0,
        "mlps": metrics,
    }
    model.meta["training"] = {**model.meta.get("training", {}), "modes": report["modes"]}
    save_model(out / f"model_m{model.num_arms}.npz", model)
    report_path.write_text(json.dumps(report, indent=2) + "\n")
    log(f"wrote {out / f'model_m{model.num_arms}.npz'} with {len(modes)} mode MLPs in {report['modes']['wall_time']:.0f} s")
    return report


def train_from_runs(out_dir, directories, **options) -> dict:
    """coopft_drake.fdi.training.train on recorded run directories (``coopft train --from-runs``: runs of
    ``coopft simulate`` or ``coopft lcmlog``, read by coopft_drake.recorded_runs), nothing simulated; the
    arm count, control period and plant are the runs'. Raises RecordedRunError for an unusable directory
    or too little data (before anything is written)."""
    from coopft_drake.recorded_runs import recorded_runs

    recorded = recorded_runs(directories)
    return TR.train(
        out_dir, runs=recorded.runs, plant=recorded.plant, arms=recorded.num_arms, period=recorded.period, **options
    )
