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

from .local_models import cost_derivative_function, dynamics_derivatives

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

    `supplied` (optional) replaces CasADi's AD of f where that is impractically large: functions
    "f" (equal to f), "f_jacobian" (x, u) -> (f_x, f_u) and "f_hessian" (x, u, lam) -> (h_xx, h_uu,
    h_ux), the Hessian blocks of lam^T f.  The derivative functions and the compiled DDP iteration
    use them; f itself stays what CasADi differentiates for the NLP.  "l_local" (x, u, x_bar,
    u_bar) -> scalar, a local model of l (`local_models`), replaces CasADi's AD of l the same way,
    and "f_local" (x, u, x_bar, u_bar) -> x', a local model of f, replaces CasADi's AD of f (f
    itself is still what is evaluated: rollouts, the NLP)."""

    f: ca.Function
    l: ca.Function
    lf: ca.Function
    x0: np.ndarray
    N: int
    name: str = "ocp"
    state_names: tuple[str, ...] = ()
    control_names: tuple[str, ...] = ()
    functions: dict[str, ca.Function] = field(default_factory=dict)
    supplied: dict[str, ca.Function] = field(default_factory=dict)

    def __post_init__(self):
        self.x0 = np.asarray(self.x0, dtype=float).reshape(-1)
        self.nx = int(self.f.size1_in(0))
        self.nu = int(self.f.size1_in(1))
        if self.x0.shape != (self.nx,):
            raise ValueError(f"x0 has {self.x0.size} entries, f expects {self.nx}")
        if int(self.N) < 1:
            raise ValueError(f"N must be >= 1, got {self.N}")
        self.N = int(self.N)
        self.functions = StageFunctions(self.functions or derivative_functions(self.f, self.l, self.lf, self.supplied),
                                        self.N)
        # The buffered evaluators of `_call`, one per function name, built on first use (they
        # hold CasADi buffers, which do not pickle: dropped by __getstate__).
        self._evaluators: dict[str, _BufferedCall] = {}

    def use_functions(self, replacements: dict[str, ca.Function]):
        """Swap in other versions (e.g. compiled) of per-stage functions; the batched ones follow."""
        self.functions.replace(replacements)

    # --- numpy evaluation -------------------------------------------------------------
    # Every method below evaluates one CasADi function through Function.buffer(): inputs and
    # outputs are numpy arrays handed to CasADi by pointer (no DM conversion, which costs ~10x
    # the evaluation itself at nx = 24, N = 150).  Outputs are fresh arrays on every call.
    def _call(self, name: str, *args: np.ndarray) -> list[np.ndarray]:
        """problem.functions[name] at `args` (arrays in CasADi's column-major layout, i.e. the
        stage-first C-order arrays of the batched functions), outputs as flat arrays."""
        fun = self.functions[name]
        ev = self._evaluators.get(name)
        if ev is None or ev.fun is not fun:
            ev = _BufferedCall(fun)
            self._evaluators[name] = ev
        return ev(*args)

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_evaluators"] = {}  # CasADi buffers do not pickle; rebuilt on demand
        return state

    def rollout(self, U: np.ndarray, x0: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """States X (N+1, nx) from controls U (N, nu), and the total cost.

        One call of the generated `rollout` function (a mapaccum over the stages).
        """
        U = np.asarray(U, dtype=float).reshape(self.N, self.nu)
        x0 = self.x0 if x0 is None else np.asarray(x0, dtype=float).reshape(self.nx)
        Xn, L, lf = self._call("rollout", x0, U)
        X = np.vstack([x0[None, :], Xn.reshape(self.N, self.nx)])
        return X, float(np.sum(L) + float(lf[0]))

    def trajectory_cost(self, X: np.ndarray, U: np.ndarray) -> float:
        """Cost of a (possibly infeasible) state-control trajectory: sum l(x_k, u_k) + lf(x_N)."""
        X = np.asarray(X, dtype=float).reshape(self.N + 1, self.nx)
        U = np.asarray(U, dtype=float).reshape(self.N, self.nu)
        (L,) = self._call("l_map", X[:-1], U)
        (lf,) = self._call("lf", X[-1])
        return float(L.sum() + float(lf[0]))

    def stage_derivatives(self, X: np.ndarray, U: np.ndarray) -> dict[str, np.ndarray]:
        """f, l and first and second derivatives at all N stages, batched (stage index first)."""
        X = np.asarray(X, dtype=float)
        U = np.asarray(U, dtype=float).reshape(self.N, self.nu)
        out = self._call("stage_derivatives_map", X[: self.N].reshape(self.N, self.nx), U)
        return _unbatch(dict(zip(STAGE_OUTPUTS, out)), self.N, self.nx, self.nu)

    def lagrangian_hessians(self, X: np.ndarray, U: np.ndarray, Lam: np.ndarray) -> dict[str, np.ndarray]:
        """Hessian blocks of lam_k^T f(x_k, u_k) + l(x_k, u_k) at all stages; Lam: (N, nx)."""
        X = np.asarray(X, dtype=float)
        out = self._call("lagrangian_hessian_map", X[: self.N].reshape(self.N, self.nx),
                         np.asarray(U, float).reshape(self.N, self.nu),
                         np.asarray(Lam, float).reshape(self.N, self.nx))
        return _unbatch(dict(zip(LAGRANGIAN_OUTPUTS, out)), self.N, self.nx, self.nu)

    def control_hessians(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """l_uu at all stages, (N, nu, nu) (one call of l_uu_map)."""
        X = np.asarray(X, dtype=float)
        (out,) = self._call("l_uu_map", X[: self.N].reshape(self.N, self.nx),
                            np.asarray(U, float).reshape(self.N, self.nu))
        return _unbatch({"l_uu": out}, self.N, self.nx, self.nu)["l_uu"]

    def terminal_derivatives(self, xN: np.ndarray) -> dict[str, np.ndarray]:
        lf, lf_x, lf_xx = self._call("terminal_derivatives", np.asarray(xN, float).reshape(self.nx))
        return {"lf": float(lf[0]), "lf_x": lf_x.copy(), "lf_xx": lf_xx.reshape(self.nx, self.nx).T.copy()}


class _BufferedCall:
    """One CasADi Function evaluated through its zero-copy Function.buffer(); falls back to an
    ordinary call when the Function offers no buffer.  Inputs are copied into preallocated
    arrays (so any layout and dtype is accepted); every call returns fresh output arrays, flat,
    in CasADi's column-major order."""

    def __init__(self, fun: ca.Function):
        self.fun = fun
        self._in = [np.zeros(fun.nnz_in(j)) for j in range(fun.n_in())]
        self._dense_in = all(fun.sparsity_in(j).is_dense() for j in range(fun.n_in()))
        self._dense_out = all(fun.sparsity_out(j).is_dense() for j in range(fun.n_out()))
        self._buf = self._eval = None
        if self._dense_in and self._dense_out:
            try:
                buf, ev = fun.buffer()
                for j, a in enumerate(self._in):
                    buf.set_arg(j, memoryview(a))
                self._buf, self._eval = buf, ev
            except Exception:  # pragma: no cover - a Function without buffer support
                self._buf = self._eval = None

    def __call__(self, *args) -> list[np.ndarray]:
        fun = self.fun
        if self._eval is None:
            dm = []
            for j, a in enumerate(args):
                sp = fun.sparsity_in(j)
                dm.append(ca.DM(np.asarray(a, float).reshape(-1).reshape(sp.size2(), sp.size1()).T))
            res = fun(*dm)
            res = res if isinstance(res, (list, tuple)) else [res]
            return [np.array(ca.densify(r)).T.reshape(-1).copy() for r in res]
        for a, src in zip(self._in, args):
            a[:] = np.asarray(src, dtype=float).reshape(-1)
        outs = [np.empty(fun.nnz_out(j)) for j in range(fun.n_out())]
        for j, o in enumerate(outs):
            self._buf.set_res(j, memoryview(o))
        self._eval()
        if self._buf.ret() != 0:
            raise RuntimeError(f"evaluation of {fun.name()} failed")
        return outs


def _unbatch(raw: dict, N: int, nx: int, nu: int) -> dict[str, np.ndarray]:
    """Turn CasADi's horizontally concatenated mapped outputs (flat, column-major: per stage, the
    columns of its block one after the other) into stage-first numpy arrays (C-contiguous)."""
    shapes = {
        "f": (nx,), "l": (), "f_x": (nx, nx), "f_u": (nx, nu), "l_x": (nx,), "l_u": (nu,),
        "l_xx": (nx, nx), "l_uu": (nu, nu), "l_ux": (nu, nx),
        "h_xx": (nx, nx), "h_uu": (nu, nu), "h_ux": (nu, nx),
    }
    res = {}
    for key, val in raw.items():
        a = np.asarray(val).reshape(-1)
        shp = shapes[key]
        if len(shp) == 0:
            res[key] = a.reshape(N)
        elif len(shp) == 1:
            res[key] = a.reshape(N, shp[0])
        else:
            res[key] = np.ascontiguousarray(a.reshape(N, shp[1], shp[0]).transpose(0, 2, 1))
    return res


def _dynamics_terms(f_val, x, u, lam, supplied: dict[str, ca.Function]):
    """f_x, f_u and the Hessian blocks (xx, uu, ux) of lam^T f: the supplied functions, f's
    derivatives through its local model "f_local" (local_models.dynamics_derivatives), or CasADi's
    AD of f_val = f(x, u)."""
    nx = x.size1()
    if "f_jacobian" in supplied:
        return (*supplied["f_jacobian"](x, u), *supplied["f_hessian"](x, u, lam))
    if "f_local" in supplied:
        f_z, h = dynamics_derivatives(f_val, x, u, lam, supplied["f_local"])
        return f_z[:, :nx], f_z[:, nx:], h[:nx, :nx], h[nx:, nx:], h[nx:, :nx]
    lag = ca.dot(lam, f_val)
    return (ca.jacobian(f_val, x), ca.jacobian(f_val, u),
            ca.hessian(lag, x)[0], ca.hessian(lag, u)[0], ca.jacobian(ca.gradient(lag, u), x))


def derivative_functions(f: ca.Function, l: ca.Function, lf: ca.Function,
                         supplied: dict[str, ca.Function] | None = None) -> dict[str, ca.Function]:
    """Every per-stage derivative function a solver of this package uses, symbolic, keyed by name.

    f_x, f_u, l_x, l_u, l_xx, l_uu, l_ux; terminal lf_x, lf_xx; the Hessian blocks of
    lam^T f + l (so that DDP's second-order dynamics term never forms the 3-tensor f_xx); and the
    combined functions `stage_derivatives`, `lagrangian_hessian`, `terminal_derivatives`.
    With `supplied` (see OptimalControlProblem), f and its derivatives are those functions, and l's
    (f's) derivatives those of its local model.
    """
    supplied = supplied or {}
    f_supplied = "f_jacobian" in supplied
    if f_supplied:
        f = supplied["f"]
    x = _sym_like(f, 0, "x")
    u = _sym_like(f, 1, "u")
    nx = x.size1()
    lam = type(x).sym("lam", nx)
    f_val = f(x, u)
    l_val = l(x, u)
    xf = _sym_like(lf, 0, "xN")
    lf_val = lf(xf)
    l_z, l_zz = cost_derivative_function(l, supplied.get("l_local"))(x, u)
    l_x, l_u = l_z[:nx], l_z[nx:]
    l_xx, l_uu, l_ux = l_zz[:nx, :nx], l_zz[nx:, nx:], l_zz[nx:, :nx]
    lf_xx, lf_x = ca.hessian(lf_val, xf)
    f_x, f_u, hf_xx, hf_uu, hf_ux = _dynamics_terms(f_val, x, u, lam, supplied)
    h_xx, h_uu, h_ux = hf_xx + l_xx, hf_uu + l_uu, hf_ux + l_ux

    dense = ca.densify
    fun = {}
    fun["f"] = ca.Function("f", [x, u], [f_val], ["x", "u"], ["x_next"])
    fun["l"] = ca.Function("l", [x, u], [l_val], ["x", "u"], ["l"])
    fun["lf"] = ca.Function("lf", [xf], [lf_val], ["x"], ["lf"])
    for name, expr, args in [
        ("f_x", f_x, [x, u]), ("f_u", f_u, [x, u]), ("l_x", l_x, [x, u]), ("l_u", l_u, [x, u]),
        ("l_xx", l_xx, [x, u]), ("l_uu", l_uu, [x, u]), ("l_ux", l_ux, [x, u]),
        ("lf_x", lf_x, [xf]), ("lf_xx", lf_xx, [xf]),
    ]:
        fun[name] = ca.Function(name, args, [dense(expr)])
    fun["stage_derivatives"] = ca.Function(
        "stage_derivatives", [x, u],
        [dense(e) for e in (f_val, l_val, f_x, f_u, l_x, l_u, l_xx, l_uu, l_ux)],
        ["x", "u"], list(STAGE_OUTPUTS),
    )
    fun["lagrangian_hessian"] = ca.Function(
        "lagrangian_hessian", [x, u, lam], [dense(h_xx), dense(h_uu), dense(h_ux)],
        ["x", "u", "lam"], list(LAGRANGIAN_OUTPUTS),
    )
    fun["terminal_derivatives"] = ca.Function(
        "terminal_derivatives", [xf], [lf_val, dense(lf_x), dense(lf_xx)], ["x"], list(TERMINAL_OUTPUTS)
    )
    return fun


MAPPED = ("stage_derivatives", "lagrangian_hessian", "l", "f", "f_x", "f_u", "l_x", "l_u", "l_xx", "l_uu", "l_ux")


def batched_function(fun: dict[str, ca.Function], key: str, N: int) -> ca.Function:
    """One batch of the per-stage functions over N stages: `NAME_map` (serial: one call loops over
    the stages in C, or in CasADi's virtual machine) for NAME in MAPPED, or `rollout` (mapaccum of
    f with the stage costs, for the forward pass).  Works on symbolic and compiled (external)
    functions alike; KeyError for any other key."""
    if key == "rollout":
        nx, nu = fun["f"].size1_in(0), fun["f"].size1_in(1)
        xs, us = ca.MX.sym("x", nx), ca.MX.sym("u", nu)
        step = ca.Function("rollout_step", [xs, us], [fun["f"](xs, us), fun["l"](xs, us)])
        acc = step.mapaccum("rollout_acc", N)
        X0, Us = ca.MX.sym("x0", nx), ca.MX.sym("U", nu, N)
        Xn, L = acc(X0, Us)
        return ca.Function("rollout", [X0, Us], [Xn, L, fun["lf"](Xn[:, -1])], ["x0", "U"], ["X", "L", "lf"])
    name = key[:-len("_map")] if key.endswith("_map") else None
    if name not in MAPPED or name not in fun:
        raise KeyError(key)
    return fun[name].map(key, "serial", N, [], [])


def batched_functions(fun: dict[str, ca.Function], N: int) -> dict[str, ca.Function]:
    """Every batch of `batched_function` that `fun` has the per-stage functions for."""
    keys = [f"{name}_map" for name in MAPPED if name in fun] + ["rollout"]
    return {key: batched_function(fun, key, N) for key in keys}


class StageFunctions(dict):
    """The per-stage functions by name; their batches over N stages (`batched_function`) are
    built on first use and dropped when the per-stage functions are replaced.  Why lazily: every
    problem is built symbolic and its compiled functions swapped in at once, and each set of the
    twelve maps cost ~0.06 s, paid twice per problem (the search's and each refinement level's)."""

    def __init__(self, functions: dict[str, ca.Function], N: int):
        super().__init__(functions)
        self.N = N

    def __missing__(self, key: str) -> ca.Function:
        self[key] = fn = batched_function(self, key, self.N)
        return fn

    def replace(self, replacements: dict[str, ca.Function]):
        self.update(replacements)
        for key in [k for k in self if _batched(k) and k not in replacements]:
            del self[key]

    def per_stage(self) -> dict[str, ca.Function]:
        """The per-stage functions alone (for a problem over another N)."""
        return {k: fn for k, fn in self.items() if not _batched(k)}


def _batched(key: str) -> bool:
    return key == "rollout" or key.endswith("_map")
