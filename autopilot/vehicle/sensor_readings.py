"""The plant's raw sensors as the vehicle last received them, and what they say about health (pure).

The shell hands every SENSORS message's values (`quadwire.signals.RAW_SENSOR_FIELDS`, core
frame) to :meth:`SensorReadings.take`; telemetry (HIGHRES_IMU, GPS_RAW_INT, SCALED_PRESSURE),
SYS_STATUS's sensor bits and the flight log read them here. A sensor counts as healthy while
its valid bit is set and its newest sample is younger than its timeout (simulation time): a
sensor that went quiet reads unhealthy even if no message says so (PX4's sensor timeouts).
Without a plant that publishes sensors (`present` False) the vehicle keeps its synthetic
messages of the paper's measurement (angles, position and velocity).

A sensor whose new samples repeat the same values for STALE_S (the IMU: IMU_STALE_S) is stale (STUCK): unhealthy too,
as PX4's sensor voter flags a sensor whose value stops changing (DataValidator's
ERROR_FLAG_STALE_DATA; the sensors here all carry noise, so an exact repeat is a stuck sensor).
`lost_for` says how long a sensor has been unhealthy: the estimate validity of the vehicle
without an estimator (`autopilot.vehicle.estimate_validity.from_sensor_health`) reads it.
"""
from __future__ import annotations

import math

import numpy as np

from autopilot.mavlink.dialect import mavlink2 as M
from quadwire import signals as sig
from quadwire.signals import RAW_SENSOR_FIELDS

__all__ = ["SensorReadings", "SYS_STATUS_BITS", "TIMEOUT_S", "STALE_S", "IMU_STALE_S", "stale_after", "VALUE_FIELDS"]

SYS_STATUS_BITS = ((sig.VALID_GYRO, M.MAV_SYS_STATUS_SENSOR_3D_GYRO, sig.R_T_IMU),
                   (sig.VALID_ACCEL, M.MAV_SYS_STATUS_SENSOR_3D_ACCEL, sig.R_T_IMU),
                   (sig.VALID_MAG, M.MAV_SYS_STATUS_SENSOR_3D_MAG, sig.R_T_MAG),
                   (sig.VALID_BARO, M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE, sig.R_T_BARO),
                   (sig.VALID_GNSS, M.MAV_SYS_STATUS_SENSOR_GPS, sig.R_T_GNSS))
"""(valid bit, SYS_STATUS sensor bit, time field) of each raw sensor."""
TIMEOUT_S = {sig.R_T_IMU: 0.1, sig.R_T_MAG: 0.5, sig.R_T_BARO: 0.5, sig.R_T_GNSS: 1.0}
"""A sensor whose newest sample is older than this [s, simulation time] is unhealthy (GNSS:
latency included)."""
STALE_S = 1.0
"""New samples with the very same values this long [s]: the sensor is stale (stuck). PX4's
DataValidator counts 100 equal samples, 1 s at the 100 Hz the vehicle sees the mag."""
IMU_STALE_S = 0.5
"""The same for the gyro and the accelerometer [s]: PX4's IMU voter takes vehicle_imu at
IMU_INTEG_RATE (200 Hz by default), so its 100 equal samples last 0.5 s. A stale IMU stops the
navigation EKF (`autopilot.vehicle.navigation`), so it is found as early as PX4 finds it."""
AT_REST_FORCE = 0.2
"""At rest: the specific force within this fraction of g (free fall reads 0, an impact far more)."""
AT_REST_RATE = 0.3
"""At rest: the body rate below this [rad/s]."""
VALUE_FIELDS = {sig.VALID_GYRO: slice(sig.R_GYRO, sig.R_GYRO + 3),
                sig.VALID_ACCEL: slice(sig.R_ACCEL, sig.R_ACCEL + 3),
                sig.VALID_MAG: slice(sig.R_MAG, sig.R_MAG + 3),
                sig.VALID_BARO: slice(sig.R_PRESSURE, sig.R_PRESSURE + 1),
                sig.VALID_GNSS: slice(sig.R_GNSS_POS, sig.R_GNSS_POS + 6)}
"""The values of each sensor (valid bit -> slice of `RAW_SENSOR_FIELDS`) the stale check compares."""
_T_FIELD = {bit: t_field for bit, _status_bit, t_field in SYS_STATUS_BITS}


def stale_after(bit: int) -> float:
    """How long [s] sensor `bit` must repeat its values to be stale (IMU_STALE_S or STALE_S)."""
    return IMU_STALE_S if bit in (sig.VALID_GYRO, sig.VALID_ACCEL) else STALE_S


_COMPARED = tuple((bit, _T_FIELD[bit], values.start, values.stop, stale_after(bit))
                  for bit, values in VALUE_FIELDS.items())
"""Per sensor, in `VALUE_FIELDS` order: (valid bit, time field, values start, stop, stale_after
[s]), which `SensorReadings.take` walks at every message."""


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
    t_good : dict of int to float
        Per sensor (valid bit), the sample time [s] of its newest sample that was valid and
        changed (NaN: none yet).
    """

    def __init__(self):
        self.raw = np.full(len(RAW_SENSOR_FIELDS), math.nan)
        self.raw[sig.R_VALID] = 0.0
        self.k = -1
        self.received = 0
        self.t_good = {bit: math.nan for bit in VALUE_FIELDS}
        # What `stale` and `healthy` answer depends only on what `take` writes (raw, t_good) and
        # on t, and they are asked ~15 times a boundary: `take` works out once per message
        # which sensors are stale and, per sensor, the sample time health is judged on.
        self.stale_bits = 0
        """The valid bits of the sensors that are stale now (`stale`)."""
        self._t_healthy = {bit: None for bit in VALUE_FIELDS}   # t_sample while valid and not stale

    @property
    def present(self) -> bool:
        """The plant publishes raw sensors (a message came)."""
        return self.k >= 0

    def take(self, k: int, raw) -> None:
        """The values of the SENSORS message of step k (older messages than the newest are ignored)."""
        if k <= self.k:
            return
        new = raw.tolist() if isinstance(raw, np.ndarray) else [float(v) for v in raw]
        old = self.raw.tolist()
        valid = int(new[sig.R_VALID])
        t_good = self.t_good
        stale_bits = 0
        for bit, t_field, lo, hi, stale_after_s in _COMPARED:
            t_sample = new[t_field]
            # a new sample (NaN before the first: new) whose values changed (lists of floats
            # compare as np.array_equal: a NaN equals nothing)
            if valid & bit and t_sample != old[t_field] and new[lo:hi] != old[lo:hi]:
                t_good[bit] = t_sample
            t_g = t_good[bit]
            stale = t_g == t_g and t_sample - t_g >= stale_after_s
            if stale:
                stale_bits |= bit
            self._t_healthy[bit] = t_sample if valid & bit and t_sample == t_sample and not stale else None
        self.stale_bits = stale_bits
        self.raw[:] = raw
        self.k = k
        self.received += 1

    def current(self, bit: int, t_field: int, t: float) -> bool:
        """Sensor `bit` valid in the newest message and its sample at most TIMEOUT_S old at time t [s]."""
        if not int(self.raw[sig.R_VALID]) & bit:
            return False
        t_sample = self.raw[t_field]
        return t_sample == t_sample and t - t_sample <= TIMEOUT_S[t_field]

    def stale(self, bit: int) -> bool:
        """Sensor `bit` delivers new samples, but with the same values for `stale_after(bit)` (stuck)."""
        return bool(self.stale_bits & bit)

    def healthy(self, bit: int, t: float) -> bool:
        """Sensor `bit` current at time t [s] (`current`) and not stale."""
        t_sample = self._t_healthy[bit]
        return t_sample is not None and t - t_sample <= TIMEOUT_S[_T_FIELD[bit]]

    def lost_for(self, bit: int, t: float) -> float:
        """How long [s] sensor `bit` has been unhealthy at time t [s]: 0 while healthy, since
        its last good sample otherwise (inf: never had one)."""
        if self.healthy(bit, t):
            return 0.0
        t_good = self.t_good[bit]
        return t - t_good if t_good == t_good else math.inf

    def unhealthy_bits(self, t: float) -> int:
        """SYS_STATUS sensor bits of the raw sensors that are not current, or stale, at time t [s]."""
        out = 0
        for bit, status_bit, _t_field in SYS_STATUS_BITS:
            if not self.healthy(bit, t):
                out |= status_bit
        return out

    def at_rest(self, g: float) -> bool:
        """The newest IMU window says the vehicle lies at rest: the specific force within
        AT_REST_FORCE of g (not falling, not bounced) and the rate below AT_REST_RATE [rad/s];
        False without a valid IMU window."""
        r = self.raw
        if not (int(r[sig.R_VALID]) & sig.VALID_GYRO and int(r[sig.R_VALID]) & sig.VALID_ACCEL):
            return False
        dt_v, dt_a = r[sig.R_DT_VEL], r[sig.R_DT_ANG]
        if not (dt_v > 0.0 and dt_a > 0.0):
            return False
        f = math.sqrt(r[sig.R_DVEL] ** 2 + r[sig.R_DVEL + 1] ** 2 + r[sig.R_DVEL + 2] ** 2) / dt_v
        w = math.sqrt(r[sig.R_DANG] ** 2 + r[sig.R_DANG + 1] ** 2 + r[sig.R_DANG + 2] ** 2) / dt_a
        return abs(f - g) < AT_REST_FORCE * g and w < AT_REST_RATE

    def gnss_position(self) -> tuple[float, float, float]:
        """The newest GNSS position (core frame, ENU [m]; NaN before the first fix)."""
        return tuple(float(v) for v in self.raw[sig.R_GNSS_POS:sig.R_GNSS_POS + 3])

    def gnss_fix(self, t: float) -> bool:
        """The GNSS has a current fix at time t [s] (GPS_RAW_INT reports fix_type 0, NO_GPS, otherwise:
        nothing comes from the receiver, as PX4 has no sensor_gps then)."""
        return self.current(sig.VALID_GNSS, sig.R_T_GNSS, t)
