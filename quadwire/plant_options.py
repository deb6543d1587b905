"""The plant configuration (`quadwire.plant_config.PlantConfig`) on a command line.

One set of options for every host of the vehicle's plant: `sitl plant`, `sitl up` (which
hands the plant child the configuration it checked, as ``--plant-config JSON``) and the
one-process SITL (`gcs_tools.standalone`). Each option is a field of the configuration;
``--plant-config`` takes the whole of it (a JSON object inline, or a .json / .yaml file of the
same mapping), the single options then override its fields. Every value goes through
`PlantConfig.from_dict`'s checks; a bad one is a usage error naming the option.
"""
from __future__ import annotations

import argparse
import json
import os

from quadwire import cli
from quadwire.plant_config import (
    DRAG_MODELS,
    GNSS_FIX_SATELLITES,
    SIM_PARAMETERS,
    SIM_START_PARAMETERS,
    TURBULENCE_LEVELS,
    VEHICLE_OMEGA_MAX,
    PlantConfig,
    PlantConfigError,
    vehicle_config,
)

__all__ = ["add_world_arguments", "config_from_args", "with_sim_parameters", "MAX_CONFIG_BYTES"]

MAX_CONFIG_BYTES = 64 * 1024
"""Largest --plant-config text or file read [bytes]."""


def _gust(text: str) -> dict:
    parts = text.split(",")
    if not 4 <= len(parts) <= 5:
        raise argparse.ArgumentTypeError(f"{text!r}: expected T_ON,DURATION,SPEED,DIR_DEG[,UP]")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected numbers T_ON,DURATION,SPEED,DIR_DEG[,UP]") from None
    return dict(zip(("t_on", "duration", "speed", "dir_deg", "up"), values))


def _turbulence(text: str):
    if text.strip().lower() in TURBULENCE_LEVELS:
        return text.strip().lower()
    return cli.number(0, 50, unit="m/s")(text)


def add_world_arguments(parser: argparse.ArgumentParser, group_title: str = "plant world") -> None:
    """The plant configuration's options (`config_from_args` reads them)."""
    g = parser.add_argument_group(group_title, "the world the vehicle flies in (quadwire/plant_config.py)")
    g.add_argument("--plant-config", default=None, metavar="JSON|FILE",
                   help="the whole plant configuration: a JSON object, or a .json/.yaml file of it "
                        "(e.g. '{\"environment\": {\"wind_speed\": 5}}'); the options below override it")
    g.add_argument("--no-rotor-limits", action="store_true",
                   help="the paper's plant (no rotor saturation: large additive faults, no motor faults)")
    g.add_argument("--omega-max", type=cli.number(0, 1e5, lo_open=True, unit="rad/s"), default=None, metavar="RAD_S",
                   help=f"rotor speed limit [rad/s] (default {VEHICLE_OMEGA_MAX:g})")
    for name, what in (("angle", "angle measurement [rad^2]"), ("position", "position measurement [m^2]"),
                       ("velocity", "velocity measurement [(m/s)^2]")):
        g.add_argument(f"--{name}-noise-var", type=cli.number(0, 1e3, unit=what.split("[")[1].rstrip("]")),
                       default=None, metavar="VAR", help=f"noise variance of the {what} (default: the plant's)")
    g.add_argument("--wind-speed", type=cli.number(0, 50, unit="m/s"), default=None, metavar="M_S",
                   help="mean wind speed [m/s] (SIM_WIND_SPD; default 0)")
    g.add_argument("--wind-dir", type=cli.number(0, 360, unit="deg"), default=None, metavar="DEG",
                   help="direction the wind comes FROM, clockwise from North [deg] (SIM_WIND_DIR)")
    g.add_argument("--wind-dir-z", type=cli.number(-90, 90, unit="deg"), default=None, metavar="DEG",
                   help="vertical angle of the wind [deg], 90 a pure updraft (SIM_WIND_DIR_Z)")
    g.add_argument("--turbulence", type=_turbulence, default=None, metavar="W20|LEVEL",
                   help="Dryden turbulence (MIL-F-8785C): the wind speed at 6 m that sets its intensity [m/s], "
                        "or light / moderate / severe (15 / 30 / 45 kt) (SIM_WIND_TURB; default 0: none)")
    g.add_argument("--turbulence-alt", type=cli.number(3.048, 304.8, unit="m"), default=None, metavar="M",
                   help="altitude the Dryden length scales and intensities are taken at [m] (default 5)")
    g.add_argument("--gust", type=_gust, action="append", default=None, metavar="T_ON,DUR,SPEED,DIR[,UP]",
                   help="a 1-cosine gust from T_ON [s] lasting DUR [s], peak SPEED [m/s] from DIR [deg], "
                        "peak vertical UP [m/s]; repeatable")
    g.add_argument("--drag-linear", type=cli.number(0, 100, unit="N/(m/s)"), default=None, metavar="K",
                   help="linear body drag [N/(m/s)] (default with wind: the drag model's, 0.27 N/(m/s) per kg "
                        "measured, Faessler et al. 2018)")
    g.add_argument("--drag-quadratic", type=cli.number(0, 100, unit="N/(m/s)^2"), default=None, metavar="K",
                   help="quadratic body drag [N/(m/s)^2] (default with wind: the drag model's, 0.5 rho C_D A = "
                        "0.0061 measured)")
    g.add_argument("--drag-model", choices=DRAG_MODELS, default=None,
                   help="drag defaults with wind: measured (rotor drag of Faessler et al. 2018 and the airframe's "
                        "C_D A, the default) or sih (PX4 SIH's 1 N/(m/s) per kg, no quadratic term)")
    g.add_argument("--heading-deg", "--yaw-deg", dest="heading_deg", type=cli.number(0, 360, unit="deg"), default=None,
                   metavar="DEG", help="start heading of the vehicle, clockwise from North [deg] (default 90: "
                                       "facing East; PX4 SITL's PX4_HOME_YAW)")
    g.add_argument("--gps-used", type=cli.integer(0, 50), default=None, metavar="N",
                   help=f"GNSS satellites used at the start (SIM_GPS_USED, PX4 SIH's; default 10; below "
                        f"{GNSS_FIX_SATELLITES}: no fix; SIM_GPS_USED changes it in flight)")


def _read_config_text(text: str) -> dict:
    """--plant-config: inline JSON, or a JSON / YAML file."""
    if text.lstrip().startswith("{"):
        raw = text
        where = "--plant-config"
    else:
        where = text
        if not os.path.isfile(text):
            raise PlantConfigError(f"--plant-config: {text!r} is neither a JSON object nor a readable file")
        if os.path.getsize(text) > MAX_CONFIG_BYTES:
            raise PlantConfigError(f"--plant-config: {text!r} is larger than {MAX_CONFIG_BYTES} bytes")
        with open(text, encoding="utf-8") as f:
            raw = f.read()
    if len(raw) > MAX_CONFIG_BYTES:
        raise PlantConfigError(f"{where}: longer than {MAX_CONFIG_BYTES} bytes")
    try:
        if where.endswith((".yaml", ".yml")):
            import yaml
            data = yaml.safe_load(raw)
        else:
            data = json.loads(raw)
    except Exception as e:  # noqa: BLE001 - any parser error is the file's fault
        raise PlantConfigError(f"{where}: not valid {'YAML' if where.endswith(('.yaml', '.yml')) else 'JSON'}: {e}") \
            from None
    if not isinstance(data, dict):
        raise PlantConfigError(f"{where}: expected a mapping of plant configuration fields")
    return data


def options_dict(args) -> dict:
    """The plant configuration fields the single options set (nested like `PlantConfig.to_dict`)."""
    out: dict = {}
    if getattr(args, "no_rotor_limits", False):
        out["rotor_limits"] = False
    if getattr(args, "omega_max", None) is not None:
        out["omega_max"] = args.omega_max
    for name in ("angle", "position", "velocity"):
        v = getattr(args, f"{name}_noise_var", None)
        if v is not None:
            out[f"{name}_noise_var"] = float(v)
    if getattr(args, "heading_deg", None) is not None:
        out["heading_deg"] = float(args.heading_deg)
    if getattr(args, "gps_used", None) is not None:
        out["gnss_satellites"] = int(args.gps_used)
    env = {}
    for opt, key in (("wind_speed", "wind_speed"), ("wind_dir", "wind_dir_deg"), ("wind_dir_z", "wind_dir_z_deg"),
                     ("turbulence", "turbulence"), ("turbulence_alt", "turbulence_alt"),
                     ("gust", "gusts"), ("drag_linear", "drag_linear"), ("drag_quadratic", "drag_quadratic"),
                     ("drag_model", "drag_model")):
        v = getattr(args, opt, None)
        if v is not None:
            env[key] = v
    if env:
        out["environment"] = env
    return out


def config_from_args(args, base: PlantConfig | None = None, sim_parameters: dict | None = None) -> PlantConfig:
    """The plant configuration of the command line: `base` (default: the vehicle's,
    `vehicle_config()`), then ``--plant-config``, then ArduPilot's SIM_* parameters given
    (`sim_parameters`, name -> value, e.g. from ``--param``), then the single options.

    Raises
    ------
    PlantConfigError
        A value out of range, an unknown field, an unreadable --plant-config: the message names it.
    """
    config = base if base is not None else vehicle_config()
    text = getattr(args, "plant_config", None)
    if text:
        data = _read_config_text(text)
        if data.get("rotor_limits") is False and "omega_max" not in data:
            data["omega_max"] = "inf"
        config = PlantConfig.from_dict(data, config)
    if sim_parameters:
        config = with_sim_parameters(config, sim_parameters)
    options = options_dict(args)
    if options.get("rotor_limits") is False and "omega_max" not in options:
        options["omega_max"] = "inf"  # the paper's mode: unlimited rotors
    return PlantConfig.from_dict(options, config)


def with_sim_parameters(config: PlantConfig, values: dict) -> PlantConfig:
    """`config` with the environment fields of the ArduPilot SIM_* parameters in `values` and
    the start fields of PX4 SIH's (SIM_GPS_USED) (name -> value; other names are ignored)."""
    data: dict = {SIM_START_PARAMETERS[name]: v for name, v in values.items() if name in SIM_START_PARAMETERS}
    env = {SIM_PARAMETERS[name]: float(v) for name, v in values.items() if name in SIM_PARAMETERS}
    if env:
        data["environment"] = env
    return PlantConfig.from_dict(data, config) if data else config
