"""Legs through waypoints (autopilot.control.corners): PX4's corner speed in closed form, the
chain's continuity, limits and closest approaches."""
import math

import numpy as np
import pytest

from autopilot.control.corners import (
    DEVIATION_SHARE,
    CornerSettings,
    chain_segments,
    corner_blend,
    corner_speed,
    max_speed_from_distance,
)
from autopilot.control.trajectories import KinematicLimits, Trajectory

LIM = KinematicLimits(5.0, 1.5, 1.0, 2.0, 2.0, 1.5, 4.0, 4.0)
PX4 = CornerSettings(traj_gain=0.5, alt_radius=0.8)


def test_max_speed_from_distance_is_the_root_of_px4s_quadratic():
    v = max_speed_from_distance(4.0, 2.0, 20.0, 1.0)
    # v^2 + (4 a^2 / j) v - (2 a D + v_f^2) = 0 with a = 2, j = 4, D = 20, v_f = 1: v^2 + 4 v - 81 = 0
    assert v == pytest.approx(-2.0 + math.sqrt(85.0))
    assert max_speed_from_distance(4.0, 2.0, 0.0, 0.0) == 0.0


@pytest.mark.parametrize("turn_deg", [30.0, 90.0, 135.0])
def test_corner_speed_is_px4s_formula(turn_deg):
    th = math.radians(turn_deg)
    after = (20.0 * math.cos(th) + 20.0, 20.0 * math.sin(th), 10.0)
    v = corner_speed((0.0, 0.0, 10.0), (20.0, 0.0, 10.0), after, 2.0, LIM, PX4)
    alpha = math.pi - th                     # the angle between the legs at the waypoint
    assert v == pytest.approx(min(math.sqrt(0.5 * 2.0 * 2.0 * math.tan(alpha / 2.0)), 5.0))
    assert corner_speed((0.0, 0.0, 10.0), (20.0, 0.0, 10.0), (20.0, 20.0, 10.0), 1.0, LIM, PX4) == pytest.approx(1.0)


def test_corner_speed_straight_on_is_the_cruise_or_the_braking_speed():
    assert corner_speed((0, 0, 10), (20, 0, 10), (40, 0, 10), 1.0, LIM, PX4) == pytest.approx(5.0)
    # 3 m to the next waypoint: braked from 2 m/s^2 after 2 a / j = 1 s: sqrt(4 + 12) - 2 = 2 m/s
    assert corner_speed((0, 0, 10), (20, 0, 10), (23, 0, 10), 1.0, LIM, PX4) == pytest.approx(2.0)


def test_corner_speed_is_a_stop_where_px4_stops():
    assert corner_speed((0, 0, 10), (20, 0, 10), (0, 0, 10), 1.0, LIM, PX4) == 0.0         # U-turn
    assert corner_speed((0, 0, 10), (20, 0, 10), (20, 20, 12), 1.0, LIM, PX4) == 0.0       # climbs 2 m
    assert corner_speed((0, 0, 5), (20, 0, 10), (20, 20, 10), 1.0, LIM, PX4) == 0.0        # climbed to it
    assert corner_speed((0, 0, 10), (20, 0, 10), (20, 0.5, 10), 1.0, LIM, PX4) == 0.0      # next within R


def test_corner_blend_ends_on_the_legs_at_the_corner_speed():
    seg = corner_blend(3.0, (20.0, 0.0, 10.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), 1.5, 2.0)
    d0, d1 = seg.derivatives(seg.t0, 4)[:, 0], seg.derivatives(seg.t1, 4)[:, 0]
    np.testing.assert_allclose(d0[0], (18.0, 0.0, 10.0), atol=1e-12)
    np.testing.assert_allclose(d1[0], (20.0, 2.0, 10.0), atol=1e-12)
    np.testing.assert_allclose(d0[1], (1.5, 0.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(d1[1], (0.0, 1.5, 0.0), atol=1e-12)
    np.testing.assert_allclose(np.vstack([d0[2:], d1[2:]]), 0.0, atol=1e-9)   # a, jerk, snap
    assert seg.duration == pytest.approx(2.0 * 2.0 / 1.5)


SQUARE = [(0.0, 20.0, 10.0), (20.0, 20.0, 10.0), (20.0, 0.0, 10.0), (40.0, 0.0, 10.0), (60.0, 0.0, 10.0)]


@pytest.mark.parametrize("radius", [1.0, 2.0, 5.0])
def test_chain_is_c3_within_the_limits_and_passes_each_waypoint_within_its_radius(radius):
    chain = chain_segments(0.0, (0.0, 0.0, 10.0), SQUARE, [radius] * 5, LIM, PX4)
    segs = chain.segments
    for a, b in zip(segs[:-1], segs[1:]):
        assert b.t0 == pytest.approx(a.t1, abs=1e-12)
        np.testing.assert_allclose(a.derivatives(a.t1, 3)[:, 0], b.derivatives(b.t0, 3)[:, 0], atol=1e-6)
    traj = Trajectory(segs)
    t = np.arange(0.0, traj.t_end, 0.005)
    d = traj.evaluate(t, 3)
    assert np.linalg.norm(d[1][:, :2], axis=1).max() <= 5.0 * (1 + 1e-3)
    assert np.linalg.norm(d[2][:, :2], axis=1).max() <= 2.0 * (1 + 1e-3)
    assert np.linalg.norm(d[3][:, :2], axis=1).max() <= 4.0 * (1 + 1e-3)
    np.testing.assert_allclose(traj.end_point, SQUARE[-1], atol=1e-9)
    # The three right angles at PX4's speed sqrt(0.5 * 2 R), the straight one at the cruise speed.
    v90 = min(math.sqrt(0.5 * 2.0 * radius), 5.0)
    for i, w in enumerate(SQUARE[:-1]):
        gap = np.linalg.norm(d[0] - np.asarray(w), axis=1)
        assert gap.min() <= DEVIATION_SHARE * radius + 1e-6
        speed = np.linalg.norm(d[1][gap <= radius], axis=1)
        expected = 5.0 if i == 3 else v90
        assert chain.speeds[i] <= expected + 1e-9
        assert speed.min() >= 0.9 * chain.speeds[i] > 0.0
    assert chain.speeds[:3] == pytest.approx([v90] * 3, rel=1e-9)
    assert chain.speeds[-1] == 0.0
    # Through at speed: quicker than the same legs at rest at each waypoint (R = 1 m: 34.9 s
    # against 38.0 s; the three right angles at 1 m/s, the straight one at 5 m/s).
    stops = chain_segments(0.0, (0.0, 0.0, 10.0), SQUARE[:1], [radius], LIM, PX4).segments[-1].t1
    for a, b in zip(SQUARE[:-1], SQUARE[1:]):
        stops += chain_segments(0.0, a, [b], [radius], LIM, PX4).segments[-1].t1
    assert traj.t_end < stops - 2.5


def test_a_short_leg_slows_its_corners():
    pts = [(20.0, 0.0, 10.0), (22.0, 0.0, 10.0), (40.0, 0.0, 10.0)]
    chain = chain_segments(0.0, (0.0, 0.0, 10.0), pts, [0.5] * 3, LIM, PX4)
    traj = Trajectory(chain.segments)
    d = traj.evaluate(np.arange(0.0, traj.t_end, 0.005), 3)
    assert np.linalg.norm(d[2], axis=1).max() <= 2.0 * (1 + 1e-3)
    assert 0.0 < chain.speeds[0] < 5.0 and 0.0 < chain.speeds[1] < 5.0
