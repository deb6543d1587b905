"""Leg times of the vehicle (socket-free, simulation time): a 30 m and a 60 m go-to
(DO_REPOSITION) from a 5 m hover, and a mission whose NAV_TAKEOFF point is 58 m away (both
controllers). Prints the go-to times (reference arrival and within 0.5 m of the target), the
peak ground speed, the horizontal displacement below 1 m altitude and the peak tilt at take-off.

    python bench/legs.py
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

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


def main() -> None:
    for dist in (30.0, 60.0):
        t, v = goto_time(dist)
        print(f"go-to {dist:.0f} m (EKF-LQR): {t:.1f} s to within 0.5 m, peak ground speed {v:.2f} m/s")
    for ctrl, name in ((1, "EKF-LQR"), (0, "LMI")):
        disp, tilt = far_takeoff(ctrl)
        print(f"take-off 58 m away ({name}): {disp:.2f} m horizontal below 1 m, peak tilt {tilt:.1f} deg")


if __name__ == "__main__":
    main()
