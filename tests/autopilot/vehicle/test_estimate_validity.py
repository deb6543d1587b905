"""The estimate's validity from the raw sensors' health (no estimator): EKF2's dead-reckoning
timeout, the height fallback between baro and GNSS, the heading without the mag, and a stuck
sensor found stale (pure: `SensorReadings` fed by hand)."""
import math

import numpy as np
import pytest

from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.vehicle.estimate_validity import PERFECT, from_sensor_health
from autopilot.vehicle.sensor_readings import SensorReadings, stale_after
from quadwire import signals as sig
from quadwire.signals import RAW_SENSOR_FIELDS

ALL = sig.VALID_GYRO | sig.VALID_ACCEL | sig.VALID_MAG | sig.VALID_BARO | sig.VALID_GNSS
TOUT = 5.0
rng = np.random.default_rng(1)


def _feed(readings, t0, t1, valid=ALL, stuck=0, dt=0.01):
    """Messages every `dt` [s] from t0 to t1 with fresh noisy values (every sensor sampled at
    each message), `valid` bits set; the sensors in `stuck` repeat their values."""
    for t in np.arange(t0, t1, dt):
        raw = rng.normal(size=len(RAW_SENSOR_FIELDS))
        for bit, values in ((sig.VALID_GYRO, slice(sig.R_GYRO, sig.R_GYRO + 3)),
                            (sig.VALID_ACCEL, slice(sig.R_ACCEL, sig.R_ACCEL + 3)),
                            (sig.VALID_MAG, slice(sig.R_MAG, sig.R_MAG + 3)),
                            (sig.VALID_BARO, slice(sig.R_PRESSURE, sig.R_PRESSURE + 1)),
                            (sig.VALID_GNSS, slice(sig.R_GNSS_POS, sig.R_GNSS_POS + 6))):
            if stuck & bit and readings.present:
                raw[values] = readings.raw[values]
        for t_field, bit in ((sig.R_T_IMU, sig.VALID_GYRO), (sig.R_T_MAG, sig.VALID_MAG),
                             (sig.R_T_BARO, sig.VALID_BARO), (sig.R_T_GNSS, sig.VALID_GNSS)):
            raw[t_field] = t if valid & bit else readings.raw[t_field]
        raw[sig.R_VALID] = valid
        readings.take(int(round(t * 1000)), raw)
    return t1


def test_without_raw_sensors_the_estimate_is_perfect():
    assert from_sensor_health(SensorReadings(), 10.0, TOUT) is PERFECT


def test_gnss_off_invalidates_horizontal_after_the_dead_reckoning_timeout():
    r = SensorReadings()
    t = _feed(r, 0.0, 2.0)
    assert from_sensor_health(r, t, TOUT) == PERFECT
    t_off = t
    t = _feed(r, t, t + TOUT - 0.1, valid=ALL & ~sig.VALID_GNSS)
    v = from_sensor_health(r, t, TOUT)
    assert v.xy_valid and v.z_valid and v.rejected_sensors == M.MAV_SYS_STATUS_SENSOR_GPS
    t = _feed(r, t, t_off + TOUT + 0.1, valid=ALL & ~sig.VALID_GNSS)
    v = from_sensor_health(r, t, TOUT)
    assert not v.xy_valid and not v.v_xy_valid
    assert v.z_valid and v.v_z_valid and v.heading_valid   # baro height, mag heading
    t = _feed(r, t, t + 0.05)
    assert from_sensor_health(r, t, TOUT) == PERFECT      # back at the first fix


def test_height_falls_back_to_the_other_source_and_is_lost_with_both():
    r = SensorReadings()
    t = _feed(r, 0.0, 1.0)
    t = _feed(r, t, t + 10.0, valid=ALL & ~sig.VALID_BARO)
    v = from_sensor_health(r, t, TOUT)
    assert v.z_valid and v.xy_valid and v.rejected_sensors == M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    t_both = t
    t = _feed(r, t, t + TOUT - 0.1, valid=ALL & ~sig.VALID_BARO & ~sig.VALID_GNSS)
    assert from_sensor_health(r, t, TOUT).z_valid     # GNSS height dead-reckoned
    t = _feed(r, t, t_both + TOUT + 0.1, valid=ALL & ~sig.VALID_BARO & ~sig.VALID_GNSS)
    v = from_sensor_health(r, t, TOUT)
    assert not v.z_valid and not v.v_z_valid and not v.xy_valid


def test_heading_needs_the_mag_or_the_gnss():
    r = SensorReadings()
    t = _feed(r, 0.0, 1.0)
    t = _feed(r, t, t + 10.0, valid=ALL & ~sig.VALID_MAG)
    assert from_sensor_health(r, t, TOUT).heading_valid
    t = _feed(r, t, t + TOUT + 0.2, valid=ALL & ~sig.VALID_MAG & ~sig.VALID_GNSS)
    assert not from_sensor_health(r, t, TOUT).heading_valid


@pytest.mark.parametrize("bit, status_bit", [(sig.VALID_BARO, M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE),
                                             (sig.VALID_GNSS, M.MAV_SYS_STATUS_SENSOR_GPS),
                                             (sig.VALID_GYRO, M.MAV_SYS_STATUS_SENSOR_3D_GYRO)])
def test_a_stuck_sensor_is_stale_after_stale_s(bit, status_bit):
    r = SensorReadings()
    t = _feed(r, 0.0, 1.0)
    t_stuck = t
    stale_s = stale_after(bit)     # PX4's 100 equal samples: 1 s of the mag, 0.5 s of the IMU
    assert stale_s == (0.5 if bit == sig.VALID_GYRO else 1.0)
    t = _feed(r, t, t + stale_s - 0.05, stuck=bit)
    assert not r.stale(bit) and r.unhealthy_bits(t) == 0
    t = _feed(r, t, t_stuck + stale_s + 0.05, stuck=bit)
    assert r.stale(bit) and r.unhealthy_bits(t) == status_bit
    assert r.lost_for(bit, t) == pytest.approx(t - t_stuck + 0.01, abs=0.02)
    t = _feed(r, t, t + 0.02)
    assert not r.stale(bit) and r.lost_for(bit, t) == 0.0


def test_a_sensor_never_seen_is_lost_forever():
    r = SensorReadings()
    _feed(r, 0.0, 1.0, valid=ALL & ~sig.VALID_GNSS)
    assert r.lost_for(sig.VALID_GNSS, 1.0) == math.inf
    assert not from_sensor_health(r, 1.0, TOUT).xy_valid
