"""PX4's health and arming check report over the events protocol (pure).

PX4's commander re-runs its health and arming checks and reports the result as events
(``HealthAndArmingChecks/Common.cpp``, ``Report::report``), which MAVSDK's Events plugin
(``get_health_and_arming_checks_report``) and QGroundControl's arming-check panel decode with
libevents' ``HealthAndArmingChecks`` parser. A report is, in this order:

1. ``commander_arming_check_summary`` (chunk 0; the health components with an arming-check
   error or warning; the mode groups that can arm; those that can run);
2. one ``commander_arming_check_failed`` per failing check: the mode groups it blocks, the
   index of its health component (bit index in ``health_component_t``, 0 = none) and its
   reason (``arming_check_t``);
3. ``commander_health_summary`` (chunk 0; the components present, in error, in warning).

A mode group is one PX4 nav_state (bit ``1 << nav_state``); the metadata names the
custom_mode of each (``navigation_mode_groups``), so a client knows the current mode's group.
The checks are the commander's pre-arm checks (`Commander.prearm_failures`), asked for every
mode: a check that fails in every mode blocks them all, "no mission" only Mission.

When (PX4's): on MAV_CMD_RUN_PREARM_CHECKS (:meth:`HealthReport.request`, a forced report)
and when the result changed, at most every :data:`MIN_INTERVAL_S`; an unchanged result is not
sent again. The checks are evaluated every :data:`CHECK_PERIOD_S` of simulation time, and a
forced report waits :data:`FORCED_MIN_INTERVAL_S` after the last one, so neither the checks'
cost nor the events sent grow with what arrives from outside.

quadpilot runs arming checks only (no health monitoring): the health error and warning bits
are 0; present are the sensors the plant publishes (IMU, mag, baro, GNSS).
"""
from __future__ import annotations

from dataclasses import dataclass

from autopilot.mavlink.dialect import Mode
from autopilot.mavlink.event_catalog import ARMING_REASONS, ENUMS
from autopilot.mavlink.events import CAPACITY

__all__ = ["HealthReport", "Report", "component_of", "MIN_INTERVAL_S", "CHECK_PERIOD_S",
           "FORCED_MIN_INTERVAL_S", "MAX_PROBLEMS"]

MIN_INTERVAL_S = 2.0
"""Shortest time between two reports of a changed result [s] (PX4's Report min_reporting_interval)."""
CHECK_PERIOD_S = 0.5
"""Period of the checks' evaluation [s] (simulation time)."""
FORCED_MIN_INTERVAL_S = 0.5
"""Shortest time between a report and a forced one [s] (a RUN_PREARM_CHECKS flood costs one report
per this)."""
MAX_PROBLEMS = CAPACITY - 2
"""Most problem events in one report: the report fits the event buffer (PX4: its uORB queue - 2)."""

_HEALTH = ENUMS["health_component_t"]
_BIT = {name: value for value, (name, _) in _HEALTH.entries.items()}
_SENSORS = _BIT["accel"] | _BIT["gyro"] | _BIT["magnetometer"] | _BIT["absolute_pressure"] | _BIT["gps"]

# arming_check_t entry -> health component it belongs to
_COMPONENT = {
    "no_sensor_data": "system", "sensor_data_lost": "system",
    "no_mission": "mission", "mission_rejected": "mission",
    "no_local_position": "local_position_estimate", "no_altitude": "local_position_estimate",
    "ekf_not_aligned": "attitude_estimate", "no_position_estimate": "gps",
    "no_height_estimate": "absolute_pressure", "no_heading_estimate": "magnetometer",
    "controller_not_built": "attitude_controller",
}
_NOT_A_CHECK = "vehicle not landed"   # a state, not a check: armed in the air (PX4 reports no such check)


def component_of(reason: str) -> tuple[str, str]:
    """A pre-arm refusal's text -> (arming_check_t entry, health_component_t entry)."""
    entry = ARMING_REASONS.get(reason)
    if entry is None:
        entry = "mission_rejected" if reason.startswith("Mission rejected") else "controller_not_built"
    return entry, _COMPONENT.get(entry, "none")


def _group(mode: Mode) -> int:
    return 1 << mode.nav_state


@dataclass(frozen=True)
class Report:
    """One evaluation: what the three kinds of events carry."""

    can_arm: int                              # navigation_mode_group_t
    can_run: int
    error: int                                # health_component_t: arming-check errors
    problems: tuple[tuple[str, str, int], ...]   # (arming_check_t entry, component, modes), first seen first
    is_present: int


class HealthReport:
    """PX4's health and arming check reporting for one vehicle.

    Parameters
    ----------
    commander : autopilot.vehicle.commander.Commander
        Its `prearm_failures_by_mode(t, modes)` are the checks.
    status : autopilot.vehicle.vehicle_status.VehicleStatus
        Where the events go (`VehicleStatus.event`).

    Attributes
    ----------
    reports : int
        Reports sent.
    """

    def __init__(self, commander, status):
        self.commander = commander
        self.status = status
        self.reports = 0
        self._reported: Report | None = None
        self._t_reported = -1e9
        self._t_checked = -1e9
        self._forced = False

    def request(self) -> None:
        """MAV_CMD_RUN_PREARM_CHECKS: re-run the checks and report, changed or not."""
        self._forced = True

    def evaluate(self, t: float) -> Report:
        """The checks for every mode at simulation time t [s]."""
        st = self.status
        problems: dict[tuple[str, str], int] = {}
        can_arm = can_run = 0
        for mode, failures in zip(Mode, self.commander.prearm_failures_by_mode(t, Mode)):
            reasons = [r for r in failures if r != _NOT_A_CHECK]
            if not reasons:
                can_arm |= _group(mode)
            if not self.commander.failsafes.estimate.refusal(mode):   # PX4: the mode's requirements
                can_run |= _group(mode)
            for reason in reasons:
                key = component_of(reason)
                problems[key] = problems.get(key, 0) | _group(mode)
        error = 0
        for _entry, component in problems:
            error |= _BIT[component]
        present = _SENSORS if (st.sensors.present or st.sample is not None) else 0
        return Report(can_arm, can_run, error, tuple((e, c, m) for (e, c), m in problems.items()),
                      present | _BIT["system"])

    def update(self, t: float) -> None:
        """At every boundary: evaluate when due, report when forced or changed (bounded)."""
        since = t - self._t_reported
        forced = self._forced and since >= FORCED_MIN_INTERVAL_S
        if not forced and t - self._t_checked < CHECK_PERIOD_S:
            return
        self._t_checked = t
        report = self.evaluate(t)
        if forced or (report != self._reported and since >= MIN_INTERVAL_S):
            self._send(report)
            self._reported, self._t_reported, self._forced = report, t, False

    def _send(self, r: Report) -> None:
        ev = self.status.event
        ev("commander_arming_check_summary", 0, r.error, 0, r.can_arm, r.can_run)
        for entry, component, modes in r.problems[:MAX_PROBLEMS]:
            index = _BIT[component].bit_length() - 1
            ev("commander_arming_check_failed", modes, index, entry)
        ev("commander_health_summary", 0, r.is_present, 0, 0)
        self.reports += 1
