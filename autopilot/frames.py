"""The one place where the core's frame meets MAVLink's NED/FRD frames, and local meets global.

Core frame (the paper's, every module under ``autopilot/`` and ``sitl/``): inertial
``x = East, y = North, z = Up`` (ENU) with its origin on the ground at the home position given
by parameters; body axes Forward-Left-Up (FLU); ZYX Euler angles ``(phi, theta, psi)``. With
eq. (2) a positive ``theta`` accelerates towards +x (East, nose down at psi = 0) and a positive
``phi`` towards -y (South: the vehicle rolls onto its right side).

MAVLink frame: local ``North, East, Down`` (NED) with the same origin, body
Forward-Right-Down (FRD), ZYX Euler angles ``(roll, pitch, yaw)`` with yaw from North,
clockwise. The maps are

* position and velocity: ``N = y, E = x, D = -z``;
* angles: ``roll = phi, pitch = -theta, yaw = pi/2 - psi`` (wrapped to ``(-pi, pi]``); this is
  exact for the full rotation, not a small-angle rule: ``R_ned_frd = T R_enu_flu T'`` with the
  permutation ``T`` (ENU -> NED) and ``T' = diag(1, -1, -1)`` (FRD -> FLU);
* body rates: ``(p, q, r)_frd = (p, -q, -r)_flu``.

Global positions go through :mod:`pymap3d` (WGS-84) about the origin; altitudes are treated as
height above the ellipsoid, i.e. the geoid separation is ignored (the simulated world is flat
ground at the home altitude, and a constant offset would only shift every altitude alike).

Everything here is plain-float math: no arrays, so callers at telemetry rate allocate little.
The scalar maps are compiled with numba for float64 arguments at import (explicit signatures:
no compilation in flight, ints are taken as floats), so the log's block conversion
(`autopilot.logs.ulog`) calls these very formulas from its compiled kernels.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import pymap3d

__all__ = [
    "wrap_pi",
    "enu_to_ned",
    "ned_to_enu",
    "euler_core_to_frd",
    "euler_frd_to_core",
    "yaw_ned_from_psi",
    "psi_from_yaw_ned",
    "body_rates_flu",
    "body_rates_frd",
    "quaternion_from_euler",
    "GeodeticOrigin",
]


@numba.njit("float64(float64)", cache=True)
def wrap_pi(angle: float) -> float:
    """Wrap an angle [rad] to ``(-pi, pi]``."""
    a = np.fmod(angle + math.pi, 2.0 * math.pi)  # exact, as math.fmod (which numba lacks)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


@numba.njit("UniTuple(float64, 3)(float64, float64, float64)", cache=True)
def enu_to_ned(x: float, y: float, z: float) -> tuple[float, float, float]:
    """Core (East, North, Up) vector -> (North, East, Down); positions [m] or velocities [m/s]."""
    return y, x, -z


@numba.njit("UniTuple(float64, 3)(float64, float64, float64)", cache=True)
def ned_to_enu(north: float, east: float, down: float) -> tuple[float, float, float]:
    """(North, East, Down) vector -> core (x = East, y = North, z = Up)."""
    return east, north, -down


@numba.njit("float64(float64)", cache=True)
def yaw_ned_from_psi(psi: float) -> float:
    """Core yaw ``psi`` (from East, counter-clockwise) -> NED yaw (from North, clockwise) [rad]."""
    return wrap_pi(0.5 * math.pi - psi)


@numba.njit("float64(float64)", cache=True)
def psi_from_yaw_ned(yaw_ned: float) -> float:
    """NED yaw [rad] -> core yaw ``psi`` [rad], wrapped to ``(-pi, pi]``."""
    return wrap_pi(0.5 * math.pi - yaw_ned)


@numba.njit("UniTuple(float64, 3)(float64, float64, float64)", cache=True)
def euler_core_to_frd(phi: float, theta: float, psi: float) -> tuple[float, float, float]:
    """Core ZYX Euler angles (ENU/FLU) -> MAVLink (roll, pitch, yaw) (NED/FRD) [rad].

    Returns
    -------
    roll, pitch, yaw : float
        ``phi``, ``-theta`` and ``pi/2 - psi`` wrapped to ``(-pi, pi]``.
    """
    return phi, -theta, yaw_ned_from_psi(psi)


@numba.njit("UniTuple(float64, 3)(float64, float64, float64)", cache=True)
def euler_frd_to_core(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """MAVLink (roll, pitch, yaw) (NED/FRD) -> core (phi, theta, psi) [rad]."""
    return roll, -pitch, psi_from_yaw_ned(yaw)


@numba.njit("UniTuple(float64, 3)(float64, float64, float64, float64, float64)", cache=True)
def body_rates_flu(phi: float, theta: float, phi_dot: float, theta_dot: float,
                   psi_dot: float) -> tuple[float, float, float]:
    """Body rates (p, q, r) in FLU [rad/s] from the ZYX Euler-angle rates of the core.

    The kinematics of ZYX angles: ``p = phi_dot - psi_dot sin(theta)``,
    ``q = theta_dot cos(phi) + psi_dot sin(phi) cos(theta)``,
    ``r = -theta_dot sin(phi) + psi_dot cos(phi) cos(theta)``.
    """
    sphi, cphi = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(theta), math.cos(theta)
    return (phi_dot - psi_dot * sth,
            theta_dot * cphi + psi_dot * sphi * cth,
            -theta_dot * sphi + psi_dot * cphi * cth)


@numba.njit("UniTuple(float64, 3)(float64, float64, float64, float64, float64)", cache=True)
def body_rates_frd(phi: float, theta: float, phi_dot: float, theta_dot: float,
                   psi_dot: float) -> tuple[float, float, float]:
    """Body rates (rollspeed, pitchspeed, yawspeed) in FRD [rad/s], as ATTITUDE carries them."""
    p, q, r = body_rates_flu(phi, theta, phi_dot, theta_dot, psi_dot)
    return p, -q, -r


@numba.njit("UniTuple(float64, 4)(float64, float64, float64)", cache=True)
def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of the ZYX Euler angles [rad] (Hamilton, scalar first).

    Given MAVLink (roll, pitch, yaw) it is the NED <- FRD rotation ATTITUDE_QUATERNION carries.
    """
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


@dataclass(frozen=True)
class GeodeticOrigin:
    """The geodetic point at the core frame's origin (and MAVLink's local NED origin).

    Attributes
    ----------
    lat_deg, lon_deg : float
        WGS-84 latitude and longitude [deg].
    alt_m : float
        Altitude of the origin [m] (treated as height above the ellipsoid, see module notes).
    """

    lat_deg: float
    lon_deg: float
    alt_m: float

    def __post_init__(self):
        if not (math.isfinite(self.lat_deg) and -90.0 <= self.lat_deg <= 90.0):
            raise ValueError(f"latitude must be in [-90, 90] deg, got {self.lat_deg}")
        if not (math.isfinite(self.lon_deg) and -180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"longitude must be in [-180, 180] deg, got {self.lon_deg}")
        if not math.isfinite(self.alt_m):
            raise ValueError("altitude must be finite")

    def to_global(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        """Core position (East, North, Up) [m] -> (lat [deg], lon [deg], alt [m])."""
        lat, lon, alt = pymap3d.enu2geodetic(x, y, z, self.lat_deg, self.lon_deg, self.alt_m)
        return float(lat), float(lon), float(alt)

    def to_local(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """(lat [deg], lon [deg], alt [m]) -> core position (East, North, Up) [m]."""
        e, n, u = pymap3d.geodetic2enu(lat_deg, lon_deg, alt_m, self.lat_deg, self.lon_deg, self.alt_m)
        return float(e), float(n), float(u)
