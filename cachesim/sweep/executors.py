"""Where a sweep's tasks run: this machine's cores (``local``) or a Ray cluster (``ray``).

Both run :func:`cachesim.sweep.worker.run_task` and yield its results as tasks finish; the
rows do not depend on which executor, how many workers or in which order (each trial's rows are
a function of its configuration and its corpus only).

``local`` with one worker runs in this process. With more, it is a process pool whose workers
are forked from a server process that has imported cachesim once (``forkserver``: no worker
inherits this process's threads, and none pays the import again); each worker keeps the
episodes it decoded.

``ray`` starts a local Ray (``num_cpus`` = workers, no dashboard) unless one is running or an
``address`` names a cluster. The trace files are put in Ray's object store once and decoded by
each worker from there, so the cluster's nodes need cachesim installed but not the files.
"""

from __future__ import annotations

import dataclasses
import logging
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from itertools import chain, islice
from typing import Any, Protocol

from cachesim.errors import ConfigError
from cachesim.sweep.worker import CACHE, Task, TaskResult, run_task
from cachesim.trace.records import read_trace_bytes

EXECUTORS = ("local", "ray")


class Executor(Protocol):
    name: str
    workers: int
    shares_disk: bool
    """Whether the tasks run where the results folder is (its workers then write their parts
    there themselves); an executor without the attribute is taken not to."""

    def map(self, tasks: Iterable[Task]) -> Iterator[TaskResult]:
        """Run ``tasks`` (made as they are taken: :func:`cachesim.sweep.run.iter_tasks`), yielding
        each result as it finishes; closing the iterator early cancels the tasks not started and
        waits for those running."""
        ...

    def close(self) -> None: ...


def cpu_count() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def make_executor(name: str, workers: int | None = None, address: str | None = None) -> Executor:
    if workers is not None and workers < 1:
        raise ConfigError(f"workers must be >= 1; got {workers!r}")
    if name == "local":
        if address is not None:
            raise ConfigError("--address names a Ray cluster; use it with --executor ray")
        return LocalExecutor(workers)
    if name == "ray":
        return RayExecutor(workers, address)
    raise ConfigError(f"unknown executor {name!r} (known: {', '.join(EXECUTORS)})")


WORKER_MODULE = "cachesim.sweep.worker"


def _context() -> Any:
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload([WORKER_MODULE])
    return ctx


def prestart(executor: str = "local", workers: int | None = None) -> None:
    """Start the local pool's server process now, so that its import of cachesim overlaps
    with what the caller does next (loading a sweep); a no-op where no pool will be used."""
    if executor != "local" or (workers or cpu_count()) <= 1:
        return
    from multiprocessing import forkserver

    _context()
    forkserver.ensure_running()


def _ignore_sigint() -> None:
    """Workers leave Ctrl-C to the main process, which stops the sweep (its finished parts kept)
    and reports it once, instead of every process printing its own traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _worker_init(main_pid: int) -> None:
    """A pool worker: Ctrl-C left to the main process (:func:`_ignore_sigint`), and an exit as
    soon as the main process is gone, so that a sweep killed with SIGKILL leaves no worker
    running (they belong to the pool's server process, not to the main one)."""
    _ignore_sigint()

    def watch() -> None:
        while True:
            time.sleep(WATCH_S)
            try:
                os.kill(main_pid, 0)
            except ProcessLookupError:
                os._exit(1)
            except PermissionError:
                pass

    threading.Thread(target=watch, name="cachesim-main-watch", daemon=True).start()


WATCH_S = 1.0
"""How often a pool worker checks that the sweep's main process is still alive, in seconds."""


class LocalExecutor:
    name = "local"
    shares_disk = True

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or cpu_count()

    def map(self, tasks: Iterable[Task]) -> Iterator[TaskResult]:
        it = iter(tasks)
        head = list(islice(it, self.workers))
        if self.workers == 1 or len(head) <= 1:
            try:
                for t in chain(head, it):
                    yield run_task(t)
            finally:
                CACHE.clear()
            return
        pool = ProcessPoolExecutor(max_workers=len(head), mp_context=_context(),
                                   initializer=_worker_init, initargs=(os.getpid(),))
        futures: list[Future[TaskResult]] = []
        try:
            futures.extend(pool.submit(run_task, t) for t in chain(head, it))
            # as_completed waits on each future once; a wait() per result re-arms every
            # pending one (quadratic: 2 s of the main process's CPU over 948 tasks).
            for f in as_completed(futures):
                yield f.result()
        finally:
            for f in futures:
                f.cancel()
            pool.shutdown(wait=True, cancel_futures=True)

    def close(self) -> None:
        pass


class RayExecutor:
    name = "ray"
    shares_disk = False

    def __init__(self, workers: int | None = None, address: str | None = None) -> None:
        try:
            import ray
        except ImportError:
            raise ConfigError("the ray executor needs Ray: pip install -e '.[ray]' in the cachesim checkout") from None
        self.ray = ray
        self.started = False
        if not ray.is_initialized():
            opts: dict[str, Any] = {"include_dashboard": False, "logging_level": logging.WARNING}
            if address is not None:
                ray.init(address=address, **opts)
            else:
                ray.init(num_cpus=workers or cpu_count(), **opts)
            self.started = True
        cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self.workers = min(workers, cpus) if workers else cpus
        self.in_flight = self.workers if (address is not None and workers) else 2 * self.workers
        self.remote = ray.remote(num_cpus=1, max_retries=0)(run_task)

    def map(self, tasks: Iterable[Task]) -> Iterator[TaskResult]:
        tasks = list(tasks)
        ray = self.ray
        shipped: dict[str, Any] = {}
        for t in tasks:
            c = t.corpus
            if c.fingerprint not in shipped:
                shipped[c.fingerprint] = ray.put({p: read_trace_bytes(p) for p in c.traces})
        queue = [dataclasses.replace(t, corpus=dataclasses.replace(t.corpus, payload=(shipped[t.corpus.fingerprint],)))
                 for t in tasks]
        queue.reverse()
        pending: list[Any] = []
        try:
            while queue or pending:
                while queue and len(pending) < self.in_flight:
                    pending.append(self.remote.remote(queue.pop()))
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    yield ray.get(ref)
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)

    def close(self) -> None:
        if self.started:
            self.ray.shutdown()
            self.started = False
