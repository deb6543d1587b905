"""Legs through waypoints at speed (not in the paper): PX4's corner speed and a corner blend.

A mission waypoint with hold time 0 is flown through, as PX4's multicopter flies it: the
vehicle arrives at the corner at the speed PX4's `computeMaxSpeedInWaypoint` gives for the angle
between the legs,

    v_corner = sqrt(MPC_XY_TRAJ_P * MPC_ACC_HOR * R * tan(alpha / 2)),

``alpha`` the angle at the waypoint between the incoming and the outgoing leg (pi straight on, 0
a U-turn) and ``R`` the waypoint's acceptance radius, capped by the cruise speed and by the speed
it can still brake from on the next leg (PX4's `computeMaxSpeedFromDistance`); a corner that
climbs or descends more than the vertical acceptance radius, or whose next waypoint lies within
the radius, is a stop (speed 0), as in PX4's `computeStartXYSpeedFromWaypoints`.

PX4 computes this online; here the whole chain of legs is planned when it starts, from segments
of the core's kinds (`autopilot.control.trajectories`):

* straight pieces along each leg: change the speed from the entry speed to the cruise speed,
  cruise, change it to the exit speed; each change jerk-limited as PX4's VelocitySmoothing
  profiles it (`speed_change`: acceleration ramp, constant acceleration, ramp, within
  MPC_ACC_HOR and MPC_JERK_AUTO), so a 20 m leg reaches 5 m/s where a single degree-9 speed-up
  segment (`cruise_segments`, the go-to legs) takes about twice as long and far to get there;
* a corner blend at each fly-through waypoint: the degree-9 Bernstein segment (scipy's
  ``BPoly.from_derivatives``) from the incoming leg at distance ``d`` before the waypoint to the
  outgoing leg ``d`` after it, at the corner speed with zero acceleration, jerk and snap at both
  ends (so the chain is C4), flown in the time the two straight pieces would take
  (``T = 2 d / v``). Its shape scales with ``d``: its peak acceleration is ``A v^2 / d``, its
  peak jerk ``J v^3 / d^2`` and its closest approach to the waypoint ``e d`` (A, J, e of the
  angle only), so ``d`` is the shortest within MPC_ACC_HOR and MPC_JERK_AUTO, and the corner
  speed is lowered where the blend would pass farther than half the acceptance radius from the
  waypoint (the other half is the tracking error's).

Where a straight piece is too short for its entry and exit speeds, the faster of its two
corners is slowed (by 15 % a step, to a stop) until every piece fits.

Frames: the core's (x East, y North, z Up) [m]; times [s].
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from autopilot.control.trajectories import (
    BernsteinSegment,
    KinematicLimits,
    LinearSegment,
    Segment,
    _speed_along,
    _state_coefficients,
    segment_peaks,
)

__all__ = ["CornerSettings", "corner_speed", "max_speed_from_distance", "corner_blend", "chain_segments",
           "Chain"]

V_STOP = 0.1
"""A corner slower than this [m/s] is flown as a stop."""
DEVIATION_SHARE = 0.5
"""Share of the acceptance radius the blend may pass from the waypoint (the rest is the
tracking error's)."""
MIN_HALF_LENGTH = 0.2
"""Shortest corner blend half-length [m] (a nearly straight corner needs none; this keeps the
blend's duration well above the rounding of its high derivatives)."""
SLOW_DOWN = 0.85
"""Factor a corner's speed is lowered by when a straight piece next to it cannot fit."""


@dataclass(frozen=True)
class CornerSettings:
    """How corners are flown (PX4's parameters).

    Attributes
    ----------
    traj_gain : float
        MPC_XY_TRAJ_P: share of MPC_ACC_HOR a corner's speed is computed with [-].
    alt_radius : float
        NAV_MC_ALT_RAD: a corner whose legs climb or descend more than this [m] is a stop.
    """

    traj_gain: float = 0.5
    alt_radius: float = 0.8


def max_speed_from_distance(jerk: float, accel: float, distance: float, final_speed: float) -> float:
    """PX4's `computeMaxSpeedFromDistance`: the highest speed [m/s] from which a vehicle braking
    at `accel` [m/s^2] (reached after 2 accel / jerk [s]) is at `final_speed` [m/s] after
    `distance` [m]: the root of ``v^2 + (4 a^2 / j) v - (2 a D + v_f^2) = 0``."""
    b = 4.0 * accel**2 / jerk
    c = -2.0 * accel * max(distance, 0.0) - final_speed**2
    return 0.5 * (-b + math.sqrt(b * b - 4.0 * c))


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-12 else np.zeros_like(v)


def corner_speed(start, corner, after, radius: float, limits: KinematicLimits,
                 settings: CornerSettings) -> float:
    """Speed [m/s] at `corner` [m] on the way from `start` to `after` (PX4's
    `computeStartXYSpeedFromWaypoints` for the corner): sqrt(MPC_XY_TRAJ_P a R tan(alpha/2))
    within the cruise speed and the braking speed over the next leg; 0 where PX4 stops (the
    legs climb or descend more than `settings.alt_radius`, or `after` lies within `radius`)."""
    start, corner, after = (np.asarray(x, dtype=float) for x in (start, corner, after))
    next_xy = float(np.hypot(*(after - corner)[:2]))
    if (next_xy <= 1e-3 or next_xy < radius or abs(corner[2] - start[2]) >= settings.alt_radius
            or abs(after[2] - corner[2]) >= settings.alt_radius):
        return 0.0
    cos_alpha = float(np.clip(np.dot(_unit((corner - start)[:2]), _unit((corner - after)[:2])), -1.0, 1.0))
    alpha = min(max(math.acos(cos_alpha), 0.0), math.pi - 1e-6)
    v_turn = math.sqrt(settings.traj_gain * limits.a_xy * radius * math.tan(alpha / 2.0))
    v_exit = max_speed_from_distance(limits.j_xy, limits.a_xy, next_xy, 0.0)
    return min(v_turn, v_exit, limits.v_xy)


def corner_blend(t0: float, corner, u_in, u_out, speed: float, half_length: float,
                 duration: float | None = None) -> BernsteinSegment:
    """The corner blend from ``corner - d u_in`` to ``corner + d u_out`` [m] (``d`` =
    `half_length`) at `speed` [m/s] along the unit directions of the legs, zero acceleration, jerk
    and snap at both ends, on ``[t0, t0 + duration]`` [s] (default ``2 d / v``, the straight
    pieces' time): the degree-9 Bernstein polynomial matching those derivatives at both ends
    (``BPoly.from_derivatives``)."""
    from scipy.interpolate import BPoly  # 0.3 s of imports: not on every start-up's path (the
    # split vehicle's warm-up loads it before its flight, `autopilot.shells.vehicle_warm_up`)

    c, u1, u2 = (np.asarray(x, dtype=float) for x in (corner, u_in, u_out))
    T = 2.0 * half_length / speed if duration is None else float(duration)
    z = np.zeros(3)
    bp = BPoly.from_derivatives([0.0, T], [[c - half_length * u1, speed * u1, z, z, z],
                                           [c + half_length * u2, speed * u2, z, z, z]])
    return BernsteinSegment(t0, t0 + T, bp.c[:, 0, :])


@dataclass(frozen=True)
class _Shape:
    """The unit blend (v = 1 m/s, d = 1 m) of one turn: its duration factor k (T = 2 k d / v),
    peak horizontal speed, acceleration and jerk and closest approach to the corner; the rest
    scale as v, v^2 / d, v^3 / d^2 and d."""

    k: float
    speed: float
    accel: float
    jerk: float
    approach: float


_K_GRID = np.arange(1.0, 0.449, -0.01)
_T_GRID = np.linspace(0.0, 1.0, 201)


@lru_cache(maxsize=512)
def _blend_shape(cos_turn: float) -> _Shape:
    """The unit blend of the turn whose cosine is `cos_turn`, with the largest duration factor
    k in [0.45, 1] whose speed stays above 0.95 v (the corner flown at about its speed: k = 1
    dips to 0.71 v in a right angle, a shorter blend swings faster through its middle); the
    smallest k if none does (turns sharper than about 150 deg, whose PX4 speed is low anyway)."""
    th = math.acos(cos_turn)
    u_out = (math.cos(th), math.sin(th), 0.0)
    for k in _K_GRID:
        seg = corner_blend(0.0, np.zeros(3), (1.0, 0.0, 0.0), u_out, 1.0, 1.0, 2.0 * k)
        d = seg.derivatives(_T_GRID * seg.duration, 1)
        if float(np.min(np.linalg.norm(d[1], axis=1))) >= 0.95:
            break
    pk = segment_peaks(seg.coeffs, seg.duration)
    approach = float(np.min(np.linalg.norm(d[0], axis=1)))
    return _Shape(float(k), float(pk[0]), float(pk[3]), float(pk[6]), approach)


def _shape(u_in, u_out) -> _Shape:
    return _blend_shape(round(float(np.clip(np.dot(u_in, u_out), -1.0, 1.0)), 4))


def _half_length(shape: _Shape, speed: float, limits: KinematicLimits) -> float:
    """Shortest blend half-length [m] at `speed` within the acceleration and jerk limits
    (at least MIN_HALF_LENGTH)."""
    return max(shape.accel * speed**2 / limits.a_xy, math.sqrt(shape.jerk * speed**3 / limits.j_xy),
               MIN_HALF_LENGTH)


def _highest_speed(shape: _Shape, radius: float, limits: KinematicLimits) -> float:
    """Highest corner speed [m/s] whose shortest blend passes within DEVIATION_SHARE * radius of
    the waypoint and stays within the cruise speed (closed forms of `_half_length`)."""
    v = limits.v_xy / shape.speed
    if shape.approach > 1e-9:
        d_max = DEVIATION_SHARE * radius / shape.approach
        v = min(v, math.sqrt(d_max * limits.a_xy / max(shape.accel, 1e-12)),
                (limits.j_xy * d_max**2 / max(shape.jerk, 1e-12)) ** (1.0 / 3.0))
    return v


_S_JERK = 35.0 / 16.0
"""Peak of the smooth step's derivative: the acceleration ramps as S(tau) = 35 tau^4 - 84 tau^5 +
70 tau^6 - 20 tau^7 (zero jerk and snap at both ends), whose derivative 140 tau^3 (1 - tau)^3
peaks at 35/16 in the middle."""
_S_DRIFT = 5.0 / 36.0
"""int_0^1 (1 - tau) S(tau) dtau: the ramp's distance beyond v0 T is a T^2 times this."""


def _ramp(dv: float, accel: float, jerk: float) -> tuple[float, float, float]:
    """(ramp time T_j [s], constant-acceleration time T_c [s], acceleration [m/s^2]) of a speed
    change by `dv` > 0 [m/s] within `accel` [m/s^2] and `jerk` [m/s^3]: the acceleration ramps up
    in T_j = 35/16 a / j, holds, ramps down; a change smaller than a T_j ramps to a lower peak."""
    t_j = _S_JERK * accel / jerk
    if dv < accel * t_j:
        accel = math.sqrt(dv * jerk / _S_JERK)
        t_j = _S_JERK * accel / jerk
    return t_j, max(dv - accel * t_j, 0.0) / accel, accel


def _change_time(dv: float, accel: float, jerk: float) -> float:
    """Duration [s] of a speed change by |dv| [m/s] (`speed_change`)."""
    if abs(dv) < 1e-9:
        return 0.0
    t_j, t_c, _ = _ramp(abs(dv), accel, jerk)
    return 2.0 * t_j + t_c


def _ramp_coefficients(start, end, T: float) -> np.ndarray:
    """The (10, 3) Bernstein coefficients of the degree-9 segment on [0, T] [s] from position,
    velocity and acceleration `start` to `end` with zero jerk and snap at both ends: the first
    five from the start state, the last five from the end state in reversed time (the k-th
    derivative changes sign by (-1)^k); what ``BPoly.from_derivatives`` gives, without its
    solve (the chain plans dozens of these at once)."""
    z = np.zeros(3)
    (p0, v0, a0), (p1, v1, a1) = start, end
    head = _state_coefficients((p0, v0, a0, z), T)
    tail = _state_coefficients((p1, -v1, a1, z), T)[::-1]
    return np.vstack([head, tail])


def speed_change(t0: float, p, u, s0: float, s1: float, accel: float, jerk: float) -> list[Segment]:
    """A jerk-limited speed change along the unit direction `u` from `s0` to `s1` [m/s], from `p`
    [m] at `t0` [s], as PX4's VelocitySmoothing profiles it (ramp, constant acceleration, ramp;
    here the ramps are smooth steps, so the acceleration is C2): the ramps are degree-9 Bernstein
    segments (``BPoly.from_derivatives``), the constant acceleration a degree-2 one. Its velocity is
    point-symmetric about its middle, so it covers (s0 + s1)/2 times its duration [m]."""
    dv = s1 - s0
    if abs(dv) < 1e-9:
        return []
    p, u = np.asarray(p, dtype=float), np.asarray(u, dtype=float)
    t_j, t_c, a = _ramp(abs(dv), accel, jerk)
    a = math.copysign(a, dv)
    z = np.zeros(3)
    v1 = s0 + 0.5 * a * t_j
    p1 = p + (s0 * t_j + a * t_j**2 * _S_DRIFT) * u
    ramp_in = _ramp_coefficients((p, s0 * u, z), (p1, v1 * u, a * u), t_j)
    segments: list[Segment] = [BernsteinSegment(t0, t0 + t_j, ramp_in)]
    t, p2, v2 = t0 + t_j, p1, v1
    if t_c > 1e-9:
        g = np.array([p1, p1 + 0.5 * v1 * t_c * u, p1 + (v1 * t_c + 0.5 * a * t_c**2) * u])
        segments.append(BernsteinSegment(t, t + t_c, g))
        t, p2, v2 = t + t_c, g[2], v1 + a * t_c
    p3 = p2 + (v2 * t_j + a * t_j**2 * (0.5 - _S_DRIFT)) * u
    segments.append(BernsteinSegment(t, t + t_j, _ramp_coefficients((p2, v2 * u, a * u), (p3, s1 * u, z), t_j)))
    return segments


def _fits(u, length: float, s0: float, s1: float, limits: KinematicLimits) -> bool:
    """A line of `length` [m] along `u` can change the speed from `s0` to `s1` [m/s] (through
    the larger of the two)."""
    if length < 0.0:
        return False
    a_z = min(limits.a_up, limits.a_dn)
    accel = _speed_along(u, limits.a_xy, a_z, a_z)
    jerk = _speed_along(u, limits.j_xy, limits.j_z, limits.j_z)
    lo = max(s0, s1)
    d = 0.5 * (s0 + lo) * _change_time(lo - s0, accel, jerk) + 0.5 * (lo + s1) * _change_time(lo - s1, accel, jerk)
    return d <= length + 1e-9


def _line_piece(t0: float, p, u, length: float, s0: float, s1: float, limits: KinematicLimits) -> list[Segment] | None:
    """Segments along the line from `p` (speed `s0`) to ``p + length u`` (speed `s1`) [m, m/s]:
    `speed_change` to the highest speed the line allows within `limits` (bisection where it is
    too short to reach the cruise speed), cruise, `speed_change` to `s1`; None if `length` is
    too short to change from `s0` to `s1`."""
    p, u = np.asarray(p, dtype=float), np.asarray(u, dtype=float)
    a_z = min(limits.a_up, limits.a_dn)
    v_top = _speed_along(u, limits.v_xy, limits.v_up, limits.v_dn)
    accel = _speed_along(u, limits.a_xy, a_z, a_z)
    jerk = _speed_along(u, limits.j_xy, limits.j_z, limits.j_z)

    def distance(v):
        return (0.5 * (s0 + v) * _change_time(v - s0, accel, jerk)
                + 0.5 * (v + s1) * _change_time(v - s1, accel, jerk))

    lo = max(s0, s1)
    if not _fits(u, length, s0, s1, limits):
        return None
    v = max(v_top, lo)
    if distance(v) > length:
        hi, v = v, lo
        for _ in range(40):
            mid = 0.5 * (v + hi)
            v, hi = (mid, hi) if distance(mid) <= length else (v, mid)
    segments = speed_change(t0, p, u, s0, v, accel, jerk)
    t = segments[-1].t1 if segments else t0
    d_up = 0.5 * (s0 + v) * _change_time(v - s0, accel, jerk)
    d_dn = 0.5 * (v + s1) * _change_time(v - s1, accel, jerk)
    cruise = length - d_up - d_dn
    if cruise > 1e-6 and v > 1e-9:
        segments.append(LinearSegment(t, t + cruise / v, p + d_up * u, v * u))
        t += cruise / v
    segments += speed_change(t, p + (length - d_dn) * u, u, v, s1, accel, jerk)
    return segments


@dataclass
class Chain:
    """A planned chain: its segments in time order and, for each waypoint, the time [s] the
    reference passes it (the middle of its blend; for the last, the end)."""

    segments: list
    pass_times: list
    speeds: list
    """The speed [m/s] the reference passes each waypoint at (0: a stop)."""


def chain_segments(t0: float, start, points, radii, limits: KinematicLimits, settings: CornerSettings) -> Chain:
    """Legs from rest at `start` through `points` [m] (each passed within its radius of `radii`
    [m]) to rest at the last, from `t0` [s] (module docstring: corner speeds, blends, pieces)."""
    pts = [np.asarray(start, dtype=float)] + [np.asarray(b, dtype=float) for b in points]
    n = len(pts) - 1
    lengths = [float(np.linalg.norm(pts[i] - pts[i - 1])) for i in range(1, n + 1)]
    dirs = [_unit(pts[i] - pts[i - 1]) for i in range(1, n + 1)]   # dirs[i-1]: leg into point i
    speeds = [0.0] * (n + 1)
    for i in range(1, n):
        if lengths[i - 1] < 1e-6 or lengths[i] < 1e-6:
            continue
        v = corner_speed(pts[i - 1], pts[i], pts[i + 1], radii[i - 1], limits, settings)
        v = min(v, _highest_speed(_shape(dirs[i - 1], dirs[i]), radii[i - 1], limits))
        speeds[i] = v if v >= V_STOP else 0.0

    def half(i):
        if 0 < i < n and speeds[i] > 0:
            return _half_length(_shape(dirs[i - 1], dirs[i]), speeds[i], limits)
        return 0.0

    while True:   # slow the corners until every straight piece fits (cheap: closed forms)
        halves = [half(i) for i in range(n + 1)]
        bad = next((i for i in range(1, n + 1)
                    if not _fits(dirs[i - 1], lengths[i - 1] - halves[i - 1] - halves[i], speeds[i - 1], speeds[i],
                                 limits)), None)
        if bad is None:
            break
        j = bad - 1 if speeds[bad - 1] >= speeds[bad] else bad   # the faster end of the piece
        speeds[j] = speeds[j] * SLOW_DOWN if speeds[j] * SLOW_DOWN >= V_STOP else 0.0
    pieces = []
    t = t0
    for i in range(1, n + 1):
        length = lengths[i - 1] - halves[i - 1] - halves[i]
        p = pts[i - 1] + halves[i - 1] * dirs[i - 1]
        segs = ([] if length < 1e-6 and abs(speeds[i - 1] - speeds[i]) < 1e-6 else
                _line_piece(t, p, dirs[i - 1], length, speeds[i - 1], speeds[i], limits))
        pieces.append(segs)
        t = segs[-1].t1 if segs else t
        if 0 < i < n and speeds[i] > 0:
            T = 2.0 * _shape(dirs[i - 1], dirs[i]).k * halves[i] / speeds[i]
            blend = corner_blend(t, pts[i], dirs[i - 1], dirs[i], speeds[i], halves[i], T)
            pieces.append([blend])
            t = blend.t1
    segments = [s for group in pieces for s in group]
    pass_times = []
    k = 0
    for i in range(1, n + 1):
        k += 1   # the piece into point i
        if 0 < i < n and speeds[i] > 0:
            blend = pieces[k][0]
            pass_times.append(0.5 * (blend.t0 + blend.t1))
            k += 1
        else:
            before = [s for group in pieces[:k] for s in group]
            pass_times.append(before[-1].t1 if before else t0)
    return Chain(segments, pass_times, speeds[1:])
