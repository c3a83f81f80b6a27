"""Running a sweep's cells on dask.distributed (or any executor) and publishing their runs.

A cell runs on a worker as `run_cell(cell)`: the job writes its files into a private temporary
directory, which comes back whole with the row (CellOutcome: a few hundred kB at N = 150), so the
workers need no disk shared with the client.  The client publishes each cell's directory
`OUT/cells/<label>-<hash>/` whole (RunDirectory: a staging sibling renamed into place) as its
result arrives, and the table at the end (and on an interruption).  A failing cell is a row with
status `error` and its message (its directory holds config.yaml and traceback.txt); a worker that
dies is replaced by its nanny and dask reruns its cell (a cell that kills `allowed-failures`
workers becomes an error row).  `--resume` keeps every cell whose directory holds a cell.json
with the cell's hash and a status other than `error`.
"""
from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ..config import ConfigError
from ..executors import resolve_workers
from ..io import OutputError, RunDirectory, check_not_below_a_file, error_summary, write_json_atomic, write_yaml_atomic
from .registry import registry
from .spec import Cell
from .table import write_table

ERROR = "error"
PENDING = "pending"
# The embedded cluster runs one solve per core, so what dask's own threads take is taken from the
# solves (scripts/bench_sweep.py): no statistical profiler (a stack sample every 10 ms; it feeds
# only the dashboard, which is not served), and the event-loop, system and memory monitors at
# 0.5-5 s instead of 20-500 ms; and glibc's malloc left as it is: dask sets MALLOC_TRIM_THRESHOLD_
# to 64 kB (to return memory to the OS sooner), which also turns off glibc's adaptive mmap
# threshold, so every array over 128 kB (a plan's gains at N = 150) is mapped and page-faulted
# afresh: ~10% slower solves.  Workers are not daemons, so a cell may fork (search.workers > 1).
LOCAL_CLUSTER_CONFIG = {"distributed.worker.daemon": False, "distributed.worker.profile.enabled": False,
                        "distributed.admin.tick.interval": "500ms", "distributed.admin.system-monitor.interval": "5s",
                        "distributed.worker.memory.monitor-interval": "5s",
                        "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}


@dataclass
class CellOutcome:
    """What a worker sends back: the row and the run's files (relative path -> bytes)."""

    row: dict
    files: dict = field(repr=False)


def base_row(cell: Cell) -> dict:
    return {"cell": cell.index, "label": cell.label, **cell.values, "job": cell.job, "key": cell.key[:16],
            "run": f"cells/{cell.dir_name}"}


def _error_text(e: BaseException) -> str:
    return error_summary(e, with_type=not isinstance(e, ConfigError))  # a config error is the user's message


def run_cell(cell: Cell) -> CellOutcome:
    """The cell's job in a private directory; the row and the files (runs on a worker)."""
    staging = Path(tempfile.mkdtemp(prefix="eyehand-cell-"))
    t0 = time.perf_counter()
    try:
        try:
            fields = registry().jobs[cell.job](cell.config, cell.options, staging)
            error = None
        except Exception as e:  # the cell's error goes into its row; the sweep goes on
            fields, error = {"status": ERROR, "ok": False}, _error_text(e)
            for p in list(staging.iterdir()):
                shutil.rmtree(p) if p.is_dir() else p.unlink()
            write_yaml_atomic(staging / "config.yaml", cell.config)
            (staging / "traceback.txt").write_text("".join(traceback.format_exception(type(e), e, e.__traceback__)))
        row = {**base_row(cell), **fields, "error": error, "time_s": time.perf_counter() - t0,
               "host": socket.gethostname(), "pid": os.getpid()}
        write_json_atomic(staging / "cell.json", {"key": cell.key, "label": cell.label, "values": cell.values,
                                                   "job": cell.job, "options": cell.options, "row": row})
        files = {p.relative_to(staging).as_posix(): p.read_bytes() for p in staging.rglob("*") if p.is_file()}
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return CellOutcome(row, files)


def lost_cell(cell: Cell, e: BaseException) -> CellOutcome:
    """The outcome of a cell whose task failed outside the job (e.g. it killed its workers)."""
    row = {**base_row(cell), "status": ERROR, "ok": False, "error": _error_text(e), "time_s": None, "host": None, "pid": None}
    return CellOutcome(row, {"cell.json": json.dumps({"key": cell.key, "label": cell.label, "row": row}).encode()})


def cell_dir(out: Path, cell: Cell) -> Path:
    return Path(out) / "cells" / cell.dir_name


def publish_cell(out: Path, cell: Cell, outcome: CellOutcome) -> Path:
    """The cell's directory, written whole (a rerun of a cell replaces its directory)."""
    run_dir = RunDirectory(cell_dir(out, cell), overwrite=True)
    staging = run_dir.stage()
    try:
        for name, data in outcome.files.items():
            path = staging / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
    except BaseException:
        run_dir.discard()
        raise
    return run_dir.publish()


def completed_row(out: Path, cell: Cell) -> dict | None:
    """The row of a cell already computed in `out` (same hash, not an error), else None."""
    path = cell_dir(out, cell) / "cell.json"
    try:
        done = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    row = done.get("row") or {}
    return row if done.get("key") == cell.key and row.get("status") not in (ERROR, None) else None


@dataclass
class SweepResult:
    rows: list[dict]
    computed: list[int]       # indices of the cells computed by this run
    skipped: list[int]        # indices of the cells found complete (--resume)
    out: Path
    wall_time_s: float

    @property
    def failed(self) -> list[int]:
        return [r["cell"] for r in self.rows if r.get("status") == ERROR]


def check_out(out: Path, resume: bool):
    """An existing non-empty --out is refused unless --resume continues it."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out: expected a directory, {out} is a file")
    check_not_below_a_file(out)
    if not resume and out.is_dir() and any(out.iterdir()):
        raise OutputError(f"--out: {out} exists and is not empty (an earlier sweep: --resume continues it, "
                          "or choose a new --out)")


def _pending_row(cell: Cell) -> dict:
    return {**base_row(cell), "status": PENDING, "error": None}


def _gather_dask(client, cells, on_outcome):
    """Submit the cells, publish each outcome as it arrives."""
    from distributed import as_completed

    futures = client.map(run_cell, cells, key=[f"cell-{c.index}-{c.key[:12]}" for c in cells], pure=False)
    by_key = {f.key: c for f, c in zip(futures, cells)}
    try:
        for fut in as_completed(futures, loop=client.loop):
            cell = by_key[fut.key]
            try:
                outcome = fut.result()
            except Exception as e:  # KilledWorker, a cell that cannot be unpickled, ...
                outcome = lost_cell(cell, e)
            on_outcome(cell, outcome)
    finally:
        client.cancel(futures)


def run_sweep(cells: list[Cell], out: str | Path, client=None, executor=None, resume: bool = False,
              progress: bool = True, on_result: Callable | None = None, spec: dict | None = None) -> SweepResult:
    """Run the cells not yet complete in `out` on a dask `client` (published as they finish) or on
    an `executor` with map (published at the end); write the table.  on_result(cell, row) is
    called after each cell is published."""
    from tqdm import tqdm

    out = Path(out)
    check_out(out, resume)
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    if spec is not None:
        write_json_atomic(out / "sweep.json", spec)
    rows = {c.index: _pending_row(c) for c in cells}
    skipped = []
    for c in cells:
        row = completed_row(out, c) if resume else None
        if row is not None:
            rows[c.index] = row
            skipped.append(c.index)
    todo = [c for c in cells if c.index not in set(skipped)]
    computed = []
    bar = tqdm(total=len(cells), initial=len(skipped), desc="cells", unit="cell", file=sys.stderr,
               disable=not progress, dynamic_ncols=True)

    def on_outcome(cell, outcome):
        publish_cell(out, cell, outcome)
        rows[cell.index] = outcome.row
        computed.append(cell.index)
        bar.update(1)
        if on_result is not None:
            on_result(cell, outcome.row)

    try:
        if todo and client is not None:
            _gather_dask(client, todo, on_outcome)
        elif todo:
            for cell, outcome in zip(todo, executor.map(run_cell, todo)):
                on_outcome(cell, outcome)
    finally:
        bar.close()
        write_table(out, [rows[c.index] for c in cells])
    return SweepResult([rows[c.index] for c in cells], computed, skipped, out, time.perf_counter() - t0)


@contextlib.contextmanager
def sweep_client(scheduler: str | None = None, workers: int | None = None, what: str = "--scheduler",
                 cells: int | None = None):
    """A distributed.Client of the scheduler at `scheduler` (ConfigError naming `what`, where the
    address came from, when it does not connect and answer within 5 s), else of an embedded
    LocalCluster of `workers` (at most the cores, and at most `cells`: a worker per cell to run)."""
    from distributed import Client

    from ..executors import SchedulerError, connect

    if scheduler:
        try:
            client = connect(scheduler)
        except SchedulerError as e:
            raise ConfigError(f"{what}: {e}")
        try:
            yield client
        finally:
            client.close()
        return
    with local_cluster(workers, cells) as cluster, Client(cluster, set_as_default=False) as client:
        yield client


def local_cluster(workers: int | None = None, cells: int | None = None):
    """An embedded distributed.LocalCluster: `workers` processes (default: one per core; at most
    the cores, and at most `cells`, each cut said in one line) of one thread each (a cell is a
    single-threaded solve), quiet logs, no dashboard."""
    import logging

    import dask
    from distributed import LocalCluster

    n = resolve_workers(workers or 0, what="--workers")
    if cells is not None and 0 < cells < n:
        print(f"note: {cells} cells to compute, so {cells} workers", file=sys.stderr, flush=True)
        n = cells
    with dask.config.set(LOCAL_CLUSTER_CONFIG):
        # preload: each worker imports what a cell runs (CasADi, numpy, the pipeline) when it starts,
        # not in its first cell
        # the scheduler's HTTP routes (health, metrics) on a free port: two clusters at once (two
        # sweeps, a sweep beside a test) would otherwise both ask for 8787 and the second warn
        return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                            scheduler_kwargs={"dashboard_address": ":0"}, silence_logs=logging.CRITICAL,
                            preload=["eyehand_casadi.sweep.runner", "eyehand_casadi.pipeline"])
