"""Failsafes on estimate loss (pure): what the commander does when position or height is lost.

As PX4's commander (v1.15: HealthAndArmingChecks/estimatorCheck.cpp, ModeUtil/mode_requirements.cpp,
failsafe/failsafe.cpp and framework.cpp), on the flags of `VehicleStatus.estimate_validity`
(the estimator's, or the fallback `estimate_validity.from_sensor_health`):

* **Validity with hysteresis.** The local position counts as lost once xy_valid has been False
  for COM_POS_FS_DELAY, and as regained once it has been True for 1 s (checkPosVelValidity's
  probation); the height the same on z_valid.
* **Mode requirements.** MISSION, LOITER, RTL, TAKEOFF, POSCTL, LAND and OFFBOARD (whose targets
  are positions and velocities here) need the local position; every mode needs the height
  but PX4's DESCEND.
* **Fallback** (a mode that cannot run any more): POSCTL -> ALTCTL with COM_POSCTL_NAVL 0 (and
  the height valid); every other case -> RTL, Land, Descend, the first that can run (PX4's
  order): without position that is Descend, PX4's blind landing, which PX4 reports as
  AUTO.LAND: a landing straight down from where the vehicle is. Each with PX4's texts: the
  mode check's reason ("No valid local position estimate") and "Failsafe activated: ...".
* **Regained.** PX4's mode fallback ends with its cause: the vehicle returns to the mode it had
  (a mission continues at its current item). A mode the user selects meanwhile ends it too,
  and a mode that cannot run now is refused with the reason (`refusal`).
* **Sensors.** The fused sensors' failures are said as PX4 says them: "GNSS data fusion stopped"
  / "started" (commander, armed), "BARO #0 failed:  TIMEOUT!" or "... STALE!", "Gyro #0 fail:
  TIMEOUT!" or "Accel #0 fail:  STALE!" (the sensors module's voters, EMERGENCY), and the height
  reference (EKF2_HGT_REF) falling back to the other source. Mag or baro lost with GNSS fine: no
  failsafe, the vehicle flies on (PX4's test_multicopter_failsafe.py). A gyro or accelerometer
  lost stops the EKF (no IMU window): position and height go invalid together, so Descend.
"""
from __future__ import annotations

from autopilot import parameters as P
from autopilot.mavlink.dialect import Mode
from autopilot.mavlink.dialect import mavlink2 as M
from quadwire import signals as sig

__all__ = ["EstimateFailsafe", "NEEDS_POSITION", "PROBATION_S", "NO_POSITION", "NO_HEIGHT"]

NEEDS_POSITION = frozenset({Mode.MISSION, Mode.LOITER, Mode.RTL, Mode.TAKEOFF, Mode.POSCTL, Mode.LAND,
                            Mode.OFFBOARD, Mode.FOLLOW_TARGET})
"""Modes that need the local position (PX4's mode_req_local_position and _relaxed)."""
PROBATION_S = 1.0
"""A lost estimate counts as regained once valid this long [s] (PX4's checkPosVelValidity)."""
NO_POSITION = "No valid local position estimate"
NO_HEIGHT = "No valid altitude estimate"
_FAILED = {sig.VALID_BARO: "BARO #0 failed", sig.VALID_MAG: "MAG #0 failed",
           sig.VALID_GYRO: "Gyro #0 fail", sig.VALID_ACCEL: "Accel #0 fail"}
"""The start of each sensor's failure text, as PX4 words it (vehicle_air_data and
vehicle_magnetometer: "BARO #0 failed: ..."; the IMU voter, voted_sensors_update: "Accel #0
fail: ...")."""
FAILED_TEXT_EVERY_S = 3.0
"""A sensor's failure is said at most this often [s] (PX4's sensors module: an intermittent
sensor fails again and again)."""
_HEIGHT_SOURCE = {0: (sig.VALID_BARO, "baro"), 1: (sig.VALID_GNSS, "GNSS")}


class _Hysteresis:
    """A validity flag as the commander takes it: lost after `delay` [s] invalid, regained after
    PROBATION_S valid."""

    def __init__(self):
        self.ok = True
        self._since = None   # time the raw flag last differed from `ok`

    def update(self, raw: bool, t: float, delay: float) -> bool:
        if raw == self.ok:
            self._since = None
        else:
            if self._since is None:
                self._since = t
            if t - self._since >= (PROBATION_S if raw else delay):
                self.ok = raw
                self._since = None
        return self.ok


class EstimateFailsafe:
    """Position and height loss, and the fused sensors' failures, for one vehicle.

    Parameters
    ----------
    params : ParameterRegistry
    status : VehicleStatus
    enter : callable
        ``enter(mode, t)``: the commander enters a mode with its action (LAND: the navigator's
        landing, which is the descent).
    failsafe_events : list of str, optional
        The commander's list of failsafes: "position_lost" and "height_lost" are added to it too.

    Attributes
    ----------
    position_ok, height_ok : bool
        The local position and the height as the commander takes them (hysteresis applied).
    intended : Mode or None
        The mode the vehicle had when a fallback took over (None: no fallback active).
    descending : bool
        The fallback is PX4's Descend (mode LAND, a landing straight down).
    events : list of str
        "position_lost", "height_lost", "estimate_regained", in order.
    """

    def __init__(self, params, status, enter, failsafe_events=None):
        self.params = params
        self._failsafe_events = failsafe_events if failsafe_events is not None else []
        self.status = status
        self._enter = enter
        self._position = _Hysteresis()
        self._height = _Hysteresis()
        self.intended: Mode | None = None
        self.descending = False
        self.events: list[str] = []
        self._rejected = 0
        self._healthy = {bit: True for bit in _FAILED}
        self._t_said = {bit: -FAILED_TEXT_EVERY_S for bit in _FAILED}

    @property
    def position_ok(self) -> bool:
        return self._position.ok

    @property
    def height_ok(self) -> bool:
        return self._height.ok

    def can_run(self, mode: Mode) -> bool:
        """Whether `mode` has the estimate it needs now (PX4's modeCanRun)."""
        return self.height_ok and (self.position_ok or mode not in NEEDS_POSITION)

    def refusal(self, mode: Mode) -> str:
        """Why `mode` cannot be entered (or armed in) now, "" if it can."""
        if not self.height_ok:
            return NO_HEIGHT
        if not self.position_ok and mode in NEEDS_POSITION:
            return NO_POSITION
        return ""

    def on_user_mode(self) -> None:
        """The user selected a mode: a fallback ends (PX4's user takeover)."""
        self.intended = None
        self.descending = False

    # -- every boundary --------------------------------------------------------------------------
    def check(self, t: float) -> None:
        st = self.status
        v = st.estimate_validity
        self._report_sensors(t, v.rejected_sensors)
        delay = self.params[P.COM_POS_FS_DELAY]
        had_position, had_height = self.position_ok, self.height_ok
        self._position.update(v.xy_valid and v.v_xy_valid, t, delay)
        self._height.update(v.z_valid and v.v_z_valid, t, delay)
        if not st.armed:
            self.intended = None
            self.descending = False
            return
        if not st.flying:
            return
        if had_height and not self.height_ok:
            self._lost("height_lost", NO_HEIGHT)
        elif had_position and not self.position_ok and st.mode in NEEDS_POSITION and not self.descending:
            self._lost("position_lost", NO_POSITION)
        if not self.can_run(st.mode) and not self.descending:
            self._fall_back(t)
        elif self.intended is not None and self.can_run(self.intended):
            self._regained(t)

    def _lost(self, event: str, text: str) -> None:
        self.events.append(event)
        self._failsafe_events.append(event)
        self.status.text(M.MAV_SEVERITY_CRITICAL, text)

    def _fall_back(self, t: float) -> None:
        """PX4's checkModeFallback and getSelectedAction for the current mode."""
        st = self.status
        if self.intended is None:
            self.intended = st.mode
        if st.mode == Mode.POSCTL and self.params.get_int(P.COM_POSCTL_NAVL) == 0 and self.can_run(Mode.ALTCTL):
            st.text(M.MAV_SEVERITY_CRITICAL, "Failsafe activated: switching to Altitude")
            st.event("commander_failsafe_enter_autopilot_disengaged", self.intended.custom_mode, "fallback_altctrl")
            self._enter(Mode.ALTCTL, t)
            return
        # PX4 tries RTL, then Land, then Descend; RTL and Land need the position and the height,
        # one of which is lost here (or the current mode could run): Descend.
        st.text(M.MAV_SEVERITY_CRITICAL, "Failsafe activated: switching to Descend")
        st.event("commander_failsafe_enter_autopilot_disengaged", self.intended.custom_mode, "descend")
        self._enter(Mode.LAND, t)   # PX4's DESCEND is AUTO.LAND on the wire
        self.descending = True

    def _regained(self, t: float) -> None:
        mode, self.intended = self.intended, None
        self.descending = False
        self.events.append("estimate_regained")
        self.status.text(M.MAV_SEVERITY_INFO, f"Estimate regained: back to {mode.display_name}")
        if mode != self.status.mode:
            self._enter(mode, t)

    # -- the fused sensors' failures, as PX4's sensors module and commander say them --------------
    def _report_sensors(self, t: float, rejected: int) -> None:
        st = self.status
        gps = M.MAV_SYS_STATUS_SENSOR_GPS
        if st.armed and (rejected ^ self._rejected) & gps:
            if rejected & gps:
                st.text(M.MAV_SEVERITY_WARNING, "GNSS data fusion stopped")
                self._report_height_source(sig.VALID_GNSS, t)
            else:
                st.text(M.MAV_SEVERITY_INFO, "GNSS data fusion started")
        readings = st.sensors
        if readings.present:
            for bit, name in _FAILED.items():
                healthy = readings.healthy(bit, t)
                if self._healthy[bit] and not healthy:
                    if t - self._t_said[bit] > FAILED_TEXT_EVERY_S:
                        why = "STALE" if readings.stale(bit) else "TIMEOUT"
                        st.text(M.MAV_SEVERITY_EMERGENCY, f"{name}:  {why}!")
                        self._t_said[bit] = t
                        self._report_height_source(bit, t)
                self._healthy[bit] = healthy
        self._rejected = rejected

    def _report_height_source(self, failed_bit: int, t: float) -> None:
        """The height reference (EKF2_HGT_REF) failed: the estimate goes on with the other source."""
        ref = self.params.get_int(P.EKF2_HGT_REF)
        bit, name = _HEIGHT_SOURCE[ref]
        other_bit, other = _HEIGHT_SOURCE[1 - ref]
        if failed_bit == bit and self.status.sensors.healthy(other_bit, t):
            self.status.text(M.MAV_SEVERITY_WARNING, f"Height reference {name} lost: using {other} height")
