"""What every solver of this package returns, so that solutions can be compared and saved alike."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


# Statuses that mean a converged solve: DDP's own, and Ipopt's / fatrop's success.
CONVERGED_STATUSES = ("converged", "Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclass
class SolverResult:
    """A solution of an OptimalControlProblem.

    X: (N+1, nx) states; U: (N, nu) controls; cost: sum l + lf along (X, U).
    costates: (N+1, nx), costates[k] = V_x(x_k), the gradient of the optimal cost-to-go.  For an
    NLP these are the multipliers lam_k of the Lagrangian
        J + sum_k lam_{k+1}^T (f(x_k, u_k) - x_{k+1}) + lam_0^T (x0 - x_0),
    which at a KKT point equal V_x(x_k); both solvers report this one convention.
    status: a short word (`converged`, `max_iterations`, ..., or the NLP solver's own status).
    info: solver-specific extras (gains, logs, infeasibilities, timings), JSON-friendly where possible.
    """

    solver: str
    X: np.ndarray
    U: np.ndarray
    cost: float
    status: str
    iterations: int
    wall_time_s: float
    costates: np.ndarray | None = None
    cost_history: list[float] = field(default_factory=list)
    info: dict = field(default_factory=dict)

    @property
    def converged(self) -> bool:
        return self.status in CONVERGED_STATUSES
