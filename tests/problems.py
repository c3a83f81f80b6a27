"""Small optimal-control problems shared by the solver tests (DDP with both engines, the NLP).

Each is an OptimalControlProblem with SX functions, so both DDP engines (compiled and numpy) and
both NLP solvers run on it; `PROBLEMS` names the factories the engine-parametrised tests use.
"""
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


def lq_data(nx=4, nu=2, N=20, seed=7):
    """Random stable affine dynamics and a convex quadratic cost with cross and linear terms."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(nx, nx))
    A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))
    B = rng.normal(size=(nx, nu))
    c = 0.1 * rng.normal(size=nx)
    M = rng.normal(size=(nx + nu, nx + nu))
    W = M @ M.T + 0.5 * np.eye(nx + nu)  # joint [[Q, S^T], [S, R]] > 0
    Q, S, R = W[:nx, :nx], W[nx:, :nx], W[nx:, nx:]
    q, r = rng.normal(size=nx), rng.normal(size=nu)
    Mf = rng.normal(size=(nx, nx))
    Qf, qf = Mf @ Mf.T + np.eye(nx), rng.normal(size=nx)
    x0 = rng.normal(size=nx)
    return dict(A=A, B=B, c=c, Q=Q, S=S, R=R, q=q, r=r, Qf=Qf, qf=qf, x0=x0, N=N)


def lq_problem(d):
    nx, nu = d["B"].shape
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", nu)
    f = ca.Function("f", [x, u], [ca.mtimes(d["A"], x) + ca.mtimes(d["B"], u) + d["c"]])
    l = ca.Function("l", [x, u], [0.5 * ca.bilin(d["Q"], x, x) + 0.5 * ca.bilin(d["R"], u, u)
                                  + ca.bilin(d["S"], u, x) + ca.dot(d["q"], x) + ca.dot(d["r"], u)])
    lf = ca.Function("lf", [x], [0.5 * ca.bilin(d["Qf"], x, x) + ca.dot(d["qf"], x)])
    return OptimalControlProblem(f, l, lf, d["x0"], d["N"])


def riccati(d):
    """Finite-horizon Riccati recursion for the affine-quadratic problem: u_k = K_k x_k + kff_k."""
    A, B, c, Q, S, R, q, r = (d[k] for k in ("A", "B", "c", "Q", "S", "R", "q", "r"))
    N = d["N"]
    P, p = d["Qf"].copy(), d["qf"].copy()
    Ks, kffs, Quus = [None] * N, [None] * N, [None] * N
    for k in reversed(range(N)):
        Pc_p = P @ c + p
        Qxx = Q + A.T @ P @ A
        Quu = R + B.T @ P @ B
        Qux = S + B.T @ P @ A
        Qx = q + A.T @ Pc_p
        Qu = r + B.T @ Pc_p
        K = -np.linalg.solve(Quu, Qux)
        kff = -np.linalg.solve(Quu, Qu)
        P = Qxx + Qux.T @ K
        P = 0.5 * (P + P.T)
        p = Qx + Qux.T @ kff
        Ks[k], kffs[k], Quus[k] = K, kff, Quu
    X = [d["x0"]]
    U = []
    for k in range(N):
        U.append(Ks[k] @ X[-1] + kffs[k])
        X.append(A @ X[-1] + B @ U[-1] + c)
    return np.array(X), np.array(U), np.array(Ks), Quus


def lq_kkt(d):
    """The same LQ problem as one dense equality-constrained QP (a check of the Riccati reference)."""
    A, B, c, Q, S, R, q, r = (d[k] for k in ("A", "B", "c", "Q", "S", "R", "q", "r"))
    nx, nu = B.shape
    N = d["N"]
    nz = N * (nx + nu)  # z = (x_1..x_N, u_0..u_{N-1})
    ix = lambda k: slice((k - 1) * nx, k * nx)  # x_k, k = 1..N
    iu = lambda k: slice(N * nx + k * nu, N * nx + (k + 1) * nu)
    H = np.zeros((nz, nz))
    g = np.zeros(nz)
    for k in range(N):
        H[iu(k), iu(k)] += R
        g[iu(k)] += r
        if k == 0:
            g[iu(0)] += S @ d["x0"]
        else:
            H[ix(k), ix(k)] += Q
            H[iu(k), ix(k)] += S
            H[ix(k), iu(k)] += S.T
            g[ix(k)] += q
    H[ix(N), ix(N)] += d["Qf"]
    g[ix(N)] += d["qf"]
    G = np.zeros((N * nx, nz))
    h = np.zeros(N * nx)
    for k in range(N):
        rows = slice(k * nx, (k + 1) * nx)
        G[rows, ix(k + 1)] = np.eye(nx)
        G[rows, iu(k)] = -B
        if k == 0:
            h[rows] = A @ d["x0"] + c
        else:
            G[rows, ix(k)] = -A
            h[rows] = c
    kkt = np.block([[H, G.T], [G, np.zeros((N * nx, N * nx))]])
    sol = np.linalg.solve(kkt, np.concatenate([-g, h]))[:nz]
    X = np.vstack([d["x0"], sol[: N * nx].reshape(N, nx)])
    return X, sol[N * nx:].reshape(N, nu)


def pendulum(N=10, dt=0.1, target=2.0):
    """Damped pendulum driven to an angle: sin/cos terms make DDP and iLQR differ."""
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    th, om = x[0], x[1]
    om1 = om + dt * (-9.81 * ca.sin(th) - 0.1 * om + u[0])
    f = ca.Function("f", [x, u], [ca.vertcat(th + dt * om1, om1)])
    l = ca.Function("l", [x, u], [dt * (0.1 * u[0] ** 2 + 0.1 * (1 - ca.cos(th)) + 0.01 * om ** 2)])
    lf = ca.Function("lf", [x], [10.0 * ((x[0] - target) ** 2 + 0.1 * x[1] ** 2)])
    return OptimalControlProblem(f, l, lf, np.array([0.0, 0.0]), N)


def cartpole(N=10, dt=0.05):
    """Cart-pole with the control entering through cos(theta): h_uu, h_ux have dynamics terms."""
    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u", 1)
    _, th, v, om = x[0], x[1], x[2], x[3]
    mc, mp, ll, g = 1.0, 0.3, 0.5, 9.81
    den = mc + mp * ca.sin(th) ** 2
    force = u[0] * (1 + 0.2 * ca.sin(th)) + 0.02 * u[0] ** 2 * ca.cos(th)
    acc = (force + mp * ca.sin(th) * (ll * om ** 2 - g * ca.cos(th))) / den
    alp = (-force * ca.cos(th) - mp * ll * om ** 2 * ca.cos(th) * ca.sin(th)
           + (mc + mp) * g * ca.sin(th)) / (ll * den)
    xn = x + dt * ca.vertcat(v, om, acc, alp)
    f = ca.Function("f", [x, u], [xn])
    l = ca.Function("l", [x, u], [dt * (ca.sumsqr(x) + 2.0 * u[0] ** 2 + 0.3 * u[0] * x[1]
                                         + 0.2 * ca.sin(x[0]) * u[0] ** 2)])
    lf = ca.Function("lf", [x], [5 * ca.sumsqr(x - ca.DM([0.5, 0.1, 0, 0])) + 0.5 * ca.cos(x[1])])
    return OptimalControlProblem(f, l, lf, np.array([0.1, 0.1, 0.0, -0.1]), N)


def sqrt_problem():
    """Double integrator whose terminal cost has sqrt(position): the full step goes negative."""
    dt = 0.1
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    f = ca.Function("f", [x, u], [ca.vertcat(x[0] + dt * x[1], x[1] + dt * u[0])])
    l = ca.Function("l", [x, u], [1e-3 * u[0] ** 2 + 1e-3 * x[1] ** 2 + 0.01 * ca.sqrt(x[0] + 0.5)])
    lf = ca.Function("lf", [x], [10 * (ca.sqrt(x[0]) - 0.3) ** 2 + x[1] ** 2])
    return OptimalControlProblem(f, l, lf, np.array([1.0, 0.0]), 10)


# ------------------------------------------------------------------------------------------------
# Linear-quadratic problem with cross terms, linear cost terms and an affine dynamics offset.
class LQ:
    def __init__(self, nx=4, nu=2, N=20, seed=7):
        rng = np.random.default_rng(seed)
        A = rng.normal(size=(nx, nx))
        self.A = 0.95 * A / np.max(np.abs(np.linalg.eigvals(A)))
        self.B = rng.normal(size=(nx, nu))
        self.c = 0.1 * rng.normal(size=nx)
        M = rng.normal(size=(nx + nu, nx + nu))
        H = M @ M.T / (nx + nu) + 0.3 * np.eye(nx + nu)  # stage Hessian [[Q, S^T], [S, R]] > 0
        self.Q, self.R, self.S = H[:nx, :nx], H[nx:, nx:], H[nx:, :nx]
        self.q = rng.normal(size=nx)
        self.r = rng.normal(size=nu)
        Mf = rng.normal(size=(nx, nx))
        self.Qf = Mf @ Mf.T / nx + np.eye(nx)
        self.qf = rng.normal(size=nx)
        self.x0 = rng.normal(size=nx)
        self.N, self.nx, self.nu = N, nx, nu

        x = ca.SX.sym("x", nx)
        u = ca.SX.sym("u", nu)
        f = ca.Function("f", [x, u], [ca.mtimes(self.A, x) + ca.mtimes(self.B, u) + self.c])
        l = ca.Function("l", [x, u], [0.5 * ca.bilin(self.Q, x, x) + 0.5 * ca.bilin(self.R, u, u)
                                      + ca.bilin(self.S, u, x) + ca.dot(self.q, x) + ca.dot(self.r, u)])
        lf = ca.Function("lf", [x], [0.5 * ca.bilin(self.Qf, x, x) + ca.dot(self.qf, x)])
        self.problem = OptimalControlProblem(f, l, lf, self.x0, N, name="lq")

    def riccati(self):
        """Finite-horizon Riccati recursion: optimal X, U, cost and V_x(x_k) = P_k x_k + p_k."""
        A, B, c, N = self.A, self.B, self.c, self.N
        P, p = self.Qf, self.qf
        Ps, ps, Ks, ks = [None] * (N + 1), [None] * (N + 1), [None] * N, [None] * N
        Ps[N], ps[N] = P, p
        for k in reversed(range(N)):
            pc = P @ c + p
            Qxx = self.Q + A.T @ P @ A
            Quu = self.R + B.T @ P @ B
            Qux = self.S + B.T @ P @ A
            qx = self.q + A.T @ pc
            qu = self.r + B.T @ pc
            K = -np.linalg.solve(Quu, Qux)
            kff = -np.linalg.solve(Quu, qu)
            P = Qxx + Qux.T @ K
            P = 0.5 * (P + P.T)
            p = qx + Qux.T @ kff
            Ps[k], ps[k], Ks[k], ks[k] = P, p, K, kff
        X = np.zeros((N + 1, self.nx))
        U = np.zeros((N, self.nu))
        X[0] = self.x0
        for k in range(N):
            U[k] = Ks[k] @ X[k] + ks[k]
            X[k + 1] = A @ X[k] + B @ U[k] + c
        cost = sum(0.5 * X[k] @ self.Q @ X[k] + 0.5 * U[k] @ self.R @ U[k] + U[k] @ self.S @ X[k]
                   + self.q @ X[k] + self.r @ U[k] for k in range(N))
        cost += 0.5 * X[N] @ self.Qf @ X[N] + self.qf @ X[N]
        Vx = np.array([Ps[k] @ X[k] + ps[k] for k in range(N + 1)])
        return X, U, float(cost), Vx


def swing_pendulum(N=15, x0=(0.3, 0.0), target=2.0, name="pendulum"):
    """Damped pendulum, explicit Euler, dt = 0.1: swing to a large angle (sin strongly nonlinear)."""
    dt, g_over_l, damping = 0.1, 9.81, 0.2
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    th, om = x[0], x[1]
    f = ca.Function("f", [x, u], [ca.vertcat(th + dt * om,
                                             om + dt * (-g_over_l * ca.sin(th) - damping * om + u[0]))])
    l = ca.Function("l", [x, u], [0.5 * dt * (0.05 * u[0] ** 2 + 0.5 * (th - target) ** 2 + 0.01 * om ** 2)])
    lf = ca.Function("lf", [x], [5.0 * ((th - target) ** 2 + 0.1 * om ** 2)])
    return OptimalControlProblem(f, l, lf, np.array(x0, float), N, name=name)


PROBLEMS = {
    "lq": lambda: lq_problem(lq_data()),
    "pendulum": pendulum,
    "cartpole": cartpole,
    "sqrt": sqrt_problem,
    "nonconvex": lambda: nonconvex_problem(0.5),
    "saddle": lambda: nonconvex_problem(0.0),
}


def reference_backward(ocp, X, U, mu, method, regularization, **kw):
    """The numpy reference `backward_pass` about (X, U), with the per-stage Lagrangian Hessian."""
    from eyehand_casadi.solvers.ddp import LagrangianHessian, backward_pass

    d = ocp.stage_derivatives(X, U)
    t = ocp.terminal_derivatives(X[-1])
    H = LagrangianHessian(ocp.functions["lagrangian_hessian"], ocp.nx, ocp.nu)
    return backward_pass(d, t["lf_x"], t["lf_xx"], mu, method, regularization,
                         lambda i, lam: H(X[i], U[i], lam), **kw)
