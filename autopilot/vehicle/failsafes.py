"""Failsafes (pure): what the commander does when a link, the sensors or the attitude fail.

As PX4's commander: GCS heartbeat loss (NAV_DLL_ACT), offboard setpoint loss (COM_OBL_ACT),
manual-control loss (NAV_RCL_ACT), sensor loss (land), the failure detector's attitude
failure (QP_FD_ACT: flight termination) and the loss of the position or height estimate
(`autopilot.vehicle.estimate_failsafe`: descend, or altitude mode from POSCTL). A return or
landing of the GCS or manual-control loss (and of a geofence breach) comes after COM_FAIL_ACT_T's
hold (`autopilot.vehicle.failsafe_delay`); the other actions are taken at once. Links to the
outside (GCS heartbeat, offboard stream, MANUAL_CONTROL) count as lost only when their timeout
passed on both clocks (`LinkTimer`); the sensor stream is internal and runs on simulation time
alone.

The process shells only report what they saw (`SHELL_EVENTS`, through `Vehicle.report`): the
plant is gone, the plant cut the thrust after an autopilot stall, the controller's command was
not finite. What the vehicle does about it is decided here (`on_shell_event`).
"""
from __future__ import annotations

import math

from autopilot import parameters as P
from autopilot.mavlink.dialect import LinkTimer, Mode
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.vehicle.estimate_failsafe import EstimateFailsafe
from autopilot.vehicle.failsafe_delay import DELAYED_ACTIONS, FailsafeDelay
from autopilot.vehicle.failure_detector import FailureDetector
from quadwire.signals import S_PHI, S_PSI, S_THETA, S_X, S_Y, S_Z

__all__ = ["Failsafes", "SHELL_EVENTS", "SHELL_ALERT_S"]

SHELL_EVENTS = ("plant_lost", "thrust_cut", "output_invalid")
"""Events a process shell reports to the vehicle (`Failsafes.on_shell_event`)."""
SHELL_ALERT_S = 5.0
"""Wall seconds a shell's reported control failure (a stall, a non-finite command) keeps the
heartbeat CRITICAL and SYS_STATUS's control bits unhealthy (`Commander.shell_alert`)."""

# COM_OBL_ACT (offboard loss) -> failsafe action: 0 land, 1 hold, 2 RTL.
_OFFBOARD_LOSS_MODE = {0: Mode.LAND, 1: Mode.LOITER, 2: Mode.RTL}
# NAV_DLL_ACT (GCS loss), NAV_RCL_ACT (manual-control loss) -> mode entered: 1 hold, 2 RTL, 3 land (0: nothing).
_FAILSAFE_MODE = {1: Mode.LOITER, 2: Mode.RTL, 3: Mode.LAND}
# The mode a failsafe enters -> its failsafe_action_t entry (the event's argument).
_ACTION_OF_MODE = {Mode.LOITER: "hold", Mode.RTL: "rtl", Mode.LAND: "land"}
_RCL_WORDS = {0: "holding position", 1: "holding", 2: "returning", 3: "landing"}
# COM_RCL_EXCEPT: the bit that exempts an automatic mode from the manual-control loss failsafe
# (PX4's); POSCTL/ALTCTL always act on it, RTL / land / take-off never do.
_RCL_EXCEPT_BIT = {Mode.MISSION: 1, Mode.LOITER: 2, Mode.OFFBOARD: 4}
_STICK_MODES = (Mode.POSCTL, Mode.ALTCTL, Mode.STABILIZED)
"""Modes flown on the sticks."""
_RCL_ALWAYS = _STICK_MODES + (Mode.FOLLOW_TARGET,)
"""Modes where a manual-control loss always acts: the stick modes and follow target (an automatic
mode COM_RCL_EXCEPT has no bit for, as PX4)."""


class Failsafes:
    """The failsafe conditions of one vehicle and their actions.

    Parameters
    ----------
    params : ParameterRegistry
    status : VehicleStatus
    navigator : Navigator
        Flies a failsafe's hold, RTL or landing when no mode is entered.
    offboard : Offboard
        Whether the setpoint stream is alive.
    manual : ManualControl
        The manual-control link and its sticks.
    land_detector : LandDetector
    enter : callable
        ``enter(mode, t)``: the commander enters a mode with its action (`Commander.enter`).
    heartbeat : callable
        ``heartbeat()``: the commander's HEARTBEAT now.
    set_mode : callable, optional
        ``set_mode(mode, t_sim, t_wall)``: a mode change with the commander's checks
        (`Commander.set_mode`), the action of a shell's event.

    Attributes
    ----------
    gcs_link : LinkTimer
        When the last GCS heartbeat arrived (both clocks).
    gcs_lost, offboard_lost, sensor_lost : bool
        The failsafe conditions now.
    failsafe_events : list of str
        "gcs_lost", "offboard_lost", "manual_lost", "sensor_lost", "attitude_failure",
        "position_lost", "height_lost", in the order they happened.
    failure_detector : FailureDetector
        Roll/pitch beyond FD_FAIL_R / FD_FAIL_P for FD_FAIL_*_TTRI while flying.
    terminated : bool
        Flight termination (QP_FD_ACT = 1 on an attitude failure): motors off until disarmed
        and armed again; landed and disarmable once on the ground.
    estimate : EstimateFailsafe
        Position and height loss (`VehicleStatus.estimate_validity`) and the fused sensors' reports.
    delay : FailsafeDelay
        COM_FAIL_ACT_T's hold before a link-loss or geofence failsafe returns or lands (`act`).
    """

    def __init__(self, params, status, navigator, offboard, manual, land_detector, enter, heartbeat, set_mode=None):
        self.params = params
        self.status = status
        self.navigator = navigator
        self.offboard = offboard
        self.manual = manual
        self.land_detector = land_detector
        self._enter = enter
        self._heartbeat = heartbeat
        self._set_mode = set_mode
        self.gcs_link = LinkTimer()
        self.gcs_lost = False
        self.offboard_lost = False
        self.sensor_lost = False
        self.failsafe_events: list[str] = []
        self.failure_detector = FailureDetector(params)
        self.terminated = False
        self.fence_failsafe = False
        """A geofence breach's action (GF_ACTION or GF_CONT_ACTION hold, return or land) was
        taken and the breach lasts: the sticks do not take over (PX4's failsafe while its breach
        flag is set); a mode switch ends it, a Go-to flies in it."""
        self.estimate = EstimateFailsafe(params, status, enter, self.failsafe_events)
        self.delay = FailsafeDelay(params, status, enter, lambda: not self.estimate.refusal(Mode.LOITER))

    def on_gcs_heartbeat(self, t_sim: float, t_wall: float) -> None:
        self.gcs_link.mark(t_sim, t_wall)
        if self.gcs_lost:
            self.gcs_lost = False
            self.status.text(M.MAV_SEVERITY_NOTICE, "GCS connection regained")

    def check(self, t_sim: float, t_wall: float) -> None:
        """GCS heartbeat, offboard stream, manual control, sensor samples, attitude and the
        estimate; acts on a loss."""
        self._check_gcs(t_sim, t_wall)
        self._check_offboard(t_sim, t_wall)
        self._check_manual(t_sim, t_wall)
        self._check_sensors(t_sim)
        self._check_attitude(t_sim)
        self.estimate.check(t_sim)
        self.delay.update(t_sim)

    @property
    def returning(self) -> bool:
        """A failsafe's Return or Land is flown, or COM_FAIL_ACT_T's hold before one runs: a Hold
        asked for now does not interrupt it (PX4 flies the worse action)."""
        return self.delay.active is not None or self.delay.pending is not None

    def act(self, mode: Mode, t: float) -> None:
        """A link-loss or geofence failsafe's action: Return and Land after COM_FAIL_ACT_T's hold
        (`FailsafeDelay`), Hold at once (not while `returning`)."""
        if mode in DELAYED_ACTIONS:
            self.delay.act(mode, t)
        elif mode != self.status.mode and not self.returning:
            self._enter(mode, t)

    def notify(self, cause: str, action: str, user_mode: Mode, t: float) -> None:
        """The failsafe event (PX4's FailsafeBase::notifyUser) once a failsafe acted: `cause`
        and `action` are failsafe_cause_t and failsafe_action_t entries, `user_mode` the mode
        flown before. A warning is "Failsafe warning: <cause>"; an action held back by
        COM_FAIL_ACT_T "<cause>: switching to <action> in N seconds"; any other "<cause>:
        switching to <action>"."""
        mode = user_mode.custom_mode
        delay = self.delay
        if action == "warn":
            self.status.event("commander_failsafe_enter_warn", mode, cause)
        elif delay.pending is not None and delay.holds and delay.holds[-1][0] == t:
            held = _ACTION_OF_MODE[delay.pending]
            seconds = int(delay.t_action - t + 0.5)
            self.status.event("commander_failsafe_enter_hold", mode, held, seconds, cause)
        else:
            self.status.event("commander_failsafe_enter", mode, action, cause)

    def _manual_loss_acts(self, mode: Mode) -> bool:
        """Whether a manual-control loss is a failsafe in `mode` (COM_RCL_EXCEPT, as PX4)."""
        if mode in _RCL_ALWAYS:
            return True
        bit = _RCL_EXCEPT_BIT.get(mode)
        return bit is not None and not self.params.get_int(P.COM_RCL_EXCEPT) & bit

    def _check_manual(self, t_sim: float, t_wall: float) -> None:
        st, manual = self.status, self.manual
        if not self._manual_loss_acts(st.mode) or not manual.link.seen or manual.lost:
            return
        if not manual.link.expired(t_sim, t_wall, self.params[P.COM_RC_LOSS_T]):
            return
        manual.lost = True
        manual.sticks = (0.0, 0.0, 0.0, 0.0)
        if not (st.armed and st.flying):
            return
        act = self.params.get_int(P.NAV_RCL_ACT)
        mode = _FAILSAFE_MODE.get(act)
        st.text(M.MAV_SEVERITY_CRITICAL, f"Failsafe: manual control lost, {_RCL_WORDS[act]}")
        self.failsafe_events.append("manual_lost")
        user_mode = st.mode
        if mode is not None:
            self.act(mode, t_sim)
        elif st.mode in (Mode.POSCTL, Mode.ALTCTL):  # 0: stay in the mode, sticks centred (brake and hold)
            self.navigator.hold(t_sim)
            self.navigator.heading.keep()
            manual.release()
        self.notify("manual_control_loss", _ACTION_OF_MODE.get(mode, "warn"), user_mode, t_sim)

    def _check_attitude(self, t_sim: float) -> None:
        st = self.status
        s = st.sample
        if s is None or not (st.armed and st.flying):
            return
        fd = self.failure_detector
        phi, theta, psi = s[S_PHI:S_PSI + 1].tolist()   # adjacent in the sample
        if fd.update(t_sim, phi, theta, psi):
            self.failsafe_events.append("attitude_failure")
            st.text(M.MAV_SEVERITY_EMERGENCY, f"Attitude failure: {fd.reason}")
            if self.params.get_int(P.QP_FD_ACT) == 1:
                self.terminate(t_sim)
            st.send(self._heartbeat())

    def terminate(self, t: float) -> None:
        """Flight termination: motors off (the vehicle falls), no leg; disarmable at once,
        landed once it lies on the ground."""
        st = self.status
        self.terminated = True
        st.flying = False
        self.navigator.clear()
        self.land_detector.reset()
        st.text(M.MAV_SEVERITY_EMERGENCY, "Flight termination: motors off")

    def _check_gcs(self, t_sim: float, t_wall: float) -> None:
        # Only once a GCS has been seen: a vehicle flown by a script alone has no GCS to lose.
        if not self.gcs_link.seen:
            return
        lost = self.gcs_link.expired(t_sim, t_wall, self.params[P.COM_DL_LOSS_T])
        if lost and not self.gcs_lost:
            self.gcs_lost = True
            self.status.text(M.MAV_SEVERITY_CRITICAL, "Failsafe: GCS connection lost")
            if self.status.armed and self.status.flying:
                self.failsafe_events.append("gcs_lost")
                mode = _FAILSAFE_MODE.get(self.params.get_int(P.NAV_DLL_ACT))
                # PX4 ignores the GCS loss while landing (failsafe.cpp: gcs_connection_loss_ignored)
                user_mode = self.status.mode
                if mode is not None and user_mode != Mode.LAND:
                    self.act(mode, t_sim)
                    self.notify("gcs_connection_loss", _ACTION_OF_MODE[mode], user_mode, t_sim)
                else:
                    self.notify("gcs_connection_loss", "warn", user_mode, t_sim)

    def _check_offboard(self, t_sim: float, t_wall: float) -> None:
        st = self.status
        if st.mode != Mode.OFFBOARD or self.offboard_lost or self.offboard.alive(t_sim, t_wall):
            return
        self.offboard_lost = True
        st.text(M.MAV_SEVERITY_CRITICAL, "Failsafe: offboard setpoints lost")
        mode = _OFFBOARD_LOSS_MODE[self.params.get_int(P.COM_OBL_ACT)]
        self.failsafe_events.append("offboard_lost")
        if st.flying:
            self.notify("offboard_loss", _ACTION_OF_MODE[mode], st.mode, t_sim)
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
        values = s.tolist()   # every boundary: one conversion
        stale = t_sim - values[0] > self.params[P.QP_SENS_LOSS_T]
        isfinite = math.isfinite
        bad = not (isfinite(values[S_X]) and isfinite(values[S_Y]) and isfinite(values[S_Z])
                   and isfinite(values[S_PHI]) and isfinite(values[S_THETA]))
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

    # -- events the process shells report (they report; the decision is here) ------------------
    def on_shell_event(self, event: str, t_sim: float, t_wall: float) -> str:
        """Act on an event a shell saw (`SHELL_EVENTS`); returns the line the shell may print
        (what the GCS was told, or "")."""
        st = self.status
        if event == "plant_lost":
            # The simulator is gone: EMERGENCY, sensors unhealthy, not armable. The shell keeps
            # the links beating a while; there is no vehicle left to fly.
            self.sensor_lost = True
            return ""
        if event == "thrust_cut":
            st.text(M.MAV_SEVERITY_CRITICAL, "Autopilot stalled: plant cut thrust")
            if st.flying and st.mode != Mode.LAND:  # the failsafe action: land
                self._set_mode(Mode.LAND, t_sim, t_wall)
            return "Autopilot stalled: plant cut thrust"
        if event == "output_invalid":
            # The shell holds the last finite command; the vehicle lands on it.
            text = f"Failsafe: controller output invalid at t = {t_sim:.3f} s, landing"
            st.text(M.MAV_SEVERITY_EMERGENCY, text[:50])
            if st.flying:
                self._set_mode(Mode.LAND, t_sim, t_wall)
            return text
        raise ValueError(f"unknown shell event {event!r} (known: {', '.join(SHELL_EVENTS)})")
