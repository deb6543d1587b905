"""Tests of the EKF-based LQR inner loop (autopilot.control.ekf_lqr, paper section 3.2, method.md section 8)."""
import dataclasses
import math

import numpy as np
import pytest

from autopilot.control.attitude_model import AttitudeModel
from autopilot.control.ekf_lqr import (
    _F_COLUMNS,
    _F_COUNT,
    DEFAULT_NOISE_VARIANCE,
    EKF_LQR_BUFFER,
    EkfLqr,
    _covariance_predict,
    _jacobian,
    _predict_state,
    _process_noise,
    steady_state_kalman,
)
from autopilot.control.lqr import riccati_residual
from quadwire.airframe import TABLE2
from quadwire.mixing import mix
from quadwire.signals import S_ANGLES, SENSOR_FIELDS
from sitl.plant import dynamics as plant_dynamics

HOVER = TABLE2.hover_thrust
MODEL = AttitudeModel.from_params()
TS = 1e-3
ASYMMETRIC = dataclasses.replace(TABLE2, I_x=4.1e-3, I_y=5.6e-3, I_z=8.81e-3)
"""An airframe with I_x != I_y, so that I3 != 0 and every coupling of eq. (1) is exercised."""
AIRFRAMES = pytest.mark.parametrize("params", [TABLE2, ASYMMETRIC], ids=["table2", "asymmetric"])
# z = [phi, phi_dot, theta, theta_dot, psi, psi_dot, d (3)]: where the plant keeps each entry
ANGLES, RATES = [0, 2, 4], [1, 3, 5]


def _sample(angles):
    s = np.zeros(len(SENSOR_FIELDS))
    s[S_ANGLES:S_ANGLES + 3] = angles
    return s


def _f_eq1(z, u, omega_d, p=TABLE2, Ts=1e-3):
    """Euler step of eq. (1) with the fault integrator, written out independently of the kernel."""
    phi_d, th_d, psi_d = z[1], z[3], z[5]
    tau = u + z[6:]
    acc = np.array([
        (p.I_y - p.I_z) / p.I_x * th_d * psi_d - p.J_R / p.I_x * th_d * omega_d + p.l / p.I_x * tau[0],
        (p.I_z - p.I_x) / p.I_y * phi_d * psi_d + p.J_R / p.I_y * phi_d * omega_d + p.l / p.I_y * tau[1],
        (p.I_x - p.I_y) / p.I_z * phi_d * th_d + p.l / p.I_z * tau[2]])
    xdot = np.array([phi_d, acc[0], th_d, acc[1], psi_d, acc[2]])
    return np.concatenate([z[:6] + Ts * xdot, z[6:]])


# --- the filter model against the plant's truth model and method.md section 8 ---------------
# The references below use none of the kernel's code: f from `sitl.plant.dynamics` (the plant's
# truth model), F and G_p from finite differences of it, and the closed forms of method.md
# section 8 written out from the parameters.

def _f_plant(z, u, omega_d, p=TABLE2, Ts=TS):
    """The EKF prediction f(z, u) from the plant: one forward-Euler step of `sitl.plant.dynamics`
    on the attitude, the torques u + d acting, the fault held (d_{k+1} = d_k)."""
    x = np.zeros(12)
    x[6:9], x[9:12] = z[ANGLES], z[RATES]
    xdot = np.zeros(12)
    plant_dynamics(x, np.array([p.hover_thrust, *(u + z[6:])]), float(omega_d), p.as_array(), xdot)
    out = np.array(z, dtype=float)
    out[ANGLES] += Ts * xdot[6:9]
    out[RATES] += Ts * xdot[9:12]
    return out


def _fd(fun, x0, h):
    """Central-difference Jacobian of fun at x0 (columns d fun / d x0[j])."""
    x0 = np.atleast_1d(np.asarray(x0, dtype=float))
    cols = []
    for j in range(len(x0)):
        dx = np.zeros_like(x0)
        dx[j] = h
        cols.append((fun(x0 + dx) - fun(x0 - dx)) / (2 * h))
    return np.column_stack(cols)


def _F_section8(z, omega_d, p=TABLE2, Ts=TS):
    """F = [[I6 + Ts J_x, Ts B_c], [0, I3]], entries of J_x as listed in method.md section 8."""
    I1, I2, I3 = (p.I_y - p.I_z) / p.I_x, (p.I_z - p.I_x) / p.I_y, (p.I_x - p.I_y) / p.I_z
    phi_dot, theta_dot, psi_dot = z[RATES]
    J = np.zeros((6, 6))
    J[0, 1] = J[2, 3] = J[4, 5] = 1.0
    J[1, 3] = I1 * psi_dot - p.J_R / p.I_x * omega_d
    J[1, 5] = I1 * theta_dot
    J[3, 1] = I2 * psi_dot + p.J_R / p.I_y * omega_d
    J[3, 5] = I2 * phi_dot
    J[5, 1] = I3 * theta_dot
    J[5, 3] = I3 * phi_dot
    B_c = np.zeros((6, 3))
    B_c[1, 0], B_c[3, 1], B_c[5, 2] = p.l / p.I_x, p.l / p.I_y, p.l / p.I_z
    F = np.eye(9)
    F[:6, :6] += Ts * J
    F[:6, 6:] = Ts * B_c
    return F


def _Gp_section2(z, p=TABLE2, Ts=TS):
    """G_p(x) = Ts [0, -(J_R/I_x) theta_dot, 0, (J_R/I_y) phi_dot, 0, 0]^T (method.md section 2)."""
    return Ts * np.array([0.0, -p.J_R / p.I_x * z[3], 0.0, p.J_R / p.I_y * z[1], 0.0, 0.0])


def _Q_section8(z, q_x, q_d, sigma_omega, p=TABLE2, Ts=TS):
    """Q(z) = blockdiag(q_x I6 + sigma_omega^2 G_p G_p^T, q_d I3) (method.md section 8)."""
    G = _Gp_section2(z, p, Ts)
    Q = np.diag([q_x] * 6 + [q_d] * 3)
    Q[:6, :6] += sigma_omega ** 2 * np.outer(G, G)
    return Q


def _omega_d_eq4(thrust, tau, p=TABLE2):
    """omega_d of eq. (4) as method.md section 1 writes it (negative squares clipped to 0)."""
    F4b, t2b, p4d = thrust / (4 * p.b), tau / (2 * p.b), tau[2] / (4 * p.d)
    sq = np.array([F4b + t2b[1] + p4d, F4b + t2b[0] - p4d, F4b - t2b[1] + p4d, F4b - t2b[0] - p4d])
    om = np.sqrt(np.maximum(sq, 0.0))
    return om[0] + om[2] - om[1] - om[3]


def _random_points(seed, n):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        z = rng.standard_normal(9) * np.array([0.3, 5, 0.3, 5, 1, 8, 2, 2, 2])
        yield z, rng.standard_normal(3), rng.uniform(-3000, 3000)


def _ekf_for(params):
    return EkfLqr(model=AttitudeModel.from_params(TS, params), params=params)


@AIRFRAMES
def test_prediction_is_the_plants_euler_step(params):
    # f of the kernel = one Euler step of the plant's truth model on the attitude, fault held;
    # and = the closed form of eq. (1) written out in this file (`_f_eq1`, Table 2)
    loop = _ekf_for(params)
    out = np.zeros(9)
    for z, u, omega_d in _random_points(0, 20):
        _predict_state(z, u, omega_d, loop._cst[0], out)
        assert np.allclose(out, _f_plant(z, u, omega_d, params), rtol=1e-13, atol=1e-13)
        if params is TABLE2:
            assert np.allclose(out, _f_eq1(z, u, omega_d), rtol=1e-14, atol=1e-14)


@AIRFRAMES
def test_jacobian_is_the_plants_derivative_and_section8s_closed_form(params):
    loop = _ekf_for(params)
    F = np.zeros((9, 9))
    for z, u, omega_d in _random_points(1, 10):
        _jacobian(z, omega_d, loop._cst[0], F.reshape(81))
        F_ref = _F_section8(z, omega_d, params)
        # f is at most quadratic in z, so central differences of the plant's f are exact up to
        # rounding (~ eps |f| / h)
        F_fd = _fd(lambda zz: _f_plant(zz, u, omega_d, params), z, 1e-6)
        assert np.max(np.abs(F_fd - F_ref)) < 1e-8
        assert np.allclose(F, F_ref, rtol=1e-13, atol=1e-16)
        # the couplings are really present (a non-trivial check); I3 terms only off Table 2
        assert abs(F[1, 3]) > 1e-4 and abs(F[3, 1]) > 1e-4 and abs(F[1, 5]) > 1e-4
        if params is ASYMMETRIC:
            assert F[5, 1] != 0.0 and F[5, 3] != 0.0


def _dense_covariance_predict(F, P, Q):
    """F P F^T + Q summed over every m in ascending order (the kernel's order before it skipped
    the Jacobian's structural zeros)."""
    W = np.zeros((9, 9))
    out = np.zeros((9, 9))
    for i in range(9):
        for j in range(9):
            acc = 0.0
            for m in range(9):
                acc += F[i, m] * P[m, j]
            W[i, j] = acc
    for i in range(9):
        for j in range(9):
            acc = Q[i, j]
            for m in range(9):
                acc += W[i, m] * F[j, m]
            out[i, j] = acc
    return out


@AIRFRAMES
def test_covariance_prediction_is_the_dense_product_to_the_bit(params):
    loop = _ekf_for(params)
    rng = np.random.default_rng(7)
    b = np.zeros(1, EKF_LQR_BUFFER)[0]  # the kernel's buffer record: F, Q and P_in, P_out its fields
    F, Q = b["F"].reshape(9, 9), b["Q"].reshape(9, 9)
    P_in, P_out = b["PP"].reshape(9, 9), b["P"].reshape(9, 9)
    for z, u, omega_d in _random_points(5, 10):
        _jacobian(z, omega_d, loop._cst[0], F.reshape(81))
        _process_noise(z, loop._cst[0], Q.reshape(81))
        A = rng.standard_normal((9, 9))
        P = A @ A.T
        P[0, 6] = P[6, 0] = 0.0  # exact zeros in P as well
        P_in[:] = P
        _covariance_predict(b, b["PP"], b["P"])
        assert np.array_equal(P_out, _dense_covariance_predict(F, P, Q))
        _covariance_predict(b, b["P"], b["P"])  # in place (a missed sample's prediction)
        assert np.array_equal(P_out, _dense_covariance_predict(F, _dense_covariance_predict(F, P, Q), Q))
        covered = np.zeros((9, 9), dtype=bool)
        for i in range(9):
            covered[i, _F_COLUMNS[i, :_F_COUNT[i]]] = True
        assert np.all(F[~covered] == 0.0)  # every entry the Jacobian sets is summed over


@AIRFRAMES
def test_process_noise_is_section8s_with_Gp_the_plants_omega_d_derivative(params):
    loop = _ekf_for(params)
    Q = np.zeros((9, 9))
    for z, u, omega_d in _random_points(3, 10):
        # G_p is how omega_d enters the step: d f / d omega_d of the plant (f is linear in it)
        G_fd = _fd(lambda w: _f_plant(z, u, w[0], params), [omega_d], 1e-2)[:, 0]
        assert np.allclose(G_fd[:6], _Gp_section2(z, params), rtol=1e-6, atol=1e-15)
        assert np.max(np.abs(G_fd[6:])) == 0.0
        _process_noise(z, loop._cst[0], Q.reshape(81))
        Q_ref = _Q_section8(z, loop.q_x, loop.q_d, loop.sigma_omega, params)
        assert np.allclose(Q, Q_ref, rtol=1e-13, atol=0)
        assert np.array_equal(Q, Q.T)
        assert Q[1, 3] != 0.0  # the G_p G_p^T term is exercised


def test_step_uses_jacobian_and_noise_at_the_filtered_estimate():
    # after a step the filter's F and Q are those at z^_{k|k} with the omega_d of eq. (4)
    # from the commands, and the prediction is f(z^_{k|k}, u_k); references as above, free of
    # the kernel's code
    loop = EkfLqr()
    rng = np.random.default_rng(2)
    u = np.zeros(3)
    for _ in range(50):
        loop.step(_sample(0.05 * rng.standard_normal(3)), 0.1 * rng.standard_normal(3), HOVER, u)
    thrust = 5.3
    loop.step(_sample([0.04, -0.02, 0.03]), np.array([0.2, -0.1, 0.05]), thrust, u)
    zp = loop.estimate
    _, omega_d = mix(np.array([thrust, *u]), TABLE2.b, TABLE2.d)
    assert loop.omega_d == pytest.approx(omega_d, rel=1e-12)
    assert loop.omega_d == pytest.approx(_omega_d_eq4(thrust, u), rel=1e-9)
    assert abs(omega_d) > 1.0
    assert np.allclose(loop.ekf.F, _F_section8(zp, loop.omega_d), rtol=1e-13, atol=1e-16)
    Q = _Q_section8(zp, loop.q_x, loop.q_d, loop.sigma_omega)
    assert np.allclose(loop.ekf.Q, Q, rtol=1e-13, atol=0)
    assert np.allclose(loop.prediction, _f_eq1(zp, u, omega_d), rtol=1e-13, atol=1e-15)
    assert np.allclose(loop.prediction, _f_plant(zp, u, loop.omega_d), rtol=1e-13, atol=1e-15)
    # control law (7) from the filtered estimate: u = M a_d - K x^ - d^
    assert np.allclose(u, loop.M @ np.array([0.2, -0.1, 0.05]) - loop.K @ zp[:6] - zp[6:],
                       rtol=1e-12, atol=1e-15)


def test_numba_kernel_matches_filterpy_update_and_predict():
    # the in-place kernel does what filterpy's ExtendedKalmanFilter.update() and predict()
    # (with the nonlinear f) do, on a noisy, nonlinear run with set-points and thrust changes
    fast, ref = EkfLqr(), EkfLqr(backend="filterpy")
    rng = np.random.default_rng(4)
    u_fast, u_ref = np.zeros(3), np.zeros(3)
    for k in range(400):
        s = _sample(0.05 * np.sin(0.02 * k + np.arange(3)) + 0.006 * rng.standard_normal(3))
        sp = 0.1 * rng.standard_normal(3)
        thrust = HOVER * (1 + 0.2 * rng.standard_normal())
        fast.step(s, sp, thrust, u_fast)
        ref.step(s, sp, thrust, u_ref)
        assert np.allclose(u_fast, u_ref, rtol=1e-10, atol=1e-12)
    assert np.allclose(fast.prediction, ref.prediction, rtol=1e-10, atol=1e-13)
    assert np.allclose(fast.ekf.P, ref.ekf.P, rtol=1e-9, atol=1e-18)
    assert np.allclose(fast.ekf.P_post, ref.ekf.P_post, rtol=1e-9, atol=1e-18)
    assert np.allclose(fast.ekf.K, ref.ekf.K, rtol=1e-9, atol=1e-15)
    assert np.max(np.abs(u_fast)) > 0.01  # the run exercised the loop


def _linear_hover_run(loop, d_true, angle_sp, n, k_fault=0, noise_std=0.0, seed=0):
    """Plant x+ = A~ x + B (u + d), y = C x (+ noise), driven by loop; returns logs."""
    A, B = MODEL.A_nom, MODEL.B
    rng = np.random.default_rng(seed)
    x = np.zeros(6)
    u = np.zeros(3)
    X, D = np.zeros((n, 6)), np.zeros((n, 3))
    for k in range(n):
        y = x[[0, 2, 4]] + noise_std * rng.standard_normal(3)
        loop.step(_sample(y), angle_sp, HOVER, u)
        d = d_true if k >= k_fault else np.zeros(3)
        x = A @ x + B @ (u + d)
        X[k], D[k] = x, loop.estimate[6:]
    return X, D


@pytest.mark.parametrize("prefilter, omega_d_source",
                         [(False, "command"), (True, "command"), (False, "zero"), (True, "zero")])
def test_noise_free_linear_hover_fault_estimate_and_angles_converge(prefilter, omega_d_source):
    loop = EkfLqr(prefilter=prefilter, omega_d_source=omega_d_source)
    d_true = np.array([0.3, -0.5, 0.2])
    angle_sp = np.array([0.05, -0.03, 0.02])
    k_fault = 500
    X, D = _linear_hover_run(loop, d_true, angle_sp, 4000, k_fault=k_fault)
    # steady state: rates 0 and K_angle angle = M a_d (so angle = a_d with the pre-filter)
    K_angle = loop.K[:, [0, 2, 4]]
    angle_ss = np.linalg.solve(K_angle, loop.M @ angle_sp)
    if prefilter:
        assert np.allclose(angle_ss, angle_sp, rtol=1e-12)
    else:
        assert np.allclose(angle_ss, angle_sp / np.diag(K_angle), rtol=1e-12)
    assert np.allclose(D[-1], d_true, rtol=1e-6, atol=0)
    assert np.allclose(X[-1, [0, 2, 4]], angle_ss, rtol=1e-6, atol=0)
    assert np.max(np.abs(X[-1, [1, 3, 5]])) < 1e-8
    # the fault really had to be estimated (20 ms after the step d^ is still far off)
    assert np.max(np.abs(D[k_fault + 20] - d_true) / np.abs(d_true)) > 0.5
    if omega_d_source == "zero":
        # the filter's model is then exactly this plant: "within a few tenths of a second",
        # the 5 % band holds from 0.25 s after the fault step on (0.18 s expected). With
        # "command" the EKF models a gyroscopic coupling the linear plant lacks, which slows
        # the transient here but not the limit.
        err = np.abs(D[k_fault + 250:] - d_true) / np.abs(d_true)
        assert np.max(err) < 0.05


@pytest.mark.parametrize("omega_d_source", ["command", "acting"])
def test_noisy_nonlinear_hover_fault_estimate_converges_within_tenths(omega_d_source):
    # Euler integration of eq. (1) with angle noise of the paper's variance and the paper's
    # fault (-6 N, -10 N m pitch, -13 N m yaw) at 0.5 s; omega_d of eq. (4) from the commands,
    # or from the acting wrench (faults included), with the filter told the same source. (With
    # the sources mismatched, the compensated fault makes the two omega_d differ by thousands
    # of rad/s: d^ goes wrong and the rates reach hundreds of rad/s within a second.)
    loop = EkfLqr(omega_d_source=omega_d_source)
    thrust_fault = -6.0
    rng = np.random.default_rng(5)
    sigma = math.sqrt(DEFAULT_NOISE_VARIANCE)
    fault = np.array([0.0, -10.0, -13.0])
    n, k_fault = 1500, 500
    z = np.zeros(9)  # plant attitude state, with the fault in z[6:] as the kernel-free model
    u = np.zeros(3)
    D = np.zeros((n, 3))
    rates = np.zeros((n, 3))
    for k in range(n):
        loop.step(_sample(z[[0, 2, 4]] + sigma * rng.standard_normal(3)), np.zeros(3), HOVER, u)
        z[6:] = fault if k >= k_fault else 0.0
        if omega_d_source == "command":
            wrench = np.array([HOVER, *u])
        else:
            wrench = np.array([HOVER + (thrust_fault if k >= k_fault else 0.0), *(u + z[6:])])
        _, omega_d = mix(wrench, TABLE2.b, TABLE2.d)
        z = _f_eq1(z, u, omega_d)
        D[k], rates[k] = loop.estimate[6:], z[[1, 3, 5]]
    # before the fault: d^ is zero up to its noise, a few hundredths of a N m
    assert np.max(np.std(D[200:k_fault], axis=0)) < 0.05
    assert np.max(np.abs(np.mean(D[200:k_fault], axis=0))) < 0.03
    # from 0.3 s after the fault on, both components within 5 % of the fault
    err = np.abs(D[k_fault + 300:, 1:] - fault[1:]) / np.abs(fault[1:])
    assert np.max(err) < 0.05
    assert np.max(np.abs(D[k_fault + 300:, 0])) < 0.2
    # the rates stay inside the polytope of section 2 (12 pi rad/s)
    assert np.max(np.abs(rates)) < 12 * math.pi


def test_steady_state_filter_solves_dare_and_is_a_fixed_point():
    loop = EkfLqr()
    P, L = loop.P_ss, loop.L_ss
    A, C = MODEL.A_e, MODEL.C_e
    # filter DARE = control DARE of the dual pair (A^T, C^T)
    assert riccati_residual(A.T, C.T, loop.Q_hover, loop.R, P) < 1e-8
    assert np.allclose(L, P @ C.T @ np.linalg.inv(C @ P @ C.T + loop.R), rtol=1e-10, atol=1e-14)
    # the error dynamics of the prior, A (I - L C), are stable
    assert np.max(np.abs(np.linalg.eigvals(A @ (np.eye(9) - L @ C)))) < 1.0
    # the EKF starts at P_ss and stays there on a quiet hover (F = A~_e, Q = Q_hover there)
    u = np.zeros(3)
    for _ in range(5):
        loop.step(_sample(np.zeros(3)), np.zeros(3), HOVER, u)
    assert np.allclose(loop.ekf.P, P, rtol=1e-9, atol=1e-9 * np.abs(P).max())
    assert np.allclose(loop.ekf.K, L, rtol=1e-8, atol=1e-10)
    P2, L2 = steady_state_kalman(MODEL, loop.Q_hover, loop.R)
    assert np.array_equal(P2, P) and np.array_equal(L2, L)


def _run_linear_loop(lin, ys, sps):
    s = np.zeros(lin.Phi.shape[0])
    U = np.zeros((len(ys), 3))
    for k, (y, r) in enumerate(zip(ys, sps)):
        U[k] = -lin.H_u @ s + lin.D_y @ y + lin.D_r @ r
        s = lin.Phi @ s + lin.Gam_y @ y + lin.Gam_r @ r
    return U, s


@pytest.mark.parametrize("prefilter", [False, True])
def test_linearization_matches_nonlinear_step_for_small_signals(prefilter):
    rng = np.random.default_rng(6)
    n = 600
    y_shape = np.cumsum(rng.standard_normal((n, 3)), axis=0) / 10
    sp_shape = rng.standard_normal((n, 3))
    errors = []
    for amp in (1e-5, 2e-5):
        ys, sps = amp * y_shape, amp * sp_shape
        loop = EkfLqr(prefilter=prefilter)
        U = np.zeros((n, 3))
        for k in range(n):
            loop.step(_sample(ys[k]), sps[k], HOVER, U[k])
        U_lin, s_lin = _run_linear_loop(loop.linearization(), ys, sps)
        scale = np.max(np.abs(U_lin))
        assert scale > 10 * amp  # the signals are not trivially small in u
        err = np.max(np.abs(U - U_lin)) / scale
        assert err < 1e-3
        assert np.allclose(loop.prediction, s_lin, rtol=0, atol=1e-3 * np.max(np.abs(s_lin)))
        errors.append(err)
    # the mismatch is of second order: doubling the signals doubles the relative error. (Its
    # coefficient is large, about 10 per rad of angle, because omega_d of eq. (4) responds to
    # tau_psi by about 7000 rad/s per N m and moves the covariance through F.)
    assert 1.8 < errors[1] / errors[0] < 2.2


def test_linearization_closed_loop_separates_at_hover():
    # Plant x+ = A~ x + B u, y = C x with the linear loop: the 15 closed-loop eigenvalues are
    # those of A~ - B K (6) and of the prior's error dynamics A~_e (I - L C_e) (9). A predictor-
    # form linearisation (D_y = 0) or a wrong order would not give this spectrum.
    loop = EkfLqr()
    lin = loop.linearization()
    A, B, C = MODEL.A_nom, MODEL.B, MODEL.C
    # u = -H_u s + D_y C x  ->  x+ = (A + B D_y C) x - B H_u s,  s+ = Gam_y C x + (Phi) s
    top = np.hstack([A + B @ lin.D_y @ C, -B @ lin.H_u])
    bottom = np.hstack([lin.Gam_y @ C, lin.Phi])
    cl = np.sort_complex(np.linalg.eigvals(np.vstack([top, bottom])))
    expected = np.sort_complex(np.concatenate([
        np.linalg.eigvals(A - B @ loop.K),
        np.linalg.eigvals(MODEL.A_e @ (np.eye(9) - loop.L_ss @ MODEL.C_e))]))
    assert np.allclose(cl, expected, atol=1e-6)
    assert np.max(np.abs(cl)) < 1.0
    assert np.array_equal(lin.D_r, loop.M) and np.any(lin.D_y != 0)


def test_determinism_and_reset():
    rng = np.random.default_rng(7)
    ys = 0.02 * rng.standard_normal((300, 3))
    sps = 0.05 * rng.standard_normal((300, 3))

    def run(loop):
        U = np.zeros((300, 3))
        for k in range(300):
            loop.step(_sample(ys[k]), sps[k], HOVER * (1 + 0.1 * math.sin(k)), U[k])
        return U, loop.estimate, loop.ekf.P.copy()

    a, b = EkfLqr(), EkfLqr()
    Ua, za, Pa = run(a)
    Ub, zb, Pb = run(b)
    assert np.array_equal(Ua, Ub) and np.array_equal(za, zb) and np.array_equal(Pa, Pb)
    a.reset()
    assert np.array_equal(a.estimate, np.zeros(9)) and np.array_equal(a.ekf.P, a.P_ss)
    Uc, zc, Pc = run(a)
    assert np.array_equal(Ua, Uc) and np.array_equal(za, zc) and np.array_equal(Pa, Pc)
    assert np.max(np.abs(Ua)) > 0.01


def test_options_and_interface():
    loop = EkfLqr()
    assert loop.name == "ekf_lqr"
    assert loop.K.shape == (3, 6) and 9.6 < loop.K[0, 0] < 10.0
    est = loop.estimate
    est[0] = 1.0  # a copy
    assert loop.estimate[0] == 0.0
    with pytest.raises(ValueError):
        EkfLqr(omega_d_source="rotor")
    with pytest.raises(ValueError):
        EkfLqr(backend="c")
    # omega_d sources: zero gives 0, command uses eq. (4) on u, acting on u + d^
    u = np.zeros(3)
    for src in ("zero", "command", "acting"):
        lp = EkfLqr(omega_d_source=src)
        for _ in range(30):
            lp.step(_sample([0.01, -0.02, 0.03]), np.zeros(3), HOVER, u)
        tau = u + (lp.estimate[6:] if src == "acting" else 0.0)
        expected = 0.0 if src == "zero" else mix(np.array([HOVER, *tau]), TABLE2.b, TABLE2.d)[1]
        assert lp.omega_d == pytest.approx(expected, rel=1e-12, abs=1e-12)
    # the filter assumes the scenario's noise variance
    assert np.array_equal(EkfLqr(noise_variance=4e-6).R, 4e-6 * np.eye(3))
