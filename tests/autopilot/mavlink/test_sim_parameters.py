"""ArduPilot's SIM_WIND_* parameters (issue 21): given at start they set the plant's wind (the one
configuration, `quadwire.plant_config`); in flight they say the plant's world and a PARAM_SET is
refused with a STATUSTEXT naming where the world is set (the world is fixed when the plant starts)."""
import sys
from pathlib import Path

import numpy as np

from autopilot import parameters as P
from autopilot.mavlink.dialect import mavlink2 as M
from quadwire.plant_config import PlantConfig, vehicle_config

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "helpers"))
from mavlink_helpers import Driver  # noqa: E402


def test_sim_parameters_given_at_start_set_the_plants_wind():
    d = Driver({"SIM_WIND_SPD": 6.0, "SIM_WIND_DIR": 90.0, "SIM_WIND_TURB": 0.0})
    env = d.sim.plant.config.environment
    assert (env.wind_speed, env.wind_dir_deg) == (6.0, 90.0)
    assert np.allclose(d.sim.plant.air_velocity, [-6.0, 0.0, 0.0])  # from the East: blowing West
    assert d.vehicle.world == d.sim.plant.config


def test_the_world_of_the_host_shows_in_the_parameters_and_a_param_set_is_refused():
    world = PlantConfig.from_dict({"environment": {"wind_speed": 4.0, "wind_dir_deg": 180.0, "turbulence": "light"}},
                                  vehicle_config())
    d = Driver(config=world)
    p = d.vehicle.params
    assert p[P.SIM_WIND_SPD] == 4.0 and p[P.SIM_WIND_DIR] == 180.0
    assert abs(p[P.SIM_WIND_TURB] - 15 * 0.514444) < 1e-5
    d.run(0.2)
    d.out.clear()
    replies = d.send(M.MAVLink_param_set_message(1, 1, b"SIM_WIND_SPD", 9.0, M.MAV_PARAM_TYPE_REAL32))
    values = [m for m in replies if m.get_type() == "PARAM_VALUE"]
    texts = [m.text for m in replies if m.get_type() == "STATUSTEXT"]
    assert values and values[0].param_value == 4.0            # the old value, as PX4 answers a refusal
    assert any("SIM_WIND_SPD is read-only" in t for t in texts), texts
    assert d.sim.plant.config.environment.wind_speed == 4.0 and p[P.SIM_WIND_SPD] == 4.0
