"""The outer loops' gains (pure data, no numerics imported): the paper's published sets and the
vehicle's defaults. Their own module so that the parameter table (`autopilot.parameters`, whose
defaults they are) and every command line that reads it start without numba and scipy
(`autopilot.control.outer_loop`, which flies them, re-exports them).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["OuterGains", "PAPER_GAINS", "VEHICLE_GAINS"]


@dataclass(frozen=True)
class OuterGains:
    """Gains of the outer loops: the paper's one set for x, y and z, or a vertical position
    gain of its own (PX4's MPC_XY_P and MPC_Z_P: the vehicle's parameters).

    Attributes
    ----------
    k_p1 : float
        Velocity P gain of eq. (11) [1/s].
    k_p2 : float
        Position P gain of eq. (12) on x and y [1/s] (and on z unless `k_p2_z` is given).
    k_i2 : float
        Position I gain of eq. (12) [1/s^2].
    k_p2_z : float, optional
        Position P gain of eq. (12) on z [1/s]; default `k_p2` (the paper's: one gain), so
        ``OuterGains(a, b, c) == OuterGains(a, b, c, b)``.
    """

    k_p1: float
    k_p2: float
    k_i2: float
    k_p2_z: float | None = None

    def __post_init__(self):
        if self.k_p2_z is None:
            object.__setattr__(self, "k_p2_z", self.k_p2)
        for name in ("k_p1", "k_p2", "k_i2", "k_p2_z"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")

    @property
    def k_p2_axes(self) -> tuple[float, float, float]:
        """Position P gains on (x, y, z) [1/s]."""
        return (self.k_p2, self.k_p2, self.k_p2_z)

    def as_tuple(self) -> tuple[float, ...]:
        """(k_p1, k_p2, k_i2), with k_p2_z last when it differs from k_p2 (``OuterGains(*t)``
        rebuilds it; the paper's sets keep their three numbers, so their cache keys)."""
        if self.k_p2_z == self.k_p2:
            return (self.k_p1, self.k_p2, self.k_i2)
        return (self.k_p1, self.k_p2, self.k_i2, self.k_p2_z)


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

_SURVEILLANCE = PAPER_GAINS["ekf_lqr_surveillance"]
VEHICLE_GAINS = {
    "lmi": OuterGains(_SURVEILLANCE.k_p1, _SURVEILLANCE.k_p2, _SURVEILLANCE.k_i2, k_p2_z=5.0),
    "ekf_lqr": OuterGains(_SURVEILLANCE.k_p1, _SURVEILLANCE.k_p2, _SURVEILLANCE.k_i2, k_p2_z=5.0),
}
"""The MAVLink vehicle's default outer gains (QP_TUNING 1-3, the parameters QP_VEL_P, MPC_XY_P,
MPC_Z_P, QP_POS_I; `autopilot.vehicle.controller_assembly`): for both controllers the paper's
surveillance gains of the EKF-LQR, with a vertical position gain of 5 1/s (issue 22: it holds
the paper's -6 N thrust loss within 0.85 m instead of 1.07 m; the vehicle's QP_TUNING 3, docs/
fault_tilt.md; QP_TUNING 1 flew MPC_Z_P = MPC_XY_P, 3.6 1/s: `gcs_tools.fault_delay.TUNING_1`).
The LMI loop's published gains (k_p1 18.7 1/s) do not fit the vehicle's LMI designs (cascade
unstable), and on the rotor-limited vehicle they hold a 20 deg kick or an 80 ms stall in hover
in a +-30 deg oscillation at the tilt limit (the velocity loop is too fast for the rotors'
torque: a large-signal limit cycle the linear check does not see)."""
