"""Stability of the whole cascade for a gain set against the inner design in hand.

The cascade of Figure 2 is linearised at hover (method.md section 9a): the attitude model
A~, B, the translation x_dd = g theta, y_dd = -g phi, z_dd = dF_t / m (Euler-discretised like
the plant), the inner loop's own linear form, and the outer PI/P loops with eq. (10) at
small angles, each axis with its position P gain (k_p2 on x and y, k_p2_z on z). The outer
loops run every `outer_every` inner steps and hold their outputs, so the exact linear model
is the map over one outer period T_o:

    X_{j+1} = S^n O X_j

with O the outer update and S one inner step. The cascade is stable iff every eigenvalue of
S^n O lies inside the unit circle. Each eigenvalue lambda corresponds to a continuous decay
rate sigma = -ln|lambda| / T_o; the slowest one tells how close to the edge a gain set is.

The rule of thumb from the same analysis (x/y loops stable only if roughly
K_angle < k_p1 k_p2 / k_i2, before counting the inner loop's lag) is reported alongside.

A thrust fault changes the cascade even once the loops have compensated it. Eq. (10) divides
the horizontal virtual controls by the commanded vertical acceleration F~_t / m, while the
tilt accelerates the vehicle with the acting thrust: at hover under a thrust deviation
Delta F (negative for a loss) the z loop commands F~_t = m g - Delta F while m g acts, so
x_dd = g theta = (m g / F~_t) u~_1. The horizontal loop gain k_p1 is cut by

    c = m g / (m g - Delta F)          (`thrust_cut`; 0.45 for the paper's -6 N)

and `check_cascade(..., thrust_cut=c)` checks the cascade with that cut (the z loop is not
affected: its thrust deviation is additive).

The inner loop alone has a stability limit in the gyroscopic speed omega_d: eq. (1) couples
roll and pitch through J_R omega_d / I, which the LMI observer (6) does not model.
`omega_d_limit` finds the smallest constant |omega_d| at which the inner closed loop
(plant at hover with that coupling, observer and feedback (6)-(7)) loses stability.

Timing: a command that reaches the plant d inner steps late (a transport delay between the
autopilot and the simulator, a late answer in free-running real time) is a delay line of the
actuator command in the loop: `cascade_matrices(..., delay_steps=d)` carries the last d
commands (torques and thrust deviation) as states, the plant acting on the oldest while the
observer (6) predicts with the newest, as the flight controller does. `delay_margin` is the
largest delay [s] with the cascade still stable.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.control.attitude_model import AttitudeModel
from autopilot.control.inner_loop import LinearInnerLoop
from autopilot.control.outer_loop import OuterGains
from quadwire.airframe import TABLE2, QuadrotorParams

MARGINAL_DECAY_RATE = 0.05
"""Slowest decay rate [1/s] below which a stable cascade with an oscillatory slow mode is
called marginal (time constant over 20 s: slower than any of the paper's flights). A slow
real mode is only the PI integrator with a small k_i2, which settles without oscillating."""


@dataclass(frozen=True)
class CascadeReport:
    """Outcome of `check_cascade`.

    Attributes
    ----------
    spectral_radius : float
        max |lambda| of the outer-period map.
    slowest_decay_rate : float
        min over eigenvalues of -ln|lambda| / T_o [1/s]; negative when unstable.
    slowest_is_oscillatory : bool
        Whether the slowest mode is a complex pair.
    verdict : {"stable", "marginal", "unstable"}
    K_angle : tuple of float
        Angle entries of K for roll and pitch [N m/rad].
    rule_of_thumb_bound : float
        k_p1 k_p2 / k_i2 (k_p1 times the thrust cut): with the plain selector M the x/y loops
        need K_angle below it (NaN with the pre-filter, where it does not apply).
    thrust_cut : float
        Factor on the horizontal gain the check assumed (1: no thrust fault).
    """

    spectral_radius: float
    slowest_decay_rate: float
    slowest_is_oscillatory: bool
    verdict: str
    K_angle: tuple
    rule_of_thumb_bound: float
    thrust_cut: float = 1.0

    @property
    def stable(self) -> bool:
        return self.verdict != "unstable"

    def describe(self) -> str:
        k = max(self.K_angle)
        cut = "" if self.thrust_cut == 1.0 else f" with k_p1 cut to {self.thrust_cut:.3f}x by the thrust fault"
        text = (f"cascade{cut} {self.verdict}: spectral radius {self.spectral_radius:.6f} per T_o, "
                f"slowest decay {self.slowest_decay_rate:+.4f} 1/s")
        if not math.isnan(self.rule_of_thumb_bound):
            text += f"; K_angle {k:.2f} vs k_p1 k_p2/k_i2 = {self.rule_of_thumb_bound:.2f}"
        if self.verdict == "unstable":
            text += " -- these outer gains do not fit this inner loop: retune them"
        elif self.verdict == "marginal":
            text += " -- barely stable: expect a slowly decaying oscillation"
        elif self.slowest_decay_rate < MARGINAL_DECAY_RATE:
            text += f" (slow real integrator mode, time constant {1 / self.slowest_decay_rate:.0f} s)"
        return text


def thrust_cut(d_thrust: float, params: QuadrotorParams = TABLE2) -> float:
    """Factor by which eq. (10) scales the horizontal loop gain under a thrust deviation.

    Parameters
    ----------
    d_thrust : float
        Additive deviation of the acting thrust [N] (negative for a loss, -6 N in scenario 1).

    Returns
    -------
    float
        m g / (m g - d_thrust) [-]: acting over commanded thrust at hover (module text).
    """
    hover = params.m * params.g
    commanded = hover - d_thrust
    if commanded <= 0.0:
        raise ValueError(f"a thrust deviation of {d_thrust} N leaves no hover thrust to command")
    return hover / commanded


def cascade_matrices(inner: LinearInnerLoop, K: np.ndarray, gains: OuterGains, model: AttitudeModel,
                     params: QuadrotorParams = TABLE2, outer_every: int = 10, thrust_cut: float = 1.0,
                     omega_d: float = 0.0, delay_steps: int = 0):
    """The outer update O and the inner step S of the linearised cascade.

    State X = [x_a (6), p (3), v (3), s (n_s), I (3), e_prev (3), a_d (3), dF (1)]: attitude,
    position and velocity deviations, inner-loop state, PI integral and previous error, held
    angle set-points and held thrust deviation.

    `thrust_cut` (see `thrust_cut`) scales the angle set-points of eq. (10): 1 without a
    thrust fault. `omega_d` [rad/s] adds the plant's gyroscopic coupling (`gyro_coupling`) at
    a constant rotor speed sum; pass `inner` as `linearization_at` the same omega_d.
    `delay_steps` d >= 1 delays the command to the plant by d inner steps: d more states
    [tau (3), dF (1)] each (the newest first), the plant acting on the oldest.

    Returns
    -------
    O, S : ndarray
        Square matrices of the state's size.
    """
    n_s = inner.Phi.shape[0]
    idx = {}
    d = int(delay_steps)
    sizes = (("xa", 6), ("p", 3), ("v", 3), ("s", n_s), ("I", 3), ("e", 3), ("ad", 3), ("dF", 1), ("buf", 4 * d))
    start = 0
    for name, size in sizes:
        idx[name] = slice(start, start + size)
        start += size
    n = start
    Ts, g, m = model.Ts, params.g, params.m
    T_o = outer_every * Ts

    # One inner step with held a_d and dF: eq. (7) on the inner state, plant at hover.
    S = np.zeros((n, n))
    C = model.C
    xa, p, v, s, ad, dF = idx["xa"], idx["p"], idx["v"], idx["s"], idx["ad"], idx["dF"]
    # u = -H_u s + D_y C x_a + D_r a_d
    U = np.zeros((3, n))
    U[:, s] = -inner.H_u
    U[:, xa] = inner.D_y @ C
    U[:, ad] = inner.D_r
    S[xa, xa] = model.A_nom + gyro_coupling(omega_d, Ts, params)
    if d == 0:
        S[xa, :] += model.B @ U
    else:
        buf = idx["buf"].start
        oldest = buf + 4 * (d - 1)
        S[xa, oldest:oldest + 3] += model.B
        S[buf:buf + 3, :] = U                      # the newest command enters the line
        S[buf + 3, dF.start] = 1.0
        for i in range(1, d):                      # and every other moves one step on
            S[buf + 4 * i:buf + 4 * i + 4, buf + 4 * (i - 1):buf + 4 * i] = np.eye(4)
    S[s, s] = inner.Phi
    S[s, xa] += inner.Gam_y @ C
    S[s, ad] += inner.Gam_r
    S[p, p] = np.eye(3)
    S[p, v] = Ts * np.eye(3)
    S[v, v] = np.eye(3)
    # x_dd = g theta, y_dd = -g phi, z_dd = dF / m
    S[v.start + 0, xa.start + 2] = Ts * g
    S[v.start + 1, xa.start + 0] = -Ts * g
    S[v.start + 2, dF.start if d == 0 else idx["buf"].start + 4 * (d - 1) + 3] = Ts / m
    for name in ("I", "e", "ad", "dF"):
        S[idx[name], idx[name]] = np.eye(idx[name].stop - idx[name].start)

    # Outer update, eqs. (12), (11), (10) linearised, reference at zero: e = -p.
    O = np.eye(n)
    I_, e_ = idx["I"], idx["e"]
    O[I_, :] = 0.0
    O[I_, I_] = np.eye(3)
    O[I_, p] = -0.5 * T_o * np.eye(3)
    O[I_, e_] = 0.5 * T_o * np.eye(3)
    O[e_, :] = 0.0
    O[e_, p] = -np.eye(3)
    # v_d = k_p2 e + k_i2 I_new per axis (k_p2 on x and y, k_p2_z on z); u~ = k_p1 (v_d - v)
    Vd = np.array(gains.k_p2_axes)[:, None] * O[e_, :] + gains.k_i2 * O[I_, :]
    Ut = gains.k_p1 * (Vd - np.eye(n)[v, :])
    O[ad, :] = 0.0
    # phi_d = -u~2 / (F~_t / m), theta_d = u~1 / (F~_t / m); F~_t = m g / thrust_cut
    O[ad.start + 0, :] = -thrust_cut * Ut[1] / g
    O[ad.start + 1, :] = thrust_cut * Ut[0] / g
    O[dF, :] = m * Ut[2]
    return O, S


def check_cascade(inner: LinearInnerLoop, K: np.ndarray, gains: OuterGains,
                  model: AttitudeModel | None = None, params: QuadrotorParams = TABLE2,
                  outer_every: int = 10, thrust_cut: float = 1.0, omega_d: float = 0.0,
                  delay_steps: int = 0) -> CascadeReport:
    """Eigenvalues of the linearised cascade over one outer period; see the module text.

    `thrust_cut` < 1 checks the cascade as a thrust fault leaves it (`thrust_cut`); `omega_d`
    [rad/s] with the gyroscopic coupling of a constant rotor speed sum (`cascade_matrices`);
    `delay_steps` with the command reaching the plant that many inner steps late.
    """
    model = model or AttitudeModel.from_params(params=params)
    O, S = cascade_matrices(inner, K, gains, model, params, outer_every, thrust_cut, omega_d, delay_steps)
    period = np.linalg.matrix_power(S, outer_every) @ O
    eig = np.linalg.eigvals(period)
    lam = np.abs(eig)
    rho = float(lam.max())
    T_o = outer_every * model.Ts
    with np.errstate(divide="ignore"):
        decay = -np.log(np.maximum(lam, 1e-300)) / T_o
    i = int(np.argmin(decay))
    slowest = float(decay[i])
    oscillatory = bool(abs(eig[i].imag) > 1e-9)
    if rho >= 1.0:
        verdict = "unstable"
    elif slowest < MARGINAL_DECAY_RATE and oscillatory:
        verdict = "marginal"
    else:
        verdict = "stable"
    # The rule of thumb is about the plain selector M; with the pre-filter it does not apply.
    plain = np.allclose(inner.D_r, np.eye(3))
    k_p1 = thrust_cut * gains.k_p1
    bound = (k_p1 * gains.k_p2 / gains.k_i2 if gains.k_i2 != 0 else math.inf) if plain else math.nan
    return CascadeReport(rho, slowest, oscillatory, verdict, (float(K[0, 0]), float(K[1, 2])), bound,
                         float(thrust_cut))


def gyro_coupling(omega_d: float, Ts: float = 1e-3, params: QuadrotorParams = TABLE2) -> np.ndarray:
    """Change of A~ by a constant gyroscopic speed, from eq. (1) [-] (6x6).

    phi_dd gains -(J_R/I_x) theta_dot omega_d and theta_dd gains +(J_R/I_y) phi_dot omega_d.
    """
    dA = np.zeros((6, 6))
    dA[1, 3] = -Ts * params.J_R / params.I_x * omega_d
    dA[3, 1] = Ts * params.J_R / params.I_y * omega_d
    return dA


def linearization_at(inner, omega_d: float = 0.0, params: QuadrotorParams = TABLE2) -> LinearInnerLoop:
    """The inner loop's linear form (`InnerLoop.linearization`) at a constant omega_d [rad/s].

    The LMI observer (6) does not model the gyroscopic term: its linear form does not depend
    on omega_d. An EKF (a loop with a steady-state Kalman gain `L_ss`) predicts with omega_d:
    its prediction gains `gyro_coupling` on z^_{k|k} = (I - L C_e) s_k + L y_k, the gain L
    held at its hover value.
    """
    lin = inner.linearization()
    if omega_d == 0.0 or not hasattr(inner, "L_ss"):
        return lin
    # The filter's 9 states lead the loop's state (a delay-line EKF-LQR appends its held
    # commands after them): the coupling acts on those rows only.
    dA_e = np.zeros((lin.Phi.shape[0], 9))
    dA_e[:6, :6] = gyro_coupling(omega_d, inner.model.Ts, params)
    L = inner.L_ss
    Phi = lin.Phi.copy()
    Phi[:, :9] += dA_e @ (np.eye(9) - L @ inner.model.C_e)
    return LinearInnerLoop(Phi=Phi, Gam_y=lin.Gam_y + dA_e @ L,
                           Gam_r=lin.Gam_r, H_u=lin.H_u, D_y=lin.D_y, D_r=lin.D_r)


def inner_spectral_radius(inner, omega_d: float, params: QuadrotorParams = TABLE2) -> float:
    """Spectral radius of the inner closed loop alone at hover with a constant omega_d [rad/s].

    The plant carries the gyroscopic coupling (`gyro_coupling`), the loop is `linearization_at`
    omega_d, and the angle set-points are held at zero.
    """
    lin = linearization_at(inner, omega_d, params)
    model = inner.model
    dA = gyro_coupling(omega_d, model.Ts, params)
    Phi, Gam_y = lin.Phi, lin.Gam_y
    C, B = model.C, model.B
    n_s = Phi.shape[0]
    M = np.zeros((6 + n_s, 6 + n_s))
    M[:6, :6] = model.A_nom + dA + B @ lin.D_y @ C
    M[:6, 6:] = -B @ lin.H_u
    M[6:, :6] = Gam_y @ C
    M[6:, 6:] = Phi
    return float(np.abs(np.linalg.eigvals(M)).max())


def omega_d_limit(inner, params: QuadrotorParams = TABLE2, upper: float = 1e6, tol: float = 1.0) -> float:
    """Smallest |omega_d| [rad/s] at which the inner closed loop is unstable (inf: none below `upper`).

    Scans a geometric grid from 10 rad/s for the first unstable speed, then bisects to `tol`.
    The loop is symmetric in the sign of omega_d (mirroring roll maps +omega_d onto
    -omega_d), so positive speeds suffice.
    """
    if inner_spectral_radius(inner, 0.0, params) >= 1.0:
        return 0.0
    lo = 0.0
    for hi in np.geomspace(10.0, upper, 61):
        if inner_spectral_radius(inner, float(hi), params) >= 1.0:
            break
        lo = float(hi)
    else:
        return math.inf
    hi = float(hi)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if inner_spectral_radius(inner, mid, params) >= 1.0:
            hi = mid
        else:
            lo = mid
    return hi


def fault_operating_point(fault, scale: float = 1.0, omega_d_source: str = "command",
                          params: QuadrotorParams = TABLE2) -> tuple[float, float]:
    """(thrust cut [-], omega_d [rad/s]) at hover once the loops have compensated a fault.

    The commands then cancel the fault: thrust m g - s dF and torques -s d_tau (s = scale),
    while m g and zero torques act. omega_d follows eq. (4) from the commanded wrench
    ("command", method.md section 1) or from the acting one ("acting": equal rotor speeds,
    so 0).

    Parameters
    ----------
    fault : ActuatorFault
        Additive deviations d_thrust [N], d_tau_phi, d_tau_theta, d_tau_psi [N m].
    """
    from quadwire.mixing import mix  # the plant's eq. (4), used only here

    cut = thrust_cut(scale * fault.d_thrust, params)
    if omega_d_source == "acting":
        return cut, 0.0
    wrench = np.array([params.m * params.g - scale * fault.d_thrust, -scale * fault.d_tau_phi,
                       -scale * fault.d_tau_theta, -scale * fault.d_tau_psi])
    return cut, float(mix(wrench, params.b, params.d)[1])


def check_at_fault(inner, gains: OuterGains, fault, scale: float = 1.0, omega_d_source: str = "command",
                   params: QuadrotorParams = TABLE2) -> CascadeReport:
    """`check_cascade` of an inner loop object at a compensated fault's operating point
    (`fault_operating_point`): the thrust cut of eq. (10) and the gyroscopic coupling."""
    cut, omega_d = fault_operating_point(fault, scale, omega_d_source, params)
    lin = linearization_at(inner, omega_d, params)
    return check_cascade(lin, inner.K, gains, inner.model, params, thrust_cut=cut, omega_d=omega_d)


def delay_margin(inner: LinearInnerLoop, K: np.ndarray, gains: OuterGains, model: AttitudeModel | None = None,
                 params: QuadrotorParams = TABLE2, outer_every: int = 10, max_delay: float = 0.2) -> float:
    """Largest command delay [s] (a whole number of inner steps) with the linearised cascade
    still stable (`check_cascade` with `delay_steps`); 0 if it is not stable without delay,
    `max_delay` if it is stable at every delay up to it.

    The spectral radius grows with the delay until the loop loses stability; the first
    unstable delay is found on a doubling grid of steps and bisected to one step.
    """
    model = model or AttitudeModel.from_params(params=params)

    def stable(d):
        return check_cascade(inner, K, gains, model, params, outer_every, delay_steps=d).spectral_radius < 1.0

    if not stable(0):
        return 0.0
    n_max = int(round(max_delay / model.Ts))
    lo, hi = 0, 1
    while hi <= n_max and stable(hi):
        lo, hi = hi, 2 * hi
    if hi > n_max:
        if stable(n_max):
            return n_max * model.Ts
        hi = n_max
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if stable(mid):
            lo = mid
        else:
            hi = mid
    return lo * model.Ts
