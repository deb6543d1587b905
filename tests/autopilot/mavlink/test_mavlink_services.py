"""Services of issue 14 in the socket-free simulation: PROTOCOL_VERSION, AUTOPILOT_VERSION,
FLIGHT_INFORMATION, TIMESYNC, SYSTEM_TIME, chunked STATUSTEXT, fence and rally types."""
import math

import pytest
from hypothesis import example, given
from hypothesis import strategies as st
from mavlink_helpers import Driver, M

from autopilot.mavlink.dialect import expand_statustexts, statustext, statustext_chunks
from autopilot.vehicle.messages import FLIGHT_SW_VERSION, encode_version


def _request(d, mid):
    return d.command(M.MAV_CMD_REQUEST_MESSAGE, mid)


def _packed_roundtrip(msg):
    """The message as a receiver parses it (packs with our ids, parses with the common dialect)."""
    mav = M.MAVLink(None, 1, 1)
    buf = msg.pack(mav)
    return buf, M.MAVLink(None, 255, 190)


def test_protocol_version_is_answered_both_ways():
    d = Driver()
    for replies in (d.command(M.MAV_CMD_REQUEST_PROTOCOL_VERSION), _request(d, 300)):
        assert replies[0].get_type() == "COMMAND_ACK" and replies[0].result == M.MAV_RESULT_ACCEPTED
        pv = replies[1]
        assert pv.get_type() == "PROTOCOL_VERSION"
        assert (pv.version, pv.min_version, pv.max_version) == (200, 100, 200)
        assert len(pv.spec_version_hash) == 8 and any(pv.spec_version_hash) and any(pv.library_version_hash)
        buf = pv.pack(M.MAVLink(None, 1, 1))
        assert buf[0] == 0xFD and buf[7:10] == bytes((44, 1, 0))  # MAVLink 2, message id 300


def test_autopilot_version_has_version_and_ids():
    d = Driver()
    av = _request(d, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)[1]
    assert av.flight_sw_version == FLIGHT_SW_VERSION == encode_version("0.1.0") == 0x000100FF
    assert av.uid != 0 and any(av.uid2) and av.vendor_id and av.product_id
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert encode_version("1.14.3") == (1 << 24) | (14 << 16) | (3 << 8) | 0xFF


def test_flight_information_records_arming_and_takeoff():
    d = Driver()
    d.vehicle.attach_shell(unix_time=1.7e9)
    d.run(10.0)
    fi = _request(d, M.MAVLINK_MSG_ID_FLIGHT_INFORMATION)[1]
    assert fi.arming_time_utc == 0 and fi.takeoff_time_utc == 0
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    t_arm = d.t
    d.command(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6 + [d.vehicle.home_alt_amsl + 3.0])
    d.run(5.0)
    fi = d.command(M.MAV_CMD_REQUEST_FLIGHT_INFORMATION)[1]
    assert fi.arming_time_utc == pytest.approx((1.7e9 + t_arm) * 1e6, abs=2e4)
    assert fi.takeoff_time_utc >= fi.arming_time_utc and fi.flight_uuid != 0
    assert fi.time_boot_ms == pytest.approx(d.t * 1000, abs=20)


def test_timesync_answers_requests_with_simulation_time():
    d = Driver()
    d.run(1.0)
    (reply,) = d.send(M.MAVLink_timesync_message(0, 123456789))
    assert reply.ts1 == 123456789 and reply.tc1 == pytest.approx(d.t * 1e9, abs=2e7)
    assert d.send(M.MAVLink_timesync_message(5, 6)) == []   # a reply to someone's request


def test_long_statustext_goes_out_in_chunks():
    text = "AUTO.FOLLOW_TARGET does not arm: take off first; mission refused: item 3 too far from home"
    msgs = expand_statustexts([statustext(M.MAV_SEVERITY_WARNING, text)])
    assert len(msgs) == 2 and {m.id for m in msgs} == {1} and [m.chunk_seq for m in msgs] == [0, 1]
    assert all(len(m.text) == 50 for m in msgs[:-1])                  # no NUL before the last chunk
    assert "".join(m.text for m in msgs) == text    # as MAVSDK, QGC and MAVProxy join them
    assert msgs[0].text == text[:50]                 # PX4's cut: every 50 characters
    short = statustext(M.MAV_SEVERITY_INFO, "short")
    assert expand_statustexts([short]) == [short] and short.id == 0


@given(st.text(alphabet="abc de", min_size=0, max_size=300))
@example("abc " * 12 + "abcdefghijklmnopqrstuvwxyz" * 2)   # a space at 47: the old word split padded it
@example("ab " * 40)                                           # a space at 50: the old split cut 51
def test_chunks_rejoin_to_the_text(text):
    chunks = statustext_chunks(6, text, 9)
    if len(text) <= 50:
        assert len(chunks) == 1 and chunks[0].id == 0
        return
    assert all(len(c.text) == 50 for c in chunks[:-1]) and len(chunks[-1].text) < 50
    assert [c.chunk_seq for c in chunks] == list(range(len(chunks)))
    assert "".join(c.text for c in chunks) == text


def test_statustext_from_a_command_is_chunked_on_the_wire():
    d = Driver()
    replies = d.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 99, 99)
    assert replies[0].result == M.MAV_RESULT_UNSUPPORTED
    texts = [m for m in replies if m.get_type() == "STATUSTEXT"]
    assert texts and all(len(m.text) <= 50 for m in texts)


@pytest.mark.parametrize("mission_type", [M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY])
def test_fence_and_rally_lists_start_empty(mission_type):
    """None stored at boot (count 0); an upload asks for its items in its own mission type
    (the fence and rally protocols: tests/autopilot/vehicle/test_geofence.py)."""
    d = Driver()
    (count,) = d.send(M.MAVLink_mission_request_list_message(1, 1, mission_type))
    assert count.get_type() == "MISSION_COUNT" and count.count == 0 and count.mission_type == mission_type
    (ack,) = d.send(M.MAVLink_mission_count_message(1, 1, 0, mission_type))
    assert ack.type == M.MAV_MISSION_ACCEPTED and ack.mission_type == mission_type
    (req,) = d.send(M.MAVLink_mission_count_message(1, 1, 3, mission_type))
    assert req.get_type() == "MISSION_REQUEST_INT" and req.seq == 0 and req.mission_type == mission_type


def test_protocol_version_over_udp():
    """A ground station's MAV_CMD_REQUEST_PROTOCOL_VERSION gets ACCEPTED and a PROTOCOL_VERSION
    frame (id 300, which this pymavlink cannot decode, so it is read from the raw frame)."""
    from sitl_process import GroundStation, standalone

    with standalone(speed=2.0) as (_proc, gcs_port, _api):
        gs = GroundStation(gcs_port)
        try:
            gs.connect()
            frames = []
            raw_hook = gs.conn.mav.parse_char

            def spy(c):
                frames.append(c.encode("latin-1") if isinstance(c, str) else bytes(c))
                return raw_hook(c)
            gs.conn.mav.parse_char = spy
            ack = gs.command(M.MAV_CMD_REQUEST_PROTOCOL_VERSION)
            assert ack.result == M.MAV_RESULT_ACCEPTED
            gs.recv("HEARTBEAT")
        finally:
            gs.close()
    blob = b"".join(frames)
    i = blob.find(bytes((0xFD,)))
    found = False
    while i >= 0 and not found:
        if blob[i + 7:i + 10] == bytes((44, 1, 0)):
            payload = blob[i + 10:i + 10 + blob[i + 1]].ljust(22, b"\0")
            found = payload[:6] == bytes((200, 0, 100, 0, 200, 0))
        i = blob.find(bytes((0xFD,)), i + 1)
    assert found
