"""The runs a neural FDI training uses: the data budgets, the run specs and the overrides every run gets.

The data budget (``budget``, :data:`BUDGETS`):

- ``default`` (this project's recipe, more data where it is cheap): 250 fault-free 4 s runs for the MLPs,
  plus 60 runs under the reconfigured law (a known FSJF or LJF at each joint from the start, 5 each; the
  MLPs learn the healthy arms' samples); FSJF and LJF at each joint, 30 runs each, plus 20 fault-free runs
  for the RBFN (380 runs of 3 s).
- ``paper`` (§6): 50 fault-free runs for the MLPs, 3.325 s each so that each gives 65 patterns, 3 250 in
  all as in the paper; 240 faulty runs (FSJF and LJF at 6 joints x 20) + 20 fault-free for the RBFN (the
  paper's RBFN pattern count is not reproduced: the labelling here keeps every sample up to
  coopft_drake.fdi.training.RBFN_WINDOW after the onset; report.json gives the count).

Explicit run counts (``mlp_runs``, ``per_class``, ``fault_free``) win over the budget's. The MLP runs'
random plans are spread MLP_SPREAD times wider than the test recipe (both budgets). All runs are seeded
from ``seed``; the model error alternates -10 % / +10 % and the load is 0.45 kg; ``overrides`` (scenario
YAML texts, e.g. ``plant: {profile: realistic}``) are applied to every run after its own keys, except the
keys each run sets (:data:`RUN_KEYS`, refused). With ``method`` "paper" every run also gets the paper's
FDI settings (``fdi: {method: paper}``).
"""

import dataclasses
import json
from dataclasses import dataclass

from coopft_drake.fdi import dataset as DS
from coopft_drake.scenario import ScenarioError

MLP_SPREAD = 1.3
"""The MLP data's random plans reach this many times farther and faster than the test recipe, so that a
fault-free run at the edge of the recipe is inside what the MLPs learned (an MLP extrapolates badly and
its residual would look like a fault)."""


@dataclass(frozen=True)
class Budget:
    """How much data a model is trained on."""

    mlp_runs: int
    """Fault-free runs for the MLPs."""
    mlp_duration: float
    """[s] per MLP run. A run of duration D logs the ticks 0, T, ... that end before D (about D / T - 1 at
    period T; see simulation.diagram.CONTROL_LOG_DELAY) and gives one pattern fewer (tick k -> k + 1)."""
    per_class: int
    """Runs per FSJF/LJF class (each joint, each kind) for the RBFN."""
    fault_free: int
    """Fault-free runs for the RBFN."""
    rbfn_duration: float = 3.0
    """[s] per RBFN run (onsets in [0.5, 1.5] s: coopft_drake.fdi.dataset.fault_specs)."""
    reconfigured_per_class: int = 0
    """MLP runs per known FSJF/LJF class (each joint, each kind) under the reconfigured law from the
    start: the healthy arms' samples teach the MLPs the reconfigured operation, in which a later fault must
    still be detected (0: the paper's fault-free data only)."""


BUDGETS = {
    "default": Budget(mlp_runs=250, mlp_duration=4.0, per_class=30, fault_free=20, reconfigured_per_class=5),
    "paper": Budget(mlp_runs=50, mlp_duration=3.325, per_class=20, fault_free=20),
}
"""The data budgets of ``coopft train --budget``. paper (§6): 50 MLP runs x 65 patterns = 3 250 (3.325 s:
66 ticks at 0.05 s, t = 0 ... 3.25 s; midway between tick counts, so rounding cannot change it), and
6 joints x 2 kinds x 20 = 240 faulty + 20 fault-free RBFN runs."""

RUN_KEYS = {
    "seed": "--seed",
    "duration": "--budget",
    "trajectory": "the random plan of each run",
    "faults": "the budget's fault classes",
    "plant.arms": "--arms",
    "control.period": "--period",
    "control.model_error": "the recipe's -10 % / +10 %",
    "fdi.detector": "off in every data run",
    "fdi.method": "--method",
    "fdi.known_joint_faults": "the budget's reconfigured runs",
}
"""Scenario keys each training run sets itself (key -> what sets it): an override of one is refused."""


def run_overrides(method: str = "default", overrides=()) -> tuple:
    """The overrides every training run gets after its own keys: the method's (paper: ``fdi: {method:
    paper}``), then ``overrides`` in their order."""
    return (*((json.dumps({"fdi": {"method": "paper"}}),) if method == "paper" else ()), *(str(t) for t in overrides))


MODE_RUNS_PER_CLASS = 20
"""Mode runs per FSJF/LJF class (each joint, each kind) for the per-mode MLPs
(coopft_drake.fdi.neural_model.ModeMlp) unless asked otherwise (``coopft train --mode-runs N``)."""
MODE_DURATION = 5.0
"""[s] per mode run (onsets in [0.5, 1.5] s, so about 3 s after the switch)."""


def mode_specs(
    seed: int,
    model_path,
    *,
    arms: int = 2,
    period: float = 0.05,
    method: str = "default",
    overrides=(),
    per_class: int = MODE_RUNS_PER_CLASS,
) -> list:
    """The mode runs of a per-mode MLP fit: ``per_class`` runs per FSJF/LJF class (every joint, each
    kind), onsets uniform in [0.5, 1.5] s, the model error balanced over -10 % / +10 %, and the detector
    on with the model at ``model_path`` (one joint fault per run: the switch to the fault's law is what the
    runs are for)."""
    detector = json.dumps({"fdi": {"detector": "auto", "model": str(model_path), "max_joint_faults": 1}})
    texts = (*run_overrides(method, overrides), detector)
    base = 1_000_000 + 10_000 * seed + 700_000
    return [
        dataclasses.replace(sp, period=period, overrides=texts)
        for sp in DS.fault_specs(base, per_class, 0, arms=arms, duration=MODE_DURATION)
    ]


def training_specs(
    seed: int = 0,
    *,
    arms: int = 2,
    period: float = 0.05,
    budget: str = "default",
    method: str = "default",
    overrides=(),
    mlp_runs: int | None = None,
    per_class: int | None = None,
    fault_free: int | None = None,
) -> tuple:
    """(MLP run specs, RBFN run specs) of a training: the budget's counts unless given explicitly."""
    if budget not in BUDGETS:
        raise ValueError(f"budget {budget!r} (allowed: {', '.join(BUDGETS)})")
    b = BUDGETS[budget]
    mlp_runs = b.mlp_runs if mlp_runs is None else mlp_runs
    per_class = b.per_class if per_class is None else per_class
    fault_free = b.fault_free if fault_free is None else fault_free
    texts = run_overrides(method, overrides)
    base = 1_000_000 + 10_000 * seed
    mlp = [
        DS.RunSpec(
            base + k, b.mlp_duration, 0.45, (-0.1, 0.1)[k % 2], arms, None, spread=MLP_SPREAD, period=period, overrides=texts
        )
        for k in range(mlp_runs)
    ]
    reconfigured = [
        (kind, idx) for _ in range(b.reconfigured_per_class) for kind in ("FSJF", "LJF") for idx in range(3 * arms)
    ]
    mlp += [
        DS.RunSpec(
            base + 400_000 + k,
            b.mlp_duration,
            0.45,
            (-0.1, 0.1)[k % 2],
            arms,
            None,
            spread=1.0,
            period=period,
            overrides=texts,
            known_faults=(known,),
        )
        for k, known in enumerate(reconfigured)
    ]
    rbfn = [
        dataclasses.replace(sp, period=period, overrides=texts)
        for sp in DS.fault_specs(base + 500_000, per_class, fault_free, arms=arms, duration=b.rbfn_duration)
    ]
    return mlp, rbfn


def _yaml_keys(raw, prefix: str = ""):
    if isinstance(raw, dict):
        for k, v in raw.items():
            path = f"{prefix}{k}"
            yield path
            yield from _yaml_keys(v, f"{path}.")


def check_training_overrides(overrides, *, arms: int = 2, period: float = 0.05, method: str = "default") -> str:
    """Checks ``overrides`` before any run: each text alone and all of them on a run of each kind
    (load_scenario: syntax, unknown keys, types, ranges), and none may set a key a run sets itself
    (RUN_KEYS). Raises ScenarioError naming the field; returns the runs' plant profile."""
    import yaml

    from coopft_drake.scenario import load_scenario

    for text in overrides:
        load_scenario(overrides=[str(text)])
        try:
            raw = yaml.safe_load(str(text))
        except yaml.YAMLError:  # load_scenario has named it already
            raw = None
        for key in _yaml_keys(raw):
            if key in RUN_KEYS:
                raise ScenarioError(
                    key, f"is set by each training run ({RUN_KEYS[key]})", "any key but " + ", ".join(RUN_KEYS)
                )
    mlp, rbfn = training_specs(0, arms=arms, period=period, method=method, overrides=overrides, mlp_runs=1, per_class=1)
    mlp[0].scenario()
    return rbfn[0].scenario().plant.profile
