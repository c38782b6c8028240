"""What one Python callback per control tick costs inside drake's Simulator (issue 3's speed analysis).

A diagram of K trivial Python LeafSystems, each with one periodic discrete update at the control period
(0.05 s) and one vector output read by the next system's update, plus a C++ ConstantVectorSource; the
slope of wall time against K is the per-callback cost of drake's dispatch into Python (the systems do no
work). Run: ``.venv/bin/python benchmarks/bench_dispatch.py``.
"""

import os
import platform
import statistics
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource


class Trivial(LeafSystem):
    def __init__(self, n: int, period: float):
        super().__init__()
        self._u = self.DeclareVectorInputPort("u", n)
        self._x = self.DeclareDiscreteState(n)
        self.DeclareStateOutputPort("y", self._x)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def _update(self, context, state):
        state.get_mutable_vector().SetFromVector(self._u.Eval(context))


class TrivialCalc(LeafSystem):
    """A computed (not state) output: the other kind of callback."""

    def __init__(self, n: int):
        super().__init__()
        self._u = self.DeclareVectorInputPort("u", n)
        self.DeclareVectorOutputPort("y", n, self._calc)

    def _calc(self, context, output):
        output.SetFromVector(self._u.Eval(context))


def wall_per_tick(k: int, kind: str, ticks: int = 4000, period: float = 0.05) -> float:
    b = DiagramBuilder()
    src = b.AddSystem(ConstantVectorSource(np.ones(6)))
    prev = src.get_output_port()
    for _ in range(k):
        s = b.AddSystem(Trivial(6, period) if kind == "update" else TrivialCalc(6))
        b.Connect(prev, s.get_input_port())
        prev = s.get_output_port()
    if kind == "calc" and k:  # something periodic must read the calc chain every tick
        sink = b.AddSystem(Trivial(6, period))
        b.Connect(prev, sink.get_input_port())
    sim = Simulator(b.Build())
    sim.Initialize()
    t0 = time.perf_counter()
    sim.AdvanceTo(ticks * period)
    return (time.perf_counter() - t0) / ticks


def main():
    print(f"machine: {platform.node()} {platform.machine()} {os.cpu_count()} cores, python {platform.python_version()}")
    for kind in ("update", "calc"):
        ks = (0, 5, 10, 20)
        walls = [statistics.median(wall_per_tick(k, kind) for _ in range(3)) for k in ks]
        slope = np.polyfit(ks, walls, 1)[0]
        print(
            f"{kind}: wall per tick {', '.join(f'K={k}: {w * 1e6:.1f} us' for k, w in zip(ks, walls, strict=True))}; "
            f"per callback {slope * 1e6:.1f} us"
        )


if __name__ == "__main__":
    main()
