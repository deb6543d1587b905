"""The EKF-LQR with the delay in its model (autopilot/control/ekf_predictor.py, QP_TUNING 2;
docs/delay_design.md sec. 6): the kernel is its linear form in small signals, that form is the one
the cascade checks, and QP_TUNING 2's gains are stable over the delays 0..30 ms."""
from __future__ import annotations

import numpy as np
import pytest

from autopilot.control.attitude_model import AttitudeModel
from autopilot.control.cascade import check_cascade, delay_margin
from autopilot.control.ekf_predictor import (
    TUNING2_CONSTANT_FILE,
    TUNING2_H,
    TUNING2_MODEL_DELAY,
    EkfLqrPredictor,
    tuning2_ekf_lqr,
    verify_tuning2_constant,
)
from autopilot.control.outer_loop import PAPER_GAINS, OuterGains
from autopilot.vehicle.controller_assembly import default_inner_loop_factory
from quadwire.signals import S_ANGLES, S_T, SENSOR_FIELDS

MODEL = AttitudeModel.from_params()
GAINS = PAPER_GAINS["ekf_lqr_surveillance"]   # TUNING_1's outer gains (MPC_Z_P = MPC_XY_P)
GAINS_Z5 = OuterGains(GAINS.k_p1, GAINS.k_p2, GAINS.k_i2, 5.0)
"""The outer gains of issue 22's vehicle tuning (MPC_Z_P 5, gcs_tools.fault_delay.TUNING_2)."""


def test_the_kernel_is_its_linearization_in_small_signals():
    """From an attitude offset of 1e-4 rad on the linear plant, the compiled step's torques are
    those of `linearization()` (steady-state gain at hover; omega_d 0) to 1e-5 of the first answer (the
    rest is second order: the I_3 coupling, the covariance moving with the state):
    the update, law (D9) on z^_{k|k} and the line, the prediction with u_{k-D_m}."""
    inner = tuning2_ekf_lqr(prefilter=True, omega_d_source="zero")
    lin = inner.linearization()
    x = np.zeros(6)
    x[0], x[3] = 1e-4, -4e-4
    s = np.zeros(lin.Phi.shape[0])
    sample, u = np.zeros(len(SENSOR_FIELDS)), np.zeros(3)
    scale = None
    for k in range(400):
        y = MODEL.C @ x
        sample[S_T] = k * MODEL.Ts
        sample[S_ANGLES:S_ANGLES + 3] = y
        inner.step(sample, np.zeros(3), 5.0, u)
        u_ref = -lin.H_u @ s + lin.D_y @ y
        scale = scale or np.abs(u_ref).max()       # the first answer's size [N m]
        assert np.abs(u - u_ref).max() < 1e-5 * scale, k
        s = lin.Phi @ s + lin.Gam_y @ y
        x = MODEL.A_nom @ x + MODEL.B @ u_ref
    assert np.abs(x).max() < 1e-4                    # it regulated


def test_missed_samples_enter_the_line_as_the_held_command():
    inner = tuning2_ekf_lqr(prefilter=False)
    sample, u = np.zeros(len(SENSOR_FIELDS)), np.zeros(3)
    for k in range(40):
        sample[S_T] = k * MODEL.Ts
        sample[S_ANGLES:S_ANGLES + 3] = (0.02, -0.01, 0.0)
        inner.step(sample, np.zeros(3), 5.0, u)
    held = u.copy()
    sample[S_T] = 45 * MODEL.Ts                       # samples 40..44 missed
    inner.step(sample, np.zeros(3), 5.0, u)
    line = inner._line
    assert np.allclose(line[3:18], np.tile(held, 5)) and np.allclose(line[:3], u)


def test_tuning_2_flies_it_and_its_cascade_holds_30_ms():
    """QP_TUNING 2's EKF-LQR is the delay-line loop; the linearised cascade with the vehicle's
    outer gains (and with MPC_Z_P 5) is stable at every command delay 0..30 ms and its margin is
    over 30 ms (the rotor-limited flights: tests/gcs_tools/test_fault_tuning2.py)."""
    inner = default_inner_loop_factory("ekf_lqr", True, 2)
    assert isinstance(inner, EkfLqrPredictor) and inner.model_delay == TUNING2_MODEL_DELAY
    assert type(default_inner_loop_factory("ekf_lqr", True, 1)) is not EkfLqrPredictor
    lin = inner.linearization()
    for gains in (GAINS, GAINS_Z5):
        for d in range(0, 31, 6):
            assert check_cascade(lin, inner.K, gains, delay_steps=d).stable, (gains, d)
        # searched up to 31 ms, not 200: stable at 31 or the bisection's first unstable delay is
        # below it; the 32-64 steps past 30 ms were most of the time (the full search: test_tuning3)
        assert delay_margin(lin, inner.K, gains, max_delay=0.031) >= 0.030


def test_model_delay_0_is_refused():
    with pytest.raises(ValueError, match="model_delay"):
        EkfLqrPredictor(0)
    with pytest.raises(ValueError, match="numba"):
        EkfLqrPredictor(3, backend="filterpy")


def test_the_delay_line_loop_matrix_is_the_cascades_inner_loop():
    """`delayed_loop_matrix` at delay 0 and hover has the eigenvalues of the plant closed by
    `linearization()` (the form the cascade checks); with the plant tau steps late the command
    in line slot tau reaches the rates."""
    inner = tuning2_ekf_lqr(prefilter=True)
    lin = inner.linearization()
    n_s = lin.Phi.shape[0]
    A = np.zeros((6 + n_s, 6 + n_s))
    A[:6, :6] = MODEL.A_nom + MODEL.B @ lin.D_y @ MODEL.C
    A[:6, 6:] = -MODEL.B @ lin.H_u
    A[6:, :6] = lin.Gam_y @ MODEL.C
    A[6:, 6:] = lin.Phi
    M = inner.delayed_loop_matrix((0.0, 0.0, 0.0), 0)
    assert np.allclose(np.sort(np.abs(np.linalg.eigvals(A))), np.sort(np.abs(np.linalg.eigvals(M))), atol=1e-9)
    M = inner.delayed_loop_matrix((0.0, 0.0, 2 * np.pi), 25)
    assert M.shape == (15 + 75,) * 2
    w = np.zeros(M.shape[0])
    w[15 + 3 * 24 + 1] = 1.0                       # u_{k-25} of pitch
    assert (M @ w)[3] == pytest.approx(MODEL.B[3, 1])


def test_its_margin_is_certified_per_constant_delay():
    """The stored per-delay certificate (docs/delay_design.md eq. (C1)) re-checked on the loop the
    code builds: constant delays 0..32 over the 2 pi rate box (QP_TUNING 2's 30 ms margin
    inside), 33..36 over smaller boxes (the loop is unstable at the 2 pi vertex from 33 on)."""
    rep = verify_tuning2_constant()
    print(rep)
    assert rep.covers(TUNING2_H) and rep.range == (0, 32) and not rep.failed and rep.margin > 1e-7
    assert rep.rate_bound == 2 * np.pi and 0.99 < rep.lam_rp < 1.0
    assert [t for t, _ in rep.reduced] == [33, 34, 35, 36]
    inner = tuning2_ekf_lqr(prefilter=True)
    blocks = inner.line_blocks()
    assert np.abs(np.linalg.eigvals(blocks(33, 2 * np.pi)[0])).max() > 1.0


def test_a_tampered_ekf_certificate_is_refused(tmp_path):
    """Other gains in the file: ValueError; one P_tau bent by a congruence (I + 1e-5 N(0, 1)) or
    missing: that delay fails and the certified range ends before it."""
    with np.load(TUNING2_CONSTANT_FILE) as f:
        arrays = {k: f[k] for k in f.files}
    bad = dict(arrays, L_ss=1.01 * arrays["L_ss"])
    np.savez(tmp_path / "gains.npz", **bad)
    with pytest.raises(ValueError, match="other gains"):
        verify_tuning2_constant(tmp_path / "gains.npz")
    P = arrays["cd_P_rp_20"]
    T = np.eye(P.shape[0]) + 1e-5 * np.random.default_rng(1).standard_normal(P.shape)
    np.savez(tmp_path / "bent.npz", **dict(arrays, cd_P_rp_20=T @ P @ T.T))
    rep = verify_tuning2_constant(tmp_path / "bent.npz")
    assert rep.failed == (20,) and rep.range == (0, 19) and not rep.covers(TUNING2_H)
    np.savez(tmp_path / "missing.npz", **{k: v for k, v in arrays.items() if k != "cd_P_yaw_5"})
    rep = verify_tuning2_constant(tmp_path / "missing.npz")
    assert rep.failed == (5,) and rep.range == (0, 4)


def test_a_seeded_loop_takes_the_running_estimate_over():
    """The switch of issue 22's failed gyro (`ControllerAssembly.fly_measured_angles`): QP_TUNING
    3's delay-line EKF-LQR runs 300 steps on a tilted noisy hover, then QP_TUNING 1's EKF-LQR is
    seeded from it (`EkfLqr.seed_from`): the prior and posterior (angles, rates, faults), the last
    sample's time and the acting torques to the bit, the covariance its own steady state. Its next
    torque is then its law (7) on its steady-state update of that prior (numpy, to 1e-9 N m): no
    step beyond what its gains ask; unseeded (reset), the same step asks another torque. Back,
    QP_TUNING 3's loop takes the estimate and fills its line with the torques that acted last."""
    from autopilot.control.ekf_predictor import tuning3_ekf_lqr
    from quadwire.airframe import PAPER_ANGLE_NOISE_VAR, TABLE2
    rng = np.random.default_rng(0)
    t3 = tuning3_ekf_lqr(prefilter=True, omega_d_source="acting")
    t1 = default_inner_loop_factory("ekf_lqr", True, 1)
    angles, sp = np.array([0.05, -0.03, 0.1]), np.array([0.04, -0.02, 0.1])
    sample, u = np.zeros(len(SENSOR_FIELDS)), np.zeros(3)
    thrust = TABLE2.m * TABLE2.g

    def at(k):
        sample[S_T] = k * 1e-3
        sample[S_ANGLES:S_ANGLES + 3] = angles + np.sqrt(PAPER_ANGLE_NOISE_VAR) * rng.standard_normal(3)
        return sample
    for k in range(300):
        t3.step(at(k), sp, thrust, u)
    t1.seed_from(t3)
    np.testing.assert_array_equal(t1.prediction, t3.prediction)
    np.testing.assert_array_equal(t1.estimate, t3.estimate)
    for kept in ("t_last", "u_act"):
        np.testing.assert_array_equal(t1._buf[kept], t3._buf[kept])
    np.testing.assert_array_equal(t1.ekf.P, t1.P_ss)
    prior = t1.prediction
    at(300)
    z = prior + t1.L_ss @ (sample[S_ANGLES:S_ANGLES + 3] - t1.model.C_e @ prior)
    expected = t1.M @ sp - t1.K @ z[:6] - z[6:]
    t1.step(sample, sp, thrust, u)
    np.testing.assert_allclose(u, expected, rtol=0, atol=1e-9)
    assert abs(z[6:]).max() > 0.5                          # a fault estimate was taken over (0.6-1.3 N m)
    fresh = default_inner_loop_factory("ekf_lqr", True, 1)
    u_fresh = np.zeros(3)
    fresh.step(sample, sp, thrust, u_fresh)
    assert np.abs(u_fresh - u).max() > 0.5, (u_fresh, u)          # seed 0: 0.7-2.3 N m apart
    back = tuning3_ekf_lqr(prefilter=True, omega_d_source="acting")
    back.seed_from(t1)
    np.testing.assert_array_equal(back.prediction, t1.prediction)
    np.testing.assert_array_equal(back._line, np.tile(t1._buf[0]["u_act"], back.model_delay))
    np.testing.assert_array_equal(back.ekf.P, back.P_ss)
