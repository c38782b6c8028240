"""How observable each campaign fault was: the motion its joint would have made without the fault.

For every FSJF or LJF run of a finished campaign (set 1), the run is simulated again without its fault,
and the peak-to-peak true angle of the faulty joint over [onset, onset + WINDOW] is binned against
whether the campaign detected and isolated the fault. A locked joint that the plan would barely have
moved changes nothing the sensors can see. Run:
``.venv/bin/python -m coopft_drake.evaluation.fault_motion DIR LJF`` (DIR: a `coopft evaluate` output).
"""

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from coopft_drake.evaluation import table1 as T
from coopft_drake.evaluation.counting import first_after_onset, is_isolated

WINDOW = 1.0
"""[s] after the onset over which the joint's fault-free motion is measured."""
BINS = (0.0, 0.005, 0.02, 0.05, float("inf"))
"""[rad] bin edges of that motion."""


def fault_motion(campaign_dir, kind: str, set_id: int = 1) -> list:
    """[(detected, isolated, motion rad)] for the ``kind`` runs of set ``set_id`` of a campaign."""
    from coopft_drake.simulation.run import simulate

    d = Path(campaign_dir)
    p = json.loads((d / "campaign.json").read_text())
    overrides = tuple(p.get("overrides") or ())
    runs = T.campaign_runs(
        [set_id],
        p["protocol"],
        p["runs_per_class"],
        p["fault_free"],
        p["seed"],
        p["duration"],
        split=p["split"],
        overrides=T.run_overrides(p["profile"], p["method"], None, overrides),
    )
    rows = []
    for job in runs:
        if job.spec.fault is None or job.spec.fault[0] != kind:
            continue
        record = json.loads((d / "runs" / f"set{job.set_id}" / f"run{job.run:04d}.json").read_text())["record"]
        scenario = job.spec.scenario(detector="none")
        onset, idx = scenario.faults[0].onset, job.spec.fault[1]
        log = simulate(dataclasses.replace(scenario, faults=[]), progress=False).log
        t, q = log["true_time"], log["q_true"][:, idx]
        sel = (t >= onset) & (t <= onset + WINDOW)
        rows.append((first_after_onset(record) is not None, is_isolated(record), float(np.ptp(q[sel]))))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("campaign_dir")
    ap.add_argument("kind", choices=("FSJF", "LJF"))
    args = ap.parse_args(argv)
    rows = np.array(fault_motion(args.campaign_dir, args.kind), dtype=float).reshape(-1, 3)
    print(f"{args.kind}: {len(rows)} runs of set 1")
    for lo, hi in zip(BINS[:-1], BINS[1:], strict=True):
        m = (rows[:, 2] >= lo) & (rows[:, 2] < hi)
        if m.any():
            print(
                f"  fault-free motion over {WINDOW:g} s after the onset in [{lo:g}, {hi:g}) rad: {int(m.sum())} runs, "
                f"detected {rows[m, 0].mean():.2f}, isolated {rows[m, 1].mean():.2f}"
            )


if __name__ == "__main__":
    main()
