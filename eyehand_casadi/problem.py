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
from .model.belief import BeliefRepresentation, FullBelief, kalman_update_derivatives, make_representation
from .model.costs import running_cost, terminal_cost
from .model.dynamics import mean_step, process_noise_covariance, process_noise_variances
from .model.observation import belief_observation_variances
from .model.parameters import ModelParameters, Scene
from .ocp import OptimalControlProblem


@dataclass
class EyeHandProblem:
    """The generic problem plus what is needed to read its states back as eyes and hands."""

    ocp: OptimalControlProblem
    params: ModelParameters
    scene: Scene
    representation: BeliefRepresentation
    certainty_equivalent: bool = False  # costs at the means alone (model.costs), the closed loop's baseline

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


def _process_noise(p: ModelParameters, marginal: bool = False):
    """Q for eq. 4: the 14 diagonal entries, or the 14 x 14 matrix when shared offsets correlate it;
    `marginal`: the diagonal of that matrix (each coordinate's own drift, the correlations dropped)."""
    if p.sigma_gate > 0 or p.sigma_scene > 0:
        Q = process_noise_covariance(p)
        return ca.DM(np.diag(Q).copy()) if marginal else ca.DM(Q)
    return ca.DM(process_noise_variances(p))


def belief_step(s, P, a, rep: BeliefRepresentation, p: ModelParameters, marginal: bool = False, around=None):
    """One step of the nominal-belief EKF: mean by eq. 2/5, covariance by eq. 4.

    The mean follows the deterministic dynamics because the maximum-likelihood observation makes
    the innovation vanish; the covariance update does not depend on the observation (EKF).  F_s is
    the Jacobian of the mean dynamics on the 14 uncertain coordinates (the identity here, formed
    symbolically to keep the update general); W is evaluated at the current mean, or averaged over
    the current belief (model.observation_noise, observation.belief_observation_variances).  `marginal`:
    shared offsets' drift enters as each coordinate's own (`build_problem`).  `around` = (s_bar,
    P_bar): the local model of the step whose value and first two derivatives at the bar point equal
    the step's (E_b[W]'s closed form as its Taylor polynomial, observation.expected_element_observation_variances).
    """
    s_next = mean_step(s, a, p)
    F = uncertain_jacobian(p)(s, a)
    near = None if around is None else (around[0], rep.variances(around[1]))
    W = belief_observation_variances(s, rep.variances(P), p, near)
    P_next = rep.covariance_update(P, F, _process_noise(p, marginal), W)
    return s_next, P_next


def full_belief_dynamics(p: ModelParameters, rep: FullBelief, f: ca.Function) -> dict[str, ca.Function]:
    """The full belief's dynamics f (MX) with closed-form derivatives, for
    ocp.OptimalControlProblem's `supplied`: f, f_jacobian (x, u) -> (f_x, f_u) and
    f_hessian (x, u, lam) -> the Hessian blocks of lam^T f.

    The covariance part is eq. 4's map phi(y) of y = (packed H, W), H = F Sigma F^T + Q and
    W = W(s), whose derivatives are closed forms (`belief.kalman_update_derivatives`); the chain rule
    through y is small SX AD:  f_z = phi_y y_z  and
        d^2 (lam^T phi(y(z))) / dz^2 = y_z^T phi_yy(lam) y_z + d^2 (mu^T y) / dz^2,  mu = phi_y^T lam,
    (mu held fixed in the second term).  F_s must be constant (it is the identity here), so that H is
    linear in Sigma.
    """
    nx = layout.NX_MEAN + rep.size
    nm, nH = layout.NX_MEAN, rep.size
    # the mean dynamics and y(z), with their derivatives, in SX
    x, u = ca.SX.sym("x", nx), ca.SX.sym("u", layout.NU)
    z = ca.vertcat(x, u)
    s, P = x[:nm], x[nm:]
    lam_s, mu = ca.SX.sym("lam_s", nm), ca.SX.sym("mu", nH + layout.N_UNCERTAIN)
    s_next = mean_step(s, u, p)
    F = uncertain_jacobian(p)(s, u)
    if not all(F.nz[i].is_constant() for i in range(F.nnz())):
        raise ValueError("the full belief's closed-form derivatives need a constant F_s")
    Q = _process_noise(p)
    H = ca.mtimes([F, rep.covariance(P), F.T]) + (ca.diag(Q) if Q.shape[1] == 1 else Q)
    y = ca.vertcat(rep._pack(H), belief_observation_variances(s, rep.variances(P), p))
    parts = ca.Function("belief_parts", [x, u, lam_s, mu],
                        [y, ca.jacobian(s_next, z), ca.jacobian(y, z),
                         ca.hessian(ca.dot(lam_s, s_next), z)[0] + ca.hessian(ca.dot(mu, y), z)[0]])
    # eq. 4's derivatives at the matrix level (MX)
    xm, um, lam = ca.MX.sym("x", nx), ca.MX.sym("u", layout.NU), ca.MX.sym("lam", nx)
    zero_mu = ca.MX.zeros(mu.numel())
    y_val, mean_z, y_z, _ = parts(xm, um, ca.MX.zeros(nm), zero_mu)
    Hm = ca.reshape(ca.mtimes(rep._unpack, y_val[:nH]), layout.N_UNCERTAIN, layout.N_UNCERTAIN)
    J_H, J_W, HH, HW, WW = kalman_update_derivatives(Hm, y_val[nH:], lam[nm:], rep._pack_map, rep._unpack)
    phi_y = ca.horzcat(J_H, J_W)
    f_z = ca.vertcat(mean_z, ca.mtimes(phi_y, y_z))
    h_chain = parts(xm, um, lam[:nm], ca.mtimes(phi_y.T, lam[nm:]))[3]
    phi_yy = ca.blockcat([[HH, HW], [HW.T, WW]])
    h = ca.mtimes([y_z.T, phi_yy, y_z]) + h_chain
    return {
        "f": f,
        "f_jacobian": ca.Function("f_jacobian", [xm, um], [f_z[:, :nx], f_z[:, nx:]], ["x", "u"], ["f_x", "f_u"]),
        "f_hessian": ca.Function("f_hessian", [xm, um, lam], [h[:nx, :nx], h[nx:, nx:], h[nx:, :nx]],
                                 ["x", "u", "lam"], ["h_xx", "h_uu", "h_ux"]),
    }


def _local_models(x, u, rep: BeliefRepresentation, params: ModelParameters, marginal: bool, ce: bool
                  ) -> dict[str, ca.Function]:
    """The local models (local_models) of the parts that are cheap to evaluate but expensive to
    differentiate, as OptimalControlProblem's `supplied` entries (x, u, x_bar, u_bar) -> value:
    "l_local", the gate cost's orthant evaluated, not differentiated (costs.bivariate_normal_orthant_local);
    "f_local" (compact beliefs with E_b[W]; the full belief supplies f's derivatives itself), the
    closed form of E_b[W] likewise (observation.expected_fovea_sigmoid_local)."""
    nx = x.numel()
    s, P = x[: layout.NX_MEAN], x[layout.NX_MEAN:]
    x_bar, u_bar = ca.SX.sym("x_bar", nx), ca.SX.sym("u_bar", layout.NU)
    s_bar, P_bar = x_bar[: layout.NX_MEAN], x_bar[layout.NX_MEAN:]
    out = {}
    if params.gate_weight > 0:
        out["l_local"] = ca.Function("running_cost_local", [x, u, x_bar, u_bar],
                                     [running_cost(s, P, u, rep, params, ce, (s_bar, P_bar, u_bar))])
    if params.observation_noise == "expected" and rep.name != "full":
        s_next, P_next = belief_step(s, P, u, rep, params, marginal, around=(s_bar, P_bar))
        out["f_local"] = ca.Function("belief_step_local", [x, u, x_bar, u_bar], [ca.vertcat(s_next, P_next)])
    return out


def build_problem(params: ModelParameters, scene: Scene, N: int, belief: str = "isotropic",
                  marginal: bool = False, certainty_equivalent: bool = False) -> EyeHandProblem:
    """The eye-hand belief-space problem as CasADi functions f(x, u), l(x, u), lf(x).

    For the full belief, f is MX (an LDL^T solve; the NLP differentiates it at the matrix level) with
    closed-form derivatives supplied (`full_belief_dynamics`, what DDP and the generated code use);
    l and lf are SX for every representation.

    `certainty_equivalent`: plan as if the means were the truth (model.costs: no covariance in any
    cost term); the belief and its dynamics stay, so both planners' plans run through the same EKF
    in the closed loop.

    `marginal`: the problem with the shared offsets' correlations dropped, each coordinate keeping
    its marginal prior variance and drift (the diagonals of Sigma_0 and Q), in a compact belief: a
    cheap stand-in for a correlated scene, which the search uses to rank its starts
    (`search.surrogate`); not the model of that scene.
    """
    rep = make_representation(belief)
    correlated = scene.correlated or params.sigma_gate > 0 or params.sigma_scene > 0
    if marginal and rep.name == "full":
        raise ValueError("the marginal problem drops the correlations; give it a compact belief")
    if correlated and rep.name != "full" and not marginal:
        raise ValueError(f"shared offsets correlate the belief; belief {rep.name!r} has no covariances, use 'full'")
    nx = layout.NX_MEAN + rep.size
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", layout.NU)
    s, P = x[: layout.NX_MEAN], x[layout.NX_MEAN:]
    supplied = {}
    if rep.name == "full":
        xm, um = ca.MX.sym("x", nx), ca.MX.sym("u", layout.NU)
        f = ca.Function("belief_step", [xm, um], [ca.vertcat(*belief_step(xm[: layout.NX_MEAN], xm[layout.NX_MEAN:],
                                                                           um, rep, params))], ["x", "u"], ["x_next"])
        supplied = full_belief_dynamics(params, rep, f)
    else:
        s_next, P_next = belief_step(s, P, u, rep, params, marginal)
        f = ca.Function("belief_step", [x, u], [ca.vertcat(s_next, P_next)], ["x", "u"], ["x_next"])
    ce = certainty_equivalent
    l = ca.Function("running_cost", [x, u], [running_cost(s, P, u, rep, params, ce)], ["x", "u"], ["l"])
    supplied.update(_local_models(x, u, rep, params, marginal, ce))
    lf = ca.Function("terminal_cost", [x], [terminal_cost(s, P, rep, params, ce)], ["x"], ["lf"])
    if correlated and not marginal:
        prior = rep.pack_covariance(scene.initial_covariance())
    else:
        prior = rep.pack_prior(np.diag(scene.initial_covariance()).copy())
    x0 = np.concatenate([scene.initial_mean(), prior])
    names = layout.STATE_NAMES + tuple(f"P{i}" for i in range(rep.size))
    ocp = OptimalControlProblem(
        f=f, l=l, lf=lf, x0=x0, N=N, name=f"eyehand_{rep.name}" + ("_ce" if ce else ""),
        state_names=names, control_names=layout.CONTROL_NAMES, supplied=supplied,
    )
    return EyeHandProblem(ocp=ocp, params=params, scene=scene, representation=rep, certainty_equivalent=ce)
