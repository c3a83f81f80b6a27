"""What every workflow opens with (`open_run`): the typed settings with the run's output
directory chosen (runs.output_dir), where the files go (the directory itself, or the staging
directory the api publishes as a whole), and the run's echo and once-only warnings."""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Callable, NamedTuple

from .. import runs
from .settings import RunSettings, run_settings


def log(msg: str):
    print(msg, flush=True)


def warn(msg: str):
    print(msg, file=sys.stderr, flush=True)


def quiet(msg: str):
    pass


def print_once(emit=warn):
    """`emit` that passes each distinct message once: the derivatives and the DDP iteration fall
    back for the same reason (no compiler, a bad flag), which a run says once."""
    seen = set()

    def once(msg: str):
        if msg not in seen:
            seen.add(msg)
            emit(msg)

    return once


class RunContext(NamedTuple):
    """One run: its settings (output.dir set), the directory it reports (`out_dir`), the one its
    files are written to (`write_dir`), its progress lines (`echo`) and warnings (`warn`, each once)."""

    settings: RunSettings
    out_dir: Path
    write_dir: Path
    echo: Callable[[str], None]
    warn: Callable[[str], None]


def open_run(cfg: dict, config_path: str | None, echo=log, write_dir: Path | None = None,
             suffix: str = "") -> RunContext:
    """The RunContext of a resolved config: output.dir as configured, else a fresh
    runs/<config name>-<timestamp><suffix>; `write_dir` (a staging directory) or that directory
    for the files.  `cfg` itself is not changed."""
    settings = run_settings(cfg)
    out_dir = runs.output_dir(settings.output.dir, config_path, suffix)
    settings = settings.with_output_dir(out_dir)
    return RunContext(settings, out_dir, Path(write_dir) if write_dir is not None else out_dir, echo, print_once())
