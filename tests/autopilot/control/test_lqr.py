"""Tests of the discrete LQR of the EKF-LQR baseline (autopilot.control.lqr, method.md section 8)."""
import dataclasses

import numpy as np
import pytest

from autopilot.control.attitude_model import AttitudeModel
from autopilot.control.lqr import LqrWeights, design_lqr, dlqr, riccati_residual


def test_dare_solution_satisfies_riccati_equation():
    # On the hover model and on a random unstable system: relative residual below 1e-8,
    # and a perturbed S is flagged, so the residual measures something.
    m = AttitudeModel.from_params()
    w = LqrWeights()
    K, S, _ = dlqr(m.A_nom, m.B, w.Q_u, w.R_u)
    assert riccati_residual(m.A_nom, m.B, w.Q_u, w.R_u, S) < 1e-8
    assert riccati_residual(m.A_nom, m.B, w.Q_u, w.R_u, 1.001 * S) > 1e-6

    rng = np.random.default_rng(3)
    A = rng.standard_normal((5, 5)) * 0.6
    B = rng.standard_normal((5, 2))
    Q = np.diag(rng.uniform(0.5, 2.0, 5))
    R = np.diag(rng.uniform(0.5, 2.0, 2))
    assert np.max(np.abs(np.linalg.eigvals(A))) > 1.0  # the test system is open-loop unstable
    K, S, eig = dlqr(A, B, Q, R)
    assert riccati_residual(A, B, Q, R, S) < 1e-8
    assert np.allclose(S, S.T, rtol=0, atol=1e-12 * np.abs(S).max())
    assert np.all(np.linalg.eigvalsh(S) > 0)
    assert np.max(np.abs(eig)) < 1.0
    # K is the minimiser of the one-step cost-to-go: K = (R + B^T S B)^-1 B^T S A
    assert np.allclose(K, np.linalg.solve(R + B.T @ S @ B, B.T @ S @ A), rtol=1e-10, atol=0)


@pytest.mark.parametrize("Q, R", [(1.0, 1.0), (2.0, 3.0), (100.0, 0.01), (0.01, 50.0)])
def test_dlqr_scalar_integrator_closed_form(Q, R):
    # x+ = x + u: S = Q + S - S^2/(S + R)  =>  S^2 - Q S - Q R = 0
    S_exact = (Q + np.sqrt(Q ** 2 + 4 * Q * R)) / 2
    K_exact = S_exact / (S_exact + R)
    K, S, eig = dlqr(np.eye(1), np.eye(1), Q * np.eye(1), R * np.eye(1))
    assert S[0, 0] == pytest.approx(S_exact, rel=1e-10)
    assert K[0, 0] == pytest.approx(K_exact, rel=1e-10)
    assert eig[0].real == pytest.approx(1.0 - K_exact, rel=1e-10, abs=1e-12)


def test_hover_lqr_gains_and_eigenvalues():
    # method.md section 8: per-axis gains near [9.8, 1.2-1.4], closed-loop |lambda| 0.96-0.99
    m = AttitudeModel.from_params()
    K = design_lqr(LqrWeights(), m)
    assert K.shape == (3, 6)
    eig = np.abs(np.linalg.eigvals(m.A_nom - m.B @ K))
    assert np.all(eig < 1.0)
    assert np.all((eig > 0.955) & (eig < 0.995))
    for axis in range(3):
        k_angle, k_rate = K[axis, 2 * axis], K[axis, 2 * axis + 1]
        assert 9.6 < k_angle < 10.0
        assert 1.15 < k_rate < 1.40
        # the hover model decouples the axes: no cross gains
        others = np.delete(K[axis], [2 * axis, 2 * axis + 1])
        assert np.all(others == 0.0)
    # roll and pitch have equal inertias (Table 2), so equal gains
    assert K[0, 0] == pytest.approx(K[1, 2], rel=1e-9)
    assert K[0, 0] == pytest.approx(9.7519, abs=1e-3)
    assert K[0, 1] == pytest.approx(1.1982, abs=1e-3)
    assert K[2, 4] == pytest.approx(9.8455, abs=1e-3)
    assert K[2, 5] == pytest.approx(1.3602, abs=1e-3)


def test_lqr_weights_defaults_and_frozen():
    w = LqrWeights()
    assert np.array_equal(w.Q_u, np.diag([100.0, 1, 100, 1, 100, 1]))
    assert np.array_equal(w.R_u, np.eye(3))
    with pytest.raises(dataclasses.FrozenInstanceError):
        w.q_u_diag = (1.0,) * 6
    # heavier input weight, smaller gains
    K_heavy = design_lqr(LqrWeights(r_u_diag=(10.0, 10.0, 10.0)))
    assert np.all(np.abs(K_heavy[[0, 1, 2], [0, 2, 4]]) < np.abs(design_lqr()[[0, 1, 2], [0, 2, 4]]))
