"""Issue 3 benchmarks: the full fault-free diagram vs the bare plant, and the controller's cost per tick.

Run: ``make bench`` or ``.venv/bin/python benchmarks/bench_control.py [--repeats 5] [--law-against YAML]``.
Every number of one comparison comes from the same process, interleaved (bare, full, bare, full, ...), 10 s
simulated. ``--law-against YAML`` also times the law with that scenario override (e.g. ``"control:
{motion_integral: 0}"``), alternating with the default, and prints the ratio of the medians.
"""

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_plant import bare_plant_rate  # noqa: E402

from coopft_drake.control import hybrid  # noqa: E402
from coopft_drake.scenario import load_scenario  # noqa: E402
from coopft_drake.simulation.diagram import build_diagram  # noqa: E402


def full_diagram_rate(time_step: float, seconds: float, overrides=()) -> float:
    s = load_scenario(overrides=[f"duration: {seconds}", *overrides])
    s.plant.time_step = time_step
    built = build_diagram(s)
    sim = Simulator(built.diagram)
    sim.Initialize()
    t0 = time.perf_counter()
    sim.AdvanceTo(seconds)
    return seconds / (time.perf_counter() - t0)


def law_cost(n: int = 2000, overrides=()) -> list:
    """Seconds per call of hybrid_control, inside a real run (inputs as the controller sees them), of the
    default scenario with ``overrides`` (YAML texts)."""
    costs = []
    orig = hybrid.hybrid_control

    def timed(*args, **kwargs):
        t0 = time.perf_counter()
        out = orig(*args, **kwargs)
        costs.append(time.perf_counter() - t0)
        return out

    hybrid.hybrid_control = timed
    try:
        full_diagram_rate(0.005, n * 0.05, overrides)
    finally:
        hybrid.hybrid_control = orig
    return costs


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--law-against", metavar="YAML", help="also time the law with this scenario override, alternating")
    args = ap.parse_args()
    print(f"machine: {platform.node()} {platform.machine()} {os.cpu_count()} cores, python {platform.python_version()}")
    for dt in (0.005, 0.001):
        bare, full = [], []
        for _ in range(args.repeats):
            bare.append(bare_plant_rate(dt, args.seconds))
            full.append(full_diagram_rate(dt, args.seconds))
        b, f = statistics.median(bare), statistics.median(full)
        print(
            f"time_step {dt * 1e3:.0f} ms, {args.seconds:.0f} s simulated, median of {args.repeats}: bare plant {b:.1f}x "
            f"realtime, full fault-free diagram {f:.1f}x realtime, wall-time ratio full/bare {b / f:.2f}"
        )
    costs = np.array(law_cost()) * 1e6
    print(
        f"controller law (hybrid_control) per tick over {len(costs)} ticks of a real run: median {np.median(costs):.0f} us, "
        f"p99 {np.percentile(costs, 99):.0f} us"
    )
    if args.law_against:
        base, other = [], []
        for _ in range(args.repeats):
            base.append(np.median(law_cost()) * 1e6)
            other.append(np.median(law_cost(overrides=[args.law_against])) * 1e6)
        b, o = statistics.median(base), statistics.median(other)
        print(
            f"the law per tick, median of {args.repeats} runs' medians: default {b:.0f} us, with {args.law_against!r} "
            f"{o:.0f} us (runs: {', '.join(f'{x:.0f}' for x in base)} / {', '.join(f'{x:.0f}' for x in other)}); "
            f"default / override {b / o:.2f}"
        )


if __name__ == "__main__":
    main()
