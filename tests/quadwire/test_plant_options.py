"""The plant configuration on a command line (quadwire/plant_options.py): the same options for
`sitl plant`, `sitl up` and the one-process SITL; --plant-config, SIM_* parameters and single
options in that order; every bad value refused naming the option or field."""
import argparse
import json

import pytest

from quadwire import cli
from quadwire.plant_config import TURBULENCE_LEVELS, VEHICLE_OMEGA_MAX, PlantConfig, PlantConfigError
from quadwire.plant_options import add_world_arguments, config_from_args


def _args(*argv):
    p = cli.ArgumentParser(prog="t")
    add_world_arguments(p)
    return p.parse_args(list(argv))


def test_defaults_are_the_vehicles_still_air():
    c = config_from_args(_args())
    assert c.rotor_limits and c.omega_max == VEHICLE_OMEGA_MAX and not c.environment.windy


def test_options_set_the_environment():
    c = config_from_args(_args("--wind-speed", "5", "--wind-dir", "270", "--turbulence", "moderate",
                               "--gust", "20,3,4,270", "--gust", "30,2,1,90,-0.5", "--drag-quadratic", "0.01"))
    e = c.environment
    assert (e.wind_speed, e.wind_dir_deg, e.turbulence) == (5.0, 270.0, TURBULENCE_LEVELS["moderate"])
    gusts = [(g.t_on, g.duration, g.speed, g.dir_deg, g.up) for g in e.gusts]
    assert gusts == [(20, 3, 4, 270, 0), (30, 2, 1, 90, -0.5)]
    assert e.drag_quadratic == 0.01 and e.drag_linear is None and e.drag_model == "measured"
    assert config_from_args(_args("--wind-speed", "5", "--drag-model", "sih")).environment.drag(0.5) == (0.5, 0.0)


def test_order_plant_config_then_sim_parameters_then_options(tmp_path):
    f = tmp_path / "world.yaml"
    f.write_text("environment: {wind_speed: 3, wind_dir_deg: 10}\nposition_noise_var: 0.01\n")
    c = config_from_args(_args("--plant-config", str(f), "--wind-dir", "45"), sim_parameters={"SIM_WIND_SPD": 7.0})
    assert (c.environment.wind_speed, c.environment.wind_dir_deg, c.position_noise_var) == (7.0, 45.0, 0.01)
    inline = json.dumps({"environment": {"turbulence": 2.0}})
    assert config_from_args(_args("--plant-config", inline)).environment.turbulence == 2.0
    paper = config_from_args(_args("--no-rotor-limits"))
    assert not paper.rotor_limits and paper.omega_max == float("inf")
    assert PlantConfig.from_json(paper.to_json()) == paper


def test_bad_values_are_refused_by_name(tmp_path):
    with pytest.raises(SystemExit):
        _args("--wind-speed", "60")
    with pytest.raises(SystemExit):
        _args("--gust", "1,2")
    with pytest.raises(SystemExit):
        _args("--turbulence", "stormy")
    for text, says in (('{"environment": {"wind_speed": -1}}', "environment.wind_speed"),
                       ('{"wind": 5}', "wind: unknown field"), ("{nope", "not valid JSON"),
                       (str(tmp_path / "missing.yaml"), "neither a JSON object nor a readable file")):
        with pytest.raises(PlantConfigError, match=says):
            config_from_args(_args("--plant-config", text))
    with pytest.raises(argparse.ArgumentTypeError):
        cli.number(0, 50)("nan")


def test_start_heading_and_gnss_satellites():
    """--heading-deg (alias --yaw-deg) and --gps-used, and SIM_GPS_USED among the SIM_* parameters;
    the default heading is East (psi = 0 exactly), and the start psi wraps into (-pi, pi]."""
    import math

    from quadwire.plant_config import HEADING_EAST_DEG, start_psi

    c = config_from_args(_args())
    assert (c.heading_deg, c.gnss_satellites) == (HEADING_EAST_DEG, 10) and start_psi(c.heading_deg) == 0.0
    c = config_from_args(_args("--yaw-deg", "135", "--gps-used", "0"))
    assert (c.heading_deg, c.gnss_satellites) == (135.0, 0)
    assert start_psi(135.0) == pytest.approx(-math.pi / 4) and start_psi(0.0) == pytest.approx(math.pi / 2)
    assert start_psi(270.0) == pytest.approx(math.pi) and start_psi(300.0) == pytest.approx(5 * math.pi / 6)
    assert "start heading 135 deg" in c.describe() and "no fix" in c.describe()
    assert config_from_args(_args(), sim_parameters={"SIM_GPS_USED": 3}).gnss_satellites == 3
    assert config_from_args(_args("--gps-used", "8"), sim_parameters={"SIM_GPS_USED": 3}).gnss_satellites == 8
    assert PlantConfig.from_json(c.to_json()) == c
    for bad in ({"gnss_satellites": 2.5}, {"gnss_satellites": 51}, {"heading_deg": 361}):
        with pytest.raises(PlantConfigError):
            PlantConfig.from_dict(bad)
    with pytest.raises(SystemExit):
        _args("--gps-used", "-1")
