"""The DDP/iLQR iteration compiled: linearisation, backward recursion and rollout in C.

`eyehand_casadi.solvers.common` holds the readable numpy implementation (`backward_pass`, a
per-stage Python loop), the reference this module is tested against.  Its cost is Python's
per-stage overhead, not arithmetic (nx = 24, nu = 6: ~50-85 us per stage in Python against a few
microseconds of arithmetic).  Here one iteration is three calls into C:

* `linearize` (kernel per stage): everything the backward pass needs that does not depend on the
  sweep, as one vector of nonzeros per stage: the nonzeros of F = [f_x f_u] (structural sparsity
  kept: f_x is mostly the identity), l_z = (l_x, l_u), the lower triangle of l_zz, and for DDP
  the nonzeros of the linear map T with  tril(h_zz(lam)) = tril(l_zz) + T lam,  the second
  derivatives of f that the sweep contracts with its own V'_x (exact DDP, no per-stage Hessian
  call inside the recursion).  Also f(x_k, u_k) (for the defect of an infeasible start).
* `sweep_step` (kernel per stage): one step of the recursion of `common.backward_pass` with the
  regularisation mu as an input (one kernel per regularisation: Quu + mu I, or Quu + mu fu^T fu
  and Qux + mu fu^T fx), an unrolled Cholesky factorisation of the regularised Quu, and a flag
  per stage when a pivot is not > 0 (NaN included).  The value update is Tassa's (the
  unregularised Quu, Qux); for "quu" it is written, using Qux = -Quu_r K, as the equal
  Qxx - K^T (Quu + 2 mu I) K, which halves the sweep's largest term.  Symmetric blocks (Qxx, Quu,
  V_xx) are formed from their lower triangles, so they are symmetric by construction (the
  reference symmetrises; the two differ by rounding).  The F^T V'xx F products use F's sparsity
  and the model's constant entries (e.g. the unit entries of f_x) are folded into the kernel.
* `rollout_step` (kernel per stage): u = U + alpha k + K (x - X), x' = f(x, u), l(x, u).

The kernels are CasADi SX functions generated to C with `eyehand_casadi.codegen` (one library per
problem and method, cached on disk, independent of N).  The loops over the stages are a small
hand-written C driver (`DRIVER_SOURCE`, compiled once and cached the same way) that calls the
generated kernels through their C entry points: it walks the stages in place in stage-first
arrays (no copies, no CasADi virtual machine per stage) and stops the backward sweep at the first
failed factorisation, like the reference.  Python reaches the driver through ctypes.

A problem that supplies f's derivatives (`OptimalControlProblem.supplied`, e.g. the full
covariance belief, nx = 122) gets the kernels of `dense_iteration_kernels` instead: the same
signatures and driver, the second-order term evaluated inside the sweep as the supplied Hessian of
lam^T f at lam = V'_x (T would have ~600 thousand nonzeros per stage), and the sweep's dense
algebra as matrix products generated as loops.

Where the compiled path does not reproduce the reference by itself -- the certificate pass with an
indefinite Quu (`allow_indefinite`, a least-squares solve at the failing stages), or the minimum
eigenvalue of a vxx-regularised Quu -- `CompiledIteration.backward` calls the numpy reference.
"""
from __future__ import annotations

import ctypes
import hashlib
import json
import math
import os
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from ..codegen import CodegenOptions, compile_functions, compiler_identity, default_cache_dir, sha256_file
from ..io import write_bytes_atomic
from .common import METHODS, REGULARIZATIONS, BackwardPass, LagrangianHessian, backward_pass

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
    kern, lay, data = _linearize_kernel(f, l, nx, nu, method)
    kern["sweep_step"] = _sweep_kernel(lay, data, regularization, value_update, fold_constants)
    kern["terminal"] = _terminal_kernel(lf, nx)
    kern["rollout_step"] = _rollout_kernel(f, l, nx, nu)
    return kern, lay


def _linearize_kernel(f, l, nx, nu, method):
    """The `linearize` kernel (x, u) -> (f, d), the layout of d, and d as SX of (x, u)."""
    kern = {}
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", nu)
    z = ca.vertcat(x, u)
    f_val = f(x, u)
    l_val = l(x, u)
    F = ca.jacobian(f_val, z)
    l_z = ca.densify(ca.gradient(l_val, z))
    H_l = ca.tril(ca.hessian(l_val, z)[0])
    if method == "ddp":
        lam = ca.SX.sym("lam", nx)
        H_lag = ca.tril(ca.hessian(ca.dot(lam, f_val) + l_val, z)[0])
        sp_H = H_lag.sparsity().unite(H_l.sparsity())
        T = ca.jacobian(_nz(ca.project(H_lag, sp_H)), lam)  # constant in lam: h_zz is linear in lam
        sp_T, T_nz = T.sparsity(), _nz(T)
    else:
        sp_H, sp_T, T_nz = H_l.sparsity(), None, ca.SX(0, 1)
    lay = KernelLayout(nx, nu, F.sparsity(), sp_H, sp_T)
    data = ca.vertcat(_nz(F), l_z, _nz(ca.project(H_l, sp_H)), T_nz)
    assert data.numel() == lay.nd
    kern["linearize"] = ca.Function("linearize", [x, u], [ca.densify(f_val), data], ["x", "u"], ["f", "d"])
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
    f_val, f_jac, f_hess = sup["f"], sup["f_jacobian"], sup["f_hessian"]
    l, lf = sx_model_costs(problem)
    nx, nu = problem.nx, problem.nu
    nz = nx + nu
    kern = {}
    # --- linearisation (MX around the supplied functions; l's derivatives by SX AD) ------------------
    xs_, us_ = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
    lv = l(xs_, us_)
    zs_ = ca.vertcat(xs_, us_)
    H_l = ca.tril(ca.hessian(lv, zs_)[0])
    cost_derivatives = ca.Function("cost_derivatives", [xs_, us_], [ca.densify(ca.gradient(lv, zs_)), _nz(H_l)])
    M = ca.MX
    x, u = M.sym("x", nx), M.sym("u", nu)
    F = ca.densify(ca.horzcat(*f_jac(x, u)))  # dense (column-major) for the driver's F^T V'xx F
    l_z, H_l_nz = cost_derivatives(x, u)
    lay = KernelLayout(nx, nu, F.sparsity(), H_l.sparsity(), None, n_xu=nz if method == "ddp" else 0)
    lay.dense_products = True
    data = [F.nz[:], l_z, H_l_nz] + ([x, u] if method == "ddp" else [])
    kern["linearize"] = ca.Function("linearize", [x, u], [ca.densify(f_val(x, u)), ca.vertcat(*data)],
                                    ["x", "u"], ["f", "d"])
    # --- one step of the backward recursion (MX) ----------------------------------------------------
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
    kern["sweep_step"] = ca.Function(
        "sweep_step", [Vx1, Vxx1, dV, d, mu_q, mu_v, FtVF],
        [Vx, Vxx, dV_new, kk, KK.T, fail, Quu],
        ["Vx_next", "Vxx_next", "dV_in", "d", "mu_quu", "mu_vxx", "FtVF"],
        ["Vx", "Vxx", "dV", "k", "Kt", "fail", "Quu"],
    )
    # --- terminal cost (sparse SX, densified by a loop) and the closed-loop rollout ------------------
    xN = ca.SX.sym("xN", nx)
    lfv = lf(xN)
    lf_xx, lf_x = ca.hessian(lfv, xN)
    terminal_sx = ca.Function("terminal_derivatives", [xN], [lfv, lf_x, lf_xx])
    xNm = M.sym("xN", nx)
    kern["terminal"] = ca.Function("terminal", [xNm], [ca.densify(v) for v in terminal_sx(xNm)],
                                   ["x"], ["lf", "lf_x", "lf_xx"])
    xs, uref, ks = M.sym("x", nx), M.sym("uref", nu), M.sym("k", nu)
    Kt, xref, alpha = M.sym("Kt", nx, nu), M.sym("xref", nx), M.sym("alpha")
    us = (alpha * ks + uref) + ca.mtimes(Kt.T, xs - xref)
    kern["rollout_step"] = ca.Function(
        "rollout_step", [xs, uref, ks, Kt, xref, alpha], [f_val(xs, us), us, l(xs, us)],
        ["x", "uref", "k", "Kt", "xref", "alpha"], ["x_next", "u", "l"],
    )
    return kern, lay


# ------------------------------------------------------------------------------------------------
# The C driver: loops over the stages, calling the generated kernels
# ------------------------------------------------------------------------------------------------
DRIVER_SOURCE = r"""
/* Stage loops of the compiled DDP iteration (eyehand_casadi.solvers.ddp_compiled).
   Kernels are CasADi-generated C functions; arrays are stage-first, row-major. */
#include <string.h>
typedef long long int casadi_int;
typedef int (*kernel_t)(const double** arg, double** res, casadi_int* iw, double* w, int mem);

int ehc_driver_version(void) { return 2; }

int ehc_linearize(kernel_t lin, kernel_t term, int N, int nx, int nu, int nd,
                  const double* X, const double* U, double* F, double* D,
                  double* lf, double* lfx, double* lfxx,
                  const double** arg, double** res, casadi_int* iw, double* w) {
  for (int i = 0; i < N; ++i) {
    arg[0] = X + (size_t)i * nx; arg[1] = U + (size_t)i * nu;
    res[0] = F + (size_t)i * nx; res[1] = D + (size_t)i * nd;
    if (lin(arg, res, iw, w, 0)) return 1;
  }
  arg[0] = X + (size_t)N * nx;
  res[0] = lf; res[1] = lfx; res[2] = lfxx;
  if (term(arg, res, iw, w, 0)) return 1;
  return 0;
}

/* Backward sweep, stages N-1 .. 0.  Returns -1 when every factorisation succeeded, the stage of
   the first failed one (the sweep stops there; stages <= it are zeroed, as in the reference), or
   -2 when a kernel reported an error. */
/* S = F^T V F (nz x nz, column-major) for the dense F (nx x nz, column-major) at the start of a
   stage's data and a symmetric V (nx x nx); W = V F.  Axpy form for W (contiguous, vectorised) and
   the lower triangle of S as dot products with four partial sums, mirrored. */
#if defined(__GNUC__) && !defined(__clang__)
__attribute__((optimize("O3")))
#endif
static void congruence(int nx, int nz, const double* F, const double* V, double* W, double* S) {
  for (int c = 0; c < nz; ++c) {
    double* wc = W + (size_t)c * nx;
    const double* fc = F + (size_t)c * nx;
    memset(wc, 0, nx * sizeof(double));
    for (int q = 0; q < nx; ++q) {
      const double f = fc[q];
      if (f == 0.0) continue;
      const double* vq = V + (size_t)q * nx;
      for (int r = 0; r < nx; ++r) wc[r] += f * vq[r];
    }
  }
  for (int i = 0; i < nz; ++i) {
    const double* fi = F + (size_t)i * nx;
    for (int j = 0; j <= i; ++j) {
      const double* wj = W + (size_t)j * nx;
      double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
      int r = 0;
      for (; r + 3 < nx; r += 4) {
        s0 += fi[r] * wj[r]; s1 += fi[r + 1] * wj[r + 1];
        s2 += fi[r + 2] * wj[r + 2]; s3 += fi[r + 3] * wj[r + 3];
      }
      for (; r < nx; ++r) s0 += fi[r] * wj[r];
      S[i + (size_t)j * nz] = S[j + (size_t)i * nz] = (s0 + s1) + (s2 + s3);
    }
  }
}

/* The sweep; with W, S given (the dense kernels), F^T V'xx F of each stage is formed here (from
   the dense F at the start of its data) and passed to the kernel as its input 6. */
static int sweep(kernel_t step, int N, int nx, int nu, int nd,
                 const double* D, const double* lfx, const double* lfxx, const double* mu,
                 double* Vx, double* Vxx, double* dV, double* k, double* K, double* Quu,
                 double* W, double* S,
                 const double** arg, double** res, casadi_int* iw, double* w) {
  const size_t nxx = (size_t)nx * nx, nux = (size_t)nu * nx, nuu = (size_t)nu * nu;
  double dv[2] = {0.0, 0.0}, dvn[2], fail = 0.0;
  memcpy(Vx + (size_t)N * nx, lfx, nx * sizeof(double));
  double* VN = Vxx + (size_t)N * nxx;
  for (int r = 0; r < nx; ++r)
    for (int c = 0; c < nx; ++c) VN[r * nx + c] = 0.5 * (lfxx[r * nx + c] + lfxx[c * nx + r]);
  for (int i = N - 1; i >= 0; --i) {
    arg[0] = Vx + (size_t)(i + 1) * nx; arg[1] = Vxx + (size_t)(i + 1) * nxx; arg[2] = dv;
    arg[3] = D + (size_t)i * nd; arg[4] = mu; arg[5] = mu + 1;
    if (S) {
      congruence(nx, nx + nu, D + (size_t)i * nd, Vxx + (size_t)(i + 1) * nxx, W, S);
      arg[6] = S;
    }
    res[0] = Vx + (size_t)i * nx; res[1] = Vxx + (size_t)i * nxx; res[2] = dvn;
    res[3] = k + (size_t)i * nu; res[4] = K + (size_t)i * nux; res[5] = &fail; res[6] = Quu + (size_t)i * nuu;
    if (step(arg, res, iw, w, 0)) return -2;
    if (fail != 0.0) {
      memset(Vx, 0, (size_t)(i + 1) * nx * sizeof(double));
      memset(Vxx, 0, (size_t)(i + 1) * nxx * sizeof(double));
      memset(k, 0, (size_t)(i + 1) * nu * sizeof(double));
      memset(K, 0, (size_t)(i + 1) * nux * sizeof(double));
      dV[0] = dv[0]; dV[1] = dv[1];
      return i;
    }
    dv[0] = dvn[0]; dv[1] = dvn[1];
  }
  dV[0] = dv[0]; dV[1] = dv[1];
  return -1;
}

int ehc_sweep(kernel_t step, int N, int nx, int nu, int nd,
              const double* D, const double* lfx, const double* lfxx, const double* mu,
              double* Vx, double* Vxx, double* dV, double* k, double* K, double* Quu,
              const double** arg, double** res, casadi_int* iw, double* w) {
  return sweep(step, N, nx, nu, nd, D, lfx, lfxx, mu, Vx, Vxx, dV, k, K, Quu, 0, 0, arg, res, iw, w);
}

int ehc_sweep_dense(kernel_t step, int N, int nx, int nu, int nd,
                    const double* D, const double* lfx, const double* lfxx, const double* mu,
                    double* Vx, double* Vxx, double* dV, double* k, double* K, double* Quu,
                    double* W, double* S,
                    const double** arg, double** res, casadi_int* iw, double* w) {
  return sweep(step, N, nx, nu, nd, D, lfx, lfxx, mu, Vx, Vxx, dV, k, K, Quu, W, S, arg, res, iw, w);
}

/* Closed-loop rollout from x0: X (N+1, nx) with X[0] = x0, U (N, nu), L (N), lf. */
int ehc_rollout(kernel_t step, kernel_t term, int N, int nx, int nu,
                const double* x0, const double* Xref, const double* Uref, const double* k,
                const double* K, const double* alpha,
                double* X, double* U, double* L, double* lf,
                const double** arg, double** res, casadi_int* iw, double* w) {
  memcpy(X, x0, nx * sizeof(double));
  for (int i = 0; i < N; ++i) {
    arg[0] = X + (size_t)i * nx; arg[1] = Uref + (size_t)i * nu; arg[2] = k + (size_t)i * nu;
    arg[3] = K + (size_t)i * nu * nx; arg[4] = Xref + (size_t)i * nx; arg[5] = alpha;
    res[0] = X + (size_t)(i + 1) * nx; res[1] = U + (size_t)i * nu; res[2] = L + i;
    if (step(arg, res, iw, w, 0)) return 1;
  }
  arg[0] = X + (size_t)N * nx;
  res[0] = lf; res[1] = 0; res[2] = 0;
  if (term(arg, res, iw, w, 0)) return 1;
  return 0;
}
"""


def driver_library(compiler: str = "cc", flags: str = "-O2", cache_dir=None, log=None) -> tuple[str | None, float, bool]:
    """Path of the compiled driver (built once, cached like the generated code: private build
    directory, atomic rename, a manifest with the library's SHA-256), the build time, and whether
    it came from the cache.  None when there is no working compiler."""
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    comp_id = compiler_identity(compiler)
    if comp_id is None:
        return None, 0.0, False
    cache = Path(cache_dir) if cache_dir else default_cache_dir()
    key = hashlib.sha256(f"{DRIVER_SOURCE}|{comp_id}|{flags}".encode()).hexdigest()
    lib = cache / f"ddp_driver-{key[:20]}.so"
    manifest = lib.with_suffix(".json")
    try:
        if lib.is_file() and manifest.is_file() and json.loads(manifest.read_text()).get("sha256") == sha256_file(lib):
            return str(lib), 0.0, True
    except (OSError, ValueError):
        pass
    t0 = time.perf_counter()
    try:
        cache.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix=f"ddp_driver-build-{os.getpid()}-", dir=cache) as tmp:
            src = Path(tmp) / "ddp_driver.c"
            out = Path(tmp) / "ddp_driver.so"
            src.write_text(DRIVER_SOURCE)
            cmd = shlex.split(compiler) + shlex.split(flags) + ["-shared", "-fPIC", "-o", str(out), str(src)]
            res = subprocess.run(cmd, capture_output=True, text=True)
            if res.returncode != 0:
                err = (res.stderr or res.stdout).strip().splitlines()
                log(f"warning: compiling the DDP driver failed ({err[0] if err else 'no message'})")
                return None, time.perf_counter() - t0, False
            ctypes.CDLL(str(out))  # a compiler that "succeeds" without a loadable library is not cached
            os.replace(out, lib)
            write_bytes_atomic(manifest, json.dumps({"key": key, "compiler": comp_id, "flags": flags,
                                                     "sha256": sha256_file(lib)}).encode())
    except (OSError, ValueError) as e:
        log(f"warning: building the DDP driver failed ({str(e).splitlines()[0] if str(e) else type(e).__name__})")
        return None, time.perf_counter() - t0, False
    return str(lib), time.perf_counter() - t0, False


_P = ctypes.c_void_p
_I = ctypes.c_int


class _Kernel:
    """A generated kernel's C entry point in a loaded library, with its work sizes."""

    def __init__(self, dll: ctypes.CDLL, name: str):
        self.fn = getattr(dll, name)
        work = getattr(dll, f"{name}_work")
        work.restype = ctypes.c_int
        sz = [ctypes.c_longlong(0) for _ in range(4)]
        if work(*[ctypes.byref(s) for s in sz]) != 0:
            raise RuntimeError(f"{name}_work failed")
        self.sz_arg, self.sz_res, self.sz_iw, self.sz_w = (int(s.value) for s in sz)
        self.ptr = ctypes.cast(self.fn, ctypes.c_void_p).value


def _ptr(a: np.ndarray) -> int:
    return a.ctypes.data


# ------------------------------------------------------------------------------------------------
# The compiled iteration of one problem
# ------------------------------------------------------------------------------------------------
class CompiledIteration:
    """Linearisation, backward sweep and closed-loop rollout of `problem` in compiled code.

    Obtain it from `build_compiled_iteration(problem, method, ...)`; `ddp.DDPSolver` builds one
    and keeps it.  Methods mirror the numpy engine of `ddp`:

    * `linearize(X, U)`: the per-stage data at (X, U), one C call; returns f(x_k, u_k) (N, nx)
      (an internal buffer, valid until the next call);
    * `backward(mu, regularization, compute_min_eig, allow_indefinite)`: a `common.BackwardPass`
      about the last linearisation, equal (to rounding) to `common.backward_pass` there;
    * `rollout(X, U, k, K, alpha)`: (X_new, U_new, cost) as `ddp.forward_pass`.

    A returned BackwardPass holds copies of k, K, Vx, dV; its Vxx is a view of an internal buffer,
    valid until the next `backward` call.
    """

    def __init__(self, problem, method: str, regularization: str, kernels: dict[str, ca.Function],
                 layout: KernelLayout, library: str, driver: str, build_info: dict):
        self.problem = problem
        self.method = method
        self.regularization = regularization
        self.layout = layout
        self.kernels = kernels  # the loaded CasADi externals (for tests and inspection)
        self.build_info = build_info
        N, nx, nu = problem.N, problem.nx, problem.nu
        self.N, self.nx, self.nu, self.nd = N, nx, nu, layout.nd
        self._klib = ctypes.CDLL(library)
        int_size = getattr(self._klib, "linearize_casadi_int_size", None)
        if int_size is not None and int_size() != 8:
            raise RuntimeError("generated code uses a casadi_int that is not 64-bit")
        self._k = {name: _Kernel(self._klib, name) for name in KERNELS}
        dll = ctypes.CDLL(driver)
        self._drv = dll
        dense = layout.dense_products
        self._c_lin, self._c_roll = dll.ehc_linearize, dll.ehc_rollout
        self._c_sweep = dll.ehc_sweep_dense if dense else dll.ehc_sweep
        for fn in (self._c_lin, self._c_sweep, self._c_roll):
            fn.restype = ctypes.c_int
        self._c_lin.argtypes = [_P, _P, _I, _I, _I, _I] + [_P] * 7 + [_P] * 4
        self._c_sweep.argtypes = [_P, _I, _I, _I, _I] + [_P] * 4 + [_P] * (8 if dense else 6) + [_P] * 4
        self._c_roll.argtypes = [_P, _P, _I, _I, _I] + [_P] * 6 + [_P] * 4 + [_P] * 4
        ks = self._k.values()
        self._arg = (ctypes.c_void_p * max(8, max(k.sz_arg for k in ks)))()
        self._res = (ctypes.c_void_p * max(8, max(k.sz_res for k in ks)))()
        self._iw = np.zeros(max(1, max(k.sz_iw for k in ks)), dtype=np.int64)
        self._w = np.zeros(max(1, max(k.sz_w for k in ks)))
        self._work = (ctypes.addressof(self._arg), ctypes.addressof(self._res), _ptr(self._iw), _ptr(self._w))
        # linearisation buffers
        self._X = np.zeros((N + 1, nx))
        self._U = np.zeros((N, nu))
        self._D = np.zeros((N, layout.nd))
        self._F = np.zeros((N, nx))
        self._lf = np.zeros(1)
        self._lfx = np.zeros(nx)
        self._lfxx = np.zeros((nx, nx))
        # sweep buffers
        self._mu = np.zeros(2)
        self._Vx = np.zeros((N + 1, nx))
        self._Vxx = np.zeros((N + 1, nx, nx))
        self._dV = np.zeros(2)
        self._kff = np.zeros((N, nu))
        self._K = np.zeros((N, nu, nx))
        self._Quu = np.zeros((N, nu, nu))
        self._alpha = np.zeros(1)
        self._linearized = False
        kp = {name: kern.ptr for name, kern in self._k.items()}
        self._lin_args = (kp["linearize"], kp["terminal"], N, nx, nu, layout.nd,
                          _ptr(self._X), _ptr(self._U), _ptr(self._F), _ptr(self._D),
                          _ptr(self._lf), _ptr(self._lfx), _ptr(self._lfxx), *self._work)
        # the dense kernels' F^T V'xx F scratch: W = V'xx F (nx x nz) and S (nz x nz)
        self._W, self._S = np.zeros(nx * (nx + nu)), np.zeros((nx + nu) ** 2)
        self._sweep_args = (kp["sweep_step"], N, nx, nu, layout.nd,
                            _ptr(self._D), _ptr(self._lfx), _ptr(self._lfxx), _ptr(self._mu),
                            _ptr(self._Vx), _ptr(self._Vxx), _ptr(self._dV), _ptr(self._kff), _ptr(self._K),
                            _ptr(self._Quu), *((_ptr(self._W), _ptr(self._S)) if dense else ()), *self._work)
        self._roll_head = (kp["rollout_step"], kp["terminal"], N, nx, nu)
        self._alpha_ptr = _ptr(self._alpha)

    # -- linearisation ------------------------------------------------------------------------------
    def linearize(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        np.copyto(self._X, np.asarray(X, float).reshape(self.N + 1, self.nx))
        np.copyto(self._U, np.asarray(U, float).reshape(self.N, self.nu))
        ret = self._c_lin(*self._lin_args)
        if ret != 0:  # an evaluation error: NaN makes the backward pass report failure
            for a in (self._D, self._F, self._lfx, self._lfxx):
                a.fill(np.nan)
        self._linearized = True
        return self._F

    @property
    def terminal(self) -> tuple[float, np.ndarray, np.ndarray]:
        """lf, lf_x, lf_xx at the last linearisation's x_N (buffers)."""
        return float(self._lf[0]), self._lfx, self._lfxx

    # -- backward pass ------------------------------------------------------------------------------
    def backward(self, mu: float, regularization: str | None = None, compute_min_eig: bool = False,
                 allow_indefinite: bool = False, return_q: bool = False) -> BackwardPass:
        """`common.backward_pass` about the last linearisation, in one C call (regularization: that
        of the kernels, the default; another one is an error).  return_q: Q = {"Quu": the
        unregularised Quu (N, nu, nu)} (all of the reference's Q's when it runs instead)."""
        if not self._linearized:
            raise RuntimeError("linearize(X, U) before backward()")
        regularization = regularization or self.regularization
        if regularization != self.regularization:
            raise ValueError(f"these kernels regularise by {self.regularization!r}, not {regularization!r}")
        mu = float(mu)
        if regularization == "quu":
            self._mu[0], self._mu[1] = mu, 0.0
        else:
            self._mu[0], self._mu[1] = 0.0, mu
        ret = self._c_sweep(*self._sweep_args)
        if ret == -2:
            failed_stage, ok = self.N - 1, False
        elif ret >= 0:
            failed_stage, ok = int(ret), False
        else:
            failed_stage = None
            with np.errstate(all="ignore"):
                ok = math.isfinite(float(self._Vx.sum() + self._Vxx.sum() + self._dV.sum()
                                         + self._kff.sum() + self._K.sum()))
        if not ok and allow_indefinite:
            return self.reference_backward(mu, regularization, compute_min_eig, allow_indefinite, return_q)
        min_eig = None
        if compute_min_eig:
            if regularization == "vxx" and mu != 0.0:
                return self.reference_backward(mu, regularization, compute_min_eig, allow_indefinite, return_q)
            Q = self._Quu[(0 if failed_stage is None else failed_stage):]
            if np.all(np.isfinite(Q)):
                min_eig = float(np.linalg.eigvalsh(Q + mu * np.eye(self.nu)).min())
            else:
                min_eig = -math.inf
        Q = {"Quu": self._Quu.copy()} if return_q else None
        return BackwardPass(self._kff.copy(), self._K.copy(), self._Vx.copy(), self._Vxx, self._dV.copy(),
                            ok, min_eig, failed_stage, Q)

    def reference_backward(self, mu, regularization="quu", compute_min_eig=False, allow_indefinite=False,
                           return_q=False) -> BackwardPass:
        """The numpy reference `common.backward_pass` about the last linearisation."""
        pr = self.problem
        X, U = self._X.copy(), self._U.copy()
        d = pr.stage_derivatives(X, U)
        t = pr.terminal_derivatives(X[-1])
        cb = None
        if self.method == "ddp":
            H = LagrangianHessian(pr.functions["lagrangian_hessian"], self.nx, self.nu)
            cb = lambda i, lam: H(X[i], U[i], lam)  # noqa: E731
        return backward_pass(d, t["lf_x"], t["lf_xx"], mu, self.method, regularization, cb,
                             return_q=return_q, compute_min_eig=compute_min_eig,
                             allow_indefinite=allow_indefinite)

    # -- forward pass -------------------------------------------------------------------------------
    def rollout(self, X, U, k, K, alpha) -> tuple[np.ndarray, np.ndarray, float]:
        """(X_new (N+1, nx), U_new (N, nu), cost) of u_k = U_k + alpha k_k + K_k (x_k - X_k) from
        problem.x0 (NaN arrays if an evaluation fails)."""
        N, nx, nu = self.N, self.nx, self.nu
        x0 = np.ascontiguousarray(self.problem.x0, dtype=float)
        Xr = np.ascontiguousarray(X, dtype=float)
        Ur = np.ascontiguousarray(U, dtype=float)
        kr = np.ascontiguousarray(k, dtype=float)
        Kr = np.ascontiguousarray(K, dtype=float)
        assert Xr.size >= N * nx and Ur.size == N * nu and kr.size == N * nu and Kr.size == N * nu * nx
        self._alpha[0] = alpha
        Xn = np.empty((N + 1, nx))
        Un = np.empty((N, nu))
        L = np.empty(N)
        lf = np.empty(1)
        ret = self._c_roll(*self._roll_head, _ptr(x0), _ptr(Xr), _ptr(Ur), _ptr(kr), _ptr(Kr), self._alpha_ptr,
                           _ptr(Xn), _ptr(Un), _ptr(L), _ptr(lf), *self._work)
        if ret != 0:
            return np.full((N + 1, nx), np.nan), np.full((N, nu), np.nan), math.nan
        with np.errstate(all="ignore"):
            return Xn, Un, float(L.sum() + lf[0])


# ------------------------------------------------------------------------------------------------
# Construction
# ------------------------------------------------------------------------------------------------
def build_compiled_iteration(problem, method: str = "ddp", regularization: str = "quu",
                             codegen: CodegenOptions = CodegenOptions(), log=None) -> CompiledIteration | None:
    """The CompiledIteration of `problem` (an OptimalControlProblem) for `method` ("ddp", "ilqr")
    and `regularization` ("quu", "vxx"): one library per problem, method and regularization.

    Kernels are generated from problem.f, l, lf and compiled by `codegen.compile_functions` with
    codegen.compiler and codegen.flags (cached on disk in codegen.cache_dir), the driver likewise
    at codegen.driver_flags.  Nothing is kept in this module: the caller (`ddp.DDPSolver`) holds
    the iteration.  Returns None (the solver then runs the numpy reference) when f, l, lf have no
    SX form or no compiler works.
    build_info: model_time_s (symbolic kernels), build_time_s (generation + compilation; 0 when
    cached), kernel_build_time_s, driver_build_time_s, cached, library, driver, flags, message.
    """
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    t0 = time.perf_counter()
    built = iteration_kernels(problem, method, regularization)
    model_time = time.perf_counter() - t0
    if built is None:
        return None
    kern, lay = built
    compiled, info = compile_functions(kern, f"{problem.name}_iteration_{method}_{regularization}",
                                       compiler=codegen.compiler, flags=codegen.flags, cache_dir=codegen.cache_dir,
                                       log=log)
    driver, driver_time, driver_cached = driver_library(codegen.compiler, codegen.driver_flags, codegen.cache_dir, log)
    if not info.compiled or driver is None:
        return None
    build_info = {"model_time_s": model_time, "build_time_s": info.build_time_s + driver_time,
                  "kernel_build_time_s": info.build_time_s, "driver_build_time_s": driver_time,
                  "cached": bool(info.cached and driver_cached), "library": info.library, "driver": driver,
                  "flags": codegen.flags, "compiler": info.compiler, "message": info.message}
    return CompiledIteration(problem, method, regularization, compiled, lay, info.library, driver, build_info)
