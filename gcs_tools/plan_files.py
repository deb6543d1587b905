"""Files a ground station reads and writes (pure; no connection): mission items and QGC WPL 110
files, QGroundControl .plan files, PX4/QGC parameter files, offboard trajectories (CSV).

Frames and units: MAVLink's (global items in degrees and metres AMSL or relative, local items
NED metres); times in seconds.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.mavlink.mission import MAX_ITEMS
from gcs_tools.input_files import load_json, read_text
from gcs_tools.link_common import command_name

__all__ = ["PlanItem", "parse_wpl", "format_wpl", "read_wpl", "write_wpl", "parse_plan", "format_plan",
           "read_mission", "write_mission", "parse_param_file", "format_param_file", "Trajectory",
           "GLOBAL_FRAMES", "LOCAL_FRAMES"]

GLOBAL_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_INT,
                 M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                 M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)
LOCAL_FRAMES = (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_ENU, M.MAV_FRAME_LOCAL_OFFSET_NED)


def _check_count(n: int, what: str) -> None:
    """A mission of more items than the vehicle holds (`autopilot.mavlink.mission.MAX_ITEMS`)."""
    if n > MAX_ITEMS:
        raise ValueError(f"{what}: {n} mission items, the vehicle holds at most {MAX_ITEMS}")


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
    _check_count(len(lines) - 1, "waypoint file")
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
    return parse_wpl(read_text(path, "waypoint file"))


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
        Not a plan file (or past the limits of `gcs_tools.input_files`), more items than the
        vehicle holds, a complex item, or an item without 7 numeric params, naming the item.
    """
    doc = load_json(text, "not a QGC plan file")
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan" or not isinstance(doc.get("mission"), dict):
        raise ValueError("not a QGC plan file: expected fileType 'Plan' and a 'mission'")
    mission = doc["mission"]
    raw = mission.get("items", [])
    if not isinstance(raw, list):
        raise ValueError("plan file: mission.items is not a list")
    _check_count(len(raw), "plan file")
    items = [_plan_item(n, it) for n, it in enumerate(raw, start=1)]
    home = mission.get("plannedHomePosition")
    try:
        return items, (tuple(float(v) for v in home) if home else None)
    except (TypeError, ValueError):
        raise ValueError(f"plan file: plannedHomePosition {home!r} is not three numbers") from None


def _plan_item(n: int, it) -> PlanItem:
    """Item `n` (1-based) of a .plan's mission."""
    if not isinstance(it, dict):
        raise ValueError(f"plan item {n}: not an object")
    if it.get("type") != "SimpleItem":
        raise ValueError(f"plan item {n}: {it.get('type')!r} ({it.get('complexItemType', '?')}) is not "
                         "supported; export the mission from QGC with simple items")
    params = it.get("params", [])
    if not isinstance(params, list) or len(params) != 7:
        raise ValueError(f"plan item {n}: expected 7 params, got {params!r:.40}")
    try:
        p1, p2, p3, p4, x, y, z = (_plan_number(v) for v in params)
        return PlanItem(int(it["command"]), int(it.get("frame", M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)),
                        x, y, z, p1, p2, p3, p4, int(bool(it.get("autoContinue", True))))
    except KeyError:
        raise ValueError(f"plan item {n}: no command") from None
    except (TypeError, ValueError):
        raise ValueError(f"plan item {n}: a command, frame or param is not a number") from None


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
    text = read_text(path, "mission file")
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
