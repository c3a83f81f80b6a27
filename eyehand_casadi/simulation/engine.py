"""Closed-loop trials of a plan in generated code (issue 10): the true world, real observations, the
EKF, and a policy, for thousands of trials.

One trial step is a CasADi SX function (`trial_step`): the true state moves by eq. 2 and 5 plus
process noise, the 14 uncertain coordinates are observed after the step with noise W (eq. 6-8) at
the TRUE state, and the EKF predicts (eq. 2, 5) and updates with the innovation, W at the ESTIMATED
mean (eq. 3, 4), the covariance in the problem's belief representation.  The control is
u = U_k + K_k (b - B_k) with b = [estimated mean, covariance parameters].  The step is `mapaccum`ed
over n steps and mapped over a block of trials (`trial_block`), compiled once (codegen's cache);
`SegmentRunner` calls it block by block, the blocks split over `workers` threads (the evaluation
releases the GIL).  NEES is computed in the same generated code.

Policies:
- `open_loop`: U replayed (K = 0);
- `feedback`: DDP's local policy about the plan, u = U + K (b - B);
- `replan`: every `replan_every` steps, re-solve from the current belief over the remaining
  horizon (the task ends at the fixed time N tau), warm-started by the shifted plan (its controls
  and beliefs); between replans the feedback policy of the newest plan.  The solves are a Python
  loop (one per trial and replan), the segments between them generated code; trials are split
  over `workers` forked processes.

Signatures:

    TrialPlan(U (N, 6), X (N+1, nx), K (N, 6, nx) | None);  as_plan(obj) for a TrialPlan, a
        solution.npz mapping (controls, belief, gains) or a SolverResult (U, X, info["gains"])
    TrialBatch(true_states (T, N+1, 17), beliefs (T, N+1, nx), controls (T, N, 6), nees (T, N+1),
               policy, nees_dof = 14, info = {})
    simulate_trials(problem, plan, policy, worlds, *, replan_every=5, solver_factory=None, workers=1,
                    chunk=None, executor=None, codegen=CodegenOptions()) -> TrialBatch
    reference_trials(problem, plan, policy, worlds, *, replan_every=5, solver_factory=None,
                     observation_noise_at="true") -> TrialBatch
    mean_plan(problem, U (N, 6), K_mean (N, 6, 17) | None) -> TrialPlan   # e.g. a certainty-equivalent plan
    TrialEngine(problem, codegen=CodegenOptions(), workers=1, solver_factory=None, block=50, log=None,
                replanner=None)
        .run(plan, policy, worlds, *, replan_every=5, chunk=None, executor=None) -> TrialBatch
        .run_part(plan, policy, worlds, replan_every=5) -> part;  join_parts([part, ...], policy) -> TrialBatch
    nees_band(trials, dof=14, level=0.95) -> (lo, hi) of the trial-average NEES at one time
    default_solver_factory(codegen=CodegenOptions(), options=None) -> (OptimalControlProblem -> DDPSolver)
    horizon_problem(problem, N_remaining, x0) -> OptimalControlProblem

A TrialEngine is built once per problem (its compiled blocks and replanning solvers) and run many
times; `simulate_trials` builds one per call.
`solver_factory(ocp)` returns an object whose `solve(U0, X0)` gives a SolverResult (U, X, status,
info["gains"]); one is built per remaining horizon and reused for every trial (its ocp.x0 is set to
the trial's belief before each solve).  `executor`: an object with `map(fn, items) -> list` (order
kept); None: threads in the generated map (open_loop, feedback) or forked local processes
(replan, `executors.LocalExecutor`); `chunk`: trials per executor item.  The functions `run` hands
to `map` are closures over the engine (inherited by forked processes, not picklable); on a dask
cluster a picklable job builds the engine once per worker and calls `run_part` on its chunk, and
`join_parts` joins the chunks (pipeline.WorkerTrials).  The results do not depend on workers,
chunk, block or executor (tested).
"""
from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from collections.abc import Mapping
from dataclasses import dataclass, field
from statistics import NormalDist

import casadi as ca
import numpy as np

from ..choices import POLICIES
from ..codegen import CodegenOptions, compile_functions
from ..executors import LocalExecutor
from ..model import layout
from ..model.belief import _forward_substitution
from ..model.dynamics import mean_step
from ..model.observation import observation_variances
from ..ocp import OptimalControlProblem, batched_functions
from ..problem import EyeHandProblem, belief_step
from ..solvers.common import DDPOptions
from ..solvers.ddp import DDPSolver
from .reference import NumpyTrialModel, numpy_segment, process_noise_root
from .worlds import TrialWorlds

NEES_DOF = layout.N_UNCERTAIN
BLOCK_TRIALS = 50  # trials per generated call (the last block is padded)


@dataclass(frozen=True)
class TrialPlan:
    """A plan as the policies use it: controls U (N, 6), beliefs X (N+1, nx), gains K (N, 6, nx)."""

    U: np.ndarray
    X: np.ndarray
    K: np.ndarray | None = None


@dataclass
class TrialBatch:
    """T closed-loop trials of one policy (stage index second)."""

    true_states: np.ndarray  # (T, N+1, 17)
    beliefs: np.ndarray      # (T, N+1, nx): the EKF's mean (17) and covariance parameters
    controls: np.ndarray     # (T, N, 6) applied
    nees: np.ndarray         # (T, N+1) of the 14 uncertain coordinates against the EKF covariance
    policy: str
    nees_dof: int = NEES_DOF
    # replan: replan_status (counts by solver status), replan_solves, replan_iterations,
    # replan_solve_time_s (summed over the solves of all workers)
    info: dict = field(default_factory=dict)


def nees_band(trials: int, dof: int = NEES_DOF, level: float = 0.95) -> tuple[float, float]:
    """The central `level` interval of the trial-average NEES of a consistent filter at one time:
    chi-square(trials * dof) / trials, by the Wilson-Hilferty cube-root normal approximation
    (relative error ~1e-4 at trials * dof >= 100; no scipy)."""
    n = _check_int("trials", trials) * dof
    z = NormalDist().inv_cdf(0.5 + level / 2)
    c = 2.0 / (9.0 * n)
    return tuple(float(n * (1 - c + s * z * math.sqrt(c)) ** 3 / trials) for s in (-1.0, 1.0))


def as_plan(plan) -> TrialPlan:
    """A TrialPlan from a TrialPlan, a solution.npz mapping or a SolverResult."""
    if isinstance(plan, TrialPlan):
        return plan
    if isinstance(plan, Mapping) or hasattr(plan, "files"):  # dict or NpzFile
        keys = set(plan.files) if hasattr(plan, "files") else set(plan)
        for key in ("controls", "belief"):
            if key not in keys:
                raise ValueError(f"plan.{key}: missing (solution.npz has controls, belief, gains)")
        return TrialPlan(np.asarray(plan["controls"], float), np.asarray(plan["belief"], float),
                         np.asarray(plan["gains"], float) if "gains" in keys else None)
    if hasattr(plan, "U") and hasattr(plan, "X"):
        gains = getattr(plan, "info", {}).get("gains")
        return TrialPlan(np.asarray(plan.U, float), np.asarray(plan.X, float),
                         None if gains is None else np.asarray(gains, float))
    raise ValueError("plan: expected a TrialPlan, a solution.npz mapping or a SolverResult")


def mean_plan(problem: EyeHandProblem, U: np.ndarray, K_mean: np.ndarray | None = None) -> TrialPlan:
    """A plan of controls U (N, 6) (e.g. a certainty-equivalent plan on the 17 means) in the
    problem's belief coordinates: X the nominal belief rollout of U (eq. 2, 4, 5), K the gains on
    the mean K_mean (N, 6, 17) and zero on the covariance parameters (None: no gains)."""
    U = np.asarray(U, float)
    X, _ = problem.ocp.rollout(U)
    if K_mean is None:
        return TrialPlan(U, X, None)
    K = np.zeros((problem.N, problem.ocp.nu, problem.ocp.nx))
    K[:, :, :layout.NX_MEAN] = np.asarray(K_mean, float)
    return TrialPlan(U, X, K)


def _check_shape(name: str, a: np.ndarray, shape: tuple):
    if a.shape != shape:
        raise ValueError(f"plan.{name}: expected shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"plan.{name}: expected finite numbers")


def checked_plan(problem: EyeHandProblem, plan, policy: str) -> TrialPlan:
    """The plan as float arrays of the problem's shapes; K = 0 for open_loop."""
    plan = as_plan(plan)
    N, nx, nu = problem.N, problem.ocp.nx, problem.ocp.nu
    _check_shape("controls", plan.U, (N, nu))
    _check_shape("belief", plan.X, (N + 1, nx))
    if policy == "open_loop":
        return TrialPlan(plan.U, plan.X, np.zeros((N, nu, nx)))
    if plan.K is None:
        raise ValueError(f"plan.gains: policy {policy} needs the plan's feedback gains (N, 6, nx)")
    _check_shape("gains", plan.K, (N, nu, nx))
    return plan


def _check_int(name: str, value, lo: int = 1, allow_none: bool = False):
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ValueError(f"{name}: expected an integer >= {lo}, got {value!r}")
    return int(value)


def _check_worlds(problem: EyeHandProblem, worlds: TrialWorlds):
    if not isinstance(worlds, TrialWorlds):
        raise ValueError("worlds: expected TrialWorlds (sample_worlds, zero_noise_worlds)")
    T, N = worlds.trials, problem.N
    want = {"x0_true": (T, layout.NX_MEAN), "process": (T, N, layout.N_UNCERTAIN),
            "observation": (T, N, layout.N_UNCERTAIN)}
    for name, shape in want.items():
        if getattr(worlds, name).shape != shape:
            raise ValueError(f"worlds.{name}: expected shape {shape} (N = {N}), got {getattr(worlds, name).shape}")


# ------------------------------------------------------------------------------------------------
# The generated trial step
# ------------------------------------------------------------------------------------------------
def trial_step(problem: EyeHandProblem) -> ca.Function:
    """One closed-loop step (SX): (x, b, u_ff, K (column-major, 6 nx), B, xi_process, xi_obs) ->
    (x', b', u), u = u_ff + K (b - B).

    True state: x' = f_mean(x, u) + R_Q xi_process on the uncertain coordinates (eq. 2, 5);
    observation z = x'_unc + sqrt(W(x)) xi_obs (eq. 6-8 at the true state); EKF: the planner's
    belief step (eq. 2, 5, 4, W at the estimated mean) plus the innovation term K_kf (z - s_pred),
    K_kf = Sigma' W^-1 (the gain H (H + W)^-1 written with the posterior, which eq. 4 already gives).
    """
    p, rep = problem.params, problem.representation
    nm, nx, nu, nunc = layout.NX_MEAN, problem.ocp.nx, layout.NU, layout.N_UNCERTAIN
    x, b = ca.SX.sym("x", nm), ca.SX.sym("b", nx)
    uff, Kc, bref = ca.SX.sym("u_ff", nu), ca.SX.sym("K", nu * nx), ca.SX.sym("B", nx)
    xi_p, xi_o = ca.SX.sym("xi_process", nunc), ca.SX.sym("xi_observation", nunc)
    u = uff + ca.mtimes(ca.reshape(Kc, nu, nx), b - bref)
    s, P = b[:nm], b[nm:]
    s_pred, P_next = belief_step(s, P, u, rep, p)
    W_est = observation_variances(s, p)
    unc = list(layout.UNCERTAIN_COORDS)
    R_Q = process_noise_root(problem)
    diagonal_q = np.count_nonzero(R_Q - np.diag(np.diag(R_Q))) == 0
    noise = ca.DM(np.diag(R_Q)) * xi_p if diagonal_q else ca.mtimes(ca.DM(R_Q), xi_p)
    scatter = ca.DM(ca.sparsify(ca.DM(np.eye(nm)[:, unc])))  # 14 uncertain coordinates -> 17
    x_next = mean_step(x, u, p) + ca.mtimes(scatter, noise)
    z = x_next[unc] + ca.sqrt(observation_variances(x, p)) * xi_o
    weighted = (z - s_pred[unc]) / W_est
    if rep.name == "full":
        correction = ca.mtimes(rep.covariance(P_next), weighted)
    else:
        correction = rep.variances(P_next) * weighted
    b_next = ca.vertcat(s_pred + ca.mtimes(scatter, correction), P_next)
    return ca.Function("trial_step", [x, b, uff, Kc, bref, xi_p, xi_o],
                       [x_next, b_next, u, nees_function(problem)(x_next, b_next)],
                       ["x", "b", "u_ff", "K", "B", "xi_process", "xi_observation"],
                       ["x_next", "b_next", "u", "nees"])


def nees_function(problem: EyeHandProblem) -> ca.Function:
    """(x (17), b (nx)) -> e^T Sigma^-1 e, e = x - mean on the 14 uncertain coordinates (SX; the full
    covariance through its Cholesky factor and a forward substitution, no inverse)."""
    rep = problem.representation
    x, b = ca.SX.sym("x", layout.NX_MEAN), ca.SX.sym("b", problem.ocp.nx)
    unc = list(layout.UNCERTAIN_COORDS)
    e = x[unc] - b[unc]
    P = b[layout.NX_MEAN:]
    if rep.name == "full":
        L = ca.chol(rep.covariance(P)).T  # casadi's chol gives the upper factor R, Sigma = R^T R
        y = _forward_substitution(L, e)
        value = ca.dot(y, y)
    else:
        value = ca.sum1(e * e / rep.variances(P))
    return ca.Function("nees", [x, b], [value], ["x", "b"], ["nees"])


def trial_block(problem: EyeHandProblem, n: int, m: int, shared: bool) -> ca.Function:
    """`trial_step` accumulated over n steps, mapped over a block of m trials.

    (x0 (17, m), b0 (nx, m), U, K, B, XI_p (14, n m), XI_o (14, n m)) -> (X (17, (n+1) m),
    Bel (nx, (n+1) m), U_applied (6, n m), NEES (1, (n+1) m)), columns trial-major (trial j's steps
    together: the C-order arrays (m, n+1, d)), states 0..n.  shared: one plan for the m trials,
    U (6, n), K (6 nx, n) (each K_k column-major), B (nx, n); else one per trial, (., n m)."""
    step = trial_step(problem)
    accumulated = step.mapaccum("steps", n, 2)
    ins = accumulated.mx_in()
    X, Bel, U, nees = accumulated(*ins)
    nees0 = nees_function(problem)(ins[0], ins[1])
    segment = ca.Function(f"trial_segment_{n}", ins, [ca.horzcat(ins[0], X), ca.horzcat(ins[1], Bel), U,
                                                       ca.horzcat(nees0, nees)])
    reduce = [2, 3, 4] if shared else []
    return segment.map(f"trial_block_{n}x{m}{'_shared' if shared else ''}", "serial", m, reduce, [], {})


class SegmentRunner:
    """Compiled segments of n steps over blocks of `block` trials, the blocks split over `threads`
    Python threads (CasADi's "thread" map of the compiled block was slower than one thread here).

    `__call__(x0 (T, 17), b0 (T, nx), U (T|1, n, 6), K (T|1, n, 6, nx), B (T|1, n, nx), XI_p, XI_o
    (T, n, 14))` -> (X (T, n+1, 17), Bel (T, n+1, nx), U (T, n, 6), NEES (T, n+1)), states 0..n; a plan with leading size 1 is shared
    by all trials (one copy).  The last block is padded by repeating its last trial (discarded);
    each call is evaluated through Function.buffer() on numpy arrays."""

    def __init__(self, problem: EyeHandProblem, codegen: CodegenOptions = CodegenOptions(), threads: int = 1,
                 block: int = BLOCK_TRIALS, log=None):
        self.problem, self.codegen = problem, codegen
        self.threads, self.block = max(1, int(threads)), int(block)
        self.log = log or (lambda msg: None)
        self._blocks: dict[tuple, ca.Function] = {}
        self.build_info: dict[tuple, dict] = {}

    def compiled(self, n: int, shared: bool) -> ca.Function:
        """The block function of n steps (compiled, cached on disk)."""
        key = (n, shared)
        if key not in self._blocks:
            fun = trial_block(self.problem, n, self.block, shared)
            if self.codegen.enabled:
                compiled, info = compile_functions({fun.name(): fun}, f"{self.problem.ocp.name}_{fun.name()}",
                                                   self.codegen.compiler, self.codegen.flags, self.codegen.cache_dir,
                                                   self.log)
                fun = compiled[fun.name()]
                self.build_info[key] = info.as_dict()
            self._blocks[key] = fun
        return self._blocks[key]

    def __call__(self, x0, b0, U, K, B, xi_p, xi_o):
        T, n = xi_p.shape[0], xi_p.shape[1]
        shared = U.shape[0] == 1
        fun = self.compiled(n, shared)
        m = self.block
        calls = math.ceil(T / m)
        pad = calls * m - T

        def trials(a):  # (T, ...) -> (padded, ...), C-contiguous
            a = np.ascontiguousarray(a, dtype=float)
            return np.concatenate([a, np.repeat(a[-1:], pad, axis=0)]) if pad else a

        plan = [U, np.swapaxes(K, -1, -2).reshape(K.shape[:2] + (-1,)), B]
        plan = [np.ascontiguousarray(a, float) for a in plan] if shared else [trials(a) for a in plan]
        args = [trials(a) for a in (x0, b0)] + plan + [trials(a) for a in (xi_p, xi_o)]
        outs = [np.empty((calls * m, n + 1, layout.NX_MEAN)), np.empty((calls * m, n + 1, b0.shape[1])),
                np.empty((calls * m, n, layout.NU)), np.empty((calls * m, n + 1))]

        def evaluate(blocks: range):  # one buffer per thread (CasADi releases the GIL while it evaluates)
            buf, ev = fun.buffer()
            for c in blocks:
                rows = slice(c * m, (c + 1) * m)
                for j, a in enumerate(args):
                    buf.set_arg(j, memoryview((a if shared and j in (2, 3, 4) else a[rows]).reshape(-1)))
                for j, a in enumerate(outs):
                    buf.set_res(j, memoryview(a[rows].reshape(-1)))
                ev()
                if buf.ret() != 0:
                    raise RuntimeError("the generated trial segment failed to evaluate")

        threads = min(self.threads, calls)
        if threads <= 1:
            evaluate(range(calls))
        else:
            bounds = np.linspace(0, calls, threads + 1).astype(int)
            with ThreadPoolExecutor(threads) as pool:
                list(pool.map(evaluate, [range(lo, hi) for lo, hi in zip(bounds[:-1], bounds[1:])]))
        return tuple(a[:T] for a in outs)


def numpy_runner(problem: EyeHandProblem, observation_noise_at: str = "true"):
    """The reference's segment runner (same call as SegmentRunner), plain numpy."""
    model = NumpyTrialModel(problem, observation_noise_at)
    return lambda *args: numpy_segment(model, *args)


# ------------------------------------------------------------------------------------------------
# Policies
# ------------------------------------------------------------------------------------------------
def horizon_problem(problem: EyeHandProblem, N_remaining: int, x0: np.ndarray | None = None) -> OptimalControlProblem:
    """The problem's OCP over the last N_remaining steps (the same f, l, lf: the costs do not depend
    on time), its per-stage (possibly compiled) functions reused."""
    ocp = problem.ocp
    functions = dict(ocp.functions)
    functions.update(batched_functions(functions, N_remaining))
    return OptimalControlProblem(ocp.f, ocp.l, ocp.lf, ocp.x0 if x0 is None else x0, N_remaining,
                                 name=ocp.name, state_names=ocp.state_names, control_names=ocp.control_names,
                                 functions=functions, supplied=ocp.supplied)


def default_solver_factory(codegen: CodegenOptions = CodegenOptions(), options: DDPOptions | None = None):
    """ocp -> DDPSolver(ocp, options, "compiled", codegen) (the compiled iteration from the cache)."""
    return lambda ocp: DDPSolver(ocp, options or DDPOptions(), "compiled", codegen, log=lambda msg: None)


def _full_horizon(problem: EyeHandProblem, plan: TrialPlan, worlds: TrialWorlds, runner):
    """open_loop / feedback: one segment of N steps, the plan shared by all trials."""
    T = worlds.trials
    b0 = np.tile(plan.X[0], (T, 1))
    X, Bel, U, nees = runner(worlds.x0_true, b0, plan.U[None], plan.K[None], plan.X[None, :-1],
                             worlds.process, worlds.observation)
    return X, Bel, U, nees, {}


class Replanner:
    """Solves each trial's remaining-horizon problem from its belief, one solver per horizon
    (built on first use with `solver_factory`, then reused for every trial and replan).

    A planner in other coordinates (e.g. a certainty-equivalent one on the mean only) subclasses it:
    `solver(N_remaining)` and `solve(b, U0, X0, old) -> (TrialPlan, stats)` with the plan in the
    engine problem's belief coordinates; `TrialEngine(..., replanner=...)` takes it."""

    def __init__(self, problem: EyeHandProblem, solver_factory):
        self.problem, self.factory = problem, solver_factory
        self._solvers: dict[int, object] = {}

    def solver(self, N_remaining: int):
        if N_remaining not in self._solvers:
            self._solvers[N_remaining] = self.factory(horizon_problem(self.problem, N_remaining))
        return self._solvers[N_remaining]

    def solve(self, b: np.ndarray, U0: np.ndarray, X0: np.ndarray, old: TrialPlan) -> tuple[TrialPlan, dict]:
        """The new plan from belief b, warm-started by (U0, X0), and {status, iterations, solve_time_s};
        the old (shifted) plan if the solve gives no finite plan (status "failed").  Gains: zero if
        the solver has none."""
        solver = self.solver(U0.shape[0])
        solver.problem.x0 = np.array(b, float)
        failed = {"status": "failed", "iterations": 0, "solve_time_s": 0.0}
        try:
            res = solver.solve(U0, X0)
        except ValueError:  # an initial rollout that is not finite
            return old, failed
        gains = res.info.get("gains")
        if gains is None:
            gains = np.zeros(U0.shape + (b.size,))
        if not (np.all(np.isfinite(res.U)) and np.all(np.isfinite(res.X)) and np.all(np.isfinite(gains))):
            return old, dict(failed, iterations=res.iterations, solve_time_s=res.wall_time_s)
        stats = {"status": res.status, "iterations": int(res.iterations), "solve_time_s": float(res.wall_time_s)}
        return TrialPlan(np.asarray(res.U), np.asarray(res.X), np.asarray(gains)), stats


def _replan(problem: EyeHandProblem, plan: TrialPlan, worlds: TrialWorlds, runner, replanner: Replanner,
            every: int):
    """The receding-horizon policy on a group of trials: solve at t = every, 2 every, ... < N (at
    t = 0 the belief is the planner's prior: the plan itself), segments of `every` steps between."""
    T, N = worlds.trials, problem.N
    plans = [plan] * T  # each trial's newest plan, starting at its time plan_t[i]
    plan_t = np.zeros(T, dtype=int)
    x, b = worlds.x0_true.copy(), np.tile(plan.X[0], (T, 1))
    Xs, Bs, Us, Ns = [x[:, None]], [b[:, None]], [], [None]
    stats = {"replan_status": {}, "replan_iterations": 0, "replan_solves": 0, "replan_solve_time_s": 0.0}
    for t0 in range(0, N, every):
        n = min(every, N - t0)
        if t0 > 0:
            for i in range(T):
                off = t0 - plan_t[i]
                old = TrialPlan(plans[i].U[off:], plans[i].X[off:], plans[i].K[off:])
                plans[i], st = replanner.solve(b[i], old.U, old.X, old)
                plan_t[i] = t0
                stats["replan_status"][st["status"]] = stats["replan_status"].get(st["status"], 0) + 1
                stats["replan_iterations"] += st["iterations"]
                stats["replan_solves"] += 1
                stats["replan_solve_time_s"] += st["solve_time_s"]
        offs = [t0 - plan_t[i] for i in range(T)]
        U = np.stack([plans[i].U[o:o + n] for i, o in enumerate(offs)])
        K = np.stack([plans[i].K[o:o + n] for i, o in enumerate(offs)])
        B = np.stack([plans[i].X[o:o + n] for i, o in enumerate(offs)])
        X, Bel, Ua, nees = runner(x, b, U, K, B, worlds.process[:, t0:t0 + n], worlds.observation[:, t0:t0 + n])
        x, b = X[:, -1], Bel[:, -1]
        Xs.append(X[:, 1:])
        Bs.append(Bel[:, 1:])
        Us.append(Ua)
        Ns[0] = nees[:, :1] if Ns[0] is None else Ns[0]
        Ns.append(nees[:, 1:])
    return (np.concatenate(Xs, axis=1), np.concatenate(Bs, axis=1), np.concatenate(Us, axis=1),
            np.concatenate(Ns, axis=1), stats)


# ------------------------------------------------------------------------------------------------
# Workers
# ------------------------------------------------------------------------------------------------
def trial_slices(T: int, size: int) -> list[slice]:
    """Trials 0..T-1 as consecutive slices of `size` (the last one shorter)."""
    return [slice(a, min(a + size, T)) for a in range(0, T, size)]


def join_parts(parts: list, policy: str) -> TrialBatch:
    """One TrialBatch of the chunks' parts (X, Bel, U, NEES, info; `TrialEngine.run_part`), in trial order."""
    X, Bel, U, nees = (parts[0][j] if len(parts) == 1 else np.concatenate([p[j] for p in parts]) for j in range(4))
    info: dict = {}
    for p in parts:
        for key, value in p[4].items():
            if isinstance(value, dict):
                counts = info.setdefault(key, {})
                for k, v in value.items():
                    counts[k] = counts.get(k, 0) + v
            else:
                info[key] = info.get(key, 0) + value
    return TrialBatch(X, Bel, U, nees, policy, NEES_DOF, info)


def _checked(problem, plan, policy, worlds, replan_every):
    if policy not in POLICIES:
        raise ValueError(f"policy: expected one of {', '.join(POLICIES)}, got {policy!r}")
    _check_int("replan_every", replan_every)
    _check_worlds(problem, worlds)
    return checked_plan(problem, plan, policy)


class TrialEngine:
    """The closed-loop trials of one problem, built once (compiled segments, replanning solvers),
    run many times (plans, policies, worlds).

    workers: threads of the generated map (open_loop, feedback) or forked processes (replan);
    solver_factory: ocp -> solver for `replan` (default `default_solver_factory(codegen)`);
    replanner: a `Replanner` to use instead (then solver_factory is not used);
    block: trials per generated call."""

    def __init__(self, problem: EyeHandProblem, codegen: CodegenOptions = CodegenOptions(), workers: int = 1,
                 solver_factory=None, block: int = BLOCK_TRIALS, log=None, replanner: Replanner | None = None):
        self.problem, self.codegen = problem, codegen
        self.workers = _check_int("workers", workers)
        self.runner = SegmentRunner(problem, codegen, self.workers, _check_int("block", block), log)
        self.serial_runner = self.runner if self.workers == 1 else SegmentRunner(problem, codegen, 1, block, log)
        self.replanner = replanner or Replanner(problem, solver_factory or default_solver_factory(codegen))

    def prepare(self, policy: str, replan_every: int = 5):
        """Build (or load) what `policy` needs: done by `run` on first use, and before forking."""
        N = self.problem.N
        if policy != "replan":
            self.runner.compiled(N, True)
            return
        for n in {min(replan_every, N), N % replan_every}:
            if n:
                self.serial_runner.compiled(n, False)
        for t0 in range(replan_every, N, replan_every):  # one solver per remaining horizon, inherited by forks
            self.replanner.solver(N - t0)

    def run_part(self, plan, policy: str, worlds: TrialWorlds, replan_every: int = 5) -> tuple:
        """The trials of `worlds` (e.g. one chunk) in this process: (X, Bel, U, NEES, info), which
        `join_parts` makes a TrialBatch.  A picklable job that builds the engine once per worker
        and calls this is how the trials run on a cluster (pipeline.WorkerTrials)."""
        plan = _checked(self.problem, plan, policy, worlds, replan_every)
        self.prepare(policy, replan_every)
        return self._part(plan, policy, worlds, replan_every)

    def _part(self, plan: TrialPlan, policy: str, worlds: TrialWorlds, replan_every: int) -> tuple:
        """run_part of a plan and worlds already checked, the engine prepared."""
        if policy != "replan":
            return _full_horizon(self.problem, plan, worlds, self.runner)
        return _replan(self.problem, plan, worlds, self.serial_runner, self.replanner, replan_every)

    def run(self, plan, policy: str, worlds: TrialWorlds, *, replan_every: int = 5, chunk: int | None = None,
            executor=None) -> TrialBatch:
        """The trials of `worlds` under `policy` (module docstring); chunk: trials per job."""
        plan = _checked(self.problem, plan, policy, worlds, replan_every)
        chunk = _check_int("chunk", chunk, allow_none=True)
        T = worlds.trials
        self.prepare(policy, replan_every)  # before forking: the workers inherit what it builds
        run = lambda sl: self._part(plan, policy, worlds.subset(sl), replan_every)  # noqa: E731
        if policy != "replan":
            chunks = trial_slices(T, chunk or T)
            return join_parts(executor.map(run, chunks) if executor is not None else [run(sl) for sl in chunks], policy)
        chunks = trial_slices(T, chunk or math.ceil(T / (self.workers if executor is None else 1)))
        if executor is not None:
            return join_parts(executor.map(run, chunks), policy)
        with LocalExecutor(self.workers) as pool:
            return join_parts(pool.map(run, chunks), policy)


def simulate_trials(problem: EyeHandProblem, plan, policy: str, worlds: TrialWorlds, *, replan_every: int = 5,
                    solver_factory=None, workers: int = 1, chunk: int | None = None, executor=None,
                    codegen: CodegenOptions = CodegenOptions()) -> TrialBatch:
    """`TrialEngine(problem, codegen, workers, solver_factory).run(plan, policy, worlds, ...)` (builds the
    engine every call: hold a TrialEngine to run many batches)."""
    _checked(problem, plan, policy, worlds, replan_every)
    return TrialEngine(problem, codegen, workers, solver_factory).run(plan, policy, worlds, replan_every=replan_every,
                                                                     chunk=chunk, executor=executor)


def reference_trials(problem: EyeHandProblem, plan, policy: str, worlds: TrialWorlds, *, replan_every: int = 5,
                     solver_factory=None, observation_noise_at: str = "true") -> TrialBatch:
    """The same trials with the plain numpy loop (`reference.numpy_segment`): the oracle.
    observation_noise_at="estimate": the diagnostic world of `reference` (W at the estimated mean)."""
    plan = _checked(problem, plan, policy, worlds, replan_every)
    runner = numpy_runner(problem, observation_noise_at)
    if policy != "replan":
        return join_parts([_full_horizon(problem, plan, worlds, runner)], policy)
    replanner = Replanner(problem, solver_factory or default_solver_factory())
    return join_parts([_replan(problem, plan, worlds, runner, replanner, replan_every)], policy)
