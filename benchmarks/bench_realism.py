"""What the realistic plant profile costs: the full fault-free diagram and the bare plant, ideal vs
realistic, interleaved in one process (ideal, realistic, ideal, ...), 10 s simulated each.

The FDIs run every tick but ``reconfiguration: none`` keeps the supervisor out, so both profiles do the
same controller-side work whatever the detectors decide. Run: ``make bench`` or
``.venv/bin/python benchmarks/bench_realism.py [--repeats 5]``.
"""

import argparse
import os
import platform
import statistics
import sys
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_plant import timed_advance  # noqa: E402

from coopft_drake.plant.cooperative import add_cooperative_plant  # noqa: E402
from coopft_drake.plant.realism import resolve_realism  # noqa: E402
from coopft_drake.plant.station import make_station  # noqa: E402
from coopft_drake.scenario import load_scenario  # noqa: E402
from coopft_drake.simulation.diagram import build_diagram  # noqa: E402


def _scenario(profile: str, seconds: float):
    return load_scenario(overrides=[f"duration: {seconds}", f"plant: {{profile: {profile}}}", "reconfiguration: none"])


def full_rate(profile: str, seconds: float) -> float:
    return seconds / timed_advance(Simulator(build_diagram(_scenario(profile, seconds)).diagram), seconds)


def station_rate(profile: str, seconds: float) -> float:
    """The station alone (plant, brakes, friction, actuator model, sensors) under zero torque."""
    st = make_station(_scenario(profile, seconds))
    sim = Simulator(st.diagram)
    ctx = sim.get_mutable_context()
    st.diagram.GetInputPort("joint_torque_commanded").FixValue(ctx, np.zeros(3 * st.cooperative.num_arms))
    return seconds / timed_advance(sim, seconds)


def bare_rate(profile: str, seconds: float) -> float:
    """The MultibodyPlant with the profile's actuators (brake pairs, stiction) and nothing else."""
    s = _scenario(profile, seconds)
    builder = DiagramBuilder()
    cp = add_cooperative_plant(builder, s.plant, resolve_realism(s))
    sim = Simulator(builder.Build())
    ctx = sim.get_mutable_context()
    pc = cp.plant.GetMyContextFromRoot(ctx)
    cp.plant.get_actuation_input_port().FixValue(pc, np.zeros(cp.plant.num_actuated_dofs()))
    for arm in cp.arm_instances:
        port = cp.plant.get_desired_state_input_port(arm)
        port.FixValue(pc, np.zeros(port.size()))
    return seconds / timed_advance(sim, seconds)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    print(f"machine: {platform.node()} {platform.machine()} {os.cpu_count()} cores, python {platform.python_version()}")
    for name, fn in (("full fault-free diagram", full_rate), ("station alone", station_rate), ("bare plant", bare_rate)):
        rates = {"ideal": [], "realistic": []}
        for _ in range(args.repeats):
            for profile in rates:
                rates[profile].append(fn(profile, args.seconds))
        med = {p: statistics.median(r) for p, r in rates.items()}
        print(
            f"{name}, {args.seconds:.0f} s simulated, median of {args.repeats}: ideal {med['ideal']:.1f}x realtime, "
            f"realistic {med['realistic']:.1f}x; realistic / ideal wall time {med['ideal'] / med['realistic']:.3f}"
        )


if __name__ == "__main__":
    main()
