"""Writing a run's outputs as one set: summary.json, log.npz, log.parquet, transitions.parquet,
scenario.yaml, figures/ and (``replay: true``) replay.html, replaced as a whole (used by simulated and hardware runs alike)."""

import contextlib
import json
import logging
import os
import signal
import threading
from pathlib import Path

import numpy as np

from coopft_drake.scenario import dump_scenario
from coopft_drake.simulation.diagram import CoopftDiagram
from coopft_drake.simulation.run_log import write_run_tables

log = logging.getLogger("coopft_drake")


OUTPUT_NAMES = (
    "summary.json",
    "log.npz",
    "log.parquet",
    "transitions.parquet",
    "scenario.yaml",
    "figures",
    "replay.html",
)
"""What :func:`write_outputs` puts in a directory: one set, replaced as a whole (summary.json first out,
last in; replay.html only with ``replay: true``, and a set without it removes an older one)."""
STAGING_PREFIX = ".coopft-tmp-"
"""Hidden folder in the output directory where a set is written before it is moved into place."""


def write_outputs(out_dir: Path, built: CoopftDiagram, summary: dict, data: dict) -> None:
    """summary.json, log.npz, log.parquet, transitions.parquet (:mod:`coopft_drake.simulation.run_log`),
    scenario.yaml, figures/ and, with ``replay: true``, replay.html
    (:func:`coopft_drake.simulation.visualization.write_replay`) in ``out_dir``, as one set.

    Everything is written first into ``out_dir/.coopft-tmp-XXXX/new/``; then, with SIGINT and SIGTERM
    held back (handed to their handlers once it is over), the old set is moved aside (summary.json
    first), the new one moved in (summary.json last) with ``os.replace``, and the temporary folder
    removed. An interrupt while writing removes the temporary folder and leaves the directory as it was;
    any error while swapping moves the old set back. So the directory holds either the complete old set
    or the complete new one, never a mix (a SIGKILL or power loss inside the swap itself, a few renames,
    can leave a set without its summary.json: summary.json present means the set is complete). Each set carries a
    ``run_id`` (summary.json, log.npz, a comment at the top of scenario.yaml, the PNGs' metadata).
    Leftover temporary folders (a killed process) are removed by the next call."""
    import shutil
    import tempfile
    import uuid

    from coopft_drake.simulation.figures import write_figures

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for stale in out_dir.glob(f"{STAGING_PREFIX}*"):
        shutil.rmtree(stale, ignore_errors=True)
    run_id = uuid.uuid4().hex
    summary["run_id"] = run_id
    staging = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=out_dir))
    new, old = staging / "new", staging / "old"
    committed = False
    try:
        new.mkdir()
        old.mkdir()
        (new / "scenario.yaml").write_text(f"# coopft simulate run_id: {run_id}\n" + dump_scenario(built.scenario))
        np.savez_compressed(new / "log.npz", **data, run_id=np.array(run_id))
        write_run_tables(new, data, summary, built.scenario, run_id)
        (new / "figures").mkdir()
        try:
            write_figures(new / "figures", data, built.scenario, summary)
        except Exception as e:  # a plotting problem must not lose the summary
            log.error("figures failed: %s", e)
            summary["figures_error"] = str(e)
        if built.scenario.replay:
            from coopft_drake.simulation.visualization import write_replay

            try:
                write_replay(new / "replay.html", built.scenario, data, summary)
            except Exception as e:  # as for the figures: the run's other outputs stand
                log.error("replay failed: %s", e)
                summary["replay_error"] = str(e)
        (new / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=True) + "\n")
        with _signals_deferred():
            _swap_in(out_dir, new, old)
            committed = True
            shutil.rmtree(staging, ignore_errors=True)
    except BaseException as e:
        if committed:  # a signal held back during the swap, raised once it was over: the new set is in place
            tag_outputs(e, out_dir)
        else:
            with _signals_deferred():
                shutil.rmtree(staging, ignore_errors=True)
        raise


def _rename(src: Path, dst: Path) -> None:
    os.replace(src, dst)


def _swap_in(out_dir: Path, new: Path, old: Path) -> None:
    """Moves the old set (whatever of OUTPUT_NAMES is there) into ``old`` and the new one from ``new``
    into ``out_dir``; on any error moves everything back where it was and re-raises."""
    moved_out, moved_in = [], []
    try:
        for name in OUTPUT_NAMES:  # summary.json first: the old summary never sits beside new files
            if os.path.lexists(out_dir / name):
                _rename(out_dir / name, old / name)
                moved_out.append(name)
        for name in reversed(OUTPUT_NAMES):  # summary.json last: it marks the set complete
            if not os.path.lexists(new / name):  # an optional member (replay.html) this set does not have
                continue
            _rename(new / name, out_dir / name)
            moved_in.append(name)
    except BaseException:
        try:
            for name in reversed(moved_in):
                _rename(out_dir / name, new / name)
            for name in reversed(moved_out):
                _rename(old / name, out_dir / name)
        except OSError as e:
            log.error("could not restore the previous outputs in %s: %s", out_dir, e)
        raise


@contextlib.contextmanager
def _signals_deferred():
    """Holds SIGINT and SIGTERM back within the block (main thread): their handlers are swapped for one
    that only notes the signal; when the block ends the previous handlers are back and a noted signal is
    passed to its own (Ctrl-C: KeyboardInterrupt, raised there). (Blocking the signal with
    pthread_sigmask is not enough: another thread of the process, drake's or BLAS's, would take it.)"""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    noted, previous = [], {}
    try:
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous[signum] = signal.signal(signum, lambda n, frame: noted.append(n))
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        for signum in dict.fromkeys(noted):
            handler = previous[signum]
            if callable(handler):
                handler(signum, None)
            elif handler == signal.SIG_DFL:
                os.kill(os.getpid(), signum)


def tag_outputs(e: BaseException, out_dir) -> None:
    """Records on an exception that the outputs were written to ``out_dir`` (read by the CLI's message)."""
    try:
        e.coopft_outputs = str(out_dir)
    except (AttributeError, TypeError):
        pass
