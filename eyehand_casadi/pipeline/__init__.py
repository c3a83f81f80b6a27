"""The workflows: config -> typed settings -> model -> generated code -> solve -> analysis -> files.

The top of the library: the only part that knows configs, the eye-hand problem, the solvers, the
analysis and the run directory together.  Its rooms:

- settings: the typed border (the config mapping read once into RunSettings);
- context: what every workflow opens with (settings, output directory, echo, warnings);
- build: the problem and its solver objects, built once (and their dask-worker twins);
- plan: solving a plan, through the search when enabled, and solution.npz's arrays;
- solve, compare, simulate (with trials): one module per workflow.
"""
from __future__ import annotations

from .build import BuiltPerWorker, WorkerSolve, build, check_initial_rollout, ddp_solver, local_solver, nlp_solver
from .compare import run_compare
from .context import RunContext, open_run, print_once
from .plan import NEAR_OPTIMAL, SURROGATE_BELIEF, Plan, gaze_travel, near_optimal, search_plans, solution_arrays, solve_plan
from .settings import (RunSettings, check_compare_config, check_simulate_config, codegen_options, ddp_options, model_parameters, nlp_options, run_settings, scene,
                       search_options, world_setting)
from .simulate import PLAN_FILES, SimulateOutput, check_from_dir, plan_policies, run_simulate
from .solve import RunOutput, run_solve, summarise
from .trials import PLANNERS, PlannedPolicy, WorkerTrials, run_trials, trials_arrays, trials_executor

__all__ = ["BuiltPerWorker", "NEAR_OPTIMAL", "PLANNERS", "PLAN_FILES", "Plan", "PlannedPolicy", "RunContext",
           "RunOutput", "RunSettings", "SURROGATE_BELIEF", "SimulateOutput", "WorkerSolve", "WorkerTrials", "build",
           "check_compare_config", "check_from_dir", "check_initial_rollout", "check_simulate_config",
           "codegen_options", "ddp_options", "ddp_solver", "gaze_travel", "local_solver", "model_parameters",
           "near_optimal", "nlp_options", "nlp_solver", "open_run", "plan_policies", "print_once", "run_compare",
           "run_settings", "run_simulate", "run_solve", "run_trials", "scene", "search_options", "search_plans",
           "solution_arrays", "solve_plan", "summarise", "trials_arrays", "trials_executor", "world_setting"]
