"""The commander: arming with pre-arm checks, flight modes, failsafes, land detection (pure).

A state machine driven by simulation time, like PX4's commander: it decides whether the
vehicle may arm, which mode it is in and what a failsafe does; the navigator and the offboard
part decide where the reference goes. Links to the outside (GCS heartbeat, offboard stream)
count as lost only when their timeout passed on both clocks (`LinkTimer`); the sensor stream
is internal and runs on simulation time alone.
"""
from __future__ import annotations

import math

from autopilot.failure_detector import FailureDetector
from autopilot.mavlink.dialect import LinkTimer, Mode, mode_from_custom, statustext
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.messages import heartbeat_message, home_position_message
from quadwire.signals import S_PHI, S_PSI, S_THETA, S_X, S_Y, S_Z

__all__ = ["Commander"]

# COM_OBL_ACT (offboard loss) -> failsafe action: 0 land, 1 hold, 2 RTL.
_OFFBOARD_LOSS_MODE = {0: Mode.LAND, 1: Mode.LOITER, 2: Mode.RTL}
# NAV_DLL_ACT (GCS loss), NAV_RCL_ACT (manual-control loss) -> mode entered: 1 hold, 2 RTL, 3 land (0: nothing).
_FAILSAFE_MODE = {1: Mode.LOITER, 2: Mode.RTL, 3: Mode.LAND}
_RCL_WORDS = {0: "holding position", 1: "holding", 2: "returning", 3: "landing"}
MANUAL_REPLAN_DV = 0.05
"""A stick velocity this far [m/s] from the one being flown is re-planned (finer changes wait)..."""
MANUAL_REPLAN_DT = 0.05
"""... at most once per this much simulation time [s] (a re-plan costs ~2 ms of Python)."""
PX4_ATTITUDE_MAIN_MODES = (1, 5, 7)
"""PX4 main modes that fly attitude (or rates) from the sticks: MANUAL, ACRO, STABILIZED."""
ATTITUDE_MODES_REFUSED = "MANUAL/STABILIZED/ACRO unsupported: the cascade takes no attitude sticks; use POSCTL"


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
    gcs_link : LinkTimer
        When the last GCS heartbeat arrived (both clocks).
    gcs_lost, offboard_lost, sensor_lost : bool
        The failsafe conditions now.
    failsafe_events : list of str
        "gcs_lost", "offboard_lost", "sensor_lost", "attitude_failure", in the order they
        happened.
    failure_detector : FailureDetector
        Roll/pitch beyond FD_FAIL_R / FD_FAIL_P for FD_FAIL_*_TTRI while flying.
    terminated : bool
        Flight termination (QP_FD_ACT = 1 on an attitude failure): motors off until disarmed
        and armed again; landed and disarmable once on the ground.
    pending_takeoff_alt : float or None
        Altitude [m] a NAV_TAKEOFF command asked for before arming (TAKEOFF mode).
    """

    def __init__(self, params, status, controller, navigator, offboard, failures, land_detector, quad):
        self.params = params
        self.status = status
        self.controller = controller
        self.navigator = navigator
        self.offboard = offboard
        self.failures = failures
        self.land_detector = land_detector
        self.quad = quad
        self.gcs_link = LinkTimer()
        self.gcs_lost = False
        self.offboard_lost = False
        self.sensor_lost = False
        self.failsafe_events: list[str] = []
        self.pending_takeoff_alt: float | None = None
        self._t_armed = 0.0
        self.failure_detector = FailureDetector(params)
        self.terminated = False
        self.manual_link = LinkTimer()
        """When the last MANUAL_CONTROL arrived (both clocks)."""
        self.manual_lost = False
        self.sticks = (0.0, 0.0, 0.0, 0.0)
        """The latest sticks (x forward, y right, throttle, r yaw right), each in [-1, 1]
        (throttle 0: hold the altitude)."""
        self._manual_flown = None
        self._manual_yawing = False
        self._t_manual_plan = -math.inf
        self.shell_alert = False
        """Set by the process shell while it reports a failure of its own (the plant cut the
        thrust after an autopilot stall): system_status CRITICAL."""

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
        if st.armed and ((self.gcs_lost and st.flying) or self.offboard_lost) or self.shell_alert:
            return M.MAV_STATE_CRITICAL
        return M.MAV_STATE_ACTIVE if st.armed else M.MAV_STATE_STANDBY

    @property
    def armable(self) -> bool:
        """SYS_STATUS's pre-arm bit: controller available, samples arriving."""
        return not self.controller.error and self.status.sample is not None and not self.sensor_lost

    def heartbeat(self):
        """HEARTBEAT now."""
        return heartbeat_message(self.status.mode, self.status.armed, self.system_status)

    def prearm_failures(self, t_sim: float) -> list[str]:
        """Reasons arming is refused now (empty: armable)."""
        st = self.status
        reasons = []
        if st.sample is None:
            reasons.append("no sensor data")
        if self.sensor_lost:
            reasons.append("sensor data lost")
        if self.controller.error:
            reasons.append(self.controller.error)
        if st.flying:
            reasons.append("vehicle not landed")
        if st.mode == Mode.MISSION and not self.navigator.mission.items:
            reasons.append("no mission")
        if st.mode == Mode.OFFBOARD and not self.offboard.alive(t_sim, None):
            reasons.append("no offboard setpoints")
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
                return M.MAV_RESULT_DENIED, reasons[0]
        if self.controller.fc is None:
            return M.MAV_RESULT_FAILED, self.controller.error
        st.armed = True
        self._t_armed = t
        self.failure_detector.reset()
        self.terminated = False
        self.land_detector.t_landed = None
        x, y, z = st.position
        st.home = (x, y, max(z, 0.0))
        st.text(M.MAV_SEVERITY_INFO, "Armed")
        st.send(home_position_message(st.origin, st.home))
        # Armed in an auto mode: that mode's action starts now.
        if st.mode == Mode.MISSION:
            self.navigator.start_mission(t)
        elif st.mode == Mode.TAKEOFF:
            alt = self.pending_takeoff_alt
            self.navigator.takeoff(t, alt if alt is not None else st.home[2] + self.params["MIS_TAKEOFF_ALT"])
        elif st.mode == Mode.OFFBOARD:
            self.offboard.apply(t, new=True)
        return M.MAV_RESULT_ACCEPTED, ""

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
        if mode == Mode.OFFBOARD and not self.offboard.alive(t_sim, t_wall):
            return M.MAV_RESULT_DENIED, "offboard: no setpoint stream"
        if mode == Mode.MISSION and not self.navigator.mission.items:
            return M.MAV_RESULT_DENIED, "no mission uploaded"
        if mode == Mode.RTL and not st.flying and st.armed:
            return M.MAV_RESULT_DENIED, "RTL: landed"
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
        nav.keep_heading()  # a yaw rate (sticks, offboard) stops; a heading being turned to stays
        self._manual_flown = None
        self._manual_yawing = False
        if mode != Mode.OFFBOARD:
            self.offboard_lost = False
        if mode in (Mode.LOITER, Mode.POSCTL, Mode.ALTCTL):
            if st.flying and (previous != mode or mode == Mode.LOITER):
                nav.hold(t)
        elif mode == Mode.TAKEOFF:
            self.pending_takeoff_alt = None
            if st.armed:
                if st.flying:
                    nav.hold(t)
                else:
                    nav.takeoff(t, st.home[2] + self.params["MIS_TAKEOFF_ALT"])
        elif mode == Mode.LAND:
            if st.flying:
                nav.land(t)
        elif mode == Mode.RTL:
            if st.flying:
                nav.rtl(t)
        elif mode == Mode.MISSION:
            if st.armed:
                nav.start_mission(t)
        elif mode == Mode.OFFBOARD:
            if st.armed:
                self.offboard.apply(t, new=True)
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
        self.status.mode = Mode.LOITER
        self.navigator.fly_through([target], t, "goto", yaw=yaw)
        self.status.send(self.heartbeat())

    # -- manual control (MANUAL_CONTROL: QGC's virtual joystick) ------------------------------
    def on_manual_control(self, msg, t_sim: float, t_wall: float) -> None:
        """MANUAL_CONTROL: x forward, y right, r yaw right in [-1000, 1000], z throttle in
        [0, 1000] (500: hold the altitude); flown in POSCTL / ALTCTL (`_manual_update`)."""
        def unit(v):
            return max(-1.0, min(float(v) / 1000.0, 1.0)) if math.isfinite(v) else 0.0
        self.sticks = (unit(msg.x), unit(msg.y), unit(2.0 * msg.z - 1000.0), unit(msg.r))
        self.manual_link.mark(t_sim, t_wall)
        if self.manual_lost:
            self.manual_lost = False
            self.status.text(M.MAV_SEVERITY_NOTICE, "Manual control regained")

    def _manual_update(self, t: float) -> None:
        """POSCTL / ALTCTL in the air: the sticks as a velocity in the heading frame (x forward
        and y right at MPC_VEL_MANUAL, throttle up / down at MPC_Z_VEL_MAX_UP / _DN) flown by
        the navigator's jerk-limited velocity legs; centred sticks brake and hold the position
        and altitude; r turns at up to MPC_MAN_Y_MAX. Both modes fly the same (the cascade has
        no attitude input: ALTCTL holds position too)."""
        nav, fc, p = self.navigator, self.controller.fc, self.params
        if fc is None or not self.manual_link.seen or self.manual_lost:
            return
        dz = p["MPC_HOLD_DZ"]

        def shaped(s):
            return 0.0 if abs(s) <= dz else math.copysign((abs(s) - dz) / (1.0 - dz), s)
        fwd, right, thr, yaw = (shaped(s) for s in self.sticks)
        # the heading frame: forward (cos psi, sin psi), right (sin psi, -cos psi) in the core's ENU
        c, sn = math.cos(fc.heading), math.sin(fc.heading)
        vh = p["MPC_VEL_MANUAL"]
        v = (vh * (fwd * c + right * sn), vh * (fwd * sn - right * c),
             thr * (p["MPC_Z_VEL_MAX_UP"] if thr > 0 else p["MPC_Z_VEL_MAX_DN"]))
        if yaw != 0.0:
            fc.set_yaw_limits(math.radians(p["MPC_MAN_Y_MAX"]), math.radians(p["QP_MAN_Y_ACC"]))
            fc.set_yaw_rate(-yaw * math.radians(p["MPC_MAN_Y_MAX"]))  # r right = clockwise = psi decreasing
            self._manual_yawing = True
        elif self._manual_yawing:
            fc.set_yaw_rate(0.0)
            self._manual_yawing = False
        if all(x == 0.0 for x in v):
            if self._manual_flown is not None:
                nav.hold(t)
                self._manual_flown = None
            return
        flown = self._manual_flown
        if flown is None or (max(abs(a - b) for a, b in zip(v, flown)) > MANUAL_REPLAN_DV
                             and t - self._t_manual_plan >= MANUAL_REPLAN_DT):
            nav.fly_velocity(t, v)
            self._manual_flown = v
            self._t_manual_plan = t
        else:
            nav.velocity_update(t)

    def _check_manual(self, t_sim: float, t_wall: float) -> None:
        st = self.status
        if st.mode not in (Mode.POSCTL, Mode.ALTCTL) or not self.manual_link.seen or self.manual_lost:
            return
        if not self.manual_link.expired(t_sim, t_wall, self.params["COM_RC_LOSS_T"]):
            return
        self.manual_lost = True
        self.sticks = (0.0, 0.0, 0.0, 0.0)
        if not (st.armed and st.flying):
            return
        act = self.params.get_int("NAV_RCL_ACT")
        mode = _FAILSAFE_MODE.get(act)
        st.text(M.MAV_SEVERITY_CRITICAL, f"Failsafe: manual control lost, {_RCL_WORDS[act]}")
        self.failsafe_events.append("manual_lost")
        if mode is not None:
            self.enter(mode, t_sim)
        else:  # 0: stay in the mode, sticks centred (brake and hold)
            self.navigator.hold(t_sim)
            self.navigator.keep_heading()
            self._manual_flown = None
            self._manual_yawing = False

    # -- failsafes ------------------------------------------------------------------------------
    def on_gcs_heartbeat(self, t_sim: float, t_wall: float) -> None:
        self.gcs_link.mark(t_sim, t_wall)
        if self.gcs_lost:
            self.gcs_lost = False
            self.status.text(M.MAV_SEVERITY_NOTICE, "GCS connection regained")

    def check_failsafes(self, t_sim: float, t_wall: float) -> None:
        """GCS heartbeat, offboard stream and sensor samples; acts on a loss."""
        self._check_gcs(t_sim, t_wall)
        self._check_offboard(t_sim, t_wall)
        self._check_manual(t_sim, t_wall)
        self._check_sensors(t_sim)
        self._check_attitude(t_sim)

    def _check_attitude(self, t_sim: float) -> None:
        st = self.status
        s = st.sample
        if s is None or not (st.armed and st.flying):
            return
        fd = self.failure_detector
        if fd.update(t_sim, float(s[S_PHI]), float(s[S_THETA]), float(s[S_PSI])):
            self.failsafe_events.append("attitude_failure")
            st.text(M.MAV_SEVERITY_EMERGENCY, f"Attitude failure: {fd.reason}")
            if self.params.get_int("QP_FD_ACT") == 1:
                self.terminate(t_sim)
            st.send(self.heartbeat())

    def terminate(self, t: float) -> None:
        """Flight termination: motors off (the vehicle falls), no leg; disarmable at once,
        landed once it lies on the ground."""
        st = self.status
        self.terminated = True
        st.flying = False
        self.navigator.clear()
        self.land_detector.since = None
        st.text(M.MAV_SEVERITY_EMERGENCY, "Flight termination: motors off")

    def _check_gcs(self, t_sim: float, t_wall: float) -> None:
        # Only once a GCS has been seen: a vehicle flown by a script alone has no GCS to lose.
        if not self.gcs_link.seen:
            return
        lost = self.gcs_link.expired(t_sim, t_wall, self.params["COM_DL_LOSS_T"])
        if lost and not self.gcs_lost:
            self.gcs_lost = True
            self.status.text(M.MAV_SEVERITY_CRITICAL, "Failsafe: GCS connection lost")
            if self.status.armed and self.status.flying:
                self.failsafe_events.append("gcs_lost")
                mode = _FAILSAFE_MODE.get(self.params.get_int("NAV_DLL_ACT"))
                if mode is not None:
                    self.enter(mode, t_sim)

    def _check_offboard(self, t_sim: float, t_wall: float) -> None:
        st = self.status
        if st.mode != Mode.OFFBOARD or self.offboard_lost or self.offboard.alive(t_sim, t_wall):
            return
        self.offboard_lost = True
        st.text(M.MAV_SEVERITY_CRITICAL, "Failsafe: offboard setpoints lost")
        mode = _OFFBOARD_LOSS_MODE[self.params.get_int("COM_OBL_ACT")]
        self.failsafe_events.append("offboard_lost")
        if st.flying:
            # The mode changes without its entry action (offboard_lost stays set: CRITICAL).
            st.mode = mode
            if mode == Mode.LOITER:
                self.navigator.hold(t_sim)
            elif mode == Mode.RTL:
                self.navigator.rtl(t_sim)
            else:
                self.navigator.land(t_sim)

    def _check_sensors(self, t_sim: float) -> None:
        st = self.status
        s = st.sample
        if s is None or not st.flying:
            return
        stale = t_sim - float(s[0]) > self.params["QP_SENS_LOSS_T"]
        bad = not all(math.isfinite(float(s[i])) for i in (S_X, S_Y, S_Z, S_PHI, S_THETA))
        if (stale or bad) and not self.sensor_lost:
            self.sensor_lost = True
            st.text(M.MAV_SEVERITY_EMERGENCY, "Failsafe: sensor data lost, landing")
            self.failsafe_events.append("sensor_lost")
            st.mode = Mode.LAND
        elif not (stale or bad) and self.sensor_lost:
            self.sensor_lost = False
            st.text(M.MAV_SEVERITY_NOTICE, "Sensor data regained")
            if st.mode == Mode.LAND and st.flying:
                self.navigator.land(t_sim)

    # -- one step while armed ---------------------------------------------------------------------
    def update(self, t: float, dt: float) -> None:
        """Armed: auto-disarm on the ground; in the air the mode's navigation, land detection."""
        st = self.status
        if not st.flying:
            if self.terminated and self.land_detector.t_landed is None:
                self._detect_crash_landing(t)
                return
            self._auto_disarm(t)
            return
        nav = self.navigator
        if st.landed_state == M.MAV_LANDED_STATE_TAKEOFF and nav.leg is not None and \
                nav.leg.kind == "takeoff" and nav.arrived(t):
            st.landed_state = M.MAV_LANDED_STATE_IN_AIR
            if st.mode == Mode.TAKEOFF:
                self.enter(Mode.LOITER, t)
        mode = st.mode
        if mode == Mode.MISSION:
            nav.mission_update(t)
        elif mode == Mode.RTL:
            nav.rtl_update(t)
        elif mode == Mode.OFFBOARD:
            self.offboard.update(t)
        elif mode in (Mode.POSCTL, Mode.ALTCTL):
            self._manual_update(t)
        self._detect_landing(t)

    def _auto_disarm(self, t: float) -> None:
        # Armed on the ground: disarm after COM_DISARM_LAND since landing, COM_DISARM_PRFLT
        # since arming without a take-off (0 disables either).
        p, t_landed = self.params, self.land_detector.t_landed
        limit = p["COM_DISARM_LAND"] if t_landed is not None else p["COM_DISARM_PRFLT"]
        since = t_landed if t_landed is not None else self._t_armed
        if limit > 0 and t - since >= limit:
            self.disarm(t, "auto-disarm on the ground")

    def _detect_crash_landing(self, t: float) -> None:
        st = self.status
        vx, vy, vz = st.velocity
        if self.land_detector.update_unpowered(t, st.position[2], math.sqrt(vx * vx + vy * vy + vz * vz)):
            self.land_detector.t_landed = t
            st.landed_state = M.MAV_LANDED_STATE_ON_GROUND
            st.text(M.MAV_SEVERITY_CRITICAL, "Crash: on the ground")

    def _detect_landing(self, t: float) -> None:
        leg = self.navigator.leg
        if leg is None or leg.kind != "land":
            self.land_detector.not_landing()
            return
        fc = self.controller.fc
        _, _, z = self.status.position
        verdict = self.land_detector.update(t, z, self.status.velocity[2], fc.command[0], self.quad)
        if verdict:
            # Maybe landed: keep the estimator from integrating the ground's reaction.
            fc.reset_integrators()
        if verdict == "landed":
            self._on_landed(t)

    def _on_landed(self, t: float) -> None:
        st = self.status
        st.flying = False
        self.land_detector.t_landed = t
        st.landed_state = M.MAV_LANDED_STATE_ON_GROUND
        st.text(M.MAV_SEVERITY_INFO, "Landing detected")
        self.navigator.on_landed(t)
