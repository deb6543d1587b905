"""The paper's actuator fault: additive deviations of the thrust and the three torques.

The type travels in FAULT messages (`quadwire.wire`) from the vehicle to the plant, and the
plant applies it (`sitl.plant.Plant.set_fault`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ActuatorFault:
    """Additive actuator fault from time t_on on (the paper's fault model).

    Attributes
    ----------
    t_on : float
        Switching time [s] (simulation time).
    d_thrust : float
        Deviation of the total thrust F_t [N].
    d_tau_phi, d_tau_theta, d_tau_psi : float
        Deviations of the torques of eq. (1) [N m].
    """

    t_on: float = math.inf
    d_thrust: float = 0.0
    d_tau_phi: float = 0.0
    d_tau_theta: float = 0.0
    d_tau_psi: float = 0.0

    def scaled(self, factor: float) -> ActuatorFault:
        """The same fault with every component multiplied by factor (Figure 9's sweep)."""
        return ActuatorFault(self.t_on, factor * self.d_thrust, factor * self.d_tau_phi,
                             factor * self.d_tau_theta, factor * self.d_tau_psi)

    def as_array(self) -> np.ndarray:
        return np.array([self.t_on, self.d_thrust, self.d_tau_phi, self.d_tau_theta, self.d_tau_psi])


NO_FAULT = ActuatorFault()
