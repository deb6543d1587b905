"""The navigation EKF against closed forms: a vehicle at rest converges, known IMU biases are
estimated, GNSS latency is compensated, the innovation gates reject a 50 m GNSS jump and a
wrong barometer, and report it; the plant's own sensor model (`sitl.sensors`) as input."""
from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.estimation import ekf as E
from autopilot.estimation.estimator import EkfConfig, NavigationEkf
from quadwire import signals as sig
from sitl.sensors import MAG_NED_GAUSS, SensorConfig, SensorModel, isa_pressure

TS, W = 1e-3, sig.IMU_INTEG_STEPS
G = 9.81
DECL = math.atan2(MAG_NED_GAUSS[1], MAG_NED_GAUSS[0])
CONFIG = EkfConfig(g=G, mag_decl=DECL)


class Synthetic:
    """Exact raw sensors (core frame) of a vehicle moving at constant velocity, level, heading
    `psi` (core yaw) with given gyro and accelerometer biases (FLU); GNSS at 8 Hz with
    `latency` [s], baro at 50 Hz, mag at 100 Hz; no noise, so the filter's answer is a closed form."""

    def __init__(self, velocity_enu=(0.0, 0.0, 0.0), psi=0.0, gyro_bias=(0.0, 0.0, 0.0), accel_bias=(0.0, 0.0, 0.0),
                 latency=0.1, alt0=488.0):
        self.v = np.array(velocity_enu, float)
        self.psi = psi
        self.bg = np.array(gyro_bias, float)
        self.ba = np.array(accel_bias, float)
        self.latency = latency
        self.alt0 = alt0
        self.gnss_offset = np.zeros(3)
        self.baro_offset_pa = 0.0
        self.raw = np.full(len(sig.RAW_SENSOR_FIELDS), math.nan)
        # Earth field in the body (FLU) of a level vehicle at heading psi: ENU field rotated by -psi.
        n, e, d = MAG_NED_GAUSS
        fe, fn, fu = e, n, -d
        c, s = math.cos(psi), math.sin(psi)
        self.mag = (c * fe + s * fn, -s * fe + c * fn, fu)

    def position(self, t):
        return self.v * t

    def step(self, k):
        """The raw sensors of step k (a copy)."""
        t = k * TS
        r = self.raw
        r[sig.R_T_IMU] = t
        r[sig.R_GYRO:sig.R_GYRO + 3] = self.bg
        r[sig.R_ACCEL:sig.R_ACCEL + 3] = self.ba + (0.0, 0.0, G)
        if k % W == 0:
            r[sig.R_DT_ANG] = r[sig.R_DT_VEL] = 0.0
            r[sig.R_DANG:sig.R_DANG + 3] = 0.0
            r[sig.R_DVEL:sig.R_DVEL + 3] = 0.0
        r[sig.R_DT_ANG] += TS
        r[sig.R_DT_VEL] += TS
        r[sig.R_DANG:sig.R_DANG + 3] += self.bg * TS
        r[sig.R_DVEL:sig.R_DVEL + 3] += (self.ba + (0.0, 0.0, G)) * TS
        if k % 10 == 0:
            r[sig.R_T_MAG] = t
            r[sig.R_MAG:sig.R_MAG + 3] = self.mag
        if k % 20 == 0:
            r[sig.R_T_BARO] = t
            r[sig.R_PRESSURE] = isa_pressure(self.alt0 + self.position(t)[2]) + self.baro_offset_pa
        lag = int(round(self.latency / TS))
        if k >= lag and (k - lag) % 125 == 0:
            tm = (k - lag) * TS
            r[sig.R_T_GNSS] = tm
            r[sig.R_GNSS_POS:sig.R_GNSS_POS + 3] = self.position(tm) + self.gnss_offset
            r[sig.R_GNSS_VEL:sig.R_GNSS_VEL + 3] = self.v
            r[sig.R_EPH], r[sig.R_EPV], r[sig.R_FIX_TYPE], r[sig.R_SATELLITES] = 0.9, 1.8, 3.0, 10.0
        r[sig.R_VALID] = 31.0 if r[sig.R_T_GNSS] == r[sig.R_T_GNSS] else 15.0
        return r.copy()


def fly(source, seconds, f=None, k0=0, each=None):
    """Windows of `source` (Synthetic or a SensorModel with a true state) for `seconds`."""
    f = f if f is not None else NavigationEkf(CONFIG)
    for k in range(k0, k0 + int(round(seconds / TS))):
        raw = source.step(k)
        if f.window(k, raw) and each is not None:
            each(k, f)
    return f


def test_a_vehicle_at_rest_converges_with_the_plants_sensors():
    """At rest at the origin, heading 30 deg from East (NED yaw 60 deg), the plant's noisy and
    biased sensors: after 20 s position within 5 cm, velocity 2 cm/s, roll and pitch within
    the tilt an unobservable horizontal accel bias gives (asin(0.07 / g) = 0.4 deg), yaw within
    the heading error that tilt makes through the field's 64 deg inclination (~1.5 deg)."""
    model = SensorModel(SensorConfig(), seed=3)
    x = np.zeros(12)
    x[8] = math.radians(30.0)

    class Source:
        @staticmethod
        def step(k):
            return model.update(x, k).copy()

    f = fly(Source, 20.0)
    assert f.initialised
    assert np.hypot(*f.position[:2]) < 0.05 and abs(f.position[2]) < 0.05
    assert np.linalg.norm(f.velocity) < 0.02
    roll, pitch, yaw = f.euler_ned
    assert abs(math.degrees(roll)) < 0.6 and abs(math.degrees(pitch)) < 0.6
    assert math.degrees(yaw) == pytest.approx(60.0, abs=2.0)
    assert f.sigma_horizontal() < 0.5 and f.sigma_vertical() < 0.6   # converged from 10 m
    assert f.st["resets_pos"] == 1 and f.st["resets_hgt"] == 1 and f.st["resets_yaw"] == 1


def test_known_gyro_biases_and_the_vertical_accel_bias_are_estimated():
    """Exact sensors with gyro bias (0.01, -0.02, 0.005) rad/s (FLU) and accel bias 0.15 m/s^2
    along body up: the estimates converge to them (FRD: y and z change sign) within 5 % after
    60 s at rest; roll and pitch stay level to 0.05 deg (the bias is not mistaken for tilt)."""
    bg, ba = (0.01, -0.02, 0.005), (0.0, 0.0, 0.15)
    f = fly(Synthetic(gyro_bias=bg, accel_bias=ba), 60.0)
    np.testing.assert_allclose(f.x[E.X_BG:E.X_BG + 3], (bg[0], -bg[1], -bg[2]), rtol=0.05, atol=2e-4)
    assert f.x[E.X_BA + 2] == pytest.approx(-ba[2], rel=0.05)
    roll, pitch, _ = f.euler_ned
    assert abs(math.degrees(roll)) < 0.05 and abs(math.degrees(pitch)) < 0.05


def test_gnss_latency_is_compensated_at_constant_velocity():
    """At 5 m/s East the fix arrives 100 ms late, i.e. 0.5 m behind: fused against the state at
    the fix's time the estimate has no lag (within 2 cm); the delay bookkeeping is all that
    differs from a fix of no latency."""
    src = Synthetic(velocity_enu=(5.0, 0.0, 0.0))
    errors = []
    fly(src, 20.0, each=lambda k, f: errors.append(f.position[0] - src.position(k * TS)[0]) if k * TS > 10 else None)
    assert np.max(np.abs(errors)) < 0.02


def test_the_gate_rejects_a_50_m_gnss_jump_and_says_so():
    """Converged at rest, the fixes jump 50 m North: every one is rejected (test ratio >> 1,
    rej_gps_pos), the estimate stays home; when they come back they are fused again. A jump
    that lasts beyond EKF2_NOAID_TOUT (5 s) is taken by a reset, as EKF2 restarts GNSS aiding."""
    src = Synthetic()
    f = fly(src, 10.0)
    src.gnss_offset[1] = 50.0
    ratios = []
    fly(src, 2.0, f, k0=10000, each=lambda k, f: ratios.append(f.st["ratio_pos"]))
    assert f.st["rej_gps_pos"] == 1.0 and max(ratios) > 100.0
    assert np.hypot(*f.position[:2]) < 0.01
    assert f.since("t_hpos", f.t) > 1.8    # no position fused since the jump
    src.gnss_offset[1] = 0.0
    fly(src, 1.0, f, k0=12000)
    assert f.st["rej_gps_pos"] == 0.0 and f.since("t_hpos", f.t) < 0.2
    src.gnss_offset[1] = 50.0
    fly(src, 6.0, f, k0=13000)
    assert f.st["resets_pos"] == 2 and f.position[1] == pytest.approx(50.0, abs=0.01)


def test_a_wrong_barometer_is_rejected_and_gnss_height_carries_on():
    """A +1200 Pa baro offset (about -100 m): rejected by EKF2_BARO_GATE, the height stays on
    GNSS within 5 cm."""
    src = Synthetic()
    f = fly(src, 10.0)
    src.baro_offset_pa = 1200.0
    fly(src, 3.0, f, k0=10000)
    assert f.st["rej_baro"] == 1.0
    assert abs(f.position[2]) < 0.05 and f.since("t_vpos", f.t) < 0.2


def test_one_window_costs_microseconds():
    """The compiled window runs without allocation of Python objects: its time is printed by
    bench/estimator_cost.py; here only that it is a compiled call (well under 1 ms)."""
    import time
    src = Synthetic()
    f = fly(src, 1.0)
    raw = src.step(1009)
    t0 = time.perf_counter()
    for j in range(1000):
        f.window(1019 + 10 * j, raw)
    assert (time.perf_counter() - t0) / 1000 < 1e-3


class Dropout(Synthetic):
    """Synthetic sensors whose gyro and accelerometer give nothing from `t_off` for `off_s`
    (the plant's IMU OFF: no samples in the window, the valid bits cleared)."""

    def __init__(self, t_off, off_s, **kw):
        super().__init__(**kw)
        self.t_off, self.off_s = t_off, off_s

    def step(self, k):
        r = super().step(k)
        if self.t_off <= k * TS < self.t_off + self.off_s:
            r[sig.R_DT_ANG] = r[sig.R_DT_VEL] = 0.0
            r[sig.R_DANG:sig.R_DANG + 3] = r[sig.R_DVEL:sig.R_DVEL + 3] = 0.0
            r[sig.R_VALID] = float(int(r[sig.R_VALID]) & ~(sig.VALID_GYRO | sig.VALID_ACCEL))
        return r


def test_without_the_imu_the_filter_coasts_at_constant_velocity_and_says_so():
    """At 5 m/s East, 0.5 s without the IMU: the filter predicts on constant velocity (the
    attitude held), so the position keeps up with the vehicle within 2 cm; its velocity variance
    grows by the unknown acceleration (COAST_ACC_NOISE), the gap is flagged and t_imu stays at
    the last IMU window. Once the IMU is back, the gap flag clears."""
    src = Dropout(t_off=20.0, off_s=0.5, velocity_enu=(5.0, 0.0, 0.0))
    seen = {}

    def each(k, f):
        t = k * TS
        if 19.99 < t < 20.0:
            seen["before"] = (f.P[E.E_V, E.E_V], f.euler_ned)
        if 20.0 <= t < 20.5:
            seen.setdefault("error", []).append(abs(f.position[0] - src.position(t)[0]))
            seen["during"] = (f.P[E.E_V, E.E_V], f.euler_ned, f.st["imu_gap"], f.st["t_imu"])
    f = fly(src, 21.5, each=each)
    p_before, euler_before = seen["before"]
    p_during, euler_during, gap, t_imu = seen["during"]
    assert gap == 1.0 and t_imu == pytest.approx(19.999, abs=1e-6)
    assert max(seen["error"]) < 0.02
    assert p_during > 5.0 * p_before          # widened by COAST_ACC_NOISE (and GNSS fused meanwhile)
    np.testing.assert_allclose(euler_during, euler_before, atol=1e-3)   # no gyro: held (mag, GNSS fused: < 0.06 deg)
    assert f.st["imu_gap"] == 0.0 and f.st["t_imu"] == pytest.approx(21.499, abs=1e-6)
    assert abs(f.position[0] - src.position(21.499)[0]) < 0.02


class GarbageAccel(Synthetic):
    """Synthetic sensors of a vehicle at rest whose accelerometer reads, from `t_on` [s], white
    noise of `sigma` [m/s^2] per 1 kHz sample on top of the true specific force (the plant's
    GARBAGE)."""

    def __init__(self, t_on=10.0, sigma=10.0, seed=0, **kw):
        super().__init__(**kw)
        self.t_on, self.sigma = t_on, sigma
        self.rng = np.random.default_rng(seed)

    def step(self, k):
        r = super().step(k)
        if k * TS >= self.t_on:
            n = self.sigma * self.rng.standard_normal(3)
            self.raw[sig.R_DVEL:sig.R_DVEL + 3] += n * TS   # the window's sum carries every sample's junk
            r[sig.R_DVEL:sig.R_DVEL + 3] = self.raw[sig.R_DVEL:sig.R_DVEL + 3]
            r[sig.R_ACCEL:sig.R_ACCEL + 3] += n
        return r


@pytest.mark.parametrize("f_thrust, rms_max", [(math.nan, None), (G, 0.04), (G + 0.5, 0.04)],
                         ids=["no-thrust", "hover-thrust", "thrust-curve-off-by-0.5"])
def test_a_noisy_accelerometer_leans_on_the_commanded_thrust(f_thrust, rms_max):
    """At rest, from 10 s an accelerometer with 10 m/s^2 of junk per sample (GARBAGE): judged
    noisy, and without the thrust the vertical velocity random-walks with the junk inside GNSS
    velocity's 0.3 m/s (rms error over 0.1 m/s); with the hover's thrust (T / m = g) the
    prediction leans on it (`ekf._thrust_blend`), error rms within 0.04 m/s, and as well with a
    thrust 0.5 m/s^2 off the truth: the offset learnt before the junk (`_learn_thrust_offset`)
    takes it out (without it the error was 0.49 m/s rms)."""
    src = GarbageAccel()
    f = NavigationEkf(CONFIG)
    errors, noisy = [], []
    for k in range(int(round(20.0 / TS))):
        if f.window(k, src.step(k), f_thrust) and k * TS >= 12.0:
            errors.append(f.x[E.X_V + 2])
            noisy.append(int(f.st["imu_noisy"]) & 2)
    rms = float(np.sqrt(np.mean(np.square(errors))))
    assert np.mean(noisy) > 0.95
    if rms_max is None:
        assert rms > 0.1, rms
    else:
        assert rms < rms_max, rms
    if f_thrust == f_thrust:
        assert f.st["f_offset"][2] == pytest.approx(f_thrust - G, abs=0.05)   # FRD: reads -g, model -f_thrust


def test_a_vertical_velocity_gone_wrong_is_reset_with_the_height():
    """Converged at rest, the vertical velocity estimate knocked 20 m/s off (what a landing on a
    wrong estimate left, EKF-LQR after a cleared accelerometer WRONG): GNSS velocity and, within
    a second, every height is rejected by its gate. EKF2_NOAID_TOUT (5 s) after the last height
    fused the height is reset, and with it, as EKF2 does (isHeightResetRequired), the vertical
    velocity to the next GNSS fix: the
    estimate is back on the vehicle (5 cm, 1 cm/s) and stays there. A height reset alone left
    the wrong velocity in place and the estimate ran off again after every reset."""
    src = Synthetic()
    f = fly(src, 10.0)
    f.x[E.X_V + 2] += 20.0
    fly(src, 12.0, f, k0=10000)
    resets = f.st["resets_hgt"], f.st["resets_vel"]
    fly(src, 10.0, f, k0=22000)
    assert abs(f.position[2]) < 0.05 and abs(f.velocity[2]) < 0.01, (f.position, f.velocity)
    assert resets == (2, 1) and f.st["resets_hgt"] == 2 and f.st["rej_gps_vel"] == 0.0


def test_an_accel_bias_learnt_and_gone_is_unlearnt_within_seconds():
    """Converged at rest, the accelerometer reads 0.4 m/s^2 more along body up for 20 s (PX4's
    WRONG), then is right again. The bias variance has shrunk (EKF2_ACC_B_NOISE), so the
    vertical innovations stay on one side for many seconds: the check
    (`ekf._vertical_bias_check`) resets the bias covariance to EKF2_ABIAS_INIT at the onset and
    after the end, and 10 s after it the bias is back within 0.03 m/s^2 and the vertical
    velocity within 0.05 m/s (measured -0.014 m/s^2, 0.005 m/s; without the check 0.25 m/s^2
    is learnt under WRONG, un-learnt over minutes)."""
    src = Synthetic()
    f = fly(src, 10.0)
    assert f.st["resets_abias"] == 0
    src.ba[2] = 0.4
    fly(src, 20.0, f, k0=10000)
    assert f.x[E.X_BA + 2] == pytest.approx(-0.4, abs=0.03) and f.st["resets_abias"] == 1
    src.ba[2] = 0.0
    fly(src, 10.0, f, k0=30000)
    assert abs(f.x[E.X_BA + 2]) < 0.03 and abs(f.velocity[2]) < 0.05, (f.x[E.X_BA + 2], f.velocity)
    assert f.st["resets_abias"] == 2


def test_the_attitude_filters_tilt_is_fused_as_the_down_axis():
    """`ekf.fuse_tilt` (while the gyro is judged noisy): a level EKF with its initial 0.1 rad angle
    sigma, told roll 1 deg and pitch -2 deg (NED), moves most of the way there in one fusion
    (TILT_NOISE 0.2 deg against 5.7 deg), leaves the yaw but for second order, and a measurement 6 sigma of S away is
    gated (0 components fused). Tilted, the measurement of its own tilt fuses with no innovation."""
    f = NavigationEkf(EkfConfig())
    f.x[:] = 0.0
    f.x[E.X_Q] = 1.0
    f.P[:] = np.diag(np.r_[np.full(3, 1.0), np.full(3, 0.1), np.full(3, 0.1 ** 2), np.full(3, 1e-4), np.full(3, 1e-2)])
    assert f.fuse_tilt(math.radians(1.0), math.radians(-2.0)) == 2
    roll, pitch, yaw = f.euler_ned
    assert math.degrees(roll) == pytest.approx(1.0, abs=0.01)
    assert math.degrees(pitch) == pytest.approx(-2.0, abs=0.01)
    assert abs(yaw) < 1e-3          # second order: a body x / y rotation reaching roll and pitch (0.6 mrad)
    before = f.x.copy()
    assert f.fuse_tilt(roll, pitch) == 2
    np.testing.assert_allclose(f.x, before, atol=1e-12)
    sigma = math.sqrt(f.P[E.E_TH, E.E_TH] + E.TILT_NOISE ** 2)
    assert f.fuse_tilt(roll + 6.0 * sigma, pitch) == 1          # the roll component gated, the pitch fused
