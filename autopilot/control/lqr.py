"""Discrete LQR for the EKF-based baseline inner loop (paper section 3.2, method.md section 8).

The paper gives no weights; method.md section 8 fixes Q_u = diag(100, 1, 100, 1, 100, 1),
R_u = I3 on the nominal hover model (A~, B~) of eq. (5), which gives per-axis gains near
[9.8, 1.2-1.4] and closed-loop |lambda| of 0.96-0.99 at Ts = 1 ms. Sign convention: u = -K x
(the state-feedback part of the control law (7)).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from autopilot.control.attitude_model import AttitudeModel


def dlqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Infinite-horizon discrete LQR, u_k = -K x_k, minimising sum x^T Q x + u^T R u.

    Parameters
    ----------
    A : ndarray, shape (n, n)
        State matrix of x_{k+1} = A x_k + B u_k.
    B : ndarray, shape (n, m)
        Input matrix.
    Q : ndarray, shape (n, n)
        State weight, symmetric positive semi-definite.
    R : ndarray, shape (m, m)
        Input weight, symmetric positive definite.

    Returns
    -------
    K : ndarray, shape (m, n)
        Gain K = (R + B^T S B)^-1 B^T S A.
    S : ndarray, shape (n, n)
        Stabilising solution of the DARE
        S = A^T S A - A^T S B (R + B^T S B)^-1 B^T S A + Q.
    eigenvalues : ndarray, shape (n,)
        Closed-loop eigenvalues of A - B K (complex).
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    Q = np.asarray(Q, dtype=float)
    R = np.asarray(R, dtype=float)
    S = scipy.linalg.solve_discrete_are(A, B, Q, R)
    S = 0.5 * (S + S.T)  # the solver returns S symmetric only to rounding
    # solve, not inv: R + B^T S B is well conditioned here but this is the cheaper, stabler form
    K = scipy.linalg.solve(R + B.T @ S @ B, B.T @ S @ A, assume_a="pos")
    eigenvalues = np.linalg.eigvals(A - B @ K)
    return K, S, eigenvalues


def riccati_residual(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, S: np.ndarray) -> float:
    """Relative residual of the discrete algebraic Riccati equation at S.

    Returns ||S - (A^T S A - A^T S B (R + B^T S B)^-1 B^T S A + Q)||_F / ||S||_F [-].
    """
    BtSA = B.T @ S @ A
    rhs = A.T @ S @ A - BtSA.T @ np.linalg.solve(R + B.T @ S @ B, BtSA) + Q
    return float(np.linalg.norm(S - rhs) / np.linalg.norm(S))


@dataclass(frozen=True)
class LqrWeights:
    """LQR weights of the attitude loop (method.md section 8; the paper gives none).

    Attributes
    ----------
    q_u_diag : tuple of 6 float
        Diagonal of Q_u on x = [phi, phi_dot, theta, theta_dot, psi, psi_dot]
        [1/rad^2, s^2/rad^2].
    r_u_diag : tuple of 3 float
        Diagonal of R_u on u = [tau_phi, tau_theta, tau_psi] [1/(N m)^2].
    """

    q_u_diag: tuple[float, ...] = (100.0, 1.0, 100.0, 1.0, 100.0, 1.0)
    r_u_diag: tuple[float, ...] = (1.0, 1.0, 1.0)

    @property
    def Q_u(self) -> np.ndarray:
        """State weight Q_u (6x6)."""
        return np.diag(np.asarray(self.q_u_diag, dtype=float))

    @property
    def R_u(self) -> np.ndarray:
        """Input weight R_u (3x3)."""
        return np.diag(np.asarray(self.r_u_diag, dtype=float))


def design_lqr(weights: LqrWeights = LqrWeights(), model: AttitudeModel | None = None) -> np.ndarray:
    """LQR gain of the inner loop on the hover model (A~, B~) of eq. (5).

    Parameters
    ----------
    weights : LqrWeights
        Q_u and R_u.
    model : AttitudeModel, optional
        Nominal model; default `AttitudeModel.from_params()` (Ts = 1 ms, Table 2).

    Returns
    -------
    K : ndarray, shape (3, 6)
        Gain of u = -K x [N m/rad, N m s/rad]; per axis about [9.75, 1.20] (roll, pitch) and
        [9.85, 1.36] (yaw) with the default weights.
    """
    if model is None:
        model = AttitudeModel.from_params()
    key = b"".join(np.ascontiguousarray(a, dtype=float).tobytes()
                   for a in (model.A_nom, model.B, weights.Q_u, weights.R_u))
    if key not in _GAIN_CACHE:
        K, _S, _eig = dlqr(model.A_nom, model.B, weights.Q_u, weights.R_u)
        # The hover model decouples the axes exactly; zero the rounding-level cross terms so the
        # gain is exactly block diagonal, as the per-axis reading of method.md assumes.
        K[np.abs(K) < 1e-12 * np.abs(K).max()] = 0.0
        _GAIN_CACHE[key] = K
    return _GAIN_CACHE[key].copy()


_GAIN_CACHE: dict = {}
"""`design_lqr`'s gains by their inputs' bytes (`gcs paper` designs the same gain a few hundred times)."""
