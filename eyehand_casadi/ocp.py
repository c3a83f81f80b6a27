"""A generic discrete-time optimal-control problem and the derivatives its solvers use.

Nothing here knows about eyes and hands.  A problem is

    minimise   sum_{k=0}^{N-1} l(x_k, u_k) + lf(x_N)
    subject to x_{k+1} = f(x_k, u_k),  x_0 given,

with f, l, lf CasADi functions.  From them this module builds the derivative functions that DDP,
iLQR and a multiple-shooting NLP need, each also mapped over all N stages so that one call
evaluates a whole trajectory (no Python loop over stages).

Conventions (numpy side): a Jacobian f_x has shape (nx, nx) with f_x[i, j] = d f_i / d x_j;
l_ux has shape (nu, nx); batched arrays carry the stage index first, e.g. f_x: (N, nx, nx).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

# Names of the outputs of the combined per-stage derivative function `stage_derivatives`.
STAGE_OUTPUTS = ("f", "l", "f_x", "f_u", "l_x", "l_u", "l_xx", "l_uu", "l_ux")
# Second-order term of DDP: Hessian of  lam^T f(x, u) + l(x, u)  with lam = V_x of the next stage.
LAGRANGIAN_OUTPUTS = ("h_xx", "h_uu", "h_ux")
TERMINAL_OUTPUTS = ("lf", "lf_x", "lf_xx")
# The per-stage functions the solvers call, and so the ones compiled to C.  The batched versions
# (maps over the N stages, the rollout) are built around whichever versions are in use, so a
# compiled library does not depend on N (the single-derivative functions f_x, l_x, ... are for
# users and tests and stay symbolic).
COMPILED_FUNCTIONS = ("f", "l", "lf", "stage_derivatives", "lagrangian_hessian", "terminal_derivatives")


def _sym_like(fun: ca.Function, i: int, name: str):
    """A symbol of the same kind (SX or MX) and shape as input i of `fun`."""
    sp = fun.sparsity_in(i)
    return (ca.SX if fun.is_a("SXFunction") else ca.MX).sym(name, sp.size1(), sp.size2())


@dataclass
class OptimalControlProblem:
    """x0, N and the CasADi functions f(x, u) -> x', l(x, u) -> scalar, lf(x) -> scalar.

    `functions` holds every symbolic derivative function, keyed by name (see `derivative_functions`);
    code generation may replace them by compiled ones with the same signature.
    """

    f: ca.Function
    l: ca.Function
    lf: ca.Function
    x0: np.ndarray
    N: int
    name: str = "ocp"
    state_names: tuple[str, ...] = ()
    control_names: tuple[str, ...] = ()
    functions: dict[str, ca.Function] = field(default_factory=dict)

    def __post_init__(self):
        self.x0 = np.asarray(self.x0, dtype=float).reshape(-1)
        self.nx = int(self.f.size1_in(0))
        self.nu = int(self.f.size1_in(1))
        if self.x0.shape != (self.nx,):
            raise ValueError(f"x0 has {self.x0.size} entries, f expects {self.nx}")
        if int(self.N) < 1:
            raise ValueError(f"N must be >= 1, got {self.N}")
        self.N = int(self.N)
        if not self.functions:
            self.functions = derivative_functions(self.f, self.l, self.lf)
            self.functions.update(batched_functions(self.functions, self.N))

    def use_functions(self, replacements: dict[str, ca.Function]):
        """Swap in other versions (e.g. compiled) of per-stage functions and rebuild the batched ones."""
        self.functions.update(replacements)
        self.functions.update(batched_functions(self.functions, self.N))

    # --- numpy evaluation -------------------------------------------------------------
    def rollout(self, U: np.ndarray, x0: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """States X (N+1, nx) from controls U (N, nu), and the total cost.

        One call of the generated `rollout` function (a mapaccum over the stages).
        """
        U = np.asarray(U, dtype=float).reshape(self.N, self.nu)
        x0 = self.x0 if x0 is None else np.asarray(x0, dtype=float)
        Xn, L, lf = self.functions["rollout"](x0, U.T)
        X = np.vstack([x0[None, :], np.array(Xn).T])
        return X, float(np.sum(np.array(L)) + float(lf))

    def trajectory_cost(self, X: np.ndarray, U: np.ndarray) -> float:
        """Cost of a (possibly infeasible) state-control trajectory: sum l(x_k, u_k) + lf(x_N)."""
        X = np.asarray(X, dtype=float)
        U = np.asarray(U, dtype=float)
        L = np.array(self.functions["l_map"](X[:-1].T, U.T)).ravel()
        return float(L.sum() + float(self.functions["lf"](X[-1])))

    def stage_derivatives(self, X: np.ndarray, U: np.ndarray) -> dict[str, np.ndarray]:
        """f, l and first and second derivatives at all N stages, batched (stage index first)."""
        X = np.asarray(X, dtype=float)
        U = np.asarray(U, dtype=float)
        out = self.functions["stage_derivatives_map"](X[: self.N].T, U.T)
        return _unbatch(dict(zip(STAGE_OUTPUTS, out)), self.N, self.nx, self.nu)

    def lagrangian_hessians(self, X: np.ndarray, U: np.ndarray, Lam: np.ndarray) -> dict[str, np.ndarray]:
        """Hessian blocks of lam_k^T f(x_k, u_k) + l(x_k, u_k) at all stages; Lam: (N, nx)."""
        out = self.functions["lagrangian_hessian_map"](
            np.asarray(X, float)[: self.N].T, np.asarray(U, float).T, np.asarray(Lam, float).T
        )
        return _unbatch(dict(zip(LAGRANGIAN_OUTPUTS, out)), self.N, self.nx, self.nu)

    def terminal_derivatives(self, xN: np.ndarray) -> dict[str, np.ndarray]:
        out = self.functions["terminal_derivatives"](np.asarray(xN, float))
        lf, lf_x, lf_xx = (np.array(o) for o in out)
        return {"lf": float(lf.item()), "lf_x": lf_x.ravel(), "lf_xx": lf_xx}


def _unbatch(raw: dict, N: int, nx: int, nu: int) -> dict[str, np.ndarray]:
    """Turn CasADi's horizontally concatenated mapped outputs into stage-first numpy arrays."""
    shapes = {
        "f": (nx,), "l": (), "f_x": (nx, nx), "f_u": (nx, nu), "l_x": (nx,), "l_u": (nu,),
        "l_xx": (nx, nx), "l_uu": (nu, nu), "l_ux": (nu, nx),
        "h_xx": (nx, nx), "h_uu": (nu, nu), "h_ux": (nu, nx),
    }
    res = {}
    for key, val in raw.items():
        a = np.array(val)  # (rows, N * cols)
        shp = shapes[key]
        if len(shp) == 0:
            res[key] = a.reshape(N)
        elif len(shp) == 1:
            res[key] = a.reshape(shp[0], N).T.copy()
        else:
            res[key] = a.reshape(shp[0], N, shp[1]).transpose(1, 0, 2).copy()
    return res


def derivative_functions(f: ca.Function, l: ca.Function, lf: ca.Function) -> dict[str, ca.Function]:
    """Every per-stage derivative function a solver of this package uses, symbolic, keyed by name.

    f_x, f_u, l_x, l_u, l_xx, l_uu, l_ux; terminal lf_x, lf_xx; the Hessian blocks of
    lam^T f + l (so that DDP's second-order dynamics term never forms the 3-tensor f_xx); and the
    combined functions `stage_derivatives`, `lagrangian_hessian`, `terminal_derivatives`.
    """
    x = _sym_like(f, 0, "x")
    u = _sym_like(f, 1, "u")
    nx = x.size1()
    lam = type(x).sym("lam", nx)
    fx = f(x, u)
    lx = l(x, u)
    xf = _sym_like(lf, 0, "xN")
    lfx = lf(xf)

    f_x = ca.jacobian(fx, x)
    f_u = ca.jacobian(fx, u)
    l_xx, l_x = ca.hessian(lx, x)
    l_uu, l_u = ca.hessian(lx, u)
    l_ux = ca.jacobian(ca.gradient(lx, u), x)
    lf_xx, lf_x = ca.hessian(lfx, xf)
    lag = ca.dot(lam, fx) + lx
    h_xx = ca.hessian(lag, x)[0]
    h_uu = ca.hessian(lag, u)[0]
    h_ux = ca.jacobian(ca.gradient(lag, u), x)

    dense = ca.densify
    fun = {}
    fun["f"] = ca.Function("f", [x, u], [fx], ["x", "u"], ["x_next"])
    fun["l"] = ca.Function("l", [x, u], [lx], ["x", "u"], ["l"])
    fun["lf"] = ca.Function("lf", [xf], [lfx], ["x"], ["lf"])
    for name, expr, args in [
        ("f_x", f_x, [x, u]), ("f_u", f_u, [x, u]), ("l_x", l_x, [x, u]), ("l_u", l_u, [x, u]),
        ("l_xx", l_xx, [x, u]), ("l_uu", l_uu, [x, u]), ("l_ux", l_ux, [x, u]),
        ("lf_x", lf_x, [xf]), ("lf_xx", lf_xx, [xf]),
    ]:
        fun[name] = ca.Function(name, args, [dense(expr)])
    fun["stage_derivatives"] = ca.Function(
        "stage_derivatives", [x, u],
        [dense(e) for e in (fx, lx, f_x, f_u, l_x, l_u, l_xx, l_uu, l_ux)],
        ["x", "u"], list(STAGE_OUTPUTS),
    )
    fun["lagrangian_hessian"] = ca.Function(
        "lagrangian_hessian", [x, u, lam], [dense(h_xx), dense(h_uu), dense(h_ux)],
        ["x", "u", "lam"], list(LAGRANGIAN_OUTPUTS),
    )
    fun["terminal_derivatives"] = ca.Function(
        "terminal_derivatives", [xf], [lfx, dense(lf_x), dense(lf_xx)], ["x"], list(TERMINAL_OUTPUTS)
    )
    return fun


def batched_functions(fun: dict[str, ca.Function], N: int) -> dict[str, ca.Function]:
    """Maps of the per-stage functions over N stages (`*_map`, serial: one call loops over the
    stages in C, or in CasADi's virtual machine) and a `rollout` (mapaccum of f with the stage
    costs) for the forward pass.  Works on symbolic and compiled (external) functions alike."""
    out = {}
    out["stage_derivatives_map"] = fun["stage_derivatives"].map("stage_derivatives_map", "serial", N, [], [])
    out["lagrangian_hessian_map"] = fun["lagrangian_hessian"].map("lagrangian_hessian_map", "serial", N, [], [])
    out["l_map"] = fun["l"].map("l_map", "serial", N, [], [])
    nx, nu = fun["f"].size1_in(0), fun["f"].size1_in(1)
    xs, us = ca.MX.sym("x", nx), ca.MX.sym("u", nu)
    step = ca.Function("rollout_step", [xs, us], [fun["f"](xs, us), fun["l"](xs, us)])
    acc = step.mapaccum("rollout_acc", N)
    X0, Us = ca.MX.sym("x0", nx), ca.MX.sym("U", nu, N)
    Xn, L = acc(X0, Us)
    out["rollout"] = ca.Function("rollout", [X0, Us], [Xn, L, fun["lf"](Xn[:, -1])], ["x0", "U"], ["X", "L", "lf"])
    return out
