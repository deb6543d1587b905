"""The MAVLink dialect, PX4 mode numbering and small message builders shared by the core.

PX4 custom modes (px4_custom_mode.h): ``custom_mode = main_mode << 16 | sub_mode << 24``.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import Enum

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.mavlink import event_messages  # noqa: F401  (EVENT 410-413, COMPONENT_METADATA: registered)

__all__ = ["mavlink2", "Mode", "mode_from_custom", "parse_mode", "mode_key", "MODE_BY_NAME", "heartbeat_message",
           "statustext", "statustext_chunks", "expand_statustexts",
           "command_ack", "LinkTimer", "QP_CMD_ADDITIVE_FAULT", "QP_CMD_LEMNISCATE",
           "MAVLINK_MSG_ID_PROTOCOL_VERSION", "MAVLink_protocol_version_message", "STATUSTEXT_LEN", "ChunkIds"]

# PX4 main modes and AUTO sub-modes.
PX4_MAIN_MANUAL, PX4_MAIN_ALTCTL, PX4_MAIN_POSCTL, PX4_MAIN_AUTO = 1, 2, 3, 4
PX4_MAIN_ACRO, PX4_MAIN_OFFBOARD, PX4_MAIN_STABILIZED = 5, 6, 7
PX4_SUB_READY, PX4_SUB_TAKEOFF, PX4_SUB_LOITER, PX4_SUB_MISSION = 1, 2, 3, 4
PX4_SUB_RTL, PX4_SUB_LAND = 5, 6
PX4_SUB_FOLLOW_TARGET = 8

QP_CMD_ADDITIVE_FAULT = mavlink2.MAV_CMD_USER_1
"""31010, quadpilot's additive actuator fault (the paper's fault model, eq. (1)):

param1 thrust deviation [N], param2..4 roll, pitch, yaw torque deviations [N m] (core body
axes, the torques of eq. (1)), param5 switch-on simulation time [s] (NaN or negative: now).
All zero clears the fault. Answered DENIED for non-finite or out-of-range values, UNSUPPORTED
when the plant cannot apply additive faults."""

QP_CMD_LEMNISCATE = mavlink2.MAV_CMD_USER_2
"""31011, quadpilot's lemniscate mission item (eq. (19)), flown from where the previous item
ended (the curve starts there, centre ``n_a`` to the West): param1 half-width n_a [m],
param2 number of turns, param3 angular rate w [rad/s] (0: the paper's 1 rad/s), param4 ramp
time T_r [s] (0: the paper's form, a step in the velocity reference). Position fields unused
(frame MAV_FRAME_MISSION)."""


class Mode(Enum):
    """The flight modes: the one table of a mode's numbers and names (PX4 commander's
    px4_custom_mode.h and vehicle_status NAVIGATION_STATE_*).

    A row is ``(main, sub, nav_state, aliases, manual)``: PX4 main and AUTO sub-mode (the
    HEARTBEAT's custom_mode), PX4's vehicle_status.nav_state (the ULog), other names a
    ground station may type ("HOLD"), and whether the mode flies on stick input (base_mode
    MANUAL_INPUT). A member's ``value`` is ``(main, sub)``. A new mode is one row here plus
    its behaviour (the commander's transitions, the navigator's set-points).
    """

    #          main              sub               nav_state  aliases         manual
    MANUAL = (PX4_MAIN_MANUAL, 0, 0, (), True)
    ALTCTL = (PX4_MAIN_ALTCTL, 0, 1, ("ALTITUDE",), True)
    POSCTL = (PX4_MAIN_POSCTL, 0, 2, ("POSITION",), True)
    TAKEOFF = (PX4_MAIN_AUTO, PX4_SUB_TAKEOFF, 17, (), False)
    LOITER = (PX4_MAIN_AUTO, PX4_SUB_LOITER, 4, ("HOLD",), False)
    MISSION = (PX4_MAIN_AUTO, PX4_SUB_MISSION, 3, (), False)
    RTL = (PX4_MAIN_AUTO, PX4_SUB_RTL, 5, ("RETURN",), False)
    LAND = (PX4_MAIN_AUTO, PX4_SUB_LAND, 18, (), False)
    FOLLOW_TARGET = (PX4_MAIN_AUTO, PX4_SUB_FOLLOW_TARGET, 19, ("FOLLOW_ME", "FOLLOW"), False)
    OFFBOARD = (PX4_MAIN_OFFBOARD, 0, 14, (), False)
    STABILIZED = (PX4_MAIN_STABILIZED, 0, 15, ("STAB",), True)

    def __new__(cls, main: int, sub: int, nav_state: int, aliases: tuple, manual: bool):
        mode = object.__new__(cls)
        mode._value_ = (main, sub)
        mode.nav_state = nav_state
        mode.aliases = aliases
        mode.manual = manual
        return mode

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return (main << 16) | (sub << 24)

    @property
    def display_name(self) -> str:
        """PX4's name of the mode: "AUTO.MISSION", "POSCTL", "OFFBOARD", ..."""
        return f"AUTO.{self.name}" if self.value[0] == PX4_MAIN_AUTO else self.name

    @property
    def base_mode_flags(self) -> int:
        """base_mode bits describing the mode (without SAFETY_ARMED)."""
        f = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.manual:
            return f | mavlink2.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        return f | mavlink2.MAV_MODE_FLAG_AUTO_ENABLED | mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED


_MODE_BY_NUMBERS = {mode.value: mode for mode in Mode}


def mode_from_custom(main: int, sub: int) -> Mode | None:
    """The Mode of PX4 (main, sub) numbers; None if unknown. AUTO needs a sub-mode; another main
    mode is the row of its exact sub-mode if there is one (POSCTL's ORBIT would be), else the
    row of the main mode whatever the sub-mode (QGC sends 0)."""
    exact = _MODE_BY_NUMBERS.get((main, sub))
    if exact is not None or main == PX4_MAIN_AUTO:
        return exact
    return _MODE_BY_NUMBERS.get((main, 0))


def mode_key(name: str) -> str:
    """A mode name as typed, normalised: upper case, "-" as "_", no "AUTO." / "AUTO_" prefix."""
    key = str(name).strip().upper().replace("-", "_")
    for prefix in ("AUTO.", "AUTO_"):
        if key.startswith(prefix):
            key = key[len(prefix):]
    return key


MODE_BY_NAME = {key: mode for mode in Mode for key in (mode.name,) + mode.aliases}
"""Mode by every name a ground station may use for it (`mode_key` form): "MISSION", "HOLD", ..."""


def parse_mode(name: str) -> Mode:
    """The PX4 mode of a name, case-insensitive: "AUTO.MISSION" or "MISSION", "AUTO.LOITER",
    "LOITER" or "HOLD", "RTL" or "RETURN", "LAND", "TAKEOFF", "FOLLOW_TARGET" or "FOLLOW_ME",
    "POSCTL", "ALTCTL", "OFFBOARD", "STABILIZED" or "STAB".

    Raises
    ------
    ValueError
        Unknown name (the message lists the known ones).
    """
    mode = MODE_BY_NAME.get(mode_key(name))
    if mode is None:
        known = ", ".join(m.display_name for m in Mode)
        raise ValueError(f"unknown mode {name!r}; known: {known}")
    return mode


STATUSTEXT_LEN = 50
"""Characters in one STATUSTEXT."""


def heartbeat_message(mode: Mode, armed: bool, system_status: int):
    """HEARTBEAT of a PX4 quadrotor in `mode` (MAVLink 2, mavlink_version 3)."""
    base = mode.base_mode_flags | (mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, base,
                                              mode.custom_mode, system_status, 3)


def statustext(severity: int, text: str) -> mavlink2.MAVLink_statustext_message:
    """STATUSTEXT of `text` (id 0, one chunk).

    A text longer than 50 characters carries the first 50 and keeps the whole text in the
    message's ``full_text`` attribute; the vehicle façade sends such a message as chunks
    (:func:`expand_statustexts`), so a caller never has to split it.
    """
    msg = mavlink2.MAVLink_statustext_message(severity, text[:STATUSTEXT_LEN].encode("ascii", "replace"), 0, 0)
    if len(text) > STATUSTEXT_LEN:
        msg.full_text = text
    return msg


def statustext_chunks(severity: int, text: str, chunk_id: int) -> list:
    """STATUSTEXT chunks of a long text (MAVLink 2 ``id`` / ``chunk_seq``), cut every 50 characters.

    A text of at most 50 characters is one message with id 0. Longer text gets the non-zero
    `chunk_id` in every chunk, chunk_seq 0, 1, ... The protocol ends a sequence at the first
    chunk with a NUL, so every chunk but the last is exactly 50 characters; PX4 cuts the text
    there, whatever the character, so a receiver that joins the chunks (MAVSDK, QGroundControl,
    MAVProxy) shows the text as it was. A last chunk of exactly 50 characters is followed by an
    empty one (the NUL that ends the text).
    """
    if len(text) <= STATUSTEXT_LEN:
        return [statustext(severity, text)]
    pieces = [text[i:i + STATUSTEXT_LEN] for i in range(0, len(text), STATUSTEXT_LEN)]
    if len(pieces[-1]) == STATUSTEXT_LEN:
        pieces.append("")
    return [mavlink2.MAVLink_statustext_message(severity, p.encode("ascii", "replace"), chunk_id, i)
            for i, p in enumerate(pieces)]


class ChunkIds:
    """Chunk ids 1..65535, in turn."""

    def __init__(self):
        self.last = 0

    def next(self) -> int:
        self.last = self.last % 65535 + 1
        return self.last


def expand_statustexts(messages: list, ids: ChunkIds | None = None, pairs: bool = False) -> list:
    """`messages` with every long STATUSTEXT (one with ``full_text``) replaced by its chunks.

    `pairs`: the list holds (link, message) pairs (poll output); otherwise bare messages.
    `ids` hands out the chunk ids (a :class:`ChunkIds` per vehicle).
    """
    if not any(getattr(m[1] if pairs else m, "full_text", None) for m in messages):
        return messages
    ids = ids or ChunkIds()
    out = []
    for item in messages:
        link, msg = item if pairs else (None, item)
        text = getattr(msg, "full_text", None)
        if text is None:
            out.append(item)
            continue
        chunks = statustext_chunks(msg.severity, text, ids.next())
        out.extend((link, c) for c in chunks) if pairs else out.extend(chunks)
    return out




# -- PROTOCOL_VERSION (300): in the common dialect, missing from pymavlink's generated module --------
MAVLINK_MSG_ID_PROTOCOL_VERSION = 300


class MAVLink_protocol_version_message(mavlink2.MAVLink_message):
    """PROTOCOL_VERSION (300): version, min_version, max_version (100 x the MAVLink version),
    spec_version_hash and library_version_hash (8 bytes each). The pymavlink release in use
    does not generate it; the wire layout and CRC extra (217) are the common dialect's."""

    id = MAVLINK_MSG_ID_PROTOCOL_VERSION
    msgname = "PROTOCOL_VERSION"
    fieldnames = ["version", "min_version", "max_version", "spec_version_hash", "library_version_hash"]
    ordered_fieldnames = fieldnames
    fieldtypes = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]
    fielddisplays_by_name: dict = {}
    fieldenums_by_name: dict = {}
    fieldunits_by_name: dict = {}
    native_format = bytearray(b"<HHHBB")
    orders = [0, 1, 2, 3, 4]
    lengths = [1, 1, 1, 8, 8]
    array_lengths = [0, 0, 0, 8, 8]
    crc_extra = 217
    unpacker = struct.Struct("<HHH8s8s")
    instance_field = None
    instance_offset = -1

    def __init__(self, version: int, min_version: int, max_version: int, spec_version_hash: bytes,
                 library_version_hash: bytes):
        mavlink2.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = None
        self._instance_offset = -1
        self.version, self.min_version, self.max_version = version, min_version, max_version
        self.spec_version_hash = bytes(spec_version_hash)
        self.library_version_hash = bytes(library_version_hash)

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav, self.crc_extra, self.unpacker.pack(
            self.version, self.min_version, self.max_version, self.spec_version_hash,
            self.library_version_hash), force_mavlink1=force_mavlink1)


def command_ack(command: int, result: int, target_system: int = 0, target_component: int = 0,
                progress: int = 0, result_param2: int = 0) -> mavlink2.MAVLink_command_ack_message:
    return mavlink2.MAVLink_command_ack_message(command, result, progress, result_param2,
                                                target_system, target_component)


@dataclass
class LinkTimer:
    """Age of the last event on a link to the outside, on both clocks.

    The link counts as lost only when its timeout has passed in simulation time AND in
    wall-clock time, so neither a simulation running faster than real time nor a paused one
    trips it falsely.
    """

    t_sim: float = -math.inf
    t_wall: float = -math.inf

    @property
    def seen(self) -> bool:
        return self.t_sim > -math.inf

    def mark(self, t_sim: float, t_wall: float) -> None:
        self.t_sim, self.t_wall = t_sim, t_wall

    def expired(self, t_sim: float, t_wall: float, timeout: float) -> bool:
        """True when `timeout` [s] has passed since the last mark on both clocks."""
        return (t_sim - self.t_sim) > timeout and (t_wall - self.t_wall) > timeout
