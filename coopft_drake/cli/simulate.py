"""``coopft simulate`` (one scenario: summary.json, logs, figures/), ``coopft scenarios`` and ``coopft diagram``."""

import dataclasses
import json
import shutil
import signal
import subprocess
import sys
from pathlib import Path

from coopft_drake.cli.common import EXIT_FAILURE, EXIT_OK, bad_input, check_out, one_line, scenario_from
from coopft_drake.fdi.neural import ModelError
from coopft_drake.plant.models import ModelFileError
from coopft_drake.scenario import ScenarioError
from coopft_drake.simulation.interrupts import polled_interrupts


def cmd_simulate(args) -> int:
    # A Ctrl-C / SIGTERM from here on is recorded and stops the run at its next tick (never raised in the
    # middle of anything); one while the command is already stopping is recorded too.
    with polled_interrupts() as received:
        return _simulate(args, received)


def _simulate(args, received: list) -> int:
    scenario = scenario_from(args.scenario, args.set, args.scenario_name)  # bad input first, before any heavy import
    from coopft_drake.simulation.run import simulate

    bad_out = check_out(args.out)
    if bad_out is not None:
        return bad_input(bad_out)
    if args.replay:
        scenario = dataclasses.replace(scenario, replay=True)
    meshcat = None
    if args.meshcat or args.meshcat_port is not None:
        meshcat, why = _open_meshcat(args.meshcat_port)
        if meshcat is None:
            return bad_input(why)
        print(f"coopft: Meshcat live view at {meshcat.web_url()}", file=sys.stderr, flush=True)
    before = _summary_run_id(args.out)
    try:
        result = simulate(
            scenario, out_dir=args.out, progress=not args.no_progress, meshcat=meshcat
        )  # writes its outputs on an interrupt too
        if received:  # a signal after the last tick (while the outputs were written): they are in place
            raise KeyboardInterrupt("" if received[0] == signal.SIGINT else signal.Signals(received[0]).name)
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
            f"coopft: simulation failed: {type(e).__name__}: {one_line(e)}{_outputs_note(e, args.out, before)}",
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


def _open_meshcat(port) -> tuple:
    """(Meshcat, None) serving on ``port`` (None: the first free one from 7000), or (None, the one-line
    reason) when the port is out of range or no port can be opened."""
    if port is not None and port != 0 and not 1024 <= port <= 65535:
        return None, f"--meshcat-port {port}: out of range (allowed: 1024-65535, or 0 for any free port)"
    from coopft_drake.simulation.visualization import open_meshcat

    try:
        return open_meshcat(port), None
    except RuntimeError as e:
        where = f"port {port}" if port is not None else "any port from 7000"
        return None, f"--meshcat: could not open a Meshcat server on {where} ({one_line(e)})"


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


def cmd_scenarios(args) -> int:
    from coopft_drake.scenario import shipped_scenarios

    names = shipped_scenarios()
    width = max(len(n) for n in names)
    for name, description in names.items():
        print(f"{name:<{width}}  {description}")
    return EXIT_OK


def cmd_diagram(args) -> int:
    scenario = scenario_from(args.scenario, args.set, args.scenario_name)
    from coopft_drake.simulation.diagram import build_diagram

    bad_out = check_out(args.out)
    if bad_out is not None:
        return bad_input(bad_out)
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
