"""Belief representations and the nominal-belief EKF covariance update (paper, section 2.2, eq. 4).

The belief over the 14 uncertain coordinates (hands, target, obstacles) is N(mean, Sigma); gaze
and k are known exactly and live in the mean only.  Three representations of Sigma share one
interface:

- `full`: Sigma packed as its 105 lower-triangular entries (the general EKF);
- `diagonal`: 14 variances;
- `isotropic`: 7 variances, one per planar element.

Because F_s, Q and W are diagonal here (and isotropic per element), a diagonal (isotropic) prior
stays diagonal (isotropic) exactly under eq. 4, so the small forms are exact, not approximations.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from . import layout

N_UNC = layout.N_UNCERTAIN  # the covariance size: 14 uncertain coordinates (NU is the control size)
_TRIL = np.tril_indices(N_UNC)  # packing order of the full representation (row-major lower triangle)


class BeliefRepresentation:
    """How the covariance part of the belief vector is stored and updated."""

    name: str
    size: int

    def pack_prior(self, variances14: np.ndarray) -> np.ndarray:
        """Belief parameters of a diagonal prior with the given 14 variances."""
        raise NotImplementedError

    def covariance(self, P):
        """The 14 x 14 covariance as a CasADi matrix (for generic formulas)."""
        raise NotImplementedError

    def covariance_update(self, P, F, Q, W):
        """Eq. 4: H = F Sigma F^T + Q,  Sigma' = H - H (H + W)^-1 H (observation Jacobian = I).

        F: 14 x 14 Jacobian of the mean dynamics on the uncertain coordinates; Q, W: the 14
        diagonal entries of process and observation noise.  Returns the new parameters.
        """
        raise NotImplementedError

    def variances(self, P):
        """The 14 diagonal entries of Sigma (CasADi)."""
        raise NotImplementedError

    def pair_covariance(self, P, a: int, b: int):
        """2 x 2 covariance of (element a - element b), element indices into UNCERTAIN_ELEMENTS."""
        S = self.covariance(P)
        ia, ib = 2 * a, 2 * b
        Saa, Sbb = S[ia:ia + 2, ia:ia + 2], S[ib:ib + 2, ib:ib + 2]
        Sab = S[ia:ia + 2, ib:ib + 2]
        return Saa + Sbb - Sab - Sab.T

    def numpy_variances(self, P: np.ndarray) -> np.ndarray:
        """The 14 diagonal entries of Sigma from numeric parameters (rows of P: time steps)."""
        raise NotImplementedError


def _posterior_scalar(h, w):
    """h w / (h + w): eq. 4 for one independent coordinate.

    Written as a product over a sum rather than h - h^2 / (h + w): the latter cancels
    catastrophically in the fovea (w << h), where the posterior is about w.
    """
    return h * w / (h + w)


class DiagonalBelief(BeliefRepresentation):
    name = "diagonal"
    size = N_UNC

    def pack_prior(self, variances14):
        return np.asarray(variances14, dtype=float).copy()

    def covariance(self, P):
        return ca.diag(P)

    def covariance_update(self, P, F, Q, W):
        # F is the identity on the uncertain coordinates here; a diagonal F keeps this exact.
        Fd = ca.diag(F)
        H = Fd**2 * P + Q
        return _posterior_scalar(H, W)

    def variances(self, P):
        return P

    def pair_covariance(self, P, a, b):
        return ca.diag(P[2 * a:2 * a + 2] + P[2 * b:2 * b + 2])

    def numpy_variances(self, P):
        return np.asarray(P)


class IsotropicBelief(BeliefRepresentation):
    name = "isotropic"
    size = layout.N_ELEMENTS

    def pack_prior(self, variances14):
        v = np.asarray(variances14, dtype=float).reshape(-1, 2)
        if not np.allclose(v[:, 0], v[:, 1]):
            raise ValueError("the isotropic belief needs equal x and y prior variances per element")
        return v[:, 0].copy()

    def covariance(self, P):
        return ca.diag(ca.repmat(P.T, 2, 1).reshape((N_UNC, 1)))

    def covariance_update(self, P, F, Q, W):
        Fd = ca.diag(F)
        # F, Q and W are isotropic per element: take the x entry of each element.
        H = Fd[0::2] ** 2 * P + Q[0::2]
        return _posterior_scalar(H, W[0::2])

    def variances(self, P):
        return ca.vertcat(*[P[i] for i in range(layout.N_ELEMENTS) for _ in range(2)])

    def pair_covariance(self, P, a, b):
        return (P[a] + P[b]) * ca.DM.eye(2)

    def numpy_variances(self, P):
        return np.repeat(np.asarray(P), 2, axis=-1)


def _forward_substitution(L, B):
    """Solve L X = B for lower-triangular L, written out so the expression stays O(n^2) per column
    (casadi's generic symbolic solve would factorise the triangular matrix again)."""
    n = L.size1()
    rows = []
    for i in range(n):
        acc = B[i, :]
        for j in range(i):
            acc = acc - L[i, j] * rows[j]
        rows.append(acc / L[i, i])
    return ca.vertcat(*rows)


def kalman_update(H, W):
    """Eq. 4 on SX: Sigma' = H - H (H + W)^-1 H with W diagonal, in Joseph form.

    G = (H + W)^-1 from an unrolled Cholesky factor of the innovation covariance H + W (symmetric
    positive definite) and a triangular inverse; the gain K = H G and A = I - K, formed as W G:
    since (H + W) G = I, W G equals I - H G exactly, and the product stays accurate where K ~ I (in
    the fovea, W << H), where I - K would cancel.  Sigma' = A H A^T + K W K^T (Joseph form: a sum
    of two congruences, symmetric positive semidefinite in floating point), symmetrised.
    """
    n = H.size1()
    L = ca.chol(H + ca.diag(W)).T  # casadi's chol returns the upper factor R, S = R^T R
    L_inv = _forward_substitution(L, ca.SX.eye(n))
    G = ca.mtimes(L_inv.T, L_inv)
    K = ca.mtimes(H, G)
    A = ca.mtimes(ca.diag(W), G)
    new = ca.mtimes([A, H, A.T]) + ca.mtimes([K, ca.diag(W), K.T])
    return 0.5 * (new + new.T)


def kalman_update_derivatives(H, W, lam, pack, unpack):
    """Closed-form first and second derivatives of eq. 4's map (H, W) -> Sigma' (MX, packed).

    H: 14 x 14 (symmetric), W: the 14 diagonal entries, lam: a covector of packed Sigma' (105);
    pack (105 x 196), unpack (196 x 105): the constant maps between packed and vec form.
    With S = H + W, G = S^-1, K = H G, A = I - K = W G, the differential is
        d Sigma' = A dH A^T + K dW K^T,
    so with vec(A X B^T) = (B (x) A) vec(X):  J_H = pack (A (x) A) unpack,  J_W[:, c] = pack vec(k_c k_c^T).
    With Lam the symmetric matrix of lam (lam^T packed(X) = <Lam, X>) and u = A dH - K dW, the second
    differential of <Lam, Sigma'> is  -2 <u1, Lam u2 G>, i.e. with M = A^T Lam A, N = A^T Lam K,
    R = K^T Lam K:
        HH = -2 unpack^T (G (x) M) unpack,   HW[:, c] = 2 unpack^T vec(n_c g_c^T),   WW = -2 R o G.
    Matrix products of 14 x 14 and 196 x 196 blocks, generated as loops, against O(n^6) scalar
    operations for CasADi's AD of the factorisation (about 8 million SX nodes for the Hessian).
    G comes from an LDL^T factorisation of S (symmetric positive definite: S >= W > 0), symmetrised.

    Returns (J_H (105 x 105), J_W (105 x 14), HH (105 x 105), HW (105 x 14), WW (14 x 14)).
    """
    n = H.size1()
    S = H + ca.diag(W)
    G = ca.solve(S, ca.MX.eye(n), "ldl")
    G = 0.5 * (G + G.T)
    K = ca.mtimes(H, G)
    A = ca.repmat(W, 1, n) * G
    Lt = ca.reshape(ca.mtimes(pack.T, lam), n, n)  # lam on the lower triangle
    Lam = 0.5 * (Lt + Lt.T)
    M = ca.mtimes([A.T, Lam, A])
    N = ca.mtimes([A.T, Lam, K])
    R = ca.mtimes([K.T, Lam, K])
    diag_cols = np.zeros((n * n, n))
    diag_cols[np.arange(n) * (n + 1), np.arange(n)] = 1.0  # columns c (n + 1) of a Kronecker product
    sel = ca.DM(ca.sparsify(ca.DM(diag_cols)))
    J_H = ca.mtimes([pack, ca.kron(A, A), unpack])
    J_W = ca.mtimes([pack, ca.kron(K, K), sel])
    HH = -2 * ca.mtimes([unpack.T, ca.kron(G, M), unpack])
    HW = 2 * ca.mtimes([unpack.T, ca.kron(G, N), sel])
    WW = -2 * R * G
    return J_H, J_W, HH, HW, WW


class FullBelief(BeliefRepresentation):
    """Sigma packed as its lower triangle (the general EKF; a prior or process noise with
    correlations, e.g. the shared offsets of config prior.gate_offset_variance, needs it).

    The problem builds its update in MX (an LDL^T solve, which the NLP differentiates at the
    matrix level) and hands the solvers the closed-form derivatives of `kalman_update_derivatives`
    (problem.full_belief_dynamics); CasADi's scalar AD of the factorisation would have ~8 million
    SX nodes.  On SX symbols the update is `kalman_update` (an unrolled Cholesky factorisation)."""

    name = "full"
    size = N_UNC * (N_UNC + 1) // 2

    def __init__(self):
        # Constant maps between the packed vector and vec(Sigma) (column-major), so that packing
        # and unpacking are single sparse products in SX and MX alike.
        unpack = np.zeros((N_UNC * N_UNC, self.size))
        pack = np.zeros((self.size, N_UNC * N_UNC))
        for n, (i, j) in enumerate(zip(*_TRIL)):
            unpack[i + N_UNC * j, n] = unpack[j + N_UNC * i, n] = 1.0
            pack[n, i + N_UNC * j] = 1.0
        self._unpack = ca.DM(ca.sparsify(ca.DM(unpack)))
        self._pack_map = ca.DM(ca.sparsify(ca.DM(pack)))

    def pack_prior(self, variances14):
        return np.diag(np.asarray(variances14, dtype=float))[_TRIL].copy()

    def covariance(self, P):
        return ca.reshape(ca.mtimes(self._unpack, P), N_UNC, N_UNC)

    def _pack(self, S):
        return ca.mtimes(self._pack_map, ca.vec(S))

    def pack_covariance(self, Sigma: np.ndarray) -> np.ndarray:
        """Belief parameters of a (dense, symmetric) 14 x 14 prior covariance."""
        S = np.asarray(Sigma, dtype=float)
        return (0.5 * (S + S.T))[_TRIL].copy()

    def covariance_update(self, P, F, Q, W):
        Sigma = self.covariance(P)
        Qm = ca.diag(Q) if Q.shape[1] == 1 else Q
        H = ca.mtimes([F, Sigma, F.T]) + Qm
        if isinstance(P, ca.MX):
            # MX: differentiated at the matrix level (the NLP's f).  K^T = S^-1 H by an LDL^T solve of
            # S = H + W, symmetric positive definite; never an explicit inverse.
            Wm = ca.diag(W)
            K = ca.solve(H + Wm, H, "ldl").T
            IK = ca.DM.eye(N_UNC) - K
            # Joseph form: Sigma' = (I-K) H (I-K)^T + K W K^T.  A sum of two congruences, so Sigma'
            # stays symmetric positive semidefinite in floating point, unlike H - H S^-1 H, which can
            # lose definiteness by cancellation; the explicit symmetrisation removes rounding asymmetry.
            new = ca.mtimes([IK, H, IK.T]) + ca.mtimes([K, Wm, K.T])
            return self._pack(0.5 * (new + new.T))
        return self._pack(kalman_update(H, W))

    def variances(self, P):
        return ca.diag(self.covariance(P))

    def numpy_variances(self, P):
        P = np.asarray(P)
        diag_pos = [n for n, (i, j) in enumerate(zip(*_TRIL)) if i == j]
        return P[..., diag_pos]

    @staticmethod
    def numpy_covariance(P: np.ndarray) -> np.ndarray:
        S = np.zeros((N_UNC, N_UNC))
        S[_TRIL] = P
        return S + np.tril(S, -1).T


REPRESENTATIONS = {cls.name: cls for cls in (FullBelief, DiagonalBelief, IsotropicBelief)}
BELIEFS = tuple(cls.name for cls in (IsotropicBelief, DiagonalBelief, FullBelief))  # the choice list


def make_representation(name: str) -> BeliefRepresentation:
    try:
        return REPRESENTATIONS[name]()
    except KeyError:
        raise ValueError(f"unknown belief representation {name!r}; expected one of {sorted(REPRESENTATIONS)}")
