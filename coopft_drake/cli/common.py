"""What the ``coopft`` commands share: exit codes, the one-line bad-input report, the --out check, the
scenario a command runs, and SIGTERM handled like Ctrl-C."""

import contextlib
import os
import signal
import sys
import tempfile
import threading
from pathlib import Path

from coopft_drake.scenario import DEFAULT_SCENARIO_YAML, ScenarioError, load_scenario, shipped_scenario_text

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT = 0, 1, 2


def bad_input(msg: str) -> int:
    print(f"coopft: error: {msg}", file=sys.stderr)
    return EXIT_BAD_INPUT


def check_out(out) -> str | None:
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


def one_line(e: BaseException) -> str:
    return " ".join(str(e).split())


def scenario_from(filename, overrides, name=None):
    """The scenario file (or the shipped scenario ``name``) plus overrides; with neither, the embedded
    default (the paper's Fig 3 case)."""
    if filename is not None and name is not None:
        raise ScenarioError(
            "--scenario-name", "given together with --scenario", "one of --scenario FILE, --scenario-name NAME"
        )
    if name is not None:
        return load_scenario(None, [shipped_scenario_text(name), *overrides])
    if filename is None:
        return load_scenario(None, [DEFAULT_SCENARIO_YAML, *overrides])
    return load_scenario(filename, overrides)


@contextlib.contextmanager
def sigterm_as_interrupt():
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
