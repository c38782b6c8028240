"""The Table 1 campaign behind `coopft evaluate` (paper §6, SPEC §5 counting rules).

Sets as in the paper: set 1 has its own random trajectories and the 0.45 kg load; sets 2 and 3 share
their trajectories (the same seeds), with 0.025 kg and 0.45 kg. Protocol ``paper``: FSJF and LJF at each of
the 6 joints, ``runs_per_class`` runs each, plus ``fault_free`` runs; protocol ``all``: the four kinds.
Every run is a full simulation of the default diagram (neural and kinematic FDI, supervisor) with
onsets in [0.5, 1.5] s, model error +-10 %, noise on; sensor faults cycle bias, frozen, drift, noise with
magnitudes log-uniform in [0.05, 0.5] and a random sign. A run's record depends on its spec only, so the
table is the same whatever the engine, the number of workers or the interruptions.

Protocol options, the same for every run of a campaign (scenario overrides applied after the run's own
keys, in this order): ``profile`` (``plant: {profile: ...}``, ideal or realistic), ``method``
(``fdi: {method: ...}``, default or paper), ``model`` (``fdi: {model: FILE}``, the neural FDI model to
evaluate; None = the shipped one), then the ``overrides`` YAML texts (``coopft evaluate --set``). They are
campaign parameters: table.json reports them, and a directory made with other values is refused.

Run seeds (SPEC §5 splits). The runs of one trajectory group of a campaign have consecutive seeds from a
first seed drawn with numpy's ``SeedSequence`` from (split, ``seed``, trajectory group); the same
sequence (another spawn key) draws the onsets and sensor-fault magnitudes. Sets 2 and 3 (one group) thus
share their run seeds, plans and onsets and differ only in the load; two campaign seeds, or two groups,
draw independent 51-bit block starts (blocks of at most MAX_RUNS_PER_SET runs: an overlap has a
probability of about 1e-11). Seed ranges (``SPLIT_SEED_RANGES``), all exact as float64 (the sensors keep
the seed in a float parameter) and valid scenario seeds:

- ``test`` (the default; the only split results are reported from): [2**52, 2**53).
- ``validation`` (every design choice is tuned on it): [2**51, 2**52); the held-out runs of
  coopft_drake.evaluation.actuator_campaign (seeds 9 000 000 + k) belong to it too.
- training (coopft_drake.fdi.training, ``coopft train --seed N``): 1 000 000 + 10 000 N + k and
  1 500 000 + 10 000 N + k, below 2**40 for any N < 10**8; the other held-out scripts (8 000 000 + k,
  sensor_campaign) stay below 2**40 as well.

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
from coopft_drake.scenario import FDI_METHODS, PLANT_PROFILES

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


MAX_RUNS_PER_SET = 10_000
"""Runs of one set must fit in their block of consecutive run seeds."""
SPLITS = ("validation", "test")
PROFILES = PLANT_PROFILES
METHODS = FDI_METHODS
SPLIT_SEED_RANGES = {"validation": (2**51, 2**52), "test": (2**52, 2**53)}
"""split -> [low, high) of its run seeds (disjoint, above every training seed, exact as float64)."""
SEED_TAG = 0x7AB1E1
"""First entropy word of the campaign's SeedSequences (no other seed stream of the package uses it)."""


def _seed_sequence(split: str, seed: int, group: int, stream: int) -> np.random.SeedSequence:
    if split not in SPLITS:
        raise ValueError(f"split {split!r} (allowed: {', '.join(SPLITS)})")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    return np.random.SeedSequence([SEED_TAG, SPLITS.index(split), int(seed), int(group)], spawn_key=(stream,))


def first_run_seed(split: str, seed: int, group: int) -> int:
    """The seed of run 0 of trajectory group ``group``; its runs have the following MAX_RUNS_PER_SET - 1."""
    draw = int(_seed_sequence(split, seed, group, 0).generate_state(1, np.uint64)[0])
    low, high = SPLIT_SEED_RANGES[split]
    return low + draw % (high - low - MAX_RUNS_PER_SET)


def set_specs(
    set_id: int,
    protocol: str,
    runs_per_class: int,
    fault_free: int,
    seed: int,
    duration: float = DEFAULT_DURATION,
    *,
    split: str = "test",
    overrides: tuple = (),
) -> list:
    """The runs of one set (a pure function of its arguments); ``overrides`` go into every RunSpec."""
    group, load = SETS[set_id]
    base = first_run_seed(split, seed, group)
    kinds = PROTOCOLS[protocol]
    if runs_per_class * 6 * len(kinds) + fault_free >= MAX_RUNS_PER_SET:
        raise ValueError(f"{runs_per_class} runs per class and {fault_free} fault-free: not < {MAX_RUNS_PER_SET} runs per set")
    overrides = tuple(overrides)
    rng = np.random.default_rng(_seed_sequence(split, seed, group, 1))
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
                        overrides=overrides,
                    )
                )
                k += 1
    for _ in range(fault_free):
        specs.append(DS.RunSpec(base + k, duration, load, (-0.1, 0.1)[k % 2], 2, None, overrides=overrides))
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


def model_fingerprint(path=None) -> str:
    """SHA-256 of the neural FDI model file the runs use, by default the shipped one (a campaign is not
    continued with another); "none" when there is no such file."""
    from coopft_drake.fdi.neural import default_model_path

    p = Path(path) if path is not None else default_model_path(2)
    return hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "none"


def run_overrides(profile: str = "ideal", method: str = "default", model=None, overrides=()) -> tuple:
    """The scenario overrides every run of the campaign gets after its own keys: profile and method,
    the model file (absolute path), then ``overrides`` (``--set`` texts) in their order."""
    if profile not in PROFILES:
        raise ValueError(f"profile {profile!r} (allowed: {', '.join(PROFILES)})")
    if method not in METHODS:
        raise ValueError(f"method {method!r} (allowed: {', '.join(METHODS)})")
    texts = [json.dumps({"plant": {"profile": profile}, "fdi": {"method": method}})]
    if model is not None:
        texts.append(json.dumps({"fdi": {"model": str(Path(model).resolve())}}))
    return (*texts, *(str(t) for t in overrides))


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
) -> dict:
    """What a campaign directory is made with (campaign.json); ``model_sha256`` None = the shipped model's."""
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
        "coopft_drake_version": pkg,
        "coopft_drake_sources_sha256": sources_fingerprint(),
    }


def campaign_runs(sets, protocol, runs_per_class, fault_free, seed, duration, *, split="test", overrides=()) -> list:
    return [
        CampaignRun(set_id, k, spec)
        for set_id in sets
        for k, spec in enumerate(
            set_specs(set_id, protocol, runs_per_class, fault_free, seed, duration, split=split, overrides=overrides)
        )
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
    out = {
        "protocol": protocol,
        "profile": params.get("profile", "ideal"),
        "method": params.get("method", "default"),
        "split": params.get("split", "test"),
        "parameters": params,
        "sets": [],
    }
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
    title = (
        f"# Table 1, protocol `{result['protocol']}`, profile `{result.get('profile', 'ideal')}`, "
        f"method `{result.get('method', 'default')}`, split `{result.get('split', 'test')}` (ours / the paper's)"
    )
    lines = [title, "", head, "|---|---|---|---|---|---|---|"]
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
    lines += [
        "",
        "## Per kind",
        "",
        "| set | kind | runs | detected | isolated | MTD | load at goal |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in result["sets"]:
        for kind, k in s["by_kind"].items():
            lines.append(
                f"| {s['set']} | {kind} | {k['faulty_runs']} | {_pct(k['detection_rate'])} | {_pct(k['isolation_rate'])} | "
                f"{_sec(k['mtd'])} | {_pct(k.get('at_goal_rate'))} |"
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
