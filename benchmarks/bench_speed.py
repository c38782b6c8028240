"""The speed targets in one run: full diagram / its floor / the bare plant, a campaign's cost per simulated
second against the bare plant's, memory per worker, 1 and 2 local workers and a local Dask cluster of 2
workers, and the training time of the default recipe.

    .venv/bin/python benchmarks/bench_speed.py                 # everything (training: a few minutes)
    .venv/bin/python benchmarks/bench_speed.py --no-train      # without the training run
    .venv/bin/python benchmarks/bench_speed.py --runs-per-class 3 --repeats 5

Every ratio is of two numbers measured in this one run. The plant, full-diagram and floor rates are
medians of ``--repeats`` interleaved 10 s runs (bench_floor.py's zero-work callbacks for the floor). The
campaign is `coopft evaluate`'s own code path (coopft_drake.evaluation.table1.evaluate) on set 1 of the
validation split, ``--runs-per-class`` runs per class and as many fault-free runs, 3 s each, from scratch
for each worker count; its cost per simulated second is the whole command's wall time (pool start-up,
diagram builds, post-processing included) over the seconds simulated. Memory per worker is the largest
peak RSS of a finished worker process (``getrusage(RUSAGE_CHILDREN)``). The tables of every worker count
and of the Dask cluster must be identical (checked). Training is ``coopft train`` with the default recipe
and 2 workers into a temporary directory.
"""

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_floor import SECONDS, full_run, plant_with_idle_systems, restore, zero_work_callbacks  # noqa: E402

from coopft_drake.scenario import Scenario  # noqa: E402


def diagram_costs(repeats: int) -> dict:
    """Median wall time [s] per SECONDS simulated: bare plant at rest, full fault-free diagram, its floor."""
    s = Scenario(duration=SECONDS)
    runs = {"bare": [], "full": [], "floor": []}
    for _ in range(repeats):
        runs["bare"].append(plant_with_idle_systems(0, True))
        runs["full"].append(full_run(s)[0])
        saved = zero_work_callbacks()
        try:
            runs["floor"].append(full_run(s)[0])
        finally:
            restore(saved)
    return {k: statistics.median(v) for k, v in runs.items()}


def campaign(root: Path, runs_per_class: int, workers: int = 1, scheduler=None) -> tuple:
    """(table without its timings, wall time [s], runs, seconds simulated) of one campaign from scratch."""
    from coopft_drake.evaluation.table1 import evaluate

    t0 = time.perf_counter()
    r = evaluate(
        root,
        sets=(1,),
        protocol="paper",
        runs_per_class=runs_per_class,
        fault_free=runs_per_class,
        split="validation",
        workers=workers,
        scheduler=scheduler,
    )
    wall = time.perf_counter() - t0
    n = r["execution"]["runs_run"]
    table = {k: v for k, v in r.items() if k not in ("wall_time", "execution")}
    return table, wall, n, n * 3.0


def dask_campaign(root: Path, runs_per_class: int) -> tuple:
    """The same campaign on a local Dask cluster of 2 single-threaded worker processes (its start-up not
    timed); (table, wall time, runs, seconds simulated, largest worker peak RSS [MiB])."""
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with Client(cluster) as client:
            client.run(lambda: __import__("coopft_drake.simulation.run"))  # imports before the clock starts
            out = campaign(root, runs_per_class, scheduler=cluster.scheduler_address)
            rss = client.run(lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    return (*out, max(rss.values()) / 1024.0)


def training_time() -> float:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "coopft_drake", "train", "--out", tmp, "--seed", "0", "--workers", "2", "--no-progress"]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--runs-per-class", type=int, default=2, help="campaign size: runs per class and fault-free (default 2)")
    ap.add_argument("--no-train", action="store_true", help="skip the training run")
    ap.add_argument("--no-dask", action="store_true", help="skip the Dask cluster")
    args = ap.parse_args(argv)
    print(
        f"# {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, load average before "
        f"{os.getloadavg()[0]:.2f}; command: bench_speed.py {' '.join(argv if argv is not None else sys.argv[1:])}"
    )
    d = diagram_costs(args.repeats)
    bare_per_s = d["bare"] / SECONDS
    print(f"bare plant {1e3 * bare_per_s:.1f} ms per simulated s ({SECONDS / d['bare']:.1f}x realtime)")
    print(f"full diagram {SECONDS / d['full']:.1f}x realtime; floor {SECONDS / d['floor']:.1f}x realtime")
    ratios = {
        "full / floor": d["full"] / d["floor"],
        "full / bare": d["full"] / d["bare"],
        "floor / bare": d["floor"] / d["bare"],
    }
    print("   ".join(f"{k} {v:.2f}" for k, v in ratios.items()))
    tables, rates = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for w in (1, 2):
            table, wall, n, simulated = campaign(Path(tmp) / f"w{w}", args.runs_per_class, workers=w)
            tables[f"{w} local"], rates[w] = table, n / wall
            per_s = wall / simulated
            print(
                f"campaign, {w} local worker(s): {n} runs of 3 s in {wall:.1f} s = {n / wall:.2f} runs/s; "
                f"{1e3 * per_s:.1f} ms per simulated s = {per_s / bare_per_s:.2f}x the bare plant's"
            )
        rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
        print(f"memory: largest local worker peak RSS {rss:.0f} MiB")
        print(f"2 / 1 local workers: {rates[2] / rates[1]:.2f}x the runs per second")
        if not args.no_dask:
            table, wall, n, simulated, dask_rss = dask_campaign(Path(tmp) / "dask", args.runs_per_class)
            tables["dask"] = table
            print(
                f"campaign, local Dask cluster of 2 workers: {n} runs in {wall:.1f} s = {n / wall:.2f} runs/s "
                f"({n / wall / rates[1]:.2f}x 1 local worker); largest worker peak RSS {dask_rss:.0f} MiB"
            )
    first = json.dumps(next(iter(tables.values())), sort_keys=True)
    same = all(json.dumps(t, sort_keys=True) == first for t in tables.values())
    print(f"tables identical across {', '.join(tables)}: {same}")
    if not args.no_train:
        print(f"coopft train (default recipe, 2 workers): {training_time():.0f} s")
    print(f"load average after {os.getloadavg()[0]:.2f}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
