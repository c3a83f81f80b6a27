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
(`callbacks.IterationTable`, `callbacks.IterationLog`); the options hold numerics only.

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

import math
import time
from typing import Iterable

import casadi as ca
import numpy as np

from ..choices import BACKENDS, METHODS, REGULARIZATIONS  # noqa: F401  (re-exported for the DDP's users)
from ..codegen import CodegenOptions
from .callbacks import Callback, IterationLog
from .common import (  # noqa: F401  (re-exported: the names users of the DDP solver need)
    STATUSES,
    BackwardPass,
    DDPOptions,
    LagrangianHessian,
    backward_pass,
    feedforward_norm,
)
from .ddp_compiled import build_compiled_iteration
from .result import SolverResult


# ------------------------------------------------------------------------------------------------
# Forward pass
# ------------------------------------------------------------------------------------------------
def closed_loop_rollout(problem) -> ca.Function:
    """CasADi function (x0, Uff (nu,N), K (nu*nx,N), Xref (nx,N)) -> (X (nx,N), U (nu,N), L (1,N), lf).

    Stage k: u_k = Uff_k + K_k (x_k - Xref_k), x_{k+1} = f(x_k, u_k); K_k is stored column-major
    (CasADi's reshape), X holds x_1..x_N.  Built from problem.functions["f"], ["l"], ["lf"] only
    (so it works for compiled replacements as well); one `mapaccum` call per forward pass.
    """
    fns = problem.functions
    f, l, lf = fns["f"], fns["l"], fns["lf"]
    nx, nu, N = problem.nx, problem.nu, problem.N
    x = ca.MX.sym("x", nx)
    uff = ca.MX.sym("uff", nu)
    Kc = ca.MX.sym("K", nu * nx)
    xref = ca.MX.sym("xref", nx)
    u = uff + ca.mtimes(ca.reshape(Kc, nu, nx), x - xref)
    step = ca.Function("closed_loop_step", [x, uff, Kc, xref], [f(x, u), u, l(x, u)])
    try:
        step = step.expand()  # SX is faster when f and l are SX functions
    except Exception:
        pass
    acc = step.mapaccum("closed_loop_acc", N)
    x0 = ca.MX.sym("x0", nx)
    Uff = ca.MX.sym("Uff", nu, N)
    Ks = ca.MX.sym("Ks", nu * nx, N)
    Xref = ca.MX.sym("Xref", nx, N)
    Xn, Un, L = acc(x0, Uff, Ks, Xref)
    return ca.Function("closed_loop_rollout", [x0, Uff, Ks, Xref], [Xn, Un, L, lf(Xn[:, -1])],
                       ["x0", "Uff", "K", "Xref"], ["X", "U", "L", "lf"])


class ClosedLoopRollout:
    """Evaluator of `closed_loop_rollout(problem)` on stage-first numpy arrays.

    Uses CasADi's zero-copy `Function.buffer()` (the DM <-> numpy conversions of an ordinary call
    cost more than the rollout itself at N ~ 150); falls back to an ordinary call.  The column-major
    CasADi matrices (rows, N) share memory with C-contiguous stage-first arrays (N, rows), so the
    inputs are written and the outputs read without reshuffling.
    """

    def __init__(self, problem, fun: ca.Function | None = None):
        self.problem = problem
        self.fun = closed_loop_rollout(problem) if fun is None else fun
        N, nx, nu = problem.N, problem.nx, problem.nu
        self._x0 = np.zeros(nx)
        self._uff = np.zeros((N, nu))
        self._Kt = np.zeros((N, nx, nu))  # K_k^T row-major = K_k column-major
        self._xref = np.zeros((N, nx))
        self._X = np.zeros((N, nx))
        self._U = np.zeros((N, nu))
        self._L = np.zeros(N)
        self._lf = np.zeros(1)
        self._buf = self._eval = None
        try:
            buf, ev = self.fun.buffer()
            for j, a in enumerate((self._x0, self._uff, self._Kt, self._xref)):
                buf.set_arg(j, memoryview(a.reshape(-1)))
            for j, a in enumerate((self._X, self._U, self._L, self._lf)):
                buf.set_res(j, memoryview(a.reshape(-1)))
            self._buf, self._eval = buf, ev
        except Exception:  # pragma: no cover - a Function without buffer support
            self._buf = self._eval = None

    def __call__(self, X, U, k, K, alpha):
        """(X_new (N+1, nx), U_new (N, nu), cost) of u_k = U_k + alpha k_k + K_k (x_k - X_k)."""
        pr = self.problem
        N, nx, nu = pr.N, pr.nx, pr.nu
        with np.errstate(all="ignore"):
            if self._eval is None:
                Kc = np.asarray(K, float).transpose(0, 2, 1).reshape(N, nu * nx).T
                Xn, Un, L, lfv = self.fun(pr.x0, (np.asarray(U, float) + alpha * np.asarray(k, float)).T, Kc,
                                          np.asarray(X, float)[:N].T)
                X_new = np.vstack([pr.x0[None, :], np.array(Xn).T])
                return X_new, np.array(Un).T.reshape(N, nu), float(np.sum(np.array(L)) + float(lfv))
            self._x0[:] = pr.x0
            np.multiply(k, alpha, out=self._uff)
            self._uff += U
            self._Kt[:] = np.asarray(K).transpose(0, 2, 1)
            self._xref[:] = np.asarray(X)[:N]
            self._eval()
            if self._buf.ret() != 0:  # a failed evaluation is a rejected step, like NaN
                return np.full((N + 1, nx), np.nan), np.full((N, nu), np.nan), math.nan
            X_new = np.vstack([self._x0[None, :], self._X])
            return X_new, self._U.copy(), float(self._L.sum() + self._lf[0])


def forward_pass(problem, X, U, k, K, alpha, rollout: ClosedLoopRollout | None = None):
    """Closed-loop rollout about (X, U): u_k = U_k + alpha k_k + K_k (x_k - X_k) from x_0 = problem.x0.

    X (N+1, nx), U (N, nu), k (N, nu), K (N, nu, nx).  Returns (X_new (N+1, nx), U_new (N, nu),
    cost).  Non-finite values are returned as they are (the caller rejects them), never raised.
    `rollout`: a prebuilt `ClosedLoopRollout(problem)` (built on the fly if None: slow).
    """
    if rollout is None:
        rollout = ClosedLoopRollout(problem)
    return rollout(X, U, k, K, alpha)


def _finite(*arrays) -> bool:
    return all(bool(np.all(np.isfinite(a))) for a in arrays)


def _jsonable(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def certificate_margin(Quu: np.ndarray, l_uu: np.ndarray) -> tuple[float | None, int | None]:
    """The smallest eigenvalue of Quu_k relative to l_uu_k over the stages, and its stage.

    With l_uu_k = L_k L_k^T (Cholesky), the eigenvalues of L_k^-1 Quu_k L_k^-T: 1 where the future
    adds no curvature to the stage's own control cost, larger where the dynamics and the later
    costs add some, below 1 where they take some away, <= 0 where Quu_k is not positive definite
    (by congruence it has the inertia of Quu_k).  At a stationary point of exact DDP the Quu_k are
    the pivots of a block factorisation of the reduced Hessian d^2 J / dU^2, so a margin > 0
    certifies a strict local minimum and its size says how far from losing that it is, unlike
    the smallest eigenvalue of Quu itself, which is set by the smallest control weight.
    Quu, l_uu: (N, nu, nu).  (None, None) when some l_uu_k is not positive definite; -inf when
    some Quu_k is not finite.
    """
    if not np.all(np.isfinite(Quu)):
        return -math.inf, None
    try:
        L = np.linalg.cholesky(l_uu)
    except np.linalg.LinAlgError:
        return None, None
    # L^-1 (L^-1 Quu)^T = L^-1 Quu L^-T for a symmetric Quu; two triangular-system solves, no inverse.
    M = np.linalg.solve(L, np.linalg.solve(L, Quu).transpose(0, 2, 1))
    eig = np.linalg.eigvalsh(0.5 * (M + M.transpose(0, 2, 1)))[:, 0]
    stage = int(np.argmin(eig))
    return float(eig[stage]), stage


class LambdaSchedule:
    """Tassa's two-level schedule of the regularisation lambda (DDPOptions.lambda_*)."""

    def __init__(self, opts: DDPOptions):
        self.opts = opts
        self.value = float(opts.lambda_init)
        self.rate = float(opts.dlambda_init)

    def increase(self) -> None:
        o = self.opts
        self.rate = max(self.rate * o.lambda_factor, o.lambda_factor)
        self.value = max(self.value * self.rate, o.lambda_min)

    def decrease(self) -> None:
        o = self.opts
        self.rate = min(self.rate / o.lambda_factor, 1.0 / o.lambda_factor)
        self.value = self.value * self.rate if self.value > o.lambda_min else 0.0

    @property
    def exhausted(self) -> bool:
        return self.value > self.opts.lambda_max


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


class _Run:
    """One solve of a DDPSolver: the iterate, the schedule, the log, and the loop's steps."""

    def __init__(self, solver: DDPSolver, callbacks: tuple):
        self.problem, self.opts, self.engine = solver.problem, solver.options, solver.engine
        self.build_time_s = solver.build_time_s
        self.log = IterationLog()
        self.callbacks = callbacks + (self.log,)
        self.t_start = time.perf_counter()
        self.timings = {"setup": 0.0, "build": 0.0, "derivatives": 0.0, "lagrangian_hessians": 0.0,
                        "backward_pass": 0.0, "forward_pass": 0.0, "certificate": 0.0}
        self.engine.timings["lagrangian_hessians"] = 0.0
        self.lam = LambdaSchedule(self.opts)
        self.it = 0
        self.failures = 0
        self.status = None
        self.message = ""
        self.last_ok = None  # (BackwardPass, lambda): last successful regularised pass about the CURRENT iterate
        self.linearized = False
        self.infeasible_start = False
        self.initial_defect = 0.0

    # -- plumbing ------------------------------------------------------------------------------------
    def elapsed(self) -> float:
        return time.perf_counter() - self.t_start

    def emit(self, event: str, arg) -> None:
        for cb in self.callbacks:
            getattr(cb, event)(arg)

    def linearize(self) -> np.ndarray:
        """Linearise about (X, U) (the engine keeps what the backward pass needs); f(x_k, u_k)."""
        t0 = time.perf_counter()
        f_val = self.engine.linearize(self.X, self.U)
        self.timings["derivatives"] += time.perf_counter() - t0
        self.linearized = True
        return f_val

    def backward(self, mu: float, **kw) -> tuple[BackwardPass, float]:
        t0 = time.perf_counter()
        bp = self.engine.backward(mu, **kw)
        return bp, time.perf_counter() - t0

    # -- the loop --------------------------------------------------------------------------------------
    def run(self, U0, X0) -> SolverResult:
        self.initial_guess(U0, X0)
        while self.status is None:
            if not self.linearized:
                self.linearize()
            bp, n_backward = self.regularized_backward()
            if not bp.ok:
                self.stop_at_regularization_limit(bp, n_backward)
                break
            self.last_ok = (bp, self.lam.value)
            g_norm = feedforward_norm(bp.k, self.U)
            expected_full = float(-(bp.dV[0] + bp.dV[1]))
            if self.stopping_test(g_norm, expected_full):
                break
            self.it += 1
            self.line_search(bp, g_norm, expected_full, n_backward)
        return self.result(self.certificate())

    def initial_guess(self, U0, X0) -> None:
        t0 = time.perf_counter()
        pr = self.problem
        N, nx, nu = pr.N, pr.nx, pr.nu
        self.U = np.zeros((N, nu)) if U0 is None else np.array(U0, dtype=float).reshape(N, nu)
        with np.errstate(all="ignore"):
            if X0 is None:
                self.X, self.J = pr.rollout(self.U)
                if not (_finite(self.X) and math.isfinite(self.J)):
                    raise ValueError("the rollout of the initial controls U0 is not finite")
            else:
                self.X = np.array(X0, dtype=float).reshape(N + 1, nx)
                self.J = pr.trajectory_cost(self.X, self.U)
                if not (_finite(self.X, self.U) and math.isfinite(self.J)):
                    raise ValueError("the initial trajectory (X0, U0) or its cost is not finite")
        self.timings["setup"] = time.perf_counter() - t0
        f_val = self.linearize()
        if X0 is not None:
            defect = np.abs(f_val - self.X[1:]).max(initial=0.0)
            self.initial_defect = float(max(defect, np.abs(self.X[0] - pr.x0).max()))
            self.infeasible_start = self.initial_defect > self.opts.feasibility_tol * (1.0 + np.abs(self.X).max())
        self.cost_history = [float(self.J)]
        self.emit("start", {"iter": 0, "cost": float(self.J), "lambda": self.lam.value, "time": self.elapsed(),
                            "infeasible": self.infeasible_start})

    def regularized_backward(self) -> tuple[BackwardPass, int]:
        """Backward passes, raising lambda until the regularised Quu is positive definite or lambda
        exceeds lambda_max (then the last pass, not ok, is returned); and how many were run."""
        n_backward = 0
        while True:
            bp, dt = self.backward(self.lam.value)
            self.timings["backward_pass"] += dt
            n_backward += 1
            if bp.ok:
                return bp, n_backward
            self.emit("detail", f"      backward pass failed at stage {bp.failed_stage} with lambda {self.lam.value:.3e}")
            self.lam.increase()
            if self.lam.exhausted:
                return bp, n_backward

    def stop_at_regularization_limit(self, bp: BackwardPass, n_backward: int) -> None:
        self.status = "regularization_limit"
        self.message = f"Quu not positive definite at stage {bp.failed_stage} up to lambda_max"
        self.emit("iteration", {"iter": self.it + 1, "cost": _jsonable(self.J), "accepted": False,
                                "lambda": _jsonable(self.lam.value), "n_backward": n_backward, "n_forward": 0,
                                "event": "regularization_limit", "time": self.elapsed()})

    def stopping_test(self, g_norm: float, expected_full: float) -> bool:
        """Before a step: stationary (at small lambda, a feasible iterate) or out of iterations."""
        o = self.opts
        if not self.infeasible_start and self.lam.value < o.lambda_converged and (
                g_norm < o.tol_grad or expected_full < o.tol_expected):
            self.status = "converged"
            self.message = ("normalised feed-forward below tol_grad" if g_norm < o.tol_grad
                            else "expected decrease below tol_expected")
            self.lam.decrease()
            return True
        if self.it >= o.max_iterations:
            self.status = "max_iterations"
            self.message = "iteration limit reached"
            return True
        if o.max_wall_s is not None and self.elapsed() > o.max_wall_s:
            self.status = "max_wall_time"
            self.message = "wall-time limit reached"
            return True
        return False

    def line_search(self, bp: BackwardPass, g_norm: float, expected_full: float, n_backward: int) -> None:
        """Try the alphas in order; accept the first sufficient decrease (any finite rollout from an
        infeasible start); then update the iterate, lambda and the status."""
        o = self.opts
        accepted = False
        n_nonfinite = trials = 0
        expected = actual = ratio = None
        t0 = time.perf_counter()
        for alpha in o.alphas:
            trials += 1
            Xn, Un, Jn = self.engine.rollout(self.X, self.U, bp.k, bp.K, alpha)
            expected = float(-alpha * (bp.dV[0] + alpha * bp.dV[1]))
            if not (_finite(Xn, Un) and math.isfinite(Jn)):
                n_nonfinite += 1
                actual, ratio = None, None
                self.emit("detail", f"      alpha {alpha:.3e}: non-finite rollout, rejected")
                continue
            actual = self.J - Jn
            ratio = actual / expected if expected > 0 else float(np.sign(actual))
            accepted = True if self.infeasible_start else ratio > o.min_decrease_ratio
            self.emit("detail", f"      alpha {alpha:.3e}: cost {Jn:.10e} actual {actual:.3e} expected "
                                f"{expected:.3e} ratio {ratio:.3e} {'accepted' if accepted else 'rejected'}")
            if accepted:
                break
        self.timings["forward_pass"] += time.perf_counter() - t0
        entry = {"iter": self.it, "lambda": _jsonable(self.lam.value), "grad": _jsonable(g_norm),
                 "expected": _jsonable(expected), "expected_full": _jsonable(expected_full),
                 "actual": _jsonable(actual), "ratio": _jsonable(ratio), "n_backward": n_backward,
                 "n_forward": trials, "n_nonfinite": n_nonfinite, "accepted": accepted,
                 "alpha": float(alpha) if accepted else None}
        if accepted:
            self.accept(Xn, Un, Jn, entry)
        else:
            self.reject(entry)

    def accept(self, Xn, Un, Jn, entry: dict) -> None:
        J_old = self.J
        self.X, self.U, self.J = Xn, Un, Jn
        self.linearized = False
        self.last_ok = None
        self.failures = 0
        self.infeasible_start = False
        self.cost_history.append(float(Jn))
        self.lam.decrease()
        entry["cost"] = _jsonable(Jn)
        entry["time"] = self.elapsed()
        self.emit("iteration", entry)
        if abs(J_old - Jn) <= self.opts.tol_cost * abs(Jn):
            self.status = "converged"
            self.message = "relative cost change below tol_cost"

    def reject(self, entry: dict) -> None:
        self.failures += 1
        self.lam.increase()
        entry["cost"] = _jsonable(self.J)
        entry["time"] = self.elapsed()
        entry["event"] = "line_search_failed"
        self.emit("iteration", entry)
        if self.lam.exhausted:
            self.status = "line_search_failed"
            self.message = "no acceptable step up to lambda_max"
        elif self.failures >= self.opts.max_line_search_failures:
            self.status = "line_search_failed"
            self.message = f"{self.failures} consecutive line searches without an acceptable step"

    def certificate(self) -> dict:
        """The unregularised backward pass about the final trajectory: costates, gains and the
        certificate; a "converged" that the certificate does not back becomes "not_certified"."""
        if not self.linearized:
            self.linearize()
        cert, self.timings["certificate"] = self.backward(0.0, compute_min_eig=True, allow_indefinite=True,
                                                          return_q=True)
        if cert.ok:
            gains, feedforward, gains_lambda = cert.K, cert.k, 0.0
        elif self.last_ok is not None:
            gains, feedforward, gains_lambda = self.last_ok[0].K, self.last_ok[0].k, self.last_ok[1]
        else:
            gains = feedforward = gains_lambda = None
        margin, stage = certificate_margin(cert.Q["Quu"], self.problem.control_hessians(self.X, self.U))
        certified = bool(cert.ok) and float(cert.min_eig_quu) > 0.0
        if self.status == "converged" and not certified:
            self.status = "not_certified"
            self.message += (f"; but Quu is not positive definite (min eigenvalue {float(cert.min_eig_quu):.3e}): "
                             "not a certified local minimum")
        return {"costates": cert.Vx, "gains": gains, "feedforward": feedforward, "gains_lambda": gains_lambda,
                "certificate_min_eig_quu": float(cert.min_eig_quu), "certificate_ok": bool(cert.ok),
                "certificate_margin": margin, "certificate_margin_stage": stage}

    def result(self, cert: dict) -> SolverResult:
        timings = self.timings
        timings["lagrangian_hessians"] = self.engine.timings["lagrangian_hessians"]
        total = self.elapsed()
        timings["total"] = total
        timings["other"] = total - sum(v for kk, v in timings.items() if kk not in ("total", "lagrangian_hessians"))
        timings["iterations"] = self.it
        timings["per_iteration"] = (total - timings["setup"]) / max(self.it, 1)
        o = self.opts
        info = {"method": o.method, "backend": self.engine.name, "regularization": o.regularization,
                "gains": cert["gains"], "feedforward": cert["feedforward"], "gains_lambda": cert["gains_lambda"],
                **{k: v for k, v in cert.items() if k.startswith("certificate")},
                "lambda_final": float(self.lam.value), "log": self.log.entries, "timings": timings,
                "build_time_s": self.build_time_s, "initial_defect": self.initial_defect, "message": self.message}
        res = SolverResult(solver=o.method, X=self.X, U=self.U, cost=float(self.J), status=self.status,
                           iterations=self.it, wall_time_s=total, costates=cert["costates"],
                           cost_history=self.cost_history, info=info)
        self.emit("finish", res)
        return res
