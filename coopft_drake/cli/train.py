"""``coopft train``: the options checked, then coopft_drake.training.train (data runs, MLPs, RBFN)."""

import json
import math
import sys
from pathlib import Path

from coopft_drake.cli.common import EXIT_FAILURE, EXIT_OK, bad_input, check_out, one_line
from coopft_drake.scenario import ScenarioError


def cmd_train(args) -> int:
    from coopft_drake.fdi.networks import TrainingDataError
    from coopft_drake.fdi.training import BUDGETS
    from coopft_drake.scenario import FDI_METHODS, PLANT_PROFILES
    from coopft_drake.training import train

    if args.from_runs is not None:
        return _train_from_runs(args)
    if args.mode_runs is not None and args.mode_runs < (1 if args.modes_for else 0):
        return bad_input(f"--mode-runs must be >= {1 if args.modes_for else 0}, got {args.mode_runs}")
    if args.modes_for is not None:
        return _add_modes(args)
    for option, value, allowed in (
        ("--budget", args.budget, BUDGETS),
        ("--method", args.method, FDI_METHODS),
        ("--profile", args.profile, (None, *PLANT_PROFILES)),
    ):
        if value not in allowed:
            return bad_input(f"{option} {value!r} (allowed: {', '.join(a for a in allowed if a)})")
    if args.seed < 0:
        return bad_input(f"--seed must be >= 0, got {args.seed}")
    for name in ("arms", "mlp_runs", "per_class", "fault_free", "epochs"):
        value = getattr(args, name)
        if value is not None and value < (2 if name == "arms" else 1):
            return bad_input(f"--{name.replace('_', '-')} must be >= {2 if name == 'arms' else 1}, got {value}")
    if args.workers is not None and args.workers < 1:
        return bad_input(f"--workers must be >= 1, got {args.workers}")
    if not (math.isfinite(args.period) and 0.0 < args.period <= 0.2):
        return bad_input(f"--period must be in (0, 0.2] s, got {args.period}")
    if args.residual_leak is not None and not 0.0 <= args.residual_leak < 1.0:
        return bad_input(f"--residual-leak must be in [0, 1), got {args.residual_leak}")
    if args.method == "paper" and args.residual_leak not in (None, 0.0):
        return bad_input(f"--residual-leak {args.residual_leak} with --method paper (allowed: 0, the paper's raw residual)")
    if args.data is not None and not Path(args.data).is_dir():
        return bad_input(f"--data: {args.data!r} is not a directory (allowed: a directory written by coopft train)")
    if args.data is not None:
        bad_data = _check_run_data(Path(args.data))
        if bad_data is not None:
            return bad_input(bad_data)
    overrides = ([json.dumps({"plant": {"profile": args.profile}})] if args.profile else []) + list(args.set)
    if args.data is not None and overrides:
        return bad_input("--set/--profile with --data: the reused runs keep their own scenario (allowed: one or the other)")
    bad = _bad_overrides_or_out(args, overrides, args.arms, args.period, args.method)
    if bad is not None:
        return bad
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
            mode_runs=args.mode_runs or 0,
            progress=not args.no_progress,
        )
    except TrainingDataError as e:
        print(f"coopft: training stopped: {e}", file=sys.stderr)
        return EXIT_FAILURE
    return EXIT_OK


def _bad_overrides_or_out(args, overrides, arms: int, period: float, method: str) -> int | None:
    """Exit code 2 (its line printed) for an override a training run refuses or an unwritable --out;
    None when both are fine. Checked before any simulation."""
    from coopft_drake.fdi.training import check_training_overrides

    try:
        check_training_overrides(overrides, arms=arms, period=period, method=method)
    except ScenarioError as e:
        return bad_input(f"{'--set' if args.set else '--profile'}: {e}")
    bad_out = check_out(args.out)
    return None if bad_out is None else bad_input(bad_out)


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
            return f"--data: {str(f)!r} is not readable run data ({type(e).__name__}: {one_line(e)})"
    return None


FROM_RUNS_EXCLUDES = ("data", "set", "profile", "mlp_runs", "per_class", "fault_free", "mode_runs", "modes_for")
"""Options that choose or make simulated data, refused with --from-runs (the runs are the data)."""

MODES_FOR_EXCLUDES = ("data", "from_runs", "mlp_runs", "per_class", "fault_free", "residual_leak")
"""Options of a new model's training, refused with --modes-for (the model is given)."""
MODES_FOR_FROM_MODEL = {"arms": 2, "period": 0.05, "method": "default", "budget": "default"}
"""Options --modes-for takes from the model file: refused when set to anything but their default."""


def _add_modes(args) -> int:
    """``coopft train --modes-for MODEL``: the model and the options checked before anything is simulated."""
    from coopft_drake.fdi.neural_model import ModelError, load_model
    from coopft_drake.fdi.training_runs import MODE_RUNS_PER_CLASS
    from coopft_drake.training import add_modes

    for name in MODES_FOR_EXCLUDES:
        if getattr(args, name) not in (None, []):
            return bad_input(f"--{name.replace('_', '-')} with --modes-for (allowed: one or the other: the model is given)")
    for name, default in MODES_FOR_FROM_MODEL.items():
        if getattr(args, name) != default:
            return bad_input(f"--{name} with --modes-for (allowed: none: the model's own is used)")
    for option, value, low in (("--seed", args.seed, 0), ("--epochs", args.epochs, 1), ("--workers", args.workers, 1)):
        if value is not None and value < low:
            return bad_input(f"{option} must be >= {low}, got {value}")
    try:
        model = load_model(args.modes_for)
    except ModelError as e:
        return bad_input(f"--modes-for: {one_line(e)}")
    if model.residual != "mlp" or "training" not in model.meta:
        return bad_input(f"--modes-for: {args.modes_for} has no MLPs with a training report (allowed: a coopft train model)")
    profile = str(model.meta.get("profile", "ideal"))
    if args.profile not in (None, profile):
        return bad_input(
            f"--profile {args.profile} with --modes-for a model trained on the {profile} plant (allowed: {profile})"
        )
    overrides = ([json.dumps({"plant": {"profile": profile}})] if profile != "ideal" else []) + list(args.set)
    bad = _bad_overrides_or_out(args, overrides, model.num_arms, model.control_period, model.method)
    if bad is not None:
        return bad
    from coopft_drake.fdi.networks import TrainingDataError

    try:
        add_modes(
            args.modes_for,
            args.out,
            seed=args.seed,
            workers=args.workers,
            overrides=overrides,
            per_class=MODE_RUNS_PER_CLASS if args.mode_runs is None else args.mode_runs,
            epochs=args.epochs,
            progress=not args.no_progress,
        )
    except TrainingDataError as e:
        print(f"coopft: training stopped: {one_line(e)}", file=sys.stderr)
        return EXIT_FAILURE
    return EXIT_OK


def _train_from_runs(args) -> int:
    """``coopft train --from-runs DIR...``: every directory read and checked before anything is written."""
    from coopft_drake.fdi.networks import TrainingDataError
    from coopft_drake.fdi.training import method_residual_leak
    from coopft_drake.recorded_runs import RecordedRunError, recorded_runs
    from coopft_drake.training import train_from_runs

    for name in FROM_RUNS_EXCLUDES:
        if getattr(args, name) not in (None, []):
            return bad_input(f"--{name.replace('_', '-')} with --from-runs (allowed: one or the other: the runs are the data)")
    if args.epochs < 1:
        return bad_input(f"--epochs must be >= 1, got {args.epochs}")
    if args.seed < 0:
        return bad_input(f"--seed must be >= 0, got {args.seed}")
    try:
        method_residual_leak(args.method, args.residual_leak)
    except ValueError as e:
        return bad_input(f"--method/--residual-leak: {e}")
    try:
        recorded_runs(args.from_runs)  # every directory and the data's size checked before any output
    except RecordedRunError as e:
        return bad_input(f"--from-runs: {one_line(e)}")
    bad_out = check_out(args.out)
    if bad_out is not None:
        return bad_input(bad_out)
    try:
        train_from_runs(
            args.out,
            args.from_runs,
            seed=args.seed,
            method=args.method,
            epochs=args.epochs,
            residual_leak=args.residual_leak,
            progress=not args.no_progress,
        )
    except (TrainingDataError, RecordedRunError) as e:
        print(f"coopft: training stopped: {one_line(e)}", file=sys.stderr)
        return EXIT_FAILURE
    return EXIT_OK
