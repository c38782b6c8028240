"""The framework floor under the full diagram: what it costs with every Python callback doing no work.

Issue 3 asks the full fault-free diagram to cost at most 1.25x the bare plant's wall time and to run at
30x realtime or faster (5 ms plant step, 20 Hz control). This measures, in one process, interleaved,
median of ``--repeats``, 10 s simulated each:

- ``rest``: the bare plant at rest (zero torque), the comparator of bench_control.py;
- ``replayed``: the bare plant replaying the torques of a full run (the chain moves and squeezes as in
  the full diagram, no other system);
- ``full``: the default scenario's whole diagram, fault-free;
- ``zero-work``: the same diagram with every Python callback of the package replaced by one that does no
  work (outputs zero, states untouched): the same systems, ports, events and dispatches into Python, the
  plant at rest. ``zero-work - rest`` is what drake's framework charges for the diagram itself.
- ``idle k``: the bare plant plus k Python LeafSystems that are never evaluated, with the plant's
  sampled output ports (the default, whose step is an unrestricted update) and without: the per-plant-step
  cost of a Python system in the diagram.

Run: ``.venv/bin/python benchmarks/bench_floor.py [--repeats 3]``.
"""

import argparse
import os
import platform
import statistics
import sys
from pathlib import Path

import numpy as np
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_breakdown import CALLBACKS  # noqa: E402
from bench_plant import timed_advance  # noqa: E402
from bench_replay import full_run, replayed_plant  # noqa: E402

import coopft_drake.plant.cooperative as cooperative  # noqa: E402
from coopft_drake.fdi.kinematic_system import KinematicFDI, _empty_step  # noqa: E402
from coopft_drake.scenario import PlantConfig, Scenario  # noqa: E402

SECONDS = 10.0


class Idle(LeafSystem):
    def __init__(self):
        super().__init__()
        self.DeclareVectorOutputPort("y", 1, lambda context, out: out.SetFromVector([0.0]))


def plant_with_idle_systems(k: int, sampled: bool) -> float:
    original = cooperative.AddMultibodyPlant

    def add(config, builder):
        return original(
            MultibodyPlantConfig(
                time_step=config.time_step, discrete_contact_approximation="sap", use_sampled_output_ports=sampled
            ),
            builder,
        )

    cooperative.AddMultibodyPlant = add
    try:
        builder = DiagramBuilder()
        cp = cooperative.add_cooperative_plant(builder, PlantConfig(time_step=0.005))
    finally:
        cooperative.AddMultibodyPlant = original
    zero = builder.AddSystem(ConstantVectorSource(np.zeros(cp.plant.num_actuators())))
    builder.Connect(zero.get_output_port(), cp.plant.get_actuation_input_port())
    for _ in range(k):
        builder.AddSystem(Idle())
    return timed_advance(Simulator(builder.Build()), SECONDS)


def _replace_callbacks(callback, calc_step):
    """Replaces every package callback by ``callback(self, context, out)`` and the kinematic FDI's step by
    ``calc_step(self, context, value)`` (returns the originals to restore)."""
    saved = []
    for cls, names in CALLBACKS:
        for name in names:
            if name.startswith("_") and name != "__call__" and name != "_decide" and name != "_calc_step":
                saved.append((cls, name, cls.__dict__.get(name)))
                setattr(cls, name, callback)
    saved.append((KinematicFDI, "_calc_step", KinematicFDI.__dict__["_calc_step"]))
    KinematicFDI._calc_step = calc_step
    return saved


def _zero_output(out):
    if not hasattr(out, "get_mutable_vector"):  # an output vector (a discrete update writes nothing)
        out.SetFromVector(np.zeros(out.size()))


def zero_work_callbacks():
    """Replaces every package callback by a no-op (returns the originals to restore)."""
    return _replace_callbacks(
        lambda self, context, out: _zero_output(out),
        lambda self, context, value: value.set_value(_empty_step(self._n)),
    )


def io_only_callbacks():
    """Replaces every package callback by one that only does its port and state I/O: it evaluates each
    of its system's connected input ports and reads each discrete state group, then writes zeros to a
    vector output; a discrete update writes nothing. What a Python system of this design costs per tick
    with its arithmetic taken away (compiled, or free) and no state written: a floor for any Python
    implementation of the same systems and ports (returns the originals to restore)."""

    def read_all(self, context):
        for i in range(self.num_input_ports()):
            port = self.get_input_port(i)
            if port.HasValue(context):
                port.Eval(context)
        xd = context.get_discrete_state()
        for i in range(xd.num_groups()):
            xd.get_vector(i).value()

    def io_only(self, context, out):
        read_all(self, context)
        _zero_output(out)

    def calc_step(self, context, value):
        read_all(self, context)
        value.set_value(_empty_step(self._n))

    return _replace_callbacks(io_only, calc_step)


def restore(saved):
    for cls, name, fn in saved:
        if fn is None:
            delattr(cls, name)
        else:
            setattr(cls, name, fn)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(f"machine: {platform.node()} {platform.machine()} {os.cpu_count()} cores, python {platform.python_version()}")
    s = Scenario(duration=SECONDS)
    names = ("rest", "replayed", "full", "zero-work", "io-only", "idle 0", "idle 11", "idle 0 unsampled", "idle 11 unsampled")
    runs = {k: [] for k in names}
    for _ in range(args.repeats):
        full, t, tau = full_run(s)
        runs["full"].append(full)
        runs["replayed"].append(replayed_plant(s, t, tau))
        runs["rest"].append(plant_with_idle_systems(0, True))
        saved = zero_work_callbacks()
        try:
            runs["zero-work"].append(full_run(s)[0])
        finally:
            restore(saved)
        saved = io_only_callbacks()
        try:
            runs["io-only"].append(full_run(s)[0])
        finally:
            restore(saved)
        for k in (0, 11):
            runs[f"idle {k}"].append(plant_with_idle_systems(k, True))
            runs[f"idle {k} unsampled"].append(plant_with_idle_systems(k, False))
    med = {k: statistics.median(v) for k, v in runs.items()}
    rest = med["rest"]
    for k, v in med.items():
        print(f"{k:20s} {v:.3f} s  ({SECONDS / v:5.1f}x realtime, {v / rest:.2f}x the plant at rest)")
    steps = SECONDS / 0.005
    per_sampled = (med["idle 11"] - med["idle 0"]) / 11 / steps * 1e6
    per_unsampled = (med["idle 11 unsampled"] - med["idle 0 unsampled"]) / 11 / steps * 1e6
    print(f"per Python system per plant step: {per_sampled:.2f} us with sampled output ports, {per_unsampled:.2f} us without")
    floor = med["replayed"] + med["zero-work"] - rest
    print(
        f"floor for the full diagram (moving plant + zero-work framework): {floor:.3f} s = {SECONDS / floor:.1f}x realtime, "
        f"{floor / rest:.2f}x the plant at rest; the per-tick work of the Python systems: {med['full'] - floor:.3f} s"
    )
    io_floor = floor + med["io-only"] - med["zero-work"]
    print(
        "the same floor with every callback reading its inputs and states and writing its outputs (no arithmetic): "
        f"{io_floor:.3f} s = {io_floor / floor:.2f}x the floor; full / that: {med['full'] / io_floor:.2f}; "
        f"full / floor: {med['full'] / floor:.2f}"
    )


if __name__ == "__main__":
    main()
