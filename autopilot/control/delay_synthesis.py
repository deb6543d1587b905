"""LMI synthesis of the predictor loop's gains with the command delay in the model
(docs/delay_synthesis.md, issue 22 item 1).

QP_TUNING 2's roll/pitch gains come from a search (`delay_design.search_line_gains`:
Nelder-Mead on the linear pitch peak). This module synthesises them instead: the loop (D8)-(D9)
of docs/delay_design.md with D_m model delay steps, the plant tau steps late, in the delay-line
form w = [x; z^; u_{k-1} .. u_{k-L}] (`delay_design.delayed_loop_matrix`), is affine in the
per-axis gains theta = (k_angle, k_rate, h_angle, h_rate, h_fault) jointly (the predictor law
(D9) is linear in K; eq. (S2)), so every condition below is an LMI in (P, theta) except for the
products with P^-1, which the convex-concave step of method.md sec. 6 bounds from below by its
tangent (eq. (S5)): every step's solution satisfies the exact conditions, the objective never
rises.

- Decay over the delays and the rate box (S3): M_tau(v)^T P_tau M_tau(v) <= lam^2 P_tau at
  psi_dot = +-rate_bound for the synthesis delays (the roll/pitch rotation symmetry of
  `constant_delay`: one vertex, P_tau = blkdiag(P_r, P_r)); delays are added where the
  spectral radius of the current gains exceeds lam (a cutting plane over tau = 0..h).
- Objective (S6): the integrated squared pitch angle after the fault torque step at tau = 0
  (the flown delay) at hover, w0^T P_e w0 with P_e >= the observability Gramian.
- Flyability (S7): the torque noise std at the paper's angle noise below a bound (a second
  Gramian P_n), k_angle below a bound.

`synthesise` runs the steps, `certify_synthesis` certifies the result a posteriori per constant
delay 0..h over the box (eq. (C1), `constant_delay`), `verify_synthesis` re-checks a stored
design in numpy. ``python -m autopilot.control.delay_synthesis`` writes `SYNTHESIS_FILE`.
Pure: numpy, scipy, cvxpy (Clarabel); no I/O but the design file.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import scipy.linalg as sla

from autopilot.control.attitude_model import AttitudeModel, rate_vertices
from autopilot.control.constant_delay import (
    certify_constant_delays,
    p_norm,
    rotation_decay_problem,
    rotation_parts,
    solved,
)
from autopilot.control.delay_design import (
    DESIGN_DIR,
    PREDICTOR_MODEL_DELAY,
    PREDICTOR_RP,
    AxisGains,
    DelayDesign,
    gains_matrices,
    line_axis_figures,
    line_blocks,
    verify_delay_certificate,
)
from quadwire.airframe import PAPER_ANGLE_NOISE_VAR, TABLE2, QuadrotorParams

N_THETA = 5
"""Per-axis roll/pitch gains (k_angle, k_rate, h_angle, h_rate, h_fault)."""
LAM_SLACK = 0.02
"""The step's LMIs ask lam - LAM_SLACK (1 - lam): room for the solver's tolerance."""
SYNTHESIS_FILE = DESIGN_DIR / "delay_synthesis.npz"
"""The synthesised design and its certificates, made by ``python -m autopilot.control.delay_synthesis``."""


@dataclass(frozen=True)
class SynthesisSpec:
    """Inputs of the synthesis (docs/delay_synthesis.md secs. 1-3).

    Attributes
    ----------
    model_delay : int
        D_m of the predictor (D8)-(D9) [steps of Ts].
    h : int
        Constant plant delays certified: 0..h [steps].
    rate_bound : float
        Half-width of the yaw-rate box |psi_dot| [rad/s].
    lam : float
        Required decay rate at every delay and rate vertex, ||M_tau(v)||_P <= lam [-].
    torque_noise_max : float
        Bound of the torque noise std at the angle noise [N m].
    k_angle_max : float
        Bound of k_angle [N m/rad].
    fault : float
        Fault torque step of the objective [N m].
    noise_var : float
        Angle noise variance [rad^2].
    yaw : tuple
        Yaw gains (kept: the vehicle's, `lmi_design.vehicle_design`, as QP_TUNING 2 keeps them).
    Ts : float
    """

    model_delay: int = PREDICTOR_MODEL_DELAY
    h: int = 30
    rate_bound: float = 2 * np.pi
    lam: float = 0.99965
    torque_noise_max: float = 0.45
    k_angle_max: float = 150.0
    fault: float = -10.0
    noise_var: float = PAPER_ANGLE_NOISE_VAR
    yaw: tuple = (8.36078410266211, 0.9914903285292231, 0.12873340051431492, 5.8397827098945925,
                  1.0755308234140697)
    Ts: float = 1e-3

    def model(self, params: QuadrotorParams = TABLE2) -> AttitudeModel:
        return AttitudeModel.from_params(self.Ts, params)


# --------------------------------------------------------------------------------------------
# The loop as an affine function of the gains (eqs. (S1)-(S2))
# --------------------------------------------------------------------------------------------
def rp_reduced(theta, tau: int, psi_dot: float, spec: SynthesisSpec, params: QuadrotorParams = TABLE2):
    """(Q, L): the roll/pitch block of the delay-line loop at the constant delay tau, in
    [roll; pitch] order Q = [[X, Y], [-Y, X]] (`constant_delay.rotation_parts`)."""
    K, H = gains_matrices(AxisGains(*np.asarray(theta, float)), AxisGains(*spec.yaw))
    M_rp, _, L, _ = line_blocks(K, H, spec.model_delay, spec.model(params), params)(tau, psi_dot)
    X, Y = rotation_parts(M_rp, L)
    return np.block([[X, Y], [-Y, X]]), L


@dataclass
class Affine:
    """M(theta) = M0 + sum_i theta_i N[i] (exact: the loop is affine in the gains, eq. (S2))."""

    M0: np.ndarray
    N: np.ndarray

    @classmethod
    def of(cls, fn) -> Affine:
        M0 = np.asarray(fn(np.zeros(N_THETA)), float)
        N = np.array([np.asarray(fn(np.eye(N_THETA)[i]), float) - M0 for i in range(N_THETA)])
        return cls(M0, N)

    def __call__(self, theta) -> np.ndarray:
        return self.M0 + np.tensordot(np.asarray(theta, float), self.N, axes=1)

    def expr(self, theta_var, left=None, right=None):
        """cvxpy expression of left M(theta) right."""
        def side(X):
            X = X if left is None else left @ X
            return X if right is None else X @ right
        out = side(self.M0)
        for i in range(N_THETA):
            Ni = side(self.N[i])
            if np.any(Ni != 0.0):
                out = out + theta_var[i] * Ni
        return out


def delay_affine(tau: int, spec: SynthesisSpec, params: QuadrotorParams = TABLE2) -> Affine:
    """Q_tau(theta) at psi_dot = +rate_bound (eq. (S3); the vertex -rate_bound is its mirror)."""
    return Affine.of(lambda th: rp_reduced(th, tau, spec.rate_bound, spec, params)[0])


@dataclass
class HoverAxis:
    """One axis (roll order) of the loop at hover, tau = 0, line D_m: A(theta), the torque row
    u(theta), the noise input G(theta) (the observer's angle column), the initial state w0 of
    the fault step in deviation coordinates and the angle row c (eqs. (S6)-(S7))."""

    A: Affine
    u: Affine
    G: Affine
    w0: np.ndarray
    c: np.ndarray


def hover_axis(spec: SynthesisSpec, params: QuadrotorParams = TABLE2) -> HoverAxis:
    n = 5 + spec.model_delay

    def A(th):
        Q, _ = rp_reduced(th, 0, 0.0, spec, params)
        return Q[:n, :n]

    def u(th):                                        # the line's lag-1 slot at k+1 is u_k
        Q, _ = rp_reduced(th, 0, 0.0, spec, params)
        return Q[5:6, :n]

    def G(th):
        g = np.zeros((n, 1))
        g[2, 0], g[3, 0], g[4, 0] = th[2], th[3], th[4]
        return g
    # steady state under a constant fault d: x = x^ = 0, d^ = d, every line entry -d; the step
    # from w = 0 is the free response from w0 = -w_ss
    w0 = np.zeros(n)
    w0[4] = -spec.fault
    w0[5:] = spec.fault
    c = np.zeros(n)
    c[0] = 1.0
    return HoverAxis(Affine.of(A), Affine.of(u), Affine.of(G), w0, c)


def fault_ise(theta, ax: HoverAxis) -> float:
    """sum_k angle_k^2 [rad^2] of the fault step's response (exact, the Gramian, eq. (S6))."""
    A = ax.A(theta)
    W = sla.solve_discrete_lyapunov(A.T, np.outer(ax.c, ax.c))
    return float(ax.w0 @ W @ ax.w0)


def torque_noise(theta, ax: HoverAxis, noise_var: float) -> float:
    """Stationary torque noise std [N m] at the angle noise variance (eq. (S7))."""
    A, u, G = ax.A(theta), ax.u(theta)[0], ax.G(theta)[:, 0]
    W = sla.solve_discrete_lyapunov(A.T, np.outer(u, u))
    return float(np.sqrt(max(0.0, noise_var * G @ W @ G)))


# --------------------------------------------------------------------------------------------
# Analysis and the convex-concave step (eqs. (S3)-(S8))
# --------------------------------------------------------------------------------------------
def blk2(P_r: np.ndarray) -> np.ndarray:
    """blkdiag(P_r, P_r): the roll/pitch Lyapunov matrix in [roll; pitch] order."""
    return sla.block_diag(P_r, P_r)


def delay_rate(Q: np.ndarray, P_r: np.ndarray) -> float:
    """||Q||_P with P = blkdiag(P_r, P_r) (numpy): the decay rate P_r certifies at the vertex
    and, by the mirror symmetry, at the other one (eq. (S3))."""
    return p_norm(Q, blk2(P_r))


def analyse_delay(Q: np.ndarray, iterations: int = 7, eps: float = 1e-9) -> tuple[float, np.ndarray | None]:
    """(lam, P_r): about the smallest ||Q||_P over P = blkdiag(P_r, P_r), by bisection of lam on
    [rho, rho + 2 g], g = max(1 - rho, 1e-3) (rho the spectral radius, also >= 1 for a start
    that the synthesis is to stabilise; one SDP lam^2 P - Q^T P Q >= 0 of size 2 n a halving,
    states scaled by sqrt(diag) of a Lyapunov matrix); the rate returned is ||Q||_P of the best
    P found, in numpy."""
    n2 = Q.shape[0]
    n = n2 // 2
    rho = float(np.abs(np.linalg.eigvals(Q)).max())
    gap = max(1.0 - rho, 1e-3)
    P0 = sla.solve_discrete_lyapunov((Q / (rho + 0.5 * gap)).T, np.eye(n2))
    s = np.sqrt(np.abs(np.diag(P0)[:n]))
    s = s / s.min()
    prob, Pr, lam2 = rotation_decay_problem(Q, s, eps)
    lo, hi, best = 0.0, 2.0, None                   # fractions of the gap: lam = rho + g (1 - rho)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        lam = rho + mid * gap
        lam2.value = lam ** 2
        sol = None
        if solved(prob) and Pr.value is not None:
            cand = np.diag(s) @ _sym(Pr.value) @ np.diag(s)
            try:
                if delay_rate(Q, cand) < lam:
                    sol = cand / np.linalg.eigvalsh(cand)[0]
            except np.linalg.LinAlgError:
                sol = None
        if sol is not None:
            best, hi = sol, mid
        else:
            lo = mid
    if best is None:
        return np.inf, None
    return delay_rate(Q, best), best


def _whiten(Pc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, R^-1) with Pc = R^T R: in w~ = R w the current P is I (method.md sec. 7 numerics)."""
    R = np.linalg.cholesky(0.5 * (Pc + Pc.T)).T
    return R, np.linalg.inv(R)


def _sym(X):
    return 0.5 * (X + X.T)


def _solve_step(prob) -> bool:
    """Clarabel without its equilibration first (it fails on these whitened problems, as on
    lmi_design's noise stage), then with it; True on an (also inaccurate) optimum: every
    candidate is re-checked exactly in numpy before it is accepted."""
    import warnings

    import cvxpy as cp
    loose = dict(tol_gap_rel=1e-6, tol_gap_abs=1e-6, tol_feas=1e-7)     # 10 iterations, not 20
    for opts in (dict(equilibrate_enable=False, **loose), loose):
        try:
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="Solution may be inaccurate")
                prob.solve(solver=cp.CLARABEL, **opts)
        except cp.error.SolverError:
            continue
        if prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            return True
    return False


@dataclass
class Iterate:
    """Gains and the matrices that certify them: P_r per synthesis delay (S3), P_e (S6), P_n (S7)."""

    theta: np.ndarray
    P_delay: dict
    lam_delay: dict
    P_e: np.ndarray
    P_n: np.ndarray
    ise: float
    noise: float

    @property
    def lam(self) -> float:
        return max(self.lam_delay.values())


def gramian_bound(A: np.ndarray, c: np.ndarray, slack: float = 1e-1) -> np.ndarray:
    """P > A^T P A + c c^T strictly: the observability Gramian W plus slack (tr W / tr X) X,
    X - A^T X A = I (the Gramian alone may be singular: modes the row does not see)."""
    W = sla.solve_discrete_lyapunov(A.T, np.outer(c, c))
    X = sla.solve_discrete_lyapunov(A.T, np.eye(len(A)))
    return _sym(W + slack * np.trace(W) / np.trace(X) * X)


def _delay_lmi(cp, aff: Affine, theta, Pc_r: np.ndarray, lam: float, t):
    """Linearised (S3) in coordinates where Pc = I (eq. (S5)):
    [[lam P~ + t I, Q~^T], [Q~, lam (2 I - P~) + t I]] >= 0, Q~ = R Q(theta) R^-1; (P~, cons)."""
    n = Pc_r.shape[0]
    R_r, Ri_r = _whiten(Pc_r)
    R, Ri = sla.block_diag(R_r, R_r), sla.block_diag(Ri_r, Ri_r)
    Pw = cp.Variable((n, n), symmetric=True)
    Z = np.zeros((n, n))
    Pf = cp.bmat([[Pw, Z], [Z, Pw]])
    I2 = np.eye(2 * n)
    Qw = aff.expr(theta, left=R, right=Ri)
    lmi = cp.bmat([[lam * Pf + t * I2, Qw.T], [Qw, lam * (2 * I2 - Pf) + t * I2]])
    # P is homogeneous in (S3): its scale fixed near Pc, where the tangent is tightest
    return Pw, R_r, [_sym(lmi) >> 0, Pw >> 1e-4 * np.eye(n), cp.trace(Pw) == n]


def _gramian_lmi(cp, A: Affine, out_row, Pc: np.ndarray, theta):
    """Linearised P >= A^T P A + o^T o (o a row, constant or affine in theta; eq. (S6)/(S7)):
    [[P~, A~^T, o~^T], [A~, 2 I - P~, 0], [o~, 0, 1]] >= 0 with P~ = R^-T P R^-1; (P~, R, cons)."""
    n = Pc.shape[0]
    R, Ri = _whiten(Pc)
    Pw = cp.Variable((n, n), symmetric=True)
    Aw = A.expr(theta, left=R, right=Ri)
    ow = out_row.expr(theta, right=Ri) if isinstance(out_row, Affine) else cp.Constant(out_row[None, :] @ Ri)
    z = np.zeros((n, 1))
    lmi = cp.bmat([[Pw, Aw.T, ow.T], [Aw, 2 * np.eye(n) - Pw, z], [ow, z.T, np.ones((1, 1))]])
    return Pw, R, [_sym(lmi) >> 0]


def synthesis_step(it: Iterate, affs: dict, ax: HoverAxis, spec: SynthesisSpec, prox: float = 1.0,
                   noise_weight: float = 10.0):
    """One convex-concave step (docs/delay_synthesis.md eq. (S8)): min ISE bound / ISE_c +
    prox ||delta||^2 (+ shifts t and the noise slack while the iterate violates (S3) or (S7))
    over theta = theta_c (1 + delta), the P's; returns the candidate Iterate (not yet checked
    exactly) or None when the solver fails."""
    import cvxpy as cp
    scale = np.abs(it.theta)
    delta = cp.Variable(N_THETA)
    theta = it.theta + cp.multiply(scale, delta)
    t = cp.Variable(nonneg=True)
    cons, Pws = [theta[0] <= spec.k_angle_max, cp.abs(delta) <= 0.5], {}
    over = max(0.0, it.lam - spec.lam)
    for tau, aff in affs.items():
        lam_c = it.lam_delay[tau]
        shifted = lam_c > spec.lam
        # the LMI asks a little more than spec.lam: the solver's tolerance must not put the
        # exact rate of the candidate above it
        lam_ask = lam_c if shifted else spec.lam - LAM_SLACK * (1 - spec.lam)
        Pw, R_r, c = _delay_lmi(cp, aff, theta, it.P_delay[tau], lam_ask, (t - over) if shifted else 0.0)
        Pws[tau] = (Pw, R_r)
        cons += c
    Pe, Re, c = _gramian_lmi(cp, ax.A, ax.c, it.P_e, theta)
    cons += c
    Pn, Rn, c = _gramian_lmi(cp, ax.A, ax.u, it.P_n, theta)
    cons += c
    s = cp.Variable(nonneg=True)
    Gw = ax.G.expr(theta, left=Rn)
    n = len(ax.c)
    cons.append(_sym(cp.bmat([[np.ones((1, 1)) * spec.torque_noise_max ** 2 / spec.noise_var + s, Gw.T],
                              [Gw, 2 * np.eye(n) - Pn]])) >> 0)
    w0 = Re @ ax.w0
    obj = (w0 @ Pe @ w0) / it.ise + prox * cp.sum_squares(delta)
    obj = obj + noise_weight * s * spec.noise_var / spec.torque_noise_max ** 2
    if over > 0:
        obj = obj + 1e3 * t / (1.0 - spec.lam)
    prob = cp.Problem(cp.Minimize(obj), cons)
    if not _solve_step(prob) or delta.value is None:
        return None
    th = it.theta + scale * delta.value
    P_delay = {tau: R.T @ _sym(Pw.value) @ R for tau, (Pw, R) in Pws.items()}
    return th, P_delay, Re.T @ _sym(Pe.value) @ Re, Rn.T @ _sym(Pn.value) @ Rn


def spectral_radii(theta, spec: SynthesisSpec, params: QuadrotorParams = TABLE2) -> np.ndarray:
    """Spectral radius of the roll/pitch block at every constant delay 0..h at the rate vertex
    (the same at the mirrored vertex)."""
    return np.array([np.abs(np.linalg.eigvals(rp_reduced(theta, tau, spec.rate_bound, spec, params)[0])).max()
                     for tau in range(spec.h + 1)])


def start_iterate(theta, taus, spec: SynthesisSpec, ax: HoverAxis, affs: dict, progress=None) -> Iterate:
    """The Iterate of given gains: P_r per delay by `analyse_delay`, P_e and P_n the Gramians."""
    theta = np.asarray(theta, float)
    P_delay, lam_delay = {}, {}
    for tau in taus:
        affs.setdefault(tau, delay_affine(tau, spec))
        t0 = time.perf_counter()
        lam_delay[tau], P_delay[tau] = analyse_delay(affs[tau](theta))
        if P_delay[tau] is None:
            raise ValueError(f"no decay rate found for the start at delay {tau}")
        if progress:
            progress(f"[synth] start: delay {tau:2d}: lam {lam_delay[tau]:.6f} ({time.perf_counter() - t0:.1f} s)")
    return _with_gramians(theta, P_delay, lam_delay, ax, spec)


def _with_gramians(theta, P_delay, lam_delay, ax: HoverAxis, spec: SynthesisSpec) -> Iterate:
    A = ax.A(theta)
    return Iterate(theta, P_delay, lam_delay, gramian_bound(A, ax.c), gramian_bound(A, ax.u(theta)[0]),
                   fault_ise(theta, ax), torque_noise(theta, ax, spec.noise_var))


def _better(new: Iterate, old: Iterate, spec: SynthesisSpec) -> str:
    """'' when new is accepted (feasible and ISE lower, or closer to feasible), else why not."""
    if old.lam > spec.lam or old.noise > spec.torque_noise_max:
        closer = new.lam <= max(old.lam, spec.lam) and new.noise <= max(old.noise, spec.torque_noise_max)
        gain = new.lam < old.lam or new.noise < old.noise
        return "" if closer and gain else "phase 1: no progress"
    if new.lam > spec.lam:
        return f"lam {new.lam:.6f}"
    if new.noise > spec.torque_noise_max * (1 + 1e-9):
        return f"noise {new.noise:.4f}"
    return "" if new.ise < old.ise else "ise"


def _cutting_plane(it: Iterate, affs: dict, spec: SynthesisSpec, progress) -> np.ndarray:
    """Add to the synthesis set (at most 2) delays of 0..h where the spectral radius of the
    accepted gains comes within 20 % of the gap 1 - lam of lam; returns the radii."""
    rho = spectral_radii(it.theta, spec)
    extra = [int(t) for t in np.argsort(-rho) if rho[t] > spec.lam - 0.2 * (1 - spec.lam) and int(t) not in affs][:2]
    for tau in extra:
        affs[tau] = delay_affine(tau, spec)
        it.lam_delay[tau], it.P_delay[tau] = analyse_delay(affs[tau](it.theta))
        progress(f"[synth] cutting plane: delay {tau} added (rho {rho[tau]:.6f}, lam {it.lam_delay[tau]:.6f})")
    return rho


def synthesise(spec: SynthesisSpec, start, taus=(0, 30), max_steps: int = 40, rtol: float = 2e-3,
               progress=print, budget_s: float = np.inf) -> tuple[Iterate, list]:
    """Convex-concave steps (`synthesis_step`) from the gains `start` until the relative ISE
    decrease of an accepted step falls below rtol twice, max_steps or the time budget [s] is
    spent; delays are added to the synthesis set where the spectral radius at 0..h comes near
    lam (a cutting plane over tau, `_cutting_plane`).
    Returns (the last accepted Iterate, the journal: one dict per step)."""
    ax = hover_axis(spec)
    affs: dict = {}
    t_start = time.perf_counter()
    it = start_iterate(start, taus, spec, ax, affs, progress)
    log, prox, small = [], 1.0, 0
    progress(f"[synth] start: lam {it.lam:.6f}, ISE {it.ise * spec.Ts:.5f} rad^2 s, noise {it.noise:.3f} N m, "
             f"gains {np.round(it.theta, 4)}")
    for k in range(1, max_steps + 1):
        if time.perf_counter() - t_start > budget_s:
            progress(f"[synth] time budget of {budget_s:.0f} s spent after {k - 1} steps")
            break
        t0 = time.perf_counter()
        res = synthesis_step(it, affs, ax, spec, prox)
        why = "solver"
        if res is not None:
            th, P_delay, _, _ = res
            lam_delay = {tau: delay_rate(affs[tau](th), P_delay[tau]) for tau in affs}
            new = _with_gramians(th, P_delay, lam_delay, ax, spec)
            why = _better(new, it, spec)
        dt = time.perf_counter() - t0
        if why:
            prox *= 4.0
            progress(f"[synth] step {k:2d}: rejected ({why}), prox -> {prox:g} ({dt:.1f} s)")
            log.append(dict(step=k, ok=False, why=why, seconds=dt))
            if prox > 1e4:
                break
            continue
        rel = (it.ise - new.ise) / it.ise
        it, prox = new, max(1e-3, prox / 4.0)
        rho = _cutting_plane(it, affs, spec, progress)
        progress(f"[synth] step {k:2d}: lam {it.lam:.6f}, ISE {it.ise * spec.Ts:.5f}, noise {it.noise:.3f}, "
                 f"peak {line_axis_figures(it.theta, spec.model_delay)['peak_deg']:.2f} deg, rho max "
                 f"{rho.max():.6f} at {int(rho.argmax())}, gains {[float(x) for x in it.theta]} ({dt:.1f} s)")
        log.append(dict(step=k, ok=True, lam=it.lam, ise=it.ise, noise=it.noise, theta=it.theta.tolist(),
                        rho_max=float(rho.max()), seconds=dt, delays=sorted(int(t) for t in affs)))
        small = small + 1 if 0 <= rel < rtol and it.lam <= spec.lam else 0
        if small >= 2:
            break
    return it, log


# --------------------------------------------------------------------------------------------
# The convex start: K and H_e apart, each in a disk (eqs. (S9)-(S10))
# --------------------------------------------------------------------------------------------
def separated_start(spec: SynthesisSpec, disk_K=(0.95, 0.045), disk_H=(0.97, 0.028),
                    params: QuadrotorParams = TABLE2) -> np.ndarray:
    """Per-axis gains of the separated design (method.md sec. 6 steps 1-2, per axis):

    K: Q_r >= I, Y_r = K_r Q_r (1x2), [[r Q, (A(v) Q - B Y - alpha Q)^T], [., r Q]] >= 0 at the
    rate vertex with Q = blkdiag(Q_r, Q_r) (the mirror vertex by symmetry), min mu with
    [[mu, Y_r], [Y_r^T, Q_r]] >= 0 (||K_r||^2 <= mu: the smallest gain in the disk);
    H: P_o >= I, Z = P_o h (3x1) on the per-axis observer model (angle, rate, fault),
    [[r P_o, (P_o A_e - Z C_e - alpha P_o)^T], [., r P_o]] >= 0, min mu with
    [[mu, Z^T], [Z, P_o]] >= 0. At tau = D_m and hover the predictor loop's eigenvalues are
    those of A - B K, A~_e - H_e C_e and the line's zeros (docs/delay_synthesis.md sec. 4)."""
    import cvxpy as cp
    model = spec.model(params)
    from autopilot.control.attitude_model import discrete_A
    rp = [0, 1, 2, 3]
    A = discrete_A(np.array([0.0, 0.0, spec.rate_bound]), spec.Ts, params)[np.ix_(rp, rp)]
    B = model.B[np.ix_(rp, [0, 1])]
    Qr = cp.Variable((2, 2), symmetric=True)
    Yr = cp.Variable((1, 2))
    mu = cp.Variable()
    Z2 = np.zeros((2, 2))
    Q = cp.bmat([[Qr, Z2], [Z2, Qr]])
    Y = cp.bmat([[Yr, np.zeros((1, 2))], [np.zeros((1, 2)), Yr]])
    a, r = disk_K
    F = A @ Q - B @ Y - a * Q
    cons = [Qr >> np.eye(2), _sym(cp.bmat([[r * Q, F.T], [F, r * Q]])) >> 0,
            _sym(cp.bmat([[cp.reshape(mu, (1, 1), order="C"), Yr], [Yr.T, Qr]])) >> 0]
    if not solved(cp.Problem(cp.Minimize(mu), cons)):
        raise RuntimeError("no K in the disk")
    K = (Yr.value @ np.linalg.inv(Qr.value))[0]
    b = model.B[1, 0]
    Ae = np.array([[1.0, spec.Ts, 0.0], [0.0, 1.0, b], [0.0, 0.0, 1.0]])
    Ce = np.array([[1.0, 0.0, 0.0]])
    Po = cp.Variable((3, 3), symmetric=True)
    Zh = cp.Variable((3, 1))
    mu = cp.Variable()
    a, r = disk_H
    F = Po @ Ae - Zh @ Ce - a * Po
    cons = [Po >> np.eye(3), _sym(cp.bmat([[r * Po, F.T], [F, r * Po]])) >> 0,
            _sym(cp.bmat([[cp.reshape(mu, (1, 1), order="C"), Zh.T], [Zh, Po]])) >> 0]
    if not solved(cp.Problem(cp.Minimize(mu), cons)):
        raise RuntimeError("no observer gain in the disk")
    h = np.linalg.solve(Po.value, Zh.value)[:, 0]
    return np.array([K[0], K[1], h[0], h[1], h[2]])


# --------------------------------------------------------------------------------------------
# The certificate that ships with the design, and its check (eqs. (S11)-(S12))
# --------------------------------------------------------------------------------------------
@dataclass
class SynthesisDesign:
    """The synthesised gains with their certificates.

    Attributes
    ----------
    spec : SynthesisSpec
    theta : ndarray (5,)
        Roll/pitch gains (k_angle, k_rate, h_angle, h_rate, h_fault).
    delay : DelayDesign
        The design in `delay_design`'s form (gains, D_m, rate box) with the per-constant-delay
        certificate (C1) for the delays 0..h over the box (`constant_delay`, both blocks).
    P_n : ndarray (5 + D_m,)^2
        Noise certificate (S7): P_n > A^T P_n A + u^T u and noise_var G^T P_n G <= noise_bound^2.
    noise_bound : float
        Torque noise std bound [N m] P_n certifies.
    P_e : ndarray
        Objective certificate (S6): P_e > A^T P_e A + c c^T, ISE <= w0^T P_e w0 = ise_bound.
    ise_bound : float
        [rad^2 steps].
    notes : dict
        Figures for the docs (journal summary, timings, linear figures).
    """

    spec: SynthesisSpec
    theta: np.ndarray
    delay: DelayDesign
    P_n: np.ndarray
    noise_bound: float
    P_e: np.ndarray
    ise_bound: float
    notes: dict = field(default_factory=dict)

    def save(self, path) -> None:
        path = Path(path)
        tmp = path.with_name(path.name + ".part.npz")
        self.delay.save(tmp)
        with np.load(tmp, allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
        os.remove(tmp)
        arrays.update(syn_theta=np.asarray(self.theta, float), syn_P_n=self.P_n, syn_noise_bound=self.noise_bound,
                      syn_P_e=self.P_e, syn_ise_bound=self.ise_bound,
                      syn_spec_json=np.array(json.dumps(asdict(self.spec))),
                      syn_notes_json=np.array(json.dumps(self.notes)))
        out = path.with_name(path.name + ".tmp.npz")
        np.savez_compressed(out, **arrays)
        os.replace(out, path)

    @classmethod
    def load(cls, path) -> SynthesisDesign:
        delay = DelayDesign.load(path)
        with np.load(path, allow_pickle=False) as f:
            sp = json.loads(str(f["syn_spec_json"]))
            sp["yaw"] = tuple(sp["yaw"])
            return cls(SynthesisSpec(**sp), f["syn_theta"].copy(), delay, f["syn_P_n"].copy(),
                       float(f["syn_noise_bound"]), f["syn_P_e"].copy(), float(f["syn_ise_bound"]),
                       json.loads(str(f["syn_notes_json"])))


def _gramian_margin(A: np.ndarray, o: np.ndarray, P: np.ndarray) -> float:
    """lambda_min(P - A^T P A - o o^T) / ||P|| (> 0: P bounds the Gramian strictly)."""
    M = P - A.T @ P @ A - np.outer(o, o)
    return float(np.linalg.eigvalsh(_sym(M))[0] / np.linalg.norm(P, 2))


def noise_certificate(theta, spec: SynthesisSpec, slack: float = 1e-4) -> tuple[np.ndarray, float]:
    """(P_n, bound): the torque-noise Gramian with a strict slack and the std it certifies [N m]."""
    ax = hover_axis(spec)
    A = ax.A(theta)
    P = gramian_bound(A, ax.u(theta)[0], slack)
    G = ax.G(theta)[:, 0]
    return P, float(np.sqrt(spec.noise_var * G @ P @ G)) * (1 + 1e-9)


def objective_certificate(theta, spec: SynthesisSpec, slack: float = 1e-4) -> tuple[np.ndarray, float]:
    """(P_e, bound): the angle Gramian with a strict slack and the ISE bound w0^T P_e w0 [rad^2 steps]."""
    ax = hover_axis(spec)
    P = gramian_bound(ax.A(theta), ax.c, slack)
    return P, float(ax.w0 @ P @ ax.w0) * (1 + 1e-9)


def certify_synthesis(spec: SynthesisSpec, theta, notes: dict | None = None, progress=print,
                      params: QuadrotorParams = TABLE2) -> SynthesisDesign:
    """The a-posteriori certificate of gains (S11): (C1) per constant delay 0..h over the box
    (`constant_delay.certify_constant_delays`, minutes), the noise and objective Gramians."""
    theta = np.asarray(theta, float)
    rp, yaw = AxisGains(*theta), AxisGains(*spec.yaw)
    V = rate_vertices(spec.rate_bound)
    notes = dict(notes or {})
    notes["linear"] = line_axis_figures(theta, spec.model_delay, spec.fault, params, spec.noise_var)
    design = DelayDesign(rp, yaw, spec.h, spec.rate_bound, spec.Ts, {}, {}, V, notes, spec.model_delay)
    t0 = time.perf_counter()
    K, H = design.gains()
    blocks = line_blocks(K, H, spec.model_delay, spec.model(params), params)
    design.constant = certify_constant_delays(blocks, range(spec.h + 1), spec.rate_bound, progress)
    notes["constant_solve_time_s"] = time.perf_counter() - t0
    P_n, nb = noise_certificate(theta, spec)
    P_e, eb = objective_certificate(theta, spec)
    return SynthesisDesign(spec, theta, design, P_n, nb, P_e, eb, notes)


@dataclass
class SynthesisReport:
    """`verify_synthesis`: the delay certificate's report, the Gramian margins (> 0 hold),
    whether the stored bounds meet the spec (noise, k_angle) and the gains match the file."""

    delay: object
    noise_margin: float
    noise_bound: float
    ise_margin: float
    ise_bound: float
    meets_spec: bool
    ok: bool

    def __str__(self) -> str:
        return (f"{self.delay}; torque noise <= {self.noise_bound:.4f} N m (Gramian margin {self.noise_margin:.2e}); "
                f"ISE <= {self.ise_bound:.5g} rad^2 steps (margin {self.ise_margin:.2e}); meets spec "
                f"{self.meets_spec}; ok = {self.ok}")


def verify_synthesis(design: SynthesisDesign, params: QuadrotorParams = TABLE2) -> SynthesisReport:
    """Plain numpy from the stored matrices: the delay certificate (`delay_design.verify_delay_certificate`:
    (C1) per delay 0..h over the box on the whole loop rebuilt from the stored gains, the spectral
    radius at every delay and vertex), the noise certificate (S7) and the objective bound (S6)."""
    spec, theta = design.spec, np.asarray(design.theta, float)
    rep = verify_delay_certificate(design.delay, params)
    same = bool(np.array_equal(design.delay.rp.as_array(), theta))
    ax = hover_axis(spec, params)
    A = ax.A(theta)
    try:
        np.linalg.cholesky(design.P_n)
        np.linalg.cholesky(design.P_e)
        nm = _gramian_margin(A, ax.u(theta)[0], design.P_n)
        em = _gramian_margin(A, ax.c, design.P_e)
    except np.linalg.LinAlgError:
        nm = em = -np.inf
    G = ax.G(theta)[:, 0]
    noise_ok = spec.noise_var * G @ design.P_n @ G <= design.noise_bound ** 2
    ise_ok = ax.w0 @ design.P_e @ ax.w0 <= design.ise_bound
    meets = bool(design.noise_bound <= spec.torque_noise_max and theta[0] <= spec.k_angle_max)
    ok = bool(rep.ok and same and nm > 0 and em > 0 and noise_ok and ise_ok)
    return SynthesisReport(rep, nm, design.noise_bound, em, design.ise_bound, meets, ok)


def journal_summary(start, journal: list, spec: SynthesisSpec) -> dict:
    """The run for the design's notes: the objective (S6) [rad^2 steps] at the start and after
    each accepted step (the last is the stored gains'), the gains, the steps' seconds, the
    rejections and the synthesis delays at the end."""
    ax = hover_axis(spec)
    ok = [e for e in journal if e["ok"]]
    return dict(start=[float(x) for x in start], ise=[fault_ise(start, ax)] + [e["ise"] for e in ok],
                theta=[e["theta"] for e in ok], seconds=[e["seconds"] for e in journal],
                rejected=[e["why"] for e in journal if not e["ok"]], delays=ok[-1]["delays"] if ok else [])


def _main() -> None:
    import argparse
    parser = argparse.ArgumentParser(description="LMI synthesis of QP_TUNING 2's roll/pitch gains with the delay "
                                                 "in the model (docs/delay_synthesis.md)")
    parser.add_argument("--start", choices=("separated", "search"), default="search",
                        help="search: QP_TUNING 2's search gains (the objective can only fall from them); "
                             "separated: the convex disk designs of K and H_e apart (S9)-(S10)")
    parser.add_argument("--steps", type=int, default=60, help="largest number of convex-concave steps")
    parser.add_argument("--minutes", type=float, default=30.0, help="time budget of the steps [min]")
    parser.add_argument("--journal", type=Path, default=None, help="write the steps' journal (JSON) here")
    parser.add_argument("--gains", type=float, nargs=N_THETA, default=None,
                        help="skip the synthesis: certify and store these gains")
    parser.add_argument("--out", type=Path, default=SYNTHESIS_FILE)
    args = parser.parse_args()
    spec = SynthesisSpec()
    t0 = time.perf_counter()
    journal: list = []
    start = np.array(args.gains) if args.gains else PREDICTOR_RP.as_array()
    if args.gains is None:
        start = separated_start(spec) if args.start == "separated" else PREDICTOR_RP.as_array()
        it, journal = synthesise(spec, start, max_steps=args.steps, budget_s=60.0 * args.minutes,
                                 progress=lambda m: print(m, flush=True))
        theta = it.theta
        if args.journal:
            args.journal.write_text(json.dumps(dict(start=list(map(float, start)), steps=journal), indent=1))
    else:
        theta = np.array(args.gains)
    print(f"[synth] synthesis {time.perf_counter() - t0:.0f} s; certifying gains {np.round(theta, 5)}")
    notes = dict(start=args.start if args.gains is None else "given", synthesis_s=time.perf_counter() - t0,
                 steps=len(journal), journal=journal_summary(start, journal, spec))
    design = certify_synthesis(spec, theta, notes=notes)
    report = verify_synthesis(design)
    print(report)
    if not report.ok:
        raise SystemExit("the certificate failed its independent check")
    design.save(args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    _main()
