"""The full fault-free diagram against the bare plant at rest and against the bare plant replaying the
full run's torques (the same motion and squeeze, no Python systems): what the comparator of issue 3's
ratio does to it. Run: ``.venv/bin/python benchmarks/bench_replay.py [--repeats 3]`` (10 s simulated, 5 ms).
"""

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import MatrixGain, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_plant import bare_plant_rate, timed_advance  # noqa: E402

from coopft_drake.plant.cooperative import actuation_order, add_cooperative_plant  # noqa: E402
from coopft_drake.scenario import Scenario  # noqa: E402
from coopft_drake.simulation.diagram import build_diagram  # noqa: E402

SECONDS = 10.0


def full_run(s: Scenario):
    built = build_diagram(s)
    sim = Simulator(built.diagram)
    sim.Initialize()
    t0 = time.perf_counter()
    sim.AdvanceTo(SECONDS)
    wall = time.perf_counter() - t0
    t, data = built.loggers["joint_torque_commanded"].read(sim.get_context())
    return wall, t, data


def replayed_plant(s: Scenario, times, torques) -> float:
    builder = DiagramBuilder()
    cp = add_cooperative_plant(builder, s.plant)
    n = 3 * cp.num_arms
    permutation = np.zeros((cp.plant.num_actuated_dofs(), n))
    permutation[actuation_order(cp), np.arange(n)] = 1.0
    pp = PiecewisePolynomial.ZeroOrderHold(np.append(times, SECONDS + 1.0), np.hstack([torques, torques[:, -1:]]))
    src = builder.AddNamedSystem("replayed_torques", TrajectorySource(pp))
    gain = builder.AddNamedSystem("actuation_order", MatrixGain(permutation))
    builder.Connect(src.get_output_port(), gain.get_input_port())
    builder.Connect(gain.get_output_port(), cp.plant.get_actuation_input_port())
    return timed_advance(Simulator(builder.Build()), SECONDS)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(f"machine: {platform.node()} {platform.machine()} {os.cpu_count()} cores, python {platform.python_version()}")
    s = Scenario(duration=SECONDS)
    for _ in range(args.repeats):
        full, t, tau = full_run(s)
        replay = replayed_plant(s, t, tau)
        rest = SECONDS / bare_plant_rate(s.plant.time_step, SECONDS)
        print(
            f"10 s at 5 ms: full {full:.3f} s, replayed plant {replay:.3f} s, plant at rest {rest:.3f} s; "
            f"full/replayed {full / replay:.2f}, full/rest {full / rest:.2f}, replayed/rest {replay / rest:.2f}"
        )


if __name__ == "__main__":
    main()
