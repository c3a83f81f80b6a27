"""The search's rules with a stub local solver (no optimisation, milliseconds): which start wins,
and that the starts are solved once each, the same on one worker as on two."""
import copy
from dataclasses import replace

import numpy as np
import pytest

from eyehand_casadi.pipeline.settings import model_parameters, scene, search_options
from eyehand_casadi.problem import build_problem
from eyehand_casadi.search import THROUGH, Search, Start, StartRunner, best_index, build_starts
from eyehand_casadi.solvers.result import SolverResult


def _start(i):
    U0 = np.zeros((4, 6))
    U0[0, 0] = i  # the stub reads the start's index back from its guess
    return Start(f"s{i}", ((0.1 * (i + 1), "target"),), THROUGH, "schedule", U0)


class StubSolver:
    """Returns a prescribed (cost, status) per start, keyed by U0[0, 0]; counts its calls."""

    def __init__(self, outcomes):
        self.outcomes, self.calls = outcomes, []

    def __call__(self, U0):
        i = int(U0[0, 0])
        self.calls.append(i)
        cost, status = self.outcomes[i]
        return SolverResult(solver="stub", X=np.zeros((U0.shape[0] + 1, 1)), U=np.array(U0), cost=cost,
                            status=status, iterations=i + 1, wall_time_s=0.0)


def _search(outcomes, workers=1):
    stub = StubSolver(outcomes)
    with StartRunner(stub, workers) as runner:
        results = runner.solve_all([_start(i) for i in range(len(outcomes))])
    return best_index(results), results, stub


def test_a_converged_start_beats_a_cheaper_unconverged_one():
    best, _, _ = _search([(1.0, "max_iterations"), (2.0, "converged"), (1.5, "line_search_failed"),
                          (3.0, "converged")])
    assert best == 1
    best, _, _ = _search([(0.5, "regularization_limit"), (0.9, "Solve_Succeeded")])
    assert best == 1  # an NLP's success status counts as converged too


def test_among_converged_starts_the_cheapest_wins():
    best, results, _ = _search([(3.0, "converged"), (2.0, "converged"), (2.5, "converged")])
    assert best == 1 and [r.cost for r in results] == [3.0, 2.0, 2.5]


def test_without_a_converged_start_the_cheapest_wins():
    best, _, _ = _search([(3.0, "max_iterations"), (2.0, "line_search_failed"), (2.5, "max_iterations")])
    assert best == 1


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_a_non_finite_cost_never_wins(bad):
    best, _, _ = _search([(bad, "converged"), (5.0, "max_iterations"), (7.0, "max_iterations")])
    assert best == 1
    best, _, _ = _search([(bad, "converged"), (bad, "max_iterations"), (4.0, "converged"), (1.0, "max_iterations")])
    assert best == 2


def test_every_start_is_solved_once_and_results_stay_in_start_order():
    outcomes = [(float(c), "converged") for c in (5, 3, 4, 1, 2)]
    best, results, stub = _search(outcomes)
    assert sorted(stub.calls) == list(range(5))
    assert [r.cost for r in results] == [5.0, 3.0, 4.0, 1.0, 2.0] and best == 3


def test_one_worker_equals_two():
    outcomes = [(float(c), s) for c, s in ((5, "converged"), (3, "max_iterations"), (4, "converged"),
                                          (1, "max_iterations"), (4.5, "converged"), (2, "line_search_failed"))]
    one = _search(outcomes, workers=1)
    two = _search(outcomes, workers=2)
    assert one[0] == two[0] == 2
    assert [(r.cost, r.status, r.iterations) for r in one[1]] == [(r.cost, r.status, r.iterations) for r in two[1]]
    for a, b in zip(one[1], two[1]):
        assert np.array_equal(a.U, b.U)


@pytest.fixture(scope="module")
def problem(default_cfg):
    cfg = copy.deepcopy(default_cfg)
    return build_problem(model_parameters(cfg), scene(cfg), cfg["horizon"]["N"], "isotropic")  # the 3 s trial


def test_duplicate_starts_are_solved_once(default_cfg, problem):
    # the same order twice (once by name, once by role) and a repeated lead time: duplicate schedules
    sc = replace(search_options(default_cfg), orders=(("first_gate", "second_gate", "target"),
                                                      ("right_gate", "left_gate", "target")),
                 lead_times_s=(1.0, 1.0, 0.7), target_delays_s=(0.0,))
    starts = build_starts(problem, sc)
    keys = [s.key for s in starts]
    assert len(keys) == len(set(keys)) == 3  # plain + two lead times
    calls = []

    def solve(U0):
        calls.append(U0.copy())
        return SolverResult(solver="stub", X=np.zeros((U0.shape[0] + 1, 1)), U=U0, cost=float(np.abs(U0).sum()),
                            status="converged", iterations=1, wall_time_s=0.0)

    with StartRunner(solve, 1) as runner:
        search = Search(problem, sc, runner, echo=lambda m: None)
        search.solve(starts)
        search.solve(starts)  # a later stage offering the same starts again solves nothing
    assert len(calls) == len(starts) == len(search.results)
    assert all(not np.array_equal(a, b) for i, a in enumerate(calls) for b in calls[i + 1:])


def _square(x):
    return x * x


def test_local_executor_workers_each_end_on_their_own_sentinel():
    """close() gives every worker a sentinel before it looks at any: none is left waiting, to be
    terminated (exit code -SIGTERM) after the join's timeout.  The race of the old close (a sentinel
    per worker found alive, in turn) is made certain here by a slow is_alive: the first sentinel
    is taken by the idle worker holding the queue's read lock, which exits before its own check,
    so the other got none (a 5 s stall in 2 of 6 default solves)."""
    import time as _time

    from eyehand_casadi.executors import LocalExecutor

    codes = []
    for _ in range(5):  # which worker holds the read lock varies: each round catches the old race half the time
        ex = LocalExecutor(2)
        assert ex.map(_square, [1, 2, 3, 4, 5]) == [1, 4, 9, 16, 25]
        procs = list(ex._procs)
        for p in procs:
            fast = p.is_alive
            p.is_alive = lambda fast=fast: (_time.sleep(0.3), fast())[1]
        ex.close()
        codes += [p.exitcode for p in procs]
    assert codes == [0] * 10


def _pid_and_square(x):
    import os

    return os.getpid(), x * x


def test_a_spawned_local_executor_runs_a_pickled_function_in_other_processes():
    """start_method spawn (the fit's evaluations: no fork after polars' threads): fresh worker
    processes, results in the order of the items, the function pickled to them."""
    import os

    from eyehand_casadi.executors import LocalExecutor, available_cores

    if available_cores() < 2:
        pytest.skip("one core: LocalExecutor runs in this process")
    with LocalExecutor(2, log=lambda m: None, start_method="spawn") as ex:
        out = ex.map(_pid_and_square, range(6))
        assert [sq for _, sq in out] == [x * x for x in range(6)]
        assert os.getpid() not in {pid for pid, _ in out}
        assert ex.map(_pid_and_square, [3]) == [(os.getpid(), 9)]  # one item: in this process
