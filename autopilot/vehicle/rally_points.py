"""Rally points (pure): the safe landing points RTL may return to, and which one it takes.

MAV_MISSION_TYPE_RALLY items, MAV_CMD_NAV_RALLY_POINT in a global frame (PX4's safe points).
RTL_TYPE chooses the destination as PX4's RTL does for a multicopter without a mission landing
pattern (quadpilot has no DO_LAND_START) and without a battery time estimate (no battery
model): 0, 3 and 6 the closest of home and the rally points (6: "if battery remaining estimate
is not available, return to the closest safe point"), 1 and 5 the closest rally point, home
when there is none. 2 and 4 (mission paths) are not offered (the parameter refuses them).
"Closest" is the horizontal distance from where the vehicle is when RTL starts.

Frames: the core's (x East, y North, z Up, origin on the ground at the boot home) [m].
"""
from __future__ import annotations

import math

from autopilot import parameters as P
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.mavlink.mission import (
    GLOBAL_FRAMES,
    RELATIVE_ALT_FRAMES,
    ItemError,
    MissionItem,
    MissionTransfer,
    check_lat_lon,
)

__all__ = ["RallyPoints", "validate_rally_item"]

RALLY_FIRST_TYPES = (1, 5)
"""RTL_TYPE values that prefer a rally point to home."""


def validate_rally_item(item: MissionItem, origin, max_distance: float) -> str:
    """One rally point: MAV_CMD_NAV_RALLY_POINT, global frame, within MIS_DIST_MAX of home."""
    c, s = item.command, item.seq
    if c != M.MAV_CMD_NAV_RALLY_POINT:
        raise ItemError(M.MAV_MISSION_UNSUPPORTED, f"rally item {s}: command {c} unsupported (no approaches)")
    if item.frame not in GLOBAL_FRAMES:
        raise ItemError(M.MAV_MISSION_UNSUPPORTED_FRAME, f"rally item {s}: frame {item.frame} unsupported")
    check_lat_lon(item, "rally item")
    if not math.isfinite(item.z):
        raise ItemError(M.MAV_MISSION_INVALID_PARAM7, f"rally item {s}: altitude not finite")
    x, y, _ = origin.to_local(item.x * 1e-7, item.y * 1e-7, origin.alt_m)
    if math.hypot(x, y) > max_distance:
        raise ItemError(M.MAV_MISSION_INVALID_PARAM5_X,
                        f"rally item {s}: {math.hypot(x, y):.0f} m from home > {max_distance:.0f}")
    return ""


class RallyPoints:
    """The stored rally points and the RTL destination.

    Parameters
    ----------
    params : ParameterRegistry
    status : VehicleStatus

    Attributes
    ----------
    transfer : MissionTransfer
        The rally protocol (MAV_MISSION_TYPE_RALLY) and its accepted items.
    """

    def __init__(self, params, status):
        self.params = params
        self.status = status
        self.transfer = MissionTransfer(self._validate, lambda items: None, lambda: -1, M.MAV_MISSION_TYPE_RALLY)

    def _validate(self, item: MissionItem, count: int | None) -> str:
        return validate_rally_item(item, self.status.origin, self.params[P.MIS_DIST_MAX])

    def points(self) -> list[tuple[float, float, float]]:
        """The rally points in the core frame [m] (z: the point's altitude above the origin)."""
        o = self.status.origin
        out = []
        for item in self.transfer.items:
            alt = item.z + self.status.home_alt_amsl if item.frame in RELATIVE_ALT_FRAMES else item.z
            out.append(o.to_local(item.x * 1e-7, item.y * 1e-7, alt))
        return out

    def destination(self, here) -> tuple[tuple[float, float, float], int]:
        """Where an RTL from `here` (core frame [m]) goes, by RTL_TYPE: (point [m], rally point
        index or -1 for home)."""
        home = tuple(self.status.home)
        rally = self.points()
        if not rally:
            return home, -1
        rtl_type = self.params.get_int(P.RTL_TYPE)
        candidates = [(p, i) for i, p in enumerate(rally)]
        if rtl_type not in RALLY_FIRST_TYPES:
            candidates.append((home, -1))
        return min(candidates, key=lambda c: math.hypot(c[0][0] - here[0], c[0][1] - here[1]))
