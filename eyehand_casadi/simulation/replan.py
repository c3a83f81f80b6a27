"""The replan policy (see simulation.engine): every `replan_every` steps a re-solve from the
current belief over the remaining horizon (`horizon_problem`, `Replanner`), the segments between
the re-solves in generated code."""
from __future__ import annotations

import numpy as np

from ..codegen import CodegenOptions
from ..ocp import OptimalControlProblem
from ..problem import EyeHandProblem
from ..solvers.common import DDPOptions
from ..solvers.ddp import DDPSolver
from ..solvers.rollout import forward_pass
from .plans import TrialPlan, gate_feedback_gains
from .worlds import TrialWorlds


# ------------------------------------------------------------------------------------------------
# Policies
# ------------------------------------------------------------------------------------------------
def horizon_problem(problem: EyeHandProblem, N_remaining: int, x0: np.ndarray | None = None) -> OptimalControlProblem:
    """The problem's OCP over the last N_remaining steps (the same f, l, lf: the costs do not depend
    on time), its per-stage (possibly compiled) functions reused."""
    ocp = problem.ocp
    functions = ocp.functions.per_stage()  # their batches over N_remaining built on first use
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
        """The new plan from belief b, warm-started by the policy the trial is executing, and
        {status, iterations, solve_time_s}; the old (shifted) plan if the solve gives no finite plan
        (status "failed").  The new plan's gains are `gate_feedback_gains` of DDP's (the policy
        between re-solves); zero if the solver has none.

        The warm start is the rollout from b of the old plan's policy, u = U0 + K_old (x - X0)
        (`policy_rollout`): feasible by construction, so DDP's first step is a line search from a
        trajectory it can compare with.  Handing DDP (U0, X0) itself, an infeasible start when b !=
        X0[0], made its first forward pass a tracking step accepted at the first finite alpha,
        whatever its cost (issue 10's note: 0.61 -> 3.65, lambda to 1e7; N 40, 40 rigid worlds,
        replan every 8: the first step raised the cost in 89% of the re-solves, up to 74x)."""
        solver = self.solver(U0.shape[0])
        solver.problem.x0 = np.array(b, float)
        failed = {"status": "failed", "iterations": 0, "solve_time_s": 0.0}
        U_warm = policy_rollout(solver, U0, X0, old.K)
        if U_warm is None:
            return old, failed
        try:
            res = solver.solve(U_warm)
        except ValueError:  # an initial rollout that is not finite
            return old, failed
        gains = res.info.get("gains")
        if gains is None:
            gains = np.zeros(U0.shape + (b.size,))
        if not (np.all(np.isfinite(res.U)) and np.all(np.isfinite(res.X)) and np.all(np.isfinite(gains))):
            return old, dict(failed, iterations=res.iterations, solve_time_s=res.wall_time_s)
        stats = {"status": res.status, "iterations": int(res.iterations), "solve_time_s": float(res.wall_time_s)}
        X = np.asarray(res.X)
        return TrialPlan(np.asarray(res.U), X, gate_feedback_gains(X, np.asarray(gains), self.problem.params.eta)), stats


def policy_rollout(solver, U0: np.ndarray, X0: np.ndarray, K: np.ndarray | None) -> np.ndarray | None:
    """The controls of the policy u_k = U0_k + K_k (x_k - X0_k) rolled out in the solver's problem
    from its x0 (the nominal belief dynamics, eq. 2-5), or None if that rollout is not finite.
    K None: U0 itself (open loop)."""
    if K is None:
        return np.array(U0, float)
    engine = getattr(solver, "engine", None)
    if engine is not None:
        _, U, J = engine.rollout(X0, U0, np.zeros_like(U0), K, 0.0)
    else:  # a solver without DDP's engine: the numpy closed-loop rollout of its problem
        _, U, J = forward_pass(solver.problem, X0, U0, np.zeros_like(U0), K, 0.0)
    return U if np.all(np.isfinite(U)) and np.isfinite(J) else None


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
