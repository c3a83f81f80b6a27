"""The loop of named steps of one DDP solve (`_Run`, see solvers.ddp): regularized_backward,
stopping_test, line_search, accept / reject, certificate, result; with Tassa's two-level
schedule of lambda (`LambdaSchedule`) and the certificate's margin (`certificate_margin`)."""
from __future__ import annotations

import math
import time

import numpy as np

from .callbacks import IterationLog
from .common import BackwardPass, DDPOptions, feedforward_norm
from .result import SolverResult


def _finite(*arrays) -> bool:
    return all(bool(np.all(np.isfinite(a))) for a in arrays)


def _jsonable(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def certificate_margin(Quu: np.ndarray, l_uu: np.ndarray) -> tuple[float | None, int | None]:
    """The smallest eigenvalue of Quu_k relative to l_uu_k over the stages, and its stage.

    With l_uu_k = L_k L_k^T (Cholesky), the eigenvalues of L_k^-1 Quu_k L_k^-T: 1 where the future
    adds no curvature to the stage's own control cost, larger where the dynamics and the later
    costs add some, below 1 where they take some away, <= 0 where Quu_k is not positive definite
    (by congruence it has the inertia of Quu_k).  At a stationary point of exact DDP the Quu_k are
    the pivots of a block factorisation of the reduced Hessian d^2 J / dU^2, so a margin > 0
    certifies a strict local minimum and its size says how far from losing that it is, unlike
    the smallest eigenvalue of Quu itself, which is set by the smallest control weight.
    Quu, l_uu: (N, nu, nu).  (None, None) when some l_uu_k is not positive definite; -inf when
    some Quu_k is not finite.
    """
    if not np.all(np.isfinite(Quu)):
        return -math.inf, None
    try:
        L = np.linalg.cholesky(l_uu)
    except np.linalg.LinAlgError:
        return None, None
    # L^-1 (L^-1 Quu)^T = L^-1 Quu L^-T for a symmetric Quu; two triangular-system solves, no inverse.
    M = np.linalg.solve(L, np.linalg.solve(L, Quu).transpose(0, 2, 1))
    eig = np.linalg.eigvalsh(0.5 * (M + M.transpose(0, 2, 1)))[:, 0]
    stage = int(np.argmin(eig))
    return float(eig[stage]), stage


class LambdaSchedule:
    """Tassa's two-level schedule of the regularisation lambda (DDPOptions.lambda_*)."""

    def __init__(self, opts: DDPOptions):
        self.opts = opts
        self.value = float(opts.lambda_init)
        self.rate = float(opts.dlambda_init)

    def increase(self) -> None:
        o = self.opts
        self.rate = max(self.rate * o.lambda_factor, o.lambda_factor)
        self.value = max(self.value * self.rate, o.lambda_min)

    def decrease(self) -> None:
        o = self.opts
        self.rate = min(self.rate / o.lambda_factor, 1.0 / o.lambda_factor)
        self.value = self.value * self.rate if self.value > o.lambda_min else 0.0

    @property
    def exhausted(self) -> bool:
        return self.value > self.opts.lambda_max


class _Run:
    """One solve of a DDPSolver: the iterate, the schedule, the log, and the loop's steps."""

    def __init__(self, solver, callbacks: tuple):  # solver: a DDPSolver
        self.problem, self.opts, self.engine = solver.problem, solver.options, solver.engine
        self.build_time_s = solver.build_time_s
        self.log = IterationLog()
        self.callbacks = callbacks + (self.log,)
        self.t_start = time.perf_counter()
        self.timings = {"setup": 0.0, "build": 0.0, "derivatives": 0.0, "lagrangian_hessians": 0.0,
                        "backward_pass": 0.0, "forward_pass": 0.0, "certificate": 0.0}
        self.engine.timings["lagrangian_hessians"] = 0.0
        self.lam = LambdaSchedule(self.opts)
        self.it = 0
        self.failures = 0
        self.status = None
        self.message = ""
        self.last_ok = None  # (BackwardPass, lambda): last successful regularised pass about the CURRENT iterate
        self.linearized = False
        self.infeasible_start = False
        self.initial_defect = 0.0

    # -- plumbing ------------------------------------------------------------------------------------
    def elapsed(self) -> float:
        return time.perf_counter() - self.t_start

    def emit(self, event: str, arg) -> None:
        for cb in self.callbacks:
            getattr(cb, event)(arg)

    def linearize(self) -> np.ndarray:
        """Linearise about (X, U) (the engine keeps what the backward pass needs); f(x_k, u_k)."""
        t0 = time.perf_counter()
        f_val = self.engine.linearize(self.X, self.U)
        self.timings["derivatives"] += time.perf_counter() - t0
        self.linearized = True
        return f_val

    def backward(self, mu: float, **kw) -> tuple[BackwardPass, float]:
        t0 = time.perf_counter()
        bp = self.engine.backward(mu, **kw)
        return bp, time.perf_counter() - t0

    # -- the loop --------------------------------------------------------------------------------------
    def run(self, U0, X0) -> SolverResult:
        self.initial_guess(U0, X0)
        while self.status is None:
            if not self.linearized:
                self.linearize()
            bp, n_backward = self.regularized_backward()
            if not bp.ok:
                self.stop_at_regularization_limit(bp, n_backward)
                break
            self.last_ok = (bp, self.lam.value)
            g_norm = feedforward_norm(bp.k, self.U)
            expected_full = float(-(bp.dV[0] + bp.dV[1]))
            if self.stopping_test(g_norm, expected_full):
                break
            self.it += 1
            self.line_search(bp, g_norm, expected_full, n_backward)
        return self.result(self.certificate())

    def initial_guess(self, U0, X0) -> None:
        t0 = time.perf_counter()
        pr = self.problem
        N, nx, nu = pr.N, pr.nx, pr.nu
        self.U = np.zeros((N, nu)) if U0 is None else np.array(U0, dtype=float).reshape(N, nu)
        with np.errstate(all="ignore"):
            if X0 is None:
                self.X, self.J = pr.rollout(self.U)
                if not (_finite(self.X) and math.isfinite(self.J)):
                    raise ValueError("the rollout of the initial controls U0 is not finite")
            else:
                self.X = np.array(X0, dtype=float).reshape(N + 1, nx)
                self.J = pr.trajectory_cost(self.X, self.U)
                if not (_finite(self.X, self.U) and math.isfinite(self.J)):
                    raise ValueError("the initial trajectory (X0, U0) or its cost is not finite")
        self.timings["setup"] = time.perf_counter() - t0
        f_val = self.linearize()
        if X0 is not None:
            defect = np.abs(f_val - self.X[1:]).max(initial=0.0)
            self.initial_defect = float(max(defect, np.abs(self.X[0] - pr.x0).max()))
            self.infeasible_start = self.initial_defect > self.opts.feasibility_tol * (1.0 + np.abs(self.X).max())
        self.cost_history = [float(self.J)]
        self.emit("start", {"iter": 0, "cost": float(self.J), "lambda": self.lam.value, "time": self.elapsed(),
                            "infeasible": self.infeasible_start})

    def regularized_backward(self) -> tuple[BackwardPass, int]:
        """Backward passes, raising lambda until the regularised Quu is positive definite or lambda
        exceeds lambda_max (then the last pass, not ok, is returned); and how many were run."""
        n_backward = 0
        while True:
            bp, dt = self.backward(self.lam.value)
            self.timings["backward_pass"] += dt
            n_backward += 1
            if bp.ok:
                return bp, n_backward
            self.emit("detail", f"      backward pass failed at stage {bp.failed_stage} with lambda {self.lam.value:.3e}")
            self.lam.increase()
            if self.lam.exhausted:
                return bp, n_backward

    def stop_at_regularization_limit(self, bp: BackwardPass, n_backward: int) -> None:
        self.status = "regularization_limit"
        self.message = f"Quu not positive definite at stage {bp.failed_stage} up to lambda_max"
        self.emit("iteration", {"iter": self.it + 1, "cost": _jsonable(self.J), "accepted": False,
                                "lambda": _jsonable(self.lam.value), "n_backward": n_backward, "n_forward": 0,
                                "event": "regularization_limit", "time": self.elapsed()})

    def stopping_test(self, g_norm: float, expected_full: float) -> bool:
        """Before a step: stationary (at small lambda, a feasible iterate) or out of iterations."""
        o = self.opts
        if not self.infeasible_start and self.lam.value < o.lambda_converged and (
                g_norm < o.tol_grad or expected_full < o.tol_expected):
            self.status = "converged"
            self.message = ("normalised feed-forward below tol_grad" if g_norm < o.tol_grad
                            else "expected decrease below tol_expected")
            self.lam.decrease()
            return True
        if self.it >= o.max_iterations:
            self.status = "max_iterations"
            self.message = "iteration limit reached"
            return True
        if o.max_wall_s is not None and self.elapsed() > o.max_wall_s:
            self.status = "max_wall_time"
            self.message = "wall-time limit reached"
            return True
        return False

    def line_search(self, bp: BackwardPass, g_norm: float, expected_full: float, n_backward: int) -> None:
        """Try the alphas in order; accept the first sufficient decrease (any finite rollout from an
        infeasible start); then update the iterate, lambda and the status."""
        o = self.opts
        accepted = False
        n_nonfinite = trials = 0
        expected = actual = ratio = None
        t0 = time.perf_counter()
        for alpha in o.alphas:
            trials += 1
            Xn, Un, Jn = self.engine.rollout(self.X, self.U, bp.k, bp.K, alpha)
            expected = float(-alpha * (bp.dV[0] + alpha * bp.dV[1]))
            if not (_finite(Xn, Un) and math.isfinite(Jn)):
                n_nonfinite += 1
                actual, ratio = None, None
                self.emit("detail", f"      alpha {alpha:.3e}: non-finite rollout, rejected")
                continue
            actual = self.J - Jn
            ratio = actual / expected if expected > 0 else float(np.sign(actual))
            accepted = True if self.infeasible_start else ratio > o.min_decrease_ratio
            self.emit("detail", f"      alpha {alpha:.3e}: cost {Jn:.10e} actual {actual:.3e} expected "
                                f"{expected:.3e} ratio {ratio:.3e} {'accepted' if accepted else 'rejected'}")
            if accepted:
                break
        self.timings["forward_pass"] += time.perf_counter() - t0
        entry = {"iter": self.it, "lambda": _jsonable(self.lam.value), "grad": _jsonable(g_norm),
                 "expected": _jsonable(expected), "expected_full": _jsonable(expected_full),
                 "actual": _jsonable(actual), "ratio": _jsonable(ratio), "n_backward": n_backward,
                 "n_forward": trials, "n_nonfinite": n_nonfinite, "accepted": accepted,
                 "alpha": float(alpha) if accepted else None}
        if accepted:
            self.accept(Xn, Un, Jn, entry)
        else:
            self.reject(entry)

    def accept(self, Xn, Un, Jn, entry: dict) -> None:
        J_old = self.J
        self.X, self.U, self.J = Xn, Un, Jn
        self.linearized = False
        self.last_ok = None
        self.failures = 0
        self.infeasible_start = False
        self.cost_history.append(float(Jn))
        self.lam.decrease()
        entry["cost"] = _jsonable(Jn)
        entry["time"] = self.elapsed()
        self.emit("iteration", entry)
        if abs(J_old - Jn) <= self.opts.tol_cost * abs(Jn):
            self.status = "converged"
            self.message = "relative cost change below tol_cost"

    def reject(self, entry: dict) -> None:
        self.failures += 1
        self.lam.increase()
        entry["cost"] = _jsonable(self.J)
        entry["time"] = self.elapsed()
        entry["event"] = "line_search_failed"
        self.emit("iteration", entry)
        if self.lam.exhausted:
            self.status = "line_search_failed"
            self.message = "no acceptable step up to lambda_max"
        elif self.failures >= self.opts.max_line_search_failures:
            self.status = "line_search_failed"
            self.message = f"{self.failures} consecutive line searches without an acceptable step"

    def certificate(self) -> dict:
        """The unregularised backward pass about the final trajectory: costates, gains and the
        certificate; a "converged" that the certificate does not back becomes "not_certified"."""
        if not self.linearized:
            self.linearize()
        cert, self.timings["certificate"] = self.backward(0.0, compute_min_eig=True, allow_indefinite=True,
                                                          return_q=True)
        if cert.ok:
            gains, feedforward, gains_lambda = cert.K, cert.k, 0.0
        elif self.last_ok is not None:
            gains, feedforward, gains_lambda = self.last_ok[0].K, self.last_ok[0].k, self.last_ok[1]
        else:
            gains = feedforward = gains_lambda = None
        margin, stage = certificate_margin(cert.Q["Quu"], self.problem.control_hessians(self.X, self.U))
        certified = bool(cert.ok) and float(cert.min_eig_quu) > 0.0
        if self.status == "converged" and not certified:
            self.status = "not_certified"
            self.message += (f"; but Quu is not positive definite (min eigenvalue {float(cert.min_eig_quu):.3e}): "
                             "not a certified local minimum")
        return {"costates": cert.Vx, "gains": gains, "feedforward": feedforward, "gains_lambda": gains_lambda,
                "certificate_min_eig_quu": float(cert.min_eig_quu), "certificate_ok": bool(cert.ok),
                "certificate_margin": margin, "certificate_margin_stage": stage}

    def result(self, cert: dict) -> SolverResult:
        timings = self.timings
        timings["lagrangian_hessians"] = self.engine.timings["lagrangian_hessians"]
        total = self.elapsed()
        timings["total"] = total
        timings["other"] = total - sum(v for kk, v in timings.items() if kk not in ("total", "lagrangian_hessians"))
        timings["iterations"] = self.it
        timings["per_iteration"] = (total - timings["setup"]) / max(self.it, 1)
        o = self.opts
        info = {"method": o.method, "backend": self.engine.name, "regularization": o.regularization,
                "gains": cert["gains"], "feedforward": cert["feedforward"], "gains_lambda": cert["gains_lambda"],
                **{k: v for k, v in cert.items() if k.startswith("certificate")},
                "lambda_final": float(self.lam.value), "log": self.log.entries, "timings": timings,
                "build_time_s": self.build_time_s, "initial_defect": self.initial_defect, "message": self.message}
        res = SolverResult(solver=o.method, X=self.X, U=self.U, cost=float(self.J), status=self.status,
                           iterations=self.it, wall_time_s=total, costates=cert["costates"],
                           cost_history=self.cost_history, info=info)
        self.emit("finish", res)
        return res
