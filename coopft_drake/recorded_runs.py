"""Recorded run directories as the neural FDI's training data (``coopft train --from-runs DIR...``).

A run directory is one ``coopft simulate`` or ``coopft lcmlog`` wrote: log.parquet (one row per control
tick, :mod:`coopft_drake.simulation.run_log`), summary.json and, from a simulation, scenario.yaml. Each
becomes a :class:`coopft_drake.fdi.dataset.RunData`: q and q̇ are the readings after the kinematic FDI
where the log has them and the raw readings (encoders, the board's velocity estimates) where it does not
(a hardware recording: the two are the same while no sensor fault is declared), h the wrist wrenches,
tau the commanded torques, and the labels come from the run's fault: normal before its onset, its class
from the onset on.

The fault of a run is the sidecar file ``faults.yaml`` (or ``faults.json``) in the directory when there
is one, else the ``faults_injected`` of a simulated run's summary.json. A hardware run (summary.json
``fault_schedule: servo_board``, which ``coopft lcmlog`` writes) does not know its faults: it needs the
sidecar, ``faults: []`` for a fault-free run. The format is in docs/training_from_runs.md
(:data:`SIDECAR_KINDS`, at most one fault per run: the neural FDI's classes are one actuator fault or
none). This module sits above fdi/ and simulation/ and imports both; fdi/ never imports it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coopft_drake.fdi import dataset as DS
from coopft_drake.scenario import JOINTS_PER_ARM, PlantConfig
from coopft_drake.simulation.run_log import load_run

SIDECAR_NAMES = ("faults.yaml", "faults.json")
"""The fault sidecar of a run directory, looked up in this order."""
SIDECAR_KINDS = DS.ACTUATOR_KINDS
"""Fault kinds a training run may carry (the RBFN's classes)."""
SIDECAR_KEYS = ("kind", "arm", "joint", "onset")
"""The keys of one sidecar fault entry, all required."""
MIN_FAULT_FREE_RUNS = 1
"""Fault-free runs a training needs at least (the fault-free residual spread, the kinematic noise)."""
MIN_FAULTY_RUNS = 1
"""Faulty runs a training needs at least (the RBFN needs a fault class besides normal)."""
MIN_TICKS_PER_RUN = 3
"""Usable ticks a run needs at least (an MLP pattern pairs tick k with k + 1)."""


class RecordedRunError(ValueError):
    """A run directory cannot be trained on; the message names the file and why, in one line."""


@dataclass(frozen=True)
class RecordedRuns:
    """The runs of a training from recorded directories and what they share."""

    runs: list
    """RunData, one per directory, in the order given."""
    num_arms: int
    period: float
    plant: PlantConfig
    """The first run's plant (its scenario.yaml; the default plant with the runs' arm count without one):
    the geometry of the kinematic FDI's calibration and the model's plant profile."""


def _read_sidecar(path: Path):
    import yaml

    try:
        text = path.read_text()
        raw = json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
    except (OSError, UnicodeDecodeError, ValueError, yaml.YAMLError) as e:
        raise RecordedRunError(f"{str(path)!r} does not read as {path.suffix[1:].upper()} ({' '.join(str(e).split())})") from e
    return raw


def sidecar_faults(path: Path, num_arms: int) -> list:
    """The fault entries of a sidecar file, checked (each ``{kind, arm, joint, onset}``)."""
    raw = _read_sidecar(path)
    where = str(path)
    if not isinstance(raw, dict) or set(raw) != {"faults"} or not isinstance(raw["faults"], list):
        raise RecordedRunError(f"{where!r}: expected a mapping with one key 'faults', a list (faults: [] for none)")
    faults = []
    for k, f in enumerate(raw["faults"]):
        at = f"{where!r} faults[{k}]"
        if not isinstance(f, dict) or set(f) != set(SIDECAR_KEYS):
            raise RecordedRunError(f"{at}: expected the keys {', '.join(SIDECAR_KEYS)}, got {f!r}")
        if f["kind"] not in SIDECAR_KINDS:
            raise RecordedRunError(f"{at}.kind {f['kind']!r} (allowed: {', '.join(SIDECAR_KINDS)}, the neural FDI's classes)")
        for key, top in (("arm", num_arms), ("joint", JOINTS_PER_ARM)):
            v = f[key]
            if not (isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= top):
                raise RecordedRunError(f"{at}.{key} {v!r} (allowed: an integer 1..{top})")
        onset = f["onset"]
        if isinstance(onset, bool) or not isinstance(onset, int | float) or not math.isfinite(onset) or onset < 0:
            raise RecordedRunError(f"{at}.onset {onset!r} (allowed: a finite time >= 0 s)")
        faults.append(dict(f))
    return faults


def run_faults(directory: Path, summary: dict, num_arms: int) -> list:
    """The faults of a run: its sidecar's, else a simulated run's ``faults_injected``."""
    for name in SIDECAR_NAMES:
        if (directory / name).exists():
            return sidecar_faults(directory / name, num_arms)
    if summary.get("fault_schedule") == "servo_board" or summary.get("source") == "lcmlog":
        raise RecordedRunError(
            f"{str(directory)!r}: a hardware run does not know its faults: add {SIDECAR_NAMES[0]} "
            "(faults: [] for a fault-free run; docs/training_from_runs.md)"
        )
    return list(summary.get("faults_injected") or [])


def _block(record, suffix: str, fallback: str, n: int) -> np.ndarray:
    """The per-joint columns ``*_{suffix}``, or ``*_{fallback}`` when the former are all NaN."""
    names = [f"arm{i // JOINTS_PER_ARM + 1}_joint{i % JOINTS_PER_ARM + 1}" for i in range(n)]
    block = np.column_stack([record.column(f"{b}_{suffix}") for b in names]).astype(float)
    if np.isnan(block).all():
        block = np.column_stack([record.column(f"{b}_{fallback}") for b in names]).astype(float)
    return block


def recorded_run(directory) -> DS.RunData:
    """One run directory as RunData (see the module docstring). Raises RecordedRunError naming the file."""
    d = Path(directory)
    if not (d / "log.parquet").is_file():
        raise RecordedRunError(f"{str(d)!r} has no log.parquet (allowed: a run directory of coopft simulate or coopft lcmlog)")
    try:
        record = load_run(d)
    except Exception as e:  # a missing summary.json, a foreign or corrupt file: named, one line
        raise RecordedRunError(f"{str(d)!r} is not a readable run directory ({' '.join(str(e).split())})") from e
    meta = {k.decode(): v.decode() for k, v in (record.log.schema.metadata or {}).items()}
    try:
        num_arms, period = int(meta["num_arms"]), float(meta["control_period"])
    except (KeyError, ValueError) as e:
        raise RecordedRunError(f"{str(d / 'log.parquet')!r}: no num_arms / control_period in its metadata") from e
    if not (math.isfinite(period) and period > 0):
        raise RecordedRunError(f"{str(d / 'log.parquet')!r}: control_period {period!r} (allowed: > 0 s)")
    n = JOINTS_PER_ARM * num_arms
    faults = run_faults(d, record.summary, num_arms)
    actuator = [f for f in faults if f.get("kind") in SIDECAR_KINDS]
    if len(faults) > 1 or len(faults) != len(actuator):
        kinds = ", ".join(f"{f.get('kind')} arm {f.get('arm')} joint {f.get('joint')}" for f in faults)
        raise RecordedRunError(f"{str(d)!r}: faults {kinds} (allowed: none or one of {', '.join(SIDECAR_KINDS)} per run)")
    fault = None
    if actuator:
        f = actuator[0]
        fault = (f["kind"], (int(f["arm"]) - 1) * JOINTS_PER_ARM + int(f["joint"]) - 1, float(f["onset"]))
    t = record.column("time").astype(float)
    q = _block(record, "position_corrected", "position_measured", n)
    qd = _block(record, "velocity_corrected", "velocity_estimated", n)
    h = np.column_stack(
        [record.column(f"arm{a}_wrench_{x}") for a in range(1, num_arms + 1) for x in ("fx", "fy", "mz")]
    ).astype(float)
    tau = _block(record, "torque_commanded", "torque_commanded", n)
    ok = np.isfinite(t) & np.isfinite(q).all(1) & np.isfinite(qd).all(1) & np.isfinite(h).all(1) & np.isfinite(tau).all(1)
    start = int(np.argmax(ok)) if ok.any() else len(ok)
    gaps = np.flatnonzero(~ok[start:])
    keep = slice(start, start + int(gaps[0]) if len(gaps) else len(ok))  # the first unbroken stretch of complete ticks
    if keep.stop - keep.start < MIN_TICKS_PER_RUN:
        got = keep.stop - keep.start
        raise RecordedRunError(f"{str(d / 'log.parquet')!r}: {got} complete ticks (allowed: >= {MIN_TICKS_PER_RUN})")
    t, q, qd, h, tau = t[keep], q[keep], qd[keep], h[keep], tau[keep]
    labels = np.full(len(t), DS.class_index(None, 0, num_arms))
    if fault is not None:
        labels[t >= fault[2] - 1e-9] = DS.class_index(fault[0], fault[1], num_arms)
    spec = DS.RunSpec(seed=0, duration=float(t[-1] + period), arms=num_arms, fault=fault, period=period)
    diverged = bool(record.summary.get("diverged", False))
    return DS.RunData(spec, t, q, qd, h, tau, labels, diverged, {"directory": str(d), "scenario": record.scenario})


def recorded_runs(directories) -> RecordedRuns:
    """The run directories as one training set: every run readable, all of one arm count and control
    period, at least MIN_FAULT_FREE_RUNS fault-free and MIN_FAULTY_RUNS faulty ones. Raises
    RecordedRunError naming the directory (or the shortfall)."""
    runs = [recorded_run(d) for d in directories]
    first = runs[0]
    for r in runs[1:]:
        if r.spec.arms != first.spec.arms or abs(r.spec.period - first.spec.period) > 1e-9:
            raise RecordedRunError(
                f"{r.summary['directory']!r}: {r.spec.arms} arms at {r.spec.period:g} s, but "
                f"{first.summary['directory']!r} has {first.spec.arms} arms at {first.spec.period:g} s (allowed: one of each)"
            )
    free = sum(r.spec.fault is None and not r.diverged for r in runs)
    faulty = sum(r.spec.fault is not None for r in runs)
    if free < MIN_FAULT_FREE_RUNS or faulty < MIN_FAULTY_RUNS:
        raise RecordedRunError(
            f"too little data: {free} fault-free and {faulty} faulty runs among {len(runs)} "
            f"(allowed: at least {MIN_FAULT_FREE_RUNS} fault-free and {MIN_FAULTY_RUNS} faulty)"
        )
    scenario = first.summary["scenario"]
    plant = scenario.plant
    if plant.arms != first.spec.arms:
        import dataclasses

        plant = dataclasses.replace(plant, arms=first.spec.arms)
    return RecordedRuns(runs, first.spec.arms, first.spec.period, plant)
