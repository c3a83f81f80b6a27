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

The kernels are CasADi SX functions (`solvers.kernels`) generated to C with `eyehand_casadi.codegen`
(one library per problem and method, cached on disk, independent of N).  The loops over the stages
are a small hand-written C driver (`solvers.driver.DRIVER_SOURCE`, compiled once and cached the same way) that calls the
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
import math
import sys
import time

import casadi as ca
import numpy as np

from ..codegen import CodegenOptions, compile_functions
from .common import BackwardPass, LagrangianHessian, backward_pass
from .driver import _I, _P, _Kernel, _ptr, driver_library
from .kernels import KERNELS, KernelLayout, iteration_kernels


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
        dense = layout.dense_products
        self._bind_driver(driver, dense)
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

    def _bind_driver(self, driver: str, dense: bool):
        """Load the C driver and declare its three entry points' signatures."""
        dll = ctypes.CDLL(driver)
        self._drv = dll
        self._c_lin, self._c_roll = dll.ehc_linearize, dll.ehc_rollout
        self._c_sweep = dll.ehc_sweep_dense if dense else dll.ehc_sweep
        for fn in (self._c_lin, self._c_sweep, self._c_roll):
            fn.restype = ctypes.c_int
        self._c_lin.argtypes = [_P, _P, _I, _I, _I, _I] + [_P] * 7 + [_P] * 4
        self._c_sweep.argtypes = [_P, _I, _I, _I, _I] + [_P] * 4 + [_P] * (8 if dense else 6) + [_P] * 4
        self._c_roll.argtypes = [_P, _P, _I, _I, _I] + [_P] * 6 + [_P] * 4 + [_P] * 4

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
