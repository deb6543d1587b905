"""The navigator: where the position reference goes (pure).

Legs (go to, take off, land, return to launch, hold, offboard velocity) are flown as the core's
degree-9 Bernstein segments (15)-(18). Every new leg starts from the current reference's
position, velocity, acceleration and jerk (`start_state`; from the measured position and
velocity when the vehicle is more than QP_REPLAN_ERR away from its reference), so the reference
the flight controller follows stays C3-continuous through any re-plan: a mode change, a second
go-to, an offboard switch, a mission restart. Segment durations are the shortest whose peak
speed, acceleration and jerk (checked on the derivative polynomials,
`autopilot.control.trajectories.plan_from_state`) respect the limits: the cruise and climb speeds
(MPC_XY_CRUISE, MPC_Z_V_AUTO_UP / _DN, MPC_TKO_SPEED, MPC_LAND_SPEED, DO_CHANGE_SPEED) capped
by MPC_XY_VEL_MAX / MPC_Z_VEL_MAX_UP / _DN, MPC_ACC_HOR, MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX and
MPC_JERK_AUTO (offboard velocity: MPC_JERK_MAX). A leg started while moving either flies one
segment from the moving state to its target or brakes to a stop first and flies a rest-to-rest
segment from there, whichever arrives sooner. Mission waypoints with hold time 0 are flown
through (`fly_chain`: PX4's corner speed, `autopilot.control.corners`). Hold brakes smoothly to
a stop; from the measured state (after STABILIZED or offboard attitude, whatever the speed) as
PX4's position controller brakes, jerk-limited at MPC_ACC_* (`_brake`,
`autopilot.control.trajectories.brake_segments`: at rest after v^2 / (2 a) + v a / (2 j)). The lemniscate
(19) is a mission pattern. Missions are sequenced by
:class:`~autopilot.vehicle.mission_sequencer.MissionSequencer`, the heading of the legs is
:class:`~autopilot.vehicle.heading.Heading`'s.

Frames: the core's (x East, y North, z Up, origin on the ground at the boot home) [m].
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from autopilot import parameters as P
from autopilot.control.corners import CornerSettings, chain_segments
from autopilot.control.trajectories import (
    BernsteinSegment,
    KinematicLimits,
    LinearSegment,
    Trajectory,
    brake_segments,
    cruise_segments,
    midpoint_speed_factor,
    plan_from_state,
    rest_to_rest_duration,
)
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.vehicle.fence_avoidance import PAIRS_PER_BOUNDARY, FencePlanner
from autopilot.vehicle.geofence import Geofence
from autopilot.vehicle.heading import Heading
from autopilot.vehicle.mission_sequencer import MissionSequencer
from autopilot.vehicle.rally_points import RallyPoints
from quadwire.signals import S_PSI

__all__ = ["Navigator", "Leg", "position_error", "cap_velocity", "stays_between", "SPEED_FACTOR",
           "LAND_TARGET_BELOW", "TAKEOFF_DONE_TOL"]

SPEED_FACTOR = midpoint_speed_factor()
"""Peak speed of a 5/5 degree-9 Bernstein segment is SPEED_FACTOR * distance / duration."""
LAND_TARGET_BELOW = 0.3
"""The landing reference ends this far below the ground [m], so the vehicle settles with
thrust below hover and the land detector sees it."""
TAKEOFF_DONE_TOL = 0.3
"""Height error at which a take-off counts as done [m]."""
REPLAN_T_MIN = 0.2
"""Shortest segment that starts from a moving state [s] (its limits set the duration)."""
MOVING = 1e-3
"""A reference state with |v| [m/s], |a| [m/s^2] or |j| [m/s^3] above this is moving."""
PASS_GRACE_S = 2.0
"""A fly-through waypoint not passed within its radius this long [s] after the reference passed
it is flown back to (as PX4 keeps the waypoint until it is reached)."""
VELOCITY_HORIZON = 5.0
"""An offboard velocity target is flown as a constant-velocity segment this long [s], extended
when half of it is left."""
OVERSHOOT_TOL = 0.02
"""How far [m] a segment from a moving state may pass its start, stop and target (`stays_between`)."""
TILT_LIMIT_SLEW = 0.2
"""Rate the tilt limit rises from MPC_TILTMAX_LND to MPC_TILTMAX_AIR after the take-off ramp
[rad/s] (PX4 mc_pos_control's tilt-limit slew rate)."""


@dataclass
class Leg:
    """What the navigator is doing: a trajectory towards `target` (core frame [m]) ending at
    `t_end` (simulation time [s]); arrived within `acceptance` [m] of the target."""

    target: tuple
    t_end: float
    kind: str = "goto"   # goto | takeoff | land | hold | lemniscate | rtl | offboard | velocity | attitude | follow
    acceptance: float = 1.0
    points: list = field(default_factory=list)
    """The leg's waypoints [m] and (`times`) when the reference reaches each [s]."""
    times: list = field(default_factory=list)
    through: bool = False
    """A chain of mission waypoints flown through (`Navigator.fly_chain`): `points[index]` is the
    one flown to now, passed once within its radius of `radii` [m]; the last is a stop."""
    radii: list = field(default_factory=list)
    index: int = 0


def position_error(p, params) -> str:
    """Why the vehicle may not go to `p` (core frame [m]): geofence MIS_DIST_MAX from the
    origin, altitude in [-0.5, QP_ALT_MAX]; empty if it may."""
    if not all(math.isfinite(c) for c in p):
        return "position not finite"
    if math.hypot(p[0], p[1]) > params[P.MIS_DIST_MAX]:
        return "too far from home"
    if not (-0.5 <= p[2] <= params[P.QP_ALT_MAX]):
        return "altitude out of range"
    return ""


def stays_between(segment, points, tol: float = OVERSHOOT_TOL, n: int = 64) -> bool:
    """Whether `segment`'s path stays, axis by axis, within the box the `points` span (plus
    `tol` [m]): a segment from a moving state goes no further than its start, the stop its
    velocity forces and its target. A single segment from a climb to a target a few metres
    away carries the climb speed over the whole (longer) segment: its control points after the
    start lie v0 T / 9 above it, 1-3 m over a take-off's altitude."""
    pts = np.asarray(points, dtype=float)
    lo, hi = pts.min(axis=0) - tol, pts.max(axis=0) + tol
    path = segment.derivatives(np.linspace(segment.t0, segment.t1, n), 0)[0]
    return bool(np.all(path >= lo) and np.all(path <= hi))


def cap_velocity(velocity, params) -> np.ndarray:
    """`velocity` [m/s] within MPC_XY_VEL_MAX (horizontal speed, direction kept) and
    MPC_Z_VEL_MAX_UP / _DN."""
    v = np.array(velocity, dtype=float)
    sp = math.hypot(v[0], v[1])
    if sp > params[P.MPC_XY_VEL_MAX]:
        v[:2] *= params[P.MPC_XY_VEL_MAX] / sp
    v[2] = min(max(v[2], -params[P.MPC_Z_VEL_MAX_DN]), params[P.MPC_Z_VEL_MAX_UP])
    return v


class Navigator:
    """Legs for one flight controller (missions: `missions`, heading: `heading`).

    Parameters
    ----------
    params : ParameterRegistry
    status : VehicleStatus
    controller : ControllerAssembly
        Its flight controller receives every trajectory and hold point.
    land_detector : LandDetector
        Reset when the vehicle leaves the ground.

    Attributes
    ----------
    leg : Leg or None
        The leg being flown (None on the ground).
    hold_point : tuple of 3 float
        Where the reference stays once the trajectory has ended [m].
    speed_xy, speed_up, speed_dn : float or None
        DO_CHANGE_SPEED overrides of the cruise, climb and descent speeds [m/s].
    rtl_pending_land : bool
        An RTL (command or mission item) is flying home and lands on arrival.
    heading : Heading
        The heading of the legs (and of offboard setpoints).
    missions : MissionSequencer
        The mission: its items, the current one, its phase.
    """

    def __init__(self, params, status, controller, land_detector):
        self.params = params
        self.status = status
        self.controller = controller
        self.land_detector = land_detector
        self.traj: Trajectory | None = None
        self.hold_point = (0.0, 0.0, 0.0)
        self.leg: Leg | None = None
        self.speed_xy = None
        self.speed_up = None
        self.speed_dn = None
        self.velocity_target = (0.0, 0.0, 0.0)
        self.rtl_pending_land = False
        self.heading = Heading(params, status, controller)
        self.geofence = Geofence(params, status)
        self.rally = RallyPoints(params, status)
        self.rtl_destination = -1
        """The rally point the last RTL went to (-1: home)."""
        self.fence_planner = FencePlanner()
        # The return's graph is built when a fence is accepted (PX4 too), not when RTL starts.
        self.geofence.listeners.append(self._plan_fence)
        self.rtl_path: list = []
        """The last RTL's waypoints around the geofence [m] (x, y), the destination last."""
        self.missions = MissionSequencer(params, status, self)
        self.t_left_ground: float | None = None
        """When the vehicle last left the ground [s] while its take-off tilt ramp runs, else None."""
        self.liftoff_z: float | None = None
        """The height [m] the vehicle left the ground from, until it has lifted off (the loops
        are held until then: `autopilot.vehicle.landing.Landing._hold_before_liftoff`)."""

    # -- reference and legs ---------------------------------------------------------------------
    def ref(self, t: float) -> tuple[float, float, float]:
        """Position reference at simulation time t [s] (core frame [m])."""
        if self.traj is not None and t < self.traj.t_end:
            p = self.traj.sample(t)[0]
            return float(p[0]), float(p[1]), float(p[2])
        return self.hold_point

    def ref_state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The reference's position [m], velocity [m/s], acceleration [m/s^2] and jerk [m/s^3]
        at simulation time t [s]."""
        if self.traj is not None and t < self.traj.t_end:
            d = self.traj.evaluate(t, 3)[:, 0]
            return d[0].copy(), d[1].copy(), d[2].copy(), d[3].copy()
        z = np.zeros(3)
        return np.array(self.hold_point, dtype=float), z, z.copy(), z.copy()

    def start_state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Where a new leg starts: the reference's (p, v, a, j) while the vehicle tracks it
        (within QP_REPLAN_ERR [m]), so the reference stays continuous and the flight controller
        sees no step; otherwise the measured position and velocity with zero acceleration and
        jerk (a reference far from the vehicle is no state worth continuing)."""
        if self._from_measurement(t):
            z = np.zeros(3)
            return np.array(self.status.position, dtype=float), np.array(self.status.velocity, dtype=float), z, z.copy()
        return self.ref_state(t)

    def _from_measurement(self, t: float) -> bool:
        """Whether a new leg starts from the measured state (`start_state`): in the air, after a
        leg that flew no position reference (STABILIZED, offboard attitude) or far from it."""
        if not self.status.flying:
            return False
        if self.leg is not None and self.leg.kind == "attitude":
            return True
        measured = np.array(self.status.position, dtype=float)
        return float(np.linalg.norm(self.ref_state(t)[0] - measured)) > self.params[P.QP_REPLAN_ERR]

    @staticmethod
    def _moving(state) -> bool:
        return any(float(np.max(np.abs(x))) > MOVING for x in state[1:])

    def here(self, t: float) -> tuple[float, float, float]:
        """The reference in the air, the measured position on the ground [m]."""
        return self.ref(t) if self.status.flying else self.status.position

    def speeds(self) -> tuple[float, float, float]:
        """(cruise, climb, descent) speed limits now [m/s]."""
        p = self.params
        return (self.speed_xy or p[P.MPC_XY_CRUISE], self.speed_up or p[P.MPC_Z_V_AUTO_UP],
                self.speed_dn or p[P.MPC_Z_V_AUTO_DN])

    def limits(self, speeds=None, jerk: str = P.MPC_JERK_AUTO) -> KinematicLimits:
        """Kinematic limits of a leg: `speeds` (xy, up, down) [m/s] (default `speeds()`) capped
        by MPC_XY_VEL_MAX / MPC_Z_VEL_MAX_UP / _DN, the accelerations MPC_ACC_HOR,
        MPC_ACC_UP_MAX, MPC_ACC_DOWN_MAX and the jerk parameter `jerk`."""
        p = self.params
        v_xy, v_up, v_dn = speeds or self.speeds()
        return KinematicLimits(min(v_xy, p[P.MPC_XY_VEL_MAX]), min(v_up, p[P.MPC_Z_VEL_MAX_UP]),
                               min(v_dn, p[P.MPC_Z_VEL_MAX_DN]), p[P.MPC_ACC_HOR], p[P.MPC_ACC_UP_MAX],
                               p[P.MPC_ACC_DOWN_MAX], p[jerk], p[jerk])

    def _brake(self, t: float, state, limits: KinematicLimits) -> list:
        """The segments of a stop from `state` (`start_state` at `t`): from the measured state
        (`_from_measurement`: its speed may be anything, past the limits after STABILIZED) as
        PX4's position controller brakes, the jerk-limited deceleration of least time
        (`brake_segments`: at rest after s^2 / (2 a) + s a / (2 j)); from the reference, one
        segment that joins it C3 (a stop that cannot meet the limits is flown with its least
        excess)."""
        if self._from_measurement(t):
            segments = brake_segments(t, state, limits)
            if segments:
                return segments
        return [plan_from_state(t, state, limits, t_min=REPLAN_T_MIN)[0]]

    def stop_point(self, t: float) -> tuple[float, float, float]:
        """Where the reference comes to rest if it brakes now [m] (the reference itself when
        it is at rest)."""
        state = self.start_state(t)
        if not self._moving(state):
            return tuple(float(c) for c in state[0])
        return tuple(float(c) for c in self._brake(t, state, self.limits())[-1].end_point)

    def _rest_to_rest(self, t: float, a, b, limits: KinematicLimits) -> list:
        """Segments from rest at `a` to rest at `b` [m] from `t` [s]: accelerate, cruise, brake
        (`cruise_segments`, as PX4 flies a leg); with the paper's tuning (QP_TUNING 0) the
        paper's one 5/5 segment (15)-(18), so the paper's scenarios fly the paper's paths."""
        if self.params.get_int(P.QP_TUNING) == 0:
            T = rest_to_rest_duration(a, b, limits, self.params[P.QP_SEG_T_MIN])
            return [BernsteinSegment.point_to_point(t, t + T, a, b)]
        segments = cruise_segments(t, a, b, limits, t_min=REPLAN_T_MIN)
        if not segments:   # no distance: a standing segment of the shortest duration
            T = self.params[P.QP_SEG_T_MIN]
            return [BernsteinSegment.point_to_point(t, t + T, a, b)]
        return segments

    def _first_segments(self, t: float, state, b, limits: KinematicLimits) -> list:
        """Segments from `state` to rest at `b`: one segment from the moving state, or a stop
        and a rest-to-rest leg, whichever ends sooner; a rest-to-rest leg from rest."""
        if not self._moving(state):
            return self._rest_to_rest(t, state[0], b, limits)
        direct, feasible = plan_from_state(t, state, limits, target=b, t_min=REPLAN_T_MIN)
        brake = self._brake(t, state, limits)
        stop = brake[-1]
        s = stop.end_point
        if float(np.linalg.norm(np.asarray(b) - s)) < 0.01:
            return [direct] if feasible and direct.t1 < stop.t1 else brake
        rest = self._rest_to_rest(stop.t1, s, b, limits)
        if feasible and direct.t1 <= rest[-1].t1 and stays_between(direct, (state[0], s, b)):
            return [direct]
        return [*brake, *rest]

    def _follow(self, traj: Trajectory, t: float, leg: Leg) -> None:
        self.traj = traj
        self.hold_point = tuple(float(c) for c in traj.end_point)
        self.controller.fc.set_trajectory(traj, t)
        self.leg = leg

    def fly_reference(self, traj: Trajectory, t: float, kind: str) -> None:
        """Fly a reference planned elsewhere (follow target: `autopilot.vehicle.follow_target`)
        from time t [s]: a leg of `kind` without an end, re-planned by its owner."""
        self._follow(traj, t, Leg(tuple(float(c) for c in traj.end_point), math.inf, kind))

    def fly_through(self, points, t: float, kind: str = "goto", acceptance: float | None = None,
                    speeds=None, last_speeds=None, yaw: float | None = math.nan) -> None:
        """Legs from the current state (`start_state`) through `points` [m], at rest at each
        (`_first_segments`, `_rest_to_rest`).

        `speeds` (xy, up, down) [m/s] limit every segment, `last_speeds` the last one;
        `acceptance` [m] defaults to NAV_ACC_RAD. `yaw` [rad, core]: the heading to turn to on
        the way; NaN keeps the heading, None follows MPC_YAW_MODE (`Heading.for_leg`).
        """
        lim = self.limits(speeds)
        lim_last = self.limits(last_speeds) if last_speeds is not None else lim
        state = self.start_state(t)
        points = [tuple(float(c) for c in b) for b in points]
        traj = Trajectory()
        times = []
        for i, b in enumerate(points):
            use = lim_last if i == len(points) - 1 else lim
            if i == 0:
                for seg in self._first_segments(t, state, b, use):
                    traj.append(seg)
            else:
                for seg in self._rest_to_rest(traj.t_end, traj.end_point, b, use):
                    traj.append(seg)
            times.append(traj.t_end)
        acc = self.params[P.NAV_ACC_RAD] if acceptance is None else acceptance
        self._follow(traj, t, Leg(points[-1], traj.t_end, kind, acc, points, times))
        self.heading.for_leg(state[0], points, yaw)

    def fly_chain(self, points, radii, t: float) -> None:
        """Mission waypoints flown through at speed (`autopilot.control.corners.chain_segments`:
        PX4's corner speed at each of `points` [m] but the last, passed within its radius of
        `radii` [m], at rest at the last), from the current state (after a brake to a stop if it
        moves); the heading by MPC_YAW_MODE."""
        p = self.params
        lim = self.limits()
        state = self.start_state(t)
        first = []
        if self._moving(state):
            first = self._brake(t, state, lim)
        start, t0 = (first[-1].end_point, first[-1].t1) if first else (state[0], t)
        points = [tuple(float(c) for c in b) for b in points]
        chain = chain_segments(t0, start, points, radii, lim, CornerSettings(p[P.MPC_XY_TRAJ_P], p[P.NAV_MC_ALT_RAD]))
        traj = Trajectory(first + chain.segments)
        if not len(traj):   # no distance: a standing segment of the shortest duration
            traj.append(BernsteinSegment.point_to_point(t0, t0 + p[P.QP_SEG_T_MIN], start, start))
        leg = Leg(points[-1], traj.t_end, "goto", radii[-1], points, chain.pass_times, through=True,
                  radii=list(radii))
        self._follow(traj, t, leg)
        self.heading.for_leg(state[0], points, None)

    def next_in_chain(self, point, t: float, yaw: float | None = None) -> bool:
        """The chain flown goes on to `point` [m] next: it becomes the one flown to (the heading
        turns to `yaw` [rad, core], None: by MPC_YAW_MODE) and True; False if the leg is no chain
        or goes elsewhere."""
        leg = self.leg
        if leg is None or not leg.through or leg.index + 1 >= len(leg.points):
            return False
        if math.dist(leg.points[leg.index + 1], point) > 1e-6:
            return False
        leg.index += 1
        self.heading.for_leg(self.ref(t), leg.points[leg.index:], yaw)
        return True

    def pass_missed(self, t: float) -> bool:
        """A fly-through waypoint of the chain was not passed within its radius PASS_GRACE_S
        after the reference passed it."""
        leg = self.leg
        return (leg is not None and leg.through and leg.index < len(leg.points) - 1
                and t > leg.times[leg.index] + PASS_GRACE_S and not self.arrived(t))

    def hold(self, t: float, point=None) -> None:
        """Hold `point` [m]; without one, brake smoothly to a stop (within the limits) and hold
        there (at once if the reference is at rest)."""
        if point is None:
            state = self.start_state(t)
            if self._moving(state):
                brake = self._brake(t, state, self.limits())
                end, t_end = tuple(float(c) for c in brake[-1].end_point), brake[-1].t1
                self._follow(Trajectory(brake), t, Leg(end, t_end, "hold", points=[end], times=[t_end]))
                self.heading.keep()
                return
            p = tuple(float(c) for c in state[0])
        else:
            p = tuple(float(c) for c in point)
        self.traj = None
        self.hold_point = p
        if self.controller.fc is not None:
            self.controller.fc.hold(p)
        self.leg = Leg(p, t, "hold")
        self.heading.keep()

    def fly_velocity(self, t: float, velocity) -> None:
        """An offboard velocity target [m/s]: reach it from the current state within the limits
        (MPC_ACC_*, MPC_JERK_MAX; the speed capped at MPC_XY_VEL_MAX / MPC_Z_VEL_MAX_*), then fly
        it for VELOCITY_HORIZON (`velocity_update` extends it)."""
        p = self.params
        v = cap_velocity(velocity, p)
        lim = self.limits((p[P.MPC_XY_VEL_MAX], p[P.MPC_Z_VEL_MAX_UP], p[P.MPC_Z_VEL_MAX_DN]), jerk=P.MPC_JERK_MAX)
        state = self.start_state(t)
        seg = plan_from_state(t, state, lim, velocity=v, t_min=REPLAN_T_MIN)[0]
        traj = Trajectory([seg, LinearSegment(seg.t1, seg.t1 + VELOCITY_HORIZON, seg.end_point, v)])
        self.velocity_target = tuple(float(c) for c in v)
        end = tuple(float(c) for c in traj.end_point)
        self._follow(traj, t, Leg(end, math.inf, "velocity"))

    def velocity_update(self, t: float) -> None:
        """Extend a velocity leg when half its horizon is left. A descent goes on to the
        ground (the land detector lands the vehicle there, as PX4's), but its reference stops
        LAND_TARGET_BELOW under it: a vehicle standing on the ground then sees a bounded
        position error, as at the end of a landing leg."""
        leg, traj = self.leg, self.traj
        if leg is None or leg.kind != "velocity" or traj is None:
            return
        v = self.velocity_target
        if v[2] < 0 and self.ref(t)[2] < -LAND_TARGET_BELOW:
            self.fly_velocity(t, (v[0], v[1], 0.0))
        elif traj.t_end - t < 0.5 * VELOCITY_HORIZON:
            self.fly_velocity(t, v)

    def replan(self, t: float) -> None:
        """Re-plan the rest of a go-to, RTL or offboard leg (after DO_CHANGE_SPEED)."""
        leg = self.leg
        if leg is None or leg.kind not in ("goto", "rtl", "offboard") or t >= leg.t_end:
            return
        if leg.through:
            self.fly_chain(leg.points[leg.index:], leg.radii[leg.index:], t)
            return
        rest = [p for p, te in zip(leg.points, leg.times) if te > t]
        if rest:
            self.fly_through(rest, t, leg.kind, leg.acceptance)

    def clear(self) -> None:
        """On the ground: no leg, no trajectory."""
        self.leg = None
        self.traj = None

    def arrived(self, t: float) -> bool:
        """The leg's trajectory has ended and the vehicle is within its acceptance radius
        (horizontally; vertically within max(radius, 0.3 m)); in a chain (`fly_chain`), the
        vehicle is within the radius of the waypoint flown through now, at any time."""
        leg = self.leg
        if leg is None:
            return False
        if leg.through and leg.index < len(leg.points) - 1:   # a fly-through waypoint: when passed
            target, r = leg.points[leg.index], leg.radii[leg.index]
        elif t < leg.t_end:
            return False
        else:
            target, r = leg.target, leg.acceptance
        x, y, z = self.status.position
        tx, ty, tz = target
        return math.hypot(x - tx, y - ty) <= r and abs(z - tz) <= max(r, 0.3)

    def start_flying(self, t: float) -> bool:
        """Leave the ground: controller (re)built and reset, reference at the measured position.

        False (and the reason in STATUSTEXT) if the controller cannot be built.
        """
        controller = self.controller
        if not controller.try_build():
            self.status.text(M.MAV_SEVERITY_CRITICAL, controller.error)
            return False
        controller.fc.reset()
        # The limits the paper omits (`FlightController.set_limits`); the paper's scenario
        # flights (gcs_tools.simulate) fly without them.
        p, quad = self.params, controller.quad
        controller.fc.set_limits(self.takeoff_tilt_max(0.0), p[P.QP_THR_MAX] * quad.m * quad.g, p[P.QP_ATT_SP_RATE])
        self.t_left_ground = t
        # The heading is commanded from take-off on, starting where the vehicle points.
        psi = float(self.status.sample[S_PSI]) if self.status.sample is not None else 0.0
        controller.fc.start_heading(psi, math.radians(p[P.MPC_YAWRAUTO_MAX]), math.radians(p[P.MPC_YAWRAUTO_ACC]))
        x, y, z = self.status.position
        self.hold_point = (x, y, max(z, 0.0))
        self.liftoff_z = z
        self.traj = None
        controller.fc.hold(self.hold_point)
        self.status.flying = True
        self.land_detector.liftoff()
        # PX4 reports TAKEOFF only for an automatic take-off (`takeoff`); otherwise in the air.
        self.status.landed_state = M.MAV_LANDED_STATE_IN_AIR
        return True

    def takeoff_tilt_max(self, elapsed: float) -> float:
        """PX4's take-off tilt limit [rad] `elapsed` [s] after leaving the ground: MPC_TILTMAX_LND
        for MPC_TKO_RAMP_T, then rising at TILT_LIMIT_SLEW to MPC_TILTMAX_AIR. A take-off into
        the wind lifts off before it leans into it (leaning at once, the vehicle skims the
        ground, which levels it each touch: 45-67 deg and a crash on the EKF in 10 m/s)."""
        p = self.params
        air = math.radians(p[P.MPC_TILTMAX_AIR])
        low = min(math.radians(p[P.MPC_TILTMAX_LND]), air)
        ramp = p[P.MPC_TKO_RAMP_T]
        return low if elapsed < ramp else min(air, low + TILT_LIMIT_SLEW * (elapsed - ramp))

    def takeoff_tilt_update(self, t: float) -> None:
        """In the air: the take-off tilt limit of now, until it reaches MPC_TILTMAX_AIR. An
        attitude target (offboard) flies MPC_TILTMAX_AIR from the start, as PX4's attitude
        control has no take-off ramp."""
        if self.t_left_ground is None:
            return
        fc = self.controller.fc
        air = math.radians(self.params[P.MPC_TILTMAX_AIR])
        limit = air if fc.attitude_target is not None else self.takeoff_tilt_max(t - self.t_left_ground)
        fc.set_tilt_max(limit)
        if limit >= air:
            self.t_left_ground = None

    def takeoff(self, t: float, altitude: float, xy=None, yaw: float = math.nan) -> bool:
        """Climb to `altitude` [m above the ground] at MPC_TKO_SPEED, turning to `yaw` [rad,
        core] if finite; with `xy` [m] away from here, climb vertically first and then fly
        there at that altitude (as PX4's mission climbs before it flies to the take-off point:
        no diagonal lift-off, no tilt near the ground)."""
        if not self.status.flying and not self.start_flying(t):
            return False
        x, y, _ = self.ref(t)
        points = [(x, y, altitude)]
        if xy is not None and math.hypot(xy[0] - x, xy[1] - y) > TAKEOFF_DONE_TOL:
            points.append((xy[0], xy[1], altitude))
        speeds = (self.speeds()[0], self.params[P.MPC_TKO_SPEED], self.speeds()[2])
        self.fly_through(points, t, "takeoff", acceptance=TAKEOFF_DONE_TOL, speeds=speeds, yaw=yaw)
        self.status.landed_state = M.MAV_LANDED_STATE_TAKEOFF
        return True

    def land(self, t: float, xy=None, yaw: float | None = None) -> None:
        """Descend (after braking, and flying to `xy` at the current height) to below the ground."""
        x, y, z = self.stop_point(t)
        points = []
        if xy is not None and math.hypot(xy[0] - x, xy[1] - y) > 0.1:
            x, y = xy
            points.append((x, y, z))
        if z > 1.5:
            points.append((x, y, 1.0))
        # The last metre (to below the ground) at the landing speed.
        points.append((x, y, -LAND_TARGET_BELOW))
        sp = self.speeds()
        self.fly_through(points, t, "land", last_speeds=(sp[0], sp[1], self.params[P.MPC_LAND_SPEED]), yaw=yaw)
        self.status.landed_state = M.MAV_LANDED_STATE_LANDING

    def rtl(self, t: float) -> None:
        """Climb to RTL_RETURN_ALT above the destination if lower, fly there, then land
        (`rtl_update`); the geometry from where a brake now would stop. The destination is home
        or a rally point, by RTL_TYPE (`RallyPoints.destination`)."""
        x, y, z = self.stop_point(t)
        (hx, hy, hz), self.rtl_destination = self.rally.destination((x, y, z))
        if self.rtl_destination >= 0:
            self.status.text(M.MAV_SEVERITY_INFO, f"RTL: return to rally point {self.rtl_destination + 1}")
        alt = max(z, hz + self.params[P.RTL_RETURN_ALT])
        points = []
        if alt > z + 0.1:
            points.append((x, y, alt))
        if math.hypot(hx - x, hy - y) > 0.1:
            around = self._around_fence((x, y), (hx, hy))
            if len(around) > 1 and not points:
                points.append((x, y, z))   # brake first: the detour's first leg starts there
            points.extend((px, py, alt) for px, py in around)
        if points:
            self.fly_through(points, t, "rtl", yaw=None)
            self.rtl_pending_land = True
        else:
            self.land(t)

    def avoidance_margin(self) -> float:
        """How far the return's path keeps from the fence [m]: QP_GF_AVOID_MRG plus
        GF_CONT_H_MARGIN, so the return does not come within the contingency margin (PX4's
        geofence_avoidance_margin)."""
        return self.params[P.QP_GF_AVOID_MRG] + self.params[P.GF_CONT_H_MARGIN]

    def _plan_fence(self, shapes) -> None:
        nodes = self.params.get_int(P.GF_AVOID_NODES)
        if nodes:
            self.fence_planner.update_fence(shapes, self.avoidance_margin(), nodes)

    def plan_step(self) -> None:
        """A boundary's share of the fence's visibility graph (`FencePlanner.advance`): its
        upload's answer never waits on the whole graph."""
        if self.fence_planner.pending:
            self.fence_planner.advance(PAIRS_PER_BOUNDARY)

    def _around_fence(self, start, destination) -> list:
        """The return's waypoints (x, y) [m] from `start` to `destination` around the geofence
        (`fence_avoidance.FencePlanner`, as PX4's RTL planner); straight with GF_AVOID_NODES 0,
        and with a STATUSTEXT when the fence leaves no way (PX4's fallback: fly direct)."""
        p = self.params
        nodes = p.get_int(P.GF_AVOID_NODES)
        if nodes == 0 or not self.geofence.shapes:
            self.rtl_path = [tuple(destination)]
            return self.rtl_path
        self.fence_planner.update_fence(self.geofence.shapes, self.avoidance_margin(), nodes)
        path = self.fence_planner.path(start, destination)
        if path is None:
            self.status.text(M.MAV_SEVERITY_WARNING,
                             f"RTL: no path around the geofence ({self.fence_planner.status}), flying direct")
            path = [tuple(destination)]
        elif len(path) > 1:
            self.status.text(M.MAV_SEVERITY_INFO, f"RTL: around the geofence, {len(path) - 1} waypoints")
        self.rtl_path = path
        return path

    def rtl_update(self, t: float) -> None:
        """Land once an RTL has arrived home."""
        if self.rtl_pending_land and self.arrived(t):
            self.rtl_pending_land = False
            self.land(t)

    def change_speed(self, speed_type: int, speed: float, t: float | None = None) -> None:
        """DO_CHANGE_SPEED: type 0/1 cruise, 2 climb, 3 descent [m/s]; -1 keeps the speed.

        A go-to, RTL or offboard leg in progress is re-planned at the new speed from the current
        state (as PX4 applies it to the current leg), at `t` [s] (default: the latest poll)."""
        if speed == -1 or not math.isfinite(speed):
            return
        if speed_type in (0, 1):
            self.speed_xy = speed
        elif speed_type == 2:
            self.speed_up = speed
        elif speed_type == 3:
            self.speed_dn = speed
        t = self.status.t_last_poll if t is None else t
        if t is not None and self.status.flying:
            self.replan(t)

    def fly_lemniscate(self, t: float, size: float, periods: float, rate: float, ramp: float) -> None:
        """The lemniscate (19) from the current reference (QP_CMD_LEMNISCATE's param1..4: `size`,
        `periods`, `rate` (0: 1) and `ramp`), after a brake to a stop if the reference is moving."""
        state = self.start_state(t)
        if self._moving(state):
            self.traj = Trajectory(self._brake(t, state, self.limits()))
        else:
            # A 1 ms standing segment anchors the pattern's start time and point.
            start = state[0]
            self.traj = Trajectory([BernsteinSegment.point_to_point(t, t + 1e-3, start, start)])
        self.traj.append_lemniscate(size, periods=periods, rate=rate if rate else 1.0, ramp=ramp)
        self.hold_point = tuple(float(c) for c in self.traj.end_point)
        self.controller.fc.set_trajectory(self.traj, t)
        self.leg = Leg(self.hold_point, self.traj.t_end, "lemniscate", self.params[P.NAV_ACC_RAD])

    def on_landed(self, t: float) -> None:
        """The land detector fired: no leg; a mission's landing item is reached and the mission
        finished."""
        self.clear()
        self.missions.on_landed(t)

    # -- the mission, for its callers -------------------------------------------------------------
    @property
    def mission(self):
        """The mission protocol and the accepted items (`MissionSequencer.mission`)."""
        return self.missions.mission

    @property
    def mission_phase(self) -> str:
        """`MissionSequencer.mission_phase`."""
        return self.missions.mission_phase
