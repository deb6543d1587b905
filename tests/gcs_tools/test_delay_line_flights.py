"""QP_TUNING 2, the LMI loop with the delay in its model (docs/delay_design.md sec. 5), flown in
the one-process SITL (lockstep, seed 0, so the figures are reproducible to the bit):

- its reported delay margin, 30 ms (the range its gains are checked over: the linearised
  cascade's 33 ms flips the rotor-limited hover), flown at 30 ms (4.3 deg) and at 32 ms
  (5.7 deg, the oscillation no longer small; 33 ms flips: 95 deg);
- the paper's full fault in a 10 m hold: 29.2 deg / 1.07 m, no failsafe (QP_TUNING 1: 38.9 deg /
  1.5 m): better, but not issue 22's 25 deg / 1.0 m;
- the same fault in the surveillance flight: 28.6 deg / 1.10 m.
"""
from __future__ import annotations

import pytest

from autopilot import parameters as P
from autopilot.control.delay_design import predictor_delay_design
from gcs_tools.fault_delay import TUNING_1, hover_delay, hover_fault, surveillance_fault

pytestmark = pytest.mark.slow
TUNING_2 = {P.QP_TUNING: 2, P.QP_ATT_SRC: 0, P.MPC_Z_P: TUNING_1[P.MPC_Z_P]}   # the measured angles, MPC_Z_P 3.6


def test_the_reported_margin_is_flown_and_is_tight():
    margin = predictor_delay_design().h
    assert margin == 30
    at = hover_delay(0, margin, TUNING_2)
    beyond = hover_delay(0, margin + 2, TUNING_2)
    print(f"QP_TUNING 2 LMI hover: {at:.1f} deg at {margin} ms, {beyond:.1f} deg at {margin + 2} ms")
    assert at < 5.0                      # 4.3 deg
    assert beyond > 5.0                  # 5.7 deg (33 ms flips: 95 deg)


def test_the_papers_full_fault_in_a_hold():
    f = hover_fault(0, TUNING_2)
    print(f)
    assert not f.failsafe
    assert 25.0 < f.peak_tilt_deg < 31.0          # 29.2 deg: QP_TUNING 1 38.9, issue 22's target 25
    assert f.position_error_m < 1.2               # 1.07 m


def test_the_papers_full_fault_in_the_surveillance_flight():
    f = surveillance_fault("lmi", 2, params=TUNING_2)
    print(f)
    assert not f.failsafe
    assert f.peak_tilt_deg < 31.0                 # 28.6 deg
    assert f.position_error_m < 1.2               # 1.10 m
