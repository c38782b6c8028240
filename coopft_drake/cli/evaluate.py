"""``coopft evaluate``: the options checked, then the Table 1 campaign (coopft_drake.evaluation.table1)."""

import math
import re
import signal
import sys
from pathlib import Path

from coopft_drake.cli.common import EXIT_FAILURE, EXIT_OK, bad_input, check_out, sigterm_as_interrupt
from coopft_drake.fdi.neural import ModelError


def cmd_evaluate(args) -> int:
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
        return bad_input(f"--sets {args.sets!r} is not a list of set numbers (allowed: {allowed_sets})")
    if not sets or any(x not in SETS for x in sets) or len(set(sets)) != len(sets):
        return bad_input(f"--sets {args.sets!r} (allowed: a comma-separated list of distinct sets among {allowed_sets})")
    if args.faults not in PROTOCOLS:
        return bad_input(f"--faults {args.faults!r} (allowed: {', '.join(PROTOCOLS)})")
    for name in ("runs_per_class", "fault_free"):
        if getattr(args, name) < 1:
            return bad_input(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.workers is not None and args.workers < 1:
        return bad_input(f"--workers must be >= 1, got {args.workers}")
    for name, allowed in (("profile", PROFILES), ("method", METHODS), ("split", SPLITS)):
        if getattr(args, name) not in allowed:
            return bad_input(f"--{name} {getattr(args, name)!r} (allowed: {', '.join(allowed)})")
    if re.fullmatch(r"[0-9]+", args.seed.strip()) is None:
        return bad_input(f"--seed {args.seed!r} (allowed: an integer >= 0)")
    seed = int(args.seed.strip())
    if args.model is not None:
        try:
            with open(args.model, "rb") as f:
                f.read(1)
            load_model(args.model, 2)
        except OSError as e:
            why = e.strerror or e
            return bad_input(f"--model {args.model!r}: cannot read it ({why}; allowed: a model file made by coopft train)")
        except ModelError as e:
            return bad_input(f"--model {args.model!r}: {e}")
    runs_per_set = args.runs_per_class * 6 * len(PROTOCOLS[args.faults]) + args.fault_free
    if runs_per_set >= MAX_RUNS_PER_SET:
        return bad_input(f"--runs-per-class / --fault-free give {runs_per_set} runs per set (allowed: < {MAX_RUNS_PER_SET})")
    if not math.isfinite(args.duration) or args.duration <= LATEST_ONSET:
        return bad_input(f"--duration must be a number > {LATEST_ONSET} s (the latest fault onset), got {args.duration}")
    scheduler = None
    if args.scheduler is not None:
        try:
            scheduler = check_scheduler(args.scheduler)
        except SchedulerError as e:
            return bad_input(str(e))
    bad_out = check_out(args.out)
    if bad_out is not None:
        return bad_input(bad_out)
    with sigterm_as_interrupt() as received:
        try:
            return _run_evaluate(args, evaluate, sets, seed, scheduler)
        except (CampaignParamsError, SchedulerError) as e:
            return bad_input(str(e))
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
