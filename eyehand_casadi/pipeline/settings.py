"""The typed border: a resolved config (config.load_config) turned into the typed objects every
workflow runs on, once (`run_settings`): the model's parameters and scene, the horizon, the
solvers' options (DDPOptions, NLPOptions, CodegenOptions), the search's (SearchOptions), the
closed loop's (SimulateSettings), the outputs', and the data path's (RecordingSettings,
SceneSettings).  Nothing below this module reads the config mapping; the mapping itself rides
along in `RunSettings.config` only to be written as config.yaml and to name the keys that differ
from the defaults.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from .. import config as config_mod
from ..choices import METHODS
from ..errors import ConfigError
from ..codegen import CodegenOptions
from ..executors import resolve_workers
from ..fit.settings import FitSettings
from ..model.parameters import ModelParameters, Scene
from ..recordings.settings import RecordingSettings, SceneSettings
from ..runs import read_init_controls
from ..search import SearchOptions
from ..search.refine import RefineOptions
from ..solvers.common import DDPOptions
from ..solvers.nlp import NLPOptions
from ..trust import TrustError, scheduler_address, toolchain, trusted_cache


def model_parameters(cfg: dict) -> ModelParameters:
    """The `model` and `cost` sections (and horizon.tau) as ModelParameters."""
    return ModelParameters(tau=cfg["horizon"]["tau"], **cfg["model"], **cfg["cost"])


def scene(cfg: dict) -> Scene:
    """The `scene` and `prior` sections as a Scene (the gates' four obstacles, left pair first)."""
    sc, pr = cfg["scene"], cfg["prior"]
    gates = sc["gates"]
    return Scene(
        hand1_start=tuple(sc["hand1_start"]), hand2_start=tuple(sc["hand2_start"]),
        gaze_start=tuple(sc["gaze_start"]), target=tuple(sc["target"]),
        obstacles=tuple(tuple(p) for p in gates["left"] + gates["right"]),
        k0=sc["k0"], prior_hand_variance=pr["hand_variance"],
        prior_target_variance=pr["target_variance"], prior_obstacle_variance=pr["obstacle_variance"],
        prior_gate_offset_variance=pr["gate_offset_variance"], prior_scene_offset_variance=pr["scene_offset_variance"],
    )


def scene_settings(cfg: dict) -> SceneSettings:
    """A scene config as the data path reads it: its Scene, scene.obstacle_size, horizon.N."""
    return SceneSettings(scene(cfg), cfg["scene"]["obstacle_size"], cfg["horizon"]["N"])


def scene_section(cfg: dict) -> dict:
    """The config's `scene` section alone, as a data set's scene config (no model parameters)."""
    return {"scene": cfg["scene"]}


def recording_settings(cfg: dict) -> RecordingSettings:
    """The config's `recordings` section as RecordingSettings (eyehand-data)."""
    return RecordingSettings(**cfg["recordings"])


def _fit_key(spec: str, cfg: dict) -> tuple[str, float, tuple[float, float]]:
    """--fit KEY[=LO:HI]: a numeric config key, its value and bounds (default: a tenth to ten times the value)."""
    key, sep, rng = spec.partition("=")
    node = cfg
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            raise ConfigError(f"--fit: {key}: not a key of the config")
        node = node[part]
    if isinstance(node, bool) or not isinstance(node, (int, float)):
        raise ConfigError(f"--fit: {key}: expected a numeric key, its value is {node!r}")
    if sep:
        lo_s, colon, hi_s = rng.partition(":")
        try:
            lo, hi = float(lo_s), float(hi_s)
        except ValueError:
            lo = hi = math.nan
        if not colon or not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ConfigError(f"--fit: {spec}: expected KEY=LO:HI with finite LO < HI")
    else:
        lo, hi = (0.1 * node, 10 * node) if node > 0 else (-1.0, 1.0)
    for v in (lo, hi):
        config_mod.apply_overrides(cfg, {key: float(v)})  # each bound must be a valid value of the key
    return key, float(node), (lo, hi)


def fit_settings(cfg: dict, specs: list[str]) -> FitSettings:
    """The `fit` section and the --fit specs (KEY[=LO:HI]) as FitSettings (eyehand-fit)."""
    parsed = [_fit_key(spec, cfg) for spec in specs]
    keys = tuple(k for k, _, _ in parsed)
    if len(set(keys)) != len(keys):
        raise ConfigError("--fit: a key is given twice")
    f = cfg["fit"]
    return FitSettings(keys, tuple(b for _, _, b in parsed), tuple(min(max(v, b[0]), b[1]) for _, v, b in parsed),
                       f["grid"], f["trials"], tuple(f["statistics"]), f["max_evaluations"], f["step"],
                       f["gaze_noise_deg"], f["hand_noise"], f["search"], f["compile"], f["executor"], f["workers"],
                       scheduler_address() if f["executor"] == "dask" else None)


def config_seed(cfg: dict) -> int:
    """The config's seed (eyehand-data's bootstrap; a run's settings carry it as RunSettings.seed)."""
    return cfg["seed"]


def ddp_options(cfg: dict, method: str | None = None) -> DDPOptions:
    """The config's `solver` section as DDPOptions (its keys that are DDPOptions fields)."""
    sv = cfg["solver"]
    names = {f.name for f in fields(DDPOptions)}
    return DDPOptions(method=method or sv["name"], **{k: v for k, v in sv.items() if k in names and k != "method"})


def nlp_options(cfg: dict) -> NLPOptions:
    """The config's `nlp` section as NLPOptions (its keys that are NLPOptions fields)."""
    names = {f.name for f in fields(NLPOptions)}
    return NLPOptions(**{k: v for k, v in cfg["nlp"].items() if k in names})


def codegen_options(cfg: dict, environ=None) -> CodegenOptions:
    """The config's `codegen` section (enabled, compile_full: what a config may choose) with the
    compiler, flags and cache of the user's environment (trust.toolchain, docs/security.md): the
    CodegenOptions every compiled part uses.  A setting outside the allow-list or, when code
    generation is on, a cache others can write is a one-line ConfigError."""
    cg = cfg["codegen"]
    try:
        opts = CodegenOptions(enabled=cg["enabled"], compile_full=cg["compile_full"], **toolchain(environ))
        if opts.enabled:
            trusted_cache(opts.cache_path())
    except TrustError as e:
        raise ConfigError(str(e))
    return opts


def search_options(cfg: dict) -> SearchOptions:
    """The config's `search` section as the SearchOptions of search.py."""
    sc = cfg["search"]
    return SearchOptions(
        orders=tuple(tuple(o) for o in sc["orders"]), lead_times_s=tuple(sc["lead_times_s"]),
        target_delays_s=tuple(sc["target_delays_s"]), min_dwell_s=sc["min_dwell_s"], saccade_s=sc["saccade_s"],
        routes=tuple(tuple(r) for r in sc["routes"]), refine_plans=sc["refine_plans"],
        refine_steps_s=tuple(sc["refine_steps_s"]), refine_max_solves=sc["refine_max_solves"],
        include_plain=sc["include_plain"], surrogate_plans=sc["surrogate_plans"])


@dataclass(frozen=True)
class Execution:
    """Where a section's work runs: `local` (forked processes or threads, `workers`; 0: all
    cores) or `dask` (the cluster at `scheduler`: --scheduler or $EYEHAND_SCHEDULER, never the
    config, docs/security.md)."""

    executor: str
    workers: int
    scheduler: str | None


@dataclass(frozen=True)
class SearchSettings:
    """The search as the workflows run it: on or off, its options, the start read from
    `search.init` (its controls, read and checked here), the surrogate for the full belief, and
    where its starts run."""

    enabled: bool
    options: SearchOptions
    init_controls: np.ndarray | None = field(repr=False, compare=False)
    surrogate: bool
    execution: Execution


@dataclass(frozen=True)
class SimulateSettings:
    """The closed loop: trials per planner, the policy, the replanning period, where the trials
    run, and the true worlds (`world`: the trial engine's form, a fixed scene as target and four
    obstacles or None)."""

    trials: int
    policy: str
    replan_every: int
    execution: Execution
    world: dict


@dataclass(frozen=True)
class OutputSettings:
    dir: str | None
    figures: bool
    formats: tuple[str, ...]
    animate: bool
    animation_format: str


@dataclass(frozen=True)
class RunSettings:
    """Everything a workflow runs on, typed (see the module docstring)."""

    config: dict = field(repr=False, compare=False)  # the resolved config: written as config.yaml
    params: ModelParameters
    scene: Scene
    N: int
    tau: float
    belief: str
    seed: int
    obstacle_size: float
    solver: str            # the local solver's name (a DDP method or an NLP solver)
    verbose: int
    ddp: DDPOptions        # of the config's DDP method (ddp when the solver is an NLP solver)
    backend: str           # the DDP iteration's: compiled needs code generation, else numpy
    nlp: NLPOptions
    nlp_codegen: bool      # JIT-compile the NLP's functions
    nlp_warm_start: str | None
    codegen: CodegenOptions
    search: SearchSettings
    simulate: SimulateSettings
    compare_tolerances: dict
    output: OutputSettings
    refine: RefineOptions  # eyehand-solve's refinement of the search's plans in the step (search/refine.py)

    @property
    def horizon_s(self) -> float:
        return self.N * self.tau

    def ddp_for(self, method: str) -> DDPOptions:
        """The DDP options with another method (ddp | ilqr)."""
        return replace(self.ddp, method=method)

    def changed_numbers(self) -> list[str]:
        """Dotted keys whose numbers differ from the packaged defaults (the suspects of a rollout
        that is not finite)."""
        return config_mod.changed_keys(self.config)

    def key(self) -> str:
        """A text that identifies the settings (its config), for what is built once per worker."""
        return json.dumps(self.config, sort_keys=True, default=str)

    def with_output_dir(self, out_dir: Path) -> RunSettings:
        """These settings with output.dir set (also in the config written as config.yaml)."""
        cfg = {**self.config, "output": {**self.config["output"], "dir": str(out_dir)}}
        return replace(self, config=cfg, output=replace(self.output, dir=str(out_dir)))

    def on_one_worker(self) -> RunSettings:
        """These settings for a job on a dask worker: its search and trials in one local process."""
        one = Execution("local", 1, self.search.execution.scheduler)
        cfg = {**self.config, "search": {**self.config["search"], "executor": "local", "workers": 1},
               "simulate": {**self.config["simulate"], "executor": "local", "workers": 1}}
        return replace(self, config=cfg, search=replace(self.search, execution=one),
                       simulate=replace(self.simulate, execution=replace(one, scheduler=self.simulate.execution.scheduler)))

    def with_horizon(self, tau: float, N: int) -> RunSettings:
        """These settings at another step and number of steps (a refinement level's problem)."""
        cfg = {**self.config, "horizon": {**self.config["horizon"], "tau": tau, "N": N}}
        return replace(self, config=cfg, params=replace(self.params, tau=tau), tau=tau, N=N)

    def as_refined(self, tau: float, N: int) -> RunSettings:
        """These settings as the problem a plan refined to (tau, N) solves: that step, no further
        refinement (refine_levels 0), no search.init (its controls are at the search's step), the
        replanning period (simulate.replan_every, in steps) kept in seconds; the config.yaml of a
        refined run, so that its directory agrees with its solution.npz."""
        fine = self.with_horizon(tau, N)
        replan_every = self.simulate.replan_every * max(1, round(self.tau / tau))  # the same period in seconds
        cfg = {**fine.config, "horizon": {**fine.config["horizon"], "refine_levels": 0},
               "search": {**fine.config["search"], "init": None},
               "simulate": {**fine.config["simulate"], "replan_every": replan_every}}
        return replace(fine, config=cfg, refine=replace(self.refine, max_levels=0),
                       search=replace(self.search, init_controls=None),
                       simulate=replace(self.simulate, replan_every=replan_every))

    def with_belief(self, belief: str) -> RunSettings:
        """These settings in another belief representation (the surrogate search's stand-in)."""
        return replace(self, config={**self.config, "belief": belief}, belief=belief)


def _execution(section: dict) -> Execution:
    dask = section["executor"] == "dask"
    return Execution(section["executor"], section["workers"], scheduler_address() if dask else None)


def world_setting(cfg: dict) -> dict:
    """The `world` section as the trial engine takes it (a fixed scene as target and 4 obstacles)."""
    world = cfg["world"]
    fixed = world["scene"]
    if fixed is not None:
        fixed = {"target": fixed["target"], "obstacles": fixed["gates"]["left"] + fixed["gates"]["right"]}
    return {"model": world["model"], "prior_scale": world["prior_scale"], "scene": fixed, "drift": world["drift"]}


def run_settings(cfg: dict) -> RunSettings:
    """The typed settings of a resolved config (config.load_config), read once."""
    sv, sc, sim, hz = cfg["solver"], cfg["search"], cfg["simulate"], cfg["horizon"]
    init = read_init_controls(sc["init"], cfg["horizon"]["N"]) if sc["init"] else None
    method = sv["name"] if sv["name"] in METHODS else "ddp"
    return RunSettings(
        config=cfg, params=model_parameters(cfg), scene=scene(cfg), N=cfg["horizon"]["N"],
        tau=cfg["horizon"]["tau"], belief=cfg["belief"], seed=cfg["seed"],
        obstacle_size=cfg["scene"]["obstacle_size"], solver=sv["name"], verbose=sv["verbose"],
        ddp=ddp_options(cfg, method), backend=sv["backend"] if cfg["codegen"]["enabled"] else "numpy",
        nlp=nlp_options(cfg), nlp_codegen=cfg["nlp"]["codegen"], nlp_warm_start=cfg["nlp"]["warm_start"],
        codegen=codegen_options(cfg),
        search=SearchSettings(sc["enabled"], search_options(cfg), init, sc["surrogate"], _execution(sc)),
        simulate=SimulateSettings(sim["trials"], sim["policy"], sim["replan_every"], _execution(sim),
                                  world_setting(cfg)),
        compare_tolerances=dict(cfg["compare"]),
        output=OutputSettings(cfg["output"]["dir"], cfg["output"]["figures"], tuple(cfg["output"]["formats"]),
                              cfg["output"]["animate"], cfg["output"]["animation_format"]),
        refine=RefineOptions(hz["refine_levels"], hz["refine_lead_tol_s"], hz["refine_cost_tol"],
                             hz["refine_carry_within"]))


def simulate_record(s: RunSettings, from_dir: Path | None) -> dict:
    """simulation.json's `settings`: what the trials ran with."""
    sim = s.simulate
    return {"trials": sim.trials, "policy": sim.policy, "replan_every": sim.replan_every,
            "seed": s.seed, "world": s.config["world"], "workers": resolve_workers(sim.execution.workers, log=lambda m: None),
            "executor": sim.execution.executor, "scheduler": sim.execution.scheduler,
            "N": s.N, "tau": s.tau, "belief": s.belief,
            "obstacle_size": s.obstacle_size, "from": None if from_dir is None else str(from_dir)}


# ------------------------------------------------------------------------------------------------
# What a workflow needs of a config beyond its validity, checked before anything is built
# ------------------------------------------------------------------------------------------------
# A --from run must have been solved for the same problem: these sections must agree.
SAME_PROBLEM_SECTIONS = ("horizon", "belief", "model", "cost", "scene", "prior")


def configured_output_dir(cfg: dict) -> str | None:
    """The config's output.dir (None: a fresh runs/ directory is chosen, runs.output_dir)."""
    return cfg["output"]["dir"]


def check_compare_config(cfg: dict):
    """eyehand-compare starts the NLP solvers from DDP's guess and solution: a warm start is refused."""
    if cfg["nlp"]["warm_start"]:
        raise ConfigError(
            "nlp.warm_start: expected null for eyehand-compare (it starts the NLP solvers from the DDP "
            "solution and from DDP's initial guess); the warm start is for eyehand-solve --solver ipopt|fatrop")


def as_compare_config(cfg: dict) -> dict:
    """The config eyehand-compare solves (and writes): DDP is its solver."""
    return {**cfg, "solver": {**cfg["solver"], "name": "ddp"}}


def check_simulate_config(cfg: dict):
    """What eyehand-simulate needs beyond a valid config: the feedback and replan policies use
    DDP's gains, which the NLP solvers do not give."""
    policy = cfg["simulate"]["policy"]
    if policy != "open_loop" and cfg["solver"]["name"] not in METHODS:
        raise ConfigError(f"simulate.policy: {policy} needs DDP's feedback gains; solver.name "
                          f"{cfg['solver']['name']} gives none (use policy open_loop, or solver ddp | ilqr)")
    world = cfg["world"]
    if (world["model"] == "scene") != (world["scene"] is not None):
        raise ConfigError(f"world.scene: expected a scene exactly when world.model is scene (world.model "
                          f"{world['model']}, world.scene {'set' if world['scene'] is not None else 'null'})")


def problem_differences(cfg: dict, theirs: dict) -> list[str]:
    """The dotted keys of the problem's sections (SAME_PROBLEM_SECTIONS) where two configs differ;
    the refinement's keys (horizon.refine_*: how eyehand-solve refines a plan) are not the problem's."""
    return [k for sec in SAME_PROBLEM_SECTIONS for k in config_mod.differing_keys({sec: cfg[sec]}, {sec: theirs[sec]})
            if not k.startswith("horizon.refine_")]
