"""Run a call in a forked child process with a wall-time bound.

For solvers that have no time limit of their own (fatrop: after a NaN in its Hessian it can loop
forever inside its line search, in C, where no Python signal reaches it).  The child computes
`fn()` and sends the pickled result back through a pipe; past `timeout_s` it is killed and
`BoundExceeded` is raised.  os.fork is used directly (not multiprocessing), so this also works
inside the search's worker processes, which may not have children of their own otherwise.
"""
from __future__ import annotations

import os
import pickle
import select
import signal
import sys
import time
import traceback
from typing import Any, Callable

from ..executors import die_with_parent


class BoundExceeded(RuntimeError):
    """The call did not return within its wall-time bound (the child was killed)."""


def call_with_wall_bound(fn: Callable[[], Any], timeout_s: float) -> Any:
    """fn() computed in a child process, or BoundExceeded after timeout_s seconds.

    An exception in the child is raised again in the parent as RuntimeError with its traceback
    text.  Falls back to a direct call where fork is not available.
    """
    if not hasattr(os, "fork"):  # pragma: no cover - not on Linux/macOS
        return fn()
    read_fd, write_fd = os.pipe()
    sys.stdout.flush()
    sys.stderr.flush()
    parent = os.getpid()
    pid = os.fork()
    if pid == 0:  # child
        os.close(read_fd)
        code = 0
        try:
            die_with_parent(parent)  # a solve looping in C must not outlive a killed run
            try:
                payload = pickle.dumps(("ok", fn()))
            except BaseException:
                payload = pickle.dumps(("error", traceback.format_exc()))
                code = 1
            with os.fdopen(write_fd, "wb") as out:
                out.write(payload)
        finally:
            os._exit(code)
    os.close(write_fd)
    deadline = time.monotonic() + timeout_s
    chunks = []
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise BoundExceeded(f"no result within {timeout_s:g} s")
            ready, _, _ = select.select([read_fd], [], [], left)
            if not ready:
                continue
            chunk = os.read(read_fd, 1 << 20)
            if not chunk:
                break
            chunks.append(chunk)
    except BaseException:
        _kill(pid)
        raise
    finally:
        os.close(read_fd)
    _, status = os.waitpid(pid, 0)
    if not chunks:
        raise RuntimeError(f"the solver's child process died (wait status {status}) without a result")
    kind, value = pickle.loads(b"".join(chunks))
    if kind == "error":
        raise RuntimeError(f"the solver's child process failed:\n{value}")
    return value


def _kill(pid: int):
    try:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    except (ProcessLookupError, ChildProcessError):
        pass
