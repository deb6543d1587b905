"""Failure detector: an attitude failure is roll or pitch past a limit for a while (pure).

As PX4's failure detector (src/modules/commander/failure_detector): roll beyond FD_FAIL_R for
FD_FAIL_R_TTRI, or pitch beyond FD_FAIL_P for FD_FAIL_P_TTRI, counts as an attitude failure;
the commander then reports it (STATUSTEXT, HEARTBEAT EMERGENCY) and acts (QP_FD_ACT: flight
termination by default, the motors off). One deviation: PX4 times roll and pitch separately;
here the timer runs while either is beyond its limit (started by the first, with that axis's
trigger time), because a tumbling vehicle alternates between the two (roll at 180 deg, then
pitch at 88 deg with roll near 0, ...) and escapes two separate timers (seen with a motor off).
The angles are the canonical ZYX Euler angles of the
attitude (roll in (-pi, pi], pitch in [-pi/2, pi/2]), not the plant's integrated Euler angles,
which after a flip run past +-pi (7.74 rad was seen).

Frames: the core's angles (phi, theta, psi) in; roll and pitch magnitudes compared, so the
FLU/FRD sign conventions do not matter.
"""
from __future__ import annotations

import math

from autopilot import parameters as P

__all__ = ["FailureDetector", "canonical_euler"]


def canonical_euler(phi: float, theta: float, psi: float) -> tuple[float, float, float]:
    """ZYX Euler angles of the same attitude with phi, psi in (-pi, pi], theta in [-pi/2, pi/2] [rad].

    From the rotation matrix R = Rz(psi) Ry(theta) Rx(phi): theta = asin(-R20),
    phi = atan2(R21, R22), psi = atan2(R10, R00).
    """
    c_t = math.cos(theta)
    r20 = -math.sin(theta)
    r21, r22 = math.sin(phi) * c_t, math.cos(phi) * c_t
    r10, r00 = c_t * math.sin(psi), c_t * math.cos(psi)
    return math.atan2(r21, r22), math.asin(max(-1.0, min(1.0, -r20))), math.atan2(r10, r00)


class FailureDetector:
    """Roll/pitch limit exceeded for the trigger time, in simulation time.

    Parameters
    ----------
    params : ParameterRegistry
        FD_FAIL_R, FD_FAIL_P [deg], FD_FAIL_R_TTRI, FD_FAIL_P_TTRI [s].

    Attributes
    ----------
    triggered : bool
        An attitude failure was detected (until `reset`).
    t_triggered : float or None
        When [s].
    reason : str
        "roll" or "pitch" and the angle, for STATUSTEXT.
    """

    def __init__(self, params):
        self.params = params
        self.reset()

    def reset(self) -> None:
        self.triggered = False
        self.t_triggered: float | None = None
        self.reason = ""
        self._since: float | None = None
        self._ttri = 0.0

    def update(self, t: float, phi: float, theta: float, psi: float) -> bool:
        """One check at simulation time t [s] with the core's angles [rad]; True when the
        failure is detected by this call (once)."""
        if self.triggered:
            return False
        roll, pitch, _ = canonical_euler(phi, theta, psi)
        p = self.params
        beyond_r = abs(roll) > math.radians(p[P.FD_FAIL_R])
        beyond_p = abs(pitch) > math.radians(p[P.FD_FAIL_P])
        if not (beyond_r or beyond_p):
            self._since = None
            return False
        if self._since is None:
            self._since = t
            self._ttri = p[P.FD_FAIL_R_TTRI] if beyond_r else p[P.FD_FAIL_P_TTRI]
        if t - self._since < self._ttri - 1e-6:   # float32 parameters
            return False
        self.triggered = True
        self.t_triggered = t
        name, angle = ("roll", roll) if beyond_r else ("pitch", pitch)
        self.reason = f"{name} {math.degrees(angle):.0f} deg"
        return True
