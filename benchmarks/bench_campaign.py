"""Campaign throughput: runs per second of `coopft evaluate` with 1 and 2 local workers on the same campaign.

    .venv/bin/python benchmarks/bench_campaign.py                      # small: set 1, 2 runs/class, 2 fault-free (26 runs)
    .venv/bin/python benchmarks/bench_campaign.py --workers 1,2,4 --runs-per-class 3
    .venv/bin/python benchmarks/bench_campaign.py --full              # the full Table 1 campaign, all cores only

Each worker count runs the whole campaign from scratch into its own temporary directory (nothing is
reused), through the same code path as the CLI; the wall time includes the pool start-up. The tables of
all worker counts must be identical (checked). Prints one markdown row per worker count, then the ratios.
"""

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

from coopft_drake.evaluation.table1 import evaluate


def comparable(result: dict) -> dict:
    return {k: v for k, v in result.items() if k not in ("wall_time", "execution")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", default="1")
    ap.add_argument("--runs-per-class", type=int, default=2)
    ap.add_argument("--fault-free", type=int, default=2)
    ap.add_argument("--faults", default="paper", choices=("paper", "all"))
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts (default 1,2)")
    ap.add_argument(
        "--full", action="store_true", help="the full campaign (sets 1,2,3, 30 runs/class, 15 fault-free), all cores"
    )
    ap.add_argument(
        "--keep", metavar="DIR", default=None, help="write the campaign directories under DIR (default: temporary)"
    )
    args = ap.parse_args(argv)
    if args.full:
        args.sets, args.runs_per_class, args.fault_free, args.duration = "1,2,3", 30, 15, 3.0
        args.workers = str(os.cpu_count() or 1)
    sets = [int(s) for s in args.sets.split(",")]
    counts = [int(w) for w in args.workers.split(",")]
    print(
        f"# {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"load average before {os.getloadavg()[0]:.2f}; command: {' '.join([Path(sys.argv[0]).name, *(argv or sys.argv[1:])])}"
    )
    print("| workers | runs | wall time | runs/s | sum of per-run simulation wall times |")
    print("|---|---|---|---|---|")
    rates, tables = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.keep or tmp)
        for w in counts:
            t0 = time.perf_counter()
            r = evaluate(
                root / f"w{w}",
                sets=sets,
                protocol=args.faults,
                runs_per_class=args.runs_per_class,
                fault_free=args.fault_free,
                duration=args.duration,
                workers=w,
            )
            wall = time.perf_counter() - t0
            n = r["execution"]["runs_run"]
            rates[w] = n / wall
            tables[w] = comparable(r)
            busy = sum(r["execution"]["run_wall_time_sum"].values())
            print(f"| {w} | {n} | {wall:.1f} s | {rates[w]:.2f} | {busy:.1f} s |", flush=True)
    base = counts[0]
    for w in counts[1:]:
        print(f"ratio runs/s {w} / {base} workers: {rates[w] / rates[base]:.2f}")
    same = all(json.dumps(t, sort_keys=True) == json.dumps(tables[base], sort_keys=True) for t in tables.values())
    print(f"tables identical across worker counts: {same}; load average after {os.getloadavg()[0]:.2f}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
