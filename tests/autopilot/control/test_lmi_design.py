"""Tests of the joint LMI design of the inner loop (autopilot/control/lmi_design.py).

method.md sections 4-7: the re-derived closed loop (8), the disk certificate of the shipped
design, fault estimation, the failure of separate designs, the start LMI and the cache.
The full re-solve is marked slow (`pytest -m slow`).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from autopilot.control import lmi_design as L
from autopilot.control.attitude_model import AttitudeModel, discrete_A, output_C, rate_vertices
from autopilot.control.inner_loop import ObserverStateFeedback
from quadwire.airframe import TABLE2
from quadwire.signals import S_ANGLES, SENSOR_FIELDS

SPEC = L.LmiDesignSpec()
BOUND = 12.0 * np.pi

# method.md sec. 7, the prototype's per-axis gains (plausibility reference only)
REF_RP = dict(k_angle=54.25, k_rate=3.315, h_angle=0.2048, h_rate=8.766, h_fault=0.9366)
REF_YAW = dict(k_angle=14.06, k_rate=0.478, h_angle=0.1465, h_rate=1.588, h_fault=0.7734)


@pytest.fixture(scope="module")
def design() -> L.LmiDesign:
    return L.default_design()


def _per_axis(K, H_e, axis):
    """(k_angle, k_rate, h_angle, h_rate, h_fault) of one axis (0 roll, 1 pitch, 2 yaw)."""
    return dict(k_angle=K[axis, 2 * axis], k_rate=K[axis, 2 * axis + 1],
                h_angle=H_e[2 * axis, axis], h_rate=H_e[2 * axis + 1, axis],
                h_fault=H_e[6 + axis, axis])


def _plant_observer_step(K, H_e, A, model, x, z_hat, d, zeta=1.0):
    """One step of plant (5) (noise-free, A frozen) with observer (6) and law (7), x_d = 0."""
    y = output_C() @ x
    u = -K @ z_hat[:6] - z_hat[6:]
    x_next = A @ x + model.B @ (u + d)
    z_next = model.A_e @ z_hat + model.B_e @ u + H_e @ (y - model.C_e @ z_hat)
    return x_next, z_next, zeta * d


# --------------------------------------------------------------------------------------------
# the shipped design and its certificate
# --------------------------------------------------------------------------------------------
def test_default_design_is_shipped_and_well_formed(design):
    assert L.design_path(SPEC).exists(), "the default design must be committed"
    assert design.spec == SPEC and design.spec.key() == SPEC.key()
    assert design.K.shape == (3, 6) and design.H_e.shape == (9, 3)
    assert design.P.shape == (15, 15) and design.vertex_margins.shape == (8,)
    assert design.rho < SPEC.r
    # per-axis structure: no cross-axis entries
    mask_K = np.zeros((3, 6), bool)
    mask_H = np.zeros((9, 3), bool)
    for a in range(3):
        mask_K[a, 2 * a:2 * a + 2] = True
        mask_H[[2 * a, 2 * a + 1, 6 + a], a] = True
    assert np.all(design.K[~mask_K] == 0) and np.all(design.H_e[~mask_H] == 0)
    # roll and pitch share their gains (tie_roll_pitch, I_x = I_y)
    assert _per_axis(design.K, design.H_e, 0) == _per_axis(design.K, design.H_e, 1)


def test_shipped_certificate_holds_at_all_vertices(design):
    rep = L.verify_certificate(design)
    assert rep.ok, str(rep)
    r, a = SPEC.r, SPEC.alpha
    assert rep.P_min_eig > 0
    assert rep.residual_min_eig.shape == (8,) and np.all(rep.residual_min_eig > 0)
    assert np.all(rep.residual_rel > 1e-3)
    assert np.all(rep.vertex_eig_dist < r)
    assert rep.grid_eig_dist.shape == (3, rep.grid_psi_dot.size)
    assert rep.grid_eig_dist.max() < r
    assert rep.max_abs_eig < 1.0
    assert rep.rho == pytest.approx(design.rho, rel=1e-6)
    assert rep.contraction == pytest.approx(a + design.rho) and rep.contraction < 1.0
    np.testing.assert_allclose(rep.residual_rel, design.vertex_margins, rtol=1e-6, atol=1e-9)
    # zeta = 1 is outside the disk (|1 - 0.9| = 0.1 > r) but is the exogenous fault mode
    assert not rep.zeta_in_disk and "exogenous" in rep.zeta_note


def test_flight_design_certificate_holds_at_all_vertices():
    # The design that flies (disk (0.8, 0.2)), checked the same way in plain numpy.
    flight = L.flight_design()
    spec = L.FLIGHT_SPEC
    assert flight.spec == spec and spec.alpha == 0.8 and spec.r == 0.2
    rep = L.verify_certificate(flight)
    assert rep.ok, str(rep)
    assert np.all(rep.residual_min_eig > 0) and np.all(rep.vertex_eig_dist < spec.r)
    assert rep.grid_eig_dist.max() < spec.r and rep.max_abs_eig < 1.0
    for v in rate_vertices(BOUND):
        M = L.closed_loop_matrix(flight.K, flight.H_e, v, spec) - spec.alpha * np.eye(15)
        res = spec.r ** 2 * flight.P - M.T @ flight.P @ M
        assert np.linalg.eigvalsh(0.5 * (res + res.T))[0] > 0
    # The wider disk buys a faster fault estimate than the reference design's.
    assert flight.H_e[6, 0] > 3 * L.default_design().H_e[6, 0]


def test_certificate_residual_recomputed_by_hand(design):
    # the LMI residual r^2 P - M^T P M from scratch, with P as stored
    P = design.P
    for v in rate_vertices(BOUND):
        M = L.closed_loop_matrix(design.K, design.H_e, v, SPEC) - SPEC.alpha * np.eye(15)
        res = SPEC.r ** 2 * P - M.T @ P @ M
        assert np.linalg.eigvalsh(0.5 * (res + res.T))[0] > 0
    assert np.linalg.eigvalsh(P)[0] == pytest.approx(1.0)


def test_broken_design_fails_the_check(design):
    bad = dataclasses.replace(design, K=design.K * 3.0)
    assert not L.verify_certificate(bad, n_grid=21).ok


def test_gains_plausible_against_the_prototype(design):
    # same order as method.md sec. 7: within a factor 2.5 per gain
    for axis, ref in ((0, REF_RP), (2, REF_YAW)):
        got = _per_axis(design.K, design.H_e, axis)
        for name, value in ref.items():
            assert value / 2.5 < got[name] < value * 2.5, (axis, name, got[name], value)


# --------------------------------------------------------------------------------------------
# the closed loop, re-derived eq. (8)
# --------------------------------------------------------------------------------------------
def test_closed_loop_matrix_matches_step_by_step_simulation(design):
    rng = np.random.default_rng(1)
    model = SPEC.model()
    for _ in range(5):
        rates = rng.uniform(-BOUND, BOUND, 3)
        A = discrete_A(rates, SPEC.Ts, TABLE2)
        K = design.K + rng.normal(0, 1, (3, 6)) * (design.K != 0)
        H_e = design.H_e + rng.normal(0, 0.1, (9, 3))
        x, d = rng.normal(size=6), rng.normal(size=3)
        z_hat = rng.normal(size=9)
        w = np.concatenate([x, x - z_hat[:6], d - z_hat[6:]])
        cal_A = L.closed_loop_matrix(K, H_e, rates, SPEC)
        for _ in range(20):   # several steps with the fault d present all along
            x, z_hat, d = _plant_observer_step(K, H_e, A, model, x, z_hat, d)
            w_sim = np.concatenate([x, x - z_hat[:6], d - z_hat[6:]])
            w = cal_A @ w
            np.testing.assert_allclose(w, w_sim, atol=1e-9 * max(1.0, np.abs(w_sim).max()))


def test_printed_eq8_disagrees_with_the_loop(design):
    # the printed (8): B in the d column and 0 in the e_d column of row 1, (B~ - B) and B~
    # in row 3, I instead of zeta - 1 in row 4; it does not describe the law (7)
    model = SPEC.model()
    A, B, A0, C = discrete_A(np.array([0.0, 0.0, BOUND])), model.B, model.A_nom, output_C()
    K, H_e = design.K, design.H_e
    Hi, Hf = H_e[:6], H_e[6:]
    Z = np.zeros
    printed = np.block([[A - B @ K, B, B @ K, Z((6, 3))],
                        [Z((3, 6)), np.eye(3), Z((3, 6)), Z((3, 3))],
                        [A - A0, B - B, A0 - Hi @ C, B],
                        [Z((3, 6)), np.eye(3), -Hf @ C, np.eye(3)]])
    derived = np.block([[A - B @ K, Z((6, 3)), B @ K, B],
                        [Z((3, 6)), np.eye(3), Z((3, 6)), Z((3, 3))],
                        [A - A0, Z((6, 3)), A0 - Hi @ C, B],
                        [Z((3, 6)), Z((3, 3)), -Hf @ C, np.eye(3)]])
    rng = np.random.default_rng(2)
    x, d, z_hat = rng.normal(size=6), rng.normal(size=3), rng.normal(size=9)
    w = np.concatenate([x, d, x - z_hat[:6], d - z_hat[6:]])
    x1, z1, d1 = _plant_observer_step(K, H_e, A, model, x, z_hat, d)
    w1 = np.concatenate([x1, d1, x1 - z1[:6], d1 - z1[6:]])
    np.testing.assert_allclose(derived @ w, w1, atol=1e-10)
    assert np.abs(printed @ w - w1).max() > 1e-3
    # and the 15-state cal_A is the derived matrix without the d row and column
    keep = list(range(6)) + list(range(9, 18))
    np.testing.assert_array_equal(derived[np.ix_(keep, keep)],
                                  L.closed_loop_matrix(K, H_e, (0.0, 0.0, BOUND), SPEC))


def test_flight_inner_loop_matches_closed_loop_matrix(design):
    # the ObserverStateFeedback that flies, stepped against the linear plant (5)
    model = AttitudeModel.from_params(SPEC.Ts, TABLE2)
    loop = ObserverStateFeedback(design.K, design.H_e, model)
    rates = np.array([0.3, -0.5, 0.8]) * BOUND
    A = discrete_A(rates, SPEC.Ts, TABLE2)
    cal_A = L.closed_loop_matrix(design.K, design.H_e, rates, SPEC)
    rng = np.random.default_rng(3)
    x, d = rng.normal(0, 0.1, 6), np.array([0.05, -0.1, 0.02])
    loop.reset()
    w = np.concatenate([x, x, d])            # z^ = 0
    sample, u = np.zeros(len(SENSOR_FIELDS)), np.zeros(3)
    for _ in range(50):
        sample[S_ANGLES:S_ANGLES + 3] = output_C() @ x
        loop.step(sample, np.zeros(3), TABLE2.hover_thrust, u)
        x = A @ x + model.B @ (u + d)
        w = cal_A @ w
    z_hat = loop.estimate
    np.testing.assert_allclose(w, np.concatenate([x, x - z_hat[:6], d - z_hat[6:]]),
                               atol=1e-9)


def test_closed_loop_noise_matrix(design):
    G = L.closed_loop_noise_matrix(design.K, design.H_e, (1.0, 2.0, 3.0), SPEC)
    assert G.shape == (15, 4)
    Gp = np.zeros(6)
    Gp[1] = -SPEC.Ts * TABLE2.J_R / TABLE2.I_x * 2.0
    Gp[3] = SPEC.Ts * TABLE2.J_R / TABLE2.I_y * 1.0
    np.testing.assert_allclose(G[:6, 0], Gp)
    np.testing.assert_allclose(G[6:12, 0], Gp)
    np.testing.assert_allclose(G[6:, 1:], -design.H_e * SPEC.G_y)
    assert np.all(G[:6, 1:] == 0) and np.all(G[12:, 0] == 0)


def test_fault_estimate_converges_to_constant_fault(design):
    # noise-free linear loop at a frozen rate inside the box, constant fault from k = 0
    model = SPEC.model()
    A = discrete_A(np.array([-0.4, 0.2, 0.9]) * BOUND, SPEC.Ts, TABLE2)
    d = np.array([-0.05, 0.1, -0.02])       # [N m]
    x, z_hat = np.zeros(6), np.zeros(9)
    err = []
    for k in range(8000):
        x, z_hat, d = _plant_observer_step(design.K, design.H_e, A, model, x, z_hat, d)
        if k in (100, 7999):
            err.append(np.abs(z_hat[6:] - d).max())
    assert err[0] > 1e-3                    # not instantaneous: an estimator, not a copy
    assert err[1] < 1e-8                    # d^ -> d
    assert np.abs(x).max() < 1e-8 and np.abs(z_hat[:6] - x).max() < 1e-8


# --------------------------------------------------------------------------------------------
# separation fails; the start LMI in numpy
# --------------------------------------------------------------------------------------------
def test_separation_fails_at_the_rate_bound(design):
    # K and H designed apart, each in the disk (0.9, 0.09) at hover (method.md sec. 7)
    K_hover = L.start_feedback(SPEC, vertices=np.zeros((1, 3)), r=0.09)
    H_hover = L.start_observer(SPEC, r=0.09)
    ev0 = np.linalg.eigvals(L.closed_loop_matrix(K_hover, H_hover, np.zeros(3), SPEC))
    assert np.abs(ev0 - SPEC.alpha).max() <= 0.09 + 1e-6
    for psi_dot in (BOUND, -BOUND):
        ev = np.linalg.eigvals(L.closed_loop_matrix(K_hover, H_hover, (0, 0, psi_dot), SPEC))
        assert np.abs(ev).max() > 1.0       # unstable at the yaw-rate bound
        ev_joint = np.linalg.eigvals(L.closed_loop_matrix(design.K, design.H_e,
                                                          (0, 0, psi_dot), SPEC))
        assert np.abs(ev_joint).max() < 1.0


def test_start_feedback_lmi_holds_in_numpy():
    K0, lmi = L.start_feedback(SPEC, return_lmi=True)
    X, Y, B, r, a = lmi["X"], lmi["Y"], lmi["B"], lmi["r"], lmi["alpha"]
    assert len(lmi["A"]) == 2               # 8 vertices, 2 distinct A (I3 = 0)
    assert np.linalg.eigvalsh(X)[0] >= 1 - 1e-6
    for A in lmi["A"]:
        N = A @ X - B @ Y - a * X
        lmi_mat = np.block([[r * X, N.T], [N, r * X]])
        assert np.linalg.eigvalsh(0.5 * (lmi_mat + lmi_mat.T))[0] >= -1e-7 * np.abs(X).max()
    np.testing.assert_allclose(K0, Y @ np.linalg.inv(X) @ lmi["T"], rtol=1e-10)
    model = SPEC.model()
    for v in rate_vertices(BOUND):          # K0 alone places A - B K0 in D(alpha, r)
        ev = np.linalg.eigvals(discrete_A(v, SPEC.Ts, TABLE2) - model.B @ K0)
        assert np.abs(ev - a).max() < r + 1e-6


def test_analysis_certifies_the_prototype_gains():
    # the analysis step (bisection on rho for fixed gains) on method.md's reference values
    prob = L._Problem(SPEC)
    theta = np.array([REF_RP[k] for k in REF_RP] + [REF_YAW[k] for k in REF_YAW])
    rho, P = L.analyse(prob, theta, tol=1e-4)
    assert prob.spectral_bound(theta) <= rho < 0.0972   # the prototype certified 0.0971
    assert prob.rho(P, theta) == pytest.approx(rho)


# --------------------------------------------------------------------------------------------
# spec key and cache
# --------------------------------------------------------------------------------------------
def test_key_is_stable_and_tracks_every_input():
    k = SPEC.key()
    assert k == L.LmiDesignSpec().key() and len(k) == 12 and int(k, 16) >= 0
    assert L.LmiDesignSpec(alpha=0.9).key() == k
    assert L.LmiDesignSpec.from_dict(SPEC.to_dict()).key() == k
    changed = [dict(alpha=0.85), dict(r=0.098), dict(rate_bound=10 * np.pi), dict(Ts=2e-3),
               dict(G_y=0.02), dict(sigma_omega=2.0), dict(zeta=0.99),
               dict(params=dataclasses.replace(TABLE2, m=0.6)),
               dict(params=dataclasses.replace(TABLE2, I_z=8.8e-3)),
               dict(structure="full"), dict(noise_iter=3), dict(method_version=2)]
    keys = {L.LmiDesignSpec(**c).key() for c in changed}
    assert k not in keys and len(keys) == len(changed)


def test_save_load_roundtrip(design, tmp_path):
    path = tmp_path / "d.npz"
    design.save(path)
    back = L.LmiDesign.load(path)
    assert back.spec == design.spec
    for name in ("K", "H_e", "P", "vertex_margins", "S"):
        np.testing.assert_array_equal(getattr(back, name), getattr(design, name))
    assert back.rho == design.rho and back.iterations == design.iterations
    assert back.history == design.history


def test_load_or_design_uses_the_caches(design, tmp_path, monkeypatch):
    spec = L.LmiDesignSpec(r=0.0975)          # not shipped
    assert not L.design_path(spec).exists()

    def fake_design(s, progress=None):
        return dataclasses.replace(design, spec=s)
    monkeypatch.setattr(L, "design_lmi", fake_design)
    first = L.load_or_design(spec, cache_dir=tmp_path, progress=None)
    assert (tmp_path / f"lmi_{spec.key()}.npz").exists() and first.spec == spec

    def no_solve(s, progress=None):
        raise AssertionError("must load from the cache")
    monkeypatch.setattr(L, "design_lmi", no_solve)
    again = L.load_or_design(spec, cache_dir=tmp_path, progress=None)
    np.testing.assert_array_equal(again.K, design.K)
    # the default spec comes from the shipped file, whatever the user cache holds
    assert L.load_or_design(SPEC, cache_dir=tmp_path, progress=None).spec == SPEC


# --------------------------------------------------------------------------------------------
# full re-solve
# --------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_full_redesign_reproduces_the_shipped_design(design):
    lines = []
    fresh = L.design_lmi(SPEC, progress=lines.append)
    assert L.verify_certificate(fresh).ok
    assert fresh.rho < SPEC.r
    assert any("disk" in s for s in lines) and "done" in lines[-1]
    # same algorithm and inputs: the same local solution (loose, for BLAS differences)
    np.testing.assert_allclose(fresh.K, design.K, rtol=0.05, atol=1e-6)
    np.testing.assert_allclose(fresh.H_e, design.H_e, rtol=0.05, atol=1e-6)


def test_the_vehicle_design_certifies_its_disk_with_slower_fault_gains():
    """VEHICLE_SPEC (QP_TUNING 1): the (0.85, 0.15) design with H_f times 0.3, certified anew;
    the new spec field leaves the keys of the designs cached before it unchanged."""
    d = L.vehicle_design()
    report = L.verify_certificate(d)
    assert report.ok and d.rho == pytest.approx(0.14820, abs=1e-4) and d.rho < d.spec.r
    assert d.H_e[6, 0] == pytest.approx(0.8162, abs=1e-3) and d.H_e[8, 2] == pytest.approx(1.0755, abs=1e-3)
    assert d.K[0, 0] == pytest.approx(46.21, abs=0.01) and d.S is None
    assert "fault_gain_scale" not in L.FLIGHT_SPEC.to_dict()
    assert L.design_path(L.FLIGHT_SPEC).exists() and L.design_path(L.LmiDesignSpec()).exists()
    assert L.design_path(L.VEHICLE_SPEC).name == "lmi_d6bae3e4476a.npz"
