"""The plant's sensors: IMU, magnetometer, barometer and GNSS, with their noise and failures.

What a flight controller would read, computed from the plant's true state at every 1 kHz step
(`SensorModel.update`, one compiled call) into the layout `quadwire.signals.RAW_SENSOR_FIELDS`
(core frame: body Forward-Left-Up, world East-North-Up about the plant's origin). The noise has
a random stream of its own (`SENSOR_STREAM` spawned from the plant's seed), so switching the
sensors on or off leaves the paper's measurement noise (`sitl.plant.Plant`) untouched, bit for bit.

Models and where their numbers come from (`SensorConfig` holds them):

IMU (1 kHz)
    gyro = body rates + bias + white noise; accel = specific force R^T (a - g) + bias + white
    noise, a the mean acceleration of the last step ((v_k - v_{k-1}) / Ts: ground contact
    included, so the vehicle at rest reads +g up). White noise per sample: PX4's gz model
    x500_base/model.sdf (after the IIM-42653): gyro 8.7266e-4 rad/s (0.05 deg/s), accel
    6.37e-3 m/s^2 (x, y) and 6.86e-3 (z). Bias: a constant turn-on bias drawn once per run
    (sigma a third of the IIM-42653 data-sheet offsets, +-0.5 deg/s and +-20 mg) plus a random
    walk b_{k+1} = b_k + sigma_walk sqrt(Ts) w_k, with sigma_walk from PX4's EKF2 bias process
    noise defaults (EKF2_GYR_B_NOISE 1e-3 rad/s^2, EKF2_ACC_B_NOISE 3e-3 m/s^3) divided by 10
    (EKF2 tunes them conservatively high). The IMU window (PX4's vehicle_imu): delta angle and
    delta velocity, the readings summed times Ts over the samples since the window began
    (windows of `quadwire.signals.IMU_INTEG_STEPS` steps, k % 10 == 0 starts one), with their
    dt: what the autopilot's EKF predicts with at 100 Hz although it takes one SENSORS a boundary.
magnetometer (100 Hz)
    the fixed Earth field (NED 0.21, 0.015, 0.43 gauss, as the autopilot's messages assume)
    rotated into the body, white noise 1e-4 gauss (x500_base/model.sdf, after the IIS2MDC).
barometer (50 Hz)
    ISA troposphere (`isa_pressure`) at the true altitude AMSL, white noise 3 Pa
    (x500_base/model.sdf) and a drift growing at a constant rate (PX4's SensorBaroSim model,
    `baro_drift_pa_s`, 0 by default as there); temperature ISA at the altitude.
GNSS (8 Hz, 0.1 s latency)
    PX4's SensorGpsSim: first-order Gauss-Markov noise on position (x_{n+1} = 0.76 x_n +
    0.02 * 0.8 w_n [m] per sample, down 1.5x) and velocity (0.54, 0.4 * 0.05 [m/s], down 1.2x),
    3D fix, eph 0.9 m, epv 1.78 m, 10 satellites; latency of ArduPilot's SIM_GPS_LAG_MS (100 ms).

Failures (`SensorModel.inject`; MAV_CMD_INJECT_FAILURE's types, `quadwire.wire.SensorFailure`):
OFF no new samples (valid bit cleared, GNSS no fix); STUCK the last values, still arriving;
GARBAGE Gaussian junk of `GARBAGE_SCALE` (on the IMU: that noise added to the reading); WRONG a
constant offset (`WRONG_OFFSET`; GNSS as
PX4's failure injection: +1 deg lat/lon, +100 m, velocity +5 N, -8 E, +2 D m/s); SLOW one
sample in ten (the IMU's: the mean of its ten, `SLOW_FACTOR`); DELAYED (GNSS only) 0.5 s more
latency; INTERMITTENT off every second half
second; DRIFT a bias growing at a constant rate from the onset, b(t) = rate (t - t_on), on every
axis (`DRIFT_RATE`; GNSS: North), gone when the failure is cleared. Pure: no clock, no transport.

The IMU's GARBAGE and WRONG magnitudes. PX4's test_hold_altitude_through_imu_failure flies
"IMU bias, noise and drift" with "the default SYS_FAIL_{G,A}_* magnitudes"; those defaults are
in no PX4 source read for this model (the one other trace, PX4's two-IMU failover test, sets
SYS_FAIL_A_BIAS to 7 m/s^2 to be "far beyond what the estimator can learn (EKF2_ABL_LIM)", so
its default is less). So, on the IMU, GARBAGE is noise on the reading (the true value still in
it), sigma 0.5 rad/s and 10 m/s^2 per sample (about 500 mrad/s and 1000 mG in SCALED_IMU, six
and 25 times the healthy hover's, more than the twice that PX4's test asks; a gyro of 1 rad/s
left the vehicle shaking past twice the healthy std for the 3 s after the clear in one PX4 run), and WRONG a bias
EKF2 can learn: 0.4 m/s^2 (EKF2_ABL_LIM) and 0.05 rad/s (a third of EKF2_GYR_B_LIM; 0.1 rad/s
took the default vehicle's estimate 8 m off in that test, measured). They were junk in place
of the reading, 10 rad/s and 50 m/s^2 (an accelerometer reading zero-mean junk says free fall),
and offsets of 0.5 rad/s and 3 m/s^2.

DRIFT's rates and where they come from. PX4's IMU drift (its test_hold_altitude_through_imu_failure,
"the default SYS_FAIL_{G,A}_* magnitudes") is newer than the PX4 sources read for this model, so
the IMU drifts at the bias process noise of PX4's EKF2 read as a rate (EKF2_GYR_B_NOISE
1e-3 rad/s^2, EKF2_ACC_B_NOISE 3e-3 m/s^3: the drift its bias states are tuned to learn;
0.02 rad/s and 0.06 m/s^2 after that test's 20 s). A gyro drifting to EKF2_GYR_B_LIM (0.15 rad/s)
in those 20 s (7.5e-3 rad/s^2) is more than the navigation EKF follows: with QP_NAV_SRC 1 its
attitude and velocity diverge after ~9 s and the vehicle flies away (measured; MAVLINK.md).
The magnetometer drifts to the mag bias limit of EKF2 (Ekf::getMagBiasLimit(), 0.5 gauss) in
those 20 s: 0.025 gauss/s. The GNSS drift is PX4's simulated-GPS drift
(simulation/failure_injection, FailureInjection::handle_gps_failure) for a vehicle at rest: the
fix runs North at 0.5 m/s and the reported velocity with it (PX4 scales a ground speed over
1 m/s by 10 % along and across the track instead; not modelled). The barometer's is the peak
rate of PX4's GNSS-altitude drift (the same file, kDriftMagnitude 5 m/s) held constant: the
pressure falls at 5 m/s times the ISA gradient at the origin (about 57 Pa/s at 488 m), so the
baro height climbs 5 m/s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from quadwire.compiled import bound
from quadwire.plant_config import GNSS_FIX_SATELLITES
from quadwire.signals import (
    IMU_INTEG_STEPS,
    R_ACCEL,
    R_DANG,
    R_DT_ANG,
    R_DT_VEL,
    R_DVEL,
    R_EPH,
    R_EPV,
    R_FIX_TYPE,
    R_GNSS_POS,
    R_GNSS_VEL,
    R_GYRO,
    R_MAG,
    R_PRESSURE,
    R_SATELLITES,
    R_T_BARO,
    R_T_GNSS,
    R_T_IMU,
    R_T_MAG,
    R_TEMPERATURE,
    R_VALID,
    RAW_SENSOR_FIELDS,
)
from quadwire.wire import SensorFailure, SensorUnit

__all__ = ["SensorConfig", "SensorModel", "isa_pressure", "isa_pressure_gradient", "isa_temperature",
           "vehicle_sensors", "SENSOR_STREAM", "NO_SENSORS", "DRIFT_RATE"]

SENSOR_STREAM = 0x5E45
"""Spawn key of the sensors' random stream: `np.random.SeedSequence([seed, SENSOR_STREAM])`,
independent of the plant's `PCG64(seed)` (the paper's noise)."""

ISA_P0, ISA_T0, ISA_LAPSE = 101325.0, 288.15, 0.0065
"""ISA sea-level pressure [Pa], temperature [K], tropospheric lapse rate [K/m]."""
ISA_EXPONENT = 9.80665 * 0.0289644 / (8.31432 * ISA_LAPSE)
"""g0 M / (R L) = 5.25588 (US Standard Atmosphere 1976 constants)."""
EARTH_RADIUS = 6371000.0
"""Mean Earth radius [m] (PX4's CONSTANTS_RADIUS_OF_EARTH), for WRONG's 1 deg offsets."""
MAG_NED_GAUSS = (0.21, 0.015, 0.43)
"""The Earth's field at the origin [gauss] (NED; roughly Zurich's, PX4 SITL's home)."""
GARBAGE_SCALE = (0.5, 10.0, 1.0, 2.0e4, 1.0e4, 30.0)
"""Standard deviation of GARBAGE per unit: gyro [rad/s], accel [m/s^2] (noise added to the
reading: module docstring), mag [gauss], baro [Pa], GNSS position [m] and velocity [m/s]
(junk in place of the reading)."""
WRONG_OFFSET = (0.05, 0.4, 0.3, 1200.0)
"""WRONG's offset on every axis of gyro [rad/s], accel [m/s^2], mag [gauss] and on baro [Pa]
(about 100 m of altitude); GNSS: PX4's offsets (module docstring). The IMU's: module
docstring."""
DRIFT_RATE = (1.0e-3, 3.0e-3, 0.5 / 20.0, 5.0, 0.5)
"""DRIFT's rate per unit: gyro [rad/s^2], accel [m/s^3], mag [gauss/s] on every axis, baro
height [m/s] (the pressure falls by it times the ISA gradient at the origin), GNSS position
North [m/s] with its velocity North [m/s] (module docstring: the sources)."""
SLOW_FACTOR = 10
"""SLOW: one sample in this many. A SLOW gyro or accelerometer still samples at the step
internally and outputs the mean of its samples since its last output (the decimation filter of
an IMU at a lower output data rate): a single ground-contact spike read as a whole output
period's acceleration took the EKF's velocity off at touchdown (EKF-LQR landing, measured)."""
DELAYED_S = 0.5
"""DELAYED: extra GNSS latency [s]."""
INTERMITTENT_PERIOD_S = 1.0
"""INTERMITTENT: off during the second half of every period [s] after the onset."""
N_NOISE = 24
"""Standard normals drawn per step (all of them, whatever the rates and faults: the stream's
position is the step)."""
_N_UNITS = len(SensorUnit)
_GNSS_RING = 256


def isa_temperature(alt_amsl: float) -> float:
    """ISA troposphere temperature [K] at altitude `alt_amsl` [m]: T0 - L h."""
    return ISA_T0 - ISA_LAPSE * alt_amsl


def isa_pressure(alt_amsl: float) -> float:
    """ISA troposphere static pressure [Pa] at `alt_amsl` [m]: p0 (1 - L h / T0)^(g0 M / (R L))."""
    return ISA_P0 * (1.0 - ISA_LAPSE * alt_amsl / ISA_T0) ** ISA_EXPONENT


def isa_pressure_gradient(alt_amsl: float) -> float:
    """-dp/dh of `isa_pressure` at `alt_amsl` [Pa/m] (positive): p g0 M / (R T) = p n L / T."""
    return isa_pressure(alt_amsl) * ISA_EXPONENT * ISA_LAPSE / isa_temperature(alt_amsl)


@dataclass(frozen=True)
class SensorConfig:
    """The plant's sensors (module docstring: sources of the defaults).

    Attributes
    ----------
    enabled : bool
        Publish raw sensors at all (False: the paper's plant, no SENSORS messages).
    gyro_noise, accel_noise_xy, accel_noise_z : float
        White noise per IMU sample [rad/s], [m/s^2].
    gyro_bias, accel_bias : float
        Standard deviation of the constant turn-on bias per axis [rad/s], [m/s^2].
    gyro_bias_walk, accel_bias_walk : float
        Bias random-walk density [rad/s/sqrt(s)], [m/s^2/sqrt(s)].
    mag_noise : float
        [gauss] per sample.
    mag_rate, baro_rate, gnss_rate : float
        Sample rates [Hz] (divisors of 1 / Ts).
    baro_noise : float
        [Pa] per sample.
    baro_drift_pa_s : float
        Constant drift rate of the pressure [Pa/s].
    origin_alt_m : float
        Altitude AMSL of the plant's origin [m] (the barometer's ISA; the autopilot's QP_HOME_ALT).
    gnss_pos_markov, gnss_pos_noise, gnss_vel_markov, gnss_vel_noise : float
        Gauss-Markov coefficient per sample [-] and driving noise per sample [m], [m/s]
        (horizontal; down 1.5x and 1.2x).
    gnss_latency : float
        [s] from measurement to output.
    gnss_eph, gnss_epv : float
        Reported accuracies [m].
    gnss_satellites : int
        Satellites used (PX4 SIH's SIM_GPS_USED): a 3D fix from
        `quadwire.plant_config.GNSS_FIX_SATELLITES` on, no fix below (`SensorModel.set_satellites`
        changes it in flight).
    """

    enabled: bool = True
    gyro_noise: float = 8.726646e-4
    accel_noise_xy: float = 6.37e-3
    accel_noise_z: float = 6.86e-3
    gyro_bias: float = math.radians(0.5) / 3.0
    accel_bias: float = 0.020 * 9.80665 / 3.0
    gyro_bias_walk: float = 1.0e-4
    accel_bias_walk: float = 3.0e-4
    mag_noise: float = 1.0e-4
    mag_rate: float = 100.0
    baro_noise: float = 3.0
    baro_rate: float = 50.0
    baro_drift_pa_s: float = 0.0
    origin_alt_m: float = 488.0
    gnss_rate: float = 8.0
    gnss_pos_markov: float = 0.76
    gnss_pos_noise: float = 0.02 * 0.8
    gnss_vel_markov: float = 0.54
    gnss_vel_noise: float = 0.4 * 0.05
    gnss_latency: float = 0.1
    gnss_eph: float = 0.9
    gnss_epv: float = 1.78
    gnss_satellites: int = 10

    def __post_init__(self):
        for name in ("gyro_noise", "accel_noise_xy", "accel_noise_z", "gyro_bias", "accel_bias", "gyro_bias_walk",
                     "accel_bias_walk", "mag_noise", "baro_noise", "gnss_pos_noise", "gnss_vel_noise"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, not {v!r}")
        for name in ("gnss_pos_markov", "gnss_vel_markov"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"{name} must be in [0, 1)")
        for name in ("mag_rate", "baro_rate", "gnss_rate"):
            if not 0.0 < getattr(self, name) <= 1000.0:
                raise ValueError(f"{name} must be in (0, 1000] Hz")
        if not 0.0 <= self.gnss_latency <= 10.0:
            raise ValueError("gnss_latency must be in [0, 10] s")
        if not 0 <= self.gnss_satellites <= 50:
            raise ValueError("gnss_satellites must be in [0, 50]")


NO_SENSORS = SensorConfig(enabled=False)
"""The paper's plant: no raw sensors."""

SENSOR_MEMORY = np.dtype([
    # constants
    ("Ts", np.float64),                  # step [s]
    ("g", np.float64),                   # gravity [m/s^2]
    ("sig_gyro", np.float64),            # gyro white noise std [rad/s]
    ("sig_axy", np.float64),             # accelerometer white noise std, x and y [m/s^2]
    ("sig_az", np.float64),              #   z [m/s^2]
    ("walk_gyro", np.float64),           # gyro bias random walk [rad/s / sqrt(s)]
    ("walk_acc", np.float64),            # accelerometer bias random walk [m/s^2 / sqrt(s)]
    ("sig_mag", np.float64),             # magnetometer white noise std [gauss]
    ("sig_baro", np.float64),            # barometer white noise std [Pa]
    ("drift", np.float64),               # barometer drift [Pa/s] (`SensorConfig.baro_drift_pa_s`)
    ("alt0", np.float64),                # origin altitude AMSL [m]
    ("gm_pa", np.float64),               # GNSS position Gauss-Markov coefficient
    ("gm_ps", np.float64),               #   its driving noise std [m]
    ("gm_va", np.float64),               # GNSS velocity Gauss-Markov coefficient
    ("gm_vs", np.float64),               #   its driving noise std [m/s]
    ("every_mag", np.int64),             # steps between magnetometer samples
    ("every_baro", np.int64),            #   barometer
    ("every_gnss", np.int64),            #   GNSS fixes
    ("lag_gnss", np.float64),            # GNSS latency [steps]
    ("eph", np.float64),                 # GNSS accuracies reported with a fix [m]
    ("epv", np.float64),
    ("sats", np.int64),                  # satellites used (`SensorModel.set_satellites`)
    ("field", np.float64, (3,)),         # Earth field ENU [gauss]
    ("every_integ", np.int64),           # steps of an IMU integration window (IMU_INTEG_STEPS)
    ("drift_baro", np.float64),          # DRIFT's pressure rate [Pa/s] (negative: the height climbs)
    # state
    ("v_prev", np.float64, (3,)),        # velocity of the previous step ENU [m/s]
    ("have_prev", np.bool_),             # v_prev is there (False before the first step)
    ("b_gyro", np.float64, (3,)),        # gyro bias FLU [rad/s]
    ("b_acc", np.float64, (3,)),         # accelerometer bias FLU [m/s^2]
    ("gm_pos", np.float64, (3,)),        # Gauss-Markov position noise ENU [m]
    ("gm_vel", np.float64, (3,)),        # Gauss-Markov velocity noise ENU [m/s]
    ("ring_head", np.int64),             # next GNSS ring slot to write (mod _GNSS_RING)
    ("ring_tail", np.int64),             # oldest pending ring slot
    ("ring_due", np.float64, (_GNSS_RING,)),      # GNSS ring: step the fix is released at
    ("ring_t", np.float64, (_GNSS_RING,)),        #   time it was measured at [s]
    ("ring_pos", np.float64, (_GNSS_RING, 3)),    #   position ENU [m]
    ("ring_vel", np.float64, (_GNSS_RING, 3)),    #   velocity ENU [m/s]
    ("fail", np.int64, (_N_UNITS,)),     # SensorFailure per unit (SensorUnit order)
    ("fail_k0", np.int64, (_N_UNITS,)),  # step of its onset
    ("slow_gyro", np.float64, (3,)),     # a SLOW gyro's reading of this step (its internal sample)
    ("slow_acc", np.float64, (3,)),      # the same, accelerometer
    ("slow_sum", np.float64, (2, 3)),    # the sums of those since its last output (gyro, accel)
    ("slow_n", np.float64, (2,)),        # how many (gyro, accel)
], align=True)
"""`SensorModel.memory`: the sensor model's constants and state, one record (a one-element array:
one argument for the compiled step), read by name in the kernels (`m.b_gyro`: a record field
compiles to the flat array's constant-offset load)."""

OK, OFF, STUCK, GARBAGE, WRONG, SLOW, DELAYED, INTERMITTENT, DRIFT = (int(f) for f in SensorFailure)
GYRO, ACCEL, MAG, BARO, GPS = (int(u) for u in SensorUnit)


@numba.njit(cache=True)
def _rotation(phi, theta, psi):
    """R = Rz(psi) Ry(theta) Rx(phi) row by row: body FLU -> world ENU (the thrust axis of eq.
    (2) is its last column). A tuple: no allocation in the 1 kHz call."""
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    return (cpsi * cth, cpsi * sth * sphi - spsi * cphi, cpsi * sth * cphi + spsi * sphi,
            spsi * cth, spsi * sth * sphi + cpsi * cphi, spsi * sth * cphi - cpsi * sphi,
            -sth, cth * sphi, cth * cphi)


@numba.njit(cache=True)
def _to_body(R, wx, wy, wz, out, at):
    """out[at:at+3] = R^T w (world ENU -> body FLU); R as `_rotation` gives it."""
    for i in range(3):
        out[at + i] = R[i] * wx + R[3 + i] * wy + R[6 + i] * wz


@numba.njit(cache=True)
def _alive(m, unit, k):
    """Whether `unit` works at step k: not OFF, nor in the off half of an INTERMITTENT period
    (m: the SENSOR_MEMORY record)."""
    f = m.fail[unit]
    if f == OFF:
        return False
    if f == INTERMITTENT:
        period = int(round(INTERMITTENT_PERIOD_S / m.Ts))
        return (k - m.fail_k0[unit]) % period < period // 2
    return True


@numba.njit(cache=True)
def _sampling(m, unit, k, every):
    """Whether `unit` delivers a sample at step k (its rate, SLOW, OFF, INTERMITTENT)."""
    if not _alive(m, unit, k):
        return False
    if m.fail[unit] == SLOW:
        every *= SLOW_FACTOR
    return k % every == 0


@numba.njit(cache=True)
def _drifted(m, unit, k):
    """Time since `unit`'s DRIFT began at step k [s] (0 unless it drifts)."""
    if m.fail[unit] != DRIFT:
        return 0.0
    return float(k - m.fail_k0[unit]) * m.Ts


@numba.njit(cache=True)
def _vector(out, at, m, unit, k, noise, col, sig_x, sig_y, sig_z, garbage, wrong):
    """Noise and a GARBAGE / WRONG / DRIFT failure onto out[at:at+3] (the true value already there).

    GARBAGE on the IMU is noise on the reading (PX4's IMU garbage: "noise", the true value still
    in it); on the magnetometer it replaces the reading."""
    f = m.fail[unit]
    if f == GARBAGE:
        if unit <= ACCEL:
            sig_x, sig_y, sig_z = math.hypot(sig_x, garbage), math.hypot(sig_y, garbage), math.hypot(sig_z, garbage)
        else:
            for i in range(3):
                out[at + i] = garbage * noise[col + i]
            return
    out[at] += sig_x * noise[col]
    out[at + 1] += sig_y * noise[col + 1]
    out[at + 2] += sig_z * noise[col + 2]
    if f == WRONG:
        for i in range(3):
            out[at + i] += wrong
    elif f == DRIFT:
        b = DRIFT_RATE[unit] * _drifted(m, unit, k)
        for i in range(3):
            out[at + i] += b


@numba.njit(cache=True)
def sensor_step(memory, out, noise_block, row, x, k):
    """The raw sensors of step k from the true state x (`quadwire.signals.STATE_FIELDS`) into
    `out` (RAW_SENSOR_FIELDS), advancing the biases, drifts, Gauss-Markov states and the GNSS
    latency ring in `memory` (a one-record SENSOR_MEMORY array); row `row` of `noise_block`
    holds this step's N_NOISE standard normals.

    Values of a sensor that delivers no sample this step (its rate, OFF, SLOW, INTERMITTENT)
    or that is STUCK are left as they are in `out`; its t_* field says when it last sampled.
    """
    m = memory[0]
    noise = noise_block[row]
    t = k * m.Ts
    R = _rotation(x[6], x[7], x[8])
    valid = _imu(m, out, noise, x, k, t, R)
    valid |= _mag(m, out, noise, k, t, R)
    valid |= _baro(m, out, noise, x, k, t)
    valid |= _gnss(x, k, t, m, noise, out)
    out[R_VALID] = valid


@numba.njit(cache=True)
def _imu(m, out, noise, x, k, t, R):
    """Gyro (ZYX kinematics: Euler rates -> body rates) and accelerometer (the specific force of
    the last step, rotated into the body), each with its bias; the biases walk every step
    (whatever the faults: the stream stays the step's). Returns their VALID_* bits."""
    Ts, g = m.Ts, m.g
    b_gyro, b_acc, v_prev = m.b_gyro, m.b_acc, m.v_prev
    for i in range(3):
        b_gyro[i] += m.walk_gyro * math.sqrt(Ts) * noise[6 + i]
        b_acc[i] += m.walk_acc * math.sqrt(Ts) * noise[9 + i]
    valid = 0
    if m.fail[GYRO] == SLOW:
        if _alive(m, GYRO, k):
            _gyro(m, m.slow_gyro, 0, noise, x, k)
            _slow_sum(m, 0, m.slow_gyro)
        if _sampling(m, GYRO, k, 1):
            _slow_out(m, 0, out, R_GYRO)
            out[R_T_IMU] = t
    elif _sampling(m, GYRO, k, 1):
        if m.fail[GYRO] != STUCK:
            _gyro(m, out, R_GYRO, noise, x, k)
        out[R_T_IMU] = t
    if _alive(m, GYRO, k):
        valid |= 1
    if m.have_prev:
        ax = (x[3] - v_prev[0]) / Ts
        ay = (x[4] - v_prev[1]) / Ts
        az = (x[5] - v_prev[2]) / Ts
    else:
        ax = ay = az = 0.0
    for i in range(3):
        v_prev[i] = x[3 + i]
    m.have_prev = True
    if m.fail[ACCEL] == SLOW:
        if _alive(m, ACCEL, k):
            _accel(m, m.slow_acc, 0, noise, R, ax, ay, az + g, k)
            _slow_sum(m, 1, m.slow_acc)
        if _sampling(m, ACCEL, k, 1):
            _slow_out(m, 1, out, R_ACCEL)
            out[R_T_IMU] = t
    elif _sampling(m, ACCEL, k, 1):
        if m.fail[ACCEL] != STUCK:
            _accel(m, out, R_ACCEL, noise, R, ax, ay, az + g, k)
        out[R_T_IMU] = t
    if _alive(m, ACCEL, k):
        valid |= 2
    _integrate(m, out, k, Ts)
    return valid


@numba.njit(cache=True)
def _gyro(m, out, at, noise, x, k):
    """The gyro's reading of step k into out[at:at+3]: ZYX kinematics (Euler rates -> body
    rates), its bias, noise and failure."""
    sphi, cphi = math.sin(x[6]), math.cos(x[6])
    sth, cth = math.sin(x[7]), math.cos(x[7])
    b = m.b_gyro
    out[at] = x[9] - x[11] * sth + b[0]
    out[at + 1] = x[10] * cphi + x[11] * sphi * cth + b[1]
    out[at + 2] = -x[10] * sphi + x[11] * cphi * cth + b[2]
    s = m.sig_gyro
    _vector(out, at, m, GYRO, k, noise, 0, s, s, s, GARBAGE_SCALE[0], WRONG_OFFSET[0])


@numba.njit(cache=True)
def _accel(m, out, at, noise, R, fx, fy, fz, k):
    """The accelerometer's reading of step k into out[at:at+3]: the world specific force
    (fx, fy, fz) ENU rotated into the body, its bias, noise and failure."""
    _to_body(R, fx, fy, fz, out, at)
    b = m.b_acc
    for i in range(3):
        out[at + i] += b[i]
    sxy = m.sig_axy
    _vector(out, at, m, ACCEL, k, noise, 3, sxy, sxy, m.sig_az, GARBAGE_SCALE[1], WRONG_OFFSET[1])


@numba.njit(cache=True)
def _slow_sum(m, which, sample):
    """A SLOW IMU sensor's internal sample (m.slow_gyro or m.slow_acc) into its sums (which: 0
    gyro, 1 accel)."""
    for i in range(3):
        m.slow_sum[which, i] += sample[i]
    m.slow_n[which] += 1.0


@numba.njit(cache=True)
def _slow_out(m, which, out, at):
    """A SLOW IMU sensor's output: the mean of its samples since the last, into out[at:at+3]."""
    n = m.slow_n[which]
    if n > 0.0:
        for i in range(3):
            out[at + i] = m.slow_sum[which, i] / n
            m.slow_sum[which, i] = 0.0
    m.slow_n[which] = 0.0


@numba.njit(cache=True)
def _integrate(m, out, k, Ts):
    """The IMU window (PX4's vehicle_imu): gyro and accelerometer readings summed times Ts over
    the samples delivered since the window began (k % IMU_INTEG_STEPS == 0 starts one); a
    sensor that delivered none (OFF) leaves its dt at 0, a SLOW one integrates the samples it
    gave (its dt says how long that is)."""
    if k % m.every_integ == 0:
        out[R_DT_ANG] = out[R_DT_VEL] = 0.0
        for i in range(3):
            out[R_DANG + i] = out[R_DVEL + i] = 0.0
    if _sampling(m, GYRO, k, 1):
        out[R_DT_ANG] += Ts
        for i in range(3):
            out[R_DANG + i] += out[R_GYRO + i] * Ts
    if _sampling(m, ACCEL, k, 1):
        out[R_DT_VEL] += Ts
        for i in range(3):
            out[R_DVEL + i] += out[R_ACCEL + i] * Ts


@numba.njit(cache=True)
def _mag(m, out, noise, k, t, R):
    """Magnetometer: the Earth field rotated into the body, at its rate; returns VALID_MAG or 0."""
    if _sampling(m, MAG, k, m.every_mag):
        if m.fail[MAG] != STUCK:
            field = m.field
            _to_body(R, field[0], field[1], field[2], out, R_MAG)
            s = m.sig_mag
            _vector(out, R_MAG, m, MAG, k, noise, 12, s, s, s, GARBAGE_SCALE[2], WRONG_OFFSET[2])
        out[R_T_MAG] = t
    if _alive(m, MAG, k) and out[R_T_MAG] == out[R_T_MAG]:  # sampled, and current between samples
        return 4
    return 0


@numba.njit(cache=True)
def _baro(m, out, noise, x, k, t):
    """Barometer: ISA pressure at the true altitude AMSL, noise and drift, at its rate; ISA
    temperature; returns VALID_BARO or 0."""
    if _sampling(m, BARO, k, m.every_baro):
        f = m.fail[BARO]
        if f != STUCK:
            alt = m.alt0 + x[2]
            if f == GARBAGE:
                p = ISA_P0 + GARBAGE_SCALE[3] * noise[15]
            else:
                p = ISA_P0 * (1.0 - ISA_LAPSE * alt / ISA_T0) ** ISA_EXPONENT + m.sig_baro * noise[15] \
                    + m.drift * t
                if f == WRONG:
                    p += WRONG_OFFSET[3]
                elif f == DRIFT:
                    p += m.drift_baro * _drifted(m, BARO, k)
            out[R_PRESSURE] = p
            out[R_TEMPERATURE] = ISA_T0 - ISA_LAPSE * alt - 273.15
        out[R_T_BARO] = t
    if _alive(m, BARO, k) and out[R_T_BARO] == out[R_T_BARO]:
        return 8
    return 0


@numba.njit(cache=True)
def _gnss_measure(x, k, t, m, noise, f):
    """A fix of step k into the latency ring's next slot (released at k + the latency)."""
    head = m.ring_head
    slot = head % _GNSS_RING
    pos, vel = m.ring_pos[slot], m.ring_vel[slot]
    lag = m.lag_gnss + (round(DELAYED_S / m.Ts) if f == DELAYED else 0.0)
    m.ring_due[slot] = k + lag
    m.ring_t[slot] = t
    if f == GARBAGE:
        for i in range(3):
            pos[i] = GARBAGE_SCALE[4] * noise[16 + i]
            vel[i] = GARBAGE_SCALE[5] * noise[19 + i]
    else:
        gm_pos, gm_vel = m.gm_pos, m.gm_vel
        for i in range(3):
            pos[i] = x[i] + gm_pos[i] * (-1.0 if i == 2 else 1.0)
            vel[i] = x[3 + i] + gm_vel[i] * (-1.0 if i == 2 else 1.0)
        if f == WRONG:  # PX4: lat +1 deg, lon +1 deg, alt +100 m; v_n +5, v_e -8, v_d +2 m/s
            deg = EARTH_RADIUS * math.pi / 180.0
            pos[0] += deg
            pos[1] += deg
            pos[2] += 100.0
            vel[0] += -8.0
            vel[1] += 5.0
            vel[2] += -2.0
        elif f == DRIFT:  # PX4's drift of a fix at rest: North at DRIFT_RATE, the velocity with it
            pos[1] += DRIFT_RATE[GPS] * _drifted(m, GPS, k)
            vel[1] += DRIFT_RATE[GPS]
    m.ring_head = head + 1
    if head + 1 - m.ring_tail > _GNSS_RING:
        m.ring_tail = head + 1 - _GNSS_RING  # the oldest overwritten (a long delay)


@numba.njit(cache=True)
def _gnss(x, k, t, m, noise, out):
    """GNSS: measure at its rate into the latency ring, publish what is due; returns VALID_GNSS or 0."""
    f = m.fail[GPS]
    every = m.every_gnss
    a_p, s_p, a_v, s_v = m.gm_pa, m.gm_ps, m.gm_va, m.gm_vs
    if k % every == 0:  # the receiver's noise evolves per fix, whatever the faults
        scale = (1.0, 1.0, 1.5)
        vscale = (1.0, 1.0, 1.2)
        gm_pos, gm_vel = m.gm_pos, m.gm_vel
        for i in range(3):
            gm_pos[i] = a_p * gm_pos[i] + s_p * scale[i] * noise[16 + i]
            gm_vel[i] = a_v * gm_vel[i] + s_v * vscale[i] * noise[19 + i]
    if _sampling(m, GPS, k, every):
        _gnss_measure(x, k, t, m, noise, f)
    tail, head = m.ring_tail, m.ring_head
    while tail < head and m.ring_due[tail % _GNSS_RING] <= k:
        slot = tail % _GNSS_RING
        out[R_T_GNSS] = m.ring_t[slot]
        if f != STUCK:
            pos, vel = m.ring_pos[slot], m.ring_vel[slot]
            for i in range(3):
                out[R_GNSS_POS + i] = pos[i]
                out[R_GNSS_VEL + i] = vel[i]
        tail += 1
    m.ring_tail = tail
    if not _alive(m, GPS, k) or out[R_T_GNSS] != out[R_T_GNSS]:  # no fix (PX4's no-fix accuracies)
        out[R_FIX_TYPE] = 0.0
        out[R_SATELLITES] = 0.0
        out[R_EPH] = out[R_EPV] = 100.0
        return 0
    if m.sats < GNSS_FIX_SATELLITES:  # too few satellites for a fix (PX4 SIH's SIM_GPS_USED < 4)
        out[R_FIX_TYPE] = 0.0
        out[R_SATELLITES] = m.sats
        out[R_EPH] = out[R_EPV] = 100.0
        return 0
    out[R_FIX_TYPE] = 3.0
    out[R_SATELLITES] = m.sats
    out[R_EPH] = m.eph
    out[R_EPV] = m.epv
    return 16


class SensorModel:
    """The plant's sensors, stepped with it: `update(state, k)` after the plant measured step k.

    Parameters
    ----------
    config : SensorConfig
    seed : int
        The plant's seed; the sensors draw from their own stream of it (`SENSOR_STREAM`).
    Ts : float
        The plant's step [s].
    g : float
        Gravity [m/s^2] (Table 2's).

    Attributes
    ----------
    raw : ndarray (N_RAW_SENSOR,)
        The sensors of the last `update` (RAW_SENSOR_FIELDS); NaN until a sensor first sampled.
    """

    NOISE_BLOCK = 1024
    """Steps of noise drawn at once (the stream does not depend on it)."""

    def __init__(self, config: SensorConfig = SensorConfig(), seed: int = 0, Ts: float = 1e-3, g: float = 9.81):
        self.config = config
        self.Ts = Ts
        c = config
        self.rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, SENSOR_STREAM])))
        self.memory = np.zeros(1, SENSOR_MEMORY)
        """The model's constants and state, one SENSOR_MEMORY record."""
        m = self._m = self.memory[0]
        m["Ts"], m["g"] = Ts, g
        m["sig_gyro"], m["sig_axy"], m["sig_az"] = c.gyro_noise, c.accel_noise_xy, c.accel_noise_z
        m["walk_gyro"], m["walk_acc"] = c.gyro_bias_walk, c.accel_bias_walk
        m["sig_mag"], m["sig_baro"] = c.mag_noise, c.baro_noise
        m["drift"], m["alt0"] = c.baro_drift_pa_s, c.origin_alt_m
        m["gm_pa"], m["gm_ps"] = c.gnss_pos_markov, c.gnss_pos_noise
        m["gm_va"], m["gm_vs"] = c.gnss_vel_markov, c.gnss_vel_noise
        m["every_mag"], m["every_baro"], m["every_gnss"] = (self._every(r)
                                                            for r in (c.mag_rate, c.baro_rate, c.gnss_rate))
        m["lag_gnss"] = round(c.gnss_latency / Ts)
        m["eph"], m["epv"], m["sats"] = c.gnss_eph, c.gnss_epv, c.gnss_satellites
        m["field"] = MAG_NED_GAUSS[1], MAG_NED_GAUSS[0], -MAG_NED_GAUSS[2]
        turn_on = self.rng.standard_normal(6)  # the first draws of the stream: the turn-on biases
        m["b_gyro"] = c.gyro_bias * turn_on[:3]
        m["b_acc"] = c.accel_bias * turn_on[3:]
        m["every_integ"] = IMU_INTEG_STEPS
        m["drift_baro"] = -DRIFT_RATE[BARO] * isa_pressure_gradient(c.origin_alt_m)
        self.raw = np.full(len(RAW_SENSOR_FIELDS), np.nan)
        self.raw[R_VALID] = 0.0
        self.raw[R_DT_ANG:R_DVEL + 3] = 0.0
        self._noise = np.empty((self.NOISE_BLOCK, N_NOISE))
        self._row = self.NOISE_BLOCK  # drawn at the first update
        self._pending: list[tuple[float, int, int]] = []
        """Failures not yet due: (t_on, unit, failure), sorted by time."""
        self._bind()

    def _bind(self) -> None:
        """The compiled step with this model's memory and output bound (`quadwire.compiled.bound`:
        no dispatch per call); the noise block, its row, the state and k are each call's."""
        self._step = bound(sensor_step, self.memory, self.raw,
                           then=(np.zeros((1, N_NOISE)), 0, np.zeros(12), 0))

    def _every(self, rate: float) -> int:
        n = round(1.0 / (rate * self.Ts))
        if n < 1 or abs(n * rate * self.Ts - 1.0) > 1e-9:
            raise ValueError(f"sensor rate {rate:g} Hz is not the step rate divided by an integer")
        return n

    @property
    def gyro_bias(self) -> np.ndarray:
        """The gyro bias now [rad/s] (FLU), turn-on bias plus walk."""
        return self._m["b_gyro"]

    @property
    def accel_bias(self) -> np.ndarray:
        """The accelerometer bias now [m/s^2] (FLU)."""
        return self._m["b_acc"]

    @property
    def satellites(self) -> int:
        """The satellites the GNSS receiver uses now."""
        return int(self._m["sats"])

    def set_satellites(self, n: int) -> str:
        """The GNSS receiver uses `n` satellites from the next step on (PX4 SIH's SIM_GPS_USED:
        a 3D fix from GNSS_FIX_SATELLITES on, no fix below; fixes already in the latency ring
        are reported with the new count); returns the line that reports it."""
        if not 0 <= int(n) <= 50 or n != int(n):
            raise ValueError(f"GNSS satellites {n!r} not an integer in [0, 50]")
        self._m["sats"] = int(n)
        fix = "3D fix" if n >= GNSS_FIX_SATELLITES else "no fix"
        return f"GNSS: {int(n)} satellites used ({fix})"

    def failure(self, unit: SensorUnit) -> SensorFailure:
        """The failure acting on `unit` now."""
        return SensorFailure(int(self._m["fail"][int(unit)]))

    def inject(self, unit: SensorUnit, failure: SensorFailure, k: int, t_on: float | None = None) -> str:
        """Set `unit`'s failure (OK clears it) from step k (now) or from time t_on [s]; returns
        the line that reports it. DELAYED acts on the GNSS only (ValueError otherwise)."""
        unit, failure = SensorUnit(unit), SensorFailure(failure)
        if failure == SensorFailure.DELAYED and unit != SensorUnit.GPS:
            raise ValueError("DELAYED is a GNSS failure")
        if t_on is not None and t_on > k * self.Ts:
            self._pending.append((t_on, int(unit), int(failure)))
            self._pending.sort()
            return f"sensor failure: {unit.name} {failure.name} from t = {t_on:.3f} s"
        self._set(int(unit), int(failure), k)
        return f"sensor failure: {unit.name} {failure.name} at t = {k * self.Ts:.3f} s"

    def _set(self, unit: int, failure: int, k: int) -> None:
        """`unit`'s failure from step k (a SLOW IMU sensor's output period starts afresh)."""
        m = self._m
        m["fail"][unit] = failure
        m["fail_k0"][unit] = k
        if unit in (GYRO, ACCEL):
            m["slow_sum"][unit] = 0.0
            m["slow_n"][unit] = 0.0

    def attach(self, out: np.ndarray) -> None:
        """Measure into `out` from now on (a message's payload, written in place): it takes the
        current values (a STUCK sensor keeps them) and becomes `raw`."""
        out[:] = self.raw
        self.raw = out
        self._bind()

    def warm_up(self) -> None:
        """Load the compiled step (a few hundred ms the first time) on a throwaway twin, with the
        argument types of the shells' calls, so that it does not fall inside a flight."""
        twin = SensorModel(self.config, 0, self.Ts, float(self._m["g"]))
        twin.attach(np.frombuffer(bytearray(8 * len(self.raw)), "<f8"))
        twin.update(np.zeros(12), 0)

    def update(self, state: np.ndarray, k: int) -> np.ndarray:
        """The sensors of step k from the true state of step k; returns `raw` (updated in place)."""
        if self._pending:
            self._due(k)
        row = self._row
        if row == self.NOISE_BLOCK:
            self._noise = self.rng.standard_normal((self.NOISE_BLOCK, N_NOISE))
            row = 0
        self._step(self._noise, row, state, k)
        self._row = row + 1
        return self.raw

    def _due(self, k: int) -> None:
        """Failures whose time has come at step k act from it."""
        while self._pending and self._pending[0][0] <= k * self.Ts + 1e-12:
            _t, unit, failure = self._pending.pop(0)
            self._set(unit, failure, k)


def vehicle_sensors(plant, seed: int, config: SensorConfig | None = None) -> SensorModel:
    """The MAVLink vehicle's raw sensors for `plant` (a `sitl.plant.Plant`): the same model in
    `sitl plant` and in the one-process SITL (`gcs_tools.standalone`), so both publish the same
    stream for the same seed and states. Default `config`: `SensorConfig` with the satellites
    the plant's configuration starts with (`PlantConfig.gnss_satellites`)."""
    if config is None:
        config = SensorConfig(gnss_satellites=plant.config.gnss_satellites)
    return SensorModel(config, seed=seed, Ts=plant.config.Ts, g=plant.params.g)
