"""Derivatives of a stage cost or of the dynamics through a local model of it (CasADi SX; knows
nothing of the model).

A stage cost l(x, u) may contain a part that is cheap to evaluate but expensive to differentiate
twice in all of (x, u): a quadrature whose nodes each depend on every variable the part does.  A
local model l_local(x, u, x_bar, u_bar) -- equal to l, with equal gradient and Hessian in (x, u),
where (x_bar, u_bar) = (x, u) -- can evaluate that part at the bar point and carry its known
derivatives as a Taylor polynomial, so that automatic differentiation never enters it.  The same
holds for the dynamics f(x, u) and a local model f_local(x, u, x_bar, u_bar) of it (equal Jacobian,
equal Hessian of lam^T f for every lam); f itself is still what is evaluated (rollouts, the NLP).
"""
from __future__ import annotations

import casadi as ca


def cost_derivative_function(l: ca.Function, l_local: ca.Function | None = None) -> ca.Function:
    """(x, u) -> (l_z, l_zz): the gradient and Hessian of l in z = (x, u), symbolic (SX).

    With `l_local` (x, u, x_bar, u_bar) -> scalar: CasADi's AD of l_local in (x, u), then
    (x_bar, u_bar) set to (x, u), i.e. the derivatives of l at the point when l_local is a local
    model of l there (module docstring); without it, CasADi's AD of l itself."""
    x = ca.SX.sym("x", l.size1_in(0))
    u = ca.SX.sym("u", l.size1_in(1))
    z = ca.vertcat(x, u)
    if l_local is None:
        H, g = ca.hessian(l(x, u), z)
    else:
        x_bar, u_bar = ca.SX.sym("x_bar", x.numel()), ca.SX.sym("u_bar", u.numel())
        H, g = ca.hessian(l_local(x, u, x_bar, u_bar), z)
        H, g = ca.substitute([H, g], [x_bar, u_bar], [x, u])
    return ca.Function("cost_derivatives", [x, u], [ca.densify(g), H], ["x", "u"], ["l_z", "l_zz"])


def dynamics_derivatives(f_val, x, u, lam=None, f_local: ca.Function | None = None):
    """(f_z, h_zz) on the SX symbols x, u, lam, where f_val is f(x, u) on them: the Jacobian of f in
    z = (x, u) and the Hessian of lam^T f in z (sparse, as CasADi's AD gives them; None without lam).

    With `f_local` (x, u, x_bar, u_bar) -> f's shape: CasADi's AD of f_local in (x, u), then
    (x_bar, u_bar) set to (x, u), i.e. f's derivatives at the point when f_local is a local model of
    f there (module docstring); without it, CasADi's AD of f_val itself."""
    z = ca.vertcat(x, u)
    if f_local is not None:
        x_bar, u_bar = ca.SX.sym("x_bar", x.numel()), ca.SX.sym("u_bar", u.numel())
        f_val = f_local(x, u, x_bar, u_bar)
    J = ca.jacobian(f_val, z)
    H = None if lam is None else ca.hessian(ca.dot(lam, f_val), z)[0]
    if f_local is None:
        return J, H
    at_point = ca.substitute([J] if H is None else [J, H], [x_bar, u_bar], [x, u])
    # Common subexpressions merged (CasADi's cse): the substituted copy of the bar point's
    # expressions becomes the point's own, so each Taylor increment (e.g. nu - nu_bar) is structurally
    # 0 and the terms it multiplies vanish: the Jacobian needs only the gradients of the part the
    # local model replaces, not its Hessians.
    at_point = ca.cse(at_point)
    return at_point[0], (None if H is None else at_point[1])
