"""MAVSDK-Python (3.x, asyncio API with its bundled mavsdk_server) against the SITL server over
real UDP: health and armable, a mission through the Mission plugin, in_air, and take-off and
landing through Action. The module shares one SITL (`standalone_sitl`, tests/conftest.py): the
telemetry test first (it reads the vehicle at rest at home, as booted), then the three flights,
each starting on the ground disarmed where the one before landed."""
import asyncio
import math
import socket
import time
import warnings

import pytest
from mavsdk_helpers import first
from pymavlink.dialects.v20 import common as M
from sitl_process import free_port

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # the package's notice that 4.x is a different binding
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk import System
    from mavsdk.action import ActionError
    from mavsdk.events import LogLevel
    from mavsdk.mission import MissionItem, MissionPlan

HOME = (47.397742, 8.545594)


def _offset(e_m, n_m):
    return (HOME[0] + n_m / 111_200.0, HOME[1] + e_m / (111_200.0 * math.cos(math.radians(HOME[0]))))


async def _connect(api_port):
    drone = System(port=free_port(kind=socket.SOCK_STREAM))  # gRPC port of its own mavsdk_server
    await drone.connect(system_address=f"udpin://127.0.0.1:{api_port}")
    await first(drone.core.connection_state(), lambda s: s.is_connected, 120)   # a cold vehicle: numba compiling
    return drone


def _item(e, n, alt):
    lat, lon = _offset(e, n)
    return MissionItem(lat, lon, alt, 2.0, False, math.nan, math.nan, MissionItem.CameraAction.NONE,
                       math.nan, math.nan, 0.6, math.nan, math.nan, MissionItem.VehicleAction.NONE)


async def _mission_flight(api_port):
    drone = await _connect(api_port)
    try:
        health = await first(drone.telemetry.health(),
                              lambda h: h.is_global_position_ok and h.is_home_position_ok and h.is_armable, 30)
        assert health.is_local_position_ok and health.is_gyrometer_calibration_ok
        plan = MissionPlan([_item(0, 0, 3.0), _item(5, 0, 3.0), _item(5, 5, 4.0), _item(0, 4, 3.0)])
        await drone.mission.set_return_to_launch_after_mission(False)
        await drone.mission.upload_mission(plan)
        downloaded = await drone.mission.download_mission()
        assert len(downloaded.mission_items) == 4
        assert downloaded.mission_items[1].latitude_deg == pytest.approx(plan.mission_items[1].latitude_deg, abs=1e-7)
        assert not await first(drone.telemetry.in_air(), lambda x: True, 10)
        await drone.action.arm()
        await drone.mission.start_mission()
        await first(drone.telemetry.in_air(), lambda x: x, 20)
        progress = await first(drone.mission.mission_progress(), lambda p: p.current == p.total, 60)
        assert progress.total == 4
        assert await drone.mission.is_mission_finished()
        pos = await first(drone.telemetry.position(), lambda p: True, 5)
        lat, lon = _offset(0, 4)
        assert pos.latitude_deg == pytest.approx(lat, abs=1e-5)
        assert pos.relative_altitude_m == pytest.approx(3.0, abs=0.5)
        await drone.action.land()
        await first(drone.telemetry.in_air(), lambda x: not x, 60)
        await first(drone.telemetry.armed(), lambda a: not a, 30)
    finally:
        del drone


async def _action_flight(api_port):
    drone = await _connect(api_port)
    try:
        await first(drone.telemetry.health(), lambda h: h.is_armable and h.is_home_position_ok, 30)
        await drone.action.set_takeoff_altitude(3.5)
        assert await drone.action.get_takeoff_altitude() == pytest.approx(3.5)
        await drone.action.arm()
        await drone.action.takeoff()
        await first(drone.telemetry.in_air(), lambda x: x, 20)
        pos = await first(drone.telemetry.position(), lambda p: p.relative_altitude_m > 3.3, 30)
        assert pos.relative_altitude_m < 3.8
        mode = await first(drone.telemetry.flight_mode(), lambda m: m.name == "HOLD", 20)
        assert mode.name == "HOLD"
        await drone.action.land()
        await first(drone.telemetry.landed_state(), lambda s: s.name == "LANDING", 10)
        await first(drone.telemetry.in_air(), lambda x: not x, 60)
        await first(drone.telemetry.armed(), lambda a: not a, 30)
    finally:
        del drone


async def _telemetry_and_info(api_port):
    drone = await _connect(api_port)
    try:
        odo = await first(drone.telemetry.odometry(), lambda o: True, 20)
        assert abs(odo.position_body.z_m) < 0.5                 # on the ground (NED down ~ 0)
        imu = await first(drone.telemetry.imu(), lambda i: True, 20)
        assert imu.acceleration_frd.down_m_s2 < -5.0            # at rest: -g along body down
        pressure = await first(drone.telemetry.scaled_pressure(), lambda p: True, 20)
        assert 800 < pressure.absolute_pressure_hpa < 1013.25
        epoch = await first(drone.telemetry.unix_epoch_time(), lambda t: t > 0, 20)
        assert abs(epoch / 1e6 - time.time()) < 3600            # a real unix time [us]
        heading = await first(drone.telemetry.heading(), lambda h: True, 20)
        assert heading.heading_deg == pytest.approx(90.0, abs=5.0)   # the nose points East (psi = 0)
        version = await drone.info.get_version()
        assert (version.flight_sw_major, version.flight_sw_minor, version.flight_sw_patch) == (0, 1, 0)
        ident = await drone.info.get_identification()
        assert ident.hardware_uid.strip("0") != ""
        info = await drone.info.get_flight_information()
        assert info.flight_uid != 0
    finally:
        del drone


def test_mavsdk_telemetry_streams_and_info_arrive(standalone_sitl):
    """The module's first use of its SITL: the vehicle as booted (on the ground, nose East)."""
    _proc, _gcs, api_port = standalone_sitl
    asyncio.run(_telemetry_and_info(api_port))


@pytest.mark.slow
def test_mavsdk_mission_plugin_flight(standalone_sitl):
    _proc, _gcs, api_port = standalone_sitl  # one SITL for the module's flights (tests/conftest.py)
    asyncio.run(_mission_flight(api_port))


def test_mavsdk_action_takeoff_and_land(standalone_sitl):
    _proc, _gcs, api_port = standalone_sitl
    asyncio.run(_action_flight(api_port))


def _heading_error(heading_deg, want_deg):
    return abs((heading_deg - want_deg + 180.0) % 360.0 - 180.0)


async def _heading_flight(api_port):
    drone = await _connect(api_port)
    try:
        await first(drone.telemetry.health(), lambda h: h.is_armable and h.is_home_position_ok, 30)

        def item(e, n, yaw):
            lat, lon = _offset(e, n)
            return MissionItem(lat, lon, 3.0, 2.0, False, math.nan, math.nan, MissionItem.CameraAction.NONE,
                               math.nan, math.nan, 0.6, yaw, math.nan, MissionItem.VehicleAction.NONE)
        await drone.mission.set_return_to_launch_after_mission(False)
        await drone.mission.upload_mission(MissionPlan([item(0, 0, -90.0), item(4, 4, 180.0)]))
        await drone.action.arm()
        await drone.mission.start_mission()
        await first(drone.mission.mission_progress(), lambda p: p.current == p.total, 60)
        heading = await first(drone.telemetry.heading(), lambda h: True, 5)
        assert _heading_error(heading.heading_deg, 180.0) < 5.0
        mission_heading = heading.heading_deg
        lat, lon = _offset(0, 4)
        await drone.action.goto_location(lat, lon, 488.0 + 3.0, 90.0)
        heading = await first(drone.telemetry.heading(), lambda h: _heading_error(h.heading_deg, 90.0) < 5.0, 30)
        await first(drone.telemetry.position(),
                     lambda p: abs(p.latitude_deg - lat) < 1e-5 and abs(p.longitude_deg - lon) < 1e-5, 30)
        heading = await first(drone.telemetry.heading(), lambda h: True, 5)
        assert _heading_error(heading.heading_deg, 90.0) < 5.0
        print(f"MAVSDK headings: mission item yaw 180 -> {mission_heading:.1f} deg, "
              f"goto_location yaw 90 -> {heading.heading_deg:.1f} deg")
        await drone.action.land()
        await first(drone.telemetry.in_air(), lambda x: not x, 60)
    finally:
        del drone


@pytest.mark.slow
def test_mavsdk_mission_item_yaw_and_goto_location_yaw(standalone_sitl):
    _proc, _gcs, api_port = standalone_sitl  # a second mission on the vehicle: starts at item 0 (#26)
    asyncio.run(_heading_flight(api_port))


# -- the events protocol (issue 20): an arming denial as MAVSDK's Events plugin decodes it -----
FOLLOW_TARGET_DENIAL = "Arming denied: AUTO.FOLLOW_TARGET does not arm: take off first"


async def _events_after_an_arming_denial(api_port):
    """Follow-target on the ground, then arm: denied (PX4 arms Follow-target only in the air);
    the Events plugin downloads the metadata (COMPONENT_METADATA, MAVLink FTP) and shows the
    EVENT with its decoded message, PX4's namespace and the event's name."""
    drone = await _connect(api_port)
    try:
        await first(drone.telemetry.armed(), lambda a: not a, 30)
        events = drone.events.events()
        first_event = asyncio.ensure_future(first(events, lambda e: "Arming denied" in e.message, 30))
        await asyncio.sleep(1.0)   # the stream is subscribed before the denial
        await drone.follow_me.start()
        with pytest.raises(ActionError):
            await drone.action.arm()
        event = await first_event
        assert event.message == FOLLOW_TARGET_DENIAL
        assert (event.event_namespace, event.event_name) == ("px4", "commander_arm_denied_reason")
        assert event.log_level == LogLevel.CRITICAL
        await drone.follow_me.stop()
        await drone.action.hold()
    finally:
        del drone


def test_mavsdk_events_plugin_decodes_an_arming_denial(standalone_sitl):
    _proc, _gcs, api_port = standalone_sitl
    asyncio.run(_events_after_an_arming_denial(api_port))


async def _health_report(drone, predicate, timeout=30.0):
    """The Events plugin's health and arming check report once `predicate` holds (NOT_AVAILABLE
    until the first report is decoded)."""
    from mavsdk.events import EventsError
    t_end = time.monotonic() + timeout
    while True:
        try:
            report = await drone.events.get_health_and_arming_checks_report()
            if predicate(report):
                return report
        except EventsError:
            pass
        assert time.monotonic() < t_end, "no such health and arming check report"
        await asyncio.sleep(0.2)


async def _health_and_arming_checks(api_port):
    """MAVSDK's Events plugin sends MAV_CMD_RUN_PREARM_CHECKS once the metadata is loaded; the
    report that follows says, for the heartbeat's mode, whether it can arm and why not: Hold
    can; Follow Me (AUTO.FOLLOW_TARGET, armed only in the air) cannot, with that problem; Hold
    again can. Every mode's problems are in all_problems (Offboard's: no set-points)."""
    drone = await _connect(api_port)
    try:
        await first(drone.telemetry.armed(), lambda a: not a, 30)
        await drone.action.hold()
        hold = await _health_report(drone, lambda r: r.current_mode_intention.mode_name == "Hold")
        assert hold.current_mode_intention.can_arm_or_run and hold.current_mode_intention.problems == []
        assert "no offboard setpoints" in [p.message for p in hold.all_problems]
        await drone.follow_me.start()
        follow = await _health_report(drone, lambda r: r.current_mode_intention.mode_name == "Follow Me")
        assert not follow.current_mode_intention.can_arm_or_run
        (problem,) = follow.current_mode_intention.problems
        assert problem.message == "AUTO.FOLLOW_TARGET does not arm: take off first"
        assert problem.log_level == LogLevel.ERROR and problem.health_component == ""
        await drone.follow_me.stop()
        await drone.action.hold()
        again = await _health_report(drone, lambda r: r.current_mode_intention.mode_name == "Hold")
        assert again.current_mode_intention.can_arm_or_run
        names = {c.name for c in again.health_components}
        assert {"gps", "accel", "mission"} <= names
        assert [c.is_present for c in again.health_components if c.name == "gps"] == [True]
    finally:
        del drone


def test_mavsdk_events_health_and_arming_checks_report(standalone_sitl):
    _proc, _gcs, api_port = standalone_sitl
    asyncio.run(_health_and_arming_checks(api_port))


def test_events_protocol_replies_over_udp_to_pymavlink(standalone_sitl):
    """A pymavlink ground station on the GCS link: COMPONENT_METADATA on request, the 3 s
    CURRENT_EVENT_SEQUENCE naming the latest event (the denial above), that event again on
    REQUEST_EVENT, RESPONSE_EVENT_ERROR for one not raised yet."""
    from sitl_process import GroundStation

    from autopilot.mavlink import event_catalog as C
    from autopilot.mavlink import event_messages as E  # registers EVENT... in the common dialect

    _proc, gcs_port, _api = standalone_sitl
    gcs = GroundStation(gcs_port)
    try:
        gcs.connect()
        assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, E.MAVLINK_MSG_ID_COMPONENT_METADATA).result == \
            M.MAV_RESULT_ACCEPTED
        cm = gcs.recv("COMPONENT_METADATA", timeout=5)
        assert cm.uri == "mftp://etc/extras/component_general.json" and cm.file_crc != 0
        current = gcs.recv("CURRENT_EVENT_SEQUENCE", timeout=10)
        assert current.flags == 0   # events were raised: no reset
        # the latest is the health and arming check report's (its health summary last)
        gcs.mav.send(E.MAVLink_request_event_message(1, 1, current.sequence, current.sequence))
        ev = gcs.recv("EVENT", lambda m: m.sequence == current.sequence, timeout=5)
        assert ev.id == C.event_id("commander_health_summary")
        first_seq = (current.sequence - 19) & 0xFFFF   # the whole buffer: the denial is in it
        gcs.mav.send(E.MAVLink_request_event_message(1, 1, first_seq, current.sequence))
        ev = gcs.recv("EVENT", lambda m: m.id == C.event_id("commander_arm_denied_reason"), timeout=5)
        reason = C.ENUMS["arming_check_t"].value_of("follow_target_takeoff")
        assert ev.arguments[0] == reason and ev.get_srcComponent() == 1
        ahead = (current.sequence + 3) & 0xFFFF
        gcs.mav.send(E.MAVLink_request_event_message(1, 1, ahead, ahead))
        err = gcs.recv("RESPONSE_EVENT_ERROR", timeout=5)
        assert (err.sequence, err.target_system, err.target_component) == (ahead, 255, 190)
        assert err.reason == E.MAV_EVENT_ERROR_REASON_UNAVAILABLE
    finally:
        gcs.close()
