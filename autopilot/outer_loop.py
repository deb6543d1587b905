"""Outer loops at T_o = 10 ms: PI position (12), P velocity (11), set-point conversion (10).

Identical gains on the three Cartesian axes, as in the paper. Plain floats throughout: this
runs at 100 Hz inside the 1 kHz loop, where tiny numpy arrays would cost more than the math.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class OuterGains:
    """Gains of the outer loops, the same on x, y and z.

    Attributes
    ----------
    k_p1 : float
        Velocity P gain of eq. (11) [1/s].
    k_p2 : float
        Position P gain of eq. (12) [1/s].
    k_i2 : float
        Position I gain of eq. (12) [1/s^2].
    """

    k_p1: float
    k_p2: float
    k_i2: float

    def __post_init__(self):
        for name in ("k_p1", "k_p2", "k_i2"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.k_p1, self.k_p2, self.k_i2)


PAPER_GAINS = {
    # Section 4, first scenario, gamma = 0.
    "lmi_surveillance": OuterGains(k_p1=18.7167, k_p2=10.9001, k_i2=4.1586),
    "ekf_lqr_surveillance": OuterGains(k_p1=3.4475, k_p2=3.5987, k_i2=1.3123),
    # Section 4, first scenario re-optimised with gamma = 100 (Figure 10).
    "lmi_surveillance_gamma100": OuterGains(k_p1=3.1066, k_p2=17.1209, k_i2=6.3371),
    # Section 4, lemniscate, gamma = 100.
    "lmi_lemniscate": OuterGains(k_p1=24.9408, k_p2=8.5967, k_i2=7.0966),
    "ekf_lqr_lemniscate": OuterGains(k_p1=38.7325, k_p2=3.5048, k_i2=14.5782),
}
"""The outer gains published in the paper, by controller and scenario."""


class PositionPI:
    """Eq. (12) per axis, with the trapezoid integral accumulated (method.md section 9).

        e_k = p_d,k - p_k
        I_k = I_{k-1} + (T_o / 2) (e_k + e_{k-1})
        v_d,k = k_p2 e_k + k_i2 I_k

    The printed eq. (12) drops the accumulation; without it the loop has no integral action.
    """

    def __init__(self, k_p2: float, k_i2: float, T_o: float):
        self.k_p2, self.k_i2, self.T_o = k_p2, k_i2, T_o
        self.reset()

    def reset(self) -> None:
        self.integral = [0.0, 0.0, 0.0]
        self.prev_error = [0.0, 0.0, 0.0]

    def update(self, p_d, p) -> tuple[float, float, float]:
        """Velocity set-point [m/s] from the position reference p_d and position p [m]."""
        half = 0.5 * self.T_o
        v_d = [0.0, 0.0, 0.0]
        for i in range(3):
            e = p_d[i] - p[i]
            self.integral[i] += half * (e + self.prev_error[i])
            self.prev_error[i] = e
            v_d[i] = self.k_p2 * e + self.k_i2 * self.integral[i]
        return v_d[0], v_d[1], v_d[2]


def velocity_p(k_p1: float, v_d, v) -> tuple[float, float, float]:
    """Eq. (11): virtual controls u~ = k_p1 (v_d - v) [m/s^2]."""
    return (k_p1 * (v_d[0] - v[0]), k_p1 * (v_d[1] - v[1]), k_p1 * (v_d[2] - v[2]))


MIN_VERTICAL_ACCEL = 0.1
"""Lower bound on u~_3 + g [m/s^2] in eq. (10): the conversion divides by it, and a command
to fall faster than free fall (u~_3 + g <= 0) has no tilt that realises it."""


def setpoints_from_virtual(u1: float, u2: float, u3: float, m: float, g: float,
                           min_vertical_accel: float = MIN_VERTICAL_ACCEL):
    """Eq. (10): thrust and attitude set-points from the virtual controls of eq. (9).

    Parameters
    ----------
    u1, u2, u3 : float
        Desired accelerations x_dd, y_dd, z_dd [m/s^2] (paper frame, z up).
    m, g : float
        Mass [kg], gravity [m/s^2].
    min_vertical_accel : float
        Floor of u~_3 + g [m/s^2], so of the thrust (m times it).

    Returns
    -------
    thrust : float
        F~_t = m (u~_3 + g) [N].
    phi_d, theta_d, psi_d : float
        -u~_2 / (u~_3 + g), u~_1 / (u~_3 + g), 0 [rad].
    """
    a_z = max(u3 + g, min_vertical_accel)
    return m * a_z, -u2 / a_z, u1 / a_z, 0.0
