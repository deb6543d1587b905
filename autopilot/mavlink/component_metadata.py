"""Component metadata (pure): how a ground station learns to decode quadpilot's events.

The component information protocol (https://mavlink.io/en/services/component_information.html)
as MAVSDK (`MavlinkComponentMetadata`) and QGroundControl use it with PX4:

1. The client asks for COMPONENT_METADATA (397) with MAV_CMD_REQUEST_MESSAGE; the reply names
   the *general* metadata file (``uri``, an ``mftp://`` path on the vehicle's MAVLink FTP
   server) and its CRC (``file_crc``: the client's cache key).
2. The general file (``{"version": 1, "metadataTypes": [...]}``) lists one entry per metadata
   type: here only COMP_METADATA_TYPE_EVENTS (4), with its ``uri`` and ``fileCrc``. No
   translation URIs: MAVSDK then skips translations.
3. The client downloads the events file (`autopilot.mavlink.event_catalog.events_json`) over FTP
   and decodes every EVENT with it; events that arrive before the file are held and decoded
   once it is loaded (MAVSDK keeps up to 50).

Both files are plain JSON (PX4 serves ``.xz``; MAVSDK and QGC decompress only names ending in
``.xz`` / ``.lzma`` and read others as they are). CRCs are CRC-32 (zlib's) of the bytes served.
"""
from __future__ import annotations

import json
import zlib

from autopilot.mavlink.event_catalog import events_json
from autopilot.mavlink.event_messages import (
    COMP_METADATA_TYPE_EVENTS,
    URI_LEN,
    MAVLink_component_metadata_message,
)

__all__ = ["GENERAL_PATH", "EVENTS_PATH", "general_json", "metadata_files", "component_metadata_message"]

GENERAL_PATH = "etc/extras/component_general.json"
"""Where the general metadata file is on the FTP tree (PX4's name, uncompressed)."""
EVENTS_PATH = "etc/extras/all_events.json"
"""Where the events metadata file is (PX4's name, uncompressed)."""


def _uri(path: str) -> str:
    return "mftp://" + path


def general_json(events: bytes) -> bytes:
    """The general metadata file, naming the events file and its CRC."""
    doc = {"version": 1, "metadataTypes": [
        {"type": COMP_METADATA_TYPE_EVENTS, "uri": _uri(EVENTS_PATH), "fileCrc": zlib.crc32(events)}]}
    return json.dumps(doc, indent=1).encode()


def metadata_files() -> dict[str, bytes]:
    """FTP path -> bytes of both files (static from boot, as PX4's)."""
    events = events_json()
    return {GENERAL_PATH: general_json(events), EVENTS_PATH: events}


_GENERAL = metadata_files()[GENERAL_PATH]
_GENERAL_CRC = zlib.crc32(_GENERAL)
assert len(_uri(GENERAL_PATH)) < URI_LEN


def component_metadata_message(t: float):
    """COMPONENT_METADATA at simulation time t [s]."""
    return MAVLink_component_metadata_message(int(max(t, 0.0) * 1000.0) & 0xFFFFFFFF, _GENERAL_CRC,
                                              _uri(GENERAL_PATH))
