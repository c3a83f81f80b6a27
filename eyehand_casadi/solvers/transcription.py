"""The multiple-shooting transcription's parts that the NLP solver and the KKT check share (see
solvers.nlp): the model functions (SX when they have a second-order form), the packing of
w = (x_0, u_0, ..., x_N), the costates <-> multipliers map, and the KKT residuals."""
from __future__ import annotations

import casadi as ca
import numpy as np


def _second_order_ok(fun: ca.Function) -> bool:
    """Can CasADi form second derivatives through `fun`? (an External compiled without its
    derivative functions cannot)."""
    if fun.is_a("SXFunction") or fun.is_a("MXFunction"):
        return True
    try:
        args = [ca.MX.sym(f"a{i}", fun.sparsity_in(i)) for i in range(fun.n_in())]
        out = fun(*args)
        out = out if isinstance(out, (list, tuple)) else [out]
        z = ca.vertcat(*[ca.vec(a) for a in args])
        w = ca.MX.sym("w", out[0].numel())
        ca.hessian(ca.dot(w, ca.vec(out[0])), z)
        return True
    except RuntimeError:
        return False


def model_functions(problem) -> tuple[ca.Function, ca.Function, ca.Function, str]:
    """f, l, lf the NLP is built from, and where they come from.

    problem.functions["f"], ["l"], ["lf"] when CasADi can differentiate them twice (symbolic, or
    externals that carry their derivatives); otherwise (e.g. externals compiled by
    eyehand_casadi.codegen, which hold no derivative code) the problem's own f, l, lf fields, i.e.
    the symbolic model those externals were compiled from.  Give NLPSolver a CodegenOptions to get
    compiled NLP derivatives in that case.
    """
    funs = [problem.functions[n] for n in ("f", "l", "lf")]
    if all(_second_order_ok(fn) for fn in funs):
        return (*funs, "problem.functions")
    own = [problem.f, problem.l, problem.lf]
    if not all(_second_order_ok(fn) for fn in own):
        raise ValueError("neither problem.functions['f'/'l'/'lf'] nor problem.f/l/lf can be "
                         "differentiated twice by CasADi; the NLP needs exact Hessians")
    return (*own, "problem.f/l/lf (problem.functions not differentiable)")


# ------------------------------------------------------------------------------------------------
# Layout helpers: w <-> (X, U) and lam_g <-> costates.
def pack_primal(X: np.ndarray, U: np.ndarray) -> np.ndarray:
    """w = (x_0, u_0, ..., x_{N-1}, u_{N-1}, x_N) from X (N+1, nx) and U (N, nu)."""
    X = np.asarray(X, dtype=float)
    U = np.asarray(U, dtype=float)
    return np.concatenate([np.hstack([X[:-1], U]).ravel(), X[-1]])


def unpack_primal(w: np.ndarray, N: int, nx: int, nu: int) -> tuple[np.ndarray, np.ndarray]:
    w = np.asarray(w, dtype=float).ravel()
    XU = w[: N * (nx + nu)].reshape(N, nx + nu)
    X = np.vstack([XU[:, :nx], w[N * (nx + nu):][None, :]])
    return X, XU[:, nx:].copy()


def costates_from_lam_g(lam_g: np.ndarray, N: int, nx: int) -> np.ndarray:
    """costates (N+1, nx) in the SolverResult convention from CasADi's lam_g (see module doc)."""
    blocks = -np.asarray(lam_g, dtype=float).ravel().reshape(N + 1, nx)  # rows: gap0, init, gap1..
    lam = np.empty_like(blocks)
    lam[0] = blocks[1]
    lam[1] = blocks[0]
    lam[2:] = blocks[2:]
    return lam


def lam_g_from_costates(costates: np.ndarray, N: int, nx: int) -> np.ndarray:
    lam = np.asarray(costates, dtype=float).reshape(N + 1, nx)
    blocks = np.empty_like(lam)
    blocks[0] = -lam[1]
    blocks[1] = -lam[0]
    blocks[2:] = -lam[2:]
    return blocks.ravel()


# ------------------------------------------------------------------------------------------------
def kkt_function(problem, model: tuple | None = None) -> ca.Function:
    """One CasADi function: residuals of the multiple-shooting KKT conditions, all stages at once.

    Inputs X (nx, N+1), U (nu, N), Lam (nx, N+1), x0 (nx); outputs
    primal (nx, N+1): column 0 is x_0 - x0, column k+1 is x_{k+1} - f(x_k, u_k);
    dual_x (nx, N+1): dL/dx_k = l_x + f_x^T lam_{k+1} - lam_k, last column lf_x - lam_N;
    dual_u (nu, N):   dL/du_k = l_u + f_u^T lam_{k+1}.
    model: (f, l, lf, source) as from `model_functions` (computed when None).
    """
    f, l, lf, _ = model if model is not None else model_functions(problem)
    N, nx, nu = problem.N, problem.nx, problem.nu
    Sym = ca.SX if f.is_a("SXFunction") and l.is_a("SXFunction") else ca.MX
    x = Sym.sym("x", nx)
    u = Sym.sym("u", nu)
    lam_next = Sym.sym("lam_next", nx)
    f_val = f(x, u)
    h = l(x, u) + ca.dot(lam_next, f_val)
    stage = ca.Function("kkt_stage", [x, u, lam_next], [f_val, ca.gradient(h, x), ca.gradient(h, u)])
    stage_map = stage.map("kkt_stages", "serial", N, [], [])
    SymT = ca.SX if lf.is_a("SXFunction") else ca.MX
    xf = SymT.sym("xN", nx)
    term = ca.Function("kkt_terminal", [xf], [ca.gradient(lf(xf), xf)])

    Xs = ca.MX.sym("X", nx, N + 1)
    Us = ca.MX.sym("U", nu, N)
    Ls = ca.MX.sym("Lam", nx, N + 1)
    x0 = ca.MX.sym("x0", nx)
    F, Hx, Hu = stage_map(Xs[:, :N], Us, Ls[:, 1:])
    primal = ca.horzcat(Xs[:, 0] - x0, Xs[:, 1:] - F)
    dual_x = ca.horzcat(Hx - Ls[:, :N], term(Xs[:, N]) - Ls[:, N])
    fun = ca.Function("kkt_residuals", [Xs, Us, Ls, x0], [primal, dual_x, Hu],
                      ["X", "U", "Lam", "x0"], ["primal", "dual_x", "dual_u"])
    return fun


def kkt_residuals(problem, X: np.ndarray, U: np.ndarray, costates: np.ndarray,
                  x0: np.ndarray | None = None, function: ca.Function | None = None) -> dict:
    """KKT residuals of the multiple-shooting NLP at (X, U) with multipliers `costates`.

    Convention of SolverResult: L = J + sum_k lam_{k+1}^T (f(x_k,u_k) - x_{k+1}) + lam_0^T (x0 - x_0).
    Returns (JSON-friendly) primal = max |constraint|, dual = max |grad_{x,u} L|, and per stage:
    primal_per_stage[k] (k = 0: initial state, k >= 1: gap x_k - f(x_{k-1}, u_{k-1})),
    dual_x_per_stage[k] (k = 0..N), dual_u_per_stage[k] (k = 0..N-1), and the worst stages.
    function: a prebuilt `kkt_function(problem)` (built here when None).
    """
    N, nx, nu = problem.N, problem.nx, problem.nu
    X = np.asarray(X, dtype=float).reshape(N + 1, nx)
    U = np.asarray(U, dtype=float).reshape(N, nu)
    Lam = np.asarray(costates, dtype=float).reshape(N + 1, nx)
    x0 = problem.x0 if x0 is None else np.asarray(x0, dtype=float)
    prim, dx, du = (np.abs(np.array(o)) for o in (function or kkt_function(problem))(X.T, U.T, Lam.T, x0))
    p_stage = prim.max(axis=0)
    dx_stage = dx.max(axis=0)
    du_stage = du.max(axis=0) if nu > 0 else np.zeros(N)
    d_stage = np.maximum(dx_stage, np.append(du_stage, 0.0))
    return {
        "primal": float(p_stage.max()),
        "dual": float(d_stage.max()),
        "dual_x": float(dx_stage.max()),
        "dual_u": float(du_stage.max()) if N > 0 else 0.0,
        "primal_per_stage": p_stage.tolist(),
        "dual_x_per_stage": dx_stage.tolist(),
        "dual_u_per_stage": du_stage.tolist(),
        "worst_primal_stage": int(np.argmax(p_stage)),
        "worst_dual_stage": int(np.argmax(d_stage)),
    }
