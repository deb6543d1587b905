"""Mission sequencing (pure): which mission item the navigator flies, and when it is reached.

Missions come from :class:`MissionTransfer` (upload is atomic) and are sequenced here, as
PX4's mission module does: DO items are applied on the way (DO_CHANGE_SPEED; DO_JUMP, which
jumps back its repeat count of times, then goes on; COMPONENT_ARM_DISARM, handed to the
commander as the command would be; DO_SET_ACTUATOR, to the actuator outputs), NAV items
are handed to the navigator as legs, each reported with MISSION_ITEM_REACHED once flown (and
held for its hold time; NAV_DELAY holds where the vehicle is for its delay), MISSION_CURRENT on every change of item.

Frames: the core's (x East, y North, z Up, origin on the ground at the boot home) [m].
"""
from __future__ import annotations

import math

from autopilot import frames
from autopilot import parameters as P
from autopilot.mavlink.dialect import QP_CMD_LEMNISCATE, Mode
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.mavlink.mission import (
    RELATIVE_ALT_FRAMES,
    MissionItem,
    MissionTransfer,
    actuator_values,
    validate_item,
)
from autopilot.vehicle.messages import mission_current_message

__all__ = ["MissionSequencer", "item_yaw", "MIN_ALTITUDE"]

MIN_ALTITUDE = 0.5
"""Lowest altitude [m] above the ground a waypoint is flown at (the take-off's floor)."""

_YAW_ITEMS = (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND)
"""Items whose param4 is a yaw (NAV_LOITER_TIME's is the exit's cross-track location)."""


def item_yaw(item: MissionItem) -> float:
    """The core heading [rad] of a NAV item's param4 (yaw [deg], NED: from North, clockwise);
    NaN when not given (not finite) or not a yaw."""
    y = item.param4
    ok = item.command in _YAW_ITEMS and math.isfinite(y)
    return frames.psi_from_yaw_ned(math.radians(y)) if ok else math.nan


class MissionSequencer:
    """The mission of one navigator: its items, the current one, its phase.

    Parameters
    ----------
    params : ParameterRegistry
    status : VehicleStatus
    navigator : Navigator
        Flies the items' legs.

    Attributes
    ----------
    mission : MissionTransfer
        The mission protocol and the accepted items.
    mission_seq : int
        The current mission item.
    mission_phase : str
        "idle", "climb" (a mission started on the ground), "leg", "hold" (after an item, for
        its hold time), "delay" (a NAV_DELAY) or "done".
    hold_until : float
        Simulation time [s] the "hold" phase ends.
    reached : list of int
        Every item reported with MISSION_ITEM_REACHED, in order.
    jumps : dict
        DO_JUMP item -> jumps made (reset by an upload and by a restart of a finished mission).
    arm_disarm : callable or None
        ``arm_disarm(t, arm, force) -> (MAV_RESULT, reason)``: the commander's answer to a
        COMPONENT_ARM_DISARM item (set by the vehicle).
    set_actuators : callable or None
        ``set_actuators(values) -> reason``: a DO_SET_ACTUATOR item's param1..param7 (params 5
        and 6 from x / y, scaled by 1e-7; NaN unchanged) to the actuator outputs (set by the vehicle).
    """

    def __init__(self, params, status, navigator):
        self.params = params
        self.status = status
        self.nav = navigator
        self.mission = MissionTransfer(self._validate_item, self._on_new_mission, lambda: self.mission_seq)
        self.mission_seq = 0
        self.mission_phase = "idle"
        self.hold_until = 0.0
        self.reached: list[int] = []
        self.jumps: dict[int, int] = {}
        self.arm_disarm = None
        self.set_actuators = None
        self.infeasible = ""
        """Why the stored mission fails the geofence feasibility check ("" feasible)."""

    def mission_current(self):
        """MISSION_CURRENT now."""
        st = self.status
        return mission_current_message(len(self.mission.items), self.mission_phase, self.mission_seq,
                                       st.mode, st.armed)

    def _validate_item(self, item: MissionItem, count: int | None = None) -> str:
        return validate_item(item, self.status.origin, self.status.home_alt_amsl, self.params[P.MIS_DIST_MAX],
                             self.params[P.QP_ALT_MAX], count)

    def _geofence_feasibility(self, items) -> str:
        """PX4's feasibility check against the geofence: every position of the mission inside
        the fence and outside the contingency margin, and every leg between them too (a leg
        across an exclusion area fails although both its ends are allowed). "" feasible."""
        fence, st = self.nav.geofence, self.status
        previous = None
        for item in items:
            if not (item.has_position or item.frame == M.MAV_FRAME_LOCAL_NED):
                continue
            p = item.position(st.origin, st.home_alt_amsl)
            if fence.violation(p) or fence.contingency_violation(p):
                return f"Geofence violation for waypoint {item.seq + 1}"
            if previous is not None and fence.path_violation(previous, p):
                return f"Geofence violation on the way to waypoint {item.seq + 1}"
            previous = p
        return ""

    def _on_new_mission(self, items) -> None:
        """A complete upload replaced the mission (atomic swap): the current item is the first
        again (PX4 resets it on upload), so starting the new mission flies it from item 0."""
        n = len(items)
        st = self.status
        # Accepted, as PX4's upload is; an infeasible mission is not flown (no arming in
        # Mission mode, no switch to it in the air). A mission being flown keeps its verdict.
        self.infeasible = self._geofence_feasibility(items)
        if self.infeasible:
            st.text(M.MAV_SEVERITY_CRITICAL, self.infeasible)
        self.mission_seq = 0
        self.mission_phase = "idle"
        self.jumps = {}
        if self.nav.leg is not None and self.nav.leg.through:
            self.nav.leg.through = False   # the old mission's chain goes on to none of the new items
        st.send(self.mission_current())
        if st.mode == Mode.MISSION and st.flying and st.t_last_poll is not None:
            if n and not self.infeasible:
                self.start_item(st.t_last_poll)
            else:
                self.nav.hold(st.t_last_poll)

    def start_mission(self, t: float) -> None:
        """Fly the mission from the current item (from the first once it was finished)."""
        if self.mission_phase == "done":
            self.mission_seq = 0
            self.jumps = {}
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
        x, y, _ = self.nav.here(t)
        alt = item.z + st.home_alt_amsl if item.frame in RELATIVE_ALT_FRAMES else item.z
        return x, y, alt - st.origin.alt_m

    def _target(self, item: MissionItem, t: float) -> tuple[float, float, float]:
        """Where a waypoint-like item is flown: its position, no lower than MIN_ALTITUDE above
        the ground (a waypoint below home was accepted with a warning, as PX4 does)."""
        x, y, z = self._item_position(item, t)
        return x, y, max(z, MIN_ALTITUDE)

    def _apply_do_items(self, t: float) -> bool:
        """Apply the DO items at the current one, up to the next NAV item; False if DO_JUMPs
        loop without one (the mission cannot go on)."""
        items = self.mission.items
        budget = 2 * len(items) + 2   # a jump loop with no NAV item in it would never end
        while self.mission_seq < len(items) and budget > 0:
            item = items[self.mission_seq]
            c = item.command
            if c == M.MAV_CMD_DO_CHANGE_SPEED:
                self.nav.change_speed(int(item.param1), item.param2)
            elif c == M.MAV_CMD_COMPONENT_ARM_DISARM and self.arm_disarm is not None:
                result, why = self.arm_disarm(t, item.param1 == 1.0, item.param2 == 21196.0)
                if why:
                    self.status.text(M.MAV_SEVERITY_WARNING, f"Mission item {self.mission_seq}: {why}")
            elif c == M.MAV_CMD_DO_SET_ACTUATOR and self.set_actuators is not None:
                why = self.set_actuators(actuator_values(item))
                if why:
                    self.status.text(M.MAV_SEVERITY_WARNING, f"Mission item {self.mission_seq}: {why}")
            elif c == M.MAV_CMD_DO_JUMP:
                done = self.jumps.get(self.mission_seq, 0)
                if done < int(item.param2):
                    self.jumps[self.mission_seq] = done + 1
                    self.mission_seq = int(item.param1)
                    self.status.send(self.mission_current())
                    budget -= 1
                    continue
            else:
                return True
            self._advance(t, report=False)
            budget -= 1
        return budget > 0

    def start_item(self, t: float) -> None:
        """Begin the current item (skipping DO items, applying them on the way)."""
        nav = self.nav
        items = self.mission.items
        if not self._apply_do_items(t):
            self.status.text(M.MAV_SEVERITY_CRITICAL, "Mission: DO_JUMP loop without a navigation item")
            self.mission_seq = min(self.mission_seq, len(items) - 1)
            self.mission_phase = "done"
            if self.status.flying:
                nav.hold(t)
            return
        if self.mission_seq >= len(items):
            self._mission_done(t)
            return
        item = items[self.mission_seq]
        self.mission_phase = "leg"
        nav.rtl_pending_land = False
        c = item.command
        if c == M.MAV_CMD_NAV_TAKEOFF:
            target = self._item_position(item, t)
            xy = target[:2] if item.has_position else None
            if not nav.takeoff(t, max(target[2], 0.5), xy, item_yaw(item)):
                self.mission_phase = "idle"
            return
        if not self.status.flying:
            # A mission started on the ground climbs first, as PX4 does.
            here = c in (M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_DELAY, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, QP_CMD_LEMNISCATE)
            alt = max(self._target(item, t)[2] if not here else 0.0,
                      self.status.home[2] + self.params[P.MIS_TAKEOFF_ALT])
            self.mission_phase = "climb" if nav.takeoff(t, alt) else "idle"
            return
        yaw = item_yaw(item)
        if c == M.MAV_CMD_NAV_WAYPOINT and nav.next_in_chain(self._item_position(item, t), t,
                                                             yaw if math.isfinite(yaw) else None):
            return   # flown through from the previous waypoint: the chain goes on (a yaw ends it)
        chain = self._chain(t) if c == M.MAV_CMD_NAV_WAYPOINT else []
        if len(chain) > 1:
            nav.fly_chain([p for p, _ in chain], [r for _, r in chain], t)
            return
        if c in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME):
            acc = item.param2 if (c == M.MAV_CMD_NAV_WAYPOINT and math.isfinite(item.param2)
                                  and item.param2 > 0) else None
            yaw = item_yaw(item)
            nav.fly_through([self._target(item, t)], t, "goto", acceptance=acc,
                            yaw=yaw if math.isfinite(yaw) else None)
        elif c == M.MAV_CMD_NAV_LAND:
            yaw = item_yaw(item)
            nav.land(t, self._item_position(item, t)[:2], yaw if math.isfinite(yaw) else None)
        elif c == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            nav.rtl(t)
        elif c == QP_CMD_LEMNISCATE:
            nav.fly_lemniscate(t, item.param1, item.param2, item.param3, item.param4)
        elif c == M.MAV_CMD_NAV_DELAY:
            nav.hold(t)
            self.mission_phase = "delay"
            self.hold_until = t + item.param1

    def _flies_through(self, item: MissionItem) -> bool:
        """A waypoint the vehicle flies through (PX4: hold time 0 and no yaw to wait for)."""
        hold = item.param1 if math.isfinite(item.param1) else 0.0
        return item.command == M.MAV_CMD_NAV_WAYPOINT and hold <= 0.0 and not math.isfinite(item_yaw(item))

    def _chain(self, t: float) -> list:
        """(position [m], acceptance radius [m]) of the current waypoint and of the waypoints
        after it that a fly-through chain reaches: each next item a waypoint with a position,
        until the first that stops (hold time, yaw, or no waypoint after it). Empty with the
        paper's tuning (QP_TUNING 0: the paper's legs, at rest at each waypoint)."""
        if self.params.get_int(P.QP_TUNING) == 0:
            return []
        items = self.mission.items
        chain = []
        j = self.mission_seq
        while j < len(items):
            item = items[j]
            if item.command != M.MAV_CMD_NAV_WAYPOINT or (chain and not item.has_position):
                break
            ok = math.isfinite(item.param2) and item.param2 > 0
            chain.append((self._item_position(item, t), item.param2 if ok else self.params[P.NAV_ACC_RAD]))
            if not self._flies_through(item):
                break
            j += 1
        return chain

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
        if st.flying and (self.nav.leg is None or self.nav.leg.kind != "land"):
            self.nav.hold(t)
            if st.mode == Mode.MISSION:
                st.mode = Mode.LOITER   # PX4's commander holds after a finished mission (PR 20564)

    def mission_update(self, t: float) -> None:
        """One navigation step of a mission in flight at simulation time t [s]."""
        phase = self.mission_phase
        if phase == "climb":
            if self.nav.arrived(t):
                self.status.landed_state = M.MAV_LANDED_STATE_IN_AIR
                self.start_item(t)
        elif phase == "leg":
            self._leg_update(t)
        elif phase == "hold" and t >= self.hold_until:
            self.start_item(t)
        elif phase == "delay" and t >= self.hold_until:
            self._advance(t)
            self.start_item(t)

    def _leg_update(self, t: float) -> None:
        item = self.mission.items[self.mission_seq]
        c = item.command
        if c in (M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_RETURN_TO_LAUNCH):
            self.nav.rtl_update(t)
            return  # reached when the land detector fires (`on_landed`)
        if self.nav.pass_missed(t):
            # Not passed within its radius: flown back to, as PX4 keeps a waypoint until reached.
            leg = self.nav.leg
            self.nav.fly_through([self._item_position(item, t)], t, "goto", acceptance=leg.radii[leg.index])
            return
        if self.nav.arrived(t) and self._heading_done(item):
            if c == M.MAV_CMD_NAV_TAKEOFF:
                self.status.landed_state = M.MAV_LANDED_STATE_IN_AIR
            hold = item.param1 if c in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME) else 0.0
            self._advance(t)
            self.mission_phase = "hold"
            self.hold_until = t + hold

    def _heading_done(self, item: MissionItem) -> bool:
        """An item with a yaw is reached once the heading reference has turned to it (as PX4
        waits for the yaw at a waypoint); the vehicle follows it within a few degrees."""
        fc = self.nav.controller.fc
        if not math.isfinite(item_yaw(item)) or fc is None or fc.heading_target is None:
            return True
        return abs(fc.heading - fc.heading_target) < 1e-3

    def on_landed(self, t: float) -> None:
        """The land detector fired: a mission's landing item is reached and the mission
        finished."""
        if self.status.mode == Mode.MISSION and self.mission_phase == "leg":
            self._advance(t)
            self._apply_do_items(t)   # e.g. a COMPONENT_ARM_DISARM after the landing
            self._mission_done(t)
