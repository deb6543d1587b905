"""The telemetry streams of issue 14 in the socket-free simulation: each at its default rate in
simulation time, packable, in MAVLink's frames; per-link SET_MESSAGE_INTERVAL."""
import math

import pytest
from mavlink_helpers import Driver, M

from autopilot.mavlink.telemetry import DEFAULT_RATES_HZ, TelemetryScheduler

NEW_STREAMS = ["SYSTEM_TIME", "ODOMETRY", "HIGHRES_IMU", "SCALED_PRESSURE", "ALTITUDE", "ESTIMATOR_STATUS",
               "ATTITUDE_TARGET", "POSITION_TARGET_GLOBAL_INT", "NAV_CONTROLLER_OUTPUT", "SERVO_OUTPUT_RAW",
               "VIBRATION", "HOME_POSITION"]


@pytest.fixture(scope="module")
def flight():
    d = Driver()
    d.vehicle.attach_shell(unix_time=1.7e9)
    d.run(10.0)
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].result == M.MAV_RESULT_ACCEPTED
    d.command(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6 + [d.vehicle.home_alt_amsl + 3.0])
    d.out.clear()
    d.run(10.0)
    return d


def test_new_streams_arrive_at_their_default_rates(flight):
    mav = M.MAVLink(None, 1, 1)
    for name in NEW_STREAMS:
        msgs = flight.of_type(name)
        rate = DEFAULT_RATES_HZ[getattr(M, f"MAVLINK_MSG_ID_{name}")]
        assert len(msgs) == pytest.approx(10.0 * rate, abs=1.01), name
        msgs[-1].pack(mav)


def test_streams_describe_the_vehicle_in_mavlink_frames(flight):
    odo = flight.of_type("ODOMETRY")[-1]
    lp = flight.of_type("LOCAL_POSITION_NED")[-1]
    assert odo.frame_id == M.MAV_FRAME_LOCAL_NED and odo.child_frame_id == M.MAV_FRAME_BODY_FRD
    assert odo.z == pytest.approx(lp.z, abs=0.2) and odo.z < -2.5          # NED: up is negative
    assert math.hypot(*odo.q) == pytest.approx(1.0)
    imu = flight.of_type("HIGHRES_IMU")[-1]
    assert imu.zacc == pytest.approx(-9.81, abs=1.5)                        # hovering: thrust ~ m g up
    alt = flight.of_type("ALTITUDE")[-1]
    assert alt.altitude_relative == pytest.approx(3.0, abs=0.3)
    p0 = flight.of_type("SCALED_PRESSURE")[-1].press_abs
    assert 800 < p0 < 1013.25
    servo = flight.of_type("SERVO_OUTPUT_RAW")[-1]
    assert all(1300 < getattr(servo, f"servo{i}_raw") < 1700 for i in range(1, 5))   # near hover (1500)
    st = flight.of_type("SYS_STATUS")[-1]
    for bit in (M.MAV_SYS_STATUS_SENSOR_BATTERY, M.MAV_SYS_STATUS_GEOFENCE):
        assert st.onboard_control_sensors_present & bit and st.onboard_control_sensors_health & bit
    home = flight.of_type("HOME_POSITION")[-1]
    assert home.q[0] != 1.0 and math.hypot(*home.q) == pytest.approx(1.0)  # the take-off heading (East)
    assert home.time_usec > 0
    t = flight.of_type("SYSTEM_TIME")[-1]
    assert t.time_unix_usec == pytest.approx((1.7e9 + t.time_boot_ms / 1000) * 1e6, abs=2e4)


def test_set_message_interval_is_per_link():
    ts = TelemetryScheduler({M.MAVLINK_MSG_ID_HEARTBEAT: 1.0})
    ts.links = [0, 1]
    assert ts.due(0.0) == [(None, M.MAVLINK_MSG_ID_HEARTBEAT)]
    assert ts.set_interval(M.MAVLINK_MSG_ID_HEARTBEAT, 250_000, 0.5, link=1)
    got = []
    for k in range(51, 301):
        got += ts.due(k * 0.01)
    assert got.count((1, M.MAVLINK_MSG_ID_HEARTBEAT)) == 11 and got.count((0, M.MAVLINK_MSG_ID_HEARTBEAT)) == 3
    assert ts.interval_us(M.MAVLINK_MSG_ID_HEARTBEAT, 1) == 250_000
    assert ts.interval_us(M.MAVLINK_MSG_ID_HEARTBEAT, 0) == 1_000_000
    assert ts.set_interval(M.MAVLINK_MSG_ID_HEARTBEAT, 0, 3.0, link=1)   # back to the shared stream
    assert ts.due(3.5) == [(None, M.MAVLINK_MSG_ID_HEARTBEAT)]
    assert ts.due(3.9) == [] and ts.due(4.0) == [(None, M.MAVLINK_MSG_ID_HEARTBEAT)]


def test_set_message_interval_command_changes_only_its_link():
    d = Driver()
    v = d.vehicle
    v.attach_shell(links=[0, 1])
    cmd = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ODOMETRY,
                                         -1, 0, 0, 0, 0, 0)
    ack = v.handle(d.gcs.wire(cmd), d.t, d.t_wall, link=1)[0]
    assert ack.result == M.MAV_RESULT_ACCEPTED
    d.run(0.05)
    links = []
    for _ in range(100):
        d.sim.run_steps(10)
        links += [lk for lk, m in d.sim.poll(d.t_wall) if m.get_type() == "ODOMETRY"]
    assert links and set(links) == {0}
