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

Global positions: WGS-84 about the origin, pymap3d's formulas (ENU -> ECEF -> geodetic by You
(2000), and back) in the same order of operations, with the origin's ECEF point and its sines
and cosines computed once (:class:`GeodeticOrigin`): plain ``math`` on floats instead of a
pymap3d call per message (~185 us: numpy on 0-d arrays). tests/test_geodetic.py holds pymap3d
as the reference (1e-9 deg, 1 mm, and GLOBAL_POSITION_INT's integers). Altitudes are treated as
height above the ellipsoid, i.e. the geoid separation is ignored (the simulated world is flat
ground at the home altitude, and a constant offset would only shift every altitude alike).

Everything here is plain-float math: no arrays, so callers at telemetry rate allocate little.
The scalar maps are numba functions, so the log's block conversion (`autopilot.logs.ulog`) calls
these very formulas from its compiled kernels. They compile (or load from numba's cache) on first
use, not at import: importing this module costs no LLVM start-up, so `gcs --help` stays fast.
Hosts of a flight call :func:`compile_signatures` before their loop starts: it compiles the float64
signatures and freezes them (no compilation in flight, ints are taken as floats, as with eager
signatures).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import pymap3d

__all__ = [
    "wrap_pi",
    "rotate_ned_to_frd",
    "enu_to_ned",
    "ned_to_enu",
    "euler_core_to_frd",
    "euler_from_quaternion",
    "euler_frd_to_core",
    "yaw_ned_from_psi",
    "psi_from_yaw_ned",
    "body_rates_flu",
    "flu_to_frd",
    "body_rates_frd",
    "quaternion_from_euler",
    "GeodeticOrigin",
    "compile_signatures",
]

_SIGNATURES: list = []  # (dispatcher, signature) of every scalar map, for compile_signatures


def _scalar_map(signature: str):
    """``numba.njit(cache=True)``, compiled lazily; `compile_signatures` compiles `signature`."""
    def wrap(fn):
        dispatcher = numba.njit(cache=True)(fn)
        _SIGNATURES.append((dispatcher, signature))
        return dispatcher
    return wrap


def compile_signatures() -> None:
    """Compile the float64 signatures of the scalar maps and freeze them (idempotent).

    After this call no argument type compiles a new specialisation (ints convert to float64),
    so a loop that calls these maps never compiles in flight. About 0.1-0.5 s the first time in
    a process (numba's cache), nothing afterwards.
    """
    for dispatcher, signature in _SIGNATURES:
        if dispatcher._can_compile:
            dispatcher.compile(signature)
            dispatcher.disable_compile()


@_scalar_map("float64(float64)")
def wrap_pi(angle: float) -> float:
    """Wrap an angle [rad] to ``(-pi, pi]``."""
    a = np.fmod(angle + math.pi, 2.0 * math.pi)  # exact, as math.fmod (which numba lacks)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


@_scalar_map("UniTuple(float64, 3)(float64, float64, float64)")
def enu_to_ned(x: float, y: float, z: float) -> tuple[float, float, float]:
    """Core (East, North, Up) vector -> (North, East, Down); positions [m] or velocities [m/s]."""
    return y, x, -z


@_scalar_map("UniTuple(float64, 3)(float64, float64, float64)")
def ned_to_enu(north: float, east: float, down: float) -> tuple[float, float, float]:
    """(North, East, Down) vector -> core (x = East, y = North, z = Up)."""
    return east, north, -down


@_scalar_map("UniTuple(float64, 3)(float64, float64, float64)")
def flu_to_frd(forward: float, left: float, up: float) -> tuple[float, float, float]:
    """Body vector Forward-Left-Up (the core's, the plant's raw sensors) -> Forward-Right-Down."""
    return forward, -left, -up


@_scalar_map("float64(float64)")
def yaw_ned_from_psi(psi: float) -> float:
    """Core yaw ``psi`` (from East, counter-clockwise) -> NED yaw (from North, clockwise) [rad]."""
    return wrap_pi(0.5 * math.pi - psi)


@_scalar_map("float64(float64)")
def psi_from_yaw_ned(yaw_ned: float) -> float:
    """NED yaw [rad] -> core yaw ``psi`` [rad], wrapped to ``(-pi, pi]``."""
    return wrap_pi(0.5 * math.pi - yaw_ned)


@_scalar_map("UniTuple(float64, 3)(float64, float64, float64)")
def euler_core_to_frd(phi: float, theta: float, psi: float) -> tuple[float, float, float]:
    """Core ZYX Euler angles (ENU/FLU) -> MAVLink (roll, pitch, yaw) (NED/FRD) [rad].

    Returns
    -------
    roll, pitch, yaw : float
        ``phi``, ``-theta`` and ``pi/2 - psi`` wrapped to ``(-pi, pi]``.
    """
    return phi, -theta, yaw_ned_from_psi(psi)


@_scalar_map("UniTuple(float64, 3)(float64, float64, float64)")
def euler_frd_to_core(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """MAVLink (roll, pitch, yaw) (NED/FRD) -> core (phi, theta, psi) [rad]."""
    return roll, -pitch, psi_from_yaw_ned(yaw)


@_scalar_map("UniTuple(float64, 3)(float64, float64, float64, float64, float64)")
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


@_scalar_map("UniTuple(float64, 3)(float64, float64, float64, float64, float64)")
def body_rates_frd(phi: float, theta: float, phi_dot: float, theta_dot: float,
                   psi_dot: float) -> tuple[float, float, float]:
    """Body rates (rollspeed, pitchspeed, yawspeed) in FRD [rad/s], as ATTITUDE carries them."""
    p, q, r = body_rates_flu(phi, theta, phi_dot, theta_dot, psi_dot)
    return p, -q, -r


def rotate_ned_to_frd(q, v) -> tuple[float, float, float]:
    """Vector `v` in NED -> body FRD, with the attitude quaternion q = (w, x, y, z) (NED <- FRD):
    v_b = q* v q = R(q)^T v (a rotation by the attitude, not a change of the frame convention)."""
    w, x, y, z = q
    vx, vy, vz = v
    r00, r01, r02 = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    r10, r11, r12 = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    r20, r21, r22 = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    return (r00 * vx + r10 * vy + r20 * vz, r01 * vx + r11 * vy + r21 * vz, r02 * vx + r12 * vy + r22 * vz)


@_scalar_map("UniTuple(float64, 4)(float64, float64, float64)")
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


def euler_from_quaternion(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw) [rad] of a unit quaternion (w, x, y, z), the inverse
    of `quaternion_from_euler` (pitch clipped to [-pi/2, pi/2] at the singularity); for a
    MAVLink FRD/NED quaternion (SET_ATTITUDE_TARGET) the MAVLink angles."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(2.0 * (w * y - z * x), 1.0)))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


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
        lat0, lon0 = math.radians(self.lat_deg), math.radians(self.lon_deg)
        consts = (math.sin(lat0), math.cos(lat0), math.sin(lon0), math.cos(lon0),
                  *_geodetic_to_ecef(lat0, lon0, self.alt_m))
        object.__setattr__(self, "_c", consts)  # (sin, cos of lat0, lon0; x0, y0, z0 [m]) of the origin

    def to_global(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        """Core position (East, North, Up) [m] -> (lat [deg], lon [deg], alt [m]).

        pymap3d.enu2geodetic's operations (enu2uvw, enu2ecef, ecef2geodetic), the origin's part
        precomputed, with Python's hypot (C's, as numpy calls it, costs 2-5 us a call on
        scalars): within an ulp or two of pymap3d, so the int32 1e-7 deg and mm fields, and
        float32 altitudes, it fills are pymap3d's (tests/autopilot/mavlink/test_geodetic.py).
        `to_local`, whose output is flown, keeps C's hypot and pymap3d's bits."""
        slat0, clat0, slon0, clon0, x0, y0, z0 = self._c
        t = clat0 * z - slat0 * y
        w = slat0 * z + clat0 * y
        u = clon0 * t - slon0 * x
        v = slon0 * t + clon0 * x
        return _ecef_to_geodetic(x0 + u, y0 + v, z0 + w, math.hypot)

    def to_local(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """(lat [deg], lon [deg], alt [m]) -> core position (East, North, Up) [m].

        pymap3d.geodetic2enu's operations (geodetic2ecef, uvw2enu), the origin's part precomputed."""
        slat0, clat0, slon0, clon0, x0, y0, z0 = self._c
        xe, ye, ze = _geodetic_to_ecef(math.radians(lat_deg), math.radians(lon_deg), alt_m)
        u, v, w = xe - x0, ye - y0, ze - z0
        t = clon0 * u + slon0 * v
        east = -slon0 * u + clon0 * v
        up = clat0 * t + slat0 * w
        north = -slat0 * t + clat0 * w
        return east, north, up


_A = 6378137.0                     # WGS-84 semi-major axis [m] (pymap3d's Ellipsoid "wgs84")
_B = 6356752.31424518              # semi-minor axis [m]
_E = math.sqrt(_A**2 - _B**2)      # linear eccentricity [m]


def _hypot(a: float, b: float) -> float:
    """C's hypot, as numpy (and so pymap3d) calls it; math.hypot rounds differently in the
    last bit, which moved 1.7 % of pymap3d's results by an ulp (tests/test_geodetic.py)."""
    return float(np.hypot(a, b))


def _geodetic_to_ecef(lat: float, lon: float, alt: float) -> tuple[float, float, float]:
    """pymap3d.geodetic2ecef, radians in, [m] out."""
    n = _A**2 / _hypot(_A * math.cos(lat), _B * math.sin(lat))
    return ((n + alt) * math.cos(lat) * math.cos(lon), (n + alt) * math.cos(lat) * math.sin(lon),
            (n * (_B / _A) ** 2 + alt) * math.sin(lat))


def _ecef_to_geodetic(x: float, y: float, z: float, hypot=_hypot) -> tuple[float, float, float]:
    """pymap3d.ecef2geodetic (You 2000, eqs. 4a-4c, 7, 13) for a point off the axis and the
    centre; (lat [deg], lon [deg], alt [m]). On the polar axis pymap3d itself answers.
    `hypot`: C's (pymap3d's bits) or Python's (faster, an ulp apart in a few % of calls)."""
    r = math.sqrt(x**2 + y**2 + z**2)
    u = math.sqrt(0.5 * (r**2 - _E**2) + 0.5 * hypot(r**2 - _E**2, 2 * _E * z))
    hxy = hypot(x, y)
    if math.isclose(u, 0, abs_tol=1e-8) or math.isclose(hxy, 0, abs_tol=1e-8):  # numpy.isclose's atol
        lat, lon, alt = pymap3d.ecef2geodetic(x, y, z)
        return float(lat), float(lon), float(alt)
    hue = hypot(u, _E)
    beta = math.atan(hue / u * z / hxy)
    beta += ((_B * u - _A * hue + _E**2) * math.sin(beta)) / (_A * hue * 1 / math.cos(beta) - _E**2 * math.cos(beta))
    lat = math.atan(_A / _B * math.tan(beta))
    lon = math.atan2(y, x)
    alt = hypot(z - _B * math.sin(beta), hxy - _A * math.cos(beta))
    if x**2 / _A**2 + y**2 / _A**2 + z**2 / _B**2 < 1:  # inside the ellipsoid
        alt = -alt
    return math.degrees(lat), math.degrees(lon), alt
