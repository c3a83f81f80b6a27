"""The outer search that finds the task's optimum among the local minima of the belief problem.

Local solvers keep the qualitative shape of their initial guess (docs/model.md): from a still gaze the
eye never moves, a saccade stays near the time the guess put it, a hand that starts around a gate
stays around it.  So the search works in three stages, each solving many starts with a local
solver on all cores, and keeps the cheapest converged plan:

1. schedules: the plain still-gaze start, and one start per gaze order x lead time x target
   delay, hands through their gates (plus `search.init`, a start read from a file);
2. routes: the best schedule with the other hand routes of `search.routes` (straight to the
   target, around a gate on either side), so that a plan whose hands go around competes;
3. timing: the jump times of the best `search.refine_plans` plans are decision variables of a
   pattern search (each evaluation a local solve warm-started from the plan's hands, with the
   gaze moved to the new times) at the steps `search.refine_steps_s`, so that the reported
   timing is the best one found, not the one a guess put there.

Every plan evaluated is kept, so that what lies within 1% of the best can be reported.

For the full belief, whose local solves cost ~100 times more, `run_surrogate_search` runs the three
stages on a cheap stand-in (the marginal problem: the correlations dropped) and re-solves its best
plans, one per order and routes, on the full problem (`search.surrogate`).
"""
from __future__ import annotations

from .stages import Search, StartRunner, best_index, distinct_best, rank_key, run_search, run_surrogate_search
from ..guesses import ORDER_TOKENS
from .starts import (THROUGH, SearchOptions, SearchResult, Start, build_starts, gate_crossing_times,
                     given_start, make_start, random_starts, route_starts, schedule_name, starts_summary, unique_starts)

__all__ = ["ORDER_TOKENS", "Start", "SearchResult", "build_starts", "route_starts", "run_search",
           "starts_summary", "given_start", "random_starts", "StartRunner", "Search", "SearchOptions", "THROUGH", "best_index", "distinct_best", "gate_crossing_times",
           "make_start", "rank_key", "run_surrogate_search", "schedule_name", "unique_starts"]
