"""Scenario test files: YAML validated by pydantic (v2), nothing runs until the whole file is valid.

A file describes one flight (or, with ``sweep``, a product of flights): the vehicle's parameters
and controller, home, seed, plant options, a mission (inline items or a ``.waypoints`` / ``.plan``
file beside it) or an offboard plan, a **timeline** of events (at a simulation time, or when a
condition first holds) and the **checks** the flight must pass. SCENARIOS.md shows a complete file.

Errors: :func:`load_file` raises :class:`ScenarioFileError` with every error of the file at
once, in line order, each naming the line of the file, the field (its path in the file) and
what was expected, e.g.::

    square.yaml:14: timeline[2].do.mode: expected a PX4 mode name (MANUAL, ALTCTL, ...), got 'MISION'
    square.yaml:15: timeline[3].when.event: unknown event 'cut' (known: go)

The fields are checked by pydantic (its messages put in our words, `_field_message`), the
references between them (event names, points, mission items) and what can never happen (an
event after the duration, ``reached:`` without a mission) by `cross_reference_errors` on the
file's own data, so both kinds come in one pass, each at its own line.

Units: metres, seconds, degrees; positions are local NED about home (``north``, ``east``) with
``alt`` in metres above home (up).
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from autopilot import parameters as P
from autopilot.mavlink.dialect import MODE_BY_NAME, Mode, mode_key
from gcs_tools.input_files import InputFileError, check_yaml, read_text
from quadwire.plant_config import HEADING_EAST_DEG, PlantConfig, PlantConfigError, vehicle_config
from quadwire.plant_options import with_sim_parameters

__all__ = ["Scenario", "ScenarioFileError", "load_file", "parse_text", "FAILSAFE_KINDS", "SEVERITIES"]

FAILSAFE_KINDS = ("gcs_lost", "offboard_lost", "sensor_lost", "attitude_failure", "termination", "motor_failure",
                  "estimate_lost")
"""The failsafes a check can expect (recognised from STATUSTEXT / HEARTBEAT, see `checks`)."""

MAX_SCENARIO_BYTES = 1 << 20
"""Largest scenario file read [bytes] (a scenario is a few kB)."""
SEVERITIES = ("EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING", "NOTICE", "INFO", "DEBUG")
"""MAV_SEVERITY names in their numeric order (0 = EMERGENCY)."""

_PARAM_NAME = re.compile(r"^[A-Z][A-Z0-9_]{0,15}$")


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _mode_name(v: str) -> str:
    key = str(v).strip().upper()
    if mode_key(key) not in MODE_BY_NAME:  # the one mode table (autopilot.mavlink.dialect.Mode)
        raise ValueError(f"expected a PX4 mode name ({', '.join(m.display_name for m in Mode)}), got {v!r}")
    return key


# ------------------------------------------------------------------------------------- vehicle
class Home(_Model):
    """Geodetic home (the local origin): QP_HOME_LAT / QP_HOME_LON / QP_HOME_ALT."""
    lat: float = Field(47.397742, ge=-90, le=90)
    lon: float = Field(8.545594, ge=-180, le=180)
    alt: float = Field(488.0, ge=-500, le=9000)


class VehicleSpec(_Model):
    controller: Literal["lmi", "ekf_lqr"] = "lmi"
    params: dict[str, float] = Field(default_factory=dict)
    home: Home = Field(default_factory=Home)

    @field_validator("params")
    @classmethod
    def _names(cls, v):
        for name in v:
            if not _PARAM_NAME.match(name):
                raise ValueError(f"parameter names are upper case, at most 16 characters; got {name!r}")
        return v


class PlantSpec(_Model):
    """The plant's options (`quadwire.plant_config.PlantConfig` fields; the environment is its own section)."""
    rotor_limits: bool = True
    omega_max: float | None = Field(None, gt=0, description="rotor speed limit [rad/s]")
    angle_noise_var: float | None = Field(None, ge=0, le=1e3, description="angle noise variance [rad^2]")
    position_noise_var: float = Field(0.0, ge=0, le=1e3, description="[m^2]")
    velocity_noise_var: float = Field(0.0, ge=0, le=1e3, description="[(m/s)^2]")
    sensors: bool = Field(True, description="the plant's raw sensors (IMU, GNSS, baro, mag: sitl.sensors)")
    heading_deg: float = Field(90.0, ge=0, le=360, description="start heading, clockwise from North [deg] "
                                                             "(default 90: East)")


# ------------------------------------------------------------------------------------- mission
class Takeoff(_Model):
    alt: float = Field(gt=0, le=500)


class Waypoint(_Model):
    north: float
    east: float
    alt: float = Field(gt=0, le=500)
    hold: float = Field(0.0, ge=0)
    radius: float = Field(0.0, ge=0, description="acceptance radius [m] (0: NAV_ACC_RAD)")


class LoiterTime(_Model):
    """Hold here for `seconds`, at `alt` [m above home] (default: the previous item's altitude)."""
    seconds: float = Field(gt=0)
    alt: float | None = Field(None, gt=0, le=500)


class Lemniscate(_Model):
    """quadpilot's lemniscate item (31011, eq. (19)) flown from the previous item's end."""
    half_width: float = Field(gt=0, le=100)
    turns: float = Field(1.0, gt=0)
    rate: float = Field(1.0, gt=0)
    ramp: float = Field(0.0, ge=0)


class Land(_Model):
    north: float | None = None
    east: float | None = None


class Rtl(_Model):
    pass


class Speed(_Model):
    speed: float = Field(gt=0, le=20)


class MissionItem(_Model):
    """Exactly one of the item kinds."""
    takeoff: Takeoff | None = None
    waypoint: Waypoint | None = None
    loiter_time: LoiterTime | None = None
    lemniscate: Lemniscate | None = None
    land: Land | None = None
    rtl: Rtl | None = None
    change_speed: Speed | None = None

    @model_validator(mode="before")
    @classmethod
    def _shorthand(cls, v):
        if isinstance(v, str) and v in ("land", "rtl"):
            return {v: {}}
        return v

    @model_validator(mode="after")
    def _one(self):
        set_ = [k for k in type(self).model_fields if getattr(self, k) is not None]
        if len(set_) != 1:
            raise ValueError(f"a mission item is exactly one of {', '.join(type(self).model_fields)}; "
                             f"got {set_ or 'none'}")
        return self

    @property
    def kind(self) -> str:
        return next(k for k in type(self).model_fields if getattr(self, k) is not None)

    @property
    def body(self):
        return getattr(self, self.kind)


class Mission(_Model):
    items: list[MissionItem] | None = None
    file: str | None = Field(None, description="a .waypoints (QGC WPL 110) or .plan file beside the scenario")

    @model_validator(mode="after")
    def _one(self):
        if (self.items is None) == (self.file is None):
            raise ValueError("a mission has either 'items' or 'file'")
        if self.items is not None and not self.items:
            raise ValueError("a mission needs at least one item")
        return self


class Setpoint(_Model):
    """An offboard target from `t` seconds after the offboard start: a position (north, east,
    alt), or a velocity (v_north, v_east, v_up [m/s]) and / or an acceleration (a_north, a_east,
    a_up [m/s^2]); a velocity component left out is 0. A heading (yaw_deg, from North,
    clockwise) or a yaw rate (yaw_rate_deg_s, clockwise) may go with either."""
    t: float = Field(ge=0)
    north: float | None = None
    east: float | None = None
    alt: float | None = Field(None, ge=0, le=500)
    v_north: float | None = Field(None, ge=-20, le=20)
    v_east: float | None = Field(None, ge=-20, le=20)
    v_up: float | None = Field(None, ge=-20, le=20)
    a_north: float | None = Field(None, ge=-20, le=20)
    a_east: float | None = Field(None, ge=-20, le=20)
    a_up: float | None = Field(None, ge=-20, le=20)
    yaw_deg: float | None = Field(None, ge=-360, le=360)
    yaw_rate_deg_s: float | None = Field(None, ge=-720, le=720)

    @model_validator(mode="after")
    def _target(self):
        pos = [getattr(self, k) is not None for k in ("north", "east", "alt")]
        if any(pos) and not all(pos):
            raise ValueError("a position target has all of north, east and alt")
        if not (all(pos) or self.velocity is not None or self.acceleration is not None):
            raise ValueError("a setpoint is a position (north, east, alt), a velocity (v_north, v_east, v_up) "
                             "or an acceleration (a_north, a_east, a_up)")
        if self.yaw_deg is not None and self.yaw_rate_deg_s is not None:
            raise ValueError("a setpoint has yaw_deg or yaw_rate_deg_s, not both")
        return self

    @property
    def position(self) -> tuple[float, float, float] | None:
        """(north, east, alt) [m], or None."""
        return None if self.alt is None else (self.north, self.east, self.alt)

    @property
    def velocity(self) -> tuple[float, float, float] | None:
        """(north, east, up) [m/s], or None."""
        v = (self.v_north, self.v_east, self.v_up)
        return None if all(c is None for c in v) else tuple(c or 0.0 for c in v)

    @property
    def acceleration(self) -> tuple[float, float, float] | None:
        """(north, east, up) [m/s^2], or None."""
        a = (self.a_north, self.a_east, self.a_up)
        return None if all(c is None for c in a) else tuple(c or 0.0 for c in a)


class Offboard(_Model):
    rate_hz: float = Field(20.0, gt=1, le=100)
    setpoints: list[Setpoint] = Field(min_length=1)

    @field_validator("setpoints")
    @classmethod
    def _sorted(cls, v):
        ts = [s.t for s in v]
        if ts != sorted(ts):
            raise ValueError("setpoint times must be increasing")
        return v


class Point(_Model):
    """A named point (``points:``), local NED about home, `alt` above home (default 0: the ground)."""
    north: float
    east: float
    alt: float = Field(0.0, ge=0, le=500)


# ------------------------------------------------------------------------------------- timeline
class Near(_Model):
    """Within `within_m` of a named `point` (3-D) or of `north`, `east` (horizontal; 3-D with `alt`)."""
    within_m: float = Field(gt=0)
    point: str | None = None
    north: float | None = None
    east: float | None = None
    alt: float | None = Field(None, ge=0, le=500)

    @model_validator(mode="after")
    def _one(self):
        coords = self.north is not None and self.east is not None
        if (self.point is None) == (not coords) or (self.point is not None and self.alt is not None):
            raise ValueError("near has either 'point' (a name in points) or 'north' and 'east' (and 'alt')")
        return self


class When(_Model):
    """A condition; the event fires when it first holds (all given fields must hold)."""
    reached: int | None = Field(None, ge=0, description="mission item N reached (MISSION_ITEM_REACHED)")
    altitude_above: float | None = Field(None, description="altitude above home [m]")
    mode: str | None = None
    since_arming: float | None = Field(None, ge=0, description="seconds since arming")
    landed: bool | None = Field(None, description="true: on the ground after a flight; false: in the air")
    takeoff_done: Literal[True] | None = Field(None, description="EXTENDED_SYS_STATE went to IN_AIR (take-off done)")
    arrived: Literal[True] | None = Field(None, description="the last goto's target reached (within NAV_ACC_RAD)")
    near: Near | None = None
    speed_below: float | None = Field(None, gt=0, description="speed (3-D) below this [m/s]")
    event: str | None = Field(None, description="the named event has fired")

    @field_validator("mode")
    @classmethod
    def _mode(cls, v):
        return None if v is None else _mode_name(v)

    @model_validator(mode="after")
    def _some(self):
        if all(getattr(self, k) is None for k in type(self).model_fields):
            raise ValueError(f"a condition needs one of {', '.join(type(self).model_fields)}")
        return self


class Goto(_Model):
    north: float
    east: float
    alt: float = Field(gt=0, le=500)


class Additive(_Model):
    """The paper's additive actuator fault (command 31010) [N, N m]; `at` a switch-on simulation
    time [s] (None: now)."""
    thrust: float = 0.0
    tau_phi: float = 0.0
    tau_theta: float = 0.0
    tau_psi: float = 0.0
    at: float | None = Field(None, ge=0)


class Motor(_Model):
    """MAV_CMD_INJECT_FAILURE on a motor: instance 1-4 (0 all), fraction of efficiency left
    (0 OFF, 1 OK, between: SLOW)."""
    instance: int = Field(ge=0, le=4)
    fraction: float = Field(0.0, ge=0, le=1)


SENSOR_UNITS = ("gyro", "accel", "mag", "baro", "gps")
SENSOR_FAILURES = ("ok", "off", "stuck", "garbage", "wrong", "slow", "delayed", "intermittent", "drift")


class Sensor(_Model):
    """MAV_CMD_INJECT_FAILURE on a raw sensor of the plant: FAILURE_UNIT_SENSOR_<unit> with
    FAILURE_TYPE_<failure> (`sitl.sensors`: what each means, drift's rates; delayed: gps only)."""
    unit: Literal[SENSOR_UNITS]
    failure: Literal[SENSOR_FAILURES]

    @field_validator("failure", mode="before")
    @classmethod
    def _yaml_off(cls, v):
        return "off" if v is False else v  # YAML 1.1 reads a bare `off` as false

    @model_validator(mode="after")
    def _delayed_is_gnss(self):
        if self.failure == "delayed" and self.unit != "gps":
            raise ValueError("failure delayed is a gps failure (the simulator answers UNSUPPORTED otherwise)")
        return self


class Fault(_Model):
    additive: Additive | None = None
    motor: Motor | None = None
    sensor: Sensor | None = None
    clear: bool | None = None

    @model_validator(mode="before")
    @classmethod
    def _shorthand(cls, v):
        return {"clear": True} if v == "clear" else v

    @model_validator(mode="after")
    def _one(self):
        n = sum(getattr(self, k) is not None for k in ("additive", "motor", "sensor", "clear"))
        if n != 1:
            raise ValueError("a fault is exactly one of additive, motor, sensor, clear")
        return self


_SIMPLE_ACTIONS = ("arm", "disarm", "land", "rtl", "mission", "offboard", "hold")


class Action(_Model):
    """What an event does: exactly one field."""
    arm: bool | None = None
    disarm: bool | None = None
    land: bool | None = None
    rtl: bool | None = None
    hold: bool | None = None
    mission: bool | None = Field(None, description="switch to AUTO.MISSION")
    offboard: bool | None = Field(None, description="stream the offboard plan, then switch to OFFBOARD")
    mode: str | None = None
    takeoff: float | None = Field(None, gt=0, le=500, description="altitude above home [m]")
    goto: Goto | None = None
    param: dict[str, float] | None = None
    fault: Fault | None = None
    link: Literal["cut", "restore"] | None = Field(None, description="the GCS link (both directions)")

    @field_validator("mode")
    @classmethod
    def _mode(cls, v):
        return None if v is None else _mode_name(v)

    @model_validator(mode="before")
    @classmethod
    def _shorthand(cls, v):
        if isinstance(v, str):
            if v not in _SIMPLE_ACTIONS:
                raise ValueError(f"expected one of {', '.join(_SIMPLE_ACTIONS)} or a mapping, got {v!r}")
            return {v: True}
        return v

    @model_validator(mode="after")
    def _one(self):
        set_ = [k for k in type(self).model_fields if getattr(self, k) is not None]
        if len(set_) != 1:
            raise ValueError(f"an action is exactly one of {', '.join(type(self).model_fields)}; got {set_ or 'none'}")
        return self

    @property
    def kind(self) -> str:
        return next(k for k in type(self).model_fields if getattr(self, k) is not None)


class Event(_Model):
    name: str | None = None
    at: float | None = Field(None, ge=0, description="simulation time [s]")
    when: When | None = None
    after: float = Field(0.0, ge=0, description="delay after the condition first holds [s]")
    do: Action
    optional: bool = Field(False, description="the run passes if it never fires")

    @model_validator(mode="after")
    def _trigger(self):
        if (self.at is None) == (self.when is None):
            raise ValueError("an event has either 'at' (a time) or 'when' (a condition)")
        return self


# ------------------------------------------------------------------------------------- checks
class PathDeviation(_Model):
    max_m: float = Field(gt=0)


class LandedDisarmed(_Model):
    by_s: float = Field(gt=0)


class FailsafeCheck(_Model):
    """A failsafe expected (`expect`, within `within_s` of the named event or of t = 0), or none
    (``failsafe: none``)."""
    expect: Literal[FAILSAFE_KINDS] | None = None  # type: ignore[valid-type]
    within_s: float | None = Field(None, gt=0)
    after_event: str | None = None
    mode: str | None = Field(None, description="the mode the failsafe must enter")
    none: bool | None = None

    @field_validator("mode")
    @classmethod
    def _mode(cls, v):
        return None if v is None else _mode_name(v)

    @model_validator(mode="before")
    @classmethod
    def _shorthand(cls, v):
        return {"none": True} if v in ("none", None) else v

    @model_validator(mode="after")
    def _one(self):
        if (self.expect is None) == (not self.none):
            raise ValueError("a failsafe check is 'none' or has 'expect' (one of " + ", ".join(FAILSAFE_KINDS) + ")")
        return self


class MaxRate(_Model):
    """Largest body rate |p|, |q|, |r| [deg/s], or a fraction of the design polytope's bound
    (12 pi rad/s, `autopilot.control.attitude_model.rate_vertices`)."""
    deg_s: float | None = Field(None, gt=0)
    design_fraction: float | None = Field(None, gt=0, le=1)

    @model_validator(mode="after")
    def _one(self):
        if (self.deg_s is None) == (self.design_fraction is None):
            raise ValueError("max_rate has either deg_s or design_fraction")
        return self


class FinalPosition(_Model):
    """The last position within `within_m` of home, or of the named `point` (3-D)."""
    within_m: float = Field(gt=0)
    point: str | None = None


class ModeChanges(_Model):
    """From 1 s after `after_event` (default: after the first arming) to the end: the mode never
    changed (``mode_changes: none``), or entered only modes of `only`."""
    none: bool | None = None
    only: list[str] | None = None
    after_event: str | None = None

    @field_validator("only")
    @classmethod
    def _modes(cls, v):
        return None if v is None else [_mode_name(m) for m in v]

    @model_validator(mode="before")
    @classmethod
    def _shorthand(cls, v):
        return {"none": True} if v == "none" else v

    @model_validator(mode="after")
    def _one(self):
        if (self.none is None) == (self.only is None):
            raise ValueError("mode_changes is 'none' (or {none: true}) or has 'only' (a list of modes)")
        return self


class Braking(_Model):
    """After the named event (a hold while moving): how far the vehicle went on along its
    direction of travel (braking distance) and how far it went past where it held (overshoot),
    over `settle_s` seconds."""
    after_event: str
    max_distance_m: float | None = Field(None, gt=0)
    max_overshoot_m: float | None = Field(None, gt=0)
    settle_s: float = Field(5.0, gt=0, le=60)

    @model_validator(mode="after")
    def _some(self):
        if self.max_distance_m is None and self.max_overshoot_m is None:
            raise ValueError("braking needs max_distance_m and / or max_overshoot_m")
        return self


class AltitudeOvershoot(_Model):
    """The highest altitude above `target_m` (default: the highest altitude the scenario commands)."""
    max_m: float = Field(gt=0)
    target_m: float | None = Field(None, gt=0, le=500)


class PositionHold(_Model):
    """From `from_s` to `to_s` [s of simulation time] the position (3-D) stays within `within_m`
    of the named `point` (a hover held, e.g. in wind)."""
    point: str
    within_m: float = Field(gt=0)
    from_s: float = Field(ge=0)
    to_s: float = Field(gt=0)

    @model_validator(mode="after")
    def _window(self):
        if self.to_s <= self.from_s:
            raise ValueError("position_hold needs from_s < to_s")
        return self


class TimeToItem(_Model):
    """Mission item `item` reached within `max_s` of the mission's start (first AUTO.MISSION)."""
    item: int = Field(ge=0)
    max_s: float = Field(gt=0)


class StatusTextCheck(_Model):
    """No STATUSTEXT at `worst` or more severe, unless its text matches one of `allow` (regex)."""
    worst: Literal[SEVERITIES] = "ERROR"  # type: ignore[valid-type]
    allow: list[str] = Field(default_factory=list)

    @field_validator("allow")
    @classmethod
    def _regex(cls, v):
        for p in v:
            try:
                re.compile(p)
            except re.error as e:
                raise ValueError(f"not a regular expression: {p!r} ({e})") from None
        return v


class Checks(_Model):
    items_reached: list[int] | Literal["all"] | None = None
    path_deviation: PathDeviation | None = None
    landed_disarmed: LandedDisarmed | None = None
    failsafe: FailsafeCheck | None = None
    max_tilt_deg: float | None = Field(None, gt=0, le=180)
    max_rate: MaxRate | None = None
    final_position: FinalPosition | None = None
    statustext: StatusTextCheck = Field(default_factory=StatusTextCheck)
    min_altitude_m: float | None = Field(None, description="lowest altitude above home while in the air after "
                                                            "the first take-off is reached (a dip below fails)")
    mode_changes: ModeChanges | None = None
    braking: Braking | None = None
    altitude_overshoot: AltitudeOvershoot | None = None
    time_to_item: TimeToItem | None = None
    position_hold: PositionHold | None = None


# ------------------------------------------------------------------------------------- sweep
class Sweep(_Model):
    """Axes whose product becomes runs."""
    seed: list[int] | None = None
    controller: list[Literal["lmi", "ekf_lqr"]] | None = None
    fault_scale: list[float] | None = Field(None, description="scales every additive fault and motor loss")
    fault_at: list[float] | None = Field(None, description="switch-on time of every additive fault [s]")
    params: dict[str, list[float]] | None = None

    @model_validator(mode="after")
    def _axes(self):
        for k in type(self).model_fields:
            v = getattr(self, k)
            if v is not None and not v:
                raise ValueError(f"sweep axis {k} is empty")
        return self


class Scenario(_Model):
    name: str = Field(pattern=r"^[A-Za-z0-9_.-]+$")
    description: str = ""
    seed: int = Field(0, ge=0, le=2**32 - 1)
    duration: float = Field(gt=0, le=3600, description="longest flight [s of simulation time]")
    end_when_disarmed: bool = Field(True, description="stop 1 s after disarming, once the timeline is done")
    vehicle: VehicleSpec = Field(default_factory=VehicleSpec)
    plant: PlantSpec = Field(default_factory=PlantSpec)
    environment: dict[str, Any] = Field(default_factory=dict, description="wind, turbulence, gusts, drag: "
                                        "`quadwire.plant_config.Environment` fields, checked by its from_dict")
    mission: Mission | None = None
    offboard: Offboard | None = None
    points: dict[str, Point] = Field(default_factory=dict, description="named points (goto, near, final_position)")
    timeline: list[Event] = Field(default_factory=list)
    checks: Checks = Field(default_factory=Checks)
    sweep: Sweep | None = None

    @field_validator("environment")
    @classmethod
    def _environment(cls, v):
        try:
            PlantConfig.from_dict({"environment": v})  # the one declaration's checks
        except PlantConfigError as e:
            raise ValueError(str(e)) from None
        return v

    @model_validator(mode="after")
    def _consistent(self, info: ValidationInfo):
        # parse_text checks the cross-references on the file's own data (with their lines); a
        # Scenario built in code gets the same checks here.
        if not (info.context or {}).get("cross_checked"):
            errors = cross_reference_errors(_drop_none(self.model_dump()))
            if errors:
                raise ValueError("; ".join(f"{_describe(loc)}: {msg}" for loc, msg in errors))
        return self

    # -- derived -----------------------------------------------------------------------------
    def parameters(self) -> dict[str, float]:
        """The vehicle's parameter overrides: the file's, the controller and home."""
        p = dict(self.vehicle.params)
        p[P.QP_CTRL] = 0 if self.vehicle.controller == "lmi" else 1
        p[P.QP_HOME_LAT], p[P.QP_HOME_LON], p[P.QP_HOME_ALT] = (self.vehicle.home.lat, self.vehicle.home.lon,
                                                                self.vehicle.home.alt)
        if any(ev.do.kind == "fault" for ev in self.timeline):
            # Injection is off by default (PX4's SYS_FAILURE_EN 0); a scenario that injects faults
            # turns it on, as PX4's failure tests do, unless its file says otherwise.
            p.setdefault(P.SYS_FAILURE_EN, 1)
        return p

    def plant_config(self) -> PlantConfig:
        """The plant's one configuration (`quadwire.plant_config.PlantConfig`), as both backends
        fly it: the vehicle's plant with this file's ``plant:`` options, its ``environment:``,
        and ArduPilot's SIM_* parameters of ``vehicle.params`` over that (sweeps set them)."""
        pl = self.plant
        data: dict[str, Any] = {"rotor_limits": pl.rotor_limits, "position_noise_var": pl.position_noise_var,
                                "velocity_noise_var": pl.velocity_noise_var, "environment": dict(self.environment)}
        if pl.omega_max is not None:
            data["omega_max"] = pl.omega_max
        if pl.angle_noise_var is not None:
            data["angle_noise_var"] = pl.angle_noise_var
        if pl.heading_deg != HEADING_EAST_DEG:
            data["heading_deg"] = pl.heading_deg
        base = vehicle_config(rotor_limits=pl.rotor_limits)
        return with_sim_parameters(PlantConfig.from_dict(data, base), self.parameters())


# ------------------------------------------------------------------------------------- loading
class ScenarioFileError(ValueError):
    """A scenario file that does not validate; `errors` is one line per problem."""

    def __init__(self, path: str, errors: list[str]):
        self.path = path
        self.errors = errors
        super().__init__("\n".join(errors))


def _line_map(node, path=(), out=None) -> dict:
    """(key path) -> 1-based line of every node of a composed YAML document."""
    out = {} if out is None else out
    out[path] = node.start_mark.line + 1
    if isinstance(node, yaml.MappingNode):
        for k, v in node.value:
            key = k.value
            out[path + (key,)] = k.start_mark.line + 1
            _line_map(v, path + (key,), out)
            out[path + (key,)] = k.start_mark.line + 1
    elif isinstance(node, yaml.SequenceNode):
        for i, v in enumerate(node.value):
            _line_map(v, path + (i,), out)
    return out


def _describe(loc) -> str:
    s = ""
    for part in loc:
        s += f"[{part}]" if isinstance(part, int) else (f".{part}" if s else str(part))
    return s or "(file)"


# ------------------------------------------------------------------------------------- cross-references
_DO_ITEMS = ("change_speed",)
"""Mission item kinds PX4 reports no MISSION_ITEM_REACHED for (DO commands)."""


def _num(v) -> float | None:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None


def _kind(v, kinds=None) -> str | None:
    """The kind of a one-of mapping or its shorthand string (a mission item, an action)."""
    if isinstance(v, str):
        return v
    if isinstance(v, dict):
        keys = [k for k, x in v.items() if x is not None and (kinds is None or k in kinds)]
        return keys[0] if len(keys) == 1 else None
    return None


def _mapping(d, *keys) -> dict:
    for k in keys:
        d = d.get(k) if isinstance(d, dict) else None
    return d if isinstance(d, dict) else {}


def cross_reference_errors(d: dict, base_dir: Path | None = None) -> list[tuple[tuple, str]]:
    """What refers to something that is not there, or can never happen: ``(path, message)`` pairs.

    Works on the file's data as loaded (before, and whatever, the field checks say), so that
    every error of a file comes in one pass: event names (unique, known), points, a mission or
    offboard plan the timeline and checks need, mission items that exist and are reported
    (``reached:`` of a DO item never fires), events that can never fire (after the duration,
    ``reached:`` without a mission, ``arrived`` without a goto) and, with `base_dir`, the
    mission file.
    """
    errs: list[tuple[tuple, str]] = []
    timeline = d.get("timeline") if isinstance(d.get("timeline"), list) else []
    events = [ev if isinstance(ev, dict) else {} for ev in timeline]
    names: list[str] = []
    for i, ev in enumerate(events):
        name = ev.get("name")
        if isinstance(name, str):
            if name in names:
                errs.append((("timeline", i, "name"), f"event name {name!r} is used twice (first at "
                             f"timeline[{[e.get('name') for e in events].index(name)}])"))
            names.append(name)
    known = f"(known: {', '.join(dict.fromkeys(names)) or 'no named events'})"
    points = d.get("points") if isinstance(d.get("points"), dict) else {}
    duration = _num(d.get("duration"))
    mission = d.get("mission")
    items = mission.get("items") if isinstance(mission, dict) and isinstance(mission.get("items"), list) else None
    kinds = [_kind(it) for it in items] if items is not None else None
    has_goto = any(_kind(ev.get("do")) == "goto" for ev in events)

    def item_error(seq) -> str | None:
        """Why mission item `seq` is never reported reached (None: it may be)."""
        if mission is None:
            return "needs a mission (there is none)"
        if kinds is None or not isinstance(seq, int) or isinstance(seq, bool) or seq < 0:
            return None
        if seq >= len(kinds):
            return f"the mission has no item {seq} (items 0-{len(kinds) - 1})"
        if kinds[seq] in _DO_ITEMS:
            return f"item {seq} is a {kinds[seq]} (a DO item): PX4 reports no MISSION_ITEM_REACHED for it"
        return None

    for i, ev in enumerate(events):
        at, after = _num(ev.get("at")), _num(ev.get("after")) or 0.0
        if at is not None and duration is not None and at + after > duration:
            errs.append((("timeline", i, "at"), f"at {at:g} s{f' + after {after:g} s' if after else ''} is after "
                         f"the duration ({duration:g} s): the event can never fire"))
        when = ev.get("when") if isinstance(ev.get("when"), dict) else {}
        ref = when.get("event")
        if isinstance(ref, str) and ref not in names:
            errs.append((("timeline", i, "when", "event"), f"unknown event {ref!r} {known}"))
        if when.get("reached") is not None:
            why = item_error(when["reached"])
            if why:
                errs.append((("timeline", i, "when", "reached"), why + ": the event can never fire"))
        since = _num(when.get("since_arming"))
        if since is not None and duration is not None and since + after > duration:
            errs.append((("timeline", i, "when", "since_arming"), f"since_arming {since:g} s is after the duration "
                         f"({duration:g} s): the event can never fire"))
        if when.get("arrived") is not None and not has_goto:
            errs.append((("timeline", i, "when", "arrived"), "arrived needs a goto action in the timeline: the "
                         "event can never fire"))
        pt = _mapping(when, "near").get("point")
        if isinstance(pt, str) and pt not in points:
            errs.append((("timeline", i, "when", "near", "point"), f"unknown point {pt!r} (points: "
                         f"{', '.join(points) or 'none'})"))
        kind = _kind(ev.get("do"))
        if kind == "offboard" and d.get("offboard") is None:
            errs.append((("timeline", i, "do"), "an 'offboard' action needs an 'offboard' plan"))
        if kind == "mission" and mission is None:
            errs.append((("timeline", i, "do"), "a 'mission' action needs a 'mission'"))
    checks = d.get("checks") if isinstance(d.get("checks"), dict) else {}
    for field in ("failsafe", "mode_changes", "braking"):
        ref = _mapping(checks, field).get("after_event")
        if isinstance(ref, str) and ref not in names:
            errs.append((("checks", field, "after_event"), f"{ref!r} is not an event name {known}"))
    reached = checks.get("items_reached")
    if reached is not None:
        if mission is None:
            errs.append((("checks", "items_reached"), "items_reached needs a mission"))
        elif isinstance(reached, list):
            for j, seq in enumerate(reached):
                why = item_error(seq)
                if why:
                    errs.append((("checks", "items_reached", j), why))
    seq = _mapping(checks, "time_to_item").get("item")
    if "time_to_item" in checks and checks["time_to_item"] is not None:
        why = item_error(seq)
        if why:
            errs.append((("checks", "time_to_item", "item") if seq is not None else ("checks", "time_to_item"), why))
    for check in ("final_position", "position_hold"):
        pt = _mapping(checks, check).get("point")
        if isinstance(pt, str) and pt not in points:
            errs.append((("checks", check, "point"), f"unknown point {pt!r} (points: "
                         f"{', '.join(points) or 'none'})"))
    file = mission.get("file") if isinstance(mission, dict) else None
    if base_dir is not None and isinstance(file, str) and not (base_dir / file).exists():
        errs.append((("mission", "file"), f"no such file {str(base_dir / file)!r}"))
    return errs


# ------------------------------------------------------------------------------------- field errors
_EXPECTED = {
    "float_parsing": "expected a number", "float_type": "expected a number",
    "int_parsing": "expected a whole number", "int_type": "expected a whole number",
    "int_from_float": "expected a whole number", "bool_parsing": "expected true or false",
    "bool_type": "expected true or false", "string_type": "expected text", "list_type": "expected a list",
    "dict_type": "expected a mapping (NAME: value, ...)", "finite_number": "expected a finite number",
    "string_pattern_mismatch": "expected letters, digits and _ . - only",
}
"""The project's words for pydantic's error types (the rest: "expected ..." from its message)."""
_UNIONS = {("checks", "items_reached"): "expected 'all' or a list of item numbers, e.g. [0, 1, 2]"}
"""Fields whose type is a union: one sentence instead of an error per alternative."""


def _models() -> dict[str, type]:
    out, todo = {}, [_Model]
    while todo:
        for c in todo.pop().__subclasses__():
            out[c.__name__] = c
            todo.append(c)
    return out


def _field_message(err) -> str:
    """One pydantic error in the project's words."""
    kind, msg = err["type"], err["msg"].removeprefix("Value error, ")
    if kind == "extra_forbidden":
        return "unknown field (not one of the schema's; see SCENARIOS.md)"
    if kind == "missing":
        return "required field missing"
    if kind in ("model_type", "model_attributes_type"):
        model = _models().get((err.get("ctx") or {}).get("class_name", ""))
        fields = ", ".join(model.model_fields) if model else ""
        return f"expected a mapping ({fields})" if fields else "expected a mapping"
    if kind in _EXPECTED:
        return _EXPECTED[kind]
    if msg.startswith("Input should be"):
        return "expected " + msg.removeprefix("Input should be ").strip()
    if msg.startswith("String should"):
        return "expected text " + msg.removeprefix("String should ").strip()
    return msg


def _field_errors(e: ValidationError) -> list[tuple[tuple, str, object]]:
    """(path, message, input) of each field error, one per path for union fields."""
    out, seen_unions = [], set()
    for err in e.errors():
        # pydantic adds model/union tags to loc ("function-after[...]", "literal['all']"): drop them
        loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and ("[" in p or p.startswith("function"))))
        union = _UNIONS.get(tuple(p for p in loc[:2]))
        if union and len(loc) <= 3:
            if loc[:2] not in seen_unions:
                seen_unions.add(loc[:2])
                out.append((loc[:2], union, err.get("input")))
            continue
        show = err["type"] not in ("missing", "extra_forbidden")
        out.append((loc, _field_message(err), err.get("input") if show else None))
    return out


def _line_of(lines: dict, loc: tuple) -> int:
    probe = loc
    while probe:
        if probe in lines:
            return lines[probe]
        probe = probe[:-1]
    return lines.get((), 1)


def parse_text(text: str, where: str = "<scenario>", base_dir: Path | None = None) -> Scenario:
    """Validate a scenario's YAML text; raises ScenarioFileError with every error of the file at
    once, each naming the line, the field and what was expected (cross-references included); a
    text past the size, depth or alias-expansion limits (`gcs_tools.input_files`) is refused
    before it is composed."""
    try:
        check_yaml(text, where)
    except InputFileError as e:
        raise ScenarioFileError(where, [str(e)]) from None
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        line = f":{mark.line + 1}" if mark else ""
        raise ScenarioFileError(where, [f"{where}{line}: not valid YAML: {getattr(e, 'problem', e)}"]) from None
    if not isinstance(data, dict):
        raise ScenarioFileError(where, [f"{where}:1: expected a mapping of fields (name, duration, ...)"])
    lines = _line_map(node) if node is not None else {}
    problems = [(loc, msg, None) for loc, msg in cross_reference_errors(data, base_dir or Path("."))]
    sc = None
    try:
        sc = Scenario.model_validate(data, context={"cross_checked": True})
    except ValidationError as e:
        problems = _field_errors(e) + problems
    if problems:
        errors = []
        for loc, msg, got in problems:
            got_s = "" if got is None or isinstance(got, dict | list) or "got" in msg else f", got {got!r}"
            errors.append((_line_of(lines, loc), f"{where}:{_line_of(lines, loc)}: {_describe(loc)}: {msg}{got_s}"))
        errors.sort(key=lambda x: x[0])
        raise ScenarioFileError(where, list(dict.fromkeys(e for _, e in errors)))
    return sc


def load_file(path: str | Path) -> Scenario:
    """Read and validate a scenario file (see :func:`parse_text`)."""
    path = Path(path)
    try:
        text = read_text(path, "scenario file", MAX_SCENARIO_BYTES)
    except InputFileError as e:
        raise ScenarioFileError(str(path), [str(e)]) from None
    return parse_text(text, str(path), path.parent)


def apply_sweep_point(sc: Scenario, point: dict[str, Any]) -> Scenario:
    """The scenario with one sweep point applied (keys: seed, controller, fault_scale,
    fault_at, params.NAME); its name gets the point appended."""
    data = sc.model_dump()
    data["sweep"] = None
    for k, v in point.items():
        if k == "seed":
            data["seed"] = int(v)
        elif k == "controller":
            data["vehicle"]["controller"] = v
        elif k.startswith("params."):
            data["vehicle"]["params"][k.split(".", 1)[1]] = float(v)
        elif k in ("fault_scale", "fault_at"):
            for ev in data["timeline"]:
                fault = ev["do"].get("fault")
                if not fault:
                    continue
                if fault.get("additive"):
                    a = fault["additive"]
                    if k == "fault_scale":
                        for f in ("thrust", "tau_phi", "tau_theta", "tau_psi"):
                            a[f] *= float(v)
                    else:
                        a["at"] = float(v)
                elif fault.get("motor") and k == "fault_scale":
                    m = fault["motor"]
                    m["fraction"] = min(1.0, max(0.0, 1.0 - (1.0 - m["fraction"]) * float(v)))
        else:
            raise ValueError(f"unknown sweep axis {k!r}")
    tag = ",".join(f"{k.removeprefix('params.')}={_fmt(v)}" for k, v in point.items())
    data["name"] = f"{sc.name}[{tag}]" if tag else sc.name
    return _with_name(Scenario.model_validate(_strip_name(data)), data["name"])


def _fmt(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _strip_name(data: dict) -> dict:
    d = dict(data)
    d["name"] = "sweep_point"
    # the model_dump of `none: True` failsafe etc. round-trips; drop Nones for a clean validate
    return _drop_none(d)


def _drop_none(v):
    if isinstance(v, dict):
        return {k: _drop_none(x) for k, x in v.items() if x is not None}
    if isinstance(v, list):
        return [_drop_none(x) for x in v]
    return v


def _with_name(sc: Scenario, name: str) -> Scenario:
    return sc.model_copy(update={"name": name})


def sweep_points(sw: Sweep | None) -> list[dict[str, Any]]:
    """The product of a sweep's axes, in a fixed order (seed fastest)."""
    if sw is None:
        return [{}]
    axes: list[tuple[str, list]] = []
    for k in ("controller", "fault_at", "fault_scale"):
        v = getattr(sw, k)
        if v is not None:
            axes.append((k, list(v)))
    for name, vals in (sw.params or {}).items():
        axes.append((f"params.{name}", list(vals)))
    if sw.seed is not None:
        axes.append(("seed", list(sw.seed)))
    points = [{}]
    for k, vals in axes:
        points = [{**p, k: v} for p in points for v in vals]
    return points


