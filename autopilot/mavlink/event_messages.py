"""The events protocol's messages and COMPONENT_METADATA (common.xml), which the pymavlink
release in use does not generate (pure).

EVENT (410), CURRENT_EVENT_SEQUENCE (411), REQUEST_EVENT (412), RESPONSE_EVENT_ERROR (413) and
COMPONENT_METADATA (397), with their common.xml wire layouts and CRC extras (160, 106, 33, 77,
182; `tests/autopilot/mavlink/test_events.py` recomputes them from the field lists). Each class
is a pymavlink message: built with its fields in definition order, packed by pymavlink's
framing (MAVLink 2 trailing-zero truncation, signing), and decoded by any pymavlink parser of a
module they are registered in (:func:`register`; `autopilot.mavlink.dialect` registers them in
the common dialect the endpoint parses with, so a REQUEST_EVENT from a ground station decodes).
"""
from __future__ import annotations

import struct

from pymavlink.dialects.v20 import common as mavlink2

__all__ = ["MAVLink_event_message", "MAVLink_current_event_sequence_message", "MAVLink_request_event_message",
           "MAVLink_response_event_error_message", "MAVLink_component_metadata_message", "MESSAGES", "register",
           "MAVLINK_MSG_ID_EVENT", "MAVLINK_MSG_ID_CURRENT_EVENT_SEQUENCE", "MAVLINK_MSG_ID_REQUEST_EVENT",
           "MAVLINK_MSG_ID_RESPONSE_EVENT_ERROR", "MAVLINK_MSG_ID_COMPONENT_METADATA",
           "MAV_EVENT_CURRENT_SEQUENCE_FLAGS_RESET", "MAV_EVENT_ERROR_REASON_UNAVAILABLE",
           "COMP_METADATA_TYPE_GENERAL", "COMP_METADATA_TYPE_EVENTS", "EVENT_ARGUMENTS_LEN", "URI_LEN"]

MAVLINK_MSG_ID_COMPONENT_METADATA = 397
MAVLINK_MSG_ID_EVENT = 410
MAVLINK_MSG_ID_CURRENT_EVENT_SEQUENCE = 411
MAVLINK_MSG_ID_REQUEST_EVENT = 412
MAVLINK_MSG_ID_RESPONSE_EVENT_ERROR = 413

MAV_EVENT_CURRENT_SEQUENCE_FLAGS_RESET = 1
"""CURRENT_EVENT_SEQUENCE.flags: the sequence was reset (a boot): receivers start over."""
MAV_EVENT_ERROR_REASON_UNAVAILABLE = 0
"""RESPONSE_EVENT_ERROR.reason: the event is no longer buffered."""
COMP_METADATA_TYPE_GENERAL = 0
COMP_METADATA_TYPE_EVENTS = 4
EVENT_ARGUMENTS_LEN = 40
URI_LEN = 100

_FORMAT = {"uint8_t": "B", "uint16_t": "H", "uint32_t": "I", "char": "s"}
_SIZE = {"uint8_t": 1, "uint16_t": 2, "uint32_t": 4, "char": 1}


def _message_class(class_name: str, msgname: str, msg_id: int, crc_extra: int, fields: list[tuple]):
    """A pymavlink message class from `fields`: (name, C type, array length or 0) in the XML's
    order. The wire order is MAVLink's: by type size, largest first, stable."""
    names = [f[0] for f in fields]
    wire = sorted(range(len(fields)), key=lambda i: -_SIZE[fields[i][1]])
    fmt = "<"
    lengths = []
    for i in wire:
        _, ctype, n = fields[i]
        fmt += (f"{n}s" if ctype == "char" else f"{n}{_FORMAT[ctype]}") if n else _FORMAT[ctype]
        lengths.append(n if n and ctype != "char" else 1)

    def __init__(self, *values):
        mavlink2.MAVLink_message.__init__(self, msg_id, msgname)
        self._fieldnames = names
        self._instance_field = None
        self._instance_offset = -1
        for (name, ctype, _), value in zip(fields, values, strict=True):
            if ctype == "char" and isinstance(value, bytes):   # as parsed: NUL-padded bytes
                value = value.split(b"\0", 1)[0].decode("utf-8", "replace")
            setattr(self, name, value)

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        flat = []
        for i in wire:
            name, ctype, n = fields[i]
            value = getattr(self, name)
            if ctype == "char":
                flat.append(value.encode() if isinstance(value, str) else bytes(value))
            elif n:
                flat.extend(value)
            else:
                flat.append(value)
        return self._pack(mav, crc_extra, struct.pack(fmt, *flat), force_mavlink1=force_mavlink1)

    attrs = dict(
        id=msg_id, msgname=msgname, fieldnames=names, ordered_fieldnames=[names[i] for i in wire],
        fieldtypes=[f[1] for f in fields], fielddisplays_by_name={}, fieldenums_by_name={},
        fieldunits_by_name={}, native_format=bytearray(fmt.encode()),
        orders=[wire.index(i) for i in range(len(fields))], lengths=lengths,
        array_lengths=[f[2] for f in fields], crc_extra=crc_extra, unpacker=struct.Struct(fmt),
        instance_field=None, instance_offset=-1, __init__=__init__, pack=pack,
        __doc__=f"{msgname} ({msg_id}): " + ", ".join(names) + " (common.xml).")
    return type(class_name, (mavlink2.MAVLink_message,), attrs)


MAVLink_component_metadata_message = _message_class(
    "MAVLink_component_metadata_message", "COMPONENT_METADATA", MAVLINK_MSG_ID_COMPONENT_METADATA, 182,
    [("time_boot_ms", "uint32_t", 0), ("file_crc", "uint32_t", 0), ("uri", "char", URI_LEN)])
MAVLink_event_message = _message_class(
    "MAVLink_event_message", "EVENT", MAVLINK_MSG_ID_EVENT, 160,
    [("destination_component", "uint8_t", 0), ("destination_system", "uint8_t", 0), ("id", "uint32_t", 0),
     ("event_time_boot_ms", "uint32_t", 0), ("sequence", "uint16_t", 0), ("log_levels", "uint8_t", 0),
     ("arguments", "uint8_t", EVENT_ARGUMENTS_LEN)])
MAVLink_current_event_sequence_message = _message_class(
    "MAVLink_current_event_sequence_message", "CURRENT_EVENT_SEQUENCE", MAVLINK_MSG_ID_CURRENT_EVENT_SEQUENCE, 106,
    [("sequence", "uint16_t", 0), ("flags", "uint8_t", 0)])
MAVLink_request_event_message = _message_class(
    "MAVLink_request_event_message", "REQUEST_EVENT", MAVLINK_MSG_ID_REQUEST_EVENT, 33,
    [("target_system", "uint8_t", 0), ("target_component", "uint8_t", 0), ("first_sequence", "uint16_t", 0),
     ("last_sequence", "uint16_t", 0)])
MAVLink_response_event_error_message = _message_class(
    "MAVLink_response_event_error_message", "RESPONSE_EVENT_ERROR", MAVLINK_MSG_ID_RESPONSE_EVENT_ERROR, 77,
    [("target_system", "uint8_t", 0), ("target_component", "uint8_t", 0), ("sequence", "uint16_t", 0),
     ("sequence_oldest_available", "uint16_t", 0), ("reason", "uint8_t", 0)])

MESSAGES = (MAVLink_component_metadata_message, MAVLink_event_message, MAVLink_current_event_sequence_message,
            MAVLink_request_event_message, MAVLink_response_event_error_message)


def register(module) -> None:
    """Make a pymavlink dialect `module` (its parsers) decode these messages; a message the
    module already defines is left as it is."""
    for cls in MESSAGES:
        module.mavlink_map.setdefault(cls.id, cls)


register(mavlink2)
