"""Leg times of the vehicle (socket-free, simulation time): a 30 m and a 60 m go-to
(DO_REPOSITION) from a 5 m hover, a mission whose NAV_TAKEOFF point is 58 m away (both
controllers), and PX4's square and straight missions of 20 m legs at 10 m (autopilot_tester's
prepare_square_mission / prepare_straight_mission: waypoints with hold time 0, flown through,
and with MAVSDK's 0.5 s hold of a waypoint that is not). Prints the go-to times (within 0.5 m of
the target), the peak ground speed, the horizontal displacement below 1 m altitude and the peak
tilt at take-off; for the missions the time from the first waypoint to the last reached, the
peak speed on each leg, the lowest speed while flying to the third waypoint (PX4's straight
mission wants it above 4 m/s), the closest approach to each waypoint and the peak tilt.

    python bench/legs.py
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "helpers"))

from mavlink_helpers import Driver, M, item_int, upload  # noqa: E402

from quadwire.signals import S_PHI, S_THETA  # noqa: E402


def _tilt_deg(d) -> float:
    s = d.vehicle.status.sample
    return math.degrees(math.acos(math.cos(s[S_PHI]) * math.cos(s[S_THETA])))


def goto_time(distance_m: float, ctrl: int = 1) -> tuple[float, float]:
    """(time to within 0.5 m of a go-to `distance_m` north [s], peak ground speed [m/s])."""
    d = Driver({"QP_CTRL": ctrl})
    d.run(0.5)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 488.0 + 5.0)
    d.run_until(lambda: d.vehicle.landed_state == M.MAV_LANDED_STATE_IN_AIR, 30)
    d.run(1.0)
    lat, lon, _ = d.vehicle.origin.to_global(0.0, distance_m, 5.0)
    d.send(M.MAVLink_command_int_message(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION,
                                         0, 0, -1, 0, 0, math.nan, int(round(lat * 1e7)),
                                         int(round(lon * 1e7)), 5.0))
    t0, peak = d.t, 0.0
    while d.t - t0 < 120:
        d.run(0.05)
        x, y, _ = d.vehicle.status.position
        vx, vy, _ = d.vehicle.status.velocity
        peak = max(peak, math.hypot(vx, vy))
        if math.hypot(x, y - distance_m) < 0.5:
            return d.t - t0, peak
    return math.inf, peak


def far_takeoff(ctrl: int, distance_m: float = 58.0) -> tuple[float, float]:
    """A mission NAV_TAKEOFF (10 m) `distance_m` north, then a waypoint there: (horizontal
    displacement below 1 m altitude [m], peak tilt until 10 m [deg])."""
    d = Driver({"QP_CTRL": ctrl})
    d.run(0.5)
    o = d.vehicle.origin
    lat, lon, _ = o.to_global(0.0, distance_m, 0.0)
    upload(d, [item_int(0, lat, lon, 10.0, command=M.MAV_CMD_NAV_TAKEOFF), item_int(1, lat, lon, 10.0)])
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.command(M.MAV_CMD_MISSION_START, 0, 0)
    disp, tilt = 0.0, 0.0
    while d.t < 40:
        d.run(0.01)
        x, y, z = d.vehicle.status.position
        if z < 1.0:
            disp = max(disp, math.hypot(x, y))
        tilt = max(tilt, _tilt_deg(d))
        if z > 9.5:
            break
    return disp, tilt


def px4_mission(ctrl: int, points, hold_s: float) -> dict:
    """A mission of waypoints (north, east) [m] at 10 m with hold time `hold_s` [s], started on
    the ground: the time from leaving the first waypoint to the last reached [s], the peak speed
    per leg, the lowest speed flying to item 2 [m/s], the closest approach to each waypoint [m]
    and the peak tilt [deg] after the first waypoint."""
    d = Driver({"QP_CTRL": ctrl})
    d.run(0.5)
    o = d.vehicle.origin
    items = []
    for i, (n, e) in enumerate(points):
        lat, lon, _ = o.to_global(e, n, 0.0)
        items.append(item_int(i, lat, lon, 10.0, p1=hold_s))
    upload(d, items)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.command(M.MAV_CMD_MISSION_START, 0, 0)
    ms = d.vehicle.navigator.missions
    t0, peak, slowest, tilt = None, {}, math.inf, 0.0
    closest = [math.inf] * len(points)
    while d.t < 200 and ms.mission_phase != "done":
        d.run(0.05)
        x, y, _ = d.vehicle.status.position
        speed = math.hypot(*d.vehicle.status.velocity[:2])
        for i, (n, e) in enumerate(points):
            closest[i] = min(closest[i], math.hypot(x - e, y - n))
        seq = ms.mission_seq
        if seq >= 1:
            t0 = d.t if t0 is None else t0
            peak[seq] = max(peak.get(seq, 0.0), speed)
            tilt = max(tilt, _tilt_deg(d))
            if seq == 2:
                slowest = min(slowest, speed)
    return {"time": d.t - t0, "peak": [peak[k] for k in sorted(peak)], "slowest_to_2": slowest,
            "closest": closest, "tilt": tilt}


SQUARE = [(0.0, 0.0), (20.0, 0.0), (20.0, 20.0), (0.0, 20.0)]
STRAIGHT = [(20.0 * i, 0.0) for i in range(5)]


def main() -> None:
    for dist in (30.0, 60.0):
        t, v = goto_time(dist)
        print(f"go-to {dist:.0f} m (EKF-LQR): {t:.1f} s to within 0.5 m, peak ground speed {v:.2f} m/s")
    for ctrl, name in ((1, "EKF-LQR"), (0, "LMI")):
        disp, tilt = far_takeoff(ctrl)
        print(f"take-off 58 m away ({name}): {disp:.2f} m horizontal below 1 m, peak tilt {tilt:.1f} deg")
    for ctrl, name in ((1, "EKF-LQR"), (0, "LMI")):
        for mission, points in (("square", SQUARE), ("straight", STRAIGHT)):
            for hold, how in ((0.0, "fly-through"), (0.5, "0.5 s hold")):
                r = px4_mission(ctrl, points, hold)
                print(f"{mission} mission, {how} ({name}): {r['time']:.1f} s, leg peaks "
                      f"{' '.join(f'{v:.2f}' for v in r['peak'])} m/s, slowest to item 2 {r['slowest_to_2']:.2f} m/s, "
                      f"closest {' '.join(f'{c:.2f}' for c in r['closest'])} m, peak tilt {r['tilt']:.1f} deg")


if __name__ == "__main__":
    main()
