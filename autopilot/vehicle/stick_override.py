"""Stick override (pure): moving the MANUAL_CONTROL sticks takes over from an auto mode.

As PX4 for a multicopter (COM_RC_OVERRIDE, COM_RC_STICK_OV):

* **Movement, not deflection** (PX4's manual_control ``MovingDiff``): each stick's rate of change
  [full travel / s] between two MANUAL_CONTROL messages (simulation time), low-passed with a
  0.1 s time constant (AlphaFilter, alpha = dt / (dt + 0.1)). The sticks move when one of them
  (x, y, r, or the zero-centred throttle) exceeds COM_RC_STICK_OV % per second. A ramp at rate
  r reaches r (1 - (1 - alpha)^n) after n steps, so one slower than the threshold never does;
  a stick held off centre does not move.
* **Where** (PX4's commander manual_control_check): armed, in a mode not flown on the sticks;
  an auto mode (mission, hold, return, land, take-off; not follow target, whose sticks adjust
  the follow, as PX4) with COM_RC_OVERRIDE bit 0,
  offboard with bit 1. The vehicle switches to POSCTL (ALTCTL without a position estimate) and
  says "Pilot took over using sticks".
* **Failsafe actions** (PX4's failsafe framework, getSelectedAction): a failsafe's return or
  landing (after the COM_FAIL_ACT_T hold) is taken over the same way. Not during that hold (PX4
  allows only a mode switch then), and not when COM_FAIL_ACT_T is 0.1 s or less (PX4 then allows
  the user takeover by mode switch only), nor a geofence breach's Hold, Return or Land while
  the breach lasts (a mode switch ends it; a Go-to from outside flies until back inside; as
  PX4's geofence tests fly: the pilot's sticks centred after the breach keep the action). A
  flight termination is never taken over (the vehicle
  is no longer flying). PX4's other exception, the critical-battery reaction, has no counterpart
  here (the battery model has no failsafe).

`StickMotion.update` runs on every MANUAL_CONTROL; the commander calls `StickOverride.check`
every boundary, which looks at each message's movement once (PX4's commander acts on each new
manual-control set-point: rates left over from the last message are no movement).
"""
from __future__ import annotations

import math

from autopilot import parameters as P
from autopilot.mavlink.dialect import PX4_MAIN_AUTO, Mode
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.vehicle.failsafe_delay import MIN_DELAY_S

__all__ = ["StickMotion", "StickOverride", "RATE_TIME_CONSTANT_S", "TAKEOVER_TEXT"]

RATE_TIME_CONSTANT_S = 0.1
"""Time constant [s] of the stick-rate low-pass (PX4's MovingDiff)."""
TAKEOVER_TEXT = "Pilot took over using sticks"
"""PX4's message (commander_rc_override / failsafe_rc_override)."""
_BIT_AUTO, _BIT_OFFBOARD = 1, 2


class StickMotion:
    """The low-passed rate of change of each stick [full travel / s] (PX4's MovingDiff).

    Attributes
    ----------
    rates : list of 4 float
        The filtered rates of x, y, throttle and r.
    fresh : bool
        A message updated the rates since the commander last looked (`take_moving`).
    """

    def __init__(self):
        self.rates = [0.0, 0.0, 0.0, 0.0]
        self.fresh = False
        self._last: tuple | None = None
        self._t_last: float | None = None

    def update(self, sticks, t: float) -> None:
        """A MANUAL_CONTROL's `sticks` (each in [-1, 1]) at simulation time `t` [s]; a message
        at the same time as the last (or a non-finite one) is ignored, as PX4 ignores dt ~ 0."""
        if not all(math.isfinite(s) for s in sticks):
            return
        if self._t_last is not None:
            dt = t - self._t_last
            if dt < 1e-6:
                return
            alpha = dt / (dt + RATE_TIME_CONSTANT_S)
            for i, (s, last) in enumerate(zip(sticks, self._last)):
                self.rates[i] += alpha * ((s - last) / dt - self.rates[i])
        self._last, self._t_last = tuple(sticks), t
        self.fresh = True

    def moving(self, threshold: float) -> bool:
        """Some stick moves faster than `threshold` [full travel / s]."""
        return any(abs(r) > threshold for r in self.rates)

    def take_moving(self, threshold: float) -> bool:
        """`moving`, once per message: PX4's commander looks at each new manual-control set-point
        only (no message: the last rates are stale, not a movement)."""
        fresh, self.fresh = self.fresh, False
        return fresh and self.moving(threshold)


class StickOverride:
    """Whether and how the sticks take over from an auto mode or a failsafe action.

    Parameters
    ----------
    params : ParameterRegistry
    status : VehicleStatus
    manual : ManualControl
        Its `motion` (`StickMotion`) and link.
    failsafes : Failsafes
        The failsafe hold and action (`delay`) and the estimate's mode refusals.
    set_mode : callable
        ``set_mode(mode, t_sim, t_wall) -> (MAV_RESULT, reason)``: a user's mode change
        (`Commander.set_mode`).

    Attributes
    ----------
    takeovers : list of (float, Mode, Mode)
        Every takeover: (time [s], mode left, mode entered).
    """

    def __init__(self, params, status, manual, failsafes, set_mode):
        self.params = params
        self.status = status
        self.manual = manual
        self.failsafes = failsafes
        self._set_mode = set_mode
        self.takeovers: list[tuple[float, Mode, Mode]] = []

    def enabled(self, mode: Mode) -> bool:
        """COM_RC_OVERRIDE lets the sticks take over from `mode`."""
        bits = self.params.get_int(P.COM_RC_OVERRIDE)
        if mode.manual or mode in (Mode.POSCTL, Mode.ALTCTL):
            return False   # flown on the sticks already
        if mode == Mode.OFFBOARD:
            return bool(bits & _BIT_OFFBOARD)
        # PX4's auto modes (flag_control_auto_enabled); follow target is not one: its sticks
        # adjust the follow (PX4's RC adjustment, control_mode.cpp)
        return mode.value[0] == PX4_MAIN_AUTO and mode != Mode.FOLLOW_TARGET and bool(bits & _BIT_AUTO)

    def _failsafe_allows(self) -> bool:
        """PX4's user takeover of a failsafe: not during COM_FAIL_ACT_T's hold, and only by a mode
        switch when that hold is off."""
        delay, fs = self.failsafes.delay, self.failsafes
        if fs.terminated or fs.fence_failsafe or delay.pending is not None:
            return False
        return delay.active is None or self.params[P.COM_FAIL_ACT_T] > P.float32(MIN_DELAY_S)

    def on_arm(self) -> None:
        """Arming: the sticks' movement so far was a disarmed vehicle's (the override looks only
        while armed), so the next boundary does not judge the last disarmed message."""
        self.manual.motion.fresh = False

    def check(self, t: float, t_wall: float | None) -> bool:
        """Every boundary at `t` [s], armed: take over if the sticks move; True if they did."""
        st, manual = self.status, self.manual
        moving = manual.motion.take_moving(0.01 * self.params[P.COM_RC_STICK_OV])
        if not moving or not st.armed or manual.lost or not self.enabled(st.mode):
            return False
        if not self._failsafe_allows():
            return False
        estimate = self.failsafes.estimate
        target = next((m for m in (Mode.POSCTL, Mode.ALTCTL) if not estimate.refusal(m)), None)
        if target is None:
            return False   # no height either: the failsafe's descent goes on (PX4: Descend)
        previous = st.mode
        result, _why = self._set_mode(target, t, t if t_wall is None else t_wall)
        if result != M.MAV_RESULT_ACCEPTED:
            return False
        st.text(M.MAV_SEVERITY_INFO, TAKEOVER_TEXT)
        self.takeovers.append((t, previous, target))
        return True
