"""Geofence and rally points (issue 20), as PX4's navigator has them, in the lockstep vehicle:

- the fence and rally protocols (MAV_MISSION_TYPE_FENCE / _RALLY upload, download, clear) and
  their refusals: a malformed polygon, a fence that leaves home out, a mission waypoint or a
  go-to outside the fence;
- point-in-shape against closed forms (a square, a concave L, a circle);
- a breach flown with each GF_ACTION (warning, hold at and before the fence, return and land
  after COM_FAIL_ACT_T's hold, terminate), and RTL_TYPE choosing home or the closest rally point.
"""
import math

import pytest
from mavlink_helpers import Driver, M, hover, item_int, upload, wait_for_health

from autopilot.mavlink.dialect import Mode
from autopilot.parameters import ParameterRegistry
from autopilot.vehicle.geofence import CIRCLE_COMMANDS, FenceShape

FENCE, RALLY = M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY
POLY_IN, POLY_OUT = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CIRCLE_IN, CIRCLE_OUT = M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
INVALID_RESULTS = (M.MAV_MISSION_INVALID, *range(M.MAV_MISSION_INVALID_PARAM1, M.MAV_MISSION_INVALID_PARAM7 + 1))
"""What MAVSDK reports as INVALID_ARGUMENT: MAV_MISSION_INVALID and _INVALID_PARAM1 to 7."""


def _fence_item(d, seq, command, north, east, p1, mission_type=FENCE):
    lat, lon, _ = d.vehicle.origin.to_global(east, north, 0.0)
    return M.MAVLink_mission_item_int_message(1, 1, seq, M.MAV_FRAME_GLOBAL_INT, command, 0, 0, p1, 0.0, 0.0, 0.0,
                                              int(round(lat * 1e7)), int(round(lon * 1e7)), 0.0, mission_type)


def _square(d, seq0, command, half, north=0.0, east=0.0):
    corners = ((-half, -half), (-half, half), (half, half), (half, -half))
    return [_fence_item(d, seq0 + i, command, north + n, east + e, 4.0) for i, (n, e) in enumerate(corners)]


def _upload(d, items, mission_type):
    """Every reply of an upload of `items` of `mission_type`, in order."""
    replies = d.send(M.MAVLink_mission_count_message(1, 1, len(items), mission_type))
    out = list(replies)
    while replies and replies[0].get_type() == "MISSION_REQUEST_INT":
        assert replies[0].mission_type == mission_type
        replies = d.send(items[replies[0].seq])
        out.extend(replies)
    return out


def _ack(d, items, mission_type=FENCE):
    return [m for m in _upload(d, items, mission_type) if m.get_type() == "MISSION_ACK"][-1]


def _said(d) -> list[str]:
    """The STATUSTEXTs sent, chunks (MAVLink 2 id / chunk_seq) joined again."""
    out, chunks = [], {}
    for m in d.of_type("STATUSTEXT"):
        if m.id == 0:
            out.append(m.text)
        else:
            if m.id not in chunks:
                chunks[m.id] = []
                out.append(m.id)
            chunks[m.id].append(m.text)
    return ["".join(chunks[t]) if isinstance(t, int) else t for t in out]


def _download(d, mission_type):
    (count,) = d.send(M.MAVLink_mission_request_list_message(1, 1, mission_type))
    assert count.mission_type == mission_type
    return [d.send(M.MAVLink_mission_request_int_message(1, 1, i, mission_type))[0] for i in range(count.count)]


# -- shapes against closed forms ----------------------------------------------------------------
def test_point_in_shape_closed_forms():
    square = FenceShape(POLY_IN, ((0, 0), (10, 0), (10, 10), (0, 10)))
    ell = FenceShape(POLY_IN, ((0, 0), (10, 0), (10, 4), (4, 4), (4, 10), (0, 10)))   # concave
    circle = FenceShape(CIRCLE_OUT, ((3.0, 4.0),), 5.0)
    assert square.contains(5, 5) and not square.contains(11, 5) and not square.contains(5, -0.1)
    assert ell.contains(2, 8) and ell.contains(8, 2) and not ell.contains(7, 7)   # the notch is out
    assert circle.contains(0.1, 0.1) and not circle.contains(-0.1, 0.0)            # |(3, 4)| = 5
    assert not circle.allows(3, 4) and circle.allows(9, 9) and circle.command in CIRCLE_COMMANDS
    assert FenceShape(POLY_OUT, square.points).allows(11, 5) and not FenceShape(POLY_OUT, square.points).allows(5, 5)


# -- the protocols and their refusals ---------------------------------------------------------
@pytest.fixture()
def ground():
    d = Driver()
    d.run(0.3)
    return d


def test_fence_upload_download_clear(ground):
    d = ground
    items = _square(d, 0, POLY_IN, 50.0) + [_fence_item(d, 4, CIRCLE_OUT, 30.0, 0.0, 8.0)]
    ack = _ack(d, items)
    assert (ack.type, ack.mission_type) == (M.MAV_MISSION_ACCEPTED, FENCE)
    got = _download(d, FENCE)
    assert [(m.command, m.param1, m.x, m.y, m.mission_type) for m in got] == \
        [(m.command, m.param1, m.x, m.y, FENCE) for m in items]
    fence = d.vehicle.navigator.geofence
    assert len(fence.shapes) == 2 and fence.violation((0.0, 30.0, 5.0)) and not fence.violation((10.0, 10.0, 5.0))
    assert fence.violation((0.0, 51.0, 5.0)) == "approaching or outside geofence"
    # The mission and the rally points are other lists.
    assert d.send(M.MAVLink_mission_request_list_message(1, 1, 0))[0].count == 0
    assert d.send(M.MAVLink_mission_request_list_message(1, 1, RALLY))[0].count == 0
    (ack,) = d.send(M.MAVLink_mission_clear_all_message(1, 1, FENCE))
    assert (ack.type, ack.mission_type) == (M.MAV_MISSION_ACCEPTED, FENCE)
    assert _download(d, FENCE) == [] and fence.shapes == []


def test_fence_refusals_keep_the_stored_fence(ground):
    d = ground
    assert _ack(d, [_fence_item(d, 0, CIRCLE_IN, 0, 0, 100.0)]).type == M.MAV_MISSION_ACCEPTED
    three_of_four = _square(d, 0, POLY_IN, 50.0)[:3]
    cases = [
        ([_fence_item(d, i, POLY_IN, n, e, 2.0) for i, (n, e) in enumerate(((0, 9), (9, 0)))],
         M.MAV_MISSION_INVALID_PARAM1),                                  # fewer than 3 vertices
        (three_of_four, M.MAV_MISSION_INVALID_PARAM1),                   # run shorter than param1
        (_square(d, 0, POLY_IN, 20.0, north=100.0), M.MAV_MISSION_ERROR),  # home left out
        ([_fence_item(d, 0, CIRCLE_OUT, 0, 0, 5.0)], M.MAV_MISSION_ERROR),  # home excluded
        ([_fence_item(d, 0, CIRCLE_IN, 0, 0, -1.0)], M.MAV_MISSION_INVALID_PARAM1),
        ([_fence_item(d, 0, M.MAV_CMD_NAV_FENCE_RETURN_POINT, 0, 0, 0.0)], M.MAV_MISSION_UNSUPPORTED),
    ]
    d.out.clear()
    assert [_ack(d, items).type for items, _ in cases] == [r for _, r in cases]
    assert "Geofence invalid, doesn't contain Home position" in _said(d)
    (shape,) = d.vehicle.navigator.geofence.shapes
    assert shape.radius == 100.0


def _triangle(d, count=3.0, radius=3000.0):
    """An inclusion triangle around home, `radius` [m] to each vertex, every vertex saying `count`."""
    return [_fence_item(d, i, POLY_IN, radius * math.cos(a), radius * math.sin(a), count)
            for i, a in enumerate((0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0))]


def _stored(d):
    return [(m.command, m.param1, m.x, m.y) for m in _download(d, FENCE)]


def test_fence_polygon_vertex_count_checked_and_rounded(ground):
    """PX4's fence upload checks (its test_fence_upload.py): every vertex of a polygon says the
    polygon's command and vertex count; the count is finite, 3 to 64 (PX4 stores 64 fence items)
    after rounding to the nearest integer, and stored rounded; an item that is not a fence item
    is UNSUPPORTED. A refused upload leaves the stored fence as it was, and the next upload
    starts clean."""
    d = ground
    triangle = _triangle(d)
    assert _ack(d, triangle).type == M.MAV_MISSION_ACCEPTED
    want = [(m.command, m.param1, m.x, m.y) for m in triangle]
    assert [p1 for _, p1, _, _ in want] == [3.0, 3.0, 3.0]
    assert _stored(d) == want

    def _with(i, item):
        return [item if j == i else m for j, m in enumerate(triangle)]

    def _copy(m, command=None, p1=None):
        """Item `m` with another command or param1."""
        return M.MAVLink_mission_item_int_message(1, 1, m.seq, m.frame, m.command if command is None else command,
                                                  0, 0, m.param1 if p1 is None else p1, 0.0, 0.0, 0.0, m.x, m.y, 0.0,
                                                  FENCE)

    malformed = [_with(1, _copy(triangle[1], command=POLY_OUT)), _with(1, _copy(triangle[1], p1=4.0)),
                 _with(1, _fence_item(d, 1, CIRCLE_OUT, 500.0, -500.0, 50.0))]
    for items in malformed:
        assert _ack(d, items).type in INVALID_RESULTS
        assert _stored(d) == want
        assert _ack(d, triangle).type == M.MAV_MISSION_ACCEPTED    # no half polygon left over
    for count in (4.0, math.nan, math.inf, -math.inf, -1.0, 2.0, 64.5, 65536.0):
        assert _ack(d, [_copy(m, p1=count) for m in triangle]).type in INVALID_RESULTS, count
        assert _stored(d) == want, count
    for count in (2.5, 3.4):
        assert _ack(d, [_copy(m, p1=count) for m in triangle]).type == M.MAV_MISSION_ACCEPTED, count
        assert _stored(d) == want, count
    waypoint = _copy(triangle[0], command=M.MAV_CMD_NAV_WAYPOINT, p1=0.0)
    assert _ack(d, [waypoint]).type == M.MAV_MISSION_UNSUPPORTED
    assert _stored(d) == want
    # 64 fence items fit (a 64-gon), 65 do not (MAV_MISSION_NO_SPACE at the count)
    gon = [_fence_item(d, i, POLY_IN, 100.0 * math.cos(2 * math.pi * i / 64), 100.0 * math.sin(2 * math.pi * i / 64),
                       64.0) for i in range(64)]
    assert _ack(d, gon).type == M.MAV_MISSION_ACCEPTED and len(_stored(d)) == 64
    (ack,) = d.send(M.MAVLink_mission_count_message(1, 1, 65, FENCE))
    assert ack.get_type() == "MISSION_ACK" and ack.type == M.MAV_MISSION_NO_SPACE
    assert len(_stored(d)) == 64


def test_mission_and_goto_outside_the_fence_are_refused(ground):
    """As PX4: a mission with a waypoint outside is accepted at upload but fails the
    feasibility check (said, not armed in Mission mode); a go-to outside is acknowledged and
    not flown ("Reposition is outside geofence", the vehicle holds where it is)."""
    d = ground
    o = d.vehicle.origin
    assert _ack(d, [_fence_item(d, 0, CIRCLE_IN, 0, 0, 30.0)]).type == M.MAV_MISSION_ACCEPTED
    lat, lon, _ = o.to_global(0, 20, 0)
    far_lat, far_lon, _ = o.to_global(0, 40, 0)
    inside = [item_int(0, lat, lon, 5.0, M.MAV_CMD_NAV_TAKEOFF), item_int(1, lat, lon, 5.0)]
    assert upload(d, inside)[-1].type == M.MAV_MISSION_ACCEPTED
    assert d.vehicle.navigator.missions.infeasible == ""
    d.out.clear()
    outside = inside + [item_int(2, far_lat, far_lon, 5.0)]
    assert upload(d, outside)[-1].type == M.MAV_MISSION_ACCEPTED
    d.run(0.1)
    assert "Geofence violation for waypoint 3" in _said(d)
    assert len(d.vehicle.mission.items) == 3
    d.run(0.5)
    wait_for_health(d)
    assert d.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 4, 0, 0, 0, 0))[0].result == \
        M.MAV_RESULT_ACCEPTED   # Mission mode, disarmed: accepted
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].result == M.MAV_RESULT_TEMPORARILY_REJECTED
    d.run(0.1)
    assert "Preflight Fail: Mission rejected: Geofence violation for waypoint 3" in _said(d)
    # GF_MAX_VER_DIST bounds the mission too
    d.vehicle.params.set("GF_MAX_VER_DIST", 4.0)
    assert upload(d, inside)[-1].type == M.MAV_MISSION_ACCEPTED and d.vehicle.navigator.missions.infeasible
    d.vehicle.params.set("GF_MAX_VER_DIST", 0.0)
    assert upload(d, inside)[-1].type == M.MAV_MISSION_ACCEPTED and not d.vehicle.navigator.missions.infeasible
    d.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 3, 0, 0, 0, 0))   # Hold
    hover(d, 3.0)
    d.out.clear()
    r = d.send(M.MAVLink_command_int_message(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION,
                                             0, 0, -1, 1, 0, math.nan, int(far_lat * 1e7), int(far_lon * 1e7), 3.0))
    d.run(3.0)
    assert r[0].result == M.MAV_RESULT_ACCEPTED and "Reposition is outside geofence" in _said(d)
    assert math.hypot(*d.vehicle.position[:2]) < 0.5 and d.vehicle.status.mode == Mode.LOITER


def test_rally_upload_download_and_refusals(ground):
    d = ground
    items = [_fence_item(d, 0, M.MAV_CMD_NAV_RALLY_POINT, 100.0, -100.0, 0.0, RALLY),
             _fence_item(d, 1, M.MAV_CMD_NAV_RALLY_POINT, 300.0, 0.0, 0.0, RALLY)]
    assert _ack(d, items, RALLY).type == M.MAV_MISSION_ACCEPTED
    got = _download(d, RALLY)
    assert [(m.command, m.x, m.y, m.mission_type) for m in got] == [(m.command, m.x, m.y, RALLY) for m in items]
    (n1, e1, _), (n2, e2, _) = [(p[1], p[0], p[2]) for p in d.vehicle.navigator.rally.points()]
    assert (n1, e1) == pytest.approx((100.0, -100.0), abs=0.05) and (n2, e2) == pytest.approx((300.0, 0.0), abs=0.05)
    loiter = _fence_item(d, 0, M.MAV_CMD_NAV_LOITER_TO_ALT, 0, 0, 0.0, RALLY)
    assert _ack(d, [loiter], RALLY).type == M.MAV_MISSION_UNSUPPORTED   # no approaches (RTL_APPR_FORCE 0)
    assert _ack(d, [_fence_item(d, 0, M.MAV_CMD_NAV_RALLY_POINT, 9000.0, 0, 0.0, RALLY)], RALLY).type == \
        M.MAV_MISSION_INVALID_PARAM5_X                                 # past MIS_DIST_MAX
    assert len(d.vehicle.navigator.rally.transfer.items) == 2
    # MISSION_CLEAR_ALL of every type clears the rally points too
    (ack,) = d.send(M.MAVLink_mission_clear_all_message(1, 1, M.MAV_MISSION_TYPE_ALL))
    assert ack.type == M.MAV_MISSION_ACCEPTED and d.vehicle.navigator.rally.transfer.items == ()


def test_rtl_type_values_offered():
    params = ParameterRegistry()
    assert [params.set("RTL_TYPE", v).ok for v in range(7)] == [True, True, False, True, False, True, True]
    assert "not offered" in params.set("RTL_TYPE", 2).message


# -- breaches flown ------------------------------------------------------------------------
def _goto(d, north: float, alt: float = 3.0) -> int:
    """DO_REPOSITION to `north` [m] north of home at `alt` [m] above it; the COMMAND_ACK's result."""
    lat, lon, _ = d.vehicle.origin.to_global(0.0, north, 0.0)
    r = d.send(M.MAVLink_command_int_message(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION,
                                             0, 0, -1, 1, 0, math.nan, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                             alt))
    return r[0].result


def _fly_at_fence(action: int, predict: int = 0, radius: float = 20.0, **after):
    """Hover at 3 m, go to 40 m north at cruise speed (5 m/s), then upload a circle of
    `radius` around home (and set the parameters `after`): the vehicle breaches it at `radius`
    north."""
    d = Driver({"GF_ACTION": action, "GF_PREDICT": predict})
    hover(d, 3.0)
    assert _goto(d, 40.0) == M.MAV_RESULT_ACCEPTED
    d.run(0.2)
    assert _ack(d, [_fence_item(d, 0, CIRCLE_IN, 0.0, 0.0, radius)]).type == M.MAV_MISSION_ACCEPTED
    for name, value in after.items():
        assert d.vehicle.params.set(name, value).ok
    d.out.clear()
    return d


def _north(d):
    return d.vehicle.position[1]


def test_breach_warning_only_flies_on():
    d = _fly_at_fence(1)
    d.run_until(lambda: _north(d) > 39.0, 30)
    assert _said(d).count("Geofence violation: approaching or outside geofence") == 1
    assert d.vehicle.status.mode == Mode.LOITER and d.vehicle.navigator.geofence.breaches == 1
    # In the air (GF_ACTION not 0), a fence that leaves the vehicle out is refused.
    assert _ack(d, [_fence_item(d, 0, CIRCLE_IN, 0.0, 0.0, 25.0)]).type == M.MAV_MISSION_ERROR
    assert "Geofence invalid, doesn't contain current vehicle position" in _said(d)


def test_breach_hold_at_the_fence_and_before_it():
    """GF_PREDICT 0: breach seen at the position, hold flies back to it (20-21 m); GF_PREDICT 1:
    the stop point breaches first and the brake stops inside (< 20 m)."""
    ends = {}
    for predict in (0, 1):
        d = _fly_at_fence(2, predict)
        d.run_until(lambda: d.vehicle.navigator.geofence.breaches == 1, 30)
        at_breach = _north(d)
        d.run(20.0)
        ends[predict] = (at_breach, _north(d), max(abs(v) for v in d.vehicle.velocity))
        assert d.vehicle.status.mode == Mode.LOITER
        assert "Geofence violation: approaching or outside geofence" in _said(d)
    (seen0, end0, v0), (seen1, end1, v1) = ends[0], ends[1]
    # (seen: the position up to 0.1 s after the breach; the hold flies back to the breach point,
    # at most one 0.2 s check at 5 m/s past the fence). On the EKF (the default) the hold is
    # flown on the estimate: back inside, the fence is breached again at 20.01 m and the hover
    # holds that point within the estimate's noise (19.93-19.99 m measured 20 s on, seed 0;
    # 20.0 m and more on the exact state)
    assert 20.0 <= seen0 < 21.7 and 19.9 <= end0 < 21.1 and v0 < 0.2
    assert seen1 < 10.0 and 18.5 < end1 < 20.0 and v1 < 0.2   # ~13 m of braking from 5 m/s


def _held_then(d, action):
    """The breach holds for COM_FAIL_ACT_T (5 s, PX4's) before `action`, taken on time."""
    d.run_until(lambda: d.vehicle.navigator.geofence.breaches == 1, 30)
    assert d.vehicle.status.mode == Mode.LOITER and "Failsafe activated: entering Hold for 5 seconds" in _said(d)
    t_hold, t_action, pending = d.vehicle.commander.failsafes.delay.holds[-1]
    assert (t_action - t_hold, pending) == (pytest.approx(5.0), action)
    d.run_until(lambda: d.vehicle.status.mode == action, 6)
    assert 0.0 <= d.t - t_action < 0.11 and "Failsafe activated" in _said(d)


def test_breach_return_and_land():
    d = _fly_at_fence(3)
    _held_then(d, Mode.RTL)
    d.run_until(lambda: not d.vehicle.armed, 90)
    assert math.hypot(*d.vehicle.position[:2]) < 1.0
    d = _fly_at_fence(5)
    _held_then(d, Mode.LAND)
    d.run_until(lambda: not d.vehicle.armed, 60)
    assert 20.0 < _north(d) < 36.0 and "Landing detected" in _said(d)   # braked, landed short of the goal


def test_breach_terminate_cuts_the_motors():
    d = _fly_at_fence(4)
    d.run_until(lambda: d.vehicle.commander.terminated, 30)
    assert "Flight termination: motors off" in _said(d)
    d.run_until(lambda: d.vehicle.position[2] < 0.05, 10)


def test_breach_none_does_nothing_but_the_health_bit():
    d = _fly_at_fence(0)
    d.run_until(lambda: _north(d) > 39.0, 30)
    assert not any("Geofence" in t for t in d.texts())
    status = d.vehicle.messages.build(M.MAVLINK_MSG_ID_SYS_STATUS, d.t)
    assert not status.onboard_control_sensors_health & M.MAV_SYS_STATUS_GEOFENCE


def test_max_horizontal_distance_breach():
    d = _fly_at_fence(2, radius=1000.0, GF_MAX_HOR_DIST=15.0)
    d.run_until(lambda: d.vehicle.navigator.geofence.breaches == 1, 30)
    assert "Geofence violation: maximum distance to Home exceeded" in _said(d)


# -- RTL to a rally point -------------------------------------------------------------------
@pytest.mark.parametrize("rtl_type, north_goal, to_rally", [(0, 40.0, True), (0, 5.0, False), (5, 5.0, True)])
def test_rtl_goes_to_the_closest_safe_point(rtl_type, north_goal, to_rally):
    """Rally point 30 m north: RTL_TYPE 0 from 40 m north lands on it, from 5 m north at home;
    RTL_TYPE 5 takes the rally point even when home is closer."""
    d = Driver({"RTL_TYPE": rtl_type, "RTL_RETURN_ALT": 3.0})
    d.run(0.3)
    rally = [_fence_item(d, 0, M.MAV_CMD_NAV_RALLY_POINT, 30.0, 0.0, 0.0, RALLY)]
    assert _ack(d, rally, RALLY).type == M.MAV_MISSION_ACCEPTED
    hover(d, 3.0)
    lat, lon, _ = d.vehicle.origin.to_global(0.0, north_goal, 0.0)
    d.send(M.MAVLink_command_int_message(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION,
                                         0, 0, -1, 1, 0, math.nan, int(round(lat * 1e7)), int(round(lon * 1e7)), 3.0))
    d.run_until(lambda: abs(_north(d) - north_goal) < 0.3 and max(map(abs, d.vehicle.velocity)) < 0.1, 40)
    assert d.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)[0].result == M.MAV_RESULT_ACCEPTED
    d.run_until(lambda: not d.vehicle.armed, 90)
    x, y, _ = d.vehicle.position
    goal = (0.0, 30.0) if to_rally else (0.0, 0.0)
    assert math.hypot(x - goal[0], y - goal[1]) < 1.0
    assert ("RTL: return to rally point 1" in _said(d)) == to_rally
