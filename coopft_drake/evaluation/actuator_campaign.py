"""Held-out FSJF/LJF campaign for the neural FDI.

    python -m coopft_drake.evaluation.actuator_campaign --per-class 30 --fault-free 15 --load-mass 0.45 --out out/neural

FSJF and LJF at each of the 6 joints, ``per_class`` runs each, plus ``fault_free`` runs; the same recipe
as the training data (coopft_drake.fdi.dataset.fault_specs) with seeds disjoint from any training seed
(9 000 000 + run number), onsets uniform in [0.5, 1.5] s, model error alternating -10 % / +10 %, encoder
and wrist noise on. Every run is a full simulation of the diagram with the neural FDI in it.
"""

import argparse
import os

import numpy as np

from coopft_drake.evaluation import counting
from coopft_drake.evaluation.common import failed_run_fields, run_records, write_results
from coopft_drake.fdi import dataset as DS

HELD_OUT_SEED = 9_000_000


def run_one(args) -> dict:
    spec, model, consecutive, detector, reconfiguration, overrides = args
    from coopft_drake.scenario import dump_scenario, load_scenario
    from coopft_drake.simulation.reuse import process_cache
    from coopft_drake.simulation.run import simulate

    s = spec.scenario(detector=detector)
    if overrides:
        s = load_scenario(overrides=[dump_scenario(s), *overrides])
    s.reconfiguration = reconfiguration
    s.fdi.model = model
    s.fdi.consecutive = consecutive
    summary = simulate(s, progress=False, reuse=process_cache()).summary
    keep = (
        "completed",
        "diverged",
        "detections",
        "first_detection_delay",
        "isolated_correctly",
        "false_alarm",
        "wall_time",
        "final_load_error",
        "max_squeeze_force",
        "reconfigurations",
        "max_stray",
    )
    return {"seed": spec.seed, "fault": list(spec.fault) if spec.fault else None, **{k: summary[k] for k in keep}}


def final_errors(records: list) -> dict:
    """Where the load ended: share within 5 mm / 0.02 rad of the goal, the worst errors, the squeeze peak."""
    faulty = [r for r in records if r["fault"]]
    if not faulty:
        return {}
    pos = np.array([r["final_load_error"]["position"] for r in faulty])
    rot = np.array([r["final_load_error"]["orientation"] for r in faulty])
    return {
        "at_goal_rate": float(np.mean((pos < 5e-3) & (rot < 0.02))),
        "final_position_error_median": float(np.median(pos)),
        "final_position_error_max": float(pos.max()),
        "final_orientation_error_max": float(rot.max()),
        "max_squeeze_force": float(max(r["max_squeeze_force"] for r in faulty)),
        **_stray_stats(faulty),
    }


def _stray_stats(faulty: list) -> dict:
    """Median and largest max_stray (onset to reconfiguration) over the runs that have one."""
    st = [r["max_stray"] for r in faulty if r.get("max_stray")]
    if not st:
        return {}
    pos, rot = np.array([s["position"] for s in st]), np.array([s["orientation"] for s in st])
    return {
        "max_stray_position_median": float(np.median(pos)),
        "max_stray_position_max": float(pos.max()),
        "max_stray_orientation_median": float(np.median(rot)),
        "max_stray_orientation_max": float(rot.max()),
    }


def counting_record(record: dict) -> dict:
    """A record of this campaign in the form :mod:`coopft_drake.evaluation.counting` counts (the fault as
    {kind, arm, joint, onset}, 1-based)."""
    f = record["fault"]
    fault = None if not f else {"kind": f[0], "arm": int(f[1]) // 3 + 1, "joint": int(f[1]) % 3 + 1, "onset": float(f[2])}
    return {**record, "fault": fault}


def failed_record(job, message: str) -> dict:
    """The record of a run whose process died: completed false, no declarations (counts as not detected)."""
    spec = job[0]
    return {
        "seed": spec.seed,
        "fault": list(spec.fault) if spec.fault else None,
        **failed_run_fields(bool(spec.fault), message),
    }


def table(records: list) -> dict:
    """Detection, isolation, false alarms and MTD (counted by :mod:`coopft_drake.evaluation.counting`, as
    Table 1 is), the confusion of kinds and per-kind counts."""
    recs = [counting_record(r) for r in records]
    faulty = [r for r in recs if r["fault"]]
    free = [r for r in recs if not r["fault"]]
    row = counting.rates(faulty, free)
    confusion = {
        f"{injected}->{declared}": n
        for injected, row_ in counting.confusion(recs).items()
        for declared, n in row_.items()
        if declared != counting.NOT_DETECTED and n
    }
    by_kind = {}
    for kind in DS.ACTUATOR_KINDS:
        g = counting.rates([r for r in faulty if r["fault"]["kind"] == kind], [])
        by_kind[kind] = {"runs": g["faulty_runs"], "detected": g["detected"], "isolated": g["isolated"], "mtd": g["mtd"]}
    return {
        "faulty_runs": row["faulty_runs"],
        "fault_free_runs": row["fault_free_runs"],
        "detection_rate": row["detection_rate"],
        "isolation_rate": row["isolation_rate"],
        "false_alarm_rate": row["false_alarm_rate"],
        "declarations_before_onset": row["declarations_before_onset"],
        "mtd": row["mtd"],
        "diverged": sum(bool(r.get("diverged")) for r in records),
        "failed_runs": sum(r.get("error") is not None for r in records),
        "confusion_kind": confusion,
        "by_kind": by_kind,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-class", type=int, default=30)
    ap.add_argument("--fault-free", type=int, default=15)
    ap.add_argument("--load-mass", type=float, default=0.45)
    ap.add_argument("--arms", type=int, default=2, help="arms holding the load (default 2; needs a model for that count)")
    ap.add_argument("--model", default=None, help="model file (default: the shipped one)")
    ap.add_argument("--detector", default="mlp_rbfn", choices=("mlp_rbfn", "momentum"))
    ap.add_argument("--kinds", default="FSJF,LJF", help="fault kinds to run (default FSJF,LJF)")
    ap.add_argument("--duration", type=float, default=3.0, help="run length [s] (default 3)")
    ap.add_argument("--reconfiguration", default="auto", choices=("auto", "brake", "current_velocity", "none"))
    ap.add_argument("--consecutive", type=int, default=4, help="the fault criterion's d (default 4, the paper's)")
    ap.add_argument("--set", action="append", default=[], help="scenario override YAML applied to every run (repeatable)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--out", default="out/neural_campaign")
    args = ap.parse_args(argv)
    kinds = tuple(k for k in args.kinds.split(",") if k)
    if args.arms < 2:
        ap.error(f"--arms must be >= 2, got {args.arms}")
    specs = DS.fault_specs(
        HELD_OUT_SEED, args.per_class, args.fault_free, arms=args.arms, load_mass=args.load_mass, duration=args.duration
    )
    specs = [s for s in specs if s.fault is None or s.fault[0] in kinds]
    records, wall = run_records(
        run_one,
        [(s, args.model, args.consecutive, args.detector, args.reconfiguration, args.set) for s in specs],
        args.workers,
        failed=failed_record,
    )
    result = {
        "command": "python -m coopft_drake.evaluation.actuator_campaign " + " ".join(argv or []),
        "load_mass": args.load_mass,
        "arms": args.arms,
        "consecutive": args.consecutive,
        "detector": args.detector,
        "reconfiguration": args.reconfiguration,
        "duration": args.duration,
        **final_errors(records),
        **table(records),
        "wall_time": wall,
    }
    write_results(args.out, records, result)


if __name__ == "__main__":
    main()
