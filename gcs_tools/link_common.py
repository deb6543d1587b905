"""What the ground-station client's parts share: its errors, MAVLink enum and command names,
PX4 mode names, local NED <-> geodetic (pure; no connection)."""
from __future__ import annotations

from autopilot import frames
from autopilot.mavlink.dialect import QP_CMD_ADDITIVE_FAULT, QP_CMD_LEMNISCATE, Mode, mode_from_custom, parse_mode
from autopilot.mavlink.dialect import mavlink2 as M

__all__ = ["LinkError", "LinkTimeout", "CommandRefused", "MissionError", "ParamError", "enum_name", "command_name",
           "mode_display_name", "parse_mode", "mode_name", "ned_to_global", "global_to_ned", "message_text"]

# =============================================================================================
# Errors
# =============================================================================================
class LinkError(RuntimeError):
    """A MAVLink operation failed; the message says what and why."""


class LinkTimeout(LinkError, TimeoutError):
    """Nothing (or not the expected answer) arrived within the timeout."""


class CommandRefused(LinkError):
    """A COMMAND_ACK other than MAV_RESULT_ACCEPTED.

    Attributes
    ----------
    command, result : int
        The MAV_CMD and the MAV_RESULT.
    reason : str
        The vehicle's STATUSTEXT that came with the refusal ("" if none).
    """

    def __init__(self, command: int, result: int, reason: str = ""):
        self.command, self.result, self.reason = command, result, reason
        super().__init__(f"{command_name(command)} refused: {enum_name('MAV_RESULT', result)}"
                         + (f" ({reason})" if reason else ""))


class MissionError(LinkError):
    """A mission transfer ended with a MISSION_ACK other than MAV_MISSION_ACCEPTED.

    Attributes
    ----------
    result : int
        The vehicle's MAV_MISSION_RESULT.
    reason : str
        The vehicle's STATUSTEXT about it ("" if none).
    """

    def __init__(self, result: int, reason: str = "", what: str = "mission upload"):
        self.result, self.reason = result, reason
        super().__init__(f"{what} refused: {enum_name('MAV_MISSION_RESULT', result)}"
                         + (f" ({reason})" if reason else ""))


class ParamError(LinkError):
    """A parameter the vehicle does not have, or a value it refused."""


def enum_name(enum: str, value: int) -> str:
    """Name of a MAVLink enum value ("MAV_RESULT_DENIED"), or "<enum> <value>" if unknown."""
    entry = M.enums.get(enum, {}).get(int(value))
    return entry.name if entry is not None else f"{enum} {int(value)}"


def command_name(command: int) -> str:
    """MAV_CMD name, with quadpilot's vendor commands by their meaning."""
    if command == QP_CMD_ADDITIVE_FAULT:
        return f"QP_ADDITIVE_FAULT ({command})"
    if command == QP_CMD_LEMNISCATE:
        return f"QP_LEMNISCATE ({command})"
    return enum_name("MAV_CMD", command)


# =============================================================================================
# Pure helpers: modes, frames
# =============================================================================================
def mode_display_name(mode: Mode) -> str:
    """PX4's name of a mode: "AUTO.MISSION", "POSCTL", "OFFBOARD", ... (`Mode.display_name`)."""
    return mode.display_name


def mode_name(custom_mode: int) -> str:
    """PX4 name of a HEARTBEAT's custom_mode ("AUTO.MISSION"), or "custom main/sub"."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    mode = mode_from_custom(main, sub)
    return mode_display_name(mode) if mode is not None else f"custom {main}/{sub}"


def ned_to_global(north_m: float, east_m: float, down_m: float,
                  origin: frames.GeodeticOrigin) -> tuple[float, float, float]:
    """Local NED [m] about `origin` -> (lat [deg], lon [deg], alt [m AMSL]) (WGS-84)."""
    return origin.to_global(*frames.ned_to_enu(north_m, east_m, down_m))


def global_to_ned(lat_deg: float, lon_deg: float, alt_m: float,
                  origin: frames.GeodeticOrigin) -> tuple[float, float, float]:
    """(lat [deg], lon [deg], alt [m AMSL]) -> local NED [m] about `origin`."""
    return frames.enu_to_ned(*origin.to_local(lat_deg, lon_deg, alt_m))


def message_text(msg) -> str:
    """A STATUSTEXT's text as str (pymavlink gives bytes or str, NUL-padded)."""
    t = msg.text
    if isinstance(t, bytes):
        t = t.decode("ascii", "replace")
    return t.split("\x00", 1)[0]
