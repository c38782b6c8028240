"""FDI cost per control tick (issue 5 target: neural FDI tick <= 0.2 ms).

Each FDI system runs alone in a Simulator with fixed inputs for 2000 ticks (0.05 s period); the wall
time per tick includes Drake's event dispatch into Python. Run: ``.venv/bin/python benchmarks/bench_fdi.py``.
"""

import os
import platform
import statistics
import time

import numpy as np
from pydrake.systems.analysis import Simulator

from coopft_drake.fdi.neural import NeuralFDI, default_model_path, load_model
from coopft_drake.kinematics.planar import cooperative_inverse_kinematics
from coopft_drake.scenario import Scenario
from coopft_drake.simulation.diagram import build_diagram, make_kinematic_fdi

TICKS = 2000


def per_tick(system, inputs: dict) -> float:
    ctx = system.CreateDefaultContext()
    for name, value in inputs.items():
        system.GetInputPort(name).FixValue(ctx, value)
    sim = Simulator(system, ctx)
    sim.Initialize()
    t0 = time.perf_counter()
    sim.AdvanceTo(TICKS * 0.05)
    return (time.perf_counter() - t0) / TICKS


def main():
    print(f"machine: {platform.node()} {platform.machine()} {os.cpu_count()} cores, python {platform.python_version()}")
    rng = np.random.default_rng(0)
    q = cooperative_inverse_kinematics(np.zeros(3), build_diagram(Scenario()).cooperative.geometry)
    neural = NeuralFDI(load_model(default_model_path(2), 2), 0.05)
    inputs = {
        "joint_position": q,
        "joint_velocity": rng.normal(scale=0.05, size=6),
        "wrist_wrench": rng.normal(size=6),
        "joint_torque_commanded": rng.normal(scale=0.3, size=6),
    }
    t = statistics.median(per_tick(neural, inputs) for _ in range(5)) * 1e6
    print(f"neural FDI (shipped model, 2 MLPs 12-37-3 + RBFN 225 centres): {t:.0f} us per tick (median of 5 x {TICKS} ticks)")
    s = Scenario()
    kin = make_kinematic_fdi(s, build_diagram(s).cooperative)
    t = (
        statistics.median(
            per_tick(kin, {"joint_position_measured": q, "joint_velocity_estimated": np.zeros(6)}) for _ in range(5)
        )
        * 1e6
    )
    print(f"kinematic FDI, fault-free readings (tests run, nothing declared): {t:.0f} us per tick")


if __name__ == "__main__":
    main()
