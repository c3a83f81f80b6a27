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


def _back_substitution(U, B):
    """Solve U X = B for upper-triangular U."""
    n = U.size1()
    rows = [None] * n
    for i in reversed(range(n)):
        acc = B[i, :]
        for j in range(i + 1, n):
            acc = acc - U[i, j] * rows[j]
        rows[i] = acc / U[i, i]
    return ca.vertcat(*rows)


class FullBelief(BeliefRepresentation):
    """Sigma packed as its lower triangle.  Built in MX by the problem (see problem.py): scalar SX
    expansion of a 14 x 14 factorisation and its second derivatives has ~8 million nodes, while
    matrix-level MX differentiation keeps the generated code at about 1 MB."""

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

    def covariance_update(self, P, F, Q, W):
        Sigma = self.covariance(P)
        H = ca.mtimes([F, Sigma, F.T]) + ca.diag(Q)
        Wm = ca.diag(W)
        S = H + Wm
        # K^T = S^-1 H (S, H symmetric).  S is symmetric positive definite: an LDL^T solve (MX) or a
        # Cholesky factor with triangular substitutions (SX), never an explicit inverse.
        if isinstance(P, ca.MX):
            Kt = ca.solve(S, H, "ldl")
        else:
            L = ca.chol(S).T  # casadi's chol returns the upper factor R, S = R^T R
            Kt = _back_substitution(L.T, _forward_substitution(L, H))
        K = Kt.T
        IK = ca.DM.eye(N_UNC) - K
        # Joseph form: Sigma' = (I-K) H (I-K)^T + K W K^T.  A sum of two congruences, so Sigma'
        # stays symmetric positive semidefinite in floating point, unlike H - H S^-1 H, which can
        # lose definiteness by cancellation; the explicit symmetrisation removes rounding asymmetry.
        new = ca.mtimes([IK, H, IK.T]) + ca.mtimes([K, Wm, K.T])
        return self._pack(0.5 * (new + new.T))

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
