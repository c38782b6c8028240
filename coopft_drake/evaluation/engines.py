"""Where a campaign's runs execute: a local process pool (default) or a running Dask distributed cluster.

Both yield ``(key, result, error)`` as each job finishes (in completion order; the caller persists and
orders the results); ``error`` is a one-line string when the job could not be run (a worker process died,
the cluster lost the task), else None. The job function itself should catch its own exceptions when a
failed job is a result to record.

A Dask cluster runs the same function on its workers, so ``coopft_drake`` must be installed there;
one thread per worker process (``dask worker --nthreads 1``) is what a simulation wants.
"""

import asyncio
import ctypes
import multiprocessing
import os
import signal
import socket
import sys
import uuid
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from urllib.parse import urlsplit

CONNECT_TIMEOUT = 3.0
"""[s] how long to try to reach a scheduler before the address counts as unreachable."""


class SchedulerError(ValueError):
    """The --scheduler address is malformed or nothing answers there."""


def _die_with_parent(parent: int) -> None:
    """Pool worker initializer: on Linux, ask for SIGKILL when the campaign process dies (a killed campaign
    leaves no orphaned simulations behind); elsewhere nothing."""
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before the request took effect
        os._exit(1)


def run_local(fn: Callable, jobs: dict, workers: int) -> Iterator[tuple]:
    """Runs ``fn(job)`` for every ``{key: job}`` on ``workers`` fresh processes (spawned, so no state of
    the campaign process leaks into a run), yielding as they finish."""
    if not jobs:
        return
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_die_with_parent, initargs=(os.getpid(),))
    try:
        pending = {pool.submit(fn, job): key for key, job in jobs.items()}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in sorted(done, key=lambda f: str(pending[f])):
                key = pending.pop(fut)
                try:
                    yield key, fut.result(), None
                except Exception as e:  # BrokenProcessPool etc.: this job was not run to its end
                    yield key, None, f"{type(e).__name__}: {e}"
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def check_scheduler(address: str, timeout: float = CONNECT_TIMEOUT) -> str:
    """The normalised scheduler address (``tcp://host:port``) once a Dask scheduler answered there; raises
    SchedulerError when it is malformed, or nothing (or no Dask scheduler) answers within ``timeout`` seconds."""
    allowed = "allowed: the address of a running Dask scheduler, e.g. tcp://127.0.0.1:8786"
    text = address if "://" in address else f"tcp://{address}"
    try:
        parts = urlsplit(text)
        scheme, host, port = parts.scheme, parts.hostname, parts.port
    except ValueError:
        scheme = host = port = None
    if scheme not in ("tcp", "tls") or not host or port is None:
        raise SchedulerError(f"--scheduler {address!r} is not a scheduler address ({allowed})")
    try:
        with socket.create_connection((host, port), timeout=timeout):
            pass
    except OSError as e:
        raise SchedulerError(
            f"--scheduler {address!r}: cannot connect within {timeout:g} s ({e.strerror or e}; {allowed})"
        ) from None
    normalised = f"{scheme}://{host}:{port}" if ":" not in host else f"{scheme}://[{host}]:{port}"
    try:
        kind = asyncio.run(_identity(normalised, timeout)).get("type")
    except Exception as e:  # something listens there but does not answer as Dask does (it would hang a Client)
        raise SchedulerError(
            f"--scheduler {address!r}: no Dask scheduler answered within {timeout:g} s ({type(e).__name__}; {allowed})"
        ) from None
    if kind != "Scheduler":
        raise SchedulerError(f"--scheduler {address!r} is a Dask {kind}, not a scheduler ({allowed})")
    return normalised


async def _identity(address: str, timeout: float) -> dict:
    """The identity a Dask server reports at ``address`` (bounded by ``timeout``: a Client would wait forever)."""
    from distributed.core import rpc

    async def ask():
        r = rpc(address, timeout=timeout)
        try:
            return await r.identity()
        finally:
            await r.close_rpc()

    return await asyncio.wait_for(ask(), timeout)


def run_dask(fn: Callable, jobs: dict, address: str, timeout: float = 10.0) -> Iterator[tuple]:
    """Runs ``fn(job)`` for every ``{key: job}`` on the Dask cluster whose scheduler is at ``address``
    (raises SchedulerError when no Dask scheduler answers there within ``timeout`` seconds)."""
    if not jobs:
        return
    from distributed import Client, as_completed

    tag = uuid.uuid4().hex[:8]  # task keys unique to this campaign invocation
    try:
        client = Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError) as e:
        raise SchedulerError(f"--scheduler {address!r}: no Dask scheduler answered ({type(e).__name__}: {e})") from None
    with client:
        futures = {client.submit(fn, job, key=f"coopft-{tag}-{key}", pure=False, retries=1): key for key, job in jobs.items()}
        for fut in as_completed(list(futures), loop=client.loop):
            key = futures.pop(fut)
            try:
                yield key, fut.result(), None
            except Exception as e:  # the task could not be run (KilledWorker, lost connection, ...)
                yield key, None, f"{type(e).__name__}: {e}"
            fut.release()
