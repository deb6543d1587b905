"""The plant's true state as the shell gives it, and HIL_STATE_QUATERNION built from it.

PX4 SITL streams the simulator's ground truth as HIL_STATE_QUATERNION (115) on request
(MAVSDK's ``set_rate_ground_truth``; PX4's MAVSDK tests measure every flight against it). The
vehicle does not fly on it: the shell (the in-process simulation, or the split autopilot from
the plant's ``sitl/truth`` rows) hands the latest true state to `GroundTruth.observe`, and the
message describes the plant at that state's own time (``time_usec``), so a test can compare it
with the plant exactly.

Fields: attitude quaternion (NED <- FRD), body rates FRD [rad/s], WGS-84 position [deg x 1e7,
mm AMSL], NED velocity [cm/s], air speeds = ground speed [cm/s] (no wind model), and the
specific force in the body [mG]: the velocity's change between the last two states given
(their time apart, at most `ACCEL_MAX_DT_S`) less gravity, rotated into FRD.
"""
from __future__ import annotations

import math

import numpy as np

from autopilot import frames
from autopilot.mavlink.dialect import mavlink2 as M
from quadwire.signals import X_PHI, X_PHI_DOT, X_PSI, X_PSI_DOT, X_THETA, X_THETA_DOT, X_VX, X_VY, X_VZ, X_X, X_Y, X_Z

__all__ = ["GroundTruth", "ACCEL_MAX_DT_S", "G_MG"]

ACCEL_MAX_DT_S = 0.2
"""Two states further apart than this [s] give no acceleration (zero: a gap, a pause)."""

G_MG = 9.80665 / 1000.0
"""One mG [m/s^2]."""


def _int16(value: float) -> int:
    return max(-32768, min(32767, int(round(value))))


class GroundTruth:
    """The latest true state of the plant (core frame) and the message that reports it.

    Parameters
    ----------
    status : VehicleStatus
        Its ``origin`` (`frames.GeodeticOrigin`) maps the local position to WGS-84.
    g : float
        Gravity [m/s^2] (the plant's).
    """

    def __init__(self, status, g: float = 9.81):
        self.status = status
        self.g = g
        self.t: float | None = None
        """Simulation time of the state [s] (None: no truth given yet)."""
        self.state: tuple = ()
        self.accel_enu = (0.0, 0.0, 0.0)

    def observe(self, t: float, state) -> None:
        """The plant's state (`quadwire.signals.STATE_FIELDS`) at simulation time t [s]."""
        s = tuple((state[:12] if type(state) is np.ndarray and state.dtype == np.float64
                   else np.asarray(state[:12], float)).tolist())   # every boundary: one conversion, no loop
        if self.t is not None and 0.0 < t - self.t <= ACCEL_MAX_DT_S:
            dt, last = t - self.t, self.state
            self.accel_enu = ((s[X_VX] - last[X_VX]) / dt, (s[X_VY] - last[X_VY]) / dt, (s[X_VZ] - last[X_VZ]) / dt)
        elif self.t is None or t != self.t:
            self.accel_enu = (0.0, 0.0, 0.0)
        self.t = float(t)
        self.state = s

    def message(self):
        """HIL_STATE_QUATERNION of the latest state, or None before the first."""
        if self.t is None:
            return None
        s = self.state
        phi, theta, psi = s[X_PHI], s[X_THETA], s[X_PSI]
        q = frames.quaternion_from_euler(*frames.euler_core_to_frd(phi, theta, psi))
        rates = frames.body_rates_frd(phi, theta, s[X_PHI_DOT], s[X_THETA_DOT], s[X_PSI_DOT])
        lat, lon, alt = self.status.origin.to_global(s[X_X], s[X_Y], s[X_Z])
        vn, ve, vd = frames.enu_to_ned(s[X_VX], s[X_VY], s[X_VZ])
        ax, ay, az = self.accel_enu
        f_ned = frames.enu_to_ned(ax, ay, az + self.g)   # specific force: a - g, g = (0, 0, -g) ENU
        f_frd = frames.rotate_ned_to_frd(q, f_ned)
        speed = min(int(round(100 * math.hypot(vn, ve))), 65535)
        return M.MAVLink_hil_state_quaternion_message(
            int(round(self.t * 1e6)), list(q), *rates, int(round(lat * 1e7)), int(round(lon * 1e7)),
            int(round(alt * 1000)), _int16(100 * vn), _int16(100 * ve), _int16(100 * vd), speed, speed,
            *(_int16(f / G_MG) for f in f_frd))

