"""Closed-loop trials: true worlds, real observations, the EKF and a policy (issue 10).

Sits above the solvers and the search, below the pipeline: `worlds` (true worlds and their random
streams), `engine` (the trial loop in generated code and the policies: `plans`, `segments`, `replan`), `reference` (the same loop
in plain numpy, the oracle), `outcomes` (what the trials achieved: per-trial outcomes, aggregates,
the paired comparison of two planners).
"""
from __future__ import annotations

from ..choices import POLICIES
from .engine import reference_trials, simulate_trials
from .plans import NEES_DOF, TrialBatch, TrialPlan, as_plan, mean_plan, nees_band
from .replan import default_solver_factory, horizon_problem
from .worlds import TrialWorlds, prior_covariance, sample_worlds, zero_noise_worlds

__all__ = [
    "NEES_DOF", "POLICIES", "TrialBatch", "TrialPlan", "TrialWorlds", "as_plan", "default_solver_factory",
    "horizon_problem", "mean_plan", "nees_band", "prior_covariance", "reference_trials", "sample_worlds", "simulate_trials",
    "zero_noise_worlds",
]
