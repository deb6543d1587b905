"""Scenario test files: YAML validated by pydantic (v2), nothing runs until the whole file is valid.

A file describes one flight (or, with ``sweep``, a product of flights): the vehicle's parameters
and controller, home, seed, plant options, a mission (inline items or a ``.waypoints`` / ``.plan``
file beside it) or an offboard plan, a **timeline** of events (at a simulation time, or when a
condition first holds) and the **checks** the flight must pass. SCENARIOS.md shows a complete file.

Errors: :func:`load_file` raises :class:`ScenarioFileError` whose lines name the field (its
path in the file), the line of the file and what was expected, e.g.::

    square.yaml:14: timeline[2].do.mode: expected a PX4 mode name (MANUAL, ALTCTL, ...), got 'MISION'

Units: metres, seconds, degrees; positions are local NED about home (``north``, ``east``) with
``alt`` in metres above home (up).
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from autopilot import parameters as P
from autopilot.mavlink.dialect import MODE_BY_NAME, Mode, mode_key

__all__ = ["Scenario", "ScenarioFileError", "load_file", "parse_text", "FAILSAFE_KINDS", "SEVERITIES"]

FAILSAFE_KINDS = ("gcs_lost", "offboard_lost", "sensor_lost", "attitude_failure", "termination", "motor_failure")
"""The failsafes a check can expect (recognised from STATUSTEXT / HEARTBEAT, see `checks`)."""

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
    rotor_limits: bool = True
    omega_max: float | None = Field(None, gt=0, description="rotor speed limit [rad/s]")
    angle_noise_var: float | None = Field(None, ge=0, description="angle noise variance [rad^2]")
    position_noise_var: float = Field(0.0, ge=0)
    velocity_noise_var: float = Field(0.0, ge=0)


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
    seconds: float = Field(gt=0)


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
    """An offboard position target from `t` seconds after the offboard start."""
    t: float = Field(ge=0)
    north: float
    east: float
    alt: float = Field(ge=0, le=500)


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


# ------------------------------------------------------------------------------------- timeline
class When(_Model):
    """A condition; the event fires when it first holds (all given fields must hold)."""
    reached: int | None = Field(None, ge=0, description="mission item N reached (MISSION_ITEM_REACHED)")
    altitude_above: float | None = Field(None, description="altitude above home [m]")
    mode: str | None = None
    since_arming: float | None = Field(None, ge=0, description="seconds since arming")
    landed: bool | None = None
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


class Fault(_Model):
    additive: Additive | None = None
    motor: Motor | None = None
    clear: bool | None = None

    @model_validator(mode="before")
    @classmethod
    def _shorthand(cls, v):
        return {"clear": True} if v == "clear" else v

    @model_validator(mode="after")
    def _one(self):
        n = sum(getattr(self, k) is not None for k in ("additive", "motor", "clear"))
        if n != 1:
            raise ValueError("a fault is exactly one of additive, motor, clear")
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
    within_m: float = Field(gt=0)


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
    mission: Mission | None = None
    offboard: Offboard | None = None
    timeline: list[Event] = Field(default_factory=list)
    checks: Checks = Field(default_factory=Checks)
    sweep: Sweep | None = None

    @model_validator(mode="after")
    def _consistent(self):
        names = [e.name for e in self.timeline if e.name]
        if len(names) != len(set(names)):
            raise ValueError(f"event names must be unique: {names}")
        for e in self.timeline:
            if e.when and e.when.event and e.when.event not in names:
                raise ValueError(f"timeline: condition on an unknown event {e.when.event!r} (known: {names})")
            if e.do.kind == "offboard" and self.offboard is None:
                raise ValueError("timeline: an 'offboard' action needs an 'offboard' plan")
            if e.do.kind == "mission" and self.mission is None:
                raise ValueError("timeline: a 'mission' action needs a 'mission'")
        fs = self.checks.failsafe
        if fs and fs.after_event and fs.after_event not in names:
            raise ValueError(f"checks.failsafe.after_event {fs.after_event!r} is not an event name (known: {names})")
        if self.checks.items_reached is not None and self.mission is None:
            raise ValueError("checks.items_reached needs a mission")
        return self

    # -- derived -----------------------------------------------------------------------------
    def parameters(self) -> dict[str, float]:
        """The vehicle's parameter overrides: the file's, the controller and home."""
        p = dict(self.vehicle.params)
        p[P.QP_CTRL] = 0 if self.vehicle.controller == "lmi" else 1
        p[P.QP_HOME_LAT], p[P.QP_HOME_LON], p[P.QP_HOME_ALT] = (self.vehicle.home.lat, self.vehicle.home.lon,
                                                                self.vehicle.home.alt)
        return p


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


def parse_text(text: str, where: str = "<scenario>", base_dir: Path | None = None) -> Scenario:
    """Validate a scenario's YAML text; raises ScenarioFileError naming the field, line and
    what was expected."""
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
    try:
        sc = Scenario.model_validate(data)
    except ValidationError as e:
        errors = []
        for err in e.errors():
            loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p[0].isupper() and "[" in p))
            # pydantic adds model/union tags to loc ("function-after[...]", "literal['all']"): drop them
            loc = tuple(p for p in loc if not (isinstance(p, str) and ("[" in p or p.startswith("function"))))
            line = None
            probe = loc
            while line is None and probe is not None:
                line = lines.get(probe)
                probe = probe[:-1] if probe else None
            got = err.get("input")
            msg = err["msg"].removeprefix("Value error, ")
            if msg.startswith("Input should be"):
                msg = "expected " + msg.removeprefix("Input should be ").strip()
            elif err["type"] == "extra_forbidden":
                msg = "unknown field (not one of the schema's; see SCENARIOS.md)"
            elif err["type"] == "missing":
                msg = "required field missing"
            got_s = ("" if err["type"] in ("missing", "extra_forbidden") or isinstance(got, dict | list)
                     or "got" in msg else f", got {got!r}")
            errors.append(f"{where}:{line or 1}: {_describe(loc)}: {msg}{got_s}")
        raise ScenarioFileError(where, sorted(set(errors), key=errors.index)) from None
    if sc.mission and sc.mission.file:
        f = (base_dir or Path(".")) / sc.mission.file
        if not f.exists():
            line = lines.get(("mission", "file"), 1)
            raise ScenarioFileError(where, [f"{where}:{line}: mission.file: no such file {str(f)!r}"])
    return sc


def load_file(path: str | Path) -> Scenario:
    """Read and validate a scenario file (see :func:`parse_text`)."""
    path = Path(path)
    return parse_text(path.read_text(), str(path), path.parent)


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


