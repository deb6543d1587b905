"""Fly-through waypoints at cruise speed (issue 20), flown in the one-process SITL (socket-free,
lockstep, simulation time): PX4's square and straight missions of 20 m legs at 10 m (MAVSDK's
autopilot_tester: prepare_square_mission / prepare_straight_mission), waypoints with hold time 0
passed within their acceptance radius at PX4's corner speed, with both inner loops; a hold time,
and the paper's tuning, still stop."""
from __future__ import annotations

import math

import pytest
from mavlink_helpers import Driver, M, item_int, upload

from autopilot import parameters as P
from quadwire.signals import S_PHI, S_THETA

SQUARE = [(0.0, 0.0), (20.0, 0.0), (20.0, 20.0), (0.0, 20.0)]    # (north, east) [m]
STRAIGHT = [(20.0 * i, 0.0) for i in range(5)]


def _fly(points, hold_s=0.0, params=None, holds=None):
    """Upload and fly the mission from the ground; per 50 ms sample: (t, item, x, y, speed, tilt)."""
    d = Driver(params or {"QP_CTRL": 1})
    d.run(0.5)
    o = d.vehicle.origin
    items = []
    for i, (n, e) in enumerate(points):
        lat, lon, _ = o.to_global(e, n, 0.0)
        items.append(item_int(i, lat, lon, 10.0, p1=(holds or {}).get(i, hold_s)))
    upload(d, items)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.command(M.MAV_CMD_MISSION_START, 0, 0)
    ms = d.vehicle.navigator.missions
    samples = []
    while d.t < 120 and ms.mission_phase != "done":
        d.run(0.05)
        x, y, _ = d.vehicle.status.position
        s = d.vehicle.status.sample
        tilt = math.degrees(math.acos(math.cos(s[S_PHI]) * math.cos(s[S_THETA])))
        samples.append((d.t, ms.mission_seq, x, y, math.hypot(*d.vehicle.status.velocity[:2]), tilt))
    assert ms.reached == list(range(len(points)))
    return d, samples


def _px4_corner_speed(params, radius):
    """PX4's speed at a right-angle corner: sqrt(MPC_XY_TRAJ_P MPC_ACC_HOR R tan(45 deg))."""
    return math.sqrt(params[P.MPC_XY_TRAJ_P] * params[P.MPC_ACC_HOR] * radius)


@pytest.fixture(scope="module", params=[1, 0], ids=["ekf_lqr", "lmi"])
def square(request):
    return _fly(SQUARE, params={"QP_CTRL": request.param})


def test_square_mission_flies_each_leg_above_4_m_s(square):
    _, samples = square
    for item in (1, 2, 3):
        assert max(s[4] for s in samples if s[1] == item) > 4.0   # 5.4-5.6 m/s measured; 2.45 before


def test_square_mission_passes_each_corner_within_its_radius_without_stopping(square):
    d, samples = square
    radius = d.vehicle.params[P.NAV_ACC_RAD]
    v_px4 = _px4_corner_speed(d.vehicle.params, radius)   # 1 m/s with NAV_ACC_RAD 1 m, MPC_ACC_HOR 2
    for n, e in SQUARE[1:3]:
        near = [s for s in samples if math.hypot(s[2] - e, s[3] - n) <= radius]
        assert near, f"waypoint ({n}, {e}) not passed within {radius} m"
        # The reference keeps >= 95 % of PX4's speed in the blend, the vehicle 60 % (0.6-0.7 m/s
        # measured: it lags into the turn); a stop would be ~0.
        assert min(s[4] for s in near) > 0.5 * v_px4
    assert max(s[5] for s in samples) < d.vehicle.params[P.MPC_TILTMAX_AIR] - 5.0   # 18.4 deg measured


def test_square_mission_is_quicker_than_stop_and_go(square):
    d, samples = square
    t_through = next(s[0] for s in reversed(samples) if s[1] == 3) - next(s[0] for s in samples if s[1] == 1)
    assert t_through < 26.0
    if d.vehicle.params.get_int(P.QP_CTRL) == 0:
        return   # the stop-and-go flight once (EKF-LQR): the legs are the navigator's, not the loop's
    _, stops = _fly(SQUARE, hold_s=0.5, params={"QP_CTRL": 1})
    t_stops = next(s[0] for s in reversed(stops) if s[1] == 3) - next(s[0] for s in stops if s[1] == 1)
    # Measured (EKF-LQR): 23.5 s through, 29.6 s with MAVSDK's 0.5 s hold; 36.3 s before (2 m/s).
    print(f"square: {t_through:.1f} s through, {t_stops:.1f} s with 0.5 s holds")
    assert t_through < t_stops - 4.0
    # With a hold the vehicle stops at each corner (and holds it).
    for n, e in SQUARE[1:3]:
        assert min(s[4] for s in stops if math.hypot(s[2] - e, s[3] - n) <= 1.0) < 0.1


def test_straight_mission_keeps_above_4_m_s_to_the_third_waypoint():
    # PX4's test_straight_mission: check_mission_item_speed_above(2, 4.0) on every sample while
    # flying to item 2 (the waypoints at 20 m and 40 m are passed straight on at 5 m/s).
    _, samples = _fly(STRAIGHT)
    to_2 = [s[4] for s in samples if s[1] == 2]
    assert len(to_2) > 50 and min(to_2) > 4.0     # 5.03 m/s measured


def test_a_hold_time_stops_at_its_waypoint_only():
    _, samples = _fly(STRAIGHT, holds={2: 1.0})
    at_2 = [s for s in samples if math.hypot(s[2], s[3] - 40.0) <= 1.0]
    assert min(s[4] for s in at_2) < 0.1
    assert at_2[-1][0] - at_2[0][0] > 1.0                       # held there its 1 s
    at_1 = [s for s in samples if math.hypot(s[2], s[3] - 20.0) <= 1.0]
    assert min(s[4] for s in at_1) > 4.0                        # flown through


def test_the_papers_tuning_stops_at_every_waypoint():
    d, samples = _fly(SQUARE[:3], params={"QP_CTRL": 1, "QP_TUNING": 0})
    assert not d.vehicle.navigator.leg.through
    at_1 = [s for s in samples if math.hypot(s[2], s[3] - 20.0) <= 1.0]
    assert min(s[4] for s in at_1) < 0.1
