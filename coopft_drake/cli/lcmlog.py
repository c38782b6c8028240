"""``coopft lcmlog LOG --out DIR``: an ``lcm-logger`` recording of a hardware run as a run directory
(log.parquet, transitions.parquet, summary.json: coopft_drake.hardware.lcmlog)."""

import sys

from coopft_drake.cli.common import EXIT_OK, bad_input, check_out


def cmd_lcmlog(args) -> int:
    from coopft_drake.hardware.lcmlog import LcmLogError, foreign_run, write_lcmlog_run
    from coopft_drake.scenario import LinkConfig

    link = LinkConfig()
    bad_out = check_out(args.out)
    if bad_out is not None:
        return bad_input(bad_out)
    occupied = foreign_run(args.out)
    if occupied is not None:
        return bad_input(f"--out {occupied}")
    try:
        summary = write_lcmlog_run(
            args.log,
            args.out,
            status_channel=args.status_channel or link.status_channel,
            command_channel=args.command_channel or link.command_channel,
        )
    except LcmLogError as e:
        return bad_input(f"LOG {e}")
    except FileExistsError as e:
        return bad_input(f"--out {e}")
    except OSError as e:
        return bad_input(f"--out {str(args.out)!r} could not be written ({e.strerror or e})")
    print(
        f"coopft lcmlog: {summary['ticks']} ticks, {summary['arms']} arms, period {summary['control_period']:g} s "
        f"-> {args.out}/log.parquet",
        file=sys.stderr,
    )
    return EXIT_OK
