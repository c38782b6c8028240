"""Are two checkouts' simulations identical, sample for sample? Saves or compares the logs of a fixed set of scenarios
(a diagnostic: regression is judged by benchmarks/compare_decisions.py).

Save the logs with the old checkout, then compare the new one's byte for byte (e.g. to show that a change
meant to be pure speed work changed no arithmetic):

    git worktree add /tmp/base SHA
    .venv/bin/python benchmarks/compare_logs.py save /tmp/base /tmp/base_logs
    .venv/bin/python benchmarks/compare_logs.py compare . /tmp/base_logs

Each checkout runs in its own process (its ``coopft_drake`` first on sys.path). The scenarios cover the
fault-free run, every fault kind, three arms, non-finite readings, the paper's thresholds and the active
isolation test.
"""

import sys
from pathlib import Path

import numpy as np

FIG3 = """{duration: 5.0, seed: 0, plant: {arms: 2, load_mass: 0.45}, trajectory: {goal: [0.03, 0.02, 0.1], duration: 3.0},
  faults: [{kind: FSJF, arm: 1, joint: 1, onset: 1.0}], reconfiguration: current_velocity}"""

CASES = {
    "fault_free": "{}",
    "fig3_fsjf": FIG3,
    "fig6_jpf": "{duration: 5.0, faults: [{kind: JPF, arm: 1, joint: 2, onset: 1.0, mode: bias, magnitude: 0.2}]}",
    "jvf": "{duration: 5.0, faults: [{kind: JVF, arm: 2, joint: 3, onset: 1.0, mode: bias, magnitude: 0.5}]}",
    "ljf": "{duration: 5.0, faults: [{kind: LJF, arm: 2, joint: 1, onset: 1.2}]}",
    "m3_fsjf": "{duration: 4.0, plant: {arms: 3}, faults: [{kind: FSJF, arm: 3, joint: 2, onset: 1.0}]}",
    "jpf_nonfinite": "{duration: 3.0, faults: [{kind: JPF, arm: 2, joint: 1, onset: 1.0, mode: nonfinite}]}",
    "m3_jvf": "{duration: 3.0, plant: {arms: 3}, faults: [{kind: JVF, arm: 2, joint: 1, onset: 0.5, magnitude: 0.3}]}",
    "m3_jvf_drift": "{duration: 3.0, plant: {arms: 3}, faults: [{kind: JVF, arm: 3, joint: 2, onset: 0.8, mode: drift,"
    " magnitude: 0.4}]}",
    "m3_jpf_frozen": "{duration: 3.0, plant: {arms: 3}, faults: [{kind: JPF, arm: 1, joint: 3, onset: 1.0, mode: frozen}]}",
    "paper_gammas": "{duration: 3.0, fdi: {gamma_p1: 0.05, gamma_p2: 0.05, gamma_v1: 1.5, gamma_v2: 1.5},"
    " faults: [{kind: JVF, arm: 1, joint: 2, onset: 1.0, mode: bias, magnitude: 0.5}]}",
    "active_isolation": FIG3[:-1] + ", active_isolation: true}",
}


def run(yaml_text: str) -> dict:
    from pydrake.common.yaml import yaml_load_typed
    from pydrake.systems.analysis import Simulator

    from coopft_drake.scenario import Scenario
    from coopft_drake.simulation.diagram import build_diagram

    s = yaml_load_typed(schema=Scenario, data=yaml_text, defaults=Scenario())
    built = build_diagram(s)
    sim = Simulator(built.diagram)
    sim.Initialize()
    sim.AdvanceTo(s.duration)
    ctx = sim.get_context()
    out = {}
    for name, logged in built.loggers.items():  # a LoggedSignal (session 3 on) or a VectorLogSink
        if hasattr(logged, "read"):
            t, data = logged.read(ctx)
        else:
            lg = logged.FindLog(ctx)
            t, data = lg.sample_times(), lg.data()
        out[name], out[name + "_time"] = np.array(data), np.array(t)
    return out


def main():
    mode, root, store = sys.argv[1], str(Path(sys.argv[2]).resolve()), Path(sys.argv[3])
    sys.path.insert(0, root)
    import coopft_drake

    assert coopft_drake.__file__.startswith(root), f"{coopft_drake.__file__} is not under {root}"
    store.mkdir(parents=True, exist_ok=True)
    differ = 0
    for name, text in CASES.items():
        logs = run(text)
        if mode == "save":
            np.savez(store / f"{name}.npz", **logs)
            print(f"{name}: saved")
            continue
        ref = np.load(store / f"{name}.npz")
        diffs = [
            k for k in ref.files if k not in logs or ref[k].shape != logs[k].shape or ref[k].tobytes() != logs[k].tobytes()
        ]
        differ += bool(diffs)
        print(f"{name}: {'bit-identical' if not diffs else 'DIFFERS in ' + ', '.join(diffs)}")
    sys.exit(1 if differ else 0)


if __name__ == "__main__":
    main()
