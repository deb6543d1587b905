"""Telemetry rates in simulation time, per link (MAV_CMD_SET_MESSAGE_INTERVAL, MAV_CMD_GET_MESSAGE_INTERVAL).

A stream is due when its interval of simulation time has passed, so at a speed factor of 10
the ground station sees ten times the wall-clock rate, and a paused simulation sends nothing
(like a stalled autopilot, which stops heartbeating).

Rates are kept per link, as PX4 keeps them per MAVLink instance: SET_MESSAGE_INTERVAL changes
the rate on the link the command came on only. A message whose rate no link changed goes out
once to every link (``None``); once a link has its own rate for it, the message is scheduled
per link: that link on its own interval, every other link on the default (each as
``(link, id)``). "Every other link" is the links the shell declared (`links`), or, if it
declared none, the links seen so far.
"""
from __future__ import annotations

import heapq
import math

from autopilot.mavlink.dialect import mavlink2 as M

__all__ = ["DEFAULT_RATES_HZ", "ONBOARD_RATES_HZ", "PX4_RATES_HZ", "TelemetryScheduler"]

DEFAULT_RATES_HZ = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 4.0,
    # Issue 14: what MAVSDK telemetry and QGC widgets wait for.
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    M.MAVLINK_MSG_ID_ODOMETRY: 10.0,
    M.MAVLINK_MSG_ID_HIGHRES_IMU: 10.0,
    M.MAVLINK_MSG_ID_SCALED_PRESSURE: 1.0,
    M.MAVLINK_MSG_ID_ALTITUDE: 1.0,
    M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 0.5,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 2.0,
    M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: 1.0,
    M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: 1.0,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 1.0,
    M.MAVLINK_MSG_ID_VIBRATION: 0.5,
    M.MAVLINK_MSG_ID_SCALED_IMU: 0.0,
    # Issue 20: off until asked (MAVSDK set_rate_ground_truth / set_rate_actuator_output_status).
    M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: 0.0,
    M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: 0.0,
}
"""Default stream rates [Hz of simulation time] (0: off until SET_MESSAGE_INTERVAL asks); every
id here can also be requested once with MAV_CMD_REQUEST_MESSAGE. MAVLINK.md compares them with
PX4's."""

PX4_RATES_HZ = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0, M.MAVLINK_MSG_ID_SYS_STATUS: 1.0, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 15.0, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1.0, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0, M.MAVLINK_MSG_ID_VFR_HUD: 4.0, M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5, M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 1.5,
    M.MAVLINK_MSG_ID_SCALED_PRESSURE: 1.0, M.MAVLINK_MSG_ID_ALTITUDE: 1.0, M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 0.5,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 2.0, M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: 1.0,
    M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: 1.0, M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 1.0,
    M.MAVLINK_MSG_ID_VIBRATION: 0.1,
}
"""PX4's rates on a GCS link in its "normal" mode (mavlink_main.cpp configure_streams_to_default),
for the table in MAVLINK.md. SYSTEM_TIME (1 Hz), ODOMETRY (30 Hz) and HIGHRES_IMU (50 Hz) PX4
streams on its onboard (API) link only; MISSION_CURRENT comes from its mission manager."""


ONBOARD_RATES_HZ = {
    M.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 30.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 10.0,
    M.MAVLINK_MSG_ID_ALTITUDE: 10.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 10.0,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
    M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: 10.0,
    M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: 10.0,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 10.0,
    M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 1.0,
}
"""PX4's onboard profile (mavlink_main.cpp, MAVLINK_MODE_ONBOARD, the mode of its API link
14540), for the streams quadpilot has: a link given it (`TelemetryScheduler.use_profile`)
sends these rates, the rest at `DEFAULT_RATES_HZ`. Kept below PX4's for the boundary budget
(PX4's full set doubled the cost of a boundary's telemetry): ATTITUDE 20 Hz (PX4: 100; MAVSDK's
attitude and the tester's clock come from ATTITUDE_QUATERNION, 50 as PX4), GLOBAL_POSITION_INT
30 (PX4: 50), HIGHRES_IMU and ODOMETRY 10 (PX4: 50, 30), GPS_RAW_INT 10 (PX4: every GNSS
sample). A client asks for more with SET_MESSAGE_INTERVAL."""


class TelemetryScheduler:
    """Which streams are due at a simulation time, and for which link.

    Parameters
    ----------
    rates_hz : dict, optional
        Message id -> default rate [Hz]; `DEFAULT_RATES_HZ` if omitted.

    Attributes
    ----------
    links : iterable of int or None
        The shell's link indices (None: unknown, the links seen in `seen` stand in).

    Notes
    -----
    `due` is called at every step boundary (100 Hz) but most calls have nothing due. The
    scheduler keeps a plan: the streams in the order the plain pass visits them (message ids in
    table order; per-link streams by link, as the set of links iterates) and a heap of their
    next due times. A call pops what is due, sends it in plan order and pushes it back one
    interval on; a call before the heap's top returns at once. The plan is rebuilt after any
    change (`set_interval`, `links`, a new link). What is sent, in what order, and the phases
    are the plain pass's at every call (tests/autopilot/mavlink/test_boundary.py checks that
    against the plain pass). A per-link stream disabled on one link (-1) was re-stamped with
    the call's time at every call (its phase when re-enabled): the plan remembers those
    streams and the last call's time, and stamps them when something changes.
    """

    def __init__(self, rates_hz: dict | None = None):
        rates = rates_hz or DEFAULT_RATES_HZ
        self.default_interval = {mid: (1.0 / r if r > 0 else math.inf) for mid, r in rates.items()}
        self.interval = dict(self.default_interval)
        """Message id -> interval [s] of the shared (every-link) stream."""
        self._next = {mid: 0.0 for mid in self.interval}
        self._link_interval: dict[int, dict[int, float]] = {}   # mid -> {link: interval}
        self._link_next: dict[tuple[int, int], float] = {}      # (mid, link) -> next due
        self._links = None
        self._seen: set[int] = set()
        self._link_set: set[int] | None = None                  # _all_links() as a set, cached
        self._heap: list[tuple] = []                            # (next due, plan order, link, mid, interval)
        self._stamped: list[tuple[int, int]] = []               # (mid, link) off on a link: stamped at each call
        self._dirty = True                                      # the plan needs rebuilding
        self._t_call = -math.inf                                # the last call's t_sim
        self._profile: dict[int, dict[int, float]] = {}         # link -> {mid: its default interval}

    @property
    def links(self):
        return self._links

    @links.setter
    def links(self, value) -> None:
        self._links = value
        self._changed()

    def _changed(self) -> None:
        """Before a change: stamp the disabled per-link streams as the plain pass would have
        at the last call, and have the plan rebuilt."""
        for key in self._stamped:
            self._link_next[key] = self._t_call
        self._stamped = []
        self._link_set = None
        self._dirty = True

    def known(self, msg_id: int) -> bool:
        return msg_id in self.default_interval

    def seen(self, link: int) -> None:
        """Note a link a message came in on."""
        if link not in self._seen:
            self._seen.add(link)
            self._changed()

    def all_links(self) -> list[int]:
        """The links the vehicle talks on (the shell's, else those heard from), sorted."""
        return sorted(self._all_links())

    def _all_links(self) -> set[int]:
        if self._link_set is None:
            # from the sorted list, as the plain pass built it: the same set iteration order
            self._link_set = set(sorted(set(self._links) if self._links is not None else self._seen))
        return self._link_set

    @staticmethod
    def _parse(interval_us: float, default: float) -> float | None:
        if not math.isfinite(interval_us):
            return None
        if interval_us == -1:
            return math.inf
        if interval_us == 0:
            return default
        if interval_us > 0:
            return interval_us * 1e-6
        return None

    def use_profile(self, link: int, rates_hz: dict) -> None:
        """Give `link` its own default rates (PX4's per-mode stream sets, e.g. the onboard
        profile of the API link): they are that link's rates until a SET_MESSAGE_INTERVAL,
        and what interval 0 restores there."""
        profile = self._profile.setdefault(link, {})
        for mid, hz in rates_hz.items():
            if mid in self.default_interval:
                profile[mid] = 1.0 / hz if hz > 0 else math.inf
                self.set_interval(mid, profile[mid] * 1e6 if hz > 0 else -1, 0.0, link)

    def set_interval(self, msg_id: int, interval_us: float, t_sim: float, link: int | None = None) -> bool:
        """SET_MESSAGE_INTERVAL semantics: -1 disables, 0 restores the default, > 0 sets [us].

        `link`: the link the command came on (its own rate); None changes the shared rate.
        Returns False for a message this vehicle does not stream (the caller NACKs it).
        """
        if msg_id not in self.default_interval:
            return False
        iv = self._parse(interval_us, self.default_interval[msg_id])
        if iv is None:
            return False
        self._changed()
        if link is None:
            self.interval[msg_id] = iv
            self._next[msg_id] = t_sim
            return True
        self.seen(link)
        per = self._link_interval.setdefault(msg_id, {})
        if interval_us == 0 and msg_id in self._profile.get(link, {}):
            per[link] = self._profile[link][msg_id]     # the link's own default
        elif interval_us == 0:
            per.pop(link, None)
            if not per:
                del self._link_interval[msg_id]
                self._next[msg_id] = t_sim
        else:
            per[link] = iv
        self._link_next[(msg_id, link)] = t_sim
        return True

    def interval_us(self, msg_id: int, link: int | None = None) -> int:
        """GET_MESSAGE_INTERVAL: the interval on `link` [us], -1 disabled, 0 not available."""
        if msg_id not in self.interval:
            return 0
        iv = self._link_interval.get(msg_id, {}).get(link, self.interval[msg_id])
        return -1 if math.isinf(iv) else int(round(iv * 1e6))

    def _rebuild(self) -> None:
        """The plan and its heap from the schedule's state (the plain pass's visit order)."""
        heap, stamped, order = [], [], 0
        for mid, t_next in self._next.items():
            per = self._link_interval.get(mid)
            if per is None:
                if t_next < math.inf:     # an infinite interval fires once: marks the stream off
                    heap.append((t_next, order, None, mid, self.interval[mid]))
                order += 1
                continue
            for link in self._all_links().union(per):
                key = (mid, link)
                iv = per.get(link, self.interval[mid])
                t_l = self._link_next.get(key, t_next)  # a link new to the per-link stream keeps the phase
                if math.isinf(iv):
                    stamped.append(key)
                elif t_l < math.inf:
                    heap.append((t_l, order, link, mid, iv))
                order += 1
        heapq.heapify(heap)
        self._heap, self._stamped, self._dirty = heap, stamped, False

    def due(self, t_sim: float) -> list[tuple[int | None, int]]:
        """(link or None, id) of the streams due at t_sim [s]; each is rescheduled one interval
        on (or from t_sim if it fell behind by more than an interval, so no bursts after a pause)."""
        self._t_call = t_sim
        if self._dirty:
            self._rebuild()
        heap = self._heap
        if not heap or heap[0][0] > t_sim:
            return []
        fired = []
        while heap and heap[0][0] <= t_sim:
            fired.append(heapq.heappop(heap))
        fired.sort(key=_plan_order)
        out = []
        for t_next, order, link, mid, iv in fired:
            if iv == math.inf:
                self._next[mid] = math.inf
                continue
            out.append((link, mid))
            t_next += iv
            if t_next <= t_sim:
                t_next = t_sim + iv
            if link is None:
                self._next[mid] = t_next
            else:
                self._link_next[(mid, link)] = t_next
            heapq.heappush(heap, (t_next, order, link, mid, iv))
        return out


def _plan_order(entry: tuple) -> int:
    return entry[1]
