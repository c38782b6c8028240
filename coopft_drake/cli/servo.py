"""``coopft servo``: the servo-board stand-in (coopft_drake.hardware.servo.ServoBoard) on the LCM bus."""

import json
import signal
import sys

from coopft_drake.cli.common import EXIT_OK, bad_input, check_out, scenario_from, sigterm_as_interrupt


def cmd_servo(args) -> int:
    import yaml

    from coopft_drake.hardware.servo import ServoBoard

    overrides = list(args.set)
    if args.lcm_url is not None:
        overrides.append(yaml.safe_dump({"lcm_url": args.lcm_url}))
    if args.mode is not None:
        overrides.append(yaml.safe_dump({"link": {"mode": args.mode}}))
    scenario = scenario_from(args.scenario, overrides)
    if args.out is not None:
        bad_out = check_out(args.out)
        if bad_out is not None:
            return bad_input(bad_out)
    board = None
    with sigterm_as_interrupt() as received:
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
