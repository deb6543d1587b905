"""The linearised cascade against the nonlinear closed loop, and its verdicts."""
import numpy as np
import pytest

from autopilot.attitude_model import AttitudeModel
from autopilot.cascade import cascade_matrices, check_cascade
from autopilot.flight_controller import FlightController
from autopilot.inner_loop import ObserverStateFeedback
from autopilot.outer_loop import PAPER_GAINS, OuterGains
from gcs_tools.simulate import simulate
from sitl.plant import Plant, PlantConfig

MODEL = AttitudeModel.from_params()


def reference_inner():
    """Per-axis gains near method.md section 7's certified design (a fixture, not shipped)."""
    K = np.zeros((3, 6))
    K[0, :2] = K[1, 2:4] = [54.25, 3.315]
    K[2, 4:] = [14.06, 0.478]
    H = np.zeros((9, 3))
    H[0:2, 0] = H[2:4, 1] = [0.2048, 8.766]
    H[4:6, 2] = [0.1465, 1.588]
    H[6, 0] = H[7, 1] = 0.9366
    H[8, 2] = 0.7734
    return ObserverStateFeedback(K, H, MODEL)


def test_linear_cascade_predicts_nonlinear_flight():
    gains = OuterGains(40.0, 3.0, 0.5)
    inner = reference_inner()
    offset = np.array([0.02, -0.03, 0.01])
    fc = FlightController(inner, gains)
    fc.hold(offset)
    plant = Plant(config=PlantConfig(angle_noise_var=0.0))
    n_outer = 300
    log = simulate(plant, fc, 10 * n_outer)

    O, S = cascade_matrices(reference_inner().linearization(), inner.K, gains, MODEL)
    period = np.linalg.matrix_power(S, 10) @ O
    X = np.zeros(O.shape[0])
    X[6:9] = -offset  # position deviation from the held reference
    predicted = np.empty((n_outer, 3))
    for j in range(n_outer):
        predicted[j] = X[6:9]
        X = period @ X
    flown = log.state[::10, 0:3] - offset
    # Deviations of centimetres; the linearisation error is second order (about 8e-5 m here),
    # a wrong sign or gain in the model would show at the scale of the offset.
    assert np.abs(flown).max() > 0.01
    np.testing.assert_allclose(flown, predicted, atol=2e-4 * np.abs(offset).max() / 0.03)


def test_paper_gains_flagged_unstable_with_stiff_inner_loop():
    inner = reference_inner()
    lin = inner.linearization()
    for name in ("lmi_surveillance", "lmi_lemniscate", "ekf_lqr_surveillance"):
        report = check_cascade(lin, inner.K, PAPER_GAINS[name])
        assert report.verdict == "unstable", name
        assert report.spectral_radius > 1.0
        assert "retune" in report.describe()


def test_rule_of_thumb_bound_and_stable_verdict():
    inner = reference_inner()
    report = check_cascade(inner.linearization(), inner.K, OuterGains(40.0, 3.0, 0.5))
    assert report.verdict == "stable"
    assert report.rule_of_thumb_bound == pytest.approx(240.0)
    assert report.K_angle[0] == pytest.approx(54.25)
    assert 0.0 < report.slowest_decay_rate
    assert report.spectral_radius == pytest.approx(np.exp(-0.01 * report.slowest_decay_rate), rel=1e-9)


def test_unstable_gains_diverge_in_flight():
    # The verdict is not only algebra: the flight with flagged gains grows without bound.
    inner = reference_inner()
    gains = PAPER_GAINS["lmi_surveillance"]
    fc = FlightController(inner, gains)
    fc.hold((0.1, 0.0, 0.0))
    log = simulate(Plant(config=PlantConfig(angle_noise_var=0.0)), fc, 20000)
    early = np.abs(log.state[:2000, 0] - 0.1).max()
    late = np.abs(log.state[-2000:, 0] - 0.1).max() if not log.diverged else np.inf
    assert log.diverged or late > 10 * early
