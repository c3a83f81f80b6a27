"""Executors: many independent calls of one function, on local processes or on a dask cluster.

Both have one method, `map(fn, items, on_done=None) -> list` (results in the order of `items`;
`on_done(i)` is called in this process as item i's result arrives, e.g. for progress), and
`close()`; both are context managers.  The search's starts (eyehand_casadi/search.py), the sweep's cells
(eyehand_casadi/sweep/) and the closed-loop trials take an executor, so that one of them runs on
a laptop's cores or on a cluster by changing one object.

- `LocalExecutor(workers)`: forked processes (0: all cores; 1: in this process; never more than
  the cores available nor than the items of a map, with a line saying so when a request is cut),
  each of which dies with this process, however it ends (`die_with_parent`).  `fn` reaches
  the workers by inheritance when they are forked, never pickled (CasADi functions loaded from a
  compiled library cannot be pickled); items and results are pickled.  `start_method="spawn"`:
  fresh interpreters instead, for work that a forked child cannot do (a library whose thread pool
  deadlocks after fork, e.g. polars under pymovements: the fit's evaluations); `fn` is pickled.  The workers are kept
  while `map` is called with the same `fn` (the search's many small stages fork once); a new
  `fn` forks new ones.  A worker that dies is an error of `map`.
- `DaskExecutor(address=... | client=...)`: the items become tasks of a dask.distributed
  cluster; `fn` must be picklable (e.g. an object that rebuilds its solver on the worker from a
  config, see pipeline.WorkerSolve).  dask reschedules the tasks of a worker that dies.  Every
  contact with a scheduler is bounded (`probe_scheduler`: the connection and its first answer).

This module sits below the search: it imports nothing of the package.
"""
from __future__ import annotations

import asyncio
import ipaddress
import multiprocessing as mp
import os
import pickle
import queue
import signal
import sys
import threading
import time
from typing import Callable, Iterable

CONNECT_TIMEOUT_S = 5.0  # an unreachable scheduler is an error after this long, not a hang


class SchedulerError(RuntimeError):
    """The dask scheduler cannot be reached (the message is one line)."""


def available_cores() -> int:
    """The cores this process may run on (its affinity mask; os.cpu_count() without one)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, cores or 1)


def _note(msg: str):
    print(msg, file=sys.stderr, flush=True)


def resolve_workers(workers: int, log=None, what: str = "workers") -> int:
    """A `workers` setting as a count: 0 means all the cores this process may run on, and more
    than those are cut to them (more processes than cores only share the cores, and 1000 forked
    solvers take minutes and gigabytes to start); `log` says so in one line."""
    cores = available_cores()
    if workers <= 0:
        return cores
    if workers > cores:
        (log or _note)(f"note: {what} {workers} capped to {cores} (the cores available)")
        return cores
    return workers


def die_with_parent(parent: int):
    """In a forked child: end when the parent process ends, however it ends (SIGKILL included).
    Linux: prctl(PR_SET_PDEATHSIG, SIGKILL), done by the kernel even while the child computes in C
    (it fires when the forking thread ends: LocalExecutor forks from the thread that maps);
    elsewhere a thread that watches the parent's id twice a second."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) != 0:  # 1 = PR_SET_PDEATHSIG
            raise OSError(ctypes.get_errno(), "prctl")
    except (OSError, AttributeError):  # not Linux
        threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    if os.getppid() != parent:  # the parent ended before the prctl took effect
        os._exit(1)


def _watch_parent(parent: int):
    while os.getppid() == parent:
        time.sleep(0.5)
    os._exit(1)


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


def _worker(fn, jobs, results, parent):
    """A worker process: calls fn on the jobs (i, item) until None, putting (i, result, error) back."""
    die_with_parent(parent)
    for i, item in iter(jobs.get, None):
        try:
            results.put((i, fn(item), None))
        except Exception as e:  # sent back and raised in the parent
            results.put((i, None, sendable(e)))


class LocalExecutor:
    """`map` on `workers` forked processes (0 = all cores, 1 = in this process; at most the cores
    available), kept while the function stays the same; a map of fewer items forks fewer."""

    def __init__(self, workers: int = 0, log=None, what: str = "workers", start_method: str = "fork"):
        self._log, self._what, self.start_method = log or _note, what, start_method
        self.workers = resolve_workers(workers, self._log, what)
        if start_method not in mp.get_all_start_methods():
            self.workers = 1
        self._procs: list = []
        self._fn = None
        self._said_work = False

    def _start(self, fn, n: int):
        """Start workers for `fn` until `n` run (more for a later, larger map of the same fn)."""
        ctx = mp.get_context(self.start_method)
        if not self._procs:
            self._jobs, self._results = ctx.Queue(), ctx.Queue()
        more = [ctx.Process(target=_worker, args=(fn, self._jobs, self._results, os.getpid()), daemon=True)
                for _ in range(n - len(self._procs))]
        for p in more:
            p.start()
        self._procs += more
        self._fn = fn

    def _size(self, items: int) -> int:
        """Processes for a map of `items`: the workers, cut to the work (said once)."""
        if items < self.workers and not self._said_work:
            self._log(f"note: {self._what} {self.workers}: {items} items to compute, so {items} processes")
            self._said_work = True
        return min(self.workers, items)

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
        if len(self._procs) < self._size(len(items)):
            self._start(fn, self._size(len(items)))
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
        # One sentinel per worker, whether alive or not, put before any is checked: with
        # `if p.is_alive(): put(None)` per worker in turn, the first worker's sentinel could be taken
        # by the second, which then exited before its own check, so no sentinel was put for it and
        # the first waited in jobs.get until the join's 5 s ran out and it was terminated (measured:
        # in 2 of 6 default solves, a 5 s stall in a 10 s job).  Leftover sentinels are never read.
        for _ in self._procs:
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


async def _identity(address: str, timeout: float) -> dict:
    from distributed.comm import connect as comm_connect
    from distributed.security import Security

    # dask's own TLS settings (distributed.comm.tls.*: docs/security.md) for a tls:// address
    comm = await comm_connect(address, timeout=timeout, **Security().get_connection_args("client"))
    try:
        await comm.write({"op": "identity", "reply": True})
        return await comm.read()
    finally:
        comm.abort()


def _in_own_loop(coroutine_fn):
    """coroutine_fn() run to its end on a fresh event loop in a helper thread (so that it also
    works where a loop already runs, e.g. in a notebook); its exception is raised here."""
    out: dict = {}

    def target():
        try:
            out["value"] = asyncio.run(coroutine_fn())
        except BaseException as e:  # carried to the caller's thread
            out["error"] = e

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join()
    if "error" in out:
        raise out["error"]
    return out["value"]


def probe_scheduler(address: str, timeout: float = CONNECT_TIMEOUT_S) -> dict:
    """The scheduler's identity, asked over one connection; SchedulerError (one line) unless it
    connects and answers within `timeout` seconds in all, whatever is listening there (a socket
    that accepts and never speaks hangs distributed.Client)."""
    async def bounded():
        return await asyncio.wait_for(_identity(address, timeout), timeout)

    try:
        reply = _in_own_loop(bounded)
    except (OSError, TimeoutError, asyncio.TimeoutError, ValueError, TypeError, EOFError) as e:
        why = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        if isinstance(e, (TimeoutError, asyncio.TimeoutError)):
            why = "no answer"
        raise SchedulerError(f"cannot reach the dask scheduler at {address} within {timeout:g} s ({why[:160]})")
    except Exception as e:  # CommClosedError and other protocol failures of whatever answered
        raise SchedulerError(f"cannot reach the dask scheduler at {address} within {timeout:g} s "
                             f"({type(e).__name__}: {str(e).strip()[:120]})")
    if not isinstance(reply, dict) or reply.get("type") != "Scheduler":
        raise SchedulerError(f"{address} answered, but not as a dask scheduler")
    return reply


def _is_loopback(address: str) -> bool:
    host = address.split("://", 1)[-1].rsplit(":", 1)[0].strip("[]")
    try:
        return host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def connect(address: str, timeout: float = CONNECT_TIMEOUT_S, log=None):
    """A distributed.Client of the scheduler at `address` (tcp://HOST:PORT, tls://HOST:PORT);
    SchedulerError, one line, when it does not connect and answer within `timeout` seconds.  A
    tcp:// address off this machine is warned about: neither encrypted nor authenticated."""
    from distributed import Client

    probe_scheduler(address, timeout)
    if address.startswith("tcp://") and not _is_loopback(address):
        (log or _note)(f"warning: {address} is plain TCP: the tasks (pickles) travel unencrypted and "
                       "unauthenticated; use tls:// with dask's TLS settings on a shared network (docs/security.md)")
    try:
        return Client(address, timeout=f"{timeout}s", set_as_default=False)
    except (OSError, TimeoutError, ValueError, TypeError) as e:
        why = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise SchedulerError(f"cannot reach the dask scheduler at {address} within {timeout:g} s ({why[:160]})")


def open_dask_executor(address: str | None, what: str, timeout: float = CONNECT_TIMEOUT_S) -> "DaskExecutor":
    """The DaskExecutor that `what` (e.g. search.executor dask) asks for, at `address` (the
    command line's --scheduler or $EYEHAND_SCHEDULER); SchedulerError naming both when there is
    none or it does not answer."""
    if not address:
        raise SchedulerError(f"{what}: needs the dask scheduler's address, from --scheduler ADDRESS or the "
                             "environment variable EYEHAND_SCHEDULER (a config cannot name a server: docs/security.md)")
    try:
        return DaskExecutor(address=address, timeout=timeout)
    except SchedulerError as e:
        raise SchedulerError(f"scheduler: {e}")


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
