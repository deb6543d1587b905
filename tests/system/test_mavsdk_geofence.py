"""MAVSDK's geofence and rally points against `sitl up`'s vehicle (real UDP, issue 20):

- the geofence plugin uploads an inclusion circle and an exclusion polygon; mission_raw
  downloads them back as MAV_MISSION_TYPE_FENCE items (a polygon: one vertex item each, param1
  the vertex count); a go-to into the exclusion polygon is refused; clear_geofence empties it;
- mission_raw uploads a rally point; with RTL_TYPE 0, an RTL from beyond it lands on it, not at
  home. Flown in real time (speed 5), so the numbers are loose; the lockstep breach flights are
  tests/autopilot/vehicle/test_geofence.py.
"""
import asyncio
import math
import warnings

import pytest
from pymavlink.dialects.v20 import common as M

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # the package's notice that 4.x is a different binding
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk.action import ActionError
    from mavsdk.geofence import Circle, FenceType, GeofenceData, Point, Polygon
    from mavsdk.mission_raw import MissionItem as RawItem
    from mavsdk_helpers import armable_origin
    from mavsdk_helpers import first as _first
    from test_mavlink_mavsdk import _connect


def _at(origin, n, e):
    """(lat, lon) [deg] `n` m north and `e` m east of `origin` (flat-earth, good to cm here)."""
    return (origin[0] + n / 111_200.0, origin[1] + e / (111_200.0 * math.cos(math.radians(origin[0]))))


async def _flight(api_port):
    drone = await _connect(api_port)
    try:
        origin = await armable_origin(drone)
        keep_out = [Point(*_at(origin, n, e)) for n, e in ((-10, 20), (10, 20), (10, 30), (-10, 30))]
        fence = GeofenceData(polygons=[Polygon(keep_out, FenceType.EXCLUSION)],
                             circles=[Circle(Point(*origin), 80.0, FenceType.INCLUSION)])
        await drone.geofence.upload_geofence(fence)
        items = await drone.mission_raw.download_geofence()
        await drone.param.set_param_int("RTL_TYPE", 0)
        await drone.param.set_param_float("RTL_RETURN_ALT", 5.0)
        rally_lat, rally_lon = _at(origin, 30.0, 0.0)
        await drone.mission_raw.upload_rally_points([RawItem(
            0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_RALLY_POINT, 1, 0, 0.0, 0.0, 0.0, 0.0,
            int(round(rally_lat * 1e7)), int(round(rally_lon * 1e7)), 0.0, M.MAV_MISSION_TYPE_RALLY)])
        rally = await drone.mission_raw.download_rallypoints()
        await drone.action.set_takeoff_altitude(5.0)
        await drone.action.arm()
        await drone.action.takeoff()
        await _first(drone.telemetry.position(), lambda p: p.relative_altitude_m > 4.5, 30)
        home = await _first(drone.telemetry.home(), lambda h: True, 5)
        refused = None
        try:
            await drone.action.goto_location(*_at(origin, 0.0, 25.0), home.absolute_altitude_m + 5.0, math.nan)
        except ActionError as err:
            refused = err
        await asyncio.sleep(2.0)   # acknowledged and not flown (PX4: "Reposition is outside geofence")
        stayed = await _first(drone.telemetry.position(), lambda p: True, 5)
        east = (stayed.longitude_deg - origin[1]) * 111_200.0 * math.cos(math.radians(origin[0]))
        refused = (refused, east)
        goal = _at(origin, 40.0, 0.0)
        await drone.action.goto_location(*goal, home.absolute_altitude_m + 5.0, math.nan)
        await _first(drone.telemetry.position(), lambda p: abs(p.latitude_deg - goal[0]) * 111_200 < 1.0, 60)
        await drone.action.return_to_launch()
        await _first(drone.telemetry.armed(), lambda a: not a, 90)
        landed = await _first(drone.telemetry.position(), lambda p: True, 5)
        await drone.geofence.clear_geofence()
        after_clear = await drone.mission_raw.download_geofence()
        return items, rally, refused, landed, (rally_lat, rally_lon), origin, after_clear
    finally:
        drone._stop_mavsdk_server()


@pytest.mark.slow
def test_mavsdk_geofence_upload_and_rtl_to_a_rally_point(standalone_sitl):
    _proc, _gcs, api_port = standalone_sitl
    items, rally, refused, landed, rally_point, origin, after_clear = asyncio.run(_flight(api_port))
    commands = [i.command for i in items]
    assert commands.count(M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION) == 4
    assert commands.count(M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION) == 1
    assert all(i.mission_type == M.MAV_MISSION_TYPE_FENCE for i in items)
    circle = next(i for i in items if i.command == M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION)
    assert circle.param1 == pytest.approx(80.0)
    assert [i.command for i in rally] == [M.MAV_CMD_NAV_RALLY_POINT]
    error, east = refused   # the go-to into the exclusion polygon: accepted, not flown
    assert error is None and abs(east) < 1.5, refused
    north = (landed.latitude_deg - origin[0]) * 111_200.0
    east = (landed.longitude_deg - origin[1]) * 111_200.0 * math.cos(math.radians(origin[0]))
    # from 40 m north the rally point (30 m north) is closer than home: RTL landed on it
    assert math.hypot(north - 30.0, east) < 1.5, (north, east)
    assert after_clear == []
