"""Home when the GNSS has no fix at boot: set once the GNSS is usable, with the heading then (pure).

PX4's commander (HomePosition) sets home automatically, on the ground, from the first of: the
local position estimate, the global one, or the GNSS receiver's own samples once they are usable
(vehicle_gnss.usable: the checks of GNSS_CHECK passed for GNSS_REQ_TIME), whichever it has; the
orientation is the vehicle's attitude then. So a vehicle that boots without a fix has no home
(no HOME_POSITION) until its GNSS is usable, and home is then set where the receiver says, with
the heading the vehicle has then, even while the estimator does not fuse the GNSS (EKF2_SENS_EN
bit 0 cleared) and the local position stays invalid: PX4's test_multicopter_home.py
(test_home_yaw_captured_when_local_position_invalid) checks that yaw.

quadpilot's vehicle keeps its boot home (the local origin, 0, 0, 0) when the plant's GNSS starts
with a usable fix, as before (what every flight so far was flown with); only a plant that starts
without one (`sitl up --gps-used 0`, ``--param SIM_GPS_USED=0``) starts with home unknown
(`HomePosition.unknown_at_boot`). Arming and MAV_CMD_DO_SET_HOME set home whenever they come.

The GNSS checks here are the estimator's own quality checks (a 3D fix, at least EKF2_REQ_NSATS
satellites, eph at most EKF2_REQ_EPH: PX4's GNSS_REQ_NSATS and GNSS_REQ_EPH defaults are the
same, 6 and 3 m) held without a break for GNSS_REQ_TIME [s, simulation time] (PX4's parameter, 10 s;
EKF2_REQ_GPS_H before PX4 moved its GNSS checks to the sensors module). Frames: the core's (ENU [m]).
"""
from __future__ import annotations

import math

from autopilot import parameters as P
from quadwire import signals as sig

__all__ = ["HomePosition"]


class HomePosition:
    """Whether home is known, and home from the GNSS once usable (`update`, every boundary).

    Parameters
    ----------
    params : ParameterRegistry
    status : VehicleStatus
        Its `home` and `home_valid` are written; its `sensors` read.

    Attributes
    ----------
    usable_since : float or None
        Simulation time [s] since which the GNSS has passed its checks without a break (None: it
        does not pass them now).
    """

    def __init__(self, params, status):
        self.params = params
        self.status = status
        self.usable_since: float | None = None

    def unknown_at_boot(self) -> None:
        """The plant's GNSS starts without a usable fix: no home until it is usable (or the
        vehicle arms, or DO_SET_HOME sets one)."""
        if not self.status.armed:
            self.status.home_valid = False

    def gnss_passes(self) -> bool:
        """The newest GNSS sample passes the checks: valid, a 3D fix, at least EKF2_REQ_NSATS
        satellites, eph at most EKF2_REQ_EPH [m]."""
        raw = self.status.sensors.raw
        if not int(raw[sig.R_VALID]) & sig.VALID_GNSS:
            return False
        return (raw[sig.R_FIX_TYPE] >= 3.0 and raw[sig.R_SATELLITES] >= self.params[P.EKF2_REQ_NSATS]
                and raw[sig.R_EPH] <= self.params[P.EKF2_REQ_EPH])

    def update(self, t: float) -> bool:
        """At simulation time t [s]: while home is unknown and the vehicle on the ground, set it
        at the GNSS position once the GNSS has passed its checks for GNSS_REQ_TIME. Returns
        True when home was set now (the caller sends HOME_POSITION, whose heading is the
        vehicle's at this boundary: `messages.FlightRecord`)."""
        st = self.status
        if st.home_valid or not st.sensors.present:
            self.usable_since = None
            return False
        if not self.gnss_passes():
            self.usable_since = None
            return False
        if self.usable_since is None:
            self.usable_since = t
        if t - self.usable_since < self.params[P.GNSS_REQ_TIME] or st.flying:
            return False
        x, y, z = st.sensors.gnss_position()
        if not all(math.isfinite(c) for c in (x, y, z)):
            return False
        st.home = (x, y, max(z, 0.0))
        st.home_valid = True
        return True
