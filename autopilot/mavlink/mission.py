"""Mission items and the mission transfer protocol (upload, download, clear, set current), one
:class:`MissionTransfer` per mission type (the mission, the geofence, the rally points).

Items are stored as the integer form of MISSION_ITEM_INT (global frames: degrees x 1e7 in x/y;
MAV_FRAME_LOCAL_NED: metres x 1e4 in x/y, z in metres), whichever message brought them
(the deprecated float MISSION_ITEM is converted), so a download returns what was uploaded.
Each item is validated when it arrives; the first invalid one ends the upload with the
MISSION_ACK result that names the offending field, and the vehicle's mission is unchanged.

Upload is atomic: :class:`MissionTransfer` hands a complete item list to its owner only after
the last item was accepted (``on_complete``). Per-item timeout and retries follow PX4
(re-request after 250 ms, at most 5 retries, then the transfer is cancelled); a timeout counts
only when it has passed in both simulation and wall-clock time (:class:`LinkTimer`).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from autopilot.frames import GeodeticOrigin, ned_to_enu
from autopilot.mavlink.command_params import INT32_UNSET, MISSION_SLOTS, actuator_param_error, first_unused_slot_set
from autopilot.mavlink.dialect import QP_CMD_LEMNISCATE, LinkTimer, mavlink2, statustext

__all__ = ["MissionItem", "validate_item", "check_lat_lon", "MissionTransfer", "ItemError", "GLOBAL_FRAMES",
           "RELATIVE_ALT_FRAMES", "SUPPORTED_COMMANDS", "DO_COMMANDS", "MAX_ITEMS"]

M = mavlink2
MAX_ITEMS = 500
RETRY_TIMEOUT = 0.25
"""Re-request an item after this long without it [s] (both clocks)."""
MAX_RETRIES = 5

GLOBAL_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_INT,
                 M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
RELATIVE_ALT_FRAMES = (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
NAV_POSITION_COMMANDS = (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME, M.MAV_CMD_NAV_LAND,
                         M.MAV_CMD_NAV_TAKEOFF)
DO_COMMANDS = (M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_DO_JUMP, M.MAV_CMD_COMPONENT_ARM_DISARM,
               M.MAV_CMD_DO_SET_ACTUATOR)
"""Items applied on the way to the next navigation item (never reported reached)."""
SUPPORTED_COMMANDS = NAV_POSITION_COMMANDS + DO_COMMANDS + (M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_DELAY,
                                                            QP_CMD_LEMNISCATE)
NAV_COMMANDS = NAV_POSITION_COMMANDS + (M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_DELAY, QP_CMD_LEMNISCATE)
MAX_JUMP_REPEATS = 65535
"""Largest DO_JUMP repeat count (PX4 keeps it in 16 bits)."""


@dataclass(frozen=True)
class MissionItem:
    """One mission item in MISSION_ITEM_INT form.

    Attributes
    ----------
    seq, frame, command, autocontinue : int
    param1, param2, param3, param4 : float
        Command parameters, units as the MAVLink command defines them.
    x, y : int
        Global frames: latitude, longitude [deg x 1e7]; MAV_FRAME_LOCAL_NED: north, east
        [m x 1e4]; MAV_FRAME_MISSION: param5, param6 as sent (INT32_MAX: not used).
    z : float
        Altitude [m] (AMSL or above home, by frame) or down [m] in MAV_FRAME_LOCAL_NED.
    """

    seq: int
    frame: int
    command: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float

    @property
    def is_nav(self) -> bool:
        """True for items the navigator flies (and reports with MISSION_ITEM_REACHED)."""
        return self.command in NAV_COMMANDS

    @property
    def has_position(self) -> bool:
        """False when x and y say "here" (0/0 for take-off, land, loiter)."""
        return self.command in NAV_POSITION_COMMANDS and not (self.x == 0 and self.y == 0
                                                              and self.command != M.MAV_CMD_NAV_WAYPOINT)

    def position(self, origin: GeodeticOrigin, home_alt: float) -> tuple[float, float, float]:
        """Target in the core frame (x East, y North, z Up) [m].

        Parameters
        ----------
        origin : GeodeticOrigin
            The local origin (ground level).
        home_alt : float
            Altitude of home [m AMSL], the reference of relative-altitude frames.
        """
        if self.frame == M.MAV_FRAME_LOCAL_NED:
            return ned_to_enu(self.x * 1e-4, self.y * 1e-4, self.z)
        alt = self.z + home_alt if self.frame in RELATIVE_ALT_FRAMES else self.z
        return origin.to_local(self.x * 1e-7, self.y * 1e-7, alt)

    def to_int_message(self, target_system: int, target_component: int, current: int,
                       mission_type: int = M.MAV_MISSION_TYPE_MISSION):
        return M.MAVLink_mission_item_int_message(
            target_system, target_component, self.seq, self.frame, self.command, current,
            self.autocontinue, self.param1, self.param2, self.param3, self.param4, self.x, self.y,
            self.z, mission_type)

    def to_float_message(self, target_system: int, target_component: int, current: int,
                         mission_type: int = M.MAV_MISSION_TYPE_MISSION):
        scale = 1.0 / _float_scale(self.frame, self.command)
        return M.MAVLink_mission_item_message(
            target_system, target_component, self.seq, self.frame, self.command, current,
            self.autocontinue, self.param1, self.param2, self.param3, self.param4,
            self.x * scale, self.y * scale, self.z, mission_type)


SCALED_XY_COMMANDS = (M.MAV_CMD_DO_SET_ACTUATOR,)
"""Items whose x / y are plain parameters 5 and 6 scaled by 1e7 in MISSION_ITEM_INT (PX4:
DO_SET_ACTUATOR's actuators 5 and 6), whatever the frame; MISSION_ITEM carries them unscaled."""


def _float_scale(frame: int, command: int) -> float:
    """MISSION_ITEM's x / y times this is MISSION_ITEM_INT's."""
    if command in SCALED_XY_COMMANDS:
        return 1e7
    return {M.MAV_FRAME_LOCAL_NED: 1e4, M.MAV_FRAME_MISSION: 1.0}.get(frame, 1e7)


def scaled_param(v: int) -> float:
    """An x / y of SCALED_XY_COMMANDS as its parameter: v * 1e-7, NaN for INT32_MAX / INT32_MIN."""
    return math.nan if v in INT32_UNSET else v * 1e-7


def actuator_values(item: MissionItem) -> list:
    """DO_SET_ACTUATOR's param1..param7 of an item (params 5, 6 from x / y)."""
    return [item.param1, item.param2, item.param3, item.param4, scaled_param(item.x), scaled_param(item.y), item.z]


class ItemError(Exception):
    """An item refused at upload; `result` is the MAV_MISSION_RESULT to send."""

    def __init__(self, result: int, reason: str):
        super().__init__(reason)
        self.result = result
        self.reason = reason


def item_from_message(msg) -> MissionItem:
    """MissionItem from MISSION_ITEM_INT or MISSION_ITEM (floats converted to integers).

    Raises ItemError for non-finite or out-of-range x / y in the float form (NaN is "not used",
    INT32_MAX, in an item without a position).
    """
    if msg.get_type() == "MISSION_ITEM_INT":
        x, y = int(msg.x), int(msg.y)
    else:
        scale = _float_scale(msg.frame, msg.command)
        positional = msg.command in NAV_POSITION_COMMANDS
        if not math.isfinite(msg.x) and (positional or not math.isnan(msg.x)):
            raise ItemError(M.MAV_MISSION_INVALID_PARAM5_X, f"item {msg.seq}: x not finite")
        if not math.isfinite(msg.y) and (positional or not math.isnan(msg.y)):
            raise ItemError(M.MAV_MISSION_INVALID_PARAM6_Y, f"item {msg.seq}: y not finite")
        mx, my = (v if math.isfinite(v) else INT32_UNSET[0] / scale for v in (msg.x, msg.y))
        if abs(mx * scale) > INT32_UNSET[0] or abs(my * scale) > INT32_UNSET[0]:
            raise ItemError(M.MAV_MISSION_INVALID_PARAM5_X, f"item {msg.seq}: x/y out of range")
        x, y = int(round(mx * scale)), int(round(my * scale))
    return MissionItem(int(msg.seq), int(msg.frame), int(msg.command), int(msg.autocontinue),
                       float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4),
                       x, y, float(msg.z))


def _unused_slot(item: MissionItem) -> int:
    """The first parameter slot the item's command does not use but that holds a value (0:
    none), as PX4 checks it: param1..4 always; in MAV_FRAME_MISSION also x, y, z (params 5-7),
    which in a global or local frame are the item's coordinates."""
    mask = MISSION_SLOTS.get(item.command)
    if mask is None:
        return 0
    floats = (item.param1, item.param2, item.param3, item.param4)
    ints = (item.x, item.y, item.z) if item.frame == M.MAV_FRAME_MISSION else ()
    return first_unused_slot_set(mask, floats, ints)


_SLOT_RESULTS = (None, M.MAV_MISSION_INVALID_PARAM1, M.MAV_MISSION_INVALID_PARAM2, M.MAV_MISSION_INVALID_PARAM3,
                 M.MAV_MISSION_INVALID_PARAM4, M.MAV_MISSION_INVALID_PARAM5_X, M.MAV_MISSION_INVALID_PARAM6_Y,
                 M.MAV_MISSION_INVALID_PARAM7)


def _validate_do_item(item: MissionItem, count: int | None) -> None:
    """DO_CHANGE_SPEED, DO_JUMP, COMPONENT_ARM_DISARM, DO_SET_ACTUATOR, NAV_DELAY: their parameters."""
    c, s = item.command, item.seq
    p1, p2 = item.param1, item.param2
    if item.frame not in GLOBAL_FRAMES + (M.MAV_FRAME_MISSION,):
        raise ItemError(M.MAV_MISSION_UNSUPPORTED_FRAME, f"item {s}: frame {item.frame} unsupported")
    if c == M.MAV_CMD_DO_CHANGE_SPEED:
        if not (math.isfinite(p1) and int(p1) in (0, 1, 2, 3)):
            raise ItemError(M.MAV_MISSION_INVALID_PARAM1, f"item {s}: speed type {p1}")
        if not (math.isfinite(p2) and (p2 == -1 or 0.0 < p2 <= 20.0)):
            raise ItemError(M.MAV_MISSION_INVALID_PARAM2, f"item {s}: speed {p2} m/s")
    elif c == M.MAV_CMD_DO_JUMP:
        # PX4 refuses a jump to itself or past the mission (its feasibility check)
        target_ok = math.isfinite(p1) and p1 == int(p1) and 0 <= p1 != s and (count is None or p1 < count)
        if not target_ok:
            raise ItemError(M.MAV_MISSION_INVALID_PARAM1, f"item {s}: DO_JUMP to item {p1}")
        if not (math.isfinite(p2) and p2 == int(p2) and 0 <= p2 <= MAX_JUMP_REPEATS):
            raise ItemError(M.MAV_MISSION_INVALID_PARAM2, f"item {s}: DO_JUMP repeat count {p2}")
    elif c == M.MAV_CMD_COMPONENT_ARM_DISARM:
        if p1 not in (0.0, 1.0):
            raise ItemError(M.MAV_MISSION_INVALID_PARAM1, f"item {s}: arm must be 0 or 1, got {p1}")
    elif c == M.MAV_CMD_DO_SET_ACTUATOR:
        slot, why = actuator_param_error(actuator_values(item))
        if slot:
            raise ItemError(_SLOT_RESULTS[slot], f"item {s}: {why}")
    elif c == M.MAV_CMD_NAV_DELAY:
        # param1 < 0 asks for a time of day (params 2-4, UTC): the simulation has no UTC clock
        if not (math.isfinite(p1) and 0.0 <= p1 <= 3600.0):
            raise ItemError(M.MAV_MISSION_INVALID_PARAM1, f"item {s}: delay {p1} s (0-3600; no time of day)")


def check_lat_lon(item: MissionItem, what: str = "item") -> None:
    """Latitude and longitude of a global-frame item within [-90, 90] and [-180, 180] deg."""
    if not -900_000_000 <= item.x <= 900_000_000:
        raise ItemError(M.MAV_MISSION_INVALID_PARAM5_X, f"{what} {item.seq}: latitude {item.x * 1e-7} deg")
    if not -1_800_000_000 <= item.y <= 1_800_000_000:
        raise ItemError(M.MAV_MISSION_INVALID_PARAM6_Y, f"{what} {item.seq}: longitude {item.y * 1e-7} deg")


def validate_item(item: MissionItem, origin: GeodeticOrigin, home_alt: float,
                  max_distance: float, max_altitude: float, count: int | None = None) -> str:
    """Refuse an item the vehicle cannot fly, with the MAV_MISSION_RESULT naming the field.

    As PX4: a value in a parameter slot the command does not use is refused
    (MAV_MISSION_INVALID_PARAMn, :mod:`autopilot.mavlink.command_params`); a waypoint below home
    is accepted with a warning (PX4's feasibility check only warns), and flown at the lowest
    altitude the navigator allows.

    Parameters
    ----------
    item : MissionItem
    origin : GeodeticOrigin
    home_alt : float
        Home altitude [m AMSL].
    max_distance : float
        Largest horizontal distance from the origin [m] (MIS_DIST_MAX).
    max_altitude : float
        Highest altitude above the ground [m] (QP_ALT_MAX).
    count : int, optional
        Items in the mission being uploaded (checks a DO_JUMP's target).

    Returns
    -------
    str
        A warning to send (empty: none).

    Raises
    ------
    ItemError
    """
    c, s = item.command, item.seq
    if c not in SUPPORTED_COMMANDS:
        raise ItemError(M.MAV_MISSION_UNSUPPORTED, f"item {s}: command {c} unsupported")
    slot = _unused_slot(item)
    if slot:
        raise ItemError(_SLOT_RESULTS[slot], f"item {s}: command {c} does not use param{slot}")
    p1, p2, p3, p4 = item.param1, item.param2, item.param3, item.param4
    if c in DO_COMMANDS or c == M.MAV_CMD_NAV_DELAY:
        _validate_do_item(item, count)
        return ""
    if c == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        return ""
    if c == QP_CMD_LEMNISCATE:
        if not (math.isfinite(p1) and 0.1 <= p1 <= 100.0):
            raise ItemError(M.MAV_MISSION_INVALID_PARAM1, f"item {s}: half-width {p1} m")
        if not (math.isfinite(p2) and 0.0 < p2 <= 100.0):
            raise ItemError(M.MAV_MISSION_INVALID_PARAM2, f"item {s}: turns {p2}")
        if not (math.isfinite(p3) and abs(p3) <= 5.0):
            raise ItemError(M.MAV_MISSION_INVALID_PARAM3, f"item {s}: rate {p3} rad/s")
        if not (math.isfinite(p4) and 0.0 <= p4 <= 60.0):
            raise ItemError(M.MAV_MISSION_INVALID_PARAM4, f"item {s}: ramp {p4} s")
        return ""
    # Positional NAV items.
    if item.frame not in GLOBAL_FRAMES + (M.MAV_FRAME_LOCAL_NED,):
        raise ItemError(M.MAV_MISSION_UNSUPPORTED_FRAME, f"item {s}: frame {item.frame} unsupported")
    if c in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME):
        if not (math.isfinite(p1) and 0.0 <= p1 <= 3600.0):
            raise ItemError(M.MAV_MISSION_INVALID_PARAM1, f"item {s}: hold time {p1} s")
    if c == M.MAV_CMD_NAV_WAYPOINT and math.isfinite(p2) and p2 < 0.0:
        raise ItemError(M.MAV_MISSION_INVALID_PARAM2, f"item {s}: acceptance radius {p2} m")
    if item.frame in GLOBAL_FRAMES:
        check_lat_lon(item)
    if not math.isfinite(item.z):
        raise ItemError(M.MAV_MISSION_INVALID_PARAM7, f"item {s}: altitude not finite")
    if item.frame == M.MAV_FRAME_LOCAL_NED or item.has_position:
        x, y, z = item.position(origin, home_alt)
        if math.hypot(x, y) > max_distance:
            raise ItemError(M.MAV_MISSION_INVALID_PARAM5_X,
                            f"item {s}: {math.hypot(x, y):.0f} m from home > {max_distance:.0f}")
    else:  # "here": only the altitude matters
        z = (item.z + home_alt if item.frame in RELATIVE_ALT_FRAMES else item.z) - origin.alt_m
    if c == M.MAV_CMD_NAV_LAND:
        return ""
    if z > max_altitude:
        raise ItemError(M.MAV_MISSION_INVALID_PARAM7, f"item {s}: altitude {z:.1f} m above ground")
    if z < home_alt - origin.alt_m:
        return f"Waypoint {s} below home ({z - (home_alt - origin.alt_m):.1f} m)"
    return ""


class MissionTransfer:
    """Upload and download state machine of one mission type (mission, fence or rally points).

    Parameters
    ----------
    validate : callable
        ``validate(item, count)`` raising ItemError for an item the vehicle refuses (`count`:
        the items announced); it may return a warning (str) to send with the final ACK.
    on_complete : callable
        ``on_complete(items)`` with the complete list after a successful upload (or [] for a
        count of 0 or MISSION_CLEAR_ALL). Called before the final MISSION_ACK is returned.
    current : callable
        ``current()`` -> index of the current item (for the download's `current` flag).
    mission_type : int
        The MAV_MISSION_TYPE this transfer carries; messages of another type are not its own
        (`handle` returns None), except MISSION_CLEAR_ALL of MAV_MISSION_TYPE_ALL.
    validate_all : callable, optional
        ``validate_all(items)`` raising ItemError for a complete upload the vehicle refuses as
        a whole (a fence that leaves home out); called before `on_complete`.
    normalize : callable, optional
        ``normalize(item) -> item``: the item as stored, once `validate` accepted it (a fence
        vertex count rounded to the integer PX4 stores).
    max_items : int
        The most items this type stores; a larger MISSION_COUNT is MAV_MISSION_NO_SPACE.
    """

    def __init__(self, validate: Callable, on_complete: Callable, current: Callable[[], int],
                 mission_type: int = M.MAV_MISSION_TYPE_MISSION, validate_all: Callable | None = None,
                 normalize: Callable | None = None, max_items: int = MAX_ITEMS):
        self.validate = validate
        self.on_complete = on_complete
        self.current = current
        self.mission_type = mission_type
        self.validate_all = validate_all
        self.normalize = normalize
        self.max_items = max_items
        self.items: tuple[MissionItem, ...] = ()
        self._upload: list[MissionItem] | None = None
        self._warnings: list[str] = []
        self._count = 0
        self._partner = (0, 0)
        self._link = 0
        self._use_int = True
        self._timer = LinkTimer()
        self._retries = 0
        self.cancelled_uploads = 0

    @property
    def uploading(self) -> bool:
        return self._upload is not None

    def _ack(self, partner, result: int, mission_type: int | None = None):
        mt = self.mission_type if mission_type is None else mission_type
        return M.MAVLink_mission_ack_message(partner[0], partner[1], result, mt)

    def _request(self, seq: int):
        if self._use_int:
            return M.MAVLink_mission_request_int_message(*self._partner, seq, self.mission_type)
        return M.MAVLink_mission_request_message(*self._partner, seq, self.mission_type)

    def set_items(self, items) -> None:
        self.items = tuple(items)

    def _refused(self, partner, err: ItemError) -> list:
        self._upload = None
        # MAV_MISSION_ERROR carries PX4's own sentence (a geofence refusal), sent as it is
        text = err.reason if err.result == M.MAV_MISSION_ERROR else f"mission refused: {err.reason}"
        return [self._ack(partner, err.result), statustext(M.MAV_SEVERITY_WARNING, text)]

    def handle(self, msg, t_sim: float, t_wall: float, link: int = 0) -> list | None:
        """Replies to a mission message of this transfer's type, or None if `msg` is not one
        this transfer handles."""
        t = msg.get_type()
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        mission_type = getattr(msg, "mission_type", M.MAV_MISSION_TYPE_MISSION)
        if t == "MISSION_CLEAR_ALL" and mission_type == M.MAV_MISSION_TYPE_ALL:
            if self.uploading and partner != self._partner:
                return [self._ack(partner, M.MAV_MISSION_DENIED, mission_type)]
            self._upload = None
            self.items = ()
            self.on_complete([])
            return [self._ack(partner, M.MAV_MISSION_ACCEPTED, mission_type)]
        if mission_type != self.mission_type:
            return None
        if t == "MISSION_COUNT":
            if self.uploading and partner != self._partner:
                return [self._ack(partner, M.MAV_MISSION_DENIED)]
            if msg.count == 0:
                self._upload = None
                self.items = ()
                self.on_complete([])
                return [self._ack(partner, M.MAV_MISSION_ACCEPTED)]
            if msg.count > self.max_items:
                return [self._ack(partner, M.MAV_MISSION_NO_SPACE)]
            self._upload, self._count, self._partner, self._link = [], int(msg.count), partner, link
            self._warnings = []
            self._use_int = True
            self._retries = 0
            self._timer.mark(t_sim, t_wall)
            return [self._request(0)]
        if t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            if not self.uploading or partner != self._partner:
                return []
            if t == "MISSION_ITEM":
                self._use_int = False  # answer a legacy client in its own dialect
            expected = len(self._upload)
            if msg.seq != expected:
                # Duplicate or out of order: ask again for the one we need.
                self._timer.mark(t_sim, t_wall)
                return [self._request(expected)]
            try:
                item = item_from_message(msg)
                warning = self.validate(item, self._count)
            except ItemError as err:
                return self._refused(partner, err)
            if self.normalize is not None:
                item = self.normalize(item)
            self._upload.append(item)
            if warning:
                self._warnings.append(warning)
            self._retries = 0
            self._timer.mark(t_sim, t_wall)
            if len(self._upload) < self._count:
                return [self._request(len(self._upload))]
            items = tuple(self._upload)
            if self.validate_all is not None:
                try:
                    self.validate_all(items)
                except ItemError as err:
                    return self._refused(partner, err)
            self._upload = None
            self.items = items
            self.on_complete(list(items))
            return [self._ack(partner, M.MAV_MISSION_ACCEPTED)] + \
                [statustext(M.MAV_SEVERITY_WARNING, f"Warning: {w}") for w in self._warnings]
        if t == "MISSION_REQUEST_LIST":
            return [M.MAVLink_mission_count_message(partner[0], partner[1], len(self.items),
                                                    self.mission_type)]
        if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if not 0 <= msg.seq < len(self.items):
                return [self._ack(partner, M.MAV_MISSION_INVALID_SEQUENCE)]
            item = self.items[msg.seq]
            cur = int(msg.seq == self.current())
            if t == "MISSION_REQUEST_INT":
                return [item.to_int_message(partner[0], partner[1], cur, self.mission_type)]
            return [item.to_float_message(partner[0], partner[1], cur, self.mission_type)]
        if t == "MISSION_CLEAR_ALL":
            if self.uploading and partner != self._partner:
                # Another client's upload is in progress: refused, as a second MISSION_COUNT is
                # (it would silently abort that upload); the uploading client may clear.
                return [self._ack(partner, M.MAV_MISSION_DENIED)]
            self._upload = None
            self.items = ()
            self.on_complete([])
            return [self._ack(partner, M.MAV_MISSION_ACCEPTED)]
        if t == "MISSION_ACK":
            return []  # end of a download; nothing to answer
        return None

    def poll(self, t_sim: float, t_wall: float) -> list:
        """Retries of a stalled upload: [(link, message)]."""
        if not self.uploading or not self._timer.expired(t_sim, t_wall, RETRY_TIMEOUT):
            return []
        self._timer.mark(t_sim, t_wall)
        if self._retries >= MAX_RETRIES:
            self._upload = None
            self.cancelled_uploads += 1
            return [(self._link, self._ack(self._partner, M.MAV_MISSION_OPERATION_CANCELLED))]
        self._retries += 1
        return [(self._link, self._request(len(self._upload)))]
