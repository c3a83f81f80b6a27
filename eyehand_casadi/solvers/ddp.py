"""Differential dynamic programming (DDP) and iLQR for an `OptimalControlProblem`.

Nothing here knows about eyes and hands: the solver sees only the numpy methods and the CasADi
functions of `eyehand_casadi.ocp.OptimalControlProblem`.

Outline (Tassa's iLQG, crocoddyl's solver split):

* derivatives: one batched `stage_derivatives` call per iteration (all N stages) plus the
  terminal derivatives;
* `backward_pass`: the Riccati-like recursion of V_x, V_xx giving the feed-forward k and the
  gains K, with Levenberg-Marquardt regularisation of Quu or of V_xx and a Cholesky factorisation
  of the regularised Quu (a failed factorisation is reported, never raised);
* `forward_pass`: the closed-loop rollout u_k = U_k + alpha k_k + K_k (x_k - X_k) in ONE CasADi
  call (a `mapaccum` over the stages built by `closed_loop_rollout`, evaluated through
  `ClosedLoopRollout` with zero-copy buffers);
* backtracking line search over alpha with the expected decrease of the quadratic model;
* the two-level lambda schedule, the stopping tests and, at the end, an unregularised backward
  pass that gives the costates V_x(x_k) and a local-optimality certificate.

Methods.  ``"ddp"`` is full second-order DDP:

    Qxx = h_xx + f_x^T V'xx f_x,  Quu = h_uu + f_u^T V'xx f_u,  Qux = h_ux + f_u^T V'xx f_x,

where h_* are the Hessian blocks of  V'_x^T f(x, u) + l(x, u)  and V'_x is the gradient of the
cost-to-go at the NEXT stage from the SAME backward sweep (exact DDP).  Because of that
dependence the h_* cannot be evaluated in one batched call before the sweep; they are evaluated
stage by stage inside it, with `problem.functions["lagrangian_hessian"]` through CasADi's
zero-copy `Function.buffer()` (`LagrangianHessian`): a few microseconds per stage, measured
cheaper than one batched `lagrangian_hessians` call, whose cost is mostly the DM -> numpy
conversion (nx = 24, nu = 6, N = 150: ~0.5 ms for the N buffered calls, ~5-8 ms batched, ~14-20 ms
for N ordinary calls).  ``"ilqr"`` is the Gauss-Newton variant: l_xx, l_uu, l_ux in place of h_*.

Both use  Qx = l_x + f_x^T V'_x,  Qu = l_u + f_u^T V'_x  and (Tassa) the UNregularised Quu, Qux
in the value update

    k = -Quu_r^-1 Qu,  K = -Quu_r^-1 Qux_r,
    V_x  = Qx  + K^T Quu k + K^T Qu  + Qux^T k,
    V_xx = Qxx + K^T Quu K + K^T Qux + Qux^T K      (symmetrised at every stage),
    dV  += [k^T Qu, 1/2 k^T Quu k],

with  Quu_r = Quu + mu I, Qux_r = Qux  (regularization="quu") or
      Quu_r = Quu + mu f_u^T f_u, Qux_r = Qux + mu f_u^T f_x  (regularization="vxx", i.e. V'xx + mu I).

Backends.  Everything above is the readable reference (``backend="numpy"``): numpy per stage, the
derivatives from the batched functions of the problem.  ``backend="compiled"`` (the default) runs
the same iteration -- the same lambda schedule, line search, tests and result -- with the
linearisation, the backward sweep and the rollouts in generated C (`ddp_compiled`), ~10x faster
per iteration than this reference (README, Benchmarks); it is tested to give the same iterates
(1e-10).  It needs the problem's
f, l, lf in SX form and a C compiler, and falls back to the numpy path otherwise
(info["backend"] says which ran).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, NamedTuple

import casadi as ca
import numpy as np

from .result import SolverResult

STATUSES = ("converged", "max_iterations", "regularization_limit", "line_search_failed")
METHODS = ("ddp", "ilqr")
REGULARIZATIONS = ("quu", "vxx")
BACKENDS = ("compiled", "numpy")


def _default_print(*args, **kwargs):
    kwargs.setdefault("flush", True)
    print(*args, **kwargs)


@dataclass
class DDPOptions:
    """Options of `solve_ddp`.

    method: "ddp" (full second order, exact h terms) or "ilqr" (Gauss-Newton).
    regularization: "quu" (Quu + lambda I) or "vxx" (V'xx + lambda I inside Quu and Qux).
    max_iterations: number of iterations (each one backward pass, possibly repeated after failed
        factorisations, and one line search); reaching it gives status "max_iterations".
    tol: stop ("converged") when the expected decrease of the full step, -(dV1 + dV2), is below
        tol (absolute, in cost units) while lambda < lambda_converged.
    tol_cost: stop ("converged") after an accepted step with |J_old - J_new| <= tol_cost * |J_new|.
    tol_grad: stop ("converged") when Tassa's normalised feed-forward size
        mean_k max_i |k_k,i| / (|U_k,i| + 1) is below tol_grad while lambda < lambda_converged.
    lambda_init, dlambda_init: initial lambda and its rate.  lambda_init = 0 by default, so the
        first backward pass is unregularised and an LQ problem (convex, Quu > 0) is solved exactly
        by the first iteration; the schedule raises lambda only after a failed Cholesky
        factorisation or a failed line search (and from 0 it jumps straight to lambda_min).
    lambda_factor, lambda_min, lambda_max: Tassa's two-level schedule
        increase: dlambda = max(dlambda * factor, factor); lambda = max(lambda * dlambda, lambda_min)
        decrease: dlambda = min(dlambda / factor, 1 / factor); lambda = lambda * dlambda, or 0
                  if lambda <= lambda_min.
        lambda > lambda_max after failed factorisations -> "regularization_limit"; after failed
        line searches -> "line_search_failed".
    lambda_converged: the tol / tol_grad tests only count while lambda is below this (a heavily
        regularised step is small without the iterate being stationary).
    alphas: step lengths tried in order (default 10**linspace(0, -3, 11)).
    min_decrease_ratio: a step is accepted when actual / expected decrease > min_decrease_ratio
        (expected = -alpha (dV1 + alpha dV2); if expected <= 0 the sign of the actual decrease is
        used, as in Tassa's code).  1e-4: an Armijo-like sufficient decrease; 0 accepts any
        decrease.  A rollout with NaN/Inf anywhere is rejected whatever the ratio.
    max_line_search_failures: give up ("line_search_failed") after this many consecutive
        iterations without an acceptable step (lambda is raised after each of them).
    feasibility_tol: an initial trajectory X0 counts as a rollout of U0 when its largest defect
        |X0[k+1] - f(X0[k], U0[k])|, |X0[0] - x0| is below feasibility_tol * (1 + max |X0|).
    verbose: 0 silent, 1 iteration table and timing summary, 2 also every line-search trial and
        every failed factorisation.
    print_fn: where the table goes (default: print with flush=True).
    header_every: repeat the table header every so many iterations (0: only once).
    backend: "compiled" (default): linearisation, backward sweep and rollouts in generated C
        (`eyehand_casadi.solvers.ddp_compiled`, built on first use per problem and cached on disk;
        compiler, flags and cache directory from `ddp_compiled.DEFAULTS`, see
        `ddp_compiled.set_defaults`), falling back to "numpy" when the problem has no SX form or
        no compiler works; "numpy": the reference implementation of this module.
    """

    method: str = "ddp"
    regularization: str = "quu"
    max_iterations: int = 200
    tol: float = 1e-10
    tol_cost: float = 1e-10
    tol_grad: float = 1e-7
    lambda_init: float = 0.0
    dlambda_init: float = 1.0
    lambda_factor: float = 1.6
    lambda_min: float = 1e-6
    lambda_max: float = 1e10
    lambda_converged: float = 1e-5
    alphas: tuple[float, ...] = tuple(float(a) for a in 10.0 ** np.linspace(0.0, -3.0, 11))
    min_decrease_ratio: float = 1e-4
    max_line_search_failures: int = 20
    feasibility_tol: float = 1e-9
    verbose: int = 0
    print_fn: Callable[..., None] = field(default=_default_print, repr=False)
    header_every: int = 25
    backend: str = "compiled"

    def validate(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.regularization not in REGULARIZATIONS:
            raise ValueError(f"regularization must be one of {REGULARIZATIONS}, got {self.regularization!r}")
        if len(self.alphas) == 0 or any(not (a > 0) for a in self.alphas):
            raise ValueError("alphas must be a non-empty sequence of positive step lengths")
        if self.lambda_factor <= 1.0:
            raise ValueError("lambda_factor must be > 1")
        if self.max_iterations < 0:
            raise ValueError("max_iterations must be >= 0")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")


# ------------------------------------------------------------------------------------------------
# Backward pass
# ------------------------------------------------------------------------------------------------
class BackwardPass(NamedTuple):
    """Result of `backward_pass`; stage-first arrays.

    k (N, nu), K (N, nu, nx), Vx (N+1, nx), Vxx (N+1, nx, nx); dV = [sum k^T Qu, sum 1/2 k^T Quu k];
    ok: every regularised Quu was positive definite (and everything finite);
    min_eig_quu: smallest eigenvalue of the regularised Quu over the stages visited (equal to Quu
        for mu = 0), or None when not requested;
    failed_stage: the stage whose factorisation failed, or None;
    Q: None, or (return_q=True) a dict of the unregularised Qx (N,nx), Qu (N,nu), Qxx (N,nx,nx),
       Quu (N,nu,nu), Qux (N,nu,nx).
    When ok is False and allow_indefinite is False the arrays are only filled for the stages after
    failed_stage.
    """

    k: np.ndarray
    K: np.ndarray
    Vx: np.ndarray
    Vxx: np.ndarray
    dV: np.ndarray
    ok: bool
    min_eig_quu: float | None
    failed_stage: int | None
    Q: dict | None


def backward_pass(
    derivs: dict,
    Vx_N: np.ndarray,
    Vxx_N: np.ndarray,
    mu: float,
    method: str = "ddp",
    regularization: str = "quu",
    lagrangian_hessian: Callable[[int, np.ndarray], tuple] | None = None,
    return_q: bool = False,
    compute_min_eig: bool = False,
    allow_indefinite: bool = False,
) -> BackwardPass:
    """One DDP/iLQR backward sweep over stage-first numpy arrays.

    derivs: f_x (N,nx,nx), f_u (N,nx,nu), l_x (N,nx), l_u (N,nu), l_xx (N,nx,nx), l_uu (N,nu,nu),
        l_ux (N,nu,nx) at the current trajectory (as from `OptimalControlProblem.stage_derivatives`).
    Vx_N, Vxx_N: lf_x, lf_xx at x_N.
    mu: regularisation (>= 0), applied as `regularization` ("quu" or "vxx").
    method: "ddp" needs `lagrangian_hessian(k, lam) -> (h_xx, h_uu, h_ux)`, the Hessian blocks of
        lam^T f + l at stage k (l's Hessian included), called with lam = V_x of stage k+1 from
        this sweep; "ilqr" uses l_xx, l_uu, l_ux.
    return_q: also return the unregularised Q's.
    compute_min_eig: track the smallest eigenvalue of the regularised Quu.
    allow_indefinite: do not stop at a failed Cholesky factorisation; solve that stage with a
        least-squares solve instead (ok is then False) so that V_x is defined at every stage
        (used for the certificate / costates at the end of a solve).

    Never raises on a non-positive-definite Quu: returns ok=False and the failing stage.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if regularization not in REGULARIZATIONS:
        raise ValueError(f"regularization must be one of {REGULARIZATIONS}, got {regularization!r}")
    if method == "ddp" and lagrangian_hessian is None:
        raise ValueError("method='ddp' needs lagrangian_hessian(k, lam)")
    f_x, f_u = derivs["f_x"], derivs["f_u"]
    N, nx, nu = f_u.shape
    # Stacked z = (x, u): F = [f_x f_u] (N, nx, nz), l_z = (l_x, l_u), so that per stage
    # Qz = l_z + F^T V'x and F^T V'xx F take three matrix products.
    F = np.concatenate([f_x, f_u], axis=2)
    l_z = np.concatenate([derivs["l_x"], derivs["l_u"]], axis=1)
    k = np.zeros((N, nu))
    K = np.zeros((N, nu, nx))
    Vx = np.zeros((N + 1, nx))
    Vxx = np.zeros((N + 1, nx, nx))
    Vx[N] = np.asarray(Vx_N, float).reshape(nx)
    Vxx_N = np.asarray(Vxx_N, float).reshape(nx, nx)
    Vxx[N] = 0.5 * (Vxx_N + Vxx_N.T)
    dV = np.zeros(2)
    Q = None
    if return_q:
        Q = {"Qx": np.zeros((N, nx)), "Qu": np.zeros((N, nu)), "Qxx": np.zeros((N, nx, nx)),
             "Quu": np.zeros((N, nu, nu)), "Qux": np.zeros((N, nu, nx))}
    min_eig = math.inf if compute_min_eig else None
    mu = float(mu)
    mu_eye = mu * np.eye(nu)
    ok = True
    failed_stage = None
    ilqr = method == "ilqr"
    if ilqr:
        l_xx, l_uu, l_ux = derivs["l_xx"], derivs["l_uu"], derivs["l_ux"]
    for i in range(N - 1, -1, -1):
        Vx1 = Vx[i + 1]
        Fi = F[i]
        if ilqr:
            hxx, huu, hux = l_xx[i], l_uu[i], l_ux[i]
        else:
            hxx, huu, hux = lagrangian_hessian(i, Vx1)
        Qz = l_z[i] + Fi.T @ Vx1
        S = Fi.T @ Vxx[i + 1] @ Fi  # (nz, nz) = [[fx'Vfx, fx'Vfu], [fu'Vfx, fu'Vfu]]
        Qx, Qu = Qz[:nx], Qz[nx:]
        Qxx = hxx + S[:nx, :nx]
        Qux = hux + S[nx:, :nx]
        Quu = huu + S[nx:, nx:]
        Quu = 0.5 * (Quu + Quu.T)
        if return_q:
            Q["Qx"][i], Q["Qu"][i], Q["Qxx"][i], Q["Quu"][i], Q["Qux"][i] = Qx, Qu, 0.5 * (Qxx + Qxx.T), Quu, Qux
        if mu == 0.0:
            Quu_r, Qux_r = Quu, Qux
        elif regularization == "quu":
            Quu_r, Qux_r = Quu + mu_eye, Qux
        else:  # V'xx + mu I:  Quu + mu fu^T fu,  Qux + mu fu^T fx
            fu = f_u[i]
            Quu_r = Quu + mu * (fu.T @ fu)
            Qux_r = Qux + mu * (fu.T @ f_x[i])
        rhs = np.column_stack([Qu, Qux_r])  # (nu, 1 + nx)
        # NaN/Inf: Cholesky fails on a NaN pivot; anything else non-finite is caught by the
        # final check.  The eigenvalue and least-squares paths need finite input.
        finite = True
        if compute_min_eig or allow_indefinite:
            finite = math.isfinite(float(Quu_r.sum() + rhs.sum() + Qxx.sum()))
            if compute_min_eig:
                min_eig = min(min_eig, float(np.linalg.eigvalsh(Quu_r)[0])) if finite else -math.inf
        try:
            L = np.linalg.cholesky(Quu_r)
        except np.linalg.LinAlgError:
            L = None
        if L is not None:
            # Quu_r = L L^T: forward and back substitution with the factor (numpy has no
            # triangular solver, so these are nu x nu solves on L and L^T); no explicit inverse.
            kK = -np.linalg.solve(L.T, np.linalg.solve(L, rhs))
        else:
            ok = False
            if failed_stage is None:
                failed_stage = i
            if not (allow_indefinite and finite):
                return BackwardPass(k, K, Vx, Vxx, dV, False, min_eig, i, Q)
            kK = -np.linalg.lstsq(Quu_r, rhs, rcond=None)[0]
        ki, Ki = kK[:, 0], kK[:, 1:]
        Quu_k = Quu @ ki
        # Tassa: the UNregularised Quu, Qux in the value update.
        Vx[i] = Qx + Ki.T @ (Quu_k + Qu) + Qux.T @ ki
        V = Qxx + Ki.T @ (Quu @ Ki + Qux) + Qux.T @ Ki
        Vxx[i] = 0.5 * (V + V.T)
        dV[0] += ki @ Qu
        dV[1] += 0.5 * (ki @ Quu_k)
        k[i], K[i] = ki, Ki
    if not math.isfinite(float(Vx.sum() + Vxx.sum() + dV.sum() + k.sum() + K.sum())):
        ok = False
    return BackwardPass(k, K, Vx, Vxx, dV, ok, min_eig, failed_stage, Q)


class LagrangianHessian:
    """Per-stage evaluation of problem.functions["lagrangian_hessian"](x, u, lam) into numpy.

    Uses CasADi's zero-copy `Function.buffer()` when the function offers it (any Function in
    CasADi >= 3.6, also compiled/external ones), else an ordinary call.  The returned arrays are
    internal buffers, valid until the next call.
    """

    def __init__(self, fun: ca.Function, nx: int, nu: int):
        self.fun = fun
        self.nx, self.nu = nx, nu
        self._x = np.zeros(nx)
        self._u = np.zeros(nu)
        self._lam = np.zeros(nx)
        # Column-major output buffers; their transposes are C-contiguous views of the same memory.
        self._out = [np.zeros((nx, nx), order="F"), np.zeros((nu, nu), order="F"), np.zeros((nu, nx), order="F")]
        self._eval = None
        try:
            buf, ev = fun.buffer()
            for j, a in enumerate((self._x, self._u, self._lam)):
                buf.set_arg(j, memoryview(a))
            for j, a in enumerate(self._out):
                buf.set_res(j, memoryview(a.T))
            self._buf, self._eval = buf, ev
        except Exception:  # pragma: no cover - older CasADi or a Function without buffer support
            self._eval = None

    def __call__(self, x, u, lam):
        if self._eval is None:
            return tuple(np.array(o) for o in self.fun(x, u, lam))
        self._x[:] = x
        self._u[:] = u
        self._lam[:] = lam
        self._eval()
        if self._buf.ret() != 0:  # failed evaluation: NaN makes the backward pass report failure
            for o in self._out:
                o.fill(np.nan)
        return self._out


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


def feedforward_norm(k: np.ndarray, U: np.ndarray) -> float:
    """Tassa's normalised feed-forward size: mean over stages of max_i |k_i| / (|u_i| + 1)."""
    return float(np.mean(np.max(np.abs(k) / (np.abs(U) + 1.0), axis=1)))


# ------------------------------------------------------------------------------------------------
# Solver
# ------------------------------------------------------------------------------------------------
def _jsonable(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


class IterationTable:
    """The live iteration table of solve_ddp (also used to replay a finished solve's log)."""

    COLS = (" iter", "        cost", "    expected", "      actual", "    alpha", "    lambda",
            "      grad", "  time[s]")

    def __init__(self, opts: DDPOptions):
        self.opts = opts
        self.lines = 0

    def header(self):
        self.opts.print_fn("".join(self.COLS))

    def row(self, it, cost, expected, actual, alpha, lam, grad, t, note=""):
        if self.opts.verbose < 1:
            return
        every = self.opts.header_every
        if self.lines == 0 or (every and self.lines % every == 0):
            self.header()
        self.lines += 1

        def e(v, w=12, fmt="{:.5e}"):
            return ("-" if v is None else fmt.format(v)).rjust(w)

        self.opts.print_fn(f"{it:5d}{e(cost)}{e(expected)}{e(actual)}{e(alpha, 9, '{:.2e}')}"
                           f"{e(lam, 10, '{:.2e}')}{e(grad, 10, '{:.2e}')}{t:9.3f}{note}")


class _NumpyEngine:
    """The reference iteration: batched derivative calls, `backward_pass`, `ClosedLoopRollout`."""

    name = "numpy"

    def __init__(self, problem, opts: DDPOptions, timings: dict):
        self.problem, self.opts, self.timings = problem, opts, timings
        self.rollout_fn = ClosedLoopRollout(problem)
        self.hess_eval = (LagrangianHessian(problem.functions["lagrangian_hessian"], problem.nx, problem.nu)
                          if opts.method == "ddp" else None)
        self.derivs = self.X = self.U = None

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
        self.c = compiled

    def linearize(self, X, U):
        return self.c.linearize(X, U)

    def backward(self, mu, **kw):
        return self.c.backward(mu, **kw)

    def rollout(self, X, U, k, K, alpha):
        return self.c.rollout(X, U, k, K, alpha)


def solve_ddp(problem, U0=None, X0=None, options: DDPOptions | None = None) -> SolverResult:
    """Solve `problem` (an OptimalControlProblem) by DDP or iLQR (options.method).

    Initial guess: controls U0 (N, nu) (default zeros), rolled out from problem.x0; or a whole
    trajectory X0 (N+1, nx) with U0.  With X0 the first backward pass is taken about (X0, U0) and
    the first forward pass tracks X0 with the feedback gains, u = U0 + alpha k + K (x - X0), from
    problem.x0.  If X0 is a rollout of U0 (defects below feasibility_tol) the first step is
    accepted like any other.  Otherwise the cost of the infeasible (X0, U0) is no reference for a
    decrease test, so the first step is accepted at the first (largest) alpha whose closed-loop
    rollout is finite; if none is, lambda is raised and the backward pass repeated, as after any
    failed line search.  The stopping tests are not applied to an infeasible X0.  This is plain
    DDP, not FDDP: the defects of X0 are not part of the quadratic model, so the first step is a
    tracking step about X0 and the solution of an LQ problem from an infeasible X0 takes two
    iterations, not one.
    cost_history[0] is the cost of the initial guess (for X0: sum l + lf along (X0, U0)).

    An initial U0 whose rollout is not finite raises ValueError; everything after that ends with
    one of the statuses `converged`, `max_iterations`, `regularization_limit`, `line_search_failed`.

    Returns a SolverResult with costates[k] = V_x(x_k) (k = 0..N) from an unregularised backward
    pass about the final trajectory, and info: "gains" K (N, nu, nx) and "feedforward" k (N, nu)
    of that pass (of the last regularised pass about the final trajectory if the unregularised Quu
    is not positive definite; None if there is none), "certificate_min_eig_quu" (smallest
    eigenvalue of the unregularised Quu over all stages; > 0 with a small gradient certifies a
    strict local minimum, since at a stationary point the backward pass is a block factorisation of
    the reduced Hessian; for ilqr it is the Gauss-Newton Hessian), "log" (one JSON-friendly dict
    per iteration; when the solve ends with "regularization_limit" a last entry with
    "event": "regularization_limit" records the failed attempt, which is not counted in
    `iterations`), "timings" (seconds: build (obtaining the compiled kernels: 0 once built in this
    process), derivatives (the linearisations), lagrangian_hessians (the per-stage h calls of the
    numpy ddp path, inside backward_pass and certificate; 0 for the compiled backend, whose sweep
    contracts the second derivatives itself), backward_pass, forward_pass (all line-search
    rollouts), certificate, setup, other, total, per_iteration = (total - setup - build) /
    iterations), "lambda_final", "method", "backend" ("compiled" or "numpy", the one that ran),
    "regularization", "initial_defect", "message".

    `iterations` counts the line searches (steps tried); the backward pass that finds an iterate
    converged is not an iteration, so an LQ problem reports 1 iteration and "converged".
    """
    opts = options if options is not None else DDPOptions()
    opts.validate()
    t_start = time.perf_counter()
    N, nx, nu = problem.N, problem.nx, problem.nu
    timings = {"setup": 0.0, "build": 0.0, "derivatives": 0.0, "lagrangian_hessians": 0.0, "backward_pass": 0.0,
               "forward_pass": 0.0, "certificate": 0.0}
    say = opts.print_fn
    table = IterationTable(opts)

    # --- the iteration's kernels: compiled (built or loaded on first use per problem) or numpy ---
    engine = None
    if opts.backend == "compiled":
        from .ddp_compiled import compiled_iteration

        compiled = compiled_iteration(problem, opts.method, opts.regularization)
        if compiled is not None:
            engine = _CompiledEngine(compiled)
    if engine is None:
        engine = _NumpyEngine(problem, opts, timings)
    t_setup = time.perf_counter()
    timings["build"] = t_setup - t_start

    # --- initial guess ------------------------------------------------------------------------
    U = np.zeros((N, nu)) if U0 is None else np.array(U0, dtype=float).reshape(N, nu)
    infeasible_start = False
    initial_defect = 0.0
    with np.errstate(all="ignore"):
        if X0 is None:
            X, J = problem.rollout(U)
            if not (_finite(X) and math.isfinite(J)):
                raise ValueError("the rollout of the initial controls U0 is not finite")
        else:
            X = np.array(X0, dtype=float).reshape(N + 1, nx)
            J = problem.trajectory_cost(X, U)
            if not (_finite(X, U) and math.isfinite(J)):
                raise ValueError("the initial trajectory (X0, U0) or its cost is not finite")
    timings["setup"] = time.perf_counter() - t_setup

    def derivatives(X, U):
        """Linearise about (X, U) (the engine keeps what the backward pass needs); returns f(x_k, u_k)."""
        t0 = time.perf_counter()
        fv = engine.linearize(X, U)
        timings["derivatives"] += time.perf_counter() - t0
        return fv

    def run_backward(mu, **kw):
        t0 = time.perf_counter()
        bp = engine.backward(mu, **kw)
        return bp, time.perf_counter() - t0

    lam, dlam = float(opts.lambda_init), float(opts.dlambda_init)

    def increase(lam, dlam):
        dlam = max(dlam * opts.lambda_factor, opts.lambda_factor)
        return max(lam * dlam, opts.lambda_min), dlam

    def decrease(lam, dlam):
        dlam = min(dlam / opts.lambda_factor, 1.0 / opts.lambda_factor)
        return (lam * dlam if lam > opts.lambda_min else 0.0), dlam

    derivs = derivatives(X, U)  # not None: the engine is linearised about the current (X, U)
    if X0 is not None:
        defect = np.abs(derivs - X[1:]).max(initial=0.0)
        initial_defect = float(max(defect, np.abs(X[0] - problem.x0).max()))
        infeasible_start = initial_defect > opts.feasibility_tol * (1.0 + np.abs(X).max())

    cost_history = [float(J)]
    log: list[dict] = []
    it = 0
    failures = 0
    status = None
    message = ""
    last_ok_bp = None  # last successful regularised backward pass about the CURRENT trajectory
    table.row(0, J, None, None, None, lam, None, time.perf_counter() - t_start,
              "  (infeasible start)" if infeasible_start else "")

    while status is None:
        if derivs is None:
            derivs = derivatives(X, U)
        # --- backward pass, raising lambda until Quu_r is positive definite -------------------
        n_backward = 0
        while True:
            bp, dt = run_backward(lam)
            timings["backward_pass"] += dt
            n_backward += 1
            if bp.ok:
                break
            if opts.verbose >= 2:
                say(f"      backward pass failed at stage {bp.failed_stage} with lambda {lam:.3e}")
            lam, dlam = increase(lam, dlam)
            if lam > opts.lambda_max:
                break
        if not bp.ok:
            status = "regularization_limit"
            message = f"Quu not positive definite at stage {bp.failed_stage} up to lambda_max"
            log.append({"iter": it + 1, "cost": _jsonable(J), "accepted": False, "lambda": _jsonable(lam),
                        "n_backward": n_backward, "n_forward": 0, "event": "regularization_limit",
                        "time": time.perf_counter() - t_start})
            table.row(it + 1, J, None, None, None, lam, None, time.perf_counter() - t_start,
                      "  regularization limit")
            break
        last_ok_bp = (bp, lam)
        g_norm = feedforward_norm(bp.k, U)
        expected_full = float(-(bp.dV[0] + bp.dV[1]))
        if not infeasible_start and lam < opts.lambda_converged and (g_norm < opts.tol_grad or expected_full < opts.tol):
            status = "converged"
            message = ("normalised feed-forward below tol_grad" if g_norm < opts.tol_grad
                       else "expected decrease below tol")
            lam, dlam = decrease(lam, dlam)
            break
        if it >= opts.max_iterations:
            status = "max_iterations"
            message = "iteration limit reached"
            break
        it += 1

        # --- line search ----------------------------------------------------------------------
        accepted = False
        n_nonfinite = 0
        trials = 0
        expected = actual = ratio = None
        t0 = time.perf_counter()
        for alpha in opts.alphas:
            trials += 1
            Xn, Un, Jn = engine.rollout(X, U, bp.k, bp.K, alpha)
            finite = _finite(Xn, Un) and math.isfinite(Jn)
            expected = float(-alpha * (bp.dV[0] + alpha * bp.dV[1]))
            if not finite:
                n_nonfinite += 1
                actual, ratio = None, None
                if opts.verbose >= 2:
                    say(f"      alpha {alpha:.3e}: non-finite rollout, rejected")
                continue
            actual = J - Jn
            ratio = actual / expected if expected > 0 else float(np.sign(actual))
            ok_step = True if infeasible_start else ratio > opts.min_decrease_ratio
            if opts.verbose >= 2:
                say(f"      alpha {alpha:.3e}: cost {Jn:.10e} actual {actual:.3e} expected "
                    f"{expected:.3e} ratio {ratio:.3e} {'accepted' if ok_step else 'rejected'}")
            if ok_step:
                accepted = True
                break
        timings["forward_pass"] += time.perf_counter() - t0
        entry = {"iter": it, "lambda": _jsonable(lam), "grad": _jsonable(g_norm),
                 "expected": _jsonable(expected), "actual": _jsonable(actual), "ratio": _jsonable(ratio),
                 "n_backward": n_backward, "n_forward": trials, "n_nonfinite": n_nonfinite,
                 "accepted": accepted, "alpha": float(alpha) if accepted else None}
        lam_used = lam
        if accepted:
            X, U, J_old, J = Xn, Un, J, Jn
            derivs = None
            last_ok_bp = None
            failures = 0
            infeasible_start = False
            cost_history.append(float(J))
            lam, dlam = decrease(lam, dlam)
            entry["cost"] = _jsonable(J)
            entry["time"] = time.perf_counter() - t_start
            log.append(entry)
            table.row(it, J, expected, actual, alpha, lam_used, g_norm, entry["time"])
            if abs(J_old - J) <= opts.tol_cost * abs(J):
                status = "converged"
                message = "relative cost change below tol_cost"
        else:
            failures += 1
            lam, dlam = increase(lam, dlam)
            entry["cost"] = _jsonable(J)
            entry["time"] = time.perf_counter() - t_start
            entry["event"] = "line_search_failed"
            log.append(entry)
            table.row(it, J, expected_full, None, None, lam_used, g_norm, entry["time"], "  no acceptable step")
            if lam > opts.lambda_max:
                status = "line_search_failed"
                message = "no acceptable step up to lambda_max"
            elif failures >= opts.max_line_search_failures:
                status = "line_search_failed"
                message = f"{failures} consecutive line searches without an acceptable step"

    # --- certificate and costates: unregularised backward pass about the final trajectory -----
    if derivs is None:
        derivs = derivatives(X, U)
    cert, timings["certificate"] = run_backward(0.0, compute_min_eig=True, allow_indefinite=True)
    if cert.ok:
        gains, feedforward, gains_lambda = cert.K, cert.k, 0.0
    elif last_ok_bp is not None:
        gains, feedforward, gains_lambda = last_ok_bp[0].K, last_ok_bp[0].k, last_ok_bp[1]
    else:
        gains = feedforward = gains_lambda = None
    total = time.perf_counter() - t_start
    timings["total"] = total
    timings["other"] = total - sum(v for kk, v in timings.items() if kk not in ("total", "lagrangian_hessians"))
    timings["iterations"] = it
    timings["per_iteration"] = (total - timings["setup"] - timings["build"]) / max(it, 1)

    if opts.verbose >= 1:
        say(f"DDP ({opts.method}, regularization {opts.regularization}, {engine.name}): {status} after {it} iterations, "
            f"cost {J:.10e} ({message})")
        say(f"  min eig Quu (unregularised) {cert.min_eig_quu:.4e}, lambda {lam:.3e}")
        say("  timings [s]: " + ", ".join(
            f"{name} {timings[name]:.4f}" for name in
            ("build", "derivatives", "lagrangian_hessians", "backward_pass", "forward_pass", "certificate", "setup",
             "total")))
        say("  (lagrangian_hessians: the per-stage h calls, included in backward_pass and certificate)")

    info = {
        "method": opts.method,
        "backend": engine.name,
        "regularization": opts.regularization,
        "gains": gains,
        "feedforward": feedforward,
        "gains_lambda": gains_lambda,
        "certificate_min_eig_quu": float(cert.min_eig_quu),  # -inf if some Quu was not finite
        "certificate_ok": bool(cert.ok),
        "lambda_final": float(lam),
        "log": log,
        "timings": timings,
        "initial_defect": initial_defect,
        "message": message,
    }
    return SolverResult(
        solver=opts.method,
        X=X, U=U, cost=float(J), status=status, iterations=it, wall_time_s=total,
        costates=cert.Vx, cost_history=cost_history, info=info,
    )
