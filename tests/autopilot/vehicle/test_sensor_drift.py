"""FAILURE_TYPE_DRIFT (8) against a hovering vehicle, per sensor, on the exact state (QP_NAV_SRC 0)
and on the navigation EKF (1), lockstep (`make_simulation`): MAV_CMD_INJECT_FAILURE is
ACCEPTED, the sensor's reading moves by the closed form of `sitl.sensors.DRIFT_RATE` over the
20 s of PX4's test_hold_altitude_through_imu_failure (seen in the vehicle's own HIGHRES_IMU,
SCALED_PRESSURE and GPS_RAW_INT), the vehicle holds its altitude within that test's 1 m, and the
EKF's innovation checks reject and report what PX4's EKF2 would: the drifting baro (SYS_STATUS
health, ESTIMATOR_STATUS's height test ratio); a GNSS fix drifting with a consistent velocity
passes them (PX4's as well), so on the EKF the vehicle follows it.

One vehicle per navigation source takes the drifts in turn (gyro, accel, mag, baro, GNSS:
20 s each, cleared, 8 s to settle) and records what the tests assert."""
from __future__ import annotations

import math

import numpy as np
import pytest
from mavlink_helpers import Driver, hover

from autopilot.estimation.ekf import X_BG
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.parameters import ParameterRegistry
from gcs_tools.fault_delay import TUNING_3
from quadwire.wire import SensorFailure
from sitl.sensors import DRIFT_RATE, SensorConfig, isa_pressure_gradient

DRIFT = int(SensorFailure.DRIFT)
DURATION_S, SETTLE_S, ALT = 20.0, 8.0, 10.0
UNITS = ("gyro", "accel", "mag", "baro", "gps")
BARO = M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE


def _readings(d, window_s=3.0):
    """The vehicle's own readings averaged over the last `window_s` (the vehicle's motion in hover
    averages out): HIGHRES_IMU's gyro [rad/s], accel [m/s^2], mag [gauss] (FRD), SCALED_PRESSURE
    [hPa], GPS_RAW_INT's latitude [deg]."""
    t_us = d.t * 1e6 - window_s * 1e6

    def mean(name, fields, scale=1.0, stamp="time_usec"):
        rows = [[getattr(m, f) for f in fields] for m in d.of_type(name)
                if (getattr(m, stamp) * (1e3 if stamp == "time_boot_ms" else 1.0)) >= t_us]
        return np.mean(rows, axis=0) * scale

    return {"gyro": mean("HIGHRES_IMU", ("xgyro", "ygyro", "zgyro")),
            "accel": mean("HIGHRES_IMU", ("xacc", "yacc", "zacc")),
            "mag": mean("HIGHRES_IMU", ("xmag", "ymag", "zmag")),
            "baro": mean("SCALED_PRESSURE", ("press_abs",), stamp="time_boot_ms"),
            "gps": mean("GPS_RAW_INT", ("lat",), 1e-7)}


def _fly(nav: int, tuning: dict) -> dict:
    d = Driver(params={"SYS_FAILURE_EN": 1, "QP_NAV_SRC": nav, **tuning})
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ESTIMATOR_STATUS, 1e5)
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_SCALED_PRESSURE, 1e5)
    hover(d, ALT)
    d.run(5.0)
    out = {}
    for i, name in enumerate(UNITS):
        x = d.sim.plant.state
        z0, p0 = float(x[2]), x[:2].copy()
        before = _readings(d)
        ack = d.command(M.MAV_CMD_INJECT_FAILURE, i, DRIFT, 1)[0]
        t_on = d.t
        dz, dn, rejected, ratios, health = [], [], 0, np.zeros(4), ~0
        for _ in range(int(DURATION_S / 0.1)):
            d.run(0.1)
            x = d.sim.plant.state
            dz.append(x[2] - z0)
            dn.append(x[1] - p0[1])
            rejected |= d.vehicle.status.estimate_validity.rejected_sensors
            es = d.of_type("ESTIMATOR_STATUS")[-1]
            ratios = np.maximum(ratios, [es.vel_ratio, es.pos_horiz_ratio, es.pos_vert_ratio, es.mag_ratio])
            health &= d.of_type("SYS_STATUS")[-1].onboard_control_sensors_health if d.of_type("SYS_STATUS") else ~0
        drifted, t_drift = _readings(d), d.t - t_on
        gyro_bias = d.vehicle.navigation.ekf.x[X_BG:X_BG + 3].copy()   # the EKF's, FRD, at the drift's end
        d.command(M.MAV_CMD_INJECT_FAILURE, i, SensorFailure.OK, 1)
        d.run(SETTLE_S)
        out[name] = dict(ack=ack.result, dz=np.array(dz), dn=np.array(dn), rejected=rejected, ratios=ratios,
                         health=health, change=drifted[name] - before[name], t=t_drift,
                         settled_dz=float(d.sim.plant.state[2] - z0), texts=d.texts(),
                         gyro_bias=gyro_bias)
    out["armed"] = d.vehicle.armed
    return out


_FLIGHTS: dict[tuple, dict] = {}
TUNED = ("QP_TUNING", "QP_ATT_SRC", "MPC_Z_P")


def flight(nav: int, tuning: dict | None = None) -> dict:
    """The drift sequence flown with QP_NAV_SRC `nav` and the parameter overrides `tuning`
    (None: the defaults), once per test session and vehicle (the values of TUNED it flies: so
    `TUNING_3` and the defaults are one flight once the defaults are TUNING_3)."""
    tuning = dict(tuning or {})
    registry = ParameterRegistry(overrides=tuning)
    key = (nav, *(registry[name] for name in TUNED))
    if key not in _FLIGHTS:
        _FLIGHTS[key] = _fly(nav, tuning)
    return _FLIGHTS[key]


@pytest.fixture(params=[pytest.param(0, marks=pytest.mark.slow), 1], ids=["exact_state", "ekf"])
def flown(request):
    return request.param, flight(request.param)


BARO_SINK_M = 3.5
"""On the EKF, how far the vehicle may sink while the baro drifts (measured 2.43 m): until its
height innovation passes the 5-sigma gate (EKF2_BARO_GATE x EKF2_BARO_NOISE, 17.5 m) the
estimate follows the drift in the ratio of the baro's and the GNSS height's variances, and
the vehicle descends by what the estimate climbed; once rejected it holds on the GNSS height."""


@pytest.mark.parametrize("unit", UNITS)
def test_drift_is_accepted_and_the_altitude_held(flown, unit):
    """PX4's test: altitude within 1 m of the hover through the drift and its clearing (the baro
    on the EKF: BARO_SINK_M)."""
    nav, r = flown
    u = r[unit]
    assert u["ack"] == M.MAV_RESULT_ACCEPTED
    assert f"Failure: {unit} drift at t=" in " ".join(u["texts"])
    bound = BARO_SINK_M if (nav, unit) == (1, "baro") else 1.0
    assert np.abs(u["dz"]).max() < bound, (nav, unit, np.abs(u["dz"]).max())
    assert abs(u["settled_dz"]) < 1.0
    assert r["armed"]


@pytest.mark.parametrize("unit", UNITS)
def test_the_vehicle_reports_the_drifting_reading(flown, unit):
    """The change of the vehicle's own reading (3 s means before the onset and at the end of the
    20 s) is the closed form rate x (t - 1.5 s), the drift at the window's middle, with the
    noise and the vehicle's motion on top: the gyro's yaw rate [rad/s] and the accelerometer's
    vertical axis [m/s^2] (the axes the hover leaves alone; HIGHRES_IMU is FRD, so -b), the mag
    [gauss] on every axis, the pressure [hPa] falling at 5 m/s of ISA height, and the GNSS fix
    running North of the vehicle at 0.5 m/s (0.1 s latency)."""
    _nav, r = flown
    u = r[unit]
    t = u["t"] - 1.5
    rate = DRIFT_RATE[UNITS.index(unit)]
    if unit == "gyro":
        assert u["change"][2] == pytest.approx(-rate * t, abs=0.005)          # -0.0185 rad/s
    elif unit == "accel":
        assert u["change"][2] == pytest.approx(-rate * t, abs=0.025)          # -0.056 m/s^2
    elif unit == "mag":
        np.testing.assert_allclose(u["change"], rate * t * np.array([1.0, -1.0, -1.0]), atol=0.015)
    elif unit == "baro":
        hpa = rate * isa_pressure_gradient(SensorConfig().origin_alt_m) * t / 100.0
        assert u["change"][0] == pytest.approx(-hpa, abs=0.3)                  # -10.6 hPa
    else:
        north_m = u["change"][0] * math.pi / 180.0 * 6371000.0
        assert north_m - u["dn"][-30:].mean() == pytest.approx(rate * (t - 0.1), abs=0.5)   # 9.2 m


@pytest.mark.slow
def test_on_the_exact_state_no_drift_moves_the_vehicle():
    """QP_NAV_SRC 0: the outer loops fly the plant's exact state, the inner loop the paper's
    angles; no raw sensor is flown on, so no drift moves the vehicle (and none is reported:
    the estimate flown on is exact)."""
    r = flight(0)
    for unit in UNITS:
        assert np.abs(r[unit]["dz"]).max() < 0.1 and np.abs(r[unit]["dn"]).max() < 0.1, unit
        assert r[unit]["rejected"] == 0


def test_on_the_ekf_the_baro_drift_is_rejected_and_reported():
    """QP_NAV_SRC 1, EKF2_HGT_REF 0 (baro): the baro's height innovation grows past its 5-sigma
    gate within seconds (5 m/s against the GNSS height), the EKF stops fusing it, SYS_STATUS
    reports the baro unhealthy and ESTIMATOR_STATUS a height test ratio above 1 (EKF2's: rejected)."""
    r = flight(1)
    u = r["baro"]
    assert u["rejected"] & BARO and u["ratios"][2] > 1.0
    assert not u["health"] & BARO
    for unit in ("gyro", "accel", "mag", "gps"):
        assert not r[unit]["rejected"] & BARO


def test_on_the_ekf_imu_and_mag_drifts_pass_and_the_position_holds():
    """QP_NAV_SRC 1: the EKF follows the gyro, accelerometer and mag drifts within its gates
    (their biases, its heading), nothing is rejected and the vehicle holds its position within 2 m."""
    r = flight(1)
    for unit in ("gyro", "accel", "mag"):
        assert r[unit]["rejected"] == 0 and r[unit]["ratios"].max() < 1.0, (unit, r[unit]["ratios"])
        assert np.abs(r[unit]["dn"]).max() < 2.0, unit


def test_on_the_ekf_a_gnss_drift_passes_the_checks_and_the_vehicle_follows_it():
    """QP_NAV_SRC 1: a fix drifting at 0.5 m/s with a consistent velocity passes EKF2's
    innovation checks (PX4's too): the vehicle holds the drifting position, so it flies South at
    about 0.5 m/s (10 m in the 20 s), its altitude held."""
    r = flight(1)
    u = r["gps"]
    assert u["rejected"] == 0
    assert u["dn"][-1] == pytest.approx(-0.5 * u["t"], abs=1.5)


def test_on_the_ekf_tuning_3_learns_a_drifting_gyro_and_judges_it_clean():
    """Issue 22's vehicle (`TUNING_3`: QP_TUNING 3 on the attitude filter), the gyro drift on the
    EKF. Before the output's fix corrections were spread (`Navigation.smooths_output`), each GNSS
    fix stepped the outer loop's angle set-points (0.012 rad in hover, 0.04 rad late in the
    drift, the EKF's tilt error growing), QP_TUNING 3's stiff inner loop asked up to 14 N m of
    the rotors' 2.9 at each, the body rates alternated from window to window (0.04 rad/s shown
    in hover, 0.15 in the drift: VIB_NOISY x EKF2_GYR_NOISE is 0.075), so the EKF judged the gyro
    noisy (SYS_STATUS gyro unhealthy: rejected 1) and froze its bias states at the turn-on bias
    (-0.0019, -0.0027, -0.0007 rad/s FRD 1 s before the drift's end, the truth +0.017, -0.021,
    -0.020), a drift never learnt. Now it is judged clean and learns the drift as today's default
    vehicle does: at the drift's end +0.0042, -0.0084, -0.0048 (QP_TUNING 1: +0.0018, -0.0062,
    -0.0050); the largest test ratio 0.16 (velocity; QP_TUNING 1 0.08), 0.64 m North at most."""
    r = flight(1, TUNING_3)
    for unit in ("gyro", "accel", "mag", "gps"):
        assert r[unit]["rejected"] == 0 and r[unit]["ratios"].max() < 1.0, (unit, r[unit]["ratios"])
    b = r["gyro"]["gyro_bias"]     # FRD, at the drift's end: the drift +rate t on FLU x, y, z
    assert b[0] > 0.002 and b[1] < -0.005 and b[2] < -0.003, b
    for unit in ("gyro", "accel", "mag"):
        assert np.abs(r[unit]["dn"]).max() < 2.0, unit
    assert r["gps"]["dn"][-1] == pytest.approx(-0.5 * r["gps"]["t"], abs=1.5)
    assert r["armed"]
