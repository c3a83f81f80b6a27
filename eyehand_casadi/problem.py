"""The eye-hand task as a deterministic optimal-control problem in belief space.

The belief vector is x = [mean (17), P (covariance parameters of the chosen representation)];
the control is the 6 displacements.  Its dynamics are the nominal-belief EKF of section 2.2
(mean: eq. 2 and 5; covariance: eq. 4), its costs eq. 9 and the terminal cost in expectation
(eq. 1).  The result is a generic `OptimalControlProblem`, which the solvers take without
knowing what it models.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .model import layout
from .model.belief import BeliefRepresentation, make_representation
from .model.costs import running_cost, terminal_cost
from .model.dynamics import mean_step, process_noise_variances
from .model.observation import observation_variances
from .model.parameters import ModelParameters, Scene
from .ocp import OptimalControlProblem


@dataclass
class EyeHandProblem:
    """The generic problem plus what is needed to read its states back as eyes and hands."""

    ocp: OptimalControlProblem
    params: ModelParameters
    scene: Scene
    representation: BeliefRepresentation

    @property
    def N(self) -> int:
        return self.ocp.N

    def split(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Means (.., 17) and the 14 variances (.., 14) of belief vectors X (.., nx)."""
        X = np.asarray(X)
        return X[..., : layout.NX_MEAN], self.representation.numpy_variances(X[..., layout.NX_MEAN:])

    def times(self) -> np.ndarray:
        return np.arange(self.N + 1) * self.params.tau


def uncertain_jacobian(p: ModelParameters) -> ca.Function:
    """F_s: the Jacobian of the mean dynamics (eq. 2/5) on the 14 uncertain coordinates, as a
    function of (s, a), formed on fresh symbols so that it can be applied to SX and MX alike."""
    s = ca.SX.sym("s", layout.NX_MEAN)
    a = ca.SX.sym("a", layout.NU)
    idx = list(layout.UNCERTAIN_COORDS)
    J = ca.jacobian(mean_step(s, a, p), s)[idx, idx]
    return ca.Function("uncertain_jacobian", [s, a], [J])


def belief_step(s, P, a, rep: BeliefRepresentation, p: ModelParameters):
    """One step of the nominal-belief EKF: mean by eq. 2/5, covariance by eq. 4.

    The mean follows the deterministic dynamics because the maximum-likelihood observation makes
    the innovation vanish; the covariance update does not depend on the observation (EKF).  F_s is
    the Jacobian of the mean dynamics on the 14 uncertain coordinates (the identity here, formed
    symbolically to keep the update general); W is evaluated at the current mean.
    """
    s_next = mean_step(s, a, p)
    F = uncertain_jacobian(p)(s, a)
    Q = ca.DM(process_noise_variances(p))
    W = observation_variances(s, p)
    P_next = rep.covariance_update(P, F, Q, W)
    return s_next, P_next


def build_problem(params: ModelParameters, scene: Scene, N: int, belief: str = "isotropic") -> EyeHandProblem:
    """The eye-hand belief-space problem as CasADi functions f(x, u), l(x, u), lf(x)."""
    rep = make_representation(belief)
    nx = layout.NX_MEAN + rep.size
    # The full covariance is differentiated at the matrix level (MX); the compact forms are small
    # scalar expressions, fastest as SX.
    sym = ca.MX if rep.name == "full" else ca.SX
    x = sym.sym("x", nx)
    u = sym.sym("u", layout.NU)
    s, P = x[: layout.NX_MEAN], x[layout.NX_MEAN:]
    s_next, P_next = belief_step(s, P, u, rep, params)
    f = ca.Function("belief_step", [x, u], [ca.vertcat(s_next, P_next)], ["x", "u"], ["x_next"])
    l = ca.Function("running_cost", [x, u], [running_cost(s, P, u, rep, params)], ["x", "u"], ["l"])
    lf = ca.Function("terminal_cost", [x], [terminal_cost(s, P, rep, params)], ["x"], ["lf"])
    x0 = np.concatenate([scene.initial_mean(), rep.pack_prior(scene.initial_variances())])
    names = layout.STATE_NAMES + tuple(f"P{i}" for i in range(rep.size))
    ocp = OptimalControlProblem(
        f=f, l=l, lf=lf, x0=x0, N=N, name=f"eyehand_{rep.name}",
        state_names=names, control_names=layout.CONTROL_NAMES,
    )
    return EyeHandProblem(ocp=ocp, params=params, scene=scene, representation=rep)
