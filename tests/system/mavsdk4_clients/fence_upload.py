"""MAVSDK 4.x MissionRaw geofence uploads, one after the other, each followed by a download: the
uploads come as JSON from the test (tests/system/test_fence_upload.py), each a list of
[command, param1, latitude 1e-7 deg, longitude 1e-7 deg] fence items in MAV_FRAME_GLOBAL_INT.
Reports, per upload, MAVSDK's result name and the items downloaded after it (the same form).

usage: fence_upload.py URL UPLOADS_JSON_FILE"""
import json
import sys

from common4 import connect, report, wait
from mavsdk.plugins.mission_raw import MissionItem, MissionRaw, MissionRawError
from mavsdk.plugins.telemetry import Telemetry
from pymavlink.dialects.v20 import common as M

with open(sys.argv[2]) as f:
    uploads = json.load(f)
sdk, system = connect(sys.argv[1])
raw = MissionRaw(system)
wait("home", Telemetry(system).health, lambda h: h.is_home_position_ok, 30)
outcomes = []
for items in uploads:
    # MAVSDK wants a current item (the first), as PX4's own test sends it
    fence = [MissionItem(seq, M.MAV_FRAME_GLOBAL_INT, command, int(seq == 0), 0, param1, 0.0, 0.0, 0.0, x, y, 0.0,
                         M.MAV_MISSION_TYPE_FENCE) for seq, (command, param1, x, y) in enumerate(items)]
    try:
        result = raw.upload_geofence(fence).name
    except MissionRawError as e:
        result = e.result.name
    stored = [[i.command, i.param1, i.x, i.y] for i in raw.download_geofence()]
    outcomes.append([result, stored])
report(outcomes=outcomes)
sdk.destroy()
