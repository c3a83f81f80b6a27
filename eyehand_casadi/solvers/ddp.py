"""Differential dynamic programming (DDP) and iLQR for an `OptimalControlProblem`.

Nothing here knows about eyes and hands: the solver sees only the numpy methods and the CasADi
functions of `eyehand_casadi.ocp.OptimalControlProblem`.

`DDPSolver(problem, options, backend, codegen)` is built once per problem (it owns its engine:
the compiled iteration and its buffers, or the numpy reference) and `solve(U0, X0, callbacks)`
runs the loop of named steps (Tassa's iLQG, crocoddyl's solver split):

* `regularized_backward`: the backward sweep (`common.backward_pass`, or its compiled twin),
  repeated with a larger lambda until the regularised Quu is positive definite (a failed
  factorisation is reported, never raised);
* `stopping_test`: the expected decrease and the normalised feed-forward size, at small lambda;
* `line_search`: closed-loop rollouts u_k = U_k + alpha k_k + K_k (x_k - X_k) over the alphas,
  accepted on the ratio of actual to expected decrease;
* `certificate`: an unregularised backward pass about the final trajectory, which gives the
  costates V_x(x_k), the gains, and whether the point is a certified strict local minimum;

with the two-level lambda schedule as a `LambdaSchedule`.  Output goes through callbacks
(`callbacks.IterationTable`, `callbacks.IterationLog`); the options hold numerics only.  The
loop itself is in `ddp_loop`, the forward pass in `rollout`, the compiled engine in `ddp_compiled`.

Methods.  ``"ddp"`` is full second-order DDP: h_* in `common` are the Hessian blocks of
V'_x^T f(x, u) + l(x, u), with V'_x from the SAME backward sweep (exact DDP).  Because of that
dependence the h_* cannot be evaluated in one batched call before the sweep; the numpy engine
evaluates them stage by stage inside it, with `problem.functions["lagrangian_hessian"]` through
CasADi's zero-copy `Function.buffer()` (`common.LagrangianHessian`): a few microseconds per
stage, measured cheaper than one batched `lagrangian_hessians` call, whose cost is mostly the
DM -> numpy conversion (nx = 24, nu = 6, N = 150: ~0.5 ms for the N buffered calls, ~5-8 ms
batched, ~14-20 ms for N ordinary calls).  ``"ilqr"`` is the Gauss-Newton variant: l_xx, l_uu,
l_ux in place of h_*.

Backends.  ``"numpy"`` is the readable reference: numpy per stage, the derivatives from the
batched functions of the problem.  ``"compiled"`` (the default) runs the same iteration -- the
same lambda schedule, line search, tests and result -- with the linearisation, the backward
sweep and the rollouts in generated C (`ddp_compiled`), ~10x faster per iteration than the
reference (README, Benchmarks); it is tested to give the same iterates (1e-10).  It needs the
problem's f, l, lf in SX form and a C compiler, and falls back to the numpy engine otherwise
(`DDPSolver.backend` and info["backend"] say which runs).
"""
from __future__ import annotations

import time
from typing import Iterable

import numpy as np

from ..choices import BACKENDS, METHODS, REGULARIZATIONS  # noqa: F401  (re-exported for the DDP's users)
from ..codegen import CodegenOptions
from .callbacks import Callback
from .common import (  # noqa: F401  (re-exported: the names users of the DDP solver need)
    STATUSES,
    BackwardPass,
    DDPOptions,
    LagrangianHessian,
    backward_pass,
    feedforward_norm,
)
from .ddp_compiled import build_compiled_iteration
from .ddp_loop import _Run
from .result import SolverResult
from .rollout import ClosedLoopRollout, forward_pass


class _NumpyEngine:
    """The reference iteration: batched derivative calls, `backward_pass`, `ClosedLoopRollout`."""

    name = "numpy"

    def __init__(self, problem, opts: DDPOptions):
        self.problem, self.opts = problem, opts
        self.rollout_fn = ClosedLoopRollout(problem)
        self.hess_eval = (LagrangianHessian(problem.functions["lagrangian_hessian"], problem.nx, problem.nu)
                          if opts.method == "ddp" else None)
        self.derivs = self.X = self.U = None
        self.timings = {"lagrangian_hessians": 0.0}

    def linearize(self, X, U):
        pr = self.problem
        d = pr.stage_derivatives(X, U)
        term = pr.terminal_derivatives(X[-1])
        d["lf_x"], d["lf_xx"] = term["lf_x"], term["lf_xx"]
        self.derivs, self.X, self.U = d, X, U
        return d["f"]

    def _hessian_callback(self):
        if self.hess_eval is None:
            return None
        X, U, ev, timings = self.X, self.U, self.hess_eval, self.timings

        def cb(i, lam):
            t0 = time.perf_counter()
            out = ev(X[i], U[i], lam)
            timings["lagrangian_hessians"] += time.perf_counter() - t0
            return out

        return cb

    def backward(self, mu, **kw):
        d = self.derivs
        return backward_pass(d, d["lf_x"], d["lf_xx"], mu, self.opts.method, self.opts.regularization,
                             self._hessian_callback(), **kw)

    def rollout(self, X, U, k, K, alpha):
        return forward_pass(self.problem, X, U, k, K, alpha, self.rollout_fn)


class _CompiledEngine:
    """The same three operations through `ddp_compiled.CompiledIteration` (C kernels and loops)."""

    name = "compiled"

    def __init__(self, compiled):
        self.compiled = compiled
        self.timings = {"lagrangian_hessians": 0.0}  # the compiled sweep contracts h itself

    def linearize(self, X, U):
        return self.compiled.linearize(X, U)

    def backward(self, mu, **kw):
        return self.compiled.backward(mu, **kw)

    def rollout(self, X, U, k, K, alpha):
        return self.compiled.rollout(X, U, k, K, alpha)


class DDPSolver:
    """DDP / iLQR for one problem, built once, solved many times.

    problem: an OptimalControlProblem; options: DDPOptions (numerics);
    backend: "compiled" (the iteration in generated C, built or loaded here with `codegen`'s
        compiler, flags and cache; the numpy engine when the problem has no SX form, no compiler
        works or codegen.enabled is False) or "numpy" (the reference);
    log: where build messages go (default: stderr).
    The solver holds its engine (compiled kernels and their buffers), so it is not thread-safe; the
    search forks workers that each use their inherited copy.
    """

    def __init__(self, problem, options: DDPOptions | None = None, backend: str = "compiled",
                 codegen: CodegenOptions = CodegenOptions(), log=None):
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        self.problem = problem
        self.options = options if options is not None else DDPOptions()
        t0 = time.perf_counter()
        self.engine = None
        if backend == "compiled" and codegen.enabled:
            compiled = build_compiled_iteration(problem, self.options.method, self.options.regularization,
                                                codegen, log)
            if compiled is not None:
                self.engine = _CompiledEngine(compiled)
        if self.engine is None:
            self.engine = _NumpyEngine(problem, self.options)
        self.build_time_s = time.perf_counter() - t0

    @property
    def backend(self) -> str:
        """The engine that runs: "compiled" or "numpy"."""
        return self.engine.name

    @property
    def build_info(self) -> dict:
        """How the compiled iteration was obtained (`ddp_compiled.build_compiled_iteration`); {} for numpy."""
        return dict(self.engine.compiled.build_info) if self.engine.name == "compiled" else {}

    def solve(self, U0: np.ndarray | None = None, X0: np.ndarray | None = None,
              callbacks: Iterable[Callback] = ()) -> SolverResult:
        """Solve from controls U0 (N, nu) (default zeros), rolled out from problem.x0; or from a
        whole trajectory X0 (N+1, nx) with U0.

        With X0 the first backward pass is taken about (X0, U0) and the first forward pass tracks
        X0 with the feedback gains, u = U0 + alpha k + K (x - X0), from problem.x0.  If X0 is a
        rollout of U0 (defects below feasibility_tol) the first step is accepted like any other.
        Otherwise the cost of the infeasible (X0, U0) is no reference for a decrease test, so the
        first step is accepted at the first (largest) alpha whose closed-loop rollout is finite;
        if none is, lambda is raised and the backward pass repeated, as after any failed line
        search.  The stopping tests are not applied to an infeasible X0.  This is plain DDP, not
        FDDP: the defects of X0 are not part of the quadratic model, so the first step is a
        tracking step about X0 and an LQ problem from an infeasible X0 takes two iterations.
        cost_history[0] is the cost of the initial guess (for X0: sum l + lf along (X0, U0)).

        An initial U0 whose rollout is not finite raises ValueError; everything after that ends
        with one of STATUSES: "converged" (a stopping test passed and the certificate holds),
        "not_certified" (a stopping test passed but the unregularised Quu is not positive definite
        at some stage: not a certified local minimum), "max_iterations", "max_wall_time", "regularization_limit",
        "line_search_failed".

        Returns a SolverResult with costates[k] = V_x(x_k) (k = 0..N) from an unregularised
        backward pass about the final trajectory, and info: "gains" K (N, nu, nx) and
        "feedforward" k (N, nu) of that pass (of the last regularised pass about the final
        trajectory if the unregularised Quu is not positive definite; None if there is none);
        the certificate: "certificate_ok" (every unregularised Quu_k positive definite and all
        finite), "certificate_min_eig_quu" (smallest eigenvalue of the unregularised Quu over the
        stages, -inf if some Quu is not finite), "certificate_margin" and
        "certificate_margin_stage" (`certificate_margin`: that eigenvalue relative to l_uu, the
        size of the margin; None when l_uu is not positive definite); for ilqr these are of the
        Gauss-Newton Hessian; "log" (one JSON-friendly dict per iteration, see `callbacks`; when
        the solve ends with "regularization_limit" a last entry with "event":
        "regularization_limit" records the failed attempt, which is not counted in
        `iterations`), "timings" (seconds: derivatives (the linearisations),
        lagrangian_hessians (the per-stage h calls of the numpy ddp path, inside backward_pass
        and certificate; 0 for the compiled backend), backward_pass, forward_pass (all
        line-search rollouts), certificate, setup, other, total, per_iteration = (total - setup)
        / iterations; build: 0, the solver was built before), "build_time_s" (building this
        solver), "lambda_final", "method", "backend", "regularization", "initial_defect",
        "message".

        `iterations` counts the line searches (steps tried); the backward pass that finds an
        iterate converged is not an iteration, so an LQ problem reports 1 iteration.
        callbacks: told of the start, every iteration and the result (`callbacks.Callback`).
        """
        return _Run(self, tuple(callbacks)).run(U0, X0)


def solve_ddp(problem, U0: np.ndarray | None = None, X0: np.ndarray | None = None,
              options: DDPOptions | None = None, backend: str = "compiled",
              codegen: CodegenOptions = CodegenOptions(), callbacks: Iterable[Callback] = ()) -> SolverResult:
    """One solve: `DDPSolver(problem, options, backend, codegen).solve(U0, X0, callbacks)` (builds
    the solver every call; hold a DDPSolver to reuse it)."""
    return DDPSolver(problem, options, backend, codegen).solve(U0, X0, callbacks)


