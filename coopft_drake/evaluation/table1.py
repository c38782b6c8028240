"""The Table 1 campaign behind `coopft evaluate` (paper §6; counting rules: docs/interface.md §4): running it.

The runs (sets, protocols, run seeds, specs) come from coopft_drake.evaluation.table1_specs, the table
and its files from coopft_drake.evaluation.table1_report; both are re-exported here. Every run is a full
simulation of the default diagram (neural and kinematic FDI, supervisor) with noise on. A run's record
depends on its spec only, so the table is the same whatever the engine, the number of workers or the
interruptions.

Protocol options, the same for every run of a campaign (scenario overrides applied after the run's own
keys, in this order): ``profile`` (``plant: {profile: ...}``, ideal or realistic), ``method``
(``fdi: {method: ...}``, default or paper), ``model`` (``fdi: {model: FILE}``, the neural FDI model to
evaluate; None = the shipped one), then the ``overrides`` YAML texts (``coopft evaluate --set``). They are
campaign parameters: table.json reports them, and a directory made with other values is refused.

Execution (coopft_drake.evaluation.engines): a local pool of ``workers`` processes, or a running Dask
cluster (``scheduler``). Resumable (coopft_drake.evaluation.store): each finished run is saved as it
finishes in ``DIR/runs/``; the same command again continues where a killed campaign stopped, redoes any
run whose file is corrupt, and refuses a directory made with other parameters. Once every run is there:
``table.json``, ``table.md`` (ours beside the paper's Table 1, per kind, per joint, the kind confusion
matrix), ``records.parquet`` (one row per run) and ``figures/`` (detection-time histogram, confusion).
"""

import hashlib
import logging
import math
import os
import time
from pathlib import Path

from coopft_drake.evaluation.store import CampaignStore
from coopft_drake.evaluation.table1_report import (
    PAPER_TABLE1,
    make_table,
    preload_output_libraries,
    table_md,
    write_outputs,
)
from coopft_drake.evaluation.table1_specs import (
    DEFAULT_DURATION,
    LATEST_ONSET,
    MAX_RUNS_PER_SET,
    METHODS,
    PROFILES,
    PROTOCOLS,
    SEED_TAG,
    SENSOR_MODES,
    SETS,
    SPLIT_SEED_RANGES,
    SPLITS,
    CampaignRun,
    campaign_runs,
    campaign_runs_of,
    first_run_seed,
    run_overrides,
    set_specs,
    spec_fields,
)

__all__ = [
    "DEFAULT_DURATION",
    "LATEST_ONSET",
    "MAX_RUNS_PER_SET",
    "METHODS",
    "PAPER_TABLE1",
    "PROFILES",
    "PROTOCOLS",
    "SEED_TAG",
    "SENSOR_MODES",
    "SETS",
    "SPLITS",
    "SPLIT_SEED_RANGES",
    "SUMMARY_KEEP",
    "CampaignIncomplete",
    "CampaignRun",
    "campaign_params",
    "campaign_runs",
    "campaign_runs_of",
    "check_campaign_model",
    "check_runs",
    "evaluate",
    "first_run_seed",
    "make_table",
    "model_fingerprint",
    "run_one",
    "run_overrides",
    "set_specs",
    "sources_fingerprint",
    "spec_fields",
    "table_md",
    "write_outputs",
]

log = logging.getLogger("coopft_drake")


class CampaignIncomplete(RuntimeError):
    """Some runs could not be run (a worker died, the cluster lost them): the same command again redoes them."""


SUMMARY_KEEP = (
    "completed",
    "diverged",
    "divergence_reason",
    "detections",
    "first_detection_delay",
    "isolated_correctly",
    "false_alarm",
    "reconfigurations",
    "final_load_error",
    "max_stray",
    "max_squeeze_force",
    "wall_time",
)


def run_one(job: CampaignRun) -> dict:
    """The record of one run; a run that raises is recorded with its ``error``, not fatal."""
    from coopft_drake.simulation.reuse import process_cache
    from coopft_drake.simulation.run import simulate

    base = {"set": job.set_id, "run": job.run, **spec_fields(job.spec)}
    t0 = time.perf_counter()
    try:
        s = simulate(job.spec.scenario(detector="auto"), progress=False, reuse=process_cache()).summary
    except Exception as e:
        fields = dict.fromkeys(SUMMARY_KEEP)
        fields.update(completed=False, diverged=False, detections=[], reconfigurations=[], false_alarm=False)
        fields["wall_time"] = time.perf_counter() - t0
        return {**base, **fields, "error": f"{type(e).__name__}: {e}"}
    return {**base, **{k: s.get(k) for k in SUMMARY_KEEP}, "error": s.get("error")}


def model_fingerprint(path=None) -> str:
    """SHA-256 of the neural FDI model file the runs use, by default the shipped one (a campaign is not
    continued with another); "none" when there is no such file."""
    from coopft_drake.fdi.neural import default_model_path

    p = Path(path) if path is not None else default_model_path(2)
    return hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "none"


def check_campaign_model(params: dict, runs: list) -> None:
    """Raises ModelError unless ``runs`` (:func:`campaign_runs_of` of the campaign ``params``) would load
    the model file the campaign was made with (its SHA-256 in campaign.json): a shipped model retrained
    since, or a ``--model`` file changed or gone, would simulate other runs than the records hold."""
    from coopft_drake.fdi.neural import ModelError

    recorded = params.get("neural_fdi_model_sha256")
    now = check_runs(runs)
    if recorded is not None and now != recorded:
        named = params.get("neural_fdi_model") or "the shipped model"
        raise ModelError(
            f"{named} is not the model the campaign was made with (SHA-256 {now[:12]} now, {str(recorded)[:12]} "
            "in campaign.json): its runs cannot be simulated again as they ran"
        )


def check_runs(runs: list) -> str:
    """Loads the first run's scenario (bad overrides raise ScenarioError naming the field) and the model
    file its FSJF/LJF detector would load, with the checks the diagram makes (ModelError); returns that
    model's SHA-256 ("none" without a neural detector). Every run gets the same overrides, so this is what
    a bad campaign would fail on, found before any run starts."""
    from coopft_drake.fdi import neural
    from coopft_drake.simulation.diagram import check_model_period, neural_detector

    if not runs:
        return model_fingerprint()
    scenario = runs[0].spec.scenario(detector="auto")
    detector = neural_detector(scenario)
    if detector not in ("mlp_rbfn", "momentum"):
        return "none"
    residual = "momentum" if detector == "momentum" else "mlp"
    arms = scenario.plant.arms
    path = neural.fdi_model_path(scenario.fdi, arms, residual, profile=scenario.plant.profile)
    model = neural.load_model(path, arms)
    check_model_period(path, model, scenario.control.period)
    check_method = getattr(neural, "check_model_method", None)
    if check_method is not None:
        check_method(path, model, scenario.fdi.method)
    return model_fingerprint(path)


def sources_fingerprint() -> str:
    """SHA-256 over the package's Python sources: a campaign is not continued by other code (its runs
    would mix two versions of the system in one table)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def campaign_params(
    sets,
    protocol,
    runs_per_class,
    fault_free,
    seed,
    duration,
    *,
    profile="ideal",
    method="default",
    split="test",
    overrides=(),
    model_sha256=None,
    model=None,
) -> dict:
    """What a campaign directory is made with (campaign.json); ``model_sha256`` None = the shipped model's;
    ``model``: the model file the campaign named (``--model``, stored as an absolute path; None: the
    shipped one), so that its runs can be simulated again (:func:`campaign_runs_of`)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        pkg = version("coopft_drake")
    except PackageNotFoundError:
        pkg = "unknown"
    return {
        "sets": [int(s) for s in sets],
        "protocol": protocol,
        "runs_per_class": int(runs_per_class),
        "fault_free": int(fault_free),
        "seed": int(seed),
        "duration": float(duration),
        "profile": profile,
        "method": method,
        "split": split,
        "overrides": [str(t) for t in overrides],
        "neural_fdi_model_sha256": model_sha256 if model_sha256 is not None else model_fingerprint(),
        "neural_fdi_model": None if model is None else str(Path(model).resolve()),
        "coopft_drake_version": pkg,
        "coopft_drake_sources_sha256": sources_fingerprint(),
    }


def evaluate(
    out_dir,
    *,
    sets=(1, 2, 3),
    protocol="paper",
    runs_per_class=30,
    fault_free=15,
    seed=0,
    duration=DEFAULT_DURATION,
    profile="ideal",
    method="default",
    split="test",
    model=None,
    overrides=(),
    workers=None,
    scheduler=None,
    progress=False,
) -> dict:
    """Runs (or continues) the campaign in ``out_dir`` and writes its outputs; returns table.json's content.

    ``profile``, ``method``, ``model`` (a model file, None = the shipped one) and ``overrides`` (scenario
    YAML texts) apply to every run (module docstring); ``split`` picks the run seeds.

    Raises ScenarioError (bad overrides) or ModelError (the model file) before anything is written,
    store.CampaignParamsError when ``out_dir`` holds a campaign with other parameters and
    CampaignIncomplete when runs could not be run (the finished ones are saved)."""
    from tqdm import tqdm

    from coopft_drake.evaluation import engines

    t0 = time.perf_counter()
    if protocol not in PROTOCOLS:
        raise ValueError(f"protocol {protocol!r} (allowed: {', '.join(PROTOCOLS)})")
    sets = [int(s) for s in sets]
    overrides = tuple(overrides)
    per_run = run_overrides(profile, method, model, overrides)
    runs = campaign_runs(sets, protocol, runs_per_class, fault_free, seed, duration, split=split, overrides=per_run)
    model_sha = check_runs(runs)
    params = campaign_params(
        sets,
        protocol,
        runs_per_class,
        fault_free,
        seed,
        duration,
        profile=profile,
        method=method,
        split=split,
        overrides=overrides,
        model_sha256=model_sha,
        model=model,
    )
    store = CampaignStore(out_dir, params)
    store.open()
    records = {}
    for job in runs:
        r = store.load(job.set_id, job.run, spec_fields(job.spec))
        if r is not None:
            records[job.key] = r
    todo = {job.key: job for job in runs if job.key not in records}
    reused = len(records)
    workers = workers or os.cpu_count() or 1
    preload = None  # the output libraries' imports, started with the first finished run (:func:`preload_output_libraries`)
    if scheduler is None:
        stream = engines.run_local(run_one, todo, workers)
        engine = {"engine": "local", "workers": workers}
    else:
        stream = engines.run_dask(run_one, todo, scheduler)
        engine = {"engine": "dask", "scheduler": scheduler}
    lost = {}
    bar = tqdm(total=len(runs), initial=reused, unit="run", desc="campaign", disable=not progress, smoothing=0.1)
    try:
        for key, record, error in stream:
            if preload is None:  # the workers are up: import while they simulate
                preload = preload_output_libraries()
            if error is not None:
                lost[key] = error
                log.error("%s could not be run: %s", key, error)
            else:
                store.save(record)  # persisted as it finishes: a kill loses only the runs in flight
                records[key] = record
            bar.update(1)
    finally:
        stream.close()  # on an interrupt too: stops the pool / releases the cluster's tasks
        bar.close()
        if preload is not None:
            preload.join()
    if lost:
        first = next(iter(sorted(lost.items())))
        raise CampaignIncomplete(
            f"{len(lost)} of {len(runs)} runs could not be run (first: {first[0]}: {first[1]}); "
            f"the {len(records)} finished runs are saved in {store.runs_dir}: run the same command again"
        )
    ordered = [records[job.key] for job in runs]
    result = make_table(ordered, protocol, store.params)
    run_wall = {s: math.fsum(r["wall_time"] or 0.0 for r in ordered if r["set"] == s) for s in sets}
    result["wall_time"] = time.perf_counter() - t0
    result["execution"] = {
        **engine,
        "runs_run": len(todo),
        "runs_reused": reused,
        "run_wall_time_sum": {str(s): w for s, w in run_wall.items()},
    }
    write_outputs(Path(out_dir), ordered, result)
    return result
