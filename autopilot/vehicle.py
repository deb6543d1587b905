"""The commander: a PX4-like multicopter on MAVLink around the flight controller (pure).

`Vehicle` wraps a :class:`~autopilot.flight_controller.FlightController` and adds what a
ground station sees: arming with pre-arm checks, PX4 flight modes, take-off, landing and land
detection, return to launch, missions flown with the core's Bernstein segments (15)-(18)
between items (and the lemniscate (19) as a mission pattern), offboard position and velocity
targets, fault injection requests for the plant, failsafes, and the MAVLink protocols
(parameters, missions, commands, telemetry at rates in simulation time).

It owns no clock and no socket. The shell calls

* ``step(sample) -> command`` every 1 ms step (the hot path: no allocation, no telemetry);
* ``handle(msg, t_sim, t_wall, link) -> replies`` for each incoming MAVLink message, at step
  boundaries; the replies go back on the link the message came from;
* ``poll(t_sim, t_wall) -> [(link or None, msg)]`` every few ms of simulation time (10 ms is
  the design point): failsafes, navigation, and due telemetry (None: every link);
* ``take_fault_requests()`` to forward injected faults to the plant.

Times: ``t_sim`` is simulation time [s] (the sample clock), ``t_wall`` wall-clock time [s]
(any monotonic origin). Internal timeouts run on simulation time; links to the outside (GCS
heartbeat, offboard stream, mission transfer) count as lost only when their timeout passed on
both clocks.

Frames: the core's (x East, y North, z Up, origin on the ground at the boot home); MAVLink's
NED/FRD only through :mod:`autopilot.frames`. The ground is flat at z = 0. Yaw is not
commanded: the core's set-point conversion (10) holds psi = 0, i.e. the nose points East
(MAVLink yaw 90 deg); yaw fields of items and targets are accepted and ignored.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot import frames
from autopilot.cascade import check_cascade
from autopilot.flight_controller import FlightController
from autopilot.mavlink.dialect import (
    QP_CMD_ADDITIVE_FAULT,
    QP_CMD_LEMNISCATE,
    LinkTimer,
    Mode,
    command_ack,
    mode_from_custom,
    statustext,
)
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.mavlink.mission import MissionItem, MissionTransfer, validate_item
from autopilot.mavlink.params import ParamProtocol
from autopilot.mavlink.telemetry import TelemetryScheduler
from autopilot.outer_loop import PAPER_GAINS, OuterGains
from autopilot.parameters import ParameterRegistry
from autopilot.trajectories import BernsteinSegment, Trajectory, midpoint_speed_factor
from quadwire.airframe import TABLE2, QuadrotorParams
from quadwire.faults import ActuatorFault
from quadwire.signals import S_PHI, S_PSI, S_THETA, S_VX, S_VY, S_VZ, S_X, S_Y, S_Z

__all__ = ["Vehicle", "FaultRequest", "default_inner_loop_factory", "FLIGHT_SW_VERSION"]

FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | 0xFF
"""AUTOPILOT_VERSION.flight_sw_version: 0.1.0, release type 0xFF (official)."""
ARM_FORCE_MAGIC = 21196.0
"""param2 of COMPONENT_ARM_DISARM that skips the checks (PX4 and ArduPilot convention)."""
SPEED_FACTOR = midpoint_speed_factor()
"""Peak speed of a 5/5 degree-9 Bernstein segment is SPEED_FACTOR * distance / duration."""
LAND_TARGET_BELOW = 0.3
"""The landing reference ends this far below the ground [m], so the vehicle settles with
thrust below hover and the land detector sees it."""
LAND_DETECT_TIME = 0.3
"""Time on the ground with low thrust before the landing counts as detected [s]."""
TAKEOFF_DONE_TOL = 0.3
"""Height error at which a take-off counts as done [m]."""
MAX_TARGET_SPEED = 20.0
"""Largest offboard velocity target accepted [m/s]."""
MAX_FAULT = 50.0
"""Largest additive fault component accepted [N or N m]."""

_IGNORE_POS = M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE | \
    M.POSITION_TARGET_TYPEMASK_Z_IGNORE
_IGNORE_VEL = M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE | \
    M.POSITION_TARGET_TYPEMASK_VZ_IGNORE
_IGNORE_ACC = M.POSITION_TARGET_TYPEMASK_AX_IGNORE | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | \
    M.POSITION_TARGET_TYPEMASK_AZ_IGNORE

SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL |
           M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE |
           M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL |
           M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION |
           M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL |
           M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_AHRS)


@dataclass(frozen=True)
class FaultRequest:
    """A fault for the shell to apply to the plant.

    Attributes
    ----------
    kind : {"efficiency", "additive"}
    efficiency : tuple of 4 float
        Per-rotor thrust efficiency in [0, 1] (`Plant.efficiency`), for kind "efficiency".
    additive : ActuatorFault
        The paper's additive fault (`Plant.set_fault`), for kind "additive"; its t_on is an
        absolute simulation time [s].
    """

    kind: str
    efficiency: tuple = (1.0, 1.0, 1.0, 1.0)
    additive: ActuatorFault | None = None


def default_inner_loop_factory(kind: str, prefilter: bool):
    """An inner loop by name, without ever starting an LMI solve at arming time.

    Raises RuntimeError when the LMI design is not cached (solving takes minutes; do it with
    the design tool first).
    """
    from autopilot.controllers import make_inner_loop
    if kind == "lmi":
        from autopilot import lmi_design
        spec = lmi_design.FLIGHT_SPEC
        if not (lmi_design.design_path(spec, lmi_design.DESIGN_DIR).exists()
                or lmi_design.design_path(spec, lmi_design.USER_CACHE_DIR).exists()):
            raise RuntimeError("LMI design not cached")
    return make_inner_loop(kind, prefilter=prefilter)


@dataclass
class _Leg:
    """What the navigator is doing: a trajectory towards `target` ending at `t_end`."""

    target: tuple
    t_end: float
    kind: str = "goto"          # goto | takeoff | land | hold | lemniscate | rtl_climb | rtl_home
    acceptance: float = 1.0


class Vehicle:
    """The MAVLink vehicle around one flight controller.

    Parameters
    ----------
    params : ParameterRegistry, optional
        The parameter table (defaults of `autopilot.parameters`). MAV_SYS_ID and the home
        parameters are read at construction.
    capabilities : iterable of str
        What the plant can apply: "motor_efficiency" (per-rotor efficiency, needs a plant
        with rotor limits) and/or "additive" (the paper's additive fault).
    quad : QuadrotorParams
        Mass and gravity, for the land detector's thrust threshold.
    inner_loop_factory : callable
        ``factory(kind, prefilter) -> InnerLoop``; kind is "lmi" or "ekf_lqr".
    """

    def __init__(self, params: ParameterRegistry | None = None,
                 capabilities=("motor_efficiency", "additive"), quad: QuadrotorParams = TABLE2,
                 inner_loop_factory=default_inner_loop_factory):
        self.params = params if params is not None else ParameterRegistry()
        self.capabilities = frozenset(capabilities)
        self.quad = quad
        self.inner_loop_factory = inner_loop_factory
        p = self.params
        self.sysid = p.get_int("MAV_SYS_ID")
        self.compid = M.MAV_COMP_ID_AUTOPILOT1
        self.origin = frames.GeodeticOrigin(p["QP_HOME_LAT"], p["QP_HOME_LON"], p["QP_HOME_ALT"])
        self.home = (0.0, 0.0, 0.0)
        self.armed = False
        self.mode = Mode.LOITER
        self.landed_state = M.MAV_LANDED_STATE_ON_GROUND
        self._flying = False
        self._idle = np.zeros(4)
        self._sample = None
        self._t_sample = -math.inf
        self._fc: FlightController | None = None
        self._fc_key = None
        self._controller_error = ""
        self._traj: Trajectory | None = None
        self._hold_point = (0.0, 0.0, 0.0)
        self._leg: _Leg | None = None
        self._landed_since = None
        self._t_landed = None
        self._t_armed = 0.0
        self._speed_xy = None          # DO_CHANGE_SPEED overrides [m/s]
        self._speed_up = None
        self._speed_dn = None
        self._rtl_pending_land = False
        self._pending_takeoff_alt = None
        self._efficiency = (1.0, 1.0, 1.0, 1.0)
        # Mission execution.
        self.mission = MissionTransfer(self._validate_item, self._on_new_mission, lambda: self.mission_seq)
        self.mission_seq = 0
        self._mission_phase = "idle"   # idle | leg | hold | done
        self._hold_until = 0.0
        self.reached: list[int] = []
        # Offboard.
        self._offboard = LinkTimer()
        self._of_position = None       # core position target [m]
        self._of_velocity = None       # core velocity target [m/s]
        self._of_mask = 0
        self._t_last_poll = None
        # Failsafes.
        self._gcs = LinkTimer()
        self.gcs_lost = False
        self.offboard_lost = False
        self.sensor_lost = False
        self.motor_failure = False
        self.failsafe_events: list[str] = []
        self.rejected_targets = 0
        self._t_last_reject_text = -math.inf
        # Protocols.
        self.param_protocol = ParamProtocol(self.params)
        self.telemetry = TelemetryScheduler()
        self._outbox: list = []
        self._fault_requests: list[FaultRequest] = []
        self._try_build_controller()

    # =========================================================================================
    # 1 kHz path
    # =========================================================================================
    def step(self, sample: np.ndarray) -> np.ndarray:
        """Command answering the sensor sample of one step (layout `quadwire.signals`).

        Returns the flight controller's command array while flying, a zero command (motors
        idle) on the ground; either array is overwritten by later calls.
        """
        self._sample = sample
        if self._flying:
            return self._fc.step(sample)
        return self._idle

    # =========================================================================================
    # Helpers: state
    # =========================================================================================
    @property
    def position(self) -> tuple[float, float, float]:
        """Measured position (core frame) [m]; the origin before the first sample."""
        s = self._sample
        return (0.0, 0.0, 0.0) if s is None else (float(s[S_X]), float(s[S_Y]), float(s[S_Z]))

    @property
    def velocity(self) -> tuple[float, float, float]:
        s = self._sample
        return (0.0, 0.0, 0.0) if s is None else (float(s[S_VX]), float(s[S_VY]), float(s[S_VZ]))

    @property
    def home_alt_amsl(self) -> float:
        return self.origin.alt_m + self.home[2]

    @property
    def controller_error(self) -> str:
        """Why the flight controller cannot be built now (arming is refused), empty if it can."""
        return self._controller_error

    @property
    def in_air(self) -> bool:
        return self._flying

    @property
    def system_status(self) -> int:
        if self.sensor_lost or self.motor_failure:
            return M.MAV_STATE_EMERGENCY
        if self.armed and ((self.gcs_lost and self._flying) or self.offboard_lost):
            return M.MAV_STATE_CRITICAL
        return M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY

    def _text(self, severity: int, text: str) -> None:
        self._outbox.append((None, statustext(severity, text)))

    def _controller_key(self):
        p = self.params
        kind = "lmi" if p.get_int("QP_CTRL") == 0 else "ekf_lqr"
        if p.get_int("QP_GAINS") == 1:
            gains = OuterGains(p["QP_VEL_P"], p["QP_POS_P"], p["QP_POS_I"])
        else:
            gains = PAPER_GAINS[f"{kind}_surveillance"]
        return kind, bool(p.get_int("QP_PREFILTER")), gains

    def _try_build_controller(self) -> bool:
        key = self._controller_key()
        if self._fc is not None and self._fc_key == key:
            return True
        kind, prefilter, gains = key
        try:
            inner = self.inner_loop_factory(kind, prefilter)
        except Exception as err:  # the reason goes to the pre-arm report
            self._controller_error = f"controller {kind} unavailable: {err}"
            return False
        # The cascade check runs before every flight: outer gains that do not fit the inner
        # loop (the paper's published gains with the plain selector M, say) refuse to arm.
        report = check_cascade(inner.linearization(), inner.K, gains)
        if not report.stable:
            # STATUSTEXT holds 50 characters: the short reason goes first.
            self._controller_error = f"{kind} cascade unstable: retune QP gains ({report.describe()})"
            return False
        hover = self.quad.m * self.quad.g
        self._fc = FlightController(inner, gains, min_thrust=self.params["MPC_THR_MIN"] * hover)
        self._fc_key = key
        self._controller_error = ""
        return True

    def prearm_failures(self, t_sim: float) -> list[str]:
        """Reasons arming is refused now (empty: armable)."""
        reasons = []
        if self._sample is None:
            reasons.append("no sensor data")
        if self.sensor_lost:
            reasons.append("sensor data lost")
        if self._controller_error:
            reasons.append(self._controller_error)
        if self._flying:
            reasons.append("vehicle not landed")
        if self.mode == Mode.MISSION and not self.mission.items:
            reasons.append("no mission")
        if self.mode == Mode.OFFBOARD and not self._offboard_alive(t_sim, None):
            reasons.append("no offboard setpoints")
        return reasons

    def _armable(self) -> bool:
        return not self._controller_error and self._sample is not None and not self.sensor_lost

    # =========================================================================================
    # Helpers: navigation
    # =========================================================================================
    def _ref(self, t: float) -> tuple[float, float, float]:
        """Position reference at t [s] (core frame)."""
        if self._traj is not None and t < self._traj.t_end:
            p = self._traj.sample(t)[0]
            return float(p[0]), float(p[1]), float(p[2])
        return self._hold_point

    def _speeds(self) -> tuple[float, float, float]:
        p = self.params
        return (self._speed_xy or p["MPC_XY_CRUISE"], self._speed_up or p["MPC_Z_V_AUTO_UP"],
                self._speed_dn or p["MPC_Z_V_AUTO_DN"])

    def _duration(self, a, b, speeds) -> float:
        """Segment duration [s] so the peak speed SPEED_FACTOR * L / T respects the limits."""
        v_xy, v_up, v_dn = speeds
        L_xy = math.hypot(b[0] - a[0], b[1] - a[1])
        dz = b[2] - a[2]
        v_z = v_up if dz > 0 else v_dn
        return max(self.params["QP_SEG_T_MIN"], SPEED_FACTOR * L_xy / v_xy, SPEED_FACTOR * abs(dz) / v_z)

    def _fly_through(self, points, t: float, kind: str = "goto", acceptance: float | None = None,
                     speeds=None, last_speeds=None) -> None:
        """Bernstein segments (15)-(18) from the current reference through `points`.

        `speeds` (xy, up, down) [m/s] limit every segment, `last_speeds` the last one.
        """
        speeds = speeds or self._speeds()
        start = self._ref(t)
        traj = Trajectory()
        t0, a = t, start
        for i, b in enumerate(points):
            b = tuple(float(c) for c in b)
            use = last_speeds if (last_speeds is not None and i == len(points) - 1) else speeds
            T = self._duration(a, b, use)
            traj.append(BernsteinSegment.point_to_point(t0, t0 + T, a, b))
            t0, a = t0 + T, b
        self._traj = traj
        self._hold_point = a
        self._fc.set_trajectory(traj, t)
        self._leg = _Leg(a, traj.t_end, kind, self.params["NAV_ACC_RAD"] if acceptance is None else acceptance)

    def _hold(self, t: float, point=None) -> None:
        """Hold `point` (default: where the reference is now)."""
        p = self._ref(t) if point is None else tuple(float(c) for c in point)
        self._traj = None
        self._hold_point = p
        if self._fc is not None:
            self._fc.hold(p)
        self._leg = _Leg(p, t, "hold")

    def _arrived(self, t: float) -> bool:
        leg = self._leg
        if leg is None or t < leg.t_end:
            return False
        x, y, z = self.position
        tx, ty, tz = leg.target
        r = leg.acceptance
        return math.hypot(x - tx, y - ty) <= r and abs(z - tz) <= max(r, 0.3)

    def _start_flying(self, t: float) -> bool:
        """Leave the ground: controller reset, reference at the measured position."""
        if not self._try_build_controller():
            self._text(M.MAV_SEVERITY_CRITICAL, self._controller_error)
            return False
        self._fc.reset()
        x, y, z = self.position
        self._hold_point = (x, y, max(z, 0.0))
        self._traj = None
        self._fc.hold(self._hold_point)
        self._flying = True
        self._landed_since = None
        self._t_landed = None
        self.landed_state = M.MAV_LANDED_STATE_TAKEOFF
        return True

    def _takeoff(self, t: float, altitude: float, xy=None) -> bool:
        """Climb to `altitude` [m above ground] (at `xy` or here), then LOITER."""
        if not self._flying and not self._start_flying(t):
            return False
        x, y, _ = self._ref(t)
        if xy is not None:
            x, y = xy
        speeds = (self._speeds()[0], self.params["MPC_TKO_SPEED"], self._speeds()[2])
        self._fly_through([(x, y, altitude)], t, "takeoff", acceptance=TAKEOFF_DONE_TOL, speeds=speeds)
        return True

    def _land(self, t: float, xy=None) -> None:
        """Descend (after flying to `xy` at the current height) to below the ground."""
        x, y, z = self._ref(t)
        points = []
        if xy is not None and math.hypot(xy[0] - x, xy[1] - y) > 0.1:
            x, y = xy
            points.append((x, y, z))
        if z > 1.5:
            points.append((x, y, 1.0))
        # The last metre (to below the ground) at the landing speed.
        points.append((x, y, -LAND_TARGET_BELOW))
        sp = self._speeds()
        self._fly_through(points, t, "land", last_speeds=(sp[0], sp[1], self.params["MPC_LAND_SPEED"]))
        self.landed_state = M.MAV_LANDED_STATE_LANDING

    def _rtl(self, t: float) -> None:
        x, y, z = self._ref(t)
        hx, hy, hz = self.home
        alt = max(z, hz + self.params["RTL_RETURN_ALT"])
        points = []
        if alt > z + 0.1:
            points.append((x, y, alt))
        if math.hypot(hx - x, hy - y) > 0.1:
            points.append((hx, hy, alt))
        if points:
            self._fly_through(points, t, "rtl")
            self._rtl_pending_land = True
        else:
            self._land(t)

    # =========================================================================================
    # Modes
    # =========================================================================================
    def set_mode(self, mode: Mode, t_sim: float, t_wall: float) -> tuple[int, str]:
        """Switch to `mode` if allowed now; returns (MAV_RESULT, reason)."""
        if mode == self.mode and mode != Mode.MISSION:
            return M.MAV_RESULT_ACCEPTED, ""
        if mode in (Mode.MANUAL,):
            return M.MAV_RESULT_UNSUPPORTED, "manual modes need RC input"
        if mode == Mode.OFFBOARD and not self._offboard_alive(t_sim, t_wall):
            return M.MAV_RESULT_DENIED, "offboard: no setpoint stream"
        if mode == Mode.MISSION and not self.mission.items:
            return M.MAV_RESULT_DENIED, "no mission uploaded"
        if mode == Mode.RTL and not self._flying and self.armed:
            return M.MAV_RESULT_DENIED, "RTL: landed"
        self._enter(mode, t_sim)
        return M.MAV_RESULT_ACCEPTED, ""

    def _enter(self, mode: Mode, t: float) -> None:
        previous = self.mode
        self.mode = mode
        self._rtl_pending_land = False
        if mode != Mode.OFFBOARD:
            self.offboard_lost = False
        if mode in (Mode.LOITER, Mode.POSCTL, Mode.ALTCTL):
            if self._flying and previous != mode:
                self._hold(t)
        elif mode == Mode.TAKEOFF:
            self._pending_takeoff_alt = None
            if self.armed:
                if self._flying:
                    self._hold(t)
                else:
                    self._takeoff(t, self.home[2] + self.params["MIS_TAKEOFF_ALT"])
        elif mode == Mode.LAND:
            if self._flying:
                self._land(t)
        elif mode == Mode.RTL:
            if self._flying:
                self._rtl(t)
        elif mode == Mode.MISSION:
            if self.armed:
                self._start_mission(t)
        elif mode == Mode.OFFBOARD:
            if self.armed:
                self._apply_offboard(t, new=True)
        self._outbox.append((None, self._heartbeat()))

    # =========================================================================================
    # Missions
    # =========================================================================================
    def _validate_item(self, item: MissionItem) -> None:
        validate_item(item, self.origin, self.home_alt_amsl, self.params["MIS_DIST_MAX"],
                      self.params["QP_ALT_MAX"])

    def _on_new_mission(self, items) -> None:
        """A complete upload replaced the mission (atomic swap)."""
        n = len(items)
        self.mission_seq = min(self.mission_seq, max(n - 1, 0)) if n else 0
        self._mission_phase = "idle"
        self._outbox.append((None, self._mission_current()))
        if self.mode == Mode.MISSION and self._flying and self._t_last_poll is not None:
            if n:
                self._start_item(self._t_last_poll)
            else:
                self._hold(self._t_last_poll)

    def _start_mission(self, t: float) -> None:
        if self._mission_phase == "done":
            self.mission_seq = 0
        self._start_item(t)

    def _item_position(self, item: MissionItem, t: float) -> tuple[float, float, float]:
        if item.has_position or item.frame == M.MAV_FRAME_LOCAL_NED:
            return item.position(self.origin, self.home_alt_amsl)
        x, y, _ = self._ref(t) if self._flying else self.position
        from autopilot.mavlink.mission import RELATIVE_ALT_FRAMES
        alt = item.z + self.home_alt_amsl if item.frame in RELATIVE_ALT_FRAMES else item.z
        return x, y, alt - self.origin.alt_m

    def _start_item(self, t: float) -> None:
        """Begin the current item (skipping DO items, applying them on the way)."""
        items = self.mission.items
        while self.mission_seq < len(items):
            item = items[self.mission_seq]
            if item.command == M.MAV_CMD_DO_CHANGE_SPEED:
                self._change_speed(int(item.param1), item.param2)
                self._advance(t, report=False)
                continue
            break
        if self.mission_seq >= len(items):
            self._mission_done(t)
            return
        item = items[self.mission_seq]
        self._mission_phase = "leg"
        self._rtl_pending_land = False
        c = item.command
        if c == M.MAV_CMD_NAV_TAKEOFF:
            target = self._item_position(item, t)
            xy = target[:2] if item.has_position else None
            if not self._takeoff(t, max(target[2], 0.5), xy):
                self._mission_phase = "idle"
            return
        if not self._flying:
            # A mission started on the ground climbs first, as PX4 does.
            alt = max(self._item_position(item, t)[2] if c != M.MAV_CMD_NAV_LAND else 0.0,
                      self.home[2] + self.params["MIS_TAKEOFF_ALT"])
            if not self._takeoff(t, alt):
                self._mission_phase = "idle"
                return
            self._mission_phase = "climb"
            return
        if c in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME):
            acc = item.param2 if (c == M.MAV_CMD_NAV_WAYPOINT and math.isfinite(item.param2)
                                  and item.param2 > 0) else None
            self._fly_through([self._item_position(item, t)], t, "goto", acceptance=acc)
        elif c == M.MAV_CMD_NAV_LAND:
            p = self._item_position(item, t)
            self._land(t, p[:2])
        elif c == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._rtl(t)
        elif c == QP_CMD_LEMNISCATE:
            start = self._ref(t)
            self._traj = Trajectory([BernsteinSegment.point_to_point(t, t + 1e-3, start, start)])
            self._traj.append_lemniscate(item.param1, periods=item.param2,
                                         rate=item.param3 if item.param3 else 1.0, ramp=item.param4)
            self._hold_point = tuple(float(c) for c in self._traj.end_point)
            self._fc.set_trajectory(self._traj, t)
            self._leg = _Leg(self._hold_point, self._traj.t_end, "lemniscate", self.params["NAV_ACC_RAD"])

    def _advance(self, t: float, report: bool = True) -> None:
        if report:
            seq = self.mission_seq
            self.reached.append(seq)
            self._outbox.append((None, M.MAVLink_mission_item_reached_message(seq)))
        self.mission_seq += 1
        if self.mission_seq < len(self.mission.items):
            self._outbox.append((None, self._mission_current()))

    def _mission_done(self, t: float) -> None:
        self._mission_phase = "done"
        self.mission_seq = max(len(self.mission.items) - 1, 0)
        self._outbox.append((None, self._mission_current()))
        self._text(M.MAV_SEVERITY_INFO, "Mission finished")
        if self._flying and (self._leg is None or self._leg.kind != "land"):
            self._hold(t)

    def _mission_update(self, t: float) -> None:
        if self._mission_phase == "climb":
            if self._arrived(t):
                self.landed_state = M.MAV_LANDED_STATE_IN_AIR
                self._start_item(t)
            return
        if self._mission_phase == "leg":
            item = self.mission.items[self.mission_seq]
            if item.command == M.MAV_CMD_NAV_LAND or (item.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH):
                if self._rtl_pending_land and self._arrived(t):
                    self._rtl_pending_land = False
                    self._land(t)
                return  # reached when the land detector fires
            if self._arrived(t):
                if item.command == M.MAV_CMD_NAV_TAKEOFF:
                    self.landed_state = M.MAV_LANDED_STATE_IN_AIR
                hold = item.param1 if item.command in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME) else 0.0
                self._advance(t)
                self._mission_phase = "hold"
                self._hold_until = t + hold
            return
        if self._mission_phase == "hold" and t >= self._hold_until:
            self._start_item(t)

    def _change_speed(self, speed_type: int, speed: float) -> None:
        if speed == -1 or not math.isfinite(speed):
            return
        if speed_type in (0, 1):
            self._speed_xy = speed
        elif speed_type == 2:
            self._speed_up = speed
        elif speed_type == 3:
            self._speed_dn = speed

    # =========================================================================================
    # Offboard
    # =========================================================================================
    def _offboard_alive(self, t_sim: float, t_wall: float | None) -> bool:
        if not self._offboard.seen:
            return False
        timeout = self.params["COM_OF_LOSS_T"]
        if t_wall is None:
            return (t_sim - self._offboard.t_sim) <= timeout
        return not self._offboard.expired(t_sim, t_wall, timeout)

    def _reject_target(self, t: float, why: str) -> None:
        self.rejected_targets += 1
        if t - self._t_last_reject_text >= 1.0:
            self._t_last_reject_text = t
            self._text(M.MAV_SEVERITY_WARNING, f"target refused: {why}")

    def _check_position(self, p) -> str:
        if not all(math.isfinite(c) for c in p):
            return "position not finite"
        if math.hypot(p[0], p[1]) > self.params["MIS_DIST_MAX"]:
            return "too far from home"
        if not (-0.5 <= p[2] <= self.params["QP_ALT_MAX"]):
            return "altitude out of range"
        return ""

    def _target(self, t_sim, t_wall, mask: int, position, velocity, frame_ok: bool) -> None:
        """A SET_POSITION_TARGET_* in the core frame (unused fields as the mask says)."""
        if not frame_ok:
            self._reject_target(t_sim, "frame unsupported")
            return
        use_pos = (mask & _IGNORE_POS) != _IGNORE_POS
        use_vel = (mask & _IGNORE_VEL) != _IGNORE_VEL
        use_acc = (mask & _IGNORE_ACC) != _IGNORE_ACC
        if not use_pos and not use_vel:
            self._reject_target(t_sim, "acceleration targets unsupported" if use_acc else "empty type_mask")
            return
        if use_pos:
            base = self._ref(t_sim) if self._flying else self.position
            p = tuple(base[i] if mask & (1 << i) else position[i] for i in range(3))
            why = self._check_position(p)
            if why:
                self._reject_target(t_sim, why)
                return
            self._of_position, self._of_velocity = p, None
        else:
            v = tuple(0.0 if mask & (8 << i) else velocity[i] for i in range(3))
            if not all(math.isfinite(c) for c in v) or math.sqrt(sum(c * c for c in v)) > MAX_TARGET_SPEED:
                self._reject_target(t_sim, "velocity out of range")
                return
            self._of_velocity, self._of_position = v, None
        self._of_mask = mask
        self._offboard.mark(t_sim, t_wall)
        if self.mode == Mode.OFFBOARD and self.armed:
            self._apply_offboard(t_sim)

    def _apply_offboard(self, t: float, new: bool = False) -> None:
        if self._of_position is not None:
            p = self._of_position
            if not self._flying:
                if p[2] < 0.3 or not self._start_flying(t):
                    return
            if new or self._leg is None or max(abs(a - b) for a, b in zip(p, self._leg.target)) > 0.01:
                self._fly_through([p], t, "offboard")
        elif self._of_velocity is not None and self._flying and (new or self._leg is None
                                                                  or self._leg.kind != "velocity"):
            self._hold(t)
            self._leg.kind = "velocity"

    # =========================================================================================
    # Failsafes
    # =========================================================================================
    def _failsafe_action(self, action: int, t: float, what: str) -> None:
        """action: 0 none/land for offboard per caller, 1 hold, 2 RTL, 3 land."""
        self.failsafe_events.append(what)
        if not self._flying:
            return
        if action == 1:
            self._enter(Mode.LOITER, t)
        elif action == 2:
            self._enter(Mode.RTL, t)
        elif action == 3:
            self._enter(Mode.LAND, t)

    def _check_failsafes(self, t_sim: float, t_wall: float) -> None:
        p = self.params
        # GCS heartbeat loss: only once a GCS has been seen.
        if self._gcs.seen:
            lost = self._gcs.expired(t_sim, t_wall, p["COM_DL_LOSS_T"])
            if lost and not self.gcs_lost:
                self.gcs_lost = True
                self._text(M.MAV_SEVERITY_CRITICAL, "Failsafe: GCS connection lost")
                if self.armed and self._flying:
                    self._failsafe_action(p.get_int("NAV_DLL_ACT"), t_sim, "gcs_lost")
        # Offboard stream loss while in offboard.
        if self.mode == Mode.OFFBOARD and not self.offboard_lost and \
                not self._offboard_alive(t_sim, t_wall):
            self.offboard_lost = True
            self._text(M.MAV_SEVERITY_CRITICAL, "Failsafe: offboard setpoints lost")
            act = {0: 3, 1: 1, 2: 2}[p.get_int("COM_OBL_ACT")]
            self.failsafe_events.append("offboard_lost")
            if self._flying:
                self.mode = Mode.LOITER if act == 1 else (Mode.RTL if act == 2 else Mode.LAND)
                if act == 1:
                    self._hold(t_sim)
                elif act == 2:
                    self._rtl(t_sim)
                else:
                    self._land(t_sim)
        # Sensor samples: internal, simulation time only.
        if self._sample is not None and self._flying:
            stale = t_sim - float(self._sample[0]) > p["QP_SENS_LOSS_T"]
            bad = not all(math.isfinite(float(self._sample[i])) for i in (S_X, S_Y, S_Z, S_PHI, S_THETA))
            if (stale or bad) and not self.sensor_lost:
                self.sensor_lost = True
                self._text(M.MAV_SEVERITY_EMERGENCY, "Failsafe: sensor data lost, landing")
                self.failsafe_events.append("sensor_lost")
                self.mode = Mode.LAND
            elif not (stale or bad) and self.sensor_lost:
                self.sensor_lost = False
                self._text(M.MAV_SEVERITY_NOTICE, "Sensor data regained")
                if self.mode == Mode.LAND and self._flying:
                    self._land(t_sim)

    # =========================================================================================
    # poll: navigation, failsafes, telemetry
    # =========================================================================================
    def poll(self, t_sim: float, t_wall: float) -> list:
        """Run the commander at simulation time t_sim [s]; returns [(link or None, msg)]."""
        dt = 0.0 if self._t_last_poll is None else max(t_sim - self._t_last_poll, 0.0)
        self._t_last_poll = t_sim
        self._check_failsafes(t_sim, t_wall)
        if self.armed:
            self._navigate(t_sim, dt)
        out = self._outbox
        self._outbox = []
        out.extend(self.mission.poll(t_sim, t_wall))
        for mid in self.telemetry.due(t_sim):
            msg = self._build(mid, t_sim)
            if msg is not None:
                out.append((None, msg))
        return out

    def _navigate(self, t: float, dt: float) -> None:
        p = self.params
        if not self._flying:
            # Armed on the ground: disarm after a while without a take-off.
            # (0 disables either.)
            limit = p["COM_DISARM_LAND"] if self._t_landed is not None else p["COM_DISARM_PRFLT"]
            since = self._t_landed if self._t_landed is not None else self._t_armed
            if limit > 0 and t - since >= limit:
                self._disarm(t, "auto-disarm on the ground")
            return
        if self.landed_state == M.MAV_LANDED_STATE_TAKEOFF and self._leg is not None and \
                self._leg.kind == "takeoff" and self._arrived(t):
            self.landed_state = M.MAV_LANDED_STATE_IN_AIR
            if self.mode == Mode.TAKEOFF:
                self._enter(Mode.LOITER, t)
        mode = self.mode
        if mode == Mode.MISSION:
            self._mission_update(t)
        elif mode == Mode.RTL and self._rtl_pending_land and self._arrived(t):
            self._rtl_pending_land = False
            self._land(t)
        elif mode == Mode.OFFBOARD and self._of_velocity is not None and self._leg is not None \
                and self._leg.kind == "velocity":
            x, y, z = self._hold_point
            vx, vy, vz = self._of_velocity
            self._hold_point = (x + vx * dt, y + vy * dt, max(z + vz * dt, 0.0))
            self._fc.hold(self._hold_point)
            self._leg.target = self._hold_point
        self._detect_landing(t)

    def _detect_landing(self, t: float) -> None:
        leg = self._leg
        if leg is None or leg.kind != "land":
            self._landed_since = None
            return
        _, _, z = self.position
        vz = self.velocity[2]
        low_thrust = self._fc.command[0] < 0.8 * self.quad.m * self.quad.g
        if z < 0.3 and abs(vz) < 0.2 and low_thrust:
            # Maybe landed: keep the estimator from integrating the ground's reaction.
            self._fc.reset_integrators()
            if self._landed_since is None:
                self._landed_since = t
            elif t - self._landed_since >= LAND_DETECT_TIME:
                self._on_landed(t)
        else:
            self._landed_since = None

    def _on_landed(self, t: float) -> None:
        self._flying = False
        self._leg = None
        self._traj = None
        self._t_landed = t
        self.landed_state = M.MAV_LANDED_STATE_ON_GROUND
        self._text(M.MAV_SEVERITY_INFO, "Landing detected")
        if self.mode == Mode.MISSION and self._mission_phase == "leg":
            self._advance(t)
            self._mission_done(t)

    # =========================================================================================
    # Arming
    # =========================================================================================
    def _arm(self, t: float, force: bool) -> tuple[int, str]:
        if self.armed:
            return M.MAV_RESULT_ACCEPTED, ""
        self._try_build_controller()
        if not force:
            reasons = self.prearm_failures(t)
            if reasons:
                for r in reasons:
                    self._text(M.MAV_SEVERITY_CRITICAL, f"Preflight Fail: {r}")
                return M.MAV_RESULT_DENIED, reasons[0]
        if self._fc is None:
            return M.MAV_RESULT_FAILED, self._controller_error
        self.armed = True
        self._t_armed = t
        self._t_landed = None
        x, y, z = self.position
        self.home = (x, y, max(z, 0.0))
        self._text(M.MAV_SEVERITY_INFO, "Armed")
        self._outbox.append((None, self._home_position()))
        if self.mode == Mode.MISSION:
            self._start_mission(t)
        elif self.mode == Mode.TAKEOFF:
            alt = self._pending_takeoff_alt
            self._takeoff(t, alt if alt is not None else self.home[2] + self.params["MIS_TAKEOFF_ALT"])
        elif self.mode == Mode.OFFBOARD:
            self._apply_offboard(t, new=True)
        return M.MAV_RESULT_ACCEPTED, ""

    def _disarm(self, t: float, why: str, force: bool = False) -> tuple[int, str]:
        if not self.armed:
            return M.MAV_RESULT_ACCEPTED, ""
        if self._flying and not force:
            self._text(M.MAV_SEVERITY_WARNING, "Disarm refused: in air")
            return M.MAV_RESULT_DENIED, "in air"
        self.armed = False
        self._flying = False
        self._leg = None
        self._traj = None
        self._t_landed = None
        self.landed_state = M.MAV_LANDED_STATE_ON_GROUND
        self._text(M.MAV_SEVERITY_INFO, f"Disarmed ({why})")
        return M.MAV_RESULT_ACCEPTED, ""

    # =========================================================================================
    # Incoming messages
    # =========================================================================================
    def handle(self, msg, t_sim: float, t_wall: float, link: int = 0) -> list:
        """Replies to one incoming MAVLink message (for the link it came on)."""
        t = msg.get_type()
        if t == "BAD_DATA":
            return []
        if hasattr(msg, "target_system") and msg.target_system not in (0, self.sysid):
            return []
        if t == "HEARTBEAT":
            if msg.type == M.MAV_TYPE_GCS:
                self._gcs.mark(t_sim, t_wall)
                if self.gcs_lost:
                    self.gcs_lost = False
                    self._text(M.MAV_SEVERITY_NOTICE, "GCS connection regained")
            return []
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            if msg.target_component not in (0, self.compid):
                return []
            return self._command(msg, t_sim, t_wall)
        if t.startswith("PARAM_"):
            if getattr(msg, "target_component", 0) not in (0, self.compid):
                return []
            replies = self.param_protocol.handle(msg)
            if replies is not None:
                return replies
            return []
        if t.startswith("MISSION_"):
            if getattr(msg, "target_component", 0) not in (0, self.compid):
                return []
            if t == "MISSION_SET_CURRENT":
                return self._set_current(msg.seq, t_sim)
            replies = self.mission.handle(msg, t_sim, t_wall, link)
            return replies or []
        if t == "SET_MODE":
            custom = int(msg.custom_mode)
            mode = mode_from_custom((custom >> 16) & 0xFF, (custom >> 24) & 0xFF)
            if mode is None or not msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return [statustext(M.MAV_SEVERITY_WARNING, "mode unsupported")]
            result, why = self.set_mode(mode, t_sim, t_wall)
            return [statustext(M.MAV_SEVERITY_WARNING, f"mode change refused: {why}")] if why else []
        if t == "SET_POSITION_TARGET_LOCAL_NED":
            if msg.target_component not in (0, self.compid):
                return []
            pos = frames.ned_to_enu(msg.x, msg.y, msg.z)
            vel = frames.ned_to_enu(msg.vx, msg.vy, msg.vz)
            mask = _swap_xy_mask(msg.type_mask)
            self._target(t_sim, t_wall, mask, pos, vel, msg.coordinate_frame == M.MAV_FRAME_LOCAL_NED)
            return []
        if t == "SET_POSITION_TARGET_GLOBAL_INT":
            if msg.target_component not in (0, self.compid):
                return []
            ok = msg.coordinate_frame in (M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                          M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT)
            lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7
            pos = (math.nan,) * 3
            if ok and abs(lat) <= 90 and abs(lon) <= 180 and math.isfinite(msg.alt):
                alt = msg.alt + (self.home_alt_amsl if msg.coordinate_frame in
                                 (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT) else 0.0)
                pos = self.origin.to_local(lat, lon, alt)
            vel = frames.ned_to_enu(msg.vx, msg.vy, msg.vz)
            self._target(t_sim, t_wall, _swap_xy_mask(msg.type_mask), pos, vel, ok)
            return []
        return []

    def _set_current(self, seq: int, t: float) -> list:
        if not 0 <= seq < len(self.mission.items):
            return [statustext(M.MAV_SEVERITY_WARNING, f"mission item {seq} does not exist")]
        self.mission_seq = seq
        if self._mission_phase == "done":
            self._mission_phase = "idle"
        if self.mode == Mode.MISSION and self.armed:
            self._start_item(t)
        return [self._mission_current()]

    # -- commands ------------------------------------------------------------------------------
    def _command(self, msg, t_sim: float, t_wall: float) -> list:
        cmd = int(msg.command)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.get_type() == "COMMAND_INT":
            p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z]
            frame = msg.frame
            if frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                         M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
                # INT32_MAX is the "unset" value of x/y in COMMAND_INT.
                p[4] = math.nan if msg.x == 2**31 - 1 else msg.x * 1e-7
                p[5] = math.nan if msg.y == 2**31 - 1 else msg.y * 1e-7
        else:
            p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
            frame = M.MAV_FRAME_GLOBAL
        result, why, extra = self._run_command(cmd, p, frame, t_sim, t_wall)
        replies = [command_ack(cmd, result, src[0], src[1])]
        if why:
            sev = M.MAV_SEVERITY_WARNING if result != M.MAV_RESULT_ACCEPTED else M.MAV_SEVERITY_INFO
            replies.append(statustext(sev, why))
        replies.extend(extra)
        return replies

    def _global_to_core(self, lat, lon, alt, frame, t):
        """Command position (NaN: keep the current one) -> core position, or an error text."""
        x, y, z = self._ref(t) if self._flying else self.position
        if math.isfinite(lat) and math.isfinite(lon):
            if not (-90 <= lat <= 90) or not (-180 <= lon <= 180):
                return None, "latitude/longitude out of range"
            if not (lat == 0 and lon == 0):
                x, y, _ = self.origin.to_local(lat, lon, self.origin.alt_m)
        elif math.isfinite(lat) != math.isfinite(lon):
            return None, "latitude and longitude must both be given"
        if math.isfinite(alt):
            rel = frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
            z = alt + (self.home_alt_amsl if rel else 0.0) - self.origin.alt_m
        elif not (alt != alt):
            return None, "altitude not finite"
        why = self._check_position((x, y, z))
        return ((x, y, z), "") if not why else (None, why)

    def _run_command(self, cmd, p, frame, t, t_wall):
        """-> (MAV_RESULT, text, extra replies)."""
        A, D, U = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            force = p[1] == ARM_FORCE_MAGIC
            if p[0] == 1:
                r, why = self._arm(t, force)
            elif p[0] == 0:
                r, why = self._disarm(t, "command", force)
            else:
                r, why = D, "param1 must be 0 or 1"
            return r, why if r != A else "", []
        if cmd == M.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return U, "only PX4 custom modes are supported", []
            mode = mode_from_custom(int(p[1]), int(p[2]))
            if mode is None:
                return U, f"mode {int(p[1])}/{int(p[2])} unsupported", []
            r, why = self.set_mode(mode, t, t_wall)
            return r, why, []
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            alt = p[6]
            if alt != alt:
                z = self.home[2] + self.params["MIS_TAKEOFF_ALT"]
            elif not math.isfinite(alt):
                return D, "takeoff altitude not finite", []
            elif frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
                z = alt + self.home[2]
            else:  # COMMAND_LONG: AMSL, as PX4 reads param7
                z = alt - self.origin.alt_m
            if not (0.5 <= z - self.home[2] <= self.params["QP_ALT_MAX"]):
                return D, f"takeoff altitude {z - self.home[2]:.1f} m out of range", []
            if self._flying:
                return D, "already flying", []
            self.mode = Mode.TAKEOFF
            self._pending_takeoff_alt = z
            if self.armed:
                self._takeoff(t, z)
            self._outbox.append((None, self._heartbeat()))
            return A, "", []
        if cmd == M.MAV_CMD_NAV_LAND:
            r, why = self.set_mode(Mode.LAND, t, t_wall)
            return r, why, []
        if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            if not (self.armed and self._flying):
                return D, "RTL: not flying", []
            r, why = self.set_mode(Mode.RTL, t, t_wall)
            return r, why, []
        if cmd == M.MAV_CMD_MISSION_START:
            n = len(self.mission.items)
            if n == 0:
                return D, "no mission uploaded", []
            first = int(p[0]) if math.isfinite(p[0]) else 0
            if not 0 <= first < n:
                return D, f"mission item {first} does not exist", []
            self.mission_seq = first
            self._mission_phase = "idle"
            r, why = self.set_mode(Mode.MISSION, t, t_wall)
            return r, why, []
        if cmd == M.MAV_CMD_DO_SET_MISSION_CURRENT:
            seq = int(p[0]) if math.isfinite(p[0]) else -1
            if not 0 <= seq < len(self.mission.items):
                return D, f"mission item {seq} does not exist", []
            return A, "", self._set_current(seq, t)
        if cmd == M.MAV_CMD_DO_REPOSITION:
            if not (self.armed and self._flying):
                return D, "reposition: not flying", []
            target, why = self._global_to_core(p[4], p[5], p[6], frame, t)
            if target is None:
                return D, f"reposition refused: {why}", []
            if math.isfinite(p[0]) and p[0] > 0:
                if p[0] > MAX_TARGET_SPEED:
                    return D, "reposition speed out of range", []
                self._speed_xy = p[0]
            self.mode = Mode.LOITER
            self._fly_through([target], t, "goto")
            self._outbox.append((None, self._heartbeat()))
            return A, "", []
        if cmd == M.MAV_CMD_DO_SET_HOME:
            if p[0] == 1:
                x, y, z = self.position
                self.home = (x, y, max(z, 0.0))
            else:
                target, why = self._global_to_core(p[4], p[5], p[6], M.MAV_FRAME_GLOBAL, t)
                if target is None or not all(math.isfinite(c) for c in p[4:7]):
                    return D, f"home refused: {why or 'position missing'}", []
                self.home = target
            self._outbox.append((None, self._home_position()))  # on change, to every link
            return A, "", []
        if cmd == M.MAV_CMD_DO_CHANGE_SPEED:
            if not (math.isfinite(p[1]) and (p[1] == -1 or 0 < p[1] <= MAX_TARGET_SPEED)) or int(p[0]) not in (0, 1, 2, 3):
                return D, "speed out of range", []
            self._change_speed(int(p[0]), p[1])
            return A, "", []
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid = int(p[0]) if math.isfinite(p[0]) else -1
            if not self.telemetry.set_interval(mid, p[1], t):
                return U, "", []
            return A, "", []
        if cmd == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = int(p[0]) if math.isfinite(p[0]) else -1
            return A, "", [M.MAVLink_message_interval_message(mid, self.telemetry.interval_us(mid))]
        if cmd == M.MAV_CMD_REQUEST_MESSAGE:
            mid = int(p[0]) if math.isfinite(p[0]) else -1
            msg = self._build(mid, t, requested=True)
            if msg is None:
                return U, "", []
            return A, "", [msg]
        if cmd == M.MAV_CMD_GET_HOME_POSITION:  # deprecated, still sent by MAVProxy
            return A, "", [self._home_position()]
        if cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return A, "", [self._autopilot_version()]
        if cmd == M.MAV_CMD_INJECT_FAILURE:
            return self._inject_failure(p, t)
        if cmd == QP_CMD_ADDITIVE_FAULT:
            return self._additive_fault(p, t)
        return U, "", []

    def _inject_failure(self, p, t):
        A, D, U = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED
        if self.params.get_int("SYS_FAILURE_EN") != 1:
            return D, "failure injection disabled (SYS_FAILURE_EN)", []
        unit, ftype = int(p[0]), int(p[1])
        instance = int(p[2]) if math.isfinite(p[2]) else 0
        if unit != M.FAILURE_UNIT_SYSTEM_MOTOR or "motor_efficiency" not in self.capabilities:
            return U, "", []
        if ftype == M.FAILURE_TYPE_OK:
            eff = 1.0
        elif ftype == M.FAILURE_TYPE_OFF:
            eff = 0.0
        elif ftype == M.FAILURE_TYPE_SLOW:
            # param4: remaining efficiency fraction (quadpilot's reading of "slow").
            eff = p[3] if (math.isfinite(p[3]) and 0.0 < p[3] < 1.0) else 0.5
        else:
            return U, "", []
        if not 0 <= instance <= 4:
            return D, f"motor {instance} does not exist", []
        current = list(self._efficiency)
        for i in range(4):
            if instance == 0 or instance == i + 1:
                current[i] = eff
        self._efficiency = tuple(current)
        self.motor_failure = any(e < 1.0 for e in current)
        self._fault_requests.append(FaultRequest("efficiency", efficiency=self._efficiency))
        which = "all motors" if instance == 0 else f"motor {instance}"
        return A, f"Failure: {which} efficiency {eff:.2f} at t={t:.3f} s", []

    def _additive_fault(self, p, t):
        A, D, U = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED
        if "additive" not in self.capabilities:
            return U, "", []
        if self.params.get_int("SYS_FAILURE_EN") != 1:
            return D, "failure injection disabled (SYS_FAILURE_EN)", []
        comps = p[0:4]
        if not all(math.isfinite(c) and abs(c) <= MAX_FAULT for c in comps):
            return D, "fault components out of range", []
        t_on = p[4]
        if t_on != t_on or t_on < 0:
            t_on = t
        elif not math.isfinite(t_on):
            return D, "fault time not finite", []
        fault = ActuatorFault(float(t_on), float(comps[0]), float(comps[1]), float(comps[2]), float(comps[3]))
        self._fault_requests.append(FaultRequest("additive", additive=fault))
        return A, f"Fault at t={t_on:.3f} s: dF={comps[0]:g} N", []

    def take_fault_requests(self) -> list[FaultRequest]:
        """Faults injected since the last call, for the shell to apply to the plant."""
        out, self._fault_requests = self._fault_requests, []
        return out

    # =========================================================================================
    # Outgoing messages
    # =========================================================================================
    def _time_boot_ms(self, t: float) -> int:
        return int(t * 1000.0) & 0xFFFFFFFF

    def _heartbeat(self):
        base = self.mode.base_mode_flags | (M.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base,
                                           self.mode.custom_mode, self.system_status, 3)

    def _autopilot_version(self):
        caps = (M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT |
                M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE |
                M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED |
                M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT |
                M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT)
        uid = 0x5150_0000_0000_0000 | self.sysid  # "QP" + system id: stable per vehicle
        return M.MAVLink_autopilot_version_message(caps, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8,
                                                   [0] * 8, 0, 0, uid, [0] * 18)

    def _home_position(self):
        lat, lon, alt = self.origin.to_global(*self.home)
        n, e, d = frames.enu_to_ned(*self.home)
        return M.MAVLink_home_position_message(int(round(lat * 1e7)), int(round(lon * 1e7)),
                                               int(round(alt * 1000)), n, e, d, [1.0, 0.0, 0.0, 0.0],
                                               0.0, 0.0, 0.0, 0)

    def _mission_current(self):
        n = len(self.mission.items)
        if n == 0:
            state = M.MISSION_STATE_NO_MISSION
        elif self._mission_phase == "done":
            state = M.MISSION_STATE_COMPLETE
        elif self.mode == Mode.MISSION and self.armed:
            state = M.MISSION_STATE_ACTIVE
        elif self._mission_phase == "idle" and self.mission_seq == 0:
            state = M.MISSION_STATE_NOT_STARTED
        else:
            state = M.MISSION_STATE_PAUSED
        return M.MAVLink_mission_current_message(self.mission_seq, n, state,
                                                 1 if self.mode == Mode.MISSION else 2)

    def _sys_status(self, t: float):
        health = SENSORS
        if self.motor_failure:
            health &= ~M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        if self.sensor_lost:
            health &= ~(M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_AHRS)
        present = SENSORS | M.MAV_SYS_STATUS_PREARM_CHECK
        if self._armable():
            health |= M.MAV_SYS_STATUS_PREARM_CHECK
        # No battery model: a full 4S pack (16.2 V), current unknown.
        return M.MAVLink_sys_status_message(present, present, health, 100, 16200, -1, 100,
                                            0, 0, 0, 0, 0, 0)

    def _build(self, mid: int, t: float, requested: bool = False):
        """The message `mid` now, or None (not available / nothing to say)."""
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            return self._heartbeat()
        if mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self._autopilot_version()
        if mid == M.MAVLINK_MSG_ID_HOME_POSITION:
            return self._home_position()
        if mid == M.MAVLINK_MSG_ID_SYS_STATUS:
            return self._sys_status(t)
        if mid == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, self.landed_state)
        if mid == M.MAVLINK_MSG_ID_MISSION_CURRENT:
            return self._mission_current()
        if mid == M.MAVLINK_MSG_ID_BATTERY_STATUS:
            return M.MAVLink_battery_status_message(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO,
                                                    32767, [4050] * 4 + [65535] * 6, -1, -1, -1, 100)
        s = self._sample
        if s is None:
            return None
        tb = self._time_boot_ms(float(s[0]))
        x, y, z = float(s[S_X]), float(s[S_Y]), float(s[S_Z])
        vx, vy, vz = float(s[S_VX]), float(s[S_VY]), float(s[S_VZ])
        if mid in (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION):
            phi, theta, psi = float(s[S_PHI]), float(s[S_THETA]), float(s[S_PSI])
            if self._fc is not None and self._flying:
                est = self._fc.inner.estimate
                rates = frames.body_rates_frd(phi, theta, float(est[1]), float(est[3]), float(est[5]))
            else:
                rates = (0.0, 0.0, 0.0)
            roll, pitch, yaw = frames.euler_core_to_frd(phi, theta, psi)
            if mid == M.MAVLINK_MSG_ID_ATTITUDE:
                return M.MAVLink_attitude_message(tb, roll, pitch, yaw, *rates)
            q = frames.quaternion_from_euler(roll, pitch, yaw)
            return M.MAVLink_attitude_quaternion_message(tb, *q, *rates, [0.0, 0.0, 0.0, 0.0])
        n, e, d = frames.enu_to_ned(x, y, z)
        vn, ve, vd = frames.enu_to_ned(vx, vy, vz)
        if mid == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return M.MAVLink_local_position_ned_message(tb, n, e, d, vn, ve, vd)
        if mid in (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_GPS_RAW_INT,
                   M.MAVLINK_MSG_ID_VFR_HUD):
            lat, lon, alt = self.origin.to_global(x, y, z)
            heading = math.degrees(frames.yaw_ned_from_psi(float(s[S_PSI]))) % 360.0
            if mid == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
                return M.MAVLink_global_position_int_message(
                    tb, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                    int(round((z - self.home[2]) * 1000)), _cm(vn), _cm(ve), _cm(vd),
                    int(round(heading * 100)) % 36000)
            ground = math.hypot(vn, ve)
            if mid == M.MAVLINK_MSG_ID_GPS_RAW_INT:
                cog = int(round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100)) if ground > 0.2 else 65535
                return M.MAVLink_gps_raw_int_message(
                    int(float(s[0]) * 1e6), M.GPS_FIX_TYPE_3D_FIX, int(round(lat * 1e7)),
                    int(round(lon * 1e7)), int(round(alt * 1000)), 80, 120, int(round(ground * 100)),
                    cog, 12, int(round(alt * 1000)), 300, 500, 100, 0, 0)
            throttle = int(round(100 * min(self._fc.command[0] / (2 * self.quad.m * self.quad.g), 1.0))) \
                if self._flying else 0
            return M.MAVLink_vfr_hud_message(ground, ground, int(round(heading)) % 360, throttle, alt, -vd)
        if mid == M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED:
            if self.mode != Mode.OFFBOARD and not requested:
                return None
            tx, ty, tz = self._ref(t) if self._flying else self.position
            tn, te, td = frames.enu_to_ned(tx, ty, tz)
            return M.MAVLink_position_target_local_ned_message(
                tb, M.MAV_FRAME_LOCAL_NED, _IGNORE_VEL | _IGNORE_ACC | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
                | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE, tn, te, td, 0, 0, 0, 0, 0, 0, 0, 0)
        return None


def _cm(v: float) -> int:
    """Velocity [m/s] -> int16 [cm/s], saturated."""
    return max(-32768, min(32767, int(round(v * 100))))


def _swap_xy_mask(mask: int) -> int:
    """type_mask with the x/y (and vx/vy, ax/ay) ignore bits swapped: NED's x is North, the
    core's x is East, so the bits must follow the components they describe."""
    out = mask & ~0b111111111
    for base in (0, 3, 6):
        bx, by, bz = (mask >> base) & 1, (mask >> (base + 1)) & 1, (mask >> (base + 2)) & 1
        out |= (by << base) | (bx << (base + 1)) | (bz << (base + 2))
    return out
