"""Direct multiple shooting: the optimal-control problem as one sparse NLP, solved by Ipopt or fatrop.

Nothing here knows about eyes and hands.  The transcription of an `OptimalControlProblem` is

    decision variables  w = (x_0, u_0, x_1, u_1, ..., x_{N-1}, u_{N-1}, x_N)     (stage order)
    parameter           p = x0 (the given initial state)
    minimise            sum_k l(x_k, u_k) + lf(x_N)
    subject to          g = ( x_1 - f(x_0, u_0),                                  gap 0
                              x_0 - x0,                                            initial state
                              x_2 - f(x_1, u_1), ..., x_N - f(x_{N-1}, u_{N-1}) ) = 0

built from the very functions `problem.functions["f"]`, `["l"]`, `["lf"]` (mapped over the N stages,
so the graph holds one copy of each stage function, whatever N); see `model_functions` for the
case of compiled externals without derivatives.  This order is what fatrop's
structure detection (`structure_detection="auto"`) needs: every stage's gap-closing constraint
`x_{k+1} - F(x_k, u_k)` (coefficient exactly +I on x_{k+1}) first, then that stage's other
equalities; the initial-state constraint is a "path" constraint of stage 0 and therefore sits right
after gap 0.  Ipopt gets the same NLP.

Multipliers: CasADi's Lagrangian is  J + lam_g^T g.  With g_k = x_{k+1} - f(x_k, u_k) and
g_init = x_0 - x0 this is  J + sum_k (-lam_g,k)^T (f - x_{k+1}) + (-lam_g,init)^T (x0 - x_0),
so the costates of `SolverResult` (lam_k = V_x(x_k)) are minus the corresponding lam_g blocks:
costates[0] = -lam_g[init], costates[k+1] = -lam_g[gap k].

Choice of symbolic representation, measured with casadi 3.8.2 (one core) on a random 17-state,
6-control nonlinear model, N = 200, 4 Newton iterations (build = nlpsol construction incl. any JIT
compile; light/heavy = f with ~1.3k/~3.8k SX instructions):

                                 light: build  per iter      heavy: build  per iter
    MX + map (default)                  0.3 s    50-57 ms           0.4 s   150-170 ms
    SX, expand=True                     4-5 s    13-22 ms          38-40 s  160-220 ms
    MX + map, JIT codegen (-O1)         3 s      15-32 ms            5 s     50-60 ms
    (JIT with max_num_dir=1, CodegenOptions.nlp_max_num_dir; with CasADi's default of 64 the
    compile takes 11/40 s)

(lower ends: fatrop, upper: Ipopt).  Expanding forms the whole-horizon SX Hessian symbolically,
which is what makes it slow to build; MX + map holds one stage copy, and its generated C is one
stage function plus a loop.  Default: MX + map; expand for many solves of one small problem;
codegen for long solves of a big one.
"""
from __future__ import annotations

import time
from types import MappingProxyType
from dataclasses import dataclass, field
from typing import Any, Mapping

import casadi as ca
import numpy as np

from ..choices import NLP_SOLVERS
from ..codegen import CodegenOptions
from ..trust import check_compiler, check_flags
from .bounded import BoundExceeded, call_with_wall_bound
from .result import SolverResult
from .transcription import (costates_from_lam_g, kkt_function, kkt_residuals, lam_g_from_costates,  # noqa: F401
                            model_functions, pack_primal, unpack_primal)  # (kkt_residuals re-exported)

# Ipopt defaults of this package (anything here can be overridden by NLPOptions.ipopt_options).
DEFAULT_IPOPT_OPTIONS: Mapping[str, Any] = MappingProxyType({
    "hessian_approximation": "exact",
    "linear_solver": "mumps",
    "acceptable_tol": 1e-7,
    "acceptable_iter": 15,
    "nlp_scaling_method": "gradient-based",
    "sb": "yes",  # no banner
})
# Applied on top when multipliers are given (costates_init): start from the given primal-dual point.
DEFAULT_IPOPT_WARM_START_OPTIONS: Mapping[str, Any] = MappingProxyType({
    "warm_start_init_point": "yes",
    "warm_start_bound_push": 1e-9,
    "warm_start_bound_frac": 1e-9,
    "warm_start_slack_bound_push": 1e-9,
    "warm_start_slack_bound_frac": 1e-9,
    "warm_start_mult_bound_push": 1e-9,
    "mu_init": 1e-9,
})
DEFAULT_FATROP_OPTIONS: Mapping[str, Any] = MappingProxyType({})


@dataclass(frozen=True)
class NLPOptions:
    """Numerics of the multiple-shooting NLP solvers (`NLPSolver`); the home of their defaults.

    The config's `nlp` section uses these names; a value it does not set comes from here.
    """

    # Passed to both solvers (Ipopt `tol`/`max_iter`, fatrop `tol`/`max_iter`).  Cold Ipopt needs
    # ~800 iterations in the saccadic basin of the eye-hand problem (README, solver notes).
    tol: float = 1e-9
    max_iter: int = 1000
    # Wall-time bound of one solve (s; None: none): Ipopt's `max_wall_time` (status
    # Maximum_WallTime_Exceeded).  fatrop has no time limit (and after a NaN in its Hessian it can
    # loop forever), so with a bound it runs in a child process killed at the bound (status
    # `max_wall_time`, the initial guess returned).  10 minutes: a bound for a mistake.
    max_wall_s: float | None = 600.0
    # Print the solver's own iteration table (Ipopt print_level 5, fatrop print_level 5).
    verbose: bool = False
    # None or False builds the NLP from MX calls of the mapped stage functions; True expands it to
    # SX (only possible when f, l, lf are SX functions; slower to build, faster to evaluate).
    expand: bool | None = None
    # Solver options merged over the package defaults (DEFAULT_IPOPT_OPTIONS /
    # DEFAULT_FATROP_OPTIONS), e.g. {"mu_init": 1e-3, "nlp_scaling_method": "none"}.
    ipopt_options: Mapping[str, Any] = field(default_factory=dict)
    fatrop_options: Mapping[str, Any] = field(default_factory=dict)
    # Ipopt options added when multipliers are given (costates_init), merged over
    # DEFAULT_IPOPT_WARM_START_OPTIONS.
    warm_start_options: Mapping[str, Any] = field(default_factory=dict)
    # Extra nlpsol (CasADi-level) options.
    casadi_options: Mapping[str, Any] = field(default_factory=dict)


# ------------------------------------------------------------------------------------------------
def _transcription(problem, model: tuple) -> dict:
    """The NLP {x, p, f, g} as MX, calling the mapped model functions (one stage copy each)."""
    N, nx, nu = problem.N, problem.nx, problem.nu
    w = ca.MX.sym("w", N * (nx + nu) + nx)
    x0 = ca.MX.sym("x0", nx)
    XU = ca.reshape(w[: N * (nx + nu)], nx + nu, N)
    X = XU[:nx, :]
    U = XU[nx:, :]
    xN = w[N * (nx + nu):]
    f, l, lf, _ = model
    f_map = f.map("f_stages", "serial", N, [], [])
    l_map = l.map("l_stages", "serial", N, [], [])
    gaps = ca.horzcat(X[:, 1:], xN) - f_map(X, U)  # (nx, N): x_{k+1} - f(x_k, u_k)
    g = ca.vertcat(gaps[:, 0], X[:, 0] - x0, ca.vec(gaps[:, 1:]))
    J = ca.sum2(l_map(X, U)) + lf(xN)
    return {"x": w, "p": x0, "f": J, "g": g}


def _nlpsol_options(problem, solver: str, opts: NLPOptions, warm_start: bool, all_sx: bool,
                    codegen: CodegenOptions | None) -> dict[str, Any]:
    """The nlpsol options dict for this solver, option set and code generation (None: no JIT)."""
    expand = bool(opts.expand)
    if expand and not all_sx:
        raise ValueError("expand=True needs f, l, lf to be SX functions")
    copts: dict[str, Any] = {"expand": expand, "print_time": bool(opts.verbose), "error_on_fail": False}
    if codegen is not None and codegen.enabled:
        # CasADi's shell plugin joins these into a command line for system(): one program word and
        # flags of the allow-list only (trust.py), whatever the caller built CodegenOptions from
        copts.update({"jit": True, "compiler": "shell",
                      "jit_options": {"compiler": check_compiler(codegen.compiler, "compiler"),
                                      "flags": check_flags(codegen.nlp_flags, "nlp flags"), "verbose": False}})
        if codegen.nlp_max_num_dir is not None:
            copts["oracle_options"] = {"max_num_dir": int(codegen.nlp_max_num_dir)}
    if solver == "ipopt":
        iopts = dict(DEFAULT_IPOPT_OPTIONS)
        iopts.update({"tol": opts.tol, "max_iter": int(opts.max_iter),
                      "print_level": 5 if opts.verbose else 0})
        if opts.max_wall_s is not None:
            iopts["max_wall_time"] = float(opts.max_wall_s)
        if warm_start:
            iopts.update(DEFAULT_IPOPT_WARM_START_OPTIONS)
            iopts.update(opts.warm_start_options)
        iopts.update(opts.ipopt_options)
        copts["ipopt"] = iopts
    else:
        fopts = dict(DEFAULT_FATROP_OPTIONS)
        fopts.update({"tol": opts.tol, "max_iter": int(opts.max_iter),
                      "print_level": 5 if opts.verbose else 0})
        fopts.update(opts.fatrop_options)
        copts.update({"structure_detection": "auto", "equality": [True] * ((problem.N + 1) * problem.nx),
                      "fatrop": fopts})
    copts.update(opts.casadi_options)
    return copts


class NLPSolver:
    """The multiple-shooting NLP of `problem` with Ipopt or fatrop, built once, solved many times.

    Owns the transcription, the nlpsols and the KKT residual function.  Ipopt has two nlpsols: a
    cold one and one with warm_start_init_point=yes for solves given multipliers; the one for
    `warm_start` is built here, the other on first use.
    codegen: None (CasADi's virtual machine) or CodegenOptions: JIT-compile the NLP's functions
    (nlpsol jit=True with codegen.compiler, codegen.nlp_flags, codegen.nlp_max_num_dir; needs a C
    compiler on PATH).
    """

    def __init__(self, problem, solver: str = "ipopt", options: NLPOptions | None = None,
                 codegen: CodegenOptions | None = None, warm_start: bool = False):
        if solver not in NLP_SOLVERS:
            raise ValueError(f"solver must be one of {NLP_SOLVERS}, got {solver!r}")
        self.problem = problem
        self.solver_name = solver
        self.options = options or NLPOptions()
        self.codegen = codegen if codegen is not None and codegen.enabled else None
        t0 = time.perf_counter()
        self.model = model_functions(problem)
        self.transcription = _transcription(problem, self.model)
        self.kkt = kkt_function(problem, self.model)
        self._setup_time = time.perf_counter() - t0
        self._nlpsol: dict[bool, tuple[ca.Function, float]] = {}
        self.nlpsol(warm_start)

    @property
    def build_time_s(self) -> float:
        """Transcription and construction of the nlpsols built so far (incl. any JIT compile)."""
        return self._setup_time + sum(t for _, t in self._nlpsol.values())

    def nlpsol(self, warm_start: bool) -> ca.Function:
        """The CasADi nlpsol for a cold start, or (warm_start) for a start with multipliers."""
        warm_start = bool(warm_start) and self.solver_name == "ipopt"
        if warm_start not in self._nlpsol:
            t0 = time.perf_counter()
            all_sx = all(fn.is_a("SXFunction") for fn in self.model[:3])
            copts = _nlpsol_options(self.problem, self.solver_name, self.options, warm_start, all_sx, self.codegen)
            fn = ca.nlpsol(f"{self.problem.name}_ms_{self.solver_name}", self.solver_name, self.transcription, copts)
            self._nlpsol[warm_start] = (fn, time.perf_counter() - t0)
        return self._nlpsol[warm_start][0]

    def _solve_bounded(self, solver: ca.Function, args: dict) -> tuple[dict, dict]:
        """solver(**args) in a child process killed after options.max_wall_s (fatrop has no time
        limit); past it, the initial guess comes back with stats["wall_bound_exceeded"]."""
        def once():
            sol = solver(**args)
            return dict(sol), dict(solver.stats())  # casadi DMs pickle

        try:
            return call_with_wall_bound(once, self.options.max_wall_s)
        except BoundExceeded:
            ng = (self.problem.N + 1) * self.problem.nx
            return ({"x": ca.DM(args["x0"]), "lam_g": ca.DM.zeros(ng), "f": ca.DM(np.nan)},
                    {"success": False, "return_status": -1, "iter_count": -1, "wall_bound_exceeded": True})

    def solve(self, U0: np.ndarray | None = None, X0: np.ndarray | None = None,
              costates_init: np.ndarray | None = None, x0: np.ndarray | None = None) -> SolverResult:
        """Solve from controls U0 (N, nu) (None: zeros) and states X0 (N+1, nx) (None: the rollout
        of U0).  costates_init (N+1, nx): equality multipliers in the SolverResult convention;
        with Ipopt they are passed as lam_g0 with warm_start_init_point=yes.  fatrop (casadi 3.8
        interface) takes no initial multipliers, so for fatrop only the primal guess is used.
        wall_time_s is the solve alone, the build time is info["build_time_s"]."""
        p = self.problem
        N, nx, nu = p.N, p.nx, p.nu
        x0 = p.x0 if x0 is None else np.asarray(x0, dtype=float).reshape(nx)
        U_init = np.zeros((N, nu)) if U0 is None else np.asarray(U0, dtype=float).reshape(N, nu)
        X_init = p.rollout(U_init, x0)[0] if X0 is None else np.asarray(X0, dtype=float).reshape(N + 1, nx)
        args = {"x0": pack_primal(X_init, U_init), "p": x0, "lbg": 0.0, "ubg": 0.0}
        warm = costates_init is not None and self.solver_name == "ipopt"
        if costates_init is not None:
            args["lam_g0"] = lam_g_from_costates(costates_init, N, nx)
        solver = self.nlpsol(warm)
        t0 = time.perf_counter()
        if self.solver_name == "fatrop" and self.options.max_wall_s is not None:
            sol, stats = self._solve_bounded(solver, args)
        else:
            sol = solver(**args)
            stats = solver.stats()
        wall = time.perf_counter() - t0
        X, U = unpack_primal(np.array(sol["x"]).ravel(), N, nx, nu)
        costates = costates_from_lam_g(np.array(sol["lam_g"]).ravel(), N, nx)
        kkt = kkt_residuals(p, X, U, costates, x0=x0, function=self.kkt)
        status, info = self._report(sol, stats, kkt, warm)
        return SolverResult(
            solver=self.solver_name, X=X, U=U, cost=p.trajectory_cost(X, U), status=status,
            iterations=int(stats.get("iter_count", -1)), wall_time_s=wall, costates=costates,
            cost_history=list(info.get("iteration_log", {}).get("obj", [])), info=info,
        )

    def _report(self, sol, stats: dict, kkt: dict, warm: bool) -> tuple[str, dict[str, Any]]:
        """The status word and the info dict of a finished solve."""
        info: dict[str, Any] = {
            "success": bool(stats.get("success", False)),
            "unified_return_status": str(stats.get("unified_return_status", "")),
            "build_time_s": self._setup_time + self._nlpsol[warm][1],  # incl. any JIT compile
            "objective": float(sol["f"]),
            "kkt_primal": kkt["primal"],
            "kkt_dual": kkt["dual"],
            "warm_start_multipliers": warm,
            "codegen": self.codegen is not None,
            "model_functions": self.model[3],
            "expand": bool(self.options.expand),
            "n_eval": {k[len("n_call_"):]: int(v) for k, v in stats.items() if k.startswith("n_call_")},
            "t_wall_eval_s": {k[len("t_wall_"):]: float(v) for k, v in stats.items()
                              if k.startswith("t_wall_")},
        }
        if self.solver_name == "ipopt":
            status = str(stats["return_status"])
            log = stats.get("iterations") or {}
            iteration_log = {k: [float(v) for v in vals] for k, vals in log.items()
                             if isinstance(vals, (list, tuple))}
            if iteration_log.get("inf_pr"):
                # Ipopt's own final values: inf_pr unscaled constraint violation, inf_du scaled.
                info["primal_infeasibility"] = iteration_log["inf_pr"][-1]
                info["dual_infeasibility"] = iteration_log["inf_du"][-1]
                info["infeasibility_source"] = "ipopt"
            info["iteration_log"] = iteration_log
        else:
            flag = int(stats.get("return_status", -99))
            info["fatrop_return_flag"] = flag
            # fatrop's C interface reports an integer flag only; 0 is success.
            status = "Solve_Succeeded" if flag == 0 else f"fatrop_return_flag_{flag}"
            if stats.get("wall_bound_exceeded"):
                status = "max_wall_time"
            info["fatrop_structure"] = {k: stats.get(k) for k in ("N", "nx", "nu", "ng")}
            info["fatrop_timing"] = dict(stats.get("fatrop", {}))
        if "primal_infeasibility" not in info:
            info["primal_infeasibility"] = kkt["primal"]
            info["dual_infeasibility"] = kkt["dual"]
            info["infeasibility_source"] = "kkt_residuals"
        return status, info


def solve_nlp(problem, U0: np.ndarray | None = None, X0: np.ndarray | None = None, solver: str = "ipopt",
              costates_init: np.ndarray | None = None, options: NLPOptions | None = None,
              codegen: CodegenOptions | None = None) -> SolverResult:
    """One solve of the multiple-shooting NLP: `NLPSolver(problem, solver, options, codegen)
    .solve(U0, X0, costates_init)` (builds the solver every call; hold an NLPSolver to reuse it)."""
    return NLPSolver(problem, solver, options, codegen, costates_init is not None).solve(U0, X0, costates_init)
