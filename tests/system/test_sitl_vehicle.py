"""The MAVLink vehicle on the split SITL: `sitl up` (plant and autopilot over real Zenoh) with a
pymavlink ground station on real UDP sockets. No mocks; every process is killed at the end.

Each test gets its own Zenoh port pair, vehicle name and MAVLink ports, except the one that
checks the defaults (127.0.0.1:14550), which skips when something else owns those ports.
"""
from __future__ import annotations

import math
import re
import signal
import socket
import sys
import time

import numpy as np
import pytest
from sitl_process import GroundStation, M, free_port
from test_split import spawn  # noqa: F401  (the fixture: launched processes, always killed)

from autopilot.mavlink.dialect import QP_CMD_ADDITIVE_FAULT, Mode
from quadwire.transport import free_port_pair

PY = sys.executable
HOME = (47.397742, 8.545594, 488.0)
START_TIMEOUT = 120.0   # [s] wall clock for a cold vehicle's first HEARTBEAT (numba compiling on a fresh, loaded host)


@pytest.fixture
def gcs_ports():
    return free_port(), free_port()


def sitl_up(gcs_port, api_port, *extra, speed="5", controller="ekf-lqr"):
    port = free_port_pair()
    return [PY, "-m", "gcs_tools.launcher", "up", "--speed", speed, "--controller", controller,
            "--port", str(port), "--vehicle", f"v{port}",
            "--gcs", f"127.0.0.1:{gcs_port}", "--api", f"127.0.0.1:{api_port}", "--no-log", *extra]


def _item(seq, command, e_m, n_m, alt, p2=0.0):
    lat = HOME[0] + n_m / 111_200.0
    lon = HOME[1] + e_m / (111_200.0 * math.cos(math.radians(HOME[0])))
    return M.MAVLink_mission_item_int_message(1, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command, 0, 1,
                                              0.0, p2, 0.0, math.nan, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                              alt, 0)


def _px4_main_sub(hb) -> tuple[int, int]:
    return (hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF


def _stop(up) -> int:
    up.proc.send_signal(signal.SIGINT)
    return up.wait(20)


@pytest.mark.slow
def test_split_vehicle_flies_a_mission_over_mavlink(spawn, gcs_ports):
    """Connect, read a parameter, upload take-off + 3 waypoints + land, arm in AUTO.MISSION: every
    item reached in order, landed, disarmed; then a motor fault reaches the plant over the wire."""
    gcs_port, api_port = gcs_ports
    gcs = GroundStation(gcs_port)
    up = spawn(sitl_up(gcs_port, api_port))
    try:
        t_start = time.monotonic()
        hb = gcs.connect(START_TIMEOUT)
        t_connect = time.monotonic() - t_start
        gcs.enable_failure_injection()   # as PX4's failure tests do (already 1 by default, as PX4 SITL)
        assert hb.autopilot == M.MAV_AUTOPILOT_PX4 == 12 and hb.type == M.MAV_TYPE_QUADROTOR
        assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert _px4_main_sub(hb)[0] in range(1, 9)  # a PX4 main mode
        assert not gcs.armed(hb)

        gcs.mav.param_request_read_send(1, 1, b"MPC_XY_CRUISE", -1)
        assert gcs.recv("PARAM_VALUE", lambda m: m.param_id == "MPC_XY_CRUISE").param_value == pytest.approx(5.0)

        gcs.recv("SYS_STATUS", lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK, 20)
        wps = [(4.0, 0.0, 3.0), (4.0, 4.0, 3.5), (0.0, 4.0, 3.0)]
        items = [_item(0, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 3.0)]
        items += [_item(i + 1, M.MAV_CMD_NAV_WAYPOINT, e, n, a, p2=0.5) for i, (e, n, a) in enumerate(wps)]
        items.append(_item(len(items), M.MAV_CMD_NAV_LAND, 0, 0, 0.0))
        assert gcs.upload(items).type == M.MAV_MISSION_ACCEPTED

        assert gcs.set_mode(4, 4).result == M.MAV_RESULT_ACCEPTED
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        t_armed = time.monotonic()
        hb = gcs.recv("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and gcs.armed(m))
        assert _px4_main_sub(hb) == (4, 4)  # AUTO.MISSION
        reached, positions, last_pos, in_air = [], {}, None, False
        while len(reached) < len(items):
            m = gcs.recv(["MISSION_ITEM_REACHED", "LOCAL_POSITION_NED", "EXTENDED_SYS_STATE"], timeout=30)
            if m.get_type() == "LOCAL_POSITION_NED":
                last_pos = (m.x, m.y, m.z)
            elif m.get_type() == "EXTENDED_SYS_STATE":
                in_air |= m.landed_state == M.MAV_LANDED_STATE_IN_AIR
            else:
                reached.append(m.seq)
                positions[m.seq] = last_pos
        assert reached == list(range(len(items)))
        assert in_air
        for i, (e, n, a) in enumerate(wps):
            x, y, z = positions[i + 1]
            assert math.hypot(x - n, y - e) < 0.8 and abs(-z - a) < 0.6, (i + 1, positions[i + 1])
        hb = gcs.recv("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and not gcs.armed(m), timeout=30)
        t_flown = time.monotonic() - t_armed
        assert gcs.recv("EXTENDED_SYS_STATE").landed_state == M.MAV_LANDED_STATE_ON_GROUND
        pos = gcs.recv("LOCAL_POSITION_NED")
        assert abs(pos.z) < 0.05 and math.hypot(pos.x, pos.y) < 0.8
        texts = [m.text for m in gcs.log if m.get_type() == "STATUSTEXT"]
        assert "Mission finished" in texts and "Landing detected" in texts

        # A motor fault (rotor limits are on by default): forwarded to the plant as a FAULT
        # message that sets the efficiencies and leaves the additive fault alone.
        ack = gcs.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_TYPE_SLOW, 2, 0.5)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        up.wait_line(r"\[plant\] fault: efficiency = \(1\.0, 0\.5, 1\.0, 1\.0\) from t = ", 10)
        assert up.proc.poll() is None
        print(f"split vehicle: first heartbeat {t_connect:.1f} s after start, mission flown in {t_flown:.1f} s wall")
    finally:
        gcs.close()
    assert _stop(up) == 130, up.output


# slow: one more split vehicle (~35 s under load) for what the default suite covers in parts: the
# same MAVLink command on the one-process SITL (test_mavlink_faults, against the in-process run),
# a fault forwarded to the split plant over MAVLink (the mission test above) and a timed additive
# fault over the wire (test_split.test_a_fault_for_a_given_time_acts_then_exactly).
@pytest.mark.slow
def test_paper_additive_fault_over_mavlink_reaches_the_plant_through_the_wire(spawn, gcs_ports):
    """31010 (the paper's -6 N, -10 N m, -13 N m) in the paper's plant mode: the plant applies it
    from the simulation time asked for, and the altitude dips in LOCAL_POSITION_NED."""
    gcs_port, api_port = gcs_ports
    gcs = GroundStation(gcs_port)
    up = spawn(sitl_up(gcs_port, api_port, "--no-rotor-limits"))
    try:
        gcs.connect(START_TIMEOUT)
        gcs.enable_failure_injection()
        gcs.recv("SYS_STATUS", lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK, 20)
        # Motor faults need rotor limits: the autopilot learnt from the plant that it has none.
        nack = gcs.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_TYPE_OFF, 1)
        assert nack.result == M.MAV_RESULT_UNSUPPORTED
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        ack = gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME[2] + 5.0)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        m = gcs.recv("LOCAL_POSITION_NED", lambda m: m.z < -0.02, 20)
        t_fault = round(m.time_boot_ms * 1e-3 + 10.0, 1)  # near the hover by then
        ack = gcs.command(QP_CMD_ADDITIVE_FAULT, -6.0, 0.0, -10.0, -13.0, t_fault)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        rows = []
        while not rows or rows[-1][0] < t_fault + 4.0:
            m = gcs.recv("LOCAL_POSITION_NED", timeout=10)
            t = m.time_boot_ms * 1e-3
            if t >= t_fault - 1.0:
                rows.append((t, -m.z))
        flight = np.array(rows)
    finally:
        gcs.close()
    _, line = up.wait_line(r"\[plant\] fault: dF_t = -6 N, dtau = \(0, -10, -13\) N m from t = (\d+\.\d+) s$", 5)
    assert float(line.group(1)) == pytest.approx(t_fault, abs=1e-9)
    before, after = flight[flight[:, 0] < t_fault], flight[flight[:, 0] >= t_fault]
    assert np.abs(before[:, 1] - 5.0).max() < 0.1
    dip = before[-1, 1] - after[:, 1].min()
    print(f"split vehicle, paper fault at t = {t_fault:.1f} s: altitude dip {dip:.3f} m")
    assert dip > 0.5
    assert _stop(up) == 130, up.output


def test_sitl_up_without_options_heartbeats_to_the_default_gcs_port(spawn):
    """`sitl up` (default: lockstep at 1x, vehicle mode): HEARTBEATs of a PX4 quadrotor arrive at 127.0.0.1:14550."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(("127.0.0.1", 14550))
    except OSError as e:
        sock.close()
        pytest.skip(f"127.0.0.1:14550 is owned by something else ({e}): cannot listen as the default GCS")
    for p in (7450, 7451):
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", p))
            except OSError as e:
                sock.close()
                pytest.skip(f"the default Zenoh port {p} is taken ({e}): `sitl up` without options cannot run")
    try:
        up = spawn([PY, "-m", "gcs_tools.launcher", "up"])
        sock.settimeout(1.0)
        mav = M.MAVLink(None)
        mav.robust_parsing = True
        end = time.monotonic() + START_TIMEOUT
        hb = None
        while hb is None and time.monotonic() < end and up.proc.poll() is None:
            try:
                data, addr = sock.recvfrom(4096)
            except TimeoutError:
                continue
            for msg in mav.parse_buffer(data) or []:
                if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
                    hb = msg
        assert hb is not None, up.output
        assert addr[0] == "127.0.0.1"
        assert hb.autopilot == M.MAV_AUTOPILOT_PX4 and hb.type == M.MAV_TYPE_QUADROTOR
        assert re.search(r"\[sitl\] lockstep at 1x; vehicle mode \(MAVLink: gcs 127\.0\.0\.1:14550, "
                         r"api 127\.0\.0\.1:14540\)", up.output), up.output
    finally:
        sock.close()
    assert _stop(up) == 130, up.output


def test_sitl_up_heartbeats_while_the_vehicle_boots_and_refuses_to_arm_until_it_is_warm(spawn, gcs_ports):
    """Issue 23 item 4: `sitl up`'s first HEARTBEAT comes before the vehicle is built (numba's first
    use, its kernels from the cache, the estimators and loops: 2-4 s of a 2-core host) and before
    the warm-up flight at the plant's handshake: system_status BOOT, disarmed, a PX4 quadrotor in
    its first mode (AUTO.LOITER). An arming sent at once is answered when the vehicle runs, still
    before its plant does: TEMPORARILY_REJECTED and "Arming denied: simulation paused"; the vehicle
    then heartbeats STANDBY, passes its pre-arm checks and arms.

    The API link (MAVSDK's) gets no BOOT heartbeat (session 23, PX4's MAVSDK tests: MAVSDK takes
    any HEARTBEAT as the system connected and PX4's tests upload a mission or set a parameter at
    once, unanswered for the 2-8 s of the build): its first HEARTBEAT is the running vehicle's,
    and a PARAM_REQUEST_READ sent at it is answered (MAVSDK's parameter timeout ~1.5 s with its
    retries; the plant's warm-up flight can still hold the answer a moment)."""
    gcs_port, api_port = gcs_ports
    gcs, api = GroundStation(gcs_port), GroundStation(api_port)
    up = spawn(sitl_up(gcs_port, api_port))
    try:
        hb = gcs.connect(START_TIMEOUT, booting=True)
        assert hb.system_status == M.MAV_STATE_BOOT and not gcs.armed(hb), up.output
        assert hb.autopilot == M.MAV_AUTOPILOT_PX4 and hb.type == M.MAV_TYPE_QUADROTOR
        assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and _px4_main_sub(hb) == Mode.LOITER.value
        gcs.mav.command_long_send(gcs.conn.target_system, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        first = api.connect(START_TIMEOUT, booting=True)
        assert first.system_status != M.MAV_STATE_BOOT, up.output
        api.mav.param_request_read_send(api.conn.target_system, 1, b"MPC_XY_VEL_MAX", -1)
        asked = time.monotonic()
        assert api.recv("PARAM_VALUE", lambda m: m.param_id == "MPC_XY_VEL_MAX", 10.0).param_value > 0
        print(f"API link: PARAM_VALUE {time.monotonic() - asked:.2f} s after its first HEARTBEAT")
        ack = gcs.recv("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_COMPONENT_ARM_DISARM, START_TIMEOUT)
        assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED
        assert gcs.recv("STATUSTEXT", lambda m: m.text.startswith("Arming denied"), 5).text \
            == "Arming denied: simulation paused"
        standby = gcs.recv("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and m.system_status == M.MAV_STATE_STANDBY,
                           60)
        assert not gcs.armed(standby) and _px4_main_sub(standby) == Mode.LOITER.value
        gcs.recv("SYS_STATUS", lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK, 60)
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        boot = [m for m in gcs.log if m.get_type() == "HEARTBEAT" and m.system_status == M.MAV_STATE_BOOT]
        print(f"{len(boot)} BOOT heartbeat(s) before the vehicle ran")
    finally:
        gcs.close()
        api.close()
    assert _stop(up) == 130, up.output


def test_the_split_plant_has_the_standalone_rotor_limit():
    from gcs_tools.standalone import DEFAULT_OMEGA_MAX, make_simulation
    from sitl.plant_process import VEHICLE_OMEGA_MAX, vehicle_plant

    assert VEHICLE_OMEGA_MAX == DEFAULT_OMEGA_MAX
    ours, theirs = vehicle_plant(seed=3).config, make_simulation(seed=3).plant.config
    assert ours == theirs
    assert vehicle_plant(rotor_limits=False).config == make_simulation(rotor_limits=False).plant.config
