"""The navigator: where the position reference goes (pure).

Legs (go to, take off, land, return to launch, hold) are flown as the core's Bernstein
segments (15)-(18) from the current reference, with durations that respect the speed limits
(MPC_XY_CRUISE, MPC_Z_V_AUTO_UP / _DN, MPC_TKO_SPEED, MPC_LAND_SPEED, DO_CHANGE_SPEED); the
lemniscate (19) is a mission pattern. Missions come from :class:`MissionTransfer` (upload is
atomic) and are sequenced here: DO items applied on the way, NAV items flown, each reported
with MISSION_ITEM_REACHED.

Frames: the core's (x East, y North, z Up, origin on the ground at the boot home) [m].
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.mavlink.dialect import QP_CMD_LEMNISCATE, Mode
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.mavlink.mission import RELATIVE_ALT_FRAMES, MissionItem, MissionTransfer, validate_item
from autopilot.messages import mission_current_message
from autopilot.trajectories import BernsteinSegment, Trajectory, midpoint_speed_factor

__all__ = ["Navigator", "Leg", "position_error", "SPEED_FACTOR", "LAND_TARGET_BELOW", "TAKEOFF_DONE_TOL"]

SPEED_FACTOR = midpoint_speed_factor()
"""Peak speed of a 5/5 degree-9 Bernstein segment is SPEED_FACTOR * distance / duration."""
LAND_TARGET_BELOW = 0.3
"""The landing reference ends this far below the ground [m], so the vehicle settles with
thrust below hover and the land detector sees it."""
TAKEOFF_DONE_TOL = 0.3
"""Height error at which a take-off counts as done [m]."""


@dataclass
class Leg:
    """What the navigator is doing: a trajectory towards `target` (core frame [m]) ending at
    `t_end` (simulation time [s]); arrived within `acceptance` [m] of the target."""

    target: tuple
    t_end: float
    kind: str = "goto"   # goto | takeoff | land | hold | lemniscate | rtl | offboard | velocity
    acceptance: float = 1.0


def position_error(p, params) -> str:
    """Why the vehicle may not go to `p` (core frame [m]): geofence MIS_DIST_MAX from the
    origin, altitude in [-0.5, QP_ALT_MAX]; empty if it may."""
    if not all(math.isfinite(c) for c in p):
        return "position not finite"
    if math.hypot(p[0], p[1]) > params["MIS_DIST_MAX"]:
        return "too far from home"
    if not (-0.5 <= p[2] <= params["QP_ALT_MAX"]):
        return "altitude out of range"
    return ""


class Navigator:
    """Legs and missions for one flight controller.

    Parameters
    ----------
    params : ParameterRegistry
    status : VehicleStatus
    controller : ControllerAssembly
        Its flight controller receives every trajectory and hold point.
    land_detector : LandDetector
        Reset when the vehicle leaves the ground.

    Attributes
    ----------
    leg : Leg or None
        The leg being flown (None on the ground).
    hold_point : tuple of 3 float
        Where the reference stays once the trajectory has ended [m].
    speed_xy, speed_up, speed_dn : float or None
        DO_CHANGE_SPEED overrides of the cruise, climb and descent speeds [m/s].
    rtl_pending_land : bool
        An RTL (command or mission item) is flying home and lands on arrival.
    mission : MissionTransfer
        The mission protocol and the accepted items.
    mission_seq : int
        The current mission item.
    mission_phase : str
        "idle", "climb" (a mission started on the ground), "leg", "hold" (after an item, for
        its hold time) or "done".
    reached : list of int
        Every item reported with MISSION_ITEM_REACHED, in order.
    """

    def __init__(self, params, status, controller, land_detector):
        self.params = params
        self.status = status
        self.controller = controller
        self.land_detector = land_detector
        self.traj: Trajectory | None = None
        self.hold_point = (0.0, 0.0, 0.0)
        self.leg: Leg | None = None
        self.speed_xy = None
        self.speed_up = None
        self.speed_dn = None
        self.rtl_pending_land = False
        self.mission = MissionTransfer(self._validate_item, self._on_new_mission, lambda: self.mission_seq)
        self.mission_seq = 0
        self.mission_phase = "idle"
        self.hold_until = 0.0
        self.reached: list[int] = []

    # -- reference and legs ---------------------------------------------------------------------
    def ref(self, t: float) -> tuple[float, float, float]:
        """Position reference at simulation time t [s] (core frame [m])."""
        if self.traj is not None and t < self.traj.t_end:
            p = self.traj.sample(t)[0]
            return float(p[0]), float(p[1]), float(p[2])
        return self.hold_point

    def here(self, t: float) -> tuple[float, float, float]:
        """The reference in the air, the measured position on the ground [m]."""
        return self.ref(t) if self.status.flying else self.status.position

    def speeds(self) -> tuple[float, float, float]:
        """(cruise, climb, descent) speed limits now [m/s]."""
        p = self.params
        return (self.speed_xy or p["MPC_XY_CRUISE"], self.speed_up or p["MPC_Z_V_AUTO_UP"],
                self.speed_dn or p["MPC_Z_V_AUTO_DN"])

    def _duration(self, a, b, speeds) -> float:
        """Segment duration [s] so the peak speed SPEED_FACTOR * L / T respects the limits."""
        v_xy, v_up, v_dn = speeds
        L_xy = math.hypot(b[0] - a[0], b[1] - a[1])
        dz = b[2] - a[2]
        v_z = v_up if dz > 0 else v_dn
        return max(self.params["QP_SEG_T_MIN"], SPEED_FACTOR * L_xy / v_xy, SPEED_FACTOR * abs(dz) / v_z)

    def fly_through(self, points, t: float, kind: str = "goto", acceptance: float | None = None,
                    speeds=None, last_speeds=None) -> None:
        """Bernstein segments (15)-(18) from the current reference through `points` [m].

        `speeds` (xy, up, down) [m/s] limit every segment, `last_speeds` the last one;
        `acceptance` [m] defaults to NAV_ACC_RAD.
        """
        speeds = speeds or self.speeds()
        start = self.ref(t)
        traj = Trajectory()
        t0, a = t, start
        for i, b in enumerate(points):
            b = tuple(float(c) for c in b)
            use = last_speeds if (last_speeds is not None and i == len(points) - 1) else speeds
            T = self._duration(a, b, use)
            traj.append(BernsteinSegment.point_to_point(t0, t0 + T, a, b))
            t0, a = t0 + T, b
        self.traj = traj
        self.hold_point = a
        self.controller.fc.set_trajectory(traj, t)
        self.leg = Leg(a, traj.t_end, kind, self.params["NAV_ACC_RAD"] if acceptance is None else acceptance)

    def hold(self, t: float, point=None) -> None:
        """Hold `point` [m] (default: where the reference is now)."""
        p = self.ref(t) if point is None else tuple(float(c) for c in point)
        self.traj = None
        self.hold_point = p
        if self.controller.fc is not None:
            self.controller.fc.hold(p)
        self.leg = Leg(p, t, "hold")

    def move_hold(self, point) -> None:
        """Move the hold point of the current leg to `point` [m] (velocity targets)."""
        self.hold_point = point
        self.controller.fc.hold(point)
        self.leg.target = point

    def clear(self) -> None:
        """On the ground: no leg, no trajectory."""
        self.leg = None
        self.traj = None

    def arrived(self, t: float) -> bool:
        """The leg's trajectory has ended and the vehicle is within its acceptance radius
        (horizontally; vertically within max(radius, 0.3 m))."""
        leg = self.leg
        if leg is None or t < leg.t_end:
            return False
        x, y, z = self.status.position
        tx, ty, tz = leg.target
        r = leg.acceptance
        return math.hypot(x - tx, y - ty) <= r and abs(z - tz) <= max(r, 0.3)

    def start_flying(self, t: float) -> bool:
        """Leave the ground: controller (re)built and reset, reference at the measured position.

        False (and the reason in STATUSTEXT) if the controller cannot be built.
        """
        controller = self.controller
        if not controller.try_build():
            self.status.text(M.MAV_SEVERITY_CRITICAL, controller.error)
            return False
        controller.fc.reset()
        x, y, z = self.status.position
        self.hold_point = (x, y, max(z, 0.0))
        self.traj = None
        controller.fc.hold(self.hold_point)
        self.status.flying = True
        self.land_detector.liftoff()
        self.status.landed_state = M.MAV_LANDED_STATE_TAKEOFF
        return True

    def takeoff(self, t: float, altitude: float, xy=None) -> bool:
        """Climb to `altitude` [m above the ground] (at `xy` or here) at MPC_TKO_SPEED."""
        if not self.status.flying and not self.start_flying(t):
            return False
        x, y, _ = self.ref(t)
        if xy is not None:
            x, y = xy
        speeds = (self.speeds()[0], self.params["MPC_TKO_SPEED"], self.speeds()[2])
        self.fly_through([(x, y, altitude)], t, "takeoff", acceptance=TAKEOFF_DONE_TOL, speeds=speeds)
        return True

    def land(self, t: float, xy=None) -> None:
        """Descend (after flying to `xy` at the current height) to below the ground."""
        x, y, z = self.ref(t)
        points = []
        if xy is not None and math.hypot(xy[0] - x, xy[1] - y) > 0.1:
            x, y = xy
            points.append((x, y, z))
        if z > 1.5:
            points.append((x, y, 1.0))
        # The last metre (to below the ground) at the landing speed.
        points.append((x, y, -LAND_TARGET_BELOW))
        sp = self.speeds()
        self.fly_through(points, t, "land", last_speeds=(sp[0], sp[1], self.params["MPC_LAND_SPEED"]))
        self.status.landed_state = M.MAV_LANDED_STATE_LANDING

    def rtl(self, t: float) -> None:
        """Climb to RTL_RETURN_ALT above home if lower, fly home, then land (`rtl_update`)."""
        x, y, z = self.ref(t)
        hx, hy, hz = self.status.home
        alt = max(z, hz + self.params["RTL_RETURN_ALT"])
        points = []
        if alt > z + 0.1:
            points.append((x, y, alt))
        if math.hypot(hx - x, hy - y) > 0.1:
            points.append((hx, hy, alt))
        if points:
            self.fly_through(points, t, "rtl")
            self.rtl_pending_land = True
        else:
            self.land(t)

    def rtl_update(self, t: float) -> None:
        """Land once an RTL has arrived home."""
        if self.rtl_pending_land and self.arrived(t):
            self.rtl_pending_land = False
            self.land(t)

    def change_speed(self, speed_type: int, speed: float) -> None:
        """DO_CHANGE_SPEED: type 0/1 cruise, 2 climb, 3 descent [m/s]; -1 keeps the speed."""
        if speed == -1 or not math.isfinite(speed):
            return
        if speed_type in (0, 1):
            self.speed_xy = speed
        elif speed_type == 2:
            self.speed_up = speed
        elif speed_type == 3:
            self.speed_dn = speed

    # -- missions ---------------------------------------------------------------------------------
    def mission_current(self):
        """MISSION_CURRENT now."""
        st = self.status
        return mission_current_message(len(self.mission.items), self.mission_phase, self.mission_seq,
                                       st.mode, st.armed)

    def _validate_item(self, item: MissionItem) -> None:
        validate_item(item, self.status.origin, self.status.home_alt_amsl, self.params["MIS_DIST_MAX"],
                      self.params["QP_ALT_MAX"])

    def _on_new_mission(self, items) -> None:
        """A complete upload replaced the mission (atomic swap)."""
        n = len(items)
        st = self.status
        self.mission_seq = min(self.mission_seq, max(n - 1, 0)) if n else 0
        self.mission_phase = "idle"
        st.send(self.mission_current())
        if st.mode == Mode.MISSION and st.flying and st.t_last_poll is not None:
            if n:
                self.start_item(st.t_last_poll)
            else:
                self.hold(st.t_last_poll)

    def start_mission(self, t: float) -> None:
        """Fly the mission from the current item (from the first once it was finished)."""
        if self.mission_phase == "done":
            self.mission_seq = 0
        self.start_item(t)

    def set_current(self, seq: int, t: float) -> bool:
        """MISSION_SET_CURRENT: continue at item `seq`; False if there is no such item."""
        if not 0 <= seq < len(self.mission.items):
            return False
        self.mission_seq = seq
        if self.mission_phase == "done":
            self.mission_phase = "idle"
        if self.status.mode == Mode.MISSION and self.status.armed:
            self.start_item(t)
        return True

    def _item_position(self, item: MissionItem, t: float) -> tuple[float, float, float]:
        """The item's target [m]; an item without a position means "here" at its altitude."""
        st = self.status
        if item.has_position or item.frame == M.MAV_FRAME_LOCAL_NED:
            return item.position(st.origin, st.home_alt_amsl)
        x, y, _ = self.here(t)
        alt = item.z + st.home_alt_amsl if item.frame in RELATIVE_ALT_FRAMES else item.z
        return x, y, alt - st.origin.alt_m

    def start_item(self, t: float) -> None:
        """Begin the current item (skipping DO items, applying them on the way)."""
        items = self.mission.items
        while self.mission_seq < len(items):
            item = items[self.mission_seq]
            if item.command == M.MAV_CMD_DO_CHANGE_SPEED:
                self.change_speed(int(item.param1), item.param2)
                self._advance(t, report=False)
                continue
            break
        if self.mission_seq >= len(items):
            self._mission_done(t)
            return
        item = items[self.mission_seq]
        self.mission_phase = "leg"
        self.rtl_pending_land = False
        c = item.command
        if c == M.MAV_CMD_NAV_TAKEOFF:
            target = self._item_position(item, t)
            xy = target[:2] if item.has_position else None
            if not self.takeoff(t, max(target[2], 0.5), xy):
                self.mission_phase = "idle"
            return
        if not self.status.flying:
            # A mission started on the ground climbs first, as PX4 does.
            alt = max(self._item_position(item, t)[2] if c != M.MAV_CMD_NAV_LAND else 0.0,
                      self.status.home[2] + self.params["MIS_TAKEOFF_ALT"])
            self.mission_phase = "climb" if self.takeoff(t, alt) else "idle"
            return
        if c in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME):
            acc = item.param2 if (c == M.MAV_CMD_NAV_WAYPOINT and math.isfinite(item.param2)
                                  and item.param2 > 0) else None
            self.fly_through([self._item_position(item, t)], t, "goto", acceptance=acc)
        elif c == M.MAV_CMD_NAV_LAND:
            self.land(t, self._item_position(item, t)[:2])
        elif c == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.rtl(t)
        elif c == QP_CMD_LEMNISCATE:
            self._fly_lemniscate(item, t)

    def _fly_lemniscate(self, item: MissionItem, t: float) -> None:
        """The lemniscate (19) from the current reference (QP_CMD_LEMNISCATE's parameters)."""
        start = self.ref(t)
        # A 1 ms standing segment anchors the pattern's start time and point.
        self.traj = Trajectory([BernsteinSegment.point_to_point(t, t + 1e-3, start, start)])
        self.traj.append_lemniscate(item.param1, periods=item.param2,
                                    rate=item.param3 if item.param3 else 1.0, ramp=item.param4)
        self.hold_point = tuple(float(c) for c in self.traj.end_point)
        self.controller.fc.set_trajectory(self.traj, t)
        self.leg = Leg(self.hold_point, self.traj.t_end, "lemniscate", self.params["NAV_ACC_RAD"])

    def _advance(self, t: float, report: bool = True) -> None:
        """On to the next item (MISSION_ITEM_REACHED for this one if `report`)."""
        st = self.status
        if report:
            seq = self.mission_seq
            self.reached.append(seq)
            st.send(M.MAVLink_mission_item_reached_message(seq))
        self.mission_seq += 1
        if self.mission_seq < len(self.mission.items):
            st.send(self.mission_current())

    def _mission_done(self, t: float) -> None:
        st = self.status
        self.mission_phase = "done"
        self.mission_seq = max(len(self.mission.items) - 1, 0)
        st.send(self.mission_current())
        st.text(M.MAV_SEVERITY_INFO, "Mission finished")
        if st.flying and (self.leg is None or self.leg.kind != "land"):
            self.hold(t)

    def mission_update(self, t: float) -> None:
        """One navigation step of a mission in flight at simulation time t [s]."""
        phase = self.mission_phase
        if phase == "climb":
            if self.arrived(t):
                self.status.landed_state = M.MAV_LANDED_STATE_IN_AIR
                self.start_item(t)
        elif phase == "leg":
            self._leg_update(t)
        elif phase == "hold" and t >= self.hold_until:
            self.start_item(t)

    def _leg_update(self, t: float) -> None:
        item = self.mission.items[self.mission_seq]
        c = item.command
        if c in (M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_RETURN_TO_LAUNCH):
            self.rtl_update(t)
            return  # reached when the land detector fires (`on_landed`)
        if self.arrived(t):
            if c == M.MAV_CMD_NAV_TAKEOFF:
                self.status.landed_state = M.MAV_LANDED_STATE_IN_AIR
            hold = item.param1 if c in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME) else 0.0
            self._advance(t)
            self.mission_phase = "hold"
            self.hold_until = t + hold

    def on_landed(self, t: float) -> None:
        """The land detector fired: no leg; a mission's landing item is reached and the mission
        finished."""
        self.clear()
        if self.status.mode == Mode.MISSION and self.mission_phase == "leg":
            self._advance(t)
            self._mission_done(t)
