"""The contingency geofence (GF_CONT_H_MARGIN, GF_CONT_ACTION), GF_SOURCE and the emergency
breach behaviours of PX4's newest geofence tests, in the lockstep vehicle:

- clearances and the margin against closed forms (a square, a circle, GF_MAX_HOR_DIST), and
  PX4's path checker (a leg across an exclusion, a recovery from outside, a start within the
  margin);
- arming refused within the margin (TEMPORARILY_REJECTED, PX4's), a mission into it accepted
  and not flown, a Go-to into it acknowledged and held;
- a flight held at the margin, a Return from it, a warning then the fence's own hold;
- a Go-to from outside the fence flown back in without a new breach, a second crossing held
  where it crossed, a landing outside that refuses arming; the GNSS source.
"""
import math

import pytest
from mavlink_helpers import Driver, M, hover, item_int, upload, wait_for_health
from test_geofence import CIRCLE_IN, POLY_IN, POLY_OUT, _ack, _fence_item, _goto, _north, _said, _square

from autopilot.mavlink.dialect import Mode
from autopilot.vehicle.geofence import CONT_DIST_TO_HOME, CONT_FENCE, DIST_TO_HOME, FENCE, FenceShape
from quadwire import signals as sig

CIRCLE_OUT = M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
CONT_TEXT = "Contingency geofence breach: " + CONT_FENCE


def _rectangle(command, north_min, north_max, east_min, east_max):
    """A polygon of the core frame (x east, y north) [m]."""
    return FenceShape(command, ((east_min, north_min), (east_min, north_max), (east_max, north_max),
                                (east_max, north_min)))


@pytest.fixture
def fence():
    """A vehicle on the ground and its geofence."""
    d = Driver()
    d.run(0.2)
    return d.vehicle.navigator.geofence


def test_clearance_and_margin_closed_forms(fence):
    square = _rectangle(POLY_IN, -30, 30, -30, 30)
    keep_out = FenceShape(CIRCLE_OUT, ((0.0, 50.0),), 10.0)
    assert square.clearance(0, 0) == 30.0 and square.clearance(0, 25) == 5.0 and square.clearance(0, 35) == -5.0
    assert square.clearance(20, 25) == 5.0 and square.clearance(35, 35) == pytest.approx(-5 * math.sqrt(2))
    assert keep_out.clearance(0, 30) == 10.0 and keep_out.clearance(0, 45) == -5.0
    fence.shapes = [square]
    p = fence.params
    assert fence.contingency_violation((0, 25, 5)) == ""             # margin 0: off
    p.set("GF_CONT_H_MARGIN", 10.0)
    assert fence.contingency_violation((0, 25, 5)) == CONT_FENCE and fence.contingency_violation((0, 19, 5)) == ""
    assert fence.violation((0, 25, 5)) == "" and not fence.allows((0, 25, 5)) and fence.allows((0, 19, 5))
    assert fence.contingency_violation((0, 35, 5)) == CONT_FENCE     # outside: within the margin too
    # GF_MAX_HOR_DIST has the margin too; the height limit has none (horizontal only)
    fence.shapes = []
    p.set("GF_MAX_HOR_DIST", 100.0)
    p.set("GF_CONT_H_MARGIN", 30.0)
    p.set("GF_MAX_VER_DIST", 50.0)
    assert fence.contingency_violation((0, 71, 5)) == CONT_DIST_TO_HOME
    assert fence.contingency_violation((0, 69, 5)) == ""
    assert fence.contingency_violation((0, 0, 49.9)) == "" and fence.violation((0, 0, 50.1))
    assert fence.violation((0, 100.1, 5)) == DIST_TO_HOME
    p.set("GF_CONT_H_MARGIN", 150.0)                                   # no room left: breached everywhere
    assert fence.contingency_violation((0, 0, 5)) == CONT_DIST_TO_HOME


def test_path_checker_legs_recoveries_and_the_margin(fence):
    fence.shapes = [_rectangle(POLY_IN, -80, 80, -80, 80), _rectangle(POLY_OUT, 20, 40, -10, 10)]
    assert fence.path_violation((0, 0, 20), (0, 50, 20)) == FENCE    # across the exclusion
    assert fence.path_violation((0, 0, 20), (0, 15, 20)) == ""
    assert fence.path_violation((0, 0, 20), (0, 30, 20)) == FENCE    # into it
    assert fence.path_violation((0, 0, 20), (0, 100, 20)) == FENCE   # out of the inclusion
    assert fence.path_violation((0, 85, 20), (0, 0, 20)) == ""       # from outside: a recovery
    assert fence.path_violation((0, 85, 20), (0, 30, 20)) == FENCE   # ... but not into the exclusion
    fence.params.set("GF_CONT_H_MARGIN", 10.0)
    assert fence.path_violation((0, 0, 20), (15, 0, 20)) == ""
    assert fence.path_violation((0, 0, 20), (0, 75, 20)) == CONT_FENCE          # ends within the margin
    assert fence.path_violation((0, 75, 20), (-40, -50, 20)) == ""              # from within it: out
    assert fence.path_violation((15, 0, 20), (15, 60, 20)) == CONT_FENCE        # passes the exclusion too close


def test_arming_is_refused_within_the_margin():
    d = Driver()
    d.run(0.5)
    wait_for_health(d)
    assert _ack(d, _square(d, 0, POLY_IN, 30.0)).type == M.MAV_MISSION_ACCEPTED
    d.vehicle.params.set("GF_CONT_H_MARGIN", 40.0)
    d.out.clear()
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].result == M.MAV_RESULT_TEMPORARILY_REJECTED
    d.run(0.1)
    assert "Preflight Fail: Contingency geofence breach" in _said(d)
    d.vehicle.params.set("GF_CONT_ACTION", 0)                     # none: not a pre-arm check
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].result == M.MAV_RESULT_ACCEPTED
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    d.vehicle.params.set("GF_CONT_ACTION", 2)
    d.vehicle.params.set("GF_CONT_H_MARGIN", 10.0)
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].result == M.MAV_RESULT_ACCEPTED


def _mission_to(d, north):
    o = d.vehicle.origin
    items = [item_int(i, *o.to_global(0.0, n, 0.0)[:2], 10.0) for i, n in enumerate((0.0, north))]
    return upload(d, items)[-1].type


def test_missions_into_the_margin_or_across_an_exclusion_are_not_flown():
    """Accepted at upload (PX4's), said, and Mission mode does not arm; a Go-to into the margin
    is acknowledged and held where the vehicle is; one elsewhere is flown."""
    d = Driver()
    d.run(0.5)
    wait_for_health(d)
    assert _ack(d, _square(d, 0, POLY_IN, 80.0) + [_fence_item(d, 4 + i, POLY_OUT, n, e, 4.0) for i, (n, e) in
                                                    enumerate(((20, -10), (20, 10), (40, 10), (40, -10)))]
                ).type == M.MAV_MISSION_ACCEPTED
    missions = d.vehicle.navigator.missions
    assert _mission_to(d, 50.0) == M.MAV_MISSION_ACCEPTED
    assert missions.infeasible == "Geofence violation on the way to waypoint 2"
    d.vehicle.params.set("GF_CONT_H_MARGIN", 10.0)
    assert _mission_to(d, 75.0) == M.MAV_MISSION_ACCEPTED and missions.infeasible == "Geofence violation for waypoint 2"
    assert d.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 4)[0].result == M.MAV_RESULT_ACCEPTED   # Mission, disarmed
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert _mission_to(d, 15.0) == M.MAV_MISSION_ACCEPTED   # 5 m from the exclusion: within the margin
    assert missions.infeasible == "Geofence violation for waypoint 2"
    d.vehicle.params.set("GF_CONT_H_MARGIN", 0.0)
    assert _mission_to(d, 15.0) == M.MAV_MISSION_ACCEPTED and missions.infeasible == ""
    d.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 3)
    hover(d, 10.0)
    d.vehicle.params.set("GF_CONT_H_MARGIN", 10.0)
    d.out.clear()
    assert _goto(d, 75.0, 10.0) == M.MAV_RESULT_ACCEPTED   # within the margin: held
    d.run(3.0)
    assert "Reposition is outside geofence" in _said(d) and abs(_north(d)) < 0.5
    assert _goto(d, 30.0, 10.0) == M.MAV_RESULT_ACCEPTED   # into the exclusion: held
    d.run(3.0)
    assert abs(_north(d)) < 0.5 and d.vehicle.status.mode == Mode.LOITER
    assert _goto(d, -15.0, 10.0) == M.MAV_RESULT_ACCEPTED
    d.run_until(lambda: abs(_north(d) + 15.0) < 0.5, 20)


def _toward_the_fence(params, margin=30.0):
    """Hover at 3 m, go to 40 m north (5 m/s), then a circle of 60 m round home and the margin
    (a Go-to being flown keeps its verdict): the contingency geofence begins 30 m north."""
    d = Driver(params)
    hover(d, 3.0)
    assert _goto(d, 40.0) == M.MAV_RESULT_ACCEPTED
    d.run(0.2)
    assert _ack(d, [_fence_item(d, 0, CIRCLE_IN, 0.0, 0.0, 60.0)]).type == M.MAV_MISSION_ACCEPTED
    assert d.vehicle.params.set("GF_CONT_H_MARGIN", margin).ok
    d.out.clear()
    return d


def test_contingency_hold_at_the_margin():
    d = _toward_the_fence({})
    fence = d.vehicle.navigator.geofence
    d.run_until(lambda: fence.cont_breaches == 1, 20)
    at_trigger = _north(d)
    d.run(15.0)
    # seen within one 0.2 s check at 5 m/s past 30 m; the hold flies back to the trigger point
    assert 30.0 <= at_trigger < 31.1 and 29.8 < _north(d) < 31.2 and d.vehicle.status.mode == Mode.LOITER
    assert CONT_TEXT in _said(d) and fence.breaches == 0


def test_contingency_return_flies_out_of_the_margin_and_lands_at_home():
    d = _toward_the_fence({"GF_CONT_ACTION": 3, "COM_FAIL_ACT_T": 0.0})
    d.run_until(lambda: d.vehicle.status.mode == Mode.RTL, 20)
    d.run_until(lambda: not d.vehicle.armed, 90)
    assert math.hypot(*d.vehicle.position[:2]) < 1.0 and d.vehicle.navigator.geofence.breaches == 0


def test_contingency_warning_then_the_fence_failsafes():
    """GF_CONT_ACTION 1 only says it; the fence's own breach (GF_ACTION 2) holds at 60 m."""
    d = Driver({"GF_CONT_ACTION": 1})
    hover(d, 3.0)
    assert _goto(d, 80.0) == M.MAV_RESULT_ACCEPTED
    d.run(0.2)
    assert _ack(d, [_fence_item(d, 0, CIRCLE_IN, 0.0, 0.0, 60.0)]).type == M.MAV_MISSION_ACCEPTED
    d.vehicle.params.set("GF_CONT_H_MARGIN", 30.0)
    d.run_until(lambda: d.vehicle.navigator.geofence.breaches == 1, 30)
    d.run(15.0)
    assert CONT_TEXT in _said(d) and "Geofence violation: approaching or outside geofence" in _said(d)
    # (flown on the EKF's estimate: it settles within its noise of the breach point, 59.74 m seen)
    assert 59.5 < _north(d) < 61.2 and d.vehicle.status.mode == Mode.LOITER


def _fly_out(d, fence, breaches):
    """POSCTL, half forward stick (20 Hz) until the `breaches`-th breach."""
    assert d.command(M.MAV_CMD_DO_SET_MODE, 1, 2, 0)[0].result == M.MAV_RESULT_ACCEPTED   # POSCTL
    t0 = d.t
    while fence.breaches < breaches and d.t - t0 < 30:
        d.send(M.MAVLink_manual_control_message(1, 500, 0, 500, 0, 0))
        d.run(0.05)


def _centred(d, seconds, until=lambda: False):
    """Centred sticks at 20 Hz for `seconds` (or until `until()`), the mode each time."""
    modes = []
    for _ in range(int(round(seconds / 0.05))):
        d.send(M.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0))
        d.run(0.05)
        modes.append(d.vehicle.status.mode)
        if until():
            break
    return modes


def test_goto_recovery_from_outside_then_hold_where_it_crossed_again():
    """GF_ACTION 2, as PX4's test flies it: a pilot flies out (POSCTL) and is held; the sticks
    centred and a Go-to home at once: flown back in Hold (centring is a stick movement, but no
    takeover while the breach lasts), crossing back in starts no new hold; flying out again
    holds where the vehicle crossed, POSITION_TARGET_GLOBAL_INT says so, and the Hold stays."""
    d = Driver({"GF_ACTION": 2})
    hover(d, 3.0)
    fence = d.vehicle.navigator.geofence
    assert _ack(d, [_fence_item(d, 0, CIRCLE_IN, 0.0, 0.0, 20.0)]).type == M.MAV_MISSION_ACCEPTED
    _fly_out(d, fence, 1)
    assert fence.breaches == 1 and d.vehicle.status.mode == Mode.LOITER
    d.send(M.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0))
    assert _goto(d, 0.0) == M.MAV_RESULT_ACCEPTED and math.hypot(*d.vehicle.position[:2]) > 20.0   # outside
    modes = _centred(d, 30.0, lambda: math.hypot(*d.vehicle.position[:2]) < 0.3)
    assert set(modes) == {Mode.LOITER} and math.hypot(*d.vehicle.position[:2]) < 0.3
    assert fence.breaches == 1 and fence.breached == "" and not d.vehicle.commander.failsafes.fence_failsafe
    _fly_out(d, fence, 2)
    assert fence.breaches == 2 and d.vehicle.status.mode == Mode.LOITER
    crossed = d.vehicle.position[:2]
    assert set(_centred(d, 10.0)) == {Mode.LOITER}
    target = d.vehicle.messages.build(M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT, d.t)
    held = d.vehicle.origin.to_local(target.lat_int * 1e-7, target.lon_int * 1e-7, target.alt)[:2]
    # the crossing seen within a 0.2 s check (forward flies the heading, here east) and held
    # there, outside (`crossed` is up to one 0.05 s chunk later than the check)
    assert 20.0 <= math.hypot(*held) < 21.0 and math.dist(held, crossed) < 0.3
    assert math.dist(d.vehicle.position[:2], held) < 0.6


def test_a_landing_breach_recovered_by_a_goto_keeps_the_sticks_out():
    """GF_ACTION 5 at once (COM_FAIL_ACT_T 0): the pilot's centred sticks and a Go-to home sent as
    the landing starts outside: flown home in Hold, not taken over by the sticks."""
    d = Driver({"GF_ACTION": 5, "COM_FAIL_ACT_T": 0.0})
    hover(d, 3.0)
    fence = d.vehicle.navigator.geofence
    assert _ack(d, [_fence_item(d, 0, CIRCLE_IN, 0.0, 0.0, 20.0)]).type == M.MAV_MISSION_ACCEPTED
    _fly_out(d, fence, 1)
    assert d.vehicle.status.mode == Mode.LAND
    d.send(M.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0))
    assert _goto(d, 0.0) == M.MAV_RESULT_ACCEPTED
    modes = _centred(d, 30.0, lambda: math.hypot(*d.vehicle.position[:2]) < 0.3)
    assert set(modes) == {Mode.LOITER} and math.hypot(*d.vehicle.position[:2]) < 0.3 and d.vehicle.armed


def test_a_landing_outside_refuses_arming():
    d = Driver({"GF_ACTION": 5, "COM_FAIL_ACT_T": 0.0})
    hover(d, 3.0)
    assert _goto(d, 40.0) == M.MAV_RESULT_ACCEPTED
    d.run(0.2)
    assert _ack(d, [_fence_item(d, 0, CIRCLE_IN, 0.0, 0.0, 20.0)]).type == M.MAV_MISSION_ACCEPTED
    d.run_until(lambda: not d.vehicle.armed, 60)
    assert _north(d) > 20.0
    d.run(1.0)
    d.out.clear()
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].result == M.MAV_RESULT_TEMPORARILY_REJECTED
    d.run(0.1)
    assert "Preflight Fail: Emergency geofence breach" in _said(d)


def test_gf_source_checks_the_raw_gnss_position():
    d = Driver({"GF_SOURCE": 1})
    hover(d, 3.0)
    commander, st = d.vehicle.commander, d.vehicle.status
    gnss = st.sensors.gnss_position()
    assert gnss == tuple(float(v) for v in st.sensors.raw[sig.R_GNSS_POS:sig.R_GNSS_POS + 3])
    assert commander.fence_position(d.t) == gnss and gnss != st.position
    # a sample older than the GNSS timeout (1 s) is no current fix: the estimate is checked
    assert commander.fence_position(float(st.sensors.raw[sig.R_T_GNSS]) + 1.5) == st.position
    d.vehicle.params.set("GF_SOURCE", 0)
    assert commander.fence_position(d.t) == st.position


def test_goto_refusals_follow_the_actions():
    """As PX4's navigator: a target is refused only for a breach that would be held, returned
    or landed (GF_ACTION / GF_CONT_ACTION 2 and up); with a warning only it is flown."""
    d = Driver({"GF_ACTION": 1, "GF_CONT_ACTION": 1, "GF_CONT_H_MARGIN": 5.0})
    hover(d, 3.0)
    assert _ack(d, [_fence_item(d, 0, CIRCLE_OUT, 10.0, 0.0, 3.0)]).type == M.MAV_MISSION_ACCEPTED
    assert _goto(d, 10.0) == M.MAV_RESULT_ACCEPTED
    d.run_until(lambda: _north(d) > 9.5, 15)
    assert "Geofence violation: approaching or outside geofence" in _said(d)


def test_the_return_keeps_the_contingency_margin_too():
    """The return's path keeps QP_GF_AVOID_MRG + GF_CONT_H_MARGIN from the fence (PX4's
    geofence_avoidance_margin), so it does not come within the margin: round a 40 m wall 20-30 m
    north over its corners grown by 10 + 5 m, (+-35, 45) and (+-35, 5)."""
    d = Driver({"GF_CONT_H_MARGIN": 5.0})
    d.run(0.3)
    wall = [_fence_item(d, i, POLY_OUT, n, e, 4.0) for i, (n, e) in
            enumerate(((20.0, -20.0), (20.0, 20.0), (30.0, 20.0), (30.0, -20.0)))]
    assert _ack(d, wall).type == M.MAV_MISSION_ACCEPTED
    nav = d.vehicle.navigator
    assert nav.avoidance_margin() == 15.0
    path = nav._around_fence((0.0, 50.0, 5.0), (0.0, 0.0, 5.0))
    side = math.copysign(1.0, path[0][0])
    assert path[:2] == [pytest.approx((side * 35.0, 45.0), abs=0.01), pytest.approx((side * 35.0, 5.0), abs=0.01)]
