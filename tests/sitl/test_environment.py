"""The environment in the plant (sitl/environment.py) against closed forms: drift under a constant
wind with drag and no control, the Dryden filters' variances and correlations (MIL-F-8785C), the
1-cosine gust, the wind directions, and bit-reproducibility for a seed; and the one plant
configuration (quadwire/plant_config.py) with its checks and its wire form."""
import math

import numpy as np
import pytest
from scipy.linalg import solve_discrete_lyapunov

from quadwire import wire
from quadwire.airframe import TABLE2
from quadwire.plant_config import (
    AIR_DENSITY,
    DRAG_CDA,
    DRAG_PER_KG,
    SIH_DRAG_PER_KG,
    Environment,
    Gust,
    PlantConfig,
    PlantConfigError,
    vehicle_config,
)
from sitl.environment import (
    ENV_MEMORY,
    FT,
    EnvironmentModel,
    dryden_parameters,
    sample_air,
)
from sitl.plant import Plant

HOVER = np.array([TABLE2.m * TABLE2.g, 0.0, 0.0, 0.0])
AT_10M = [0.0, 0.0, 10.0] + [0.0] * 9


def _fly(config, n, seed=0):
    plant = Plant(config=config, seed=seed, initial_state=AT_10M)
    vel = np.empty((n, 3))
    for k in range(n):
        plant.step(HOVER)
        vel[k] = plant.state[3:6]
    return plant, vel


def test_linear_drag_drift_is_the_first_order_closed_form():
    # Wind 5 m/s from the North: the air moves South (-y). Level, thrust = weight, no control:
    # v' = -(k/m)(v - w), Euler at Ts: v_n = w (1 - (1 - Ts k/m)^n); continuous: w (1 - e^{-k t/m}).
    config = PlantConfig.from_dict({"environment": {"wind_speed": 5.0, "wind_dir_deg": 0.0, "drag_model": "sih"}})
    k_lin = SIH_DRAG_PER_KG * TABLE2.m
    assert config.environment.drag(TABLE2.m) == (k_lin, 0.0)
    plant, vel = _fly(config, 8000)
    n = np.arange(1, 8001)
    assert np.allclose(vel[:, 1], -5.0 * (1.0 - (1.0 - 1e-3 * k_lin / TABLE2.m) ** n), rtol=0, atol=1e-12)
    assert np.allclose(vel[:, 1], -5.0 * (1.0 - np.exp(-k_lin / TABLE2.m * n * 1e-3)), atol=2e-3)
    assert np.abs(vel[:, [0, 2]]).max() < 1e-12 and abs(plant.state[2] - 10.0) < 1e-9
    assert vel[-1, 1] == pytest.approx(-5.0, abs=2e-3)  # steady drift speed: the wind's


def test_the_default_drag_with_wind_is_the_measured_one_and_none_in_still_air():
    # Faessler et al. 2018's rotor drag (0.27 1/s) and 0.5 rho C_D A; the steady tilt at hover
    # in a wind V is atan((k_lin V + k_quad V^2) / (m g)): 9.6 deg at 5 m/s, 21.8 at 10 m/s.
    env = PlantConfig.from_dict({"environment": {"wind_speed": 5.0}}).environment
    k_lin, k_quad = env.drag(TABLE2.m)
    assert (k_lin, k_quad) == (DRAG_PER_KG * TABLE2.m, 0.5 * AIR_DENSITY * DRAG_CDA) == (0.135, 0.006125)
    tilt = [math.degrees(math.atan((k_lin * v + k_quad * v * v) / (TABLE2.m * TABLE2.g))) for v in (5.0, 10.0)]
    assert tilt == pytest.approx([9.58, 21.81], abs=0.01)
    assert Environment().drag(TABLE2.m) == (0.0, 0.0) and not Environment().active(TABLE2.m)
    sih = PlantConfig.from_dict({"environment": {"turbulence": "light", "drag_model": "sih"}}).environment
    assert sih.drag(TABLE2.m) == (SIH_DRAG_PER_KG * TABLE2.m, 0.0)
    given = Environment(wind_speed=5.0, drag_linear=0.2, drag_quadratic=0.0)
    assert given.drag(TABLE2.m) == (0.2, 0.0)
    with pytest.raises(PlantConfigError, match="environment.drag_model"):
        PlantConfig.from_dict({"environment": {"drag_model": "gazebo"}})


def test_quadratic_drag_drift_is_the_hyperbolic_closed_form():
    # u = w - v, u' = -(c/m) |u| u  ->  u(t) = u0 / (1 + c u0 t / m); wind 8 m/s from the East (-x).
    c = 0.05
    config = PlantConfig.from_dict({"environment": {"wind_speed": 8.0, "wind_dir_deg": 90.0, "drag_linear": 0.0,
                                                    "drag_quadratic": c}})
    _plant, vel = _fly(config, 20000)
    t = np.arange(1, 20001) * 1e-3
    u = 8.0 / (1.0 + c * 8.0 * t / TABLE2.m)
    assert np.allclose(-8.0 - vel[:, 0], -u, atol=5e-3)


def test_directions_follow_ardupilot():
    for frm, up, expected in ((0.0, 0.0, (0, -1, 0)), (90.0, 0.0, (-1, 0, 0)), (180.0, 0.0, (0, 1, 0)),
                              (45.0, 90.0, (0, 0, 1)), (270.0, 30.0, (math.cos(math.pi / 6), 0, 0.5))):
        plant = Plant(config=PlantConfig(environment=Environment(wind_speed=2.0, wind_dir_deg=frm,
                                                                 wind_dir_z_deg=up)))
        assert np.allclose(plant.air_velocity, 2.0 * np.array(expected), atol=1e-12), (frm, up)


def test_one_minus_cosine_gust():
    gust = Gust(t_on=1.0, duration=2.0, speed=6.0, dir_deg=180.0, up=-1.0)
    model = EnvironmentModel(Environment(gusts=(gust,), drag_linear=0.0), TABLE2.m, 1e-3, 0)
    air = sample_air(model.memory, 0, 4000, 1e-3, np.zeros((4000, 3)))
    t = np.arange(4000) * 1e-3
    shape = np.where((t >= 1.0) & (t <= 3.0), 0.5 * (1 - np.cos(2 * np.pi * (t - 1.0) / 2.0)), 0.0)
    assert np.allclose(air[:, 1], 6.0 * shape, atol=1e-12)  # from the South: blows North (+y)
    assert np.allclose(air[:, 2], -1.0 * shape, atol=1e-12) and np.abs(air[:, 0]).max() < 1e-12
    assert air[2000, 1] == pytest.approx(6.0)


def test_dryden_scales_are_mil_f_8785c_low_altitude():
    s_uv, s_w, L_uv, L_w = dryden_parameters(15.0, 30 * FT)  # W20 15 m/s at 30 ft
    base = 0.177 + 0.000823 * 30
    assert s_w == pytest.approx(1.5) and s_uv == pytest.approx(1.5 / base ** 0.4)
    assert L_w == pytest.approx(30 * FT) and L_uv == pytest.approx(30 / base ** 1.2 * FT)
    assert dryden_parameters(15.0, 0.5)[3] == pytest.approx(10 * FT)  # below 10 ft: 10 ft


def test_dryden_filters_have_the_spec_correlations_exactly():
    # The exact discretisation: the sampled process's stationary variance is sigma^2 and its lag-j
    # correlation (1 - xi/(2L)) e^{-xi/L}, xi = V j Ts, at every lag (eq. D4), to rounding.
    Ts, V = 1e-3, 5.0
    model = EnvironmentModel(Environment(wind_speed=V, turbulence=12.0), TABLE2.m, Ts, 0)
    f = model.memory[0]["filt_v"]
    Phi = np.array(f["phi"])
    L = np.array([[f["chol"][0], 0.0], [f["chol"][1], f["chol"][2]]])
    C = np.array(f["c"])
    P = solve_discrete_lyapunov(Phi, L @ L.T)
    sigma, length = model.sigma[1], model.length[1]
    assert C @ P @ C == pytest.approx(sigma ** 2, rel=1e-9)
    Pj = P.copy()
    for j in range(1, 20001):
        Pj = Phi @ Pj
        if j % 2500 == 0:
            xi = V * j * Ts
            assert C @ Pj @ C / sigma ** 2 == pytest.approx((1 - xi / (2 * length)) * math.exp(-xi / length),
                                                             abs=1e-9), j


def test_dryden_long_run_variance_and_correlation():
    # A long seeded run (2e6 steps of 10 ms, ~5000 correlation times): the sample standard
    # deviations within 5 % of (D1), the lag correlations within 0.04 of (D3, D4).
    Ts, V = 0.01, 20.0
    env = Environment(wind_speed=V, wind_dir_deg=30.0, turbulence=10.0, turbulence_alt=10.0, drag_linear=0.0)
    model = EnvironmentModel(env, TABLE2.m, Ts, 7)
    air = sample_air(model.memory, 0, 2_000_000, Ts, np.zeros((2_000_000, 3)))
    frm = math.radians(30.0)
    u_axis = np.array([-math.sin(frm), -math.cos(frm)])
    v_axis = np.array([-u_axis[1], u_axis[0]])
    gust = air - air.mean(0)
    comps = (gust[:, :2] @ u_axis, gust[:, :2] @ v_axis, gust[:, 2])
    assert np.allclose(air.mean(0), [-V * math.sin(frm), -V * math.cos(frm), 0.0], atol=0.1)
    for comp, sigma, length, second in zip(comps, model.sigma, model.length, (False, True, True)):
        assert comp.std() == pytest.approx(sigma, rel=0.05)
        lag = int(round(length / V / Ts))  # xi = L
        rho = np.dot(comp[:-lag], comp[lag:]) / (len(comp) - lag) / comp.var()
        expected = 0.5 * math.exp(-1.0) if second else math.exp(-1.0)
        assert rho == pytest.approx(expected, abs=0.04)


def test_turbulence_is_bit_reproducible_for_a_seed():
    config = PlantConfig.from_dict({"environment": {"wind_speed": 5.0, "turbulence": "moderate",
                                                    "gusts": [{"t_on": 0.5, "speed": 3.0}]}})
    a, va = _fly(config, 3000, seed=11)
    b, vb = _fly(config, 3000, seed=11)
    _c, vc = _fly(config, 3000, seed=12)
    assert va.tobytes() == vb.tobytes() and a.state.tobytes() == b.state.tobytes()
    assert np.abs(va - vc).max() > 1e-3  # another seed, another turbulence


def test_still_air_is_the_papers_plant():
    assert not vehicle_config().environment.active(TABLE2.m)
    assert Plant().environment.memory.tobytes() == bytes(ENV_MEMORY.itemsize)  # nothing on: the old path


def test_config_checks_and_round_trips():
    c = PlantConfig.from_dict({"rotor_limits": True, "omega_max": 900,
                               "environment": {"wind_speed": 7, "turbulence": "light", "gusts": [{"speed": 2}]}})
    assert PlantConfig.from_json(c.to_json()) == c
    assert PlantConfig.from_json(vehicle_config().to_json()) == vehicle_config()  # inf omega_max? no: 1000
    assert PlantConfig.from_json(PlantConfig().to_json()) == PlantConfig()     # omega_max inf
    for bad, says in (({"environment": {"wind_speed": 60}}, "environment.wind_speed: 60 outside"),
                      ({"environment": {"wind_sped": 5}}, "environment.wind_sped: unknown field"),
                      ({"environment": {"turbulence": "stormy"}}, "light, moderate, severe"),
                      ({"environment": {"gusts": [{"duration": 0}]}}, "gusts[0].duration"),
                      ({"rotor_limits": "yes"}, "rotor_limits: expected true or false"),
                      ({"omega_max": float("nan")}, "omega_max: not a number")):
        with pytest.raises(PlantConfigError, match=says.replace("[", r"\[").replace("(", r"\(")):
            PlantConfig.from_dict(bad)


def test_the_handshake_status_carries_the_world():
    world = PlantConfig.from_dict({"environment": {"wind_speed": 5, "turbulence": 3}}).to_json()
    st = wire.Status(wire.Source.PLANT, wire.State.HANDSHAKE, 7, text="offering a run", world=world)
    back = wire.decode_status(wire.encode_status(st))
    assert back == st and PlantConfig.from_json(back.world).environment.turbulence == 3.0
    assert wire.decode_status(wire.encode_status(wire.Status(wire.Source.FC, wire.State.READY))).world == ""


def test_the_still_air_step_is_the_plant_step_to_the_bit_and_refuses_wind():
    from sitl.plant import still_air_step
    a, b = Plant(seed=1), Plant(seed=1)
    command = np.array([1.02 * TABLE2.m * TABLE2.g, 0.01, -0.02, 0.003])
    for _ in range(200):
        a.step(command)
        still_air_step(b.memory, command, b.k)
        b.k += 1
    assert a.memory.tobytes() == b.memory.tobytes()
    windy = Plant(config=PlantConfig(environment=Environment(wind_speed=2.0)))
    with pytest.raises(ValueError, match="environment is on"):
        still_air_step(windy.memory, command, 0)
