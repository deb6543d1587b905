"""The dwell time that certifies the switch between QP_TUNING 3's designed loops and their lean
modes (`autopilot.control.dwell`, issue 22): recomputed from the stored certificates' matrices."""
from __future__ import annotations

import numpy as np
import pytest

from autopilot.control import dwell


@pytest.mark.parametrize("pair, shipped", [
    pytest.param(dwell.LMI_PAIR + (None,), dwell.LMI_DWELL_STEPS, id="lmi"),
    pytest.param(dwell.EKF_PAIR + (dwell.EKF_MULTIPLE,), dwell.EKF_DWELL_STEPS, id="ekf_lqr")])
def test_the_shipped_dwell_is_not_below_the_bound_of_the_stored_certificates(pair, shipped):
    rows = dwell.dwell_table(*pair)
    assert {r.delay for r in rows} == set(range(31))                 # delays 0..30 ms, both axes
    assert all(r.lam < 1.0 and r.mu >= 1.0 - 1e-9 for r in rows)
    need = dwell.dwell_steps(*pair)
    assert shipped >= need
    worst = max(rows, key=lambda r: r.bound)
    assert worst.mu * worst.lam ** (2 * shipped) < 1.0                 # (W3) at the shipped dwell
    assert worst.mu * worst.lam ** (2 * (need - 1)) >= 1.0             # and the bound is tight


def test_the_dwell_figures():
    lmi, ekf = dwell.dwell_table(*dwell.LMI_PAIR), dwell.dwell_table(*dwell.EKF_PAIR, dwell.EKF_MULTIPLE)
    by = {(name, r.axis, r.delay): r for name, rows in (("lmi", lmi), ("ekf", ekf)) for r in rows}
    assert by["lmi", "rp", 30].steps == 3406 and by["lmi", "rp", 30].mu == pytest.approx(3.801, abs=1e-3)
    assert max(r.steps for r in lmi if r.axis == "yaw") == 671
    assert max(r.steps for r in ekf if r.axis == "rp") == 0           # the lean mode keeps the block
    assert by["ekf", "yaw", 30].steps == 3087                         # the (W4) pair (stored P: 19,217)
    assert dwell.dwell_table(*dwell.EKF_PAIR)[-1].steps == 19217
    assert max(r.steps for r in ekf if r.axis == "yaw" and r.delay < 30) == 4584


def test_one_lyapunov_matrix_for_both_laws_switches_freely():
    P = np.diag([1.0, 2.0, 3.0])
    assert dwell.switch_gain(P, P) == pytest.approx(1.0)
    assert dwell.DwellRow(0, "rp", dwell.switch_gain(P, P), 0.99, 0.98).steps == 0
    assert dwell.switch_gain(P, 2.0 * P) == pytest.approx(2.0)
    row = dwell.DwellRow(0, "rp", 2.0, 0.99, 0.98)                   # ln 2 / (-2 ln 0.99) = 34.5
    assert row.steps == 35


def test_the_hold_keeps_a_switched_mode_for_the_dwell():
    hold = dwell.LeanHold(100)
    on, flown = False, []
    # the onset's chatter, a verdict every 10 steps: on, off, on, off, on, then on for good
    for step, want in zip(range(1000, 1200, 10), [1, 0, 1, 0, 1] + [1] * 15):
        on = hold(bool(want), on, step)
        flown.append(on)
    assert all(flown)                                                # entered at 1000, held
    assert hold.since == 1000
    assert hold(False, True, 1099) is True and hold(False, True, 1100) is False   # left at the dwell
    assert hold(True, False, 1150) is False and hold(True, False, 1200) is True   # re-entered after it
    assert dwell.LeanHold(0)(True, False, 5) is True                 # no dwell: the verdict flies


def test_the_multiple_lyapunov_pair_certifies_both_yaw_laws():
    """(W4)'s stored pair, checked in numpy on the EKF-LQR's designed and lean loops at its delay
    (the yaw block has no rate in it; checked at 0 and +-pi anyway): ||M_i||_{P_i} < l_i."""
    from autopilot.control.constant_delay import p_norm
    from autopilot.control.ekf_predictor import tuning3_ekf_lqr, tuning3_ekf_lqr_lean
    row, Pd, Pl = dwell.multiple_row(dwell.EKF_MULTIPLE)
    assert (row.delay, row.axis) == (30, "yaw")
    for build, P, lam in ((tuning3_ekf_lqr, Pd, row.lam_designed), (tuning3_ekf_lqr_lean, Pl, row.lam_lean)):
        blocks = build(prefilter=True).line_blocks()
        assert max(p_norm(blocks(row.delay, v)[1], P) for v in (-np.pi, 0.0, np.pi)) < lam
    assert row.mu == pytest.approx(5.526, abs=1e-3) and row.steps == 3087
