"""A vehicle that boots without a GNSS fix (PX4 SIH's SIM_GPS_USED 0) and with a start heading, as
PX4's CI boots it for test_home_yaw_captured_when_local_position_invalid (one process,
`make_simulation`, simulation time): SIM_GPS_USED acts at runtime on the plant's receiver,
EKF2_SENS_EN's bit 0 stops the EKF fusing the GNSS, and home is set once the GNSS is usable,
with the heading then, while the local position stays invalid. The default vehicle (a fix at
boot) keeps its boot home."""
from __future__ import annotations

import math
import struct

import pytest
from mavlink_helpers import Driver, M, hover

from autopilot.estimation import ekf as E

GNSS_REQ_TIME_S = 10.0
"""PX4's GNSS_REQ_TIME default [s]: how long the GNSS passes its checks before home is set from it."""

HEADING = 135.0
"""PX4's CI start heading for that test (PX4_HOME_YAW 2.3562 rad) [deg]."""


def _int_bits(v: int) -> float:
    """An INT32 parameter value as PX4 carries it in PARAM_SET (its bytes in the float)."""
    return struct.unpack("<f", struct.pack("<i", v))[0]


def set_int(d: Driver, name: str, value: int) -> list:
    return d.send(M.MAVLink_param_set_message(1, 1, name.encode(), _int_bits(value), M.MAV_PARAM_TYPE_INT32))


def said(replies) -> str:
    """The STATUSTEXTs of `replies`, chunks joined."""
    return "".join(m.text for m in replies if m.get_type() == "STATUSTEXT")


def yaw_deg(q) -> float:
    return math.degrees(math.atan2(2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] ** 2 + q[3] ** 2)))


def angle_diff_deg(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def request_home(d: Driver) -> list:
    return d.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)


@pytest.fixture(scope="module")
def no_fix():
    """Booted with no fix and heading 135 deg, 10 s on the ground (the PX4 test's first sleep)."""
    d = Driver(params={"QP_NAV_SRC": 1}, heading_deg=HEADING, gnss_satellites=0)
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GPS_RAW_INT, 1e5)
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e5)
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ESTIMATOR_STATUS, 1e5)
    d.run(10.0)
    return d


def test_no_fix_at_boot_no_home_and_no_local_position(no_fix):
    d = no_fix
    gps = d.of_type("GPS_RAW_INT")[-1]
    assert (gps.fix_type, gps.satellites_visible) == (0, 0)   # PX4 SIH: sensor_gps.fix_type 0, as sent
    assert d.of_type("HOME_POSITION") == [] and not d.vehicle.status.home_valid
    ack = request_home(d)
    assert ack[0].result == M.MAV_RESULT_DENIED and "no home position yet" in d.texts()[-1]
    assert d.of_type("LOCAL_POSITION_NED") == []
    v = d.vehicle.status.estimate_validity
    assert not v.xy_valid and v.z_valid and v.heading_valid
    assert angle_diff_deg(math.degrees(d.of_type("ATTITUDE")[-1].yaw), HEADING) < 1.0   # the start heading
    yaw_ekf = math.degrees(E.euler(d.vehicle.navigation.ekf.x)[2])
    assert angle_diff_deg(yaw_ekf, HEADING) < 3.0   # the EKF aligned its yaw on the magnetometer
    # Without a fix the EKF holds its fake position (EKF2's), so it does not run off (it did at tens of m/s)
    assert max(abs(c) for c in d.vehicle.navigation.ekf.velocity) < 0.2
    assert d.vehicle.navigation.ekf.st["fake_pos"] == 1.0
    flags = d.of_type("ESTIMATOR_STATUS")[-1].flags
    assert flags & M.ESTIMATOR_CONST_POS_MODE and not flags & M.ESTIMATOR_POS_HORIZ_ABS


def test_home_from_the_gnss_once_usable_with_the_heading_while_lpos_stays_invalid(no_fix):
    d = no_fix
    assert set_int(d, "EKF2_SENS_EN", 8191 & ~1)[0].get_type() == "PARAM_VALUE"
    assert d.vehicle.params["EKF2_SENS_EN"] == 8190
    set_int(d, "SIM_GPS_USED", 10)
    t_fix = d.t
    d.run(1.0)
    gps = d.of_type("GPS_RAW_INT")[-1]
    assert (gps.fix_type, gps.satellites_visible) == (M.GPS_FIX_TYPE_3D_FIX, 10)
    assert d.of_type("HOME_POSITION") == []   # not before the GNSS passed its checks for GNSS_REQ_TIME
    d.run_until(lambda: d.of_type("HOME_POSITION"), 15.0)
    waited = d.t - t_fix
    assert GNSS_REQ_TIME_S < waited < GNSS_REQ_TIME_S + 0.5   # the fix's latency (0.1 s) and a boundary
    home = d.of_type("HOME_POSITION")[-1]
    assert angle_diff_deg(yaw_deg(home.q), HEADING) < 1.0
    assert abs(home.x) < 0.2 and abs(home.y) < 0.2 and home.latitude == pytest.approx(473977420, abs=20)
    assert request_home(d)[0].result == M.MAV_RESULT_ACCEPTED
    d.run(6.0)   # past EKF2_NOAID_TOUT: the EKF still fuses no GNSS
    assert d.of_type("LOCAL_POSITION_NED") == [] and not d.vehicle.status.estimate_validity.xy_valid
    homes = d.of_type("HOME_POSITION")   # on change, requested, then streamed: home set once
    assert len(homes) >= 3 and {(h.x, h.y, tuple(h.q), h.time_usec) for h in homes} == {
        (home.x, home.y, tuple(home.q), home.time_usec)}


def test_sim_gps_used_at_runtime_and_ekf2_sens_en_on_the_default_vehicle():
    """The default vehicle (10 satellites at boot) has its boot home at once; SIM_GPS_USED 3 takes
    the fix away (3D from 4), 10 gives it back; EKF2_SENS_EN bit 0 off: the GNSS is no longer
    fused, local position invalid after EKF2_NOAID_TOUT, LOCAL_POSITION_NED stops; on again: valid.
    Another bit of EKF2_SENS_EN is refused, as is SIM_GPS_USED without raw sensors."""
    d = Driver(params={"QP_NAV_SRC": 1})
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GPS_RAW_INT, 1e5)
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e5)
    d.run(2.0)
    assert request_home(d)[0].result == M.MAV_RESULT_ACCEPTED
    home = d.of_type("HOME_POSITION")[-1]
    assert (home.x, home.y, home.z) == (0.0, 0.0, 0.0) and angle_diff_deg(yaw_deg(home.q), 90.0) < 1.0
    set_int(d, "SIM_GPS_USED", 3)
    d.run(0.5)
    gps = d.of_type("GPS_RAW_INT")[-1]
    assert (gps.fix_type, gps.satellites_visible) == (0, 3)   # no fix, the count still reported (PX4 SIH)
    set_int(d, "SIM_GPS_USED", 10)
    d.run(0.5)
    gps = d.of_type("GPS_RAW_INT")[-1]
    assert (gps.fix_type, gps.satellites_visible) == (M.GPS_FIX_TYPE_3D_FIX, 10)
    assert d.vehicle.status.estimate_validity.xy_valid
    set_int(d, "EKF2_SENS_EN", 8190)
    t_off = d.t
    d.run_until(lambda: not d.vehicle.status.estimate_validity.xy_valid, 8.0)
    assert 4.5 < d.t - t_off < 5.5   # EKF2_NOAID_TOUT after the last fix fused
    n = len(d.of_type("LOCAL_POSITION_NED"))
    d.run(0.5)
    assert len(d.of_type("LOCAL_POSITION_NED")) == n
    set_int(d, "EKF2_SENS_EN", 8191)
    d.run_until(lambda: d.vehicle.status.estimate_validity.xy_valid, 1.0)
    refused = set_int(d, "EKF2_SENS_EN", 8191 & ~4)
    assert d.vehicle.params["EKF2_SENS_EN"] == 8191
    assert "only bit 0 (GNSS0) acts here" in said(refused)
    bare = Driver(params={"QP_NAV_SRC": 1}, sensors=False)
    refused = set_int(bare, "SIM_GPS_USED", 0)
    assert bare.vehicle.params["SIM_GPS_USED"] == 10
    assert "no raw sensors" in said(refused)


def test_gnss_req_time_sets_how_long_the_gnss_passes_before_home():
    """GNSS_REQ_TIME is PX4's parameter (EKF2_REQ_GPS_H before): 3 s makes home come 3 s after
    the fix; below its 0.1 s minimum it is refused."""
    d = Driver(params={"QP_NAV_SRC": 1, "GNSS_REQ_TIME": 3.0}, gnss_satellites=0)
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GPS_RAW_INT, 1e5)
    d.run(1.0)
    set_int(d, "SIM_GPS_USED", 10)
    t_fix = d.t
    d.run_until(lambda: d.of_type("HOME_POSITION"), 6.0)
    assert 3.0 < d.t - t_fix < 3.5   # the fix's latency (0.1 s) and a boundary
    refused = d.send(M.MAVLink_param_set_message(1, 1, b"GNSS_REQ_TIME", 0.05, M.MAV_PARAM_TYPE_REAL32))
    assert d.vehicle.params["GNSS_REQ_TIME"] == 3.0 and "GNSS_REQ_TIME" in said(refused)


@pytest.mark.parametrize("ctrl", [0, 1], ids=["lmi", "ekf_lqr"])
def test_a_start_heading_takes_off_and_hovers_on_the_estimate(ctrl):
    """Heading 135 deg with a fix at boot: the boot home carries the heading, and the vehicle arms,
    takes off and hovers on its EKF with that heading kept (both inner loops)."""
    d = Driver(params={"QP_NAV_SRC": 1, "QP_CTRL": ctrl}, heading_deg=HEADING)
    hover(d, 3.0)
    d.run(3.0)
    x, y, z = d.true_position
    assert math.hypot(x, y) < 0.3 and abs(z - 3.0) < 0.3
    assert angle_diff_deg(math.degrees(d.of_type("ATTITUDE")[-1].yaw), HEADING) < 2.0
    assert angle_diff_deg(yaw_deg(d.vehicle.messages.home_position().q), HEADING) < 1.0
