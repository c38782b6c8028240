"""The ``coopft`` command line (docs/interface.md §1).

Exit codes: 0 a run that completed (whatever faults it had, diverged included), 1 an internal failure
(reported on stderr, outputs still written), 2 bad input (one line on stderr naming the field: a bad
``--out``, a file or an unwritable directory, is refused before any work); ``coopft simulate``,
``coopft evaluate`` and ``coopft servo`` stopped by Ctrl-C or SIGTERM: 128 + the signal number (130,
143) with one line on stderr (simulate: its outputs written as one set, or the directory left as it was;
evaluate: the finished runs are saved, the same command continues).
"""

import logging
import signal
import sys

from coopft_drake.cli.common import EXIT_BAD_INPUT, EXIT_FAILURE, EXIT_OK, bad_input, one_line
from coopft_drake.cli.evaluate import cmd_evaluate
from coopft_drake.cli.lcmlog import cmd_lcmlog
from coopft_drake.cli.parser import build_parser
from coopft_drake.cli.servo import cmd_servo
from coopft_drake.cli.simulate import cmd_diagram, cmd_scenarios, cmd_simulate
from coopft_drake.cli.train import cmd_train
from coopft_drake.fdi.neural import ModelError
from coopft_drake.plant.models import ModelFileError
from coopft_drake.scenario import ScenarioError

__all__ = ["EXIT_BAD_INPUT", "EXIT_FAILURE", "EXIT_OK", "main"]


def main(argv=None) -> int:
    logging.basicConfig(level=logging.WARNING, format="coopft: %(levelname)s: %(message)s")
    args = build_parser().parse_args(argv)
    try:
        commands = {
            "simulate": cmd_simulate,
            "diagram": cmd_diagram,
            "scenarios": cmd_scenarios,
            "train": cmd_train,
            "evaluate": cmd_evaluate,
            "servo": cmd_servo,
            "lcmlog": cmd_lcmlog,
        }
        return commands[args.command](args)
    except ScenarioError as e:
        return bad_input(one_line(e))
    except ModelError as e:
        print(f"coopft: model error: {one_line(e)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ModelFileError as e:
        print(f"coopft: model error: {one_line(e)}", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt as e:  # outside a command's own handling (its imports, its scenario): nothing written
        print(f"coopft: {args.command} interrupted ({str(e) or 'KeyboardInterrupt'})", file=sys.stderr)
        return 128 + signal.SIGINT
