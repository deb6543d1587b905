"""Follow target (issue 20): PX4's AUTO.FOLLOW_TARGET in the lockstep vehicle, and its target
estimator against closed forms.

- the estimator's gains are the critically damped g-h-k filter's; it tracks a target of
  constant velocity, and one of constant acceleration, without a steady error; a fix of
  velocity only is nothing to follow; a stale target stops where it was;
- FOLLOW_TARGET fixes of a target driving north at 2 m/s are followed at FLW_TGT_DST,
  FLW_TGT_HT and FLW_TGT_FA (right of it), facing it;
- a target that goes silent is stale after 3 s (both clocks): the vehicle holds, in the mode;
- fixes of velocity only do not move the vehicle (PX4's test_follow_target_velocity_streaming_only);
- the sticks move the height, distance and angle at PX4's speeds;
- arming in the mode is refused, a fix off the globe is refused, the parameters' ranges hold.
"""
import math

import numpy as np
import pytest
from mavlink_helpers import Driver, M, hover

from autopilot.mavlink.dialect import Mode
from autopilot.vehicle.follow_target_estimator import TargetEstimator, filter_gains

NAN3 = [math.nan] * 3


def _fix(d, east, north, up, velocity_ned=NAN3):
    """FOLLOW_TARGET of a target `east`, `north`, `up` [m] from the origin, as MAVSDK sends it."""
    lat, lon, alt = d.vehicle.origin.to_global(east, north, up)
    return M.MAVLink_follow_target_message(0, 1, int(round(lat * 1e7)), int(round(lon * 1e7)), alt,
                                           list(velocity_ned), NAN3, [1.0, 0.0, 0.0, 0.0], NAN3, NAN3, 0)


def _follow_mode(d):
    (ack,) = [m for m in d.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 8) if m.get_type() == "COMMAND_ACK"]
    assert ack.result == M.MAV_RESULT_ACCEPTED and d.vehicle.mode == Mode.FOLLOW_TARGET


def _drive_north(d, start, seconds, speed=2.0, with_velocity=True, every=1.0, sample=None):
    """Fixes of a target driving north from `start` (core frame) at `speed`, one every `every` s
    of simulation time; `sample(target)` after each second. Returns the target's last position."""
    t0 = d.t
    target = start
    while d.t - t0 < seconds - 1e-9:
        target = (start[0], start[1] + speed * (d.t - t0), start[2])
        d.send(_fix(d, *target, (speed, 0.0, 0.0) if with_velocity else NAN3))
        d.run(every)
        if sample is not None:
            sample((target[0], start[1] + speed * (d.t - t0), target[2]))
    return target


# -- the estimator against closed forms ----------------------------------------------------------
def test_estimator_gains_are_the_critically_damped_g_h_k_filter():
    b = 0.1 ** (1 / 3)
    g, h, k, g_v, h_v = filter_gains(0.1)
    assert g == pytest.approx(0.9) and h == pytest.approx(1.5 * (1 - b) ** 2 * (1 + b))
    assert k == pytest.approx(0.5 * (1 - b) ** 3)
    assert g_v == pytest.approx(1 - (0.9 * b) ** 2) and h_v == pytest.approx((1 - 0.9 * b) ** 2)
    assert filter_gains(0.0) == filter_gains(0.1)     # PX4 uses FLW_TGT_RS within [0.1, 1]
    assert filter_gains(1.0)[:3] == pytest.approx((0.0, 0.0, 0.0))   # 1: fixes move nothing


@pytest.mark.parametrize("accel", [0.0, 0.4])
def test_estimator_tracks_constant_velocity_and_acceleration_without_steady_error(accel):
    est = TargetEstimator()
    v0 = np.array([1.5, -0.5, 0.0])
    for i in range(60):   # 1 Hz position fixes, predicted at 100 Hz between them
        t = float(i)
        est.measure(t, v0 * t + 0.5 * accel * np.array([1.0, 0.0, 0.0]) * t * t, NAN3, 0.1)
        for k in range(1, 100):
            est.predict(t + k * 0.01)
    t = 59.0 + 0.99
    truth_p = v0 * t + 0.5 * accel * np.array([1.0, 0.0, 0.0]) * t * t
    truth_v = v0 + accel * np.array([1.0, 0.0, 0.0]) * t
    assert np.allclose(est.position, truth_p, atol=1e-3) and np.allclose(est.velocity, truth_v, atol=1e-3)


def test_estimator_needs_a_position_and_freezes_a_stale_target():
    est = TargetEstimator()
    est.measure(0.0, NAN3, [2.0, 1.0, 0.5], 0.1)
    assert not est.valid and est.t_fix is None          # a velocity alone: nothing to follow
    est.measure(1.0, [3.0, 4.0, 0.0], [2.0, 0.0, 0.0], 0.1)
    est.predict(2.0)
    assert est.valid and est.position[0] == pytest.approx(5.0)   # predicted at 2 m/s
    est.freeze()
    est.predict(10.0)
    assert est.position[0] == pytest.approx(5.0) and not np.any(est.velocity)


# -- following -----------------------------------------------------------------------------------
def test_follows_a_moving_target_at_distance_height_and_angle():
    d = Driver({"FLW_TGT_HT": 10.0, "FLW_TGT_DST": 8.0, "FLW_TGT_FA": 90.0})
    hover(d, 10.0)
    _follow_mode(d)
    x, y, _ = d.vehicle.position
    offsets, heights, headings = [], [], []

    def sample(target):
        px, py, pz = d.vehicle.position
        offsets.append((px - target[0], py - target[1]))
        heights.append(pz)
        headings.append(d.vehicle.controller.fc.heading)

    _drive_north(d, (x, y, 0.0), 25.0)
    _drive_north(d, (x, y + 50.0, 0.0), 20.0, sample=sample)
    off = np.array(offsets)
    # 90 deg clockwise from a northbound course: 8 m East of it (core x), level with it
    # (measured: 1 mm East, 22 mm North, 0.02 deg of heading)
    assert np.max(np.abs(off[:, 0] - 8.0)) < 0.1 and np.max(np.abs(off[:, 1])) < 0.1, off
    assert np.max(np.abs(np.array(heights) - 10.0)) < 0.05
    assert np.max(np.abs([abs(h) - math.pi for h in headings])) < math.radians(1)   # facing West, the target
    assert d.vehicle.commander.follow.rejected == 0 and d.vehicle.mode == Mode.FOLLOW_TARGET


def test_a_silent_target_is_stale_after_three_seconds_and_the_vehicle_holds():
    # The hold on the exact state (the EKF drifts cm); wall clock = simulation clock.
    d = Driver({"FLW_TGT_HT": 10.0, "FLW_TGT_FA": 180.0, "QP_NAV_SRC": 0}, speed=1.0)
    hover(d, 10.0)
    _follow_mode(d)
    x, y, _ = d.vehicle.position
    _drive_north(d, (x, y, 0.0), 20.0)
    t_fix = d.vehicle.commander.follow.link.t_sim   # the last fix
    while "Follow target lost: holding" not in d.texts() and d.t - t_fix < 5.0:
        d.run(0.01)
    assert d.t - t_fix == pytest.approx(3.0, abs=0.015)
    d.run(8.0)
    p0 = d.vehicle.position
    d.run(5.0)
    assert math.dist(p0, d.vehicle.position) < 0.05 and math.hypot(*d.vehicle.velocity[:2]) < 0.02   # 7 mm
    assert d.vehicle.mode == Mode.FOLLOW_TARGET


def test_fixes_of_velocity_only_do_not_move_the_vehicle():
    d = Driver()
    hover(d, 10.0)
    _follow_mode(d)
    p0 = d.vehicle.position
    for _ in range(15):   # MAVSDK's "no position": lat / lon INT32_MIN, alt NaN
        d.send(M.MAVLink_follow_target_message(0, 1, -2**31, -2**31, math.nan, [2.0, 1.0, 0.5], NAN3,
                                               [1.0, 0.0, 0.0, 0.0], NAN3, NAN3, 0))
        d.run(1.0)
    assert math.dist(p0, d.vehicle.position) < 0.3   # measured 0.16 m (PX4's test allows 4 m)
    follow = d.vehicle.commander.follow
    assert follow.fixes == 15 and follow.rejected == 0 and not follow.estimator.valid


def test_sticks_adjust_height_distance_and_angle_at_px4s_speeds():
    d = Driver({"FLW_TGT_HT": 10.0, "FLW_TGT_DST": 10.0, "FLW_TGT_FA": 0.0, "FLW_TGT_MAX_VEL": 8.0})
    hover(d, 10.0)
    te, tn, tz = d.vehicle.position
    _follow_mode(d)
    follow = d.vehicle.commander.follow

    def fly(seconds, x=0.0, y=0.0, z=0.5):
        for i in range(int(round(seconds * 50))):   # 50 Hz sticks, a fix a second
            if i % 50 == 0:
                d.send(_fix(d, te, tn, tz))
            d.send(M.MAVLink_manual_control_message(1, int(x * 1000), int(y * 1000), int(z * 1000), 0, 0))
            d.run(0.02)

    fly(8.0)
    assert math.hypot(d.vehicle.position[0] - te, d.vehicle.position[1] - (tn + 10.0)) < 0.5   # in front (North)
    fly(3.0, z=1.0)   # at 1.5 m/s while the vehicle keeps within 0.75 m of it (measured: 4.14 m)
    risen = follow.height - 10.0
    assert 0.75 * 1.5 * 3.0 < risen <= 1.5 * 3.0 + 1e-6
    fly(5.0)
    assert d.vehicle.position[2] == pytest.approx(10.0 + risen, abs=0.3)
    fly(3.0, x=1.0)   # the distance only grows while the vehicle keeps within 1 m of it (5.1 m)
    grown = follow.distance - 10.0
    assert 2.0 < grown <= 2.0 * 3.0 + 1e-6
    fly(5.0)
    assert math.hypot(d.vehicle.position[0] - te, d.vehicle.position[1] - tn) == pytest.approx(follow.distance, abs=0.3)
    angle0 = follow.angle
    fly(3.0, y=1.0)   # roll right: clockwise, at most FLW_TGT_MAX_VEL / distance (measured: all of it)
    turned = follow.angle - angle0
    assert 0.5 * 3.0 * 8.0 / follow.distance < turned <= 3.0 * 8.0 / follow.distance + 1e-6
    fly(8.0)
    bearing = math.atan2(d.vehicle.position[0] - te, d.vehicle.position[1] - tn)   # from North, clockwise
    assert bearing == pytest.approx(turned, abs=math.radians(5))


def test_arming_in_follow_target_and_bad_fixes_are_refused():
    d = Driver()
    d.run(0.5)
    _follow_mode(d)   # a mode change on the ground is allowed, as PX4
    (ack,) = d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[:1]
    assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED and not d.vehicle.armed
    assert any("AUTO.FOLLOW_TARGET does not arm" in t for t in d.texts())
    d.send(M.MAVLink_follow_target_message(0, 1, 95 * 10**7, 0, 500.0, NAN3, NAN3, [1, 0, 0, 0], NAN3, NAN3, 0))
    d.send(M.MAVLink_follow_target_message(0, 1, 0, 0, 500.0, [math.inf, 0.0, 0.0], NAN3, [1, 0, 0, 0], NAN3, NAN3, 0))
    assert d.vehicle.commander.follow.rejected == 2
    for name, value in ((b"FLW_TGT_HT", 7.0), (b"FLW_TGT_FA", 181.0), (b"FLW_TGT_MAX_VEL", 21.0)):
        (reply,) = [m for m in d.send(M.MAVLink_param_set_message(1, 1, name, value, M.MAV_PARAM_TYPE_REAL32))
                    if m.get_type() == "PARAM_VALUE"]
        assert reply.param_value != value   # refused: the current value answered
