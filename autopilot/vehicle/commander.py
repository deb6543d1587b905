"""The commander: arming with pre-arm checks, flight modes, failsafes (pure).

A state machine driven by simulation time, like PX4's commander: it decides whether the
vehicle may arm, which mode it is in and what a failsafe does; the navigator and the offboard
part decide where the reference goes. The failsafes themselves (GCS, offboard, manual-control
and sensor loss, the attitude failure) are :class:`~autopilot.vehicle.failsafes.Failsafes`, the
MANUAL_CONTROL sticks :class:`~autopilot.vehicle.manual_control.ManualControl`, the land
detection in every mode :class:`~autopilot.vehicle.landing.Landing`; all are the commander's
parts.
"""
from __future__ import annotations

import math

from autopilot import parameters as P
from autopilot.mavlink.dialect import (
    PX4_MAIN_ACRO,
    PX4_MAIN_MANUAL,
    Mode,
    mode_from_custom,
    statustext,
)
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.mavlink.event_catalog import ARMING_REASONS
from autopilot.vehicle.authority_monitor import AuthorityMonitor
from autopilot.vehicle.failsafes import Failsafes
from autopilot.vehicle.follow_target import FollowTarget
from autopilot.vehicle.geofence import (
    CHECK_INTERVAL_S,
    CONT_DIST_TO_HOME,
    CONT_FENCE,
    DIST_TO_HOME,
    FENCE,
    MAX_ALTITUDE,
)
from autopilot.vehicle.land_detector import GROUND_HEIGHT
from autopilot.vehicle.landing import Landing
from autopilot.vehicle.manual_control import ManualControl
from autopilot.vehicle.messages import heartbeat_message, home_position_message
from autopilot.vehicle.stabilized import Stabilized
from autopilot.vehicle.stick_override import StickOverride

__all__ = ["Commander"]

# A breach's reason -> its geofence_violation_reason_t entry (the event's argument).
FENCE_REASONS = {DIST_TO_HOME: "dist_to_home_exceeded", MAX_ALTITUDE: "max_altitude_exceeded", FENCE: "fence_violation",
                 CONT_DIST_TO_HOME: "cont_dist_to_home", CONT_FENCE: "cont_fence"}
# GF_ACTION / GF_CONT_ACTION -> the failsafe_action_t entry the failsafe event names.
_FENCE_ACTIONS = {1: "warn", 2: "hold", 3: "rtl", 4: "terminate", 5: "land"}

PX4_ATTITUDE_MAIN_MODES = (PX4_MAIN_MANUAL, PX4_MAIN_ACRO)
"""PX4 main modes that fly rates (or the actuators) from the sticks: MANUAL, ACRO (refused)."""
BLIND_DESCENT_ACC = 0.3
"""Downward acceleration of a blind descent [m/s^2]: thrust m (g - this), level (PX4's
generateFailsafeSetpoint, acceleration 0.3 without a vertical velocity)."""
ATTITUDE_MODES_REFUSED = "MANUAL/ACRO unsupported: the cascade has no rate loop; use STABILIZED or POSCTL"


class Commander:
    """Arming, modes and failsafes of one vehicle.

    Parameters
    ----------
    params : ParameterRegistry
    status : VehicleStatus
        Its armed, mode, landed_state and flying fields are the commander's to write.
    controller : ControllerAssembly
    navigator : Navigator
    offboard : Offboard
    failures : FailureInjector
        Motor failures make the system status an emergency.
    land_detector : LandDetector
    quad : QuadrotorParams
        Mass and gravity, for the land detector's thrust threshold.

    Attributes
    ----------
    manual : ManualControl
        MANUAL_CONTROL's sticks, flown in POSCTL / ALTCTL (and adjusting AUTO.FOLLOW_TARGET).
    stabilized : Stabilized
        The sticks as attitude and thrust in STABILIZED, and PX4's manual-takeover check.
    follow : FollowTarget
        AUTO.FOLLOW_TARGET (`autopilot.vehicle.follow_target`).
    override : StickOverride
        Sticks moved in an auto mode or offboard take over (COM_RC_OVERRIDE,
        `autopilot.vehicle.stick_override`).
    failsafes : Failsafes
        The failsafe conditions (GCS, offboard, manual control, sensors, attitude) and their
        actions; `gcs_link`, `gcs_lost`, `offboard_lost`, `sensor_lost`, `manual_lost`,
        `failsafe_events`, `failure_detector` and `terminated` are read through to it.
    pending_takeoff_alt : float or None
        Altitude [m] a NAV_TAKEOFF command asked for before arming (TAKEOFF mode).
    """

    def __init__(self, params, status, controller, navigator, offboard, failures, land_detector, quad):
        self.params = params
        self.status = status
        self.estimator_checks = lambda t: []
        """``checks(t) -> [reason]``: why the navigation estimate forbids arming at time t [s]
        (`Navigation.prearm_failures`, set by the vehicle)."""
        self.on_armed = lambda: None
        """``() -> None``: called once armed, after "Armed" (the attitude source's note, set by
        the vehicle)."""
        self.flies_on_estimate = lambda: False
        """``() -> bool``: the samples carry the EKF's estimate (`Navigation.flies_on_ekf`, set
        by the vehicle)."""
        self.controller = controller
        self.navigator = navigator
        self.offboard = offboard
        self.failures = failures
        self.land_detector = land_detector
        self.quad = quad
        self.pending_takeoff_alt: float | None = None
        self._t_armed = 0.0
        navigator.missions.arm_disarm = self._mission_arm_disarm
        self.manual = ManualControl(params, status, controller, navigator)
        self.stabilized = Stabilized(params, status, navigator, self.manual)
        self.follow = FollowTarget(params, status, navigator, self.manual)
        """AUTO.FOLLOW_TARGET: the FOLLOW_TARGET fixes and the vehicle following them."""
        self.failsafes = Failsafes(params, status, navigator, offboard, self.manual, land_detector,
                                   self.enter, self.heartbeat, self.set_mode)
        self.override = StickOverride(params, status, self.manual, self.failsafes, self.set_mode)
        self.landing = Landing(status, controller, navigator, land_detector, self.manual, quad,
                               lambda: self.flies_on_estimate())
        """Land detection in every mode, the landed state, a crash (`autopilot.vehicle.landing`)."""
        self.authority = AuthorityMonitor(params, quad)
        """Whether the rotors realise the command (`autopilot.vehicle.authority_monitor`, issue 22)."""
        self.shell_alert = False
        self.logging_healthy: bool | None = None
        """The flight log's state, set by the shell's logger (None: no logger): SYS_STATUS's
        logging bit (present with a logger, unhealthy while the log cannot be written)."""
        """Set by the process shell while it reports a control failure of its own (the plant
        cut the thrust after an autopilot stall, a non-finite controller output): system_status
        CRITICAL and SYS_STATUS's control bits unhealthy."""

    def check_authority(self, t: float) -> None:
        """A fault beyond the rotors: reported once the command was short for QP_SAT_TTRI with
        its fault part beyond half the reserve (a manoeuvre's saturation is counted only)."""
        fc = self.controller.fc
        if fc is None:
            return
        st = self.status
        # Not on ground contact: the ground carries the vehicle, and the loops idle at the
        # thrust floor, where a rotor at 0 rad/s is no lost authority. Nor below the land
        # detector's GROUND_HEIGHT: from touchdown until its hysteresis says ground contact
        # (0.1-0.3 s) the inner loop pushes against a ground that holds the attitude, at
        # touchdown thrust (the square scenario: roll 1.8 N m short 0.26 s after touchdown).
        near_ground = st.position[2] < GROUND_HEIGHT
        # The fault estimate d^ (z^ 7-9, N m) the inner loop compensates: a saturation is a fault
        # beyond the rotors only if the fault part of the command is (authority_monitor).
        self.authority.update(t, fc.command, self.controller.rotor_limit,
                              st.armed and st.flying and not self.terminated and not fc.ground_contact
                              and not near_ground, st.text, lambda: fc.inner.estimate[6:9])

    # -- the failsafes' state, read through (the vehicle, the shells and tests read it here) ----
    gcs_link = property(lambda self: self.failsafes.gcs_link)
    gcs_lost = property(lambda self: self.failsafes.gcs_lost)
    offboard_lost = property(lambda self: self.failsafes.offboard_lost)
    failsafe_events = property(lambda self: self.failsafes.failsafe_events)
    failure_detector = property(lambda self: self.failsafes.failure_detector)
    terminated = property(lambda self: self.failsafes.terminated)
    manual_lost = property(lambda self: self.manual.lost)

    @property
    def sensor_lost(self) -> bool:
        return self.failsafes.sensor_lost

    @sensor_lost.setter
    def sensor_lost(self, lost: bool) -> None:
        # Set by the failsafe room (a shell reported "plant_lost"); tests set it directly too.
        self.failsafes.sensor_lost = lost

    # -- what the vehicle reports -----------------------------------------------------------------
    @property
    def motor_failure(self) -> bool:
        return self.failures.motor_failure

    @property
    def system_status(self) -> int:
        """MAV_STATE: EMERGENCY on sensor or motor failure and after an attitude failure (until
        armed again), CRITICAL in a link failsafe."""
        st = self.status
        if self.sensor_lost or self.motor_failure or self.failure_detector.triggered:
            return M.MAV_STATE_EMERGENCY
        if st.armed and ((self.gcs_lost and st.flying) or self.offboard_lost or self.failsafes.estimate.intended) \
                or self.shell_alert:
            return M.MAV_STATE_CRITICAL
        return M.MAV_STATE_ACTIVE if st.armed else M.MAV_STATE_STANDBY

    @property
    def armable(self) -> bool:
        """SYS_STATUS's pre-arm bit: controller available, samples arriving, the estimate the
        mode needs valid, the estimator's checks passed (PX4: no GNSS fused, no arming)."""
        st = self.status
        return not self.controller.error and st.sample is not None and not self.sensor_lost \
            and not self.failsafes.estimate.refusal(st.mode) and not self.estimator_checks(float(st.sample[0]))

    def heartbeat(self):
        """HEARTBEAT now."""
        return heartbeat_message(self.status.mode, self.status.armed, self.system_status)

    def prearm_failures(self, t_sim: float, mode: Mode | None = None) -> list[str]:
        """Reasons arming in `mode` (None: the current mode) is refused now (empty: armable)."""
        mode = self.status.mode if mode is None else mode
        return self._prearm_failures(t_sim, mode, self._mode_free_failures(t_sim))

    def prearm_failures_by_mode(self, t_sim: float, modes) -> list[list[str]]:
        """`prearm_failures` for each of `modes`, the checks that do not depend on the mode
        made once (the health and arming check report asks for every mode every 0.5 s)."""
        shared = self._mode_free_failures(t_sim)
        return [self._prearm_failures(t_sim, mode, shared) for mode in modes]

    def _mode_free_failures(self, t_sim: float) -> tuple[list[str], list[str]]:
        """The reasons of `prearm_failures` that no mode changes: those before the mode's own
        and those after its estimate requirement, in `prearm_failures`' order."""
        st = self.status
        head = []
        if st.sample is None:
            head.append("no sensor data")
        if self.sensor_lost:
            head.append("sensor data lost")
        if self.controller.error:
            head.append(self.controller.error)
        if st.flying:
            head.append("vehicle not landed")
        tail = list(self.estimator_checks(t_sim))
        fence, here = self.navigator.geofence, self.fence_position(t_sim)
        if fence.action != 0 and fence.violation(here):
            tail.append("Emergency geofence breach")   # PX4's arming check
        if self.params.get_int(P.GF_CONT_ACTION) != 0 and fence.contingency_violation(here):
            tail.append("Contingency geofence breach")
        return head, tail

    def _prearm_failures(self, t_sim: float, mode: Mode, shared: tuple[list[str], list[str]]) -> list[str]:
        head, tail = shared
        reasons = list(head)
        if mode == Mode.MISSION and not self.navigator.mission.items:
            reasons.append("no mission")
        if mode == Mode.OFFBOARD and not self.offboard.alive(t_sim, None):
            reasons.append("no offboard setpoints")
        if mode == Mode.FOLLOW_TARGET:   # PX4's mode_req_prevent_arming
            reasons.append("AUTO.FOLLOW_TARGET does not arm: take off first")
        estimate = self.failsafes.estimate.refusal(mode)   # PX4's mode checks
        if estimate:
            reasons.append(estimate)
        reasons += tail
        infeasible = self.navigator.missions.infeasible
        if mode == Mode.MISSION and infeasible:
            reasons.append(f"Mission rejected: {infeasible}")
        return reasons

    # -- arming ---------------------------------------------------------------------------------
    def arm(self, t: float, force: bool) -> tuple[int, str]:
        """Arm (`force`: skip the pre-arm checks); home is set here. -> (MAV_RESULT, reason)."""
        st = self.status
        if st.armed:
            return M.MAV_RESULT_ACCEPTED, ""
        self.controller.try_build()
        if not force:
            reasons = self.prearm_failures(t)
            if reasons:
                for r in reasons:
                    st.text(M.MAV_SEVERITY_CRITICAL, f"Preflight Fail: {r}")
                self._arming_denied_events(reasons)
                return M.MAV_RESULT_TEMPORARILY_REJECTED, reasons[0]   # PX4's answer to a failed check
        if self.controller.fc is None:
            return M.MAV_RESULT_FAILED, self.controller.error
        st.armed = True
        self._t_armed = t
        self.override.on_arm()
        self.failsafes.failure_detector.reset()
        self.failsafes.terminated = False
        self.failsafes.fence_failsafe = False
        self.land_detector.t_landed = None
        self.navigator.geofence.reset()
        x, y, z = st.position
        st.home = (x, y, max(z, 0.0))
        st.home_valid = True
        st.text(M.MAV_SEVERITY_INFO, "Armed")
        self.on_armed()
        st.send(home_position_message(st.origin, st.home))
        # Armed in an auto mode: that mode's action starts now.
        if st.mode == Mode.MISSION:
            self.navigator.missions.start_mission(t)
        elif st.mode == Mode.TAKEOFF:
            alt = self.pending_takeoff_alt
            self.navigator.takeoff(t, alt if alt is not None else st.home[2] + self.params[P.MIS_TAKEOFF_ALT])
        elif st.mode == Mode.OFFBOARD:
            self.offboard.apply(t, new=True)
        return M.MAV_RESULT_ACCEPTED, ""

    def _arming_denied_events(self, reasons: list[str]) -> None:
        """An arming refusal's events: "Arming denied: <reason>" for each reason the catalogue
        names, PX4's "Arming denied: Resolve system health failures first" once for the others."""
        named = [ARMING_REASONS[r] for r in reasons if r in ARMING_REASONS]
        for reason in named:
            self.status.event("commander_arm_denied_reason", reason)
        if len(named) < len(reasons):
            self.status.event("commander_arm_denied_resolve_failures")

    def disarm(self, t: float, why: str, force: bool = False) -> tuple[int, str]:
        """Disarm (in the air only with `force`). -> (MAV_RESULT, reason)."""
        st = self.status
        if not st.armed:
            return M.MAV_RESULT_ACCEPTED, ""
        if st.flying and not force:
            st.text(M.MAV_SEVERITY_WARNING, "Disarm refused: in air")
            return M.MAV_RESULT_DENIED, "in air"
        st.armed = False
        st.flying = False
        self.navigator.clear()
        self.land_detector.t_landed = None
        st.landed_state = M.MAV_LANDED_STATE_ON_GROUND
        st.text(M.MAV_SEVERITY_INFO, f"Disarmed ({why})")
        return M.MAV_RESULT_ACCEPTED, ""

    def _mission_arm_disarm(self, t: float, arm: bool, force: bool) -> tuple[int, str]:
        """A COMPONENT_ARM_DISARM mission item, answered as the command is (PX4 issues the item
        as a command): arming when armed is nothing; disarming in the air is refused."""
        return self.arm(t, force) if arm else self.disarm(t, "mission", force)

    # -- modes ----------------------------------------------------------------------------------
    def set_mode(self, mode: Mode, t_sim: float, t_wall: float) -> tuple[int, str]:
        """Switch to `mode` if allowed now; returns (MAV_RESULT, reason)."""
        st = self.status
        # The same mode again is accepted without action, except MISSION (restarts the current
        # item) and LOITER (a hold asked for during a go-to, which flies in LOITER: brake).
        if mode == st.mode and mode not in (Mode.MISSION, Mode.LOITER):
            return M.MAV_RESULT_ACCEPTED, ""
        if mode in (Mode.MANUAL,):
            return M.MAV_RESULT_UNSUPPORTED, ATTITUDE_MODES_REFUSED
        if self.stabilized.takeover_refused(mode, t_sim, t_wall):   # PX4: COM_MAN_THR_MIN
            return M.MAV_RESULT_TEMPORARILY_REJECTED, ""
        if mode == Mode.OFFBOARD and not self.offboard.alive(t_sim, t_wall):
            return M.MAV_RESULT_DENIED, "offboard: no setpoint stream"
        if mode == Mode.MISSION and not self.navigator.mission.items:
            return M.MAV_RESULT_DENIED, "no mission uploaded"
        if mode == Mode.MISSION and st.flying and self.navigator.missions.infeasible:
            return M.MAV_RESULT_DENIED, f"Mission rejected: {self.navigator.missions.infeasible}"
        estimate = self.failsafes.estimate
        if estimate.refusal(mode):   # PX4's mode checks: the estimate the mode needs
            return M.MAV_RESULT_DENIED, estimate.refusal(mode)
        estimate.on_user_mode()
        self.failsafes.delay.on_user_mode()   # PX4's user takeover: a failsafe's hold ends
        self.failsafes.fence_failsafe = False
        self.enter(mode, t_sim)
        return M.MAV_RESULT_ACCEPTED, ""

    def on_set_mode(self, msg, t_sim: float, t_wall: float) -> list:
        """SET_MODE (no COMMAND_ACK exists for it: refusals go out as STATUSTEXT)."""
        custom = int(msg.custom_mode)
        mode = mode_from_custom((custom >> 16) & 0xFF, (custom >> 24) & 0xFF)
        if mode is None or not msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            attitude = (custom >> 16) & 0xFF in PX4_ATTITUDE_MAIN_MODES
            return [statustext(M.MAV_SEVERITY_WARNING, ATTITUDE_MODES_REFUSED if attitude else "mode unsupported")]
        _result, why = self.set_mode(mode, t_sim, t_wall)
        return [statustext(M.MAV_SEVERITY_WARNING, f"mode change refused: {why}")] if why else []

    def enter(self, mode: Mode, t: float) -> None:
        """Enter `mode` and start its action (no checks; HEARTBEAT to every link)."""
        st, nav = self.status, self.navigator
        previous = st.mode
        st.mode = mode
        nav.rtl_pending_land = False
        nav.heading.keep()  # a yaw rate (sticks, offboard) stops; a heading being turned to stays
        self.manual.release()
        if mode != Mode.OFFBOARD:
            self.failsafes.offboard_lost = False
        if mode in (Mode.LOITER, Mode.POSCTL, Mode.ALTCTL):
            if st.flying and (previous != mode or mode == Mode.LOITER):
                nav.hold(t)
        elif mode == Mode.TAKEOFF:
            self.pending_takeoff_alt = None
            if st.armed:
                if st.flying:
                    nav.hold(t)
                else:
                    nav.takeoff(t, st.home[2] + self.params[P.MIS_TAKEOFF_ALT])
        elif mode == Mode.LAND:
            if st.flying:
                nav.land(t)
        elif mode == Mode.RTL:
            if st.flying:
                nav.rtl(t)
        elif mode == Mode.MISSION:
            if st.armed:
                nav.missions.start_mission(t)
        elif mode == Mode.OFFBOARD:
            if st.armed:
                self.offboard.apply(t, new=True)
        elif mode == Mode.STABILIZED:
            if st.flying:
                self.stabilized.update(t)
        elif mode == Mode.FOLLOW_TARGET:
            self.follow.activate(t)
        st.send(self.heartbeat())

    def takeoff(self, t: float, z: float) -> None:
        """NAV_TAKEOFF to `z` [m]: TAKEOFF mode, climbing now if armed (else when armed)."""
        st = self.status
        st.mode = Mode.TAKEOFF
        self.pending_takeoff_alt = z
        if st.armed:
            self.navigator.takeoff(t, z)
        st.send(self.heartbeat())

    def goto(self, t: float, target, yaw: float = math.nan) -> None:
        """DO_REPOSITION: fly to `target` [m] and hold there (LOITER, as PX4), turning to the
        core heading `yaw` [rad] on the way (NaN: keep it)."""
        self.failsafes.delay.on_user_mode()   # a go-to takes over from a failsafe's hold (PX4)
        self.status.mode = Mode.LOITER
        self.navigator.fly_through([target], t, "goto", yaw=yaw)
        self.status.send(self.heartbeat())

    # -- one step while armed ---------------------------------------------------------------------
    def update(self, t: float, dt: float, t_wall: float | None = None) -> None:
        """Armed: on the ground a stick take-off (POSCTL / ALTCTL) or the auto-disarm; in the
        air the mode's navigation, land detection (every mode) and the landed state (`t_wall`
        [s]: the wall clock, for the timeouts of links to the outside; None: simulation time)."""
        st = self.status
        self.override.check(t, t_wall)   # PX4: armed, in the air or not
        if not st.flying:
            if self.terminated and self.land_detector.t_landed is None:
                self.landing.crash_update(t)
                return
            if self.terminated or not self._stick_takeoff(t):
                self._auto_disarm(t)
                return
            st.text(M.MAV_SEVERITY_INFO, "Takeoff detected")
        nav = self.navigator
        nav.takeoff_tilt_update(t)
        if st.landed_state == M.MAV_LANDED_STATE_TAKEOFF and nav.leg is not None and \
                nav.leg.kind == "takeoff" and nav.arrived(t):
            st.landed_state = M.MAV_LANDED_STATE_IN_AIR
            if st.mode == Mode.TAKEOFF:
                self.enter(Mode.LOITER, t)
        mode = st.mode
        if mode == Mode.MISSION:
            nav.missions.mission_update(t)
        elif mode == Mode.RTL:
            nav.rtl_update(t)
        elif mode == Mode.OFFBOARD:
            self.offboard.update(t)
        elif mode in (Mode.POSCTL, Mode.ALTCTL):
            self.manual.update(t)
        elif mode == Mode.STABILIZED:
            self.stabilized.update(t)
        elif mode == Mode.FOLLOW_TARGET:
            self.follow.update(t, t_wall)
        self._blind_descent()
        self._check_geofence(t)
        self.landing.update(t)

    def _blind_descent(self) -> None:
        """PX4's Descend without the estimate it needs (mc_pos_control's failsafe set-point):
        no horizontal position -> level (no horizontal correction), the vertical speed held at
        MPC_LAND_SPEED (eq. (11) on z alone); no valid height either -> level at a thrust a little
        below hover (BLIND_DESCENT_ACC down). A dead-reckoned estimate is not flown: on the EKF it
        drifts, and at touchdown it runs off, and the loops flew the vehicle away after it."""
        st = self.status
        v = st.estimate_validity
        if st.mode != Mode.LAND or not self.failsafes.estimate.descending or (v.xy_valid and v.v_xy_valid):
            return
        fc, m, g = self.controller.fc, self.quad.m, self.quad.g
        if not (v.z_valid and v.v_z_valid):
            thrust = m * (g - BLIND_DESCENT_ACC)
        elif self.land_detector.ground_contact.state:
            thrust = 0.0   # the thrust floor (PX4: no corrections on ground contact)
        else:
            u3 = fc.gains.k_p1 * (-self.params[P.MPC_LAND_SPEED] - st.velocity[2])
            thrust = min(m * (g + u3), self.params[P.QP_THR_MAX] * m * g)
        fc.set_attitude(0.0, 0.0, thrust)

    def _stick_takeoff(self, t: float) -> bool:
        """On the ground, armed: the throttle stick takes off (POSCTL / ALTCTL above PX4's
        take-off stick, STABILIZED once its thrust exceeds the weight)."""
        mode = self.status.mode
        if mode in (Mode.POSCTL, Mode.ALTCTL):
            return self.manual.wants_takeoff() and self.manual.takeoff(t)
        return mode == Mode.STABILIZED and self.stabilized.wants_takeoff() and self.stabilized.takeoff(t)

    def fence_position(self, t: float) -> tuple[float, float, float]:
        """Where the geofence checks the vehicle at simulation time t [s] [m]: the estimate
        (GF_SOURCE 0), or the raw GNSS position (1) while the GNSS has a current fix (the
        estimate otherwise, so a GNSS loss does not blind the fence)."""
        st = self.status
        if self.params.get_int(P.GF_SOURCE) and st.sensors.present and st.sensors.gnss_fix(t):
            return st.sensors.gnss_position()
        return st.position

    def _check_geofence(self, t: float) -> None:
        """A new geofence breach in the air: PX4's STATUSTEXT, then GF_ACTION (1 warning only,
        2 hold, 3 return, 4 flight termination, 5 land; return and land after COM_FAIL_ACT_T's
        hold); a new contingency breach (within GF_CONT_H_MARGIN) likewise by GF_CONT_ACTION,
        unless the fence's own action (hold or worse) took over in the same check. Hold on a
        breach at the position (GF_PREDICT 0) flies back to where the breach was seen (PX4
        repositions there); on a predicted one (GF_PREDICT 1) it brakes, stopping before it."""
        st, nav = self.status, self.navigator
        if self.terminated:
            return
        position = self.fence_position(t)
        def predicted():
            # where a brake would stop if it began at the next check (the breach must be seen
            # one check early for the stop to stay inside)
            offset = tuple(p - q for p, q in zip(position, st.position))
            return tuple(p + v * CHECK_INTERVAL_S + o for p, v, o in zip(nav.stop_point(t), st.velocity, offset))
        reason, cont = nav.geofence.check(t, position, predicted)
        if not (nav.geofence.breached or nav.geofence.cont_breached):
            self.failsafes.fence_failsafe = False   # back inside: the sticks may take over again
        action = nav.geofence.action
        if reason and action != 0:   # 0: only SYS_STATUS's geofence bit says it
            self.failsafes.failsafe_events.append("geofence_breach")
            severity = M.MAV_SEVERITY_WARNING if action <= 1 else M.MAV_SEVERITY_CRITICAL
            st.text(severity, f"Geofence violation: {reason}")
            st.event("navigator_geofence_violation", FENCE_REASONS[reason])
            if action == 1:
                st.text(M.MAV_SEVERITY_WARNING, "Failsafe warning: Emergency geofence breach")
            user_mode = st.mode
            self._fence_action(action, t, st.position)
            self.failsafes.notify("emergency_geofence_breach", _FENCE_ACTIONS[action], user_mode, t)
            if action >= 2:
                return
        cont_action = self.params.get_int(P.GF_CONT_ACTION)
        if cont and cont_action != 0:
            self.failsafes.failsafe_events.append("contingency_geofence_breach")
            severity = M.MAV_SEVERITY_WARNING if cont_action <= 1 else M.MAV_SEVERITY_CRITICAL
            st.text(severity, f"Contingency geofence breach: {cont}")
            st.event("navigator_geofence_violation", FENCE_REASONS[cont])
            user_mode = st.mode
            self._fence_action(cont_action, t, st.position)
            self.failsafes.notify("contingency_geofence_breach", _FENCE_ACTIONS[cont_action], user_mode, t)

    def _fence_action(self, action: int, t: float, breach_point) -> None:
        """GF_ACTION's or GF_CONT_ACTION's answer to a breach seen with the vehicle at
        `breach_point` [m] (its estimate: where a hold flies back to)."""
        nav, st = self.navigator, self.status
        if action in (2, 3, 5):
            self.failsafes.fence_failsafe = True   # no stick takeover while the breach lasts
        if action == 2:
            if self.failsafes.returning:
                return   # the failsafe's Return or Land goes on (`Failsafes.act`'s rule for a Hold)
            self.enter(Mode.LOITER, t)
            if not self.params.get_int(P.GF_PREDICT):
                nav.fly_through([breach_point], t, "goto")
        elif action == 3:
            self.failsafes.act(Mode.RTL, t)   # after COM_FAIL_ACT_T's hold
        elif action == 4:
            self.failsafes.terminate(t)
            st.send(self.heartbeat())
        elif action == 5:
            self.failsafes.act(Mode.LAND, t)

    def _auto_disarm(self, t: float) -> None:
        # Armed on the ground: disarm after COM_DISARM_LAND since landing, COM_DISARM_PRFLT
        # since arming without a take-off (0 disables either).
        p, t_landed = self.params, self.land_detector.t_landed
        limit = p[P.COM_DISARM_LAND] if t_landed is not None else p[P.COM_DISARM_PRFLT]
        since = t_landed if t_landed is not None else self._t_armed
        if limit > 0 and t - since >= limit:
            self.disarm(t, "auto-disarm on the ground")
