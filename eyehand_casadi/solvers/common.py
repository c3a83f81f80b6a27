"""What the two DDP engines share: the choice lists, the options, the reference backward sweep.

`ddp` (the solver loop and the numpy engine) and `ddp_compiled` (the same iteration in generated
C) both import this module and neither imports the other's internals for these.  Notation as in
`eyehand_casadi.ocp`: stage-first arrays, f_x (N, nx, nx), f_u (N, nx, nu), l_ux (N, nu, nx);
z = (x, u), nz = nx + nu.  The backward sweep is Tassa's (iLQG), with crocoddyl's split of a stage
into `q_terms` (the Q-function's derivatives), `gains` (Cholesky of the regularised Quu, k and K)
and `value_update` (V_x, V_xx of the stage):

    Qx = l_x + f_x^T V'_x,  Qu = l_u + f_u^T V'_x,
    Qxx = h_xx + f_x^T V'xx f_x,  Quu = h_uu + f_u^T V'xx f_u,  Qux = h_ux + f_u^T V'xx f_x,
    k = -Quu_r^-1 Qu,  K = -Quu_r^-1 Qux_r,
    V_x  = Qx  + K^T Quu k + K^T Qu  + Qux^T k,
    V_xx = Qxx + K^T Quu K + K^T Qux + Qux^T K      (symmetrised at every stage),
    dV  += [k^T Qu, 1/2 k^T Quu k],

with h_* the Hessian blocks of V'_x^T f + l ("ddp") or l's own ("ilqr"), and
Quu_r = Quu + mu I, Qux_r = Qux (regularization "quu") or Quu_r = Quu + mu f_u^T f_u,
Qux_r = Qux + mu f_u^T f_x ("vxx", i.e. V'xx + mu I).  The value update uses the UNregularised
Quu, Qux (Tassa).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, NamedTuple

import casadi as ca
import numpy as np

# The choice lists (defined once in the lowest floor, where the config schema finds them).
from ..choices import METHODS, REGULARIZATIONS

STATUSES = ("converged", "not_certified", "max_iterations", "max_wall_time", "regularization_limit",
            "line_search_failed")
DEFAULT_ALPHAS = tuple(float(a) for a in 10.0 ** np.linspace(0.0, -3.0, 11))


@dataclass(frozen=True)
class DDPOptions:
    """Numerics of the DDP / iLQR solver (`ddp.DDPSolver`); the home of their defaults.

    The config's `solver` section uses these names; a value it does not set comes from here.
    Printing is not an option: the solver reports through callbacks (`callbacks.IterationTable`).
    """

    # "ddp": full second order, exact h terms; "ilqr": Gauss-Newton (l_xx, l_uu, l_ux).
    method: str = "ddp"
    # "quu": Quu + lambda I; "vxx": V'xx + lambda I inside Quu and Qux.
    regularization: str = "quu"
    # Iterations (each one backward pass, possibly repeated after failed factorisations, and one
    # line search); reaching it gives status "max_iterations".
    max_iterations: int = 300
    # Wall-time bound of one solve (s; None: none); past it, at the next iteration, status
    # "max_wall_time".  10 minutes: well beyond a default solve (seconds), a bound for a mistake.
    max_wall_s: float | None = 600.0
    # Stop ("converged") when the expected decrease of the full step, -(dV1 + dV2), is below this
    # (absolute, cost units) while lambda < lambda_converged.  At 1e-13 DDP stopped one Newton step
    # short of the optimum on the eye-hand problem (NLP KKT dual residual 4.6e-5 at tau 0.04); at
    # 1e-16 it takes that step (7.6e-10).
    tol_expected: float = 1e-16
    # Stop ("converged") after an accepted step with |J_old - J_new| <= tol_cost * |J_new|.
    tol_cost: float = 1e-10
    # Stop ("converged") when Tassa's normalised feed-forward size mean_k max_i |k_k,i| / (|U_k,i| + 1)
    # is below this while lambda < lambda_converged.  1e-6 stopped the eye-hand DDP with a KKT dual
    # residual of 1e-2 (the terminal weight makes Quu ~1e3 near the end, so a tiny feed-forward
    # still means a sizeable gradient).
    tol_grad: float = 1e-10
    # Initial lambda and its rate.  0: the first backward pass is unregularised, so an LQ problem
    # (convex, Quu > 0) is solved exactly by the first iteration; the schedule raises lambda only
    # after a failed factorisation or line search (from 0 straight to lambda_min).
    lambda_init: float = 0.0
    dlambda_init: float = 1.0
    # Tassa's two-level schedule (`ddp_loop.LambdaSchedule`):
    #   increase: dlambda = max(dlambda * factor, factor); lambda = max(lambda * dlambda, lambda_min)
    #   decrease: dlambda = min(dlambda / factor, 1 / factor); lambda = lambda * dlambda, or 0 if
    #             lambda <= lambda_min.
    # lambda > lambda_max after failed factorisations -> "regularization_limit"; after failed line
    # searches -> "line_search_failed".
    lambda_factor: float = 1.6
    lambda_min: float = 1e-6
    lambda_max: float = 1e10
    # The tol_expected / tol_grad tests only count while lambda is below this (a heavily regularised
    # step is small without the iterate being stationary).
    lambda_converged: float = 1e-5
    # Step lengths tried in order: 10**linspace(0, -3, 11).
    alphas: tuple[float, ...] = DEFAULT_ALPHAS
    # A step is accepted when actual / expected decrease > this (expected = -alpha (dV1 + alpha dV2);
    # if expected <= 0 the sign of the actual decrease is used, as in Tassa's code).  1e-4: an
    # Armijo-like sufficient decrease; 0 accepts any decrease.  A non-finite rollout is rejected.
    min_decrease_ratio: float = 1e-4
    # Give up ("line_search_failed") after this many consecutive iterations without an acceptable
    # step (lambda is raised after each of them).
    max_line_search_failures: int = 20
    # An initial trajectory X0 counts as a rollout of U0 when its largest defect
    # |X0[k+1] - f(X0[k], U0[k])|, |X0[0] - x0| is below feasibility_tol * (1 + max |X0|).
    feasibility_tol: float = 1e-9

    def __post_init__(self):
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


class BackwardPass(NamedTuple):
    """Result of a backward sweep; stage-first arrays.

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


def q_terms(F_i, l_z_i, h_blocks, Vx_next, Vxx_next, nx):
    """Qx (nx), Qu (nu), Qxx, Quu (symmetrised), Qux of one stage.

    F_i = [f_x f_u] (nx, nz), l_z_i = (l_x, l_u) (nz), h_blocks = (h_xx, h_uu, h_ux).  Stacking
    z = (x, u) makes Qz = l_z + F^T V'x and F^T V'xx F three matrix products.
    """
    h_xx, h_uu, h_ux = h_blocks
    Qz = l_z_i + F_i.T @ Vx_next
    S = F_i.T @ Vxx_next @ F_i  # (nz, nz) = [[fx'Vfx, fx'Vfu], [fu'Vfx, fu'Vfu]]
    Qxx = h_xx + S[:nx, :nx]
    Qux = h_ux + S[nx:, :nx]
    Quu = h_uu + S[nx:, nx:]
    return Qz[:nx], Qz[nx:], Qxx, 0.5 * (Quu + Quu.T), Qux


def regularized(Quu, Qux, mu, regularization, f_x_i, f_u_i):
    """(Quu_r, Qux_r): Quu + mu I, Qux ("quu") or Quu + mu fu^T fu, Qux + mu fu^T fx ("vxx")."""
    if mu == 0.0:
        return Quu, Qux
    if regularization == "quu":
        return Quu + mu * np.eye(Quu.shape[0]), Qux
    return Quu + mu * (f_u_i.T @ f_u_i), Qux + mu * (f_u_i.T @ f_x_i)


def gains(Quu_r, Qu, Qux_r, allow_indefinite=False):
    """(k (nu), K (nu, nx)) = -Quu_r^-1 (Qu, Qux_r) through the Cholesky factor, or None when Quu_r
    is not positive definite (with allow_indefinite: a least-squares solve instead, flagged by
    returning the solution as a third element False)."""
    rhs = np.column_stack([Qu, Qux_r])  # (nu, 1 + nx)
    try:
        L = np.linalg.cholesky(Quu_r)
    except np.linalg.LinAlgError:
        L = None
    if L is not None:
        # Quu_r = L L^T: forward and back substitution with the factor (numpy has no triangular
        # solver, so these are nu x nu solves on L and L^T); no explicit inverse.
        kK = -np.linalg.solve(L.T, np.linalg.solve(L, rhs))
        return kK[:, 0], kK[:, 1:], True
    if not allow_indefinite:
        return None
    kK = -np.linalg.lstsq(Quu_r, rhs, rcond=None)[0]
    return kK[:, 0], kK[:, 1:], False


def value_update(Qx, Qu, Qxx, Quu, Qux, k_i, K_i):
    """(V_x, V_xx (symmetrised), dV terms [k^T Qu, 1/2 k^T Quu k]) of one stage, with the
    UNregularised Quu, Qux (Tassa)."""
    Quu_k = Quu @ k_i
    Vx = Qx + K_i.T @ (Quu_k + Qu) + Qux.T @ k_i
    V = Qxx + K_i.T @ (Quu @ K_i + Qux) + Qux.T @ K_i
    return Vx, 0.5 * (V + V.T), (k_i @ Qu, 0.5 * (k_i @ Quu_k))


def _check_sweep(method: str, regularization: str, lagrangian_hessian):
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if regularization not in REGULARIZATIONS:
        raise ValueError(f"regularization must be one of {REGULARIZATIONS}, got {regularization!r}")
    if method == "ddp" and lagrangian_hessian is None:
        raise ValueError("method='ddp' needs lagrangian_hessian(k, lam)")


def _sweep_arrays(N: int, nx: int, nu: int, Vx_N, Vxx_N, return_q: bool) -> tuple:
    """The sweep's outputs, zero, with the terminal V_x and (symmetrised) V_xx in place; the Q's
    arrays when `return_q`, else None."""
    k, K = np.zeros((N, nu)), np.zeros((N, nu, nx))
    Vx, Vxx = np.zeros((N + 1, nx)), np.zeros((N + 1, nx, nx))
    Vx[N] = np.asarray(Vx_N, float).reshape(nx)
    Vxx_N = np.asarray(Vxx_N, float).reshape(nx, nx)
    Vxx[N] = 0.5 * (Vxx_N + Vxx_N.T)
    Q = None
    if return_q:
        Q = {"Qx": np.zeros((N, nx)), "Qu": np.zeros((N, nu)), "Qxx": np.zeros((N, nx, nx)),
             "Quu": np.zeros((N, nu, nu)), "Qux": np.zeros((N, nu, nx))}
    return k, K, Vx, Vxx, Q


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
    """One DDP/iLQR backward sweep over stage-first numpy arrays (the reference of both engines).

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
    _check_sweep(method, regularization, lagrangian_hessian)
    f_x, f_u = derivs["f_x"], derivs["f_u"]
    N, nx, nu = f_u.shape
    F = np.concatenate([f_x, f_u], axis=2)
    l_z = np.concatenate([derivs["l_x"], derivs["l_u"]], axis=1)
    k, K, Vx, Vxx, Q = _sweep_arrays(N, nx, nu, Vx_N, Vxx_N, return_q)
    dV, mu, ok, failed_stage = np.zeros(2), float(mu), True, None
    min_eig = math.inf if compute_min_eig else None
    for i in range(N - 1, -1, -1):
        h_blocks = ((derivs["l_xx"][i], derivs["l_uu"][i], derivs["l_ux"][i]) if method == "ilqr"
                    else lagrangian_hessian(i, Vx[i + 1]))
        Qx, Qu, Qxx, Quu, Qux = q_terms(F[i], l_z[i], h_blocks, Vx[i + 1], Vxx[i + 1], nx)
        if return_q:
            Q["Qx"][i], Q["Qu"][i], Q["Qxx"][i], Q["Quu"][i], Q["Qux"][i] = Qx, Qu, 0.5 * (Qxx + Qxx.T), Quu, Qux
        Quu_r, Qux_r = regularized(Quu, Qux, mu, regularization, f_x[i], f_u[i])
        # NaN/Inf: Cholesky fails on a NaN pivot; anything else non-finite is caught by the final
        # check.  The eigenvalue and least-squares paths need finite input.
        finite = not (compute_min_eig or allow_indefinite) or math.isfinite(
            float(Quu_r.sum() + Qu.sum() + Qux_r.sum() + Qxx.sum()))
        if compute_min_eig:
            min_eig = min(min_eig, float(np.linalg.eigvalsh(Quu_r)[0])) if finite else -math.inf
        solved = gains(Quu_r, Qu, Qux_r, allow_indefinite and finite)
        if solved is None or not solved[2]:
            ok, failed_stage = False, (i if failed_stage is None else failed_stage)
            if solved is None:
                return BackwardPass(k, K, Vx, Vxx, dV, False, min_eig, i, Q)
        k[i], K[i] = solved[0], solved[1]
        Vx[i], Vxx[i], dV_i = value_update(Qx, Qu, Qxx, Quu, Qux, k[i], K[i])
        dV += dV_i  # elementwise: dV[0] += k^T Qu, dV[1] += 1/2 k^T Quu k
    ok = ok and math.isfinite(float(Vx.sum() + Vxx.sum() + dV.sum() + k.sum() + K.sum()))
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


def feedforward_norm(k: np.ndarray, U: np.ndarray) -> float:
    """Tassa's normalised feed-forward size: mean over stages of max_i |k_i| / (|u_i| + 1)."""
    return float(np.mean(np.max(np.abs(k) / (np.abs(U) + 1.0), axis=1)))
