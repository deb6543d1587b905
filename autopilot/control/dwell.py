"""The dwell time that certifies switching between a designed loop and its lean mode (issue 22).

QP_TUNING 3's inner loops fly two laws: the designed one and, while the gyro is judged noisy, the
lean one (`predictor_loop.PredictorStateFeedback.set_leaning`, `EkfLqrPredictor.set_leaning`).
Each is certified per constant delay tau in 0..30 ms (`constant_delay`, eq. (C1)): P_i > 0 with
||M_i(v)||_{P_i} < lam_i at every rate vertex, so V_i = w^T P_i w decays at least like

    V_i(k + 1) <= lam_i^2 V_i(k)                                                         (W1)

(the stored lam is of ||w||_P, the square root of V: `ConstantDelayCertificate.lam_rp`). Both
laws act on the same state w = [x; z^; u_{k-1} .. u_{k-L}] (the switch replaces the law's and
the observer's matrices in place, nothing in w jumps), so at a switch from i to j

    V_j(w) <= mu V_i(w),   mu = max over (i, j) of lambda_max(P_i^-1/2 P_j P_i^-1/2).     (W2)

With every mode held at least N steps between switches, V at the switching instants falls by
mu lam^(2N) per switch (lam = max(lam_i)), and the switched loop is exponentially stable when

    mu lam^(2N) < 1,   i.e.   N > ln(mu) / (-2 ln lam)                                    (W3)

(Morse's dwell time; Liberzon, "Switching in Systems and Control", Thm. 3.2 in discrete time).
`dwell_table` evaluates (W2)-(W3) from the stored certificates' matrices per delay and axis
(roll/pitch: P = blkdiag(P_r, P_r) in both laws, so mu is that of P_r); the loops' dwell is the
largest N over delays 0..30 and both axes, shipped as `LMI_DWELL_STEPS` and `EKF_DWELL_STEPS`
(tests/autopilot/control/test_dwell.py recomputes them). The roll/pitch and yaw blocks do not
couple in the LMI loop (0) and by ~1e-11 in the EKF-LQR's (`constant_delay.BlockMatrices`), so
the per-axis bounds are the loop's.

The stored P_i were found for each law alone (no term in their LMIs asks for a small mu), so N is
an upper bound of what the two laws need. A pair found for a small mu (offline, cvxpy + Clarabel,
bisection on mu; l_i at 30 % of each law's spectral gap above its spectral radius):

    M_i^T P_i M_i <= l_i^2 P_i (i = designed, lean),   P_l <= mu P_d,   P_d <= mu P_l    (W4)

replaces the stored pair where it was solved (`EKF_MULTIPLE`: the EKF-LQR's yaw at 30 ms, mu 5.53,
l 0.999723 / 0.996150, N 3,087 instead of 19,217). Measured (24 December 2026 certificates):

- LMI: roll/pitch N = 3,406 steps at 30 ms (mu 3.80, lam 0.999804: the designed law's slow
  decay at the edge of its box), 268-2,182 for 0..29 ms; yaw N = 671 (mu 47.1 at 14 ms).
- EKF-LQR: roll/pitch N = 0 (the lean mode leaves the block as designed, same P); yaw N =
  19,217 steps at 30 ms (mu 4.1e5, designed lam 0.999664; 3,087 with (W4)), 1,103-4,584 for
  0..29 ms: the dwell 4,584 (29 ms). (W4) for the LMI's roll/pitch at 30 ms: Clarabel found no
  solution at l_i 30, 60, 90 % of the gaps (the designed law's lam is 2.4 % of its gap above rho).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.linalg as sla

DESIGNS = Path(__file__).resolve().parent / "designs"
LMI_PAIR = (DESIGNS / "delay_tuning3.npz", DESIGNS / "delay_tuning3_lean.npz")
"""QP_TUNING 3's LMI loop: the designed law's certificate and the lean mode's."""
EKF_PAIR = (DESIGNS / "ekf_tuning3_constant.npz", DESIGNS / "ekf_tuning3_lean.npz")
"""QP_TUNING 3's EKF-LQR: the designed law's certificate and the lean mode's."""

LMI_DWELL_STEPS = 3406
"""(W3)'s dwell of QP_TUNING 3's LMI loop [steps of 1 ms]: roll/pitch at 30 ms (mu 3.801,
lam 0.999804 designed, 0.998116 lean; N > 3405.6)."""
EKF_MULTIPLE = DESIGNS / "dwell_ekf_tuning3.npz"
"""A pair (P_designed, P_lean) for the EKF-LQR's yaw at 30 ms found for a small mu (W4), with
its own lam (`multiple_row`); it replaces the stored certificates' pair there."""
EKF_DWELL_STEPS = 4584
"""(W3)'s dwell of QP_TUNING 3's EKF-LQR [steps of 1 ms]: yaw at 29 ms (the stored P; at 30 ms
the stored P gave 19,217, EKF_MULTIPLE's pair 3,087)."""


@dataclass(frozen=True)
class DwellRow:
    """(W2)-(W3) at one delay and axis: mu, the two laws' lam and the bound N (not rounded)."""

    delay: int
    axis: str
    mu: float
    lam_designed: float
    lam_lean: float

    @property
    def lam(self) -> float:
        return max(self.lam_designed, self.lam_lean)

    @property
    def bound(self) -> float:
        """ln(mu) / (-2 ln lam): the dwell must exceed it (inf when lam >= 1)."""
        if not self.lam < 1.0:
            return np.inf
        if self.mu <= 1.0 + 1e-9:          # one P for both laws (round-off above 1): any switching
            return 0.0
        return max(0.0, float(np.log(self.mu) / (-2.0 * np.log(self.lam))))

    @property
    def steps(self) -> int:
        """The smallest whole number of steps N with mu lam^(2N) < 1."""
        b = self.bound
        return int(np.floor(b)) + 1 if b > 0 else 0


def switch_gain(P_a: np.ndarray, P_b: np.ndarray) -> float:
    """mu of (W2): the largest generalised eigenvalue of (P_a, P_b) and of (P_b, P_a)."""
    P_a, P_b = 0.5 * (P_a + P_a.T), 0.5 * (P_b + P_b.T)
    return float(max(sla.eigh(P_a, P_b, eigvals_only=True).max(), sla.eigh(P_b, P_a, eigvals_only=True).max()))


def multiple_row(path: Path) -> tuple[DwellRow, np.ndarray, np.ndarray]:
    """(row, P_designed, P_lean) of a stored (W4) pair (its delay, axis, mu and lam)."""
    with np.load(path) as f:
        Pd, Pl = np.array(f["P_designed"]), np.array(f["P_lean"])
        return (DwellRow(int(f["delay"]), str(f["axis"]), switch_gain(Pd, Pl), float(f["lam_designed"]),
                         float(f["lam_lean"])), Pd, Pl)


def dwell_table(designed: Path, lean: Path, multiple: Path | None = None) -> list[DwellRow]:
    """(W2)-(W3) per stored delay and axis from the two certificates' P and lam (the npz files'
    cd_* arrays), the row of a (W4) pair `multiple` in place of theirs (its P checked against the
    loops by test_dwell.py); ValueError when their delays or state sizes differ."""
    rows = _stored_rows(designed, lean)
    if multiple is not None:
        m = multiple_row(multiple)[0]
        rows = [m if (r.delay, r.axis) == (m.delay, m.axis) else r for r in rows]
    return rows


def _stored_rows(designed: Path, lean: Path) -> list[DwellRow]:
    with np.load(designed) as a, np.load(lean) as b:
        if not np.array_equal(a["cd_delays"], b["cd_delays"]) or not np.array_equal(a["cd_line"], b["cd_line"]):
            raise ValueError("the two certificates are of other delays or lines")
        rows = []
        for i, tau in enumerate(a["cd_delays"]):
            for axis in ("rp", "yaw"):
                Pa, Pb = a[f"cd_P_{axis}_{tau}"], b[f"cd_P_{axis}_{tau}"]
                if Pa.shape != Pb.shape:
                    raise ValueError(f"the {axis} states differ at delay {tau}")
                rows.append(DwellRow(int(tau), axis, switch_gain(Pa, Pb),
                                     float(a[f"cd_lam_{axis}"][i]), float(b[f"cd_lam_{axis}"][i])))
    return rows


def dwell_steps(designed: Path, lean: Path, multiple: Path | None = None) -> int:
    """The loop's dwell: the largest (W3) over delays and axes [steps]."""
    return max(r.steps for r in dwell_table(designed, lean, multiple))


class LeanHold:
    """The dwell enforced: a lean mode entered or left at step k is kept until step k + dwell
    (`ControllerAssembly.fly_leaning`, on the simulation's steps: the core reads no clock).
    The first switch is free (the designed law has flown since the loop was built)."""

    def __init__(self, dwell: int):
        self.dwell = int(dwell)
        self.since: int | None = None
        """The step of the last switch (None: none yet)."""

    def __call__(self, want: bool, on: bool, step: int) -> bool:
        """The mode to fly at `step`: `want` (the verdict) unless that is a switch within the
        dwell of the last one, then `on` (the mode flown)."""
        if want == on:
            return on
        if self.since is not None and step - self.since < self.dwell:
            return on
        self.since = int(step)
        return want

    def reset(self) -> None:
        """Forget the last switch (the loop reseeded: a new start)."""
        self.since = None


def _main() -> None:
    for name, pair, shipped in (("LMI", LMI_PAIR + (None,), LMI_DWELL_STEPS),
                                ("EKF-LQR", EKF_PAIR + (EKF_MULTIPLE,), EKF_DWELL_STEPS)):
        rows = dwell_table(*pair)
        for axis in ("rp", "yaw"):
            worst = max((r for r in rows if r.axis == axis), key=lambda r: r.bound)
            print(f"{name} {axis}: N {worst.steps} steps at {worst.delay} ms (mu {worst.mu:.4g}, "
                  f"lam {worst.lam_designed:.6f} / {worst.lam_lean:.6f})")
        print(f"{name}: dwell {max(r.steps for r in rows)} steps (shipped {shipped})")


if __name__ == "__main__":
    _main()
