"""Rotor authority monitor: a fault the rotors cannot reject is reported, not flown silently (pure).

With rotor limits (omega_max finite) the wrench the flight controller commands passes through
eq. (4) with the rotor speeds saturated (`quadwire.mixing.rotor_speeds`) and back through
eq. (3). A vehicle whose command the rotors cannot realise for a while has lost control
authority: an actuator fault larger than the rotors' reserve (the paper's -10 N m pitch fault
asks more than three times the 2.9 N m the Table 2 rotors give at omega_max = 1000 rad/s), or a
manoeuvre beyond them. The monitor reports it (issue 22): STATUSTEXT CRITICAL once when the
command has stayed unrealisable for QP_SAT_TTRI, SYS_STATUS motor outputs unhealthy while it
lasts, a NOTICE when it ends. It does not act: the failure detector and the failsafes do.

Runs at the vehicle's poll (every 10 ms), on the last command, not in the 1 kHz path.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from autopilot import parameters as P
from autopilot.mavlink.dialect import mavlink2 as M
from quadwire.airframe import QuadrotorParams
from quadwire.mixing import rotor_speeds, wrench_from_rotor_speeds

__all__ = ["AuthorityMonitor", "unrealised_wrench"]

TORQUE_TOLERANCE = 0.1
"""Torque the rotors may fall short of the command by before it counts [N m] (noise peaks)."""
THRUST_TOLERANCE = 0.5
"""The same for the thrust [N]."""


def unrealised_wrench(command: np.ndarray, quad: QuadrotorParams, omega_max: float) -> np.ndarray:
    """|commanded - realised| of (F_t [N], tau_phi, tau_theta, tau_psi [N m]) with the rotor
    speeds saturated to [0, omega_max] (eqs. (4) and (3)); zeros for omega_max = inf."""
    if not omega_max < math.inf:
        return np.zeros(4)
    omega, wrench = np.zeros(4), np.zeros(4)
    rotor_speeds(float(command[0]), float(command[1]), float(command[2]), float(command[3]),
                 quad.b, quad.d, omega_max, omega)
    wrench_from_rotor_speeds(omega, quad.b, quad.d, wrench)
    return np.abs(np.asarray(command[:4], float) - wrench)


class AuthorityMonitor:
    """Whether the rotors have not realised the command for QP_SAT_TTRI [s] (simulation time).

    Attributes
    ----------
    saturated : bool
        The command has been unrealisable for the trigger time and still is.
    events : int
        How often it was reported.
    """

    def __init__(self, params, quad: QuadrotorParams):
        self.params = params
        self.quad = quad
        self.reset()

    def reset(self) -> None:
        self.saturated = False
        self.events = 0
        self.worst = np.zeros(4)
        self._since: float | None = None
        self._omega, self._wrench = np.zeros(4), np.zeros(4)   # the kernels' outputs, reused

    def _miss(self, command: np.ndarray, omega_max: float) -> list[float]:
        """`unrealised_wrench` as floats (the same arithmetic, no arrays made: this runs at
        every boundary)."""
        f, tp, tt, ts = np.asarray(command[:4], float).tolist()
        if not omega_max < math.inf:
            return [0.0, 0.0, 0.0, 0.0]
        quad, w = self.quad, self._wrench
        _realised(f, tp, tt, ts, quad.b, quad.d, omega_max, self._omega, w)
        w0, w1, w2, w3 = w.tolist()
        return [abs(f - w0), abs(tp - w1), abs(tt - w2), abs(ts - w3)]

    def update(self, t: float, command: np.ndarray, omega_max: float, flying: bool, text) -> None:
        """One check at simulation time t [s] of the last command; `text(severity, str)` sends
        a STATUSTEXT."""
        miss = self._miss(command, omega_max) if flying else [0.0, 0.0, 0.0, 0.0]
        short = (miss[0] > THRUST_TOLERANCE or miss[1] > TORQUE_TOLERANCE or miss[2] > TORQUE_TOLERANCE
                 or miss[3] > TORQUE_TOLERANCE)
        if not short:
            self._since = None
            if self.saturated:
                self.saturated = False
                text(M.MAV_SEVERITY_NOTICE, "Rotor authority regained")
            return
        if self._since is None:
            self._since = t
            self.worst[:] = 0.0
        np.maximum(self.worst, np.array(miss), out=self.worst)
        if not self.saturated and t - self._since >= self.params[P.QP_SAT_TTRI] - 1e-6:
            self.saturated = True
            self.events += 1
            axis = ("thrust", "roll", "pitch", "yaw")[int(np.argmax(self.worst / (THRUST_TOLERANCE, 0.1, 0.1, 0.1)))]
            unit = "N" if axis == "thrust" else "Nm"
            text(M.MAV_SEVERITY_CRITICAL, f"Fault beyond rotor authority: {axis} short "
                                          f"{self.worst[('thrust', 'roll', 'pitch', 'yaw').index(axis)]:.1f} {unit}")


@numba.njit(cache=True)
def _realised(thrust, tau_phi, tau_theta, tau_psi, b, d, omega_max, omega, wrench):
    """`rotor_speeds` into `omega`, then `wrench_from_rotor_speeds` into `wrench`: the same two
    kernels in one compiled call (the monitor's check at every boundary pays one dispatch)."""
    rotor_speeds(thrust, tau_phi, tau_theta, tau_psi, b, d, omega_max, omega)
    wrench_from_rotor_speeds(omega, b, d, wrench)
