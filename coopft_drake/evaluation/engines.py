"""Where a campaign's runs execute: a local process pool (default) or a running Dask distributed cluster.

Both yield ``(key, result, error)`` as each job finishes (in completion order; the caller persists and
orders the results); ``error`` is a one-line string when the job could not be run (its worker process
died, the cluster lost the task), else None. The job function itself should catch its own exceptions when
a failed job is a result to record. A process that dies fails its own job only: the local pool runs the
jobs beside it again, each alone, to find which one it was (:func:`run_local`); Dask retries a task once.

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
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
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


def _new_pool(workers: int) -> ProcessPoolExecutor:
    ctx = multiprocessing.get_context("spawn")
    return ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_die_with_parent, initargs=(os.getpid(),))


def _error(e: BaseException) -> str:
    return f"{type(e).__name__}: {e}"


def _by_key(futures: dict):
    """The futures of ``{future: (key, job)}`` in key order (a deterministic order within one wake-up)."""
    return sorted(futures, key=lambda f: str(futures[f][0]))


def run_local(fn: Callable, jobs: dict, workers: int) -> Iterator[tuple]:
    """Runs ``fn(job)`` for every ``{key: job}`` on ``workers`` fresh processes (spawned, so no state of
    the campaign process leaks into a run), yielding as they finish.

    A job whose process dies (segfault, OOM kill, ``os._exit``) breaks the whole process pool, and every
    job in it fails with BrokenProcessPool, guilty or not. So at most ``workers`` jobs are in the pool at
    a time: when it breaks, those are the only suspects. Each suspect is then run again alone, in a
    1-worker pool of its own (up to ``workers`` such pools side by side), so a death there is that job's
    for sure: only it is yielded as ``(key, None, error)``, the others with their results. The remaining
    jobs continue on a fresh pool. A job that raises is yielded with its error (the pool survives that)."""
    if not jobs:
        return
    workers = max(1, int(workers))
    todo = deque(jobs.items())
    while todo:
        suspects: list = []
        yield from _run_until_broken(fn, todo, workers, suspects)
        yield from _run_isolated(fn, suspects, workers)


def _run_until_broken(fn: Callable, todo: deque, workers: int, suspects: list) -> Iterator[tuple]:
    """Runs jobs from ``todo`` (consumed) on one pool, at most ``workers`` in flight, until ``todo`` is
    done or the pool breaks; then the jobs that were in the pool and did not finish go to ``suspects``."""
    pool = _new_pool(workers)
    running: dict = {}  # future -> (key, job)
    try:
        broken = False
        while (todo or running) and not broken:
            while todo and len(running) < workers:
                key, job = todo[0]
                try:
                    fut = pool.submit(fn, job)
                except BrokenProcessPool:  # broke since the last wait: this job was not run
                    broken = True
                    break
                todo.popleft()
                running[fut] = (key, job)
            if not running:
                break
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in _by_key({f: running[f] for f in done}):
                key, job = running.pop(fut)
                e = fut.exception()
                if isinstance(e, BrokenProcessPool):
                    broken = True
                    suspects.append((key, job))
                elif e is not None:
                    yield key, None, _error(e)
                else:
                    yield key, fut.result(), None
        if broken:  # every job still in the pool fails the same way (or finished just before the break)
            wait(running)
            for fut in _by_key(running):
                key, job = running.pop(fut)
                e = fut.exception()
                if isinstance(e, BrokenProcessPool):
                    suspects.append((key, job))
                elif e is not None:
                    yield key, None, _error(e)
                else:
                    yield key, fut.result(), None
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _run_isolated(fn: Callable, suspects: list, workers: int) -> Iterator[tuple]:
    """Runs each of ``suspects`` ([(key, job)]) alone in a fresh 1-worker pool, at most ``workers`` pools
    at a time: a process that dies there was running that job and nothing else."""
    queue = deque(sorted(suspects, key=lambda kj: str(kj[0])))
    running: dict = {}  # future -> (key, job, pool)
    try:
        while queue or running:
            while queue and len(running) < workers:
                key, job = queue.popleft()
                pool = _new_pool(1)
                running[pool.submit(fn, job)] = (key, job, pool)
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in _by_key({f: running[f] for f in done}):
                key, _job, pool = running.pop(fut)
                pool.shutdown(wait=True)
                e = fut.exception()
                yield (key, None, _error(e)) if e is not None else (key, fut.result(), None)
    finally:
        for _key, _job, pool in running.values():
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
