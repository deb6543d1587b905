"""Rotor authority monitor: a fault the rotors cannot reject is reported, not flown silently (pure).

With rotor limits (omega_max finite) the wrench the flight controller commands passes through
eq. (4) with the rotor speeds saturated (`quadwire.mixing.rotor_speeds`) and back through
eq. (3). A vehicle whose command the rotors cannot realise for a while has lost control
authority: an actuator fault larger than the rotors' reserve (the paper's -10 N m pitch fault
asks more than three times the 2.9 N m the Table 2 rotors give at omega_max = 1000 rad/s), or a
manoeuvre beyond them. Only the first is a fault: the command u = M x_d - K x^ - d^ of control
law (7) carries the fault estimate d^, and the monitor reports a fault beyond rotor authority
(issue 22) when the command has stayed unrealisable for QP_SAT_TTRI and its fault part,
FAULT_SHARE^-1 d^ at the commanded thrust, is unrealisable too (the fault takes more than half
the reserve: the estimators lag a fault, so the whole reserve would be seen late). Then
STATUSTEXT CRITICAL once, SYS_STATUS motor outputs unhealthy while it lasts, a NOTICE when it
ends. A saturation with the fault part within the reserve (QP_TUNING 3 flying back at the tilt
limit in 10 m/s of wind: up to 23 N m short for up to 0.28 s, |d^| <= 0.64 N m, docs/fault_tilt.md
sec. 6) is plain saturation: counted, no STATUSTEXT (PX4 sends none for it either). It does not
act: the failure detector and the failsafes do.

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
FAULT_SHARE = 0.5
"""Share of the rotors' reserve the fault estimate may take before a saturation counts as a fault
beyond rotor authority: its fault part is checked at 1 / FAULT_SHARE times d^. Measured
(docs/fault_tilt.md sec. 6): TUNING_3's wind hovers saturate with the fault part needing 4.2 times
d^ or more to be unrealisable (margin 2.1); the -4 N m pitch fault is reported 0.07-0.08 s after
its onset on QP_TUNING 3, 0.13-0.16 s on QP_TUNING 1 (with the whole reserve, 1.0: ~0.1-0.3 s, the
tilt then 18-158 deg); the paper's full fault at the boundary the command alone gives."""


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
        self.saturation_events = 0
        """Saturations that lasted QP_SAT_TTRI with the fault part within the reserve (no report)."""
        self._counted = False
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

    def _fault_beyond(self, thrust: float, fault_estimate, omega_max: float) -> bool:
        """Whether the fault part of the command, -d^ / FAULT_SHARE at the commanded thrust, is
        unrealisable on a torque axis (`fault_estimate()` gives d^ [N m], 3)."""
        d = np.asarray(fault_estimate(), float)[:3].tolist()
        s = -1.0 / FAULT_SHARE
        miss = self._miss((thrust, s * d[0], s * d[1], s * d[2]), omega_max)
        return miss[1] > TORQUE_TOLERANCE or miss[2] > TORQUE_TOLERANCE or miss[3] > TORQUE_TOLERANCE

    def update(self, t: float, command: np.ndarray, omega_max: float, flying: bool, text,
               fault_estimate=None) -> None:
        """One check at simulation time t [s] of the last command; `text(severity, str)` sends
        a STATUSTEXT; `fault_estimate()` returns the inner loop's fault estimate d^ [N m] (called
        only once the command has been short for QP_SAT_TTRI; None: no fault estimated)."""
        miss = self._miss(command, omega_max) if flying else [0.0, 0.0, 0.0, 0.0]
        short = (miss[0] > THRUST_TOLERANCE or miss[1] > TORQUE_TOLERANCE or miss[2] > TORQUE_TOLERANCE
                 or miss[3] > TORQUE_TOLERANCE)
        if not short:
            self._since = None
            self._counted = False
            if self.saturated:
                self.saturated = False
                text(M.MAV_SEVERITY_NOTICE, "Rotor authority regained")
            return
        if self._since is None:
            self._since = t
            self.worst[:] = 0.0
        np.maximum(self.worst, np.array(miss), out=self.worst)
        if self.saturated or t - self._since < self.params[P.QP_SAT_TTRI] - 1e-6:
            return
        if fault_estimate is None or not self._fault_beyond(float(command[0]), fault_estimate, omega_max):
            if not self._counted:
                self._counted = True
                self.saturation_events += 1
            return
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
