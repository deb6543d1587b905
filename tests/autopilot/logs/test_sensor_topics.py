"""The plant's raw sensors in the vehicle's ULog under PX4's topic and field names (one
process, `make_simulation`, a real log directory read back with pyulog)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from pyulog import ULog

from autopilot.logs.log_store import attach_flight_logs
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.parameters import ParameterRegistry
from gcs_tools.standalone import make_simulation
from sitl.sensors import isa_pressure


class NoEndpoint:
    tap = None


@pytest.fixture(scope="module")
def ulog(tmp_path_factory):
    """Armed on the ground at 0.5 s, GPS off from 1.5 s, 2.5 s logged."""
    root = tmp_path_factory.mktemp("logs")
    sim = make_simulation(ParameterRegistry(overrides={"SYS_FAILURE_EN": 1}), seed=2)
    sim.logger = attach_flight_logs(sim.vehicle, NoEndpoint(), root, 0.0)
    for b in range(300):
        if b == 50:
            msg = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            assert sim.handle(msg, 0.0)[0].result == M.MAV_RESULT_ACCEPTED
        if b == 150:
            msg = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_INJECT_FAILURE, 0, M.FAILURE_UNIT_SENSOR_GPS,
                                                 M.FAILURE_TYPE_OFF, 0, 0, 0, 0, 0)
            assert sim.handle(msg, 0.0)[0].result == M.MAV_RESULT_ACCEPTED
        sim.run_steps(10)
        sim.poll(0.0)
        sim.logger.observe(sim.t, sim.vehicle)
    sim.logger.close()
    assert sim.logger.files.wait()
    (ulg,) = sorted(root.rglob("*.ulg"))
    return ULog(str(ulg))


def _topic(u, name):
    (d,) = [d for d in u.data_list if d.name == name]
    return d.data


def test_sensor_combined_in_frd_with_px4_field_names(ulog):
    d = _topic(ulog, "sensor_combined")
    acc = np.stack([d[f"accelerometer_m_s2[{i}]"] for i in range(3)], axis=1)
    np.testing.assert_allclose(acc.mean(axis=0), [0.0, 0.0, -9.81], atol=0.25)  # at rest, FRD: -g down
    assert np.abs(d["gyro_rad[2]"]).max() < 0.02 and set(d["gyro_integral_dt"]) == {1000}
    assert set(np.diff(d["timestamp"])) == {10_000}  # the boundary rate, 100 Hz


def test_sensor_gps_at_8_hz_until_it_is_off(ulog):
    for name in ("sensor_gps", "vehicle_gps_position"):
        d = _topic(ulog, name)
        assert set(d["fix_type"]) == {3} and set(d["satellites_used"]) == {10}
        assert abs(d["latitude_deg"].mean() - 47.397742) * 111_200 < 0.2
        assert d["altitude_msl_m"].mean() == pytest.approx(488.0, abs=0.2)
        assert set(np.diff(d["timestamp_sample"])) == {125_000}
        assert d["timestamp_sample"].max() < 1_500_000  # none after GPS OFF (PX4: the module stops publishing)


def test_vehicle_air_data_and_magnetometer(ulog):
    air = _topic(ulog, "vehicle_air_data")
    assert air["baro_pressure_pa"].mean() == pytest.approx(isa_pressure(488.0), abs=2.0)
    assert air["baro_alt_meter"].mean() == pytest.approx(488.0, abs=0.5)
    assert air["rho"].mean() == pytest.approx(95598.8 / (287.05 * (284.978)), rel=1e-3)
    mag = _topic(ulog, "vehicle_magnetometer")
    # Level, nose East (core psi = 0): FRD forward = East, right = South, down = Down.
    np.testing.assert_allclose([mag[f"magnetometer_ga[{i}]"].mean() for i in range(3)], [0.015, -0.21, 0.43],
                               atol=1e-3)
    assert math.isfinite(air["baro_temp_celcius"][0])
