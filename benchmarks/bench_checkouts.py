"""Before/after: the default fault-free 10 s run from several checkouts of the repository, alternately.

Each round runs every checkout once, in its own process (so each imports its own ``coopft_drake``),
``--repeats`` simulations per process; the report is the median per checkout over all rounds and the
ratio to the first checkout. Make a checkout of an older commit with ``git worktree add /tmp/base SHA``.
Run: ``.venv/bin/python benchmarks/bench_checkouts.py /tmp/base . [--rounds 3 --repeats 5]``.
"""

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

CHILD = """
import json, sys, time
sys.path.insert(0, sys.argv[1])
import coopft_drake
assert coopft_drake.__file__.startswith(sys.argv[1]), coopft_drake.__file__
from pydrake.systems.analysis import Simulator
from coopft_drake.scenario import Scenario
from coopft_drake.simulation.diagram import build_diagram
walls = []
for _ in range(int(sys.argv[2])):
    sim = Simulator(build_diagram(Scenario(duration=10.0)).diagram)
    sim.Initialize()
    t0 = time.perf_counter()
    sim.AdvanceTo(10.0)
    walls.append(time.perf_counter() - t0)
print(json.dumps(walls))
"""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("checkouts", nargs="+", type=Path)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    roots = [str(c.resolve()) for c in args.checkouts]
    walls = {r: [] for r in roots}
    for _ in range(args.rounds):
        for r in roots:
            cmd = [sys.executable, "-c", CHILD, r, str(args.repeats)]
            out = subprocess.run(cmd, capture_output=True, text=True, check=True)
            walls[r] += json.loads(out.stdout.strip().splitlines()[-1])
    first = statistics.median(walls[roots[0]])
    for r in roots:
        med = statistics.median(walls[r])
        print(f"{r}: median {med:.3f} s per 10 s ({10.0 / med:.1f}x realtime), {med / first:.2f}x the first checkout")


if __name__ == "__main__":
    main()
