"""The runs of the Table 1 campaign (paper §6): sets, protocols, run seeds (docs/interface.md §5) and specs.

Sets as in the paper: set 1 has its own random trajectories and the 0.45 kg load; sets 2 and 3 share
their trajectories (the same seeds), with 0.025 kg and 0.45 kg. Protocol ``paper``: FSJF and LJF at each of
the 6 joints, ``runs_per_class`` runs each, plus ``fault_free`` runs; protocol ``all``: the four kinds.
Onsets are in [0.5, 1.5] s, model error +-10 %; sensor faults cycle bias, frozen, drift, noise with
magnitudes log-uniform in [0.05, 0.5] and a random sign. Every spec is a pure function of the campaign's
parameters.

Run seeds (docs/interface.md §5). The runs of one trajectory group of a campaign have consecutive seeds from a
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
"""

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coopft_drake.fdi import dataset as DS
from coopft_drake.scenario import FDI_METHODS, PLANT_PROFILES

SETS = {1: (1, 0.45), 2: (2, 0.025), 3: (2, 0.45)}  # set -> (trajectory group, load mass)
PROTOCOLS = {"paper": ("FSJF", "LJF"), "all": ("FSJF", "LJF", "JPF", "JVF")}
SENSOR_MODES = ("bias", "frozen", "drift", "noise")
DEFAULT_DURATION = 3.0
"""[s] simulated per run: the latest onset (1.5 s) plus time to detect."""
LATEST_ONSET = 1.5
"""[s] onsets are drawn in [0.5, LATEST_ONSET]: a run must last longer."""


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


def campaign_runs(sets, protocol, runs_per_class, fault_free, seed, duration, *, split="test", overrides=()) -> list:
    return [
        CampaignRun(set_id, k, spec)
        for set_id in sets
        for k, spec in enumerate(
            set_specs(set_id, protocol, runs_per_class, fault_free, seed, duration, split=split, overrides=overrides)
        )
    ]
