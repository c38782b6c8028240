"""The neural FDI's data runs, simulated, and `coopft train` on them.

This layer sits above the simulation: :func:`simulate_run` runs one :class:`coopft_drake.fdi.dataset.RunSpec`
through the full diagram and keeps its record (coopft_drake.fdi.dataset.run_data), :func:`generate` runs
many on local processes, and :func:`train` is coopft_drake.fdi.training.train with its runs simulated here
(:func:`train_from_runs` the same on recorded run directories).
"""

import os
from concurrent.futures import ProcessPoolExecutor

from coopft_drake.fdi import dataset as DS
from coopft_drake.fdi import training as TR
from coopft_drake.simulation.reuse import process_cache
from coopft_drake.simulation.run import simulate


def simulate_run(spec: DS.RunSpec) -> DS.RunData:
    """One run simulated (the neural detector off: it is what the data trains) and its record, on this
    process's reused diagrams (coopft_drake.simulation.reuse.process_cache)."""
    result = simulate(spec.scenario(), progress=False, reuse=process_cache())
    return DS.run_data(spec, result.log, result.summary["diverged"])


def generate(specs, workers: int | None = None, progress: bool = True, desc: str = "runs") -> list:
    """Simulates the runs on local processes (order preserved, deterministic per spec)."""
    from tqdm import tqdm

    workers = workers or os.cpu_count() or 1
    if workers == 1:
        return [simulate_run(s) for s in tqdm(specs, desc=desc, disable=not progress)]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(tqdm(pool.map(simulate_run, specs, chunksize=2), total=len(specs), desc=desc, disable=not progress))


def train(out_dir, **options) -> dict:
    """coopft_drake.fdi.training.train (same options) with the runs it needs simulated by :func:`generate`."""
    return TR.train(out_dir, generate=generate, **options)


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
