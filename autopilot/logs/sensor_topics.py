"""The plant's raw sensors in the ULog, as PX4 names them (msg/SensorCombined.msg,
SensorGps.msg, VehicleAirData.msg, VehicleMagnetometer.msg): PX4's field names, units and
frames (FRD body, NED world, geodetic), converted from the core frame in `autopilot.frames`.

`SensorLog.write` is called at each step boundary with the newest raw sensors
(`autopilot.vehicle.sensor_readings.SensorReadings`): sensor_combined every call (the boundary
rate, 100 Hz), each of the others when its sensor delivered a new sample (GNSS 8 Hz, baro and
mag at most the boundary rate). sensor_gps and vehicle_gps_position carry the same rows (PX4
logs the receiver's and the blended one; there is one receiver).
"""
from __future__ import annotations

import math

from autopilot import frames
from quadwire import signals as sig

__all__ = ["SENSOR_TOPICS", "SensorLog"]


_GPS_FIELDS = ("uint64_t timestamp_sample", "double latitude_deg", "double longitude_deg", "double altitude_msl_m",
               "double altitude_ellipsoid_m", "float eph", "float epv", "float vel_m_s", "float vel_n_m_s",
               "float vel_e_m_s", "float vel_d_m_s", "float cog_rad", "bool vel_ned_valid", "uint8_t fix_type",
               "uint8_t satellites_used")

SENSOR_TOPICS = {
    "sensor_combined": ("float[3] gyro_rad", "uint32_t gyro_integral_dt", "int32_t accelerometer_timestamp_relative",
                        "float[3] accelerometer_m_s2", "uint32_t accelerometer_integral_dt"),
    "sensor_gps": _GPS_FIELDS,
    "vehicle_gps_position": _GPS_FIELDS,
    "vehicle_air_data": ("uint64_t timestamp_sample", "float baro_alt_meter", "float baro_temp_celcius",
                         "float baro_pressure_pa", "float rho"),
    "vehicle_magnetometer": ("uint64_t timestamp_sample", "float[3] magnetometer_ga"),
}
"""The raw-sensor topics: name -> fields after ``uint64_t timestamp`` (PX4's names, FRD / NED,
SI units; gyro [rad/s], accel [m/s^2], mag [gauss], pressure [Pa], temperature [deg C])."""

_R_AIR = 287.05
"""Specific gas constant of dry air [J/(kg K)] (rho = p / (R T), as PX4's VehicleAirData)."""


def _us(t_s: float) -> int:
    return int(round(t_s * 1e6))


class SensorLog:
    """Writes the raw-sensor topics of one log.

    Parameters
    ----------
    writer : autopilot.logs.ulog.ULogWriter
    ids : mapping of str to int
        Message ids of the SENSOR_TOPICS (subscribed).
    origin : frames.GeodeticOrigin or None
        The local origin (None: sensor_gps not written: no geodetic position to give).
    imu_dt_us : int
        The IMU sample period [us] (integral_dt).
    """

    def __init__(self, writer, ids, origin, imu_dt_us: int = 1000):
        self.writer = writer
        self.ids = ids
        self.origin = origin
        self.imu_dt_us = imu_dt_us
        self._last = {sig.R_T_GNSS: math.nan, sig.R_T_BARO: math.nan, sig.R_T_MAG: math.nan}

    def _new(self, raw, t_field: int) -> bool:
        t = float(raw[t_field])
        if t != t or t == self._last[t_field]:
            return False
        self._last[t_field] = t
        return True

    def write(self, t_s: float, raw) -> None:
        """Rows of the raw sensors `raw` (RAW_SENSOR_FIELDS) at boundary time t_s [s]."""
        w, ids = self.writer, self.ids
        valid = int(raw[sig.R_VALID])
        t_imu = float(raw[sig.R_T_IMU])
        if t_imu == t_imu:
            gyro = frames.flu_to_frd(*_triple(raw, sig.R_GYRO))
            acc = frames.flu_to_frd(*_triple(raw, sig.R_ACCEL))
            w.write(ids["sensor_combined"], _us(t_imu), *gyro, self.imu_dt_us, 0, *acc, self.imu_dt_us)
        if self._new(raw, sig.R_T_GNSS) and self.origin is not None:
            self._gps(raw, _us(t_s), bool(valid & sig.VALID_GNSS))
        if self._new(raw, sig.R_T_BARO) and valid & sig.VALID_BARO:
            p, temp = float(raw[sig.R_PRESSURE]), float(raw[sig.R_TEMPERATURE])
            alt = (1.0 - (p / 101325.0) ** (1.0 / 5.25588)) / 2.25577e-5 if p > 0 else math.nan
            w.write(ids["vehicle_air_data"], _us(t_s), _us(float(raw[sig.R_T_BARO])), alt, temp, p,
                    p / (_R_AIR * (temp + 273.15)))
        if self._new(raw, sig.R_T_MAG) and valid & sig.VALID_MAG:
            mag = frames.flu_to_frd(*_triple(raw, sig.R_MAG))
            w.write(ids["vehicle_magnetometer"], _us(t_s), _us(float(raw[sig.R_T_MAG])), *mag)

    def _gps(self, raw, t_us: int, fix: bool) -> None:
        x, y, z = _triple(raw, sig.R_GNSS_POS)
        lat, lon, alt = self.origin.to_global(x, y, z)
        vn, ve, vd = frames.enu_to_ned(*_triple(raw, sig.R_GNSS_VEL))
        row = (_us(float(raw[sig.R_T_GNSS])), lat, lon, alt, alt, float(raw[sig.R_EPH]), float(raw[sig.R_EPV]),
               math.hypot(vn, ve), vn, ve, vd, math.atan2(ve, vn), fix, int(raw[sig.R_FIX_TYPE]) if fix else 0,
               int(raw[sig.R_SATELLITES]) if fix else 0)
        for name in ("sensor_gps", "vehicle_gps_position"):
            self.writer.write(self.ids[name], t_us, *row)


def _triple(raw, at: int) -> tuple[float, float, float]:
    """raw[at:at+3] as three floats (a vector of the raw sensors)."""
    return float(raw[at]), float(raw[at + 1]), float(raw[at + 2])
