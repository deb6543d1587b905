"""The plant's raw sensors as the vehicle last received them, and what they say about health (pure).

The shell hands every SENSORS message's values (`quadwire.signals.RAW_SENSOR_FIELDS`, core
frame) to :meth:`SensorReadings.take`; telemetry (HIGHRES_IMU, GPS_RAW_INT, SCALED_PRESSURE),
SYS_STATUS's sensor bits and the flight log read them here. A sensor counts as healthy while
its valid bit is set and its newest sample is younger than its timeout (simulation time): a
sensor that went quiet reads unhealthy even if no message says so (PX4's sensor timeouts).
Without a plant that publishes sensors (`present` False) the vehicle keeps its synthetic
messages of the paper's measurement (angles, position and velocity).
"""
from __future__ import annotations

import math

import numpy as np

from autopilot.mavlink.dialect import mavlink2 as M
from quadwire import signals as sig
from quadwire.signals import RAW_SENSOR_FIELDS

__all__ = ["SensorReadings", "SYS_STATUS_BITS", "TIMEOUT_S"]

SYS_STATUS_BITS = ((sig.VALID_GYRO, M.MAV_SYS_STATUS_SENSOR_3D_GYRO, sig.R_T_IMU),
                   (sig.VALID_ACCEL, M.MAV_SYS_STATUS_SENSOR_3D_ACCEL, sig.R_T_IMU),
                   (sig.VALID_MAG, M.MAV_SYS_STATUS_SENSOR_3D_MAG, sig.R_T_MAG),
                   (sig.VALID_BARO, M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE, sig.R_T_BARO),
                   (sig.VALID_GNSS, M.MAV_SYS_STATUS_SENSOR_GPS, sig.R_T_GNSS))
"""(valid bit, SYS_STATUS sensor bit, time field) of each raw sensor."""
TIMEOUT_S = {sig.R_T_IMU: 0.1, sig.R_T_MAG: 0.5, sig.R_T_BARO: 0.5, sig.R_T_GNSS: 1.0}
"""A sensor whose newest sample is older than this [s, simulation time] is unhealthy (GNSS:
latency included)."""


class SensorReadings:
    """The newest raw sensors (core frame) and their health.

    Attributes
    ----------
    raw : ndarray (len(RAW_SENSOR_FIELDS),)
        The newest values (NaN before the first message).
    k : int
        Step of the newest message (-1: none yet).
    received : int
        Messages taken.
    """

    def __init__(self):
        self.raw = np.full(len(RAW_SENSOR_FIELDS), math.nan)
        self.raw[sig.R_VALID] = 0.0
        self.k = -1
        self.received = 0

    @property
    def present(self) -> bool:
        """The plant publishes raw sensors (a message came)."""
        return self.k >= 0

    def take(self, k: int, raw) -> None:
        """The values of the SENSORS message of step k (older messages than the newest are ignored)."""
        if k <= self.k:
            return
        self.raw[:] = raw
        self.k = k
        self.received += 1

    def current(self, bit: int, t_field: int, t: float) -> bool:
        """Sensor `bit` valid in the newest message and its sample at most TIMEOUT_S old at time t [s]."""
        if not int(self.raw[sig.R_VALID]) & bit:
            return False
        t_sample = self.raw[t_field]
        return t_sample == t_sample and t - t_sample <= TIMEOUT_S[t_field]

    def unhealthy_bits(self, t: float) -> int:
        """SYS_STATUS sensor bits of the raw sensors that are not current at time t [s]."""
        out = 0
        for bit, status_bit, t_field in SYS_STATUS_BITS:
            if not self.current(bit, t_field, t):
                out |= status_bit
        return out

    def gnss_fix(self, t: float) -> bool:
        """The GNSS has a current fix at time t [s] (GPS_RAW_INT reports fix_type 0, NO_GPS, otherwise:
        nothing comes from the receiver, as PX4 has no sensor_gps then)."""
        return self.current(sig.VALID_GNSS, sig.R_T_GNSS, t)
