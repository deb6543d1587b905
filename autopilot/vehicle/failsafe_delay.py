"""The failsafe action delay (pure): COM_FAIL_ACT_T's hold before a failsafe returns or lands.

As PX4's commander failsafe framework (``failsafe/framework.cpp``: checkFailsafe,
getSelectedAction, clearDelayIfNeeded, updateStartDelay, notifyUser; ``failsafe.cpp`` for which
failsafe takes which action; COM_FAIL_ACT_T: 5 s, 0-25 s):

* **Delayed.** A failsafe whose action is Return or Land first holds (AUTO.LOITER) for
  COM_FAIL_ACT_T, then acts, so that a user can take over in the meantime: the GCS link loss
  (NAV_DLL_ACT 2, 3), the manual-control loss (NAV_RCL_ACT 2, 3) and a geofence breach
  (GF_ACTION 3, 5). PX4 delays every action its checks add with user takeover "auto" (the
  default) that is beyond Hold and is neither Disarm nor Terminate.
* **At once.** COM_FAIL_ACT_T at most 0.1 s (PX4's threshold); a Hold (NAV_DLL_ACT 1,
  NAV_RCL_ACT 1, GF_ACTION 2) and a flight termination (GF_ACTION 4, the attitude failure);
  the mode fallbacks (the offboard loss COM_OBL_ACT, the estimate's fallbacks in
  `estimate_failsafe`: PX4 adds them with user takeover "always"), the sensor loss and a
  shell's report (the landings those fly cannot wait); a failsafe while a failsafe's Return or
  Land is flown (PX4: "already in failsafe"); and when Hold cannot run (no position estimate,
  PX4's modeCanRun of AUTO_LOITER). A Return asked for in RTL or LAND, or a Land in LAND, does
  nothing (PX4: "already in RTL", "already landing"; PX4 would hold and land again).
* **During the hold** a second delayed failsafe takes the worse action (Land over Return) and
  keeps the running delay. The action is taken when the delay ends, even if the condition
  cleared meanwhile (PX4's clear condition "on mode change or disarm"). A mode the user selects
  (a mode switch, a go-to) ends the hold without the action: PX4's user takeover.
* **A condition that comes and goes** gets its action all the same: the delay a hold starts
  with shrinks by the time spent holding and grows back at a quarter of the time outside a
  hold, up to COM_FAIL_ACT_T; a change of COM_FAIL_ACT_T restores it (PX4's updateStartDelay).
* **Texts** (PX4's mavlink_log_critical): "Failsafe activated: entering Hold for N seconds"
  (N the delay rounded) when the hold starts; "Failsafe activated" when the action is taken.

All on simulation time, advanced by `update` every boundary.
"""
from __future__ import annotations

from autopilot import parameters as P
from autopilot.mavlink.dialect import Mode
from autopilot.mavlink.dialect import mavlink2 as M

__all__ = ["FailsafeDelay", "DELAYED_ACTIONS", "MIN_DELAY_S"]

DELAYED_ACTIONS = (Mode.RTL, Mode.LAND)
"""Failsafe actions held back by COM_FAIL_ACT_T, least severe first (PX4's Action order)."""
MIN_DELAY_S = 0.1
"""COM_FAIL_ACT_T at or below this: no hold (PX4's framework)."""


class FailsafeDelay:
    """The hold before a failsafe's Return or Land, and that action.

    Parameters
    ----------
    params : ParameterRegistry
    status : VehicleStatus
    enter : callable
        ``enter(mode, t)``: the commander enters a mode with its action (`Commander.enter`).
    hold_available : callable
        ``hold_available() -> bool``: AUTO.LOITER can run now (the position estimate is valid).

    Attributes
    ----------
    pending : Mode or None
        The action held back (RTL or LAND), None when no hold runs.
    t_action : float or None
        When the held-back action is taken [s of simulation time].
    active : Mode or None
        The failsafe action being flown (RTL or LAND) until the user selects a mode or the
        vehicle disarms: a failsafe meanwhile acts at once.
    holds : list of (float, float, Mode)
        Every hold started: (start, action time [s], action), in order.
    """

    def __init__(self, params, status, enter, hold_available):
        self.params = params
        self.status = status
        self._enter = enter
        self._hold_available = hold_available
        self.pending: Mode | None = None
        self.t_action: float | None = None
        self.active: Mode | None = None
        self.holds: list[tuple[float, float, Mode]] = []
        self._configured = params[P.COM_FAIL_ACT_T]
        self._start_delay = self._configured
        self._t_last: float | None = None

    def act(self, mode: Mode, t: float) -> None:
        """A failsafe asks for `mode` (RTL or LAND) at time `t` [s]: hold first, or act now."""
        st = self.status
        if mode not in DELAYED_ACTIONS:
            raise ValueError(f"{mode} is not a delayed failsafe action ({DELAYED_ACTIONS})")
        if st.mode == mode or (mode == Mode.RTL and st.mode == Mode.LAND):
            return   # already flying it, or landing already
        if self.pending is not None:
            self.pending = max(self.pending, mode, key=DELAYED_ACTIONS.index)
            return
        # compared in float32, as PX4 compares its float parameter with 0.1f (0.1 itself: at once)
        delay = self._start_delay if self.params[P.COM_FAIL_ACT_T] > P.float32(MIN_DELAY_S) else 0.0
        if delay <= 0.0 or self.active is not None or not self._hold_available():
            self._take(mode, t)
            return
        self.pending, self.t_action = mode, t + delay
        self.holds.append((t, self.t_action, mode))
        st.text(M.MAV_SEVERITY_CRITICAL, f"Failsafe activated: entering Hold for {int(delay + 0.5)} seconds")
        self._enter(Mode.LOITER, t)

    def _take(self, mode: Mode, t: float) -> None:
        self.status.text(M.MAV_SEVERITY_CRITICAL, "Failsafe activated")
        self.active = mode
        self._enter(mode, t)

    def on_user_mode(self) -> None:
        """The user selected a mode: a hold ends without its action, a failsafe action is over."""
        self.pending = self.t_action = None
        self.active = None

    def update(self, t: float) -> None:
        """Every boundary at `t` [s]: the start delay's bookkeeping, the held-back action when due."""
        dt = 0.0 if self._t_last is None else max(t - self._t_last, 0.0)
        self._t_last = t
        configured = self.params[P.COM_FAIL_ACT_T]
        if configured != self._configured:
            self._configured = self._start_delay = configured
        elif self.pending is not None:
            self._start_delay = max(self._start_delay - dt, 0.0)
        else:
            self._start_delay = min(self._start_delay + dt / 4.0, configured)
        if not self.status.armed:
            self.pending = self.t_action = self.active = None
            return
        if self.pending is not None and t >= self.t_action - 1e-9:
            mode = self.pending
            self.pending = self.t_action = None
            self._take(mode, t)
