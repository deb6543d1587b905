"""Issue 22's fault tilt against the angle noise (docs/fault_tilt.md), flown in the one-process
SITL in lockstep (seed 0: the figures are reproducible to the bit):

- the noise is what flips gain set B's 30 ms hover: with the paper's white angle noise (0.34 deg
  std) it flips (94.5 deg), at 0.05 deg it holds (5.1), at 0.03 deg 4.4; noise-free 4.3 and it
  flips at 31 ms (its linear hover margin is 32 ms): the fault tilt (23.7-23.9 deg) does not
  depend on the noise;
- the vehicle's complementary filter (QP_ATT_SRC 1, QP_ATT_TAU 0.5 s) on the paper's noise flies
  B's 30 ms hover as the 0.03 deg noise does (4.4 deg); with QP_ATT_TAU 0.1 s B flips (the
  filter's noise is low-passed at 10 rad/s, not below the loop's 5 Hz resonance);
- TUNING_3 (QP_TUNING 3 on the filter, MPC_Z_P 5): the paper's full fault (rotors unlimited) in
  a 10 m hold LMI 24.1 deg / 0.85 m, EKF-LQR 24.8 / 0.84; in the surveillance flight LMI 23.6 /
  0.88, EKF-LQR 23.8 / 0.87; no failsafe; the margin 30 ms flown (LMI 2.1 deg, EKF-LQR 2.0) and
  flipped at 33 ms (the EKF-LQR already at 31);
- QP_TUNING 3's LMI loop without the filter, on the paper's noise: 5.6 deg at 30 ms, flipped at 31;
- over the noise draws of seeds 0..9 the 30 ms hover of TUNING_3 stays under 5 deg (LMI worst
  4.9, EKF-LQR 2.1), QP_TUNING 2's on the measured angles does not (LMI 7.3 at seed 9, its
  EKF-LQR 6.65 at seed 8; seed 5 flipped it, 92.0 deg, until the loops were held on the ground
  from the land detector's ground-contact condition in session 18, which moved the take-off a
  little: 6.2 deg now, a marginal hover), on the filter it does (2.4, 1.7).
"""
from __future__ import annotations

import pytest

from autopilot import parameters as P
from gcs_tools.fault_delay import (
    GAIN_SET_B,
    TUNING_2,
    TUNING_3,
    hover_delay,
    hover_fault,
    lmi_gains,
    noise_of,
    surveillance_fault,
)

pytestmark = pytest.mark.slow    # a few seconds of flights a case after half a minute of compiling
FILTER_05 = {**TUNING_2, P.QP_ATT_SRC: 1, P.QP_ATT_TAU: 0.5}


@pytest.mark.parametrize("std, lo, hi", [(0.34, 45.0, 180.0), (0.05, 4.8, 5.4), (0.03, 4.1, 4.7), (0.0, 4.0, 4.6)])
def test_the_angle_noise_is_what_flips_gain_set_b_at_30_ms(std, lo, hi):
    tilt = hover_delay(0, 30, TUNING_2, plant=noise_of(std), inner=lmi_gains(GAIN_SET_B))
    print(f"B, {std} deg: {tilt:.1f} deg at 30 ms")
    assert lo < tilt < hi


def test_gain_set_b_flips_at_31_ms_without_noise_and_its_fault_tilt_does_not_depend_on_it():
    assert hover_delay(0, 31, TUNING_2, plant=noise_of(0.0), inner=lmi_gains(GAIN_SET_B)) > 45.0
    tilts = [hover_fault(0, TUNING_2, plant=noise_of(s), inner=lmi_gains(GAIN_SET_B)).peak_tilt_deg
             for s in (0.34, 0.0)]
    print(tilts)                                   # 23.9, 23.7
    assert 23.5 < min(tilts) and max(tilts) < 24.1


@pytest.mark.parametrize("tau, lo, hi", [(0.5, 4.1, 4.7), (0.1, 45.0, 180.0)])
def test_the_filter_flies_gain_set_b_as_low_noise_does(tau, lo, hi):
    params = {**TUNING_2, P.QP_ATT_SRC: 1, P.QP_ATT_TAU: tau}
    tilt = hover_delay(0, 30, params, inner=lmi_gains(GAIN_SET_B))
    print(f"B, filter {tau} s: {tilt:.1f} deg at 30 ms")
    assert lo < tilt < hi


FAULT = {                  # controller: (hold tilt, hold error, surveillance tilt, error) as measured
    "lmi": (24.1, 0.85, 23.6, 0.88),
    "ekf_lqr": (24.8, 0.84, 23.8, 0.87),
}


@pytest.mark.parametrize("ctrl, kind", [(0, "lmi"), (1, "ekf_lqr")])
def test_tuning_3_meets_the_fault_targets_in_a_hold(ctrl, kind):
    f = hover_fault(ctrl, TUNING_3)
    print(kind, f)
    tilt, err, _, _ = FAULT[kind]
    assert not f.failsafe
    assert f.peak_tilt_deg == pytest.approx(tilt, abs=0.2) and f.peak_tilt_deg <= 25.0
    assert f.position_error_m == pytest.approx(err, abs=0.02) and f.position_error_m <= 1.0


@pytest.mark.parametrize("kind", ["lmi", "ekf_lqr"])
def test_tuning_3_meets_the_fault_targets_in_the_surveillance_flight(kind):
    f = surveillance_fault(kind, 3, params=TUNING_3)
    print(kind, f)
    _, _, tilt, err = FAULT[kind]
    assert not f.failsafe
    assert f.peak_tilt_deg == pytest.approx(tilt, abs=0.2) and f.peak_tilt_deg <= 25.0
    assert f.position_error_m == pytest.approx(err, abs=0.02) and f.position_error_m <= 1.0


# TUNING_3's 30 ms hovers since its navigation output spreads the GNSS fixes' horizontal
# corrections (`Navigation.smooths_output`, session 19): 1.1 / 1.1 deg (were 2.1 / 2.0), ten
# draws' worst 1.24 / 1.19 (were 4.9 / 2.1), on the measured angles 7.5 (was 5.0-6.2); 33 ms
# still flips.
@pytest.mark.parametrize("ctrl, at_30", [(0, 1.1), (1, 1.1)])
def test_tuning_3_flies_its_30_ms_margin_and_flips_beyond(ctrl, at_30):
    at = hover_delay(ctrl, 30, TUNING_3)
    beyond = hover_delay(ctrl, 33, TUNING_3)
    print(f"QP_CTRL {ctrl}: {at:.1f} deg at 30 ms, {beyond:.1f} at 33 ms")
    assert at == pytest.approx(at_30, abs=0.3) and at < 5.0
    assert beyond > 45.0


def test_tuning_3_needs_the_filter_for_its_margin():
    params = {**TUNING_3, P.QP_ATT_SRC: 0}
    at, beyond = hover_delay(0, 30, params), hover_delay(0, 31, params)
    print(f"QP_TUNING 3 on the measured angles: {at:.1f} deg at 30 ms, {beyond:.1f} at 31")
    assert 7.0 < at < 8.0
    assert beyond > 45.0


@pytest.mark.parametrize("params, ctrl, worst_lo, worst_hi", [
    (TUNING_3, 0, 1.0, 1.5), (TUNING_3, 1, 1.0, 1.5),
    (TUNING_2, 0, 7.0, 7.6), (TUNING_2, 1, 6.4, 6.9),
    (FILTER_05, 0, 2.1, 2.7), (FILTER_05, 1, 1.4, 2.0)])
def test_the_30_ms_hover_over_ten_noise_draws(params, ctrl, worst_lo, worst_hi):
    tilts = [hover_delay(ctrl, 30, params, seed=seed) for seed in range(10)]
    print([round(t, 1) for t in tilts])
    assert worst_lo < max(tilts) < worst_hi
