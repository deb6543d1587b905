"""Discrete quasi-linear attitude model, eq. (5) (reconstructed in method.md, section 2).

State x = [phi, phi_dot, theta, theta_dot, psi, psi_dot] [rad, rad/s], input
u = [tau_phi, tau_theta, tau_psi] [N m], in the paper's frame (z up, ZYX Euler angles):

    x_{k+1} = A(x_k) x_k + B (u_k + d_k) + G_p(x_k) omega_{d,k}
    y_k     = C x_k + G_y v_k

A(x) = I + Ts A_c(x) holds the yaw rate in the coupling entries, so the polytope over the
angular rates [-rate_bound, rate_bound]^3 has 8 vertices (A depends on psi_dot and, through
I3, on phi_dot; G_p on phi_dot and theta_dot).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from quadwire.airframe import TABLE2, QuadrotorParams

N_X = 6
"""Attitude states."""
N_U = 3
"""Torque inputs (and fault components)."""
N_Y = 3
"""Measured angles."""
ANGLE_INDEX = (0, 2, 4)
RATE_INDEX = (1, 3, 5)


def continuous_A(rates: np.ndarray, params: QuadrotorParams = TABLE2) -> np.ndarray:
    """A_c(x) of the quasi-linear factorisation at the angular rates (phi_dot, theta_dot, psi_dot).

    Parameters
    ----------
    rates : array_like, shape (3,)
        Euler angle rates [rad/s].
    params : QuadrotorParams

    Returns
    -------
    A_c : ndarray, shape (6, 6) [1/s]
    """
    phi_dot, _theta_dot, psi_dot = rates
    A_c = np.zeros((N_X, N_X))
    A_c[0, 1] = A_c[2, 3] = A_c[4, 5] = 1.0
    A_c[1, 3] = params.I1 * psi_dot
    A_c[3, 1] = params.I2 * psi_dot
    A_c[5, 3] = params.I3 * phi_dot
    return A_c


def discrete_A(rates: np.ndarray, Ts: float = 1e-3, params: QuadrotorParams = TABLE2) -> np.ndarray:
    """A(x) = I + Ts A_c(x) of eq. (5) [-]."""
    return np.eye(N_X) + Ts * continuous_A(rates, params)


def continuous_B(params: QuadrotorParams = TABLE2) -> np.ndarray:
    """B_c with l/I_x, l/I_y, l/I_z on the rate rows [1/(kg m)]."""
    B_c = np.zeros((N_X, N_U))
    B_c[1, 0] = params.l / params.I_x
    B_c[3, 1] = params.l / params.I_y
    B_c[5, 2] = params.l / params.I_z
    return B_c


def discrete_B(Ts: float = 1e-3, params: QuadrotorParams = TABLE2) -> np.ndarray:
    """B = Ts B_c of eq. (5); constant, so B = B~."""
    return Ts * continuous_B(params)


def output_C() -> np.ndarray:
    """C selecting the three angles, shape (3, 6)."""
    C = np.zeros((N_Y, N_X))
    C[0, 0] = C[1, 2] = C[2, 4] = 1.0
    return C


def discrete_Gp(rates: np.ndarray, Ts: float = 1e-3, params: QuadrotorParams = TABLE2) -> np.ndarray:
    """G_p(x), the gyroscopic input of omega_d in eq. (5), shape (6, 1) [kg m^2 ... -> rad/s per rad/s].

    G_p = Ts [0, -(J_R/I_x) theta_dot, 0, (J_R/I_y) phi_dot, 0, 0]^T.
    """
    phi_dot, theta_dot, _psi_dot = rates
    G = np.zeros((N_X, 1))
    G[1, 0] = -Ts * params.J_R / params.I_x * theta_dot
    G[3, 0] = Ts * params.J_R / params.I_y * phi_dot
    return G


def rate_vertices(rate_bound: float = 12 * np.pi) -> np.ndarray:
    """The 2^3 vertices of the angular-rate box [-rate_bound, rate_bound]^3, shape (8, 3) [rad/s]."""
    return np.array(list(itertools.product((-rate_bound, rate_bound), repeat=3)), dtype=float)


@dataclass(frozen=True)
class AttitudeModel:
    """The matrices of eq. (5) and the observer model (6) at one sampling time.

    Attributes
    ----------
    Ts : float
        Sampling time [s].
    A_nom, B : ndarray
        A~ = A(0) and B = B~ (6x6, 6x3).
    C : ndarray
        Angle selector (3x6).
    A_e, B_e, C_e : ndarray
        Augmented observer model of eq. (6): A~_e = [[A~, B~], [0, I]], B~_e = [B~; 0],
        C_e = [C, 0] (9x9, 9x3, 3x9).
    """

    Ts: float
    A_nom: np.ndarray
    B: np.ndarray
    C: np.ndarray
    A_e: np.ndarray
    B_e: np.ndarray
    C_e: np.ndarray

    @classmethod
    def from_params(cls, Ts: float = 1e-3, params: QuadrotorParams = TABLE2) -> AttitudeModel:
        A_nom = discrete_A(np.zeros(3), Ts, params)
        B = discrete_B(Ts, params)
        C = output_C()
        A_e = np.block([[A_nom, B], [np.zeros((N_U, N_X)), np.eye(N_U)]])
        B_e = np.vstack([B, np.zeros((N_U, N_U))])
        C_e = np.hstack([C, np.zeros((N_Y, N_U))])
        return cls(Ts, A_nom, B, C, A_e, B_e, C_e)
