"""Frame conversions: exact rotations, and signs when the simulator flies north, east and up."""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from autopilot import frames
from autopilot.control.controllers import make_inner_loop
from autopilot.control.flight_controller import FlightController
from autopilot.control.outer_loop import PAPER_GAINS
from autopilot.control.trajectories import BernsteinSegment, Trajectory
from gcs_tools.simulate import simulate
from sitl.plant import Plant, PlantConfig

T_ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
T_FRD_TO_FLU = np.diag([1.0, -1.0, -1.0])


@pytest.mark.parametrize("phi,theta,psi", [(0.3, -0.2, 0.1), (-0.7, 0.5, 2.9), (0.05, 1.2, -2.0),
                                           (0.0, 0.0, 0.0), (1.0, -1.0, math.pi)])
def test_euler_map_is_the_exact_change_of_frames(phi, theta, psi):
    R_enu_flu = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()
    R_ned_frd = T_ENU_TO_NED @ R_enu_flu @ T_FRD_TO_FLU
    roll, pitch, yaw = frames.euler_core_to_frd(phi, theta, psi)
    expected = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    np.testing.assert_allclose(R_ned_frd, expected, atol=1e-12)
    # Quaternion (w, x, y, z) agrees with scipy's (x, y, z, w) up to sign.
    q = np.array(frames.quaternion_from_euler(roll, pitch, yaw))
    qs = Rotation.from_matrix(R_ned_frd).as_quat()
    qs = np.array([qs[3], qs[0], qs[1], qs[2]])
    assert min(np.abs(q - qs).max(), np.abs(q + qs).max()) < 1e-12
    assert frames.euler_frd_to_core(roll, pitch, yaw) == pytest.approx((phi, theta, frames.wrap_pi(psi)))


def test_body_rates_match_the_rotation_derivative():
    # Omega_body = R' dR/dt, checked by finite differences in the core frame and mapped to FRD.
    angles = np.array([0.3, -0.4, 1.1])
    rates = np.array([0.5, -0.2, 0.8])
    h = 1e-6
    R0 = Rotation.from_euler("ZYX", angles[::-1]).as_matrix()
    R1 = Rotation.from_euler("ZYX", (angles + h * rates)[::-1]).as_matrix()
    W = R0.T @ (R1 - R0) / h
    p, q, r = W[2, 1], W[0, 2], W[1, 0]
    flu = frames.body_rates_flu(angles[0], angles[1], *rates)
    assert flu == pytest.approx((p, q, r), abs=1e-5)
    assert frames.body_rates_frd(angles[0], angles[1], *rates) == pytest.approx((p, -q, -r), abs=1e-5)


def test_wrap_pi():
    assert frames.wrap_pi(math.pi) == pytest.approx(math.pi)
    assert frames.wrap_pi(-math.pi) == pytest.approx(math.pi)
    assert frames.wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert frames.yaw_ned_from_psi(0.0) == pytest.approx(math.pi / 2)  # core x is East


def test_geodetic_origin_round_trip_and_directions():
    origin = frames.GeodeticOrigin(47.397742, 8.545594, 488.0)
    lat, lon, alt = origin.to_global(100.0, 0.0, 10.0)  # 100 m East, 10 m up
    assert lon > origin.lon_deg and lat == pytest.approx(origin.lat_deg, abs=1e-6)
    assert alt == pytest.approx(498.0, abs=1e-2)
    lat, lon, alt = origin.to_global(0.0, 100.0, 0.0)  # 100 m North
    assert lat > origin.lat_deg and lon == pytest.approx(origin.lon_deg, abs=1e-9)
    # 100 m of latitude near 47.4 deg: about 8.99e-4 deg.
    assert (lat - origin.lat_deg) == pytest.approx(100.0 / 111_200.0, rel=3e-3)
    back = origin.to_local(*origin.to_global(12.5, -40.0, 3.0))
    assert back == pytest.approx((12.5, -40.0, 3.0), abs=1e-6)
    with pytest.raises(ValueError):
        frames.GeodeticOrigin(91.0, 0.0, 0.0)


def _fly(to):
    traj = Trajectory([BernsteinSegment.point_to_point(0.5, 6.5, (0, 0, 0), to)])
    fc = FlightController(make_inner_loop("ekf_lqr", prefilter=True), PAPER_GAINS["ekf_lqr_surveillance"], traj)
    log = simulate(Plant(config=PlantConfig(rotor_limits=True, omega_max=1200.0)), fc, 7000)
    assert not log.diverged
    return log


@pytest.mark.parametrize("direction", ["north", "east", "up"])
def test_flying_a_direction_gives_the_ned_and_frd_signs(direction):
    """Fly 3 m north, east or up in the simulator and read the MAVLink quantities."""
    to = {"north": (0.0, 3.0, 0.0), "east": (3.0, 0.0, 0.0), "up": (0.0, 0.0, 3.0)}[direction]
    log = _fly(to)
    end = log.state[-1]
    n, e, d = frames.enu_to_ned(*end[0:3])
    vn, ve, vd = frames.enu_to_ned(*log.state[3500, 3:6])  # mid-flight velocity
    # (prefilter: with the selector M the EKF-LQR horizontal loop oscillates with growing
    # amplitude at the paper gains.) Attitude while accelerating (first quarter of the segment): the extreme tilt.
    acc = slice(600, 2000)
    roll = np.array([frames.euler_core_to_frd(*s[6:9])[0] for s in log.state[acc]])
    pitch = np.array([frames.euler_core_to_frd(*s[6:9])[1] for s in log.state[acc]])
    yaw = frames.euler_core_to_frd(*end[6:9])[2]
    assert yaw == pytest.approx(math.pi / 2, abs=0.05)  # the core holds psi = 0: nose East
    if direction == "north":
        assert n == pytest.approx(3.0, abs=0.15) and abs(e) < 0.1 and abs(d) < 0.15
        assert vn > 0.3
        # Accelerating north with the nose East is a move to the left: roll left (< 0).
        assert roll.min() < -0.01 and roll.max() < 0.5 * abs(roll.min())
    elif direction == "east":
        assert e == pytest.approx(3.0, abs=0.15) and abs(n) < 0.1
        assert ve > 0.3
        # Accelerating forward (East): nose down, pitch < 0 in FRD.
        assert pitch.min() < -0.01 and pitch.max() < 0.5 * abs(pitch.min())
    else:
        assert d == pytest.approx(-3.0, abs=0.15) and abs(n) < 0.1 and abs(e) < 0.1
        assert vd < -0.3
