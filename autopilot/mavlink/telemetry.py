"""Telemetry rates in simulation time (MAV_CMD_SET_MESSAGE_INTERVAL, MAV_CMD_GET_MESSAGE_INTERVAL).

A stream is due when its interval of simulation time has passed, so at a speed factor of 10
the ground station sees ten times the wall-clock rate, and a paused simulation sends nothing
(like a stalled autopilot, which stops heartbeating).
"""
from __future__ import annotations

import math

from autopilot.mavlink.dialect import mavlink2 as M

__all__ = ["DEFAULT_RATES_HZ", "TelemetryScheduler"]

DEFAULT_RATES_HZ = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.2,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 4.0,
}
"""Default stream rates [Hz of simulation time]; every id here can also be requested once
with MAV_CMD_REQUEST_MESSAGE."""


class TelemetryScheduler:
    """Which streams are due at a simulation time."""

    def __init__(self, rates_hz: dict | None = None):
        self.default_interval = {mid: 1.0 / r for mid, r in (rates_hz or DEFAULT_RATES_HZ).items()}
        self.interval = dict(self.default_interval)
        self._next = {mid: 0.0 for mid in self.interval}

    def known(self, msg_id: int) -> bool:
        return msg_id in self.default_interval

    def set_interval(self, msg_id: int, interval_us: float, t_sim: float) -> bool:
        """SET_MESSAGE_INTERVAL semantics: -1 disables, 0 restores the default, > 0 sets [us].

        Returns False for a message this vehicle does not stream (the caller NACKs it).
        """
        if msg_id not in self.default_interval or not math.isfinite(interval_us):
            return False
        if interval_us == -1:
            self.interval[msg_id] = math.inf
        elif interval_us == 0:
            self.interval[msg_id] = self.default_interval[msg_id]
        elif interval_us > 0:
            self.interval[msg_id] = interval_us * 1e-6
        else:
            return False
        self._next[msg_id] = t_sim
        return True

    def interval_us(self, msg_id: int) -> int:
        """GET_MESSAGE_INTERVAL: the interval [us], -1 disabled, 0 not available."""
        if msg_id not in self.interval:
            return 0
        iv = self.interval[msg_id]
        return -1 if math.isinf(iv) else int(round(iv * 1e6))

    def due(self, t_sim: float) -> list[int]:
        """Ids of the streams due at t_sim [s]; each is rescheduled one interval on (or from
        t_sim if it fell behind by more than an interval, so no bursts after a pause)."""
        out = []
        for mid, t_next in self._next.items():
            if t_sim >= t_next:
                iv = self.interval[mid]
                if math.isinf(iv):
                    self._next[mid] = math.inf
                    continue
                out.append(mid)
                t_next += iv
                self._next[mid] = t_next if t_next > t_sim else t_sim + iv
        return out
