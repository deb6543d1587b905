"""Per-axis position gains (PX4's MPC_XY_P and MPC_Z_P; `OuterGains.k_p2_z`) through the compiled
outer step, against the closed-form step response of each axis, and in the cascade check.

The outer loops (12), (11), (10) fly a point mass that realises the attitude and thrust
set-points at once (an ideal inner loop; at small angles x_dd = theta_d F_t / m, y_dd = -phi_d
F_t / m, z_dd = F_t / m - g), so every axis is the same linear loop with its own P gain:
with k_i2 = 0 and the acceleration held over T_o (the double integrator integrated exactly),
the error e = p - p_d and the velocity v of an axis step as

    [e, v]_{k+1} = Phi [e, v]_k,   Phi = [[1 - a T^2/2, T - b T^2/2], [-a T, 1 - b T]]

with a = k_p1 k_p2 (k_p2 of the axis), b = k_p1. Phi's eigenvalues r exp(+-i theta) give
e_k = r^k (A cos k theta + B sin k theta), A = e_0, B from e_1: the closed form.
"""
import math

import numpy as np
import pytest

from autopilot.control.outer_loop import FOLLOW_HOLD, OUTER_STATE, OuterGains, new_outer_state, outer_step
from quadwire.airframe import TABLE2
from quadwire.signals import S_T, S_VX, S_X, SENSOR_FIELDS

T_O = 0.01
K_P1, K_P2_XY, K_P2_Z = 3.4475, 1.0, 6.0


def closed_form_error(k_p1: float, k_p2: float, e0: float, k: np.ndarray) -> np.ndarray:
    """e_k of one axis after a step e_0 from rest (module text): complex eigenvalues here."""
    a, b, T = k_p1 * k_p2, k_p1, T_O
    trace = 2.0 - a * T * T / 2.0 - b * T
    det = 1.0 - b * T + a * T * T / 2.0
    assert trace * trace / 4.0 < det, "the closed form below is for complex eigenvalues"
    r = math.sqrt(det)
    theta = math.acos(trace / (2.0 * r))
    e1 = (1.0 - a * T * T / 2.0) * e0
    B = (e1 - r * math.cos(theta) * e0) / (r * math.sin(theta))
    return r ** k * (e0 * np.cos(k * theta) + B * np.sin(k * theta))


def fly_point_mass(gains: OuterGains, step, n: int) -> np.ndarray:
    """Positions [m] (n + 1, 3) of the point mass from rest at 0 after a hold-point step."""
    m, g = TABLE2.m, TABLE2.g
    state = new_outer_state(T_O, m, g)      # no limits (inf), the paper's thrust floor
    assert state.dtype == OUTER_STATE
    o = state[0]
    o["k_p1"], o["k_p2"], o["k_i2"], o["k_p2_z"] = gains.k_p1, gains.k_p2, gains.k_i2, gains.k_p2_z
    o["hold"], o["follow"] = step, FOLLOW_HOLD
    sample = np.zeros(len(SENSOR_FIELDS))
    command, setpoints = np.zeros(4), np.zeros(9)
    p, v = np.zeros(3), np.zeros(3)
    out = [p.copy()]
    for k in range(n):
        sample[S_T] = k * T_O
        sample[S_X:S_X + 3], sample[S_VX:S_VX + 3] = p, v
        outer_step(sample, state, np.zeros((1, 3)), command, setpoints)
        f = command[0] / m
        acc = np.array([setpoints[1] * f, -setpoints[0] * f, f - g])
        p = p + T_O * v + 0.5 * T_O * T_O * acc
        v = v + T_O * acc
        out.append(p.copy())
    return np.array(out)


def test_each_axis_steps_as_the_closed_form_of_its_own_gain():
    gains = OuterGains(K_P1, K_P2_XY, 0.0, K_P2_Z)
    step = np.array([1.0, -0.5, 0.5])   # z: u~_3 stays above -g (no floor of (10) acts)
    n = 600
    p = fly_point_mass(gains, step, n)
    k = np.arange(n + 1)
    for axis, k_p2 in ((0, K_P2_XY), (1, K_P2_XY), (2, K_P2_Z)):
        expected = step[axis] + closed_form_error(K_P1, k_p2, -step[axis], k)
        assert np.max(np.abs(p[:, axis] - expected)) < 1e-9 * abs(step[axis])
    # the gains differ enough to tell: z (a = 20.7 1/s^2, zeta 0.38) overshoots by 28 %, x and y
    # (a = 3.4, zeta 0.93) by under 1 %; a second in, z has passed its target, x is at 58 %
    assert p[:, 2].max() / step[2] == pytest.approx(1.0 + math.exp(-math.pi * 0.379 / math.sqrt(1 - 0.379 ** 2)),
                                                     abs=0.02)
    assert p[:, 0].max() / step[0] < 1.01
    assert p[100, 2] / step[2] > 1.1 and 0.55 < p[100, 0] / step[0] < 0.62


def test_equal_gains_fly_the_paper_loop_to_the_bit():
    """k_p2_z = k_p2 (the paper's one gain) is the loop of before: same numbers to the bit."""
    one = fly_point_mass(OuterGains(K_P1, 2.0, 0.5), [1.0, 1.0, 1.0], 200)
    both = fly_point_mass(OuterGains(K_P1, 2.0, 0.5, 2.0), [1.0, 1.0, 1.0], 200)
    assert np.array_equal(one, both)
    assert OuterGains(K_P1, 2.0, 0.5) == OuterGains(K_P1, 2.0, 0.5, 2.0)
    assert OuterGains(K_P1, 2.0, 0.5).as_tuple() == (K_P1, 2.0, 0.5)
    assert OuterGains(*OuterGains(K_P1, 2.0, 0.5, 3.0).as_tuple()).k_p2_z == 3.0
    with pytest.raises(ValueError):
        OuterGains(K_P1, 2.0, 0.5, math.inf)
