"""DDP's forward pass: the closed-loop rollout u_k = U_k + alpha k_k + K_k (x_k - X_k),
x_{k+1} = f(x_k, u_k) of an `OptimalControlProblem`, as one CasADi map over the stages."""
from __future__ import annotations

import math

import casadi as ca
import numpy as np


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
