"""The Python API, for notebooks and scripts; the command line is built on it.

    import eyehand_casadi as eh
    run = eh.solve("configs/default.yaml", overrides={"horizon.N": 40, "horizon.tau": 0.075})
    run.summary["cost"], run.mean.shape, run.metrics["fixation_order"]
    run.plot_plane("plane.png")
    again = eh.load(run.out_dir)

`solve` validates the config exactly as `eyehand-solve` does (a mistake raises ConfigError, a bad
output directory OutputError, both with the one-line message the CLI prints), checks the output
directory before solving, writes the run into a fresh sibling directory and renames it into place
when complete (RunDirectory).  If the solve fails with an internal error, the run directory holds
`config.yaml` and `traceback.txt`, and the exception carries `traceback_file`.
"""
from __future__ import annotations

import copy
import tempfile
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import config as config_mod
from . import runs
from .io import RunDirectory
from .pipeline.settings import configured_output_dir


def _array(name: str, doc: str) -> property:
    """A Run's property: its solution.npz array `name`."""
    return property(lambda self: self.arrays[name], doc=doc)


@dataclass
class Run:
    """One solved run: its resolved config, summary.json, the solution.npz arrays, its directory."""

    config: dict = field(repr=False)
    summary: dict = field(repr=False)
    arrays: dict[str, np.ndarray] = field(repr=False)
    out_dir: Path | None
    _metrics: dict | None = field(default=None, repr=False)

    def __repr__(self) -> str:
        return (f"Run(status={self.summary.get('status')!r}, cost={self.summary.get('cost')}, "
                f"N={self.summary.get('N')}, out_dir={str(self.out_dir) if self.out_dir else None!r})")

    t = _array("t", "Times [N+1] (s).")
    mean = _array("mean", "Belief means [N+1, 17], columns named by `state_names`.")
    variance = _array("variance", "Belief variances [N+1, 14] (the diagonal of Sigma), columns named by `variance_names`.")
    controls = _array("controls", "Displacements per step [N, 6]: hand 1, hand 2, gaze (x, y each).")

    @property
    def state_names(self) -> list[str]:
        return [str(s) for s in self.arrays["state_names"]]

    @property
    def status(self) -> str:
        return self.summary["status"]

    @property
    def cost(self) -> float:
        return self.summary["cost"]

    @property
    def converged(self) -> bool:
        from .solvers.result import CONVERGED_STATUSES

        return self.status in CONVERGED_STATUSES

    @property
    def metrics(self) -> dict:
        """The behaviour metrics of eyehand_casadi.analysis.analyse (fixations, order, leads, ...)."""
        if self._metrics is None:
            from .analysis.metrics import analyse

            self._metrics = analyse(self.arrays)
        return self._metrics

    def _plot(self, fn, path, formats):
        paths, _ = fn(self.arrays, self.metrics, path, formats=tuple(formats))
        return paths

    def plot_plane(self, path: str | Path = "plane.png", formats=("png",)) -> list[str]:
        """Figure 1(b) of the paper, the xy plane; returns the files written."""
        from .analysis.plots import plot_plane

        return self._plot(plot_plane, path, formats)

    def plot_time(self, path: str | Path = "time.png", formats=("png",)) -> list[str]:
        """Figure 1(c), x and y against time; returns the files written."""
        from .analysis.plots import plot_time

        return self._plot(plot_time, path, formats)

    def plot_uncertainty(self, path: str | Path = "uncertainty.png", formats=("png",)) -> list[str]:
        """The belief variances against time; returns the files written."""
        from .analysis.plots import plot_uncertainty

        return self._plot(plot_uncertainty, path, formats)


def _with_overrides(config, overrides, **output) -> tuple[dict, str | None]:
    """(resolved config, config path) from a YAML path (None: the defaults) or a config mapping
    (e.g. a loaded config.yaml, or just the sections it changes), with the overrides applied, then
    the `output` keys given (figures=, animate=; None: as configured)."""
    if isinstance(config, dict):
        cfg = config_mod.load_config(None, copy.deepcopy(config))
        cfg, path = config_mod.apply_overrides(cfg, overrides or ()), None
    else:
        cfg, path = config_mod.load_config(config, overrides or ()), (str(config) if config is not None else None)
    given = {f"output.{k}": bool(v) for k, v in output.items() if v is not None}
    return (config_mod.apply_overrides(cfg, given) if given else cfg), path


def _stage(cfg: dict, config_path: str | None, out, overwrite: bool, write: bool, suffix: str = ""):
    """(config, RunDirectory or None, staging path): the output directory (runs.output_dir: `out`,
    else the config's output.dir, else a fresh runs/ directory) chosen once and checked before any
    work, and set as the config's output.dir."""
    if not write:
        return cfg, None, Path(tempfile.mkdtemp(prefix="eyehand-run-"))
    final = runs.output_dir(out or configured_output_dir(cfg), config_path, suffix)
    cfg = config_mod.apply_overrides(cfg, {"output.dir": str(final)})
    run_dir = RunDirectory(final, overwrite=overwrite)
    return cfg, run_dir, run_dir.stage()


def _finish(run_dir: RunDirectory | None, staging: Path, cfg: dict, body):
    """body() with the staging policy: published when complete; discarded on a user error; on an
    internal error the run directory holds config.yaml and traceback.txt."""
    import shutil

    try:
        result = body()
    except (config_mod.ConfigError, KeyboardInterrupt) as e:
        if run_dir is not None:
            run_dir.discard()
        else:
            shutil.rmtree(staging, ignore_errors=True)
        raise e
    except Exception as e:
        if run_dir is None:
            shutil.rmtree(staging, ignore_errors=True)
            raise
        for p in staging.iterdir():  # a failed run keeps only what says why
            shutil.rmtree(p) if p.is_dir() else p.unlink()
        runs.write_failure(staging, cfg, "".join(traceback.format_exception(type(e), e, e.__traceback__)))
        try:
            final = run_dir.publish()
            e.traceback_file = str(final / runs.TRACEBACK)
        except (OSError, ValueError):
            e.traceback_file = str(staging / runs.TRACEBACK)
        raise
    if run_dir is not None:
        run_dir.publish()
    else:
        shutil.rmtree(staging, ignore_errors=True)
    return result


def solve(config: str | Path | dict | None = None, overrides: dict | list | tuple | None = None,
          out: str | Path | None = None, overwrite: bool = False, write: bool = True,
          figures: bool | None = None, animate: bool | None = None, echo=print) -> Run:
    """Solve a config (a YAML path; a config mapping such as run.config; None: the packaged
    defaults) and return the Run.

    overrides: {"horizon.N": 40, "model": {"sigma_h": 0.01}} (a mapping for a section is merged
        into it) or `--set` texts ["horizon.N=40"].
    out: the run directory (default: the config's output.dir, else runs/<name>-<timestamp>); it
        must not exist, or be empty, unless overwrite.  write=False writes nothing (the Run then
        has out_dir None).  figures / animate: override output.figures / output.animate.
    echo: where progress lines go (print; `lambda m: None` for silence).
    """
    from .pipeline import run_solve

    cfg, path = _with_overrides(config, overrides, figures=figures, animate=animate)
    cfg, run_dir, staging = _stage(cfg, path, out, overwrite, write)
    out_run = _finish(run_dir, staging, cfg, lambda: run_solve(cfg, path, echo=echo, write_dir=staging))
    arrays = out_run.arrays if out_run.arrays is not None else {}
    # the config of the plan (a refined run's at its finest step, as its config.yaml)
    return Run(config=out_run.config, summary=out_run.summary, arrays=dict(arrays),
               out_dir=out_run.out_dir if write else None)


def compare(config: str | Path | dict | None = None, overrides: dict | list | tuple | None = None,
            out: str | Path | None = None, overwrite: bool = False, write: bool = True,
            solvers=("ipopt",), cold: bool = True, echo=print) -> dict:
    """DDP against the NLP solvers (see eyehand-compare); returns comparison.json's report."""
    from .pipeline import check_compare_config, run_compare
    from .pipeline.compare import check_compare_solvers

    cfg, path = _with_overrides(config, overrides)
    check_compare_config(cfg)  # before anything is built or written
    solvers = check_compare_solvers(solvers)
    if not isinstance(cold, bool):
        raise config_mod.ConfigError(f"cold: expected True or False, got {cold!r:.40}")
    cfg, run_dir, staging = _stage(cfg, path, out, overwrite, write, suffix="-compare")
    return _finish(run_dir, staging, cfg,
                   lambda: run_compare(cfg, path, solvers=tuple(solvers), cold=cold, echo=echo, write_dir=staging))


@dataclass
class Simulation:
    """One closed-loop run (eyehand-simulate): its resolved config, simulation.json, its directory."""

    config: dict = field(repr=False)
    report: dict = field(repr=False)
    out_dir: Path | None
    converged: bool

    def __repr__(self) -> str:
        fail = {k: v["failure"]["p"] for k, v in self.report["planners"].items()}
        return f"Simulation(failure={fail}, out_dir={str(self.out_dir) if self.out_dir else None!r})"


def simulate(config: str | Path | dict | None = None, overrides: dict | list | tuple | None = None,
             out: str | Path | None = None, overwrite: bool = False, write: bool = True,
             from_dir: str | Path | None = None, figures: bool | None = None, echo=print) -> Simulation:
    """The closed loop of a config (see eyehand-simulate): both plans, solved or read from
    `from_dir` (a run directory of eyehand-solve or eyehand-simulate for the same problem), their
    trials in the same sampled worlds, and the files.  Trials, policy, seed, workers and world are
    config keys (`simulate.*`, `seed`, `world.*`), e.g. overrides={"simulate.trials": 200}."""
    from .pipeline import check_from_dir, check_simulate_config, run_simulate

    cfg, path = _with_overrides(config, overrides, figures=figures)
    check_simulate_config(cfg)  # before anything is built or written
    if from_dir is not None:
        check_from_dir(str(from_dir), cfg)
    cfg, run_dir, staging = _stage(cfg, path, out, overwrite, write, suffix="-simulate")
    result = _finish(run_dir, staging, cfg, lambda: run_simulate(
        cfg, path, None if from_dir is None else str(from_dir), echo=echo, write_dir=staging))
    return Simulation(config=cfg, report=result.report, out_dir=result.out_dir if write else None,
                      converged=result.converged)


def load(run_dir: str | Path) -> Run:
    """The Run of a directory written by eyehand-solve (or solve): config.yaml, summary.json,
    solution.npz.  A directory that is not one, or a file of it that is damaged, is a ConfigError
    with one line naming the file (runs.read_json, runs.read_solution: no pickles, headers checked)."""
    d = Path(run_dir)
    runs.check_solve_dir(d)
    cfg = config_mod.load_config(d / runs.CONFIG, run_directory=True)
    return Run(config=cfg, summary=runs.read_summary(d).data, arrays=runs.read_run_solution(d), out_dir=d)
