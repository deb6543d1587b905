"""PX4's streams a test harness asks for (issue 20): ground truth (HIL_STATE_QUATERNION) equal to
the plant, ACTUATOR_OUTPUT_STATUS, the onboard rate profile of the API link, and the parameter
protocol's answer to an unknown name; in process, socket-free."""
from __future__ import annotations

import math

import pytest
from mavlink_helpers import Driver, M, hover

from autopilot import frames
from autopilot import parameters as P
from autopilot.mavlink.telemetry import DEFAULT_RATES_HZ, ONBOARD_RATES_HZ, TelemetryScheduler
from quadwire.signals import X_PHI, X_PSI, X_THETA, X_VX, X_VY, X_VZ, X_X, X_Y, X_Z

HIL = M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION


def _per_second(msgs, t0, t1):
    return sum(1 for m in msgs if t0 <= m.time_usec * 1e-6 < t1) / (t1 - t0)


def test_ground_truth_streams_at_the_requested_rate_and_is_the_plant_state():
    d = Driver()
    hover(d, 3.0)
    # Off by default, as PX4's: nothing until asked.
    assert not d.of_type("HIL_STATE_QUATERNION")
    ack = d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, HIL, 1e6 / 15)[0]
    assert ack.result == M.MAV_RESULT_ACCEPTED
    # A leg east, so position, velocity and tilt are all non-trivial.
    lat, lon, _alt = d.vehicle.status.origin.to_global(20.0, 0.0, 3.0)
    d.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, lat, lon, 488.0 + 3.0)
    t0 = d.t
    checked = 0
    for _ in range(300):
        d.run(0.01)
        m = d.out[-1] if d.out else None
        if m is None or m.get_type() != "HIL_STATE_QUATERNION" or abs(m.time_usec * 1e-6 - d.t) > 1e-9:
            continue
        # Sent at this boundary: the plant's state now (core frame) in MAVLink's frames.
        x = d.sim.plant.state
        lat, lon, alt = d.vehicle.status.origin.to_global(x[X_X], x[X_Y], x[X_Z])
        assert (m.lat, m.lon, m.alt) == (round(lat * 1e7), round(lon * 1e7), round(alt * 1000))
        vn, ve, vd = frames.enu_to_ned(x[X_VX], x[X_VY], x[X_VZ])
        assert (m.vx, m.vy, m.vz) == (round(100 * vn), round(100 * ve), round(100 * vd))
        q = frames.quaternion_from_euler(*frames.euler_core_to_frd(x[X_PHI], x[X_THETA], x[X_PSI]))
        assert list(m.attitude_quaternion) == pytest.approx(list(q), abs=1e-6)  # float32 on the wire
        checked += 1
    hil = d.of_type("HIL_STATE_QUATERNION")
    rate = _per_second(hil, t0 + 0.5, d.t - 0.1)
    print(f"HIL_STATE_QUATERNION: {rate:.2f} Hz asked 15, {checked} messages checked against the plant")
    assert rate == pytest.approx(15.0, rel=0.1)
    assert checked >= 30
    # Flying east at speed: the ground truth says so.
    assert max(m.vy for m in hil) > 100


def test_ground_truth_specific_force_is_minus_g_in_hover():
    d = Driver()
    hover(d, 3.0)
    d.run(3.0)
    r = d.command(M.MAV_CMD_REQUEST_MESSAGE, HIL)
    assert r[0].result == M.MAV_RESULT_ACCEPTED and r[1].get_type() == "HIL_STATE_QUATERNION"
    # At rest in the air the accelerometer reads -1 g along body z (FRD down).
    assert r[1].zacc == pytest.approx(-1000 * d.vehicle.messages.truth.g / 9.80665, abs=30)
    assert abs(r[1].xacc) < 30 and abs(r[1].yacc) < 30


def test_actuator_output_status_on_request_has_the_four_motor_outputs():
    d = Driver()
    d.run(0.5)
    assert d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, 50_000)[0].result \
        == M.MAV_RESULT_ACCEPTED
    d.run(0.5)
    disarmed = d.of_type("ACTUATOR_OUTPUT_STATUS")
    assert len(disarmed) == pytest.approx(10, abs=1)  # 20 Hz
    assert disarmed[-1].active == 4 and list(disarmed[-1].actuator[:5]) == [900.0] * 4 + [0.0]
    hover(d, 2.0)
    flying = d.of_type("ACTUATOR_OUTPUT_STATUS")[-1]
    servo = d.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW)[1]
    assert 1400 < flying.actuator[0] < 1600  # near hover (1500)
    assert abs(flying.actuator[0] - servo.servo1_raw) < 60


def test_the_api_link_gets_px4s_onboard_rates_and_interval_zero_restores_them():
    s = TelemetryScheduler()
    s.links = [0, 1]
    s.use_profile(1, ONBOARD_RATES_HZ)
    att_q = M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
    counts = {0: 0, 1: 0}
    for k in range(1000):   # 10 s of boundaries
        for link, mid in s.due(k * 0.01):
            if mid == att_q:
                for li in ([0, 1] if link is None else [link]):
                    counts[li] += 1
    assert counts == {0: round(10 * DEFAULT_RATES_HZ[att_q]), 1: 500}
    assert s.interval_us(att_q, 1) == 20_000 and s.interval_us(att_q, 0) == 100_000
    assert s.set_interval(att_q, 1_000_000, 10.0, link=1)
    assert s.interval_us(att_q, 1) == 1_000_000
    assert s.set_interval(att_q, 0, 10.0, link=1)
    assert s.interval_us(att_q, 1) == 20_000    # the link's own default, not the GCS link's


def test_unknown_parameter_read_and_set_get_param_error():
    d = Driver()
    r = d.send(M.MAVLink_param_request_read_message(1, 1, b"COM_OBL_RC_ACT", -1))
    assert r[0].get_type() == "PARAM_ERROR" and r[0].param_id == "COM_OBL_RC_ACT"
    assert r[0].error == M.MAV_PARAM_ERROR_DOES_NOT_EXIST and (r[0].target_system, r[0].target_component) == (255, 190)
    assert r[1].get_type() == "STATUSTEXT" and "unknown COM_OBL_RC_ACT" in r[1].text
    r = d.send(M.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", 1.0, M.MAV_PARAM_TYPE_INT32))
    assert r[0].get_type() == "PARAM_ERROR" and r[0].param_index == -1


def test_a_fixed_px4_parameter_refuses_another_value_with_its_reason():
    d = Driver()
    one = M.MAVLink_param_set_message(1, 1, b"MC_AIRMODE", _int_bits(1), M.MAV_PARAM_TYPE_INT32)
    r = d.send(one)
    assert r[0].get_type() == "PARAM_VALUE" and _int_value(r[0].param_value) == 0
    assert any("MC_AIRMODE fixed at 0" in m.text for m in r[1:] if m.get_type() == "STATUSTEXT")
    r = d.send(M.MAVLink_param_set_message(1, 1, b"MC_AIRMODE", _int_bits(0), M.MAV_PARAM_TYPE_INT32))
    assert [m.get_type() for m in r] == ["PARAM_VALUE"]   # its one value is accepted


def test_failure_injection_is_denied_until_sys_failure_en_is_set():
    assert Driver().vehicle.params[P.SYS_FAILURE_EN] == 1   # PX4 SITL's default (its rcS sets it)
    d = Driver(params={"SYS_FAILURE_EN": 0})               # PX4 firmware's default
    hover(d, 2.0)
    r = d.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_TYPE_OFF, 1)
    assert r[0].result == M.MAV_RESULT_DENIED and "SYS_FAILURE_EN" in " ".join(d.texts())
    d.send(M.MAVLink_param_set_message(1, 1, b"SYS_FAILURE_EN", _int_bits(1), M.MAV_PARAM_TYPE_INT32))
    r = d.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_TYPE_SLOW, 1, 0.8)
    assert r[0].result == M.MAV_RESULT_ACCEPTED


def _int_bits(value: int) -> float:
    import struct
    return struct.unpack("<f", struct.pack("<i", value))[0]


def _int_value(raw: float) -> int:
    import struct
    return struct.unpack("<i", struct.pack("<f", raw))[0]


def test_home_is_kept_in_doubles_not_float32():
    """QP_HOME_LAT 47.3978011 is 47.3978004 in float32, 8 cm south: HOME_POSITION, the origin
    and the ground truth at rest stay on the home asked for (issue 20)."""
    d = Driver(params={"QP_HOME_LAT": 47.3978011, "QP_HOME_LON": 8.5456123})
    d.run(0.5)
    home = d.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)[1]
    origin = d.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)[1]
    truth = d.command(M.MAV_CMD_REQUEST_MESSAGE, HIL)[1]
    assert (home.latitude, home.longitude) == (473978011, 85456123)
    assert (origin.latitude, origin.longitude) == (473978011, 85456123)
    assert (truth.lat, truth.lon) == (473978011, 85456123)
