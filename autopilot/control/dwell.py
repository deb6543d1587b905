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
an upper bound of what the two laws need. Since (W3) takes lam = max(lam_i), the faster law may
be certified at the slower one's lam at no cost to N: keep one law's stored P (it certifies its
stored lam) and fit the other's at l = lam - FIT_MARGIN for the smallest mu against it (W5,
`fit_lyapunov`, cvxpy + Clarabel, offline). In the coordinates where the kept P is I (P = C C^T,
w' = C^T w, M' = C^T M C^-T: well conditioned, where the stored P have condition numbers 1e6-3e9)
it is the linear SDP

    minimise a   s.t.   M'(v)^T Q M'(v) <= l^2 Q - eps I at the rate vertex,   I <= Q <= a I      (W5)

and Q scaled by a^-1/2 gives mu = sqrt(a) (roll/pitch: Q = blkdiag(Q_r, Q_r), one vertex, as
`constant_delay`'s symmetry argument). `fit_pair` tries the lean P fitted to the designed one's
(forward) and the reverse, keeps the better, then refits the two in turn (each step convex, the
other P feasible in it, so mu does not rise but for the solver's accuracy) while N is above
FIT_THRESHOLD and falls by >= 1 % a round. Every pair is re-checked in numpy, not on the
solver's word (`pair_margin`: ||M_i(v)||_{P_i} < lam_i at psi_dot = -r, 0, +r on the loops
rebuilt from the code; mu from the generalised eigenvalues), and stored (PAIRS_FILE) for each
(loop, delay, axis) whose stored pair needs more than FIT_THRESHOLD steps; `loop_table` puts
them in place of the stored certificates' rows. The joint form (both P free, P_l <= mu P_d <=
mu^2 P_l, bisection on mu, session 22's (W4)) found nothing for the LMI's roll/pitch at 30 ms
(Clarabel, the designed lam 2.4 % of its gap above rho).

Measured (the 24 December 2026 certificates; the pairs of 25 December, ``python -m
autopilot.control.dwell --fit``: 947 s at load 7-10 on 2 cores):

- LMI: the stored pairs' roll/pitch N = 3,406 steps at 30 ms (mu 3.80, lam 0.999804: the designed
  law's slow decay at the edge of its box), 2,182 at 29, 268-1,686 for 0..28 ms; (W5) forward
  (P_designed kept) at 29 ms mu 1.643, N 882 and at 30 ms mu 1.729, N 1,397 (the reverse found
  nothing); yaw N = 671 (mu 47.1 at 14 ms). The dwell: 1,686 steps (roll/pitch at 28 ms, the
  stored pair: mu 3.246, lam 0.999651 / 0.998182).
- EKF-LQR: roll/pitch N = 0 (the lean mode leaves the block as designed, same P); yaw: the stored
  pairs' N = 19,217 at 30 ms (mu 4.1e5, designed lam 0.999664), 4,584 at 29, 2,413 at 28,
  1,103-1,561 for 0..27 ms; (W5) at 28 ms forward mu 193, N 1,123; at 29 ms one alternating
  round mu 5.68, N 678; at 30 ms five rounds mu 4.354, N 2,188 (forward alone 8,741; session
  22's (W4) pair 3,087 at a designed lam 0.999723). The dwell: 2,188 steps (yaw at 30 ms).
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

LMI_DWELL_STEPS = 1686
"""(W3)'s dwell of QP_TUNING 3's LMI loop [steps of 1 ms]: roll/pitch at 28 ms, the stored pair
(mu 3.246, lam 0.999651 designed, 0.998182 lean; N > 1685.4); 30 ms's (W5) pair 1,397."""
EKF_DWELL_STEPS = 2188
"""(W3)'s dwell of QP_TUNING 3's EKF-LQR [steps of 1 ms]: yaw at 30 ms, the (W5) pair (mu 4.354,
lam 0.999664 both; N > 2187.1)."""
PAIRS_FILE = DESIGNS / "dwell_tuning3.npz"
"""Pairs (P_designed, P_lean) found for a small mu (W5) per (loop, delay, axis) where the stored
certificates' pair needs more than FIT_THRESHOLD steps, with their lam (`stored_pairs`); each
replaces the stored certificates' pair there. Made by ``python -m autopilot.control.dwell --fit``."""
FIT_THRESHOLD = 2000
"""Rows of (W3) above this many steps get a fitted pair (`fit_pairs`) [steps]."""
FIT_MARGIN = 2e-6
"""The fitted decay l sits this far below the quoted lam (the numpy check's margin)."""
LOOPS = {"lmi": LMI_PAIR, "ekf": EKF_PAIR}
"""The loops' (designed, lean) certificate files by the pairs file's loop name."""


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


@dataclass(frozen=True)
class StoredPair:
    """A (W5) pair of one loop at one delay and axis: its row (mu from the matrices) and P_i
    (roll/pitch: P_r of P = blkdiag(P_r, P_r), `constant_delay.full_P`; yaw: the yaw block's)."""

    loop: str
    row: DwellRow
    P_designed: np.ndarray
    P_lean: np.ndarray
    method: str = ""


def stored_pairs(path: Path = PAIRS_FILE) -> list[StoredPair]:
    """The (W5) pairs of the file at path (`save_pairs`), mu recomputed from the matrices."""
    with np.load(path, allow_pickle=False) as f:
        out = []
        for i, (loop, tau, axis) in enumerate(zip(f["loop"], f["delay"], f["axis"])):
            Pd, Pl = np.array(f[f"P_designed_{i}"]), np.array(f[f"P_lean_{i}"])
            out.append(StoredPair(str(loop), DwellRow(int(tau), str(axis), switch_gain(Pd, Pl),
                                                      float(f["lam_designed"][i]), float(f["lam_lean"][i])),
                                  Pd, Pl, str(f["method"][i])))
    return out


def save_pairs(pairs: list[StoredPair], path: Path = PAIRS_FILE) -> None:
    """Write the pairs (`stored_pairs` reads them back)."""
    arrays = {"loop": np.array([p.loop for p in pairs]), "delay": np.array([p.row.delay for p in pairs], np.int64),
              "axis": np.array([p.row.axis for p in pairs]), "method": np.array([p.method for p in pairs]),
              "lam_designed": np.array([p.row.lam_designed for p in pairs]),
              "lam_lean": np.array([p.row.lam_lean for p in pairs])}
    for i, p in enumerate(pairs):
        arrays[f"P_designed_{i}"], arrays[f"P_lean_{i}"] = p.P_designed, p.P_lean
    np.savez(path, **arrays)


def dwell_table(designed: Path, lean: Path, pairs=()) -> list[DwellRow]:
    """(W2)-(W3) per stored delay and axis from the two certificates' P and lam (the npz files'
    cd_* arrays), the rows `pairs` (DwellRow of (W5) pairs, checked against the loops by
    `pair_margin`) in place of theirs; ValueError when their delays or state sizes differ."""
    rows = _stored_rows(designed, lean)
    by = {(m.delay, m.axis): m for m in pairs}
    return [by.get((r.delay, r.axis), r) for r in rows]


def loop_table(loop: str, path: Path | None = PAIRS_FILE) -> list[DwellRow]:
    """`dwell_table` of a loop ("lmi", "ekf") with its stored (W5) pairs (None: without)."""
    pairs = [] if path is None else [p.row for p in stored_pairs(path) if p.loop == loop]
    return dwell_table(*LOOPS[loop], pairs)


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


def dwell_steps(designed: Path, lean: Path, pairs=()) -> int:
    """The loop's dwell: the largest (W3) over delays and axes [steps]."""
    return max(r.steps for r in dwell_table(designed, lean, pairs))


# --------------------------------------------------------------------------------------------
# (W5): pairs for a small mu, and their check in numpy
# --------------------------------------------------------------------------------------------
def loop_blocks(loop: str):
    """(blocks of the designed law, blocks of the lean law, rate bound per delay [rad/s]) of a
    loop ("lmi", "ekf"): `constant_delay.BlockMatrices` rebuilt from the code's gains (the LMI's
    from the two design files, which `delay_design.verify_tuning3_lean` ties to the code's lean law)."""
    if loop == "lmi":
        from autopilot.control.attitude_model import AttitudeModel
        from autopilot.control.delay_design import line_blocks, tuning3_delay_design, tuning3_lean_design

        def blocks(design):
            K, H = design.gains()
            return line_blocks(K, H, design.model_delay, AttitudeModel.from_params(design.Ts))
        bd, bl = blocks(tuning3_delay_design()), blocks(tuning3_lean_design())
    elif loop == "ekf":
        from autopilot.control.ekf_predictor import tuning3_ekf_lqr, tuning3_ekf_lqr_lean
        bd, bl = tuning3_ekf_lqr(prefilter=True).line_blocks(), tuning3_ekf_lqr_lean(prefilter=True).line_blocks()
    else:
        raise ValueError(f"no loop {loop!r}")
    with np.load(LOOPS[loop][0]) as a, np.load(LOOPS[loop][1]) as b:
        rate = {int(t): min(float(x), float(y))
                for t, x, y in zip(a["cd_delays"], a["cd_rate_bound"], b["cd_rate_bound"])}
    return bd, bl, rate


def _vertex_blocks(blocks, tau: int, axis: str, rate: float) -> list[np.ndarray]:
    """The axis's block at psi_dot = -rate, 0, +rate (the yaw block has no rate: the same three)."""
    k = 0 if axis == "rp" else 1
    return [blocks(int(tau), v)[k] for v in (-rate, 0.0, rate)]


def _full(P: np.ndarray, axis: str, n: int) -> np.ndarray:
    """The axis block's P from a stored one (roll/pitch: blkdiag(P_r, P_r) in the block's order)."""
    from autopilot.control.constant_delay import full_P
    if axis == "rp":
        return full_P(0.5 * (P + P.T), (n - 10) // 2)
    return 0.5 * (P + P.T)


def pair_margin(pair: StoredPair, blocks_designed, blocks_lean, rate: float) -> float:
    """min over both laws of lam_i - max_v ||M_i(v)||_{P_i} at psi_dot = -rate, 0, +rate, in
    numpy on the axis's block rebuilt by `blocks_*` (> 0: (W1) holds for both with the quoted
    lam; -inf when a P is not positive definite or of the wrong size, or a lam not below 1)."""
    from autopilot.control.constant_delay import p_norm
    r = pair.row
    out = np.inf
    for blocks, P, lam in ((blocks_designed, pair.P_designed, r.lam_designed), (blocks_lean, pair.P_lean, r.lam_lean)):
        Ms = _vertex_blocks(blocks, r.delay, r.axis, rate)
        n = Ms[0].shape[0]
        if not (lam < 1.0 and np.all(np.isfinite(P))) or (r.axis == "rp") != (P.shape[0] * 2 == n) \
                or (r.axis == "yaw" and P.shape[0] != n):
            return -np.inf
        try:
            out = min(out, lam - max(p_norm(M, _full(P, r.axis, n)) for M in Ms))
        except np.linalg.LinAlgError:
            return -np.inf
    return float(out)


def fit_lyapunov(P_fixed: np.ndarray, Ms: list[np.ndarray], l: float, axis: str, eps: float = 1e-7):
    """(W5)'s convex step: a P with M^T P M <= l^2 P - eps at every M in Ms (the axis's blocks)
    whose mu against P_fixed is smallest. In the coordinates where P_fixed = I (P_fixed = C C^T,
    w' = C^T w, M' = C^T M C^-T, Q = C^-1 P C^-T) mu of (W2) after the best scaling of Q is
    sqrt(a / b) for b I <= Q <= a I, so: minimise a s.t. I <= Q <= a I, M'^T Q M' <= l^2 Q - eps I
    (linear in Q, a; cvxpy + Clarabel). Roll/pitch: P = blkdiag(P_r, P_r) as the certificates'
    (one vertex suffices, `constant_delay`), P_fixed and the result as P_r. (P scaled to the best
    mu against P_fixed, or None when the solver found nothing.)"""
    import cvxpy as cp

    from autopilot.control.constant_delay import roll_pitch_order, solved
    if axis == "rp":
        m = P_fixed.shape[0]
        roll, pitch = roll_pitch_order(m - 5)
        idx = np.concatenate([roll, pitch])
        Ms = [M[np.ix_(idx, idx)] for M in Ms[-1:]]           # [roll; pitch] order, one vertex
        C1 = np.linalg.cholesky(0.5 * (P_fixed + P_fixed.T))
        C = sla.block_diag(C1, C1)
        Qr = cp.Variable((m, m), symmetric=True)
        Z = np.zeros((m, m))
        Q = cp.bmat([[Qr, Z], [Z, Qr]])
        free = Qr
    else:
        m = P_fixed.shape[0]
        C1 = C = np.linalg.cholesky(0.5 * (P_fixed + P_fixed.T))
        Q = free = cp.Variable((m, m), symmetric=True)
    a = cp.Variable()
    n = C.shape[0]
    Ct, Cti = C.T, np.linalg.inv(C.T)
    cons = [free >> np.eye(m), free << a * np.eye(m)]
    for M in Ms:
        Mp = Ct @ M @ Cti
        G = Mp.T @ Q @ Mp - l ** 2 * Q
        cons.append(0.5 * (G + G.T) << -eps * np.eye(n))
    prob = cp.Problem(cp.Minimize(a), cons)
    if not solved(prob) or free.value is None:
        return None
    Qv = 0.5 * (free.value + free.value.T)
    P = C1 @ Qv @ C1.T
    P = 0.5 * (P + P.T)
    ev = sla.eigh(P, 0.5 * (P_fixed + P_fixed.T), eigvals_only=True)
    return P / np.sqrt(ev.max() * ev.min()) if ev.min() > 0 else None


def fit_pair(loop: str, row: DwellRow, P_designed: np.ndarray, P_lean: np.ndarray, blocks_designed, blocks_lean,
             rate: float, rounds: int = 8, threshold: int = FIT_THRESHOLD, progress=print) -> StoredPair | None:
    """(W5) at one delay and axis from the stored pair (`fit_lyapunov`, module text): both laws
    quoted at lam = the slower stored one's; first the lean P fitted to the designed law's stored
    P (forward) and the reverse; the better (smaller N, `pair_margin` > 0) kept, then the two P
    refitted in turn while its N is above `threshold` and falls by >= 1 % a round (at most
    `rounds`). None when nothing beat the stored row."""
    import time
    lam = row.lam
    l = lam - FIT_MARGIN
    Md = _vertex_blocks(blocks_designed, row.delay, row.axis, rate)
    Ml = _vertex_blocks(blocks_lean, row.delay, row.axis, rate)

    def make(Pd, Pl, method, kept_d=False, kept_l=False):
        # a kept P keeps its stored lam (it certifies it); a fitted one is quoted at lam
        p = StoredPair(loop, DwellRow(row.delay, row.axis, switch_gain(Pd, Pl), row.lam_designed if kept_d else lam,
                                      row.lam_lean if kept_l else lam), Pd, Pl, method)
        return p if pair_margin(p, blocks_designed, blocks_lean, rate) > 0 else None

    def step(name, P_fixed, Ms):
        t0 = time.perf_counter()
        P = fit_lyapunov(P_fixed, Ms, l, row.axis)
        progress(f"[dwell] {loop} {row.axis} {row.delay} ms: {name} {'solved' if P is not None else 'no solution'} "
                 f"({time.perf_counter() - t0:.1f} s)")
        return P

    best = None
    for name, fixed_is_designed in (("forward (P_designed kept, P_lean fitted)", True),
                                    ("reverse (P_lean kept, P_designed fitted)", False)):
        P = step(name, P_designed if fixed_is_designed else P_lean, Ml if fixed_is_designed else Md)
        cand = (None if P is None else make(P_designed, P, "forward", kept_d=True) if fixed_is_designed
                else make(P, P_lean, "reverse", kept_l=True))
        if cand is not None:
            progress(f"[dwell]   mu {cand.row.mu:.4g}, N {cand.row.steps}")
            if best is None or cand.row.bound < best.row.bound:
                best = cand
    for k in range(rounds):
        if best is None or best.row.steps <= threshold:
            break
        Pd = step(f"round {k + 1}: P_designed", best.P_lean, Md)
        cand = None if Pd is None else make(Pd, best.P_lean, "alternating")
        Pl = None if cand is None else step(f"round {k + 1}: P_lean", cand.P_designed, Ml)
        cand = None if Pl is None else make(cand.P_designed, Pl, "alternating")
        if cand is None or cand.row.bound > 0.99 * best.row.bound:
            break
        best = cand
        progress(f"[dwell]   mu {cand.row.mu:.4g}, N {cand.row.steps}")
    if best is None or best.row.bound >= row.bound:
        return None
    return best


def fit_pairs(threshold: int = FIT_THRESHOLD, progress=print) -> list[StoredPair]:
    """(W5) pairs for every loop, delay and axis whose stored pair's N is above `threshold`."""
    out = []
    for loop, (designed, lean) in LOOPS.items():
        rows = [r for r in _stored_rows(designed, lean) if r.steps > threshold]
        if not rows:
            continue
        bd, bl, rate = loop_blocks(loop)
        with np.load(designed) as a, np.load(lean) as b:
            for r in rows:
                progress(f"[dwell] {loop} {r.axis} at {r.delay} ms: stored pair N {r.steps} (mu {r.mu:.4g}, "
                         f"lam {r.lam_designed:.6f} / {r.lam_lean:.6f})")
                p = fit_pair(loop, r, np.array(a[f"cd_P_{r.axis}_{r.delay}"]), np.array(b[f"cd_P_{r.axis}_{r.delay}"]),
                             bd, bl, rate[r.delay], threshold=threshold, progress=progress)
                if p is None:
                    progress(f"[dwell] {loop} {r.axis} at {r.delay} ms: the stored pair kept")
                    continue
                progress(f"[dwell] {loop} {r.axis} at {r.delay} ms: {p.method}, mu {p.row.mu:.4g}, N {p.row.steps} "
                         f"(lam {p.row.lam_designed:.6f} / {p.row.lam_lean:.6f})")
                out.append(p)
    return out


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
    import argparse
    import time
    ap = argparse.ArgumentParser(prog="python -m autopilot.control.dwell",
                                 description="(W3)'s dwell of QP_TUNING 3's loops from the stored certificates and "
                                             "(W5) pairs; --fit: the (W5) pairs found anew and written to "
                                             f"{PAIRS_FILE.name} (minutes: SDPs of up to 70 states).")
    ap.add_argument("--fit", action="store_true", help=f"fit (W5) pairs and write {PAIRS_FILE.name}")
    ap.add_argument("--threshold", type=int, default=FIT_THRESHOLD, help="fit rows above this many steps")
    args = ap.parse_args()
    if args.fit:
        t0 = time.perf_counter()
        pairs = fit_pairs(args.threshold)
        for p in pairs:                       # the file's own check, from the loops rebuilt
            bd, bl, rate = loop_blocks(p.loop)
            m = pair_margin(p, bd, bl, rate[p.row.delay])
            print(f"[dwell] check {p.loop} {p.row.axis} {p.row.delay} ms: margin {m:.3e}")
            if not m > 0:
                raise SystemExit("a fitted pair failed its check: nothing written")
        save_pairs(pairs)
        print(f"wrote {PAIRS_FILE} ({len(pairs)} pairs, {time.perf_counter() - t0:.0f} s)")
    have = PAIRS_FILE.exists()
    for name, loop, shipped in (("LMI", "lmi", LMI_DWELL_STEPS), ("EKF-LQR", "ekf", EKF_DWELL_STEPS)):
        rows = loop_table(loop, PAIRS_FILE if have else None)
        for axis in ("rp", "yaw"):
            worst = max((r for r in rows if r.axis == axis), key=lambda r: r.bound)
            print(f"{name} {axis}: N {worst.steps} steps at {worst.delay} ms (mu {worst.mu:.4g}, "
                  f"lam {worst.lam_designed:.6f} / {worst.lam_lean:.6f})")
        print(f"{name}: dwell {max(r.steps for r in rows)} steps (shipped {shipped})")


if __name__ == "__main__":
    _main()
