"""Seeded campaign of JPF/JVF runs and fault-free runs for the kinematic FDI.

    python -m coopft_drake.evaluation.sensor_campaign --faulty 240 --fault-free 200 --workers 2 --out out/sensor

Each run: a random feasible load plan (control.trajectory.random_plan) from the run's seed, a 3.5 s
simulation; faulty runs cycle through JPF/JVF x 6 joints x 4 modes, with magnitudes log-uniform in
[0.05, 0.5] (rad, rad/s, or per second for drift) and a random sign, and the onset uniform inside the
motion (30-60 % of the plan's duration: a frozen reading of a joint at rest is no fault at all).
"""

import argparse
import json
import os

import numpy as np

from coopft_drake.evaluation import counting
from coopft_drake.evaluation.common import failed_run_fields, run_records, write_results

MODES = ("bias", "frozen", "drift", "noise")


def run_spec(i: int, faulty: bool, base_seed: int) -> dict:
    """The scenario overrides of run i (pure function of i and the seed)."""
    from coopft_drake.control.trajectory import random_plan
    from coopft_drake.plant.cooperative import joint_limits
    from coopft_drake.scenario import PlantConfig

    seed = base_seed + (0 if faulty else 100000) + i
    rng = np.random.default_rng([seed, 4])
    cp = joint_limits(PlantConfig())
    plan = random_plan(rng, np.zeros(3), cp.geometry, cp.joint_lower, cp.joint_upper, duration_range=(2.0, 3.0))
    spec = {
        "seed": seed,
        "duration": 3.5,
        "trajectory": {"goal": [float(x) for x in plan.goal], "duration": float(plan.duration)},
        "faults": [],
    }
    if faulty:
        kind = ("JPF", "JVF")[i % 2]
        joint_index = (i // 2) % 6
        mode = MODES[(i // 12) % 4]
        magnitude = float(np.exp(rng.uniform(np.log(0.05), np.log(0.5))) * rng.choice([-1.0, 1.0]))
        onset = float(plan.duration * rng.uniform(0.3, 0.6))
        spec["faults"] = [
            {
                "kind": kind,
                "arm": joint_index // 3 + 1,
                "joint": joint_index % 3 + 1,
                "onset": round(onset, 4),
                "mode": mode,
                "magnitude": magnitude,
            }
        ]
    return spec


def run_one(args) -> dict:
    i, faulty, base_seed = args
    from coopft_drake.scenario import load_scenario
    from coopft_drake.simulation.reuse import process_cache
    from coopft_drake.simulation.run import simulate

    spec = run_spec(i, faulty, base_seed)
    s = load_scenario(overrides=[json.dumps(spec)])
    summary = simulate(s, progress=False, reuse=process_cache()).summary
    return {"index": i, "faulty": faulty, "spec": spec, **{k: summary[k] for k in _KEEP}}


_KEEP = (
    "completed",
    "diverged",
    "detections",
    "first_detection_delay",
    "isolated_correctly",
    "false_alarm",
    "final_load_error",
    "wall_time",
)


def counting_record(record: dict) -> dict:
    """A record of this campaign in the form :mod:`coopft_drake.evaluation.counting` counts."""
    return {**record, "fault": record["spec"]["faults"][0] if record["faulty"] else None}


def failed_record(job, message: str) -> dict:
    """The record of a run whose process died: completed false, no declarations (counts as not detected)."""
    i, faulty, base_seed = job
    return {"index": i, "faulty": faulty, "spec": run_spec(i, faulty, base_seed), **failed_run_fields(faulty, message)}


def table(records: list) -> dict:
    """Detection, isolation, false alarms and MTD (counted by :mod:`coopft_drake.evaluation.counting`, as
    Table 1 is), per kind and reading-fault mode."""
    recs = [counting_record(r) for r in records]
    faulty = [r for r in recs if r["fault"]]
    free = [r for r in recs if not r["fault"]]
    row = counting.rates(faulty, free)
    out = {
        "faulty_runs": row["faulty_runs"],
        "fault_free_runs": row["fault_free_runs"],
        "detection_rate": row["detection_rate"],
        "isolation_rate": row["isolation_rate"],
        "false_alarm_rate": row["false_alarm_rate"],
        "false_alarms_before_onset": row["declarations_before_onset"],
        "mtd": row["mtd"],
        "diverged": sum(bool(r.get("diverged")) for r in records),
        "failed_runs": sum(r.get("error") is not None for r in records),
        "by_kind_mode": {},
    }
    for kind in ("JPF", "JVF"):
        for mode in MODES:
            rs = [r for r in faulty if r["fault"]["kind"] == kind and r["fault"]["mode"] == mode]
            if rs:
                g = counting.rates(rs, [])
                out["by_kind_mode"][f"{kind}/{mode}"] = {
                    "runs": g["faulty_runs"],
                    "detected": g["detected"],
                    "isolated": g["isolated"],
                    "mtd": g["mtd"],
                }
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--faulty", type=int, default=240)
    ap.add_argument("--fault-free", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--out", default="out/sensor_campaign")
    args = ap.parse_args(argv)
    jobs = [(i, True, args.seed) for i in range(args.faulty)] + [(i, False, args.seed) for i in range(args.fault_free)]
    records, wall = run_records(run_one, jobs, args.workers, failed=failed_record)
    result = {"command": " ".join(["python -m coopft_drake.evaluation.sensor_campaign", *(argv or [])]), **table(records)}
    result["wall_time"] = wall
    write_results(args.out, records, result)


if __name__ == "__main__":
    main()
