"""Small optimal-control problems shared by the solver tests."""
import casadi as ca
import numpy as np

from eyehand_casadi.ocp import OptimalControlProblem


def nonconvex_problem(x0):
    """Stage cost (u^2 - 1)^2: l_uu = -4 at the initial guess u = 0 (Cholesky fails there); x0 = 0 is
    a saddle of the control problem."""
    x = ca.SX.sym("x", 1)
    u = ca.SX.sym("u", 1)
    f = ca.Function("f", [x, u], [x + 0.1 * u])
    l = ca.Function("l", [x, u], [0.1 * x[0] ** 2 + (u[0] ** 2 - 1) ** 2])
    lf = ca.Function("lf", [x], [x[0] ** 2])
    return OptimalControlProblem(f, l, lf, np.array([x0]), 10)
