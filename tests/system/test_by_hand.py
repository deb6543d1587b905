"""What flying the vehicle by hand found (issue 26), each against what PX4 does.

Socket-free flights (simulation time) for the take-off and the legs; one SITL server (module
fixture, flight logs on) for the real clients: pymavlink, MAVSDK 3.x (mission_raw, param,
offboard, geofence, telemetry) and a raw UDP peer.
"""
import asyncio
import calendar
import math
import os
import socket
import struct
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from mavlink_helpers import Driver, item_int, upload
from sitl_process import REPO, START_TIMEOUT, GroundStation, M, standalone

from autopilot import parameters as P
from autopilot.control.trajectories import (
    BernsteinSegment,
    KinematicLimits,
    LinearSegment,
    Trajectory,
    cruise_segments,
    segment_peaks,
)
from quadwire.signals import S_PHI, S_THETA

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # the package's notice that 4.x is a different binding
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk.mission_raw import MissionItem as RawItem
    from mavsdk.offboard import VelocityBodyYawspeed
    from mavsdk.param import ParamError
    from mavsdk_helpers import first as _first
    from test_mavlink_mavsdk import _connect  # MAVSDK's connection helper


def _tilt_deg(d) -> float:
    s = d.vehicle.status.sample
    return math.degrees(math.acos(math.cos(s[S_PHI]) * math.cos(s[S_THETA])))


def _hover(d, alt=5.0):
    d.run(0.5)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 488.0 + alt)
    d.run_until(lambda: d.vehicle.landed_state == M.MAV_LANDED_STATE_IN_AIR, 30)
    d.run(1.0)


# -- 1. a take-off to a point 58 m away climbs vertically first ----------------------------------
@pytest.mark.parametrize("ctrl", [1, 0], ids=["ekf_lqr", "lmi"])
def test_takeoff_to_a_far_point_climbs_vertically_then_flies(ctrl):
    d = Driver({"QP_CTRL": ctrl})
    d.run(0.5)
    lat, lon, _ = d.vehicle.origin.to_global(0.0, 58.0, 0.0)
    upload(d, [item_int(0, lat, lon, 10.0, command=M.MAV_CMD_NAV_TAKEOFF), item_int(1, lat, lon, 10.0)])
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.command(M.MAV_CMD_MISSION_START, 0, 0)
    below_1m, below_9m, tilt = 0.0, 0.0, 0.0
    while 0 not in d.vehicle.navigator.missions.reached:
        assert d.t < 80, "take-off item not reached"
        d.run(0.02)
        x, y, z = d.vehicle.status.position
        if z < 1.0:
            below_1m = max(below_1m, math.hypot(x, y))
        if z < 9.0:
            below_9m = max(below_9m, math.hypot(x, y))
        tilt = max(tilt, _tilt_deg(d))
    # Issue 26: 5.7 m horizontally below 1 m, 80.8 deg of tilt (EKF-LQR, split host).
    assert below_1m < 0.05 and below_9m < 0.1
    assert tilt < 20.0
    assert math.hypot(x, y - 58.0) < 1.0 and abs(z - 10.0) < 0.5


# -- 4. legs accelerate to cruise within the limits and hold it ----------------------------------
LIMITS = KinematicLimits(2.0, 1.5, 1.0, 2.0, 2.0, 1.0, 4.0, 4.0)


@pytest.mark.parametrize("end", [(0.0, 30.0, 0.0), (40.0, -30.0, 3.0), (0.0, 0.0, -8.0), (0.0, 2.0, 0.0)])
def test_cruise_leg_is_within_the_limits_and_holds_the_cruise_speed(end):
    segs = cruise_segments(0.0, (0.0, 0.0, 10.0), np.add(end, (0.0, 0.0, 10.0)), LIMITS)
    traj = Trajectory(segs)
    t = np.linspace(traj.t_start, traj.t_end - 1e-9, 20001)
    d = traj.evaluate(t, 3)
    v_xy = np.hypot(d[1][:, 0], d[1][:, 1])
    a_xy = np.hypot(d[2][:, 0], d[2][:, 1])
    assert v_xy.max() <= LIMITS.v_xy * (1 + 1e-6)
    assert d[1][:, 2].max() <= LIMITS.v_up * (1 + 1e-6) and -d[1][:, 2].min() <= LIMITS.v_dn * (1 + 1e-6)
    assert a_xy.max() <= LIMITS.a_xy * (1 + 1e-4)
    assert np.abs(d[2][:, 2]).max() <= min(LIMITS.a_up, LIMITS.a_dn) * (1 + 1e-4)
    assert np.hypot(d[3][:, 0], d[3][:, 1]).max() <= LIMITS.j_xy * (1 + 1e-4)
    np.testing.assert_allclose(traj.end_point, np.add(end, (0.0, 0.0, 10.0)), atol=1e-9)
    np.testing.assert_allclose(d[1][-1], 0.0, atol=1e-6)
    # Continuous through the junctions (position, velocity, acceleration).
    for k in range(3):
        assert np.abs(np.diff(d[k], axis=0)).max() < 0.01
    D = float(np.linalg.norm(end))
    if D >= 30.0:
        # A long leg cruises: a LinearSegment at the largest speed the direction allows.
        assert any(isinstance(s, LinearSegment) for s in segs)
        u = np.asarray(end) / D
        v_c = min(LIMITS.v_xy / math.hypot(u[0], u[1]) if math.hypot(u[0], u[1]) else math.inf,
                  (LIMITS.v_up / u[2]) if u[2] > 0 else (LIMITS.v_dn / -u[2]) if u[2] < 0 else math.inf)
        cruise = next(s for s in segs if isinstance(s, LinearSegment))
        assert float(np.linalg.norm(cruise.velocity)) == pytest.approx(v_c)
        # The whole leg takes about D / v_c plus one acceleration time.
        # Accelerating covers 5/9 of v_c T_a (the velocity's Bernstein coefficients 0,0,0,0,0,
        # v_c,...), braking the same: D / v_c + (8/9) T_a in all.
        accel = segs[0].t1 - segs[0].t0
        assert traj.t_end == pytest.approx(D / v_c + 8.0 / 9.0 * accel, rel=1e-6)


def test_the_acceleration_segment_is_one_degree_9_segment_within_its_limits():
    seg = cruise_segments(0.0, (0, 0, 0), (0, 30, 0), LIMITS)[0]
    assert isinstance(seg, BernsteinSegment)
    pk = segment_peaks(seg.coeffs, seg.t1 - seg.t0)
    assert pk[0] == pytest.approx(2.0) and max(pk[3] / 2.0, pk[6] / 4.0) == pytest.approx(1.0, abs=2e-3)


def _goto(d, north_m):
    lat, lon, _ = d.vehicle.origin.to_global(0.0, north_m, 5.0)
    d.send(M.MAVLink_command_int_message(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION,
                                         0, 0, -1, 0, 0, math.nan, int(round(lat * 1e7)),
                                         int(round(lon * 1e7)), 5.0))


def test_goto_30_m_accelerates_to_cruise_and_arrives_in_half_the_old_time():
    # Issue 26's cruise speed, 2 m/s (the default is PX4's 5 m/s since issue 20: a 30 m go-to's
    # degree-9 speed-up and brake need 34 m to reach it, so the leg has no cruise to hold).
    d = Driver({"QP_CTRL": 1, "MPC_XY_CRUISE": 2.0})
    _hover(d)
    _goto(d, 30.0)
    t0, peak, y3 = d.t, 0.0, None
    while math.hypot(d.vehicle.status.position[0], d.vehicle.status.position[1] - 30.0) > 0.5:
        assert d.t - t0 < 25.0, "30 m go-to took longer than 25 s (issue 26: 32 s)"
        d.run(0.05)
        peak = max(peak, math.hypot(*d.vehicle.status.velocity[:2]))
        if y3 is None and d.t - t0 >= 3.0:
            y3 = d.vehicle.status.position[1]
    # Issue 26: 1 cm in the first 3 s, 32 s in all; cruise MPC_XY_CRUISE = 2 m/s.
    assert y3 > 2.0
    assert d.t - t0 < 18.0
    assert 1.9 < peak < 2.0 * 1.35
    ref = d.vehicle.navigator.traj
    assert any(isinstance(s, LinearSegment) for s in ref.segments)


def test_the_paper_tuning_keeps_the_paper_one_segment_legs():
    d = Driver({"QP_CTRL": 1, "QP_TUNING": 0})
    _hover(d)
    _goto(d, 30.0)
    segs = d.vehicle.navigator.traj.segments
    assert len(segs) == 1 and isinstance(segs[0], BernsteinSegment)
    g = segs[0].coeffs
    np.testing.assert_array_equal(g[:5], np.broadcast_to(g[0], (5, 3)))   # the paper's 5/5 rule
    np.testing.assert_array_equal(g[5:], np.broadcast_to(g[9], (5, 3)))


# -- the SITL server the real clients share -------------------------------------------------------
@pytest.fixture(scope="module")
def sitl(tmp_path_factory):
    log_dir = tmp_path_factory.mktemp("logs")
    # 2x: a 5x vehicle on a loaded machine answers MAVSDK's commands past its timeouts.
    with standalone("--log-dir", str(log_dir), speed=2.0) as (proc, gcs_port, api_port):
        gcs = GroundStation(gcs_port)
        try:
            gcs.recv("HEARTBEAT", timeout=START_TIMEOUT)
            yield {"proc": proc, "gcs": gcs, "gcs_port": gcs_port, "api_port": api_port, "log_dir": log_dir}
        finally:
            gcs.close()


def _with_drone(api_port, body):
    """Run `body(drone)` with a MAVSDK System of its own; its mavsdk_server is stopped after,
    so the next test's server is the only one on the API port."""
    async def run():
        drone = await _connect(api_port)
        try:
            return await body(drone)
        finally:
            drone._stop_mavsdk_server()
    return asyncio.run(run())


def _raw_item(seq, origin, e, n, alt, command=M.MAV_CMD_NAV_WAYPOINT):
    lat, lon, _ = origin
    lat += n / 111_200.0
    lon += e / (111_200.0 * math.cos(math.radians(origin[0])))
    return RawItem(seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command, int(seq == 0), 1, 0.0, 0.5, 0.0,
                   math.nan, int(round(lat * 1e7)), int(round(lon * 1e7)), alt, M.MAV_MISSION_TYPE_MISSION)


# -- 2. a new mission upload starts again at item 0 (MAVSDK mission_raw) --------------------------
async def _two_missions(drone):
    await _first(drone.telemetry.health(), lambda h: h.is_armable and h.is_home_position_ok, 30)
    o = await drone.telemetry.get_gps_global_origin()
    origin = (o.latitude_deg, o.longitude_deg, o.altitude_m)
    first = [_raw_item(0, origin, 0, 0, 3.0), _raw_item(1, origin, 2, 0, 3.0), _raw_item(2, origin, 2, 2, 3.0),
             _raw_item(3, origin, 0, 2, 3.0)]
    await drone.mission_raw.upload_mission(first)
    await drone.action.arm()
    await drone.mission_raw.start_mission()
    await _first(drone.mission_raw.mission_progress(), lambda p: p.total == 4 and p.current == 4, 90)
    # Item 0 at 4 m, item 1 at 3 m: issue 26's vehicle kept the current item (3, then 1 of 2)
    # and flew item 1 only (MAVSDK's progress pairs its own last item with the new total, so
    # the flight itself is what shows it).
    second = [_raw_item(0, origin, 0, 0, 4.0), _raw_item(1, origin, 3, 0, 3.0)]
    await drone.mission_raw.upload_mission(second)
    await drone.mission_raw.start_mission()
    pos = await _first(drone.telemetry.position(), lambda p: p.relative_altitude_m > 3.7, 30)
    await _first(drone.mission_raw.mission_progress(), lambda p: p.total == 2 and p.current == 2, 60)
    await drone.action.land()
    await _first(drone.telemetry.in_air(), lambda x: not x, 60)
    await _first(drone.telemetry.armed(), lambda a: not a, 30)
    return pos


@pytest.mark.slow
def test_mavsdk_mission_raw_second_upload_starts_at_item_0(sitl):
    _with_drone(sitl["api_port"], _two_missions)


def test_pymavlink_upload_resets_mission_current(sitl):
    gcs = sitl["gcs"]
    gcs.drain()
    gcs.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
                              0, 0, 0, 0, 0, 0)
    origin = gcs.recv("GPS_GLOBAL_ORIGIN", timeout=20)
    lat, lon = origin.latitude * 1e-7, origin.longitude * 1e-7
    gcs.mav.mission_count_send(1, 1, 3, M.MAV_MISSION_TYPE_MISSION)
    for seq in range(3):
        req = gcs.recv("MISSION_REQUEST_INT", timeout=10)
        assert req.seq == seq
        gcs.mav.send(item_int(seq, lat + seq * 1e-5, lon, 3.0))
    assert gcs.recv("MISSION_ACK", timeout=10).type == M.MAV_MISSION_ACCEPTED
    gcs.mav.mission_set_current_send(1, 1, 2)
    gcs.recv("MISSION_CURRENT", lambda m: m.seq == 2, timeout=10)
    gcs.mav.mission_count_send(1, 1, 2, M.MAV_MISSION_TYPE_MISSION)
    for seq in range(2):
        gcs.recv("MISSION_REQUEST_INT", timeout=10)
        gcs.mav.send(item_int(seq, lat, lon + seq * 1e-5, 3.0))
    assert gcs.recv("MISSION_ACK", timeout=10).type == M.MAV_MISSION_ACCEPTED
    cur = gcs.recv("MISSION_CURRENT", lambda m: m.total == 2, timeout=10)
    assert cur.seq == 0


# -- 3. a PARAM_SET of the wrong type or out of range: refused, answered, not applied ------------
async def _params(drone):
    assert await drone.param.get_param_int("QP_CTRL") == 1
    with pytest.raises(ParamError) as err:
        await drone.param.set_param_float("QP_CTRL", 0.0)     # QP_CTRL is INT32
    assert err.value._result.result.name == "WRONG_TYPE"
    assert await drone.param.get_param_int("QP_CTRL") == 1   # issue 26: it was applied
    before = await drone.param.get_param_float("MPC_XY_CRUISE")
    t0 = time.monotonic()
    with pytest.raises(ParamError):
        await drone.param.set_param_float("MPC_XY_CRUISE", 99.0)
    failed_after = time.monotonic() - t0
    assert await drone.param.get_param_float("MPC_XY_CRUISE") == before
    await drone.param.set_param_float("MPC_XY_CRUISE", before)   # a valid set still works
    return failed_after


def test_mavsdk_param_wrong_type_and_out_of_range_fail_cleanly(sitl):
    failed_after = _with_drone(sitl["api_port"], _params)
    # Answered with the unchanged value each time: MAVSDK gives up after its retries at once,
    # not after its timeouts.
    assert failed_after < 2.0


def test_pymavlink_param_set_wrong_type_is_answered_with_the_unchanged_value(sitl):
    gcs = sitl["gcs"]
    gcs.drain()
    gcs.mav.param_set_send(1, 1, b"QP_CTRL", 0.0, M.MAV_PARAM_TYPE_REAL32)
    v = gcs.recv("PARAM_VALUE", lambda m: m.param_id == "QP_CTRL", timeout=10)
    assert v.param_type == M.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", v.param_value))[0] == 1
    assert "mismatch" in gcs.recv("STATUSTEXT", lambda m: "QP_CTRL" in m.text, timeout=10).text
    gcs.mav.param_set_send(1, 1, b"MPC_XY_CRUISE", 99.0, M.MAV_PARAM_TYPE_REAL32)
    v = gcs.recv("PARAM_VALUE", lambda m: m.param_id == "MPC_XY_CRUISE", timeout=10)
    assert v.param_value == pytest.approx(P.MPC_XY_CRUISE.default)  # unchanged (5 m/s since the fly-through merge)
    assert "outside" in gcs.recv("STATUSTEXT", lambda m: "MPC_XY_CRUISE" in m.text, timeout=10).text


# -- 5. offboard in the body frame, clear_geofence, the origin, the .tlog, a raw UDP peer ---------
async def _body_velocity_and_services(drone):
    origin = await asyncio.wait_for(drone.telemetry.get_gps_global_origin(), 10)
    assert origin.latitude_deg == pytest.approx(47.397742, abs=1e-4)
    await drone.geofence.clear_geofence()                  # issue 26: UNSUPPORTED
    await _first(drone.telemetry.health(), lambda h: h.is_armable, 30)
    await drone.action.set_takeoff_altitude(3.0)
    await drone.action.arm()
    await drone.action.takeoff()
    await _first(drone.telemetry.position(), lambda p: p.relative_altitude_m > 2.8, 30)
    await _first(drone.telemetry.flight_mode(), lambda m: m.name == "HOLD", 20)
    heading = (await _first(drone.telemetry.heading(), lambda h: True, 5)).heading_deg
    start = await _first(drone.telemetry.position_velocity_ned(), lambda p: True, 5)
    await drone.offboard.set_velocity_body(VelocityBodyYawspeed(1.0, 0.0, 0.0, 0.0))
    await drone.offboard.start()
    for _ in range(60):                                      # 6 s wall = 12 s of simulation
        await drone.offboard.set_velocity_body(VelocityBodyYawspeed(1.0, 0.0, 0.0, 0.0))
        await asyncio.sleep(0.1)
    now = await _first(drone.telemetry.position_velocity_ned(), lambda p: True, 5)
    mode = await _first(drone.telemetry.flight_mode(), lambda m: True, 5)
    dn = now.position.north_m - start.position.north_m
    de = now.position.east_m - start.position.east_m
    await drone.offboard.stop()
    await drone.action.land()
    await _first(drone.telemetry.in_air(), lambda x: not x, 60)
    await _first(drone.telemetry.armed(), lambda a: not a, 30)
    return heading, dn, de, mode.name


@pytest.mark.slow
def test_mavsdk_velocity_body_clear_geofence_and_origin(sitl):
    heading, dn, de, mode = _with_drone(sitl["api_port"], _body_velocity_and_services)
    assert mode == "OFFBOARD"                              # issue 26: refused, offboard-loss failsafe
    moved = math.hypot(dn, de)
    assert moved > 5.0
    # Forward is where the nose points (NED heading from North, clockwise).
    assert math.degrees(math.atan2(de, dn)) == pytest.approx(heading, abs=10.0)


def test_mavlink_clear_all_fence_rally_all_accepted(sitl):
    gcs = sitl["gcs"]
    gcs.drain()
    for kind in (M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY, M.MAV_MISSION_TYPE_ALL):
        gcs.mav.mission_clear_all_send(1, 1, kind)
        ack = gcs.recv("MISSION_ACK", lambda m, k=kind: m.mission_type == k, timeout=10)
        assert ack.type == M.MAV_MISSION_ACCEPTED


def test_raw_udp_peer_on_another_port_gets_replies_and_the_gcs_too(sitl):
    """A second peer on the GCS link (a raw socket, as a script or a second GCS) is answered at
    once, while the GCS keeps its stream; after it left, the GCS's own request is answered at
    once (its reply, not a heartbeat queued before: the clean-clone LOG_ENTRY failure)."""
    gcs = sitl["gcs"]
    gcs.drain()
    gcs.recv("HEARTBEAT", timeout=10)
    vehicle = next(iter(gcs.conn.clients))   # the vehicle's GCS-link address
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.bind(("127.0.0.1", 0))
    raw.settimeout(0.5)
    tx = M.MAVLink(None, srcSystem=250, srcComponent=190)
    rx = M.MAVLink(None)
    try:
        got = []
        t0 = time.monotonic()
        while not any(m.get_type() == "PARAM_VALUE" for m in got) and time.monotonic() < t0 + 15:
            raw.sendto(tx.param_request_read_encode(1, 1, b"MPC_XY_CRUISE", -1).pack(tx), vehicle)
            try:
                got.extend(rx.parse_buffer(raw.recv(65535)) or [])
            except TimeoutError:
                pass
        answered = time.monotonic() - t0
        assert any(m.get_type() == "PARAM_VALUE" and m.param_id == "MPC_XY_CRUISE" for m in got)
        assert answered < 2.5  # not after the GCS's 3 s of silence (the one-partner rule)
    finally:
        raw.close()
    gcs.drain()
    gcs.mav.param_request_read_send(1, 1, b"MPC_XY_CRUISE", -1)
    t0 = time.monotonic()
    assert gcs.recv("PARAM_VALUE", lambda m: m.param_id == "MPC_XY_CRUISE", timeout=10)
    assert time.monotonic() - t0 < 2.0


@pytest.mark.slow
def test_tlog_has_each_statustext_and_item_reached_once_and_log_entry_time_is_the_opening(sitl):
    # After the flights above (at least one log closed).
    from pymavlink import mavutil
    logs = sorted(Path(sitl["log_dir"]).rglob("*.tlog"))
    assert logs
    texts, reached = [], []
    for log in logs:
        mlog = mavutil.mavlink_connection(str(log), dialect="common")
        while (m := mlog.recv_match(type=["STATUSTEXT", "MISSION_ITEM_REACHED"])) is not None:
            if m.get_srcSystem() != 1:
                continue
            (texts if m.get_type() == "STATUSTEXT" else reached).append(
                (round(m._timestamp, 3), m.text if m.get_type() == "STATUSTEXT" else m.seq))
        mlog.close()
    assert texts and reached
    assert len(texts) == len(set(texts)), "a STATUSTEXT logged twice"
    assert len(reached) == len(set(reached)), "a MISSION_ITEM_REACHED logged twice"
    # LOG_ENTRY: time_utc when the log opened (its PX4-style name), not when it closed.
    gcs = sitl["gcs"]
    gcs.drain()
    gcs.mav.log_request_list_send(1, 1, 0, 0xFFFF)
    entry = gcs.recv("LOG_ENTRY", timeout=10)
    name = sorted(Path(sitl["log_dir"]).rglob("*.*"), key=lambda p: (p.parent.name, p.name))[0]
    opened = calendar.timegm(time.strptime(f"{name.parent.name} {name.stem[:8]}", "%Y-%m-%d %H_%M_%S"))
    assert entry.time_utc == pytest.approx(opened, abs=1)
    assert entry.time_utc < name.stat().st_mtime - 1


# -- 5. `gcs scenario run NAME` ------------------------------------------------------------------
@pytest.mark.slow
def test_scenario_run_accepts_a_shipped_name():
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    out = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "scenario", "run", "takeoff_hover_land", "-q"],
                         cwd="/tmp", env=env, capture_output=True, text=True, timeout=120)
    assert "takeoff_hover_land" in out.stdout and "1 runs" in out.stdout, out.stderr
