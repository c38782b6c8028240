"""Diagram reuse across runs: per-run cost of Table 1 runs built fresh vs on a reused diagram, interleaved
in one process (docs/benchmarks.md, "Diagram reuse across runs").

For each run of a small Table 1 campaign (set 1, validation split, 2 runs per class + 3 fault-free =
27 runs of 3 s): A = the scenario built as before (a cooperative plant for the joint limits, the run's
YAML loaded twice) and a fresh diagram; B = ``RunSpec.scenario()`` and ``simulate(reuse=cache)``. A and B
alternate run by run; the summaries of A and B must be equal (wall time and realtime rate aside).

    .venv/bin/python benchmarks/bench_reuse.py [ideal|realistic] [rounds]
"""

import json
import sys
import time

import numpy as np
from pydrake.systems.framework import DiagramBuilder

import coopft_drake.simulation.run as R
from coopft_drake.control.trajectory import random_plan
from coopft_drake.evaluation import table1_specs as T
from coopft_drake.fdi.dataset import fault_entry
from coopft_drake.kinematics.planar import UnreachablePoseError, cooperative_inverse_kinematics
from coopft_drake.plant.cooperative import add_cooperative_plant, default_geometry
from coopft_drake.scenario import load_scenario, profile_value
from coopft_drake.simulation.reuse import DiagramCache


def scenario_before(self, detector: str = "none"):
    """RunSpec.scenario as it was before the joint limits and the probe were cached (same result)."""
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
    probe = load_scenario(overrides=[json.dumps(base), *self.overrides])
    spread = np.asarray(profile_value(probe, "start_spread"), dtype=float)
    rng = np.random.default_rng([self.seed, 5])
    cp = add_cooperative_plant(DiagramBuilder(), probe.plant)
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
    spec["trajectory"] = {"goal": [float(g - s) for g, s in zip(plan.goal, x0, strict=True)], "duration": float(plan.duration)}
    faults = [] if self.fault is None else [(*self.fault, self.fault_mode, self.fault_magnitude)]
    faults += [(k, i, 0.0) for k, i in self.known_faults]
    if faults:
        spec["faults"] = [fault_entry(*f) for f in (*faults, *self.more_faults)]
    return load_scenario(overrides=[json.dumps(spec), *self.overrides])


def main():
    profile = sys.argv[1] if len(sys.argv) > 1 else "ideal"
    rounds = int(sys.argv[2]) if len(sys.argv) > 2 else 2
    runs = T.campaign_runs([1], "paper", 2, 3, 0, 3.0, split="validation", overrides=T.run_overrides(profile))
    advance = R._advance_with_progress
    sim_time = [0.0]

    def timed_advance(*a, **k):
        t = time.perf_counter()
        advance(*a, **k)
        sim_time[0] += time.perf_counter() - t

    R._advance_with_progress = timed_advance
    cache = DiagramCache()
    for r in runs[:2]:  # warm-up: imports, model files, the first diagrams
        R.simulate(scenario_before(r.spec, "auto"), progress=False)
        R.simulate(r.spec.scenario(detector="auto"), progress=False, reuse=cache)
    cost = {name: {"scenario": 0.0, "simulate": 0.0, "advance": 0.0} for name in ("fresh", "reused")}
    n, equal = 0, True
    for _ in range(rounds):
        for r in runs:
            out = {}
            for name in ("fresh", "reused") if n % 2 == 0 else ("reused", "fresh"):
                t0 = time.perf_counter()
                s = scenario_before(r.spec, "auto") if name == "fresh" else r.spec.scenario(detector="auto")
                t1 = time.perf_counter()
                sim_time[0] = 0.0
                summary = dict(R.simulate(s, progress=False, reuse=cache if name == "reused" else None).summary)
                t2 = time.perf_counter()
                c = cost[name]
                c["scenario"] += t1 - t0
                c["simulate"] += t2 - t1
                c["advance"] += sim_time[0]
                for k in ("wall_time", "realtime_rate"):
                    summary.pop(k, None)
                out[name] = summary
            if out["fresh"] != out["reused"]:
                equal = False
                diff = sorted(k for k in out["fresh"] if out["fresh"][k] != out["reused"].get(k))
                print(f"  {r.key}: the summaries differ in {diff}")
            n += 1
    print(f"{profile}: {n} runs of 3 s each way, interleaved; the cache built {cache.builds} diagrams, reused {cache.hits}")
    for name, c in cost.items():
        rest = c["simulate"] - c["advance"]
        total = c["scenario"] + c["simulate"]
        print(
            f"  {name:7s} per run: scenario {1e3 * c['scenario'] / n:6.1f} ms, diagram + context + summary "
            f"{1e3 * rest / n:6.1f} ms, simulation {1e3 * c['advance'] / n:6.1f} ms, total {1e3 * total / n:6.1f} ms"
        )
    print("  summaries equal:", equal)
    return 0 if equal else 1


if __name__ == "__main__":
    sys.exit(main())
