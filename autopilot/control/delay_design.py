"""The inner loop certified with the command delay in it (docs/delay_design.md, issue 22).

The paper's design (`autopilot.control.lmi_design`) has no delay. A command that reaches the
plant tau steps late enters the discrete model (5) as x_{k+1} = A(x_k) x_k + B (u_{k-tau} + d)
while the observer (6) predicts with the newest command u_k, as the flight controller does:
with w = [x; z^] the loop is w_{k+1} = A0(x) w_k + A1 w_{k-tau_k} (`delay_split`).

Certificate (`certify`, doc eq. (D6)): a Lyapunov-Krasovskii functional with a decay rate lam,
P, S, R, S12 from one SDP per lam (cvxpy + Clarabel) at the vertices of the rate box, so that
V_{k+1} <= lam^2 V_k for every delay sequence in 0..h, constant or not. With I_3 = 0 and
per-axis gains the loop splits into a roll/pitch block (coupled through psi_dot) and a yaw
block, solved apart. `verify_delay_certificate` re-checks the stored matrices in numpy and
then the conclusion on the delay-line form (`delayed_loop_matrix`: the last h commands as
states, one matrix per constant delay).

Per constant delay (`constant_certificate`, doc eq. (C1), `autopilot.control.constant_delay`):
P_tau and lam_tau of the delay-line loop over the rate box, one small SDP per delay: constant
delays, any rate trajectory in the box; what certifies QP_TUNING 2's roll/pitch block to 30 ms.

Shipped: the certificate of the vehicle's LMI loop (`lmi_design.VEHICLE_SPEC`, QP_TUNING 1),
`VEHICLE_DELAY_FILE`, made by ``python -m autopilot.control.delay_design``; QP_TUNING 2's,
`PREDICTOR_DELAY_FILE` (``--predictor``); its EKF-LQR's (``--ekf``, `ekf_predictor`); QP_TUNING 3's
lean modes (a gyro judged noisy), `TUNING3_LEAN_FILE` and the EKF-LQR's (``--tuning3-lean``). The per-axis
search `search_gains` / `tradeoff` (``--tradeoff``) measures how much fault rejection a delay
margin costs: the doc's sec. 4, where the targets of issue 22 are shown to conflict.
"""
from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import scipy.linalg as sla

from autopilot.control.attitude_model import N_U, N_X, AttitudeModel, discrete_A, rate_vertices
from autopilot.control.constant_delay import (
    ConstantDelayCertificate,
    ConstantDelayReport,
    certify_constant_delays,
    constant_delay_report,
    solved,
)
from quadwire.airframe import PAPER_ANGLE_NOISE_VAR, TABLE2, QuadrotorParams

DESIGN_DIR = Path(__file__).resolve().parent / "designs"
N_Z = N_X + N_U


@dataclass(frozen=True)
class AxisGains:
    """Gains of one axis: K = [k_angle, k_rate], H_e column [h_angle, h_rate, h_fault]."""

    k_angle: float
    k_rate: float
    h_angle: float
    h_rate: float
    h_fault: float

    def as_array(self) -> np.ndarray:
        return np.array([self.k_angle, self.k_rate, self.h_angle, self.h_rate, self.h_fault])


def gains_matrices(rp: AxisGains, yaw: AxisGains) -> tuple[np.ndarray, np.ndarray]:
    """(K (3x6), H_e (9x3)) of per-axis gains, roll and pitch tied."""
    K, H = np.zeros((N_U, N_X)), np.zeros((N_Z, 3))
    for a, g in ((0, rp), (1, rp), (2, yaw)):
        K[a, 2 * a], K[a, 2 * a + 1] = g.k_angle, g.k_rate
        H[2 * a, a], H[2 * a + 1, a], H[N_X + a, a] = g.h_angle, g.h_rate, g.h_fault
    return K, H


def axis_gains_of(K: np.ndarray, H_e: np.ndarray) -> tuple[AxisGains, AxisGains]:
    """(roll/pitch, yaw) gains of a per-axis design with roll and pitch tied (lmi_design's
    "per_axis" structure); ValueError for any other."""
    rp, yaw = (AxisGains(float(K[a, 2 * a]), float(K[a, 2 * a + 1]), float(H_e[2 * a, a]),
                         float(H_e[2 * a + 1, a]), float(H_e[N_X + a, a])) for a in (0, 2))
    pitch = AxisGains(float(K[1, 2]), float(K[1, 3]), float(H_e[2, 1]), float(H_e[3, 1]), float(H_e[N_X + 1, 1]))
    K2, H2 = gains_matrices(rp, yaw)
    if pitch != rp or not (np.array_equal(K2, K) and np.array_equal(H2, H_e)):
        raise ValueError("the gains are not per axis with roll and pitch tied")
    return rp, yaw


def predictor_law(K: np.ndarray, D: int, model: AttitudeModel) -> tuple[np.ndarray, np.ndarray]:
    """(K_z (3x9), K_l (3x3D)) of the delay-line law (docs/delay_design.md, eq. (D9)),

        u_k = M x_d - K x^_{k+D|k} - d^_k = M x_d - K_z z^_k - K_l [u_{k-1}; ..; u_{k-D}]
        x^_{k+D|k} = A~^D x^_k + sum_{j=0}^{D-1} A~^{D-1-j} B (u_{k-D+j} + d^_k)

    the state feedback (7) on the state predicted over the D steps the commands issued but
    not yet acting take (the observer's model A~ = A(0), B). D = 0: K_z = [K, I], K_l empty."""
    A, B = model.A_nom, model.B
    Kz = np.zeros((N_U, N_Z))
    Kl = np.zeros((N_U, N_U * D))
    Kz[:, :N_X] = K @ np.linalg.matrix_power(A, D)
    Kz[:, N_X:] = np.eye(N_U)
    for j in range(D):
        c = K @ np.linalg.matrix_power(A, D - 1 - j) @ B
        lag = D - j                                   # the term of u_{k-lag}
        Kl[:, N_U * (lag - 1):N_U * lag] += c
        Kz[:, N_X:] += c
    return Kz, Kl


def delayed_loop_matrix(K: np.ndarray, H_e: np.ndarray, rates, delay: int, D: int,
                        model: AttitudeModel, params: QuadrotorParams = TABLE2,
                        model_delay: int = 0) -> np.ndarray:
    """cal_A(x, tau) of the loop w = [x; z^; u_{k-1} .. u_{k-D}] (module text), set-points 0.

    Parameters
    ----------
    K, H_e : ndarray (3, 6), (9, 3)
        Gains of law (7) and observer (6).
    rates : array_like (3,)
        (phi_dot, theta_dot, psi_dot) of A(x) [rad/s].
    delay : int
        Steps tau in 0..D the plant's command is late.
    D : int
        Length of the delay line (states), >= model_delay.
    model : AttitudeModel
        The nominal model (6) at Ts.
    model_delay : int
        The delay D_m of the flight controller's model (eqs. (D8)-(D9)): the observer predicts
        with u_{k-D_m} and the law feeds back the state predicted D_m steps ahead. 0: the
        paper's loop (the observer predicts with the newest command).

    Returns
    -------
    ndarray (15 + 3 D, 15 + 3 D)
    """
    if not 0 <= delay <= D or not 0 <= model_delay <= D:
        raise ValueError(f"delays {delay}, {model_delay} outside 0..{D}")
    n = N_X + N_Z + N_U * D
    x, z, buf = slice(0, N_X), slice(N_X, N_X + N_Z), N_X + N_Z
    Kz, Kl = predictor_law(K, model_delay, model)
    U = np.zeros((N_U, n))                     # u_k = -K_z z^ - K_l line
    U[:, z] = -Kz
    U[:, buf:buf + N_U * model_delay] = -Kl

    def acting(lag):                           # u_{k-lag} as rows over w
        if lag == 0:
            return U
        E = np.zeros((N_U, n))
        E[:, buf + N_U * (lag - 1):buf + N_U * lag] = np.eye(N_U)
        return E
    M = np.zeros((n, n))
    M[x, x] = discrete_A(np.asarray(rates, float), model.Ts, params)
    M[x] += model.B @ acting(delay)
    # observer (D8): z^+ = A~_e z^ + B~_e u_{k-D_m} + H_e (C x - C_e z^)
    M[z, z] = model.A_e - H_e @ model.C_e
    M[z] += model.B_e @ acting(model_delay)
    M[z, x] += H_e @ model.C
    if D > 0:
        M[buf:buf + N_U] = U
        for i in range(1, D):
            M[buf + N_U * i:buf + N_U * (i + 1), buf + N_U * (i - 1):buf + N_U * i] = np.eye(N_U)
    return M


# --------------------------------------------------------------------------------------------
# Certificate: a Lyapunov-Krasovskii functional over the rate vertices and delays 0..h
# --------------------------------------------------------------------------------------------
def delay_split(K: np.ndarray, H_e: np.ndarray, rates, model: AttitudeModel,
                params: QuadrotorParams = TABLE2, model_delay: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(A0, A1) of w_{k+1} = A0 w_k + A1 w_{k-tau} (eq. (D2), (D10)): w = [x; z^] (15) for the
    paper's loop, w = [x; z^; u_{k-1}; ..; u_{k-D_m}] (15 + 3 D_m) with the delay in the model;
    A1 carries the plant's delayed command B u_{k-tau}, a linear function of w_{k-tau}."""
    n = N_X + N_Z + N_U * model_delay
    A0 = delayed_loop_matrix(K, H_e, rates, 0, model_delay, model, params, model_delay)
    U = np.zeros((N_U, n))
    Kz, Kl = predictor_law(K, model_delay, model)
    U[:, N_X:N_X + N_Z] = -Kz
    U[:, N_X + N_Z:] = -Kl
    A0[:N_X] = 0.0                              # the plant's command is the delayed one
    A0[:N_X, :N_X] = discrete_A(np.asarray(rates, float), model.Ts, params)
    A1 = np.zeros((n, n))
    A1[:N_X] = model.B @ U
    return A0, A1


def axis_blocks(model_delay: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Indices of w = [x; z^; line] in the roll/pitch block and in the yaw block."""
    line = N_X + N_Z + N_U * np.arange(model_delay)
    rp = [0, 1, 2, 3, N_X + 0, N_X + 1, N_X + 2, N_X + 3, N_X + 6, N_X + 7]
    yaw = [4, 5, N_X + 4, N_X + 5, N_X + 8]
    return (np.array(rp + sorted(list(line) + list(line + 1)), dtype=int),
            np.array(yaw + list(line + 2), dtype=int))


def lkf_matrix(A0, A1, P, S, R, S12, h: int, lam: float) -> np.ndarray:
    """Psi of the functional (docs/delay_design.md, eq. (D6)) in xi = [w_k; w_{k-tau}; w_{k-h}]:

        Psi = Abar^T P Abar - lam^2 E1^T P E1 + E1^T S E1 - lam^(2h) E3^T S E3
              + h^2 (Abar - E1)^T R (Abar - E1) - lam^(2h) F^T [[R, S12], [S12^T, R]] F

    with Abar = [A0, A1, 0], F = [[I, -I, 0], [0, I, -I]]. Psi <= 0 (and P, S, R > 0,
    [[R, S12], [S12^T, R]] >= 0) gives V_{k+1} <= lam^2 V_k for every delay sequence in 0..h.
    Works on numpy arrays and on cvxpy expressions (P, S, R, S12 variables).
    """
    n = A0.shape[0]
    I, Z = np.eye(n), np.zeros((n, n))
    Abar = np.hstack([A0, A1, Z])
    E1, E3 = np.hstack([I, Z, Z]), np.hstack([Z, Z, I])
    F = np.block([[I, -I, Z], [Z, I, -I]])
    D1 = Abar - E1
    w = lam ** (2 * h)
    try:
        import cvxpy as cp
        Rbar = cp.bmat([[R, S12], [S12.T, R]]) if isinstance(R, cp.Expression) else np.block([[R, S12], [S12.T, R]])
    except ImportError:  # numpy only
        Rbar = np.block([[R, S12], [S12.T, R]])
    return (Abar.T @ P @ Abar - lam ** 2 * (E1.T @ P @ E1) + E1.T @ S @ E1 - w * (E3.T @ S @ E3)
            + h ** 2 * (D1.T @ R @ D1) - w * (F.T @ Rbar @ F))


def _lkf_feasible(pairs, h: int, lam: float, eps: float = 1e-7):
    """Solve the LKF LMIs for the (A0, A1) pairs (scaled states); (P, S, R, S12) or None."""

    import cvxpy as cp
    n = pairs[0][0].shape[0]
    P = cp.Variable((n, n), symmetric=True)
    S = cp.Variable((n, n), symmetric=True)
    R = cp.Variable((n, n), symmetric=True)
    S12 = cp.Variable((n, n))
    I = np.eye(n)
    cons = [P >> I, S >> eps * I, R >> eps * I, cp.bmat([[R, S12], [S12.T, R]]) >> 0]
    for A0, A1 in pairs:
        Psi = lkf_matrix(A0, A1, P, S, R, S12, h, lam)
        cons.append(0.5 * (Psi + Psi.T) << -eps * np.eye(3 * n))
    prob = cp.Problem(cp.Minimize(0), cons)
    if not solved(prob) or P.value is None:
        return None
    sol = tuple(0.5 * (v.value + v.value.T) for v in (P, S, R)) + (S12.value,)
    return sol if _lkf_check(pairs, h, lam, *sol) > 0 else None


def _lkf_check(pairs, h, lam, P, S, R, S12) -> float:
    """Smallest margin of the LKF conditions (> 0: all hold strictly), relative to ||P||."""
    scale = np.linalg.norm(P, 2)
    m = min(np.linalg.eigvalsh(P)[0], np.linalg.eigvalsh(S)[0], np.linalg.eigvalsh(R)[0],
            np.linalg.eigvalsh(np.block([[R, S12], [S12.T, R]]))[0])
    for A0, A1 in pairs:
        Psi = lkf_matrix(A0, A1, P, S, R, S12, h, lam)
        m = min(m, -np.linalg.eigvalsh(0.5 * (Psi + Psi.T))[-1])
    return float(m / scale)


def certify_block(pairs, h: int, tol: float = 1e-4, progress=None):
    """Smallest decay rate lam (bisection in (lam_lo, 1)) with a feasible LKF for delays 0..h.

    States are scaled by sqrt(diag) of the Lyapunov matrix of A0 + A1 (delay 0) first.
    Returns (lam, dict(P, S, R, S12) in original coordinates) or (inf, None)."""
    A = pairs[0][0] + pairs[0][1]
    rho0 = np.abs(np.linalg.eigvals(A)).max()
    if rho0 >= 1.0:
        return np.inf, None
    P0 = sla.solve_discrete_lyapunov((A / (0.5 * (1 + rho0))).T, np.eye(A.shape[0]))
    t = np.sqrt(np.diag(P0))
    t = t / t.min()
    scaled = [((A0 * t[:, None]) / t[None, :], (A1 * t[:, None]) / t[None, :]) for A0, A1 in pairs]
    lo, hi = rho0, 1.0
    best = _lkf_feasible(scaled, h, hi)
    if progress:
        progress(f"    lam 1: {'feasible' if best is not None else 'infeasible'}")
    if best is None:
        return np.inf, None
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        sol = _lkf_feasible(scaled, h, mid)
        if progress:
            progress(f"    lam {mid:.6f}: {'feasible' if sol is not None else 'infeasible'}")
        if sol is not None:
            best, hi = sol, mid
        else:
            lo = mid
    Ti = np.diag(t)     # w~ = T w: a quadratic form X~ in w~ is T X~ T in w
    P, S, R, S12 = (Ti @ X @ Ti for X in best)
    c = np.linalg.eigvalsh(P)[0]
    # Psi decreases with lam (its lam terms are negative semi-definite): quoting the rate one
    # tolerance above the last feasible one makes the stored certificate strict by a margin
    # round-off cannot undo
    lam = min(hi + tol, 0.5 * (hi + 1.0))
    return lam, dict(P=P / c, S=S / c, R=R / c, S12=S12 / c)


def block_pairs(K, H_e, vertices, model, params=TABLE2, model_delay: int = 0):
    """Distinct (A0, A1) pairs of the roll/pitch and yaw blocks over the vertices, and the
    largest entry coupling the blocks (0 when the loop splits)."""
    rp, yaw = axis_blocks(model_delay)
    out = {"rp": [], "yaw": []}
    leak = 0.0
    for v in vertices:
        A0, A1 = delay_split(K, H_e, v, model, params, model_delay)
        for X in (A0, A1):
            leak = max(leak, np.abs(X[np.ix_(rp, yaw)]).max(), np.abs(X[np.ix_(yaw, rp)]).max())
        for key, idx in (("rp", rp), ("yaw", yaw)):
            pair = (A0[np.ix_(idx, idx)], A1[np.ix_(idx, idx)])
            if not any(np.array_equal(pair[0], q[0]) and np.array_equal(pair[1], q[1]) for q in out[key]):
                out[key].append(pair)
    return out, leak


@dataclass
class DelayDesign:
    """Per-axis gains and their certificate over the rate box and the delays 0..h.

    Attributes
    ----------
    rp, yaw : AxisGains
    h : int
        Largest command delay certified [steps of Ts].
    rate_bound : float
        Half-width of the rate box the delay certificate covers [rad/s].
    Ts : float
    lkf : dict
        {"rp": {P, S, R, S12}, "yaw": {...}}: the functional's matrices per block (original
        coordinates of w = [x; z^] restricted to the block, `axis_blocks`).
    decay : dict
        {"rp": lam, "yaw": lam}: V_{k+1} <= lam^2 V_k along every delay sequence in 0..h.
    vertices : ndarray (n, 3)
        Rate vertices checked [rad/s].
    notes : dict
        Figures of the search and of the checks, for the docs.
    model_delay : int
        D_m of the flight controller's model [steps] (eqs. (D8)-(D9)); 0: the paper's loop.
    constant : ConstantDelayCertificate or None
        Per constant delay, P_tau and lam_tau of the delay-line loop over the rate box
        (`autopilot.control.constant_delay`, doc eq. (C1)): constant delays, any rate trajectory.
    """

    rp: AxisGains
    yaw: AxisGains
    h: int
    rate_bound: float
    Ts: float
    lkf: dict
    decay: dict
    vertices: np.ndarray
    notes: dict = field(default_factory=dict)
    model_delay: int = 0
    constant: ConstantDelayCertificate | None = None

    def gains(self) -> tuple[np.ndarray, np.ndarray]:
        return gains_matrices(self.rp, self.yaw)

    def inner_loop(self, prefilter: bool = True):
        """The inner loop that flies these gains: `autopilot.control.predictor_loop.PredictorStateFeedback`
        with model_delay >= 1, the paper's `ObserverStateFeedback` with 0."""
        from autopilot.control.inner_loop import ObserverStateFeedback
        from autopilot.control.predictor_loop import PredictorStateFeedback
        K, H = self.gains()
        model = AttitudeModel.from_params(self.Ts)
        key = f"delay-line-{self.model_delay}-{K[1, 2]:.6g}"
        if self.model_delay == 0:
            return ObserverStateFeedback(K, H, model, prefilter, name="lmi", design_key=key)
        return PredictorStateFeedback(K, H, self.model_delay, model, prefilter, name="lmi", design_key=key)

    def save(self, path) -> None:
        path = Path(path)
        K, H = self.gains()
        arrays = dict(K=K, H_e=H, h=np.int64(self.h), rate_bound=self.rate_bound, Ts=self.Ts,
                      vertices=self.vertices, model_delay=np.int64(self.model_delay),
                      decay_rp=self.decay.get("rp", np.nan), decay_yaw=self.decay.get("yaw", np.nan),
                      gains_json=np.array(json.dumps({"rp": asdict(self.rp), "yaw": asdict(self.yaw)})),
                      notes_json=np.array(json.dumps(self.notes)))
        for blk, mats in self.lkf.items():
            for name, X in mats.items():
                arrays[f"{name}_{blk}"] = X
        if self.constant is not None:
            arrays.update(self.constant.arrays())
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, **arrays)
        os.replace(tmp, path)

    @classmethod
    def load(cls, path) -> DelayDesign:
        with np.load(path, allow_pickle=False) as f:
            g = json.loads(str(f["gains_json"]))
            lkf = {blk: {n: f[f"{n}_{blk}"].copy() for n in ("P", "S", "R", "S12")} for blk in ("rp", "yaw")
                   if f"P_{blk}" in f.files}
            return cls(rp=AxisGains(**g["rp"]), yaw=AxisGains(**g["yaw"]), h=int(f["h"]),
                       rate_bound=float(f["rate_bound"]), Ts=float(f["Ts"]), lkf=lkf,
                       decay={b: float(f[f"decay_{b}"]) for b in ("rp", "yaw") if f"P_{b}" in f.files},
                       vertices=f["vertices"].copy(), notes=json.loads(str(f["notes_json"])),
                       model_delay=int(f["model_delay"]) if "model_delay" in f.files else 0,
                       constant=ConstantDelayCertificate.from_arrays(
                           {k: f[k] for k in f.files if k.startswith("cd_")}))


def certify(rp: AxisGains, yaw: AxisGains, h: int, rate_bound: float = 2 * np.pi, Ts: float = 1e-3,
            params: QuadrotorParams = TABLE2, progress=print, notes: dict | None = None,
            model_delay: int = 0, tol: float = 1e-4) -> DelayDesign:
    """The LKF certificate of per-axis gains over the rate box and the delays 0..h, for the
    loop with `model_delay` steps in the flight controller's model (0: the paper's loop)."""
    model = AttitudeModel.from_params(Ts, params)
    K, H = gains_matrices(rp, yaw)
    V = rate_vertices(rate_bound)
    pairs, leak = block_pairs(K, H, V, model, params, model_delay)
    if leak != 0.0:
        raise ValueError("the loop does not split into roll/pitch and yaw (I_3 != 0 or gains not per axis)")
    lkf, decay = {}, {}
    for blk in ("rp", "yaw"):
        progress(f"[delay] {blk}: {len(pairs[blk])} vertex LMIs of size {3 * pairs[blk][0][0].shape[0]}, h = {h}")
        decay[blk], lkf[blk] = certify_block(pairs[blk], h, tol=tol, progress=progress)
        if lkf[blk] is None:
            raise RuntimeError(f"no delay certificate for the {blk} block up to {h} steps")
        progress(f"[delay] {blk}: decay rate {decay[blk]:.6f}")
    return DelayDesign(rp, yaw, h, rate_bound, Ts, lkf, decay, V, notes or {}, model_delay)


@dataclass
class DelayCertificateReport:
    """Outcome of `verify_delay_certificate` (plain numpy, from the stored matrices).

    lkf_margin: smallest relative margin of the LKF conditions over the vertices (> 0 holds);
    certified: the blocks with a stored functional (time-varying delays 0..h);
    constant: the per-delay certificate's check (`constant_delay.ConstantDelayReport`; None
    when none is stored): constant delays, any rate trajectory in the box;
    max_spectral_radius: of the delay-line loop (`delayed_loop_matrix`) over the vertices and
    every constant delay 0..h (< 1 required: an independent check of the conclusion).
    ok: every stored matrix checks, the spectral radius is below 1, and each block is
    certified over 0..h, by the functional or, for constant delays, by P_tau: QP_TUNING 2's
    roll/pitch block (its functional holds only to h = 10, docs/delay_design.md sec. 5) is
    certified for constant delays 0..30, not for delays that change from step to step."""

    decay: dict
    lkf_margin: float
    max_spectral_radius: float
    n_vertices: int
    h: int
    ok: bool
    certified: tuple = ("rp", "yaw")
    constant: ConstantDelayReport | None = None

    @property
    def time_varying(self) -> tuple:
        """The blocks certified for delays that change from step to step (the functional)."""
        return self.certified if self.lkf_margin > 0 else ()

    def __str__(self) -> str:
        rates = ", ".join(f"{'roll/pitch' if b == 'rp' else b} {self.decay[b]:.6f}" for b in self.certified)
        const = f"; {self.constant}" if self.constant is not None else "; no per-delay certificate"
        return (f"delay certificate, delays 0..{self.h} steps, {self.n_vertices} rate vertices: time-varying "
                f"delays (functional): decay rate {rates or 'none (no functional stored)'}, LKF margin "
                f"{self.lkf_margin:.3e}{const}; max spectral radius at constant delays "
                f"{self.max_spectral_radius:.6f}; ok = {self.ok}")


def verify_delay_certificate(design: DelayDesign, params: QuadrotorParams = TABLE2) -> DelayCertificateReport:
    """Rebuild (A0, A1) at every stored vertex from the stored gains and check the stored
    functional's conditions (`lkf_matrix`) at the stored decay rates; the stored per-delay
    certificate (`constant_delay.check_constant_delays`: P_tau > 0 and ||M(v)||_P < lam_tau
    at both rate vertices of each delay's box, the whole loop); then, independently, the
    spectral radius of the delay-line loop at every constant delay 0..h."""
    model = AttitudeModel.from_params(design.Ts, params)
    K, H = design.gains()
    D = design.model_delay
    pairs, leak = block_pairs(K, H, design.vertices, model, params, D)
    certified = tuple(b for b in ("rp", "yaw") if b in design.lkf)
    margin = -np.inf if leak != 0.0 or not certified else min(
        _lkf_check(pairs[b], design.h, design.decay[b], *(design.lkf[b][n] for n in ("P", "S", "R", "S12")))
        for b in certified)
    const = None
    if design.constant is not None:
        const = constant_delay_report(design.constant, line_blocks(K, H, D, model, params), design.rate_bound)
    srad = 0.0
    for v in design.vertices:
        for tau in range(design.h + 1):
            M = delayed_loop_matrix(K, H, v, tau, max(design.h, D), model, params, D)
            srad = max(srad, float(np.abs(np.linalg.eigvals(M)).max()))
    functional_ok = not certified or (margin > 0 and max(design.decay[b] for b in certified) < 1.0)
    constant_ok = const is None or not const.failed
    covered = len(certified) == 2 or (const is not None and const.covers(design.h))
    ok = bool(functional_ok and constant_ok and covered and srad < 1.0)
    return DelayCertificateReport(dict(design.decay), float(margin), srad, len(design.vertices), design.h, ok,
                                  certified, const)


# --------------------------------------------------------------------------------------------
# Gain search on one axis (the loop at hover, where the axes decouple)
# --------------------------------------------------------------------------------------------
def axis_loop(g, b: float, delay: int, Ts: float = 1e-3) -> np.ndarray:
    """One axis of `delayed_loop_matrix` at hover, w = [angle, rate, angle^, rate^, d^, line],
    with the delay line only as long as `delay`; b = Ts l / I [1/(kg m^2) s]."""
    ka, kr, ha, hr, hf = g
    n = 5 + delay
    A = np.zeros((n, n))
    u = np.zeros(n)
    u[2], u[3], u[4] = -ka, -kr, -1.0
    A[0, 0] = A[1, 1] = A[2, 2] = A[3, 3] = A[4, 4] = 1.0
    A[0, 1] = A[2, 3] = Ts
    A[3, 4] = b
    if delay == 0:
        A[1] += b * u
    else:
        A[1, 4 + delay] += b
        A[5] = u
        for i in range(1, delay):
            A[5 + i, 4 + i] = 1.0
    A[3] += b * u
    for r, h in ((2, ha), (3, hr), (4, hf)):
        A[r, 0] += h
        A[r, 2] -= h
    return A


def axis_figures(g, b: float, fault: float, noise_var: float = PAPER_ANGLE_NOISE_VAR,
                 seconds: float = 1.0, Ts: float = 1e-3) -> dict:
    """Peak angle [deg] after a fault torque step [N m] (no delay), torque noise std [N m] from
    the angle noise, and the first unstable delay [steps] of one axis."""
    A = axis_loop(g, b, 0, Ts)
    x = np.zeros(5)
    peak = 0.0
    for _ in range(int(seconds / Ts)):
        x = A @ x
        x[1] += b * fault
        peak = max(peak, abs(x[0]))
    G = np.array([0, 0, g[2], g[3], g[4]])
    S = sla.solve_discrete_lyapunov(A, noise_var * np.outer(G, G))
    u = np.array([0, 0, -g[0], -g[1], -1.0])
    margin = 0
    while margin < 200 and np.abs(np.linalg.eigvals(axis_loop(g, b, margin + 1, Ts))).max() < 1.0:
        margin += 1
    return {"peak_deg": float(np.degrees(peak)), "torque_noise": float(np.sqrt(u @ S @ u)), "margin_steps": margin}


def _best_of_starts(cost, starts, k_angle_max: float, max_evaluations: int, fatol: float) -> np.ndarray:
    """Nelder-Mead on log(gains) from each start (k_angle capped below k_angle_max): the best gains."""
    import scipy.optimize
    best = None
    for start in starts:
        x0 = np.log(np.minimum(np.asarray(start, float), [0.9 * k_angle_max, np.inf, np.inf, np.inf, np.inf]))
        res = scipy.optimize.minimize(cost, x0, method="Nelder-Mead",
                                      options=dict(maxfev=max_evaluations, xatol=1e-4, fatol=fatol, adaptive=True))
        if best is None or res.fun < best.fun:
            best = res
    return np.exp(best.x)


def search_gains(starts, b: float, fault: float, D: int, torque_noise_max: float, k_angle_max: float = np.inf,
                 rho_max: float = 0.9995, Ts: float = 1e-3, max_evaluations: int = 1200) -> np.ndarray:
    """Per-axis gains minimising the peak angle after the fault torque (`axis_figures`) with
    the spectral radius below rho_max at the delays 0..D (every D/8-th), the torque noise
    below torque_noise_max [N m] and k_angle below k_angle_max [N m/rad] (Nelder-Mead in
    log(gains) from each start; the best result)."""

    def cost(log_g):
        g = np.exp(log_g)
        if g[0] > k_angle_max:
            return 200.0 + g[0]
        r = max(np.abs(np.linalg.eigvals(axis_loop(g, b, d, Ts))).max() for d in range(0, D + 1, max(1, D // 8)))
        if r > rho_max:
            return 100.0 + 1000.0 * (r - rho_max)
        fig = axis_figures(g, b, fault, seconds=0.5, Ts=Ts)
        return fig["peak_deg"] + 100.0 * max(0.0, fig["torque_noise"] - torque_noise_max)

    return _best_of_starts(cost, starts, k_angle_max, max_evaluations, 1e-6)


def tradeoff(delays=(20, 25, 30, 32), torque_noise_max: float = 0.3, k_angle_max: float = np.inf,
             params: QuadrotorParams = TABLE2, progress=print) -> list[dict]:
    """The pitch axis's best peak angle after -10 N m per delay target (docs/delay_design.md
    sec. 4): one row per target with the gains and `axis_figures`. Minutes per row."""
    from autopilot.control.lmi_design import flight_design, vehicle_design
    b = 1e-3 * params.l / params.I_y
    starts = [np.array(axis_gains_of(d.K, d.H_e)[0].as_array()) for d in (vehicle_design(), flight_design())]
    rows = []
    for D in delays:
        g = search_gains(starts, b, -10.0, D, torque_noise_max, k_angle_max)
        starts.append(g)
        row = {"D": D, "gains": [float(x) for x in g], **axis_figures(g, b, -10.0)}
        progress(f"[tradeoff] delays 0..{D}: peak {row['peak_deg']:.1f} deg, first unstable delay "
                 f"{row['margin_steps'] + 1} steps, torque noise {row['torque_noise']:.2f} N m, gains {np.round(g, 4)}")
        rows.append(row)
    return rows


# --------------------------------------------------------------------------------------------
# Gain search with the delay in the model (docs/delay_design.md sec. 5)
# --------------------------------------------------------------------------------------------
def line_axis_figures(g, model_delay: int, fault: float = -10.0, params: QuadrotorParams = TABLE2,
                      noise_var: float = PAPER_ANGLE_NOISE_VAR, seconds: float = 1.0) -> dict:
    """The pitch axis of the loop (D8)-(D9) at hover with the plant on time (the vehicle's actual
    delay, 0): peak angle [deg] after the fault torque step [N m] and the torque noise std [N m]
    of the angle noise; the roll/pitch gains g, yaw as the vehicle's."""
    model = AttitudeModel.from_params(1e-3, params)
    K, H = gains_matrices(AxisGains(*g), AxisGains(*g))
    rp, _ = axis_blocks(model_delay)
    M = delayed_loop_matrix(K, H, np.zeros(3), 0, model_delay, model, params, model_delay)[np.ix_(rp, rp)]
    b = model.B[3, 1]
    x = np.zeros(M.shape[0])
    peak = 0.0
    for _ in range(int(seconds / model.Ts)):
        x = M @ x
        x[3] += b * fault                       # pitch rate row of the block
        peak = max(peak, abs(x[2]))
    Kz, Kl = predictor_law(K, model_delay, model)
    n = N_X + N_Z + N_U * model_delay
    U, G = np.zeros((N_U, n)), np.zeros(n)
    U[:, N_X:N_X + N_Z], U[:, N_X + N_Z:] = -Kz, -Kl
    G[N_X:N_X + N_Z] = H[:, 1]                  # the pitch angle's noise through the observer
    u, G = U[1, rp], G[rp]
    S = sla.solve_discrete_lyapunov(M, noise_var * np.outer(G, G))
    return {"peak_deg": float(np.degrees(peak)), "torque_noise": float(np.sqrt(max(0.0, u @ S @ u)))}


def line_blocks(K: np.ndarray, H_e: np.ndarray, model_delay: int, model: AttitudeModel,
                params: QuadrotorParams = TABLE2):
    """(tau, psi_dot) -> (roll/pitch block, yaw block, L) of `delayed_loop_matrix` at the constant
    delay tau with the line L = max(tau, model_delay) long (`constant_delay.BlockMatrices`)."""
    def blocks(tau: int, psi_dot: float):
        L = max(int(tau), model_delay)
        M = delayed_loop_matrix(K, H_e, (0.0, 0.0, psi_dot), int(tau), L, model, params, model_delay)
        rp, yaw = axis_blocks(L)
        both = np.concatenate([rp, yaw])
        return M[np.ix_(rp, rp)], M[np.ix_(yaw, yaw)], L, M[np.ix_(both, both)]
    return blocks


def line_spectral_radius(g, model_delay: int, delay: int, psi_dot: float, params: QuadrotorParams = TABLE2) -> float:
    """Spectral radius of the roll/pitch block of (D8)-(D9) at a constant delay and psi_dot [rad/s]."""
    model = AttitudeModel.from_params(1e-3, params)
    K, H = gains_matrices(AxisGains(*g), AxisGains(*g))
    L = max(delay, model_delay)
    idx = np.concatenate([axis_blocks(0)[0], N_X + N_Z + N_U * np.repeat(np.arange(L), 2) + np.tile([0, 1], L)])
    M = delayed_loop_matrix(K, H, (0.0, 0.0, psi_dot), delay, L, model, params, model_delay)
    return float(np.abs(np.linalg.eigvals(M[np.ix_(idx, idx)])).max())


def search_line_gains(starts, model_delay: int, h: int = 30, torque_noise_max: float = 0.45,
                      k_angle_max: float = 150.0, rate_bound: float = 2 * np.pi, rho_max: float = 0.9995,
                      max_evaluations: int = 700) -> np.ndarray:
    """Roll/pitch gains of (D8)-(D9) minimising the pitch peak after -10 N m (`line_axis_figures`)
    with the spectral radius below rho_max at the delays 0..h (every third and h) at hover and at
    psi_dot = rate_bound, the torque noise and k_angle bounded (Nelder-Mead in log(gains))."""
    taus = sorted(set(range(0, h + 1, 3)) | {h})

    def cost(log_g):
        g = np.exp(log_g)
        if g[0] > k_angle_max:
            return 300.0 + g[0]
        r = max(max(line_spectral_radius(g, model_delay, t, 0.0) for t in taus),
                max(line_spectral_radius(g, model_delay, t, rate_bound) for t in taus[1::2] + [h]))
        if r > rho_max:
            return 100.0 + 1000.0 * (r - rho_max)
        fig = line_axis_figures(g, model_delay, seconds=0.3)
        return fig["peak_deg"] + 100.0 * max(0.0, fig["torque_noise"] - torque_noise_max)

    return _best_of_starts(cost, starts, k_angle_max, max_evaluations, 1e-5)


PREDICTOR_MODEL_DELAY = 14
"""D_m of QP_TUNING 2's model [steps]: not the vehicle's delay (0 in lockstep), the place that
puts the checked range 0..30 ms inside the loop's stable range (docs/delay_design.md sec. 5)."""
PREDICTOR_H = 30
"""Delays QP_TUNING 2's design is checked for [steps of 1 ms]."""
PREDICTOR_RP = AxisGains(137.3478, 2.346, 0.2256, 1.3818, 1.323)
"""QP_TUNING 2's roll/pitch gains: `search_line_gains` from the paper's and the vehicle's gains
(D_m 14, h 30, noise <= 0.45 N m, k_angle <= 150 N m/rad; rounded to 4 digits)."""


TUNING3_RP = AxisGains(250.0, 3.2877, 0.1979, 1.1192, 1.598)
"""QP_TUNING 3's roll/pitch gains (docs/fault_tilt.md): `search_line_gains` with the vehicle's
lower-noise angles (QP_ATT_SRC 1: no torque-noise bound binds, 3.0 N m), D_m 14, h 32, k_angle
<= 250 N m/rad, rate box pi rad/s, from gain set B and QP_TUNING 2's (rounded to 4 digits);
yaw as QP_TUNING 2's."""
TUNING3_RATE_BOUND = 1.25 * np.pi
"""Rate box of QP_TUNING 3's per-delay certificate [rad/s] (225 deg/s, above the 180 deg/s any yaw
parameter asks; over the 2 pi box its loop is unstable from 20 ms at the vertex)."""
TUNING3_DELAY_FILE = DESIGN_DIR / "delay_tuning3.npz"
"""QP_TUNING 3's LMI loop: gains, D_m and the per-delay certificate over 0..30 ms and
|psi_dot| <= TUNING3_RATE_BOUND (the yaw block's functional kept from QP_TUNING 2's: the same
yaw gains), made by ``python -m autopilot.control.delay_design --tuning3``."""


def tuning3_delay_design() -> DelayDesign:
    """QP_TUNING 3's delay-line design, from the shipped file."""
    return DelayDesign.load(TUNING3_DELAY_FILE)


def _write_tuning3() -> DelayDesign:
    """Certify QP_TUNING 3's LMI loop per constant delay 0..PREDICTOR_H over TUNING3_RATE_BOUND."""
    from dataclasses import replace
    base = predictor_delay_design()
    notes = {"rp": line_axis_figures(TUNING3_RP.as_array(), base.model_delay),
             "yaw_solve_time_s": base.notes.get("yaw_solve_time_s")}
    design = replace(base, rp=TUNING3_RP, rate_bound=TUNING3_RATE_BOUND, vertices=rate_vertices(TUNING3_RATE_BOUND),
                     notes=notes, constant=None)
    design.constant, sec = constant_certificate(design, range(base.h + 1))
    design.notes["constant_solve_time_s"] = sec
    return design


TUNING3_LEAN_FILE = DESIGN_DIR / "delay_tuning3_lean.npz"
"""QP_TUNING 3's LMI loop in its lean mode (the gyro judged noisy: `predictor_loop.lean_gains`,
the yaw row softened; `lean_observer_gain`, the roll / pitch fault observer slowed) certified as
the designed law is (TUNING3_DELAY_FILE): per constant delay 0..30 ms over |psi_dot| <=
TUNING3_RATE_BOUND, the yaw block's functional over time-varying delays 0..30 ms at the rate
vertices; made by ``python -m autopilot.control.delay_design --tuning3-lean``, re-checked by `verify_tuning3_lean`."""


def lean_axis_gains(rp: AxisGains, yaw: AxisGains) -> tuple[AxisGains, AxisGains]:
    """The lean mode's (roll/pitch, yaw) gains of a per-axis design: K's yaw row softened
    (`predictor_loop.lean_gains`), the roll / pitch fault observer gains slowed
    (`predictor_loop.lean_observer_gain`)."""
    from autopilot.control.predictor_loop import lean_gains, lean_observer_gain
    K, H = gains_matrices(rp, yaw)
    Kl, _ = lean_gains(K, K[:, (0, 2, 4)])
    Hl = lean_observer_gain(H)
    lean_rp, lean_yaw = axis_gains_of(Kl, Hl)
    return lean_rp, lean_yaw


def tuning3_lean_design() -> DelayDesign:
    """QP_TUNING 3's LMI loop in its lean mode, from the shipped file."""
    return DelayDesign.load(TUNING3_LEAN_FILE)


def _write_tuning3_lean(tol: float = 1e-3, progress=print, keep_functional: bool = True) -> DelayDesign:
    """Certify QP_TUNING 3's lean LMI loop as the designed one is: per constant delay over the
    design's rate box (`constant_certificate`: the roll/pitch SDPs, the yaw block's Lyapunov
    matrix), and the yaw block's functional (D6) over delays 0..h at the design's rate vertices
    (the yaw block has no rate in it: one pair), kept from the stored lean file when its yaw gains
    are these (`keep_functional`: the solve takes minutes; the roll / pitch lean gains do not enter it)."""
    import time
    from dataclasses import replace
    base = tuning3_delay_design()
    rp, yaw = lean_axis_gains(base.rp, base.yaw)
    old = DelayDesign.load(TUNING3_LEAN_FILE) if keep_functional and TUNING3_LEAN_FILE.exists() else None
    notes = {"designed_rp": asdict(base.rp), "designed_yaw": asdict(base.yaw), "designed_decay_yaw": base.decay["yaw"],
             "rp": line_axis_figures(rp.as_array(), base.model_delay)}
    if old is not None and old.yaw == yaw and old.model_delay == base.model_delay and "yaw" in old.lkf:
        lkf, decay = {"yaw": old.lkf["yaw"]}, {"yaw": old.decay["yaw"]}
        notes["yaw_solve_time_s"] = old.notes.get("yaw_solve_time_s")
        progress(f"[lean] yaw: the stored functional kept (decay {decay['yaw']:.6f})")
    else:
        K, H = gains_matrices(rp, yaw)
        pairs, leak = block_pairs(K, H, base.vertices, AttitudeModel.from_params(base.Ts), model_delay=base.model_delay)
        if leak != 0.0:
            raise ValueError("the lean loop does not split into roll/pitch and yaw")
        t0 = time.perf_counter()
        progress(f"[lean] yaw: {len(pairs['yaw'])} vertex LMIs of size {3 * pairs['yaw'][0][0].shape[0]}, h = {base.h}")
        lam, mats = certify_block(pairs["yaw"], base.h, tol=tol, progress=progress)
        if mats is None:
            raise RuntimeError(f"no functional for the lean yaw block up to {base.h} steps")
        lkf, decay = {"yaw": mats}, {"yaw": lam}
        notes["yaw_solve_time_s"] = time.perf_counter() - t0
    design = replace(base, rp=rp, yaw=yaw, lkf=lkf, decay=decay, notes=notes, constant=None)
    design.constant, sec = constant_certificate(design, range(base.h + 1), progress)
    design.notes["constant_solve_time_s"] = sec
    return design


def verify_tuning3_lean(design: DelayDesign | None = None, params: QuadrotorParams = TABLE2) -> DelayCertificateReport:
    """`verify_delay_certificate` of the stored lean design (default: TUNING3_LEAN_FILE); ValueError
    when its gains are not the lean mode's of QP_TUNING 3's design as the code builds them
    (`lean_axis_gains`: the certificate is then of another law)."""
    design = tuning3_lean_design() if design is None else design
    base = tuning3_delay_design()
    if (design.rp, design.yaw, design.model_delay) != (*lean_axis_gains(base.rp, base.yaw), base.model_delay):
        raise ValueError("the stored lean certificate is of other gains")
    return verify_delay_certificate(design, params)


# --------------------------------------------------------------------------------------------
# The vehicle's design (QP_TUNING 1)
# --------------------------------------------------------------------------------------------
VEHICLE_DELAY_FILE = DESIGN_DIR / "delay_vehicle.npz"
"""The delay certificate of the MAVLink vehicle's LMI loop (QP_TUNING 1, the gains of
`autopilot.control.lmi_design.VEHICLE_SPEC`), made by `python -m autopilot.control.delay_design`, re-checked by
tests/autopilot/vehicle/test_delay_design.py."""

VEHICLE_H = 20
"""Delays certified for the vehicle [steps of 1 ms] (the functional finds none for 22 steps)."""
VEHICLE_RATE_BOUND = 2 * np.pi
"""Rate box of the delay certificate [rad/s] (twice the largest yaw rate any parameter asks)."""
VEHICLE_CONSTANT_H = 25
"""Constant delays the vehicle's per-delay certificate covers [steps of 1 ms]: QP_TUNING 1's
flown margin (25 ms; docs/delay_design.md sec. 3)."""


PREDICTOR_DELAY_FILE = DESIGN_DIR / "delay_predictor.npz"
"""QP_TUNING 2's LMI loop: the gains, the delay D_m of the model and the certificate over the
delays 0..h (docs/delay_design.md sec. 5), made by ``python -m autopilot.control.delay_design --predictor``."""


def predictor_delay_design() -> DelayDesign:
    """QP_TUNING 2's delay-line design, from the shipped file."""
    return DelayDesign.load(PREDICTOR_DELAY_FILE)


def vehicle_delay_design() -> DelayDesign:
    """The vehicle's delay design, from the shipped file."""
    return DelayDesign.load(VEHICLE_DELAY_FILE)


def constant_certificate(design: DelayDesign, delays, progress=print, params: QuadrotorParams = TABLE2):
    """The per-delay certificate (doc eq. (C1), `constant_delay.certify_constant_delays`) of a
    design's loop over its rate box, one SDP bisection per delay; (certificate, seconds)."""
    import time
    t0 = time.perf_counter()
    K, H = design.gains()
    blocks = line_blocks(K, H, design.model_delay, AttitudeModel.from_params(design.Ts, params), params)
    cert = certify_constant_delays(blocks, delays, design.rate_bound, progress)
    return cert, time.perf_counter() - t0


def _kept_functional(path, rp: AxisGains, yaw: AxisGains, model_delay: int):
    """(lkf, decay, notes) of the stored design at path if its gains are these; else SystemExit."""
    old = DelayDesign.load(path)
    if (old.rp, old.yaw, old.model_delay) != (rp, yaw, model_delay):
        raise SystemExit(f"--keep-functional: {path.name} holds other gains")
    return old.lkf, old.decay, old.notes


def _save_checked(design, verify, path: Path) -> None:
    """Save `design` to path once `verify(design)` (its independent check in numpy) passed;
    SystemExit, nothing written, when it did not."""
    report = verify(design)
    print(report)
    if not report.ok:
        raise SystemExit(f"the certificate of {path.name} failed its independent check")
    design.save(path)


def _main() -> None:
    import argparse
    import time
    parser = argparse.ArgumentParser(description="Certify the vehicle's delay design and write "
                                                 f"{VEHICLE_DELAY_FILE.name} (docs/delay_design.md).")
    parser.add_argument("--steps", type=int, default=VEHICLE_H, help="largest delay certified [steps]")
    parser.add_argument("--tradeoff", action="store_true",
                        help="instead: the pitch axis's best fault peak per delay target (sec. 4 of the doc)")
    parser.add_argument("--k-angle-max", type=float, default=np.inf, help="with --tradeoff: cap on k_angle [N m/rad]")
    parser.add_argument("--predictor", action="store_true",
                        help=f"instead: write {PREDICTOR_DELAY_FILE.name}, QP_TUNING 2's delay-line design (sec. 5)")
    parser.add_argument("--ekf", action="store_true",
                        help="instead: write QP_TUNING 2's EKF-LQR per-delay certificate (sec. 6)")
    parser.add_argument("--tuning3", action="store_true",
                        help=f"instead: write {TUNING3_DELAY_FILE.name} and QP_TUNING 3's EKF-LQR per-delay "
                             "certificate (docs/fault_tilt.md)")
    parser.add_argument("--ekf-tuning3", action="store_true",
                        help="instead: write only QP_TUNING 3's EKF-LQR per-delay certificate (docs/fault_tilt.md)")
    parser.add_argument("--tuning3-lean", action="store_true",
                        help=f"instead: write {TUNING3_LEAN_FILE.name} and the EKF-LQR's lean certificate "
                             "(QP_TUNING 3's lean modes, the gyro judged noisy)")
    parser.add_argument("--keep-functional", action="store_true",
                        help="keep the stored Lyapunov-Krasovskii functional (same gains) and only redo the "
                             "per-delay certificate (the functional's SDPs take minutes)")
    args = parser.parse_args()
    if args.ekf:
        from autopilot.control import ekf_predictor
        ekf_predictor.certify_tuning2_constant(ekf_predictor.TUNING2_CONSTANT_FILE)
        return
    if args.ekf_tuning3:
        from autopilot.control import ekf_predictor
        ekf_predictor.certify_tuning3_constant(ekf_predictor.TUNING3_CONSTANT_FILE)
        return
    if args.tuning3_lean:
        _save_checked(_write_tuning3_lean(), verify_tuning3_lean, TUNING3_LEAN_FILE)
        from autopilot.control import ekf_predictor
        ekf_predictor.certify_tuning3_lean(ekf_predictor.TUNING3_LEAN_FILE)
        return
    if args.tuning3:
        _save_checked(_write_tuning3(), verify_delay_certificate, TUNING3_DELAY_FILE)
        from autopilot.control import ekf_predictor
        ekf_predictor.certify_tuning3_constant(ekf_predictor.TUNING3_CONSTANT_FILE)
        return
    if args.tradeoff:
        tradeoff(k_angle_max=args.k_angle_max)
        return
    from autopilot.control.lmi_design import vehicle_design
    V = rate_vertices(VEHICLE_RATE_BOUND)
    if args.predictor:
        _, yaw = axis_gains_of(vehicle_design().K, vehicle_design().H_e)
        if args.keep_functional:
            lkf, decay, notes = _kept_functional(PREDICTOR_DELAY_FILE, PREDICTOR_RP, yaw, PREDICTOR_MODEL_DELAY)
        else:
            notes = {"rp": line_axis_figures(PREDICTOR_RP.as_array(), PREDICTOR_MODEL_DELAY)}
            pairs, _ = block_pairs(*gains_matrices(PREDICTOR_RP, yaw), V, AttitudeModel.from_params(1e-3),
                                   model_delay=PREDICTOR_MODEL_DELAY)
            # the yaw block (19 states) solves in minutes; the roll/pitch block's functional holds
            # only to h = 10 (docs/delay_design.md sec. 5): roll/pitch is certified per constant delay
            t0 = time.perf_counter()
            lam, mats = certify_block(pairs["yaw"], PREDICTOR_H, tol=1e-3, progress=print)
            lkf, decay = ({"yaw": mats}, {"yaw": lam}) if mats is not None else ({}, {})
            notes["yaw_solve_time_s"] = time.perf_counter() - t0
        design = DelayDesign(PREDICTOR_RP, yaw, PREDICTOR_H, VEHICLE_RATE_BOUND, 1e-3, lkf, decay, V, notes,
                             PREDICTOR_MODEL_DELAY)
        design.constant, sec = constant_certificate(design, range(PREDICTOR_H + 1))
        design.notes["constant_solve_time_s"] = sec
        path = PREDICTOR_DELAY_FILE
    else:
        t0 = time.perf_counter()
        rp, yaw = axis_gains_of(vehicle_design().K, vehicle_design().H_e)
        if args.keep_functional:
            lkf, decay, notes = _kept_functional(VEHICLE_DELAY_FILE, rp, yaw, 0)
            design = DelayDesign(rp, yaw, args.steps, VEHICLE_RATE_BOUND, 1e-3, lkf, decay, V, notes)
        else:
            notes = {}
            for name, g, I, fault in (("rp", rp, TABLE2.I_y, -10.0), ("yaw", yaw, TABLE2.I_z, -13.0)):
                notes[name] = axis_figures(g.as_array(), 1e-3 * TABLE2.l / I, fault)
                print(f"[delay] {name}: {notes[name]}")
            design = certify(rp, yaw, args.steps, VEHICLE_RATE_BOUND, notes=notes)
            design.notes["solve_time_s"] = time.perf_counter() - t0
        design.constant, sec = constant_certificate(design, range(VEHICLE_CONSTANT_H + 1))
        design.notes["constant_solve_time_s"] = sec
        path = VEHICLE_DELAY_FILE
    report = verify_delay_certificate(design)
    print(report)
    if not report.ok:
        raise SystemExit("the certificate failed its independent check")
    design.save(path)
    print(f"wrote {path} (per-delay certificate {design.notes['constant_solve_time_s']:.0f} s)")


if __name__ == "__main__":
    _main()
