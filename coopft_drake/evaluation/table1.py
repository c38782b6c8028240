"""The Table 1 campaign behind `coopft evaluate` (paper §6, SPEC §5 counting rules).

Sets as in the paper: set 1 has its own random trajectories and the 0.45 kg load; sets 2 and 3 share
their trajectories (the same seeds), with 0.025 kg and 0.45 kg. Protocol ``paper``: FSJF and LJF at each of
the 6 joints, ``runs_per_class`` runs each, plus ``fault_free`` runs; protocol ``all``: the four kinds.
Every run is a full simulation of the default diagram (neural and kinematic FDI, supervisor) with
onsets in [0.5, 1.5] s, model error +-10 %, noise on; sensor faults cycle bias, frozen, drift, noise with
magnitudes log-uniform in [0.05, 0.5] and a random sign. Seeds are disjoint from the training seeds
(base 20 000 000 + 1 000 000 x trajectory group + 10 000 x ``seed``).

This first version runs on local processes and writes all records at the end; resumable and distributed
execution are issue 7's.
"""

import json
import time
from pathlib import Path

import numpy as np

from coopft_drake.evaluation.actuator_campaign import table as run_table
from coopft_drake.evaluation.common import run_records
from coopft_drake.fdi import dataset as DS

PAPER_TABLE1 = {
    1: {"detection": 0.9361, "isolation": 0.7222, "false_alarm": 0.0667, "mtd": 0.469},
    2: {"detection": 0.9250, "isolation": 0.6861, "false_alarm": 0.0, "mtd": 0.419},
    3: {"detection": 0.9028, "isolation": 0.7444, "false_alarm": 0.0, "mtd": 0.458},
}
SETS = {1: (1, 0.45), 2: (2, 0.025), 3: (2, 0.45)}  # set -> (trajectory group, load mass)
SENSOR_MODES = ("bias", "frozen", "drift", "noise")


def set_specs(set_id: int, protocol: str, runs_per_class: int, fault_free: int, seed: int) -> list:
    group, load = SETS[set_id]
    base = 20_000_000 + 1_000_000 * group + 10_000 * seed
    kinds = ("FSJF", "LJF") if protocol == "paper" else ("FSJF", "LJF", "JPF", "JVF")
    rng = np.random.default_rng([base, 7])
    specs, k = [], 0
    for _ in range(runs_per_class):
        for kind in kinds:
            for idx in range(6):
                onset = round(float(rng.uniform(0.5, 1.5)), 3)
                mode = SENSOR_MODES[k % 4]
                mag = float(np.exp(rng.uniform(np.log(0.05), np.log(0.5))) * rng.choice([-1.0, 1.0]))
                specs.append(
                    DS.RunSpec(
                        base + k, 3.0, load, (-0.1, 0.1)[k % 2], 2, (kind, idx, onset), fault_mode=mode, fault_magnitude=mag
                    )
                )
                k += 1
    for _ in range(fault_free):
        specs.append(DS.RunSpec(base + k, 3.0, load, (-0.1, 0.1)[k % 2], 2, None))
        k += 1
    return specs


def run_one(spec) -> dict:
    from coopft_drake.simulation.run import simulate

    try:
        s = simulate(spec.scenario(detector="auto"), progress=False).summary
    except Exception as e:  # a failed run is recorded, not fatal
        return {
            "seed": spec.seed,
            "fault": list(spec.fault) if spec.fault else None,
            "error": f"{type(e).__name__}: {e}",
            "completed": False,
            "diverged": False,
            "detections": [],
            "first_detection_delay": None,
            "isolated_correctly": False if spec.fault else None,
            "false_alarm": False,
            "wall_time": 0.0,
        }
    keep = ("completed", "diverged", "detections", "first_detection_delay", "isolated_correctly", "false_alarm", "wall_time")
    return {"seed": spec.seed, "fault": list(spec.fault) if spec.fault else None, **{k: s[k] for k in keep}}


def evaluate(out_dir, *, sets=(1, 2, 3), protocol="paper", runs_per_class=30, fault_free=15, seed=0, workers=2) -> dict:
    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    result = {"protocol": protocol, "sets": [], "seed": seed}
    for set_id in sets:
        specs = set_specs(set_id, protocol, runs_per_class, fault_free, seed)
        records, wall = run_records(run_one, specs, workers)
        (out / f"set{set_id}_runs.json").write_text(json.dumps(records, indent=1))
        t = run_table(records)
        kinds = sorted({r["fault"][0] for r in records if r["fault"]})
        by_kind = {}
        for kind in kinds:
            rs = [r for r in records if r["fault"] and r["fault"][0] == kind]
            det = [r for r in rs if r["first_detection_delay"] is not None]
            by_kind[kind] = {
                "runs": len(rs),
                "detection_rate": len(det) / len(rs),
                "isolation_rate": sum(bool(r["isolated_correctly"]) for r in rs) / len(rs),
                "mtd": float(np.mean([r["first_detection_delay"] for r in det])) if det else None,
            }
        result["sets"].append(
            {
                "set": set_id,
                "load_mass": SETS[set_id][1],
                "faulty_runs": t["faulty_runs"],
                "fault_free_runs": t["fault_free_runs"],
                "detection_rate": t["detection_rate"],
                "isolation_rate": t["isolation_rate"],
                "false_alarm_rate": t["false_alarm_rate"],
                "mtd": t["mtd"],
                "by_kind": by_kind,
                "confusion_kind": t["confusion_kind"],
                "failed_runs": sum("error" in r for r in records),
                "wall_time": wall,
            }
        )
    result["wall_time"] = time.perf_counter() - t0
    (out / "table.json").write_text(json.dumps(result, indent=2) + "\n")
    (out / "table.md").write_text(table_md(result))
    return result


def table_md(result: dict) -> str:
    def pct(x):
        return "–" if x is None else f"{100 * x:.1f} %"

    head = "| set | load | runs | detected (ours / paper) | isolated (ours / paper) | false alarms (ours / paper) | MTD |"
    lines = [f"# Table 1, protocol `{result['protocol']}` (ours / the paper's)", "", head, "|---|---|---|---|---|---|---|"]
    for s in result["sets"]:
        p = PAPER_TABLE1[s["set"]]
        mtd = "–" if s["mtd"] is None else f"{s['mtd']:.3f} s"
        runs = f"{s['faulty_runs']} + {s['fault_free_runs']}"
        det = f"{pct(s['detection_rate'])} / {pct(p['detection'])}"
        iso = f"{pct(s['isolation_rate'])} / {pct(p['isolation'])}"
        fa = f"{pct(s['false_alarm_rate'])} / {pct(p['false_alarm'])}"
        lines.append(f"| {s['set']} | {s['load_mass']} kg | {runs} | {det} | {iso} | {fa} | {mtd} / {p['mtd']} s |")
    lines += ["", "Per kind:", "", "| set | kind | runs | detected | isolated | MTD |", "|---|---|---|---|---|---|"]
    for s in result["sets"]:
        for kind, k in s["by_kind"].items():
            mtd = "–" if k["mtd"] is None else f"{k['mtd']:.3f} s"
            lines.append(
                f"| {s['set']} | {kind} | {k['runs']} | {pct(k['detection_rate'])} | {pct(k['isolation_rate'])} | {mtd} |"
            )
    return "\n".join(lines) + "\n"
