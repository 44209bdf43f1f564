"""The campaign engine: Dask distributed, on this machine or on a cluster.

By default a :class:`distributed.LocalCluster` of one single-threaded worker process per
core (``jobs``) is started for the command and closed after it; with ``scheduler`` (an
address such as ``tcp://10.0.0.5:8786``) the same tasks go to an existing cluster, e.g.::

    dask scheduler                                   # prints tcp://HOST:8786
    dask worker tcp://HOST:8786 --nworkers 2 --nthreads 1   # on every machine

Every worker must be able to import ``hitl_bridge`` (the same version) and, when logs are
kept, write the campaign directory (a shared file system on a cluster). Tasks return small
dicts (metrics); results are stored by the caller as they arrive.

Failures, and the policy for each:

* a worker that dies (killed, out of memory, its machine gone): the scheduler gives its
  tasks to the other workers (Dask's ``allowed-failures``, 3 by default, bounds the retries
  of a task that kills every worker it runs on; it then fails as ``KilledWorker``);
* a task that raises: reported as that run's failure, the others go on;
* a scheduler that does not answer within ``connect_timeout_s``:
  :class:`SchedulerUnreachable` before anything is submitted.
"""

from __future__ import annotations

import logging
import os
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

log = logging.getLogger(__name__)

#: seconds to wait for a scheduler given by address
CONNECT_TIMEOUT_S = 10.0


class SchedulerUnreachable(RuntimeError):
    """No Dask scheduler answered at the address given."""


def default_jobs() -> int:
    """One worker per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


@contextmanager
def client(scheduler: str | None = None, jobs: int | None = None, *,
           connect_timeout_s: float = CONNECT_TIMEOUT_S) -> Iterator[Any]:
    """A ``distributed.Client``: to ``scheduler``, or to a LocalCluster of ``jobs`` worker
    processes (default :func:`default_jobs`) closed on exit."""
    import dask
    from distributed import Client, LocalCluster

    # a worker running a 10-s run for 0.3 s of CPU is not stuck; the default profiler
    # thread only costs CPU here
    dask.config.set({"distributed.worker.profile.enabled": False,
                     "distributed.admin.tick.limit": "60s"})
    quiet = not log.isEnabledFor(logging.DEBUG)
    if quiet:  # a failed run is reported by the campaign, once: not by Dask's loggers too
        logging.getLogger("distributed").setLevel(logging.CRITICAL)
    if scheduler is not None:
        try:
            c = Client(scheduler, timeout=connect_timeout_s, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise SchedulerUnreachable(
                f"--scheduler {scheduler}: no Dask scheduler answered within "
                f"{connect_timeout_s:g} s ({type(exc).__name__})") from None
        try:
            yield c
        finally:
            c.close()
        return
    n = jobs if jobs is not None else default_jobs()
    with warnings.catch_warnings():
        # the scheduler's HTTP endpoint moving off a busy 8787 is not the user's concern
        warnings.filterwarnings("ignore", message="Port .* is already in use")
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=None,
                               silence_logs=logging.CRITICAL if quiet else logging.INFO)
    with cluster, Client(cluster, set_as_default=False) as c:
        yield c


def describe(c: Any) -> dict[str, Any]:
    """Scheduler address and worker count of a client (for the report)."""
    info = c.scheduler_info()
    workers = info.get("workers", {})
    return {"scheduler": c.scheduler.address, "workers": len(workers),
            "threads": sum(int(w.get("nthreads", 1)) for w in workers.values())}


def run_tasks(c: Any, fn: Callable[[Any], dict[str, Any]], items: Sequence[Any],
              keys: Sequence[str],
              on_done: Callable[[Any, dict[str, Any] | None, BaseException | None], None],
              ) -> None:
    """Submit ``fn(item)`` for every item under its ``key`` (stable keys: a task submitted
    twice is one task) and call ``on_done(item, result, None)`` or ``on_done(item, None,
    error)`` as each finishes, in the order they finish."""
    from distributed import as_completed

    if not items:
        return
    futures = [c.submit(fn, item, key=key, pure=False, retries=0)
               for item, key in zip(items, keys, strict=True)]
    by_key = {f.key: item for f, item in zip(futures, items, strict=True)}
    try:
        for fut in as_completed(futures, loop=c.loop):
            item = by_key[fut.key]
            if fut.status == "finished":
                on_done(item, fut.result(), None)
            else:
                exc = fut.exception()
                on_done(item, None, exc if isinstance(exc, BaseException)
                        else RuntimeError(str(exc)))
    finally:
        c.cancel(futures)  # an interrupted campaign leaves nothing queued on a cluster


class TaskPool:
    """Tasks on one or several clients, each with its own ``on_done(item, result, error)``;
    a callback may submit more (e.g. the figures of a table once its runs are in). Futures of
    two clients share no event loop to wait on together, so :meth:`run` looks at them every
    ``poll_s`` (0.2 s is nothing next to runs of seconds; this is not the path of a
    1,000-run campaign)."""

    Done = Callable[[Any, Any, BaseException | None], None]

    def __init__(self, poll_s: float = 0.2) -> None:
        self.poll_s = poll_s
        self._pending: list[tuple[Any, Any, TaskPool.Done]] = []
        self._all: list[tuple[Any, Any]] = []

    def submit(self, client: Any, fn: Callable[..., Any], item: Any, key: str,
               on_done: TaskPool.Done, *args: Any) -> None:
        """``fn(item, *args)`` under ``key`` (a task submitted twice is one task)."""
        fut = client.submit(fn, item, *args, key=key, pure=False, retries=0)
        self._pending.append((fut, item, on_done))
        self._all.append((client, fut))

    def run(self) -> None:
        """Until every task (also those submitted by a callback) has been reported."""
        while self._pending:
            # one look per future: one that finishes between two looks would be in neither
            # list, its on_done never called
            done: list[tuple[Any, Any, TaskPool.Done]] = []
            still: list[tuple[Any, Any, TaskPool.Done]] = []
            for p in self._pending:
                (done if p[0].done() else still).append(p)
            self._pending = still
            for fut, item, on_done in done:
                if fut.status == "finished":
                    on_done(item, fut.result(), None)
                elif fut.status == "cancelled":  # the scheduler dropped it
                    on_done(item, None, RuntimeError(f"task {fut.key} was cancelled"))
                else:
                    exc = fut.exception()
                    on_done(item, None, exc if isinstance(exc, BaseException)
                            else RuntimeError(str(exc)))
            if self._pending and not done:
                time.sleep(self.poll_s)

    def cancel(self) -> None:
        """Cancel what is still queued or running (an interrupted command leaves nothing
        queued on a cluster)."""
        by_client: dict[int, tuple[Any, list[Any]]] = {}
        for c, fut in self._all:
            by_client.setdefault(id(c), (c, []))[1].append(fut)
        for c, futs in by_client.values():
            c.cancel(futs)
