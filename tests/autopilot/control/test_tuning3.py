"""QP_TUNING 3 (docs/fault_tilt.md): QP_TUNING 2's delay-line loops with faster fault estimates for
the vehicle's filtered angles (QP_ATT_SRC 1). What the parameters build, the linear figures and
the shipped per-constant-delay certificates (doc eq. (C1) of docs/delay_design.md), re-checked
in numpy from the stored matrices:

- LMI: delays 0..30 ms over |psi_dot| <= 1.25 pi rad/s, roll/pitch lam <= 0.999804; the linear
  pitch peak after -10 N m 32.8 deg (QP_TUNING 2: 41.8); the cascade's margin 32 ms;
- EKF-LQR (D_m 19, weights of bench/ekf_tuning3_search.py): 0..30 ms over the pi box
  |psi_dot| <= pi rad/s (its frozen loop at 30 ms is unstable beyond about 5 rad/s, so not over
  2 pi); its cascade's margin 30 ms; the weights before (D_m 18) were unstable at the pi vertex
  at 30 ms (frozen roll/pitch spectral radius 1.000616).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from autopilot import parameters as P
from autopilot.control import delay_design as DD
from autopilot.control import ekf_predictor as E
from autopilot.control.cascade import delay_margin
from autopilot.control.ekf_predictor import EkfLqrPredictor
from autopilot.control.predictor_loop import PredictorStateFeedback
from autopilot.parameters import ParameterRegistry
from autopilot.vehicle.controller_assembly import controller_key, default_inner_loop_factory


def gains(kind):
    params = ParameterRegistry(overrides={P.QP_TUNING: 3, P.MPC_Z_P: 5.0, P.QP_CTRL: 0 if kind == "lmi" else 1})
    return controller_key(params)[2]


def test_the_parameters_build_tuning_3():
    lmi = default_inner_loop_factory("lmi", True, 3)
    assert isinstance(lmi, PredictorStateFeedback) and lmi.model_delay == 14
    assert lmi.K[1, 2] == DD.TUNING3_RP.k_angle == 250.0
    ekf = default_inner_loop_factory("ekf_lqr", True, 3)
    assert isinstance(ekf, EkfLqrPredictor) and ekf.model_delay == E.TUNING3_MODEL_DELAY == 19
    assert ekf.noise_variance == E.TUNING3_NOISE_VARIANCE and ekf.q_d == E.TUNING3_Q_D


def test_its_linear_figures():
    f = DD.line_axis_figures(DD.TUNING3_RP.as_array(), 14)
    assert f["peak_deg"] == pytest.approx(32.78, abs=0.01)           # QP_TUNING 2: 41.8
    assert f["torque_noise"] == pytest.approx(0.748, abs=0.001)      # at the paper's noise
    for kind, ms in (("lmi", 32), ("ekf_lqr", 30)):
        inner = default_inner_loop_factory(kind, True, 3)
        assert delay_margin(inner.linearization(), inner.K, gains(kind)) == pytest.approx(ms * 1e-3)


def test_the_lmi_loop_is_certified_0_to_30_ms_over_a_1_25_pi_box():
    design = DD.tuning3_delay_design()
    assert design.rp == DD.TUNING3_RP and design.rate_bound == DD.TUNING3_RATE_BOUND
    report = DD.verify_delay_certificate(design)
    print(report)
    assert report.ok and report.constant.range == (0, 30) and not report.constant.reduced
    assert report.constant.lam_rp == pytest.approx(0.999804, abs=2e-6)
    assert report.max_spectral_radius < 0.99981


def test_the_ekf_lqr_is_certified_0_to_30_ms_over_the_pi_box():
    report = E.verify_tuning3_constant()
    print(report)
    assert not report.failed and not report.reduced and report.range == (0, 30) and report.covers(E.TUNING3_H)
    assert report.rate_bound == pytest.approx(np.pi) and report.margin > 0
    assert report.lam_rp < 1.0 and report.lam_yaw < 1.0


def test_its_frozen_loop_is_stable_over_the_pi_box_at_30_ms_and_the_weights_before_were_not():
    """Spectral radius of the roll/pitch block at constant psi_dot = pi, 30 ms (no Lyapunov function
    certifies a loop whose frozen member is unstable)."""
    blocks = E.tuning3_ekf_lqr(True).line_blocks()
    rho = max(np.abs(np.linalg.eigvals(blocks(30, v)[0])).max() for v in (0.0, np.pi / 2, np.pi))
    assert rho == pytest.approx(0.999172, abs=2e-6) and rho < 1.0
    from autopilot.control.attitude_model import AttitudeModel
    from autopilot.control.lqr import LqrWeights, design_lqr
    model = AttitudeModel.from_params(1e-3)
    before = EkfLqrPredictor(18, K=design_lqr(LqrWeights(q_u_diag=(1e5, 30.0, 1e5, 30.0, 1.276e4, 10.42)), model),
                             model=model, q_d=1.5e-4, q_d_psi=1e-3, q_x=1.44e-6, noise_variance=1e-7, prefilter=True)
    rho_before = np.abs(np.linalg.eigvals(before.line_blocks()(30, np.pi)[0])).max()
    assert rho_before == pytest.approx(1.000616, abs=2e-6)


@pytest.mark.parametrize("kind", ["lmi", "ekf_lqr"])
def test_the_lean_mode_softens_the_yaw_row_only_and_goes_back_to_the_bit(kind):
    """`set_leaning` (a gyro judged noisy, `ControllerAssembly.fly_leaning`): the delay-line law's
    yaw row is the one of K with its yaw gains times LEAN_YAW^2 / LEAN_YAW (its angle set-point
    gain with it: the pre-filter's unit steady-state gain), roll and pitch rows unchanged; the
    LMI observer's roll / pitch fault gains times LEAN_H_FAULT, its other gains unchanged; the
    EKF-LQR's yaw fault process noise times LEAN_Q_D_PSI; off again, the designed law and noise to
    the bit, in the very arrays the kernel is bound to."""
    from autopilot.control.predictor_loop import LEAN_YAW
    inner = default_inner_loop_factory(kind, True, 3)
    law = inner._law if kind == "lmi" else inner._plaw
    designed = law.copy()
    _step, args = inner.cascade_kernel()
    assert any(a is law for a in args)
    inner.set_leaning(True)
    np.testing.assert_array_equal(law[:2], designed[:2])
    K = inner.K
    assert law[2, 4] == pytest.approx(designed[2, 4] * LEAN_YAW ** 2, rel=0.05)   # psi, through A^D
    assert law[2, 9 + 2] == pytest.approx(K[2, 4] * LEAN_YAW ** 2)                # M*'s yaw entry
    if kind == "ekf_lqr":
        assert inner._cst[0]["q_d_psi"] == pytest.approx(inner.q_d_psi * E.LEAN_Q_D_PSI)
    if kind == "lmi":                                   # the roll / pitch fault observer slowed
        from autopilot.control.predictor_loop import LEAN_H_FAULT
        H = inner._obs[:, 12:]
        assert any(a is inner._obs for a in args)
        np.testing.assert_array_equal(np.diag(H[6:8, :2]), inner.H_e[(6, 7), (0, 1)] * LEAN_H_FAULT)
        H_other = H.copy()
        H_other[(6, 7), (0, 1)] = inner.H_e[(6, 7), (0, 1)]
        np.testing.assert_array_equal(H_other, inner.H_e)
    inner.set_leaning(False)
    np.testing.assert_array_equal(law, designed)
    if kind == "lmi":
        np.testing.assert_array_equal(inner._obs[:, 12:], inner.H_e)
    if kind == "ekf_lqr":
        assert inner._cst[0]["q_d_psi"] == inner.q_d_psi


LAM_RP_LEAN = 0.998502
"""The lean LMI loop's roll/pitch decay rate over 0..30 ms (its slower fault observer: faster than the
designed law's 0.999804)."""


def test_the_lmi_lean_mode_is_certified_as_the_designed_law():
    """The lean mode (the gyro judged noisy: `predictor_loop.lean_gains`, the yaw row times LEAN_YAW^2 /
    LEAN_YAW; `lean_observer_gain`, the roll / pitch fault observer gains times LEAN_H_FAULT) certified
    the way the designed law is, re-checked in numpy from the stored matrices
    (`delay_design.verify_tuning3_lean`): per constant delay 0..30 ms over |psi_dot| <= 1.25 pi
    (roll/pitch lam <= LAM_RP_LEAN against the designed 0.999804; the softened yaw block lam <=
    0.997355 against the designed 0.996167), and the yaw block's functional over delays 0..30 ms that change from step
    to step at the 8 rate vertices; the delay-line loop's spectral radius below 1 at every constant
    delay and vertex."""
    from autopilot.control.predictor_loop import LEAN_H_FAULT, LEAN_YAW
    design = DD.tuning3_lean_design()
    base = DD.tuning3_delay_design()
    assert design.rp == dataclasses.replace(base.rp, h_fault=base.rp.h_fault * LEAN_H_FAULT)
    assert design.h == base.h == 30 and design.rate_bound == DD.TUNING3_RATE_BOUND
    assert design.yaw.k_angle == pytest.approx(base.yaw.k_angle * LEAN_YAW ** 2)
    assert design.yaw.k_rate == pytest.approx(base.yaw.k_rate * LEAN_YAW)
    report = DD.verify_tuning3_lean()
    print(report)
    assert report.ok and report.n_vertices == 8 and report.certified == ("yaw",) and report.lkf_margin > 0
    assert report.constant.range == (0, 30) and not report.constant.reduced
    assert report.constant.lam_rp == pytest.approx(LAM_RP_LEAN, abs=2e-6)
    assert report.constant.lam_yaw == pytest.approx(0.997355, abs=2e-6)
    assert report.decay["yaw"] < 1.0
    assert report.max_spectral_radius < 0.99981


def test_the_ekf_lqr_lean_mode_is_certified_as_the_designed_law():
    """The EKF-LQR's lean mode (the yaw row softened, the yaw fault's process noise times LEAN_Q_D_PSI,
    the filter's steady-state gain of that noise) per constant delay 0..30 ms over the pi box, as the
    designed law (`ekf_predictor.verify_tuning3_lean`): roll/pitch lam <= 0.999981 (the designed
    block), yaw lam <= 0.996609 (designed: 0.999664, its stiff yaw nearer the 30 ms edge)."""
    report = E.verify_tuning3_lean()
    print(report)
    assert not report.failed and not report.reduced and report.range == (0, 30) and report.covers(E.TUNING3_H)
    assert report.rate_bound == pytest.approx(np.pi) and report.margin > 0
    assert report.lam_rp == pytest.approx(0.999981, abs=2e-6)
    assert report.lam_yaw == pytest.approx(0.996609, abs=2e-6)


@pytest.mark.parametrize("kind", ["lmi", "ekf_lqr"])
def test_the_law_flown_leaning_is_the_certified_one(kind):
    """The law `set_leaning(True)` puts in the kernel's arrays is the delay-line law of the lean
    certificate's stored gains (LMI: K of its per-axis gains; EKF-LQR: its stored K_z, K_l)."""
    inner = default_inner_loop_factory(kind, True, 3)
    inner.set_leaning(True)
    law = inner._law if kind == "lmi" else inner._plaw
    if kind == "lmi":
        K, _ = DD.tuning3_lean_design().gains()
        K_z, K_l = DD.predictor_law(K, inner.model_delay, inner.model)
    else:
        with np.load(E.TUNING3_LEAN_FILE) as f:
            K_z, K_l = f["K_z"], f["K_l"]
    np.testing.assert_allclose(law[:, :9], K_z, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(law[:, 12:], K_l, rtol=1e-12, atol=1e-12)
    if kind == "lmi":
        np.testing.assert_array_equal(inner._obs[:, 12:], DD.tuning3_lean_design().gains()[1])


def test_perturbed_lean_gains_fail_their_certificate(monkeypatch):
    """Other lean gains than the certified ones are refused: LEAN_YAW moved (the code's lean law no
    longer the stored one: ValueError, both loops; LEAN_H_FAULT moved: the LMI observer another;
    LEAN_Q_D_PSI moved: the EKF's gain another), and
    the stored matrices checked on a loop with the yaw gains perturbed fail (the designed yaw law:
    the lean P_tau is no certificate of it, and the lean yaw angle gain x1.5)."""
    from autopilot.control import predictor_loop
    from autopilot.control.constant_delay import check_constant_delays
    monkeypatch.setattr(predictor_loop, "LEAN_YAW", 0.31)
    with pytest.raises(ValueError):
        DD.verify_tuning3_lean()
    with pytest.raises(ValueError):
        E.verify_tuning3_lean()
    monkeypatch.setattr(predictor_loop, "LEAN_YAW", 0.3)
    monkeypatch.setattr(predictor_loop, "LEAN_H_FAULT", 0.6)
    with pytest.raises(ValueError):
        DD.verify_tuning3_lean()
    monkeypatch.setattr(predictor_loop, "LEAN_H_FAULT", 0.5)
    monkeypatch.setattr(E, "LEAN_Q_D_PSI", 0.02)
    with pytest.raises(ValueError):
        E.verify_tuning3_lean()
    monkeypatch.undo()
    lean = DD.tuning3_lean_design()
    base = DD.tuning3_delay_design()
    model = lean.inner_loop().model
    for yaw in (base.yaw, dataclasses.replace(lean.yaw, k_angle=1.5 * lean.yaw.k_angle)):
        K, H = DD.gains_matrices(lean.rp, yaw)
        margins = check_constant_delays(lean.constant, DD.line_blocks(K, H, lean.model_delay, model))
        assert np.all(margins < 0), margins
        rep = DD.verify_delay_certificate(dataclasses.replace(lean, yaw=yaw))
        assert not rep.ok and rep.lkf_margin < 0
    with np.load(E.TUNING3_LEAN_FILE) as f:
        from autopilot.control.constant_delay import ConstantDelayCertificate
        cert = ConstantDelayCertificate.from_arrays({k: f[k] for k in f.files if k.startswith("cd_")})
    assert np.all(check_constant_delays(cert, E.tuning3_ekf_lqr(True).line_blocks()) < 0)
