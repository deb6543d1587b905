"""A streamed body-frame velocity target (MAVSDK's set_velocity_body) is flown at its speed.

The target is rotated by the measured heading, whose jitter changed it by ~0.01 m/s from one
message to the next; each change re-planned the velocity leg from the last segment's
accelerating reference, and 1 m/s forward ran away to ~10 m/s (at 2x real time now and then
the wrong way: test_by_hand's body-frame flight went -91 deg at heading 90)."""
import math

import pytest
from mavlink_helpers import Driver, M

BODY_VELOCITY_ONLY = 0x5C7  # position, acceleration and yaw ignored: MAVSDK's VelocityBodyYawspeed


def test_a_streamed_body_frame_velocity_is_flown_at_its_speed_where_the_nose_points():
    d = Driver(speed=2.0)
    d.run(0.5)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 491.0)
    d.run_until(lambda: d.vehicle.landed_state == M.MAV_LANDED_STATE_IN_AIR, 30)
    d.run(2.0)
    d.command(M.MAV_CMD_CONDITION_YAW, 90, 0, 0, 0)   # nose East
    d.run(8.0)

    def target():
        d.send(M.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, M.MAV_FRAME_BODY_NED, BODY_VELOCITY_ONLY, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0))

    target()
    d.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)           # PX4 main mode OFFBOARD
    x0, y0, _ = d.vehicle.status.position
    top = 0.0
    for k in range(240):                                # 20 Hz for 12 s, as MAVSDK streams
        target()
        d.run(0.05)
        if k >= 60:                                     # after 3 s: the speed is reached
            top = max(top, math.hypot(*d.vehicle.status.velocity[:2]))
    x, y, _ = d.vehicle.status.position
    print(f"body-frame 1 m/s: top speed {top:.2f} m/s after 3 s, {math.hypot(x - x0, y - y0):.2f} m in 12 s")
    assert top < 1.5                                    # 1.13 now; 11.9 m/s before (86.9 m)
    assert math.hypot(x - x0, y - y0) == pytest.approx(11.3, abs=1.0)   # 1 m/s after ~1 s to reach it
    assert math.degrees(math.atan2(x - x0, y - y0)) == pytest.approx(90.0, abs=5.0)  # NED course East
