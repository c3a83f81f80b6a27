"""Executors: many independent calls of one function, on local processes or on a dask cluster.

Both have one method, `map(fn, items, on_done=None) -> list` (results in the order of `items`;
`on_done(i)` is called in this process as item i's result arrives, e.g. for progress), and
`close()`; both are context managers.  The search's starts (eyehand_casadi/search.py), the sweep's cells
(eyehand_casadi/sweep/) and the closed-loop trials take an executor, so that one of them runs on
a laptop's cores or on a cluster by changing one object.

- `LocalExecutor(workers)`: forked processes (0: all cores; 1: in this process).  `fn` reaches
  the workers by inheritance when they are forked, never pickled (CasADi functions loaded from a
  compiled library cannot be pickled); items and results are pickled.  The workers are kept
  while `map` is called with the same `fn` (the search's many small stages fork once); a new
  `fn` forks new ones.  A worker that dies is an error of `map`.
- `DaskExecutor(address=... | client=...)`: the items become tasks of a dask.distributed
  cluster; `fn` must be picklable (e.g. an object that rebuilds its solver on the worker from a
  config, see pipeline.WorkerSolve).  dask reschedules the tasks of a worker that dies.

This module sits below the search: it imports nothing of the package.
"""
from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import queue
from typing import Callable, Iterable

CONNECT_TIMEOUT_S = 5.0  # an unreachable scheduler is an error after this long, not a hang


class SchedulerError(RuntimeError):
    """The dask scheduler cannot be reached (the message is one line)."""


def resolve_workers(workers: int) -> int:
    """A `workers` setting as a count: 0 means all the cores this process may run on."""
    if workers > 0:
        return workers
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, cores or 1)


def sendable(e: Exception) -> Exception:
    """e itself if it pickles (to be sent from a worker process and raised in the parent), else a
    RuntimeError with its type and message."""
    try:
        pickle.dumps(e)
        return e
    except Exception:
        return RuntimeError(f"{type(e).__name__}: {e}")


def _nothing(i: int):
    pass


def _worker(fn, jobs, results):
    """A forked worker: calls fn on the jobs (i, item) until None, putting (i, result, error) back."""
    for i, item in iter(jobs.get, None):
        try:
            results.put((i, fn(item), None))
        except Exception as e:  # sent back and raised in the parent
            results.put((i, None, sendable(e)))


class LocalExecutor:
    """`map` on `workers` forked processes (0 = all cores, 1 = in this process), kept while the
    function stays the same."""

    def __init__(self, workers: int = 0):
        self.workers = resolve_workers(workers)
        if "fork" not in mp.get_all_start_methods():
            self.workers = 1
        self._procs: list = []
        self._fn = None

    def _start(self, fn):
        ctx = mp.get_context("fork")
        self._jobs, self._results = ctx.Queue(), ctx.Queue()
        self._procs = [ctx.Process(target=_worker, args=(fn, self._jobs, self._results), daemon=True)
                       for _ in range(self.workers)]
        for p in self._procs:
            p.start()
        self._fn = fn

    def map(self, fn: Callable, items: Iterable, on_done: Callable[[int], None] | None = None) -> list:
        items, on_done = list(items), on_done or _nothing
        if self.workers <= 1 or len(items) <= 1:
            out = []
            for i, item in enumerate(items):
                out.append(fn(item))
                on_done(i)
            return out
        if self._procs and self._fn is not fn:
            self.close()
        if not self._procs:
            self._start(fn)
        for i, item in enumerate(items):
            self._jobs.put((i, item))
        done: dict[int, object] = {}
        while len(done) < len(items):
            try:
                i, res, err = self._results.get(timeout=1.0)
            except queue.Empty:
                dead = [p.exitcode for p in self._procs if p.exitcode not in (None, 0)]
                if dead:
                    self.close()
                    raise RuntimeError(f"a worker process died (exit code {dead[0]})")
                continue
            if err is not None:
                self.close()
                raise err
            done[i] = res
            on_done(i)
        return [done[i] for i in range(len(items))]

    def close(self):
        for p in self._procs:
            if p.is_alive():
                self._jobs.put(None)
        for p in self._procs:
            p.join(timeout=5)
            if p.is_alive():
                p.terminate()
                p.join()
        self._procs = []
        self._fn = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def connect(address: str, timeout: float = CONNECT_TIMEOUT_S):
    """A distributed.Client of the scheduler at `address` (tcp://HOST:PORT); SchedulerError, one
    line, when it does not answer within `timeout` seconds."""
    from distributed import Client

    try:
        return Client(address, timeout=f"{timeout}s", set_as_default=False)
    except (OSError, TimeoutError, ValueError, TypeError) as e:
        why = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise SchedulerError(f"cannot reach the dask scheduler at {address} within {timeout:g} s ({why[:160]})")


class DaskExecutor:
    """`map` as tasks of a dask.distributed cluster: an existing `client`, or one connected to
    `address` here (and closed by close())."""

    def __init__(self, address: str | None = None, client=None, timeout: float = CONNECT_TIMEOUT_S):
        if client is None and not address:
            raise SchedulerError("a dask executor needs a scheduler address (tcp://HOST:PORT) or a client")
        self._own = client is None
        self.client = client if client is not None else connect(address, timeout)

    @property
    def workers(self) -> int:
        """The cluster's workers now (at least 1)."""
        return max(1, len(self.client.scheduler_info()["workers"]))

    def map(self, fn: Callable, items: Iterable, on_done: Callable[[int], None] | None = None) -> list:
        from distributed import as_completed

        items = list(items)
        if not items:
            return []
        futures = self.client.map(fn, items, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for fut in as_completed(futures, loop=self.client.loop):
                fut.result()  # the first task that fails raises here
                if on_done is not None:
                    on_done(index[fut.key])
            return self.client.gather(futures)
        finally:
            self.client.cancel(futures)

    def close(self):
        if self._own and self.client is not None:
            self.client.close()
        self.client = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def make_executor(kind: str, workers: int = 0, address: str | None = None):
    """The executor of a config's choice: `local` processes (`workers`) or `dask` at `address`."""
    if kind == "dask":
        return DaskExecutor(address=address)
    return LocalExecutor(workers)
