"""eyehand-data's workflows (docs/data.md): the check, the comparison and the synthetic data set.

The file side of the data path: a data set's scene configs and the runs' directories are read
here (config.load_config, then the typed border pipeline.settings; the arrays through
runs.read_solution), the analysis (eyehand_casadi.recordings) runs on the typed objects, and the
outputs go into a fresh directory published whole (io.RunDirectory): `eyehand-data compare`
writes data_comparison.json, data_comparison.md (the table) and figure_<scene>.png;
`eyehand-data synthesize` metadata.yaml, the synthetic samples and synthetic_truth.json.
"""
from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import yaml

from .. import runs
from ..config import load_config
from ..io import RunDirectory, write_bytes_atomic, write_json_atomic
from ..model import layout
from ..recordings.check import check_data
from ..recordings.compare import compare_scene, trial_results
from ..recordings.format import METADATA_NAME, DataError, metadata_tree
from ..recordings.settings import SceneSettings
from .settings import config_seed, recording_settings, scene_settings

COMPARISON_JSON = "data_comparison.json"
COMPARISON_TABLE = "data_comparison.md"
SYNTHETIC_TRUTH = "synthetic_truth.json"


def load_scene(path) -> SceneSettings:
    """A scene config file (a data set's scene, a run's config.yaml) as SceneSettings.  Read as a
    run directory's config: keys an older version wrote and that no longer choose anything
    (codegen.compiler, ...) are dropped rather than refused, since only the scene is used."""
    return scene_settings(load_config(path, run_directory=True))


def read_run(run_dir: str) -> tuple[SceneSettings, dict]:
    """The scene and solution arrays (t, mean) of an eyehand-solve run directory (runs.read_solution's checks)."""
    d = Path(run_dir)
    if not (d / runs.CONFIG).is_file():
        raise DataError(f"--run: {d}: not a run directory of eyehand-solve (no {runs.CONFIG})")
    sc = load_scene(d / runs.CONFIG)
    n = sc.N
    sol = runs.read_solution(d / runs.SOLUTION, "--run", {"t": (n + 1,), "mean": (n + 1, layout.NX_MEAN)}, ("t", "mean"))
    return sc, sol


def read_simulation(sim_dir: str) -> tuple[SceneSettings, np.ndarray, np.ndarray]:
    """The scene, times and belief planner's true states (T, N+1, 17) of an eyehand-simulate run."""
    d = Path(sim_dir)
    if not (d / runs.CONFIG).is_file():
        raise DataError(f"--simulate: {d}: not a run directory of eyehand-simulate (no {runs.CONFIG})")
    sc = load_scene(d / runs.CONFIG)
    n = sc.N
    arr = runs.read_solution(d / runs.TRIALS, "--simulate", {"t": (n + 1,)}, ("t", "belief_true_states"))
    states = np.asarray(arr["belief_true_states"], dtype=float)
    if states.ndim != 3 or states.shape[1:] != (n + 1, layout.NX_MEAN) or not np.all(np.isfinite(states)):
        raise DataError(f"--simulate: {d / runs.TRIALS}: expected finite belief_true_states of shape (T, {n + 1}, {layout.NX_MEAN})")
    return sc, arr["t"], states


def _published(out, overwrite: bool, write):
    """write(staging directory) -> result, the directory published whole, or nothing left on failure."""
    directory = RunDirectory(out, overwrite=overwrite)
    staging = directory.stage()
    try:
        result = write(staging)
        directory.publish()
    except BaseException:
        directory.discard()
        raise
    return result


def run_check(data: str, cfg: dict) -> dict:
    """`eyehand-data check`: the data set validated (recordings.check); returns its report."""
    return check_data(data, recording_settings(cfg), load_scene)[3]


def run_compare(data: str, run_dirs: list[str], out: str, cfg: dict, simulate: str | None = None,
                overwrite: bool = False, formats=("png",)) -> dict:
    """`eyehand-data compare` (see the module docstring and recordings.compare); returns the JSON written."""
    from ..recordings.plots import plot_comparison
    from ..recordings.table import comparison_table

    settings, seed = recording_settings(cfg), config_seed(cfg)
    meta, trials, scenes, summary = check_data(data, settings, load_scene)
    sim = read_simulation(simulate) if simulate else None
    results = trial_results(meta, trials, scenes, settings)
    compared = [compare_scene(run, read_run(run), meta, results, scenes, settings, seed, sim) for run in run_dirs]

    def write(staging: Path) -> dict:
        figures = {s["scene"]: plot_comparison(s, meta, scenes[s["scene"]], staging / f"figure_{s['scene']}", formats)
                   for s in compared}
        report = {"data": {k: summary[k] for k in ("data", "synthetic", "samples", "subjects", "trials", "scenes",
                                                     "sampling_rate_hz", "gaps")},
                  "settings": dataclasses.asdict(settings), "seed": seed,
                  "scenes": {s["scene"]: {k: v for k, v in s.items() if not k.startswith("_")} for s in compared},
                  "figures": {k: [Path(p).name for p in v] for k, v in figures.items()}}
        write_json_atomic(staging / COMPARISON_JSON, report)
        write_bytes_atomic(staging / COMPARISON_TABLE, comparison_table(report).encode())
        return report

    return _published(out, overwrite, write)


def run_synthesize(out: str, scene_files: dict[str, str], subjects: int, trials: int, rate_hz: float, seed: int,
                   fmt: str = "parquet", overwrite: bool = False) -> dict:
    """`eyehand-data synthesize`: a SYNTHETIC data set (recordings.synthetic: a scripted agent, not
    the model) of `scene_files` (name -> config file); returns the samples' file name and count."""
    from ..recordings.read import write_samples
    from ..recordings.synthetic import EXAMPLE_SCREEN, synthesize

    means = {name: load_scene(path).initial_mean() for name, path in scene_files.items()}
    df, truth = synthesize(means, subjects, trials, rate_hz, seed)

    def write(staging: Path) -> dict:
        samples = f"synthetic_samples.{fmt}"
        write_samples(df, staging / samples)
        rel = {k: os.path.relpath(os.path.abspath(v), os.path.abspath(out)) for k, v in scene_files.items()}
        meta = metadata_tree(rate_hz, samples, EXAMPLE_SCREEN, rel, synthetic=True,
                             description=f"SYNTHETIC recordings of eyehand-data synthesize (seed {seed}): a scripted "
                                         "agent, not human subjects and not the model")
        (staging / METADATA_NAME).write_text(yaml.safe_dump(meta, sort_keys=False))
        write_json_atomic(staging / SYNTHETIC_TRUTH, truth)
        return {"samples": samples, "rows": len(df)}

    return _published(out, overwrite, write)
