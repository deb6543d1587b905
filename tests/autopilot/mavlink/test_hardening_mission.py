"""A second ground station cannot abort another one's mission upload (issue 13, break 6):
MISSION_CLEAR_ALL from another client during an upload is refused with MAV_MISSION_DENIED, as a
second MISSION_COUNT is; the uploading client itself may still clear."""
from pymavlink.dialects.v20 import common as M

from autopilot.mavlink.mission import MissionTransfer

_rx = M.MAVLink(None)


def _from(sysid, msg):
    """`msg` as received from system `sysid` (packed and parsed: the source ids are real)."""
    return _rx.parse_buffer(msg.pack(M.MAVLink(None, sysid, 190)))[0]


def _item(seq):
    return M.MAVLink_mission_item_int_message(1, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT,
                                              0, 1, 0, 0, 0, 0, 473977420, 85455940, 5.0, 0)


def test_clear_all_from_another_client_does_not_abort_an_upload():
    done = []
    mt = MissionTransfer(lambda item, count: None, done.append, lambda: 0)
    (req,) = mt.handle(_from(255, M.MAVLink_mission_count_message(1, 1, 2, 0)), 0.0, 0.0)
    assert req.get_type() == "MISSION_REQUEST_INT" and req.seq == 0
    (ack,) = mt.handle(_from(254, M.MAVLink_mission_clear_all_message(1, 1, 0)), 0.1, 0.1)
    assert ack.get_type() == "MISSION_ACK" and ack.type == M.MAV_MISSION_DENIED and mt.uploading
    assert mt.handle(_from(255, _item(0)), 0.2, 0.2)[0].seq == 1
    (ack,) = mt.handle(_from(255, _item(1)), 0.3, 0.3)
    assert ack.type == M.MAV_MISSION_ACCEPTED and len(mt.items) == 2 and len(done[-1]) == 2
    # Between uploads anyone may clear; the uploading client may clear during its own upload.
    assert mt.handle(_from(254, M.MAVLink_mission_clear_all_message(1, 1, 0)), 0.4, 0.4)[0].type == \
        M.MAV_MISSION_ACCEPTED and mt.items == ()
    mt.handle(_from(255, M.MAVLink_mission_count_message(1, 1, 2, 0)), 0.5, 0.5)
    (ack,) = mt.handle(_from(255, M.MAVLink_mission_clear_all_message(1, 1, 0)), 0.6, 0.6)
    assert ack.type == M.MAV_MISSION_ACCEPTED and not mt.uploading
