"""Realtime rate of the bare cooperative plant (issue 2) — median of 5 runs of 10 s simulated.

Bare plant = the MultibodyPlant + SceneGraph of the default scenario with zero actuation (no sensors,
no controller). Run: ``make bench`` or ``.venv/bin/python benchmarks/bench_plant.py [--repeats 5]``.
"""

import argparse
import os
import platform
import statistics
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from coopft_drake.plant.cooperative import add_cooperative_plant
from coopft_drake.scenario import PlantConfig


def bare_plant_rate(time_step: float, sim_seconds: float, arms: int = 2) -> float:
    builder = DiagramBuilder()
    cp = add_cooperative_plant(builder, PlantConfig(arms=arms, time_step=time_step))
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    cp.plant.get_actuation_input_port().FixValue(cp.plant.GetMyContextFromRoot(ctx), np.zeros(cp.plant.num_actuators()))
    return sim_seconds / timed_advance(sim, sim_seconds)


def timed_advance(sim: Simulator, seconds: float) -> float:
    """Wall time [s] of advancing an (un-initialized) simulator by ``seconds``, initialization excluded."""
    sim.Initialize()
    t0 = time.perf_counter()
    sim.AdvanceTo(seconds)
    return time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    print(f"machine: {platform.node()} {platform.machine()} {os.cpu_count()} cores, python {platform.python_version()}")
    for dt in (0.001, 0.005):
        rates = [bare_plant_rate(dt, args.seconds) for _ in range(args.repeats)]
        print(
            f"bare plant, 2 arms, time_step {dt * 1e3:.0f} ms, {args.seconds:.0f} s simulated: "
            f"median {statistics.median(rates):.1f}x realtime (runs: {', '.join(f'{r:.1f}' for r in rates)})"
        )


if __name__ == "__main__":
    main()
