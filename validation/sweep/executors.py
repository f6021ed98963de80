"""Where sweep tasks run: in this process, on a local process pool, or on a dask.distributed cluster.

Every executor offers ``run(fn, items)``: call ``fn(item)`` for each item and yield
``(item, result, exception)`` as calls finish (in completion order). Task functions write their own
files into the sweep directory, so a dask cluster needs the sweep directory on a filesystem every
worker sees at the same path (the usual shared home / scratch of a cluster).

Seeded tasks are submitted to dask with ``pure=False``: two tasks with equal arguments are never
merged, and nothing depends on dask's key hashing.

Every task runs with one BLAS/OpenMP thread (``threadpoolctl``): a sweep's parallelism is its
workers, and BLAS threads on top of them oversubscribe the cores (an EKF-SLAM run on a 135-landmark
map was 11x slower with OpenBLAS's default threads on a loaded machine: docs/speed.md). In a pool or
dask worker the limit is set once per process; the in-process executor sets it around each task and
restores the caller's.
"""

from __future__ import annotations

import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

from datasets.errors import ConfigError

_LIMITED = False  # this process's BLAS pools are limited to one thread


def one_blas_thread() -> None:
    """Limit this process's BLAS and OpenMP thread pools to one thread (once per process)."""
    global _LIMITED
    if not _LIMITED:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
        _LIMITED = True


def _single_threaded(fn, item):
    """``fn(item)`` in a worker whose BLAS pools run one thread."""
    one_blas_thread()
    return fn(item)


class SerialExecutor:
    """Run in this process, one task after another (``--workers 1``)."""

    kind = "serial"
    workers = 1

    def run(self, fn, items):
        from threadpoolctl import threadpool_limits

        for item in items:
            try:
                with threadpool_limits(1):
                    out = fn(item)
            except Exception as e:  # noqa: BLE001 - reported to the caller
                yield item, None, e
            else:
                yield item, out, None

    def close(self):
        pass

    def describe(self) -> str:
        return "in-process"


class LocalExecutor:
    """A ``concurrent.futures.ProcessPoolExecutor`` with ``workers`` processes (default: CPU count)."""

    kind = "local"

    def __init__(self, workers: int | None = None):
        self.workers = int(workers or os.cpu_count() or 1)
        self._pool = None

    def _get(self):
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=self.workers, initializer=one_blas_thread)
        return self._pool

    def run(self, fn, items):
        items = list(items)
        if not items:
            return
        pool = self._get()
        # keep at most 4 x workers tasks queued: memory stays flat for sweeps of any size
        todo = iter(items)
        pending = {}
        limit = 4 * self.workers

        def fill():
            for item in todo:
                pending[pool.submit(fn, item)] = item
                if len(pending) >= limit:
                    break

        fill()
        while pending:
            done, _ = wait(list(pending), return_when=FIRST_COMPLETED)
            for fut in done:
                item = pending.pop(fut)
                exc = fut.exception()
                yield item, (None if exc else fut.result()), exc
            fill()

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def describe(self) -> str:
        return f"local pool of {self.workers} processes"


class DaskExecutor:
    """Submit to a dask.distributed scheduler (address, scheduler file, or an existing client)."""

    kind = "dask"

    def __init__(self, address: str | None = None, scheduler_file: str | None = None, client=None):
        try:
            from distributed import Client
        except ImportError:
            raise ConfigError("dask.distributed is not installed (pip install 'fastslam-bench[dask]')",
                              field="--scheduler") from None
        self._own = client is None
        if client is None:
            try:
                client = Client(scheduler_file=scheduler_file) if scheduler_file else Client(address)
            except OSError as e:
                where = scheduler_file or address
                raise ConfigError(f"cannot connect to the dask scheduler {where}: {e}", field="--scheduler") from None
        self.client = client
        self.workers = max(1, sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values()))

    def run(self, fn, items):
        from distributed import as_completed

        items = list(items)
        if not items:
            return
        futures = {}
        for item in items:
            futures[self.client.submit(_single_threaded, fn, item, pure=False)] = item
        for fut in as_completed(list(futures)):
            item = futures.pop(fut)
            exc = fut.exception() if fut.status == "error" else None
            yield item, (None if exc else fut.result()), exc
            fut.release()

    def close(self):
        if self._own:
            self.client.close()

    def describe(self) -> str:
        return f"dask scheduler {self.client.scheduler.address} ({self.workers} threads)"


def make_executor(workers: int | None = None, scheduler: str | None = None, scheduler_file: str | None = None,
                  client=None):
    """Pick the executor: an explicit client / scheduler / scheduler file, else ``--workers`` if given,
    else ``DASK_SCHEDULER_ADDRESS`` from the environment, else a local pool of CPU-count processes."""
    if workers is not None and workers < 1:
        raise ConfigError(f"must be >= 1, got {workers}", field="--workers")
    if client is not None or scheduler or scheduler_file:
        return DaskExecutor(scheduler, scheduler_file, client)
    if workers is None and os.environ.get("DASK_SCHEDULER_ADDRESS"):
        return DaskExecutor(os.environ["DASK_SCHEDULER_ADDRESS"])
    if workers == 1:
        return SerialExecutor()
    return LocalExecutor(workers)
