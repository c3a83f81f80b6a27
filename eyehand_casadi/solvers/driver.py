"""The compiled DDP iteration's C driver: the loops over the stages that call the generated kernels
through their C entry points (DRIVER_SOURCE, compiled once and cached like the generated code),
and the ctypes handles of those entry points (see solvers.ddp_compiled)."""
from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ..codegen import compiler_identity, default_cache_dir, publish_manifest, sha256_file, verified_entry
from ..trust import check_flags, trusted_cache, without_others_write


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
    directory, atomic rename, a manifest with the library's SHA-256, checked with
    codegen.verified_entry before it is loaded), the build time, and whether it came from the
    cache.  None when there is no working compiler; TrustError for a compiler that is not one
    program, flags outside trust.FLAG_RULES or a cache that others can write."""
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    words = check_flags(flags, "driver flags")
    cache = trusted_cache(Path(cache_dir) if cache_dir else default_cache_dir())
    comp_id = compiler_identity(compiler)
    if comp_id is None:
        return None, 0.0, False
    key = hashlib.sha256(f"{DRIVER_SOURCE}|{comp_id}|{flags}".encode()).hexdigest()
    lib = cache / f"ddp_driver-{key[:20]}.so"
    manifest = lib.with_suffix(".json")
    if verified_entry(lib, manifest):
        return str(lib), 0.0, True
    if lib.exists():
        log(f"warning: cached library {lib} does not match its manifest (or is writable by others); rebuilding")
    t0 = time.perf_counter()
    try:
        with tempfile.TemporaryDirectory(prefix=f"ddp_driver-build-{os.getpid()}-", dir=cache) as tmp:
            src = Path(tmp) / "ddp_driver.c"
            out = Path(tmp) / "ddp_driver.so"
            src.write_text(DRIVER_SOURCE)
            cmd = [compiler] + words + ["-shared", "-fPIC", "-o", str(out), str(src)]
            res = subprocess.run(cmd, capture_output=True, text=True)
            if res.returncode != 0:
                err = (res.stderr or res.stdout).strip().splitlines()
                log(f"warning: compiling the DDP driver failed ({err[0] if err else 'no message'})")
                return None, time.perf_counter() - t0, False
            ctypes.CDLL(str(out))  # a compiler that "succeeds" without a loadable library is not cached
            without_others_write(out)
            os.replace(out, lib)
            publish_manifest(manifest, {"key": key, "compiler": comp_id, "flags": flags, "sha256": sha256_file(lib)})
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
