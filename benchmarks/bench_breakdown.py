"""Where the full fault-free diagram's wall time goes: self time of every Python callback (issue 3).

One 10 s run of the default scenario (fault-free, 5 ms plant step, 20 Hz control). Each LeafSystem
callback of the package (and the per-tick law functions inside them) is wrapped with a
``time.perf_counter`` timer; a callback's self time excludes the wrapped callbacks it triggers (an input
``Eval`` that makes an upstream system compute). "rest" is everything else: the plant's SAP steps and
drake's own work (events, caches, dispatch into Python, pybind conversions). The timers add about 0.3 us
per call. Run: ``.venv/bin/python benchmarks/bench_breakdown.py [--seconds 10]``.
"""

import argparse
import collections
import functools
import os
import platform
import time

from pydrake.systems.analysis import Simulator

import coopft_drake.control.hybrid as hybrid
from coopft_drake.control.controller import HybridController
from coopft_drake.control.trajectory import LoadTrajectorySource
from coopft_drake.faults.channels import SensorFaultChannel
from coopft_drake.faults.injector import FaultInjector
from coopft_drake.fdi import neural
from coopft_drake.fdi.kinematic_system import KinematicFDI
from coopft_drake.plant.brakes import JointBrakes
from coopft_drake.scenario import Scenario
from coopft_drake.sensors.encoders import JointEncoders
from coopft_drake.sensors.velocity_filter import AdaptiveVelocityFilter
from coopft_drake.sensors.wrist_ft import WristForceTorqueSensors
from coopft_drake.simulation.diagram import build_diagram
from coopft_drake.supervisor.supervisor import Supervisor

CALLBACKS = [
    (HybridController, ["_tick"]),
    (LoadTrajectorySource, ["_calc"]),
    (KinematicFDI, ["_calc_step", "_out_q", "_out_v", "_latch"]),
    (neural.NeuralFDI, ["_tick"]),
    (neural.ActuatorFdiSystem, ["_decide"]),
    (neural.RbfnInference, ["__call__"]),
    (neural.MlpInference, ["__call__"]),
    (Supervisor, ["_tick"]),
    (JointEncoders, ["_read"]),
    (WristForceTorqueSensors, ["_read"]),
    (AdaptiveVelocityFilter, ["_calc_velocity", "_push"]),
    (SensorFaultChannel, ["_calc", "_freeze"]),
    (FaultInjector, ["_calc_torque", "_update_mask"]),
    (JointBrakes, ["_calc", "_latch", "_update_ljf"]),
]


class Timers:
    def __init__(self):
        self.self_time = collections.Counter()
        self.calls = collections.Counter()
        self._stack = []

    def wrap(self, fn, key):
        @functools.wraps(fn)
        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            self._stack.append(0.0)
            try:
                return fn(*args, **kwargs)
            finally:
                dt = time.perf_counter() - t0
                inner = self._stack.pop()
                self.self_time[key] += dt - inner
                self.calls[key] += 1
                if self._stack:
                    self._stack[-1] += dt

        return timed


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    print(f"machine: {platform.node()} {platform.machine()} {os.cpu_count()} cores, python {platform.python_version()}")
    timers = Timers()
    for cls, names in CALLBACKS:
        for name in names:
            setattr(cls, name, timers.wrap(getattr(cls, name), f"{cls.__name__}.{name}"))
    hybrid.hybrid_control = timers.wrap(hybrid.hybrid_control, "hybrid_control (the law)")
    built = build_diagram(Scenario(duration=args.seconds))
    sim = Simulator(built.diagram)
    sim.Initialize()
    t0 = time.perf_counter()
    sim.AdvanceTo(args.seconds)
    wall = time.perf_counter() - t0
    ticks = round(args.seconds / built.scenario.control.period)
    py = sum(timers.self_time.values())
    print(
        f"{args.seconds:.0f} s simulated in {wall:.3f} s ({args.seconds / wall:.1f}x realtime); Python callbacks' self "
        f"time {py:.3f} s ({py / wall * 100:.0f} %, {py / ticks * 1e6:.0f} us per control tick); rest {wall - py:.3f} s"
    )
    for key, v in timers.self_time.most_common():
        n = timers.calls[key]
        print(f"  {key:42s} {v * 1e3:7.1f} ms {n:6d} calls {v / n * 1e6:7.1f} us/call")


if __name__ == "__main__":
    main()
