"""Where a campaign run's time goes: the phases of ``table1.run_one`` on one process, per run.

    .venv/bin/python benchmarks/bench_run_phases.py [--runs-per-class N] [--profile ideal|realistic] [--clock wall|cpu]

The runs are those of `coopft evaluate` on set 1 of the validation split (``--runs-per-class`` runs per
FSJF/LJF class and as many fault-free ones, 3 s each), on reused diagrams as a campaign worker runs them,
after one warm-up run. Each phase is timed by wrapping the function that does it: the run's scenario
(``RunSpec.scenario``: the random plan and the YAML), the simulation (the tick loop, the divergence check
inside it, which is also given alone), the logs (``collect_log``) and the summary (``make_summary``); the
rest of the run (the Simulator, the run's values into the Context, Initialize, the record) is what is
left of the whole. Wall time (``--clock wall``, the default: the machine should be otherwise idle) or the
process's CPU time (``--clock cpu``, ``time.process_time``: what to compare on a shared machine), one
process. The script works on any checkout of the package (run it with ``PYTHONPATH=CHECKOUT``), so two
checkouts can be compared in alternating processes.
"""

import argparse
import collections
import os
import sys
import time

import coopft_drake.fdi.dataset as DS
import coopft_drake.simulation.run as R
from coopft_drake.evaluation.table1 import campaign_runs, run_one, run_overrides


def _timed(acc: dict, key: str, fn, clock):
    def wrapper(*a, **k):
        t = clock()
        try:
            return fn(*a, **k)
        finally:
            acc[key] += clock() - t

    return wrapper


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs-per-class", type=int, default=5)
    ap.add_argument("--profile", default="ideal")
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall")
    args = ap.parse_args(argv)
    clock = time.perf_counter if args.clock == "wall" else time.process_time
    acc = collections.defaultdict(float)
    for name, key in (
        ("_advance_with_progress", "simulation"),
        ("plant_divergence", "divergence check"),
        ("collect_log", "logs"),
        ("make_summary", "summary"),
    ):
        setattr(R, name, _timed(acc, key, getattr(R, name), clock))
    DS.RunSpec.scenario = _timed(acc, "scenario", DS.RunSpec.scenario, clock)
    n = args.runs_per_class
    jobs = campaign_runs((1,), "paper", n, n, 0, 3.0, split="validation", overrides=run_overrides(args.profile))
    run_one(jobs[0])  # warm-up: imports, model files, the first diagrams
    acc.clear()
    per_kind = collections.defaultdict(list)
    t0 = clock()
    for j in jobs:
        t = clock()
        run_one(j)
        per_kind[j.spec.fault[0] if j.spec.fault else "fault-free"].append(clock() - t)
    total = clock() - t0
    print(
        f"# {os.cpu_count()} cores, load average before {os.getloadavg()[0]:.2f}; profile {args.profile}; "
        f"{args.clock} time; "
        f"{len(jobs)} runs of 3 s: {1e3 * total / len(jobs):.1f} ms per run"
    )
    shown = ("scenario", "simulation", "logs", "summary")
    for key in shown:
        print(f"  {key:18s} {1e3 * acc[key] / len(jobs):7.2f} ms per run")
    print(f"    of the simulation, the divergence check {1e3 * acc['divergence check'] / len(jobs):.2f} ms")
    rest = total - sum(acc[k] for k in shown)
    print(f"  {'the rest':18s} {1e3 * rest / len(jobs):7.2f} ms per run")
    for kind, v in per_kind.items():
        print(f"  {kind} runs: {len(v)}, {1e3 * sum(v) / len(v):.1f} ms each")
    return 0


if __name__ == "__main__":
    sys.exit(main())
