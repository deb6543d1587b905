"""The events protocol (EVENT 410, CURRENT_EVENT_SEQUENCE 411, REQUEST_EVENT 412,
RESPONSE_EVENT_ERROR 413) and the metadata that decodes it (COMPONENT_METADATA 397, the general
and events JSON over MAVLink FTP), issue 20.

- the messages' CRC extras recomputed from common.xml's field lists, a pymavlink round trip;
- the sender (pure): sequence numbers, the 3 s CURRENT_EVENT_SEQUENCE with its RESET flag,
  re-sending on request, RESPONSE_EVENT_ERROR with the oldest buffered sequence, wrap-around,
  the reply bound;
- the catalogue: PX4's ids (FNV-1a, a number published by PX4 users), the JSON as libevents
  reads it;
- the lockstep vehicle (socket-free, pymavlink framing): COMPONENT_METADATA and both files over
  FTP with their CRCs, a geofence warning then an arming denial, each EVENT decoded here from
  the downloaded JSON by libevents' rules (not by the catalogue's own code) to PX4's texts.
The same over real sockets with pymavlink, MAVSDK 3.x and 4.x: tests/system/test_events_clients.py.
"""
import json
import struct
import zlib

import pytest
from mavlink_helpers import Driver, M, hover
from pymavlink.generator.mavcrc import x25crc
from test_geofence import CIRCLE_IN, _ack, _fence_item, _goto, _north, _said

from autopilot.mavlink import event_catalog as C
from autopilot.mavlink import event_messages as E
from autopilot.mavlink.component_metadata import EVENTS_PATH, GENERAL_PATH
from autopilot.mavlink.events import CAPACITY, CURRENT_SEQUENCE_INTERVAL_S, MAX_REPLIES, EventSender
from autopilot.mavlink.ftp import OP, Header, build_payload, parse_payload

# common.xml's field lists, in definition order: (type, name, array length).
COMMON_XML = {
    "COMPONENT_METADATA": [("uint32_t", "time_boot_ms", 0), ("uint32_t", "file_crc", 0), ("char", "uri", 100)],
    "EVENT": [("uint8_t", "destination_component", 0), ("uint8_t", "destination_system", 0),
              ("uint32_t", "id", 0), ("uint32_t", "event_time_boot_ms", 0), ("uint16_t", "sequence", 0),
              ("uint8_t", "log_levels", 0), ("uint8_t", "arguments", 40)],
    "CURRENT_EVENT_SEQUENCE": [("uint16_t", "sequence", 0), ("uint8_t", "flags", 0)],
    "REQUEST_EVENT": [("uint8_t", "target_system", 0), ("uint8_t", "target_component", 0),
                      ("uint16_t", "first_sequence", 0), ("uint16_t", "last_sequence", 0)],
    "RESPONSE_EVENT_ERROR": [("uint8_t", "target_system", 0), ("uint8_t", "target_component", 0),
                             ("uint16_t", "sequence", 0), ("uint16_t", "sequence_oldest_available", 0),
                             ("uint8_t", "reason", 0)],
}
SIZE = {"uint8_t": 1, "char": 1, "uint16_t": 2, "uint32_t": 4}


def _crc_extra(name, fields):
    """MAVLink's CRC extra: the name and the fields in wire order (by size, stable)."""
    crc = x25crc((name + " ").encode())
    for ctype, fname, n in sorted(fields, key=lambda f: -SIZE[f[0]]):
        crc.accumulate_str(ctype + " ")
        crc.accumulate_str(fname + " ")
        if n:
            crc.accumulate([n])
    return (crc.crc & 0xFF) ^ (crc.crc >> 8)


def test_crc_extras_and_wire_lengths_are_common_xml_s():
    for cls in E.MESSAGES:
        fields = COMMON_XML[cls.msgname]
        assert cls.crc_extra == _crc_extra(cls.msgname, fields), cls.msgname
        assert cls.unpacker.size == sum(SIZE[t] * (n or 1) for t, _, n in fields)
    assert E.MAVLink_event_message.unpacker.size == 53 and E.MAVLink_component_metadata_message.unpacker.size == 108


def test_messages_round_trip_through_pymavlink():
    tx, rx = M.MAVLink(None, 1, 1), M.MAVLink(None, 255, 190)
    ev = E.MAVLink_event_message(0, 0, 0x0102089D, 123456, 65535, 0x62, list(range(40)))
    got = rx.parse_buffer(ev.pack(tx))[0]
    assert got.get_type() == "EVENT" and (got.id, got.event_time_boot_ms, got.sequence, got.log_levels) == \
        (0x0102089D, 123456, 65535, 0x62) and list(got.arguments) == list(range(40))
    cm = rx.parse_buffer(E.MAVLink_component_metadata_message(7, 0xDEADBEEF, "mftp://a/b.json").pack(tx))[0]
    assert (cm.file_crc, cm.uri) == (0xDEADBEEF, "mftp://a/b.json")
    # MAVLink 2 truncates trailing zeros; the parser pads them back
    rq = rx.parse_buffer(E.MAVLink_request_event_message(1, 1, 5, 0).pack(tx))[0]
    assert (rq.first_sequence, rq.last_sequence, rq.target_component) == (5, 0, 1)


class _Request:
    """A REQUEST_EVENT as parsed from system 255, component 190."""

    def __init__(self, first, last):
        self.first_sequence, self.last_sequence = first, last

    @staticmethod
    def get_srcSystem():
        return 255

    @staticmethod
    def get_srcComponent():
        return 190


def test_sender_sequences_current_sequence_and_reset_flag():
    s = EventSender()
    first = s.poll(0.0)
    assert [m.get_type() for m in first] == ["CURRENT_EVENT_SEQUENCE"]
    assert (first[0].sequence, first[0].flags) == (65535, E.MAV_EVENT_CURRENT_SEQUENCE_FLAGS_RESET)
    assert s.poll(CURRENT_SEQUENCE_INTERVAL_S - 0.01) == []
    s.emit(2.5, 0x01000001, 0x64, b"\x07")
    s.emit(2.5, 0x01000002, 0x64)
    out = s.poll(CURRENT_SEQUENCE_INTERVAL_S)
    assert [(m.get_type(), m.sequence) for m in out] == \
        [("EVENT", 0), ("EVENT", 1), ("CURRENT_EVENT_SEQUENCE", 1)]
    assert out[0].event_time_boot_ms == 2500 and out[0].arguments[:2] == [7, 0] and len(out[0].arguments) == 40
    assert (out[0].destination_system, out[0].destination_component) == (0, 0)   # broadcast, as PX4
    assert out[2].flags == 0
    assert s.poll(3.5) == []   # nothing new, the period not over


def test_sender_resends_on_request_and_says_what_is_gone():
    s = EventSender()
    for k in range(CAPACITY + 5):   # 25 events: 0..4 dropped from the ring
        s.emit(0.01 * k, 0x01000000 + k, 0x66)
    s.poll(0.3)
    again = s.handle_request(_Request(10, 11))
    assert [(m.get_type(), m.sequence, m.id) for m in again] == [("EVENT", 10, 0x0100000A), ("EVENT", 11, 0x0100000B)]
    gone = s.handle_request(_Request(3, 3))[0]
    assert gone.get_type() == "RESPONSE_EVENT_ERROR"
    assert (gone.sequence, gone.sequence_oldest_available, gone.reason) == (3, 5, E.MAV_EVENT_ERROR_REASON_UNAVAILABLE)
    assert (gone.target_system, gone.target_component) == (255, 190)
    # not raised yet: the oldest after it (wrapping) is the oldest buffered
    ahead = s.handle_request(_Request(30, 30))[0]
    assert (ahead.get_type(), ahead.sequence_oldest_available) == ("RESPONSE_EVENT_ERROR", 5)
    # a whole-range request from outside costs at most MAX_REPLIES messages
    assert len(s.handle_request(_Request(0, 65535))) == MAX_REPLIES and s.refused_requests == 1


def test_sender_wraps_the_sequence():
    s = EventSender()
    s.latest_sequence = 65534
    for k in range(3):
        s.emit(1.0, 0x01000000 + k, 0x66)
    assert [e.sequence for e in s.buffered] == [65535, 0, 1]
    assert [m.sequence for m in s.handle_request(_Request(65535, 1))] == [65535, 0, 1]
    gone = s.handle_request(_Request(65534, 65534))[0]
    assert (gone.sequence, gone.sequence_oldest_available) == (65534, 65535)
    with pytest.raises(ValueError, match="at most 40"):
        s.emit(1.0, 1, 0x66, bytes(41))


def test_catalogue_ids_are_px4_s_and_arguments_pack_little_endian():
    # PX4's events::ID: FNV-1a 32 of the name, low 24 bits (133277 is the id PX4 v1.15 sends)
    assert C.sub_id("commander_arm_denied_resolve_failures") == 133277
    assert C.event_id("commander_arm_denied_resolve_failures") == 1 << 24 | 133277
    eid, levels, args = C.encode("commander_failsafe_enter_warn", 0x03000000 | 3 << 16, "emergency_geofence_breach")
    assert levels == C.LOG["warning"] << 4 | C.LOG["warning"]
    assert args == struct.pack("<IB", 0x03030000, 7)
    hold = C.encode("commander_failsafe_enter_hold", 0, "rtl", 5, "gcs_connection_loss")[2]
    assert hold == struct.pack("<IBHB", 0, 6, 5, 2)
    with pytest.raises(KeyError):
        C.encode("commander_failsafe_enter_warn", 0, "no_such_cause")
    with pytest.raises(ValueError, match="takes 1 arguments"):
        C.encode("commander_arm_denied_reason")


def test_events_json_is_what_libevents_reads():
    doc = json.loads(C.events_json())
    assert doc["version"] >= 1
    comp = doc["components"]["1"]
    assert comp["namespace"] == "px4"
    events = {k: ev for g in comp["event_groups"].values() for k, ev in g["events"].items()}
    assert set(events) == {str(C.sub_id(n)) for n in C.EVENTS}
    assert set(comp["event_groups"]["default"]["events"]) == {str(C.sub_id(n)) for n, e in C.EVENTS.items()
                                                              if e.group == "default"}
    for key, ev in events.items():
        assert 0 < int(key) < 1 << 24
        n_args = len(ev.get("arguments", []))
        placeholders = {int(p.split("}")[0].split(":")[0]) for p in ev["message"].split("{")[1:]}
        assert placeholders <= set(range(1, n_args + 1)), ev   # 1-based, each an argument
        for arg in ev.get("arguments", []):
            assert arg["type"] in comp["enums"] or arg["type"] in ("uint8_t", "uint16_t", "uint32_t")


# -- the vehicle, lockstep ---------------------------------------------------------------------------
def _decode(events_doc, msg):
    """An EVENT's message by libevents' rules from the downloaded JSON: the id's component and
    sub id, the arguments unpacked by their types, an enum shown by its entry's description."""
    comp = events_doc["components"][str(msg.id >> 24)]
    ev = comp["event_groups"]["default"]["events"][str(msg.id & 0xFFFFFF)]
    raw, text, offset = bytes(msg.arguments), ev["message"], 0
    for k, arg in enumerate(ev.get("arguments", []), start=1):
        enum = comp["enums"].get(arg["type"])
        base = enum["type"] if enum else arg["type"]
        fmt = {"uint8_t": "B", "uint16_t": "H", "uint32_t": "I"}[base]
        (value,) = struct.unpack_from("<" + fmt, raw, offset)
        offset += struct.calcsize(fmt)
        text = text.replace(f"{{{k}}}", enum["entries"][str(value)]["description"] if enum else str(value))
    return f"{comp['namespace']}/{ev['name']}", text, msg.log_levels & 0xF


def _shown(events_doc, d):
    """The EVENTs a ground station shows as messages: those of the "default" group (the health
    and arming check report's groups are shown apart, tests/autopilot/mavlink/test_health_report.py)."""
    shown = events_doc["components"]["1"]["event_groups"]["default"]["events"]
    return [m for m in d.of_type("EVENT") if str(m.id & 0xFFFFFF) in shown]


def _ftp_download(d, path: str) -> bytes:
    """OpenFileRO + ReadFile until the end, as MAVSDK downloads metadata; the file's bytes."""
    seq = 0

    def ask(opcode, offset=0, data=b"", size=None):
        nonlocal seq
        seq += 1
        h = Header(seq, 0, opcode, len(data) if size is None else size, 0, 0, offset, data)
        reply = d.send(M.MAVLink_file_transfer_protocol_message(0, 1, 1, build_payload(h)))[0]
        return parse_payload(reply.payload)

    opened = ask(OP.OPEN_FILE_RO, data=path.encode())
    assert opened.opcode == OP.ACK, path
    size = struct.unpack("<I", bytes(opened.data[:4]))[0]
    out = b""
    while len(out) < size:
        chunk = ask(OP.READ_FILE, offset=len(out), size=239)
        assert chunk.opcode == OP.ACK
        out += bytes(chunk.data)
    ask(OP.TERMINATE_SESSION)
    return out


def test_metadata_is_requested_and_downloaded_with_its_crcs():
    d = Driver()
    d.run(0.2)
    ack, cm = d.command(M.MAV_CMD_REQUEST_MESSAGE, E.MAVLINK_MSG_ID_COMPONENT_METADATA)
    assert ack.result == M.MAV_RESULT_ACCEPTED and cm.get_type() == "COMPONENT_METADATA"
    assert cm.uri == "mftp://" + GENERAL_PATH and cm.time_boot_ms == pytest.approx(d.t * 1000, abs=20)
    general = _ftp_download(d, GENERAL_PATH)
    assert zlib.crc32(general) == cm.file_crc
    doc = json.loads(general)
    assert doc["version"] == 1
    (entry,) = doc["metadataTypes"]
    assert entry["type"] == E.COMP_METADATA_TYPE_EVENTS and entry["uri"] == "mftp://" + EVENTS_PATH
    events = _ftp_download(d, EVENTS_PATH)
    assert zlib.crc32(events) == entry["fileCrc"] and json.loads(events) == json.loads(C.events_json())


def test_geofence_warning_and_arming_denial_are_events_with_px4_s_texts():
    """GF_ACTION 1: the breach is a geofence violation and a failsafe warning, the flight goes
    on; landed outside the fence, arming is denied for the breach. Each is an EVENT beside its
    STATUSTEXT, decoded from the vehicle's own JSON; a lost one is sent again on request."""
    d = Driver({"GF_ACTION": 1})
    hover(d, 3.0)
    doc = json.loads(C.events_json())
    assert _goto(d, 30.0) == M.MAV_RESULT_ACCEPTED
    d.run(0.2)
    assert _ack(d, [_fence_item(d, 0, CIRCLE_IN, 0.0, 0.0, 20.0)]).type == M.MAV_MISSION_ACCEPTED
    d.out.clear()
    d.run_until(lambda: _north(d) > 29.0, 30)
    said = [_decode(doc, m) for m in _shown(doc, d)]
    assert said == [("px4/navigator_geofence_violation", "Geofence violation: approaching or outside geofence", 4),
                    ("px4/commander_failsafe_enter_warn", "Failsafe warning: Emergency geofence breach", 4)]
    assert "Failsafe warning: Emergency geofence breach" in _said(d)   # the STATUSTEXT stays
    d.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, float("nan"), float("nan"), float("nan"), 0)
    d.run_until(lambda: not d.vehicle.armed, 60)
    d.run(1.0)
    d.out.clear()
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].result == M.MAV_RESULT_TEMPORARILY_REJECTED
    d.run(0.02)
    (denied,) = _shown(doc, d)
    assert _decode(doc, denied) == ("px4/commander_arm_denied_reason", "Arming denied: Emergency geofence breach", 2)
    assert "Preflight Fail: Emergency geofence breach" in _said(d)
    # CURRENT_EVENT_SEQUENCE says the latest; a receiver that missed it asks again
    d.run(CURRENT_SEQUENCE_INTERVAL_S)
    assert d.of_type("CURRENT_EVENT_SEQUENCE")[-1].sequence == denied.sequence
    again = d.send(E.MAVLink_request_event_message(1, 1, denied.sequence, denied.sequence))
    assert [(m.get_type(), m.sequence, m.id) for m in again] == [("EVENT", denied.sequence, denied.id)]


def test_gcs_loss_failsafe_is_an_event_with_its_hold_delay():
    """NAV_DLL_ACT 2 (return) after COM_DL_LOSS_T 5 s without a GCS heartbeat (the fake wall clock
    at the simulation's pace): PX4's "GCS connection loss: switching to RTL in 5 seconds"
    (COM_FAIL_ACT_T's hold first), its arguments the user's mode (Hold), RTL, 5 s, the cause."""
    d = Driver({"NAV_DLL_ACT": 2, "COM_DL_LOSS_T": 5.0}, speed=1.0)
    hover(d, 3.0)
    doc = json.loads(C.events_json())
    d.out.clear()
    d.run(6.0, heartbeat=False)
    (ev,) = _shown(doc, d)
    assert _decode(doc, ev) == ("px4/commander_failsafe_enter_hold",
                                "GCS connection loss: switching to RTL in 5 seconds", 2)
    assert struct.unpack_from("<I", bytes(ev.arguments))[0] == (4 << 16 | 3 << 24)   # AUTO.LOITER
    assert "Failsafe: GCS connection lost" in _said(d)
