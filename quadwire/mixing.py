"""Rotor mixing: eq. (3) and its inverse, eq. (4) (reconstructed in method.md, section 1).

Rotor order and signs as in the paper: rotors 1 and 3 on the pitch axis spin one way,
2 and 4 on the roll axis the other, omega_d = Omega_1 + Omega_3 - Omega_2 - Omega_4.
"""
from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def rotor_speeds_squared(thrust, tau_phi, tau_theta, tau_psi, b, d, out):
    """Squared rotor speeds that produce the wrench, inverting eq. (3), before saturation.

    Parameters
    ----------
    thrust : float
        Total thrust F_t [N].
    tau_phi, tau_theta, tau_psi : float
        Torques of eq. (3) [N m] (without the lever arm l, which eq. (1) applies).
    b, d : float
        Thrust and drag factors of Table 2.
    out : ndarray, shape (4,)
        Written with Omega_i^2 [rad^2/s^2]; may be negative (infeasible wrench).
    """
    f = thrust / (4.0 * b)
    y = tau_psi / (4.0 * d)
    out[0] = f + tau_theta / (2.0 * b) + y
    out[2] = f - tau_theta / (2.0 * b) + y
    out[1] = f + tau_phi / (2.0 * b) - y
    out[3] = f - tau_phi / (2.0 * b) - y


@numba.njit(cache=True)
def rotor_speeds(thrust, tau_phi, tau_theta, tau_psi, b, d, omega_max, out):
    """Rotor speeds of eq. (4) with saturation 0 <= Omega_i <= omega_max [rad/s].

    Negative squares are clipped to 0; omega_max = inf gives the paper's unlimited rotors.
    Returns omega_d = Omega_1 + Omega_3 - Omega_2 - Omega_4 [rad/s].
    """
    rotor_speeds_squared(thrust, tau_phi, tau_theta, tau_psi, b, d, out)
    for i in range(4):
        w2 = out[i]
        w = math.sqrt(w2) if w2 > 0.0 else 0.0
        out[i] = w if w < omega_max else omega_max
    return out[0] + out[2] - out[1] - out[3]


@numba.njit(cache=True)
def wrench_from_rotor_speeds(omega, b, d, out):
    """Eq. (3): (F_t, tau_phi, tau_theta, tau_psi) from the four rotor speeds [rad/s]."""
    s0 = omega[0] * omega[0]
    s1 = omega[1] * omega[1]
    s2 = omega[2] * omega[2]
    s3 = omega[3] * omega[3]
    out[0] = b * (s0 + s1 + s2 + s3)
    out[1] = b * (s1 - s3)
    out[2] = b * (s0 - s2)
    out[3] = d * (s0 + s2 - s1 - s3)


def mix(wrench: np.ndarray, b: float, d: float, omega_max: float = math.inf) -> tuple[np.ndarray, float]:
    """Convenience form of `rotor_speeds` for analysis and tests.

    Returns
    -------
    omega : ndarray, shape (4,)
        Saturated rotor speeds [rad/s].
    omega_d : float
        Gyroscopic speed sum [rad/s].
    """
    out = np.zeros(4)
    omega_d = rotor_speeds(float(wrench[0]), float(wrench[1]), float(wrench[2]), float(wrench[3]),
                           b, d, omega_max, out)
    return out, omega_d
