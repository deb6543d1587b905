"""The plant's sensor model (`sitl.sensors`): noise statistics against the configured values,
bias walk growth, GNSS rate and latency, the ISA closed form, frames, and each failure's
effect on the stream. Seeded long runs: every number is reproducible."""
from __future__ import annotations

import math

import numpy as np
import pytest

from quadwire import signals as sig
from quadwire.wire import SensorFailure as F
from quadwire.wire import SensorUnit as U
from sitl.plant import Plant, PlantConfig
from sitl.sensors import (
    DELAYED_S,
    DRIFT_RATE,
    MAG_NED_GAUSS,
    SensorConfig,
    SensorModel,
    isa_pressure,
    isa_pressure_gradient,
    isa_temperature,
)

G = 9.81
QUIET = dict(gyro_bias=0.0, accel_bias=0.0, gyro_bias_walk=0.0, accel_bias_walk=0.0)


def run(model: SensorModel, n: int, state=None, k0: int = 0, moving=None) -> np.ndarray:
    """n steps of the model at a fixed state (or `moving(k) -> state`); the raw rows."""
    x = np.zeros(12) if state is None else np.asarray(state, float)
    rows = np.empty((n, len(model.raw)))
    for i in range(n):
        if moving is not None:
            x = moving(k0 + i)
        rows[i] = model.update(x, k0 + i)
    return rows


def test_isa_closed_form():
    # US Standard Atmosphere 1976: 101325 Pa at 0 m, 22632.1 Pa and 216.65 K at 11 km.
    assert isa_pressure(0.0) == 101325.0
    assert isa_pressure(11000.0) == pytest.approx(22632.1, abs=0.5)
    assert isa_temperature(11000.0) == pytest.approx(216.65, abs=1e-9)
    assert isa_pressure(488.0) == pytest.approx(101325.0 * (1 - 0.0065 * 488 / 288.15) ** 5.25588, rel=1e-6)


def test_imu_white_noise_matches_the_configured_variances():
    cfg = SensorConfig(**QUIET)
    rows = run(SensorModel(cfg, seed=3), 200_000)[1:]
    gyro, acc = rows[:, sig.R_GYRO:sig.R_GYRO + 3], rows[:, sig.R_ACCEL:sig.R_ACCEL + 3]
    # 200k samples: the variance's relative standard error is sqrt(2/n) = 0.3 %.
    np.testing.assert_allclose(gyro.var(axis=0), cfg.gyro_noise ** 2, rtol=0.02)
    np.testing.assert_allclose(acc.var(axis=0), [cfg.accel_noise_xy ** 2] * 2 + [cfg.accel_noise_z ** 2], rtol=0.02)
    # At rest the accelerometer reads the specific force +g along body up (FLU).
    np.testing.assert_allclose(acc.mean(axis=0), [0.0, 0.0, G], atol=5 * cfg.accel_noise_z / math.sqrt(len(acc)))
    np.testing.assert_allclose(gyro.mean(axis=0), 0.0, atol=5 * cfg.gyro_noise / math.sqrt(len(gyro)))


def test_mag_and_baro_noise_and_isa_mean():
    cfg = SensorConfig(**QUIET)
    rows = run(SensorModel(cfg, seed=4), 100_000)
    mag = rows[::10, sig.R_MAG:sig.R_MAG + 3]  # 100 Hz: one new sample every 10 steps
    baro = rows[::20, sig.R_PRESSURE]  # 50 Hz
    np.testing.assert_allclose(mag.var(axis=0), cfg.mag_noise ** 2, rtol=0.05)
    assert baro.var() == pytest.approx(cfg.baro_noise ** 2, rel=0.05)
    assert baro.mean() == pytest.approx(isa_pressure(cfg.origin_alt_m), abs=4 * cfg.baro_noise / math.sqrt(len(baro)))
    assert rows[-1, sig.R_TEMPERATURE] == pytest.approx(isa_temperature(cfg.origin_alt_m) - 273.15)


def test_bias_walk_grows_as_the_square_root_of_time():
    cfg = SensorConfig(gyro_noise=0.0, accel_noise_xy=0.0, accel_noise_z=0.0, gyro_bias=0.0, accel_bias=0.0)
    n = 400_000  # 400 s
    rows = run(SensorModel(cfg, seed=5), n)
    bias = rows[:, sig.R_GYRO:sig.R_GYRO + 3]
    stds = []
    for tau_s in (1.0, 4.0):
        step = int(tau_s * 1000)
        inc = (bias[step::step] - bias[:-step:step]).ravel()
        # Var(b(t + tau) - b(t)) = sigma_walk^2 tau
        assert inc.var() == pytest.approx(cfg.gyro_bias_walk ** 2 * tau_s, rel=0.25)
        stds.append(inc.std())
    assert stds[1] / stds[0] == pytest.approx(2.0, rel=0.2)  # sqrt(4 / 1)


def test_turn_on_bias_is_drawn_once_per_seed():
    cfg = SensorConfig(gyro_noise=0.0, gyro_bias_walk=0.0)
    a = run(SensorModel(cfg, seed=6), 10)[:, sig.R_GYRO]
    b = run(SensorModel(cfg, seed=7), 10)[:, sig.R_GYRO]
    assert np.all(a == a[0]) and a[0] != b[0] and abs(a[0]) < 5 * cfg.gyro_bias


def test_same_seed_same_stream_and_the_plant_noise_untouched():
    a = run(SensorModel(seed=11), 3000)
    b = run(SensorModel(seed=11), 3000)
    np.testing.assert_array_equal(a, b)
    # The plant's own noise (the paper's) does not move when a sensor model draws.
    p1, p2 = Plant(config=PlantConfig(), seed=11), Plant(config=PlantConfig(), seed=11)
    s1, s2 = p1.new_sample(), p2.new_sample()
    model = SensorModel(seed=11)
    for k in range(50):
        p1.measure(s1)
        model.update(p1.state, k)
        p2.measure(s2)
        np.testing.assert_array_equal(s1, s2)


def test_gyro_and_mag_in_the_body_frame():
    cfg = SensorConfig(gyro_noise=0.0, mag_noise=0.0, **QUIET)
    # Nose North (core psi = pi/2), level: FLU forward = North, left = West, up = Up.
    x = np.zeros(12)
    x[8] = math.pi / 2
    raw = run(SensorModel(cfg), 1, x)[-1]
    n, e, d = MAG_NED_GAUSS
    np.testing.assert_allclose(raw[sig.R_MAG:sig.R_MAG + 3], [n, -e, -d], atol=1e-12)
    # Euler rates -> body rates (ZYX kinematics), at phi = 0.2, theta = -0.1.
    x = np.array([0, 0, 0, 0, 0, 0, 0.2, -0.1, 0.3, 0.5, -0.4, 0.7])
    raw = run(SensorModel(cfg), 1, x)[-1]
    p = 0.5 - 0.7 * math.sin(-0.1)
    q = -0.4 * math.cos(0.2) + 0.7 * math.sin(0.2) * math.cos(-0.1)
    r = 0.4 * math.sin(0.2) + 0.7 * math.cos(0.2) * math.cos(-0.1)
    np.testing.assert_allclose(raw[sig.R_GYRO:sig.R_GYRO + 3], [p, q, r], atol=1e-12)


def test_accelerometer_reads_the_acceleration_of_the_last_step():
    cfg = SensorConfig(accel_noise_xy=0.0, accel_noise_z=0.0, **QUIET)
    model = SensorModel(cfg)
    x = np.zeros(12)
    model.update(x, 0)
    x[3] = 0.002  # +2 m/s^2 East over one 1 ms step, level, nose East (psi = 0: FLU forward = East)
    raw = model.update(x, 1)
    np.testing.assert_allclose(raw[sig.R_ACCEL:sig.R_ACCEL + 3], [2.0, 0.0, G], atol=1e-9)


def test_gnss_rate_latency_and_markov_noise():
    cfg = SensorConfig()
    quiet = SensorConfig(gnss_pos_noise=0.0, gnss_vel_noise=0.0)
    v = 3.0  # flying East at 3 m/s

    def moving(k):
        x = np.zeros(12)
        x[0], x[3] = v * k * 1e-3, v
        return x

    rows = run(SensorModel(quiet), 3000, moving=moving)
    t_fix = rows[:, sig.R_T_GNSS]
    assert np.isnan(t_fix[99]) and rows[99, sig.R_FIX_TYPE] == 0  # nothing before the first fix's latency
    assert t_fix[100] == 0.0 and rows[100, sig.R_FIX_TYPE] == 3 and rows[100, sig.R_SATELLITES] == 10
    new = np.flatnonzero(np.diff(np.nan_to_num(t_fix, nan=-1.0)) != 0) + 1
    np.testing.assert_array_equal(np.diff(new), 125)  # 8 Hz
    k = new[5]
    assert k * 1e-3 - t_fix[k] == pytest.approx(cfg.gnss_latency)  # 100 ms latency
    assert rows[k, sig.R_GNSS_POS] == pytest.approx(v * t_fix[k])  # the position when measured
    # Gauss-Markov: stationary variance sigma^2 / (1 - a^2) per axis, down 1.5x (position).
    rows = run(SensorModel(cfg, seed=8), 1_000_000)
    fixes = rows[100::125]
    pos = fixes[:, sig.R_GNSS_POS:sig.R_GNSS_POS + 3]
    var = cfg.gnss_pos_noise ** 2 / (1 - cfg.gnss_pos_markov ** 2)
    np.testing.assert_allclose(pos.var(axis=0), [var, var, 2.25 * var], rtol=0.12)
    vel = fixes[:, sig.R_GNSS_VEL:sig.R_GNSS_VEL + 3]
    vvar = cfg.gnss_vel_noise ** 2 / (1 - cfg.gnss_vel_markov ** 2)
    np.testing.assert_allclose(vel.var(axis=0), [vvar, vvar, 1.44 * vvar], rtol=0.12)


# -- failures ----------------------------------------------------------------------------------------------
def _with_failure(unit, failure, n_before=1000, n_after=2000, cfg=SensorConfig(), seed=1):
    model = SensorModel(cfg, seed=seed)
    before = run(model, n_before)
    model.inject(unit, failure, n_before)
    after = run(model, n_after, k0=n_before)
    return before, after, model


@pytest.mark.parametrize("unit, cols, bit, t_col", [
    (U.GYRO, slice(sig.R_GYRO, sig.R_GYRO + 3), sig.VALID_GYRO, sig.R_T_IMU),
    (U.MAG, slice(sig.R_MAG, sig.R_MAG + 3), sig.VALID_MAG, sig.R_T_MAG),
    (U.BARO, slice(sig.R_PRESSURE, sig.R_PRESSURE + 1), sig.VALID_BARO, sig.R_T_BARO),
    (U.GPS, slice(sig.R_GNSS_POS, sig.R_GNSS_POS + 3), sig.VALID_GNSS, sig.R_T_GNSS),
])
def test_off_stuck_and_ok(unit, cols, bit, t_col):
    before, after, model = _with_failure(unit, F.OFF)
    assert int(before[-1, sig.R_VALID]) & bit and not int(after[-1, sig.R_VALID]) & bit
    if unit == U.GPS:
        assert after[-1, sig.R_FIX_TYPE] == 0 and after[-1, sig.R_SATELLITES] == 0
    elif unit != U.GYRO:
        assert after[-1, t_col] == after[0, t_col]  # no new samples
    before, after, model = _with_failure(unit, F.STUCK)
    np.testing.assert_array_equal(after[-1, cols], before[-1, cols])
    assert int(after[-1, sig.R_VALID]) & bit and after[-1, t_col] > before[-1, t_col]  # still arriving
    model.inject(unit, F.OK, 3000)
    again = run(model, 500, k0=3000)
    assert not np.array_equal(again[-1, cols], before[-1, cols])


def test_garbage_wrong_slow_intermittent_delayed():
    _b, after, _m = _with_failure(U.ACCEL, F.GARBAGE)
    assert after[:, sig.R_ACCEL:sig.R_ACCEL + 3].std(axis=0).min() > 8.0  # 10 m/s^2 of noise, not 0.006
    before, after, _m = _with_failure(U.BARO, F.WRONG, cfg=SensorConfig(baro_noise=0.0))
    assert after[-1, sig.R_PRESSURE] - before[-1, sig.R_PRESSURE] == pytest.approx(1200.0)
    before, after, _m = _with_failure(U.GPS, F.WRONG, cfg=SensorConfig(gnss_pos_noise=0.0, gnss_vel_noise=0.0))
    assert after[-1, sig.R_GNSS_POS + 2] == pytest.approx(100.0)  # +100 m altitude, as PX4's
    assert after[-1, sig.R_GNSS_VEL + 1] == pytest.approx(5.0)  # +5 m/s North
    _b, after, _m = _with_failure(U.GYRO, F.SLOW)
    changes = np.flatnonzero(np.diff(after[:, sig.R_GYRO]) != 0)
    np.testing.assert_array_equal(np.diff(changes), 10)  # 100 Hz instead of 1 kHz
    _b, after, _m = _with_failure(U.MAG, F.INTERMITTENT, n_after=2000)
    valid = after[:, sig.R_VALID].astype(int) & sig.VALID_MAG
    assert valid[:500].all() and not valid[500:1000].any() and valid[1000:1500].all()
    _b, after, _m = _with_failure(U.GPS, F.DELAYED, n_after=3000)
    k = 1000 + 2999
    assert k * 1e-3 - after[-1, sig.R_T_GNSS] >= 0.1 + DELAYED_S - 1e-9


@pytest.mark.parametrize("unit, cols, every", [
    (U.GYRO, slice(sig.R_GYRO, sig.R_GYRO + 3), 1),
    (U.ACCEL, slice(sig.R_ACCEL, sig.R_ACCEL + 3), 1),
    (U.MAG, slice(sig.R_MAG, sig.R_MAG + 3), 10),
    (U.BARO, slice(sig.R_PRESSURE, sig.R_PRESSURE + 1), 20),
])
def test_drift_is_a_bias_growing_at_its_rate(unit, cols, every):
    """DRIFT against a healthy twin of the same seed (the same noise, bit for bit): the difference
    is rate (t - t_on) on every axis at every sample, the baro's rate times the ISA gradient
    (a height climbing 5 m/s); cleared, the twins agree again."""
    k0, n = 1000, 3000
    twin, model = SensorModel(seed=4), SensorModel(seed=4)
    run(twin, k0), run(model, k0)
    model.inject(unit, F.DRIFT, k0)
    healthy, drifted = run(twin, n, k0=k0), run(model, n, k0=k0)
    k = k0 + np.arange(n)
    sampled = k % every == 0
    rate = DRIFT_RATE[unit] * (-isa_pressure_gradient(SensorConfig().origin_alt_m) if unit == U.BARO else 1.0)
    expected = rate * (k[sampled] - k0) * 1e-3
    diff = drifted[sampled, cols] - healthy[sampled, cols]
    np.testing.assert_allclose(diff, np.repeat(expected[:, None], diff.shape[1], axis=1), rtol=1e-9, atol=1e-9)
    if unit == U.BARO:
        assert rate == pytest.approx(-57.3, abs=0.2)  # Pa/s at 488 m: 5 m/s of baro height
    assert int(drifted[-1, sig.R_VALID]) == int(healthy[-1, sig.R_VALID])  # still healthy to the sensor checks
    model.inject(unit, F.OK, k0 + n), twin.inject(unit, F.OK, k0 + n)
    np.testing.assert_array_equal(run(model, 100, k0=k0 + n)[-1], run(twin, 100, k0=k0 + n)[-1])


def test_gnss_drift_runs_north_at_half_a_metre_per_second():
    """GNSS DRIFT (PX4's simulated-GPS drift of a fix at rest): each fix's North position is
    0.5 m/s times the time since the onset at its measurement, its North velocity +0.5 m/s."""
    k0, n = 1000, 4000
    twin, model = SensorModel(seed=5), SensorModel(seed=5)
    run(twin, k0), run(model, k0)
    model.inject(U.GPS, F.DRIFT, k0)
    healthy, drifted = run(twin, n, k0=k0), run(model, n, k0=k0)
    t_fix = drifted[:, sig.R_T_GNSS]
    late = t_fix >= k0 * 1e-3
    assert late.sum() > 3000
    north = drifted[late, sig.R_GNSS_POS + 1] - healthy[late, sig.R_GNSS_POS + 1]
    np.testing.assert_allclose(north, 0.5 * (t_fix[late] - k0 * 1e-3), atol=1e-9)
    np.testing.assert_allclose(drifted[late, sig.R_GNSS_VEL + 1] - healthy[late, sig.R_GNSS_VEL + 1], 0.5, atol=1e-12)
    for col in (sig.R_GNSS_POS, sig.R_GNSS_POS + 2, sig.R_GNSS_VEL, sig.R_GNSS_VEL + 2):
        np.testing.assert_array_equal(drifted[:, col], healthy[:, col])
    assert north[-1] == pytest.approx(0.5 * 3.9, abs=0.07)  # 3.9 s of drift at the last fix (8 Hz, 0.1 s late)


def test_delayed_is_a_gnss_failure_only():
    with pytest.raises(ValueError):
        SensorModel().inject(U.BARO, F.DELAYED, 0)


def test_a_failure_from_a_later_time():
    model = SensorModel()
    model.inject(U.BARO, F.OFF, 0, t_on=0.5)
    rows = run(model, 1000)
    assert int(rows[499, sig.R_VALID]) & sig.VALID_BARO and not int(rows[500, sig.R_VALID]) & sig.VALID_BARO
    assert model.failure(U.BARO) == F.OFF
    assert int(rows[-1, sig.R_VALID]) & sig.VALID_ACCEL


def test_the_imu_window_integrates_every_sample_of_its_ten_steps():
    """dang / dvel are the gyro / accelerometer readings summed times Ts since the window began
    (k % IMU_INTEG_STEPS == 0), dt counts the samples; a gyro OFF adds nothing to its window."""
    m = SensorModel(SensorConfig(), seed=2)
    x = np.zeros(12)
    x[9] = 0.3  # a roll rate
    gyro, acc = [], []
    for k in range(20):
        raw = m.update(x, k)
        gyro.append(raw[sig.R_GYRO:sig.R_GYRO + 3].copy())
        acc.append(raw[sig.R_ACCEL:sig.R_ACCEL + 3].copy())
        if k == 14:
            np.testing.assert_allclose(raw[sig.R_DANG:sig.R_DANG + 3], np.sum(gyro[10:15], axis=0) * 1e-3, rtol=1e-12)
            assert raw[sig.R_DT_ANG] == pytest.approx(5e-3)
    np.testing.assert_allclose(raw[sig.R_DANG:sig.R_DANG + 3], np.sum(gyro[10:20], axis=0) * 1e-3, rtol=1e-12)
    np.testing.assert_allclose(raw[sig.R_DVEL:sig.R_DVEL + 3], np.sum(acc[10:20], axis=0) * 1e-3, rtol=1e-12)
    assert raw[sig.R_DT_ANG] == pytest.approx(0.010) and raw[sig.R_DT_VEL] == pytest.approx(0.010)
    assert raw[sig.R_DANG] == pytest.approx(0.3 * 0.010, rel=0.05)
    m.inject(U.GYRO, F.OFF, 20)
    for k in range(20, 30):
        raw = m.update(x, k)
    assert raw[sig.R_DT_ANG] == 0.0 and raw[sig.R_DT_VEL] == pytest.approx(0.010)


@pytest.mark.parametrize("unit, cols", [(U.GYRO, slice(sig.R_GYRO, sig.R_GYRO + 3)),
                                        (U.ACCEL, slice(sig.R_ACCEL, sig.R_ACCEL + 3))])
def test_a_slow_imu_outputs_the_mean_of_its_samples(unit, cols):
    """SLOW on the IMU against a healthy twin of the same seed, on a vehicle that turns and
    accelerates: every tenth step it outputs the mean of the twin's readings of the ten steps
    before it (the sensor's decimation filter at the lower output rate), and holds it between;
    cleared, the twins agree again."""
    def moving(k):
        x = np.zeros(12)
        x[3], x[9] = 2.0 * math.sin(0.01 * k), 0.5 * math.cos(0.02 * k)   # a swaying velocity and roll rate
        return x
    k0, n = 1003, 400
    twin, model = SensorModel(seed=6), SensorModel(seed=6)
    run(twin, k0, moving=moving), run(model, k0, moving=moving)
    model.inject(unit, F.SLOW, k0)
    healthy, slow = run(twin, n, k0=k0, moving=moving), run(model, n, k0=k0, moving=moving)
    k = k0 + np.arange(n)
    outputs = np.flatnonzero(k % 10 == 0)
    first = outputs[0]                     # the first output averages only the steps since the onset
    np.testing.assert_allclose(slow[first, cols], healthy[:first + 1, cols].mean(axis=0), rtol=0, atol=1e-12)
    for i in outputs[1:]:
        np.testing.assert_allclose(slow[i, cols], healthy[i - 9:i + 1, cols].mean(axis=0), rtol=0, atol=1e-12)
        held = slow[i:i + 10, cols]
        np.testing.assert_array_equal(held, np.repeat(held[:1], len(held), axis=0))   # held between outputs
    model.inject(unit, F.OK, k0 + n), twin.inject(unit, F.OK, k0 + n)
    after, after_twin = run(model, 20, k0=k0 + n, moving=moving), run(twin, 20, k0=k0 + n, moving=moving)
    np.testing.assert_array_equal(after[-1], after_twin[-1])


def test_gnss_satellites_used_set_the_fix_as_px4_sih():
    """PX4 SIH's SIM_GPS_USED: a 3D fix from 4 satellites, no fix (fix type 0, eph 100 m, the
    valid bit cleared) below; the count is reported either way; `set_satellites` acts in flight."""
    model = SensorModel(SensorConfig(gnss_satellites=0), seed=1)
    rows = run(model, 1000)
    assert rows[-1, sig.R_FIX_TYPE] == 0.0 and rows[-1, sig.R_SATELLITES] == 0.0
    assert rows[-1, sig.R_EPH] == 100.0 and not int(rows[-1, sig.R_VALID]) & sig.VALID_GNSS
    assert "10 satellites used (3D fix)" in model.set_satellites(10)
    rows = run(model, 300, k0=1000)
    assert rows[-1, sig.R_FIX_TYPE] == 3.0 and rows[-1, sig.R_SATELLITES] == 10.0
    assert rows[-1, sig.R_EPH] == SensorConfig().gnss_eph and int(rows[-1, sig.R_VALID]) & sig.VALID_GNSS
    for n, fix in ((3, 0.0), (4, 3.0), (5, 3.0)):
        model.set_satellites(n)
        row = run(model, 200, k0=1300 + 200 * n)[-1]
        assert (row[sig.R_FIX_TYPE], row[sig.R_SATELLITES]) == (fix, n)
    with pytest.raises(ValueError):
        model.set_satellites(51)
    with pytest.raises(ValueError):
        model.set_satellites(2.5)


def test_the_vehicle_plant_starts_at_its_heading():
    from quadwire.plant_config import vehicle_config
    from sitl.plant import vehicle_plant
    from sitl.sensors import vehicle_sensors

    east = vehicle_plant(0)
    assert np.array_equal(east.state, np.zeros(12))   # the default: psi = 0, bit for bit as before
    plant = vehicle_plant(0, vehicle_config(heading_deg=135.0, gnss_satellites=0))
    assert plant.state[sig.X_PSI] == pytest.approx(-math.pi / 4) and not plant.state[:8].any()
    assert vehicle_sensors(plant, 0).satellites == 0 and vehicle_sensors(east, 0).satellites == 10
