"""Per-delay quadratic certificates of the delay-line loops (docs/delay_design.md secs. 3, 5, 6; issue 22).

At a constant command delay tau the loop with the delay line in its state,
w = [x; z^; u_{k-1} .. u_{k-L}] with L = max(tau, D_m) (`delay_design.delayed_loop_matrix`), is
one matrix M(psi_dot), affine in the yaw rate (eq. (5): A(x) holds psi_dot in the coupling
entries; with I_3 = 0 nothing else). A certificate for that delay is

    P_tau > 0,   M(v)^T P_tau M(v) <= lam_tau^2 P_tau   at psi_dot = +-rate_bound          (C1)

Since ||M(v) w||_P is convex in v, (C1) at the two vertices holds on the whole segment, so
V = w^T P_tau w decays at least like lam_tau^k along *every* rate trajectory in the box, the
delay held constant at tau. It says nothing about a delay that changes from step to step (the
Lyapunov-Krasovskii functional (D3)-(D6) does, for smaller ranges).

Symmetry (doc sec. 5): ordered [roll states; pitch states] the roll/pitch block is
[[X, Y], [-Y, X]] (I_x = I_y, shared per-axis gains) and the vertex -v is T M(v) T with
T = diag(I, -I). Averaging a solution over the rotations and over T keeps it a solution, so
P = blkdiag(P_r, P_r) with P_r real symmetric loses nothing and one vertex suffices: one LMI of
size 10 + 2 L with (5 + L)(6 + L)/2 variables (cvxpy + Clarabel), bisection on lam. The yaw
block has no rate in it: its P is the Lyapunov matrix of M / lam at lam 10 % of the spectral gap
above the spectral radius.

`check_constant_delays` re-checks a stored certificate in plain numpy on the full real
matrices at every stored vertex, without the symmetry: P > 0 (Cholesky) and the induced norm
||M(v)||_P = ||L^T M L^-T||_2 (P = L L^T) below the stored lam.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

BlockMatrices = Callable[[int, float], tuple[np.ndarray, np.ndarray, int, np.ndarray]]
"""(tau, psi_dot) -> (roll/pitch block (10 + 2L), yaw block (5 + L), L, the whole loop in the
order [roll/pitch; yaw]): the loop at a constant delay, blocks as `delay_design.axis_blocks(L)`.
The whole loop lets the check bound what couples the blocks (0 for the LMI loops; the EKF's
Riccati gain leaves ~1e-11)."""

YAW_GAP_FRACTION = 0.1
"""The yaw block's P: the Lyapunov matrix of M / lam_s, lam_s = spectral radius + this fraction
of (1 - spectral radius); quoted at 1.5 times the fraction (||M||_P < lam_s by construction)."""


def roll_pitch_order(L: int) -> tuple[np.ndarray, np.ndarray]:
    """Positions of the roll and of the pitch states inside the roll/pitch block of
    `axis_blocks(L)`: [angle, rate, angle^, rate^, d^, line lag 1..L] of each axis."""
    line = 10 + 2 * np.arange(L)
    return (np.concatenate([[0, 1, 4, 5, 8], line]).astype(int),
            np.concatenate([[2, 3, 6, 7, 9], line + 1]).astype(int))


def rotation_parts(M_rp: np.ndarray, L: int) -> tuple[np.ndarray, np.ndarray]:
    """(X, Y) with the block = [[X, Y], [-Y, X]] in [roll; pitch] order; ValueError if not."""
    roll, pitch = roll_pitch_order(L)
    X, Y = M_rp[np.ix_(roll, roll)], M_rp[np.ix_(roll, pitch)]
    # 1e-10 relative: the EKF's Riccati gains leave ~1.5e-12 of asymmetry at QP_TUNING 3's noise
    # ratio (I_x != I_y would leave O(1)); the solution is checked on the whole loop without the
    # symmetry (`check_constant_delays`), so the tolerance only decides whether to try it
    scale = max(1.0, np.abs(M_rp).max())
    if (np.abs(M_rp[np.ix_(pitch, pitch)] - X).max() > 1e-10 * scale
            or np.abs(M_rp[np.ix_(pitch, roll)] + Y).max() > 1e-10 * scale):
        raise ValueError("the roll/pitch block is not rotation invariant (I_x != I_y or gains not shared)")
    return X, Y


def full_P(P_r: np.ndarray, L: int) -> np.ndarray:
    """blkdiag(P_r, P_r) in the roll/pitch block's coordinates (`axis_blocks(L)`)."""
    roll, pitch = roll_pitch_order(L)
    n = 2 * P_r.shape[0]
    P = np.zeros((n, n))
    P[np.ix_(roll, roll)] = P_r
    P[np.ix_(pitch, pitch)] = P_r
    return P


def p_norm(M: np.ndarray, P: np.ndarray) -> float:
    """||M||_P = max_w sqrt(w^T M^T P M w / w^T P w) (raises LinAlgError if P is not > 0)."""
    C = np.linalg.cholesky(P)                       # P = C C^T
    return float(np.linalg.norm(C.T @ M @ np.linalg.inv(C.T), 2))


def solved(prob) -> bool:
    """Solve a cvxpy feasibility problem with Clarabel; True when it reports an optimum (also an
    inaccurate one: the callers re-check the solution in numpy)."""
    import warnings

    import cvxpy as cp
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Solution may be inaccurate")
            prob.solve(solver=cp.CLARABEL)
    except cp.error.SolverError:
        return False
    return prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)


def _scaling(M_hover: np.ndarray) -> np.ndarray:
    """sqrt(diag) of the Lyapunov matrix of the hover block, normalised to min 1 (as
    `delay_design.certify_block`): the LMI's states in comparable units."""
    rho = np.abs(np.linalg.eigvals(M_hover)).max()
    P0 = sla.solve_discrete_lyapunov((M_hover / (0.5 * (1.0 + rho))).T, np.eye(M_hover.shape[0]))
    t = np.sqrt(np.abs(np.diag(P0)))
    return t / t.min()


def rotation_decay_problem(Q: np.ndarray, s: np.ndarray, eps: float):
    """(problem, P_r, lam2): the feasibility SDP Q~^T P Q~ - lam^2 P <= -eps I, P_r >= I, with
    P = blkdiag(P_r, P_r) and Q~ = Q in states scaled by s (per roll or pitch state, repeated for
    the other axis); lam2 the parameter lam^2 to set before each solve. The candidate in original
    units is diag(s) P_r diag(s)."""
    import cvxpy as cp
    n = Q.shape[0] // 2
    s2 = np.concatenate([s, s])
    Qs = Q * s2[:, None] / s2[None, :]
    P_r = cp.Variable((n, n), symmetric=True)
    lam2 = cp.Parameter(nonneg=True)
    Zn = np.zeros((n, n))
    Pf = cp.bmat([[P_r, Zn], [Zn, P_r]])
    G = Qs.T @ Pf @ Qs - lam2 * Pf
    prob = cp.Problem(cp.Minimize(0), [P_r >> np.eye(n), 0.5 * (G + G.T) << -eps * np.eye(2 * n)])
    return prob, P_r, lam2


def certify_roll_pitch(M_vertex: np.ndarray, M_other: np.ndarray, M_hover: np.ndarray, L: int,
                       iterations: int = 6, eps: float = 1e-8,
                       last_try: float | None = None,
                       retries: tuple = ()) -> tuple[float, np.ndarray | None, float]:
    """(lam, P_r, seconds) of (C1) for the roll/pitch block, P = blkdiag(P_r, P_r) (module text).

    Bisection of lam in (rho, 1), rho the largest spectral radius at the two vertices, on the
    fraction of the gap 1 - rho (`iterations` halvings); a candidate counts only when numpy
    confirms ||M||_P < lam at both vertices; when none did, one last try at the fraction
    last_try (default 1 - 2^-(iterations + 2)), then the fractions `retries` in order (near
    the edge the solver's answer is not monotone in lam: a fraction can fail where a smaller
    one passes; the first confirmed is kept). (inf, None, s) when lam < 1 is not found."""
    t0 = time.perf_counter()
    X, Y = rotation_parts(M_vertex, L)
    Xh, _ = rotation_parts(M_hover, L)
    s = _scaling(Xh)
    prob, P_r, lam2 = rotation_decay_problem(np.block([[X, Y], [-Y, X]]), s, eps)
    Si = np.diag(s)
    rho = max(np.abs(np.linalg.eigvals(M)).max() for M in (M_vertex, M_other))

    def attempt(lam):
        lam2.value = lam ** 2
        if not solved(prob) or P_r.value is None:
            return None
        Pr = Si @ (0.5 * (P_r.value + P_r.value.T)) @ Si      # original units
        Pr = Pr / np.linalg.eigvalsh(Pr)[0]
        try:
            ok = max(p_norm(M, full_P(Pr, L)) for M in (M_vertex, M_other)) < lam
        except np.linalg.LinAlgError:
            return None
        return Pr if ok else None

    if rho >= 1.0:
        return np.inf, None, time.perf_counter() - t0
    lo, hi, best = 0.0, 1.0, None                       # gap fractions: lam = rho + g (1 - rho)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        sol = attempt(rho + mid * (1.0 - rho))
        if sol is not None:
            best, hi = sol, mid
        else:
            lo = mid
    if best is None:
        g = 1.0 - 0.5 ** (iterations + 2) if last_try is None else last_try
        best = attempt(rho + g * (1.0 - rho))
        for g_retry in retries if best is None else ():
            g = g_retry
            best = attempt(rho + g * (1.0 - rho))
            if best is not None:
                break
        if best is None:
            return np.inf, None, time.perf_counter() - t0
        hi = g
    # quoted half a bisection step above the confirmed rate: strict by a margin round-off
    # cannot undo (the check needs ||M||_P < lam)
    return float(rho + min(hi + 0.5 ** (iterations + 1), 0.5 * (1.0 + hi)) * (1.0 - rho)), best, \
        time.perf_counter() - t0


def certify_yaw(M_yaw: np.ndarray) -> tuple[float, np.ndarray]:
    """(lam, P) for the rate-free yaw block: P the Lyapunov matrix of M / lam_s
    (M^T P M - lam_s^2 P = -lam_s^2 I), lam quoted above lam_s (`YAW_GAP_FRACTION`)."""
    rho = float(np.abs(np.linalg.eigvals(M_yaw)).max())
    if rho >= 1.0:
        return np.inf, np.full(M_yaw.shape, np.nan)
    lam_s = rho + YAW_GAP_FRACTION * (1.0 - rho)
    P = sla.solve_discrete_lyapunov((M_yaw / lam_s).T, np.eye(M_yaw.shape[0]))
    P = 0.5 * (P + P.T)
    return rho + 1.5 * YAW_GAP_FRACTION * (1.0 - rho), P / np.linalg.eigvalsh(P)[0]


@dataclass
class ConstantDelayCertificate:
    """(C1) per constant delay: P_tau and lam_tau for the roll/pitch and the yaw block.

    Attributes
    ----------
    delays : ndarray of int
        Constant command delays tau [steps of Ts], one certificate each.
    line : ndarray of int
        L per delay: the delay line's length in the certified state (max(tau, D_m)).
    lam_rp, lam_yaw : ndarray
        Decay rates: V_{k+1} <= lam^2 V_k along every rate trajectory in the box, tau constant.
    P_rp : list of ndarray (5 + L, 5 + L)
        P_r of P = blkdiag(P_r, P_r), roll-axis order [phi, phi_dot, phi^, phi_dot^, d^_phi,
        line lag 1..L] (`full_P` maps it to the block's coordinates); lambda_min = 1.
    P_yaw : list of ndarray (5 + L, 5 + L)
        In the yaw block's coordinates (`axis_blocks(L)`); lambda_min = 1.
    rate_bound : ndarray
        Per delay: the psi_dot vertices +-rate_bound [rad/s] of its box (the design's box, or
        the largest of `certify_constant_delays`'s fall-backs that certifies; 0: hover only).
    solve_s : ndarray
        Seconds per delay (SDP bisection), for the docs.
    """

    delays: np.ndarray
    line: np.ndarray
    lam_rp: np.ndarray
    lam_yaw: np.ndarray
    P_rp: list
    P_yaw: list
    rate_bound: np.ndarray
    solve_s: np.ndarray

    def arrays(self, prefix: str = "cd_") -> dict:
        out = {f"{prefix}delays": np.asarray(self.delays, np.int64),
               f"{prefix}line": np.asarray(self.line, np.int64),
               f"{prefix}lam_rp": np.asarray(self.lam_rp, float),
               f"{prefix}lam_yaw": np.asarray(self.lam_yaw, float),
               f"{prefix}rate_bound": np.asarray(self.rate_bound, float),
               f"{prefix}solve_s": np.asarray(self.solve_s, float)}
        for tau, Pr, Py in zip(self.delays, self.P_rp, self.P_yaw):
            out[f"{prefix}P_rp_{int(tau)}"] = Pr
            out[f"{prefix}P_yaw_{int(tau)}"] = Py
        return out

    @classmethod
    def from_arrays(cls, f, prefix: str = "cd_") -> ConstantDelayCertificate | None:
        """From an npz (or dict); None when it holds no certificate. A P that is missing for a
        stored delay reads as NaN (the check then fails for that delay)."""
        if f"{prefix}delays" not in f:
            return None
        delays = np.asarray(f[f"{prefix}delays"], int)
        line = np.asarray(f[f"{prefix}line"], int)

        def get(name, L):
            key = f"{prefix}{name}"
            return np.array(f[key], float) if key in f else np.full((5 + L, 5 + L), np.nan)
        return cls(delays, line, np.array(f[f"{prefix}lam_rp"], float), np.array(f[f"{prefix}lam_yaw"], float),
                   [get(f"P_rp_{t}", L) for t, L in zip(delays, line)],
                   [get(f"P_yaw_{t}", L) for t, L in zip(delays, line)],
                   np.array(f[f"{prefix}rate_bound"], float), np.array(f[f"{prefix}solve_s"], float))

    def certified_range(self, margins: np.ndarray, rate_bound: float = 0.0) -> tuple[int, int] | None:
        """(0, tau_max): the longest range 0..tau_max of delays whose check passed (margins > 0)
        over a box of at least rate_bound [rad/s]."""
        ok = {int(t) for t, m, r in zip(self.delays, margins, self.rate_bound) if m > 0 and r >= rate_bound - 1e-12}
        top = -1
        while top + 1 in ok:
            top += 1
        return (0, top) if top >= 0 else None


def _largest_box(blocks: BlockMatrices, tau: int, rate_bound: float, steps: int) -> tuple[float, float]:
    """(largest certified rate bound found, seconds): a feasibility SDP (lam at 15/16 of the gap)
    per candidate, bisection on [0, rate_bound] after hover; -1 when not even hover certifies."""
    sec = 0.0

    def holds(r):
        nonlocal sec
        Mp, _, L, _ = blocks(tau, r)
        Mm, _, _, _ = blocks(tau, -r)
        Mh, _, _, _ = blocks(tau, 0.0)
        _, Pr, s = certify_roll_pitch(Mp, Mm, Mh, L, iterations=0, last_try=15 / 16)
        sec += s
        return Pr is not None
    if not holds(0.0):
        return -1.0, sec
    lo, hi = 0.0, rate_bound
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if holds(mid) else (lo, mid)
    return lo, sec


def certify_constant_delays(blocks: BlockMatrices, delays, rate_bound: float, progress=print,
                            iterations: int = 6, box_steps: int = 4,
                            retries: tuple = ()) -> ConstantDelayCertificate:
    """(C1) for each delay (module text) over the box +-rate_bound; where that fails, over the
    largest box found by `box_steps` halvings of [0, rate_bound] (stored with its bound: 0 is
    hover only). A delay without any certificate gets lam inf, P NaN. `retries`: gap
    fractions tried at the full box after the bisection (`certify_roll_pitch`)."""
    out = dict(line=[], lam_rp=[], lam_yaw=[], P_rp=[], P_yaw=[], solve_s=[], rate_bound=[])
    for tau in delays:
        tau = int(tau)
        sec, r = 0.0, rate_bound
        while True:
            Mp, My, L, _ = blocks(tau, r)
            Mm, _, _, _ = blocks(tau, -r)
            Mh, _, _, _ = blocks(tau, 0.0)
            lam, Pr, s = certify_roll_pitch(Mp, Mm, Mh, L, iterations, retries=retries)
            sec += s
            if Pr is not None or r < rate_bound:
                break
            r, s = _largest_box(blocks, tau, rate_bound, box_steps)
            sec += s
            if r < 0:
                r = 0.0
                break
        out["rate_bound"].append(r)
        lam_y, Py = certify_yaw(My)
        out["line"].append(L)
        out["lam_rp"].append(lam)
        out["lam_yaw"].append(lam_y)
        out["P_rp"].append(Pr if Pr is not None else np.full((5 + L, 5 + L), np.nan))
        out["P_yaw"].append(Py)
        out["solve_s"].append(sec)
        if progress:
            progress(f"[constant delay] tau {int(tau):2d}: roll/pitch {Mp.shape[0]} states, |psi_dot| <= "
                     f"{r:.3f} rad/s: lam {lam:.6f} ({sec:.1f} s); yaw lam {lam_y:.6f}")
    return ConstantDelayCertificate(np.asarray(delays, int), np.asarray(out["line"], int),
                                    np.asarray(out["lam_rp"]), np.asarray(out["lam_yaw"]), out["P_rp"],
                                    out["P_yaw"], np.asarray(out["rate_bound"], float), np.asarray(out["solve_s"]))


def yaw_recertified(base: ConstantDelayCertificate, blocks: BlockMatrices, base_blocks: BlockMatrices,
                    rtol: float = 1e-8) -> ConstantDelayCertificate:
    """(C1) per delay for a loop that differs from `base`'s (of `base_blocks`) in its yaw block
    only, as the lean modes do (`predictor_loop.lean_gains`: the yaw row of K softened; the
    EKF-LQR's yaw fault noise with it): base's roll/pitch P_tau and lam_tau kept, the yaw block's
    P_tau from `certify_yaw` on `blocks`. ValueError where the roll/pitch blocks differ by more
    than rtol of their largest entry at a stored rate vertex (then that block needs its own
    SDPs, `certify_constant_delays`). `check_constant_delays` re-checks the result on the whole
    loop of `blocks`, the blocks' coupling included."""
    P_yaw, lam_yaw = [], []
    for tau, r in zip(base.delays, base.rate_bound):
        for v in (-float(r), 0.0, float(r)):
            new, old = blocks(int(tau), v)[0], base_blocks(int(tau), v)[0]
            if new.shape != old.shape or np.abs(new - old).max() > rtol * np.abs(old).max():
                raise ValueError(f"the roll/pitch block differs from the base loop's at delay {int(tau)}")
        lam, P = certify_yaw(blocks(int(tau), 0.0)[1])
        lam_yaw.append(lam)
        P_yaw.append(P)
    return ConstantDelayCertificate(base.delays.copy(), base.line.copy(), base.lam_rp.copy(), np.asarray(lam_yaw),
                                    [P.copy() for P in base.P_rp], P_yaw, base.rate_bound.copy(),
                                    np.zeros(len(base.delays)))


def check_constant_delays(cert: ConstantDelayCertificate, blocks: BlockMatrices) -> np.ndarray:
    """Per stored delay, plain numpy on the full real matrices rebuilt by `blocks` at psi_dot
    = -r, 0, +r (r the delay's stored rate bound): min over both blocks of lam - max_v
    ||M(v)||_P (> 0: (C1) holds strictly; -inf when a P is not positive definite, missing or
    of the wrong size, or lam is not below 1)."""
    margins = np.full(len(cert.delays), -np.inf)
    for i, tau in enumerate(cert.delays):
        L = int(cert.line[i])
        Pr, Py = cert.P_rp[i], cert.P_yaw[i]
        lam_r, lam_y = float(cert.lam_rp[i]), float(cert.lam_yaw[i])
        if not (np.all(np.isfinite(Pr)) and np.all(np.isfinite(Py)) and lam_r < 1.0 and lam_y < 1.0):
            continue
        r = float(cert.rate_bound[i])
        mats = [blocks(int(tau), v) for v in (-r, 0.0, r)]
        if any(m[2] != L or m[0].shape[0] != 2 * Pr.shape[0] or m[1].shape != Py.shape for m in mats):
            continue
        if not (np.allclose(Pr, Pr.T, rtol=0, atol=1e-12 * np.abs(Pr).max())
                and np.allclose(Py, Py.T, rtol=0, atol=1e-12 * np.abs(Py).max())):
            continue
        P = full_P(0.5 * (Pr + Pr.T), L)
        Pw = sla.block_diag(P, 0.5 * (Py + Py.T))
        try:
            n_rp = max(p_norm(m[0], P) for m in mats)
            n_yaw = max(p_norm(m[1], 0.5 * (Py + Py.T)) for m in mats)
            n_all = max(p_norm(m[3], Pw) for m in mats)        # the blocks' coupling included
        except np.linalg.LinAlgError:
            continue
        margins[i] = min(lam_r - n_rp, lam_y - n_yaw, max(lam_r, lam_y) - n_all)
    return margins


@dataclass
class ConstantDelayReport:
    """`check_constant_delays` of a stored certificate against a design's rate box.

    range: (0, tau_max) of the delays certified over the whole box (None: not even delay 0);
    margin: the smallest check margin over that range (lam - ||M||_P); lam_rp, lam_yaw: the
    largest decay rates over it; reduced: (tau, rate bound) of delays certified over a smaller
    box only; failed: delays whose stored certificate did not check."""

    range: tuple[int, int] | None
    margin: float
    lam_rp: float
    lam_yaw: float
    rate_bound: float
    reduced: tuple = ()
    failed: tuple = ()

    def covers(self, h: int) -> bool:
        return self.range is not None and self.range[1] >= h and self.margin > 0

    def __str__(self) -> str:
        if self.range is None:
            head = f"constant delays: none certified over |psi_dot| <= {self.rate_bound:.3f} rad/s"
        else:
            head = (f"constant delays {self.range[0]}..{self.range[1]} over |psi_dot| <= {self.rate_bound:.3f} "
                    f"rad/s (per-delay P_tau): roll/pitch lam <= {self.lam_rp:.6f}, yaw <= {self.lam_yaw:.6f}, "
                    f"margin {self.margin:.2e}")
        red = "".join(f"; {t}: |psi_dot| <= {r:.3f}" for t, r in self.reduced)
        bad = f"; FAILED at {list(self.failed)}" if self.failed else ""
        return head + red + bad


def constant_delay_report(cert: ConstantDelayCertificate, blocks: BlockMatrices,
                          rate_bound: float) -> ConstantDelayReport:
    """Check `cert` (`check_constant_delays`) and summarise it against the box +-rate_bound."""
    margins = check_constant_delays(cert, blocks)
    rng = cert.certified_range(margins, rate_bound)
    full = np.array([m > 0 and r >= rate_bound - 1e-12 for m, r in zip(margins, cert.rate_bound)])
    inside = np.array([rng is not None and int(t) <= rng[1] for t in cert.delays]) & full
    reduced = tuple((int(t), float(r)) for t, m, r in zip(cert.delays, margins, cert.rate_bound)
                    if m > 0 and r < rate_bound - 1e-12)
    failed = tuple(int(t) for t, m, lam in zip(cert.delays, margins, cert.lam_rp) if not m > 0 and np.isfinite(lam))
    if not inside.any():
        return ConstantDelayReport(None, -np.inf, np.inf, np.inf, rate_bound, reduced, failed)
    return ConstantDelayReport(rng, float(margins[inside].min()), float(cert.lam_rp[inside].max()),
                               float(cert.lam_yaw[inside].max()), rate_bound, reduced, failed)
