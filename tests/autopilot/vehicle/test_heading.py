"""Heading commanded (issue 14), socket-free over pymavlink messages: DO_CONDITION_YAW across the
+-180 deg wrap, offboard yaw and yaw rate, mission item yaw and MPC_YAW_MODE, and the heading
reference's limits (MPC_YAWRAUTO_MAX / _ACC)."""
import math

import numpy as np
from mavlink_helpers import Driver, M, item_int, upload, wait_for_health

from autopilot import frames
from autopilot.control.outer_loop import YAW_HEADING, heading_step, new_outer_state, setpoints_from_virtual
from autopilot.mavlink.dialect import Mode
from quadwire.airframe import TABLE2
from quadwire.signals import S_PSI


def _hover(d, alt=3.0):
    d.run(0.5)
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].result == M.MAV_RESULT_ACCEPTED
    d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 488.0 + alt)
    d.run_until(lambda: d.vehicle.landed_state == M.MAV_LANDED_STATE_IN_AIR, 20)


def _yaw_deg(d) -> float:
    """Measured NED yaw [deg] in (-180, 180]."""
    return math.degrees(frames.yaw_ned_from_psi(float(d.vehicle.status.sample[S_PSI])))


def _run_recording(d, seconds):
    """Run and return the measured core psi [rad] (continuous) and the reference every 10 ms."""
    psi, ref = [], []
    for _ in range(int(round(seconds / 0.01))):
        d.run(0.01)
        psi.append(float(d.vehicle.status.sample[S_PSI]))
        ref.append(d.vehicle.controller.fc.heading)
    return np.array(psi), np.array(ref)


def _angle_diff_deg(a, b) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def test_condition_yaw_turns_the_short_way_across_the_wrap():
    d = Driver()
    _hover(d)
    assert d.command(M.MAV_CMD_CONDITION_YAW, 170, 0, 0, 0)[0].result == M.MAV_RESULT_ACCEPTED
    d.run(8.0)
    assert _angle_diff_deg(_yaw_deg(d), 170.0) < 2.0
    # -170 deg (190): 20 deg clockwise through 180, not 340 back
    assert d.command(M.MAV_CMD_CONDITION_YAW, 190, 0, 0, 0)[0].result == M.MAV_RESULT_ACCEPTED
    psi, ref = _run_recording(d, 5.0)
    travelled = math.degrees(np.sum(np.abs(np.diff(ref))))
    assert 19.0 < travelled < 21.0
    assert np.max(np.abs(np.diff(psi))) < math.radians(2.0)  # continuous: no 2 pi step
    assert np.max(np.abs(psi - ref)) < math.radians(5.0)
    assert _angle_diff_deg(_yaw_deg(d), -170.0) < 2.0
    # rate and acceleration limits of the reference (MPC_YAWRAUTO_MAX 45 deg/s, _ACC 20 deg/s^2)
    rate = np.diff(ref) / 0.01
    assert np.max(np.abs(rate)) <= math.radians(45.0) + 1e-9
    assert np.max(np.abs(np.diff(rate) / 0.01)) <= math.radians(20.0) * 1.001
    # relative, counter-clockwise 30 deg, slower than the default rate
    assert d.command(M.MAV_CMD_CONDITION_YAW, 30, 10, -1, 1)[0].result == M.MAV_RESULT_ACCEPTED
    psi, ref = _run_recording(d, 6.0)
    assert np.max(np.abs(np.diff(ref))) / 0.01 <= math.radians(10.0) + 1e-9
    assert _angle_diff_deg(_yaw_deg(d), -200.0) < 2.0
    print(f"heading after 170 -> -170 -> 30 ccw: {_yaw_deg(d):.1f} deg (20 deg turn measured {travelled:.1f})")
    # refused with a bad direction
    assert d.command(M.MAV_CMD_CONDITION_YAW, 10, 0, 3, 0)[0].result == M.MAV_RESULT_DENIED


def test_offboard_yaw_and_yaw_rate():
    d = Driver({"COM_OF_LOSS_T": 0.5})
    _hover(d)
    pos_yaw = 0b100111111000   # position + yaw (yaw rate ignored)
    pos_rate = 0b010111111000  # position + yaw rate (yaw ignored)

    def target(mask, yaw=0.0, yaw_rate=0.0):
        return M.MAVLink_set_position_target_local_ned_message(0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, 0.0, 0.0, -3.0,
                                                                0, 0, 0, 0, 0, 0, yaw, yaw_rate)
    d.send(target(pos_yaw, math.radians(-45.0)))
    assert d.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)[0].result == M.MAV_RESULT_ACCEPTED
    for _ in range(100):
        d.send(target(pos_yaw, math.radians(-45.0)))
        d.run(0.05)
    assert _angle_diff_deg(_yaw_deg(d), -45.0) < 3.0
    # yaw rate 20 deg/s clockwise (NED positive) for 3 s
    for _ in range(20):
        d.send(target(pos_rate, yaw_rate=math.radians(20.0)))
        d.run(0.05)
    y0, t0 = _yaw_deg(d), d.t
    for _ in range(40):
        d.send(target(pos_rate, yaw_rate=math.radians(20.0)))
        d.run(0.05)
    rate = ((_yaw_deg(d) - y0 + 180.0) % 360.0 - 180.0) / (d.t - t0)
    assert 18.0 < rate < 22.0
    print(f"offboard yaw: -45 deg reached; yaw rate 20 deg/s flown at {rate:.1f} deg/s")


def test_mission_item_yaw_and_facing_the_waypoint():
    d = Driver()
    d.run(0.1)
    o = d.vehicle.origin
    items = [item_int(0, *o.to_global(0, 0, 0)[:2], 3.0, command=M.MAV_CMD_NAV_TAKEOFF),
             item_int(1, *o.to_global(0, 8.0, 0)[:2], 3.0),              # 8 m north, yaw NaN: face it
             item_int(2, *o.to_global(6.0, 8.0, 0)[:2], 3.0, p4=-120.0)]  # then 6 m east, yaw -120 deg
    assert upload(d, items)[-1].type == M.MAV_MISSION_ACCEPTED
    d.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 4)
    wait_for_health(d)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.run_until(lambda: 1 in d.vehicle.reached, 40)
    at_wp1 = _yaw_deg(d)
    assert _angle_diff_deg(at_wp1, 0.0) < 5.0  # faced north on the way
    d.run_until(lambda: 2 in d.vehicle.reached, 40)
    d.run(1.0)
    assert _angle_diff_deg(_yaw_deg(d), -120.0) < 5.0
    assert d.vehicle.mode == Mode.LOITER   # PX4 holds after a finished mission
    print(f"mission yaw: {at_wp1:.1f} deg at item 1 (towards it), {_yaw_deg(d):.1f} deg at item 2 (-120)")


def test_keep_heading_mode_and_reposition_yaw():
    d = Driver({"MPC_YAW_MODE": 1})
    _hover(d)
    y0 = _yaw_deg(d)
    d.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, *d.vehicle.origin.to_global(0.0, 6.0, 0)[:2], 491.0)
    d.run(8.0)
    assert _angle_diff_deg(_yaw_deg(d), y0) < 3.0  # NaN yaw keeps the heading
    lat, lon, _ = d.vehicle.origin.to_global(0.0, 0.0, 0)
    d.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.radians(90.0), lat, lon, 491.0)  # rad, as PX4
    d.run(8.0)
    assert _angle_diff_deg(_yaw_deg(d), 90.0) < 3.0


def test_conversion_rotates_into_the_heading_and_the_reference_stays_on_the_measured_branch():
    # (10) with psi_d inverts eq. (2) at small angles: the commanded acceleration comes back
    u1, u2, psi = 0.3, -0.2, 2.5
    _, phi, theta, _ = setpoints_from_virtual(u1, u2, 0.0, TABLE2.m, TABLE2.g, 0.1, psi)
    a_x = (theta * math.cos(psi) + phi * math.sin(psi)) * TABLE2.g
    a_y = (theta * math.sin(psi) - phi * math.cos(psi)) * TABLE2.g
    assert abs(a_x - u1) < 1e-12 and abs(a_y - u2) < 1e-12
    # a reference on another branch than the measured psi moves by whole turns, its target with it
    o = new_outer_state(0.01, TABLE2.m, TABLE2.g)[0]
    o["yaw_mode"], o["yaw_rate_max"], o["yaw_acc_max"] = YAW_HEADING, 0.8, 0.35
    o["psi_ref"] = o["psi_sp"] = 0.1
    heading_step(o, 0.1 + 4.0 * math.pi)   # the record from Python: its fields written in place
    assert abs(o["psi_ref"] - (0.1 + 4.0 * math.pi)) < 1e-12 and o["psi_sp"] == o["psi_ref"]
    assert o["psi_rate"] == 0.0
