"""The LMI synthesis of the predictor loop's gains (autopilot/control/delay_synthesis.py,
docs/delay_synthesis.md): the loop is affine in the gains, the objective and noise Gramians are
the simulated figures, a convex-concave step is conservative, and the shipped design's
certificate re-checks from the stored matrices and refuses a perturbed one."""
from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import numpy as np
import pytest

from autopilot.control import delay_design as DD
from autopilot.control import delay_synthesis as S

SPEC = S.SynthesisSpec()
SEARCH = DD.PREDICTOR_RP.as_array()


@pytest.fixture(scope="module")
def design() -> S.SynthesisDesign:
    assert S.SYNTHESIS_FILE.exists(), "the synthesised design must be committed"
    return S.SynthesisDesign.load(S.SYNTHESIS_FILE)


def test_the_loop_is_affine_in_the_gains():
    """(S2): the delay-line loop at a constant delay is M0 + sum theta_i N_i exactly (to
    round-off) at gains far from the ones the map was built at; the yaw gains are the vehicle's."""
    rng = np.random.default_rng(1)
    theta = SEARCH * np.exp(rng.normal(0.0, 0.5, 5))
    for tau in (0, 14, 23):
        Q, L = S.rp_reduced(theta, tau, SPEC.rate_bound, SPEC)
        assert L == max(tau, SPEC.model_delay)
        assert np.abs(S.delay_affine(tau, SPEC)(theta) - Q).max() < 1e-12 * np.abs(Q).max()
    from autopilot.control.lmi_design import vehicle_design
    yaw = DD.axis_gains_of(vehicle_design().K, vehicle_design().H_e)[1]
    assert np.allclose(SPEC.yaw, yaw.as_array(), rtol=1e-4, atol=0)


def test_the_gramians_are_the_simulated_figures():
    """(S6): the ISE is the sum of the squared pitch angle of the simulated fault step
    (`line_axis_figures`' loop, 20 s); (S7): the torque noise is `line_axis_figures`' figure;
    the peak of the free response from w0 is the fault step's peak (41.76 deg for the search gains)."""
    ax = S.hover_axis(SPEC)
    A, w, ise, peak = ax.A(SEARCH), ax.w0.copy(), 0.0, 0.0
    for _ in range(20000):
        ise += w[0] ** 2
        peak = max(peak, abs(w[0]))
        w = A @ w
    fig = DD.line_axis_figures(SEARCH, SPEC.model_delay)
    assert S.fault_ise(SEARCH, ax) == pytest.approx(ise, rel=1e-9)
    assert np.degrees(peak) == pytest.approx(fig["peak_deg"], rel=1e-9)
    assert fig["peak_deg"] == pytest.approx(41.764, abs=1e-3)
    assert S.torque_noise(SEARCH, ax, SPEC.noise_var) == pytest.approx(fig["torque_noise"], rel=1e-9)


def test_the_separated_start_is_unstable_at_the_vertex_with_30_ms():
    """(S9)-(S10): K and H_e designed apart in their disks give a loop that at tau = D_m and
    hover has the eigenvalues of both, but is unstable at 30 ms at the 2 pi rate vertex: the
    observer's model misses the coupling (docs/delay_synthesis.md sec. 4)."""
    theta = S.separated_start(SPEC, (0.5, 0.45), (0.5, 0.48))
    rho = S.spectral_radii(theta, SPEC)
    assert rho[SPEC.model_delay] < 1.0 and rho[30] > 1.003
    Q, _ = S.rp_reduced(theta, SPEC.model_delay, 0.0, SPEC)
    n = 5 + SPEC.model_delay
    ev = np.sort_complex(np.linalg.eigvals(Q[:n, :n]))
    K, H = DD.gains_matrices(DD.AxisGains(*theta), DD.AxisGains(*SPEC.yaw))
    from autopilot.control.attitude_model import AttitudeModel
    m = AttitudeModel.from_params()
    sep = np.concatenate([np.linalg.eigvals((m.A_nom - m.B @ K)[:2, :2]),
                          np.linalg.eigvals((m.A_e - H @ m.C_e)[np.ix_([0, 1, 6], [0, 1, 6])])])
    # the line's D_m eigenvalues at 0 form a nilpotent Jordan block: round-off spreads them on a
    # ring of radius about eps^(1 / D_m) (0.08 here), so they are checked by size only
    big = ev[np.argsort(-np.abs(ev))[:5]]
    assert np.abs(np.sort_complex(sep) - np.sort_complex(big)).max() < 1e-6
    assert np.abs(ev[np.argsort(-np.abs(ev))[5:]]).max() < 0.15


@pytest.mark.slow
def test_a_step_is_conservative():
    """(S5)/(S8): a convex-concave step from the search gains returns P's under which the new
    gains satisfy the exact conditions (checked in numpy), lower ISE, noise within the bound."""
    ax = S.hover_axis(SPEC)
    affs: dict = {}
    it = S.start_iterate(SEARCH, (0,), SPEC, ax, affs)
    th, P_delay, P_e, P_n = S.synthesis_step(it, affs, ax, SPEC)
    assert S.delay_rate(affs[0](th), P_delay[0]) <= SPEC.lam
    A = ax.A(th)
    assert S._gramian_margin(A, ax.c, P_e) > -1e-7 and S._gramian_margin(A, ax.u(th)[0], P_n) > -1e-7
    assert ax.w0 @ P_e @ ax.w0 >= S.fault_ise(th, ax) and S.fault_ise(th, ax) < it.ise
    assert S.torque_noise(th, ax, SPEC.noise_var) <= SPEC.torque_noise_max


def test_the_stored_certificate_rechecks(design):
    """From the stored matrices, in numpy: (C1) at every constant delay 0..30 over the 2 pi
    box (both blocks, the whole loop), spectral radius < 1 at every delay and vertex, the noise
    and objective Gramians; the bounds meet the spec (noise <= 0.45 N m, k_angle <= 150)."""
    rep = S.verify_synthesis(design)
    assert rep.ok and rep.meets_spec, str(rep)
    assert rep.delay.constant.range == (0, 30) and rep.delay.constant.rate_bound == pytest.approx(2 * np.pi)
    assert rep.delay.max_spectral_radius < 1.0
    assert design.delay.model_delay == SPEC.model_delay
    fig = DD.line_axis_figures(design.theta, SPEC.model_delay)
    assert fig["peak_deg"] == pytest.approx(design.notes["linear"]["peak_deg"], rel=1e-9)
    assert S.torque_noise(design.theta, S.hover_axis(SPEC), SPEC.noise_var) <= design.noise_bound


def test_the_synthesised_gains_against_the_search(design):
    """Known numbers: the objective (S6) of the stored gains is below the search gains' (the
    synthesis starts from them and accepts only lower values), the stored ISE bound lies above
    the exact ISE, and the spectral radius of the roll/pitch block (eigenvalues, numpy) is below
    1 at every certified constant delay 0..30 at hover and at both 2 pi rate vertices, as it is
    for the search gains; both gain sets keep the bounds (noise 0.45 N m, k_angle 150)."""
    ax = S.hover_axis(SPEC)
    ise_syn, ise_search = S.fault_ise(design.theta, ax), S.fault_ise(SEARCH, ax)
    assert ise_syn < ise_search and ise_search == pytest.approx(93.7138, abs=1e-3)
    assert ise_syn <= design.ise_bound <= 1.001 * ise_syn
    assert design.notes["journal"]["ise"][-1] == pytest.approx(ise_syn, rel=1e-9)
    for theta in (design.theta, SEARCH):
        rho = [DD.line_spectral_radius(theta, SPEC.model_delay, t, v)
               for t in range(31) for v in (-SPEC.rate_bound, 0.0, SPEC.rate_bound)]
        assert max(rho) < 1.0
        assert S.torque_noise(theta, ax, SPEC.noise_var) <= 0.45 and theta[0] <= 150.0
    assert DD.line_spectral_radius(design.theta, SPEC.model_delay, 40, 0.0) > 1.0   # a margin, not all delays


@pytest.mark.slow
def test_a_perturbed_certificate_is_refused(design):
    """A P_tau bent by a congruence I + 1e-5 N(0, 1), a decay rate quoted faster than holds, a
    P_tau missing from the file, changed gains, a noise Gramian scaled below the Gramian or a
    noise bound quoted lower than it certifies: each fails the check."""
    cert = design.delay.constant
    rng = np.random.default_rng(0)
    P = cert.P_rp[27]
    T = np.eye(P.shape[0]) + 1e-5 * rng.standard_normal(P.shape)
    lam = cert.lam_rp.copy()
    lam[12] -= 0.5 * (1.0 - lam[12])

    def with_cert(**kw):
        return dataclasses.replace(design, delay=dataclasses.replace(design.delay,
                                                                     constant=dataclasses.replace(cert, **kw)))
    bad = [with_cert(P_rp=cert.P_rp[:27] + [T @ P @ T.T] + cert.P_rp[28:]), with_cert(lam_rp=lam),
           dataclasses.replace(design, P_n=0.999 * design.P_n),
           dataclasses.replace(design, noise_bound=0.99 * design.noise_bound),
           dataclasses.replace(design, ise_bound=0.99 * design.ise_bound)]
    g = design.delay.rp
    hot = DD.AxisGains(g.k_angle, g.k_rate, g.h_angle, g.h_rate, 1.5 * g.h_fault)
    bad.append(dataclasses.replace(design, delay=dataclasses.replace(design.delay, rp=hot)))
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "d.npz"
        design.save(f)
        with np.load(f) as z:
            arrays = {k: z[k] for k in z.files if k != "cd_P_rp_9"}
        np.savez(f, **arrays)
        bad.append(S.SynthesisDesign.load(f))
    assert S.verify_synthesis(design).ok
    for i, d in enumerate(bad):
        assert not S.verify_synthesis(d).ok, i
