"""The commander and the protocol core without sockets: failsafes on two clocks, offboard,
mission-protocol corner cases, telemetry rates, pre-arm checks, the lemniscate pattern."""
import math

import numpy as np
import pytest
from mavlink_helpers import Driver, M, item_int, upload, wait_for_health
from mavlink_helpers import hover as _hover

from autopilot.mavlink.dialect import Mode
from autopilot.parameters import float32


def _hb(d):
    return d.vehicle.commander.heartbeat()


# -- failsafes: a link is lost only when both clocks passed its timeout -------------------------
def test_gcs_loss_needs_both_clocks_and_triggers_rtl():
    d = Driver({"COM_DL_LOSS_T": 5.0, "NAV_DLL_ACT": 2}, speed=10.0)
    _hover(d, 4.0)
    # Simulation 10x faster than the wall clock: 12 s of sim is 1.2 s of wall; no failsafe.
    d.run(12.0, heartbeat=False)
    assert not d.vehicle.gcs_lost and d.vehicle.mode == Mode.LOITER
    # A heartbeat, then a paused simulation: wall time passes alone; still no failsafe.
    d.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    t_last_hb_wall = d.vehicle.commander.gcs_link.t_wall
    d.wall_offset += 30.0
    d.vehicle.poll(d.t, d.t_wall)
    assert not d.vehicle.gcs_lost
    # Now both exceed 5 s.
    d.run(5.1, heartbeat=False)
    assert d.t_wall - t_last_hb_wall > 5.0
    # PX4's COM_FAIL_ACT_T (5 s): the vehicle holds first, then returns
    assert d.vehicle.gcs_lost and d.vehicle.mode == Mode.LOITER
    assert "Failsafe: GCS connection lost" in d.texts()
    assert "Failsafe activated: entering Hold for 5 seconds" in d.texts()
    t_hold, t_action, action = d.vehicle.commander.failsafes.delay.holds[-1]
    assert (t_action - t_hold, action) == (pytest.approx(5.0), Mode.RTL)
    while d.vehicle.mode != Mode.RTL and d.t < t_action + 1.0:
        d.run(0.01, heartbeat=False)
    assert d.t == pytest.approx(t_action, abs=0.011) and "Failsafe activated" in d.texts()
    assert _hb(d).system_status == M.MAV_STATE_CRITICAL
    assert _hb(d).custom_mode == Mode.RTL.custom_mode
    # RTL lands at home and disarms.
    d.run_until(lambda: not d.vehicle.armed, 60, heartbeat=False)
    x, y, z = d.true_position   # the plant's: the vehicle flies its EKF (a few cm off on the ground)
    assert abs(z) < 0.01 and math.hypot(x, y) < 0.3
    d.run(1.0)
    assert "GCS connection regained" in d.texts()


def test_gcs_loss_by_default_is_reported_and_the_vehicle_keeps_its_mode():
    # NAV_DLL_ACT 0 as PX4: an RTL given while moving was one more re-plan (issue 10).
    d = Driver(speed=10.0)
    assert d.vehicle.params.get_int("NAV_DLL_ACT") == 0
    _hover(d, 4.0)
    d.wall_offset += 30.0
    d.run(6.0, heartbeat=False)
    assert d.vehicle.gcs_lost and d.vehicle.mode == Mode.LOITER and d.vehicle.in_air
    assert "Failsafe: GCS connection lost" in d.texts() and "gcs_lost" in d.vehicle.failsafe_events


def test_no_gcs_failsafe_before_a_gcs_ever_connected():
    d = Driver({"COM_DL_LOSS_T": 5.0, "NAV_DLL_ACT": 3})
    d.run(0.5, heartbeat=False)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 490.0)
    d.run(30.0, heartbeat=False)
    assert not d.vehicle.gcs_lost and d.vehicle.in_air


def test_offboard_needs_a_stream_flies_targets_and_falls_back_to_hold():
    d = Driver({"COM_OF_LOSS_T": 0.5, "COM_OBL_ACT": 1}, speed=2.0)
    _hover(d)
    r = d.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)
    assert r[0].result == M.MAV_RESULT_DENIED
    mask = 0b110111111000  # position only
    target = M.MAVLink_set_position_target_local_ned_message(0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask,
                                                             2.0, -1.0, -3.5, 0, 0, 0, 0, 0, 0, 0, 0)
    for _ in range(5):
        d.send(target)
        d.run(0.1)
    assert d.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)[0].result == M.MAV_RESULT_ACCEPTED
    for _ in range(100):  # 10 s of 10 Hz setpoints
        d.send(target)
        d.run(0.1)
    x, y, z = d.vehicle.position  # core: x East, y North
    assert (x, y, z) == pytest.approx((-1.0, 2.0, 3.5), abs=0.1)
    # Velocity target: 0.5 m/s North for 4 s.
    vel = M.MAVLink_set_position_target_local_ned_message(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b110111000111,
                                                          0, 0, 0, 0.5, 0.0, 0.0, 0, 0, 0, 0, 0)
    for _ in range(40):
        d.send(vel)
        d.run(0.1)
    d.run(0.3)
    assert d.vehicle.position[1] == pytest.approx(4.0, abs=0.3)
    # Stream stops: lost after 0.5 s on both clocks (0.5 s of sim = 0.25 s of wall here).
    d.run(0.8)
    assert d.vehicle.offboard_lost and d.vehicle.mode == Mode.LOITER
    assert "Failsafe: offboard setpoints lost" in d.texts()
    assert _hb(d).system_status == M.MAV_STATE_CRITICAL
    p0 = d.vehicle.position
    d.run(3.0)  # brakes smoothly from 0.5 m/s (within MPC_ACC_HOR, MPC_JERK_AUTO), then holds
    p1 = d.vehicle.position
    assert 0.05 < p1[1] - p0[1] < 0.5
    d.run(2.0)
    assert np.allclose(d.vehicle.position, p1, atol=0.05)  # holding


def test_sensor_loss_is_an_emergency_and_lands():
    d = Driver()
    _hover(d)
    d.vehicle.poll(d.t + 0.5, d.t_wall)  # no samples for 0.5 s of simulation time
    assert d.vehicle.sensor_lost and d.vehicle.mode == Mode.LAND
    assert _hb(d).system_status == M.MAV_STATE_EMERGENCY
    d.run(0.1)  # samples again
    assert not d.vehicle.sensor_lost
    d.run_until(lambda: not d.vehicle.in_air, 30)


def test_a_control_alert_clears_the_control_health_bits_and_is_critical():
    """The process shell's alert (the plant cut the thrust after an autopilot stall, or the
    controller's output was not finite) is a control failure in SYS_STATUS, as PX4 reports a
    failed subsystem: rate control, attitude stabilisation and motor outputs present and
    enabled but not healthy, the sensors still healthy; heartbeat CRITICAL. Cleared with it."""
    d = Driver()
    _hover(d)
    control = (M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
               | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
    ok = d.vehicle.messages.sys_status()
    assert ok.onboard_control_sensors_health & control == control
    d.vehicle.commander.shell_alert = True
    alert = d.vehicle.messages.sys_status()
    assert alert.onboard_control_sensors_health & control == 0
    assert alert.onboard_control_sensors_present & control == control
    assert alert.onboard_control_sensors_enabled & control == control
    assert alert.onboard_control_sensors_health | control == ok.onboard_control_sensors_health
    assert _hb(d).system_status == M.MAV_STATE_CRITICAL
    d.vehicle.commander.shell_alert = False
    assert d.vehicle.messages.sys_status().onboard_control_sensors_health == ok.onboard_control_sensors_health


# -- arming --------------------------------------------------------------------------------------
def test_prearm_failures_are_reported_and_force_arms():
    d = Driver()
    r = d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert r[0].result == M.MAV_RESULT_TEMPORARILY_REJECTED  # no sensor sample yet
    d.run(0.2)
    d.vehicle.mode = Mode.MISSION  # no mission uploaded
    r = d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert r[0].result == M.MAV_RESULT_TEMPORARILY_REJECTED
    d.run(0.1)
    assert "Preflight Fail: no mission" in d.texts()
    r = d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196)
    assert r[0].result == M.MAV_RESULT_ACCEPTED and d.vehicle.armed
    assert not d.vehicle.in_air
    # Disarm by itself on the ground after COM_DISARM_PRFLT.
    d.run(d.vehicle.params["COM_DISARM_PRFLT"] + 0.2)
    assert not d.vehicle.armed


def test_disarm_in_air_refused_unless_forced():
    d = Driver()
    _hover(d)
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)[0].result == M.MAV_RESULT_DENIED
    assert d.vehicle.armed
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)[0].result == M.MAV_RESULT_ACCEPTED
    assert not d.vehicle.armed


def test_lmi_without_cached_design_is_a_prearm_failure(monkeypatch):
    def factory(kind, prefilter, tuning):
        if kind == "lmi":
            raise RuntimeError("LMI design not cached")
        from autopilot.control.controllers import make_inner_loop
        return make_inner_loop(kind, prefilter=prefilter)
    from autopilot.parameters import ParameterRegistry
    from autopilot.vehicle.vehicle import Vehicle
    v = Vehicle(ParameterRegistry(overrides={"QP_CTRL": 0}), inner_loop_factory=factory)
    assert "LMI design not cached" in v.controller_error
    assert not v.commander.armable


def test_unstable_cascade_refuses_to_arm():
    # The paper's published LMI gains with the plain selector M: the cascade check flags them
    # before the flight, and arming is denied with the reason in STATUSTEXT.
    d = Driver(params={"QP_CTRL": 0, "QP_PREFILTER": 0, "QP_TUNING": 0})
    d.run(0.2)
    r = d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert r[0].result == M.MAV_RESULT_TEMPORARILY_REJECTED
    d.run(0.1)
    assert any("lmi cascade unstable" in t for t in d.texts())
    # The same gains with the exact pre-filter fit the inner loop: armable.
    d = Driver(params={"QP_CTRL": 0, "QP_PREFILTER": 1, "QP_TUNING": 0})
    wait_for_health(d)   # as a PX4 user: armable with a GNSS position fused
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].result == M.MAV_RESULT_ACCEPTED


# -- mission protocol ------------------------------------------------------------------------------
def test_mission_out_of_order_duplicates_and_deprecated_items():
    d = Driver()
    d.run(0.1)
    o = d.vehicle.origin
    lat, lon, _ = o.to_global(3, 0, 0)
    r = d.send(M.MAVLink_mission_count_message(1, 1, 2, 0))
    assert r[0].get_type() == "MISSION_REQUEST_INT" and r[0].seq == 0
    r = d.send(item_int(1, lat, lon, 3.0))  # out of order
    assert r[0].get_type() == "MISSION_REQUEST_INT" and r[0].seq == 0
    # Deprecated float MISSION_ITEM accepted; the vehicle then asks in the legacy form.
    r = d.send(M.MAVLink_mission_item_message(1, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT,
                                              0, 1, 0, 0, 0, math.nan, lat, lon, 3.0, 0))
    assert r[0].get_type() == "MISSION_REQUEST" and r[0].seq == 1
    r = d.send(M.MAVLink_mission_item_message(1, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT,
                                              0, 1, 0, 0, 0, math.nan, lat, lon, 3.0, 0))  # duplicate
    assert r[0].get_type() == "MISSION_REQUEST" and r[0].seq == 1
    r = d.send(item_int(1, lat, lon, 4.0))
    assert r[0].get_type() == "MISSION_ACK" and r[0].type == M.MAV_MISSION_ACCEPTED
    assert len(d.vehicle.mission.items) == 2
    # MISSION_ITEM's x is a float32: the latitude it carries is float32(lat), 0.14 m from lat here
    lat32 = float32(lat)
    assert d.vehicle.mission.items[0].x == int(round(lat32 * 1e7)) != int(round(lat * 1e7))
    # Deprecated MISSION_REQUEST download gives float items back.
    r = d.send(M.MAVLink_mission_request_message(1, 1, 0, 0))
    assert r[0].get_type() == "MISSION_ITEM" and r[0].x == pytest.approx(lat32, abs=1e-7)
    # Invalid sequence on download; count 0 clears.
    assert d.send(M.MAVLink_mission_request_int_message(1, 1, 7, 0))[0].type == M.MAV_MISSION_INVALID_SEQUENCE
    assert d.send(M.MAVLink_mission_count_message(1, 1, 0, 0))[0].type == M.MAV_MISSION_ACCEPTED
    assert d.vehicle.mission.items == ()
    # Rally and fence: none stored, a count of 0 (PX4's answer; issue 14).
    count = d.send(M.MAVLink_mission_request_list_message(1, 1, M.MAV_MISSION_TYPE_RALLY))[0]
    assert count.get_type() == "MISSION_COUNT" and count.count == 0


def test_mission_upload_retries_then_cancels_on_both_clocks():
    d = Driver(speed=10.0)
    d.run(0.1)
    d.send(M.MAVLink_mission_count_message(1, 1, 3, 0))
    d.out.clear()
    d.run(0.2)  # 0.2 s of sim, 0.02 s of wall: no retry yet
    assert not d.of_type("MISSION_REQUEST_INT")
    d.run(2.4)  # 0.26 s of wall: first retry
    reqs = d.of_type("MISSION_REQUEST_INT")
    assert len(reqs) == 1 and reqs[0].seq == 0
    d.run(20.0)
    assert len(d.of_type("MISSION_REQUEST_INT")) == 5
    acks = d.of_type("MISSION_ACK")
    assert len(acks) == 1 and acks[0].type == M.MAV_MISSION_OPERATION_CANCELLED
    assert d.vehicle.mission.items == ()


def test_mission_set_current_and_mission_current():
    d = Driver()
    d.run(0.1)
    o = d.vehicle.origin
    items = [item_int(i, *o.to_global(2.0 * i, 0, 0)[:2], 3.0) for i in range(3)]
    upload(d, items)
    r = d.send(M.MAVLink_mission_set_current_message(1, 1, 2))
    assert r[0].get_type() == "MISSION_CURRENT" and r[0].seq == 2 and r[0].total == 3
    r = d.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, 1)
    assert r[0].result == M.MAV_RESULT_ACCEPTED and d.vehicle.mission_seq == 1
    assert d.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, 9)[0].result == M.MAV_RESULT_DENIED
    assert d.command(M.MAV_CMD_MISSION_START, 5)[0].result == M.MAV_RESULT_DENIED


def test_local_ned_items_change_speed_loiter_and_rtl():
    d = Driver()
    d.run(0.1)
    f = M.MAV_FRAME_LOCAL_NED

    def li(seq, cmd, n, e, down, p1=0.0, p2=0.0):
        return M.MAVLink_mission_item_int_message(1, 1, seq, f, cmd, 0, 1, p1, p2, 0, math.nan,
                                                  int(n * 1e4), int(e * 1e4), down, 0)
    items = [li(0, M.MAV_CMD_NAV_TAKEOFF, 0, 0, -3.0),
             M.MAVLink_mission_item_int_message(1, 1, 1, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, 0, 1,
                                                1, 1.0, -1, 0, 0, 0, 0, 0),
             li(2, M.MAV_CMD_NAV_WAYPOINT, 4.0, 0.0, -3.0),
             li(3, M.MAV_CMD_NAV_LOITER_TIME, 4.0, 0.0, -3.0, p1=2.0),
             M.MAVLink_mission_item_int_message(1, 1, 4, M.MAV_FRAME_MISSION, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 1,
                                                0, 0, 0, 0, 0, 0, 0, 0)]
    assert upload(d, items)[-1].type == M.MAV_MISSION_ACCEPTED
    d.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 4)
    wait_for_health(d)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    seen_north = []
    d.run_until(lambda: (seen_north.append(d.vehicle.position[1]) or True) and not d.vehicle.armed, 120)
    assert [m.seq for m in d.of_type("MISSION_ITEM_REACHED")] == [0, 2, 3, 4]
    assert max(seen_north) == pytest.approx(4.0, abs=0.3)  # NED north 4 m is core y
    # 1 m/s over 4 m: the Bernstein segment lasts 2.46 * 4 / 1 s, not the default speed's.
    assert d.vehicle.navigator.speed_xy == 1.0
    x, y, z = d.true_position   # the plant's: the vehicle flies its EKF (a few cm off on the ground)
    assert abs(z) < 0.01 and math.hypot(x, y) < 0.3


def test_lemniscate_mission_pattern():
    d = Driver()
    d.run(0.1)
    o = d.vehicle.origin
    items = [item_int(0, *o.to_global(0, 0, 0)[:2], 3.0, command=M.MAV_CMD_NAV_TAKEOFF),
             M.MAVLink_mission_item_int_message(1, 1, 1, M.MAV_FRAME_MISSION, 31011, 0, 1,
                                                1.5, 1.0, 0.5, 2.0, 0, 0, 0, 0)]
    assert upload(d, items)[-1].type == M.MAV_MISSION_ACCEPTED
    bad = M.MAVLink_mission_item_int_message(1, 1, 0, M.MAV_FRAME_MISSION, 31011, 0, 1, -1.0, 1, 1, 0, 0, 0, 0, 0)
    assert upload(d, [bad])[-1].type == M.MAV_MISSION_INVALID_PARAM1
    assert len(d.vehicle.mission.items) == 2  # atomic
    d.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 4)
    wait_for_health(d)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    xs, ys = [], []
    x0, y0, _ = d.true_position   # the take-off point (the plant's; home is the EKF's, cm off)

    def watch():
        x, y, _ = d.true_position
        xs.append(x - x0)
        ys.append(y - y0)
        return d.vehicle.navigator.mission_phase == "done"
    d.run_until(watch, 60)
    # eq. (19) from the take-off point: x in [-2 n_a, 0], |y| <= n_a / (2 sqrt 2); flown at
    # w = 0.5 rad/s (at the paper's 1 rad/s the EKF-LQR cascade with the surveillance gains
    # overshoots the lobes by about 0.4 m).
    print(min(xs), max(xs), max(np.abs(ys)))
    # (flown on the EKF's estimate: past the take-off point by 0.206 m, seed 0; < 0.2 on the exact state)
    assert min(xs) == pytest.approx(-3.0, abs=0.2) and max(xs) < 0.3
    assert max(np.abs(ys)) == pytest.approx(1.5 / (2 * math.sqrt(2)), abs=0.15)


# -- telemetry and parameters --------------------------------------------------------------------
def test_message_interval_in_simulation_time():
    d = Driver()
    d.run(0.5)
    r = d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 20000)
    assert r[0].result == M.MAV_RESULT_ACCEPTED
    d.out.clear()
    d.run(2.0)
    assert len(d.of_type("ATTITUDE")) == pytest.approx(100, abs=2)  # 50 Hz of sim time
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1)
    d.out.clear()
    d.run(1.0)
    assert not d.of_type("ATTITUDE")
    r = d.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HEARTBEAT)
    assert r[1].get_type() == "MESSAGE_INTERVAL" and r[1].interval_us == 1_000_000
    assert d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000)[0].result == M.MAV_RESULT_UNSUPPORTED
    r = d.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
    assert r[0].result == M.MAV_RESULT_ACCEPTED and r[1].get_type() == "HOME_POSITION"
    assert r[1].latitude == pytest.approx(473977420, abs=20)  # QP_HOME_LAT is float32
    assert d.command(M.MAV_CMD_REQUEST_MESSAGE, 9999)[0].result == M.MAV_RESULT_UNSUPPORTED


def test_param_protocol_answers_every_set():
    d = Driver()
    r = d.send(M.MAVLink_param_set_message(1, 1, b"NO_SUCH", 1.0, M.MAV_PARAM_TYPE_REAL32))
    assert r[0].get_type() == "PARAM_ERROR" and r[0].error == M.MAV_PARAM_ERROR_DOES_NOT_EXIST
    assert r[1].get_type() == "STATUSTEXT" and "unknown" in r[1].text
    import struct
    as_float = struct.unpack("<f", struct.pack("<i", 3))[0]
    r = d.send(M.MAVLink_param_set_message(1, 1, b"NAV_DLL_ACT", as_float, M.MAV_PARAM_TYPE_INT32))
    assert r[0].param_id == "NAV_DLL_ACT" and struct.unpack("<i", struct.pack("<f", r[0].param_value))[0] == 3
    r = d.send(M.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", math.nan, M.MAV_PARAM_TYPE_REAL32))
    assert r[0].param_value == pytest.approx(1.0) and "not finite" in r[1].text
    r = d.send(M.MAVLink_param_request_read_message(1, 1, b"", 999))
    assert r[0].get_type() == "PARAM_ERROR" and (r[0].param_index, r[0].param_id) == (999, "")


def test_attitude_and_position_telemetry_signs_through_the_vehicle():
    """Fly east then north with DO_REPOSITION and read ATTITUDE / LOCAL_POSITION_NED."""
    d = Driver()
    _hover(d)
    o = d.vehicle.origin
    lat, lon, _ = o.to_global(6.0, 0.0, 0.0)
    assert d.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, lat, lon, 491.0)[0].result == M.MAV_RESULT_ACCEPTED
    d.out.clear()
    d.run(3.0)
    pitch = [m.pitch for m in d.of_type("ATTITUDE")]
    assert min(pitch) < -0.02 and max(pitch) < abs(min(pitch))  # nose down accelerating East
    d.run(8.0)
    lp = d.of_type("LOCAL_POSITION_NED")[-1]
    assert lp.y == pytest.approx(6.0, abs=0.2) and abs(lp.x) < 0.2 and lp.z == pytest.approx(-3.0, abs=0.1)
    gp = d.of_type("GLOBAL_POSITION_INT")[-1]
    assert gp.lon * 1e-7 == pytest.approx(lon, abs=3e-6) and gp.relative_alt == pytest.approx(3000, abs=100)
    att = d.of_type("ATTITUDE")[-1]
    assert att.yaw == pytest.approx(math.pi / 2, abs=0.05)  # nose East


def test_offboard_global_int_target_and_set_home():
    d = Driver(speed=2.0)
    _hover(d)
    o = d.vehicle.origin
    lat, lon, _ = o.to_global(-2.0, 3.0, 0.0)
    tgt = M.MAVLink_set_position_target_global_int_message(0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                                           0b110111111000, int(round(lat * 1e7)),
                                                           int(round(lon * 1e7)), 4.0, 0, 0, 0, 0, 0, 0, 0, 0)
    d.send(tgt)
    assert d.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)[0].result == M.MAV_RESULT_ACCEPTED
    for _ in range(80):
        d.send(tgt)
        d.run(0.1)
    assert d.vehicle.position == pytest.approx((-2.0, 3.0, 4.0), abs=0.1)
    # DO_SET_HOME to the current position: HOME_POSITION follows, RTL returns there.
    assert d.command(M.MAV_CMD_DO_SET_HOME, 1)[0].result == M.MAV_RESULT_ACCEPTED
    d.run(0.05)
    home = d.of_type("HOME_POSITION")[-1]
    assert home.x == pytest.approx(3.0, abs=0.1) and home.y == pytest.approx(-2.0, abs=0.1)  # NED
    assert d.command(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 95.0, 0.0, 488.0)[0].result == M.MAV_RESULT_DENIED
