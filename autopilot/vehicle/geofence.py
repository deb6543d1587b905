"""The geofence (pure): the fence a ground station uploads, and when the vehicle breaches it.

As PX4's navigator geofence (``geofence.cpp``, ``navigator_main.cpp`` geofence_breach_check):

* The fence is MAV_MISSION_TYPE_FENCE items: inclusion and exclusion polygons (a run of
  MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION items, param1 the vertex count) and
  circles (MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION / _EXCLUSION, param1 the radius [m]), global frames.
  A point is inside the fence when it is inside every inclusion shape and outside every
  exclusion shape (PX4's ``isInsidePolygonOrCircle``); an empty fence holds every point.
  GF_MAX_HOR_DIST and GF_MAX_VER_DIST (0: off) bound the distance from home and the height
  above it.
* At most MAX_FENCE_ITEMS (64) items, PX4's store (a longer MISSION_COUNT: NO_SPACE). A vertex
  count (param1) is rounded to the nearest integer, halves away from zero, and stored so; one
  that is not finite or not 3 to 64 is refused at its item (MAV_MISSION_INVALID_PARAM1).
* A fence is checked whole when its upload ends: a polygon whose run is not param1 items of
  its command and its count long (a vertex of another kind, another count, a circle inside the
  run) is refused (MAV_MISSION_INVALID_PARAM1), and the stored fence stays; so is a shape
  that leaves home out ("Geofence invalid, doesn't contain Home position") or, in the air
  with GF_ACTION not 0, the vehicle ("... doesn't contain current vehicle position"). PX4
  drops such a shape with that message; quadpilot refuses the upload with it
  (MAV_MISSION_ERROR), as an accepted fence that is not flown would be worse.
* Mission items outside the fence are refused at upload ("Geofence violation for waypoint N",
  PX4's feasibility check).
* Every 0.2 s of simulation time the position is checked (GF_PREDICT 0), or the point a brake
  now would stop at (GF_PREDICT 1, PX4's pre-emptive trigger); a new breach is reported once
  ("Geofence violation: <reason>", PX4's event) and its GF_ACTION is the commander's to fly.
* The contingency geofence (GF_CONT_H_MARGIN, 0: off): the points at least that far inside the
  fence (every shape's edge) and inside GF_MAX_HOR_DIST; horizontal only (GF_MAX_VER_DIST has no
  margin), a margin wider than the room left is breached everywhere. Coming within the margin is
  a contingency breach, flown by GF_CONT_ACTION; a mission leg or a Go-to into it, or across the
  fence, is refused (`path_violation`, PX4's path checker: a vehicle outside the fence may fly
  back in, one within the margin is checked against the fence only).

Frames: the core's (x East, y North, z Up, origin on the ground at the boot home) [m].
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from autopilot import parameters as P
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.mavlink.mission import GLOBAL_FRAMES, ItemError, MissionItem, MissionTransfer, check_lat_lon

__all__ = ["FenceShape", "Geofence", "FENCE_COMMANDS", "CHECK_INTERVAL_S", "CONT_DIST_TO_HOME", "CONT_FENCE",
           "shapes_from_items", "validate_fence_item"]

POLYGON_COMMANDS = (M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
CIRCLE_COMMANDS = (M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION)
FENCE_COMMANDS = POLYGON_COMMANDS + CIRCLE_COMMANDS
INCLUSION = (M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION)
CHECK_INTERVAL_S = 0.2
"""How often the breach check runs [s of simulation time] (PX4's GEOFENCE_CHECK_INTERVAL_US)."""
MAX_FENCE_ITEMS = 64
"""Fence items stored (PX4's dataman DM_KEY_FENCE_POINTS_MAX): the longest fence upload, and
so the largest polygon."""

# PX4's geofence_violation_reason_t texts.
DIST_TO_HOME = "maximum distance to Home exceeded"
MAX_ALTITUDE = "maximum altitude exceeded"
FENCE = "approaching or outside geofence"
# The contingency geofence's reasons (PX4's geofence_result cont_max_dist / cont_custom_fence).
CONT_DIST_TO_HOME = "within GF_CONT_H_MARGIN of the maximum distance to Home"
CONT_FENCE = "within GF_CONT_H_MARGIN of the geofence"
PATH_STEP_M = 1.0
"""Spacing [m] of the points a straight leg is checked at (at most MAX_PATH_POINTS of them)."""
MAX_PATH_POINTS = 2000


@dataclass(frozen=True)
class FenceShape:
    """One inclusion or exclusion area.

    Attributes
    ----------
    command : int
        The MAV_CMD_NAV_FENCE_* of its items.
    points : tuple of (x, y)
        Polygon vertices, or the circle's centre alone (core frame [m]).
    radius : float
        Circle radius [m] (0 for a polygon).
    """

    command: int
    points: tuple
    radius: float = 0.0

    @property
    def inclusion(self) -> bool:
        return self.command in INCLUSION

    def contains(self, x: float, y: float) -> bool:
        """Whether (x, y) [m] is inside the area (even-odd rule for polygons, as PX4's PNPOLY)."""
        if self.command in CIRCLE_COMMANDS:
            cx, cy = self.points[0]
            return math.hypot(x - cx, y - cy) < self.radius
        inside = False
        pts = self.points
        j = len(pts) - 1
        for i in range(len(pts)):
            (xi, yi), (xj, yj) = pts[i], pts[j]
            if (yi > y) != (yj > y) and x < (xj - xi) * (y - yi) / (yj - yi) + xi:
                inside = not inside
            j = i
        return inside

    def allows(self, x: float, y: float) -> bool:
        """Inside an inclusion area, outside an exclusion area."""
        return self.contains(x, y) == self.inclusion

    def clearance(self, x: float, y: float) -> float:
        """Distance [m] from (x, y) to the area's edge, positive on its allowed side."""
        if self.command in CIRCLE_COMMANDS:
            cx, cy = self.points[0]
            edge = abs(math.hypot(x - cx, y - cy) - self.radius)
        else:
            pts = self.points
            edge = min(_segment_distance(x, y, pts[i - 1], pts[i]) for i in range(len(pts)))
        return edge if self.allows(x, y) else -edge


def _segment_distance(x: float, y: float, a, b) -> float:
    """Distance [m] from (x, y) to the segment a-b."""
    (ax, ay), (bx, by) = a, b
    dx, dy = bx - ax, by - ay
    length2 = dx * dx + dy * dy
    f = 0.0 if length2 == 0.0 else min(max(((x - ax) * dx + (y - ay) * dy) / length2, 0.0), 1.0)
    return math.hypot(x - ax - f * dx, y - ay - f * dy)


def validate_fence_item(item: MissionItem) -> str:
    """One fence item on its own (the shapes are checked when the upload ends)."""
    c, s = item.command, item.seq
    if c not in FENCE_COMMANDS:
        raise ItemError(M.MAV_MISSION_UNSUPPORTED, f"fence item {s}: command {c} unsupported")
    if item.frame not in GLOBAL_FRAMES:
        raise ItemError(M.MAV_MISSION_UNSUPPORTED_FRAME, f"fence item {s}: frame {item.frame} unsupported")
    check_lat_lon(item, "fence item")
    p1 = item.param1
    if c in POLYGON_COMMANDS and not 3 <= vertex_count(p1) <= MAX_FENCE_ITEMS:
        raise ItemError(M.MAV_MISSION_INVALID_PARAM1,
                        f"fence item {s}: polygon of {p1} vertices (3 to {MAX_FENCE_ITEMS})")
    if c in CIRCLE_COMMANDS and not (math.isfinite(p1) and 0.0 < p1 <= 100_000.0):
        raise ItemError(M.MAV_MISSION_INVALID_PARAM1, f"fence item {s}: circle radius {p1} m")
    return ""


def vertex_count(p1: float) -> int:
    """A polygon vertex's param1 as its vertex count: rounded to the nearest integer, halves
    away from zero (C's roundf, as PX4 stores it; Python's round would take 2.5 to 2); -1 for a
    value that is not finite."""
    if not math.isfinite(p1):
        return -1
    return int(math.copysign(math.floor(abs(p1) + 0.5), p1))


def stored_fence_item(item: MissionItem) -> MissionItem:
    """The item as stored: a polygon vertex with its rounded vertex count (a download returns
    3.0 for an upload of 2.5 or 3.4)."""
    if item.command in POLYGON_COMMANDS:
        return dataclasses.replace(item, param1=float(vertex_count(item.param1)))
    return item


def shapes_from_items(items, origin) -> list[FenceShape]:
    """The shapes of a complete fence upload; a polygon whose run of items is not param1 long
    raises ItemError (MAV_MISSION_INVALID_PARAM1)."""
    shapes = []
    i = 0
    while i < len(items):
        item = items[i]
        if item.command in CIRCLE_COMMANDS:
            x, y, _ = origin.to_local(item.x * 1e-7, item.y * 1e-7, origin.alt_m)
            shapes.append(FenceShape(item.command, ((x, y),), float(item.param1)))
            i += 1
            continue
        n = int(item.param1)
        run = items[i:i + n]
        if len(run) < n or any(v.command != item.command or int(v.param1) != n for v in run):
            raise ItemError(M.MAV_MISSION_INVALID_PARAM1,
                            f"fence item {item.seq}: polygon of {n} vertices has {len(run)} items")
        pts = tuple(origin.to_local(v.x * 1e-7, v.y * 1e-7, origin.alt_m)[:2] for v in run)
        shapes.append(FenceShape(item.command, pts))
        i += n
    return shapes


class Geofence:
    """The stored fence, its limits and its breach state.

    Parameters
    ----------
    params : ParameterRegistry
    status : VehicleStatus

    Attributes
    ----------
    transfer : MissionTransfer
        The fence protocol (MAV_MISSION_TYPE_FENCE) and its accepted items.
    shapes : list of FenceShape
    breached : str
        Why the last check found the vehicle outside ("" inside).
    breaches : int
        New breaches so far.
    """

    def __init__(self, params, status):
        self.params = params
        self.status = status
        self.shapes: list[FenceShape] = []
        self.breached = ""
        self.breaches = 0
        self.cont_breached = ""
        """Why the last check found the vehicle within the contingency margin ("" not)."""
        self.cont_breaches = 0
        self._t_check: float | None = None
        self._pending: list[FenceShape] = []
        self.listeners = []
        """Called with the new shapes when a fence upload or clear is accepted."""
        self.transfer = MissionTransfer(lambda item, count: validate_fence_item(item), self._on_fence,
                                        lambda: -1, M.MAV_MISSION_TYPE_FENCE, self._validate_fence,
                                        normalize=stored_fence_item, max_items=MAX_FENCE_ITEMS)

    @property
    def action(self) -> int:
        return self.params.get_int(P.GF_ACTION)

    def _validate_fence(self, items) -> None:
        """The whole fence: shapes well formed, home (and, in the air, the vehicle) inside."""
        shapes = shapes_from_items(items, self.status.origin)
        hx, hy, _ = self.status.home
        if not all(s.allows(hx, hy) for s in shapes):
            raise ItemError(M.MAV_MISSION_ERROR, "Geofence invalid, doesn't contain Home position")
        x, y, _ = self.status.position
        if self.status.flying and self.action != 0 and not all(s.allows(x, y) for s in shapes):
            raise ItemError(M.MAV_MISSION_ERROR, "Geofence invalid, doesn't contain current vehicle position")
        self._pending = shapes

    def _on_fence(self, items) -> None:
        self.shapes = self._pending if items else []
        self._pending = []
        for listener in self.listeners:
            listener(self.shapes)

    def violation(self, p) -> str:
        """Why the point `p` (core frame [m]) is outside the fence ("" inside): GF_MAX_HOR_DIST,
        GF_MAX_VER_DIST from home, the shapes (PX4's order)."""
        x, y, z = p
        hx, hy, hz = self.status.home
        hor, ver = self.params[P.GF_MAX_HOR_DIST], self.params[P.GF_MAX_VER_DIST]
        if hor > 0.0 and math.hypot(x - hx, y - hy) >= hor:
            return DIST_TO_HOME
        if ver > 0.0 and z - hz >= ver:
            return MAX_ALTITUDE
        if not all(s.allows(x, y) for s in self.shapes):
            return FENCE
        return ""

    def contingency_violation(self, p) -> str:
        """Why the point `p` (core frame [m]) is within GF_CONT_H_MARGIN of the fence ("" not,
        or the margin 0): of GF_MAX_HOR_DIST, of a shape's edge or outside it."""
        margin = self.params[P.GF_CONT_H_MARGIN]
        if margin <= 0.0:
            return ""
        x, y, _ = p
        hx, hy, _ = self.status.home
        hor = self.params[P.GF_MAX_HOR_DIST]
        if hor > 0.0 and math.hypot(x - hx, y - hy) >= hor - margin:
            return CONT_DIST_TO_HOME
        if any(s.clearance(x, y) < margin for s in self.shapes):
            return CONT_FENCE
        return ""

    def allows(self, p) -> bool:
        """`p` (core frame [m]) is inside the fence and outside the contingency margin."""
        return not self.violation(p) and not self.contingency_violation(p)

    def path_violation(self, start, end, fence: bool = True, margin: bool = True) -> str:
        """Why the straight leg from `start` to `end` (core frame [m]) is refused ("" flown):
        `end` outside the fence (`fence`) or within the margin (`margin`), or a point of the
        leg so, as PX4's path checker. A start outside the fence is a recovery (only `end`
        counts); a start within the margin is checked against the fence alone, so a vehicle
        there may still leave."""
        def why(p, with_margin) -> str:
            return (fence and self.violation(p)) or (with_margin and self.contingency_violation(p)) or ""
        reason = why(end, margin)
        if reason or self.violation(start):
            return reason
        margin_too = margin and not self.contingency_violation(start)
        n = min(MAX_PATH_POINTS, max(2, math.ceil(math.dist(start[:2], end[:2]) / PATH_STEP_M) + 1))
        for i in range(1, n - 1):
            f = i / (n - 1)
            reason = why(tuple(a + f * (b - a) for a, b in zip(start, end)), margin_too)
            if reason:
                return reason
        return ""

    def check(self, t: float, position, stop_point) -> tuple[str, str]:
        """The breach check, every CHECK_INTERVAL_S [s]: the position (GF_PREDICT 0) or
        ``stop_point()`` (1) [m], where a brake would stop. Returns the reasons of a new breach
        of the fence and of a new contingency breach ("" none: clear, or breached since an
        earlier check)."""
        if self._t_check is not None and t - self._t_check < CHECK_INTERVAL_S - 1e-9:
            return "", ""
        self._t_check = t
        test = stop_point() if self.params.get_int(P.GF_PREDICT) else position
        reason, cont = self.violation(test), self.contingency_violation(test)
        new, new_cont = reason and not self.breached, cont and not self.cont_breached
        self.breached, self.cont_breached = reason, cont
        self.breaches += bool(new)
        self.cont_breaches += bool(new_cont)
        return (reason if new else ""), (cont if new_cont else "")

    def reset(self) -> None:
        """A new flight: no breach latched."""
        self.breached = ""
        self.cont_breached = ""
        self._t_check = None
