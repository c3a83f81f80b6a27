"""The run directory's contract: the names of its files, their writers and their checked readers.

A run of eyehand-solve holds config.yaml (the resolved config), solution.npz (the plan: t, mean,
variance, controls, belief, names, solver extras) and summary.json (`Summary`); eyehand-compare
writes comparison.json, eyehand-simulate simulation.json, trials.npz and both plans (solution.npz,
solution_ce.npz); a failed run keeps config.yaml and traceback.txt.  Every file is written whole
or not at all (io's atomic writers; the directory itself is staged and renamed by
io.RunDirectory); `output_dir` chooses a run's directory, once.  `read_solution` is the one
reader of a solution.npz: the api, the CLI, the sweep, the reports and the config (search.init)
read through it.
"""
from __future__ import annotations

import datetime as _dt
import os
import stat
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ConfigError, clip, show
from .io import ReadError, check_npz, read_json as read_json_file, write_bytes_atomic, write_json_atomic, write_npz_atomic, write_yaml_atomic

CONFIG = "config.yaml"
SOLUTION = "solution.npz"
SOLUTION_CE = "solution_ce.npz"   # eyehand-simulate's certainty-equivalent plan
SUMMARY = "summary.json"
COMPARISON = "comparison.json"
SIMULATION = "simulation.json"
TRIALS = "trials.npz"
DENSE = "dense.json"
TRACEBACK = "traceback.txt"
SOLVE_FILES = (CONFIG, SUMMARY, SOLUTION)  # what makes a directory a run of eyehand-solve
RUNS_ROOT = Path("runs")


def output_dir(configured: str | None, config_path: str | None, suffix: str = "") -> Path:
    """A run's directory: the config's output.dir when set, else a fresh
    runs/<config name>-<timestamp><suffix> (-2, -3, ... when taken)."""
    if configured:
        return Path(configured)
    name = Path(config_path).stem if config_path else "default"
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    out, n = RUNS_ROOT / f"{name}-{stamp}{suffix}", 1
    while out.exists():
        n += 1
        out = RUNS_ROOT / f"{name}-{stamp}-{n}{suffix}"
    return out


# ------------------------------------------------------------------------------------------------
# Writers
# ------------------------------------------------------------------------------------------------
def write_solve(out_dir: Path, cfg: dict, arrays: dict, summary: dict):
    """eyehand-solve's three files, each written whole or not at all."""
    out_dir.mkdir(parents=True, exist_ok=True)
    write_yaml_atomic(out_dir / CONFIG, cfg)
    write_npz_atomic(out_dir / SOLUTION, **arrays)
    write_json_atomic(out_dir / SUMMARY, summary)


def write_compare(out_dir: Path, cfg: dict, report: dict):
    """eyehand-compare's config.yaml and comparison.json."""
    out_dir.mkdir(parents=True, exist_ok=True)
    write_yaml_atomic(out_dir / CONFIG, cfg)
    write_json_atomic(out_dir / COMPARISON, report)


def write_simulate(out_dir: Path, cfg: dict, plans: dict[str, dict], trials: dict, report: dict):
    """eyehand-simulate's files: config.yaml, the plans (file name -> arrays; solution.npz and
    solution_ce.npz, so that the directory serves as --from again), trials.npz, simulation.json."""
    out_dir.mkdir(parents=True, exist_ok=True)
    write_yaml_atomic(out_dir / CONFIG, cfg)
    for name, arrays in plans.items():
        write_npz_atomic(out_dir / name, **arrays)
    write_npz_atomic(out_dir / TRIALS, **trials)
    write_json_atomic(out_dir / SIMULATION, report)


def write_dense(out_dir: Path, cfg: dict, check: dict):
    """The dense check's config.yaml and dense.json."""
    write_yaml_atomic(out_dir / CONFIG, cfg)
    write_json_atomic(out_dir / DENSE, check)


def write_failure(out_dir: Path, cfg: dict, traceback_text: str) -> Path:
    """A failed run's directory: only config.yaml and traceback.txt (what says why)."""
    write_yaml_atomic(out_dir / CONFIG, cfg)
    return write_bytes_atomic(out_dir / TRACEBACK, traceback_text.encode())


# No solve gives a number beyond this (the config's bound, config.schema.MAX_MAGNITUDE, too):
# gains of 1e300 would overflow the closed loop.
MAX_MAGNITUDE = 1e12


# ------------------------------------------------------------------------------------------------
# Readers
# ------------------------------------------------------------------------------------------------
def read_solution(path, key: str, want: dict[str, tuple] | None = None, required: tuple[str, ...] = (),
                  hints: dict[str, str] | None = None) -> dict:
    """Every array of a solution.npz, those named in `want` checked: numbers of exactly that shape
    (no transposes), finite, as floats; the `required` ones present (a missing one's message gets
    `hints[name]`).  The file must be a regular .npz without pickled objects whose members' headers
    match their sizes (io.check_npz).  Numbers beyond MAX_MAGNITUDE (gains of 1e300) are refused
    too: no solve gives them, and they overflow the closed loop.  Anything else is a ConfigError on
    `key` (the config key or option that named the file)."""
    name = show(str(path))
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            raise ConfigError(f"{key}: {name} is not a regular file")
        if not zipfile.is_zipfile(path):
            raise ConfigError(f"{key}: expected a solution.npz written by eyehand-solve, {name} is not an .npz archive")
        check_npz(path)
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in required if k not in data.files]
            if missing:
                hint = "".join((hints or {}).get(k, "") for k in missing)
                raise ConfigError(f"{key}: expected a solution.npz of eyehand-solve, {name} has no "
                                  f"{', '.join(missing)}{hint}")
            arrays = {k: data[k] for k in data.files}
    except ConfigError:
        raise
    except FileNotFoundError:
        raise ConfigError(f"{key}: {name} not found")
    except OSError as e:
        raise ConfigError(f"{key}: cannot read {name} ({e.strerror or e})")
    except ReadError as e:  # pickled objects, a header declaring a huge shape
        raise ConfigError(f"{key}: cannot read it as a solution.npz ({clip(str(e), 200)})")
    except (ValueError, zipfile.BadZipFile, EOFError) as e:  # a damaged archive
        raise ConfigError(f"{key}: cannot read {name} as a solution.npz ({clip(str(e).splitlines()[0] if str(e) else type(e).__name__)})")
    return {k: _checked(arr, k, want[k], key, name) if k in (want or {}) else arr for k, arr in arrays.items()}


def _checked(arr: np.ndarray, k: str, shape: tuple, key: str, name: str) -> np.ndarray:
    """Array `k` of a solution.npz as floats, checked: numbers of exactly `shape`, finite."""
    if arr.dtype.kind not in "fiu":
        raise ConfigError(f"{key}: {name}: expected {k} of numbers, got dtype {arr.dtype}")
    if arr.shape != shape:
        raise ConfigError(f"{key}: {name}: expected {k} of shape {shape} (this config's N and belief), got {arr.shape}")
    arr = arr.astype(float)
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{key}: {name}: expected finite {k}, got NaN or infinite entries")
    if np.abs(arr).max(initial=0.0) > MAX_MAGNITUDE:
        raise ConfigError(f"{key}: {name}: expected {k} of magnitude at most {MAX_MAGNITUDE:g}, got {np.abs(arr).max():.3g}")
    return arr


def read_init_controls(path: str, n_steps: int, nu: int = 6) -> np.ndarray:
    """The controls (N, 6) of `search.init`: a solution.npz of eyehand-solve or any .npz with an
    array `controls` of shape (N, 6), finite; anything else is a ConfigError on search.init."""
    return read_solution(path, "search.init", {"controls": (n_steps, nu)}, ("controls",),
                         {"controls": f" (expected a solution.npz or an .npz with controls of shape {(n_steps, nu)})"}
                         )["controls"]


def read_warm_start(path: str, n_steps: int, nx: int, nu: int) -> dict:
    """States, controls and (if saved) costates of a solution.npz, checked against the problem:
    `belief` (N+1, nx) and `controls` (N, nu) of finite numbers, and `costates`, when present,
    (N+1, nx) and finite.  Anything else is a ConfigError on nlp.warm_start."""
    out = read_solution(path, "nlp.warm_start",
                        {"belief": (n_steps + 1, nx), "controls": (n_steps, nu), "costates": (n_steps + 1, nx)},
                        ("belief", "controls"))
    return {"X": out["belief"], "U": out["controls"], "costates": out.get("costates")}


def read_plan(path: Path, n_steps: int, nx: int, nu: int, gains: bool) -> dict:
    """A plan for the closed loop (--from): controls (N, nu) and belief (N+1, nx), and the
    feedback gains (N, nu, nx) when the policy needs them (`gains`)."""
    want = {"controls": (n_steps, nu), "belief": (n_steps + 1, nx)}
    if gains:
        want["gains"] = (n_steps, nu, nx)
    return read_solution(path, "--from", want, tuple(want),
                         {"gains": " (a solve by Ipopt or fatrop has none; policy open_loop needs no gains)"})


def missing_files(run_dir: Path, names: tuple[str, ...] = SOLVE_FILES) -> list[str]:
    """Which of `names` `run_dir` lacks."""
    return [n for n in names if not (Path(run_dir) / n).is_file()]


def check_solve_dir(run_dir: Path):
    """A run directory of eyehand-solve (config.yaml, summary.json, solution.npz), else
    a ConfigError saying what is missing (and pointing at traceback.txt of a failed run)."""
    d = Path(run_dir)
    missing = missing_files(d)
    if missing:
        why = " (a failed run: see traceback.txt)" if (d / TRACEBACK).is_file() else ""
        raise ConfigError(f"{d}: not a run directory of eyehand-solve, no {', '.join(missing)}{why}")


def read_json(path: Path) -> dict:
    """A JSON mapping of a run (summary.json, comparison.json, simulation.json, dense.json), read
    by io.read_json (bounded, a regular file); a damaged one is a one-line ConfigError."""
    try:
        data = read_json_file(path)
    except ReadError as e:
        raise ConfigError(str(e))
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping, got {type(data).__name__}")
    return data


def read_summary(run_dir: Path) -> Summary:
    """summary.json of a run directory, as its Summary record."""
    return Summary(read_json(Path(run_dir) / SUMMARY))


def read_run_solution(run_dir: Path) -> dict:
    """Every array of a run directory's solution.npz (read_solution, unchecked shapes)."""
    return read_solution(Path(run_dir) / SOLUTION, str(Path(run_dir) / SOLUTION))


@dataclass(frozen=True)
class Summary:
    """summary.json of a solve, with named access to what the api, the sweep and the reports
    read (the whole mapping stays in `data`, as written)."""

    data: dict

    @property
    def status(self) -> str | None:
        return self.data.get("status")

    @property
    def cost(self) -> float | None:
        return self.data.get("cost")

    @property
    def fixation_order(self) -> list[str]:
        return list(self.data.get("fixation_order") or [])

    @property
    def gaze_leads(self) -> dict:
        """{gate: lead in s or None} of the gates."""
        return {g: (v or {}).get("lead_s") for g, v in (self.data.get("gaze_lead_s") or {}).items()}

    @property
    def starts(self) -> list[dict]:
        return list(self.data.get("starts") or [])

    def get(self, key: str, default=None):
        return self.data.get(key, default)
