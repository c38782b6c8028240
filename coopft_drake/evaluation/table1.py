"""The Table 1 campaign behind `coopft evaluate` (paper §6, SPEC §5 counting rules).

Sets as in the paper: set 1 has its own random trajectories and the 0.45 kg load; sets 2 and 3 share
their trajectories (the same seeds), with 0.025 kg and 0.45 kg. Protocol ``paper``: FSJF and LJF at each of
the 6 joints, ``runs_per_class`` runs each, plus ``fault_free`` runs; protocol ``all``: the four kinds.
Every run is a full simulation of the default diagram (neural and kinematic FDI, supervisor) with
onsets in [0.5, 1.5] s, model error +-10 %, noise on; sensor faults cycle bias, frozen, drift, noise with
magnitudes log-uniform in [0.05, 0.5] and a random sign. Seeds are disjoint from the training seeds
(base 20 000 000 + 1 000 000 x trajectory group + 10 000 x ``seed``). A run's record depends on its spec
only, so the table is the same whatever the engine, the number of workers or the interruptions.

Execution (coopft_drake.evaluation.engines): a local pool of ``workers`` processes, or a running Dask
cluster (``scheduler``). Resumable (coopft_drake.evaluation.store): each finished run is saved as it
finishes in ``DIR/runs/``; the same command again continues where a killed campaign stopped, redoes any
run whose file is corrupt, and refuses a directory made with other parameters. Once every run is there:
``table.json``, ``table.md`` (ours beside the paper's Table 1, per kind, per joint, the kind confusion
matrix), ``records.parquet`` (one row per run) and ``figures/`` (detection-time histogram, confusion).
"""

import hashlib
import json
import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coopft_drake.evaluation import counting
from coopft_drake.evaluation.store import CampaignStore, write_atomic
from coopft_drake.fdi import dataset as DS

log = logging.getLogger("coopft_drake")

PAPER_TABLE1 = {
    1: {"detection": 0.9361, "isolation": 0.7222, "false_alarm": 0.0667, "mtd": 0.469},
    2: {"detection": 0.9250, "isolation": 0.6861, "false_alarm": 0.0, "mtd": 0.419},
    3: {"detection": 0.9028, "isolation": 0.7444, "false_alarm": 0.0, "mtd": 0.458},
}
SETS = {1: (1, 0.45), 2: (2, 0.025), 3: (2, 0.45)}  # set -> (trajectory group, load mass)
PROTOCOLS = {"paper": ("FSJF", "LJF"), "all": ("FSJF", "LJF", "JPF", "JVF")}
SENSOR_MODES = ("bias", "frozen", "drift", "noise")
DEFAULT_DURATION = 3.0
"""[s] simulated per run: the latest onset (1.5 s) plus time to detect."""
LATEST_ONSET = 1.5
"""[s] onsets are drawn in [0.5, LATEST_ONSET]: a run must last longer."""


class CampaignIncomplete(RuntimeError):
    """Some runs could not be run (a worker died, the cluster lost them): the same command again redoes them."""


@dataclass(frozen=True)
class CampaignRun:
    """One run of the campaign: its place (set, run number) and what to simulate."""

    set_id: int
    run: int
    spec: DS.RunSpec

    @property
    def key(self) -> str:
        return f"set{self.set_id}-run{self.run:04d}"


MAX_CAMPAIGN_SEED = 100
"""``seed`` picks a block of 10 000 run seeds inside its trajectory group's 1 000 000: seeds from 100 on
would reuse the next group's."""
MAX_RUNS_PER_SET = 10_000
"""Runs of one set must fit in their seed's block."""


def set_specs(
    set_id: int, protocol: str, runs_per_class: int, fault_free: int, seed: int, duration: float = DEFAULT_DURATION
) -> list:
    group, load = SETS[set_id]
    if not 0 <= seed < MAX_CAMPAIGN_SEED:
        raise ValueError(f"seed must be in [0, {MAX_CAMPAIGN_SEED}), got {seed}")
    base = 20_000_000 + 1_000_000 * group + 10_000 * seed
    kinds = PROTOCOLS[protocol]
    rng = np.random.default_rng([base, 7])
    specs, k = [], 0
    for rnd in range(runs_per_class):
        for kind in kinds:
            for idx in range(6):
                onset = round(float(rng.uniform(0.5, LATEST_ONSET)), 3)
                mode = DS.balanced_choice(SENSOR_MODES, rnd, idx)
                mag = float(np.exp(rng.uniform(np.log(0.05), np.log(0.5))) * rng.choice([-1.0, 1.0]))
                specs.append(
                    DS.RunSpec(
                        base + k,
                        duration,
                        load,
                        DS.balanced_choice((-0.1, 0.1), rnd, idx),
                        2,
                        (kind, idx, onset),
                        fault_mode=mode,
                        fault_magnitude=mag,
                    )
                )
                k += 1
    for _ in range(fault_free):
        specs.append(DS.RunSpec(base + k, duration, load, (-0.1, 0.1)[k % 2], 2, None))
        k += 1
    return specs


def spec_fields(spec: DS.RunSpec) -> dict:
    """What identifies a run in its record (checked when a saved record is read back)."""
    fault = None
    if spec.fault is not None:
        kind, idx, onset = spec.fault
        fault = {"kind": kind, "arm": idx // 3 + 1, "joint": idx % 3 + 1, "onset": float(onset)}
        if kind in ("JPF", "JVF"):
            fault.update(mode=spec.fault_mode, magnitude=float(spec.fault_magnitude))
    return {
        "seed": spec.seed,
        "load_mass": spec.load_mass,
        "model_error": spec.model_error,
        "duration": spec.duration,
        "fault": fault,
    }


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
    from coopft_drake.simulation.run import simulate

    base = {"set": job.set_id, "run": job.run, **spec_fields(job.spec)}
    t0 = time.perf_counter()
    try:
        s = simulate(job.spec.scenario(detector="auto"), progress=False).summary
    except Exception as e:
        fields = dict.fromkeys(SUMMARY_KEEP)
        fields.update(completed=False, diverged=False, detections=[], reconfigurations=[], false_alarm=False)
        fields["wall_time"] = time.perf_counter() - t0
        return {**base, **fields, "error": f"{type(e).__name__}: {e}"}
    return {**base, **{k: s.get(k) for k in SUMMARY_KEEP}, "error": s.get("error")}


def model_fingerprint() -> str:
    """SHA-256 of the shipped neural FDI model the runs use (a campaign is not continued with another)."""
    from coopft_drake.fdi.neural import default_model_path

    p = default_model_path(2)
    return hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "none"


def sources_fingerprint() -> str:
    """SHA-256 over the package's Python sources: a campaign is not continued by other code (its runs
    would mix two versions of the system in one table)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def campaign_params(sets, protocol, runs_per_class, fault_free, seed, duration) -> dict:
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
        "neural_fdi_model_sha256": model_fingerprint(),
        "coopft_drake_version": pkg,
        "coopft_drake_sources_sha256": sources_fingerprint(),
    }


def campaign_runs(sets, protocol, runs_per_class, fault_free, seed, duration) -> list:
    return [
        CampaignRun(set_id, k, spec)
        for set_id in sets
        for k, spec in enumerate(set_specs(set_id, protocol, runs_per_class, fault_free, seed, duration))
    ]


def evaluate(
    out_dir,
    *,
    sets=(1, 2, 3),
    protocol="paper",
    runs_per_class=30,
    fault_free=15,
    seed=0,
    duration=DEFAULT_DURATION,
    workers=None,
    scheduler=None,
    progress=False,
) -> dict:
    """Runs (or continues) the campaign in ``out_dir`` and writes its outputs; returns table.json's content.

    Raises store.CampaignParamsError when ``out_dir`` holds a campaign with other parameters and
    CampaignIncomplete when runs could not be run (the finished ones are saved)."""
    from tqdm import tqdm

    from coopft_drake.evaluation import engines

    t0 = time.perf_counter()
    if protocol not in PROTOCOLS:
        raise ValueError(f"protocol {protocol!r} (allowed: {', '.join(PROTOCOLS)})")
    sets = [int(s) for s in sets]
    store = CampaignStore(out_dir, campaign_params(sets, protocol, runs_per_class, fault_free, seed, duration))
    store.open()
    runs = campaign_runs(sets, protocol, runs_per_class, fault_free, seed, duration)
    records = {}
    for job in runs:
        r = store.load(job.set_id, job.run, spec_fields(job.spec))
        if r is not None:
            records[job.key] = r
    todo = {job.key: job for job in runs if job.key not in records}
    reused = len(records)
    workers = workers or os.cpu_count() or 1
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


def make_table(records: list, protocol: str, params: dict) -> dict:
    """table.json's content (without the wall times) from the records of every set (a pure function)."""
    sets = sorted({r["set"] for r in records})
    out = {"protocol": protocol, "parameters": params, "sets": []}
    for set_id in sets:
        t = counting.set_table([r for r in records if r["set"] == set_id])
        out["sets"].append(
            {
                "set": set_id,
                "load_mass": SETS[set_id][1],
                "trajectory_group": SETS[set_id][0],
                **t,
                "paper": PAPER_TABLE1[set_id],
            }
        )
    return out


def write_outputs(out: Path, records: list, result: dict) -> None:
    """records.parquet, figures/, then table.md and table.json (each written atomically)."""
    from coopft_drake.evaluation.campaign_figures import write_campaign_figures
    from coopft_drake.evaluation.records import write_parquet

    write_parquet(records, out / "records.parquet")
    try:
        write_campaign_figures(out / "figures", records, result)
    except Exception as e:  # a plotting problem must not lose the table
        log.error("campaign figures failed: %s", e)
        result["figures_error"] = str(e)
    write_atomic(out / "table.md", table_md(result))
    write_atomic(out / "table.json", json.dumps(result, indent=2) + "\n")


def _pct(x) -> str:
    return "–" if x is None else f"{100 * x:.1f} %"


def _sec(x) -> str:
    return "–" if x is None else f"{x:.3f} s"


def table_md(result: dict) -> str:
    """The table as markdown: ours beside the paper's, then per kind, per joint, the kind confusion."""
    head = (
        "| set | load | runs | detected (ours / paper) | isolated (ours / paper) | false alarms (ours / paper) "
        "| MTD (ours / paper) |"
    )
    lines = [f"# Table 1, protocol `{result['protocol']}` (ours / the paper's)", "", head, "|---|---|---|---|---|---|---|"]
    for s in result["sets"]:
        p = s["paper"]
        runs = f"{s['faulty_runs']} + {s['fault_free_runs']}"
        det = f"{_pct(s['detection_rate'])} / {_pct(p['detection'])}"
        iso = f"{_pct(s['isolation_rate'])} / {_pct(p['isolation'])}"
        fa = f"{_pct(s['false_alarm_rate'])} / {_pct(p['false_alarm'])}"
        lines.append(f"| {s['set']} | {s['load_mass']} kg | {runs} | {det} | {iso} | {fa} | {_sec(s['mtd'])} / {p['mtd']} s |")
    lines += [""]
    notes = [
        f"set {s['set']}: {s['declarations_before_onset']} faulty runs declared a fault before the onset, "
        f"{s['failed_runs']} runs failed, {s['diverged_runs']} diverged"
        for s in result["sets"]
    ]
    lines += [f"- {n}" for n in notes]
    lines += ["", "## Per kind", "", "| set | kind | runs | detected | isolated | MTD |", "|---|---|---|---|---|---|"]
    for s in result["sets"]:
        for kind, k in s["by_kind"].items():
            lines.append(
                f"| {s['set']} | {kind} | {k['faulty_runs']} | {_pct(k['detection_rate'])} | {_pct(k['isolation_rate'])} | "
                f"{_sec(k['mtd'])} |"
            )
    lines += ["", "## Per joint", "", "| set | fault | runs | detected | isolated | MTD |", "|---|---|---|---|---|---|"]
    for s in result["sets"]:
        for name, k in s["by_joint"].items():
            lines.append(
                f"| {s['set']} | {name} | {k['faulty_runs']} | {k['detected']} | {k['isolated']} | {_sec(k['mtd'])} |"
            )
    lines += ["", "## Confusion: injected kind (rows) against the first declared kind after the onset (columns)", ""]
    for s in result["sets"]:
        cols = list(next(iter(s["confusion"].values())).keys()) if s["confusion"] else []
        lines += [f"Set {s['set']}:", "", "| injected | " + " | ".join(cols) + " |", "|---|" + "---|" * len(cols)]
        for kind, row in s["confusion"].items():
            lines.append(f"| {kind} | " + " | ".join(str(row[c]) for c in cols) + " |")
        lines.append("")
    return "\n".join(lines)
