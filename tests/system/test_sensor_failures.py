"""Sensor failures over real MAVLink against a real `sitl up` (plant and autopilot over Zenoh):
the plant's raw sensors reach a pymavlink GCS, and MAV_CMD_INJECT_FAILURE crosses the wire as a
SENSOR_FAULT to the plant's sensor model, so the GCS sees it in GPS_RAW_INT and SYS_STATUS."""
from __future__ import annotations

import pytest
from sitl_process import GroundStation, M, free_port
from test_sitl_vehicle import START_TIMEOUT, sitl_up
from test_split import spawn  # noqa: F401  (the fixture: launched processes, always killed)

from sitl.sensors import isa_pressure

GPS = M.MAV_SYS_STATUS_SENSOR_GPS


def _sim_s(m) -> float:
    return m.time_usec * 1e-6 if hasattr(m, "time_usec") else m.time_boot_ms * 1e-3


def test_gps_off_over_mavlink_gives_no_fix_in_gps_raw_int(spawn):
    gcs_port, api_port = free_port(), free_port()
    gcs = GroundStation(gcs_port)
    up = spawn(sitl_up(gcs_port, api_port, "--param", "SYS_FAILURE_EN=1", speed="2"))
    try:
        gcs.connect(START_TIMEOUT)
        gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_SCALED_PRESSURE, 1e5)
        fix = gcs.recv("GPS_RAW_INT", lambda m: m.fix_type == M.GPS_FIX_TYPE_3D_FIX, 20)
        assert (fix.satellites_visible, fix.eph, fix.epv) == (10, 90, 178)  # the plant's GNSS
        baro = gcs.recv("SCALED_PRESSURE", timeout=10)
        assert baro.press_abs == pytest.approx(isa_pressure(488.0) / 100.0, abs=0.05)
        st = gcs.recv("SYS_STATUS", lambda m: m.onboard_control_sensors_health & GPS, 10)
        assert st.onboard_control_sensors_present & GPS
        ack = gcs.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SENSOR_GPS, M.FAILURE_TYPE_OFF, 0)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        lost = gcs.recv("GPS_RAW_INT", lambda m: m.fix_type == M.GPS_FIX_TYPE_NO_GPS, 10)
        assert lost.fix_type == 0 and lost.satellites_visible == 0
        st = gcs.recv("SYS_STATUS", lambda m: not m.onboard_control_sensors_health & GPS, 10)
        assert st.onboard_control_sensors_present & GPS  # present, not healthy
        # Not yet back: every GPS_RAW_INT for the next second of simulation says no fix.
        t_end = _sim_s(lost) + 1.0
        while True:
            m = gcs.recv("GPS_RAW_INT", timeout=10)
            assert m.fix_type == M.GPS_FIX_TYPE_NO_GPS
            if _sim_s(m) > t_end:
                break
        ack = gcs.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SENSOR_GPS, M.FAILURE_TYPE_OK, 0)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        gcs.recv("GPS_RAW_INT", lambda m: m.fix_type == M.GPS_FIX_TYPE_3D_FIX, 10)
        # A failure the simulator does not model is refused, as PX4's answers.
        nack = gcs.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SENSOR_BARO, M.FAILURE_TYPE_DELAYED, 0)
        assert nack.result == M.MAV_RESULT_UNSUPPORTED
    finally:
        gcs.close()
    up.wait_line(r"\[plant\] sensor failure: GPS OFF at t = ", 5)
