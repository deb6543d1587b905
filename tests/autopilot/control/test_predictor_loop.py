"""The LMI loop with the delay in its model (autopilot/control/predictor_loop.py, QP_TUNING 2;
docs/delay_design.md sec. 5): the kernel is the linear loop (D8)-(D9), its linear form is the one
the cascade checks, and the shipped gains' stability over the delays is re-checked from the file."""
from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import numpy as np
import pytest

from autopilot import parameters as P
from autopilot.control import delay_design as DD
from autopilot.control.attitude_model import AttitudeModel
from autopilot.control.cascade import delay_margin
from autopilot.control.inner_loop import ObserverStateFeedback
from autopilot.control.outer_loop import VEHICLE_GAINS
from autopilot.control.predictor_loop import PredictorStateFeedback
from autopilot.parameters import ParameterRegistry
from autopilot.vehicle.controller_assembly import controller_key, default_inner_loop_factory
from quadwire.signals import S_ANGLES, S_T, SENSOR_FIELDS

MODEL = AttitudeModel.from_params()


@pytest.fixture(scope="module")
def design() -> DD.DelayDesign:
    assert DD.PREDICTOR_DELAY_FILE.exists(), "QP_TUNING 2's design must be committed"
    return DD.predictor_delay_design()


def test_predictor_law_closed_form():
    """D = 0 is law (7), [K, I]; D = 1: K x^_{k+1|k} = K A~ x^ + K B (u_{k-1} + d^)."""
    K, _ = DD.gains_matrices(DD.AxisGains(50, 4, 0.3, 10, 1), DD.AxisGains(8, 1, 0.1, 5, 1))
    Kz, Kl = DD.predictor_law(K, 0, MODEL)
    assert np.array_equal(Kz, np.hstack([K, np.eye(3)])) and Kl.shape == (3, 0)
    Kz, Kl = DD.predictor_law(K, 1, MODEL)
    assert np.allclose(Kz[:, :6], K @ MODEL.A_nom) and np.allclose(Kl, K @ MODEL.B)
    assert np.allclose(Kz[:, 6:], np.eye(3) + K @ MODEL.B)


def test_the_kernel_is_the_linear_loop(design):
    """From an attitude offset, the compiled step on a linear plant without delay gives the
    torques of `delayed_loop_matrix` with the model delay D_m (actual delay 0) to round-off;
    with the plant D_m steps late, those of the delay D_m."""
    K, H = design.gains()
    D = design.model_delay
    for delay in (0, D):
        inner = design.inner_loop(prefilter=False)
        M = DD.delayed_loop_matrix(K, H, np.zeros(3), delay, D, MODEL, model_delay=D)
        w = np.zeros(M.shape[0])
        w[0], w[3] = 0.05, -0.2                   # phi 0.05 rad, theta_dot -0.2 rad/s
        x = w[:6].copy()
        line = [np.zeros(3)] * (delay + 1)
        sample, u = np.zeros(len(SENSOR_FIELDS)), np.zeros(3)
        for k in range(300):
            sample[S_T] = k * MODEL.Ts
            sample[S_ANGLES:S_ANGLES + 3] = MODEL.C @ x
            inner.step(sample, np.zeros(3), 5.0, u)
            line = [u.copy()] + line[:-1]
            u_ref = -np.hstack(DD.predictor_law(K, D, MODEL)) @ np.concatenate([w[6:15], w[15:15 + 3 * D]])
            assert np.allclose(u, u_ref, atol=1e-9 * max(1.0, np.abs(u_ref).max())), (delay, k)
            x = MODEL.A_nom @ x + MODEL.B @ line[delay]
            w = M @ w
            assert np.allclose(x, w[:6], atol=1e-9)


def test_linearization_has_the_loops_eigenvalues(design):
    """The cascade's inner state s = [z^; line]: plant + `linearization` at zero set-points has
    the eigenvalues of `delayed_loop_matrix` at delay 0 with D_m in the model."""
    inner = design.inner_loop(prefilter=True)
    lin = inner.linearization()
    n_s = lin.Phi.shape[0]
    A = np.zeros((6 + n_s, 6 + n_s))
    A[:6, :6] = MODEL.A_nom
    A[:6, 6:] = -MODEL.B @ lin.H_u
    A[6:, :6] = lin.Gam_y @ MODEL.C
    A[6:, 6:] = lin.Phi
    K, H = design.gains()
    ref = DD.delayed_loop_matrix(K, H, np.zeros(3), 0, design.model_delay, MODEL, model_delay=design.model_delay)
    assert np.allclose(np.sort(np.abs(np.linalg.eigvals(A))), np.sort(np.abs(np.linalg.eigvals(ref))), atol=1e-7)


def test_the_shipped_gains_are_stable_over_the_delays_and_vertices(design):
    """From the stored file: the loop (D8)-(D9) with D_m in the model is stable at every constant
    command delay 0..h (h >= 30 ms) and every vertex of the 2 pi rate box, and certified: per
    constant delay 0..30 by P_tau over the whole box (eq. (C1): any rate trajectory in the box,
    the delay constant), both blocks; for delays that change from step to step by the functional
    (D3)-(D6) for the yaw block only (19 states); the roll/pitch functional holds only to h = 10
    (docs/delay_design.md sec. 5) and none is stored for it."""
    assert design.model_delay >= 1 and design.h >= 30 and design.rate_bound >= 2 * np.pi - 1e-12
    rep = DD.verify_delay_certificate(design)
    print(rep)
    assert rep.ok and rep.max_spectral_radius < 1.0
    assert rep.certified == ("yaw",) and rep.time_varying == ("yaw",)
    assert rep.lkf_margin > 0 and 0.99 < design.decay["yaw"] < 1.0
    assert design.lkf["yaw"]["P"].shape == (5 + design.model_delay,) * 2
    c = rep.constant
    assert c.range == (0, design.h) and c.covers(design.h) and not c.failed and not c.reduced
    assert c.margin > 1e-7 and c.rate_bound == design.rate_bound
    assert 0.998 < c.lam_rp < 0.9997 and 0.99 < c.lam_yaw < 0.997
    cert = design.constant
    assert list(cert.delays) == list(range(design.h + 1)) and np.all(cert.rate_bound == design.rate_bound)
    assert [P.shape[0] for P in cert.P_rp] == [5 + max(t, design.model_delay) for t in cert.delays]
    # the decay rate is that of the slowest vertex mode, up to the bisection's resolution
    K, H = design.gains()
    blocks = DD.line_blocks(K, H, design.model_delay, MODEL)
    rho = max(np.abs(np.linalg.eigvals(blocks(design.h, v)[0])).max() for v in (-2 * np.pi, 2 * np.pi))
    assert rho < cert.lam_rp[-1] < rho + 0.5 * (1 - rho)
    # one step beyond: the first unstable constant delay at the rate vertex is close (a tight margin)
    v = (0.0, 0.0, 2 * np.pi)
    beyond = DD.delayed_loop_matrix(K, H, v, design.h + 3, design.h + 3, MODEL, model_delay=design.model_delay)
    assert np.abs(np.linalg.eigvals(beyond)).max() > 1.0


def _with_constant(design, **change):
    return dataclasses.replace(design, constant=dataclasses.replace(design.constant, **change))


def test_a_perturbed_or_missing_per_delay_matrix_is_refused(design):
    """The check can fail: one P_tau bent by a congruence
    T P T^T with T = I + 1e-5 N(0, 1) (still > 0; P's condition number is 1e7), one missing from
    the file, one decay rate quoted faster than holds, the fault gain changed: each is reported
    (not ok, the delay named) and the certified range ends before it."""
    cert = design.constant
    rng = np.random.default_rng(0)
    P = cert.P_rp[17]
    T = np.eye(P.shape[0]) + 1e-5 * rng.standard_normal(P.shape)
    bent = T @ P @ T.T
    assert np.linalg.eigvalsh(bent)[0] > 0
    lam = cert.lam_rp.copy()
    lam[25] -= 0.5 * (1.0 - lam[25])
    cases = {17: _with_constant(design, P_rp=cert.P_rp[:17] + [bent] + cert.P_rp[18:]),
             25: _with_constant(design, lam_rp=lam)}
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "d.npz"
        design.save(f)
        with np.load(f) as z:
            arrays = {k: z[k] for k in z.files if k != "cd_P_yaw_9"}
        np.savez(f, **arrays)
        cases[9] = DD.DelayDesign.load(f)
    # The whole checker, with the functional's and the spectral radius' checks on one rate vertex
    # (half its time for each case: those checks do not see these changes, the per-delay check
    # has its own rate vertices; the full stored design: test_the_shipped_gains_are_stable_...).
    one = dict(vertices=design.vertices[:1])
    for tau, bad in cases.items():
        rep = DD.verify_delay_certificate(dataclasses.replace(bad, **one))
        assert not rep.ok and rep.constant.failed == (tau,) and rep.constant.range == (0, tau - 1), (tau, rep)
    g = design.rp
    hot = DD.AxisGains(g.k_angle, g.k_rate, g.h_angle, g.h_rate, 1.5 * g.h_fault)
    rep = DD.verify_delay_certificate(dataclasses.replace(design, rp=hot, lkf={}, decay={}, **one))
    assert not rep.ok and rep.constant.failed


def test_tuning_2_builds_the_delay_line_loop_and_leaves_0_and_1():
    lmi2 = default_inner_loop_factory("lmi", True, 2)
    assert isinstance(lmi2, PredictorStateFeedback) and lmi2.model_delay == DD.predictor_delay_design().model_delay
    for tuning in (0, 1):
        assert type(default_inner_loop_factory("lmi", True, tuning)) is ObserverStateFeedback
    ekf1, ekf2 = (default_inner_loop_factory("ekf_lqr", True, t) for t in (1, 2))
    assert not np.array_equal(ekf1.K, ekf2.K)      # QP_TUNING 2's EKF-LQR has its delay line (sec. 6)
    assert controller_key(ParameterRegistry(overrides={P.QP_TUNING: 2}))[2] == VEHICLE_GAINS["lmi"]
    margin = delay_margin(lmi2.linearization(), lmi2.K, VEHICLE_GAINS["lmi"])
    assert margin >= 0.030          # the linearised cascade with the vehicle's outer gains


def test_missed_samples_enter_the_line_as_the_held_command(design):
    """A stall: the plant held the last command for the 5 samples the loop did not answer; the
    loop predicts through them with that command entering the line (module text), so after the
    next answer the line reads [u_new; u_held x 5; older ...] and the estimate moved by the
    observer's prediction A~_e z^ + B~_e u_{k-D_m} five times."""
    inner = design.inner_loop(prefilter=False)
    z, line, obs, _, _ = inner.kernel_arrays()
    sample, u = np.zeros(len(SENSOR_FIELDS)), np.zeros(3)
    for k in range(40):
        sample[S_T] = k * MODEL.Ts
        sample[S_ANGLES:S_ANGLES + 3] = (0.02, -0.01, 0.0)
        inner.step(sample, np.zeros(3), 5.0, u)
    held, before, zb = u.copy(), line.copy(), z.copy()
    ref_line, ref_z = before.copy(), zb.copy()
    for _ in range(5):
        ref_z = obs[:, :9] @ ref_z + obs[:, 9:12] @ ref_line[-3:]
        ref_line = np.concatenate([held, ref_line[:-3]])
    sample[S_T] = 45 * MODEL.Ts                    # samples 40..44 missed
    inner.step(sample, np.zeros(3), 5.0, u)
    assert np.allclose(line[3:18], np.tile(held, 5)) and np.allclose(line[:3], u)
    assert np.allclose(line[18:], ref_line[15:-3])
    Kz, Kl = DD.predictor_law(design.gains()[0], design.model_delay, MODEL)
    assert np.allclose(u, -Kz @ ref_z - Kl @ ref_line)
