"""The one parameter registry of the vehicle: name, type, default, range, unit, description.

Every tunable of the MAVLink vehicle is declared once here, with its default, range and unit;
each declaration is a module constant of the parameter's name, its handle (:class:`Param`), and
:data:`PARAMETERS` lists them in order. The parameter protocol, the commander and the shells
read values from a :class:`ParameterRegistry` built on it, through the handles
(``params[P.MPC_XY_CRUISE]``). Names follow PX4 where PX4 has the same parameter (``MAV_SYS_ID``, ``COM_DL_LOSS_T``,
``NAV_DLL_ACT``, ``MIS_TAKEOFF_ALT``, ...) and start with ``QP_`` where the meaning is
quadpilot's own. Names are at most 16 characters (MAVLink's ``param_id``), enforced.

Types: ``REAL32`` values are stored rounded to float32, so the value a client reads back is
exactly the value the vehicle uses; ``INT32`` values are integers (sent PX4-style, bytewise in
the float field of PARAM_VALUE). The home's coordinates are the exception (``exact``): kept in
double precision, as PX4 keeps home (float32 steps of latitude are 3.8e-6 deg, 0.4 m: every
global waypoint would land up to 0.2 m off); PARAM_VALUE carries them rounded to float32, and a
PARAM_SET of that rounded value (a client writing back what it read) leaves them unchanged.

Parameter files
---------------
:meth:`ParameterRegistry.save` writes MAVProxy's format, one ``NAME VALUE`` per line with ``#``
comments. :meth:`ParameterRegistry.load` reads that format and also QGroundControl's
tab-separated ``sysid compid NAME VALUE type`` lines, so a file saved by either tool loads.
"""
from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

from autopilot.control.gains import VEHICLE_GAINS

__all__ = ["ParamSpec", "Param", "SetStatus", "SetResult", "ParameterRegistry", "PARAMETERS",
           "NAME_MAX_LEN", "float32"]  # and one handle (Param) per parameter, named as the parameter

NAME_MAX_LEN = 16
"""Longest parameter name MAVLink can carry (param_id is char[16])."""

REAL32 = "REAL32"
INT32 = "INT32"


def float32(value: float) -> float:
    """``value`` rounded to the nearest float32 (what PARAM_VALUE.param_value can carry); past
    float32's range it is infinite, as IEEE 754 rounding makes it (so a range check refuses it)."""
    try:
        return struct.unpack("<f", struct.pack("<f", value))[0]
    except OverflowError:
        return math.copysign(math.inf, value)


@dataclass(frozen=True)
class ParamSpec:
    """Declaration of one parameter.

    Attributes
    ----------
    name : str
        At most 16 characters, upper case.
    default, min, max : float
        Default and inclusive range, in `unit`.
    unit : str
        SI unit or "" (enumerations, counts).
    description : str
        One line, with the meaning of enumeration values.
    type : {"REAL32", "INT32"}
    exact : bool
        A REAL32 kept in double precision (see the module notes).
    """

    name: str
    default: float
    min: float
    max: float
    unit: str
    description: str
    type: str = REAL32
    exact: bool = False
    values: tuple | None = None
    """The values offered within [min, max] (None: all); another is refused, naming them."""

    def __post_init__(self):
        if not self.name or len(self.name) > NAME_MAX_LEN:
            raise ValueError(f"parameter name {self.name!r} must have 1 to {NAME_MAX_LEN} characters")
        if self.type not in (REAL32, INT32):
            raise ValueError(f"{self.name}: type must be REAL32 or INT32")
        if not (self.min <= self.default <= self.max):
            raise ValueError(f"{self.name}: default {self.default} outside [{self.min}, {self.max}]")
        if self.values is not None and self.default not in self.values:
            raise ValueError(f"{self.name}: default {self.default} not one of {self.values}")


class SetStatus(Enum):
    OK = "ok"
    UNKNOWN = "unknown parameter"
    NOT_FINITE = "value is not finite"
    OUT_OF_RANGE = "value out of range"
    NOT_INTEGER = "integer parameter given a fractional value"
    READ_ONLY = "parameter is read-only"
    REFUSED = "refused by a rule across parameters"


@dataclass(frozen=True)
class SetResult:
    """Outcome of :meth:`ParameterRegistry.set`.

    Attributes
    ----------
    status : SetStatus
    value : float or None
        The parameter's value after the call (the old value when refused; None if unknown).
    message : str
        Human-readable reason, for STATUSTEXT.
    """

    status: SetStatus
    value: float | None
    message: str

    @property
    def ok(self) -> bool:
        return self.status is SetStatus.OK


class Param(str):
    """The handle of one declared parameter: its name (a ``str``, so a registry, a parameter
    file and the MAVLink param_id take it as they take the name) with its declaration.

    Code reads a parameter through its handle, ``params[P.MPC_XY_CRUISE]`` with
    ``from autopilot import parameters as P``, so a search for the handle finds every use and
    a misspelt name fails at import, not at the first read in flight.
    """

    spec: ParamSpec

    def __new__(cls, spec: ParamSpec):
        handle = super().__new__(cls, spec.name)
        handle.spec = spec
        return handle

    def __reduce__(self):  # pickled (Dask, multiprocessing) as the plain name
        return str, (str(self),)

    @property
    def unit(self) -> str:
        return self.spec.unit

    @property
    def default(self) -> float:
        return self.spec.default

    @property
    def range(self) -> tuple[float, float]:
        return self.spec.min, self.spec.max


_DECLARED: list[ParamSpec] = []


def _declare(name: str, default: float, lo: float, hi: float, unit: str, description: str,
             type: str = REAL32, exact: bool = False, values: tuple | None = None) -> Param:
    """Declare a parameter (its place in PARAMETERS is the declaration's) and return its handle."""
    spec = ParamSpec(name, default, lo, hi, unit, description, type, exact, values)
    _DECLARED.append(spec)
    return Param(spec)


def _fixed(name: str, value: float, unit: str, why: str, type: str = INT32) -> Param:
    """A PX4 parameter quadpilot has at one value only (range [value, value]); `why` says what
    quadpilot does, and a set of another value is refused with it."""
    return _declare(name, value, value, value, unit, f"fixed at {value:g}: {why}", type)


_VEHICLE = VEHICLE_GAINS["lmi"]
assert VEHICLE_GAINS["ekf_lqr"] == _VEHICLE, "one set of gain parameters: both controllers' vehicle gains"

# -- the declarations: each is the parameter's handle (`Param`), read as ``params[P.NAME]`` ------
MAV_SYS_ID = _declare("MAV_SYS_ID", 1, 1, 250, "",
                      "MAVLink system id of the vehicle (applied at restart; PX4's range)", INT32)
SYS_AUTOSTART = _declare("SYS_AUTOSTART", 4001, 0, 9_999_999, "",
                         "Airframe id shown to ground stations (4001: generic quadcopter)", INT32)
QP_CTRL = _declare("QP_CTRL", 0, 0, 1, "",
                   "Inner loop: 0 LMI observer-based feedback, 1 EKF-LQR (applied when arming)", INT32)
QP_PREFILTER = _declare("QP_PREFILTER", 1, 0, 1, "",
                        "Inner-loop set-point matrix: 0 the paper's selector M, 1 exact pre-filter M* (applied when "
                        "arming)",
                        INT32)
QP_TUNING = _declare("QP_TUNING", 3, 0, 3, "",
                     "Inner-loop design and default outer gains: 0 the paper's, 1 delay-tolerant (25 ms of command "
                     "delay in hover), 2 both with the delay in their model (delay line, 30 ms checked and flown), "
                     "3 (the vehicle's) as 2 with faster fault estimates for the filtered angles of QP_ATT_SRC 1 "
                     "(30 ms flown with it, the paper's full fault at 24-25 deg); applied when arming", INT32)
# -- outer gains (issue 20: PX4's MPC_XY_P / MPC_Z_P, per-axis position gains) ---------------
# k_p1, k_p2 (x, y), k_p2 (z), k_i2 of eqs. (11)-(12); defaults: the vehicle's gains
# (`autopilot.control.gains.VEHICLE_GAINS`), kept in double precision (exact) so the default
# vehicle flies them to the bit. Applied in flight at the next step boundary, as PX4 applies its
# gains at a parameter update; a change the cascade check finds unstable is refused
# (`autopilot.vehicle.controller_assembly`). QP_POS_P (one position gain) is retired: RETIRED.
QP_GAINS = _declare("QP_GAINS", 0, 0, 1, "",
                    "Outer gains QP_TUNING 0 flies: 0 the paper's for the controller (the gains below are then "
                    "refused), 1 QP_VEL_P/MPC_XY_P/MPC_Z_P/QP_POS_I; QP_TUNING 1, 2 always fly those (when arming)",
                    INT32)
QP_VEL_P = _declare("QP_VEL_P", _VEHICLE.k_p1, 0.0, 1000.0, "1/s", "Velocity P gain k_p1 of eq. (11), x, y and z",
                    exact=True)
MPC_XY_P = _declare("MPC_XY_P", _VEHICLE.k_p2, 0.0, 1000.0, "1/s",
                    "Horizontal position P gain k_p2 of eq. (12): velocity set-point per m of error (PX4: 0.95 in "
                    "0..2)", exact=True)
MPC_Z_P = _declare("MPC_Z_P", _VEHICLE.k_p2_z, 0.0, 1000.0, "1/s",
                   "Vertical position P gain of eq. (12): velocity set-point per m of error (PX4: 1 in 0.1..1.5)",
                   exact=True)
QP_POS_I = _declare("QP_POS_I", _VEHICLE.k_i2, 0.0, 1000.0, "1/s^2", "Position I gain k_i2 of eq. (12), x, y and z",
                    exact=True)
# -- end outer gains
MPC_THR_MIN = _declare("MPC_THR_MIN", 0.25, 0.0, 0.75, "norm",
                       "Thrust floor in flight, fraction of the hover thrust m g (keeps torque authority near the "
                       "ground)")
MPC_XY_CRUISE = _declare("MPC_XY_CRUISE", 5.0, 0.2, 10.0, "m/s",
                         "Peak horizontal speed of mission and reposition segments (PX4's default)")
MPC_Z_V_AUTO_UP = _declare("MPC_Z_V_AUTO_UP", 1.5, 0.2, 5.0, "m/s", "Peak climb speed of automatic segments")
MPC_Z_V_AUTO_DN = _declare("MPC_Z_V_AUTO_DN", 1.0, 0.2, 5.0, "m/s", "Peak descent speed of automatic segments")
MPC_LAND_SPEED = _declare("MPC_LAND_SPEED", 0.7, 0.2, 3.0, "m/s", "Peak speed of the final landing descent")
MPC_TKO_SPEED = _declare("MPC_TKO_SPEED", 1.5, 0.2, 5.0, "m/s", "Peak climb speed of a take-off")
QP_SEG_T_MIN = _declare("QP_SEG_T_MIN", 1.0, 0.1, 60.0, "s", "Shortest duration of a Bernstein segment")
MPC_XY_VEL_MAX = _declare("MPC_XY_VEL_MAX", 12.0, 0.5, 20.0, "m/s",
                          "Largest horizontal speed of any leg or velocity target")
MPC_Z_VEL_MAX_UP = _declare("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, "m/s",
                            "Largest climb speed of any leg or velocity target")
MPC_Z_VEL_MAX_DN = _declare("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, "m/s",
                            "Largest descent speed of any leg or velocity target")
MPC_ACC_HOR = _declare("MPC_ACC_HOR", 2.0, 0.5, 5.0, "m/s^2", "Largest horizontal acceleration of a planned leg")
MPC_ACC_UP_MAX = _declare("MPC_ACC_UP_MAX", 2.0, 0.5, 8.0, "m/s^2", "Largest upward acceleration of a planned leg")
MPC_ACC_DOWN_MAX = _declare("MPC_ACC_DOWN_MAX", 1.5, 0.5, 5.0, "m/s^2",
                            "Largest downward acceleration of a planned leg")
MPC_JERK_AUTO = _declare("MPC_JERK_AUTO", 4.0, 1.0, 80.0, "m/s^3",
                         "Largest jerk of automatic legs (missions, go-to, RTL, hold)")
MPC_JERK_MAX = _declare("MPC_JERK_MAX", 4.0, 0.5, 500.0, "m/s^3", "Largest jerk of offboard velocity targets")
QP_REPLAN_ERR = _declare("QP_REPLAN_ERR", 2.0, 0.1, 100.0, "m",
                         "A re-plan starts from the measured state (not the reference) beyond this tracking error")
MIS_TAKEOFF_ALT = _declare("MIS_TAKEOFF_ALT", 2.5, 0.5, 100.0, "m",
                           "Take-off altitude above home when a command gives none")
NAV_ACC_RAD = _declare("NAV_ACC_RAD", 1.0, 0.05, 50.0, "m", "Default acceptance radius of a waypoint")
# -- fly-through waypoints (issue 20): PX4's corner speed at a waypoint with hold time 0 ----------
MPC_XY_TRAJ_P = _declare("MPC_XY_TRAJ_P", 0.5, 0.1, 1.0, "norm",
                         "Share of MPC_ACC_HOR a fly-through corner's speed is computed with (PX4's "
                         "sqrt(P a R tan(alpha/2)))")
NAV_MC_ALT_RAD = _declare("NAV_MC_ALT_RAD", 0.8, 0.05, 200.0, "m",
                          "Vertical acceptance radius; a corner climbing or descending more is flown as a stop")
MIS_DIST_MAX = _declare("MIS_DIST_MAX", 5000.0, 10.0, 100_000.0, "m",
                        "Farthest horizontal distance of a mission item or target from home")
QP_ALT_MAX = _declare("QP_ALT_MAX", 500.0, 1.0, 10_000.0, "m",
                      "Highest altitude above home of a mission item or target")
RTL_RETURN_ALT = _declare("RTL_RETURN_ALT", 10.0, 0.0, 500.0, "m",
                          "Lowest altitude above home for the return leg of RTL")
# -- geofence and rally points (issue 20): PX4's navigator geofence (GF_*) and RTL destination ---
# `autopilot.vehicle.geofence`, `autopilot.vehicle.rally_points`; MAVLINK.md "Geofence and rally".
GF_ACTION = _declare("GF_ACTION", 2, 0, 5, "",
                     "Geofence breach action: 0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land (PX4's)", INT32)
GF_MAX_HOR_DIST = _declare("GF_MAX_HOR_DIST", 0.0, 0.0, 10_000.0, "m",
                           "Geofence: largest horizontal distance from home (0: no limit)")
GF_MAX_VER_DIST = _declare("GF_MAX_VER_DIST", 0.0, 0.0, 10_000.0, "m",
                           "Geofence: largest height above home (0: no limit)")
GF_PREDICT = _declare("GF_PREDICT", 0, 0, 1, "",
                      "Geofence breach on 0 the position, 1 the point a brake now would stop at (PX4's pre-emptive "
                      "trigger; hold stops inside)", INT32)
RTL_TYPE = _declare("RTL_TYPE", 0, 0, 6, "",
                    "Return destination: 0, 3, 6 the closest of home and the rally points; 1, 5 the closest rally "
                    "point (home if none); 2, 4 (mission paths) not offered", INT32, values=(0, 1, 3, 5, 6))
RTL_LAND_DELAY = _fixed("RTL_LAND_DELAY", 0.0, "s", "lands on arrival at the destination (no loiter first)", REAL32)
# -- end geofence and rally points
# -- the contingency geofence and the fence position source (issue 20: contfence) ----------------
# `autopilot.vehicle.geofence`; MAVLINK.md "Geofence and rally points", *Contingency geofence*.
GF_CONT_H_MARGIN = _declare("GF_CONT_H_MARGIN", 0.0, 0.0, 10_000.0, "m",
                            "Contingency geofence: horizontal margin inside the fence and GF_MAX_HOR_DIST; "
                            "coming within it acts by GF_CONT_ACTION, arming and targets there are refused "
                            "(0: off)")
GF_CONT_ACTION = _declare("GF_CONT_ACTION", 2, 0, 5, "",
                          "Contingency geofence action: 0 none, 1 warning, 2 hold, 3 return, 5 land (PX4's)",
                          INT32, values=(0, 1, 2, 3, 5))
GF_SOURCE = _declare("GF_SOURCE", 0, 0, 1, "",
                     "Geofence breach check on 0 the position estimate, 1 the raw GNSS position (the estimate "
                     "while GNSS has no current fix)", INT32)
# -- end the contingency geofence
# -- the return around the geofence (issue 20): PX4's RTL planner (`autopilot.vehicle.fence_avoidance`)
GF_AVOID_NODES = _declare("GF_AVOID_NODES", 100, 0, 200, "",
                          "Most fence vertices the return's geofence avoidance plans over (0: the return flies "
                          "direct, PX4's)", INT32)
QP_GF_AVOID_MRG = _declare("QP_GF_AVOID_MRG", 10.0, 0.0, 200.0, "m",
                           "How far the return's path keeps from the fence (PX4's planner default)")
# -- end the return around the geofence
COM_DISARM_LAND = _declare("COM_DISARM_LAND", 2.0, 0.0, 20.0, "s",
                           "Disarm this long after landing (0: never automatically)")
COM_DISARM_PRFLT = _declare("COM_DISARM_PRFLT", 10.0, 0.0, 60.0, "s",
                            "Disarm when armed on the ground this long without taking off (0: never)")
# -- Land detector and manual / attitude take-off (PX4's, issue 20: px4modes) -----------------
LNDMC_TRIG_TIME = _declare("LNDMC_TRIG_TIME", 1.0, 0.1, 10.0, "s",
                           "Land detector: ground contact, maybe landed and landed each follow the one before "
                           "after a third of this")
LNDMC_Z_VEL_MAX = _declare("LNDMC_Z_VEL_MAX", 0.25, 0.1, 2.0, "m/s",
                           "Land detector: largest vertical speed on the ground (2.5 times while maybe landed)")
LNDMC_XY_VEL_MAX = _declare("LNDMC_XY_VEL_MAX", 1.5, 0.1, 5.0, "m/s",
                            "Land detector: largest horizontal speed on the ground")
MPC_THR_HOVER = _declare("MPC_THR_HOVER", 0.5, 0.1, 0.8, "norm",
                         "Normalised thrust that carries the vehicle: SET_ATTITUDE_TARGET's thrust times m g / this")
# -- failsafe action delay (issue 20: PX4's COM_FAIL_ACT_T; `autopilot.vehicle.failsafe_delay`) ----
COM_FAIL_ACT_T = _declare("COM_FAIL_ACT_T", 5.0, 0.0, 25.0, "s",
                          "Hold this long before a failsafe's return or landing, so a user can take over (0.1 or "
                          "less: at once; PX4's default)")
# -- end failsafe action delay
COM_DL_LOSS_T = _declare("COM_DL_LOSS_T", 10.0, 5.0, 300.0, "s",
                         "GCS heartbeat loss timeout (both simulation and wall-clock time; PX4's range)")
NAV_DLL_ACT = _declare("NAV_DLL_ACT", 0, 0, 3, "",
                       "Action on GCS link loss in flight: 0 none (PX4's default), 1 hold, 2 return, 3 land", INT32)
COM_OF_LOSS_T = _declare("COM_OF_LOSS_T", 1.0, 0.1, 60.0, "s", "Offboard set-point stream loss timeout (both clocks)")
COM_OBL_ACT = _declare("COM_OBL_ACT", 1, 0, 2, "", "Action on offboard loss: 0 land, 1 hold, 2 return", INT32)
QP_SENS_LOSS_T = _declare("QP_SENS_LOSS_T", 0.1, 0.005, 10.0, "s",
                          "Sensor-sample loss timeout (simulation time); then land")
SYS_FAILURE_EN = _declare("SYS_FAILURE_EN", 1, 0, 1, "",
                          "Accept MAV_CMD_INJECT_FAILURE and the quadpilot fault command (PX4 SITL's default 1, "
                          "set by its rcS; 0, the firmware's default: DENIED, and MAVSDK reports DISABLED)", INT32)
# -- failsafes on estimate loss (issue 21): PX4's commander and EKF2 names and meanings --------
COM_POS_FS_DELAY = _declare("COM_POS_FS_DELAY", 1.0, 1.0, 100.0, "s",
                            "Position (or height) estimate invalid this long: position-loss failsafe (PX4's "
                            "activation delay)")
COM_POSCTL_NAVL = _declare("COM_POSCTL_NAVL", 0, 0, 1, "",
                           "Position lost in POSCTL: 0 altitude mode (if height valid), 1 land (descend without "
                           "position); auto modes always land or descend", INT32)
# EKF2_NOAID_TOUT and EKF2_HGT_REF: in the navigation estimator's block below.
# -- PX4 parameters that PX4's MAVSDK tests and QGroundControl read or set (issue 20) ---------
# Each one acts as in PX4, or is fixed at the one value that says what quadpilot does: a set to
# any other value is refused with the current PARAM_VALUE and a STATUSTEXT naming the reason
# (never accepted and ignored). An unknown name gets PARAM_ERROR (DOES_NOT_EXIST).
COM_RCL_EXCEPT = _declare("COM_RCL_EXCEPT", 0, 0, 7, "",
                          "Modes where manual-control loss is ignored, bitmask: 1 mission, 2 hold, 4 offboard "
                          "(POSCTL/ALTCTL always act; RTL, land and take-off never do)", INT32)
COM_RC_IN_MODE = _fixed("COM_RC_IN_MODE", 1, "", "MAVLink MANUAL_CONTROL only (no RC receiver)")
SENS_BAR_AUTOCAL = _fixed("SENS_BAR_AUTOCAL", 0, "", "no baro offset to calibrate against GNSS")
MC_AIRMODE = _fixed("MC_AIRMODE", 0, "", "the allocation eq. (4) has no airmode")
CA_FAILURE_MODE = _fixed("CA_FAILURE_MODE", 0, "", "eq. (4) is not re-allocated on a motor failure (the observer "
                         "estimates the fault)")
FD_ACT_EN = _fixed("FD_ACT_EN", 0, "", "no ESC telemetry to detect a motor failure (QP_SAT_TTRI reports a fault "
                   "beyond rotor authority)")
# MPC_XY_P, MPC_Z_P: the outer gains (act; their block above).
RTL_APPR_FORCE = _fixed("RTL_APPR_FORCE", 0, "", "no rally-point approaches")
MIS_TKO_LAND_REQ = _fixed("MIS_TKO_LAND_REQ", 0, "", "no mission take-off / landing requirement")

FD_FAIL_R = _declare("FD_FAIL_R", 60.0, 60.0, 180.0, "deg", "Failure detector: roll beyond this is an attitude failure")
FD_FAIL_P = _declare("FD_FAIL_P", 60.0, 60.0, 180.0, "deg",
                     "Failure detector: pitch beyond this is an attitude failure")
FD_FAIL_R_TTRI = _declare("FD_FAIL_R_TTRI", 0.3, 0.02, 5.0, "s",
                          "Failure detector: roll beyond FD_FAIL_R this long triggers")
FD_FAIL_P_TTRI = _declare("FD_FAIL_P_TTRI", 0.3, 0.02, 5.0, "s",
                          "Failure detector: pitch beyond FD_FAIL_P this long triggers")
QP_FD_ACT = _declare("QP_FD_ACT", 1, 0, 1, "",
                     "Action on an attitude failure: 0 report only, 1 flight termination (motors off)", INT32)
QP_SAT_TTRI = _declare("QP_SAT_TTRI", 0.05, 0.02, 10.0, "s",
                       "Rotors short of the commanded wrench this long, the fault estimate taking over half their "
                       "reserve: 'fault beyond rotor authority' (STATUSTEXT, health); without: plain saturation")
MPC_TILTMAX_AIR = _declare("MPC_TILTMAX_AIR", 45.0, 20.0, 89.0, "deg",
                           "Largest tilt set-point in flight (PX4's default; 10 m/s of wind needs ~22 deg steady "
                           "with the default drag, its gusts and turbulence more)")
# -- take-off tilt limit (issue 21, wind: PX4's mc_pos_control) --------------------------------
MPC_TILTMAX_LND = _declare("MPC_TILTMAX_LND", 12.0, 10.0, 89.0, "deg",
                           "Largest tilt set-point in the take-off ramp (PX4's default), at most MPC_TILTMAX_AIR")
MPC_TKO_RAMP_T = _declare("MPC_TKO_RAMP_T", 3.0, 0.0, 10.0, "s",
                          "Take-off ramp: MPC_TILTMAX_LND this long after leaving the ground, then the limit rises "
                          "at 0.2 rad/s to MPC_TILTMAX_AIR (PX4: also the climb-rate ramp)")
# -- end take-off tilt limit
QP_THR_MAX = _declare("QP_THR_MAX", 3.0, 1.1, 5.0, "norm",
                      "Largest thrust command, times the hover thrust m g (rotor limits give 2.4; the paper's -6 N "
                      "needs 2.2)")
QP_ATT_SP_RATE = _declare("QP_ATT_SP_RATE", 20.0, 0.2, 100.0, "rad/s",
                          "Largest rate of change of the roll/pitch set-points (normal flight: below 1 rad/s)")
MPC_YAWRAUTO_MAX = _declare("MPC_YAWRAUTO_MAX", 45.0, 5.0, 180.0, "deg/s",
                            "Largest yaw rate of the heading reference in auto modes and offboard (LMI polytope: 2160 "
                            "deg/s)")
MPC_YAWRAUTO_ACC = _declare("MPC_YAWRAUTO_ACC", 20.0, 5.0, 360.0, "deg/s^2",
                            "Largest yaw acceleration of the heading reference")
MPC_YAW_MODE = _declare("MPC_YAW_MODE", 0, 0, 1, "",
                        "Heading along legs without an item yaw: 0 towards the waypoint (PX4's default), 1 keep the "
                        "heading "
                        "(quadpilot's; PX4's 1-4 are not offered)", INT32)
MPC_MAN_Y_MAX = _declare("MPC_MAN_Y_MAX", 90.0, 5.0, 180.0, "deg/s",
                         "Yaw rate at full yaw stick (MANUAL_CONTROL r) in POSCTL/ALTCTL")
QP_MAN_Y_ACC = _declare("QP_MAN_Y_ACC", 90.0, 5.0, 360.0, "deg/s^2",
                        "Largest yaw acceleration of the heading reference on the sticks")
MPC_VEL_MANUAL = _declare("MPC_VEL_MANUAL", 5.0, 0.5, 12.0, "m/s",
                          "Horizontal speed at full stick (MANUAL_CONTROL x/y) in POSCTL/ALTCTL (PX4: 10)")
MPC_HOLD_DZ = _declare("MPC_HOLD_DZ", 0.1, 0.0, 1.0, "norm", "Stick dead zone (fraction of full deflection)")
COM_RC_LOSS_T = _declare("COM_RC_LOSS_T", 0.5, 0.0, 35.0, "s",
                         "Manual-control (MANUAL_CONTROL) loss timeout (both clocks)")
NAV_RCL_ACT = _declare("NAV_RCL_ACT", 1, 0, 3, "",
                       "Action on manual-control loss in POSCTL/ALTCTL: 0 none, 1 hold, 2 return, 3 land", INT32)
# -- stick override (issue 20: PX4's COM_RC_OVERRIDE; `autopilot.vehicle.stick_override`) ------
COM_RC_OVERRIDE = _declare("COM_RC_OVERRIDE", 1, 0, 3, "",
                           "Sticks moved in the air take over (POSCTL, ALTCTL without a position), bitmask: 1 in "
                           "auto modes (and their failsafe actions), 2 in offboard (PX4's default 1)", INT32)
COM_RC_STICK_OV = _declare("COM_RC_STICK_OV", 30.0, 5.0, 80.0, "%",
                           "Stick override threshold: a stick's rate of change (0.1 s low-pass, PX4's MovingDiff) "
                           "beyond this fraction of full travel per second")
# -- end stick override
# -- STABILIZED and the manual takeover (issue 20: actuator; PX4's mc_manual_attitude and commander) --
# `autopilot.vehicle.stabilized` (its `takeover_refused`); MAVLINK.md "Flight modes".
MPC_MAN_TILT_MAX = _declare("MPC_MAN_TILT_MAX", 35.0, 0.0, 90.0, "deg",
                            "STABILIZED: tilt at full roll / pitch stick (within MPC_TILTMAX_AIR; PX4's default)")
MPC_MANTHR_MIN = _declare("MPC_MANTHR_MIN", 0.08, 0.0, 1.0, "norm",
                          "STABILIZED: normalised thrust at zero throttle in the air (centred throttle: MPC_THR_HOVER, "
                          "full: 1)")
COM_MAN_THR_MIN = _declare("COM_MAN_THR_MIN", -1.0, -1.0, 1.0, "norm",
                           "In the air, a switch from a mode with thrust control to STABILIZED is refused while "
                           "the throttle stick (-1..1) is below this or manual control is lost (-1: off)")
# -- end STABILIZED and the manual takeover
# -- follow-target (issue 20): PX4's AUTO.FOLLOW_TARGET (FlightTaskAutoFollowTarget, TargetEstimator);
# `autopilot.vehicle.follow_target`, MAVLINK.md "Follow target". MAVSDK's FollowMe plugin reads them
# all when it starts and sets each that differs in set_config.
FLW_TGT_HT = _declare("FLW_TGT_HT", 8.0, 8.0, 100.0, "m",
                      "Follow target: height above home (FLW_TGT_ALT_M 0), the ground (1) or the target (2)")
FLW_TGT_DST = _declare("FLW_TGT_DST", 8.0, 1.0, 100.0, "m", "Follow target: horizontal distance to the target")
FLW_TGT_FA = _declare("FLW_TGT_FA", 180.0, -180.0, 180.0, "deg",
                      "Follow target: angle from the target's course, clockwise (0 in front, 90 right, 180 behind)")
FLW_TGT_ALT_M = _declare("FLW_TGT_ALT_M", 0, 0, 2, "",
                         "Follow target altitude: 0 constant above home, 1 above the ground (flat here), 2 track the "
                         "target's altitude", INT32)
FLW_TGT_MAX_VEL = _declare("FLW_TGT_MAX_VEL", 5.0, 0.0, 20.0, "m/s",
                           "Follow target: largest tangential speed of the orbit around the target when the angle "
                           "changes")
FLW_TGT_RS = _declare("FLW_TGT_RS", 0.1, 0.0, 1.0, "norm",
                      "Follow target estimator responsiveness: lower follows position changes faster but filters "
                      "less noise (used within [0.1, 1], as PX4)")
# -- end follow-target
# -- navigation estimator (issue 21: autopilot.estimation, PX4 EKF2's names, defaults and units) --
# What the outer loops fly on and the EKF's noises, gates and timeouts; read when the vehicle
# starts and again at every boundary (a PARAM_SET acts from the next IMU window).
QP_NAV_SRC = _declare("QP_NAV_SRC", 1, 0, 1, "",
                      "Position and velocity the outer loops fly on: 0 the plant's exact ones (the paper's "
                      "measurement), 1 the EKF on the raw sensors (needs a plant with sensors; else 0)", INT32)
QP_ATT_SRC = _declare("QP_ATT_SRC", 1, 0, 1, "",
                      "Angles the inner loop flies on: 0 the plant's measured ones (the paper's, 0.34 deg noise), 1 "
                      "a complementary filter of the 1 kHz gyro and them (needs a plant with sensors; else 0, said "
                      "when arming)", INT32)
QP_ATT_TAU = _declare("QP_ATT_TAU", 0.5, 0.01, 5.0, "s",
                      "Crossover time constant of the QP_ATT_SRC 1 filter: the measured angles below 1 / tau, the "
                      "gyro above")
EKF2_HGT_REF = _declare("EKF2_HGT_REF", 0, 0, 1, "",
                        "Height reference: 0 baro (GNSS height fused beside it), 1 GNSS (baro not fused); without "
                        "the EKF, the other source is the fallback when the reference fails", INT32)
EKF2_GYR_NOISE = _declare("EKF2_GYR_NOISE", 1.5e-2, 1e-4, 1.0, "rad/s", "Rate gyro noise for covariance prediction")
EKF2_ACC_NOISE = _declare("EKF2_ACC_NOISE", 3.5e-1, 1e-2, 1.0, "m/s^2",
                          "Accelerometer noise for covariance prediction")
EKF2_GYR_B_NOISE = _declare("EKF2_GYR_B_NOISE", 1e-3, 0.0, 0.01, "rad/s^2", "Process noise of the gyro bias")
EKF2_ACC_B_NOISE = _declare("EKF2_ACC_B_NOISE", 3e-3, 0.0, 0.01, "m/s^3", "Process noise of the accelerometer bias")
EKF2_GPS_P_NOISE = _declare("EKF2_GPS_P_NOISE", 0.5, 0.01, 10.0, "m",
                            "GNSS horizontal position noise (vertical: 1.5 times)")
EKF2_GPS_V_NOISE = _declare("EKF2_GPS_V_NOISE", 0.3, 0.01, 5.0, "m/s", "GNSS velocity noise")
EKF2_BARO_NOISE = _declare("EKF2_BARO_NOISE", 3.5, 0.01, 15.0, "m", "Barometric height noise")
EKF2_HEAD_NOISE = _declare("EKF2_HEAD_NOISE", 0.3, 0.01, 1.0, "rad", "Magnetic heading noise")
EKF2_GPS_P_GATE = _declare("EKF2_GPS_P_GATE", 5.0, 1.0, 10.0, "SD",
                           "Gate of the GNSS position innovation check (standard deviations)")
EKF2_GPS_V_GATE = _declare("EKF2_GPS_V_GATE", 5.0, 1.0, 10.0, "SD", "Gate of the GNSS velocity innovation check")
EKF2_BARO_GATE = _declare("EKF2_BARO_GATE", 5.0, 1.0, 10.0, "SD", "Gate of the baro height innovation check")
EKF2_HDG_GATE = _declare("EKF2_HDG_GATE", 2.6, 1.0, 10.0, "SD", "Gate of the magnetic heading innovation check")
EKF2_NOAID_TOUT = _declare("EKF2_NOAID_TOUT", 5.0, 0.5, 10.0, "s",
                           "Dead reckoning this long without a fused position (height, heading) and it is invalid; "
                           "the next measurement resets it")
EKF2_REQ_EPH = _declare("EKF2_REQ_EPH", 3.0, 2.0, 100.0, "m", "Largest GNSS eph the EKF fuses")
EKF2_REQ_NSATS = _declare("EKF2_REQ_NSATS", 6, 4, 12, "", "Fewest GNSS satellites the EKF fuses", INT32)
# -- GNSS_REQ_TIME (issue 21): PX4's required GNSS health time (EKF2_REQ_GPS_H before PX4 moved its GNSS
# checks to the sensors module). Here it gates home from the receiver on a vehicle that booted without
# a fix (`autopilot.vehicle.home_position`); the navigation EKF fuses a passing fix at once.
GNSS_REQ_TIME = _declare("GNSS_REQ_TIME", 10.0, 0.1, 100.0, "s",
                         "How long the GNSS passes its checks before home is set from it")
# -- EKF2_SENS_EN (issue 21: home yaw with local position invalid): PX4's bitmask of the sources
# EKF2 may fuse. Bit 0 (GNSS0) acts: cleared, the EKF fuses no GNSS (`autopilot.vehicle.navigation`),
# so local position goes invalid EKF2_NOAID_TOUT after the last fix fused, as PX4's. The other
# bits stay as they are (a change is refused: `_sens_en_other_bits`): this vehicle has one GNSS
# and switches no other source off. Default: every source of PX4's EstimatorFusionControl (13 bits).
_SENS_EN_GNSS0 = 1
"""EKF2_SENS_EN's bit of the (first) GNSS receiver (`autopilot.vehicle.navigation.SENS_EN_GNSS0`)."""
EKF2_SENS_EN = _declare("EKF2_SENS_EN", 8191, 0, 8191, "",
                        "Sources the EKF may fuse (bitmask): bit 0 GNSS0 (cleared: no GNSS fused, local position "
                        "invalid after EKF2_NOAID_TOUT); the other bits are kept as they are", INT32)
# -- end EKF2_SENS_EN
# -- end navigation estimator
# -- actuator outputs (issue 20: actuator; PX4's PWM_MAIN_* of its output driver) -------------------
# `autopilot.vehicle.actuator_outputs`. Outputs 1-4 are the four rotors of eq. (4), fixed; outputs
# 5-8 may carry "Offboard Actuator Set 1-6" (301-306), driven by MAV_CMD_DO_SET_ACTUATOR and only
# reported (the plant has no servo). A function is reassigned only while disarmed, as PX4's mixer.
_ACTUATOR_SET = (0, 301, 302, 303, 304, 305, 306)
_FUNC = "Output {n} function: 0 disabled, 301-306 Offboard Actuator Set 1-6 (set while disarmed)"
_MOTOR = "motor {n} of eq. (4) drives output {n} (the plant's rotor {n})"
PWM_MAIN_FUNC1 = _fixed("PWM_MAIN_FUNC1", 101, "", _MOTOR.format(n=1))
PWM_MAIN_FUNC2 = _fixed("PWM_MAIN_FUNC2", 102, "", _MOTOR.format(n=2))
PWM_MAIN_FUNC3 = _fixed("PWM_MAIN_FUNC3", 103, "", _MOTOR.format(n=3))
PWM_MAIN_FUNC4 = _fixed("PWM_MAIN_FUNC4", 104, "", _MOTOR.format(n=4))
PWM_MAIN_FUNC5 = _declare("PWM_MAIN_FUNC5", 0, 0, 306, "", _FUNC.format(n=5), INT32, values=_ACTUATOR_SET)
PWM_MAIN_FUNC6 = _declare("PWM_MAIN_FUNC6", 0, 0, 306, "", _FUNC.format(n=6), INT32, values=_ACTUATOR_SET)
PWM_MAIN_FUNC7 = _declare("PWM_MAIN_FUNC7", 0, 0, 306, "", _FUNC.format(n=7), INT32, values=_ACTUATOR_SET)
PWM_MAIN_FUNC8 = _declare("PWM_MAIN_FUNC8", 0, 0, 306, "", _FUNC.format(n=8), INT32, values=_ACTUATOR_SET)
PWM_MAIN_DIS5 = _declare("PWM_MAIN_DIS5", 900, 0, 2200, "us", "Output 5 disarmed (and never set) value", INT32)
PWM_MAIN_DIS6 = _declare("PWM_MAIN_DIS6", 900, 0, 2200, "us", "Output 6 disarmed (and never set) value", INT32)
PWM_MAIN_DIS7 = _declare("PWM_MAIN_DIS7", 900, 0, 2200, "us", "Output 7 disarmed (and never set) value", INT32)
PWM_MAIN_DIS8 = _declare("PWM_MAIN_DIS8", 900, 0, 2200, "us", "Output 8 disarmed (and never set) value", INT32)
PWM_MAIN_MIN5 = _declare("PWM_MAIN_MIN5", 1000, 800, 1400, "us", "Output 5 value at actuator -1", INT32)
PWM_MAIN_MIN6 = _declare("PWM_MAIN_MIN6", 1000, 800, 1400, "us", "Output 6 value at actuator -1", INT32)
PWM_MAIN_MIN7 = _declare("PWM_MAIN_MIN7", 1000, 800, 1400, "us", "Output 7 value at actuator -1", INT32)
PWM_MAIN_MIN8 = _declare("PWM_MAIN_MIN8", 1000, 800, 1400, "us", "Output 8 value at actuator -1", INT32)
PWM_MAIN_MAX5 = _declare("PWM_MAIN_MAX5", 2000, 1600, 2200, "us", "Output 5 value at actuator +1", INT32)
PWM_MAIN_MAX6 = _declare("PWM_MAIN_MAX6", 2000, 1600, 2200, "us", "Output 6 value at actuator +1", INT32)
PWM_MAIN_MAX7 = _declare("PWM_MAIN_MAX7", 2000, 1600, 2200, "us", "Output 7 value at actuator +1", INT32)
PWM_MAIN_MAX8 = _declare("PWM_MAIN_MAX8", 2000, 1600, 2200, "us", "Output 8 value at actuator +1", INT32)
# -- end actuator outputs
# -- home (the local origin): in double precision (`exact`), as PX4 keeps home ----------------
QP_HOME_LAT = _declare("QP_HOME_LAT", 47.397742, -90.0, 90.0, "deg", "Latitude of the local origin (home at boot)",
                       exact=True)
QP_HOME_LON = _declare("QP_HOME_LON", 8.545594, -180.0, 180.0, "deg", "Longitude of the local origin (home at boot)",
                       exact=True)
QP_HOME_ALT = _declare("QP_HOME_ALT", 488.0, -500.0, 9000.0, "m",
                       "Altitude (AMSL) of the local origin, the ground level", exact=True)
QP_SIM_SPEED = _declare("QP_SIM_SPEED", 1.0, 0.05, 100.0, "",
                        "Simulation speed factor (1 real time), read by the SITL shell at start")
# -- simulated world: wind (issue 21; ArduPilot SITL's names). The plant's world is fixed when it
# starts (`sitl up --wind-speed ...`, `--param SIM_WIND_SPD=...`, a scenario's `environment:`):
# these say what it is (the handshake's `quadwire.plant_config.PlantConfig`) and are read-only in
# flight; a PARAM_SET is refused with a STATUSTEXT naming where to set it (`ParameterRegistry.lock`).
SIM_WIND_SPD = _declare("SIM_WIND_SPD", 0.0, 0.0, 50.0, "m/s", "Simulated mean wind speed (set at plant start)")
SIM_WIND_DIR = _declare("SIM_WIND_DIR", 0.0, 0.0, 360.0, "deg",
                        "Simulated wind direction it comes FROM, clockwise from North (set at plant start)")
SIM_WIND_DIR_Z = _declare("SIM_WIND_DIR_Z", 0.0, -90.0, 90.0, "deg",
                          "Simulated wind vertical angle, 90 pure updraft (set at plant start)")
SIM_WIND_TURB = _declare("SIM_WIND_TURB", 0.0, 0.0, 50.0, "m/s",
                         "Simulated Dryden turbulence: wind speed at 6 m (W20) setting its intensity, 0 none "
                         "(set at plant start)")
# -- simulated GNSS (issue 21: PX4 SIH's SIM_GPS_USED): satellites the plant's receiver uses, at its
# start (`sitl up --gps-used N`, `--param SIM_GPS_USED=N`) and at runtime: a PARAM_SET goes to the
# plant as a SENSOR_FAULT (`quadwire.wire.SensorFaultCommand.gnss_satellites`); refused without
# a plant that has sensors.
SIM_GPS_USED = _declare("SIM_GPS_USED", 10, 0, 50, "",
                        "Simulated GNSS satellites used (PX4 SIH): 0-3 no fix, 4 or more a 3D fix (the EKF wants "
                        "EKF2_REQ_NSATS); acts at once", INT32)
# -- end simulated GNSS
# -- end simulated world

QP_LOG_FULL = _declare("QP_LOG_FULL", 0, 0, 1, "",
                       "Flight log (.ulg) profile: 0 PX4's logger intervals (vehicle_local_position 100 ms, ...), "
                       "quadpilot_* at 50 Hz in float32; 1 every topic at every step (1 kHz), quadpilot_* in double",
                       INT32)

PARAMETERS: tuple[ParamSpec, ...] = tuple(_DECLARED)
"""Every parameter of the vehicle, in the order PARAM_REQUEST_LIST streams them (the order of
the declarations above)."""

RETIRED = {
    "QP_POS_P": "retired: the position P gain is per axis now, MPC_XY_P (horizontal) and MPC_Z_P "
                "(vertical); set those",
}
"""Names quadpilot had and has no more, with what replaces them: a file or a PARAM_SET that
names one is refused (unknown) with this, not silently dropped nor mapped."""

_OUTER_GAINS = frozenset((QP_VEL_P, MPC_XY_P, MPC_Z_P, QP_POS_I))


def outer_gains_fly(value_of: Callable[[str], float]) -> bool:
    """Whether QP_VEL_P, MPC_XY_P, MPC_Z_P and QP_POS_I are the outer gains flown: always, but
    under QP_TUNING 0 with QP_GAINS 0 (the paper's published set of the controller)."""
    return int(value_of(QP_TUNING)) != 0 or int(value_of(QP_GAINS)) == 1


def _sens_en_other_bits(value_of: Callable[[str], float]) -> str:
    """EKF2_SENS_EN: only bit 0 (GNSS0) may change; the reason to refuse another bit's change."""
    changed = (int(value_of(EKF2_SENS_EN)) ^ int(EKF2_SENS_EN.default)) & ~_SENS_EN_GNSS0
    if changed:
        return (f"only bit 0 (GNSS0) acts here; bits {changed:#x} would change, and this vehicle has one "
                f"GNSS and switches no other source off (keep them as {int(EKF2_SENS_EN.default)} has them)")
    return ""


def _gains_not_flown(value_of: Callable[[str], float]) -> str:
    """Every registry's rule: a gain that would not fly is refused, never accepted and ignored
    (and `_gains_left_unflown`: a switch that would leave a set gain unflown is refused). A set
    back to the defaults claims nothing and passes (a file of a vehicle on the paper's gains)."""
    if outer_gains_fly(value_of) or all(value_of(g) == float(g.spec.default) for g in _OUTER_GAINS):
        return ""
    return "QP_TUNING 0 flies the paper's outer gains with QP_GAINS 0 (set QP_GAINS 1 to fly these)"


def _gains_left_unflown(value_of: Callable[[str], float]) -> str:
    """Every registry's rule for QP_TUNING and QP_GAINS: a switch to the paper's outer gains
    (QP_TUNING 0 with QP_GAINS 0) is refused while a gain parameter holds a value of its own
    (not its default): that value would stay set and no longer fly."""
    if outer_gains_fly(value_of):
        return ""
    own = [f"{g} {value_of(g):.5g}" for g in sorted(_OUTER_GAINS) if value_of(g) != float(g.spec.default)]
    if not own:
        return ""
    return (f"the paper's outer gains would leave {', '.join(own)} unflown (set QP_GAINS 1 to fly "
            f"{'it' if len(own) == 1 else 'them'}, or set {'it' if len(own) == 1 else 'them'} to the default)")


class ParameterRegistry:
    """Parameter values with range checks.

    Parameters
    ----------
    specs : iterable of ParamSpec
        Declarations (default :data:`PARAMETERS`); names must be unique.
    overrides : dict, optional
        Initial values replacing defaults (range-checked).
    """

    def __init__(self, specs: Iterable[ParamSpec] = PARAMETERS, overrides: dict | None = None):
        self._specs = tuple(specs)
        self._index = {}
        for i, s in enumerate(self._specs):
            if s.name in self._index:
                raise ValueError(f"duplicate parameter {s.name}")
            self._index[s.name] = i
        self._values = [self._coerce(s, s.default) for s in self._specs]
        self._value_of = {s.name: v for s, v in zip(self._specs, self._values)}
        """name -> value, `_values` by name: the vehicle reads ~40 parameters a boundary, and one
        dict lookup is half of the index-then-list path (`_assign` keeps both)."""
        self._listeners: list[Callable[[str, float], None]] = []
        self._locked: dict[str, str] = {}
        self._rules: list[tuple[frozenset, Callable[[Callable[[str], float]], str]]] = []
        if _OUTER_GAINS | {QP_TUNING, QP_GAINS} <= self._index.keys():
            self.add_rule(_OUTER_GAINS, _gains_not_flown)
            self.add_rule((QP_TUNING, QP_GAINS), _gains_left_unflown)
        if EKF2_SENS_EN in self._index:
            self.add_rule((EKF2_SENS_EN,), _sens_en_other_bits)
        overrides = overrides or {}
        for name, value in overrides.items():   # judged together, in any order
            result = self.check(name, value, pending=overrides)
            if not result.ok:
                raise ValueError(f"{name}: {result.message}")
            self._assign(name, result.value)

    # -- lookup -------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._specs)

    def __contains__(self, name: str) -> bool:
        return name in self._index

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self._specs)

    def spec(self, name: str) -> ParamSpec:
        return self._specs[self._index[name]]

    def index_of(self, name: str) -> int:
        """Position of `name` in the list (PARAM_VALUE.param_index); KeyError if unknown."""
        return self._index[name]

    def by_index(self, index: int) -> ParamSpec:
        return self._specs[index]

    def get(self, name: str) -> float:
        """Current value (a float; an integer value for INT32). KeyError if unknown."""
        return self._value_of[name]

    def __getitem__(self, name: str) -> float:
        return self._value_of[name]

    def get_int(self, name: str) -> int:
        return int(self._value_of[name])

    # -- change -------------------------------------------------------------------------------
    def on_change(self, listener: Callable[[str, float], None]) -> None:
        """Call ``listener(name, value)`` after every accepted change."""
        self._listeners.append(listener)

    @staticmethod
    def _coerce(spec: ParamSpec, value: float) -> float:
        if spec.type == INT32:
            return float(int(value))
        return float(value) if spec.exact else float32(float(value))

    def add_rule(self, names: Iterable[str], rule: Callable[[Callable[[str], float]], str]) -> None:
        """Ask ``rule(value_of)`` before a change of any of `names` is accepted: ``value_of(name)``
        is the value each parameter would have after it (with the other changes of the same
        upload or file); a non-empty answer refuses the change (REFUSED) with that reason. For
        rules across parameters (the cascade check of the outer gains)."""
        self._rules.append((frozenset(names), rule))

    def lock(self, name: str, reason: str | Callable[[], str]) -> None:
        """Make `name` read-only: `set` refuses it (READ_ONLY, `reason` in the message) unless
        forced. A callable `reason` locks it while it returns a reason (an empty one: settable),
        for a parameter that may change only in some states (an output function, disarmed); a
        set to the value it has is then no change and accepted (a parameter upload of the pack)."""
        self._locked[name] = reason

    def set(self, name: str, value: float, force: bool = False) -> SetResult:
        """Set a parameter, refusing unknown names, non-finite and out-of-range values, and
        (unless `force`: the host's own write) a locked one.

        Returns
        -------
        SetResult
            ``ok`` with the stored value (REAL32 rounded to float32), or the refusal with the
            unchanged value.
        """
        result = self.check(name, value, force)
        if result.ok:
            self._assign(name, result.value)
        return result

    def set_many(self, changes: dict[str, float]) -> list[SetResult]:
        """Set several parameters as one change (a parameter upload): each is checked with the
        others' new values (`add_rule`), and nothing is set if one is refused. Returns the
        refusals (empty: all set)."""
        results = {name: self.check(name, value, pending=changes) for name, value in changes.items()}
        refused = [r for r in results.values() if not r.ok]
        if not refused:
            for name, result in results.items():
                self._assign(name, result.value)
        return refused

    def _assign(self, name: str, value: float) -> None:
        i = self._index[name]
        changed = value != self._values[i]
        self._values[i] = value
        self._value_of[name] = value
        if changed:  # as PX4's param_set: a set to the value it has is no change (no log entry)
            for listener in self._listeners:
                listener(name, value)

    def check(self, name: str, value: float, force: bool = False, pending: dict | None = None) -> SetResult:
        """What `set` would answer, with nothing changed: ``ok`` with the value it would store,
        or the refusal (a parameter upload checks every entry before it sets any). `pending`:
        the other parameters' values the rules (`add_rule`) are to see (an upload's or a file's
        other entries); `force` skips the lock and the rules (the host's own write)."""
        if name not in self._index:
            hint = RETIRED.get(name)
            return SetResult(SetStatus.UNKNOWN, None, f"unknown parameter {name}" + (f": {hint}" if hint else ""))
        i = self._index[name]
        spec = self._specs[i]
        lock = self._locked.get(name, "")
        if lock and not callable(lock) and not force:
            return SetResult(SetStatus.READ_ONLY, self._values[i], f"{name} is read-only: {lock}")
        try:
            value = float(value)
        except (TypeError, ValueError):
            return SetResult(SetStatus.NOT_FINITE, self._values[i], f"{name}: not a number")
        if not math.isfinite(value):
            return SetResult(SetStatus.NOT_FINITE, self._values[i], f"{name}: value is not finite")
        if spec.type == INT32 and value != round(value):
            return SetResult(SetStatus.NOT_INTEGER, self._values[i], f"{name}: integer expected, got {value}")
        # Compare after float32 rounding so a client that sends back the value it read (itself
        # rounded) is never refused at a range end.
        coerced = self._coerce(spec, value)
        if spec.exact and float32(coerced) == float32(self._values[i]):
            # The float32 it was read as, written back: the exact value stays.
            return SetResult(SetStatus.OK, self._values[i], f"{name} = {self._values[i]:.9g}")
        reason = lock() if callable(lock) and not force and coerced != self._values[i] else ""
        if reason:   # locked in this state: a change is refused, the value it has is no change
            return SetResult(SetStatus.READ_ONLY, self._values[i], f"{name} is read-only: {reason}")
        lo, hi = self._coerce(spec, spec.min), self._coerce(spec, spec.max)
        if lo == hi and coerced != lo:
            return SetResult(SetStatus.OUT_OF_RANGE, self._values[i],
                             f"{name} {spec.description}")
        if not (lo <= coerced <= hi):
            return SetResult(SetStatus.OUT_OF_RANGE, self._values[i],
                             f"{name}: {value:g} outside [{spec.min:g}, {spec.max:g}] {spec.unit}".rstrip())
        if spec.values is not None and coerced not in spec.values:
            return SetResult(SetStatus.OUT_OF_RANGE, self._values[i],
                             f"{name}: {value:g} not offered ({spec.description})")
        if not force and coerced != self._values[i]:
            reason = self._rule_refusal(name, coerced, pending or {})
            if reason:
                return SetResult(SetStatus.REFUSED, self._values[i], f"{name} {value:g} refused: {reason}")
        return SetResult(SetStatus.OK, coerced, f"{name} = {coerced:g}")

    def _rule_refusal(self, name: str, value: float, pending: dict) -> str:
        """The first rule's reason to refuse `name` = `value` with `pending` also set, or ''."""
        rules = [rule for names, rule in self._rules if name in names]
        if not rules:
            return ""
        overlay = {n: self._coerce(self.spec(n), v) for n, v in pending.items() if n in self._index}
        overlay[name] = value

        def value_of(other: str) -> float:
            return overlay[other] if other in overlay else self.get(other)

        for rule in rules:
            reason = rule(value_of)
            if reason:
                return reason
        return ""

    def reset(self) -> None:
        """All parameters back to their defaults."""
        for s in self._specs:
            self.set(s.name, s.default)

    # -- files --------------------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """Write every parameter as MAVProxy's ``NAME VALUE`` lines (``#`` comments)."""
        lines = ["# quadpilot parameters: NAME VALUE (MAVProxy format)"]
        for s, v in zip(self._specs, self._values):
            text = str(int(v)) if s.type == INT32 else repr(v)
            lines.append(f"{s.name:<16} {text}")
        Path(path).write_text("\n".join(lines) + "\n")

    def load(self, path: str | Path) -> list[SetResult]:
        """Apply a parameter file (MAVProxy ``NAME VALUE`` or QGC tab-separated lines).

        Every line is tried; the results of the refused ones are returned (empty: all set).
        Lines that are neither format raise ValueError before anything is changed.
        """
        entries = []
        try:
            text = Path(path).read_text()
        except (OSError, UnicodeDecodeError) as e:
            raise ValueError(f"{path}: {getattr(e, 'strerror', None) or e}") from None
        for number, raw in enumerate(text.splitlines(), 1):
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            fields = line.replace(",", " ").split()
            if len(fields) == 2:
                name, text = fields
            elif len(fields) == 5:  # QGC: sysid compid name value type
                name, text = fields[2], fields[3]
            else:
                raise ValueError(f"{path}:{number}: expected 'NAME VALUE' or QGC's 5 columns: {raw!r}")
            try:
                entries.append((name, float(text)))
            except ValueError:
                raise ValueError(f"{path}:{number}: {text!r} is not a number") from None
        # Each entry is checked with the file's others (a rule across parameters, the cascade
        # check of the outer gains, sees the whole file's set, not a half-loaded one).
        pending = dict(entries)
        refused = []
        for name, value in pending.items():
            result = self.check(name, value, pending=pending)
            if result.ok:
                self._assign(name, result.value)
            else:
                refused.append(result)
        return refused


def registry_from_args(params_file: str | None, assignments: Iterable[str], warn: Callable[[str], None]):
    """A registry with a parameter file loaded and NAME=VALUE assignments applied.

    A refused or malformed entry of the file, or assignment, raises ValueError (one line: the
    user gave it on the command line, a file the same as ``--param``); `warn` is kept for the
    callers' notices.
    """
    params = ParameterRegistry()
    if params_file:
        refused = params.load(params_file)
        if refused:
            more = f" (and {len(refused) - 1} more)" if len(refused) > 1 else ""
            raise ValueError(f"--params {params_file}: {refused[0].message}{more}")
    for item in assignments:
        name, _, value = item.partition("=")
        try:
            number = float(value)
        except ValueError:
            raise ValueError(f"--param {item}: NAME=VALUE with a number") from None
        r = params.set(name.strip(), number)
        if not r.ok:
            raise ValueError(r.message)
    return params
