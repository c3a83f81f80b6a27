"""The Levenberg-Marquardt schedule of DDP and iLQR, on both engines (compiled and numpy).

Whenever a line search finds no acceptable step, or a factorisation of the regularised Q_uu
fails, the next attempt must use a strictly larger lambda: otherwise the solver repeats the same
failed attempt until it gives up (or forever).
"""
import casadi as ca
import numpy as np
import pytest

from eyehand_casadi.ocp import OptimalControlProblem
from eyehand_casadi.solvers.callbacks import Callback
from eyehand_casadi.solvers.ddp import DDPOptions, solve_ddp

from problems import nonconvex_problem

ENGINES = [(m, r, b) for m in ("ddp", "ilqr") for r in ("quu", "vxx") for b in ("compiled", "numpy")]
IDS = [f"{m}-{r}-{b}" for m, r, b in ENGINES]


def wall_problem():
    """Stage cost (u - 1)^2 + exp(20 (u - 0.6)): convex, but the Newton step from u = 0 lands on
    the exponential wall (u ~ 1), so with full steps only the line search fails until lambda has
    shortened the step below ~0.6."""
    x = ca.SX.sym("x", 1)
    u = ca.SX.sym("u", 1)
    f = ca.Function("f", [x, u], [x + 0.1 * u])
    l = ca.Function("l", [x, u], [(u[0] - 1) ** 2 + ca.exp(20 * (u[0] - 0.6)) + 0.01 * x[0] ** 2])
    lf = ca.Function("lf", [x], [0.01 * x[0] ** 2])
    return OptimalControlProblem(f, l, lf, np.array([0.0]), 3)


class _FactorisationWatch(Callback):
    """Records the lambda of every failed factorisation (the solver's `detail` messages), and stops
    a solve that keeps failing (a schedule that never raises lambda would loop forever)."""

    def __init__(self, limit=200):
        self.failed, self.limit = [], limit

    def detail(self, text):
        if "backward pass failed" in text:
            self.failed.append(float(text.rsplit("lambda", 1)[1]))
            if len(self.failed) > self.limit:
                raise AssertionError(f"{self.limit} failed factorisations: lambda stuck at {self.failed[-1]}")


def _solve(prob, method, regularization, backend, watch=None, **kw):
    """solve_ddp watched by a _FactorisationWatch (so that a schedule stuck at one lambda fails the
    test instead of hanging it), checking that the asked engine ran."""
    watch = watch or _FactorisationWatch()
    res = solve_ddp(prob, None, None, DDPOptions(method=method, regularization=regularization, **kw),
                    backend=backend, callbacks=(watch,))
    assert res.info["backend"] == backend
    return res


@pytest.mark.parametrize("method, regularization, backend", ENGINES, ids=IDS)
def test_lambda_rises_after_every_failed_line_search(method, regularization, backend):
    res = _solve(wall_problem(), method, regularization, backend, alphas=(1.0,))
    log = res.info["log"]
    failed = [i for i, e in enumerate(log) if not e["accepted"]]
    assert len(failed) >= 3, "the test problem must make line searches fail"
    for i in failed:
        assert log[i + 1]["lambda"] > log[i]["lambda"], (i, log[i]["lambda"], log[i + 1]["lambda"])
    assert res.status == "converged"  # and the raised lambda let a step through


@pytest.mark.parametrize("method, regularization, backend", ENGINES, ids=IDS)
def test_lambda_rises_at_a_saddle_until_the_solver_gives_up(method, regularization, backend):
    res = _solve(nonconvex_problem(0.0), method, regularization, backend, max_line_search_failures=6)
    lams = [e["lambda"] for e in res.info["log"]]
    assert res.status == "line_search_failed" and len(lams) >= 3
    assert all(b > a for a, b in zip(lams, lams[1:])), lams
    assert res.info["lambda_final"] > lams[-1]


@pytest.mark.parametrize("method, regularization, backend", ENGINES, ids=IDS)
def test_lambda_rises_after_every_failed_factorisation(method, regularization, backend):
    watch = _FactorisationWatch()
    res = _solve(nonconvex_problem(0.5), method, regularization, backend, watch)
    assert len(watch.failed) >= 2, "the test problem must make factorisations fail"
    # the failures of each iteration, then the lambda that factorised (the one in the log)
    pos = 0
    for entry in res.info["log"]:
        run = watch.failed[pos:pos + entry["n_backward"] - 1]
        pos += entry["n_backward"] - 1
        tried = run + [entry["lambda"]]
        assert all(b > a for a, b in zip(tried, tried[1:])), (entry["iter"], tried)
    assert pos == len(watch.failed)
    assert res.info["log"][0]["n_backward"] > 2
    assert res.status == "converged"
