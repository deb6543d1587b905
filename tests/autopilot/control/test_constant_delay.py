"""The per-delay quadratic certificate (autopilot/control/constant_delay.py, docs/delay_design.md
eq. (C1)) against closed forms: a rotation-invariant normal block, whose best quadratic decay rate
is its spectral radius |a - i b|, and the check refusing what does not hold."""
from __future__ import annotations

import numpy as np
import pytest

from autopilot.control import constant_delay as CD


def _rotation_block(a: np.ndarray, b: float) -> np.ndarray:
    """A 10-state roll/pitch block (L = 0) in `axis_blocks` order: X = diag(a), Y = b I."""
    roll, pitch = CD.roll_pitch_order(0)
    M = np.zeros((10, 10))
    M[np.ix_(roll, roll)] = M[np.ix_(pitch, pitch)] = np.diag(a)
    M[np.ix_(roll, pitch)] = b * np.eye(5)
    M[np.ix_(pitch, roll)] = -b * np.eye(5)
    return M


A = np.array([0.9, 0.5, -0.3, 0.95, 0.2])


def _blocks(tau, psi_dot):
    """(tau, psi_dot) -> the closed form's blocks; the coupling b = 0.02 psi_dot / (2 pi)."""
    M = _rotation_block(A, 0.02 * psi_dot / (2 * np.pi))
    My = np.diag([0.5, 0.9, 0.1, 0.2, 0.3])
    return M, My, 0, np.block([[M, np.zeros((10, 5))], [np.zeros((5, 10)), My]])


def test_p_norm_closed_form():
    """With P = I a rotation-invariant normal block has ||M|| = max |a_i - i b|."""
    M = _rotation_block(A, 0.3)
    assert CD.p_norm(M, np.eye(10)) == pytest.approx(np.abs(A - 0.3j).max(), rel=1e-12)
    X, Y = CD.rotation_parts(M, 0)
    assert np.array_equal(X, np.diag(A)) and np.array_equal(Y, 0.3 * np.eye(5))
    with pytest.raises(ValueError, match="rotation"):
        M2 = M.copy()
        M2[0, 2] += 1e-6
        CD.rotation_parts(M2, 0)


def test_the_certificate_of_a_normal_block_is_its_spectral_radius():
    """rho = |0.95 -+ 0.02 i| at both vertices; the bisection returns lam within its resolution
    ((1/64 + 1/128) of the gap) above rho, and the check confirms it in numpy."""
    cert = CD.certify_constant_delays(_blocks, [0], 2 * np.pi, progress=None)
    rho = abs(0.95 - 0.02j)
    assert rho < cert.lam_rp[0] <= rho + (1 / 64 + 1 / 128) * (1 - rho) + 1e-12
    assert cert.rate_bound[0] == 2 * np.pi and cert.P_rp[0].shape == (5, 5)
    assert cert.lam_yaw[0] == pytest.approx(0.9 + 0.15 * 0.1)
    margins = CD.check_constant_delays(cert, _blocks)
    assert margins[0] > 0
    rep = CD.constant_delay_report(cert, _blocks, 2 * np.pi)
    assert rep.range == (0, 0) and rep.covers(0) and not rep.failed


def test_the_check_refuses_a_wrong_or_missing_matrix():
    cert = CD.certify_constant_delays(_blocks, [0], 2 * np.pi, progress=None)
    for bad in (
        CD.ConstantDelayCertificate(cert.delays, cert.line, cert.lam_rp - 0.01, cert.lam_yaw, cert.P_rp,
                                    cert.P_yaw, cert.rate_bound, cert.solve_s),          # faster than holds
        CD.ConstantDelayCertificate(cert.delays, cert.line, cert.lam_rp, cert.lam_yaw, [-cert.P_rp[0]],
                                    cert.P_yaw, cert.rate_bound, cert.solve_s),          # not > 0
        CD.ConstantDelayCertificate(cert.delays, cert.line, cert.lam_rp, cert.lam_yaw, cert.P_rp,
                                    [np.full((5, 5), np.nan)], cert.rate_bound, cert.solve_s),  # missing
        CD.ConstantDelayCertificate(cert.delays, cert.line, cert.lam_rp, cert.lam_yaw, cert.P_rp,
                                    cert.P_yaw, cert.rate_bound * 20, cert.solve_s),     # a wider box
    ):
        assert not CD.check_constant_delays(bad, _blocks)[0] > 0
    arrays = cert.arrays()
    del arrays["cd_P_rp_0"]
    missing = CD.ConstantDelayCertificate.from_arrays(arrays)
    assert np.isnan(missing.P_rp[0]).all() and not CD.check_constant_delays(missing, _blocks)[0] > 0
    assert CD.ConstantDelayCertificate.from_arrays({}) is None
