"""Training and evaluation data for the neural FDI (paper §4.2, §6): run specs, per-tick records, labels.

A run is a scenario built from (seed, fault, load mass, model error): a random feasible rest-to-rest load
plan (control.trajectory.random_plan), encoder and wrist noise on, the neural detector off (it is what
the data trains). What is kept of a run is what the FDI sees at each control tick: the readings after
the kinematic FDI (q, q̇), the wrist wrenches h, the commanded torques tau, and the class label of the
tick (the class layout of :func:`class_index`). Simulating the runs is the job of the layer above
(coopft_drake.training.simulate_run, generate); this module holds what is computed from the records.
"""

import copy
import dataclasses
import json
from dataclasses import dataclass, field

import numpy as np

from coopft_drake.scenario import Scenario, load_scenario

ACTUATOR_KINDS = ("FSJF", "LJF")


def num_classes(num_arms: int) -> int:
    """FSJF per joint, LJF per joint, normal: 6m + 1 (13 for two arms, as in the paper)."""
    return 6 * num_arms + 1


def class_index(kind: str | None, index: int, num_arms: int) -> int:
    """0..3m-1: FSJF at stacked joint ``index``; 3m..6m-1: LJF; 6m: normal operation."""
    n = 3 * num_arms
    if kind is None:
        return 2 * n
    return (0 if kind == "FSJF" else n) + index


def class_name(k: int, num_arms: int) -> tuple:
    """(kind, arm, joint) of class k, or (None, None, None) for normal operation."""
    n = 3 * num_arms
    if k >= 2 * n:
        return None, None, None
    kind = "FSJF" if k < n else "LJF"
    idx = k % n
    return kind, idx // 3 + 1, idx % 3 + 1


@dataclass(frozen=True)
class RunSpec:
    """One data run. ``fault`` is (kind, stacked joint index, onset) or None."""

    seed: int
    duration: float = 4.0
    load_mass: float = 0.45
    model_error: float = 0.0
    arms: int = 2
    fault: tuple | None = None
    fault_mode: str = "bias"
    """JPF/JVF runs only: the sensor fault mode."""
    fault_magnitude: float = 0.2
    """JPF/JVF runs only: the sensor fault magnitude."""
    spread: float = 1.0
    """Scales the random plan's range: displacement up to spread x (4 cm, 4 cm, 0.2 rad), durations from
    3.5 s down to 2 s / spread. The MLP data uses a wider spread than the test runs, so the networks see
    every motion they will meet (an MLP extrapolates badly)."""

    period: float = 0.05
    """Control and sampling period [s] of the run (the MLPs predict one period ahead: a model serves only
    the period it was trained at)."""

    overrides: tuple = ()
    """Scenario YAML overrides applied after the run's own keys (e.g. ``plant: {profile: realistic}``)."""

    more_faults: tuple = ()
    """Further faults of the run after ``fault``, each (kind, stacked joint index, onset, mode, magnitude)
    (mode and magnitude serve JPF/JVF only)."""

    known_faults: tuple = ()
    """Joint faults present from t = 0 and known to the controller side (``fdi.known_joint_faults``), each
    (kind FSJF/LJF, stacked joint index): the run operates under the reconfigured law from the start."""

    def scenario(self, detector: str = "none") -> Scenario:
        """The run's scenario: a seeded random plan and, when the plant profile spreads start poses
        (``plant.start_spread``), a seeded random start pose with the arm bases where the nominal start
        puts them; then ``overrides``."""
        from coopft_drake.control.trajectory import random_plan
        from coopft_drake.kinematics.planar import UnreachablePoseError, cooperative_inverse_kinematics
        from coopft_drake.plant.cooperative import default_geometry, joint_limits

        base = {
            "seed": self.seed,
            "duration": self.duration,
            "plant": {"arms": self.arms, "load_mass": self.load_mass},
            "control": {"model_error": self.model_error, "period": self.period},
            "fdi": {
                "detector": detector,
                "known_joint_faults": [{"kind": k, "arm": i // 3 + 1, "joint": i % 3 + 1} for k, i in self.known_faults],
            },
        }
        probe_text = json.dumps({**base, "seed": 0, "duration": 1.0})
        probe, spread, own_values_kept = _probe(probe_text, self.overrides)
        rng = np.random.default_rng([self.seed, 5])
        cp = joint_limits(probe.plant)
        x_nominal = np.asarray(probe.plant.load_initial_pose, dtype=float)
        x0 = x_nominal
        if np.any(spread > 0):
            start_rng = np.random.default_rng([self.seed, 6])
            geometry = default_geometry(probe.plant)
            for _ in range(200):
                x0 = x_nominal + start_rng.uniform(-spread, spread)
                try:
                    q = cooperative_inverse_kinematics(x0, geometry, probe.plant.elbows or None)
                except UnreachablePoseError:
                    continue
                if np.all(q > cp.joint_lower + 0.2) and np.all(q < cp.joint_upper - 0.2):
                    break
            else:
                raise RuntimeError(f"run seed {self.seed}: no reachable start pose within +-{spread.tolist()}")
            base["plant"]["load_initial_pose"] = [float(v) for v in x0]
            base["plant"]["base_poses"] = [[float(v) for v in b] for b in geometry.bases]
        plan = random_plan(
            rng,
            x0,
            cp.geometry,
            cp.joint_lower,
            cp.joint_upper,
            max_displacement=tuple(self.spread * np.array([0.04, 0.04, 0.2])),
            duration_range=(2.0 / self.spread, 3.5),
        )
        spec = dict(base)
        spec["trajectory"] = {
            "goal": [float(g - s) for g, s in zip(plan.goal, x0, strict=True)],
            "duration": float(plan.duration),
        }
        faults = [] if self.fault is None else [(*self.fault, self.fault_mode, self.fault_magnitude)]
        faults += [(k, i, 0.0) for k, i in self.known_faults]
        if faults:
            spec["faults"] = [fault_entry(*f) for f in (*faults, *self.more_faults)]
        if own_values_kept:
            return _scenario_from_probe(probe, spec, json.loads(probe_text))
        return load_scenario(overrides=[json.dumps(spec), *self.overrides])


_PROBES: dict = {}

_PER_RUN_PATHS = ("seed", "duration", "trajectory", "faults", "plant.load_initial_pose", "plant.base_poses")
"""The keys of a run's scenario that differ between the runs sharing a probe (everything else the run
sets is in the probe's ``base``)."""


def _probe(base: str, overrides: tuple) -> tuple:
    """(scenario, start spread, whether ``overrides`` leave every key of _PER_RUN_PATHS alone) of a run's
    own keys ``base`` (seed and duration blanked: nothing read from the probe depends on them) and
    ``overrides``, loaded once per process for each distinct pair."""
    from coopft_drake.scenario import override_paths, profile_value

    key = (base, tuple(overrides))
    if key not in _PROBES:
        probe = load_scenario(overrides=[base, *overrides])
        touched = set().union(*(override_paths(text) for text in overrides))
        kept = not any(p in touched or any(t.startswith(p + ".") for t in touched) for p in _PER_RUN_PATHS)
        _PROBES[key] = (probe, np.asarray(profile_value(probe, "start_spread"), dtype=float), kept)
    return _PROBES[key]


def _scenario_from_probe(probe: Scenario, spec: dict, base: dict) -> Scenario:
    """What ``load_scenario(overrides=[json.dumps(spec), *overrides])`` gives when the overrides set none
    of _PER_RUN_PATHS: the probe (``base``, the run's keys the probe was loaded from, then the overrides)
    with the run's values of those keys written in, type-checked and validated the same way, without the
    YAML text round trip. ``spec``: the run's keys as RunSpec.scenario builds them; a key that is neither
    in ``base`` nor one of _PER_RUN_PATHS is an error (the probe would not hold it)."""
    from coopft_drake.scenario import FaultConfig, check_document

    top = [p for p in _PER_RUN_PATHS if "." not in p]
    nested = [tuple(p.split(".")) for p in _PER_RUN_PATHS if "." in p]
    for key, value in spec.items():  # every other key must be the probe's, or this copy would drop it
        if key in top:
            continue
        items = value.items() if isinstance(value, dict) else [(None, value)]
        for sub, v in items:
            if (key, sub) not in nested and v != (base.get(key) if sub is None else base.get(key, {}).get(sub)):
                name = key if sub is None else f"{key}.{sub}"
                raise ValueError(f"run key {name!r} is neither the probe's nor a per-run key ({', '.join(_PER_RUN_PATHS)})")
    own = {k: spec[k] for k in top if k in spec}
    plant = {sub: spec["plant"][sub] for outer, sub in nested if outer == "plant" and sub in spec["plant"]}
    check_document({**own, "plant": plant}, Scenario)
    s = copy.deepcopy(probe)  # the probe serves every run of its kind
    s.seed, s.duration = int(own["seed"]), float(own["duration"])
    s.trajectory = dataclasses.replace(s.trajectory, **own["trajectory"])
    s.faults = [FaultConfig(**f) for f in own.get("faults", [])]
    if plant:
        s.plant = dataclasses.replace(s.plant, **plant)
    s.validate()
    return s


def fault_entry(kind: str, idx: int, onset: float, mode: str = "bias", magnitude: float = 0.2) -> dict:
    """The scenario's ``faults`` entry of one fault (arm and joint 1-based from the stacked index)."""
    f = {"kind": kind, "arm": idx // 3 + 1, "joint": idx % 3 + 1, "onset": float(onset)}
    if kind in ("JPF", "JVF"):
        f.update(mode=mode, magnitude=float(magnitude))
    return f


@dataclass
class RunData:
    """Per-tick signals of one run (arrays of shape (N, 3m)) and labels (N,)."""

    spec: RunSpec
    time: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    h: np.ndarray
    tau: np.ndarray
    labels: np.ndarray
    diverged: bool = False
    summary: dict = field(default_factory=dict)


LOGGED_SIGNALS = ("joint_position_corrected", "joint_velocity_corrected", "wrist_wrench_measured", "joint_torque_commanded")
"""The simulation log entries a run keeps (q, q̇, h, tau as the FDI sees them)."""


def run_data(spec: RunSpec, log: dict, diverged: bool) -> RunData:
    """A run's record from its simulation ``log``: the ticks every kept signal has, each labelled
    normal before the fault's onset and with the fault's class from the onset on."""
    n_ticks = min(len(log[k]) for k in LOGGED_SIGNALS)
    t = log["time"][:n_ticks]
    labels = np.full(n_ticks, class_index(None, 0, spec.arms))
    if spec.fault is not None:
        kind, idx, onset = spec.fault
        labels[t >= onset - 1e-9] = class_index(kind, idx, spec.arms)
    return RunData(
        spec=spec,
        time=t,
        q=log["joint_position_corrected"][:n_ticks],
        qd=log["joint_velocity_corrected"][:n_ticks],
        h=log["wrist_wrench_measured"][:n_ticks],
        tau=log["joint_torque_commanded"][:n_ticks],
        labels=labels,
        diverged=bool(diverged),
    )


def arm_patterns(run: RunData, arm: int, ok=None) -> tuple:
    """Eq 10 patterns of one arm of one run: X = [q_i, q̇_i, h_i, tau_i] at tick k, Y = q̇_i at tick k + 1,
    for the k where ``ok`` (N - 1,) holds (all by default)."""
    sl = slice(3 * arm, 3 * arm + 3)
    X = np.hstack([run.q[:-1, sl], run.qd[:-1, sl], run.h[:-1, sl], run.tau[:-1, sl]])
    Y = run.qd[1:, sl]
    return (X, Y) if ok is None else (X[ok], Y[ok])


def stack_patterns(pairs) -> tuple:
    """(X, Y) of (X, Y) pattern pairs stacked (empty: (0, 12) and (0, 3))."""
    pairs = list(pairs)
    if not pairs:
        return np.zeros((0, 12)), np.zeros((0, 3))
    return np.vstack([x for x, _ in pairs]), np.vstack([y for _, y in pairs])


def mlp_patterns(runs, arm: int):
    """Eq 10 patterns of one arm (:func:`arm_patterns`) over ``runs``.

    Only fault-free ticks of the arm are used: both k and k + 1 labelled normal, or every tick of a run
    whose only faults are known ones of other arms (the arm then works under a reconfigured law)."""
    pairs = []
    for r in runs:
        normal = r.labels == class_index(None, 0, r.spec.arms)
        if r.spec.known_faults and r.spec.fault is None and all(i // 3 != arm for _, i in r.spec.known_faults):
            normal = np.ones_like(normal, dtype=bool)
        elif r.spec.known_faults:
            normal = np.zeros_like(normal, dtype=bool)
        pairs.append(arm_patterns(r, arm, normal[:-1] & normal[1:]))
    return stack_patterns(pairs)


MODE_SETTLE_TICKS = 8
"""Ticks after a switch that the mode data leaves out: the brakes release at the switch, and the
detector holds its decision for coopft_drake.fdi.neural.BRAKE_SETTLE_TICKS (7) ticks after a braked one,
so it judges the mode from the eighth tick on."""


def reconfiguration_window(spec: RunSpec, summary: dict) -> tuple | None:
    """(from, until) [s] of a run's operation under the reconfigured law of its own fault: from its first
    ``passive`` / ``locked`` transition, for the injected kind and joint, until the next ``brake`` or
    ``stopped`` (None: the end of the run); None when the run never switched, or switched for another
    joint (the samples after it are not of the fault's mode)."""
    if spec.fault is None:
        return None
    kind, idx, _ = spec.fault
    name = f"{kind} arm {idx // 3 + 1} joint {idx % 3 + 1}"
    events = list(summary.get("reconfigurations", ()))
    for k, e in enumerate(events):
        if e.get("event") in ("passive", "locked"):
            if e.get("fault") != name:
                return None
            later = [float(x["time"]) for x in events[k + 1 :] if x.get("event") in ("brake", "stopped")]
            return float(e["time"]), (later[0] if later else None)
    return None


def mode_patterns(runs, kind: str, index: int, arm: int):
    """Eq 10 patterns (:func:`arm_patterns`) of ``arm`` while another arm works with the fault (``kind``,
    stacked joint ``index``) declared: the ticks the detector judges under the fault's law in the runs with
    that fault (``summary["reconfigured_at"]`` / ``["reconfigured_until"]``, :func:`reconfiguration_window`;
    the first MODE_SETTLE_TICKS after the switch left out, tick k + 1 before the next brake or stop), and
    every tick of the runs where it is a known fault from the start."""
    pairs = []
    for r in runs:
        if r.diverged:
            continue
        if r.spec.fault is not None and (r.spec.fault[0], r.spec.fault[1]) == (kind, index) and not r.spec.known_faults:
            switched, until = r.summary.get("reconfigured_at"), r.summary.get("reconfigured_until")
            if switched is None:
                continue
            t = r.time
            ok = t[:-1] > switched + (MODE_SETTLE_TICKS - 0.5) * r.spec.period
            if until is not None:
                ok &= t[1:] < until - 1e-9
            pairs.append(arm_patterns(r, arm, ok))
        elif r.spec.fault is None and r.spec.known_faults == ((kind, index),):
            pairs.append(arm_patterns(r, arm))
    return stack_patterns(pairs)


def pre_onset_patterns(runs, arm: int):
    """Eq 10 patterns of ``arm`` before each run's fault (tick k + 1 before the onset; runs without a
    fault: every tick): fault-free operation in the same runs as a mode's data."""
    pairs = []
    for r in runs:
        if r.diverged:
            continue
        onset = r.spec.fault[2] if r.spec.fault is not None else np.inf
        pairs.append(arm_patterns(r, arm, r.time[1:] < onset - 1e-9))
    return stack_patterns(pairs)


def residual_features(run: RunData, mlps, zeta_threshold: float, leak: float = 0.0):
    """Per tick k >= 1: residual r = q̇_k - MLP(tick k - 1) (eq 12), accumulated with ``leak`` (see
    coopft_drake.fdi.neural.accumulate_residual; 0 = the paper's raw residual) and zeta_k = |q̇_k| < delta.

    Returns (R (N-1, 3m), Z (N-1, 3m), labels (N-1,), times (N-1,))."""
    from coopft_drake.fdi.neural import accumulate_residual

    m = run.spec.arms
    R = np.zeros((len(run.time) - 1, 3 * m))
    for i in range(m):
        sl = slice(3 * i, 3 * i + 3)
        X = arm_patterns(run, i)[0]
        R[:, sl] = run.qd[1:, sl] - mlps[i].predict(X)
    if leak:
        acc = np.zeros(3 * m)
        for k in range(len(R)):
            acc = accumulate_residual(R[k], acc, leak)
            R[k] = acc
    Z = (np.abs(run.qd[1:]) < zeta_threshold).astype(float)
    return R, Z, run.labels[1:], run.time[1:]


def save_runs(path, runs) -> None:
    """All runs in one npz (training can be repeated without re-simulating), with each run's spec
    (overrides included; a file that does not record them loads with none)."""
    arrays = {}
    meta = []
    for k, r in enumerate(runs):
        for name in ("time", "q", "qd", "h", "tau", "labels"):
            arrays[f"r{k}_{name}"] = getattr(r, name)
        s = r.spec
        meta.append(
            {
                "seed": s.seed,
                "duration": s.duration,
                "load_mass": s.load_mass,
                "model_error": s.model_error,
                "arms": s.arms,
                "fault": list(s.fault) if s.fault else None,
                "period": s.period,
                "spread": s.spread,
                "overrides": list(s.overrides),
                "known_faults": [list(f) for f in s.known_faults],
                "diverged": r.diverged,
                "reconfigured_at": r.summary.get("reconfigured_at"),
                "reconfigured_until": r.summary.get("reconfigured_until"),
            }
        )
    np.savez_compressed(path, meta=json.dumps(meta), **arrays)


def load_runs(path) -> list:
    with np.load(path, allow_pickle=False) as d:
        meta = json.loads(str(d["meta"]))
        runs = []
        for k, mt in enumerate(meta):
            fault = tuple(mt["fault"]) if mt["fault"] else None
            spec = RunSpec(
                mt["seed"],
                mt["duration"],
                mt["load_mass"],
                mt["model_error"],
                mt["arms"],
                (fault[0], int(fault[1]), float(fault[2])) if fault else None,
                spread=mt.get("spread", 1.0),
                period=mt.get("period", 0.05),
                overrides=tuple(mt.get("overrides", ())),
                known_faults=tuple((str(k), int(i)) for k, i in mt.get("known_faults", ())),
            )
            runs.append(
                RunData(
                    spec,
                    *(d[f"r{k}_{n}"] for n in ("time", "q", "qd", "h", "tau", "labels")),
                    diverged=mt["diverged"],
                    summary={"reconfigured_at": mt.get("reconfigured_at"), "reconfigured_until": mt.get("reconfigured_until")},
                )
            )
    return runs


def balanced_choice(values, round_index: int, joint_index: int):
    """values[(round + joint) % len(values)]: within a round the joints alternate, and each joint's class
    goes through every value over consecutive rounds (a run counter stepping through the joints would tie
    a value to a joint: with two values, joints 1, 3, 5 would always get the first)."""
    return values[(int(round_index) + int(joint_index)) % len(values)]


def fault_specs(
    base_seed: int,
    per_class: int,
    fault_free: int,
    *,
    arms: int = 2,
    load_mass: float = 0.45,
    duration: float = 3.0,
    model_errors=(-0.1, 0.1),
) -> list:
    """FSJF and LJF at every joint, ``per_class`` runs each, plus ``fault_free`` runs. Seeds are
    base_seed + run number; onsets uniform in [0.5, 1.5] s; the model error cycles through
    ``model_errors`` by :func:`balanced_choice`, so every class gets each value equally often."""
    specs = []
    k = 0
    rng = np.random.default_rng([base_seed, 6])
    for rnd in range(per_class):
        for kind in ACTUATOR_KINDS:
            for idx in range(3 * arms):
                onset = round(float(rng.uniform(0.5, 1.5)), 3)
                error = balanced_choice(model_errors, rnd, idx)
                specs.append(RunSpec(base_seed + k, duration, load_mass, error, arms, (kind, idx, onset)))
                k += 1
    for _ in range(fault_free):
        specs.append(RunSpec(base_seed + k, duration, load_mass, model_errors[k % len(model_errors)], arms, None))
        k += 1
    return specs
