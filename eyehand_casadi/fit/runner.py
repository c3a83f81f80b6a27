"""eyehand-fit's workflow: data -> statistics -> evaluations (grid, refinement, Jacobian) -> fit.

Stages (docs/fit.md): (1) the data's statistics and their bootstrap covariance; (2) the plan at the
start point by the config's search, and its evaluation (the model's sampling covariance there goes
into the weight); (3) a grid of `fit.grid` points per parameter, on the executor; (4) bounded
Nelder-Mead (scipy.optimize) from the grid's best point; (5) the Jacobian by central differences
at the estimate; the sandwich covariance, profiles and the identifiability verdicts.  Every
evaluation is warm-started from the start plan, so that Q is a function of theta alone.

Evaluations are journalled one JSON line each in `<out>.partial/evaluations.jsonl` as they finish
(with the plans in plans/<i>.npz, read back by runs.read_solution), so `--resume` reuses them; the output directory itself is written
whole at the end (io.RunDirectory) and the partial directory removed.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from eyehand_casadi.errors import ConfigError
from eyehand_casadi.io import write_npz_atomic
from eyehand_casadi.runs import read_solution

from . import estimate as est


class Journal:
    """evaluations.jsonl (+ plans/i.npz) in a partial directory, appended as evaluations finish."""

    def __init__(self, path: Path, resume: bool):
        self.path, self.rows, self.plans = path, {}, {}
        if path.exists() and not resume:
            raise ConfigError(f"--out: {path.parent} holds an unfinished fit; pass --resume to reuse it, or remove it")
        path.parent.mkdir(parents=True, exist_ok=True)
        (path.parent / "plans").mkdir(exist_ok=True)
        if resume and path.exists():
            for line in path.read_text().splitlines():
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:
                    continue  # a line cut by an interruption
                plan = path.parent / "plans" / f"{row['index']}.npz"
                if plan.exists():
                    self.rows[self.key(row["theta"])] = row
                    self.plans[self.key(row["theta"])] = read_solution(plan, "--resume", None, ("controls",))["controls"]

    @staticmethod
    def key(theta) -> str:
        return ",".join(f"{float(v):.12g}" for v in theta)

    def add(self, row: dict, U: np.ndarray):
        row = {**row, "index": len(self.rows)}
        write_npz_atomic(self.path.parent / "plans" / f"{row['index']}.npz", controls=np.asarray(U, float))
        line = {**row, "objective": None if not np.isfinite(row.get("objective", 0.0)) else row.get("objective")}
        with open(self.path, "a") as f:
            f.write(json.dumps(line) + "\n")  # the start's Q is null: the weight is made from it (Fit.set_weight)
        self.rows[self.key(row["theta"])] = row
        self.plans[self.key(row["theta"])] = U


class Fit:
    """The evaluations of one fit: cached by theta, journalled, one progress line each.
    evaluator: a picklable item {"theta", "U0"} -> row (pipeline.fit.Evaluator) with `.keys`."""

    def __init__(self, evaluator, executor, journal: Journal, data_stats, keep, L, cov_kept, echo):
        self.evaluator, self.executor, self.journal, self.echo = evaluator, executor, journal, echo
        self.data, self.keep, self.L, self.cov_diag = data_stats, keep, L, np.diag(cov_kept)
        self.t0 = time.perf_counter()

    def q(self, row: dict) -> float:
        """Q of a row; NaN before the weight is set (the start point's evaluation makes it)."""
        if self.L is None:
            return float("nan")
        return est.objective(est.residual(self.data, row["statistics"], self.cov_diag, self.keep), self.L)

    def set_weight(self, L: np.ndarray):
        """The weight's Cholesky factor; every finished row's Q recomputed with it."""
        self.L = L
        for row in self.journal.rows.values():
            row["objective"] = self.q(row)

    def run(self, thetas: list, U0: np.ndarray, stage: str) -> list[dict]:
        """The rows of thetas (the journal's when done before), new ones on the executor."""
        keys = [Journal.key(t) for t in thetas]
        todo = [i for i, k in enumerate(keys) if k not in self.journal.rows]
        todo = [i for n, i in enumerate(todo) if keys[i] not in {keys[j] for j in todo[:n]}]
        items = [{"theta": list(thetas[i]), "U0": U0} for i in todo]

        def done(n):
            pass

        for res in self.executor.map(self.evaluator, items, done):
            U = res.pop("U")
            res["objective"] = self.q(res)
            res["stage"] = stage
            self.journal.add(res, U)
            theta = ", ".join(f"{k}={v:.5g}" for k, v in zip(self.evaluator.keys, res["theta"]))
            self.echo(f"evaluation {len(self.journal.rows)} ({stage}): {theta}: Q {res['objective']:.4g}, "
                      f"{res['status']}, {res['time_s']:.2f} s ({time.perf_counter() - self.t0:.0f} s in all)")
        return [self.journal.rows[k] for k in keys]

    def plan(self, theta) -> np.ndarray:
        return self.journal.plans[Journal.key(theta)]


def grid_points(bounds, n: int) -> list[tuple]:
    axes = [np.linspace(lo, hi, n) for lo, hi in bounds]
    mesh = np.meshgrid(*axes, indexing="ij")
    return [tuple(float(m.flat[i]) for m in mesh) for i in range(mesh[0].size)]


def refine(fit: Fit, start, bounds, max_evaluations: int, grid: int, U0: np.ndarray) -> tuple:
    """Bounded Nelder-Mead (scipy.optimize.minimize) in coordinates scaled to [0, 1] per parameter,
    every evaluation warm-started from the start plan U0, as the grid's: Q is then a function of
    theta alone, not of the path that reached it (a warm start from the previous evaluation's plan
    made Q depend on the order of the evaluations)."""
    from scipy.optimize import minimize

    lo, span = np.array([b[0] for b in bounds]), np.array([b[1] - b[0] for b in bounds])

    def q(z):
        theta = tuple(float(v) for v in np.clip(lo + span * z, lo, lo + span))
        return fit.run([theta], U0, "refine")[0]["objective"]

    z0 = (np.array(start) - lo) / span
    simplex = [z0] + [np.clip(z0 + np.eye(len(z0))[j] * 0.5 / (grid - 1), 0, 1)
                      if z0[j] < 0.999 else z0 - np.eye(len(z0))[j] * 0.5 / (grid - 1)
                      for j in range(len(z0))]
    res = minimize(q, z0, method="Nelder-Mead", bounds=[(0, 1)] * len(z0),
                   options={"maxfev": max_evaluations, "xatol": 1e-3, "fatol": 1e-3, "initial_simplex": np.array(simplex)})
    return tuple(float(v) for v in np.clip(lo + span * res.x, lo, lo + span))


def jacobian(fit: Fit, theta, bounds, step: float, keep: np.ndarray, U0: np.ndarray) -> np.ndarray:
    """dm/dtheta (statistics kept, parameters) by central differences (one-sided at a bound), each
    point warm-started from the start plan U0 as every other evaluation."""
    points, pairs = [], []
    for j, (lo, hi) in enumerate(bounds):
        h = step * (hi - lo)
        a, b = max(lo, theta[j] - h), min(hi, theta[j] + h)
        pa, pb = list(theta), list(theta)
        pa[j], pb[j] = a, b
        points += [tuple(pa), tuple(pb)]
        pairs.append(b - a)
    rows = fit.run(points, U0, "jacobian")
    stat = [np.array([np.nan if v is None else v for v in r["statistics"]]) for r in rows]
    G = np.stack([(stat[2 * j + 1] - stat[2 * j]) / pairs[j] for j in range(len(bounds))], axis=1)
    return np.where(np.isfinite(G), G, 0.0)[keep]


def profile_crossings(fit: Fit, theta_hat, bounds, U0: np.ndarray, steps: int) -> None:
    """One parameter: the points where Q rises by 3.84 over its minimum, located by `steps` bisections
    on each side of the estimate between the last evaluated point inside and the first outside (the
    evaluations join the profile; a side that never rises that far is left alone: the interval runs
    into that bound)."""
    for side in (-1, 1):
        for _ in range(steps):
            rows = list(fit.journal.rows.values())
            q_min = min(r["objective"] for r in rows)
            xs = np.array([r["theta"][0] for r in rows])
            rise = np.array([r["objective"] for r in rows]) - q_min
            beyond = side * (xs - theta_hat[0]) > 0
            outside = beyond & (rise > est.CHI2_1_95)
            if not outside.any():
                break
            b = xs[outside][np.argmin(np.abs(xs[outside] - theta_hat[0]))]
            inside = (side * (xs - theta_hat[0]) >= 0) & (side * (b - xs) > 0) & (rise <= est.CHI2_1_95)
            a = xs[inside][np.argmax(np.abs(xs[inside] - theta_hat[0]))] if inside.any() else theta_hat[0]
            if abs(b - a) <= 1e-3 * (bounds[0][1] - bounds[0][0]):
                break
            fit.run([(0.5 * (a + b),)], U0, "profile")
