"""The trial loop in generated code (see simulation.engine): one trial step (true world, observation,
EKF, policy) as an SX function, mapaccumed over a segment and mapped over a block of trials
(`trial_block`), run block by block on threads (`SegmentRunner`)."""
from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import casadi as ca
import numpy as np

from ..codegen import CodegenOptions, compile_functions
from ..model import layout
from ..model.belief import _forward_substitution
from ..model.dynamics import mean_step
from ..model.observation import belief_observation_variances, observation_variances
from ..problem import EyeHandProblem, belief_step
from .plans import BLOCK_TRIALS
from .reference import NumpyTrialModel, numpy_segment, process_noise_root


# ------------------------------------------------------------------------------------------------
# The generated trial step
# ------------------------------------------------------------------------------------------------
def trial_step(problem: EyeHandProblem) -> ca.Function:
    """One closed-loop step (SX): (x, b, u_ff, K (column-major, 6 nx), B, xi_process, xi_obs) ->
    (x', b', u), u = u_ff + K (b - B).

    True state: x' = f_mean(x, u) + R_Q xi_process on the uncertain coordinates (eq. 2, 5);
    observation z = x'_unc + sqrt(W(x)) xi_obs (eq. 6-8 at the true state); EKF: the planner's
    belief step (eq. 2, 5, 4, W at the estimated mean or E_b[W], model.observation_noise) plus the innovation term K_kf (z - s_pred),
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
    W_est = belief_observation_variances(s, rep.variances(P), p)  # the filter's W, as the planner's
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
