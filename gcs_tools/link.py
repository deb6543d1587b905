"""A small pymavlink ground-station client for the quadpilot vehicle (or any PX4-like one).

:class:`MavlinkLink` is what the ``gcs`` MAVLink subcommands and ``gcs demo`` are built on:

* ``connect()`` waits for the vehicle's HEARTBEAT and raises :class:`LinkTimeout` when none
  comes (it never returns None);
* parameters (``param_get`` / ``param_set``, INT32 values PX4-style, bytewise);
* missions with the MAVLink mission protocol (MISSION_COUNT, MISSION_REQUEST_INT,
  MISSION_ITEM_INT, MISSION_ACK), from :class:`PlanItem` lists or ``QGC WPL 110`` files; a
  refused upload raises :class:`MissionError` with the vehicle's MAV_MISSION_RESULT;
* arm / disarm, PX4 modes by name (numbering of :mod:`autopilot.mavlink.dialect`), take-off,
  land, RTL, goto (MAV_CMD_DO_REPOSITION), offboard position targets
  (SET_POSITION_TARGET_LOCAL_NED);
* faults: MAV_CMD_INJECT_FAILURE (motors) and quadpilot's additive fault (command 31010);
* telemetry recording (LOCAL_POSITION_NED, ATTITUDE, MISSION_ITEM_REACHED, STATUSTEXT,
  HEARTBEAT) into :class:`Telemetry`, whose ``arrays()`` are numpy arrays.

Every wait pumps the link: messages are dispatched to the state, the recorders and the
listeners, and a GCS HEARTBEAT goes out once a second of wall-clock time, so the vehicle's
data-link-loss failsafe (``COM_DL_LOSS_T``) never trips while a script waits.

Frames and units: MAVLink's local NED [m] (origin on the ground at the vehicle's boot home),
angles in radians unless the name ends in ``_deg``, times: ``*_s`` of simulation time when they
come from the vehicle (``time_boot_ms``), timeouts in seconds of wall-clock time.

The pure parts (:class:`PlanItem`, the WPL reader and writer, mode names, NED <-> geodetic,
:class:`Telemetry`) do not touch pymavlink's connection and are usable without a vehicle.
"""
from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# MAVLink 2 only (the vehicle drops MAVLink 1): pymavlink reads this when a connection picks
# its dialect, so it must be set before the first mavlink_connection().
os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from autopilot import frames  # noqa: E402
from autopilot.mavlink.dialect import QP_CMD_ADDITIVE_FAULT, QP_CMD_LEMNISCATE, Mode, mode_from_custom  # noqa: E402
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.mavlink.params import decode_value, encode_value  # noqa: E402

__all__ = ["DEFAULT_URL", "LinkError", "LinkTimeout", "CommandRefused", "MissionError", "ParamError",
           "PlanItem", "read_wpl", "write_wpl", "parse_wpl", "format_wpl", "parse_mode", "mode_name",
           "ned_to_global", "global_to_ned", "Telemetry", "MavlinkLink", "parse_plan", "format_plan",
           "read_mission", "write_mission", "parse_param_file", "format_param_file", "Trajectory", "WatchView"]

DEFAULT_URL = "udpin:127.0.0.1:14550"
"""Where PX4 SITL (and quadpilot's standalone server) sends a ground station's traffic."""
GCS_HEARTBEAT_PERIOD = 1.0
"""Wall-clock seconds between our GCS HEARTBEATs (MAVLink's 1 Hz convention)."""
INT32_UNSET = 2**31 - 1
"""COMMAND_INT x/y value meaning "not given"."""
POSITION_ONLY_MASK = (M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
                      | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
                      | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                      | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
"""SET_POSITION_TARGET_LOCAL_NED type_mask using only x, y, z."""
_IGNORE_POS = (M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
               | M.POSITION_TARGET_TYPEMASK_Z_IGNORE)
_IGNORE_VEL = (M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
               | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
_IGNORE_ACC = (M.POSITION_TARGET_TYPEMASK_AX_IGNORE | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
               | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE)

GLOBAL_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_INT,
                 M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                 M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)
LOCAL_FRAMES = (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_ENU, M.MAV_FRAME_LOCAL_OFFSET_NED)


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
# Pure helpers: mission items and QGC WPL files
# =============================================================================================
@dataclass(frozen=True)
class PlanItem:
    """One mission item as a planner writes it (floats, not MISSION_ITEM_INT's integers).

    Attributes
    ----------
    command : int
        MAV_CMD (e.g. MAV_CMD_NAV_WAYPOINT, or 31011 for quadpilot's lemniscate).
    frame : int
        MAV_FRAME; MAV_FRAME_GLOBAL_RELATIVE_ALT_INT by default (altitude above home).
    x, y : float
        Global frames: latitude, longitude [deg]. MAV_FRAME_LOCAL_NED: north, east [m].
        Others (MAV_FRAME_MISSION): unused, 0.
    z : float
        Altitude [m] (AMSL or above home, by frame), or down [m] in MAV_FRAME_LOCAL_NED.
    param1, param2, param3, param4 : float
        Command parameters, in the command's units (NAV_WAYPOINT: hold [s], acceptance
        radius [m], pass radius [m], yaw [deg], NaN = unchanged).
    autocontinue : int
    """

    command: int
    frame: int = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = math.nan
    autocontinue: int = 1

    def int_xy(self) -> tuple[int, int]:
        """x, y as MISSION_ITEM_INT carries them (deg x 1e7, or m x 1e4 in local frames).

        Raises
        ------
        ValueError
            For a non-finite or out-of-range x / y: MISSION_ITEM_INT cannot carry it.
        """
        scale = 1e4 if self.frame in LOCAL_FRAMES else 1e7
        out = []
        for name, v in (("x", self.x), ("y", self.y)):
            if not math.isfinite(v) or abs(v * scale) >= 2**31:
                raise ValueError(f"{command_name(self.command)}: {name} = {v} cannot be sent in MISSION_ITEM_INT")
            out.append(int(round(v * scale)))
        return out[0], out[1]

    def to_message(self, seq: int, target_system: int, target_component: int, current: int = 0):
        """The MISSION_ITEM_INT of this item at index `seq`."""
        x, y = self.int_xy()
        return M.MAVLink_mission_item_int_message(
            target_system, target_component, seq, self.frame, self.command, current, self.autocontinue,
            self.param1, self.param2, self.param3, self.param4, x, y, self.z, M.MAV_MISSION_TYPE_MISSION)

    @classmethod
    def from_message(cls, msg) -> PlanItem:
        """PlanItem of a MISSION_ITEM_INT (or legacy MISSION_ITEM) message."""
        x, y = float(msg.x), float(msg.y)
        if msg.get_type() == "MISSION_ITEM_INT":
            scale = 1e-4 if msg.frame in LOCAL_FRAMES else 1e-7
            x, y = x * scale, y * scale
        return cls(int(msg.command), int(msg.frame), x, y, float(msg.z), float(msg.param1),
                   float(msg.param2), float(msg.param3), float(msg.param4), int(msg.autocontinue))


WPL_HEADER = "QGC WPL 110"


def parse_wpl(text: str) -> list[PlanItem]:
    """Items of a ``QGC WPL 110`` waypoint file (QGroundControl / MAVProxy format).

    Each line after the header is ``seq current frame command p1 p2 p3 p4 x y z autocontinue``
    (tabs or spaces); x / y are degrees in global frames. Every line is a mission item, PX4
    style (ArduPilot's convention of item 0 = home is not applied).

    Raises
    ------
    ValueError
        Wrong header, a line with the wrong number of fields, or a non-number, with the line.
    """
    lines = [ln.strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln and not ln.startswith("#")]
    if not lines or not lines[0].startswith("QGC WPL"):
        raise ValueError(f"not a waypoint file: the first line must be '{WPL_HEADER}'")
    if lines[0].split()[-1] != "110":
        raise ValueError(f"unsupported waypoint file version {lines[0]!r} (expected '{WPL_HEADER}')")
    items = []
    for n, line in enumerate(lines[1:], start=2):
        f = line.split()
        if len(f) != 12:
            raise ValueError(f"waypoint line {n}: expected 12 fields, got {len(f)}: {line!r}")
        try:
            seq, _current, frame, command = (int(v) for v in f[:4])
            p1, p2, p3, p4, x, y, z = (float(v) for v in f[4:11])
            auto = int(f[11])
        except ValueError:
            raise ValueError(f"waypoint line {n}: not a number in {line!r}") from None
        if seq != len(items):
            raise ValueError(f"waypoint line {n}: sequence number {seq}, expected {len(items)}")
        items.append(PlanItem(command, frame, x, y, z, p1, p2, p3, p4, auto))
    return items


def format_wpl(items: Sequence[PlanItem], current: int = 0) -> str:
    """``QGC WPL 110`` text of `items` (x / y with 8 decimals: 1 mm in degrees)."""
    out = [WPL_HEADER]
    for seq, it in enumerate(items):
        out.append("\t".join([str(seq), str(int(seq == current)), str(it.frame), str(it.command),
                              *(f"{v:.6f}" for v in (it.param1, it.param2, it.param3, it.param4)),
                              f"{it.x:.8f}", f"{it.y:.8f}", f"{it.z:.6f}", str(it.autocontinue)]))
    return "\n".join(out) + "\n"


def read_wpl(path: str | os.PathLike) -> list[PlanItem]:
    """:func:`parse_wpl` of a file."""
    return parse_wpl(Path(path).read_text())


def write_wpl(path: str | os.PathLike, items: Sequence[PlanItem]) -> Path:
    """Write `items` as a ``QGC WPL 110`` file; returns the path."""
    path = Path(path)
    path.write_text(format_wpl(items))
    return path


# =============================================================================================
# Pure helpers: QGroundControl .plan files, mission files by extension
# =============================================================================================
PLAN_FIRMWARE_PX4 = M.MAV_AUTOPILOT_PX4
PLAN_VEHICLE_QUADROTOR = M.MAV_TYPE_QUADROTOR


def _plan_number(v) -> float:
    """A .plan param: JSON null is NaN (QGC writes NaN as null)."""
    return math.nan if v is None else float(v)


def parse_plan(text: str) -> tuple[list[PlanItem], tuple[float, float, float] | None]:
    """Mission items and planned home ``(lat, lon, alt)`` of a QGroundControl ``.plan`` (JSON).

    Only ``SimpleItem`` mission items are read (params = p1..p4, x (lat), y (lon), z (alt));
    a ``ComplexItem`` (survey, corridor scan, structure scan) raises ValueError: QGC can export
    it as simple items. Geofence and rally points are ignored.

    Raises
    ------
    ValueError
        Not a plan file, a complex item, or an item without 7 params, naming the item.
    """
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"not a QGC plan file: {err}") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan" or "mission" not in doc:
        raise ValueError("not a QGC plan file: expected fileType 'Plan' and a 'mission'")
    mission = doc["mission"]
    items = []
    for n, it in enumerate(mission.get("items", []), start=1):
        if it.get("type") != "SimpleItem":
            raise ValueError(f"plan item {n}: {it.get('type')!r} ({it.get('complexItemType', '?')}) is not "
                             "supported; export the mission from QGC with simple items")
        params = it.get("params", [])
        if len(params) != 7:
            raise ValueError(f"plan item {n}: expected 7 params, got {len(params)}")
        p1, p2, p3, p4, x, y, z = (_plan_number(v) for v in params)
        items.append(PlanItem(int(it["command"]), int(it.get("frame", M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)),
                              x, y, z, p1, p2, p3, p4, int(bool(it.get("autoContinue", True)))))
    home = mission.get("plannedHomePosition")
    return items, (tuple(float(v) for v in home) if home else None)


def format_plan(items: Sequence[PlanItem], home: tuple[float, float, float] | None = None,
                cruise_speed: float = 5.0, hover_speed: float = 5.0) -> str:
    """A QGroundControl ``.plan`` (JSON, mission version 2) of `items` (NaN params as null)."""
    def num(v):
        return None if not math.isfinite(v) else v

    out = []
    for n, it in enumerate(items, start=1):
        out.append({"type": "SimpleItem", "autoContinue": bool(it.autocontinue), "command": it.command,
                    "doJumpId": n, "frame": it.frame,
                    "params": [num(v) for v in (it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z)]})
    doc = {"fileType": "Plan", "version": 1, "groundStation": "quadpilot gcs",
           "geoFence": {"circles": [], "polygons": [], "version": 2},
           "rallyPoints": {"points": [], "version": 2},
           "mission": {"version": 2, "firmwareType": PLAN_FIRMWARE_PX4, "vehicleType": PLAN_VEHICLE_QUADROTOR,
                       "cruiseSpeed": cruise_speed, "hoverSpeed": hover_speed,
                       "plannedHomePosition": list(home) if home else [0, 0, 0], "items": out}}
    return json.dumps(doc, indent=4) + "\n"


def read_mission(path: str | os.PathLike) -> list[PlanItem]:
    """Items of a mission file: ``.plan`` (QGC JSON), anything else QGC WPL 110."""
    text = Path(path).read_text()
    return parse_plan(text)[0] if Path(path).suffix.lower() == ".plan" else parse_wpl(text)


def write_mission(path: str | os.PathLike, items: Sequence[PlanItem],
                  home: tuple[float, float, float] | None = None) -> Path:
    """Write `items` as ``.plan`` (by extension) or QGC WPL 110; returns the path."""
    path = Path(path)
    path.write_text(format_plan(items, home) if path.suffix.lower() == ".plan" else format_wpl(items))
    return path


# =============================================================================================
# Pure helpers: parameter files
# =============================================================================================
def parse_param_file(text: str) -> list[tuple[str, float]]:
    """``(name, value)`` of a MAVProxy ``NAME VALUE`` file (``#`` comments, commas allowed) or a
    QGroundControl one (``sysid compid NAME VALUE type``, tab-separated), in file order.

    Raises
    ------
    ValueError
        A line that is neither, or a value that is not a number, with its line number.
    """
    out = []
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = line.replace(",", " ").split()
        if len(fields) == 2:
            name, value = fields
        elif len(fields) == 5:
            name, value = fields[2], fields[3]
        else:
            raise ValueError(f"parameter file line {number}: expected 'NAME VALUE' or QGC's 5 columns: {raw!r}")
        try:
            out.append((name, float(value)))
        except ValueError:
            raise ValueError(f"parameter file line {number}: {value!r} is not a number") from None
    return out


def format_param_file(values: dict[str, float], integer: Callable[[str], bool] = lambda name: False) -> str:
    """MAVProxy ``NAME VALUE`` text, sorted by name (integers without a decimal point)."""
    lines = ["# parameters saved by quadpilot gcs: NAME VALUE (MAVProxy format)"]
    for name in sorted(values):
        v = values[name]
        lines.append(f"{name:<16} {int(v) if integer(name) else repr(float(v))}")
    return "\n".join(lines) + "\n"


# =============================================================================================
# Pure helpers: offboard trajectories
# =============================================================================================
@dataclass(frozen=True)
class Trajectory:
    """A local NED trajectory: rows ``t [s], north, east, down [m]`` and optionally
    ``vn, ve, vd [m/s]``; linear interpolation inside, the last row held after the end."""

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray | None = None

    @classmethod
    def from_csv(cls, text: str) -> Trajectory:
        """Rows of ``t,north,east,down[,vn,ve,vd]``; a first line of names is skipped.

        Raises
        ------
        ValueError
            Fewer than 4 or a mix of column counts, non-numbers, times not increasing.
        """
        rows = []
        for n, rec in enumerate(csv.reader(io.StringIO(text)), 1):
            rec = [c.strip() for c in rec if c.strip()]
            if not rec or rec[0].startswith("#"):
                continue
            try:
                rows.append([float(c) for c in rec])
            except ValueError:
                if rows or n > 1:
                    raise ValueError(f"trajectory line {n}: not a number in {rec}") from None
        if not rows:
            raise ValueError("trajectory: no rows")
        widths = {len(r) for r in rows}
        if len(widths) != 1 or widths.pop() not in (4, 7):
            raise ValueError("trajectory: every row needs t,north,east,down (and optionally vn,ve,vd)")
        a = np.array(rows)
        if not np.all(np.isfinite(a)) or np.any(np.diff(a[:, 0]) <= 0):
            raise ValueError("trajectory: finite values and increasing times needed")
        return cls(a[:, 0] - a[0, 0], a[:, 1:4], a[:, 4:7] if a.shape[1] == 7 else None)

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def at(self, t: float) -> tuple[tuple[float, float, float], tuple[float, float, float] | None]:
        """(position, velocity or None) at `t` [s from the start]."""
        pos = tuple(float(np.interp(t, self.t, self.position[:, i])) for i in range(3))
        if self.velocity is None:
            return pos, None
        vel = tuple(float(np.interp(t, self.t, self.velocity[:, i])) for i in range(3))
        return pos, (vel if t <= self.t[-1] else (0.0, 0.0, 0.0))


# =============================================================================================
# Pure helpers: modes, frames
# =============================================================================================
_MODE_ALIASES = {"HOLD": Mode.LOITER, "RETURN": Mode.RTL, "POSITION": Mode.POSCTL,
                 "ALTITUDE": Mode.ALTCTL}


def mode_display_name(mode: Mode) -> str:
    """PX4's name of a mode: "AUTO.MISSION", "POSCTL", "OFFBOARD", ..."""
    main, _ = mode.value
    return f"AUTO.{mode.name}" if main == Mode.MISSION.value[0] else mode.name


def parse_mode(name: str) -> Mode:
    """The PX4 mode of a name, case-insensitive: "AUTO.MISSION" or "MISSION", "AUTO.LOITER",
    "LOITER" or "HOLD", "RTL" or "RETURN", "LAND", "TAKEOFF", "POSCTL", "ALTCTL", "OFFBOARD".

    Raises
    ------
    ValueError
        Unknown name (the message lists the known ones).
    """
    key = name.strip().upper().replace("-", "_")
    for prefix in ("AUTO.", "AUTO_"):
        if key.startswith(prefix):
            key = key[len(prefix):]
    if key in _MODE_ALIASES:
        return _MODE_ALIASES[key]
    try:
        return Mode[key]
    except KeyError:
        known = ", ".join(mode_display_name(m) for m in Mode)
        raise ValueError(f"unknown mode {name!r}; known: {known}") from None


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


# =============================================================================================
# Pure: telemetry record
# =============================================================================================
@dataclass
class Telemetry:
    """Telemetry of one vehicle as it arrived; :meth:`arrays` turns it into numpy arrays.

    Times ``t_s`` are the vehicle's simulation time (``time_boot_ms``) [s]; messages without a
    time field (MISSION_ITEM_REACHED, STATUSTEXT, HEARTBEAT) carry the latest time seen.

    Attributes
    ----------
    position : list of tuple
        LOCAL_POSITION_NED rows ``(t_s, north_m, east_m, down_m, vn_m_s, ve_m_s, vd_m_s)``.
    attitude : list of tuple
        ATTITUDE rows ``(t_s, roll, pitch, yaw, rollspeed, pitchspeed, yawspeed)`` [rad, rad/s]
        (FRD body, yaw from North).
    reached : list of tuple
        MISSION_ITEM_REACHED ``(t_s, seq)``.
    statustext : list of tuple
        ``(t_s, severity, text)``.
    heartbeat : list of tuple
        ``(t_s, custom_mode, armed, system_status)``.
    """

    position: list = field(default_factory=list)
    attitude: list = field(default_factory=list)
    reached: list = field(default_factory=list)
    statustext: list = field(default_factory=list)
    heartbeat: list = field(default_factory=list)

    def add(self, msg, t_s: float) -> None:
        """Record one message (ignores types that are not recorded)."""
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            self.position.append((t_s, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz))
        elif kind == "ATTITUDE":
            self.attitude.append((t_s, msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed,
                                  msg.yawspeed))
        elif kind == "MISSION_ITEM_REACHED":
            self.reached.append((t_s, msg.seq))
        elif kind == "STATUSTEXT":
            self.statustext.append((t_s, msg.severity, _text(msg)))
        elif kind == "HEARTBEAT":
            self.heartbeat.append((t_s, msg.custom_mode, bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED),
                                   msg.system_status))

    def arrays(self) -> dict[str, np.ndarray]:
        """Everything as arrays (shape (n, columns) per kind; the texts as a str array)."""
        def arr(rows, cols):
            return np.array(rows, dtype=float).reshape(-1, cols)
        return {"position": arr(self.position, 7), "attitude": arr(self.attitude, 7),
                "reached": arr(self.reached, 2), "heartbeat": arr(self.heartbeat, 4),
                "statustext_t": np.array([r[0] for r in self.statustext], dtype=float),
                "statustext_severity": np.array([r[1] for r in self.statustext], dtype=int),
                "statustext": np.array([r[2] for r in self.statustext], dtype=str)}

    def save(self, path: str | os.PathLike) -> Path:
        """Write :meth:`arrays` as an .npz file (loads with ``np.load`` without pickle)."""
        path = Path(path)
        np.savez(path, **self.arrays())
        return path


def _text(msg) -> str:
    t = msg.text
    if isinstance(t, bytes):
        t = t.decode("ascii", "replace")
    return t.split("\x00", 1)[0]


# =============================================================================================
# The link
# =============================================================================================
class MavlinkLink:
    """A ground station on one pymavlink connection to one vehicle.

    Parameters
    ----------
    url : str
        pymavlink connection string: ``udpin:HOST:PORT`` (listen; the default, where PX4 SITL
        sends), ``udpout:HOST:PORT``, ``tcp:HOST:PORT``, a serial device, ... A ``udpin`` port
        of 0 lets the OS choose one (see :attr:`local_port`).
    source_system, source_component : int
        Our ids (255 / MAV_COMP_ID_MISSIONPLANNER, as QGroundControl).
    check : callable, optional
        Called on every pump; raise from it to abort any wait (e.g. when the vehicle's process
        died).

    Raises
    ------
    LinkError
        When the connection cannot be opened (port in use, bad URL).
    """

    def __init__(self, url: str = DEFAULT_URL, source_system: int = 255,
                 source_component: int = M.MAV_COMP_ID_MISSIONPLANNER, check: Callable[[], None] | None = None):
        self.url = url
        self.check = check
        try:
            self.conn = mavutil.mavlink_connection(url, source_system=source_system,
                                                   source_component=source_component, dialect="common")
        except (OSError, ValueError) as err:
            raise LinkError(f"cannot open MAVLink connection {url!r}: {err}") from err
        if getattr(self.conn.mav, "protocol_marker", None) != M.PROTOCOL_MARKER_V2:
            self.conn.close()
            raise LinkError("pymavlink picked MAVLink 1 (MAVLINK20 was unset when it loaded); "
                            "the vehicle speaks MAVLink 2 only")
        self.mav = self.conn.mav
        self.target_system = 0
        self.target_component = 0
        self._last_hb_sent = -math.inf
        # Vehicle state, from its messages.
        self.heartbeat = None
        self.t_s = 0.0                       # latest time_boot_ms seen [s of simulation time]
        self.position_ned = None             # (north, east, down) [m]
        self.landed_state = M.MAV_LANDED_STATE_UNDEFINED
        self.prearm_ok = False
        self.texts: deque = deque(maxlen=200)  # (arrival number, severity, text)
        self._arrivals = 0
        self._recorders: list[Telemetry] = []
        self.listeners: list[Callable] = []
        self._origin: frames.GeodeticOrigin | None = None
        self._param_types: dict[str, int] = {}
        self._streams: list[list] = []   # [period_s, next_due (monotonic), fn]: sent while any wait pumps

    # -- lifetime ----------------------------------------------------------------------------
    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.conn.close()

    def __enter__(self) -> MavlinkLink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def local_port(self) -> int | None:
        """The local UDP port of a udpin/udpout connection (None for other kinds)."""
        port = getattr(self.conn, "port", None)
        try:
            return port.getsockname()[1]
        except (AttributeError, OSError):
            return None

    # -- receiving ---------------------------------------------------------------------------
    def _beat(self) -> None:
        now = time.monotonic()
        if now - self._last_hb_sent >= GCS_HEARTBEAT_PERIOD:
            self._last_hb_sent = now
            # A udpin link cannot send before it heard the vehicle (pymavlink drops it).
            with contextlib.suppress(OSError):
                self.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
        for stream in self._streams:
            if now >= stream[1]:
                stream[1] = max(stream[1] + stream[0], now)
                with contextlib.suppress(OSError):
                    stream[2]()

    def _from_vehicle(self, msg) -> bool:
        if self.target_system == 0:
            return True
        return msg.get_srcSystem() == self.target_system and msg.get_srcComponent() == self.target_component

    def _dispatch(self, msg) -> None:
        kind = msg.get_type()
        tb = getattr(msg, "time_boot_ms", None)
        if tb is not None and kind in ("LOCAL_POSITION_NED", "ATTITUDE", "GLOBAL_POSITION_INT"):
            self.t_s = tb * 1e-3
        if kind == "HEARTBEAT":
            self.heartbeat = msg
        elif kind == "LOCAL_POSITION_NED":
            self.position_ned = (msg.x, msg.y, msg.z)
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = msg.landed_state
        elif kind == "SYS_STATUS":
            self.prearm_ok = bool(msg.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK)
        elif kind == "STATUSTEXT":
            self._arrivals += 1
            self.texts.append((self._arrivals, msg.severity, _text(msg)))
        for rec in self._recorders:
            rec.add(msg, self.t_s)
        for fn in self.listeners:
            fn(msg)

    def pump(self, timeout_s: float = 0.0):
        """Receive for up to `timeout_s` [s wall]; returns the first vehicle message or None.

        Every message is dispatched (state, recorders, listeners); our heartbeat goes out when
        due; ``check`` runs first.
        """
        if self.check is not None:
            self.check()
        self._beat()
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            try:
                msg = self.conn.recv_match(blocking=left > 0, timeout=max(min(left, 0.1), 0.0))
            except OSError:
                # A udp link to a port nobody listens on reports ECONNREFUSED; that is not data.
                if time.monotonic() >= deadline:
                    return None
                time.sleep(min(0.05, max(left, 0.0)))
                continue
            if msg is not None and msg.get_type() != "BAD_DATA" and self._from_vehicle(msg):
                self._dispatch(msg)
                return msg
            if time.monotonic() >= deadline:
                return None
            if self.check is not None:
                self.check()
            self._beat()

    def wait_for(self, types, condition: Callable | None = None, timeout_s: float = 5.0, what: str = ""):
        """Next vehicle message of `types` (str or list) with ``condition(msg)`` true.

        Raises
        ------
        LinkTimeout
            None within `timeout_s` [s wall] (never returns None).
        """
        types = [types] if isinstance(types, str) else list(types)
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise LinkTimeout(f"no {what or ' / '.join(types)} from the vehicle within {timeout_s:g} s")
            msg = self.pump(left)
            if msg is not None and msg.get_type() in types and (condition is None or condition(msg)):
                return msg

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Pump until ``predicate()`` is true; raises LinkTimeout naming `what` after `timeout_s`."""
        deadline = time.monotonic() + timeout_s
        while not predicate():
            left = deadline - time.monotonic()
            if left <= 0:
                raise LinkTimeout(f"timed out after {timeout_s:g} s waiting for {what}")
            self.pump(min(left, 0.1))

    def connect(self, timeout_s: float = 10.0):
        """Wait for a vehicle's HEARTBEAT and target it; returns the HEARTBEAT.

        Raises
        ------
        LinkTimeout
            No vehicle heartbeat within `timeout_s` [s wall].
        """
        try:
            hb = self.wait_for("HEARTBEAT", lambda m: m.type != M.MAV_TYPE_GCS
                               and m.autopilot != M.MAV_AUTOPILOT_INVALID, timeout_s)
        except LinkTimeout:
            raise LinkTimeout(f"no vehicle HEARTBEAT on {self.url} within {timeout_s:g} s: is the vehicle "
                              f"running and sending to this address?") from None
        self.target_system, self.target_component = hb.get_srcSystem(), hb.get_srcComponent()
        self.conn.target_system, self.conn.target_component = self.target_system, self.target_component
        self.heartbeat = hb
        return hb

    def _require_target(self) -> None:
        if self.target_system == 0:
            raise LinkError("not connected: call connect() first")

    # -- state -------------------------------------------------------------------------------
    @property
    def armed(self) -> bool:
        """From the latest HEARTBEAT."""
        return bool(self.heartbeat is not None and self.heartbeat.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> str:
        """PX4 name of the mode in the latest HEARTBEAT ("" before one arrived)."""
        return "" if self.heartbeat is None else mode_name(self.heartbeat.custom_mode)

    def add_listener(self, fn: Callable) -> None:
        """``fn(msg)`` for every vehicle message from now on; an exception from `fn` leaves the
        pump that dispatched the message (raise to abort a wait)."""
        self.listeners.append(fn)

    @contextlib.contextmanager
    def recording(self, telemetry: Telemetry | None = None):
        """Record telemetry while the block pumps the link; yields the :class:`Telemetry`."""
        rec = telemetry if telemetry is not None else Telemetry()
        self._recorders.append(rec)
        try:
            yield rec
        finally:
            self._recorders.remove(rec)

    def record(self, seconds: float) -> Telemetry:
        """Telemetry of the next `seconds` [s wall]."""
        with self.recording() as rec:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                self.pump(end - time.monotonic())
        return rec

    def _texts_after(self, mark: int) -> list[str]:
        return [t for n, _sev, t in self.texts if n > mark]

    # -- commands ----------------------------------------------------------------------------
    def _ack(self, command: int, send: Callable[[int], None], timeout_s: float, retries: int, check: bool):
        """Send (again, with the confirmation count) until a COMMAND_ACK for `command` comes."""
        self._require_target()
        mark = self._arrivals
        ack = None
        for attempt in range(retries + 1):
            send(attempt)
            try:
                ack = self.wait_for("COMMAND_ACK", lambda m: m.command == command, timeout_s)
                while ack.result == M.MAV_RESULT_IN_PROGRESS:
                    ack = self.wait_for("COMMAND_ACK", lambda m: m.command == command, timeout_s)
                break
            except LinkTimeout:
                continue
        if ack is None:
            raise LinkTimeout(f"no COMMAND_ACK for {command_name(command)} after {retries + 1} attempts "
                              f"of {timeout_s:g} s")
        if check and ack.result != M.MAV_RESULT_ACCEPTED:
            # The vehicle sends its reason as STATUSTEXT right behind the ACK.
            with contextlib.suppress(LinkTimeout):
                self.wait_for("STATUSTEXT", timeout_s=0.3)
            texts = self._texts_after(mark)
            raise CommandRefused(command, ack.result, "; ".join(texts))
        return ack

    def command_long(self, command: int, *params: float, timeout_s: float = 1.5, retries: int = 2,
                     check: bool = True):
        """COMMAND_LONG with up to 7 params; returns the COMMAND_ACK.

        Raises
        ------
        CommandRefused
            The result is not ACCEPTED (with `check`).
        LinkTimeout
            No ACK after `retries` + 1 attempts.
        """
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        return self._ack(command, lambda n: self.mav.command_long_send(
            self.target_system, self.target_component, command, n, *p), timeout_s, retries, check)

    def command_int(self, command: int, frame: int, p1: float = 0.0, p2: float = 0.0, p3: float = 0.0,
                    p4: float = 0.0, x: int = 0, y: int = 0, z: float = 0.0, timeout_s: float = 1.5,
                    retries: int = 2, check: bool = True):
        """COMMAND_INT (x, y as integers: deg x 1e7 in global frames); returns the COMMAND_ACK."""
        return self._ack(command, lambda n: self.mav.command_int_send(
            self.target_system, self.target_component, frame, command, 0, 0, p1, p2, p3, p4, x, y, z),
            timeout_s, retries, check)

    def request_message(self, msg_id: int, timeout_s: float = 2.0):
        """MAV_CMD_REQUEST_MESSAGE and the message it brings."""
        name = M.mavlink_map[msg_id].msgname
        self.command_long(M.MAV_CMD_REQUEST_MESSAGE, msg_id)
        return self.wait_for(name, timeout_s=timeout_s)

    # -- parameters --------------------------------------------------------------------------
    def param_get(self, name: str, timeout_s: float = 1.0, retries: int = 2) -> float:
        """Value of a parameter (INT32 decoded from PX4's bytewise encoding).

        Raises
        ------
        ParamError
            No answer: the vehicle has no such parameter (the protocol has no error reply).
        """
        self._require_target()
        for _ in range(retries + 1):
            self.mav.param_request_read_send(self.target_system, self.target_component, name.encode("ascii"), -1)
            try:
                m = self.wait_for("PARAM_VALUE", lambda m: m.param_id == name, timeout_s)
            except LinkTimeout:
                continue
            self._param_types[name] = m.param_type
            return decode_value(m.param_value, m.param_type)
        raise ParamError(f"parameter {name}: no PARAM_VALUE after {retries + 1} requests (unknown parameter?)")

    def param_set(self, name: str, value: float, timeout_s: float = 1.0, retries: int = 2) -> float:
        """Set a parameter; returns the value the vehicle reports back.

        Raises
        ------
        ParamError
            The vehicle kept another value (refused: out of range, wrong type) or does not know
            the parameter; the message has the vehicle's reason.
        """
        if name not in self._param_types:
            self.param_get(name, timeout_s, retries)
        ptype = self._param_types[name]
        is_int = ptype != M.MAV_PARAM_TYPE_REAL32
        if is_int and float(value) != int(value):
            raise ParamError(f"parameter {name} is an integer, got {value}")
        raw = encode_value(value, "INT32" if is_int else "REAL32")
        mark = self._arrivals
        for _ in range(retries + 1):
            self.mav.param_set_send(self.target_system, self.target_component, name.encode("ascii"), raw, ptype)
            try:
                m = self.wait_for("PARAM_VALUE", lambda m: m.param_id == name, timeout_s)
            except LinkTimeout:
                continue
            got = decode_value(m.param_value, m.param_type)
            if got != np.float32(value) and got != value:
                with contextlib.suppress(LinkTimeout):
                    self.wait_for("STATUSTEXT", timeout_s=0.3)
                why = "; ".join(self._texts_after(mark))
                raise ParamError(f"parameter {name} = {value} refused, still {got:g}" + (f" ({why})" if why else ""))
            return got
        raise ParamError(f"parameter {name}: no PARAM_VALUE after {retries + 1} PARAM_SETs")

    def param_list(self, timeout_s: float = 1.0, retries: int = 3) -> dict[str, float]:
        """Every parameter: PARAM_REQUEST_LIST, then the missing indices one by one
        (PARAM_REQUEST_READ by index), as QGroundControl does.

        Raises
        ------
        LinkTimeout
            No PARAM_VALUE at all, or indices still missing after `retries` rounds.
        """
        self._require_target()
        values: dict[int, tuple[str, float]] = {}
        count = None

        def take(m):
            nonlocal count
            name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode("ascii", "replace")
            name = name.split("\x00", 1)[0]
            self._param_types[name] = m.param_type
            count = m.param_count
            if 0 <= m.param_index < m.param_count:
                values[m.param_index] = (name, decode_value(m.param_value, m.param_type))

        self.mav.param_request_list_send(self.target_system, self.target_component)
        while count is None or len(values) < count:
            try:
                take(self.wait_for("PARAM_VALUE", timeout_s=timeout_s))
            except LinkTimeout:
                break
        for _ in range(retries):
            if count is not None and len(values) >= count:
                break
            if count is None:
                self.mav.param_request_list_send(self.target_system, self.target_component)
                with contextlib.suppress(LinkTimeout):
                    take(self.wait_for("PARAM_VALUE", timeout_s=timeout_s))
                continue
            for i in [i for i in range(count) if i not in values]:
                self.mav.param_request_read_send(self.target_system, self.target_component, b"", i)
                with contextlib.suppress(LinkTimeout):
                    take(self.wait_for("PARAM_VALUE", lambda m, i=i: m.param_index == i, timeout_s))
        if count is None:
            raise LinkTimeout("parameter list: no PARAM_VALUE from the vehicle")
        if len(values) < count:
            raise LinkTimeout(f"parameter list: {count - len(values)} of {count} parameters never arrived")
        return dict(values[i] for i in range(count))

    def param_is_int(self, name: str) -> bool:
        """Whether a parameter seen on this link is an integer one (PX4: INT32)."""
        return self._param_types.get(name, M.MAV_PARAM_TYPE_REAL32) != M.MAV_PARAM_TYPE_REAL32

    # -- missions ----------------------------------------------------------------------------
    def upload_mission(self, items: Sequence[PlanItem], timeout_s: float = 3.0) -> None:
        """Replace the vehicle's mission with `items` (mission protocol, MISSION_ITEM_INT).

        Raises
        ------
        MissionError
            The vehicle's MISSION_ACK is not ACCEPTED (its MAV_MISSION_RESULT and reason).
        ValueError
            An item that cannot be encoded (non-finite x / y), before anything is sent.
        LinkTimeout
            The transfer stalled.
        """
        self._require_target()
        messages = [it.to_message(seq, self.target_system, self.target_component) for seq, it in enumerate(items)]
        mark = self._arrivals
        types = ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"]

        def ours(m):
            return getattr(m, "mission_type", M.MAV_MISSION_TYPE_MISSION) == M.MAV_MISSION_TYPE_MISSION

        started = False
        for _ in range(3):  # MISSION_COUNT again if the vehicle never answered it
            self.mav.mission_count_send(self.target_system, self.target_component, len(messages),
                                        M.MAV_MISSION_TYPE_MISSION)
            try:
                m = self.wait_for(types, ours, timeout_s)
                started = True
                break
            except LinkTimeout:
                continue
        if not started:
            raise LinkTimeout(f"mission upload: no answer to MISSION_COUNT within 3 x {timeout_s:g} s")
        while True:
            if m.get_type() == "MISSION_ACK":
                if m.type == M.MAV_MISSION_ACCEPTED:
                    return
                with contextlib.suppress(LinkTimeout):
                    self.wait_for("STATUSTEXT", timeout_s=0.3)
                raise MissionError(m.type, "; ".join(self._texts_after(mark)))
            if not 0 <= m.seq < len(messages):
                raise LinkError(f"mission upload: vehicle asked for item {m.seq} of {len(messages)}")
            self.mav.send(messages[m.seq])
            # The vehicle re-requests a lost item itself (every 250 ms, 5 times).
            m = self.wait_for(types, ours, timeout_s, what="next mission request or MISSION_ACK")

    def upload_mission_file(self, path: str | os.PathLike) -> list[PlanItem]:
        """Upload a ``.plan`` or ``QGC WPL 110`` file (by extension); returns its items."""
        items = read_mission(path)
        self.upload_mission(items)
        return items

    def download_mission(self, timeout_s: float = 1.0, retries: int = 3) -> list[PlanItem]:
        """The vehicle's mission (MISSION_REQUEST_LIST, then MISSION_REQUEST_INT per item)."""
        self._require_target()
        ts, tc = self.target_system, self.target_component
        count = None
        for _ in range(retries + 1):
            self.mav.mission_request_list_send(ts, tc, M.MAV_MISSION_TYPE_MISSION)
            with contextlib.suppress(LinkTimeout):
                count = self.wait_for("MISSION_COUNT", timeout_s=timeout_s).count
                break
        if count is None:
            raise LinkTimeout(f"mission download: no MISSION_COUNT after {retries + 1} requests")
        items = []
        for seq in range(count):
            for _ in range(retries + 1):
                self.mav.mission_request_int_send(ts, tc, seq, M.MAV_MISSION_TYPE_MISSION)
                try:
                    m = self.wait_for(["MISSION_ITEM_INT", "MISSION_ACK"],
                                      lambda m, seq=seq: m.get_type() == "MISSION_ACK" or m.seq == seq, timeout_s)
                except LinkTimeout:
                    continue
                if m.get_type() == "MISSION_ACK":
                    raise MissionError(m.type, what=f"mission download of item {seq}")
                items.append(PlanItem.from_message(m))
                break
            else:
                raise LinkTimeout(f"mission download: no item {seq} after {retries + 1} requests")
        self.mav.mission_ack_send(ts, tc, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION)
        return items

    def clear_mission(self, timeout_s: float = 2.0) -> None:
        """MISSION_CLEAR_ALL; raises MissionError if refused."""
        self._require_target()
        self.mav.mission_clear_all_send(self.target_system, self.target_component, M.MAV_MISSION_TYPE_MISSION)
        m = self.wait_for("MISSION_ACK", timeout_s=timeout_s)
        if m.type != M.MAV_MISSION_ACCEPTED:
            raise MissionError(m.type, what="mission clear")

    # -- flying ------------------------------------------------------------------------------
    def arm(self, force: bool = False):
        """Arm (``force``: skip the pre-arm checks, PX4's magic 21196); returns the ACK."""
        return self.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196 if force else 0)

    def disarm(self, force: bool = False):
        """Disarm (refused in the air unless `force`)."""
        return self.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else 0)

    def set_mode(self, name: str | Mode):
        """Switch to a PX4 mode by name (see :func:`parse_mode`) with MAV_CMD_DO_SET_MODE."""
        mode = parse_mode(name) if isinstance(name, str) else name
        main, sub = mode.value
        return self.command_long(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def takeoff(self, altitude_m: float):
        """MAV_CMD_NAV_TAKEOFF to `altitude_m` [m above home], straight up."""
        return self.command_int(M.MAV_CMD_NAV_TAKEOFF, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0, 0, 0, math.nan,
                                INT32_UNSET, INT32_UNSET, float(altitude_m))

    def land(self):
        """MAV_CMD_NAV_LAND where the vehicle is."""
        return self.command_long(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)

    def rtl(self):
        """MAV_CMD_NAV_RETURN_TO_LAUNCH."""
        return self.command_long(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)

    def local_origin(self, timeout_s: float = 2.0) -> frames.GeodeticOrigin:
        """The geodetic point of the local NED origin, from HOME_POSITION (home's geodetic
        position and its local NED position); cached, the origin does not move."""
        if self._origin is None:
            hp = self.request_message(M.MAVLINK_MSG_ID_HOME_POSITION, timeout_s)
            home = frames.GeodeticOrigin(hp.latitude * 1e-7, hp.longitude * 1e-7, hp.altitude * 1e-3)
            self._origin = frames.GeodeticOrigin(*ned_to_global(-hp.x, -hp.y, -hp.z, home))
        return self._origin

    def goto_ned(self, north_m: float, east_m: float, down_m: float, speed_m_s: float = -1.0):
        """Fly to a local NED position [m] with MAV_CMD_DO_REPOSITION (COMMAND_INT, AMSL frame);
        `speed_m_s` -1 keeps the vehicle's cruise speed."""
        if not all(math.isfinite(v) for v in (north_m, east_m, down_m)):
            raise ValueError(f"goto: position must be finite, got {(north_m, east_m, down_m)}")
        lat, lon, alt = ned_to_global(north_m, east_m, down_m, self.local_origin())
        return self.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_INT, speed_m_s,
                                M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, math.nan,
                                int(round(lat * 1e7)), int(round(lon * 1e7)), alt)

    def send_position_target_ned(self, north_m: float, east_m: float, down_m: float) -> None:
        """One SET_POSITION_TARGET_LOCAL_NED (position only). OFFBOARD needs a stream of
        these (faster than ``COM_OF_LOSS_T``): see :meth:`stream_position_target_ned`."""
        self._require_target()
        self.mav.set_position_target_local_ned_send(
            int(self.t_s * 1000) & 0xFFFFFFFF, self.target_system, self.target_component, M.MAV_FRAME_LOCAL_NED,
            POSITION_ONLY_MASK, north_m, east_m, down_m, 0, 0, 0, 0, 0, 0, 0, 0)

    def stream_position_target_ned(self, north_m: float, east_m: float, down_m: float, seconds: float,
                                   rate_hz: float = 10.0) -> None:
        """Send the position target at `rate_hz` [Hz wall] for `seconds` [s wall], pumping."""
        end = time.monotonic() + seconds
        while True:
            self.send_position_target_ned(north_m, east_m, down_m)
            left = end - time.monotonic()
            if left <= 0:
                return
            stop = time.monotonic() + min(1.0 / rate_hz, left)
            while time.monotonic() < stop:
                self.pump(stop - time.monotonic())

    def send_target_ned(self, position: Sequence[float] | None, velocity: Sequence[float] | None = None) -> None:
        """One SET_POSITION_TARGET_LOCAL_NED with the type_mask of what is given: position
        [m] and/or velocity [m/s] (local NED); acceleration, yaw and yaw rate ignored."""
        self._require_target()
        if position is None and velocity is None:
            raise ValueError("offboard target: a position or a velocity is needed")
        mask = _IGNORE_ACC | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        if position is None:
            mask |= _IGNORE_POS
        if velocity is None:
            mask |= _IGNORE_VEL
        p = tuple(position) if position is not None else (0.0, 0.0, 0.0)
        v = tuple(velocity) if velocity is not None else (0.0, 0.0, 0.0)
        self.mav.set_position_target_local_ned_send(
            int(self.t_s * 1000) & 0xFFFFFFFF, self.target_system, self.target_component, M.MAV_FRAME_LOCAL_NED,
            mask, *p, *v, 0, 0, 0, 0, 0)

    @contextlib.contextmanager
    def streaming(self, send: Callable[[], None], rate_hz: float = 20.0):
        """Call ``send()`` at `rate_hz` [Hz wall] while the block pumps the link (every wait,
        command and ACK in it keeps the stream going), starting now."""
        stream = [1.0 / rate_hz, time.monotonic(), send]
        self._streams.append(stream)
        try:
            self._beat()
            yield stream
        finally:
            self._streams.remove(stream)

    def offboard(self, target: Callable[[float], tuple], duration_s: float, rate_hz: float = 20.0,
                 prestream_s: float = 1.0, arm: bool = False, then: str | Mode | None = "AUTO.LOITER",
                 on_tick: Callable[[float], None] | None = None) -> None:
        """Fly `target` in OFFBOARD: stream first, then switch (PX4 refuses OFFBOARD without a
        stream), optionally arm, keep streaming for `duration_s` of simulation time, switch to
        `then` (None: stay in OFFBOARD and stop streaming; the vehicle's COM_OBL_ACT follows).

        Parameters
        ----------
        target : callable
            ``target(t) -> (position or None, velocity or None)``, local NED [m, m/s], `t` [s]
            of simulation time since the switch (0 while pre-streaming).
        """
        t0 = [None]

        def elapsed():
            return 0.0 if t0[0] is None else max(self.t_s - t0[0], 0.0)

        with self.streaming(lambda: self.send_target_ned(*target(elapsed())), rate_hz):
            wall_end = time.monotonic() + prestream_s
            while time.monotonic() < wall_end:
                self.pump(wall_end - time.monotonic())
            self.set_mode(Mode.OFFBOARD)
            t0[0] = self.t_s
            if arm and not self.armed:
                self.arm()
            while elapsed() < duration_s:
                self.pump(0.05)
                if on_tick is not None:
                    on_tick(elapsed())
            if then is not None:
                mode = parse_mode(then) if isinstance(then, str) else then
                self.set_mode(mode)
                self.wait_until(lambda: self.mode == mode_display_name(mode), 3.0, f"{mode_display_name(mode)} "
                                "in the HEARTBEAT")

    # -- faults ------------------------------------------------------------------------------
    def inject_failure(self, unit: int, failure_type: int, instance: int = 0, param4: float = 0.0):
        """MAV_CMD_INJECT_FAILURE (FAILURE_UNIT, FAILURE_TYPE, instance 0 = all)."""
        return self.command_long(M.MAV_CMD_INJECT_FAILURE, unit, failure_type, instance, param4)

    def motor_fault(self, instance: int, fraction: float):
        """Motor `instance` (1-4, 0 all) at `fraction` of its thrust efficiency: 0 OFF, 1 OK
        (clears), in between SLOW with the fraction in param4 (quadpilot's reading)."""
        if not (math.isfinite(fraction) and 0.0 <= fraction <= 1.0):
            raise ValueError(f"motor fault: fraction must be in [0, 1], got {fraction}")
        if fraction == 0.0:
            ftype = M.FAILURE_TYPE_OFF
        elif fraction == 1.0:
            ftype = M.FAILURE_TYPE_OK
        else:
            ftype = M.FAILURE_TYPE_SLOW
        return self.inject_failure(M.FAILURE_UNIT_SYSTEM_MOTOR, ftype, instance, fraction)

    def additive_fault(self, thrust_n: float, tau_phi_nm: float = 0.0, tau_theta_nm: float = 0.0,
                       tau_psi_nm: float = 0.0, t_on_s: float = math.nan):
        """quadpilot's additive actuator fault (command 31010, the paper's model, eq. (1)).

        Parameters
        ----------
        thrust_n : float
            Thrust deviation [N].
        tau_phi_nm, tau_theta_nm, tau_psi_nm : float
            Roll, pitch, yaw torque deviations [N m], in the core's body axes (the torques of
            eq. (1); not FRD).
        t_on_s : float
            Switch-on time [s of simulation time]; NaN: now. All zero clears the fault.
        """
        return self.command_long(QP_CMD_ADDITIVE_FAULT, thrust_n, tau_phi_nm, tau_theta_nm, tau_psi_nm, t_on_s)

    # -- waits -------------------------------------------------------------------------------
    def wait_prearm(self, timeout_s: float = 10.0) -> None:
        """Until SYS_STATUS says the pre-arm checks pass."""
        self.wait_until(lambda: self.prearm_ok, timeout_s, "the pre-arm checks to pass (SYS_STATUS)")

    def wait_disarmed(self, timeout_s: float) -> None:
        """Until a HEARTBEAT says disarmed and EXTENDED_SYS_STATE says on the ground."""
        self.wait_until(lambda: not self.armed and self.landed_state == M.MAV_LANDED_STATE_ON_GROUND,
                        timeout_s, "landed and disarmed")



# =============================================================================================
# A live view
# =============================================================================================
class WatchView:
    """``gcs watch``: the vehicle's state from its messages, as a few lines of text.

    Feed it every message (:meth:`add`, a link listener); :meth:`render` is one frame: mode and
    arming, position and velocity (local NED), attitude, the tracking error against
    POSITION_TARGET_LOCAL_NED, the health flags of SYS_STATUS (motors, pre-arm) and the latest
    STATUSTEXT lines (failsafes and faults arrive as those).
    """

    def __init__(self, n_texts: int = 5):
        self.hb = None
        self.pos = None
        self.att = None
        self.target = None
        self.sys_status = None
        self.landed_state = None
        self.t_s = 0.0
        self.texts: deque = deque(maxlen=n_texts)

    def add(self, msg) -> None:
        kind = msg.get_type()
        if getattr(msg, "time_boot_ms", None) is not None and kind in ("LOCAL_POSITION_NED", "ATTITUDE"):
            self.t_s = msg.time_boot_ms * 1e-3
        if kind == "HEARTBEAT":
            self.hb = msg
        elif kind == "LOCAL_POSITION_NED":
            self.pos = msg
        elif kind == "ATTITUDE":
            self.att = msg
        elif kind == "POSITION_TARGET_LOCAL_NED":
            self.target = msg
        elif kind == "SYS_STATUS":
            self.sys_status = msg
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = msg.landed_state
        elif kind == "STATUSTEXT":
            sev = enum_name("MAV_SEVERITY", msg.severity).removeprefix("MAV_SEVERITY_")
            self.texts.append(f"{self.t_s:8.2f} s  {sev:<9} {_text(msg)}")

    @property
    def tracking_error(self) -> float | None:
        """|position - position target| [m], when both arrived and the target has a position."""
        if self.pos is None or self.target is None or (self.target.type_mask & _IGNORE_POS) == _IGNORE_POS:
            return None
        return math.dist((self.pos.x, self.pos.y, self.pos.z), (self.target.x, self.target.y, self.target.z))

    def render(self) -> list[str]:
        """One frame, line by line."""
        if self.hb is None:
            return ["waiting for the vehicle's HEARTBEAT ..."]
        armed = bool(self.hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        state = enum_name("MAV_STATE", self.hb.system_status).removeprefix("MAV_STATE_")
        landed = "" if self.landed_state is None else \
            enum_name("MAV_LANDED_STATE", self.landed_state).removeprefix("MAV_LANDED_STATE_")
        lines = [f"t {self.t_s:8.2f} s   mode {mode_name(self.hb.custom_mode):<13} "
                 f"{'ARMED' if armed else 'disarmed'}   {state}   {landed}"]
        if self.pos is not None:
            p = self.pos
            lines.append(f"position NED  N {p.x:8.2f}  E {p.y:8.2f}  D {p.z:8.2f} m    "
                         f"velocity {p.vx:6.2f} {p.vy:6.2f} {p.vz:6.2f} m/s")
        if self.att is not None:
            a = self.att
            lines.append(f"attitude      roll {math.degrees(a.roll):7.2f}  pitch {math.degrees(a.pitch):7.2f}  "
                         f"yaw {math.degrees(a.yaw):7.2f} deg   rates {a.rollspeed:6.2f} {a.pitchspeed:6.2f} "
                         f"{a.yawspeed:6.2f} rad/s")
        err = self.tracking_error
        if err is not None:
            t = self.target
            lines.append(f"target NED    N {t.x:8.2f}  E {t.y:8.2f}  D {t.z:8.2f} m    tracking error {err:6.2f} m")
        if self.sys_status is not None:
            health = self.sys_status.onboard_control_sensors_health
            motors = "OK" if health & M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS else "FAILED"
            prearm = "ok" if health & M.MAV_SYS_STATUS_PREARM_CHECK else "failing"
            lines.append(f"health        motors {motors}   pre-arm checks {prearm}")
        lines.append("messages:")
        lines.extend("  " + t for t in self.texts)
        return lines
