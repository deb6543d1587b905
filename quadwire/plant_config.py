"""The plant's one declared configuration: what world the vehicle flies in.

One frozen dataclass, `PlantConfig`, with nested sections (`Environment`; the sensors' section
goes beside it), accepted identically by every host of the plant: the in-process runners
(`gcs_tools.standalone`, the embedded scenario backend), `sitl plant` and `sitl up` (options
and ``--plant-config``), the scenario file's ``plant:`` and ``environment:`` sections. Every host
builds it with `PlantConfig.from_dict`, which checks every value (type, range, unknown keys)
and raises `PlantConfigError` naming the field, so nothing acts on an unchecked value.

It crosses the wire in the plant's handshake (`quadwire.wire.Status.world`: `to_json`, read
back with `from_json`, which runs the same checks), so the autopilot knows and logs the world
it flies in.

Sections: a section is a frozen dataclass whose fields carry `_meta` (unit, range, description,
and the ArduPilot parameter name where one exists); `PlantConfig` holds it as a field whose
default is the section's defaults. `from_dict` / `to_dict` walk the sections generically, so a
new section is one dataclass and one field here (the sensors' section, `sensors`, is next).
"""
from __future__ import annotations

import json
import math
from dataclasses import MISSING, dataclass, field, fields, is_dataclass, replace

from quadwire.airframe import PAPER_ANGLE_NOISE_VAR, TABLE2

__all__ = ["PlantConfig", "Environment", "Gust", "PlantConfigError", "OMEGA_D_SOURCES",
           "TURBULENCE_LEVELS", "SIH_DRAG_PER_KG", "DRAG_PER_KG", "DRAG_CDA",
           "AIR_DENSITY", "DRAG_MODELS", "VEHICLE_OMEGA_MAX", "vehicle_config", "SIM_PARAMETERS",
           "SIM_START_PARAMETERS", "GNSS_FIX_SATELLITES", "HEADING_EAST_DEG", "start_psi"]

OMEGA_D_SOURCES = ("acting", "command")

VEHICLE_OMEGA_MAX = 1000.0
"""Rotor speed limit of the MAVLink vehicle's plant [rad/s]: thrust-to-weight about 2.4 with
Table 2 (hover at 648 rad/s), so motor faults act through saturation as on a real vehicle."""

TURBULENCE_LEVELS = {"light": 15 * 0.514444, "moderate": 30 * 0.514444, "severe": 45 * 0.514444}
"""MIL-F-8785C low-altitude turbulence: the wind speed at 20 ft (W20) of light, moderate and
severe turbulence, 15, 30 and 45 knots [m/s] (MIL-HDBK-1797, Fig. 267)."""

DRAG_PER_KG = 0.27
"""Default linear (rotor) drag per kilogram of vehicle [N/(m/s)/kg = 1/s]: the rotor-drag
coefficients identified in flight by Faessler, Franchi & Scaramuzza, "Differential Flatness of
Quadrotor Dynamics Subject to Rotor Drag for Accurate Tracking of High-Speed Trajectories",
IEEE RA-L 3(2) 2018 (a_drag = -R diag(d_x, d_y, d_z) R^T v), d_x 0.26 and d_y 0.28 1/s: their
mean, applied isotropically here. The same authors' released controller (uzh-rpg/
rpg_quadrotor_control, parameters/fpv.yaml) ships 0.544 / 0.386 1/s for its 6-inch FPV vehicle,
so real vehicles span about 0.25-0.55 1/s; this default sits at the low end of that range.
0.135 N/(m/s) for Table 2's 0.5 kg. With the quadratic term (`DRAG_CDA`) the steady tilt in 5
m/s is 9.6 deg; a PX4 Vision flight log flies 5 m/s at 0.22 rad = 12.6 deg (PX4-SITL_gazebo-
classic pull request 451, which tuned Gazebo's iris to it): a real vehicle may need more."""

DRAG_CDA = 0.01
"""Default drag area C_D A of the airframe [m^2] for the quadratic body drag 0.5 rho C_D A |v| v:
an estimate, not a measurement, for Table 2's airframe (0.5 kg, arms l = 0.2 m): hub ~0.08 x
0.04 m, two arms' projections ~0.28 x 0.012 m each, four motors ~0.025 x 0.025 m add to ~0.012
m^2 of frontal area, partly shadowed, at C_D ~0.8-1 for these bluff shapes; RotorPy's AscTec
Hummingbird (Folk, Paulos & Kumar 2023), a vehicle of the same mass and size, uses 0.005
N/(m/s)^2 horizontally, C_D A = 0.008 m^2. 0.0061 N/(m/s)^2 here."""

AIR_DENSITY = 1.225
"""ISA sea-level air density [kg/m^3] (the quadratic drag's rho)."""

SIH_DRAG_PER_KG = 1.0
"""PX4 SIH's linear body drag per kilogram [N/(m/s)/kg] (``drag_model: sih``): its default
``SIH_KDV`` = 1.0 N/(m/s) ("D = -KDV V") at its default ``SIH_MASS`` = 1 kg, i.e. a drag time
constant m/k = 1 s; a simulator setting, not a measurement (no quadratic term). Scaled by mass
it is 0.5 N/(m/s) for Table 2's 0.5 kg. Steady tilt in a wind V: atan(V / g), 27 deg at 5 m/s."""

DRAG_MODELS = ("measured", "sih")
"""The drag defaults an `Environment` can take when no coefficient is given: "measured"
(`DRAG_PER_KG` times the mass and 0.5 `AIR_DENSITY` `DRAG_CDA`), "sih" (`SIH_DRAG_PER_KG` times
the mass, no quadratic term)."""


class PlantConfigError(ValueError):
    """A plant configuration value that is not acceptable; the message names the field."""


def _meta(unit: str = "", lo: float = -math.inf, hi: float = math.inf, what: str = "", param: str = "",
          lo_open: bool = False):
    return {"unit": unit, "lo": lo, "hi": hi, "what": what, "param": param, "lo_open": lo_open}


@dataclass(frozen=True)
class Gust:
    """A discrete "1-cosine" gust (EASA CS-25.341, MIL-F-8785C's discrete gust shape, in time):

        u_g(t) = (A / 2) (1 - cos(2 pi (t - t_on) / T)),  t_on <= t <= t_on + T,  0 otherwise

    along the direction it comes FROM (`dir_deg`, clockwise from North, as SIM_WIND_DIR), plus
    a vertical part of the same shape with peak `up` [m/s, positive upwards].
    """

    t_on: float = field(default=0.0, metadata=_meta("s", 0.0, 1e7, "start of the gust"))
    duration: float = field(default=2.0, metadata=_meta("s", 0.0, 600.0, "its length T", lo_open=True))
    speed: float = field(default=0.0, metadata=_meta("m/s", 0.0, 50.0, "peak horizontal speed A"))
    dir_deg: float = field(default=0.0, metadata=_meta("deg", 0.0, 360.0, "direction it comes from"))
    up: float = field(default=0.0, metadata=_meta("m/s", -20.0, 20.0, "peak vertical speed (up +)"))


MAX_GUSTS = 8
"""Most gusts one environment holds (the kernel's fixed table)."""


@dataclass(frozen=True)
class Environment:
    """The air the vehicle flies in (`sitl.environment` computes it, 1 kHz).

    Wind (ArduPilot's SITL conventions): mean speed `wind_speed`, from `wind_dir_deg` (the
    direction the wind comes FROM, clockwise from North), tilted `wind_dir_z_deg` above the
    horizon (90: pure updraft). Turbulence: the Dryden model of MIL-F-8785C at low altitude,
    intensities from `turbulence`, the wind speed at 6 m (W20; 0: none), length scales and
    intensities taken at `turbulence_alt`, seeded from the plant's seed. Gusts: `gusts`.
    Drag: linear `drag_linear` [N/(m/s)] and quadratic `drag_quadratic`
    [N/(m/s)^2] in the air-relative velocity, isotropic; None (the default) means the
    `drag_model`'s value when any wind is set ("measured": `DRAG_PER_KG` times the mass and
    0.5 `AIR_DENSITY` `DRAG_CDA`; "sih": PX4 SIH's `SIH_DRAG_PER_KG` times the mass, no
    quadratic term) and none in still air, so a still-air flight is the paper's plant, bit for bit.
    """

    wind_speed: float = field(default=0.0, metadata=_meta("m/s", 0.0, 50.0, "mean wind speed", "SIM_WIND_SPD"))
    wind_dir_deg: float = field(default=0.0, metadata=_meta("deg", 0.0, 360.0,
                                                             "direction the wind comes from (clockwise from North)",
                                                             "SIM_WIND_DIR"))
    wind_dir_z_deg: float = field(default=0.0, metadata=_meta("deg", -90.0, 90.0,
                                                               "vertical angle of the wind (90: updraft)",
                                                               "SIM_WIND_DIR_Z"))
    turbulence: float = field(default=0.0, metadata=_meta("m/s", 0.0, 50.0,
                                                           "Dryden intensity: wind speed at 6 m, W20 (0: none; "
                                                           "or light, moderate, severe)", "SIM_WIND_TURB"))
    turbulence_alt: float = field(default=5.0, metadata=_meta("m", 3.048, 304.8,
                                                               "altitude of the Dryden scales (fixed filters)"))
    gusts: tuple = field(default=(), metadata=_meta(what=f"discrete gusts (at most {MAX_GUSTS})"))
    drag_linear: float | None = field(default=None, metadata=_meta("N/(m/s)", 0.0, 100.0,
                                                                    "linear body drag (None: the drag model's, "
                                                                    "with wind)"))
    drag_quadratic: float | None = field(default=None, metadata=_meta("N/(m/s)^2", 0.0, 100.0,
                                                                       "quadratic body drag (None: the drag "
                                                                       "model's, with wind)"))
    drag_model: str = field(default="measured", metadata=_meta(what=f"drag defaults, one of {DRAG_MODELS}"))

    def __post_init__(self):
        if self.drag_model not in DRAG_MODELS:
            raise PlantConfigError(f"drag_model must be one of {DRAG_MODELS}, not {self.drag_model!r}")

    @property
    def windy(self) -> bool:
        """Any wind, turbulence or gust is set."""
        return self.wind_speed > 0 or self.turbulence > 0 or bool(self.gusts)

    def drag(self, mass: float) -> tuple[float, float]:
        """(linear [N/(m/s)], quadratic [N/(m/s)^2]) drag for a vehicle of `mass` [kg]."""
        if self.drag_model == "sih":
            lin0, quad0 = SIH_DRAG_PER_KG * mass, 0.0
        else:
            lin0, quad0 = DRAG_PER_KG * mass, 0.5 * AIR_DENSITY * DRAG_CDA
        if not self.windy:
            lin0 = quad0 = 0.0
        lin = self.drag_linear if self.drag_linear is not None else lin0
        quad = self.drag_quadratic if self.drag_quadratic is not None else quad0
        return lin, quad

    def active(self, mass: float) -> bool:
        """Whether the environment changes the plant at all (False: the paper's plant)."""
        return self.windy or any(self.drag(mass))


SIM_PARAMETERS = {"SIM_WIND_SPD": "wind_speed", "SIM_WIND_DIR": "wind_dir_deg", "SIM_WIND_DIR_Z": "wind_dir_z_deg",
                  "SIM_WIND_TURB": "turbulence"}
"""ArduPilot SITL parameter name -> `Environment` field (`autopilot.parameters` declares them)."""
SIM_START_PARAMETERS = {"SIM_GPS_USED": "gnss_satellites"}
"""PX4 SIH parameter name -> `PlantConfig` field: its value at the plant's start (SIM_GPS_USED
also acts at runtime: `quadwire.wire.SensorFaultCommand.gnss_satellites`)."""
GNSS_FIX_SATELLITES = 4
"""Fewest satellites used that give the GNSS receiver a 3D fix (PX4 SIH's sensor_gps_sim:
SIM_GPS_USED >= 4 a 3D fix, below no fix)."""
HEADING_EAST_DEG = 90.0
"""The vehicle plant's default start heading [deg, clockwise from North]: the core frame's
psi = 0 faces East."""


def start_psi(heading_deg: float) -> float:
    """Core yaw psi [rad] (from East, counter-clockwise, in (-pi, pi]) of a start heading
    [deg, clockwise from North]; exactly 0.0 for HEADING_EAST_DEG."""
    psi = math.radians(HEADING_EAST_DEG - heading_deg)
    return psi - 2.0 * math.pi if psi > math.pi else (psi + 2.0 * math.pi if psi <= -math.pi else psi)


@dataclass(frozen=True)
class PlantConfig:
    """How the plant is simulated, and the world it flies in.

    Attributes
    ----------
    Ts : float
        Step [s]; the paper's ODE1 at 1 ms.
    omega_d_source : {"acting", "command"}
        Rotor speeds for the gyroscopic term: from the wrench acting on the plant (faults
        included) or from the commanded wrench alone. Every report says which.
    rotor_limits : bool
        Realise the commanded wrench with rotor speeds saturated to [0, omega_max].
    omega_max : float
        Upper rotor speed [rad/s] (inf: unlimited, the paper's reproduction).
    angle_noise_var : float
        Variance of the noise on each measured angle [rad^2].
    position_noise_var, velocity_noise_var : float
        Variances of the noise on the measured position [m^2] and velocity [m^2/s^2].
    environment : Environment
        Wind, turbulence, gusts and drag (default: none, the paper's plant).
    heading_deg : float
        Start heading [deg, clockwise from North] of the vehicle's plant (`start_psi`; default
        90: facing East, psi = 0, the paper's start). PX4 SITL's PX4_HOME_YAW.
    gnss_satellites : int
        Satellites the GNSS receiver uses at the start (PX4 SIH's SIM_GPS_USED; a 3D fix from
        GNSS_FIX_SATELLITES on, none below; changed at runtime by a SENSOR_FAULT).
    """

    Ts: float = field(default=1e-3, metadata=_meta("s", 0.0, 0.1, "step", lo_open=True))
    omega_d_source: str = field(default="acting", metadata=_meta(what=f"one of {OMEGA_D_SOURCES}"))
    rotor_limits: bool = field(default=False, metadata=_meta(what="rotor speeds saturate"))
    omega_max: float = field(default=math.inf, metadata=_meta("rad/s", 0.0, math.inf, "rotor speed limit",
                                                              lo_open=True))
    angle_noise_var: float = field(default=PAPER_ANGLE_NOISE_VAR, metadata=_meta("rad^2", 0.0, 1e3))
    position_noise_var: float = field(default=0.0, metadata=_meta("m^2", 0.0, 1e3))
    velocity_noise_var: float = field(default=0.0, metadata=_meta("(m/s)^2", 0.0, 1e3))
    environment: Environment = field(default_factory=Environment)
    heading_deg: float = field(default=HEADING_EAST_DEG, metadata=_meta("deg", 0.0, 360.0,
                                                                      "start heading, clockwise from North"))
    gnss_satellites: int = field(default=10, metadata=_meta("", 0, 50, "GNSS satellites used at the start "
                                                                      "(0-3: no fix)", "SIM_GPS_USED"))
    # Further sections go here, each a frozen dataclass with `_meta` fields (e.g. the sensors').

    def __post_init__(self):
        if self.omega_d_source not in OMEGA_D_SOURCES:
            raise PlantConfigError(f"omega_d_source must be one of {OMEGA_D_SOURCES}, not {self.omega_d_source!r}")
        if not self.Ts > 0:
            raise PlantConfigError("Ts must be positive")

    # -- from and to plain data (files, command lines, the wire) ---------------------------------
    @classmethod
    def from_dict(cls, data: dict, base: PlantConfig | None = None) -> PlantConfig:
        """`base` (default: the paper's plant) with the values of `data` (nested dicts for the
        sections, e.g. ``{"rotor_limits": True, "environment": {"wind_speed": 5}}``), every one
        checked; `PlantConfigError` names the first bad field."""
        return _from_dict(cls, data, base if base is not None else cls(), "")

    def to_dict(self) -> dict:
        """Plain data (JSON-able; inf as the string "inf"), every field, `from_dict`'s inverse."""
        return _to_dict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str) -> PlantConfig:
        """The configuration of `to_json` text, checked as `from_dict` checks."""
        try:
            data = json.loads(text)
        except (ValueError, RecursionError) as e:
            raise PlantConfigError(f"plant configuration is not JSON: {e}") from None
        return cls.from_dict(data)

    def describe(self) -> str:
        """One line for people: the world in the words of the options."""
        limits = f"rotor limits {self.omega_max:g} rad/s" if self.rotor_limits else "no rotor limits"
        env = self.environment
        parts = [limits]
        if env.windy:
            parts.append(f"wind {env.wind_speed:g} m/s from {env.wind_dir_deg:g} deg"
                         + (f" ({env.wind_dir_z_deg:g} deg up)" if env.wind_dir_z_deg else "")
                         + (f", Dryden turbulence W20 {env.turbulence:.3g} m/s" if env.turbulence else "")
                         + (f", {len(env.gusts)} gust(s)" if env.gusts else ""))
        if self.heading_deg != HEADING_EAST_DEG:
            parts.append(f"start heading {self.heading_deg:g} deg")
        if self.gnss_satellites != PlantConfig.gnss_satellites:
            fix = "3D fix" if self.gnss_satellites >= GNSS_FIX_SATELLITES else "no fix"
            parts.append(f"GNSS {self.gnss_satellites} satellites at start ({fix})")
        parts.append(f"angle_noise_var {self.angle_noise_var:g}, position_noise_var {self.position_noise_var:g}, "
                     f"velocity_noise_var {self.velocity_noise_var:g}")
        lin, quad = env.drag(TABLE2.m)
        if lin or quad:
            model = "" if env.drag_linear is not None and env.drag_quadratic is not None else f" ({env.drag_model})"
            parts.append(f"drag {lin:g} N/(m/s) + {quad:.2g} N/(m/s)^2{model}")
        return ", ".join(parts)


def vehicle_config(**overrides) -> PlantConfig:
    """The MAVLink vehicle's plant: rotor limits at VEHICLE_OMEGA_MAX unless given (without
    rotor limits: unlimited, the paper's mode), other `PlantConfig` fields as given."""
    rotor_limits = overrides.pop("rotor_limits", True)
    omega_max = overrides.pop("omega_max", None)
    if omega_max is None:
        omega_max = VEHICLE_OMEGA_MAX if rotor_limits else math.inf
    return PlantConfig(rotor_limits=rotor_limits, omega_max=omega_max if rotor_limits else math.inf, **overrides)


# --------------------------------------------------------------------------- generic checks

def _check_number(name: str, f, value) -> float:
    m = f.metadata
    if isinstance(value, str) and value.strip().lower() in ("inf", "infinity"):
        value = math.inf
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise PlantConfigError(f"{name}: expected a number [{m['unit']}], got {value!r}")
    value = float(value)
    if math.isnan(value):
        raise PlantConfigError(f"{name}: not a number")
    lo, hi = m["lo"], m["hi"]
    if value < lo or value > hi or (m["lo_open"] and value == lo) or (math.isinf(value) and not math.isinf(hi)):
        lo_b = "(" if m["lo_open"] else "["
        raise PlantConfigError(f"{name}: {value:g} outside {lo_b}{lo:g}, {hi:g}] {m['unit']}".rstrip())
    return value


def _from_dict(cls, data, base, prefix: str):
    if not isinstance(data, dict):
        raise PlantConfigError(f"{prefix.rstrip('.') or 'plant configuration'}: expected a mapping, got {data!r}")
    known = {f.name: f for f in fields(cls)}
    changes = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        f = known.get(key)
        if f is None:
            raise PlantConfigError(f"{name}: unknown field (known: {', '.join(known)})")
        current = getattr(base, key)
        if is_dataclass(current):
            changes[key] = _from_dict(type(current), value, current, name + ".")
        elif key == "gusts":
            changes[key] = _gusts(name, value)
        elif key == "turbulence" and isinstance(value, str):
            level = TURBULENCE_LEVELS.get(value.strip().lower())
            if level is None:
                raise PlantConfigError(f"{name}: expected W20 [m/s] or one of {', '.join(TURBULENCE_LEVELS)}, "
                                       f"got {value!r}")
            changes[key] = level
        elif f.type in ("bool",):
            if not isinstance(value, bool):
                raise PlantConfigError(f"{name}: expected true or false, got {value!r}")
            changes[key] = value
        elif f.type in ("str",):
            changes[key] = str(value)
        elif value is None and "None" in str(f.type):
            changes[key] = None
        elif f.type in ("int",):
            number = _check_number(name, f, value)
            if number != int(number):
                raise PlantConfigError(f"{name}: expected an integer, got {value!r}")
            changes[key] = int(number)
        else:
            changes[key] = _check_number(name, f, value)
    try:
        return replace(base, **changes)
    except PlantConfigError as e:
        raise PlantConfigError(f"{prefix}{e}") from None


def _gusts(name: str, value) -> tuple:
    if not isinstance(value, (list, tuple)):
        raise PlantConfigError(f"{name}: expected a list of gusts, got {value!r}")
    if len(value) > MAX_GUSTS:
        raise PlantConfigError(f"{name}: at most {MAX_GUSTS} gusts, got {len(value)}")
    return tuple(g if isinstance(g, Gust) else _from_dict(Gust, g, Gust(), f"{name}[{i}].")
                 for i, g in enumerate(value))


def _plain(v):
    if is_dataclass(v):
        return _to_dict(v)
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return v


def _to_dict(obj) -> dict:
    return {f.name: _plain(getattr(obj, f.name)) for f in fields(obj)}


assert all(f.default is not MISSING or f.default_factory is not MISSING for f in fields(PlantConfig))
