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
PROTOCOLS = {
    "paper": ("FSJF", "LJF"),
    "all": ("FSJF", "LJF", "JPF", "JVF"),
    "multi": ("joint+joint", "joint+sensor", "sensor+sensor"),
}
"""protocol -> its run classes: fault kinds, or (``multi``) the pair categories of two faults per run."""
JOINT_KINDS, SENSOR_KINDS = ("FSJF", "LJF"), ("JPF", "JVF")
MULTI_GAP = (0.5, 2.0)
"""[s] ``multi``: the second fault's onset follows the first's by a gap drawn in this range."""
SENSOR_MODES = ("bias", "frozen", "drift", "noise")
DEFAULT_DURATION = 3.0
"""[s] simulated per run: the latest onset (1.5 s) plus time to detect."""
LATEST_ONSET = 1.5
"""[s] onsets are drawn in [0.5, LATEST_ONSET]: a run must last longer."""
MULTI_DURATION = LATEST_ONSET + MULTI_GAP[1] + 1.5
"""[s] the shortest ``multi`` run: the latest second onset plus time to detect and reconfigure."""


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
    if protocol == "multi":
        return multi_set_specs(set_id, runs_per_class, fault_free, seed, duration, split=split, overrides=overrides)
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
                mag = _sensor_magnitude(rng)
                specs.append(_faulty_spec(base + k, duration, load, rnd, idx, (kind, idx, onset), mode, mag, overrides))
                k += 1
    return specs + _fault_free_specs(base, k, fault_free, duration, load, overrides)


def _sensor_magnitude(rng) -> float:
    """A sensor fault's magnitude: log-uniform in [0.05, 0.5] (rad or rad/s), random sign."""
    return float(np.exp(rng.uniform(np.log(0.05), np.log(0.5))) * rng.choice([-1.0, 1.0]))


def _faulty_spec(seed, duration, load, rnd, idx, fault, mode, magnitude, overrides, more=()) -> DS.RunSpec:
    """A faulty run of a set (2 arms): the model error -10 % / +10 % balanced over the rounds ``rnd`` and
    first-fault joints ``idx``; ``fault`` (kind, joint index, onset) with its mode and magnitude, ``more``
    the further faults."""
    return DS.RunSpec(
        seed,
        duration,
        load,
        DS.balanced_choice((-0.1, 0.1), rnd, idx),
        2,
        fault,
        fault_mode=mode,
        fault_magnitude=magnitude,
        overrides=overrides,
        more_faults=tuple(more),
    )


def _fault_free_specs(base: int, k: int, count: int, duration: float, load: float, overrides: tuple) -> list:
    """``count`` fault-free runs with seeds base + k, base + k + 1, ... (the model error alternating by seed)."""
    return [
        DS.RunSpec(base + j, duration, load, (-0.1, 0.1)[j % 2], 2, None, overrides=overrides) for j in range(k, k + count)
    ]


def multi_set_specs(
    set_id: int,
    runs_per_class: int,
    fault_free: int,
    seed: int,
    duration: float,
    *,
    split: str = "test",
    overrides: tuple = (),
) -> list:
    """The runs of one set of protocol ``multi`` (a pure function of its arguments): per pair category
    (joint + joint on different arms, joint + sensor, sensor + sensor) and first joint index (0-5),
    ``runs_per_class`` runs of two faults in random order, the first onset in [0.5, LATEST_ONSET] s and
    the second MULTI_GAP later; then ``fault_free`` runs. Joint faults are FSJF or LJF, sensor faults
    JPF or JVF with the Table 1 modes and magnitudes; two faults never share a joint. Runs last at least
    MULTI_DURATION and declare up to two joint faults (``fdi.max_joint_faults: 2``)."""
    group, load = SETS[set_id]
    base = first_run_seed(split, seed, group)
    pairs = PROTOCOLS["multi"]
    if runs_per_class * 6 * len(pairs) + fault_free >= MAX_RUNS_PER_SET:
        raise ValueError(f"{runs_per_class} runs per class and {fault_free} fault-free: not < {MAX_RUNS_PER_SET} runs per set")
    duration = max(float(duration), MULTI_DURATION)
    # two joint faults per run whatever the arm count and the method's preset (fdi.max_joint_faults),
    # before the campaign's own overrides (a --set still wins)
    overrides = (json.dumps({"fdi": {"max_joint_faults": 2}}), *overrides)
    rng = np.random.default_rng(_seed_sequence(split, seed, group, 2))

    def sensor_fault(kind, idx, onset, rnd):
        return (kind, idx, onset, DS.balanced_choice(SENSOR_MODES, rnd, idx), _sensor_magnitude(rng))

    specs, k = [], 0
    for rnd in range(runs_per_class):
        for pair in pairs:
            for idx in range(6):
                t1 = round(float(rng.uniform(0.5, LATEST_ONSET)), 3)
                t2 = round(t1 + float(rng.uniform(*MULTI_GAP)), 3)
                first_kind, second_kind = pair.split("+")
                if pair == "joint+sensor" and rng.random() < 0.5:
                    first_kind, second_kind = second_kind, first_kind  # random order
                other = [j for j in range(6) if j != idx and (pair != "joint+joint" or j // 3 != idx // 3)]
                idx2 = int(rng.choice(other))
                faults = []
                for kind_class, i, t in ((first_kind, idx, t1), (second_kind, idx2, t2)):
                    kinds = JOINT_KINDS if kind_class == "joint" else SENSOR_KINDS
                    kind = str(rng.choice(kinds))
                    faults.append((kind, i, t, "bias", 0.2) if kind in JOINT_KINDS else sensor_fault(kind, i, t, rnd))
                (kind, i, t, mode, mag), second = faults
                specs.append(
                    _faulty_spec(base + k, duration, load, rnd, idx, (kind, i, t), mode, mag, overrides, more=(second,))
                )
                k += 1
    return specs + _fault_free_specs(base, k, fault_free, duration, load, overrides)


def spec_fields(spec: DS.RunSpec) -> dict:
    """What identifies a run in its record (checked when a saved record is read back): ``fault`` the first
    fault (None: fault-free), ``faults`` every fault in onset order."""
    faults = []
    if spec.fault is not None:
        faults = [DS.fault_entry(*spec.fault, spec.fault_mode, spec.fault_magnitude)]
        faults += [DS.fault_entry(*f) for f in spec.more_faults]
    return {
        "seed": spec.seed,
        "load_mass": spec.load_mass,
        "model_error": spec.model_error,
        "duration": spec.duration,
        "fault": faults[0] if faults else None,
        "faults": faults,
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


def campaign_runs_of(params: dict, sets=None) -> list:
    """:func:`campaign_runs` of a finished campaign from its parameters (``campaign.json``), for ``sets``
    (None: the campaign's own). The model file the campaign named (``neural_fdi_model``, absent or None:
    the shipped one) is in the runs' overrides, so that a run simulated again uses it; it changes no run's
    identity (:func:`spec_fields`), and listing the runs does not read it
    (:func:`coopft_drake.evaluation.table1.check_campaign_model` checks it before a re-simulation)."""
    return campaign_runs(
        params["sets"] if sets is None else sets,
        params["protocol"],
        params["runs_per_class"],
        params["fault_free"],
        params["seed"],
        params["duration"],
        split=params["split"],
        overrides=run_overrides(
            params["profile"], params["method"], params.get("neural_fdi_model"), tuple(params.get("overrides") or ())
        ),
    )
