"""PX4's fence-upload checks (its test_fence_upload.py) in our words, against the vehicle of
`sitl up` over real UDP, with three clients in turn: pymavlink's mission protocol
(MAV_MISSION_TYPE_FENCE), MAVSDK 3.x and MAVSDK 4.x MissionRaw ``upload_geofence``.

Every client makes the same uploads, each followed by a download:

- an inclusion triangle around home (3 km to each vertex, param1 = 3 vertices): accepted, and
  downloaded item for item as sent;
- the triangle with its second vertex replaced by an exclusion vertex, by a vertex saying 4
  vertices, or by an exclusion circle: refused as invalid (MAV_MISSION_INVALID_PARAM1; MAVSDK's
  INVALID_ARGUMENT), and each time the triangle uploaded again is accepted (no half polygon left
  over from the refused one);
- every vertex saying 4, NaN, inf, -inf, -1, 2, 64.5 (65 after rounding: PX4 stores 64 fence
  items) or 65536 vertices: refused as invalid; saying 2.5 or 3.4: accepted, stored as 3;
- a NAV_WAYPOINT in a fence upload: MAV_MISSION_UNSUPPORTED.

After each upload the vehicle holds the triangle: a refused upload changes nothing. The
lockstep twin of these checks is tests/autopilot/vehicle/test_geofence.py.
"""
import asyncio
import json
import math
import warnings

import pytest
from pymavlink.dialects.v20 import common as M

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # the package's notice that 4.x is a different binding
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk.mission_raw import MissionItem, MissionRawError
    from test_mavlink_mavsdk import _connect

FENCE = M.MAV_MISSION_TYPE_FENCE
POLY_IN, POLY_OUT = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
MAV_INVALID = (M.MAV_MISSION_INVALID,) + tuple(range(M.MAV_MISSION_INVALID_PARAM1, M.MAV_MISSION_INVALID_PARAM7 + 1))
MAV_OUTCOME = {M.MAV_MISSION_ACCEPTED: "SUCCESS", M.MAV_MISSION_UNSUPPORTED: "UNSUPPORTED",
               **{r: "INVALID_ARGUMENT" for r in MAV_INVALID}}
"""A MISSION_ACK result as MAVSDK reports it (MAVSDK's MissionRawResult names)."""


def _uploads(lat0_deg: float, lon0_deg: float):
    """[(label, items, expected)]: the uploads in order; an item is [command, param1, lat 1e-7
    deg, lon 1e-7 deg]; the triangle comes first."""
    def item(command, param1, north_m, east_m):
        lat = lat0_deg + north_m / 111_200.0
        lon = lon0_deg + east_m / (111_200.0 * math.cos(math.radians(lat0_deg)))
        return [command, param1, round(lat * 1e7), round(lon * 1e7)]

    triangle = [item(POLY_IN, 3.0, 3000.0 * math.cos(a), 3000.0 * math.sin(a))
                for a in (0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0)]
    uploads = [("triangle", triangle, "SUCCESS")]
    _, _, x1, y1 = triangle[1]
    for label, changed in (("an exclusion vertex", [POLY_OUT, 3.0, x1, y1]), ("a vertex of 4", [POLY_IN, 4.0, x1, y1]),
                           ("a circle", item(M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 50.0, 500.0, -500.0))):
        uploads += [(f"triangle with {label}", [triangle[0], changed, triangle[2]], "INVALID_ARGUMENT"),
                    (f"triangle after the one with {label}", triangle, "SUCCESS")]
    for count, expected in [(c, "INVALID_ARGUMENT") for c in (4.0, math.nan, math.inf, -math.inf, -1.0, 2.0,
                                                               64.5, 65536.0)] + [(2.5, "SUCCESS"), (3.4, "SUCCESS")]:
        uploads.append((f"vertex count {count}", [[c, count, x, y] for c, _, x, y in triangle], expected))
    _, _, x0, y0 = triangle[0]
    uploads.append(("a waypoint", [[M.MAV_CMD_NAV_WAYPOINT, 0.0, x0, y0]], "UNSUPPORTED"))
    return triangle, uploads


@pytest.fixture(scope="module")
def vehicle(standalone_sitl):
    """The shared vehicle, its home (lat, lon) [deg] and a pymavlink GCS on its GCS link."""
    from sitl_process import GroundStation

    _proc, gcs_port, api_port = standalone_sitl
    gcs = GroundStation(gcs_port)
    try:
        gcs.connect(120.0)
        pos = gcs.recv("GLOBAL_POSITION_INT", lambda m: m.lat != 0, timeout=30.0)
        yield {"gcs": gcs, "api_port": api_port, "home": (pos.lat * 1e-7, pos.lon * 1e-7)}
        gcs.drain()   # the telemetry queued while the MAVSDK clients ran
        _clear(gcs)   # the module leaves no fence behind
    finally:
        gcs.close()


def _clear(gcs):
    gcs.mav.mission_clear_all_send(gcs.conn.target_system, 1, FENCE)
    return gcs.recv("MISSION_ACK", lambda m: m.mission_type == FENCE)


def _check(outcomes, triangle, uploads):
    """Each upload had its expected result, and the triangle was stored after each."""
    assert len(outcomes) == len(uploads)
    for (label, _items, expected), (result, stored) in zip(uploads, outcomes):
        assert result == expected, label
        assert [list(i) for i in stored] == triangle, f"{label}: the stored fence changed"


# -- the three clients ---------------------------------------------------------------------------
def _pymavlink_upload(gcs, items):
    """The fence protocol by hand: MISSION_COUNT, each MISSION_REQUEST_INT answered; the ACK's result."""
    gcs.mav.mission_count_send(gcs.conn.target_system, 1, len(items), FENCE)
    while True:
        m = gcs.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], lambda m: m.mission_type == FENCE)
        if m.get_type() == "MISSION_ACK":
            return m.type
        command, param1, x, y = items[m.seq]
        gcs.mav.mission_item_int_send(gcs.conn.target_system, 1, m.seq, M.MAV_FRAME_GLOBAL_INT, command,
                                      int(m.seq == 0), 0, param1, 0.0, 0.0, 0.0, x, y, 0.0, FENCE)


def _pymavlink_download(gcs):
    gcs.mav.mission_request_list_send(gcs.conn.target_system, 1, FENCE)
    count = gcs.recv("MISSION_COUNT", lambda m: m.mission_type == FENCE).count
    stored = []
    for seq in range(count):
        gcs.mav.mission_request_int_send(gcs.conn.target_system, 1, seq, FENCE)
        m = gcs.recv("MISSION_ITEM_INT", lambda m, s=seq: m.seq == s and m.mission_type == FENCE)
        stored.append([m.command, m.param1, m.x, m.y])
    gcs.mav.mission_ack_send(gcs.conn.target_system, 1, M.MAV_MISSION_ACCEPTED, FENCE)
    return stored


async def _mavsdk3_uploads(api_port, uploads):
    drone = await _connect(api_port)
    try:
        outcomes = []
        for _label, items, _expected in uploads:
            fence = [MissionItem(seq, M.MAV_FRAME_GLOBAL_INT, command, int(seq == 0), 0, param1, 0.0, 0.0, 0.0, x, y,
                                 0.0, FENCE) for seq, (command, param1, x, y) in enumerate(items)]
            try:
                await drone.mission_raw.upload_geofence(fence)
                result = "SUCCESS"
            except MissionRawError as e:
                result = e._result.result.name
            stored = [[i.command, i.param1, i.x, i.y] for i in await drone.mission_raw.download_geofence()]
            outcomes.append((result, stored))
        return outcomes
    finally:
        drone._stop_mavsdk_server()


def test_fence_upload_pymavlink(vehicle):
    gcs = vehicle["gcs"]
    triangle, uploads = _uploads(*vehicle["home"])
    outcomes, results = [], []
    for _label, items, _expected in uploads:
        results.append(_pymavlink_upload(gcs, items))
        outcomes.append((MAV_OUTCOME.get(results[-1], str(results[-1])), _pymavlink_download(gcs)))
    _check(outcomes, triangle, uploads)
    # a vertex of another kind or count, a circle inside the polygon, a count out of bounds:
    # the parameter that is wrong (param1); the waypoint: UNSUPPORTED, as PX4
    assert set(r for r in results if r in MAV_INVALID) == {M.MAV_MISSION_INVALID_PARAM1}
    assert _clear(gcs).type == M.MAV_MISSION_ACCEPTED and _pymavlink_download(gcs) == []


def test_fence_upload_mavsdk3(vehicle):
    triangle, uploads = _uploads(*vehicle["home"])
    _check(asyncio.run(_mavsdk3_uploads(vehicle["api_port"], uploads)), triangle, uploads)


def test_fence_upload_mavsdk4(vehicle, mavsdk4, tmp_path):
    triangle, uploads = _uploads(*vehicle["home"])
    plan = tmp_path / "uploads.json"
    plan.write_text(json.dumps([items for _label, items, _expected in uploads]))   # NaN, Infinity as Python writes them
    r = mavsdk4.run("fence_upload", f"udpin://127.0.0.1:{vehicle['api_port']}", plan)
    _check(r["outcomes"], triangle, uploads)
