"""The complementary attitude filter (autopilot/estimation/attitude_filter.py, eqs. (F1)-(F2)):
exact on noise-free data (the gyro map inverted, forward Euler as the plant integrates), the
white angle noise left at sigma sqrt(g / (2 - g)), an invalid gyro passes the measured angles."""
from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.estimation.attitude_filter import AttitudeFilter, filtered_noise_std
from quadwire.signals import R_GYRO, R_VALID, RAW_SENSOR_FIELDS, S_ANGLES, SENSOR_FIELDS, VALID_GYRO

TS = 1e-3


def body_rates(x):
    """`sitl.sensors._gyro`'s ZYX kinematics without bias and noise (Euler rates -> body FLU)."""
    sphi, cphi, sth, cth = math.sin(x[6]), math.cos(x[6]), math.sin(x[7]), math.cos(x[7])
    return np.array([x[9] - x[11] * sth, x[10] * cphi + x[11] * sphi * cth, -x[10] * sphi + x[11] * cphi * cth])


def fly(filt, states, angle_noise=None, gyro_valid=True):
    """Filter the states' angles (plus angle_noise rows) with their exact gyro; the estimates."""
    sample, raw = np.zeros(len(SENSOR_FIELDS)), np.zeros(len(RAW_SENSOR_FIELDS))
    raw[R_VALID] = VALID_GYRO if gyro_valid else 0
    out = np.empty((len(states), 3))
    for k, x in enumerate(states):
        sample[S_ANGLES:S_ANGLES + 3] = x[6:9] + (0.0 if angle_noise is None else angle_noise[k])
        raw[R_GYRO:R_GYRO + 3] = body_rates(x)
        filt.step(sample, raw)
        out[k] = sample[S_ANGLES:S_ANGLES + 3]
    return out


def euler_states(n, rates_of_k):
    """States integrated by forward Euler as the plant does: angles_{k+1} = angles_k + Ts rates_k."""
    x = np.zeros(12)
    x[6:9] = (0.3, -0.4, 1.0)
    out = []
    for k in range(n):
        x[9:12] = rates_of_k(k)
        out.append(x.copy())
        x[6:9] += TS * x[9:12]
    return np.array(out)


def test_noise_free_attitude_is_tracked_exactly_through_large_angles_and_rates():
    states = euler_states(3000, lambda k: (2.0 * math.sin(7e-3 * k), -1.5 * math.cos(5e-3 * k), 12.0))
    est = fly(AttitudeFilter(0.5, TS), states)
    assert np.abs(est - states[:, 6:9]).max() < 1e-12


def test_the_angle_noise_left_is_sigma_sqrt_g_over_2_minus_g():
    sigma, tau = math.sqrt(math.pi / 9 * 1e-4), 0.1            # the paper's 0.34 deg
    noise = sigma * np.random.default_rng(1).standard_normal((60000, 3))
    est = fly(AttitudeFilter(tau, TS), np.zeros((60000, 12)), noise)
    expected = filtered_noise_std(sigma, tau, TS)
    assert expected == pytest.approx(sigma * math.sqrt(0.01 / 1.99))
    measured = est[5000:].std(axis=0)
    assert np.all(np.abs(measured / expected - 1.0) < 0.1)      # 0.024 deg of the paper's 0.34
    assert math.degrees(expected) == pytest.approx(0.0240, abs=1e-4)


def test_a_noisy_gyro_leans_on_the_angles_at_the_optimal_gain_and_back_once_clean():
    """(F3), issue 22: GARBAGE's 0.5 rad/s of white gyro noise a sample against the paper's 0.34
    deg, hovering level. On tau_c 0.5 s the filter's error is 0.45 deg; leaning (`lean`, the gain
    from the gyro's own scatter) 0.10 deg, within 10 % of sqrt(Ts sigma_gyro sigma_angle), the
    optimum's P* (tau_c* = 11.9 ms). 0.2 s after the noise ends the gain is Ts / tau_c again, to
    the bit, though the flag is still set; a flight that never leans is not changed (the first
    2 s, to the bit, against a filter without the flag)."""
    sigma_a, sigma_g, n = math.sqrt(math.pi / 9 * 1e-4), 0.5, 20000
    rng = np.random.default_rng(2)
    noise_a = sigma_a * rng.standard_normal((n, 3))
    noise_g = sigma_g * rng.standard_normal((n, 3))
    errors = {}
    for lean in (False, True):
        filt = AttitudeFilter(0.5, TS)
        sample, raw = np.zeros(len(SENSOR_FIELDS)), np.zeros(len(RAW_SENSOR_FIELDS))
        raw[R_VALID] = VALID_GYRO
        est = np.empty((n, 3))
        for k in range(n):
            filt.memory[0]["lean"] = lean and k >= 2000
            sample[S_ANGLES:S_ANGLES + 3] = noise_a[k]
            raw[R_GYRO:R_GYRO + 3] = noise_g[k] if k < n - 200 else 8.7e-4 * noise_g[k] / sigma_g
            filt.step(sample, raw)
            est[k] = sample[S_ANGLES:S_ANGLES + 3]
        errors[lean] = est
    assert errors[True][:2000].tobytes() == errors[False][:2000].tobytes()
    plain = math.degrees(errors[False][4000:n - 200].std())
    leaned = math.degrees(errors[True][4000:n - 200].std())
    optimum = math.degrees(math.sqrt(TS * sigma_g * sigma_a))
    assert plain == pytest.approx(0.45, abs=0.05) and optimum == pytest.approx(0.099, abs=1e-3)
    assert leaned == pytest.approx(optimum, rel=0.1), (plain, leaned, optimum)
    filt_gain = TS / 0.5
    m = filt.memory[0]
    g = TS * math.sqrt(m["scatter"] / 6.0) / m["sigma_angle"]
    assert m["lean"] and g < filt_gain                           # 0.2 s after: the gain of tau_c


def test_a_gyro_bias_leaves_a_static_offset_of_bias_times_tau():
    filt = AttitudeFilter(0.5, TS)
    sample, raw = np.zeros(len(SENSOR_FIELDS)), np.zeros(len(RAW_SENSOR_FIELDS))
    raw[R_VALID] = VALID_GYRO
    raw[R_GYRO + 1] = 0.0029                                    # the turn-on bias's 1 sigma [rad/s]
    for _ in range(20000):
        sample[S_ANGLES:S_ANGLES + 3] = 0.0
        filt.step(sample, raw)
    assert sample[S_ANGLES + 1] == pytest.approx(0.0029 * (0.5 - TS), rel=1e-6)


def test_without_a_valid_gyro_the_measured_angles_pass():
    states = euler_states(50, lambda k: (1.0, 1.0, 1.0))
    noise = 0.01 * np.random.default_rng(2).standard_normal((50, 3))
    est = fly(AttitudeFilter(0.5, TS), states, noise, gyro_valid=False)
    assert np.array_equal(est, states[:, 6:9] + noise)


def test_a_time_constant_not_above_the_step_is_refused():
    with pytest.raises(ValueError):
        AttitudeFilter(TS, TS)


def test_given_the_raw_sensors_of_the_step_before_it_gives_the_same_estimates_to_the_bit():
    """The split shells' order (`step_after`: keep the gyro of step k - 1, then filter k) against
    the one-process order (`step`: filter k, then keep the gyro of k), on random angles, rates
    and an invalid gyro now and then: the same operations, so the same bits."""
    rng = np.random.default_rng(3)
    n = 5000
    samples = rng.normal(0.0, 0.3, (n, len(SENSOR_FIELDS)))
    raws = np.zeros((n, len(RAW_SENSOR_FIELDS)))
    raws[:, R_GYRO:R_GYRO + 3] = rng.normal(0.0, 2.0, (n, 3))
    raws[:, R_VALID] = np.where(rng.random(n) < 0.01, 0, VALID_GYRO)
    one, split = AttitudeFilter(0.5, TS), AttitudeFilter(0.5, TS)
    a, b = samples.copy(), samples.copy()
    for k in range(n):
        one.step(a[k], raws[k])
        split.step_after(b[k], raws[k - 1], k > 0)
    assert a.tobytes() == b.tobytes()
    assert not np.array_equal(a[:, S_ANGLES:S_ANGLES + 3], samples[:, S_ANGLES:S_ANGLES + 3])


def test_steps_missed_between_two_answers_are_predicted_through():
    """Issue 22, the real-time flood: an autopilot behind its plant answers the newest sample, so
    its sample times jump (23-32 steps measured under the 200k flood at load 8-9). The filter
    integrated one Ts of gyro per answer whatever the gap: answering every 25th step of a steady
    rotation it followed a 25th of the motion and ran degrees behind the true angles, with no
    failsafe to see it (the inner loop flew those angles). Now, as the inner loops' estimators
    (`autopilot.control.inner_loop.missed_steps`), it predicts through the missed steps on the
    newest gyro, and its correction (F2) is the gain of the steps elapsed, 1 - (1 - g)^n: every
    answer within 0.2 deg of the true angles (0.10 deg measured: the body rates change over a gap,
    the kept gyro does not; 72.6 deg before). Answered every step, the same bits as before (the
    tests above, the flight hashes)."""
    states = euler_states(3000, lambda k: (0.5, -0.3, 0.2))
    sample, raw = np.zeros(len(SENSOR_FIELDS)), np.zeros(len(RAW_SENSOR_FIELDS))
    raw[R_VALID] = VALID_GYRO
    filt = AttitudeFilter(0.5, TS)
    errors = []
    for k in range(0, 3000, 25):
        sample[0] = k * TS
        sample[S_ANGLES:S_ANGLES + 3] = states[k, 6:9]
        raw[R_GYRO:R_GYRO + 3] = body_rates(states[k - 1])
        filt.step_after(sample, raw, k > 0)
        errors.append(np.abs(sample[S_ANGLES:S_ANGLES + 3] - states[k, 6:9]).max())
    print(f"answered every 25th step: largest angle error {math.degrees(max(errors)):.4f} deg")
    assert math.degrees(max(errors)) < 0.2
