"""Offboard acceleration targets: the position reference integrates them (pure).

PX4 (mavlink_receiver `handle_message_set_position_target_local_ned`) takes the acceleration
of SET_POSITION_TARGET_* into its trajectory set-point: alone, the multicopter position
control turns it into attitude and thrust (`PositionControl::_accelerationControl`); with a
position or velocity it is a feed-forward added to the velocity loop's output. An acceleration
flagged as a force (POSITION_TARGET_TYPEMASK_FORCE_SET) is refused ("force not supported").

Here the cascade follows a position reference (the outer loops (10)-(12) take p_d only), so
the simplest honest mapping is to put the acceleration into that reference: from the current
reference state (p0, v0, a0) the reference's acceleration ramps at MPC_JERK_MAX to the target
a and stays there, so its velocity is v0 + the integral of the commanded acceleration and its
position the double integral. The position PI (12) and velocity P (11) track it; with the PI's
integral the loop is type 2, so the vehicle's velocity settles on the reference's (no steady
error on a constant acceleration) and its acceleration follows the commanded one with the
loop's lag. Unlike PX4 (open-loop: wind blows an acceleration-only vehicle away) the vehicle
closes the loop on the integrated reference, so it keeps the integrated velocity in wind too.

With a velocity target the acceleration is its feed-forward, the rate at which the sender's
velocity changes: when the reference is within VELOCITY_MATCH of the target velocity v (a
stream that the reference follows), every target re-starts the reference at v (a velocity step
of at most VELOCITY_MATCH; the position reference stays continuous) accelerating at a for at
most FEEDFORWARD_T, then at constant velocity. A consistent stream (v_k+1 = v_k + a_k dt) is
so followed without lag, and a stream that repeats one (v, a) is flown at v (the sawtooth of
a dt between targets averages v + a dt / 2), as PX4's velocity loop ends at v with its
integral. A target without a feed-forward that follows one starts from the reference's position
and velocity without its acceleration (`drop_feedforward`): the feed-forward's acceleration
was the sender's, it ends with its stream. A target farther than VELOCITY_MATCH is first reached by the navigator's
jerk-limited velocity transition (`Navigator.fly_velocity`), its feed-forward unused.

Bounds: the horizontal acceleration is scaled to min(MPC_ACC_HOR, g tan MPC_TILTMAX_AIR), the
vertical one clipped to [-MPC_ACC_DOWN_MAX, MPC_ACC_UP_MAX]; once the reference velocity
reaches MPC_XY_VEL_MAX (horizontally) or MPC_Z_VEL_MAX_UP / _DN (vertically) the reference
flies on at that velocity. A descent stops 0.5 m above the ground, as for velocity targets.

Frames: the core's (x East, y North, z Up) [m, m/s, m/s^2].
"""
from __future__ import annotations

import math

import numpy as np

from autopilot import parameters as P
from autopilot.control.trajectories import LinearSegment, Segment, Trajectory
from autopilot.vehicle.navigator import Leg, cap_velocity
from quadwire.airframe import TABLE2

__all__ = ["AccelerationSegment", "AccelerationTargets", "bound_acceleration", "MAX_TARGET_ACCEL"]

MAX_TARGET_ACCEL = 50.0
"""Largest acceleration target accepted [m/s^2] (larger is refused; accepted ones are bounded
by the vehicle's limits, `bound_acceleration`)."""
ACCEL_HORIZON = 5.0
"""An acceleration target is flown this long [s], extended while the stream keeps it."""
VELOCITY_MATCH = 0.1
"""A velocity target this close to the reference's velocity [m/s] needs no transition."""
FEEDFORWARD_T = 0.5
"""Longest a velocity target's acceleration feed-forward is extrapolated [s] (PX4 needs a
stream faster than 2 Hz)."""
SATURATION_GRID = 0.01
"""Time grid on which the velocity cap is found [s] (the outer loop's step)."""


def bound_acceleration(accel, params) -> np.ndarray:
    """`accel` [m/s^2] within the vehicle's limits: horizontally scaled (direction kept) to
    min(MPC_ACC_HOR, g tan(MPC_TILTMAX_AIR)), vertically clipped to [-MPC_ACC_DOWN_MAX,
    MPC_ACC_UP_MAX]."""
    a = np.array(accel, dtype=float)
    a_xy_max = min(params[P.MPC_ACC_HOR], TABLE2.g * math.tan(math.radians(params[P.MPC_TILTMAX_AIR])))
    h = math.hypot(a[0], a[1])
    if h > a_xy_max:
        a[:2] *= a_xy_max / h
    a[2] = min(max(a[2], -params[P.MPC_ACC_DOWN_MAX]), params[P.MPC_ACC_UP_MAX])
    return a


class AccelerationSegment(Segment):
    """From ``state = (p0, v0, a0, ...)`` at t0 the acceleration ramps linearly to `accel` in
    `t_ramp` [s], then stays constant:

        tau <= t_ramp: a = a0 + J tau, J = (accel - a0) / t_ramp
        tau >  t_ramp: a = accel

    position and velocity their integrals (C1 at t0 when a0 differs from the reference's, C2
    with the ramp: the reference's own acceleration is a0).
    """

    def __init__(self, t0: float, t1: float, state, accel, t_ramp: float):
        if not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0):
            raise ValueError(f"need finite t1 > t0, got t0={t0}, t1={t1}")
        self.t0, self.t1 = float(t0), float(t1)
        self.p0, self.v0, self.a0 = (np.array(x, dtype=float) for x in state[:3])
        self.accel = np.array(accel, dtype=float)
        self.t_ramp = max(float(t_ramp), 0.0)
        self.jerk = (self.accel - self.a0) / self.t_ramp if self.t_ramp > 0 else np.zeros(3)
        r = self.t_ramp
        self._p_r = self.p0 + self.v0 * r + self.a0 * r**2 / 2 + self.jerk * r**3 / 6
        self._v_r = self.v0 + self.a0 * r + self.jerk * r**2 / 2

    def derivatives(self, t: float | np.ndarray, order: int = 2) -> np.ndarray:
        tau = np.atleast_1d(np.asarray(t, dtype=float)) - self.t0
        out = np.zeros((int(order) + 1, tau.shape[0], 3))
        ramp = (tau <= self.t_ramp)[:, None]
        u = tau[:, None]
        s = u - self.t_ramp
        J, a0, a1 = self.jerk, self.a0, self.accel
        out[0] = np.where(ramp, self.p0 + self.v0 * u + a0 * u**2 / 2 + J * u**3 / 6,
                          self._p_r + self._v_r * s + a1 * s**2 / 2)
        if order >= 1:
            out[1] = np.where(ramp, self.v0 + a0 * u + J * u**2 / 2, self._v_r + a1 * s)
        if order >= 2:
            out[2] = np.where(ramp, a0 + J * u, a1)
        if order >= 3:
            out[3] = np.where(ramp, J, 0.0)
        return out


def _first_over_cap(seg: AccelerationSegment, params) -> float | None:
    """First time on the SATURATION_GRID where the segment's velocity exceeds MPC_XY_VEL_MAX or
    MPC_Z_VEL_MAX_UP / _DN (None: never within it)."""
    times = np.arange(seg.t0, seg.t1 + 1e-9, SATURATION_GRID)
    v = seg.derivatives(times, 1)[1]
    over = (np.hypot(v[:, 0], v[:, 1]) > params[P.MPC_XY_VEL_MAX]) | \
        (v[:, 2] > params[P.MPC_Z_VEL_MAX_UP]) | (v[:, 2] < -params[P.MPC_Z_VEL_MAX_DN])
    idx = np.flatnonzero(over)
    return None if idx.size == 0 else float(times[idx[0]])


def acceleration_trajectory(t: float, state, accel, params, horizon: float = ACCEL_HORIZON) -> Trajectory:
    """The reference from `state` (p, v, a, j) at t [s] accelerating at `accel` [m/s^2]
    (already bounded): ramp at MPC_JERK_MAX, constant for `horizon` [s], at constant velocity
    after it (for ACCEL_HORIZON) or from where the velocity cap is reached."""
    a = np.asarray(accel, dtype=float)
    t_ramp = float(np.linalg.norm(a - np.asarray(state[2], dtype=float))) / params[P.MPC_JERK_MAX]
    seg = AccelerationSegment(t, t + t_ramp + horizon, state, a, t_ramp)
    t_cap = _first_over_cap(seg, params)
    if t_cap is None:
        p_end, v_end, _ = seg.sample(seg.t1)
        return Trajectory([seg, LinearSegment(seg.t1, seg.t1 + ACCEL_HORIZON, p_end, v_end)])
    if t_cap <= t + 1e-9:   # already at the cap: fly on at the reference's velocity
        v = np.asarray(state[1], dtype=float)
        return Trajectory([LinearSegment(t, t + ACCEL_HORIZON, state[0], v)])
    seg = AccelerationSegment(t, t_cap, state, a, t_ramp)
    p_cap, v_cap, _ = seg.sample(t_cap)
    return Trajectory([seg, LinearSegment(t_cap, t_cap + ACCEL_HORIZON, p_cap, v_cap)])


class AccelerationTargets:
    """Flies offboard acceleration targets (alone, or a velocity target's feed-forward) on a
    navigator's reference.

    Parameters
    ----------
    params : ParameterRegistry
    navigator : Navigator
    """

    def __init__(self, params, navigator):
        self.params = params
        self.navigator = navigator
        self.flown = None
        """(acceleration, velocity or None) of the leg being flown, as targeted."""
        self.floor = False
        """A descent was stopped above the ground; the same target does not resume it."""
        self.feedforward = False
        """The leg flown is a velocity target's feed-forward extrapolation."""

    def fly(self, t: float, accel, velocity=None, new: bool = False) -> None:
        """Fly `accel` [m/s^2] (the feed-forward of the velocity target `velocity` [m/s] if
        given) from the current reference state. An acceleration alone equal to the one flown
        (and `new` False) keeps its leg; a velocity target re-starts the feed-forward."""
        nav = self.navigator
        key = (tuple(accel), None if velocity is None else tuple(velocity))
        leg = nav.leg
        same = self._same(key)
        if not new and same and velocity is None and leg is not None and leg.kind == "acceleration":
            return   # the same acceleration in progress
        self.floor = self.floor and same
        self.flown = key
        self.feedforward = False
        a = bound_acceleration(accel, self.params)
        if self.floor:   # stopped above the ground: no descent until the target changes
            a[2] = max(a[2], 0.0)
            if velocity is not None:
                velocity = (velocity[0], velocity[1], max(velocity[2], 0.0))
        state = nav.start_state(t)
        if velocity is None:
            self._follow(acceleration_trajectory(t, state, a, self.params), t)
            return
        v = cap_velocity(velocity, self.params)
        if float(np.linalg.norm(v - state[1])) > VELOCITY_MATCH:
            if new or not same or leg is None or leg.kind != "velocity":
                nav.fly_velocity(t, v)   # (the same target's transition in progress: kept)
            return
        start = (state[0], v, a, np.zeros(3))
        self._follow(acceleration_trajectory(t, start, a, self.params, FEEDFORWARD_T), t)
        self.feedforward = True

    def drop_feedforward(self, t: float) -> None:
        """If a feed-forward leg is flown, continue from the reference's position and velocity
        at t [s] without its acceleration (before a target without one is planned)."""
        if not self.feedforward:
            return
        self.feedforward = False
        self.flown = None
        p, v, _, _ = self.navigator.ref_state(t)
        self._follow(Trajectory([LinearSegment(t, t + ACCEL_HORIZON, p, v)]), t)

    def _same(self, key) -> bool:
        if self.flown is None or (key[1] is None) != (self.flown[1] is None):
            return False
        pairs = list(zip(key[0], self.flown[0]))
        if key[1] is not None:
            pairs += list(zip(key[1], self.flown[1]))
        return max(abs(a - b) for a, b in pairs) <= 1e-3

    def _follow(self, traj: Trajectory, t: float) -> None:
        nav = self.navigator
        nav.traj = traj
        nav.hold_point = tuple(float(c) for c in traj.end_point)
        nav.controller.fc.set_trajectory(traj, t)
        nav.leg = Leg(nav.hold_point, math.inf, "acceleration")

    def update(self, t: float) -> None:
        """Extend the leg when half its horizon is left; stop a descent 0.5 m above the ground
        (the vertical acceleration dropped and the vertical velocity braked to zero)."""
        nav = self.navigator
        leg, traj = nav.leg, nav.traj
        if leg is not None and leg.kind == "velocity":
            nav.velocity_update(t)
        if leg is None or leg.kind != "acceleration" or traj is None or self.flown is None:
            return
        p, v, _, _ = nav.ref_state(t)
        if not self.floor and v[2] < 0 and p[2] + 2.0 * v[2] < 0.5:
            self.floor = True
            nav.fly_velocity(t, (float(v[0]), float(v[1]), 0.0))
            nav.leg.kind = "acceleration"
        elif traj.t_end - t < 0.5 * ACCEL_HORIZON:
            self.fly(t, *self.flown, new=True)
