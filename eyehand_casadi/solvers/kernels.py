"""The compiled DDP iteration's per-stage kernels, as CasADi SX functions (see solvers.ddp_compiled):
`linearize`, `sweep_step` (one step of the backward recursion with an unrolled Cholesky
factorisation), `terminal` and `rollout_step`; `dense_iteration_kernels` for a problem that
supplies f's derivatives (the full belief)."""
from __future__ import annotations

import casadi as ca

from ..local_models import cost_derivative_function, dynamics_derivatives
from .common import METHODS, REGULARIZATIONS


KERNELS = ("linearize", "sweep_step", "terminal", "rollout_step")


# ------------------------------------------------------------------------------------------------
# The per-stage kernels (symbolic)
# ------------------------------------------------------------------------------------------------
def sx_model_costs(problem):
    """problem.l, lf as SX functions (expanded from MX when possible), else None."""
    return sx_model(problem, ("l", "lf"))


def sx_model(problem, names=("f", "l", "lf")):
    """problem.f, l, lf as SX functions (expanded from MX when possible), else None."""
    out = []
    for name in names:
        fn = getattr(problem, name)
        if fn.is_a("SXFunction"):
            out.append(fn)
            continue
        try:
            out.append(fn.expand())
        except Exception:  # e.g. MX operations without an SX form
            return None
    return out


def _cholesky(A, n):
    """Unrolled Cholesky A = L L^T of a symmetric n x n SX matrix: rows of L, the reciprocals of
    its diagonal, and the pivots a_jj - sum_k L_jk^2 (the factorisation fails where one is not > 0)."""
    L = [[None] * n for _ in range(n)]
    inv = [None] * n
    pivots = []
    for j in range(n):
        s = A[j, j]
        for m in range(j):
            s = s - L[j][m] * L[j][m]
        pivots.append(s)
        L[j][j] = ca.sqrt(s)
        inv[j] = 1.0 / L[j][j]
        for i in range(j + 1, n):
            t = A[i, j]
            for m in range(j):
                t = t - L[i][m] * L[j][m]
            L[i][j] = t * inv[j]
    return L, inv, pivots


def _chol_solve(L, inv, B, n):
    """(L L^T)^-1 B by forward and back substitution (B: n x m SX)."""
    cols = []
    for c in range(B.size2()):
        y = [None] * n
        for i in range(n):
            t = B[i, c]
            for j in range(i):
                t = t - L[i][j] * y[j]
            y[i] = t * inv[i]
        xs = [None] * n
        for i in range(n - 1, -1, -1):
            t = y[i]
            for j in range(i + 1, n):
                t = t - L[j][i] * xs[j]
            xs[i] = t * inv[i]
        cols.append(ca.vertcat(*xs))
    return ca.horzcat(*cols)


def _symmetric_from_lower(M, n):
    """The symmetric n x n SX matrix whose lower triangle is that of M (upper entries unused)."""
    S = ca.SX.zeros(n, n)
    for j in range(n):
        for i in range(j, n):
            S[i, j] = M[i, j]
            S[j, i] = M[i, j]
    return S


class KernelLayout:
    """Sparsity patterns and offsets of the per-stage data vector d of `linearize`:
    d = [nonzeros of F (sp_F), l_z (nz), nonzeros of tril(l_zz) on sp_H, nonzeros of T (sp_T),
    (x_k, u_k) (n_xu = nz when the sweep evaluates the second-order term itself, else 0)]."""

    def __init__(self, nx, nu, sp_F, sp_H, sp_T, n_xu=0):
        self.nx, self.nu, self.nz = nx, nu, nx + nu
        self.sp_F, self.sp_H, self.sp_T = sp_F, sp_H, sp_T
        self.nF, self.nH = sp_F.nnz(), sp_H.nnz()
        self.nT = sp_T.nnz() if sp_T is not None else 0
        self.o_F = 0
        self.o_lz = self.o_F + self.nF
        self.o_H = self.o_lz + self.nz
        self.o_T = self.o_H + self.nH
        self.o_xu = self.o_T + self.nT
        self.n_xu = n_xu
        self.nd = self.o_xu + n_xu
        self.dense_products = False  # True: the driver forms F^T V'xx F (F dense), kernel input 6


def _nz(M):
    v = M.nonzeros()
    return ca.vertcat(*v) if len(v) else ca.SX(0, 1)


def iteration_kernels(problem, method: str = "ddp", regularization: str = "quu", value_update: str | None = None,
                      fold_constants: bool = True) -> tuple[dict[str, ca.Function], KernelLayout] | None:
    """The per-stage kernels of the compiled iteration (symbolic SX) and the layout of their data,
    or None when the problem's f, l, lf have no SX form.

    regularization: "quu" (Quu_r = Quu + mu_quu I; the kernel ignores mu_vxx) or "vxx"
        (Quu_r = Quu + mu_vxx fu^T fu, Qux_r = Qux + mu_vxx fu^T fx; it ignores mu_quu).
    value_update: "tassa" forms V_xx as the reference writes it,
        Qxx + K^T Quu K + K^T Qux + Qux^T K;  "reduced" (regularization "quu" only) uses
        Qux = -Quu_r K to write the same matrix as  Qxx - K^T (Quu + 2 mu_quu I) K  (equal in
        exact arithmetic, ~40% fewer operations in the sweep's largest term).  Default: "reduced"
        for "quu", "tassa" for "vxx".
    fold_constants: entries of the data that are constants of the model (e.g. the unit entries of
        f_x, a constant l_uu) are built into the sweep kernel instead of read from the data.
    """
    if regularization not in REGULARIZATIONS:
        raise ValueError(f"regularization must be one of {REGULARIZATIONS}, got {regularization!r}")
    if value_update is None:
        value_update = "reduced" if regularization == "quu" else "tassa"
    if value_update == "reduced" and regularization != "quu":
        raise ValueError("value_update='reduced' holds for regularization 'quu' only")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if {"f", "f_jacobian", "f_hessian"} <= set(problem.supplied):
        if sx_model_costs(problem) is None:
            return None
        return dense_iteration_kernels(problem, method, regularization, value_update)
    sx = sx_model(problem)
    if sx is None:
        return None
    f, l, lf = sx
    nx, nu = problem.nx, problem.nu
    kern, lay, data = _linearize_kernel(f, l, nx, nu, method, problem.supplied.get("l_local"),
                                        problem.supplied.get("f_local"))
    kern["sweep_step"] = _sweep_kernel(lay, data, regularization, value_update, fold_constants)
    kern["terminal"] = _terminal_kernel(lf, nx)
    kern["rollout_step"] = _rollout_kernel(f, l, nx, nu)
    return kern, lay


def _linearize_kernel(f, l, nx, nu, method, l_local=None, f_local=None):
    """The `linearize` kernel (x, u) -> (f, d), the layout of d, and d as SX of (x, u); l's
    derivatives through its local model `l_local`, f's through `f_local`, when the problem
    supplies them (f's value, the kernel's output f, is f itself)."""
    kern = {}
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", nu)
    lam = ca.SX.sym("lam", nx) if method == "ddp" else None
    f_val = f(x, u)
    F, H_f = dynamics_derivatives(f_val, x, u, lam, f_local)
    l_z, l_zz = cost_derivative_function(l, l_local)(x, u)
    H_l = ca.tril(l_zz)
    if method == "ddp":
        H_lag = ca.tril(H_f)  # l's part is constant in lam: T does not see it
        sp_H = H_lag.sparsity().unite(H_l.sparsity())
        T = ca.jacobian(_nz(ca.project(H_lag, sp_H)), lam)  # constant in lam: h_zz is linear in lam
        sp_T, T_nz = T.sparsity(), _nz(T)
    else:
        sp_H, sp_T, T_nz = H_l.sparsity(), None, ca.SX(0, 1)
    lay = KernelLayout(nx, nu, F.sparsity(), sp_H, sp_T)
    data = ca.vertcat(_nz(F), l_z, _nz(ca.project(H_l, sp_H)), T_nz)
    assert data.numel() == lay.nd
    # Common subexpressions merged (CasADi's cse): the derivatives' graphs repeat parts of f's (and,
    # with a local model, the closed form at the bar point repeats f's own evaluation, set equal by
    # substitution), and the C compiler does not merge calls of erf, exp or log.  Identical
    # expressions evaluate identically, so the kernel's results are unchanged.
    out = ca.cse([ca.densify(f_val), data])
    kern["linearize"] = ca.Function("linearize", [x, u], out, ["x", "u"], ["f", "d"])
    return kern, lay, data


def _sweep_kernel(lay, data, regularization, value_update, fold_constants):
    """One step of the backward recursion (q_terms, gains, value_update of `common`)."""
    nx, nu, nz = lay.nx, lay.nu, lay.nz
    Vx1 = ca.SX.sym("Vx_next", nx)
    Vxx1 = ca.SX.sym("Vxx_next", nx, nx)
    dV = ca.SX.sym("dV_in", 2)
    d = ca.SX.sym("d", lay.nd)
    mu_q = ca.SX.sym("mu_quu")
    mu_v = ca.SX.sym("mu_vxx")
    if fold_constants:  # constant entries of the data become constants of the kernel
        d_used = ca.vertcat(*[data[i] if data[i].is_constant() else d[i] for i in range(lay.nd)])
    else:
        d_used = d
    d_sym, d = d, d_used
    Fm = ca.SX(lay.sp_F, d[lay.o_F: lay.o_F + lay.nF])
    f_x, f_u = Fm[:, :nx], Fm[:, nx:]
    lz = d[lay.o_lz: lay.o_lz + nz]
    hn = d[lay.o_H: lay.o_H + lay.nH]
    if lay.nT:
        hn = hn + ca.mtimes(ca.SX(lay.sp_T, d[lay.o_T: lay.o_T + lay.nT]), Vx1)
    H = ca.densify(ca.SX(lay.sp_H, hn))  # lower triangle of h_zz (ddp) or l_zz (ilqr)
    # q_terms
    Qz = lz + ca.mtimes(Fm.T, Vx1)
    S = ca.mtimes(Fm.T, ca.mtimes(Vxx1, Fm))  # only the entries used below are evaluated
    Qx, Qu = Qz[:nx], Qz[nx:]
    Qxx = _symmetric_from_lower(H[:nx, :nx] + S[:nx, :nx], nx)
    Qux = ca.densify(H[nx:, :nx] + S[nx:, :nx])
    Quu = _symmetric_from_lower(H[nx:, nx:] + S[nx:, nx:], nu)
    # regularized, gains
    if regularization == "quu":
        Quu_r, Qux_r = Quu + mu_q * ca.SX.eye(nu), Qux
    else:
        Quu_r = Quu + mu_v * ca.densify(ca.mtimes(f_u.T, f_u))
        Qux_r = Qux + mu_v * ca.densify(ca.mtimes(f_u.T, f_x))
    Lc, inv, pivots = _cholesky(Quu_r, nu)
    fail = ca.SX(0)
    for p in pivots:
        fail = fail + (1 - (p > 0))
    kK = -_chol_solve(Lc, inv, ca.horzcat(Qu, Qux_r), nu)
    kk, KK = kK[:, 0], kK[:, 1:]
    # value_update
    Quu_k = ca.mtimes(Quu, kk)
    Vx = Qx + ca.mtimes(KK.T, Quu_k + Qu) + ca.mtimes(Qux.T, kk)
    if value_update == "tassa":
        V = Qxx + ca.mtimes(KK.T, ca.mtimes(Quu, KK) + Qux) + ca.mtimes(Qux.T, KK)
    elif value_update == "reduced":
        V = Qxx - ca.mtimes(KK.T, ca.mtimes(Quu + 2 * mu_q * ca.SX.eye(nu), KK))
    else:
        raise ValueError(f"value_update must be 'tassa' or 'reduced', got {value_update!r}")
    Vxx = _symmetric_from_lower(V, nx)
    dV_new = ca.vertcat(dV[0] + ca.dot(kk, Qu), dV[1] + 0.5 * ca.dot(kk, Quu_k))
    return ca.Function(
        "sweep_step", [Vx1, Vxx1, dV, d_sym, mu_q, mu_v],
        [ca.densify(Vx), Vxx, dV_new, ca.densify(kk), ca.densify(KK.T), fail, Quu],
        ["Vx_next", "Vxx_next", "dV_in", "d", "mu_quu", "mu_vxx"], ["Vx", "Vxx", "dV", "k", "Kt", "fail", "Quu"],
    )


def _terminal_kernel(lf, nx):
    """lf, lf_x, lf_xx at x_N."""
    xN = ca.SX.sym("xN", nx)
    lf_val = lf(xN)
    lf_xx, lf_x = ca.hessian(lf_val, xN)
    return ca.Function("terminal", [xN], [lf_val, ca.densify(lf_x), ca.densify(lf_xx)],
                       ["x"], ["lf", "lf_x", "lf_xx"])


def _rollout_kernel(f, l, nx, nu):
    """One step of the closed-loop rollout: u = U + alpha k + K (x - X), x' = f(x, u), l(x, u)."""
    xs = ca.SX.sym("x", nx)
    uref = ca.SX.sym("uref", nu)
    ks = ca.SX.sym("k", nu)
    Kt = ca.SX.sym("Kt", nx, nu)  # K_k^T column-major = K_k row-major (stage-first numpy)
    xref = ca.SX.sym("xref", nx)
    alpha = ca.SX.sym("alpha")
    us = (alpha * ks + uref) + ca.mtimes(Kt.T, xs - xref)
    return ca.Function(
        "rollout_step", [xs, uref, ks, Kt, xref, alpha], [f(xs, us), us, l(xs, us)],
        ["x", "uref", "k", "Kt", "xref", "alpha"], ["x_next", "u", "l"],
    )


def _gains_function(nu: int, nx: int) -> ca.Function:
    """SX helper of the dense sweep: the regularised Quu's unrolled Cholesky factorisation, the
    gains k = -Quu_r^-1 Qu, K = -Quu_r^-1 Qux_r and the count of pivots that are not > 0."""
    Quu = ca.SX.sym("Quu", nu, nu)
    Qu = ca.SX.sym("Qu", nu)
    Qux_r = ca.SX.sym("Qux_r", nu, nx)
    Quu_r = _symmetric_from_lower(Quu, nu)
    Lc, inv, pivots = _cholesky(Quu_r, nu)
    fail = ca.SX(0)
    for p in pivots:
        fail = fail + (1 - (p > 0))
    kK = -_chol_solve(Lc, inv, ca.horzcat(Qu, Qux_r), nu)
    return ca.Function("sweep_gains", [Quu, Qu, Qux_r], [kK[:, 0], kK[:, 1:], fail])


def dense_iteration_kernels(problem, method: str, regularization: str, value_update: str
                            ) -> tuple[dict[str, ca.Function], KernelLayout]:
    """The kernels of `iteration_kernels` for a problem whose f comes with supplied derivatives
    (problem.supplied, e.g. the full covariance, nx = 122), in a form that stays small:

    * the second-order term is evaluated inside the sweep, h_zz(V'_x) = the supplied Hessian of
      lam^T f at lam = V'_x (a Hessian-vector contraction, exact DDP) plus l_zz, instead of the
      linear map T (whose nonzeros grow as nx^3: ~600 thousand per stage here); the data vector
      carries (x_k, u_k) for it;
    * F is stored dense and F^T V'xx F (~2.5 million multiply-adds per stage at nx = 122) is formed
      by the C driver (`congruence`: contiguous, vectorisable loops, the lower triangle only) and
      handed to the sweep kernel as an extra input; the rest of its algebra (the value update) is
      MX matrix products, generated as loops rather than unrolled scalar code;
    * f, its Jacobian and Hessian are the supplied functions (matrix-level MX), called, so the
      generated file holds each once.
    """
    sup = problem.supplied
    f_val, f_hess = sup["f"], sup["f_hessian"]
    l, lf = sx_model_costs(problem)
    kern = {}
    kern["linearize"], lay = _dense_linearize(problem, method, l)
    kern["sweep_step"] = _dense_sweep(lay, method, regularization, value_update, f_hess)
    kern["terminal"], kern["rollout_step"] = _dense_terminal_and_rollout(f_val, l, lf, problem.nx, problem.nu)
    return kern, lay


def _dense_linearize(problem, method: str, l) -> tuple[ca.Function, KernelLayout]:
    """The dense `linearize` kernel (MX around the supplied functions; l's derivatives by SX AD)
    and the layout of its data vector."""
    f_val, f_jac = problem.supplied["f"], problem.supplied["f_jacobian"]
    nx, nu = problem.nx, problem.nu
    nz = nx + nu
    xs_, us_ = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
    l_z, l_zz = cost_derivative_function(l, problem.supplied.get("l_local"))(xs_, us_)
    H_l = ca.tril(l_zz)
    cost_derivatives = ca.Function("cost_derivatives", [xs_, us_], [l_z, _nz(H_l)])
    M = ca.MX
    x, u = M.sym("x", nx), M.sym("u", nu)
    F = ca.densify(ca.horzcat(*f_jac(x, u)))  # dense (column-major) for the driver's F^T V'xx F
    l_z, H_l_nz = cost_derivatives(x, u)
    lay = KernelLayout(nx, nu, F.sparsity(), H_l.sparsity(), None, n_xu=nz if method == "ddp" else 0)
    lay.dense_products = True
    data = [F.nz[:], l_z, H_l_nz] + ([x, u] if method == "ddp" else [])
    return ca.Function("linearize", [x, u], [ca.densify(f_val(x, u)), ca.vertcat(*data)], ["x", "u"], ["f", "d"]), lay


def _dense_sweep(lay: KernelLayout, method: str, regularization: str, value_update: str, f_hess) -> ca.Function:
    """One step of the backward recursion (MX), F^T V'xx F an input formed by the driver."""
    nx, nu = lay.nx, lay.nu
    nz = nx + nu
    M = ca.MX
    Vx1, Vxx1, dV = M.sym("Vx_next", nx), M.sym("Vxx_next", nx, nx), M.sym("dV_in", 2)
    d, mu_q, mu_v = M.sym("d", lay.nd), M.sym("mu_quu"), M.sym("mu_vxx")
    Fm = M(lay.sp_F, d[lay.o_F: lay.o_F + lay.nF])
    fx, fu = Fm[:, :nx], Fm[:, nx:]
    lz = d[lay.o_lz: lay.o_lz + nz]
    Hl = ca.densify(M(lay.sp_H, d[lay.o_H: lay.o_H + lay.nH]))
    Hzz = Hl + Hl.T - ca.diag(ca.diag(Hl))
    if method == "ddp":
        xk, uk = d[lay.o_xu: lay.o_xu + nx], d[lay.o_xu + nx: lay.o_xu + nz]
        h_xx, h_uu, h_ux = f_hess(xk, uk, Vx1)
        Hzz = Hzz + ca.blockcat([[h_xx, h_ux.T], [h_ux, h_uu]])
    FtVF = M.sym("FtVF", nz, nz)  # F^T V'xx F, formed by the driver (`congruence`, symmetric)
    Qz = lz + ca.mtimes(Fm.T, Vx1)
    Qzz = Hzz + FtVF
    Qx, Qu = Qz[:nx], Qz[nx:]
    Qxx, Qux, Quu = Qzz[:nx, :nx], Qzz[nx:, :nx], Qzz[nx:, nx:]
    if regularization == "quu":
        Quu_r, Qux_r = Quu + mu_q * M.eye(nu), Qux
    else:
        Quu_r = Quu + mu_v * ca.mtimes(fu.T, fu)
        Qux_r = Qux + mu_v * ca.mtimes(fu.T, fx)
    kk, KK, fail = _gains_function(nu, nx)(Quu_r, Qu, Qux_r)
    Quu_k = ca.mtimes(Quu, kk)
    Vx = Qx + ca.mtimes(KK.T, Quu_k + Qu) + ca.mtimes(Qux.T, kk)
    if value_update == "tassa":
        KtQux = ca.mtimes(KK.T, Qux)
        V = Qxx + ca.mtimes(KK.T, ca.mtimes(Quu, KK)) + KtQux + KtQux.T
    else:
        V = Qxx - ca.mtimes(KK.T, ca.mtimes(Quu + 2 * mu_q * M.eye(nu), KK))
    Vxx = 0.5 * (V + V.T)
    dV_new = ca.vertcat(dV[0] + ca.dot(kk, Qu), dV[1] + 0.5 * ca.dot(kk, Quu_k))
    return ca.Function(
        "sweep_step", [Vx1, Vxx1, dV, d, mu_q, mu_v, FtVF],
        [Vx, Vxx, dV_new, kk, KK.T, fail, Quu],
        ["Vx_next", "Vxx_next", "dV_in", "d", "mu_quu", "mu_vxx", "FtVF"],
        ["Vx", "Vxx", "dV", "k", "Kt", "fail", "Quu"],
    )


def _dense_terminal_and_rollout(f_val, l, lf, nx: int, nu: int) -> tuple[ca.Function, ca.Function]:
    """The terminal cost's derivatives (sparse SX, densified by a loop) and the closed-loop rollout."""
    M = ca.MX
    xN = ca.SX.sym("xN", nx)
    lfv = lf(xN)
    lf_xx, lf_x = ca.hessian(lfv, xN)
    terminal_sx = ca.Function("terminal_derivatives", [xN], [lfv, lf_x, lf_xx])
    xNm = M.sym("xN", nx)
    terminal = ca.Function("terminal", [xNm], [ca.densify(v) for v in terminal_sx(xNm)], ["x"], ["lf", "lf_x", "lf_xx"])
    xs, uref, ks = M.sym("x", nx), M.sym("uref", nu), M.sym("k", nu)
    Kt, xref, alpha = M.sym("Kt", nx, nu), M.sym("xref", nx), M.sym("alpha")
    us = (alpha * ks + uref) + ca.mtimes(Kt.T, xs - xref)
    rollout = ca.Function("rollout_step", [xs, uref, ks, Kt, xref, alpha], [f_val(xs, us), us, l(xs, us)],
                          ["x", "uref", "k", "Kt", "xref", "alpha"], ["x_next", "u", "l"])
    return terminal, rollout
