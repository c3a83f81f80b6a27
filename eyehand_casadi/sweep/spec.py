"""A sweep's spec (YAML) and its cells.

    job: solve                 # solve | compare | simulate | a study's job (the registry, sweep/registry.py)
    options: {}                # the job's options (compare: solvers, cold)
    base: ../configs/default.yaml   # the config of every cell (relative to the spec; null: the packaged defaults)
    configs:                   # or: one cell base per config file (scenes, regimes); globs allowed;
      - ../configs/scenes/[0-9][0-9]_*.yaml   # an entry may be {name: scene_03, path: FILE, set: [...]}
    random_scenes: {seed: 0, count: 10}   # and/or: the base config with random scenes (eyehand_casadi.scenes)
    set: [horizon.tau=0.075]   # --set overrides of every cell (a list of texts or a mapping)
    axes:                      # --set-style axes: a dotted key and its values
      model.sigma_h: [0.001, 0.01]
      horizon.N: [40, 75]
    combine: grid              # grid (every combination) or zip (the i-th value of every axis)
    seeds: [0, 1]              # an axis over the config's `seed`
    report: scenes             # the report of `eyehand-sweep report` (a study's: scenes | regimes | dense | correlated | tau), optional

The cells are configs x (axes, grid or zipped) x seeds.  A cell's config is the config file with
`solver.verbose=0`, `output.figures=false`, `search.workers=1`, `simulate.workers=1` (one core: the
sweep's parallelism is its cells), then its config entry's `set` (cases that differ in several
keys at once: sweeps/correlated.yaml), then `set`, then its axis values and seed; it is validated
here, before anything runs.  A cell is identified by the hash of its job, options and resolved
config (without `output`): `--resume` skips the cells whose hash has a complete run.
"""
from __future__ import annotations

import copy
import glob
import hashlib
import itertools
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

from .. import config as config_mod
from ..config import ConfigError
from .registry import registry

SPEC_KEYS = ("job", "options", "base", "configs", "random_scenes", "set", "axes", "combine", "seeds", "report")
COMBINE = ("grid", "zip")
CELL_DEFAULTS = {"solver.verbose": 0, "output.figures": False, "search.workers": 1, "simulate.workers": 1}
MAX_CELLS = 100_000


@dataclass(frozen=True)
class Cell:
    """One run of a sweep: its index, label, the values of its axes, job, options and config."""

    index: int
    label: str
    values: dict = field(repr=False)     # axis -> value (with `config` and `seed` when swept)
    job: str
    options: dict = field(repr=False)
    config: dict = field(repr=False)     # resolved and validated
    key: str = ""                        # sha256 of job, options and config (without output)

    @property
    def dir_name(self) -> str:
        safe = re.sub(r"[^A-Za-z0-9._=+-]+", "_", self.label)[:80].strip("_") or "cell"
        return f"{safe}-{self.key[:10]}"


@dataclass
class SweepSpec:
    path: Path | None
    job: str
    options: dict
    configs: list[tuple[str, str | None, list]]  # (name, path or None for the packaged defaults, overrides)
    overrides: list[tuple[str, object]]
    axes: dict[str, list]
    combine: str
    seeds: list[int] | None
    report: str | None


def cell_key(job: str, options: dict, cfg: dict) -> str:
    body = {"job": job, "options": options, "config": {k: v for k, v in cfg.items() if k != "output"}}
    return hashlib.sha256(json.dumps(body, sort_keys=True, default=str).encode()).hexdigest()


def _pairs(value, key: str) -> list[tuple[str, object]]:
    """`set` as (dotted key, value) pairs: a list of KEY=VALUE texts or a mapping."""
    if value is None:
        return []
    if isinstance(value, dict):
        return [(str(k), v) for k, v in value.items()]
    if isinstance(value, list) and all(isinstance(t, str) for t in value):
        return [config_mod.parse_override(t) for t in value]
    raise ConfigError(f"{key}: expected a list of KEY=VALUE texts or a mapping of dotted keys to values")


def _config_entries(value, here: Path) -> list[tuple[str, str | None, list]]:
    """(name, path, overrides) per cell base: a file, a glob, or {name, path, set} (`set`: overrides
    of that base only, applied before the spec's `set`; path omitted: the packaged defaults)."""
    if not isinstance(value, list) or not value:
        raise ConfigError("configs: expected a non-empty list of config files (globs allowed)")
    out = []
    for i, entry in enumerate(value):
        if isinstance(entry, dict) and set(entry) <= {"name", "path", "set"} and isinstance(entry.get("name"), str):
            path = entry.get("path")
            out.append((entry["name"], None if path is None else str(here / str(path)),
                        _pairs(entry.get("set"), f"configs[{i}].set")))
            continue
        if not isinstance(entry, str):
            raise ConfigError(f"configs[{i}]: expected a file name, a glob or {{name: NAME, path: FILE, set: [KEY=VALUE, ...]}}")
        matches = sorted(glob.glob(str(here / entry)))
        if not matches:
            raise ConfigError(f"configs[{i}]: no config file matches {entry!r} (relative to {here})")
        out += [(Path(m).stem, m, []) for m in matches]
    return out


def _random_scenes(value, base_path) -> list[tuple[str, str | None, list]]:
    """`random_scenes: {seed: S, count: K}`: K cells on the base config with the scenes of
    eyehand_casadi.scenes.random_scenes(S, K), named `random S/i`."""
    from ..scenes import random_scenes, scene_overrides

    if value is None:
        return []
    ok = isinstance(value, dict) and set(value) == {"seed", "count"} and all(
        isinstance(value[k], int) and not isinstance(value[k], bool) and value[k] >= 0 for k in value)
    if not ok or value["count"] > 10_000:
        raise ConfigError("random_scenes: expected {seed: S, count: K} with integers S >= 0 and 0 <= K <= 10000")
    return [(f"random {value['seed']}/{i}", base_path, [config_mod.parse_override(t) for t in scene_overrides(sc)])
            for i, sc in enumerate(random_scenes(value["seed"], value["count"]))]


def _axes(value) -> dict[str, list]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ConfigError("axes: expected a mapping of dotted config keys to lists of values")
    for key, values in value.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"axes.{key}: expected a non-empty list of values")
    return {str(k): v for k, v in value.items()}


def _choice(raw: dict, key: str, choices, default):
    value = raw.get(key, default)
    if value not in choices:
        raise ConfigError(f"{key}: expected one of {', '.join(map(str, choices))}, got {value!r}")
    return value


def parse_spec(raw, path: Path | None = None, jobs=None) -> SweepSpec:
    """The spec of a mapping read from `path` (relative file names are relative to its folder)."""
    if not isinstance(raw, dict):
        raise ConfigError(f"spec: expected a mapping of {', '.join(SPEC_KEYS)}, got {type(raw).__name__}")
    unknown = [k for k in raw if k not in SPEC_KEYS]
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown key of a sweep spec; expected one of {', '.join(SPEC_KEYS)}")
    here = path.parent if path is not None else Path(".")
    known = registry()
    job = _choice(raw, "job", tuple(known.jobs) if jobs is None else tuple(jobs), "solve")
    options = raw.get("options") or {}
    if not isinstance(options, dict):
        raise ConfigError("options: expected a mapping of the job's options")
    allowed = known.job_options.get(job, ())
    unknown = [k for k in options if k not in allowed]
    if unknown:
        raise ConfigError(f"options.{unknown[0]}: unknown option of the job {job}; expected "
                          + (", ".join(allowed) if allowed else "none"))
    if job in known.option_checks:  # the values too, before anything runs
        known.option_checks[job](options)
    base = raw.get("base")
    base_path = str(here / str(base)) if base else None
    if "configs" in raw:
        configs = _config_entries(raw["configs"], here)
    elif "random_scenes" not in raw:
        configs = [(Path(str(base)).stem if base else "default", base_path, [])]
    else:
        configs = []
    configs += _random_scenes(raw.get("random_scenes"), base_path)
    seeds = raw.get("seeds")
    if seeds is not None and (not isinstance(seeds, list) or not seeds
                              or not all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s < 2**32 for s in seeds)):
        raise ConfigError("seeds: expected a non-empty list of integers from 0 to 2**32 - 1")
    report = raw.get("report")
    if report is not None:
        _choice(raw, "report", tuple(known.reports), None)
    return SweepSpec(path, job, options, configs, _pairs(raw.get("set"), "set"), _axes(raw.get("axes")),
                     _choice(raw, "combine", COMBINE, "grid"), seeds, report)


def read_spec(path: str | Path, jobs=None) -> SweepSpec:
    """The spec of a YAML file, read as a config file is (config.read_yaml_file: a regular file of
    at most 1 MB; a 5000-digit integer or nesting deeper than Python's stack is a ConfigError)."""
    path = Path(path)
    return parse_spec(config_mod.read_yaml_file(path, "spec"), path, jobs)


def _combinations(spec: SweepSpec) -> list[dict]:
    keys = list(spec.axes)
    if spec.combine == "zip":
        lengths = {len(v) for v in spec.axes.values()}
        if len(lengths) > 1:
            raise ConfigError("combine: zip needs axes of one length; got lengths "
                              + ", ".join(f"{k} {len(v)}" for k, v in spec.axes.items()))
        rows = zip(*spec.axes.values())
    else:
        rows = itertools.product(*spec.axes.values())
    return [dict(zip(keys, r)) for r in rows]


def _apply(cfg: dict, pairs, prefix: str = "") -> dict:
    for key, value in pairs:
        try:
            cfg = config_mod.apply_overrides(cfg, {key: value})
        except ConfigError as e:
            raise ConfigError(f"{prefix}{e}")
    return cfg


def _label(name: str, n_configs: int, values: dict, seed) -> str:
    parts = [name] if n_configs > 1 or not values else []
    parts += [f"{k.rsplit('.', 1)[-1]}={v}" for k, v in values.items()]
    if seed is not None:
        parts.append(f"seed={seed}")
    return ",".join(parts) or name


def expand(spec: SweepSpec) -> list[Cell]:
    """The cells of a spec, each config resolved and validated (ConfigError names the key)."""
    combos = _combinations(spec)
    seeds = spec.seeds if spec.seeds is not None else [None]
    n = len(spec.configs) * len(combos) * len(seeds)
    if n > MAX_CELLS:
        raise ConfigError(f"axes: expected at most {MAX_CELLS} cells, got {n}")
    cells = []
    for name, path, own in spec.configs:
        try:
            base = config_mod.load_config(path, CELL_DEFAULTS)
        except ConfigError as e:
            raise ConfigError(f"configs: {name}: {e}")
        base = _apply(base, own, f"configs: {name}: ")
        base = _apply(base, spec.overrides, "set: ")
        for values in combos:
            with_axes = _apply(base, values.items(), "axes.")
            for seed in seeds:
                cfg = with_axes if seed is None else _apply(with_axes, [("seed", seed)], "seeds: ")
                cfg = copy.deepcopy(cfg)
                swept = dict(values)
                if len(spec.configs) > 1:
                    swept = {"config": name, **swept}
                if seed is not None:
                    swept["seed"] = seed
                cells.append(Cell(len(cells), _label(name, len(spec.configs), values, seed), swept,
                                  spec.job, dict(spec.options), cfg, cell_key(spec.job, spec.options, cfg)))
    return cells
