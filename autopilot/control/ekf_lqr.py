"""EKF-based LQR inner loop: the paper's baseline (section 3.2, method.md section 8).

An extended Kalman filter estimates the attitude state and the actuator fault,
z = [x (6); d (3)], from the measured angles; the LQR gain of `autopilot.control.lqr` feeds the
estimate back through the same control law as the LMI design, eq. (7), in the same kernel
(`autopilot.control.inner_loop.control_law`):

    u_k = M a_{d,k} - K x^_{k|k} - d^_{k|k}.

Filter model (method.md section 8)
----------------------------------
Prediction, the Euler step of the nonlinear attitude dynamics of eq. (1) with the integrator
fault model d_{k+1} = d_k (zeta = 1):

    f(z, u) = [x + Ts f_c(x, u + d, omega_d); d]
    f_c     = [phi_dot,
               I1 theta_dot psi_dot - (J_R/I_x) theta_dot omega_d + (l/I_x)(tau_phi + d_phi),
               theta_dot,
               I2 phi_dot psi_dot   + (J_R/I_y) phi_dot omega_d   + (l/I_y)(tau_theta + d_theta),
               psi_dot,
               I3 phi_dot theta_dot                               + (l/I_z)(tau_psi + d_psi)]

omega_d is computed by eq. (4) (`quadwire.mixing.rotor_speeds`) from the commanded thrust and
torques u_k ("command", the default), from the thrust and u_k + d^ (the estimate of the torques
acting on the plant, "acting"), or set to 0 ("zero"). It depends on u, not on z, so the
Jacobian treats it as an input:

    F = df/dz = [[I6 + Ts J_x, Ts B_c], [0, I3]]

with the non-zero entries of J_x = d f_c / d x (besides the three kinematic ones)
d phi_dd/d theta_dot = I1 psi_dot - (J_R/I_x) omega_d,  d phi_dd/d psi_dot = I1 theta_dot,
d theta_dd/d phi_dot = I2 psi_dot + (J_R/I_y) omega_d,  d theta_dd/d psi_dot = I2 phi_dot,
d psi_dd/d phi_dot = I3 theta_dot,                     d psi_dd/d theta_dot = I3 phi_dot.

Measurement y = C_e z + v with C_e = [C, 0] (the three angles), R = sigma_v^2 I3; process noise
Q(z) = blockdiag(q_x I6 + sigma_omega^2 G_p(x) G_p(x)^T, diag(q_d, q_d, q_d_psi)), G_p of eq. (5)
(the paper's filter: q_d_psi = q_d).

Order of one step: update with y_k, control u_k from the filtered estimate z^_{k|k}, predict
z^_{k+1|k} = f(z^_{k|k}, u_k) and P_{k+1|k} = F P_{k|k} F^T + Q(z^_{k|k}).

Implementation
--------------
The filter object is filterpy's `ExtendedKalmanFilter` (subclassed as `AttitudeEkf` to predict
with f); its arrays x, P, F, Q, R, K, y, S, SI, x_post, P_post are views into one buffer that a
numba kernel updates in place, so the 1 kHz path calls filterpy's own methods never and
allocates nothing. filterpy's update()/predict() allocate a dozen arrays and invert S with
scipy, about 70 us a step; the kernel does the same arithmetic (Joseph-form covariance update
included) in about 0.5 us inside the fused loop, 1.5 us called from Python (numba's call overhead;
`python -m autopilot.control.ekf_lqr`). The buffer and the constants are records read by name
(EKF_LQR_BUFFER, EKF_LQR_CONSTANTS: `b.P`, `c.omega_max`); its matrices are read at constant
indices of the buffer's fields (`_ekf_update`), which halved the kernel against reshaped views
(issue 23).
`EkfLqr(backend="filterpy")` runs filterpy's own update() and predict() instead, as the
reference the tests compare the kernel with.
"""
from __future__ import annotations

import math

import numba
import numpy as np
import scipy.linalg

from autopilot.control.attitude_model import N_U, N_X, N_Y, AttitudeModel
from autopilot.control.inner_loop import (
    InnerLoop,
    LinearInnerLoop,
    acting_torques,
    control_law,
    missed_steps,
    python_inner_step,
    setpoint_matrix,
)
from autopilot.control.lqr import LqrWeights, design_lqr
from quadwire.airframe import PAPER_ANGLE_NOISE_VAR, TABLE2, QuadrotorParams
from quadwire.mixing import rotor_speeds
from quadwire.signals import S_ANGLES, S_T

N_Z = N_X + N_U
"""Filter states z = [x; d]."""

DEFAULT_NOISE_VARIANCE = PAPER_ANGLE_NOISE_VAR
"""sigma_v^2, variance of each measured angle's noise [rad^2] (the paper's scenario 1)."""
DEFAULT_Q_X = 1e-9
"""q_x, process noise variance per step on each attitude state [rad^2, rad^2/s^2]; see EkfLqr."""
DEFAULT_Q_D = 1e-4
"""q_d, random-walk variance per step of each fault component [(N m)^2]; see EkfLqr."""
VEHICLE_Q_D = 2e-7
"""q_d of the roll and pitch faults in the MAVLink vehicle's default tuning (QP_TUNING = 1,
`autopilot.vehicle.controller_assembly`) [(N m)^2]: with VEHICLE_Q_D_PSI a fault estimate slow enough
for the cascade to tolerate 25 ms of command delay in hover (DEFAULT_Q_D: 12 ms; 1e-7 on all
three: 27 ms, but the paper's full fault, -10 N m pitch and -13 N m yaw, then tilts the vehicle
to 158 deg in hover; with these values 90 deg, recovered). The paper's scenarios keep
DEFAULT_Q_D."""
VEHICLE_Q_D_PSI = 1e-6
"""q_d of the yaw fault in the vehicle's default tuning [(N m)^2] (see VEHICLE_Q_D)."""
DEFAULT_SIGMA_OMEGA = 1.0
"""sigma_omega, standard deviation of the gyroscopic speed omega_d in Q [rad/s] (as section 6)."""

OMEGA_D_SOURCES = ("command", "acting", "zero")

EKF_LQR_CONSTANTS = np.dtype([
    ("law", np.float64, (3, 9)),   # [K | M], the law (7) as `control_law` reads it: K (3x6) then M (3x3) in each row
    ("R", np.float64, (3, 3)),     # R = sigma_v^2 I3, the measurement noise covariance [rad^2]
    ("Ts", np.float64),            # the filter's step [s]
    ("I1", np.float64),            # (I_y - I_z) / I_x, eq. (1)'s roll coupling [1]
    ("I2", np.float64),            # (I_z - I_x) / I_y, the pitch coupling [1]
    ("I3", np.float64),            # (I_x - I_y) / I_z, the yaw coupling [1]
    ("jr_x", np.float64),          # J_R / I_x, the gyroscopic term of roll [1]
    ("jr_y", np.float64),          # J_R / I_y, of pitch [1]
    ("l_x", np.float64),           # l / I_x [1/(kg m)]
    ("l_y", np.float64),           # l / I_y [1/(kg m)]
    ("l_z", np.float64),           # l / I_z [1/(kg m)]
    ("b", np.float64),             # rotor thrust factor of eq. (4) for omega_d [kg m]
    ("d", np.float64),             # rotor drag factor [kg m^2]
    ("omega_max", np.float64),     # rotor speed limit of eq. (4) for omega_d [rad/s] (inf: the paper's)
    ("q_x", np.float64),           # process noise per step of each attitude state [rad^2, rad^2/s^2]
    ("q_d", np.float64),           # of the roll and pitch faults [(N m)^2]
    ("sigma2", np.float64),        # sigma_omega^2, of omega_d in G_p G_p^T [rad^2/s^2]
    ("source", np.float64),        # omega_d from: 0 the command, 1 the acting torques, 2 zero (OMEGA_D_SOURCES)
    ("rotors", np.float64, (3,)),  # (b, d, omega_max) the plant realises the command with; omega_max inf: as given
    ("q_d_psi", np.float64),       # q_d of the yaw fault [(N m)^2]
], align=True)
"""The kernels' constants (`cst`), one record (a one-element array; `EkfLqr`), read by name
(`c.omega_max`). float64 throughout, so its bytes are those of the flat vector it replaced."""

EKF_LQR_BUFFER = np.dtype([
    ("z", np.float64, (N_Z,)),        # z^_{k+1|k}, the prior (ekf.x) [rad, rad/s, rad, rad/s, rad, rad/s, N m x3]
    ("zp", np.float64, (N_Z,)),       # z^_{k|k}, the posterior (ekf.x_post), same units
    ("P", np.float64, (N_Z * N_Z,)),  # P_{k+1|k} (ekf.P), 9x9 row-major: P(i, j) at 9 i + j
    ("PP", np.float64, (N_Z * N_Z,)),  # P_{k|k} (ekf.P_post), 9x9 row-major
    ("F", np.float64, (N_Z * N_Z,)),  # the Jacobian of the last prediction (ekf.F), 9x9 row-major
    ("Q", np.float64, (N_Z * N_Z,)),  # Q of the last prediction (ekf.Q), 9x9 row-major
    ("L", np.float64, (N_Z * N_Y,)),  # the Kalman gain (ekf.K), 9x3 row-major
    ("nu", np.float64, (N_Y,)),       # the innovation (ekf.y) [rad]
    ("S", np.float64, (N_Y * N_Y,)),  # the innovation covariance (ekf.S), 3x3 row-major [rad^2]
    ("SI", np.float64, (N_Y * N_Y,)),  # its inverse (ekf.SI) [1/rad^2]
    ("W1", np.float64, (N_Z * N_Z,)),  # scratch, 9x9 row-major
    ("W2", np.float64, (N_Z * N_Z,)),  # scratch (L R, 9x3 in its first 27)
    ("rot", np.float64, (4,)),        # the rotor speeds of the last prediction [rad/s]
    ("omega_d", np.float64),          # omega_d of the last prediction [rad/s]
    ("t_last", np.float64),           # the time of the last sample answered [s] (NaN after a reset)
    ("thrust_last", np.float64),      # the last command's thrust [N]: what the plant holds in a stall
    ("u_last", np.float64, (N_U,)),   # the last command's torques [N m]
    ("u_act", np.float64, (N_U,)),    # the torques the plant realises of them (`acting_torques`) [N m]
    ("scr", np.float64, (8,)),        # scratch of `acting_torques`
], align=True)
"""The filter's state (`buf`), one record (a one-element array; filterpy's arrays are views of
its fields), read by name in the kernels (`b.P[9 * i + j]`: a record's sub-array at a constant
index is the constant-offset load of the flat buffer it replaced, the same bytes in the same
order). The 9x9 matrices stay row-major vectors: the kernels index them with constants
(`_covariance_predict`), as filterpy's views reshape them."""


@numba.njit(cache=True)
def _omega_d(thrust, u, d_hat, c, rot):
    """omega_d for the prediction [rad/s], by the configured source (see module docstring)."""
    src = c.source
    if src == 2.0:
        return 0.0
    if src == 1.0:
        return rotor_speeds(thrust, u[0] + d_hat[0], u[1] + d_hat[1], u[2] + d_hat[2],
                            c.b, c.d, c.omega_max, rot)
    return rotor_speeds(thrust, u[0], u[1], u[2], c.b, c.d, c.omega_max, rot)


@numba.njit(cache=True)
def _predict_state(z, u, omega_d, c, out):
    """out = f(z, u): Euler step of eq. (1) with the fault integrator (out may not alias z)."""
    Ts = c.Ts
    phi_dot, theta_dot, psi_dot = z[1], z[3], z[5]
    out[0] = z[0] + Ts * phi_dot
    out[1] = z[1] + Ts * (c.I1 * theta_dot * psi_dot - c.jr_x * theta_dot * omega_d
                          + c.l_x * (u[0] + z[6]))
    out[2] = z[2] + Ts * theta_dot
    out[3] = z[3] + Ts * (c.I2 * phi_dot * psi_dot + c.jr_y * phi_dot * omega_d
                          + c.l_y * (u[1] + z[7]))
    out[4] = z[4] + Ts * psi_dot
    out[5] = z[5] + Ts * (c.I3 * phi_dot * theta_dot + c.l_z * (u[2] + z[8]))
    out[6] = z[6]
    out[7] = z[7]
    out[8] = z[8]


@numba.njit(cache=True)
def _jacobian(z, omega_d, c, F):
    """F = df/dz at z for a given omega_d (method.md section 8), written into F (81,: the 9x9
    matrix row-major, F(i, j) at 9 i + j)."""
    Ts = c.Ts
    phi_dot, theta_dot, psi_dot = z[1], z[3], z[5]
    for i in range(81):
        F[i] = 0.0
    for i in range(9):
        F[10 * i] = 1.0
    F[1] = Ts                                                  # (0, 1)
    F[21] = Ts                                                 # (2, 3)
    F[41] = Ts                                                 # (4, 5)
    F[12] = Ts * (c.I1 * psi_dot - c.jr_x * omega_d)  # (1, 3)
    F[14] = Ts * c.I1 * theta_dot                        # (1, 5)
    F[28] = Ts * (c.I2 * psi_dot + c.jr_y * omega_d)  # (3, 1)
    F[32] = Ts * c.I2 * phi_dot                          # (3, 5)
    F[46] = Ts * c.I3 * theta_dot                        # (5, 1)
    F[48] = Ts * c.I3 * phi_dot                          # (5, 3)
    F[15] = Ts * c.l_x                                    # (1, 6)
    F[34] = Ts * c.l_y                                    # (3, 7)
    F[53] = Ts * c.l_z                                    # (5, 8)


@numba.njit(cache=True)
def _process_noise(z, c, Q):
    """Q(z) = blockdiag(q_x I6 + sigma_omega^2 G_p G_p^T, q_d I3), G_p of eq. (5), written into
    Q (81,: row-major, Q(i, j) at 9 i + j)."""
    Ts = c.Ts
    for i in range(81):
        Q[i] = 0.0
    for i in range(6):
        Q[10 * i] = c.q_x
    Q[60] = c.q_d
    Q[70] = c.q_d
    Q[80] = c.q_d_psi
    g1 = -Ts * c.jr_x * z[3]   # G_p[1] = -Ts (J_R/I_x) theta_dot
    g3 = Ts * c.jr_y * z[1]    # G_p[3] =  Ts (J_R/I_y) phi_dot
    s2 = c.sigma2
    Q[10] += s2 * g1 * g1           # (1, 1)
    Q[12] += s2 * g1 * g3           # (1, 3)
    Q[28] += s2 * g1 * g3           # (3, 1)
    Q[30] += s2 * g3 * g3           # (3, 3)


_F_COLUMNS = np.array([[0, 1, -1, -1], [1, 3, 5, 6], [2, 3, -1, -1], [1, 3, 5, 7], [4, 5, -1, -1],
                       [1, 3, 5, 8], [6, -1, -1, -1], [7, -1, -1, -1], [8, -1, -1, -1]])
"""Per row of the Jacobian F (`_jacobian`), the columns it may hold non-zero, ascending (-1: none
more); every other entry is set to exactly 0."""
_F_COUNT = np.array([2, 4, 2, 4, 2, 4, 1, 1, 1])


@numba.njit(cache=True)
def _covariance_predict(b, src, dst):
    """P_out = F P_in F^T + Q: F and Q of the buffer record b (EKF_LQR_BUFFER), P_in the 9x9
    row-major `src`, P_out `dst` (may be src: the product reads all of its source before it
    writes), W1 of b scratch.

    Each sum runs over the entries of F that `_jacobian` may set (`_F_COLUMNS`) in ascending
    order, the dense sum's order: a structural zero of F adds an exact +-0 to a sum that
    started at +0, which changes nothing while P is finite, so this is the dense product to the
    bit at a third of its cost (tests/autopilot/control/test_ekf_lqr.py compares both). The
    structure is written out rather than looked up, so that the compiler sees constant offsets.
    """
    f00, f01 = b.F[0], b.F[1]
    f11, f13, f15, f16 = b.F[10], b.F[12], b.F[14], b.F[15]
    f22, f23 = b.F[20], b.F[21]
    f31, f33, f35, f37 = b.F[28], b.F[30], b.F[32], b.F[34]
    f44, f45 = b.F[40], b.F[41]
    f51, f53, f55, f58 = b.F[46], b.F[48], b.F[50], b.F[53]
    f66, f77, f88 = b.F[60], b.F[70], b.F[80]
    # W1 = F P_in, column by column: W1(i, j) = 0 + sum over m of F(i, m) P(m, j)
    for j in range(9):
        p0, p1, p2 = src[j], src[9 + j], src[18 + j]
        p3, p4, p5 = src[27 + j], src[36 + j], src[45 + j]
        p6, p7, p8 = src[54 + j], src[63 + j], src[72 + j]
        b.W1[j] = (0.0 + f00 * p0) + f01 * p1
        b.W1[9 + j] = (((0.0 + f11 * p1) + f13 * p3) + f15 * p5) + f16 * p6
        b.W1[18 + j] = (0.0 + f22 * p2) + f23 * p3
        b.W1[27 + j] = (((0.0 + f31 * p1) + f33 * p3) + f35 * p5) + f37 * p7
        b.W1[36 + j] = (0.0 + f44 * p4) + f45 * p5
        b.W1[45 + j] = (((0.0 + f51 * p1) + f53 * p3) + f55 * p5) + f58 * p8
        b.W1[54 + j] = 0.0 + f66 * p6
        b.W1[63 + j] = 0.0 + f77 * p7
        b.W1[72 + j] = 0.0 + f88 * p8
    # P_out = W1 F^T + Q, row by row: P_out(i, j) = Q(i, j) + sum over m of W1(i, m) F(j, m)
    W, Q = b.W1, b.Q
    for i in range(9):
        o = 9 * i
        w0, w1, w2, w3, w4 = W[o], W[o + 1], W[o + 2], W[o + 3], W[o + 4]
        w5, w6, w7, w8 = W[o + 5], W[o + 6], W[o + 7], W[o + 8]
        dst[o] = (Q[o] + w0 * f00) + w1 * f01
        dst[o + 1] = (((Q[o + 1] + w1 * f11) + w3 * f13) + w5 * f15) + w6 * f16
        dst[o + 2] = (Q[o + 2] + w2 * f22) + w3 * f23
        dst[o + 3] = (((Q[o + 3] + w1 * f31) + w3 * f33) + w5 * f35) + w7 * f37
        dst[o + 4] = (Q[o + 4] + w4 * f44) + w5 * f45
        dst[o + 5] = (((Q[o + 5] + w1 * f51) + w3 * f53) + w5 * f55) + w8 * f58
        dst[o + 6] = Q[o + 6] + w6 * f66
        dst[o + 7] = Q[o + 7] + w7 * f77
        dst[o + 8] = Q[o + 8] + w8 * f88


@numba.njit(cache=True)
def _predict_held(b, c, u_acting):
    """One prediction of the prior through a step whose sample was missed (the plant held the
    last command, b.thrust_last and b.u_last, acting with the torques u_acting: b.u_act, or the
    delay line's oldest in `autopilot.control.ekf_predictor`): z^ = f(z^, u), P = F P F^T + Q at
    the prior, no update. The posterior slots serve as scratch (the next update rewrites them):
    P is copied to P_{k|k}'s slot and predicted from there, as `_ekf_predict` does (the result
    is the same to the bit, since the product reads all of its source before it writes).
    b: an EKF_LQR_BUFFER record, c: an EKF_LQR_CONSTANTS record.
    """
    z = b.z
    zs = b.zp
    for i in range(9):
        zs[i] = z[i]
    # the record's sub-arrays passed to kernels shared with the LMI loop and the plant as arrays
    # ([:]): their signature, one compilation instead of a NestedArray one each (issue 23)
    omega_d = _omega_d(b.thrust_last, b.u_last[:], zs[6:9], c, b.rot[:])
    b.omega_d = omega_d
    _predict_state(zs, u_acting, omega_d, c, z)
    _jacobian(zs, omega_d, c, b.F)
    _process_noise(zs, c, b.Q)
    for i in range(81):
        b.PP[i] = b.P[i]
    _covariance_predict(b, b.PP, b.P)


@numba.njit(cache=True)
def _ekf_lqr_step(buf, cst, sample, angle_sp, thrust, u_out):
    """One step: EKF update with y_k, control law (7), EKF prediction to k+1 (all in place in
    `buf`, the one-record EKF_LQR_BUFFER array; `cst` the one-record EKF_LQR_CONSTANTS array).

    Two additions, neither acting in the paper's flights (there the filter of the module text
    to the bit): samples missed since the last one (`autopilot.control.inner_loop.missed_steps` from
    the sample's time) are first predicted through with the held command (`_predict_held`),
    so the update after a stall corrects a current prediction with the covariance grown over
    the gap; and the prediction uses the torques the rotors realise
    (`autopilot.control.inner_loop.acting_torques`, c.rotors), not commanded ones they cannot
    give (which the fault estimate would integrate).
    """
    b, c = buf[0], cst[0]
    for _ in range(missed_steps(sample[S_T], b.t_last, c.Ts)):
        _predict_held(b, c, b.u_act)
    b.t_last = sample[S_T]
    _ekf_update(b, c, sample)
    zp = b.zp

    # --- control law (7) from the filtered estimate (sub-arrays as arrays: see _predict_held)
    control_law(zp[:], angle_sp, c.law[:], u_out)

    # --- prediction to k+1 with u_k (as the rotors realise it)
    omega_d = _omega_d(thrust, u_out, zp[6:9], c, b.rot[:])
    u_act = b.u_act
    acting_torques(thrust, u_out, c.rotors[:], u_act[:], b.scr[:])
    b.thrust_last = thrust
    for i in range(3):
        b.u_last[i] = u_out[i]
    _ekf_predict(b, c, u_act, omega_d)


@numba.njit(cache=True)
def _ekf_update(b, c, sample):
    """The EKF's update with the measured angles of `sample`: z^_{k|k} and P_{k|k} (the
    posterior fields of the EKF_LQR_BUFFER record b) from the prior, the Joseph form as
    filterpy; c the EKF_LQR_CONSTANTS record.

    Every matrix is read and written as b's row-major sub-arrays at constant indices (P(i, j)
    at b.P[9 i + j]), not through reshaped views: the compiler then knows which entries
    are which, keeps them in registers and vectorises the loops (about three times faster
    than the views, the same operations in the same order)."""
    r00, r01, r02 = c.R[0, 0], c.R[0, 1], c.R[0, 2]
    r10, r11, r12 = c.R[1, 0], c.R[1, 1], c.R[1, 2]
    r20, r21, r22 = c.R[2, 0], c.R[2, 1], c.R[2, 2]
    # --- update: C_e picks the angle states (0, 2, 4), so H P and P H^T are index selections
    nu0 = sample[S_ANGLES] - b.z[0]
    nu1 = sample[S_ANGLES + 1] - b.z[2]
    nu2 = sample[S_ANGLES + 2] - b.z[4]
    b.nu[0], b.nu[1], b.nu[2] = nu0, nu1, nu2
    # S = C P C^T + R
    s00 = b.P[0] + r00
    s01 = b.P[2] + r01
    s02 = b.P[4] + r02
    s10 = b.P[18] + r10
    s11 = b.P[20] + r11
    s12 = b.P[22] + r12
    s20 = b.P[36] + r20
    s21 = b.P[38] + r21
    s22 = b.P[40] + r22
    b.S[0], b.S[1], b.S[2] = s00, s01, s02
    b.S[3], b.S[4], b.S[5] = s10, s11, s12
    b.S[6], b.S[7], b.S[8] = s20, s21, s22
    # explicit 3x3 inverse by cofactors: S = C P C^T + R is symmetric positive definite and
    # well conditioned (R > 0), and this is far cheaper than a LAPACK call
    c00 = s11 * s22 - s12 * s21
    c01 = s12 * s20 - s10 * s22
    c02 = s10 * s21 - s11 * s20
    det = s00 * c00 + s01 * c01 + s02 * c02
    inv_det = 1.0 / det
    si00 = c00 * inv_det
    si10 = c01 * inv_det
    si20 = c02 * inv_det
    si01 = (s02 * s21 - s01 * s22) * inv_det
    si11 = (s00 * s22 - s02 * s20) * inv_det
    si21 = (s01 * s20 - s00 * s21) * inv_det
    si02 = (s01 * s12 - s02 * s11) * inv_det
    si12 = (s02 * s10 - s00 * s12) * inv_det
    si22 = (s00 * s11 - s01 * s10) * inv_det
    b.SI[0], b.SI[1], b.SI[2] = si00, si01, si02
    b.SI[3], b.SI[4], b.SI[5] = si10, si11, si12
    b.SI[6], b.SI[7], b.SI[8] = si20, si21, si22
    # L = P C^T S^-1 (9x3, b.L), z^_{k|k} = z^_{k|k-1} + L nu
    for i in range(9):
        p0, p2, p4 = b.P[9 * i], b.P[9 * i + 2], b.P[9 * i + 4]
        l0 = ((0.0 + p0 * si00) + p2 * si10) + p4 * si20
        l1 = ((0.0 + p0 * si01) + p2 * si11) + p4 * si21
        l2 = ((0.0 + p0 * si02) + p2 * si12) + p4 * si22
        b.L[3 * i], b.L[3 * i + 1], b.L[3 * i + 2] = l0, l1, l2
        b.zp[i] = b.z[i] + l0 * nu0 + l1 * nu1 + l2 * nu2
        # W2 = L R (9x3, rows of 3 in b.W2)
        b.W2[3 * i] = l0 * r00 + l1 * r10 + l2 * r20
        b.W2[3 * i + 1] = l0 * r01 + l1 * r11 + l2 * r21
        b.W2[3 * i + 2] = l0 * r02 + l1 * r12 + l2 * r22
    # Joseph form, as filterpy: P+ = (I - L C) P (I - L C)^T + L R L^T
    # W1 = (I - L C) P = P - L (C P)
    for i in range(9):
        l0, l1, l2 = b.L[3 * i], b.L[3 * i + 1], b.L[3 * i + 2]
        for j in range(9):
            b.W1[9 * i + j] = b.P[9 * i + j] - (l0 * b.P[j] + l1 * b.P[18 + j] + l2 * b.P[36 + j])
    # P+ = W1 - (W1 C^T) L^T + (L R) L^T
    for i in range(9):
        w0, w2, w4 = b.W1[9 * i], b.W1[9 * i + 2], b.W1[9 * i + 4]
        v0, v1, v2 = b.W2[3 * i], b.W2[3 * i + 1], b.W2[3 * i + 2]
        for j in range(9):
            lj0, lj1, lj2 = b.L[3 * j], b.L[3 * j + 1], b.L[3 * j + 2]
            b.PP[9 * i + j] = (b.W1[9 * i + j] - (w0 * lj0 + w2 * lj1 + w4 * lj2)
                               + (v0 * lj0 + v1 * lj1 + v2 * lj2))


@numba.njit(cache=True)
def _ekf_predict(b, c, u_acting, omega_d):
    """The EKF's prediction to k+1 from the posterior with the torques acting over the step
    [N m] and omega_d [rad/s]: z^_{k+1|k} = f(z^_{k|k}, u), P_{k+1|k} = F P_{k|k} F^T + Q
    (b, c: the EKF_LQR_BUFFER and EKF_LQR_CONSTANTS records)."""
    zp = b.zp
    b.omega_d = omega_d
    _predict_state(zp, u_acting, omega_d, c, b.z)
    _jacobian(zp, omega_d, c, b.F)
    _process_noise(zp, c, b.Q)
    _covariance_predict(b, b.PP, b.P)   # P = F P+ F^T + Q


@numba.njit(cache=True)
def _ekf_inner_step(sample, setpoints, command, buf, cst):
    """`_ekf_lqr_step` in the form of `InnerLoop.cascade_kernel` (see
    `autopilot.control.inner_loop.python_inner_step`)."""
    _ekf_lqr_step(buf, cst, sample, setpoints[0:3], command[0], command[1:4])


def attitude_ekf(cst: np.ndarray):
    """A new `AttitudeEkf` on the kernels' constants `cst` (the one-record EKF_LQR_CONSTANTS
    array; imports filterpy)."""
    return _attitude_ekf_class()(cst)


_CLASS: list = []


def _attitude_ekf_class():
    if not _CLASS:
        from filterpy.kalman import ExtendedKalmanFilter

        class AttitudeEkf(ExtendedKalmanFilter):
            """filterpy's EKF on z = [x; d] whose prediction is the nonlinear f of the module
            docstring.

            `predict(u)` takes u = (torques u_k (3,) [N m], omega_d [rad/s]); set `F` and `Q` at
            the posterior estimate before calling it (`EkfLqr` does). Used as the container of
            the filter's arrays by the numba path, and run with its own update()/predict() by the
            reference path.

            Parameters
            ----------
            cst : ndarray
                The kernels' constants, the one-record EKF_LQR_CONSTANTS array (built by `EkfLqr`).
            """

            def __init__(self, cst: np.ndarray):
                super().__init__(dim_x=N_Z, dim_z=N_Y, dim_u=N_U)
                self._cst = cst
                self._znext = np.zeros(N_Z)

            def predict_x(self, u=0):
                torques, omega_d = u
                _predict_state(self.x[:, 0], np.asarray(torques, dtype=float), float(omega_d), self._cst[0],
                               self._znext)
                self.x = self._znext.reshape(N_Z, 1).copy()

        _CLASS.append(AttitudeEkf)
    return _CLASS[0]


def __getattr__(name):
    if name == "AttitudeEkf":  # the class, made (and filterpy imported) when first asked for
        return _attitude_ekf_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def steady_state_kalman(model: AttitudeModel, Q: np.ndarray, R: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state Kalman filter of the hover model (A~_e, C_e) of eq. (6).

    Parameters
    ----------
    model : AttitudeModel
    Q : ndarray, shape (9, 9)
        Process noise covariance (at hover G_p = 0: blockdiag(q_x I6, q_d I3)).
    R : ndarray, shape (3, 3)
        Measurement noise covariance [rad^2].

    Returns
    -------
    P : ndarray, shape (9, 9)
        Prior (predicted) covariance, solution of the filter DARE
        P = A P A^T - A P C^T (C P C^T + R)^-1 C P A^T + Q with A = A~_e, C = C_e.
    L : ndarray, shape (9, 3)
        Update gain L = P C^T (C P C^T + R)^-1: z^_{k|k} = z^_{k|k-1} + L (y_k - C_e z^_{k|k-1}).
    """
    key = b"".join(np.ascontiguousarray(a, dtype=float).tobytes() for a in (model.A_e, model.C_e, Q, R))
    if key not in _KALMAN_CACHE:
        # the filter DARE is the control DARE of the dual pair (A^T, C^T)
        P = scipy.linalg.solve_discrete_are(model.A_e.T, model.C_e.T, Q, R)
        P = 0.5 * (P + P.T)
        C = model.C_e
        L = scipy.linalg.solve(C @ P @ C.T + R, C @ P, assume_a="pos").T
        _KALMAN_CACHE[key] = (P, L)
    P, L = _KALMAN_CACHE[key]
    return P.copy(), L.copy()


_KALMAN_CACHE: dict = {}
"""`steady_state_kalman`'s solutions by their inputs' bytes: `gcs paper` builds a few hundred EKF-LQR
loops of a handful of designs, and each DARE took ~30 ms (a third of its flight)."""


class EkfLqr(InnerLoop):
    """EKF state and fault estimation with LQR feedback, the paper's baseline (section 3.2).

    Parameters
    ----------
    K : ndarray, shape (3, 6), optional
        State-feedback gain; default `design_lqr(LqrWeights(), model)`.
    model : AttitudeModel, optional
        Hover model; default `AttitudeModel.from_params(1e-3, params)`. Its Ts is the filter's.
    params : QuadrotorParams
        Physical parameters of f (Table 2); must be those the model was built from.
    q_x : float
        Process noise variance per step on each of the six attitude states [rad^2 and
        rad^2/s^2]. Default 1e-9: f is the exact Euler step of eq. (1), so only a token value
        (it keeps Q > 0 for the DARE); between 1e-10 and 1e-8 it changes no result of the sweep
        by more than 3 %, while 1e-6 makes the fault estimate about 1.5 times slower.
    q_d : float
        Random-walk variance per step of each fault component [(N m)^2]. It sets the filter's
        bandwidth for the fault, traded against the noise of d^, which u = ... - d^ passes
        straight to the torques. Default 1e-4, chosen by a sweep over 1e-6 ... 1e-3 on the
        nonlinear plant at hover (Ts = 1 ms, sigma_v^2 = pi/9 1e-4, omega_d from the commands
        in plant and filter): a 1 N m fault step is estimated to 90 % in 0.10 s and stays
        within 5 % after 0.18 s (noise-free); with the noise, the paper's fault (-10 N m pitch,
        -13 N m yaw) settles within 5 % in 0.18 s with a peak rate of 11 rad/s, and on a fault-
        free hover d^ has a standard deviation of 0.03 N m per axis and the torque noise is 0.1
        N m RMS (angles 1.2e-3 rad RMS). Ten times smaller cuts the noise to a third but
        settles in 0.26 s (0.35 s for the paper's fault, peak rate 14 rad/s); ten times larger
        settles in 0.12 s at 2-3 times the noise.
    q_d_psi : float, optional
        q_d of the yaw fault alone [(N m)^2]; default q_d (the paper's filter: one q_d).
    sigma_omega : float
        Standard deviation of omega_d in the G_p G_p^T term of Q [rad/s] (1 as in section 6).
    noise_variance : float
        sigma_v^2, the angle noise variance the filter assumes [rad^2].
    omega_d_source : {"command", "acting", "zero"}
        omega_d of the prediction from the commanded thrust and torques u_k (default, the
        brief's choice), from the thrust and u_k + d^ (the estimated acting torques), or 0.
    omega_max : float
        Rotor speed limit in eq. (4) for omega_d [rad/s]; inf reproduces the paper.
    prefilter : bool
        Exact pre-filter M* instead of the paper's selector M (see `setpoint_matrix`).
    P0 : ndarray, shape (9, 9), optional
        Initial prior covariance; default the steady-state prior of `steady_state_kalman`, so
        the filter starts converged at hover and `linearization()` holds from the first step.
    backend : {"numba", "filterpy"}
        "numba": the compiled in-place kernel (about 2 us a step). "filterpy": filterpy's
        own update() and predict() (the reference, tens of us a step).
    name : str
        Label in reports.
    """

    name = "ekf_lqr"

    def __init__(self, K: np.ndarray | None = None, model: AttitudeModel | None = None,
                 params: QuadrotorParams = TABLE2, *, q_x: float = DEFAULT_Q_X,
                 q_d: float = DEFAULT_Q_D, q_d_psi: float | None = None, sigma_omega: float = DEFAULT_SIGMA_OMEGA,
                 noise_variance: float = DEFAULT_NOISE_VARIANCE, omega_d_source: str = "command",
                 omega_max: float = math.inf, prefilter: bool = False,
                 P0: np.ndarray | None = None, backend: str = "numba", name: str = "ekf_lqr"):
        if omega_d_source not in OMEGA_D_SOURCES:
            raise ValueError(f"omega_d_source must be one of {OMEGA_D_SOURCES}, not {omega_d_source!r}")
        if backend not in ("numba", "filterpy"):
            raise ValueError(f"backend must be 'numba' or 'filterpy', not {backend!r}")
        q_d_psi = q_d if q_d_psi is None else q_d_psi
        if not (q_x > 0 and q_d > 0 and q_d_psi > 0 and noise_variance > 0):
            raise ValueError("q_x, q_d, q_d_psi and noise_variance must be positive")
        self.model = AttitudeModel.from_params(1e-3, params) if model is None else model
        self.params = params
        self.name = name
        self.q_x, self.q_d, self.sigma_omega = float(q_x), float(q_d), float(sigma_omega)
        self.q_d_psi = float(q_d_psi)
        self.noise_variance = float(noise_variance)
        self.omega_d_source = omega_d_source
        self.backend = backend
        self._K = np.ascontiguousarray(design_lqr(LqrWeights(), self.model) if K is None else K,
                                       dtype=float)
        self.M = setpoint_matrix(self._K, prefilter)
        self.R = self.noise_variance * np.eye(N_Y)
        self.Q_hover = np.diag([self.q_x] * N_X + [self.q_d, self.q_d, self.q_d_psi])
        """Q at hover (G_p = 0), the one of the steady-state filter [rad^2, ..., (N m)^2]."""
        self.P_ss, self.L_ss = steady_state_kalman(self.model, self.Q_hover, self.R)

        p = params
        self._cst = np.zeros(1, EKF_LQR_CONSTANTS)
        c = self._cst[0]
        c["law"] = np.hstack([self._K, self.M])
        c["R"] = self.R
        c["Ts"] = self.model.Ts
        c["I1"], c["I2"], c["I3"] = p.I1, p.I2, p.I3
        c["jr_x"], c["jr_y"] = p.J_R / p.I_x, p.J_R / p.I_y
        c["l_x"], c["l_y"], c["l_z"] = p.l / p.I_x, p.l / p.I_y, p.l / p.I_z
        c["b"], c["d"] = p.b, p.d
        c["omega_max"] = omega_max
        c["q_x"], c["q_d"], c["sigma2"] = self.q_x, self.q_d, self.sigma_omega ** 2
        c["q_d_psi"] = self.q_d_psi
        c["source"] = float(OMEGA_D_SOURCES.index(omega_d_source))
        c["rotors"] = p.b, p.d, math.inf
        self._law = c["law"]
        """[K | M], the law (7) as `control_law` reads it (a view of the constants)."""
        self._P0 = self.P_ss.copy() if P0 is None else np.array(P0, dtype=float)

        self._buf = np.zeros(1, EKF_LQR_BUFFER)
        self._b = self._buf[0]
        """The buffer's record (a view: `self._b["P"]` is the live P_{k+1|k})."""
        self._u = np.zeros(N_U)
        self._ekf = None
        self.reset()

    @property
    def ekf(self):
        """The filterpy filter (`AttitudeEkf`); its arrays view the kernel's buffer (read them, do
        not rebind). Made on first use: filterpy (with scipy.stats) takes 0.7 s to import, which
        the numba kernel, and so every in-process flight, does without."""
        if self._ekf is None:
            self._ekf = attitude_ekf(self._cst)
            self._bind_views()
        return self._ekf

    # -- filterpy arrays as views of the buffer ---------------------------------------------
    def _view(self, field: str, shape: tuple[int, ...]) -> np.ndarray:
        return self._b[field].reshape(shape)

    def _bind_views(self) -> None:
        e = self._ekf
        e.x = e.x_prior = self._view("z", (N_Z, 1))
        e.x_post = self._view("zp", (N_Z, 1))
        e.P = e.P_prior = self._view("P", (N_Z, N_Z))
        e.P_post = self._view("PP", (N_Z, N_Z))
        e.F = self._view("F", (N_Z, N_Z))
        e.Q = self._view("Q", (N_Z, N_Z))
        e.K = self._view("L", (N_Z, N_Y))
        e.y = self._view("nu", (N_Y, 1))
        e.S = self._view("S", (N_Y, N_Y))
        e.SI = self._view("SI", (N_Y, N_Y))
        e.R = self.R.copy()

    def reset(self) -> None:
        """Hover, no fault: z^ = 0 and the initial covariance P0."""
        self._buf.view(np.float64)[:] = 0.0
        b = self._b
        b["t_last"] = np.nan
        self._view("P", (N_Z, N_Z))[:] = self._P0       # ekf.P
        self._view("PP", (N_Z, N_Z))[:] = self._P0      # ekf.P_post
        self._view("F", (N_Z, N_Z))[:] = np.eye(N_Z)    # ekf.F
        self._view("Q", (N_Z, N_Z))[:] = self.Q_hover   # ekf.Q

    def clear_faults(self) -> None:
        """Zero the fault estimate d^ of the prior and the posterior (angles, rates and the
        covariance kept)."""
        b = self._b
        b["z"][6:9] = 0.0
        b["zp"][6:9] = 0.0

    def seed_from(self, other: EkfLqr) -> None:
        """Take over the running estimate of `other` (another EKF-LQR, e.g. the delay-line one
        of `autopilot.control.ekf_predictor`) between two steps, for a switch of gains in flight
        (`autopilot.vehicle.controller_assembly.ControllerAssembly.fly_measured_angles`): the
        prior z^_{k+1|k} and the posterior z^_{k|k} (angles, rates, faults), the time of the last
        sample and the last command and acting torques are copied; the covariance restarts at
        this filter's own steady state P_ss (`steady_state_kalman`: `other`'s is of other noises),
        so its gain is the one its cascade check was made with. The next step's torque is then
        what this loop's law asks of the estimate `other` had (no reset, no step from a restart).
        Copies in place (no array allocated)."""
        src, dst = other._b, self._b
        for name in ("z", "zp", "t_last", "thrust_last", "u_last", "u_act"):
            dst[name] = src[name]
        dst["P"] = self._P0.ravel()
        dst["PP"] = self._P0.ravel()

    # -- the 1 kHz step --------------------------------------------------------------------
    def step(self, sample, angle_sp, thrust, torque_out):
        if self.backend == "numba":
            _ekf_lqr_step(self._buf, self._cst, sample, angle_sp, float(thrust), torque_out)
        else:
            self._step_filterpy(sample, angle_sp, float(thrust), torque_out)

    def set_rotor_limits(self, params: QuadrotorParams, omega_max: float) -> None:
        """See `InnerLoop.set_rotor_limits` (the numba kernel; the filterpy reference keeps
        the paper's filter)."""
        self._cst[0]["rotors"] = params.b, params.d, omega_max

    def cascade_kernel(self):
        if self.backend == "numba":
            return _ekf_inner_step, (self._buf, self._cst)
        return python_inner_step, (self,)

    def estimate_buffer(self) -> np.ndarray | None:
        """z^_{k|k} in the kernel's buffer (the numba backend; None for filterpy's, which rebinds)."""
        return self._b["zp"] if self.backend == "numba" else None

    def _step_filterpy(self, sample, angle_sp, thrust, torque_out):
        """The same step with filterpy's own update() and predict() (reference, allocates)."""
        e, C_e = self.ekf, self.model.C_e
        e.update(np.asarray(sample[S_ANGLES:S_ANGLES + 3], dtype=float).reshape(N_Y, 1),
                 HJacobian=lambda x: C_e, Hx=lambda x: C_e @ x)
        zp = e.x[:, 0].copy()
        control_law(zp, np.asarray(angle_sp, dtype=float), self._law, torque_out)
        rot = np.zeros(4)
        c = self._cst[0]
        omega_d = _omega_d(thrust, torque_out, zp[6:9], c, rot)
        F = np.zeros((N_Z, N_Z))
        _jacobian(zp, omega_d, c, F.reshape(N_Z * N_Z))
        Q = np.zeros((N_Z, N_Z))
        _process_noise(zp, c, Q.reshape(N_Z * N_Z))
        e.F, e.Q = F, Q
        e.predict(u=(torque_out.copy(), omega_d))
        # write filterpy's results into the buffer and view it again, so that both backends
        # expose the same arrays
        new = dict(x=e.x, x_post=zp.reshape(N_Z, 1), P=e.P, P_post=e.P_post, F=F, Q=Q, K=e.K,
                   y=e.y, S=e.S, SI=e.SI)
        self._bind_views()
        for key, value in new.items():
            getattr(e, key)[:] = value
        self._b["rot"] = rot
        self._b["omega_d"] = omega_d

    # -- inspection ------------------------------------------------------------------------
    @property
    def estimate(self) -> np.ndarray:
        """z^_{k|k} = [x^; d^], the filtered estimate the last control u_k used (a copy).

        Units: [rad, rad/s, rad, rad/s, rad, rad/s, N m, N m, N m]. (The one-step prediction
        z^_{k+1|k} is `prediction`.)
        """
        return self._b["zp"].copy()

    @property
    def prediction(self) -> np.ndarray:
        """z^_{k+1|k}, the prior for the next step (a copy)."""
        return self._b["z"].copy()

    @property
    def covariance(self) -> np.ndarray:
        """P_{k|k}, the covariance of `estimate` (a copy)."""
        return self._view("PP", (N_Z, N_Z)).copy()

    @property
    def omega_d(self) -> float:
        """omega_d used by the last prediction [rad/s]."""
        return float(self._b["omega_d"])

    @property
    def K(self) -> np.ndarray:
        return self._K

    # -- cascade analysis ------------------------------------------------------------------
    def linearization(self) -> LinearInnerLoop:
        """The loop at hover with the steady-state Kalman gain, as a linear system y, a_d -> u.

        Derivation (order update, control, predict; controller state s_k = z^_{k|k-1}). At
        hover omega_d = 0 and f is linear to first order, f(z, u) = A~_e z + B~_e u. With the
        steady-state gain L of `steady_state_kalman` and K_e = [K, I3]:

            update   z^_{k|k} = (I - L C_e) s_k + L y_k
            control  u_k      = M a_d - K_e z^_{k|k}
                              = -K_e (I - L C_e) s_k - K_e L y_k + M a_d
            predict  s_{k+1}  = A~_e z^_{k|k} + B~_e u_k
                              = (A~_e - B~_e K_e) z^_{k|k} + B~_e M a_d

        hence, in the form of `LinearInnerLoop` (u = -H_u s + D_y y + D_r a_d):

            Phi   = (A~_e - B~_e K_e)(I - L C_e)     Gam_y = (A~_e - B~_e K_e) L
            Gam_r = B~_e M                            H_u   = K_e (I - L C_e)
            D_y   = -K_e L                            D_r   = M

        The direct feed-through D_y is non-zero because u_k uses y_k. The omitted terms are of
        second order in the signals: omega_d is first order in tau_psi but only multiplies
        rates in f, and the covariance's dependence on the state changes the gain only at first
        order, which multiplies a first-order innovation.
        """
        m = self.model
        K_e = np.hstack([self._K, np.eye(N_U)])
        I_LC = np.eye(N_Z) - self.L_ss @ m.C_e
        A_cl = m.A_e - m.B_e @ K_e
        return LinearInnerLoop(Phi=A_cl @ I_LC, Gam_y=A_cl @ self.L_ss, Gam_r=m.B_e @ self.M,
                               H_u=K_e @ I_LC, D_y=-K_e @ self.L_ss, D_r=self.M.copy())


def _benchmark(n: int = 200_000) -> float:
    """Cost of one `EkfLqr.step` on a noisy hover [us] (run `python -m autopilot.control.ekf_lqr`)."""
    import time

    loop = EkfLqr()
    rng = np.random.default_rng(0)
    # a ring of preallocated samples, as a simulation reuses its sample array (the kernel's
    # cost does not depend on the values)
    ring = [np.zeros(10) for _ in range(1024)]
    for s in ring:
        s[S_ANGLES:S_ANGLES + 3] = math.sqrt(DEFAULT_NOISE_VARIANCE) * rng.standard_normal(3)
    sp = np.zeros(3)
    u = np.zeros(3)
    thrust = TABLE2.hover_thrust
    for k in range(1000):  # compile and warm up
        loop.step(ring[k & 1023], sp, thrust, u)
    best = math.inf
    for _rep in range(5):
        loop.reset()
        t0 = time.perf_counter()
        for k in range(n):
            loop.step(ring[k & 1023], sp, thrust, u)
        best = min(best, (time.perf_counter() - t0) / n * 1e6)
    return best


if __name__ == "__main__":
    print(f"EkfLqr.step: {_benchmark():.2f} us/step (best of 5, noisy hover)")
