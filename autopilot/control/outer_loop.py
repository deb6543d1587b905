"""Outer loops at T_o = 10 ms: PI position (12), P velocity (11), set-point conversion (10).

Identical gains on the three Cartesian axes, as in the paper, except that the position P gain
of z may differ from that of x and y (PX4's MPC_Z_P beside MPC_XY_P; `OuterGains.k_p2_z`,
equal to k_p2 in the paper's sets, so their flights are unchanged to the bit). The equations are compiled
(numba) and composed into one compiled outer step (`outer_step`): in the split SITL this runs
every 10th step of a 1 kHz round trip, where plain Python cost ~28 us each time on caches
the other process had just used (~2.8 us a step). Python callers (tests, tools) call the same
functions.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from autopilot.control.gains import PAPER_GAINS, VEHICLE_GAINS, OuterGains  # noqa: F401  (re-exported)
from quadwire.signals import S_PSI, S_T, S_VX, S_X


@numba.njit(cache=True)
def position_pi_step(pi, k_p2, k_i2, T_o, p_d, p, v_d_out, k_p2_z):
    """Eq. (12) per axis, with the trapezoid integral accumulated (method.md section 9).

        e_k = p_d,k - p_k
        I_k = I_{k-1} + (T_o / 2) (e_k + e_{k-1})
        v_d,k = k_p2 e_k + k_i2 I_k          (k_p2_z in place of k_p2 on z)

    The printed eq. (12) drops the accumulation; without it the loop has no integral action.

    Parameters
    ----------
    pi : ndarray (6,)
        Integrator state [I (3) [m s]; e_{k-1} (3) [m]], updated in place.
    k_p2, k_i2 : float
        Gains [1/s] (x and y), [1/s^2].
    k_p2_z : float
        P gain of z [1/s] (the paper's: k_p2).
    T_o : float
        Outer-loop step [s].
    p_d, p : ndarray (>= 3,)
        Position reference and position [m].
    v_d_out : ndarray (>= 3,)
        Written with the velocity set-point [m/s].
    """
    half = 0.5 * T_o
    for i in range(3):
        e = p_d[i] - p[i]
        pi[i] += half * (e + pi[3 + i])
        pi[3 + i] = e
        v_d_out[i] = (k_p2 if i < 2 else k_p2_z) * e + k_i2 * pi[i]


class PositionPI:
    """Eq. (12) on three axes (`position_pi_step`) with its state, for Python callers
    (`k_p2_z`: the P gain of z, default k_p2)."""

    def __init__(self, k_p2: float, k_i2: float, T_o: float, k_p2_z: float | None = None):
        self.k_p2, self.k_i2, self.T_o = k_p2, k_i2, T_o
        self.k_p2_z = k_p2 if k_p2_z is None else k_p2_z
        self.state = np.zeros(6)
        """[integral (3) [m s]; previous error (3) [m]]."""
        self.integral = self.state[0:3]
        self._v_d = np.zeros(3)

    def reset(self) -> None:
        self.state[:] = 0.0

    def update(self, p_d, p) -> tuple[float, float, float]:
        """Velocity set-point [m/s] from the position reference p_d and position p [m]."""
        position_pi_step(self.state, self.k_p2, self.k_i2, self.T_o, np.asarray(p_d, dtype=float),
                         np.asarray(p, dtype=float), self._v_d, self.k_p2_z)
        return float(self._v_d[0]), float(self._v_d[1]), float(self._v_d[2])


@numba.njit(cache=True)
def velocity_p(k_p1: float, v_d, v) -> tuple[float, float, float]:
    """Eq. (11): virtual controls u~ = k_p1 (v_d - v) [m/s^2]."""
    return (k_p1 * (v_d[0] - v[0]), k_p1 * (v_d[1] - v[1]), k_p1 * (v_d[2] - v[2]))


MIN_VERTICAL_ACCEL = 0.1
"""Lower bound on u~_3 + g [m/s^2] in eq. (10): the conversion divides by it, and a command
to fall faster than free fall (u~_3 + g <= 0) has no tilt that realises it."""


@numba.njit(cache=True)
def setpoints_from_virtual(u1: float, u2: float, u3: float, m: float, g: float,
                           min_vertical_accel: float = MIN_VERTICAL_ACCEL, psi_d: float = 0.0):
    """Eq. (10): thrust and attitude set-points from the virtual controls of eq. (9).

    With a heading psi_d the small-angle inverse of eq. (2) rotates the horizontal virtual
    controls into the heading: theta_d = (u~_1 cos psi_d + u~_2 sin psi_d) / (u~_3 + g),
    phi_d = (u~_1 sin psi_d - u~_2 cos psi_d) / (u~_3 + g); psi_d = 0 (the paper's) is the
    printed form, computed as printed (the paper's flights stay bit-identical).

    Parameters
    ----------
    u1, u2, u3 : float
        Desired accelerations x_dd, y_dd, z_dd [m/s^2] (paper frame, z up).
    m, g : float
        Mass [kg], gravity [m/s^2].
    min_vertical_accel : float
        Floor of u~_3 + g [m/s^2], so of the thrust (m times it).
    psi_d : float
        Heading set-point [rad] (core frame: from East, counter-clockwise).

    Returns
    -------
    thrust : float
        F~_t = m (u~_3 + g) [N].
    phi_d, theta_d, psi_d : float
        -u~_2 / (u~_3 + g), u~_1 / (u~_3 + g) at psi_d = 0 (rotated otherwise), psi_d [rad].
    """
    a_z = max(u3 + g, min_vertical_accel)
    if psi_d == 0.0:
        return m * a_z, -u2 / a_z, u1 / a_z, psi_d
    c, s = math.cos(psi_d), math.sin(psi_d)
    return m * a_z, (u1 * s - u2 * c) / a_z, (u1 * c + u2 * s) / a_z, psi_d


@numba.njit(cache=True)
def heading_step(o, psi_meas):
    """One outer step of the heading reference psi_d (o.psi_ref, rate o.psi_rate) of the
    OUTER_STATE record `o`.

    o.yaw_mode YAW_AS_GIVEN: psi_d = o.psi_sp as given (the paper's loop: 0, no dynamics).
    YAW_HEADING: towards the heading o.psi_sp, YAW_RATE: at the yaw rate o.psi_sp; both with
    |rate| <= o.yaw_rate_max and |acceleration| <= o.yaw_acc_max, braking on the curve
    sqrt(2 A |e|) so the reference stops at the target. The reference is kept on the measured
    psi's branch (the plant's psi is continuous; a reference more than pi away is moved by whole
    turns, its target with it), so the psi error the inner loop sees is in (-pi, pi] and a 2 pi
    step never reaches it. Returns psi_d [rad].
    """
    if o.yaw_mode == YAW_AS_GIVEN:
        o.psi_ref = o.psi_sp
        o.psi_rate = 0.0
        return o.psi_ref
    T = o.T_o
    psi = o.psi_ref
    r = o.psi_rate
    d = psi - psi_meas
    if d > math.pi or d < -math.pi:
        shift = 2.0 * math.pi * math.floor(-d / (2.0 * math.pi) + 0.5)
        psi += shift
        if o.yaw_mode == YAW_HEADING:
            o.psi_sp += shift
    r_max = o.yaw_rate_max
    dv = o.yaw_acc_max * T
    if o.yaw_mode == YAW_HEADING:
        e = o.psi_sp - psi
        # the discrete braking curve: from this speed, slowing by dv a step stops at e
        v = min(r_max, math.sqrt(0.25 * dv * dv + 2.0 * o.yaw_acc_max * abs(e)) - 0.5 * dv)
        v_des = v if e > 0.0 else -v
    else:
        v_des = min(max(o.psi_sp, -r_max), r_max)
    r_prev = r
    r += min(max(v_des - r, -dv), dv)
    psi += r * T
    if o.yaw_mode == YAW_HEADING and abs(o.psi_sp - psi) <= dv * T and abs(r_prev) <= dv:
        psi = o.psi_sp
        r = 0.0
    o.psi_ref = psi
    o.psi_rate = r
    return psi


# `outer_step`'s state, one record (`FlightController` keeps it): named fields the compiled
# kernels read as `o.k_p1` (a record field compiles to the same constant-offset load as a flat
# array's element: measured in `bench/closed_loop.py`), the modes as integers.
FOLLOW_HOLD, FOLLOW_TABLE, FOLLOW_ATTITUDE = 0, 1, 2
"""`follow`: hold `hold`; follow the reference table; fly the attitude target `att`."""
YAW_AS_GIVEN, YAW_HEADING, YAW_RATE = 0, 1, 2
"""`yaw_mode`: psi_d = psi_sp as given (the paper's flights: 0); towards the heading psi_sp; at the
yaw rate psi_sp; the last two rate- and acceleration-limited (`heading_step`)."""
SATURATED_HORIZONTAL, SATURATED_THRUST = 1, 2
"""Bits of `saturated`: the last outer step limited the angle set-points / the thrust."""

OUTER_STATE = np.dtype([
    ("k_p1", np.float64),          # velocity P gain of (11) [1/s]
    ("k_p2", np.float64),          # position P gain of (12), x and y [1/s]
    ("k_i2", np.float64),          # position I gain of (12) [1/s^2]
    ("k_p2_z", np.float64),        # position P gain of z [1/s] (the paper's: k_p2)
    ("T_o", np.float64),           # outer step [s]
    ("m", np.float64),             # mass [kg], for (10)
    ("g", np.float64),             # gravity [m/s^2]
    ("min_accel", np.float64),     # floor of u~_3 + g in (10) [m/s^2]
    ("follow", np.int64),          # FOLLOW_*
    ("t0", np.float64),            # time of the reference table's first row [s]
    ("hold", np.float64, (3,)),    # position held without a reference [m]
    ("pi", np.float64, (6,)),      # `position_pi_step` state: integral (3) [m s], previous error (3) [m]
    ("tilt_max", np.float64),      # largest tilt set-point sqrt(phi_d^2 + theta_d^2) [rad]; inf: none (the paper's)
    ("thrust_max", np.float64),    # largest thrust command [N]; inf: none
    ("angle_rate", np.float64),    # largest change of phi_d or theta_d per second [rad/s]; inf: none
    ("saturated", np.int64),       # SATURATED_* bits of the last outer step
    ("yaw_mode", np.int64),        # YAW_*
    ("psi_sp", np.float64),        # heading target [rad] (continuous, the vehicle's branch) or yaw-rate target [rad/s]
    ("psi_ref", np.float64),       # heading reference psi_d [rad] (continuous: on the measured psi's branch)
    ("psi_rate", np.float64),      # its rate [rad/s]
    ("yaw_rate_max", np.float64),  # largest |rate| of the heading reference [rad/s] (MPC_YAWRAUTO_MAX / MPC_MAN_Y_MAX)
    ("yaw_acc_max", np.float64),   # largest |acceleration| of it [rad/s^2] (MPC_YAWRAUTO_ACC)
    ("yaw_kp", np.float64),        # psi~_d = yaw_kp psi_d + yaw_kd psi_dot_d: the inner loop's yaw set-point
    ("yaw_kd", np.float64),        #   (K_psi / M_psi, K_psidot / M_psi; `FlightController.inner`)
    ("att", np.float64, (3,)),     # the attitude target of FOLLOW_ATTITUDE: phi_d, theta_d [rad], thrust [N]
    ("ground", np.bool_),          # ground contact (the land detector): level set-points at the thrust floor,
                                   #   the PI integral held at zero, as PX4's mc_pos_control (the paper's: never)
], align=True)
"""`outer_step`'s gains, constants, reference mode and PI state: a one-element array of this
dtype (`new_outer_state`); the kernels take the array and work on its record."""


def new_outer_state(T_o: float, m: float, g: float, min_accel: float | None = None) -> np.ndarray:
    """A one-record OUTER_STATE array: no gains yet, FOLLOW_HOLD at the origin, no limits
    (inf: the paper's loop), the heading as given (0)."""
    state = np.zeros(1, OUTER_STATE)
    o = state[0]
    o["T_o"], o["m"], o["g"] = T_o, m, g
    o["min_accel"] = MIN_VERTICAL_ACCEL if min_accel is None else min_accel
    o["tilt_max"] = o["thrust_max"] = o["angle_rate"] = math.inf
    return state


@numba.njit(cache=True)
def reference_row(t, t0, T_o, n):
    """Row of a reference tabulated at t0 + j T_o nearest to time t, held at both ends."""
    j = int(round((t - t0) / T_o))
    return min(max(j, 0), n - 1)


@numba.njit(cache=True)
def outer_step(sample, state, table, command, setpoints):
    """One outer step: (12), (11) and (10) from a sensor sample, then the limits the paper omits.

    Deviations from the paper (none acts while its limit is inf, the default: the paper's
    flights are unchanged to the bit): the thrust is capped at o.thrust_max; the angle
    set-points are scaled down to the tilt o.tilt_max (MPC_TILTMAX_AIR) and rate-limited
    to o.angle_rate [rad/s] from the previous outer step's (so the attitude loop stays
    inside the small-angle range of (10) and, with the rates it answers with, inside the rate
    polytope its LMI certificate covers); and while a horizontal (vertical) limit acts, the
    PI integral (12) of x and y (z) keeps its previous value (clamping anti-windup).

    Parameters
    ----------
    sample : ndarray
        Sensor sample, layout `quadwire.signals.SENSOR_FIELDS` (t, angles, position, velocity).
    state : ndarray (1,) of OUTER_STATE
        Gains, T_o, m, g, the thrust floor, the reference mode and the PI state; its record `o`.
    table : ndarray (n, 3)
        Position reference on the outer grid from o.t0 on [m].
    command : ndarray (4,)
        command[0] is written with the thrust F~_t [N].
    setpoints : ndarray (9,)
        Written with (phi_d, theta_d, psi_d [rad], p_d [m], v_d [m/s]).
    """
    o = state[0]
    p_d = setpoints[3:6]
    v_d = setpoints[6:9]
    pi = o.pi
    i_x, i_y, i_z = pi[0], pi[1], pi[2]
    # (loops, not `p_d[:] = ...`: a slice assignment compiles numba's shape-mismatch message, ~3 s)
    if o.follow == FOLLOW_ATTITUDE:
        # An attitude target: the angles and the thrust as given (the thrust floored as (10) floors it).
        for i in range(3):
            p_d[i] = sample[S_X + i]
            v_d[i] = sample[S_VX + i]
        psi_ref = heading_step(o, sample[S_PSI])
        phi_d, theta_d = o.att[0], o.att[1]
        thrust = max(o.att[2], o.m * o.min_accel)
    else:
        if o.follow == FOLLOW_TABLE:
            row = table[reference_row(sample[S_T], o.t0, o.T_o, table.shape[0])]
            for i in range(3):
                p_d[i] = row[i]
        else:
            for i in range(3):
                p_d[i] = o.hold[i]
        position_pi_step(pi, o.k_p2, o.k_i2, o.T_o, p_d, sample[S_X:S_X + 3], v_d, o.k_p2_z)
        u1, u2, u3 = velocity_p(o.k_p1, v_d, sample[S_VX:S_VX + 3])
        psi_ref = heading_step(o, sample[S_PSI])
        thrust, phi_d, theta_d, psi_ref = setpoints_from_virtual(u1, u2, u3, o.m, o.g, o.min_accel, psi_ref)
    if o.ground:
        # Ground contact: no corrections (PX4: the set-point emptied, thrust to its minimum).
        for i in range(6):
            pi[i] = 0.0
        i_x = i_y = i_z = 0.0
        phi_d = 0.0
        theta_d = 0.0
        thrust = o.m * o.min_accel
    # The inner loop's yaw set-point psi~_d of x_d (method.md section 3).
    psi_d = o.yaw_kp * psi_ref + o.yaw_kd * o.psi_rate
    saturated = 0
    if thrust > o.thrust_max:
        thrust = o.thrust_max
        pi[2] = i_z
        saturated |= SATURATED_THRUST
    tilt = math.sqrt(phi_d * phi_d + theta_d * theta_d)
    horizontal = False
    if tilt > o.tilt_max:
        phi_d *= o.tilt_max / tilt
        theta_d *= o.tilt_max / tilt
        horizontal = True
    step = o.angle_rate * o.T_o
    if abs(phi_d - setpoints[0]) > step:
        phi_d = setpoints[0] + (step if phi_d > setpoints[0] else -step)
        horizontal = True
    if abs(theta_d - setpoints[1]) > step:
        theta_d = setpoints[1] + (step if theta_d > setpoints[1] else -step)
        horizontal = True
    if horizontal:
        pi[0] = i_x
        pi[1] = i_y
        saturated |= SATURATED_HORIZONTAL
    o.saturated = saturated
    command[0] = thrust
    setpoints[0] = phi_d
    setpoints[1] = theta_d
    setpoints[2] = psi_d
