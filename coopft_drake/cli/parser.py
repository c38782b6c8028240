"""The ``coopft`` argument parser: one subcommand per command module of this package (docs/interface.md §1)."""

import argparse


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="coopft", description="Fault tolerance for cooperative robot arms (Drake).")
    sub = p.add_subparsers(dest="command", required=True)

    sim = sub.add_parser("simulate", help="run one scenario; writes summary.json, log.npz, figures/")
    sim.add_argument(
        "--scenario", metavar="FILE", help="scenario YAML (default: the embedded default, the paper's Fig 3 FSJF case)"
    )
    sim.add_argument(
        "--scenario-name", metavar="NAME", help="a scenario shipped with the package (coopft scenarios lists them)"
    )
    sim.add_argument("--out", metavar="DIR", default="out/simulate", help="output directory (default: out/simulate)")
    sim.add_argument(
        "--set",
        metavar="YAML",
        action="append",
        default=[],
        help="override YAML applied after the file, e.g. --set 'plant: {arms: 3}' (repeatable)",
    )
    sim.add_argument("--no-progress", action="store_true", help="no progress bar")
    sim.add_argument(
        "--replay",
        action="store_true",
        help="also write DIR/replay.html (a self-contained Meshcat recording, top-down) and figures/animation.gif "
        "(= --set 'replay: true')",
    )
    sim.add_argument(
        "--meshcat",
        action="store_true",
        help="serve a live Meshcat view of the run (its URL on stderr; the run is paced at real time)",
    )
    sim.add_argument(
        "--meshcat-port",
        metavar="PORT",
        type=int,
        default=None,
        help="port of the --meshcat server, 1024-65535 or 0 for any free one (implies --meshcat; default: the first "
        "free one from 7000)",
    )

    tr = sub.add_parser(
        "train", help="generate data, train the neural FDI (per-arm MLPs + RBFN); writes the model and a report"
    )
    tr.add_argument("--out", metavar="DIR", default="out/train", help="output directory (default: out/train)")
    tr.add_argument("--seed", type=int, default=0, help="seed of every training run (default 0)")
    tr.add_argument("--workers", type=int, default=None, help="simulation processes (default: all cores)")
    tr.add_argument("--arms", type=int, default=2, help="number of arms (default 2)")
    tr.add_argument(
        "--data", metavar="DIR", default=None, help="reuse the run data saved in DIR (mlp_runs.npz, rbfn_runs.npz)"
    )
    tr.add_argument(
        "--budget",
        default="default",
        help="data budget: default (250 MLP runs; 30 runs per class + 20 fault-free for the RBFN) or paper "
        "(§6: 50 MLP runs, 3250 patterns; 240 faulty + 20 fault-free RBFN runs); explicit counts below win",
    )
    tr.add_argument(
        "--method",
        default="default",
        help="default (RBFN on the accumulated residual, --residual-leak 0.5) or paper (the raw residual: leak 0; "
        "the model serves fdi.method paper)",
    )
    tr.add_argument(
        "--profile", default=None, help="plant profile of every run: ideal or realistic (= --set 'plant: {profile: X}')"
    )
    tr.add_argument(
        "--set",
        metavar="YAML",
        action="append",
        default=[],
        help="scenario override applied to every training run after its own keys, e.g. --set 'sensors: {position_noise_std: "
        "2.0e-4}' (repeatable; after --profile)",
    )
    tr.add_argument(
        "--mlp-runs", type=int, default=None, help="fault-free runs for the MLPs (default: the budget's, 250 / 50)"
    )
    tr.add_argument(
        "--per-class", type=int, default=None, help="runs per FSJF/LJF class for the RBFN (default: the budget's, 30 / 20)"
    )
    tr.add_argument("--fault-free", type=int, default=None, help="fault-free runs for the RBFN (default: the budget's, 20)")
    tr.add_argument(
        "--epochs", type=int, default=2000, help="MLP training epochs: full-batch L-BFGS iterations (default 2000)"
    )
    tr.add_argument(
        "--mode-runs",
        type=int,
        default=None,
        help="runs per FSJF/LJF class for per-mode MLPs (each arm's MLP while another arm's declared fault has it "
        "under a reconfigured law; docs/results.md 'Per-mode MLPs'); default 0, or 20 with --modes-for",
    )
    tr.add_argument(
        "--modes-for",
        metavar="MODEL",
        default=None,
        help="add per-mode MLPs to this trained model file (its MLPs, RBFN and calibration kept) instead of training "
        "a new model; the runs use the model's arm count, control period, method and plant profile; writes "
        "OUT/model_m{m}.npz",
    )
    tr.add_argument(
        "--residual-leak",
        type=float,
        default=None,
        help="lambda of the accumulated residual r_k + lambda r_acc,k-1 the RBFN classifies, in [0, 1) "
        "(default: the method's, 0.5 / paper 0)",
    )
    tr.add_argument("--period", type=float, default=0.05, help="control period [s] the model is for (default 0.05)")
    tr.add_argument("--no-progress", action="store_true", help="no progress bars")
    tr.add_argument(
        "--from-runs",
        metavar="DIR",
        nargs="+",
        default=None,
        help="train on recorded run directories (log.parquet from coopft simulate or coopft lcmlog, faults.yaml "
        "sidecar for hardware runs; docs/training_from_runs.md) instead of simulating; arms and period are the runs'",
    )

    ev = sub.add_parser("evaluate", help="the Table 1 campaign: table.json, table.md and per-run records")
    ev.add_argument("--sets", default="1,2,3", help="comma-separated sets among 1,2,3 (default 1,2,3)")
    ev.add_argument("--runs-per-class", type=int, default=30, help="runs per fault class (default 30)")
    ev.add_argument("--fault-free", type=int, default=15, help="fault-free runs per set (default 15)")
    ev.add_argument(
        "--faults",
        default="paper",
        help="paper (FSJF, LJF), all (FSJF, LJF, JPF, JVF) or multi (two faults per run: joint+joint on different "
        "arms, joint+sensor, sensor+sensor; runs last at least 5 s)",
    )
    ev.add_argument(
        "--seed",
        metavar="S",
        default="0",
        help="campaign seed, any integer >= 0 (default 0): the run seeds are drawn from (split, S, trajectory group) "
        "with numpy's SeedSequence, so two seeds never share runs",
    )
    ev.add_argument(
        "--split",
        metavar="validation|test",
        default="test",
        help="run seeds: validation in [2**51, 2**52) (tune on it; the held-out runs of actuator_campaign, seeds "
        "9000000+, are validation too), test in [2**52, 2**53) (report from it); both disjoint from the training "
        "seeds (below 2**40) (default test)",
    )
    ev.add_argument("--profile", metavar="ideal|realistic", default="ideal", help="plant profile of every run (default ideal)")
    ev.add_argument("--method", metavar="default|paper", default="default", help="FDI method of every run (default default)")
    ev.add_argument(
        "--model",
        metavar="FILE",
        default=None,
        help="the neural FDI model file to evaluate (made by coopft train; default: the shipped model)",
    )
    ev.add_argument(
        "--set",
        metavar="YAML",
        action="append",
        default=[],
        help="scenario override YAML for every run, after the run's own keys and the options above, e.g. "
        "--set 'fdi: {consecutive: 3}' (repeatable)",
    )
    ev.add_argument(
        "--workers", type=int, default=None, help="local simulation processes (default: all cores; not used with --scheduler)"
    )
    ev.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="run on the Dask distributed cluster whose scheduler is at ADDRESS (e.g. tcp://host:8786) instead of locally",
    )
    ev.add_argument("--duration", type=float, default=3.0, help="simulated seconds per run, > 1.5 (default 3)")
    ev.add_argument(
        "--out",
        metavar="DIR",
        default="out/evaluate",
        help="campaign directory (default: out/evaluate); the same command again continues a stopped campaign",
    )
    ev.add_argument("--no-progress", action="store_true", help="no progress bar")

    sv = sub.add_parser(
        "servo", help="servo-board stand-in: the simulated station (plant, sensors, faults) behind LCM for a hardware run"
    )
    sv.add_argument("--lcm-url", metavar="URL", help="LCM bus, e.g. udpm://239.255.76.67:7667?ttl=0 (default: the scenario's)")
    sv.add_argument(
        "--scenario", metavar="FILE", help="the board's scenario: plant, sensors, faults (default: the embedded default)"
    )
    sv.add_argument("--set", metavar="YAML", action="append", default=[], help="override YAML after the file (repeatable)")
    sv.add_argument("--mode", choices=("lockstep", "realtime"), help="link mode (default: the scenario's link.mode)")
    sv.add_argument("--out", metavar="DIR", default=None, help="write the board's summary.json and log.npz (true motion) here")

    dg = sub.add_parser("diagram", help="write a scenario's diagram as graphviz .dot and .svg")
    dg.add_argument("--out", metavar="DIR", default="out/diagram", help="output directory (default: out/diagram)")
    dg.add_argument("--scenario", metavar="FILE", help="scenario YAML (default: the embedded default scenario)")
    dg.add_argument("--scenario-name", metavar="NAME", help="a scenario shipped with the package")
    dg.add_argument("--set", metavar="YAML", action="append", default=[], help="override YAML after the file (repeatable)")

    sub.add_parser("scenarios", help="list the scenarios shipped with the package, one line each")

    ll = sub.add_parser(
        "lcmlog", help="turn an lcm-logger recording of a hardware run into a run directory (log.parquet, summary.json)"
    )
    ll.add_argument("log", metavar="LOG", help="the lcm-logger file (servo_status_t and servo_command_t messages)")
    ll.add_argument("--out", metavar="DIR", required=True, help="run directory to write (log.parquet, summary.json)")
    ll.add_argument("--status-channel", metavar="CHAN", default=None, help="status channel (default COOPFT_SERVO_STATUS)")
    ll.add_argument("--command-channel", metavar="CHAN", default=None, help="command channel (default COOPFT_SERVO_COMMAND)")
    return p
