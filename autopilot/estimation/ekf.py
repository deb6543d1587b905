"""The navigation EKF: PX4 EKF2's model, states and checks, compiled for the vehicle's boundary.

An error-state extended Kalman filter (Sola, "Quaternion kinematics for the error-state Kalman
filter", 2017, sections 5 and 7; PX4 EKF2's states without wind, terrain and the magnetic field):

* nominal state x (16): position p (NED) [m], velocity v (NED) [m/s], attitude q (unit
  quaternion, body FRD -> NED, scalar first), gyro bias b_g (FRD) [rad/s], accelerometer bias
  b_a (FRD) [m/s^2];
* error state (15) and its covariance P: dp, dv, dtheta (the attitude error as a rotation
  vector in the body, q_true = q (x) exp(dtheta / 2)), db_g, db_a.

Prediction (`predict`), once per IMU window of the plant (`quadwire.signals.IMU_INTEG_STEPS`
steps, 10 ms: EKF2_PREDICT_US; the plant integrates its 1 kHz gyro and accelerometer into the
window's delta angle and delta velocity as PX4's vehicle_imu does, so no sample is lost):

    dtheta' = dtheta_m - b_g dt,    dv' = dv_m - b_a dt                      (Sola 5.4)
    v+ = v + R(q) dv' + g dt,       p+ = p + (v + v+) dt / 2,     q+ = q (x) q{dtheta'}
    P+ = F P F^T + Q,   F = I + G:  dp/dv = I dt,  dv/dtheta = -R [dv']x,  dv/db_a = -R dt,
                                    dtheta/dtheta = I - [dtheta']x,  dtheta/db_g = -I dt
    Q = diag((s_gyr dt)^2, (s_acc dt)^2, (s_bg dt)^2, (s_ba dt)^2)          (EKF2_*_NOISE)

Fusion (`fuse_*`), sequential scalar updates x = x + K nu, P = (I - K H) P, K = P H^T / S,
S = H P H^T + r (Sola 7.2), the error injected into the nominal state (Sola 7.3):

* GNSS position (N, E, D) and velocity (N, E, D), 8 Hz, measured `gnss_latency` (100 ms) before
  they arrive: the innovation is taken against the state at the fix's time of validity (a
  ring of the predicted p, v at every window, linearly interpolated; every correction is also
  applied to the ring, so a later delayed fix does not count it again), the correction applied
  now (the state-buffer form of EKF2's delayed fusion horizon, with the current P);
* barometric height (ISA), D, against its reference taken at the first sample;
* magnetic heading: yaw of the tilt-compensated field minus the declination, H = dpsi/dtheta.

Innovation checks as EKF2's: test ratio nu^2 / (gate^2 S) per axis; horizontal position
(N, E) and the three velocities are accepted or rejected together, as EKF2 does. A rejected
measurement is not fused and is reported (`st.rej_*`). A source not fused for
EKF2_NOAID_TOUT is reset to its next measurement that passes the quality checks (EKF2's reset
when aiding starts): that is also how the filter initialises position, height and yaw. A
height reset after its fusion failed also resets the vertical velocity to the next GNSS fix,
and vertical innovations that stay on one side (within their gates) reset the accelerometer
bias covariance so a bias learnt and gone is un-learnt in seconds (`_vertical_bias_check`), as
EKF2 resets them (isHeightResetRequired, resetAccelBiasCov).

Without an IMU window from a sensor (the gyro or the accelerometer off, or withheld as stale
by the caller: its valid bit cleared) the filter coasts (`_unmeasured`): it predicts with what
the missing sensor would read in flight at constant velocity and attitude (the bias alone, or
R^T (0, 0, -g)), its process noise widened to an unknown acceleration or rate (COAST_ACC_NOISE,
COAST_GYR_NOISE), and fuses on. PX4's EKF2 is driven by the IMU's samples and stops instead;
the vehicle counts this estimate invalid once the IMU has been missing for as long as PX4's
commander takes to find EKF2's output stale (`autopilot.vehicle.navigation.LPOS_STALE_S`), so a
lost IMU ends as PX4's does, while a short dropout neither freezes the estimate under a moving
vehicle nor integrates a rate that is no longer measured (the former prediction on the last
values flew the vehicle off in a hover, measured).

An IMU judged noisy (`_imu_sigma`: a GARBAGE failure, a vibrating mount) widens the process
noise to the noise it shows and freezes its bias states (EKF2's bad-accelerometer answer); a
noisy accelerometer's window is also combined with the specific force of the thrust the vehicle
commands (`_thrust_blend`, `st.f_thrust`), so the velocity does not random-walk with the junk;
a noisy gyro's attitude is held to the vehicle's attitude filter's tilt (`fuse_tilt`, called by
`autopilot.vehicle.navigation.Navigation.tell_tilt`), so the tilt, and the velocity with it, does not.

The one entry point, `ekf_window(x, P, cfg, status, hist, work, raw, k)`, takes the plant's raw sensors
in the core frame (`quadwire.signals.RAW_SENSOR_FIELDS`: FLU body, ENU world) and turns them
into FRD / NED through `autopilot.frames`; the output is read from x (NED) and st.
"""
from __future__ import annotations

import collections
import math

import numba
import numpy as np

from autopilot.frames import enu_to_ned, flu_to_frd
from quadwire import signals as sig

__all__ = ["N_X", "N_ERR", "ekf_window", "fuse_tilt", "new_arrays", "CFG_FIELDS", "EKF_CONFIG", "EKF_STATUS",
           "ST_FIELDS", "StatusValues", "status_values"]

N_X, N_ERR = 16, 15
GNSS_HGT_TIMEOUT = 1.0
"""With EKF2_HGT_REF 1 (GNSS), baro height is fused once GNSS has not been for this long [s]."""
X_P, X_V, X_Q, X_BG, X_BA = 0, 3, 6, 10, 13
E_P, E_V, E_TH, E_BG, E_BA = 0, 3, 6, 9, 12

CFG_FIELDS = ("ts", "window", "g", "gyr_noise", "acc_noise", "gyr_b_noise", "acc_b_noise",
              "gps_p_noise", "gps_v_noise", "baro_noise", "head_noise",
              "gps_p_gate", "gps_v_gate", "baro_gate", "hdg_gate", "noaid_tout",
              "req_eph", "req_nsats", "hgt_ref", "mag_decl",
              "gbias_init", "abias_init", "angerr_init")
"""The filter's configuration (`cfg`), from the EKF2_* parameters (`autopilot.vehicle.navigation`):
ts [s] the plant step; window the steps of an IMU window; g [m/s^2]; noises as EKF2's
(gyro [rad/s], accel [m/s^2], gyro bias [rad/s^2], accel bias [m/s^3], GNSS position [m] and
velocity [m/s], baro [m], heading [rad]); gates [sigma]; noaid_tout [s]; req_eph [m];
req_nsats; hgt_ref (0 baro and GNSS height, 1 GNSS height only); mag_decl [rad] (declination,
east positive); initial sigmas of the gyro bias [rad/s], accel bias [m/s^2], angle [rad]."""
EKF_CONFIG = np.dtype([(name, np.float64) for name in CFG_FIELDS])
"""`cfg` as the kernels read it: one record of CFG_FIELDS (a one-element array; `ekf_window`
takes the array, the steps it calls its record), read by name (`cfg.gyr_noise`)."""

IMU_NOISE_METRICS = np.dtype([
    ("power", np.float64),      # |d_k|^2 low-passed (`VIB_ALPHA`), d_k the change of the window mean
                                # [(rad/s)^2 or (m/s^2)^2]
    ("cross", np.float64),      # d_k . d_{k-1} low-passed, same unit
    ("d", np.float64, (3,)),    # d_k, kept for the next window's cross product (FRD) [rad/s or m/s^2]
], align=True)
"""One IMU sensor's noise metrics (`_vibration`, `_imu_sigma`), a record nested in EKF_STATUS."""

EKF_STATUS = np.dtype([
    ("initialised", np.float64),     # 1 once aligned (`_align`), else 0
    ("t", np.float64),               # time of the state, the end of the last window [s] (-inf: none yet)
    ("k_last", np.float64),          # the last window's step (-1: none)
    ("t_hpos", np.float64),          # the last fusion (or reset) of horizontal position [s] (-inf: never)
    ("t_vpos", np.float64),          # of height [s]
    ("t_vel", np.float64),           # of velocity [s]
    ("t_hdg", np.float64),           # of heading [s]
    ("t_baro_fused", np.float64),    # of baro height [s]
    ("t_gnss_fused", np.float64),    # of GNSS position or velocity [s]
    ("t_mag_seen", np.float64),      # the newest magnetometer sample taken [s] (-inf: none)
    ("t_baro_seen", np.float64),     # the newest baro sample taken [s]
    ("t_gnss_seen", np.float64),     # the newest GNSS fix taken [s]
    ("baro_ref", np.float64),        # the baro height reference [m] (ISA height at the estimate's height 0)
    ("have_baro_ref", np.float64),   # 1 once baro_ref is taken
    ("rej_gps_pos", np.float64),     # 1 when the last check of GNSS horizontal position failed
    ("rej_gps_vel", np.float64),     # of GNSS velocity
    ("rej_baro", np.float64),        # of baro height
    ("rej_mag", np.float64),         # of the heading
    ("rej_gps_quality", np.float64),  # 1 when the last fix failed EKF2_REQ_* (fix type, satellites, eph)
    ("ratio_pos", np.float64),       # test ratios of the last checks (nu^2 / (gate^2 S)) [1]: horizontal position
    ("ratio_vel", np.float64),       # velocity
    ("ratio_hgt", np.float64),       # height (baro, or GNSS with EKF2_HGT_REF 1)
    ("ratio_mag", np.float64),       # heading
    ("innov_p", np.float64, (3,)),   # the last GNSS position innovations (N, E, D) [m]
    ("innov_v", np.float64, (3,)),   # the last GNSS velocity innovations (N, E, D) [m/s]
    ("innov_hgt", np.float64),       # the last height innovation (down) [m]
    ("innov_hdg", np.float64),       # the last heading innovation [rad]
    ("rate", np.float64, (3,)),      # the last window's mean gyro rate (FRD) [rad/s], held when the gyro gave none
    ("fsp", np.float64, (3,)),       # its mean specific force (FRD) [m/s^2], likewise
    ("imu_gap", np.float64),         # 1 when the last window had no gyro or accelerometer sample, or one withheld
                                     # as stale (its valid bit cleared): that window coasted (`_unmeasured`)
    ("hist_head", np.float64),       # the history ring's head (the next row written)
    ("resets_pos", np.float64),      # horizontal position and velocity resets to GNSS
    ("resets_hgt", np.float64),      # height resets
    ("resets_yaw", np.float64),      # heading resets
    ("windows", np.float64),         # windows predicted
    ("gyr_vib", IMU_NOISE_METRICS),  # the gyro's noise metrics (`_vibration`)
    ("acc_vib", IMU_NOISE_METRICS),  # the accelerometer's
    ("imu_noisy", np.float64),       # 1 the gyro, 2 the accelerometer (a sum) judged noisy now (`_imu_sigma`)
    ("t_imu", np.float64),           # the last window with both IMU sensors [s] (-inf: never)
    ("fake_pos", np.float64),        # 1 while the fake position is fused (no horizontal aiding: `_fake_position`)
    ("fake_ne", np.float64, (2,)),   # the position it holds (N, E) [m]
    ("f_thrust", np.float64),        # the specific force of the collective thrust the vehicle commands (T / m
                                     # along body up) [m/s^2], written by the caller before each window (NaN:
                                     # not known, e.g. on the ground): what a noisy accelerometer's window leans on
                                     # (`_thrust_blend`)
    ("f_offset", np.float64, (3,)),  # what the accelerometer reads beyond that thrust model (FRD) [m/s^2], learnt
                                     # while it is not noisy (`_learn_thrust_offset`)
    ("vert_mean_v", np.float64),     # the low-passed normalised vertical GNSS velocity innovation [1]
    ("vert_mean_h", np.float64),     # and height innovation [1] (`_vertical_bias_check`)
    ("t_vert_check", np.float64),    # the fix they last took [s] (-inf: none)
    ("resets_abias", np.float64),    # the accel bias covariance resets they made
    ("resets_vel", np.float64),      # the vertical velocity resets to GNSS after the height's fusion failed
    ("vel_d_reset", np.float64),     # 1 while one is due at the next fix (`fuse_height`)
    ("t_abias_reset", np.float64),   # the last accel bias covariance reset [s] (-inf: never)
    ("horiz_mean_v", np.float64, (2,)),  # the low-passed normalised GNSS velocity innovations (N, E) [1]
    ("horiz_mean_p", np.float64, (2,)),  # and position innovations (N, E) [1] (`_gyro_bias_check`)
    ("t_horiz_check", np.float64),   # the fix they last took [s] (-inf: none)
    ("resets_gbias", np.float64),    # the gyro bias covariance resets they made
    ("t_gbias_reset", np.float64),   # the last [s] (-inf: never)
    ("tilt_gap", np.float64),        # how far the attitude filter's roll and pitch are from this filter's [rad],
                                     # written by the vehicle (`Navigation.tell_tilt`; NaN: no attitude filter runs)
], align=True)
"""The filter's status (`st`), one record (a one-element array: `ekf_window` takes the array, the
steps it calls its record), read by name (`st.t_hpos`; from Python `status[0]["t_hpos"]`). float64
throughout, in the order of the flat vector it replaced (ST_FIELDS), so its bytes are the same.
The vectors the kernels loop over (rate, specific force, innovations, the IMU noise metrics of
either sensor, the thrust model's offset, the fake position and the horizontal means) are
sub-arrays (and the noise metrics a nested record), so one helper serves the gyro and the
accelerometer alike (`_imu`, `_vibration`, `_imu_sigma`) without an offset argument."""
ST_FIELDS = EKF_STATUS.names
"""The status's field names (EKF_STATUS), in order."""


def _flat_names(dtype: np.dtype, prefix: str = "") -> list[str]:
    """The names of a float64 record's numbers in memory order: a sub-array's entries numbered
    (rate0, rate1, rate2), a nested record's fields prefixed (gyr_vib_power)."""
    names = []
    for name in dtype.names:
        sub = dtype.fields[name][0]
        if sub.names:
            names += _flat_names(sub, f"{prefix}{name}_")
        elif sub.shape:
            names += [f"{prefix}{name}{i}" for i in range(int(np.prod(sub.shape)))]
        else:
            names.append(prefix + name)
    return names


StatusValues = collections.namedtuple("StatusValues", _flat_names(EKF_STATUS))
"""The status as Python floats by name (`status_values`; st.rate0 the first of st.rate): what
the vehicle reads at every boundary, in one conversion rather than a numpy scalar a field."""


def status_values(status: np.ndarray) -> StatusValues:
    """The one-record EKF_STATUS array `status` as a StatusValues (a copy, floats)."""
    return StatusValues._make(status.view(np.float64).tolist())

GYR_B_LIM, ABL_LIM = 0.15, 0.4
"""Limits of the gyro [rad/s] and accelerometer [m/s^2] bias estimates per axis: PX4's
EKF2_GYR_B_LIM and EKF2_ABL_LIM defaults. In hover a tilt error and a horizontal accel bias
look alike; without the limit a gyro bias (IMU WRONG) was learnt as a 2.7 m/s^2 accel bias and
the estimate flew off."""
VIB_ALPHA = 0.05
"""Weight of a window in the IMU noise metrics (`_vibration`; a 0.2 s time constant at 100 Hz:
a noisy IMU is seen within a few windows and forgotten as fast once clean again)."""
VIB_NOISY, VIB_WHITE = 5.0, -0.25
"""An IMU sensor is judged noisy while the noise its metrics show is more than VIB_NOISY times
EKF2_GYR_NOISE (EKF2_ACC_NOISE) and its changes between windows alternate as white noise's do
(their correlation below VIB_WHITE; white noise: -0.5). The second test tells noise from a
vehicle that really turns fast: under the paper's additive fault (-10 N m, -13 N m) the
healthy gyro's changes reach 20 rad/s, far more than a GARBAGE gyro's (`sitl.sensors`), but
they are smooth (positively correlated); an attitude prediction that stopped trusting that
gyro lost the vehicle (EKF-LQR flew off, tests/autopilot/vehicle/test_command_matrix.py)."""


COAST_ACC_NOISE = 4.9
"""The acceleration noise [m/s^2] of a window without the accelerometer (`_unmeasured`): PX4
EKF2's BADACC_BIAS_PNOISE, the process noise it falls back to when it cannot trust its
accelerometer."""
COAST_GYR_NOISE = 0.5
"""The rate noise [rad/s] of a window without the gyro, whose attitude is held: the turn it may
miss (0.1 rad/s left an intermittent gyro's hover shaking off; with the outage rule of
`autopilot.vehicle.navigation` the value matters for the first second only)."""


N_HIST = 64
"""Windows of predicted (t, p, v) kept for delayed fusion (0.64 s: GNSS latency and its
DELAYED failure, 0.6 s, fit)."""
H_T, H_P, H_V = 0, 1, 4

EKF_WORK = np.dtype([
    ("FP", np.float64, (N_ERR, N_ERR)),   # F P (`predict`)
    ("out", np.float64, (N_ERR, N_ERR)),  # (F P) F^T
    ("R", np.float64, (3, 3)),            # the attitude's rotation matrix, body FRD -> NED (`_rot`)
    ("A", np.float64, (3, 3)),            # F's block dv/dtheta = -R [u]x
    ("C", np.float64, (3, 3)),            # F's block dtheta/dtheta - I = -[t]x
    ("PH", np.float64, (N_ERR,)),         # P H^T of a scalar fusion (`_fuse`)
    ("H", np.float64, (N_ERR,)),          # the measurement's row H
    ("K", np.float64, (N_ERR,)),          # its gain, then the error it injects
    ("past", np.float64, (6,)),           # p, v (NED) at a measurement's time of validity (`_past`) [m, m/s]
    ("mag", np.float64, (3,)),            # the magnetometer's field (FRD) [gauss]
    ("gnss_p", np.float64, (3,)),         # the GNSS fix's position (NED) [m]
    ("gnss_v", np.float64, (3,)),         # and velocity (NED) [m/s]
], align=True)
"""Scratch of one window (`work`), one record (a one-element array; `ekf_window` passes its
record on), so that a window allocates nothing; nothing in it lasts from one window to the next.
float64 in the order of the flat vector it replaced (the W_* offsets)."""

ISA_P0, ISA_T0, ISA_LAPSE, ISA_EXPONENT = 101325.0, 288.15, 0.0065, 9.80665 * 0.0289644 / (8.31432 * 0.0065)
"""ISA troposphere (US Standard Atmosphere 1976): sea-level pressure [Pa] and temperature [K],
lapse rate [K/m], g0 M / (R L)."""


def new_arrays(cfg: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(x, P, status, hist, work) of a filter that has not initialised (the first window aligns
    it); status and work the one-record EKF_STATUS and EKF_WORK arrays."""
    x = np.zeros(N_X)
    x[X_Q] = 1.0
    P = np.zeros((N_ERR, N_ERR))
    status = np.zeros(1, EKF_STATUS)
    st = status[0]
    for name in ("t_hpos", "t_vpos", "t_vel", "t_hdg", "t_baro_fused", "t_gnss_fused", "t_mag_seen", "t_baro_seen",
                 "t_gnss_seen", "t", "t_imu", "t_vert_check", "t_abias_reset", "t_horiz_check", "t_gbias_reset"):
        st[name] = -math.inf
    st["tilt_gap"] = math.nan
    st["k_last"] = -1.0
    hist = np.full((N_HIST, 7), math.nan)
    return x, P, status, hist, np.zeros(1, EKF_WORK)


# ----------------------------------------------------------------------------- rotations
@numba.njit(cache=True)
def _rot(q, R):
    """R (3x3) = the rotation of unit quaternion q (w, x, y, z): body FRD -> NED."""
    w, a, b, c = q[0], q[1], q[2], q[3]
    R[0, 0] = 1.0 - 2.0 * (b * b + c * c)
    R[0, 1] = 2.0 * (a * b - w * c)
    R[0, 2] = 2.0 * (a * c + w * b)
    R[1, 0] = 2.0 * (a * b + w * c)
    R[1, 1] = 1.0 - 2.0 * (a * a + c * c)
    R[1, 2] = 2.0 * (b * c - w * a)
    R[2, 0] = 2.0 * (a * c - w * b)
    R[2, 1] = 2.0 * (b * c + w * a)
    R[2, 2] = 1.0 - 2.0 * (a * a + b * b)


@numba.njit(cache=True)
def _rotate_by(x, tx, ty, tz):
    """q = q (x) exp(theta / 2) for the body rotation vector theta [rad], renormalised."""
    angle = math.sqrt(tx * tx + ty * ty + tz * tz)
    if angle > 1e-12:
        s = math.sin(0.5 * angle) / angle
        dw, dx, dy, dz = math.cos(0.5 * angle), tx * s, ty * s, tz * s
    else:
        dw, dx, dy, dz = 1.0, 0.5 * tx, 0.5 * ty, 0.5 * tz
    w, a, b, c = x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3]
    nw = w * dw - a * dx - b * dy - c * dz
    na = w * dx + a * dw + b * dz - c * dy
    nb = w * dy - a * dz + b * dw + c * dx
    nc = w * dz + a * dy - b * dx + c * dw
    n = math.sqrt(nw * nw + na * na + nb * nb + nc * nc)
    x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3] = nw / n, na / n, nb / n, nc / n


@numba.njit(cache=True)
def _set_euler(x, roll, pitch, yaw):
    """q of ZYX Euler angles (roll, pitch, yaw) [rad], NED/FRD."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    x[X_Q] = cr * cp * cy + sr * sp * sy
    x[X_Q + 1] = sr * cp * cy - cr * sp * sy
    x[X_Q + 2] = cr * sp * cy + sr * cp * sy
    x[X_Q + 3] = cr * cp * sy - sr * sp * cy


@numba.njit(cache=True)
def euler(x):
    """(roll, pitch, yaw) [rad] of the attitude in x (ZYX, NED/FRD)."""
    w, a, b, c = x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3]
    roll = math.atan2(2.0 * (w * a + b * c), 1.0 - 2.0 * (a * a + b * b))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * b - c * a))))
    yaw = math.atan2(2.0 * (w * c + a * b), 1.0 - 2.0 * (b * b + c * c))
    return roll, pitch, yaw


@numba.njit(cache=True)
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


# ----------------------------------------------------------------------------- prediction
@numba.njit(cache=True)
def predict(x, P, cfg, dtheta, dvel, dt, work, gyr_sigma, acc_sigma):
    """One window: nominal state and covariance (module docstring), IMU delta angle `dtheta`
    [rad] and delta velocity `dvel` [m/s] (FRD, 3-tuples) over dt [s]; `work` the EKF_WORK record;
    gyr_sigma [rad/s] and acc_sigma [m/s^2] the IMU noises Q is built with (`_imu_sigma`)."""
    g = cfg.g
    tx, ty, tz = dtheta[0] - x[X_BG] * dt, dtheta[1] - x[X_BG + 1] * dt, dtheta[2] - x[X_BG + 2] * dt
    ux, uy, uz = dvel[0] - x[X_BA] * dt, dvel[1] - x[X_BA + 1] * dt, dvel[2] - x[X_BA + 2] * dt
    R = work.R
    _rot(x[X_Q:X_Q + 4], R)
    for i in range(3):
        dv = R[i, 0] * ux + R[i, 1] * uy + R[i, 2] * uz + (g * dt if i == 2 else 0.0)
        v_old = x[X_V + i]
        x[X_V + i] = v_old + dv
        x[X_P + i] += (v_old + x[X_V + i]) * 0.5 * dt
    _rotate_by(x, tx, ty, tz)
    # F's blocks (F = I + G): A = -R [u]x (dv/dtheta), B = -R dt (dv/db_a), C = -[t]x (dtheta/dtheta)
    A = work.A
    for i in range(3):
        A[i, 0] = -(R[i, 1] * uz - R[i, 2] * uy)
        A[i, 1] = -(R[i, 2] * ux - R[i, 0] * uz)
        A[i, 2] = -(R[i, 0] * uy - R[i, 1] * ux)
    C = work.C
    C[0, 0] = C[1, 1] = C[2, 2] = 0.0
    C[0, 1], C[0, 2], C[1, 0], C[1, 2], C[2, 0], C[2, 1] = tz, -ty, -tz, tx, ty, -tx
    FP = work.FP  # F P, row by row (G is sparse: rows of p, v, theta)
    FP[:, :] = P
    for j in range(N_ERR):
        for i in range(3):
            FP[E_P + i, j] += dt * P[E_V + i, j]
            s = 0.0
            c = 0.0
            for m in range(3):
                s += A[i, m] * P[E_TH + m, j] - R[i, m] * dt * P[E_BA + m, j]
                c += C[i, m] * P[E_TH + m, j]
            FP[E_V + i, j] += s
            FP[E_TH + i, j] += c - dt * P[E_BG + i, j]
    out = work.out  # (F P) F^T, column by column
    out[:, :] = FP
    for i in range(N_ERR):
        for j in range(3):
            out[i, E_P + j] += dt * FP[i, E_V + j]
            s = 0.0
            c = 0.0
            for m in range(3):
                s += A[j, m] * FP[i, E_TH + m] - R[j, m] * dt * FP[i, E_BA + m]
                c += C[j, m] * FP[i, E_TH + m]
            out[i, E_V + j] += s
            out[i, E_TH + j] += c - dt * FP[i, E_BG + j]
    q_th = (gyr_sigma * dt) ** 2
    q_v = (acc_sigma * dt) ** 2
    q_bg = (cfg.gyr_b_noise * dt) ** 2
    q_ba = (cfg.acc_b_noise * dt) ** 2
    for i in range(N_ERR):
        for j in range(i, N_ERR):
            s = 0.5 * (out[i, j] + out[j, i])
            P[i, j] = s
            P[j, i] = s
    for i in range(3):
        P[E_V + i, E_V + i] += q_v
        P[E_TH + i, E_TH + i] += q_th
        P[E_BG + i, E_BG + i] += q_bg
        P[E_BA + i, E_BA + i] += q_ba


@numba.njit(cache=True)
def _unmeasured(x, cfg, dt, work, gyro_in, accel_in, dtheta, dvel):
    """The IMU delta angle and delta velocity the window predicts with when a sensor gave none
    (`gyro_in`, `accel_in` False): the gyro's is the estimated bias alone (no rotation: the
    attitude held), the accelerometer's the specific force of flight at constant velocity
    (R^T (0, 0, -g), plus the estimated bias), so the prediction coasts on what it knows."""
    if not gyro_in:
        dtheta = (x[X_BG] * dt, x[X_BG + 1] * dt, x[X_BG + 2] * dt)
    if not accel_in:
        R = work.R
        _rot(x[X_Q:X_Q + 4], R)
        g = cfg.g
        dvel = ((-g * R[2, 0] + x[X_BA]) * dt, (-g * R[2, 1] + x[X_BA + 1]) * dt, (-g * R[2, 2] + x[X_BA + 2]) * dt)
    return dtheta, dvel


# ----------------------------------------------------------------------------- fusion
@numba.njit(cache=True)
def _inject(x, hist, st, dx):
    """The error dx (15) into the nominal state (Sola 7.3) and into the history ring (p, v); the
    biases held within GYR_B_LIM and ABL_LIM."""
    for i in range(3):
        x[X_P + i] += dx[E_P + i]
        x[X_V + i] += dx[E_V + i]
        x[X_BG + i] = min(max(x[X_BG + i] + dx[E_BG + i], -GYR_B_LIM), GYR_B_LIM)
        x[X_BA + i] = min(max(x[X_BA + i] + dx[E_BA + i], -ABL_LIM), ABL_LIM)
    _rotate_by(x, dx[E_TH], dx[E_TH + 1], dx[E_TH + 2])
    for r in range(N_HIST):
        for i in range(3):
            hist[r, H_P + i] += dx[E_P + i]
            hist[r, H_V + i] += dx[E_V + i]


@numba.njit(cache=True)
def _fuse(x, P, hist, st, H, nu, r, work):
    """One scalar measurement: innovation nu, row H (15), noise variance r; returns S."""
    PH = work.PH
    K = work.K
    S = r
    for i in range(N_ERR):
        s = 0.0
        for j in range(N_ERR):
            s += P[i, j] * H[j]
        PH[i] = s
    for i in range(N_ERR):
        S += H[i] * PH[i]
    for i in range(N_ERR):
        K[i] = PH[i] / S * nu
    _inject(x, hist, st, K)
    for i in range(N_ERR):
        K[i] = PH[i] / S
    for i in range(N_ERR):
        for j in range(N_ERR):
            P[i, j] -= K[i] * PH[j]
    for i in range(N_ERR):
        for j in range(i + 1, N_ERR):
            s = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = s
            P[j, i] = s
        if P[i, i] < 1e-12:
            P[i, i] = 1e-12
    return S


@numba.njit(cache=True)
def _past(hist, st, t, out):
    """p, v (NED) at time t [s] from the history ring, interpolated, into out (6); False if t
    is older than the ring (or no entry)."""
    head = int(st.hist_head)
    newer = -1
    for back in range(N_HIST):
        r = (head - 1 - back) % N_HIST
        tr = hist[r, H_T]
        if tr != tr:
            return False
        if tr <= t:
            if newer < 0:
                for i in range(6):
                    out[i] = hist[r, H_P + i]
                return True
            tn = hist[newer, H_T]
            a = (t - tr) / (tn - tr) if tn > tr else 0.0
            for i in range(6):
                out[i] = hist[r, H_P + i] + a * (hist[newer, H_P + i] - hist[r, H_P + i])
            return True
        newer = r
    return False


@numba.njit(cache=True)
def _reset_block(P, e0, n, var):
    """Rows and columns e0..e0+n of P cleared, their diagonal `var` (a state reset)."""
    for i in range(e0, e0 + n):
        for j in range(N_ERR):
            P[i, j] = 0.0
            P[j, i] = 0.0
        P[i, i] = var


VERT_BIAS_TAU = 4.0
"""Time constant [s] of the vertical innovations' means (`_vertical_bias_check`)."""
VERT_BIAS_LIM, VERT_BIAS_MIN = 0.5, 0.25
"""The accel bias covariance is reset when the mean normalised vertical velocity innovation
passes VERT_BIAS_LIM and the height's, of the same sign, VERT_BIAS_MIN. White innovations low-
passed over VERT_BIAS_TAU at 8 Hz have a mean of std 0.125: 0.75 is 6 of them."""


@numba.njit(cache=True)
def _vertical_bias_check(P, cfg, st, nu_vd, s_vd, nu_hd, s_hd, t_meas):
    """PX4 EKF2's accel bias check (checkVerticalAccelerationBias) with its answer, the accel
    bias covariance reset to EKF2_ABIAS_INIT (resetAccelBiasCov), so the bias learns again.

    The trigger: the means of the GNSS vertical velocity and height innovations, each over its
    sigma (nu / sqrt(S)), low-passed over VERT_BIAS_TAU, agree in sign and are far from zero
    (`VERT_BIAS_LIM`, `VERT_BIAS_MIN`): the filter's vertical acceleration is off, each innovation
    within its gate but all on one side. EKF2 fires when the learnt bias sits at EKF2_ABL_LIM
    against the innovations; here a bias learnt and then gone (an accelerometer WRONG cleared)
    left 0.15 m/s^2 of error at 30 sigma of a bias variance that had shrunk to 0.005 m/s^2:
    un-learning at EKF2_ACC_B_NOISE's pace took minutes with the vertical velocity 0.35 m/s off,
    and the landing hovered believing it descended (seed 0, EKF-LQR). Not while the
    accelerometer is judged noisy (its bias states are frozen then)."""
    a = 1.0 if st.t_vert_check == -math.inf else min(1.0, (t_meas - st.t_vert_check) / VERT_BIAS_TAU)
    st.t_vert_check = t_meas
    if int(st.imu_noisy) & 2:
        return
    st.vert_mean_v += a * (nu_vd / math.sqrt(s_vd) - st.vert_mean_v)
    st.vert_mean_h += a * (nu_hd / math.sqrt(s_hd) - st.vert_mean_h)
    m_v, m_h = st.vert_mean_v, st.vert_mean_h
    if t_meas - st.t_abias_reset < VERT_BIAS_TAU:   # one reset at a time: let the bias learn
        return
    if abs(m_v) > VERT_BIAS_LIM and abs(m_h) > VERT_BIAS_MIN and m_v * m_h > 0.0:
        _reset_block(P, E_BA, 3, cfg.abias_init ** 2)
        _reset_block(P, E_V + 2, 1, cfg.gps_v_noise ** 2)
        st.vert_mean_v = st.vert_mean_h = 0.0
        st.t_abias_reset = t_meas
        st.resets_abias += 1


TILT_GAP_MIN = math.radians(3.0)
"""The tilt gap (`st.tilt_gap`: the EKF's roll and pitch against the attitude filter's) the gyro
bias check needs (`_gyro_bias_check`). One-signed horizontal innovations come from a tilt error
or from an accelerometer bias alike (an accel DRIFT tripped the check without it and moved
test_sensor_drift's accel figure); a gyro bias tilts the EKF but not the filter, whose angles the
accelerometer pulls back within tau_c (0.3 deg at 0.05 rad/s and 0.1 s), an accel bias both.
Measured (TUNING_3, seed 0, a 10 m hover): 0.23 deg before a WRONG gyro, 2.2 / 3.6 / 4.8 deg 1 /
1.5 / 2 s after it; at most 0.61 deg in an accel DRIFT. At 2 deg the drift sequence of
test_sensor_drift on the EKF with the TUNING_3 defaults tripped it and its accel reading moved
(+0.138 against -0.056 +- 0.025 m/s^2); at 3 deg it does not, the WRONG gyro's figures the same.
NaN (no filter runs: QP_ATT_SRC 0, the measured angles flown): never."""
HORIZ_BIAS_TAU = VERT_BIAS_TAU
"""Time constant [s] of the horizontal innovations' means (`_gyro_bias_check`)."""
HORIZ_BIAS_LIM, HORIZ_BIAS_MIN = 0.5, 0.05
"""The gyro bias and tilt covariances are reset when the mean normalised North or East velocity
innovation passes HORIZ_BIAS_LIM (4 stds of white innovations' mean, 0.125) and the position's on
that axis, of the same sign, HORIZ_BIAS_MIN, while the tilt gap passes TILT_GAP_MIN."""


@numba.njit(cache=True)
def _gyro_bias_check(P, cfg, st, nu_v, s_v, nu_p, s_p, t_meas):
    """The horizontal twin of `_vertical_bias_check`, for the gyro: a gyro bias far outside its
    variance (an IMU WRONG, 0.05 rad/s on every axis, at 45 sigma of the 0.0011 rad/s the bias
    variance had shrunk to in a hover) tilts the attitude, the tilt drives the horizontal velocity
    off and each GNSS fix pulls it back by a tenth (0.6-1.0 m/s off for tens of seconds, 4-6 deg of
    tilt error, the bias learnt at 0.001 rad/s per second): the velocity estimate is a sawtooth at
    the fixes' 8 Hz. When the North or East innovations (velocity nu_v[i] / sqrt(s_v[i]) and
    position, low-passed over HORIZ_BIAS_TAU) sit on one side (`HORIZ_BIAS_LIM`, `HORIZ_BIAS_MIN`),
    the gyro bias covariance of body x and y is reset to EKF2_GBIAS_INIT and the tilt's (North,
    East) to the initial angle error (the bias alone reset ran to its 0.15 rad/s limit), so the
    fixes correct the tilt and the bias learns again. Not while the gyro is judged noisy (its bias
    states are frozen then), nor unless the attitude filter's tilt disagrees (`TILT_GAP_MIN`)."""
    a = 1.0 if st.t_horiz_check == -math.inf else min(1.0, (t_meas - st.t_horiz_check) / HORIZ_BIAS_TAU)
    st.t_horiz_check = t_meas
    if int(st.imu_noisy) & 1:
        return
    trip = False
    for i in range(2):
        st.horiz_mean_v[i] += a * (nu_v[i] / math.sqrt(s_v[i]) - st.horiz_mean_v[i])
        st.horiz_mean_p[i] += a * (nu_p[i] / math.sqrt(s_p[i]) - st.horiz_mean_p[i])
        m_v, m_p = st.horiz_mean_v[i], st.horiz_mean_p[i]
        trip = trip or (abs(m_v) > HORIZ_BIAS_LIM and abs(m_p) > HORIZ_BIAS_MIN and m_v * m_p > 0.0)
    trip = trip and st.tilt_gap > TILT_GAP_MIN
    if not trip or t_meas - st.t_gbias_reset < HORIZ_BIAS_TAU:   # one reset at a time
        return
    _reset_block(P, E_BG, 2, cfg.gbias_init ** 2)   # the body x, y axes: the tilt's in a hover (z: the heading's)
    _reset_block(P, E_TH, 2, cfg.angerr_init ** 2)  # the tilt (North, East)
    for i in range(2):
        st.horiz_mean_v[i] = st.horiz_mean_p[i] = 0.0
    st.t_gbias_reset = t_meas
    st.resets_gbias += 1


TILT_NOISE = math.radians(0.2)
"""Standard deviation [rad] of the attitude filter's tilt as `fuse_tilt` fuses it while the gyro
is judged noisy: twice the leaning filter's own error (attitude_filter (F3): P* = Ts sigma_gyro
sigma_angle, 0.10 deg for GARBAGE against the paper's 0.34 deg angles), for the boundary's
sampling and the error's ~12 ms correlation."""
TILT_GATE = 5.0
"""Innovation gate [sigma] of `fuse_tilt` (a filter restarting on the measured angles, a gap
the leaning filter cannot have, is not fused)."""


@numba.njit(cache=True)
def _down_in_body(x):
    """The NED down axis in body FRD, R^T e_3, of the attitude in x."""
    w, a, b, c = x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3]
    return 2.0 * (a * c - w * b), 2.0 * (b * c + w * a), 1.0 - 2.0 * (a * a + b * b)


@numba.njit(cache=True)
def fuse_tilt(x, P, status, hist, work, roll, pitch):
    """The attitude filter's roll and pitch [rad] (NED/FRD ZYX) as a measurement of the tilt,
    while the gyro is judged noisy (the caller decides: `Navigation.tell_tilt`). The measurement
    is the down axis in the body, z = (-sin pitch, sin roll cos pitch, cos roll cos pitch), against
    h = R^T e_3; with q_true = q (x) exp(dtheta / 2), h_true = h + [h]x dtheta, so its body x and y
    components are two scalar updates of rows 0 and 1 of [h]x (TILT_NOISE, TILT_GATE). Yaw is
    not measured. Returns the number of components fused.

    Why: a GARBAGE gyro (0.5 rad/s a sample) random-walks the EKF's attitude however wide its
    process noise (1.5-2.4 deg of tilt error after PX4's 3 s, TUNING_3 seed 3), the tilt error
    drives the horizontal velocity off (0.27 m/s), the GNSS fixes pull it back only over seconds
    and the outer loops fly that error back after the clear. The leaning attitude filter keeps
    the tilt within ~0.1 deg on the paper's measured angles; with one IMU, it is the attitude
    information left (PX4's EKF2 would fail over to a second IMU). `status` and `work` are the
    one-record EKF_STATUS and EKF_WORK arrays, as `ekf_window` takes them."""
    st, w = status[0], work[0]
    H = w.H
    sp, cp = math.sin(pitch), math.cos(pitch)
    z = (-sp, math.sin(roll) * cp, math.cos(roll) * cp)
    r = TILT_NOISE * TILT_NOISE
    fused = 0
    for axis in range(2):
        h0, h1, h2 = _down_in_body(x)
        H[:] = 0.0
        if axis == 0:   # row 0 of [h]x: (0, -h2, h1)
            H[E_TH + 1], H[E_TH + 2] = -h2, h1
            nu = z[0] - h0
        else:           # row 1: (h2, 0, -h0)
            H[E_TH], H[E_TH + 2] = h2, -h0
            nu = z[1] - h1
        S = r
        for i in range(N_ERR):
            if H[i] != 0.0:
                for j in range(N_ERR):
                    S += H[i] * P[i, j] * H[j]
        if nu * nu > TILT_GATE * TILT_GATE * S:
            continue
        _fuse(x, P, hist, st, H, nu, r, w)
        fused += 1
    return fused


@numba.njit(cache=True)
def fuse_gnss(x, P, cfg, st, hist, z_p, z_v, t_meas, t_now, work):
    """GNSS position z_p [m] and velocity z_v [m/s] (NED) valid at t_meas [s]: delayed fusion
    against the state then, EKF2's checks; a reset when horizontal aiding had stopped."""
    past = work.past
    if not _past(hist, st, t_meas, past):
        return
    r_p = cfg.gps_p_noise ** 2
    r_pd = (1.5 * cfg.gps_p_noise) ** 2  # EKF2: vertical GNSS noise 1.5x the horizontal
    r_v = cfg.gps_v_noise ** 2
    if t_now - st.t_hpos > cfg.noaid_tout:  # (re)start of GNSS aiding: reset p_N, p_E, v
        for i in range(5):  # x_new = z + (x - x(t_meas)): the fix moved to now; the ring shifted alike
            at, z, was = (X_V + i, z_v[i], past[3 + i]) if i < 3 else (X_P + i - 3, z_p[i - 3], past[i - 3])
            shift = z - was
            x[at] += shift
            for r in range(N_HIST):
                hist[r, 1 + at] += shift
        _reset_block(P, E_P, 2, r_p)
        _reset_block(P, E_V, 3, r_v)
        st.t_hpos = st.t_vel = st.t_gnss_fused = t_now
        st.resets_pos += 1
        st.rej_gps_pos = st.rej_gps_vel = st.vel_d_reset = 0.0
        return
    if st.vel_d_reset != 0.0:   # the height was reset after its fusion failed: v_d too
        shift = z_v[2] - past[5]
        x[X_V + 2] += shift
        for r in range(N_HIST):
            hist[r, H_V + 2] += shift
        _reset_block(P, E_V + 2, 1, r_v)
        past[5] = z_v[2]
        st.vel_d_reset = 0.0
        st.resets_vel += 1
    H = work.H
    # the checks first: every component against the state at t_meas
    ratio_pos = 0.0
    for i in range(2):
        nu = z_p[i] - past[i]
        st.innov_p[i] = nu
        ratio_pos = max(ratio_pos, nu * nu / (cfg.gps_p_gate ** 2 * (P[E_P + i, E_P + i] + r_p)))
    ratio_vel = 0.0
    for i in range(3):
        nu = z_v[i] - past[3 + i]
        st.innov_v[i] = nu
        ratio_vel = max(ratio_vel, nu * nu / (cfg.gps_v_gate ** 2 * (P[E_V + i, E_V + i] + r_v)))
    nu_d = z_p[2] - past[2]
    st.innov_p[2] = nu_d
    ratio_hgt = nu_d * nu_d / (cfg.gps_p_gate ** 2 * (P[E_P + 2, E_P + 2] + r_pd))
    st.ratio_pos, st.ratio_vel = ratio_pos, ratio_vel
    _vertical_bias_check(P, cfg, st, st.innov_v[2], P[E_V + 2, E_V + 2] + r_v, nu_d, P[E_P + 2, E_P + 2] + r_pd,
                         t_meas)
    _gyro_bias_check(P, cfg, st, (st.innov_v[0], st.innov_v[1]), (P[E_V, E_V] + r_v, P[E_V + 1, E_V + 1] + r_v),
                     (st.innov_p[0], st.innov_p[1]), (P[E_P, E_P] + r_p, P[E_P + 1, E_P + 1] + r_p), t_meas)
    if cfg.hgt_ref == 1.0:
        st.ratio_hgt = ratio_hgt
    st.rej_gps_pos = 1.0 if ratio_pos > 1.0 else 0.0
    st.rej_gps_vel = 1.0 if ratio_vel > 1.0 else 0.0
    if ratio_vel <= 1.0:
        for i in range(3):
            _past(hist, st, t_meas, past)  # the ring carries the corrections so far
            H[:] = 0.0
            H[E_V + i] = 1.0
            _fuse(x, P, hist, st, H, z_v[i] - past[3 + i], r_v, work)
        st.t_vel = t_now
    if ratio_pos <= 1.0:
        for i in range(2):
            _past(hist, st, t_meas, past)
            H[:] = 0.0
            H[E_P + i] = 1.0
            _fuse(x, P, hist, st, H, z_p[i] - past[i], r_p, work)
        st.t_hpos = t_now
    if ratio_hgt <= 1.0:
        _past(hist, st, t_meas, past)
        H[:] = 0.0
        H[E_P + 2] = 1.0
        _fuse(x, P, hist, st, H, z_p[2] - past[2], r_pd, work)
        st.t_vpos = t_now
    if ratio_pos <= 1.0 or ratio_vel <= 1.0:
        st.t_gnss_fused = t_now


@numba.njit(cache=True)
def fuse_height(x, P, cfg, st, hist, z_d, t_meas, t_now, r, gate, work):
    """A height measurement z_d [m] (down, NED) valid at t_meas [s], noise variance r [m^2]:
    EKF2's check with `gate` (ratio written to st.ratio_hgt); a reset when no height was
    fused for EKF2_NOAID_TOUT. Returns True if fused (or reset).

    A reset after the height's fusion had failed (not the first, the initialisation) also asks
    for the vertical velocity's reset to the next GNSS fix (`fuse_gnss`), as EKF2 does
    (isHeightResetRequired: resetVerticalVelocityTo the GNSS's): an estimate whose vertical
    velocity is off rejects GNSS velocity and height by their gates, and a height reset alone
    was left by it again (a landing after a cleared accelerometer WRONG, EKF-LQR, seed 0: the
    height reset four times in 30 s, the estimate hundreds of metres off and the vehicle at
    450 m)."""
    past = work.past
    if not _past(hist, st, t_meas, past):
        return False
    nu = z_d - past[2]
    if t_now - st.t_vpos > cfg.noaid_tout:
        x[X_P + 2] += nu
        for row in range(N_HIST):
            hist[row, H_P + 2] += nu
        _reset_block(P, E_P + 2, 1, r)
        st.t_vpos = t_now
        if st.resets_hgt > 0.0:
            st.vel_d_reset = 1.0
        st.resets_hgt += 1
        return True
    st.innov_hgt = nu
    ratio = nu * nu / (gate * gate * (P[E_P + 2, E_P + 2] + r))
    st.ratio_hgt = ratio
    if ratio > 1.0:
        return False
    H = work.H
    H[:] = 0.0
    H[E_P + 2] = 1.0
    _fuse(x, P, hist, st, H, nu, r, work)
    st.t_vpos = t_now
    return True


@numba.njit(cache=True)
def fuse_heading(x, P, cfg, st, hist, m_frd, t_now, work):
    """The magnetometer's heading: the field m_frd [gauss] (FRD) levelled with the estimated
    roll and pitch, yaw = declination - atan2(m_y, m_x) (NED); H = dyaw/dtheta of the 321 yaw
    atan2(R10, R00). A reset when no heading was fused for EKF2_NOAID_TOUT."""
    roll, pitch, yaw = euler(x)
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    mx = cp * m_frd[0] + sp * sr * m_frd[1] + sp * cr * m_frd[2]
    my = cr * m_frd[1] - sr * m_frd[2]
    if mx * mx + my * my < 1e-8:
        st.rej_mag = 1.0
        return
    yaw_m = cfg.mag_decl - math.atan2(my, mx)
    nu = _wrap(yaw_m - yaw)
    r = cfg.head_noise ** 2
    if t_now - st.t_hdg > cfg.noaid_tout:
        _set_euler(x, roll, pitch, yaw_m)
        _reset_block(P, E_TH + 2, 1, r)
        st.t_hdg = t_now
        st.resets_yaw += 1
        st.rej_mag = 0.0
        return
    R = work.R
    _rot(x[X_Q:X_Q + 4], R)
    den = R[0, 0] * R[0, 0] + R[1, 0] * R[1, 0]
    H = work.H
    H[:] = 0.0
    H[E_TH + 1] = (R[1, 0] * R[0, 2] - R[0, 0] * R[1, 2]) / den
    H[E_TH + 2] = (R[0, 0] * R[1, 1] - R[1, 0] * R[0, 1]) / den
    S = r + H[E_TH + 1] ** 2 * P[E_TH + 1, E_TH + 1] + H[E_TH + 2] ** 2 * P[E_TH + 2, E_TH + 2] \
        + 2.0 * H[E_TH + 1] * H[E_TH + 2] * P[E_TH + 1, E_TH + 2]
    st.innov_hdg = nu
    ratio = nu * nu / (cfg.hdg_gate ** 2 * S)
    st.ratio_mag = ratio
    if ratio > 1.0:
        st.rej_mag = 1.0
        return
    st.rej_mag = 0.0
    _fuse(x, P, hist, st, H, nu, r, work)
    st.t_hdg = t_now


@numba.njit(cache=True)
def baro_height(pressure):
    """ISA altitude [m] of a static pressure [Pa] (the inverse of the plant's barometer model)."""
    return ISA_T0 / ISA_LAPSE * (1.0 - (pressure / ISA_P0) ** (1.0 / ISA_EXPONENT))


# ----------------------------------------------------------------------------- one window
@numba.njit(cache=True)
def _imu(raw, mean, at_dt, at, dt):
    """The window's mean rate (FRD) of the gyro (at = R_DANG) or accelerometer (R_DVEL) into
    `mean` (st.rate, st.fsp), and times dt, its delta; held from the last window when the sensor
    gave no sample (returns False)."""
    d = raw[at_dt]
    if d > 0.0 and d == d:
        fx, fy, fz = flu_to_frd(raw[at] / d, raw[at + 1] / d, raw[at + 2] / d)
        mean[0], mean[1], mean[2] = fx, fy, fz
        ok = True
    else:
        ok = False
    return (mean[0] * dt, mean[1] * dt, mean[2] * dt), ok


@numba.njit(cache=True)
def _vibration(vib, mean, prev):
    """Advance the noise metrics `vib` (an IMU_NOISE_METRICS record) of one IMU sensor with the
    change d_k of its window mean (`mean`) from `prev` (the last window's): the power |d_k|^2 and
    the cross product d_k . d_{k-1}, both low-passed (`VIB_ALPHA`), and d_k kept for the next window.

    The form of PX4 vehicle_imu's vibration metrics (the change of the delta angle / velocity
    between samples, low-passed), with the cross product added to tell noise from motion."""
    power = 0.0
    cross = 0.0
    for i in range(3):
        d = mean[i] - prev[i]
        power += d * d
        cross += d * vib.d[i]
        vib.d[i] = d
    vib.power += VIB_ALPHA * (power - vib.power)
    vib.cross += VIB_ALPHA * (cross - vib.cross)


@numba.njit(cache=True)
def _imu_sigma(configured, vib):
    """The noise [rad/s or m/s^2] the prediction uses for one IMU sensor: EKF2_GYR_NOISE /
    EKF2_ACC_NOISE (`configured`), or, while the sensor is judged noisy (`VIB_NOISY`,
    `VIB_WHITE`), the per-axis noise of a window mean its metrics show (two windows of white
    noise sigma differ by a power of 6 sigma^2); and whether it is judged noisy.

    A noisy IMU (a GARBAGE failure, a vibrating mount) then widens P as fast as it spreads the
    estimate, so GNSS and baro stay inside their gates and keep the estimate on the vehicle, and
    its bias states stop learning (`_inhibit_bias`: junk learnt as a bias would be flown on
    after the IMU is clean again). That is PX4 EKF2's answer to a bad accelerometer
    (bad_acc_vertical, clipping: the accel process noise raised to BADACC_BIAS_PNOISE while it
    lasts, bias learning inhibited), with the noise measured instead of a fixed value, and the
    same for the gyro. Nothing is rejected. While the accelerometer is noisy, the
    prediction also leans on the thrust the vehicle commands (`_thrust_blend`).

    A sensor whose changes are smooth (the vehicle turning, not noise) widens Q with them up to
    VIB_NOISY times the configured noise: the windows' rectangular sums and the missing coning
    correction err more the faster the rate changes, and an attitude held too stiffly then
    took a gyro bias (IMU WRONG) for an accelerometer bias and left the vehicle (8-26 m in
    PX4's IMU sequence with EKF2_GYR_NOISE alone; measured, seed 0)."""
    power = vib.power
    shown = math.sqrt(max(power, 0.0) / 6.0)
    if shown <= configured:
        return configured, False
    if shown > VIB_NOISY * configured and vib.cross < VIB_WHITE * power:
        return shown, True
    return min(shown, VIB_NOISY * configured), False


@numba.njit(cache=True)
def _inhibit_bias(P, e0):
    """Freeze the bias states e0..e0+2: their cross-covariances zeroed (their variances kept), so
    no fusion moves them (EKF2's inhibited bias states)."""
    for i in range(e0, e0 + 3):
        for j in range(N_ERR):
            if j != i:
                P[i, j] = 0.0
                P[j, i] = 0.0


THRUST_MODEL_NOISE = 1.0
"""Standard deviation [m/s^2] of the thrust model's specific force per window (`_thrust_blend`):
what its learnt offset misses, rotor lag behind the command, gusts. Under PX4's IMU sequence
(seed 0, EKF-LQR) 0.5, 1 and 2 m/s^2 gave a cleared vertical SCALED_IMU std of 4.0, 4.9 and
5.8 mG (healthy 5.0) before the offset was learnt; 1 keeps a margin."""
THRUST_OFFSET_TAU = 2.0
"""Time constant [s] over which the thrust model's offset is learnt (`_learn_thrust_offset`):
longer than the rotors' lag behind the command and the windows before a GARBAGE accelerometer
is judged noisy (a few, whose junk it averages away)."""


@numba.njit(cache=True)
def _learn_thrust_offset(st, dt):
    """Low-pass (THRUST_OFFSET_TAU) the accelerometer's window mean (FRD) minus the multirotor's
    specific-force model (0, 0, -st.f_thrust) into st.f_offset: the accel bias, the
    drag of the wind, a thrust curve off the vehicle's; PX4's mc_hover_thrust_estimator learns
    the same relation (thrust against vertical acceleration) for its hover thrust."""
    a = min(1.0, dt / THRUST_OFFSET_TAU)
    for i in range(3):
        model = -st.f_thrust if i == 2 else 0.0
        st.f_offset[i] += a * (st.fsp[i] - model - st.f_offset[i])


@numba.njit(cache=True)
def _thrust_blend(st, dvel, acc_sigma, dt):
    """The window's delta velocity (FRD) [m/s] and its noise [m/s^2] while the accelerometer is
    judged noisy: the inverse-variance combination, per axis, of the accelerometer's window
    (noise acc_sigma, `_imu_sigma`) and the multirotor's specific-force model, the commanded
    collective thrust along body up, no drag, plus the offset learnt while the accelerometer was
    clean (`_learn_thrust_offset`), f = (0, 0, -st.f_thrust) + st.f_offset (FRD,
    noise s_m = THRUST_MODEL_NOISE):

        w = s_m^2 / (s_m^2 + s_a^2),  dv = w dv_acc + (1 - w) f dt,
        sigma = s_a s_m / sqrt(s_a^2 + s_m^2).

    Why: widened process noise alone (PX4 EKF2's BADACC_BIAS_PNOISE answer) keeps the estimate
    consistent, but its velocity then random-walks with the junk (+-0.3 m/s under a GARBAGE
    accelerometer, within GNSS velocity's 0.3 m/s noise) and the vehicle flies on it; with one
    IMU the thrust the vehicle commands is the acceleration information left (PX4 relies on a
    second IMU, its sensor voter failing over). Measured, PX4's IMU sequence on EKF-LQR (seed
    0): vertical velocity error rms 0.135 -> 0.032 m/s under the garbage, the vertical SCALED_IMU
    std of the 3 s after the clear 19.6 -> 4.9 mG (healthy 5.0)."""
    s_m2 = THRUST_MODEL_NOISE * THRUST_MODEL_NOISE
    s_a2 = acc_sigma * acc_sigma
    w = s_m2 / (s_m2 + s_a2)
    f_z = -st.f_thrust + st.f_offset[2]
    blended = (w * dvel[0] + (1.0 - w) * st.f_offset[0] * dt,
               w * dvel[1] + (1.0 - w) * st.f_offset[1] * dt,
               w * dvel[2] + (1.0 - w) * f_z * dt)
    return blended, math.sqrt(s_a2 * s_m2 / (s_a2 + s_m2))


NOAID_NOISE = 10.0
"""Standard deviation [m] of the fake position (PX4's EKF2_NOAID_NOISE default)."""


@numba.njit(cache=True)
def _fake_position(x, P, cfg, st, hist, t_now, work):
    """PX4 EKF2's fake position (controlFakePosFusion): without horizontal aiding (no position
    fused for EKF2_NOAID_TOUT, or never), the last known horizontal position is fused every
    window with NOAID_NOISE, so the velocity and the tilt stay observable and bounded while
    the vehicle waits for a fix (without it the filter at rest ran off at tens of m/s within
    10 s, measured). It aids nothing: horizontal position and velocity stay invalid (t_hpos,
    t_vel are not touched), and the next GNSS fix resets them (`fuse_gnss`). A filter never
    aided starts it EKF2_NOAID_TOUT after its alignment (PX4 at once): a vehicle whose first fix
    comes within that time flies the filter it flew before, to the bit."""
    noaid = cfg.noaid_tout
    if t_now - st.t_hpos <= noaid or st.windows * cfg.window * cfg.ts <= noaid:
        st.fake_pos = 0.0
        return
    if st.fake_pos == 0.0:   # the position when aiding stopped (or at alignment)
        st.fake_pos = 1.0
        st.fake_ne[0], st.fake_ne[1] = x[X_P], x[X_P + 1]
    H = work.H
    for i in range(2):
        H[:] = 0.0
        H[E_P + i] = 1.0
        _fuse(x, P, hist, st, H, st.fake_ne[i] - x[X_P + i], NOAID_NOISE ** 2, work)


@numba.njit(cache=True)
def _align(x, P, cfg, st, raw):
    """Roll and pitch from the window's specific force (at rest it is -g along body down), yaw
    from the magnetometer when it sampled (0 otherwise, fused later); biases 0 with EKF2's
    initial sigmas; position and height unknown until GNSS and baro reset them."""
    d = raw[sig.R_DT_VEL]
    if not d > 0.0:
        return
    fx, fy, fz = flu_to_frd(raw[sig.R_DVEL] / d, raw[sig.R_DVEL + 1] / d, raw[sig.R_DVEL + 2] / d)
    roll = math.atan2(-fy, -fz)
    pitch = math.atan2(fx, math.sqrt(fy * fy + fz * fz))
    _set_euler(x, roll, pitch, 0.0)
    for i in range(N_ERR):
        for j in range(N_ERR):
            P[i, j] = 0.0
    for i in range(3):
        P[E_P + i, E_P + i] = 100.0
        P[E_V + i, E_V + i] = 1.0
        P[E_TH + i, E_TH + i] = cfg.angerr_init ** 2
        P[E_BG + i, E_BG + i] = cfg.gbias_init ** 2
        P[E_BA + i, E_BA + i] = cfg.abias_init ** 2
    st.fsp[0], st.fsp[1], st.fsp[2] = fx, fy, fz
    st.initialised = 1.0


@numba.njit(cache=True)
def ekf_window(x, P, config, status, hist, work, raw, k):
    """The filter after the IMU window that ends with step k (raw: the SENSORS of step k,
    `quadwire.signals.RAW_SENSOR_FIELDS`, core frame): predict, then fuse what is new
    (heading, baro height, GNSS). A k that is not the end of a window, or not after the last
    one, is ignored (returns False). config, status, work: the one-record EKF_CONFIG, EKF_STATUS
    and EKF_WORK arrays."""
    cfg, st, w = config[0], status[0], work[0]
    window = int(cfg.window)
    if (k + 1) % window != 0 or k <= st.k_last:
        return False
    t_now = k * cfg.ts  # the IMU of step k measured the state of step k: the window ends there
    dt = (k - st.k_last) * cfg.ts if st.k_last >= 0 else 0.0
    st.k_last = k
    if st.initialised == 0.0:
        _align(x, P, cfg, st, raw)
        dt = 0.0
    if st.initialised == 0.0:
        return True
    prev_g = (st.rate[0], st.rate[1], st.rate[2])
    prev_a = (st.fsp[0], st.fsp[1], st.fsp[2])
    dtheta, ok_g = _imu(raw, st.rate, sig.R_DT_ANG, sig.R_DANG, dt)
    dvel, ok_a = _imu(raw, st.fsp, sig.R_DT_VEL, sig.R_DVEL, dt)
    valid = int(raw[sig.R_VALID])
    gyro_in = ok_g and valid & sig.VALID_GYRO != 0
    accel_in = ok_a and valid & sig.VALID_ACCEL != 0
    st.imu_gap = 0.0 if gyro_in and accel_in else 1.0
    if st.imu_gap == 0.0:
        st.t_imu = t_now
    if dt > 0.0 and st.imu_gap != 0.0:
        # no IMU window from a sensor (off, or withheld as stale): coast on what is known
        dtheta, dvel = _unmeasured(x, cfg, dt, w, gyro_in, accel_in, dtheta, dvel)
        predict(x, P, cfg, dtheta, dvel, dt, w, cfg.gyr_noise if gyro_in else COAST_GYR_NOISE,
                cfg.acc_noise if accel_in else COAST_ACC_NOISE)
    elif dt > 0.0:
        _vibration(st.gyr_vib, st.rate, prev_g)
        _vibration(st.acc_vib, st.fsp, prev_a)
        gyr_sigma, gyr_noisy = _imu_sigma(cfg.gyr_noise, st.gyr_vib)
        acc_sigma, acc_noisy = _imu_sigma(cfg.acc_noise, st.acc_vib)
        if st.f_thrust == st.f_thrust:
            if acc_noisy:
                dvel, acc_sigma = _thrust_blend(st, dvel, acc_sigma, dt)
            else:
                _learn_thrust_offset(st, dt)
        predict(x, P, cfg, dtheta, dvel, dt, w, gyr_sigma, acc_sigma)
        st.imu_noisy = (1.0 if gyr_noisy else 0.0) + (2.0 if acc_noisy else 0.0)
        if gyr_noisy:
            _inhibit_bias(P, E_BG)
        if acc_noisy:
            _inhibit_bias(P, E_BA)
    st.t = t_now
    st.windows += 1
    head = int(st.hist_head)
    hist[head % N_HIST, H_T] = t_now
    for i in range(3):
        hist[head % N_HIST, H_P + i] = x[X_P + i]
        hist[head % N_HIST, H_V + i] = x[X_V + i]
    st.hist_head = (head + 1) % N_HIST
    t_mag = raw[sig.R_T_MAG]
    if valid & sig.VALID_MAG and t_mag > st.t_mag_seen:
        st.t_mag_seen = t_mag
        m = w.mag
        m[0], m[1], m[2] = flu_to_frd(raw[sig.R_MAG], raw[sig.R_MAG + 1], raw[sig.R_MAG + 2])
        fuse_heading(x, P, cfg, st, hist, m, t_now, w)
    t_baro = raw[sig.R_T_BARO]
    if valid & sig.VALID_BARO and t_baro > st.t_baro_seen:
        st.t_baro_seen = t_baro
        h = baro_height(raw[sig.R_PRESSURE])
        if st.have_baro_ref == 0.0:
            st.baro_ref = h + x[X_P + 2]  # the height now is the estimate's (0 on the ground at start)
            st.have_baro_ref = 1.0
        # Baro is the height reference (EKF2_HGT_REF 0), or the fallback while the GNSS reference
        # has not been fused for GNSS_HGT_TIMEOUT (EKF2's height-source fallback).
        if cfg.hgt_ref == 0.0 or t_now - st.t_gnss_fused > GNSS_HGT_TIMEOUT:
            fused = fuse_height(x, P, cfg, st, hist, -(h - st.baro_ref), t_baro, t_now,
                                cfg.baro_noise ** 2, cfg.baro_gate, w)
            st.rej_baro = 0.0 if fused else 1.0
            if fused:
                st.t_baro_fused = t_now
    t_gnss = raw[sig.R_T_GNSS]
    if valid & sig.VALID_GNSS and t_gnss > st.t_gnss_seen:
        st.t_gnss_seen = t_gnss
        good = (raw[sig.R_FIX_TYPE] >= 3.0 and raw[sig.R_SATELLITES] >= cfg.req_nsats
                and raw[sig.R_EPH] <= cfg.req_eph)
        st.rej_gps_quality = 0.0 if good else 1.0
        if good:
            zp = w.gnss_p
            zv = w.gnss_v
            zp[0], zp[1], zp[2] = enu_to_ned(raw[sig.R_GNSS_POS], raw[sig.R_GNSS_POS + 1], raw[sig.R_GNSS_POS + 2])
            zv[0], zv[1], zv[2] = enu_to_ned(raw[sig.R_GNSS_VEL], raw[sig.R_GNSS_VEL + 1], raw[sig.R_GNSS_VEL + 2])
            fuse_gnss(x, P, cfg, st, hist, zp, zv, t_gnss, t_now, w)
    _fake_position(x, P, cfg, st, hist, t_now, w)
    return True
