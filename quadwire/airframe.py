"""Physical parameters of the quadrotor, Table 2 of the paper (from Voos, ICM 2009).

b and d do not include the lever arm l: l multiplies the torques separately, as in eq. (1).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np


@dataclass(frozen=True)
class QuadrotorParams:
    """Quadrotor model parameters (SI units).

    Attributes
    ----------
    l : float
        Lever arm length [m].
    J_R : float
        Rotor inertia [kg m^2].
    I_x, I_y, I_z : float
        Diagonal entries of the body inertia matrix [kg m^2].
    m : float
        Mass [kg].
    g : float
        Gravity [m/s^2].
    d : float
        Rotor drag factor [kg m^2] (yaw torque per squared rotor speed).
    b : float
        Rotor thrust factor [kg m] (thrust per squared rotor speed).
    """

    l: float = 0.2
    J_R: float = 3.36e-5
    I_x: float = 4.85e-3
    I_y: float = 4.85e-3
    I_z: float = 8.81e-3
    m: float = 0.5
    g: float = 9.81
    d: float = 1.12e-7
    b: float = 2.92e-6

    @property
    def I1(self) -> float:
        """(I_y - I_z) / I_x, the roll coupling coefficient of eq. (1)."""
        return (self.I_y - self.I_z) / self.I_x

    @property
    def I2(self) -> float:
        """(I_z - I_x) / I_y, the pitch coupling coefficient of eq. (1)."""
        return (self.I_z - self.I_x) / self.I_y

    @property
    def I3(self) -> float:
        """(I_x - I_y) / I_z, the yaw coupling coefficient of eq. (1); 0 for Table 2."""
        return (self.I_x - self.I_y) / self.I_z

    @property
    def hover_thrust(self) -> float:
        """Thrust that balances gravity, m g [N]."""
        return self.m * self.g

    @property
    def hover_rotor_speed(self) -> float:
        """Rotor speed at hover, sqrt(m g / (4 b)) [rad/s] (about 648 for Table 2)."""
        return math.sqrt(self.m * self.g / (4.0 * self.b))

    def as_array(self) -> np.ndarray:
        """Pack as float64 [l, J_R, I_x, I_y, I_z, m, g, d, b] for the compiled kernels."""
        import numpy as np  # here: `sitl up`'s launcher reads TABLE2 and imports no numpy (issue 23)

        return np.array([self.l, self.J_R, self.I_x, self.I_y, self.I_z,
                         self.m, self.g, self.d, self.b], dtype=np.float64)


TABLE2 = QuadrotorParams()
"""The paper's parameter set."""

PAPER_ANGLE_NOISE_VAR = math.pi / 9 * 1e-4
"""Variance of the Gaussian noise on each measured angle [rad^2] (the paper, scenario 1): the
plant's default sensor noise and the default the estimators are designed for."""
