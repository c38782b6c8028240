"""The ``coopft`` command line (SPEC §4).

Exit codes: 0 a run that completed (whatever faults it had, diverged included), 1 an internal failure
(reported on stderr, outputs still written), 2 bad input (one line on stderr naming the field: a bad
``--out``, a file or an unwritable directory, is refused before any work); ``coopft simulate``,
``coopft evaluate`` and ``coopft servo`` stopped by Ctrl-C or SIGTERM: 128 + the signal number (130,
143) with one line on stderr (simulate: its outputs written as one set, or the directory left as it was;
evaluate: the finished runs are saved, the same command continues).
"""

import argparse
import contextlib
import json
import logging
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

from coopft_drake.fdi.neural import ModelError
from coopft_drake.plant.models import ModelFileError
from coopft_drake.scenario import DEFAULT_SCENARIO_YAML, ScenarioError, load_scenario

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT = 0, 1, 2


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="coopft", description="Fault tolerance for cooperative robot arms (Drake).")
    sub = p.add_subparsers(dest="command", required=True)

    sim = sub.add_parser("simulate", help="run one scenario; writes summary.json, log.npz, figures/")
    sim.add_argument(
        "--scenario", metavar="FILE", help="scenario YAML (default: the embedded default, the paper's Fig 3 FSJF case)"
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
    tr.add_argument("--epochs", type=int, default=8000, help="MLP training epochs (default 8000)")
    tr.add_argument(
        "--residual-leak",
        type=float,
        default=None,
        help="lambda of the accumulated residual r_k + lambda r_acc,k-1 the RBFN classifies, in [0, 1) "
        "(default: the method's, 0.5 / paper 0)",
    )
    tr.add_argument("--period", type=float, default=0.05, help="control period [s] the model is for (default 0.05)")
    tr.add_argument("--no-progress", action="store_true", help="no progress bars")

    ev = sub.add_parser("evaluate", help="the Table 1 campaign: table.json, table.md and per-run records")
    ev.add_argument("--sets", default="1,2,3", help="comma-separated sets among 1,2,3 (default 1,2,3)")
    ev.add_argument("--runs-per-class", type=int, default=30, help="runs per fault class (default 30)")
    ev.add_argument("--fault-free", type=int, default=15, help="fault-free runs per set (default 15)")
    ev.add_argument("--faults", default="paper", help="paper (FSJF, LJF) or all (FSJF, LJF, JPF, JVF)")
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

    dg = sub.add_parser("diagram", help="write the default scenario's diagram as graphviz .dot and .svg")
    dg.add_argument("--out", metavar="DIR", default="out/diagram", help="output directory (default: out/diagram)")
    dg.add_argument("--scenario", metavar="FILE", help="scenario YAML (default: the embedded default scenario)")
    return p


def _bad_input(msg: str) -> int:
    print(f"coopft: error: {msg}", file=sys.stderr)
    return EXIT_BAD_INPUT


def _check_out(out) -> str | None:
    """None when ``out`` is a writable directory or can be created as one, else the one-line reason naming
    --out. Nothing is created here (a command that then refuses another option leaves no directory
    behind): the nearest existing ancestor must be a directory in which a temporary file can be created
    and removed."""
    p = Path(out)
    if p.exists() and not p.is_dir():
        return f"--out {str(out)!r} exists and is not a directory (allowed: a directory, or a path to create)"
    probe = p
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        return f"--out {str(out)!r}: {str(probe)!r} is not a directory (allowed: a directory, or a path to create)"
    try:
        fd, name = tempfile.mkstemp(prefix=".coopft-write-check-", dir=probe)
        os.close(fd)
        os.unlink(name)
    except OSError as e:
        return f"--out {str(out)!r} is not writable ({e.strerror or e})"
    return None


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split())


def _scenario(filename, overrides):
    """The scenario file plus overrides; without a file, the embedded default (the paper's Fig 3 case)."""
    if filename is None:
        return load_scenario(None, [DEFAULT_SCENARIO_YAML, *overrides])
    return load_scenario(filename, overrides)


def cmd_simulate(args) -> int:
    from coopft_drake.simulation.run import simulate

    scenario = _scenario(args.scenario, args.set)
    bad_out = _check_out(args.out)
    if bad_out is not None:
        return _bad_input(bad_out)
    before = _summary_run_id(args.out)
    with _sigterm_as_interrupt() as received:
        try:
            result = simulate(
                scenario, out_dir=args.out, progress=not args.no_progress
            )  # writes its outputs on an interrupt too
        except (ScenarioError, ModelFileError, ModelError):  # bad input: exit 2 (main)
            raise
        except KeyboardInterrupt as e:
            print(
                f"coopft: simulation interrupted ({str(e) or 'KeyboardInterrupt'}){_outputs_note(e, args.out, before)}",
                file=sys.stderr,
            )
            return 128 + (received[0] if received else signal.SIGINT)
        except Exception as e:
            print(
                f"coopft: simulation failed: {type(e).__name__}: {_one_line(e)}{_outputs_note(e, args.out, before)}",
                file=sys.stderr,
            )
            return EXIT_FAILURE
    s = result.summary
    print(
        json.dumps(
            {k: s[k] for k in ("completed", "diverged", "sim_time", "wall_time", "final_load_error", "max_loop_closure_error")}
        )
    )
    return EXIT_OK


def _summary_run_id(out):
    """The run_id of ``out``/summary.json (None: none there, or unreadable)."""
    try:
        return json.loads((Path(out) / "summary.json").read_text()).get("run_id")
    except (OSError, ValueError, AttributeError):
        return None


def _outputs_note(e: BaseException, out, before) -> str:
    """Where the outputs of an interrupted or failed simulation are: ``simulate`` tags the exception with
    the directory it wrote them to, else a new run_id in summary.json tells (``before``: the one there
    before the run); an interrupt while writing leaves the directory as it was."""
    if not out:
        return ""
    if getattr(e, "coopft_outputs", None) is not None or _summary_run_id(out) not in (before, None):
        return f"; partial outputs in {out}"
    return f"; no outputs written ({out} holds what it held before)"


def cmd_diagram(args) -> int:
    from coopft_drake.simulation.diagram import build_diagram

    scenario = _scenario(args.scenario, [])
    bad_out = _check_out(args.out)
    if bad_out is not None:
        return _bad_input(bad_out)
    built = build_diagram(scenario)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    dot_path = out / "coopft_diagram.dot"
    dot_path.write_text(built.diagram.GetGraphvizString(max_depth=2, options={"plant/split": "I/O"}))
    dot = shutil.which("dot")
    if dot is None:
        print(f"coopft: wrote {dot_path}; no 'dot' binary for the SVG (install graphviz)", file=sys.stderr)
        return EXIT_FAILURE
    subprocess.run([dot, "-Tsvg", str(dot_path), "-o", str(out / "coopft_diagram.svg")], check=True)
    print(f"wrote {dot_path} and {out / 'coopft_diagram.svg'}")
    return EXIT_OK


def cmd_train(args) -> int:
    from coopft_drake.fdi.networks import TrainingDataError
    from coopft_drake.fdi.training import BUDGETS, check_training_overrides, train
    from coopft_drake.scenario import FDI_METHODS, PLANT_PROFILES

    for option, value, allowed in (
        ("--budget", args.budget, BUDGETS),
        ("--method", args.method, FDI_METHODS),
        ("--profile", args.profile, (None, *PLANT_PROFILES)),
    ):
        if value not in allowed:
            return _bad_input(f"{option} {value!r} (allowed: {', '.join(a for a in allowed if a)})")
    if args.seed < 0:
        return _bad_input(f"--seed must be >= 0, got {args.seed}")
    for name in ("arms", "mlp_runs", "per_class", "fault_free", "epochs"):
        value = getattr(args, name)
        if value is not None and value < (2 if name == "arms" else 1):
            return _bad_input(f"--{name.replace('_', '-')} must be >= {2 if name == 'arms' else 1}, got {value}")
    if args.workers is not None and args.workers < 1:
        return _bad_input(f"--workers must be >= 1, got {args.workers}")
    if not (math.isfinite(args.period) and 0.0 < args.period <= 0.2):
        return _bad_input(f"--period must be in (0, 0.2] s, got {args.period}")
    if args.residual_leak is not None and not 0.0 <= args.residual_leak < 1.0:
        return _bad_input(f"--residual-leak must be in [0, 1), got {args.residual_leak}")
    if args.method == "paper" and args.residual_leak not in (None, 0.0):
        return _bad_input(f"--residual-leak {args.residual_leak} with --method paper (allowed: 0, the paper's raw residual)")
    if args.data is not None and not Path(args.data).is_dir():
        return _bad_input(f"--data: {args.data!r} is not a directory (allowed: a directory written by coopft train)")
    if args.data is not None:
        bad_data = _check_run_data(Path(args.data))
        if bad_data is not None:
            return _bad_input(bad_data)
    overrides = ([json.dumps({"plant": {"profile": args.profile}})] if args.profile else []) + list(args.set)
    if args.data is not None and overrides:
        return _bad_input("--set/--profile with --data: the reused runs keep their own scenario (allowed: one or the other)")
    try:  # before any simulation: a bad override names its field
        check_training_overrides(overrides, arms=args.arms, period=args.period, method=args.method)
    except ScenarioError as e:
        return _bad_input(f"{'--set' if args.set else '--profile'}: {e}")
    bad_out = _check_out(args.out)
    if bad_out is not None:
        return _bad_input(bad_out)
    try:
        train(
            args.out,
            seed=args.seed,
            workers=args.workers,
            arms=args.arms,
            budget=args.budget,
            method=args.method,
            overrides=overrides,
            data_dir=args.data,
            mlp_runs=args.mlp_runs,
            per_class=args.per_class,
            fault_free=args.fault_free,
            epochs=args.epochs,
            residual_leak=args.residual_leak,
            period=args.period,
            progress=not args.no_progress,
        )
    except TrainingDataError as e:
        print(f"coopft: training stopped: {e}", file=sys.stderr)
        return EXIT_FAILURE
    return EXIT_OK


def _check_run_data(data: Path) -> str | None:
    """None when the run data files in ``data`` (``coopft train --data``) read, else the reason naming
    the file: a corrupt, foreign or directory-shaped mlp_runs.npz / rbfn_runs.npz."""
    from coopft_drake.fdi import dataset as DS

    for name in ("mlp_runs.npz", "rbfn_runs.npz"):
        f = data / name
        if not f.exists():
            continue
        try:
            if not f.is_file():
                raise IsADirectoryError("not a regular file")
            DS.load_runs(f)
        except Exception as e:  # zip/npz/json/key errors: a corrupt or foreign file
            return f"--data: {str(f)!r} is not readable run data ({type(e).__name__}: {_one_line(e)})"
    return None


def cmd_evaluate(args) -> int:
    import math
    import re

    from coopft_drake.evaluation.engines import SchedulerError, check_scheduler
    from coopft_drake.evaluation.store import CampaignParamsError
    from coopft_drake.evaluation.table1 import (
        LATEST_ONSET,
        MAX_RUNS_PER_SET,
        METHODS,
        PROFILES,
        PROTOCOLS,
        SETS,
        SPLITS,
        CampaignIncomplete,
        evaluate,
    )
    from coopft_drake.fdi.neural import load_model

    allowed_sets = ", ".join(str(k) for k in SETS)
    try:
        sets = [int(x) for x in args.sets.split(",") if x.strip()]
    except ValueError:
        return _bad_input(f"--sets {args.sets!r} is not a list of set numbers (allowed: {allowed_sets})")
    if not sets or any(x not in SETS for x in sets) or len(set(sets)) != len(sets):
        return _bad_input(f"--sets {args.sets!r} (allowed: a comma-separated list of distinct sets among {allowed_sets})")
    if args.faults not in PROTOCOLS:
        return _bad_input(f"--faults {args.faults!r} (allowed: {', '.join(PROTOCOLS)})")
    for name in ("runs_per_class", "fault_free"):
        if getattr(args, name) < 1:
            return _bad_input(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.workers is not None and args.workers < 1:
        return _bad_input(f"--workers must be >= 1, got {args.workers}")
    for name, allowed in (("profile", PROFILES), ("method", METHODS), ("split", SPLITS)):
        if getattr(args, name) not in allowed:
            return _bad_input(f"--{name} {getattr(args, name)!r} (allowed: {', '.join(allowed)})")
    if re.fullmatch(r"[0-9]+", args.seed.strip()) is None:
        return _bad_input(f"--seed {args.seed!r} (allowed: an integer >= 0)")
    seed = int(args.seed.strip())
    if args.model is not None:
        try:
            with open(args.model, "rb") as f:
                f.read(1)
            load_model(args.model, 2)
        except OSError as e:
            why = e.strerror or e
            return _bad_input(f"--model {args.model!r}: cannot read it ({why}; allowed: a model file made by coopft train)")
        except ModelError as e:
            return _bad_input(f"--model {args.model!r}: {e}")
    runs_per_set = args.runs_per_class * 6 * len(PROTOCOLS[args.faults]) + args.fault_free
    if runs_per_set >= MAX_RUNS_PER_SET:
        return _bad_input(f"--runs-per-class / --fault-free give {runs_per_set} runs per set (allowed: < {MAX_RUNS_PER_SET})")
    if not math.isfinite(args.duration) or args.duration <= LATEST_ONSET:
        return _bad_input(f"--duration must be a number > {LATEST_ONSET} s (the latest fault onset), got {args.duration}")
    scheduler = None
    if args.scheduler is not None:
        try:
            scheduler = check_scheduler(args.scheduler)
        except SchedulerError as e:
            return _bad_input(str(e))
    bad_out = _check_out(args.out)
    if bad_out is not None:
        return _bad_input(bad_out)
    with _sigterm_as_interrupt() as received:
        try:
            return _run_evaluate(args, evaluate, sets, seed, scheduler)
        except (CampaignParamsError, SchedulerError) as e:
            return _bad_input(str(e))
        except CampaignIncomplete as e:
            print(f"coopft: campaign incomplete: {e}", file=sys.stderr)
            return EXIT_FAILURE
        except KeyboardInterrupt as e:
            print(
                f"coopft: campaign stopped ({str(e) or 'KeyboardInterrupt'}); the finished runs are saved in {args.out}: "
                "run the same command again to continue",
                file=sys.stderr,
            )
            return 128 + (received[0] if received else signal.SIGINT)


def _run_evaluate(args, evaluate, sets, seed, scheduler) -> int:
    r = evaluate(
        args.out,
        sets=sets,
        protocol=args.faults,
        runs_per_class=args.runs_per_class,
        fault_free=args.fault_free,
        seed=seed,
        duration=args.duration,
        profile=args.profile,
        method=args.method,
        split=args.split,
        model=args.model,
        overrides=args.set,
        workers=args.workers,
        scheduler=scheduler,
        progress=not args.no_progress,
    )
    print((Path(args.out) / "table.md").read_text(), end="")
    ex = r["execution"]
    done = f"{ex['runs_run']} runs run, {ex['runs_reused']} reused"
    print(f"wrote {Path(args.out) / 'table.json'} in {r['wall_time']:.0f} s ({done})")
    return EXIT_OK


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """Within the block SIGTERM raises KeyboardInterrupt (like Ctrl-C), so ``finally`` clauses run: a
    ``coopft servo &`` stopped with ``kill`` still brakes and writes its outputs. Yields a list that holds
    the number of the signal received, if any. No-op outside the main thread (signals go there only)."""
    received = []
    if threading.current_thread() is not threading.main_thread():
        yield received
        return

    def handler(signum, frame):
        received.append(signum)
        raise KeyboardInterrupt(signal.Signals(signum).name)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield received
    finally:
        signal.signal(signal.SIGTERM, previous)


def cmd_servo(args) -> int:
    import yaml

    from coopft_drake.hardware.servo import ServoBoard

    overrides = list(args.set)
    if args.lcm_url is not None:
        overrides.append(yaml.safe_dump({"lcm_url": args.lcm_url}))
    if args.mode is not None:
        overrides.append(yaml.safe_dump({"link": {"mode": args.mode}}))
    scenario = _scenario(args.scenario, overrides)
    if args.out is not None:
        bad_out = _check_out(args.out)
        if bad_out is not None:
            return _bad_input(bad_out)
    board = None
    with _sigterm_as_interrupt() as received:
        try:
            board = ServoBoard(scenario)
            print(f"coopft servo: {scenario.link.mode} on {scenario.lcm_url}, waiting for the controller", file=sys.stderr)
            s = board.run(args.out)  # brakes and writes its outputs on the interrupt too
        except KeyboardInterrupt as e:
            if board is None or board.summary is None:
                done = "before the board ran"
            else:
                done = "every brake engaged" + (f", outputs in {args.out}" if args.out is not None else "")
            print(f"coopft servo: interrupted ({str(e) or 'KeyboardInterrupt'}): {done}", file=sys.stderr)
            return 128 + (received[0] if received else signal.SIGINT)
    keys = ("completed", "stop_reason", "sim_time", "wall_time", "ticks", "commands_received", "watchdog", "final_load_pose")
    print(json.dumps({k: s[k] for k in keys}))
    return EXIT_OK


def main(argv=None) -> int:
    logging.basicConfig(level=logging.WARNING, format="coopft: %(levelname)s: %(message)s")
    args = _parser().parse_args(argv)
    try:
        commands = {
            "simulate": cmd_simulate,
            "diagram": cmd_diagram,
            "train": cmd_train,
            "evaluate": cmd_evaluate,
            "servo": cmd_servo,
        }
        return commands[args.command](args)
    except ScenarioError as e:
        return _bad_input(_one_line(e))
    except ModelError as e:
        print(f"coopft: model error: {_one_line(e)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ModelFileError as e:
        print(f"coopft: model error: {_one_line(e)}", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt as e:  # outside a command's own handling (its imports, its scenario): nothing written
        print(f"coopft: {args.command} interrupted ({str(e) or 'KeyboardInterrupt'})", file=sys.stderr)
        return 128 + signal.SIGINT


if __name__ == "__main__":
    sys.exit(main())
