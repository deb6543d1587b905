"""Helpers for the MAVLink tests: messages as a ground station would send them, and a driver
for the socket-free simulation."""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.parameters import ParameterRegistry
from gcs_tools.standalone import make_simulation

M = mavlink2


class Gcs:
    """Packs messages with a GCS's ids and parses them back, as the endpoint would."""

    def __init__(self, sysid: int = 255, compid: int = 190):
        self.tx = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.rx = M.MAVLink(None, srcSystem=1, srcComponent=1)

    def wire(self, msg):
        buf = msg.pack(self.tx)
        self.tx.seq = (self.tx.seq + 1) % 256
        return self.rx.parse_buffer(buf)[0]


class Driver:
    """Socket-free flight: the simulation stepped in 10 ms chunks with a fake wall clock that
    runs `speed` times slower than simulation time."""

    def __init__(self, params: dict | None = None, speed: float = 10.0, **sim_kwargs):
        overrides = {"QP_CTRL": 1}
        overrides.update(params or {})
        self.sim = make_simulation(ParameterRegistry(overrides=overrides), **sim_kwargs)
        self.vehicle = self.sim.vehicle
        self.gcs = Gcs()
        self.speed = speed
        self.out = []        # every outgoing message (replies and telemetry)
        self._by_type, self._indexed, self._tail = {}, 0, None   # of_type's index of `out`
        self.wall_offset = 0.0
        self._last_hb = -1e9

    @property
    def t(self) -> float:
        return self.sim.t

    @property
    def t_wall(self) -> float:
        return self.sim.t / self.speed + self.wall_offset

    @property
    def true_position(self) -> tuple[float, float, float]:
        """The plant's exact position (core frame) [m]: where the vehicle is, whatever it flies
        on (`vehicle.position` is the estimate flown on, the EKF's by default)."""
        x = self.sim.plant.state
        return float(x[0]), float(x[1]), float(x[2])

    @property
    def true_velocity(self) -> tuple[float, float, float]:
        """The plant's exact velocity (core frame) [m/s]."""
        x = self.sim.plant.state
        return float(x[3]), float(x[4]), float(x[5])

    def send(self, msg):
        replies = self.sim.handle(self.gcs.wire(msg), self.t_wall)
        self.out.extend(replies)
        return replies

    def command(self, cmd, *params, **kw):
        p = list(params) + [0.0] * (7 - len(params))
        return self.send(M.MAVLink_command_long_message(1, 1, cmd, 0, *p))

    def run(self, seconds: float, heartbeat: bool = True):
        """Advance `seconds` of simulation time, polling every 10 ms (a GCS heartbeat every
        second of wall-clock time if `heartbeat`)."""
        n = int(round(seconds / 0.01))
        for i in range(n):
            self.sim.run_steps(10)
            if heartbeat and self.t_wall - self._last_hb >= 1.0:
                self._last_hb = self.t_wall
                self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
            self.out.extend(m for _link, m in self.sim.poll(self.t_wall))

    def run_until(self, predicate, timeout: float, heartbeat: bool = True) -> float:
        t0 = self.t
        while self.t - t0 < timeout:
            self.run(0.1, heartbeat)
            if predicate():
                return self.t - t0
        raise AssertionError(f"condition not met within {timeout} s of simulation time (t = {self.t:.2f})")

    def of_type(self, name):
        """The messages of type `name` in `out`, in order (a new list). Indexed by type as `out`
        grows: a test that asks every 0.1 s over a minutes-long flight scanned all of `out` each
        time (232 of the drift flight's 383 s). The index is rebuilt when `out` was cleared or
        filtered (its last indexed message no longer where it was)."""
        out, n = self.out, self._indexed
        if n and (len(out) < n or out[n - 1] is not self._tail):
            self._by_type, n = {}, 0
        for m in out[n:]:
            self._by_type.setdefault(m.get_type(), []).append(m)
        if out:
            self._indexed, self._tail = len(out), out[-1]
        else:
            self._indexed, self._tail = 0, None
        return list(self._by_type.get(name, ()))

    def texts(self):
        return [m.text for m in self.of_type("STATUSTEXT")]


HEALTH_BITS = M.MAV_SYS_STATUS_PREARM_CHECK | M.MAV_SYS_STATUS_SENSOR_GPS
"""SYS_STATUS health a PX4 user waits for before arming: MAVSDK's is_armable and
is_global_position_ok (the estimator has fused GNSS)."""


def healthy(driver: Driver) -> bool:
    """The last SYS_STATUS says armable with a global position (MAVSDK's health_all_ok)."""
    status = driver.of_type("SYS_STATUS")
    return bool(status) and status[-1].onboard_control_sensors_health & HEALTH_BITS == HEALTH_BITS


def wait_for_health(driver: Driver, timeout: float = 5.0) -> float:
    """Fly the simulation until the vehicle reports itself armable with a fused GNSS position,
    as a PX4 user waits (MAVSDK's health_all_ok) before arming; returns the time waited [s]."""
    return driver.run_until(lambda: healthy(driver), timeout)


def hover(driver: Driver, alt: float = 3.0) -> None:
    """Arm, take off to `alt` [m] above home and hover a second (LOITER)."""
    d = driver
    d.run(0.5)
    wait_for_health(d)
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].result == M.MAV_RESULT_ACCEPTED
    d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 488.0 + alt)
    d.run_until(lambda: d.vehicle.landed_state == M.MAV_LANDED_STATE_IN_AIR, 20)
    d.run(1.0)


def item_int(seq, lat_deg, lon_deg, rel_alt, command=M.MAV_CMD_NAV_WAYPOINT, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
             p1=0.0, p2=0.0, p3=0.0, p4=math.nan):
    return M.MAVLink_mission_item_int_message(1, 1, seq, frame, command, 0, 1, p1, p2, p3, p4,
                                              int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7)), rel_alt, 0)


def upload(driver: Driver, items) -> list:
    """Upload `items` through the mission protocol; returns every reply in order."""
    replies = driver.send(M.MAVLink_mission_count_message(1, 1, len(items), 0))
    out = list(replies)
    while replies and replies[0].get_type() == "MISSION_REQUEST_INT":
        replies = driver.send(items[replies[0].seq])
        out.extend(replies)
    # The MISSION_ACK last (a refusal's STATUSTEXT follows it on the wire).
    return [m for m in out if m.get_type() != "STATUSTEXT"]
