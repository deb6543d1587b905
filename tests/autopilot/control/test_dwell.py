"""The dwell time that certifies the switch between QP_TUNING 3's designed loops and their lean
modes (`autopilot.control.dwell`, issue 22): recomputed from the stored certificates' matrices and
the stored (W5) pairs, each pair re-checked in numpy on both laws rebuilt from the code."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from autopilot.control import dwell

GARBAGE_STEPS = 3000
"""PX4's GARBAGE window (3 s) in steps of 1 ms: the dwells fit inside it."""


@pytest.mark.parametrize("loop, shipped", [pytest.param("lmi", dwell.LMI_DWELL_STEPS, id="lmi"),
                                           pytest.param("ekf", dwell.EKF_DWELL_STEPS, id="ekf_lqr")])
def test_the_shipped_dwell_is_not_below_the_bound_of_the_stored_certificates(loop, shipped):
    rows = dwell.loop_table(loop)
    assert {r.delay for r in rows} == set(range(31))                 # delays 0..30 ms, both axes
    assert len(rows) == 62
    assert all(r.lam < 1.0 and r.mu >= 1.0 - 1e-9 for r in rows)
    need = max(r.steps for r in rows)
    assert shipped >= need
    worst = max(rows, key=lambda r: r.bound)
    assert worst.mu * worst.lam ** (2 * shipped) < 1.0                 # (W3) at the shipped dwell
    assert worst.mu * worst.lam ** (2 * (need - 1)) >= 1.0             # and the bound is tight
    assert shipped <= GARBAGE_STEPS


def test_the_dwell_figures():
    """The stored certificates' pairs (W2)-(W3) and the (W5) pairs that replace them."""
    lmi, ekf = dwell.loop_table("lmi", None), dwell.loop_table("ekf", None)
    by = {(name, r.axis, r.delay): r for name, rows in (("lmi", lmi), ("ekf", ekf)) for r in rows}
    assert by["lmi", "rp", 30].steps == 3406 and by["lmi", "rp", 30].mu == pytest.approx(3.801, abs=1e-3)
    assert by["lmi", "rp", 29].steps == 2182
    assert max(r.steps for r in lmi if r.axis == "yaw") == 671
    assert max(r.steps for r in ekf if r.axis == "rp") == 0           # the lean mode keeps the block
    assert by["ekf", "yaw", 30].steps == 19217 and by["ekf", "yaw", 29].steps == 4584
    assert by["ekf", "yaw", 28].steps == 2413
    pairs = {(p.loop, p.row.axis, p.row.delay): p for p in dwell.stored_pairs()}
    assert set(pairs) == {(loop, axis, tau) for (loop, axis, tau), r in by.items() if r.steps > dwell.FIT_THRESHOLD}
    got = {k: (p.row.steps, round(p.row.mu, 3)) for k, p in pairs.items()}
    assert got == FITTED, got
    lmi, ekf = dwell.loop_table("lmi"), dwell.loop_table("ekf")
    assert max(r.steps for r in lmi) == dwell.LMI_DWELL_STEPS == LMI_STEPS
    assert max(r.steps for r in ekf) == dwell.EKF_DWELL_STEPS == EKF_STEPS


FITTED = {("lmi", "rp", 29): (882, 1.643), ("lmi", "rp", 30): (1397, 1.729), ("ekf", "yaw", 28): (1123, 192.997),
          ("ekf", "yaw", 29): (678, 5.68), ("ekf", "yaw", 30): (2188, 4.354)}
"""(loop, axis, delay) -> ((W3)'s N, mu) of the stored (W5) pairs (stored pairs: 2,182, 3,406,
2,413, 4,584, 19,217)."""
LMI_STEPS, EKF_STEPS = 1686, 2188
"""The loops' dwells: the LMI's roll/pitch at 28 ms (a stored pair), the EKF-LQR's yaw at 30 ms."""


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


@pytest.fixture(scope="module")
def loops():
    return {loop: dwell.loop_blocks(loop) for loop in dwell.LOOPS}


def test_the_stored_pairs_certify_both_laws(loops):
    """Each (W5) pair, in numpy on the designed and the lean loop rebuilt from the code at its
    delay and the rate vertices -r, 0, +r: ||M_i||_{P_i} < lam_i, P_i > 0; a kept matrix is the
    stored certificate's, a fitted one quoted at the slower law's lam (no lam above it)."""
    pairs = dwell.stored_pairs()
    assert pairs
    for p in pairs:
        bd, bl, rate = loops[p.loop]
        m = dwell.pair_margin(p, bd, bl, rate[p.row.delay])
        assert 0.0 < m < 1e-4, (p.loop, p.row.axis, p.row.delay, m)
        stored = {r.delay: r for r in dwell.loop_table(p.loop, None) if r.axis == p.row.axis}[p.row.delay]
        assert p.row.lam == pytest.approx(stored.lam, abs=1e-12)       # the bound's lam: the stored one
        assert p.row.mu == pytest.approx(dwell.switch_gain(p.P_lean, p.P_designed))
        assert p.row.steps < stored.steps
        key = f"cd_P_{p.row.axis}_{p.row.delay}"
        with np.load(dwell.LOOPS[p.loop][0]) as a, np.load(dwell.LOOPS[p.loop][1]) as b:
            designed, lean = {key: np.array(a[key])}, {key: np.array(b[key])}
        if p.method == "forward":                                      # the designed law's stored P kept
            assert np.array_equal(p.P_designed, designed[key]) and p.row.lam_designed == stored.lam_designed
        assert p.method in ("forward", "reverse", "alternating")
        assert p.method != "reverse" or np.array_equal(p.P_lean, lean[key])


def test_a_perturbed_pair_fails_its_check(loops):
    """The check is not vacuous: a pair's lean P moved by 1 % (a fixed symmetric direction), its
    lam quoted 1e-5 lower, or the designed law's P used for the lean law: each fails."""
    p = max(dwell.stored_pairs(), key=lambda p: p.row.bound)
    bd, bl, rate = loops[p.loop]
    r = rate[p.row.delay]
    rng = np.random.default_rng(0)
    n = p.P_lean.shape[0]
    S = rng.standard_normal((n, n))
    S = 0.5 * (S + S.T) / np.linalg.norm(S, 2)
    moved = np.linalg.cholesky(p.P_lean) @ (np.eye(n) + 0.01 * S) @ np.linalg.cholesky(p.P_lean).T
    for bad in (dataclasses.replace(p, P_lean=moved),
                dataclasses.replace(p, row=dataclasses.replace(p.row, lam_lean=p.row.lam_lean - 1e-5)),
                dataclasses.replace(p, P_lean=p.P_designed)):
        assert dwell.pair_margin(bad, bd, bl, r) < 0
    assert dwell.pair_margin(p, bd, bl, r) > 0
