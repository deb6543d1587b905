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
    inner.set_leaning(False)
    np.testing.assert_array_equal(law, designed)
    if kind == "ekf_lqr":
        assert inner._cst[0]["q_d_psi"] == inner.q_d_psi
